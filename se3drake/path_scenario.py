"""Path-following scenarios (thesis Section 3.3): schema, run, CSV, summary, plots.

A scenario file has a top-level ``path:`` key (that is how ``se3drake simulate``
tells it from a position-loop scenario)::

    name: fig3_4_path_circle_alpha3
    vehicle: {mass: 2.0, inertia: [1.2416, 1.2416, 1.2416], gravity: 9.81}
    path: !HorizontalCircle {radius: 10.0, height: 20.0, speed: 3.0, yaw: 0.0}
    poles: {path: [-1, -1.5, -2, -2.5], speed: [-1, -1.5, -2], yaw: [-2, -3]}
    initial: {position: [0, 10, 20], velocity: [-1, 0, 0], euler: [0.3927, 0.3927, 1.5708],
              angular_velocity: [0, 0, 0], zeta: 19.62, zeta_dot: 0}
    simulation: {duration: 60.0, integrator: runge_kutta3, accuracy: 1.0e-6, max_step: 0.1}

Speed and yaw may also be profiles of the position, written as expressions
(:func:`se3drake.paths.expression_profile`: numbers, ``x1 x2 x3``, ``pi``,
``+ - * / **``, unary minus, ``sin cos tan exp sqrt atan2 tanh abs``; parsed with
``ast``, never ``eval``-ed)::

    path: !HorizontalCircle {radius: 10.0, height: 20.0,
                             alpha_expr: "3 + 0.5*sin(atan2(x2, x1))", beta_expr: "0.1*x1"}

``alpha_expr`` replaces ``speed`` and ``beta_expr`` replaces ``yaw`` (giving an
expression together with a non-default number is an error).

trajectory.csv columns: t, x1..x3, v1..v3, R11..R33, w1..w3, u1..u4 (u1 = zeta, the
thrust), phi, theta, psi, zeta, zeta_dot, h1, h2 (path), h3 (speed error along C:
mu . v - alpha), h4 (yaw error psi - beta).

Reliability (issue 11), as for the position loop: :func:`load_path_scenario` reads
the file with :func:`se3drake.validation.read_scenario_text` (a folder, an empty or
comments-only file, non-UTF-8 text, a key given twice), locates a schema error
(unknown key, wrong type) at its key path, and runs :func:`validate_path_scenario`
(every number finite, mass and gravity > 0, a physically possible inertia, strictly
negative poles of the right counts, the path's parameters in range, the expression
profiles parsed, the run settings) before anything is built; every failure is an
:class:`~se3drake.errors.InputError` naming the file, the key path and the value.
:func:`run_path_scenario` runs under a :class:`~se3drake.watch.RunWatch` (wall-clock
and step budgets, divergence of the distance to C past ``divergence_factor *
max(initial distance to C, 1 m)``, progress); with ``partial=True`` an error raised
during the run (a singular configuration, a division by zero or an overflow in a
profile, a failing callback), divergence, a budget or Ctrl-C end the run with
``status`` ``stopped``, ``diverged`` or ``interrupted`` and the reason, and what was
logged is kept.  :func:`simulate_command` is ``se3drake simulate`` for these files.
"""



import dataclasses
import math
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from ._system import SingularConfigurationError, describe_state
from .errors import InputError
from .geometry import euler_to_rotation
from .path_following import (DEFAULT_POLES, MIN_COS, MIN_ZETA_RATIO, RELATIVE_DEGREE,
                             PathFollowingLaw, build_path_following_loop, set_loop_state)
from .paths import (ProfileExpressionError, acceleration_bound, ellipse, expression_profile,
                    horizontal_circle, tilted_circle)
from .scenario import Simulation
from .vehicle_plant import VehiclePlant


def _profiles(spec):
    """(alpha, beta) of a path block: the numbers ``speed``, ``yaw`` or the expression
    profiles ``alpha_expr``, ``beta_expr``."""
    tag = type(spec).__name__
    defaults = {f.name: f.default for f in dataclasses.fields(spec)}
    out = []
    for num, ex in (("speed", "alpha_expr"), ("yaw", "beta_expr")):
        text = getattr(spec, ex)
        if text is None:
            out.append(getattr(spec, num))
            continue
        if getattr(spec, num) != defaults[num]:
            raise ProfileExpressionError(
                f"path (!{tag}): give either {num} ({getattr(spec, num)!r}) or {ex} "
                f"({text!r}), not both")
        out.append(expression_profile(text, key=f"path (!{tag}).{ex}"))
    return out


@dataclass
class HorizontalCircle:
    radius: float = 10.0
    height: float = 20.0
    center: List[float] = field(default_factory=lambda: [0.0, 0.0])
    speed: float = 3.0
    yaw: float = 0.0
    alpha_expr: Optional[str] = None
    beta_expr: Optional[str] = None

    def make(self):
        return horizontal_circle(self.radius, self.height, self.center, *_profiles(self))


@dataclass
class TiltedCircle:
    radius: float = 10.0
    center: List[float] = field(default_factory=lambda: [0.0, 0.0, 20.0])
    normal: List[float] = field(default_factory=lambda: [0.3, 0.0, 1.0])
    speed: float = 3.0
    yaw: float = 0.0
    alpha_expr: Optional[str] = None
    beta_expr: Optional[str] = None

    def make(self):
        return tilted_circle(self.radius, self.center, self.normal, *_profiles(self))


@dataclass
class Ellipse:
    a: float = 12.0
    b: float = 8.0
    height: float = 20.0
    center: List[float] = field(default_factory=lambda: [0.0, 0.0])
    speed: float = 3.0
    yaw: float = 0.0
    alpha_expr: Optional[str] = None
    beta_expr: Optional[str] = None

    def make(self):
        return ellipse(self.a, self.b, self.height, self.center, *_profiles(self))


@dataclass
class PathVehicle:
    mass: float = 2.0
    inertia: List[float] = field(default_factory=lambda: [1.2416, 1.2416, 1.2416])
    gravity: float = 9.81


@dataclass
class Poles:
    path: List[float] = field(default_factory=lambda: list(DEFAULT_POLES["path"]))
    speed: List[float] = field(default_factory=lambda: list(DEFAULT_POLES["speed"]))
    yaw: List[float] = field(default_factory=lambda: list(DEFAULT_POLES["yaw"]))


@dataclass
class PathInitial:
    position: List[float] = field(default_factory=lambda: [0.0, 10.0, 20.0])
    velocity: List[float] = field(default_factory=lambda: [-1.0, 0.0, 0.0])
    euler: List[float] = field(default_factory=lambda: [np.pi / 8, np.pi / 8, np.pi / 2])
    angular_velocity: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    zeta: Optional[float] = None          # default m g
    zeta_dot: float = 0.0


@dataclass
class PathScenario:
    name: str = "path_following"
    description: str = ""
    vehicle: PathVehicle = field(default_factory=PathVehicle)
    path: typing.Union[HorizontalCircle, TiltedCircle, Ellipse] = field(
        default_factory=HorizontalCircle)
    poles: Poles = field(default_factory=Poles)
    initial: PathInitial = field(default_factory=PathInitial)
    simulation: Simulation = field(
        default_factory=lambda: Simulation(duration=60.0, accuracy=1.0e-6))


def is_path_scenario_text(text: str) -> bool:
    """True when the YAML text has a top-level ``path`` key and is not a formation
    (block or flow style: :func:`se3drake.kinds.scenario_kind`)."""
    from .kinds import scenario_kind
    return scenario_kind(text) == "path"


class PathScenarioError(InputError):
    """A path scenario file that does not fit the schema, or whose values break a
    condition (exit code 2); the message names the file, the key path and the value."""


#: the pole lists: key, count (the relative degree of the chain) and the outputs placed.
POLE_CHAINS = (("path", RELATIVE_DEGREE[0], "path outputs h1, h2"),
               ("speed", RELATIVE_DEGREE[2], "speed error h3"),
               ("yaw", RELATIVE_DEGREE[3], "yaw error h4"))


def _count(values, n, key, what="numbers"):
    if len(values) != n:
        raise InputError(f"{key} must be {n} {what}, got {len(values)}: {list(values)!r}")


def _check_path_block(p):
    """The path block's parameters in range, and its expression profiles parsed."""
    from .validation import check_magnitude, check_positive
    key = f"path (!{type(p).__name__})"
    if isinstance(p, (HorizontalCircle, TiltedCircle)):
        check_positive(p.radius, f"{key}.radius")
    if isinstance(p, Ellipse):
        check_positive(p.a, f"{key}.a")
        check_positive(p.b, f"{key}.b")
    if isinstance(p, TiltedCircle):
        _count(p.center, 3, f"{key}.center", "numbers (the centre x1, x2, x3, m)")
        _count(p.normal, 3, f"{key}.normal", "numbers (the normal of the circle's plane)")
        if not float(np.linalg.norm(np.asarray(p.normal, dtype=float))) > 0:
            raise InputError(f"{key}.normal must be a non-zero vector (the normal of the "
                             f"circle's plane), got {list(p.normal)!r}")
    else:
        _count(p.center, 2, f"{key}.center", "numbers (the centre x1, x2, m)")
    check_magnitude(p.center, f"{key}.center")
    for name in ("radius", "a", "b", "height"):
        if hasattr(p, name):
            check_magnitude(getattr(p, name), f"{key}.{name}")
    if p.alpha_expr is None and p.speed == 0:
        raise InputError(f"{key}.speed must be non-zero (m/s; its sign is the direction of "
                         f"travel along C), got {p.speed!r}")
    _profiles(p)                      # ProfileExpressionError (an InputError) names the key


def validate_path_scenario(sc: PathScenario, duration=None) -> PathScenario:
    """Check a path scenario's values before anything is built.

    Every number finite; mass and gravity > 0; the inertia (3 principal moments)
    positive and physically possible; the poles strictly negative, 4 for the path,
    3 for the speed and 2 for the yaw; the path's parameters in range and its
    expression profiles parsed; the initial attitude and thrust away from the
    singularities of Lemma 3.2.1; the run settings (integrator, duration, accuracy,
    max_step, log_period, budgets, backend).  ``duration`` is a ``--duration``
    override.  Raises InputError (a ValueError) naming the key path and the value."""
    from .compiled import BACKENDS
    from .validation import (MAGNITUDE_UNITS, check_inertia, check_magnitude, check_numbers,
                             check_positive, check_simulation)
    check_numbers(sc)
    v = sc.vehicle
    check_positive(v.mass, "vehicle.mass")
    check_positive(v.gravity, "vehicle.gravity")
    _count(v.inertia, 3, "vehicle.inertia",
           "principal moments [J1, J2, J3] (kg m^2; the path-following law takes a diagonal "
           "inertia)")
    check_inertia(np.diag(np.asarray(v.inertia, dtype=float)), "vehicle.inertia")
    for chain, n, what in POLE_CHAINS:
        poles = getattr(sc.poles, chain)
        if len(poles) != n:
            raise InputError(f"poles.{chain} must be {n} poles (the relative degree of the "
                             f"{what}), got {len(poles)}: {list(poles)!r}")
        for i, q in enumerate(poles):
            if not q < 0:
                raise InputError(f"poles.{chain}[{i}] must be strictly negative (a stable "
                                 f"real closed-loop pole, 1/s), got {q!r}")
    _check_path_block(sc.path)
    ic = sc.initial
    for key in ("position", "velocity", "euler", "angular_velocity"):
        _count(getattr(ic, key), 3, f"initial.{key}")
        if key in MAGNITUDE_UNITS:
            check_magnitude(getattr(ic, key), f"initial.{key}", MAGNITUDE_UNITS[key])
    phi, theta = float(ic.euler[0]), float(ic.euler[1])
    if abs(math.cos(theta)) < MIN_COS:
        raise InputError(f"initial.euler[1] (theta) = {theta!r} rad is at the Euler-angle "
                         "singularity cos(theta) = 0; take |theta| < pi/2")
    if abs(math.cos(phi)) < MIN_COS:
        raise InputError(f"initial.euler[0] (phi) = {phi!r} rad makes the decoupling matrix "
                         "singular (cos(phi) = 0, Lemma 3.2.1); take |phi| < pi/2")
    if ic.zeta is not None and not abs(ic.zeta) >= MIN_ZETA_RATIO * v.mass * v.gravity:
        raise InputError(f"initial.zeta = {ic.zeta!r} N is too close to 0: the decoupling "
                         "matrix is singular at zero thrust (Lemma 3.2.1); leave it out for "
                         f"m g = {v.mass * v.gravity:g} N")
    check_simulation(sc.simulation, "simulation", duration=duration)
    if sc.simulation.backend not in BACKENDS:
        raise InputError(f"simulation.backend must be one of {', '.join(BACKENDS)}, got "
                         f"{sc.simulation.backend!r}")
    return sc


def load_path_scenario(filename=None, *, data=None) -> PathScenario:
    """Load and validate a path scenario file (or a YAML string ``data``).

    Raises:
        PathScenarioError (an InputError): the file cannot be read, is empty, is not
            UTF-8, has a key given twice, does not fit the schema (the key path is
            named) or breaks a condition of :func:`validate_path_scenario`.
        ProfileExpressionError (an InputError): an expression profile outside the
            grammar (the file, the scenario and the key are named).
    """
    from .scenario import _first_line, locate_schema_error
    from .validation import check_yaml_document, read_scenario_text
    if filename is None and data is None:
        return PathScenario()
    where = str(filename) if filename is not None else "<yaml string>"
    try:
        if filename is not None:
            text = read_scenario_text(filename)
        else:
            text = data
            check_yaml_document(text, where)
    except InputError as e:
        raise PathScenarioError(str(e)) from e
    try:
        sc = yaml_load_typed(schema=PathScenario, data=text)
    except Exception as e:  # noqa: BLE001 - yaml_load_typed raises RuntimeError/ValueError
        located = locate_schema_error(text, PathScenario)
        if not is_path_scenario_text(text):
            located = ("is not a path-following scenario (it has no top-level 'path:' key): "
                       + (located or _first_line(e)))
        raise PathScenarioError(f"{where}: {located or _first_line(e)}") from e
    try:
        validate_path_scenario(sc)
    except ProfileExpressionError as e:
        raise ProfileExpressionError(f"{where}: scenario {sc.name!r}: {e}") from e
    except InputError as e:
        raise PathScenarioError(f"{where}: {e}") from e
    return sc


def dump_path_scenario(sc: PathScenario) -> str:
    """The YAML text of a path scenario with every default filled in (round-trips
    through :func:`load_path_scenario`; the path block always carries its tag)."""
    from pydrake.common.yaml import yaml_dump_typed
    lines = yaml_dump_typed(sc).splitlines(keepends=True)
    for i, line in enumerate(lines):
        if line.rstrip("\r\n") == "path:":      # the Union's first variant is untagged
            lines[i] = f"path: !{type(sc.path).__name__}\n"
    return "".join(lines)


def make_path(sc: PathScenario):
    """The PathSpec of a scenario (errors name the scenario)."""
    try:
        return sc.path.make()
    except ProfileExpressionError as e:
        raise ProfileExpressionError(f"scenario {sc.name!r}: {e}") from None


def make_law(sc: PathScenario):
    path = make_path(sc)
    v = sc.vehicle
    law = PathFollowingLaw(path, mass=v.mass, inertia=np.asarray(v.inertia), gravity=v.gravity,
                           poles=dict(path=sc.poles.path, speed=sc.poles.speed,
                                      yaw=sc.poles.yaw))
    return law


def build_law(sc: PathScenario, where=None) -> PathFollowingLaw:
    """:func:`make_law` with the failures of building the path (alpha vanishing on C,
    dh1 and dh2 dependent, a profile that cannot be evaluated on C, ...) as a
    PathScenarioError naming ``where`` (the file) and the path block."""
    from .scenario import _first_line
    prefix = f"{where}: " if where else ""
    key = f"path (!{type(sc.path).__name__})"
    try:
        law = make_law(sc)
    except ProfileExpressionError as e:
        raise ProfileExpressionError(f"{prefix}{e}") from e
    except InputError as e:
        raise PathScenarioError(f"{prefix}{e}") from e
    except (ValueError, RuntimeError, ArithmeticError) as e:
        raise PathScenarioError(
            f"{prefix}{key}: the path cannot be built ({type(e).__name__}: "
            f"{_first_line(e)})") from e
    # alpha's sign is the direction of travel: it must not change along C (PathSpec
    # only checks that it is not 0 at the sampled points)
    with np.errstate(all="ignore"):
        try:
            al = np.array([law.path.evaluate(x)["alpha"] for x in law.path.points],
                          dtype=float)
        except (ValueError, ArithmeticError) as e:
            raise PathScenarioError(f"{prefix}{key}: the speed profile cannot be evaluated "
                                    f"on C ({type(e).__name__}: {_first_line(e)})") from e
    what = "alpha_expr" if sc.path.alpha_expr is not None else "speed"
    if not np.all(np.isfinite(al)):
        i = int(np.argmin(np.isfinite(al)))
        raise PathScenarioError(f"{prefix}{key}.{what}: the speed is not finite at "
                                f"x = {law.path.points[i].tolist()} on C")
    if al.min() < 0 < al.max():
        raise PathScenarioError(
            f"{prefix}{key}.{what}: the speed changes sign along C (from {al.min():.4g} to "
            f"{al.max():.4g} m/s), so it vanishes on C; it must be non-zero on C (its sign "
            "is the direction of travel)")
    return law


def initial_chi(sc: PathScenario):
    ic = sc.initial
    z = sc.vehicle.mass * sc.vehicle.gravity if ic.zeta is None else ic.zeta
    return np.concatenate([ic.position, ic.velocity, ic.euler, ic.angular_velocity,
                           [z, ic.zeta_dot]]).astype(float)


@dataclass
class PathRunResult:
    scenario: PathScenario
    law: PathFollowingLaw
    t: np.ndarray
    state: np.ndarray        # (N, 12) plant (x, v, Phi, Omega)
    u: np.ndarray            # (N, 4) (zeta, tau)
    h: np.ndarray            # (N, 4)
    zeta_dot: np.ndarray
    wall_time_s: float
    steps: int
    bound: dict
    #: ``completed``, ``stopped``, ``diverged`` or ``interrupted``.
    status: str = "completed"
    status_reason: Optional[str] = None
    #: the run was stopped by its wall-clock or step budget.
    budget: bool = False
    #: the simulated time asked for (s).
    requested_duration: Optional[float] = None
    #: ``compiled`` or ``diagram``: how the loop was run.
    backend: str = "diagram"


def path_scenario_key(sc: PathScenario) -> str:
    """What determines a path scenario's generated code (its YAML less the name,
    the initial condition and the run settings)."""
    import copy
    from pydrake.common.yaml import yaml_dump_typed
    s = copy.copy(sc)
    s.name, s.description, s.initial, s.simulation = "", "", PathInitial(), Simulation()
    return "path\n" + yaml_dump_typed(s)


def path_offset(path, x):
    """x - (a point of C near x), for the distance to C; never raises.

    The Gauss-Newton projection (:meth:`PathSpec.project`) when it converges, else
    (or when it is farther) the nearest of the sampled points of C.  A non-finite x
    is returned as it is."""
    x = np.asarray(x, dtype=float).reshape(3)
    if not np.all(np.isfinite(x)):
        return x
    with np.errstate(all="ignore"):
        d = x - path.points
        best = d[int(np.argmin(np.einsum("ij,ij->i", d, d)))]
        try:
            off = x - path.project(x)
            if np.all(np.isfinite(off)) and np.linalg.norm(off) <= np.linalg.norm(best):
                best = off
        except Exception:  # noqa: BLE001 - far from C the projection may not converge
            pass
    return best


def _distance(path, x) -> float:
    return float(np.linalg.norm(path_offset(path, x)))


def _divergence_text(why):
    return (why.replace("the position error", "the distance to the path C")
            .replace("the initial distance)", "the initial distance to C, at least 1 m)"))


def run_path_scenario(sc: PathScenario, duration=None, stream=None,
                      backend=None, *, partial: bool = False,
                      max_wall_time: Optional[float] = None,
                      progress: Optional[bool] = None, law=None) -> PathRunResult:
    """Simulate under a :class:`~se3drake.watch.RunWatch`.

    Args:
        duration: overrides ``simulation.duration``.
        backend: ``compiled`` or ``diagram`` (default: ``simulation.backend``).
        partial: a run that ends early (an error raised during the run: a singular
            configuration, a division by zero or an overflow in a profile, a failing
            callback; divergence; a budget; Ctrl-C) returns what it logged with
            ``status`` ``stopped``, ``diverged`` or ``interrupted`` and the reason,
            instead of raising.
        max_wall_time: overrides ``simulation.max_wall_time`` (s).
        progress: show progress (True), never (False), or after ~2 s (None).
        law: the scenario's PathFollowingLaw when already built (:func:`build_law`).
    Raises:
        SingularConfigurationError: (without ``partial``) the run ended early; the
            message gives the reason, the time and the state.
    """
    stream = sys.stderr if stream is None else stream
    from .simulate import check_backend, check_duration
    from .watch import RunWatch, advance, conclude
    law = make_law(sc) if law is None else law
    v = sc.vehicle
    sim = sc.simulation
    backend = check_backend(backend or sim.backend)
    T = check_duration(float(sim.duration if duration is None else duration),
                       "simulation.duration" if duration is None else "duration")

    def make(builder=None):
        plant = VehiclePlant(mass=v.mass, inertia=np.asarray(v.inertia), gravity=v.gravity,
                             representation="euler")
        return build_path_following_loop(plant, law, log_period=sim.log_period,
                                         builder=builder)
    if backend == "compiled":
        from .compiled import CompileError, compile_loop
        try:
            cl = compile_loop(make, key=path_scenario_key(sc))
        except CompileError as e:
            stream.write(f"se3drake: {e}; running the diagram backend instead\n")
            backend = "diagram"
    if backend == "compiled":
        loop, diagram = cl.handle, cl.diagram
    else:
        loop = make()
        diagram = loop.diagram
    simulator = Simulator(diagram)
    ResetIntegratorFromFlags(simulator, sim.integrator, sim.max_step)
    try:
        simulator.get_mutable_integrator().set_target_accuracy(sim.accuracy)
    except RuntimeError:
        pass
    ctx = simulator.get_mutable_context()
    chi0 = initial_chi(sc)
    if backend == "compiled":
        rctx = cl.reference_diagram.CreateDefaultContext()
        set_loop_state(cl.reference, rctx, chi0)
        cl.set_state_from(rctx, ctx)

        def plant_state(c):
            return cl.state_of("plant", c)
    else:
        set_loop_state(loop, ctx, chi0)

        def plant_state(c):
            return loop.plant.GetMyContextFromRoot(c).get_continuous_state_vector() \
                .CopyToVector()
    path = law.path
    watch = RunWatch(T, position=lambda c: path_offset(path, plant_state(c)[0:3]),
                     target=np.zeros(3), x0=path_offset(path, chi0[0:3]),
                     divergence_factor=sim.divergence_factor,
                     stop_on_divergence=sim.stop_on_divergence,
                     max_wall_time=sim.max_wall_time if max_wall_time is None
                     else max_wall_time,
                     max_steps=sim.max_steps, progress=progress, stream=stream,
                     state=plant_state, max_log_memory=sim.max_log_memory)
    # an overflow or a division by zero in a profile stops the run where it happens
    with np.errstate(divide="raise", over="raise", invalid="raise"):
        failure = advance(simulator, T, watch, plant_state, reword=_divergence_text)
    status, reason, budget = conclude(failure, watch, partial, reword=_divergence_text)
    S = loop.loggers["state"].FindLog(ctx)
    t = S.sample_times()
    X = S.data().T
    U = loop.loggers["control"].FindLog(ctx).data().T
    H = loop.loggers["outputs"].FindLog(ctx).data().T
    n = min(len(t), len(U), len(H))
    # zeta_dot is not logged by a port: recover it from the thrust samples.
    with np.errstate(all="ignore"):
        zd = np.gradient(U[:n, 0], t[:n]) if n > 1 else np.zeros(n)
    res = PathRunResult(sc, law, t[:n], X[:n], U[:n], H[:n], zd, watch.wall,
                        simulator.get_integrator().get_num_steps_taken(),
                        acceleration_bound(law.path, v.gravity), requested_duration=T,
                        backend=backend)
    res.status, res.status_reason, res.budget = status, reason, budget
    return res


CSV_COLUMNS = (["t", "x1", "x2", "x3", "v1", "v2", "v3"]
               + [f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)]
               + ["w1", "w2", "w3", "u1", "u2", "u3", "u4", "phi", "theta", "psi",
                  "zeta", "zeta_dot", "h1", "h2", "h3", "h4"])


def path_distance(path, x):
    """Distance (m) from x to C: |x - p(x)| with p the Gauss-Newton projection onto C."""
    return float(np.linalg.norm(np.asarray(x, float) - path.project(x)))


#: the keys of summary.json that need at least one logged sample.
_SAMPLE_KEYS = ("final_path_error_m", "max_path_error_second_half_m", "final_h1_h2",
                "final_speed_error_mps", "final_yaw_error_rad", "max_tilt_deg",
                "max_abs_roll_deg", "max_abs_pitch_deg", "max_abs_roll_pitch_second_half_deg",
                "max_thrust_N", "min_thrust_N", "max_torque_Nm", "final_speed_mps")


def _rotations(X):
    return np.array([euler_to_rotation(p) for p in X[:, 6:9]]).reshape(-1, 3, 3)


def summarize_path(res: PathRunResult):
    """The keys of summary.json (a run stopped before its first sample has the
    sample keys null); ``status``, ``status_reason``, ``requested_duration_s`` and
    ``backend`` say how the run ended."""
    from .simulate import run_keys
    X, H = res.state, res.h
    out = {"scenario": res.scenario.name,
           "duration_s": float(res.t[-1]) if len(res.t) else 0.0}
    if len(res.t):
        with np.errstate(all="ignore"):
            R = _rotations(X)
            tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1, 1)))
            tail = res.t >= 0.5 * res.t[-1]
            path = res.law.path
            out.update({
                "final_path_error_m": _distance(path, X[-1, 0:3]),
                "max_path_error_second_half_m": max(_distance(path, x)
                                                    for x in X[tail, 0:3][::10]),
                "final_h1_h2": [float(H[-1, 0]), float(H[-1, 1])],
                "final_speed_error_mps": float(abs(H[-1, 2])),
                "final_yaw_error_rad": float(abs(H[-1, 3])),
                "max_tilt_deg": float(tilt.max()),
                "max_abs_roll_deg": float(np.degrees(np.abs(X[:, 6]).max())),
                "max_abs_pitch_deg": float(np.degrees(np.abs(X[:, 7]).max())),
                "max_abs_roll_pitch_second_half_deg":
                    float(np.degrees(np.abs(X[tail, 6:8]).max())),
                "max_thrust_N": float(res.u[:, 0].max()),
                "min_thrust_N": float(res.u[:, 0].min()),
                "max_torque_Nm": float(np.linalg.norm(res.u[:, 1:4], axis=1).max()),
                "final_speed_mps": float(np.linalg.norm(X[-1, 3:6])),
            })
    else:
        out.update({k: None for k in _SAMPLE_KEYS})
    out.update({
        "bound_max_path_acceleration_mps2": res.bound["max_acceleration"],
        "bound_holds": res.bound["holds"],
        "poles": [list(p) for p in res.law.poles],
        **run_keys(res, res.scenario.simulation),
    })
    return out


def write_path_outputs(res: PathRunResult, out_dir, plots=True, meshcat=False, force=False,
                       stream=None):
    """Write trajectory.csv, summary.json, path_following.png (and animation.html with
    ``meshcat``) into ``out_dir``: a folder (checked as :func:`se3drake.outputs.prepare`
    does; one holding files se3drake did not write needs ``force``) or a prepared
    OutputDir.  Every file is staged and renamed into place, summary.json last; the
    JSON is strict (a non-finite number is null, listed under ``null_values``).
    A figure that cannot be drawn is reported (``plot_error``), not fatal."""
    stream = sys.stderr if stream is None else stream
    from .scenario import _first_line
    from .simulate import csv_text, output_dir
    out = output_dir(out_dir, force)
    try:
        X = res.state
        R = _rotations(X)
        data = np.column_stack([res.t, X[:, 0:6], R.reshape(-1, 9), X[:, 9:12], res.u,
                                X[:, 6:9], res.u[:, 0], res.zeta_dot, res.h])
        out.write_text("trajectory.csv", csv_text(CSV_COLUMNS, data))
        summary = summarize_path(res)
        files = ["trajectory.csv", "summary.json"]
        if plots and len(res.t) >= 2:
            try:
                for p in plot_path_run(out.staging, res):
                    out.adopt(Path(p).name)
                    files.append(Path(p).name)
            except Exception as e:  # noqa: BLE001 - a figure is not worth the run's data
                summary["plot_error"] = f"{type(e).__name__}: {_first_line(e)}"
                stream.write(f"se3drake: path_following.png not drawn "
                             f"({summary['plot_error']})\n")
        if meshcat:
            ok = np.all(np.isfinite(X[:, 0:9]), axis=1) & np.isfinite(res.u[:, 0])
            if ok.sum() >= 2:
                from .animation import write_animation
                sc = res.scenario
                try:
                    write_animation(out.staging / "animation.html", res.t[ok], X[ok, 0:3],
                                    R[ok], thrust=res.u[ok, 0], title=sc.name,
                                    hover_thrust=sc.vehicle.mass * sc.vehicle.gravity)
                    out.adopt("animation.html")
                    files.append("animation.html")
                except Exception as e:  # noqa: BLE001
                    summary["animation_error"] = f"{type(e).__name__}: {_first_line(e)}"
                    stream.write(f"se3drake: animation.html not written "
                                 f"({summary['animation_error']})\n")
            else:
                summary["animation_error"] = "fewer than two finite logged samples"
                stream.write("se3drake: animation.html not written (fewer than two finite "
                             "logged samples)\n")
        summary["files"] = files
        out.write_json("summary.json", summary)
        out.commit(summary_name="summary.json")
    finally:
        out.discard()
    return summary


def plot_path_run(out_dir, res: PathRunResult):
    """Figures 3.4-3.5: 3D path, speed, roll/pitch/yaw, thrust (one PNG, 2x2)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401
    fig = Figure(figsize=(8.0, 6.0), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    X, t = res.state, res.t
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    C = res.law.path.points
    ax.plot(C[:, 0], C[:, 1], C[:, 2], color="tab:red", lw=0.8, ls="--", label="C")
    ax.plot(X[:, 0], X[:, 1], X[:, 2], color="tab:blue", lw=1.0, label="vehicle")
    ax.invert_yaxis()
    ax.invert_zaxis()   # z down: draw physically up
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.set_zlabel("x3 (down)")
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(2, 2, 2)
    ax2.plot(t, np.linalg.norm(X[:, 3:6], axis=1), color="tab:blue")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("speed (m/s)")
    ax3 = fig.add_subplot(2, 2, 3)
    for k, (nm, c) in enumerate((("roll", "tab:green"), ("pitch", "tab:blue"),
                                 ("yaw", "tab:red"))):
        ax3.plot(t, np.degrees(X[:, 6 + k]), color=c, label=nm)
    ax3.set_xlabel("time (s)")
    ax3.set_ylabel("angle (degrees)")
    ax3.legend(fontsize=7)
    ax4 = fig.add_subplot(2, 2, 4)
    ax4.plot(t, res.u[:, 0], color="tab:purple")
    ax4.set_xlabel("time (s)")
    ax4.set_ylabel("thrust zeta (N)")
    fig.suptitle(res.scenario.name)
    path = Path(out_dir) / "path_following.png"
    fig.savefig(path, dpi=120, format="png")
    return [path]


def _bound_text(b):
    if b["holds"]:
        return None
    return (f"warning: the sufficient condition of Proposition 3.2.2 / Remark 3.2.1 fails: "
            f"max over C of |dv/dt| on Gamma* = {b['max_acceleration']:.4g} m/s^2 >= g = "
            f"{b['gravity']:.4g} (max |alpha| = {b['K1']:.4g} m/s); the relative degree on "
            "Gamma* is not guaranteed")


def bound_warning(sc: PathScenario, law=None):
    """Text of the Proposition 3.2.2 / Remark 3.2.1 warning, or None when it holds
    (``law``: the scenario's law when already built)."""
    path = make_path(sc) if law is None else law.path
    with np.errstate(all="ignore"):
        return _bound_text(acceleration_bound(path, sc.vehicle.gravity))


#: the summary keys ``se3drake simulate`` prints for a path-following run.
PRINTED_KEYS = ("status", "final_path_error_m", "final_speed_error_mps", "final_yaw_error_rad",
                "max_tilt_deg", "max_abs_roll_deg", "max_abs_pitch_deg",
                "max_abs_roll_pitch_second_half_deg", "max_thrust_N", "bound_holds",
                "wall_time_s")


def simulate_command(args) -> int:
    """``se3drake simulate`` on a path-following file: validate, check ``--out``, run
    under the watch, write the (possibly partial) outputs, print the summary; returns
    the exit code (:mod:`se3drake.errors`).  Bad input raises InputError."""
    from .cli import exit_code
    from .outputs import prepare, strict_json
    where = str(args.scenario)
    duration = getattr(args, "duration", None)
    sc = load_path_scenario(args.scenario)
    if duration is not None:
        try:
            validate_path_scenario(sc, duration=duration)
        except InputError as e:
            raise PathScenarioError(f"{where}: {e}") from e
    law = build_law(sc, where)
    out = prepare(getattr(args, "out", "out"), force=getattr(args, "force", False))
    warn = bound_warning(sc, law=law)
    if warn:
        print(f"se3drake simulate: {warn}", file=sys.stderr)
    T = sc.simulation.duration if duration is None else duration
    print(f"se3drake: running path-following scenario {sc.name} for {T:g} s",
          file=sys.stderr)
    res = run_path_scenario(sc, duration=duration, backend=getattr(args, "backend", None),
                            partial=True, max_wall_time=getattr(args, "max_wall_time", None),
                            progress=True if getattr(args, "progress", False) else None,
                            law=law)
    summary = write_path_outputs(res, out, plots=not getattr(args, "no_plots", False),
                                 meshcat=getattr(args, "meshcat", False))
    print(strict_json({k: summary.get(k) for k in PRINTED_KEYS}), end="")
    print(f"se3drake: wrote {', '.join(summary['files'])} to {out.path}", file=sys.stderr)
    if res.status != "completed":
        print(f"se3drake simulate: run {res.status}: {res.status_reason}", file=sys.stderr)
    elif res.status_reason:
        print(f"se3drake simulate: warning: {res.status_reason}", file=sys.stderr)
    return exit_code(res.status, res.budget)
