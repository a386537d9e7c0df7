"""Wind, drag and model mismatch as scenario keys plugged into any shipped loop (issue 13).

A constant wind through rotor drag is a force on the vehicle; at rest the loop settles
where its saturated feedback supplies it.  A controller that believes the wrong mass
settles where its position term supplies the thrust deficit.  Both offsets are predicted
here from the laws themselves (the translational law, the extraction, the drag law) and
compared with the run; ``Linearize`` sees the drag (its damping moves the translational
poles as the point-mass model predicts); the compiled loop with wind and drag equals the
diagram on every shipped position loop.
"""

from pathlib import Path

import numpy as np
import pytest
from loop_structures import one_of_each_structure

from se3drake.core.geometry import E3
from se3drake.scenarios.tracking import load_scenario
from se3drake.run.simulate import run
from se3drake.run.summary import summarize

ROOT = Path(__file__).resolve().parents[1]
BASE = ("name: {name}\ninitial: {{position: [0.0, 0.0, 0.0], "
        "attitude: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}}\nsimulation: {{duration: {T}}}\n")


def _rest_point(sc):
    """The position error e at which the loop is at rest (v = 0, Omega = 0): the
    vehicle's weight, the drag of the wind and the thrust T_d(e) of the translational
    law (with the extraction's attitude R(T_d), u1 = |T_d|) balance.  Newton's method
    on the 3 unknowns, derivatives by central differences."""
    from se3drake.scenarios.tracking import controller_value
    v = sc.vehicle
    law = sc.translational.check(controller_value(sc, "gravity"))
    mc, gc = controller_value(sc, "mass"), controller_value(sc, "gravity")
    ex = sc.extraction.check()
    w = np.zeros(3) if sc.wind is None else np.asarray(sc.wind.velocity, float)
    drag = sc.drag

    def residual(e):
        z = np.zeros(3)
        T, _, _ = law.thrust_jet(e, z, mc, gc, lambda T0: z, lambda T0, T1: z)
        R = np.asarray(ex.reference((T, z, z), (e, z, z))[1]).reshape(3, 3)
        F = np.zeros(3) if drag is None else np.asarray(
            drag.force(z, w, R, np.linalg.norm(T), v.mass, v.gravity), float)
        return v.mass * v.gravity * E3 - np.linalg.norm(T) * R[:, 2] + F

    e = np.zeros(3)
    for _ in range(50):
        r = residual(e)
        Jm = np.column_stack([(residual(e + h) - residual(e - h)) / 2e-7
                              for h in np.eye(3) * 1e-7])
        step = np.linalg.solve(Jm, r)
        e = e - step
        if np.linalg.norm(step) < 1e-13:
            break
    return e


def _wind_run(speed):
    sc = load_scenario(data=BASE.format(name="wind", T=40.0)
                       + f"wind: !ConstantWind {{velocity: [{speed}, {0.4 * speed}, 0.0]}}\n"
                       "drag: {rotor_drag: [0.4, 0.3, 0.2]}\n")
    return sc, run(sc, progress=False)


def test_a_constant_wind_through_drag_is_a_force_the_loop_holds_off_downwind():
    """At rest the applied thrust balances weight and drag (m g e3 - u1 R e3 + F = 0),
    with u1 = |T_d(e)| of the law; the offset lies downwind and grows with the wind.

    The rest attitude is *not* R_d: the translational jet takes the acceleration along
    the model (4.1)-(4.2), which has no drag, so it sees -F/m and its Omega_d is not
    zero at rest (Remark 4.3.2's exactness holds for the modelled loop only)."""
    from se3drake.run.simulate import build
    offsets = []
    for speed in (1.0, 3.0, 5.0):
        sc, res = _wind_run(speed)
        x, R, u1 = res.x[-1], res.R[-1], res.u[-1, 0]
        assert np.linalg.norm(res.v[-1]) < 1e-6                # at rest
        w = np.asarray(sc.wind.velocity, float)
        F = sc.drag.force(np.zeros(3), w, R, u1, 2.0, 9.81)
        assert 2.0 * 9.81 * E3 - u1 * R[:, 2] + F == pytest.approx(np.zeros(3), abs=1e-6)
        law = sc.translational.check(9.81)
        z = np.zeros(3)
        T, _, _ = law.thrust_jet(x, z, 2.0, 9.81, lambda T0: z, lambda T0, T1: z)
        assert u1 == pytest.approx(np.linalg.norm(T), rel=1e-9)
        assert x[:2] @ w[:2] > 0                               # downwind
        offsets.append(np.linalg.norm(x[:2]))
        # the feed-forward of the unmodelled force: Omega_d != 0 at rest
        loop = build(sc, log=False)
        ctx = loop.diagram.CreateDefaultContext()
        loop.plant.GetMyContextFromRoot(ctx).SetContinuousState(res.state[-1])
        ref = loop.extraction.GetOutputPort("attitude_reference").Eval(
            loop.extraction.GetMyContextFromRoot(ctx))
        assert np.linalg.norm(ref[10:13]) > 1e-3
    assert offsets[0] < offsets[1] < offsets[2]
    # small wind: the linear regime, e ~ F / (m kp) to first order in the wind
    assert offsets[0] == pytest.approx(np.linalg.norm(np.diag([0.4, 0.3])
                                                      @ np.array([1.0, 0.4])) / 2.0,
                                       rel=0.15)


def test_a_wrong_mass_in_the_controller_gives_the_predicted_offset():
    """m = 2 kg, the controller believes 1.8 kg: sigma2(sigma1(K1 e3)) = g (m/m_c - 1)."""
    sc = load_scenario(data=BASE.format(name="mass", T=40.0)
                       + "controller_model: {mass: 1.8}\n")
    s = summarize(run(sc, progress=False))
    law = sc.translational.check(9.81)
    M1, M2, K1 = law.M1[2], law.M2[2], law.K1[2]
    need = 9.81 * (2.0 / 1.8 - 1.0)
    e3 = M1 * np.arctanh(M2 * np.arctanh(need / M2) / M1) / K1
    assert s["final_position_error_m"] == pytest.approx(e3, rel=1e-4)
    assert e3 == pytest.approx(np.linalg.norm(_rest_point(sc)), rel=1e-9)
    exact = summarize(run(load_scenario(data=BASE.format(name="exact", T=40.0)),
                          progress=False))
    assert exact["final_position_error_m"] < 1e-4          # no mismatch: no offset


def test_the_controller_model_reaches_the_stages_not_the_plant():
    from se3drake.run.simulate import build
    sc = load_scenario(data=BASE.format(name="m", T=1.0)
                       + "controller_model: {mass: 1.5, inertia: [[2, 0, 0], [0, 2, 0], "
                       "[0, 0, 2]], gravity: 9.7}\n")
    loop = build(sc, log=False)
    assert loop.plant.mass == 2.0 and loop.plant.gravity == 9.81
    assert loop.translational.mass == 1.5 and loop.translational.gravity == 9.7
    assert np.allclose(loop.tracker.inertia, 2 * np.eye(3))


def test_linearize_sees_the_drag():
    """Linear drag D on the point mass: e'' = -kp e - (kd + d/m) e' per axis, so the
    translational poles move to the roots of s^2 + (kd + d/m) s + kp."""
    from se3drake.studies.stability import linearize_scenario
    d = 0.8
    sc = load_scenario(data=BASE.format(name="lin", T=1.0)
                       + f"drag: {{rotor_drag: [{d}, {d}, {d}]}}\n")
    rep = linearize_scenario(sc)
    assert rep["verdict"] == "asymptotically stable"
    lam = np.array([complex(*z) for z in rep["eigenvalues"]])
    kp, kd = sc.translational.linear_gains()
    for j in range(3):
        for root in np.roots([1.0, kd[j] + d / 2.0, kp[j]]):
            assert np.min(np.abs(lam - root)) < 1e-6, (root, lam)


@pytest.mark.parametrize("path", one_of_each_structure(), ids=lambda p: Path(p).stem)
def test_wind_and_drag_plug_into_every_shipped_loop(path):
    """One scenario key each; compiled equals diagram over a short run, on one shipped
    file of each loop structure (tests/loop_structures.py: the others differ in numbers)."""
    text = Path(path).read_text()
    import re
    text = re.sub(r"^(wind|drag):.*$", "", text, flags=re.M)
    text += ("\nwind: !GustWind {base: [1.0, 0.0, 0.0], gust: [2.0, 1.0, 0.0], onset: 0.1, "
             "rise_time: 0.2}\ndrag: {rotor_drag: [0.3, 0.3, 0.1], area: 0.05, cd: 1.0}\n")
    sc = load_scenario(data=text)
    a = run(sc, duration=0.4, backend="compiled", progress=False)
    b = run(sc, duration=0.4, backend="diagram", progress=False)
    assert a.t[-1] == pytest.approx(b.t[-1])
    assert np.max(np.abs(a.state[-1] - b.state[-1])) < 1e-6 * max(1.0, np.abs(b.state[-1]).max())


def test_drag_converts_to_autodiff_in_a_loop():
    from pydrake.systems.primitives import Linearize  # noqa: F401
    from se3drake.run.simulate import build
    sc = load_scenario(data=BASE.format(name="ad", T=1.0)
                       + "wind: !ConstantWind {velocity: [3.0, 0.0, 0.0]}\n"
                       "drag: {rotor_drag: [0.3, 0.3, 0.1], thrust_scaled: true}\n")
    loop = build(sc, log=False)
    ad = loop.diagram.ToAutoDiffXd()
    ctx = ad.CreateDefaultContext()
    assert np.all(np.isfinite([x.value() for x in
                               ad.EvalTimeDerivatives(ctx).CopyToVector()]))
