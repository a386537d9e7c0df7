"""Formation control (se3drake.blocks.formation.law, formation_system, formation_loop).

* the graph's checks (reachability from the pinned set, weights) and the law's
  conditions (Section 5.1, Theorem 4.3.1 (i), the linear stability of Ren 2008), each
  raising with the field named;
* one vehicle with b_0 = 1 is NestedSaturation's thrust_jet, bit for bit;
* the T_d jets (and the extractions' Omega_d, dOmega_d) of three vehicles with mixed
  trackers are the central differences along the multi-vehicle closed-loop vector field
  (all plants stepped together, and the time with a reference), far from hover; with
  held links, along the loop with the holds frozen;
* the FormationController converts to AutoDiffXd and Expression with the same values;
* Drake's Linearize of a hover formation, on the tangent space of SO(3)^3, has the
  predicted point-mass formation poles plus each vehicle's attitude error poles;
* a triangle with one vehicle upside down converges to the formation; the compiled
  loop equals the diagram.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.primitives import Linearize
from pydrake.systems.scalar_conversion import TemplateSystem

from se3drake.blocks.control.attitude_extraction import QuaternionExtraction, RotationExtraction
from se3drake.blocks.control.attitude_stabilizer import (MagnitudeThrust, ModifiedTrace,
                                                         ProjectedThrust, QuaternionPD)
from se3drake.blocks.formation.law import (FormationLaw, formation_error, min_separation,
                                           predicted_poles, ren_condition)
from se3drake.blocks.formation.graph import Graph
from se3drake.loops.formation_loop import FormationVehicle, build_formation_loop, hover_states
from se3drake.studies.formation_analysis import attitude_error_poles, formation_bases
from se3drake.blocks.formation.formation_system import (FormationController, neighbour_port,
                                                        tx_jet_port)
from se3drake.blocks.control.geometric_tracker import LeeGeometric
from se3drake.core.geometry import quat_conjugate, quat_multiply, so3_exp
from se3drake.blocks.control.heading import YawReference
from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.blocks.sample_and_hold import SampleAndHold
from se3drake.studies.stability import _match, reduce_to_tangent
from se3drake.blocks.control.systems import translational_jet

GRAV = 9.81
H = 1e-5
J1 = np.diag([1.1, 1.25, 0.9])
J2 = np.diag([0.8, 1.3, 1.05])
J3 = np.diag([1.2, 0.95, 1.4])
TRIANGLE = [[0.0, 0.0, 0.0], [-1.5, 1.2, 0.0], [-1.5, -1.2, 0.0]]


def mixed_team(yaw_reference=False):
    """ModifiedTrace (rotation matrices), QuaternionPD (quaternion plant), LeeGeometric."""
    ex0 = RotationExtraction(YawReference()) if yaw_reference else RotationExtraction()
    return [FormationVehicle(2.0, J1, ModifiedTrace(), ex0),
            FormationVehicle(1.6, J2, QuaternionPD(), QuaternionExtraction(theta=0.4)),
            FormationVehicle(2.4, J3, LeeGeometric(), RotationExtraction())]


def three_graph():
    """0 pinned; 1 listens to 0 (1.5); 2 listens to 0 and 1: L + B has 1, 1.5, 2."""
    return Graph.leader_follower(3, [[1, 0, 1.5], [2, 0], [2, 1]])


# -- a closed-form reference with vertical motion ----------------------------------------

def wobble(t, r=1.5, w=0.6, z0=-2.0, A=0.4, nu=1.1):
    """(x_d, v_d, a_d, j_d, s_d, psi, dpsi, d2psi): a circle with a vertical wobble."""
    c, s = np.cos(w * t), np.sin(w * t)
    zc, zs = np.cos(nu * t), np.sin(nu * t)
    rows = [[r * c, r * s, z0 + A * zs],
            [-r * w * s, r * w * c, A * nu * zc],
            [-r * w**2 * c, -r * w**2 * s, -A * nu**2 * zs],
            [r * w**3 * s, -r * w**3 * c, -A * nu**3 * zc],
            [r * w**4 * c, r * w**4 * s, A * nu**4 * zs]]
    yaw = [0.3 * t + 0.2 * np.sin(t), 0.3 + 0.2 * np.cos(t), -0.2 * np.sin(t)]
    return np.concatenate([np.array(row) for row in rows] + [np.array(yaw)])


@TemplateSystem.define("WobbleSource_")
def WobbleSource_(T):

    class Impl(LeafSystem_[T]):
        """Output ``reference`` (18) = :func:`wobble` (t)."""

        def _construct(self, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.DeclareVectorOutputPort("reference", 18, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, converter=converter)

        def _calc(self, context, output):
            output.SetFromVector(wobble(context.get_time()))

    return Impl


WobbleSource = WobbleSource_[None]


def test_wobble_is_exact():
    t, h = 1.7, 1e-5
    d = (wobble(t + h) - wobble(t - h)) / (2 * h)
    r = wobble(t)
    for k in range(4):
        assert np.allclose(d[3 * k:3 * k + 3], r[3 * k + 3:3 * k + 6], atol=1e-8)
    assert np.allclose(d[15:17], r[16:18], atol=1e-8)


# -- the graph --------------------------------------------------------------------------

def test_graph_matrices_and_weights():
    g = Graph(3, [[1, 0, 2.0], [2, 1]], [0.5, 0.0, 0.0]).check()
    assert np.array_equal(g.adjacency, [[0, 0, 0], [2, 0, 0], [0, 1, 0]])
    assert np.array_equal(g.laplacian, [[0, 0, 0], [-2, 2, 0], [0, -1, 1]])
    assert np.array_equal(g.pinning_matrix, np.diag([0.5, 0, 0]))
    assert sorted(g.eigenvalues().real) == pytest.approx([0.5, 1.0, 2.0])
    assert g.neighbours(1) == [(0, 2.0)] and g.neighbours(0) == []
    # symmetric: each edge both ways; a mapping for the pinning
    u = Graph(3, [[0, 1], [1, 2, 3.0]], {0: 1.0}, symmetric=True).check()
    assert np.array_equal(u.adjacency, [[0, 1, 0], [1, 0, 3], [0, 3, 0]])
    assert np.allclose(u.laplacian, u.laplacian.T)
    c = Graph.consensus(4, [[0, 1], [1, 2], [2, 3]], kappa=0.05)
    assert np.allclose(c.matrix(), c.laplacian + 0.05 * np.eye(4))
    assert min(c.eigenvalues().real) > 0          # L + kappa I nonsingular
    assert three_graph().is_unit_tree() is False
    assert Graph.leader_follower(3, [[1, 0], [2, 1]]).is_unit_tree()


def test_graph_refuses_unreachable_vehicles_and_bad_edges():
    with pytest.raises(ValueError, match=r"vehicle\(s\) \[2, 3\] cannot be reached from "
                                         r"the pinned set \[0\]"):
        Graph(4, [[1, 0], [2, 3], [3, 2]], [1, 0, 0, 0]).check()
    # direction matters: 0 listens to 1 does not inform 1
    with pytest.raises(ValueError, match=r"\[1\] cannot be reached"):
        Graph(2, [[0, 1]], [1, 0]).check()
    Graph(2, [[1, 0]], [1, 0]).check()
    for edges, pin, what in (([[1, 0, 0.0]], [1, 0], "weight a_10 must be > 0"),
                             ([[1, 0, -1.0]], [1, 0], "weight a_10 must be > 0"),
                             ([[1, 1]], [1, 0], "self-loop"),
                             ([[1, 2]], [1, 0], "vehicle j = 2 is not an index"),
                             ([[1, 0], [1, 0, 2.0]], [1, 0], "given twice"),
                             ([[1]], [1, 0], r"Graph.edges\[0\] must be"),
                             ([[1, 0]], [0, 0], "no vehicle is pinned"),
                             ([[1, 0]], [1, -1], "must be finite and >= 0"),
                             ([[1, 0]], [1], "one gain per vehicle")):
        with pytest.raises(ValueError, match=what):
            Graph(2, edges, pin).check()
    with pytest.raises(ValueError, match="num_vehicles"):
        Graph(0, [], []).check()


# -- the law's conditions ---------------------------------------------------------------

def test_law_conditions_raise_with_the_field_named():
    g = three_graph()
    FormationLaw(g, TRIANGLE)
    cases = [(dict(M1=[2.0, 2.6, 2.0]), r"FormationLaw.M1: condition M1j < M2j/2 .* j=2"),
             (dict(M2=[5.0, 5.0, 9.9], M1=[2, 2, 2]), r"FormationLaw.M2: condition \(i\)"),
             (dict(max_reference_acceleration=[0, 0, 5.0]),
              r"FormationLaw.max_reference_acceleration: condition \(i\) of Theorem 4.3.1"),
             (dict(K2=[1.0, 0.0, 1.0]), r"FormationLaw.K2 must be > 0"),
             (dict(offsets=[[0, 0, 0]]), r"FormationLaw.offsets must be .* \(3, 3\)"),
             (dict(gravity=-1.0), "FormationLaw.gravity"),
             (dict(reference_point=[0, 0]), "FormationLaw.reference_point")]
    for kw, what in cases:
        args = dict(graph=g, offsets=TRIANGLE)
        args.update(kw)
        with pytest.raises(ValueError, match=what):
            FormationLaw(**args)
    # inf |T_d| > 0 with margin g - M23 - max|a_d3|
    law = FormationLaw(g, TRIANGLE, max_reference_acceleration=[1.0, 1.0, 2.0])
    assert law.thrust_margin == pytest.approx(GRAV - 5.0 - 2.0)
    with pytest.raises(ValueError, match="max_reference_acceleration"):
        law.check_reference([0.0, 0.0, 4.9])


def test_linear_stability_check_names_the_eigenvalue():
    # A slow directed cycle: eigenvalues of L + kappa I far from the real axis relative
    # to their real part; kd^2/kp >= 4 for (5.1)'s parametrisation, so it takes
    # Im^2 / (Re |lam|^2) > 4 to fail.
    g = Graph(3, [[0, 1, 0.02], [1, 2, 0.02], [2, 0, 0.02]], [0.001] * 3).check()
    lam = g.eigenvalues()
    worst = max(lam, key=lambda z: z.imag ** 2 / (z.real * abs(z) ** 2))
    assert worst.imag ** 2 / (worst.real * abs(worst) ** 2) > 4
    with pytest.raises(ValueError, match=r"FormationLaw.K1/K2: .* eigenvalue lambda = "
                                         r"0\.031.*j of L \+ B.*Ren 2008"):
        FormationLaw(g)
    # a faster cycle passes
    FormationLaw(Graph(3, [[0, 1], [1, 2], [2, 0]], [0.1] * 3))


def test_ren_condition_is_the_roots():
    rng = np.random.default_rng(3)
    for _ in range(3000):
        lam = complex(rng.uniform(0.01, 3.0), rng.uniform(-5.0, 5.0))
        kp, kd = rng.uniform(0.1, 3.0), rng.uniform(0.1, 3.0)
        stable = np.max(np.roots([1.0, kd * lam, kp * lam]).real) < 0
        assert ren_condition(lam, kp, kd) == stable, (lam, kp, kd)
    assert not ren_condition(0.0, 1.0, 2.0) and not ren_condition(-0.1, 1.0, 2.0)


def test_predicted_poles_are_the_point_mass_formation_linearisation():
    """The Jacobian of the point-mass formation's vector field at the formation (central
    differences) against s^2 + kd lambda s + kp lambda per eigenvalue and axis."""
    g = Graph(3, [[0, 1, 0.7], [1, 2], [2, 0, 1.3], [1, 0, 0.4]], [0.3, 0.0, 0.5]).check()
    law = FormationLaw(g, TRIANGLE, K1=[1.0, 1.4, 0.7], K2=[1.5, 1.1, 0.9],
                       reference_point=[0.5, -1.0, -2.0])
    z0 = np.concatenate([law.target(i) for i in range(3)] + [np.zeros(9)])

    def f(z):
        x = [z[3 * i:3 * i + 3] for i in range(3)]
        v = [z[9 + 3 * i:12 + 3 * i] for i in range(3)]
        dx, dv = law.point_mass_field(x, v)
        return np.concatenate(dx + dv)

    assert np.max(np.abs(f(z0))) < 1e-14
    A = np.column_stack([(f(z0 + 1e-6 * e) - f(z0 - 1e-6 * e)) / 2e-6 for e in np.eye(18)])
    lam = np.linalg.eigvals(A)
    pred = predicted_poles(g, law)
    assert len(pred) == 18 and np.max(pred.real) < 0
    assert _match(lam, pred) < 1e-6
    # one vehicle, b = 1: (5.1)'s s^2 + (K2 + K1/K2) s + K1 per axis
    one = FormationLaw(Graph(1, [], [1.0]), K1=[1.0, 2.0, 0.5], K2=[1.0, 1.0, 2.0])
    expect = np.concatenate([np.roots([1.0, k2 + k1 / k2, k1])
                             for k1, k2 in ((1.0, 1.0), (2.0, 1.0), (0.5, 2.0))])
    assert _match(predicted_poles(one.graph, one), expect) < 1e-7


# -- one vehicle is (5.1), bit for bit ----------------------------------------------------

def test_one_vehicle_with_unit_pinning_is_nested_saturation_exactly():
    rng = np.random.default_rng(1)
    kw = dict(M1=[1.5, 2.0, 2.2], M2=[4.0, 5.0, 6.0], K1=[0.8, 1.0, 1.3], K2=[1.2, 1.0, 0.7])
    ns = NestedSaturation(**kw).check(GRAV)
    xbar = np.array([0.5, -0.3, -2.0])
    law = FormationLaw(Graph(1, [], [1.0]), reference_point=list(xbar), **kw)
    for tl in (MagnitudeThrust(), ProjectedThrust()):
        for k in range(20):
            x, v = rng.normal(size=3) * 3, rng.normal(size=3) * 4
            R, W = so3_exp(rng.normal(size=3) * 2), rng.normal(size=3) * 2
            a = translational_jet(ns, x, v, xbar, R, W, 1.7, GRAV, tl)
            b = law.jets([(x, v, R, W)], [1.7], [tl])[0]
            assert np.array_equal(a, b), (tl, k, a - b)
            ref = wobble(rng.uniform(0, 10))
            jet = (ref[0:3], ref[3:6], ref[6:9], ref[9:12], ref[12:15])
            a = translational_jet(ns, x, v, None, R, W, 1.7, GRAV, tl, reference=jet)
            b = law.jets([(x, v, R, W)], [1.7], [tl], reference=jet)[0]
            assert np.array_equal(a, b), (tl, k, "tracking", a - b)


# -- exact jets along the multi-vehicle closed loop ---------------------------------------

def _vee(A):
    return 0.5 * np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])


class Probe:
    """Signals of a formation loop at (t, continuous state) and their differences."""

    def __init__(self, loop):
        self.loop = loop
        self.ctx = loop.diagram.CreateDefaultContext()
        self.cctx = loop.controller.GetMyContextFromRoot(self.ctx)

    def at(self, t, X):
        self.ctx.SetTime(t)
        self.ctx.SetContinuousState(X)
        lp = self.loop
        tx = [lp.controller.GetOutputPort(tx_jet_port(i)).Eval(self.cctx).copy()
              for i in range(lp.num_vehicles)]
        refs = [ex.GetOutputPort("attitude_reference").Eval(
            ex.GetMyContextFromRoot(self.ctx)).copy() for ex in lp.extractions]
        return tx, refs, self.loop.diagram.EvalTimeDerivatives(self.ctx).CopyToVector()

    def check(self, t, X, rtol=1e-6, label=""):
        tx, refs, F = self.at(t, X)
        txp, refp, _ = self.at(t + H, X + H * F)
        txm, refm, _ = self.at(t - H, X - H * F)
        moved = 0.0
        for i in range(self.loop.num_vehicles):
            d = (txp[i] - txm[i]) / (2 * H)
            pairs = {"dT_d": (tx[i][3:6], d[0:3]), "d2T_d": (tx[i][6:9], d[3:6]),
                     "velocity": (tx[i][12:15], d[9:12]),
                     "acceleration": (tx[i][15:18], d[12:15])}
            r, rp, rm = refs[i], refp[i], refm[i]
            if r.size == 16:
                A, W, W1 = r[1:10].reshape(3, 3), r[10:13], r[13:16]
                dA = (rp[1:10] - rm[1:10]).reshape(3, 3) / (2 * H)
                pairs["Omega_d"] = (W, _vee(A.T @ dA))
                pairs["dOmega_d"] = (W1, (rp[10:13] - rm[10:13]) / (2 * H))
            else:
                Q, W, W1 = r[1:5], r[5:8], r[8:11]
                dQ = (rp[1:5] - rm[1:5]) / (2 * H)
                pairs["Omega_d"] = (W, 2.0 * quat_multiply(quat_conjugate(Q), dQ)[1:4])
                pairs["dOmega_d"] = (W1, (rp[5:8] - rm[5:8]) / (2 * H))
            for key, (exact, fd) in pairs.items():
                err = np.max(np.abs(exact - fd))
                assert err <= rtol * (1.0 + np.max(np.abs(exact))), (label, i, key, exact, fd)
            moved = max(moved, np.max(np.abs(pairs["d2T_d"][0])))
        return moved


def random_team_state(loop, rng, k):
    """All plants' native states far from hover, as the diagram's continuous state."""
    ctx = loop.diagram.CreateDefaultContext()
    states = []
    for i, p in enumerate(loop.plants):
        x = loop.law.target(i) + rng.normal(size=3) * 3.0
        v = rng.normal(size=3) * (1.0 if k % 2 else 6.0)
        W = rng.normal(size=3) * 2.0
        att = (np.diag([1.0, -1.0, -1.0]) if (k + i) % 3 == 0
               else so3_exp(rng.normal(size=3) * 2.0))
        states.append((x, v, att, W))
    loop.set_initial_states(ctx, states)
    return ctx.get_continuous_state_vector().CopyToVector()


def test_jets_are_the_derivatives_along_the_multi_vehicle_loop():
    g = three_graph()
    law = FormationLaw(g, TRIANGLE, reference_point=[0.5, 0.2, -2.0])
    loop = build_formation_loop(mixed_team(), g, law, log=False)
    probe = Probe(loop)
    rng = np.random.default_rng(21)
    moved = 0.0
    for k in range(8):
        moved = max(moved, probe.check(0.0, random_team_state(loop, rng, k), label=k))
    assert moved > 1.0


def test_tracking_jets_are_the_derivatives_in_state_and_time():
    g = Graph(3, [[1, 0], [2, 1, 0.8], [0, 2, 0.5], [2, 0]], [1.0, 0.0, 0.2]).check()
    law = FormationLaw(g, TRIANGLE, max_reference_acceleration=[1.0, 1.0, 0.6])
    loop = build_formation_loop(mixed_team(yaw_reference=True), g, law, log=False,
                                reference=WobbleSource())
    assert loop.extractions[0].HasInputPort("heading_reference")
    probe = Probe(loop)
    rng = np.random.default_rng(22)
    for k in range(6):
        X = random_team_state(loop, rng, k)
        t = rng.uniform(0.0, 15.0)
        probe.check(t, X, label=(k, t))
        # differencing the state alone misses the reference's motion
        tx, _, F = probe.at(t, X)
        txp, _, _ = probe.at(t, X + H * F)
        txm, _, _ = probe.at(t, X - H * F)
        assert np.max(np.abs((txp[0][0:3] - txm[0][0:3]) / (2 * H) - tx[0][3:6])) > 1e-3


def test_held_links_jets_are_exact_for_the_held_signals():
    """With a sample-and-hold on the links, between samples the received neighbour
    states are constant: the jets are the derivatives along the loop with the holds'
    states frozen (differences of the plants' states only)."""
    g = three_graph()
    law = FormationLaw(g, TRIANGLE)
    loop = build_formation_loop(mixed_team(), g, law, log=False,
                                link_delay=SampleAndHold(period=0.05, delay=0.12))
    assert sorted(loop.holds) == [0, 1]
    for (i, j, _) in g.edge_list():
        assert loop.controller.HasInputPort(neighbour_port(i, j))
    probe = Probe(loop)
    rng = np.random.default_rng(23)
    for k in range(4):
        X = random_team_state(loop, rng, k)
        for j, hold in loop.holds.items():       # held values other than the live ones
            hc = hold.GetMyMutableContextFromRoot(probe.ctx)
            y = np.concatenate([rng.normal(size=3) * 2, rng.normal(size=3)])
            hc.SetDiscreteState(0, np.tile(y, hold.q + 1))
            hc.SetDiscreteState(1, y)
        probe.check(0.0, X, label=k)


# -- scalar conversion --------------------------------------------------------------------

@pytest.mark.parametrize("reference_input,held_links", [(True, False), (False, True)])
def test_controller_converts_to_autodiff_and_symbolic(reference_input, held_links):
    g = three_graph()
    law = FormationLaw(g, TRIANGLE)
    tls = [MagnitudeThrust(), MagnitudeThrust(), ProjectedThrust()]
    sys = FormationController(law, [2.0, 1.6, 2.4], tls, reference_input=reference_input,
                              held_links=held_links)
    rng = np.random.default_rng(5)
    ctx = sys.CreateDefaultContext()
    for p in range(sys.num_input_ports()):
        port = sys.get_input_port(p)
        if port.get_name().endswith("rotational_state"):
            val = np.concatenate([so3_exp(rng.normal(size=3) * 2).reshape(9),
                                  rng.normal(size=3)])
        elif port.get_name() == "reference":
            val = wobble(2.3)
        else:
            val = rng.normal(size=port.size()) * 2
        port.FixValue(ctx, val)
    want = [sys.get_output_port(i).Eval(ctx).copy() for i in range(3)]
    for conv in (sys.ToAutoDiffXd(), sys.ToSymbolic()):
        c = conv.CreateDefaultContext()
        conv.FixInputPortsFrom(sys, ctx, c)
        for i in range(3):
            got = conv.GetOutputPort(tx_jet_port(i)).Eval(c)
            vals = np.array([v.value() if hasattr(v, "value") else v.Evaluate()
                             for v in got], dtype=float)
            np.testing.assert_allclose(vals, want[i], rtol=1e-13, atol=1e-13)


# -- the linearisation ------------------------------------------------------------------

def test_linearised_hover_formation_has_the_predicted_poles():
    g = three_graph()
    law = FormationLaw(g, TRIANGLE, K1=[1.0, 1.3, 0.8], K2=[1.5, 1.8, 1.2],
                       reference_point=[1.0, -0.5, -3.0])
    team = mixed_team()
    loop = build_formation_loop(team, g, law, log=False)
    ctx = loop.diagram.CreateDefaultContext()
    states, atts = hover_states(loop)
    loop.set_initial_states(ctx, states)
    f = loop.diagram.EvalTimeDerivatives(ctx).CopyToVector()
    assert np.max(np.abs(f)) < 1e-10
    lin = Linearize(loop.diagram, ctx, equilibrium_check_tolerance=1e-8)
    T, N = formation_bases(loop, ctx, atts)
    assert T.shape[1] == 36 and N.shape[1] == 6 + 1 + 6
    A_t, A_n, resid = reduce_to_tangent(lin.A(), T, N)
    assert resid < 1e-9
    lam = np.linalg.eigvals(A_t)
    pred = np.concatenate([predicted_poles(g, law)] +
                          [attitude_error_poles(v.tracker, v.inertia) for v in team])
    assert len(pred) == 36 and np.max(lam.real) < 0
    assert _match(lam, pred) < 1e-6


# -- runs -----------------------------------------------------------------------------------

def test_triangle_with_one_vehicle_upside_down_converges_to_the_formation():
    g = Graph.leader_follower(3, [[1, 0], [2, 0]])
    assert g.is_unit_tree()
    law = FormationLaw(g, TRIANGLE, reference_point=[0.0, 0.0, -2.0])
    loop = build_formation_loop(mixed_team(), g, law)
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    loop.set_initial_states(ctx, [
        ((1.0, 2.0, 0.0), (0.0, 0.0, 0.0), np.diag([1.0, -1.0, -1.0]), (0.1, 0.0, 0.0)),
        ((-4.0, 0.5, -1.0), (1.0, 0.0, 0.0), np.eye(3), (0.0, 0.0, 0.0)),
        ((0.0, -4.0, -3.0), (0.0, 0.0, 0.0), so3_exp([0.3, 0.2, 0.0]), (0.0, 0.0, 0.0))])
    sim.Initialize()
    sim.AdvanceTo(15.0)
    t, X = loop.logged_positions(ctx)
    err = formation_error(X, g, law.offset_array, law.reference_point)
    assert err[0] > 3.0 and err[-1] < 0.05, err[-1]
    d, k, pair = min_separation(X)
    assert d > 0.5, (d, t[k], pair)
    # the consensus form (shape about the mean) is smaller still
    assert formation_error(X[-1], g, law.offset_array) <= err[-1] + 1e-12


@pytest.mark.parametrize("link_delay", [None, SampleAndHold(period=0.05, delay=0.12)],
                         ids=["live", "held_links"])
def test_compiled_formation_loop_equals_the_diagram(tmp_path, monkeypatch, link_delay):
    from se3drake.run.compiled import compile_loop
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path))
    g = Graph.leader_follower(3, [[1, 0], [2, 0], [2, 1]])
    law = FormationLaw(g, TRIANGLE, max_reference_acceleration=[1.0, 1.0, 0.6])
    states = [((1.0, 2.0, -1.0), (0.0, 0.0, 0.0), np.diag([1.0, -1.0, -1.0]), (0.1, 0.0, 0.0)),
              ((-3.0, 0.0, -1.0), (1.0, 0.0, 0.0), np.eye(3), (0.0, 0.0, 0.0)),
              ((0.0, -3.0, -3.0), (0.0, 0.0, 0.0), so3_exp([0.3, 0.2, 0.0]), (0.0, 0.0, 0.0))]

    def make(b):
        return build_formation_loop(mixed_team(yaw_reference=True), g, law, builder=b,
                                    reference=WobbleSource(), link_delay=link_delay)

    cl = compile_loop(make)
    rctx = cl.reference_diagram.CreateDefaultContext()
    cl.reference.set_initial_states(rctx, states)
    sim = Simulator(cl.diagram)
    ctx = sim.get_mutable_context()
    cl.set_state_from(rctx, ctx)
    sim.Initialize()
    sim.AdvanceTo(1.0)
    loop = build_formation_loop(mixed_team(yaw_reference=True), g, law,
                                reference=WobbleSource(), link_delay=link_delay)
    assert (len(cl.handle.holds) == 2) == (link_delay is not None)
    sim2 = Simulator(loop.diagram)
    ctx2 = sim2.get_mutable_context()
    loop.set_initial_states(ctx2, states)
    sim2.Initialize()
    sim2.AdvanceTo(1.0)
    steps = sim.get_integrator().get_num_steps_taken()
    assert steps == sim2.get_integrator().get_num_steps_taken()
    xa = ctx2.get_continuous_state_vector().CopyToVector()
    xb = cl.system.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
    assert np.max(np.abs(xa - xb) / np.maximum(1.0, np.abs(xa))) < 1e-9
    ta, Xa = loop.logged_positions(ctx2)
    tb, Xb = cl.handle.logged_positions(ctx)
    assert np.allclose(ta, tb, rtol=1e-9, atol=1e-12) and np.max(np.abs(Xa - Xb)) < 1e-9
