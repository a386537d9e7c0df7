"""Path following by feedback linearisation (thesis Chapter 3)."""

from pathlib import Path

import numpy as np
import pytest
from pydrake import symbolic as sym
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from se3drake.core._system import SingularConfigurationError
from se3drake.core.scalar import symbolic_arithmetic
from se3drake.blocks.path_following.law import ManifoldMap, PathFollowingLaw
from se3drake.loops.path_following_loop import build_path_following_loop, set_loop_state
from se3drake.blocks.path_following.taylor import gains_from_poles
from se3drake.scenarios.path import bound_warning, load_path_scenario
from se3drake.run.path_run import run_path_scenario, CSV_COLUMNS
from se3drake.reports.run_outputs import write_path_outputs
from se3drake.blocks.path_following.paths import (PathSpec, acceleration_bound, constant, ellipse,
                                                  horizontal_circle, tilted_circle)
from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant, vehicle_derivatives

M, G = 2.0, 9.81
J = np.diag([1.2416, 1.3, 1.1])      # not isotropic, to exercise the J entries


@pytest.fixture(scope="module")
def paths():
    return [horizontal_circle(speed=3.0), ellipse(speed=2.0, yaw=0.3),
            tilted_circle(speed=2.5)]


def random_state(rng, path):
    x = path.points[rng.integers(len(path.points))] + 0.3 * rng.standard_normal(3)
    v = rng.standard_normal(3)
    Phi = rng.uniform(-0.8, 0.8, 3)
    W = 0.5 * rng.standard_normal(3)
    return np.concatenate([x, v, Phi, W, [M * G * rng.uniform(0.5, 1.5), rng.standard_normal()]])


def augmented_rhs(chi, ubar):
    """f + G ubar from the plant's own dynamics (independent of the controller)."""
    dx, dv, dA, dW = vehicle_derivatives(chi[0:3], chi[3:6], chi[6:9], chi[9:12],
                                         np.concatenate([[chi[12]], ubar[1:4]]), np.zeros(3),
                                         np.zeros(3), M, G, J, np.linalg.inv(J), "euler", 0.0)
    return np.concatenate([dx, dv, dA, dW, [chi[13], ubar[0]]])


def test_gains_from_poles():
    k = gains_from_poles([-1, -2, -3, -4])
    r = np.roots(np.concatenate([[1.0], k[::-1]]))
    assert np.allclose(np.sort(r.real), [-4, -3, -2, -1])
    with pytest.raises(ValueError):
        gains_from_poles([1.0, -2.0])


def test_lie_derivatives_match_finite_differences_of_the_flow(paths):
    """d/dt xi_i[k] along f + G ubar (finite differences along the plant's own vector
    field) equals xi_i[k+1], and at the top of each chain b_i + D_i ubar."""
    rng = np.random.default_rng(1)
    for path in paths:
        law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
        for _ in range(4):
            chi = random_state(rng, path)
            ubar = rng.standard_normal(4)
            F = augmented_rhs(chi, ubar)
            xi, b, D = law.evaluate(chi)
            eps = 1e-5
            dxi = (law.evaluate(chi + eps * F)[0] - law.evaluate(chi - eps * F)[0]) / (2 * eps)
            o = 0
            for i, r in enumerate((4, 4, 3, 2)):
                pred = np.concatenate([xi[o + 1:o + r], [b[i] + D[i] @ ubar]])
                assert np.allclose(dxi[o:o + r], pred, rtol=1e-5, atol=1e-5 * (1 + abs(pred).max())), \
                    (path.name, i, dxi[o:o + r], pred)
                o += r
            # the chain starts with the outputs (3.2)
            assert np.allclose(xi[[0, 4, 8, 11]], law.outputs(chi), atol=1e-10)


def test_h1_chain_matches_pydrake_symbolic_lie_derivatives():
    """Independent exact computation: L_f^k h1, L_G L_f^3 h1 by pydrake.symbolic Jacobian."""
    path = horizontal_circle(speed=3.0)
    law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
    cv = sym.MakeVectorContinuousVariable(14, "c")
    c = np.array([sym.Expression(v) for v in cv])
    from se3drake.core.geometry import cross, euler_rate_matrix_inverse, euler_to_rotation
    Ji = np.linalg.inv(J)
    with symbolic_arithmetic():          # numpy on Expression arrays (drake#17898)
        R = euler_to_rotation(c[6:9])
        W = c[9:12]
        f = np.concatenate([c[3:6], G * np.array([0, 0, 1.0]) - (c[12] / M) * R[:, 2],
                            euler_rate_matrix_inverse(c[6:9]) @ W, -Ji @ cross(W, J @ W),
                            [c[13], sym.Expression(0.0)]])
        Gm = np.zeros((14, 4))
        Gm[13, 0] = 1.0
        Gm[9:12, 1:4] = Ji
        h = c[0] ** 2 + c[1] ** 2 - 100.0
        chain = [h]
        for _ in range(4):
            chain.append(sym.Jacobian([chain[-1]], cv)[0] @ f)
        LgL3 = sym.Jacobian([chain[3]], cv)[0] @ Gm
    rng = np.random.default_rng(2)
    for _ in range(3):
        chi = random_state(rng, path)
        env = {cv[i]: chi[i] for i in range(14)}
        ref = [e.Evaluate(env) for e in chain]
        xi, b, D = law.evaluate(chi)
        assert np.allclose(xi[0:4], ref[0:4], rtol=1e-10, atol=1e-9)
        assert np.isclose(b[0], ref[4], rtol=1e-10, atol=1e-9)
        assert np.allclose(D[0], [e.Evaluate(env) for e in LgL3], rtol=1e-10, atol=1e-10)


def test_without_dynamic_extension_decoupling_matrix_is_singular(paths):
    """Relative degree {2, 2, 1, 2} of (3.1): D = [* 0 0 0; * 0 0 0; * 0 0 0; * 0 * *], rank 2.
    D0 is checked against finite differences of (L_f h1, L_f h2, h3, L_f h4) along the
    plant's own vector field for two different inputs u = (u1, tau)."""
    rng = np.random.default_rng(3)
    Ji = np.linalg.inv(J)
    for path in paths:
        law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)

        def q(c12):
            return law.evaluate(np.concatenate([c12, [1.0, 0.0]]))[0][[1, 5, 8, 12]]

        def F(c12, u):
            return np.concatenate(vehicle_derivatives(c12[0:3], c12[3:6], c12[6:9], c12[9:12],
                                                      u, np.zeros(3), np.zeros(3), M, G, J,
                                                      Ji, "euler", 0.0))
        for _ in range(4):
            chi = random_state(rng, path)[:12]
            D0 = law.decoupling_without_extension(chi)
            assert np.all(D0[0:3, 1:4] == 0.0) and D0[3, 0] == 0.0
            assert np.linalg.matrix_rank(D0, tol=1e-10) == 2
            ua, ub = rng.standard_normal(4) * [10, 1, 1, 1], rng.standard_normal(4)
            eps = 1e-5
            dq = [(q(chi + eps * F(chi, u)) - q(chi - eps * F(chi, u))) / (2 * eps)
                  for u in (ua, ub)]
            assert np.allclose(dq[0] - dq[1], D0 @ (ua - ub), rtol=1e-5, atol=1e-5)


def test_det_D_is_lemma_3_2_1_and_vanishes_only_at_zeta_0_or_phi_pi_2(paths):
    rng = np.random.default_rng(4)
    for path in paths:
        law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
        for _ in range(5):
            chi = random_state(rng, path)
            d = np.linalg.det(law.evaluate(chi)[2])
            assert np.isclose(d, law.det_D_formula(chi), rtol=1e-9)
            assert abs(d) > 1e-8
            z0 = chi.copy()
            z0[12] = 0.0
            assert abs(np.linalg.det(law.evaluate(z0)[2])) < 1e-14
            p = chi.copy()
            p[6] = np.pi / 2
            assert abs(np.linalg.det(law.evaluate(p)[2])) < 1e-12 * abs(d) + 1e-14
            # theta -> pi/2 does not make det D vanish (it blows up): the model singularity
            t = chi.copy()
            t[7] = np.pi / 2 - 1e-3
            assert abs(np.linalg.det(law.evaluate(t)[2])) > abs(d)


def test_manifold_map_lands_on_gamma_star(paths):
    for path in paths:
        law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
        mm = ManifoldMap(path, mass=M, gravity=G)
        for x in path.points[::37]:
            chi = mm(x + 0.01)                # projected onto C first
            xi = law.evaluate(chi)[0]
            assert np.max(np.abs(xi)) < 1e-9, (path.name, xi)
            e = path.evaluate(chi[0:3])
            assert np.isclose(np.linalg.norm(chi[3:6]), abs(e["alpha"]))


def _run_from(chi0, law, duration, accuracy, integrator="runge_kutta3"):
    plant = VehiclePlant(mass=M, inertia=J, gravity=G, representation="euler")
    loop = build_path_following_loop(plant, law)
    sim = Simulator(loop.diagram)
    ResetIntegratorFromFlags(sim, integrator, 0.5)
    ctx = sim.get_mutable_context()
    set_loop_state(loop, ctx, chi0)
    sim.get_mutable_integrator().set_target_accuracy(accuracy)
    sim.AdvanceTo(duration)
    H = loop.loggers["outputs"].FindLog(ctx).data().T
    S = loop.loggers["state"].FindLog(ctx).data().T
    return H, S


def test_invariance_of_the_path_following_manifold():
    """Lemma 3.2.3 / Theorem 3.2.2: started on Gamma*, the vehicle never leaves C."""
    path = horizontal_circle(speed=3.0)
    law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
    chi0 = ManifoldMap(path, mass=M, gravity=G)([10.0, 0.0, 20.0])
    H, S = _run_from(chi0, law, 60.0, 1e-8, "runge_kutta5")
    assert np.max(np.abs(H[:, 0:2])) < 1e-6
    assert np.max(np.abs(H[:, 2:4])) < 1e-5
    # it travelled round the circle (about 60 * 3 / (2 pi 10) = 2.9 laps)
    ang = np.unwrap(np.arctan2(S[:, 1], S[:, 0]))
    assert abs(ang[-1] - ang[0]) / (2 * np.pi) == pytest.approx(60 * 3 / (20 * np.pi), rel=1e-3)


def test_converges_from_the_thesis_initial_state_on_an_ellipse():
    path = ellipse(speed=2.0)
    law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
    chi0 = np.array([0, 8.5, 20, -1, 0, 0, np.pi / 8, np.pi / 8, np.pi / 2, 0, 0, 0, M * G, 0])
    H, _ = _run_from(chi0, law, 25.0, 1e-6)
    assert np.max(np.abs(H[-1])) < 1e-3
    assert np.max(np.abs(H[0])) > 0.5


def test_singularities_stop_with_time_state_and_condition():
    path = horizontal_circle(speed=3.0)
    law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
    chi = ManifoldMap(path)([10.0, 0.0, 20.0])
    bad = chi.copy()
    bad[12] = 1e-6
    with pytest.raises(SingularConfigurationError, match=r"t = 1\.5 s: zeta"):
        law.control(bad, 1.5)
    bad = chi.copy()
    bad[6] = np.pi / 2 - 1e-4
    with pytest.raises(SingularConfigurationError, match="cos\\(phi\\)"):
        law.control(bad, 0.0)
    bad = chi.copy()
    bad[7] = -np.pi / 2 + 1e-4
    with pytest.raises(SingularConfigurationError, match="cos\\(theta\\)"):
        law.control(bad, 0.0)
    # a run reaching zeta ~ 0 (free fall start) stops with the error, never NaN
    bad = chi.copy()
    bad[12] = 1e-4
    with pytest.raises(Exception, match="zeta"):
        _run_from(bad, law, 1.0, 1e-6)


def test_acceleration_bound_of_remark_3_2_1():
    r = 10.0
    for alpha in (3.0, 9.8, 10.0, 15.0):
        b = acceleration_bound(horizontal_circle(radius=r, speed=alpha), G)
        assert b["max_acceleration"] == pytest.approx(alpha ** 2 / r, rel=1e-9)
        assert b["holds"] == (alpha < np.sqrt(r * G))
    # ellipse: max curvature a/b^2 at the ends of the major axis
    b = acceleration_bound(ellipse(a=12.0, b=8.0, speed=3.0), G)
    assert b["max_acceleration"] == pytest.approx(9.0 * 12.0 / 64.0, rel=1e-6)


def test_path_spec_rejects_dependent_gradients():
    with pytest.raises(ValueError, match="linearly dependent"):
        PathSpec(lambda x: x[0] ** 2 + x[1] ** 2 - 1.0, lambda x: x[2] ** 2, constant(1.0),
                 constant(0.0), lambda s: [np.cos(2 * np.pi * s), np.sin(2 * np.pi * s), 0.0])
    with pytest.raises(ValueError, match="identically"):
        PathSpec(lambda x: x[2] - 1.0, lambda x: 2.0 * x[2] - 2.0, constant(1.0),
                 constant(0.0), lambda s: [s, 0.0, 1.0])


def test_scenarios_load_warn_and_run(tmp_path):
    sc3 = load_path_scenario("diagrams/thesis/fig3_4_path_circle_alpha3.yaml")
    sc15 = load_path_scenario("diagrams/thesis/fig3_5_path_circle_alpha15.yaml")
    assert bound_warning(sc3) is None
    assert "Proposition 3.2.2" in bound_warning(sc15)
    res = run_path_scenario(sc3, duration=2.0)
    s = write_path_outputs(res, tmp_path, plots=True)
    head = (tmp_path / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert head == CSV_COLUMNS
    assert (tmp_path / "path_following.png").stat().st_size > 10000
    assert s["max_tilt_deg"] > 22.0       # the initial tilt (pi/8, pi/8)
    d = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    x = d[-1, 1:4]
    assert np.isclose(d[-1, CSV_COLUMNS.index("h1")], x[0] ** 2 + x[1] ** 2 - 100.0, atol=1e-6)
    r = np.hypot(x[0], x[1])
    assert s["final_path_error_m"] == pytest.approx(np.hypot(r - 10.0, x[2] - 20.0), rel=1e-6)


def test_cli_dispatches_path_scenarios_and_warns(tmp_path, capsys):
    from se3drake.cli.app import main
    rc = main(["simulate", "diagrams/thesis/fig3_5_path_circle_alpha15.yaml", "--out",
               str(tmp_path), "--duration", "0.5", "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 0
    assert "Proposition 3.2.2" in err and "22.5" in err
    assert (tmp_path / "summary.json").exists()
    rc = main(["simulate", "diagrams/thesis/fig3_4_path_circle_alpha3.yaml", "--out",
               str(tmp_path / "a3"), "--duration", "0.2", "--no-plots"])
    assert rc == 0 and "Proposition 3.2.2" not in capsys.readouterr().err


def test_taylor_arithmetic_is_exact_on_known_series():
    from math import factorial
    from se3drake.blocks.path_following.taylor import Taylor
    t = Taylor([0.3, 1.0, 0.0, 0.0, 0.0])            # t -> 0.3 + t
    e = np.exp(t)
    assert np.allclose(e.c, [np.exp(0.3) / factorial(k) for k in range(5)])
    y = (np.log(t) * np.sin(t)) / np.sqrt(t) + abs(-t) ** 3
    # compare with central finite differences of the same scalar function

    def g(s):
        return np.log(s) * np.sin(s) / np.sqrt(s) + s ** 3
    h = 1e-2
    d1 = (g(0.3 + h) - g(0.3 - h)) / (2 * h)
    d2 = (g(0.3 + h) - 2 * g(0.3) + g(0.3 - h)) / h ** 2
    assert np.isclose(y.derivative(0), g(0.3))
    assert np.isclose(y.derivative(1), d1, rtol=1e-3)
    assert np.isclose(y.derivative(2), d2, rtol=1e-3)


# --------------------------------------------------------------------------
# Scalar types: AutoDiffXd and Expression (exact derivatives for Linearize)
# --------------------------------------------------------------------------
def _controller_eval(system, chi):
    """(control (4), path_outputs (4), d(zeta, zeta_dot)/dt (2)) of a controller at chi."""
    ctx = system.CreateDefaultContext()
    system.GetInputPort("plant_state").FixValue(ctx, chi[0:12])
    ctx.SetContinuousState(chi[12:14])
    return np.concatenate([np.asarray(system.GetOutputPort("control").Eval(ctx)).reshape(-1),
                           np.asarray(system.GetOutputPort("path_outputs").Eval(ctx)).reshape(-1),
                           np.asarray(system.EvalTimeDerivatives(ctx).CopyToVector()).reshape(-1)])


def _expression_path():
    """An ellipse whose speed and yaw profiles use every function of the YAML grammar."""
    return ellipse(speed="2 + 0.5*sin(atan2(x2, x1)) + 0.1*tanh(x1/5)",
                   yaw="0.2*cos(x1/12) + abs(x2 - 20)/40 - sqrt(1 + x1**2/100) "
                       "+ tan(0.1*x2/8) + exp(-x1/50)")


def test_taylor_elementary_functions_are_exact():
    """Each Taylor function of u(t) against pydrake.symbolic's k-th derivatives at t = 0."""
    from math import factorial
    from se3drake.blocks.path_following.taylor import Taylor
    tv = sym.Variable("t")
    cu = [0.3, 0.7, -0.4, 0.1, 0.05]
    u_s = sum(c * tv ** k for k, c in enumerate(cu))
    w_s = 1.2 - 0.5 * tv + 0.3 * tv ** 2
    u, w = Taylor(list(cu)), Taylor([1.2, -0.5, 0.3, 0.0, 0.0])
    cases = {"sin": (np.sin(u), sym.sin(u_s)), "cos": (np.cos(u), sym.cos(u_s)),
             "tan": (np.tan(u), sym.tan(u_s)), "tanh": (np.tanh(u), sym.tanh(u_s)),
             "exp": (np.exp(u), sym.exp(u_s)), "log": (np.log(u), sym.log(u_s)),
             "sqrt": (np.sqrt(u), sym.sqrt(u_s)), "atan": (np.arctan(u), sym.atan(u_s)),
             "asin": (np.arcsin(u), sym.asin(u_s)), "acos": (np.arccos(u), sym.acos(u_s)),
             "atan2": (np.arctan2(u, w), sym.atan2(u_s, w_s)),
             "pow": (u ** 1.7, u_s ** 1.7), "rpow": (2.0 ** u, sym.exp(u_s * np.log(2.0))),
             "quotient": ((u * w - 1.0) / (2.0 - u), (u_s * w_s - 1.0) / (2.0 - u_s))}
    for name, (tay, ex) in cases.items():
        d = ex
        for k in range(5):           # (no 5th derivative: its expression tree explodes)
            if k:
                d = d.Differentiate(tv)
            ref = d.Evaluate({tv: 0.0})
            assert np.isclose(tay.derivative(k), ref, rtol=1e-11, atol=1e-11), (name, k)
    # AutoDiffXd coefficients carry d/dp of every Taylor coefficient (p = u(0))
    from pydrake.autodiffutils import AutoDiffXd
    ua = Taylor([AutoDiffXd(0.3, [1.0])] + cu[1:])
    s1 = np.tanh(ua).c
    h = 1e-6
    for k in range(5):
        fd = (np.tanh(Taylor([0.3 + h] + cu[1:])).c[k] - np.tanh(Taylor([0.3 - h] + cu[1:])).c[k]) \
            / (2 * h)
        assert np.isclose(s1[k].derivatives()[0], fd, rtol=1e-7, atol=1e-9)
    assert factorial(4) * s1[4].value() == pytest.approx(np.tanh(u).derivative(4))


def test_generic_linear_solvers():
    from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue
    from se3drake.blocks.path_following.taylor import solve_cramer, solve_generic
    rng = np.random.default_rng(7)
    A = rng.standard_normal((4, 4))
    A[0, 0] = 0.0          # needs a row exchange
    A[3, 0] = 0.0
    b = rng.standard_normal(4)
    x = np.linalg.solve(A, b)
    Aa = np.array([[AutoDiffXd(A[i, j], np.eye(16)[4 * i + j]) for j in range(4)]
                   for i in range(4)], dtype=object)
    xa = solve_generic(Aa, b.astype(object))
    assert np.allclose(ExtractValue(xa).reshape(-1), x, rtol=1e-12)
    # d x / d A_ij = -A^-1 E_ij x
    Ai = np.linalg.inv(A)
    ref = np.column_stack([-Ai @ np.outer(np.eye(4)[i], np.eye(4)[j]) @ x
                           for i in range(4) for j in range(4)])
    assert np.allclose(ExtractGradient(xa), ref, rtol=1e-10, atol=1e-12)
    assert np.allclose(solve_cramer(A.astype(object), b.astype(object)).astype(float), x,
                       rtol=1e-10)


@pytest.mark.parametrize("which", ["circle", "expression_profiles"])
def test_controller_autodiff_matches_float_and_finite_differences(which):
    from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
    from se3drake.blocks.path_following.controller import PathFollowingController
    path = horizontal_circle(speed=3.0) if which == "circle" else _expression_path()
    law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
    ctrl = PathFollowingController(law)
    ad = ctrl.ToAutoDiffXd()
    rng = np.random.default_rng(11)
    for _ in range(2):
        chi = random_state(rng, path)
        y = _controller_eval(ctrl, chi)
        assert np.allclose(y[[1, 2, 3, 9]], law.control(chi)[[1, 2, 3, 0]], rtol=1e-14)
        ya = _controller_eval(ad, InitializeAutoDiff(chi).reshape(-1))
        assert np.allclose(ExtractValue(ya).reshape(-1), y, rtol=1e-12, atol=1e-12)
        h = 1e-6
        fd = np.column_stack([(_controller_eval(ctrl, chi + h * e)
                               - _controller_eval(ctrl, chi - h * e)) / (2 * h)
                              for e in np.eye(14)])
        err = np.abs(ExtractGradient(ya) - fd)
        assert np.max(err) < 1e-5 * max(1.0, np.max(np.abs(fd))), np.max(err)
        # the thrust output is the state zeta itself: an exact unit row
        assert np.array_equal(ExtractGradient(ya)[0], np.eye(14)[12])


def test_outputs_obey_the_designed_linear_dynamics_exactly():
    """Feedback linearisation (3.7)-(3.8): along the closed loop, d xi/dt = A_cl xi with
    A_cl block-companion of the chosen poles.  d xi/dt = (d xi/d chi, AutoDiffXd) times
    the vector field of the Drake diagram (plant + controller)."""
    from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
    path = _expression_path()
    poles = dict(path=(-1.0, -1.5, -2.0, -2.5), speed=(-0.7, -1.2, -3.0), yaw=(-2.0, -3.0))
    law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G, poles=poles)
    plant = VehiclePlant(mass=M, inertia=J, gravity=G, representation="euler")
    loop = build_path_following_loop(plant, law, log=False)
    blocks = [poles["path"], poles["path"], poles["speed"], poles["yaw"]]
    Acl = np.zeros((13, 13))
    o = 0
    for p in blocks:
        r = len(p)
        Acl[o:o + r - 1, o + 1:o + r] = np.eye(r - 1)
        Acl[o + r - 1, o:o + r] = -np.poly(p)[1:][::-1]       # monic, roots = poles
        o += r
    assert np.allclose(np.sort(np.linalg.eigvals(Acl).real),
                       np.sort(np.concatenate(blocks)), atol=1e-6)
    rng = np.random.default_rng(12)
    for _ in range(3):
        chi = random_state(rng, path)
        ctx = loop.diagram.CreateDefaultContext()
        set_loop_state(loop, ctx, chi)
        F = loop.diagram.EvalTimeDerivatives(ctx).CopyToVector()
        xi_ad = law.evaluate(InitializeAutoDiff(chi).reshape(-1))[0]
        L = ExtractGradient(xi_ad)
        xi = ExtractValue(xi_ad).reshape(-1)
        assert np.max(np.abs(xi)) > 0.1                       # off Gamma*
        assert np.allclose(L @ F, Acl @ xi, rtol=1e-9, atol=1e-9 * np.max(np.abs(Acl @ xi)))


def test_linearize_closed_loop_off_equilibrium_matches_finite_differences():
    from pydrake.systems.framework import InputPortSelection, OutputPortSelection
    from pydrake.systems.primitives import Linearize
    path = horizontal_circle(speed=3.0)
    law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
    plant = VehiclePlant(mass=M, inertia=J, gravity=G, representation="euler")
    loop = build_path_following_loop(plant, law, log=False)
    chi = random_state(np.random.default_rng(13), path)
    ctx = loop.diagram.CreateDefaultContext()
    set_loop_state(loop, ctx, chi)
    # A point of the loop is not an equilibrium (the vehicle moves along C): no check.
    with pytest.raises(RuntimeError, match="equilibrium"):
        Linearize(loop.diagram, ctx, InputPortSelection.kNoInput, OutputPortSelection.kNoOutput)
    lin = Linearize(loop.diagram, ctx, InputPortSelection.kNoInput,
                    OutputPortSelection.kNoOutput, equilibrium_check_tolerance=np.inf)
    x0 = ctx.get_continuous_state_vector().CopyToVector()

    def F(x):
        c = loop.diagram.CreateDefaultContext()
        c.SetContinuousState(x)
        return loop.diagram.EvalTimeDerivatives(c).CopyToVector()
    h = 1e-6
    fd = np.column_stack([(F(x0 + h * e) - F(x0 - h * e)) / (2 * h) for e in np.eye(14)])
    assert lin.A().shape == (14, 14)
    assert np.max(np.abs(lin.A() - fd)) < 1e-5 * np.max(np.abs(fd))


def test_autodiff_controller_stops_at_singularities():
    from pydrake.autodiffutils import InitializeAutoDiff
    from se3drake.blocks.path_following.controller import PathFollowingController
    path = horizontal_circle(speed=3.0)
    law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
    ad = PathFollowingController(law).ToAutoDiffXd()
    chi = ManifoldMap(path)([10.0, 0.0, 20.0])
    for k, val, what in ((12, 1e-6, "zeta"), (6, np.pi / 2 - 1e-4, "cos\\(phi\\)"),
                         (7, -np.pi / 2 + 1e-4, "cos\\(theta\\)")):
        bad = chi.copy()
        bad[k] = val
        with pytest.raises(SingularConfigurationError, match=what):
            _controller_eval(ad, InitializeAutoDiff(bad).reshape(-1))
        with pytest.raises(SingularConfigurationError, match=r"t = 2\.5 s: " + what):
            law.control(InitializeAutoDiff(bad).reshape(-1), t=InitializeAutoDiff([2.5])[0, 0])


def test_controller_to_symbolic_evaluates_to_the_float_outputs():
    from se3drake.blocks.path_following.controller import PathFollowingController
    path = _expression_path()
    law = PathFollowingLaw(path, mass=M, inertia=J, gravity=G)
    ctrl = PathFollowingController(law)
    sy = ctrl.ToSymbolic()
    cv = sym.MakeVectorVariable(14, "c")
    ys = _controller_eval(sy, np.array([sym.Expression(v) for v in cv]))
    assert all(len(e.GetVariables()) > 0 for e in ys[1:8])
    rng = np.random.default_rng(14)
    for _ in range(2):
        chi = random_state(rng, path)
        env = dict(zip(cv, chi))
        assert np.allclose([e.Evaluate(env) for e in ys], _controller_eval(ctrl, chi),
                           rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------
# YAML speed / yaw profiles as expressions
# --------------------------------------------------------------------------
def test_yaml_expression_profiles_give_the_python_callables_control(tmp_path):
    from se3drake.scenarios.path import make_law
    text = (Path("diagrams/thesis/fig3_4_path_circle_alpha3.yaml").read_text()
            .replace("  speed: 3.0\n  yaw: 0.0\n",
                     '  alpha_expr: "3 + 0.5*sin(atan2(x2, x1))"\n'
                     '  beta_expr: "0.3*cos(atan2(x2, x1)) - pi/8"\n'))
    assert "alpha_expr" in text
    f = tmp_path / "expr.yaml"
    f.write_text(text)
    sc = load_path_scenario(f)
    law = make_law(sc)
    ref = PathFollowingLaw(
        horizontal_circle(radius=10.0, height=20.0,
                          speed=lambda x: 3 + 0.5 * np.sin(np.arctan2(x[1], x[0])),
                          yaw=lambda x: 0.3 * np.cos(np.arctan2(x[1], x[0])) - np.pi / 8),
        mass=M, inertia=np.diag([1.2416] * 3), gravity=9.81)
    rng = np.random.default_rng(15)
    for _ in range(3):
        chi = random_state(rng, law.path)
        u = law.control(chi)
        assert np.allclose(u, ref.control(chi), rtol=1e-12, atol=1e-12)
        e = law.path.evaluate(chi[0:3])
        th = np.arctan2(chi[1], chi[0])
        assert e["alpha"] == pytest.approx(3 + 0.5 * np.sin(th))
        assert e["beta"] == pytest.approx(0.3 * np.cos(th) - np.pi / 8)
    # the varying speed changes the control (the expression is not ignored)
    plain = PathFollowingLaw(horizontal_circle(), mass=M, inertia=np.diag([1.2416] * 3),
                             gravity=9.81)
    assert not np.allclose(plain.control(chi), u)
    # Remark 3.2.1 bound with alpha up to 3.5 m/s on r = 10 m
    assert acceleration_bound(law.path)["K1"] == pytest.approx(3.5, rel=1e-3)
    # and the scenario runs: the logged speed error is mu . v - alpha(x) of the expression
    res = run_path_scenario(sc, duration=0.5)
    x, v = res.state[-1, 0:3], res.state[-1, 3:6]
    mu = np.array([x[1], -x[0], 0.0]) / np.hypot(x[0], x[1])
    assert res.h[-1, 2] == pytest.approx(mu @ v - (3 + 0.5 * np.sin(np.arctan2(x[1], x[0]))),
                                         abs=1e-9)


def test_yaml_expression_profiles_reject_unsafe_or_unknown_tokens(tmp_path):
    from se3drake.blocks.path_following.paths import ProfileExpressionError, expression_profile
    base = Path("diagrams/thesis/fig3_4_path_circle_alpha3.yaml").read_text()
    cases = {"__import__('os')": "__import__", "x1.real": "x1.real", "x4 + 1": "x4",
             "x1 ^ 2": "\\^", "open('f')": "open", "'3'": "constant '3'", "x1 % 2": "%"}
    for expr, token in cases.items():
        f = tmp_path / "bad.yaml"
        f.write_text(base.replace("  speed: 3.0\n", f'  alpha_expr: "{expr}"\n'))
        with pytest.raises(ProfileExpressionError,
                           match=f"fig3_4_path_circle_alpha3.*alpha_expr.*{token}"):
            load_path_scenario(f)
    with pytest.raises(ProfileExpressionError, match="sin takes 1 argument"):
        expression_profile("sin(x1, x2)", "k")
    # a number together with an expression is ambiguous
    f.write_text(base.replace("  yaw: 0.0\n", '  yaw: 0.5\n  beta_expr: "0.1*x1"\n'))
    with pytest.raises(ProfileExpressionError, match="either yaw .* or beta_expr"):
        load_path_scenario(f)
