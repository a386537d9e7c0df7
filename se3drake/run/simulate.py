"""Build a scenario's diagram, run it, and summarise the run.

``run(scenario)`` returns a :class:`RunResult` with the logged trajectory in
rotation-matrix form whatever the plant's representation; ``summarize`` gives
the numbers of ``summary.json``; ``write_outputs`` writes the CLI's files.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any, Dict, Optional

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from se3drake.blocks.estimation.complementary_filter import ComplementaryFilter
from se3drake.blocks.reference.trajectory import ReferenceTrajectory
from se3drake.blocks.vehicle.actuator import hover_control
from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant
from se3drake.core.geometry import euler_to_rotation
from se3drake.core.limits import check_duration
from se3drake.core.parameters import without_runtime_values
from se3drake.loops.position_loop import build_position_loop, position_loop_parameters
from se3drake.run.compiled import compile_loop
from se3drake.run.compiled_params import parameter_names
from se3drake.run.compiled_build import CompileError
from se3drake.run.batch import SIMULATE_STEPPERS, check_stepper
from se3drake.run.compiled_run import fallback_notice, keep, stepper_for
from se3drake.run.stiff_run import run_if_opted_in
from se3drake.run.watch import RunWatch, advance, conclude
from se3drake.scenarios.common import Simulation
from se3drake.scenarios.tracking import (InitialCondition, Scenario, dump_scenario,
                                         target_function, validate)
from se3drake.scenarios.validation import BACKENDS


def make_plant(scenario: Scenario):
    v = scenario.vehicle
    return VehiclePlant(mass=v.mass, inertia=np.asarray(v.inertia), gravity=v.gravity,
                        representation=v.representation)


def build(scenario: Scenario, log=True, builder=None, cut_sample_and_hold=False):
    """The PositionLoop of a scenario (validated); with ``builder``, its blocks are
    added to that DiagramBuilder and ``PositionLoop.diagram`` is None; with
    ``cut_sample_and_hold``, the loop opened at its sample-and-hold (the delay margin's
    open loop: :func:`~se3drake.loops.position_loop.build_position_loop`).  Every
    scenario key that shapes the loop is passed here, once, for every verb."""
    validate(scenario)
    plant = make_plant(scenario)
    extra = _loop_options(scenario)
    if scenario.reference is not None:
        extra.update(reference=ReferenceTrajectory(scenario.reference))
    return build_position_loop(plant, scenario.translational, scenario.extraction,
                               scenario.tracker, target_position=scenario.target_position,
                               log=log, log_period=scenario.simulation.log_period,
                               builder=builder, cut_sample_and_hold=cut_sample_and_hold,
                               **extra)


def _loop_options(scenario: Scenario) -> Dict[str, Any]:
    """The keyword arguments of ``build_position_loop`` a scenario gives (but the
    reference system, which :func:`build` makes)."""
    extra = {}
    if scenario.estimator is not None:
        extra.update(estimator=scenario.estimator, sensors=scenario.sensors)
    if scenario.disturbance is not None:
        extra.update(disturbance=scenario.disturbance)
    if getattr(scenario, "actuator", None) is not None:
        extra.update(actuator=scenario.actuator)
    if scenario.sample_and_hold is not None:
        extra.update(sample_and_hold=scenario.sample_and_hold)
    for key in ("wind", "drag", "controller_model", "com_offset"):
        if getattr(scenario, key) is not None:
            extra[key] = getattr(scenario, key)
    return extra


def parameter_values(scenario: Scenario) -> Dict[str, np.ndarray]:
    """The run-time parameters of :func:`build`'s loop for ``scenario``, without
    building it (no LeafSystem: :func:`~se3drake.loops.position_loop.position_loop_parameters`):
    ``{"block.name": float array}``, the values its blocks hold, bit for bit (not
    validated here: :func:`build` validates)."""
    return position_loop_parameters(scenario.vehicle, scenario.translational,
                                    scenario.extraction, scenario.tracker,
                                    target_position=scenario.target_position,
                                    **_loop_options(scenario))


def set_loop_parameters(loop, scenario: Scenario, covered: Optional[bool] = None) -> bool:
    """Give a compiled loop ``scenario``'s run-time parameters: computed as its blocks'
    constructors compute them, no block built (:func:`parameter_values`; building
    Python LeafSystems costs milliseconds and leaks memory), when that gives every
    parameter of the loop, else read from the scenario's float loop, built.  Returns
    whether it was covered (pass it back as ``covered`` to skip the check).

    Raises:
        ParameterError: ``scenario`` is another structure than the loop's."""
    values = parameter_values(scenario)
    if covered is None:
        covered = set(parameter_names(loop.plan)) <= values.keys()
    if covered:
        loop.set_parameter_values(values)
    else:
        loop.set_parameters(build(scenario, log="state").diagram)
    return covered


def scenario_key(scenario: Scenario, log=True) -> str:
    """What determines the structure of a scenario's generated code: its YAML without
    the name, the description, the initial condition, the run settings and the values
    of the run-time parameters (the fields each dataclass lists in ``RUNTIME_FIELDS``,
    written as zeros: mass, inertia, gravity, the target, the stages' gains, the wind's
    velocity, the rotor drag, the gyro bias; :mod:`se3drake.core.parameters`).  Two
    scenarios that differ only in those share one trace and one library
    (:func:`se3drake.run.compiled.compile_loop` adds the blocks' parameter layout to
    the key: which entries are 0 or 1 is structure).  ``log`` is not part of it: the
    loggers are no part of the structure, and one trace of every compiled output serves
    ``log=True``, ``"state"`` and ``False`` and every ``expose`` list."""
    s = without_runtime_values(scenario)
    s.name, s.description = "", ""
    s.initial, s.simulation = InitialCondition(), Simulation()
    return dump_scenario(s)


def compiled_loop(scenario: Scenario, log=True, expose=()):
    """The scenario's loop with its continuous part compiled
    (:func:`se3drake.run.compiled.compile_loop`; traced once, then cached on disk)."""
    validate(scenario)
    return compile_loop(lambda b: build(scenario, log=log, builder=b),
                        key=scenario_key(scenario, log), expose=expose)


def check_backend(backend):
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    return backend


class LoopRunner:
    """A scenario's diagram ready to simulate, with either backend: ``diagram``,
    ``loggers``, ``plant`` (a float VehiclePlant with the scenario's parameters),
    :meth:`initialize` (initial state into a root context) and :meth:`plant_state`.
    ``loop`` is the PositionLoop (diagram backend) or the CompiledLoop."""

    def __init__(self, scenario: Scenario, backend=None, log=True, expose=()):
        self.scenario = scenario
        self.backend = check_backend(backend or scenario.simulation.backend)
        if self.backend == "compiled":
            try:
                cl = compiled_loop(scenario, log=log, expose=expose)
            except CompileError as e:
                # A block the generator cannot translate: the diagram runs the same loop.
                sys.stderr.write(f"se3drake: {e}; running the diagram backend instead\n")
                self.backend = "diagram"
        if self.backend == "compiled":
            self.loop, self.diagram, self.loggers = cl, cl.diagram, cl.loggers
            self.plant = cl.reference.plant
        else:
            loop = build(scenario, log=log)
            self.loop, self.diagram, self.loggers = loop, loop.diagram, loop.loggers
            self.plant = loop.plant

    def initialize(self, root_context, scenario: Optional[Scenario] = None):
        """Seed the noise sources and set the initial state of ``scenario`` (default:
        this runner's) in a context of :attr:`diagram`."""
        sc = self.scenario if scenario is None else scenario
        if self.backend == "diagram":
            initialize_context(sc, self.loop, root_context)
            return
        cl = self.loop
        rctx = getattr(self, "_reference_context", None)
        if rctx is None:      # a context of the plain loop, set up by its own helpers
            rctx = self._reference_context = cl.reference_diagram.CreateDefaultContext()
        initialize_context(sc, cl.reference, rctx)
        cl.handle.seed_random_sources(root_context)
        cl.set_state_from(rctx, root_context)

    def plant_state(self, root_context):
        if self.backend == "diagram":
            return self.plant.GetMyContextFromRoot(root_context) \
                .get_continuous_state_vector().CopyToVector()
        return self.loop.state_of("plant", root_context)

    def output_port(self, block, port):
        """A block's output port in :attr:`diagram` (compiled: the compiled block's
        port ``block.port``, which must have been exposed)."""
        if self.backend == "diagram":
            return getattr(self.loop, block).GetOutputPort(port)
        return self.loop.output_port(block, port)


def initialize_context(scenario: Scenario, loop, root_context):
    """Seed the noise sources, set the plant's initial state and the filter's
    (R_hat(0) = R(0) R_rho, b_hat(0)); returns the plant's context."""
    loop.seed_random_sources(root_context)
    pctx = loop.plant.GetMyContextFromRoot(root_context)
    pctx.SetContinuousState(initial_state(scenario, loop.plant))
    if loop.actuator is not None and loop.actuator.n_state:
        loop.actuator.set_actuator_state(loop.actuator.GetMyContextFromRoot(root_context),
                                         initial_actuator_state(scenario))
    if isinstance(scenario.estimator, ComplementaryFilter):
        R_hat, b_hat = scenario.estimator.initial_estimate(
            np.asarray(scenario.initial.attitude, dtype=float))
        est = loop.estimator
        est.set_estimate(est.GetMyContextFromRoot(root_context), R_hat, b_hat)
    return pctx


def initial_state(scenario: Scenario, plant):
    """Native initial state of the plant (checked)."""
    ic = scenario.initial
    att = ic.quaternion if (ic.quaternion is not None
                            and plant.representation == "quaternion") else ic.attitude
    return plant.make_state(ic.position, ic.velocity, att, ic.angular_velocity)


def initial_actuator_state(scenario: Scenario):
    """The actuator's initial state: ``initial.actuator_state`` or its hover equilibrium."""
    a0 = scenario.initial.actuator_state
    if a0 is not None:
        return np.asarray(a0, dtype=float)
    v = scenario.vehicle
    return np.asarray(scenario.actuator.equilibrium_state(hover_control(v.mass, v.gravity)),
                      dtype=float)


def configure_simulator(simulator, sim_settings):
    ResetIntegratorFromFlags(simulator, sim_settings.integrator, sim_settings.max_step)
    integ = simulator.get_mutable_integrator()
    try:
        integ.set_target_accuracy(sim_settings.accuracy)
    except RuntimeError:  # fixed-step schemes have no error control
        pass
    return simulator


@dataclass
class RunResult:
    """A finished run.

    Attributes:
        scenario: the scenario run.
        t: sample times (N,).
        state: native plant states (N, n).
        x, v: position and velocity (N, 3).
        R: attitude (N, 3, 3); a run may give it as ``None`` with ``rotations`` a
            function of no argument, and then it is computed on first read
            (:func:`_collect`: the run itself does not pay for it).
        Omega: body angular velocity (N, 3).
        u: control (N, 4) = (u1, tau1, tau2, tau3).
        wall_time_s: wall-clock time of the integration.
        steps: integrator steps taken.
    """
    scenario: Scenario
    t: np.ndarray
    state: np.ndarray
    x: np.ndarray
    v: np.ndarray
    R: np.ndarray
    Omega: np.ndarray
    u: np.ndarray
    wall_time_s: float
    steps: int
    loop: Any = None
    extra: Dict[str, Any] = field(default_factory=dict)
    #: ``compiled`` or ``diagram``: how the loop was run.
    backend: str = "diagram"
    #: ``completed``, ``stopped``, ``diverged`` or ``interrupted`` (see :func:`run`).
    status: str = "completed"
    status_reason: Optional[str] = None
    #: the run was stopped by its wall-clock or step budget.
    budget: bool = False
    #: the simulated time asked for (s).
    requested_duration: Optional[float] = None
    #: when the position error first passed the divergence bound (s), or None.
    diverged_at: Optional[float] = None
    #: ``compiled`` (the compiled integrator, :mod:`se3drake.run.compiled_run`) or
    #: ``drake`` (Drake's Simulator): what stepped the loop.
    stepper: str = "drake"
    #: R's maker when R is given as None (the class doc).
    rotations: Optional[Any] = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        if self.R is None and callable(self.rotations):
            del self.R                   # read through __getattr__, once

    def __getattr__(self, name):
        # Only called for a missing attribute: R given lazily (see the class doc).
        make = self.__dict__.get("rotations")
        if name == "R" and make is not None:
            self.R = make()
            self.rotations = None
            return self.R
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")


def run(scenario: Scenario, duration: Optional[float] = None, progress: Optional[bool] = None,
        stream=None, backend: Optional[str] = None, partial: bool = False,
        max_wall_time: Optional[float] = None, stepper: Optional[str] = None) -> RunResult:
    """Simulate a scenario.

    Args:
        duration: overrides ``scenario.simulation.duration``.
        progress: show progress (default: when the run takes more than ~2 s).
        backend: ``compiled`` or ``diagram``; overrides ``scenario.simulation.backend``.
        partial: a run that ends early (a singular configuration, divergence, a budget,
            Ctrl-C) returns what it logged with ``status`` ``stopped``, ``diverged`` or
            ``interrupted`` and the reason, instead of raising.
        max_wall_time: overrides ``scenario.simulation.max_wall_time`` (s).
        stepper: ``compiled`` (the default: the compiled integrator, no Python per step,
            :mod:`se3drake.run.compiled_run`; the same steps, states and logs as Drake's
            Simulator), ``drake`` (Drake's Simulator) or ``stiff`` (RADAU5 in C,
            :mod:`se3drake.run.stiff`, for the stiff Chapter 6 loops: not Drake's radau3
            step for step; a loop it does not take runs on Drake's Simulator with a
            one-line notice).  A loop the compiled integrator
            does not run (another integrator, noise sources or holds feeding the loop,
            the diagram backend, no C compiler) runs on Drake's Simulator: silently by
            default, with a one-line notice on stderr when ``stepper="compiled"`` was
            given.
    Raises:
        SingularConfigurationError: (without ``partial``) a stage met a singular
            configuration, the state stopped being finite, or the run diverged or ran
            out of budget (the message gives the time and the state).
    """
    sim = scenario.simulation
    T = float(sim.duration if duration is None else duration)
    check_duration(T, "duration")
    runner = None
    if check_stepper(stepper, SIMULATE_STEPPERS) == "compiled":
        resolved = check_backend(backend or sim.backend)
        compiled, why, runner = stepper_for(
            scenario, resolved, lambda expose: LoopRunner(scenario, resolved, expose=expose))
        if compiled is not None:
            try:
                return _run_compiled(scenario, compiled, T, progress, stream, partial,
                                     max_wall_time)
            finally:
                keep(scenario, resolved, compiled)
        if stepper == "compiled":
            sys.stderr.write(fallback_notice(why))
    runner = runner or LoopRunner(scenario, backend)
    # --stepper stiff (or SE3DRAKE_STIFF=1): the stiff compiled integrator, where it runs
    stiff = run_if_opted_in(scenario, runner, T, result_type=RunResult, partial=partial,
                            max_wall_time=max_wall_time, asked=stepper == "stiff")
    if stiff is not None:
        return stiff
    loop = runner.loop
    simulator = Simulator(runner.diagram)
    configure_simulator(simulator, sim)
    ctx = simulator.get_mutable_context()
    runner.initialize(ctx)
    watch = _watch(scenario, T, lambda c: runner.plant_state(c)[0:3], target_function(scenario),
                   progress, stream, max_wall_time)
    failure = advance(simulator, T, watch, runner.plant_state, chunks=100)
    status, reason, budget = conclude(failure, watch, partial)
    wall = watch.wall
    logs = {name: (lg.FindLog(ctx).sample_times(), lg.FindLog(ctx).data().T)
            for name, lg in runner.loggers.items()}
    res = _collect(scenario, runner, logs, simulator.get_integrator().get_num_steps_taken(),
                   loop, wall)
    res.requested_duration = T
    res.diverged_at = watch.diverged_at
    res.status, res.status_reason, res.budget = status, reason, budget
    return res


def _watch(scenario, T, position, target, progress, stream, max_wall_time):
    sim = scenario.simulation
    return RunWatch(T, position=position, target=target,
                    x0=scenario.initial.position, divergence_factor=sim.divergence_factor,
                    stop_on_divergence=sim.stop_on_divergence,
                    max_wall_time=sim.max_wall_time if max_wall_time is None else max_wall_time,
                    max_steps=sim.max_steps, progress=progress, stream=stream,
                    max_log_memory=sim.max_log_memory)


def _run_compiled(scenario, compiled, T, progress, stream, partial, max_wall_time):
    """:func:`run` on the compiled integrator (``compiled``: a
    :class:`~se3drake.run.compiled_run.CompiledStepper`)."""
    x0 = compiled.initial_state(scenario)
    # a constant target is checked in C as such; a moving one through the loop's output
    target = (np.asarray(scenario.target_position, dtype=float) if scenario.reference is None
              else target_function(scenario))
    watch = _watch(scenario, T, lambda c: compiled.runner.plant_state(c)[0:3], target,
                   progress, stream, max_wall_time)
    failure, out = compiled.advance(x0, T, watch, chunks=100)
    status, reason, budget = conclude(failure, watch, partial)
    res = _collect(scenario, compiled.runner, out.logs, out.steps, compiled.loop, watch.wall)
    res.requested_duration = T
    res.diverged_at = watch.diverged_at
    res.status, res.status_reason, res.budget = status, reason, budget
    res.stepper = "compiled"
    return res


def _collect(scenario, runner, logs, steps, loop, wall):
    """The RunResult of the logs (name -> (sample times, data (N, size)))."""
    t, S = logs["state"]
    U = logs["control"][1]
    n = min(len(t), U.shape[0])
    t, S, U = t[:n], S[:n], U[:n]
    plant = runner.plant
    na = plant.num_states - 9
    extra = {}
    if "estimator" in logs:
        E = logs["estimator"][1]
        m = min(n, E.shape[0])
        t, S, U, E = t[:m], S[:m], U[:m], E[:m]
        extra["R_hat"] = E[:, 0:9].reshape(-1, 3, 3)
        extra["b_hat"] = E[:, 9:12]
    for key in ("command", "applied_command", "clipped", "actuator_state", "applied_control"):
        if key in logs:
            ts, D = logs[key]
            extra[key] = _resample(ts, D, t)

    def attitudes():
        with np.errstate(all="ignore"):  # a diverged run's last samples may overflow
            return rotations(plant, S)
    # R on first read: the run does not pay for it
    return RunResult(scenario, t, S, S[:, 0:3], S[:, 3:6], None, S[:, 6 + na:9 + na], U, wall,
                     int(steps), loop, extra, runner.backend, rotations=attitudes)


def rotations(plant, S) -> np.ndarray:
    """``plant.rotation_from_state`` of every row of ``S`` (N, 3, 3), at once: the same
    operations in the same order (numpy's 3x3 products, Q.Q summed in index order), so
    the same numbers."""
    S = np.asarray(S, dtype=float)
    A = S[:, plant._att]
    rep = plant.representation
    if rep == "rotation_matrix":
        M = A.reshape(-1, 3, 3)
        return np.matmul(M, 3.0 * np.eye(3) - np.matmul(M.transpose(0, 2, 1), M)) * 0.5
    if rep == "quaternion":
        d = ((A[:, 0] * A[:, 0] + A[:, 1] * A[:, 1]) + A[:, 2] * A[:, 2]) + A[:, 3] * A[:, 3]
        Q = A * (0.5 * (3.0 - d))[:, None]
        q = Q[:, 1:4]
        H = np.zeros((len(Q), 3, 3))
        H[:, 0, 1], H[:, 0, 2] = -q[:, 2], q[:, 1]
        H[:, 1, 0], H[:, 1, 2] = q[:, 2], -q[:, 0]
        H[:, 2, 0], H[:, 2, 1] = -q[:, 1], q[:, 0]
        return np.eye(3) + 2.0 * Q[:, 0, None, None] * H + 2.0 * np.matmul(H, H)
    return np.moveaxis(np.asarray(euler_to_rotation(A.T), dtype=float), -1, 0).reshape(-1, 3, 3)


def _resample(ts, data, t):
    """A log on the state log's sample times (the loggers sample every step, so the
    times agree; a zero-size signal gives an empty (N, 0) array)."""
    if data.shape[1] == 0:
        return np.zeros((len(t), 0))
    if len(ts) == len(t) and np.allclose(ts, t):
        return data
    return np.column_stack([np.interp(t, ts, data[:, j]) for j in range(data.shape[1])])








