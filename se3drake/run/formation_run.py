"""Running a formation scenario: the vehicles and links, the diagram builder, the runner,
the run result, its CSV table and its summary.
"""

import sys
from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from se3drake.blocks.formation.law import min_separation
from se3drake.blocks.sample_and_hold import SampleAndHold
from se3drake.core.limits import check_duration
from se3drake.loops.formation_loop import FormationVehicle, build_formation_loop
from se3drake.run.compiled_formation import compile_formation
from se3drake.run.compiled_build import CompileError
from se3drake.run.simulate import check_backend
from se3drake.run.summary import ABSENT_MEANINGS, NO_SAMPLE, run_keys
from se3drake.run.watch import RunWatch, advance, conclude
from se3drake.scenarios.formation import (
    FormationScenario,
    initial_states,
    reference_position,
    validate_formation,
)


#: final formation error below this counts as converged (m), unless the file says
#: otherwise (``simulation.target_tolerance``).
CONVERGED_M = 0.05


# -- building ---------------------------------------------------------------------------

def formation_vehicles(sc: FormationScenario):
    """The :class:`~se3drake.loops.formation_loop.FormationVehicle` specifications."""
    return [FormationVehicle(float(m.vehicle.mass), np.asarray(m.vehicle.inertia, dtype=float),
                             m.tracker, m.extraction, m.vehicle.representation,
                             float(m.k_manifold)) for m in sc.vehicles]


def link_hold(sc):
    if sc.link_delay is None:
        return None
    return SampleAndHold(period=float(sc.link_delay.period), delay=float(sc.link_delay.delay))


def make_builder(sc, graph, law, log=True, link_delay="scenario", log_period=None,
                 progress=None, stream=None):
    """``make(builder)`` for compile_loop: the formation loop, with control loggers
    (``control_loggers`` on the handle) when ``log``; ``progress``: the build's
    ``building formation: vehicle k/N`` lines (:func:`build_formation_loop`)."""
    from pydrake.systems.primitives import LogVectorOutput

    vehicles = formation_vehicles(sc)
    hold = link_hold(sc) if link_delay == "scenario" else link_delay
    lp = float(sc.simulation.log_period if log_period is None else log_period)

    def make(builder=None):
        from pydrake.systems.framework import DiagramBuilder
        own = builder is None
        b = DiagramBuilder() if own else builder
        loop = build_formation_loop(vehicles, graph, law, reference=sc.reference, builder=b,
                                    log=log, link_delay=hold, log_period=lp,
                                    progress=progress, stream=stream)
        loop.control_loggers = []
        if log:
            for i, tk in enumerate(loop.trackers):
                lg = LogVectorOutput(tk.GetOutputPort("control"), b, lp)
                lg.set_name(f"vehicle_{i}/control_logger")
                loop.control_loggers.append(lg)
        if own:
            loop.diagram = b.Build()
            loop.diagram.set_name("formation_loop")
        return loop
    return make


class FormationRunner:
    """A formation's loop ready to simulate with either backend: ``diagram``, ``loop``
    (the handle: loggers), :meth:`initialize` and :meth:`positions`.

    The compiled backend is :func:`~se3drake.run.compiled_formation.compile_formation`
    (one program per distinct member; ``compiled`` is its CompiledFormation, whose
    ``reference`` holds the members' blocks for parameters)."""

    def __init__(self, sc, graph, law, backend=None, log=True, link_delay="scenario",
                 stream=None, progress=None):
        stream = sys.stderr if stream is None else stream
        self.scenario, self.graph, self.law = sc, graph, law
        self.backend = check_backend(backend or sc.simulation.backend)
        hold = link_hold(sc) if link_delay == "scenario" else link_delay
        self.compiled = None
        if self.backend == "compiled":
            try:
                self.compiled = compile_formation(
                    formation_vehicles(sc), graph, law, reference=sc.reference,
                    link_delay=hold, log=log, log_period=float(sc.simulation.log_period),
                    progress=progress)
            except CompileError as e:
                stream.write(f"se3drake: {e}; running the diagram backend instead\n")
                self.backend = "diagram"
        if self.compiled is not None:
            self.loop, self.diagram = self.compiled, self.compiled.diagram
            self.plants = self.compiled.reference.plants
        else:
            # progress: the build's lines (after ~2 s by default)
            make = make_builder(sc, graph, law, log=log, link_delay=hold, progress=progress,
                                stream=stream)
            self.loop = make()
            self.diagram = self.loop.diagram
            self.plants = self.loop.plants
        self.n = len(self.plants)

    def initialize(self, ctx, states):
        """Write the vehicles' states (and the link holds) into a root context."""
        return self.loop.set_initial_states(ctx, states)

    def plant_state(self, i, ctx):
        if self.compiled is not None:
            return self.compiled.plant_state(i, ctx)
        return self.plants[i].GetMyContextFromRoot(ctx).get_continuous_state_vector() \
            .CopyToVector()

    def plant_states(self, ctx):
        """Every vehicle's native state."""
        if self.compiled is not None:
            return self.compiled.plant_states(ctx)
        return [self.plant_state(i, ctx) for i in range(self.n)]

    def positions(self, ctx):
        if self.compiled is not None:
            return self.compiled.positions(ctx)
        return np.array([self.plant_state(i, ctx)[0:3] for i in range(self.n)])

    def logs(self, ctx):
        """(t (K,), per vehicle (K, native) states, per vehicle (K, 4) controls)."""
        if self.compiled is not None:
            return self.compiled.logs(ctx)
        loop = self.loop
        logs = [lg.FindLog(ctx) for lg in loop.loggers]
        ulogs = [lg.FindLog(ctx) for lg in loop.control_loggers]
        K = min([lg.num_samples() for lg in logs] + [lg.num_samples() for lg in ulogs])
        t = logs[0].sample_times()[:K].copy()
        return (t, [lg.data()[:, :K].T.copy() for lg in logs],
                [lg.data()[:, :K].T.copy() for lg in ulogs])


def configure(simulator, sim):
    ResetIntegratorFromFlags(simulator, sim.integrator, sim.max_step)
    try:
        simulator.get_mutable_integrator().set_target_accuracy(sim.accuracy)
    except RuntimeError:
        pass


def _errors(X, P, ref):
    """Per-sample per-vehicle distance to the place in the formation: (K, N)."""
    return np.linalg.norm(X - P[None] - ref[:, None, :], axis=2)


@dataclass
class FormationRunResult:
    scenario: FormationScenario
    graph: object
    law: object
    t: np.ndarray
    states: list            # per vehicle (K, native) plant states
    x: np.ndarray           # (K, N, 3)
    v: np.ndarray
    R: np.ndarray           # (K, N, 3, 3)
    w: np.ndarray           # (K, N, 3)
    u: np.ndarray           # (K, N, 4)
    wall_time_s: float
    steps: int
    status: str = "completed"
    status_reason: Optional[str] = None
    budget: bool = False
    requested_duration: Optional[float] = None
    backend: str = "compiled"

    @property
    def formation_errors(self):
        """(K, N): each vehicle's distance to its place x_d(t) + p_i."""
        ref = reference_position(self.scenario, self.t)
        return _errors(self.x, self.law.offset_array, np.atleast_2d(ref))


def run_formation(sc: FormationScenario, duration=None, backend=None, *, partial=True,
                  max_wall_time=None, progress=None, stream=None, states=None,
                  graph=None, law=None, runner=None, log=True) -> FormationRunResult:
    """Simulate a formation under a :class:`~se3drake.run.watch.RunWatch` (divergence: the
    formation error past ``divergence_factor * max(initial error, 1 m)``).

    Args:
        duration: overrides ``simulation.duration``.
        backend: ``compiled`` (default from the file) or ``diagram``.
        partial: an early end (a singular configuration, divergence, a budget, Ctrl-C)
            returns what was logged with its status instead of raising.
        states: initial states overriding the file's (Monte Carlo).
        runner: a :class:`FormationRunner` to reuse (its backend).
    """
    if graph is None or law is None:
        graph, law = validate_formation(sc, duration=duration)
    sim = sc.simulation
    T = check_duration(float(sim.duration if duration is None else duration),
                       "simulation.duration" if duration is None else "duration")
    runner = runner or FormationRunner(sc, graph, law, backend=backend, stream=stream,
                                       progress=progress)
    simulator = Simulator(runner.diagram)
    configure(simulator, sim)
    ctx = simulator.get_mutable_context()
    runner.initialize(ctx, initial_states(sc) if states is None else states)
    P = law.offset_array

    def ferr(c):
        X = runner.positions(c)
        ref = reference_position(sc, c.get_time())
        return np.array([float(np.max(np.linalg.norm(X - P - ref, axis=1))), 0.0, 0.0])
    e0 = ferr(ctx)
    watch = RunWatch(T, position=ferr, target=np.zeros(3), x0=e0,
                     divergence_factor=sim.divergence_factor,
                     stop_on_divergence=sim.stop_on_divergence,
                     max_wall_time=sim.max_wall_time if max_wall_time is None
                     else max_wall_time, max_steps=sim.max_steps, progress=progress,
                     stream=stream, max_log_memory=sim.max_log_memory)
    def reword(why):
        return why.replace("position error", "formation error")

    def states(c):
        return np.concatenate(runner.plant_states(c))
    failure = advance(simulator, T, watch, states, reword=reword)
    status, reason, budget = conclude(failure, watch, partial, reword=reword)
    res = collect(sc, graph, law, runner, ctx, watch.wall,
                  simulator.get_integrator().get_num_steps_taken(), T) if log else \
        FormationRunResult(sc, graph, law, np.array([ctx.get_time()]),
                           [s[None] for s in runner.plant_states(ctx)],
                           runner.positions(ctx)[None], None, None, None, None, watch.wall,
                           simulator.get_integrator().get_num_steps_taken(),
                           requested_duration=T, backend=runner.backend)
    res.status, res.status_reason, res.budget = status, reason, budget
    return res


def collect(sc, graph, law, runner, ctx, wall, steps, T):
    """The run's logs as a :class:`FormationRunResult`."""
    t, states, controls = runner.logs(ctx)
    X, V, R, W = [], [], [], []
    for i, plant in enumerate(runner.plants):
        S = states[i]
        X.append(S[:, 0:3])
        V.append(S[:, 3:6])
        W.append(S[:, -3:])
        with np.errstate(all="ignore"):
            if plant.representation == "rotation_matrix":
                Ri = S[:, 6:15].reshape(-1, 3, 3)
            else:
                Ri = np.array([plant.rotation_from_state(s) for s in S]).reshape(-1, 3, 3)
        R.append(Ri)
    st = lambda A: np.stack(A, axis=1)  # noqa: E731
    return FormationRunResult(sc, graph, law, t, states, st(X), st(V), st(R), st(W),
                              st(controls), wall, steps, requested_duration=T,
                              backend=runner.backend)


# -- outputs ------------------------------------------------------------------------------

def csv_columns(n):
    cols = ["t"]
    for i in range(n):
        p = f"v{i}_"
        cols += [p + f"x{k}" for k in (1, 2, 3)] + [p + f"v{k}" for k in (1, 2, 3)]
        cols += [p + f"R{a}{b}" for a in (1, 2, 3) for b in (1, 2, 3)]
        cols += [p + f"w{k}" for k in (1, 2, 3)] + [p + f"u{k}" for k in (1, 2, 3, 4)]
    return cols


def trajectory_table(res: FormationRunResult):
    K, n = res.x.shape[0], res.x.shape[1]
    blocks = [res.t[:, None]]
    for i in range(n):
        blocks += [res.x[:, i], res.v[:, i], res.R[:, i].reshape(K, 9), res.w[:, i],
                   res.u[:, i]]
    return csv_columns(n), np.hstack(blocks)


#: the keys of summary.json that need a logged sample (null without one).
_SAMPLE_KEYS = ("final_formation_error_m", "min_separation_m", "max_formation_error_m",
                "converged")
#: the meanings of summary.json's nulls (ABSENT_MEANINGS with the sample keys).
FORMATION_ABSENT_MEANINGS = ABSENT_MEANINGS | {k: NO_SAMPLE for k in _SAMPLE_KEYS}


def summarize_formation(res: FormationRunResult):
    """The keys of summary.json."""
    sc = res.scenario
    n = len(sc.vehicles)
    tol = float(sc.simulation.target_tolerance or CONVERGED_M)
    out = {"scenario": sc.name, "kind": "formation", "num_vehicles": n,
           "duration_s": float(res.t[-1]) if len(res.t) else 0.0}
    if len(res.t):
        with np.errstate(all="ignore"):
            E = res.formation_errors
            fe = E.max(axis=1)
            d, k, pair = min_separation(res.x)
            tilt = np.degrees(np.arccos(np.clip(res.R[:, :, 2, 2], -1, 1)))
            out.update({
                "final_formation_error_m": float(fe[-1]),
                "initial_formation_error_m": float(fe[0]),
                "max_formation_error_m": float(fe.max()),
                "final_error_per_vehicle_m": [float(e) for e in E[-1]],
                "converged": bool(fe[-1] < tol),
                "convergence_tolerance_m": tol,
                "settling_time_s": _settling(res.t, fe, tol),
                "min_separation_m": float(d),
                "min_separation_pair": [int(pair[0]), int(pair[1])],
                "min_separation_time_s": float(res.t[k]),
                "max_tilt_deg": float(np.nanmax(tilt)),
                "final_tilt_deg": [float(a) for a in tilt[-1]],
                "max_thrust_N": [float(a) for a in np.nanmax(res.u[:, :, 0], axis=0)],
                "max_torque_Nm": [float(a) for a in
                                  np.nanmax(np.linalg.norm(res.u[:, :, 1:4], axis=2), axis=0)],
            })
    else:
        out.update({k: None for k in _SAMPLE_KEYS})
    ev = res.graph.eigenvalues()
    out.update({
        "graph_eigenvalues": [[float(z.real), float(z.imag)] for z in
                              sorted(ev, key=lambda z: (z.real, z.imag))],
        "unit_tree": bool(res.graph.is_unit_tree()),
        "link_delay": (None if sc.link_delay is None else
                       {"period_s": float(sc.link_delay.period),
                        "delay_s": float(sc.link_delay.delay)}),
        **run_keys(res, sc.simulation),
    })
    return out


def _settling(t, fe, tol):
    """First time after which the formation error stays below tol (None if never)."""
    above = np.flatnonzero(~(fe < tol))
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return None
    return float(t[above[-1] + 1])
