"""Minimum-snap polynomial references through waypoints, with the exact derivatives of the
stored polynomials up to the snap.
"""

import bisect
import math
from dataclasses import dataclass, field

import numpy as np
import pydrake.symbolic as sym
from pydrake.solvers import MathematicalProgram, Solve, SolverId, SolverOptions

from se3drake.blocks.reference._common import (
    PeakAcceleration,
    _expr,
    _finish,
    _finite,
    _is_float,
    _time,
    _value,
)
from se3drake.blocks.reference.analytic import YAW, _check_reachable
from se3drake.blocks.reference.trajectory import REFERENCE_SIZE
from se3drake.core.checks import vector3
from se3drake.core.limits import check_magnitude


# --------------------------------------------------------------------------
# minimum snap
# --------------------------------------------------------------------------
def _falling(k, r):
    """k (k-1) ... (k-r+1), the factor of s^(k-r) in d^r/ds^r s^k."""
    out = 1.0
    for i in range(r):
        out *= k - i
    return out


def _derivative_row(n, r, s):
    """Row vector D with D @ c = d^r/ds^r sum_k c_k s^k at s (s = 0 or 1)."""
    row = np.zeros(n)
    for k in range(r, n):
        row[k] = _falling(k, r) * (s ** (k - r) if k > r else 1.0)
    return row


def _snap_gram(n):
    """Q with c^T Q c = int_0^1 (d^4/ds^4 sum_k c_k s^k)^2 ds."""
    Q = np.zeros((n, n))
    for j in range(4, n):
        for k in range(4, n):
            Q[j, k] = _falling(j, 4) * _falling(k, 4) / (j + k - 7)
    return Q


def _horner_list(coefs, s):
    """Horner on a Python list of floats, skipping leading zero coefficients."""
    k = len(coefs) - 1
    while k > 0 and coefs[k] == 0.0:
        k -= 1
    acc = coefs[k]
    for i in range(k - 1, -1, -1):
        acc = acc * s + coefs[i]
    return acc


@dataclass
class Waypoints:
    """Minimum-snap path through waypoints, rest to rest (Mellinger and Kumar 2011).

    Give either ``times`` (one per waypoint, strictly increasing) or a cruise
    ``speed`` (then times[0] = 0 and segment i lasts |p_(i+1) - p_i| / speed, twice
    that for the first and the last segment; see the module doc).  For t <
    times[0] the reference holds points[0]; for t >= times[-1] it holds points[-1].

    Attributes:
        points: waypoints (m), a list of >= 2 3-vectors.
        times: their times (s), or empty to use ``speed``.
        speed: cruise speed (m/s) when times is empty; must be 0 when times are given.
        yaw: constant yaw (rad), used when ``yaws`` is empty.
        yaws: yaw per waypoint (rad), or empty; interpolated by the same
            minimum-snap QP (as given: angles are not unwrapped).
        degree: polynomial degree per segment (>= 7; default 9, see the module doc).

    ``check()`` solves the QP (and is called by ReferenceTrajectory); call it again
    after changing a field.
    """
    points: list[list[float]] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    speed: float = 0.0
    yaw: float = 0.0
    yaws: list[float] = field(default_factory=list)
    degree: int = 9

    # -- validation ------------------------------------------------------
    def _key(self):
        return repr((self.points, self.times, self.speed, self.yaw, self.yaws, self.degree))

    def check(self):
        """Validate, allocate times, solve the QP (cached until a field changes)."""
        key = self._key()
        if getattr(self, "_solved_key", None) == key:
            return self
        o = "Waypoints"
        try:
            npts = len(self.points)
        except TypeError:
            raise ValueError(f"{o}.points must be a list of 3-vectors, got "
                             f"{self.points!r}") from None
        if npts < 2:
            raise ValueError(f"{o}.points needs at least 2 waypoints, got {npts}")
        P = np.array([vector3(o, f"points[{i}]", p) for i, p in enumerate(self.points)])
        for i, p in enumerate(P):
            check_magnitude(p, f"{o}.points[{i}]")
        if isinstance(self.degree, (bool, str)) or int(self.degree) != self.degree:
            raise ValueError(f"{o}.degree must be an integer, got {self.degree!r}")
        d, N = int(self.degree), npts - 1
        if not 7 <= d <= 15:
            raise ValueError(f"{o}.degree must be between 7 and 15, got {self.degree!r}")
        if (d + 1) * N < 6 * N + 4:
            raise ValueError(f"{o}.degree = {d} is too low for {N} segment(s): rest to rest "
                             "with continuity up to snap needs degree >= 9 for one segment "
                             "(>= 7 from two segments on)")
        if len(self.times) > 0:
            if len(self.times) != npts:
                raise ValueError(f"{o}.times has {len(self.times)} entries but points has "
                                 f"{npts}: give one time per waypoint")
            if self.speed != 0.0:
                raise ValueError(f"{o}: give either times or speed, not both (times has "
                                 f"{len(self.times)} entries, speed = {self.speed!r})")
            times = np.array([_finite(o, f"times[{i}]", v) for i, v in enumerate(self.times)])
            for i in range(1, npts):
                if not times[i] > times[i - 1]:
                    raise ValueError(f"{o}.times must increase strictly: times[{i}] = "
                                     f"{times[i]:g} <= times[{i - 1}] = {times[i - 1]:g}")
        else:
            try:
                speed = float(self.speed)
            except (TypeError, ValueError):
                speed = math.nan
            if not (math.isfinite(speed) and speed > 0):
                raise ValueError(f"{o}.speed must be a finite number > 0 when times is empty, "
                                 f"got {self.speed!r}")
            dist = np.linalg.norm(np.diff(P, axis=0), axis=1)
            for i in range(N):
                if not dist[i] > 0:
                    raise ValueError(f"{o}.points[{i + 1}] equals points[{i}]: segment {i} has "
                                     "zero length, so speed gives it no time; give times")
            h = dist / speed
            h[0] *= 2.0
            if N > 1:
                h[-1] *= 2.0
            times = np.concatenate([[0.0], np.cumsum(h)])
        _check_reachable(o, times, "times" if len(self.times) > 0 else "speed", self.speed)
        yaw = _finite(o, "yaw", self.yaw)
        if len(self.yaws) > 0:
            if len(self.yaws) != npts:
                raise ValueError(f"{o}.yaws has {len(self.yaws)} entries but points has "
                                 f"{npts}: give one yaw per waypoint, or none")
            Y = np.array([_finite(o, f"yaws[{i}]", v) for i, v in enumerate(self.yaws)])
        else:
            Y = None
        self._solve(P, times, Y, yaw, d)
        self._solved_key = key
        return self

    # -- the QP ----------------------------------------------------------
    def qp_matrices(self):
        """(H, A, B) of the QP per axis, in the stacked normalised coefficients z:
        minimise z^T H z subject to A z = B[:, axis] (the snap integral is
        hbar^-7 z^T H z with hbar the mean segment time).  For tests and inspection."""
        self.check()
        return self._qp

    def _build_qp(self, times, values):
        """H, A, B for waypoint values (npts, naxes) at ``times``."""
        N, n = len(times) - 1, self.degree + 1
        h = np.diff(times)
        hbar = float(np.mean(h))
        hn = h / hbar
        Q = _snap_gram(n)
        H = np.zeros((N * n, N * n))
        for i in range(N):
            H[i * n:(i + 1) * n, i * n:(i + 1) * n] = Q / hn[i] ** 7
        rows, rhs = [], []

        def add(entries, value):
            row = np.zeros(N * n)
            for i, vec in entries:
                row[i * n:(i + 1) * n] += vec
            rows.append(row)
            rhs.append(value)

        zero = np.zeros(values.shape[1])
        for i in range(N):  # waypoints at both ends of each segment
            add([(i, _derivative_row(n, 0, 0.0))], values[i])
            add([(i, _derivative_row(n, 0, 1.0))], values[i + 1])
        for r in range(1, 5):  # rest at both ends
            add([(0, _derivative_row(n, r, 0.0))], zero)
            add([(N - 1, _derivative_row(n, r, 1.0) / hn[N - 1] ** r)], zero)
        for i in range(N - 1):  # continuity of d^r/dt^r (in units of hbar^-r)
            for r in range(1, 5):
                add([(i, _derivative_row(n, r, 1.0) / hn[i] ** r),
                     (i + 1, -_derivative_row(n, r, 0.0) / hn[i + 1] ** r)], zero)
        A, B = np.array(rows), np.array(rhs)
        scale = np.max(np.abs(A), axis=1)  # unit rows: Drake's default feasibility
        return H, A / scale[:, None], B / scale[:, None], hbar  # tolerance is 1e-12

    def _solve(self, P, times, Y, yaw, d):
        N, n = len(P) - 1, d + 1
        values = P if Y is None else np.column_stack([P, Y])
        naxes = values.shape[1]
        # Solve for (values - offset) / scale (the QP is linear in the data), so the
        # residuals are relative to the waypoints' extent.
        offset = values[0].copy()
        scale = max(1.0, float(np.max(np.abs(values - offset))))
        H, A, B, hbar = self._build_qp(times, (values - offset) / scale)
        # One program per axis (same H and A, different data): Drake's direct KKT solve
        # grows like the cube of the size, so four small programs beat one big one.
        options = SolverOptions()
        options.SetOption(SolverId("EqConstrainedQP"), "FeasibilityTol", 1e-10)
        Z = np.zeros((N * n, naxes))
        for axis in range(naxes):
            prog = MathematicalProgram()
            z = prog.NewContinuousVariables(N * n, f"c{axis}")
            prog.AddQuadraticCost(2.0 * H, np.zeros(N * n), z, is_convex=True)
            prog.AddLinearEqualityConstraint(A, B[:, axis], z)
            result = Solve(prog, None, options)
            if not result.is_success():
                raise ValueError(
                    f"Waypoints: the minimum-snap QP failed ({result.get_solver_id().name()}: "
                    f"{result.get_solution_result()}); times = {times.tolist()}")
            Z[:, axis] = result.GetSolution(z)
        residual = np.max(np.abs(A @ Z - B))
        if not residual < 1e-8:
            raise ValueError(f"Waypoints: the minimum-snap QP's constraints hold only to "
                             f"{residual:.3g} (ill-conditioned times {times.tolist()}?)")
        Z *= scale
        Z[0::n] += offset  # the constant coefficient of every segment
        self._qp = self._build_qp(times, values)[:3]
        self._solver = result.get_solver_id().name()
        self._hbar = hbar
        self._times = times
        self._tlist = times.tolist()
        self._h = np.diff(times)
        #: normalised coefficients, shape (N, naxes, n)
        self._coefs = Z.reshape(N, n, naxes).transpose(0, 2, 1).copy()
        # M[i] (18, n): jet = M[i] @ (1, s, s^2, ...) on segment i.
        self._M = []
        for i in range(N):
            M = np.zeros((REFERENCE_SIZE, n))
            for r in range(5):
                for j in range(3):
                    c = self._coefs[i, j]
                    M[3 * r + j, :n - r] = [c[k + r] * _falling(k + r, r)
                                            for k in range(n - r)]
                    M[3 * r + j] /= self._h[i] ** r
            for r in range(3):
                if Y is None:
                    M[YAW + r, 0] = yaw if r == 0 else 0.0
                else:
                    c = self._coefs[i, 3]
                    M[YAW + r, :n - r] = [c[k + r] * _falling(k + r, r) for k in range(n - r)]
                    M[YAW + r] /= self._h[i] ** r
            self._M.append(M)
        self._Mlist = [[row.tolist() for row in M] for M in self._M]
        y0, y1 = (yaw, yaw) if Y is None else (Y[0], Y[-1])
        self._hold = ([*P[0], *[0.0] * 12, y0, 0.0, 0.0], [*P[-1], *[0.0] * 12, y1, 0.0, 0.0])

    # -- evaluation ------------------------------------------------------
    @property
    def breaks(self):
        """The waypoint times actually used (s)."""
        self.check()
        return self._times.copy()

    @property
    def solver_name(self):
        self.check()
        return self._solver

    def end_time(self):
        self.check()
        return float(self._times[-1])

    def jet(self, t):
        """The 18-vector at time t (float, AutoDiffXd or Expression)."""
        if not hasattr(self, "_M"):
            self.check()
        t = _time(t)
        tl = self._tlist
        N = len(tl) - 1
        if isinstance(t, sym.Expression):
            return self._jet_symbolic(t)
        i = bisect.bisect_right(tl, _value(t)) - 1
        if i < 0:
            return _finish(self._hold[0], t)
        if i >= N:
            return _finish(self._hold[1], t)
        s = (t - tl[i]) / self._h[i]
        if _is_float(t):
            return self._M[i] @ (s ** np.arange(self.degree + 1))
        return _finish([_horner_list(row, s) for row in self._Mlist[i]], t)

    def segment_jet(self, i, s):
        """The 18-vector of segment i's polynomials at normalised time s (no clamping:
        ``s = 1`` gives the left limit at waypoint i + 1, ``s = 0`` the right limit at i)."""
        self.check()
        return self._M[i] @ (float(s) ** np.arange(self.degree + 1))

    @property
    def coefficients(self):
        """Solution of the QP, shape (segments, axes, degree + 1): segment i, axis
        (x, y, z[, yaw]) is sum_k c[i, axis, k] s^k, s = (t - t_i)/h_i."""
        self.check()
        return self._coefs.copy()

    def _jet_symbolic(self, t):
        tl = self._tlist
        N = len(tl) - 1
        seg = [[_horner_list(row, (t - tl[i]) * (1.0 / self._h[i])) for row in self._Mlist[i]]
               for i in range(N)]
        out = []
        for k in range(REFERENCE_SIZE):
            e = _expr(self._hold[1][k])
            for i in range(N - 1, -1, -1):
                e = sym.if_then_else(t < tl[i + 1], _expr(seg[i][k]), e)
            out.append(sym.if_then_else(t < tl[0], _expr(self._hold[0][k]), e))
        return np.array(out, dtype=object)

    def snap_cost(self):
        """int |d4x_d/dt4|^2 dt over the reference (the three position axes)."""
        self.check()
        H = self._qp[0]
        N, n = len(self._M), self.degree + 1
        z = self._coefs[:, :3, :].transpose(0, 2, 1).reshape(N * n, 3)
        return float(np.einsum("ia,ij,ja->", z, H, z)) / self._hbar ** 7

    def to_piecewise_polynomial(self):
        """x_d(t) as a Drake PiecewisePolynomial (3 rows, floats; derivative() works)."""
        from pydrake.polynomial import Polynomial
        from pydrake.trajectories import PiecewisePolynomial
        self.check()
        polys = []
        for i in range(len(self._M)):
            scale = self._h[i] ** -np.arange(self.degree + 1)
            polys.append(np.array([[Polynomial(self._coefs[i, j] * scale)] for j in range(3)]))
        return PiecewisePolynomial(polys, self._tlist)

    def peak_acceleration(self):
        """Per-axis max |a_d| over the reference: candidates are the roots of the jerk
        polynomial in each segment plus a 65-point grid per segment (a safety net)."""
        self.check()
        from numpy.polynomial import polynomial as npoly
        best = np.zeros(3)
        when = np.full(3, float(self._times[0]))
        down, down_t = 0.0, float(self._times[0])
        grid = np.linspace(0.0, 1.0, 65)
        for i, M in enumerate(self._M):
            for j in range(3):
                cand = [grid]
                jerk = np.trim_zeros(M[9 + j], "b")
                if jerk.size > 1:
                    roots = npoly.polyroots(jerk)
                    real = roots[np.abs(roots.imag) < 1e-7].real
                    cand.append(real[(real > 0.0) & (real < 1.0)])
                s = np.concatenate(cand)
                a = npoly.polyval(s, M[6 + j])
                k = int(np.argmax(np.abs(a)))
                if abs(a[k]) > best[j]:
                    best[j], when[j] = abs(a[k]), self._times[i] + s[k] * self._h[i]
                if j == 2:
                    k = int(np.argmax(a))
                    if a[k] > down:
                        down, down_t = float(a[k]), self._times[i] + s[k] * self._h[i]
        return PeakAcceleration(best, when, down, float(down_t))
