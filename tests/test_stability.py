"""Stability reports on the manifold: `se3drake linearize` (se3drake/studies/stability.py)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from se3drake.core.geometry import so3_exp
from se3drake.scenarios.tracking import load_scenario
from se3drake.studies.stability import linearize_scenario, reduce_to_tangent, tangent_bases

ROOT = Path(__file__).resolve().parent.parent
#: The four noise-free Chapter 5 loops (Figures 5.1, 5.2, 5.5, 5.6).
THESIS = [ROOT / "diagrams" / "thesis" / f"{n}.yaml" for n in (
    "fig5_1_rotation_upright", "fig5_2_rotation_upside_down",
    "fig5_5_quaternion_upright", "fig5_6_quaternion_upside_down")]


@pytest.mark.parametrize("path", THESIS, ids=lambda p: p.stem)
def test_thesis_loops_are_stable_on_the_manifold(path):
    r = linearize_scenario(load_scenario(path))
    assert r["verdict"] == "asymptotically stable" and r["stable"]
    assert r["tangent_dimension"] == 12 and len(r["eigenvalues"]) == 12
    # Exactly the embedding's extra directions are reported as spurious, at -k_manifold.
    n_normal = r["embedding_dimension"] - 12
    assert len(r["spurious_eigenvalues"]) == n_normal == (6 if "rotation" in path.stem else 1)
    assert np.allclose(r["spurious_eigenvalues"], [[-10.0, 0.0]] * n_normal)
    assert r["tangent_invariance_residual"] < 1e-9
    # Block-by-block design prediction: (s + 1)^2 per axis for Table 5.2, and the
    # linearised attitude error dynamics.
    assert r["prediction_max_deviation"] < 1e-5
    assert r["spectral_abscissa"] == pytest.approx(-1.0, abs=1e-5)


def test_broken_diagram_is_reported_unstable():
    r = linearize_scenario(load_scenario(ROOT / "diagrams/broken/quaternion_printed_sign.yaml"))
    assert r["verdict"] == "unstable" and not r["stable"]
    # The printed sign makes the attitude error a saddle: J s^2 + K_Omega s - K_Q/2 = 0.
    J, KO, KQ = 1.2416, 30.0, 160.0
    s_plus = (-KO + np.sqrt(KO ** 2 + 4 * J * KQ / 2)) / (2 * J)
    assert r["spectral_abscissa"] == pytest.approx(s_plus, rel=1e-6)


def test_euler_plant_has_no_spurious_modes():
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_1_rotation_upright.yaml")
    sc.vehicle.representation = "euler"
    r = linearize_scenario(sc)
    assert r["stable"] and r["spurious_eigenvalues"] == []
    assert r["prediction_max_deviation"] < 1e-5


def test_tangent_reduction_of_a_known_matrix():
    """A flow on SO(3) x R^3 with a known tangent spectrum: the reduction recovers it."""
    import se3drake as s
    plant = s.VehiclePlant()
    R = so3_exp([0.3, -0.2, 1.1])
    T, N = tangent_bases(plant, R)
    # Build A = B diag-blocks B^-1 with chosen tangent / normal blocks.
    rng = np.random.default_rng(0)
    At = rng.normal(size=(12, 12))
    An = -3.0 * np.eye(N.shape[1])
    X = rng.normal(size=(12, N.shape[1]))
    B = np.hstack([T, N])
    A = B @ np.block([[At, X], [np.zeros((N.shape[1], 12)), An]]) @ np.linalg.inv(B)
    At2, An2, resid = reduce_to_tangent(A, T, N)
    assert np.allclose(At2, At) and np.allclose(An2, An) and resid < 1e-10


def test_cli_linearize_writes_the_documented_files(tmp_path):
    r = subprocess.run([sys.executable, "-m", "se3drake", "linearize",
                        str(ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"),
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "asymptotically stable" in r.stdout
    rep = json.loads((tmp_path / "stability.json").read_text())
    for key in ("equilibrium", "eigenvalues", "spurious_eigenvalues", "stable",
                "spectral_abscissa"):
        assert key in rep
    assert all(len(z) == 2 for z in rep["eigenvalues"])
    assert (tmp_path / "stability.md").read_text().count("|") > 20
    assert (tmp_path / "pole_map.png").stat().st_size > 10_000


def _shipped():
    from se3drake.reports.report import linearizable_diagrams
    return linearizable_diagrams()


@pytest.mark.parametrize("path", _shipped(), ids=lambda p: p.stem)
def test_committed_stability_reports_are_current(path):
    """analysis/stability/<name>/stability.json is what `se3drake report` gives today."""
    sc = load_scenario(path)
    committed = ROOT / "analysis" / "stability" / sc.name / "stability.json"
    assert committed.exists(), f"run `se3drake report`: {committed} is missing"
    old = json.loads(committed.read_text())
    new = linearize_scenario(sc)
    assert old["verdict"] == new["verdict"]

    def key(z):
        return (round(z[0], 4), round(abs(z[1]), 4), z[1])

    a = np.array(sorted(old["eigenvalues"], key=key))
    b = np.array(sorted(new["eigenvalues"], key=key))
    assert a.shape == b.shape
    za, zb = a[:, 0] + 1j * a[:, 1], b[:, 0] + 1j * b[:, 1]
    # A repeated eigenvalue of a defective matrix (the filter's double pole at -1 per
    # axis: s^2 + k_P s + k_I) moves by sqrt(round-off): its copies may split by 4e-4
    # between machines (seen here).  The mean of such a cluster is well conditioned:
    # compare clusters by their means, and the others one by one.
    clustered = np.array([np.sum(np.abs(za - z) < 1e-3) > 1 for z in za])
    assert np.max(np.abs(za[~clustered] - zb[~clustered]), initial=0.0) < 1e-6
    for z in za[clustered]:
        near_a, near_b = za[np.abs(za - z) < 2e-3], zb[np.abs(zb - z) < 2e-3]
        assert len(near_a) == len(near_b)
        assert abs(near_a.mean() - near_b.mean()) < 1e-6
    assert len(old["spurious_eigenvalues"]) == len(new["spurious_eigenvalues"])


# ----------------------------------------------------------------------------------------
# Loops with the complementary filter (4.9)
# ----------------------------------------------------------------------------------------

FILTER = [ROOT / "diagrams" / "thesis" / f"{n}.yaml" for n in (
    "fig5_7_filter_upright", "fig5_10_filter_upside_down")]


@pytest.mark.parametrize("path", FILTER, ids=lambda p: p.stem)
def test_filter_loops_are_analysed_on_the_manifold(path):
    """R_hat (9) and b_hat (3) join the state: 30 numbers, 18 tangent directions, 12
    spurious normal ones (6 of R, 6 of R_hat, both at -k_manifold = -10); the
    equilibrium has R_hat = Rbar and b_hat = the gyro bias."""
    sc = load_scenario(path)
    r = linearize_scenario(sc)
    assert r["verdict"] == "asymptotically stable" and r["stable"]
    assert r["embedding_dimension"] == 30 and r["tangent_dimension"] == 18
    assert len(r["eigenvalues"]) == 18
    assert np.allclose(r["spurious_eigenvalues"], [[-10.0, 0.0]] * 12)
    assert r["tangent_invariance_residual"] < 1e-9
    eq = r["equilibrium"]
    assert np.allclose(eq["attitude_estimate"], eq["rotation_matrix"])
    assert np.allclose(eq["bias_estimate"], sc.sensors.gyro_bias)
    # design check: translational (s+1)^2 and filter (s+1)^2 per axis give -1 twelve
    # times in Jordan chains, computed only to ~eps^(1/4); the sum (trace) is exact.
    lam = np.array([complex(*z) for z in r["eigenvalues"]])
    pred = np.array([complex(*z) for z in r["predicted_eigenvalues"]])
    assert len(pred) == 18 and r["prediction_max_deviation"] < 1e-3
    assert abs(lam.sum() - pred.sum()) < 1e-8
    assert np.sum(np.abs(lam + 1.0) < 1e-3) == 12
    assert "attitude_estimate" in {g for m in r["modes"] for g in m["share"]}


@pytest.mark.parametrize("form", ["direct", "passive"])
def test_filter_error_poles_are_s2_kP_s_kI(form):
    """With distinct gains the filter's own poles stand apart: roots of
    s^2 + k_P s + k_I, three times each, both forms (the passive form's extra term
    is second order at Omega = 0)."""
    sc = load_scenario(FILTER[0])
    sc.estimator.kP, sc.estimator.kI, sc.estimator.form = 3.0, 0.7, form
    r = linearize_scenario(sc)
    assert r["prediction_max_deviation"] < 1e-6
    lam = np.array([complex(*z) for z in r["eigenvalues"]])
    for s in np.roots([1.0, 3.0, 0.7]):
        assert np.sum(np.abs(lam - s) < 1e-6) == 3
    assert np.allclose(r["filter_error_poles"],
                       [[z.real, z.imag] for z in np.roots([1.0, 3.0, 0.7])])
    # the bias estimate's direction is a genuine (tangent) state: 3 more modes than
    # the attitude estimate alone would give
    shares = [m["share"]["bias_estimate"] for m in r["modes"]]
    assert sum(x > 0.01 for x in shares) >= 3


def test_noise_is_removed_and_biased_raw_measurements_are_refused():
    from se3drake.studies.stability import linearizable
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_3_rotation_upright_disturbed.yaml")
    why = linearizable(sc)
    assert why is not None and "MeasuredState" in why and "not an equilibrium" in why
    with pytest.raises(ValueError, match="not analysed"):
        linearize_scenario(sc)
    # zero bias: the raw measurements are exact once the noise is removed
    sc.sensors.gyro_bias = [0.0, 0.0, 0.0]
    r = linearize_scenario(sc)
    assert r["stable"] and r["embedding_dimension"] == 18
    assert any("disturbance" in x for x in r["removed_for_analysis"])
    assert any("sensor noise" in x for x in r["removed_for_analysis"])
    ref = linearize_scenario(load_scenario(ROOT / "diagrams/thesis/fig5_1_rotation_upright.yaml"))
    a = np.array(sorted(map(tuple, r["eigenvalues"])))
    b = np.array(sorted(map(tuple, ref["eigenvalues"])))
    assert np.max(np.abs(a - b)) < 1e-6            # TRIAD of exact directions is R


def test_sampled_data_loops_are_sent_to_delay_margin():
    from se3drake.blocks.sample_and_hold import SampleAndHold
    from se3drake.studies.stability import linearizable
    sc = load_scenario(THESIS[1])
    sc.sample_and_hold = SampleAndHold(0.005, 0.01, ["u2"])
    assert "delay-margin" in linearizable(sc)
