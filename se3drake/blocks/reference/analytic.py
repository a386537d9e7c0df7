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
the block converts to Expression and the compiled fast path (se3drake.run.compiled)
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

import math
from dataclasses import dataclass, field

import numpy as np

from se3drake.blocks.reference._common import (
    PeakAcceleration,
    _cos,
    _finish,
    _finite,
    _first_time,
    _sin,
    _time,
)
from se3drake.core.checks import vector3
from se3drake.core.limits import limit

POSITION, VELOCITY, ACCELERATION, JERK, SNAP = (slice(0, 3), slice(3, 6), slice(6, 9),
                                                slice(9, 12), slice(12, 15))


YAW, YAW_RATE, YAW_ACCELERATION = 15, 16, 17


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
    center = vector3(owner, "center", law.center)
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
        self._p = (vector3(o, "center", self.center), _finite(o, "a", self.a, positive=True),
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
        self._vals = list(vector3("Hover", "position", self.position)) + [0.0] * 12 + [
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


def _check_reachable(owner, times, given, speed):
    """ValueError when a waypoint time is past the longest run se3drake simulates
    (``MAX_DURATION``): no run reaches that waypoint, so a tracking summary would describe a
    mission that is never flown (times like 1e9 s are a unit mistake, not a plan).  Times
    inside that ceiling but after a run's end are allowed (``--duration`` watches part of
    a mission); the tracking summary then keeps its window inside the run
    (:func:`se3drake.run.summary.first_lap_time`)."""
    top = limit("MAX_DURATION")
    for i, t in enumerate(times):
        if abs(float(t)) > top:
            where = (f"{owner}.times[{i}] = {float(t):g} s" if given == "times" else
                     f"{owner}.speed = {speed!r} m/s puts waypoint {i} at t = {float(t):g} s, "
                     "which")
            raise ValueError(f"{where} is past the longest run se3drake simulates "
                             f"({top:g} s, SE3DRAKE_MAX_DURATION): no run reaches that "
                             "waypoint")
