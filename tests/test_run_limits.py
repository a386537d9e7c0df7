"""No run hangs without a bound or progress, and divergence is reported.

Budgets (wall clock, steps) stop a runaway run with ``"status": "stopped"``; a run whose
position error grows past ``divergence_factor`` times its initial distance stops with
``"status": "diverged"`` (exit code 4) unless the scenario asks to run on; a long run shows
progress.  The ceilings on durations and buffers are input errors (exit code 2).
"""

import io
import json
from pathlib import Path

import pytest

from se3drake.cli.app import main
from se3drake.core.errors import EXIT_BUDGET, EXIT_DIVERGED, InputError
from se3drake.scenarios.tracking import load_scenario
from se3drake.run.simulate import run

ROOT = Path(__file__).resolve().parents[1]


def _falling_quadrotor(tmp_path, extra=""):
    """The quadrotor of diagrams/quadrotor_hover.yaml with motors too weak to hover
    (max motor torque 0.01 N m): it cannot hold its weight and falls for ever."""
    text = (ROOT / "diagrams/quadrotor_hover.yaml").read_text()
    import re
    text = re.sub(r"max_motor_torque: [0-9.e-]+", "max_motor_torque: 0.01", text)
    f = tmp_path / "falling.yaml"
    f.write_text(text + extra)
    return f


def test_a_diverging_run_stops_with_status_diverged(tmp_path, capsys):
    f = _falling_quadrotor(tmp_path)
    out = tmp_path / "out"
    code = main(["simulate", str(f), "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err
    assert code == EXIT_DIVERGED, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "diverged" and s["reached_target"] is False
    assert "divergence bound" in s["status_reason"]
    sc = load_scenario(f)
    d0 = sum((a - b) ** 2 for a, b in zip(sc.initial.position, sc.target_position)) ** 0.5
    # stopped just past the bound, long before the requested duration
    assert 100 * d0 < s["final_position_error_m"] < 110 * d0
    assert s["duration_s"] < s["requested_duration_s"]
    assert "diverged" in err and "Traceback" not in err


def test_a_scenario_may_ask_to_run_on_past_divergence(tmp_path):
    sc = load_scenario(_falling_quadrotor(tmp_path))
    sc.simulation.stop_on_divergence = False
    res = run(sc, duration=8.0, partial=True, progress=False)
    assert res.status == "completed" and res.t[-1] == pytest.approx(8.0)
    assert res.diverged_at is not None and res.diverged_at < 8.0
    assert "divergence bound" in res.status_reason


def test_a_converging_run_reaches_its_target():
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_1_rotation_upright.yaml")
    from se3drake.run.summary import summarize
    s = summarize(run(sc, partial=True, progress=False))
    assert s["status"] == "completed" and s["reached_target"] is True
    assert s["final_position_error_m"] <= s["target_tolerance_m"]


def test_wall_clock_budget_stops_a_runaway_run_with_progress(tmp_path, capsys):
    """1e6 rad/s initial rates make the loop stiff: progress is shown and the budget stops
    it (status stopped, exit code 5), instead of a run that looks hung."""
    f = tmp_path / "spin.yaml"
    f.write_text("initial: {angular_velocity: [1.0e6, 0.0, 0.0]}\n")
    out = tmp_path / "out"
    code = main(["simulate", str(f), "--out", str(out), "--no-plots", "--max-wall-time",
                 "2.5", "--backend", "diagram"])
    err = capsys.readouterr().err
    assert code == EXIT_BUDGET
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "stopped" and "wall-clock budget of 2.5 s" in s["status_reason"]
    assert s["duration_s"] < 1.0
    assert "wall" in err and "steps" in err          # the progress line


def test_step_budget():
    sc = load_scenario(None)
    sc.simulation.max_steps = 200
    res = run(sc, duration=20.0, partial=True, progress=False)
    assert res.status == "stopped" and res.budget
    assert "step budget of 200 steps" in res.status_reason
    with pytest.raises(Exception, match="step budget"):
        run(sc, duration=20.0, progress=False)


def test_progress_is_shown_on_runs_longer_than_a_few_seconds(monkeypatch):
    from se3drake.run import watch
    monkeypatch.setattr(watch, "PROGRESS_AFTER_S", 0.0)
    stream = io.StringIO()
    run(load_scenario(None), duration=2.0, stream=stream)
    assert "t =" in stream.getvalue() and "%" in stream.getvalue()


@pytest.mark.parametrize("text,needle", [
    ("simulation: {duration: 1.0e9}\n", "ceiling"),
    ("simulation: {duration: 100.0, log_period: 1.0e-7}\n", "SE3DRAKE_MAX_EVENTS"),
    ("sample_and_hold: {period: 1.0e-9, delay: 0.2}\n", "SE3DRAKE_MAX_BUFFER"),
    ("disturbance: {period: 1.0e-8}\n", "SE3DRAKE_MAX_EVENTS"),
])
def test_ceilings_are_input_errors_naming_the_override(text, needle, tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text(text)
    with pytest.raises(InputError, match=needle):
        load_scenario(f)


def test_a_ceiling_is_overridable(tmp_path, monkeypatch):
    f = tmp_path / "s.yaml"
    f.write_text("simulation: {duration: 2.0e6}\n")
    with pytest.raises(InputError):
        load_scenario(f)
    monkeypatch.setenv("SE3DRAKE_MAX_DURATION", "1e7")
    assert load_scenario(f).simulation.duration == 2.0e6
