"""Sampling the Monte Carlo initial states: uniform quaternions on S^3 and positions,
velocities and rates from uniform ranges.
"""

from __future__ import annotations

from typing import Any, Dict, Iterator, List, Optional

import numpy as np

from se3drake.core.geometry import quat_to_rotation
from se3drake.core.limits import limit
from se3drake.scenarios.tracking import Scenario, target_function
from se3drake.studies.compare import goal_text


DEFAULT_POSITION_RANGE = 2.0


DEFAULT_VELOCITY_RANGE = 1.0


DEFAULT_RATE_RANGE = 1.0


# --------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------
def goal_point(scenario: Scenario) -> np.ndarray:
    """The centre of the sampled positions: x_d(0), where the errors are measured from
    (the target, a !Hover reference's point, or a moving reference's start)."""
    return np.asarray(target_function(scenario)(0.0), dtype=float)


def measured_against(scenario: Scenario) -> str:
    """What a sample's position error is measured against, in words (the report's)."""
    return goal_text(scenario)


def uniform_quaternion(rng) -> np.ndarray:
    """A unit quaternion uniform on S^3 (so sigma(Q) is uniform on SO(3)): a normalised
    4-D standard Gaussian.  The sign is the drawn one (eta < 0 half of the time)."""
    while True:
        g = rng.standard_normal(4)
        n = float(np.linalg.norm(g))
        if n > 1e-12:
            return g / n


def uniform_quaternions(rng, n) -> np.ndarray:
    """n quaternions from :func:`uniform_quaternion` (n, 4)."""
    return np.array([uniform_quaternion(rng) for _ in range(int(n))]).reshape(-1, 4)


def draw_initial_conditions(scenario: Scenario, samples: int, seed: int,
                            position_range=DEFAULT_POSITION_RANGE,
                            velocity_range=DEFAULT_VELOCITY_RANGE,
                            rate_range=DEFAULT_RATE_RANGE) -> List[Dict[str, Any]]:
    """The samples' initial states (see the module doc), as plain dicts.

    Each dict has ``index``, ``position``, ``velocity``, ``quaternion`` (scalar first,
    the drawn sign), ``attitude`` (R = sigma(Q) as a list of rows) and
    ``angular_velocity``.  Sample k does not depend on ``samples``.
    """
    rng = np.random.default_rng(seed)
    xbar = goal_point(scenario)
    out = []
    for k in range(int(samples)):
        Q = uniform_quaternion(rng)
        x = xbar + rng.uniform(-position_range, position_range, 3)
        v = rng.uniform(-velocity_range, velocity_range, 3)
        w = rng.uniform(-rate_range, rate_range, 3)
        out.append({"index": k, "position": x.tolist(), "velocity": v.tolist(),
                    "quaternion": Q.tolist(), "attitude": quat_to_rotation(Q).tolist(),
                    "angular_velocity": w.tolist()})
    return out


def _draw_one(rng, xbar, k, position_range, velocity_range, rate_range) -> Dict[str, Any]:
    """Sample k from ``rng``: the draws of :func:`draw_initial_conditions`, in its order."""
    Q = uniform_quaternion(rng)
    x = xbar + rng.uniform(-position_range, position_range, 3)
    v = rng.uniform(-velocity_range, velocity_range, 3)
    w = rng.uniform(-rate_range, rate_range, 3)
    return {"index": k, "position": x.tolist(), "velocity": v.tolist(),
            "quaternion": Q.tolist(), "attitude": quat_to_rotation(Q).tolist(),
            "angular_velocity": w.tolist()}


def iter_initial_conditions(scenario: Scenario, samples: int, seed: int,
                            position_range=DEFAULT_POSITION_RANGE,
                            velocity_range=DEFAULT_VELOCITY_RANGE,
                            rate_range=DEFAULT_RATE_RANGE,
                            chunk: Optional[int] = None) -> Iterator[List[Dict[str, Any]]]:
    """The samples of :func:`draw_initial_conditions`, drawn lazily: lists of at most
    ``chunk`` (default ``limit("SAMPLE_CHUNK")``) dicts, each list drawn when it is asked
    for, from one generator, so their concatenation is exactly the eager draw."""
    chunk = int(limit("SAMPLE_CHUNK") if chunk is None else chunk)
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    rng = np.random.default_rng(seed)
    xbar = goal_point(scenario)
    k, n = 0, int(samples)
    while k < n:
        m = min(chunk, n - k)
        yield [_draw_one(rng, xbar, k + i, position_range, velocity_range, rate_range)
               for i in range(m)]
        k += m


def _dist(values) -> Dict[str, Any]:
    """min / median / p90 / max (and n) of the non-None values."""
    a = np.array([v for v in values if v is not None], dtype=float)
    if a.size == 0:
        return {"n": 0, "min": None, "median": None, "p90": None, "max": None}
    return {"n": int(a.size), "min": float(a.min()), "median": float(np.median(a)),
            "p90": float(np.percentile(a, 90)), "max": float(a.max())}


# --------------------------------------------------------------------------
# What a study does per sample
# --------------------------------------------------------------------------
class SampleSetup:
    """What a study built on :func:`run_montecarlo` does per sample (module doc).

    The base class is the Monte Carlo's own study: random initial states, the
    scenario unchanged, the runner's record.  Subclasses override any of the
    methods; instances are pickled to the workers with every task.
    """
    #: the study's name in the replay files' names and headers.
    label = "Monte Carlo"
    #: suffix of a replay scenario's name (``<scenario>_<suffix>_seedS_sampleK``).
    name_suffix = "mc"
    #: pass ``keep_trajectory=True`` to the runner (``record`` must drop it).
    keep_trajectory = False

    def draw(self, scenario: Scenario, samples: int, seed: int, chunk: int,
             position_range=DEFAULT_POSITION_RANGE, velocity_range=DEFAULT_VELOCITY_RANGE,
             rate_range=DEFAULT_RATE_RANGE) -> Iterator[List[Dict[str, Any]]]:
        """The samples, lazily, in lists of at most ``chunk``; each dict has
        ``index`` and the keys of an initial state (:func:`draw_initial_conditions`)."""
        return iter_initial_conditions(scenario, samples, seed, position_range,
                                       velocity_range, rate_range, chunk=chunk)

    def scenario(self, base: Scenario, sample: Dict[str, Any]) -> Scenario:
        """The scenario sample ``sample`` runs (``base`` must not be modified)."""
        return base

    def record(self, rec: Dict[str, Any], sample: Dict[str, Any]) -> Dict[str, Any]:
        """The study's record of a sample from the runner's ``rec``."""
        return rec
