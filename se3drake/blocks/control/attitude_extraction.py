"""Attitude extraction R(T, x) and Q(T, x) of Section 5.2, with exact jets.

Both functions satisfy the identities of (4.4) / (4.5):

    (i)  |T| R(T, x) e3 = -T          (the thrust -u1 R e3 with u1 = |T| equals T)
    (ii) R(-m g e3, x) = Rbar          (hover at the desired attitude)

Rotation matrices (Section 5.2)::

    b3d = -T/|T|,  b1d = normalize(h - (h . b3d) b3d),  R(T, x) = [b1d, b3d x b1d, b3d]

with ``h`` from a heading law (:mod:`se3drake.blocks.control.heading`).  At hover ``b3d = e3``
and ``b1d`` is the horizontal part of h, so ``Rbar = Rz(psi)`` with
``psi = atan2(h2, h1)``.

Unit quaternions, (5.2)::

    t = T/|T|,  q3 = sqrt((1 - t3)/2),  q1 = -t1/(2 q3),  q2 = -t2/(2 q3)
    Q(T, x) = (0, q1, q2, q3) * (cos(theta/2), 0, 0, sin(theta/2))

Rebuilt: with eta = 0, sigma((0, q)) e3 = 2 q3 q - e3, which equals -t for the
q above, and |q| = 1.  (The transcript's ``-t1 2 2 1-t3`` reads
``-t1/sqrt(2 (1 - t3))``, the same thing since ``2 q3 = sqrt(2 (1 - t3))``.)
The formula is singular at ``t3 = 1`` (T along **+e3**, thrust pointing down);
the print says "T = e3", which is that direction.  Since (5.1) keeps the third
component of T_d below ``-m (g - M23) < 0``, the controller never gets there.
At hover, ``(0, e3) * (cos(theta/2), 0, 0, sin(theta/2)) = (-sin(theta/2), 0, 0, cos(theta/2))``:
with the thesis's ``theta = thetabar + pi`` this is ``-(cos(thetabar/2), 0, 0, sin(thetabar/2))``,
so the hover quaternion is minus the one of yaw thetabar (the thesis's "∓").

Each extraction returns the inner-loop reference
``(u1, attitude_d, Omega_d, dOmega_d/dt)`` with ``u1 = |T_d|`` and

    Omega_d = S^-1(R_d^T dR_d/dt)            (Theorem 4.3.1)
    Omega_d = 2 nu(Q_d^-1 * dQ_d/dt)         (Theorem 4.3.4)

and ``dOmega_d/dt`` their exact time derivatives along the closed loop (Remarks
4.3.2 and 4.3.5): from ``d2R_d/dt2 = R_d (S(Omega_d)^2 + S(dOmega_d/dt))``,
``dOmega_d/dt = S^-1(skew(R_d^T d2R_d/dt2))``; and ``dOmega_d/dt = 2 nu(Q_d^-1 * d2Q_d/dt2)``
because ``dQ_d^-1/dt * dQ_d/dt`` is a real quaternion.
"""

from dataclasses import dataclass, field
from typing import Union

import numpy as np

from se3drake.blocks.control.heading import MIN_HEADING, ConstantHeading, LookAtPoint, YawReference
from se3drake.core import jets
from se3drake.core._system import Guard, first_failed
from se3drake.core.geometry import quat_conjugate, quat_multiply, quat_to_rotation, quat_vector


#: Below this |T| (N) the extraction is undefined: a run stops with an error.
MIN_THRUST = 1e-6




#: Above this t3 = T3/|T| the quaternion extraction (5.2) is undefined.
MAX_T3 = 1.0 - 1e-9


def _skew_vee(A):
    """S^-1 of the skew-symmetric part of A."""
    return 0.5 * np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])


@dataclass
class RotationExtraction:
    """R(T, x) of Section 5.2 with a pluggable heading law b1d(T, x).

    With a :class:`~se3drake.blocks.control.heading.YawReference` heading the extraction also takes the
    yaw jet (psi_d, dpsi_d/dt, d2psi_d/dt2): ``reference(T, x, yaw)``,
    ``guards(T, x, yaw)`` (:attr:`uses_yaw_reference` is then True).
    """
    heading: Union[ConstantHeading, LookAtPoint, YawReference] = field(
        default_factory=ConstantHeading)

    representation = "rotation_matrix"
    #: Size of the reference vector (u1, R_d row-major, Omega_d, dOmega_d/dt).
    reference_size = 16

    def check(self):
        self.heading.check()
        return self

    @property
    def uses_yaw_reference(self):
        """True when the heading law takes the yaw jet (a ``heading_reference`` input)."""
        return bool(getattr(self.heading, "uses_yaw_reference", False))

    def _heading(self, x, yaw):
        if yaw is None:
            return self.heading.heading_jet(x)
        return self.heading.heading_jet(x, yaw)

    def hover_attitude(self, target_position):
        """Rbar = R(-m g e3, xbar)."""
        h = np.asarray(self.heading.hover_heading(target_position), dtype=float)
        b1 = np.array([h[0], h[1], 0.0])
        if np.linalg.norm(b1) < MIN_HEADING:
            raise ValueError("RotationExtraction: the heading at hover is vertical (along "
                             "the thrust): b1d is undefined")
        b1 /= np.linalg.norm(b1)
        b3 = np.array([0.0, 0.0, 1.0])
        return np.column_stack([b1, np.cross(b3, b1), b3])

    def guards(self, T, x, yaw=None):
        """The conditions under which R(T, x) is defined, in order (any scalar type):
        |T| >= MIN_THRUST, and the heading's part normal to the thrust >= MIN_HEADING.
        ``yaw``: the yaw jet, for a YawReference heading."""
        n = np.sqrt(T @ T)
        yield Guard(n, MIN_THRUST, "|T| = {value:.3g} < " + f"{MIN_THRUST:g}"
                    + ": thrust direction undefined")
        b3 = -T / n
        z = 0.0 * T
        h = np.asarray(self._heading((x, z, z), yaw)[0])
        hp = h - (h @ b3) * b3
        yield Guard(np.sqrt(hp @ hp), MIN_HEADING,
                    "heading h parallel to the thrust: b1d undefined")

    def singularity(self, T, x, yaw=None):
        """Name of the failed condition at (T, x) (floats), or None."""
        return first_failed(self.guards(np.asarray(T, dtype=float), np.asarray(x, dtype=float),
                                        None if yaw is None else np.asarray(yaw, dtype=float)))

    def rotation(self, T, x):
        """R(T, x) alone (any scalar type)."""
        Td = (T, 0 * T, 0 * T)
        xj = (x, 0 * x, 0 * x)
        return self.reference(Td, xj)[1]

    def reference(self, T, x, yaw=None):
        """(u1, R_d, Omega_d, dOmega_d/dt) from the jets of T and x (and of the yaw
        psi_d for a YawReference heading)."""
        b3, n = jets.normalize((-T[0], -T[1], -T[2]))
        h = self._heading(x, yaw)
        hb = jets.dot(h, b3)
        hp = (h[0] - hb[0] * b3[0],
              h[1] - hb[1] * b3[0] - hb[0] * b3[1],
              h[2] - hb[2] * b3[0] - 2.0 * hb[1] * b3[1] - hb[0] * b3[2])
        b1, _ = jets.normalize(hp)
        b2 = jets.cross(b3, b1)
        # R_d = [b1d, b3d x b1d, b3d] (columns) and its two time derivatives.
        Rd = np.array([b1[0], b2[0], b3[0]]).T
        Rd1 = np.array([b1[1], b2[1], b3[1]]).T
        Rd2 = np.array([b1[2], b2[2], b3[2]]).T
        W = _skew_vee(Rd.T @ Rd1)
        W1 = _skew_vee(Rd.T @ Rd2)
        return n[0], Rd, W, W1


@dataclass
class QuaternionExtraction:
    """Q(T, x) of (5.2): thrust direction composed with a body-z rotation by theta.

    Attributes:
        theta: the yaw offset theta(x) of Section 5.2, here constant (rad).  The
            hover attitude has yaw ``theta + pi``; the thesis writes
            ``theta = thetabar + pi`` for a desired yaw thetabar.
    """
    theta: float = 0.0

    representation = "quaternion"
    #: Size of the reference vector (u1, Q_d, Omega_d, dOmega_d/dt).
    reference_size = 11

    def check(self):
        if not np.isfinite(self.theta):
            raise ValueError(f"QuaternionExtraction.theta must be finite, got {self.theta!r}")
        self._yaw = np.array([np.cos(self.theta / 2), 0.0, 0.0, np.sin(self.theta / 2)])
        self._zero4 = np.zeros(4)
        return self

    def hover_quaternion(self, target_position=None):
        """Q(-m g e3, x) (note the sign: see the module docstring)."""
        return quat_multiply(np.array([0.0, 0.0, 0.0, 1.0]), self._yaw)

    def hover_attitude(self, target_position=None):
        return quat_to_rotation(self.hover_quaternion(target_position))

    def guards(self, T, x):
        """|T| >= MIN_THRUST and t3 = T3/|T| <= MAX_T3 (any scalar type)."""
        n = np.sqrt(T @ T)
        yield Guard(n, MIN_THRUST, "|T| = {value:.3g} < " + f"{MIN_THRUST:g}"
                    + ": thrust direction undefined")
        yield Guard(MAX_T3 - T[2] / n, 0.0,
                    "T/|T| = +e3 (thrust pointing down): (5.2) is singular at t3 = 1")

    def singularity(self, T, x):
        """Name of the failed condition at (T, x) (floats), or None."""
        return first_failed(self.guards(np.asarray(T, dtype=float), np.asarray(x, dtype=float)))

    def quaternion(self, T, x):
        """Q(T, x) alone (any scalar type)."""
        return self.reference((T, 0 * T, 0 * T), (x, 0 * x, 0 * x))[1]

    def reference(self, T, x):
        """(u1, Q_d, Omega_d, dOmega_d/dt) from the jets of T and x."""
        t, n = jets.normalize(T)
        w = (0.5 * (1.0 - t[0][2]), -0.5 * t[1][2], -0.5 * t[2][2])
        q3 = jets.sqrt(w)
        two_q3 = (2.0 * q3[0], 2.0 * q3[1], 2.0 * q3[2])
        q1 = jets.divide((-t[0][0], -t[1][0], -t[2][0]), two_q3)
        q2 = jets.divide((-t[0][1], -t[1][1], -t[2][1]), two_q3)
        z = 0.0 * q3[0]
        P = tuple(np.array([z, q1[k], q2[k], q3[k]]) for k in range(3))
        # Q = P * Y with the constant yaw quaternion Y: the jet of Q is P's jet times Y
        # (jets.quat_multiply(P, (Y, 0, 0)), without the products by zero).
        Q = tuple(quat_multiply(Pk, self._yaw) for Pk in P)
        Qc = quat_conjugate(Q[0])
        W = 2.0 * quat_vector(quat_multiply(Qc, Q[1]))
        W1 = 2.0 * quat_vector(quat_multiply(Qc, Q[2]))
        return n[0], Q[0], W, W1
