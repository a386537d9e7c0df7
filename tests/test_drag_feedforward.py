"""A drag-aware feed-forward (issue 22, item 3).

With ``controller_model.drag`` the translational stage takes T_d's derivatives along the
controller's model *with its drag* (:meth:`se3drake.blocks.environment.drag.Drag.force_rate`,
the controller's coefficients, the wind it reads):

* when the model is the plant (the same drag, a constant wind), Omega_d, dOmega_d/dt and
  T_d's jet are the derivatives along the closed loop: central differences along the
  whole loop's vector field at random states, for rotor drag (constant and thrust-scaled)
  and quadratic body drag (isotropic and per body axis), with (5.1) and with the
  integral law; without the drag model they are not;
* ``Drag.force_rate`` is the time derivative of ``Drag.force`` along a motion;
* at rest in a wind (the integral holding the drag at the target) Omega_d and
  dOmega_d/dt are zero, and (5.1) settles with kappa = |T_dx| / |thrust_x| = 1, where the
  drag-less feed-forward asks for more (kappa > 1);
* the block converts to AutoDiffXd and Expression with the wind input.
"""

import numpy as np
import pytest

import se3drake as s
from se3drake.blocks.control.systems import TranslationalController
from se3drake.blocks.environment.drag import Drag
from se3drake.core.geometry import E3, so3_exp
from se3drake.run.simulate import build, configure_simulator, initialize_context
from se3drake.scenarios.tracking import load_scenario
from se3drake.studies.robustness_predictions import attitude_bias_factor
from test_integral_action import TRACKERS, LoopProbe, assert_match
from test_scalar_conversion import check_conversions

MASS, GRAV = 2.0, 9.81
J_FULL = np.array([[1.2, 0.1, -0.05], [0.1, 1.0, 0.08], [-0.05, 0.08, 0.9]])
XBAR = np.array([0.5, -0.2, 0.3])
WIND = np.array([2.5, -1.0, 0.4])

DRAGS = {
    "rotor": Drag(rotor_drag=[0.3, 0.25, 0.1]),
    "rotor_thrust_scaled": Drag(rotor_drag=[0.3, 0.25, 0.1], thrust_scaled=True),
    "body_isotropic": Drag(area=0.08, cd=1.1),
    "body_per_axis": Drag(rotor_drag=[0.2, 0.2, 0.0], body_areas=[0.05, 0.07, 0.12]),
}
LAWS = {"nested_saturation": s.NestedSaturation,
        "integral": s.IntegralNestedSaturation}


def drag_loop(tracker, law, drag, model_drag, wind=WIND):
    rep, ex, tk = TRACKERS[tracker]
    plant = s.VehiclePlant(mass=MASS, inertia=J_FULL, representation=rep)
    model = None if model_drag is None else type("Model", (), {"drag": model_drag})()
    return s.build_position_loop(plant, LAWS[law](), ex(), s.AttitudeTracker(tk(), J_FULL),
                                 target_position=XBAR, log=False, drag=drag,
                                 wind=s.ConstantWind(list(wind)), controller_model=model)


def random_states(loop, rng, n):
    ctx = loop.diagram.CreateDefaultContext()
    tr = loop.translational
    out = []
    for k in range(n):
        x = XBAR + rng.normal(size=3) * 2.0
        v = WIND + rng.normal(size=3) * (0.5 if k % 2 else 5.0)
        att = np.diag([1.0, -1.0, -1.0]) if k == 0 else so3_exp(rng.normal(size=3) * 1.5)
        loop.plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(
            loop.plant.make_state(x, v, att, rng.normal(size=3) * 2.0))
        if tr.num_continuous_states():
            tr.GetMyMutableContextFromRoot(ctx).SetContinuousState(rng.uniform(-1.4, 1.4, 3))
        out.append(ctx.get_continuous_state_vector().CopyToVector())
    return out


def test_force_rate_is_the_derivative_of_the_force():
    rng = np.random.default_rng(4)
    for name, d in DRAGS.items():
        d.check()
        for _ in range(20):
            v, a, w = rng.normal(size=3) * 3, rng.normal(size=3) * 2, rng.normal(size=3)
            W, R = rng.normal(size=3), so3_exp(rng.normal(size=3))
            u1, du1 = rng.uniform(5.0, 30.0), rng.normal() * 10

            def F(t):
                Rt = R @ so3_exp(W * t)
                return d.force(v + a * t, w, Rt, u1 + du1 * t, MASS, GRAV)
            h = 1e-6
            fd = (F(h) - F(-h)) / (2 * h)
            exact = d.force_rate(v - w, a, R, W, u1, du1, MASS, GRAV)
            assert np.allclose(exact, fd, rtol=1e-6, atol=1e-8), (name, exact, fd)


@pytest.mark.parametrize("law", sorted(LAWS))
@pytest.mark.parametrize("drag", sorted(DRAGS))
@pytest.mark.parametrize("tracker", ["modified_trace", "lee_geometric", "quaternion_pd"])
def test_feedforward_is_exact_for_a_model_with_drag(tracker, drag, law):
    d = DRAGS[drag]
    loop = drag_loop(tracker, law, d, d)
    assert loop.translational.HasInputPort("wind_velocity")
    probe = LoopProbe(loop)
    rng = np.random.default_rng(abs(hash((tracker, drag, law))) % 2**32)
    for k, x in enumerate(random_states(loop, rng, 6)):
        assert_match(probe.compare(0.0, x), 1e-6, (tracker, drag, law, k))


def test_feedforward_without_the_drag_model_is_not_exact():
    loop = drag_loop("modified_trace", "nested_saturation", DRAGS["rotor"], None)
    assert not loop.translational.HasInputPort("wind_velocity")
    probe = LoopProbe(loop)
    worst = 0.0
    for x in random_states(loop, np.random.default_rng(9), 6):
        pairs = probe.compare(0.0, x)
        exact, fd = pairs["Omega_d"]
        worst = max(worst, np.max(np.abs(exact - fd)) / (1.0 + np.max(np.abs(fd))))
    assert worst > 1e-2, worst


def _rest_in_the_wind(loop, ctx, iterations=30):
    """The integral law holding the drag at the target, at rest (v = 0, Omega = 0), the
    attitude R_d: a fixed point of R <- R_d(T_d), z <- z*(F(R))."""
    tr, ex, plant = loop.translational, loop.extraction, loop.plant
    law = tr.law
    drag = tr.drag if tr.drag is not None else DRAGS["rotor"]
    R, u1 = np.eye(3), MASS * GRAV
    for _ in range(iterations):
        F = drag.force(np.zeros(3), WIND, R, u1, MASS, GRAV)
        z = law.equilibrium_integral(F / MASS)
        plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(
            plant.make_state(XBAR, np.zeros(3), R, np.zeros(3)))
        tr.GetMyMutableContextFromRoot(ctx).SetContinuousState(z)
        ref = ex.GetOutputPort("attitude_reference").Eval(ex.GetMyContextFromRoot(ctx))
        R, u1 = ref[1:10].reshape(3, 3), ref[0]
    return ex.GetOutputPort("attitude_reference").Eval(ex.GetMyContextFromRoot(ctx))


def test_at_rest_in_a_wind_omega_d_is_zero_with_the_drag_model():
    d = DRAGS["rotor_thrust_scaled"]
    loop = drag_loop("modified_trace", "integral", d, d)
    ctx = loop.diagram.CreateDefaultContext()
    ref = _rest_in_the_wind(loop, ctx)
    f = loop.diagram.EvalTimeDerivatives(ctx).CopyToVector()
    assert np.max(np.abs(f)) < 1e-12           # an equilibrium of the whole loop
    assert np.max(np.abs(ref[10:16])) < 1e-12  # Omega_d = dOmega_d/dt = 0
    # the same state with the drag-less model: the model accelerates at F/m, Omega_d != 0
    plain = drag_loop("modified_trace", "integral", d, None)
    pctx = plain.diagram.CreateDefaultContext()
    pctx.SetContinuousState(ctx.get_continuous_state_vector().CopyToVector())
    pref = plain.extraction.GetOutputPort("attitude_reference").Eval(
        plain.extraction.GetMyContextFromRoot(pctx))
    assert np.max(np.abs(pref[10:13])) > 1e-2


KAPPA = """
vehicle: {{mass: 2.0}}
initial: {{position: [0.0, 0.0, 0.0]}}
translational: !NestedSaturation {{}}
tracker: !ModifiedTrace {{KR: 20.0, KOmega: 8.0}}
drag: {{rotor_drag: [0.3, 0.3, 0.0]}}
wind: !ConstantWind {{velocity: [3.0, 0.0, 0.0]}}
simulation: {{duration: 40.0}}
{model}
"""


def _kappa(text):
    """kappa = |T_dx| / |thrust_x| at the end of a run, and the final offset."""
    from pydrake.systems.analysis import Simulator
    sc = load_scenario(data=text)
    loop = build(sc, log=False)
    sim = Simulator(loop.diagram)
    configure_simulator(sim, sc.simulation)
    ctx = sim.get_mutable_context()
    initialize_context(sc, loop, ctx)
    sim.Initialize()
    sim.AdvanceTo(sc.simulation.duration)
    tr = loop.translational
    Td = tr.GetOutputPort("tx_jet").Eval(tr.GetMyContextFromRoot(ctx))[0:3]
    pctx = loop.plant.GetMyContextFromRoot(ctx)
    x = pctx.get_continuous_state_vector().CopyToVector()
    u = loop.plant.GetInputPort("control").Eval(pctx)
    thrust = -u[0] * (loop.plant.rotation_from_state(x) @ E3)
    return abs(Td[0]) / abs(thrust[0]), float(np.linalg.norm(x[0:3]))


def test_kappa_is_one_when_the_model_knows_the_drag():
    """(5.1) at rest in a 3 m/s wind, with a softer attitude loop (K_R = 20): the drag-less
    feed-forward asks for kappa = 1 + (K_Omega k1 + J k2) / (K_R (tr A - a_j)) times the
    force (se3drake.studies.robustness_predictions.attitude_bias_factor); the drag-aware one
    for the force itself."""
    k0, e0 = _kappa(KAPPA.format(model=""))
    k1, e1 = _kappa(KAPPA.format(model="controller_model: {drag: {rotor_drag: [0.3, 0.3, 0.0]}}"))
    assert k0 > 1.05
    assert k1 == pytest.approx(1.0, abs=1e-6)
    assert e1 < e0                     # the law asks less, so the offset is smaller
    # a model with half the drag misses half the force: kappa - 1 halves, as predicted
    half = KAPPA.format(model="controller_model: {drag: {rotor_drag: [0.15, 0.15, 0.0]}}")
    k2, e2 = _kappa(half)
    assert k2 - 1.0 == pytest.approx(0.5 * (k0 - 1.0), rel=0.05)
    for text, k, e in ((KAPPA.format(model=""), k0, e0), (half, k2, e2)):
        assert attitude_bias_factor(load_scenario(data=text), e, 0) == pytest.approx(k, rel=1e-2)


def test_translational_controller_with_a_drag_model_converts():
    XV = np.array([0.3, -0.2, 0.5, 0.1, 0.2, -0.3])
    R = so3_exp([0.2, -0.3, 0.4])
    RW = np.concatenate([R.reshape(9), [0.3, -0.1, 0.2]])
    for law, d in ((s.NestedSaturation(), DRAGS["rotor_thrust_scaled"]),
                   (s.IntegralNestedSaturation(), DRAGS["body_per_axis"])):
        tr = TranslationalController(law, MASS, GRAV, XBAR, drag=d)
        point = {"inputs": [("translational_state", XV), ("rotational_state", RW),
                            ("wind_velocity", WIND)]}
        if tr.num_continuous_states():
            point["state"] = np.array([0.3, -0.5, 1.2])
        check_conversions(tr, point)
