"""Nested saturation (5.1) with integral action inside the outer saturation.

The law (per axis j; regulation with ``e = x - xbar``, ``e_v = v``; tracking with
``e = x - x_d``, ``e_v = v - v_d`` and ``a_d`` fed forward, as for (5.1) in
:mod:`se3drake.blocks.control.nested_saturation`)::

    s      = K1 e + (K1/K2) e_v                        the inner variable of (5.1)
    T_d    = -m ( g e3 - a_d + sigma2( K2 e_v + sigma1(s) + z ) )
    dz/dt  = (K_I / K1) sigma1(s) sigma1'(s) - lambda ell(z)       (the anti-windup rule)
    ell(z) = max(z - M_I, 0)^2 - max(-z - M_I, 0)^2

with ``sigma_i(s) = M_i tanh(s / M_i)``, ``sigma1'(s) = 1 - tanh^2(s / M1)`` and
``lambda = 4 (K_I/K1) G M1 / (M1 - M_I)^2``, ``G = max tanh (1 - tanh^2) = 2 / (3 sqrt 3)``.
Near the target ``sigma1(s) sigma1'(s) ~ s`` and ``dz/dt ~ K_I (e + e_v / K2)``: z is the
integral of the position error (plus the error over K2).  The state ``z`` of the
translational block is 3 numbers, zero at the start.

The bound of Section 5.1 holds for every state
-----------------------------------------------
z enters *inside* sigma2, so whatever ``e``, ``e_v`` and ``z`` (a wound-up integrator
included) ``|T_dj / m + (g e3 - a_d)_j| < M2j`` and

    T_d3 = -m (g - a_d3 + sigma23(.)) <= -m (g - a_d3 - M23) < 0     (M23 < g - sup a_d3)

so ``inf |T_d| >= m (g - M23 - sup a_d3) > 0`` and ``sup |T_d| <= m (|g e3 - a_d| + |M2|)``:
condition (i) of Theorem 4.3.1 with the numbers of (5.1), and the quaternion extraction's
singularity ``t3 = 1`` stays away.  The attitude stage's conditions are untouched.
(``tests/test_integral_action.py`` checks it on random states, wound-up integrators and
saturated arguments included.)

The anti-windup rule
--------------------
(a) The integrand ``sigma1(s) sigma1'(s)`` is bounded by ``G M1`` and vanishes,
exponentially, when the inner saturation saturates: far from the target, where (5.1)
flies at its cruise speed, the integrator stops instead of winding up.  (b) The leak
``lambda ell(z)`` is zero for ``|z| <= M_I`` and grows quadratically beyond: where
``|z| > Z = (M_I + M1) / 2`` it exceeds the largest integrand (``lambda (Z - M_I)^2 =
(K_I/K1) G M1``), so ``|z(t)| <= max(|z(0)|, Z) < M1`` for every input: the integrator
cannot wind up past Z, however long the loop stays saturated.  (c) ``Z < M1``: far from
the target ``e'' = -sigma2(K2 e_v + M1 sgn(s) + z) + delta`` settles at
``e_v = (sigma2^-1(delta) - M1 sgn(s) - z) / K2``, which points to the target for every
integrator state when ``M1 - Z > |sigma2^-1(delta)|`` (with no disturbance: always).
The leak is C^1 (``ell' = 2 max(|z| - M_I, 0)``), enough for the jet (below); it is
zero near every equilibrium with ``|z*| < M_I``, where the rule is a pure integrator,
so a constant disturbance leaves no offset.

Constant disturbances (what it removes)
---------------------------------------
Along the point-mass loop with a constant acceleration ``delta`` the law does not model
(in the controller's units: a force ``F`` gives ``F / m_c``, a mass error
``(m/m_c - 1) g e3`` with ``rho = m_c / m`` scaling the feedback), an equilibrium with zero
error has ``sigma2(z*) = delta``, ``z* = M2 atanh(delta / M2)``, and no leak iff
``|z*| <= M_I``:

    |delta_j| <= M2j tanh(M_Ij / M2j)            (:meth:`IntegralNestedSaturation.holding_limit`)

is held with no offset (today's (5.1) settles at ``e = (M1/K1) atanh((M2/M1) atanh(delta/M2))``).
Past it the leak balances the integrand at a small offset, up to ``M2 tanh(Z / M2)``.

Convergence (sketch, at the level of the thesis's argument for (5.1))
-----------------------------------------------------------------------
Where sigma2 acts in its linear range and ``rho = 1``: ``ds/dt = (K1/K2)(-sigma1(s) + delta - z)``.
With ``g(s) = sigma1(s) sigma1'(s)``, ``k = K_I / K1`` and ``|delta| <= M_I``, the function

    V = (k / 2) sigma1(s)^2 + (K1 / 2 K2) (z - delta)^2

has ``dV/dt = k g(s) (K1/K2)(-sigma1 + delta - z) + (K1/K2)(z - delta)(k g(s) - lambda ell(z))
= -(K1/K2) (k sigma1(s)^2 sigma1'(s) + lambda (z - delta) ell(z)) <= 0`` (``ell(z)`` has the sign
of ``z - delta`` where it is not zero).  V is radially unbounded in z and, when
``|delta| + Z < M1``, ``ds/dt`` has the sign of ``-s`` for large |s| (``|z| <= Z``), so the
trajectories are bounded and LaSalle gives ``s -> 0``, ``z -> delta`` and then
``e' = -K2 e + (K2/K1) s``, ``e -> 0``.  The argument is global (within sigma2's linear
range) for ``|delta| < M1 - Z``; for larger disturbances, up to ``M_I``, it holds from the
sublevel sets of V, and the shipped scenarios show it in simulation.  ``rho != 1`` adds
``K1 (1 - rho) e_v`` to ``ds/dt``; the linearisation covers it.

Linearisation (at the equilibrium, per axis)
--------------------------------------------
With ``a = rho sigma2'(z*) = rho (1 - (delta/M2)^2)`` (the leak is zero there)::

    lambda^3 + a (K2 + K1/K2) lambda^2 + a (K1 + K_I / K2) lambda + a K_I

(Table 5.2's K1 = K2 = 1 with K_I = 0.5 at ``a = 1``: ``(lambda + 1)(lambda^2 + lambda + 1/2)``).
By Routh-Hurwitz it is stable iff ``a (K2 + K1/K2) K1 + K_I (a (1 + K1/K2^2) - 1) > 0``:
always when ``a >= K2^2 / (K2^2 + K1)`` (1/2 for Table 5.2), whatever K_I;
:meth:`IntegralNestedSaturation.check_model` checks it for a controller model.

The jet
-------
``d2z/dt2 = k sigma1'(s) (1 - 3 tanh^2(s/M1)) ds/dt - lambda ell'(z) dz/dt``: T_d's first two
derivatives include the integrator's dynamics exactly, so Omega_d and dOmega_d/dt
(Remarks 4.3.2, 4.3.5) stay the derivatives of R_d along the closed loop.
"""

from dataclasses import dataclass, field

import numpy as np
import pydrake.symbolic as sym

from se3drake.blocks.control.nested_saturation import (
    CheckedGains,
    NestedSaturation,
    minus,
    plus_scaled,
    tracking_terms,
    vertical_margin,
)
from se3drake.core.checks import per_axis
from se3drake.core.geometry import E3

#: G, the largest value of ``tanh(x) (1 - tanh(x)^2)`` (at ``tanh^2 = 1/3``): the
#: integrand is at most G M1.
INTEGRAND_PEAK = 2.0 / (3.0 * np.sqrt(3.0))


def _ramp(x):
    """max(x, 0) per entry, any scalar type (``sym.max`` for Expression)."""
    return np.array([sym.max(xi, 0.0) if isinstance(xi, sym.Expression)
                     else (xi if xi > 0.0 else 0.0 * xi) for xi in x])


@dataclass
class IntegralNestedSaturation(CheckedGains):
    """(5.1) with a bounded, conditioned integral of the position error inside sigma2
    (module doc).  Defaults: Table 5.2's levels and gains, ``KI = 0.5``, ``MI = 1``.

    Attributes:
        M1: inner saturation levels M_1j (m/s^2), one per axis.
        M2: outer saturation levels M_2j (m/s^2), one per axis.
        K1: diagonal of K1 (1/s^2).
        K2: diagonal of K2 (1/s).
        KI: integral gains K_Ij (1/s^3): near the target dz/dt = KI (e + e_v/K2).
        MI: integral authority M_Ij (m/s^2), 0 < MI < M1: the law holds a constant
            acceleration up to M2 tanh(MI/M2) with no offset; |z| stays below
            (MI + M1)/2.
    """
    M1: list[float] = field(default_factory=lambda: [2.0, 2.0, 2.0])
    M2: list[float] = field(default_factory=lambda: [5.0, 5.0, 5.0])
    K1: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    K2: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    KI: list[float] = field(default_factory=lambda: [0.5, 0.5, 0.5])
    MI: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])

    #: the gains that are run-time parameters of the compiled loop (:class:`CheckedGains`).
    RUNTIME_FIELDS = ("M1", "M2", "K1", "K2", "KI", "MI")

    #: the translational block's continuous state: z, one per axis.
    integral_states = 3

    def check(self, gravity):
        """Raise ValueError naming the violated condition: Section 5.1's (``M1j < M2j/2``,
        ``M23 < g``, all positive) and the integral's (``KIj > 0``, ``0 < MIj < M1j``)."""
        try:
            NestedSaturation(self.M1, self.M2, self.K1, self.K2).check(gravity)
        except ValueError as e:
            raise ValueError(str(e).replace("NestedSaturation", "IntegralNestedSaturation")) \
                from None
        M1, M2, K1, K2, KI, MI = (per_axis(f"IntegralNestedSaturation.{n}", getattr(self, n))
                                  for n in self.RUNTIME_FIELDS)
        for name, a in (("KI", KI), ("MI", MI)):
            if np.any(a <= 0):
                raise ValueError(f"IntegralNestedSaturation.{name} must be > 0 on every axis, "
                                 f"got {a.tolist()}")
        for j in range(3):
            if not MI[j] < M1[j]:
                raise ValueError(
                    f"IntegralNestedSaturation: condition MIj < M1j fails on axis j={j + 1}: "
                    f"MI{j + 1} = {MI[j]:g}, M1{j + 1} = {M1[j]:g} (the integral's authority "
                    "must stay below the inner saturation's, or a wound-up integrator holds "
                    "the vehicle away from the target)")
        self._arrays = (M1, M2, K1, K2, KI, MI)
        return self

    # -- the design's numbers --------------------------------------------------------
    def _floats(self):
        return self.check(np.inf)._arrays

    def holding_limit(self):
        """The constant acceleration (m/s^2, per axis, in the controller's units) the law
        holds with no offset: ``M2 tanh(MI / M2)``."""
        M1, M2, K1, K2, KI, MI = self._floats()
        return M2 * np.tanh(MI / M2)

    def windup_bound(self):
        """Z = (MI + M1) / 2 per axis: ``|z(t)| <= max(|z(0)|, Z)`` (module doc)."""
        M1, M2, K1, K2, KI, MI = self._floats()
        return 0.5 * (MI + M1)

    def equilibrium_integral(self, delta):
        """z* (per axis) holding the constant acceleration ``delta`` (controller's units)
        at zero error: ``z* = M2 atanh(delta / M2)``; ValueError naming the axis when
        ``|delta_j| > M2j tanh(MIj/M2j)`` (then the leak acts and an offset remains)."""
        M1, M2, K1, K2, KI, MI = self._floats()
        d = np.asarray(delta, dtype=float).reshape(3)
        limit = M2 * np.tanh(MI / M2)
        for j in range(3):
            if not abs(d[j]) <= limit[j]:
                raise ValueError(
                    f"IntegralNestedSaturation: a constant acceleration of {d[j]:.6g} m/s^2 on "
                    f"axis {j + 1} exceeds what the integral holds with no offset, "
                    f"M2 tanh(MI/M2) = {limit[j]:.6g} m/s^2 (raise MI{j + 1}, below "
                    f"M1{j + 1} = {M1[j]:g})")
        return M2 * np.arctanh(d / M2)

    def linear_gains(self):
        """(kp, kd) per axis of the PD part's linearisation (as (5.1)); the integral adds
        the third pole of :meth:`linear_polynomials`."""
        M1, M2, K1, K2, KI, MI = self._floats()
        return K1, K2 + K1 / K2

    def _slope(self, rho, delta):
        M1, M2, K1, K2, KI, MI = self._floats()
        zs = self.equilibrium_integral(delta)
        return float(rho) * (1.0 - np.tanh(zs / M2) ** 2)

    def linear_matrix(self, rho=1.0, delta=(0.0, 0.0, 0.0), damping=None):
        """The 9x9 matrix of the linearised error dynamics in (e, e_v, z) (module doc):
        ``e'' = -a (K1 e + (K2 + K1/K2) e_v + z) - damping e_v``,
        ``z' = KI (e + e_v / K2)``, with ``a = rho sigma2'(z*)`` at the equilibrium holding
        ``delta``; ``damping``: a 3x3 matrix (a linear drag per unit mass) or None."""
        M1, M2, K1, K2, KI, MI = self._floats()
        a = self._slope(rho, delta)
        C = np.zeros((3, 3)) if damping is None else np.asarray(damping, dtype=float)
        A = np.zeros((9, 9))
        A[0:3, 3:6] = np.eye(3)
        A[3:6, 0:3] = -np.diag(a * K1)
        A[3:6, 3:6] = -np.diag(a * (K2 + K1 / K2)) - C
        A[3:6, 6:9] = -np.diag(a)
        A[6:9, 0:3] = np.diag(KI)
        A[6:9, 3:6] = np.diag(KI / K2)
        return A

    def linear_polynomials(self, rho=1.0, delta=(0.0, 0.0, 0.0)):
        """Per axis, the coefficients of the characteristic polynomial (module doc)."""
        M1, M2, K1, K2, KI, MI = self._floats()
        a = self._slope(rho, delta)
        return [np.array([1.0, a[j] * (K2[j] + K1[j] / K2[j]), a[j] * (K1[j] + KI[j] / K2[j]),
                          a[j] * KI[j]]) for j in range(3)]

    def check_model(self, rho=1.0, delta=(0.0, 0.0, 0.0)):
        """Check that the law holds the constant acceleration ``delta`` with no offset,
        the feedback scaled by ``rho = m_c / m``, and that the linearisation there is
        stable (Routh-Hurwitz, module doc); ValueError naming the axis otherwise.
        Returns self."""
        for j, p in enumerate(self.linear_polynomials(rho, delta)):
            if not (np.all(p > 0) and p[1] * p[2] > p[3]):
                raise ValueError(
                    f"IntegralNestedSaturation: the linearised loop is unstable on axis "
                    f"{j + 1} (lambda^3 + {p[1]:.4g} lambda^2 + {p[2]:.4g} lambda + {p[3]:.4g}: "
                    f"{p[1]:.4g} x {p[2]:.4g} <= {p[3]:.4g}); lower KI{j + 1}")
        return self

    def check_reference(self, max_abs_acceleration_per_axis, gravity, time=None):
        """``max |a_d3| < g - M23`` for a reference (as :meth:`NestedSaturation.check_reference`:
        z is inside sigma2, so the margin is (5.1)'s).  Returns self."""
        self.check(gravity)
        vertical_margin("IntegralNestedSaturation", self._arrays[1][2],
                        max_abs_acceleration_per_axis, gravity, time)
        return self

    # -- the law (any scalar type) ------------------------------------------------------
    def _integrator(self, t1, c1, z):
        """(dz/dt, lambda, ell'(z)) from tanh(s/M1), its sech^2 and z."""
        M1, M2, K1, K2, KI, MI = self._arrays
        k = KI / K1
        w = M1 - MI
        lam = (4.0 * INTEGRAND_PEAK) * k * M1 / (w * w)
        up, down = _ramp(z - MI), _ramp(-z - MI)
        dz = k * M1 * t1 * c1 - lam * (up * up - down * down)
        return dz, lam, 2.0 * (up + down)

    def integral_rate(self, e, v, integral, reference=None):
        """dz/dt = (KI/K1) sigma1(s) sigma1'(s) - lambda ell(z) (module doc)."""
        M1, M2, K1, K2, KI, MI = self._arrays
        ev = tracking_terms(v, reference)[0]
        t1 = np.tanh((K1 * e + (K1 / K2) * ev) / M1)
        return self._integrator(t1, 1.0 - t1 * t1, integral)[0]

    def thrust_jet(self, e, v, mass, gravity, acceleration, jerk, reference=None,
                   integral=None):
        """T_d with its first two time derivatives along the closed loop, the integrator's
        dynamics included; the contract of :meth:`NestedSaturation.thrust_jet` plus
        ``integral``: z (3; None: zero)."""
        M1, M2, K1, K2, KI, MI = self._arrays
        ev, ad, jd, sd = tracking_terms(v, reference)
        z = 0.0 * e if integral is None else integral
        r = K1 / K2
        b0 = K1 * e + r * ev                               # s
        t1 = np.tanh(b0 / M1)
        c1 = 1.0 - t1 * t1
        z1, lam, dell = self._integrator(t1, c1, z)         # dz/dt
        a0 = K2 * ev + M1 * t1 + z
        t2 = np.tanh(a0 / M2)
        T0 = -mass * (minus(gravity * E3, ad) + M2 * t2)
        acc = minus(acceleration(T0), ad)                 # de_v/dt
        b1 = K1 * ev + r * acc                            # ds/dt
        a1 = K2 * acc + c1 * b1 + z1
        c2 = 1.0 - t2 * t2
        T1 = plus_scaled(-mass * c2 * a1, mass, jd)
        jrk = minus(jerk(T0, T1), jd)                     # d2e_v/dt2
        b2 = K1 * acc + r * jrk
        s1_2 = c1 * b2 - 2.0 * t1 * c1 / M1 * b1 * b1     # d2 sigma1/dt2
        z2 = (KI / K1) * c1 * (1.0 - 3.0 * t1 * t1) * b1 - lam * dell * z1     # d2z/dt2
        a2 = K2 * jrk + s1_2 + z2
        T2 = plus_scaled(-mass * (c2 * a2 - 2.0 * t2 * c2 / M2 * a1 * a1), mass, sd)
        return T0, T1, T2
