"""Small helpers shared by the LeafSystem wrappers (no mathematics here)."""

from __future__ import annotations

from typing import Any, NamedTuple, Optional

import numpy as np


def describe_state(x, names=None, limit=24):
    """Short text of a state vector for error messages (floats; AutoDiff shows values)."""
    vals = []
    for v in np.asarray(x).reshape(-1)[:limit]:
        try:
            vals.append(f"{float(v):.6g}")
        except TypeError:
            vals.append(str(getattr(v, "value", lambda: v)()))
    return "[" + ", ".join(vals) + "]"


def scalar_value(s):
    """Float value of a float, AutoDiffXd or constant Expression (None if unknown)."""
    try:
        return float(s)
    except TypeError:
        pass
    for attr in ("value", "Evaluate"):
        f = getattr(s, attr, None)
        if f is not None:
            try:
                return float(f())
            except Exception:  # noqa: BLE001 - symbolic with free variables
                return None
    return None


class SingularConfigurationError(RuntimeError):
    """Raised when a run reaches a configuration where a formula is undefined.

    The message gives the system, the time, which condition failed and the state.
    """


def values(x):
    """Float values of an array of floats, AutoDiffXd or constant Expressions."""
    a = np.asarray(x)
    if a.dtype != object:
        return a.astype(float)
    return np.array([scalar_value(e) for e in a.reshape(-1)], dtype=float).reshape(a.shape)


class Guard(NamedTuple):
    """A run-time condition of a formula: it holds while ``value >= minimum``.

    ``value`` is of the block's scalar type (float, AutoDiffXd or Expression: the
    compiled loop generates it and checks it in machine code); ``message`` is a
    format string with ``{value}``, the text of the error when the condition fails
    (NaN fails).  Laws yield their guards in order, so a float check stops at the
    first failure before computing anything undefined past it.
    """
    value: Any
    minimum: float
    message: str


def first_failed(guards) -> Optional[str]:
    """The message of the first failed guard (float or AutoDiffXd values), or None."""
    for g in guards:
        v = scalar_value(g.value)
        if v is None or not v >= g.minimum:
            return g.message.format(value=float("nan") if v is None else v)
    return None
