"""Tracking versus path following (issue 12 item 4): the WrenchPulse disturbance and the
study of se3drake.studies.tracking_vs_path.

* the pulse is zero before its start and from its end on, the wrench in between, and
  its AutoDiffXd and Expression conversions give the same values (the Expression
  with time symbolic, as the compiled loop traces it);
* a position loop at rest at its target drifts along the force while the pulse acts,
  the Simulator's steps land on both edges, and the compiled backend equals the
  diagram backend (also with an actuator, whose wrench is summed with the pulse);
* the path-following hook (the loop built on our own builder) without a pulse is
  run_path_scenario's run;
* the study's claims on short runs (25 s, the pulse at 12 s): undisturbed and
  converged, both loops stay on the circle within a tiny bound; started on the path,
  path following stays on it and tracking leaves it; under the pulse, the
  path-following loop's return to the path is measured; and the report prints the
  numbers the functions give (a row recomputed from the runs).
"""

import copy
import math
from pathlib import Path

import numpy as np
import pydrake.symbolic as sym
import pytest

from se3drake.blocks.environment.disturbances import WrenchPulse, WrenchPulseSource
from se3drake.scenarios.tracking import Scenario, ScenarioError, load_scenario
from se3drake.run.simulate import run

ROOT = Path(__file__).resolve().parents[1]


# -- the block -----------------------------------------------------------------------

PULSE = WrenchPulse(force=[0.5, -0.2, 0.1], torque=[0.01, 0.0, -0.03], start=1.0,
                    duration=2.0)
TIMES = [0.0, 0.999, 1.0, 2.0, 2.999, 3.0, 5.0]
INSIDE = [False, False, True, True, True, False, False]


def _scalar(e):
    if isinstance(e, sym.Expression):
        return e.Evaluate()
    return float(e.value()) if hasattr(e, "value") else float(e)


def _values(system, times):
    ctx = system.CreateDefaultContext()
    out = []
    for t in times:
        ctx.SetTime(t)
        y = system.GetOutputPort("disturbance").Eval(ctx)
        out.append([_scalar(e) for e in np.asarray(y).reshape(-1)])
    return np.array(out)


def test_pulse_is_zero_outside_and_the_wrench_inside_for_every_scalar_type():
    w = PULSE.wrench()
    src = WrenchPulseSource(PULSE)
    want = np.array([w if on else np.zeros(6) for on in INSIDE])
    np.testing.assert_array_equal(_values(src, TIMES), want)
    np.testing.assert_array_equal(_values(src.ToAutoDiffXd(), TIMES), want)
    np.testing.assert_array_equal(_values(src.ToSymbolic(), TIMES), want)
    # time symbolic (the compiled loop's tracing): one expression, evaluated per time
    ss = src.ToSymbolic()
    ctx = ss.CreateDefaultContext()
    tv = sym.Variable("t")
    ctx.SetTime(sym.Expression(tv))
    exprs = np.asarray(ss.GetOutputPort("disturbance").Eval(ctx)).reshape(-1)
    got = np.array([[e.Evaluate({tv: t}) for e in exprs] for t in TIMES])
    np.testing.assert_array_equal(got, want)
    assert PULSE.breakpoints() == [1.0, 3.0]


@pytest.mark.parametrize("kw, field", [
    (dict(duration=0.0), "WrenchPulse.duration"), (dict(start=-1.0), "WrenchPulse.start"),
    (dict(force=[1.0, 2.0]), "WrenchPulse.force"),
    (dict(torque=[0.0, float("nan"), 0.0]), "WrenchPulse.torque")])
def test_pulse_check_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        WrenchPulse(**kw).check()


def test_scenario_files_take_a_pulse_and_still_an_untagged_random_wrench():
    sc = load_scenario(data="disturbance: !WrenchPulse {force: [0.5, 0, 0], start: 1.0, "
                            "duration: 2.0}\n")
    assert isinstance(sc.disturbance, WrenchPulse) and sc.disturbance.end == 3.0
    sc = load_scenario(data="disturbance: {force: 0.5, torque: 0.5, period: 0.01}\n")
    assert type(sc.disturbance).__name__ == "RandomWrench"
    with pytest.raises(ScenarioError, match="WrenchPulse.duration"):
        load_scenario(data="disturbance: !WrenchPulse {duration: -1.0}\n")


# -- in a position loop ----------------------------------------------------------------

def _at_rest(pulse, duration):
    """The default loop at rest at its target (an equilibrium), with the pulse."""
    sc = Scenario()
    sc.initial.position = list(sc.target_position)
    sc.initial.attitude = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    sc.simulation.duration = duration
    sc.disturbance = pulse
    return sc


def _close(a, b, what, tol=1e-9):
    err = np.max(np.abs(a - b) / np.maximum(1.0, np.abs(a)))
    assert err < tol, f"{what}: compiled and diagram differ by {err:.3g}"


def test_position_loop_drifts_while_the_pulse_acts_and_backends_agree():
    # edges off the 100 chunks of simulate.run, so only the landing events put steps there
    pulse = WrenchPulse(force=[0.5, 0.0, 0.0], start=0.3037, duration=0.5)
    sc = _at_rest(pulse, 1.5)
    a = run(sc, progress=False, backend="diagram")
    b = run(sc, progress=False, backend="compiled")
    assert (a.backend, b.backend) == ("diagram", "compiled")
    assert a.steps == b.steps
    _close(a.state, b.state, "state")
    _close(a.u, b.u, "control")
    for r in (a, b):
        for edge in pulse.breakpoints():       # steps land on both edges
            assert np.min(np.abs(r.t - edge)) < 1e-12, (r.backend, edge)
    before = a.t <= pulse.start
    assert np.max(np.abs(a.x[before])) < 1e-12          # at rest until the pulse
    during = (a.t > pulse.start) & (a.t <= pulse.end)
    x1 = a.x[during, 0]
    assert np.all(np.diff(x1) > 0) and x1[-1] > 0.01    # pushed along +e1
    assert np.max(np.abs(a.x[during, 1:])) < 1e-3 * x1[-1]
    # without the pulse the loop stays where it is
    c = run(_at_rest(None, 1.5), progress=False, backend="compiled")
    assert np.max(np.abs(c.x)) < 1e-12


def test_pulse_sums_with_an_actuator_wrench_in_both_backends():
    sc = load_scenario(ROOT / "diagrams/quadrotor_hover.yaml")
    sc.disturbance = WrenchPulse(force=[0.0, 0.5, 0.0], torque=[0.0, 0.0, 0.05],
                                 start=0.1013, duration=0.2)
    a = run(sc, duration=0.5, progress=False, backend="diagram")
    b = run(sc, duration=0.5, progress=False, backend="compiled")
    assert a.steps == b.steps
    _close(a.state, b.state, "state")
    ref = copy.deepcopy(sc)
    ref.disturbance = None
    c = run(ref, duration=0.5, progress=False, backend="compiled")
    assert np.max(np.abs(b.x[-1] - c.x[-1])) > 1e-4      # the pulse did act


# -- the study -------------------------------------------------------------------------

def test_path_hook_without_a_disturbance_is_run_path_scenario():
    from se3drake.scenarios.path import load_path_scenario
    from se3drake.run.path_run import run_path_scenario
    from se3drake.studies.tracking_vs_path import PATH_FILE
    from se3drake.studies.tracking_vs_path_runs import run_path_with_disturbance
    psc = load_path_scenario(ROOT / PATH_FILE)
    a = run_path_scenario(psc, duration=3.0, progress=False)
    b = run_path_with_disturbance(psc, None, duration=3.0)
    assert a.backend == b.backend and a.steps == b.steps
    np.testing.assert_allclose(b.state, a.state, rtol=0, atol=1e-12)


def test_recovery_time_is_the_last_crossing_after_the_end():
    from se3drake.studies.tracking_vs_path_metrics import recovery_time
    t = np.arange(0.0, 10.01, 1.0)
    d = np.array([0, 0, 0.2, 0.3, 0.2, 0.04, 0.06, 0.02, 0.01, 0.0, 0.0])
    assert recovery_time(t, d, 0.05, after=4.0) == pytest.approx(6.0 + 0.01 / 0.04 - 4.0)
    assert recovery_time(t, d, 0.5, after=4.0) == 0.0
    assert recovery_time(t, np.full_like(t, 0.1), 0.05, after=4.0) is None


@pytest.fixture(scope="module")
def short_study():
    from se3drake.studies.tracking_vs_path import StudySettings, study
    st = StudySettings(duration=25.0, pulse_start=12.0, pulse_duration=5.0, settled_from=10.0,
                       accuracy_check=False)
    return study(st)


def _circle_distance(x):
    """Distance to Table 3.1's circle, written out here (not the module's function)."""
    return np.hypot(np.hypot(x[:, 0], x[:, 1]) - 10.0, x[:, 2] - 20.0)


def test_study_undisturbed_both_loops_stay_on_the_circle(short_study):
    runs = short_study["runs"]
    for key in ("path", "tracking"):
        r = runs[key]
        assert r.status == "completed"
        np.testing.assert_allclose(r.distance, _circle_distance(r.x), rtol=0, atol=1e-12)
        late = r.t >= 20.0
        assert np.max(r.distance[late]) < 1e-6, key
        assert np.max(np.abs(r.speed_error[late])) < 1e-5, key
    # and the tracking loop is on its reference point too
    assert np.max(runs["tracking"].reference_distance[runs["tracking"].t >= 20.0]) < 1e-5


def test_study_started_on_the_path_path_following_stays_tracking_leaves(short_study):
    onp = short_study["on_path"]
    assert onp["path"]["initial_distance_m"] < 1e-12
    assert onp["tracking"]["initial_distance_m"] < 1e-12
    assert onp["path"]["max_distance_m"] < 1e-6          # the path is invariant
    assert onp["tracking"]["max_distance_m"] > 1.0       # it is not, under tracking
    lag = onp["tracking"]["initial_lag_m"]
    assert lag == pytest.approx(10.0 * math.radians(45.0))


def test_study_measures_the_return_to_the_path_under_the_pulse(short_study):
    from se3drake.studies.tracking_vs_path_metrics import recovery_time
    rep = short_study
    p = rep["pulse"]["path"]
    s = rep["runs"]["path_pulse"]
    assert s.status == "completed" and s.pulse.start == 12.0 and s.pulse.end == 17.0
    assert np.linalg.norm(s.pulse.force) == pytest.approx(0.5)
    # the force is outward radial at the twin's position when it starts
    x0 = rep["runs"]["path"].at(12.0)
    np.testing.assert_allclose(np.asarray(s.pulse.force) / 0.5,
                               [x0[0] / np.hypot(*x0[:2]), x0[1] / np.hypot(*x0[:2]), 0.0],
                               atol=1e-12)
    d = _circle_distance(s.x)
    during = (s.t >= 12.0) & (s.t <= 17.0)
    assert p["max_distance_during_m"] == pytest.approx(np.max(d[during]), abs=1e-12)
    assert p["max_distance_during_m"] > 0.05             # pushed off the circle ...
    assert p["left"]["5"] and p["left"]["1"]
    assert 0 < p["recovery_s"]["5"] < p["recovery_s"]["1"] < 8.0   # ... and back on it
    assert p["final_distance_m"] < 1e-3
    assert p["recovery_s"]["1"] == pytest.approx(recovery_time(s.t, d, 0.01, 17.0), abs=1e-12)
    q = rep["pulse"]["tracking"]
    assert q["lag_at_end_of_pulse_m"] > 0.01              # the reference ran ahead


def test_report_prints_the_numbers_of_the_functions(short_study, tmp_path):
    from se3drake.studies.tracking_vs_path_findings import _m, _s
    from se3drake.studies.tracking_vs_path_metrics import recovery_time
    from se3drake.studies.tracking_vs_path import COMMAND
    from se3drake.reports.tracking_vs_path_report import markdown, write_report
    rep = short_study
    md = markdown(rep)
    assert COMMAND in md.splitlines()[2]
    # one row recomputed from the runs, independently of the metrics dicts
    cells = []
    for key in ("path_pulse", "tracking_pulse"):
        s = rep["runs"][key]
        cells.append(_s(recovery_time(s.t, _circle_distance(s.x), 0.05, s.pulse.end)))
    row = ("| back within 5 cm of the circle, after the end of the pulse | "
           f"{cells[0]} | {cells[1]} |")
    assert row in md.splitlines()
    s = rep["runs"]["tracking_on_path"]
    assert f"| largest distance to the circle | {_m(rep['on_path']['path']['max_distance_m'])} " \
           f"| {_m(np.max(_circle_distance(s.x)))} |" in md
    # the sentences carry the same numbers
    assert cells[0] in " ".join(rep["findings"]) and cells[1] in " ".join(rep["findings"])
    for f in rep["findings"]:
        assert f"* {f}" in md
    paths = write_report(rep, tmp_path / "tracking_vs_path.md")
    assert [p.name for p in paths] == ["tracking_vs_path.md", "tracking_vs_path.png",
                                      "tracking_vs_path_on_path.png"]
    assert all(p.stat().st_size > 1000 for p in paths)
