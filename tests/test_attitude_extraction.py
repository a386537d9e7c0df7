"""Attitude extraction of Section 5.2: identities (4.4)/(4.5) and the exact jets.

* (i)  |T| R(T, x) e3 = -T with R(T, x) in SO(3)   (and |T| sigma(Q(T, x)) e3 = -T)
* (ii) R(-m g e3, x) = Rbar, the hover attitude      (and Q(-m g e3) = hover_quaternion)
* the reference angular velocity Omega_d and its derivative, computed by the
  extraction from exact jets, agree with finite differences in time of the
  extracted attitude along smooth curves T(t), x(t) whose derivatives are known
  analytically;
* the nested-saturation law keeps the quaternion extraction away from its
  singularity t3 = T3/|T| = 1.
"""

import numpy as np
import pytest

from se3drake import ConstantHeading, LookAtPoint, NestedSaturation, QuaternionExtraction, RotationExtraction
from se3drake.core import geometry as g

E1, E2, E3 = np.eye(3)
MASS, GRAV = 2.0, 9.81


def unit(v):
    return v / np.linalg.norm(v)


def is_so3(R, tol=1e-10):
    return np.linalg.norm(R.T @ R - np.eye(3)) < tol and abs(np.linalg.det(R) - 1.0) < tol


def rotation_extraction(heading):
    return RotationExtraction(heading).check()


def quaternion_extraction(theta):
    return QuaternionExtraction(theta=theta).check()


# --------------------------------------------------------------------------
# Independent re-implementations (Section 5.2) used as oracles
# --------------------------------------------------------------------------
def R_oracle(T, h):
    b3 = -unit(T)
    b1 = unit(h - (h @ b3) * b3)
    return np.column_stack([b1, np.cross(b3, b1), b3])


def Q_oracle(T, theta):
    t = unit(T)
    q3 = np.sqrt((1.0 - t[2]) / 2.0)
    P = np.array([0.0, -t[0] / (2 * q3), -t[1] / (2 * q3), q3])
    return g.quat_multiply(P, np.array([np.cos(theta / 2), 0.0, 0.0, np.sin(theta / 2)]))


def random_thrusts(r, n):
    """Mostly T3 < 0 (the controller's range), plus general directions away from +e3."""
    out = []
    for k in range(n):
        if k % 3 == 2:
            while True:
                d = unit(r.normal(size=3))
                if d[2] < 0.9:
                    break
        else:
            d = unit(r.normal(size=3) * [1.0, 1.0, 0.5] - [0.0, 0.0, 1.0])
            d = d if d[2] < 0 else d * [1.0, 1.0, -1.0]
        out.append(r.uniform(0.5, 60.0) * d)
    return out


# --------------------------------------------------------------------------
# (i) and (ii)
# --------------------------------------------------------------------------
@pytest.mark.parametrize("heading", [ConstantHeading([1.0, 0.0, 0.0]),
                                     ConstantHeading([0.3, -2.0, 0.7]),
                                     LookAtPoint([10.0, -3.0, 1.0])])
def test_rotation_extraction_identity_i(heading):
    ex = rotation_extraction(heading)
    r = np.random.default_rng(30)
    for T in random_thrusts(r, 60):
        x = r.normal(size=3) * 3.0
        h = np.asarray(heading.heading_jet((x, 0 * x, 0 * x))[0], dtype=float)
        if np.linalg.norm(np.cross(h, unit(T))) < 0.1 * np.linalg.norm(h):
            continue  # too close to the heading singularity for this sample
        assert ex.singularity(T, x) is None
        R = ex.rotation(T, x)
        assert is_so3(R)
        np.testing.assert_allclose(np.linalg.norm(T) * R @ E3, -T, atol=1e-12 * np.linalg.norm(T))
        np.testing.assert_allclose(R, R_oracle(T, h), atol=1e-12)
        # b1d lies in the plane spanned by h and T (it is the projection of h).
        assert abs(np.linalg.det(np.column_stack([R[:, 0], h, T]))) < 1e-9 * np.linalg.norm(h) * np.linalg.norm(T)
        assert R[:, 0] @ h > 0
        u1 = ex.reference((T, 0 * T, 0 * T), (x, 0 * x, 0 * x))[0]
        assert u1 == pytest.approx(np.linalg.norm(T), rel=1e-14)


def test_rotation_extraction_identity_ii_hover():
    r = np.random.default_rng(31)
    Tbar = -MASS * GRAV * E3
    for _ in range(20):
        h = r.normal(size=3)
        ex = rotation_extraction(ConstantHeading(list(h)))
        x = r.normal(size=3)
        Rbar = ex.hover_attitude(x)
        assert is_so3(Rbar)
        np.testing.assert_allclose(ex.rotation(Tbar, x), Rbar, atol=1e-14)
        np.testing.assert_allclose(Rbar[:, 0], unit(np.array([h[0], h[1], 0.0])), atol=1e-14)
        np.testing.assert_allclose(Rbar[:, 2], E3, atol=0)
        # Rbar is a pure yaw Rz(psi) with psi = atan2(h2, h1).
        np.testing.assert_allclose(Rbar, g.so3_exp(np.arctan2(h[1], h[0]) * E3), atol=1e-14)
    ex = rotation_extraction(ConstantHeading([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(ex.hover_attitude(np.zeros(3)), np.column_stack([E2, -E1, E3]),
                               atol=1e-15)
    np.testing.assert_allclose(ex.rotation(Tbar, np.zeros(3)), np.column_stack([E2, -E1, E3]),
                               atol=1e-15)


def test_look_at_point_heading():
    """With vertical thrust b1d points at the horizontal projection of p - x."""
    r = np.random.default_rng(32)
    for _ in range(30):
        p = r.normal(size=3) * 10
        x = r.normal(size=3) * 3
        ex = rotation_extraction(LookAtPoint(list(p)))
        d = (p - x) * [1.0, 1.0, 0.0]
        for T in (-MASS * GRAV * E3, -r.uniform(1, 40) * E3):
            R = ex.rotation(T, x)
            np.testing.assert_allclose(R[:, 0], unit(d), atol=1e-12)
        np.testing.assert_allclose(ex.hover_attitude(x), ex.rotation(-MASS * GRAV * E3, x),
                                   atol=1e-14)
        # The body x axis "sees" p: p - x lies in the body x-z plane, in front.
        pb = ex.rotation(-MASS * GRAV * E3, x).T @ (p - x)
        assert abs(pb[1]) < 1e-10 and pb[0] > 0
    with pytest.raises(ValueError, match="straight above or below"):
        rotation_extraction(LookAtPoint([1.0, 2.0, 5.0])).hover_attitude([1.0, 2.0, 0.0])


def test_quaternion_extraction_identity_i():
    r = np.random.default_rng(33)
    for T in random_thrusts(r, 90):
        theta = r.uniform(-np.pi, np.pi)
        ex = quaternion_extraction(theta)
        x = r.normal(size=3)
        assert ex.singularity(T, x) is None
        Q = ex.quaternion(T, x)
        assert np.linalg.norm(Q) == pytest.approx(1.0, abs=1e-13)
        np.testing.assert_allclose(np.linalg.norm(T) * g.quat_to_rotation(Q) @ E3, -T,
                                   atol=1e-12 * np.linalg.norm(T))
        np.testing.assert_allclose(Q, Q_oracle(T, theta), atol=1e-13)
        u1 = ex.reference((T, 0 * T, 0 * T), (x, 0 * x, 0 * x))[0]
        assert u1 == pytest.approx(np.linalg.norm(T), rel=1e-14)


@pytest.mark.parametrize("thetabar", [0.0, 0.7, -2.0, np.pi / 2, 3.0])
def test_quaternion_extraction_hover_sign(thetabar):
    """Q(-m g e3) = hover_quaternion() = -(cos(tb/2), 0, 0, sin(tb/2)) for theta = tb + pi."""
    ex = quaternion_extraction(thetabar + np.pi)
    Qh = ex.hover_quaternion()
    expected = -np.array([np.cos(thetabar / 2), 0.0, 0.0, np.sin(thetabar / 2)])
    np.testing.assert_allclose(Qh, expected, atol=1e-15)
    np.testing.assert_allclose(ex.quaternion(-MASS * GRAV * E3, np.ones(3)), Qh, atol=1e-15)
    # whatever the thrust magnitude, as long as it points up
    np.testing.assert_allclose(ex.quaternion(-0.3 * E3, np.zeros(3)), Qh, atol=1e-15)
    # the hover rotation is the yaw thetabar, with b3 = e3
    np.testing.assert_allclose(ex.hover_attitude(), g.so3_exp(thetabar * E3), atol=1e-14)
    # and it is minus (not plus) the quaternion of yaw thetabar
    assert np.abs(Qh - g.quat_from_axis_angle(E3, thetabar)).max() > 0.5


def test_singularity_messages():
    x = np.zeros(3)
    rx = rotation_extraction(ConstantHeading([1.0, 0.0, 0.0]))
    assert "|T|" in rx.singularity(np.zeros(3), x)
    assert "parallel" in rx.singularity(np.array([5.0, 0.0, 0.0]), x)
    assert "parallel" in rx.singularity(np.array([-5.0, 0.0, 0.0]), x)
    assert rx.singularity(np.array([0.0, 0.0, -5.0]), x) is None
    look = rotation_extraction(LookAtPoint([0.0, 0.0, 10.0]))
    assert "parallel" in look.singularity(-MASS * GRAV * E3, x)
    assert look.singularity(np.array([3.0, 0.0, -5.0]), x) is None
    qx = quaternion_extraction(0.3)
    assert "|T|" in qx.singularity(np.zeros(3), x)
    assert "t3 = 1" in qx.singularity(np.array([0.0, 0.0, 5.0]), x)
    assert "t3 = 1" in qx.singularity(np.array([1e-6, 0.0, 5.0]), x)
    assert qx.singularity(np.array([0.0, 0.0, -5.0]), x) is None
    assert qx.singularity(np.array([1.0, 0.0, 5.0]), x) is None   # t3 < 1: still defined
    assert "|T|" in qx.singularity(np.array([np.nan, 0.0, 1.0]), x)


# --------------------------------------------------------------------------
# Exact jets against finite differences in time
# --------------------------------------------------------------------------
class SineCurve:
    """c + b t + sum_k a_k sin(w_k t + p_k) componentwise, with exact derivatives."""

    def __init__(self, r, c, b, amp, nterms=2):
        self.c = np.asarray(c, dtype=float)
        self.b = np.asarray(b, dtype=float)
        self.a = amp * r.uniform(-1, 1, size=(nterms, 3))
        self.w = r.uniform(0.5, 2.0, size=(nterms, 3))
        self.p = r.uniform(-np.pi, np.pi, size=(nterms, 3))

    def __call__(self, t):
        return self.c + self.b * t + np.sum(self.a * np.sin(self.w * t + self.p), axis=0)

    def jet(self, t):
        s, c = np.sin(self.w * t + self.p), np.cos(self.w * t + self.p)
        return (self(t), self.b + np.sum(self.a * self.w * c, axis=0),
                -np.sum(self.a * self.w ** 2 * s, axis=0))


def d5(f, t, h):
    """5-point central derivative of an array-valued f at t."""
    return (f(t - 2 * h) - 8 * f(t - h) + 8 * f(t + h) - f(t + 2 * h)) / (12 * h)


def fd_omega(Rfun, h=1e-3):
    """Omega(t) = vee(R^T dR/dt) by finite differences of the attitude R(t)."""
    return lambda t: g.vee(Rfun(t).T @ d5(Rfun, t, h))


def check_curve_jets(ex, Tc, xc, attitude_of_ref, times, tol_w=1e-10, tol_wd=1e-8):
    def Rfun(t):
        return attitude_of_ref(ex.reference((Tc(t), 0 * Tc(t), 0 * Tc(t)),
                                            (xc(t), 0 * xc(t), 0 * xc(t)))[1])

    Wfd = fd_omega(Rfun)
    for t in times:
        u1, A, W, W1 = ex.reference(Tc.jet(t), xc.jet(t))
        assert u1 == pytest.approx(np.linalg.norm(Tc(t)), rel=1e-13)
        np.testing.assert_allclose(attitude_of_ref(A), Rfun(t), atol=1e-13)
        W_fd = Wfd(t)
        scale = 1.0 + np.linalg.norm(W_fd)
        np.testing.assert_allclose(W, W_fd, atol=tol_w * scale)
        W1_fd = d5(Wfd, t, 1e-3)
        np.testing.assert_allclose(W1, W1_fd, atol=tol_wd * (1.0 + np.linalg.norm(W1_fd)))
    return W, W1


def curves(r, general):
    if general:
        c = 20.0 * unit(r.normal(size=3) * [1, 1, 0.3] + [0, 0, 0.4])
    else:
        c = -MASS * GRAV * E3
    Tc = SineCurve(r, c, r.normal(size=3) * 0.3, amp=4.0)
    xc = SineCurve(r, r.normal(size=3), r.normal(size=3), amp=2.0)
    return Tc, xc


@pytest.mark.parametrize("seed, general", [(40, False), (41, False), (42, True)])
def test_rotation_jets_constant_heading(seed, general):
    r = np.random.default_rng(seed)
    ex = rotation_extraction(ConstantHeading(list(r.normal(size=3))))
    Tc, xc = curves(r, general)
    times = np.linspace(0.0, 4.0, 5)
    for t in times:   # stay away from singularities along the curve
        h = ex.heading._h
        assert np.linalg.norm(np.cross(h, unit(Tc(t)))) > 0.2
    W, W1 = check_curve_jets(ex, Tc, xc, lambda A: A, times)
    assert np.linalg.norm(W) > 1e-2 and np.linalg.norm(W1) > 1e-2   # nontrivial motion


@pytest.mark.parametrize("seed, general", [(43, False), (44, True)])
def test_rotation_jets_look_at_point(seed, general):
    r = np.random.default_rng(seed)
    p = np.array([15.0, -8.0, 2.0])
    ex = rotation_extraction(LookAtPoint(list(p)))
    Tc, xc = curves(r, general)
    times = np.linspace(0.0, 3.0, 4)
    for t in times:
        assert np.linalg.norm(np.cross(unit(p - xc(t)), unit(Tc(t)))) > 0.2
    W, W1 = check_curve_jets(ex, Tc, xc, lambda A: A, times)
    assert np.linalg.norm(W) > 1e-2 and np.linalg.norm(W1) > 1e-2
    # The heading depends on x: freezing x changes Omega_d (the x jet is used).
    t = times[-1]
    x0 = xc.jet(t)[0]
    Wfrozen = ex.reference(Tc.jet(t), (x0, 0 * x0, 0 * x0))[2]
    assert np.linalg.norm(Wfrozen - W) > 1e-3


@pytest.mark.parametrize("seed, general", [(45, False), (46, False), (47, True)])
def test_quaternion_jets(seed, general):
    r = np.random.default_rng(seed)
    theta = r.uniform(-np.pi, np.pi)
    ex = quaternion_extraction(theta)
    Tc, xc = curves(r, general)
    times = np.linspace(0.0, 4.0, 5)
    for t in times:
        assert unit(Tc(t))[2] < 0.8

    def Qfun(t):
        T = Tc(t)
        return ex.quaternion(T, 0 * T)

    # Omega_d = 2 nu(Q^-1 dQ/dt) with dQ/dt by finite differences of Q(t).
    for t in times:
        _, Q, W, W1 = ex.reference(Tc.jet(t), xc.jet(t))
        Qd = d5(Qfun, t, 1e-3)
        np.testing.assert_allclose(W, 2 * g.quat_vector(g.quat_multiply(g.quat_conjugate(Q), Qd)),
                                   atol=1e-8 * (1 + np.linalg.norm(W)))
        # Q_d^-1 dQ_d/dt is a pure quaternion (unit norm is preserved).
        assert abs(g.quat_multiply(g.quat_conjugate(Q), Qd)[0]) < 1e-8
    # and R_d = sigma(Q_d) gives the same Omega_d, and its derivative, by FD of R_d.
    W, W1 = check_curve_jets(ex, Tc, xc, g.quat_to_rotation, times)
    assert np.linalg.norm(W) > 1e-2 and np.linalg.norm(W1) > 1e-2


def test_quaternion_and_rotation_jets_share_b3_motion():
    """Both extractions put b3 along -T, so Omega_d agree on the components normal to b3."""
    r = np.random.default_rng(48)
    Tc, xc = curves(r, False)
    rx = rotation_extraction(ConstantHeading([1.0, 0.0, 0.0]))
    qx = quaternion_extraction(0.4)
    for t in np.linspace(0, 3, 4):
        _, R, Wr, _ = rx.reference(Tc.jet(t), xc.jet(t))
        _, Q, Wq, _ = qx.reference(Tc.jet(t), xc.jet(t))
        Rq = g.quat_to_rotation(Q)
        np.testing.assert_allclose(R[:, 2], Rq[:, 2], atol=1e-13)
        # db3/dt = R (Omega x e3) in the inertial frame, for each representation
        np.testing.assert_allclose(R @ np.cross(Wr, E3), Rq @ np.cross(Wq, E3), atol=1e-12)


# --------------------------------------------------------------------------
# Nested saturation keeps away from the quaternion singularity
# --------------------------------------------------------------------------
def test_nested_saturation_never_reaches_quaternion_singularity():
    law = NestedSaturation().check(GRAV)
    M2 = np.asarray(law.M2, float)
    sup_T = MASS * np.sqrt(M2[0] ** 2 + M2[1] ** 2 + (GRAV + M2[2]) ** 2)
    bound = -MASS * (GRAV - M2[2]) / sup_T          # t3 <= bound < 0
    assert bound < -0.25
    r = np.random.default_rng(49)
    qx = quaternion_extraction(np.pi)
    zero_acc = lambda T: np.zeros(3)          # noqa: E731
    zero_jerk = lambda T, T1: np.zeros(3)     # noqa: E731
    t3max = -np.inf
    for k in range(3000):
        scale = 10.0 ** r.uniform(-3, 8)
        e, v = scale * r.normal(size=3), 10.0 ** r.uniform(-3, 6) * r.normal(size=3)
        if k % 10 == 0:     # a signed corner: saturate every axis
            e = 1e9 * np.sign(r.normal(size=3))
            v = 1e9 * np.sign(r.normal(size=3))
        T = law.thrust_jet(e, v, MASS, GRAV, zero_acc, zero_jerk)[0]
        assert np.all(np.isfinite(T))
        assert T[2] <= -MASS * (GRAV - M2[2]) * (1 - 1e-14)
        assert np.linalg.norm(T) <= sup_T * (1 + 1e-14)
        t3 = T[2] / np.linalg.norm(T)
        assert t3 <= bound + 1e-12
        t3max = max(t3max, t3)
        assert qx.singularity(T, e) is None
        Q = qx.quaternion(T, e)
        assert np.linalg.norm(Q) == pytest.approx(1.0, abs=1e-12)
    # The exact supremum of t3 = T3/|T|: smallest |T3| = m (g - M23) with the largest
    # horizontal part m (M21, M22); it is attained (in floats) at saturated corners.
    low = GRAV - M2[2]
    tight = -low / np.sqrt(M2[0] ** 2 + M2[1] ** 2 + low ** 2)
    assert tight < bound < 0         # the tight bound implies the one of the brief
    assert t3max <= tight + 1e-12
    assert t3max == pytest.approx(tight, abs=1e-9)
