"""Saturated PD position control, a second translational stage with the ports of (5.1).

    T_d(x, v) = -m ( g e3 + sigma( kx (x - xbar) + kv v ) ),   sigma_j(s) = M_j tanh(s / M_j)

This is the thrust vector of the geometric tracking controller of Lee, Leok and
McClamroch (2010), ``-kx e_x - kv e_v - m g e3`` in this z-down frame, with
its PD part saturated per axis so that T_d is bounded (condition (i) of
Theorem 4.3.1).  For a double integrator per axis, a saturated linear feedback
is globally asymptotically stable, which is condition (ii); ``M_3 < g`` keeps
``inf |T_d| >= m (g - M_3) > 0``.  Linearised: ``e'' = -kx e - kv e'``.

Tracking form (as for (5.1), see :mod:`se3drake.blocks.control.nested_saturation`): with the errors
``e = x - x_d``, ``e_v = v - v_d`` and the reference acceleration fed forward::

    T_d = -m ( g e3 - a_d + sigma( kx e + kv e_v ) )

the point-mass errors obey ``d2e/dt2 = -sigma(kx e + kv de/dt)`` for any reference;
the reference enters only condition (i): ``sup_t a_d3(t) < g - M_3`` keeps
``inf |T_d| >= m (g - M_3 - sup a_d3) > 0`` (:meth:`SaturatedPD.check_reference`
checks it with the peak ``|a_d3|``).  The jet uses ``de/dt = e_v``,
``de_v/dt = a - a_d``, ``d2e_v/dt2 = jerk - j_d``; a constant reference gives the
regulation law bit for bit.
"""

from dataclasses import dataclass, field

import numpy as np

from se3drake.blocks.control.nested_saturation import (
    CheckedGains,
    minus,
    plus_scaled,
    tracking_terms,
    vertical_margin,
)
from se3drake.core.checks import per_axis
from se3drake.core.geometry import E3


@dataclass
class SaturatedPD(CheckedGains):
    """Gains of the saturated PD.

    Attributes:
        kx: position gains (1/s^2), one per axis.
        kv: velocity gains (1/s), one per axis.
        M: saturation levels (m/s^2), one per axis; M[2] < g.
    """
    kx: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    kv: list[float] = field(default_factory=lambda: [2.0, 2.0, 2.0])
    M: list[float] = field(default_factory=lambda: [5.0, 5.0, 5.0])

    #: the gains that are run-time parameters of the compiled loop (:class:`CheckedGains`).
    RUNTIME_FIELDS = ("kx", "kv", "M")

    def check(self, gravity):
        """Raise ValueError naming the violated condition."""
        kx, kv, M = (per_axis("SaturatedPD.kx", self.kx), per_axis("SaturatedPD.kv", self.kv),
                     per_axis("SaturatedPD.M", self.M))
        for name, a in (("kx", kx), ("kv", kv), ("M", M)):
            if np.any(a <= 0):
                raise ValueError(f"SaturatedPD.{name} must be > 0 on every axis, got {a.tolist()}")
        if not M[2] < gravity:
            raise ValueError(f"SaturatedPD: condition M3 < g fails (M3 = {M[2]:g}, "
                             f"g = {gravity:g}); then inf |T_d| = 0")
        self._arrays = (kx, kv, M)
        return self

    def linear_gains(self):
        """(kp, kd) per axis of the linearisation e'' = -kp e - kd e'."""
        kx, kv, _ = self.check(np.inf)._arrays
        return kx, kv

    def check_reference(self, max_abs_acceleration_per_axis, gravity, time=None):
        """Check ``max |a_d3| < g - M_3`` for a reference with this peak |a_d,j| per axis
        (module doc); raise ValueError saying by how much it exceeds the margin.
        Same contract as :meth:`NestedSaturation.check_reference`.  Returns self."""
        self.check(gravity)
        vertical_margin("SaturatedPD", self._arrays[2][2], max_abs_acceleration_per_axis,
                        gravity, time)
        return self

    def thrust_jet(self, e, v, mass, gravity, acceleration, jerk, reference=None):
        """T_d with its first two time derivatives; same contract as NestedSaturation
        (``reference``: None, or (v_d, a_d, j_d, s_d) for the tracking form)."""
        kx, kv, M = self._arrays
        ev, ad, jd, sd = tracking_terms(v, reference)
        s0 = kx * e + kv * ev
        t = np.tanh(s0 / M)
        c = 1.0 - t * t
        T0 = -mass * (minus(gravity * E3, ad) + M * t)
        acc = minus(acceleration(T0), ad)                 # de_v/dt
        s1 = kx * ev + kv * acc
        T1 = plus_scaled(-mass * c * s1, mass, jd)
        jrk = minus(jerk(T0, T1), jd)                     # d2e_v/dt2
        s2 = kx * acc + kv * jrk
        T2 = plus_scaled(-mass * (c * s2 - 2.0 * t * c / M * s1 * s1), mass, sd)
        return T0, T1, T2
