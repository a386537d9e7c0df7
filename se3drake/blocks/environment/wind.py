"""Wind: the velocity of the air in the inertial frame (m/s, z down), as a Drake signal.

Three models, plain dataclasses (YAML-tagged in scenario files, e.g.
``wind: !ConstantWind {velocity: [3.0, 0.0, 0.0]}``), each with ``check()``
raising ValueError naming the field and its value:

* :class:`ConstantWind` -- a constant air velocity.
* :class:`GustWind` -- a base velocity plus a gust switched on at ``onset``:
  a step (``rise_time = 0``), a linear ramp, or the "1 - cosine" shape of the
  discrete gust of MIL-F-8785C (3.7, atmospheric disturbances), ``(1 - cos(pi c)) / 2``
  with c the elapsed fraction of the rise.
* :class:`DrydenWind` -- a mean wind plus Dryden turbulence, the low-altitude
  forms of MIL-F-8785C ("Military Specification: Flying Qualities of Piloted
  Airplanes", 1980, 3.7 atmospheric disturbances, Dryden form) and
  MIL-HDBK-1797 (1997).

:func:`add_wind` adds the signal to a builder and returns ``(port, sources)``
(``sources``: a list of ``(RandomSource, seed)`` for
:func:`se3drake.blocks.estimation.sensors.seed_random_sources`, as in
:mod:`se3drake.blocks.environment.disturbances`).  Constant and gust winds are one stateless
:class:`WindSource` (a function of time; it converts to AutoDiffXd and
Expression, so the compiled fast path traces it with time as a symbolic
variable).  The Dryden wind is made of Drake primitives only (no Python
callback): ``RandomSource`` (Gaussian, sampled and held at ``period``) ->
``LinearSystem`` (the three shaping filters) -> ``AffineSystem`` (rotation from
the mean-wind axes to the inertial frame, plus the mean wind).

This is the structure of RotorPy's wind profiles (``rotorpy/wind``: a wind
object's ``update(t, position)`` returns the air velocity in world coordinates,
and the vehicle forms the body airspeed ``R^T (v - w)`` for its drag model), made
into Drake blocks; the drag model that consumes it is :mod:`se3drake.blocks.environment.drag`.
(RotorPy's Dryden gusts, ``rotorpy/wind/dryden_utils.py``, take the intensities
as given, a speed V = 1 m/s and uniform noise not scaled with the step; here the
standard's intensities and scale lengths and a noise calibrated to the period.)

Dryden turbulence (MIL-F-8785C, low altitude, h < 1000 ft)
----------------------------------------------------------
With h the altitude in **feet** and W20 the mean wind speed at 20 ft (6.1 m):

* scale lengths (ft): ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``;
* intensities: ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``;
* spectra in the temporal frequency omega (rad/s), Taylor's frozen turbulence
  carried past the vehicle at the speed V::

      Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u omega / V)^2)
      Phi_w(omega) = sigma_w^2 (L_w / (pi V)) (1 + 3 (L_w omega / V)^2) / (1 + (L_w omega / V)^2)^2

  (Phi_v as Phi_w with L_v, sigma_v), normalised so that ``sigma^2 = int_0^inf Phi d omega``;
  the autocorrelations are ``R_u(tau) = sigma_u^2 exp(-V tau / L_u)`` and
  ``R_w(tau) = sigma_w^2 (1 - V tau / (2 L_w)) exp(-V tau / L_w)``.

MIL-HDBK-1797 writes the same low-altitude model with ``2 L_v = L_u`` and
``2 L_w = h`` and doubled lengths in the spectra of v and w; the spectra are
identical.  The low-altitude turbulence axes are aligned with the mean wind:
here u is along the horizontal mean-wind direction, v horizontal to its right
and w down (the inertial e3), a right-handed triad.

**Frozen-turbulence speed.**  V is the speed at which the frozen field is
carried past the vehicle.  For a vehicle hovering (or moving slowly) in a mean
wind it is the mean wind speed, the default (``airspeed = 0``); a vehicle
flying at airspeed V through the air sets ``airspeed = V`` (the standard's
airframe-axis convention, here taken along the mean-wind axes).

Shaping filters.  Driven by a unit-intensity white noise n
(``E[n(t) n(s)] = delta(t - s)``, two-sided spectral density 1), the filters::

    H_u(s) = sigma_u sqrt(2 T_u) / (1 + T_u s),                T_u = L_u / V
    H_w(s) = sigma_w sqrt(T_w) (1 + sqrt(3) T_w s) / (1 + T_w s)^2,   T_w = L_w / V

give exactly Phi_u and Phi_w (the standard's ``1/sqrt(pi)`` belongs to its
one-sided normalisation: ``Phi = |H|^2 / pi`` for a unit-intensity input).
They are realised in controllable canonical form, strictly proper (no
feedthrough of the noise).

White noise from a sampled source.  The RandomSource gives independent N(0, 1)
samples held for ``period`` = dt.  Held samples of variance s^2 have spectral
density ``s^2 dt`` at low frequency (flat up to about 1/dt), so the input is
scaled by ``1/sqrt(dt)`` (s^2 dt = 1, the intensity the filters assume): the
filters' B matrices are divided by sqrt(dt).  The approximation error is of
order ``dt / T``: for the first-order filter the exact time-averaged variance is
``sigma^2 (1 - dt/(3T) + O(dt/T)^2)``; :meth:`DrydenWind.check` requires
``dt <= 0.05 T_w`` (the shortest correlation time), which keeps the variances
within 2.5 % of the model (w, the worst: its filter rolls off only as 1/omega;
:meth:`DrydenWind.sampled_variances` computes the exact values).

The filters start at rest (zero turbulence, reaching the stationary statistics
after a few T_u) unless the caller draws their initial state from the
stationary distribution with :func:`set_stationary_turbulence`.  The mean wind
does not vary with altitude (no wind shear), and the altitude is a fixed
parameter (the turbulence does not follow the vehicle's height).
"""

import copy
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import pydrake.symbolic as sym
from pydrake.common import RandomDistribution
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.primitives import (
    AffineSystem,
    ConstantVectorSource,
    LinearSystem,
    RandomSource,
)

from se3drake.core._system import symbolic_quiet, template_system
from se3drake.core.checks import vector3
from se3drake.core.parameters import NUMERIC, law_parameters, with_law_parameters
from se3drake.core.scalar import select

#: feet per metre (exact: 1 ft = 0.3048 m).
FEET_PER_METRE = 1.0 / 0.3048


#: the low-altitude Dryden model of MIL-F-8785C holds below 1000 ft.
LOW_ALTITUDE_LIMIT = 1000.0 * 0.3048


#: the sampling period of the white noise may be at most this fraction of L_w / V.
MAX_PERIOD_FRACTION = 0.05


GUST_SHAPES = ("linear", "cosine")


def _number(owner, name, value, minimum=None, strict=False, maximum=None):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be a number, got {value!r}") from None
    bad = not math.isfinite(v)
    if minimum is not None:
        bad = bad or (v <= minimum if strict else v < minimum)
    if maximum is not None:
        bad = bad or v > maximum
    if bad:
        rng = []
        if minimum is not None:
            rng.append(f"{'>' if strict else '>='} {minimum:g}")
        if maximum is not None:
            rng.append(f"<= {maximum:g}")
        raise ValueError(f"{owner}.{name} must be a finite number"
                         + (f" {' and '.join(rng)}" if rng else "") + f", got {value!r}")
    return v


def _clamp01(x):
    """min(max(x, 0), 1) for float, AutoDiffXd and Expression (no value branch)."""
    if isinstance(x, sym.Expression):
        return sym.min(sym.max(x, 0.0), 1.0)
    return min(max(x, 0.0), 1.0)


def _cos(x):
    return sym.cos(x) if isinstance(x, sym.Expression) else np.cos(x)


def _real(c):
    """A velocity component as a number: a float, or (a run-time parameter in the
    compiled loop's trace) the Expression itself."""
    return c if isinstance(c, sym.Expression) else float(c)


class _VectorFields:
    """A wind whose 3-vector fields ``RUNTIME_FIELDS`` are run-time parameters of the
    compiled loop (:mod:`se3drake.core.parameters`)."""
    RUNTIME_FIELDS = ()

    def runtime_parameters(self):
        self.check()
        return {k: np.asarray(getattr(self, k), dtype=float).reshape(3)
                for k in self.RUNTIME_FIELDS}

    def with_runtime_parameters(self, values):
        """A copy whose velocity is computed with these vectors (symbolic in the trace)."""
        w = copy.copy(self)
        for k, v in values.items():
            setattr(w, k, list(np.asarray(v, dtype=object).reshape(3)))
        return w


# ---------------------------------------------------------------------------
# Models
# ---------------------------------------------------------------------------
@dataclass
class ConstantWind(_VectorFields):
    """A constant air velocity.

    Attributes:
        velocity: air velocity (m/s) in the inertial frame (z down).
    """
    velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    RUNTIME_FIELDS = ("velocity",)

    def check(self):
        vector3("ConstantWind", "velocity", self.velocity)
        return self

    def velocity_at(self, t):
        """The air velocity at time t (any scalar type)."""
        return np.array([_real(c) + 0.0 * t for c in self.velocity])

    def breakpoints(self):
        """Times where the signal is not smooth (none)."""
        return []


@dataclass
class GustWind(_VectorFields):
    """A base wind plus a gust switched on at ``onset``.

    ``w(t) = base + s(t) gust`` with ``s`` the gust profile: ``s = 1`` for
    ``t >= onset`` when ``rise_time = 0`` (a step; right-continuous, so the value
    at ``onset`` is the gusty one); otherwise, with ``c = clamp((t - onset) /
    rise_time, 0, 1)``, ``s = c`` (``shape: linear``) or ``s = (1 - cos(pi c)) / 2``
    (``shape: cosine``, the rising half of the "1 - cosine" discrete gust of
    MIL-F-8785C, smooth at both ends).  Written with ``if_then_else``/``min``/``max`` on
    Expression, so it traces with time symbolic.

    A Simulator's steps land on the onset and on the end of the rise
    (:class:`WindSource`).  A step (rise_time = 0) is discontinuous in time: the
    Runge-Kutta stage at the end of the step that lands on the onset already sees
    the gust, an error of one stage bounded by the integrator's error control
    (about 5e-6 s of gust at Drake's default accuracy); a ramp integrates exactly.

    Attributes:
        base: air velocity before the gust (m/s), inertial frame.
        gust: velocity added by the gust (m/s), inertial frame.
        onset: time (s) at which the gust starts.
        rise_time: time (s) to reach the full gust; 0 is a step.
        shape: ``linear`` or ``cosine`` (used when rise_time > 0).
    """
    base: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    gust: list[float] = field(default_factory=lambda: [3.0, 0.0, 0.0])
    onset: float = 1.0
    rise_time: float = 0.0
    shape: str = "linear"

    #: the velocities are run-time parameters; the onset and the rise (the
    #: Simulator's breakpoints) and the shape are structure.
    RUNTIME_FIELDS = ("base", "gust")

    def check(self):
        vector3("GustWind", "base", self.base)
        vector3("GustWind", "gust", self.gust)
        _number("GustWind", "onset", self.onset)
        _number("GustWind", "rise_time", self.rise_time, minimum=0.0)
        if self.shape not in GUST_SHAPES:
            raise ValueError(f"GustWind.shape must be one of {GUST_SHAPES}, got {self.shape!r}")
        return self

    def profile(self, t):
        """The gust fraction s(t) in [0, 1] (any scalar type)."""
        t0, tr = float(self.onset), float(self.rise_time)
        if tr == 0.0:
            return select(t >= t0, 1.0 + 0.0 * t, 0.0 * t)
        c = _clamp01((t - t0) * (1.0 / tr))
        if self.shape == "linear":
            return c
        return 0.5 * (1.0 - _cos(np.pi * c))

    def velocity_at(self, t):
        """The air velocity at time t (any scalar type)."""
        s = self.profile(t)
        return np.array([_real(b) + s * _real(g) for b, g in zip(self.base, self.gust)])

    def breakpoints(self):
        """Times where the signal is not smooth: the onset and the end of the rise."""
        tr = float(self.rise_time)
        return [float(self.onset)] + ([float(self.onset) + tr] if tr > 0 else [])


@dataclass
class DrydenWind:
    """Mean wind plus Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797 low altitude).

    See the module doc for the equations.  The turbulence is a stationary
    Gaussian process with the Dryden spectra in the mean-wind axes (u along the
    mean wind, v to its right, w down), rotated into the inertial frame.

    Attributes:
        mean_speed: W20, the mean wind speed (m/s) at 20 ft (6.1 m); sets the
            intensities (``sigma_w = 0.1 W20``) and is the mean wind at every altitude.
        direction: azimuth (degrees) of the direction the air moves **toward**,
            from the inertial x axis toward y (x north, y east: a compass bearing).
        altitude: h (m), fixed, 0 < h <= 304.8 m (1000 ft); sets the scale lengths.
        airspeed: frozen-turbulence speed V (m/s); 0 means the mean wind speed
            (a vehicle hovering in the wind).
        intensity: optional override (sigma_u, sigma_v, sigma_w) (m/s) of the
            standard's intensities.
        period: sampling period dt (s) of the white noise, at most
            ``0.05 L_w / V`` (see module doc).
        seed: seed of the random source.
    """
    mean_speed: float = 5.0
    direction: float = 0.0
    altitude: float = 10.0
    airspeed: float = 0.0
    intensity: Optional[list[float]] = None
    period: float = 0.005
    seed: int = 11

    #: the seed is the random source's (a block that stays a Drake system); the other
    #: numbers make the shaping filters' matrices (Drake's LinearSystem, AffineSystem),
    #: constants of the compiled loop's code, so part of its structure.
    RUNTIME_FIELDS = ("seed",)

    # -- parameters -----------------------------------------------------------
    def check(self):
        _number("DrydenWind", "mean_speed", self.mean_speed, minimum=0.0)
        _number("DrydenWind", "direction", self.direction)
        _number("DrydenWind", "altitude", self.altitude, minimum=0.0, strict=True,
                maximum=LOW_ALTITUDE_LIMIT)
        _number("DrydenWind", "airspeed", self.airspeed, minimum=0.0)
        _number("DrydenWind", "period", self.period, minimum=0.0, strict=True)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"DrydenWind.seed must be an integer, got {self.seed!r}")
        if self.intensity is not None:
            s = vector3("DrydenWind", "intensity", self.intensity)
            if np.any(s < 0):
                raise ValueError(f"DrydenWind.intensity must be >= 0, got {self.intensity!r}")
        if self.turbulent():
            if not self.frozen_speed() > 0:
                raise ValueError("DrydenWind.airspeed must be > 0 when mean_speed is 0 and "
                                 f"the turbulence is not zero, got {self.airspeed!r}")
            limit = MAX_PERIOD_FRACTION * min(self.time_constants())
            if self.period > limit:
                raise ValueError(f"DrydenWind.period must be <= {MAX_PERIOD_FRACTION} L_w / V = "
                                 f"{limit:.6g} s for these scale lengths, got {self.period!r}")
        return self

    def frozen_speed(self):
        """V (m/s): ``airspeed`` if set, else the mean wind speed."""
        return float(self.airspeed) if self.airspeed > 0 else float(self.mean_speed)

    def scale_lengths(self):
        """(L_u, L_v, L_w) in metres (MIL-F-8785C low altitude, computed in feet)."""
        h = float(self.altitude) * FEET_PER_METRE
        Lu = h / (0.177 + 0.000823 * h) ** 1.2
        return np.array([Lu, Lu, h]) / FEET_PER_METRE

    def intensities(self):
        """(sigma_u, sigma_v, sigma_w) in m/s: the override, or the standard's forms."""
        if self.intensity is not None:
            return np.asarray(self.intensity, dtype=float).reshape(3)
        h = float(self.altitude) * FEET_PER_METRE
        sw = 0.1 * float(self.mean_speed)
        su = sw / (0.177 + 0.000823 * h) ** 0.4
        return np.array([su, su, sw])

    def turbulent(self):
        return bool(np.any(self.intensities() > 0))

    def time_constants(self):
        """(T_u, T_v, T_w) = L / V in seconds."""
        return self.scale_lengths() / self.frozen_speed()

    def axes(self):
        """3x3 matrix whose columns are the u, v, w axes in the inertial frame."""
        psi = np.deg2rad(float(self.direction))
        u = np.array([np.cos(psi), np.sin(psi), 0.0])
        v = np.array([-np.sin(psi), np.cos(psi), 0.0])
        return np.column_stack([u, v, np.array([0.0, 0.0, 1.0])])

    def mean_velocity(self):
        """The mean air velocity (m/s), inertial frame: W20 along ``direction``."""
        return float(self.mean_speed) * self.axes()[:, 0]

    # -- shaping filters --------------------------------------------------------
    def filters(self):
        """[(A, B, C, D)] for u, v, w: the shaping filters for unit-intensity white noise."""
        T = self.time_constants()
        s = self.intensities()
        out = [(np.array([[-1.0 / T[0]]]), np.array([[s[0] * np.sqrt(2.0 / T[0])]]),
                np.array([[1.0]]), np.zeros((1, 1)))]
        for k in (1, 2):
            Tk = T[k]
            A = np.array([[0.0, 1.0], [-1.0 / Tk ** 2, -2.0 / Tk]])
            B = np.array([[0.0], [1.0]])
            C = (s[k] / Tk ** 1.5) * np.array([[1.0, np.sqrt(3.0) * Tk]])
            out.append((A, B, C, np.zeros((1, 1))))
        return out

    def state_space(self):
        """(A, B, C, D) of the 3-input, 3-output filter block (5 states): the three
        filters side by side, input scaled by 1/sqrt(period) (module doc), output the
        turbulence (u, v, w) in the mean-wind axes."""
        fs = self.filters()
        n = sum(f[0].shape[0] for f in fs)
        A, B, C = np.zeros((n, n)), np.zeros((n, 3)), np.zeros((3, n))
        i = 0
        for k, (a, b, c, _) in enumerate(fs):
            m = a.shape[0]
            A[i:i + m, i:i + m] = a
            B[i:i + m, k:k + 1] = b / np.sqrt(float(self.period))
            C[k:k + 1, i:i + m] = c
            i += m
        return A, B, C, np.zeros((3, 3))

    def autocorrelation(self, tau):
        """Model autocorrelations (R_u, R_v, R_w) at lags tau (s), shape (3, len(tau))."""
        tau = np.abs(np.asarray(tau, dtype=float).reshape(-1))
        T = self.time_constants()
        s2 = self.intensities() ** 2
        x = tau / T[0]
        ru = s2[0] * np.exp(-x)
        rv, rw = (s2[k] * (1.0 - 0.5 * tau / T[k]) * np.exp(-tau / T[k]) for k in (1, 2))
        return np.vstack([ru, rv, rw])

    def stationary_covariance(self):
        """Stationary covariance of the filter block's state for continuous white noise
        of unit intensity: ``A P + P A^T + B0 B0^T = 0`` (B0 the unscaled input matrix)."""
        A, B, _, _ = self.state_space()
        B0 = B * np.sqrt(float(self.period))
        return _lyapunov(A, B0 @ B0.T)

    def sampled_variances(self):
        """Exact time-averaged variances (3,) of the filter outputs when driven, as
        built, by N(0, 1) samples held for ``period`` and scaled by 1/sqrt(period)
        (the zero-order-hold discretisation by Drake's ``DiscreteTimeApproximation``)."""
        from pydrake.systems.analysis import DiscreteTimeApproximation
        A, B, C, D = self.state_space()
        h = float(self.period)

        def zoh(t):
            d = DiscreteTimeApproximation(LinearSystem(A, B, C, D), t)
            return d.A(), d.B()
        Phi, Gam = zoh(h)
        P = _discrete_lyapunov(Phi, Gam @ Gam.T)           # at the sample instants
        acc = np.zeros(3)
        nodes, weights = np.polynomial.legendre.leggauss(12)
        for xg, wg in zip(nodes, weights):
            Ph, Gm = zoh(0.5 * h * (xg + 1.0))
            acc += 0.5 * wg * np.diag(C @ (Ph @ P @ Ph.T + Gm @ Gm.T) @ C.T)
        return acc


def _lyapunov(A, Q):
    """P with ``A P + P A^T + Q = 0`` (small dense systems; Kronecker form)."""
    n = A.shape[0]
    K = np.kron(np.eye(n), A) + np.kron(A, np.eye(n))
    P = np.linalg.solve(K, -Q.reshape(-1)).reshape(n, n)
    return 0.5 * (P + P.T)


def _discrete_lyapunov(Phi, Q):
    """P with ``P = Phi P Phi^T + Q`` (small dense systems; Kronecker form)."""
    n = Phi.shape[0]
    P = np.linalg.solve(np.eye(n * n) - np.kron(Phi, Phi), Q.reshape(-1)).reshape(n, n)
    return 0.5 * (P + P.T)


# ---------------------------------------------------------------------------
# Drake blocks
# ---------------------------------------------------------------------------
def _wind_spec(wind):
    """The wind law of a WindSource, checked (its constructor, :func:`wind_parameters`)."""
    w = (ConstantWind() if wind is None else wind).check()
    if not hasattr(w, "velocity_at"):
        raise TypeError(f"WindSource: {type(wind).__name__} is not a deterministic "
                        "wind model (use add_wind for DrydenWind)")
    return w


def wind_parameters(wind, name="wind"):
    """The run-time parameters of the blocks :func:`add_wind` adds, without building
    them: ``{block name: {parameter: float array}}`` (the WindSource's, or a still
    Dryden wind's ConstantVectorSource value; a turbulent one's blocks have none)."""
    wind = _wind_model(wind)
    if not isinstance(wind, DrydenWind):
        return {name: law_parameters("wind", _wind_spec(wind))}
    if not wind.turbulent():
        return {name: {NUMERIC.format(0): np.array(wind.mean_velocity(), dtype=float)}}
    return {}


@template_system("WindSource_")
def WindSource_(T):

    class Impl(LeafSystem_[T]):
        """A deterministic wind w(t) (:class:`ConstantWind`, :class:`GustWind`).

        Stateless; the output depends on time only.  For a float system a no-op
        publish event is declared at each breakpoint of the signal (gust onset, end
        of the rise) so that a Simulator's steps land on it (Drake has no one-shot
        timed event; the period is longer than any run).

        .. pydrake_system::

            name: WindSource
            output_ports:
            - wind_velocity
        """

        def _construct(self, wind=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.wind = _wind_spec(wind)
            prereq = ({self.nothing_ticket()} if isinstance(self.wind, ConstantWind)
                      else {self.time_ticket()})
            self.DeclareVectorOutputPort("wind_velocity", 3, self._calc,
                                         prerequisites_of_calc=prereq)
            if T == float:
                for tb in self.wind.breakpoints():
                    if tb > 0:
                        self.DeclarePeriodicPublishEvent(1e12, tb, self._noop)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.wind, converter=converter)

        def runtime_parameters(self):
            """The wind's velocities (``wind.velocity``, ...) now: run-time parameters
            of the compiled loop (:mod:`se3drake.core.parameters`)."""
            return law_parameters("wind", self.wind)

        def use_runtime_parameters(self, values):
            """Compute w(t) with these values (the symbolic clone of the trace)."""
            self.wind = with_law_parameters("wind", self.wind, values)

        def _noop(self, context):
            pass

        @symbolic_quiet(T)
        def _calc(self, context, output):
            output.SetFromVector(self.wind.velocity_at(context.get_time()))

    return Impl


WindSource = WindSource_[None]


WIND_MODELS = (ConstantWind, GustWind, DrydenWind)


def _wind_model(wind):
    if not isinstance(wind, WIND_MODELS):
        raise TypeError(f"add_wind: expected one of {[c.__name__ for c in WIND_MODELS]}, "
                        f"got {type(wind).__name__}")
    return wind.check()


def add_wind(builder, wind, name="wind"):
    """Add the air-velocity signal of ``wind`` to ``builder``.

    Returns:
        (port, sources): ``port`` the air velocity in the inertial frame (3, m/s);
        ``sources`` a list of (RandomSource, seed) to seed with
        :func:`se3drake.blocks.estimation.sensors.seed_random_sources` (empty for deterministic winds).

    Blocks (named with ``name``): ``<name>`` (WindSource, or the AffineSystem that
    rotates and adds the mean for Dryden), ``<name>_random`` (RandomSource,
    Gaussian, period ``wind.period``) and ``<name>_turbulence`` (LinearSystem, the
    shaping filters, output (u, v, w) in the mean-wind axes).
    """
    wind = _wind_model(wind)
    if not isinstance(wind, DrydenWind):
        src = builder.AddSystem(WindSource(wind))
        src.set_name(name)
        return src.GetOutputPort("wind_velocity"), []
    if not wind.turbulent():
        const = builder.AddSystem(ConstantVectorSource(wind.mean_velocity()))
        const.set_name(name)
        return const.get_output_port(0), []
    noise = builder.AddSystem(RandomSource(RandomDistribution.kGaussian, 3, float(wind.period)))
    noise.set_name(f"{name}_random")
    A, B, C, D = wind.state_space()
    filt = builder.AddSystem(LinearSystem(A, B, C, D))
    filt.set_name(f"{name}_turbulence")
    rot = builder.AddSystem(AffineSystem(np.zeros((0, 0)), np.zeros((0, 3)), np.zeros(0),
                                         np.zeros((3, 0)), wind.axes(), wind.mean_velocity()))
    rot.set_name(name)
    builder.Connect(noise.get_output_port(0), filt.get_input_port())
    builder.Connect(filt.get_output_port(), rot.get_input_port())
    return rot.get_output_port(0), [(noise, int(wind.seed))]


def set_stationary_turbulence(system, root_context, wind, seed=None, name="wind"):
    """Draw the Dryden filters' initial state from their stationary distribution.

    ``system``: the filter block (``<name>_turbulence``) or a Diagram holding it as a
    direct child; ``seed`` defaults to ``wind.seed + 1`` (numpy's generator, so the
    draw is reproducible).  Without this the filters start at rest.  Returns the
    state set (empty for a wind without turbulence).
    """
    wind = wind.check()
    if not isinstance(wind, DrydenWind) or not wind.turbulent():
        return np.zeros(0)
    filt = system
    if system.get_name() != f"{name}_turbulence":
        filt = system.GetSubsystemByName(f"{name}_turbulence")
    P = wind.stationary_covariance()
    rng = np.random.default_rng(int(wind.seed) + 1 if seed is None else int(seed))
    L = np.linalg.cholesky(P + 1e-15 * np.trace(P) * np.eye(P.shape[0]))
    x0 = L @ rng.standard_normal(P.shape[0])
    filt.GetMyMutableContextFromRoot(root_context).SetContinuousState(x0)
    return x0
