"""``se3drake montecarlo`` is reliable (issue 11).

* bad options are one line naming the option and the value, exit code 2, no traceback,
  and nothing is written;
* --out: a folder holding a user's files is refused without --force and, with it, the
  user's files are never touched; a second run replaces the tool's previous replay
  files but not a user's ``failures/my_notes.yaml``;
* workers are capped at the CPUs and the samples (--oversubscribe lifts the CPUs);
* the samples are drawn lazily, in chunks, from the same random stream as the eager
  draw (the report of record stays reproducible);
* each sample has a wall-clock budget and a divergence check: a sample past them is a
  result (not converged, with its reason), not a hang;
* Ctrl-C, to the parent or to the whole process group, stops the pool promptly and
  keeps the finished samples: exit code 130 and ``"status": "interrupted"``.
"""

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from se3drake.studies import montecarlo as mc
from se3drake.studies import montecarlo_sampling
from se3drake.cli.app import main as cli_main
from se3drake.cli.montecarlo_command import settle_workers
from se3drake.reports.montecarlo_report import write_report
from se3drake.core.output_manifest import MANIFEST
from se3drake.scenarios.tracking import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SHORT = ROOT / "diagrams/montecarlo/quaternion_short_way.yaml"
RECORD = ROOT / "analysis/montecarlo/quaternion/montecarlo.json"
QUATERNION = ROOT / "diagrams/thesis/fig5_5_quaternion_upright.yaml"
#: one duration for the in-process runs, so they share one cached diagram.
QUICK = "0.3"


def _strict(text):
    """JSON text parsed without accepting NaN / Infinity."""
    def refuse(c):
        raise ValueError(f"not strict JSON: {c}")
    return json.loads(text, parse_constant=refuse)


def _mc(out, *extra):
    return ["montecarlo", str(SHORT), "--duration", QUICK, "--workers", "1",
            "--out", str(out), *extra]


# --------------------------------------------------------------------------
# Options
# --------------------------------------------------------------------------
BAD = [
    (["--samples", "0"], "--samples"),
    (["--samples", "-5"], "--samples"),
    (["--seed", "-1"], "--seed"),
    (["--seed", str(2 ** 32)], "--seed"),
    (["--duration", "-1"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "inf"], "--duration"),
    (["--position-range", "-1"], "--position-range"),
    (["--position-range", "nan"], "--position-range"),
    (["--velocity-range", "inf"], "--velocity-range"),
    (["--rate-range", "-0.5"], "--rate-range"),
    (["--workers", "0"], "--workers"),
    (["--workers", "-2"], "--workers"),
    (["--max-wall-time", "0"], "--max-wall-time"),
    (["--max-wall-time", "nan"], "--max-wall-time"),
]


def test_bad_options_are_input_errors_and_nothing_is_written(tmp_path, capsys):
    out = tmp_path / "mc"
    for opts, option in BAD:
        argv = ["montecarlo", str(SHORT), "--samples", "3", "--out", str(out)] + opts
        rc = cli_main(argv)
        err = capsys.readouterr().err
        assert rc == 2, (opts, err)
        assert option in err and opts[-1] in err, (opts, err)
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        assert not out.exists(), opts                 # refused before --out is made
    # the ceiling of the samples, and the variable that lifts it
    os.environ["SE3DRAKE_MAX_SAMPLES"] = "10"
    try:
        assert cli_main(["montecarlo", str(SHORT), "--samples", "11", "--out", str(out)]) == 2
    finally:
        del os.environ["SE3DRAKE_MAX_SAMPLES"]
    err = capsys.readouterr().err
    assert "--samples 11" in err and "SE3DRAKE_MAX_SAMPLES" in err
    # a non-integer is argparse's error (exit 2, the option named)
    with pytest.raises(SystemExit) as e:
        cli_main(["montecarlo", str(SHORT), "--samples", "3", "--seed", "1.5"])
    assert e.value.code == 2 and "--seed" in capsys.readouterr().err
    # a missing scenario, a non-quaternion loop with --compare-unwinding
    assert cli_main(["montecarlo", str(tmp_path / "nope.yaml"), "--samples", "2",
                     "--out", str(out)]) == 2
    assert "nope.yaml" in capsys.readouterr().err
    assert cli_main(["montecarlo", str(ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"),
                     "--samples", "2", "--compare-unwinding", "--out", str(out)]) == 2
    assert "--compare-unwinding" in capsys.readouterr().err
    # --out that is a file
    f = tmp_path / "file"
    f.write_text("x")
    assert cli_main(["montecarlo", str(SHORT), "--samples", "2", "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err and f.read_text() == "x"
    assert not out.exists()


def test_bad_option_in_a_subprocess_prints_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "se3drake", "montecarlo", str(SHORT),
                        "--samples", "4", "--seed", "-3", "--out", str(tmp_path / "mc")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "--seed" in r.stderr and "-3" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and r.stdout == ""
    assert not (tmp_path / "mc").exists()


# --------------------------------------------------------------------------
# --out
# --------------------------------------------------------------------------
def test_user_files_are_never_touched(tmp_path, capsys):
    out = tmp_path / "mc"
    (out / "failures").mkdir(parents=True)
    mine = {"notes.txt": "my notes\n", "failures/my_notes.yaml": "mine: true\n",
            # named like a replay file, but the tool did not write it (the old
            # write_failures deleted every failures/sample_*.yaml)
            "failures/sample_09999.yaml": "# my own replay\n"}
    for name, text in mine.items():
        (out / name).write_text(text)

    def untouched():
        for name, text in mine.items():
            assert (out / name).read_text() == text, name

    # refused without --force, before any sample runs
    assert cli_main(_mc(out, "--samples", "3")) == 2
    err = capsys.readouterr().err
    assert "--force" in err and "notes.txt" in err
    untouched()
    assert not (out / "montecarlo.json").exists() and not (out / MANIFEST).exists()

    # with --force: written, the user's files still untouched (0.3 s: nothing converges)
    assert cli_main(_mc(out, "--samples", "3", "--force")) == 0
    capsys.readouterr()
    untouched()
    data = _strict((out / "montecarlo.json").read_text())
    assert data["status"] == "completed" and data["samples"] == 3
    assert len(data["failures"]) == 3
    own = json.loads((out / MANIFEST).read_text())["files"]
    assert "failures/sample_00002.yaml" in own and "montecarlo.json" in own
    assert not set(mine) & set(own)
    assert (out / "failures/sample_00000.yaml").read_text().startswith("# Monte Carlo failure")

    # a second run: the tool's previous replay files go, the user's stay
    assert cli_main(_mc(out, "--samples", "1", "--force")) == 0
    capsys.readouterr()
    untouched()
    data = _strict((out / "montecarlo.json").read_text())
    assert data["samples"] == 1
    left = sorted(p.name for p in (out / "failures").iterdir())
    assert left == ["my_notes.yaml", "sample_00000.yaml", "sample_09999.yaml"], left
    assert not list(out.glob(".se3drake-staging-*"))


def test_second_run_replaces_only_the_tools_replay_files(tmp_path, capsys):
    out = tmp_path / "mc"
    assert cli_main(_mc(out, "--samples", "3")) == 0
    capsys.readouterr()
    assert len(list((out / "failures").glob("sample_*.yaml"))) == 3
    (out / "failures/my_notes.yaml").write_text("keep me\n")
    # the folder now holds a user's file: a rerun needs --force, and keeps it
    assert cli_main(_mc(out, "--samples", "2")) == 2
    assert "my_notes.yaml" in capsys.readouterr().err
    assert cli_main(_mc(out, "--samples", "2", "--force")) == 0
    capsys.readouterr()
    assert sorted(p.name for p in (out / "failures").iterdir()) == \
        ["my_notes.yaml", "sample_00000.yaml", "sample_00001.yaml"]
    assert (out / "failures/my_notes.yaml").read_text() == "keep me\n"
    assert _strict((out / "montecarlo.json").read_text())["samples"] == 2


def test_montecarlo_json_is_strict(tmp_path):
    sc = load_scenario(SHORT)
    res = mc.run_montecarlo(sc, 1, seed=0, workers=1, duration=float(QUICK), progress=False)
    res["results"][0]["rss_mb"] = float("nan")
    res["wall_time_s"] = float("inf")
    write_report(res, tmp_path / "mc", sc)
    data = _strict((tmp_path / "mc/montecarlo.json").read_text())
    assert data["results"][0]["rss_mb"] is None and data["wall_time_s"] is None
    assert set(data["null_values"]) == {"results[0].rss_mb", "wall_time_s"}
    assert data["files"][-1] == "montecarlo.json"


# --------------------------------------------------------------------------
# Workers
# --------------------------------------------------------------------------
def test_workers_are_capped(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SE3DRAKE_MAX_WORKERS", "1")     # this machine has 1 CPU
    out = tmp_path / "mc"
    argv = _mc(out, "--samples", "2")
    argv[argv.index("--workers") + 1] = "4"
    assert cli_main(argv) == 0
    cap = capsys.readouterr()
    assert "--workers 4 capped at 1" in cap.err and "--oversubscribe" in cap.err
    assert json.loads(cap.out)["workers"] == 1
    data = _strict((out / "montecarlo.json").read_text())
    assert data["workers"] == 1 and data["executor"] == "serial (in-process)"
    # --oversubscribe lifts the CPUs, never the samples; no --workers: no notice
    assert settle_workers(4, 3, oversubscribe=True) == (3, "--workers 4 capped at 3: "
                                                           "3 samples")
    assert settle_workers(3, 100, oversubscribe=True) == (3, None)
    assert settle_workers(None, 100)[0] == 1 and settle_workers(None, 100)[1] is None
    monkeypatch.setenv("SE3DRAKE_MAX_WORKERS", "6")
    assert settle_workers(8, 100) == (6, "--workers 8 capped at 6: 6 CPUs "
                                         "(--oversubscribe allows more)")
    assert settle_workers(None, 2)[0] == min(2, os.cpu_count())


# --------------------------------------------------------------------------
# Lazy draws
# --------------------------------------------------------------------------
def test_lazy_draw_is_the_eager_draw():
    sc = load_scenario(QUATERNION)
    sc.target_position = [1.0, -2.0, 3.0]
    eager = montecarlo_sampling.draw_initial_conditions(sc, 2500, 17, position_range=1.5, velocity_range=0.5,
                                       rate_range=2.0)
    blocks = montecarlo_sampling.iter_initial_conditions(sc, 2500, 17, position_range=1.5, velocity_range=0.5,
                                        rate_range=2.0, chunk=1000)
    first = next(blocks)                      # one block drawn, not 2500 samples
    assert len(first) == 1000
    rest = list(blocks)
    assert [len(b) for b in rest] == [1000, 500]
    assert first + rest[0] + rest[1] == eager                  # the same stream, exactly
    # the chunk default is the SAMPLE_CHUNK ceiling
    assert [len(b) for b in montecarlo_sampling.iter_initial_conditions(sc, 1001, 17)] == [1000, 1]
    # the tasks take their samples block by block, as they are needed
    drawn = []

    def logged():
        for i, b in enumerate(montecarlo_sampling.iter_initial_conditions(sc, 25, 3, chunk=10)):
            drawn.append(i)
            yield b
    tasks = mc._tasks(logged(), 4)
    assert [ic["index"] for ic in next(tasks)] == [0, 1, 2, 3] and drawn == [0]
    assert [ic["index"] for t in tasks for ic in t] == list(range(4, 25))
    assert drawn == [0, 1, 2]


def test_the_report_of_record_stays_reproducible():
    """The committed study (seed 1, 200 samples) has its failures' initial states drawn
    again by the lazy draw."""
    data = json.loads(RECORD.read_text())
    sc = load_scenario(QUATERNION)
    lazy = [ic for b in montecarlo_sampling.iter_initial_conditions(
        sc, data["samples"], data["seed"], data["position_range_m"],
        data["velocity_range_mps"], data["rate_range_radps"], chunk=64) for ic in b]
    assert data["failures"]
    for f in data["failures"]:
        ic = lazy[f["index"]]
        for k in ("position", "velocity", "quaternion", "attitude", "angular_velocity"):
            assert ic[k] == f[k], (f["index"], k)


# --------------------------------------------------------------------------
# A sample's budget, divergence, a raising sample
# --------------------------------------------------------------------------
def test_a_sample_past_its_budget_or_diverging_is_a_result():
    sc = load_scenario(SHORT)
    t0 = time.perf_counter()
    res = mc.run_montecarlo(sc, 2, seed=0, workers=1, duration=5000.0, max_wall_time=0.05,
                            progress=False)
    assert time.perf_counter() - t0 < 20
    assert res["status"] == "completed" and res["budget_exceeded"] == 2
    assert res["converged"] == 0 and res["raised"] == 0 and res["max_wall_time_s"] == 0.05
    for r, f in zip(res["results"], res["failures"]):
        assert r["status"] == "stopped" and r["t_end_s"] < 5000.0
        assert "wall-clock budget" in f["reason"] and f["status"] == "stopped"
    # divergence: a bound of 1.01 m from a start at xbar with a fast initial velocity
    sc.simulation.divergence_factor = 1.01
    res = mc.run_montecarlo(sc, 2, seed=0, workers=1, duration=5.0, position_range=0.0,
                            velocity_range=5.0, progress=False)
    assert res["diverged"] == 2 and res["converged"] == 0 and res["raised"] == 0
    assert all(r["status"] == "diverged" and r["t_end_s"] < 5.0 for r in res["results"])
    assert all("divergence bound" in f["reason"] for f in res["failures"])
    # an exception in a run is "raised", as before
    res = mc.run_montecarlo(load_scenario(SHORT), 1, seed=0, workers=1, duration=1.0,
                            max_steps=5, progress=False)
    assert res["raised"] == 1 and res["results"][0]["status"] == "raised"
    assert res["sample_status"] == {"completed": 0, "stopped": 0, "diverged": 0, "raised": 1}


# --------------------------------------------------------------------------
# Ctrl-C
# --------------------------------------------------------------------------
def _interrupt(tmp_path, group: bool):
    """Start a 40-sample study on 2 workers, wait until the progress shows finished
    samples, send SIGINT (to the process group, or to the parent only)."""
    out = tmp_path / "mc"
    p = subprocess.Popen([sys.executable, "-m", "se3drake", "montecarlo", str(SHORT),
                          "--samples", "40", "--workers", "2", "--oversubscribe",
                          "--duration", "200", "--progress", "--out", str(out),
                          "--stepper", "drake"],  # samples long enough to interrupt
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                         start_new_session=True)
    err = bytearray()
    reader = threading.Thread(target=lambda: [err.extend(b) for b in iter(
        lambda: p.stderr.read1(4096), b"")], daemon=True)
    reader.start()
    seen, t0 = 0, time.monotonic()
    try:
        while time.monotonic() - t0 < 90 and p.poll() is None:
            counts = re.findall(rb"(\d+)/40", bytes(err))
            seen = int(counts[-1]) if counts else 0
            if seen > 0:
                break
            time.sleep(0.1)
        assert 0 < seen < 40, bytes(err).decode()[-2000:]
        t1 = time.monotonic()
        if group:
            os.killpg(p.pid, signal.SIGINT)
        else:
            os.kill(p.pid, signal.SIGINT)
        rc = p.wait(timeout=30)
        stopped_in = time.monotonic() - t1
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    reader.join(5)
    stdout = p.stdout.read()
    p.stdout.close()             # an unclosed pipe is a ResourceWarning, an error here
    if not reader.is_alive():
        p.stderr.close()
    text = bytes(err).decode(errors="replace")
    assert rc == 130, text[-2000:]
    assert stopped_in < 15, stopped_in
    assert "Traceback" not in text
    data = _strict((out / "montecarlo.json").read_text())
    assert data["status"] == "interrupted" and "Ctrl-C" in data["status_reason"]
    assert seen <= data["finished_samples"] == data["samples"] < 40
    assert data["requested_samples"] == 40 and len(data["results"]) == data["samples"]
    assert "interrupted" in (out / "montecarlo.md").read_text()
    shown = json.loads(stdout.decode())
    assert shown["status"] == "interrupted"
    # no worker is left behind (the session holds the parent and its workers only)
    deadline = time.monotonic() + 5
    while True:
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            break
        assert time.monotonic() < deadline, "worker processes outlived the study"
        time.sleep(0.1)
    return data


def test_ctrl_c_to_the_process_group_keeps_the_finished_samples(tmp_path):
    _interrupt(tmp_path, group=True)


def test_ctrl_c_to_the_parent_keeps_the_finished_samples(tmp_path):
    _interrupt(tmp_path, group=False)
