"""Satellite: a thruster and three reaction wheels (thesis Section 2.2, "Space vehicle:
Satellite", p. 20).

The thesis: reaction wheels on the three body axes produce reaction torques
``tau_wx, tau_wy, tau_wz`` about the body axes, and a thruster on the negative
``z_b`` axis produces a thrust of magnitude u1 (through the centre of mass), so that

    u = (u1, u2, u3, u4) = (u1, tau_wx, tau_wy, tau_wz)

drives (2.9)-(2.10).  That is this model with ``gyroscopic = False`` (the default).

Wheel momentum (derivation, body frame)
---------------------------------------
Let ``J`` be the inertia of body and wheels with the wheels locked (the plant's J)
and ``h_w`` the body-frame components of the wheels' angular momentum *relative to
the body* (``h_wi = I_w omega_i`` for wheel i spinning at omega_i about body axis
i).  The total angular momentum about the centre of mass is ``H = J Omega + h_w``
(body frame); with an external torque ``tau_ext`` (body frame) Euler's law in the
inertial frame, ``d(R H)/dt = R tau_ext``, reads in the body frame

    J dOmega/dt + dh_w/dt + Omega x (J Omega + h_w) = tau_ext.

The wheels are fixed in the body, so their momentum's body-frame components change
only by the motors: the command ``tau_w`` is *the torque the wheels exert on the
body*, and the wheels get its opposite,

    dh_w/dt = -tau_w                         (body-frame components; no Omega x h_w here)

which leaves

    J dOmega/dt + Omega x J Omega = tau_w - Omega x h_w + tau_ext.

The term ``-Omega x h_w`` (the wheels' gyroscopic torque) is not in the thesis's
u = tau_w; with ``gyroscopic = True`` it is applied through the ``wrench`` output
(the plant's ``disturbance`` input) and then ``R (J Omega + h_w)`` is constant when
``tau_ext = 0`` whatever the wheel commands (``tests/test_actuators.py`` checks it on
a tumbling satellite).  With the definition above ``tau_w = -dh_w/dt`` is exact;
the wheel *motor* torque differs from it by ``I_w dOmega_i/dt`` (the wheel's share
of the body's acceleration), which a wheel-speed loop absorbs.

Limits
------
* ``thrust`` in ``[0, max_thrust]``; each ``tau_wi`` in ``[-max_wheel_torque, max_wheel_torque]``;
* wheel speed: ``|h_wi| <= max_wheel_momentum``: a wheel at (or beyond) its limit
  gets no torque that would drive it further (``tau_wi < 0`` when ``h_wi >= max``,
  ``tau_wi > 0`` when ``h_wi <= -max``), in the physical model (:meth:`derivatives`
  and :meth:`wrench` use the same torque) and in :meth:`allocate` (reported clipped).

Allocation is the identity with these clippings; with ``gyroscopic = True`` it also
cancels the known gyroscopic torque (``tau_w = tau_d + Omega x h_w``), so the body
receives ``tau_d`` while nothing is clipped.

Scalar types: float and AutoDiffXd everywhere (the clippings compare values, see
:func:`clip_scalar`); symbolic Expression in the physical model (:meth:`wrench`,
:meth:`derivatives`: limits as symbolic min/max, which Drake's diagram building
needs), not in :meth:`allocate`.
"""

from dataclasses import dataclass

import numpy as np
import pydrake.symbolic as sym
from pydrake.symbolic import Formula

from se3drake.core.scalar import _flag, _positive, clip_scalar


@dataclass
class Satellite:
    """Thruster along -z_b and three reaction wheels (Section 2.2, p. 20).

    Attributes:
        max_thrust: largest thrust u1 (N).
        max_wheel_torque: largest |tau_wi|, the reaction torque of one wheel on the body (N m).
        max_wheel_momentum: largest |h_wi|, one wheel's momentum relative to the
            body (N m s); the wheel's speed limit.
        gyroscopic: apply the wheels' gyroscopic torque ``-Omega x h_w`` (False:
            the thesis's model u = (u1, tau_w)).

    Defaults are sized for Table 5.1's vehicle (m = 2 kg, J = 1.2416 I kg m^2):
    twice its weight at 9.81 m/s^2, wheel torques and momenta a tracker needs for
    slewing it by tens of degrees in a few seconds.
    """
    max_thrust: float = 40.0
    max_wheel_torque: float = 2.0
    max_wheel_momentum: float = 5.0
    gyroscopic: bool = False

    command_names = ("thrust", "tau_wx", "tau_wy", "tau_wz")
    state_names = ("h_wx", "h_wy", "h_wz")

    def check(self):
        """Return self; ValueError naming a bad field."""
        for name in ("max_thrust", "max_wheel_torque", "max_wheel_momentum"):
            _positive("Satellite", name, getattr(self, name), allow_inf=True)
        _flag("Satellite", "gyroscopic", self.gyroscopic)
        return self

    def equilibrium_state(self, u):
        """h_w = 0 (wheels at rest relative to the body).

        Only u with zero torque is held steadily (``dh_w/dt = -tau_w``); for a nonzero
        torque the wheels spin up, and h_w = 0 is the natural start.
        """
        return np.zeros(3)

    def _wheel_torques(self, tau, h):
        """Torques clipped to +-max_wheel_torque and by the momentum limit; flags."""
        tmax, hmax = self.max_wheel_torque, self.max_wheel_momentum
        out, flags = [], []
        for i in range(3):
            t, f = clip_scalar(tau[i], -tmax, tmax)
            full = h[i] >= hmax
            if type(full) is Formula:        # symbolic (physical model only)
                stop = sym.logical_or(sym.logical_and(full, t < 0.0),
                                      sym.logical_and(h[i] <= -hmax, t > 0.0))
                t, f = sym.if_then_else(stop, 0.0, t), sym.if_then_else(stop, 1.0, f)
            elif (full and t < 0.0) or (h[i] <= -hmax and t > 0.0):
                t, f = t * 0.0, 1.0
            out.append(t)
            flags.append(f)
        return out, flags

    def derivatives(self, command, state, vehicle):
        """dh_w/dt = -tau_w (applied, clipped torques)."""
        t, _ = self._wheel_torques(command[1:4], state)
        return np.array([-t[0], -t[1], -t[2]])

    def wrench(self, command, state, vehicle):
        """u = (u1, tau_w) after the limits; torque_B = -Omega x h_w when gyroscopic."""
        u1, _ = clip_scalar(command[0], 0.0, self.max_thrust)
        t, _ = self._wheel_torques(command[1:4], state)
        u = np.array([u1, t[0], t[1], t[2]])
        if self.gyroscopic:
            W, h = vehicle.Omega, state
            torque = np.array([W[2] * h[1] - W[1] * h[2],
                               W[0] * h[2] - W[2] * h[0],
                               W[1] * h[0] - W[0] * h[1]])      # -Omega x h_w
        else:
            torque = np.zeros(3)
        return u, np.zeros(3), torque

    def allocate(self, u_d, state, vehicle):
        """(thrust, tau_w) = u_d (+ Omega x h_w when gyroscopic), clipped; flags."""
        thrust, f0 = clip_scalar(u_d[0], 0.0, self.max_thrust)
        tau = u_d[1:4]
        if self.gyroscopic:
            W, h = vehicle.Omega, state
            tau = [tau[0] + W[1] * h[2] - W[2] * h[1],
                   tau[1] + W[2] * h[0] - W[0] * h[2],
                   tau[2] + W[0] * h[1] - W[1] * h[0]]          # + Omega x h_w
        t, flags = self._wheel_torques(tau, state)
        return np.array([thrust, t[0], t[1], t[2]]), np.array([f0] + flags)
