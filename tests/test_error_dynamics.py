"""The heart of Theorems 4.3.1 / 4.3.4: in error coordinates the closed loop is (4.7).

Along a simulated closed-loop trajectory, the errors ``Rt = R_d^T R`` and
``Omegat = Omega - Rt^T Omega_d`` (computed from the logged state with the
library's own extraction) must obey the *autonomous* error dynamics

    dRt/dt = Rt S(Omegat),   J dOmegat/dt + Omegat x J Omegat = tau_d(Rt, Omegat)   (4.7)

So integrating (4.7) alone from the initial error must reproduce the errors seen
in the full simulation, to integration accuracy.  This fails if the reference
angular velocity or its derivative (Remarks 4.3.2, 4.3.5) is off in any term.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

import se3drake as s
from se3drake.blocks.control.attitude_tracker import quaternion_error
from se3drake.core.geometry import hat, quat_multiply, quat_to_rotation, so3_exp
from se3drake.blocks.control.systems import translational_jet

J_FULL = np.array([[1.2, 0.1, -0.05], [0.1, 1.0, 0.08], [-0.05, 0.08, 0.9]])


def _simulate(plant, loop, state0, T, dt):
    sim = Simulator(loop.diagram)
    ResetIntegratorFromFlags(sim, "runge_kutta5", dt)
    ctx = sim.get_mutable_context()
    loop.plant.GetMyContextFromRoot(ctx).SetContinuousState(state0)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    times = np.arange(0.0, T + 1e-12, dt)
    states = []
    for t in times:
        sim.AdvanceTo(t)
        states.append(loop.plant.GetMyContextFromRoot(ctx).get_continuous_state_vector()
                      .CopyToVector())
    return times, np.array(states)


def _errors(plant, translational, extraction, xbar, S):
    """(attitude error, Omegat) at each logged native state."""
    out = []
    for st in S:
        se3 = plant.to_se3(st)
        R, W = se3[6:15].reshape(3, 3), se3[15:18]
        j = translational_jet(translational, se3[0:3], se3[3:6], xbar, R, W,
                              plant.mass, plant.gravity)
        u1, Ad, Wd, Wd1 = extraction.reference((j[0:3], j[3:6], j[6:9]),
                                               (j[9:12], j[12:15], j[15:18]))
        if extraction.representation == "quaternion":
            err = quaternion_error(Ad, st[6:10])
            Rt = quat_to_rotation(err)
        else:
            err = Ad.T @ R
            Rt = err
        out.append((err, W - Rt.T @ Wd))
    return out


def _rk4_error_system(err0, W0, J, stabilizer, times, substeps=50):
    """Integrate (4.7) alone (fixed-step RK4) and return the errors at ``times``."""
    Jinv = np.linalg.inv(J)
    quat = stabilizer.representation == "quaternion"

    def f(A, W):
        tau = stabilizer.torque(A, W)
        dW = Jinv @ (tau - np.cross(W, J @ W))
        if quat:
            dA = 0.5 * quat_multiply(A, np.concatenate(([0.0], W)))
        else:
            dA = A @ hat(W)
        return dA, dW

    A, W = np.array(err0, dtype=float), np.array(W0, dtype=float)
    out = [(A.copy(), W.copy())]
    for k in range(1, len(times)):
        h = (times[k] - times[k - 1]) / substeps
        for _ in range(substeps):
            k1 = f(A, W)
            k2 = f(A + h / 2 * k1[0], W + h / 2 * k1[1])
            k3 = f(A + h / 2 * k2[0], W + h / 2 * k2[1])
            k4 = f(A + h * k3[0], W + h * k3[1])
            A = A + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            W = W + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        out.append((A.copy(), W.copy()))
    return out


CASES = {
    # rotation matrices, upside down, position-dependent heading, full inertia
    "rotation_lookat": dict(rep="rotation_matrix", translational=s.NestedSaturation(),
                            extraction=s.RotationExtraction(s.LookAtPoint([8.0, -3.0, 0.5])),
                            stabilizer=s.ModifiedTrace(), R0=np.diag([1.0, -1.0, -1.0])),
    # rotation matrices with the saturated PD stage
    "rotation_pd": dict(rep="rotation_matrix", translational=s.SaturatedPD(),
                        extraction=s.RotationExtraction(s.ConstantHeading([0.0, 1.0, 0.0])),
                        stabilizer=s.ModifiedTrace(), R0=so3_exp([0.4, -0.3, 2.0])),
    # quaternions, euler plant would not do: quaternion plant
    "quaternion": dict(rep="quaternion", translational=s.NestedSaturation(),
                       extraction=s.QuaternionExtraction(theta=np.pi),
                       stabilizer=s.QuaternionPD(), R0=np.diag([1.0, -1.0, -1.0])),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_closed_loop_obeys_error_dynamics_4_7(name):
    c = CASES[name]
    plant = s.VehiclePlant(mass=2.0, inertia=J_FULL, representation=c["rep"])
    xbar = np.array([0.5, -0.2, 0.3])
    loop = s.build_position_loop(plant, c["translational"], c["extraction"],
                                 s.AttitudeTracker(c["stabilizer"], J_FULL),
                                 target_position=xbar, log=False)
    state0 = plant.make_state([1.0, 1.0, 1.0], [0.5, -0.3, 0.2], c["R0"], [0.3, -0.2, 0.1])
    times, S = _simulate(plant, loop, state0, T=3.0, dt=0.05)
    law = loop.translational.law
    ex = loop.extraction.law
    seen = _errors(plant, law, ex, xbar, S)
    predicted = _rk4_error_system(seen[0][0], seen[0][1], J_FULL, loop.tracker.stabilizer,
                                  times)
    dA = max(np.max(np.abs(np.asarray(a) - np.asarray(b))) for (a, _), (b, _) in
             zip(seen, predicted))
    dW = max(np.max(np.abs(a - b)) for (_, a), (_, b) in zip(seen, predicted))
    # The errors really move: this is not a trivially satisfied comparison.
    moved = max(np.max(np.abs(w)) for _, w in seen)
    assert moved > 0.5, moved
    assert dA < 1e-6 and dW < 1e-5, (dA, dW)


def test_set_point_input_moves_the_hover_point():
    """The target as an input port (waypoints): after a set-point step the vehicle flies to
    the new point, and the diagram exposes the port."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource
    plant = s.VehiclePlant()
    b = DiagramBuilder()
    loop = s.build_position_loop(plant, s.NestedSaturation(),
                                 s.RotationExtraction(s.ConstantHeading([1, 0, 0])),
                                 s.ModifiedTrace(), target_input=True, log=False)
    inner = b.AddSystem(loop.diagram)
    src = b.AddSystem(ConstantVectorSource([0.0, 0.0, 0.0]))
    b.Connect(src.get_output_port(), inner.GetInputPort("target_position"))
    sim = Simulator(b.Build())
    ctx = sim.get_mutable_context()
    pc = plant.GetMyContextFromRoot(ctx)
    pc.SetContinuousState(plant.make_state([0, 0, 0]))
    sim.AdvanceTo(1.0)
    assert np.linalg.norm(pc.get_continuous_state_vector().CopyToVector()[0:3]) < 1e-9
    waypoint = np.array([2.0, -1.0, -3.0])
    src.get_mutable_source_value(src.GetMyContextFromRoot(ctx)).SetFromVector(waypoint)
    sim.AdvanceTo(15.0)
    x = pc.get_continuous_state_vector().CopyToVector()[0:3]
    assert np.linalg.norm(x - waypoint) < 5e-3
