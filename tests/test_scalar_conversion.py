"""Scalar conversion of every LeafSystem of se3drake, and linearisation of the closed loop.

Each system converts with ToAutoDiffXd() and ToSymbolic(); at a valid point the converted
system gives the float system's outputs (and time derivatives), AutoDiff's gradients equal
central differences of the float system, and the symbolic expressions evaluate to the float
values.  Then Linearize on the closed loop of Figure 4.1 at hover returns the translational
design's poles (5.1), the attitude error poles and the manifold-normal modes -k.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.symbolic import Expression, Variable
from pydrake.systems.primitives import Linearize

import se3drake as s
from se3drake.core.geometry import euler_to_rotation, rotation_to_quaternion

M = 2.0
G = 9.81
J_FULL = np.array([[1.2, 0.1, -0.05],
                   [0.1, 1.0, 0.08],
                   [-0.05, 0.08, 0.9]])
TARGET = np.array([1.0, 2.0, 3.0])

# A valid generic point of the loop: plant state and the float signals along the loop.
X = np.array([0.3, -0.2, 0.5])
V = np.array([0.1, 0.2, -0.3])
R = euler_to_rotation([0.2, -0.3, 0.4])
W = np.array([0.3, -0.1, 0.2])
Q = rotation_to_quaternion(R)
XV = np.concatenate([X, V])
RW = np.concatenate([R.reshape(9), W])
QW = np.concatenate([Q, W])


# ---------------------------------------------------------------------------
# Generic evaluation at any scalar type
# ---------------------------------------------------------------------------
def _inputs_size(point):
    return sum(len(v) for _, v in point["inputs"]) + len(point.get("state", ()))


def evaluate(system, point, z):
    """All outputs (and time derivatives, when there is state) at the flat point z.

    ``point`` = {"inputs": [(port name, values)], "state": values (optional)}; z is the
    concatenation of the input values and the state, of the system's scalar type.
    """
    ctx = system.CreateDefaultContext()
    k = 0
    for name, val in point["inputs"]:
        n = len(val)
        system.GetInputPort(name).FixValue(ctx, z[k:k + n])
        k += n
    if "state" in point:
        ctx.SetContinuousState(z[k:])
    out = [np.asarray(system.get_output_port(i).Eval(ctx)).reshape(-1)
           for i in range(system.num_output_ports())]
    if "state" in point:
        out.append(np.asarray(system.EvalTimeDerivatives(ctx).CopyToVector()).reshape(-1))
    return np.concatenate(out)


def flat_point(point):
    return np.concatenate([np.asarray(v, float) for _, v in point["inputs"]]
                          + ([np.asarray(point["state"], float)] if "state" in point else []))


def check_conversions(system, point):
    z0 = flat_point(point)
    assert len(z0) == _inputs_size(point)
    y = evaluate(system, point, z0)
    assert np.all(np.isfinite(y))

    # AutoDiffXd: same values, gradients equal central differences of the float system.
    ad = system.ToAutoDiffXd()
    y_ad = evaluate(ad, point, InitializeAutoDiff(z0).reshape(-1))
    assert np.allclose(ExtractValue(y_ad).reshape(-1), y, rtol=1e-12, atol=1e-12)
    grad = ExtractGradient(y_ad)
    h = 1e-6
    fd = np.column_stack([(evaluate(system, point, z0 + h * e) - evaluate(system, point, z0 - h * e))
                          / (2 * h) for e in np.eye(len(z0))])
    scale = max(1.0, np.max(np.abs(fd)))
    assert np.max(np.abs(grad - fd)) < 1e-6 * scale, np.max(np.abs(grad - fd))

    # Symbolic: expressions in the free variables that evaluate to the float values.
    sym = system.ToSymbolic()
    zs = [Variable(f"z{i}") for i in range(len(z0))]
    y_sym = evaluate(sym, point, np.array([Expression(v) for v in zs]))
    env = dict(zip(zs, z0))
    assert np.allclose([e.Evaluate(env) for e in y_sym], y, rtol=1e-10, atol=1e-10)
    assert any(len(e.GetVariables()) > 0 for e in y_sym)   # not constants
    return y


# ---------------------------------------------------------------------------
# Points for each system (taken along the float loop)
# ---------------------------------------------------------------------------
def tx_jet(law=None):
    tr = s.TranslationalController(s.NestedSaturation() if law is None else law, M, G, TARGET)
    c = tr.CreateDefaultContext()
    tr.GetInputPort("translational_state").FixValue(c, XV)
    tr.GetInputPort("rotational_state").FixValue(c, RW)
    return np.asarray(tr.get_output_port().Eval(c))


def reference(extraction):
    ex = s.AttitudeExtractor(extraction)
    c = ex.CreateDefaultContext()
    ex.get_input_port().FixValue(c, tx_jet())
    return np.asarray(ex.get_output_port().Eval(c))


@pytest.mark.parametrize("representation", ["rotation_matrix", "quaternion", "euler"])
def test_plant_converts(representation):
    plant = s.VehiclePlant(mass=M, inertia=J_FULL, representation=representation)
    point = {"inputs": [("control", [M * G + 1.0, 0.3, -0.2, 0.1]),
                        ("disturbance", [0.2, -0.1, 0.3, 0.05, 0.02, -0.04])],
             "state": plant.make_state(X, V, R, W)}
    check_conversions(plant, point)


@pytest.mark.parametrize("law", [s.NestedSaturation(), s.SaturatedPD()],
                         ids=["NestedSaturation", "SaturatedPD"])
def test_translational_controller_converts(law):
    tr = s.TranslationalController(law, M, G, TARGET)
    y = check_conversions(tr, {"inputs": [("translational_state", XV),
                                          ("rotational_state", RW)]})
    assert np.allclose(y, tx_jet(law))


def test_translational_controller_with_integral_action_converts():
    """The integrator's state (and its time derivative) convert with the jet, inside MI
    and past it (where the leak acts)."""
    law = s.IntegralNestedSaturation()
    tr = s.TranslationalController(law, M, G, TARGET)
    assert tr.num_continuous_states() == 3
    for z in ([0.0, 0.0, 0.0], [0.4, -0.9, 1.6]):      # 1.6 > MI: the leak acts
        check_conversions(tr, {"inputs": [("translational_state", XV),
                                          ("rotational_state", RW)], "state": z})


def test_translational_controller_with_target_input_converts():
    tr = s.TranslationalController(s.NestedSaturation(), M, G, target_input=True)
    y = check_conversions(tr, {"inputs": [("translational_state", XV),
                                          ("rotational_state", RW),
                                          ("target_position", TARGET)]})
    # The input port and the constructor argument give the same law.
    assert np.allclose(y, tx_jet())


@pytest.mark.parametrize("extraction", [
    s.RotationExtraction(s.ConstantHeading([1.0, 1.0, 0.0])),
    s.RotationExtraction(s.LookAtPoint([10.0, 5.0, 0.0])),
    s.QuaternionExtraction(theta=np.pi / 3)],
    ids=["ConstantHeading", "LookAtPoint", "Quaternion"])
def test_attitude_extractor_converts(extraction):
    ex = s.AttitudeExtractor(extraction)
    check_conversions(ex, {"inputs": [("tx_jet", tx_jet())]})


@pytest.mark.parametrize("stabilizer", [s.ModifiedTrace(), s.QuaternionPD()],
                         ids=["ModifiedTrace", "QuaternionPD"])
def test_attitude_tracker_converts(stabilizer):
    tk = s.AttitudeTracker(stabilizer, J_FULL)
    if stabilizer.representation == "quaternion":
        point = {"inputs": [("attitude_reference", reference(s.QuaternionExtraction(np.pi / 3))),
                            ("attitude_state", QW)]}
    else:
        point = {"inputs": [("attitude_reference",
                             reference(s.RotationExtraction(s.ConstantHeading([1, 1, 0])))),
                            ("attitude_state", RW)]}
    check_conversions(tk, point)


# ---------------------------------------------------------------------------
# The closed loop: AutoDiff conversion and Linearize at hover
# ---------------------------------------------------------------------------
J_LOOP = np.diag([1.2416] * 3)


def hover_loop(kind, flip_quaternion=False):
    plant = s.VehiclePlant(mass=M, inertia=J_LOOP, representation=kind)
    if kind == "rotation_matrix":
        extraction, tracker = s.RotationExtraction(s.ConstantHeading([1.0, 1.0, 0.0])), \
            s.ModifiedTrace()
    else:
        extraction, tracker = s.QuaternionExtraction(theta=np.pi / 3), s.QuaternionPD()
    loop = s.build_position_loop(plant, s.NestedSaturation(), extraction, tracker,
                                 target_position=TARGET)
    ctx = loop.diagram.CreateDefaultContext()
    if kind == "rotation_matrix":
        attitude = extraction.hover_attitude(TARGET)
    else:
        attitude = extraction.check().hover_quaternion(TARGET)
        if flip_quaternion:
            attitude = -attitude
    plant.set_state(plant.GetMyMutableContextFromRoot(ctx), TARGET, [0, 0, 0], attitude,
                    [0, 0, 0])
    return loop, ctx


def match_spectrum(computed, expected, tol):
    """Greedy nearest matching; returns the worst distance."""
    left = list(computed)
    worst = 0.0
    for e in expected:
        i = int(np.argmin([abs(c - e) for c in left]))
        worst = max(worst, abs(left.pop(i) - e))
    assert not left
    return worst


def attitude_poles(kind):
    J = J_LOOP[0, 0]
    if kind == "rotation_matrix":
        st = s.ModifiedTrace().check()
        A = np.sum(st._a)
        return np.concatenate([np.roots([J, st.KOmega, st.KR * (A - a)]) for a in st._a])
    st = s.QuaternionPD()
    # q = theta/2 near Q = 1: J theta'' = -K_Q theta/2 - K_Omega theta'.
    return np.concatenate([np.roots([J, st.KOmega, st.KQ / 2])] * 3)


@pytest.mark.parametrize("kind", ["rotation_matrix", "quaternion"])
def test_closed_loop_converts_to_autodiff(kind):
    loop, ctx = hover_loop(kind)
    d_ad = loop.diagram.ToAutoDiffXd()
    c_ad = d_ad.CreateDefaultContext()
    x = ctx.get_continuous_state_vector().CopyToVector()
    x_off = x + 0.01 * np.sin(np.arange(len(x)))   # off the equilibrium
    for xx in (x, x_off):
        ctx.SetContinuousState(xx)
        c_ad.SetContinuousState(InitializeAutoDiff(xx).reshape(-1))
        f = loop.diagram.EvalTimeDerivatives(ctx).CopyToVector()
        f_ad = ExtractValue(d_ad.EvalTimeDerivatives(c_ad).CopyToVector()).reshape(-1)
        assert np.allclose(f_ad, f, rtol=1e-12, atol=1e-12)
    ctx.SetContinuousState(x)
    assert np.max(np.abs(loop.diagram.EvalTimeDerivatives(ctx).CopyToVector())) < 1e-9


@pytest.mark.parametrize("kind,n_states,n_normal", [("rotation_matrix", 18, 6),
                                                    ("quaternion", 13, 1)])
def test_linearize_at_hover(kind, n_states, n_normal):
    loop, ctx = hover_loop(kind)
    A = Linearize(loop.diagram, ctx).A()
    assert A.shape == (n_states, n_states)
    assert np.all(np.isfinite(A))
    ev = np.linalg.eigvals(A)
    k = loop.plant.k_manifold
    # Translational design (5.1), Table 5.2: per axis s^2 + (K2 + K1/K2) s + K1 = (s + 1)^2.
    law = s.NestedSaturation()
    K1, K2 = np.asarray(law.K1, float), np.asarray(law.K2, float)
    transl = np.concatenate([np.roots([1.0, K2[j] + K1[j] / K2[j], K1[j]]) for j in range(3)])
    kp, kd = law.linear_gains()
    assert np.allclose(kp, K1) and np.allclose(kd, K2 + K1 / K2)
    assert np.allclose(transl, -1.0, atol=1e-6)
    assert np.sum(np.abs(ev + 1.0) < 1e-3) == 6
    # The full spectrum: translation, attitude error (4.7), manifold-normal modes.
    expected = np.concatenate([transl, attitude_poles(kind), [-k] * n_normal])
    assert match_spectrum(ev, expected, 1e-3) < 1e-3
    assert match_spectrum([e for e in ev if abs(e + 1.0) > 1e-3],
                          [e for e in expected if abs(e + 1.0) > 1e-3], 1e-6) < 1e-6
    # The -k eigenspace is n_normal-dimensional (normal to SO(3) in R^9 / to S^3 in R^4).
    assert np.linalg.matrix_rank(A + k * np.eye(n_states), tol=1e-8) == n_states - n_normal
    assert np.max(ev.real) < -0.99


def test_linearize_at_the_other_quaternion_is_unstable():
    """-Q_d is the same rotation but Q_t = -1: for QuaternionPD a saddle (sign matters)."""
    loop, ctx = hover_loop("quaternion", flip_quaternion=True)
    ev = np.linalg.eigvals(Linearize(loop.diagram, ctx).A())
    J, st = J_LOOP[0, 0], s.QuaternionPD()
    saddle = np.max(np.roots([J, st.KOmega, -st.KQ / 2]).real)
    assert np.sum(np.abs(ev - saddle) < 1e-6) == 3
