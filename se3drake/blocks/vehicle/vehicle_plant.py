"""The thrust-propelled rigid body (2.9)-(2.10) as a Drake LeafSystem.

    dx/dt = v,   m dv/dt = m g e3 - u1 R e3 + f_dist                      (2.9)
    dR/dt = R S(Omega)  |  dQ/dt = Q * (0, Omega)/2  |  dPhi/dt = Y(Phi)^-1 Omega
    J dOmega/dt + Omega x J Omega = tau + tau_dist,   tau = (u2, u3, u4)    (2.10)

The attitude is carried as a rotation matrix (9 numbers, row-major), a unit
quaternion (scalar first) or ZYX Euler angles, chosen at construction.

Staying on the manifold
-----------------------
An integrator moves the 9 (or 4) numbers off SO(3) (or S^3) by its truncation
error.  Two things keep them on it:

1. **Projection** (Hairer, Lubich and Wanner, *Geometric Numerical
   Integration*, IV.4): after every integrator step a per-step unrestricted
   update replaces R by the nearest rotation (polar decomposition) and Q by
   ``Q/|Q|``.  The drift seen at any logged time is then round-off.
2. **A stabilising term** that vanishes on the manifold and makes it attractive
   in between projections, and for integrators run without a Simulator::

       dR/dt = R S(Omega) - (k/2) R (R^T R - I),   dQ/dt = Q * (0, Omega)/2 - (k/2)(|Q|^2 - 1) Q

   so ``N = R^T R - I`` obeys ``dN/dt = [N, S(Omega)] - k N + O(N^2)`` and
   ``d(|Q|^2 - 1)/dt = -k |Q|^2 (|Q|^2 - 1)``.  On the manifold the dynamics are
   exactly (2.10).  In a linearisation these terms are the eigenvalues ``-k``
   normal to the manifold, which the stability report lists apart.

3. **Reported attitude**: the output ports (and :meth:`rotation_from_state`) apply
   one Newton step of the projection (:func:`attitude_on_manifold`), which squares
   the one-step error left since the last projection.

Measured (``tests/test_vehicle_plant.py``): over a 1000 s torque-free tumble at
Drake's default accuracy the reported attitude stays within 1e-9 of SO(3) / S^3;
the raw state carries at most one integrator step's error (about 1e-5 for R
here), which does not accumulate.  Without projection and stabilisation the
drift grows without bound.

.. pydrake_system::

    name: VehiclePlant
    input_ports:
    - control
    - disturbance (optional)
    output_ports:
    - state
    - translational_state
    - rotational_state
    - rotation_matrix
    - quaternion_state (quaternion representation only)
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.framework import BasicVector_, LeafSystem_

from se3drake.core._system import (template_system, Guard, SingularConfigurationError, describe_state, first_failed,
                                   symbolic_quiet)
from se3drake.core.geometry import (
    E3,
    STANDARD_GRAVITY,
    check_rotation,
    check_unit_quaternion,
    cross,
    euler_rate_matrix_inverse,
    euler_to_rotation,
    hat,
    project_to_so3,
    quat_multiply,
    quat_to_rotation,
    rotation_to_euler,
    rotation_to_quaternion,
)
from se3drake.core.parameters import as_floats, float_values, set_attributes


REPRESENTATIONS = ("rotation_matrix", "quaternion", "euler")


ATTITUDE_SIZE = {"rotation_matrix": 9, "quaternion": 4, "euler": 3}


_I3 = np.eye(3)


#: |cos(theta)| below this stops an Euler-angle run (Y(Phi) singular, eq. 2.8).
EULER_MIN_COS = 1e-3


def check_inertia(J, name="J"):
    """Return J as a 3x3 float array that is symmetric, positive definite and physically
    possible (each principal moment at most the sum of the other two: the triangle
    inequality of a rigid body), or raise ValueError.  The one check of an inertia, for
    the blocks' constructors and the scenario files alike."""
    try:
        J = np.asarray(J, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} is not numeric: {J!r}") from e
    if J.size == 3:
        J = np.diag(J.reshape(3))
    if J.shape != (3, 3) or not np.all(np.isfinite(J)):
        raise ValueError(f"{name} must be a 3x3 matrix (or its diagonal), got shape {J.shape}")
    if np.max(np.abs(J - J.T)) > 1e-9 * max(1.0, np.max(np.abs(J))):
        raise ValueError(f"{name} must be symmetric, got {J.tolist()}")
    ev = np.linalg.eigvalsh(J)
    if np.min(ev) <= 0:
        raise ValueError(f"{name} must be positive definite, eigenvalues {ev.tolist()}")
    tol = 1e-9 * float(ev.sum())
    for i in range(3):
        others = ev.sum() - ev[i]
        if ev[i] > others + tol:
            raise ValueError(
                f"{name}: principal moment {ev[i]:.6g} exceeds the sum of the other two "
                f"({others:.6g}); no rigid body has that inertia (triangle inequality "
                f"J_i <= J_j + J_k), principal moments {np.round(ev, 9).tolist()}")
    return J


def attitude_to_rotation(attitude, representation):
    """R from the native attitude coordinates (any scalar type)."""
    if representation == "rotation_matrix":
        return np.asarray(attitude).reshape(3, 3)
    if representation == "quaternion":
        return quat_to_rotation(attitude)
    return euler_to_rotation(attitude)


def project_attitude(attitude, representation):
    """The native attitude put back on its manifold (floats): the nearest rotation
    (polar decomposition) for R, ``Q/|Q|`` for Q; Euler angles are returned as they are."""
    if representation == "rotation_matrix":
        return project_to_so3(np.asarray(attitude).reshape(3, 3)).reshape(9)
    if representation == "quaternion":
        return attitude / np.linalg.norm(attitude)
    return attitude


def attitude_on_manifold(attitude, representation):
    """One Newton step of the projection onto the manifold (any scalar type).

    ``R (3 I - R^T R) / 2`` for a rotation matrix and ``Q (3 - |Q|^2) / 2`` for a
    quaternion: the error ``|R^T R - I|`` (or ``||Q| - 1|``) becomes its square, so the
    attitude the plant reports is on SO(3) (S^3) to round-off even between the
    per-step projections.  At a point of the manifold its derivative is the
    projection on the tangent space, so a linearisation of anything downstream
    sees no motion normal to the manifold.  Euler angles are returned unchanged.
    """
    if representation == "rotation_matrix":
        M = np.asarray(attitude).reshape(3, 3)
        return (M @ (3.0 * np.eye(3) - M.T @ M) * 0.5).reshape(9)
    if representation == "quaternion":
        return attitude * (0.5 * (3.0 - attitude @ attitude))
    return attitude


def native_attitude(attitude, representation, name="attitude"):
    """Native coordinates from a user's attitude: a 3x3 R (any representation), a
    quaternion (4, quaternion plant) or Euler angles (3, Euler plant).  Checked."""
    a = np.asarray(attitude, dtype=float)
    if a.size == 9:
        R = check_rotation(a, name)
        if representation == "rotation_matrix":
            return R.reshape(9)
        if representation == "quaternion":
            return rotation_to_quaternion(R)
        return rotation_to_euler(R)
    if a.size == 4 and representation == "quaternion":
        return check_unit_quaternion(a, name)
    if a.size == 3 and representation == "euler":
        if abs(np.cos(a.reshape(3)[1])) < EULER_MIN_COS:
            raise ValueError(f"{name}: pitch theta = {a.reshape(3)[1]} is singular for ZYX "
                             "Euler angles (cos theta = 0)")
        return a.reshape(3)
    raise ValueError(f"{name} must be a 3x3 rotation matrix"
                     + (", or a unit quaternion" if representation == "quaternion" else "")
                     + (", or ZYX Euler angles" if representation == "euler" else "")
                     + f" for the {representation} plant; got shape {a.shape}")


def vehicle_derivatives(x, v, attitude, Omega, u, f_dist, tau_dist, mass, gravity, J, J_inv,
                        representation, k_manifold):
    """Right-hand side of (2.9)-(2.10) in native coordinates, with manifold stabilisation.

    Returns (dx, dv, dattitude, dOmega).
    """
    R = attitude_to_rotation(attitude, representation)
    dv = gravity * E3 - (u[0] / mass) * R[:, 2] + f_dist / mass
    if representation == "rotation_matrix":
        dA = R @ hat(Omega) - (0.5 * k_manifold) * (R @ (R.T @ R - _I3))
        dA = dA.reshape(9)
    elif representation == "quaternion":
        n2 = attitude @ attitude
        W = np.array([0.0 * Omega[0], Omega[0], Omega[1], Omega[2]])   # (0, Omega)
        dA = 0.5 * quat_multiply(attitude, W) - (0.5 * k_manifold) * (n2 - 1.0) * attitude
    else:
        dA = euler_rate_matrix_inverse(attitude) @ Omega
    dW = J_inv @ (u[1:4] + tau_dist - cross(Omega, J @ Omega))
    return v, dv, dA, dW


#: the default inertia J of :class:`VehiclePlant` (kg m^2).
DEFAULT_INERTIA = np.diag([1.2416] * 3)


def plant_parameters(mass=2.0, inertia=None, gravity=STANDARD_GRAVITY):
    """The run-time parameters of a :class:`VehiclePlant` built with these arguments,
    without building it: ``{"mass", "gravity", "inertia", "inertia_inv"}`` as its
    ``runtime_parameters()`` returns them (the block takes its values from here, so the
    two cannot differ; J checked, J^-1 computed once in float).  ``mass`` and
    ``gravity`` are not checked here (the block checks them first)."""
    J = check_inertia(DEFAULT_INERTIA if inertia is None else inertia,
                      "VehiclePlant inertia J")
    return as_floats({"mass": float(mass), "gravity": float(gravity), "inertia": J,
                      "inertia_inv": np.linalg.inv(J)})


#: the names of :func:`plant_parameters` (the numbers of (2.9)-(2.10) a run may change).
PLANT_PARAMETERS = ("mass", "gravity", "inertia", "inertia_inv")


@template_system("VehiclePlant_")
def VehiclePlant_(T):

    class Impl(LeafSystem_[T]):
        """Thrust-propelled rigid body (2.9)-(2.10).

        Args:
            mass: m (kg).
            inertia: J (3x3 symmetric positive definite, or its diagonal), body frame.
            gravity: g (m/s^2).
            representation: ``rotation_matrix``, ``quaternion`` or ``euler``.
            k_manifold: rate (1/s) of the manifold stabilisation (see module doc).
            project: project the attitude back on its manifold after each step
                (float systems run by a Simulator; see module doc).

        Ports: ``control`` u = (u1, tau1, tau2, tau3); ``disturbance`` (force in I, torque
        in B; zero when unconnected).  ``state`` is (x, v, attitude, Omega) in native
        coordinates; ``translational_state`` (x, v); ``rotational_state``
        (R row-major, Omega); ``rotation_matrix`` R row-major; ``quaternion_state``
        (Q, Omega) for the quaternion plant.
        """

        def _construct(self, mass=2.0, inertia=None, gravity=STANDARD_GRAVITY,
                       representation="rotation_matrix", k_manifold=10.0, project=True,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            if representation not in REPRESENTATIONS:
                raise ValueError(f"VehiclePlant: representation must be one of "
                                 f"{REPRESENTATIONS}, got {representation!r}")
            if not (np.isfinite(mass) and mass > 0):
                raise ValueError(f"VehiclePlant: mass must be > 0, got {mass!r}")
            if not (np.isfinite(gravity) and gravity >= 0):
                raise ValueError(f"VehiclePlant: gravity must be >= 0, got {gravity!r}")
            if not k_manifold >= 0:
                raise ValueError(f"VehiclePlant: k_manifold must be >= 0, got {k_manifold!r}")
            # the run-time parameters from the one function a loop's parameters are
            # computed with without building the block (plant_parameters)
            set_attributes(self, plant_parameters(mass, inertia, gravity))
            self.representation = representation
            self.k_manifold = float(k_manifold)
            self.project = bool(project)
            na = ATTITUDE_SIZE[representation]
            self.num_states = 9 + na
            self._att = slice(6, 6 + na)
            self._om = slice(6 + na, 9 + na)
            default = np.zeros(self.num_states)
            default[self._att] = native_attitude(np.eye(3), representation)
            xc_index = self.DeclareContinuousState(BasicVector_[T](default))
            self.control_port = self.DeclareVectorInputPort("control", 4)
            self.disturbance_port = self.DeclareVectorInputPort("disturbance", 6)
            xc = {self.xc_ticket()}
            self.DeclareStateOutputPort("state", xc_index)
            self.DeclareVectorOutputPort("translational_state", 6, self._calc_translational,
                                         prerequisites_of_calc=xc)
            self.DeclareVectorOutputPort("rotational_state", 12, self._calc_rotational,
                                         prerequisites_of_calc=xc)
            self.DeclareVectorOutputPort("rotation_matrix", 9, self._calc_rotation,
                                         prerequisites_of_calc=xc)
            if representation == "quaternion":
                self.DeclareVectorOutputPort("quaternion_state", 7, self._calc_quaternion,
                                             prerequisites_of_calc=xc)
            self._checks = T in (float, AutoDiffXd)
            if T == float and representation != "euler" and project:
                self.DeclarePerStepUnrestrictedUpdateEvent(self._project)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.mass, other.inertia, other.gravity,
                            other.representation, other.k_manifold, other.project,
                            converter=converter)

        #: the numbers of (2.9)-(2.10) a run may change (:mod:`se3drake.core.parameters`):
        #: m, g, J and J^-1 (J^-1 computed once in float from J, as the diagram runs).
        RUNTIME_PARAMETERS = PLANT_PARAMETERS
        #: J^-1's equal entries are equal by round-off only (``numpy.linalg.inv`` of a
        #: symmetric J is not symmetric to the last bit): not structure.
        RUNTIME_UNTIED = ("inertia_inv",)

        def runtime_parameters(self):
            """m, g, J, J^-1 now (floats): run-time parameters of the compiled loop."""
            return float_values(self, self.RUNTIME_PARAMETERS)

        def use_runtime_parameters(self, values):
            """Compute (2.9)-(2.10) with these values (the symbolic clone of the trace)."""
            set_attributes(self, values)

        # -- state helpers ---------------------------------------------------
        def set_state(self, context, position=(0, 0, 0), velocity=(0, 0, 0),
                      attitude=np.eye(3), angular_velocity=(0, 0, 0)):
            """Set (x, v, attitude, Omega) in ``context``; attitude as 3x3 R, or Q / Phi
            for the quaternion / Euler plant.  Raises ValueError if it is not a rotation."""
            context.SetContinuousState(self.make_state(position, velocity, attitude,
                                                       angular_velocity))

        def make_state(self, position=(0, 0, 0), velocity=(0, 0, 0), attitude=np.eye(3),
                       angular_velocity=(0, 0, 0)):
            """Native state vector from (x, v, attitude, Omega), checked."""
            parts = []
            for name, val in (("position", position), ("velocity", velocity),
                              ("angular_velocity", angular_velocity)):
                a = np.asarray(val, dtype=float).reshape(-1)
                if a.size != 3 or not np.all(np.isfinite(a)):
                    raise ValueError(f"VehiclePlant: {name} must be 3 finite numbers, got {val!r}")
                parts.append(a)
            att = native_attitude(attitude, self.representation, "VehiclePlant initial attitude")
            return np.concatenate([parts[0], parts[1], att, parts[2]])

        def rotation_from_state(self, s):
            """R (3x3) from a native state vector, on SO(3) (see attitude_on_manifold)."""
            return attitude_to_rotation(
                attitude_on_manifold(np.asarray(s)[self._att], self.representation),
                self.representation)

        def to_se3(self, s):
            """(x, v, R row-major, Omega) 18-vector from a native state (any scalar type)."""
            s = np.asarray(s)
            return np.concatenate([s[0:6], self.rotation_from_state(s).reshape(9), s[self._om]])

        # -- dynamics --------------------------------------------------------
        @symbolic_quiet(T)
        def DoCalcTimeDerivatives(self, context, derivatives):
            s = context.get_continuous_state_vector().CopyToVector()
            u = self.control_port.Eval(context)
            if self.disturbance_port.HasValue(context):
                d = self.disturbance_port.Eval(context)
                fd, td = d[0:3], d[3:6]
            else:
                fd = td = np.zeros(3)
            att = s[self._att]
            if self.representation == "euler" and self._checks:
                why = first_failed(self._guards(att))
                if why is not None:
                    raise SingularConfigurationError(
                        f"VehiclePlant (euler) at t = {context.get_time():.6g} s: "
                        f"{why}; state = {describe_state(s)}")
            dx, dv, dA, dW = vehicle_derivatives(
                s[0:3], s[3:6], att, s[self._om], u, fd, td, self.mass, self.gravity,
                self.inertia, self.inertia_inv, self.representation, self.k_manifold)
            derivatives.get_mutable_vector().SetFromVector(np.concatenate([dx, dv, dA, dW]))

        def _guards(self, att):
            if self.representation == "euler":
                yield Guard(abs(np.cos(att[1])), EULER_MIN_COS,
                            "cos(theta) = {value:.3g}, Y(Phi) of (2.8) is singular")

        def compiled_guards(self, context):
            """The plant's run-time conditions (for :mod:`se3drake.run.compiled`)."""
            return list(self._guards(context.get_continuous_state_vector().CopyToVector()
                                     [self._att]))

        def manifold_projections(self):
            """[(offset in the state, kind)] of the per-step projection (module doc)."""
            if not self.project or self.representation == "euler":
                return []
            kind = "so3" if self.representation == "rotation_matrix" else "unit_quaternion"
            return [(6, kind)]

        @symbolic_quiet(T)
        def _project(self, context, state):
            # Projection step (Hairer, Lubich & Wanner, Geometric Numerical Integration,
            # IV.4): after each integrator step put the attitude back on its manifold.
            xc = state.get_mutable_continuous_state().get_mutable_vector()
            s = xc.CopyToVector()
            s[self._att] = project_attitude(s[self._att], self.representation)
            xc.SetFromVector(s)

        def _calc_translational(self, context, output):
            output.SetFromVector(context.get_continuous_state_vector().CopyToVector()[0:6])

        @symbolic_quiet(T)
        def _calc_rotational(self, context, output):
            s = context.get_continuous_state_vector().CopyToVector()
            output.SetFromVector(np.concatenate(
                [self.rotation_from_state(s).reshape(9), s[self._om]]))

        @symbolic_quiet(T)
        def _calc_rotation(self, context, output):
            s = context.get_continuous_state_vector().CopyToVector()
            output.SetFromVector(self.rotation_from_state(s).reshape(9))

        @symbolic_quiet(T)
        def _calc_quaternion(self, context, output):
            s = context.get_continuous_state_vector().CopyToVector()
            output.SetFromVector(np.concatenate(
                [attitude_on_manifold(s[6:10], "quaternion"), s[10:13]]))

    return Impl


#: The default (float) instantiation.
VehiclePlant = VehiclePlant_[None]
