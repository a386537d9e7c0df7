"""The complementary filter (4.9) (Mahony, Hamel and Pflimlin 2008): gains, SO(3),
convergence of (R_hat^T R, b_hat) to (I, b) on a tumbling body, linearised poles,
scalar conversion."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Linearize

from se3drake.blocks.estimation.complementary_filter import (ComplementaryFilter,
                                                             ComplementaryFilterSystem,
                                                             innovation)
from se3drake.core.geometry import euler_to_rotation, rotation_angle, so3_exp
from se3drake.blocks.estimation.sensors import SensorSuite, add_sensors
from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant

BIAS = np.array([0.1, -0.05, 0.2])
R0 = euler_to_rotation([0.3, -0.2, 1.0])


@pytest.mark.parametrize("kw", [dict(kP=0.0), dict(kI=0.0), dict(kP=-1.0), dict(kI=-2.0),
                                dict(form="implicit"), dict(initial_bias=[0.1, 0.2])])
def test_bad_filter_settings_raise(kw):
    with pytest.raises(ValueError):
        ComplementaryFilter(**kw).check()
    if "kP" in kw or "kI" in kw:
        with pytest.raises(ValueError):
            ComplementaryFilterSystem(ComplementaryFilter(**kw))


def test_innovation_is_vee_of_skew_part():
    w = np.array([0.2, -0.4, 0.3])
    R_hat = euler_to_rotation([0.1, 0.2, 0.3])
    om = innovation(R_hat, R_hat @ so3_exp(w))
    # vex(Pa(exp(S(w)))) = sin|w| w/|w|
    assert np.allclose(om, np.sin(np.linalg.norm(w)) * w / np.linalg.norm(w), atol=1e-12)


def _tumble(form, T=20.0, kP=2.0, kI=1.0):
    """Torque-free tumbling plant (no gravity), exact sensors with a constant gyro bias,
    the filter from R_hat(0) = R(0) R_rho, b_hat(0) = 0."""
    b = DiagramBuilder()
    plant = b.AddSystem(VehiclePlant(mass=1.0, inertia=np.diag([1.0, 2.0, 3.0]), gravity=0.0))
    u = b.AddSystem(ConstantVectorSource(np.zeros(4)))
    b.Connect(u.get_output_port(0), plant.GetInputPort("control"))
    ports, _ = add_sensors(b, plant, SensorSuite(gyro_bias=list(BIAS)))
    law = ComplementaryFilter(kP=kP, kI=kI, form=form, initial_perturbation=[0.1, 0.5, 0.2])
    filt = b.AddSystem(ComplementaryFilterSystem(law))
    b.Connect(ports["attitude_measurement"], filt.GetInputPort("attitude_measurement"))
    b.Connect(ports["gyro_measurement"], filt.GetInputPort("gyro_measurement"))
    lf = LogVectorOutput(filt.GetOutputPort("filter_state"), b, 0.5)
    lr = LogVectorOutput(plant.GetOutputPort("rotational_state"), b, 0.5)
    le = LogVectorOutput(filt.GetOutputPort("attitude_estimate"), b, 0.5)
    d = b.Build()
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    plant.set_state(plant.GetMyContextFromRoot(ctx), attitude=R0,
                    angular_velocity=[0.4, 1.0, -0.3])
    R_hat0, b_hat0 = law.initial_estimate(R0)
    filt.set_estimate(filt.GetMyContextFromRoot(ctx), R_hat0, b_hat0)
    sim.get_mutable_integrator().set_target_accuracy(1e-6)
    sim.AdvanceTo(T)
    F = lf.FindLog(ctx).data().T
    S = lr.FindLog(ctx).data().T
    E = le.FindLog(ctx).data().T
    n = min(len(F), len(S), len(E))
    ang = np.array([rotation_angle(F[k, :9].reshape(3, 3).T @ S[k, :9].reshape(3, 3))
                    for k in range(n)])
    berr = np.linalg.norm(F[:n, 9:12] - BIAS, axis=1)
    werr = np.linalg.norm(E[:n, 9:12] - S[:n, 9:12], axis=1)
    return ang, berr, werr, F[:n], S[:n]


@pytest.mark.parametrize("form", ["direct", "passive"])
def test_filter_converges_on_tumbling_body(form):
    ang, berr, werr, F, S = _tumble(form)
    # The body really tumbles (the gyro signal is not constant).
    assert np.ptp(S[:, 9:12], axis=0).max() > 0.5
    assert ang[0] > 0.4 and berr[0] == pytest.approx(np.linalg.norm(BIAS))
    # R_hat^T R -> I, b_hat -> b, Omega_hat -> Omega.
    assert ang[-1] < 1e-4 and berr[-1] < 1e-4 and werr[-1] < 1e-4
    # Error envelope decays at the rate of the linearised poles (double pole at -1):
    # after 10 s it is below 1e-2 of its start.
    i10 = int(10.0 / 0.5)
    assert ang[i10:].max() < 1e-2 * ang[0]
    # R_hat stays on SO(3).
    for row in F[::5]:
        Rh = row[:9].reshape(3, 3)
        assert np.allclose(Rh.T @ Rh, np.eye(3), atol=1e-9)
        assert np.linalg.det(Rh) == pytest.approx(1.0, abs=1e-9)


def test_smaller_gains_converge_slower():
    fast, *_ = _tumble("direct", T=6.0, kP=2.0, kI=1.0)
    slow, *_ = _tumble("direct", T=6.0, kP=0.5, kI=0.0625)
    assert slow[-1] > 10 * fast[-1]


@pytest.mark.parametrize("form", ["direct", "passive"])
def test_linearised_error_poles(form):
    """Linearize (AutoDiffXd) at (R_hat, b_hat) = (I, b) with R_y = I, Omega_y = b: the
    poles of s^2 + k_P s + k_I three times (tangent), -k_manifold six times (normal)."""
    law = ComplementaryFilter(kP=3.0, kI=2.0, form=form, k_manifold=10.0)
    filt = ComplementaryFilterSystem(law)
    ctx = filt.CreateDefaultContext()
    filt.set_estimate(ctx, np.eye(3), BIAS)
    filt.GetInputPort("attitude_measurement").FixValue(ctx, np.eye(3).reshape(9))
    filt.GetInputPort("gyro_measurement").FixValue(ctx, BIAS)
    lin = Linearize(filt, ctx, input_port_index=filt.GetInputPort("gyro_measurement").get_index(),
                    output_port_index=filt.GetOutputPort("filter_state").get_index())
    ev = np.sort_complex(np.linalg.eigvals(lin.A()))
    expected = np.sort_complex(np.concatenate([np.repeat(law.error_poles(), 3),
                                               [-10.0] * 6]))
    assert np.allclose(ev, expected, atol=1e-8)
    assert np.allclose(np.sort(law.error_poles()), [-2.0, -1.0])


def test_scalar_conversion_matches_float():
    law = ComplementaryFilter(kP=1.5, kI=0.7)
    filt = ComplementaryFilterSystem(law)
    ad = filt.ToAutoDiffXd()
    filt.ToSymbolic()
    R_hat = euler_to_rotation([0.2, -0.1, 0.4])
    Ry = euler_to_rotation([0.25, 0.05, 0.3])
    Wy = np.array([0.3, -0.2, 0.1])
    out = []
    for sys in (filt, ad):
        c = sys.CreateDefaultContext()
        c.SetContinuousState(np.concatenate([R_hat.reshape(9), [0.01, 0.02, 0.03]]))
        sys.GetInputPort("attitude_measurement").FixValue(c, Ry.reshape(9))
        sys.GetInputPort("gyro_measurement").FixValue(c, Wy)
        xd = sys.EvalTimeDerivatives(c).CopyToVector()
        est = sys.GetOutputPort("attitude_estimate").Eval(c)
        if xd.dtype == object:
            xd = np.array([v.value() for v in xd])
            est = np.array([v.value() for v in est])
        out.append((xd, est))
    assert ad.GetInputPort("gyro_measurement").size() == 3
    assert np.allclose(out[0][0], out[1][0], atol=1e-14)
    assert np.allclose(out[0][1], out[1][1], atol=1e-14)
    # Omega_hat = Omega_y - b_hat.
    assert np.allclose(out[0][1][9:12], Wy - [0.01, 0.02, 0.03])
    assert isinstance(ad.CreateDefaultContext().get_continuous_state_vector().GetAtIndex(0),
                      AutoDiffXd)
