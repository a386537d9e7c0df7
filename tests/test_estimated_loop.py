"""The loop of Theorem 4.4.1 (filter (4.9) feeding the tracker), from the shipped scenario
files; and the old scenarios unchanged.  The disturbed runs of Section 5.4 are in
test_disturbed_loop.py (a file of their own, so that the test workers run them beside
these)."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import RandomSource

import se3drake as s
from se3drake.blocks.estimation.complementary_filter import ComplementaryFilter, MeasuredState
from se3drake.core.geometry import rotation_angle
from se3drake.scenarios.tracking import ScenarioError, load_scenario
from se3drake.run.tables import CSV_COLUMNS, ESTIMATOR_COLUMNS, trajectory_table
from se3drake.run.simulate import build, configure_simulator, initial_state, run
from se3drake.run.summary import summarize

THESIS = Path(__file__).resolve().parents[1] / "diagrams" / "thesis"
FILTER = ["fig5_7_filter_upright", "fig5_10_filter_upside_down"]


@pytest.fixture(scope="module")
def runs():
    return {n: run(load_scenario(THESIS / f"{n}.yaml"), progress=False)
            for n in FILTER}


@pytest.mark.parametrize("name", FILTER)
def test_filter_loop_reaches_hover_and_bias_converges(runs, name):
    res = runs[name]
    summ = summarize(res)
    assert summ["final_position_error_m"] < 1e-3
    assert summ["final_speed_mps"] < 1e-3
    assert summ["final_attitude_error_rad"] < 1e-3
    assert summ["final_bias_error_radps"] < 1e-5
    assert summ["final_estimate_error_rad"] < 1e-5
    assert np.allclose(summ["final_bias_estimate_radps"], 0.1, atol=1e-5)
    b_hat, R_hat = res.extra["b_hat"], res.extra["R_hat"]
    # Started wrong: b_hat(0) = 0 and R_hat(0) = R(0) R_rho, R_rho of (0.1, 0.5, 0.2) rad.
    assert np.allclose(b_hat[0], 0.0)
    e0 = rotation_angle(R_hat[0].T @ res.R[0])
    assert 0.4 < e0 < 0.7
    # The estimate error shrinks by orders of magnitude (double pole at -1 rad/s).
    k10 = np.searchsorted(res.t, 10.0)
    assert rotation_angle(R_hat[k10].T @ res.R[k10]) < 1e-2 * e0
    # R_hat stays on SO(3).
    err = np.abs(np.einsum("nji,njk->nik", R_hat, R_hat) - np.eye(3)).max()
    assert err < 1e-9


def test_filter_outputs_columns(runs):
    res = runs["fig5_7_filter_upright"]
    cols, data = trajectory_table(res)
    assert cols[:len(CSV_COLUMNS)] == list(CSV_COLUMNS)
    assert cols[len(CSV_COLUMNS):] == ESTIMATOR_COLUMNS
    assert data.shape == (len(res.t), len(cols))
    assert np.allclose(data[-1, -3:], 0.1, atol=1e-5)


def test_swapping_the_estimator_is_one_argument():
    plant = s.VehiclePlant()
    stages = (s.NestedSaturation(), s.RotationExtraction(s.ConstantHeading([1, 0, 0])),
              s.ModifiedTrace())
    for est in (None, MeasuredState(), ComplementaryFilter()):
        loop = s.build_position_loop(s.VehiclePlant(), *stages, estimator=est)
        names = {sys.get_name() for sys in loop.diagram.GetSystems()}
        assert ("estimator" in names) == (est is not None)
        assert (loop.estimator is None) == (est is None)
    with pytest.raises(ValueError):
        s.build_position_loop(s.VehiclePlant(representation="quaternion"),
                              s.NestedSaturation(), s.QuaternionExtraction(), s.QuaternionPD(),
                              estimator=ComplementaryFilter())
    assert load_scenario(data="estimator: !ComplementaryFilter {kP: 1.0}").estimator.kP == 1.0
    with pytest.raises(ScenarioError):
        load_scenario(data="estimator: !ComplementaryFilter {kP: 0.0}")
    with pytest.raises(ScenarioError):
        load_scenario(data="estimator: !Kalman {}")


def test_old_scenarios_unchanged_bit_for_bit():
    """With no estimator, sensors or disturbance the scenario builds the same diagram
    as the plain builder (no random source) and gives identical numbers."""
    sc = load_scenario(THESIS / "fig5_2_rotation_upside_down.yaml")
    assert sc.estimator is None and sc.sensors is None and sc.disturbance is None
    res = run(sc, duration=2.0, progress=False, backend="diagram")
    assert not any(isinstance(x, RandomSource) for x in res.loop.diagram.GetSystems())
    plant = s.VehiclePlant(mass=2.0, inertia=np.diag([1.2416] * 3))
    loop = s.build_position_loop(plant, sc.translational, sc.extraction, sc.tracker)
    assert ([x.get_name() for x in loop.diagram.GetSystems()]
            == [x.get_name() for x in res.loop.diagram.GetSystems()])
    sim = Simulator(loop.diagram)
    configure_simulator(sim, sc.simulation)
    ctx = sim.get_mutable_context()
    plant.GetMyContextFromRoot(ctx).SetContinuousState(initial_state(sc, plant))
    sim.Initialize()
    for k in range(1, 101):
        sim.AdvanceTo(2.0 * k / 100)
    S = loop.loggers["state"].FindLog(ctx).data().T
    assert S.shape == res.state.shape
    assert np.array_equal(S, res.state)


def test_write_outputs_with_filter(runs, tmp_path):
    import json
    from se3drake.reports.run_outputs import write_outputs
    summ = write_outputs(runs["fig5_10_filter_upside_down"], tmp_path)
    for f in ("estimate_error.png", "bias_estimate.png", "trajectory.png"):
        assert (tmp_path / f).stat().st_size > 10_000 and f in summ["files"]
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["final_bias_error_radps"] < 1e-5
    assert on_disk["final_estimate_error_rad"] < 1e-5
    header = (tmp_path / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header == list(CSV_COLUMNS) + ESTIMATOR_COLUMNS
