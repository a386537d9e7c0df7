"""One scenario's diagram, built once and reset for every Monte Carlo sample.

:class:`SampleRunner` is what a worker process of :mod:`se3drake.studies.montecarlo` holds: the
scenario's closed loop and its ``Simulator``, reset per sample and run to the sample's
record.

Classification
    A sample *converged* if it never raised, and at the end
    ``||x - xbar|| < 0.05 m`` and the rotation angle from the hover attitude
    (:func:`se3drake.run.simulate.hover_attitude`) is below 0.05 rad.  For each sample
    the run records the settling time (after which ``||x - xbar||`` stays below
    0.05 m, as in ``summary.json``), the largest ``||x - xbar||`` over the run
    (``max_excursion_m``), the rotation angle travelled (the integral of
    ``|Omega| dt``), the integrator steps and, for the quaternion loop, the scalar
    part ``eta`` of the quaternion error ``Q_d^-1 Q`` at the start and at the end.
    With a moving reference (a tracking file) xbar is x_d(t), the reference at each
    time, and the hover attitude is the extraction's R_d(T) at the end: the errors are
    the tracking errors of ``se3drake simulate``, not distances to ``target_position``
    (on the compiled integrator the divergence check reads x_d(t) from the loop's
    reference output, as ``se3drake simulate``'s does, and R_d(T) is read at the run's
    last time and state, where Drake's Simulator leaves its context).
    Each failure is written with its initial state to ``montecarlo.json`` and as a
    ready-to-run scenario file in ``DIR/failures/`` (``se3drake simulate`` on it
    replays the same run: the integration below is the one of
    :func:`se3drake.run.simulate.run`).

A sample's status
    Each sample runs under a :class:`~se3drake.run.watch.RunWatch`, the monitor
    ``se3drake simulate`` uses, so a sample cannot hang the study: its record's
    ``status`` is ``completed`` (it ran its duration), ``stopped`` (its wall-clock
    budget, ``--max-wall-time`` or ``simulation.max_wall_time``, ran out),
    ``diverged`` (the position error passed ``divergence_factor`` times the initial
    distance, or the state stopped being finite) or ``raised`` (an exception in the
    run, e.g. a :class:`~se3drake.core._system.SingularConfigurationError`, or the
    integrator-step budget ``max_steps``: the ``error`` key holds it).  Only a
    ``completed`` sample within the tolerances counts as converged; ``reason`` says
    why any other did not.

One diagram per process
    Samples are sent in chunks to a ``concurrent.futures.ProcessPoolExecutor``
    (``workers=1`` runs in-process, serially).  Each process builds the scenario's
    diagram *once* (a module-level cache in :mod:`se3drake.studies.montecarlo`, keyed by the
    scenario text and the duration) and, per sample, resets it: a fresh integrator
    from the scenario's settings (otherwise the integrator's step-size memory of the
    previous sample changes the result in the last digits, and results would depend
    on which worker ran which samples), time 0, logs cleared, the plant's continuous state,
    ``Simulator.Initialize()``.  Python ``LeafSystem`` diagrams leak memory when
    they are built over and over (measured here at about 0.6 MB per build); with
    one diagram per process the resident set stays flat.  ``/proc/self/status``
    VmRSS is read before the first sample of every chunk (the diagram built) and
    after every sample; ``montecarlo.json`` reports ``rss_mb_first``, ``rss_mb_last``,
    ``rss_mb_max``, ``rss_mb_growth`` (each the largest over the workers) and the
    per-worker traces (``rss_by_worker``).
    :func:`se3drake.studies.montecarlo_comparisons.memory_comparison` measures what rebuilding the diagram
    for every sample would cost instead.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Dict, Optional

import numpy as np
from pydrake.systems.analysis import Simulator

from se3drake.core.geometry import quat_to_rotation, rotation_angle
from se3drake.core.parameters import without_runtime_values
from se3drake.run.batch import (
    STATE_NOT_FINITE,
    STEP_BUDGET,
    CompiledIntegrator,
    check_stepper,
    unsupported,
)
from se3drake.run.compiled_params import ParameterError, parameter_names
from se3drake.run.compiled_run import REFERENCE_OUTPUT, expose_for
from se3drake.run.simulate import (
    LoopRunner,
    configure_simulator,
    parameter_values,
    scenario_key,
    set_loop_parameters,
)
from se3drake.run.summary import SETTLING_RADIUS, _hovers, settling_time
from se3drake.run.watch import RunWatch
from se3drake.scenarios.tracking import (
    InitialCondition,
    Scenario,
    hover_attitude,
    reference_positions,
    target_function,
    validate,
)

#: Final ||x - xbar|| below this (m) counts as converged.
POSITION_TOL = SETTLING_RADIUS


#: Final rotation angle from the hover attitude below this (rad) counts as converged.
ATTITUDE_TOL = 0.05


#: A sample taking more integrator steps than this stops with an error (a guard
#: against a run that stalls with tiny steps).
MAX_STEPS = 200_000


#: The integration advances in this many equal chunks, as in ``simulate.run``, so a
#: failure replayed with ``se3drake simulate`` integrates exactly the same way.
CHUNKS = 100


# --------------------------------------------------------------------------
# Memory
# --------------------------------------------------------------------------
def rss_mb() -> float:
    """This process's resident set size (VmRSS of /proc/self/status), MB (NaN if unknown)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


# --------------------------------------------------------------------------
# A sample's initial condition
# --------------------------------------------------------------------------
def _native_attitude(ic, representation):
    return ic["quaternion"] if representation == "quaternion" else ic["attitude"]


def initial_condition(ic: Dict[str, Any], representation: str) -> InitialCondition:
    """The scenario schema's InitialCondition of a sample (quaternion kept for a
    quaternion plant, where its sign matters; ``actuator_state`` when the sample has
    one, else the actuator's hover equilibrium)."""
    a0 = ic.get("actuator_state")
    return InitialCondition(
        position=[float(a) for a in ic["position"]],
        velocity=[float(a) for a in ic["velocity"]],
        attitude=[[float(a) for a in row] for row in ic["attitude"]],
        quaternion=([float(a) for a in ic["quaternion"]]
                    if representation == "quaternion" else None),
        angular_velocity=[float(a) for a in ic["angular_velocity"]],
        actuator_state=None if a0 is None else [float(a) for a in a0])


# --------------------------------------------------------------------------
# One diagram, reset per sample
# --------------------------------------------------------------------------
def _structure(scenario: Scenario):
    """What :func:`~se3drake.run.simulate.scenario_key` keys a compiled loop on, as a
    comparable value (the scenario's dataclasses with the run-time values zeroed and the
    name, description and initial state blank), without the YAML text: comparing two
    costs microseconds, writing a key milliseconds; the text where a value does not
    compare (an array)."""
    s = without_runtime_values(scenario)
    s.name, s.description, s.initial = "", "", InitialCondition()
    try:
        bool(s == s)
        return s
    except (ValueError, TypeError):
        return scenario_key(scenario, "state")


class SampleRunner:
    """A scenario's diagram and simulator, built once and reset for every sample.

    Args:
        scenario: the scenario (validated here).
        duration: simulated time per sample (default: the scenario's).
        max_steps: integrator-step budget per sample (past it the sample raises).
        max_wall_time: wall-clock budget per sample (s; default
            ``simulation.max_wall_time``); past it the sample stops, not converged.
        backend: ``compiled`` or ``diagram`` (default: ``simulation.backend``); the
            compiled loop is built (or loaded from the cache) once per process.
    """

    def __init__(self, scenario: Scenario, duration: Optional[float] = None,
                 max_steps: int = MAX_STEPS, backend: Optional[str] = None,
                 max_wall_time: Optional[float] = None, stepper: Optional[str] = None):
        validate(scenario)
        self.scenario = scenario
        self.duration = float(scenario.simulation.duration if duration is None else duration)
        self.max_steps = int(max_steps)
        #: wall-clock budget of one sample (s; default ``simulation.max_wall_time``).
        self.max_wall_time = (scenario.simulation.max_wall_time if max_wall_time is None
                              else float(max_wall_time))
        # Only the plant state is logged: the record needs nothing else, and the
        # control logger would cost a callback per step.
        # (a moving reference's x_d(t) exposed too: the compiled integrator's divergence
        # check reads it, as simulate's does)
        self.runner = LoopRunner(scenario, backend, log="state",
                                 expose=[("extraction", "attitude_reference"),
                                         *expose_for(scenario)])
        self.backend = self.runner.backend
        self.loop = self.runner.loop
        self.plant = self.runner.plant
        self.simulator = Simulator(self.runner.diagram)
        configure_simulator(self.simulator, scenario.simulation)
        self.context = self.simulator.get_mutable_context()
        self.reference_port = self.runner.output_port("extraction", "attitude_reference")
        self.extraction_context = self.reference_port.get_system().GetMyContextFromRoot(
            self.context)
        self._goals(scenario)
        self.quaternion = self.plant.representation == "quaternion"
        self.quaternion_reference = scenario.extraction.representation == "quaternion"
        na = self.plant.num_states - 9
        self._att = slice(6, 6 + na)
        self._om = slice(6 + na, 9 + na)
        # Pristine time, state and parameters of every block (filters, noise sources...).
        self._context0 = self.context.Clone()
        #: the AdvanceTo boundaries of a sample (as ``simulate.run``'s chunks).
        self.boundaries = [self.duration * k / CHUNKS for k in range(1, CHUNKS + 1)]
        #: ``compiled`` (the C integrator, :mod:`se3drake.run.batch`) or ``drake``
        #: (Drake's Simulator); :attr:`stepper_note` says why a compiled request fell
        #: back to Drake's.
        self.stepper, self.stepper_note = "drake", None
        #: :meth:`retarget` moved this runner to another scenario than it was built for.
        self.retargeted = False
        #: whether :func:`~se3drake.run.simulate.parameter_values` gives every run-time
        #: parameter of the loop (then :meth:`retarget` builds no diagram); None: not known yet
        self._covered = None
        self.fast = None
        #: the divergence check's x_d(t) is the loop's reference output (a reference)
        self._target_output = bool(expose_for(scenario))
        if check_stepper(stepper) == "compiled":
            why = ("the backend is the diagram" if self.backend != "compiled" else
                   unsupported(self.loop, scenario.simulation))
            if why is None:
                self.fast = CompiledIntegrator(
                    self.loop, scenario.simulation, self.runner.loggers,
                    target=".".join(REFERENCE_OUTPUT) if self._target_output else None)
                self.stepper = "compiled"
            else:
                self.stepper_note = why

    def _goals(self, scenario):
        # The goal the errors are measured to: x_d(t), the tracking error of ``se3drake
        # simulate`` (a constant x_d = xbar without a moving reference: the target, or a
        # !Hover reference's point, which the loop regulates to instead of target_position).
        self.goal = target_function(scenario)
        self.xbar = np.asarray(self.goal(0.0), dtype=float)
        #: a moving reference: x_d(t) and the attitude reference R_d(t) change with time,
        #: so the final errors are to x_d(T) and R_d(T) (no hover attitude to compare to).
        self.moving = not _hovers(scenario)
        self.Rbar = hover_attitude(scenario)
        self.Qbar = (scenario.extraction.check().hover_quaternion(self.xbar)
                     if scenario.extraction.representation == "quaternion" else None)

    def retarget(self, scenario: Scenario) -> bool:
        """Run ``scenario`` from now on, on this runner's compiled loop, when it is the
        same loop with other run-time parameters (mass, inertia, gains, wind, drag: a
        robustness sample); False, and nothing changed, when it is not: another
        structure (:func:`~se3drake.run.simulate.scenario_key`, or an entry the code
        holds as a constant), other run settings, or no compiled integrator here (Drake
        blocks with state would keep the old values).  A sample of a retargeted runner
        is the sample of a runner built for ``scenario``: the same code, the same
        parameter values (those the blocks built for it would hold, computed from
        ``scenario`` by the functions their constructors use, no block built:
        :func:`~se3drake.run.simulate.parameter_values`; ``scenario`` validated as a
        runner built for it validates it), the same steps."""
        if self.fast is None or scenario.simulation != self.scenario.simulation:
            return False
        if getattr(self, "_structure", None) is None:
            self._structure = _structure(self.scenario)
        if _structure(scenario) != self._structure:
            return False
        before = self.loop.system.parameter_vector()
        try:
            validate(scenario)
            self._covered = set_loop_parameters(self.loop, scenario, self._covered)
            self._goals(scenario)
        except ParameterError:
            self.loop.system.set_parameter_vector(before)
            self._goals(self.scenario)
            return False
        self.scenario = scenario
        self.retargeted = True
        return True

    def retargets_in_place(self) -> bool:
        """Whether :meth:`retarget` takes a sample of other run-time values without
        building anything: the compiled integrator runs here and
        :func:`~se3drake.run.simulate.parameter_values` gives every run-time parameter
        of the loop (else each such sample builds a diagram, which leaks memory)."""
        if self.fast is None:
            return False
        if self._covered is None:
            self._covered = (set(parameter_names(self.loop.plan))
                             <= parameter_values(self.scenario).keys())
        return self._covered

    def reset(self, ic: Dict[str, Any], native_state):
        """Put the simulator back at t = 0 with the plant at ``native_state``."""
        # A fresh integrator (same scheme, accuracy, max step): no step-size memory
        # of the previous sample, so a sample's result does not depend on its history.
        configure_simulator(self.simulator, self.scenario.simulation)
        self.context.SetTimeStateAndParametersFrom(self._context0)
        for logger in self.runner.loggers.values():
            logger.FindMutableLog(self.context).Clear()
        # What ``simulate.run`` does (noise seeds, estimator's initial estimate...)
        # with this sample's initial condition, so a replay integrates the same run.
        self.runner.initialize(self.context, dataclasses.replace(
            self.scenario, initial=initial_condition(ic, self.plant.representation)))
        if not np.array_equal(self.runner.plant_state(self.context), native_state):
            raise AssertionError("initialize_context set a different plant state")
        self.simulator.Initialize()

    def _reference_error(self, state):
        """(rotation angle of the attitude error R_d^T R, eta of Q_d^-1 Q or None) now."""
        try:
            r = self.reference_port.Eval(self.extraction_context)
        except Exception:  # noqa: BLE001 - the extraction itself may be singular here
            return None, None
        if self.quaternion_reference:
            Qd = np.asarray(r[1:5])
            Q = np.asarray(state[self._att])
            Q = Q / np.linalg.norm(Q)
            Rd = quat_to_rotation(Qd)
            eta = float(Qd @ Q)
        else:
            Rd = np.asarray(r[1:10]).reshape(3, 3)
            eta = None
        R = self.plant.rotation_from_state(state)
        return rotation_angle(Rd.T @ R), eta

    def _watch(self, ic, max_wall_time):
        """The monitor of one sample: the wall-clock budget and the divergence check of
        :func:`se3drake.run.simulate.run` (no progress: a sample is short)."""
        sim = self.scenario.simulation
        return RunWatch(self.duration,
                        position=lambda c: self.runner.plant_state(c)[0:3],
                        target=self.goal, x0=ic["position"],
                        divergence_factor=sim.divergence_factor,
                        stop_on_divergence=sim.stop_on_divergence,
                        max_wall_time=(self.max_wall_time if max_wall_time is None
                                       else max_wall_time),
                        progress=False)

    def _run_drake(self, ic, native, max_wall_time):
        """One sample on Drake's Simulator: (t, S, t_end, steps, error, status, why)."""
        # The previous sample's monitor must not judge this sample's Initialize().
        self.simulator.clear_monitor()
        self.reset(ic, native)
        self._initial_error = self._reference_error(native)
        error = None
        status, why = "completed", None
        T = self.duration
        integ = self.simulator.get_integrator()
        watch = self._watch(ic, max_wall_time).install(self.simulator)
        try:
            for k in range(1, CHUNKS + 1):
                self.simulator.AdvanceTo(T * k / CHUNKS)
                if watch.stopped:
                    break
                s = self.runner.plant_state(self.context)
                if not np.all(np.isfinite(s)):
                    status, why = "diverged", (f"the state stopped being finite at "
                                               f"t = {self.context.get_time():.6g} s")
                    break
                if integ.get_num_steps_taken() > self.max_steps:
                    raise RuntimeError(
                        f"step budget exceeded: {integ.get_num_steps_taken()} integrator steps "
                        f"> {self.max_steps} by t = {self.context.get_time():.6g} s")
                watch.check(self.context)
                if watch.stopped:
                    break
        except Exception as e:  # noqa: BLE001 - any failure of the run is a result
            error = f"{type(e).__name__}: {e}"
        finally:
            self.simulator.clear_monitor()
        if error is not None:
            status, why = "raised", None
        elif watch.stopped:
            status, why = watch.status, watch.reason
        log = self.runner.loggers["state"].FindLog(self.context)
        return (np.array(log.sample_times()), np.array(log.data()).T,
                float(self.context.get_time()), int(integ.get_num_steps_taken()),
                error, status, why)

    def _start(self, ic, native):
        """The context at t = 0 with this sample's initial state (what :meth:`reset`
        does, without the Simulator): the compiled integrator's start."""
        self.context.SetTimeStateAndParametersFrom(self._context0)
        self.runner.initialize(self.context, dataclasses.replace(
            self.scenario, initial=initial_condition(ic, self.plant.representation)))
        if not np.array_equal(self.runner.plant_state(self.context), native):
            raise AssertionError("initialize_context set a different plant state")

    def _run_compiled(self, ic, native, max_wall_time):
        """One sample on the compiled integrator: what :meth:`_run_drake` returns, the
        same steps and states (:mod:`se3drake.run.batch`)."""
        x0 = self.loop.system.GetMyContextFromRoot(self.context) \
            .get_continuous_state_vector().CopyToVector()
        watch = self._watch(ic, max_wall_time)
        # x_d = xbar, or the loop's reference output x_d(t) at each check
        settings = dict(watch.settings(), target=None if self._target_output else self.xbar)
        out = self.fast.run(x0, self.boundaries, boundary_max_steps=self.max_steps,
                            **settings)
        # the context where the Drake path leaves it: the run's last time and state (what
        # a moving reference's final attitude error is read at)
        self.context.SetTime(out.t)
        self.loop.system.GetMyMutableContextFromRoot(self.context).SetContinuousState(out.x)
        error, status, why = None, "completed", None
        if out.error is not None:
            error = f"{type(out.error).__name__}: {out.error}"
        elif out.code == STEP_BUDGET:
            error = (f"RuntimeError: step budget exceeded: {out.steps} integrator steps > "
                     f"{self.max_steps} by t = {out.t:.6g} s")
        elif out.code == STATE_NOT_FINITE:
            status, why = "diverged", f"the state stopped being finite at t = {out.t:.6g} s"
        elif watch.apply(out):
            status, why = watch.status, watch.reason
        if error is not None:
            status, why = "raised", None
        t, S = out.logs["state"]
        return t, S, out.t, out.steps, error, status, why

    # a diverged sample's last states may be huge or not finite: its record says so,
    # without numpy's RuntimeWarnings on the way (the blocks compute quietly already)
    @np.errstate(all="ignore")
    def simulate(self, ic: Dict[str, Any], keep_trajectory=False,
                 max_wall_time: Optional[float] = None) -> Dict[str, Any]:
        """Run one sample (an initial-condition dict); return its record.

        ``max_wall_time`` overrides the runner's wall-clock budget for this sample.
        A KeyboardInterrupt is not a result: it propagates."""
        wall0 = time.perf_counter()
        native = self.plant.make_state(ic["position"], ic["velocity"],
                                       _native_attitude(ic, self.plant.representation),
                                       ic["angular_velocity"])
        T = self.duration
        if self.fast is not None:
            self._start(ic, native)
            err0, eta0 = self._reference_error(native)
            t, S, t_end, steps, error, status, why = self._run_compiled(ic, native,
                                                                        max_wall_time)
        else:
            # (Drake's path initialises in _run_drake; the reference error at t = 0 is
            # read after it, as before)
            t, S, t_end, steps, error, status, why = self._run_drake(ic, native,
                                                                     max_wall_time)
            err0, eta0 = self._initial_error
        rec: Dict[str, Any] = {"index": int(ic["index"]), "error": error,
                               "t_end_s": t_end, "steps": steps}
        if len(t) == 0:
            S = native.reshape(1, -1)
            t = np.zeros(1)
        xd = reference_positions(self.scenario, t) if self.moving else self.xbar
        dist = np.linalg.norm(S[:, 0:3] - xd, axis=1)
        Rf = self.plant.rotation_from_state(S[-1])
        if self.moving:
            # R_d(T) of the extraction at the end, against R at the same time (the
            # context's state: the last logged sample may be a log period earlier)
            err_f, eta_f = self._reference_error(self.runner.plant_state(self.context))
            att_f = math.inf if err_f is None else err_f
        else:
            att_f, eta_f = rotation_angle(self.Rbar.T @ Rf), None
        W = np.linalg.norm(S[:, self._om], axis=1)
        settling = settling_time(t, dist, SETTLING_RADIUS)
        rec.update({
            "final_position_error_m": float(dist[-1]),
            "final_attitude_error_rad": att_f,
            "final_speed_mps": float(np.linalg.norm(S[-1, 3:6])),
            "final_rate_radps": float(W[-1]),
            "initial_distance_m": float(dist[0]),
            "max_excursion_m": float(dist.max()),
            "settling_time_s": settling,
            "angle_travelled_rad": float(np.sum(0.5 * (W[1:] + W[:-1]) * np.diff(t))),
            "initial_attitude_error_rad": err0,
            "initial_eta": eta0,
        })
        if self.quaternion and self.moving and eta_f is not None:
            rec["final_eta"] = eta_f                    # scalar part of Q_d(T)^-1 Q
        elif self.quaternion and self.Qbar is not None and not self.moving:
            Qf = S[-1, self._att] / np.linalg.norm(S[-1, self._att])
            rec["final_eta"] = float(self.Qbar @ Qf)    # scalar part of Qbar^-1 Q
        rec["status"] = status
        rec["converged"] = bool(error is None and status == "completed"
                                and rec["final_position_error_m"] < POSITION_TOL
                                and rec["final_attitude_error_rad"] < ATTITUDE_TOL)
        if error is not None:
            rec["reason"] = f"raised at t = {rec['t_end_s']:.6g} s: {error}"
        elif status == "diverged":
            rec["reason"] = f"diverged at t = {rec['t_end_s']:.6g} s: {why}"
        elif status == "stopped":
            rec["reason"] = f"stopped at t = {rec['t_end_s']:.6g} s of {T:g} s: {why}"
        elif not rec["converged"]:
            rec["reason"] = (f"not converged after {T:g} s: "
                             f"|x - {'x_d(T)' if self.moving else 'xbar'}| = "
                             f"{rec['final_position_error_m']:.3g} m (tol {POSITION_TOL:g}), "
                             f"attitude error {rec['final_attitude_error_rad']:.3g} rad "
                             f"(tol {ATTITUDE_TOL:g})")
        else:
            rec["reason"] = None
        rec["wall_s"] = time.perf_counter() - wall0
        if keep_trajectory:
            rec["trajectory"] = {"t": t, "state": S}
        return rec
