"""The robustness record's rows with integral action and the drag-aware feed-forward
(issue 22, item 4), and the price the integral pays.

For each loop of the record (:data:`se3drake.studies.robustness_record.LOOPS`) the
sweeps of :func:`se3drake.studies.robustness_sweep.sweep` again, with today's criterion
(the run completes and ends inside the ball after the record's duration), for

* ``feed-forward``: the same law with ``controller_model.drag`` = the plant's drag (the
  record's rotor drag: the right model), so the translational jet differentiates the
  model with the drag and, at rest in the wind, Omega_d = 0 (kappa = 1).  The mass
  sweeps' plant has no drag (the record adds it with the wind only), so the
  feed-forward changes nothing there: only the wind is swept.
* ``integral``: (5.1) replaced by ``!IntegralNestedSaturation`` with the same levels and
  gains and :func:`integral_law`'s KI and MI (the (5.1) loops only: the package has no
  integral law for the saturated PD); wind and both mass errors swept.
* ``integral + feed-forward``: both; the wind swept (the mass rows are the integral's,
  for the reason above).

Then, per (5.1) loop, a wind and a mass error where the integral removes the offset
(runs of :data:`SETTINGS`' ``removal_duration_s``, final errors), the price on the
file's own manoeuvre with no disturbance (overshoot along the initial offset, the
largest distance, settling times; with and without the integral) and, for Chapter 6's
sampled-data loop (:data:`SETTINGS`' ``delay_margin_file``), the delay margin with the
translational integral off and on (:mod:`se3drake.studies.delay_margin`).

This module returns data; :mod:`se3drake.reports.robustness_integral` renders it.
"""

from __future__ import annotations

import copy
import sys
import time
from typing import Any, Dict, List

import numpy as np

from se3drake.blocks.control.integral_saturation import IntegralNestedSaturation
from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.core.files import shipped
from se3drake.run.simulate import run
from se3drake.run.summary import SETTLING_RADIUS, settling_time
from se3drake.scenarios.robustness import RobustnessSpec
from se3drake.scenarios.tracking import ControllerModel, Scenario, load_scenario
from se3drake.studies.delay_margin import max_stable_delay
from se3drake.studies.delay_margin_open_loop import open_loop
from se3drake.studies.robustness import RobustnessSetup, drag_of, run_robustness
from se3drake.studies.robustness_predictions import (
    attitude_bias_factor,
    force_for_offset,
    no_offset_limit,
)
from se3drake.studies.robustness_sweep import SweepChain, sweep
from se3drake.studies.sampled_data import spectrum


#: The settings of the integral rows (all stated in the report).  The ranges are wider
#: than today's: the integral holds more.
SETTINGS = {"wind_max": 20.0, "mass_max_delta": 0.3, "removal_fraction": 0.75,
            "removal_duration_s": 60.0, "removal_tolerance_m": 1e-3,
            "price_duration_s": 30.0, "price_band": 0.02,
            "delay_margin_file": "diagrams/thesis/fig6_3_coaxial_hil.yaml",
            "delay_margin_KI": [0.01, 0.05, 0.1],
            "variants": ["feed-forward", "integral", "integral + feed-forward"],
            "parts": ["long", "removal", "price", "delay_margin"]}

#: Points of a manoeuvre's curves (distance, and along the initial offset) kept for the plot.
CURVE_POINTS = 601

#: The variants, in the report's order.
VARIANTS = ("feed-forward", "integral", "integral + feed-forward")


# --------------------------------------------------------------------------
# The laws and the loops
# --------------------------------------------------------------------------
def integral_law(ns: NestedSaturation, KI=None, MI=None) -> IntegralNestedSaturation:
    """(5.1)'s levels and gains with integral action.  Default gains (per axis):

    * ``KI = K1^2 / (2 K2)``.  At a = 1 the linearisation's cubic factors as
      ``(lambda + K2)(lambda^2 + (K1/K2) lambda + KI/K2)``: (5.1)'s pole at -K2 stays and
      the integral turns its pole at -K1/K2 into a pair of damping
      ``(K1/K2) / (2 sqrt(KI/K2))``, 1/sqrt(2) with this KI: Table 5.2's K1 = K2 = 1 with
      the law's default KI = 0.5, ``(lambda + 1)(lambda^2 + lambda + 1/2)``.
    * ``MI = M1 / 2``: the integral holds ``M2 tanh(MI/M2)`` with no offset, and the
      anti-windup bound ``Z = (MI + M1)/2`` leaves ``M1 - Z = M1/4`` of the inner level
      for the law to steer home however the integrator is wound (the module's (c)).

    Checked at construction as the scenario loader does (``check(gravity)``) and its
    linearisation with the nominal model (``check_model()``) by the caller."""
    K1 = np.asarray(ns.K1, dtype=float)
    K2 = np.asarray(ns.K2, dtype=float)
    M1 = np.asarray(ns.M1, dtype=float)
    ki = K1 ** 2 / (2.0 * K2) if KI is None else np.broadcast_to(np.asarray(KI, float), (3,))
    mi = 0.5 * M1 if MI is None else np.broadcast_to(np.asarray(MI, float), (3,))
    return IntegralNestedSaturation(M1=[float(v) for v in ns.M1],
                                    M2=[float(v) for v in ns.M2],
                                    K1=[float(v) for v in ns.K1],
                                    K2=[float(v) for v in ns.K2],
                                    KI=[float(v) for v in ki], MI=[float(v) for v in mi])


def variant(sc: Scenario, name: str, drag) -> Scenario:
    """The loop ``sc`` as variant ``name`` (:data:`VARIANTS`); ``drag``: the plant's drag,
    which the feed-forward's controller model copies."""
    out = copy.deepcopy(sc)
    if "integral" in name:
        law = integral_law(sc.translational)
        law.check(float(sc.vehicle.gravity))
        law.check_model()
        out.translational = law
    if "feed-forward" in name:
        cm = copy.deepcopy(sc.controller_model) or ControllerModel()
        cm.drag = copy.deepcopy(drag)
        out.controller_model = cm
    out.name = f"{sc.name}_{name.replace(' + ', '_').replace('-', '_')}"
    return out


def law_text(law) -> str:
    if isinstance(law, IntegralNestedSaturation):
        return (f"!IntegralNestedSaturation M1 = {law.M1[0]:g}, M2 = {law.M2[0]:g}, "
                f"K1 = {law.K1[0]:g}, K2 = {law.K2[0]:g}, KI = {law.KI[0]:g}, "
                f"MI = {law.MI[0]:g}")
    return type(law).__name__


def _kappa(sc: Scenario, offset: float, ff: bool):
    """kappa of the loop at ``offset`` (1 with the right drag model)."""
    if ff:
        return 1.0
    return attitude_bias_factor(sc, offset, axis=0) or 1.0


def variant_predictions(sc: Scenario, ff: bool, drag_x: float, tol: float) -> Dict[str, Any]:
    """The static and kappa-corrected wind thresholds, the wind and the mass error held
    with no offset (the integral law) and the mass thresholds (the law's own static
    equilibrium, :mod:`se3drake.studies.robustness_predictions`)."""
    m, g, law = float(sc.vehicle.mass), float(sc.vehicle.gravity), sc.translational
    a_h = force_for_offset(law, tol, axis=0)
    a_v = force_for_offset(law, tol, axis=2)
    k_tol = _kappa(sc, tol, ff)
    out = {"wind_ball": m * a_h / drag_x, "kappa": k_tol,
           "wind_ball_corrected": m * a_h / (k_tol * drag_x),
           "mass_up": 1.0 + a_v / g, "mass_down": 1.0 - a_v / g, "mass": m, "gravity": g}
    if isinstance(law, IntegralNestedSaturation):
        k0 = _kappa(sc, 0.0, ff)
        out.update(kappa_at_rest=k0,
                   wind_no_offset=m * no_offset_limit(law, 0) / (k0 * drag_x),
                   mass_no_offset=no_offset_limit(law, 2) / g)
    return out


def _chains(st, wind=True, mass=True):
    out = []
    if wind:
        out.append(SweepChain("wind", "wind_speed", 0.0, 1.0, float(st["wind_max"]),
                              float(st["wind_resolution"])))
    if mass:
        out += [SweepChain("mass_up", "mass_scale", 1.0, 1.0, float(st["mass_max_delta"]),
                           float(st["mass_resolution"])),
                SweepChain("mass_down", "mass_scale", 1.0, -1.0, float(st["mass_max_delta"]),
                           float(st["mass_resolution"]))]
    return out


def _spec(st) -> RobustnessSpec:
    return RobustnessSpec(wind_speed=[0.0, float(st["wind_max"])],
                          mass_scale=[1.0 - st["mass_max_delta"], 1.0 + st["mass_max_delta"]],
                          tolerance_m=float(st["tolerance_m"]),
                          rotor_drag=list(st["rotor_drag"]))


# --------------------------------------------------------------------------
# The offset removed, and the price
# --------------------------------------------------------------------------
def _fixed(sc, spec, T):
    return RobustnessSetup(spec, sc, T).fixed_initial(sc, 0)


def removal_runs(label, laws: Dict[str, Scenario], wind, mass, st, executor, workers,
                 stream) -> Dict[str, Any]:
    """Each law of ``laws`` (name -> loop) at the constant wind ``wind`` and (the laws
    without the feed-forward) at the mass scale ``mass`` for ``removal_duration_s``:
    final and largest distance, final speed."""
    T = float(st["removal_duration_s"])
    spec = RobustnessSpec(wind_speed=[0.0, wind], mass_scale=[1.0, mass],
                          tolerance_m=float(st["tolerance_m"]), rotor_drag=list(st["rotor_drag"]))
    rows = []
    for name, sc in laws.items():
        cases = [("wind", {"wind_speed": wind})]
        if "feed-forward" not in name:
            cases.append(("mass", {"mass_scale": mass}))
        ics = [dict(_fixed(sc, spec, T), index=i, parameters=p)
               for i, (_, p) in enumerate(cases)]
        stream.write(f"robustness report: {label}, {name}: the offset at {wind:.2f} m/s"
                     + (f" and mass x{mass:.4f}" if len(cases) > 1 else "") + f", {T:g} s\n")
        res = run_robustness(sc, spec, len(ics), 0, workers=workers, executor=executor,
                             duration=T, initial_conditions=ics, chunksize=1, progress=False,
                             stream=stream)
        by = {r["index"]: r for r in res["results"]}
        for i, (case, p) in enumerate(cases):
            r = by[i]
            rows.append({"law": name, "case": case, "parameters": p,
                         "final_error_m": r["final_position_error_m"],
                         "max_error_m": r["max_excursion_m"],
                         "final_speed_mps": r["final_speed_mps"], "status": r["status"]})
    return {"wind_speed": wind, "mass_scale": mass, "duration_s": T, "runs": rows}


def long_runs(label, laws, variants, st, executor, workers, stream) -> List[Dict[str, Any]]:
    """Is the bracket of an integral row the 0.5 m ball's or the record's duration's?  One
    run of ``removal_duration_s`` at each first failure of the loop's integral rows:
    its final distance and speed."""
    T = float(st["removal_duration_s"])
    out = []
    for e in variants:
        if e["label"] != label or "integral" not in e["variant"]:
            continue
        sc = laws[e["variant"]]
        todo = [(k, c["parameter"], c["first_failure"]) for k, c in e["sweep"]["chains"].items()
                if c["status"] == "bracketed"]
        if not todo:
            continue
        spec = RobustnessSpec(
            wind_speed=[0.0, max([v for k, p, v in todo if p == "wind_speed"] or [0.0])],
            mass_scale=[min([v for k, p, v in todo if p == "mass_scale"] or [1.0]),
                        max([v for k, p, v in todo if p == "mass_scale"] or [1.0])],
            tolerance_m=float(st["tolerance_m"]), rotor_drag=list(st["rotor_drag"]))
        ics = [dict(_fixed(sc, spec, T), index=i, parameters={p: v})
               for i, (k, p, v) in enumerate(todo)]
        stream.write(f"robustness report: {label}, {e['variant']}: {T:g} s at the first "
                     "failures\n")
        res = run_robustness(sc, spec, len(ics), 0, workers=workers, executor=executor,
                             duration=T, initial_conditions=ics, chunksize=1, progress=False,
                             stream=stream)
        by = {r["index"]: r for r in res["results"]}
        for i, (k, p, v) in enumerate(todo):
            r = by[i]
            out.append({"label": label, "variant": e["variant"], "chain": k, "parameter": p,
                        "value": v, "duration_s": T,
                        "final_error_m": r["final_position_error_m"],
                        "final_speed_mps": r["final_speed_mps"], "status": r["status"]})
    return out


def manoeuvre_metrics(sc: Scenario, T: float, band: float) -> Dict[str, Any]:
    """One run of the loop's own manoeuvre (the file's initial state, no disturbance, the
    nominal controller model) for ``T``: the overshoot past the target along the initial
    offset, the largest distance, the settling times into ``band`` times the initial
    distance and into the 5 cm ball; the distance and the offset along the initial one on
    :data:`CURVE_POINTS` times (``curve``)."""
    s2 = RobustnessSetup(RobustnessSpec(), sc, T).scenario(sc, {"parameters": {}})
    r = run(s2, duration=T, progress=False)
    xbar = np.asarray(sc.target_position, dtype=float)
    e = r.x - xbar
    d0 = float(np.linalg.norm(e[0]))
    if not d0 > 0.0:
        raise ValueError(f"manoeuvre_metrics: {sc.name} starts at its target: no manoeuvre")
    along = e @ (e[0] / d0)
    over = max(0.0, -float(along.min()))
    dist = np.linalg.norm(e, axis=1)
    grid = np.linspace(0.0, float(r.t[-1]), CURVE_POINTS)
    return {"initial_distance_m": d0, "overshoot_m": over, "overshoot_fraction": over / d0,
            "curve": {"t": grid.tolist(), "distance_m": np.interp(grid, r.t, dist).tolist(),
                      "along_m": np.interp(grid, r.t, along).tolist()},
            "max_distance_m": float(dist.max()),
            "settling_time_band_s": settling_time(r.t, dist, band * d0),
            "settling_time_5cm_s": settling_time(r.t, dist, SETTLING_RADIUS),
            "final_error_m": float(dist[-1]), "steps": int(r.steps), "status": r.status}


def _cubic_roots(law):
    return [[float(z.real), float(z.imag)] for z in np.roots(law.linear_polynomials()[0])]


def delay_margin_rows(rel: str, KIs, stream) -> Dict[str, Any]:
    """Chapter 6's sampled-data loop ``rel`` with (5.1) and with the integral law of
    (5.1)'s levels and gains, MI = M1/2 and each KI of ``KIs`` (plus the KI rule of
    :func:`integral_law` and the largest KI stable at the file's delay): the delay
    margin, the spectral radius at the file's delay, the integral's cubic."""
    sc = load_scenario(shipped(rel))
    ns = sc.translational
    d = float(sc.sample_and_hold.delay)
    g = float(sc.vehicle.gravity)

    def row(law, why):
        s2 = copy.deepcopy(sc)
        if law is not None:
            law.check(g)
            law.check_model()
            s2.translational = law
        part = open_loop(s2)
        m = max_stable_delay(part)
        rho = spectrum(part.matrix(d))[1]
        return {"law": "(5.1)" if law is None else law_text(law), "why": why,
                "KI": None if law is None else float(law.KI[0]),
                "max_stable_delay_s": m["max_stable_delay_s"],
                "spectral_radius_at_delay": float(rho), "stable_at_delay": bool(rho < 1.0),
                "cubic_roots": None if law is None else _cubic_roots(law)}

    stream.write(f"robustness report: delay margin of {rel} with and without the integral\n")
    rule = float(integral_law(ns).KI[0])
    rows = [row(None, "today's law")]
    kis = {round(float(k), 12): "" for k in KIs}
    kis[round(rule, 12)] = "the rows' rule KI = K1²/(2 K2): damping 1/√2"
    for ki in sorted(kis):
        rows.append(dict(row(integral_law(ns, KI=ki), kis[ki]), rule=ki == round(rule, 12)))

    def stable(ki):
        s2 = copy.deepcopy(sc)
        s2.translational = integral_law(ns, KI=ki)
        return spectrum(open_loop(s2).matrix(d))[1] < 1.0
    lo, hi = 0.0, rule
    if stable(hi):
        best = None
    else:
        for _ in range(10):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if stable(mid) else (lo, mid)
        best = row(integral_law(ns, KI=lo), f"the largest KI stable at d = {d:g} s, "
                   f"bisection to {hi - lo:.1e}")
    return {"file": rel, "delay_s": d, "period_s": float(sc.sample_and_hold.period),
            "K1": float(ns.K1[0]), "K2": float(ns.K2[0]), "M1": float(ns.M1[0]),
            "rows": rows, "largest_stable": best}


# --------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------
def integral_study(loops, record_settings, executor, workers: int = 2, stream=None,
                   settings=None) -> Dict[str, Any]:
    """The integral rows (module doc) of the record's ``loops`` ([(label, file,
    scenario)]) with the record's settings (duration, tolerance, rotor drag,
    resolutions, points) updated by :data:`SETTINGS` and then ``settings``; runs on
    ``executor``."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    st = dict(record_settings, **SETTINGS)
    st.update(settings or {})
    t0 = time.perf_counter()
    T, tol = float(st["duration_s"]), float(st["tolerance_m"])
    spec = _spec(st)
    d_x = float(st["rotor_drag"][0])
    out: Dict[str, Any] = {"settings": {k: (list(v) if isinstance(v, tuple) else v)
                                        for k, v in st.items()},
                           "variants": [], "removal": [], "price": [], "long": []}
    runs = 0
    for label, rel, sc in loops:
        drag = drag_of(spec, sc)[0]
        is_ns = isinstance(sc.translational, NestedSaturation)
        names = VARIANTS if is_ns else VARIANTS[:1]
        laws = {"today's": sc}
        laws.update({name: variant(sc, name, drag) for name in names})
        for name in names:
            if name not in st["variants"]:
                continue
            v = laws[name]
            mass = name == "integral"
            stream.write(f"robustness report: {label}, {name}\n")
            sw = sweep(v, spec, _chains(st, wind=True, mass=mass), points=int(st["points"]),
                       duration=T, workers=workers, executor=executor, stream=stream,
                       label=f"{label}, {name}")
            runs += sw["runs"]
            ff = "feed-forward" in name
            out["variants"].append({
                "label": label, "file": rel, "variant": name, "law": law_text(v.translational)
                if "integral" in name else "the row's law",
                "gains": ({"KI": list(v.translational.KI), "MI": list(v.translational.MI)}
                          if "integral" in name else None),
                "controller_drag": ([float(x) for x in drag.rotor_drag] if ff else None),
                "sweep": sw, "predictions": variant_predictions(v, ff, d_x, tol)})
        parts = st["parts"]
        if not is_ns:
            continue
        if "long" in parts:
            out["long"] += long_runs(label, laws, out["variants"], st, executor, workers,
                                     stream)
            runs += sum(1 for r in out["long"] if r["label"] == label)
        # a wind and a mass error the integral (with the feed-forward) holds with no offset
        p_both = variant_predictions(laws["integral + feed-forward"], True, d_x, tol)
        f = float(st["removal_fraction"])
        wind = round(f * p_both["wind_no_offset"], 1)
        mass = round(1.0 + f * p_both["mass_no_offset"], 3)
        if "removal" in parts:
            rem = removal_runs(label, laws, wind, mass, st, executor, workers, stream)
            rem["label"] = label
            runs += len(rem["runs"])
            out["removal"].append(rem)
        if "price" in parts:
            Tp, band = float(st["price_duration_s"]), float(st["price_band"])
            stream.write(f"robustness report: {label}: the manoeuvre with and without the "
                         f"integral, {Tp:g} s\n")
            out["price"].append({"label": label, "file": rel, "duration_s": Tp,
                                 "band": band, "without": manoeuvre_metrics(sc, Tp, band),
                                 "with": manoeuvre_metrics(laws["integral"], Tp, band)})
            runs += 2
    if "delay_margin" in st["parts"]:
        out["delay_margin"] = delay_margin_rows(st["delay_margin_file"],
                                                st["delay_margin_KI"], stream)
    out["runs"] = runs
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def variant_entries(study: Dict[str, Any], label: str) -> List[Dict[str, Any]]:
    """The integral study's rows of one record loop, in :data:`VARIANTS`' order."""
    return [e for e in study["variants"] if e["label"] == label]


__all__ = ["SETTINGS", "VARIANTS", "integral_law", "variant", "integral_study",
           "variant_predictions", "manoeuvre_metrics", "delay_margin_rows", "removal_runs",
           "variant_entries", "long_runs"]
