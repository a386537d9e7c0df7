"""The schema pieces every scenario kind shares: the vehicle and simulation settings, the
YAML tag loader and the schema-error locator.
"""

import copy
import dataclasses
import difflib
import typing
from dataclasses import dataclass, field
from typing import Optional, Union

import yaml

from se3drake.core.geometry import STANDARD_GRAVITY


_J_TABLE_5_1 = [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]


@dataclass
class Vehicle:
    """Physical parameters and the plant's attitude representation.

    Defaults (a key the file omits): Table 5.1's vehicle, ``mass`` 2 kg, ``inertia``
    1.2416 I kg m^2, ``gravity`` 9.81 m/s^2, ``representation`` rotation_matrix."""
    mass: float = 2.0
    inertia: list[list[float]] = field(default_factory=lambda: copy.deepcopy(_J_TABLE_5_1))
    gravity: float = STANDARD_GRAVITY
    #: rotation_matrix | quaternion | euler
    representation: str = "rotation_matrix"

    #: run-time parameters of the compiled loop (:mod:`se3drake.core.parameters`): the
    #: blocks built from them read them from the generated code's inputs.
    RUNTIME_FIELDS = ("mass", "inertia", "gravity")


@dataclass
class Simulation:
    """Integration settings.

    Attributes (defaults in brackets):
        duration: simulated time (s) [20].
        integrator: a Drake integrator scheme name (``runge_kutta3``, ``runge_kutta5``,
            ...) [runge_kutta3].
        accuracy: the error-controlled integrator's target accuracy [1e-4].
        max_step: largest step (s) [0.1].
        log_period: logging period (s); 0 logs every integrator step [0].  The summary
            is computed from every logged sample; ``trajectory.csv`` holds at most
            ``SE3DRAKE_MAX_CSV_SIZE`` bytes (50 MB), every k-th sample when the run
            logged more (:func:`se3drake.run.tables.csv_rows`).
        backend: ``compiled`` (the continuous part of the loop generated as one
            compiled block, :mod:`se3drake.run.compiled`) or ``diagram`` (every block a
            Python LeafSystem); the same steps and results to round-off.
        max_wall_time, max_steps, max_log_memory, divergence_factor, stop_on_divergence,
            target_tolerance: when a run stops early and what counts as reaching
            the target (:mod:`se3drake.run.watch`).
    """
    duration: float = 20.0
    integrator: str = "runge_kutta3"
    accuracy: float = 1e-4
    max_step: float = 0.1
    log_period: float = 0.0
    backend: str = "compiled"
    #: wall-clock budget (s): a run past it stops with ``"status": "stopped"``.
    max_wall_time: float = 3600.0
    #: integrator step budget (None: none).
    max_steps: Optional[int] = None
    #: bytes the run's logs may hold (None: the ceiling SE3DRAKE_MAX_LOG_MEMORY,
    #: 128 MiB); past it the run stops with ``"status": "stopped"``.
    max_log_memory: Optional[float] = None
    #: a position error past ``divergence_factor * max(initial distance, 1 m)``
    #: is divergence: the run stops with ``"status": "diverged"``...
    divergence_factor: float = 100.0
    #: ... unless this is false (then the summary only flags it).
    stop_on_divergence: bool = True
    #: ``reached_target`` in the summary: final position error below this (m).
    target_tolerance: float = 0.05


def _first_line(e):
    lines = [ln for ln in str(e).splitlines() if ln.strip()]
    return lines[0] if lines else type(e).__name__


class _TagLoader(yaml.SafeLoader):
    """A YAML loader that keeps ``!Tag`` mappings as dicts with a ``__tag__`` key."""


class _TaggedValue(dict):
    """A ``!Tag`` value of :class:`_TagLoader`: a dict with a ``__tag__`` key, and the
    tag's line in the file (``line``, 1-based) for the unknown-tag message."""
    line = None


def _construct_tagged(loader, suffix, node):
    value = loader.construct_mapping(node, deep=True) if isinstance(node, yaml.MappingNode) \
        else {}
    value = _TaggedValue(value)
    value["__tag__"] = suffix
    value.line = node.start_mark.line + 1
    return value


def close_matches(word, choices, n=3):
    """The choices closest to a misspelt ``word`` (difflib, ignoring case), best first."""
    by_lower = {}
    for c in choices:
        by_lower.setdefault(str(c).lower(), c)
    found = difflib.get_close_matches(str(word).lower(), list(by_lower), n=n, cutoff=0.6)
    return [by_lower[f] for f in found]


def did_you_mean(word, choices, prefix="") -> str:
    """``"; did you mean X?"`` (or ``"X or Y"``) for the choices close to ``word``, or
    the empty string."""
    close = close_matches(word, choices)
    return f"; did you mean {' or '.join(prefix + c for c in close)}?" if close else ""


def _unknown_tag(value, path, known=(), mapping=False):
    """The message for a ``!tag`` the schema has no block of at ``path``."""
    line = getattr(value, "line", None)
    at = f"at {path or 'the top level'}" + (f" (line {line})" if line else "")
    here = (", ".join("!" + n for n in known) if known else
            f"none (write the {'mapping' if mapping else 'value'} itself, without a tag)")
    hint = did_you_mean(value["__tag__"], known, "!")
    return f"unknown tag !{value['__tag__']} {at}; known tags here: {here}{hint}"


_TagLoader.add_multi_constructor("!", _construct_tagged)


def _type_problem(value, schema, path, extra_keys=()):
    """A message for the first place where ``value`` does not fit ``schema``, or None
    (``extra_keys``: more keys the top level accepts, read before the schema)."""
    origin = typing.get_origin(schema)
    args = typing.get_args(schema)
    if origin is Union:
        if type(None) in args and value is None:
            return None
        classes = [a for a in args if a is not type(None)]
        if len(classes) == 1:
            return _type_problem(value, classes[0], path)
        names = [c.__name__ for c in classes]
        tag = value.get("__tag__") if isinstance(value, dict) else None
        if tag is None:
            return _type_problem(value, classes[0], path)
        if tag not in names:
            return _unknown_tag(value, path, names)
        body = {k: v for k, v in value.items() if k != "__tag__"}      # the chosen block
        return _type_problem(body, classes[names.index(tag)], path)
    if isinstance(value, dict) and "__tag__" in value:      # a tag where no block is chosen
        return _unknown_tag(value, path, mapping=dataclasses.is_dataclass(schema))
    if origin is list:
        if not isinstance(value, list):
            return f"{path}: expected a list, got {value!r}"
        for i, item in enumerate(value):
            why = _type_problem(item, args[0], f"{path}[{i}]")
            if why:
                return why
        return None
    if dataclasses.is_dataclass(schema):
        if not isinstance(value, dict):
            return f"{path}: expected a mapping of {schema.__name__} fields, got {value!r}"
        hints = typing.get_type_hints(schema)
        known = [f.name for f in dataclasses.fields(schema)]
        for key, item in value.items():
            if key == "__tag__" or (not path and key in extra_keys):
                continue
            sub = f"{path}.{key}" if path else key
            if key not in known:      # the key path says where; the closest keys, what
                valid = known + ([] if path else list(extra_keys))
                return (f"{sub}: unknown key for {schema.__name__}"
                        f"{did_you_mean(key, valid)} (known keys: {', '.join(valid)})")
            why = _type_problem(item, hints[key], sub)
            if why:
                return why
        return None
    if schema is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{path}: expected a number, got {value!r}"
        return None
    if schema is str:
        if not isinstance(value, str):
            return f"{path}: expected a string, got {value!r}"
        return None
    return None


def locate_schema_error(text, schema, extra_keys=()):
    """Name the key where a YAML text fails its schema (None if not found); an unknown
    key comes with the closest known ones (``extra_keys``: more keys the top level
    accepts, e.g. ``robustness``, cut from the text before the schema reads it)."""
    try:
        doc = yaml.load(text, Loader=_TagLoader)
    except yaml.YAMLError as e:
        return f"not valid YAML: {e}"
    if doc is None:
        return None
    return _type_problem(doc, schema, "", extra_keys)
