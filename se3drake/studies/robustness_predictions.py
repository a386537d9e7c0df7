"""Closed-form predictions the robustness study is checked against: steady offset under a
constant force, the holding limit, the attitude bias factor and the corrected offset.
"""

import math
from typing import Optional, Tuple

import numpy as np

from se3drake.blocks.control.attitude_stabilizer import ModifiedTrace
from se3drake.blocks.control.integral_saturation import INTEGRAND_PEAK, IntegralNestedSaturation
from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.blocks.control.saturated_pd import SaturatedPD
from se3drake.scenarios.tracking import Scenario, controller_value


# --------------------------------------------------------------------------
# Steady-state predictions (constant force on the saturated laws)
# --------------------------------------------------------------------------
def steady_offset(law, force_per_mass: float, axis: int = 0) -> float:
    """The equilibrium position error (m) of a translational law against a constant
    force per unit of the controller's mass ``a = F / m_c`` on one axis (inf if the
    law cannot hold it).

    At rest the stage must supply ``m_c a``: for (5.1), ``sigma2(sigma1(K1 e)) = a``,
    ``e = (M1/K1) atanh((M2/M1) atanh(a/M2))``, which exists for
    ``|a| < M2 tanh(M1/M2)`` (the inner level M1 binds before the outer level M2);
    for the saturated PD, ``M tanh(kx e / M) = a``, ``e = (M/kx) atanh(a/M)``, for
    ``|a| < M``."""
    a = abs(float(force_per_mass))
    if isinstance(law, NestedSaturation):
        M1, M2, K1 = (float(np.asarray(v, float)[axis]) for v in (law.M1, law.M2, law.K1))
        if a >= M2:
            return math.inf
        s = M2 * math.atanh(a / M2)
        return math.inf if s >= M1 else (M1 / K1) * math.atanh(s / M1)
    if isinstance(law, SaturatedPD):
        M, kx = float(np.asarray(law.M, float)[axis]), float(np.asarray(law.kx, float)[axis])
        return math.inf if a >= M else (M / kx) * math.atanh(a / M)
    if isinstance(law, IntegralNestedSaturation):
        return _integral_offset(law, a, axis)
    raise TypeError(f"steady_offset: no prediction for {type(law).__name__}")


def force_for_offset(law, offset: float, axis: int = 0) -> float:
    """The force per unit of controller mass (m/s^2) whose equilibrium offset is
    ``offset`` (the inverse of :func:`steady_offset`)."""
    e = float(offset)
    if isinstance(law, NestedSaturation):
        M1, M2, K1 = (float(np.asarray(v, float)[axis]) for v in (law.M1, law.M2, law.K1))
        return M2 * math.tanh((M1 / M2) * math.tanh(K1 * e / M1))
    if isinstance(law, SaturatedPD):
        M, kx = float(np.asarray(law.M, float)[axis]), float(np.asarray(law.kx, float)[axis])
        return M * math.tanh(kx * e / M)
    if isinstance(law, IntegralNestedSaturation):
        M1, M2, K1, K2, KI, MI = _integral_gains(law, axis)
        t1 = math.tanh(K1 * e / M1)
        return M2 * math.tanh((M1 * t1 + _leak_balance(law, e, axis)) / M2)
    raise TypeError(f"force_for_offset: no prediction for {type(law).__name__}")


def holding_limit(law, axis: int = 0) -> float:
    """The largest force per unit of controller mass the law holds at all (m/s^2):
    ``M2 tanh(M1/M2)`` for (5.1), ``M`` for the saturated PD."""
    if isinstance(law, NestedSaturation):
        M1, M2 = (float(np.asarray(v, float)[axis]) for v in (law.M1, law.M2))
        return M2 * math.tanh(M1 / M2)
    if isinstance(law, SaturatedPD):
        return float(np.asarray(law.M, float)[axis])
    if isinstance(law, IntegralNestedSaturation):
        return float(max(force_for_offset(law, e, axis) for e in _offset_grid(law, axis)))
    raise TypeError(f"holding_limit: no prediction for {type(law).__name__}")


# --------------------------------------------------------------------------
# The integral law (5.1) + z (se3drake.blocks.control.integral_saturation)
# --------------------------------------------------------------------------
def _integral_gains(law, axis):
    return tuple(float(np.asarray(getattr(law, n), float)[axis])
                 for n in IntegralNestedSaturation.RUNTIME_FIELDS)


def no_offset_limit(law, axis: int = 0) -> float:
    """The largest constant force per unit of controller mass (m/s^2) the integral law
    holds with no offset, ``M2 tanh(MI/M2)`` (its equilibrium z* stays inside the
    leak-free band |z| <= MI)."""
    M1, M2, K1, K2, KI, MI = _integral_gains(law, axis)
    return M2 * math.tanh(MI / M2)


def _leak_balance(law, offset: float, axis: int = 0) -> float:
    """z at rest with the position offset ``offset`` > 0 (e_v = 0, s = K1 e): where the
    leak balances the integrand, ``lambda (z - MI)^2 = (KI/K1) M1 t1 (1 - t1^2)``, so
    ``z = MI + (M1 - MI) sqrt(t1 (1 - t1^2) / (4 G))`` (``t1 = tanh(K1 e / M1)``,
    ``lambda = 4 G (KI/K1) M1 / (M1 - MI)^2``; KI cancels).  At e = 0: MI, the edge of
    the leak-free band."""
    M1, M2, K1, K2, KI, MI = _integral_gains(law, axis)
    t1 = math.tanh(K1 * abs(float(offset)) / M1)
    return MI + (M1 - MI) * math.sqrt(max(t1 * (1.0 - t1 * t1), 0.0) / (4.0 * INTEGRAND_PEAK))


def _offset_grid(law, axis):
    M1, M2, K1, K2, KI, MI = _integral_gains(law, axis)
    return np.linspace(0.0, 6.0 * M1 / K1, 2401)


def _integral_offset(law, a: float, axis: int) -> float:
    """The smallest equilibrium offset of the integral law against the force per unit
    of controller mass ``a``: 0 up to :func:`no_offset_limit`; past it the leak's
    balance (:func:`_leak_balance`), the first e with ``force_for_offset(e) = a``
    (the demand rises to a maximum and falls back to ``M2 tanh((M1 + MI)/M2)`` as sigma1
    saturates, so the first crossing is the equilibrium reached from rest); inf past
    the maximum."""
    if a <= no_offset_limit(law, axis):
        return 0.0
    grid = _offset_grid(law, axis)
    D = np.array([force_for_offset(law, e, axis) for e in grid])
    above = np.nonzero(D >= a)[0]
    if above.size == 0:
        return math.inf
    lo, hi = float(grid[above[0] - 1]), float(grid[above[0]])
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if force_for_offset(law, mid, axis) < a else (lo, mid)
    return 0.5 * (lo + hi)


def _jet_gains(law, offset: float, axis: int = 0) -> Tuple[float, float]:
    """(k1, k2): ``|dT_d/dt|`` and ``|d2T_d/dt2|`` per unit of a constant force F the
    law holds at rest with offset ``offset``, along its own (undisturbed) model, which
    then accelerates at F/m_c with no jerk.  For (5.1), with ``y1 = K1 e`` and
    ``y2 = sigma1(y1)``: ``k1 = sigma2'(y2) (K2 + sigma1'(y1) K1/K2)``,
    ``k2 = sigma2'(y2) sigma1'(y1) K1``; for the saturated PD, with
    ``c = 1 - tanh^2(kx e/M)``: ``k1 = kv c``, ``k2 = kx c`` (the saturations'
    curvature terms, quadratic in F, are left out)."""
    e = float(offset)
    if isinstance(law, NestedSaturation):
        M1, M2, K1, K2 = (float(np.asarray(v, float)[axis])
                          for v in (law.M1, law.M2, law.K1, law.K2))
        t1 = math.tanh(K1 * e / M1)
        t2 = math.tanh(M1 * t1 / M2)
        d1, d2 = 1.0 - t1 * t1, 1.0 - t2 * t2
        return d2 * (K2 + d1 * K1 / K2), d2 * d1 * K1
    if isinstance(law, SaturatedPD):
        M, kx, kv = (float(np.asarray(v, float)[axis]) for v in (law.M, law.kx, law.kv))
        t = math.tanh(kx * e / M)
        return kv * (1.0 - t * t), kx * (1.0 - t * t)
    if isinstance(law, IntegralNestedSaturation):
        # as (5.1) with z inside sigma2 (z at its rest value) and the integrator's
        # d2z/dt2 = (KI/K1) sigma1'(1 - 3 tanh^2) ds/dt along the model (dz/dt = 0 at rest)
        M1, M2, K1, K2, KI, MI = _integral_gains(law, axis)
        t1 = math.tanh(K1 * e / M1)
        t2 = math.tanh((M1 * t1 + _leak_balance(law, e, axis)) / M2)
        d1, d2 = 1.0 - t1 * t1, 1.0 - t2 * t2
        return d2 * (K2 + d1 * K1 / K2), d2 * d1 * (K1 + (KI / K2) * (1.0 - 3.0 * t1 * t1))
    raise TypeError(f"no jet gains for {type(law).__name__}")


def attitude_bias_factor(scenario: Scenario, offset: float, axis: int = 0) -> Optional[float]:
    """kappa: the horizontal force the law must ask for, per unit of a constant force
    it holds at rest (offset ``offset`` along inertial ``axis``), with the tracker
    (5.3) in the gradient form; None for other trackers.

    The stages take T_d's derivatives along the modelled loop, which lacks the force:
    at rest the model accelerates at F/m_c, so the jet carries ``|dT_d/dt| = k1 F``
    and ``|d2T_d/dt2| = k2 F`` (:func:`_jet_gains`), and the extraction
    ``Omega_d = k1 F / |T_d|``, ``dOmega_d/dt = k2 F / |T_d|`` about the perpendicular
    horizontal body axis j.  (5.3) with its feed-forward, linearised about R_d (error
    angle theta about j), at rest (Omega = 0) balances ``K_R (tr A - a_j) theta =
    K_Omega Omega_d + J_j dOmega_d/dt``: the thrust settles theta off the desired
    direction, toward the vertical, and the law must ask ``|T_d| theta`` more:
    ``kappa = 1 + (K_Omega k1 + J_j k2) / (K_R (tr A - a_j))`` (|T_d| cancels; J is
    the controller's model).  Left out: the saturations' curvature, the actuator's
    dynamics, the tilt of the rotor drag.  With the quadrotor file's
    K_R = K_Omega = 5 kappa is about 2; with Section 5.4.1's K_R = 200, K_Omega = 8
    about 1.04.

    With a drag-aware feed-forward (``controller_model.drag``, rotor drag ``d_c`` against
    the plant's ``d``, the force being the rotor drag of the wind) the model at rest
    misses only ``(1 - d_c/d) F``: ``kappa = 1 + (kappa_0 - 1)(1 - d_c/d)``, 1 for the
    right model."""
    tk = scenario.tracker
    if not isinstance(tk, ModifiedTrace) or tk.form != "gradient":
        return None
    a = np.asarray(tk.a, dtype=float)
    j = 1 if axis == 0 else 0
    J = float(np.asarray(controller_value(scenario, "inertia"), dtype=float)[j, j])
    k1, k2 = _jet_gains(scenario.translational, offset, axis)
    missed = 1.0
    model = getattr(getattr(scenario, "controller_model", None), "drag", None)
    plant = getattr(scenario, "drag", None)
    if model is not None and plant is not None and float(plant.rotor_drag[axis]) > 0:
        missed = 1.0 - float(model.rotor_drag[axis]) / float(plant.rotor_drag[axis])
    return 1.0 + missed * (float(tk.KOmega) * k1 + J * k2) / (
        float(tk.KR) * (float(a.sum()) - float(a[j])))


def corrected_offset(scenario: Scenario, force_per_mass: float, axis: int = 0) -> float:
    """The equilibrium offset against a constant horizontal force per unit of
    controller mass, with the attitude bias: the e where the law's demand
    ``force_for_offset(e)`` equals ``kappa(e) a`` (inf where the law cannot)."""
    law = scenario.translational
    a = abs(float(force_per_mass))
    if a == 0.0:
        return 0.0

    def gap(e):
        k = attitude_bias_factor(scenario, e, axis) or 1.0
        return force_for_offset(law, e, axis) - k * a
    lo, hi = 0.0, 1.0
    while gap(hi) < 0.0:
        hi *= 2.0
        if hi > 1e6:
            return math.inf
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(mid) < 0.0 else (lo, mid)
    return 0.5 * (lo + hi)
