"""Property tests of se3drake.core.geometry: so(3), SO(3), unit quaternions, ZYX Euler angles.

Every test draws its samples from a seeded ``numpy.random.default_rng`` so a
failure is reproducible.  The conventions checked are the ones written in the
module docstring: body-frame Omega with dR/dt = R S(Omega), scalar-first
quaternions with sigma(Q) of (2.4), and R(Phi) = Rz(psi) Ry(theta) Rx(phi).
"""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff

from se3drake.core import geometry as g

N = 50  # samples per property


def rng(seed):
    return np.random.default_rng(seed)


def random_unit(r, n=3):
    v = r.normal(size=n)
    return v / np.linalg.norm(v)


def random_rotation(r):
    """Rotation with a uniformly random axis and an angle in [0, pi)."""
    return g.so3_exp(random_unit(r) * r.uniform(0.0, np.pi))


def random_quaternion(r):
    return random_unit(r, 4)


def is_so3(R, tol=1e-10):
    R = np.asarray(R, dtype=float)
    return (R.shape == (3, 3) and np.linalg.norm(R.T @ R - np.eye(3)) < tol
            and abs(np.linalg.det(R) - 1.0) < tol)


def Rx(a):
    return g.so3_exp(np.array([a, 0.0, 0.0]))


def Ry(a):
    return g.so3_exp(np.array([0.0, a, 0.0]))


def Rz(a):
    return g.so3_exp(np.array([0.0, 0.0, a]))


# --------------------------------------------------------------------------
# so(3)
# --------------------------------------------------------------------------
def test_hat_vee_round_trip_and_cross_product():
    r = rng(1)
    for _ in range(N):
        w, d = r.normal(size=3), r.normal(size=3)
        S = g.hat(w)
        np.testing.assert_allclose(S, -S.T, atol=0)
        np.testing.assert_allclose(g.vee(S), w, atol=0)
        np.testing.assert_allclose(S @ d, np.cross(w, d), atol=1e-14)
        # vee reads the skew part only for skew matrices: vee(hat(vee(A))) == vee(A).
        A = r.normal(size=(3, 3))
        A = A - A.T
        np.testing.assert_allclose(g.hat(g.vee(A)), A, atol=0)


def test_hat_is_equivariant_under_rotation():
    """S(R w) = R S(w) R^T for R in SO(3)."""
    r = rng(2)
    for _ in range(N):
        R, w = random_rotation(r), r.normal(size=3)
        np.testing.assert_allclose(g.hat(R @ w), R @ g.hat(w) @ R.T, atol=1e-13)


# --------------------------------------------------------------------------
# exp / log
# --------------------------------------------------------------------------
def test_so3_exp_is_rotation_about_axis():
    r = rng(3)
    for _ in range(N):
        a, th = random_unit(r), r.uniform(-4.0, 4.0)
        R = g.so3_exp(th * a)
        assert is_so3(R)
        np.testing.assert_allclose(R @ a, a, atol=1e-13)          # the axis is fixed
        assert g.rotation_angle(R) == pytest.approx(np.arccos(np.cos(th)), abs=1e-7)
    assert np.array_equal(g.so3_exp(np.zeros(3)), np.eye(3))


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-9, 1e-7, 1e-5, 1e-3, 0.1, 1.0, 2.0, 3.0])
def test_so3_log_inverts_exp_generic_and_near_zero(angle):
    r = rng(4)
    for _ in range(20):
        w = angle * random_unit(r)
        R = g.so3_exp(w)
        lw = g.so3_log(R)
        np.testing.assert_allclose(lw, w, atol=1e-12 + 1e-12 * angle)
        np.testing.assert_allclose(g.so3_exp(lw), R, atol=1e-12)


@pytest.mark.parametrize("gap", [0.0, 1e-9, 1e-7, 1e-3, 1e-2])
def test_so3_log_near_pi(gap):
    """Near pi the log is w or (at exactly pi) -w; exp(log R) must give back R."""
    r = rng(5)
    for _ in range(20):
        w = (np.pi - gap) * random_unit(r)
        R = g.so3_exp(w)
        lw = g.so3_log(R)
        assert np.linalg.norm(lw) == pytest.approx(np.pi - gap, abs=1e-7)
        assert min(np.abs(lw - w).max(), np.abs(lw + w).max()) < 1e-6
        np.testing.assert_allclose(g.so3_exp(lw), R, atol=1e-8)


@pytest.mark.parametrize("gap", [1e-5, 1e-6])
def test_so3_log_accurate_just_below_pi(gap):
    r = rng(6)
    for _ in range(50):
        w = (np.pi - gap) * random_unit(r)
        R = g.so3_exp(w)
        np.testing.assert_allclose(g.so3_exp(g.so3_log(R)), R, atol=1e-8)


def test_rotation_angle_matches_log_norm():
    r = rng(7)
    for _ in range(N):
        R = random_rotation(r)
        assert g.rotation_angle(R) == pytest.approx(np.linalg.norm(g.so3_log(R)), abs=1e-9)


# --------------------------------------------------------------------------
# projection and checks
# --------------------------------------------------------------------------
def test_project_to_so3_returns_rotation_idempotent_and_fixes_rotations():
    r = rng(8)
    for _ in range(N):
        M = r.normal(size=(3, 3))
        P = g.project_to_so3(M)
        assert is_so3(P)
        np.testing.assert_allclose(g.project_to_so3(P), P, atol=1e-13)
        R = random_rotation(r)
        np.testing.assert_allclose(g.project_to_so3(R), R, atol=1e-13)
        # A perturbed rotation is projected back close to it.
        E = 1e-6 * r.normal(size=(3, 3))
        assert np.abs(g.project_to_so3(R + E) - R).max() < 1e-5
    # Nearest rotation in Frobenius norm: no random rotation is closer than P to M.
    M = r.normal(size=(3, 3))
    P = g.project_to_so3(M)
    dP = np.linalg.norm(M - P)
    for _ in range(200):
        assert np.linalg.norm(M - random_rotation(r)) >= dP - 1e-12


def test_check_rotation_accepts_rotations():
    r = rng(9)
    R = random_rotation(r)
    out = g.check_rotation(R.reshape(9))
    assert out.shape == (3, 3)
    np.testing.assert_array_equal(out, R)


@pytest.mark.parametrize("bad, pattern", [
    (np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), r"not a rotation matrix: \|\|R\^T R - I\|\|"),
    (np.diag([1.0, 1.0, -1.0]), r"det R = -1.*reflection"),
    (np.eye(2), r"must have 9 entries"),
    (np.eye(4), r"must have 9 entries"),
    (np.array([[np.nan, 0, 0], [0, 1, 0], [0, 0, 1]]), r"non-finite"),
    ("not a matrix", r"not a numeric 3x3 matrix"),
])
def test_check_rotation_rejects_with_helpful_message(bad, pattern):
    with pytest.raises(ValueError, match=pattern):
        g.check_rotation(bad)
    with pytest.raises(ValueError, match=r"^Rd "):
        g.check_rotation(bad, name="Rd")


# --------------------------------------------------------------------------
# quaternions
# --------------------------------------------------------------------------
def test_sigma_is_a_homomorphism_double_cover_into_so3():
    r = rng(10)
    for _ in range(N):
        Q1, Q2 = random_quaternion(r), random_quaternion(r)
        S1, S2 = g.quat_to_rotation(Q1), g.quat_to_rotation(Q2)
        assert is_so3(S1)
        np.testing.assert_allclose(g.quat_to_rotation(g.quat_multiply(Q1, Q2)), S1 @ S2,
                                   atol=1e-13)
        np.testing.assert_allclose(g.quat_to_rotation(-Q1), S1, atol=0)
        np.testing.assert_allclose(g.quat_multiply(Q1, g.quat_conjugate(Q1)),
                                   g.QUATERNION_IDENTITY, atol=1e-15)
        np.testing.assert_allclose(g.quat_multiply(g.quat_conjugate(Q1), Q1),
                                   g.QUATERNION_IDENTITY, atol=1e-15)
        # The product of unit quaternions is a unit quaternion.
        assert np.linalg.norm(g.quat_multiply(Q1, Q2)) == pytest.approx(1.0, abs=1e-14)


def test_quaternion_product_is_associative_and_not_commutative():
    r = rng(11)
    Q1, Q2, Q3 = (random_quaternion(r) for _ in range(3))
    m = g.quat_multiply
    np.testing.assert_allclose(m(m(Q1, Q2), Q3), m(Q1, m(Q2, Q3)), atol=1e-15)
    assert np.abs(m(Q1, Q2) - m(Q2, Q1)).max() > 1e-3


def test_sigma_of_axis_angle_matches_exp():
    r = rng(12)
    for _ in range(N):
        a, th = random_unit(r), r.uniform(-np.pi, np.pi)
        np.testing.assert_allclose(g.quat_to_rotation(g.quat_from_axis_angle(a, th)),
                                   g.so3_exp(th * a), atol=1e-13)


def test_rotation_to_quaternion_inverts_sigma_up_to_sign():
    r = rng(13)
    branches = set()
    for _ in range(200):
        Q = random_quaternion(r)
        R = g.quat_to_rotation(Q)
        P = g.rotation_to_quaternion(R)
        assert P[0] >= 0
        assert min(np.abs(P - Q).max(), np.abs(P + Q).max()) < 1e-12
        branches.add(int(np.argmax([np.trace(R), R[0, 0], R[1, 1], R[2, 2]])))
    assert branches == {0, 1, 2, 3}           # every branch of the conversion was exercised
    # Rotations by pi (eta = 0) and the identity.
    for axis in np.eye(3):
        Q = np.concatenate(([0.0], axis))
        P = g.rotation_to_quaternion(g.quat_to_rotation(Q))
        assert min(np.abs(P - Q).max(), np.abs(P + Q).max()) < 1e-14
    np.testing.assert_allclose(g.rotation_to_quaternion(np.eye(3)), g.QUATERNION_IDENTITY)


def test_identity_2_5_rotating_a_vector():
    """sigma(Q) w == nu(Q * (0, w) * Q^-1)."""
    r = rng(14)
    for _ in range(N):
        Q, w = random_quaternion(r), r.normal(size=3)
        Qw = g.quat_multiply(g.quat_multiply(Q, np.concatenate(([0.0], w))), g.quat_conjugate(Q))
        assert abs(Qw[0]) < 1e-14
        np.testing.assert_allclose(g.quat_to_rotation(Q) @ w, g.quat_vector(Qw), atol=1e-14)


def test_check_unit_quaternion():
    g.check_unit_quaternion([1.0, 0, 0, 0])
    with pytest.raises(ValueError, match="not a unit quaternion"):
        g.check_unit_quaternion([1.0, 0.1, 0, 0])
    with pytest.raises(ValueError, match="4 finite numbers"):
        g.check_unit_quaternion([1.0, 0, 0])
    with pytest.raises(ValueError, match="4 finite numbers"):
        g.check_unit_quaternion([np.nan, 0, 0, 0])


def test_quaternion_kinematics_2_7():
    """dQ/dt = Q * (0, Omega)/2  implies  d sigma(Q)/dt = sigma(Q) S(Omega).

    sigma is quadratic on R^4, so the central difference along Q + s dQ/dt is exact
    up to rounding.  Also checked along the exact solution for constant Omega,
    Q(t) = Q0 * (cos(|W|t/2), sin(|W|t/2) W/|W|), with a 5-point stencil.
    """
    r = rng(15)
    for _ in range(N):
        Q, W = random_quaternion(r), r.normal(size=3)
        Qdot = 0.5 * g.quat_multiply(Q, np.concatenate(([0.0], W)))
        assert Q @ Qdot == pytest.approx(0.0, abs=1e-15)     # tangent to the unit sphere
        h = 1e-3
        dS = (g.quat_to_rotation(Q + h * Qdot) - g.quat_to_rotation(Q - h * Qdot)) / (2 * h)
        np.testing.assert_allclose(dS, g.quat_to_rotation(Q) @ g.hat(W), atol=1e-11)

        wn = np.linalg.norm(W)

        def Qt(t):
            return g.quat_multiply(Q, np.concatenate(([np.cos(wn * t / 2)],
                                                      np.sin(wn * t / 2) * W / wn)))

        np.testing.assert_allclose((Qt(h) - Qt(-h)) / (2 * h), Qdot, atol=1e-6)
        S = [g.quat_to_rotation(Qt(k * h)) for k in (-2, -1, 1, 2)]
        dS = (S[0] - 8 * S[1] + 8 * S[2] - S[3]) / (12 * h)
        np.testing.assert_allclose(dS, g.quat_to_rotation(Q) @ g.hat(W), atol=1e-9)


# --------------------------------------------------------------------------
# Euler angles
# --------------------------------------------------------------------------
def random_euler(r, margin=0.05):
    return np.array([r.uniform(-np.pi, np.pi), r.uniform(-np.pi / 2 + margin, np.pi / 2 - margin),
                     r.uniform(-np.pi, np.pi)])


def test_euler_is_zyx_product_and_round_trips():
    r = rng(16)
    for _ in range(N):
        Phi = random_euler(r)
        R = g.euler_to_rotation(Phi)
        assert is_so3(R)
        np.testing.assert_allclose(R, Rz(Phi[2]) @ Ry(Phi[1]) @ Rx(Phi[0]), atol=1e-14)
        np.testing.assert_allclose(g.rotation_to_euler(R), Phi, atol=1e-12)
        # rotation_to_euler of any rotation gives angles that rebuild it.
        R2 = random_rotation(r)
        P2 = g.rotation_to_euler(R2)
        assert -np.pi / 2 <= P2[1] <= np.pi / 2
        np.testing.assert_allclose(g.euler_to_rotation(P2), R2, atol=1e-8)


def test_euler_rate_matrix_inverse():
    r = rng(17)
    for _ in range(N):
        Phi = random_euler(r)
        Y, Yi = g.euler_rate_matrix(Phi), g.euler_rate_matrix_inverse(Phi)
        np.testing.assert_allclose(Y @ Yi, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(Yi @ Y, np.eye(3), atol=1e-12)
        assert np.linalg.det(Y) == pytest.approx(np.cos(Phi[1]), abs=1e-13)


def test_euler_kinematics_body_rate():
    """Omega = Y(Phi) dPhi/dt satisfies R^T dR/dt = S(Omega) (central FD of R(Phi(t)))."""
    r = rng(18)
    h = 1e-5
    for _ in range(N):
        Phi, Phid = random_euler(r, margin=0.2), r.normal(size=3)
        dR = (g.euler_to_rotation(Phi + h * Phid) - g.euler_to_rotation(Phi - h * Phid)) / (2 * h)
        R = g.euler_to_rotation(Phi)
        W = g.euler_rate_matrix(Phi) @ Phid
        np.testing.assert_allclose(R.T @ dR, g.hat(W), atol=1e-8)
        # and the inverse map recovers the Euler rates from Omega (2.8)
        np.testing.assert_allclose(g.euler_rate_matrix_inverse(Phi) @ W, Phid, atol=1e-12)


def test_flatten_is_row_major():
    R = np.arange(9.0).reshape(3, 3)
    np.testing.assert_array_equal(g.flatten_rotation(R), np.arange(9.0))
    np.testing.assert_array_equal(g.unflatten_rotation(np.arange(9.0)), R)
    assert g.flatten_rotation(R)[1] == R[0, 1]


# --------------------------------------------------------------------------
# scalar-generic: AutoDiffXd
# --------------------------------------------------------------------------
def ad(x):
    return InitializeAutoDiff(np.asarray(x, dtype=float)).reshape(-1)


def val(a):
    return ExtractValue(np.asarray(a).reshape(-1)).reshape(np.shape(a))


def grad(a):
    return ExtractGradient(np.asarray(a).reshape(-1))


def fd_jacobian(f, x, h=1e-6):
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((np.asarray(f(x + e)).reshape(-1) - np.asarray(f(x - e)).reshape(-1)) / (2 * h))
    return np.column_stack(cols)


def test_generic_functions_on_autodiff_equal_float_values():
    r = rng(19)
    Q = random_quaternion(r)
    Q2 = random_quaternion(r)
    w = r.normal(size=3)
    Phi = random_euler(r)
    cases = [
        (g.hat, w), (g.so3_exp, w), (g.quat_to_rotation, Q), (g.quat_conjugate, Q),
        (g.quat_vector, Q), (lambda q: g.quat_multiply(q, Q2), Q),
        (lambda q: g.quat_multiply(Q2, q), Q), (g.euler_to_rotation, Phi),
        (g.euler_rate_matrix, Phi), (g.euler_rate_matrix_inverse, Phi),
        (lambda v: g.vee(g.hat(v)), w), (g.flatten_rotation, w[0] * np.ones(9)),
    ]
    for f, x in cases:
        out = np.asarray(f(ad(x)))
        assert out.dtype == object
        assert all(isinstance(o, AutoDiffXd) for o in out.reshape(-1))
        np.testing.assert_allclose(val(out), np.asarray(f(x), dtype=float), atol=1e-14)


def test_autodiff_gradients_match_finite_differences():
    r = rng(20)
    for _ in range(5):
        Q = r.normal(size=4)       # sigma is a polynomial on all of R^4
        J = grad(g.quat_to_rotation(ad(Q)))
        np.testing.assert_allclose(J, fd_jacobian(g.quat_to_rotation, Q), atol=1e-8)
        Phi = random_euler(r)
        J = grad(g.euler_to_rotation(ad(Phi)))
        np.testing.assert_allclose(J, fd_jacobian(g.euler_to_rotation, Phi), atol=1e-8)
        w = r.normal(size=3)
        J = grad(g.so3_exp(ad(w)))
        np.testing.assert_allclose(J, fd_jacobian(g.so3_exp, w), atol=1e-8)
    # d sigma/dQ at the identity in the direction (0, q) is 2 S(q).
    J = grad(g.quat_to_rotation(ad(g.QUATERNION_IDENTITY)))
    q = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose((J[:, 1:] @ q).reshape(3, 3), 2 * g.hat(q), atol=1e-15)
