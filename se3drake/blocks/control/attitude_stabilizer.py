"""Almost-global attitude stabilizers tau_d: the inner stage of Theorems 4.3.1 and 4.3.4.

A stabilizer maps an attitude error and an angular-velocity error to a torque
that makes ``(I, 0)`` almost-globally asymptotically stable for the rigid body
``dR/dt = R S(Omega), J dOmega/dt + Omega x J Omega = tau``.  The tracker
(:mod:`se3drake.blocks.control.attitude_tracker`) turns any of them into an attitude tracker,
so they are swappable: the theorems hold for any AGAS tau_d.

:class:`ModifiedTrace` -- (5.3), Chaturvedi, Sanyal and McClamroch [5]::

    tau_d(R, Omega) = -K_R sum_i a_i (R^T e_i) x e_i  -  K_Omega Omega

  Rebuilt from its Lyapunov function ``W = K_R sum_i a_i (1 - e_i . R e_i) + Omega.J Omega/2``.
  Along ``dR/dt = R S(Omega)``, ``d/dt (e_i . R e_i) = Omega . (e_i x R^T e_i)``, so this
  torque gives ``dW/dt = -K_Omega |Omega|^2``.  **The printed (5.3),
  ``-K_R sum a_i e_i x R e_i``, differs**: it has the same linearisation at I
  (both are ``-K_R diag(A - a_i) theta`` for ``R = exp(S(theta))``, ``A = sum a_i``) but
  it is not the gradient of W, and W can increase under it
  (``tests/test_attitude_stabilizers.py`` shows both facts).  The printed form is
  available as ``form: printed``.

:class:`QuaternionPD` -- Wen and Kreutz-Delgado [31]::

    tau_d(Q, Omega) = -K_Q nu(Q) - K_Omega Omega

  With ``W = 2 K_Q (1 - eta) + Omega.J Omega/2`` and ``d eta/dt = -q.Omega/2`` (from 2.7),
  ``dW/dt = -K_Omega |Omega|^2``.  **Section 5.3 prints ``+K_Q nu(Q)``**: linearised at
  ``Q = I`` (``dq/dt = Omega/2``) that is ``J q'' = +K_Q q/2 - K_Omega q'``, a saddle, so the
  printed sign makes ``(I, 0)`` unstable and stabilizes ``(-I, 0)`` instead (the same
  rotation, the other quaternion).  The test suite checks the eigenvalues of both.
  The printed sign is available as ``sign: printed``.

  **Unwinding, and ``sign: short_way``.**  S^3 covers SO(3) twice (Q and -Q are
  the same rotation), and Bhat and Bernstein (2000) showed that continuous
  feedback on S^3 that stabilises ``Q = I`` must *unwind*: Wen's law makes
  ``(-I, 0)`` a saddle, so a vehicle whose quaternion error starts near
  ``eta = -1`` -- physically near the desired attitude -- is driven to ``eta = +1``
  and rotates almost ``2 pi`` (with the translational excursion the thrust
  direction sweeping around brings).  ``sign: short_way`` is the discontinuous
  law::

      tau_d(Q, Omega) = -K_Q sign(eta) nu(Q) - K_Omega Omega,   sign(0) = +1

  which stabilises both ``(I, 0)`` and ``(-I, 0)`` and takes the short way around
  (the rotation angle travelled is about the physical attitude error).  The price
  is a discontinuity at ``eta = 0`` (rotation error pi): the closed loop is no
  longer a smooth vector field there (Filippov solutions, chattering under
  measurement noise; hysteresis fixes that, Mayhew, Sanfelice and Teel 2011).
  ``se3drake.studies.montecarlo_comparisons.unwinding_comparison`` measures both laws from such a start.

Thrust laws u1(T_d, R)
----------------------
Every inner stage declares, as its ``thrust_law``, the thrust it applies given the
desired thrust vector T_d and the current body axis ``b3 = R e3``:

* :class:`MagnitudeThrust` -- ``u1 = |T_d|``, the thesis's (4.6) and (4.8) (and
  Section 6.1's controller): the law of Remarks 4.3.2 and 4.3.5.
* :class:`ProjectedThrust` -- ``u1 = -T_d . R e3`` (Lee, Leok and McClamroch 2010,
  their eq. (15); :class:`~se3drake.blocks.control.geometric_tracker.LeeGeometric`).

The translational stage needs it: the time derivatives of T_d (hence ``Omega_d``,
``dOmega_d/dt``) are taken along the closed loop, whose acceleration is
``g e3 - u1 R e3 / m`` with the tracker's own u1 (Remark 4.3.2 with u1 replaced by the
applied thrust).  A law gives the value and its time derivative along
``d b3/dt = R (Omega x e3)``.
"""

import copy
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from se3drake.blocks.control.attitude_integral import AttitudeIntegral
from se3drake.core.geometry import quat_vector, vee


_E = np.eye(3)


@dataclass(frozen=True)
class MagnitudeThrust:
    """``u1 = |T_d|``: the thrust of (4.6) and (4.8) (Theorems 4.3.1, 4.3.4)."""

    name = "magnitude"

    def value(self, T, b3):
        """u1 from T_d and the body axis b3 = R e3 (any scalar type)."""
        return np.sqrt(T @ T)

    def rate(self, T, dT, b3, db3, u1):
        """du1/dt = T_d . dT_d/dt / |T_d| (``u1`` is :meth:`value`'s result)."""
        return (T @ dT) / u1


@dataclass(frozen=True)
class ProjectedThrust:
    """``u1 = -T_d . R e3``: the projection of T_d on the current body axis (Lee et al.
    2010, eq. 15); equal to |T_d| only when ``R e3 = -T_d/|T_d|``."""

    name = "projection"

    def value(self, T, b3):
        return -(T @ b3)

    def rate(self, T, dT, b3, db3, u1):
        """du1/dt = -(dT_d/dt . b3 + T_d . db3/dt) with ``db3/dt = R (Omega x e3)``."""
        return -(dT @ b3 + T @ db3)


#: The default thrust law of an inner stage that declares none (the thesis's).
MAGNITUDE_THRUST = MagnitudeThrust()


PROJECTED_THRUST = ProjectedThrust()


def thrust_law_of(stage):
    """The thrust law declared by an inner stage (a stabilizer, a tracking law or an
    AttitudeTracker system); :data:`MAGNITUDE_THRUST` when it declares none."""
    law = getattr(stage, "thrust_law", None)
    return MAGNITUDE_THRUST if law is None else law


_SIGNS = ("wen", "printed", "short_way")


def _sign_nonnegative(eta):
    """sign(eta) with sign(0) = +1, for floats, AutoDiffXd and symbolic Expressions."""
    try:
        return 1.0 if eta >= 0 else -1.0
    except (TypeError, RuntimeError):
        # A symbolic Expression: ``eta >= 0`` is a Formula, not a bool.
        from pydrake.symbolic import if_then_else
        return if_then_else(eta >= 0, 1.0, -1.0)


@dataclass
class ModifiedTrace:
    """Rotation-matrix stabilizer (5.3); defaults are Section 5.4.1's gains.

    Attributes:
        KR: attitude gain K_R > 0 (N m).
        KOmega: rate gain K_Omega > 0 (N m s).
        a: distinct positive weights a_1, a_2, a_3.
        form: ``gradient`` (default, the Lyapunov-consistent law) or ``printed``
            (the law as the transcript prints it).
        integral: None (default: no integral action), or an
            :class:`~se3drake.blocks.control.attitude_integral.AttitudeIntegral`: the
            bounded integral of ``Omegat + c e`` for a constant torque (gradient form only).
    """
    KR: float = 200.0
    KOmega: float = 8.0
    a: list[float] = field(default_factory=lambda: [0.9, 1.0, 1.1])
    form: str = "gradient"
    integral: Optional[AttitudeIntegral] = None

    representation = "rotation_matrix"
    #: u1 = |T_d| ((4.6)).
    thrust_law = MAGNITUDE_THRUST

    def check(self):
        a = np.asarray(self.a, dtype=float).reshape(-1)
        if not (self.KR > 0 and self.KOmega > 0):
            raise ValueError(f"ModifiedTrace: (5.3) needs K_R > 0 and K_Omega > 0, got "
                             f"KR={self.KR}, KOmega={self.KOmega}")
        if a.size != 3 or np.any(a <= 0) or len(set(a.tolist())) != 3:
            raise ValueError(f"ModifiedTrace: (5.3) needs distinct positive a_1, a_2, a_3, "
                             f"got a={list(self.a)}")
        if self.form not in ("gradient", "printed"):
            raise ValueError(f"ModifiedTrace.form must be 'gradient' or 'printed', got "
                             f"{self.form!r}")
        self._a = a
        self._A = np.diag(a)
        if self.integral is not None:
            if self.form != "gradient":
                raise ValueError("ModifiedTrace.integral needs form: gradient (the integral's "
                                 "argument uses the gradient of the potential W)")
            self.integral.check("ModifiedTrace", self.error_gain(), self.error_peaks())
        return self

    def error_gain(self):
        """k of tau_d = -k e - K_Omega Omega: K_R."""
        return float(self.KR)

    def error_peaks(self):
        """ebar_j, the largest |e_j| over SO(3): a_k + a_l (the other two weights)."""
        a = np.asarray(self.a, dtype=float)
        return a.sum() - a

    def error_vector(self, R):
        """e = S^-1(A R - R^T A), the gradient of sum_i a_i (1 - e_i . R e_i)."""
        A = self._A
        return vee(A @ R - R.T @ A)

    #: the gains that are run-time parameters of the compiled loop
    #: (:mod:`se3drake.core.parameters`; ``form`` is structure).
    RUNTIME_FIELDS = ("KR", "KOmega", "a")

    def runtime_parameters(self):
        """K_R, K_Omega and (a_1, a_2, a_3) of (5.3), checked floats."""
        self.check()
        return {"KR": float(self.KR), "KOmega": float(self.KOmega), "a": self._a}

    def with_runtime_parameters(self, values):
        """A copy whose (5.3) computes with these gains (symbolic in the trace); A =
        diag(a) is built from ``a`` (its zeros stay zeros)."""
        law = copy.copy(self.check())
        law.KR = values.get("KR", law.KR)
        law.KOmega = values.get("KOmega", law.KOmega)
        if "a" in values:
            a = np.asarray(values["a"], dtype=object).reshape(3)
            law._a = a
            law._A = np.array([[a[i] if i == j else 0.0 for j in range(3)]
                               for i in range(3)], dtype=object)
        return law

    def linear_gains(self):
        """(K, K_Omega) of the error dynamics linearised at (I, 0), J theta'' + K_Omega
        theta' + K theta = 0: K = K_R diag(A - a_i), A = a_1 + a_2 + a_3 (both forms)."""
        a = np.asarray(self.a, dtype=float)
        return self.KR * np.diag(a.sum() - a), self.KOmega

    def potential(self, R):
        """The attitude part of W: sum_i a_i (1 - e_i . R e_i)."""
        return float(np.sum(self._a * (1.0 - np.diag(np.asarray(R, float)))))

    def torque(self, R, Omega):
        """tau_d(R, Omega)."""
        A = self._A
        # With u x v = S^-1(v u^T - u v^T) and A = diag(a_1, a_2, a_3):
        if self.form == "gradient":
            # sum_i a_i (R^T e_i) x e_i = S^-1(A R - R^T A)   (R^T e_i: the i-th row of R)
            s = vee(A @ R - R.T @ A)
        else:
            # sum_i a_i e_i x (R e_i) = S^-1(R A - A R^T)     (R e_i: the i-th column of R)
            s = vee(R @ A - A @ R.T)
        return -self.KR * s - self.KOmega * Omega


@dataclass
class QuaternionPD:
    """Quaternion stabilizer of Wen and Kreutz-Delgado; defaults are Section 5.4.2's gains.

    Attributes:
        KQ: attitude gain K_Q > 0 (N m).
        KOmega: rate gain K_Omega > 0 (N m s).
        sign: ``wen`` (default, -K_Q nu(Q)), ``printed`` (+K_Q nu(Q), Section 5.3) or
            ``short_way`` (-K_Q sign(eta) nu(Q), sign(0) = +1: no unwinding, discontinuous
            at eta = 0; see the module docstring).
        integral: None (default: no integral action), or an
            :class:`~se3drake.blocks.control.attitude_integral.AttitudeIntegral`
            (``wen`` and ``short_way`` only).
    """
    KQ: float = 160.0
    KOmega: float = 30.0
    sign: str = "wen"
    integral: Optional[AttitudeIntegral] = None

    representation = "quaternion"
    #: u1 = |T_d| ((4.8)).
    thrust_law = MAGNITUDE_THRUST

    def check(self):
        if not (self.KQ > 0 and self.KOmega > 0):
            raise ValueError(f"QuaternionPD needs K_Q > 0 and K_Omega > 0, got KQ={self.KQ}, "
                             f"KOmega={self.KOmega}")
        if self.sign not in _SIGNS:
            raise ValueError(f"QuaternionPD.sign must be 'wen', 'printed' or 'short_way', got "
                             f"{self.sign!r}")
        self._s = 1.0 if self.sign == "printed" else -1.0
        self._short_way = self.sign == "short_way"
        if self.integral is not None:
            if self.sign == "printed":
                raise ValueError("QuaternionPD.integral needs sign: wen or short_way (the "
                                 "printed sign does not stabilise Q = I)")
            self.integral.check("QuaternionPD", self.error_gain(), self.error_peaks())
        return self

    def error_gain(self):
        """k of tau_d = -k e - K_Omega Omega: K_Q."""
        return float(self.KQ)

    def error_peaks(self):
        """ebar_j = 1 (|nu(Q)| <= 1)."""
        return np.ones(3)

    def error_vector(self, Q):
        """e = nu(Q) (``short_way``: sign(eta) nu(Q)), the gradient of 2 (1 - eta)."""
        q = quat_vector(Q)
        return q * _sign_nonnegative(Q[0]) if self._short_way else q

    #: the gains that are run-time parameters of the compiled loop
    #: (:mod:`se3drake.core.parameters`; ``sign`` is structure).
    RUNTIME_FIELDS = ("KQ", "KOmega")

    def runtime_parameters(self):
        """K_Q and K_Omega (floats)."""
        self.check()
        return {"KQ": float(self.KQ), "KOmega": float(self.KOmega)}

    def with_runtime_parameters(self, values):
        """A copy computing with these gains (symbolic in the trace)."""
        law = copy.copy(self.check())
        law.KQ = values.get("KQ", law.KQ)
        law.KOmega = values.get("KOmega", law.KOmega)
        return law

    def linear_gains(self):
        """(K, K_Omega) of the error dynamics linearised at (Q, Omega) = (I, 0), where
        nu(Q) = theta/2: K = K_Q/2 I (-K_Q/2 I with the printed sign, a saddle)."""
        return (-0.5 if self.sign == "printed" else 0.5) * self.KQ * np.eye(3), self.KOmega

    def torque(self, Q, Omega):
        """tau_d(Q, Omega)."""
        k = self._s * self.KQ
        if self._short_way:
            k = k * _sign_nonnegative(Q[0])
        return k * quat_vector(Q) - self.KOmega * Omega
