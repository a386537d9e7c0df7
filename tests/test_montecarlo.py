"""Monte Carlo of almost-global stability (se3drake.studies.montecarlo) and the short-way law.

* the SO(3) sampler is Haar-uniform: the rotation angle follows (1 - cos th)/pi
  (Kolmogorov-Smirnov distance, fixed seed; a non-uniform sampler fails the same check),
  the mean of R is 0, both quaternion signs are drawn;
* results do not depend on the number of workers nor on which samples a worker ran before;
* a failure is recorded with its initial state and its replay file reproduces it;
* memory stays flat over repeated samples in one process (one diagram, reset per sample);
* unwinding: from a quaternion error near eta = -1, Wen's law rotates almost 2 pi, the
  short-way law about the physical attitude error.
"""

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from se3drake import QuaternionPD
from se3drake.core import geometry as g
from se3drake.studies import montecarlo as mc
from se3drake.studies import montecarlo_sampling
from se3drake.reports import montecarlo_report
from se3drake.studies import montecarlo_comparisons
from se3drake.studies import montecarlo_runner
from se3drake.cli.app import main as cli_main
from se3drake.scenarios.tracking import load_scenario
from se3drake.run.simulate import initial_state, make_plant, run
from se3drake.run.summary import summarize

ROOT = Path(__file__).resolve().parent.parent
ROTATION = ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"
QUATERNION = ROOT / "diagrams/thesis/fig5_5_quaternion_upright.yaml"


# --------------------------------------------------------------------------
# The short-way stabilizer
# --------------------------------------------------------------------------
def test_short_way_torque_is_sign_eta_times_wen():
    """tau = -K_Q sign(eta) q - K_Omega Omega, sign(0) = +1; W = 2 K_Q (1 - |eta|) + ..."""
    sw = QuaternionPD(KQ=7.0, KOmega=3.0, sign="short_way").check()
    wen = QuaternionPD(KQ=7.0, KOmega=3.0, sign="wen").check()
    r = np.random.default_rng(5)
    J = np.diag([1.0, 2.0, 3.0])
    for _ in range(100):
        Q = montecarlo_sampling.uniform_quaternion(r)
        W = r.normal(size=3)
        expected = wen.torque(Q, W) if Q[0] >= 0 else wen.torque(-Q, W)
        np.testing.assert_allclose(sw.torque(Q, W), expected, atol=1e-12)
        # dW/dt = -2 K_Q d|eta|/dt + Omega.J dOmega/dt = -K_Omega |Omega|^2 (eta != 0).
        deta = -0.5 * Q[1:] @ W
        Wdot = np.linalg.solve(J, sw.torque(Q, W) - np.cross(W, J @ W))
        dV = -2 * sw.KQ * np.sign(Q[0]) * deta + W @ J @ Wdot
        assert dV == pytest.approx(-sw.KOmega * W @ W, abs=1e-9)
    Q0 = np.array([0.0, 0.6, 0.0, 0.8])          # eta = 0: sign(0) = +1, Wen's torque
    np.testing.assert_array_equal(sw.torque(Q0, np.zeros(3)), wen.torque(Q0, np.zeros(3)))
    assert np.allclose(sw.torque(-Q0, np.zeros(3)), -wen.torque(Q0, np.zeros(3)))


# --------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------
def _ks_angle(Q):
    """KS distance between the rotation angles of Q and the Haar law F = (th - sin th)/pi."""
    th = np.sort(2.0 * np.arccos(np.clip(np.abs(Q[:, 0]), 0.0, 1.0)))
    n = len(th)
    F = (th - np.sin(th)) / np.pi
    i = np.arange(1, n + 1)
    return max(np.max(i / n - F), np.max(F - (i - 1) / n))


def test_so3_sampler_is_haar_uniform():
    n = 4000
    Q = montecarlo_sampling.uniform_quaternions(np.random.default_rng(2024), n)
    np.testing.assert_allclose(np.linalg.norm(Q, axis=1), 1.0, atol=1e-12)
    crit = 1.63 / np.sqrt(n)                     # KS critical value, 1 % level
    assert _ks_angle(Q) < crit
    R = np.array([g.quat_to_rotation(q) for q in Q])
    # E[R] = 0 for the Haar measure; each entry has variance 1/3, so its mean ~ 0.009.
    assert np.max(np.abs(R.mean(axis=0))) < 0.05
    # The sign is kept: eta < 0 for about half the samples.
    assert abs(np.mean(Q[:, 0] < 0) - 0.5) < 0.03
    # The same check rejects a sampler uniform in the angle (not Haar).
    r = np.random.default_rng(7)
    ang = r.uniform(0, np.pi, n)
    axis = r.normal(size=(n, 3))
    bad = np.array([g.quat_from_axis_angle(a, t) for a, t in zip(axis, ang)])
    assert _ks_angle(bad) > 3 * crit


def test_initial_conditions_boxes_and_prefix():
    sc = load_scenario(QUATERNION)
    sc.target_position = [1.0, -2.0, 3.0]
    big = montecarlo_sampling.draw_initial_conditions(sc, 300, 11, position_range=2.0, velocity_range=1.0,
                                     rate_range=0.5)
    small = montecarlo_sampling.draw_initial_conditions(sc, 6, 11, position_range=2.0, velocity_range=1.0,
                                       rate_range=0.5)
    assert small == big[:6]                    # sample k does not depend on the count
    x = np.array([ic["position"] for ic in big])
    v = np.array([ic["velocity"] for ic in big])
    w = np.array([ic["angular_velocity"] for ic in big])
    assert np.all(np.abs(x - sc.target_position) <= 2.0) and np.all(np.abs(v) <= 1.0)
    assert np.all(np.abs(w) <= 0.5)
    # uniform in the box: the mean offset is near 0, the spread near 2/sqrt(3)
    assert np.max(np.abs((x - sc.target_position).mean(axis=0))) < 0.25
    np.testing.assert_allclose((x - sc.target_position).std(axis=0), 2 / np.sqrt(3), rtol=0.15)
    for ic in big[:20]:
        np.testing.assert_allclose(np.array(ic["attitude"]),
                                   g.quat_to_rotation(np.array(ic["quaternion"])), atol=1e-15)


# --------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------
KEYS = ("converged", "final_position_error_m", "final_attitude_error_rad", "max_excursion_m",
        "settling_time_s", "angle_travelled_rad", "steps", "initial_eta", "final_eta")


def test_results_do_not_depend_on_workers():
    sc = load_scenario(QUATERNION)
    a = mc.run_montecarlo(sc, 6, seed=3, workers=1, duration=1.5, progress=False)
    b = mc.run_montecarlo(sc, 6, seed=3, workers=2, duration=1.5, chunksize=2,
                          progress=False)
    c = mc.run_montecarlo(sc, 6, seed=3, workers=2, duration=1.5, chunksize=1,
                          progress=False)
    # any concurrent.futures.Executor (the hook for Dask's Client.get_executor())
    with ThreadPoolExecutor(max_workers=2) as ex:
        d = mc.run_montecarlo(sc, 6, seed=3, executor=ex, workers=2, duration=1.5,
                              progress=False)
    assert d["executor"] == "ThreadPoolExecutor"
    assert [r["index"] for r in a["results"]] == list(range(6))
    for other in (b, c, d):
        for ra, rb in zip(a["results"], other["results"]):
            for k in KEYS:
                assert ra[k] == rb[k], (ra["index"], k)   # bit for bit
    assert len(b["rss_by_worker"]) == 2 and b["workers"] == 2
    for key in ("samples", "converged", "converged_fraction", "failures", "wall_time_s",
                "settling_time_s", "max_excursion_m", "seed", "workers", "scenario",
                "rss_mb_first", "rss_mb_last", "rss_mb_max"):
        assert key in a
    # a run in a fresh, separately built runner gives the same numbers (no history)
    ic = montecarlo_sampling.draw_initial_conditions(sc, 6, 3)[4]
    fresh = montecarlo_runner.SampleRunner(load_scenario(QUATERNION), 1.5).simulate(ic)
    for k in KEYS:
        assert fresh[k] == a["results"][4][k]


def test_failures_are_recorded_and_replayable(tmp_path):
    sc = load_scenario(QUATERNION)
    res = mc.run_montecarlo(sc, 4, seed=8, workers=1, duration=0.4, progress=False)
    assert res["converged"] == 0 and res["converged_fraction"] == 0.0
    assert len(res["failures"]) == 4
    ics = montecarlo_sampling.draw_initial_conditions(sc, 4, 8)
    assert any(ic["quaternion"][0] < 0 for ic in ics)     # a negative sign to preserve
    paths = montecarlo_report.write_report(res, tmp_path, sc)
    data = json.loads((tmp_path / "montecarlo.json").read_text())
    assert data["samples"] == 4 and len(data["failures"]) == 4
    assert (tmp_path / "montecarlo.md").exists() and (tmp_path / "histograms.png").exists()
    assert len(paths["failures"]) == 4
    plant = make_plant(sc)
    for f, ic in zip(data["failures"], ics):
        assert "not converged" in f["reason"]
        for k in ("position", "velocity", "attitude", "quaternion", "angular_velocity"):
            assert f[k] == ic[k]
        replay = load_scenario(tmp_path / f["replay"])
        assert replay.simulation.duration == 0.4
        x0 = initial_state(replay, plant)
        np.testing.assert_array_equal(
            x0, plant.make_state(ic["position"], ic["velocity"], ic["quaternion"],
                                 ic["angular_velocity"]))
        assert x0[6] == ic["quaternion"][0]                 # the sign survives
    # se3drake simulate on the replay file integrates the same run
    replay = load_scenario(tmp_path / data["failures"][0]["replay"])
    s = summarize(run(replay, progress=False))
    assert s["final_position_error_m"] == pytest.approx(
        data["failures"][0]["final_position_error_m"], abs=1e-9)
    assert s["max_position_error_m"] == pytest.approx(res["results"][0]["max_excursion_m"],
                                                      abs=1e-9)


def test_a_raising_sample_is_a_failure():
    sc = load_scenario(ROTATION)
    res = mc.run_montecarlo(sc, 2, seed=0, workers=1, duration=1.0, max_steps=5,
                            progress=False)
    assert res["raised"] == 2 and res["converged"] == 0
    assert all("step budget" in f["reason"] for f in res["failures"])


def test_memory_stays_flat_with_one_diagram():
    """60 samples in this process: one diagram built, RSS growth < 20 MB.  (Rebuilding
    the diagram per sample was measured at ~0.6 MB each: ~36 MB here.)"""
    sc = load_scenario(QUATERNION)
    builds0 = mc._BUILDS
    res = mc.run_montecarlo(sc, 60, seed=21, workers=1, duration=0.3, progress=False)
    assert mc._BUILDS - builds0 <= 1 and res["diagrams_built"] <= 1
    assert res["rss_mb_growth"] < 20.0
    assert res["rss_mb_first"] <= res["rss_mb_max"] and res["rss_mb_last"] <= res["rss_mb_max"]
    trace = next(iter(res["rss_by_worker"].values()))["rss_mb_trace"]
    assert len(trace) >= 61


def test_unwinding_wen_against_short_way():
    u = montecarlo_comparisons.unwinding_comparison(load_scenario(QUATERNION), perturbation_rad=0.2, duration=4.0)
    assert u["initial_eta"] == pytest.approx(-np.cos(0.1))
    wen, sw = u["laws"]["wen"], u["laws"]["short_way"]
    assert wen["angle_travelled_rad"] > 5.0          # almost 2 pi - 0.2
    assert sw["angle_travelled_rad"] < 1.5           # about the 0.2 rad error
    assert wen["final_eta"] > 0.99 and sw["final_eta"] < -0.99
    assert wen["max_excursion_m"] > 5 * sw["max_excursion_m"]
    assert sw["final_attitude_error_rad"] < 0.05


def test_cli_montecarlo(tmp_path, capsys):
    out = tmp_path / "mc"
    rc = cli_main(["montecarlo", str(ROTATION), "--samples", "2", "--seed", "4",
                   "--workers", "1", "--duration", "0.5", "--out", str(out)])
    assert rc == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["samples"] == 2
    data = json.loads((out / "montecarlo.json").read_text())
    assert data["seed"] == 4 and data["duration_s"] == 0.5
    assert len(list((out / "failures").glob("*.yaml"))) == len(data["failures"])
    assert cli_main(["montecarlo", str(ROTATION), "--samples", "2",
                     "--compare-unwinding", "--out", str(out)]) == 2


def test_dask_local_cluster_gives_the_same_results():
    """The cluster path of issue 6: Dask's Client.get_executor() (a
    concurrent.futures.Executor) on a local cluster of 2 processes gives the serial
    run's numbers bit for bit.  Needs the optional extra ``pip install -e '.[cluster]'``."""
    distributed = pytest.importorskip("distributed")
    sc = load_scenario(QUATERNION)
    a = mc.run_montecarlo(sc, 4, seed=5, workers=1, duration=1.0, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        d = mc.run_montecarlo(sc, 4, seed=5, executor=client.get_executor(), workers=2,
                              duration=1.0, progress=False)
    assert [r["index"] for r in d["results"]] == list(range(4))
    for ra, rd in zip(a["results"], d["results"]):
        for k in KEYS:
            assert ra[k] == rd[k], (ra["index"], k)
