"""Quadrotor: four rotors with speed dynamics and the mixing of thesis Section 2.2
("Unmanned aerial vehicle: Quadrotor", pp. 20-21).

Physical model (Castillo, Lozano and Dzul [4], as in the thesis)
----------------------------------------------------------------
Rotor i (speed ``Omega_ri >= 0``, a state) is driven by its motor torque ``tau_ri``
(the command) against aerodynamic drag::

    I_rz dOmega_ri/dt = -b Omega_ri^2 + tau_ri,        f_i = gamma Omega_ri^2

(``-b Omega_ri |Omega_ri|`` and ``gamma Omega_ri |Omega_ri|`` here, equal on the physical
domain ``Omega_ri >= 0``, which the dynamics keep since ``tau_ri >= 0``.)  Every thrust
f_i acts along ``-z_b``.  The rotors sit at ``d e1`` (1), ``d e2`` (2), ``-d e1`` (3)
and ``-d e2`` (4) of the body frame (x_b forward, y_b right, z_b down), so
``sum_i r_i x (-f_i e3)`` gives the thesis's

    u1 = f1 + f2 + f3 + f4,   u2 = d (f4 - f2),   u3 = d (f1 - f3),

and the body receives the reactions of the four motors about z_b,
``u4 = tau_r1 - tau_r2 + tau_r3 - tau_r4`` (instantaneous motor torques).  In steady
state (``dOmega_ri/dt = 0``) ``tau_ri = b Omega_ri^2`` and ``f_i = c tau_ri`` with
``c = gamma / b``, which is the thesis's matrix (p. 21)::

    [u1]   [ c    c    c    c ] [tau_r1]
    [u2] = [ 0  -cd    0   cd ] [tau_r2]
    [u3]   [cd    0  -cd    0 ] [tau_r3]
    [u4]   [ 1   -1    1   -1 ] [tau_r4]

Spin directions (a sign convention of the printed matrix)
---------------------------------------------------------
A motor driving its rotor with torque ``tau_ri s_i e3`` (the rotor spins with
angular velocity ``s_i Omega_ri e3`` relative to the body) pushes the body with
``-s_i tau_ri e3``.  The row (1, -1, 1, -1) therefore means ``s = (-1, +1, -1, +1)``
(:attr:`Quadrotor.spin_signs`): rotors 1 and 3 (on x_b) spin about ``-e3`` (up),
i.e. counter-clockwise seen from above, and rotors 2 and 4 (on y_b) clockwise seen
from above.  The thesis's text says the rotors on x_b turn "clockwise": with z_b
down, "clockwise seen from above" is ``+Omega e3`` and would flip the sign of the
u4 row.  The printed matrix is consistent when "clockwise" is seen from below (from
the z_b side); we keep the matrix and these spin directions.  With them, the
rotors' angular momentum about z_b relative to the body is
``h_r = I_rz sum_i s_i Omega_ri`` and (checked in ``tests/test_actuators.py``)

    u4 + dh_r/dt = -b sum_i s_i Omega_ri^2

(the air's drag on the rotors is the only yaw torque on body + rotors): in steady
state the body is yawed against the spin of the faster rotors.

``gyroscopic = True`` adds the rotors' gyroscopic torque ``-Omega x (h_r e3)``
through the ``wrench`` output (the thesis neglects it, p. 20, and so does Chapter 6's
assumption 4).  Like the thesis, the rotor equation neglects the body's yaw
acceleration in the rotor's absolute spin (``I_rz dOmega_z/dt``, ``I_rz / J_z ~ 5e-5``).

Allocation (the controller side)
--------------------------------
1. invert the steady-state mixing for the desired rotor thrusts f_i (equivalently
   ``Omega_bar_i^2 = f_i / gamma``)::

       f1 = (u1 + c u4)/4 + u3/(2d),   f3 = (u1 + c u4)/4 - u3/(2d),
       f2 = (u1 - c u4)/4 - u2/(2d),   f4 = (u1 - c u4)/4 + u2/(2d);

2. keep ``Omega_bar_i^2`` in ``[0, max_motor_torque / b]`` (no negative thrust; no
   steady thrust beyond the motor's torque; a rotor of step 1 outside is reported
   clipped), by ``allocation``:

   * ``clip`` (the default, the original model): each rotor clipped on its own, so a
     saturated rotor changes the collective thrust and turns the applied torque;
   * ``priority``: PX4's sequential desaturation (yaw given up first; when no yaw lets
     thrust and roll/pitch be met, the thrust is reduced if a rotor is above its
     maximum, never raised, then roll and pitch), as
     :mod:`se3drake.blocks.vehicle.desaturation` reads and cites it.  Identical to
     ``clip`` (bit for bit) while no rotor of step 1 is outside its limits;
3. the speed loop (the form of Chapter 6's rotor law, gain ``K5``, p. 73)::

       tau_ri = b Omega_bar_i^2 - k_speed (Omega_ri - Omega_bar_i),

   clipped to ``[0, max_motor_torque]``: reported clipped.

Its unique equilibrium is ``Omega_ri = Omega_bar_i``, where the actuator gives u_d.
The allocation ignores the gyroscopic torque.

Default constants (a 2 kg quadrotor, Table 5.1's mass)
-----------------------------------------------------
``gamma = 3e-5 N s^2``: hover (f_i = m g / 4 = 4.9 N) at ``Omega = 404 rad/s``
(3860 rpm); ``b = 5e-7 N m s^2`` (torque-to-thrust ratio ``b / gamma = 1/60 m``, so
``c = 60 1/m``), hover motor torque 0.082 N m (33 W a rotor); ``I_rz = 6e-5 kg m^2``
(a 10-inch propeller with its motor bell); arm ``d = 0.25 m``;
``max_motor_torque = 0.25 N m``: steady speed up to 707 rad/s and 15 N a rotor (3 m g
in all); ``k_speed = 0.005 N m s``: the speed loop's time constant at hover
``I_rz / (2 b Omega + k_speed) = 11 ms`` (open loop: 0.15 s).

Scalar types: float, AutoDiffXd and symbolic Expression everywhere (limits as
symbolic min/max, see :func:`~se3drake.core.scalar.clip_scalar`; the branches of the
allocations through :func:`~se3drake.core.scalar.select`, so the compiled backend
generates them).
"""

import math
from dataclasses import dataclass

import numpy as np
import pydrake.symbolic as sym

from se3drake.blocks.vehicle.desaturation import outside, priority_speeds_squared
from se3drake.core.scalar import _flag, _positive, clip_scalar, flag_or, select

#: the values of :attr:`Quadrotor.allocation`.
ALLOCATIONS = ("clip", "priority")


def _sqrt(x):
    if isinstance(x, float):
        return math.sqrt(x)
    if isinstance(x, sym.Expression):
        # the same Expression; numpy's object loop would report a spurious invalid
        # value (see se3drake.core.scalar.symbolic_arithmetic)
        return sym.sqrt(x)
    return np.sqrt(x)


@dataclass
class Quadrotor:
    """Four rotors with speed dynamics (Section 2.2, pp. 20-21); see the module doc.

    Attributes:
        gamma: thrust coefficient, f_i = gamma Omega_ri^2 (N s^2).
        b: drag-torque coefficient of a rotor, b Omega_ri^2 (N m s^2).
        I_rz: rotor moment of inertia about its axis (kg m^2).
        d: distance from the centre of mass to each rotor (m).
        k_speed: gain of the allocation's rotor-speed loop (N m s; Chapter 6's K5).
        max_motor_torque: largest motor torque; the commands are clipped to
            [0, max_motor_torque] (N m).
        gyroscopic: apply the rotors' gyroscopic torque (False: the thesis's model).
        allocation: ``clip`` (each rotor clipped on its own: the original model) or
            ``priority`` (PX4's sequential desaturation: thrust and roll/pitch kept,
            yaw given up first; module doc, step 2).
    """
    gamma: float = 3.0e-5
    b: float = 5.0e-7
    I_rz: float = 6.0e-5
    d: float = 0.25
    k_speed: float = 0.005
    max_motor_torque: float = 0.25
    gyroscopic: bool = False
    allocation: str = "clip"

    command_names = ("tau_r1", "tau_r2", "tau_r3", "tau_r4")
    state_names = ("Omega_r1", "Omega_r2", "Omega_r3", "Omega_r4")
    #: s_i: rotor i spins with angular velocity s_i Omega_ri e3 relative to the body.
    spin_signs = (-1.0, 1.0, -1.0, 1.0)

    def check(self):
        """Return self; ValueError naming a bad field."""
        for name in ("gamma", "b", "I_rz", "d", "k_speed"):
            _positive("Quadrotor", name, getattr(self, name))
        _positive("Quadrotor", "max_motor_torque", self.max_motor_torque, allow_inf=True)
        _flag("Quadrotor", "gyroscopic", self.gyroscopic)
        if not isinstance(self.allocation, str) or self.allocation not in ALLOCATIONS:
            raise ValueError(f"Quadrotor.allocation must be one of "
                             f"{', '.join(ALLOCATIONS)}, got {self.allocation!r}")
        return self

    # -- helpers -------------------------------------------------------------
    def mixing_matrix(self):
        """The thesis's steady-state matrix: u = M tau_r (p. 21)."""
        c, cd = self.gamma / self.b, self.gamma / self.b * self.d
        return np.array([[c, c, c, c], [0.0, -cd, 0.0, cd], [cd, 0.0, -cd, 0.0],
                         [1.0, -1.0, 1.0, -1.0]])

    def rotor_positions(self):
        """Rotor hubs r_i in the body frame (rows), m."""
        d = self.d
        return np.array([[d, 0.0, 0.0], [0.0, d, 0.0], [-d, 0.0, 0.0], [0.0, -d, 0.0]])

    def rotor_momentum(self, state):
        """h_r = I_rz sum_i s_i Omega_ri: the rotors' angular momentum about z_b
        relative to the body (N m s)."""
        w = state
        return self.I_rz * (w[1] + w[3] - w[0] - w[2])

    def _speed_squared(self, u):
        """Steady-state Omega_bar_i^2 realising u, kept in [0, max/b] by the
        ``allocation`` (module doc, step 2); flags (a rotor of the plain inversion
        outside its limits)."""
        c, d2 = self.gamma / self.b, 2.0 * self.d
        A = (u[0] + c * u[3]) * 0.25
        B = (u[0] - c * u[3]) * 0.25
        f = (A + u[2] / d2, B - u[1] / d2, A - u[2] / d2, B + u[1] / d2)
        top, g = self.max_motor_torque / self.b, self.gamma
        out = [clip_scalar(fi / g, 0.0, top) for fi in f]
        w2, flags = [o[0] for o in out], [o[1] for o in out]
        if self.allocation == "priority":         # a setting, not a value: no branch on T
            raw = [fi / g for fi in f]
            kept = priority_speeds_squared(u[0] * 0.25 / g, u[2] / d2 / g, u[1] / d2 / g,
                                           c * u[3] * 0.25 / g, top)
            sat = outside(raw, top)
            w2 = [select(sat, k, r) for k, r in zip(kept, raw)]
        return w2, flags

    def allocated_control(self, u):
        """The u (4) the allocation realises in steady state (float): the thrusts
        ``gamma Omega_bar_i^2`` and motor torques ``b Omega_bar_i^2`` of step 2 through
        the mixing; equal to u while no rotor saturates."""
        w, _ = self._speed_squared([float(x) for x in np.asarray(u, dtype=float)])
        g, d = self.gamma, self.d
        return np.array([g * (w[0] + w[1] + w[2] + w[3]), d * g * (w[3] - w[1]),
                         d * g * (w[0] - w[2]), self.b * (w[0] - w[1] + w[2] - w[3])])

    # -- protocol --------------------------------------------------------------
    def equilibrium_state(self, u):
        """Rotor speeds holding u steadily: sqrt(f_i / gamma) (clipped to the limits)."""
        w2, _ = self._speed_squared([float(x) for x in np.asarray(u, dtype=float)])
        return np.array([math.sqrt(x) for x in w2])

    def derivatives(self, command, state, vehicle):
        """dOmega_ri/dt = (tau_ri - b Omega_ri |Omega_ri|) / I_rz, tau_ri clipped."""
        top, b, I = self.max_motor_torque, self.b, self.I_rz
        out = []
        for i in range(4):
            t, _ = clip_scalar(command[i], 0.0, top)
            w = state[i]
            out.append((t - b * w * abs(w)) / I)
        return np.array(out)

    def wrench(self, command, state, vehicle):
        """u from the rotor thrusts and motor reactions; torque_B the gyroscopic one."""
        top, g, d = self.max_motor_torque, self.gamma, self.d
        t = [clip_scalar(command[i], 0.0, top)[0] for i in range(4)]
        w = state
        f = [g * w[i] * abs(w[i]) for i in range(4)]
        u = np.array([f[0] + f[1] + f[2] + f[3], d * (f[3] - f[1]), d * (f[0] - f[2]),
                      t[0] - t[1] + t[2] - t[3]])
        if self.gyroscopic:
            h = self.rotor_momentum(w)
            W = vehicle.Omega
            torque = np.array([-W[1] * h, W[0] * h, 0.0 * h])      # -Omega x (h e3)
        else:
            torque = np.zeros(3)
        return u, np.zeros(3), torque

    def allocate(self, u_d, state, vehicle):
        """Motor torques realising u_d (module doc, steps 1-3); flags per rotor."""
        w2, flags = self._speed_squared(u_d)
        b, k, top = self.b, self.k_speed, self.max_motor_torque
        cmd = []
        for i in range(4):
            wb = select(w2[i] > 0.0, _sqrt(w2[i]), w2[i] * 0.0)
            t, f = clip_scalar(b * w2[i] - k * (state[i] - wb), 0.0, top)
            cmd.append(t)
            flags[i] = flag_or(flags[i], f)
        return np.array(cmd), np.array(flags)
