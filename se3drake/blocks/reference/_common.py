"""Shared helpers of the reference trajectories: scalar-type tests, time and value
conversion, the symbolic-or-float sin/cos and the peak acceleration record the thrust-
margin check reads.
"""

import math
from typing import NamedTuple

import numpy as np
import pydrake.symbolic as sym


class PeakAcceleration(NamedTuple):
    """Peak reference acceleration over the whole reference (closed forms: t >= 0).

    Attributes:
        abs: per axis, max_t |a_d,j(t)| (m/s^2), shape (3,).
        times: per axis, a time where that maximum occurs (s), shape (3,).
        max_down: max(0, max_t a_d,3(t)) (z down: positive means accelerating
            downwards, which lowers the thrust the stage must command).
        max_down_time: a time where it occurs.
    """
    abs: np.ndarray
    times: np.ndarray
    max_down: float
    max_down_time: float


# --------------------------------------------------------------------------
# scalar-generic helpers
# --------------------------------------------------------------------------
def _is_float(t):
    return isinstance(t, (int, float, np.floating, np.integer))


def _time(t):
    """float for numbers, Expression for a Variable; AutoDiffXd/Expression unchanged."""
    if _is_float(t):
        return float(t)
    if isinstance(t, sym.Variable):
        return sym.Expression(t)
    return t


def _value(t):
    """float value of a float or an AutoDiffXd."""
    return float(t) if _is_float(t) else float(t.value())


def _finish(vals, t):
    """The 18 numbers as an array of t's scalar type (constants promoted)."""
    if _is_float(t):
        return np.array(vals, dtype=float)
    zero = 0.0 * t
    return np.array([v + zero if _is_float(v) else v for v in vals], dtype=object)


def _expr(v):
    return v if isinstance(v, sym.Expression) else sym.Expression(float(v))


def _sin(x):
    if _is_float(x):
        return math.sin(x)
    return sym.sin(x) if isinstance(x, sym.Expression) else np.sin(x)


def _cos(x):
    if _is_float(x):
        return math.cos(x)
    return sym.cos(x) if isinstance(x, sym.Expression) else np.cos(x)


def _finite(owner, name, value, positive=False, nonnegative=False):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    if positive and not v > 0:
        raise ValueError(f"{owner}.{name} must be > 0, got {value!r}")
    if nonnegative and not v >= 0:
        raise ValueError(f"{owner}.{name} must be >= 0, got {value!r}")
    return v


def _first_time(theta0, w, target):
    """Smallest t >= 0 with theta0 + w t = target (mod pi)."""
    return float(((target - theta0) * math.copysign(1.0, w)) % math.pi / abs(w))
