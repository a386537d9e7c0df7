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
(:func:`se3drake.blocks.path_following.paths.expression_profile`: numbers, ``x1 x2 x3``, ``pi``,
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
the file with :func:`se3drake.scenarios.validation.read_scenario_text` (a folder, an empty or
comments-only file, non-UTF-8 text, a key given twice), locates a schema error
(unknown key, wrong type) at its key path, and runs :func:`validate_path_scenario`
(every number finite, mass and gravity > 0, a physically possible inertia, strictly
negative poles of the right counts, the path's parameters in range, the expression
profiles parsed, the run settings) before anything is built; every failure is an
:class:`~se3drake.core.errors.InputError` naming the file, the key path and the value.
:func:`run_path_scenario` runs under a :class:`~se3drake.run.watch.RunWatch` (wall-clock
and step budgets, divergence of the distance to C past ``divergence_factor *
max(initial distance to C, 1 m)``, progress); with ``partial=True`` an error raised
during the run (a singular configuration, a division by zero or an overflow in a
profile, a failing callback), divergence, a budget or Ctrl-C end the run with
``status`` ``stopped``, ``diverged`` or ``interrupted`` and the reason, and what was
logged is kept.  :func:`simulate_command` is ``se3drake simulate`` for these files.
"""

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import numpy as np
from pydrake.common.yaml import yaml_load_typed

from se3drake.blocks.path_following.law import (
    DEFAULT_POLES,
    MIN_COS,
    MIN_ZETA_RATIO,
    RELATIVE_DEGREE,
    PathFollowingLaw,
)
from se3drake.blocks.path_following.paths import (
    ProfileExpressionError,
    acceleration_bound,
    ellipse,
    expression_profile,
    horizontal_circle,
    tilted_circle,
)
from se3drake.core.errors import InputError
from se3drake.core.limits import check_magnitude
from se3drake.scenarios.common import Simulation, _first_line, locate_schema_error
from se3drake.scenarios.kinds import is_path_scenario_text, top_level_keys
from se3drake.scenarios.show import header_for, show_text
from se3drake.scenarios.validation import (
    BACKENDS,
    MAGNITUDE_UNITS,
    check_inertia,
    check_numbers,
    check_positive,
    check_simulation,
    check_yaml_document,
    read_scenario_text,
)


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
    alpha_expr: Optional[str] = None      # the speed as an expression of x1 x2 x3 (replaces speed)
    beta_expr: Optional[str] = None       # the yaw as an expression of x1 x2 x3 (replaces yaw)

    def make(self):
        return horizontal_circle(self.radius, self.height, self.center, *_profiles(self))


@dataclass
class TiltedCircle:
    radius: float = 10.0
    center: List[float] = field(default_factory=lambda: [0.0, 0.0, 20.0])
    normal: List[float] = field(default_factory=lambda: [0.3, 0.0, 1.0])
    speed: float = 3.0
    yaw: float = 0.0
    alpha_expr: Optional[str] = None      # the speed as an expression of x1 x2 x3 (replaces speed)
    beta_expr: Optional[str] = None       # the yaw as an expression of x1 x2 x3 (replaces yaw)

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
    alpha_expr: Optional[str] = None      # the speed as an expression of x1 x2 x3 (replaces speed)
    beta_expr: Optional[str] = None       # the yaw as an expression of x1 x2 x3 (replaces yaw)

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
    """Initial state: position, velocity, ZYX Euler angles (roll, pitch, yaw; rad), body
    rate, thrust zeta and its rate.

    Defaults (a key the file omits): ``position`` (0, 10, 20) m (a point of the default
    circle), the vehicle level (``euler`` 0) and at rest (``velocity``,
    ``angular_velocity`` and ``zeta_dot`` 0), ``zeta`` = m g (hover thrust).  Figure
    3.4's tilted, moving start is given by its file (and :func:`default_path_scenario`)."""
    position: List[float] = field(default_factory=lambda: [0.0, 10.0, 20.0])
    velocity: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    euler: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    angular_velocity: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    zeta: Optional[float] = None          # the initial thrust (N); unset: m g
    zeta_dot: float = 0.0


@dataclass
class PathScenario:
    """A path-following scenario (Section 3.3).

    Defaults (a key the file omits): ``name`` the file's stem (``path_following`` for
    YAML text without a file), ``description`` empty, ``vehicle`` Table 3.2's, ``path``
    the circle r = 10 m at x3 = 20 m at 3 m/s, ``poles`` the law's defaults,
    ``initial`` level and at rest on the circle (:class:`PathInitial`), ``simulation``
    60 s at accuracy 1e-6 (otherwise :class:`~se3drake.scenarios.common.Simulation`'s)."""
    name: str = "path_following"
    description: str = ""
    vehicle: PathVehicle = field(default_factory=PathVehicle)
    path: typing.Union[HorizontalCircle, TiltedCircle, Ellipse] = field(
        default_factory=HorizontalCircle)
    poles: Poles = field(default_factory=Poles)
    initial: PathInitial = field(default_factory=PathInitial)
    simulation: Simulation = field(
        default_factory=lambda: Simulation(duration=60.0, accuracy=1.0e-6))


def default_path_scenario() -> PathScenario:
    """What :func:`load_path_scenario` gives without a file: Figure 3.4's circle from
    its tilted, moving start (velocity (-1, 0, 0) m/s, roll = pitch = pi/8, yaw = pi/2),
    as the schema's defaults were before they became neutral."""
    sc = PathScenario()
    sc.initial.velocity = [-1.0, 0.0, 0.0]
    sc.initial.euler = [np.pi / 8, np.pi / 8, np.pi / 2]
    return sc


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
    if filename is None and data is None:
        return default_path_scenario()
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
    if filename is not None and "name" not in top_level_keys(text):
        sc.name = Path(filename).stem           # a file without a name: its stem
    try:
        validate_path_scenario(sc)
    except ProfileExpressionError as e:
        raise ProfileExpressionError(f"{where}: scenario {sc.name!r}: {e}") from e
    except InputError as e:
        raise PathScenarioError(f"{where}: {e}") from e
    return sc


def dump_path_scenario(sc: PathScenario) -> str:
    """The YAML text of a path scenario with every default filled in (round-trips
    through :func:`load_path_scenario`): the path block with its tag, the optional keys
    left out listed commented (:func:`se3drake.scenarios.show.show_text`)."""
    return show_text(sc, header=header_for("path-following"))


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
