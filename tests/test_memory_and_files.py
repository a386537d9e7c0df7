"""Memory is bounded like time, long phases show progress, special files are refused.

* The samples a run logs are bounded by a byte budget (``SE3DRAKE_MAX_LOG_MEMORY``,
  ``simulation.max_log_memory``): past it the run stops (``"status": "stopped"``, exit 5)
  with a reason naming the budget and how to raise it, and writes what it logged.  The
  formation and path-following kinds share the watch, so the budget.
* Building a formation and compiling the loop show progress lines (forced here).
* A scenario or vehicle file that is not a regular file (a FIFO would block the read for
  ever, /dev/zero never ends) is refused before it is opened, and a file past
  ``SE3DRAKE_MAX_FILE_SIZE`` is refused with a bounded read: exit 2, the path named.
"""

import json
import os
import re
import signal
from pathlib import Path

import pytest

from se3drake.cli.app import main
from se3drake.core.errors import EXIT_BUDGET, EXIT_INPUT

ROOT = Path(__file__).resolve().parents[1]
FIG5_2 = ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"


@pytest.fixture
def no_hang():
    """Fail instead of blocking the suite (a FIFO opened for reading waits for a writer)."""
    def fail(signum, frame):
        raise AssertionError("timed out: the file was opened and read")
    old = signal.signal(signal.SIGALRM, fail)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def _stiff(tmp_path, extra=""):
    """Figure 5.2 with K_R = 1e12: the integrator takes tiny steps for ever."""
    text = FIG5_2.read_text().replace("KR: 200.0", "KR: 1.0e12")
    assert "KR: 1.0e12" in text
    f = tmp_path / "stiff.yaml"
    f.write_text(text + extra)
    return f


def _csv_rows(path):
    return len(path.read_text().splitlines()) - 1


# -- 1. memory bounded like time -----------------------------------------------------------

def test_a_stiff_run_stops_at_the_log_memory_budget_and_writes_its_log(tmp_path, capsys,
                                                                       monkeypatch):
    monkeypatch.setenv("SE3DRAKE_MAX_LOG_MEMORY", "30000")
    out = tmp_path / "out"
    code = main(["simulate", str(_stiff(tmp_path)), "--out", str(out), "--no-plots",
                 "--backend", "diagram"])
    err = capsys.readouterr().err
    assert code == EXIT_BUDGET, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "stopped"
    reason = s["status_reason"]
    assert "log-memory budget" in reason and "SE3DRAKE_MAX_LOG_MEMORY" in reason
    assert "log_period" in reason                       # the other way out
    assert "Traceback" not in err and "log-memory budget" in err
    # the rows logged so far are written, and they are what the budget allows
    rows = _csv_rows(out / "trajectory.csv")
    row_bytes = int(re.search(r"rows of (\d+) bytes", reason).group(1))
    assert rows >= 2
    assert 30000 < rows * row_bytes <= 30000 + 70 * row_bytes      # checked every 64 steps
    assert s["duration_s"] < 1e-3 < s["requested_duration_s"]


def test_the_budget_is_a_simulation_key_within_the_ceiling(tmp_path, capsys):
    out = tmp_path / "out"
    f = _stiff(tmp_path, "  max_log_memory: 20000\n")
    code = main(["simulate", str(f), "--out", str(out), "--no-plots", "--backend", "diagram"])
    assert code == EXIT_BUDGET
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "stopped" and "simulation.max_log_memory" in s["status_reason"]
    capsys.readouterr()
    for value, needle in (("1.0e15", "SE3DRAKE_MAX_LOG_MEMORY"), ("-5.0", "> 0"),
                          (".nan", "finite")):
        g = tmp_path / f"bad{value}.yaml"
        g.write_text(f"simulation: {{max_log_memory: {value}}}\n")
        o = tmp_path / f"o{value}"
        assert main(["simulate", str(g), "--out", str(o)]) == EXIT_INPUT
        err = capsys.readouterr().err
        assert "simulation.max_log_memory" in err and needle in err, err
        assert len(err.strip().splitlines()) == 1 and not o.exists()


def test_a_malformed_ceiling_is_an_input_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SE3DRAKE_MAX_LOG_MEMORY", "lots")
    out = tmp_path / "out"
    assert main(["simulate", str(FIG5_2), "--out", str(out)]) == EXIT_INPUT
    assert "SE3DRAKE_MAX_LOG_MEMORY" in capsys.readouterr().err and not out.exists()


def test_the_default_budget_leaves_an_ordinary_run_alone():
    from se3drake.core.limits import limit
    from se3drake.scenarios.tracking import load_scenario
    from se3drake.run.simulate import run
    assert limit("MAX_LOG_MEMORY") == 128 * 2 ** 20
    res = run(load_scenario(FIG5_2), duration=0.3, backend="diagram", partial=True,
              progress=False)
    assert res.status == "completed" and not res.budget


def test_formations_and_path_following_share_the_budget(monkeypatch):
    monkeypatch.setenv("SE3DRAKE_MAX_LOG_MEMORY", "20000")
    from se3drake.scenarios import formation as fs
    from se3drake.run import formation_run
    sc = fs.load_formation(ROOT / "diagrams/formation/square_consensus.yaml")
    graph, law = fs.validate_formation(sc, duration=5.0)
    res = formation_run.run_formation(sc, duration=5.0, backend="diagram", progress=False,
                           graph=graph, law=law)
    assert res.status == "stopped" and res.budget
    assert "log-memory budget" in res.status_reason and len(res.t) >= 2
    assert res.t[-1] < 5.0

    from se3drake.scenarios.path import load_path_scenario
    from se3drake.run.path_run import run_path_scenario
    monkeypatch.setenv("SE3DRAKE_MAX_LOG_MEMORY", "3000")     # it logs every 0.05 s
    ps = load_path_scenario(ROOT / "diagrams/thesis/fig3_4_path_circle_alpha3.yaml")
    pres = run_path_scenario(ps, duration=5.0, backend="diagram", partial=True,
                             progress=False)
    assert pres.status == "stopped" and pres.budget
    assert "SE3DRAKE_MAX_LOG_MEMORY" in pres.status_reason and pres.t[-1] < 5.0


# -- 2. progress on the long phases before the run -------------------------------------------

def test_building_a_formation_shows_progress_when_asked(capsys):
    from se3drake.scenarios import formation as fs
    from se3drake.run import formation_run
    sc = fs.load_formation(ROOT / "diagrams/formation/square_consensus.yaml")
    graph, law = fs.validate_formation(sc)
    formation_run.FormationRunner(sc, graph, law, backend="diagram", progress=True)
    err = capsys.readouterr().err
    assert "building formation: vehicle 1/4" in err and "4/4 built" in err
    formation_run.FormationRunner(sc, graph, law, backend="diagram", progress=False)
    formation_run.FormationRunner(sc, graph, law, backend="diagram")       # quick: nothing shown
    assert capsys.readouterr().err == ""


def test_formation_progress_is_throttled_after_the_threshold(monkeypatch):
    import io
    from se3drake.core import progress as watch
    from se3drake.run import formation_run
    from se3drake.scenarios import formation as fs
    sc = fs.load_formation(ROOT / "diagrams/formation/square_consensus.yaml")
    graph, law = fs.validate_formation(sc)
    monkeypatch.setattr(watch, "PROGRESS_AFTER_S", 0.0)
    monkeypatch.setattr(watch, "PHASE_EVERY_S", 0.0)
    stream = io.StringIO()
    formation_run.make_builder(sc, graph, law, progress=None, stream=stream)()
    lines = stream.getvalue().splitlines()
    assert [ln for ln in lines if "vehicle 3/4 (wiring)" in ln], lines
    monkeypatch.setattr(watch, "PHASE_EVERY_S", 1e9)      # at most one line per interval
    stream = io.StringIO()
    formation_run.make_builder(sc, graph, law, progress=None, stream=stream)()
    assert len(stream.getvalue().splitlines()) == 2        # the first line and the last


def test_a_long_c_compilation_shows_progress(tmp_path, monkeypatch, capsys):
    from se3drake.run import compiled_build as compiled
    cc = compiled.c_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    slow = tmp_path / "slow-cc"
    slow.write_text(f"#!/bin/sh\nsleep 0.6\nexec {cc} \"$@\"\n")
    slow.chmod(0o755)
    monkeypatch.setenv("CC", str(slow))
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path / "cache"))
    src = "int f(const double* z, double* y, double* g) { return 0; }\n"
    assert compiled.build_library(src, progress=True) is not None
    err = capsys.readouterr().err
    assert "compiling the loop:" in err and "generated C with slow-cc" in err
    assert compiled.build_library(src + "\n", progress=False) is not None
    assert capsys.readouterr().err == ""


# -- 3. special files refused before reading --------------------------------------------------

def _special_files(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    folder = tmp_path / "folder.yaml"
    folder.mkdir()
    big = tmp_path / "big.yaml"
    with open(big, "wb") as f:
        f.truncate(20_000_000)
    return {"fifo": (fifo, "FIFO"), "dev_zero": (Path("/dev/zero"), "character device"),
            "dev_null": (Path("/dev/null"), "character device"),
            "folder": (folder, "folder"), "20MB": (big, "SE3DRAKE_MAX_FILE_SIZE")}


@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "dev_null", "folder", "20MB"])
def test_a_special_or_huge_scenario_file_is_refused_before_reading(kind, tmp_path, capsys,
                                                                   no_hang):
    path, what = _special_files(tmp_path)[kind]
    out = tmp_path / "out"
    code = main(["simulate", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == EXIT_INPUT, err
    assert str(path) in err and what in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("verb", [["montecarlo", "{}", "--samples", "2"],
                                  ["show-scenario", "{}"], ["compare", "{}", "{}"]])
def test_every_verb_refuses_a_fifo(verb, tmp_path, capsys, no_hang):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    argv = [a.format(fifo) for a in verb]
    if verb[0] != "show-scenario":
        argv += ["--out", str(tmp_path / "out")]
    assert main(argv) == EXIT_INPUT
    err = capsys.readouterr().err
    assert str(fifo) in err and "FIFO" in err, err


@pytest.mark.parametrize("kind", ["fifo", "20MB"])
def test_a_special_or_huge_vehicle_file_is_refused(kind, tmp_path, capsys, no_hang):
    path, what = _special_files(tmp_path)[kind]
    for text in (f"vehicle: {path.name}\n",
                 # a formation's member: the same vehicle files
                 (ROOT / "diagrams/formation/square_consensus.yaml").read_text().replace(
                     "  vehicle: {mass: 2.0, inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, "
                     "0.0], [0.0, 0.0, 1.2416]]}", f"  vehicle: {path.name}")):
        assert path.name in text
        f = tmp_path / "s.yaml"
        f.write_text(text)
        out = tmp_path / "out"
        assert main(["simulate", str(f), "--out", str(out)]) == EXIT_INPUT
        err = capsys.readouterr().err
        assert path.name in err and what in err, err
        assert "Traceback" not in err and not out.exists()


def test_the_size_is_capped_by_a_bounded_read_not_by_stat(monkeypatch):
    """/proc files say size 0; the read itself stops past the ceiling."""
    from se3drake.core.errors import InputError
    from se3drake.scenarios.validation import read_file_bytes
    proc = Path("/proc/self/status")
    if not proc.exists() or proc.stat().st_size != 0:
        pytest.skip("no /proc")
    assert len(read_file_bytes(proc)) > 200
    monkeypatch.setenv("SE3DRAKE_MAX_FILE_SIZE", "100")
    with pytest.raises(InputError, match=r"/proc/self/status: is more than 100 bytes"):
        read_file_bytes(proc)
