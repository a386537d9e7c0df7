"""Small helpers shared by the LeafSystem wrappers (no mathematics here)."""

from __future__ import annotations

import contextlib
import functools
import inspect
import sys
from typing import Any, NamedTuple, Optional

import numpy as np
from pydrake.common import cpp_template
from pydrake.symbolic import Expression
from pydrake.systems.scalar_conversion import TemplateSystem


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


def ieee_arithmetic(run):
    """Decorator for a function that runs a Simulator (the run loops of
    :mod:`se3drake.run.watch`, the Monte Carlo's samples, the studies' own runs): the
    run goes on with numpy's floating-point warnings off (``np.errstate(all="ignore")``),
    so the blocks compute as the compiled loop's C does and no RuntimeWarning reaches a
    user.

    A value that overflows or is undefined (``inf - inf``, ``0 / 0``) becomes inf or
    NaN silently; a finite result is bit-identical (the error state changes what numpy
    reports, never a value).  What is not finite is reported downstream, with the time
    and the state: a guard fails on NaN (:class:`SingularConfigurationError`), the
    compiled block checks every output, and the run watch ends a run whose state is no
    longer finite (``diverged``).  One ``np.errstate`` per run, not per callback: a
    wrapper on every block's callbacks cost 8 % of a diagram run of the plant alone
    (2.9 us a callback).  A Simulator a user drives by hand keeps numpy's warnings.
    """
    @functools.wraps(run)
    def quiet(*args, **kwargs):
        with np.errstate(all="ignore"):
            return run(*args, **kwargs)
    return quiet


@contextlib.contextmanager
def _module_by_frame_globals():
    """pydrake's templates find the module they belong to with ``inspect.stack()``
    (``cpp_template._get_module_from_stack``), which reads the source lines of every
    frame of the stack: about 30 ms a call, and ``TemplateSystem``'s instantiations make
    two dozen such calls, 1 s of ``import se3drake``'s 2.4 s.  The module whose globals
    the frame runs in is the same answer, without reading a file; this context uses it
    while se3drake's templates are defined, and puts pydrake's function back after."""
    slow = cpp_template._get_module_from_stack

    def fast(frame=2):
        f = sys._getframe(frame)          # as inspect.stack()[frame] of the original
        return sys.modules.get(f.f_globals.get("__name__")) or inspect.getmodule(f)

    cpp_template._get_module_from_stack = fast
    try:
        yield
    finally:
        cpp_template._get_module_from_stack = slow


def template_system(name: str):
    """``@TemplateSystem.define(name)`` for a block of the calling module: its scope given,
    and its three instantiations (float, AutoDiffXd, Expression) made at once, without
    a stack walk (:func:`_module_by_frame_globals`): ``import se3drake.cli.verbs`` in
    1.1 s instead of 2.4 s, in every CLI call and every worker process."""
    scope = sys.modules[sys._getframe(1).f_globals["__name__"]]

    def define(instantiation_func):
        with _module_by_frame_globals():
            template = TemplateSystem.define(name, scope=scope)(instantiation_func)
            for param in list(template.param_list):     # float, AutoDiffXd, Expression
                template.get_instantiation(param)       # now, not at first use
        return template
    return define


def symbolic_quiet(T):
    """Decorator for a block's callbacks in its ``TemplateSystem`` body: for
    ``T = Expression`` the callback runs with numpy's ``invalid`` flag ignored (numpy
    reports an invalid value after every object-array loop over Drake's Expressions
    although there is none, RobotLocomotion/drake#17898; pydrake's own filter for it
    does not survive a test runner's or a user's ``-W error``); for ``float`` and
    ``AutoDiffXd`` it returns the callback itself: no cost on the paths that run
    millions of times (the float run's warnings are :func:`ieee_arithmetic`'s)."""
    if T is not Expression:
        return _identity
    def wrap(callback):
        @functools.wraps(callback)
        def quiet(*args):
            with np.errstate(invalid="ignore"):
                return callback(*args)
        return quiet
    return wrap


def _identity(callback):
    return callback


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
