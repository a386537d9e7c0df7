"""Rotor saturation that keeps what matters: the quadrotor's priority allocation
(``allocation: priority`` of :class:`~se3drake.blocks.vehicle.quadrotor.Quadrotor`)
and the saturation numbers of a run's summary.

The anchor: PX4's sequential desaturation
-----------------------------------------
PX4-Autopilot, ``src/modules/control_allocator/ControlAllocation/
ControlAllocationSequentialDesaturation.cpp`` (R. Bapst, B. Kueng; read at commit
``1bdcb161cead`` of PX4/PX4-Autopilot), multicopter mixing with ``MC_AIRMODE = 0``
(``mixAirmodeDisabled``, then ``mixYaw``)::

    x  = trim + mix(roll, pitch, thrust)          # "Mix without yaw"
    desaturate(x, thrust column, increase_only)   # "only reduce thrust"
    desaturate(x, roll column)                    # "Reduce roll/pitch acceleration if
    desaturate(x, pitch column)                   #  needed to unsaturate"
    x += mix(yaw)                                 # "Mix yaw independently"
    desaturate(x, yaw column)     # upper limits raised by 0.15 of the range for this stage
    desaturate(x, thrust column, increase_only)   # "reduce thrust only"

and the setpoints are finally clipped to the limits (``clipActuatorSetpoint``).
``desaturate(x, v)`` (``desaturateActuators``) moves x along v by the gain
``k_min + k_max`` of ``computeDesaturationGain`` (over the actuators outside
``[min, max]`` whose ``|v_i|`` is not below 0.2 (FLT_EPSILON in earlier versions):
``k_i = (limit - x_i) / v_i``, ``k_min = min(0, k_i)``, ``k_max = max(0, k_i)``), then
by half the gain recomputed at the new point (the half step splits a violation on
both sides); ``increase_only`` skips both steps when the first gain is negative.
PX4's thrust column points to *less* thrust (NED thrust setpoints are negative), so
"increase only" means the collective thrust is only ever reduced: never raised to
unsaturate a rotor below its minimum.

What PX4 keeps, in that order: the zero-yaw mix is made feasible first, by reducing
the collective thrust (only when a rotor is above its maximum), then the roll torque,
then the pitch torque; the yaw is added last and given up as far as needed.

This module's reading (the ``+`` quadrotor of the thesis, Section 2.2)
---------------------------------------------------------------------
The actuators are the steady rotor speeds squared ``w_i = Omega_bar_i^2`` in
``[0, F]``, ``F = max_motor_torque / b`` (what the clip allocation clips), and the
plain inversion of the mixing is ``w_i = t + y s_i + (p, -r, -p, r)_i`` with
``t = u1 / (4 gamma)``, ``p = u3 / (2 d gamma)``, ``r = u2 / (2 d gamma)``,
``y = c u4 / (4 gamma)`` (``c = gamma / b``) and ``s = (1, -1, 1, -1)``: rotors 1, 3
form the pitch pair, centred at ``t + y``, and rotors 2, 4 the roll pair, centred at
``t - y``.  PX4's columns are then thrust ``-(1, 1, 1, 1)`` (less thrust), roll
``(0, -1, 0, 1)``, pitch ``(1, 0, -1, 0)`` and yaw ``(1, -1, 1, -1)``, up to a scale
the gain absorbs (entries 0 or +-1: PX4's 0.2 threshold skips only the zeros).  Each
stage moves one of the four shares t, r, p, y and keeps the others, so moving y keeps
``sum w_i`` (u1), ``w4 - w2`` (u2) and ``w1 - w3`` (u3) exactly.  On these shares
PX4's stages have closed forms (:func:`yaw_stage`, :func:`thrust_stage`,
:func:`pair_stage`; each equal to PX4's two passes, checked against a literal
transcription of the C++ in ``tests/test_priority_allocation.py``).  With
``I = [L, U]`` the yaws that realise (t, p, r) (:func:`yaw_band`)::

    rotors 1, 3:  y in [|p| - t,  F - t - |p|]
    rotors 2, 4:  y in [t + |r| - F,  t - |r|]
    L = max of the lower ends,  U = min of the upper ends   (I is empty when L > U)

the allocation (:func:`priority_speeds_squared`) is

1. the *yaw baseline* ``y_c``: PX4's yaw rule at the demanded (t, p, r), i.e. y clipped
   to I, or I's midpoint when I is empty, then kept in ``|y_c| <= min(t, F - t)`` (both
   pairs' centres ``t -+ y_c`` inside ``[0, F]``);
2. PX4's "only reduce thrust" stage on the baseline mix (never raised);
3. PX4's roll and pitch stages: each pair's half-difference clipped to the room its
   centre leaves, ``min(c, F - c)`` (in the ``+`` frame the pairs are disjoint, so
   PX4's order roll-then-pitch does not change the result);
4. PX4's yaw stage for the whole demanded yaw: y clipped to the band the stages leave
   (it holds ``y_c``, so every rotor ends inside its limits); a final clip to
   ``[0, F]`` (PX4's ``clipActuatorSetpoint``) only removes round-off.

So: when some yaw realises (t, p, r) (I not empty), thrust and roll/pitch are kept
(to round-off) and only the yaw is given up, to the nearest yaw in I (a rotor then
sits at its limit); when none does, the yaw is spent on the baseline (I's midpoint:
PX4's rule for an empty band, the two pairs' violations balanced), then the thrust is
reduced (only if a rotor is above its maximum), then roll and pitch, in PX4's order,
and the yaw gets what is left.

Departures from PX4 (``mixAirmodeDisabled`` + ``mixYaw``), both so that thrust and
roll/pitch are kept *whenever some yaw allows it*:

* **The yaw baseline.**  PX4 desaturates thrust/roll/pitch on the mix *without* yaw
  (``y_c = 0``), so a command whose zero-yaw mix is infeasible loses thrust or
  roll/pitch even when some yaw would have made all four rotors feasible.  When 0 is
  in I the two agree exactly (PX4's stages 2-3 do nothing and its yaw stage clips y to
  I); otherwise the baseline above is used.  It is continuous in the command (at the
  edge of I the clip and the midpoint agree), so the allocation is continuous too,
  which PX4's reading with ``y_c = 0`` would not be at the edge of I.  The price: when
  I excludes 0 the yaw applied may have the sign opposite to the command, the yaw being
  the axis given up (on 5000 random commands with I empty: half of them; PX4 never).
  On those commands (the default 2 kg vehicle; u1 uniform in [0, 60] N, u2 and u3
  normal with deviation 3 N m, u4 with 0.5 N m) this baseline lost less than PX4's
  zero: mean |thrust lost| 4.5 against 7.2 N, |roll| + |pitch| lost 2.07 against
  2.08 N m.
* **No yaw margin.**  PX4 raises the upper limits by 0.15 of the range
  (``MINIMUM_YAW_MARGIN`` in later versions) for its yaw stage and then lowers the thrust to bring the rotors back:
  some yaw authority is bought with collective thrust.  Here the margin is 0: the
  collective thrust is never traded for yaw.

A command inside the limits is returned **unchanged, bit for bit** (the inversion the
clip allocation computes: the priority stages are selected only when a rotor of that
inversion is outside its limits), so the two allocations differ only when a rotor
saturates.

Scalar types: every step is written with ``abs``, min/max
(:func:`~se3drake.core.scalar.max_of`) and :func:`~se3drake.core.scalar.positive_part`,
and the quadrotor selects between the two results with
:func:`~se3drake.core.scalar.select`, so the allocation is the same code on float,
AutoDiffXd and symbolic Expression (the compiled backend generates it); no Python
branch depends on a value.
"""

from __future__ import annotations

from typing import Any, Dict

import numpy as np
import pydrake.symbolic as sym

from se3drake.core.scalar import any_of, max_of, positive_part

def _min(a, b):
    if isinstance(a, sym.Expression) or isinstance(b, sym.Expression):
        return sym.min(a, b)
    return min(a, b)


def _max(a, b):
    return max_of([a, b])


def yaw_band(t, ap, ar, hi):
    """``(L, U)``: the yaws y for which every rotor of ``t + y s_i + (p, -r, -p, r)_i``
    is in ``[0, hi]`` form ``[L, U]`` (empty when L > U); ``ap = |p|``, ``ar = |r|``."""
    return _max(ap - t, t + ar - hi), _min(hi - t - ap, t - ar)


def yaw_stage(y, L, U):
    """PX4's yaw desaturation (two passes of ``desaturateActuators`` along the yaw
    column) in closed form: y clipped to ``[L, U]``, or the band's midpoint when it is
    empty (the half step balances the two pairs' violations).  Written branch-free:
    ``clip(y, min(L, M), max(U, M))`` with ``M = (L + U) / 2``."""
    M = (L + U) * 0.5
    return _min(_max(y, _min(L, M)), _max(U, M))


def thrust_stage(t, top, bottom, hi):
    """PX4's "only reduce thrust" stage (``desaturateActuators(x, thrust, true)``) in
    closed form, for rotors ``t + a_i`` with ``top = max a_i`` and ``bottom = min a_i``:
    ``min(t, max(hi - top, (hi - top - bottom) / 2))``.  When the spread fits
    (``top - bottom <= hi``) the highest rotor is brought down to ``hi``; when it does
    not, PX4's half step centres the rotors on the range; the thrust is never raised
    (the first gain negative: no change)."""
    return _min(t, _max(hi - top, (hi - top - bottom) * 0.5))


def pair_stage(s, c, hi):
    """PX4's roll (or pitch) desaturation of the pair ``c -+ s`` in closed form: s
    clipped to ``[-h, h]``, ``h = max(min(c, hi - c), 0)`` (0 when the pair's centre
    is itself outside the range: both passes then cancel s).  The allocation keeps
    its centres in ``[0, hi]`` and uses ``clip_symmetric(s, centre_room(c, hi))``."""
    return clip_symmetric(s, positive_part(centre_room(c, hi)))


def clip_to(x, hi):
    """x in ``[0, hi]`` (PX4's ``clipActuatorSetpoint``)."""
    return _min(positive_part(x), hi)


def priority_speeds_squared(t, p, r, y, hi):
    """The priority allocation (module doc) of the plain inversion's shares
    ``w_i = t + y s_i + (p, -r, -p, r)_i``: the four ``w_i`` in ``[0, hi]``.

    Every PX4 stage moves one share (thrust t, roll r, pitch p, yaw y), so the stages
    are written on the four shares with the closed forms above (checked against a
    literal transcription of PX4's vector code in ``tests/test_priority_allocation.py``):
    the expression trees stay small, which matters for the symbolic paths (Drake's
    feedthrough analysis, ``Evaluate`` and the compiled backend's program builder walk
    trees, not shared nodes).
    """
    t = clip_to(t, hi)                   # no u1 < 0 or > 4 max (the stages give the same)
    ap, ar = abs(p), abs(r)
    # 1. the yaw baseline: PX4's yaw rule at the demanded (t, p, r), kept where both
    #    pairs' centres t -+ y_c stay in [0, hi]
    yc = clip_symmetric(yaw_stage(y, *yaw_band(t, ap, ar, hi)), centre_room(t, hi))
    # 2. only reduce thrust (t1 stays in [0, hi]), then 3. roll (rotors 2, 4) and
    #    pitch (rotors 1, 3) about the centres t1 -+ y_c
    t1 = thrust_stage(t, _max(yc + ap, ar - yc), _min(yc - ap, -yc - ar), hi)
    yc = clip_symmetric(yc, centre_room(t1, hi))
    h24, h13 = centre_room(t1 - yc, hi), centre_room(t1 + yc, hi)
    # 4. the yaw, given up to the band that (t1, p1, r1) leave (it holds y_c)
    L, U = yaw_band(t1, _min(ap, h13), _min(ar, h24), hi)
    y1 = _min(_max(y, L), U)
    a, b = t1 + y1, t1 - y1
    p1, r1 = clip_symmetric(p, h13), clip_symmetric(r, h24)
    return [clip_to(w, hi) for w in (a + p1, b - r1, a - p1, b + r1)]


def centre_room(t, hi):
    """``min(t, hi - t)``: how far a pair's centre ``t -+ y`` (t in ``[0, hi]``) may
    move by y and stay in ``[0, hi]``; the half-width a pair centred at t can take."""
    return _min(t, hi - t)


def clip_symmetric(x, h):
    """x in ``[-h, h]`` (h >= 0)."""
    return _min(_max(x, -h), h)


def outside(w, hi):
    """A condition: some entry of ``w`` is outside ``[0, hi]``."""
    return any_of([c for wi in w for c in (wi < -wi, wi > hi)])   # wi < -wi: wi < 0


# -- the run summary's numbers ----------------------------------------------------------

def _interval_weights(t):
    """dt_k = t_{k+1} - t_k for each sample but the last (0): a sample's value holds
    until the next one."""
    t = np.asarray(t, dtype=float)
    w = np.zeros(t.shape)
    if t.size >= 2:
        w[:-1] = np.diff(t)
    return w


def saturation_summary(model, t, u_d, clipped) -> Dict[str, Any]:
    """The saturation keys of a run's summary (added beside ``clipped_fraction``).

    * ``time_saturated_s``: the time with at least one command at a limit (the
      allocation's ``clipped`` flags: for the quadrotor a rotor whose plain inversion is
      outside its limits, or whose speed-loop torque is clipped), each sample's flag
      held until the next sample.
    * with a model that has ``allocated_control(u_d)`` (the quadrotor: the u its
      allocation realises in steady state, the rotor dynamics settled), the demand the
      allocation drops, ``lost = u_d - allocated_control(u_d)``:
      ``time_allocation_saturated_s`` (the time with u_d outside what the rotors can
      give: the allocation changed it by more than 1e-12 of u1 or of the entry; the
      other samples, changed only by the mixing's round-off, lose nothing), ``torque_lost_Nms`` (the integral of
      ``|(lost_2, lost_3, lost_4)|``, trapezoidal), ``torque_lost_by_axis_Nms``
      (``u2``, ``u3``, ``u4``: the integrals of each ``|lost_j|``),
      ``max_torque_lost_Nm``, ``thrust_lost_Ns`` (the integral of ``|lost_1|``), and
      ``allocation`` (the model's ``allocation`` setting).
    """
    t = np.asarray(t, dtype=float)
    held = _interval_weights(t)
    C = np.asarray(clipped, dtype=float)
    flagged = np.any(C > 0.5, axis=1) if C.size else np.zeros(t.shape, dtype=bool)
    out = {"time_saturated_s": float(np.sum(held[flagged]))}
    if not hasattr(model, "allocated_control"):
        return out
    U = np.asarray(u_d, dtype=float)
    A = np.array([model.allocated_control(u) for u in U]).reshape(U.shape)
    lost = U - A
    # a sample the allocation left as it was (the mixing's round-off only) loses nothing
    changed = np.any(np.abs(lost) > 1e-12 * (np.abs(U[:, :1]) + np.abs(U)), axis=1)
    lost[~changed] = 0.0
    torque = np.linalg.norm(lost[:, 1:4], axis=1)

    def integral(y):
        return float(np.trapezoid(y, t)) if t.size >= 2 else 0.0

    out |= {
        "allocation": str(getattr(model, "allocation", "clip")),
        "time_allocation_saturated_s": float(np.sum(held[changed])),
        "torque_lost_Nms": integral(torque),
        "torque_lost_by_axis_Nms": {n: integral(np.abs(lost[:, j]))
                                    for j, n in ((1, "u2"), (2, "u3"), (3, "u4"))},
        "max_torque_lost_Nm": float(torque.max()) if torque.size else 0.0,
        "thrust_lost_Ns": integral(np.abs(lost[:, 0])),
    }
    return out
