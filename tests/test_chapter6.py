"""Chapter 6: the coaxial helicopter's model, its Euler-angle controller and its laws.

Each test checks a physical or mathematical identity rebuilt in
se3drake/blocks/vehicle/coaxial_helicopter.py and se3drake/blocks/control/euler_attitude.py, including the places
where the transcript's formulas are wrong.
"""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.analysis import Simulator

from se3drake.core import jets
from se3drake.blocks.vehicle.actuator import Actuator, Allocation, VehicleSignals, actuated_vehicle
from se3drake.blocks.vehicle.coaxial_helicopter import CoaxialHelicopter, hover_motor_torque
from se3drake.blocks.control.euler_attitude import (EulerExtraction, EulerTracker,
                                                    euler_from_rotation, euler_rate_matrix_dot)
from se3drake.core.geometry import (E3, STANDARD_GRAVITY, cross, euler_rate_matrix,
                                    euler_rate_matrix_inverse, euler_to_rotation, hat)
from se3drake.scenarios.tracking import load_scenario
from se3drake.blocks.control.systems import AttitudeExtractor, AttitudeTracker
from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant

RNG = np.random.default_rng(6)
J6 = np.array([[33e-4, -7e-6, 1e-5], [-7e-6, 34e-4, 7e-6], [1e-5, 7e-6, 183e-5]])
M = 2.5306
HIL = "diagrams/thesis/fig6_3_coaxial_hil.yaml"
SELF = "diagrams/thesis/fig6_3_coaxial_self_consistent.yaml"


def _thrust(n=1):
    """Random thrust vectors pointing up (T3 < 0) with moderate tilt."""
    T = np.column_stack([RNG.uniform(-8, 8, n), RNG.uniform(-8, 8, n),
                         -RNG.uniform(15, 35, n)])
    return T


def _veh(R=np.eye(3), Omega=np.zeros(3)):
    return VehicleSignals(np.zeros(3), np.zeros(3), R, np.asarray(Omega, dtype=float))


# ------------------------------------------------------------------------ extraction
def test_extraction_realises_the_thrust_and_the_printed_roll_sign_does_not():
    for T in _thrust(20):
        for yaw in (0.0, 0.7):
            Phi = EulerExtraction(yaw=yaw).reference((T, 0 * T, 0 * T))[1]
            R = euler_to_rotation(Phi)
            assert np.allclose(-np.linalg.norm(T) * R @ E3, T, atol=1e-9)
            assert abs(Phi[2] - yaw) < 1e-12
        Phi_p = EulerExtraction(sign="printed").reference((T, 0 * T, 0 * T))[1]
        R_p = euler_to_rotation(Phi_p)
        # the printed arcsin(-e2.T/|T|) tilts the roll the wrong way: it realises the
        # thrust mirrored in y
        assert np.allclose(-np.linalg.norm(T) * R_p @ E3, T * np.array([1, -1, 1]), atol=1e-9)


def test_extraction_jets_are_the_time_derivatives():
    """Phibar'(t), Phibar''(t) from the jets equal differences of Phibar along T(t)."""
    T0, T1, T2 = _thrust()[0], RNG.normal(size=3), RNG.normal(size=3)
    ex = EulerExtraction(yaw=0.3)

    def Tt(t):
        return (T0 + t * T1 + 0.5 * t * t * T2, T1 + t * T2, T2)

    P = ex.reference(Tt(0.0))
    h = 1e-4
    p_plus, p_minus = ex.reference(Tt(h))[1], ex.reference(Tt(-h))[1]
    assert np.allclose(P[2], (p_plus - p_minus) / (2 * h), atol=1e-6)
    assert np.allclose(P[3], (p_plus - 2 * P[1] + p_minus) / h ** 2, atol=1e-4)


def test_euler_rate_matrix_dot_is_the_derivative():
    Phi, dPhi = RNG.uniform(-0.6, 0.6, 3), RNG.normal(size=3)
    h = 1e-6
    fd = (euler_rate_matrix(Phi + h * dPhi) - euler_rate_matrix(Phi - h * dPhi)) / (2 * h)
    assert np.allclose(euler_rate_matrix_dot(Phi, dPhi), fd, atol=1e-8)


# ------------------------------------------------------------------------ controller
def test_lyapunov_derivative_is_minus_K4_rate_error_squared():
    """Along J dOmega/dt = tau - Omega x J Omega, dV/dt = -K4 |Omega - Omegabar|^2
    (Section 6.1's design), with dOmegabar/dt by a difference of Y(Phi(t)) dPhibar(t)."""
    law = EulerTracker(K3=0.017, K4=0.02)
    for _ in range(10):
        Phi = RNG.uniform(-0.5, 0.5, 3)
        Omega = RNG.normal(size=3)
        Pb, Pb1, Pb2 = RNG.uniform(-0.5, 0.5, 3), RNG.normal(size=3), RNG.normal(size=3)
        R = euler_to_rotation(Phi)
        _, tau = law.control((20.0, Pb, Pb1, Pb2), R, Omega, J6)
        dOmega = np.linalg.solve(J6, tau - cross(Omega, J6 @ Omega))
        dPhi = euler_rate_matrix_inverse(Phi) @ Omega
        Wb = euler_rate_matrix(Phi) @ Pb1
        h = 1e-6

        def Wbar(t):
            return euler_rate_matrix(Phi + t * dPhi) @ (Pb1 + t * Pb2)

        dWb = (Wbar(h) - Wbar(-h)) / (2 * h)
        e, eW = Phi - Pb, Omega - Wb
        dV = law.K3 * e @ (dPhi - Pb1) + eW @ J6 @ (dOmega - dWb)
        assert dV == pytest.approx(-law.K4 * eW @ eW, rel=1e-6, abs=1e-9)


def test_euler_from_rotation_inverts_euler_to_rotation():
    for _ in range(20):
        Phi = np.array([RNG.uniform(-3, 3), RNG.uniform(-1.5, 1.5), RNG.uniform(-3, 3)])
        assert np.allclose(euler_from_rotation(euler_to_rotation(Phi)), Phi, atol=1e-9)


def test_euler_gain_check():
    with pytest.raises(ValueError, match="K3"):
        EulerTracker(K3=-1.0).check()
    with pytest.raises(ValueError, match="sign"):
        EulerExtraction(sign="other").check()


# ------------------------------------------------------------------------ the vehicle
def test_moving_mass_torque_is_the_moment_of_the_thrust_about_the_shifted_centre():
    """u2, u3 = moment of F = -u1 e3 at the hub about c = (m/M) r (the text's reading);
    +r_y rolls (+u2), +r_x pitches nose down (-u3).  The printed matrix swaps them."""
    heli = CoaxialHelicopter().check()
    s = heli.equilibrium_state(np.array([M * STANDARD_GRAVITY, 0, 0, 0]))
    for rx, ry in ((0.003, 0.0), (0.0, 0.003), (-0.002, 0.001)):
        u, f, tau = heli.wrench(np.array([rx, ry, 7.0, 7.0]), s, _veh())
        c = heli.moving_mass / heli.total_mass * np.array([rx, ry, 0.0])
        hub = np.array([0.0, 0.0, -0.3])
        moment = cross(hub - c, -u[0] * E3)
        assert np.allclose(u[1:3], moment[0:2], atol=1e-12)
        assert np.allclose(f, 0) and np.allclose(tau, 0)
    u, _, _ = heli.wrench(np.array([0.0, 0.003, 7.0, 7.0]), s, _veh())
    assert u[1] > 0 and abs(u[2]) < 1e-15


def test_rotor_constants_give_six_to_eight_newton_metres_at_hover():
    heli = CoaxialHelicopter()
    tt, tb = hover_motor_torque(heli)
    assert 6.0 <= tt <= 8.0 and 6.0 <= tb <= 8.0
    wt, wb = heli.rotor_speeds(M * STANDARD_GRAVITY, 0.0)
    # f = c tau with c = gamma / b (Section 2.2's steady state)
    c = heli.thrust_coefficient / heli.drag_coefficient
    assert heli.thrust_coefficient * wt ** 2 == pytest.approx(c * tt)


@pytest.mark.parametrize("law, gain", [("self_consistent", 1.0), ("printed", 0.5 / 2.5306)])
def test_allocation_then_vehicle_gives_u_in_steady_state(law, gain):
    """Self-consistent law: the vehicle applies the torque asked; printed law: only
    (m/M) of the roll and pitch torque (the missing mass ratio)."""
    heli = CoaxialHelicopter(moving_mass_law=law).check()
    for _ in range(10):
        u_d = np.array([RNG.uniform(20, 30), *RNG.uniform(-0.01, 0.01, 2), RNG.uniform(-0.5, 0.5)])
        s = heli.equilibrium_state(u_d)
        cmd, clipped = heli.allocate(u_d, s, _veh())
        assert not clipped.any()
        u, _, _ = heli.wrench(cmd, s, _veh())
        assert np.allclose(u, u_d * np.array([1, gain, gain, 1]), rtol=1e-10, atol=1e-12)
        assert np.allclose(heli.derivatives(cmd, s, _veh()), 0, atol=1e-6)


def test_clipping_is_reported():
    heli = CoaxialHelicopter(max_displacement=0.001)
    u_d = np.array([25.0, 0.05, 0.0, 0.0])     # asks r_y = 5 mm
    cmd, clipped = heli.allocate(u_d, heli.equilibrium_state(u_d), _veh())
    assert cmd[1] == pytest.approx(0.001) and clipped[1] == 1.0 and clipped[0] == 0.0


def test_rotor_gyroscopic_torque_and_reaction_force():
    heli = CoaxialHelicopter(rotor_gyroscopic=True, reaction_force=True)
    s = heli.equilibrium_state(np.array([25.0, 0, 0, 0.3]))
    s[2:4] = 0.0
    Omega = np.array([0.2, -0.1, 0.05])
    cmd = np.array([0.002, 0.0, 7.0, 7.0])
    u, f, tau = heli.wrench(cmd, s, _veh(Omega=Omega))
    h = heli.rotor_inertia * (s[0] - s[1]) * E3
    a = heli.servo_frequency ** 2 * 0.002                  # servo acceleration at rest
    F = np.array([-heli.moving_mass * a, 0.0, 0.0])
    lever = np.array([0.0, 0.0, heli.mass_plane_offset])
    assert np.allclose(tau, -cross(Omega, h) + cross(lever, F), atol=1e-12)
    assert np.allclose(f, 0)                                # internal force


def test_coaxial_systems_convert_to_autodiff():
    heli = CoaxialHelicopter(rotor_gyroscopic=True, reaction_force=True)
    for system in (Actuator(heli), Allocation(heli), AttitudeExtractor(EulerExtraction()),
                   AttitudeTracker(EulerTracker(), J6)):
        ad = system.ToAutoDiffXd()
        ctx, ctx_ad = system.CreateDefaultContext(), ad.CreateDefaultContext()
        for i in range(system.num_input_ports()):
            n = system.get_input_port(i).size()
            val = RNG.normal(size=n)
            if system.get_input_port(i).get_name() == "tx_jet":
                val[0:3] = _thrust()[0]
            if system.get_input_port(i).get_name() == "rotational_state":
                val[0:9] = euler_to_rotation(RNG.uniform(-0.3, 0.3, 3)).reshape(9)
            if system.get_input_port(i).get_name() == "control":
                val[0] = 25.0
            if system.get_input_port(i).get_name() == "attitude_reference":
                val[0] = 25.0
            if system.get_input_port(i).get_name() == "actuator_state":
                val[0:2] = 200.0
            system.get_input_port(i).FixValue(ctx, val)
            ad.get_input_port(i).FixValue(ctx_ad, [AutoDiffXd(v) for v in val])
        if ctx.num_continuous_states():
            x0 = RNG.normal(size=ctx.num_continuous_states())
            x0[0:2] = 200.0
            ctx.SetContinuousState(x0)
            ctx_ad.SetContinuousState([AutoDiffXd(v) for v in x0])
        for j in range(system.num_output_ports()):
            y = system.get_output_port(j).Eval(ctx)
            y_ad = ad.get_output_port(j).Eval(ctx_ad)
            assert np.allclose(y, [v.value() for v in y_ad], atol=1e-12)


def test_one_block_vehicle_hovers_with_rotor_speeds_at_equilibrium():
    """plant + actuator as one Diagram: at the hover command the vehicle stays put."""
    heli = CoaxialHelicopter()
    plant = VehiclePlant(mass=M, inertia=J6, representation="euler")
    block = actuated_vehicle(plant, heli)
    u0 = np.array([M * STANDARD_GRAVITY, 0, 0, 0])
    s0 = heli.equilibrium_state(u0)
    cmd, _ = heli.allocate(u0, s0, _veh())
    sim = Simulator(block)
    ctx = sim.get_mutable_context()
    block.get_input_port(block.GetInputPort("command").get_index()).FixValue(ctx, cmd)
    block.actuator.set_actuator_state(block.actuator.GetMyContextFromRoot(ctx), s0)
    sim.AdvanceTo(1.0)
    x = block.GetOutputPort("translational_state").Eval(ctx)
    assert np.linalg.norm(x) < 1e-7        # round-off of sqrt in the rotor speeds
    assert np.allclose(block.GetOutputPort("actuator_state").Eval(ctx), s0, rtol=1e-6)


def test_chapter6_scenarios_load_and_differ_only_in_the_moving_mass_law():
    """Same vehicle, gains and delay; only the moving-mass law (and the run length and
    integrator: the unstable run is short) differ."""
    a, b = load_scenario(HIL), load_scenario(SELF)
    assert a.actuator.moving_mass_law == "printed"
    assert b.actuator.moving_mass_law == "self_consistent"
    assert a.sample_and_hold.period == 0.03 and a.sample_and_hold.delay == 0.2
    assert a.sample_and_hold.channels == ["rx", "ry"]
    assert a.vehicle.mass == pytest.approx(2.0306 + 0.5)
    assert a.target_position == [-5.0, -5.0, -5.0]
    a.actuator.moving_mass_law = b.actuator.moving_mass_law
    a.name, a.description, a.simulation = b.name, b.description, b.simulation
    from se3drake.scenarios.tracking import dump_scenario
    assert dump_scenario(a) == dump_scenario(b)


def test_short_coaxial_run_logs_the_actuator_columns(tmp_path):
    from se3drake.run.simulate import run
    from se3drake.reports.run_outputs import write_outputs
    sc = load_scenario(HIL)
    res = run(sc, duration=2.0, progress=False)
    summary = write_outputs(res, tmp_path, plots=True)
    header = (tmp_path / "trajectory.csv").read_text().splitlines()[0].split(",")
    for col in ("rx", "ry", "rx_cmd", "ry_cmd", "tau_t", "tau_b", "Omega_t", "Omega_b"):
        assert col in header
    data = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    col = {c: data[:, i] for i, c in enumerate(header)}
    # the moving mass follows its command 0.2 s late: zero (hover) until the delay elapses
    assert np.all(col["ry"][col["t"] < 0.2 - 1e-9] == 0.0)
    assert np.abs(col["ry_cmd"]).max() > 0
    # rotor torques near the hover value, rotor speeds logged
    assert 6.0 < np.median(col["tau_t"]) < 8.5
    assert np.all(col["Omega_t"] > 150)
    assert "moving_mass.png" in summary["files"] and "actuator_states.png" in summary["files"]
    # climbing towards x3 = -5: the vehicle rises (z down)
    assert col["x3"][-1] < -0.1
