"""Path following by input-output feedback linearisation (thesis Chapter 3).

Augmented state (dynamic extension (3.3), two integrators on the thrust)::

    chi = (x, v, Phi = (phi, theta, psi), Omega, zeta, zeta_dot)  in R^14
    u1 = zeta,  d zeta_dot/dt = ubar1,  (u2, u3, u4) = (ubar2, ubar3, ubar4) = tau

Outputs (3.2): ``s1 = h1(x)``, ``s2 = h2(x)``, ``s3 = mu(x) . v - alpha(x)`` (the
speed error along the path, h3), ``s4 = psi - beta(x)`` (the yaw error, h4), with
``mu = (dh1 x dh2)/|dh1 x dh2|``.  Vector relative degree {4, 4, 3, 2}
(Lemma 3.2.1); ``xi_i = (h_i, L_f h_i, ..., L_f^{r_i-1} h_i)``,
``d^{r} s/dt^{r} = b(chi) + D(chi) ubar``, and the feedback (3.7)-(3.8)::

    ubar = D^-1 (-b + v),   v_i = -k^i . xi_i   (roots of s^r + k_{r-1} s^{r-1} + ... = poles)

Every Lie derivative is exact.  Along f the outputs are functions of the
position jet (x, v, a, j, snap), which is closed-form in the state
(a = g e3 - zeta R e3/m, j = -(zeta_dot R e3 + zeta R (Omega x e3))/m, snap affine
in ubar), so L_f^k h_i = d^k h_i/dt^k is computed by evaluating the user's numpy
callables (and grad h1, grad h2, differentiated once with pydrake.symbolic and
compiled by :func:`paths.compile_expressions`) in truncated Taylor arithmetic
(:class:`Taylor`).  Why not a symbolic Lie-derivative chain over the 14 states:
measured here, for the circle of Table 3.1 the string of L_f^2 h3 is 1.2e5
characters and L_f^3 h3 4.8e6 (the sqrt in mu swells at each Jacobian), and
differentiating it did not finish in 10 minutes; the Taylor evaluation costs about
150 microseconds.

Scalar types.  The law is straight-line arithmetic in the state (the Taylor
recursions, the compiled gradients, numpy functions on object scalars), so it runs
unchanged on ``AutoDiffXd`` and on ``pydrake.symbolic.Expression``;
:class:`PathFollowingController_` converts with ``ToAutoDiffXd()`` (exact
derivatives, so ``Linearize`` works) and ``ToSymbolic()``.  Only the solve and the
checks depend on the type: floats use ``np.linalg.solve``; AutoDiffXd checks the
values (zeta, cos phi, cos theta, cond D: the same SingularConfigurationError) and
eliminates with the pivots chosen on the values (:func:`solve_generic`);
Expression has no values to check and uses Cramer's rule (:func:`solve_cramer`).

Decoupling matrix (derived here; Lemma 3.2.1's transcript is garbled)::

    det D = -zeta^2 cos(phi) [(dh1 x dh2) . mu] / (m^3 Ix Iy Iz cos(theta))   (diagonal J)

zero exactly where zeta = 0 or cos(phi) = 0 (the factor (dh1 x dh2) . mu =
|dh1 x dh2| > 0 near C); cos(theta) = 0 is the Euler-angle singularity of the model.
"""

from __future__ import annotations

import numpy as np
from pydrake import symbolic as sym

from se3drake.blocks.path_following.paths import PathSpec, compile_expressions
from se3drake.blocks.path_following.taylor import (
    Taylor,
    _taylor_value,
    _where,
    gains_from_poles,
    scalar_kind,
    solve_cramer,
    solve_generic,
    state_array,
)
from se3drake.blocks.vehicle.vehicle_plant import check_inertia
from se3drake.core._system import SingularConfigurationError, describe_state, values
from se3drake.core.geometry import (
    STANDARD_GRAVITY,
    cross,
    euler_rate_matrix,
    euler_rate_matrix_inverse,
    euler_to_rotation,
)
from se3drake.core.scalar import symbolic_arithmetic


RELATIVE_DEGREE = (4, 4, 3, 2)


#: Defaults of the closed-loop poles per output chain (1/s): path (h1, h2), speed h3, yaw h4.
DEFAULT_POLES = dict(path=(-1.0, -1.5, -2.0, -2.5), speed=(-1.0, -1.5, -2.0), yaw=(-2.0, -3.0))


#: Singularity thresholds: zeta / (m g), |cos phi|, |cos theta|, 1/cond(D).
MIN_ZETA_RATIO = 1e-3


MIN_COS = 1e-3


MAX_CONDITION = 1e10


STATE_NAMES = ("x1", "x2", "x3", "v1", "v2", "v3", "phi", "theta", "psi", "w1", "w2", "w3",
               "zeta", "zeta_dot")


class PathFollowingLaw:
    """The feedback (3.7)-(3.8) for a :class:`PathSpec` (mathematics only; any scalar
    type: float arrays, or object arrays of AutoDiffXd / Expression).

    The Lie derivatives are the time derivatives along f of the outputs, computed
    exactly: the position jet (x, v, a, j, snap) follows in closed form from the
    state (a = g e3 - zeta R e3/m, j = -(zeta_dot R e3 + zeta R (Omega x e3))/m, the
    snap is affine in ubar), and h1, h2, alpha, beta and the gradients of h1, h2
    (pydrake.symbolic Jacobian, compiled once) are evaluated in Taylor arithmetic.

    Args:
        path: the path specification.
        mass, inertia, gravity: the controller's model (Table 3.2 by default).
        poles: dict with ``path`` (4 poles, used for h1 and h2), ``speed`` (3) and
            ``yaw`` (2); or ``h1``, ``h2`` separately.
    """

    def __init__(self, path: PathSpec, mass=2.0, inertia=None, gravity=STANDARD_GRAVITY,
                 poles=None):
        self.path = path
        for name, value in (("mass", mass), ("gravity", gravity)):
            if not (np.isfinite(value) and value > 0):      # as the scenario files
                raise ValueError(f"PathFollowingLaw: {name} must be a finite number > 0, "
                                 f"got {value!r}")
        self.mass, self.gravity = float(mass), float(gravity)
        self.inertia = check_inertia(np.diag([1.2416] * 3) if inertia is None else inertia,
                                     "PathFollowingLaw inertia J")
        self.inertia_inv = np.linalg.inv(self.inertia)
        P = dict(DEFAULT_POLES)
        P.update(poles or {})
        self.poles = [tuple(P.get("h1", P["path"])), tuple(P.get("h2", P["path"])),
                      tuple(P["speed"]), tuple(P["yaw"])]
        for p, r, nm in zip(self.poles, RELATIVE_DEGREE, ("h1", "h2", "speed h3", "yaw h4")):
            if len(p) != r:
                raise ValueError(f"PathFollowingLaw: {nm} needs {r} poles, got {list(p)}")
        self.gains = [gains_from_poles(p) for p in self.poles]
        self.K = np.zeros((4, sum(RELATIVE_DEGREE)))
        o = 0
        for i, (k, r) in enumerate(zip(self.gains, RELATIVE_DEGREE)):
            self.K[i, o:o + r] = k
            o += r
        self._grad = compile_expressions(path.expr["dH"].reshape(6), path.symbols,
                                         scalar="numpy")
        self._e3 = np.array([0.0, 0.0, 1.0])
        self._ge3 = self.gravity * self._e3
        hat_e3 = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 0]])
        self._hat_e3_Ji = hat_e3 @ self.inertia_inv

    # ----------------------------------------------------------------------
    def jets(self, chi):
        """Position jet pieces: x, v, a, j, s0 (drift snap), S (d snap / d ubar), R, dW0.

        Any scalar type: ``chi`` is a float array or an object array of AutoDiffXd /
        Expression (see :func:`state_array`)."""
        chi = state_array(chi)
        m = self.mass
        x, v, Phi, W, z, zd = chi[0:3], chi[3:6], chi[6:9], chi[9:12], chi[12], chi[13]
        R = euler_to_rotation(Phi)
        Re3 = R[:, 2]
        Wxe3 = np.array([W[1], -W[0], 0.0 * W[0]])
        J, Ji = self.inertia, self.inertia_inv
        dW0 = -Ji @ cross(W, J @ W)
        a = self._ge3 - (z / m) * Re3
        RWxe3 = R @ Wxe3
        j = -(zd * Re3 + z * RWxe3) / m
        s0 = -(2 * zd * RWxe3 + z * (R @ (cross(W, Wxe3) + cross(dW0, self._e3)))) / m
        S = np.empty((3, 4), dtype=chi.dtype)
        S[:, 0] = -Re3 / m
        S[:, 1:4] = (z / m) * (R @ self._hat_e3_Ji)
        return x, v, a, j, s0, S, R, dW0

    def _outputs_taylor(self, x, v, a, j, s, order):
        """h1, h2, h3, beta, mu, grad (h1, h2) as Taylor series of the given order."""
        x, v, a, j, s = x.tolist(), v.tolist(), a.tolist(), j.tolist(), s.tolist()
        X = [Taylor([x[i], v[i], a[i] / 2, j[i] / 6, s[i] / 24][:order + 1]) for i in range(3)]
        n = order + 1
        p = self.path
        h1 = _taylor_value(p.h1(X), n)
        h2 = _taylor_value(p.h2(X), n)
        al = _taylor_value(p.alpha(X), n)
        be = _taylor_value(p.beta(X), n)
        g = [_taylor_value(q, n) for q in self._grad(X)]
        g1, g2 = g[0:3], g[3:6]
        c = [g1[1] * g2[2] - g1[2] * g2[1], g1[2] * g2[0] - g1[0] * g2[2],
             g1[0] * g2[1] - g1[1] * g2[0]]
        rho = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) ** 0.5
        mu = [ci / rho for ci in c]
        V = [Taylor([v[i], a[i], j[i] / 2, s[i] / 6][:order + 1] + [0.0] * max(0, order - 3))
             for i in range(3)]
        h3 = mu[0] * V[0] + mu[1] * V[1] + mu[2] * V[2] - al
        return h1, h2, h3, be, mu, g

    def evaluate(self, chi):
        """(xi (13), b (4), D (4x4)) at chi, of chi's scalar type (float, AutoDiffXd,
        Expression)."""
        chi = state_array(chi)
        x, v, a, j, s0, S, R, dW0 = self.jets(chi)
        h1, h2, h3, be, mu, g = self._outputs_taylor(x, v, a, j, s0, 4)
        f = (1.0, 1.0, 2.0, 6.0, 24.0)
        ph, th = chi[6], chi[7]
        W = chi[9:12]
        cf, sf, ct, st = np.cos(ph), np.sin(ph), np.cos(th), np.sin(th)
        dPhi = euler_rate_matrix_inverse(chi[6:9]) @ W
        dpsi = (sf * W[1] + cf * W[2]) / ct
        ddpsi0 = ((cf * W[1] - sf * W[2]) / ct * dPhi[0]
                  + (sf * W[1] + cf * W[2]) * st / ct ** 2 * dPhi[1]
                  + (sf * dW0[1] + cf * dW0[2]) / ct)
        c1, c2, c3, cb = h1.c, h2.c, h3.c, be.c
        xi = np.array([c1[0], c1[1], c1[2] * 2.0, c1[3] * 6.0,
                       c2[0], c2[1], c2[2] * 2.0, c2[3] * 6.0,
                       c3[0], c3[1], c3[2] * 2.0,
                       chi[8] - cb[0], dpsi - cb[1]])
        b = np.array([c1[4] * 24.0, c2[4] * 24.0, c3[3] * 6.0, ddpsi0 - 2.0 * cb[2]])
        gr = np.array([[q.c[0] for q in g[0:3]], [q.c[0] for q in g[3:6]]])
        m0 = np.array([q.c[0] for q in mu])
        D = np.empty((4, 4), dtype=chi.dtype)
        D[0:2] = gr @ S
        D[2] = m0 @ S
        D[3, 0] = 0.0
        D[3, 1:4] = np.array([0.0 * sf, sf / ct, cf / ct]) @ self.inertia_inv
        if xi.dtype != chi.dtype:        # e.g. a constant entry among AutoDiffXd ones
            xi, b = xi.astype(chi.dtype), b.astype(chi.dtype)
        return xi, b, D

    def _grad_float(self, x):
        return np.array(self._grad(np.asarray(x, dtype=object)), dtype=float).reshape(2, 3)

    def outputs(self, chi):
        """(h1, h2, h3, h4) at chi: h3 = mu . v - alpha (speed error along C),
        h4 = psi - beta (yaw error).  Any scalar type."""
        chi = state_array(chi)
        e = self.path.evaluate(chi[0:3])
        out = np.array([e["h"][0], e["h"][1], e["mu"] @ chi[3:6] - e["alpha"],
                        chi[8] - e["beta"]])
        return out.astype(chi.dtype) if out.dtype != chi.dtype else out

    def check(self, chi, t=None):
        """Raise SingularConfigurationError near zeta = 0, cos phi = 0, cos theta = 0.

        On the values of chi (floats or AutoDiffXd); a symbolic chi is not checked
        (there are no values to compare; see :class:`PathFollowingController_`)."""
        chi = state_array(chi)
        if chi.dtype == object:
            if scalar_kind(chi) == "symbolic":
                return
            chi = values(chi)
        conds = []
        if not np.all(np.isfinite(chi)):
            conds.append("the state is not finite")
        elif abs(chi[12]) < MIN_ZETA_RATIO * self.mass * self.gravity:
            conds.append(f"zeta = {chi[12]:.3g} ~ 0 (D singular, Lemma 3.2.1)")
        elif abs(np.cos(chi[6])) < MIN_COS:
            conds.append(f"cos(phi) = {np.cos(chi[6]):.3g} ~ 0 (D singular, Lemma 3.2.1)")
        elif abs(np.cos(chi[7])) < MIN_COS:
            conds.append(f"cos(theta) = {np.cos(chi[7]):.3g} ~ 0 (Euler-angle singularity)")
        if conds:
            raise SingularConfigurationError(
                f"PathFollowingController{_where(t)}: {conds[0]}; state (x, v, Phi, Omega, "
                f"zeta, zeta_dot) = {describe_state(chi)}")

    def control(self, chi, t=None):
        """ubar = D^-1(-b - K xi), after the singularity checks.

        Floats: ``np.linalg.solve``.  AutoDiffXd: the same checks on the values
        (including cond(D) of the values), then Gaussian elimination with partial
        pivoting chosen on the values (:func:`solve_generic`): the derivatives are
        exact.  Expression: no checks (no values), Cramer's rule (branch-free)."""
        chi = state_array(chi)
        self.check(chi, t)
        xi, b, D = self.evaluate(chi)
        rhs = -b - self.K @ xi
        if D.dtype != object:
            c = np.linalg.cond(D)
            if not c < MAX_CONDITION:
                self._raise_cond(c, chi, t)
            return np.linalg.solve(D, rhs)
        kind = scalar_kind(chi)
        if kind == "symbolic":
            return solve_cramer(D, rhs)
        c = np.linalg.cond(values(D))
        if not c < MAX_CONDITION:
            self._raise_cond(c, values(chi), t)
        return solve_generic(D, rhs)

    @staticmethod
    def _raise_cond(c, chi, t):
        raise SingularConfigurationError(
            f"PathFollowingController{_where(t)}: decoupling matrix D near-singular "
            f"(cond = {c:.3g}); state = {describe_state(chi)}")

    # ----------------------------------------------------------------------
    def det_D_formula(self, chi):
        """Lemma 3.2.1 (rebuilt): -zeta^2 cos(phi) [(dh1 x dh2) . mu] / (m^3 Ix Iy Iz cos(theta))
        for a diagonal J."""
        chi = np.asarray(chi, dtype=float)
        e = self.path.evaluate(chi[0:3])
        c = np.cross(e["dh"][0], e["dh"][1])
        Ix, Iy, Iz = np.diag(self.inertia)
        return (-chi[12] ** 2 * np.cos(chi[6]) * (c @ e["mu"])
                / (self.mass ** 3 * Ix * Iy * Iz * np.cos(chi[7])))

    def decoupling_without_extension(self, chi12):
        """D of (3.1) (no extension, u1 = thrust) for relative degree {2, 2, 1, 2}:
        the thrust enters d2h1, d2h2, dh3 only through -R e3/m; the torques only d2psi."""
        chi12 = np.asarray(chi12, dtype=float)
        R = euler_to_rotation(chi12[6:9])
        gr = self._grad_float(chi12[0:3])
        mu = self.path.evaluate(chi12[0:3])["mu"]
        ph, th = chi12[6], chi12[7]
        D = np.zeros((4, 4))
        D[0, 0] = gr[0] @ (-R[:, 2] / self.mass)
        D[1, 0] = gr[1] @ (-R[:, 2] / self.mass)
        D[2, 0] = mu @ (-R[:, 2] / self.mass)
        D[3, 1:4] = np.array([0.0, np.sin(ph) / np.cos(th), np.cos(ph) / np.cos(th)]) \
            @ self.inertia_inv
        return D


# --------------------------------------------------------------------------
# The path-following manifold Gamma* (Lemma 3.2.3)
# --------------------------------------------------------------------------
class ManifoldMap:
    """Given a point of C, the unique state of Gamma* over it (Lemma 3.2.3).

    v = mu alpha, dv/dt = d(mu alpha)_x (mu alpha), a = -m (dv/dt - g e3) = zeta R e3,
    zeta = |a|, psi = beta, phi = asin(s_psi n1 - c_psi n2),
    theta = atan2(c_psi n1 + s_psi n2, n3) with n = a/|a|;
    zeta_dot = dzeta_x v, Omega = Y(Phi) dPhi_x v.
    """

    def __init__(self, path: PathSpec, mass=2.0, gravity=STANDARD_GRAVITY):
        with symbolic_arithmetic():
            self._trace(path, mass, gravity)

    def _trace(self, path, mass, gravity):
        X = path.symbols
        w = path.expr["w"]
        acc = path.expr["acc"]
        a = -mass * (acc - gravity * np.array([0.0, 0.0, 1.0]))
        zeta = sym.sqrt(a @ a)
        n = a / zeta
        psi = path.expr["beta"]
        phi = sym.asin(sym.sin(psi) * n[0] - sym.cos(psi) * n[1])
        theta = sym.atan2(sym.cos(psi) * n[0] + sym.sin(psi) * n[1], n[2])
        Phi = np.array([phi, theta, psi])
        dPhi = sym.Jacobian(Phi, X) @ w
        dzeta = sym.Jacobian([zeta], X)[0] @ w
        self.path = path
        self._f = compile_expressions(np.concatenate([w, Phi, dPhi, [zeta, dzeta]]), X)

    def __call__(self, x):
        """The 14-vector chi on Gamma* over the projection of x onto C."""
        x = self.path.project(x)
        z = self._f(x)
        v, Phi, dPhi, zeta, dzeta = z[0:3], z[3:6], z[6:9], z[9], z[10]
        Omega = euler_rate_matrix(Phi) @ dPhi
        return np.concatenate([x, v, Phi, Omega, [zeta, dzeta]])
