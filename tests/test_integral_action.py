"""Integral action in the translational stage (issue 22, item 1):
:class:`~se3drake.blocks.control.integral_saturation.IntegralNestedSaturation`.

* its conditions are checked at construction, naming the condition;
* the bound of Section 5.1 holds for every state, wound-up integrators and saturated
  arguments included (the attitude stage's conditions are untouched);
* the anti-windup rule: no leak near an equilibrium, every integrator state past
  Z = (MI + M1)/2 is pulled back, whatever the errors;
* T_d's jet includes the integrator's dynamics: Omega_d, dOmega_d/dt, dT_d/dt and
  d2T_d/dt2 are the derivatives along the closed loop (central differences along the
  whole loop's vector field, the integrator's state included), regulating and tracking;
* the hover equilibrium with z* holding a constant acceleration is an equilibrium;
  ``linearize`` reports the integrator's states and the design's cubic;
* a constant wind and a mass error leave no offset (final error < 1e-3 m) where (5.1)
  leaves one; both backends agree.
"""

import numpy as np
import pytest

import se3drake as s
from se3drake.blocks.control.integral_saturation import INTEGRAND_PEAK, IntegralNestedSaturation
from se3drake.blocks.control.systems import TranslationalController
from se3drake.core.files import DIAGRAMS
from se3drake.core.geometry import E3, so3_exp
from se3drake.run.simulate import run
from se3drake.studies.stability import linearize_scenario
from se3drake.scenarios.tracking import load_scenario
from test_feedforward_exact import CircleSource

MASS, GRAV = 2.0, 9.81
J_FULL = np.array([[1.2, 0.1, -0.05], [0.1, 1.0, 0.08], [-0.05, 0.08, 0.9]])
XBAR = np.array([0.5, -0.2, 0.3])
H = 1e-5
THESIS_MISMATCH = DIAGRAMS / "design" / "thesis_mass_mismatch_integral.yaml"
CRAZYFLIE_WIND = DIAGRAMS / "design" / "crazyflie_wind_integral.yaml"


def _law(**kw):
    return IntegralNestedSaturation(**kw).check(GRAV)


# -- conditions -----------------------------------------------------------------------

@pytest.mark.parametrize("fields,match", [
    ({"MI": [1.0, 2.0, 1.0]}, r"MIj < M1j fails on axis j=2: MI2 = 2, M12 = 2"),
    ({"MI": [1.0, 1.0, 2.5]}, r"MIj < M1j fails on axis j=3"),
    ({"KI": [0.5, 0.0, 0.5]}, r"KI must be > 0"),
    ({"MI": [-1.0, 1.0, 1.0]}, r"MI must be > 0"),
    ({"M1": [2.0, 2.6, 2.0]}, r"IntegralNestedSaturation: condition M1j < M2j/2 .* j=2"),
    ({"M2": [5.0, 5.0, 9.9]}, r"IntegralNestedSaturation: condition M23 < g"),
    ({"KI": [0.5, 0.5]}, r"KI"),
])
def test_conditions_are_checked_at_construction(fields, match):
    with pytest.raises(ValueError, match=match):
        IntegralNestedSaturation(**fields).check(GRAV)
    with pytest.raises(ValueError, match=match):
        TranslationalController(IntegralNestedSaturation(**fields), MASS, GRAV)


def test_a_bad_gain_in_a_scenario_names_the_key():
    with pytest.raises(s.InputError, match=r"translational \(!IntegralNestedSaturation\).*MIj < M1j"):
        load_scenario(data="translational: !IntegralNestedSaturation {MI: [3, 3, 3]}\n")
    with pytest.raises(s.InputError, match=r"translational.*unknown key.*IntegralNestedSaturation"):
        load_scenario(data="translational: !IntegralNestedSaturation {Ki: [1, 1, 1]}\n")


# -- the bound of Section 5.1, for every state ----------------------------------------

def _td(law, e, v, z, m, g, reference=None):
    """T_d of the law (the jet's callables along a point mass)."""
    return law.thrust_jet(e, v, m, g, lambda T: g * E3 + T / m,
                          lambda T, dT: dT / m, reference=reference, integral=z)[0]


def test_section_5_1_bound_holds_for_every_state_wound_up_integrators_included():
    rng = np.random.default_rng(1)
    laws = [_law(), _law(M1=[1.0, 1.0, 1.0], M2=[3.0, 3.0, 3.0], K1=[4.0] * 3, K2=[2.0] * 3,
                         KI=[4.0] * 3, MI=[0.9] * 3),
            _law(M1=[2.0, 2.0, 2.8], M2=[5.0, 5.0, 6.0], KI=[0.5, 0.5, 1.0], MI=[1.0, 1.0, 2.6])]
    worst = 0.0
    for law in laws:
        M2 = np.asarray(law.M2, dtype=float)
        for k in range(4000):
            m = rng.uniform(0.01, 10.0)
            scale = 10.0 ** rng.uniform(-3, 3)        # small errors to saturated ones
            e, v = rng.normal(size=3) * scale, rng.normal(size=3) * scale
            # the integrator anywhere: inside MI, at the windup bound, wound far past it
            z = rng.normal(size=3) * (10.0 ** rng.uniform(-2, 3))
            ref = None
            if k % 2:
                ad = rng.normal(size=3) * 3.0
                ad[2] = rng.uniform(-5.0, 0.99 * (GRAV - M2[2]))
                ref = (rng.normal(size=3), ad, rng.normal(size=3), rng.normal(size=3))
            Td = np.asarray(_td(law, e, v, z, m, GRAV, ref), dtype=float)
            ad = np.zeros(3) if ref is None else ref[1]
            inner = -Td / m - (GRAV * E3 - ad)             # = sigma2(.), per axis
            assert np.all(np.abs(inner) <= M2 * (1 + 1e-12)), (law, e, v, z, inner)
            # condition (i): the third component stays negative, |T_d| away from zero
            assert Td[2] <= -m * (GRAV - ad[2] - M2[2]) * (1 - 1e-12) < 0.0
            assert np.linalg.norm(Td) >= m * (GRAV - ad[2] - M2[2]) * (1 - 1e-12)
            assert np.linalg.norm(Td) <= m * (np.linalg.norm(GRAV * E3 - ad)
                                              + np.linalg.norm(M2)) * (1 + 1e-12)
            worst = max(worst, float(np.max(np.abs(inner) / M2)))
    assert worst > 0.999999        # the samples reached the saturated corners


def test_wound_up_integrator_saturates_sigma2_but_not_past_the_bound():
    law = _law()
    for z in (1e3, -1e3, 1e8):
        Td = np.asarray(_td(law, np.zeros(3), np.zeros(3), np.full(3, z), MASS, GRAV), float)
        assert np.allclose(-Td / MASS - GRAV * E3, np.sign(z) * 5.0, rtol=1e-12)
        assert Td[2] <= -MASS * (GRAV - 5.0) * (1 - 1e-12)


# -- the anti-windup rule ---------------------------------------------------------------

def test_integrator_has_no_leak_near_an_equilibrium_and_is_pulled_back_past_the_bound():
    law = _law()
    M1, MI = np.asarray(law.M1, float), np.asarray(law.MI, float)
    Z = law.windup_bound()
    assert np.allclose(Z, 0.5 * (M1 + MI))
    rng = np.random.default_rng(2)
    # at zero error the integrator is at rest for every |z| <= MI: a pure integrator there
    for _ in range(200):
        z = rng.uniform(-1.0, 1.0, size=3) * MI
        assert np.all(law.integral_rate(np.zeros(3), np.zeros(3), z) == 0.0)
    # past Z it is pulled back whatever the errors (the leak beats the largest integrand)
    for _ in range(2000):
        e, v = rng.normal(size=3) * 10.0 ** rng.uniform(-3, 2), rng.normal(size=3) * 3
        z = np.sign(rng.normal(size=3)) * (Z + 10.0 ** rng.uniform(-6, 2))
        dz = law.integral_rate(e, v, z)
        assert np.all(np.sign(z) * dz < 0.0), (e, v, z, dz)
    # and the integrand is bounded by G M1 and vanishes when sigma1 saturates
    e = np.array([1e-3, 2.0, 30.0])
    dz = law.integral_rate(e, np.zeros(3), np.zeros(3))
    assert np.all(np.abs(dz) <= 0.5 * INTEGRAND_PEAK * M1 * (1 + 1e-12))
    assert abs(dz[2]) < 1e-11 and dz[0] == pytest.approx(0.5 * 1e-3, rel=1e-6)


def test_holding_limit_and_equilibrium_integral():
    law = _law()
    lim = law.holding_limit()
    assert np.allclose(lim, 5.0 * np.tanh(1.0 / 5.0))
    d = np.array([0.3, -0.9, 0.0]) * lim
    z = law.equilibrium_integral(d)
    # at zero error and z*, sigma2(z*) supplies delta: T_d = -m (g e3 - delta)... and the
    # point mass m dv/dt = m (g e3 + delta) + T_d is at rest, with the integrator at rest
    Td = np.asarray(_td(law, np.zeros(3), np.zeros(3), z, MASS, GRAV), float)
    assert np.allclose(MASS * (GRAV * E3 + d) + Td, 0.0, atol=1e-12)
    assert np.all(law.integral_rate(np.zeros(3), np.zeros(3), z) == 0.0)
    with pytest.raises(ValueError, match="axis 2 exceeds what the integral holds"):
        law.equilibrium_integral([0.0, 1.01 * lim[1], 0.0])


def test_linear_design_is_stable_and_checked_for_a_controller_model():
    law = _law()
    p = law.linear_polynomials()
    assert np.allclose(p[0], [1.0, 2.0, 1.5, 0.5])          # (s + 1)(s^2 + s + 1/2)
    assert np.allclose(sorted(np.roots(p[0]).real), [-1.0, -0.5, -0.5])
    assert np.allclose(np.linalg.eigvals(law.linear_matrix()).real.max(), -0.5)
    # stable for a >= 1/2 whatever KI; with a tiny rho (a controller believing the vehicle
    # far lighter than it is) a large KI is refused, naming the axis
    _law(KI=[50.0] * 3).check_model(rho=0.5)
    with pytest.raises(ValueError, match="unstable on axis 1"):
        _law(KI=[50.0] * 3).check_model(rho=0.05)


# -- the jet along the closed loop (the integrator's dynamics included) ----------------

TRACKERS = {
    "modified_trace": ("rotation_matrix",
                       lambda: s.RotationExtraction(s.LookAtPoint([8.0, -3.0, 0.5])),
                       lambda: s.ModifiedTrace()),
    "quaternion_pd": ("quaternion", lambda: s.QuaternionExtraction(theta=np.pi),
                      lambda: s.QuaternionPD()),
    "lee_geometric": ("rotation_matrix",
                      lambda: s.RotationExtraction(s.ConstantHeading([1.0, 0.0, 0.0])),
                      lambda: s.LeeGeometric()),
}


class LoopProbe:
    """The extraction's and the translational stage's outputs at (t, whole loop state),
    and their central differences along the whole loop's vector field."""

    def __init__(self, loop):
        self.loop = loop
        self.ctx = loop.diagram.CreateDefaultContext()
        self.rep = loop.extraction.representation

    def at(self, t, x):
        self.ctx.SetTime(t)
        self.ctx.SetContinuousState(x)
        ex, tr = self.loop.extraction, self.loop.translational
        return dict(
            ref=ex.GetOutputPort("attitude_reference").Eval(
                ex.GetMyContextFromRoot(self.ctx)).copy(),
            tx=tr.GetOutputPort("tx_jet").Eval(tr.GetMyContextFromRoot(self.ctx)).copy(),
            f=self.loop.diagram.EvalTimeDerivatives(self.ctx).CopyToVector())

    def compare(self, t, x, h=H):
        p0 = self.at(t, x)
        pp, pm = self.at(t + h, x + h * p0["f"]), self.at(t - h, x - h * p0["f"])
        A, W, W1 = split(self.rep, p0["ref"])
        Ap, Wp, _ = split(self.rep, pp["ref"])
        Am, Wm, _ = split(self.rep, pm["ref"])
        d = (pp["tx"] - pm["tx"]) / (2 * h)
        return {"Omega_d": (W, rate(self.rep, A, Ap, Am, h)),
                "dOmega_d": (W1, (Wp - Wm) / (2 * h)),
                "dT_d": (p0["tx"][3:6], d[0:3]),
                "d2T_d": (p0["tx"][6:9], d[3:6])}


def split(rep, r):
    if rep == "rotation_matrix":
        return r[1:10].reshape(3, 3), r[10:13], r[13:16]
    return r[1:5], r[5:8], r[8:11]


def rate(rep, A, Ap, Am, h):
    from se3drake.core.geometry import quat_conjugate, quat_multiply
    dA = (Ap - Am) / (2 * h)
    if rep == "rotation_matrix":
        M = A.T @ dA
        return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
    return 2.0 * quat_multiply(quat_conjugate(A), dA)[1:4]


def assert_match(pairs, rtol, label):
    for key, (exact, fd) in pairs.items():
        err = np.max(np.abs(exact - fd))
        assert err <= rtol * (1.0 + np.max(np.abs(exact))), (label, key, exact, fd, err)


def integral_loop(tracker, law=None, reference=None, **kw):
    rep, ex, tk = TRACKERS[tracker]
    plant = s.VehiclePlant(mass=MASS, inertia=J_FULL, representation=rep)
    return s.build_position_loop(plant, law or IntegralNestedSaturation(), ex(),
                                 s.AttitudeTracker(tk(), J_FULL), target_position=XBAR,
                                 log=False, reference=reference, **kw)


def random_loop_states(loop, rng, n, z_scale):
    plant = loop.plant
    ctx = loop.diagram.CreateDefaultContext()
    tr_ctx = loop.translational.GetMyMutableContextFromRoot(ctx)
    out = []
    for k in range(n):
        x = XBAR + rng.normal(size=3) * (0.5 if k % 3 == 0 else 3.0)
        v = rng.normal(size=3) * (0.5 if k % 2 else 4.0)
        att = (np.diag([1.0, -1.0, -1.0]) if k == 0 else so3_exp(rng.normal(size=3) * 2.0))
        plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(
            plant.make_state(x, v, att, rng.normal(size=3) * 2.0))
        # inside MI, and past it where the leak acts (|z| up to 1.4 M1)
        tr_ctx.SetContinuousState(rng.uniform(-z_scale, z_scale, size=3))
        out.append(ctx.get_continuous_state_vector().CopyToVector())
    return out


@pytest.mark.parametrize("tracker", sorted(TRACKERS))
def test_jet_includes_the_integrator_dynamics(tracker):
    loop = integral_loop(tracker)
    assert loop.translational.num_continuous_states() == 3
    probe = LoopProbe(loop)
    rng = np.random.default_rng(abs(hash(tracker)) % 2**32)
    moved = 0.0
    for k, x in enumerate(random_loop_states(loop, rng, 12, z_scale=2.8)):
        pairs = probe.compare(0.0, x)
        assert_match(pairs, 1e-6, (tracker, k))
        moved = max(moved, np.max(np.abs(pairs["dOmega_d"][0])))
    assert moved > 0.5


def test_jet_without_the_integrator_dynamics_would_not_be_exact():
    """Near the target with a charged integrator, T_d's rate is mostly dz/dt: dropping it
    (the state frozen) misses the derivative along the loop."""
    loop = integral_loop("modified_trace")
    probe = LoopProbe(loop)
    x = random_loop_states(loop, np.random.default_rng(3), 1, 0.0)[0]
    x[0:3] = XBAR + np.array([0.4, -0.3, 0.2])
    x[-3:] = [0.5, -0.7, 0.9]
    p0 = probe.at(0.0, x)
    f = p0["f"].copy()
    f[-3:] = 0.0
    frozen = (probe.at(H, x + H * f)["tx"][0:3] - probe.at(-H, x - H * f)["tx"][0:3]) / (2 * H)
    assert np.max(np.abs(frozen - p0["tx"][3:6])) > 1e-2
    assert_match(probe.compare(0.0, x), 1e-6, "charged")


@pytest.mark.parametrize("tracker", ["modified_trace", "lee_geometric"])
def test_tracking_jet_includes_the_integrator_dynamics(tracker):
    loop = integral_loop(tracker, reference=CircleSource())
    probe = LoopProbe(loop)
    rng = np.random.default_rng(13)
    for k, x in enumerate(random_loop_states(loop, rng, 8, z_scale=2.5)):
        t = rng.uniform(0.0, 20.0)
        assert_match(probe.compare(t, x), 1e-6, (tracker, k, t))


# -- equilibrium and linearize -----------------------------------------------------------

def test_linearize_reports_the_integrator_states_and_the_design():
    sc = load_scenario(data="translational: !IntegralNestedSaturation {}\n"
                            "extraction: !RotationExtraction {heading: !ConstantHeading "
                            "{direction: [1.0, 0.0, 0.0]}}\n")
    d = linearize_scenario(sc)
    assert d["tangent_dimension"] == 15 and d["verdict"] == "asymptotically stable"
    assert any("integral" in m["lives_in"] for m in d["modes"])
    lam = np.array([complex(*z) for z in d["eigenvalues"]])
    for root in np.roots([1.0, 2.0, 1.5, 0.5]):             # the design's cubic, per axis
        assert np.sum(np.abs(lam - root) < 1e-6) == 3
    assert d["prediction_max_deviation"] < 1e-6


def test_linearize_a_mass_mismatch_held_by_the_integral():
    """With integral action hover at the target is an equilibrium of the mismatched loop
    (z* holds the thrust error); the report linearises there.  The design's cubic with
    ``a = rho sigma2'(z*)`` predicts the translational poles to about 1e-2 (not to
    round-off: the feed-forward differentiates the controller's model, which at hover
    believes it accelerates at ``g - m g / m_c`` and responds to a tilt as ``u1 / m_c``, so
    the jet couples attitude and position a little: the attitude poles move by about 0.2)."""
    sc = load_scenario(THESIS_MISMATCH)
    d = linearize_scenario(sc)
    assert d["verdict"] == "asymptotically stable"
    assert np.max(np.abs(d["equilibrium"]["integral"])) > 1.0
    lam = np.array([complex(*z) for z in d["eigenvalues"]])
    law = sc.translational
    delta = np.array([0.0, 0.0, 2.0 * GRAV / 2.4 - GRAV])
    for p in law.linear_polynomials(rho=2.4 / 2.0, delta=delta):
        for root in np.roots(p):
            assert np.min(np.abs(lam - root)) < 1e-2


# -- no steady offset ----------------------------------------------------------------------

def _final_error(sc, backend=None, duration=None):
    r = run(sc, progress=False, backend=backend, duration=duration)
    xd = np.asarray(sc.target_position, dtype=float)
    return float(np.linalg.norm(r.x[-1] - xd)), r


WIND = """
vehicle: {{mass: 2.0}}
initial: {{position: [1.0, 1.0, 1.0]}}
translational: {law}
drag: {{rotor_drag: [0.3, 0.3, 0.0]}}
wind: !ConstantWind {{velocity: [{w}, 0.0, 0.0]}}
simulation: {{duration: 40.0}}
"""


def test_wind_up_to_the_margin_leaves_no_offset():
    """A constant wind whose drag is 90 % of the integral's holding limit M2 tanh(MI/M2)
    (with the attitude bias of the drag-less feed-forward, kappa = 1.04): (5.1) settles
    downwind, the integral at the target."""
    law = IntegralNestedSaturation()
    w = 0.9 * law.holding_limit()[0] * MASS / 0.3 / 1.04
    today, _ = _final_error(load_scenario(data=WIND.format(law="!NestedSaturation {}", w=w)))
    fixed, r = _final_error(load_scenario(data=WIND.format(
        law="!IntegralNestedSaturation {}", w=w)))
    assert today > 0.5
    assert fixed < 1e-3
    # the integrator ends inside its no-leak range, holding the drag
    assert r.status == "completed"


def test_mass_mismatch_leaves_no_offset_where_nested_saturation_leaves_one():
    sc = load_scenario(THESIS_MISMATCH)
    fixed, _ = _final_error(sc)
    assert fixed < 1e-3
    today = load_scenario(THESIS_MISMATCH)
    today.translational = s.NestedSaturation()
    off, r = _final_error(today)
    # (5.1) settles where sigma2(sigma1(K1 e)) supplies the thrust error
    delta = abs(2.0 * GRAV / 2.4 - GRAV)
    predicted = 2.0 * np.arctanh(2.5 * np.arctanh(delta / 5.0))
    assert off == pytest.approx(predicted, rel=1e-3)


def test_crazyflie_in_a_3_mps_wind_with_integral_action_reaches_the_target():
    sc = load_scenario(CRAZYFLIE_WIND)
    fixed, _ = _final_error(sc)
    assert fixed < 1e-3
    today = load_scenario(CRAZYFLIE_WIND)
    today.translational = s.NestedSaturation(M1=[1.0] * 3, M2=[3.0] * 3, K1=[4.0] * 3,
                                             K2=[2.0] * 3)
    off_ff, _ = _final_error(today)        # (5.1) with the drag-aware feed-forward
    today.controller_model = None
    off, _ = _final_error(today)           # (5.1) as shipped in hover_crazyflie
    # the feed-forward alone lowers the force (5.1) must ask for (kappa -> 1), the
    # integral removes the offset
    assert off > 0.3 and 0.1 < off_ff < off


def test_compiled_backend_equals_the_diagram_with_the_integrator():
    sc = load_scenario(THESIS_MISMATCH)
    a = run(sc, duration=3.0, progress=False, backend="diagram")
    b = run(sc, duration=3.0, progress=False, backend="compiled")
    assert b.backend == "compiled" and a.steps == b.steps
    assert np.max(np.abs(a.state - b.state)) < 1e-9


def test_delay_margin_handles_the_integrator_states(tmp_path):
    """Chapter 6's sampled-data loop (Figure 6.3, hardware in the loop) with a small
    integral: the open loop at the hold has the integrator's states, the margin is
    found and is a little smaller than (5.1)'s (the price of the integral's phase lag)."""
    path = DIAGRAMS / "thesis" / "fig6_3_coaxial_hil.yaml"
    text = path.read_text()
    plain = s.delay_margin(path, simulate=False).max_stable_delay_s
    law = ("translational: !IntegralNestedSaturation\n  M1: [1.0, 1.0, 1.0]\n"
           "  M2: [3.0, 3.0, 3.0]\n  K1: [0.2, 0.2, 0.2]\n  K2: [0.2, 0.2, 0.2]\n"
           "  KI: [0.01, 0.01, 0.01]\n  MI: [0.5, 0.5, 0.5]\n")
    start = text.index("translational: !NestedSaturation")
    end = text.index("\n", text.index("K2:", start)) + 1
    mine = tmp_path / "fig6_3_integral.yaml"
    mine.write_text(text[:start] + law + text[end:])
    r = s.delay_margin(mine, simulate=False)
    assert r.stable_at_scenario_delay
    assert 0.5 * plain < r.max_stable_delay_s < plain
