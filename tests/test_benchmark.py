"""Smoke test of the speed benchmark (``se3drake benchmark --quick``).

The physics check: the fused baseline (one numpy function f(t, s) calling the pure
laws) and the Drake diagram of Figure 4.1 are the same closed loop, so integrated by
the same integrator at the same accuracy they reach the same final state, to within
the integration tolerance; a fused loop with another attitude gain does not.
"""

import dataclasses

import numpy as np
import pytest

from se3drake.studies import benchmark as bm
from se3drake.reports import benchmark_report
from se3drake.blocks.control.attitude_stabilizer import ModifiedTrace


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("benchmark") / "b.md"
    assert benchmark_report.main(out, quick=True) == 0
    return out, list(bm.LAST_RUN)


def _tolerance(accuracy, state):
    return accuracy * (1.0 + np.abs(state))


def test_report_is_written_with_a_table_per_scenario(quick):
    out, results = quick
    text = out.read_text()
    assert "se3drake benchmark" in text
    assert "nproc" in text and "drake" in text
    for name in bm.SCENARIOS:
        assert f"### {name}" in text
        assert f"| {name} | **" in text          # the row at the scenario's accuracy
    for section in ("## Accuracy study", "## Pure callbacks", "## Profile"):
        assert section in text
    assert [r.name for r in results] == list(bm.SCENARIOS)


def test_fused_baseline_and_diagram_reach_the_same_final_state(quick):
    _, results = quick
    for res in results:
        for row in res.rows:
            d, f = row["diagram"], row["fused"]
            assert d.duration == f.duration == 2.0
            x0 = bm.FusedLoop(bm.load_thesis_scenario(res.name)).initial_state()
            assert np.linalg.norm(d.final_state[0:6] - x0[0:6]) > 0.1   # it did move
            assert np.all(np.abs(d.final_state - f.final_state)
                          <= _tolerance(row["accuracy"], d.final_state)), res.name


def test_a_different_closed_loop_is_told_apart():
    # Negative control of the check above: K_R = 150 instead of 200 in the fused loop.
    sc = bm.load_thesis_scenario("fig5_2_rotation_upside_down")
    acc = sc.simulation.accuracy
    other = dataclasses.replace(sc, tracker=ModifiedTrace(KR=150.0, KOmega=8.0,
                                                          a=[0.9, 1.0, 1.1]))
    d = bm.timed_run("diagram", sc, acc, 2.0)
    f = bm.timed_run("fused", other, acc, 2.0)
    assert np.any(np.abs(d.final_state - f.final_state) > _tolerance(acc, d.final_state))


def test_accuracy_study_measures_a_small_nonzero_deviation(quick):
    _, results = quick
    for res in results:
        row = res.row(res.scenario_accuracy)
        # A reference run differs from an accuracy-1e-4 run, but by far less than 1 mm.
        assert 0.0 < row["deviation"] < 1e-3, (res.name, row["deviation"])
