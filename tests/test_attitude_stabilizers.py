"""Attitude stabilizers of Section 5.3: ModifiedTrace (5.3) and QuaternionPD.

Checks, on the rigid body ``dR/dt = R S(Omega), J dOmega/dt + Omega x J Omega = tau``:

* ModifiedTrace: the gradient form and the printed form have the same
  linearisation at (I, 0), ``-K_R diag(A - a_i)`` and ``-K_Omega I``; only the
  gradient form makes ``W = K_R sum a_i (1 - e_i.R e_i) + Omega.J Omega/2`` a
  Lyapunov function with ``dW/dt = -K_Omega |Omega|^2`` (the printed form can
  increase W); the closed loops are exponentially stable at (I, 0) and the other
  critical points (rotations by pi about e_i) are unstable.
* QuaternionPD: with Wen's sign ``-K_Q nu(Q)`` (I, 0) is stable and W decreases at
  rate K_Omega |Omega|^2; with the sign printed in Section 5.3 (I, 0) is a saddle and
  (-I, 0) is the stable one.
* check() rejects bad parameters with a message naming them.
* From random initial attitudes the error system (4.7) converges (RK4, 10 s).
"""

import numpy as np
import pytest

from se3drake import ModifiedTrace, QuaternionPD
from se3drake.core import geometry as g

E = np.eye(3)
J_DIAG = np.diag([1.2416] * 3)
J_FULL = np.array([[1.30, 0.12, -0.07],
                   [0.12, 0.95, 0.09],
                   [-0.07, 0.09, 1.60]])
INERTIAS = {"diagonal": J_DIAG, "nondiagonal": J_FULL}


def test_inertias_are_spd():
    for J in INERTIAS.values():
        np.testing.assert_allclose(J, J.T)
        assert np.all(np.linalg.eigvalsh(J) > 0)


def random_rotation(r, max_angle=np.pi):
    a = r.normal(size=3)
    return g.so3_exp(a / np.linalg.norm(a) * r.uniform(0.0, max_angle))


def random_quaternion(r):
    Q = r.normal(size=4)
    return Q / np.linalg.norm(Q)


def rigid_body_rates(J, Omega, tau):
    return np.linalg.solve(J, tau - np.cross(Omega, J @ Omega))


def fd_jac(f, x0, h=1e-6):
    cols = []
    for k in range(len(x0)):
        e = np.zeros(len(x0))
        e[k] = h
        cols.append((f(x0 + e) - f(x0 - e)) / (2 * h))
    return np.column_stack(cols)


def max_real_eig(A):
    return float(np.max(np.linalg.eigvals(A).real))


# --------------------------------------------------------------------------
# (a) ModifiedTrace
# --------------------------------------------------------------------------
@pytest.mark.parametrize("form", ["gradient", "printed"])
def test_modified_trace_linearisation_at_identity(form):
    st = ModifiedTrace(form=form).check()
    a = np.asarray(st.a)
    Kth = fd_jac(lambda th: st.torque(g.so3_exp(th), np.zeros(3)), np.zeros(3))
    KW = fd_jac(lambda W: st.torque(np.eye(3), W), np.zeros(3))
    np.testing.assert_allclose(Kth, -st.KR * np.diag(a.sum() - a), atol=1e-6 * st.KR)
    np.testing.assert_allclose(KW, -st.KOmega * E, atol=1e-9)
    np.testing.assert_allclose(st.torque(np.eye(3), np.zeros(3)), np.zeros(3), atol=0)


def test_modified_trace_forms_differ_away_from_identity():
    grad = ModifiedTrace(form="gradient").check()
    prin = ModifiedTrace(form="printed").check()
    r = np.random.default_rng(60)
    R = random_rotation(r)
    assert np.linalg.norm(grad.torque(R, np.zeros(3)) - prin.torque(R, np.zeros(3))) > 1.0
    # With equal weights the two sums coincide (so the difference comes from distinct a_i).
    eq_g = ModifiedTrace(a=[1.0, 1.0 + 1e-12, 1.0 + 2e-12], form="gradient").check()
    eq_p = ModifiedTrace(a=[1.0, 1.0 + 1e-12, 1.0 + 2e-12], form="printed").check()
    np.testing.assert_allclose(eq_g.torque(R, np.zeros(3)), eq_p.torque(R, np.zeros(3)),
                               atol=1e-8)


def modified_trace_Wdot(st, J, R, W):
    """Exact dW/dt along dR/dt = R S(W), dW/dt = J^-1 (tau - W x J W)."""
    a = np.asarray(st.a)
    Rdot = R @ g.hat(W)
    Wdot = rigid_body_rates(J, W, st.torque(R, W))
    return -st.KR * np.sum(a * np.diag(Rdot)) + W @ J @ Wdot


def test_modified_trace_potential():
    st = ModifiedTrace().check()
    r = np.random.default_rng(61)
    for _ in range(20):
        R = random_rotation(r)
        assert st.potential(R) == pytest.approx(np.sum(np.asarray(st.a) * (1 - np.diag(R))))
    assert st.potential(np.eye(3)) == 0.0


@pytest.mark.parametrize("Jname", list(INERTIAS))
def test_modified_trace_gradient_form_is_lyapunov(Jname):
    J = INERTIAS[Jname]
    r = np.random.default_rng(62)
    for KR, KW, a in [(200.0, 8.0, [0.9, 1.0, 1.1]), (3.0, 0.5, [0.2, 2.0, 5.0])]:
        st = ModifiedTrace(KR=KR, KOmega=KW, a=a, form="gradient").check()
        for _ in range(200):
            R, W = random_rotation(r), r.normal(size=3) * 10.0 ** r.uniform(-2, 1)
            Wd = modified_trace_Wdot(st, J, R, W)
            assert Wd == pytest.approx(-KW * W @ W, abs=1e-9 * (1 + KR + W @ W))


def test_modified_trace_printed_form_can_increase_W():
    st = ModifiedTrace(form="printed").check()
    r = np.random.default_rng(63)
    found = []
    for _ in range(2000):
        R, W = random_rotation(r), 0.05 * r.normal(size=3)
        Wd = modified_trace_Wdot(st, J_DIAG, R, W)
        if Wd > 1e-6:
            found.append((R, W, Wd))
    assert found, "no state found where the printed (5.3) increases W"
    R, W, Wd = max(found, key=lambda f: f[2])
    assert Wd > 1.0      # clearly positive, not rounding
    # ... while the gradient form at the same state decreases W
    gr = ModifiedTrace(form="gradient").check()
    assert modified_trace_Wdot(gr, J_DIAG, R, W) < 0


def modified_trace_closed_loop_matrix(st, J, R0=np.eye(3)):
    """Linearisation of (R, Omega) at (R0, 0) in the chart R = R0 exp(S(theta)).

    d theta/dt = Omega + O(|theta||Omega|), so A = [[0, I], [J^-1 dtau/dtheta, J^-1 dtau/dOmega]],
    the torque derivatives by finite differences.
    """
    def f(x):
        th, W = x[:3], x[3:]
        R = R0 @ g.so3_exp(th)
        return np.concatenate([W, rigid_body_rates(J, W, st.torque(R, W))])

    A = fd_jac(f, np.zeros(6))
    np.testing.assert_allclose(A[:3], np.hstack([np.zeros((3, 3)), E]), atol=1e-9)
    return A


@pytest.mark.parametrize("form", ["gradient", "printed"])
@pytest.mark.parametrize("Jname", list(INERTIAS))
def test_modified_trace_closed_loop_stable_at_identity(form, Jname):
    st = ModifiedTrace(form=form).check()
    J = INERTIAS[Jname]
    A = modified_trace_closed_loop_matrix(st, J)
    assert max_real_eig(A) < -0.5
    a = np.asarray(st.a)
    Aan = np.block([[np.zeros((3, 3)), E],
                    [-st.KR * np.linalg.solve(J, np.diag(a.sum() - a)),
                     -st.KOmega * np.linalg.inv(J)]])
    np.testing.assert_allclose(A, Aan, atol=1e-5 * st.KR)


@pytest.mark.parametrize("form", ["gradient", "printed"])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_modified_trace_other_critical_points_are_unstable(form, axis):
    """The rotations by pi about e_i are equilibria of the loop, and unstable."""
    st = ModifiedTrace(form=form).check()
    R0 = g.so3_exp(np.pi * E[axis])
    np.testing.assert_allclose(st.torque(R0, np.zeros(3)), np.zeros(3), atol=1e-12)
    A = modified_trace_closed_loop_matrix(st, J_DIAG, R0)
    assert max_real_eig(A) > 0.1


# --------------------------------------------------------------------------
# (b) QuaternionPD
# --------------------------------------------------------------------------
def quat_closed_loop(st, J):
    def f(Q, W):
        Qdot = 0.5 * g.quat_multiply(Q, np.concatenate(([0.0], W)))
        return Qdot, rigid_body_rates(J, W, st.torque(Q, W))
    return f


def quat_closed_loop_matrix(st, J, eta_sign):
    """6x6 linearisation of the 7-state loop at (eta_sign, 0, 0): chart eta = s sqrt(1 - |q|^2)."""
    f = quat_closed_loop(st, J)

    def fq(x):
        q, W = x[:3], x[3:]
        Q = np.concatenate(([eta_sign * np.sqrt(1.0 - q @ q)], q))
        Qdot, Wdot = f(Q, W)
        return np.concatenate([Qdot[1:], Wdot])

    return fd_jac(fq, np.zeros(6))


@pytest.mark.parametrize("Jname", list(INERTIAS))
def test_quaternion_pd_wen_sign_stable_at_identity(Jname):
    J = INERTIAS[Jname]
    st = QuaternionPD(sign="wen").check()
    A = quat_closed_loop_matrix(st, J, +1.0)
    Jinv = np.linalg.inv(J)
    Aan = np.block([[np.zeros((3, 3)), 0.5 * E], [-st.KQ * Jinv, -st.KOmega * Jinv]])
    np.testing.assert_allclose(A, Aan, atol=1e-6 * st.KQ)
    assert max_real_eig(A) < -0.5
    # the other quaternion of the identity rotation is a saddle of Wen's law
    assert max_real_eig(quat_closed_loop_matrix(st, J, -1.0)) > 0.5


@pytest.mark.parametrize("Jname", list(INERTIAS))
def test_quaternion_pd_printed_sign_unstable_at_identity(Jname):
    J = INERTIAS[Jname]
    st = QuaternionPD(sign="printed").check()
    A = quat_closed_loop_matrix(st, J, +1.0)
    Jinv = np.linalg.inv(J)
    Aan = np.block([[np.zeros((3, 3)), 0.5 * E], [+st.KQ * Jinv, -st.KOmega * Jinv]])
    np.testing.assert_allclose(A, Aan, atol=1e-6 * st.KQ)
    assert max_real_eig(A) > 0.5
    # ... and stabilizes (-I, 0), the other quaternion of the same rotation
    assert max_real_eig(quat_closed_loop_matrix(st, J, -1.0)) < -0.5


@pytest.mark.parametrize("Jname", list(INERTIAS))
def test_quaternion_pd_lyapunov(Jname):
    """W = 2 KQ (1 - eta) + Omega.J Omega/2: dW/dt = -KOmega |Omega|^2 for 'wen' only."""
    J = INERTIAS[Jname]
    r = np.random.default_rng(64)
    wen = QuaternionPD(sign="wen").check()
    prin = QuaternionPD(sign="printed").check()
    worst_printed = 0.0
    for _ in range(200):
        Q, W = random_quaternion(r), r.normal(size=3) * 10.0 ** r.uniform(-2, 1)
        for st in (wen, prin):
            Qdot, Wdot = quat_closed_loop(st, J)(Q, W)
            Wd = -2 * st.KQ * Qdot[0] + W @ J @ Wdot
            if st is wen:
                assert Wd == pytest.approx(-st.KOmega * W @ W, abs=1e-9 * (1 + st.KQ + W @ W))
            else:
                worst_printed = max(worst_printed, Wd + st.KOmega * W @ W)
    assert worst_printed > 1.0    # the printed sign breaks the identity


def test_torques_at_equilibrium_are_zero():
    np.testing.assert_array_equal(QuaternionPD().check().torque(g.QUATERNION_IDENTITY, np.zeros(3)),
                                  np.zeros(3))
    Q = np.array([0.5, 0.5, -0.5, 0.5])
    W = np.array([0.1, -0.2, 0.3])
    st = QuaternionPD(KQ=3.0, KOmega=2.0).check()
    np.testing.assert_allclose(st.torque(Q, W), -3.0 * Q[1:] - 2.0 * W)


# --------------------------------------------------------------------------
# (c) parameter checks
# --------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, pattern", [
    (dict(KR=0.0), r"KR=0"), (dict(KR=-1.0), r"KR=-1"), (dict(KOmega=0.0), r"KOmega=0"),
    (dict(a=[1.0, 1.0, 2.0]), r"distinct.*a="), (dict(a=[1.0, -1.0, 2.0]), r"positive.*a="),
    (dict(a=[1.0, 2.0]), r"a="), (dict(form="trace"), r"form.*'trace'"),
])
def test_modified_trace_check_rejects(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        ModifiedTrace(**kwargs).check()


@pytest.mark.parametrize("kwargs, pattern", [
    (dict(KQ=0.0), r"KQ=0"), (dict(KQ=-2.0), r"KQ=-2"), (dict(KOmega=-1.0), r"KOmega=-1"),
    (dict(sign="plus"), r"sign.*'plus'"),
])
def test_quaternion_pd_check_rejects(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        QuaternionPD(**kwargs).check()


def test_defaults_pass_check():
    assert ModifiedTrace().check().form == "gradient"
    assert QuaternionPD().check().sign == "wen"


# --------------------------------------------------------------------------
# (d) convergence of the error system (4.7), RK4 with a fixed step
# --------------------------------------------------------------------------
def rk4(f, x, dt, steps, stop=None):
    """Classical RK4 with a fixed step; returns (x, t) at the end or when stop(x)."""
    for k in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if stop is not None and k % 50 == 49 and stop(x):
            break
    return x, (k + 1) * dt


def _cross(a, b):
    # np.cross costs tens of microseconds on 3-vectors; this loop calls it 40000 times.
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def rotation_rhs(st, J):
    Jinv = np.linalg.inv(J)

    def f(x):
        R, W = x[:9].reshape(3, 3), x[9:]
        tau = st.torque(R, W)
        out = np.empty(12)
        out[:9] = (R @ g.hat(W)).reshape(9)
        out[9:] = Jinv @ (tau - _cross(W, J @ W))
        return out
    return f


def quaternion_rhs(st, J):
    Jinv = np.linalg.inv(J)

    def f(x):
        Q, W = x[:4], x[4:]
        tau = st.torque(Q, W)
        out = np.empty(7)
        out[0] = -0.5 * (Q[1:] @ W)
        out[1:4] = 0.5 * (Q[0] * W + _cross(Q[1:], W))
        out[4:] = Jinv @ (tau - _cross(W, J @ W))
        return out
    return f


DT, T_END = 1e-3, 10.0


def converged(angle_of):
    """Stop once the angle and the rate are below 1e-3 (checked every 50 steps).

    Each test then also checks that the Lyapunov function is below its value at every
    other equilibrium, so the state cannot leave the basin of (I, 0) afterwards.
    """
    return lambda x: angle_of(x) < 1e-3 and np.linalg.norm(x[-3:]) < 1e-3


@pytest.mark.parametrize("Jname", list(INERTIAS))
def test_modified_trace_converges(Jname):
    J = INERTIAS[Jname]
    st = ModifiedTrace().check()
    r = np.random.default_rng(65)
    f = rotation_rhs(st, J)

    def angle(x):
        return g.rotation_angle(x[:9].reshape(3, 3))

    a = np.asarray(st.a)
    # lowest potential at the other critical points (rotations by pi about e_i)
    V_saddle = st.KR * 2.0 * min(a[0] + a[1], a[0] + a[2], a[1] + a[2])
    for _ in range(3):
        R0 = random_rotation(r, max_angle=3.0)
        W0 = r.normal(size=3)
        x0 = np.concatenate([R0.reshape(9), W0])
        assert angle(x0) > 0.3
        x, t = rk4(f, x0, DT, int(round(T_END / DT)), stop=converged(angle))
        assert t <= T_END
        assert angle(x) < 1e-3, f"angle {angle(x):.3g} after {t:.1f} s from R0 angle {angle(x0):.3g}"
        assert np.linalg.norm(x[9:]) < 1e-3
        R, W = x[:9].reshape(3, 3), x[9:]
        assert st.KR * st.potential(R) + W @ J @ W / 2 < 1e-3 * V_saddle
        assert g.orthogonality_error(R) < 1e-8          # RK4 stayed (nearly) on SO(3)


@pytest.mark.parametrize("Jname", list(INERTIAS))
def test_quaternion_pd_converges(Jname):
    J = INERTIAS[Jname]
    st = QuaternionPD().check()
    r = np.random.default_rng(66)
    f = quaternion_rhs(st, J)

    def angle(x):
        return g.rotation_angle(g.quat_to_rotation(x[:4] / np.linalg.norm(x[:4])))

    for _ in range(3):
        Q0 = random_quaternion(r)
        W0 = r.normal(size=3)
        x0 = np.concatenate([Q0, W0])
        assert angle(x0) > 0.3
        x, t = rk4(f, x0, DT, int(round(T_END / DT)), stop=converged(angle))
        assert t <= T_END
        assert angle(x) < 1e-3, f"angle {angle(x):.3g} after {t:.1f} s from Q0 {Q0}"
        assert np.linalg.norm(x[4:]) < 1e-3
        assert abs(np.linalg.norm(x[:4]) - 1.0) < 1e-8
        assert x[0] > 0          # Wen's law goes to eta = +1 (no unwinding to -I)
        W = x[4:]
        # below the value 4 KQ of W at the other equilibrium (-I, 0)
        assert 2 * st.KQ * (1 - x[0]) + W @ J @ W / 2 < 1e-3 * 4 * st.KQ
