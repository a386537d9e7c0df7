"""Build a scenario's diagram, run it, and summarise the run.

``run(scenario)`` returns a :class:`RunResult` with the logged trajectory in
rotation-matrix form whatever the plant's representation; ``summarize`` gives
the numbers of ``summary.json``; ``write_outputs`` writes the CLI's files.
"""

from __future__ import annotations

import copy
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from .complementary_filter import ComplementaryFilter
from .geometry import rotation_angle
from .position_loop import build_position_loop
from .scenario import Scenario, validate
from .vehicle_plant import VehiclePlant

#: ||x - xbar|| below this counts as settled (m).
SETTLING_RADIUS = 0.05


def make_plant(scenario: Scenario):
    v = scenario.vehicle
    return VehiclePlant(mass=v.mass, inertia=np.asarray(v.inertia), gravity=v.gravity,
                        representation=v.representation)


def build(scenario: Scenario, log=True, builder=None):
    """The PositionLoop of a scenario (validated); with ``builder``, its blocks are
    added to that DiagramBuilder and ``PositionLoop.diagram`` is None."""
    validate(scenario)
    plant = make_plant(scenario)
    extra = {}
    if scenario.estimator is not None:
        extra.update(estimator=scenario.estimator, sensors=scenario.sensors)
    if scenario.disturbance is not None:
        extra.update(disturbance=scenario.disturbance)
    if getattr(scenario, "actuator", None) is not None:
        extra.update(actuator=scenario.actuator)
    if scenario.sample_and_hold is not None:
        extra.update(sample_and_hold=scenario.sample_and_hold)
    if scenario.reference is not None:
        from .reference import ReferenceTrajectory
        extra.update(reference=ReferenceTrajectory(scenario.reference))
    for key in ("wind", "drag", "controller_model"):
        if getattr(scenario, key) is not None:
            extra[key] = getattr(scenario, key)
    return build_position_loop(plant, scenario.translational, scenario.extraction,
                               scenario.tracker, target_position=scenario.target_position,
                               log=log, log_period=scenario.simulation.log_period,
                               builder=builder, **extra)


def scenario_key(scenario: Scenario, log=True) -> str:
    """What determines a scenario's generated code: its YAML without the name, the
    description, the initial condition and the run settings."""
    from .scenario import InitialCondition, Simulation, dump_scenario
    s = copy.copy(scenario)
    s.name, s.description = "", ""
    s.initial, s.simulation = InitialCondition(), Simulation()
    return dump_scenario(s) + f"\nlog: {log if log == 'state' else bool(log)}\n"


def compiled_loop(scenario: Scenario, log=True, expose=()):
    """The scenario's loop with its continuous part compiled
    (:func:`se3drake.compiled.compile_loop`; traced once, then cached on disk)."""
    from .compiled import compile_loop
    validate(scenario)
    return compile_loop(lambda b: build(scenario, log=log, builder=b),
                        key=scenario_key(scenario, log), expose=expose)


def check_backend(backend):
    from .compiled import BACKENDS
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
            from .compiled import CompileError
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
    from .actuator import hover_control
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
        R: attitude (N, 3, 3).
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


def run(scenario: Scenario, duration: Optional[float] = None, progress: Optional[bool] = None,
        stream=None, backend: Optional[str] = None, partial: bool = False,
        max_wall_time: Optional[float] = None) -> RunResult:
    """Simulate a scenario.

    Args:
        duration: overrides ``scenario.simulation.duration``.
        progress: show progress (default: when the run takes more than ~2 s).
        backend: ``compiled`` or ``diagram``; overrides ``scenario.simulation.backend``.
        partial: a run that ends early (a singular configuration, divergence, a budget,
            Ctrl-C) returns what it logged with ``status`` ``stopped``, ``diverged`` or
            ``interrupted`` and the reason, instead of raising.
        max_wall_time: overrides ``scenario.simulation.max_wall_time`` (s).
    Raises:
        SingularConfigurationError: (without ``partial``) a stage met a singular
            configuration, the state stopped being finite, or the run diverged or ran
            out of budget (the message gives the time and the state).
    """
    from .watch import RunWatch, advance, conclude
    sim = scenario.simulation
    T = float(sim.duration if duration is None else duration)
    check_duration(T, "duration")
    runner = LoopRunner(scenario, backend)
    loop = runner.loop
    simulator = Simulator(runner.diagram)
    configure_simulator(simulator, sim)
    ctx = simulator.get_mutable_context()
    runner.initialize(ctx)
    watch = RunWatch(T, position=lambda c: runner.plant_state(c)[0:3],
                     target=target_function(scenario),
                     x0=scenario.initial.position, divergence_factor=sim.divergence_factor,
                     stop_on_divergence=sim.stop_on_divergence,
                     max_wall_time=sim.max_wall_time if max_wall_time is None else max_wall_time,
                     max_steps=sim.max_steps, progress=progress, stream=stream,
                     max_log_memory=sim.max_log_memory)
    failure = advance(simulator, T, watch, runner.plant_state, chunks=100)
    status, reason, budget = conclude(failure, watch, partial)
    wall = watch.wall
    res = _collect(scenario, runner, simulator, ctx, loop, wall)
    res.requested_duration = T
    res.diverged_at = watch.diverged_at
    res.status, res.status_reason, res.budget = status, reason, budget
    return res


def check_duration(T, key="simulation.duration"):
    """A simulated time that is finite, > 0 and at most :data:`~se3drake.limits.MAX_DURATION`."""
    from .limits import limit
    from .errors import InputError
    top = limit("MAX_DURATION")
    if not (np.isfinite(T) and T > 0):
        raise InputError(f"{key} must be a finite number > 0 (s), got {T!r}")
    if T > top:
        raise InputError(f"{key} = {T:g} s is longer than the ceiling {top:g} s "
                         "(SE3DRAKE_MAX_DURATION overrides it)")
    return T


def _collect(scenario, runner, simulator, ctx, loop, wall):
    """The RunResult of what the loggers hold now."""
    loggers = runner.loggers
    slog = loggers["state"].FindLog(ctx)
    ulog = loggers["control"].FindLog(ctx)
    t = slog.sample_times()
    S = slog.data().T
    U = ulog.data().T
    n = min(len(t), U.shape[0])
    t, S, U = t[:n], S[:n], U[:n]
    plant = runner.plant
    R = np.array([plant.rotation_from_state(s) for s in S]).reshape(-1, 3, 3)
    na = plant.num_states - 9
    extra = {}
    if "estimator" in loggers:
        E = loggers["estimator"].FindLog(ctx).data().T
        m = min(n, E.shape[0])
        t, S, U, R, E = t[:m], S[:m], U[:m], R[:m], E[:m]
        extra["R_hat"] = E[:, 0:9].reshape(-1, 3, 3)
        extra["b_hat"] = E[:, 9:12]
    for key in ("command", "applied_command", "clipped", "actuator_state", "applied_control"):
        if key in loggers:
            D = loggers[key].FindLog(ctx)
            extra[key] = _resample(D.sample_times(), D.data().T, t)
    return RunResult(scenario, t, S, S[:, 0:3], S[:, 3:6], R, S[:, 6 + na:9 + na], U, wall,
                     simulator.get_integrator().get_num_steps_taken(), loop, extra,
                     runner.backend)


def _resample(ts, data, t):
    """A log on the state log's sample times (the loggers sample every step, so the
    times agree; a zero-size signal gives an empty (N, 0) array)."""
    if data.shape[1] == 0:
        return np.zeros((len(t), 0))
    if len(ts) == len(t) and np.allclose(ts, t):
        return data
    return np.column_stack([np.interp(t, ts, data[:, j]) for j in range(data.shape[1])])


def target_function(scenario: Scenario):
    """``x_d(t)``: the reference's position (float t), or the constant target."""
    if scenario.reference is None:
        xbar = np.asarray(scenario.target_position, dtype=float)
        return lambda t: xbar
    law = scenario.reference.check()
    return lambda t: np.asarray(law.jet(float(t))[0:3], dtype=float)


def reference_positions(scenario: Scenario, t) -> np.ndarray:
    """x_d at the times ``t`` (N, 3) (the target repeated without a reference)."""
    f = target_function(scenario)
    return np.array([f(tk) for tk in np.asarray(t)]).reshape(-1, 3)


def first_lap_time(reference) -> float:
    """When the tracking summary's settled part starts: one period of a closed
    reference (circle, helix, figure eight), the second waypoint's time (the first
    leg), 0 for a hover reference."""
    from .reference import Circle, FigureEight, Helix, Waypoints
    law = reference.check()
    if isinstance(law, (Circle, Helix)):
        return float(2.0 * np.pi / abs(law.angular_rate))
    if isinstance(law, FigureEight):
        return float(law.period)
    if isinstance(law, Waypoints):
        return float(law.breaks[1])
    return 0.0


def hover_attitude(scenario: Scenario):
    """The attitude at the hover point: R(-m g e3, xbar) of the scenario's extraction
    (xbar: a hover reference's position when there is one)."""
    ex = scenario.extraction.check()
    return ex.hover_attitude(target_function(scenario)(0.0))


def summarize(res: RunResult) -> Dict[str, Any]:
    """The keys of ``summary.json`` (see the README)."""
    sc = res.scenario
    xd = reference_positions(sc, res.t)
    err = np.linalg.norm(res.x - xd, axis=1)
    if len(err) == 0:            # stopped before the first logged sample
        return {"scenario": sc.name, "duration_s": 0.0, "status": res.status,
                "status_reason": res.status_reason, "reached_target": False,
                "backend": res.backend}
    from .plots import settling_time
    settling = settling_time(res.t, err, SETTLING_RADIUS)
    Rbar = hover_attitude(sc)
    tilt = np.degrees(np.arccos(np.clip(res.R[:, 2, 2], -1.0, 1.0)))
    duration = float(res.t[-1])
    return {
        "scenario": sc.name,
        "duration_s": duration,
        "final_position_error_m": float(err[-1]),
        "max_position_error_m": float(err.max()),
        "settling_time_s": settling,
        # to the hover attitude (a moving reference has none: null)
        "final_attitude_error_rad": (rotation_angle(Rbar.T @ res.R[-1])
                                     if _hovers(sc) else None),
        "max_thrust_N": float(res.u[:, 0].max()),
        "max_torque_Nm": float(np.linalg.norm(res.u[:, 1:4], axis=1).max()),
        "max_displacement_from_start_m": float(np.linalg.norm(res.x - res.x[0], axis=1).max()),
        "max_tilt_deg": float(tilt.max()),
        "final_speed_mps": float(np.linalg.norm(res.v[-1])),
        **run_keys(res, sc.simulation),
        "realtime_factor": float(duration / res.wall_time_s) if res.wall_time_s > 0 else None,
    } | _status_summary(res, err) | _tracking_summary(res, err) | _estimator_summary(res) \
        | _actuator_summary(res)


def _hovers(sc) -> bool:
    from .reference import Hover
    return sc.reference is None or isinstance(sc.reference, Hover)


def _tracking_summary(res: RunResult, err) -> Dict[str, Any]:
    """With a reference: ``rms_tracking_error_m`` and ``max_tracking_error_m`` of
    |x - x_d(t)| over the settled part (after the first lap or leg, from
    ``tracking_error_from_s``), and ``final_tracking_error_m``.  When the first lap or
    leg does not end before the run does, the window is the whole run
    (``tracking_error_from_s`` is the run's start) and ``warnings`` says so."""
    sc = res.scenario
    if sc.reference is None:
        return {}
    t0 = first_lap_time(sc.reference)
    warnings = []
    if t0 > 0 and t0 >= res.t[-1]:
        # The first lap or leg ends after the run: there is no settled part, and errors
        # "from" a time after the end would describe nothing that was flown.  The window
        # is then the whole run (start-up transient included), and the summary says so.
        lap = "leg" if type(sc.reference).__name__ == "Waypoints" else "lap"
        warnings.append(f"the first {lap} of the reference (!{type(sc.reference).__name__}) "
                        f"ends at t = {t0:g} s, not before the run's last sample "
                        f"(t = {res.t[-1]:g} s): the tracking errors are over the whole run, "
                        "start-up transient included")
        t0 = float(res.t[0])
    keep = res.t >= t0
    part = err[keep] if np.any(keep) else err[-1:]
    tt = res.t[keep] if np.any(keep) else res.t[-1:]
    if len(tt) >= 2:
        rms = float(np.sqrt(np.trapezoid(part ** 2, tt) / (tt[-1] - tt[0])))
    else:
        rms = float(part[0])
    return {"reference": type(sc.reference).__name__,
            "tracking_error_from_s": t0,
            "rms_tracking_error_m": rms,
            "max_tracking_error_m": float(part.max()),
            "final_tracking_error_m": float(err[-1]),
            "rms_tracking_error_whole_run_m": float(np.sqrt(np.trapezoid(err ** 2, res.t)
                                                            / max(res.t[-1] - res.t[0],
                                                                  1e-300)))
            if len(res.t) >= 2 else float(err[-1])} | ({"warnings": warnings} if warnings
                                                        else {})


def run_keys(res, simulation) -> Dict[str, Any]:
    """The summary keys every scenario kind shares: how the run was integrated and how
    it ended (``res`` has ``steps``, ``wall_time_s``, ``status``, ``status_reason``,
    ``requested_duration``, ``backend``)."""
    return {"integrator": simulation.integrator, "accuracy": simulation.accuracy,
            "steps": int(res.steps), "wall_time_s": float(res.wall_time_s),
            "status": res.status, "status_reason": res.status_reason,
            "requested_duration_s": (None if res.requested_duration is None
                                     else float(res.requested_duration)),
            "backend": res.backend}


def _status_summary(res: RunResult, err) -> Dict[str, Any]:
    """``status`` (completed | stopped | diverged | interrupted), its reason, and whether
    the run reached the target (final error within ``simulation.target_tolerance``)."""
    tol = float(res.scenario.simulation.target_tolerance)
    return {"reached_target": bool(res.status == "completed" and err[-1] <= tol),
            "diverged_at_s": res.diverged_at,
            "target_tolerance_m": tol}


def _actuator_summary(res: RunResult) -> Dict[str, Any]:
    """Per command: largest |applied| value and the fraction of samples clipped;
    per actuator state: final value (only with an actuator)."""
    if "applied_command" not in res.extra:
        return {}
    act = res.scenario.actuator
    out = {"actuator": type(act).__name__}
    A, C = res.extra["applied_command"], res.extra["clipped"]
    out["max_abs_command"] = {n: float(np.abs(A[:, i]).max())
                              for i, n in enumerate(act.command_names)}
    out["clipped_fraction"] = {n: float((C[:, i] > 0.5).mean())
                               for i, n in enumerate(act.command_names)}
    S = res.extra["actuator_state"]
    out["final_actuator_state"] = {n: float(S[-1, i]) for i, n in enumerate(act.state_names)}
    return out


def _gyro_bias(scenario):
    s = scenario.sensors
    return np.zeros(3) if s is None else np.asarray(s.gyro_bias, dtype=float)


def _estimator_summary(res: RunResult) -> Dict[str, Any]:
    """final_bias_error_radps = |b_hat - b| and final_estimate_error_rad = angle of
    R_hat^T R at the end (only with a filter in the loop)."""
    if "b_hat" not in res.extra:
        return {}
    b = _gyro_bias(res.scenario)
    return {
        "final_bias_error_radps": float(np.linalg.norm(res.extra["b_hat"][-1] - b)),
        "final_estimate_error_rad": rotation_angle(res.extra["R_hat"][-1].T @ res.R[-1]),
        "final_bias_estimate_radps": [float(v) for v in res.extra["b_hat"][-1]],
    }


CSV_COLUMNS = (["t", "x1", "x2", "x3", "v1", "v2", "v3"]
               + [f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)]
               + ["w1", "w2", "w3", "u1", "u2", "u3", "u4"])


#: appended to trajectory.csv when a complementary filter is in the loop.
ESTIMATOR_COLUMNS = ([f"Rhat{i}{j}" for i in range(1, 4) for j in range(1, 4)]
                     + ["bhat1", "bhat2", "bhat3"])


def trajectory_table(res: RunResult):
    """(columns, rows) of ``trajectory.csv``: attitude always as R, row-major."""
    cols = list(CSV_COLUMNS)
    data = np.column_stack([res.t, res.x, res.v, res.R.reshape(-1, 9), res.Omega, res.u])
    if res.scenario.vehicle.representation == "quaternion":
        na = 4
        cols += ["Q0", "Q1", "Q2", "Q3"]
        data = np.column_stack([data, res.state[:, 6:6 + na]])
    elif res.scenario.vehicle.representation == "euler":
        cols += ["phi", "theta", "psi"]
        data = np.column_stack([data, res.state[:, 6:9]])
    if "b_hat" in res.extra:
        cols += ESTIMATOR_COLUMNS
        data = np.column_stack([data, res.extra["R_hat"].reshape(-1, 9), res.extra["b_hat"]])
    if "applied_command" in res.extra:
        c, d = actuator_table(res)
        cols += c
        data = np.column_stack([data, d])
    if res.scenario.reference is not None:
        cols += ["xd1", "xd2", "xd3"]
        data = np.column_stack([data, reference_positions(res.scenario, res.t)])
    return cols, data


def actuator_columns(actuator):
    """Columns appended with an actuator: for each command ``NAME`` the applied value
    (``NAME``, after any sample-and-hold delay: what the mechanism does) and the
    commanded one (``NAME_cmd``, the allocation's output), the actuator states, the
    u the actuator applies (``u1_applied..u4_applied``) and the clip flags.  For the
    coaxial helicopter: ``rx, ry, tau_t, tau_b, rx_cmd, ry_cmd, tau_t_cmd, tau_b_cmd,
    Omega_t, Omega_b, ...`` (issue 4's columns)."""
    names = list(actuator.command_names)
    return (names + [f"{n}_cmd" for n in names] + list(actuator.state_names)
            + [f"u{i}_applied" for i in range(1, 5)] + [f"{n}_clipped" for n in names])


def actuator_table(res: RunResult):
    act = res.scenario.actuator
    e = res.extra
    return actuator_columns(act), np.column_stack([
        e["applied_command"], e["command"], e["actuator_state"], e["applied_control"],
        e["clipped"]])


def csv_text(cols, data) -> str:
    lines = [",".join(cols)]
    lines += [",".join(f"{v:.10g}" for v in row) for row in data]
    return "\n".join(lines) + "\n"


def write_csv(path, cols, data):
    from .outputs import atomic_write_text
    atomic_write_text(path, csv_text(cols, data))


def output_dir(out, force=False):
    """``out`` as a prepared :class:`~se3drake.outputs.OutputDir` (a path is prepared
    now; an OutputDir is used as it is)."""
    from .outputs import OutputDir, prepare
    return out if isinstance(out, OutputDir) else prepare(out, force=force)


def write_outputs(res: RunResult, out_dir, plots=True, meshcat=False,
                  force=False) -> Dict[str, Any]:
    """Write trajectory.csv, summary.json, PNG plots (and animation.html) into out_dir.

    ``out_dir`` is a folder (checked as :func:`se3drake.outputs.prepare` does; a folder
    holding files se3drake did not write needs ``force``) or a prepared OutputDir.
    Every file is staged and renamed into place, ``summary.json`` last."""
    out = output_dir(out_dir, force)
    try:
        cols, data = trajectory_table(res)
        out.write_text("trajectory.csv", csv_text(cols, data))
        summary = summarize(res)
        stage = out.staging
        if plots and len(res.t) >= 2:
            from .plots import plot_position_run
            sc = res.scenario
            target = (reference_positions(sc, res.t) if sc.reference is not None
                      else np.asarray(sc.target_position, dtype=float))
            paths = plot_position_run(stage, res.t, res.x, res.v, res.R, res.u, target,
                                      title=sc.name,
                                      hover_thrust=sc.vehicle.mass * sc.vehicle.gravity)
            if "b_hat" in res.extra:
                from .plots import plot_estimator
                paths += plot_estimator(stage, res.t, res.extra["R_hat"], res.R,
                                        res.extra["b_hat"], _gyro_bias(sc), title=sc.name)
            if "applied_command" in res.extra:
                from .plots import plot_actuators
                paths += plot_actuators(stage, res.t, sc.actuator, res.extra, res.R,
                                        res.Omega, title=sc.name)
            for p in paths:
                out.adopt(Path(p).name)
        if meshcat and len(res.t) >= 2:
            from .animation import write_animation
            sc = res.scenario
            write_animation(out.path_for("animation.html"), res.t, res.x, res.R,
                            thrust=res.u[:, 0], title=sc.name,
                            hover_thrust=sc.vehicle.mass * sc.vehicle.gravity)
        summary["files"] = out.written + ["summary.json"]
        out.write_json("summary.json", summary)
        out.commit(summary_name="summary.json")
    finally:
        out.discard()
    return summary
