"""Integral action in the attitude trackers (4.6)/(4.8) for a constant body torque, with
its own bound (issue 22, item 1).

A constant torque the controller does not model (a centre-of-mass offset: the thrust line
misses the mass centre, ``delta = u1 r_cm x e3`` in the body frame,
:mod:`se3drake.blocks.environment.com_offset`) enters the error dynamics (4.7) as

    dRt/dt = Rt S(Omegat),    J dOmegat/dt + Omegat x J Omegat = tau_d(Rt, Omegat) + delta

and (I, 0) is no longer an equilibrium: the stabilizer settles where its spring supplies
``delta``, an attitude offset (and the position offset the tilted thrust brings).  The
stabilizers of this package are all of the form ``tau_d = -k e(Rt) - K_Omega Omegat`` with
``e`` the gradient of an attitude potential, ``dPsi/dt = Omegat . e``:

=================  =======================  ==========================  ============
stabilizer         e                        Psi                         peak of e_j
=================  =======================  ==========================  ============
(5.3) ModifiedTrace  S^-1(A Rt - Rt^T A)    sum a_i (1 - e_i . Rt e_i)  A - a_j
Wen's QuaternionPD nu(Qt) (short way: sgn)  2 (1 - eta) (2 (1 - |eta|))  1
Lee's geometric    S^-1(Rt - Rt^T) / 2      tr(I - Rt) / 2              1
Section 6.1 Euler  Y^-T (Phi - Phibar)      |Phi - Phibar|^2 / 2        pi (at Y = I)
=================  =======================  ==========================  ============

(``k`` is K_R, K_Q, k_R, K3.)  The peak ``ebar_j`` of ``|e_j|`` over the rotations is
reached at a quarter (half, for quaternions) turn about body axis j, so ``k ebar_j`` is the
largest restoring torque the stabilizer has about that axis.  Section 6.1's Euler-angle
controller fits the same frame with ``Omegat = Omega - Omegabar``
(:mod:`se3drake.blocks.control.euler_attitude`: ``J dOmegat/dt = -K3 e - K4 Omegat + delta``),
but its e depends on Phi and Phibar, not only on their difference, and is not bounded
near theta = +-pi/2: its argument below is local about hover, and its ebar is pi, the
value at Y = I.

The law
-------
The tracker's torque gets the integral term ``tau_I = -sigma(zeta)`` beside tau_d, with the
state zeta (3, N m, zero at the start)::

    sigma_j(zeta) = MI_j tanh(zeta_j / MI_j)                 |tau_I,j| < MI_j, every state
    dzeta/dt      = KI (Omegat + c e) - lambda ell(zeta)
    ell_j(zeta)   = max(zeta_j - ZL_j, 0)^2 - max(-zeta_j - ZL_j, 0)^2,   ZL = 2 MI
    lambda_j      = KI c ebar_j / MI_j^2

Near the target ``dzeta/dt ~ KI (dtheta/dt + c (e/theta) theta)``: zeta is KI times the
attitude error plus c times its integral.

The bound (for every state)
---------------------------
``|tau_I,j| = MI_j |tanh(zeta_j / MI_j)| < MI_j`` whatever zeta (a wound-up integrator
included), so the tracker's torque (4.6)/(4.8) differs from the torque without the
integral by less than MI per body axis (less than |MI| in norm): the **torque margin** an
actuator must keep is MI per axis above what the tracker needs without it.  The
conditions of Theorems 4.3.1/4.3.4 on the *translational* stage are untouched (the
integral lives in the attitude stage; u1 = |T_d| is unchanged), and the stabilizer's own
condition (iv)/(iv)' is not changed either: tau_d is the same law.  Checked at construction:
``KI > 0``, ``c > 0``, ``MI_j > 0`` and

    MI_j < k ebar_j      (the integral's authority below the stabilizer's largest restoring
                          torque about axis j)

so that for every frozen integrator state the attitude error has an equilibrium (a
wound-up integrator tilts the body, it cannot spin it); and, in the tracker's system
with the controller's J, that the linearisation (below) is stable.

The anti-windup rule
--------------------
The leak is zero for ``|zeta_j| <= ZL_j = 2 MI_j`` (there the law is a pure integrator, so
a held torque leaves no offset) and grows quadratically past it.  Where
``|zeta_j| > ZL_j + MI_j sqrt(1 + |Omegat_j| / (c ebar_j))`` it beats the integrand
(``|KI (Omegat_j + c e_j)| <= KI (|Omegat_j| + c ebar_j)``), so dzeta_j/dt has the sign of
``-zeta_j``: with rate errors below ``c ebar_j`` the integrator cannot wind up past
``ZL + sqrt(2) MI`` (:meth:`AttitudeIntegral.windup_bound`), however long the stage stays
saturated.  The leak is C^1, enough for Linearize.

What it holds
-------------
An equilibrium with zero error has ``sigma(zeta*) = delta``, ``zeta* = MI atanh(delta/MI)``,
with no leak iff ``|zeta*_j| <= ZL_j``:

    |delta_j| <= MI_j tanh(2) = 0.964 MI_j          (:meth:`AttitudeIntegral.holding_limit`)

is held at Rt = I, Omegat = 0: no attitude offset.

Convergence (local, with an estimate of the region)
---------------------------------------------------
With ``phi = sigma(zeta) - delta`` and no leak (``|zeta_j| <= ZL_j``, or where the leak
only helps, below), the function (Goodarzi, Lee and Leok's integral term for Lee's
tracker, here with a saturated output)

    V = k Psi(Rt) + Omegat . J Omegat / 2 + c Omegat . J e
        + (1/KI) sum_j int_{zeta*_j}^{zeta_j} (sigma_j(s) - delta_j) ds

has ``dV/dt = -K_Omega |Omegat|^2 - c k |e|^2 - c K_Omega Omegat . e
- c (Omegat x J Omegat) . e + c Omegat . J de/dt``: the integral's terms cancel
(``-Omegat . phi`` from the rigid body, ``phi . (Omegat + c e)`` from the integrator,
``-c phi . e`` from the cross term), which is why the integrand is ``Omegat + c e``.  With
``|de/dt| <= L |Omegat|`` the rest is negative definite in (Omegat, e) for ``c`` small on
every sublevel set with bounded Omegat (the cubic term ``(Omegat x J Omegat) . e`` is why the
result is local, not almost global), V is positive definite near (I, 0, zeta*) and
radially unbounded in zeta (``|delta_j| < MI_j``); LaSalle gives Omegat -> 0, e -> 0 (Rt -> I
in a sublevel set that excludes the other critical points of Psi) and then
``J dOmegat/dt = -phi`` gives zeta -> zeta*.  The leak adds ``-(lambda/KI) phi . ell(zeta)``,
``<= 0`` when ``|delta_j| <= sigma_j(ZL_j)``: the holding limit.

Linearisation (at the equilibrium)
----------------------------------
With ``e = Kbar theta + O(theta^2)`` (the stabilizer's ``linear_gains`` K = k Kbar) and
``S = diag(1 - (delta/MI)^2)``::

    J theta'' = -K theta - K_Omega theta' - S zeta~,   zeta~' = KI (theta' + (c/k) K theta)

per axis (diagonal J) ``J s^3 + K_Omega s^2 + (K + s_j KI) s + s_j KI c K / k``, stable iff
``K_Omega (K + s_j KI) > J s_j KI c K / k`` (Routh-Hurwitz): the condition on c.
"""

from dataclasses import dataclass, field

import numpy as np

from se3drake.blocks.control.integral_saturation import _ramp
from se3drake.core.checks import per_axis

#: ZL / MI: the leak starts where |sigma| = MI tanh(2) (module doc).
LEAK_START = 2.0


@dataclass
class AttitudeIntegral:
    """The integral term of an attitude tracker (module doc); the ``integral`` key of
    ``!ModifiedTrace``, ``!QuaternionPD``, ``!LeeGeometric`` and ``!EulerTracker`` (None: no
    integral, the tracker as before, bit for bit).  Defaults: sized for the thesis's vehicle
    (Section 5.4.1's gains, J = 1.2416 I): integral pole near -0.8 1/s.

    Attributes:
        KI: integral gain K_I > 0 (N m / rad): near the target dzeta/dt =
            KI (dtheta/dt + c e).
        MI: integral authority MI_j > 0 (N m), one per body axis (or one number): the
            integral torque stays below it for every state; a constant torque up to
            MI tanh(2) is held with no attitude offset; MI_j < k ebar_j.
        c: weight c > 0 (1/s) of the attitude error in the integrand (module doc; the
            tracker checks the linearised loop's stability with its J).
    """
    KI: float = 100.0
    MI: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    c: float = 2.0

    #: the tracker's continuous state: zeta, one per body axis.
    integral_states = 3
    #: what each entry of zeta is (the stability report's and messages' label).
    state_labels = ("zeta_I[0]", "zeta_I[1]", "zeta_I[2]")

    def check(self, owner="AttitudeIntegral", gain=None, peaks=None):
        """Raise ValueError naming ``owner`` and the violated condition (module doc):
        ``KI > 0``, ``c > 0``, ``MI_j > 0`` and, given the stabilizer's ``gain`` k and
        error ``peaks`` ebar, ``MI_j < k ebar_j``.  Returns self."""
        where = f"{owner}.integral"
        for name in ("KI", "c"):
            v = getattr(self, name)
            try:
                ok = np.isfinite(float(v)) and float(v) > 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"{where}.{name} must be a finite number > 0, got {v!r}")
        MI = per_axis(f"{where}.MI", self.MI)
        if np.any(MI <= 0):
            raise ValueError(f"{where}.MI must be > 0 on every axis, got {MI.tolist()}")
        ebar = np.ones(3) if peaks is None else np.asarray(peaks, dtype=float)
        if gain is not None:
            for j in range(3):
                if not MI[j] < gain * ebar[j]:
                    raise ValueError(
                        f"{where}: condition MIj < k ebar_j fails on axis j={j + 1}: "
                        f"MI{j + 1} = {MI[j]:g} N m, the stabilizer's largest restoring "
                        f"torque about body axis {j + 1} is k ebar_{j + 1} = "
                        f"{gain * ebar[j]:g} N m (a wound-up integral would turn the body "
                        "past where the stabilizer can hold it)")
        self._MI, self._ebar = MI, ebar
        self._lam = float(self.KI) * float(self.c) * ebar / (MI * MI)
        return self

    # -- the design's numbers --------------------------------------------------------
    def holding_limit(self):
        """The constant body torque (N m, per axis) held with no offset: MI tanh(2)."""
        return self._MI * np.tanh(LEAK_START)

    def windup_bound(self, rate_error=None):
        """ZL + MI sqrt(1 + |Omegat_j| / (c ebar_j)) per axis (module doc); with
        ``rate_error`` None, |Omegat_j| = c ebar_j: ZL + sqrt(2) MI."""
        w = (float(self.c) * self._ebar if rate_error is None
             else np.abs(np.asarray(rate_error, dtype=float)))
        return self._MI * (LEAK_START + np.sqrt(1.0 + w / (float(self.c) * self._ebar)))

    def equilibrium_integral(self, delta):
        """zeta* = MI atanh(delta / MI) holding the constant body torque ``delta`` at zero
        error; ValueError naming the axis past the holding limit."""
        d = np.asarray(delta, dtype=float).reshape(3)
        lim = self.holding_limit()
        for j in range(3):
            if not abs(d[j]) <= lim[j]:
                raise ValueError(
                    f"the attitude integral: a constant torque of {d[j]:.6g} N m about body "
                    f"axis {j + 1} exceeds what it holds with no offset, MI tanh(2) = "
                    f"{lim[j]:.6g} N m (raise integral.MI)")
        return self._MI * np.arctanh(d / self._MI)

    def linear_matrix(self, J, K, KOmega, gain, delta=(0.0, 0.0, 0.0)):
        """The 9x9 matrix of the linearised error dynamics in (theta, theta', zeta~)
        (module doc), ``K``, ``KOmega``: the stabilizer's ``linear_gains``; ``gain``: k."""
        J = np.asarray(J, dtype=float)
        Jinv = np.linalg.inv(J)
        d = np.asarray(delta, dtype=float).reshape(3)
        S = np.diag(1.0 - (d / self._MI) ** 2)
        D = np.asarray(KOmega, dtype=float) * np.eye(3)
        A = np.zeros((9, 9))
        A[0:3, 3:6] = np.eye(3)
        A[3:6, 0:3] = -Jinv @ K
        A[3:6, 3:6] = -Jinv @ D
        A[3:6, 6:9] = -Jinv @ S
        A[6:9, 0:3] = float(self.KI) * float(self.c) / float(gain) * np.asarray(K, float)
        A[6:9, 3:6] = float(self.KI) * np.eye(3)
        return A

    def check_linear(self, owner, J, K, KOmega, gain):
        """ValueError naming ``owner`` when the linearised error dynamics with the integral
        (at delta = 0) are not stable: c too large for K_Omega.  Returns self."""
        lam = np.linalg.eigvals(self.linear_matrix(J, K, KOmega, gain))
        worst = float(np.max(lam.real))
        if not worst < 0.0:
            raise ValueError(
                f"{owner}.integral: the linearised attitude error with the integral is "
                f"unstable (an eigenvalue with real part {worst:.4g}): the condition "
                f"K_Omega (K + KI) > J KI c K / k fails; lower integral.c = {self.c:g} or "
                f"integral.KI = {self.KI:g}, or raise K_Omega")
        return self

    # -- the law (any scalar type) ------------------------------------------------------
    def torque(self, zeta):
        """tau_I = -sigma(zeta) = -MI tanh(zeta / MI) (3)."""
        MI = self._MI
        return -MI * np.tanh(zeta / MI)

    def rate(self, Omegat, e, zeta):
        """dzeta/dt = KI (Omegat + c e) - lambda ell(zeta) (module doc)."""
        ZL = LEAK_START * self._MI
        up, down = _ramp(zeta - ZL), _ramp(-zeta - ZL)
        return float(self.KI) * (Omegat + float(self.c) * e) - self._lam * (up * up - down * down)
