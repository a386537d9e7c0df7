"""No verb erases another verb's results (issue 20).

Every verb that writes an ``--out`` folder is run, in turn, into the SAME folder.  After
each, every file an earlier verb wrote is still there, byte for byte, and still that
verb's in the manifest, or it was the same verb's (replaced, or removed as stale).  The
one place two verbs write the same names, ``failures/sample_*.yaml`` (montecarlo and
robustness), is refused before the run, and replaced (then the new verb's) only with
``--force``.  A manifest older than the verbs is attributed to the verb whose summary it
lists.  A verb that refuses its input leaves no ``--out`` folder behind.
"""

import hashlib
import json
from pathlib import Path

import pytest

from se3drake.cli.app import main
from se3drake.core import output_manifest, outputs

ROOT = Path(__file__).resolve().parents[1]
D = ROOT / "diagrams"
FIG5_2 = str(D / "thesis/fig5_2_rotation_upside_down.yaml")
COAXIAL = str(D / "thesis/fig6_3_coaxial_hil.yaml")
PATH = str(D / "thesis/fig3_4_path_circle_alpha3.yaml")
SQUARE = str(D / "formation/square_consensus.yaml")
LINE = str(D / "formation/line_with_link_delay.yaml")
SHORT = ["--duration", "0.5"]
STUDY = ["--samples", "1", "--workers", "1", "--duration", "0.3"]

#: (verb, the CLI's arguments before --out, the verb's summary file)
STEPS = [
    ("simulate", ["simulate", FIG5_2, "--no-plots"] + SHORT, "summary.json"),
    ("linearize", ["linearize", FIG5_2], "stability.json"),
    ("delay-margin", ["delay-margin", COAXIAL, "--no-simulate"], "delay_margin.json"),
    ("compare", ["compare", str(D / "compare/tracker_quaternion.yaml"),
                 str(D / "compare/tracker_lee_geometric.yaml")] + SHORT, "comparison.json"),
    ("montecarlo", ["montecarlo", FIG5_2] + STUDY, "montecarlo.json"),
    ("robustness", ["robustness", FIG5_2] + STUDY, "robustness.json"),       # refused
    ("robustness", ["robustness", FIG5_2] + STUDY + ["--force"], "robustness.json"),
    # the other kinds: the same verbs, so they replace that verb's files only
    ("simulate", ["simulate", PATH] + SHORT, "summary.json"),
    ("linearize", ["linearize", SQUARE], "stability.json"),
    ("delay-margin", ["delay-margin", LINE, "--no-simulate"], "delay_margin.json"),
    ("simulate", ["simulate", FIG5_2, "--no-plots"] + SHORT, "summary.json"),  # drops a plot
]


def _files(folder):
    """{relative path: sha256} of every file under ``folder`` but the manifest."""
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(folder).rglob("*"))
            if p.is_file() and p.name != output_manifest.MANIFEST}


def test_every_verb_into_one_folder_keeps_every_other_verbs_files(tmp_path, capsys):
    out = tmp_path / "out"
    seen = set()
    for verb, argv, summary in STEPS:
        before, owners = _files(out) if out.exists() else {}, outputs.file_verbs(out)
        code = main(argv + ["--out", str(out)])
        err = capsys.readouterr().err
        after, now = _files(out), outputs.file_verbs(out)
        if verb == "robustness" and "--force" not in argv:
            # montecarlo's replay files are where robustness writes its own: refused
            # before the run, nothing touched
            assert code == 2, err
            assert "montecarlo wrote (failures/sample_00000.yaml" in err and "--force" in err
            assert after == before and now == owners
            assert not [p for p in out.iterdir() if p.name.startswith(".se3drake-staging")]
            continue
        assert code == 0, (argv, err)
        assert set(now) == set(after), "every file in the folder is in the manifest"
        for name, digest in before.items():
            if owners[name] == verb:
                assert name not in after or now[name] == verb       # replaced or stale
            elif "--force" in argv and name.startswith("failures/") and name in after \
                    and now[name] == verb:
                assert after[name] != digest      # replaced under --force, now its own
            else:
                assert after.get(name) == digest, f"{verb} changed {owners[name]}'s {name}"
                assert now[name] == owners[name]
        assert now[summary] == verb
        data = json.loads((out / summary).read_text())
        listed = (data.get("files") if isinstance(data, dict) else None) or []
        assert all((out / f).is_file() for f in listed), listed
        seen.add(verb)
    assert seen == {"simulate", "linearize", "delay-margin", "compare", "montecarlo",
                    "robustness"}
    # the last run replaced simulate's trajectory and dropped the path run's figure
    assert "path_following.png" not in after and now["trajectory.csv"] == "simulate"
    for mine in ("stability.json", "delay_margin.json", "comparison.json", "montecarlo.json",
                 "histograms.png", "robustness.json", "success.png"):
        assert mine in after, mine


def test_an_old_manifest_belongs_to_the_verb_whose_summary_it_lists(tmp_path):
    """A folder written before the manifest named verbs: its files are the verb's whose
    summary they include (simulate here), so another verb leaves them and simulate
    drops them as its own stale files."""
    out = tmp_path / "out"
    out.mkdir()
    for name in ("trajectory.csv", "summary.json", "speed.png"):
        (out / name).write_text(f"old {name}\n")
    (out / output_manifest.MANIFEST).write_text(json.dumps(
        {"files": ["trajectory.csv", "speed.png", "summary.json"]}))
    assert outputs.file_verbs(out) == dict.fromkeys(
        ["trajectory.csv", "speed.png", "summary.json"], "simulate")
    od = outputs.prepare(out, verb="linearize")
    od.write_text("stability.json", "{}\n")
    od.commit(summary_name="stability.json")
    assert (out / "speed.png").read_text() == "old speed.png\n"
    assert outputs.file_verbs(out)["speed.png"] == "simulate"
    od = outputs.prepare(out, verb="simulate")
    od.write_text("trajectory.csv", "t\n")
    od.write_text("summary.json", "{}\n")
    od.commit(summary_name="summary.json")
    assert not (out / "speed.png").exists()                    # simulate's own, stale
    assert outputs.file_verbs(out) == {"trajectory.csv": "simulate",
                                       "summary.json": "simulate",
                                       "stability.json": "linearize"}


def test_files_of_an_unknown_verb_are_replaced_by_any_verb_and_removed_by_none(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for name in ("a.txt", "b.txt"):
        (out / name).write_text("old\n")
    (out / output_manifest.MANIFEST).write_text(json.dumps({"files": ["a.txt", "b.txt"]}))
    assert outputs.file_verbs(out) == {"a.txt": "unknown", "b.txt": "unknown"}
    od = outputs.prepare(out, verb="compare")
    od.write_text("a.txt", "new\n")
    od.commit()
    assert (out / "a.txt").read_text() == "new\n" and (out / "b.txt").read_text() == "old\n"
    assert outputs.file_verbs(out) == {"a.txt": "compare", "b.txt": "unknown"}


def test_another_verbs_file_named_at_the_commit_is_refused_unless_forced(tmp_path):
    out = tmp_path / "out"
    od = outputs.prepare(out, verb="montecarlo")
    od.write_text("failures/sample_00000.yaml", "montecarlo's\n")
    od.commit()
    for force in (False, True):
        od = outputs.prepare(out, verb="robustness", force=force)  # no claims: not seen
        od.write_text("failures/sample_00000.yaml", "robustness's\n")
        od.write_text("robustness.json", "{}\n")
        if not force:
            with pytest.raises(outputs.InputError, match="montecarlo wrote.*nothing was"):
                od.commit(summary_name="robustness.json")
            od.discard()
            assert (out / "failures/sample_00000.yaml").read_text() == "montecarlo's\n"
            assert not (out / "robustness.json").exists()
        else:
            od.commit(summary_name="robustness.json")
            assert (out / "failures/sample_00000.yaml").read_text() == "robustness's\n"
            assert outputs.file_verbs(out)["failures/sample_00000.yaml"] == "robustness"


@pytest.mark.parametrize("verb", ["a list", {"trajectory.csv": 3}, {"trajectory.csv": ""}])
def test_a_manifest_with_malformed_verbs_is_not_trusted(verb, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "trajectory.csv").write_text("t\n")
    (out / output_manifest.MANIFEST).write_text(json.dumps(
        {"files": ["trajectory.csv"], "verbs": verb}))
    with pytest.raises(outputs.InputError, match="did not write.*verbs"):
        outputs.prepare(out, verb="simulate")


#: a verb refusing its input (BAD: a scenario file the loader refuses), some of them after
#: the old code had created --out
REFUSALS = {
    "simulate": ["simulate", "BAD"],
    "simulate_duration": ["simulate", FIG5_2, "--duration", "-1"],
    "linearize_path": ["linearize", PATH],                   # refused after the check
    "delay_margin_no_hold": ["delay-margin", FIG5_2],
    "compare_bad_second": ["compare", FIG5_2, "BAD"],        # refused after the check
    "montecarlo_samples": ["montecarlo", FIG5_2, "--samples", "0"],
    "montecarlo_path": ["montecarlo", PATH, "--samples", "2"],
    "robustness_vary": ["robustness", FIG5_2, "--samples", "2", "--vary", "no_such=1,2"],
}


@pytest.mark.parametrize("case", sorted(REFUSALS))
def test_a_verb_that_refuses_its_input_leaves_no_out_folder(case, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("initial: {position: [1.0e308, 0, 0]}\n")
    out = tmp_path / "a" / "b" / "out"
    code = main([str(bad) if a == "BAD" else a for a in REFUSALS[case]]
                + ["--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    assert not (tmp_path / "a").exists(), sorted(p.name for p in tmp_path.rglob("*"))


def test_a_prepared_folder_exists_only_once_a_file_is_written(tmp_path):
    out = tmp_path / "x" / "out"
    od = outputs.prepare(out, verb="simulate")
    assert not (tmp_path / "x").exists()                 # checked, then removed again
    od.write_text("trajectory.csv", "t\n")
    od.discard()                                         # nothing committed: gone again
    assert not (tmp_path / "x").exists()
    od = outputs.prepare(out, verb="simulate")
    od.write_text("trajectory.csv", "t\n")
    od.commit()
    assert (out / "trajectory.csv").read_text() == "t\n"
    assert outputs.file_verbs(out) == {"trajectory.csv": "simulate"}
