"""Outputs are sacred: a user's files are never touched, a folder never mixes two runs.

The output folder is checked before the run, written through a staging folder and renamed
into place with the summary last; a run that ends early writes what it has with its status;
JSON is strict.
"""

import json
import os
import signal
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from se3drake.core import outputs
from se3drake.core import output_manifest
from se3drake.cli.app import main
from se3drake.core.errors import InputError

ROOT = Path(__file__).resolve().parents[1]


def _listing(folder):
    return sorted(p.relative_to(folder).as_posix() for p in Path(folder).rglob("*")
                  if p.is_file())


def _check_consistent(folder):
    """Either no summary, or a summary whose files all exist and whose duration is the
    trajectory's last time (one run, not a mix of two)."""
    folder = Path(folder)
    if not (folder / "summary.json").exists():
        return "no summary"
    s = json.loads((folder / "summary.json").read_text())
    for f in s["files"]:
        assert (folder / f).exists(), f
    t = np.loadtxt(folder / "trajectory.csv", delimiter=",", skiprows=1, usecols=0)
    assert float(t[-1]) == pytest.approx(s["duration_s"], rel=1e-9, abs=1e-9)
    return "complete"


def test_a_users_files_are_never_touched(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "trajectory.csv").write_text("my own data\n")
    (out / "notes.md").write_text("my notes\n")
    code = main(["simulate", "--duration", "0.2", "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 2 and "--force" in err and "notes.md" in err
    assert (out / "trajectory.csv").read_text() == "my own data\n"
    assert _listing(out) == ["notes.md", "trajectory.csv"]
    # --force: only the tool's own names are replaced, nothing else is touched.
    code = main(["simulate", "--duration", "0.2", "--out", str(out), "--no-plots", "--force"])
    assert code == 0
    assert (out / "notes.md").read_text() == "my notes\n"
    assert _check_consistent(out) == "complete"


def test_a_rerun_replaces_only_the_tools_files_and_drops_its_stale_ones(tmp_path):
    out = tmp_path / "out"
    assert main(["simulate", "--duration", "1.0", "--out", str(out)]) == 0
    first = _listing(out)
    assert "summary.json" in first and any(f.endswith(".png") for f in first)
    # The second run writes no plots: the first run's plots must not stay beside it.
    assert main(["simulate", "--duration", "0.5", "--out", str(out), "--no-plots"]) == 0
    assert _listing(out) == [output_manifest.MANIFEST, "summary.json", "trajectory.csv"]
    assert _check_consistent(out) == "complete"


def test_an_interrupted_commit_leaves_no_summary_beside_new_files(tmp_path, monkeypatch):
    """A crash between two renames: the old summary is gone, so the folder never shows
    the previous run's summary beside this run's trajectory."""
    out = tmp_path / "out"
    assert main(["simulate", "--duration", "1.0", "--out", str(out), "--no-plots"]) == 0
    real = os.replace
    calls = []

    def failing_replace(a, b):
        calls.append(b)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(a, b)

    monkeypatch.setattr(outputs.os, "replace", failing_replace)
    with pytest.raises(KeyboardInterrupt):
        from se3drake.scenarios.tracking import load_scenario
        from se3drake.run.simulate import run
        from se3drake.reports.run_outputs import write_outputs
        write_outputs(run(load_scenario(None), duration=0.5), out, plots=False)
    monkeypatch.setattr(outputs.os, "replace", real)
    assert _check_consistent(out) == "no summary"
    assert not [p for p in out.iterdir() if p.name.startswith(".se3drake-staging")]


def test_killed_mid_run_or_mid_write_the_folder_is_consistent(tmp_path):
    """SIGKILL at several moments of a run that writes into a folder holding an earlier
    run of another duration: every time, one complete run or no summary."""
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    subprocess.run([sys.executable, "-m", "se3drake", "simulate", "--duration", "1.0",
                    "--out", str(out)], check=True, capture_output=True, env=env, timeout=300)
    # the kills run side by side, each on its own copy of the folder (a kill at 1 s
    # lands in start-up, at 3-5 s in the run or in the writing)
    delays = (1.0, 3.0, 4.0, 5.0)
    folders = [tmp_path / f"out{i}" for i in range(len(delays))]
    for f in folders:
        shutil.copytree(out, f, symlinks=True)
    procs = [subprocess.Popen([sys.executable, "-m", "se3drake", "simulate", "--duration",
                               "3.0", "--out", str(f)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env=env) for f in folders]
    t0 = time.monotonic()
    for p, delay in zip(procs, delays):
        time.sleep(max(0.0, t0 + delay - time.monotonic()))
        p.kill()
        p.wait(timeout=60)
    seen = {_check_consistent(f) for f in folders}
    assert seen <= {"complete", "no summary"}


def test_ctrl_c_writes_what_the_run_has_with_status_interrupted(tmp_path):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "se3drake", "simulate", "--duration",
                          "100000", "--out", str(out), "--no-plots", "--progress",
                          "--backend", "diagram"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # wait for the first progress line: the run is integrating
    t0 = time.time()
    line = ""
    while "t =" not in line and time.time() - t0 < 120:
        line = p.stderr.readline()
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and "Ctrl-C" in s["status_reason"]
    assert 0 < s["duration_s"] < 100000
    assert _check_consistent(out) == "complete"


def test_json_is_strict():
    text = outputs.strict_json({"a": float("inf"), "b": [1.0, float("nan")],
                                "c": {"d": np.float64("-inf")}, "e": 2})
    data = json.loads(text)          # no NaN or Infinity in the text
    assert "Infinity" not in text and "NaN" not in text
    assert data["a"] is None and data["b"] == [1.0, None] and data["c"]["d"] is None
    assert set(data["null_values"]) == {"a", "b[1]", "c.d"}
    assert "not finite" in data["null_values"]["a"]


def test_out_is_checked_before_the_run(tmp_path, monkeypatch):
    """A folder that cannot be written is an error in the first second, not after the run."""
    from se3drake.run import simulate
    ran = []
    monkeypatch.setattr(simulate, "run", lambda *a, **k: ran.append(1))
    f = tmp_path / "a_file"
    f.write_text("x")
    for bad in ("", str(f), str(f / "under")):
        with pytest.raises(InputError):
            outputs.prepare(bad)
    assert main(["simulate", "--out", str(f)]) == 2
    assert not ran
    if os.geteuid() != 0:            # root can write anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(InputError, match="writable|cannot"):
            outputs.prepare(ro / "sub")


@pytest.mark.parametrize("verb", ["reproduce", "benchmark"])
def test_single_file_reports_never_replace_a_users_file(verb, tmp_path, capsys):
    """`se3drake reproduce --out notes.md` on a user's file: refused before any work."""
    mine = tmp_path / "notes.md"
    mine.write_text("# my notes\n")
    assert main([verb, "--out", str(mine)]) == 2
    err = capsys.readouterr().err
    assert "--force" in err and "Traceback" not in err
    assert mine.read_text() == "# my notes\n"
    assert main([verb, "--out", str(tmp_path)]) == 2          # a folder
