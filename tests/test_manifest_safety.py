"""The manifest is never trusted for paths, nothing outside ``--out`` is ever touched.

A ``.se3drake-files.json`` planted in an output folder (``../victim.txt``, an absolute
path, ``sub/../../victim.txt``, a symlink, a path through a symlinked sub-folder) is
refused before any work; a corrupt one counts as a foreign file; nothing is written
through a symlinked sub-folder; ``--out`` under ``/proc``, ``/sys`` or ``/dev`` is an
input error; a relative ``reproduce``/``benchmark --out`` is relative to the current
folder.
"""

import hashlib
import json
import os
from pathlib import Path

import pytest

from se3drake.core import outputs
from se3drake.core import output_manifest
from se3drake.core import files as outputs_files
from se3drake.cli.app import main
from se3drake.core.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
SIM = ["simulate", "--duration", "0.2", "--no-plots"]


def _snapshot(folder, skip=None):
    """{relative path: sha256 (or the link's target)} of everything under ``folder``,
    ``skip`` (a sub-folder) left out; symlinks are recorded, never followed."""
    folder = Path(folder)
    snap = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        d = Path(dirpath)
        if skip is not None and (d == skip or skip in d.parents):
            continue
        for name in dirnames + filenames:
            p = d / name
            rel = p.relative_to(folder).as_posix()
            if skip is not None and (p == skip or skip in p.parents):
                continue
            if p.is_symlink():
                snap[rel] = "link -> " + os.readlink(p)
            elif p.is_file():
                snap[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
            else:
                snap[rel] = "dir"
    return snap


@pytest.fixture
def area(tmp_path):
    """A victim folder holding files, with the output folder ``out`` inside it."""
    area = tmp_path / "area"
    (area / "dir").mkdir(parents=True)
    (area / "victim.txt").write_text("precious\n")
    (area / "dir" / "victim2.txt").write_text("also precious\n")
    (area / "dir" / "summary.json").write_text('{"mine": true}\n')
    out = area / "out"
    out.mkdir()
    return area, out


def _plant(out, files):
    (out / output_manifest.MANIFEST).write_text(json.dumps({"files": files}))


HOSTILE = {
    "dotdot": lambda area, out: "../victim.txt",
    "absolute": lambda area, out: str(area / "victim.txt"),
    "dotdot_inside": lambda area, out: ((out / "sub").mkdir(), "sub/../../victim.txt")[1],
    "symlink_file": lambda area, out: (os.symlink(area / "victim.txt", out / "link"),
                                       "link")[1],
    "symlinked_folder": lambda area, out: (os.symlink(area / "dir", out / "plots"),
                                           "plots/victim2.txt")[1],
    "symlinked_summary": lambda area, out: (os.symlink(area / "dir", out / "plots"),
                                            "plots/summary.json")[1],
    "nul": lambda area, out: "trajectory\x00.csv",
}


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_a_hostile_manifest_is_refused_before_any_work_and_nothing_outside_is_touched(
        kind, area, capsys, monkeypatch):
    area, out = area
    entry = HOSTILE[kind](area, out)
    _plant(out, ["trajectory.csv", entry, "summary.json"])
    before = _snapshot(area, skip=out)
    inside = _snapshot(out)
    from se3drake.run import simulate
    ran = []
    real_run = simulate.run
    monkeypatch.setattr(simulate, "run", lambda *a, **k: (ran.append(1), real_run(*a, **k))[1])
    for extra in ([], ["--force"]):
        code = main(SIM + ["--out", str(out)] + extra)
        err = capsys.readouterr().err
        assert code == 2, err
        assert output_manifest.MANIFEST in err and repr(entry) in err and "files[1]" in err, err
        assert "--out" in err and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1
    assert not ran                                   # refused before the run
    assert _snapshot(area, skip=out) == before       # byte-identical, all still there
    assert _snapshot(out) == inside                  # and the folder itself untouched
    assert (area / "victim.txt").read_text() == "precious\n"


def test_own_files_and_commit_skip_unsafe_entries(area):
    """Even without prepare (a manifest planted between prepare and commit), commit
    removes nothing the manifest lists unsafely."""
    area, out = area
    os.symlink(area / "dir", out / "plots")
    od = outputs.prepare(out, force=True)            # the symlink is a foreign file
    od.write_text("trajectory.csv", "t\n0\n")
    _plant(out, ["../victim.txt", str(area / "dir" / "victim2.txt"), "plots/victim2.txt",
                 "sub/../../victim.txt", "plots", 3, "stale.txt"])
    (out / "stale.txt").write_text("old run\n")
    before = _snapshot(area, skip=out)
    assert outputs.own_files(out) == ["stale.txt"]
    od.commit()
    assert _snapshot(area, skip=out) == before
    assert not (out / "stale.txt").exists()          # the one safe stale entry
    assert (out / "plots").is_symlink()
    assert json.loads((out / output_manifest.MANIFEST).read_text())["files"] == ["trajectory.csv"]


def test_a_corrupt_manifest_counts_as_a_foreign_file(area, capsys):
    area, out = area
    (out / output_manifest.MANIFEST).write_text("{not json")
    (out / "old_plot.png").write_text("maybe the tool's, maybe not\n")
    (out / "trajectory.csv").write_text("t\n")
    before = _snapshot(area, skip=out)
    assert main(SIM + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert output_manifest.MANIFEST in err and "not valid JSON" in err and "--force" in err
    assert (out / output_manifest.MANIFEST).read_text() == "{not json"
    # --force: the tool's names are replaced, nothing the manifest cannot vouch for goes
    assert main(SIM + ["--out", str(out), "--force"]) == 0
    assert (out / "old_plot.png").read_text() == "maybe the tool's, maybe not\n"
    files = json.loads((out / output_manifest.MANIFEST).read_text())["files"]
    assert set(files) == {"trajectory.csv", "summary.json"}
    assert (out / "trajectory.csv").read_text() != "t\n"
    assert _snapshot(area, skip=out) == before


@pytest.mark.parametrize("content", ["[1, 2]", '{"files": "summary.json"}', ""])
def test_a_manifest_of_the_wrong_shape_is_not_trusted(content, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / output_manifest.MANIFEST).write_text(content)
    with pytest.raises(InputError, match="did not write"):
        outputs.prepare(out)
    assert outputs.own_files(out) == []


def test_a_symlinked_manifest_is_not_trusted(area):
    area, out = area
    (area / "fake.json").write_text(json.dumps({"files": ["../victim.txt"]}))
    os.symlink(area / "fake.json", out / output_manifest.MANIFEST)
    with pytest.raises(InputError, match="symlink"):
        outputs.prepare(out)
    assert outputs.own_files(out) == []


def test_a_symlink_named_like_a_tool_file_is_replaced_not_written_through(area, capsys):
    area, out = area
    os.symlink(area / "victim.txt", out / "trajectory.csv")
    before = _snapshot(area, skip=out)
    assert main(SIM + ["--out", str(out)]) == 2      # a symlink is a foreign file
    assert "trajectory.csv" in capsys.readouterr().err
    assert main(SIM + ["--out", str(out), "--force"]) == 0
    assert not (out / "trajectory.csv").is_symlink()  # the link replaced, not its target
    assert (out / "trajectory.csv").read_text().startswith("t")
    assert _snapshot(area, skip=out) == before


def test_a_symlinked_sub_folder_is_foreign_and_never_written_through(area, capsys):
    area, out = area
    os.symlink(area / "dir", out / "replays")
    before = _snapshot(area, skip=out)
    assert main(SIM + ["--out", str(out)]) == 2      # it used to pass as a folder
    assert "replays" in capsys.readouterr().err
    od = outputs.prepare(out, force=True)
    od.write_text("replays/victim2.txt", "overwritten?\n")
    od.write_text("summary.json", "{}\n")
    with pytest.raises(InputError, match="replays is a symlink"):
        od.commit(summary_name="summary.json")
    od.discard()
    assert _snapshot(area, skip=out) == before
    assert sorted(p.name for p in out.iterdir()) == ["replays"]   # nothing was written


def test_a_file_name_that_leaves_the_staging_folder_is_refused(tmp_path):
    od = outputs.prepare(tmp_path / "out")
    for bad in ("../x.txt", "/tmp/x.txt", "a/../../x.txt", "", "a\x00b"):
        with pytest.raises(ValueError):
            od.path_for(bad)
    od.discard()
    assert not (tmp_path / "x.txt").exists()


@pytest.mark.parametrize("bad", ["/proc/self/foo", "/proc/se3drake_x", "/sys/x",
                                 "/dev/null/x", "/dev/se3drake_x"])
def test_out_under_a_pseudo_filesystem_is_an_input_error(bad, capsys):
    code = main(SIM + ["--out", bad])
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"--out {bad}" in err and "pseudo-filesystem" in err and "Traceback" not in err
    assert not os.path.exists(bad)


def test_out_through_a_proc_symlink_to_a_real_folder_is_fine(tmp_path, monkeypatch):
    """/proc/self/cwd is a symlink to a real folder: the check is on the real path."""
    monkeypatch.chdir(tmp_path)
    assert outputs.check_out_path("/proc/self/cwd/out") == Path("/proc/self/cwd/out")


def test_an_explicit_relative_report_path_is_relative_to_the_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert outputs_files.report_path("r/report.md", "analysis/x.md") == tmp_path / "r" / "report.md"
    assert outputs_files.report_path(str(tmp_path / "a.md"), "analysis/x.md") == tmp_path / "a.md"
    # the default stays the report of record of the checkout
    assert outputs_files.checkout_root() == ROOT
    assert outputs_files.report_path(None, "analysis/x.md") == ROOT / "analysis" / "x.md"


def test_reproduce_out_relative_to_the_cwd(tmp_path, monkeypatch, capsys):
    """`se3drake reproduce --out rel/r.md` from another folder writes there (the heavy
    chapters stubbed), with figure links relative to the report."""
    from se3drake.reports import reproduction
    from se3drake.reports import reproduction_common
    seen = []

    def chapter(ret):
        def f(*a, figures_dir=None, **k):
            seen.append(Path(figures_dir))
            return ret
        return f

    monkeypatch.setattr(reproduction, "chapter5", chapter(([], {})))
    monkeypatch.setattr(reproduction, "section_5_4_estimation", chapter(([], None)))
    monkeypatch.setattr(reproduction, "chapter3", chapter([]))
    monkeypatch.setattr(reproduction, "chapter6", chapter(([], None)))
    monkeypatch.chdir(tmp_path)
    assert main(["reproduce", "--out", "rel/r.md"]) == 0
    report = tmp_path / "rel" / "r.md"
    assert outputs_files.REPORT_MARKER in report.read_text()
    assert not (ROOT / "rel").exists()
    assert all(d.parent == tmp_path / "rel" / "figures" for d in seen) and len(seen) == 4
    assert reproduction_common._figures_link(seen[0]) == Path("figures") / seen[0].name
    # a user's file at the relative path is refused, before any chapter runs
    seen.clear()
    (tmp_path / "mine.md").write_text("# mine\n")
    assert main(["reproduce", "--out", "mine.md"]) == 2
    assert "--force" in capsys.readouterr().err and not seen
    assert (tmp_path / "mine.md").read_text() == "# mine\n"


def test_benchmark_out_relative_to_the_cwd(tmp_path, monkeypatch):
    from se3drake.cli import verbs        # the CLI's own name for the benchmark's main
    got = []
    monkeypatch.setattr(verbs, "benchmark",
                        lambda out, quick=False, force=False: got.append(Path(out)) or 0)
    monkeypatch.chdir(tmp_path)
    assert main(["benchmark", "--out", "b.md", "--quick"]) == 0
    assert got == [tmp_path / "b.md"]
    assert main(["benchmark", "--quick"]) == 0
    assert got[-1] == ROOT / "analysis" / "benchmarks.md"
