"""The coaxial helicopter of Chapter 6: two counter-rotating rotors and a two-axis
moving mass (an actuator model, see :mod:`se3drake.actuator`).

Physical inputs: the motor torques tau_t, tau_b of the top and bottom rotors and the
displacements r_x, r_y of the moving mass m along x_b, y_b (Section 6.1).

Model (rebuilt from first principles; the transcript is garbled)
-----------------------------------------------------------------
*Masses.*  Table 6.1 lists the body, 2.0306 kg, and the moving mass, m = 0.5 kg; the
vehicle's total mass is ``M = 2.0306 + 0.5 = 2.5306 kg`` (what gravity and the
translational stage see).  Displacing the mass by r moves the centre of mass by
``c = (m/M) (r_x, r_y, 0)``.

*Moving-mass torques.*  The thrust ``F = -u1 e3`` acts at the rotor hub, on the z_b
axis through the body origin, so its moment about the displaced centre of mass is
``(p_hub - c) x F = u1 c x e3 = u1 (m/M) (r_y, -r_x, 0)``:

    u2 = u1 (m/M) r_y,     u3 = -u1 (m/M) r_x.

This is what the thesis's text says ("a displacement r_x induces a torque -T m r_x/M
about y_b, r_y a torque T m r_y/M about x_b").  **The printed matrix for u swaps the
two rows** (it puts the r_x term in u2); it contradicts the text and the inverse law
(rx = -tau2/|T_d|, ry = tau1/|T_d|) printed below it.  The text's reading is used.

*Rotors* (as for the quadrotor, Section 2.2): speeds Omega_t, Omega_b >= 0 are
states, ``J_rz dOmega_i/dt = tau_i - b Omega_i^2``, thrusts ``f_i = gamma Omega_i^2``,
so ``u1 = gamma (Omega_t^2 + Omega_b^2)``.  The top rotor turns clockwise seen from
above (angular velocity ``+Omega_t e3`` with z down), the bottom one the other way;
the body feels the motors' reactions, ``u4 = -tau_t + tau_b`` (as printed).  In steady
state ``tau_i = b Omega_i^2`` and ``f_i = c tau_i`` with ``c = gamma/b``.

*Full model* (Section 6.2: what the controller neglects, assumptions 1 and 4 of
Section 6.1), off by default:

- ``rotor_gyroscopic``: the rotors' angular momentum ``h_r = J_rz (Omega_t - Omega_b) e3``
  adds ``-Omega x h_r`` to the body torque;
- ``reaction_force``: the mass is moved by a servo, ``r'' = w^2 (r_cmd - r) - 2 zeta w r'``
  (states ``rx_servo, ry_servo`` and their rates), and pushes back on the body with
  ``F_r = -m (r_x'', r_y'', 0)`` (body frame) at ``p_m = (r_x, r_y, z_m)``; its moment
  about the centre of mass is ``(p_m - c) x F_r``.  F_r is internal, so the centre of
  mass's motion (the plant's x, v) is unchanged.

Controller side (Section 6.1's physical-input laws: :meth:`CoaxialHelicopter.allocate`)
-----------------------------------------------------------------------------------------
From the tracker's u_d = (|T_d|, tau_1, tau_2, tau_3):

    r_x = -(M/m) tau_2 / |T_d|,   r_y = (M/m) tau_1 / |T_d|             (self-consistent)
    Omegabar_t = sqrt( (|T_d|/gamma - tau_3/b) / 2 ),
    Omegabar_b = sqrt( (|T_d|/gamma + tau_3/b) / 2 ),
    tau_t = b Omegabar_t^2 - K5 (Omega_t - Omegabar_t),
    tau_b = b Omegabar_b^2 - K5 (Omega_b - Omegabar_b).

The printed moving-mass law is ``r_x = -tau_2/|T_d|, r_y = tau_1/|T_d|``: **it lacks the
mass ratio M/m** that the model above requires, so it realises only ``(m/M) tau``
(a factor 0.198 here) of the torque the attitude controller asks for: in effect K3 and
K4 are about five times smaller.  ``moving_mass_law: printed`` keeps it (the reading
that shipped as the thesis's Figure 6.3 scenario, see
``diagrams/thesis/fig6_3_coaxial_hil.yaml``); ``self_consistent`` (default) applies the
ratio.  The printed Omegabar_b carries a minus sign (a signed speed for the
counter-rotating rotor); with speeds as magnitudes, as here, it is dropped (with a
signed speed the feed-forward ``b Omegabar_b^2`` would have the wrong sign).

Rotor constants: the thesis gives none.  Chosen so that each rotor needs about 7 N m
of motor torque at hover (Figure 6.6 shows 6 to 8 N m): ``b = 1.75e-4 N m s^2``,
``gamma = 3.1e-4 N s^2``, so ``c = gamma/b = 1.77 N/(N m)``, hover speed 200 rad/s
and ``tau_i = M g / (2 c) = 7.01 N m`` (``tests/test_chapter6.py`` checks it).
"""


from dataclasses import dataclass, field

import numpy as np

from .geometry import STANDARD_GRAVITY, cross

BODY_MASS = 2.0306      # kg, Table 6.1
MOVING_MASS = 0.5       # kg, Table 6.1


def _clip(x, lo, hi):
    """(clipped value, 1.0 if clipped) for float and AutoDiffXd (branches on the value)."""
    v = x.value() if hasattr(x, "value") else float(x)
    if v < lo:
        return x * 0.0 + lo, 1.0
    if v > hi:
        return x * 0.0 + hi, 1.0
    return x, 0.0


@dataclass
class CoaxialHelicopter:
    """Rotors and moving mass of Chapter 6 (defaults: Table 6.1, Table 6.3's K5).

    Attributes:
        body_mass, moving_mass: kg (Table 6.1).
        rotor_inertia: J_rz about the spin axis (kg m^2; Table 6.1's Jrzz).
        thrust_coefficient: gamma (N s^2), ``f = gamma Omega^2`` (our choice, see module doc).
        drag_coefficient: b (N m s^2), rotor drag torque ``b Omega^2`` (our choice).
        K5: rotor speed-loop gain (N m s) (Table 6.3).
        moving_mass_law: ``self_consistent`` (with M/m) or ``printed`` (without).
        max_displacement: travel of the moving mass (m), commands are clipped to it.
        max_motor_torque: N m; motor torques are clipped to [0, max].
        rotor_gyroscopic, reaction_force: the full model's effects (module doc).
        servo_frequency, servo_damping: the moving-mass servo (reaction_force only).
        mass_plane_offset: z_m (m), height of the moving mass's plane below the
            centre of mass (z down; reaction_force only; our choice, not in the thesis).
    """
    body_mass: float = BODY_MASS
    moving_mass: float = MOVING_MASS
    rotor_inertia: float = 4e-5
    thrust_coefficient: float = 3.1e-4
    drag_coefficient: float = 1.75e-4
    K5: float = 0.1
    moving_mass_law: str = "self_consistent"
    max_displacement: float = 0.05
    max_motor_torque: float = 50.0
    rotor_gyroscopic: bool = False
    reaction_force: bool = False
    servo_frequency: float = 100.0
    servo_damping: float = 1.0
    mass_plane_offset: float = 0.05

    command_names = ("rx", "ry", "tau_t", "tau_b")

    @property
    def state_names(self):
        base = ("Omega_t", "Omega_b")
        return base + (("rx_servo", "ry_servo", "rx_servo_dot", "ry_servo_dot")
                       if self.reaction_force else ())

    @property
    def total_mass(self):
        """M = body + moving mass (kg)."""
        return self.body_mass + self.moving_mass

    def check(self):
        for name in ("body_mass", "moving_mass", "rotor_inertia", "thrust_coefficient",
                     "drag_coefficient", "K5", "max_displacement", "max_motor_torque",
                     "servo_frequency", "servo_damping"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"CoaxialHelicopter.{name} must be > 0, got {v!r}")
        if not np.isfinite(self.mass_plane_offset):
            raise ValueError("CoaxialHelicopter.mass_plane_offset must be finite, got "
                             f"{self.mass_plane_offset!r}")
        if self.moving_mass_law not in ("self_consistent", "printed"):
            raise ValueError("CoaxialHelicopter.moving_mass_law must be 'self_consistent' or "
                             f"'printed', got {self.moving_mass_law!r}")
        return self

    # -- steady state ------------------------------------------------------------
    def rotor_speeds(self, u1, u4):
        """Steady rotor speeds (Omega_t, Omega_b) giving thrust u1 and yaw torque u4."""
        g, b = self.thrust_coefficient, self.drag_coefficient
        return (np.sqrt(0.5 * (u1 / g - u4 / b)), np.sqrt(0.5 * (u1 / g + u4 / b)))

    def displacement_gain(self):
        """k in r = k tau / u1: M/m (self-consistent) or 1 (printed)."""
        return self.total_mass / self.moving_mass if self.moving_mass_law == "self_consistent" \
            else 1.0

    def equilibrium_state(self, u):
        u = np.asarray(u, dtype=float)
        if not u[0] > 0 or abs(u[3]) * self.thrust_coefficient >= u[0] * self.drag_coefficient:
            raise ValueError(f"CoaxialHelicopter: no rotor speeds hold u = {u.tolist()} "
                             "(needs u1 > 0 and |u4| < (b/gamma) u1)")
        wt, wb = self.rotor_speeds(u[0], u[3])
        s = [wt, wb]
        if self.reaction_force:
            k = self.total_mass / self.moving_mass
            s += [-k * u[2] / u[0], k * u[1] / u[0], 0.0, 0.0]
        return np.array(s, dtype=float)

    # -- physics -----------------------------------------------------------------
    def derivatives(self, command, state, vehicle):
        b, J = self.drag_coefficient, self.rotor_inertia
        wt, wb = state[0], state[1]
        d = [(command[2] - b * wt * wt) / J, (command[3] - b * wb * wb) / J]
        if self.reaction_force:
            a = self._servo_acceleration(command, state)
            d += [state[4], state[5], a[0], a[1]]
        return np.array(d)

    def _servo_acceleration(self, command, state):
        w, z = self.servo_frequency, self.servo_damping
        return (w * w * (command[0] - state[2]) - 2.0 * z * w * state[4],
                w * w * (command[1] - state[3]) - 2.0 * z * w * state[5])

    def wrench(self, command, state, vehicle):
        g = self.thrust_coefficient
        wt, wb = state[0], state[1]
        u1 = g * (wt * wt + wb * wb)
        if self.reaction_force:
            rx, ry = state[2], state[3]
        else:
            rx, ry = command[0], command[1]
        mu = self.moving_mass / self.total_mass
        u = np.array([u1, u1 * mu * ry, -u1 * mu * rx, command[3] - command[2]])
        z = 0.0 * u1
        torque = np.array([z, z, z])
        if self.rotor_gyroscopic or self.reaction_force:
            # Drake's DiagramBuilder.Build() probes the outputs with NaN inputs once.
            with np.errstate(invalid="ignore"):
                return u, np.array([z, z, z]), self._full_model_torque(command, state,
                                                                       vehicle, rx, ry, mu, z)
        return u, np.array([z, z, z]), torque

    def _full_model_torque(self, command, state, vehicle, rx, ry, mu, z):
        wt, wb = state[0], state[1]
        torque = np.array([z, z, z])
        if self.rotor_gyroscopic:
            h = np.array([z, z, self.rotor_inertia * (wt - wb)])
            torque = torque - cross(vehicle.Omega, h)
        if self.reaction_force:
            a = self._servo_acceleration(command, state)
            F = np.array([-self.moving_mass * a[0], -self.moving_mass * a[1], z])
            lever = np.array([(1.0 - mu) * rx, (1.0 - mu) * ry, z + self.mass_plane_offset])
            torque = torque + cross(lever, F)
        return torque

    # -- controller side (Section 6.1) ----------------------------------------------
    def allocate(self, u_d, state, vehicle):
        g, b = self.thrust_coefficient, self.drag_coefficient
        u1 = u_d[0]
        k = self.displacement_gain()
        rx, cx = _clip(-k * u_d[2] / u1, -self.max_displacement, self.max_displacement)
        ry, cy = _clip(k * u_d[1] / u1, -self.max_displacement, self.max_displacement)
        sq_t, ct = _clip(0.5 * (u1 / g - u_d[3] / b), 0.0, np.inf)
        sq_b, cb = _clip(0.5 * (u1 / g + u_d[3] / b), 0.0, np.inf)
        wt_ref, wb_ref = np.sqrt(sq_t), np.sqrt(sq_b)
        tau_t, ct2 = _clip(b * sq_t - self.K5 * (state[0] - wt_ref), 0.0, self.max_motor_torque)
        tau_b, cb2 = _clip(b * sq_b - self.K5 * (state[1] - wb_ref), 0.0, self.max_motor_torque)
        return (np.array([rx, ry, tau_t, tau_b]),
                np.array([cx, cy, max(ct, ct2), max(cb, cb2)]))

    def rotor_references(self, u_d):
        """(Omegabar_t, Omegabar_b) of Section 6.1 for u_d = (|T_d|, tau)."""
        return self.rotor_speeds(u_d[0], u_d[3])


def hover_motor_torque(model: CoaxialHelicopter, gravity=STANDARD_GRAVITY):
    """Motor torque per rotor at hover (N m): ``b Omega^2`` with the hover speeds."""
    wt, wb = model.rotor_speeds(model.total_mass * gravity, 0.0)
    return model.drag_coefficient * wt * wt, model.drag_coefficient * wb * wb
