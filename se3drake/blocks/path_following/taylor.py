"""Truncated Taylor jets and the small generic linear algebra (Cramer solves, determinants,
gains from poles) that the path-following law uses to compute the Lie derivatives of its
outputs (3.2) and the feedback (3.7)-(3.8) for float, AutoDiff and symbolic scalars.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake import symbolic as sym
from pydrake.autodiffutils import AutoDiffXd

from se3drake.core._system import scalar_value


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
