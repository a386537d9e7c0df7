"""Chapter 6's attitude stage in Euler angles: the extraction Phibar(T_d) and the
Lyapunov attitude controller of [26] (Section 6.1).

Conventions (:mod:`se3drake.core.geometry`): ZYX angles Phi = (phi, theta, psi),
``R = Rz(psi) Ry(theta) Rx(phi)``, ``Omega = Y(Phi) dPhi/dt`` (2.8), thrust
``T = -u1 R e3``.

Extraction (Section 6.1)
------------------------
For psi = 0 the thrust direction is ``R e3 = (sin(theta) cos(phi), -sin(phi),
cos(theta) cos(phi))``, so ``T/|T| = (-s_theta c_phi, s_phi, -c_theta c_phi)`` and

    phibar   = arcsin( e2 . T_d / |T_d| ),
    thetabar = atan2( -e1 . T_d, -e3 . T_d )      (= arctan(T_d1 / T_d3) for T_d3 < 0),
    psibar   = psi_d  (the thesis: 0).

**The print is wrong in one sign**: the transcript has ``phibar = arcsin([0 -1 0]
T_d/|T_d|)``, which is right only if T_d is the *negative* of the thrust (u1 R e3);
with the thesis's own T = -u1 R e3 (Chapter 5's T_d) it tilts the vehicle the wrong
way in roll.  ``sign="printed"`` keeps the printed formula for comparison;
``tests/test_chapter6.py`` shows that only the default makes ``-|T_d| R(Phibar) e3 = T_d``.
With psi_d != 0 the extraction is ``R = Rz(psi_d) Ry Rx`` of the thrust expressed in
the yawed frame (the thesis's psi_d = 0 is the default).

The first two time derivatives of Phibar are exact, pushed through
:mod:`se3drake.core.jets` from the translational stage's jet of T_d (Remark 4.3.2).

Attitude controller (Section 6.1, rebuilt)
------------------------------------------
With ``Omegabar = Y(Phi) dPhibar/dt`` (the *current* Phi, as printed) and the
Lyapunov function ``V = K3/2 |Phi - Phibar|^2 + 1/2 (Omega - Omegabar)^T J (Omega - Omegabar)``,
``dPhi/dt = Y^-1 Omega`` and ``dPhibar/dt = Y^-1 Omegabar`` give
``dV/dt = K3 (Phi - Phibar)^T Y^-1 (Omega - Omegabar) + (Omega - Omegabar)^T (J dOmega/dt - J dOmegabar/dt)``,
and the torque

    tau = J dOmegabar/dt + Omega x J Omega - K3 Y(Phi)^-T (Phi - Phibar) - K4 (Omega - Omegabar)

makes ``dV/dt = -K4 |Omega - Omegabar|^2``.  The transcript's ``Omegabar x J Omega``
would not cancel the gyroscopic term (read here as ``Omega x J Omega``).
``dOmegabar/dt = dY/dt dPhibar/dt + Y d2Phibar/dt2`` with ``dY/dt`` taken along
``dPhi/dt = Y^-1 Omega``: exact, no differencing.  Linearised at hover
(``Y = I``): ``J s^2 + K4 s + K3`` per axis.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from se3drake.blocks.control.attitude_integral import AttitudeIntegral
from se3drake.blocks.control.attitude_stabilizer import MAGNITUDE_THRUST
from se3drake.core import jets
from se3drake.core._system import Guard, first_failed
from se3drake.core.geometry import (
    cross,
    euler_rate_matrix,
    euler_rate_matrix_inverse,
    euler_to_rotation,
)


#: |cos| of phibar or theta below this is treated as singular.
MIN_COS = 1e-3


def euler_from_rotation(R):
    """ZYX angles of R, generic over the scalar type (theta in (-pi/2, pi/2))."""
    th = -np.arcsin(R[2, 0])
    ph = np.arctan2(R[2, 1], R[2, 2])
    ps = np.arctan2(R[1, 0], R[0, 0])
    return np.array([ph, th, ps])


def euler_rate_matrix_dot(Phi, Phi_dot):
    """dY/dt for ``Y`` of :func:`~se3drake.core.geometry.euler_rate_matrix`."""
    ph, th = Phi[0], Phi[1]
    dph, dth = Phi_dot[0], Phi_dot[1]
    cf, sf, ct, st = np.cos(ph), np.sin(ph), np.cos(th), np.sin(th)
    z = 0.0 * ph
    return np.array([[z, z, -ct * dth],
                     [z, -sf * dph, -st * dth * sf + ct * cf * dph],
                     [z, -cf * dph, -st * dth * cf - ct * sf * dph]])


def wrap_angle(a):
    """a mod 2 pi in (-pi, pi], generic (atan2 of sin, cos)."""
    return np.arctan2(np.sin(a), np.cos(a))


def _asin_jet(s):
    c = np.sqrt(1.0 - s[0] * s[0])
    d1 = s[1] / c
    c1 = -s[0] * s[1] / c
    d2 = (s[2] * c - s[1] * c1) / (c * c)
    return (np.arcsin(s[0]), d1, d2)


def _atan2_jet(a, b):
    n = a[0] * a[0] + b[0] * b[0]
    w = b[0] * a[1] - a[0] * b[1]
    n1 = 2.0 * (a[0] * a[1] + b[0] * b[1])
    w1 = b[0] * a[2] - a[0] * b[2]          # (b a' - a b')' = b a'' - a b''
    return (np.arctan2(a[0], b[0]), w / n, (w1 * n - w * n1) / (n * n))


@dataclass
class EulerExtraction:
    """Phibar(T_d) of Section 6.1 with its exact first two time derivatives.

    Attributes:
        yaw: psi_d (rad); the thesis uses 0.
        sign: ``model`` (default, consistent with T = -u1 R e3) or ``printed``
            (the transcript's ``arcsin(-e2 . T_d/|T_d|)``; wrong, for comparison).
    """
    yaw: float = 0.0
    sign: str = "model"

    representation = "euler"
    #: (u1, Phibar, dPhibar/dt, d2Phibar/dt2)
    reference_size = 10

    def check(self):
        if self.sign not in ("model", "printed"):
            raise ValueError(f"EulerExtraction.sign must be 'model' or 'printed', got "
                             f"{self.sign!r}")
        if not np.isfinite(self.yaw):
            raise ValueError(f"EulerExtraction.yaw must be finite, got {self.yaw!r}")
        return self

    def hover_attitude(self, target_position=None):
        return euler_to_rotation(np.array([0.0, 0.0, self.yaw]))

    def guards(self, T, x=None):
        """|T_d| > 0, phibar away from +-pi/2, thetabar defined (any scalar type)."""
        n = np.sqrt(T @ T)
        yield Guard(n, 1e-9, "|T_d| = 0 (Phibar undefined)")
        u = T / n
        yield Guard(1.0 - abs(u[1]), MIN_COS ** 2 / 2,
                    "phibar = +-pi/2 (1 - |e2 . T_d/|T_d|| = {value:.6g})")
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        a, b = -(c * u[0] + s * u[1]), -u[2]
        yield Guard(a * a + b * b, MIN_COS ** 2,
                    "thetabar undefined (T_d horizontal in the heading plane)")

    def singularity(self, T, x=None):
        """Name of the failed condition at T (floats), or None."""
        return first_failed(self.guards(np.asarray(T, dtype=float)))

    def angles(self, T_jet):
        """Jet of Phibar from the jet of T_d; returns (Phibar jet, |T_d| jet)."""
        (u0, u1, u2), nj = jets.normalize(T_jet)
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        # the thrust direction in the yawed frame Rz(psi_d)^T u
        w = [(c * p[0] + s * p[1], -s * p[0] + c * p[1], p[2]) for p in (u0, u1, u2)]
        sgn = -1.0 if self.sign == "printed" else 1.0
        ph = _asin_jet(tuple(sgn * q[1] for q in w))
        th = _atan2_jet(tuple(-q[0] for q in w), tuple(-q[2] for q in w))
        z = 0.0 * ph[0]
        Phi = tuple(np.array([ph[k], th[k], (self.yaw + z) if k == 0 else z]) for k in range(3))
        return Phi, nj

    def reference(self, T_jet, x_jet=None):
        """(u1 = |T_d|, Phibar, dPhibar/dt, d2Phibar/dt2)."""
        Phi, nj = self.angles(T_jet)
        return nj[0], Phi[0], Phi[1], Phi[2]


@dataclass
class EulerTracker:
    """The attitude controller of Section 6.1 ([26]); gains of Table 6.3.

    Attributes:
        K3: gain on the angle error Phi - Phibar (N m / rad).
        K4: gain on the rate error Omega - Omegabar (N m s / rad).
        integral: None (default: no integral action), or an
            :class:`~se3drake.blocks.control.attitude_integral.AttitudeIntegral`: tau gets
            ``-sigma(zeta)``, ``dzeta/dt = KI (Omegat + c e) - leak`` with ``Omegat = Omega -
            Omegabar`` and ``e = Y^-T (Phi - Phibar)``, the gradient of ``|Phi - Phibar|^2 / 2``
            along the body rates (V above: ``dV/dt = -K4 |Omegat|^2 + Omegat . (delta -
            sigma)``).  ``e`` depends on Phi and Phibar, not only on their difference, so the
            argument is local about hover; ``ebar = pi`` (``|Phi - Phibar| <= pi`` per angle,
            ``e = Phi - Phibar`` at Y = I) sizes the leak and the condition MI < K3 pi.
    """
    K3: float = 0.017
    K4: float = 0.017
    integral: Optional[AttitudeIntegral] = None

    representation = "euler"
    #: u1 = |T_d| (Section 6.1).
    thrust_law = MAGNITUDE_THRUST

    def check(self):
        for name in ("K3", "K4"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"EulerTracker.{name} must be > 0 (Lyapunov design of "
                                 f"Section 6.1), got {v!r}")
        if self.integral is not None:
            self.integral.check("EulerTracker", self.error_gain(), self.error_peaks())
        return self

    def error_gain(self):
        """k of the angle term K3 Y^-T (Phi - Phibar): K3."""
        return float(self.K3)

    def error_peaks(self):
        """ebar = pi per angle (the class doc)."""
        return np.full(3, np.pi)

    def integral_errors(self, reference, R, Omega):
        """(Omegat, e) = (Omega - Y dPhibar/dt, Y^-T wrap(Phi - Phibar)) of the integrand."""
        u1, Pb, Pb1, Pb2 = reference
        Phi = euler_from_rotation(R)
        Wb = euler_rate_matrix(Phi) @ Pb1
        return Omega - Wb, euler_rate_matrix_inverse(Phi).T @ wrap_angle(Phi - Pb)

    def linear_gains(self):
        """(K, K_Omega) of the linearisation J s^2 + K_Omega s + K at hover (Y = I)."""
        return self.K3 * np.eye(3), self.K4

    def control(self, reference, R, Omega, J, integral=None):
        """(u1, tau) from (u1, Phibar, dPhibar, d2Phibar) and the measured (R, Omega);
        ``integral``: the state zeta of :attr:`integral` (tau gets ``-sigma(zeta)``) or None."""
        u1, Pb, Pb1, Pb2 = reference
        Phi = euler_from_rotation(R)
        Y = euler_rate_matrix(Phi)
        Yi = euler_rate_matrix_inverse(Phi)
        Phi_dot = Yi @ Omega
        Wb = Y @ Pb1
        Wb_dot = euler_rate_matrix_dot(Phi, Phi_dot) @ Pb1 + Y @ Pb2
        e = wrap_angle(Phi - Pb)
        tau = (J @ Wb_dot + cross(Omega, J @ Omega) - self.K3 * (Yi.T @ e)
               - self.K4 * (Omega - Wb))
        if integral is not None:
            tau = tau + self.integral.torque(integral)
        return u1, tau
