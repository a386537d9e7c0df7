"""The complementary filter on SO(3) of thesis (4.9) (Mahony, Hamel and Pflimlin 2008).

R. Mahony, T. Hamel, J.-M. Pflimlin, "Nonlinear complementary filters on the
special orthogonal group", IEEE TAC 53(5), 2008 (thesis reference [16]).
Measurements: ``R_y ~ R`` (reconstructed from two inertial directions) and the
rate gyro ``Omega_y = Omega + b`` (body frame, unknown constant bias b).

Two of their filters with bias correction are implemented (``form``):

* ``direct`` (default; Mahony et al. Section IV-A, their Theorem 4.1, which the
  thesis cites)::

      dR_hat/dt = S(R_y (Omega_y - b_hat) + k_P R_hat omega) R_hat
      db_hat/dt = -k_I omega,     omega = vex(P_a(R_tilde)),  R_tilde = R_hat^T R_y
      Omega_hat = Omega_y - b_hat

  This is what the transcript of (4.9) prints once its hats are restored:
  ``dR/dt = S(Ry(Omegay - b) + Kp R omega) R``, ``omega = S^-1(R^-1 Ry - (R^-1 Ry)^-1)/2``
  (= ``vex(P_a(R_hat^T R_y))``, ``P_a(M) = (M - M^T)/2``), ``db/dt = -K_I omega``.
  The only difference from Mahony et al. is notation (they write ``(.)_x`` for S
  and ``vex`` for S^-1).
* ``passive`` (Mahony et al. Section IV-B, with bias correction; they recommend it when
  R_y is noisy, because the noisy R_y does not multiply the gyro signal)::

      dR_hat/dt = R_hat S(Omega_y - b_hat + k_P omega)

Both agree with exact measurements on ``R_tilde = I``.  Linearised at
``(R_tilde, b_tilde) = (I, 0)`` with exact measurements, ``R_tilde = exp(S(e))``
and ``b_tilde = b - b_hat`` obey per axis (up to a skew coupling ``e x Omega``
that does no work)::

    de/dt = -k_P e - b_tilde,    db_tilde/dt = k_I e,    poles of s^2 + k_P s + k_I

(:meth:`ComplementaryFilter.error_poles`).

Staying on SO(3): as in the plant (``vehicle_plant``), a stabilising term
``-(k/2) R_hat (R_hat^T R_hat - I)`` and, for float systems run by a Simulator,
a per-step projection onto SO(3); the outputs report ``R_hat`` after one Newton
step of the projection (:func:`~se3drake.blocks.vehicle.vehicle_plant.attitude_on_manifold`).

.. pydrake_system::

    name: ComplementaryFilter
    input_ports:
    - attitude_measurement
    - gyro_measurement
    output_ports:
    - attitude_estimate
    - filter_state
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import BasicVector_, LeafSystem_

from se3drake.core._system import symbolic_quiet, template_system
from se3drake.core.geometry import check_rotation, euler_to_rotation, hat, project_to_so3


_I3 = np.eye(3)


FORMS = ("direct", "passive")


def innovation(R_hat, R_y):
    """omega = vex(P_a(R_hat^T R_y)) (any scalar type)."""
    M = R_hat.T @ R_y
    return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


@dataclass
class ComplementaryFilter:
    """Gains and initial estimate of the complementary filter (4.9).

    Attributes:
        kP: proportional gain k_P > 0 (1/s): the crossover frequency between the
            attitude measurement (below) and the integrated gyro (above).
        kI: integral (bias) gain k_I > 0 (1/s^2).
        form: ``direct`` (thesis (4.9), Mahony et al. Thm 4.1) or ``passive`` (their IV-B).
        initial_perturbation: ZYX Euler angles (phi, theta, psi) of R_rho;
            R_hat(0) = R(0) R_rho (Section 5.4.3).
        initial_bias: b_hat(0) (rad/s).
        k_manifold: rate (1/s) of the SO(3) stabilising term.

    Defaults: k_P = 2, k_I = 1, a double pole of the estimation error at -1 rad/s
    (critically damped), a decade below the attitude loop's natural frequency
    sqrt(K_R / J) = 12.7 rad/s of Section 5.4.1, so the inner loop sees the
    gyro at its own bandwidth and the filter corrects slowly.
    """
    kP: float = 2.0
    kI: float = 1.0
    form: str = "direct"
    initial_perturbation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    initial_bias: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    k_manifold: float = 10.0

    def check(self):
        """Raise ValueError unless k_P, k_I > 0 (Mahony et al. Thm 4.1) and the rest fits."""
        if not (np.isfinite(self.kP) and np.isfinite(self.kI) and self.kP > 0 and self.kI > 0):
            raise ValueError(f"ComplementaryFilter: (4.9) needs K_p > 0 and K_I > 0, got "
                             f"kP={self.kP}, kI={self.kI}")
        if self.form not in FORMS:
            raise ValueError(f"ComplementaryFilter.form must be one of {FORMS}, got "
                             f"{self.form!r}")
        for name in ("initial_perturbation", "initial_bias"):
            a = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if a.size != 3 or not np.all(np.isfinite(a)):
                raise ValueError(f"ComplementaryFilter.{name} must be 3 finite numbers, got "
                                 f"{getattr(self, name)!r}")
        if not self.k_manifold >= 0:
            raise ValueError(f"ComplementaryFilter.k_manifold must be >= 0, got "
                             f"{self.k_manifold}")
        return self

    def error_poles(self):
        """Poles of the linearised estimation error (each axis): roots of s^2 + k_P s + k_I."""
        return np.roots([1.0, self.kP, self.kI])

    def initial_estimate(self, R0):
        """(R_hat(0), b_hat(0)) = (R(0) R_rho, initial_bias)."""
        R0 = check_rotation(R0, "ComplementaryFilter initial attitude")
        Rrho = euler_to_rotation(np.asarray(self.initial_perturbation, dtype=float))
        return project_to_so3(R0 @ Rrho), np.asarray(self.initial_bias, dtype=float)

    def derivatives(self, R_hat, b_hat, R_y, Omega_y):
        """(dR_hat/dt (3x3), db_hat/dt) of (4.9) with the SO(3) stabilising term."""
        w = innovation(R_hat, R_y)
        Wc = Omega_y - b_hat
        if self.form == "direct":
            dR = hat(R_y @ Wc + self.kP * (R_hat @ w)) @ R_hat
        else:
            dR = R_hat @ hat(Wc + self.kP * w)
        dR = dR - (0.5 * self.k_manifold) * (R_hat @ (R_hat.T @ R_hat - _I3))
        return dR, -self.kI * w


@dataclass
class MeasuredState:
    """No estimator: the stages read the raw measurements (R_y, Omega_y) as they are
    (the disturbed runs of Section 5.4.1, Figures 5.3-5.4)."""


@template_system("ComplementaryFilterSystem_")
def ComplementaryFilterSystem_(T):

    class Impl(LeafSystem_[T]):
        """The complementary filter (4.9) as a LeafSystem.

        State (12): R_hat row-major, b_hat.  Inputs: ``attitude_measurement`` R_y (9,
        row-major), ``gyro_measurement`` Omega_y (3).  Outputs ``attitude_estimate``
        (R_hat, Omega_hat = Omega_y - b_hat), laid out as the plant's
        ``rotational_state``, and ``filter_state`` (R_hat, b_hat).
        """

        def _construct(self, law=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.law = (ComplementaryFilter() if law is None else law).check()
            default = np.concatenate([_I3.reshape(9), np.zeros(3)])
            self.DeclareContinuousState(BasicVector_[T](default))
            self.ry_port = self.DeclareVectorInputPort("attitude_measurement", 9)
            self.wy_port = self.DeclareVectorInputPort("gyro_measurement", 3)
            xc = {self.xc_ticket()}
            self.DeclareVectorOutputPort(
                "attitude_estimate", 12, self._calc_estimate,
                prerequisites_of_calc={self.xc_ticket(), self.wy_port.ticket()})
            self.DeclareVectorOutputPort("filter_state", 12, self._calc_state,
                                         prerequisites_of_calc=xc)
            if T == float:
                self.DeclarePerStepUnrestrictedUpdateEvent(self._project)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, converter=converter)

        def set_estimate(self, context, R_hat, b_hat=(0.0, 0.0, 0.0)):
            """Set (R_hat, b_hat) in the filter's context (R_hat checked)."""
            R = check_rotation(R_hat, "ComplementaryFilter R_hat")
            b = np.asarray(b_hat, dtype=float).reshape(3)
            context.SetContinuousState(np.concatenate([R.reshape(9), b]))

        @symbolic_quiet(T)
        def DoCalcTimeDerivatives(self, context, derivatives):
            s = context.get_continuous_state_vector().CopyToVector()
            Ry = self.ry_port.Eval(context).reshape(3, 3)
            Wy = self.wy_port.Eval(context)
            dR, db = self.law.derivatives(s[0:9].reshape(3, 3), s[9:12], Ry, Wy)
            derivatives.get_mutable_vector().SetFromVector(np.concatenate([dR.reshape(9), db]))

        def _R_hat(self, s):
            M = s[0:9].reshape(3, 3)
            return (M @ (3.0 * _I3 - M.T @ M) * 0.5).reshape(9)

        @symbolic_quiet(T)
        def _calc_estimate(self, context, output):
            s = context.get_continuous_state_vector().CopyToVector()
            Wy = self.wy_port.Eval(context)
            output.SetFromVector(np.concatenate([self._R_hat(s), Wy - s[9:12]]))

        @symbolic_quiet(T)
        def _calc_state(self, context, output):
            s = context.get_continuous_state_vector().CopyToVector()
            output.SetFromVector(np.concatenate([self._R_hat(s), s[9:12]]))

        def manifold_projections(self):
            """[(offset, kind)]: R_hat is put back on SO(3) after each step."""
            return [(0, "so3")]

        @symbolic_quiet(T)
        def _project(self, context, state):
            xc = state.get_mutable_continuous_state().get_mutable_vector()
            s = xc.CopyToVector()
            s[0:9] = project_to_so3(s[0:9].reshape(3, 3)).reshape(9)
            xc.SetFromVector(s)

    return Impl


ComplementaryFilterSystem = ComplementaryFilterSystem_[None]
