"""The checks every scenario kind shares, run before anything is built.

Each scenario kind (the position loop in :mod:`se3drake.scenarios.tracking`, path
following in :mod:`se3drake.scenarios.path`, ...) validates its own conditions
(gains against the theorems, rotations, block pairings) and calls these for
what they share:

* :func:`read_scenario_text`: the file exists, is a regular file (a FIFO, a
  device, a socket or a folder is refused before it is opened: :func:`read_file_bytes`,
  also used for vehicle files), is at most ``SE3DRAKE_MAX_FILE_SIZE`` (10 MB), is
  UTF-8, is not empty, is a YAML mapping and has no duplicate key;
* :func:`check_numbers`: every number anywhere in the loaded dataclass tree is
  finite (the message names the key path and the value);
* :func:`check_inertia`: symmetric positive definite *and* physically possible
  (each principal moment at most the sum of the other two);
* :func:`check_simulation`: the integrator exists, and duration, accuracy,
  max_step, log_period and the budgets are in range.

Every failure is a :class:`~se3drake.core.errors.InputError` whose message names the
key path and the value; the caller prefixes the file.
"""

from __future__ import annotations

import dataclasses
import math
import os
import stat
from typing import Optional

import numpy as np
import yaml

from se3drake.blocks.vehicle.vehicle_plant import check_inertia as spd
from se3drake.core.errors import InputError
from se3drake.core.limits import check_duration, format_bytes, limit


#: Drake's integrator schemes a scenario may name (``cenic`` needs a MultibodyPlant).
INTEGRATORS = ("bogacki_shampine3", "explicit_euler", "implicit_euler", "radau1", "radau3",
               "runge_kutta2", "runge_kutta3", "runge_kutta5", "semi_explicit_euler",
               "velocity_implicit_euler")


class _DuplicateKeyLoader(yaml.SafeLoader):
    """A safe loader that refuses a mapping with a key given twice and keeps tags."""


def _mapping(loader, node, deep=False):
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            continue
        if key in seen:
            raise InputError(f"key {key!r} is given twice (lines {seen[key] + 1} and "
                             f"{key_node.start_mark.line + 1}); a YAML mapping keeps only "
                             "the last one, so say which you mean")
        seen[key] = key_node.start_mark.line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_DuplicateKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)


_DuplicateKeyLoader.add_multi_constructor(
    "!", lambda loader, suffix, node: (_mapping(loader, node, deep=True)
                                       if isinstance(node, yaml.MappingNode) else None))


def _not_regular(mode) -> Optional[str]:
    """What a file of stat mode ``mode`` is when it is not a regular file, else None."""
    for test, what in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return what
    return None if stat.S_ISREG(mode) else "not a regular file"


def read_file_bytes(path, what: str = "scenario file") -> bytes:
    """The bytes of the input file ``path``, read safely; InputError naming the path
    when it is missing, not a regular file, unreadable or too large.

    Anything but a regular file (a folder, a FIFO, which would block the read for
    ever, a character device such as /dev/zero, which never ends, a block device, a
    socket) is refused from its ``stat`` *before* it is opened; it is then opened
    without blocking, checked again, and read with a bounded read of at most
    ``SE3DRAKE_MAX_FILE_SIZE`` bytes (10 MB; a larger file is refused: the size
    ``stat`` gives is not trusted alone, /proc files say 0)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"{what} not found: {path}") from None
    except OSError as e:
        raise InputError(f"{path}: cannot be read ({e.strerror or e})") from None
    kind = _not_regular(st.st_mode)
    if kind is not None:
        raise InputError(f"{path}: is {kind}, not a {what}; give a regular YAML file")
    cap = int(limit("MAX_FILE_SIZE"))

    def too_large(size):
        pretty = f" ({format_bytes(cap)})" if cap >= 1024 else ""
        return InputError(f"{path}: is {size}, past the ceiling of {cap} bytes{pretty} "
                          f"for a {what} (SE3DRAKE_MAX_FILE_SIZE raises it)")
    if st.st_size > cap:
        raise too_large(f"{st.st_size} bytes")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as e:
        raise InputError(f"{path}: cannot be read ({e.strerror or e})") from None
    try:
        kind = _not_regular(os.fstat(fd).st_mode)      # replaced since the stat?
        if kind is not None:
            raise InputError(f"{path}: is {kind}, not a {what}; give a regular YAML file")
        chunks, n = [], 0
        while n <= cap:
            chunk = os.read(fd, min(1 << 20, cap + 1 - n))
            if not chunk:
                break
            chunks.append(chunk)
            n += len(chunk)
    except OSError as e:
        raise InputError(f"{path}: cannot be read ({e.strerror or e})") from None
    finally:
        os.close(fd)
    if n > cap:
        raise too_large(f"more than {cap} bytes")
    return b"".join(chunks)


def read_scenario_text(path) -> str:
    """The text of a scenario file, or InputError saying what is wrong with it (the
    file checks of :func:`read_file_bytes`: a regular file of at most 10 MB)."""
    raw = read_file_bytes(path, "scenario file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: is not UTF-8 text (byte {e.start}); a scenario is a "
                         "YAML file") from e
    check_yaml_document(text, str(path))
    return text


def check_yaml_document(text: str, where: str):
    """InputError unless ``text`` is a YAML mapping without duplicate keys."""
    try:
        doc = yaml.load(text, Loader=_DuplicateKeyLoader)
    except InputError as e:
        raise InputError(f"{where}: {e}") from e
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise InputError(f"{where}: not valid YAML{at}: {problem}") from e
    if doc is None:
        raise InputError(f"{where}: the file holds no scenario (it is empty or only "
                         "comments)")
    if not isinstance(doc, dict):
        raise InputError(f"{where}: a scenario is a YAML mapping of keys, got a "
                         f"{type(doc).__name__}")
    return doc


def _walk(obj, path):
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            if f.name.startswith("_"):
                continue
            yield from _walk(getattr(obj, f.name), f"{path}.{f.name}" if path else f.name)
    elif isinstance(obj, (list, tuple)):
        for i, item in enumerate(obj):
            yield from _walk(item, f"{path}[{i}]")
    elif isinstance(obj, bool):
        return
    elif isinstance(obj, (int, float, np.floating, np.integer)):
        yield path, obj


#: per type, what :func:`_walk` does with its values: ("fields", names), ("items",),
#: ("number",) or ("none",) (a function of the type alone).
_KINDS: dict = {}


def _kind(obj):
    t = type(obj)
    k = _KINDS.get(t)
    if k is None:
        if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            k = ("fields", tuple(f.name for f in dataclasses.fields(obj)
                                 if not f.name.startswith("_")))
        elif isinstance(obj, (list, tuple)):
            k = ("items",)
        elif isinstance(obj, bool):
            k = ("none",)
        elif isinstance(obj, (int, float, np.floating, np.integer)):
            k = ("number",)
        else:
            k = ("none",)
        _KINDS[t] = k
    return k


def _all_finite(obj) -> bool:
    """Whether every number :func:`_walk` yields is finite, without building the key
    paths (the common case of :func:`check_numbers`: a study's per-sample validation)."""
    k = _kind(obj)
    if k[0] == "number":
        return math.isfinite(float(obj))
    if k[0] == "items":
        return all(_all_finite(item) for item in obj)
    if k[0] == "fields":
        return all(_all_finite(getattr(obj, name)) for name in k[1])
    return True


def check_numbers(obj, path=""):
    """InputError at the first number in the tree that is NaN or infinite."""
    if _all_finite(obj):
        return
    for key, value in _walk(obj, path):
        if not math.isfinite(float(value)):
            raise InputError(f"{key} must be a finite number, got {value!r}")


def check_inertia(J, key="vehicle.inertia"):
    """J as a 3x3 array: symmetric, positive definite and physically possible (the
    plant's own check, :func:`se3drake.blocks.vehicle.vehicle_plant.check_inertia`, as an
    InputError naming ``key``)."""
    try:
        return spd(J, key)
    except ValueError as e:
        raise InputError(str(e)) from e


def check_positive(value, key, allow_zero=False):
    v = float(value)
    if not math.isfinite(v) or (v < 0 if allow_zero else v <= 0):
        raise InputError(f"{key} must be a finite number {'>= 0' if allow_zero else '> 0'}, "
                         f"got {value!r}")
    return v


def check_seed(value, key):
    if isinstance(value, bool) or not float(value).is_integer() or not 0 <= value < 2 ** 32:
        raise InputError(f"{key} must be an integer in [0, 2^32), got {value!r}")
    return int(value)


def check_simulation(s, key="simulation", duration=None):
    """The run settings (``duration`` overrides ``s.duration``, as ``--duration``)."""
    if s.integrator not in INTEGRATORS:
        raise InputError(f"{key}.integrator: unknown scheme {s.integrator!r} (choose one of "
                         f"{', '.join(INTEGRATORS)})")
    T = check_duration(float(s.duration if duration is None else duration),
                       f"{key}.duration" if duration is None else "--duration")
    if not (0 < s.accuracy < 1):
        raise InputError(f"{key}.accuracy must be in (0, 1), got {s.accuracy!r}")
    if not (math.isfinite(s.max_step) and s.max_step > 0):
        raise InputError(f"{key}.max_step must be a finite number > 0 (s), got "
                         f"{s.max_step!r}")
    lp = s.log_period
    if not (math.isfinite(lp) and lp >= 0):
        raise InputError(f"{key}.log_period must be >= 0 (s; 0 logs every step), got {lp!r}")
    if lp > 0 and lp > T / 2:
        raise InputError(f"{key}.log_period = {lp:g} s leaves fewer than three samples of a "
                         f"{T:g} s run; make it at most {T / 2:g} s (or 0: every step)")
    if lp > 0 and T / lp > limit("MAX_EVENTS"):
        raise InputError(f"{key}.log_period = {lp:g} s gives {T / lp:.3g} samples, past the "
                         f"ceiling {limit('MAX_EVENTS'):.3g} (SE3DRAKE_MAX_EVENTS)")
    for name in ("max_wall_time",):
        v = getattr(s, name, None)
        if v is not None and not (v > 0 and not math.isnan(v)):
            raise InputError(f"{key}.{name} must be > 0 (s), got {v!r}")
    ms = getattr(s, "max_steps", None)
    if ms is not None and not (float(ms).is_integer() and ms > 0):
        raise InputError(f"{key}.max_steps must be a positive integer, got {ms!r}")
    mm = getattr(s, "max_log_memory", None)
    top = limit("MAX_LOG_MEMORY")        # a malformed SE3DRAKE_MAX_LOG_MEMORY: now
    limit("MAX_CSV_SIZE")                # (and SE3DRAKE_MAX_CSV_SIZE), not after the run
    if mm is not None:
        if isinstance(mm, bool) or not (math.isfinite(mm) and mm > 0):
            raise InputError(f"{key}.max_log_memory must be a finite number > 0 (bytes), "
                             f"got {mm!r}")
        if mm > top:
            raise InputError(f"{key}.max_log_memory = {mm:g} bytes is past the ceiling "
                             f"{top:g} bytes ({format_bytes(top)}; SE3DRAKE_MAX_LOG_MEMORY "
                             "raises it)")
    df = getattr(s, "divergence_factor", None)
    if df is not None and not (math.isfinite(df) and df > 1):
        raise InputError(f"{key}.divergence_factor must be a finite number > 1, got {df!r}")
    tol = getattr(s, "target_tolerance", None)
    if tol is not None and not (math.isfinite(tol) and tol > 0):
        raise InputError(f"{key}.target_tolerance must be > 0 (m), got {tol!r}")
    return T


def check_events(period, duration, key, delay=0.0):
    """A periodic block's buffer (delay / period) and event count (duration / period)
    within their ceilings."""
    if delay and delay / period > limit("MAX_BUFFER"):
        raise InputError(f"{key}: delay / period = {delay / period:.3g} buffer entries, past "
                         f"the ceiling {limit('MAX_BUFFER'):.3g} (SE3DRAKE_MAX_BUFFER)")
    if duration / period > limit("MAX_EVENTS"):
        raise InputError(f"{key}: period {period:g} s gives {duration / period:.3g} updates "
                         f"in {duration:g} s, past the ceiling {limit('MAX_EVENTS'):.3g} "
                         "(SE3DRAKE_MAX_EVENTS)")


#: the unit of each initial-state key checked against :data:`MAX_MAGNITUDE`.
MAGNITUDE_UNITS = {"position": "m", "velocity": "m/s", "angular_velocity": "rad/s"}


def check_delay(delay, duration, key, duration_key):
    """InputError unless a delay is shorter than the run: with ``delay >= duration`` no
    delayed sample reaches the plant before the end, so the run is open loop throughout
    and measures nothing of the closed loop."""
    d, T = float(delay), float(duration)
    if d >= T:
        raise InputError(f"{key} = {d:g} s is not shorter than the run ({duration_key} = "
                         f"{T:g} s): no delayed sample would reach the plant before the end, "
                         "so the loop would stay open the whole run")
    return d


def duration_key(duration, key="simulation"):
    """The key that sets a run's duration: ``--duration`` when it overrides, else
    ``<key>.duration``."""
    return f"{key}.duration" if duration is None else "--duration"


def as_input_error(e: Exception, where: str) -> InputError:
    """Any ValueError of a law's ``check()`` as an InputError located at ``where``."""
    return InputError(f"{where}: {e}" if where else str(e))


def check_block(block, where: str, *args):
    """``block.check(*args)`` (a law's or a block's conditions); its ValueError as an
    InputError naming the key and the block's tag: ``where (!Tag): why``."""
    try:
        return block.check(*args)
    except InputError:
        raise
    except ValueError as e:
        raise InputError(f"{where} (!{type(block).__name__}): {e}") from e


BACKENDS = ("compiled", "diagram")
