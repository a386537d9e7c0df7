"""Reference trajectories as Drake systems: waypoints (minimum snap), circles, helices, hover.

A tracking translational stage needs, besides the position reference x_d(t), its
derivatives up to the fourth (snap): the thrust reference T_d contains the
feed-forward acceleration, and the attitude extraction and tracker need dT_d/dt and
d2T_d/dt2, which contain the jerk and the snap.  Chapter 4 of the thesis (Remarks
4.3.2 and 4.3.5) insists that the derivatives fed to the inner loop are the *exact*
time derivatives of its references along the closed loop; a finite-difference or
filtered jet of the reference would break that.  Every law here therefore gives
analytic derivatives: closed forms for the circle, figure eight and helix, and the
exact derivatives of the stored polynomials for waypoints.

Output of :class:`ReferenceTrajectory` (port ``reference``, 18 numbers):

=======  ==========================================
 0:3     x_d            position (m), z down
 3:6     dx_d/dt        velocity
 6:9     d2x_d/dt2      acceleration
 9:12    d3x_d/dt3      jerk
12:15    d4x_d/dt4      snap
15       psi_d          yaw (rad), ZYX: heading (cos psi, sin psi, 0)
16       dpsi_d/dt
17       d2psi_d/dt2
=======  ==========================================

Laws (dataclasses, YAML-tagged in scenarios as ``!Waypoints {...}``, ``!Circle {...}``,
``!FigureEight {...}``, ``!Helix {...}``, ``!Hover {}``); each has ``check()``
(raises ValueError naming the field and value, returns self), ``jet(t)`` (float,
AutoDiffXd or symbolic Expression t), ``peak_acceleration()`` and ``end_time()``.

What happens at t = 0: the closed forms start at their first point *with their
cruise velocity* (no smooth start); start the vehicle at :func:`initial_state`.
Waypoints start at rest at ``points[0]`` and hold it for t < times[0]; after the
last time they hold the last point (all derivatives zero).

Minimum snap (Mellinger and Kumar, "Minimum snap trajectory generation and control
for quadrotors", ICRA 2011): per axis, one polynomial of degree ``degree`` (9 by
default) per segment, in the segment's normalised time s = (t - t_i)/h_i in [0, 1];
minimise the integral of the squared snap, sum_i h_i^-7 c_i^T Q c_i (Q in closed
form), subject to the waypoints at their times, continuity of velocity,
acceleration, jerk and snap at interior waypoints, and zero velocity, acceleration,
jerk and snap at both ends (rest to rest).  Degree 9 is the lowest that is feasible
for a single segment (2 positions + 8 end conditions = 10 coefficients); degree 7,
Mellinger and Kumar's choice, works from two segments on and is accepted.

Why a MathematicalProgram QP (pydrake.solvers): the problem *is* an equality
constrained QP, and :func:`pydrake.solvers.Solve` dispatches it to Drake's
``EqualityConstrainedQPSolver``, a direct KKT solve: exact to round-off, no
iteration tolerances, no tuning (one small program per axis: its cost grows like
the cube of the number of segments, about 0.3 s for 20 segments here).
``PiecewisePolynomial`` only interpolates (cubic, Hermite, Lagrange): none of its
constructors minimises snap or gives C^4 rest to rest.  ``BsplineTrajectory`` would
make the control points the decision variables (as KinematicTrajectoryOptimization
does), but passing through waypoints at given times and the snap integral are then
indirect.  And neither evaluates at a symbolic time: their segment lookup needs a
number (``PiecewisePolynomial_[Expression].value`` and ``BsplineTrajectory_
[Expression].value`` at a free ``t`` raise "environment does not have an entry for
the variable t", checked with drake 1.51).  The QP's monomial coefficients are stored and
evaluated with Horner's rule inside nested ``if_then_else`` over the segments, so
the block converts to Expression and the compiled fast path (se3drake.compiled)
traces it with time as a variable.  :meth:`Waypoints.to_piecewise_polynomial`
gives the same curve as a Drake PiecewisePolynomial (floats) for plotting and
cross-checks.

Time from a cruise speed (``speed`` instead of ``times``): segment time = distance /
speed, except that the first and the last segment (the same one for two waypoints)
take twice as long, because they start or end at rest (a uniform ramp between rest
and the cruise speed covers the distance in twice the time).  times[0] = 0.

Yaw per waypoint (``yaws``) is interpolated by the same QP, also at rest at the ends.

Thrust margin: :func:`check_thrust_margin` compares the reference's peak
acceleration with the translational stage's saturation levels: the vertical
condition of the stage's own ``check_reference`` (``max |a_d3| < g - M_3``, condition
(i) of Theorem 4.3.1) and, by default, ``max |a_d,j| < M_j`` per axis.
"""

import bisect
import inspect
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pydrake.symbolic as sym
from pydrake.solvers import MathematicalProgram, Solve, SolverId, SolverOptions
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from .geometry import STANDARD_GRAVITY

__all__ = ["REFERENCE_SIZE", "POSITION", "VELOCITY", "ACCELERATION", "JERK", "SNAP", "YAW",
           "YAW_RATE", "YAW_ACCELERATION", "PeakAcceleration", "Waypoints", "Circle",
           "FigureEight", "Helix", "Hover", "ReferenceTrajectory", "ReferenceTrajectory_",
           "check_thrust_margin", "initial_state"]

#: size of the ``reference`` output.
REFERENCE_SIZE = 18
POSITION, VELOCITY, ACCELERATION, JERK, SNAP = (slice(0, 3), slice(3, 6), slice(6, 9),
                                                slice(9, 12), slice(12, 15))
YAW, YAW_RATE, YAW_ACCELERATION = 15, 16, 17


class PeakAcceleration(NamedTuple):
    """Peak reference acceleration over the whole reference (closed forms: t >= 0).

    Attributes:
        abs: per axis, max_t |a_d,j(t)| (m/s^2), shape (3,).
        times: per axis, a time where that maximum occurs (s), shape (3,).
        max_down: max(0, max_t a_d,3(t)) (z down: positive means accelerating
            downwards, which lowers the thrust the stage must command).
        max_down_time: a time where it occurs.
    """
    abs: np.ndarray
    times: np.ndarray
    max_down: float
    max_down_time: float


# --------------------------------------------------------------------------
# scalar-generic helpers
# --------------------------------------------------------------------------
def _is_float(t):
    return isinstance(t, (int, float, np.floating, np.integer))


def _time(t):
    """float for numbers, Expression for a Variable; AutoDiffXd/Expression unchanged."""
    if _is_float(t):
        return float(t)
    if isinstance(t, sym.Variable):
        return sym.Expression(t)
    return t


def _value(t):
    """float value of a float or an AutoDiffXd."""
    return float(t) if _is_float(t) else float(t.value())


def _finish(vals, t):
    """The 18 numbers as an array of t's scalar type (constants promoted)."""
    if _is_float(t):
        return np.array(vals, dtype=float)
    zero = 0.0 * t
    return np.array([v + zero if _is_float(v) else v for v in vals], dtype=object)


def _expr(v):
    return v if isinstance(v, sym.Expression) else sym.Expression(float(v))


def _sin(x):
    if _is_float(x):
        return math.sin(x)
    return sym.sin(x) if isinstance(x, sym.Expression) else np.sin(x)


def _cos(x):
    if _is_float(x):
        return math.cos(x)
    return sym.cos(x) if isinstance(x, sym.Expression) else np.cos(x)


def _vec3(owner, name, value):
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be 3 finite numbers, got {value!r}") from None
    if a.size != 3 or not np.all(np.isfinite(a)):
        raise ValueError(f"{owner}.{name} must be 3 finite numbers, got {value!r}")
    return a


def _finite(owner, name, value, positive=False, nonnegative=False):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    if positive and not v > 0:
        raise ValueError(f"{owner}.{name} must be > 0, got {value!r}")
    if nonnegative and not v >= 0:
        raise ValueError(f"{owner}.{name} must be >= 0, got {value!r}")
    return v


def _first_time(theta0, w, target):
    """Smallest t >= 0 with theta0 + w t = target (mod pi)."""
    return float(((target - theta0) * math.copysign(1.0, w)) % math.pi / abs(w))


# --------------------------------------------------------------------------
# closed forms
# --------------------------------------------------------------------------
def _circle_jet(t, center, r, w, theta0, climb, yaw_mode, yaw, direction):
    th = theta0 + w * t
    c, s = _cos(th), _sin(th)
    w2, w3, w4 = w * w, w ** 3, w ** 4
    cz = center[2]
    if yaw_mode == "tangent":
        psi = (th + direction * 0.5 * math.pi + yaw, w, 0.0)
    else:
        psi = (yaw, 0.0, 0.0)
    vals = [center[0] + r * c, center[1] + r * s, cz - climb * t,
            -r * w * s, r * w * c, -climb,
            -r * w2 * c, -r * w2 * s, 0.0,
            r * w3 * s, -r * w3 * c, 0.0,
            r * w4 * c, r * w4 * s, 0.0, *psi]
    return _finish(vals, t)


def _circle_peak(r, w, theta0):
    a = r * w * w
    return PeakAcceleration(np.array([a, a, 0.0]),
                            np.array([_first_time(theta0, w, 0.0),
                                      _first_time(theta0, w, 0.5 * math.pi), 0.0]),
                            0.0, 0.0)


def _check_circle(owner, law):
    center = _vec3(owner, "center", law.center)
    r = _finite(owner, "radius", law.radius, positive=True)
    period = _finite(owner, "period", law.period, nonnegative=True)
    if period == 0.0:
        speed = _finite(owner, "speed", law.speed, positive=True)
        w_abs = speed / r
    else:
        w_abs = 2.0 * math.pi / period
    direction = _finite(owner, "direction", law.direction)
    if direction not in (1.0, -1.0):
        raise ValueError(f"{owner}.direction must be +1 or -1, got {law.direction!r}")
    phase = _finite(owner, "phase", law.phase)
    yaw = _finite(owner, "yaw", law.yaw)
    if law.yaw_mode not in ("constant", "tangent"):
        raise ValueError(f"{owner}.yaw_mode must be 'constant' or 'tangent', "
                         f"got {law.yaw_mode!r}")
    return center, r, direction * w_abs, phase, yaw, direction


@dataclass
class _Revolution:
    """The fields and the closed forms :class:`Circle` and :class:`Helix` share: a turn
    about a vertical axis at constant angular rate, plus a constant climb
    (:meth:`_climb_rate`, 0 for the circle).  Not a law of its own (no YAML tag)."""
    center: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    radius: float = 1.0
    speed: float = 1.0
    period: float = 0.0
    phase: float = 0.0
    direction: float = 1.0
    yaw_mode: str = "constant"
    yaw: float = 0.0

    def _climb_rate(self):
        """The checked climb rate (m/s, positive up)."""
        return 0.0

    def check(self):
        owner = type(self).__name__
        self._p = _check_circle(owner, self) + (self._climb_rate(),)
        return self

    def _params(self):
        if not hasattr(self, "_p"):
            self.check()
        return self._p

    @property
    def angular_rate(self):
        """w (rad/s), signed by direction."""
        return self._params()[2]

    def jet(self, t):
        """The 18-vector at time t (float, AutoDiffXd or Expression)."""
        center, r, w, phase, yaw, direction, climb = self._params()
        return _circle_jet(_time(t), center, r, w, phase, climb, self.yaw_mode, yaw, direction)

    def peak_acceleration(self):
        """Closed form: |a_d,x| = |a_d,y| = r w^2 peak, where cos th or sin th is +-1
        (a climb has zero acceleration)."""
        center, r, w, phase, _, _, _ = self._params()
        return _circle_peak(r, w, phase)

    def end_time(self):
        return math.inf


@dataclass
class Circle(_Revolution):
    """Horizontal circle at constant speed, x_d = c + r (cos th, sin th, 0), th = phase + w t.

    ``w = direction * speed / radius``, or ``direction * 2 pi / period`` when
    ``period > 0`` (then ``speed`` is ignored); :attr:`angular_rate` is w.
    ``direction = +1`` turns positively about e3 (down): clockwise seen from above
    with x north, y east.  The altitude is the center's z (negative z is up).  At
    t = 0 the reference is at ``c + r (cos phase, sin phase, 0)`` moving at full speed.

    Attributes:
        center: circle center (m); its z sets the altitude.
        radius: radius (m), > 0.
        speed: speed along the circle (m/s), > 0, used when period == 0.
        period: time per turn (s); 0 means "use speed".
        phase: angle th at t = 0 (rad).
        direction: +1 or -1.
        yaw_mode: "constant" (psi_d = yaw) or "tangent" (heading along the
            velocity plus ``yaw`` as an offset: psi_d = th + direction pi/2 + yaw).
        yaw: constant yaw, or the offset in tangent mode (rad).
    """


@dataclass
class Helix(_Revolution):
    """The :class:`Circle` plus a constant climb: z_d = center_z - climb_rate t.

    ``speed`` is the horizontal speed along the circle; ``climb_rate`` (m/s) is
    positive upwards (z decreases).  Same fields, :attr:`angular_rate` and t = 0
    behaviour as Circle (the two share :class:`_Revolution`; a Helix is not a Circle
    for ``isinstance``).
    """
    climb_rate: float = 0.5

    def _climb_rate(self):
        return _finite("Helix", "climb_rate", self.climb_rate)


@dataclass
class FigureEight:
    """Figure eight (lemniscate of Gerono, a 1:2 Lissajous curve) in a horizontal plane:

        x_d = c_x + a sin(w t),   y_d = c_y + (b/2) sin(2 w t),   z_d = c_z,

    with ``w = 2 pi / period``.  It starts at the center (the crossing point) with
    velocity (a w, b w, 0); the yaw is constant.  Peak |a_x| = a w^2 (at w t = pi/2),
    peak |a_y| = 2 b w^2 (at w t = pi/4).

    Attributes:
        center: crossing point (m); its z sets the altitude.
        a: half-width along x (m), > 0.
        b: y amplitude parameter (m), > 0 (the half-height along y is b/2).
        period: time per figure (s), > 0.
        yaw: constant yaw (rad).
    """
    center: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    a: float = 2.0
    b: float = 2.0
    period: float = 10.0
    yaw: float = 0.0

    def check(self):
        o = "FigureEight"
        self._p = (_vec3(o, "center", self.center), _finite(o, "a", self.a, positive=True),
                   _finite(o, "b", self.b, positive=True),
                   2.0 * math.pi / _finite(o, "period", self.period, positive=True),
                   _finite(o, "yaw", self.yaw))
        return self

    def _params(self):
        if not hasattr(self, "_p"):
            self.check()
        return self._p

    def jet(self, t):
        t = _time(t)
        c, a, b, w, yaw = self._params()
        s1, c1 = _sin(w * t), _cos(w * t)
        s2, c2 = _sin(2.0 * w * t), _cos(2.0 * w * t)
        hb, w2 = 0.5 * b, 2.0 * w
        # d^n/dt^n sin(k t) = k^n sin(k t + n pi/2): sin, cos, -sin, -cos, sin
        xs = [c[0] + a * s1, a * w * c1, -a * w ** 2 * s1, -a * w ** 3 * c1, a * w ** 4 * s1]
        ys = [c[1] + hb * s2, hb * w2 * c2, -hb * w2 ** 2 * s2, -hb * w2 ** 3 * c2,
              hb * w2 ** 4 * s2]
        vals = []
        for n in range(5):
            vals += [xs[n], ys[n], c[2] if n == 0 else 0.0]
        return _finish(vals + [yaw, 0.0, 0.0], t)

    def peak_acceleration(self):
        c, a, b, w, yaw = self._params()
        return PeakAcceleration(np.array([a * w * w, 2.0 * b * w * w, 0.0]),
                                np.array([0.5 * math.pi / w, 0.25 * math.pi / w, 0.0]), 0.0, 0.0)

    def end_time(self):
        return math.inf


@dataclass
class Hover:
    """A constant set point: x_d = position, psi_d = yaw, all derivatives zero."""
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw: float = 0.0

    def check(self):
        self._vals = list(_vec3("Hover", "position", self.position)) + [0.0] * 12 + [
            _finite("Hover", "yaw", self.yaw), 0.0, 0.0]
        return self

    def jet(self, t):
        if not hasattr(self, "_vals"):
            self.check()
        return _finish(self._vals, _time(t))

    def peak_acceleration(self):
        return PeakAcceleration(np.zeros(3), np.zeros(3), 0.0, 0.0)

    def end_time(self):
        return 0.0


# --------------------------------------------------------------------------
# minimum snap
# --------------------------------------------------------------------------
def _falling(k, r):
    """k (k-1) ... (k-r+1), the factor of s^(k-r) in d^r/ds^r s^k."""
    out = 1.0
    for i in range(r):
        out *= k - i
    return out


def _derivative_row(n, r, s):
    """Row vector D with D @ c = d^r/ds^r sum_k c_k s^k at s (s = 0 or 1)."""
    row = np.zeros(n)
    for k in range(r, n):
        row[k] = _falling(k, r) * (s ** (k - r) if k > r else 1.0)
    return row


def _snap_gram(n):
    """Q with c^T Q c = int_0^1 (d^4/ds^4 sum_k c_k s^k)^2 ds."""
    Q = np.zeros((n, n))
    for j in range(4, n):
        for k in range(4, n):
            Q[j, k] = _falling(j, 4) * _falling(k, 4) / (j + k - 7)
    return Q


def _horner_list(coefs, s):
    """Horner on a Python list of floats, skipping leading zero coefficients."""
    k = len(coefs) - 1
    while k > 0 and coefs[k] == 0.0:
        k -= 1
    acc = coefs[k]
    for i in range(k - 1, -1, -1):
        acc = acc * s + coefs[i]
    return acc


def _check_reachable(owner, times, given, speed):
    """ValueError when a waypoint time is past the longest run se3drake simulates
    (``MAX_DURATION``): no run reaches that waypoint, so a tracking summary would describe a
    mission that is never flown (times like 1e9 s are a unit mistake, not a plan).  Times
    inside that ceiling but after a run's end are allowed (``--duration`` watches part of
    a mission); the tracking summary then keeps its window inside the run
    (:func:`se3drake.simulate.first_lap_time`)."""
    from .limits import limit
    top = limit("MAX_DURATION")
    for i, t in enumerate(times):
        if abs(float(t)) > top:
            where = (f"{owner}.times[{i}] = {float(t):g} s" if given == "times" else
                     f"{owner}.speed = {speed!r} m/s puts waypoint {i} at t = {float(t):g} s, "
                     "which")
            raise ValueError(f"{where} is past the longest run se3drake simulates "
                             f"({top:g} s, SE3DRAKE_MAX_DURATION): no run reaches that "
                             "waypoint")


@dataclass
class Waypoints:
    """Minimum-snap path through waypoints, rest to rest (Mellinger and Kumar 2011).

    Give either ``times`` (one per waypoint, strictly increasing) or a cruise
    ``speed`` (then times[0] = 0 and segment i lasts |p_(i+1) - p_i| / speed, twice
    that for the first and the last segment; see the module doc).  For t <
    times[0] the reference holds points[0]; for t >= times[-1] it holds points[-1].

    Attributes:
        points: waypoints (m), a list of >= 2 3-vectors.
        times: their times (s), or empty to use ``speed``.
        speed: cruise speed (m/s) when times is empty; must be 0 when times are given.
        yaw: constant yaw (rad), used when ``yaws`` is empty.
        yaws: yaw per waypoint (rad), or empty; interpolated by the same
            minimum-snap QP (as given: angles are not unwrapped).
        degree: polynomial degree per segment (>= 7; default 9, see the module doc).

    ``check()`` solves the QP (and is called by ReferenceTrajectory); call it again
    after changing a field.
    """
    points: list[list[float]] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    speed: float = 0.0
    yaw: float = 0.0
    yaws: list[float] = field(default_factory=list)
    degree: int = 9

    # -- validation ------------------------------------------------------
    def _key(self):
        return repr((self.points, self.times, self.speed, self.yaw, self.yaws, self.degree))

    def check(self):
        """Validate, allocate times, solve the QP (cached until a field changes)."""
        key = self._key()
        if getattr(self, "_solved_key", None) == key:
            return self
        o = "Waypoints"
        try:
            npts = len(self.points)
        except TypeError:
            raise ValueError(f"{o}.points must be a list of 3-vectors, got "
                             f"{self.points!r}") from None
        if npts < 2:
            raise ValueError(f"{o}.points needs at least 2 waypoints, got {npts}")
        P = np.array([_vec3(o, f"points[{i}]", p) for i, p in enumerate(self.points)])
        from .validation import check_magnitude
        for i, p in enumerate(P):
            check_magnitude(p, f"{o}.points[{i}]")
        if isinstance(self.degree, (bool, str)) or int(self.degree) != self.degree:
            raise ValueError(f"{o}.degree must be an integer, got {self.degree!r}")
        d, N = int(self.degree), npts - 1
        if not 7 <= d <= 15:
            raise ValueError(f"{o}.degree must be between 7 and 15, got {self.degree!r}")
        if (d + 1) * N < 6 * N + 4:
            raise ValueError(f"{o}.degree = {d} is too low for {N} segment(s): rest to rest "
                             "with continuity up to snap needs degree >= 9 for one segment "
                             "(>= 7 from two segments on)")
        if len(self.times) > 0:
            if len(self.times) != npts:
                raise ValueError(f"{o}.times has {len(self.times)} entries but points has "
                                 f"{npts}: give one time per waypoint")
            if self.speed != 0.0:
                raise ValueError(f"{o}: give either times or speed, not both (times has "
                                 f"{len(self.times)} entries, speed = {self.speed!r})")
            times = np.array([_finite(o, f"times[{i}]", v) for i, v in enumerate(self.times)])
            for i in range(1, npts):
                if not times[i] > times[i - 1]:
                    raise ValueError(f"{o}.times must increase strictly: times[{i}] = "
                                     f"{times[i]:g} <= times[{i - 1}] = {times[i - 1]:g}")
        else:
            try:
                speed = float(self.speed)
            except (TypeError, ValueError):
                speed = math.nan
            if not (math.isfinite(speed) and speed > 0):
                raise ValueError(f"{o}.speed must be a finite number > 0 when times is empty, "
                                 f"got {self.speed!r}")
            dist = np.linalg.norm(np.diff(P, axis=0), axis=1)
            for i in range(N):
                if not dist[i] > 0:
                    raise ValueError(f"{o}.points[{i + 1}] equals points[{i}]: segment {i} has "
                                     "zero length, so speed gives it no time; give times")
            h = dist / speed
            h[0] *= 2.0
            if N > 1:
                h[-1] *= 2.0
            times = np.concatenate([[0.0], np.cumsum(h)])
        _check_reachable(o, times, "times" if len(self.times) > 0 else "speed", self.speed)
        yaw = _finite(o, "yaw", self.yaw)
        if len(self.yaws) > 0:
            if len(self.yaws) != npts:
                raise ValueError(f"{o}.yaws has {len(self.yaws)} entries but points has "
                                 f"{npts}: give one yaw per waypoint, or none")
            Y = np.array([_finite(o, f"yaws[{i}]", v) for i, v in enumerate(self.yaws)])
        else:
            Y = None
        self._solve(P, times, Y, yaw, d)
        self._solved_key = key
        return self

    # -- the QP ----------------------------------------------------------
    def qp_matrices(self):
        """(H, A, B) of the QP per axis, in the stacked normalised coefficients z:
        minimise z^T H z subject to A z = B[:, axis] (the snap integral is
        hbar^-7 z^T H z with hbar the mean segment time).  For tests and inspection."""
        self.check()
        return self._qp

    def _build_qp(self, times, values):
        """H, A, B for waypoint values (npts, naxes) at ``times``."""
        N, n = len(times) - 1, self.degree + 1
        h = np.diff(times)
        hbar = float(np.mean(h))
        hn = h / hbar
        Q = _snap_gram(n)
        H = np.zeros((N * n, N * n))
        for i in range(N):
            H[i * n:(i + 1) * n, i * n:(i + 1) * n] = Q / hn[i] ** 7
        rows, rhs = [], []

        def add(entries, value):
            row = np.zeros(N * n)
            for i, vec in entries:
                row[i * n:(i + 1) * n] += vec
            rows.append(row)
            rhs.append(value)

        zero = np.zeros(values.shape[1])
        for i in range(N):  # waypoints at both ends of each segment
            add([(i, _derivative_row(n, 0, 0.0))], values[i])
            add([(i, _derivative_row(n, 0, 1.0))], values[i + 1])
        for r in range(1, 5):  # rest at both ends
            add([(0, _derivative_row(n, r, 0.0))], zero)
            add([(N - 1, _derivative_row(n, r, 1.0) / hn[N - 1] ** r)], zero)
        for i in range(N - 1):  # continuity of d^r/dt^r (in units of hbar^-r)
            for r in range(1, 5):
                add([(i, _derivative_row(n, r, 1.0) / hn[i] ** r),
                     (i + 1, -_derivative_row(n, r, 0.0) / hn[i + 1] ** r)], zero)
        A, B = np.array(rows), np.array(rhs)
        scale = np.max(np.abs(A), axis=1)  # unit rows: Drake's default feasibility
        return H, A / scale[:, None], B / scale[:, None], hbar  # tolerance is 1e-12

    def _solve(self, P, times, Y, yaw, d):
        N, n = len(P) - 1, d + 1
        values = P if Y is None else np.column_stack([P, Y])
        naxes = values.shape[1]
        # Solve for (values - offset) / scale (the QP is linear in the data), so the
        # residuals are relative to the waypoints' extent.
        offset = values[0].copy()
        scale = max(1.0, float(np.max(np.abs(values - offset))))
        H, A, B, hbar = self._build_qp(times, (values - offset) / scale)
        # One program per axis (same H and A, different data): Drake's direct KKT solve
        # grows like the cube of the size, so four small programs beat one big one.
        options = SolverOptions()
        options.SetOption(SolverId("EqConstrainedQP"), "FeasibilityTol", 1e-10)
        Z = np.zeros((N * n, naxes))
        for axis in range(naxes):
            prog = MathematicalProgram()
            z = prog.NewContinuousVariables(N * n, f"c{axis}")
            prog.AddQuadraticCost(2.0 * H, np.zeros(N * n), z, is_convex=True)
            prog.AddLinearEqualityConstraint(A, B[:, axis], z)
            result = Solve(prog, None, options)
            if not result.is_success():
                raise ValueError(
                    f"Waypoints: the minimum-snap QP failed ({result.get_solver_id().name()}: "
                    f"{result.get_solution_result()}); times = {times.tolist()}")
            Z[:, axis] = result.GetSolution(z)
        residual = np.max(np.abs(A @ Z - B))
        if not residual < 1e-8:
            raise ValueError(f"Waypoints: the minimum-snap QP's constraints hold only to "
                             f"{residual:.3g} (ill-conditioned times {times.tolist()}?)")
        Z *= scale
        Z[0::n] += offset  # the constant coefficient of every segment
        self._qp = self._build_qp(times, values)[:3]
        self._solver = result.get_solver_id().name()
        self._hbar = hbar
        self._times = times
        self._tlist = times.tolist()
        self._h = np.diff(times)
        #: normalised coefficients, shape (N, naxes, n)
        self._coefs = Z.reshape(N, n, naxes).transpose(0, 2, 1).copy()
        # M[i] (18, n): jet = M[i] @ (1, s, s^2, ...) on segment i.
        self._M = []
        for i in range(N):
            M = np.zeros((REFERENCE_SIZE, n))
            for r in range(5):
                for j in range(3):
                    c = self._coefs[i, j]
                    M[3 * r + j, :n - r] = [c[k + r] * _falling(k + r, r)
                                            for k in range(n - r)]
                    M[3 * r + j] /= self._h[i] ** r
            for r in range(3):
                if Y is None:
                    M[YAW + r, 0] = yaw if r == 0 else 0.0
                else:
                    c = self._coefs[i, 3]
                    M[YAW + r, :n - r] = [c[k + r] * _falling(k + r, r) for k in range(n - r)]
                    M[YAW + r] /= self._h[i] ** r
            self._M.append(M)
        self._Mlist = [[row.tolist() for row in M] for M in self._M]
        y0, y1 = (yaw, yaw) if Y is None else (Y[0], Y[-1])
        self._hold = ([*P[0], *[0.0] * 12, y0, 0.0, 0.0], [*P[-1], *[0.0] * 12, y1, 0.0, 0.0])

    # -- evaluation ------------------------------------------------------
    @property
    def breaks(self):
        """The waypoint times actually used (s)."""
        self.check()
        return self._times.copy()

    @property
    def solver_name(self):
        self.check()
        return self._solver

    def end_time(self):
        self.check()
        return float(self._times[-1])

    def jet(self, t):
        """The 18-vector at time t (float, AutoDiffXd or Expression)."""
        if not hasattr(self, "_M"):
            self.check()
        t = _time(t)
        tl = self._tlist
        N = len(tl) - 1
        if isinstance(t, sym.Expression):
            return self._jet_symbolic(t)
        i = bisect.bisect_right(tl, _value(t)) - 1
        if i < 0:
            return _finish(self._hold[0], t)
        if i >= N:
            return _finish(self._hold[1], t)
        s = (t - tl[i]) / self._h[i]
        if _is_float(t):
            return self._M[i] @ (s ** np.arange(self.degree + 1))
        return _finish([_horner_list(row, s) for row in self._Mlist[i]], t)

    def segment_jet(self, i, s):
        """The 18-vector of segment i's polynomials at normalised time s (no clamping:
        ``s = 1`` gives the left limit at waypoint i + 1, ``s = 0`` the right limit at i)."""
        self.check()
        return self._M[i] @ (float(s) ** np.arange(self.degree + 1))

    @property
    def coefficients(self):
        """Solution of the QP, shape (segments, axes, degree + 1): segment i, axis
        (x, y, z[, yaw]) is sum_k c[i, axis, k] s^k, s = (t - t_i)/h_i."""
        self.check()
        return self._coefs.copy()

    def _jet_symbolic(self, t):
        tl = self._tlist
        N = len(tl) - 1
        seg = [[_horner_list(row, (t - tl[i]) * (1.0 / self._h[i])) for row in self._Mlist[i]]
               for i in range(N)]
        out = []
        for k in range(REFERENCE_SIZE):
            e = _expr(self._hold[1][k])
            for i in range(N - 1, -1, -1):
                e = sym.if_then_else(t < tl[i + 1], _expr(seg[i][k]), e)
            out.append(sym.if_then_else(t < tl[0], _expr(self._hold[0][k]), e))
        return np.array(out, dtype=object)

    def snap_cost(self):
        """int |d4x_d/dt4|^2 dt over the reference (the three position axes)."""
        self.check()
        H = self._qp[0]
        N, n = len(self._M), self.degree + 1
        z = self._coefs[:, :3, :].transpose(0, 2, 1).reshape(N * n, 3)
        return float(np.einsum("ia,ij,ja->", z, H, z)) / self._hbar ** 7

    def to_piecewise_polynomial(self):
        """x_d(t) as a Drake PiecewisePolynomial (3 rows, floats; derivative() works)."""
        from pydrake.polynomial import Polynomial
        from pydrake.trajectories import PiecewisePolynomial
        self.check()
        polys = []
        for i in range(len(self._M)):
            scale = self._h[i] ** -np.arange(self.degree + 1)
            polys.append(np.array([[Polynomial(self._coefs[i, j] * scale)] for j in range(3)]))
        return PiecewisePolynomial(polys, self._tlist)

    def peak_acceleration(self):
        """Per-axis max |a_d| over the reference: candidates are the roots of the jerk
        polynomial in each segment plus a 65-point grid per segment (a safety net)."""
        self.check()
        from numpy.polynomial import polynomial as npoly
        best = np.zeros(3)
        when = np.full(3, float(self._times[0]))
        down, down_t = 0.0, float(self._times[0])
        grid = np.linspace(0.0, 1.0, 65)
        for i, M in enumerate(self._M):
            for j in range(3):
                cand = [grid]
                jerk = np.trim_zeros(M[9 + j], "b")
                if jerk.size > 1:
                    roots = npoly.polyroots(jerk)
                    real = roots[np.abs(roots.imag) < 1e-7].real
                    cand.append(real[(real > 0.0) & (real < 1.0)])
                s = np.concatenate(cand)
                a = npoly.polyval(s, M[6 + j])
                k = int(np.argmax(np.abs(a)))
                if abs(a[k]) > best[j]:
                    best[j], when[j] = abs(a[k]), self._times[i] + s[k] * self._h[i]
                if j == 2:
                    k = int(np.argmax(a))
                    if a[k] > down:
                        down, down_t = float(a[k]), self._times[i] + s[k] * self._h[i]
        return PeakAcceleration(best, when, down, float(down_t))


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def initial_state(reference):
    """(x_d(0), v_d(0)) as float 3-vectors: where to start the vehicle."""
    j = reference.check().jet(0.0)
    return np.array(j[POSITION], dtype=float), np.array(j[VELOCITY], dtype=float)


def _outer_levels(law):
    """(field name, outer saturation levels per axis) of a translational law."""
    name = type(law).__name__
    for field_name in ("M2", "M"):
        if hasattr(law, field_name):
            return field_name, _vec3(name, field_name, getattr(law, field_name))
    raise TypeError(f"check_thrust_margin: {name} has neither check_reference() nor "
                    "saturation levels M2 / M to compare the reference with")


def check_thrust_margin(reference, translational_law, gravity=STANDARD_GRAVITY, per_axis=True):
    """Check that the reference's acceleration fits inside the stage's saturation.

    Two conditions, with ``M`` the stage's outer saturation levels (``M2`` of
    NestedSaturation, ``M`` of SaturatedPD):

    * vertical (condition (i) of Theorem 4.3.1 for a reference): delegated to
      ``translational_law.check_reference(peak |a_d,j| per axis (3,), gravity)`` when
      the law has that method (it checks ``max |a_d3| < g - M_3``); otherwise checked
      here as ``g - max_t a_d3(t) > M_3`` (signed, z down);
    * per axis (``per_axis=True``): ``max_t |a_d,j(t)| < M_j``, the feed-forward
      stays inside the feedback's authority.  The stages feed a_d forward outside
      their saturations, so this is not needed for stability; it bounds the peak
      thrust, ``|T_d,j| <= m (|a_d,j| + M_j) < 2 m M_j``, and refuses references far
      beyond what the gains were tuned for (a 10 m circle at 15 m/s asks 22.5 m/s^2,
      2.3 g, sideways).

    Returns:
        the reference's :class:`PeakAcceleration`.
    Raises:
        ValueError: saying by how much and at which time along the reference the
            margin is exceeded (all failed conditions in one message).
    """
    peak = reference.check().peak_acceleration()
    name = type(reference).__name__
    law_name = type(translational_law).__name__
    problems = []
    check = getattr(translational_law, "check_reference", None)
    if check is not None:
        try:
            params = inspect.signature(check).parameters
        except (TypeError, ValueError):
            params = {}
        try:
            if "time" in params:
                check(np.array(peak.abs, dtype=float), float(gravity), time=float(peak.times[2]))
            else:
                check(np.array(peak.abs, dtype=float), float(gravity))
        except ValueError as e:
            problems.append(f"{e} (peak |a_d3| at t = {peak.times[2]:.6g} s along the "
                            "reference)" if "time" not in params else str(e))
    levels = None
    if check is None or per_axis:
        field_name, levels = _outer_levels(translational_law)
    if check is None:
        margin = gravity - peak.max_down - levels[2]
        if not margin > 0:
            problems.append(
                f"vertical: g - max a_d3 = {gravity:g} - {peak.max_down:.6g} (at t = "
                f"{peak.max_down_time:.6g} s along the reference) must exceed {law_name}."
                f"{field_name}[2] = {levels[2]:g} m/s^2; short by {-margin:.6g} m/s^2 "
                "(the thrust could vanish)")
    if per_axis:
        for j in range(3):
            if not peak.abs[j] < levels[j]:
                problems.append(
                    f"axis {j + 1}: |a_d{j + 1}| reaches {peak.abs[j]:.6g} m/s^2 at t = "
                    f"{peak.times[j]:.6g} s along the reference, exceeding {law_name}."
                    f"{field_name}[{j}] = {levels[j]:g} m/s^2 by "
                    f"{peak.abs[j] - levels[j]:.6g} m/s^2")
    if problems:
        raise ValueError(f"check_thrust_margin: reference {name} does not fit inside the "
                         f"saturation of {law_name}: " + "; ".join(problems))
    return peak


# --------------------------------------------------------------------------
# the Drake system
# --------------------------------------------------------------------------
@TemplateSystem.define("ReferenceTrajectory_")
def ReferenceTrajectory_(T):

    class Impl(LeafSystem_[T]):
        """A reference source: no inputs, output ``reference`` = law.jet(t) (18 numbers,
        layout in the module doc).

        Args:
            law: :class:`Waypoints`, :class:`Circle`, :class:`FigureEight`,
                :class:`Helix` or :class:`Hover` (default: Hover at the origin).

        .. pydrake_system::

            name: ReferenceTrajectory
            output_ports:
            - reference
        """

        def _construct(self, law=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.law = (Hover() if law is None else law).check()
            self.DeclareVectorOutputPort("reference", REFERENCE_SIZE, self._calc,
                                         prerequisites_of_calc={self.time_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, converter=converter)

        def _calc(self, context, output):
            output.SetFromVector(self.law.jet(context.get_time()))

    return Impl


ReferenceTrajectory = ReferenceTrajectory_[None]
