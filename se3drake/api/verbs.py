"""One function per verb of the ``se3drake`` command, for Python (python-control style:
the scenario or loop first, then keyword options), each returning a result object
(:mod:`se3drake.api.results`) with the data and ``write(folder)``, which writes what the
command writes.

    import se3drake as s
    res = s.simulate("diagrams/thesis/fig5_2_rotation_upside_down.yaml", duration=5)
    res.x[-1], res.summary["final_position_error_m"]
    res.write("out")                                 # as `se3drake simulate ... --out out`
    s.linearize(res.raw.scenario).eigenvalues        # complex, on the manifold

A scenario is a path (any kind of scenario file: :func:`se3drake.api.kinds.load_any`),
None (the embedded default, thesis Figure 5.2) or a loaded scenario
(:func:`load_scenario`); :func:`simulate` and :func:`linearize` also take a
:class:`~se3drake.loops.position_loop.PositionLoop` built in Python with
:func:`se3drake.build_position_loop`.  Every kind goes through the one table of kinds,
:data:`se3drake.api.kinds.KINDS`.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import sys
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

import numpy as np
from pydrake.systems.analysis import Simulator

from se3drake.api.kinds import kind_of, kind_of_file, load_any
from se3drake.api.results import (CompareResult, DelayMarginResult, LinearizationResult,
                                  MonteCarloResult, RobustnessResult, SimulationResult,
                                  TuneResult)
from se3drake.blocks.estimation.complementary_filter import ComplementaryFilterSystem
from se3drake.blocks.vehicle.actuator import hover_control
from se3drake.core.geometry import euler_to_rotation
from se3drake.core.limits import check_duration
from se3drake.loops.position_loop import PositionLoop
from se3drake.run.batch import SIMULATE_STEPPERS, check_stepper
from se3drake.run.compiled_run import fallback_notice
from se3drake.run.simulate import configure_simulator
from se3drake.run.watch import RunWatch, advance, conclude
from se3drake.scenarios import library
from se3drake.scenarios.common import Simulation
from se3drake.scenarios.robustness import RobustnessSpec, with_overrides
from se3drake.scenarios.tracking import load_robustness
from se3drake.scenarios.tune import TuneSpec, parse_weights, read_tune
from se3drake.scenarios.validation import read_scenario_text
from se3drake.scenarios.vehicles import expand_vehicle, load_vehicle_file, vehicle_path
from se3drake.studies.compare import compare as _compare
from se3drake.studies.delay_margin import delay_margin_report, parse_scale_gains
from se3drake.studies.montecarlo import run_montecarlo
from se3drake.studies.montecarlo_comparisons import unwinding_comparison
from se3drake.studies.robustness import run_robustness
from se3drake.studies.stability import linearize_loop
from se3drake.studies.tune import tune as _tune

#: a loop built in Python runs this long when no duration is given (s).
DEFAULT_LOOP_DURATION = 10.0
#: the keys of ``initial`` (a loop's or a position scenario's initial state).
INITIAL_KEYS = ("position", "velocity", "attitude", "angular_velocity")


def _resolve(scenario, duration=None):
    """(kind, loaded scenario, path or None) of a path, None or a loaded scenario."""
    if scenario is None or isinstance(scenario, (str, os.PathLike)):
        kind, sc = load_any(scenario, duration=duration)
        return kind, sc, None if scenario is None else os.fspath(scenario)
    return kind_of(scenario), scenario, None


def _file(ref):
    """The file a scenario argument means: a file, or a shipped scenario's name, checked
    as :func:`se3drake.api.kinds.load_any` checks it
    (:func:`se3drake.scenarios.library.scenario_file`)."""
    return os.fspath(library.scenario_file(ref))


def _position(scenario, verb):
    """(scenario, path) of a position-loop scenario; the kind's error for another kind."""
    kind, sc, path = _resolve(scenario)
    if kind.name != "position":
        raise kind.not_for(verb, path or sc.name)
    return sc, path


def load_scenario(path=None):
    """Any kind of scenario file (position loop, path following, formation), loaded and
    validated: a path, or a shipped scenario's name (``"thesis/fig5_6_quaternion_upside_down"``,
    ``se3drake scenarios`` lists them); None: the embedded default (thesis Figure 5.2)."""
    return load_any(path)[1]


@dataclasses.dataclass(frozen=True)
class VehicleFile:
    """A vehicle file's numbers (``se3drake.load_vehicle``): ``mass`` (kg), ``inertia``
    (3x3, kg m^2), ``gravity`` (m/s^2), the ``actuator`` block of the file (its fields,
    e.g. the quadrotor's ``gamma``, ``b``, ``d``, ``max_motor_torque``) or None, with its
    tag in ``actuator_type`` (``"Quadrotor"``), its ``drag`` mapping or None, and the
    file's ``path``."""

    name: str
    path: str
    mass: float
    inertia: np.ndarray
    gravity: float
    actuator: Optional[Dict[str, Any]]
    actuator_type: Optional[str]
    drag: Optional[Dict[str, Any]]


def load_vehicle(name_or_path) -> VehicleFile:
    """A shipped vehicle by name (``"crazyflie"``, ``"hummingbird"``,
    ``"coaxial_table_6_1"``, ``"thesis_table_5_1"``: ``se3drake scenarios`` lists them;
    ``$SE3DRAKE_VEHICLES_DIR`` adds a folder of one's own) or a vehicle file's path,
    read and checked as ``vehicle: NAME`` in a scenario reads it."""
    ref = os.fspath(name_or_path)
    if ref.endswith((".yaml", ".yml")):        # a file: relative to its own folder
        base, ref = os.path.dirname(os.path.abspath(ref)), os.path.basename(ref)
    else:
        base = os.getcwd()
    path = vehicle_path(ref, base)
    doc = expand_vehicle({"vehicle": ref}, base_dir=base, include_drag=True)
    raw = load_vehicle_file(path)
    v = doc["vehicle"]
    act = raw.get("actuator")
    return VehicleFile(name=Path(path).stem, path=str(path), mass=float(v["mass"]),
                       inertia=np.array(v["inertia"], dtype=float),
                       gravity=float(v.get("gravity", 9.81)),
                       actuator=None if act is None else dict(act),
                       actuator_type=getattr(act, "tag", None),
                       drag=None if doc.get("drag") is None else dict(doc["drag"]))


def simulate(scenario_or_loop=None, duration: Optional[float] = None,
             backend: Optional[str] = None, *, initial: Optional[Dict[str, Any]] = None,
             progress: Optional[bool] = None,
             max_wall_time: Optional[float] = None,
             stepper: Optional[str] = None) -> SimulationResult:
    """Simulate a scenario (a path, None: the default, or a loaded scenario) or a
    :class:`~se3drake.loops.position_loop.PositionLoop` built in Python.

    Args:
        duration: simulated time (s; default: the scenario's, or 10 s for a loop).
        backend: ``compiled`` or ``diagram`` (scenarios; a loop runs its own diagram).
        initial: dict of ``position``, ``velocity``, ``attitude`` (3x3 R, or Q / Phi for
            a quaternion / Euler plant), ``angular_velocity``; the keys not given keep
            the scenario's (a loop: the plant's default, at rest at the origin, level).
        progress: show progress (default: when the run takes more than ~2 s).
        max_wall_time: wall-clock budget (s); a run past it ends with status ``stopped``.
        stepper: ``compiled`` (default: the compiled integrator, no Python per step; the
            same steps and numbers as Drake's Simulator) or ``drake`` (Drake's Simulator,
            the run watch as its monitor).  What the compiled integrator cannot run (noise
            sources or holds in the loop, an integrator other than runge_kutta3, the
            diagram backend, path-following and formation scenarios, a loop built in
            Python) runs on Drake's Simulator, with a one-line notice on stderr when
            ``stepper="compiled"`` was given.
    Returns:
        :class:`~se3drake.api.results.SimulationResult`; a run that ends early keeps what
        it logged, with ``status`` and ``summary["status_reason"]`` saying why.
    """
    if isinstance(scenario_or_loop, PositionLoop):
        if backend is not None:
            raise ValueError("simulate: backend applies to scenarios; a loop built in "
                             "Python runs its own diagram")
        if check_stepper(stepper, SIMULATE_STEPPERS) != "drake" and stepper is not None:
            sys.stderr.write(fallback_notice("a loop built in Python runs its own diagram"))
        return _simulate_loop(scenario_or_loop, duration, initial, progress, max_wall_time)
    kind, sc, path = _resolve(scenario_or_loop, duration)
    if initial is not None:
        if kind.name != "position":
            raise ValueError(f"simulate: initial= applies to position loops, not to a "
                             f"{kind.name} scenario")
        sc = copy.deepcopy(sc)
        for key, value in _initial(initial).items():
            setattr(sc.initial, key, np.asarray(value, dtype=float).tolist())
        sc.initial.quaternion = None if "attitude" in initial else sc.initial.quaternion
    res = kind.run(sc, duration=duration, backend=backend, max_wall_time=max_wall_time,
                   progress=progress, partial=True, stepper=stepper)
    summary = kind.summarize(res)
    t, x, v, R, Omega, u = _arrays(res)
    return SimulationResult(t, x, v, R, Omega, u, summary, res.status, kind.name, res)


def _initial(initial):
    unknown = sorted(set(initial) - set(INITIAL_KEYS))
    if unknown:
        raise ValueError(f"simulate: initial has unknown keys {unknown} (give "
                         f"{', '.join(INITIAL_KEYS)})")
    return dict(initial)


def _arrays(res):
    """(t, x, v, R, Omega, u) of a run result of any kind."""
    if hasattr(res, "Omega"):                         # the position loop's RunResult
        return res.t, res.x, res.v, res.R, res.Omega, res.u
    if hasattr(res, "w"):                             # a formation: (K, N, ...) per vehicle
        return res.t, res.x, res.v, res.R, res.w, res.u
    S = np.asarray(res.state)                         # path following: (x, v, Phi, Omega)
    R = np.array([euler_to_rotation(s[6:9]) for s in S]).reshape(-1, 3, 3)
    return res.t, S[:, 0:3], S[:, 3:6], R, S[:, 9:12], res.u


def _simulate_loop(loop, duration, initial, progress, max_wall_time):
    if loop.diagram is None:
        raise ValueError("simulate: the loop has no diagram (built into a caller's "
                         "builder); build it with build_position_loop(...) alone")
    if "state" not in loop.loggers or "control" not in loop.loggers:
        raise ValueError("simulate: the loop logs no state and control; build it with "
                         "build_position_loop(..., log=True)")
    T = check_duration(DEFAULT_LOOP_DURATION if duration is None else float(duration),
                       "duration")
    settings = Simulation()
    simulator = configure_simulator(Simulator(loop.diagram), settings)
    ctx = simulator.get_mutable_context()
    loop.seed_random_sources(ctx)
    plant = loop.plant
    pctx = plant.GetMyContextFromRoot(ctx)
    if initial is not None:
        plant.set_state(pctx, **_initial(initial))
    x_initial = pctx.get_continuous_state_vector().CopyToVector()
    act = loop.actuator
    if act is not None and act.n_state:               # rotor speeds etc. at hover
        act.set_actuator_state(act.GetMyContextFromRoot(ctx), np.asarray(
            act.model.equilibrium_state(hover_control(plant.mass, plant.gravity)), float))
    if isinstance(loop.estimator, ComplementaryFilterSystem):    # R_hat(0) = R(0)
        loop.estimator.set_estimate(loop.estimator.GetMyContextFromRoot(ctx),
                                    plant.rotation_from_state(x_initial), np.zeros(3))
    xbar = np.asarray(getattr(loop.translational, "target_position", np.zeros(3)), float)

    def plant_state(c):
        return plant.GetMyContextFromRoot(c).get_continuous_state_vector().CopyToVector()

    watch = RunWatch(T, position=lambda c: plant_state(c)[0:3], target=lambda t: xbar,
                     x0=x_initial[0:3], divergence_factor=settings.divergence_factor,
                     stop_on_divergence=settings.stop_on_divergence,
                     max_wall_time=(settings.max_wall_time if max_wall_time is None
                                    else max_wall_time),
                     max_steps=settings.max_steps, progress=progress,
                     max_log_memory=settings.max_log_memory)
    failure = advance(simulator, T, watch, plant_state, chunks=100)
    status, reason, _ = conclude(failure, watch, True)
    slog = loop.loggers["state"].FindLog(ctx)
    ulog = loop.loggers["control"].FindLog(ctx)
    t, S, U = slog.sample_times(), slog.data().T, ulog.data().T
    n = min(len(t), U.shape[0])
    t, S, U = t[:n], S[:n], U[:n]
    R = np.array([plant.rotation_from_state(s) for s in S]).reshape(-1, 3, 3)
    na = plant.num_states - 9
    err = np.linalg.norm(S[:, 0:3] - xbar, axis=1)
    summary = {
        "status": status, "status_reason": reason,
        "duration_s": float(t[-1]) if n else 0.0, "requested_duration_s": T,
        "target_position": xbar.tolist(),
        "final_position": S[-1, 0:3].tolist() if n else None,
        "final_position_error_m": float(err[-1]) if n else None,
        "max_position_error_m": float(err.max()) if n else None,
        "max_thrust_N": float(np.max(U[:, 0])) if n else None,
        "max_torque_Nm": float(np.max(np.linalg.norm(U[:, 1:4], axis=1))) if n else None,
        "wall_time_s": float(watch.wall),
        "steps": int(simulator.get_integrator().get_num_steps_taken()),
    }
    return SimulationResult(t, S[:, 0:3], S[:, 3:6], R, S[:, 6 + na:9 + na], U, summary,
                            status, "loop", loop)


def linearize(scenario_or_loop=None) -> LinearizationResult:
    """The closed loop linearised at hover on the state manifold (``se3drake
    linearize``): a scenario of any kind the kind analyses, or a PositionLoop built in
    Python (at its target: :func:`se3drake.studies.stability.linearize_loop`)."""
    if isinstance(scenario_or_loop, PositionLoop):
        return LinearizationResult.from_report(linearize_loop(scenario_or_loop))
    kind, sc, path = _resolve(scenario_or_loop)
    return LinearizationResult.from_report(kind.linearize(sc, path))


def compare(paths: Sequence, *, own_initial: bool = False, duration: Optional[float] = None,
            backend: Optional[str] = None,
            max_wall_time: Optional[float] = None) -> CompareResult:
    """Run scenario files from the first one's initial condition and goal (unless
    ``own_initial``) and tabulate settling, errors, tilt and effort (``se3drake
    compare``)."""
    paths = [os.fspath(p) for p in paths]
    if not paths:
        raise ValueError("compare: give at least one scenario file")
    if duration is not None:
        check_duration(duration, "duration")
    files = [_file(p) for p in paths]                 # a file or a shipped name
    rows, runs, first = _compare(files, own_initial=own_initial, duration=duration,
                                 backend=backend, max_wall_time=max_wall_time)
    return CompareResult(rows, runs, first, paths)


def delay_margin(scenario, *, scale_gains=None, max_delay: Optional[float] = None,
                 simulate: bool = True) -> DelayMarginResult:
    """The largest stable delay of a position loop with ``sample_and_hold:`` (``se3drake
    delay-margin``).  ``scale_gains``: ``"tracker.KR=0.5,1,2"`` or ``(field, factors)``:
    the margin per factor; ``simulate``: the simulation cross-check."""
    sc, _ = _position(scenario, "delay-margin")
    if isinstance(scale_gains, str):
        scale_gains = parse_scale_gains(scale_gains, sc)
    elif scale_gains is not None:
        name, factors = scale_gains
        scale_gains = parse_scale_gains(f"{name}=" + ",".join(f"{float(f)!r}"
                                                              for f in factors), sc)
    if max_delay is not None and not (np.isfinite(max_delay) and max_delay > 0):
        raise ValueError(f"delay_margin: max_delay must be a finite number > 0 (s), got "
                         f"{max_delay!r}")
    return DelayMarginResult(delay_margin_report(sc, scale_gains=scale_gains,
                                                 max_delay=max_delay, simulate=simulate))


def monte_carlo(scenario, samples: int, *, seed: int = 0, workers: Optional[int] = 1,
                duration: Optional[float] = None, position_range: Optional[float] = None,
                velocity_range: Optional[float] = None, rate_range: Optional[float] = None,
                backend: Optional[str] = None, max_wall_time: Optional[float] = None,
                progress: Optional[bool] = None,
                compare_unwinding: bool = False,
                stepper: Optional[str] = None) -> MonteCarloResult:
    """Almost-global stability by Monte Carlo (``se3drake montecarlo``): ``samples``
    random initial states (x in target +- position_range per axis, v, Omega likewise),
    ``workers`` processes (1: in-process; None: the CPUs)."""
    sc, path = _position(scenario, "montecarlo")
    ranges = {k: float(v) for k, v in (("position_range", position_range),
                                        ("velocity_range", velocity_range),
                                        ("rate_range", rate_range)) if v is not None}
    res = run_montecarlo(sc, int(samples), int(seed), workers=workers, duration=duration,
                         backend=backend, max_wall_time=max_wall_time, progress=progress,
                         scenario_file=path, partial=True, stepper=stepper, **ranges)
    unw = None
    if compare_unwinding and res["status"] == "completed":
        unw = unwinding_comparison(sc)
    return MonteCarloResult(res, sc, unw)


def robustness(scenario, samples: int, *, seed: int = 0, vary=None,
               tolerance: Optional[float] = None, settle_by: Optional[float] = None,
               spec: Optional[RobustnessSpec] = None, workers: Optional[int] = 1,
               duration: Optional[float] = None, random_attitude: bool = False,
               backend: Optional[str] = None, max_wall_time: Optional[float] = None,
               progress: Optional[bool] = None,
               stepper: Optional[str] = None) -> RobustnessResult:
    """Convergence over sampled mass, inertia, wind, drag and gyro bias (``se3drake
    robustness``).  The ranges: ``spec``, else the file's ``robustness:`` key, each
    overridden by ``vary`` (``["mass_scale=0.8,1.2", "wind_speed=off"]``)."""
    if scenario is None or isinstance(scenario, (str, os.PathLike)):
        sc, file_spec = load_robustness(None if scenario is None else _file(scenario))
        path = None if scenario is None else os.fspath(scenario)
    else:
        sc, file_spec, path = _position(scenario, "robustness")[0], RobustnessSpec(), None
    spec = with_overrides(file_spec if spec is None else spec, vary, tolerance, settle_by)
    if backend is not None:
        sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation,
                                                                    backend=backend))
    res = run_robustness(sc, spec, int(samples), int(seed), workers=workers,
                         duration=duration, random_attitude=random_attitude,
                         max_wall_time=max_wall_time, partial=True, progress=progress,
                         scenario_file=path, stepper=stepper)
    return RobustnessResult(res, sc, spec)


def tune(scenario, *, spec: Optional[TuneSpec] = None, free: Optional[Sequence[str]] = None,
         weights: Optional[str] = None, progress: Optional[bool] = True, callback=None,
         integrator=None, **options) -> TuneResult:
    """Gains that minimise a cost over a set of runs inside the laws' conditions
    (``se3drake tune``, :mod:`se3drake.studies.tune`).  The settings: ``spec``, else the
    file's ``tune:`` key (defaults without one), with ``free`` (gain names),
    ``weights`` (``"position=1,torque=0.01"``) and any other
    :class:`~se3drake.scenarios.tune.TuneSpec` field as a keyword (``samples=8``,
    ``iterations=20``, ``workers=2``, ...) over it; the file's ``robustness:`` ranges
    are drawn from with ``robustness=True``."""
    text, source = None, None
    if scenario is None or isinstance(scenario, (str, os.PathLike)):
        path = None if scenario is None else _file(scenario)
        kind = kind_of_file(path)
        if kind.name != "position":
            raise kind.not_for("tune", path)
        sc, rspec = load_robustness(path)
        file_spec = read_tune(path) if path is not None else TuneSpec()
        text = read_scenario_text(path) if path is not None else None
        source = None if scenario is None else os.fspath(scenario)
    else:
        sc, rspec = _position(scenario, "tune")[0], RobustnessSpec()
        file_spec = TuneSpec()
    base = file_spec if spec is None else spec
    unknown = sorted(set(options) - {f.name for f in dataclasses.fields(TuneSpec)})
    if unknown:
        raise TypeError(f"tune: unknown option(s) {', '.join(unknown)}")
    if free is not None:
        options["free"] = list(free)
    base = parse_weights(weights, dataclasses.replace(base, **options).check())
    res = _tune(sc, base, robustness=rspec, integrator=integrator, progress=progress,
                callback=callback)
    res["source"] = source
    return TuneResult(res, base, text)


__all__ = ["load_scenario", "simulate", "linearize", "compare", "delay_margin",
           "monte_carlo", "robustness", "tune"]
