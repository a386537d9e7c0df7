"""A Monte Carlo of a tracking file (a moving reference) on the compiled integrator: the
divergence check reads x_d(t) from the loop's reference output in C, the final attitude
error is read at the run's last time and state, and every record is the one Drake's
Simulator gives (the same steps, errors, statuses and verdicts, bit for bit).
"""

from pathlib import Path

import numpy as np

from se3drake.scenarios.tracking import load_scenario
from se3drake.studies.montecarlo import run_montecarlo

ROOT = Path(__file__).resolve().parents[1]

#: the record's keys that are measurements of the machine, not of the run.
WALL = {"wall_s", "rss_mb", "build_s"}


def test_a_tracking_monte_carlo_runs_compiled_with_drakes_records():
    sc = load_scenario(ROOT / "diagrams" / "tracking" / "circle_r10_v3.yaml")
    a, b = (run_montecarlo(sc, 4, 3, workers=1, duration=3.0, progress=False, stepper=s)
            for s in ("compiled", "drake"))
    assert (a["stepper"], b["stepper"]) == ("compiled", "drake")
    assert a["stepper_note"] is None
    assert len(a["results"]) == len(b["results"]) == 4
    for x, y in zip(a["results"], b["results"]):
        assert x.keys() == y.keys()
        for k in x.keys() - WALL:
            same = x[k] == y[k] or (isinstance(x[k], float) and np.isnan(x[k])
                                    and np.isnan(y[k]))
            assert same, (x["index"], k, x[k], y[k])
        # the errors are to the moving x_d(t): the final one is at x_d(3 s), not xbar
        assert x["final_position_error_m"] > 0 and x["steps"] > 10
