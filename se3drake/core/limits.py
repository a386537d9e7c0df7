"""Ceilings that keep a run, a buffer or a study from running away.

Each ceiling has a default here and is overridden by the environment variable
``SE3DRAKE_<NAME>`` (e.g. ``SE3DRAKE_MAX_SAMPLES=5000000``).  A value past its
ceiling is an input error (exit code 2) naming the key, the value and the
variable that lifts it; the README lists them.

=====================  ===========  ===============================================
name                   default      what it bounds
=====================  ===========  ===============================================
``MAX_DURATION``       1e6 s        simulated time of one run
``MAX_BUFFER``         1e6          entries of a delay buffer (delay / period)
``MAX_EVENTS``         1e8          sample-and-hold or noise updates of one run
                                    (duration / period)
``MAX_SAMPLES``        1e6          Monte Carlo / robustness samples of one study
``SAMPLE_CHUNK``       1000         samples drawn at once (they are drawn lazily)
``MAX_WORKERS``        the CPUs     worker processes (``--oversubscribe`` lifts it)
``MAX_LOG_MEMORY``     128 MiB      bytes of logged samples one run may hold (every
                                    log row: time + values, 8 bytes each; about
                                    700 000 steps of a single vehicle, whose run
                                    then peaks near 1 GB with its outputs).  Past it
                                    the run stops (``"status": "stopped"``, exit 5)
                                    with what it logged; ``simulation.max_log_memory``
                                    lowers it per scenario
``MAX_FILE_SIZE``      10 MB        bytes of one scenario or vehicle file
``MAX_CSV_SIZE``       50 MB        bytes of one run's ``trajectory.csv``: a run that
                                    logged more writes every k-th sample (the first
                                    and the last kept; the summary is computed from
                                    every sample and says ``trajectory_csv.every``)
=====================  ===========  ===============================================

Unlike the others, ``MAX_LOG_MEMORY`` is a budget checked during the run (by
:class:`se3drake.run.watch.RunWatch`, every few steps), not an input error.
"""

from __future__ import annotations

import os

import numpy as np

from se3drake.core.errors import InputError


DEFAULTS = {
    "MAX_DURATION": 1e6,
    "MAX_BUFFER": 1e6,
    "MAX_EVENTS": 1e8,
    "MAX_SAMPLES": 1e6,
    "SAMPLE_CHUNK": 1000,
    "MAX_LOG_MEMORY": float(128 * 2 ** 20),
    "MAX_FILE_SIZE": 10e6,
    "MAX_CSV_SIZE": 50e6,
}


def cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def limit(name: str) -> float:
    """The ceiling ``name`` (its environment override when set and valid)."""
    env = os.environ.get(f"SE3DRAKE_{name}")
    if name == "MAX_WORKERS":
        default = cpu_count()
    else:
        default = DEFAULTS[name]
    if env is None or env.strip() == "":
        return default
    try:
        v = float(env)
    except ValueError:
        raise InputError(f"environment variable SE3DRAKE_{name} must be a number, got {env!r}")
    if not v > 0:
        raise InputError(f"environment variable SE3DRAKE_{name} must be > 0, got {env!r}")
    return v


def format_bytes(n: float) -> str:
    """``n`` bytes for a message: ``256 MiB``, ``1.5 GiB``, ``900 bytes``."""
    n = float(n)
    for unit, size in (("GiB", 2 ** 30), ("MiB", 2 ** 20), ("KiB", 2 ** 10)):
        if n >= size:
            return f"{n / size:.4g} {unit}"
    return f"{n:.0f} bytes"


def check_duration(T, key="simulation.duration"):
    """A simulated time that is finite, > 0 and at most :data:`~se3drake.core.limits.MAX_DURATION`."""
    top = limit("MAX_DURATION")
    if not (np.isfinite(T) and T > 0):
        raise InputError(f"{key} must be a finite number > 0 (s), got {T!r}")
    if T > top:
        raise InputError(f"{key} = {T:g} s is longer than the ceiling {top:g} s "
                         "(SE3DRAKE_MAX_DURATION overrides it)")
    return T


#: The largest magnitude (per component) of a position (m), a velocity (m/s) or a body rate
#: (rad/s) a scenario may give.  1e9 m is 2.6 times the Moon's distance and 1e9 m/s three
#: times the speed of light: a larger value is a typo or a unit mistake, not a vehicle.  A
#: run does not refuse it by itself: past ~1e154 the square of the error overflows and a
#: run "completed" with infinite errors, and well before that the integrator's relative
#: accuracy (1e-6 of the state's size) exceeds the settling radius (5 cm).
MAX_MAGNITUDE = 1e9


def check_magnitude(values, key, unit="m"):
    """InputError when a component of ``values`` (a number or a vector, finite) exceeds
    :data:`MAX_MAGNITUDE`; the message names ``key`` and the value."""
    a = np.abs(np.asarray(values, dtype=float).reshape(-1))
    if a.size and float(np.max(a)) > MAX_MAGNITUDE:
        shown = np.asarray(values, dtype=float).tolist()
        raise InputError(f"{key} = {shown} is past the largest magnitude a scenario may give "
                         f"({MAX_MAGNITUDE:g} {unit} per component): a typo or a unit "
                         "mistake?")
    return values
