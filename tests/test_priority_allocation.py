"""The quadrotor's priority allocation (``!Quadrotor {allocation: priority}``, issue 22
item 2; se3drake/blocks/vehicle/desaturation.py) against PX4's sequential
desaturation and the physics it promises.

PX4's reference here is a literal transcription of ``mixAirmodeDisabled`` and ``mixYaw``
of PX4-Autopilot's ``ControlAllocationSequentialDesaturation.cpp`` (commit 1bdcb161cead),
with its own columns of the inverse (not unit vectors) and its branches, and the yaw
margin set to 0 (the documented departure).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.symbolic import Expression, Variable

from se3drake.blocks.vehicle import desaturation as D
from se3drake.blocks.vehicle.actuator import Allocation, VehicleSignals
from se3drake.blocks.vehicle.quadrotor import Quadrotor
from se3drake.scenarios.tracking import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "diagrams" / "design" / "crazyflie_priority_allocation.yaml"
CRAZYFLIE = ROOT / "diagrams" / "vehicles" / "crazyflie.yaml"


def _crazyflie():
    """The Crazyflie's rotors, as the vehicle file gives them."""
    return load_scenario(ROOT / "diagrams" / "vehicles" / "hover_crazyflie.yaml").actuator


#: (name, model): the default 2 kg quadrotor and the Crazyflie's numbers.
VEHICLES = [("default", Quadrotor()), ("crazyflie", _crazyflie())]
IDS = [v[0] for v in VEHICLES]


# -- PX4, transcribed literally ----------------------------------------------------------


def px4_gain(v, x, lo, hi):
    """computeDesaturationGain."""
    k_min = k_max = 0.0
    for i in range(len(x)):
        if abs(v[i]) < 0.2 * np.max(np.abs(v)):      # weak effectiveness (normalised)
            continue
        if x[i] < lo:
            k = (lo - x[i]) / v[i]
            k_min, k_max = min(k_min, k), max(k_max, k)
        if x[i] > hi:
            k = (hi - x[i]) / v[i]
            k_min, k_max = min(k_min, k), max(k_max, k)
    return k_min + k_max


def px4_desaturate(x, v, lo, hi, increase_only=False):
    """desaturateActuators."""
    gain = px4_gain(v, x, lo, hi)
    if increase_only and gain < 0.0:
        return x
    x = x + gain * v
    gain = 0.5 * px4_gain(v, x, lo, hi)
    return x + gain * v


def px4_columns(q):
    """PX4's columns of the inverse for w = Omega_bar^2: d w / d(thrust_z = -u1), d w / d u2,
    d w / d u3, d w / d u4."""
    g, d, c = q.gamma, q.d, q.gamma / q.b
    return (-np.full(4, 0.25 / g), np.array([0.0, -1.0, 0.0, 1.0]) / (2 * d * g),
            np.array([1.0, 0.0, -1.0, 0.0]) / (2 * d * g),
            np.array([1.0, -1.0, 1.0, -1.0]) * c / (4 * g))


def px4_allocate(q, u, yaw_margin=0.0):
    """mixAirmodeDisabled + mixYaw + clipActuatorSetpoint, in Omega_bar^2."""
    top = q.max_motor_torque / q.b
    thrust_z, roll, pitch, yaw = px4_columns(q)
    x = -u[0] * thrust_z + u[1] * roll + u[2] * pitch
    x = px4_desaturate(x, thrust_z, 0.0, top, True)      # only reduce thrust
    x = px4_desaturate(x, roll, 0.0, top)
    x = px4_desaturate(x, pitch, 0.0, top)
    x = x + u[3] * yaw                                    # mix yaw independently
    x = px4_desaturate(x, yaw, 0.0, top + top * yaw_margin)
    x = px4_desaturate(x, thrust_z, 0.0, top, True)       # reduce thrust only
    return np.clip(x, 0.0, top)


# -- helpers ------------------------------------------------------------------------------
def mix(q, w):
    """u realised by steady rotor speeds squared w (the thesis's matrix, p. 21)."""
    g, b, d = q.gamma, q.b, q.d
    return np.array([g * w.sum(), d * g * (w[3] - w[1]), d * g * (w[0] - w[2]),
                     b * (w[0] - w[1] + w[2] - w[3])])


def shares(q, u):
    """(t, p, r, y) of the plain inversion, in Omega_bar^2."""
    g, d, c = q.gamma, q.d, q.gamma / q.b
    return u[0] / (4 * g), u[2] / (2 * d * g), u[1] / (2 * d * g), c * u[3] / (4 * g)


def band(q, u):
    t, p, r, _ = shares(q, u)
    return D.yaw_band(t, abs(p), abs(r), q.max_motor_torque / q.b)


def priority(q):
    return dataclasses.replace(q, allocation="priority").check()


def w_of(q, u):
    return np.array(q._speed_squared([float(x) for x in u])[0])


def random_u(q, rng):
    """A command around the rotors' range: u1 in [0, 4 f_max], torques of the order of
    what one rotor at full thrust gives about each axis."""
    f = q.gamma * q.max_motor_torque / q.b
    return np.array([rng.uniform(0.0, 4.0 * f), rng.normal() * q.d * f,
                     rng.normal() * q.d * f, rng.normal() * q.b / q.gamma * f])


def samples(q, rng, n, want):
    out = []
    while len(out) < n:
        u = random_u(q, rng)
        L, U = band(q, u)
        if want(u, L, U):
            out.append(u)
    return out


def raw_outside(q, u):
    t, p, r, y = shares(q, u)
    top = q.max_motor_torque / q.b
    raw = np.array([t + y + p, t - y - r, t + y - p, t - y + r])
    return np.any(raw < 0.0) or np.any(raw > top)


# -- unsaturated: identical to the clip --------------------------------------------------
@pytest.mark.parametrize("name,q", VEHICLES, ids=IDS)
def test_unsaturated_commands_are_the_clip_allocation_bit_for_bit(name, q):
    rng = np.random.default_rng(1)
    qp = priority(q)
    n = 0
    while n < 300:
        u = random_u(q, rng) * np.array([1.0, 0.3, 0.3, 0.3])
        if raw_outside(q, u):
            continue
        n += 1
        s = np.sqrt(w_of(q, u)) * rng.uniform(0.8, 1.2, 4)     # rotors off their setpoint
        a, fa = q.allocate(u, s, None)
        b, fb = qp.allocate(u, s, None)
        assert np.array_equal(a, b) and np.array_equal(fa, fb)
        assert np.array_equal(qp.equilibrium_state(u), q.equilibrium_state(u))
        np.testing.assert_allclose(qp.allocated_control(u), u, rtol=1e-12,
                                   atol=1e-12 * u[0])


# -- saturated, yaw alone fixes it -------------------------------------------------------
@pytest.mark.parametrize("name,q", VEHICLES, ids=IDS)
def test_saturated_rotor_keeps_thrust_and_roll_pitch_and_gives_up_yaw(name, q):
    """Where some yaw realises (u1, u2, u3) but the demanded one does not: u1, u2, u3 are
    kept exactly (to round-off), the yaw is the feasible one nearest the demand (a rotor
    sits at a limit; any yaw closer to the demand puts a rotor outside), while the clip
    allocation changes the thrust or turns the roll/pitch torque."""
    rng = np.random.default_rng(2)
    qp = priority(q)
    top = q.max_motor_torque / q.b
    c = q.gamma / q.b
    clip_changed = 0
    for u in samples(q, rng, 300, lambda u, L, U: L <= U and raw_outside(q, u)):
        w = w_of(qp, u)
        got = mix(q, w)
        assert np.all(w >= 0.0) and np.all(w <= top)
        np.testing.assert_allclose(got[:3], u[:3], rtol=1e-12, atol=1e-12 * u[0])
        # yaw given up, towards the band [L, U] of feasible yaws, and only so far
        L, U = band(q, u)
        y_kept = c * got[3] / (4 * q.gamma)
        np.testing.assert_allclose(y_kept, min(max(shares(q, u)[3], L), U),
                                   rtol=1e-9, atol=1e-9 * top)
        assert abs(got[3] - u[3]) > 0.0
        assert np.isclose(w.min(), 0.0, atol=1e-9 * top) or np.isclose(w.max(), top,
                                                                        rtol=1e-9)
        closer = u.copy()
        closer[3] = got[3] + 1e-6 * (u[3] - got[3])
        t, p, r, y = shares(q, closer)
        raw = np.array([t + y + p, t - y - r, t + y - p, t - y + r])
        assert raw.min() < 0.0 or raw.max() > top
        clipped = q.allocated_control(u)
        if not np.allclose(clipped[:3], u[:3], rtol=1e-6, atol=1e-9 * u[0]):
            clip_changed += 1
    assert clip_changed == 300       # the clip never keeps all three at these states


@pytest.mark.parametrize("name,q", VEHICLES, ids=IDS)
def test_equals_px4_wherever_the_zero_yaw_mix_is_feasible(name, q):
    """0 in the band: PX4's thrust/roll/pitch stages do nothing and its yaw stage clips
    the yaw; the allocation is PX4's exactly (saturated or not)."""
    rng = np.random.default_rng(3)
    qp = priority(q)
    top = q.max_motor_torque / q.b
    for u in samples(q, rng, 300, lambda u, L, U: L <= 0.0 <= U):
        np.testing.assert_allclose(w_of(qp, u), px4_allocate(q, u), rtol=0,
                                   atol=1e-12 * top)


# -- saturated, yaw alone cannot fix it ----------------------------------------------------
@pytest.mark.parametrize("name,q", VEHICLES, ids=IDS)
def test_when_no_yaw_fixes_it_thrust_is_reduced_then_roll_pitch_as_px4_orders(name, q):
    """At half the full collective thrust the band's midpoint, the baseline, is PX4's
    zero yaw, so the allocation is PX4's (its order: only reduce thrust, then roll, then
    pitch, then the yaw left).  Elsewhere with the band empty: every rotor in range,
    the thrust never raised, roll and pitch shrunk (never reversed) to what their pair
    can give about its centre, the yaw given up."""
    rng = np.random.default_rng(4)
    qp = priority(q)
    top = q.max_motor_torque / q.b
    f = q.gamma * top
    tested = 0
    while tested < 100:
        u = random_u(q, rng) * np.array([0.0, 3.0, 3.0, 1.0]) + np.array([2.0 * f, 0, 0, 0])
        L, U = band(q, u)
        if L <= U:
            continue
        tested += 1
        assert abs(L + U) < 1e-12 * top          # the midpoint: PX4's zero yaw
        np.testing.assert_allclose(w_of(qp, u), px4_allocate(q, u), rtol=0,
                                   atol=1e-12 * top)
    for u in samples(q, rng, 300, lambda u, L, U: L > U):
        w = w_of(qp, u)
        got = mix(q, w)
        assert np.all(w >= 0.0) and np.all(w <= top)
        assert got[0] <= u[0] * (1 + 1e-12)
        for j in (1, 2):
            assert got[j] * u[j] >= 0.0 and abs(got[j]) <= abs(u[j]) * (1 + 1e-12)
        # a pair whose torque was cut sits at a limit (its room is used up)
        for j, (i, k) in ((1, (1, 3)), (2, (0, 2))):
            if abs(got[j]) < abs(u[j]) * (1 - 1e-9):
                assert min(w[i], w[k]) < 1e-9 * top or max(w[i], w[k]) > top * (1 - 1e-9)


def test_closed_forms_are_px4s_two_passes():
    """yaw_stage, thrust_stage and pair_stage against desaturateActuators on random
    rotor sets, feasible, one-sided and two-sided."""
    rng = np.random.default_rng(5)
    hi = 1.0
    yaw = np.array([1.0, -1.0, 1.0, -1.0])
    thrust = -np.ones(4)
    pitch = np.array([1.0, 0.0, -1.0, 0.0])
    for _ in range(2000):
        t, p, r, y = rng.uniform(-0.2, 1.2), *rng.normal(0.0, 0.5, 3)
        x = np.array([t + y + p, t - y - r, t + y - p, t - y + r])
        # yaw: along (1, -1, 1, -1) only y moves
        L, U = D.yaw_band(t, abs(p), abs(r), hi)
        want = px4_desaturate(x, yaw, 0.0, hi)
        y1 = D.yaw_stage(y, L, U)
        np.testing.assert_allclose([t + y1 + p, t - y1 - r, t + y1 - p, t - y1 + r], want,
                                   atol=1e-12)
        # thrust, reduce only: only t moves
        a = x - t
        t1 = D.thrust_stage(t, a.max(), a.min(), hi)
        np.testing.assert_allclose(t1 + a, px4_desaturate(x, thrust, 0.0, hi, True),
                                   atol=1e-12)
        # pitch pair (rotors 1, 3) about its centre t + y: only p moves
        p1 = D.pair_stage(p, t + y, hi)
        np.testing.assert_allclose([t + y + p1, t - y - r, t + y - p1, t - y + r],
                                   px4_desaturate(x, pitch, 0.0, hi), atol=1e-12)


@pytest.mark.parametrize("name,q", VEHICLES, ids=IDS)
def test_priority_is_continuous_in_the_command(name, q):
    """No jump at the edge of the band (PX4's zero-yaw baseline would jump there)."""
    rng = np.random.default_rng(6)
    qp = priority(q)
    top = q.max_motor_torque / q.b
    for _ in range(300):
        u = random_u(q, rng)
        du = rng.normal(size=4) * 1e-7 * np.abs(random_u(q, rng))
        assert np.max(np.abs(w_of(qp, u + du) - w_of(qp, u))) < 1e-4 * top


def test_without_an_upper_limit_only_negative_thrusts_are_desaturated():
    """max_motor_torque: .inf (allowed): the priority stages stay finite and keep u1,
    u2, u3 while some yaw keeps every rotor thrust >= 0."""
    q = priority(Quadrotor(max_motor_torque=math.inf))
    for u in ([20.0, 0.3, 0.2, 0.5], [5.0, 0.5, -0.4, 0.2]):
        got = q.allocated_control(u)
        assert np.all(np.isfinite(got)) and np.all(w_of(q, u) >= 0.0)
        np.testing.assert_allclose(got[:3], u[:3], rtol=1e-12)
        assert abs(got[3]) < abs(u[3])


# -- scalar types -----------------------------------------------------------------------
def _alloc_outputs(system, z):
    ctx = system.CreateDefaultContext()
    system.GetInputPort("control").FixValue(ctx, z[0:4])
    system.GetInputPort("actuator_state").FixValue(ctx, z[4:8])
    system.GetInputPort("translational_state").FixValue(ctx, z[8:14])
    system.GetInputPort("rotational_state").FixValue(ctx, z[14:26])
    return np.concatenate([np.asarray(system.GetOutputPort("command").Eval(ctx)),
                           np.asarray(system.GetOutputPort("clipped").Eval(ctx))])


@pytest.mark.parametrize("saturated", [False, True], ids=["inside", "saturated"])
def test_allocation_block_converts_to_autodiff_and_symbolic(saturated):
    """The Allocation block with the priority model: AutoDiffXd gives the float values
    and gradients equal to central differences; the symbolic outputs evaluate to the
    float values (at a saturated command and at one inside the limits)."""
    q = priority(_crazyflie())
    u = np.array([0.40, 1.0e-3, -4.0e-4, 3.0e-4]) if saturated else \
        np.array([0.27, 2.0e-4, -1.0e-4, 5.0e-5])
    assert raw_outside(q, u) == saturated
    s = np.sqrt(w_of(q, u)) * np.array([0.97, 1.02, 1.0, 0.99]) + 30.0   # off any kink
    z0 = np.concatenate([u, s, np.zeros(6), np.eye(3).reshape(9), np.zeros(3)])
    system = Allocation(q)
    y = _alloc_outputs(system, z0)
    ad = system.ToAutoDiffXd()
    y_ad = _alloc_outputs(ad, InitializeAutoDiff(z0).reshape(-1))
    np.testing.assert_allclose(ExtractValue(y_ad).reshape(-1), y, rtol=1e-12, atol=0)
    grad = ExtractGradient(y_ad)
    h = 1e-9 * np.maximum(np.abs(z0), 1e-3)
    fd = np.column_stack([(_alloc_outputs(system, z0 + hi * e)
                           - _alloc_outputs(system, z0 - hi * e)) / (2 * hi)
                          for hi, e in zip(h, np.eye(len(z0)))])
    for k in range(4):                       # the commands (the flags are piecewise constant)
        scale = max(np.max(np.abs(fd[k])), 1e-30)
        assert np.max(np.abs(grad[k] - fd[k])) < 1e-5 * scale, k
    sym = system.ToSymbolic()
    zs = [Variable(f"z{i}") for i in range(len(z0))]
    y_sym = _alloc_outputs(sym, np.array([Expression(v) for v in zs]))
    env = dict(zip(zs, z0))
    np.testing.assert_allclose([e.Evaluate(env) for e in y_sym], y, rtol=1e-12, atol=1e-18)
    assert all(len(e.GetVariables()) > 0 for e in y_sym[:4])


# -- the YAML key, the shipped scenario, the summary ------------------------------------
def test_bad_allocation_is_refused_naming_the_key():
    with pytest.raises(ValueError, match="allocation"):
        Quadrotor(allocation="fastest").check()
    with pytest.raises(ValueError, match="allocation"):
        Quadrotor(allocation=None).check()


def test_shipped_scenario_is_the_crazyflie_with_priority_allocation():
    """The design scenario writes its actuator out (a scenario's actuator replaces the
    vehicle file's whole): every number is the Crazyflie file's, only ``allocation``
    differs."""
    sc = load_scenario(SHIPPED)
    vehicle = load_scenario(ROOT / "diagrams" / "vehicles" / "hover_crazyflie.yaml")
    assert isinstance(sc.actuator, Quadrotor) and sc.actuator.allocation == "priority"
    assert dataclasses.replace(sc.actuator, allocation="clip") == vehicle.actuator
    assert sc.vehicle.mass == vehicle.vehicle.mass
    np.testing.assert_array_equal(sc.initial.attitude, np.diag([1.0, -1.0, -1.0]))
    # Figure 5.2's translational law: |T_d| <= m sqrt(2 M2^2 + (g + M2)^2), at the rotors'
    # total steady thrust within 2 %
    M2 = np.asarray(sc.translational.M2, float)
    bound = sc.vehicle.mass * math.sqrt(M2[0] ** 2 + M2[1] ** 2 + (sc.vehicle.gravity + M2[2]) ** 2)
    full = 4.0 * sc.actuator.gamma * sc.actuator.max_motor_torque / sc.actuator.b
    assert 0.98 * full < bound < full


def test_saturation_summary_integrates_what_the_allocation_drops():
    """time_saturated_s holds each flag until the next sample; the torque lost is the
    trapezoidal integral of |tau_d - tau_allocated| (here a clip model at a state it
    cannot realise, held for 0.5 s)."""
    q = _crazyflie()
    u_sat = np.array([0.44, 1.0e-3, 0.0, 0.0])
    lost = u_sat - q.allocated_control(u_sat)
    assert np.linalg.norm(lost[1:]) > 0.0
    t = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    u = np.array([u_sat, u_sat, u_sat, [0.27, 0, 0, 0], [0.27, 0, 0, 0]])
    flags = np.array([[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]])
    s = D.saturation_summary(q, t, u, flags)
    assert s["time_saturated_s"] == pytest.approx(0.75)
    assert s["time_allocation_saturated_s"] == pytest.approx(0.75)
    n = np.linalg.norm(lost[1:])
    assert s["torque_lost_Nms"] == pytest.approx(0.5 * n + 0.25 * n / 2)
    assert s["max_torque_lost_Nm"] == pytest.approx(n)
    assert s["torque_lost_by_axis_Nms"]["u2"] == pytest.approx(0.625 * abs(lost[1]))
    assert s["thrust_lost_Ns"] == pytest.approx(0.625 * abs(lost[0]))
    assert s["allocation"] == "clip"


def test_summary_of_a_saturated_run_reports_time_and_torque(tmp_path):
    """The shipped scenario, 1 s (the flip): both allocations saturate; the priority
    allocation drops no roll/pitch torque while some yaw can realise it."""
    from se3drake.run.simulate import run
    from se3drake.run.summary import summarize
    sc = load_scenario(SHIPPED)
    out = {}
    for a in ("clip", "priority"):
        sc_a = dataclasses.replace(sc, actuator=dataclasses.replace(sc.actuator, allocation=a))
        out[a] = summarize(run(sc_a, duration=1.0, progress=False, backend="diagram"))
    for a, s in out.items():
        assert s["allocation"] == a
        assert s["time_saturated_s"] > 0.0 and s["time_allocation_saturated_s"] > 0.0
        assert s["torque_lost_Nms"] > 0.0
        assert set(s["torque_lost_by_axis_Nms"]) == {"u2", "u3", "u4"}
    by = out["priority"]["torque_lost_by_axis_Nms"]
    assert by["u4"] > by["u2"] + by["u3"]     # yaw gives first
