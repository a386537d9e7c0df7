"""The attitude tracker: feedbacks (4.6) and (4.8) that turn a stabilizer into a tracker.

With the reference ``(R_d, Omega_d, dOmega_d/dt)`` from the extraction, define (Theorem 4.3.1)

    Rt = R_d^T R,          Omegat = Omega - Rt^T Omega_d

(for quaternions ``Qt = Q_d^-1 * Q`` and ``Rt = sigma(Qt)``, Theorem 4.3.4; then
``sigma(Qt^-1) = Rt^T`` and (4.8) is the same formula).  Rebuilt from first principles:
``dRt/dt = Rt S(Omegat)`` and ``dOmegat/dt = dOmega/dt + S(Omegat) Rt^T Omega_d - Rt^T dOmega_d/dt``, so

    tau = tau_d(Rt, Omegat) - Omegat x J Omegat + Omega x J Omega
          - J ( S(Omegat) Rt^T Omega_d - Rt^T dOmega_d/dt )                      (4.6)

gives the error dynamics (4.7): ``dRt/dt = Rt S(Omegat)``,
``J dOmegat/dt + Omegat x J Omegat = tau_d(Rt, Omegat)``.  (4.8)'s term
``J (d sigma(Qt^-1)/dt Omega_d + sigma(Qt^-1) dOmega_d/dt)`` is the same, since
``d(Rt^T)/dt = -S(Omegat) Rt^T``.  The thrust is ``u1 = |T_d|``.
"""

from __future__ import annotations

from se3drake.core.geometry import cross, quat_conjugate, quat_multiply, quat_to_rotation


def tracking_torque(Rt, Omega, Omega_d, Omega_d_dot, J, tau_d):
    """tau of (4.6) given the attitude error Rt, the body rate Omega and tau_d(Rt, Omegat).

    Args:
        Rt: attitude error R_d^T R (3x3).
        Omega: body angular velocity.
        Omega_d, Omega_d_dot: reference angular velocity and its derivative (in the
            reference's body frame).
        J: inertia (3x3).
        tau_d: callable ``tau_d(Omegat) -> torque`` (the stabilizer at the current error).
    Returns:
        (tau, Omegat).
    """
    RtT_Wd = Rt.T @ Omega_d
    Wt = Omega - RtT_Wd
    JW = J @ Omega
    JWt = J @ Wt
    ff = cross(Wt, RtT_Wd) - Rt.T @ Omega_d_dot
    tau = tau_d(Wt) - cross(Wt, JWt) + cross(Omega, JW) - J @ ff
    return tau, Wt


def rotation_error(Rd, R):
    """Rt = R_d^T R."""
    return Rd.T @ R


def quaternion_error(Qd, Q):
    """Qt = Q_d^-1 * Q."""
    return quat_multiply(quat_conjugate(Qd), Q)


def _errors(reference, attitude, stabilizer):
    """(Rt, the stabilizer's native error Rt or Qt) from the reference and the attitude."""
    Ad = reference[1]
    if stabilizer.representation == "quaternion":
        Qt = quaternion_error(Ad, attitude)
        return quat_to_rotation(Qt), Qt
    Rt = rotation_error(Ad, attitude)
    return Rt, Rt


def control(reference, attitude, Omega, J, stabilizer, integral=None):
    """u = (u1, tau) of (4.6)/(4.8) from the extraction's reference and the attitude state.

    ``reference`` is (u1, R_d or Q_d, Omega_d, dOmega_d/dt); ``attitude`` is R (3x3)
    or Q (4) matching ``stabilizer.representation``.  ``integral``: the state zeta of
    the stabilizer's integral action
    (:class:`~se3drake.blocks.control.attitude_integral.AttitudeIntegral`), whose torque
    ``-sigma(zeta)`` enters beside tau_d, or None (no integral action).
    """
    if hasattr(stabilizer, "control"):   # a complete tracking law (e.g. LeeGeometric)
        if integral is None:
            return stabilizer.control(reference, attitude, Omega, J)
        return stabilizer.control(reference, attitude, Omega, J, integral=integral)
    u1, Ad, Wd, Wd1 = reference
    Rt, err = _errors(reference, attitude, stabilizer)
    if integral is None:
        tau, _ = tracking_torque(Rt, Omega, Wd, Wd1, J, lambda Wt: stabilizer.torque(err, Wt))
    else:
        tau_I = stabilizer.integral.torque(integral)
        tau, _ = tracking_torque(Rt, Omega, Wd, Wd1, J,
                                 lambda Wt: stabilizer.torque(err, Wt) + tau_I)
    return u1, tau


def integral_rate(reference, attitude, Omega, stabilizer, integral):
    """dzeta/dt of the stabilizer's integral action: ``KI (Omegat + c e) - leak`` with
    ``Omegat = Omega - Rt^T Omega_d`` and ``e`` the stabilizer's ``error_vector``
    (:mod:`se3drake.blocks.control.attitude_integral`), or the errors of the law's own
    ``integral_errors`` (the Euler tracker's)."""
    if hasattr(stabilizer, "integral_errors"):    # a law with its own errors (Euler angles)
        Wt, e = stabilizer.integral_errors(reference, attitude, Omega)
        return stabilizer.integral.rate(Wt, e, integral)
    Rt, err = _errors(reference, attitude, stabilizer)
    Wt = Omega - Rt.T @ reference[2]
    return stabilizer.integral.rate(Wt, stabilizer.error_vector(err), integral)
