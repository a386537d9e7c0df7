"""Formation and consensus of thrust-propelled vehicles: the two-stage design of Chapter 4
with a bounded point-mass *formation* law as its first stage.

The thesis names formation and consensus control on SE(3) as future work (Chapter 7).
Theorem 4.3.1 asks of the first stage a point-mass feedback ``T_d`` that is bounded with
``inf |T_d| > 0`` (i), stabilises the point mass (ii) and keeps it bounded under a
vanishing thrust error (iii); the second stage is any almost-globally stabilising attitude
tracker fed with the *exact* derivatives of ``T_d`` along the closed loop (Remarks 4.3.2,
4.3.5).  Here each vehicle's first stage is the nested saturation (5.1) acting on sums of
relative errors over a communication graph; each vehicle keeps its own attitude
extraction and tracker (:mod:`se3drake.blocks.control.systems`) unchanged.

Graph
-----
N vehicles; an edge ``(i, j, a_ij)`` means "vehicle i listens to vehicle j" with weight
``a_ij > 0`` (directed: an undirected link is the two edges (i, j) and (j, i)).  The
Laplacian is ``L_ii = sum_j a_ij``, ``L_ij = -a_ij``; the pinning gains ``b_i >= 0``
(``B = diag(b)``) say which vehicles see the reference.  Leader-follower: ``b_0 > 0``
and ``b_i = 0`` otherwise.  Leaderless consensus with a rendezvous point: every vehicle
is pinned with a small ``kappa`` (``B = kappa I``), so ``L + kappa I`` is nonsingular;
pure consensus (``B = 0``) has the eigenvalue 0 (a double pole at 0: the team drifts
with its mean velocity) and is refused (:meth:`Graph.check`: no vehicle pinned).

:meth:`Graph.check` requires every vehicle to be reachable from the pinned set along the
information flow (j -> i for an edge "i listens to j"): a directed spanning forest rooted
at pinned vehicles.  For nonnegative weights that is exactly the condition for
``L + B`` to be a nonsingular M-matrix, whose eigenvalues then all have positive real
parts (Z. Qu, *Cooperative Control of Dynamical Systems*, Springer 2009, Ch. 4; the
pinning form of Ren and Beard's spanning-tree condition).

The law
-------
With offsets ``p_i`` (the formation's shape) and a reference ``x_d(t)`` (a constant
point, or a reference jet with its velocity ``v_d``, acceleration ``a_d``, jerk ``j_d``
and snap ``s_d``, :mod:`se3drake.blocks.reference.analytic`), vehicle i's errors are::

    e_i  = sum_j a_ij ((x_i - x_j) - (p_i - p_j)) + b_i (x_i - (x_d + p_i))
    ev_i = sum_j a_ij ( v_i - v_j )                + b_i (v_i - v_d)

and its thrust vector is (5.1) of those errors with the reference acceleration fed
forward::

    T_d,i = -m_i ( g e3 - a_d + sigma2( K2 ev_i + sigma1( K1 e_i + (K1/K2) ev_i ) ) )

**Feed-forward choice: c_i = a_d for every vehicle.**  Writing ``xi_i = x_i - x_d - p_i``
and ``eta_i = v_i - v_d`` (the tracking errors), ``e = (L + B) xi`` and
``ev = (L + B) eta`` (per axis), and along the point-mass loop ``m_i dv_i/dt = m_i g e3
+ T_d,i``::

    d eta_i / dt = -sigma2( K2 ev_i + sigma1( K1 e_i + (K1/K2) ev_i ) )

whatever the reference: the reference leaves the error dynamics entirely.  The
alternative ``c_i = (b_i a_d + sum_j a_ij a_j) / (b_i + sum_j a_ij)`` (the neighbours'
*actual* accelerations) would make T_d,i depend on a_j, hence on T_d,j through the thrust
the neighbour applies: an algebraic loop around every cycle of the graph, and no longer
a bounded law of the states.  The price of ``a_d`` is that every vehicle knows the
reference's acceleration, jerk and snap (a broadcast function of time, typically
on board); only pinned vehicles use x_d and v_d.  Without a reference, ``x_d`` is the
law's ``reference_point`` and ``v_d = a_d = j_d = s_d = 0`` (the regulation form's
operations, as in :mod:`se3drake.blocks.control.nested_saturation`).

Conditions checked at construction (:meth:`FormationLaw.check`, ValueError naming the
field)
    * Section 5.1: ``M1j < M2j / 2`` per axis, positive gains and levels;
    * Theorem 4.3.1 (i): the third component
      ``T_d3,i = -m_i (g - a_d3 + sigma23) <= -m_i (g - M23 - max |a_d3|) < 0``, so
      ``g - M23 - max |a_d3| > 0`` (``max_reference_acceleration``, 0 for a point:
      ``M23 < g``) gives ``inf |T_d,i| >= m_i (g - M23 - max |a_d3|) > 0`` and
      ``sup |T_d,i| <= m_i (|g e3| + max |a_d| + |M2|) < inf``, *whatever the graph and the
      errors* (the saturations bound them);
    * the graph (:meth:`Graph.check`) and the linear stability below.

Linearisation (derivation)
    At the formation (``xi = eta = 0``) ``sigma(s) = s + O(s^3)``, so per axis
    ``d eta/dt = -K2 (L+B) eta - K1 (L+B) xi - (K1/K2) (L+B) eta``, i.e.::

        xi'' = -(L + B) (kp xi + kd xi'),     kp = K1,  kd = K2 + K1/K2

    (in the error coordinates ``e = (L+B) xi`` the same: ``e'' = -(L+B)(kp e + kd e')``).
    Triangularising ``L + B = V (Lambda + N) V^-1`` (Schur or Jordan), the spectrum is
    the union over the eigenvalues lambda of ``L + B`` of the roots of::

        s^2 + kd lambda s + kp lambda = 0.

    For one vehicle with ``b = 1`` this is (5.1)'s ``s^2 + (K2 + K1/K2) s + K1``.  With
    complex coefficients ``s^2 + (a1 + i b1) s + (a0 + i b0)`` is Hurwitz iff ``a1 > 0``
    and ``a1^2 a0 + a1 b1 b0 - b0^2 > 0`` (the Routh-Hurwitz test for complex
    polynomials, Frank 1946).  With ``lambda = a + i b``: ``a1 = kd a``, ``b1 = kd b``,
    ``a0 = kp a``, ``b0 = kp b``, and the second condition is
    ``kp (kd^2 a |lambda|^2 - kp b^2) > 0``::

        Re(lambda) > 0   and   kd^2 / kp > Im(lambda)^2 / (Re(lambda) |lambda|^2)

    (the second is void for real lambda).  This is the necessary and sufficient
    condition of W. Ren, "On consensus algorithms for double-integrator dynamics", IEEE
    TAC 53(6):1503-1509, 2008, for ``u = -sum a_ij[(r_i - r_j) + gamma (v_i - v_j)]``
    (here per axis ``gamma = kd/kp`` after scaling time), in the closed form derived above
    (derived here, not transcribed from the paper; ``tests/test_formation.py`` checks it
    against the roots).  :meth:`FormationLaw.check` raises naming the failing eigenvalue
    and axis; :func:`predicted_poles` gives the roots.

What is proven and what is not
    * Linear (proven, Ren 2008 and the derivation above): the point-mass formation's
      linearisation is Hurwitz iff the check passes, so the formation is locally
      exponentially stable for the point masses; with exact feed-forward each vehicle's
      attitude error obeys (4.7) alone (it does not see the others), and the whole
      loop's linearisation is the union of the formation's poles and every vehicle's
      attitude error poles (``tests/test_formation.py`` checks this on Drake's
      ``Linearize``).  So the vehicles' formation is locally exponentially stable.
    * Global, a unit-weight leader-follower *tree* (the root pinned with ``b = 1`` and
      listening to nobody, every other vehicle unpinned and listening to exactly one
      vehicle, its parent, with weight 1): the root's error obeys (5.1) exactly (Teel
      [29]: GAS), and the relative error ``zeta_i = xi_i - xi_parent`` of a follower
      obeys (5.1) driven by the parent's error acceleration ``-xi_parent''`` (bounded by
      M2, and -> 0 by induction down the tree) plus its own vanishing thrust error.  No
      finite escape (bounded accelerations), so once the drive is below the epsilon of
      condition (iii) the solution stays bounded, and a bounded solution of a GAS system
      under a vanishing drive converges (the cascade argument, P. Seibert and
      R. Suarez, Systems & Control Letters 14:347-352, 1990; the same structure as the
      thesis's use of (iii) for the attitude error).  With each vehicle's almost-global
      attitude tracker this gives almost-global convergence of the tree formation by the
      argument of Theorem 4.3.1 applied level by level.  This argument is ours, sketched
      here and exercised by simulation, not machine-checked.
    * Everything else (cycles, several neighbours, weights other than 1, pinned
      followers, leaderless consensus with kappa): only the local result.  Nested
      saturations of *sums* of relative errors are not covered by (5.1)'s proof, and we
      know of no global result for them on directed graphs; the bounds of condition (i)
      hold regardless.

The exact jets (Remarks 4.3.2, 4.3.5, for all vehicles at once)
    ``T_d,i`` depends on the neighbours' states, so its time derivatives along the
    closed loop depend on the neighbours' accelerations and jerks, which depend on their
    own T_d jets through the thrust their trackers apply.  :meth:`FormationLaw.jets`
    evaluates in layers:

    1. every ``T_d,i`` from the states;
    2. every acceleration ``a_i = g e3 - (u1_i / m_i) R_i e3``, ``u1_i`` the tracker's
       thrust law (``u1 = |T_d|`` or ``-T_d . R e3``,
       :mod:`se3drake.blocks.control.attitude_stabilizer`);
    3. every ``dT_d,i/dt`` (the error's acceleration
       ``ea_i = sum_j a_ij (a_i - a_j) + b_i (a_i - a_d)``);
    4. every jerk ``-(du1_i R_i e3 + u1_i R_i (Omega_i x e3)) / m_i``;
    5. every ``d2T_d,i/dt2`` (the error's jerk, with the neighbours' jerks and ``j_d``).

    No layer needs a later one: the loop's coupling is only through states.  With a
    *held* neighbour signal (a sample-and-hold link,
    :func:`se3drake.loops.formation_loop.build_formation_loop`'s ``link_delay``) the held x_j,
    v_j are constant between samples, so their derivatives are zero: then
    ``de_i/dt = sum_j a_ij v_i + b_i (v_i - v_d)`` is no longer ``ev_i``, and
    ``d ev_i/dt = sum_j a_ij a_i + b_i (a_i - a_d)`` (= ``d2e_i/dt2``), likewise for the
    jerk.  Exact for the signal the vehicle actually receives, between the sample
    instants (where it jumps, and T_d with it).  For one vehicle with ``b_0 = 1`` every operation is
    :meth:`se3drake.blocks.control.nested_saturation.NestedSaturation.thrust_jet`'s, so the numbers are
    identical (tested).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from se3drake.blocks.control.attitude_stabilizer import MAGNITUDE_THRUST
from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.blocks.formation import member
from se3drake.blocks.formation.graph import Graph
from se3drake.core.checks import per_axis
from se3drake.core.geometry import STANDARD_GRAVITY

# -- the law --------------------------------------------------------------------------

def ren_condition(lam, kp, kd):
    """True when ``s^2 + kd lam s + kp lam`` is Hurwitz (module doc):
    ``Re lam > 0`` and ``kd^2/kp > Im(lam)^2 / (Re(lam) |lam|^2)``."""
    lam = complex(lam)
    if not lam.real > 0:
        return False
    return kd * kd / kp > lam.imag ** 2 / (lam.real * abs(lam) ** 2)


@dataclass
class FormationLaw:
    """The bounded point-mass formation law (module doc); gains default to Table 5.2.

    Attributes:
        graph: the :class:`Graph`.
        offsets: p_i, one 3-vector per vehicle (the shape; default all zero).
        M1, M2, K1, K2: (5.1)'s levels and gains per axis, shared by all vehicles
            (the linear analysis needs one K for all).
        reference_point: x_d when there is no reference jet (regulation).
        gravity: the controllers' g.
        max_reference_acceleration: the reference's peak |a_d,j| per axis (0 for a
            point): enters condition (i), ``g - M23 - max |a_d3| > 0``.
    """
    graph: Graph = field(default_factory=Graph)
    offsets: Optional[list[list[float]]] = None
    M1: list[float] = field(default_factory=lambda: [2.0, 2.0, 2.0])
    M2: list[float] = field(default_factory=lambda: [5.0, 5.0, 5.0])
    K1: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    K2: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    reference_point: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    gravity: float = STANDARD_GRAVITY
    max_reference_acceleration: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def __post_init__(self):
        self.check()

    # -- conditions ----------------------------------------------------------------------
    def check(self):
        """Raise ValueError naming the field whose condition fails (module doc). Returns
        self."""
        if not isinstance(self.graph, Graph):
            raise ValueError(f"FormationLaw.graph must be a Graph, got {self.graph!r}")
        g = self.graph.check()
        n = g.n
        arrays = {}
        for name in ("M1", "M2", "K1", "K2"):
            a = per_axis(f"FormationLaw.{name}", getattr(self, name))
            if np.any(a <= 0):
                raise ValueError(f"FormationLaw.{name} must be > 0 on every axis "
                                 f"(Section 5.1), got {a.tolist()}")
            arrays[name] = a
        M1, M2, K1, K2 = arrays["M1"], arrays["M2"], arrays["K1"], arrays["K2"]
        for j in range(3):
            if not M1[j] < M2[j] / 2.0:
                raise ValueError(
                    f"FormationLaw.M1: condition M1j < M2j/2 of Section 5.1 fails on axis "
                    f"j={j + 1}: M1{j + 1} = {M1[j]:g}, M2{j + 1}/2 = {M2[j] / 2:g}")
        try:
            gravity = float(self.gravity)
        except (TypeError, ValueError):
            raise ValueError(f"FormationLaw.gravity must be a number, got "
                             f"{self.gravity!r}") from None
        if not (np.isfinite(gravity) and gravity > 0):
            raise ValueError(f"FormationLaw.gravity must be > 0, got {self.gravity!r}")
        acc = per_axis("FormationLaw.max_reference_acceleration", self.max_reference_acceleration)
        if np.any(acc < 0):
            raise ValueError(f"FormationLaw.max_reference_acceleration must be >= 0 (peak "
                             f"|a_d,j| per axis), got {acc.tolist()}")
        margin = gravity - M2[2] - acc[2]
        if not margin > 0:
            field_name = "M2" if acc[2] == 0 else "max_reference_acceleration"
            raise ValueError(
                f"FormationLaw.{field_name}: condition (i) of Theorem 4.3.1 fails: "
                f"g - M23 - max |a_d3| = {gravity:g} - {M2[2]:g} - {acc[2]:g} = {margin:.6g} "
                "<= 0, so T_d3,i = -m_i (g - a_d3 + sigma23) can vanish (inf |T_d| = 0) and "
                "the attitude extraction is undefined (Section 5.1 asks M23 < g)")
        self._margin = margin
        if self.offsets is None:
            P = np.zeros((n, 3))
        else:
            try:
                P = np.asarray(self.offsets, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"FormationLaw.offsets must be N x 3 numbers, got "
                                 f"{self.offsets!r}") from None
            if P.shape != (n, 3) or not np.all(np.isfinite(P)):
                raise ValueError(f"FormationLaw.offsets must be one finite 3-vector per "
                                 f"vehicle (shape ({n}, 3)), got shape {P.shape}")
        xd = per_axis("FormationLaw.reference_point", self.reference_point)
        self._P, self._xd = P, xd
        self._arrays = (M1, M2, K1, K2)
        kp, kd = K1, K2 + K1 / K2
        for lam in g.eigenvalues():
            for j in range(3):
                if not ren_condition(lam, kp[j], kd[j]):
                    if not lam.real > 0:
                        why = "Re(lambda) <= 0"
                    else:
                        why = (f"kd^2/kp = {kd[j] ** 2 / kp[j]:.6g} <= Im(lambda)^2 / "
                               f"(Re(lambda) |lambda|^2) = "
                               f"{lam.imag ** 2 / (lam.real * abs(lam) ** 2):.6g} "
                               "(Ren 2008's condition for complex eigenvalues)")
                    raise ValueError(
                        f"FormationLaw.K1/K2: the linearised point-mass formation is not "
                        f"stable on axis j={j + 1} at the eigenvalue lambda = "
                        f"{lam.real:.6g}{lam.imag:+.6g}j of L + B: {why}; "
                        f"s^2 + kd lambda s + kp lambda with kp = K1 = {kp[j]:g}, "
                        f"kd = K2 + K1/K2 = {kd[j]:g} has roots "
                        f"{np.roots([1.0, kd[j] * lam, kp[j] * lam]).tolist()}")
        # the per-vehicle constants of the errors
        b = g.pinning_gains
        self._nb = [[(j, w, P[i] - P[j]) for j, w in g.neighbours(i)] for i in range(n)]
        self._b = b
        self._target = [xd + P[i] for i in range(n)]      # x_d + p_i (regulation)
        return self

    def check_reference(self, max_abs_acceleration_per_axis):
        """A copy's check with this reference peak |a_d,j| (raises like :meth:`check`)."""
        import copy
        other = copy.copy(self)
        other.max_reference_acceleration = list(
            per_axis("max_abs_acceleration_per_axis", max_abs_acceleration_per_axis))
        return other.check()

    @property
    def num_vehicles(self):
        return self.graph.n

    @property
    def thrust_margin(self):
        """``g - M23 - max |a_d3|`` (> 0): ``inf |T_d,i| >= m_i`` times this."""
        return self._margin

    def linear_gains(self):
        """(kp, kd) per axis: ``kp = K1``, ``kd = K2 + K1/K2``."""
        M1, M2, K1, K2 = self._arrays
        return K1.copy(), K2 + K1 / K2

    def saturation(self):
        """The per-vehicle :class:`~se3drake.blocks.control.nested_saturation.NestedSaturation` with
        these levels and gains (one vehicle with ``b = 1`` is exactly it)."""
        return NestedSaturation(list(self._arrays[0]), list(self._arrays[1]),
                                list(self._arrays[2]), list(self._arrays[3])).check(
                                    self.gravity)

    def target(self, i, reference_position=None):
        """x_d + p_i (the reference point's, or the given reference position's)."""
        if reference_position is None:
            return self._target[i].copy()
        return np.asarray(reference_position, dtype=float) + self._P[i]

    @property
    def offset_array(self):
        return self._P.copy()

    # -- the errors ----------------------------------------------------------------------
    def errors(self, i, x, v, reference=None, held=None):
        """(e_i, ev_i) of the module doc (any scalar type).

        Args:
            x, v: sequences of every vehicle's position and velocity.
            reference: None (x_d = reference_point, v_d = 0), or (x_d, v_d, ...).
            held: None, or {j: (x_j, v_j)} what i receives of its neighbours (held).
        """
        nbrs = []
        for j, w, dp in self._nb[i]:
            xj, vj = (x[j], v[j]) if held is None else held[j]
            nbrs.append((w, xj, vj, dp if np.any(dp != 0.0) else None))
        pin = None
        if self._b[i] > 0:
            pin = ((self._target[i], None) if reference is None else
                   (reference[0] + self._P[i], reference[1]))
        return member.coupled_errors(x[i], v[i], nbrs, self._b[i], pin)

    def member_gains(self):
        """``(M1, M2, K1, K2, K1/K2, g)``: the constants of every vehicle's steps
        (:mod:`se3drake.blocks.formation.member`)."""
        M1, M2, K1, K2 = self._arrays
        return M1, M2, K1, K2, K1 / K2, float(self.gravity)

    def member_weights(self, i):
        """(a_ij of the vehicles i listens to, by j; b_i)."""
        return [w for _, w, _ in self._nb[i]], float(self._b[i])

    def member_offsets(self, i, reference_input=False):
        """The numbers vehicle i's share of the law takes at run time
        (:class:`~se3drake.blocks.formation.member_system.FormationMemberController`'s
        ``offsets``): ``p_i - p_j`` per neighbour (by j), then, when pinned, its target
        ``x_d + p_i`` (regulation) or ``p_i`` (added to the reference's x_d)."""
        parts = [dp for _, _, dp in self._nb[i]]
        if self._b[i] > 0:
            parts.append(self._P[i] if reference_input else self._target[i])
        return np.concatenate(parts) if parts else np.zeros(0)

    def _rate_sum(self, i, own, others, ref_term, held):
        """sum_j a_ij (own - others[j]) + b_i (own - ref_term) (ref_term None: own);
        a held neighbour contributes ``a_ij own`` (its signal's derivative is 0)."""
        weights = [w for _, w, _ in self._nb[i]]
        return member.rate_sum(own, weights, None if held is not None else
                               [others[j] for j, _, _ in self._nb[i]], self._b[i], ref_term)

    # -- the jets --------------------------------------------------------------------------
    def jets(self, states, masses, thrust_laws=None, reference=None, held=None):
        """Every vehicle's tx_jet (18: T_d, dT_d, d2T_d, x, dx, d2x) along the closed loop.

        Args:
            states: per vehicle ``(x, v, R, Omega)`` (R 3x3; any scalar type).
            masses: the controllers' m_i.
            thrust_laws: per vehicle the tracker's thrust law (default u1 = |T_d|).
            reference: None (the regulation form to ``reference_point``), or the jet
                (x_d, v_d, a_d, j_d, s_d) of the reference (five 3-vectors).
            held: None (every neighbour's live state), or per vehicle i a dict
                ``{j: (x_j, v_j)}`` of the held signals it receives (derivatives zero).
        Returns:
            list of N arrays of 18.
        """
        n = self.num_vehicles
        if len(states) != n or len(masses) != n:
            raise ValueError(f"FormationLaw.jets: {n} vehicles, got {len(states)} states "
                             f"and {len(masses)} masses")
        tls = [MAGNITUDE_THRUST] * n if thrust_laws is None else list(thrust_laws)
        gains = self.member_gains()
        if reference is None:
            ad = jd = sd = None
        else:
            ad, jd, sd = reference[2], reference[3], reference[4]
        x = [s[0] for s in states]
        v = [s[1] for s in states]
        # layer 1: T_d (the first lines of NestedSaturation.thrust_jet, per vehicle)
        L1 = []
        for i in range(n):
            e, ev = self.errors(i, x, v, reference, None if held is None else held[i])
            L1.append(member.thrust(gains, e, ev, masses[i], ad))
        # layer 2: the accelerations along the loop (the tracker's thrust)
        L2 = [member.acceleration(gains, L1[i][3], states[i][2], states[i][3], tls[i],
                                  masses[i]) for i in range(n)]
        acc = [a[3] for a in L2]
        # layer 3: dT_d (needs the neighbours' accelerations)
        L3 = []
        for i in range(n):
            hi = None if held is None else held[i]
            # de_i/dt: ev_i itself with live neighbours; with held ones their rates are 0
            ed = L1[i][0] if hi is None else self._rate_sum(
                i, v[i], v, None if reference is None else reference[1], hi)
            ea = self._rate_sum(i, acc[i], acc, ad, hi)
            L3.append(member.thrust_rate(gains, L1[i], ed, ea, masses[i], jd))
        # layer 4: the jerks
        jerk = [member.jerk(L1[i], L2[i], L3[i], tls[i], masses[i]) for i in range(n)]
        # layer 5: d2T_d (needs the neighbours' jerks)
        out = []
        for i in range(n):
            ej = self._rate_sum(i, jerk[i], jerk, jd, None if held is None else held[i])
            T2 = member.thrust_second(gains, L1[i], L3[i], ej, masses[i], sd)
            out.append(np.concatenate([L1[i][3], L3[i][5], T2, x[i], v[i], acc[i]]))
        return out

    def point_mass_field(self, x, v, masses=None, reference=None):
        """d(x_i, v_i)/dt of the point-mass formation (``T_i = T_d,i``), floats: for
        analyses and the tests.  Returns (dx, dv) lists."""
        n = self.num_vehicles
        masses = [1.0] * n if masses is None else masses
        M1, M2, K1, K2 = self._arrays
        ad = np.zeros(3) if reference is None else np.asarray(reference[2], dtype=float)
        dv = []
        for i in range(n):
            e, ev = self.errors(i, x, v, reference)
            s = M2 * np.tanh((K2 * ev + M1 * np.tanh((K1 * e + K1 / K2 * ev) / M1)) / M2)
            dv.append(ad - s)
        return list(v), dv


def predicted_poles(graph, law):
    """The point-mass formation's poles, the design prediction for the linearisation:
    per eigenvalue lambda of ``L + B`` and per axis the roots of
    ``s^2 + kd lambda s + kp lambda`` (module doc).  Complex array of 6 N."""
    g = graph.check() if isinstance(graph, Graph) else law.graph.check()
    kp, kd = law.linear_gains()
    poles = []
    for lam in g.eigenvalues():
        for j in range(3):
            poles += list(np.roots([1.0, kd[j] * lam, kp[j] * lam]))
    return np.array(poles, dtype=complex)


# -- measures of a run ------------------------------------------------------------------

def formation_error(x, graph, offsets, reference_point=None):
    """How far the vehicles are from the formation.

    Args:
        x: positions, (N, 3), or a run (K, N, 3).
        graph: the :class:`Graph` (its size is checked).
        offsets: p_i (N, 3) (None: zero).
        reference_point: x_d (3,), or (K, 3) for a run: then
            ``max_i |x_i - (x_d + p_i)|``; None (the consensus equivalent): the shape
            error about the mean, ``max_i |(x_i - p_i) - mean_k (x_k - p_k)|``.
    Returns:
        float, or (K,) for a run.
    """
    X = np.asarray(x, dtype=float)
    n = graph.check().n
    single = X.ndim == 2
    if single:
        X = X[None]
    if X.ndim != 3 or X.shape[1:] != (n, 3):
        raise ValueError(f"formation_error: x must be (N, 3) or (K, N, 3) with N = {n}, got "
                         f"shape {np.shape(x)}")
    P = np.zeros((n, 3)) if offsets is None else np.asarray(offsets, dtype=float)
    Y = X - P[None]
    if reference_point is None:
        d = Y - Y.mean(axis=1, keepdims=True)
    else:
        ref = np.asarray(reference_point, dtype=float)
        ref = ref.reshape(1, 1, 3) if ref.size == 3 else ref.reshape(-1, 1, 3)
        d = Y - ref
    err = np.max(np.linalg.norm(d, axis=2), axis=1)
    return float(err[0]) if single else err


def min_separation(xs):
    """Smallest distance between two vehicles over a run: ``xs`` (K, N, 3) or (N, 3).
    Returns (distance, sample index, (i, j)): the first pair (i < j, in order) at the
    smallest distance, at the first sample it is reached.  Every pair's distances are
    computed at once, a block of pairs at a time (1000 vehicles are half a million
    pairs)."""
    X = np.asarray(xs, dtype=float)
    if X.ndim == 2:
        X = X[None]
    n = X.shape[1]
    if n < 2:
        return float("inf"), 0, (0, 0)
    I, J = np.triu_indices(n, 1)                  # (0, 1), (0, 2), ..., (1, 2), ...
    best = (float("inf"), 0, (0, 0))
    step = max(1, 1_000_000 // max(1, X.shape[0]))
    C = [np.ascontiguousarray(X[:, :, a]) for a in range(3)]
    for lo in range(0, len(I), step):
        i, j = I[lo:lo + step], J[lo:lo + step]
        d = [c[:, i] - c[:, j] for c in C]
        D = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])  # (K, pairs): as np.linalg.norm
        k = np.argmin(D, axis=0)
        m = D[k, np.arange(len(i))]
        m = np.where(np.isnan(m), np.inf, m)
        p = int(np.argmin(m))
        if m[p] < best[0]:
            best = (float(m[p]), int(k[p]), (int(i[p]), int(j[p])))
    return best
