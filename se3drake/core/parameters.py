"""Run-time parameters: the numbers of a block that a run may change without changing
the loop's structure (mass, inertia, gains, wind, drag coefficients, ...).

The compiled backend (:mod:`se3drake.run.compiled`) traces a block once on symbolic
variables; a number the block declares here becomes a *parameter* of the generated code
(a slot of its input vector, set when the loop is built) instead of a constant, so one
compiled program serves every value of it.  The diagram backend is unchanged: a float
block computes with its own attributes as before.

The protocol (all optional; a block without it has no run-time parameters):

``block.runtime_parameters() -> {name: float | array}``
    The values now, as floats (derived numbers included: the plant's ``inertia_inv``
    is declared beside ``inertia``, computed by the same float code the diagram runs,
    so the generated code stays exact; a derived number may also be computed in the
    calc methods from declared ones, which the trace then records as operations).
``block.use_runtime_parameters(values)``
    On the block's symbolic clone only (``ToSymbolic()``): compute with ``values``
    (the same names, arrays of ``Expression`` of the same shapes, or a scalar) from
    now on.  A copy of a shared law object is changed, never the law itself.
``law.runtime_parameters()`` / ``law.with_runtime_parameters(values)``
    The same for a law object a block holds (a copy that computes with ``values``);
    :func:`law_parameters` and :func:`with_law_parameters` prefix the names
    (``law.K1``).
``RUNTIME_FIELDS`` (a class attribute of a law's or a scenario's dataclass)
    The fields whose values are not constants of the compiled code: run-time
    parameters of the blocks built from it, or numbers of blocks that stay Drake
    systems (a random source's seed and period, a sample-and-hold's delay):
    :func:`se3drake.run.simulate.scenario_key` leaves them out of the key of the
    compiled code's cache (a loop built from a cached trace is checked against its
    Diagram, :func:`se3drake.run.compiled.agrees_with_reference`, so a field listed
    by mistake costs a trace, not a wrong result).

A number that a block's construction or its calc methods *branch* on (a saturation
that is off when its level is 0, a representation, a flag) is not a run-time parameter:
it stays a constant of the generated code and part of the loop's structure.  So are
the entries of a parameter that are exactly 0 or 1 or not finite (:func:`structural`):
they are kept as constants, as the trace folds them (``0 x = 0``, ``1 x = x``), so a
diagonal inertia or unit gains cost no operation, and which entries they are is part of
the structure (a loop built for other such entries is traced again).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any, Dict, Mapping

import numpy as np


#: the name of a Drake leaf's numeric parameter group i (a run-time parameter too: a
#: ``ConstantVectorSource``'s value, :mod:`se3drake.run.compiled_params`).
NUMERIC = "numeric_parameter[{}]"


def structural(value: float) -> bool:
    """An entry of a parameter that stays a constant of the generated code: 0 (either
    sign), 1, or not finite (module doc)."""
    return value == 0.0 or value == 1.0 or not math.isfinite(value)


def float_values(obj, names) -> Dict[str, np.ndarray]:
    """{name: float array} of attributes ``names`` of ``obj`` (a scalar as a 0-d array)."""
    return as_floats({n: getattr(obj, n) for n in names})


def as_floats(values: Mapping[str, Any]) -> Dict[str, np.ndarray]:
    """{name: float array} of ``values`` (a scalar as a 0-d array): a block's run-time
    parameters as :func:`float_values` gives them, from the values themselves."""
    return {n: np.array(v, dtype=float) for n, v in values.items()}


def scalar_or_array(value):
    """A parameter's value as a block computes with it: a 0-d array as its scalar."""
    a = np.asarray(value, dtype=object) if not isinstance(value, np.ndarray) else value
    return a.reshape(()).item() if a.ndim == 0 else a


def set_attributes(obj, values: Mapping[str, Any]):
    """Set ``obj.<name>`` to each value (a 0-d array as its scalar)."""
    for name, v in values.items():
        setattr(obj, name, scalar_or_array(v))


def law_parameters(prefix: str, law) -> Dict[str, np.ndarray]:
    """A law's :meth:`runtime_parameters` with names ``prefix.name`` ({} without any)."""
    get = getattr(law, "runtime_parameters", None)
    if get is None:
        return {}
    return {f"{prefix}.{k}": np.array(v, dtype=float) for k, v in get().items()}


def with_law_parameters(prefix: str, law, values: Mapping[str, Any]):
    """``law.with_runtime_parameters`` of the entries ``prefix.name`` of ``values``
    (the law itself when there are none)."""
    mine = {k[len(prefix) + 1:]: v for k, v in values.items() if k.startswith(prefix + ".")}
    if not mine:
        return law
    return law.with_runtime_parameters({k: scalar_or_array(v) for k, v in mine.items()})


def own(values: Mapping[str, Any]) -> Dict[str, Any]:
    """The entries of ``values`` without a dotted prefix (the block's own attributes)."""
    return {k: v for k, v in values.items() if "." not in k}


def without_runtime_values(obj):
    """A copy of a tree of dataclasses (a scenario) whose ``RUNTIME_FIELDS`` hold zeros of
    the same shape instead of their values (None stays None): what determines the
    structure of the compiled code of the loop built from ``obj``.  ``obj`` is not
    modified; lists, tuples and dicts are walked."""
    kind = _tree_kind(obj)
    if kind[0] == "dataclass":
        out = copy.copy(obj)
        for name, runtime in kind[1]:
            v = getattr(obj, name)
            object.__setattr__(out, name, _zeros(v) if runtime else without_runtime_values(v))
        return out
    if kind[0] == "sequence":
        return type(obj)(without_runtime_values(v) for v in obj)
    if kind[0] == "dict":
        return {k: without_runtime_values(v) for k, v in obj.items()}
    return obj


#: per type, how :func:`without_runtime_values` walks its values (a function of the type
#: alone, decided once: a robustness study calls it per sample).
_TREE_KINDS: Dict[type, tuple] = {}


def _tree_kind(obj) -> tuple:
    t = type(obj)
    kind = _TREE_KINDS.get(t)
    if kind is None:
        if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            runtime = set(getattr(t, "RUNTIME_FIELDS", ()))
            kind = ("dataclass", tuple((f.name, f.name in runtime)
                                       for f in dataclasses.fields(obj)))
        elif isinstance(obj, (list, tuple)):
            kind = ("sequence",)
        elif isinstance(obj, dict):
            kind = ("dict",)
        else:
            kind = ("leaf",)
        _TREE_KINDS[t] = kind
    return kind


def _zeros(v):
    if v is None or isinstance(v, (str, bool)):
        return v
    if isinstance(v, (list, tuple)):
        return type(v)(_zeros(x) for x in v)
    if isinstance(v, np.ndarray):
        return np.zeros_like(v)
    return type(v)(0) if isinstance(v, (int, float, np.integer, np.floating)) else v
