"""The speed benchmark of record: ``se3drake benchmark`` writes ``analysis/benchmarks.md``.

For each thesis scenario of Chapter 5 (Figures 5.1, 5.2, 5.5, 5.6) it measures

* the **diagram**: the scenario's Drake Diagram (:func:`se3drake.simulate.build`, four
  LeafSystems) run with the scenario's integrator at a given accuracy;
* the **fused baseline**: the same closed loop written as one numpy function
  ``f(t, s) -> ds/dt`` (:class:`FusedLoop`) calling the very same pure functions
  (:func:`~se3drake.systems.translational_jet`, the extraction's ``reference``,
  :func:`~se3drake.attitude_tracker.control`,
  :func:`~se3drake.vehicle_plant.vehicle_derivatives`), wrapped in one LeafSystem
  (:class:`FusedSystem`) and integrated by the same Drake integrator;
* the **accuracy**: the largest position deviation of the diagram's run from a
  tight-tolerance reference run (runge_kutta5 at 1e-12, dense output), over every
  integrator step of the whole trajectory, for accuracies 1e-3 ... 1e-6;
* a **profile** of a diagram run (cProfile, top functions by tottime), the cost of
  each LeafSystem callback inside the diagram, and a micro-benchmark of the pure
  callbacks.

Timings are the best of a few repeats, the diagram and the fused loop alternately
(the machine may be shared); the run's load average is printed in the header.
``quick=True`` (the smoke test) runs 2 s instead of 20 s, once, at the scenario's
accuracy only, against a looser reference.
"""

from __future__ import annotations

import cProfile
import dataclasses
import datetime
import io
import os
import platform
import pstats
import sys
import time
import timeit
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, LeafSystem

from .attitude_tracker import control as tracker_control
from . import geometry
from .scenario import Scenario, load_scenario, validate
from .simulate import build, configure_simulator, initial_state, make_plant
from .systems import translational_jet
from .vehicle_plant import (attitude_on_manifold, attitude_to_rotation, project_attitude,
                            vehicle_derivatives)

#: The four thesis scenarios of Chapter 5 (files in ``diagrams/thesis``).
SCENARIOS = ("fig5_1_rotation_upright", "fig5_2_rotation_upside_down",
             "fig5_5_quaternion_upright", "fig5_6_quaternion_upside_down")
#: Accuracies of the accuracy study.
ACCURACIES = (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 1e-6)
#: The position deviation from the reference that a setting must keep (m).
POSITION_TOLERANCE = 1e-4
#: The reference run (integrator, accuracy) and its self-check accuracy.
REFERENCE = ("runge_kutta5", 1e-12)
REFERENCE_CHECK = ("runge_kutta5", 1e-11)
#: Targets reported against (not tests).
TARGET_RATIO = 1.5
TARGET_REALTIME = 100.0


def scenario_file(name):
    """Path of a thesis scenario file (repository checkout, else the working directory)."""
    here = Path(__file__).resolve().parents[1] / "diagrams" / "thesis" / f"{name}.yaml"
    if here.exists():
        return here
    return Path("diagrams") / "thesis" / f"{name}.yaml"


def load_thesis_scenario(name) -> Scenario:
    return load_scenario(scenario_file(name))


def with_accuracy(scenario: Scenario, accuracy=None, integrator=None, log_period=None):
    """A copy of the scenario with other simulation settings."""
    s = scenario.simulation
    sim = dataclasses.replace(
        s, accuracy=s.accuracy if accuracy is None else float(accuracy),
        integrator=s.integrator if integrator is None else integrator,
        log_period=s.log_period if log_period is None else float(log_period))
    return dataclasses.replace(scenario, simulation=sim)


# --------------------------------------------------------------------------
# The fused baseline
# --------------------------------------------------------------------------
class FusedLoop:
    """The closed loop of Figure 4.1 for a scenario as ONE numpy function.

    ``f(t, s)`` maps the plant's native state ``s = (x, v, attitude, Omega)`` to its
    time derivative by calling the same pure functions as the diagram's LeafSystems,
    in the same order and with the same arguments, without ports in between.
    """

    def __init__(self, scenario: Scenario):
        validate(scenario)
        self.scenario = scenario
        self.plant = make_plant(scenario)  # parameters and make_state only
        p = self.plant
        self.representation = p.representation
        self.mass, self.gravity = p.mass, p.gravity
        self.J, self.J_inv, self.k_manifold = p.inertia, p.inertia_inv, p.k_manifold
        self.law = scenario.translational.check(p.gravity)
        self.extraction = scenario.extraction.check()
        self.stabilizer = scenario.tracker.check()
        self.xbar = np.asarray(scenario.target_position, dtype=float)
        self.num_states = p.num_states
        na = p.num_states - 9
        self._att = slice(6, 6 + na)
        self._om = slice(6 + na, 9 + na)
        self._quat = self.stabilizer.representation == "quaternion"
        self._zero3 = np.zeros(3)

    def initial_state(self):
        return initial_state(self.scenario, self.plant)

    def f(self, t, s):
        """ds/dt of the closed loop at the native state s."""
        x, v, att, W = s[0:3], s[3:6], s[self._att], s[self._om]
        # The attitude as the plant's output ports report it to the controllers.
        att_out = attitude_on_manifold(att, self.representation)
        R = attitude_to_rotation(att_out, self.representation)
        j = translational_jet(self.law, x, v, self.xbar, R, W, self.mass, self.gravity)
        ref = self.extraction.reference((j[0:3], j[3:6], j[6:9]), (j[9:12], j[12:15], j[15:18]))
        u1, tau = tracker_control(ref, att_out if self._quat else R, W, self.J,
                                  self.stabilizer)
        u = np.array([u1, tau[0], tau[1], tau[2]])
        dx, dv, dA, dW = vehicle_derivatives(x, v, att, W, u, self._zero3, self._zero3,
                                             self.mass, self.gravity, self.J, self.J_inv,
                                             self.representation, self.k_manifold)
        return np.concatenate([dx, dv, dA, dW])


class FusedSystem(LeafSystem):
    """One LeafSystem with one continuous state whose derivative is ``FusedLoop.f``.

    Like the plant, it projects the attitude back on its manifold after every step
    (:func:`~se3drake.vehicle_plant.project_attitude`), so both integrate the same
    model step by step.
    """

    def __init__(self, loop: FusedLoop):
        LeafSystem.__init__(self)
        self.loop = loop
        self._f = loop.f
        index = self.DeclareContinuousState(BasicVector(loop.initial_state()))
        self.DeclareStateOutputPort("state", index)
        if getattr(loop.plant, "project", False) and loop.representation != "euler":
            self.DeclarePerStepUnrestrictedUpdateEvent(self._project)

    def DoCalcTimeDerivatives(self, context, derivatives):
        s = context.get_continuous_state_vector().CopyToVector()
        derivatives.get_mutable_vector().SetFromVector(self._f(context.get_time(), s))

    def _project(self, context, state):
        xc = state.get_mutable_continuous_state().get_mutable_vector()
        s = xc.CopyToVector()
        s[self.loop._att] = project_attitude(s[self.loop._att], self.loop.representation)
        xc.SetFromVector(s)


# --------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------
@dataclass
class Timing:
    """One timed integration (the best of ``repeats``)."""
    kind: str
    accuracy: float
    duration: float
    wall_s: float
    cpu_s: float
    steps: int
    evals: int
    final_state: np.ndarray
    repeats: int = 1

    @property
    def wall_per_sim_s(self):
        return self.wall_s / self.duration

    @property
    def realtime_factor(self):
        return self.duration / self.wall_s

    @property
    def us_per_eval(self):
        return 1e6 * self.wall_s / max(self.evals, 1)


def _diagram_setup(scenario):
    loop = build(scenario, log=False)
    x0 = initial_state(scenario, loop.plant)

    def set_state(ctx):
        loop.plant.GetMyContextFromRoot(ctx).SetContinuousState(x0)

    def get_state(ctx):
        return loop.plant.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
    return loop.diagram, set_state, get_state


def _fused_setup(scenario):
    system = FusedSystem(FusedLoop(scenario))
    x0 = system.loop.initial_state()

    def set_state(ctx):
        ctx.SetContinuousState(x0)

    def get_state(ctx):
        return ctx.get_continuous_state_vector().CopyToVector()
    return system, set_state, get_state


def timed_run(kind, scenario, accuracy, duration, repeats=1, setup=None) -> Timing:
    """Integrate the diagram (``kind="diagram"``) or the fused loop (``"fused"``)."""
    system, set_state, get_state = setup or (
        _diagram_setup(scenario) if kind == "diagram" else _fused_setup(scenario))
    settings = with_accuracy(scenario, accuracy).simulation
    best = None
    for _ in range(max(1, repeats)):
        sim = Simulator(system)
        configure_simulator(sim, settings)
        ctx = sim.get_mutable_context()
        set_state(ctx)
        sim.Initialize()
        w0, c0 = time.perf_counter(), time.process_time()
        sim.AdvanceTo(duration)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        integ = sim.get_integrator()
        run = Timing(kind, accuracy, duration, wall, cpu, integ.get_num_steps_taken(),
                     integ.get_num_derivative_evaluations(), get_state(ctx), repeats)
        if best is None or run.wall_s < best.wall_s:
            best = run
    return best


def timed_pair(scenario, accuracy, duration, repeats=1, setups=None, min_total_s=0.0,
               max_repeats=15):
    """(diagram, fused) Timings, the best of ``repeats`` runs each (more, up to
    ``max_repeats``, until each has run ``min_total_s``), taken alternately so that a
    burst of load on a shared machine hits both alike."""
    dsetup, fsetup = setups or (_diagram_setup(scenario), _fused_setup(scenario))
    best = [None, None]
    total = [0.0, 0.0]
    n = 0
    while n < max(1, repeats) or (min(total) < min_total_s and n < max_repeats):
        for k, (kind, setup) in enumerate((("diagram", dsetup), ("fused", fsetup))):
            run = timed_run(kind, scenario, accuracy, duration, 1, setup)
            total[k] += run.wall_s
            if best[k] is None or run.wall_s < best[k].wall_s:
                best[k] = run
        n += 1
    for b in best:
        b.repeats = n
    return best[0], best[1]


def reference_trajectory(scenario, duration, integrator=REFERENCE[0], accuracy=REFERENCE[1]):
    """Dense output (PiecewisePolynomial of the native state) of a tight-tolerance run of
    the fused loop (the same vector field as the diagram; see the final-state check)."""
    system, set_state, _ = _fused_setup(scenario)
    settings = with_accuracy(scenario, accuracy, integrator).simulation
    sim = Simulator(system)
    configure_simulator(sim, settings)
    ctx = sim.get_mutable_context()
    set_state(ctx)
    sim.Initialize()
    integ = sim.get_mutable_integrator()
    integ.StartDenseIntegration()
    sim.AdvanceTo(duration)
    traj = integ.StopDenseIntegration()
    return traj, integ.get_num_steps_taken()


def position_deviation(scenario, accuracy, duration, reference):
    """Max over the diagram's integrator steps of |x(t_k) - x_ref(t_k)| (m)."""
    sc = with_accuracy(scenario, accuracy, log_period=0.0)
    loop = build(sc, log=True)
    sim = Simulator(loop.diagram)
    configure_simulator(sim, sc.simulation)
    ctx = sim.get_mutable_context()
    loop.plant.GetMyContextFromRoot(ctx).SetContinuousState(initial_state(sc, loop.plant))
    sim.Initialize()
    sim.AdvanceTo(duration)
    log = loop.loggers["state"].FindLog(ctx)
    t, X = log.sample_times(), log.data()
    keep = t <= reference.end_time()
    t, X = t[keep], X[:, keep]
    Xref = reference.vector_values(t)
    return float(np.max(np.linalg.norm(X[0:3] - Xref[0:3], axis=0)))


def trajectory_difference(a, b, duration, n=2001):
    """Max position difference of two dense trajectories on n common times (m)."""
    t = np.linspace(0.0, min(duration, a.end_time(), b.end_time()), n)
    return float(np.max(np.linalg.norm(a.vector_values(t)[0:3] - b.vector_values(t)[0:3],
                                       axis=0)))


# --------------------------------------------------------------------------
# Micro-benchmarks and the per-callback cost inside the diagram
# --------------------------------------------------------------------------
def _best_us_interleaved(fns, min_time=0.05, repeats=5):
    """Best time of one call of each of fns (us), timed round-robin so that a burst of
    load hits all of them alike (their differences stay meaningful)."""
    ns = []
    for fn in fns:
        n = 1
        while timeit.timeit(fn, number=n) < min_time and n < 1e6:
            n *= 4
        ns.append(n)
    best = [float("inf")] * len(fns)
    for _ in range(repeats):
        for i, (fn, n) in enumerate(zip(fns, ns)):
            best[i] = min(best[i], 1e6 * timeit.timeit(fn, number=n) / n)
    return best


def _state_at(scenario, t):
    """A native state of the scenario's closed loop at time t (fused run)."""
    system, set_state, get_state = _fused_setup(scenario)
    sim = Simulator(system)
    configure_simulator(sim, scenario.simulation)
    set_state(sim.get_mutable_context())
    sim.AdvanceTo(t)
    return get_state(sim.get_context())


def pure_callback_costs(quick=False) -> Dict[str, float]:
    """us per call of the pure functions that the LeafSystems call (states at t = 0.5 s
    of the Fig 5.2 and Fig 5.6 runs)."""
    out = {}
    reps = 3 if quick else 15
    mt = 0.01 if quick else 0.03
    for name, label in (("fig5_2_rotation_upside_down", "rotation"),
                        ("fig5_6_quaternion_upside_down", "quaternion")):
        sc = load_thesis_scenario(name)
        fl = FusedLoop(sc)
        s = _state_at(sc, 0.5)
        x, v, att, W = s[0:3], s[3:6], s[fl._att], s[fl._om]
        att_out = attitude_on_manifold(att, fl.representation)
        R = attitude_to_rotation(att_out, fl.representation)
        j = translational_jet(fl.law, x, v, fl.xbar, R, W, fl.mass, fl.gravity)
        Tj, xj = (j[0:3], j[3:6], j[6:9]), (j[9:12], j[12:15], j[15:18])
        ref = fl.extraction.reference(Tj, xj)
        A = att_out if fl._quat else R
        u1, tau = tracker_control(ref, A, W, fl.J, fl.stabilizer)
        u = np.array([u1, tau[0], tau[1], tau[2]])
        z = fl._zero3
        fns = {}
        if label == "rotation":
            fns["translational_jet (NestedSaturation)"] = (
                lambda: translational_jet(fl.law, x, v, fl.xbar, R, W, fl.mass, fl.gravity))
        fns[f"{type(fl.extraction).__name__}.reference"] = (
            lambda: fl.extraction.reference(Tj, xj))
        fns[f"attitude_tracker.control ({type(fl.stabilizer).__name__})"] = (
            lambda: tracker_control(ref, A, W, fl.J, fl.stabilizer))
        fns[f"vehicle_derivatives ({fl.representation})"] = (
            lambda: vehicle_derivatives(x, v, att, W, u, z, z, fl.mass, fl.gravity, fl.J,
                                        fl.J_inv, fl.representation, fl.k_manifold))
        fns[f"fused f(t, s) ({label} loop)"] = lambda: fl.f(0.5, s)
        out.update(zip(fns, _best_us_interleaved(list(fns.values()), mt, reps)))
    return out


def numpy_op_costs(quick=False) -> Dict[str, float]:
    """us per call of typical numpy operations on 3-vectors (the laws' building blocks)."""
    a, b = np.array([0.3, -0.2, 0.5]), np.array([1.1, 0.4, -0.7])
    R = np.eye(3) + 0.1
    c = 0.7
    mt, reps = (0.01, 3) if quick else (0.02, 15)
    ops = {
        "a * b (3-vectors)": lambda: a * b,
        "c * a (scalar times 3-vector)": lambda: c * a,
        "a @ b": lambda: a @ b,
        "R @ a (3x3 times 3-vector)": lambda: R @ a,
        "np.tanh(a)": lambda: np.tanh(a),
        "np.array([x, y, z]) of scalars": lambda: np.array([c, c, c]),
        "np.cross(a, b)": lambda: np.cross(a, b),
        "geometry.cross(a, b)": lambda: geometry.cross(a, b),
    }
    return dict(zip(ops, _best_us_interleaved(list(ops.values()), mt, reps)))


class _Source(LeafSystem):
    """A state-dependent 3-vector output (for the dispatch measurement)."""

    def __init__(self):
        LeafSystem.__init__(self)
        self.DeclareContinuousState(3)
        self._y = np.zeros(3)
        self.DeclareVectorOutputPort("y", 3, self._calc, prerequisites_of_calc={self.xc_ticket()})

    def _calc(self, context, output):
        output.SetFromVector(self._y)


class _Relay(LeafSystem):
    """Output = input (read one port, write one port) or nothing (``write=False``)."""

    def __init__(self, write=True):
        LeafSystem.__init__(self)
        self._u = self.DeclareVectorInputPort("u", 3)
        self._write = write
        self.DeclareVectorOutputPort("y", 3, self._calc,
                                     prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc(self, context, output):
        if self._write:
            output.SetFromVector(self._u.Eval(context))


def framework_callback_costs(quick=False) -> Dict[str, float]:
    """us of one Python output callback evaluated by Drake: an empty one (dispatch only)
    and one that reads its input and writes its output."""
    from pydrake.systems.framework import DiagramBuilder
    mt, reps = (0.01, 3) if quick else (0.02, 15)
    out = {}
    for label, write in (("empty Python output callback (C++ -> Python dispatch)", False),
                         ("Python callback reading one input, writing one output", True)):
        b = DiagramBuilder()
        src, relay = b.AddSystem(_Source()), b.AddSystem(_Relay(write))
        b.Connect(src.get_output_port(), relay.get_input_port())
        d = b.Build()
        ctx = d.CreateDefaultContext()
        sc, rc = src.GetMyContextFromRoot(ctx), relay.GetMyContextFromRoot(ctx)
        x0 = np.zeros(3)

        def upstream():
            ctx.SetContinuousState(x0)
            src.get_output_port().Eval(sc)

        def both():
            upstream()
            relay.get_output_port().Eval(rc)
        t_up, t_both = _best_us_interleaved([upstream, both], mt, reps)
        out[label] = t_both - t_up
    return out


def diagram_callback_costs(scenario, quick=False) -> List[tuple]:
    """Cost (us) of each stage inside the diagram, from cumulative port evaluations.

    After invalidating the caches (setting the state), evaluate in pipeline order:
    the plant's state signals as the stages read them, then ``tx_jet``,
    ``attitude_reference``, ``control``, and the diagram's time derivatives.  Each
    stage's cost is the difference of consecutive cumulative timings, so it includes
    the C++ -> Python dispatch, the port reads/writes and the wrapper's checks.
    """
    loop = build(scenario, log=False)
    d = loop.diagram
    ctx = d.CreateDefaultContext()
    loop.plant.GetMyContextFromRoot(ctx).SetContinuousState(_state_at(scenario, 0.5))
    x0 = ctx.get_continuous_state_vector().CopyToVector()
    deriv = d.AllocateTimeDerivatives()
    tr, ex, tk = loop.translational, loop.extraction, loop.tracker
    trc, exc, tkc = (s.GetMyContextFromRoot(ctx) for s in (tr, ex, tk))
    state_inputs = [(tr.GetInputPort("translational_state"), trc),
                    (tr.GetInputPort("rotational_state"), trc),
                    (tk.GetInputPort("attitude_state"), tkc)]

    def step0():
        ctx.SetContinuousState(x0)

    def step1():
        step0()
        for port, c in state_inputs:
            port.Eval(c)

    def step2():
        step1()
        tr.GetOutputPort("tx_jet").Eval(trc)

    def step3():
        step2()
        ex.GetOutputPort("attitude_reference").Eval(exc)

    def step4():
        step3()
        tk.GetOutputPort("control").Eval(tkc)

    def step5():
        step4()
        d.CalcTimeDerivatives(ctx, deriv)

    def full():
        step0()
        d.CalcTimeDerivatives(ctx, deriv)

    mt, reps = (0.01, 3) if quick else (0.02, 25)
    cum = _best_us_interleaved([step0, step1, step2, step3, step4, step5, full], mt, reps)
    names = ["invalidate (SetContinuousState)",
             "plant state signals (translational_state, rotational_state, attitude_state)",
             "TranslationalController (tx_jet)", "AttitudeExtractor (attitude_reference)",
             "AttitudeTracker (control)", "VehiclePlant (DoCalcTimeDerivatives)"]
    rows = [(names[0], cum[0])]
    for k in range(1, 6):
        rows.append((names[k], cum[k] - cum[k - 1]))
    rows.append(("total: one diagram CalcTimeDerivatives (after invalidation, minus it)",
                 cum[6] - cum[0]))
    return rows


def profile_run(scenario, duration, top=15):
    """cProfile of a diagram run: (total s, evals, rows of the top functions by tottime)."""
    system, set_state, _ = _diagram_setup(scenario)
    sim = Simulator(system)
    configure_simulator(sim, scenario.simulation)
    set_state(sim.get_mutable_context())
    sim.Initialize()
    pr = cProfile.Profile()
    pr.enable()
    sim.AdvanceTo(duration)
    pr.disable()
    evals = sim.get_integrator().get_num_derivative_evaluations()
    st = pstats.Stats(pr, stream=io.StringIO())
    rows = []
    for (fname, line, func), (cc, nc, tt, ct, _) in st.stats.items():
        if fname == "~":            # a built-in function
            label = func
        else:
            short = fname
            for marker in ("site-packages/", "se3drake/"):
                if marker in fname:
                    short = ("se3drake/" if marker == "se3drake/" else "") + \
                        fname.split(marker, 1)[1]
            label = f"{short}:{line}({func})"
        rows.append((tt, ct, nc, label))
    rows.sort(reverse=True)
    return st.total_tt, evals, rows[:top]


# --------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------
def _cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _versions():
    from importlib.metadata import version, PackageNotFoundError
    try:
        drake = version("drake")
    except PackageNotFoundError:
        drake = "unknown"
    return platform.python_version(), drake, np.__version__


def _loadavg():
    try:
        return "%.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        return "n/a"


def _g(x, digits=3):
    return "n/a" if x is None else f"{x:.{digits}g}"


@dataclass
class ScenarioResult:
    """The rows of one scenario (one per accuracy) and its reference run."""
    name: str
    scenario_accuracy: float
    rows: List[dict] = field(default_factory=list)
    reference: tuple = REFERENCE
    reference_steps: int = 0
    reference_self_check: Optional[float] = None
    loosest_ok: Optional[float] = None

    def row(self, accuracy):
        return next((r for r in self.rows if r["accuracy"] == accuracy), None)


TABLE_HEADER = ("| scenario | accuracy | wall s per sim s | real-time factor | fused wall s per "
                "sim s | ratio diagram/fused | steps | derivative evals | us per eval | max "
                "position deviation from reference m | fused steps / evals | fused us per eval "
                "| cpu s per sim s | final state diff diagram-fused |")
TABLE_RULE = "|" + "---|" * 14


def _table_row(name, r, bold=False):
    d, f = r["diagram"], r["fused"]
    acc = f"**{r['accuracy']:g}**" if bold else f"{r['accuracy']:g}"
    return (f"| {name} | {acc} | {d.wall_per_sim_s:.4f} | {d.realtime_factor:.1f} | "
            f"{f.wall_per_sim_s:.4f} | {d.wall_s / f.wall_s:.2f} | {d.steps} | {d.evals} | "
            f"{d.us_per_eval:.0f} | {_g(r['deviation'], 2)} | {f.steps} / {f.evals} | "
            f"{f.us_per_eval:.0f} | {d.cpu_s / d.duration:.4f} | {r['final_diff']:.2g} |")


def run_scenario(name, duration, accuracies, repeats, reference=REFERENCE,
                 reference_check=REFERENCE_CHECK, log=print, main_repeats=None,
                 min_total_s=0.0) -> ScenarioResult:
    """Timings (best of ``repeats``, ``main_repeats`` at the scenario's own accuracy, more
    until each system has run ``min_total_s``), final-state agreement and position
    deviation for each accuracy."""
    sc = load_thesis_scenario(name)
    res = ScenarioResult(name, sc.simulation.accuracy, reference=reference)
    ref, res.reference_steps = reference_trajectory(sc, duration, *reference)
    if reference_check is not None:
        chk, _ = reference_trajectory(sc, duration, *reference_check)
        res.reference_self_check = trajectory_difference(ref, chk, duration)
    setups = (_diagram_setup(sc), _fused_setup(sc))
    for acc in accuracies:
        n = main_repeats if (main_repeats and acc == res.scenario_accuracy) else repeats
        d, f = timed_pair(sc, acc, duration, n, setups, min_total_s)
        dev = position_deviation(sc, acc, duration, ref)
        diff = float(np.max(np.abs(d.final_state - f.final_state)))
        res.rows.append({"accuracy": acc, "diagram": d, "fused": f, "deviation": dev,
                         "final_diff": diff})
        log(_table_row(name, res.rows[-1], acc == res.scenario_accuracy))
    # The loosest accuracy from which every tighter one of the sweep meets the tolerance.
    for r in sorted(res.rows, key=lambda r: r["accuracy"]):
        if r["deviation"] > POSITION_TOLERANCE:
            break
        res.loosest_ok = r["accuracy"]
    return res


#: The results of the last :func:`main` (for the smoke test and interactive use).
LAST_RUN: List[ScenarioResult] = []


def montecarlo_throughput(quick=False):
    """Monte Carlo simulations per minute, serial and with 2 workers (markdown lines)."""
    from .montecarlo import run_montecarlo
    n = 4 if quick else 20
    dur = 2.0 if quick else 25.0
    L = ["## Monte Carlo throughput", "",
         f"`run_montecarlo` on {n} samples (seed 1, {dur:g} s each, the same samples in both "
         "columns; the full study is `analysis/montecarlo.md`):", "",
         "| loop | serial sims/min | 2 workers sims/min | speed-up |", "|---|---|---|---|"]
    for name in ("fig5_2_rotation_upside_down", "fig5_5_quaternion_upright"):
        sc = load_thesis_scenario(name)
        rate = {}
        for w in (1, 2):
            t0 = time.perf_counter()
            run_montecarlo(sc, n, seed=1, workers=w, duration=dur, progress=False)
            rate[w] = 60.0 * n / (time.perf_counter() - t0)
        L.append(f"| {name} | {rate[1]:.1f} | {rate[2]:.1f} | {rate[2] / rate[1]:.2f} |")
    L += ["", "The 2-worker column includes starting the worker processes (each builds its "
          "diagram once).", ""]
    return L


def main(out="analysis/benchmarks.md", quick=False) -> int:
    """Run the benchmark, print the tables and write the report to ``out``.

    ``quick``: 2 s runs, one repeat, only the scenario's accuracy, a looser reference
    (runge_kutta5 at 1e-10) without its self-check, short micro-benchmarks.
    """
    t_start = time.perf_counter()
    duration = 2.0 if quick else 20.0
    repeats = 1 if quick else 3
    accuracies = None if quick else ACCURACIES
    reference = ("runge_kutta5", 1e-10) if quick else REFERENCE
    reference_check = None if quick else REFERENCE_CHECK
    started = datetime.datetime.now().astimezone()
    load0 = _loadavg()
    py, drake, npv = _versions()
    L = ["# Speed benchmark of record", ""]
    L.append(f"Regenerated by `se3drake benchmark{' --quick' if quick else ''}` "
             "(`se3drake/benchmark.py`; `--out` names another file).")
    L.append("")
    L.append(f"* date: {started.isoformat(timespec='seconds')}")
    L.append(f"* machine: nproc {os.cpu_count()}, CPU {_cpu_model()}; Python {py}, "
             f"drake {drake}, numpy {npv}")
    how = ("1 run" if quick else "at least 3 runs (5 at the scenario's accuracy; up to 15 "
                                 "until each system has run 2 s)")
    L.append(f"* load average at start: {load0} (the machine may be shared: every timing is "
             f"the best of {how}, diagram and fused alternately; *cpu s per sim s* is the "
             "process CPU time)")
    L.append(f"* runs: {duration:g} s of simulated time from each scenario's initial condition; "
             "integrator and max_step as in the scenario file (runge_kutta3, 0.1 s); no "
             "loggers in the timed runs")
    L.append("")
    L.append("Columns: *wall s per sim s*, *real-time factor*, *steps*, *derivative evals*, "
             "*us per eval* (= wall / evals) are the diagram's (`se3drake.simulate.build`, "
             "Figure 4.1 as Drake LeafSystems).  *fused* is the same closed loop as one numpy "
             "function `f(t, s)` in one LeafSystem (`FusedLoop`, `FusedSystem`: the same pure "
             "functions, the same per-step attitude projection, the same integrator and "
             "accuracy); *ratio* = diagram wall / fused wall.  *max position deviation* = max "
             "over the diagram run's integrator steps of |x(t_k) - x_ref(t_k)|, x_ref the dense "
             f"output of a {reference[0]} run at accuracy {reference[1]:g}.  *final state diff* "
             "= max_i |s_diagram(T)_i - s_fused(T)_i| over the native state.")
    L.append("")
    print(TABLE_HEADER)
    print(TABLE_RULE)
    results = []
    for name in SCENARIOS:
        accs = accuracies or (load_thesis_scenario(name).simulation.accuracy,)
        results.append(run_scenario(name, duration, accs, repeats, reference, reference_check,
                                    main_repeats=None if quick else 5,
                                    min_total_s=0.0 if quick else 2.0))
    LAST_RUN[:] = results

    L.append("## Results per scenario")
    L.append("")
    for res in results:
        L.extend(_scenario_section(res))

    L.extend(_accuracy_section(results))

    print("micro-benchmarks, callback costs, profile ...", file=sys.stderr)
    pure = pure_callback_costs(quick)
    L.append("## Pure callbacks (micro-benchmark)")
    L.append("")
    L.append("us per call (best of repeats, `timeit`), at the state at t = 0.5 s of the "
             "Fig 5.2 (rotation) and Fig 5.6 (quaternion) runs:")
    L.append("")
    L.append("| function | us per call |")
    L.append("|---|---|")
    for k, v in pure.items():
        L.append(f"| {k} | {v:.1f} |")
    L.append("")

    L.append("Building blocks, us per call:")
    L.append("")
    L.append("| operation | us per call |")
    L.append("|---|---|")
    for k, v in numpy_op_costs(quick).items():
        L.append(f"| `{k}` | {v:.2f} |")
    for k, v in framework_callback_costs(quick).items():
        L.append(f"| {k} | {v:.2f} |")
    L.append("")

    costs = {}
    for name in ("fig5_2_rotation_upside_down", "fig5_6_quaternion_upside_down"):
        costs[name] = diagram_callback_costs(load_thesis_scenario(name), quick)
    L.append("## Cost of each callback inside the diagram")
    L.append("")
    L.append("Cumulative port evaluations after invalidating the caches, in pipeline order "
             "(`diagram_callback_costs`), at the state at t = 0.5 s; each row is the "
             "increment, so it includes the C++ -> Python dispatch, the port reads and writes "
             "and the wrapper's checks (the first row also three `Eval` calls from Python, "
             "about 1 us each).  us:")
    L.append("")
    L.append("| stage | " + " | ".join(costs) + " |")
    L.append("|---|" + "---|" * len(costs))
    names = [k for k, _ in next(iter(costs.values()))]
    for i, k in enumerate(names):
        L.append(f"| {k} | " + " | ".join(f"{c[i][1]:.1f}" for c in costs.values()) + " |")
    L.append("")

    prof_sc = load_thesis_scenario("fig5_2_rotation_upside_down")
    tot, evals, top = profile_run(prof_sc, duration)
    L.append(f"## Profile (cProfile over a {duration:g} s diagram run of Fig 5.2)")
    L.append("")
    L.append(f"{evals} derivative evaluations in {tot:.2f} s under the profiler "
             f"({1e6 * tot / max(evals, 1):.0f} us per evaluation, inflated by the profiler). "
             "Top functions by tottime:")
    L.append("")
    L.append("| tottime s | cumtime s | calls | calls per eval | function |")
    L.append("|---|---|---|---|---|")
    for tt, ct, nc, fn in top:
        L.append(f"| {tt:.3f} | {ct:.3f} | {nc} | {nc / max(evals, 1):.1f} | `{fn}` |")
    L.append("")

    L.extend(montecarlo_throughput(quick))
    L.extend(["## Path following (Chapter 3): cost of the exact Lie derivatives", "",
              path_following_cost(quick)["markdown"], ""])
    L.extend(coaxial_integrators(quick))
    L.extend(_before_after(results, duration))
    L.extend(_findings(results, pure, costs))
    L.append(f"Benchmark wall time {time.perf_counter() - t_start:.0f} s; load average at "
             f"end: {_loadavg()}.")
    text = "\n".join(L) + "\n"
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"se3drake benchmark: wrote {out}", file=sys.stderr)
    return 0


def _scenario_section(res: ScenarioResult):
    L = [f"### {res.name}", "", TABLE_HEADER, TABLE_RULE]
    for r in res.rows:
        L.append(_table_row(res.name, r, r["accuracy"] == res.scenario_accuracy))
    L.append("")
    row = res.row(res.scenario_accuracy)
    if row is not None:
        d, f = row["diagram"], row["fused"]
        ratio = d.wall_s / f.wall_s
        L.append(f"At the scenario's accuracy {res.scenario_accuracy:g}: the diagram runs "
                 f"{d.realtime_factor:.0f}x real time ({d.us_per_eval:.0f} us per evaluation), "
                 f"the fused loop {f.realtime_factor:.0f}x ({f.us_per_eval:.0f} us); ratio "
                 f"{ratio:.2f} (target <= {TARGET_RATIO:g}: "
                 f"{'met' if ratio <= TARGET_RATIO else 'NOT met'}); real-time target "
                 f"{TARGET_REALTIME:.0f}x: "
                 f"{'met' if d.realtime_factor >= TARGET_REALTIME else 'NOT met'}.  The two "
                 f"final states differ by {row['final_diff']:.2g} (same steps and evaluations: "
                 f"{'yes' if (d.steps, d.evals) == (f.steps, f.evals) else 'no'}).  Position "
                 f"deviation from the reference {row['deviation']:.2g} m: the "
                 f"{POSITION_TOLERANCE:g} m requirement is "
                 f"{'met' if row['deviation'] <= POSITION_TOLERANCE else 'NOT met'}.")
    if res.loosest_ok is not None:
        r = res.row(res.loosest_ok)
        L.append(f"Loosest accuracy of the sweep from which every tighter setting keeps the "
                 f"position within {POSITION_TOLERANCE:g} m of the reference: "
                 f"**{res.loosest_ok:g}** (deviation {r['deviation']:.2g} m; there the diagram "
                 f"runs {r['diagram'].realtime_factor:.0f}x real time, "
                 f"{r['diagram'].wall_per_sim_s:.4f} wall s per sim s).")
    else:
        L.append(f"No accuracy of the sweep keeps the position within "
                 f"{POSITION_TOLERANCE:g} m of the reference.")
    chk = ("" if res.reference_self_check is None else
           f"; its own error (max position difference from a {REFERENCE_CHECK[0]} run at "
           f"{REFERENCE_CHECK[1]:g}, 2001 common times of the dense outputs): "
           f"{res.reference_self_check:.2g} m")
    L.append(f"Reference ({res.reference[0]} at {res.reference[1]:g}): "
             f"{res.reference_steps} steps{chk}.")
    L.append("")
    return L


def _accuracy_section(results):
    accs = sorted({r["accuracy"] for res in results for r in res.rows}, reverse=True)
    L = ["## Accuracy study", ""]
    L.append(f"Max position deviation (m) of the diagram's run from the reference over the "
             f"whole run, by integrator accuracy (requirement {POSITION_TOLERANCE:g} m):")
    L.append("")
    L.append("| scenario | " + " | ".join(f"{a:g}" for a in accs)
             + f" | loosest meeting {POSITION_TOLERANCE:g} m | scenario's setting meets it |")
    L.append("|---|" + "---|" * (len(accs) + 2))
    for res in results:
        devs = " | ".join(_g(res.row(a)["deviation"], 2) if res.row(a) else "" for a in accs)
        row = res.row(res.scenario_accuracy)
        meets = ("n/a" if row is None else
                 ("yes" if row["deviation"] <= POSITION_TOLERANCE else "no"))
        L.append(f"| {res.name} | {devs} | {_g(res.loosest_ok)} | {meets} |")
    L.append("")
    return L


#: 'Before' numbers: the diagram and the fused loop of commit 5e39365 (the code before
#: the optimisations listed in OPTIMISATIONS), measured with :func:`timed_pair` (20 s,
#: scenario accuracy, best of 3 sessions x 3 alternating runs) on a copy of that commit
#: (2026-12-12 21:32 UTC, the machine of the committed analysis/benchmarks.md).
BEFORE: Dict[str, Dict[str, float]] = {
    "fig5_1_rotation_upright": dict(
        diagram_wall_s=0.9365, diagram_evals=2256, diagram_us_per_eval=415.1,
        fused_wall_s=0.8355, fused_us_per_eval=370.3),
    "fig5_2_rotation_upside_down": dict(
        diagram_wall_s=1.1501, diagram_evals=2754, diagram_us_per_eval=417.6,
        fused_wall_s=1.0032, fused_us_per_eval=364.3),
    "fig5_5_quaternion_upright": dict(
        diagram_wall_s=0.4109, diagram_evals=942, diagram_us_per_eval=436.2,
        fused_wall_s=0.3704, fused_us_per_eval=393.2),
    "fig5_6_quaternion_upside_down": dict(
        diagram_wall_s=0.524, diagram_evals=1206, diagram_us_per_eval=434.5,
        fused_wall_s=0.4736, fused_us_per_eval=392.7),
}
BEFORE_NOTE = ("'Before' is commit 5e39365 (before the changes below), measured with "
               "`timed_pair` on a copy of that commit (20 s, scenario accuracy, best of 3 x 3 "
               "alternating runs) on this machine, 2026-12-12 21:32 UTC; 'after' is "
               "this run.  Since 5e39365 the plant also changed (its attitude output ports "
               "apply `attitude_on_manifold`, one Newton step of the projection, and the "
               "number of evaluations changed slightly): 'after' includes that extra work.")


def _before_after(results, duration):
    L = ["## Before / after the optimisations", ""]
    if not BEFORE:
        L += ["(no 'before' numbers recorded)", ""]
        return L
    L.append(BEFORE_NOTE)
    L.append("")
    L.append("Changes measured:")
    L.append("")
    L.extend(f"* {o}" for o in OPTIMISATIONS)
    L.append("")
    if duration != 20.0:
        L += [f"(This run is {duration:g} s: the before/after table needs the 20 s runs.)", ""]
        return L
    L.append("| scenario | diagram us/eval before | after | fused us/eval before | after | "
             "evals before | after | diagram wall s per sim s before | after | real-time "
             "factor before | after | speed-up | ratio diagram/fused before | after |")
    L.append("|---|" + "---|" * 13)
    for res in results:
        b = BEFORE.get(res.name)
        row = res.row(res.scenario_accuracy)
        if row is None or not b:
            continue
        d, f = row["diagram"], row["fused"]
        bw = b["diagram_wall_s"] / 20.0
        L.append(f"| {res.name} | {b['diagram_us_per_eval']:.0f} | {d.us_per_eval:.0f} | "
                 f"{b['fused_us_per_eval']:.0f} | {f.us_per_eval:.0f} | "
                 f"{b['diagram_evals']} | {d.evals} | {bw:.4f} | "
                 f"{d.wall_per_sim_s:.4f} | {1 / bw:.0f} | {d.realtime_factor:.0f} | "
                 f"{bw / d.wall_per_sim_s:.1f}x | "
                 f"{b['diagram_wall_s'] / b['fused_wall_s']:.2f} | {d.wall_s / f.wall_s:.2f} |")
    L.append("")
    return L


def _findings(results, pure, costs):
    """What limits the speed: numbers from this run, then the analysis (FINDINGS)."""
    L = ["## What limits the speed", ""]
    for res in results:
        row = res.row(res.scenario_accuracy)
        if row is None:
            continue
        d, f = row["diagram"], row["fused"]
        L.append(f"* {res.name}: the fused loop alone costs {f.us_per_eval:.0f} of the "
                 f"diagram's {d.us_per_eval:.0f} us per evaluation "
                 f"({100 * f.us_per_eval / d.us_per_eval:.0f}%); 100x real time at this "
                 f"accuracy needs <= {1e6 * d.duration / (TARGET_REALTIME * d.evals):.0f} us "
                 "per evaluation.")
    L.append("")
    L.extend(FINDINGS)
    L.append("")
    return L


#: The analysis written from the profiles and the tables (kept with the code).
FINDINGS: List[str] = [
    "What one derivative evaluation costs, from the tables above:",
    "",
    "1. **numpy's per-call overhead on 3-vectors dominates.**  A ufunc, `@` or `np.array` on "
    "a 3-vector costs 0.3-1 us whatever its size (the building-blocks table), so the "
    "130-150 us of the fused loop are a few hundred such calls: the thrust jet (5.1) with "
    "its two time derivatives, the jets of b3, b1, b2 (or of Q) and the feed-forward of "
    "(4.6).  That is 75-80% of the diagram's cost (*fused us per eval*).  No work is "
    "repeated any more; going faster means writing the laws component by component in "
    "Python floats (about 40 ns an operation, but float-only, which the AutoDiffXd / "
    "Expression conversions used by `Linearize` rule out, and much harder to read against "
    "the thesis) or in C++.",
    "2. **The framework's cost per Python callback** is about 2 us for the C++ -> Python "
    "dispatch plus about 1 us per port read or write (the building-blocks table).  The "
    "diagram runs five Python callbacks per evaluation (the plant's `rotational_state`, "
    "`tx_jet`, `attitude_reference`, `control`, the plant's derivatives; six in the "
    "quaternion loop, whose tracker reads the plant's `quaternion_state` too) plus the "
    "extractor's singularity check (about 6 us): about 35-45 us in all, the ratio "
    "diagram/fused of about 1.2-1.35, within the 1.5 target.",
    "3. **The number of evaluations.**  At accuracy 1e-4 the upside-down rotation-matrix "
    "case takes about 2600 evaluations for 20 s (the flip under K_R = 200 is fast), so 100x "
    "real time would need about 75 us per evaluation, below what the fused numpy loop "
    "itself costs; the quaternion cases need about 1000-1200 evaluations and reach roughly "
    "100x.  The accuracy study gives the loosest accuracy that still keeps the position "
    "within 1e-4 m of the reference.",
    "",
    "Checked while writing this module and not kept: `BasicVector.value()` is no cheaper "
    "than `CopyToVector()` (0.87 vs 0.81 us, and a read-only view); `port.HasValue` costs 0.3 us (negligible); a "
    "Demultiplexer for the attitude signals would bypass the plant's `rotational_state` / "
    "`quaternion_state` ports, which apply one Newton step of the projection "
    "(`attitude_on_manifold`) and so differ from the raw state by the one-step error: only "
    "`translational_state` (a plain slice of the state) comes from the Demultiplexer.  "
    "The per-step attitude projection (`project_to_so3`, an SVD, about 16 us per step) is "
    "under 5% of a run.",
]

#: The optimisations measured by this benchmark (the before/after table).
OPTIMISATIONS: List[str] = [
    "`geometry.cross`: the cross product of two 3-vectors written out (the same products "
    "and differences as `np.cross`, hence the same floats); `np.cross` costs about 16 us a "
    "call through its general-shape code, and one evaluation made 13 of them (jets.cross, "
    "the tracker (4.6), the stabilizer, the quaternion product, Euler's equation): more "
    "than half of the time before.",
    "`ModifiedTrace.torque`: sum_i a_i (R^T e_i) x e_i written as S^-1(A R - R^T A) "
    "(and the printed form as S^-1(R A - A R^T)), the same floats.",
    "`RotationExtraction.reference`: R_d and its derivatives built with `np.array(...).T` "
    "instead of `np.column_stack` (2.5 us a call).",
    "`QuaternionExtraction.reference`: the jet of Q = P * Y with the constant yaw "
    "quaternion Y is P's jet times Y (four quaternion products by zero dropped).",
    "`quat_multiply`, `quat_conjugate`, `quat_to_rotation`, `vehicle_derivatives`: no "
    "`np.concatenate` of a scalar and a vector, no `np.eye(3)` per call.",
    "`NestedSaturation.thrust_jet`: tanh(b0/M1) computed once.",
    "`RotationExtraction.singularity`, `QuaternionExtraction.singularity` (the extractor's "
    "run-time check): `np.sqrt(T @ T)` instead of `np.linalg.norm`.",
    "`build_position_loop`: `translational_state` from a C++ Demultiplexer on the plant's "
    "`state` port (one Python callback fewer per evaluation; the plant keeps its port).",
]


def path_following_cost(quick=False) -> dict:
    """Cost of one evaluation of the path-following law of Chapter 3 (us) and of its
    one-time construction (ms), for the circle of Table 3.1 and an ellipse.

    At the initial state of Section 3.3 (off Gamma*) it times, best-of-N round-robin
    (:func:`_best_us_interleaved`): ``PathFollowingLaw.control`` (checks, Lie
    derivatives, D^-1), ``PathFollowingLaw.evaluate`` (the outputs and their Lie
    derivatives xi, b, D alone), ``control`` on AutoDiffXd with 14 derivatives (the
    Jacobian that Linearize uses) and the ``control`` output of the controller
    converted with ``ToAutoDiffXd()`` (the same plus the framework); and the
    construction of the PathSpec (symbolic trace, code generation, projection of the
    sample points of C), of the PathFollowingLaw, and the ``ToAutoDiffXd()`` copy.
    Returns ``{"circle": {...}, "ellipse": {...}, "markdown": str}``.
    """
    from pydrake.autodiffutils import InitializeAutoDiff
    from .path_following import PathFollowingController, PathFollowingLaw
    from .paths import ellipse, horizontal_circle
    mt, reps = (0.01, 3) if quick else (0.05, 9)
    builds = 1 if quick else 3
    J = np.diag([1.2416] * 3)
    cases = (("circle", "Table 3.1 circle r = 10 m, alpha = 3 m/s, yaw 0",
              lambda: horizontal_circle(radius=10.0, height=20.0, speed=3.0, yaw=0.0),
              [0.0, 10.0, 20.0]),
             ("ellipse", "ellipse a = 12 m, b = 8 m, alpha = 2 m/s, yaw 0.3 rad",
              lambda: ellipse(a=12.0, b=8.0, height=20.0, speed=2.0, yaw=0.3),
              [0.0, 8.0, 20.0]))
    out = {}
    for key, label, make, x0 in cases:
        t_path = t_law = t_conv = float("inf")
        for _ in range(builds):
            t0 = time.perf_counter()
            path = make()
            t1 = time.perf_counter()
            law = PathFollowingLaw(path, mass=2.0, inertia=J, gravity=9.81)
            t2 = time.perf_counter()
            ad_sys = PathFollowingController(law).ToAutoDiffXd()
            t3 = time.perf_counter()
            t_path, t_law, t_conv = min(t_path, t1 - t0), min(t_law, t2 - t1), min(t_conv, t3 - t2)
        chi = np.concatenate([x0, [-1.0, 0.0, 0.0], [np.pi / 8, np.pi / 8, np.pi / 2],
                              [0.0, 0.0, 0.0], [2.0 * 9.81, 0.0]])
        chi_ad = InitializeAutoDiff(chi).reshape(-1)
        ctx = ad_sys.CreateDefaultContext()
        ad_sys.get_input_port().FixValue(ctx, chi_ad[0:12])
        port = ad_sys.GetOutputPort("control")

        def ad_system_eval():
            ctx.SetContinuousState(chi_ad[12:14])     # invalidates the cached control
            return port.Eval(ctx)
        fns = [lambda: law.control(chi), lambda: law.evaluate(chi),
               lambda: law.control(chi_ad), ad_system_eval]
        us = _best_us_interleaved(fns, mt, reps)
        out[key] = dict(label=label, control_us=us[0], evaluate_us=us[1],
                        autodiff_control_us=us[2], autodiff_system_us=us[3],
                        construct_path_ms=1e3 * t_path, construct_law_ms=1e3 * t_law,
                        to_autodiff_ms=1e3 * t_conv)
    L = [f"Path following (Chapter 3): cost of one evaluation at the initial state of "
         f"Section 3.3 (best of {reps} round-robin repeats, load average {_loadavg()}; "
         "the machine may be shared, so timings are noisy).", "",
         "| path | `control` (us) | `evaluate`: xi, b, D (us) | `control` on AutoDiffXd, "
         "14 derivatives (us) | AutoDiffXd controller `control` port (us) | build PathSpec "
         "(ms) | build PathFollowingLaw (ms) | `ToAutoDiffXd()` (ms) |",
         "|---|---|---|---|---|---|---|---|"]
    for key in ("circle", "ellipse"):
        r = out[key]
        L.append(f"| {r['label']} | {r['control_us']:.0f} | {r['evaluate_us']:.0f} | "
                 f"{r['autodiff_control_us']:.0f} | {r['autodiff_system_us']:.0f} | "
                 f"{r['construct_path_ms']:.1f} | {r['construct_law_ms']:.1f} | "
                 f"{r['to_autodiff_ms']:.1f} |")
    L += ["", "`control` - `evaluate` is the singularity checks, cond(D) and the 4x4 solve; "
          "the Lie derivatives are the Taylor-mode evaluation of the outputs along the "
          "position jet (exact).  The controller computes ubar once per context (a cache "
          "entry shared by its `control` output and its time derivatives).", ""]
    out["markdown"] = "\n".join(L)
    return out


def coaxial_integrators(quick=False):
    """Markdown: wall time per simulated second of the Chapter 6 loop (stiff rotor speed
    loop, sample-and-hold events every 0.03 s) with runge_kutta3 and radau3."""
    from .scenario import load_scenario
    from .simulate import run
    T = 1.0 if quick else 5.0
    rows = []
    for integ in ("runge_kutta3", "radau3"):
        sc = load_scenario(scenario_file("fig6_3_coaxial_hil"))
        sc.simulation.integrator = integ
        res = run(sc, duration=T, progress=False)
        rows.append((integ, res.wall_time_s, res.steps, res.x[-1].copy()))
    L = ["## Chapter 6 loop: explicit against implicit integration", "",
         f"`diagrams/thesis/fig6_3_coaxial_hil.yaml`, first {T:g} s, accuracy 1e-4 (the "
         "file's). The rotor speed loop is stiff (pole near -4250 1/s).", "",
         "| integrator | wall (s) | steps | wall per simulated s | ratio to runge_kutta3 |",
         "|---|---|---|---|---|"]
    base = rows[0][1]
    for integ, wall, steps, _ in rows:
        L.append(f"| {integ} | {wall:.2f} | {steps} | {wall / T:.2f} | {wall / base:.2f} |")
    dx = float(np.linalg.norm(rows[0][3] - rows[1][3]))
    L += ["", f"Position difference between the two at t = {T:g} s: {dx:.2e} m.", ""]
    return L
