"""Scalar helpers generic over float, AutoDiffXd and symbolic Expression: clipping,
selection and boolean flags that stay traceable by the compiled backend.
"""

import math

import numpy as np
import pydrake.symbolic as sym
from pydrake.symbolic import Formula


def clip_scalar(x, lo, hi):
    """``(y, flag)``: x clipped to ``[lo, hi]`` and 1.0 if it was clipped (else 0.0).

    Works on float and AutoDiffXd (whose comparisons compare values; a clipped
    AutoDiffXd keeps its derivative vector's size, with zero derivatives) and on
    symbolic Expression (``min(max(x, lo), hi)`` and an ``if_then_else`` flag): Drake's
    direct-feedthrough analysis evaluates an :class:`~se3drake.blocks.vehicle.actuator.Actuator`
    symbolically when a diagram is built, so the physical models (``wrench``,
    ``derivatives``) must accept Expression.
    """
    below = x < lo
    if type(below) is Formula:
        return (sym.min(sym.max(x, lo), hi),
                sym.if_then_else(sym.logical_or(below, x > hi), 1.0, 0.0))
    if below:
        return x * 0.0 + lo, 1.0
    if x > hi:
        return x * 0.0 + hi, 1.0
    return x, 0.0


def select(condition, a, b):
    """``a`` where ``condition`` holds, else ``b``: a Python branch for float and
    AutoDiffXd (whose comparisons give bools), ``if_then_else`` for a symbolic
    Formula (so the allocations convert to Expression and compile)."""
    if type(condition) is Formula:
        return sym.if_then_else(condition, a, b)
    return a if condition else b


def both(p, q):
    """Logical and of two conditions (bools or Formulas)."""
    if type(p) is Formula or type(q) is Formula:
        return sym.logical_and(p if type(p) is Formula else sym.Formula(bool(p)),
                               q if type(q) is Formula else sym.Formula(bool(q)))
    return bool(p) and bool(q)


def flag_or(a, b):
    """1.0 if either clip flag (0.0 or 1.0) is set: ``max`` for floats and AutoDiffXd
    values, ``max`` of Expressions for symbolic flags."""
    if isinstance(a, sym.Expression) or isinstance(b, sym.Expression):
        return sym.max(a, b)
    return max(float(a), float(b))


def symbolic_arithmetic():
    """The numpy error state for arithmetic on arrays of ``pydrake.symbolic.Expression``:
    ``invalid`` ignored, every other flag as it was.

    numpy checks the floating-point flags after each object-array loop, and Drake's
    Expression arithmetic raises the invalid flag in its ordinary course (its cells are
    NaN-boxed), so every ``Expression array * x`` reports "invalid value encountered"
    although no value is invalid (RobotLocomotion/drake#17898).  pydrake installs an
    ignore filter for that message at import; a test runner's per-test filters, or a
    user's ``-W error``, do not keep it.  Wrap symbolic evaluation only (the trace of
    the compiled backend, the exact derivatives of a path): floats outside keep
    numpy's warnings for real NaN.
    """
    return np.errstate(invalid="ignore")


def _positive(owner, name, value, allow_inf=False):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be a number, got {value!r}") from None
    if not (v > 0 and (allow_inf or math.isfinite(v))) or math.isnan(v):
        raise ValueError(f"{owner}.{name} must be > 0"
                         + ("" if allow_inf else " and finite") + f", got {value!r}")
    return v


def _flag(owner, name, value):
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{owner}.{name} must be true or false, got {value!r}")


def positive_part(x):
    """``max(x, 0)`` as ``(x + |x|) / 2`` on every scalar type (exact in floating point:
    ``x + x`` and the halving are exact, ``x + (-x)`` is 0).

    Written without a zero constant on purpose: the compiled backend's program builder
    (:meth:`se3drake.run.codegen.Program._walk`) walks a sub-expression holding a 0.0 or
    -0.0 constant as a tree, every time it meets it, so a chain of desaturation stages
    built on ``max(x, 0.0)`` would be walked an exponential number of times; with this
    form every stage is a shared node, walked once.  C's ``(x + fabs(x)) * 0.5`` and the
    float path compute the same bits.
    """
    return (x + abs(x)) * 0.5


def max_of(values):
    """The largest of ``values`` (a non-empty sequence): ``max`` of Expressions for a
    symbolic entry, Python's ``max`` (comparisons of values) for floats and AutoDiffXd."""
    values = list(values)
    if any(isinstance(v, sym.Expression) for v in values):
        out = values[0]
        for v in values[1:]:
            out = sym.max(out, v)
        return out
    return max(values)


def any_of(conditions):
    """Logical or of conditions (bools or Formulas)."""
    conditions = list(conditions)
    if any(type(c) is Formula for c in conditions):
        forms = [c if type(c) is Formula else sym.Formula(bool(c)) for c in conditions]
        out = forms[0]
        for f in forms[1:]:
            out = sym.logical_or(out, f)
        return out
    return any(bool(c) for c in conditions)
