"""A design check before a run: do the attitude loop's time scales fit the integrator, the
actuators and the translational loop?  (``se3drake simulate`` prints the warning of
:func:`design_warning` before a position-loop run, through
:meth:`se3drake.api.kinds.PositionLoopKind.warnings`.)

The cascade of Figure 4.1 rests on time-scale separation: the attitude loop tracks R_d
faster than the position moves, and it is itself slow enough for what carries it out,
the integrator's largest step and the actuators' own lags.  Gains copied from one
vehicle to another break this: the thesis's K_R = 200 N m, K_Omega = 8 N m s on its
J = 1.2416 kg m^2 give an attitude loop of 17.9 rad/s; on a Crazyflie's 1.7e-5 kg m^2
the same gains give a rate pole near 5e5 1/s, which no step of 0.1 s resolves: through
the rotors' lag and torque limits the loop chatters, and the error-controlled
integrator takes a step every fraction of a millisecond (a run that once wrote a 1.2 GB
trajectory.csv).

Everything is linearised at hover:

* **attitude** -- the tracker's ``linear_gains()`` (K, K_Omega) give, per axis,
  ``J theta'' + K_Omega theta' + K theta = 0``: (5.3) ``K = K_R diag(A - a_i)``
  (A = a_1 + a_2 + a_3), Wen's quaternion PD ``K_Q/2``, Lee's ``k_R``, the Euler tracker's
  ``K3``; with an actuator, K and K_Omega are multiplied by its steady torque gain G0
  (the torque it realises per torque asked, at hover).  ``omega_fast`` and ``omega_slow``
  are the largest and smallest |lambda| of ``[[0, I], [-J^-1 G0 K, -J^-1 G0 K_Omega]]``
  (an underdamped axis: its natural frequency ``omega_n = sqrt(k_i / J_ii)``; an
  overdamped one: about ``K_Omega / J_ii`` and ``k_i / K_Omega``).
* **translational** -- the law's linear region, ``e'' = -kp e - kd e'`` per axis
  (``linear_gains()``: the nested saturation (5.1) ``kp = K1``, ``kd = K2 + K1/K2``; the
  saturated PD ``kx``, ``kv``); ``omega_trans`` = the largest |root| of
  ``s^2 + kd s + kp``.
* **actuator** -- allocation and actuator linearised at the hover equilibrium
  (finite differences of the model's ``allocate``, ``derivatives`` and ``wrench``), the
  torque response ``G(s) = C (sI - A)^-1 B + D``; ``omega_act`` is the lowest frequency
  at which a torque channel lags its steady response by 45 degrees or has lost 3 dB
  (``G_ii(j w) / G_ii(0)``: ``1/tau`` for a first-order lag of time constant tau, the
  rotors' speed loop ``I_rz / (2 b Omega + k_speed)``; a response above the steady one,
  the quadrotor's yaw kick of the motor torques, is no lag).

The warning, one line, when

* ``omega_fast * max_step > STEP_LIMIT`` (10): the fastest attitude pole is ten times
  beyond what a step of ``simulation.max_step`` resolves; an explicit integrator follows
  it only with steps under about ``2.5 / omega_fast`` (RK3's stability limit): a stiff,
  slow run with a huge log, or, through saturated actuators, a chattering one;
* ``omega_fast > ACTUATOR_LIMIT * omega_act`` (3): the attitude loop asks for torque
  three times faster than the actuators deliver it (the shipped rotorcraft keep it
  under a fifth; the thesis's coaxial helicopter of Chapter 6 sits at 1.1: its moving
  mass's reaction force cancels the displacement's torque near 14 rad/s, a bandwidth of
  7.5 rad/s);
* ``omega_slow < SEPARATION_LIMIT * omega_trans`` (0.5): the attitude loop's slowest
  pole is under half the translational loop's fastest one (the separation is lost: the
  thesis's Chapter 5 design has a factor 17.5; its Chapter 6 design, Table 6.3 with the
  printed moving-mass law, sits at 0.99 and flies, Figure 6.3, so the line is below it).

It gives the numbers and gains that fit: the tracker's gains placing every attitude axis
at ``omega*`` with damping ``ZETA_FIT`` (0.7), ``omega*`` the geometric mean of
``[FIT_SEPARATION * omega_trans, min(FIT_STEP / max_step, omega_act / FIT_ACTUATOR)]``
(5, 2, 3): e.g. for (5.3) ``K_R = omega*^2 mean(J_ii / (A - a_i))``, ``K_Omega =
2 zeta omega* mean(J_ii)``.  When the tracker has the thesis's gains (its defaults,
designed for Table 5.1's J = 1.2416 kg m^2) and, scaled with the inertia, they pass,
``K' = K J'/J`` with ``J' = (J_11 + J_22)/2`` (the same roll and pitch poles on the new
vehicle), those are given too.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Dict, Optional

import numpy as np

from se3drake.blocks.vehicle.actuator import (VehicleSignals, algebraic_state_names,
                                              hover_control)
from se3drake.scenarios.tracking import Scenario


#: warn when omega_fast * max_step exceeds this.
STEP_LIMIT = 10.0
#: warn when omega_fast exceeds this many times the actuators' bandwidth.
ACTUATOR_LIMIT = 3.0
#: warn when omega_slow is below this many times the translational bandwidth.
SEPARATION_LIMIT = 0.5
#: the suggested gains: damping, and the band omega* is placed in (module doc).
ZETA_FIT = 0.7
FIT_SEPARATION, FIT_STEP, FIT_ACTUATOR = 5.0, 2.0, 3.0
#: Table 5.1's inertia (kg m^2), the vehicle the thesis's gains were designed for.
THESIS_INERTIA = 1.2416

#: the gain names of each tracker: (stiffness, rate) and the stiffness shape per axis
#: (k_i = gain * shape_i).
_GAINS = {"ModifiedTrace": ("KR", "KOmega"), "QuaternionPD": ("KQ", "KOmega"),
          "LeeGeometric": ("KR", "KOmega"), "EulerTracker": ("K3", "K4")}


def _shape(tracker) -> np.ndarray:
    """k_i / (the stiffness gain) per axis: (5.3)'s A - a_i, Wen's 1/2, else 1."""
    name = type(tracker).__name__
    if name == "ModifiedTrace":
        a = np.asarray(tracker.a, dtype=float)
        return a.sum() - a
    if name == "QuaternionPD":
        return np.full(3, -0.5 if tracker.sign == "printed" else 0.5)
    return np.ones(3)


def attitude_modes(J, K, D, G0=None) -> np.ndarray:
    """The 6 eigenvalues of the linearised attitude error dynamics
    ``J theta'' = -G0 (K theta + D theta')`` (G0: identity when None)."""
    J = np.asarray(J, dtype=float)
    G0 = np.eye(3) if G0 is None else np.asarray(G0, dtype=float)
    Ji = np.linalg.inv(J)
    A = np.block([[np.zeros((3, 3)), np.eye(3)],
                  [-Ji @ G0 @ np.asarray(K, dtype=float), -Ji @ G0 @ np.asarray(D, dtype=float)]])
    return np.linalg.eigvals(A)


def translational_bandwidth(law) -> float:
    """omega_trans: the largest |root| of s^2 + kd s + kp over the axes (rad/s)."""
    kp, kd = law.linear_gains()
    return float(max(np.abs(np.roots([1.0, kd[j], kp[j]])).max() for j in range(3)))


def _actuator_torque_response(sc: Scenario):
    """(A, B, C, D) of the allocation + actuator linearised at hover, from u_d's torques
    to the torques the body receives (u2..u4 plus the extra body torque); None without
    an actuator or when the model cannot be linearised there."""
    model = getattr(sc, "actuator", None)
    if model is None:
        return None
    model = model.check()
    v = sc.vehicle
    u0 = np.asarray(hover_control(v.mass, v.gravity), dtype=float)
    s0 = np.asarray(model.equilibrium_state(u0), dtype=float)
    alg = set(algebraic_state_names(model))
    integ = [i for i, n in enumerate(model.state_names) if n not in alg]
    veh = VehicleSignals(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))

    def f(ud, xi):
        s = s0.copy()
        s[integ] = xi
        cmd = np.asarray(model.allocate(ud, np.full(len(s), np.nan) if alg else s, veh)[0],
                         dtype=float)
        full = np.asarray(model.complete_state(cmd, xi, veh), dtype=float) if alg else s
        ds = np.asarray(model.derivatives(cmd, full, veh), dtype=float).reshape(-1)
        u, _, torque = model.wrench(cmd, full, veh)
        return ds, np.asarray(u, dtype=float)[1:4] + np.asarray(torque, dtype=float)

    x0 = s0[integ]
    n = len(x0)
    A, C = np.zeros((n, n)), np.zeros((3, n))
    B, D = np.zeros((n, 3)), np.zeros((3, 3))
    with np.errstate(all="ignore"):
        for j in range(n):
            h = 1e-6 * max(abs(x0[j]), 1e-3)
            e = np.zeros(n)
            e[j] = h
            (dp, yp), (dm, ym) = f(u0, x0 + e), f(u0, x0 - e)
            A[:, j], C[:, j] = (dp - dm) / (2 * h), (yp - ym) / (2 * h)
        for j in range(3):
            h = 1e-6 * max(abs(u0[0]), 1e-6)
            e = np.zeros(4)
            e[1 + j] = h
            (dp, yp), (dm, ym) = f(u0 + e, x0), f(u0 - e, x0)
            B[:, j], D[:, j] = (dp - dm) / (2 * h), (yp - ym) / (2 * h)
    if not all(np.all(np.isfinite(M)) for M in (A, B, C, D)):
        return None
    return A, B, C, D


def _response(ABCD, w):
    A, B, C, D = ABCD
    if A.shape[0] == 0:
        return D.astype(complex)
    return C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D


def actuator_bandwidth(sc: Scenario):
    """(omega_act (rad/s; inf without a lag), G0 (3x3, the steady torque gain)) of the
    scenario's actuator, or (None, None) without one (module doc)."""
    try:
        ABCD = _actuator_torque_response(sc)
        if ABCD is None:
            return None, None
        G0 = _response(ABCD, 1e-9).real
    except (ValueError, ArithmeticError, TypeError, np.linalg.LinAlgError):
        return None, None          # a model not linearisable at hover: no actuator check
    live = [i for i in range(3) if abs(G0[i, i]) > 1e-9 * max(1.0, np.abs(G0).max())]

    def lags(w):
        """A torque channel lags 45 degrees or has lost 3 dB at w (a lead or a kick, a
        response above the steady one, is not a lag)."""
        G = _response(ABCD, w)
        for i in live:
            r = G[i, i] / G0[i, i]
            if abs(r) <= 1 / math.sqrt(2) or np.angle(r) <= -math.pi / 4:
                return True
        return False
    grid = np.logspace(-3, 9, 241)
    above = [w for w in grid if lags(w)]
    if not above:
        return math.inf, G0
    hi = above[0]
    lo = hi * grid[0] / grid[1]
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if lags(mid) else (mid, hi)
    return hi, G0


def _fit_gains(tracker, J, w, G0=None) -> Dict[str, float]:
    """The tracker's gains placing every attitude axis near ``w`` with damping
    :data:`ZETA_FIT` (per axis k_i = J_ii w^2, K_Omega = 2 zeta w J_ii, averaged)."""
    Jd = np.diag(np.asarray(J, dtype=float))
    g = np.ones(3) if G0 is None else np.abs(np.diag(np.asarray(G0, dtype=float)))
    g = np.where(g > 0, g, 1.0)
    k_name, d_name = _GAINS[type(tracker).__name__]
    return {k_name: float(w * w * np.mean(Jd / (np.abs(_shape(tracker)) * g))),
            d_name: float(2.0 * ZETA_FIT * w * np.mean(Jd / g))}


def _with_gains(tracker, gains):
    """(K, D) of the tracker with ``gains`` (names of :data:`_GAINS`)."""
    k_name, d_name = _GAINS[type(tracker).__name__]
    K = gains[k_name] * np.diag(_shape(tracker))
    return K, gains[d_name] * np.eye(3)


def _problems(w_fast, w_slow, w_trans, h, w_act):
    """Which of the three conditions of the module doc a loop breaks."""
    out = []
    if w_fast * h > STEP_LIMIT:
        out.append("step")
    if w_act is not None and w_fast > ACTUATOR_LIMIT * w_act:
        out.append("actuator")
    if w_slow < SEPARATION_LIMIT * w_trans:
        out.append("separation")
    return out


def design_report(sc: Scenario) -> Optional[Dict]:
    """The numbers of the check (module doc), or None for a tracker or a translational
    law without ``linear_gains``."""
    tr = sc.tracker.check()
    name = type(tr).__name__
    if name not in _GAINS or not hasattr(sc.translational, "linear_gains"):
        return None
    J = np.asarray(sc.vehicle.inertia, dtype=float)
    w_act, G0 = actuator_bandwidth(sc)
    K, kO = tr.linear_gains()
    with np.errstate(all="ignore"):
        mag = np.abs(attitude_modes(J, K, float(kO) * np.eye(3), G0))
        w_n = np.sqrt(np.abs(np.linalg.eigvals(
            np.linalg.inv(J) @ (np.eye(3) if G0 is None else G0) @ K)))
    if not (np.all(np.isfinite(mag)) and np.all(np.isfinite(w_n))):
        return None
    w_trans = translational_bandwidth(sc.translational)
    h = float(sc.simulation.max_step)
    lo = FIT_SEPARATION * w_trans
    hi = min(FIT_STEP / h, math.inf if w_act is None else w_act / FIT_ACTUATOR)
    w_fit = math.sqrt(lo * hi) if lo <= hi else None
    rep = {"tracker": name, "gains": {g: float(getattr(tr, g)) for g in _GAINS[name]},
           "inertia_diagonal": np.diag(J).tolist(), "omega_fast": float(mag.max()),
           "omega_slow": float(mag.min()), "omega_n": w_n.tolist(),
           "omega_trans": w_trans, "max_step": h, "omega_act": w_act,
           "duration": float(sc.simulation.duration),
           "problems": _problems(float(mag.max()), float(mag.min()), w_trans, h, w_act),
           "fit_band": (lo, hi), "fit_omega": w_fit,
           "fit_gains": None if w_fit is None else _fit_gains(tr, J, w_fit, G0)}
    rep["thesis_scaled_gains"] = _thesis_scaled(tr, J, G0, w_trans, h, w_act)
    return rep


def _thesis_scaled(tr, J, G0, w_trans, h, w_act):
    """The thesis's gains scaled with the inertia (K' = K J'/J, J = Table 5.1's), when the
    tracker has them (its defaults) and, scaled, they pass the check; else None."""
    names = _GAINS[type(tr).__name__]
    default = {f.name: f.default for f in fields(tr)}
    if any(getattr(tr, g) != default.get(g) for g in names):
        return None
    r = _roll_pitch_inertia(J) / THESIS_INERTIA
    gains = {g: float(getattr(tr, g)) * r for g in names}
    with np.errstate(all="ignore"):
        mag = np.abs(attitude_modes(J, *_with_gains(tr, gains), G0))
    if not np.all(np.isfinite(mag)) or _problems(mag.max(), mag.min(), w_trans, h, w_act):
        return None
    return gains


def _roll_pitch_inertia(J) -> float:
    """(J_11 + J_22) / 2: the inertia a scalar gain is scaled with (the roll and pitch
    axes, as diagrams/vehicles/hover_crazyflie.yaml's design)."""
    J = np.asarray(J, dtype=float)
    return float((J[0, 0] + J[1, 1]) / 2)


def _gains_text(gains):
    return ", ".join(f"{k} = {v:.3g}" for k, v in gains.items())


def design_warning(sc: Scenario) -> Optional[str]:
    """The one-line warning of the design check (module doc), or None when the attitude
    loop fits the integrator, the actuators and the translational loop."""
    rep = design_report(sc)
    if rep is None or not rep["problems"]:
        return None
    wf, ws, wt = rep["omega_fast"], rep["omega_slow"], rep["omega_trans"]
    J = rep["inertia_diagonal"]
    what = []
    if "step" in rep["problems"]:
        what.append(f"{wf * rep['max_step']:.3g} x 1/simulation.max_step "
                    f"(max_step = {rep['max_step']:g} s; an explicit step follows it only "
                    f"under 2.5/{wf:.3g} = {2.5 / wf:.2g} s)")
    if "actuator" in rep["problems"]:
        what.append(f"{wf / rep['omega_act']:.3g} x the actuators' bandwidth "
                    f"{rep['omega_act']:.3g} rad/s (time constant "
                    f"{1e3 / rep['omega_act']:.3g} ms)")
    head = (f"warning: design check: the attitude loop ({rep['tracker']}, "
            f"{_gains_text(rep['gains'])}, on J = {min(J):.3g}..{max(J):.3g} kg m^2) has "
            f"poles from {ws:.3g} to {wf:.3g} rad/s (natural frequency "
            f"{min(rep['omega_n']):.3g}..{max(rep['omega_n']):.3g} rad/s)")
    if what:
        head += f"; its fastest pole is {' and '.join(what)}"
    if "separation" in rep["problems"]:
        head += (f"; its slowest pole is {ws / wt:.2g} x the translational loop's "
                 f"{wt:.3g} rad/s (the attitude must be the faster loop)")
    lo, hi = rep["fit_band"]
    if rep["fit_gains"] is None:
        return (head + f"; no attitude gains fit: {FIT_SEPARATION:g} x the translational "
                f"loop ({lo:.3g} rad/s) is above what max_step and the actuators follow "
                f"({hi:.3g} rad/s): lower simulation.max_step or the translational gains")
    head += (f"; gains that fit: {_gains_text(rep['fit_gains'])} (poles near "
             f"{rep['fit_omega']:.3g} rad/s, damping {ZETA_FIT:g})")
    if rep["thesis_scaled_gains"] is not None:
        r = _roll_pitch_inertia(np.diag(J)) / THESIS_INERTIA
        head += (f", or the thesis's gains scaled with the inertia by J/{THESIS_INERTIA:g} "
                 f"= {r:.3g}: {_gains_text(rep['thesis_scaled_gains'])}")
    return head
