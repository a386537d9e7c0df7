"""One vehicle's share of the formation law's jets, step by step.

:meth:`se3drake.blocks.formation.law.FormationLaw.jets` evaluates every vehicle's
``T_d`` jet in five layers (its module doc); the steps here are those layers for *one*
vehicle, given what it receives of its neighbours, and ``jets`` is written with them.
So :class:`~se3drake.blocks.formation.member_system.FormationMemberController` (one
vehicle's first stage, its neighbours' signals on input ports) does exactly the same
arithmetic as the whole-team block, operation for operation.

``gains`` is ``(M1, M2, K1, K2, K1/K2, g)`` (:meth:`FormationLaw.member_gains`).  A
neighbour is ``(a_ij, x_j, v_j, dp)`` with ``dp = p_i - p_j`` (None when it is zero and
known to be: no subtraction, as the whole-team law does), a pin ``(target, v_target)``
(``v_target`` None for regulation).  Every function takes any scalar type.
"""

from __future__ import annotations

import numpy as np

from se3drake.blocks.control.nested_saturation import minus, plus_scaled
from se3drake.core.geometry import E3


def coupled_errors(xi, vi, neighbours, pinning, pin):
    """(e_i, ev_i): ``sum_j a_ij ((x_i - x_j) - dp) + b_i (x_i - target)`` and the
    velocity sum (module doc of :mod:`se3drake.blocks.formation.law`)."""
    e = ev = None
    for w, xj, vj, dp in neighbours:
        de = xi - xj
        if dp is not None:
            de = de - dp
        dv = vi - vj
        if w != 1.0:
            de, dv = w * de, w * dv
        e = de if e is None else e + de
        ev = dv if ev is None else ev + dv
    if pinning > 0:
        target, vt = pin
        pe = xi - target
        pv = vi if vt is None else vi - vt
        if pinning != 1.0:
            pe, pv = pinning * pe, pinning * pv
        e = pe if e is None else e + pe
        ev = pv if ev is None else ev + pv
    return e, ev


def rate_sum(own, weights, others, pinning, ref_term):
    """``sum_j a_ij (own - others[j]) + b_i (own - ref_term)`` (``ref_term`` None: own);
    ``others`` None for held neighbours (their signals' derivatives are 0: ``a_ij own``)."""
    out = None
    for k, w in enumerate(weights):
        d = own if others is None else own - others[k]
        if w != 1.0:
            d = w * d
        out = d if out is None else out + d
    if pinning > 0:
        d = minus(own, ref_term)
        if pinning != 1.0:
            d = pinning * d
        out = d if out is None else out + d
    return out


def thrust(gains, e, ev, mass, ad):
    """Layer 1: (ev, t1, t2, T_d)."""
    M1, M2, K1, K2, r, grav = gains
    b0 = K1 * e + r * ev
    t1 = np.tanh(b0 / M1)
    a0 = K2 * ev + M1 * t1
    t2 = np.tanh(a0 / M2)
    T0 = -mass * (minus(grav * E3, ad) + M2 * t2)
    return ev, t1, t2, T0


def acceleration(gains, T0, R, W, thrust_law, mass):
    """Layer 2: (b3, R (Omega x e3), u1, a) with ``a = g e3 - (u1/m) R e3`` along the
    tracker's thrust law."""
    grav = gains[5]
    b3 = R[:, 2]
    bw = R @ np.array([W[1], -W[0], 0.0 * W[0]])       # R (Omega x e3)
    u = thrust_law.value(T0, b3)
    return b3, bw, u, grav * E3 - (u / mass) * b3


def thrust_rate(gains, first, ed, ea, mass, jd):
    """Layer 3: (ea, b1, c1, a1, c2, dT_d/dt) from de/dt ``ed`` and the error's
    acceleration ``ea``."""
    M1, M2, K1, K2, r, grav = gains
    ev, t1, t2, T0 = first
    b1 = K1 * ed + r * ea
    c1 = 1.0 - t1 * t1
    a1 = K2 * ea + c1 * b1
    c2 = 1.0 - t2 * t2
    T1 = plus_scaled(-mass * c2 * a1, mass, jd)
    return ea, b1, c1, a1, c2, T1


def jerk(first, accel, rate, thrust_law, mass):
    """Layer 4: the jerk ``-(du1 R e3 + u1 R (Omega x e3)) / m``."""
    b3, bw, u, _ = accel
    du1 = thrust_law.rate(first[3], rate[5], b3, bw, u)
    return -(du1 * b3 + u * bw) / mass


def thrust_second(gains, first, rate, ej, mass, sd):
    """Layer 5: d2T_d/dt2 from the error's jerk ``ej``."""
    M1, M2, K1, K2, r, grav = gains
    ev, t1, t2, T0 = first
    ea, b1, c1, a1, c2, T1 = rate
    b2 = K1 * ea + r * ej
    s1_2 = c1 * b2 - 2.0 * t1 * c1 / M1 * b1 * b1
    a2 = K2 * ej + s1_2
    return plus_scaled(-mass * (c2 * a2 - 2.0 * t2 * c2 / M2 * a1 * a1), mass, sd)
