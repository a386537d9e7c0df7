"""The geometric tracking controller of Lee, Leok and McClamroch (CDC 2010), as an inner stage.

T. Lee, M. Leok, N. H. McClamroch, "Geometric tracking control of a quadrotor
UAV on SE(3)", CDC 2010.  Same frame and model as the thesis (z down,
``m dv/dt = m g e3 - f R e3``).  Given the commanded attitude ``R_c`` with its
angular velocity and acceleration (here the extraction's ``R_d``, ``Omega_d``,
``dOmega_d/dt``, all exact) and the desired thrust vector ``T_d``:

    f   = -T_d . R e3                                              (Lee eq. 15)
    e_R = (R_c^T R - R^T R_c)^v / 2,   e_Omega = Omega - R^T R_c Omega_c   (Lee eqs. 10-11)
    M   = -k_R e_R - k_Omega e_Omega + Omega x J Omega
          - J (S(Omega) R^T R_c Omega_c - R^T R_c dOmega_c/dt)      (Lee eq. 16)

Two differences from the thesis's feedback (4.6): the thrust is the projection of
T_d on the current body axis instead of |T_d|, and the torque lacks the term
``-Omegat x J Omegat`` (the feed-forward terms coincide, because
``S(Omegat) Rt^T Omega_d = S(Omega) Rt^T Omega_d``).  Its attitude error obeys
``J dOmegat/dt = -k_R e_R - k_Omega Omegat``.

The thrust law is declared (``thrust_law``, a
:class:`~se3drake.blocks.control.attitude_stabilizer.ProjectedThrust`) and :func:`~se3drake.loops.position_loop.build_position_loop`
gives it to the translational stage, so the ``Omega_d``, ``dOmega_d/dt`` this tracker
receives are the derivatives of R_d along *its* closed loop, whose acceleration is
``g e3 - f R e3 / m`` (Remark 4.3.2 with u1 = f instead of |T_d|).
"""

import warnings
from dataclasses import dataclass, fields
from typing import Optional

import numpy as np

from se3drake.blocks.control.attitude_integral import AttitudeIntegral
from se3drake.blocks.control.attitude_stabilizer import PROJECTED_THRUST


#: the deprecated spelling of a gain -> its field (one spelling across the trackers).
_ALIASES = {"kR": "KR", "kOmega": "KOmega"}


@dataclass
class LeeGeometric:
    """Lee-Leok-McClamroch attitude tracking with projected thrust.

    Attributes:
        KR: attitude gain k_R > 0 (N m).
        KOmega: rate gain k_Omega > 0 (N m s).
        kR, kOmega: deprecated spellings of ``KR``, ``KOmega`` (Python and YAML), copied
            into them (a ValueError when both are given with different values).
        integral: None (default: no integral action), or an
            :class:`~se3drake.blocks.control.attitude_integral.AttitudeIntegral`: M gets
            ``-sigma(zeta)``, ``dzeta/dt = KI (e_Omega + c e_R) - leak`` (Goodarzi, Lee and
            Leok's integral term, with a bounded output).
    """
    KR: float = 200.0
    KOmega: float = 8.0
    kR: Optional[float] = None
    kOmega: Optional[float] = None
    integral: Optional[AttitudeIntegral] = None

    representation = "rotation_matrix"
    #: f = -T_d . R e3 (Lee eq. 15).
    thrust_law = PROJECTED_THRUST

    def __post_init__(self):
        self._resolve_aliases()

    def _resolve_aliases(self):
        """Copy a deprecated ``kR`` / ``kOmega`` into ``KR`` / ``KOmega`` (then None).
        A YAML file sets the fields after construction, so :meth:`check` calls this too;
        a new-spelling value still at its default counts as not given."""
        defaults = {f.name: f.default for f in fields(self)}
        for old, new in _ALIASES.items():
            value = getattr(self, old)
            if value is None:
                continue
            given = getattr(self, new)
            if given != defaults[new] and given != value:
                raise ValueError(f"LeeGeometric: {old} (deprecated) and {new} are both "
                                 f"given, with different values ({old}={value!r}, "
                                 f"{new}={given!r}); give {new} only")
            warnings.warn(f"LeeGeometric: {old} is deprecated, write {new}",
                          DeprecationWarning, stacklevel=4)
            setattr(self, new, value)
            setattr(self, old, None)

    def check(self):
        self._resolve_aliases()
        if not (self.KR > 0 and self.KOmega > 0):
            raise ValueError(f"LeeGeometric needs k_R > 0 and k_Omega > 0, got KR={self.KR}, "
                             f"KOmega={self.KOmega}")
        if self.integral is not None:
            self.integral.check("LeeGeometric", self.error_gain(), self.error_peaks())
        return self

    def error_gain(self):
        """k of M = -k_R e_R - k_Omega e_Omega + ...: k_R."""
        return float(self.KR)

    def error_peaks(self):
        """ebar_j = 1 (|e_R| <= 1)."""
        return np.ones(3)

    def error_vector(self, Rt):
        """e_R = S^-1(Rt - Rt^T) / 2 (Lee eq. 10), the gradient of tr(I - Rt) / 2."""
        E = 0.5 * (Rt - Rt.T)
        return np.array([E[2, 1], E[0, 2], E[1, 0]])

    def linear_gains(self):
        """(K, K_Omega) of J dOmegat/dt = -k_R e_R - k_Omega Omegat linearised
        (e_R = theta + O(theta^2)): K = k_R I."""
        return self.KR * np.eye(3), self.KOmega

    def control(self, reference, R, Omega, J, integral=None):
        """(f, M) of Lee eqs. (15)-(16) from the reference (u1, R_d, Omega_d, dOmega_d/dt);
        ``integral``: the state zeta of :attr:`integral` (M gets ``-sigma(zeta)``) or None."""
        u1, Rd, Wd, Wd1 = reference
        # T_d = -u1 R_d e3 (identity (i) of (4.4)), so f = -T_d . R e3 = u1 (R_d e3 . R e3).
        f = self.thrust_law.value(-u1 * Rd[:, 2], R[:, 2])
        Rt = Rd.T @ R
        E = 0.5 * (Rt - Rt.T)
        eR = np.array([E[2, 1], E[0, 2], E[1, 0]])
        RtT_Wd = Rt.T @ Wd
        eW = Omega - RtT_Wd
        M = (-self.KR * eR - self.KOmega * eW + np.cross(Omega, J @ Omega)
             - J @ (np.cross(Omega, RtT_Wd) - Rt.T @ Wd1))
        if integral is not None:
            M = M + self.integral.torque(integral)
        return f, M
