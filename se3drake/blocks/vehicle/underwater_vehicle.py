"""Automated underwater vehicle: a propeller, a rudder and stern planes (thesis
Section 2.2, "Automated underwater vehicle", pp. 22-23).

The thesis: a propeller at the back produces a thrust of magnitude u1 along
``-z_b`` (so the vehicle's nose points along ``-z_b``); the rudder angle delta_R
induces a torque about x_b and the stern angle delta_S one about y_b (Fossen [9])::

    u1 = thrust
    u2 = x_R (1/2) rho c_L S_R delta_R v_R^2
    u3 = x_S (1/2) rho c_L S_S delta_S v_S^2
    u4 = 0            (no active control about z_b; the vehicle is kept upright by
                       its weight distribution)

``x_R, x_S`` are the axial positions of the rudder and stern posts (measured
forward along the thrust axis ``-z_b``; negative: behind the centre of mass),
``rho`` the water's density, ``c_L`` the fins' lift-curve slope (1/rad),
``S_R, S_S`` the fin areas.  Sign of the angles: a fin at axial position x (the
point ``-x e3``) whose lift ``L = (1/2) rho c_L S delta v^2`` acts along ``+y_b``
(rudder) or ``-x_b`` (stern) has the moment ``x L`` about ``+x_b`` (``+y_b``), which
is the thesis's formula.  The fins' lift *forces* are neglected, as in the thesis.

Effective speed: the fins see the flow along the vehicle's axis, so
``v_R = v_S = v_axial = -(R^T v)_3``, the component of the velocity along the thrust
axis ``-z_b`` (cruising forward: ``v_axial > 0``).  ``v^2`` as in the thesis (so a
fin's moment does not change sign when moving backwards).

No actuator states.  Allocation: ``thrust = u1`` clipped to ``[0, max_thrust]``;
``delta = u / (k v_axial^2)`` with ``k = x (1/2) rho c_L S``, clipped to
``+-max_fin_angle``.  Below ``min_speed`` the fins cannot produce the torque (the
thesis: "control is not appropriate at low speeds"): the division uses
``min_speed^2`` (a bounded command) and a nonzero torque is reported clipped.  u4
has no command: a nonzero u4_d is ignored (the vehicle realises u4 = 0).

Defaults: a small AUV of the REMUS-100 class (Prestero, MIT 2001, 1.6 m, 31 kg):
``rho = 1025 kg/m^3`` (sea water), ``c_L = 3.12 1/rad``, ``S_R = S_S = 0.0133 m^2``
(a pair of 6.65e-3 m^2 fins in each plane), ``x_R = x_S = -0.638 m``,
``max_fin_angle = 0.24 rad`` (13.6 deg), ``max_thrust = 20 N``, ``min_speed = 0.3 m/s``.
At 1.5 m/s the fins give up to 7.3 N m (|k| = 13.6 N m s^2/rad a plane).

Scalar types: float and AutoDiffXd everywhere; symbolic Expression in the physical
model (:meth:`~UnderwaterVehicle.wrench`; limits as symbolic min/max, see
:func:`~se3drake.core.scalar.clip_scalar`), not in the allocation.
"""

from dataclasses import dataclass

import numpy as np

from se3drake.core.scalar import _positive, both, clip_scalar, select


def axial_speed(vehicle):
    """v_axial = -(R^T v)_3: the speed along the thrust axis -z_b (m/s)."""
    R, v = vehicle.R, vehicle.v
    return -(R[0, 2] * v[0] + R[1, 2] * v[1] + R[2, 2] * v[2])


@dataclass
class UnderwaterVehicle:
    """Thrust, rudder and stern angles (Section 2.2, pp. 22-23); see the module doc.

    Attributes:
        rho: fluid density (kg/m^3).
        c_L: fin lift-curve slope (1/rad).
        S_R, S_S: rudder and stern fin areas (m^2).
        x_R, x_S: axial positions of the rudder and stern posts, forward along -z_b (m).
        max_thrust: largest propeller thrust (N).
        max_fin_angle: largest |delta_R|, |delta_S| (rad).
        min_speed: axial speed below which the fins are reported clipped (m/s).
    """
    rho: float = 1025.0
    c_L: float = 3.12
    S_R: float = 0.0133
    S_S: float = 0.0133
    x_R: float = -0.638
    x_S: float = -0.638
    max_thrust: float = 20.0
    max_fin_angle: float = 0.24
    min_speed: float = 0.3

    command_names = ("thrust", "delta_R", "delta_S")
    state_names = ()

    def check(self):
        """Return self; ValueError naming a bad field."""
        for name in ("rho", "c_L", "S_R", "S_S", "max_fin_angle", "min_speed"):
            _positive("UnderwaterVehicle", name, getattr(self, name))
        _positive("UnderwaterVehicle", "max_thrust", self.max_thrust, allow_inf=True)
        for name in ("x_R", "x_S"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v != 0):
                raise ValueError(f"UnderwaterVehicle.{name} must be a finite nonzero "
                                 f"number (a fin at the centre of mass has no moment), got {v!r}")
        return self

    def fin_coefficients(self):
        """(k_R, k_S) with u2 = k_R delta_R v^2, u3 = k_S delta_S v^2 (N m s^2 / m^2 / rad)."""
        q = 0.5 * self.rho * self.c_L
        return self.x_R * q * self.S_R, self.x_S * q * self.S_S

    def equilibrium_state(self, u):
        """No actuator state."""
        return np.zeros(0)

    def derivatives(self, command, state, vehicle):
        return np.zeros(0)

    def wrench(self, command, state, vehicle):
        """u = (thrust, k_R delta_R v^2, k_S delta_S v^2, 0), commands clipped."""
        kR, kS = self.fin_coefficients()
        a = self.max_fin_angle
        u1, _ = clip_scalar(command[0], 0.0, self.max_thrust)
        dR, _ = clip_scalar(command[1], -a, a)
        dS, _ = clip_scalar(command[2], -a, a)
        va = axial_speed(vehicle)
        v2 = va * va
        return np.array([u1, kR * dR * v2, kS * dS * v2, 0.0 * u1]), np.zeros(3), np.zeros(3)

    def allocate(self, u_d, state, vehicle):
        """(thrust, delta_R, delta_S) realising u_d's u1, u2, u3; flags (module doc)."""
        kR, kS = self.fin_coefficients()
        a, vmin = self.max_fin_angle, self.min_speed
        thrust, f0 = clip_scalar(u_d[0], 0.0, self.max_thrust)
        va = axial_speed(vehicle)
        v2 = va * va
        slow = v2 < vmin * vmin
        v2 = select(slow, v2 * 0.0 + vmin * vmin, v2)
        dR, fR = clip_scalar(u_d[1] / (kR * v2), -a, a)
        dS, fS = clip_scalar(u_d[2] / (kS * v2), -a, a)
        fR = select(both(slow, u_d[1] != 0.0), 1.0, fR)
        fS = select(both(slow, u_d[2] != 0.0), 1.0, fS)
        return np.array([thrust, dR, dS]), np.array([f0, fR, fS])
