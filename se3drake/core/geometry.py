"""Conventions and the geometry of SO(3), unit quaternions and ZYX Euler angles.

This module is the one place where se3drake's conventions are written down;
every other module imports them from here.

Conventions (thesis, Chapter 2)
-------------------------------
* Inertial frame I: z axis **down**; gravity is ``+g e3`` (eq. 2.9).
* Thrust acts along the negative body z axis: ``T = -u1 R e3`` (eq. 2.9).
* ``R`` maps body coordinates to inertial ones (its columns are the body axes
  in I); angular velocity ``Omega`` is in the **body** frame, ``dR/dt = R S(Omega)``
  (eq. 2.3).
* Quaternions are **scalar first**, ``Q = (eta, q)`` (Section 2.1.2), with the
  product ``Q1 * Q2 = (eta1 eta2 - q1.q2, eta1 q2 + eta2 q1 + q1 x q2)`` and
  ``sigma(Q) = I + 2 eta S(q) + 2 S(q)^2`` (eq. 2.4).
* ZYX Euler angles ``Phi = (phi, theta, psi)`` (roll, pitch, yaw), with
  ``R(Phi) = Rz(psi) Ry(theta) Rx(phi)`` and ``dPhi/dt = Y(Phi)^-1 Omega``
  (eq. 2.8).
* A rotation matrix carried in a vector is flattened **row-major**
  (``R11, R12, R13, R21, ...``), the order of the CSV columns.

Every function that a LeafSystem calls is generic over the scalar type: it
works on float arrays and on object arrays of ``AutoDiffXd`` or
``symbolic.Expression``.  Functions that need branches on values (``so3_log``,
``rotation_to_quaternion``, ``project_to_so3``) are for floats and say so.
"""

from __future__ import annotations

import numpy as np


#: Unit vector of the inertial z axis, which points down (gravity is +g e3).
E3 = np.array([0.0, 0.0, 1.0])


#: Identity quaternion, scalar first.
QUATERNION_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


_I3 = np.eye(3)


#: Default gravitational acceleration (m/s^2), Table 5.1's setting.
STANDARD_GRAVITY = 9.81


# --------------------------------------------------------------------------
# so(3)
# --------------------------------------------------------------------------
def hat(w):
    """The isomorphism S: R^3 -> so(3) of (2.1): ``hat(w) @ d == cross(w, d)``."""
    return np.array([[0.0 * w[0], -w[2], w[1]],
                     [w[2], 0.0 * w[0], -w[0]],
                     [-w[1], w[0], 0.0 * w[0]]])


def vee(S):
    """Inverse of :func:`hat` (reads the skew part; S^-1 in the thesis)."""
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def cross(a, b):
    """The cross product ``a x b = S(a) b`` of two 3-vectors (any scalar type).

    The same products and differences as ``np.cross``, so the same floats, without
    its general-shape machinery (~15 us a call, the main cost of the control loop).
    """
    return np.array([a[1] * b[2] - a[2] * b[1],
                     a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


# --------------------------------------------------------------------------
# Rotation matrices
# --------------------------------------------------------------------------
def orthogonality_error(R):
    """Frobenius norm of ``R^T R - I`` (float): the distance used for manifold drift."""
    R = np.asarray(R, dtype=float).reshape(3, 3)
    return float(np.linalg.norm(R.T @ R - np.eye(3)))


def is_rotation(R, tol=1e-6):
    """True when ``R`` is a 3x3 real matrix with ``R^T R = I`` and ``det R = 1`` (to tol)."""
    try:
        R = np.asarray(R, dtype=float).reshape(3, 3)
    except (ValueError, TypeError):
        return False
    return (np.all(np.isfinite(R)) and orthogonality_error(R) <= tol
            and abs(np.linalg.det(R) - 1.0) <= tol)


def check_rotation(R, name="R", tol=1e-6):
    """Return ``R`` as a float 3x3 array or raise ValueError saying why it is not in SO(3)."""
    try:
        M = np.asarray(R, dtype=float)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{name} is not a numeric 3x3 matrix: {R!r}") from e
    if M.size != 9:
        raise ValueError(f"{name} must have 9 entries (3x3), got shape {M.shape}")
    M = M.reshape(3, 3)
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} has non-finite entries: {M.tolist()}")
    err = orthogonality_error(M)
    if err > tol:
        raise ValueError(
            f"{name} is not a rotation matrix: ||R^T R - I|| = {err:.3g} > {tol:g}")
    det = np.linalg.det(M)
    if abs(det - 1.0) > tol:
        raise ValueError(
            f"{name} is not a rotation matrix: det R = {det:.6g} (a reflection?)")
    return M


def project_to_so3(M):
    """Nearest rotation in the Frobenius norm (polar decomposition via SVD; float only)."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float).reshape(3, 3))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def so3_exp(w):
    """``exp(S(w))``: rotation by ``|w|`` about ``w/|w|`` (Rodrigues).

    Generic over the scalar type away from ``w = 0``; exact at ``w = 0`` for floats.
    """
    w = np.asarray(w)
    if w.dtype != object:
        th = float(np.linalg.norm(w))
        if th < 1e-12:
            return np.eye(3) + hat(w)
    th = np.sqrt(w @ w)
    K = hat(w / th)
    return np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * (K @ K)


def so3_log(R):
    """The rotation vector ``w`` with ``so3_exp(w) = R`` and ``|w| <= pi`` (float only).

    The angle is ``atan2(|vee(R - R^T)|/2, (tr R - 1)/2)``, well conditioned at every
    angle; near pi the axis comes from the symmetric part ``(R + R^T)/2 + (1 - cos) ...``
    with its sign taken from ``vee(R - R^T)``.
    """
    R = np.asarray(R, dtype=float).reshape(3, 3)
    w = vee(R - R.T) / 2.0                      # = sin(th) a
    s = np.linalg.norm(w)
    c = (np.trace(R) - 1.0) / 2.0               # = cos(th)
    th = np.arctan2(s, c)
    if th < 1e-8:
        return w
    if c > -0.5:
        return th / s * w
    # Near pi: (R + R^T)/2 = cos(th) I + (1 - cos(th)) a a^T.
    B = ((R + R.T) / 2.0 - c * np.eye(3)) / (1.0 - c)
    k = int(np.argmax(np.diag(B)))
    a = B[:, k] / np.sqrt(B[k, k])
    a = a / np.linalg.norm(a)
    if a @ w < 0:
        a = -a
    return th * a


def rotation_angle(R):
    """Angle (rad, in [0, pi]) of the rotation R: the geodesic distance from I (float)."""
    R = np.asarray(R, dtype=float).reshape(3, 3)
    s = np.linalg.norm(vee(R - R.T)) / 2.0
    return float(np.arctan2(s, (np.trace(R) - 1.0) / 2.0))


def rotation_about_axis(axis, angle):
    """Rotation by ``angle`` about the unit vector along ``axis`` (any scalar type)."""
    a = np.asarray(axis, dtype=float)
    return so3_exp(a / np.linalg.norm(a) * angle) if angle != 0 else np.eye(3)


# --------------------------------------------------------------------------
# Unit quaternions (scalar first)
# --------------------------------------------------------------------------
def quat_multiply(Q1, Q2):
    """Quaternion product of Section 2.1.2, scalar first."""
    e1, q1 = Q1[0], np.asarray(Q1[1:4])
    e2, q2 = Q2[0], np.asarray(Q2[1:4])
    q = e1 * q2 + e2 * q1 + cross(q1, q2)
    return np.array([e1 * e2 - q1 @ q2, q[0], q[1], q[2]])


def quat_conjugate(Q):
    """Conjugate ``(eta, -q)``: the inverse of a unit quaternion."""
    return np.array([Q[0], -Q[1], -Q[2], -Q[3]])


def quat_vector(Q):
    """The map nu(Q) = q of Section 2.1.2 (the vector part)."""
    return np.asarray(Q[1:4])


def quat_to_rotation(Q):
    """The map sigma(Q) = I + 2 eta S(q) + 2 S(q)^2 of (2.4) (any scalar type)."""
    S = hat(np.asarray(Q[1:4]))
    return _I3 + 2.0 * Q[0] * S + 2.0 * (S @ S)


def quat_from_axis_angle(axis, angle):
    """``(cos(angle/2), sin(angle/2) a)`` with ``a`` the unit axis (Section 2.1.2)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return np.concatenate(([np.cos(angle / 2.0)], np.sin(angle / 2.0) * a))


def rotation_to_quaternion(R):
    """One of the two unit quaternions Q with sigma(Q) = R, with eta >= 0 (float only)."""
    R = np.asarray(R, dtype=float).reshape(3, 3)
    tr = np.trace(R)
    cands = np.array([tr, R[0, 0], R[1, 1], R[2, 2]])
    k = int(np.argmax(cands))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        Q = np.array([s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s,
                      (R[1, 0] - R[0, 1]) / s])
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        Q = np.array([(R[2, 1] - R[1, 2]) / s, s / 4, (R[0, 1] + R[1, 0]) / s,
                      (R[0, 2] + R[2, 0]) / s])
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        Q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, s / 4,
                      (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        Q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s,
                      (R[1, 2] + R[2, 1]) / s, s / 4])
    Q = Q / np.linalg.norm(Q)
    return Q if Q[0] >= 0 else -Q


def check_unit_quaternion(Q, name="Q", tol=1e-6):
    """Return Q as a float 4-vector or raise ValueError if it is not of unit norm."""
    try:
        Q = np.asarray(Q, dtype=float).reshape(-1)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{name} is not a numeric 4-vector: {Q!r}") from e
    if Q.size != 4 or not np.all(np.isfinite(Q)):
        raise ValueError(f"{name} must be 4 finite numbers (scalar first), got {Q.tolist()}")
    n = np.linalg.norm(Q)
    if abs(n - 1.0) > tol:
        raise ValueError(f"{name} is not a unit quaternion: |Q| = {n:.9g}")
    return Q


# --------------------------------------------------------------------------
# ZYX Euler angles (roll phi, pitch theta, yaw psi)
# --------------------------------------------------------------------------
def euler_to_rotation(Phi):
    """``R(Phi) = Rz(psi) Ry(theta) Rx(phi)`` of Section 2.1.3 (any scalar type)."""
    ph, th, ps = Phi[0], Phi[1], Phi[2]
    cf, sf = np.cos(ph), np.sin(ph)
    ct, st = np.cos(th), np.sin(th)
    cp, sp = np.cos(ps), np.sin(ps)
    return np.array([
        [ct * cp, cp * st * sf - cf * sp, cf * cp * st + sf * sp],
        [ct * sp, st * sf * sp + cf * cp, cf * st * sp - cp * sf],
        [-st, ct * sf, ct * cf]])


def rotation_to_euler(R):
    """ZYX angles ``(phi, theta, psi)`` with theta in [-pi/2, pi/2] (float only)."""
    R = np.asarray(R, dtype=float).reshape(3, 3)
    th = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    ph = np.arctan2(R[2, 1], R[2, 2])
    ps = np.arctan2(R[1, 0], R[0, 0])
    return np.array([ph, th, ps])


def euler_rate_matrix(Phi):
    """Y(Phi) of Section 2.1.3: ``Omega = Y(Phi) dPhi/dt``."""
    ph, th = Phi[0], Phi[1]
    cf, sf, ct, st = np.cos(ph), np.sin(ph), np.cos(th), np.sin(th)
    z = 0.0 * ph
    return np.array([[1.0 + z, z, -st],
                     [z, cf, ct * sf],
                     [z, -sf, ct * cf]])


def euler_rate_matrix_inverse(Phi):
    """Y(Phi)^-1 of (2.8): ``dPhi/dt = Y(Phi)^-1 Omega``; singular where cos(theta) = 0."""
    ph, th = Phi[0], Phi[1]
    cf, sf, ct, st = np.cos(ph), np.sin(ph), np.cos(th), np.sin(th)
    z = 0.0 * ph
    return np.array([[1.0 + z, sf * st / ct, cf * st / ct],
                     [z, cf, -sf],
                     [z, sf / ct, cf / ct]])


# --------------------------------------------------------------------------
# Flattening
# --------------------------------------------------------------------------
def flatten_rotation(R):
    """Row-major 9-vector of a 3x3 matrix (the CSV order R11, R12, ..., R33)."""
    return np.asarray(R).reshape(9)


def unflatten_rotation(r):
    """3x3 matrix from its row-major 9-vector."""
    return np.asarray(r).reshape(3, 3)
