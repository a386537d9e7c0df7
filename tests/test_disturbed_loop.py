"""The disturbed runs of Section 5.4 (Figures 5.3-5.4): noise on the applied force and
torque and on the measurements, the raw measurements fed back (no filter), from the
shipped scenario files."""

from pathlib import Path

import numpy as np
import pytest

from se3drake.scenarios.tracking import load_scenario
from se3drake.run.tables import CSV_COLUMNS, trajectory_table
from se3drake.run.simulate import run
from se3drake.run.summary import summarize

THESIS = Path(__file__).resolve().parents[1] / "diagrams" / "thesis"
DISTURBED = ["fig5_3_rotation_upright_disturbed", "fig5_4_rotation_upside_down_disturbed"]
#: The disturbed runs settle in this ball around the hover point (measured: max |x| over
#: t in [15, 20] s is 0.25 m for both; 0.5 m leaves room for a different noise sequence).
DISTURBED_RADIUS = 0.5


@pytest.fixture(scope="module", params=DISTURBED)
def disturbed(request):
    return run(load_scenario(THESIS / f"{request.param}.yaml"), progress=False)


def test_disturbed_loop_stays_near_hover(disturbed):
    res = disturbed
    late = res.t >= 15.0
    e = np.linalg.norm(res.x - np.asarray(res.scenario.target_position), axis=1)
    assert e[late].max() < DISTURBED_RADIUS
    assert e[0] == pytest.approx(np.sqrt(3.0))
    # The noise acts: the attitude keeps oscillating (nonzero rates at the end) ...
    w = np.linalg.norm(res.Omega[late], axis=1)
    assert np.sqrt(np.mean(w ** 2)) > 0.5
    # ... but stays bounded near the hover attitude (tilt below 45 degrees).
    tilt = np.degrees(np.arccos(np.clip(res.R[late][:, 2, 2], -1, 1)))
    assert tilt.max() < 45.0
    # The raw measurements are fed back: no filter columns.
    assert "b_hat" not in res.extra
    cols, data = trajectory_table(res)
    assert cols == list(CSV_COLUMNS) and "final_bias_error_radps" not in summarize(res)
