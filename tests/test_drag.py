"""Aerodynamic drag (se3drake/blocks/environment/drag.py): the law against hand computations, its
dissipativity, the smooth speed, scalar conversion, and the drag acting on the
VehiclePlant (drift with a constant wind; Linearize at hover).

Frames: inertial z down, R maps body to inertial coordinates, the drag force is
inertial and its torque zero.
"""

import numpy as np
import pytest
import pydrake.symbolic as sym
from pydrake.autodiffutils import AutoDiffXd, InitializeAutoDiff
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Linearize

from se3drake.blocks.vehicle.actuator import add_wrench_sum, hover_control
from se3drake.blocks.environment.drag import AerodynamicDrag, Drag, add_drag, smooth_speed
from se3drake.core.geometry import euler_to_rotation, rotation_to_quaternion
from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant
from se3drake.blocks.environment.wind import ConstantWind, add_wind

M, G = 2.0, 9.81
R_TILT = euler_to_rotation(np.array([0.3, -0.4, 1.1]))
FULL = Drag(rotor_drag=[0.6, 0.4, 0.2], thrust_scaled=True, rho=1.2, cd=1.1,
            body_areas=[0.02, 0.03, 0.05])


def drag_output(drag, v, wind, R, u1=M * G, representation=None):
    block = AerodynamicDrag(drag, M, G, representation)
    ctx = block.CreateDefaultContext()
    if representation is None:
        block.GetInputPort("translational_state").FixValue(
            ctx, np.concatenate([[1.0, 2.0, -3.0], v]))
        block.GetInputPort("rotational_state").FixValue(
            ctx, np.concatenate([R.reshape(9), [0.1, -0.2, 0.3]]))
    else:
        plant = VehiclePlant(mass=M, representation=representation)
        state = plant.make_state([1.0, 2.0, -3.0], v, R if representation != "quaternion"
                                 else rotation_to_quaternion(R), [0.1, -0.2, 0.3])
        block.GetInputPort("state").FixValue(ctx, state)
    if wind is not None:
        block.GetInputPort("wind_velocity").FixValue(ctx, wind)
    if drag.uses_control():
        block.GetInputPort("control").FixValue(ctx, [u1, 0.1, 0.2, 0.3])
    return block.GetOutputPort("disturbance").Eval(ctx)


def test_rotor_drag_is_R_D_RT_applied_in_the_body_frame():
    d = np.array([0.6, 0.4, 0.2])
    v, w = np.array([3.0, -1.0, 0.5]), np.array([1.0, 2.0, -0.5])
    vb = R_TILT.T @ (v - w)                                  # airspeed in body axes
    Fb = -np.array([d[0] * vb[0], d[1] * vb[1], d[2] * vb[2]])
    out = drag_output(Drag(rotor_drag=list(d)), v, w, R_TILT)
    np.testing.assert_allclose(out[0:3], R_TILT @ Fb, rtol=1e-14)
    np.testing.assert_array_equal(out[3:6], 0.0)
    # Thrust scaling sqrt(u1 / (m g)): four times hover thrust doubles it; hover is 1.
    scaled = Drag(rotor_drag=list(d), thrust_scaled=True)
    np.testing.assert_allclose(drag_output(scaled, v, w, R_TILT, 4 * M * G)[0:3],
                               2 * R_TILT @ Fb, rtol=1e-14)
    np.testing.assert_allclose(drag_output(scaled, v, w, R_TILT, M * G)[0:3],
                               R_TILT @ Fb, rtol=1e-14)
    np.testing.assert_allclose(drag_output(scaled, v, w, R_TILT, -1.0)[0:3], 0.0)


def test_quadratic_drag_magnitude_and_direction():
    rho, cd, A = 1.2, 0.9, 0.04
    law = Drag(rho=rho, cd=cd, area=A)
    for speed in (0.5, 2.0, 10.0, 30.0):
        direction = np.array([0.36, -0.48, 0.8])
        v_rel = speed * direction
        F = drag_output(law, v_rel + [1.0, 1.0, 0.0], [1.0, 1.0, 0.0], R_TILT)[0:3]
        exact = 0.5 * rho * cd * A * speed ** 2
        assert np.linalg.norm(F) <= exact
        assert np.linalg.norm(F) == pytest.approx(exact, rel=law.smoothing / speed)
        np.testing.assert_allclose(F / np.linalg.norm(F), -direction, rtol=1e-14)
    # Per body axis: -1/2 rho cd |v| R diag(A) R^T v.
    areas = np.array([0.02, 0.03, 0.05])
    law = Drag(rho=rho, cd=cd, body_areas=list(areas), smoothing=1e-9)
    v = np.array([4.0, -2.0, 1.0])
    F = drag_output(law, v, None, R_TILT)[0:3]
    want = -0.5 * rho * cd * np.linalg.norm(v) * R_TILT @ (areas * (R_TILT.T @ v))
    np.testing.assert_allclose(F, want, rtol=1e-9)


def test_smooth_speed_error_is_below_eps():
    eps = 1e-3
    for s in (0.0, 1e-4, 1e-3, 0.1, 1.0, 10.0, 100.0):
        v = s * np.array([0.6, 0.0, -0.8])
        e = s - smooth_speed(v, eps)
        assert 0.0 <= e < eps + 1e-15
        if s >= 1.0:
            assert e / s < eps / s + 1e-15 and e / s <= 1e-3
    assert smooth_speed(np.zeros(3), eps) == 0.0
    # Its gradient at 0 is zero (AutoDiff: no NaN, unlike sqrt(v.v)).
    v = InitializeAutoDiff(np.zeros(3)).reshape(3)
    s = smooth_speed(v, eps)
    np.testing.assert_array_equal(s.derivatives(), np.zeros(3))


def test_drag_is_zero_in_still_relative_air_and_dissipative():
    w = np.array([2.0, -3.0, 0.4])
    np.testing.assert_allclose(drag_output(FULL, w, w, R_TILT), 0.0, atol=0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        v, w = rng.normal(0, 5, 3), rng.normal(0, 5, 3)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        from se3drake.core.geometry import quat_to_rotation
        R = quat_to_rotation(q)
        u1 = rng.uniform(0.0, 3 * M * G)
        F = drag_output(FULL, v, w, R, u1)[0:3]
        assert F @ (v - w) <= 0.0
        assert F @ (v - w) < 0.0 or np.allclose(v, w)


def test_state_input_matches_split_inputs():
    v, w = np.array([3.0, -1.0, 0.5]), np.array([1.0, 2.0, -0.5])
    ref = drag_output(FULL, v, w, R_TILT)
    for rep in ("rotation_matrix", "quaternion", "euler"):
        np.testing.assert_allclose(drag_output(FULL, v, w, R_TILT, representation=rep), ref,
                                   rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("field, value", [
    ("rotor_drag", [1.0, -1.0, 0.0]), ("rotor_drag", [1.0, 1.0]), ("rho", -1.0),
    ("cd", float("nan")), ("area", -0.1), ("body_areas", [0.1, 0.1]),
    ("smoothing", 0.0), ("thrust_scaled", "yes")])
def test_bad_parameters_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"Drag\.{field}"):
        Drag(**{field: value}).check()


def test_add_drag_needs_the_control_port_when_thrust_scaled():
    b = DiagramBuilder()
    plant = b.AddSystem(VehiclePlant(mass=M))
    with pytest.raises(ValueError, match="control"):
        add_drag(b, Drag(rotor_drag=[1.0, 1.0, 0.0], thrust_scaled=True), plant)


# ---------------------------------------------------------------------------
# Scalar conversion
# ---------------------------------------------------------------------------
def _fix_inputs(block, ctx, values):
    for name, val in values.items():
        block.GetInputPort(name).FixValue(ctx, val)


def test_autodiff_gradient_equals_central_differences():
    v, w = np.array([3.0, -1.0, 0.5]), np.array([1.0, 2.0, -0.5])
    u = np.array([1.3 * M * G, 0.1, 0.2, 0.3])
    tx = np.concatenate([[1.0, 2.0, -3.0], v])
    rw = np.concatenate([R_TILT.reshape(9), [0.1, -0.2, 0.3]])
    z0 = np.concatenate([tx, rw, w, u])            # every input, 6 + 12 + 3 + 4 = 25
    block = AerodynamicDrag(FULL, M, G)
    names = [("translational_state", 6), ("rotational_state", 12), ("wind_velocity", 3),
             ("control", 4)]

    def split(z):
        out, i = {}, 0
        for n, k in names:
            out[n] = z[i:i + k]
            i += k
        return out

    def f(z):
        ctx = block.CreateDefaultContext()
        _fix_inputs(block, ctx, split(z))
        return block.GetOutputPort("disturbance").Eval(ctx)

    ad = block.ToAutoDiffXd()
    actx = ad.CreateDefaultContext()
    za = InitializeAutoDiff(z0).reshape(-1)
    _fix_inputs(ad, actx, split(za))
    y = ad.GetOutputPort("disturbance").Eval(actx)
    J = np.array([yi.derivatives() if yi.derivatives().size else np.zeros(z0.size)
                  for yi in y])
    h = 1e-6
    Jn = np.column_stack([(f(z0 + h * e) - f(z0 - h * e)) / (2 * h) for e in np.eye(z0.size)])
    np.testing.assert_allclose(J, Jn, rtol=1e-6, atol=1e-8)
    assert np.max(np.abs(J[0:3, 3:6])) > 0.1 and np.max(np.abs(J[0:3, 21])) > 0.0


def test_symbolic_evaluates_to_the_float_values():
    v, w = np.array([3.0, -1.0, 0.5]), np.array([1.0, 2.0, -0.5])
    vals = {"translational_state": np.concatenate([[1.0, 2.0, -3.0], v]),
            "rotational_state": np.concatenate([R_TILT.reshape(9), [0.1, -0.2, 0.3]]),
            "wind_velocity": w, "control": np.array([1.3 * M * G, 0.1, 0.2, 0.3])}
    block = AerodynamicDrag(FULL, M, G)
    ctx = block.CreateDefaultContext()
    _fix_inputs(block, ctx, vals)
    ref = block.GetOutputPort("disturbance").Eval(ctx)
    sy = block.ToSymbolic()
    sctx = sy.CreateDefaultContext()
    env = {}
    for name, val in vals.items():
        xs = [sym.Variable(f"{name}_{i}") for i in range(val.size)]
        env.update(zip(xs, val))
        sy.GetInputPort(name).FixValue(sctx, np.array([sym.Expression(x) for x in xs]))
    expr = sy.GetOutputPort("disturbance").Eval(sctx)
    np.testing.assert_allclose([e.Evaluate(env) for e in expr], ref,
                               rtol=1e-13, atol=1e-15)


# ---------------------------------------------------------------------------
# With the plant
# ---------------------------------------------------------------------------
def hover_diagram(drag, wind_velocity):
    b = DiagramBuilder()
    plant = b.AddSystem(VehiclePlant(mass=M, gravity=G))
    plant.set_name("plant")
    u = b.AddSystem(ConstantVectorSource(hover_control(M, G)))
    b.Connect(u.get_output_port(0), plant.GetInputPort("control"))
    wind_port = None
    if wind_velocity is not None:
        wind_port, _ = add_wind(b, ConstantWind(list(wind_velocity)))
    port = add_drag(b, drag, plant, wind_port, u.get_output_port(0))
    add_wrench_sum(b, plant, [port])
    return b.Build(), plant


def test_hover_in_a_constant_wind_drifts_with_the_wind():
    """Held at hover thrust, R stays I and m dv/dt = -D (v - w): v(t) = w (1 - e^{-d t/m})
    per axis, tending to the wind (terminal velocity relative to the air zero)."""
    w = np.array([3.0, -2.0, 0.0])
    d = np.array([0.8, 0.5, 0.3])
    diagram, plant = hover_diagram(Drag(rotor_drag=list(d)), w)
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    ResetIntegratorFromFlags(sim, "runge_kutta5", 1.0).set_target_accuracy(1e-9)
    T = 20.0
    sim.AdvanceTo(T)
    s = plant.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
    np.testing.assert_allclose(s[3:6], w * (1 - np.exp(-d * T / M)), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(s[0:3], w * (T - M / d * (1 - np.exp(-d * T / M))),
                               rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(plant.rotation_from_state(s), np.eye(3), atol=1e-12)
    # With quadratic drag too (and thrust scaling), the velocity tends to the wind.
    diagram, plant = hover_diagram(Drag(rotor_drag=list(d), thrust_scaled=True, cd=1.0,
                                        area=0.05), w)
    sim = Simulator(diagram)
    sim.AdvanceTo(40.0)
    s = plant.GetMyContextFromRoot(sim.get_context()).get_continuous_state_vector() \
        .CopyToVector()
    np.testing.assert_allclose(s[3:6], w, atol=1e-3 * np.linalg.norm(w))


@pytest.mark.parametrize("drag, wind", [
    (Drag(rotor_drag=[0.8, 0.5, 0.3]), None),
    (Drag(rotor_drag=[0.8, 0.5, 0.3], thrust_scaled=True, cd=1.0, area=0.05), [0.0, 0.0, 0.0]),
])
def test_linearize_at_hover_shows_the_drag_damping(drag, wind):
    """Still air (no wind block, or a WindSource of zero wind converted with the
    diagram): d(dv/dt)/dv = -D/m at hover; the quadratic term adds nothing there
    (smooth speed), and the thrust factor is 1."""
    diagram, plant = hover_diagram(drag, wind)
    ctx = diagram.CreateDefaultContext()
    lin = Linearize(diagram, ctx)
    A = lin.A()
    d = np.asarray(drag.rotor_drag)
    np.testing.assert_allclose(A[3:6, 3:6], -np.diag(d) / M, atol=1e-12)
    ev = np.linalg.eigvals(A)
    for lam in -d / M:
        assert np.min(np.abs(ev - lam)) < 1e-9


def test_drag_loads_from_yaml():
    from pydrake.common.yaml import yaml_load_typed
    d = yaml_load_typed(schema=Drag, data="{rotor_drag: [0.5, 0.5, 0.1], thrust_scaled: true, "
                        "body_areas: [0.01, 0.01, 0.03]}").check()
    assert d.uses_control() and d.body_areas == [0.01, 0.01, 0.03] and d.rho == 1.225
