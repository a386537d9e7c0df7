"""Aerodynamic drag on the vehicle from its velocity relative to the air.

The force is summed into the plant's ``disturbance`` input (force in the inertial
frame; the torque part is zero).  With ``v_rel = v - w`` (vehicle velocity minus
the air velocity w, both inertial, from :mod:`se3drake.blocks.environment.wind`) the law
(:class:`Drag`) is the sum of two terms:

Rotor (induced) drag -- linear in the airspeed, in the body axes::

    F_rotor = -k R D R^T v_rel,     D = diag(d_x, d_y, d_z)   (N s/m)

This is the model of Faessler, Franchi and Scaramuzza, "Differential flatness
of quadrotor dynamics subject to rotor drag for accurate tracking of high-speed
trajectories", IEEE RA-L 3(2), 2018 (their translational dynamics
``dv/dt = -g z_W + c z_B - R D R^T v``, z up), whose D is **per unit mass** (1/s); here D is a force per speed
(N s/m), so ``D_here = m D_Faessler``.  Faessler et al. take D constant.  The
blade-flapping / induced drag of a rotor is proportional to its speed omega_i
(Martin and Salaun, "The true role of accelerometer feedback in quadrotor
control", ICRA 2010; RotorPy's H-force ``-omega_i K v_local`` per rotor), and
thrust is proportional to omega_i^2, so with ``thrust_scaled: true`` the factor
is ``k = sqrt(u1 / (m g))`` (1 at hover, rotors sharing the thrust equally);
otherwise k = 1.  The scaling needs the ``control`` input (u1 first).

Quadratic (parasitic, body) drag::

    F_body = -1/2 rho C_d |v_rel| R diag(A) R^T v_rel

with one reference area A (isotropic: ``-1/2 rho C_d A |v_rel| v_rel``) or one
per body axis (``body_areas``), the lumped form of RotorPy's parasitic drag
``-|v_b| diag(c_Dx, c_Dy, c_Dz) v_b`` in the body frame (its c_D = rho C_d A / 2).

Smooth speed.  ``|v| v`` is C^1 with zero derivative at v = 0, but the
derivative of ``sqrt(v.v)`` at 0 is 0/0 (AutoDiffXd gives NaN, and ``Linearize``
at hover in still air evaluates exactly there).  The speed is replaced by::

    s_eps(v) = |v|^2 / (sqrt(|v|^2 + eps^2) + eps)   ( = sqrt(|v|^2 + eps^2) - eps )

(``eps = smoothing``, m/s; the first form has no cancellation), which is smooth,
0 with zero gradient at v = 0 (so the quadratic term adds no damping at hover,
unlike ``sqrt(|v|^2 + eps^2)``), and ``0 <= |v| - s_eps(v) < eps``: the relative
error of the quadratic force is below ``eps / |v|`` (1e-3 at 1 m/s and 1e-4 at
10 m/s for the default 1e-3 m/s).

Signals of :class:`AerodynamicDrag`:

======================  ====  =================================================
``translational_state``    6  (x, v) of the plant (or ``state``, native, when
``rotational_state``      12  the block is built with a ``representation``)
``wind_velocity``          3  air velocity w, inertial (still air if unconnected)
``control``                4  u = (u1, tau) (only with ``thrust_scaled``)
``disturbance`` (out)      6  (F_rotor + F_body, 0, 0, 0)
======================  ====  =================================================
"""

import copy
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import pydrake.symbolic as sym
from pydrake.systems.framework import LeafSystem_

from se3drake.blocks.vehicle.vehicle_plant import (
    ATTITUDE_SIZE,
    attitude_on_manifold,
    attitude_to_rotation,
)
from se3drake.core._system import symbolic_quiet, template_system
from se3drake.core.geometry import STANDARD_GRAVITY
from se3drake.core.parameters import (as_floats, law_parameters, own, set_attributes,
                                      with_law_parameters)


def _number(name, value, minimum=0.0, strict=False):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"Drag.{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or (v <= minimum if strict else v < minimum):
        raise ValueError(f"Drag.{name} must be a finite number {'>' if strict else '>='} "
                         f"{minimum:g}, got {value!r}")
    return v


def _nonnegative3(name, value):
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"Drag.{name} must be 3 finite numbers >= 0, got {value!r}") from None
    if a.size != 3 or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"Drag.{name} must be 3 finite numbers >= 0, got {value!r}")
    return a


def smooth_speed(v, eps):
    """``s_eps(v) = |v|^2 / (sqrt(|v|^2 + eps^2) + eps)`` (any scalar type; module doc)."""
    q = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    return q / (np.sqrt(q + eps * eps) + eps)


def _thrust_factor_rate(u1, du1, k, mg):
    """dk/dt = du1 / (2 m g k) of ``k = sqrt(max(u1, 0) / (m g))`` (0 where u1 <= 0),
    the division evaluated only where it is defined."""
    if isinstance(u1, sym.Expression) or isinstance(du1, sym.Expression):
        return sym.if_then_else(u1 > 0.0, du1 / (2.0 * mg * k), 0.0 * du1)
    return du1 / (2.0 * mg * k) if u1 > 0.0 else 0.0 * du1


def _positive_part(x):
    if isinstance(x, sym.Expression):
        return sym.max(x, 0.0)
    return max(x, 0.0 * x)


@dataclass
class Drag:
    """Rotor drag plus quadratic body drag (module doc).

    Attributes:
        rotor_drag: (d_x, d_y, d_z) (N s/m), the body-axis rotor-drag coefficients D
            (Faessler et al.'s mass-normalised D times the mass).
        thrust_scaled: scale the rotor drag by ``sqrt(u1 / (m g))`` (rotor speed).
        rho: air density (kg/m^3).
        cd: drag coefficient C_d.
        area: reference area A (m^2), the same for every direction.
        body_areas: optional (A_x, A_y, A_z) (m^2) per body axis, replacing ``area``.
        smoothing: eps (m/s) of the smooth speed s_eps.

    The defaults have no drag (all coefficients zero).
    """
    rotor_drag: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    thrust_scaled: bool = False
    rho: float = 1.225
    cd: float = 1.0
    area: float = 0.0
    body_areas: Optional[list[float]] = None
    smoothing: float = 1e-3

    #: the rotor-drag coefficients are run-time parameters of the compiled loop
    #: (:mod:`se3drake.core.parameters`); the quadratic drag's numbers, which the law
    #: branches on (isotropic, zero), are structure.
    RUNTIME_FIELDS = ("rotor_drag",)

    def runtime_parameters(self):
        """(d_x, d_y, d_z) (floats)."""
        return {"rotor_drag": _nonnegative3("rotor_drag", self.rotor_drag)}

    def with_runtime_parameters(self, values):
        """A copy whose rotor force uses these coefficients (symbolic in the trace);
        which terms the law has is decided on the float values, as before."""
        law = copy.copy(self)
        law._traced_rotor = np.asarray(values["rotor_drag"], dtype=object).reshape(3)
        return law

    def check(self):
        _nonnegative3("rotor_drag", self.rotor_drag)
        if not isinstance(self.thrust_scaled, (bool, np.bool_)):
            raise ValueError(f"Drag.thrust_scaled must be true or false, got "
                             f"{self.thrust_scaled!r}")
        _number("rho", self.rho)
        _number("cd", self.cd)
        _number("area", self.area)
        if self.body_areas is not None:
            _nonnegative3("body_areas", self.body_areas)
        _number("smoothing", self.smoothing, strict=True)
        return self

    # -- coefficients -------------------------------------------------------
    def rotor_matrix(self):
        """D = diag(d_x, d_y, d_z) (N s/m), body axes."""
        return np.diag(np.asarray(self.rotor_drag, dtype=float).reshape(3))

    def quadratic_areas(self):
        """Per-body-axis areas (3,) (m^2)."""
        if self.body_areas is not None:
            return np.asarray(self.body_areas, dtype=float).reshape(3)
        return np.full(3, float(self.area))

    def isotropic(self):
        a = self.quadratic_areas()
        return bool(a[0] == a[1] == a[2])

    def uses_control(self):
        """True when the law reads u1 (thrust-scaled rotor drag)."""
        return bool(self.thrust_scaled) and bool(np.any(self.rotor_matrix() > 0))

    # -- the law (any scalar type) --------------------------------------------
    def thrust_factor(self, u1, mass, gravity):
        """k = sqrt(max(u1, 0) / (m g)) (thrust-scaled), else 1.  (At u1 = 0 its
        derivative is infinite: linearise away from zero thrust.)"""
        if not self.thrust_scaled:
            return 1.0
        if u1 is None:
            raise ValueError("Drag.thrust_scaled: the rotor drag needs the thrust u1")
        return np.sqrt(_positive_part(u1) * (1.0 / (mass * gravity)))

    def rotor_force(self, v_rel, R, k=1.0):
        """-k R D R^T v_rel (N), inertial frame."""
        d = self.__dict__.get("_traced_rotor")
        if d is None:
            d = np.asarray(self.rotor_drag, dtype=float).reshape(3)
        vb = R.T @ v_rel
        return -k * (R @ (d * vb))

    def body_force(self, v_rel, R):
        """-1/2 rho C_d s_eps(v_rel) R diag(A) R^T v_rel (N), inertial frame."""
        a = self.quadratic_areas()
        c = 0.5 * float(self.rho) * float(self.cd)
        s = smooth_speed(v_rel, float(self.smoothing))
        if self.isotropic():
            return -(c * a[0]) * s * v_rel
        return -c * s * (R @ (a * (R.T @ v_rel)))

    def force(self, v, wind, R, u1=None, mass=1.0, gravity=STANDARD_GRAVITY):
        """Total drag force (N), inertial frame, at vehicle velocity v in air moving
        at ``wind`` with attitude R (and thrust u1 when thrust-scaled)."""
        v_rel = np.asarray(v) - np.asarray(wind)
        k = self.thrust_factor(u1, mass, gravity) if self.uses_control() else 1.0
        F = 0.0 * v_rel
        if np.any(self.rotor_matrix() > 0):
            F = F + self.rotor_force(v_rel, R, k)
        if self._has_body_drag():
            F = F + self.body_force(v_rel, R)
        return F

    def _has_body_drag(self):
        return bool(np.any(self.quadratic_areas() > 0) and self.rho > 0 and self.cd > 0)

    def force_rate(self, v_rel, a_rel, R, Omega, u1=None, du1=None, mass=1.0,
                   gravity=STANDARD_GRAVITY):
        """dF/dt (N/s) of :meth:`force` along a motion: the airspeed ``v_rel`` changing at
        ``a_rel`` (the acceleration minus the wind's rate), the attitude at
        ``dR/dt = R S(Omega)`` (Omega in the body frame) and, thrust-scaled, the thrust
        at ``du1``.  Exact, any scalar type (the translational jet's drag model,
        :func:`se3drake.blocks.control.systems.translational_jet`)::

            F_rotor' = -k' R D vb - k R (Omega x D vb) - k R D vb',  vb = R^T v_rel,
                       vb' = R^T a_rel - Omega x vb,  k' = du1 / (2 m g k)
            F_body'  = -c (s' R A vb + s R (Omega x A vb) + s R A vb'),
                       s' = v_rel . a_rel / sqrt(|v_rel|^2 + eps^2)

        (``c = rho C_d / 2``, A the per-axis areas; the isotropic form is
        ``-c A (s' v_rel + s a_rel)``)."""
        v_rel, a_rel = np.asarray(v_rel), np.asarray(a_rel)
        vb = R.T @ v_rel
        dvb = R.T @ a_rel - np.cross(Omega, vb)
        dF = 0.0 * v_rel
        if np.any(self.rotor_matrix() > 0):
            d = self.__dict__.get("_traced_rotor")
            if d is None:
                d = np.asarray(self.rotor_drag, dtype=float).reshape(3)
            k, dk = 1.0, 0.0
            if self.uses_control():
                k = self.thrust_factor(u1, mass, gravity)
                dk = _thrust_factor_rate(u1, du1, k, mass * gravity)
            Dvb = d * vb
            dF = dF - R @ (dk * Dvb + k * np.cross(Omega, Dvb) + k * (d * dvb))
        if self._has_body_drag():
            a = self.quadratic_areas()
            c = 0.5 * float(self.rho) * float(self.cd)
            eps = float(self.smoothing)
            q = v_rel[0] * v_rel[0] + v_rel[1] * v_rel[1] + v_rel[2] * v_rel[2]
            s = smooth_speed(v_rel, eps)
            ds = (v_rel[0] * a_rel[0] + v_rel[1] * a_rel[1] + v_rel[2] * a_rel[2]) \
                / np.sqrt(q + eps * eps)
            if self.isotropic():
                dF = dF - (c * a[0]) * (ds * v_rel + s * a_rel)
            else:
                Avb = a * vb
                dF = dF - c * (R @ (ds * Avb + s * np.cross(Omega, Avb) + s * (a * dvb)))
        return dF


def _drag_spec(drag, mass, gravity):
    """(drag law checked, m, g) of an AerodynamicDrag, checked (its constructor and
    :func:`drag_parameters`)."""
    drag = (Drag() if drag is None else drag).check()
    if not (np.isfinite(mass) and mass > 0):
        raise ValueError(f"AerodynamicDrag: mass must be > 0, got {mass!r}")
    if not (np.isfinite(gravity) and gravity > 0):
        raise ValueError(f"AerodynamicDrag: gravity must be > 0, got {gravity!r}")
    return drag, float(mass), float(gravity)


def _drag_values(drag, mass, gravity):
    return {**as_floats({"mass": mass, "gravity": gravity}), **law_parameters("drag", drag)}


def drag_parameters(drag=None, mass=2.0, gravity=STANDARD_GRAVITY):
    """The run-time parameters of an :class:`AerodynamicDrag` built with these arguments,
    without building it: what its ``runtime_parameters()`` returns."""
    return _drag_values(*_drag_spec(drag, mass, gravity))


@template_system("AerodynamicDrag_")
def AerodynamicDrag_(T):

    class Impl(LeafSystem_[T]):
        """Drag wrench (F, 0) for the plant's ``disturbance`` input (module doc).

        Args:
            drag: a :class:`Drag` law.
            mass, gravity: m and g of the thrust scaling (``sqrt(u1/(m g))``).
            representation: None for the inputs ``translational_state`` and
                ``rotational_state``; a plant representation (``rotation_matrix``,
                ``quaternion``, ``euler``) for one ``state`` input (native).

        .. pydrake_system::

            name: AerodynamicDrag
            input_ports:
            - translational_state
            - rotational_state
            - wind_velocity
            - control (thrust_scaled only)
            output_ports:
            - disturbance
        """

        def _construct(self, drag=None, mass=2.0, gravity=STANDARD_GRAVITY,
                       representation=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.drag, self.mass, self.gravity = _drag_spec(drag, mass, gravity)
            if representation is not None and representation not in ATTITUDE_SIZE:
                raise ValueError(f"AerodynamicDrag: representation must be None or one of "
                                 f"{tuple(ATTITUDE_SIZE)}, got {representation!r}")
            self.representation = representation
            if representation is None:
                self.translational_port = self.DeclareVectorInputPort("translational_state", 6)
                self.rotational_port = self.DeclareVectorInputPort("rotational_state", 12)
                self.state_port = None
            else:
                na = ATTITUDE_SIZE[representation]
                self.state_port = self.DeclareVectorInputPort("state", 9 + na)
                self._att = slice(6, 6 + na)
            self.wind_port = self.DeclareVectorInputPort("wind_velocity", 3)
            self.control_port = (self.DeclareVectorInputPort("control", 4)
                                 if self.drag.uses_control() else None)
            self.DeclareVectorOutputPort("disturbance", 6, self._calc,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.drag, other.mass, other.gravity, other.representation,
                            converter=converter)

        def runtime_parameters(self):
            """m, g of the thrust scaling and the rotor drag (``drag.rotor_drag``) now:
            run-time parameters of the compiled loop (:mod:`se3drake.core.parameters`)."""
            return _drag_values(self.drag, self.mass, self.gravity)

        def use_runtime_parameters(self, values):
            """Compute the drag with these values (the symbolic clone of the trace)."""
            set_attributes(self, own(values))
            self.drag = with_law_parameters("drag", self.drag, values)

        def _velocity_attitude(self, context):
            if self.state_port is None:
                v = self.translational_port.Eval(context)[3:6]
                R = self.rotational_port.Eval(context)[0:9].reshape(3, 3)
                return v, R
            s = self.state_port.Eval(context)
            R = attitude_to_rotation(attitude_on_manifold(s[self._att], self.representation),
                                     self.representation)
            return s[3:6], R

        @symbolic_quiet(T)
        def _calc(self, context, output):
            v, R = self._velocity_attitude(context)
            w = (self.wind_port.Eval(context) if self.wind_port.HasValue(context)
                 else np.zeros(3))
            u1 = self.control_port.Eval(context)[0] if self.control_port is not None else None
            F = self.drag.force(v, w, R, u1, self.mass, self.gravity)
            output.SetFromVector(np.concatenate([F, 0.0 * F]))

    return Impl


AerodynamicDrag = AerodynamicDrag_[None]


def add_drag(builder, drag, plant, wind_port=None, control_port=None, name="drag"):
    """Add an :class:`AerodynamicDrag` fed from ``plant``; return its ``disturbance`` port.

    ``wind_port``: the air velocity (3, inertial; :func:`se3drake.blocks.environment.wind.add_wind`), or
    None for still air.  ``control_port``: u (4), required when the rotor drag is
    thrust-scaled (the plant's control input: the tracker's or actuator's output).
    The output is **not** connected: sum it with the other wrenches into the plant's
    ``disturbance`` input (:func:`se3drake.blocks.vehicle.actuator.add_wrench_sum`).
    """
    drag = drag.check()
    block = builder.AddSystem(AerodynamicDrag(drag, plant.mass, plant.gravity))
    block.set_name(name)
    builder.Connect(plant.GetOutputPort("translational_state"),
                    block.GetInputPort("translational_state"))
    builder.Connect(plant.GetOutputPort("rotational_state"),
                    block.GetInputPort("rotational_state"))
    if wind_port is not None:
        builder.Connect(wind_port, block.GetInputPort("wind_velocity"))
    if drag.uses_control():
        if control_port is None:
            raise ValueError("add_drag: thrust_scaled rotor drag needs the control port (u1)")
        builder.Connect(control_port, block.GetInputPort("control"))
    return block.GetOutputPort("disturbance")
