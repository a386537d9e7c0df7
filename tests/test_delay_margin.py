"""Sampled-data loops and the delay margin (se3drake/studies/delay_margin.py)."""

import copy
import json
import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LinearSystem

from se3drake.studies import delay_margin as dm
from se3drake.studies import sampled_data
from se3drake.studies import delay_margin_open_loop
from se3drake.studies import delay_margin_simulation
from se3drake.blocks.sample_and_hold import SampleAndHold, SampleAndHoldDelay, delay_split
from se3drake.scenarios.tracking import figure_5_2

ROOT = Path(__file__).resolve().parent.parent


# ----------------------------------------------------------------------------------------
# The discretisation on loops solvable by hand
# ----------------------------------------------------------------------------------------

def _scalar_open_loop(a, b, k):
    """dx/dt = -a x + b w, opened at the hold: input w, output y = -k x (the sampled
    feedback), as a Drake diagram; Linearize gives (A, B, C, D) = (-a, b, -k, 0)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(LinearSystem([[-a]], [[b]], [[-k]], [[0.0]]))
    builder.ExportInput(plant.get_input_port(), "hold_output")
    builder.ExportOutput(plant.get_output_port(), "hold_input")
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    diagram.GetInputPort("hold_output").FixValue(ctx, [0.0])
    return delay_margin_open_loop.linearize_ports(diagram, ctx, "hold_output", "hold_input")


def _closed_form_roots(a, b, k, h, d):
    """Roots of z^{q+1} (z - Phi(h)) + k (Gamma(h-r) z + Phi(h-r) Gamma(r)), derived by
    hand from x_{k+1} = Phi(h) x_k + Gamma(h-r) w_{k-q} + Phi(h-r) Gamma(r) w_{k-1-q}."""
    q, r = delay_split(h, d)
    phi = lambda t: math.exp(-a * t)                       # noqa: E731
    gam = lambda t: b * (1.0 - math.exp(-a * t)) / a        # noqa: E731
    coeffs = np.zeros(q + 3)
    coeffs[0], coeffs[1] = 1.0, -phi(h)                     # z^{q+2} - phi z^{q+1}
    coeffs[-2] += k * gam(h - r)
    coeffs[-1] += k * phi(h - r) * gam(r)
    return np.roots(coeffs)


def _match_error(a, b):
    """Largest distance of a greedy matching of two multisets of complex numbers."""
    a, b = list(a), list(b)
    assert len(a) == len(b), (len(a), len(b))
    worst = 0.0
    for z in a:
        j = int(np.argmin([abs(z - w) for w in b]))
        worst = max(worst, abs(z - b[j]))
        b.pop(j)
    return worst


def _same_multiset(a, b, tol):
    err = _match_error(a, b)
    assert err < tol, err


@pytest.mark.parametrize("d", [0.0, 0.013, 0.05, 0.1, 0.137, 0.3])
def test_scalar_loop_matches_closed_form(d):
    a, b, k, h = 2.0, 3.0, 1.5, 0.05
    A, B, C, D = _scalar_open_loop(a, b, k)
    assert np.allclose([A[0, 0], B[0, 0], C[0, 0], D[0, 0]], [-a, b, -k, 0.0])
    M, q, r = sampled_data.sampled_data_matrix(A, B, C, D, h, d)
    assert M.shape == (2 + q, 2 + q)
    _same_multiset(np.linalg.eigvals(M), _closed_form_roots(a, b, k, h, d), 1e-6)


def test_zero_delay_is_plain_zoh():
    """d = 0: the loop x_{k+1} = (Phi + Gamma C) x_k of a plain zero-order hold, with
    (Phi, Gamma) from Drake's DiscreteTimeApproximation of (A, B)."""
    from pydrake.systems.analysis import DiscreteTimeApproximation
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4)) - 2.0 * np.eye(4)
    B = rng.normal(size=(4, 2))
    C = rng.normal(size=(2, 4))
    h = 0.07
    M, q, r = sampled_data.sampled_data_matrix(A, B, C, np.zeros((2, 2)), h, 0.0)
    assert (q, r) == (0, 0.0)
    d = DiscreteTimeApproximation(LinearSystem(A, B, C, np.zeros((2, 2))), h)
    ref = np.linalg.eigvals(d.A() + d.B() @ C)
    lam = np.linalg.eigvals(M)
    nonzero = lam[np.abs(lam) > 1e-9]
    assert np.sum(np.abs(lam) <= 1e-9) == 2          # the unused buffer slot
    _same_multiset(nonzero, ref, 1e-10)


def test_drake_zoh_equals_matrix_exponential():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 6))
    B = rng.normal(size=(6, 3))
    for tau in (1e-4, 0.013, 0.3, 1.7):
        P1, G1 = sampled_data.zoh(A, B, tau)
        P2, G2 = sampled_data.zoh_expm(A, B, tau)
        assert np.allclose(P1, P2, rtol=1e-10, atol=1e-12)
        assert np.allclose(G1, G2, rtol=1e-10, atol=1e-12)
    # expm itself on a rotation generator: exp(S(w) t) is the rotation by |w| t
    from se3drake.core.geometry import hat, so3_exp
    w = np.array([0.3, -1.2, 2.0])
    assert np.allclose(sampled_data.expm(hat(w) * 2.5), so3_exp(2.5 * w), atol=1e-12)


def _simulate_hold_loop(A, B, C, D, h, d, x0, periods):
    """The real loop: LinearSystem (A, B, C, D) with its output fed back through a
    SampleAndHoldDelay (output 0 before the first delayed sample); x at k h."""
    n, m = B.shape
    builder = DiagramBuilder()
    plant = builder.AddSystem(LinearSystem(A, B, C, D))
    hold = builder.AddSystem(SampleAndHoldDelay(m, h, d))
    builder.Connect(plant.get_output_port(), hold.get_input_port(0))
    builder.Connect(hold.get_output_port(0), plant.get_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    integ = sim.get_mutable_integrator()
    integ.set_target_accuracy(1e-12)
    integ.set_maximum_step_size(h / 20)
    ctx = sim.get_mutable_context()
    plant.GetMyContextFromRoot(ctx).SetContinuousState(x0)
    sim.Initialize()
    xs = [np.array(x0, dtype=float)]
    for k in range(1, periods + 1):
        sim.AdvanceTo(k * h)
        xs.append(plant.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector())
    return np.array(xs)


@pytest.mark.parametrize("d", [0.0, 0.02, 0.05, 0.08, 0.1234])
def test_one_period_map_reproduces_the_simulated_block(d):
    """The derivation against Drake's simulation of the real SampleAndHoldDelay, with
    a direct feedthrough D != 0 (the sample reads w just before the update)."""
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[-2.0, -0.7]])
    D = np.array([[0.3]])
    h = 0.04
    x0 = np.array([1.0, -0.5])
    M, q, r = sampled_data.sampled_data_matrix(A, B, C, D, h, d)
    z = np.concatenate([x0, np.zeros(q + 1)])        # the block starts with zeros
    pred = [x0]
    for _ in range(40):
        z = M @ z
        pred.append(z[:2])
    sim = _simulate_hold_loop(A, B, C, D, h, d, x0, 40)
    assert np.max(np.abs(sim - np.array(pred))) < 1e-7
    assert np.ptp(sim[:, 0]) > 0.5                     # it moved


def test_spectral_radius_is_continuous_across_delay_split():
    """At r -> h the map tends to the one with q + 1, r = 0 (module doc, 3)."""
    A, B, C, D = _scalar_open_loop(1.0, 2.0, 3.0)
    h = 0.1
    for q in (0, 2):
        rho_left = sampled_data.spectrum(sampled_data.sampled_data_matrix(A, B, C, D, h, (q + 1) * h - 1e-9)[0])[1]
        rho_at = sampled_data.spectrum(sampled_data.sampled_data_matrix(A, B, C, D, h, (q + 1) * h)[0])[1]
        assert abs(rho_left - rho_at) < 1e-6


def test_non_monotone_stability_in_the_delay():
    """x'' + 2 zeta w x' + w^2 x = -k x(t - tau): a lightly damped mode with delayed
    position feedback loses damping when k sin(w tau) > 2 zeta w^2 and regains it half
    a period later.  The margin is the first crossing, and the return is reported."""
    w, zeta, k, h = 1.0, 0.02, 0.1, 0.05
    part = delay_margin_open_loop.OpenLoop.from_matrices([[0.0, 1.0], [-w * w, -2.0 * zeta * w]], [[0.0], [1.0]],
                                     [[-k, 0.0]], period=h)
    res = dm.max_stable_delay(part, max_delay=4.0, beyond=20.0)
    # The delay-differential equation crosses at s = j W with W^2 = w^2 + k cos(W tau),
    # 2 zeta w W = k sin(W tau); the hold adds about h/2 of delay.
    W = w
    for _ in range(50):
        tau = math.asin(2 * zeta * w * W / k) / W
        W = math.sqrt(w * w + k * math.cos(W * tau))
    assert res["max_stable_delay_s"] == pytest.approx(tau - h / 2, abs=0.01)
    assert res["restabilises"]
    # stable again at the other branch, W tau = pi - asin(2 zeta w W / k)
    W2 = w
    for _ in range(50):
        tau2 = (math.pi - math.asin(2 * zeta * w * W2 / k)) / W2
        W2 = math.sqrt(w * w + k * math.cos(W2 * tau2))
    a, b = res["restabilised_intervals"][0]
    assert abs(a - (tau2 - h / 2)) < 0.03 and b > a + 1.0
    assert part.radius(0.5 * (tau + tau2)) > 1.0 > part.radius(a + 0.5)
    assert res["first_unstable_delay_s"] - res["max_stable_delay_s"] <= dm.DELAY_TOL


def test_unstable_at_zero_delay_has_no_margin():
    part = delay_margin_open_loop.OpenLoop.from_matrices([[0.5]], [[1.0]], [[-0.1]], period=0.1)  # too weak
    res = dm.max_stable_delay(part, max_delay=1.0)
    assert res["max_stable_delay_s"] is None and not res["stable_at_zero_delay"]


# ----------------------------------------------------------------------------------------
# The vehicle: thesis Fig. 5.2 gains, a hold on the torques
# ----------------------------------------------------------------------------------------

def _vehicle(h=0.005, d=0.01, heading=(1.0, 0.0, 0.0)):
    from se3drake.blocks.control.attitude_extraction import RotationExtraction
    from se3drake.blocks.control.heading import ConstantHeading
    sc = figure_5_2()
    sc.extraction = RotationExtraction(ConstantHeading(list(heading)))
    sc.sample_and_hold = SampleAndHold(h, d, ["u2", "u3", "u4"])
    return sc


@pytest.fixture(scope="module")
def vehicle_part():
    return delay_margin_open_loop.open_loop(_vehicle())


def test_vehicle_open_loop_is_tangent_and_consistent(vehicle_part):
    """The cut loop at hover: on the tangent space (12 of 18), no input into the normal
    directions, and closing the hold by a wire gives `se3drake linearize`'s spectrum."""
    from se3drake.studies.stability import linearize_scenario
    p = vehicle_part
    assert p.A.shape == (12, 12) and p.B.shape == (12, 3) and p.C.shape == (3, 12)
    assert p.info["input_normal_leak"] < 1e-12 and p.info["max_abs_D"] == 0.0
    assert p.info["hold_value"] == [0.0, 0.0, 0.0]
    sc = _vehicle()
    sc.sample_and_hold = None
    ref = np.array([complex(*z) for z in linearize_scenario(sc)["eigenvalues"]])
    _same_multiset(np.linalg.eigvals(p.continuous_closed_loop()), ref, 1e-6)
    # as h -> 0 with d = 0 the discrete eigenvalues tend to exp(lambda h): log(z)/h is
    # lambda to first order in h (the hold acts as a delay of about h/2)
    errs = []
    for h in (4e-4, 2e-4, 1e-4):
        lam = np.linalg.eigvals(p.matrix(0.0, period=h))
        lam_c = np.log(lam[np.abs(lam) > 1e-6]) / h
        _same_multiset(lam_c, ref, h * np.max(np.abs(ref)) ** 2)
        errs.append(_match_error(lam_c[np.abs(lam_c.imag) > 1.0], ref[np.abs(ref.imag) > 1.0]))
    assert errs[0] > errs[1] > errs[2] and errs[1] / errs[2] == pytest.approx(2.0, rel=0.1)
    # the full embedding gives the same spectrum plus exp(-k_manifold h), 6 times
    A, B, C, D = p.info["embedding"]
    lam_full = np.linalg.eigvals(sampled_data.sampled_data_matrix(A, B, C, D, 0.005, 0.013)[0])
    lam_t = np.linalg.eigvals(p.matrix(0.013))
    _same_multiset(lam_full, np.concatenate([lam_t, [np.exp(-10.0 * 0.005)] * 6]), 1e-6)


def test_delay_margin_is_coordinate_free():
    """Euler-angle plant (a chart, no normal directions) and rotation-matrix plant (18
    numbers, reduced to 12) at a yawed hover give the same discrete spectrum.  (At a
    level attitude the ZYX increments are the body rotation vector, so even the
    tangent matrices agree.)"""
    sc = _vehicle(d=0.013, heading=(0.0, 1.0, 0.0))
    a = delay_margin_open_loop.open_loop(sc)
    sc.vehicle.representation = "euler"
    b = delay_margin_open_loop.open_loop(sc)
    assert b.info["embedding_dimension"] == 12 and b.A_n.size == 0
    assert a.info["embedding_dimension"] == 18 and a.A_n.shape == (6, 6)
    assert np.allclose(a.A, b.A, atol=1e-9) and np.allclose(a.B, b.B)
    _same_multiset(np.linalg.eigvals(a.matrix(0.013)), np.linalg.eigvals(b.matrix(0.013)),
                   1e-8)


def test_fast_attitude_stage_margin_and_simulation(vehicle_part):
    """Torques held with h = 5 ms: stable at tiny delay, unstable at large delay; the
    margin is the attitude loop's phase margin over its crossover, less the hold's h/2
    (J = 1.2416, K = K_R (A - a_i) up to 420, K_Omega = 8); simulation of the real,
    nonlinear loop decays at 0.8 x margin and grows at 1.25 x margin, at the
    predicted rates."""
    p = vehicle_part
    h = 0.005
    assert p.radius(0.001) < 1.0 < p.radius(0.1)
    res = dm.max_stable_delay(p)
    d = res["max_stable_delay_s"]
    assert p.radius(d - 1e-5) < 1.0 < p.radius(d + 1e-5)
    J, KO, K = 1.2416, 8.0, 200.0 * 2.1
    wc = math.sqrt((KO ** 2 + math.sqrt(KO ** 4 + 4 * J ** 2 * K ** 2)) / (2 * J ** 2))
    assert abs(math.hypot(K, KO * wc) / (J * wc * wc) - 1.0) < 1e-12
    pm = math.atan(KO * wc / K)
    assert d == pytest.approx(pm / wc - h / 2, abs=1e-3)
    assert 0.010 < d < 0.02
    chk = delay_margin_simulation.simulation_check(_vehicle(), d, p)
    stable_run, unstable_run = chk["runs"]
    assert stable_run["predicted_stable"] and stable_run["observed"] == "decays"
    assert not unstable_run["predicted_stable"] and unstable_run["observed"] == "grows"
    assert chk["agrees"]
    for r in chk["runs"]:      # started along the dominant mode of the one-period map
        assert r["observed_rate_per_s"] == pytest.approx(r["predicted_rate_per_s"], abs=0.05)


def test_gain_scaling_moves_the_margin_the_physical_way():
    """Stiffer attitude gain K_R: higher crossover, less margin; more damping K_Omega:
    more phase, more margin; the slow translational gains hardly matter."""
    sc = _vehicle()
    canon, nominal, kr = dm.gain_curve(sc, "tracker.K_R", [0.5, 1.0, 2.0])
    assert canon == "tracker.KR" and nominal == 200.0
    m = [r["max_stable_delay_s"] for r in kr]
    assert m[0] > m[1] > m[2]
    _, _, ko = dm.gain_curve(sc, "tracker.KOmega", [0.5, 2.0])
    assert ko[0]["max_stable_delay_s"] < m[1] < ko[1]["max_stable_delay_s"]
    _, _, k1 = dm.gain_curve(sc, "translational.K1", [0.5, 2.0])
    assert all(abs(r["max_stable_delay_s"] - m[1]) < 0.05 * m[1] for r in k1)
    scaled = dm.scaled_scenario(sc, "translational.K1", 3.0)
    assert scaled.translational.K1 == [3.0, 3.0, 3.0] and sc.translational.K1 == [1.0] * 3
    with pytest.raises(ValueError, match="no field"):
        dm.resolve_field(sc, "tracker.K9")


@dataclass
class _Lag:
    """A toy actuator model: each u channel follows its command with a first-order lag
    tau (states: the applied u)."""
    tau: float = 0.005
    command_names = ("c1", "c2", "c3", "c4")
    state_names = ("s1", "s2", "s3", "s4")

    def check(self):
        return self

    def equilibrium_state(self, u):
        return np.asarray(u, dtype=float)

    # element by element: numpy's ufuncs on Expression arrays (the diagram's sparsity
    # analysis at build time) raise spurious floating-point warnings
    def derivatives(self, command, state, vehicle):
        return np.array([(c - s) / self.tau for c, s in zip(command, state)])

    def wrench(self, command, state, vehicle):
        z = np.array([s * 0.0 for s in state[0:3]])
        return np.asarray(state), z, z

    def allocate(self, u_d, state, vehicle):
        return np.asarray(u_d), np.array([u * 0.0 for u in u_d])


def test_actuator_states_are_euclidean_and_add_their_lag(vehicle_part):
    """With an actuator (states: a lag tau on each channel) the states join the
    tangent space as they are, the hold sits on the actuator's commands, and the
    margin shrinks by about tau (a lag tau is a phase loss of about w tau)."""
    sc = _vehicle()
    sc.actuator = _Lag(0.004)
    sc.sample_and_hold = SampleAndHold(0.005, 0.01, ["c2", "c3", "c4"])
    p = delay_margin_open_loop.open_loop(sc)
    assert p.A.shape == (16, 16) and p.channels == ["c2", "c3", "c4"]
    assert any(g == "actuator" and len(ix) == 4 for g, ix in p.info["groups"])
    d0 = dm.max_stable_delay(vehicle_part)["max_stable_delay_s"]
    d1 = dm.max_stable_delay(p)["max_stable_delay_s"]
    assert 0.6 * 0.004 < d0 - d1 < 1.2 * 0.004


def test_filter_loop_with_a_hold_keeps_the_margin(vehicle_part):
    """With the complementary filter in the loop (R_hat on SO(3) reduced too) the
    estimation error is autonomous (stability.py's derivation), so the hold on the
    torques sees the same loop: the same margin, plus the filter's poles."""
    from se3drake.scenarios.tracking import load_scenario
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_7_filter_upright.yaml")
    sc.sample_and_hold = SampleAndHold(0.005, 0.01, ["u2", "u3", "u4"])
    p = delay_margin_open_loop.open_loop(sc)
    assert p.info["embedding_dimension"] == 30 and p.A.shape == (18, 18)
    assert p.A_n.shape == (12, 12) and p.info["input_normal_leak"] < 1e-12
    d0 = dm.max_stable_delay(vehicle_part)["max_stable_delay_s"]
    assert dm.max_stable_delay(p)["max_stable_delay_s"] == pytest.approx(d0, abs=1e-6)


COAXIAL = [ROOT / "diagrams/thesis" / f"{n}.yaml" for n in
           ("fig6_3_coaxial_hil", "fig6_3_coaxial_self_consistent")]


@pytest.mark.skipif(not all(p.exists() for p in COAXIAL), reason="Chapter 6 scenarios absent")
def test_chapter6_coaxial_helicopter_at_the_thesis_delay():
    """Euler plant (no normal directions), rotor and moving-mass servo states, the
    hold on rx, ry (h = 30 ms, d = 0.2 s): the printed moving-mass law (a fifth of the
    commanded torque) is stable at 0.2 s, the self-consistent one is not."""
    from se3drake.scenarios.tracking import load_scenario
    hil, sc_ = (load_scenario(p) for p in COAXIAL)
    a = delay_margin_open_loop.open_loop(hil)
    n_act = len(hil.actuator.state_names)
    assert a.A_n.size == 0 and a.A.shape == (12 + n_act, 12 + n_act)
    assert a.channels == ["rx", "ry"] and a.info["hover_hold_mismatch"] < 1e-12
    assert a.radius(0.2) < 1.0
    assert dm.max_stable_delay(a)["max_stable_delay_s"] > 0.2
    b = delay_margin_open_loop.open_loop(sc_)
    assert b.radius(0.2) > 1.0
    assert dm.max_stable_delay(b)["max_stable_delay_s"] < 0.2


def test_report_and_cli(tmp_path):
    """`se3drake delay-margin` writes the documented files and keys."""
    yml = tmp_path / "held.yaml"
    yml.write_text("name: held_torques\nsample_and_hold:\n  period: 0.005\n  delay: 0.01\n"
                   "  channels: [u2, u3, u4]\n")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "se3drake", "delay-margin", str(yml), "--out",
                        str(out), "--scale-gains", "tracker.K_R=0.5,1,2", "--no-simulate"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "delay_margin.json").read_text())
    for key in ("max_stable_delay_s", "sample_period_s", "spectral_radius_at_scenario_delay",
                "stable_at_scenario_delay", "scenario_delay_s", "curve"):
        assert key in rep
    assert rep["sample_period_s"] == 0.005 and rep["scenario_delay_s"] == 0.01
    assert rep["stable_at_scenario_delay"] and rep["spectral_radius_at_scenario_delay"] < 1
    assert 0.01 < rep["max_stable_delay_s"] < 0.02
    assert [c["scale"] for c in rep["curve"]] == [0.5, 1.0, 2.0]
    assert rep["curve"][1]["max_stable_delay_s"] == pytest.approx(rep["max_stable_delay_s"])
    assert (out / "gain_scaling.png").stat().st_size > 10_000
    assert (out / "spectral_radius.png").stat().st_size > 10_000
    assert "largest stable delay" in (out / "delay_margin.md").read_text()
    # a scenario without a hold is refused with a reason
    r = subprocess.run([sys.executable, "-m", "se3drake", "delay-margin",
                        str(ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"),
                        "--out", str(tmp_path / "none")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and "sample_and_hold" in r.stderr


def test_cut_loop_keeps_every_key_of_the_scenario():
    """The delay margin's open loop is the scenario's loop (simulate.build), cut at the
    hold: with the vehicle file's rotor drag and the controller's drag model (the
    Crazyflie in a wind, integral action), closing the hold by a wire gives
    ``linearize``'s spectrum; a loop rebuilt without the drag would not (the drag damps
    the translational modes: -d/m on each horizontal velocity)."""
    from se3drake.scenarios.tracking import load_scenario
    from se3drake.studies.stability import linearize_scenario
    sc = load_scenario(ROOT / "diagrams/design/crazyflie_wind_integral.yaml")
    assert sc.drag is not None and sc.controller_model.drag is not None
    held = copy.deepcopy(sc)
    held.sample_and_hold = SampleAndHold(0.002, 0.0, ["tau_r1", "tau_r2", "tau_r3", "tau_r4"])
    part = delay_margin_open_loop.open_loop(held)
    ref = np.array([complex(*z) for z in linearize_scenario(sc)["eigenvalues"]])
    _same_multiset(np.linalg.eigvals(part.continuous_closed_loop()), ref, 1e-6)
    bare = copy.deepcopy(sc)
    bare.drag, bare.controller_model.drag, bare.wind = None, None, None
    other = np.array([complex(*z) for z in linearize_scenario(bare)["eigenvalues"]])
    assert _match_error(ref, other) > 1e-3
