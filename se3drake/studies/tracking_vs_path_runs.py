"""The runs of the tracking-versus-path study: the circle set, the tracking and path series
and the disturbed path runs.
"""

from __future__ import annotations

import copy
import math
import sys
from dataclasses import dataclass, field
from typing import Dict, Optional

import numpy as np

from se3drake.core._system import ieee_arithmetic
from se3drake.blocks.environment.disturbances import WrenchPulse, add_disturbance
from se3drake.blocks.estimation.sensors import seed_random_sources
from se3drake.blocks.path_following.law import ManifoldMap
from se3drake.blocks.path_following.paths import acceleration_bound
from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant
from se3drake.core.geometry import euler_to_rotation
from se3drake.core.limits import check_duration
from se3drake.loops.path_following_loop import build_path_following_loop, set_loop_state
from se3drake.run.compiled import compile_loop
from se3drake.run.compiled_build import CompileError
from se3drake.run.path_run import (
    PathRunResult,
    path_scenario_key,
    run_path_scenario,
    summarize_path,
)
from se3drake.run.simulate import check_backend, run
from se3drake.scenarios.tracking import reference_positions
from se3drake.run.summary import summarize
from se3drake.scenarios.path import initial_chi, make_law


# -- the circle as a set ---------------------------------------------------------------

@dataclass(frozen=True)
class CircleSet:
    """The horizontal circle both loops fly, and the sense of travel along it.

    ``direction``: +1 when the travel turns positively about e3 (angle th =
    atan2(x2 - c2, x1 - c1) increasing), -1 otherwise (the files' case)."""
    center: tuple
    radius: float
    height: float
    speed: float
    direction: float

    def horizontal(self, x):
        x = np.atleast_2d(np.asarray(x, dtype=float))
        return x[:, 0] - self.center[0], x[:, 1] - self.center[1]

    def distance(self, x):
        """Distance (m) from each x (N, 3) to the circle as a set of points."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        dx, dy = self.horizontal(x)
        return np.hypot(np.hypot(dx, dy) - self.radius, x[:, 2] - self.height)

    def angle(self, x):
        dx, dy = self.horizontal(x)
        return np.arctan2(dy, dx)

    def along_speed(self, x, v):
        """The velocity's component along the tangent in the direction of travel (m/s)."""
        dx, dy = self.horizontal(x)
        v = np.atleast_2d(np.asarray(v, dtype=float))
        rho = np.hypot(dx, dy)
        with np.errstate(all="ignore"):
            return self.direction * (dx * v[:, 1] - dy * v[:, 0]) / rho

    def outward(self, x):
        """The outward radial unit vector (3,) at x (horizontal)."""
        dx, dy = self.horizontal(x)
        rho = float(np.hypot(dx[0], dy[0]))
        return np.array([dx[0] / rho, dy[0] / rho, 0.0])

    def behind(self, x, theta_ahead):
        """Arc length (m) by which x is behind the angle ``theta_ahead`` along the
        direction of travel (negative: ahead), the angle wrapped to (-pi, pi]."""
        d = self.direction * (np.asarray(theta_ahead, dtype=float) - self.angle(x))
        return self.radius * np.angle(np.exp(1j * d))


def circle_of(path_scenario, tracking_scenario) -> CircleSet:
    """The circle of both files, checked to be the same (centre, radius, height, speed,
    sense of travel); a ValueError says what differs."""
    p = path_scenario.path
    ref = tracking_scenario.reference.check()
    if type(p).__name__ != "HorizontalCircle" or type(ref).__name__ != "Circle":
        raise ValueError(f"tracking_vs_path: expected a HorizontalCircle path and a Circle "
                         f"reference, got {type(p).__name__} and {type(ref).__name__}")
    if p.alpha_expr is not None:
        raise ValueError("tracking_vs_path: the path's speed must be a constant (no alpha_expr)")
    pairs = {"center x1": (p.center[0], ref.center[0]), "center x2": (p.center[1], ref.center[1]),
             "height": (p.height, ref.center[2]), "radius": (p.radius, ref.radius),
             "speed": (abs(p.speed), abs(ref.radius * ref.angular_rate))}
    for what, (a, b) in pairs.items():
        if abs(a - b) > 1e-9 * max(1.0, abs(a)):
            raise ValueError(f"tracking_vs_path: the two files fly different circles: "
                             f"{what} {a:g} (path) vs {b:g} (reference)")
    # Table 3.1's h3 = (v1 x2 - v2 x1) / rho - alpha: alpha > 0 travels with th decreasing.
    path_direction = -1.0 if p.speed > 0 else 1.0
    ref_direction = float(np.sign(ref.angular_rate))
    if path_direction != ref_direction:
        raise ValueError("tracking_vs_path: the reference point turns the other way round "
                         "the circle from the path-following loop")
    return CircleSet((float(p.center[0]), float(p.center[1])), float(p.radius),
                     float(p.height), float(abs(p.speed)), path_direction)


# -- runs ------------------------------------------------------------------------------

@dataclass
class Series:
    """One run, reduced to what the study compares (arrays over the log times)."""
    key: str
    loop: str                     # "path following" | "tracking"
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    distance: np.ndarray          # to the circle as a set (m)
    speed_error: np.ndarray       # |v| - speed (m/s)
    along_speed_error: np.ndarray  # tangential speed in the direction of travel - speed
    reference_distance: Optional[np.ndarray] = None  # tracking: |x - x_d(t)| (m)
    lag: Optional[np.ndarray] = None                 # tracking: arc behind x_d(t) (m)
    pulse: Optional[WrenchPulse] = None
    status: str = "completed"
    status_reason: Optional[str] = None
    steps: int = 0
    backend: str = ""
    summary: Dict = field(default_factory=dict)

    def at(self, time):
        """Position (3,) at ``time`` (linear interpolation of the log)."""
        return np.array([np.interp(time, self.t, self.x[:, i]) for i in range(3)])


def _series(key, loop, t, x, v, circle: CircleSet, scenario=None, **kw) -> Series:
    t, x, v = np.asarray(t, float), np.asarray(x, float), np.asarray(v, float)
    s = Series(key, loop, t, x, v, circle.distance(x),
               np.linalg.norm(v, axis=1) - circle.speed,
               circle.along_speed(x, v) - circle.speed, **kw)
    if scenario is not None and scenario.reference is not None:
        xd = reference_positions(scenario, t)
        s.reference_distance = np.linalg.norm(x - xd, axis=1)
        s.lag = circle.behind(x, circle.angle(xd))
    return s


def _check_ended(s: Series, stream):
    if s.status != "completed":
        stream.write(f"tracking_vs_path: run {s.key} ended early ({s.status}): "
                     f"{s.status_reason}\n")


def tracking_series(key, scenario, circle, duration, backend="compiled", pulse=None,
                    initial=None, stream=None) -> Series:
    """Run the tracking scenario (``se3drake.run.simulate.run``, partial) with an optional
    pulse in ``scenario.disturbance`` and an optional initial state ``initial`` =
    (x, v, R, Omega); returns its Series."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    sc = copy.deepcopy(scenario)
    sc.disturbance = pulse
    if initial is not None:
        x0, v0, R0, w0 = initial
        sc.initial.position = [float(c) for c in x0]
        sc.initial.velocity = [float(c) for c in v0]
        sc.initial.attitude = np.asarray(R0, dtype=float).tolist()
        sc.initial.angular_velocity = [float(c) for c in w0]
        sc.initial.quaternion = None
    res = run(sc, duration=duration, progress=False, stream=stream, backend=backend,
              partial=True)
    s = _series(key, "tracking", res.t, res.x, res.v, circle, scenario=sc, pulse=pulse,
                status=res.status, status_reason=res.status_reason, steps=int(res.steps),
                backend=res.backend, summary=summarize(res))
    _check_ended(s, stream)
    return s


def _path_from_result(key, res, circle, pulse, stream) -> Series:
    X = res.state
    s = _series(key, "path following", res.t, X[:, 0:3], X[:, 3:6], circle, pulse=pulse,
                status=res.status, status_reason=res.status_reason, steps=int(res.steps),
                backend=res.backend, summary=summarize_path(res))
    _check_ended(s, stream)
    return s


def path_series(key, path_scenario, circle, duration, backend="compiled", pulse=None,
                chi0=None, stream=None) -> Series:
    """Run the path-following scenario: without a pulse through
    :func:`se3drake.run.path_run.run_path_scenario` (partial; ``chi0`` the 14-vector
    initial state, default the file's); with one through :func:`run_path_with_disturbance`."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    sc = copy.deepcopy(path_scenario)
    if chi0 is not None:
        _set_path_initial(sc, chi0)
    if pulse is None:
        res = run_path_scenario(sc, duration=duration, stream=stream, backend=backend,
                                partial=True, progress=False)
    else:
        res = run_path_with_disturbance(sc, pulse, duration=duration, backend=backend)
    return _path_from_result(key, res, circle, pulse, stream)


def _set_path_initial(sc, chi0):
    chi0 = np.asarray(chi0, dtype=float)
    ic = sc.initial
    ic.position, ic.velocity = chi0[0:3].tolist(), chi0[3:6].tolist()
    ic.euler, ic.angular_velocity = chi0[6:9].tolist(), chi0[9:12].tolist()
    ic.zeta, ic.zeta_dot = float(chi0[12]), float(chi0[13])


@ieee_arithmetic
def run_path_with_disturbance(sc, disturbance=None, duration=None, backend="compiled"):
    """A path-following scenario run with a disturbance wrench into the plant.

    The loop is :func:`se3drake.loops.path_following_loop.build_path_following_loop` on a builder
    of ours, plus :func:`se3drake.blocks.environment.disturbances.add_disturbance` (a
    :class:`~se3drake.blocks.environment.disturbances.WrenchPulse` or a RandomWrench) on the plant's
    ``disturbance`` input; the integrator, accuracy, logging and initial state are the
    scenario's, as in :func:`se3drake.run.path_run.run_path_scenario` (one
    ``AdvanceTo``; an error during the run ends it with ``status`` ``stopped`` and
    what was logged is kept).  Returns a :class:`~se3drake.run.path_run.PathRunResult`.
    """
    import time

    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
    from pydrake.systems.framework import DiagramBuilder

    law = make_law(sc)
    v, sim = sc.vehicle, sc.simulation
    backend = check_backend(backend or sim.backend)
    T = check_duration(float(sim.duration if duration is None else duration), "duration")
    sources_box = []

    def make(builder):
        plant = VehiclePlant(mass=v.mass, inertia=np.asarray(v.inertia), gravity=v.gravity,
                             representation="euler")
        loop = build_path_following_loop(plant, law, log_period=sim.log_period,
                                         builder=builder)
        if disturbance is not None:
            port, sources = add_disturbance(builder, plant, disturbance, connect=False)
            builder.Connect(port, plant.GetInputPort("disturbance"))
            sources_box[:] = sources
        return loop

    chi0 = initial_chi(sc)
    if backend == "compiled":
        try:
            cl = compile_loop(make, key=path_scenario_key(sc) + f"\ndisturbance: {disturbance!r}\n")
        except CompileError as e:
            sys.stderr.write(f"se3drake: {e}; running the diagram backend instead\n")
            backend = "diagram"
    if backend == "compiled":
        loop, diagram = cl.handle, cl.diagram
    else:
        b = DiagramBuilder()
        loop = make(b)
        diagram = b.Build()
    simulator = Simulator(diagram)
    ResetIntegratorFromFlags(simulator, sim.integrator, sim.max_step)
    try:
        simulator.get_mutable_integrator().set_target_accuracy(sim.accuracy)
    except RuntimeError:
        pass
    ctx = simulator.get_mutable_context()
    if backend == "compiled":
        rctx = cl.reference_diagram.CreateDefaultContext()
        set_loop_state(cl.reference, rctx, chi0)
        cl.set_state_from(rctx, ctx)
    else:
        set_loop_state(loop, ctx, chi0)
    seed_random_sources(sources_box, ctx)      # a RandomWrench's source (kept by both)
    status, reason = "completed", None
    t0 = time.perf_counter()
    try:
        simulator.Initialize()
        simulator.AdvanceTo(T)
    except Exception as e:  # noqa: BLE001 - a callback raised inside the integration
        status, reason = "stopped", (f"{type(e).__name__}: {' '.join(str(e).split())} "
                                     f"(at t = {ctx.get_time():.6g} s)")
    wall = time.perf_counter() - t0
    S = loop.loggers["state"].FindLog(ctx)
    t, X = S.sample_times(), S.data().T
    U = loop.loggers["control"].FindLog(ctx).data().T
    H = loop.loggers["outputs"].FindLog(ctx).data().T
    n = min(len(t), len(U), len(H))
    with np.errstate(all="ignore"):
        zd = np.gradient(U[:n, 0], t[:n]) if n > 1 else np.zeros(n)
    res = PathRunResult(sc, law, t[:n], X[:n], U[:n], H[:n], zd, wall,
                        simulator.get_integrator().get_num_steps_taken(),
                        acceleration_bound(law.path, v.gravity), requested_duration=T,
                        backend=backend)
    res.status, res.status_reason = status, reason
    return res


def radial_pulse(twin: Series, circle: CircleSet, start, duration, force) -> WrenchPulse:
    """``force`` N along the outward radial direction at the undisturbed twin's position
    at ``start``, constant in the inertial frame during ``[start, start + duration)``."""
    f = float(force) * circle.outward(twin.at(start))
    return WrenchPulse(force=f.tolist(), torque=[0.0, 0.0, 0.0], start=float(start),
                       duration=float(duration))


def on_path_start(path_scenario, circle: CircleSet, tracking_scenario, lag_deg):
    """The state of Gamma* over the point of the circle ``lag_deg`` degrees behind the
    reference point's start: (chi0 (14,) for the path-following loop, (x, v, R, Omega)
    for the tracking loop)."""
    law = make_law(path_scenario)
    ref = tracking_scenario.reference.check()
    th = float(ref.phase) - circle.direction * math.radians(lag_deg)
    x = np.array([circle.center[0] + circle.radius * math.cos(th),
                  circle.center[1] + circle.radius * math.sin(th), circle.height])
    v = path_scenario.vehicle
    chi = ManifoldMap(law.path, mass=v.mass, gravity=v.gravity)(x)
    sp = float(circle.along_speed(chi[0:3], chi[3:6])[0])
    if abs(sp - circle.speed) > 1e-6 * circle.speed:
        raise ValueError(f"tracking_vs_path: the manifold's velocity runs {sp:g} m/s along "
                         f"the direction of travel, expected {circle.speed:g}")
    return chi, (chi[0:3], chi[3:6], euler_to_rotation(chi[6:9]), chi[9:12])
