"""Benchmark study of the backends: compiled against diagram against fused numpy.

Every row integrates one shipped scenario three ways in the same process, alternately
(so a burst of load on a shared machine hits all alike), best of ``repeats``:

* ``diagram``: Figure 4.1 as Drake LeafSystems (``backend="diagram"``);
* ``compiled``: the same loop through :mod:`se3drake.run.compiled` (``backend="compiled"``);
* ``fused``: for the four Chapter 5 scenarios, the loop as one numpy function
  (:class:`~se3drake.studies.benchmark.FusedLoop`), the previous baseline.

and records steps, derivative evaluations, wall time and the largest state difference
between compiled and diagram.  :func:`limits` splits one compiled evaluation into the
generated C function's own time and what Drake's Python dispatch adds, and
:func:`tracing_costs` times the trace, the C compile and a cached load.  Rendered by
:func:`se3drake.reports.benchmark_report.backends_markdown`.
"""

from __future__ import annotations

import os
import tempfile
import time
from typing import Any, Dict, List

import numpy as np

from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant
from se3drake.loops.path_following_loop import build_path_following_loop, set_loop_state
from se3drake.run.compiled import compile_loop
from se3drake.run.path_run import path_scenario_key
from se3drake.run.simulate import LoopRunner, compiled_loop
from se3drake.scenarios.path import initial_chi, load_path_scenario, make_law
from se3drake.scenarios.tracking import load_scenario
from se3drake.studies.benchmark import (
    SCENARIOS,
    FusedLoop,
    FusedSystem,
    Timing,
    scenario_file,
    time_once,
)
from se3drake.studies.montecarlo import run_montecarlo


#: (scenario, simulated seconds, label) of the rows; Chapter 5 rows also get the fused loop.
ROWS = [(name, 20.0, "Chapter 5") for name in SCENARIOS] + [
    ("fig5_7_filter_upright", 20.0, "filter loop (Section 4.4)"),
    ("fig6_3_coaxial_hil", 10.0, "Chapter 6, full rotor model"),
    ("fig6_3_coaxial_hil_quasi_steady", 10.0, "Chapter 6, quasi-steady rotors"),
    ("fig6_4_coaxial_hil_filter", 5.0, "Chapter 6 with sensors and filter"),
    ("fig3_4_path_circle_alpha3", 20.0, "path following (Chapter 3)"),
]


def _is_path(name):
    return name.startswith("fig3_")


def _setup(name, kind):
    """(system, set_state(ctx), get_state(ctx)) for one way of running a scenario."""
    path = scenario_file(name)
    if _is_path(name):
        return _path_setup(path, kind)
    sc = load_scenario(path)
    if kind == "fused":
        system = FusedSystem(FusedLoop(sc))
        x0 = system.loop.initial_state()
        return (system, lambda ctx: ctx.SetContinuousState(x0),
                lambda ctx: ctx.get_continuous_state_vector().CopyToVector())
    r = LoopRunner(sc, kind, log=False)
    return r.diagram, r.initialize, r.plant_state


def _path_setup(path, kind):
    sc = load_path_scenario(path)
    law, v = make_law(sc), sc.vehicle

    def make(builder=None):
        plant = VehiclePlant(mass=v.mass, inertia=np.asarray(v.inertia), gravity=v.gravity,
                             representation="euler")
        return build_path_following_loop(plant, law, log=False, builder=builder)
    chi = initial_chi(sc)
    if kind == "diagram":
        loop = make()
        return (loop.diagram, lambda ctx: set_loop_state(loop, ctx, chi),
                lambda ctx: loop.plant.GetMyContextFromRoot(ctx)
                .get_continuous_state_vector().CopyToVector())
    cl = compile_loop(make, key=path_scenario_key(sc) + "\nlog: False")
    rctx = cl.reference_diagram.CreateDefaultContext()

    def set_state(ctx):
        set_loop_state(cl.reference, rctx, chi)
        cl.set_state_from(rctx, ctx)
    return cl.diagram, set_state, lambda ctx: cl.state_of("plant", ctx)


def _settings(name):
    if _is_path(name):
        return load_path_scenario(scenario_file(name)).simulation
    return load_scenario(scenario_file(name)).simulation


def compare_row(name, duration, repeats=3) -> Dict[str, Any]:
    """Best-of-``repeats`` runs of one scenario with each backend (alternately)."""
    kinds = ["diagram", "compiled"] + (["fused"] if name in SCENARIOS else [])
    setups = {k: _setup(name, k) for k in kinds}
    settings = _settings(name)
    best: Dict[str, Timing] = {}
    for _ in range(max(1, repeats)):
        for k in kinds:
            r = time_once(k, setups[k], settings, duration, repeats)
            if k not in best or r.wall_s < best[k].wall_s:
                best[k] = r
    d, c = best["diagram"], best["compiled"]
    return {"scenario": name, "duration_s": duration, "runs": best, "repeats": repeats,
            "same_steps": d.steps == c.steps,
            "max_state_difference": float(np.max(np.abs(d.final_state - c.final_state))),
            "speedup": d.wall_s / c.wall_s,
            "speedup_over_fused": (best["fused"].wall_s / c.wall_s) if "fused" in best else None}


def limits(name="fig5_2_rotation_upside_down", n=20000) -> Dict[str, float]:
    """Where a compiled evaluation's time goes (us): the generated C function alone,
    ``CalcTimeDerivatives`` of the compiled block called from Python (Drake's dispatch
    into the Python LeafSystem, the state copy and the write-back added), and, for
    comparison, the diagram's ``CalcTimeDerivatives``."""
    out = {}
    sc = load_scenario(scenario_file(name))
    for kind in ("compiled", "diagram"):
        r = LoopRunner(sc, kind, log=False)
        ctx = r.diagram.CreateDefaultContext()
        r.initialize(ctx)
        d = r.diagram.AllocateTimeDerivatives()
        m = n if kind == "compiled" else max(200, n // 50)
        x = ctx.get_continuous_state_vector().CopyToVector()
        r.diagram.CalcTimeDerivatives(ctx, d)
        t0 = time.perf_counter()
        for _ in range(m):
            ctx.SetContinuousState(x)           # invalidates every cached port value
            r.diagram.CalcTimeDerivatives(ctx, d)
        out[f"{kind}_diagram_derivatives_us"] = 1e6 * (time.perf_counter() - t0) / m
        if kind == "compiled":
            system = r.loop.system
            sctx = system.GetMyContextFromRoot(ctx)
            sd = system.AllocateTimeDerivatives()
            t0 = time.perf_counter()
            for _ in range(m):
                sctx.SetContinuousState(x)
                system.CalcTimeDerivatives(sctx, sd)
            out["compiled_block_derivatives_us"] = 1e6 * (time.perf_counter() - t0) / m
            f = system.functions.call["derivatives"]
            t0 = time.perf_counter()
            for _ in range(m):
                f()
            out["generated_function_us"] = 1e6 * (time.perf_counter() - t0) / m
            out["operations"] = r.loop.plan["operations"]
            out["kind"] = r.loop.kind
    return out


def tracing_costs(names=("fig5_2_rotation_upside_down", "fig5_7_filter_upright",
                         "fig6_3_coaxial_hil")) -> List[Dict[str, Any]]:
    """Trace, compile and cached-load times of a few loops, in an empty cache folder."""
    rows = []
    old = os.environ.get("SE3DRAKE_CACHE_DIR")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["SE3DRAKE_CACHE_DIR"] = tmp
        try:
            for name in names:
                sc = load_scenario(scenario_file(name))
                t0 = time.perf_counter()
                cl = compiled_loop(sc)
                first = time.perf_counter() - t0
                t0 = time.perf_counter()
                compiled_loop(sc)
                again = time.perf_counter() - t0
                rows.append({"scenario": name, "first_build_s": first,
                             "trace_s": cl.timings["trace_s"],
                             "compile_and_load_s": cl.timings["compile_s"],
                             "cached_build_s": again, "operations": cl.plan["operations"]})
        finally:
            if old is None:
                os.environ.pop("SE3DRAKE_CACHE_DIR", None)
            else:
                os.environ["SE3DRAKE_CACHE_DIR"] = old
    return rows


def montecarlo_rows(quick=False) -> List[Dict[str, Any]]:
    """Monte Carlo runs of 20 s per minute on Figure 5.2's loop, per backend and number
    of workers (the compiled loop is built or loaded once per worker), both stepped by
    Drake's Simulator (the compiled integrator's rows: :mod:`benchmark_steppers`)."""
    sc = load_scenario(scenario_file("fig5_2_rotation_upside_down"))
    dur = 2.0 if quick else 20.0
    rows = []
    for backend, n in (("compiled", 8 if quick else 200), ("diagram", 2 if quick else 12)):
        for workers in ((1,) if quick else (1, 2)):
            t0 = time.perf_counter()
            res = run_montecarlo(sc, n, seed=1, workers=workers, duration=dur,
                                 progress=False, backend=backend, stepper="drake")
            wall = time.perf_counter() - t0
            rows.append({"backend": backend, "workers": workers, "samples": n,
                         "duration_s": dur, "wall_s": wall,
                         "runs_per_minute": 60.0 * n / wall,
                         "converged": res["converged"],
                         "median_sample_wall_s": res["sample_wall_s"]["median"],
                         "median_steps": res["steps"]["median"]})
    return rows


def run(quick=False, rows=None) -> Dict[str, Any]:
    """The whole study: ``{"rows", "limits", "tracing", "montecarlo"}``."""
    if rows is None:
        rows = ([r for r in ROWS if r[0] in ("fig5_2_rotation_upside_down", "fig6_3_coaxial_hil")]
                if quick else ROWS)
    out = []
    for name, duration, label in rows:
        if not os.path.exists(scenario_file(name)):
            continue
        r = compare_row(name, 1.0 if quick else duration, 1 if quick else 3)
        r["label"] = label
        out.append(r)
    return {"rows": out, "limits": limits(n=2000 if quick else 20000),
            "tracing": tracing_costs(("fig5_2_rotation_upside_down",) if quick else
                                     ("fig5_2_rotation_upside_down", "fig5_7_filter_upright",
                                      "fig6_3_coaxial_hil")),
            "montecarlo": montecarlo_rows(quick)}
