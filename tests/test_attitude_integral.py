"""Integral action in the attitude trackers (issue 22, item 1):
:class:`~se3drake.blocks.control.attitude_integral.AttitudeIntegral` on (5.3), Wen's
quaternion law and Lee's tracker, against a centre-of-mass offset
(:mod:`se3drake.blocks.environment.com_offset`).

* its conditions are checked at construction, naming the condition;
* the integral torque stays below MI per body axis for every state, wound-up integrators
  included: the tracker's torque differs from today's by exactly -MI tanh(zeta/MI);
* the anti-windup rule: a pure integrator for |zeta| <= 2 MI, pulled back past the windup
  bound whatever the attitude error; e is the gradient of the stabilizer's potential and
  is bounded by ebar (the facts the Lyapunov argument uses);
* a constant torque leaves an attitude offset without the integral (exactly K_R e(Rt) = delta*)
  and none with it (< 1e-4 rad); both backends agree;
* ``linearize`` reports the integrator's states and the design's prediction; the delay
  margin handles them; scalar conversion of the tracker and of the offset's block.
"""

import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

import se3drake as s
from se3drake.blocks.control.attitude_integral import LEAK_START, AttitudeIntegral
from se3drake.blocks.control.attitude_tracker import control, integral_rate
from se3drake.blocks.control.euler_attitude import euler_from_rotation
from se3drake.blocks.environment.com_offset import CentreOfMassOffset, CentreOfMassOffsetTorque
from se3drake.cli.app import main
from se3drake.core.files import DIAGRAMS
from se3drake.core.geometry import (euler_to_rotation, quat_multiply, rotation_to_quaternion,
                                    so3_exp)
from se3drake.run.simulate import build, initialize_context, run
from se3drake.scenarios.tracking import load_scenario
from se3drake.studies.stability import linearize_scenario
from test_scalar_conversion import QW, RW, check_conversions, reference

SHIPPED = DIAGRAMS / "design" / "thesis_com_offset_integral.yaml"
J_THESIS = 1.2416 * np.eye(3)
J_FULL = np.array([[1.2, 0.1, -0.05], [0.1, 1.0, 0.08], [-0.05, 0.08, 0.9]])
MI = [0.5, 1.0, 2.0]


def _integral(**kw):
    return AttitudeIntegral(**{"KI": 100.0, "MI": list(MI), "c": 2.0, **kw})


STABILIZERS = {
    "ModifiedTrace": lambda **kw: s.ModifiedTrace(integral=_integral(**kw)),
    "QuaternionPD": lambda **kw: s.QuaternionPD(integral=_integral(**kw)),
    "QuaternionPD_short_way": lambda **kw: s.QuaternionPD(sign="short_way",
                                                          integral=_integral(**kw)),
    "LeeGeometric": lambda **kw: s.LeeGeometric(integral=_integral(**kw)),
}


# -- conditions -------------------------------------------------------------------------

@pytest.mark.parametrize("make,match", [
    (lambda: s.ModifiedTrace(integral=_integral(KI=0.0)), r"ModifiedTrace\.integral\.KI must"),
    (lambda: s.ModifiedTrace(integral=_integral(c=-1.0)), r"ModifiedTrace\.integral\.c must"),
    (lambda: s.QuaternionPD(integral=_integral(MI=[1.0, 0.0, 1.0])),
     r"QuaternionPD\.integral\.MI must be > 0"),
    (lambda: s.ModifiedTrace(integral=_integral(MI=[1.0, 1.0, 380.0])),
     r"MIj < k ebar_j fails on axis j=3: MI3 = 380 N m.* = 380 N m"),
    (lambda: s.LeeGeometric(KR=1.5, integral=_integral(MI=[1.6, 1.0, 1.0])),
     r"LeeGeometric\.integral: condition MIj < k ebar_j fails on axis j=1"),
    (lambda: s.EulerTracker(integral=_integral(MI=[0.05, 0.06, 0.05])),
     r"EulerTracker\.integral: condition MIj < k ebar_j fails on axis j=2"),
    (lambda: s.ModifiedTrace(form="printed", integral=_integral()), r"needs form: gradient"),
    (lambda: s.QuaternionPD(sign="printed", integral=_integral()), r"needs sign: wen"),
])
def test_conditions_are_checked_at_construction(make, match):
    with pytest.raises(ValueError, match=match):
        make().check()
    with pytest.raises(ValueError, match=match):
        s.AttitudeTracker(make(), J_THESIS)


def test_the_linearised_loop_is_checked_with_the_controllers_inertia():
    """Routh-Hurwitz per axis: K_Omega (K + KI) > J KI c K / K_R.  K_Omega = 1 with c = 50
    fails (500 < 1.2416 x 100 x 50 x 2.0); the tracker and the scenario refuse it."""
    stab = s.ModifiedTrace(KOmega=1.0, integral=_integral(MI=[1.0] * 3, c=50.0)).check()
    K, KO = stab.linear_gains()
    assert np.max(np.linalg.eigvals(stab.integral.linear_matrix(J_THESIS, K, KO, 200.0)).real) > 0
    with pytest.raises(ValueError, match=r"unstable .* lower integral\.c = 50"):
        s.AttitudeTracker(stab, J_THESIS)
    s.AttitudeTracker(s.ModifiedTrace(KOmega=1.0, integral=_integral(c=0.5)), J_THESIS)
    with pytest.raises(s.InputError, match=r"tracker \(!ModifiedTrace\) with the controller's "
                                           r"inertia: .*unstable"):
        load_scenario(data="tracker: !ModifiedTrace {KOmega: 1.0, integral: {c: 50.0}}\n")
    with pytest.raises(s.InputError, match=r"tracker \(!LeeGeometric\).*MIj < k ebar_j"):
        load_scenario(data="tracker: !LeeGeometric {KR: 1.0, integral: {MI: [2, 2, 2]}}\n")
    with pytest.raises(s.InputError, match=r"unknown key.*AttitudeIntegral|Ki"):
        load_scenario(data="tracker: !ModifiedTrace {integral: {Ki: 1.0}}\n")


# -- the bound, for every state -----------------------------------------------------------

def _random_case(rng, quaternion):
    """(reference, attitude, Omega, zeta, Rt = R_d^T R) at random, zeta from 1e-3 to 1e8."""
    Rd, R = so3_exp(rng.normal(size=3) * 2.0), so3_exp(rng.normal(size=3) * 2.0)
    Ad, A = ((rotation_to_quaternion(Rd), rotation_to_quaternion(R)) if quaternion
             else (Rd, R))
    if quaternion and rng.uniform() < 0.5:
        A = -A                                   # the other quaternion of the same rotation
    ref = (rng.uniform(1.0, 40.0), Ad, rng.normal(size=3) * 3.0, rng.normal(size=3) * 10.0)
    zeta = np.sign(rng.normal(size=3)) * 10.0 ** rng.uniform(-3, 8, size=3)
    return ref, A, rng.normal(size=3) * 10.0 ** rng.uniform(-2, 1), zeta, Rd.T @ R


@pytest.mark.parametrize("name", sorted(STABILIZERS))
def test_integral_torque_stays_below_MI_for_every_state(name):
    stab = STABILIZERS[name]().check()
    plain = type(stab)(**{k: v for k, v in vars(stab).items()
                          if not k.startswith("_") and k != "integral"}).check()
    rng = np.random.default_rng(len(name))
    worst = 0.0
    for _ in range(1500):
        ref, A, W, zeta, _ = _random_case(rng, stab.representation == "quaternion")
        u1, tau = control(ref, A, W, J_FULL, stab, integral=zeta)
        u1_0, tau_0 = control(ref, A, W, J_FULL, plain)
        d = np.asarray(tau, float) - np.asarray(tau_0, float)
        assert u1 == u1_0                                  # the thrust is untouched
        assert np.all(np.abs(d) <= np.asarray(MI) * (1 + 1e-12)), (zeta, d)
        assert np.linalg.norm(d) <= np.linalg.norm(MI) * (1 + 1e-12)
        assert np.allclose(d, -np.asarray(MI) * np.tanh(zeta / np.asarray(MI)),
                           rtol=0, atol=1e-9 * (1 + np.max(np.abs(tau_0))))
        worst = max(worst, float(np.max(np.abs(d) / MI)))
    assert worst > 0.999999          # wound-up states reached the saturated corner


# -- the anti-windup rule and the facts of the Lyapunov argument ---------------------------

@pytest.mark.parametrize("name", sorted(STABILIZERS))
def test_pure_integrator_near_the_target_pulled_back_past_the_windup_bound(name):
    stab = STABILIZERS[name]().check()
    law, ebar = stab.integral, stab.error_peaks()
    rng = np.random.default_rng(7 + len(name))
    quat = stab.representation == "quaternion"
    for _ in range(1000):
        ref, A, W, _, Rt = _random_case(rng, quat)
        W = W * 0.1
        # inside the no-leak range the rule is KI (Omegat + c e), to the bit
        zeta = rng.uniform(-1.0, 1.0, size=3) * LEAK_START * np.asarray(MI)
        dz = integral_rate(ref, A, W, stab, zeta)
        e = stab.error_vector(quat_multiply(np.array([ref[1][0], *-ref[1][1:]]), A)
                              if quat else Rt)
        Wt = W - Rt.T @ ref[2]
        assert np.allclose(dz, 100.0 * (Wt + 2.0 * e), rtol=1e-12, atol=1e-12)
        # past the windup bound (for this rate error) dzeta_j/dt points back
        Z = law.windup_bound(Wt)
        zeta = np.sign(rng.normal(size=3)) * (Z + 10.0 ** rng.uniform(-6, 3, size=3))
        dz = integral_rate(ref, A, W, stab, zeta)
        assert np.all(np.sign(zeta) * dz < 0.0), (Wt, zeta, dz)
    # |e_j| <= ebar_j, reached at a quarter (quaternions: half) turn about body axis j
    for j in range(3):
        turn = (np.pi if quat else np.pi / 2) * np.eye(3)[j]
        Rt = so3_exp(turn)
        e = stab.error_vector(rotation_to_quaternion(Rt) if quat else Rt)
        assert abs(e[j]) == pytest.approx(ebar[j], rel=1e-12)
    for _ in range(300):
        Rt = so3_exp(rng.normal(size=3) * 2.0)
        e = stab.error_vector(rotation_to_quaternion(Rt) if quat else Rt)
        assert np.all(np.abs(e) <= ebar * (1 + 1e-12))


@pytest.mark.parametrize("name", sorted(STABILIZERS))
def test_error_vector_is_the_gradient_of_the_potential(name):
    """dPsi/dt = Omegat . e along dRt/dt = Rt S(Omegat): the identity that makes the
    integrand Omegat + c e cancel the integral's terms in V (module doc)."""
    stab = STABILIZERS[name]().check()
    quat = stab.representation == "quaternion"
    a = np.asarray(getattr(stab, "a", [1.0, 1.0, 1.0]), float)

    def psi(Rt):
        if name == "ModifiedTrace":
            return float(np.sum(a * (1.0 - np.diag(Rt))))
        return 0.5 * float(np.trace(np.eye(3) - Rt))          # Lee's

    rng = np.random.default_rng(11)
    h = 1e-6
    for _ in range(50):
        Rt, W = so3_exp(rng.normal(size=3)), rng.normal(size=3)
        if quat:             # Psi = 2 (1 - eta) (short way: 2 (1 - |eta|)), dQ/dt = Q * (0, W)/2
            Q = rotation_to_quaternion(Rt) * np.sign(rng.normal())
            dQ = 0.5 * quat_multiply(Q, np.concatenate([[0.0], W]))
            d = -2.0 * dQ[0] * (np.sign(Q[0]) if "short" in name else 1.0)
            e = stab.error_vector(Q)
        else:
            e = stab.error_vector(Rt)
            d = (psi(Rt @ so3_exp(h * W)) - psi(Rt @ so3_exp(-h * W))) / (2 * h)
        assert d == pytest.approx(W @ e, rel=1e-6, abs=1e-8)


EULER_MI = [0.01, 0.02, 0.04]


def _euler(**kw):
    return s.EulerTracker(integral=AttitudeIntegral(**{"KI": 0.01, "MI": list(EULER_MI),
                                                       "c": 0.5, **kw})).check()


def _euler_case(rng):
    Phi = rng.uniform(-1.2, 1.2, size=3)
    ref = (rng.uniform(1.0, 40.0), rng.uniform(-1.2, 1.2, size=3), rng.normal(size=3),
           rng.normal(size=3) * 3.0)
    return ref, euler_to_rotation(Phi), rng.normal(size=3) * 3.0


def test_euler_tracker_integral_torque_bound_and_gradient():
    """Section 6.1's controller: the integral torque is -MI tanh(zeta/MI) for every state,
    and e = Y^-T (Phi - Phibar) is the gradient of |Phi - Phibar|^2 / 2 along the body
    rates (Phibar held: dPsi/dt = Omega . e)."""
    stab, plain = _euler(), s.EulerTracker().check()
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(1000):
        ref, R, W = _euler_case(rng)
        zeta = np.sign(rng.normal(size=3)) * 10.0 ** rng.uniform(-4, 8, size=3)
        d = (np.asarray(control(ref, R, W, J_FULL, stab, integral=zeta)[1], float)
             - np.asarray(control(ref, R, W, J_FULL, plain)[1], float))
        assert np.all(np.abs(d) <= np.asarray(EULER_MI) * (1 + 1e-12))
        assert np.allclose(d, -np.asarray(EULER_MI) * np.tanh(zeta / EULER_MI), atol=1e-12)
        worst = max(worst, float(np.max(np.abs(d) / EULER_MI)))
    assert worst > 0.999999
    h = 1e-6
    for _ in range(50):
        ref, R, W = _euler_case(rng)
        ref = (ref[0], ref[1], np.zeros(3), np.zeros(3))
        Wt, e = stab.integral_errors(ref, R, W)
        assert np.array_equal(Wt, W)

        def psi(Rx):
            return 0.5 * float(np.sum((euler_from_rotation(Rx) - ref[1]) ** 2))
        dpsi = (psi(R @ so3_exp(h * W)) - psi(R @ so3_exp(-h * W))) / (2 * h)
        assert dpsi == pytest.approx(W @ e, rel=1e-6, abs=1e-8)
        # inside the no-leak range the rule is KI (Omegat + c e)
        dz = integral_rate(ref, R, W, stab, 0.5 * np.asarray(EULER_MI))
        assert np.allclose(dz, 0.01 * (Wt + 0.5 * e), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", ["ModifiedTrace", "LeeGeometric"])
def test_lyapunov_function_the_integral_terms_cancel(name):
    """Along the error dynamics with a constant torque delta (no leak: |zeta| <= 2 MI),
    ``dRt/dt = Rt S(W)``, ``J dW/dt = -W x J W - k e - K_Omega W - sigma(zeta) + delta``,
    ``dzeta/dt = KI (W + c e)``, the function V of the module doc has
    ``dV/dt = -K_Omega |W|^2 - c k |e|^2 - c K_Omega W.e - c (W x J W).e + c W.J de/dt``:
    no term in sigma(zeta) - delta is left (central differences along the flow)."""
    stab = STABILIZERS[name]().check()
    law, k, KO = stab.integral, stab.error_gain(), float(stab.KOmega)
    KI, c, M = 100.0, 2.0, np.asarray(MI)
    a = np.asarray(getattr(stab, "a", [1.0, 1.0, 1.0]), float)
    delta = np.array([0.2, -0.5, 1.1])
    zs = law.equilibrium_integral(delta)

    def psi(Rt):
        return (float(np.sum(a * (1.0 - np.diag(Rt)))) if name == "ModifiedTrace"
                else 0.5 * float(np.trace(np.eye(3) - Rt)))

    def V(Rt, W, z):
        e = stab.error_vector(Rt)
        icost = np.sum(M * M * (np.log(np.cosh(z / M)) - np.log(np.cosh(zs / M)))
                       - delta * (z - zs)) / KI
        return k * psi(Rt) + 0.5 * W @ J_FULL @ W + c * W @ J_FULL @ e + icost

    def flow(Rt, W, z):
        e = stab.error_vector(Rt)
        dW = np.linalg.solve(J_FULL, -np.cross(W, J_FULL @ W) - k * e - KO * W
                             + law.torque(z) + delta)
        return dW, law.rate(W, e, z)

    rng = np.random.default_rng(21)
    h = 1e-6
    for _ in range(40):
        Rt, W = so3_exp(rng.normal(size=3) * 0.8), rng.normal(size=3)
        z = rng.uniform(-1.9, 1.9, size=3) * M
        dW, dz = flow(Rt, W, z)
        assert np.allclose(dz, KI * (W + c * stab.error_vector(Rt)))        # no leak here
        Vp = V(Rt @ so3_exp(h * W), W + h * dW, z + h * dz)
        Vm = V(Rt @ so3_exp(-h * W), W - h * dW, z - h * dz)
        e = stab.error_vector(Rt)
        de = (stab.error_vector(Rt @ so3_exp(h * W)) - stab.error_vector(Rt @ so3_exp(-h * W))) \
            / (2 * h)
        predicted = (-KO * W @ W - c * k * e @ e - c * KO * W @ e
                     - c * np.cross(W, J_FULL @ W) @ e + c * W @ J_FULL @ de)
        assert (Vp - Vm) / (2 * h) == pytest.approx(predicted, rel=1e-5, abs=1e-5)


def test_holding_limit_and_equilibrium_integral():
    law = _integral().check("t")
    assert np.allclose(law.holding_limit(), np.asarray(MI) * np.tanh(2.0))
    d = np.array([0.3, -0.9, 1.5])
    z = law.equilibrium_integral(d)
    assert np.allclose(-law.torque(z), d, atol=1e-14)        # sigma(zeta*) = delta
    assert np.all(np.abs(z) <= LEAK_START * np.asarray(MI))    # no leak there
    with pytest.raises(ValueError, match="about body axis 1 exceeds what it holds"):
        law.equilibrium_integral([0.49, 0.0, 0.0])


# -- the centre-of-mass offset -----------------------------------------------------------

def test_com_offset_torque_is_the_thrust_moment_about_the_mass_centre():
    r = np.array([0.02, 0.03, 0.05])
    off = CentreOfMassOffset(list(r)).check()
    u1 = 19.62
    # the thrust -u1 e3 acts at O = C - r: moment about C is (-r) x (-u1 e3)
    assert np.allclose(off.torque(u1), np.cross(-r, -u1 * np.eye(3)[2]), atol=1e-15)
    assert np.allclose(off.hover_torque(2.0, 9.81), [0.5886, -0.3924, 0.0])
    blk = CentreOfMassOffsetTorque(off)
    y = check_conversions(blk, {"inputs": [("control", [u1, 0.3, -0.2, 0.1])]})
    assert np.allclose(y, np.concatenate([np.zeros(3), off.torque(u1)]))
    with pytest.raises(s.InputError, match=r"com_offset.*offset must be 3 finite numbers"):
        load_scenario(data="com_offset: {offset: [0.0, 1.0]}\n")


@pytest.mark.parametrize("name", ["ModifiedTrace", "QuaternionPD", "LeeGeometric",
                                  "EulerTracker"])
def test_attitude_tracker_with_the_integral_converts(name):
    stab = _euler() if name == "EulerTracker" else STABILIZERS[name]()
    # Table 6.1's inertia for Table 6.3's gains (with J ~ 1 kg m^2 the integral is refused)
    tk = s.AttitudeTracker(stab, np.diag([0.0033, 0.0034, 0.00183]) if name == "EulerTracker"
                           else J_FULL)
    assert tk.num_continuous_states() == 3
    if name == "EulerTracker":
        inputs = [("attitude_reference", reference(s.EulerExtraction())),
                  ("attitude_state", RW)]
    elif stab.representation == "quaternion":
        inputs = [("attitude_reference", reference(s.QuaternionExtraction(np.pi / 3))),
                  ("attitude_state", QW)]
    else:
        inputs = [("attitude_reference",
                   reference(s.RotationExtraction(s.ConstantHeading([1, 1, 0])))),
                  ("attitude_state", RW)]
    for zeta in ([0.1, -0.3, 0.5], [1.2, -2.5, 4.5]):      # inside 2 MI, and past it
        check_conversions(tk, {"inputs": inputs, "state": zeta})


# -- no attitude offset with the integral --------------------------------------------------

def _settle(sc, T):
    """(attitude error Rt = R_d^T R at time T, position error) of the diagram loop."""
    loop = build(sc, log=False)
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    initialize_context(sc, loop, ctx)
    sim.AdvanceTo(T)
    r = loop.extraction.GetOutputPort("attitude_reference").Eval(
        loop.extraction.GetMyContextFromRoot(ctx))
    x = loop.plant.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
    Rt = np.asarray(r[1:10]).reshape(3, 3).T @ x[6:15].reshape(3, 3)
    return Rt, float(np.linalg.norm(x[0:3] - np.asarray(sc.target_position)))


def test_a_constant_torque_leaves_no_attitude_offset_with_the_integral():
    sc = load_scenario(SHIPPED)
    delta = np.array([0.5886, -0.3924, 0.0])             # m g r_cm x e3
    Rt, pos = _settle(sc, 12.0)
    angle = np.linalg.norm(np.array([Rt[2, 1] - Rt[1, 2], Rt[0, 2] - Rt[2, 0],
                                     Rt[1, 0] - Rt[0, 1]]) / 2)
    assert angle < 1e-4 and pos < 1e-3
    today = load_scenario(SHIPPED)
    today.tracker.integral = None
    Rt0, pos0 = _settle(today, 12.0)
    # (5.3) settles where its spring supplies the torque: K_R e(Rt) = delta exactly, the
    # angles asin(delta_j / (K_R ebar_j)) (1.40e-3 and 0.98e-3 rad)
    e = today.tracker.check().error_vector(Rt0)
    assert np.allclose(200.0 * e, delta, rtol=1e-3, atol=1e-6)
    theta = np.array([Rt0[2, 1], Rt0[0, 2]])
    assert np.allclose(theta, np.arcsin(delta[:2] / (200.0 * np.array([2.1, 2.0]))), rtol=2e-3)
    # and the tilted thrust a position offset of about g |theta| / K1
    assert pos0 == pytest.approx(9.81 * np.linalg.norm(theta), rel=0.02)


def test_compiled_backend_equals_the_diagram_with_the_attitude_integrator():
    sc = load_scenario(SHIPPED)
    a = run(sc, duration=2.0, progress=False, backend="diagram")
    b = run(sc, duration=2.0, progress=False, backend="compiled")
    assert b.backend == "compiled" and a.steps == b.steps
    assert np.max(np.abs(a.state - b.state)) < 1e-9


# -- linearize and the delay margin ----------------------------------------------------------

def test_linearize_lists_the_integrator_states_and_predicts_them(tmp_path):
    assert main(["linearize", str(SHIPPED), "--out", str(tmp_path)]) == 0
    d = json.loads((tmp_path / "stability.json").read_text())
    assert d["verdict"] == "asymptotically stable" and d["tangent_dimension"] == 15
    lam = np.array([complex(*z) for z in d["eigenvalues"]])
    assert np.all(lam.real < -0.9)
    assert sum("attitude_integral" in m["lives_in"] for m in d["modes"]) >= 3
    delta = np.array([0.5886, -0.3924, 0.0])
    assert np.allclose(d["equilibrium"]["attitude_integral"], 2.0 * np.arctanh(delta / 2.0))
    # per axis J s^3 + K_Omega s^2 + (K + S KI) s + S KI c K / K_R, K = K_R (A - a_j)
    for j, kbar in enumerate([2.1, 2.0, 1.9]):
        S = 1.0 - (delta[j] / 2.0) ** 2
        for root in np.roots([1.2416, 8.0, 200.0 * kbar + S * 100.0, S * 100.0 * 4.0 * kbar]):
            assert np.min(np.abs(lam - root)) < 1e-3
    assert d["prediction_max_deviation"] < 1e-3
    # without the integral hover at the target is not an equilibrium
    today = load_scenario(SHIPPED)
    today.tracker.integral = None
    with pytest.raises(ValueError, match=r"com_offset.*without the tracker's integral"):
        linearize_scenario(today)


@pytest.mark.parametrize("tracker,extra", [
    ("!QuaternionPD {integral: {KI: 60.0, MI: [2, 2, 2], c: 4.0}}",
     "vehicle: {representation: quaternion}\nextraction: !QuaternionExtraction {}\n"),
    ("!LeeGeometric {integral: {KI: 100.0, MI: [2, 2, 2], c: 2.0}}", "")])
def test_linearize_the_other_trackers_with_the_integral(tracker, extra):
    sc = load_scenario(data=f"tracker: {tracker}\n{extra}"
                            "com_offset: {offset: [0.02, 0.03, 0.0]}\n")
    d = linearize_scenario(sc)
    assert d["verdict"] == "asymptotically stable" and d["tangent_dimension"] == 15
    assert d["prediction_max_deviation"] < 1e-3


DELAYED = """
initial: {{position: [0.0, 0.0, 0.0]}}
tracker: !ModifiedTrace {{{integral}}}
{offset}
sample_and_hold: {{period: 0.01, delay: 0.01, channels: [u2, u3, u4]}}
"""


def test_delay_margin_handles_the_attitude_integrator(tmp_path):
    """The Figure 5.x loop with its torque sampled and held (h = 10 ms): the open loop at the
    hold has the integrator's states; the margin is found, and is smaller with the integral
    (its phase lag at the lightly damped attitude mode)."""
    plain, mine = tmp_path / "plain.yaml", tmp_path / "integral.yaml"
    plain.write_text(DELAYED.format(integral="", offset=""))
    mine.write_text(DELAYED.format(integral="integral: {KI: 100.0, MI: [2, 2, 2], c: 4.0}",
                                   offset="com_offset: {offset: [0.02, 0.03, 0.0]}"))
    a = s.delay_margin(plain, simulate=False)
    b = s.delay_margin(mine, simulate=False)
    assert b.report["continuous_part"]["tangent_dimension"] == a.report["continuous_part"][
        "tangent_dimension"] + 3
    assert b.report["continuous_part"]["max_abs_state_derivative"] < 1e-12
    assert 0.3 * a.max_stable_delay_s < b.max_stable_delay_s < a.max_stable_delay_s


def test_delay_margin_of_the_chapter_6_loop_with_the_euler_integral(tmp_path):
    """Figure 6.3's hardware-in-the-loop run (moving mass held, h = 0.03 s, d = 0.2 s) with a
    small integral in Section 6.1's controller: the margin is found with the integrator's
    states, below (5.1)'s loop without it (0.243 s), still above the scenario's 0.2 s."""
    path = DIAGRAMS / "thesis" / "fig6_3_coaxial_hil.yaml"
    text = path.read_text()
    old = "tracker: !EulerTracker\n  K3: 0.017\n  K4: 0.017\n"
    assert old in text
    mine = tmp_path / "fig6_3_euler_integral.yaml"
    mine.write_text(text.replace(old, old + "  integral: {KI: 0.002, MI: [0.02, 0.02, 0.02], "
                                            "c: 0.2}\n"))
    a = s.delay_margin(path, simulate=False)
    b = s.delay_margin(mine, simulate=False)
    assert b.report["continuous_part"]["tangent_dimension"] == a.report["continuous_part"][
        "tangent_dimension"] + 3
    assert b.stable_at_scenario_delay
    assert 0.2 < b.max_stable_delay_s < a.max_stable_delay_s
