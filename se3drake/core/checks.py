"""Checks of the numbers a block is given: one place for the messages every block's
``check()`` shares.
"""

import numpy as np


def vector3(owner, name, value) -> np.ndarray:
    """``value`` as 3 finite floats, or ValueError naming ``owner.name`` and the value."""
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be 3 finite numbers, got {value!r}") from None
    if a.size != 3 or not np.all(np.isfinite(a)):
        raise ValueError(f"{owner}.{name} must be 3 finite numbers, got {value!r}")
    return a


def per_axis(name, value) -> np.ndarray:
    """A per-axis gain or bound: 3 finite floats, a single number repeated on every axis;
    ValueError naming ``name`` and the value otherwise."""
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size != 3 or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers (one per axis), got {value!r}")
    return a
