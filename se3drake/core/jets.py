"""Second-order time jets: exact first and second time derivatives by the chain rule.

A *jet* of a signal ``p(t)`` is the tuple ``(p, dp/dt, d2p/dt2)`` at one instant.
The feed-forward terms of the attitude tracker (Remarks 4.3.2 and 4.3.5: the
reference angular velocity and its derivative) need the first two time
derivatives of the extracted attitude along the closed-loop vector field.  They
are computed here exactly, by pushing jets through each formula, never by
differencing signals.  Every function is generic over the scalar type (float,
AutoDiffXd, Expression), so a linearisation differentiates through them too.
"""

from __future__ import annotations

import numpy as np

from se3drake.core.geometry import cross as _cross
from se3drake.core.geometry import quat_multiply as qm


def cross(p, q):
    """Jet of ``p x q``."""
    return (_cross(p[0], q[0]),
            _cross(p[1], q[0]) + _cross(p[0], q[1]),
            _cross(p[2], q[0]) + 2.0 * _cross(p[1], q[1]) + _cross(p[0], q[2]))


def dot(p, q):
    """Jet of ``p . q``."""
    return (p[0] @ q[0],
            p[1] @ q[0] + p[0] @ q[1],
            p[2] @ q[0] + 2.0 * (p[1] @ q[1]) + p[0] @ q[2])


def scale(s, p):
    """Jet of ``s p`` for a scalar jet s and a vector jet p."""
    return (s[0] * p[0],
            s[1] * p[0] + s[0] * p[1],
            s[2] * p[0] + 2.0 * s[1] * p[1] + s[0] * p[2])


def norm(p):
    """Jet of ``|p|``; returns ``(n, n', n'')``."""
    n = np.sqrt(p[0] @ p[0])
    u = p[0] / n
    n1 = u @ p[1]
    n2 = (p[1] @ p[1] + p[0] @ p[2] - n1 * n1) / n
    return (n, n1, n2)


def normalize(p):
    """Jet of ``p / |p|``; returns (unit vector jet, norm jet)."""
    n, n1, n2 = norm(p)
    u0 = p[0] / n
    u1 = (p[1] - u0 * n1) / n
    u2 = (p[2] - 2.0 * u1 * n1 - u0 * n2) / n
    return (u0, u1, u2), (n, n1, n2)


def sqrt(y):
    """Jet of ``sqrt(y)`` for a scalar jet y > 0."""
    s = np.sqrt(y[0])
    s1 = y[1] / (2.0 * s)
    s2 = (y[2] - 2.0 * s1 * s1) / (2.0 * s)
    return (s, s1, s2)


def divide(p, q):
    """Jet of ``p / q`` for a scalar (or elementwise) jet q."""
    r0 = p[0] / q[0]
    r1 = (p[1] - r0 * q[1]) / q[0]
    r2 = (p[2] - 2.0 * r1 * q[1] - r0 * q[2]) / q[0]
    return (r0, r1, r2)


def tanh_saturation(M, s):
    """Jet of ``M tanh(s / M)`` elementwise: the saturation sigma_ij of Section 5.1.

    With ``t = tanh(s/M)``: ``sigma' = 1 - t^2`` and ``sigma'' = -2 t (1 - t^2) / M``.
    """
    t = np.tanh(s[0] / M)
    c = 1.0 - t * t
    return (M * t, c * s[1], c * s[2] - 2.0 * t * c / M * s[1] * s[1])


def quat_multiply(P, Q):
    """Jet of the quaternion product ``P * Q`` (bilinear, so the product rule)."""
    return (qm(P[0], Q[0]),
            qm(P[1], Q[0]) + qm(P[0], Q[1]),
            qm(P[2], Q[0]) + 2.0 * qm(P[1], Q[1]) + qm(P[0], Q[2]))
