"""The coaxial helicopter of Chapter 6: two counter-rotating rotors and a two-axis
moving mass (an actuator model, see :mod:`se3drake.blocks.vehicle.actuator`).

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

*Quasi-steady rotors* (``rotor_model: quasi_steady``; default ``full``).  The speed
loop closed by :meth:`~CoaxialHelicopter.allocate` linearises to
``J_rz d(dOmega)/dt = -(K5 + 2 b Omega) dOmega``: a pole at ``-(0.1 + 0.07)/4e-5 =
-4250 1/s`` at hover, which makes the Chapter 6 loop stiff.  The quasi-steady option
replaces each rotor's speed by the stable steady state of its law for the applied
motor torque, ``tau_i = b Omega_i^2``:

    Omega_i = sqrt(max(tau_i, 0) / b)

(speeds are magnitudes, ``Omega_i >= 0``; a motor torque <= 0 has no steady state with
a turning rotor and gives ``Omega_i = 0``, as the allocation's clip of tau_i to
``[0, max_motor_torque]`` does).  Thrust, yaw reaction and gyroscopic momentum are then
the full model's formulas at those speeds (so at a rotor equilibrium the two models
give the same wrench).  On the controller side the speed loop
``tau_i = b Omegabar_i^2 - K5 (Omega_i - Omegabar_i)`` with ``Omega_i = sqrt(tau_i/b)`` is
an algebraic equation in tau_i whose unique solution (the right side decreases in
tau_i, the left increases) is ``tau_i = clip(b Omegabar_i^2, 0, max_motor_torque)``:
the K5 term vanishes there, and the allocation applies that solution directly.  That
is what breaks the algebraic loop actuator_state -> allocation -> command ->
actuator_state that Drake would refuse: the allocation does not read the rotor speeds.

How the speeds stay visible.  ``state_names`` keeps ``Omega_t, Omega_b`` (then the
servo states), so the ``actuator_state`` port, the ``trajectory.csv`` columns
``Omega_t, Omega_b``, the summary's ``final_actuator_state``, the actuator-state plot,
``equilibrium_state`` and ``initial.actuator_state`` keep their layout; the model lists
them in ``algebraic_state_names`` (the protocol's optional member, see
:mod:`se3drake.blocks.vehicle.actuator`): the Actuator then integrates only the other entries (the
servo's, with ``reaction_force``; none otherwise) and reports the speeds as derived
signals computed by :meth:`~CoaxialHelicopter.complete_state` from the command.
This was chosen over dropping the speeds from ``state_names`` (the CSV columns and
every consumer of ``state_names`` would change) and over a second output port (two
layouts of "the actuator state" for the allocation, the loggers and the plots).
Values given for ``Omega_t, Omega_b`` in ``initial.actuator_state`` are ignored with
quasi-steady rotors (the speeds follow the command from t = 0).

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

from dataclasses import dataclass

import numpy as np
from pydrake.symbolic import Expression

from se3drake.core.geometry import STANDARD_GRAVITY, cross
from se3drake.core.scalar import clip_scalar, flag_or


BODY_MASS = 2.0306      # kg, Table 6.1


MOVING_MASS = 0.5       # kg, Table 6.1


#: values of ``CoaxialHelicopter.rotor_model``.
ROTOR_MODELS = ("full", "quasi_steady")


def _clip(x, lo, hi):
    """(clipped value, 1.0 if clipped) for float and AutoDiffXd (branches on the value);
    a symbolic Expression gets min/max and an if-then-else flag (so the allocation
    converts to Expression and compiles: :func:`~se3drake.core.scalar.clip_scalar`)."""
    if isinstance(x, Expression):
        return clip_scalar(x, lo, hi)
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
        rotor_model: ``full`` (rotor speeds are states, ``J_rz dOmega/dt = tau - b
            Omega^2``) or ``quasi_steady`` (``Omega = sqrt(max(tau, 0)/b)``, reported as
            derived signals under the same names; module doc).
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
    rotor_model: str = "full"

    command_names = ("rx", "ry", "tau_t", "tau_b")

    @property
    def state_names(self):
        base = ("Omega_t", "Omega_b")
        return base + (("rx_servo", "ry_servo", "rx_servo_dot", "ry_servo_dot")
                       if self.reaction_force else ())

    @property
    def algebraic_state_names(self):
        """Entries of ``state_names`` not integrated: the rotor speeds when quasi-steady."""
        return ("Omega_t", "Omega_b") if self.rotor_model == "quasi_steady" else ()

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
        if self.rotor_model not in ROTOR_MODELS:
            raise ValueError("CoaxialHelicopter.rotor_model must be one of "
                             f"{', '.join(repr(m) for m in ROTOR_MODELS)}, got "
                             f"{self.rotor_model!r}")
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

    # -- quasi-steady rotors --------------------------------------------------------
    def quasi_steady_speeds(self, command):
        """(Omega_t, Omega_b) = sqrt(max(tau, 0) / b) for the motor torques of ``command``:
        the stable zero of ``tau - b Omega^2`` (any scalar type; the flag of
        :func:`~se3drake.core.scalar.clip_scalar` zeroes a torque <= 0 without the NaN
        derivative of sqrt at 0)."""
        b = self.drag_coefficient
        out = []
        # (Drake's DiagramBuilder.Build() probes the outputs with NaN inputs once.)
        with np.errstate(invalid="ignore"):
            for tau in (command[2], command[3]):
                _, below = clip_scalar(tau, 0.0, np.inf)
                out.append((1.0 - below) * np.sqrt(np.abs(tau) / b))
        return tuple(out)

    def complete_state(self, command, integrated_state, vehicle):
        """The state in ``state_names`` order from the integrated entries (the servo's,
        or none) and the quasi-steady rotor speeds of ``command`` (protocol member of
        models with ``algebraic_state_names``)."""
        wt, wb = self.quasi_steady_speeds(command)
        return np.array([wt, wb] + list(integrated_state))

    def _rotor_state(self, command, state):
        """(Omega_t, Omega_b) the physics sees: states, or quasi-steady from the command."""
        if self.rotor_model == "quasi_steady":
            return self.quasi_steady_speeds(command)
        return state[0], state[1]

    # -- physics -----------------------------------------------------------------
    def derivatives(self, command, state, vehicle):
        """d/dt of the integrated states: (Omega_t, Omega_b) with full rotors, then the
        servo's with ``reaction_force``; quasi-steady rotors contribute none."""
        b, J = self.drag_coefficient, self.rotor_inertia
        d = []
        if self.rotor_model == "full":
            wt, wb = state[0], state[1]
            d += [(command[2] - b * wt * wt) / J, (command[3] - b * wb * wb) / J]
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
        wt, wb = self._rotor_state(command, state)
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
        wt, wb = self._rotor_state(command, state)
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
        """Section 6.1's laws (module doc); with quasi-steady rotors ``state`` is not
        read (the speed loop's algebraic solution ``tau_i = b Omegabar_i^2`` is applied)."""
        g, b = self.thrust_coefficient, self.drag_coefficient
        u1 = u_d[0]
        k = self.displacement_gain()
        rx, cx = _clip(-k * u_d[2] / u1, -self.max_displacement, self.max_displacement)
        ry, cy = _clip(k * u_d[1] / u1, -self.max_displacement, self.max_displacement)
        sq_t, ct = _clip(0.5 * (u1 / g - u_d[3] / b), 0.0, np.inf)
        sq_b, cb = _clip(0.5 * (u1 / g + u_d[3] / b), 0.0, np.inf)
        wt_ref, wb_ref = np.sqrt(sq_t), np.sqrt(sq_b)
        if self.rotor_model == "full":
            fb_t, fb_b = self.K5 * (state[0] - wt_ref), self.K5 * (state[1] - wb_ref)
        else:   # quasi-steady: the speed loop's algebraic solution, Omega = Omegabar
            fb_t = fb_b = 0.0
        tau_t, ct2 = _clip(b * sq_t - fb_t, 0.0, self.max_motor_torque)
        tau_b, cb2 = _clip(b * sq_b - fb_b, 0.0, self.max_motor_torque)
        return (np.array([rx, ry, tau_t, tau_b]),
                np.array([cx, cy, flag_or(ct, ct2), flag_or(cb, cb2)]))

    def rotor_references(self, u_d):
        """(Omegabar_t, Omegabar_b) of Section 6.1 for u_d = (|T_d|, tau)."""
        return self.rotor_speeds(u_d[0], u_d[3])


def hover_motor_torque(model: CoaxialHelicopter, gravity=STANDARD_GRAVITY):
    """Motor torque per rotor at hover (N m): ``b Omega^2`` with the hover speeds."""
    wt, wb = model.rotor_speeds(model.total_mass * gravity, 0.0)
    return model.drag_coefficient * wt * wt, model.drag_coefficient * wb * wb
