"""Nested-saturation position control, thesis eq. (5.1) (Teel [29]).

    T_d(x, v) = -m ( g e3 + sigma2( K2 v + sigma1( K1 (x - xbar) + (K1/K2) v ) ) )

with ``sigma_ij(s) = M_ij tanh(s / M_ij)`` per axis j and diagonal gains
``K1 = diag(n_11, n_12, n_13)``, ``K2 = diag(n_21, n_22, n_23)`` (Table 5.2 lists
the diagonal entries as n_ij).

Rebuilt from first principles (the transcript is garbled).  Where sigma2 acts
in its linear range, the variable ``s = K1 e + (K1/K2) v`` obeys
``ds/dt = -(K1/K2) sigma1(s)``, so s -> 0 and then v, e -> 0; the condition
``M1j < M2j / 2`` makes sigma2 leave saturation in finite time.  Linearised at
``(xbar, 0)`` each axis is ``e'' = -K1 e - (K2 + K1/K2) e'``: characteristic
polynomial ``s^2 + (K2 + K1/K2) s + K1``, a double pole at -1 for Table 5.2's
``K1 = K2 = 1``.

``M23 < g`` makes the third component of T_d negative, so ``inf |T_d| >= m (g - M23) > 0``
(condition (i) of Theorem 4.3.1) and the quaternion extraction (5.2) stays away
from its singularity.

Tracking form
-------------
For a reference ``x_d(t)`` with derivatives up to the snap ``s_d = d4x_d/dt4``, the
same feedback acts on the tracking errors ``e = x - x_d``, ``e_v = v - v_d`` with the
reference acceleration fed forward outside the saturations::

    T_d = -m ( g e3 - a_d + sigma2( K2 e_v + sigma1( K1 e + (K1/K2) e_v ) ) )

Along the point-mass loop ``m dv/dt = m g e3 + T`` with ``T = T_d`` the errors obey
``d2e/dt2 = -sigma2(K2 de/dt + sigma1(K1 e + (K1/K2) de/dt))``: the regulation
dynamics above, whatever the reference, so the error goes to zero under the same
conditions ``M1j < M2j/2`` and a vanishing thrust error ``T - T_d`` (condition (iii))
still leaves the errors bounded.  **The reference enters only condition (i):**
the third component is ``T_d3 = -m (g - a_d3 + sigma23) <= -m (g - a_d3 - M23)``, so

    sup_t a_d3(t) < g - M23     (z down: a downward reference acceleration eats the margin)

keeps ``inf |T_d| >= m (g - M23 - sup a_d3) > 0`` and the third component of T_d
negative (the quaternion extraction's singularity t3 = 1 stays away), and a bounded
``a_d`` keeps ``sup |T_d| <= m (|g e3 - a_d| + |M2|) < inf``.  The horizontal
accelerations are fed forward outside sigma2 and need no margin (they raise the
peak thrust, ``|T_dj| <= m (|a_dj| + M2j)``, not the stability).
:meth:`NestedSaturation.check_reference` checks the vertical condition with the
reference's peak ``|a_d3|``.

The jet along the closed loop: ``de/dt = e_v``, ``de_v/dt = a - a_d``,
``d2e_v/dt2 = jerk - j_d``; the feed-forward contributes ``m j_d`` to dT_d/dt and
``m s_d`` to d2T_d/dt2.  With a constant reference (``v_d = a_d = j_d = s_d = 0``)
every operation is the regulation law's with ``- 0.0`` or ``+ 0.0`` appended, so the
two forms agree bit for bit (``xbar = x_d``).
"""

import copy
from dataclasses import dataclass, field

import numpy as np

from se3drake.core.checks import per_axis
from se3drake.core.geometry import E3


def tracking_terms(v, reference):
    """(e_v, a_d, j_d, s_d) from the velocity and the reference jet (v_d, a_d, j_d, s_d);
    with ``reference=None`` (regulation) ``(v, None, None, None)``."""
    if reference is None:
        return v, None, None, None
    vd, ad, jd, sd = reference
    return v - vd, ad, jd, sd


def minus(a, b):
    """a - b, or a when b is None (the regulation law's operations, unchanged)."""
    return a if b is None else a - b


def plus_scaled(a, k, b):
    """a + k b, or a when b is None."""
    return a if b is None else a + k * b


def vertical_margin(name, M_vertical, max_abs_acceleration_per_axis, gravity, time=None):
    """Check ``max |a_d3| < g - M_3`` (condition (i) of Theorem 4.3.1 for a reference);
    raise ValueError saying by how much the reference exceeds the margin."""
    a = per_axis(f"{name}.check_reference: max_abs_acceleration_per_axis",
              max_abs_acceleration_per_axis)
    if np.any(a < 0):
        raise ValueError(f"{name}.check_reference: max_abs_acceleration_per_axis must be "
                         f">= 0, got {a.tolist()}")
    margin = float(gravity) - M_vertical
    if not a[2] < margin:
        at = "" if time is None else f" (at t = {float(time):.6g} s)"
        raise ValueError(
            f"{name}: the reference's vertical acceleration |a_d3| = {a[2]:.6g} m/s^2{at} "
            f"exceeds the margin g - M_3 = {gravity:g} - {M_vertical:g} = {margin:.6g} m/s^2 "
            f"by {a[2] - margin:.6g} m/s^2: then T_d3 = -m (g - a_d3 + sigma_3) can vanish "
            "(inf |T_d| = 0, condition (i) of Theorem 4.3.1) and the attitude extraction "
            "is undefined; slow the reference down or lower M_3")
    return margin - a[2]


class CheckedGains:
    """A translational law whose ``check(g)`` leaves its gains, per axis, in
    ``self._arrays`` in the order of ``RUNTIME_FIELDS``: those gains are run-time
    parameters of the compiled loop (:mod:`se3drake.core.parameters`; the law's
    conditions are checked in float on every loop built, the trace computes with
    symbolic gains)."""
    RUNTIME_FIELDS = ()

    def runtime_parameters(self):
        """The checked gains (floats), by field name."""
        return dict(zip(self.RUNTIME_FIELDS, self._checked()))

    def with_runtime_parameters(self, values):
        """A copy computing with these gains (the others as checked)."""
        law = copy.copy(self)
        law._arrays = tuple(values.get(k, a) for k, a in zip(self.RUNTIME_FIELDS,
                                                             self._checked()))
        return law

    def _checked(self):
        arrays = getattr(self, "_arrays", None)
        if arrays is None:
            raise ValueError(f"{type(self).__name__}: call check(gravity) first")
        return arrays


@dataclass
class NestedSaturation(CheckedGains):
    """Gains of the nested saturation (5.1); defaults are Table 5.2.

    Attributes:
        M1: inner saturation levels M_1j (m/s^2), one per axis.
        M2: outer saturation levels M_2j (m/s^2), one per axis.
        K1: diagonal of K1 (1/s^2), Table 5.2's n_1j.
        K2: diagonal of K2 (1/s), Table 5.2's n_2j.
    """
    M1: list[float] = field(default_factory=lambda: [2.0, 2.0, 2.0])
    M2: list[float] = field(default_factory=lambda: [5.0, 5.0, 5.0])
    K1: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    K2: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])

    #: the gains that are run-time parameters of the compiled loop (:class:`CheckedGains`;
    #: with the derived ``K1_over_K2``, computed in float as :meth:`thrust_jet` does, so
    #: Table 6.3's K1 = K2 still folds ``(K1/K2) v`` to ``v``).
    RUNTIME_FIELDS = ("M1", "M2", "K1", "K2")

    def runtime_parameters(self):
        p = super().runtime_parameters()
        p["K1_over_K2"] = p["K1"] / p["K2"]
        return p

    def with_runtime_parameters(self, values):
        law = super().with_runtime_parameters(values)
        if "K1_over_K2" in values:
            law._ratio = values["K1_over_K2"]
        return law

    def check(self, gravity):
        """Raise ValueError naming the violated condition of Section 5.1."""
        M1, M2 = per_axis("NestedSaturation.M1", self.M1), per_axis("NestedSaturation.M2", self.M2)
        K1, K2 = per_axis("NestedSaturation.K1", self.K1), per_axis("NestedSaturation.K2", self.K2)
        for name, a in (("M1", M1), ("M2", M2), ("K1", K1), ("K2", K2)):
            if np.any(a <= 0):
                raise ValueError(f"NestedSaturation.{name} must be > 0 on every axis "
                                 f"(Section 5.1), got {a.tolist()}")
        for j in range(3):
            if not M1[j] < M2[j] / 2.0:
                raise ValueError(
                    f"NestedSaturation: condition M1j < M2j/2 of Section 5.1 fails on axis "
                    f"j={j + 1}: M1{j + 1} = {M1[j]:g}, M2{j + 1}/2 = {M2[j] / 2:g}")
        if not M2[2] < gravity:
            raise ValueError(
                f"NestedSaturation: condition M23 < g of Section 5.1 fails "
                f"(M23 = {M2[2]:g}, g = {gravity:g}); then inf |T_d| = 0 and the attitude "
                "extraction is undefined")
        self._arrays = (M1, M2, K1, K2)
        return self

    def linear_gains(self):
        """(kp, kd) per axis of the linearisation: e'' = -kp e - kd e' (see module doc)."""
        M1, M2, K1, K2 = self.check(np.inf)._arrays
        return K1, K2 + K1 / K2

    def check_reference(self, max_abs_acceleration_per_axis, gravity, time=None):
        """Check that a reference with this peak ``|a_d,j|`` per axis keeps the tracking
        form's condition (i) (module doc, "Tracking form"): ``max |a_d3| < g - M23``.

        Args:
            max_abs_acceleration_per_axis: the reference's peak |a_d,j| (m/s^2), j = 1..3.
            gravity: the controller's g.
            time: where the peak occurs (s), quoted in the message.
        Returns:
            self.
        Raises:
            ValueError: saying by how much the reference exceeds the margin.
        """
        self.check(gravity)
        vertical_margin("NestedSaturation", self._arrays[1][2], max_abs_acceleration_per_axis,
                        gravity, time)
        return self

    def thrust_jet(self, e, v, mass, gravity, acceleration, jerk, reference=None):
        """T_d of (5.1) with its first two time derivatives along the closed loop.

        Args:
            e: position error x - xbar, or x - x_d when tracking.
            v: velocity.
            mass, gravity: the controller's model of m and g.
            acceleration: callable ``a(T_d)`` giving dv/dt along the loop.
            jerk: callable ``j(T_d, dT_d/dt)`` giving d2v/dt2 along the loop.
            reference: None (regulation: de/dt = v), or the reference's
                (v_d, a_d, j_d, s_d) for the tracking form of the module doc
                (de/dt = e_v = v - v_d, de_v/dt = a - a_d, d2e_v/dt2 = jerk - j_d).
        Returns:
            (T_d, dT_d/dt, d2T_d/dt2).
        """
        M1, M2, K1, K2 = self._arrays
        ev, ad, jd, sd = tracking_terms(v, reference)
        r = self.__dict__.get("_ratio")          # (a run-time parameter in the trace)
        if r is None:
            r = K1 / K2
        b0 = K1 * e + r * ev
        t1 = np.tanh(b0 / M1)
        a0 = K2 * ev + M1 * t1
        t2 = np.tanh(a0 / M2)
        T0 = -mass * (minus(gravity * E3, ad) + M2 * t2)
        acc = minus(acceleration(T0), ad)                 # de_v/dt
        b = (b0, K1 * ev + r * acc, None)
        c1 = 1.0 - t1 * t1
        a1 = K2 * acc + c1 * b[1]
        c2 = 1.0 - t2 * t2
        T1 = plus_scaled(-mass * c2 * a1, mass, jd)
        jrk = minus(jerk(T0, T1), jd)                     # d2e_v/dt2
        b2 = K1 * acc + r * jrk
        s1_2 = c1 * b2 - 2.0 * t1 * c1 / M1 * b[1] * b[1]
        a2 = K2 * jrk + s1_2
        T2 = plus_scaled(-mass * (c2 * a2 - 2.0 * t2 * c2 / M2 * a1 * a1), mass, sd)
        return T0, T1, T2
