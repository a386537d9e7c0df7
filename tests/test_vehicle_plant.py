"""VehiclePlant (2.9)-(2.10): cross-check against Drake's MultibodyPlant, manifold drift,
input validation, equilibria and ports.

Frames: z axis down, gravity +g e3, thrust -u1 R e3 (inertial), torque in the body frame,
Omega in the body frame (see se3drake/core/geometry.py).
"""

from __future__ import annotations

import functools
import re

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RotationalInertia, SpatialInertia
from pydrake.symbolic import Expression
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem, LeafSystem_
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.systems.scalar_conversion import TemplateSystem

import se3drake as s
from se3drake.core.geometry import (euler_to_rotation, orthogonality_error, quat_to_rotation,
                                    rotation_angle, rotation_to_quaternion, so3_exp)

M = 2.0
G = 9.81
E3 = np.array([0.0, 0.0, 1.0])
#: A full (non-diagonal) symmetric positive-definite inertia about the COM, body frame.
J_FULL = np.array([[1.2, 0.1, -0.05],
                   [0.1, 1.0, 0.08],
                   [-0.05, 0.08, 0.9]])
REPS = ("rotation_matrix", "quaternion", "euler")


def Rz(psi):
    c, sn = np.cos(psi), np.sin(psi)
    return np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------------------
# Small systems used by the simulations
# ---------------------------------------------------------------------------
class TimeFunction(LeafSystem):
    """Output f(t) (open-loop input)."""

    def __init__(self, f, size):
        super().__init__()
        self._f = f
        self.DeclareVectorOutputPort("y", size, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context, output):
        output.SetFromVector(self._f(context.get_time()))


class FreeBodyWrench(LeafSystem):
    """Generalized force on a MultibodyPlant quaternion-floating body from u(t).

    The generalized force of a quaternion floating joint is [torque about Bo in world (3),
    force in world (3)].  Thrust -u1 R e3 (world); body torque tau -> R tau (world).
    """

    def __init__(self, f):
        super().__init__()
        self._f = f
        self.state_port = self.DeclareVectorInputPort("mbp_state", 13)
        self.DeclareVectorOutputPort("generalized_force", 6, self._calc)

    def _calc(self, context, output):
        x = self.state_port.Eval(context)
        q = x[0:4] / np.linalg.norm(x[0:4])
        R = RotationMatrix(Quaternion(q)).matrix()
        u = self._f(context.get_time())
        output.SetFromVector(np.concatenate([R @ u[1:4], -u[0] * R[:, 2]]))


def open_loop_input(t):
    """Smooth u(t) = (u1, tau): about hover thrust plus sinusoids; tumbles the body."""
    return np.array([M * G + 3.0 * np.sin(1.3 * t) + 1.5 * np.cos(0.7 * t),
                     0.6 * np.sin(0.9 * t) + 0.2,
                     0.5 * np.cos(1.1 * t),
                     -0.4 * np.sin(0.5 * t + 0.3)])


# Initial condition: non-trivial attitude (ZYX (0.3, -0.2, 0.5)), moving and spinning.
R0 = euler_to_rotation([0.3, -0.2, 0.5])
X0 = np.array([0.1, -0.2, 0.3])
V0 = np.array([0.5, 0.0, -0.3])
W0 = np.array([0.4, -0.3, 0.6])
CHECK_TIMES = np.linspace(0.5, 5.0, 10)
ACCURACY = 1e-11


def _tight_integrator(sim):
    integ = ResetIntegratorFromFlags(sim, "runge_kutta5", 0.1)
    integ.set_target_accuracy(ACCURACY)
    sim.Initialize()


def _mbp_free_body(builder):
    plant = builder.AddSystem(MultibodyPlant(0.0))
    inertia = RotationalInertia(J_FULL[0, 0], J_FULL[1, 1], J_FULL[2, 2],
                                J_FULL[0, 1], J_FULL[0, 2], J_FULL[1, 2])
    plant.AddRigidBody("body", SpatialInertia.MakeFromCentralInertia(M, np.zeros(3), inertia))
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, G])   # z down
    plant.Finalize()
    return plant


@functools.lru_cache(maxsize=None)
def mbp_trajectory():
    """(x, v, R, Omega) of the MultibodyPlant free body at CHECK_TIMES."""
    b = DiagramBuilder()
    plant = _mbp_free_body(b)
    wrench = b.AddSystem(FreeBodyWrench(open_loop_input))
    b.Connect(plant.get_state_output_port(), wrench.state_port)
    b.Connect(wrench.get_output_port(), plant.get_applied_generalized_force_input_port())
    sim = Simulator(b.Build())
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.SetPositions(pc, np.concatenate([RotationMatrix(R0).ToQuaternion().wxyz(), X0]))
    plant.SetVelocities(pc, np.concatenate([R0 @ W0, V0]))   # [w_world, v_world]
    _tight_integrator(sim)
    out = []
    for t in CHECK_TIMES:
        sim.AdvanceTo(t)
        q, v = plant.GetPositions(pc), plant.GetVelocities(pc)
        R = RotationMatrix(Quaternion(q[0:4] / np.linalg.norm(q[0:4]))).matrix()
        out.append((q[4:7].copy(), v[3:6].copy(), R, R.T @ v[0:3]))
    return out


def our_trajectory(representation):
    b = DiagramBuilder()
    plant = b.AddSystem(s.VehiclePlant(mass=M, inertia=J_FULL, gravity=G,
                                       representation=representation))
    src = b.AddSystem(TimeFunction(open_loop_input, 4))
    b.Connect(src.get_output_port(), plant.GetInputPort("control"))
    sim = Simulator(b.Build())
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.set_state(pc, X0, V0, R0, W0)
    _tight_integrator(sim)
    out = []
    for t in CHECK_TIMES:
        sim.AdvanceTo(t)
        st = pc.get_continuous_state_vector().CopyToVector()
        out.append((st[0:3], st[3:6], plant.rotation_from_state(st), st[-3:], st))
    return out


# ---------------------------------------------------------------------------
# (a) Cross-check against MultibodyPlant
# ---------------------------------------------------------------------------
def test_mbp_state_ordering():
    b = DiagramBuilder()
    plant = _mbp_free_body(b)
    pos = [n.split("_")[-1] for n in plant.GetPositionNames()]
    vel = [n.split("_")[-1] for n in plant.GetVelocityNames()]
    assert pos == ["qw", "qx", "qy", "qz", "x", "y", "z"]
    assert vel == ["wx", "wy", "wz", "vx", "vy", "vz"]
    assert plant.get_applied_generalized_force_input_port().size() == 6


def test_open_loop_motion_is_a_substantial_tumble():
    """Guards the cross-check against a trivial motion: the body turns by > 2.5 rad."""
    traj = mbp_trajectory()
    angles = [rotation_angle(R0.T @ R) for (_, _, R, _) in traj]
    assert max(angles) > 2.5
    assert np.linalg.norm(traj[-1][0] - X0) > 1.0


@pytest.mark.parametrize("representation", REPS)
def test_matches_multibody_plant(representation):
    ref = mbp_trajectory()
    ours = our_trajectory(representation)
    for t, (x, v, R, W), (x2, v2, R2, W2, st) in zip(CHECK_TIMES, ref, ours):
        assert np.allclose(x2, x, rtol=0, atol=1e-6), (t, x2 - x)
        assert np.allclose(v2, v, rtol=0, atol=1e-6), (t, v2 - v)
        assert np.allclose(R2, R, rtol=0, atol=1e-6), (t, R2 - R)
        assert np.allclose(W2, W, rtol=0, atol=1e-6), (t, W2 - W)
        if representation == "euler":
            # The run stays away from gimbal lock, so the comparison is fair.
            assert abs(st[7]) < 1.3


# ---------------------------------------------------------------------------
# (b) Manifold drift over a long torque-free tumble at Drake's default integrator
# ---------------------------------------------------------------------------
J_TUMBLE = np.diag([1.0, 2.0, 3.0])
W_TUMBLE = np.array([1.0, 0.1, 2.0])


def manifold_error(plant, st):
    if plant.representation == "rotation_matrix":
        return orthogonality_error(st[6:15])
    return abs(np.linalg.norm(st[6:10]) - 1.0)


@functools.lru_cache(maxsize=None)
@functools.lru_cache(maxsize=None)   # the 1000 s runs serve two tests: run them once
def drift_run(representation, duration, project=True, k_manifold=10.0):
    """Max manifold errors (sampled every 1 s) of a torque-free tumble with u1 = m g.

    Simulator defaults throughout (RK3, target accuracy 1e-4, max step 0.1 s).
    Returns (worst error of the reported attitude -- the rotation_matrix output and,
    for quaternions, the quaternion_state output --, worst error of the raw state,
    final Omega).
    """
    b = DiagramBuilder()
    plant = b.AddSystem(s.VehiclePlant(mass=M, inertia=J_TUMBLE, representation=representation,
                                       k_manifold=k_manifold, project=project))
    src = b.AddSystem(ConstantVectorSource([M * G, 0.0, 0.0, 0.0]))
    b.Connect(src.get_output_port(), plant.GetInputPort("control"))
    sim = Simulator(b.Build())
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.set_state(pc, [0, 0, 0], [0, 0, 0], np.eye(3), W_TUMBLE)
    worst_out = worst_raw = 0.0
    for t in np.arange(1.0, duration + 0.5, 1.0):
        sim.AdvanceTo(t)
        st = pc.get_continuous_state_vector().CopyToVector()
        worst_raw = max(worst_raw, manifold_error(plant, st))
        R = plant.GetOutputPort("rotation_matrix").Eval(pc)
        worst_out = max(worst_out, orthogonality_error(R))
        if representation == "quaternion":
            Q = plant.GetOutputPort("quaternion_state").Eval(pc)[0:4]
            worst_out = max(worst_out, abs(np.linalg.norm(Q) - 1.0))
    return worst_out, worst_raw, st[-3:].copy()


def test_default_k_manifold_is_ten():
    assert s.VehiclePlant().k_manifold == 10.0
    assert s.VehiclePlant().project


@pytest.mark.parametrize("representation", ["rotation_matrix", "quaternion"])
def test_attitude_stays_on_manifold_for_1000s(representation):
    """The docstring's claim: 1000 s of tumbling at default accuracy, the reported attitude
    within 1e-9 of SO(3) / S^3, and the raw state within one step's error (no growth)."""
    worst_out, worst_raw, W = drift_run(representation, 1000.0)
    # It really tumbled: Omega moved far from its initial value, energy kept.
    assert np.linalg.norm(W - W_TUMBLE) > 0.5
    E0 = 0.5 * W_TUMBLE @ J_TUMBLE @ W_TUMBLE
    assert abs(0.5 * W @ J_TUMBLE @ W - E0) < 0.05 * E0
    assert worst_out < 1e-9, worst_out
    assert worst_raw < 1e-4, worst_raw
    # The raw error does not grow: the last 100 s are no worse than the whole run's bound.
    _, worst_raw_short, _ = drift_run(representation, 100.0)
    assert worst_raw < 3.0 * worst_raw_short + 1e-12


@pytest.mark.parametrize("representation", ["rotation_matrix", "quaternion"])
def test_without_projection_and_stabilisation_the_drift_accumulates(representation):
    _, raw_free, _ = drift_run(representation, 250.0, project=False, k_manifold=0.0)
    out_default, raw_default, _ = drift_run(representation, 1000.0)
    assert raw_free > 10.0 * raw_default, (raw_free, raw_default)
    assert raw_free > 1e-4


# ---------------------------------------------------------------------------
# (c) Bad input
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("representation", REPS)
def test_state_rejects_non_rotation(representation):
    plant = s.VehiclePlant(representation=representation)
    ctx = plant.CreateDefaultContext()
    before = ctx.get_continuous_state_vector().CopyToVector()
    with pytest.raises(ValueError, match=r"not a rotation matrix: \|\|R\^T R - I\|\|"):
        plant.set_state(ctx, attitude=np.diag([1.0, 1.0, 1.1]))
    with pytest.raises(ValueError, match=r"det R = -1.*reflection"):
        plant.make_state(attitude=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match=r"position must be 3 finite numbers"):
        plant.set_state(ctx, position=[np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"velocity must be 3 finite numbers"):
        plant.make_state(velocity=[0.0, np.inf, 0.0])
    with pytest.raises(ValueError, match=r"angular_velocity must be 3 finite"):
        plant.make_state(angular_velocity=[0.0, 0.0])
    # A failed set_state leaves the context untouched.
    assert np.array_equal(ctx.get_continuous_state_vector().CopyToVector(), before)


def test_quaternion_state_rejects_non_unit_quaternion():
    plant = s.VehiclePlant(representation="quaternion")
    with pytest.raises(ValueError, match=r"not a unit quaternion: \|Q\| = 1.0049"):
        plant.make_state(attitude=[1.0, 0.1, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"4 finite numbers"):
        plant.make_state(attitude=[np.nan, 0.0, 0.0, 1.0])
    # A quaternion is not an attitude of the rotation-matrix plant.
    with pytest.raises(ValueError, match=r"must be a 3x3 rotation matrix"):
        s.VehiclePlant().make_state(attitude=[1.0, 0.0, 0.0, 0.0])


def test_euler_state_rejects_gimbal_lock():
    plant = s.VehiclePlant(representation="euler")
    with pytest.raises(ValueError, match=r"cos theta = 0"):
        plant.make_state(attitude=[0.1, np.pi / 2, 0.2])


@pytest.mark.parametrize("kwargs,pattern", [
    ({"inertia": [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]}, r"must be symmetric"),
    ({"inertia": np.diag([1.0, -1.0, 1.0])}, r"must be positive definite"),
    ({"inertia": [[1, 2, 0], [2, 1, 0], [0, 0, 1]]}, r"must be positive definite"),
    ({"inertia": np.zeros((2, 2))}, r"3x3"),
    ({"mass": 0.0}, r"mass must be > 0"),
    ({"mass": -2.0}, r"mass must be > 0"),
    ({"mass": np.nan}, r"mass must be > 0"),
    ({"representation": "axis_angle"}, r"representation must be one of"),
])
def test_constructor_rejects(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        s.VehiclePlant(**kwargs)


def test_euler_run_into_gimbal_lock_stops_with_time_and_reason():
    """Open-loop pitch torque that drives theta -> pi/2 asymptotically.

    theta(t) = pi/2 - (pi/2) exp(-3 t) with phi = 0: Omega = (0, theta', 0), so with a
    diagonal J the torque is J_yy theta''.  cos(theta) ~ (pi/2) e^{-3t} < 1e-3 (EULER_MIN_COS) from
    t = ln(pi/2 1e3)/3 = 2.45 s on.
    """
    Jd = np.diag([1.0, 1.5, 2.0])

    def u(t):
        return np.array([M * G, 0.0, Jd[1, 1] * -(4.5 * np.pi) * np.exp(-3.0 * t), 0.0])

    b = DiagramBuilder()
    plant = b.AddSystem(s.VehiclePlant(mass=M, inertia=Jd, representation="euler"))
    src = b.AddSystem(TimeFunction(u, 4))
    b.Connect(src.get_output_port(), plant.GetInputPort("control"))
    sim = Simulator(b.Build())
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.set_state(pc, [0, 0, 0], [0, 0, 0], np.array([0.0, 0.0, 0.3]), [0, 1.5 * np.pi, 0])
    with pytest.raises((s.SingularConfigurationError, RuntimeError)) as info:
        sim.AdvanceTo(10.0)
    msg = str(info.value)
    assert "t =" in msg and "cos(theta)" in msg
    t_stop = float(re.search(r"t = ([0-9.eE+-]+) s", msg).group(1))
    assert 2.2 < t_stop < 2.8, msg


# ---------------------------------------------------------------------------
# (d) Equilibria and the disturbance port
# ---------------------------------------------------------------------------
def _derivatives(plant, u, position, velocity, attitude, omega, disturbance=None):
    ctx = plant.CreateDefaultContext()
    plant.GetInputPort("control").FixValue(ctx, u)
    if disturbance is not None:
        plant.GetInputPort("disturbance").FixValue(ctx, disturbance)
    plant.set_state(ctx, position, velocity, attitude, omega)
    return plant.EvalTimeDerivatives(ctx).CopyToVector()


@pytest.mark.parametrize("representation", REPS)
@pytest.mark.parametrize("psi", [0.0, 0.7, -2.5])
def test_hover_is_an_equilibrium(representation, psi):
    plant = s.VehiclePlant(mass=M, inertia=J_FULL, representation=representation)
    hover = [M * G, 0.0, 0.0, 0.0]
    d = _derivatives(plant, hover, [1.0, -2.0, 3.0], [0, 0, 0], Rz(psi), [0, 0, 0])
    assert np.max(np.abs(d)) < 1e-12
    # ... and a tilted attitude with the same thrust is not one (the thrust tilts).
    tilted = Rz(psi) @ so3_exp([0.2, 0.0, 0.0])
    d = _derivatives(plant, hover, [1.0, -2.0, 3.0], [0, 0, 0], tilted, [0, 0, 0])
    assert np.linalg.norm(d[3:6]) > 1.0


@pytest.mark.parametrize("representation", REPS)
def test_disturbance_force_inertial_and_torque_body(representation):
    f = np.array([0.8, -1.2, 0.5])
    tau_d = np.array([0.3, -0.2, 0.1])
    R = euler_to_rotation([0.4, -0.3, 1.1])
    plant = s.VehiclePlant(mass=M, inertia=J_FULL, representation=representation)
    b = DiagramBuilder()
    b.AddSystem(plant)
    ctrl = b.AddSystem(ConstantVectorSource([0.0, 0.0, 0.0, 0.0]))
    dist = b.AddSystem(ConstantVectorSource(np.concatenate([f, tau_d])))
    b.Connect(ctrl.get_output_port(), plant.GetInputPort("control"))
    b.Connect(dist.get_output_port(), plant.GetInputPort("disturbance"))
    diagram = b.Build()
    ctx = diagram.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    plant.set_state(pc, [0, 0, 0], [0, 0, 0], R, [0, 0, 0])
    d = plant.EvalTimeDerivatives(pc).CopyToVector()
    # Zero thrust: free fall plus the inertial-frame force.
    assert np.allclose(d[3:6], G * E3 + f / M, rtol=0, atol=1e-12)
    # Body-frame torque, Omega = 0 (no gyroscopic term).
    assert np.allclose(d[-3:], np.linalg.solve(J_FULL, tau_d), rtol=0, atol=1e-12)
    # With hover thrust at a yaw-only attitude the force is all that remains.
    dh = _derivatives(plant, [M * G, 0, 0, 0], [0, 0, 0], [0, 0, 0], Rz(0.9), [0, 0, 0],
                      disturbance=np.concatenate([f, np.zeros(3)]))
    assert np.allclose(dh[3:6], f / M, rtol=0, atol=1e-12)
    # Unconnected disturbance is zero.
    d0 = _derivatives(plant, [0, 0, 0, 0], [0, 0, 0], [0, 0, 0], R, [0, 0, 0])
    assert np.allclose(d0[3:6], G * E3, rtol=0, atol=1e-12)
    assert np.allclose(d0[-3:], 0.0, atol=1e-15)


# ---------------------------------------------------------------------------
# (e) Output ports and direct feedthrough
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("representation", REPS)
def test_outputs_agree_with_state(representation):
    plant = s.VehiclePlant(mass=M, inertia=J_FULL, representation=representation)
    ctx = plant.CreateDefaultContext()
    x, v, W = np.array([1.0, 2.0, -3.0]), np.array([0.1, -0.2, 0.3]), np.array([0.5, -0.4, 0.2])
    R = euler_to_rotation([0.4, -0.3, 1.1])
    plant.set_state(ctx, x, v, R, W)
    st = ctx.get_continuous_state_vector().CopyToVector()
    assert np.allclose(plant.GetOutputPort("state").Eval(ctx), st)
    assert np.allclose(plant.GetOutputPort("translational_state").Eval(ctx),
                       np.concatenate([x, v]))
    rs = plant.GetOutputPort("rotational_state").Eval(ctx)
    assert np.allclose(rs[0:9], R.reshape(9), atol=1e-12)     # row-major
    assert np.allclose(rs[9:12], W)
    assert np.allclose(plant.GetOutputPort("rotation_matrix").Eval(ctx), R.reshape(9),
                       atol=1e-12)
    names = [plant.get_output_port(i).get_name() for i in range(plant.num_output_ports())]
    if representation == "quaternion":
        qs = plant.GetOutputPort("quaternion_state").Eval(ctx)
        assert np.allclose(qs[0:4], st[6:10]) and np.allclose(qs[4:7], W)
        assert np.allclose(quat_to_rotation(qs[0:4]), R, atol=1e-12)
        # The sign of the carried quaternion is kept (it matters to the tracker).
        Q = -rotation_to_quaternion(R)
        plant.set_state(ctx, x, v, Q, W)
        qs = plant.GetOutputPort("quaternion_state").Eval(ctx)
        assert np.allclose(qs[0:4], Q)
        assert np.allclose(plant.GetOutputPort("rotation_matrix").Eval(ctx), R.reshape(9))
    else:
        assert "quaternion_state" not in names


@TemplateSystem.define("_DefaultPrerequisites_")
def _DefaultPrerequisites_(T):
    """Control case: an output with default prerequisites (Drake must analyse it)."""

    class Impl(LeafSystem_[T]):
        def _construct(self, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.DeclareVectorInputPort("u", 1)
            self.DeclareVectorOutputPort("y", 1, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, converter=converter)

        def _calc(self, context, output):
            output.SetFromVector([0.0 * context.get_time()])

    return Impl


@pytest.fixture
def symbolic_conversions(monkeypatch):
    """Counts conversions to Expression (Drake's symbolic feedthrough analysis)."""
    calls = []
    for tmpl in (_DefaultPrerequisites_, s.VehiclePlant_, s.TranslationalController_,
                 s.AttitudeExtractor_, s.AttitudeTracker_):
        cls = tmpl[Expression]
        orig = cls._construct_copy

        def counted(self, other, converter=None, _orig=orig, _name=tmpl):
            calls.append(_name)
            return _orig(self, other, converter=converter)
        monkeypatch.setattr(cls, "_construct_copy", counted)
    return calls


def feedthrough_pairs(system):
    return {(i, o) for i in range(system.num_input_ports())
            for o in range(system.num_output_ports()) if system.HasDirectFeedthrough(i, o)}


def test_feedthrough_detector_sees_symbolic_analysis(symbolic_conversions):
    probe = _DefaultPrerequisites_[None]()
    assert not probe.HasDirectFeedthrough(0, 0)
    assert len(symbolic_conversions) == 1


@pytest.mark.parametrize("representation", REPS)
def test_plant_has_no_direct_feedthrough_by_declaration(representation, symbolic_conversions):
    plant = s.VehiclePlant(representation=representation)
    assert plant.num_input_ports() == 2
    assert plant.num_output_ports() == (5 if representation == "quaternion" else 4)
    assert feedthrough_pairs(plant) == set()
    assert symbolic_conversions == []


def test_controller_feedthroughs_by_declaration(symbolic_conversions):
    assert feedthrough_pairs(s.TranslationalController()) == {(0, 0), (1, 0)}
    assert feedthrough_pairs(s.TranslationalController(target_input=True)) == {
        (0, 0), (1, 0), (2, 0)}
    for law in (s.RotationExtraction(), s.QuaternionExtraction()):
        assert feedthrough_pairs(s.AttitudeExtractor(law)) == {(0, 0)}
    for stab in (s.ModifiedTrace(), s.QuaternionPD()):
        assert feedthrough_pairs(s.AttitudeTracker(stab)) == {(0, 0), (1, 0)}
    assert symbolic_conversions == []
