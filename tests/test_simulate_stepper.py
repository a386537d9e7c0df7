"""``se3drake simulate`` on the compiled integrator (the default stepper): the same runs as
Drake's Simulator, bit for bit (se3drake.run.compiled_run).

* every shipped position-loop scenario the compiled integrator runs gives, through
  ``run(...)``, the same sample times, states, controls, rotations, extra logs, steps and
  status as ``run(..., stepper="drake")``; the Chapter 5 loops without noise qualify;
* the early ends read the same: divergence (stopping or flagged), the step and
  log-memory budgets, a singular configuration at the initial state and mid-run, a step
  below the minimum;
* a loop it cannot run goes to Drake's Simulator: silently by default, with one line
  when the compiled stepper was asked for;
* Ctrl-C between chunks gives ``interrupted`` (in-process and through the CLI), returns
  to Python between two steps change nothing, and the files of ``se3drake simulate --stepper drake`` and of the default hold the same
  numbers;
* a kept stepper never serves a scenario changed since (its gains, its start).
"""

import copy
import csv
import glob
import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from se3drake.api.kinds import kind_of_file
from se3drake.cli.app import main
from se3drake.run import compiled_run
from se3drake.run.compiled_run import stepper_for
from se3drake.run.simulate import LoopRunner, check_backend, run
from se3drake.scenarios.tracking import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _position_files():
    out = []
    for f in sorted(glob.glob(str(ROOT / "diagrams" / "**" / "*.yaml"), recursive=True)):
        try:
            if kind_of_file(f).name == "position":
                out.append(f)
        except Exception:  # noqa: BLE001 - vehicle files and the like are no scenarios
            pass
    return out


POSITION = _position_files()


def _why(sc):
    """None when the compiled stepper runs ``sc``, else why not."""
    backend = check_backend(sc.simulation.backend)
    stepper, why, _ = stepper_for(sc, backend,
                                  lambda expose: LoopRunner(sc, backend, expose=expose))
    if stepper is not None:
        compiled_run.keep(sc, backend, stepper)
    return why


def _same_run(a, b):
    assert b.stepper == "compiled" and a.stepper == "drake"
    assert a.steps == b.steps
    assert (a.status, a.status_reason, a.budget, a.diverged_at) == \
        (b.status, b.status_reason, b.budget, b.diverged_at)
    for name in ("t", "state", "u", "R", "x", "v", "Omega"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert a.extra.keys() == b.extra.keys()
    for k in a.extra:
        assert np.array_equal(a.extra[k], b.extra[k], equal_nan=True), k


@pytest.mark.parametrize("path", POSITION, ids=lambda p: Path(p).relative_to(ROOT).as_posix())
def test_every_qualifying_shipped_scenario_runs_as_on_drake(path):
    sc = kind_of_file(path).load(path)
    why = _why(sc)
    if why is not None:
        pytest.skip(f"the compiled stepper does not run it: {why}")
    b = run(sc, progress=False, partial=True)
    a = run(sc, progress=False, partial=True, stepper="drake")
    _same_run(a, b)
    assert b.t[-1] == pytest.approx(sc.simulation.duration)


def test_which_chapter_5_loops_qualify():
    thesis = {Path(p).stem: p for p in POSITION if "/thesis/fig5_" in p}
    why = {name: _why(kind_of_file(p).load(p)) for name, p in thesis.items()}
    noisy = {"fig5_3_rotation_upright_disturbed", "fig5_4_rotation_upside_down_disturbed"}
    assert {n for n, w in why.items() if w is None} == set(thesis) - noisy, why
    for n in noisy:
        assert "Drake blocks feed the compiled loop" in why[n]


def _file(tmp_path, name, text):
    p = tmp_path / f"{name}.yaml"
    p.write_text(text)
    return load_scenario(p)


def _early_ends(tmp_path):
    text = (ROOT / "diagrams/quadrotor_hover.yaml").read_text()
    falling = re.sub(r"max_motor_torque: [0-9.e-]+", "max_motor_torque: 0.01", text)
    on = _file(tmp_path, "on", falling)
    on.simulation.stop_on_divergence = False
    steps = load_scenario(None)
    steps.simulation.max_steps = 200
    logs = load_scenario(None)
    logs.simulation.max_log_memory = 20000.0
    th = np.pi / 2 - 0.05
    att = [[float(np.cos(th)), 0.0, float(np.sin(th))], [0.0, 1.0, 0.0],
           [float(-np.sin(th)), 0.0, float(np.cos(th))]]
    return {
        "diverged": (_file(tmp_path, "falling", falling), None, "divergence bound"),
        "flagged": (on, 8.0, "divergence bound"),
        "step budget": (steps, 20.0, "step budget of 200 steps"),
        "log budget": (logs, None, "log-memory budget"),
        "singular at t = 0": (_file(
            tmp_path, "singular",
            "initial: {position: [0, 0, 0], velocity: [-0.49475991368027483, 0, 0], "
            "attitude: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}\ntarget_position: [-1, 0, 0]\n"
            "extraction: !RotationExtraction {heading: !LookAtPoint {point: [0, 0, -5]}}\n"),
            1.0, "the initial state: heading h parallel to the thrust"),
        "singular mid-run": (_file(
            tmp_path, "euler", "vehicle: {representation: euler}\n"
            f"initial: {{attitude: {att}, angular_velocity: [0.0, 20.0, 0.0]}}\n"),
            1.0, "Y(Phi) of (2.8) is singular"),
        "minimum step": (_file(tmp_path, "tight", "simulation: {accuracy: 1.0e-300}\n"),
                         1.0, "Error control wants to select step smaller than minimum"),
    }


def test_early_ends_read_the_same(tmp_path):
    for name, (sc, duration, needle) in _early_ends(tmp_path).items():
        assert _why(sc) is None, name
        b = run(copy.deepcopy(sc), duration=duration, progress=False, partial=True)
        a = run(copy.deepcopy(sc), duration=duration, progress=False, partial=True,
                stepper="drake")
        _same_run(a, b)
        assert needle in b.status_reason, (name, b.status_reason)
    # without partial: the same exception, the same text
    sc = _early_ends(tmp_path)["singular mid-run"][0]
    msgs = []
    for stepper in ("drake", "compiled"):
        with pytest.raises(Exception) as e:
            run(copy.deepcopy(sc), duration=1.0, progress=False, stepper=stepper)
        msgs.append((type(e.value), str(e.value)))
    assert msgs[0] == msgs[1]


def test_fallback_is_silent_unless_the_compiled_stepper_was_asked_for(capsys):
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_3_rotation_upright_disturbed.yaml")
    res = run(sc, duration=0.2, progress=False)
    assert res.stepper == "drake" and capsys.readouterr().err == ""
    res = run(sc, duration=0.2, progress=False, stepper="compiled")
    err = capsys.readouterr().err
    assert res.stepper == "drake"
    assert err.count("\n") == 1 and "compiled stepper cannot run this loop" in err
    assert "Drake blocks feed the compiled loop" in err and "Drake's Simulator" in err
    res = run(load_scenario(None), duration=0.2, progress=False, backend="diagram")
    assert res.stepper == "drake" and capsys.readouterr().err == ""
    with pytest.raises(ValueError, match="stepper must be one of"):
        run(sc, duration=0.2, stepper="euler")


def test_a_reference_loop_on_drake_runs_the_same_with_its_output_exposed(tmp_path, capsys):
    """A tracking loop with a disturbance: Drake's Simulator runs the runner the compiled
    stepper built to find out (the reference's output exposed); it computes the same."""
    text = (ROOT / "diagrams/tracking/circle_r10_v3.yaml").read_text()
    sc = _file(tmp_path, "noisy_circle", text + "\ndisturbance: {force: 0.5, torque: 0.5, "
               "period: 0.01, seed: 7}\n")
    assert "Drake blocks feed the compiled loop" in _why(sc)
    a = run(sc, duration=3.0, progress=False, stepper="compiled")
    assert "disturbance_random" in capsys.readouterr().err
    b = run(sc, duration=3.0, progress=False, stepper="drake")
    assert a.stepper == b.stepper == "drake" and a.steps == b.steps
    assert any(p.get_name() == "reference.reference" for p in
               (a.loop.system.get_output_port(i)
                for i in range(a.loop.system.num_output_ports())))
    assert np.array_equal(a.state, b.state) and np.array_equal(a.u, b.u)


def test_ctrl_c_between_chunks_keeps_what_ran(monkeypatch):
    """A Ctrl-C arriving while the C integrator runs is taken at its next return (a
    boundary): status interrupted, the logs up to that boundary."""
    from se3drake.run.watch import RunWatch
    monkeypatch.setattr(compiled_run, "PAUSE_EVERY_S", 0.0)     # back at every boundary
    calls = []

    def show(self, t, wall, final=False):
        calls.append(t)
        if len(calls) == 30:
            raise KeyboardInterrupt
    monkeypatch.setattr(RunWatch, "show", show)
    sc = load_scenario(None)
    res = run(sc, duration=100.0, progress=True, partial=True)
    assert res.stepper == "compiled" and res.status == "interrupted"
    assert res.status_reason == "interrupted (Ctrl-C) at t = 30 s of 100 s"
    assert res.t[-1] == 30.0 and res.steps > 0 and len(res.t) == res.steps + 1
    monkeypatch.undo()
    full = run(sc, duration=100.0, progress=False)
    n = len(res.t)
    assert np.array_equal(full.t[:n], res.t) and np.array_equal(full.state[:n], res.state)
    with pytest.raises(KeyboardInterrupt):
        monkeypatch.setattr(compiled_run, "PAUSE_EVERY_S", 0.0)
        monkeypatch.setattr(RunWatch, "show", show)
        calls.clear()
        run(sc, duration=100.0, progress=True)


def test_returns_between_steps_change_nothing(monkeypatch):
    """Back in Python at every watch check (every 64 steps) and boundary: the same run."""
    from se3drake.run.watch import RunWatch
    monkeypatch.setattr(compiled_run, "PAUSE_EVERY_S", 1e-12)
    shown = []
    monkeypatch.setattr(RunWatch, "show", lambda self, t, wall, final=False: shown.append(t))
    sc = load_scenario(None)
    b = run(sc, progress=True)
    boundaries = {20.0 * k / 100 for k in range(1, 101)}
    inside = [t for t in shown if t not in boundaries]
    assert len(inside) >= b.steps // 128 and len(shown) >= 100     # (some checks fall on a boundary)
    a = run(sc, progress=False, stepper="drake")
    _same_run(a, b)


def test_a_kept_stepper_serves_only_an_equal_scenario():
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_5_quaternion_upright.yaml")
    first = run(sc, duration=3.0, progress=False)
    again = run(sc, duration=3.0, progress=False)
    assert again.loop is first.loop                   # built once
    assert np.array_equal(first.state, again.state)
    sc.tracker.KQ = 0.5 * sc.tracker.KQ               # changed in place
    sc.initial.position = [2.0, -1.0, 0.5]
    changed = run(sc, duration=3.0, progress=False)
    drake = run(sc, duration=3.0, progress=False, stepper="drake")
    assert changed.stepper == "compiled" and changed.loop is not first.loop
    _same_run(drake, changed)
    assert not np.array_equal(changed.state[-1], first.state[-1])


def _rows(path):
    with open(path) as f:
        return list(csv.reader(f))


def test_cli_files_are_the_same_with_either_stepper(tmp_path, capsys):
    f = ROOT / "diagrams/thesis/fig5_10_filter_upside_down.yaml"
    outs = {}
    for stepper in ("drake", None):
        out = tmp_path / (stepper or "default")
        args = ["simulate", str(f), "--out", str(out), "--no-plots", "--duration", "5"]
        assert main(args + (["--stepper", stepper] if stepper else [])) == 0
        outs[stepper or "compiled"] = out
    assert "compiled stepper" not in capsys.readouterr().err
    a, b = (json.loads((outs[k] / "summary.json").read_text()) for k in ("drake", "compiled"))
    assert (a["stepper"], b["stepper"]) == ("drake", "compiled")
    for k in ("wall_time_s", "realtime_factor", "stepper"):
        a.pop(k), b.pop(k)
    assert a == b
    assert _rows(outs["drake"] / "trajectory.csv") == _rows(outs["compiled"] / "trajectory.csv")


def test_cli_ctrl_c_on_the_compiled_stepper(tmp_path):
    f = tmp_path / "long.yaml"
    f.write_text("simulation: {log_period: 1.0}\n")
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "se3drake", "simulate", str(f), "--duration",
                          "1000000", "--out", str(out), "--no-plots", "--progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    line = ""
    while "t =" not in line and time.time() - t0 < 120:
        line = p.stderr.readline()
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr and "compiled stepper" not in stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and "Ctrl-C" in s["status_reason"]
    assert s["stepper"] == "compiled" and 0 < s["duration_s"] < 1000000


def test_api_simulate_takes_the_stepper(capsys):
    import se3drake
    a = se3drake.simulate("thesis/fig5_2_rotation_upside_down", duration=2.0,
                          stepper="drake")
    b = se3drake.simulate("thesis/fig5_2_rotation_upside_down", duration=2.0)
    assert (a.raw.stepper, b.raw.stepper) == ("drake", "compiled")
    assert np.array_equal(a.x, b.x) and a.summary["steps"] == b.summary["steps"]
    se3drake.simulate("thesis/fig3_4_path_circle_alpha3", duration=0.2, stepper="compiled")
    err = capsys.readouterr().err
    assert "compiled stepper cannot run this loop" in err and "path-following" in err


def test_attitudes_are_computed_on_first_read_and_are_rotations():
    """A RunResult's R is computed from the logged states when first read (the run does
    not pay for it) and is what the plant's own map gives: rotations to round-off,
    equal to ``plant.rotation_from_state`` row by row."""
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_6_quaternion_upside_down.yaml")
    res = run(sc, duration=2.0, progress=False)
    assert "R" not in res.__dict__ and callable(res.rotations)
    R = res.R
    assert res.rotations is None and res.R is R       # computed once, then kept
    plant = LoopRunner(sc).plant
    for k in (0, len(res.t) // 2, -1):
        assert np.array_equal(R[k], np.asarray(plant.rotation_from_state(res.state[k])))
    # |q| = 1 up to one step's drift (the projection runs at the start of every step)
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max()
    assert err < 1e-9 and np.all(np.linalg.det(R) > 0)
