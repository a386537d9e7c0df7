"""Where one derivative evaluation's time goes: micro-benchmarks of the speed benchmark.

Part of ``se3drake benchmark`` (:mod:`se3drake.studies.benchmark`; the report is
:mod:`se3drake.reports.benchmark_report`): the pure callbacks that the LeafSystems call and the
numpy building blocks, the framework's cost of one Python callback, the cost of each
stage inside the diagram (cumulative port evaluations), a cProfile of a diagram run, and
the cost of the path-following law of Chapter 3.  Every timing is the best of a few
round-robin repeats (:func:`_best_us_interleaved`): the machine may be shared.
"""

from __future__ import annotations

import cProfile
import io
import pstats
import time
import timeit
from typing import Dict, List

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem

from se3drake.blocks.control.attitude_tracker import control as tracker_control
from se3drake.blocks.control.systems import translational_jet
from se3drake.blocks.path_following.controller import PathFollowingController
from se3drake.blocks.path_following.law import PathFollowingLaw
from se3drake.blocks.path_following.paths import ellipse, horizontal_circle
from se3drake.blocks.vehicle.vehicle_plant import (
    attitude_on_manifold,
    attitude_to_rotation,
    vehicle_derivatives,
)
from se3drake.core import geometry
from se3drake.run.simulate import build, configure_simulator
from se3drake.studies.benchmark import FusedLoop, _diagram_setup, _fused_setup, load_thesis_scenario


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
# Path following (Chapter 3)
# --------------------------------------------------------------------------
def path_following_timings(quick=False) -> dict:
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
    Returns ``{"circle": {...}, "ellipse": {...}, "repeats": N}`` (the markdown:
    :func:`se3drake.reports.benchmark_report.path_following_cost`).
    """
    from pydrake.autodiffutils import InitializeAutoDiff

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
    out["repeats"] = reps
    return out
