"""The feed-forward of the inner loop is exact along the loop actually simulated.

Remarks 4.3.2 and 4.3.5: ``Omega_d`` and ``dOmega_d/dt`` are the time derivatives of
``R_d = R(T_d(x, v), x)`` and of ``Omega_d`` along the closed loop.  That loop's
acceleration ``g e3 - u1 R e3 / m`` depends on the thrust the tracker applies, so the
translational stage must take its jet along the tracker's thrust law (``u1 = |T_d|``
for (4.6)/(4.8) and Section 6.1, ``-T_d . R e3`` for Lee et al.'s tracker).

For every tracker and translational stage this file builds the closed loop
(:func:`~se3drake.loops.position_loop.build_position_loop`), and at random states, many far
from hover (upside down, large velocities and rates), compares the extraction's output
with central differences along the closed-loop vector field f: the state steps by
``+-h f(x)`` (and the time by ``+-h``, which matters with a time-varying reference):

    Omega_d   ~ S^-1(R_d^T (R_d(x + h f) - R_d(x - h f)) / 2h)        (rotation matrices)
              ~ 2 nu(Q_d^-1 (Q_d(x + h f) - Q_d(x - h f)) / 2h)       (quaternions)
    dOmega_d  ~ (Omega_d(x + h f) - Omega_d(x - h f)) / 2h

(for the Euler pair: dPhibar/dt and d2Phibar/dt2 against differences of Phibar and of
dPhibar/dt).  The tracking form of the translational stages (a ``reference`` input: a
circle with a turning yaw, exact derivatives) is checked the same way, T_d's jet
included, and against the regulation law for a constant reference (bit for bit).
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

import se3drake as s
from se3drake.blocks.control.attitude_stabilizer import (MAGNITUDE_THRUST, MagnitudeThrust,
                                                         ProjectedThrust, thrust_law_of)
from se3drake.blocks.control.euler_attitude import EulerExtraction, EulerTracker
from se3drake.blocks.control.geometric_tracker import LeeGeometric
from se3drake.core.geometry import quat_conjugate, quat_multiply, so3_exp
from se3drake.blocks.control.heading import YawReference
from se3drake.blocks.control.systems import TranslationalController, translational_jet

MASS, GRAV = 2.0, 9.81
J_FULL = np.array([[1.2, 0.1, -0.05], [0.1, 1.0, 0.08], [-0.05, 0.08, 0.9]])
XBAR = np.array([0.5, -0.2, 0.3])
H = 1e-5

# (plant representation, extraction, tracker law)
TRACKERS = {
    "modified_trace": ("rotation_matrix",
                       lambda: s.RotationExtraction(s.LookAtPoint([8.0, -3.0, 0.5])),
                       lambda: s.ModifiedTrace()),
    "quaternion_pd": ("quaternion", lambda: s.QuaternionExtraction(theta=np.pi),
                      lambda: s.QuaternionPD()),
    "lee_geometric": ("rotation_matrix",
                      lambda: s.RotationExtraction(s.ConstantHeading([1.0, 0.0, 0.0])),
                      lambda: LeeGeometric()),
    "euler": ("euler", lambda: EulerExtraction(yaw=0.3), lambda: EulerTracker()),
}
TRANSLATIONAL = {"nested_saturation": lambda: s.NestedSaturation(),
                 "saturated_pd": lambda: s.SaturatedPD()}


# -- a closed-form reference: a circle with a turning yaw ------------------------------

def circle_reference(t, r=2.0, w=0.7, height=-1.5, yaw_rate=0.4, yaw_wobble=0.3):
    """The 18-vector (x_d, v_d, a_d, j_d, s_d, psi_d, dpsi_d, d2psi_d) at time t."""
    c, sn = np.cos(w * t), np.sin(w * t)
    rows = [np.array([r * c, r * sn, height]),
            np.array([-r * w * sn, r * w * c, 0.0]),
            np.array([-r * w**2 * c, -r * w**2 * sn, 0.0]),
            np.array([r * w**3 * sn, -r * w**3 * c, 0.0]),
            np.array([r * w**4 * c, r * w**4 * sn, 0.0])]
    psi = yaw_rate * t + yaw_wobble * np.sin(t)
    dpsi = yaw_rate + yaw_wobble * np.cos(t)
    ddpsi = -yaw_wobble * np.sin(t)
    return np.concatenate(rows + [np.array([psi, dpsi, ddpsi])])


@TemplateSystem.define("CircleSource_")
def CircleSource_(T):

    class Impl(LeafSystem_[T]):
        """Output ``reference`` (18) = :func:`circle_reference` (t); constant if frozen."""

        def _construct(self, frozen=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.frozen = frozen
            self.DeclareVectorOutputPort("reference", 18, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.frozen, converter=converter)

        def _calc(self, context, output):
            if self.frozen is not None:
                output.SetFromVector(self.frozen)
                return
            t = context.get_time()
            r, w, height, k, a = 2.0, 0.7, -1.5, 0.4, 0.3
            c, sn = np.cos(w * t), np.sin(w * t)
            z = 0.0 * t
            out = [r * c, r * sn, height + z, -r * w * sn, r * w * c, z,
                   -r * w**2 * c, -r * w**2 * sn, z, r * w**3 * sn, -r * w**3 * c, z,
                   r * w**4 * c, r * w**4 * sn, z,
                   k * t + a * np.sin(t), k + a * np.cos(t), -a * np.sin(t)]
            output.SetFromVector(np.array(out))

    return Impl


CircleSource = CircleSource_[None]


def test_circle_source_is_the_closed_form():
    src = CircleSource()
    ctx = src.CreateDefaultContext()
    for t in (0.0, 1.3, 7.9):
        ctx.SetTime(t)
        assert np.allclose(src.get_output_port().Eval(ctx), circle_reference(t), atol=1e-15)
    # and its derivatives are exact: each block is the central difference of the previous
    t, h = 2.1, 1e-5
    d = (circle_reference(t + h) - circle_reference(t - h)) / (2 * h)
    r = circle_reference(t)
    for k in range(4):
        assert np.allclose(d[3 * k:3 * k + 3], r[3 * k + 3:3 * k + 6], atol=1e-8)
    assert np.allclose(d[15:17], r[16:18], atol=1e-8)


# -- the loop and the central differences ----------------------------------------------

def _plant(rep):
    return s.VehiclePlant(mass=MASS, inertia=J_FULL, representation=rep)


def _loop(tracker, translational, reference=None, extraction=None, **kw):
    rep, ex, tk = TRACKERS[tracker]
    plant = _plant(rep)
    loop = s.build_position_loop(plant, TRANSLATIONAL[translational](),
                                 ex() if extraction is None else extraction,
                                 s.AttitudeTracker(tk(), J_FULL), target_position=XBAR,
                                 log=False, reference=reference, **kw)
    return loop, loop.diagram.CreateDefaultContext()


def _vee(A):
    return 0.5 * np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])


def _split(rep, r):
    """(attitude, Omega_d, dOmega_d) of an attitude_reference vector."""
    if rep == "rotation_matrix":
        return r[1:10].reshape(3, 3), r[10:13], r[13:16]
    if rep == "quaternion":
        return r[1:5], r[5:8], r[8:11]
    return r[1:4], r[4:7], r[7:10]


def _rate(rep, A, Ap, Am, h):
    """The rate of the attitude reference from its central difference."""
    dA = (Ap - Am) / (2 * h)
    if rep == "rotation_matrix":
        return _vee(A.T @ dA)
    if rep == "quaternion":
        return 2.0 * quat_multiply(quat_conjugate(A), dA)[1:4]
    return dA


class Probe:
    """Signals of a loop at (t, state) and their central differences along the loop."""

    def __init__(self, loop, ctx):
        self.loop, self.ctx = loop, ctx
        self.pctx = loop.plant.GetMyContextFromRoot(ctx)
        self.rep = loop.extraction.representation

    def at(self, t, x):
        self.ctx.SetTime(t)
        self.pctx.SetContinuousState(x)
        ex, tr, tk = self.loop.extraction, self.loop.translational, self.loop.tracker
        return dict(
            ref=ex.GetOutputPort("attitude_reference").Eval(ex.GetMyContextFromRoot(self.ctx)).copy(),
            tx=tr.GetOutputPort("tx_jet").Eval(tr.GetMyContextFromRoot(self.ctx)).copy(),
            u=tk.GetOutputPort("control").Eval(tk.GetMyContextFromRoot(self.ctx)).copy(),
            f=self.loop.plant.EvalTimeDerivatives(self.pctx).CopyToVector())

    def compare(self, t, x, h=H):
        """(exact, differenced) pairs: Omega_d, dOmega_d, dT_d, d2T_d."""
        p0 = self.at(t, x)
        f = p0["f"]
        pp, pm = self.at(t + h, x + h * f), self.at(t - h, x - h * f)
        A, W, W1 = _split(self.rep, p0["ref"])
        Ap, Wp, _ = _split(self.rep, pp["ref"])
        Am, Wm, _ = _split(self.rep, pm["ref"])
        d = (pp["tx"] - pm["tx"]) / (2 * h)
        self.at(t, x)
        return {"Omega_d": (W, _rate(self.rep, A, Ap, Am, h)),
                "dOmega_d": (W1, (Wp - Wm) / (2 * h)),
                "dT_d": (p0["tx"][3:6], d[0:3]),
                "d2T_d": (p0["tx"][6:9], d[3:6]),
                "velocity": (p0["tx"][12:15], d[9:12]),
                "acceleration": (p0["tx"][15:18], d[12:15])}, p0


def random_states(plant, rng, n):
    """States far from hover: upside down, on the side, fast, spinning."""
    out = []
    for k in range(n):
        x = XBAR + rng.normal(size=3) * 3.0
        v = rng.normal(size=3) * (1.0 if k % 2 else 6.0)
        W = rng.normal(size=3) * 2.0
        if plant.representation == "euler":
            att = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2),
                            rng.uniform(-np.pi, np.pi)])
        elif k == 0:
            att = np.diag([1.0, -1.0, -1.0])                  # upside down
        elif k == 1:
            att = so3_exp([np.pi / 2, 0.0, 0.0])               # on its side
        else:
            att = so3_exp(rng.normal(size=3) * 2.0)
        out.append(plant.make_state(x, v, att, W))
    return out


def _assert_match(pairs, rtol, label, keys=("Omega_d", "dOmega_d", "dT_d", "d2T_d",
                                              "velocity", "acceleration")):
    for key in keys:
        exact, fd = pairs[key]
        err = np.max(np.abs(exact - fd))
        scale = 1.0 + np.max(np.abs(exact))
        assert err <= rtol * scale, (label, key, exact, fd, err)


# -- Item 0: every tracker, every translational stage ----------------------------------

def test_trackers_declare_their_thrust_law():
    for name in ("modified_trace", "quaternion_pd", "euler"):
        assert TRACKERS[name][2]().thrust_law == MagnitudeThrust()
    assert LeeGeometric().thrust_law == ProjectedThrust()
    assert thrust_law_of(object()) is MAGNITUDE_THRUST        # a stage declaring none
    assert s.AttitudeTracker(LeeGeometric()).thrust_law == ProjectedThrust()
    # and build_position_loop gives the tracker's law to a translational law ...
    loop, _ = _loop("lee_geometric", "nested_saturation")
    assert loop.translational.thrust_law == ProjectedThrust()
    loop, _ = _loop("modified_trace", "saturated_pd")
    assert loop.translational.thrust_law == MagnitudeThrust()
    # ... and refuses a translational system that disagrees with the tracker
    plant = _plant("rotation_matrix")
    with pytest.raises(ValueError, match="thrust law MagnitudeThrust.*ProjectedThrust"):
        s.build_position_loop(plant, TranslationalController(s.NestedSaturation(), MASS, GRAV),
                              s.RotationExtraction(), LeeGeometric(), log=False)
    s.build_position_loop(plant, TranslationalController(s.NestedSaturation(), MASS, GRAV,
                                                         thrust_law=ProjectedThrust()),
                          s.RotationExtraction(), LeeGeometric(), log=False)


@pytest.mark.parametrize("translational", sorted(TRANSLATIONAL))
@pytest.mark.parametrize("tracker", sorted(TRACKERS))
def test_feedforward_is_the_derivative_along_the_closed_loop(tracker, translational):
    loop, ctx = _loop(tracker, translational)
    probe = Probe(loop, ctx)
    law = loop.tracker.thrust_law
    rng = np.random.default_rng(abs(hash((tracker, translational))) % 2**32)
    moved = 0.0
    for k, x in enumerate(random_states(loop.plant, rng, 12)):
        pairs, p0 = probe.compare(0.0, x)
        _assert_match(pairs, 1e-6, (tracker, translational, k))
        moved = max(moved, np.max(np.abs(pairs["dOmega_d"][0])))
        # The thrust the tracker applies is its declared law's, the one the jet assumes.
        R = loop.plant.rotation_from_state(x)
        assert p0["u"][0] == pytest.approx(law.value(p0["tx"][0:3], R[:, 2]), rel=1e-12,
                                           abs=1e-12)
    assert moved > 0.5          # far from hover: the feed-forward is not trivially zero


def test_magnitude_law_under_the_projecting_tracker_is_not_exact():
    """The bug this file guards against: Lee's tracker applies -T_d . R e3, so a jet taken
    with u1 = |T_d| gives an Omega_d that is not the derivative of R_d along the loop."""
    loop, ctx = _loop("lee_geometric", "nested_saturation")
    probe = Probe(loop, ctx)
    ex = loop.extraction.law
    rng = np.random.default_rng(7)
    worst = 0.0
    for x in random_states(loop.plant, rng, 8):
        pairs, _ = probe.compare(0.0, x)
        R, W = loop.plant.rotation_from_state(x), x[15:18]
        j = translational_jet(loop.translational.law, x[0:3], x[3:6], XBAR, R, W, MASS, GRAV,
                              MAGNITUDE_THRUST)
        _, _, Wd, _ = ex.reference((j[0:3], j[3:6], j[6:9]), (j[9:12], j[12:15], j[15:18]))
        fd = pairs["Omega_d"][1]
        worst = max(worst, np.max(np.abs(Wd - fd)) / (1.0 + np.max(np.abs(fd))))
    assert worst > 0.1, worst


# -- Item 2: tracking a time-varying reference -----------------------------------------

def _yaw_extraction():
    return s.RotationExtraction(YawReference(yaw=0.0))


@pytest.mark.parametrize("translational", sorted(TRANSLATIONAL))
@pytest.mark.parametrize("tracker", ["modified_trace", "lee_geometric", "quaternion_pd"])
def test_tracking_jet_is_the_derivative_along_the_closed_loop(tracker, translational):
    """T_d's jet (with the reference's jerk and snap) and the feed-forward (with the yaw
    reference's jet for the rotation extraction) against differences in (t, x)."""
    extraction = _yaw_extraction() if tracker != "quaternion_pd" else None
    loop, ctx = _loop(tracker, translational, reference=CircleSource(), extraction=extraction)
    assert loop.reference is not None and loop.translational.reference_input
    assert loop.extraction.HasInputPort("heading_reference") == (extraction is not None)
    probe = Probe(loop, ctx)
    rng = np.random.default_rng(11)
    for k, x in enumerate(random_states(loop.plant, rng, 10)):
        t = rng.uniform(0.0, 20.0)
        pairs, _ = probe.compare(t, x)
        _assert_match(pairs, 1e-6, (tracker, translational, k, t))
        # differencing in x alone (time frozen) misses the reference's motion
        p0 = probe.at(t, x)
        pp, pm = probe.at(t, x + H * p0["f"]), probe.at(t, x - H * p0["f"])
        frozen = (pp["tx"][0:3] - pm["tx"][0:3]) / (2 * H)
        assert np.max(np.abs(frozen - pairs["dT_d"][0])) > 1e-3


def test_tracking_with_a_constant_reference_is_the_regulation_law_bit_for_bit():
    rng = np.random.default_rng(5)
    for name, make in TRANSLATIONAL.items():
        for tl in (MagnitudeThrust(), ProjectedThrust()):
            law = make().check(GRAV)
            for _ in range(10):
                x, v, W = rng.normal(size=3) * 3, rng.normal(size=3) * 4, rng.normal(size=3)
                R = so3_exp(rng.normal(size=3) * 2)
                z = np.zeros(3)
                a = translational_jet(law, x, v, XBAR, R, W, MASS, GRAV, tl)
                b = translational_jet(law, x, v, None, R, W, MASS, GRAV, tl,
                                      reference=(XBAR, z, z, z, z))
                assert np.array_equal(a, b), (name, a - b)
    # and through the ports: a frozen source gives the regulation loop's signals
    frozen = np.concatenate([XBAR, np.zeros(12), [0.0, 0.0, 0.0]])
    reg, rctx = _loop("modified_trace", "nested_saturation")
    trk, tctx = _loop("modified_trace", "nested_saturation", reference=CircleSource(frozen))
    for x in random_states(reg.plant, rng, 4):
        a, b = Probe(reg, rctx).at(0.0, x), Probe(trk, tctx).at(0.0, x)
        assert np.array_equal(a["tx"], b["tx"]) and np.array_equal(a["u"], b["u"])


def test_yaw_reference_heading_has_the_exact_jet():
    law = YawReference(yaw=0.2).check()
    assert np.allclose(law.hover_heading(None), [np.cos(0.2), np.sin(0.2), 0.0])
    x = (np.zeros(3),) * 3
    for t in (0.0, 0.9, 4.2):
        r = circle_reference(t)
        h0, h1, h2 = law.heading_jet(x, tuple(r[15:18]))
        assert np.allclose(h0, [np.cos(r[15]), np.sin(r[15]), 0.0])
        rp, rm = circle_reference(t + H), circle_reference(t - H)
        jp, jm = law.heading_jet(x, tuple(rp[15:18])), law.heading_jet(x, tuple(rm[15:18]))
        assert np.allclose(h1, (jp[0] - jm[0]) / (2 * H), atol=1e-9)
        assert np.allclose(h2, (jp[1] - jm[1]) / (2 * H), atol=1e-9)
    # without a yaw jet: the constant yaw; at hover R_d = Rz(yaw)
    ex = s.RotationExtraction(law).check()
    R = ex.rotation(np.array([0.0, 0.0, -MASS * GRAV]), np.zeros(3))
    assert np.allclose(R, ex.hover_attitude(np.zeros(3)))
    assert np.allclose(R[:, 0], [np.cos(0.2), np.sin(0.2), 0.0])


def test_the_loop_tracks_the_circle_and_the_yaw():
    """Closed loop with the circle reference (|a_d| = r w^2 = 0.98 m/s^2): the position
    and heading errors die out."""
    loop, _ = _loop("modified_trace", "nested_saturation", reference=CircleSource(),
                    extraction=_yaw_extraction())
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    pctx = loop.plant.GetMyContextFromRoot(ctx)
    r0 = circle_reference(0.0)
    # off the circle by 0.6 m, at the reference's speed, yawed 0.5 rad away, rolling
    pctx.SetContinuousState(loop.plant.make_state(r0[0:3] + [0.3, -0.4, 0.3], r0[3:6],
                                                  so3_exp([0.1, 0.0, 0.5]), [0.2, 0.0, 0.3]))
    sim.get_mutable_integrator().set_target_accuracy(1e-4)
    T = 12.0
    sim.AdvanceTo(T)
    st = pctx.get_continuous_state_vector().CopyToVector()
    r = circle_reference(T)
    assert np.linalg.norm(st[0:3] - r[0:3]) < 5e-4
    R = loop.plant.rotation_from_state(st)
    ex = loop.extraction
    Rd = ex.GetOutputPort("attitude_reference").Eval(
        ex.GetMyContextFromRoot(ctx))[1:10].reshape(3, 3)
    assert np.max(np.abs(Rd.T @ R - np.eye(3))) < 1e-4
    # the body x axis is the yaw direction h = (cos psi_d, sin psi_d, 0) projected on the
    # plane normal to the thrust: it lies in span(h, R e3)
    h = np.array([np.cos(r[15]), np.sin(r[15]), 0.0])
    assert abs(np.linalg.det(np.column_stack([R[:, 0], h, R[:, 2]]))) < 1e-4
    assert R[:, 0] @ h > 0.99


def test_check_reference_reports_the_excess():
    for law in (s.NestedSaturation(), s.SaturatedPD()):
        assert law.check_reference([3.0, 3.0, 4.0], GRAV) is law      # 4 < 9.81 - 5
        with pytest.raises(ValueError, match=r"exceeds the margin g - M_3 = 9.81 - 5 = 4.81 "
                                             r"m/s\^2 by 0.19 m/s\^2"):
            law.check_reference([0.0, 0.0, 5.0], GRAV)
        with pytest.raises(ValueError, match=r"at t = 3.5 s"):
            law.check_reference([0.0, 0.0, 6.0], GRAV, time=3.5)
        with pytest.raises(ValueError, match=">= 0"):
            law.check_reference([-1.0, 0.0, 0.0], GRAV)
    # horizontal accelerations are fed forward outside the saturations: no margin needed
    s.NestedSaturation().check_reference([20.0, 20.0, 0.0], GRAV)


def test_reference_arguments_are_checked():
    plant = _plant("rotation_matrix")
    with pytest.raises(ValueError, match="use one"):
        s.build_position_loop(plant, s.NestedSaturation(), s.RotationExtraction(),
                              s.ModifiedTrace(), reference=CircleSource(), target_input=True)
    with pytest.raises(ValueError, match="output port 'reference' of size 18"):
        s.build_position_loop(plant, s.NestedSaturation(), s.RotationExtraction(),
                              s.ModifiedTrace(), reference=s.ModifiedTrace())
    with pytest.raises(ValueError, match="'reference' input"):
        s.build_position_loop(_plant("rotation_matrix"),
                              TranslationalController(s.NestedSaturation(), MASS, GRAV),
                              s.RotationExtraction(), s.ModifiedTrace(),
                              reference=CircleSource())
    with pytest.raises(ValueError, match="YawReference"):
        s.build_position_loop(_plant("rotation_matrix"), s.NestedSaturation(),
                              _yaw_extraction(), s.ModifiedTrace())
    with pytest.raises(ValueError, match="use one"):
        TranslationalController(s.NestedSaturation(), reference_input=True, target_input=True)


def test_new_ports_convert_to_autodiff_and_expression():
    """The tracking controller and the yaw-fed extraction are scalar-generic: AutoDiffXd
    gradients equal central differences, Expressions evaluate to the float values."""
    from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
    from pydrake.symbolic import Evaluate, Expression, Variable
    rng = np.random.default_rng(2)
    R = so3_exp([0.3, -0.4, 1.1])
    tr = TranslationalController(s.NestedSaturation(), MASS, GRAV, thrust_law=ProjectedThrust(),
                                 reference_input=True)
    ex = s.AttitudeExtractor(_yaw_extraction())
    inputs = {id(tr): [("translational_state", rng.normal(size=6)),
                       ("rotational_state", np.concatenate([R.reshape(9), rng.normal(size=3)])),
                       ("reference", circle_reference(1.7))],
              id(ex): [("tx_jet", None), ("heading_reference", circle_reference(1.7)[15:18])]}
    c = tr.CreateDefaultContext()
    for name, val in inputs[id(tr)]:
        tr.GetInputPort(name).FixValue(c, val)
    inputs[id(ex)][0] = ("tx_jet", tr.get_output_port().Eval(c).copy())
    for system in (tr, ex):
        pts = inputs[id(system)]
        z0 = np.concatenate([v for _, v in pts])

        def run(sysT, z):
            cc = sysT.CreateDefaultContext()
            k = 0
            for name, val in pts:
                sysT.GetInputPort(name).FixValue(cc, z[k:k + len(val)])
                k += len(val)
            return np.asarray(sysT.get_output_port().Eval(cc)).reshape(-1)

        y = run(system, z0)
        ad = run(system.ToAutoDiffXd(), InitializeAutoDiff(z0).reshape(-1))
        assert np.allclose(ExtractValue(ad).reshape(-1), y, rtol=1e-13, atol=1e-13)
        G = ExtractGradient(ad)
        for i in rng.choice(len(z0), 4, replace=False):
            dz = np.zeros(len(z0))
            dz[i] = 1e-6
            fd = (run(system, z0 + dz) - run(system, z0 - dz)) / 2e-6
            assert np.allclose(G[:, i], fd, rtol=1e-5, atol=1e-5)
        zs = [Variable(f"z{i}") for i in range(len(z0))]
        ys = run(system.ToSymbolic(), np.array([Expression(v) for v in zs]))
        env = dict(zip(zs, z0))
        assert np.allclose(Evaluate(ys, env).reshape(-1), y, rtol=1e-12, atol=1e-12)
