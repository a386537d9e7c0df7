"""Issue 20: neutral defaults for a user's own file, a bounded trajectory.csv, the design
check before a run and vehicle files refused by every verb."""

import copy
import functools
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydrake.common.yaml import yaml_load_typed

from se3drake.api.kinds import PositionLoopKind, kind_of_file
from se3drake.cli import main
from se3drake.core.errors import InputError
from se3drake.scenarios.formation import load_formation
from se3drake.scenarios.kinds import scenario_kind
from se3drake.scenarios.path import (PathScenario, default_path_scenario,
                                     dump_path_scenario, load_path_scenario)
from se3drake.scenarios.robustness import split_robustness
from se3drake.scenarios.tracking import (Scenario, dump_scenario, figure_5_2, load_scenario,
                                         load_robustness)
from se3drake.scenarios.vehicles import defines_vehicle, expand_vehicle_text
from se3drake.studies.design_check import design_report, design_warning

ROOT = Path(__file__).resolve().parents[1]
DIAGRAMS = ROOT / "diagrams"
VEHICLES = DIAGRAMS / "vehicles"
FIG5_2 = DIAGRAMS / "thesis" / "fig5_2_rotation_upside_down.yaml"
EYE = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
SHIPPED = sorted(p for p in DIAGRAMS.rglob("*.yaml") if not defines_vehicle(p))


@functools.lru_cache(maxsize=None)
def _keys(p):
    """The top-level keys of a shipped file (one parse, libyaml's when there is one:
    the loaders' pure-Python parses are what makes loading 30 files slow)."""
    node = yaml.compose(p.read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    return {k.value: v for k, v in node.value}


def _kind(p):
    keys = _keys(p)
    return ("formation" if "vehicles" in keys or {"count", "template"} <= set(keys) else
            "path" if "path" in keys else "position")


POSITION = [p for p in SHIPPED if _kind(p) == "position"]


# -- 1. neutral defaults ----------------------------------------------------------------

def test_a_file_that_omits_keys_starts_upright_at_rest_named_after_itself(tmp_path):
    f = tmp_path / "my_quad.yaml"
    f.write_text("target_position: [0.0, 0.0, -1.0]\n")
    sc = load_scenario(f)
    assert sc.name == "my_quad" and sc.description == ""
    assert sc.initial.attitude == EYE
    assert sc.initial.velocity == [0.0, 0.0, 0.0]
    assert sc.initial.angular_velocity == [0.0, 0.0, 0.0]
    assert sc.initial.quaternion is None and sc.initial.actuator_state is None
    fig = figure_5_2()
    assert sc.description != fig.description and sc.initial.attitude != fig.initial.attitude
    assert load_scenario(data="target_position: [0, 0, -1]\n").name == "scenario"
    # a file's own name wins; the robustness loader names it the same way
    g = tmp_path / "rob.yaml"
    g.write_text("target_position: [0, 0, -1]\nrobustness: {mass_scale: [0.9, 1.1]}\n")
    assert load_robustness(g)[0].name == "rob"
    g.write_text("name: given\nrobustness: {mass_scale: [0.9, 1.1]}\n")
    assert load_robustness(g)[0].name == "given"


def test_no_file_is_figure_5_2_exactly():
    assert dump_scenario(load_scenario(None)) == dump_scenario(load_scenario(FIG5_2))
    assert load_scenario(None).initial.attitude == [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0],
                                                    [0.0, 0.0, -1.0]]
    assert kind_of_file(None).load(None).name == "fig5_2_rotation_upside_down"


def test_path_and_formation_files_take_the_same_neutral_defaults(tmp_path):
    f = tmp_path / "my_circle.yaml"
    f.write_text("path: !HorizontalCircle {radius: 10.0}\n")
    sc = load_path_scenario(f)
    assert sc.name == "my_circle" and sc.description == ""
    assert sc.initial.euler == [0.0, 0.0, 0.0] and sc.initial.velocity == [0.0, 0.0, 0.0]
    assert sc.initial.angular_velocity == [0.0, 0.0, 0.0] and sc.initial.zeta_dot == 0.0
    # no file: what it was (Figure 3.4's tilted, moving start)
    old = default_path_scenario()
    assert dump_path_scenario(load_path_scenario(None)) == dump_path_scenario(old)
    assert old.initial.velocity == [-1.0, 0.0, 0.0] and old.initial.euler[2] == np.pi / 2
    g = tmp_path / "pair.yaml"
    g.write_text("vehicles:\n  - {offset: [0, 0, 0]}\n"
                 "  - {initial: {position: [1, 0, 0]}, offset: [1, 0, 0]}\n"
                 "graph: {kind: leader_follower, leader: 0, edges: [[1, 0]]}\n")
    fs = load_formation(g)
    assert fs.name == "pair" and fs.description == ""
    assert fs.vehicles[1].initial.attitude is None            # upright: the identity


@functools.lru_cache(maxsize=None)
def _position_text(p):
    """A shipped position file's text as the schema reads it (robustness split off, the
    vehicle file expanded)."""
    text, keys = p.read_text(), _keys(p)
    if "robustness" in keys:
        text = split_robustness(text, str(p))[0]
    if isinstance(keys.get("vehicle"), yaml.ScalarNode) or "include" in str(keys.get("vehicle")):
        text = expand_vehicle_text(text, p.parent, include_drag=True)
    return text


@functools.lru_cache(maxsize=None)
def _quick(p, old=False):
    """The schema's reading of a shipped position file with the new defaults, or the old
    ones (what :func:`load_scenario` does before it names the file and validates: the
    loaders' cost is their pure-Python YAML parses, done once here).  Not to be changed."""
    return yaml_load_typed(schema=Scenario, data=_position_text(p),
                           defaults=figure_5_2() if old else Scenario())


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(DIAGRAMS)))
def test_every_shipped_file_sets_what_it_relies_on(path):
    """Read with the old defaults (Figure 5.2's name, description and attitude; the
    path's tilted, moving start) or the new neutral ones: the same scenario.  (That
    ``load_scenario`` reads them as before, every key: tests/test_scenarios.py and the
    thesis tests.)"""
    text = path.read_text()
    assert "name" in _keys(path)
    kind = _kind(path)
    assert kind == scenario_kind(text)
    if kind == "position":
        assert dump_scenario(_quick(path, old=True)) == dump_scenario(_quick(path))
    elif kind == "path":
        old = yaml_load_typed(schema=PathScenario, data=text, defaults=default_path_scenario())
        new = yaml_load_typed(schema=PathScenario, data=text, defaults=PathScenario())
        assert dump_path_scenario(old) == dump_path_scenario(new)


# -- 2. a bounded trajectory.csv ------------------------------------------------------------

@pytest.fixture(scope="module")
def short_run():
    from se3drake.run.simulate import run
    return run(load_scenario(None), duration=0.3, backend="diagram", progress=False)


def test_the_csv_is_decimated_to_its_budget_and_the_summary_is_unchanged(short_run, tmp_path,
                                                                        monkeypatch):
    from se3drake.reports.run_outputs import write_outputs
    full = write_outputs(short_run, tmp_path / "full", plots=False)
    rows = (tmp_path / "full" / "trajectory.csv").read_text().splitlines()
    monkeypatch.setenv("SE3DRAKE_MAX_CSV_SIZE", "8000")
    small = write_outputs(short_run, tmp_path / "small", plots=False)
    text = (tmp_path / "small" / "trajectory.csv").read_text()
    kept = text.splitlines()
    assert len(text) <= 8000 < len("\n".join(rows))
    assert kept[0] == rows[0] and kept[1] == rows[1] and kept[-1] == rows[-1]
    info = small.pop("trajectory_csv")
    assert info["rows"] == len(kept) - 1 and info["logged_samples"] == len(rows) - 1
    assert info["every"] > 1 and kept[2] == rows[1 + info["every"]]
    assert any("keeps 1 in" in w for w in small.pop("warnings"))
    assert "trajectory_csv" not in full and "warnings" not in full
    assert small == full                         # every figure from the run, not the file
    on_disk = json.loads((tmp_path / "small" / "summary.json").read_text())
    assert on_disk["trajectory_csv"]["every"] == info["every"]


def test_csv_rows_stays_within_the_budget_close_to_it():
    from se3drake.run.tables import csv_rows
    rng = np.random.default_rng(0)
    data = rng.normal(size=(50_000, 43)) * np.array([1e-7, 1.0, 1e3] * 14 + [1.0])
    t = csv_rows([f"c{i}" for i in range(43)], data, max_bytes=5e5)
    assert 0.8 * 5e5 < len(t.text) <= 5e5 and t.logged == 50_000 and t.every > 50
    assert csv_rows(["a"], np.arange(10.0)[:, None], max_bytes=1e6).every == 1


# -- 3. the design check ----------------------------------------------------------------------

def test_thesis_gains_on_a_crazyflie_warn_with_the_numbers_and_gains_that_fit(tmp_path):
    f = tmp_path / "cf.yaml"
    f.write_text("vehicle: crazyflie\ntarget_position: [0.0, 0.0, -1.0]\n")
    sc = PositionLoopKind().load(f)
    (w,) = PositionLoopKind().warnings(sc)
    assert "\n" not in w and w.startswith("warning: design check")
    assert "ModifiedTrace, KR = 200, KOmega = 8" in w
    assert "x 1/simulation.max_step" in w and "actuators' bandwidth 80 rad/s" in w
    rep = design_report(sc)
    J = np.asarray(sc.vehicle.inertia)
    # omega_n = sqrt(K_R (A - a_i) / J_ii): 5.0e3 rad/s on roll (a_1 = 0.9)
    assert max(rep["omega_n"]) == pytest.approx(np.sqrt(200 * 2.1 / J[0, 0]), rel=0.05)
    assert rep["omega_act"] == pytest.approx(80.0, rel=1e-3)   # 1 / 12.5 ms, the rotors
    # the gains it proposes (both) pass the check
    for gains in (rep["fit_gains"], rep["thesis_scaled_gains"]):
        assert re.search(rf"KR = {gains['KR']:.3g}, KOmega = {gains['KOmega']:.3g}", w)
        fitted = copy.deepcopy(sc)
        fitted.tracker.KR, fitted.tracker.KOmega = gains["KR"], gains["KOmega"]
        assert PositionLoopKind().warnings(fitted) == ()
    # K_R' = K_R J'/J with J' = (Ixx + Iyy)/2
    assert rep["thesis_scaled_gains"]["KR"] == pytest.approx(
        200 * (J[0, 0] + J[1, 1]) / 2 / 1.2416)


@pytest.mark.parametrize("tracker,extra", [
    ("!QuaternionPD {}", "extraction: !QuaternionExtraction {}\n"),
    ("!LeeGeometric {}", ""), ("!EulerTracker {K3: 5.0, K4: 2.0}",
                               "extraction: !EulerExtraction {}\n")])
def test_every_tracker_is_checked_with_its_own_gains(tracker, extra):
    rep_ = {"!Q": "quaternion", "!L": "rotation_matrix", "!E": "euler"}[tracker[:2]]
    text = (f"vehicle: {{representation: {rep_}, inertia: [[1.0e-3, 0, 0], [0, 1.0e-3, 0], "
            f"[0, 0, 2.0e-3]]}}\ntracker: {tracker}\n{extra}")
    sc = load_scenario(data=text)
    w = design_warning(sc)
    rep = design_report(sc)
    names = list(rep["gains"])
    assert w is not None and all(f"{n} = " in w for n in names), w
    for k, v in rep["fit_gains"].items():
        setattr(sc.tracker, k, v)
    assert design_warning(sc) is None


def test_a_slow_attitude_loop_warns():
    sc = load_scenario(data="tracker: !ModifiedTrace {KR: 0.5, KOmega: 8.0}\n")
    w = design_warning(sc)
    assert "slowest pole is 0.12 x the translational loop's 1 rad/s" in w


def test_no_shipped_scenario_warns():
    kind = PositionLoopKind()
    assert POSITION and VEHICLES / "hover_crazyflie.yaml" in POSITION
    warned = {p.name: kind.warnings(_quick(p)) for p in POSITION}
    assert all(w == () for w in warned.values()), {k: w for k, w in warned.items() if w}


def test_the_cli_prints_the_warning_before_the_run(tmp_path, capsys, monkeypatch):
    def stop(self, sc, **kw):
        raise InputError("(the run, not needed here)")
    monkeypatch.setattr(PositionLoopKind, "run", stop)
    f = tmp_path / "cf.yaml"
    f.write_text("vehicle: crazyflie\n")
    code = main(["simulate", str(f), "--no-plots", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and err[2].endswith("(the run, not needed here)")
    assert err[0].startswith("se3drake simulate: warning: design check: the attitude loop")
    assert err[1].startswith("se3drake: running cf for 20 s")


# -- 4. a vehicle file is not a scenario --------------------------------------------------------

VERBS = {
    "simulate": lambda f, o: ["simulate", f, "--out", o],
    "linearize": lambda f, o: ["linearize", f, "--out", o],
    "delay-margin": lambda f, o: ["delay-margin", f, "--out", o],
    "compare": lambda f, o: ["compare", str(FIG5_2), f, "--out", o],
    "montecarlo": lambda f, o: ["montecarlo", f, "--samples", "1", "--out", o],
    "robustness": lambda f, o: ["robustness", f, "--samples", "1", "--out", o],
    "show-scenario": lambda f, o: ["show-scenario", f],
    "tune": lambda f, o: ["tune", f, "--out", o],
}


@pytest.mark.parametrize("verb", sorted(VERBS))
@pytest.mark.parametrize("ref", ["diagrams/vehicles/coaxial_table_6_1.yaml",
                                 "vehicles/crazyflie"])
def test_every_verb_refuses_a_vehicle_file(verb, ref, tmp_path, capsys):
    f = str(ROOT / ref) if ref.startswith("diagrams") else ref
    code = main(VERBS[verb](f, str(tmp_path / "o")))
    out = capsys.readouterr()
    lines = [ln for ln in out.err.splitlines() if ln.strip()]
    name = Path(ref).stem
    assert code == 2 and len(lines) == 1, out.err
    assert f"is a vehicle file, not a scenario: use it from a scenario with `vehicle: {name}`" \
        in lines[0]
    assert not (tmp_path / "o").exists() and out.out == ""


def test_a_vehicle_file_of_ones_own_and_scenarios_that_name_one(tmp_path):
    own = tmp_path / "blimp.yaml"
    own.write_text("vehicle: {mass: 3.0, inertia: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}\n")
    with pytest.raises(InputError, match=r"blimp.yaml is a vehicle file, not a scenario: "
                                         r"use it from a scenario with `vehicle: blimp.yaml`"):
        load_scenario(own)
    with pytest.raises(InputError, match="is a vehicle file"):
        kind_of_file(own)
    # a scenario naming a vehicle, or changing part of the default one, is a scenario
    for text in ("vehicle: crazyflie\n", "vehicle: {mass: 3.0}\n",
                 "vehicle: {include: blimp.yaml, mass: 2.0}\n"):
        f = tmp_path / "s.yaml"
        f.write_text(text)
        assert not defines_vehicle(f)
        assert load_scenario(f).name == "s"
