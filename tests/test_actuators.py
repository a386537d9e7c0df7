"""Actuator models (thesis Section 2.2, Chapter 6) against the protocol of
se3drake.blocks.vehicle.actuator, and the physics of each vehicle.

The template tests run on every model: Satellite, Quadrotor, UnderwaterVehicle (each
with and without its gyroscopic option where it has one) and, when importable, the
CoaxialHelicopter of Chapter 6.
"""

import dataclasses
import math
import typing
import zlib
from pathlib import Path

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from se3drake.blocks.vehicle.actuator import Actuator, Allocation, VehicleSignals, actuated_vehicle
from se3drake.core.geometry import E3, STANDARD_GRAVITY, so3_exp
from se3drake.blocks.vehicle.quadrotor import Quadrotor
from se3drake.blocks.vehicle.satellite import Satellite
from se3drake.core.scalar import clip_scalar
from se3drake.blocks.vehicle.underwater_vehicle import UnderwaterVehicle, axial_speed
from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant

try:
    from se3drake.blocks.vehicle.coaxial_helicopter import CoaxialHelicopter
except ImportError:  # pragma: no cover - the lead's model, optional here
    CoaxialHelicopter = None

ROOT = Path(__file__).resolve().parent.parent
G = STANDARD_GRAVITY
CRUISE = 1.5          # m/s, the underwater vehicle's cruising speed


# -- the cases: a model and where its u_d is feasible ---------------------------------
@dataclasses.dataclass
class Case:
    name: str
    make: typing.Callable
    mass: float
    #: half-widths of feasible (u1 / (m g) - 1, u2, u3, u4) around u = (m g, 0, 0, 0)
    spread: tuple
    #: the model holds only zero torque steadily (reaction wheels spin up otherwise)
    zero_torque_equilibrium: bool = False
    #: the vehicle must move along its axis for the torques to exist
    cruising: bool = False
    #: the model has rotor speeds with a speed loop (test (e))
    rotors: bool = False


CASES = [
    Case("Satellite", Satellite, 2.0, (0.5, 1.5, 1.5, 1.5), zero_torque_equilibrium=True),
    Case("Satellite-gyroscopic", lambda: Satellite(gyroscopic=True), 2.0,
         (0.5, 1.5, 1.5, 1.5), zero_torque_equilibrium=True),
    Case("Quadrotor", Quadrotor, 2.0, (0.3, 0.8, 0.8, 0.05), rotors=True),
    Case("Quadrotor-gyroscopic", lambda: Quadrotor(gyroscopic=True), 2.0,
         (0.3, 0.8, 0.8, 0.05), rotors=True),
    # (water-neutral: "mass" 1 kg only centres the thrust range, 1 to 19 N)
    Case("UnderwaterVehicle", UnderwaterVehicle, 1.0, (0.9, 5.0, 5.0, 0.0), cruising=True),
]
if CoaxialHelicopter is not None:
    CASES.append(Case("CoaxialHelicopter", CoaxialHelicopter,
                      CoaxialHelicopter().total_mass, (0.2, 0.15, 0.15, 1.0), rotors=True))
IDS = [c.name for c in CASES]


def _rng(case, salt=0):
    return np.random.default_rng([zlib.crc32(case.name.encode()), salt])


def _vehicle(case, rng, spin=False):
    """Random attitude; cruising speed along -z_b for a cruising model; Omega = 0
    unless ``spin``."""
    R = so3_exp(rng.normal(size=3))
    v = CRUISE * (R @ -E3) if case.cruising else rng.normal(size=3) * 0.5
    Omega = rng.normal(size=3) * 0.3 if spin else np.zeros(3)
    return VehicleSignals(rng.normal(size=3), v, R, Omega)


def _feasible_u(case, rng):
    s = np.array(case.spread)
    return np.array([case.mass * G, 0.0, 0.0, 0.0]) + rng.uniform(-1, 1, 4) * s * \
        np.array([case.mass * G, 1.0, 1.0, 1.0])


def _applied(model, command, state, veh):
    """(u1, total body torque) the actuator applies: u plus the wrench's torque."""
    u, f, tau = model.wrench(command, state, veh)
    return np.concatenate([[u[0]], np.asarray(u[1:4]) + tau]), np.asarray(f)


# -- template tests ---------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_a_allocation_then_actuator_reproduces_u_d_in_steady_state(case):
    model = case.make().check()
    rng = _rng(case, 1)
    for _ in range(20):
        u_d = _feasible_u(case, rng)
        veh = _vehicle(case, rng)
        s = model.equilibrium_state(u_d)
        assert np.shape(s) == (len(model.state_names),)
        cmd, clipped = model.allocate(u_d, s, veh)
        assert np.shape(cmd) == np.shape(clipped) == (len(model.command_names),)
        assert not np.any(clipped), f"feasible u_d = {u_d} reported clipped {clipped}"
        u, f = _applied(model, cmd, s, veh)
        np.testing.assert_allclose(u, u_d, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(f, 0.0, atol=1e-12)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_b_equilibrium_state_has_zero_derivatives_under_its_allocation(case):
    model = case.make().check()
    rng = _rng(case, 2)
    for _ in range(20):
        u = _feasible_u(case, rng)
        if case.zero_torque_equilibrium:
            u[1:4] = 0.0
        veh = _vehicle(case, rng)
        s = model.equilibrium_state(u)
        cmd, _ = model.allocate(u, s, veh)
        d = model.derivatives(cmd, s, veh)
        assert np.shape(d) == np.shape(s)
        np.testing.assert_allclose(d, 0.0, atol=1e-9 * max(1.0, np.max(np.abs(s), initial=0)))
    if case.zero_torque_equilibrium:      # and a torque is not held: the wheels spin up
        u[1] = 0.5
        s = model.equilibrium_state(u)
        assert np.max(np.abs(model.derivatives(model.allocate(u, s, veh)[0], s, veh))) > 0.1


@pytest.mark.parametrize("case", CASES, ids=IDS)
@pytest.mark.parametrize("u_bad", [(1e4, 1e3, -1e3, 0.0), (-5.0, 0.0, 0.0, 0.0)],
                         ids=["huge", "negative_thrust"])
def test_c_infeasible_u_d_is_clipped_and_reported(case, u_bad):
    model = case.make().check()
    rng = _rng(case, 3)
    veh = _vehicle(case, rng)
    u_bad = np.array(u_bad)
    s = model.equilibrium_state([case.mass * G, 0.0, 0.0, 0.0])   # asked at hover
    cmd, clipped = model.allocate(u_bad, s, veh)
    assert set(np.unique(clipped)) <= {0.0, 1.0}
    assert np.any(clipped), f"{case.name}: u_d = {u_bad} was not reported clipped"
    assert np.all(np.isfinite(cmd))
    # What the actuator then applies is finite and is not u_d (which cannot be met).
    u, _ = _applied(model, cmd, s, veh)
    assert np.all(np.isfinite(u))
    assert not np.allclose(u, u_bad, rtol=1e-3)
    if u_bad[0] < 0:
        assert u[0] >= -1e-12, "negative thrust realised"


def _seeded(case, model, rng):
    """A generic interior point (no limit active): inputs of Actuator and Allocation."""
    u_d = _feasible_u(case, rng)
    veh = _vehicle(case, rng, spin=True)
    s = model.equilibrium_state(u_d) * (1.0 + 0.005 * rng.uniform(-1, 1, len(model.state_names)))
    if case.zero_torque_equilibrium:
        s = rng.uniform(-0.5, 0.5, 3)       # wheel momenta inside the limits
    cmd, clipped = model.allocate(u_d, s, veh)
    assert not np.any(clipped)
    trans = np.concatenate([veh.x, veh.v])
    rot = np.concatenate([veh.R.reshape(9), veh.Omega])
    return u_d, s, cmd, trans, rot


def _eval(system, inputs, state):
    """Outputs (and time derivatives) of ``system`` with its inputs fixed."""
    ctx = system.CreateDefaultContext()
    for i, v in enumerate(inputs):
        system.get_input_port(i).FixValue(ctx, v)
    if len(state):
        ctx.get_mutable_continuous_state_vector().SetFromVector(state)
    out = [system.get_output_port(i).Eval(ctx) for i in range(system.num_output_ports())]
    if len(state):
        out.append(system.EvalTimeDerivatives(ctx).CopyToVector())
    return np.concatenate([np.asarray(o) for o in out])


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_d_systems_convert_to_autodiff_with_the_same_values_and_exact_derivatives(case):
    model = case.make().check()
    rng = _rng(case, 4)
    u_d, s, cmd, trans, rot = _seeded(case, model, rng)
    for system, parts, state in (
            (Actuator(model), [cmd, trans, rot], s),
            (Allocation(model), [u_d, s, trans, rot], np.zeros(0))):
        sizes = [len(p) for p in parts] + [len(state)]
        z = np.concatenate(parts + [state])
        split = np.cumsum(sizes)[:-1]

        def f(z):
            p = np.split(z, split)
            return _eval(system, p[:-1], p[-1])

        ad = system.ToAutoDiffXd()
        za = InitializeAutoDiff(z).reshape(-1)
        pa = np.split(za, split)
        ya = _eval(ad, pa[:-1], pa[-1])
        y = f(z)
        np.testing.assert_allclose(ExtractValue(ya).reshape(-1), y, rtol=1e-12, atol=1e-12)
        # Derivatives (through the limits' helper) against central differences.
        J = ExtractGradient(ya)
        h = 1e-6 * np.maximum(1.0, np.abs(z))
        Jfd = np.column_stack([(f(z + h[k] * np.eye(len(z))[k]) - f(z - h[k] * np.eye(len(z))[k]))
                               / (2 * h[k]) for k in range(len(z))])
        scale = np.maximum(1.0, np.abs(Jfd))
        assert np.max(np.abs(J - Jfd) / scale) < 1e-5, type(system).__name__


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_d_actuator_evaluates_symbolically_as_drake_builds_diagrams(case):
    """Diagram building evaluates the Actuator on Expression (direct-feedthrough
    analysis): its outputs and derivatives, at a point inside and one beyond the
    limits, evaluate to the float ones (limits as symbolic min/max)."""
    from pydrake.symbolic import Evaluate, MakeVectorVariable
    model = case.make().check()
    rng = _rng(case, 6)
    u_d, s, cmd, trans, rot = _seeded(case, model, rng)
    act = Actuator(model)
    sym_act = act.ToSymbolic()
    parts = [cmd, trans, rot]
    vs = [MakeVectorVariable(len(p), f"p{i}") for i, p in enumerate(parts + [s])]
    ex = [np.array([1.0 * x for x in v]) for v in vs]       # Variables -> Expressions
    ys = _eval(sym_act, ex[:-1], ex[-1])
    for scale in (1.0, 100.0):    # 100: every command beyond its limit, and the
        # satellite's wheels full in the direction the commands push them
        big = (-6.0 * np.sign(cmd[1:4]) if case.zero_torque_equilibrium else 12.0 * s)
        vals = [cmd * scale, trans, rot, s if scale == 1.0 else big]
        env = {v: x for vv, pp in zip(vs, vals) for v, x in zip(vv, pp)}
        y = _eval(act, vals[:-1], vals[-1])
        if case.zero_torque_equilibrium and scale > 1:
            assert np.all(y[1:4] == 0.0)
        np.testing.assert_allclose(Evaluate(ys, env).reshape(-1), y, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("case", [c for c in CASES if c.rotors], ids=[c.name for c in CASES
                                                                       if c.rotors])
def test_e_closed_speed_loop_converges_to_the_reference(case):
    """Actuator + Allocation alone, u_d constant: the rotor speeds converge to
    equilibrium_state(u_d) from 30 % of it, and the actuator then applies u_d."""
    model = case.make().check()
    rng = _rng(case, 5)
    u_d = _feasible_u(case, rng)
    b = DiagramBuilder()
    act = b.AddSystem(Actuator(model))
    alloc = b.AddSystem(Allocation(model))
    hover = np.concatenate([np.eye(3).reshape(9), np.zeros(3)])
    for port, value in ((alloc.GetInputPort("control"), u_d),
                        (alloc.GetInputPort("translational_state"), np.zeros(6)),
                        (alloc.GetInputPort("rotational_state"), hover),
                        (act.GetInputPort("translational_state"), np.zeros(6)),
                        (act.GetInputPort("rotational_state"), hover)):
        src = b.AddSystem(ConstantVectorSource(value))
        b.Connect(src.get_output_port(), port)
    b.Connect(alloc.GetOutputPort("command"), act.GetInputPort("command"))
    b.Connect(act.GetOutputPort("actuator_state"), alloc.GetInputPort("actuator_state"))
    d = b.Build()
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    s_ref = model.equilibrium_state(u_d)
    act.set_actuator_state(act.GetMyContextFromRoot(ctx), 0.3 * s_ref)
    sim.get_mutable_integrator().set_target_accuracy(1e-8)
    sim.AdvanceTo(1.5)
    actx = act.GetMyContextFromRoot(ctx)
    s = actx.get_continuous_state_vector().CopyToVector()
    np.testing.assert_allclose(s, s_ref, rtol=1e-6)
    np.testing.assert_allclose(act.GetOutputPort("control").Eval(actx), u_d, rtol=1e-6,
                               atol=1e-6)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_yaml_round_trip_and_check_names_the_bad_field(case):
    model = case.make()
    back = yaml_load_typed(schema=type(model), data=yaml_dump_typed(model))
    assert back == model
    for f in dataclasses.fields(model):
        if f.type is not float:
            continue
        bad = dataclasses.replace(model, **{f.name: math.nan})
        try:
            bad.check()
        except ValueError as e:
            assert f.name in str(e)
        else:
            raise AssertionError(f"{case.name}.check() accepted {f.name} = nan")


@pytest.mark.parametrize("make", [Satellite, Quadrotor], ids=["Satellite", "Quadrotor"])
def test_gyroscopic_flag_must_be_a_bool(make):
    with pytest.raises(ValueError, match="gyroscopic"):
        make(gyroscopic="yes").check()


def test_clip_helper_on_float_autodiff_and_symbolic():
    from pydrake.symbolic import Expression, Variable
    assert clip_scalar(3.0, 0.0, 2.0) == (2.0, 1.0)
    assert clip_scalar(-1.0, 0.0, 2.0) == (0.0, 1.0)
    assert clip_scalar(1.5, 0.0, 2.0) == (1.5, 0.0)
    x = AutoDiffXd(3.0, np.array([1.0, 2.0]))
    y, f = clip_scalar(x, 0.0, 2.0)
    assert f == 1.0 and y.value() == 2.0 and np.all(y.derivatives() == 0.0)
    y, f = clip_scalar(AutoDiffXd(1.0, np.array([1.0, 2.0])), 0.0, 2.0)
    assert f == 0.0 and np.all(y.derivatives() == [1.0, 2.0])
    v = Variable("v")
    y, f = clip_scalar(Expression(v), 0.0, 2.0)
    assert y.Evaluate({v: 5.0}) == 2.0 and y.Evaluate({v: 1.0}) == 1.0
    assert f.Evaluate({v: 5.0}) == 1.0 and f.Evaluate({v: 1.0}) == 0.0
    # The allocations branch through these helpers, so they convert to Expression too
    # (the compiled loop generates them): symbolic and float allocations agree.
    q = Quadrotor()
    u = np.array([20.0, 0.3, -0.2, 0.05])
    vs = [Variable(f"u{i}") for i in range(4)]
    for state in (q.equilibrium_state(u), q.equilibrium_state(u) * 1.3):
        cmd, flags = q.allocate(u, state, None)
        cs, fs = q.allocate(np.array([Expression(x) for x in vs]), state, None)
        env = dict(zip(vs, u))
        value = lambda e: e.Evaluate(env) if isinstance(e, Expression) else float(e)  # noqa: E731
        assert np.allclose([value(c) for c in cs], cmd, rtol=1e-12)
        assert np.allclose([value(f) for f in fs], flags)


# -- satellite --------------------------------------------------------------------------
J_TUMBLE = np.array([[1.2, 0.1, 0.0], [0.1, 1.6, -0.05], [0.0, -0.05, 2.0]])


def _tumble(model, command, state0, Omega0, T=5.0, disturbance=None):
    """Plant + actuator (one block), constant command, zero gravity; returns the log of
    (R, Omega, actuator state)."""
    plant = VehiclePlant(mass=2.0, inertia=J_TUMBLE, gravity=0.0)
    veh = actuated_vehicle(plant, model, with_disturbance=disturbance is not None)
    b = DiagramBuilder()
    b.AddSystem(veh)
    src = b.AddSystem(ConstantVectorSource(np.asarray(command, dtype=float)))
    b.Connect(src.get_output_port(), veh.GetInputPort("command"))
    if disturbance is not None:
        dsrc = b.AddSystem(ConstantVectorSource(np.asarray(disturbance, dtype=float)))
        b.Connect(dsrc.get_output_port(), veh.GetInputPort("disturbance"))
    rlog = LogVectorOutput(veh.GetOutputPort("rotational_state"), b, 0.05)
    alog = LogVectorOutput(veh.GetOutputPort("actuator_state"), b, 0.05)
    sim = Simulator(b.Build())
    ResetIntegratorFromFlags(sim, "runge_kutta5", 0.05)
    sim.get_mutable_integrator().set_target_accuracy(1e-11)
    ctx = sim.get_mutable_context()
    plant.set_state(plant.GetMyContextFromRoot(ctx), attitude=so3_exp([0.3, -0.2, 0.5]),
                    angular_velocity=Omega0)
    veh.actuator.set_actuator_state(veh.actuator.GetMyContextFromRoot(ctx), state0)
    sim.AdvanceTo(T)
    r = rlog.FindLog(ctx).data().T
    return r[:, 0:9].reshape(-1, 3, 3), r[:, 9:12], alog.FindLog(ctx).data().T


def _momentum_drift(R, Omega, h_body):
    """max |R (J Omega + h) - H(0)| / |H(0)| over the log: the inertial angular momentum."""
    H = np.einsum("nij,nj->ni", R, Omega @ J_TUMBLE.T + h_body)
    return np.max(np.linalg.norm(H - H[0], axis=1)) / np.linalg.norm(H[0])


def test_satellite_wheels_conserve_total_angular_momentum_with_the_gyroscopic_term():
    """Tumbling, wheels driven by constant torques (momentum exchanged with the body),
    no external torque: R (J Omega + h_w) is constant when the gyroscopic torque
    -Omega x h_w is applied, and drifts without it."""
    command = [0.0, 0.3, -0.2, 0.1]
    h0, W0 = [0.5, -1.0, 0.3], [0.8, -0.5, 1.2]
    R, W, h = _tumble(Satellite(gyroscopic=True), command, h0, W0)
    assert np.max(np.abs(h[-1] - h[0] + 5.0 * np.array(command[1:]))) < 1e-3  # dh/dt = -tau
    assert _momentum_drift(R, W, h) < 1e-6
    R, W, h = _tumble(Satellite(gyroscopic=False), command, h0, W0)
    assert _momentum_drift(R, W, h) > 1e-2


def test_satellite_allocation_cancels_the_gyroscopic_torque():
    rng = np.random.default_rng(7)
    for gyro in (True, False):
        m = Satellite(gyroscopic=gyro).check()
        for _ in range(10):
            h = rng.uniform(-2, 2, 3)
            veh = VehicleSignals(np.zeros(3), np.zeros(3), so3_exp(rng.normal(size=3)),
                                 rng.normal(size=3) * 0.3)
            u_d = np.concatenate([[15.0], rng.uniform(-1, 1, 3)])
            cmd, clipped = m.allocate(u_d, h, veh)
            u, f, tau = m.wrench(cmd, h, veh)
            assert not np.any(clipped)
            np.testing.assert_allclose(u[1:4] + tau, u_d[1:4], atol=1e-12)
            if gyro:
                np.testing.assert_allclose(tau, -np.cross(veh.Omega, h), atol=1e-12)
            else:
                assert np.all(tau == 0.0)


def test_satellite_wheel_momentum_limit_stops_the_torque_that_would_exceed_it():
    m = Satellite(max_wheel_momentum=5.0).check()
    veh = VehicleSignals(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    h = np.array([5.0, -5.0, 0.0])
    # tau_x < 0 would raise h_x above +5: stopped; tau_y < 0 brings h_y back: kept.
    cmd, clipped = m.allocate(np.array([1.0, -1.0, -1.0, 1.0]), h, veh)
    np.testing.assert_array_equal(cmd, [1.0, 0.0, -1.0, 1.0])
    np.testing.assert_array_equal(clipped, [0, 1, 0, 0])
    np.testing.assert_array_equal(m.derivatives(np.array([1.0, -1.0, -1.0, 1.0]), h, veh),
                                  [0.0, 1.0, -1.0])
    # In time: a steady -1 N m about x fills wheel x in 5 s, then it stays full.
    act = Actuator(m)
    ctx = act.CreateDefaultContext()
    act.GetInputPort("command").FixValue(ctx, [0.0, -1.0, 0.0, 0.0])
    act.GetInputPort("translational_state").FixValue(ctx, np.zeros(6))
    act.GetInputPort("rotational_state").FixValue(ctx, np.r_[np.eye(3).reshape(9), 0, 0, 0])
    sim = Simulator(act, ctx)
    sim.AdvanceTo(8.0)
    hx = ctx.get_continuous_state_vector().CopyToVector()[0]
    assert 5.0 <= hx < 5.0 + 1e-2
    assert act.GetOutputPort("control").Eval(ctx)[1] == 0.0


# -- quadrotor --------------------------------------------------------------------------
def test_quadrotor_steady_state_is_the_thesis_matrix_and_the_moments_of_the_thrusts():
    q = Quadrotor().check()
    c, cd = q.gamma / q.b, q.gamma / q.b * q.d
    M = np.array([[c, c, c, c], [0, -cd, 0, cd], [cd, 0, -cd, 0], [1, -1, 1, -1]])
    np.testing.assert_allclose(q.mixing_matrix(), M)
    rng = np.random.default_rng(3)
    veh = VehicleSignals(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    for _ in range(10):
        tau = rng.uniform(0.02, q.max_motor_torque, 4)
        W = np.sqrt(tau / q.b)                       # steady state: b W^2 = tau
        np.testing.assert_allclose(q.derivatives(tau, W, veh), 0.0, atol=1e-9)
        u, _, _ = q.wrench(tau, W, veh)
        np.testing.assert_allclose(u, M @ tau, rtol=1e-12)
        f = q.gamma * W ** 2
        moment = sum(np.cross(r, -fi * E3) for r, fi in zip(q.rotor_positions(), f))
        np.testing.assert_allclose(u[1:3], moment[0:2], rtol=1e-12, atol=1e-15)
        assert moment[2] == 0.0
        # the allocation's inverse mixing inverts the printed matrix
        np.testing.assert_allclose(q.equilibrium_state(M @ tau), W, rtol=1e-10)


def test_quadrotor_yaw_torque_is_the_motor_reactions_consistent_with_the_spin_directions():
    """u4 + dh_r/dt = -b sum s_i Omega_i^2 with h_r = I_rz sum s_i Omega_i (the air's
    drag on the rotors is the only yaw torque on body + rotors), for any rotor
    state and command; in steady state a faster rotor yaws the body against its spin."""
    q = Quadrotor().check()
    s = np.array(q.spin_signs)
    rng = np.random.default_rng(4)
    veh = VehicleSignals(np.zeros(3), np.zeros(3), np.eye(3), rng.normal(size=3))
    for _ in range(10):
        W = rng.uniform(200, 600, 4)
        tau = rng.uniform(0, q.max_motor_torque, 4)
        u4 = q.wrench(tau, W, veh)[0][3]
        dh = q.I_rz * s @ q.derivatives(tau, W, veh)
        assert np.isclose(q.rotor_momentum(W), q.I_rz * s @ W)
        np.testing.assert_allclose(u4 + dh, -q.b * s @ W ** 2, rtol=1e-10, atol=1e-12)
    W0 = q.equilibrium_state([2.0 * G, 0, 0, 0])
    u0 = q.wrench(q.b * W0 ** 2, W0, veh)[0]
    for i in range(4):
        W = W0.copy()
        W[i] *= 1.1
        du4 = q.wrench(q.b * W ** 2, W, veh)[0][3] - u0[3]
        assert du4 * s[i] < 0


def test_quadrotor_gyroscopic_term_conserves_angular_momentum_of_body_and_rotors():
    """Tumbling with rotors at constant, unequal speeds (h_r != 0); the drag reaction
    u4 e3 (the only external torque, u2 = u3 = 0 here) cancelled by a disturbance:
    R (J Omega + h_r e3) is constant with the gyroscopic torque, not without."""
    W = np.array([600.0, 200.0, 600.0, 200.0])
    drifts = []
    for gyro in (True, False):
        q = Quadrotor(gyroscopic=gyro).check()
        tau = q.b * W ** 2                               # rotor speeds stay constant
        u = q.wrench(tau, W, None if not gyro else VehicleSignals(0, 0, 0, np.zeros(3)))[0]
        assert u[1] == u[2] == 0.0 and abs(u[3]) > 0.1
        R, Om, S = _tumble(q, tau, W, [0.8, -0.5, 1.2], T=4.0,
                           disturbance=[0, 0, 0, 0, 0, -u[3]])
        assert np.max(np.abs(S - W)) < 1e-6
        h = np.outer(q.I_rz * (np.array(q.spin_signs) @ S.T), E3)
        drifts.append(_momentum_drift(R, Om, h))
    assert drifts[0] < 1e-6 and drifts[1] > 1e-3


def test_quadrotor_negative_rotor_thrust_is_clipped_and_reported():
    q = Quadrotor().check()
    veh = VehicleSignals(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    u_d = np.array([2.0 * G, 0.0, 0.0, 0.5])    # f2 = f4 = (u1 - c u4)/4 < 0
    W = q.equilibrium_state(u_d)
    assert W[1] == W[3] == 0.0
    cmd, clipped = q.allocate(u_d, W, veh)
    np.testing.assert_array_equal(clipped, [0, 1, 0, 1])
    assert np.all(cmd >= 0.0) and cmd[1] == cmd[3] == 0.0


# -- underwater vehicle ------------------------------------------------------------------
def test_underwater_fin_moments_are_the_lift_forces_moments():
    """u2 (u3) is the moment of the rudder (stern) lift at its post -x e3, the lift
    along +y_b (-x_b); it scales with the axial speed squared, ignores lateral
    velocity, and u4 = 0."""
    a = UnderwaterVehicle().check()
    R = so3_exp([0.2, -0.4, 0.9])
    dR, dS = 0.1, -0.15
    cmd = np.array([5.0, dR, dS])
    for speed in (1.0, 2.0):
        for lateral in (np.zeros(3), R @ np.array([0.3, -0.2, 0.0])):
            veh = VehicleSignals(np.zeros(3), speed * (R @ -E3) + lateral, R, np.zeros(3))
            assert np.isclose(axial_speed(veh), speed)
            u, f, tau = a.wrench(cmd, np.zeros(0), veh)
            L_R = 0.5 * a.rho * a.c_L * a.S_R * dR * speed ** 2
            L_S = 0.5 * a.rho * a.c_L * a.S_S * dS * speed ** 2
            moment = (np.cross(-a.x_R * E3, L_R * np.array([0, 1.0, 0]))
                      + np.cross(-a.x_S * E3, -L_S * np.array([1.0, 0, 0])))
            np.testing.assert_allclose(u[1:4], moment, rtol=1e-12, atol=1e-15)
            assert u[0] == 5.0 and u[3] == 0.0 and not np.any(tau) and not np.any(f)


def test_underwater_fins_below_minimum_speed_are_reported_clipped():
    a = UnderwaterVehicle().check()
    veh = VehicleSignals(np.zeros(3), 0.1 * -E3, np.eye(3), np.zeros(3))
    cmd, clipped = a.allocate(np.array([5.0, 1.0, 0.0, 0.0]), np.zeros(0), veh)
    np.testing.assert_array_equal(clipped, [0, 1, 0])
    assert cmd[2] == 0.0 and abs(cmd[1]) <= a.max_fin_angle
    assert 0 < a.wrench(cmd, np.zeros(0), veh)[0][1] < 1.0     # less than asked
    # at cruise, a torque above the fins' authority saturates the angle
    veh = VehicleSignals(np.zeros(3), CRUISE * -E3, np.eye(3), np.zeros(3))
    cmd, clipped = a.allocate(np.array([5.0, 0.0, -20.0, 0.0]), np.zeros(0), veh)
    np.testing.assert_array_equal(clipped, [0, 0, 1])
    assert abs(cmd[2]) == a.max_fin_angle


# -- scenarios ----------------------------------------------------------------------------
def test_quadrotor_hover_and_satellite_reposition_scenarios_reach_their_targets():
    from se3drake.scenarios.tracking import load_scenario
    from se3drake.run.simulate import run
    q = run(load_scenario(ROOT / "diagrams" / "quadrotor_hover.yaml"), progress=False)
    assert isinstance(q.scenario.actuator, Quadrotor)
    assert np.linalg.norm(q.x[-1] - q.scenario.target_position) < 1e-2
    W_hover = q.scenario.actuator.equilibrium_state([q.scenario.vehicle.mass * G, 0, 0, 0])
    np.testing.assert_allclose(q.extra["actuator_state"][-1], W_hover, rtol=1e-3)
    assert np.ptp(q.extra["actuator_state"][:, 0]) > 50.0     # the rotors did work

    sc = load_scenario(ROOT / "diagrams" / "satellite_reposition.yaml")
    assert isinstance(sc.actuator, Satellite) and sc.actuator.gyroscopic
    s = run(sc, progress=False)
    assert np.linalg.norm(s.x[-1] - sc.target_position) < 1e-2
    # Started at rest with h_w = 0 and no external torque: the total angular momentum
    # J Omega + h_w stays zero through the whole manoeuvre (the wheels absorb it).
    J = np.asarray(sc.vehicle.inertia)
    h = s.extra["actuator_state"]
    assert np.max(np.abs(h)) > 0.1
    assert np.max(np.linalg.norm(s.Omega @ J.T + h, axis=1)) < 1e-6
