"""Sampled-data loops with a delayed sample-and-hold: exact discretisation, delay margin.

    se3drake delay-margin SCENARIO.yaml [--out DIR] [--scale-gains NAME=f1,f2,...]
                                        [--max-delay S] [--no-simulate]

A scenario's ``sample_and_hold: {period: h, delay: d, channels: [...]}`` puts a
:class:`~se3drake.blocks.sample_and_hold.SampleAndHoldDelay` on some command channels:
``y(t) = u(k h)`` for the largest k with ``k h <= t - d``.  Everything else in the
loop is continuous.  The analysis:

1. **The continuous part, opened at the hold.**  ``build_position_loop(...,
   cut_sample_and_hold=True)`` gives the loop with input ``hold_output`` (the held
   channels, w) and output ``hold_input`` (what the block would sample, y).  At the
   hover equilibrium (plant as in :mod:`se3drake.studies.stability`, actuator states at
   ``model.equilibrium_state(m g, 0, 0, 0)``, a complementary filter at
   ``R_hat = Rbar, b_hat = b``; w fixed at the held channels' hover value, checked
   to be what the block samples there) Drake's ``Linearize`` (AutoDiffXd, exact)
   gives ``dx/dt = A x + B w``, ``y = C x + D w``.  The attitude coordinates are then
   reduced to the tangent space of SO(3) / S^3 exactly as in
   :mod:`se3drake.studies.stability` (``loop_bases``); the manifold is invariant whatever w
   is, so in the basis ``[T N]`` the normal rows of A (lower left) and of B vanish
   (checked: ``input_normal_leak``) and the normal block only contributes the
   spurious discrete eigenvalues ``exp(A_n h)``.

2. **One period, exactly** (:mod:`se3drake.studies.sampled_data`): with ``d = q h + r`` the
   held w is piecewise constant on each period, so the zero-order-hold pieces of the
   continuous part over r and h - r (Drake's ``DiscreteTimeApproximation``) give the
   exact one-period map.

3. **The augmented state** ``z_k = (x(k h), s_{k-1}, ..., s_{k-1-q})`` (the block's
   buffer of q + 1 samples) obeys ``z_{k+1} = M z_k``
   (:func:`~se3drake.studies.sampled_data.sampled_data_matrix`); the loop is asymptotically
   stable iff the spectral radius of M is < 1, a continuous function of the delay.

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

6. **Simulation cross-check** (:mod:`se3drake.studies.delay_margin_simulation`): the real
   loop (the SampleAndHoldDelay in place, nothing linearised) from a small
   perturbation of hover, at 0.8 and 1.25 times the margin: the deviation must decay,
   then grow, at rates close to ``ln(rho) / h``.

This module computes: :func:`delay_margin_report` returns the study as a dict.
:mod:`se3drake.reports.delay_margin_report` writes it: ``DIR/delay_margin.json``
(``max_stable_delay_s``, ``sample_period_s``, ``scenario_delay_s``,
``spectral_radius_at_scenario_delay``, ``stable_at_scenario_delay``, ``curve`` when
scaling, ``simulation_check``, ...), ``DIR/delay_margin.md``,
``DIR/spectral_radius.png`` and (scaling) ``DIR/gain_scaling.png``, (simulation)
``DIR/simulation_check.png``.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np

from se3drake.blocks.sample_and_hold import delay_split
from se3drake.core.errors import InputError
from se3drake.scenarios.tracking import ScenarioError, validate
from se3drake.studies.delay_margin_open_loop import OpenLoop, open_loop
from se3drake.studies.delay_margin_simulation import simulation_check

# expm, zoh, zoh_expm, the simulation helpers and the writers (delay_margin_report, which
# does not import this module) are only re-exported: they were defined here first.
from se3drake.studies.sampled_data import NEUTRAL_TOL, spectrum


#: delays are bisected to this (s).
DELAY_TOL = 1e-7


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
    sc = copy.deepcopy(scenario)
    canon, _ = resolve_field(sc, path)
    obj = sc
    parts = canon.split(".")
    for p in parts[:-1]:
        obj = getattr(obj, p)
    setattr(obj, parts[-1], _scaled(getattr(obj, parts[-1]), float(factor)))
    validate(sc)
    return sc


#: the scenario blocks whose numeric fields ``--scale-gains`` lists as the gains.
GAIN_BLOCKS = ("translational", "tracker", "estimator", "actuator")


def _is_gain(value):
    """A number (not a bool) or a non-empty list of them (nested): what can be scaled."""
    if isinstance(value, (bool, np.bool_)) or value is None:
        return False
    if isinstance(value, (int, float, np.integer, np.floating)):
        return True
    if isinstance(value, (list, tuple, np.ndarray)):
        return len(value) > 0 and all(_is_gain(v) for v in value)
    return False


def gain_names(scenario):
    """The dotted fields ``--scale-gains`` can scale: every number or list of numbers of
    the scenario's :data:`GAIN_BLOCKS` present (``tracker.KR``, ``translational.K1``)."""
    out = []
    for block in GAIN_BLOCKS:
        obj = getattr(scenario, block, None)
        if obj is None or not dataclasses.is_dataclass(obj):
            continue
        out += [f"{block}.{f.name}" for f in dataclasses.fields(obj)
                if not f.name.startswith("_") and _is_gain(getattr(obj, f.name))]
    return out


def check_gain_field(scenario, path):
    """The canonical dotted path of the gain ``path`` names (``tracker.K_R`` ->
    ``tracker.KR``); InputError naming ``--scale-gains`` and listing the scenario's
    gains when it names no field or a field that is not a gain."""
    known = ", ".join(gain_names(scenario)) or "none"
    try:
        canon, value = resolve_field(scenario, path)
    except (ValueError, TypeError, AttributeError):
        raise InputError(f"--scale-gains {path}: unknown gain (the gains of this scenario: "
                         f"{known})") from None
    if not _is_gain(value):
        raise InputError(f"--scale-gains {path}: {canon} is not a gain (a number or a list "
                         f"of numbers), it is {value!r} (the gains of this scenario: "
                         f"{known})")
    return canon


def parse_scale_gains(text, scenario=None):
    """``NAME=f1,f2,...`` -> (NAME, [f1, f2, ...]); with ``scenario``, NAME is checked to
    be one of its gains (:func:`check_gain_field`).  InputError naming the option."""
    if "=" not in text:
        raise InputError(f"--scale-gains: expected NAME=f1,f2,..., got {text!r}")
    name, vals = text.split("=", 1)
    try:
        factors = [float(v) for v in vals.split(",") if v.strip()]
    except ValueError as e:
        raise InputError(f"--scale-gains: factors must be numbers, got {vals!r}") from e
    if not factors or any(not (np.isfinite(f) and f > 0) for f in factors):
        raise InputError(f"--scale-gains: factors must be positive numbers, got {vals!r}")
    if scenario is not None:
        check_gain_field(scenario, name.strip())
    return name.strip(), factors


def gain_curve(scenario, path, factors, max_delay=None):
    """[{scale, max_stable_delay_s, ...}] for each factor (an entry with ``error`` when
    the scaled gains break a condition of the scenario's laws)."""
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
# The study: everything ``se3drake delay-margin`` reports, as a dict
# --------------------------------------------------------------------------------------

def _cplx(z):
    return [float(z.real), float(z.imag)]


def delay_margin_report(scenario, scale_gains=None, max_delay=None, simulate=True):
    """Everything ``se3drake delay-margin`` writes (a dict)."""
    if scale_gains is not None:
        check_gain_field(scenario, scale_gains[0])       # before the work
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
