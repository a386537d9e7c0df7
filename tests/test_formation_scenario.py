"""Formation scenario files end to end (se3drake.scenarios.formation, formation_analysis):
the three shipped formations converge (compiled loop), ``linearize`` agrees with the
design prediction, ``delay-margin`` reports the link margin with an agreeing simulation
check, Monte Carlo counts convergence, bad files exit 2 with one line naming the key,
the CSV columns are per-vehicle, the summary has its keys, ``--out`` is checked first."""

import json
from pathlib import Path

import numpy as np
import pytest

from se3drake.cli.app import main
from se3drake.run.formation_run import csv_columns, run_formation, summarize_formation
from se3drake.scenarios.formation import load_formation

ROOT = Path(__file__).resolve().parents[1]
DIR = ROOT / "diagrams" / "formation"
FILES = ("triangle_leader_follower", "square_consensus", "line_with_link_delay")


@pytest.mark.parametrize("name", FILES)
def test_shipped_formations_converge(name):
    sc = load_formation(DIR / f"{name}.yaml")
    res = run_formation(sc, backend="compiled", progress=False)
    assert res.backend == "compiled" and res.status == "completed", res.status_reason
    s = summarize_formation(res)
    assert s["initial_formation_error_m"] > 2.0
    assert s["final_formation_error_m"] < 0.05, s["final_formation_error_m"]
    assert s["converged"] and s["min_separation_m"] > 0.5


def test_template_expands_to_the_vehicles():
    sc = load_formation(DIR / "square_consensus.yaml")
    assert len(sc.vehicles) == 4
    assert [list(m.offset) for m in sc.vehicles] == [[1, 1, 0], [-1, 1, 0], [-1, -1, 0],
                                                    [1, -1, 0]]
    assert all(m.tracker.KR == 200.0 for m in sc.vehicles)
    assert sc.vehicles[1].initial.velocity == [0.5, 0.0, 0.0]


def test_simulate_writes_prefixed_csv_and_summary(tmp_path, capsys):
    out = tmp_path / "tri"
    assert main(["simulate", str(DIR / "triangle_leader_follower.yaml"), "--out",
                 str(out)]) == 0
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header == csv_columns(3)
    assert header[:8] == ["t", "v0_x1", "v0_x2", "v0_x3", "v0_v1", "v0_v2", "v0_v3",
                          "v0_R11"]
    assert "v2_u4" in header and len(header) == 1 + 3 * 22
    s = json.loads((out / "summary.json").read_text())
    for key in ("final_formation_error_m", "min_separation_m", "min_separation_pair",
                "min_separation_time_s", "status", "status_reason", "wall_time_s",
                "backend", "steps", "requested_duration_s", "files", "converged"):
        assert key in s, key
    assert s["status"] == "completed" and s["final_formation_error_m"] < 0.05
    assert (out / "formation.png").stat().st_size > 10000
    printed = json.loads(capsys.readouterr().out)
    assert printed["final_formation_error_m"] == s["final_formation_error_m"]


@pytest.mark.parametrize("name", FILES)
def test_linearize_agrees_with_the_prediction(name, tmp_path):
    from se3drake.studies.formation_analysis import linearize_formation
    if name == "triangle_leader_follower":       # through the command
        assert main(["linearize", str(DIR / f"{name}.yaml"), "--out", str(tmp_path)]) == 0
        rep = json.loads((tmp_path / "stability.json").read_text())
        assert (tmp_path / "stability.md").exists() and (tmp_path / "pole_map.png").exists()
    else:
        rep = linearize_formation(load_formation(DIR / f"{name}.yaml"))
    n = rep["num_vehicles"]
    assert rep["verdict"] == "asymptotically stable"
    assert rep["tangent_dimension"] == 12 * n == len(rep["eigenvalues"])
    # a chain's L + B has a Jordan block of size 3 (eps^(1/3) ~ 1e-5 numerically)
    assert rep["prediction_max_deviation"] < 1e-4


def test_delay_margin_with_simulation_check(tmp_path, capsys):
    assert main(["delay-margin", str(DIR / "line_with_link_delay.yaml"), "--out",
                 str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "delay_margin.json").read_text())
    ms = rep["max_stable_delay_s"]
    # a finite margin, found inside the scan, with the file's delay well below it
    assert ms is not None and not rep["margin"]["bounded_by_scan_limit"]
    assert 1.5 * rep["scenario_delay_s"] <= ms <= 5 * rep["scenario_delay_s"]
    assert rep["stable_at_scenario_delay"]
    assert rep["open_loop"]["input_normal_leak"] < 1e-9
    sim = rep["simulation_check"]
    assert [r["delay_over_margin"] for r in sim["runs"]] == [0.8, 1.25]
    assert sim["agrees"], [(r["observed"], r["predicted_stable"]) for r in sim["runs"]]
    assert [r["observed"] for r in sim["runs"]] == ["decays", "grows"]
    assert "max stable link delay" in capsys.readouterr().out


def test_montecarlo_counts_convergence(tmp_path):
    assert main(["montecarlo", str(DIR / "triangle_leader_follower.yaml"), "--samples", "2",
                 "--seed", "3", "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "montecarlo.json").read_text())
    assert rep["samples"] == 2 and 0 <= rep["converged"] <= 2
    assert len(rep["runs"]) == 2 and all(len(r["quaternions"]) == 3 for r in rep["runs"])
    assert rep["converged"] == sum(r["final_formation_error_m"] < 0.05 for r in rep["runs"])


GOOD = (DIR / "triangle_leader_follower.yaml").read_text()


@pytest.mark.parametrize("edit, key", [
    (lambda t: t.replace("target: {position", "targett: {position"), "targett"),
    (lambda t: t.replace("edges: [[1, 0], [2, 0]]", "edges: [[1, 0], [2, 5]]"),
     "graph.edges"),
    (lambda t: t.replace("edges: [[1, 0], [2, 0]]", "edges: [[1, 0], [1, 2]]"),
     "graph.edges"),
    (lambda t: t.replace("M1: [2.0, 2.0, 2.0]", "M1: [2.0, 3.0, 2.0]"), "formation.M1"),
    (lambda t: t.replace("M2: [5.0, 5.0, 5.0]", "M2: [5.0, 5.0, 10.0]"), "formation.M2"),
    (lambda t: t.replace("{mass: 1.6,", "{mass: -1.6,"), "vehicles[1].vehicle.mass"),
    (lambda t: t.replace("name: triangle_leader_follower",
                         "name: a\nname: triangle_leader_follower"), "given twice"),
    (lambda t: t.replace("tracker: !LeeGeometric {}", "tracker: !LeeGeometric {kx: 1}"),
     "vehicles[2].tracker.kx"),
    (lambda t: t.replace("[[1.1, 0.0, 0.0], [0.0, 1.25, 0.0], [0.0, 0.0, 0.9]]",
                         "[[1.1, 0.0, 0.0], [0.0, 1.25, 0.0], [0.0, 0.0, 3.0]]"),
     "vehicles[0].vehicle.inertia"),
])
def test_bad_formation_files_exit_2_with_one_line(tmp_path, capsys, edit, key):
    bad = edit(GOOD)
    assert bad != GOOD
    f = tmp_path / "bad.yaml"
    f.write_text(bad)
    for verb in (["simulate", str(f), "--out", str(tmp_path / "o")],
                 ["linearize", str(f), "--out", str(tmp_path / "o")]):
        assert main(verb) == 2
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and key in lines[0] and "Traceback" not in err, err
        assert not (tmp_path / "o").exists()


def test_out_is_checked_before_the_run(tmp_path, capsys):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("not se3drake's")
    f = str(DIR / "triangle_leader_follower.yaml")
    assert main(["simulate", f, "--out", str(foreign)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "running formation" not in err
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert main(["simulate", f, "--out", str(a_file)]) == 2
    assert "running formation" not in capsys.readouterr().err
    assert main(["show-scenario", f]) == 0
    assert "vehicles:" in capsys.readouterr().out


def test_formation_montecarlo_refuses_options_it_would_ignore(tmp_path, capsys):
    from se3drake.cli.app import main
    f = Path(__file__).resolve().parents[1] / "diagrams/formation/square_consensus.yaml"
    for extra in (["--workers", "2"], ["--position-range", "3"], ["--rate-range", "0.5"]):
        code = main(["montecarlo", str(f), "--samples", "2", "--out", str(tmp_path / "o")]
                    + extra)
        err = capsys.readouterr().err
        assert code == 2 and extra[0] in err and "Traceback" not in err
