"""The Monte Carlo comparisons: the failure scenario, unwinding against the modified trace
(Theorems 4.3.1 and 4.3.4), paired sign comparison, memory use and rotation damping.
"""

from __future__ import annotations

import copy
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Dict, Optional

import numpy as np

from se3drake.blocks.control.attitude_stabilizer import QuaternionPD
from se3drake.core.geometry import quat_from_axis_angle, quat_multiply, quat_to_rotation
from se3drake.scenarios.tracking import Scenario, dump_scenario, load_scenario, validate
from se3drake.studies.montecarlo_sampling import SampleSetup
from se3drake.studies.montecarlo_runner import SampleRunner, initial_condition, rss_mb
from se3drake.studies.montecarlo_sampling import _dist, draw_initial_conditions


# --------------------------------------------------------------------------
# Replays
# --------------------------------------------------------------------------
def failure_scenario(scenario: Scenario, ic: Dict[str, Any], duration: float,
                     reason: Optional[str] = None, seed=None,
                     setup: Optional[SampleSetup] = None) -> Scenario:
    """The scenario with a sample's initial state and the Monte Carlo duration (with
    ``setup``: the sample's scenario, ``setup.scenario(scenario, ic)``)."""
    setup = SampleSetup() if setup is None else setup
    sc = copy.deepcopy(setup.scenario(scenario, ic))
    sc.initial = initial_condition(ic, scenario.vehicle.representation)
    sc.simulation.duration = float(duration)
    sc.name = f"{scenario.name}_{setup.name_suffix}" + \
        (f"_seed{seed}" if seed is not None else "") + f"_sample{int(ic['index']):05d}"
    why = " ".join(str(reason or "").split())
    if len(why) > 300:
        why = why[:297] + "..."
    sc.description = (f"{setup.label} sample {int(ic['index'])} of {scenario.name}"
                      + (f" (seed {seed})" if seed is not None else "") + f": {why}")
    return sc


# --------------------------------------------------------------------------
# Unwinding
# --------------------------------------------------------------------------
def unwinding_comparison(base: Scenario, perturbation_rad=0.2, axis=(1.0, 0.0, 0.0),
                         duration=40.0, signs=("wen", "short_way")) -> Dict[str, Any]:
    """Quaternion unwinding: Wen's law against ``short_way`` from eta near -1.

    The vehicle starts at rest at its hover point, at the hover attitude rotated by
    ``perturbation_rad`` about the body ``axis``, but with the *opposite* quaternion:
    ``Q0 = -Qbar * (cos(d/2), sin(d/2) a)``, so the quaternion error is
    ``Q_d^-1 Q0 = -(cos(d/2), sin(d/2) a)``, ``eta = -cos(d/2)``: the physical attitude
    error is ``d``.  Each law in ``signs`` runs from there (same gains as the base).

    Returns:
        dict with the start and, per law, ``angle_travelled_rad`` (integral of
        ``|Omega| dt``), ``max_excursion_m`` (largest ``||x - xbar||``), the initial and
        final ``eta``, the final errors and the trajectory (t, angle travelled so far,
        ``||x - xbar||``, eta) for plotting.
    """
    validate(base)
    if not isinstance(base.tracker, QuaternionPD):
        raise ValueError("unwinding_comparison needs a quaternion loop (QuaternionPD tracker)")
    xbar = np.asarray(base.target_position, dtype=float)
    Qbar = base.extraction.check().hover_quaternion(xbar)
    dQ = quat_from_axis_angle(np.asarray(axis, dtype=float), perturbation_rad)
    Q0 = -quat_multiply(Qbar, dQ)
    ic = {"index": 0, "position": xbar.tolist(), "velocity": [0.0, 0.0, 0.0],
          "quaternion": Q0.tolist(), "attitude": quat_to_rotation(Q0).tolist(),
          "angular_velocity": [0.0, 0.0, 0.0]}
    out = {"scenario": base.name, "perturbation_rad": float(perturbation_rad),
           "axis": [float(a) for a in axis], "initial_quaternion": Q0.tolist(),
           "hover_quaternion": Qbar.tolist(), "initial_eta": float(Qbar @ Q0),
           "duration_s": float(duration), "laws": {}}
    for sign in signs:
        sc = copy.deepcopy(base)
        sc.tracker = QuaternionPD(KQ=base.tracker.KQ, KOmega=base.tracker.KOmega, sign=sign)
        sc.name = f"{base.name}_{sign}"
        runner = SampleRunner(sc, duration)
        rec = runner.simulate(ic, keep_trajectory=True)
        tr = rec.pop("trajectory")
        t, S = tr["t"], tr["state"]
        W = np.linalg.norm(S[:, 10:13], axis=1)
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (W[1:] + W[:-1]) * np.diff(t))])
        Q = S[:, 6:10] / np.linalg.norm(S[:, 6:10], axis=1, keepdims=True)
        rec["trajectory"] = {"t": t.tolist(), "angle_travelled_rad": cum.tolist(),
                             "distance_m": np.linalg.norm(S[:, 0:3] - xbar, axis=1).tolist(),
                             "eta": (Q @ Qbar).tolist()}
        rec.pop("rss_mb", None)
        out["laws"][sign] = rec
    return out


def paired_sign_comparison(wen: Dict[str, Any], short: Dict[str, Any]) -> Dict[str, Any]:
    """Wen's law against the short-way law on the same samples, split by the sign of the
    initial quaternion error eta0 (the two runs must share seed and samples)."""
    a, b = wen["results"], short["results"]
    if [r["index"] for r in a] != [r["index"] for r in b]:
        raise ValueError("paired_sign_comparison needs runs over the same samples")
    out: Dict[str, Any] = {}
    for name, keep in (("eta0_negative", lambda e: e < 0), ("eta0_nonnegative", lambda e: e >= 0)):
        idx = [i for i, r in enumerate(a) if r["initial_eta"] is not None
               and keep(r["initial_eta"])]
        row = {"n": len(idx)}
        for law, res in (("wen", a), ("short_way", b)):
            sel = [res[i] for i in idx]
            row[law] = {"converged": sum(r["converged"] for r in sel),
                        "angle_travelled_rad": _dist(r["angle_travelled_rad"] for r in sel),
                        "max_excursion_m": _dist(r["max_excursion_m"] for r in sel),
                        "settling_time_s": _dist(r["settling_time_s"] for r in sel)}
        out[name] = row
    out["wen_failures"] = [
        {"index": ra["index"], "initial_eta": ra["initial_eta"], "reason": ra["reason"],
         "wen_max_excursion_m": ra["max_excursion_m"],
         "wen_angle_travelled_rad": ra["angle_travelled_rad"],
         "short_way_converged": rb["converged"],
         "short_way_settling_time_s": rb["settling_time_s"],
         "short_way_max_excursion_m": rb["max_excursion_m"],
         "short_way_angle_travelled_rad": rb["angle_travelled_rad"]}
        for ra, rb in zip(a, b) if not ra["converged"]]
    return out


# --------------------------------------------------------------------------
# Memory: one diagram reused against one diagram per sample
# --------------------------------------------------------------------------
def _memory_probe(scenario_yaml: str, mode: str, samples: int, duration: float, seed: int):
    sc = load_scenario(data=scenario_yaml)
    ics = draw_initial_conditions(sc, samples, seed)
    rss0 = rss_mb()
    trace = []
    wall0 = time.perf_counter()
    runner = SampleRunner(sc, duration) if mode == "reuse" else None
    for ic in ics:
        if mode == "rebuild":
            runner = SampleRunner(sc, duration)
        runner.simulate(ic)
        trace.append(rss_mb())
    return {"mode": mode, "samples": samples, "duration_s": duration,
            "rss_mb_before_build": rss0, "rss_mb_trace": trace,
            "rss_mb_growth": trace[-1] - trace[0],
            "rss_mb_per_sample": float(np.polyfit(np.arange(len(trace)), trace, 1)[0])
            if len(trace) > 1 else 0.0,
            "wall_s": time.perf_counter() - wall0}


def memory_comparison(scenario: Scenario, samples=40, duration=1.0, seed=0) -> Dict[str, Any]:
    """RSS over ``samples`` runs, each mode in a fresh process: one diagram reset per
    sample (``reuse``) against a new diagram per sample (``rebuild``)."""
    text = dump_scenario(scenario)
    out = {}
    for mode in ("reuse", "rebuild"):
        with ProcessPoolExecutor(max_workers=1) as ex:
            out[mode] = ex.submit(_memory_probe, text, mode, samples, duration, seed).result()
    return out


# --------------------------------------------------------------------------
# The rotation loop's damping
# --------------------------------------------------------------------------
def rotation_damping_check(sc: Scenario, n_check=4, seed=1, duration=25.0) -> Dict[str, Any]:
    """Why the rotation loop travels a large angle: (5.3) linearised at I per axis,
    J theta'' + K_Omega theta' + K_R (A - a_i) theta = 0, and its damping ratios; and the
    angle travelled by the first ``n_check`` samples (``seed``, ``duration``) with the
    scenario's rate gain and with five times it."""
    st = sc.tracker.check()
    J = float(np.asarray(sc.vehicle.inertia, dtype=float)[0, 0])
    A = float(np.sum(st._a))
    zeta = [st.KOmega / (2.0 * np.sqrt(J * st.KR * (A - a))) for a in st._a]
    # The same first samples with five times the rate gain (damping ratio ~0.9).
    ics = draw_initial_conditions(sc, n_check, seed)
    stiff = copy.deepcopy(sc)
    stiff.tracker.KOmega = 5.0 * st.KOmega
    base_r, stiff_r = SampleRunner(sc, duration), SampleRunner(stiff, duration)
    a0 = [base_r.simulate(ic)["angle_travelled_rad"] for ic in ics]
    a1 = [stiff_r.simulate(ic)["angle_travelled_rad"] for ic in ics]
    return {"J": J, "KR": st.KR, "KOmega": st.KOmega, "a": st._a, "A": A, "zeta": zeta,
            "angle_travelled_rad": a0, "angle_travelled_rad_stiff": a1,
            "stiff_zeta": 5.0 * zeta[1]}
