"""Analyses of formation scenarios (:mod:`se3drake.scenarios.formation`): the linearised
stability at the formation's hover, the delay margin of the links, and a Monte Carlo
study of convergence from random attitudes.

``se3drake linearize FORMATION.yaml``: :func:`linearize_formation`.  The formation's
hover (every vehicle at ``x_d + p_i``, at rest, at its extraction's hover attitude) is an
equilibrium of the *continuous* loop; Drake's ``Linearize`` (AutoDiffXd) gives A in the
embedding, reduced to the tangent space of (R^6 x SO(3) x R^3)^N
(:func:`se3drake.studies.formation_analysis.formation_bases`, 12 coordinates per vehicle).  The
design prediction is ``predicted_poles(graph, law)`` (per eigenvalue lambda of L + B and
axis, ``s^2 + kd lambda s + kp lambda``) united with every vehicle's attitude error poles
(``J s^2 + K_Omega s + K``); the report (``stability.json``, ``stability.md``,
``pole_map.png``) has the keys of :func:`se3drake.reports.stability_report.write_report`, which writes
it.  A scenario's reference is dropped (the error dynamics do not depend on it, see
:mod:`se3drake.blocks.formation.law`) and its link delay too (the delayed loop is hybrid: that is
``delay-margin``'s job); both are said in the report.

``se3drake delay-margin FORMATION.yaml`` (a file with ``link_delay``):
:func:`delay_margin_formation`.  The loop is cut at the link holds: the holds are removed
from the builder, the held (x_j, v_j) of every source vehicle j become one stacked input
(``hold_output``, through a Demultiplexer to every formation input "i listens to j") and
the sources' live (x_j, v_j) one stacked output (``hold_input``).  ``Linearize`` at hover
gives (A, B, C, D), reduced to the tangent space exactly as
:func:`se3drake.studies.delay_margin_open_loop.open_loop` (the normal rows of B vanish: checked,
``input_normal_leak``); the one-period map of the sampled-data loop with delay d is
:func:`se3drake.studies.sampled_data.sampled_data_matrix` (the exact discretisation, Drake's
``DiscreteTimeApproximation`` of the pieces) and :func:`se3drake.studies.delay_margin.max_stable_delay`
finds the largest d such that every delay in [0, d] is stable.  Every link shares one
period and one delay, so one stacked hold is exactly the per-source holds.  The
simulation cross-check runs the real nonlinear formation (SampleAndHoldDelay in place,
compiled loop) from a perturbed hover at 0.8 and 1.25 times the margin: the deviation
must decay, then grow.

``se3drake montecarlo FORMATION.yaml --samples N [--seed S]``: :func:`montecarlo_formation`.
Every vehicle's initial attitude uniform on SO(3) (:func:`se3drake.studies.montecarlo_sampling.uniform_quaternion`;
a quaternion plant keeps the drawn sign), positions, velocities and rates as in the file;
a sample converged when its final formation error is below 0.05 m.  Serial, one compiled
loop reused (``--workers`` is accepted and ignored).
"""

from __future__ import annotations

import copy
import math
import sys

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer

from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.blocks.formation.formation_system import neighbour_port
from se3drake.blocks.formation.law import predicted_poles
from se3drake.blocks.sample_and_hold import SampleAndHold
from se3drake.core.errors import InputError
from se3drake.core.geometry import project_to_so3, quat_to_rotation, so3_exp, so3_log
from se3drake.loops.formation_loop import build_formation_loop, hover_states
from se3drake.run.formation_run import FormationRunner, formation_vehicles, run_formation
from se3drake.scenarios.formation import (
    initial_states,
    make_law,
    reference_position,
    validate_formation,
)
from se3drake.studies.delay_margin import max_stable_delay
from se3drake.studies.delay_margin_open_loop import OpenLoop, linearize_ports
from se3drake.studies.delay_margin_simulation import _fit_rate
from se3drake.studies.montecarlo_sampling import uniform_quaternion
from se3drake.studies.sampled_data import NEUTRAL_TOL, spectrum
from se3drake.studies.stability import (
    MARGINAL_TOL,
    _match,
    modes,
    reduce_to_tangent,
    state_layout,
    tangent_bases,
)
from se3drake.studies.stability import predicted_poles as scenario_poles


#: a converged Monte Carlo sample: final formation error below this (m).
MC_TOLERANCE_M = 0.05


class single_thread_blas:
    """Run numpy's OpenBLAS on one thread inside the block (the delay scan's many
    mid-sized eigenvalue problems are several times faster so on a shared machine);
    a no-op when the library is not found."""

    def __enter__(self):
        import ctypes
        self._lib, self._old = None, None
        try:
            with open("/proc/self/maps") as f:
                paths = {line.split()[-1] for line in f if "openblas" in line.lower()
                         and line.split()[-1].startswith("/")}
            for path in sorted(paths):
                lib = ctypes.CDLL(path)
                for prefix, suffix in (("scipy_openblas", "64_"), ("scipy_openblas", ""),
                                       ("openblas", "64_"), ("openblas", "")):
                    get = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                    put = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                    if get and put:
                        self._lib, self._put, self._old = lib, put, int(get())
                        put(1)
                        return self
        except Exception:  # noqa: BLE001 - an optimisation only
            pass
        return self

    def __exit__(self, *exc):
        if self._lib is not None and self._old:
            self._put(self._old)
        return False


def _analysis_scenario(sc):
    """A copy without reference and link delay (what was removed, as text)."""
    s = copy.deepcopy(sc)
    removed = []
    if s.reference is not None:
        for k, m in enumerate(s.vehicles):
            if getattr(getattr(m.extraction, "heading", None), "uses_yaw_reference", False):
                raise InputError(f"{sc.name}: not analysed: vehicles[{k}].extraction takes "
                                 "its heading from the reference (!YawReference); hover about "
                                 "a fixed point needs a fixed heading")
        removed.append(f"the reference (!{type(s.reference).__name__}): the formation's error "
                       "dynamics do not depend on it (c_i = a_d); linearised about "
                       f"target.position {list(s.target.position)}")
        s.reference = None
    if s.link_delay is not None:
        removed.append(f"the link delay (period {s.link_delay.period:g} s, delay "
                       f"{s.link_delay.delay:g} s): the delayed loop is sampled-data, see "
                       "'se3drake delay-margin'")
        s.link_delay = None
    return s, removed


def _groups(n):
    out = []
    for i in range(n):
        for name, a, b in (("position", 0, 3), ("velocity", 3, 6), ("attitude", 6, 9),
                           ("angular_velocity", 9, 12)):
            out.append((f"vehicle_{i}/{name}", slice(12 * i + a, 12 * i + b)))
    return out


def linearize_formation(sc, equilibrium_tol=1e-8):
    """The stability report (the keys of :func:`se3drake.studies.stability.linearize_scenario`)."""
    from pydrake.systems.primitives import Linearize

    validate_formation(sc)
    s, removed = _analysis_scenario(sc)
    law = make_law(s)
    graph = law.graph
    vehicles = formation_vehicles(s)
    loop = build_formation_loop(vehicles, graph, law, log=False)
    ctx = loop.diagram.CreateDefaultContext()
    states, atts = hover_states(loop)
    loop.set_initial_states(ctx, states)
    f = loop.diagram.EvalTimeDerivatives(ctx).CopyToVector()
    if np.max(np.abs(f)) > equilibrium_tol:
        raise ValueError(f"{sc.name}: the formation's hover is not an equilibrium of the loop "
                         f"(max |dx/dt| = {np.max(np.abs(f)):.3g})")
    lin = Linearize(loop.diagram, ctx, equilibrium_check_tolerance=equilibrium_tol)
    A = np.array(lin.A())
    T, N = formation_bases(loop, ctx, atts)
    A_t, A_n, resid = reduce_to_tangent(A, T, N)
    lam = np.linalg.eigvals(A_t)
    spur = np.linalg.eigvals(A_n) if A_n.size else np.array([])
    alpha = float(np.max(lam.real))
    verdict = ("asymptotically stable" if alpha < -MARGINAL_TOL else
               "marginal" if alpha <= MARGINAL_TOL else "unstable")
    n = len(vehicles)
    groups = _groups(n) if T.shape[1] == 12 * n else [("state", slice(0, T.shape[1]))]
    md = modes(A_t, groups)
    pf = predicted_poles(graph, law)
    pa = [attitude_error_poles(v.laws()[0], v.inertia) for v in vehicles]
    pred = np.concatenate([pf] + pa)
    dev = float(_match(lam, pred)) if len(pred) == len(lam) else None
    cplx = lambda zs: [[float(z.real), float(z.imag)]  # noqa: E731
                       for z in sorted(zs, key=lambda z: (-z.real, z.imag))]
    return {
        "scenario": sc.name,
        "kind": "formation",
        "num_vehicles": n,
        "representation": [p.representation for p in loop.plants],
        "equilibrium": {"positions": [np.asarray(st[0:3]).tolist() for st in states],
                        "max_abs_state_derivative": float(np.max(np.abs(f)))},
        "graph_eigenvalues": cplx(graph.eigenvalues()),
        "tangent_dimension": int(T.shape[1]),
        "embedding_dimension": int(A.shape[0]),
        "eigenvalues": cplx(lam),
        "spurious_eigenvalues": cplx(spur),
        "spurious_reason": ("eigenvalues of the embedding's directions normal to the "
                            "manifolds (R^T R - I, |Q|^2 - 1), which the vehicles never "
                            "leave; they come from the plants' manifold stabilisation "
                            "(-k_manifold)" if spur.size else "none"),
        "tangent_invariance_residual": resid,
        "stable": verdict == "asymptotically stable",
        "verdict": verdict,
        "spectral_abscissa": alpha,
        "slowest_time_constant_s": md[0]["time_constant_s"],
        "modes": md,
        "predicted_eigenvalues": cplx(pred),
        "formation_poles": cplx(pf),
        "attitude_error_poles": [cplx(p) for p in pa],
        "prediction_max_deviation": dev,
        "prediction": ("union of the point-mass formation's poles (per eigenvalue lambda of "
                       "L + B and axis, s^2 + (K2 + K1/K2) lambda s + K1 lambda, "
                       "se3drake.blocks.formation.law.predicted_poles) and every vehicle's linearised "
                       "attitude error dynamics J s^2 + K_Omega s + K"),
        "removed_for_analysis": removed,
    }


# -- the delay margin ---------------------------------------------------------------------

def cut_formation_loop(sc, law, vehicles):
    """The continuous formation loop opened at the link holds (module doc): (diagram,
    loop, sources) with input ``hold_output`` and output ``hold_input`` (6 per source)."""
    from pydrake.systems.primitives import Multiplexer

    b = DiagramBuilder()
    loop = build_formation_loop(vehicles, law.graph, law, builder=b, log=False,
                                link_delay=SampleAndHold(period=1.0, delay=0.0))
    sources = sorted(loop.holds)
    for j in sources:
        b.RemoveSystem(loop.holds[j])
    splits = {s.get_name(): s for s in b.GetSystems()}
    demux = b.AddSystem(Demultiplexer([6] * len(sources)))
    demux.set_name("held_links")
    mux = b.AddSystem(Multiplexer([6] * len(sources)))
    mux.set_name("link_samples")
    b.ExportInput(demux.get_input_port(0), "hold_output")
    b.ExportOutput(mux.get_output_port(0), "hold_input")
    ctrl = loop.controller
    for k, j in enumerate(sources):
        b.Connect(splits[f"vehicle_{j}/state_split"].get_output_port(0), mux.get_input_port(k))
        for (i, jj, _) in law.graph.edge_list():
            if jj == j:
                b.Connect(demux.get_output_port(k), ctrl.GetInputPort(neighbour_port(i, j)))
    diagram = b.Build()
    loop.diagram = diagram
    loop.holds = {}
    return diagram, loop, sources


def formation_open_loop(sc, equilibrium_tol=1e-8):
    """The :class:`se3drake.studies.delay_margin_open_loop.OpenLoop` of a formation's links at hover."""
    if sc.link_delay is None:
        raise InputError(f"{sc.name}: no link_delay: {{period, delay}} in the file (the delay "
                         "margin is of the links' sample-and-hold)")
    s, _ = _analysis_scenario(sc)
    law = make_law(s)
    diagram, loop, sources = cut_formation_loop(s, law, formation_vehicles(s))
    ctx = diagram.CreateDefaultContext()
    states, atts = hover_states(loop)
    native = loop.set_initial_states(ctx, states)
    w = np.concatenate([native[j][0:6] for j in sources])
    port_w = diagram.GetInputPort("hold_output")
    port_y = diagram.GetOutputPort("hold_input")
    port_w.FixValue(ctx, w)
    y = np.array(port_y.Eval(ctx))
    mismatch = float(np.max(np.abs(y - w)))
    f = diagram.EvalTimeDerivatives(ctx).CopyToVector()
    if np.max(np.abs(f)) > equilibrium_tol or mismatch > 1e-9:
        raise ValueError(f"{sc.name}: hover with the links holding it is not an equilibrium "
                         f"(max |dx/dt| = {np.max(np.abs(f)):.3g}, hold mismatch {mismatch:.3g})")
    A, B, C, D = linearize_ports(diagram, ctx, port_w, port_y, equilibrium_tol)
    T, N = formation_bases(loop, ctx, atts)
    A_t, A_n, resid = reduce_to_tangent(A, T, N)
    Bx = np.linalg.solve(np.hstack([T, N]), B)
    k = T.shape[1]
    info = {"tangent_dimension": int(k), "embedding_dimension": int(A.shape[0]),
            "sources": sources, "held_channels": [f"vehicle_{j}/{q}" for j in sources
                                                  for q in ("x1", "x2", "x3", "v1", "v2", "v3")],
            "tangent_invariance_residual": resid,
            "input_normal_leak": float(np.max(np.abs(Bx[k:, :]), initial=0.0)),
            "max_abs_D": float(np.max(np.abs(D), initial=0.0)),
            "hover_states": [np.asarray(x).tolist() for x in native]}
    part = OpenLoop(A_t, Bx[:k, :], C @ T, D, A_n, float(sc.link_delay.period),
                    info["held_channels"], info)
    return part, law


def _deviation(res, xbar):
    """|(x - xbar, v, log(Rbar^T R), Omega)| over all vehicles, per sample."""
    K, n = res.x.shape[0], res.x.shape[1]
    out = np.zeros(K)
    Rbar = res.R[0]                       # not used: hover attitude below
    del Rbar
    for i in range(n):
        Rb = xbar[i][1]
        lg = np.array([so3_log(Rb.T @ R) for R in res.R[:, i]])
        out += (np.sum((res.x[:, i] - xbar[i][0]) ** 2, axis=1) + np.sum(res.v[:, i] ** 2, 1)
                + np.sum(lg ** 2, axis=1) + np.sum(res.w[:, i] ** 2, axis=1))
    return np.sqrt(out)


def simulate_link_delay(sc, delay, duration, perturbation=1e-2, samples=400):
    """The real formation (held links, nonlinear, compiled) at link delay ``delay`` from
    hover perturbed by ``perturbation`` (m and rad, fixed directions): (t, deviation,
    note)."""
    s = copy.deepcopy(sc)
    s.reference = None
    s.link_delay.delay = float(delay)
    s.simulation.duration = float(duration)
    s.simulation.log_period = float(duration) / samples
    s.simulation.stop_on_divergence = False
    law = make_law(s)
    runner = FormationRunner(s, law.graph, law)
    ref_loop = runner.compiled.reference if runner.compiled is not None else runner.loop
    hs, _ = hover_states(ref_loop)
    rng = np.random.default_rng(7)
    states, xbar = [], []
    for i, st in enumerate(hs):
        Rb = ref_loop.plants[i].rotation_from_state(st)
        dx = rng.standard_normal(3)
        da = rng.standard_normal(3)
        dx *= perturbation / np.linalg.norm(dx)
        da *= perturbation / np.linalg.norm(da)
        states.append((st[0:3] + dx, np.zeros(3), project_to_so3(Rb @ so3_exp(da)),
                       np.zeros(3)))
        xbar.append((np.asarray(st[0:3]), Rb))
    res = run_formation(s, runner=runner, states=states, graph=law.graph, law=law,
                        progress=False)
    note = None if res.status == "completed" else f"{res.status}: {res.status_reason}"
    return res.t, _deviation(res, xbar), note


def delay_simulation_check(sc, part, margin, factors=(0.8, 1.25), perturbation=1e-2,
                           max_duration=60.0):
    """The real loop at ``factor * margin``: decays below the margin, grows above."""
    h = part.period
    runs = []
    for fct in factors:
        d = float(fct * margin)
        with single_thread_blas():
            lam, rho = spectrum(part.matrix(d))
        rate = math.log(rho) / h if rho > 0 else -np.inf
        duration = float(np.clip(6.0 / max(abs(rate), 1e-3), 5.0, max_duration))
        t, dev, note = simulate_link_delay(sc, d, duration, perturbation)
        early = float(np.max(dev[t <= 0.25 * t[-1]]))
        tail = float(np.max(dev[t >= 0.9 * t[-1]]))
        fitted = _fit_rate(t, dev, 0.25 * t[-1])
        grew = bool(tail > 3.0 * early or (fitted is not None and fitted > 0 and tail > early))
        decayed = bool(not grew and (tail < 0.1 * early or
                                     (fitted is not None and fitted < 0 and tail < early)))
        observed = "grows" if grew else ("decays" if decayed else "inconclusive")
        stable = rho < 1.0 - NEUTRAL_TOL
        runs.append({"delay_s": d, "delay_over_margin": float(fct),
                     "predicted_spectral_radius": float(rho), "predicted_stable": bool(stable),
                     "predicted_rate_per_s": float(rate), "observed": observed,
                     "observed_rate_per_s": fitted,
                     "agrees": (observed == "decays") == stable and observed != "inconclusive",
                     "initial_deviation": float(dev[0]), "final_deviation": float(dev[-1]),
                     "max_deviation": float(np.max(dev)), "simulated_s": float(t[-1]),
                     "note": note, "t": t.tolist(), "deviation": dev.tolist()})
    return {"perturbation": float(perturbation),
            "start": "hover, every vehicle's position and attitude perturbed by "
                     f"{perturbation:g} (m, rad) along fixed random directions (seed 7); the "
                     "link holds start at the perturbed states",
            "deviation": "|(x_i - xbar_i, v_i, log(Rbar_i^T R_i), Omega_i)_i| of the real "
                         "formation (SampleAndHoldDelay on every link, nonlinear, compiled)",
            "runs": runs, "agrees": all(r["agrees"] for r in runs)}


def delay_margin_formation(sc, max_delay=None, simulate=True, step=None):
    """The delay-margin study of a formation's links (a dict, the keys of
    :func:`se3drake.studies.delay_margin.delay_margin_report` where they apply)."""
    part, law = formation_open_loop(sc)
    h = part.period
    d_sc = float(sc.link_delay.delay)
    cont = np.linalg.eigvals(part.continuous_closed_loop())
    dmax = float(max_delay) if max_delay is not None else max(30.0 * h, 4.0 * d_sc)
    with single_thread_blas():
        margin = max_stable_delay(part, h, max_delay=dmax, step=step or h / 2.0, beyond=1.5)
        lam, rho = spectrum(part.matrix(d_sc))
    rep = {
        "scenario": sc.name, "kind": "formation",
        "sample_period_s": h, "scenario_delay_s": d_sc,
        "max_stable_delay_s": margin["max_stable_delay_s"],
        "margin": margin,
        "spectral_radius_at_scenario_delay": float(rho),
        "stable_at_scenario_delay": bool(rho < 1.0 - NEUTRAL_TOL),
        "continuous_spectral_abscissa": float(np.max(cont.real)),
        "open_loop": {k: v for k, v in part.info.items() if k != "hover_states"},
        "method": ("the continuous formation loop cut at the link holds, linearised at hover "
                   "by Drake (AutoDiffXd), reduced to the tangent space of SO(3)^N; the "
                   "exact one-period map of the sampled-data loop (se3drake.studies.sampled_data, "
                   "Drake's DiscreteTimeApproximation of the zero-order-hold pieces) per "
                   "delay; margin = first loss of stability (se3drake.studies.delay_margin."
                   "max_stable_delay, scan step h/2, refined by golden-section and bisection)"),
    }
    ms = margin["max_stable_delay_s"]
    if margin["bounded_by_scan_limit"]:
        rep["note"] = (f"no delay in [0, {dmax:g}] s destabilises the links: the margin is at "
                       "least the scan's end (each vehicle's own state and the target are "
                       "live; only the neighbours' terms are held, and here they do not "
                       "overcome the live damping); the simulation check is then made at 0.8 "
                       "and 1.25 times the scan's end, both predicted stable")
    if simulate and ms is not None:
        rep["simulation_check"] = delay_simulation_check(sc, part, ms)
    return rep


# -- Monte Carlo ----------------------------------------------------------------------------

def montecarlo_formation(sc, samples, seed=0, duration=None, backend=None,
                         max_wall_time=None, stream=None, progress=False):
    """Convergence of the formation from uniformly random attitudes (module doc)."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    import time

    graph, law = validate_formation(sc, duration=duration)
    runner = FormationRunner(sc, graph, law, backend=backend, log=False, stream=stream)
    rng = np.random.default_rng(int(seed))
    base = initial_states(sc)
    P = law.offset_array
    rows = []
    wall0 = time.perf_counter()
    for k in range(int(samples)):
        qs = [uniform_quaternion(rng) for _ in sc.vehicles]
        states = []
        for i, (x, v, _, w) in enumerate(base):
            quat = sc.vehicles[i].vehicle.representation == "quaternion"
            states.append((x, v, qs[i] if quat else quat_to_rotation(qs[i]), w))
        res = run_formation(sc, duration=duration, runner=runner, states=states, graph=graph,
                            law=law, log=False, progress=False, max_wall_time=max_wall_time,
                            stream=stream)
        X = res.x[-1]
        ref = reference_position(sc, res.t[-1])
        err = float(np.max(np.linalg.norm(X - P - ref, axis=1)))
        ok = res.status == "completed" and err < MC_TOLERANCE_M
        rows.append({"index": k, "quaternions": [q.tolist() for q in qs],
                     "final_formation_error_m": err if np.isfinite(err) else None,
                     "status": res.status, "status_reason": res.status_reason,
                     "converged": bool(ok), "wall_time_s": float(res.wall_time_s)})
        if progress:
            stream.write(f"  sample {k + 1}/{samples}: error {err:.3g} m, {res.status}\n")
    conv = sum(r["converged"] for r in rows)
    n = len(rows)
    lo, hi = _wilson(conv, n)
    errs = [r["final_formation_error_m"] for r in rows if r["final_formation_error_m"]
            is not None]
    return {"scenario": sc.name, "kind": "formation", "samples": n, "seed": int(seed),
            "duration_s": float(sc.simulation.duration if duration is None else duration),
            "tolerance_m": MC_TOLERANCE_M, "converged": int(conv),
            "fraction_converged": conv / n if n else None,
            "wilson_95": [lo, hi],
            "max_final_formation_error_m": max(errs) if errs else None,
            "median_final_formation_error_m": float(np.median(errs)) if errs else None,
            "drawn": "every vehicle's attitude uniform on SO(3) (se3drake.studies."
                     "montecarlo_sampling.uniform_quaternion, numpy default_rng(seed), vehicles in order per "
                     "sample); positions, velocities and rates as in the file",
            "backend": runner.backend, "wall_time_s": time.perf_counter() - wall0,
            "failures": [r for r in rows if not r["converged"]], "runs": rows}


def _wilson(k, n, z=1.96):
    if n == 0:
        return None, None
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    hw = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, c - hw), min(1.0, c + hw)


def formation_bases(loop, context, attitudes):
    """(T, N) for the whole formation's continuous state at an equilibrium: each plant's
    :func:`se3drake.studies.stability.tangent_bases` at its attitude, in the diagram's state
    order (:func:`se3drake.studies.stability.state_layout`); for
    :func:`se3drake.studies.stability.reduce_to_tangent`.  Tangent coordinates come per vehicle
    in the diagram's order, 12 each (x, v, attitude, Omega)."""
    layout = state_layout(loop.diagram, context)
    n = context.num_continuous_states()
    Ts, Ns = [], []
    which = {id(p): k for k, p in enumerate(loop.plants)}
    for sys, sl in sorted(layout.items(), key=lambda kv: kv[1].start):
        k = which.get(id(sys))
        m = sl.stop - sl.start
        if k is None:
            Tp, Np = np.eye(m), np.zeros((m, 0))
        else:
            Tp, Np = tangent_bases(loop.plants[k], attitudes[k])
        Tf = np.zeros((n, Tp.shape[1]))
        Tf[sl, :] = Tp
        Nf = np.zeros((n, Np.shape[1]))
        Nf[sl, :] = Np
        Ts.append(Tf)
        Ns.append(Nf)
    return np.hstack(Ts), np.hstack(Ns)


def attitude_error_poles(tracker_law, inertia):
    """A vehicle's linearised attitude error poles ``J s^2 + K_Omega s + K``, from
    :func:`se3drake.studies.stability.predicted_poles` (its last six, after the translational
    ones)."""
    from types import SimpleNamespace

    sc = SimpleNamespace(actuator=None, translational=NestedSaturation().check(9.81),
                         drag=None, tracker=tracker_law, estimator=None)
    p = scenario_poles(sc, np.asarray(inertia, dtype=float))
    if p is None:
        raise ValueError(f"attitude_error_poles: no linear design for {tracker_law!r}")
    return p[6:]
