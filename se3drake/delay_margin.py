"""Sampled-data loops with a delayed sample-and-hold: exact discretisation, delay margin.

    se3drake delay-margin SCENARIO.yaml [--out DIR] [--scale-gains NAME=f1,f2,...]
                                        [--max-delay S] [--no-simulate]

A scenario's ``sample_and_hold: {period: h, delay: d, channels: [...]}`` puts a
:class:`~se3drake.sample_and_hold.SampleAndHoldDelay` on some command channels:
``y(t) = u(k h)`` for the largest k with ``k h <= t - d``.  Everything else in the
loop is continuous.  The analysis:

1. **The continuous part, opened at the hold.**  ``build_position_loop(...,
   cut_sample_and_hold=True)`` gives the loop with input ``hold_output`` (the held
   channels, w) and output ``hold_input`` (what the block would sample, y).  At the
   hover equilibrium (plant as in :mod:`se3drake.stability`, actuator states at
   ``model.equilibrium_state(m g, 0, 0, 0)``, a complementary filter at
   ``R_hat = Rbar, b_hat = b``; w fixed at the held channels' hover value, checked
   to be what the block samples there) Drake's ``Linearize`` (AutoDiffXd, exact)
   gives ``dx/dt = A x + B w``, ``y = C x + D w``.  The attitude coordinates are then
   reduced to the tangent space of SO(3) / S^3 exactly as in
   :mod:`se3drake.stability` (``loop_bases``); the manifold is invariant whatever w
   is, so in the basis ``[T N]`` the normal rows of A (lower left) and of B vanish
   (checked: ``input_normal_leak``) and the normal block only contributes the
   spurious discrete eigenvalues ``exp(A_n h)``.

2. **One period, exactly.**  Write ``d = q h + r`` (``q = floor(d/h)``, ``0 <= r < h``,
   :func:`~se3drake.sample_and_hold.delay_split`) and ``s_k = y(k h)`` for the sample
   taken at ``k h``.  The block's output changes at ``j h + d = (j + q) h + r``, to
   ``s_j``.  On the period ``[k h, (k+1) h)`` that gives:

   * on ``[k h, k h + r)``: the last change was at ``(k - 1) h + r``, to ``s_{k-1-q}``;
   * on ``[k h + r, (k+1) h)``: the change at ``k h + r``, to ``s_{k-q}``.

   (For r = 0 the first piece is empty and w = ``s_{k-q}`` on the whole period.)
   w is piecewise constant, so with the zero-order-hold pieces
   ``Phi(tau) = e^{A tau}``, ``Gamma(tau) = int_0^tau e^{A s} ds B``:

       x((k+1) h) = Phi(h) x(k h) + Phi(h - r) Gamma(r) s_{k-1-q} + Gamma(h - r) s_{k-q}.

   ``Phi(r), Gamma(r)`` and ``Phi(h-r), Gamma(h-r)`` are Drake's
   ``DiscreteTimeApproximation`` of the continuous part over r and h - r
   (:func:`zoh`; :func:`zoh_expm` is the same from a matrix exponential, the tests
   check they agree), and ``Phi(h) = Phi(h - r) Phi(r)``.  The sample at ``k h``
   reads the block's input before the update at that instant, when w still holds
   ``s_{k-1-q}``:  ``s_k = C x(k h) + D s_{k-1-q}``.  (D = 0 in these loops; it is
   kept for generality.)

3. **The augmented state** ``z_k = (x(k h), s_{k-1}, ..., s_{k-1-q})`` (the block's
   buffer of q + 1 samples) obeys ``z_{k+1} = M z_k`` with (:func:`sampled_data_matrix`)

       s_k        = C x + D s_{k-1-q}
       x_{k+1}    = Phi(h) x + Phi(h-r) Gamma(r) s_{k-1-q} + Gamma(h-r) [s_k if q = 0 else s_{k-q}]
       buffer'    = (s_k, s_{k-1}, ..., s_{k-q}).

   The loop is asymptotically stable iff the spectral radius of M is < 1.  M depends
   continuously on d (at ``r -> h`` the formula tends to the one with ``q + 1, r = 0``;
   the extra buffer slot adds an eigenvalue 0), so the spectral radius is a
   continuous function of the delay.  Eigenvalues within 1e-9 of the unit circle
   are reported as neutral.  Checks: for d = 0, M is the plain ZOH loop
   ``Phi(h) + Gamma(h) C`` (plus zeros); as h -> 0 its eigenvalues tend to
   ``exp(lambda h)`` of the continuous loop ``A + B C``; the scalar loop
   ``dx/dt = -a x + b w, w = -k x`` has the characteristic polynomial
   ``z^{q+1} (z - Phi(h)) + k (Gamma(h-r) z + Phi(h-r) Gamma(r))`` (tests).

4. **Delay margin** (:func:`max_stable_delay`): the largest d such that *every*
   delay in [0, d] gives a stable loop.  Stability need not be monotone in d (a
   lightly damped mode fed back with a delay gains or loses damping as the delay
   shifts the phase; stability can return at larger delays, see the tests), so the
   margin is the *first* loss of stability: a scan of the spectral radius on a grid
   (step h/8 unless told), a golden-section search for the maximum of the spectral
   radius around every local maximum on the grid (a window of instability narrower
   than the grid step is not missed if the radius is unimodal there), then
   bisection of the first crossing.  The scan goes on past the crossing and reports
   the grid's stable intervals, so a return to stability is shown, not counted.

5. **Gain scaling** (``--scale-gains tracker.KR=0.5,1,2``): the margin per factor
   (a dotted scenario field; lists are scaled entry by entry).

6. **Simulation cross-check** (:func:`simulation_check`): the real loop (the
   SampleAndHoldDelay in place, nothing linearised) from a small perturbation of
   hover, at 0.8 and 1.25 times the margin: the deviation must decay, then grow, at
   rates close to ``ln(rho) / h``.

Outputs: ``DIR/delay_margin.json`` (``max_stable_delay_s``, ``sample_period_s``,
``scenario_delay_s``, ``spectral_radius_at_scenario_delay``,
``stable_at_scenario_delay``, ``curve`` when scaling, ``simulation_check``, ...),
``DIR/delay_margin.md``, ``DIR/spectral_radius.png`` and (scaling)
``DIR/gain_scaling.png``, (simulation) ``DIR/simulation_check.png``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
from pydrake.systems.analysis import DiscreteTimeApproximation
from pydrake.systems.primitives import Linearize, LinearSystem

from .sample_and_hold import delay_split

#: | |z| - 1 | below this is "on the unit circle" (neutral).
NEUTRAL_TOL = 1e-9
#: delays are bisected to this (s).
DELAY_TOL = 1e-7


# --------------------------------------------------------------------------------------
# Zero-order-hold pieces and the one-period map
# --------------------------------------------------------------------------------------

def zoh(A, B, tau):
    """(Phi, Gamma) = (e^{A tau}, int_0^tau e^{A s} ds B) by Drake's
    ``DiscreteTimeApproximation`` (zero-order hold); (I, 0) for tau = 0."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = B.shape
    if tau <= 0.0:
        return np.eye(n), np.zeros((n, m))
    sys = LinearSystem(A, B, np.zeros((0, n)), np.zeros((0, m)))
    dsys = DiscreteTimeApproximation(sys, float(tau))
    return np.array(dsys.A()), np.array(dsys.B()).reshape(n, m)


def expm(M):
    """Matrix exponential by scaling and squaring of a Taylor series (exact to
    round-off for the small matrices here; numpy has no expm and scipy is not a
    dependency)."""
    M = np.asarray(M, dtype=float)
    nrm = np.max(np.sum(np.abs(M), axis=1), initial=0.0)
    s = max(0, int(math.ceil(math.log2(nrm / 0.25))) if nrm > 0.25 else 0)
    X = M / 2.0 ** s
    E = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for k in range(1, 30):
        term = term @ X / k
        E = E + term
        if np.max(np.abs(term), initial=0.0) < 1e-18 * max(1.0, np.max(np.abs(E))):
            break
    for _ in range(s):
        E = E @ E
    return E


def zoh_expm(A, B, tau):
    """(Phi, Gamma) from ``expm([[A, B], [0, 0]] tau)`` (the check of :func:`zoh`)."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = B.shape
    Mx = np.zeros((n + m, n + m))
    Mx[:n, :n] = A
    Mx[:n, n:] = B
    E = expm(Mx * float(tau))
    return E[:n, :n], E[:n, n:]


def sampled_data_matrix(A, B, C, D, period, delay, zoh_fn=zoh):
    """M with ``z_{k+1} = M z_k``, ``z_k = (x(k h), s_{k-1}, ..., s_{k-1-q})``.

    The exact one-period map of ``dx/dt = A x + B w``, ``y = C x + D w`` with w the
    output of a SampleAndHoldDelay(period h, delay d) fed by y (module doc, 2-3).
    Returns (M, q, r).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    m = B.shape[1]
    C = np.asarray(C, dtype=float).reshape(m, n)
    D = np.asarray(D, dtype=float).reshape(m, m)
    h = float(period)
    q, r = delay_split(h, float(delay))
    Phi_r, Gam_r = zoh_fn(A, B, r)
    Phi_2, Gam_2 = zoh_fn(A, B, h - r)
    Phi_h = Phi_2 @ Phi_r
    G_old = Phi_2 @ Gam_r            # multiplies s_{k-1-q} (held on [kh, kh + r))
    G_new = Gam_2                    # multiplies s_{k-q}   (held on [kh + r, (k+1)h))
    P = q + 1                        # buffer slots: s_{k-1}, ..., s_{k-1-q}
    N = n + m * P
    M = np.zeros((N, N))

    def slot(j):                     # columns of s_{k-j}, j = 1..P
        return slice(n + m * (j - 1), n + m * j)

    # the new sample s_k = C x + D s_{k-1-q}
    S = np.zeros((m, N))
    S[:, :n] = C
    S[:, slot(P)] += D
    # x_{k+1}
    M[:n, :n] = Phi_h
    M[:n, slot(P)] += G_old
    if q == 0:
        M[:n, :] += G_new @ S
    else:
        M[:n, slot(q)] += G_new
    # buffer shift
    M[slot(1), :] = S
    for j in range(2, P + 1):
        M[slot(j), slot(j - 1)] = np.eye(m)
    return M, q, r


def spectrum(M):
    """(eigenvalues sorted by decreasing modulus, spectral radius)."""
    lam = np.linalg.eigvals(M) if M.size else np.zeros(0, dtype=complex)
    lam = lam[np.argsort(-np.abs(lam))]
    return lam, float(np.max(np.abs(lam), initial=0.0))


# --------------------------------------------------------------------------------------
# The continuous part of a scenario's loop, opened at the hold
# --------------------------------------------------------------------------------------

@dataclass
class OpenLoop:
    """The continuous part at hover, tangent-reduced (see module doc, 1).

    ``A, B, C, D``: ``dx/dt = A x + B w``, ``y = C x + D w`` in tangent coordinates;
    ``A_n``: the normal block (spurious); ``period``: h of the scenario's hold.
    """
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    A_n: np.ndarray
    period: float
    channels: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @classmethod
    def from_matrices(cls, A, B, C, D=None, period=1.0, channels=()):
        A = np.atleast_2d(np.asarray(A, dtype=float))
        B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
        m = B.shape[1]
        C = np.asarray(C, dtype=float).reshape(m, A.shape[0])
        D = np.zeros((m, m)) if D is None else np.asarray(D, dtype=float).reshape(m, m)
        return cls(A, B, C, D, np.zeros((0, 0)), float(period), list(channels), {})

    def matrix(self, delay, period=None):
        return sampled_data_matrix(self.A, self.B, self.C, self.D,
                                   self.period if period is None else period, delay)[0]

    def radius(self, delay, period=None):
        return spectrum(self.matrix(delay, period))[1]

    def continuous_closed_loop(self):
        """A + B (I - D)^-1 C: the loop with the hold replaced by a wire (h -> 0, d = 0)."""
        m = self.D.shape[0]
        return self.A + self.B @ np.linalg.solve(np.eye(m) - self.D, self.C)


def linearize_ports(diagram, context, input_port, output_port, equilibrium_tol=1e-8):
    """(A, B, C, D) of Drake's ``Linearize`` from one input port to one output port
    (names or ports; the context carries the operating point and the input's value)."""
    ip = diagram.GetInputPort(input_port) if isinstance(input_port, str) else input_port
    op = diagram.GetOutputPort(output_port) if isinstance(output_port, str) else output_port
    lin = Linearize(diagram, context, input_port_index=ip.get_index(),
                    output_port_index=op.get_index(),
                    equilibrium_check_tolerance=equilibrium_tol)
    return (np.array(lin.A()), np.array(lin.B()), np.array(lin.C()), np.array(lin.D()))


def build_cut_loop(scenario, log=False):
    """The scenario's loop opened at its sample-and-hold (kwargs as simulate.build)."""
    from .position_loop import build_position_loop
    from .scenario import validate
    from .simulate import make_plant
    validate(scenario)
    extra = {}
    if scenario.estimator is not None:
        extra.update(estimator=scenario.estimator, sensors=scenario.sensors)
    if getattr(scenario, "disturbance", None) is not None:
        extra.update(disturbance=scenario.disturbance)
    if getattr(scenario, "actuator", None) is not None:
        extra.update(actuator=scenario.actuator)
    return build_position_loop(make_plant(scenario), scenario.translational,
                               scenario.extraction, scenario.tracker,
                               target_position=scenario.target_position, log=log,
                               log_period=scenario.simulation.log_period,
                               sample_and_hold=scenario.sample_and_hold,
                               cut_sample_and_hold=True, **extra)


def _channel_names(scenario):
    from .actuator import CONTROL_NAMES
    act = getattr(scenario, "actuator", None)
    return tuple(act.command_names) if act is not None else CONTROL_NAMES


def hover_hold_value(scenario, loop):
    """The held channels' values at hover: of u = (m g, 0, 0, 0), or of the actuator's
    hover command (:func:`~se3drake.position_loop.hover_command`)."""
    from .actuator import hover_control
    plant = loop.plant
    idx = list(loop.sample_and_hold.channel_indices)
    if loop.actuator is not None:
        from .position_loop import hover_command
        full = hover_command(loop.actuator.model, plant)
    else:
        full = hover_control(plant.mass, plant.gravity)
    return np.asarray(full, dtype=float)[idx]


def _check_analysable(scenario):
    from .stability import linearizable
    if getattr(scenario, "sample_and_hold", None) is None:
        raise ValueError(f"{scenario.name}: no sample_and_hold: nothing to discretise "
                         "(add sample_and_hold: {period: h, delay: d, channels: [...]})")
    sc = copy.copy(scenario)
    sc.sample_and_hold = None
    why = linearizable(sc)
    if why is not None:
        raise ValueError(f"{scenario.name}: not analysed: {why}")


def open_loop(scenario, equilibrium_tol=1e-8):
    """The scenario's :class:`OpenLoop` (module doc, 1)."""
    from .stability import (analysis_scenario, loop_bases, reduce_to_tangent,
                            set_equilibrium, state_layout)
    _check_analysable(scenario)
    sc, removed = analysis_scenario(scenario)
    loop = build_cut_loop(sc)
    diagram = loop.diagram
    ctx = diagram.CreateDefaultContext()
    eq = set_equilibrium(sc, loop, ctx)
    w_hover = hover_hold_value(sc, loop)
    port_w = diagram.GetInputPort("hold_output")
    port_y = diagram.GetOutputPort("hold_input")
    w = w_hover.copy()
    for _ in range(20):                # the fixed point of the hold (D != 0 needs it)
        port_w.FixValue(ctx, w)
        y = np.array(port_y.Eval(ctx))
        if np.max(np.abs(y - w), initial=0.0) <= 1e-12 * max(1.0, np.max(np.abs(w))):
            break
        w = y
    f = diagram.EvalTimeDerivatives(ctx).CopyToVector()
    if np.max(np.abs(f)) > equilibrium_tol:
        raise ValueError(
            f"{scenario.name}: hover with the held channels at {w.tolist()} is not an "
            f"equilibrium of the loop (max |dx/dt| = {np.max(np.abs(f)):.3g})")
    A, B, C, D = linearize_ports(diagram, ctx, port_w, port_y, equilibrium_tol)
    T, N, groups = loop_bases(loop, ctx, eq["attitude"], eq["estimate"])
    A_t, A_n, resid = reduce_to_tangent(A, T, N)
    Bas = np.hstack([T, N])
    Bx = np.linalg.solve(Bas, B)
    k = T.shape[1]
    leak = float(np.max(np.abs(Bx[k:, :]), initial=0.0))
    names = _channel_names(sc)
    channels = [names[i] for i in loop.sample_and_hold.channel_indices]
    info = {
        "tangent_dimension": int(k),
        "embedding_dimension": int(A.shape[0]),
        "held_channels": channels,
        "hold_value": w.tolist(),
        "hover_hold_value": w_hover.tolist(),
        "hover_hold_mismatch": float(np.max(np.abs(w - w_hover), initial=0.0)),
        "max_abs_state_derivative": float(np.max(np.abs(f))),
        "max_abs_D": float(np.max(np.abs(D), initial=0.0)),
        "tangent_invariance_residual": resid,
        "input_normal_leak": leak,
        "groups": [(g, list(ix)) for g, ix in groups],
        "removed_for_analysis": removed,
        "embedding": (A, B, C, D),
        "tangent_basis": T,
        "layout": {sys.get_name(): (sl.start, sl.stop)
                   for sys, sl in state_layout(diagram, ctx).items()},
    }
    spec = sc.sample_and_hold
    return OpenLoop(A_t, Bx[:k, :], C @ T, D, A_n, float(spec.period), channels, info)


# --------------------------------------------------------------------------------------
# Delay margin
# --------------------------------------------------------------------------------------

def _golden_max(f, a, b, tol):
    """Maximise a (locally unimodal) f on [a, b]: (argmax, max)."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return (c, fc) if fc > fd else (d, fd)


def _bisect(f_stable, lo, hi, tol):
    """Largest stable point of [lo, hi] with lo stable and hi unstable (bisection)."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if f_stable(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def _as_open_loop(scenario_or_part):
    return scenario_or_part if isinstance(scenario_or_part, OpenLoop) else \
        open_loop(scenario_or_part)


def default_max_delay(period, scenario_delay=0.0):
    """The scan's upper end when not given: max(50 h, 4 d)."""
    return max(50.0 * period, 4.0 * scenario_delay)


def max_stable_delay(scenario_or_part, period=None, max_delay=None, step=None,
                     tol=DELAY_TOL, beyond=4.0):
    """The largest d such that every delay in [0, d] is stable (module doc, 4).

    Args:
        scenario_or_part: a Scenario with ``sample_and_hold`` or an :class:`OpenLoop`.
        period: h (default: the scenario's).
        max_delay: the scan's end (default :func:`default_max_delay`).
        step: grid step (default h/8).
        beyond: past the first loss of stability at d_u the scan goes on to
            ``min(max_delay, max(beyond d_u, d_u + 8 h))``, to show a return to
            stability (not counted in the margin).
    Returns:
        dict: ``max_stable_delay_s`` (None if d = 0 is already unstable; the scan's end
        if no instability was found, then ``bounded_by_scan_limit``),
        ``first_unstable_delay_s``, ``stable_intervals`` (on the grid),
        ``restabilises``, the grid (``delays_s``, ``spectral_radius``), ...
    """
    part = _as_open_loop(scenario_or_part)
    h = float(part.period if period is None else period)
    d_sc = 0.0
    if not isinstance(scenario_or_part, OpenLoop):
        d_sc = float(scenario_or_part.sample_and_hold.delay)
    dmax = float(default_max_delay(h, d_sc) if max_delay is None else max_delay)
    step = float(h / 8.0 if step is None else step)
    cache = {}

    def rho(d):
        key = round(d, 15)
        if key not in cache:
            cache[key] = part.radius(d, h)
        return cache[key]

    def stable(d):
        return rho(d) < 1.0 - NEUTRAL_TOL

    if not stable(0.0):
        return _margin_result(None, 0.0, [0.0], [rho(0.0)], h, dmax, step, [])
    grid, radii = [], []
    first_unstable = None
    stop = dmax
    d = 0.0
    while d <= stop + 1e-12:
        grid.append(d)
        radii.append(rho(d))
        if first_unstable is None and not stable(d):
            first_unstable = len(grid) - 1
            stop = min(dmax, max(beyond * d, d + 8.0 * h))
        d = len(grid) * step
    if not grid or grid[-1] < stop - 1e-12:
        grid.append(stop)
        radii.append(rho(stop))
        if first_unstable is None and not stable(stop):
            first_unstable = len(grid) - 1
    # thin windows: maximise rho around every grid-local maximum before the crossing
    end = first_unstable if first_unstable is not None else len(grid) - 1
    refined = []
    for i in range(1, end):
        if radii[i] > radii[i - 1] and radii[i] >= radii[i + 1]:
            dm, rm = _golden_max(rho, grid[i - 1], grid[i + 1], tol)
            refined.append({"near_s": grid[i], "max_radius": rm, "at_s": dm})
            if rm >= 1.0 - NEUTRAL_TOL:
                first_unstable_d = dm
                lo, hi = _bisect(stable, grid[i] if dm > grid[i] else grid[i - 1], dm, tol)
                return _margin_result(lo, first_unstable_d, grid, radii, h, dmax, step,
                                      refined, thin_window=True)
    if first_unstable is None:
        return _margin_result(grid[-1], None, grid, radii, h, dmax, step, refined,
                              bounded=True)
    lo, hi = _bisect(stable, grid[first_unstable - 1], grid[first_unstable], tol)
    return _margin_result(lo, hi, grid, radii, h, dmax, step, refined)


def _intervals(grid, radii):
    """Stable intervals [a, b] of the grid (consecutive stable points)."""
    out, start = [], None
    for d, r in zip(grid, radii):
        if r < 1.0 - NEUTRAL_TOL:
            start = d if start is None else start
            last = d
        elif start is not None:
            out.append([start, last])
            start = None
    if start is not None:
        out.append([start, last])
    return out


def _margin_result(margin, first_unstable, grid, radii, h, dmax, step, refined,
                   bounded=False, thin_window=False):
    iv = _intervals(grid, radii)
    after = [i for i in iv if first_unstable is not None and i[0] > first_unstable]
    return {
        "max_stable_delay_s": None if margin is None else float(margin),
        "max_stable_delay_periods": None if margin is None else float(margin / h),
        "first_unstable_delay_s": None if first_unstable is None else float(first_unstable),
        "stable_at_zero_delay": margin is not None,
        "bounded_by_scan_limit": bool(bounded),
        "found_in_thin_window": bool(thin_window),
        "sample_period_s": h,
        "scan": {"step_s": step, "max_delay_s": dmax, "points": len(grid),
                 "local_maxima_refined": refined},
        "stable_intervals": iv,
        "restabilises": bool(after),
        "restabilised_intervals": after,
        "delays_s": [float(d) for d in grid],
        "spectral_radius": [float(r) for r in radii],
    }


# --------------------------------------------------------------------------------------
# Gain scaling
# --------------------------------------------------------------------------------------

def _norm(name):
    return name.replace("_", "").lower()


def _field_name(obj, name):
    if dataclasses.is_dataclass(obj):
        names = [f.name for f in dataclasses.fields(obj)]
    else:
        names = [k for k in vars(obj) if not k.startswith("_")]
    if name in names:
        return name
    hits = [n for n in names if _norm(n) == _norm(name)]
    if len(hits) == 1:
        return hits[0]
    raise ValueError(f"--scale-gains: {type(obj).__name__} has no field {name!r} "
                     f"(fields: {', '.join(names)})")


def _scaled(value, f):
    if isinstance(value, bool) or value is None:
        raise ValueError(f"--scale-gains: cannot scale {value!r}")
    if isinstance(value, (int, float)):
        return float(value) * f
    if isinstance(value, (list, tuple)):
        return type(value)(_scaled(v, f) for v in value)
    if isinstance(value, np.ndarray):
        return value * f
    raise ValueError(f"--scale-gains: the field is not a gain (a number or a list): "
                     f"{value!r}")


def resolve_field(scenario, path):
    """(the canonical dotted path, its value); ``tracker.K_R`` finds ``tracker.KR``."""
    obj = scenario
    parts = path.split(".")
    canon = []
    for i, p in enumerate(parts):
        name = _field_name(obj, p)
        canon.append(name)
        if i < len(parts) - 1:
            obj = getattr(obj, name)
    return ".".join(canon), getattr(obj, canon[-1])


def scaled_scenario(scenario, path, factor):
    """A copy of the scenario with the gain at ``path`` multiplied by ``factor`` (validated)."""
    from .scenario import validate
    sc = copy.deepcopy(scenario)
    canon, _ = resolve_field(sc, path)
    obj = sc
    parts = canon.split(".")
    for p in parts[:-1]:
        obj = getattr(obj, p)
    setattr(obj, parts[-1], _scaled(getattr(obj, parts[-1]), float(factor)))
    validate(sc)
    return sc


def parse_scale_gains(text):
    """``NAME=f1,f2,...`` -> (NAME, [f1, f2, ...])."""
    if "=" not in text:
        raise ValueError(f"--scale-gains: expected NAME=f1,f2,..., got {text!r}")
    name, vals = text.split("=", 1)
    try:
        factors = [float(v) for v in vals.split(",") if v.strip()]
    except ValueError as e:
        raise ValueError(f"--scale-gains: factors must be numbers, got {vals!r}") from e
    if not factors or any(not (np.isfinite(f) and f > 0) for f in factors):
        raise ValueError(f"--scale-gains: factors must be positive numbers, got {vals!r}")
    return name.strip(), factors


def gain_curve(scenario, path, factors, max_delay=None):
    """[{scale, max_stable_delay_s, ...}] for each factor (an entry with ``error`` when
    the scaled gains break a condition of the scenario's laws)."""
    from .scenario import ScenarioError
    canon, value = resolve_field(scenario, path)
    out = []
    for f in factors:
        row = {"scale": float(f), "field": canon}
        try:
            sc = scaled_scenario(scenario, canon, f)
            part = open_loop(sc)
            spec = sc.sample_and_hold
            m = max_stable_delay(part, max_delay=(
                default_max_delay(spec.period, spec.delay) if max_delay is None
                else max_delay))
            row.update(max_stable_delay_s=m["max_stable_delay_s"],
                       bounded_by_scan_limit=m["bounded_by_scan_limit"],
                       restabilises=m["restabilises"],
                       spectral_radius_at_scenario_delay=part.radius(spec.delay))
        except (ValueError, ScenarioError) as e:
            row.update(max_stable_delay_s=None, error=str(e))
        out.append(row)
    return canon, value, out


# --------------------------------------------------------------------------------------
# Simulation cross-check
# --------------------------------------------------------------------------------------

#: perturbation directions (unit-ish) of position, attitude (rotation vector), Omega.
_PERTURB = (np.array([1.0, -0.6, 0.8]), np.array([0.7, 1.0, -0.5]), np.array([-0.4, 0.9, 0.6]))


def _deviation(plant, s, x0, Rbar):
    from .geometry import so3_log
    R = plant.rotation_from_state(s)
    na = plant.num_states - 9
    return float(np.linalg.norm(np.concatenate([
        s[0:3] - x0[0:3], s[3:6], so3_log(Rbar.T @ R), s[6 + na:9 + na]])))


def dominant_mode_perturbation(part, delay, size=1e-3):
    """The x-part of the eigenvector of the one-period map with the largest |z| at
    ``delay``, as a perturbation of each subsystem's state ({name: vector}, embedding
    coordinates), scaled so that its plant part has norm ``size``."""
    M = part.matrix(delay)
    lam, V = np.linalg.eig(M)
    n = part.A.shape[0]
    v = V[:n, int(np.argmax(np.abs(lam)))]
    xi = v.real if np.linalg.norm(v.real) >= 0.3 * np.linalg.norm(v) else v.imag
    plant_ix = [i for g, ix in part.info["groups"] if g in
                ("position", "velocity", "attitude", "angular_velocity") for i in ix]
    scale = np.linalg.norm(xi[plant_ix]) if plant_ix else np.linalg.norm(xi)
    X = part.info["tangent_basis"] @ (xi * (size / max(scale, 1e-300)))
    return {name: X[a:b] for name, (a, b) in part.info["layout"].items()}


def simulate_deviation(scenario, delay, duration, perturbation=1e-3, grow_factor=100.0,
                       samples=400, direction=None):
    """Simulate the real loop (SampleAndHoldDelay with delay ``delay``) from hover
    perturbed by ``perturbation`` (m, rad, rad/s along fixed directions), or by
    ``direction`` ({subsystem name: state increment}, e.g.
    :func:`dominant_mode_perturbation`; attitudes put back on their manifold).

    Returns (t, deviation, note): deviation the norm of (x - xbar, v, log(Rbar^T R),
    Omega), sampled ``samples`` times; stops early once it exceeds ``grow_factor``
    times its start (``note`` says why a run stopped).
    """
    from pydrake.systems.analysis import Simulator
    from ._system import SingularConfigurationError
    from .geometry import project_to_so3, so3_exp
    from .simulate import build, configure_simulator
    from .stability import analysis_scenario, set_equilibrium
    from .vehicle_plant import project_attitude
    sc, _ = analysis_scenario(scenario)
    sc.sample_and_hold = copy.deepcopy(sc.sample_and_hold)
    sc.sample_and_hold.delay = float(delay)
    loop = build(sc, log=False)
    sim = Simulator(loop.diagram)
    configure_simulator(sim, sc.simulation)
    ctx = sim.get_mutable_context()
    eq = set_equilibrium(sc, loop, ctx)
    plant = loop.plant
    x0, Rbar = eq["plant_state"], eq["rotation"]
    if direction is None:
        e = float(perturbation)
        dp, da, dw = (e * v for v in _PERTURB)
        s0 = plant.make_state(x0[0:3] + dp, np.zeros(3), Rbar @ so3_exp(da), dw)
    else:
        for sys in loop.diagram.GetSystems():
            dx = direction.get(sys.get_name())
            if dx is None or sys is plant:
                continue
            sub = sys.GetMyMutableContextFromRoot(ctx)
            xs = sub.get_continuous_state_vector().CopyToVector() + dx
            if sys is loop.estimator and xs.size == 12:
                xs[0:9] = project_to_so3(xs[0:9].reshape(3, 3)).reshape(9)
            sub.SetContinuousState(xs)
        s0 = x0 + direction["plant"]
        att = slice(6, plant.num_states - 3)
        s0[att] = project_attitude(s0[att], plant.representation)
    pctx = plant.GetMyContextFromRoot(ctx)
    pctx.SetContinuousState(s0)
    sim.Initialize()
    dev0 = _deviation(plant, s0, x0, Rbar)
    ts, devs = [0.0], [dev0]
    note = None
    for k in range(1, samples + 1):
        t = duration * k / samples
        try:
            sim.AdvanceTo(t)
        except (RuntimeError, SingularConfigurationError) as ex:
            note = f"stopped at t = {ctx.get_time():.4g} s: {str(ex)[:200]}"
            break
        s = pctx.get_continuous_state_vector().CopyToVector()
        if not np.all(np.isfinite(s)):
            note = f"state not finite at t = {t:.4g} s"
            break
        ts.append(t)
        devs.append(_deviation(plant, s, x0, Rbar))
        if devs[-1] > grow_factor * dev0:
            note = f"deviation exceeded {grow_factor:g} x its start at t = {t:.4g} s"
            break
    return np.array(ts), np.array(devs), note


def _fit_rate(t, dev, t_from):
    """Exponential rate (1/s) of the envelope of ``dev`` after ``t_from``: a line
    through the log of the maxima of 8 equal windows."""
    sel = t >= t_from
    t, dev = t[sel], dev[sel]
    if len(t) < 16:
        return None
    edges = np.linspace(t[0], t[-1], 9)
    tc, lm = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        w = (t >= a) & (t <= b)
        if np.any(w) and np.max(dev[w]) > 0:
            j = np.argmax(np.where(w, dev, -np.inf))
            tc.append(t[j])
            lm.append(math.log(dev[j]))
    if len(tc) < 3:
        return None
    return float(np.polyfit(tc, lm, 1)[0])


def simulation_check(scenario, margin, part=None, factors=(0.8, 1.25), perturbation=1e-3,
                     max_duration=10.0, along_mode=True):
    """Simulate the real loop at ``factor * margin`` for each factor (module doc, 6).

    The start is hover perturbed along the dominant mode of the one-period map at that
    delay (``along_mode``; the hold's buffer starts at its hover value, which excites
    the other, faster modes a little) or along fixed directions.
    """
    part = open_loop(scenario) if part is None else part
    h = part.period
    runs = []
    for f in factors:
        d = float(f * margin)
        lam, rho = spectrum(part.matrix(d))
        predicted_stable = rho < 1.0 - NEUTRAL_TOL
        rate = math.log(rho) / h if rho > 0 else -np.inf
        # long enough to see the slowest mode move by e^-5 (decay) or e^5 (growth), at most
        # max_duration
        duration = float(np.clip(5.0 / max(abs(rate), 1e-3), 2.0, max_duration))
        direction = dominant_mode_perturbation(part, d, perturbation) if along_mode else None
        t, dev, note = simulate_deviation(scenario, d, duration, perturbation,
                                          direction=direction)
        dev0 = dev[0]
        early = float(np.max(dev[t <= 0.25 * t[-1]]))
        tail = float(np.max(dev[t >= 0.9 * t[-1]]))
        fit_from = 0.25 * t[-1]
        fitted = _fit_rate(t, dev, fit_from)
        grew = bool((note is not None and "exceeded" in note) or tail > 3.0 * early
                    or (fitted is not None and fitted > 0 and tail > early))
        decayed = bool(not grew and (tail < 0.1 * early
                                     or (fitted is not None and fitted < 0 and tail < early)))
        observed = "grows" if grew else ("decays" if decayed else "inconclusive")
        fit_from = 0.25 * t[-1]
        runs.append({
            "delay_s": d, "delay_over_margin": float(f),
            "predicted_spectral_radius": rho, "predicted_stable": bool(predicted_stable),
            "predicted_rate_per_s": float(rate),
            "observed": observed, "observed_rate_per_s": fitted,
            "agrees": (observed == "decays") == predicted_stable and observed != "inconclusive",
            "initial_deviation": float(dev0), "final_deviation": float(dev[-1]),
            "max_deviation": float(np.max(dev)), "simulated_s": float(t[-1]),
            "note": note,
            "t": t.tolist(), "deviation": dev.tolist(),
        })
    return {"perturbation": float(perturbation),
            "start": ("hover + the dominant mode of the one-period map at each delay"
                      if along_mode else "hover + fixed directions"),
            "deviation": "|(x - xbar, v, log(Rbar^T R), Omega)| of the real loop "
                         "(SampleAndHoldDelay in place, nonlinear)",
            "runs": runs, "agrees": all(r["agrees"] for r in runs)}


# --------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------

def _cplx(z):
    return [float(z.real), float(z.imag)]


def delay_margin_report(scenario, scale_gains=None, max_delay=None, simulate=True):
    """Everything ``se3drake delay-margin`` writes (a dict)."""
    part = open_loop(scenario)
    spec = scenario.sample_and_hold
    h, d = float(spec.period), float(spec.delay)
    q, r = delay_split(h, d)
    margin = max_stable_delay(part, max_delay=max_delay if max_delay is not None
                              else default_max_delay(h, d))
    lam, rho = spectrum(part.matrix(d))
    lam0, rho0 = spectrum(part.matrix(0.0))
    neutral = [_cplx(z) for z in lam if abs(abs(z) - 1.0) <= NEUTRAL_TOL]
    Acl = part.continuous_closed_loop()
    lam_c = np.linalg.eigvals(Acl)
    spur = np.exp(np.linalg.eigvals(part.A_n) * h) if part.A_n.size else np.zeros(0)
    info = {k: v for k, v in part.info.items()
            if k not in ("embedding", "groups", "tangent_basis", "layout")}
    rep = {
        "scenario": scenario.name,
        "max_stable_delay_s": margin["max_stable_delay_s"],
        "sample_period_s": h,
        "scenario_delay_s": d,
        "delay_split": {"q": int(q), "r_s": float(r)},
        "held_channels": part.channels,
        "spectral_radius_at_scenario_delay": rho,
        "stable_at_scenario_delay": bool(rho < 1.0 - NEUTRAL_TOL),
        "neutral_eigenvalues_at_scenario_delay": neutral,
        "eigenvalues_at_scenario_delay": [_cplx(z) for z in lam[:16]],
        "augmented_dimension": int(len(lam)),
        "spectral_radius_at_zero_delay": rho0,
        "delay_over_margin": (None if not margin["max_stable_delay_s"] else
                              d / margin["max_stable_delay_s"]),
        "margin": margin,
        "continuous_loop_spectral_abscissa": float(np.max(lam_c.real)),
        "spurious_discrete_eigenvalues": [_cplx(z) for z in spur],
        "spurious_reason": ("exp(A_n h) of the embedding's directions normal to the "
                            "attitude manifold (manifold stabilisation), not stability "
                            "information" if spur.size else
                            "none: the state has no normal directions"),
        "continuous_part": info,
        "method": ("Drake Linearize (AutoDiffXd) of the loop opened at the hold, reduced "
                   "to the tangent space; exact one-period map with DiscreteTimeApproximation "
                   "over r and h - r (d = q h + r); spectral radius of the augmented "
                   "(x, q + 1 samples) matrix; delay margin = first loss of stability "
                   "(grid h/8, refined local maxima, bisection)"),
    }
    if scale_gains is not None:
        path, factors = scale_gains
        canon, value, curve = gain_curve(scenario, path, factors, max_delay=max_delay)
        rep["scale_gains"] = {"field": canon, "nominal": value, "factors": list(factors)}
        rep["curve"] = curve
    if simulate:
        if margin["max_stable_delay_s"] and not margin["bounded_by_scan_limit"]:
            rep["simulation_check"] = simulation_check(scenario, margin["max_stable_delay_s"],
                                                       part)
        else:
            rep["simulation_check"] = {"skipped": "no finite delay margin to bracket"}
    return rep


def write_report(rep, out_dir):
    """DIR/delay_margin.json, DIR/delay_margin.md and the PNGs; returns the Path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = ["delay_margin.json", "delay_margin.md", "spectral_radius.png"]
    _plot_radius(rep, out / "spectral_radius.png")
    if rep.get("curve"):
        _plot_curve(rep, out / "gain_scaling.png")
        files.append("gain_scaling.png")
    sim = rep.get("simulation_check") or {}
    if sim.get("runs"):
        _plot_simulation(rep, out / "simulation_check.png")
        files.append("simulation_check.png")
    rep = dict(rep, files=files)
    (out / "delay_margin.json").write_text(json.dumps(rep, indent=2) + "\n")
    (out / "delay_margin.md").write_text(markdown(rep))
    return out


def _ms(x):
    return "—" if x is None else f"{1e3 * x:.2f} ms"


def markdown(rep):
    m = rep["margin"]
    ms = rep["max_stable_delay_s"]
    lines = [f"# Delay margin of `{rep['scenario']}`", ""]
    if ms is None:
        head = "the loop is **unstable already at zero delay** with this sample period"
    elif m["bounded_by_scan_limit"]:
        head = f"stable for every delay scanned, up to {_ms(ms)} (the scan's end)"
    else:
        head = (f"largest delay with every smaller delay stable: **{_ms(ms)}** "
                f"({m['max_stable_delay_periods']:.2f} sample periods)")
    lines += [f"Sample-and-hold on {', '.join(rep['held_channels'])}: period "
              f"h = {_ms(rep['sample_period_s'])}; {head}.", "",
              f"At the scenario's delay d = {_ms(rep['scenario_delay_s'])} (q = "
              f"{rep['delay_split']['q']}, r = {_ms(rep['delay_split']['r_s'])}): spectral "
              f"radius {rep['spectral_radius_at_scenario_delay']:.6f}, "
              f"**{'stable' if rep['stable_at_scenario_delay'] else 'unstable'}** "
              f"(augmented state of dimension {rep['augmented_dimension']}).", ""]
    if rep["neutral_eigenvalues_at_scenario_delay"]:
        lines += [f"Eigenvalues on the unit circle (neutral): "
                  f"{rep['neutral_eigenvalues_at_scenario_delay']}.", ""]
    lines += [f"At zero delay (plain zero-order hold): spectral radius "
              f"{rep['spectral_radius_at_zero_delay']:.6f}; without the hold (continuous "
              f"loop) the spectral abscissa is {rep['continuous_loop_spectral_abscissa']:.4g} 1/s.",
              ""]
    if m["restabilises"]:
        lines += ["Stability is **not monotone** in the delay here: the loop is stable "
                  "again on " + ", ".join(f"[{_ms(a)}, {_ms(b)}]"
                                          for a, b in m["restabilised_intervals"])
                  + " (grid points), after losing it at "
                  + _ms(m["first_unstable_delay_s"]) + "; the margin counts only [0, d].", ""]
    cp = rep["continuous_part"]
    lines += [f"Method: {rep['method']}. Continuous part: {cp['embedding_dimension']} states "
              f"reduced to {cp['tangent_dimension']} tangent ones (invariance residual "
              f"{cp['tangent_invariance_residual']:.1e}, input leak into normal directions "
              f"{cp['input_normal_leak']:.1e}); spurious discrete eigenvalues "
              f"{len(rep['spurious_discrete_eigenvalues'])} ({rep['spurious_reason']}).", ""]
    if cp.get("removed_for_analysis"):
        lines += [f"Removed for the analysis: {'; '.join(cp['removed_for_analysis'])}.", ""]
    lines += ["| eigenvalue at the scenario's delay | modulus |", "|---|---|"]
    for re_, im in rep["eigenvalues_at_scenario_delay"][:8]:
        lines.append(f"| {re_:.6f} {'+' if im >= 0 else '-'} {abs(im):.6f}j | "
                     f"{math.hypot(re_, im):.6f} |")
    lines.append("")
    if rep.get("curve"):
        sg = rep["scale_gains"]
        lines += [f"## Gain scaling: `{sg['field']}` (nominal {sg['nominal']})", "",
                  "| scale | largest stable delay | spectral radius at scenario delay | note |",
                  "|---|---|---|---|"]
        for row in rep["curve"]:
            rr = row.get("spectral_radius_at_scenario_delay")
            note = row.get("error", "")
            if row.get("bounded_by_scan_limit"):
                note = "stable to the scan's end"
            elif row.get("restabilises"):
                note = "stability returns at larger delays"
            lines.append(f"| {row['scale']:g} | {_ms(row['max_stable_delay_s'])} | "
                         f"{'—' if rr is None else f'{rr:.6f}'} | {note} |")
        lines.append("")
    sim = rep.get("simulation_check")
    if sim:
        lines += ["## Simulation cross-check", ""]
        if "skipped" in sim:
            lines += [f"Skipped: {sim['skipped']}.", ""]
        else:
            lines += [f"Start: {sim['start']}, of size {sim['perturbation']:g} in the "
                      f"plant's (m, m/s, rad, rad/s); deviation: {sim['deviation']}.", "",
                      "| delay | / margin | predicted radius | predicted rate (1/s) | "
                      "simulation | observed rate (1/s) | agrees |", "|---|---|---|---|---|---|---|"]
            for r in sim["runs"]:
                orate = r["observed_rate_per_s"]
                lines.append(f"| {_ms(r['delay_s'])} | {r['delay_over_margin']:g} | "
                             f"{r['predicted_spectral_radius']:.6f} | "
                             f"{r['predicted_rate_per_s']:.3g} | {r['observed']} "
                             f"({r['initial_deviation']:.2g} -> {r['final_deviation']:.2g} in "
                             f"{r['simulated_s']:.3g} s) | "
                             f"{'—' if orate is None else f'{orate:.3g}'} | "
                             f"{'yes' if r['agrees'] else 'NO'} |")
            lines.append("")
    return "\n".join(lines)


def _figure(size=(7, 4.5)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size, dpi=120)
    FigureCanvasAgg(fig)
    return fig


def _plot_radius(rep, path):
    m = rep["margin"]
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    d = 1e3 * np.array(m["delays_s"])
    ax.plot(d, m["spectral_radius"], "-", color="tab:blue", lw=1.2, label="spectral radius")
    ax.axhline(1.0, color="0.3", lw=1)
    if rep["max_stable_delay_s"] is not None:
        ax.axvline(1e3 * rep["max_stable_delay_s"], color="tab:green", ls="--",
                   label=f"margin {1e3 * rep['max_stable_delay_s']:.2f} ms")
    ax.axvline(1e3 * rep["scenario_delay_s"], color="tab:red", ls=":",
               label=f"scenario delay {1e3 * rep['scenario_delay_s']:.2f} ms")
    ax.set_xlabel("delay d (ms)")
    ax.set_ylabel("spectral radius of the one-period map")
    ax.set_title(f"{rep['scenario']}: h = {1e3 * rep['sample_period_s']:.3g} ms")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path)


def _plot_curve(rep, path):
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    rows = [r for r in rep["curve"] if r.get("max_stable_delay_s") is not None]
    s = [r["scale"] for r in rows]
    y = [1e3 * r["max_stable_delay_s"] for r in rows]
    ax.plot(s, y, "o-", color="tab:blue", label="largest stable delay")
    ax.axhline(1e3 * rep["scenario_delay_s"], color="tab:red", ls=":",
               label="scenario delay")
    ax.axvline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel(f"scale of {rep['scale_gains']['field']}")
    ax.set_ylabel("largest stable delay (ms)")
    ax.set_title(f"{rep['scenario']}: delay margin vs gain")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path)


def _plot_simulation(rep, path):
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    for r in rep["simulation_check"]["runs"]:
        ax.semilogy(r["t"], r["deviation"],
                    label=f"d = {1e3 * r['delay_s']:.2f} ms ({r['delay_over_margin']:g} x "
                          f"margin): {r['observed']}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("deviation from hover")
    ax.set_title(f"{rep['scenario']}: the real sampled-data loop")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path)
