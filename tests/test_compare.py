"""Controller comparison and the Lee-Leok-McClamroch tracker (se3drake/studies/compare.py,
se3drake/blocks/control/geometric_tracker.py)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from se3drake.blocks.control.attitude_tracker import tracking_torque
from se3drake.blocks.control.geometric_tracker import LeeGeometric
from se3drake.core.geometry import hat, so3_exp

ROOT = Path(__file__).resolve().parent.parent


def test_lee_torque_is_the_thesis_tracker_with_its_own_tau_d():
    """The docstring's claim: Lee's M equals (4.6) with
    tau_d = -k_R e_R - k_Omega Omegat + Omegat x J Omegat (the feed-forwards coincide)."""
    rng = np.random.default_rng(3)
    J = np.array([[1.2, 0.1, -0.05], [0.1, 1.0, 0.08], [-0.05, 0.08, 0.9]])
    law = LeeGeometric(KR=37.0, KOmega=5.0).check()
    for _ in range(20):
        Rd, R = so3_exp(rng.normal(size=3) * 2), so3_exp(rng.normal(size=3) * 2)
        W, Wd, Wd1 = rng.normal(size=(3, 3))
        u1 = 19.0
        f, M = law.control((u1, Rd, Wd, Wd1), R, W, J)
        Rt = Rd.T @ R
        eR = 0.5 * np.array([Rt[2, 1] - Rt[1, 2], Rt[0, 2] - Rt[2, 0], Rt[1, 0] - Rt[0, 1]])
        tau, _ = tracking_torque(Rt, W, Wd, Wd1, J,
                                 lambda Wt: -37.0 * eR - 5.0 * Wt + np.cross(Wt, J @ Wt))
        assert np.allclose(M, tau, atol=1e-10)
        # Projected thrust: f = -T_d . R e3 with T_d = -u1 R_d e3.
        assert f == pytest.approx(-(-u1 * Rd[:, 2]) @ R[:, 2])


def test_lee_check_rejects_bad_gains():
    with pytest.raises(ValueError, match="k_R > 0"):
        LeeGeometric(KR=0.0).check()


def test_compare_command_tables_the_trackers(tmp_path):
    files = [str(ROOT / "diagrams/compare" / f) for f in
             ("tracker_thesis_rotation.yaml", "tracker_lee_geometric.yaml")]
    r = subprocess.run([sys.executable, "-m", "se3drake", "compare", *files, "--out",
                        str(tmp_path), "--duration", "15"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rows = json.loads((tmp_path / "comparison.json").read_text())
    assert [row["scenario"] for row in rows] == ["tracker_thesis_rotation",
                                                 "tracker_lee_geometric"]
    for row in rows:
        assert row["final_position_error_m"] < 1e-2      # both converge
        assert row["torque_effort_N2m2s"] > 0 and row["thrust_effort_Ns"] > 0
        # Hover needs about m g for the whole run: the thrust integral is near m g T.
        assert row["thrust_effort_Ns"] == pytest.approx(2.0 * 9.81 * 15.0, rel=0.15)
    # Lee's projected thrust is negative while the vehicle is upside down; (4.6)'s is not.
    assert rows[1]["min_thrust_N"] < 0 < rows[0]["min_thrust_N"]
    md = (tmp_path / "comparison.md").read_text()
    assert "settling (s)" in md and md.count("\n|") >= 4
    assert (tmp_path / "comparison.png").stat().st_size > 10_000
