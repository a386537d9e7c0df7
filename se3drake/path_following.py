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

import math
from dataclasses import dataclass

import numpy as np
from pydrake import symbolic as sym
from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector_, LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from ._system import Guard, SingularConfigurationError, describe_state, scalar_value, values
from .geometry import STANDARD_GRAVITY, cross, euler_rate_matrix, euler_rate_matrix_inverse, \
    euler_to_rotation
from .paths import PathSpec, compile_expressions

RELATIVE_DEGREE = (4, 4, 3, 2)
#: Defaults of the closed-loop poles per output chain (1/s): path (h1, h2), speed h3, yaw h4.
DEFAULT_POLES = dict(path=(-1.0, -1.5, -2.0, -2.5), speed=(-1.0, -1.5, -2.0), yaw=(-2.0, -3.0))
#: Singularity thresholds: zeta / (m g), |cos phi|, |cos theta|, 1/cond(D).
MIN_ZETA_RATIO = 1e-3
MIN_COS = 1e-3
MAX_CONDITION = 1e10
STATE_NAMES = ("x1", "x2", "x3", "v1", "v2", "v3", "phi", "theta", "psi", "w1", "w2", "w3",
               "zeta", "zeta_dot")


def gains_from_poles(poles):
    """k = (k0, ..., k_{r-1}) with s^r + k_{r-1} s^{r-1} + ... + k0 having these roots."""
    p = np.asarray(poles, dtype=complex).reshape(-1)
    if not np.all(p.real < 0):
        raise ValueError(f"poles must be in the open left half-plane, got {p.tolist()}")
    c = np.real_if_close(np.poly(p))
    if np.iscomplexobj(c):
        raise ValueError(f"poles must come in conjugate pairs, got {p.tolist()}")
    return np.asarray(c[1:][::-1], dtype=float)


# --------------------------------------------------------------------------
# Scalar-type helpers (float / AutoDiffXd / Expression)
# --------------------------------------------------------------------------
def state_array(chi):
    """chi as a float array, or an object array when it holds AutoDiffXd / Expression."""
    if isinstance(chi, np.ndarray) and (chi.dtype == float or chi.dtype == object):
        return chi
    a = np.asarray(chi)
    return a if a.dtype == object else a.astype(float)


def scalar_kind(a):
    """The scalar kind of an array: "float", "autodiff" or "symbolic" (its first
    non-float entry decides)."""
    a = np.asarray(a)
    if a.dtype != object:
        return "float"
    for e in a.flat:
        if isinstance(e, AutoDiffXd):
            return "autodiff"
        if isinstance(e, (sym.Expression, sym.Variable)):
            return "symbolic"
    return "float"


def _where(t):
    v = None if t is None else scalar_value(t)
    return f" at t = {v:.6g} s" if v is not None else ""


def solve_generic(A, b):
    """x with A x = b for a small square A of any scalar type that has values
    (float, AutoDiffXd): Gaussian elimination with partial pivoting, the pivot chosen
    on the values; every operation is arithmetic, so AutoDiffXd derivatives are exact.
    """
    n = len(b)
    M = [list(A[i]) + [b[i]] for i in range(n)]
    for k in range(n):
        p = max(range(k, n), key=lambda i: abs(scalar_value(M[i][k])))
        if p != k:
            M[k], M[p] = M[p], M[k]
        piv = M[k][k]
        for i in range(k + 1, n):
            if scalar_value(M[i][k]) == 0.0 and not _has_gradient(M[i][k]):
                continue
            f = M[i][k] / piv
            Mi, Mk = M[i], M[k]
            for jj in range(k + 1, n + 1):
                Mi[jj] = Mi[jj] - f * Mk[jj]
    x = [None] * n
    for i in range(n - 1, -1, -1):
        s = M[i][n]
        for jj in range(i + 1, n):
            s = s - M[i][jj] * x[jj]
        x[i] = s / M[i][i]
    return np.array(x, dtype=object)


def _has_gradient(e):
    return isinstance(e, AutoDiffXd) and np.any(e.derivatives() != 0)


def det_generic(M):
    """Determinant by cofactor expansion along the first row (branch-free, any scalar)."""
    n = len(M)
    if n == 1:
        return M[0][0]
    if n == 2:
        return M[0][0] * M[1][1] - M[0][1] * M[1][0]
    out = 0.0
    for jj in range(n):
        minor = [[M[i][k] for k in range(n) if k != jj] for i in range(1, n)]
        term = M[0][jj] * det_generic(minor)
        out = out + term if jj % 2 == 0 else out - term
    return out


def solve_cramer(A, b):
    """x with A x = b by Cramer's rule (no branch on values: works on Expression)."""
    n = len(b)
    A = [list(r) for r in A]
    d = det_generic(A)
    x = []
    for jj in range(n):
        Aj = [[b[i] if k == jj else A[i][k] for k in range(n)] for i in range(n)]
        x.append(det_generic(Aj) / d)
    return np.array(x, dtype=object)


class Taylor:
    """Truncated Taylor series in time, normalised coefficients c_k = x^(k)/k!.

    Exact Taylor-mode differentiation: a user's numpy callable evaluated on
    Taylor objects returns the time derivatives of its value along the jet.  The
    coefficients may be floats, ``AutoDiffXd`` or ``pydrake.symbolic.Expression``
    (no coercion: every operation is a polynomial recursion in the coefficients
    plus one call of the numpy function on the value ``c[0]``), so the same code
    gives exact derivatives with respect to the state under ``AutoDiffXd``.
    Besides + - * / ** it implements the numpy methods ``sqrt exp log sin cos tan
    tanh arctan arcsin arccos arctan2`` and ``abs`` (so ``np.sin(t)`` etc. work)."""

    __slots__ = ("c",)
    __array_priority__ = 1000

    def __init__(self, c):
        self.c = c

    @staticmethod
    def _lift(o, n):
        return o.c if isinstance(o, Taylor) else [o] + [0.0] * (n - 1)

    def __add__(self, o):
        if not isinstance(o, Taylor):
            return Taylor([self.c[0] + o] + self.c[1:])
        return Taylor([p + q for p, q in zip(self.c, o.c)])

    __radd__ = __add__

    def __neg__(self):
        return Taylor([-p for p in self.c])

    def __pos__(self):
        return self

    def __sub__(self, o):
        if not isinstance(o, Taylor):
            return Taylor([self.c[0] - o] + self.c[1:])
        return Taylor([p - q for p, q in zip(self.c, o.c)])

    def __rsub__(self, o):
        return Taylor([o - self.c[0]] + [-p for p in self.c[1:]])

    def __mul__(self, o):
        if not isinstance(o, Taylor):
            return Taylor([p * o for p in self.c])
        a, b = self.c, o.c
        return Taylor([sum(a[i] * b[k - i] for i in range(k + 1)) for k in range(len(a))])

    __rmul__ = __mul__

    def __truediv__(self, o):
        if not isinstance(o, Taylor):
            return Taylor([p / o for p in self.c])
        a, b = self.c, o.c
        q = []
        for k in range(len(a)):
            q.append((a[k] - sum(b[i] * q[k - i] for i in range(1, k + 1))) / b[0])
        return Taylor(q)

    def __rtruediv__(self, o):
        return Taylor(self._lift(o, len(self.c))) / self

    def __pow__(self, p):
        if isinstance(p, Taylor):
            return (self.log() * p).exp()
        try:
            p = float(p)
        except TypeError:           # a non-constant AutoDiffXd / Expression exponent
            return (self.log() * p).exp()
        if p == int(p) and 0 <= p <= 8:
            n = int(p)
            if n == 0:
                return Taylor([1.0] + [0.0] * (len(self.c) - 1))
            out = self
            for _ in range(n - 1):
                out = out * self
            return out
        a = self.c
        if isinstance(a[0], sym.Expression):
            # pydrake simplifies pow(x * x, 0.5) to x (wrong for x < 0): go through
            # sqrt, or exp(p log a0) (a0 > 0 is required for a non-integer p anyway).
            y = [sym.sqrt(a[0]) if p == 0.5 else sym.exp(p * sym.log(a[0]))]
        else:
            y = [a[0] ** p]
        for k in range(1, len(a)):
            y.append(sum((p * j - (k - j)) * a[j] * y[k - j] for j in range(1, k + 1))
                     / (k * a[0]))
        return Taylor(y)

    def __rpow__(self, o):
        return (self * np.log(o)).exp()

    def sqrt(self):
        return self ** 0.5

    def _sincos(self):
        a = self.c
        s, c = [np.sin(a[0])], [np.cos(a[0])]
        for k in range(1, len(a)):
            s.append(sum(j * a[j] * c[k - j] for j in range(1, k + 1)) / k)
            c.append(-sum(j * a[j] * s[k - j] for j in range(1, k + 1)) / k)
        return Taylor(s), Taylor(c)

    def sin(self):
        return self._sincos()[0]

    def cos(self):
        return self._sincos()[1]

    def _tan_like(self, f0, sign):
        # t = f(a) with t' = (1 + sign t^2) a'  (tan: sign = +1, tanh: sign = -1)
        a = self.c
        t = [f0(a[0])]
        q = [1.0 + sign * t[0] * t[0]]
        for k in range(1, len(a)):
            t.append(sum(j * a[j] * q[k - j] for j in range(1, k + 1)) / k)
            q.append(sign * sum(t[i] * t[k - i] for i in range(k + 1)))
        return Taylor(t)

    def tan(self):
        return self._tan_like(np.tan, 1.0)

    def tanh(self):
        return self._tan_like(np.tanh, -1.0)

    def exp(self):
        a = self.c
        e = [np.exp(a[0])]
        for k in range(1, len(a)):
            e.append(sum(j * a[j] * e[k - j] for j in range(1, k + 1)) / k)
        return Taylor(e)

    def log(self):
        a = self.c
        out = [np.log(a[0])]
        for k in range(1, len(a)):
            out.append((a[k] - sum(j * out[j] * a[k - j] for j in range(1, k)) / k) / a[0])
        return Taylor(out)

    # inverse functions: f(a) = f(a0) + integral of f'(a) a' dt
    def _dot(self):
        return Taylor([k * self.c[k] for k in range(1, len(self.c))])

    def _head(self):
        return Taylor(self.c[:-1])

    @staticmethod
    def _integrate(v0, w):
        return Taylor([v0] + [w.c[k - 1] / k for k in range(1, len(w.c) + 1)])

    def arctan(self):
        if len(self.c) == 1:
            return Taylor([np.arctan(self.c[0])])
        a = self._head()
        return self._integrate(np.arctan(self.c[0]), self._dot() / (1.0 + a * a))

    def arcsin(self):
        if len(self.c) == 1:
            return Taylor([np.arcsin(self.c[0])])
        a = self._head()
        return self._integrate(np.arcsin(self.c[0]), self._dot() / (1.0 - a * a) ** 0.5)

    def arccos(self):
        s = self.arcsin()
        return Taylor([np.arccos(self.c[0])] + [-p for p in s.c[1:]])

    def arctan2(self, o):
        """atan2(self, o) (numpy calls ``y.arctan2(x)`` for ``np.arctan2(y, x)``)."""
        n = len(self.c)
        x = Taylor(self._lift(o, n))
        v0 = np.arctan2(self.c[0], x.c[0])
        if n == 1:
            return Taylor([v0])
        y0, x0 = self._head(), x._head()
        return self._integrate(v0, (x0 * self._dot() - y0 * x._dot()) / (x0 * x0 + y0 * y0))

    def __abs__(self):
        s = self.c[0] >= 0
        if isinstance(s, (bool, np.bool_)):
            return self if s else -self
        return self * (self.c[0] / abs(self.c[0]))   # symbolic: sign(c0) as c0/|c0|

    def derivative(self, k):
        """d^k/dt^k of the value."""
        return self.c[k] * float(math.factorial(k))


def _taylor_value(v, n):
    return v if isinstance(v, Taylor) else Taylor([v] + [0.0] * (n - 1))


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
        self.mass, self.gravity = float(mass), float(gravity)
        self.inertia = np.diag([1.2416] * 3) if inertia is None else np.asarray(inertia, float)
        if self.inertia.size == 3:
            self.inertia = np.diag(self.inertia.reshape(3))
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


# --------------------------------------------------------------------------
# The LeafSystem
# --------------------------------------------------------------------------
@TemplateSystem.define("PathFollowingController_")
def PathFollowingController_(T):

    class Impl(LeafSystem_[T]):
        """Feedback (3.7)-(3.8) with the dynamic extension (3.3).

        Input ``plant_state`` (12): (x, v, Phi, Omega) of the Euler-angle VehiclePlant.
        Continuous state (2): (zeta, zeta_dot).  Outputs ``control`` (4) =
        (zeta, tau) for the plant and ``path_outputs`` (4) = (h1, h2, h3, h4).
        ubar is computed once per context (a cache entry shared by the ``control``
        output and the time derivatives).

        Scalar types: float, AutoDiffXd (``ToAutoDiffXd()``; exact derivatives, so
        ``Linearize`` works; the singularity checks run on the values and raise
        SingularConfigurationError as for floats) and Expression (``ToSymbolic()``;
        the law is straight-line arithmetic, D^-1 by Cramer's rule; there are no
        values, so the singularity checks are skipped).

        .. pydrake_system::

            name: PathFollowingController
            input_ports:
            - plant_state
            output_ports:
            - control
            - path_outputs
        """

        def _construct(self, law=None, zeta0=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if law is None:
                raise ValueError("PathFollowingController needs a PathFollowingLaw")
            self.law = law
            z0 = law.mass * law.gravity if zeta0 is None else float(zeta0)
            self._zeta0 = z0
            self.DeclareContinuousState(BasicVector_[T](np.array([z0, 0.0])))
            self.state_port = self.DeclareVectorInputPort("plant_state", 12)
            deps = {self.all_input_ports_ticket(), self.xc_ticket()}
            self._ubar_cache = self.DeclareCacheEntry(
                "ubar", ValueProducer(allocate=lambda: AbstractValue.Make(object()),
                                      calc=self._calc_ubar),
                prerequisites_of_calc={self.input_port_ticket(self.state_port.get_index()),
                                       self.xc_ticket()})
            self.DeclareVectorOutputPort("control", 4, self._calc_control,
                                         prerequisites_of_calc=deps)
            self.DeclareVectorOutputPort("path_outputs", 4, self._calc_outputs,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, zeta0=other._zeta0, converter=converter)

        def _chi(self, context):
            s = self.state_port.Eval(context)
            z = context.get_continuous_state_vector().CopyToVector()
            return np.concatenate([s, z])

        def _calc_ubar(self, context, value):
            chi = self._chi(context)
            value.set_value(self.law.control(chi, context.get_time()))

        def _ubar(self, context):
            return self._ubar_cache.Eval(context)

        def set_extension(self, context, zeta, zeta_dot=0.0):
            context.SetContinuousState(np.array([zeta, zeta_dot], dtype=float))

        def DoCalcTimeDerivatives(self, context, derivatives):
            z = context.get_continuous_state_vector().CopyToVector()
            u = self._ubar(context)
            derivatives.get_mutable_vector().SetFromVector(np.array([z[1], u[0]]))

        def _calc_control(self, context, output):
            z = context.get_continuous_state_vector().CopyToVector()
            u = self._ubar(context)
            output.SetFromVector(np.array([z[0], u[1], u[2], u[3]]))

        def _calc_outputs(self, context, output):
            chi = self._chi(context)
            output.SetFromVector(self.law.outputs(chi))

        def compiled_guards(self, context):
            """The law's run-time conditions as guards (for :mod:`se3drake.compiled`):
            zeta, cos(phi), cos(theta) away from 0 (Lemma 3.2.1).  The float check's
            cond(D) < MAX_CONDITION has no straight-line form and is not generated; a
            D that becomes singular shows as a non-finite derivative instead."""
            chi = self._chi(context)
            law = self.law
            return [Guard(abs(chi[12]), MIN_ZETA_RATIO * law.mass * law.gravity,
                          "zeta = {value:.3g} ~ 0 (D singular, Lemma 3.2.1)"),
                    Guard(abs(np.cos(chi[6])), MIN_COS,
                          "|cos(phi)| = {value:.3g} ~ 0 (D singular, Lemma 3.2.1)"),
                    Guard(abs(np.cos(chi[7])), MIN_COS,
                          "|cos(theta)| = {value:.3g} ~ 0 (Euler-angle singularity)")]

    return Impl


PathFollowingController = PathFollowingController_[None]


@dataclass
class PathFollowingLoop:
    diagram: object
    plant: object
    controller: object
    loggers: dict


def build_path_following_loop(plant, law, log=True, log_period=0.0, builder=None):
    """Diagram: Euler VehiclePlant <-> PathFollowingController, with loggers
    ``state`` (plant, 12), ``extension`` (zeta, zeta_dot), ``control`` (4), ``outputs`` (h).
    With ``builder`` the blocks are added to it and ``diagram`` is None."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput
    if plant.representation != "euler":
        raise ValueError("path following needs the Euler-angle plant (representation='euler')")
    b = DiagramBuilder() if builder is None else builder
    b.AddSystem(plant)
    plant.set_name("plant")
    ctrl = b.AddSystem(PathFollowingController(law))
    ctrl.set_name("controller")
    b.Connect(plant.GetOutputPort("state"), ctrl.GetInputPort("plant_state"))
    b.Connect(ctrl.GetOutputPort("control"), plant.GetInputPort("control"))
    loggers = {}
    if log:
        kw = {} if log_period <= 0 else dict(publish_period=log_period)
        loggers["state"] = LogVectorOutput(plant.GetOutputPort("state"), b, **kw)
        loggers["control"] = LogVectorOutput(ctrl.GetOutputPort("control"), b, **kw)
        loggers["outputs"] = LogVectorOutput(ctrl.GetOutputPort("path_outputs"), b, **kw)
    return PathFollowingLoop(b.Build() if builder is None else None, plant, ctrl, loggers)


def set_loop_state(loop, root_context, chi):
    """Set the 14-vector chi: plant (x, v, Phi, Omega) and controller (zeta, zeta_dot)."""
    chi = np.asarray(chi, dtype=float)
    loop.plant.GetMyContextFromRoot(root_context).SetContinuousState(chi[0:12])
    loop.controller.GetMyContextFromRoot(root_context).SetContinuousState(chi[12:14])
