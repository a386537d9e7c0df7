"""Sensor models: TRIAD gives a proper rotation, the attitude sensor's noise is the
rotation it is told, noise and disturbance signals are bounded, held and reproducible."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from se3drake.blocks.environment.disturbances import RandomWrench, add_disturbance
from se3drake.core.geometry import E3, euler_to_rotation, rotation_angle, so3_exp
from se3drake.blocks.estimation.sensors import (MAGNETIC_DIRECTION, AttitudeSensor, SensorSuite,
                                                add_sensors, add_uniform_noise,
                                                seed_random_sources, triad)
from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant

A2 = np.asarray(MAGNETIC_DIRECTION)


def test_triad_exact_for_consistent_directions():
    R = euler_to_rotation([0.4, -1.1, 2.5])
    Ry = triad(R.T @ E3, R.T @ A2, E3, A2)
    assert np.allclose(Ry, R, atol=1e-14)


def test_triad_is_a_rotation_for_noisy_inconsistent_vectors():
    rng = np.random.default_rng(3)
    for _ in range(200):
        R = so3_exp(rng.uniform(-3, 3, 3))
        v1 = 2.0 * (R.T @ E3 + rng.uniform(-0.5, 0.5, 3))
        v2 = 0.3 * (R.T @ A2 + rng.uniform(-0.5, 0.5, 3))
        Ry = triad(v1, v2, E3, A2)
        assert np.allclose(Ry.T @ Ry, np.eye(3), atol=1e-12)
        assert np.linalg.det(Ry) == pytest.approx(1.0, abs=1e-12)
        # The first direction is trusted fully: R_y v1 is along a1.
        assert np.allclose(Ry @ (v1 / np.linalg.norm(v1)), E3, atol=1e-12)


def test_attitude_sensor_applies_the_noise_rotation():
    sensor = AttitudeSensor()
    ctx = sensor.CreateDefaultContext()
    R = euler_to_rotation([0.2, 0.3, -0.7])
    n = np.array([0.5, -0.3, 0.4])
    sensor.GetInputPort("rotation_matrix").FixValue(ctx, R.reshape(9))
    assert np.allclose(sensor.GetOutputPort("attitude_measurement").Eval(ctx).reshape(3, 3),
                       R, atol=1e-13)
    sensor.GetInputPort("noise").FixValue(ctx, n)
    Ry = sensor.GetOutputPort("attitude_measurement").Eval(ctx).reshape(3, 3)
    assert np.allclose(Ry, R @ so3_exp(n), atol=1e-13)
    assert rotation_angle(R.T @ Ry) == pytest.approx(np.linalg.norm(n), abs=1e-12)
    sensor.ToAutoDiffXd()


def _noise_log(seed, a=(0.5, 0.2), period=0.01, T=1.0):
    b = DiagramBuilder()
    port, src = add_uniform_noise(b, a, period, "n")
    log = LogVectorOutput(port, b, 0.0025)
    d = b.Build()
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    seed_random_sources([(src, seed)], ctx)
    sim.AdvanceTo(T)
    lg = log.FindLog(ctx)
    return lg.sample_times(), lg.data().T


def test_uniform_noise_bounded_held_and_reproducible():
    t, X = _noise_log(5)
    a = np.array([0.5, 0.2])
    assert np.all(np.abs(X) <= a)
    assert np.all(np.abs(X).max(axis=0) > 0.9 * a)        # fills the range
    assert np.all(np.abs(X.mean(axis=0)) < 0.2 * a)       # centred
    # Held: between two sample instants (period 10 ms, logging 2.5 ms) the value is constant.
    # (Samples logged exactly at a sample instant may come before or after the update.)
    inner = np.abs(t / 0.01 - np.round(t / 0.01)) > 1e-6
    k = np.floor(t / 0.01).astype(int)
    for j in np.unique(k[inner]):
        block = X[inner & (k == j)]
        assert len(block) >= 2
        assert np.all(block == block[0])
    _, X2 = _noise_log(5)
    _, X3 = _noise_log(6)
    assert np.array_equal(X, X2)
    assert not np.allclose(X, X3)


def _gyro(suite, T=0.5):
    b = DiagramBuilder()
    plant = b.AddSystem(VehiclePlant(gravity=0.0))
    u = b.AddSystem(ConstantVectorSource(np.zeros(4)))
    b.Connect(u.get_output_port(0), plant.GetInputPort("control"))
    ports, sources = add_sensors(b, plant, suite)
    lg = LogVectorOutput(ports["gyro_measurement"], b, 0.005)
    lr = LogVectorOutput(ports["attitude_measurement"], b, 0.005)
    ls = LogVectorOutput(plant.GetOutputPort("rotational_state"), b, 0.005)
    d = b.Build()
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    seed_random_sources(sources, ctx)
    plant.set_state(plant.GetMyContextFromRoot(ctx), angular_velocity=[0.5, -0.2, 0.3])
    sim.AdvanceTo(T)
    G, Ry, S = (x.FindLog(ctx).data().T for x in (lg, lr, ls))
    n = min(len(G), len(Ry), len(S))
    return G[:n], Ry[:n], S[:n]


def test_exact_gyro_is_rate_plus_bias():
    bias = [0.1, -0.2, 0.05]
    G, Ry, S = _gyro(SensorSuite(gyro_bias=bias))
    assert np.allclose(G, S[:, 9:12] + bias, atol=1e-15)
    assert np.allclose(Ry, S[:, 0:9], atol=1e-12)


def test_noisy_measurements_within_bounds():
    suite = SensorSuite(attitude_noise=0.5, gyro_noise=0.5, gyro_bias=[0.1] * 3)
    G, Ry, S = _gyro(suite)
    dw = G - S[:, 9:12] - 0.1
    assert np.all(np.abs(dw) <= 0.5 + 1e-12) and np.abs(dw).max() > 0.4
    ang = np.array([rotation_angle(S[k, :9].reshape(3, 3).T @ Ry[k].reshape(3, 3))
                    for k in range(len(S))])
    assert ang.max() <= 0.5 * np.sqrt(3) + 1e-9 and ang.max() > 0.3


def test_random_wrench_is_bounded_and_moves_the_body():
    w = RandomWrench(force=0.5, torque=0.5, period=0.01, seed=3)
    b = DiagramBuilder()
    plant = b.AddSystem(VehiclePlant(gravity=0.0))
    u = b.AddSystem(ConstantVectorSource(np.zeros(4)))
    b.Connect(u.get_output_port(0), plant.GetInputPort("control"))
    b.ExportOutput(plant.GetOutputPort("state"), "state")
    sources = add_disturbance(b, plant, w)
    # The AffineSystem whose output feeds the plant's disturbance port: log it.
    scale = [s for s in b.GetSystems() if s.get_name() == "disturbance_scale"][0]
    ld = LogVectorOutput(scale.get_output_port(0), b, 0.005)
    d = b.Build()
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    seed_random_sources(sources, ctx)
    sim.AdvanceTo(1.0)
    D = ld.FindLog(ctx).data().T
    assert np.linalg.norm(D[:, 0:3], axis=1).max() <= 0.5 + 1e-12
    assert np.linalg.norm(D[:, 3:6], axis=1).max() <= 0.5 + 1e-12
    assert np.abs(D).max() > 0.25
    s = d.GetOutputPort("state").Eval(ctx)
    assert np.linalg.norm(s[0:3]) > 0 and np.linalg.norm(s[15:18]) > 0
    with pytest.raises(ValueError):
        RandomWrench(force=-1.0).check()


@pytest.mark.parametrize("kw", [dict(attitude_noise=-0.1), dict(gyro_noise=-1.0),
                                dict(magnetic_direction=[0.0, 0.0, 2.0]),
                                dict(gyro_bias=[0.1]), dict(period=0.0),
                                dict(attitude_noise=2.0)])
def test_bad_sensor_settings_raise(kw):
    with pytest.raises(ValueError):
        SensorSuite(**kw).check()
