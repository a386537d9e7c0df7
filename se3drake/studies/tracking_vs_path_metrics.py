"""Metrics of the tracking-versus-path study: recovery time, leaving the tolerance tube,
nominal, pulse and on-path metrics.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from se3drake.studies.tracking_vs_path_runs import CircleSet, Series


# -- metrics ---------------------------------------------------------------------------

def _window(s: Series, a, b=None):
    return (s.t >= a) & (s.t <= (s.t[-1] if b is None else b))


def _max(values, mask):
    return float(np.max(values[mask])) if np.any(mask) else None


def _argmax_time(s: Series, values, mask):
    if not np.any(mask):
        return None
    idx = np.flatnonzero(mask)
    return float(s.t[idx[int(np.argmax(values[idx]))]])


def recovery_time(t, d, tol, after):
    """Time (s) after ``after`` until ``d`` is back within ``tol`` for good.

    The last crossing of ``tol`` from above at or after ``after`` (linearly
    interpolated between samples), minus ``after``: 0.0 when ``d <= tol`` from
    ``after`` on, None when ``d`` is still above ``tol`` at the last sample."""
    t, d = np.asarray(t, float), np.abs(np.asarray(d, float))
    m = t >= after
    t, d = t[m], d[m]
    if len(t) == 0 or d[-1] > tol:
        return None
    above = np.flatnonzero(d > tol)
    if len(above) == 0:
        return 0.0
    k = int(above[-1])                 # d[k] > tol >= d[k + 1]
    tc = t[k] + (t[k + 1] - t[k]) * (d[k] - tol) / (d[k] - d[k + 1])
    return float(tc - after)


def left_tolerance(d, mask, tol) -> bool:
    return bool(np.any(np.abs(d[mask]) > tol))


def nominal_metrics(s: Series, settled_from, floor_from=None, tolerances=(0.05, 0.01)) -> dict:
    """An undisturbed run after its initial transient (t >= settled_from); ``floor_m``:
    the largest distance to the circle for t >= floor_from (where the pulse starts in
    the pulsed runs), ``within_<cm>cm_from_s``: :func:`recovery_time` from t = 0."""
    m = _window(s, settled_from)
    out = {"run": s.key, "loop": s.loop, "from_s": float(settled_from),
           "max_distance_m": _max(s.distance, m),
           "floor_m": None if floor_from is None else _max(s.distance, _window(s, floor_from)),
           "final_distance_m": float(s.distance[-1]),
           "max_abs_speed_error_mps": _max(np.abs(s.speed_error), m),
           "max_abs_along_speed_error_mps": _max(np.abs(s.along_speed_error), m),
           "max_distance_whole_run_m": float(np.max(s.distance)),
           "status": s.status}
    for tol in tolerances:
        out[f"within_{_cm(tol)}cm_from_s"] = recovery_time(s.t, s.distance, tol, 0.0)
    if s.reference_distance is not None:
        out["max_reference_distance_m"] = _max(s.reference_distance, m)
        out["max_abs_lag_m"] = _max(np.abs(s.lag), m)
    return out


def _cm(tol):
    return f"{100 * tol:g}"


def pulse_metrics(s: Series, twin: Series, circle: CircleSet, tolerances=(0.05, 0.01)) -> dict:
    """A pulsed run against its undisturbed twin (same loop, same start).

    Windows: ``during`` is [start, end] of the pulse, ``after`` [end, last sample],
    ``since`` [start, last sample].  ``recovery_s``: :func:`recovery_time` of the
    distance to the circle after the end of the pulse, per tolerance (keys in cm);
    ``left``: whether the distance exceeded the tolerance at all since the start.
    ``final_behind_twin_m``: arc length by which the run ends behind its undisturbed
    twin at the same time.  Tracking runs add the along-track lag behind the
    reference point (``lag_*``) and the distance to it."""
    p = s.pulse
    during, after, since = _window(s, p.start, p.end), _window(s, p.end), _window(s, p.start)
    speed = np.linalg.norm(s.v, axis=1)
    out = {"run": s.key, "loop": s.loop, "pulse_start_s": float(p.start),
           "pulse_end_s": p.end, "force_N": [float(c) for c in p.force],
           "max_distance_during_m": _max(s.distance, during),
           "max_distance_after_m": _max(s.distance, after),
           "max_distance_time_s": _argmax_time(s, s.distance, since),
           "distance_at_end_of_pulse_m": float(np.interp(p.end, s.t, s.distance)),
           "final_distance_m": float(s.distance[-1]),
           "max_abs_speed_error_mps": _max(np.abs(s.speed_error), since),
           "max_speed_mps": _max(speed, since),
           "min_speed_mps": float(np.min(speed[since])) if np.any(since) else None,
           "max_abs_along_speed_error_mps": _max(np.abs(s.along_speed_error), since),
           "final_behind_twin_m": float(behind_twin(s, twin, circle)[-1]),
           "recovery_s": {}, "left": {}, "status": s.status}
    for tol in tolerances:
        out["recovery_s"][_cm(tol)] = recovery_time(s.t, s.distance, tol, p.end)
        out["left"][_cm(tol)] = left_tolerance(s.distance, since, tol)
    if s.lag is not None:
        out["lag_at_end_of_pulse_m"] = float(np.interp(p.end, s.t, s.lag))
        out["max_lag_m"] = _max(s.lag, since)
        out["final_lag_m"] = float(s.lag[-1])
        out["max_reference_distance_m"] = _max(s.reference_distance, since)
        out["lag_recovery_s"] = {_cm(tol): recovery_time(s.t, s.lag, tol, p.end)
                                 for tol in tolerances}
    return out


def behind_twin(s: Series, twin: Series, circle: CircleSet):
    """Arc length (m, over ``s.t``) by which run ``s`` is behind its undisturbed twin at
    the same time (positive: behind)."""
    tw = np.column_stack([np.interp(s.t, twin.t, twin.x[:, i]) for i in range(3)])
    return circle.behind(s.x, circle.angle(tw))


def on_path_metrics(s: Series) -> dict:
    """A run started on the circle with the velocity tangent to it: how far it leaves
    the circle (the path is invariant when this stays at the integrator's accuracy)."""
    out = {"run": s.key, "loop": s.loop,
           "initial_distance_m": float(s.distance[0]),
           "max_distance_m": float(np.max(s.distance)),
           "max_distance_time_s": float(s.t[int(np.argmax(s.distance))]),
           "final_distance_m": float(s.distance[-1]),
           "max_abs_speed_error_mps": float(np.max(np.abs(s.speed_error))),
           "status": s.status}
    if s.lag is not None:
        out["initial_lag_m"] = float(s.lag[0])
        out["initial_reference_distance_m"] = float(s.reference_distance[0])
        out["final_lag_m"] = float(s.lag[-1])
    return out


def integration_error(rep, key) -> Optional[bool]:
    """Whether row ``key`` of the accuracy check is integration error: it shrank at
    least 10 times with the tighter accuracy (None without the check)."""
    chk = rep.get("accuracy_check")
    if not chk or key not in chk:
        return None
    c = chk[key]
    return bool(c["tight_value_m"] * 10 <= c["value_m"])
