"""The data of the robustness record: the loops compared, the predictions, the equilibrium
diagnostic and the record study (with, under ``"integral"``, the rows with integral action
and the drag-aware feed-forward of :mod:`se3drake.studies.robustness_integral`).
"""

from __future__ import annotations

import copy
import math
import os
import sys
import time
from typing import Any, Dict

import numpy as np

from se3drake.core._system import ieee_arithmetic
from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.blocks.control.saturated_pd import SaturatedPD
from se3drake.core.files import shipped
from se3drake.run.simulate import build, configure_simulator, initialize_context
from se3drake.scenarios.robustness import RobustnessSpec
from se3drake.scenarios.tracking import Scenario, load_scenario
from se3drake.studies.robustness import RobustnessSetup, run_robustness
from se3drake.studies.robustness_integral import integral_study
from se3drake.studies.robustness_predictions import (
    attitude_bias_factor,
    corrected_offset,
    force_for_offset,
    holding_limit,
    steady_offset,
)
from se3drake.studies.robustness_sweep import SweepChain, sweep
from se3drake.studies.workers import ignore_sigint as _ignore_sigint
from se3drake.studies.workers import stop_pool as _stop_pool


RECORD_COMMAND = "python -m se3drake.reports.robustness_record --record"


# --------------------------------------------------------------------------
# The report of record: analysis/robustness.md
# --------------------------------------------------------------------------
#: (label, scenario file, saturated-PD levels M per axis or None for the file's (5.1)).
LOOPS = [
    ("rotation, nested saturation (5.1)", "diagrams/thesis/fig5_2_rotation_upside_down.yaml",
     None),
    ("rotation, saturated PD", "diagrams/thesis/fig5_2_rotation_upside_down.yaml",
     [5.0, 5.0, 5.0]),
    ("quadrotor, nested saturation (5.1)", "diagrams/quadrotor_hover.yaml", None),
    ("quadrotor, saturated PD", "diagrams/quadrotor_hover.yaml", [3.0, 3.0, 3.0]),
]


#: The record's settings (all stated in the report).
RECORD = {"duration_s": 20.0, "tolerance_m": 0.5, "rotor_drag": [0.3, 0.3, 0.0],
          "wind_max": 6.0, "wind_resolution": 0.1, "mass_max_delta": 0.16,
          "mass_resolution": 0.000625, "points": 3, "holding_duration_s": 60.0,
          "holding_factors": (0.95, 1.05)}


def saturated_pd_twin(sc: Scenario, M) -> Scenario:
    """The loop with ``translational: !SaturatedPD`` of the same linear poles as its
    (5.1): (5.1) linearised is ``e'' = -K1 e - (K2 + K1/K2) e'``, so ``kx = K1``,
    ``kv = K2 + K1/K2``; saturation levels ``M``."""
    ns = sc.translational
    K1 = np.asarray(ns.K1, dtype=float)
    K2 = np.asarray(ns.K2, dtype=float)
    out = copy.deepcopy(sc)
    out.translational = SaturatedPD(kx=K1.tolist(), kv=(K2 + K1 / K2).tolist(),
                                    M=[float(m) for m in M])
    out.name = f"{sc.name}_saturated_pd"
    out.description = (f"{sc.description} With translational: !SaturatedPD (kx = K1, "
                       "kv = K2 + K1/K2: the linear poles of the nested saturation).")
    return out


def record_loops():
    """[(label, file, scenario)] of :data:`LOOPS`."""
    out = []
    for label, rel, M in LOOPS:
        sc = load_scenario(shipped(rel))
        if M is not None:
            sc = saturated_pd_twin(sc, M)
        out.append((label, rel, sc))
    return out


def _law_text(law) -> str:
    if isinstance(law, NestedSaturation):
        return (f"!NestedSaturation M1 = {law.M1[0]:g}, M2 = {law.M2[0]:g}, K1 = {law.K1[0]:g}, "
                f"K2 = {law.K2[0]:g}")
    return f"!SaturatedPD kx = {law.kx[0]:g}, kv = {law.kv[0]:g}, M = {law.M[0]:g}"


def predictions(sc: Scenario, drag_x: float, tolerance: float) -> Dict[str, Any]:
    """The predictions of a loop (controller mass m, gravity g, rotor drag d): the
    static equilibrium of the law, and for the wind also with the attitude bias
    (:func:`se3drake.studies.robustness_predictions.attitude_bias_factor`)."""
    m, g, law = float(sc.vehicle.mass), float(sc.vehicle.gravity), sc.translational
    a_h = force_for_offset(law, tolerance, axis=0)
    a_v = force_for_offset(law, tolerance, axis=2)
    kappa = attitude_bias_factor(sc, tolerance, axis=0)
    outer = float(law.M2[0]) if isinstance(law, NestedSaturation) else float(law.M[0])
    tk = sc.tracker
    return {"wind_ball": m * a_h / drag_x,
            "kappa": kappa,
            "wind_ball_corrected": m * a_h / ((kappa or 1.0) * drag_x),
            "wind_holding": m * holding_limit(law, 0) / drag_x,
            "wind_outer": m * outer / drag_x, "mass_up": 1.0 + a_v / g,
            "mass_down": 1.0 - a_v / g, "mass": m, "gravity": g,
            "tracker": {"KR": getattr(tk, "KR", None), "KOmega": getattr(tk, "KOmega", None),
                        "a": list(getattr(tk, "a", []) or [])}}


@ieee_arithmetic
def equilibrium_diagnostic(sc: Scenario, spec: RobustnessSpec, parameters: Dict[str, Any],
                           duration: float) -> Dict[str, Any]:
    """One run (diagram backend) of the loop with ``parameters``: at the end, the
    law's T_d against the thrust applied, the angle between the thrust direction and
    the desired one, the feed-forward dT_d/dt and the position offset."""
    from pydrake.systems.analysis import Simulator

    s2 = RobustnessSetup(spec, sc, duration).scenario(sc, {"parameters": parameters})
    loop = build(s2, log=False)
    sim = Simulator(loop.diagram)
    configure_simulator(sim, s2.simulation)
    ctx = sim.get_mutable_context()
    initialize_context(s2, loop, ctx)
    sim.Initialize()
    sim.AdvanceTo(duration)
    tr = loop.translational
    jet = np.asarray(tr.GetOutputPort("tx_jet").Eval(tr.GetMyContextFromRoot(ctx)), float)
    pctx = loop.plant.GetMyContextFromRoot(ctx)
    x = pctx.get_continuous_state_vector().CopyToVector()
    R = loop.plant.rotation_from_state(x)
    u = np.asarray(loop.plant.GetInputPort("control").Eval(pctx), dtype=float)
    Td, dTd = jet[0:3], jet[3:6]
    thrust = -u[0] * (R @ np.array([0.0, 0.0, 1.0]))
    c = float(np.dot(-Td / np.linalg.norm(Td), R[:, 2]))
    xbar = np.asarray(sc.target_position, dtype=float)
    return {"parameters": parameters, "position_error": (x[0:3] - xbar).tolist(),
            "distance_m": float(np.linalg.norm(x[0:3] - xbar)),
            "speed_mps": float(np.linalg.norm(x[3:6])),
            "T_d": Td.tolist(), "dT_d_dt": dTd.tolist(), "thrust": thrust.tolist(),
            "kappa": float(abs(Td[0]) / abs(thrust[0])) if thrust[0] != 0 else None,
            "thrust_angle_rad": float(math.acos(max(-1.0, min(1.0, c))))}


def record_study(workers: int = 2, stream=None, settings=None, integral=True,
                 integral_settings=None) -> Dict[str, Any]:
    """Run the record's sweeps, holding checks and diagnostics (module doc) and, with
    ``integral``, the rows with integral action and the drag-aware feed-forward
    (:func:`se3drake.studies.robustness_integral.integral_study`, its settings updated by
    ``integral_settings``) under ``"integral"``; ``"runs"`` counts both."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    from concurrent.futures import ProcessPoolExecutor

    st = dict(RECORD, **(settings or {}))
    T, tol = float(st["duration_s"]), float(st["tolerance_m"])
    d_x = float(st["rotor_drag"][0])
    spec = RobustnessSpec(wind_speed=[0.0, float(st["wind_max"])],
                          mass_scale=[1.0 - st["mass_max_delta"], 1.0 + st["mass_max_delta"]],
                          tolerance_m=tol, rotor_drag=list(st["rotor_drag"]))
    chains = [SweepChain("wind", "wind_speed", 0.0, 1.0, float(st["wind_max"]),
                         float(st["wind_resolution"])),
              SweepChain("mass_up", "mass_scale", 1.0, 1.0, float(st["mass_max_delta"]),
                         float(st["mass_resolution"])),
              SweepChain("mass_down", "mass_scale", 1.0, -1.0, float(st["mass_max_delta"]),
                         float(st["mass_resolution"]))]
    t0 = time.perf_counter()
    out: Dict[str, Any] = {"command": RECORD_COMMAND, "settings": {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in st.items()},
        "workers": workers, "cpu_count": os.cpu_count(), "loops": []}
    ex = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
    try:
        for label, rel, sc in record_loops():
            stream.write(f"robustness report: {label} ({rel})\n")
            sw = sweep(sc, spec, chains, points=int(st["points"]), duration=T,
                       workers=workers, executor=ex, stream=stream, label=label)
            pred = predictions(sc, d_x, tol)
            entry = {"label": label, "file": rel, "scenario": sc.name,
                     "law": _law_text(sc.translational), "sweep": sw, "predictions": pred}
            if isinstance(sc.translational, NestedSaturation):
                winds = [f * pred["wind_holding"] for f in st["holding_factors"]]
                Th = float(st["holding_duration_s"])
                hspec = copy.deepcopy(spec)
                hspec.wind_speed = [0.0, max(winds)]
                base_ic = dict(index=0, **{k: v for k, v in _fixed(sc).items()
                                           if k != "index"})
                ics = [dict(base_ic, index=i, parameters={"wind_speed": w})
                       for i, w in enumerate(winds)]
                stream.write(f"robustness report: {label}: holding check at "
                             f"{', '.join(f'{w:.2f}' for w in winds)} m/s, {Th:g} s\n")
                hr = run_robustness(sc, hspec, len(ics), 0, workers=workers, executor=ex,
                                    duration=Th, initial_conditions=ics, chunksize=1,
                                    progress=False, stream=stream)
                entry["holding"] = [
                    {"factor": f, "wind_speed": w,
                     "predicted_offset_m": steady_offset(sc.translational, d_x * w /
                                                         pred["mass"], 0),
                     "predicted_offset_with_bias_m": corrected_offset(sc, d_x * w /
                                                                      pred["mass"], 0),
                     "final_error_m": r["final_position_error_m"],
                     "max_error_m": r["max_excursion_m"], "final_speed_mps": r["final_speed_mps"],
                     "status": r["status"], "reason": r.get("reason")}
                    for f, w, r in zip(st["holding_factors"], winds, hr["results"])]
            ch = sw["chains"]["wind"]
            if ch["status"] == "bracketed":
                stream.write(f"robustness report: {label}: equilibrium at "
                             f"{ch['first_failure']:.3f} m/s (diagram backend)\n")
                entry["diagnostic"] = equilibrium_diagnostic(
                    sc, spec, {"wind_speed": ch["first_failure"]}, T)
            out["loops"].append(entry)
        if integral:
            out["integral"] = integral_study(record_loops(), st, ex, workers, stream,
                                             settings=integral_settings)
    except BaseException:
        _stop_pool(ex)
        raise
    else:
        ex.shutdown()
    out["total_wall_time_s"] = time.perf_counter() - t0
    out["runs"] = sum(e["sweep"]["runs"] + len(e.get("holding", [])) +
                      (1 if "diagnostic" in e else 0) for e in out["loops"]) + \
        (out["integral"]["runs"] if "integral" in out else 0)
    return out


def _fixed(sc):
    return RobustnessSetup(RobustnessSpec(), sc, sc.simulation.duration).fixed_initial(sc, 0)


_LOOPS: Dict[str, Scenario] = {}


def _scenario_of(entry) -> Scenario:
    """The scenario of a record loop (by its label)."""
    if not _LOOPS:
        _LOOPS.update({label: sc for label, _, sc in record_loops()})
    return _LOOPS[entry["label"]]


def _law_of(entry):
    """The translational law of a record loop (by its label)."""
    return _scenario_of(entry).translational
