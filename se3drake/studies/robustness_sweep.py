"""One-parameter sweeps of the robustness study along chains of values.
"""

import sys
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from se3drake.scenarios.robustness import RobustnessSpec
from se3drake.scenarios.tracking import Scenario
from se3drake.studies.robustness import RobustnessSetup, run_robustness


# --------------------------------------------------------------------------
# One-dimensional sweeps: where convergence first fails
# --------------------------------------------------------------------------
@dataclass
class SweepChain:
    """A 1-D search for the first failing value of one parameter.

    The parameter is ``origin + sign * d`` for ``d`` in ``[0, max_delta]`` (``d = 0``
    is the nominal loop, no parameter set); the search stops when the first failure
    is bracketed to ``resolution`` in d."""
    name: str
    parameter: str
    origin: float
    sign: float
    max_delta: float
    resolution: float

    def value(self, d: float) -> float:
        return float(self.origin + self.sign * d)


def _key(d):
    return round(float(d), 12)


def sweep(scenario: Scenario, spec: RobustnessSpec, chains: List[SweepChain], *,
          points: int = 3, duration: Optional[float] = None, workers: int = 2,
          executor=None, backend: Optional[str] = None, stream=None,
          label: str = "") -> Dict[str, Any]:
    """Find, for each chain, the smallest d whose run fails (module doc's criterion).

    Round 0 runs d = 0 (once, shared by the chains), ``max_delta`` and ``points``
    values evenly inside; every later round runs ``points`` values evenly inside the
    bracket (largest converged d below the first failure, first failure), so the
    bracket shrinks by ``points + 1`` per round, until it is at most ``resolution``.
    All the chains' runs of a round are one :func:`run_robustness` call (on
    ``executor`` if given).  A failure between two converged grid values (a
    non-monotone region narrower than the grid) is not seen.

    Returns {"chains": {name: {...}}, "runs": n, "wall_s": s}; each chain has
    ``status`` (``bracketed``, ``no failure up to the range's end`` or ``fails at
    nominal``), ``converged_up_to`` and ``first_failure`` (parameter values), their
    midpoint ``threshold``, and every run (``evaluations``, by parameter value).
    """
    stream = sys.stderr if stream is None else stream   # resolved per call
    import time as _time
    t0 = _time.perf_counter()
    T = float(scenario.simulation.duration if duration is None else duration)
    state = {c.name: {"lo": 0.0, "hi": None, "done": False, "runs": {}} for c in chains}
    nominal: Dict[str, Any] = {}
    index = 0
    runs = 0
    rnd = 0
    while True:
        todo: List[Tuple[Optional[SweepChain], float]] = []
        if rnd == 0:
            todo.append((None, 0.0))
        for c in chains:
            st = state[c.name]
            if st["done"]:
                continue
            if rnd == 0:
                ds = list(np.linspace(0.0, c.max_delta, points + 2)[1:])
            else:
                ds = list(np.linspace(st["lo"], st["hi"], points + 2)[1:-1])
            todo += [(c, float(d)) for d in ds if _key(d) not in st["runs"]]
        if not todo:
            break
        ics = []
        base_ic = RobustnessSetup(spec, scenario, T).fixed_initial(scenario, 0)
        for c, d in todo:
            ic = dict(base_ic, index=index)
            ic["parameters"] = {} if c is None else {c.parameter: c.value(d)}
            ics.append(ic)
            index += 1
        stream.write(f"robustness sweep{(' ' + label) if label else ''}: round {rnd}, "
                     f"{len(ics)} runs\n")
        stream.flush()
        res = run_robustness(scenario, spec, len(ics), 0, workers=workers, executor=executor,
                             duration=T, backend=backend, initial_conditions=ics,
                             chunksize=1, progress=False, stream=stream)
        runs += len(ics)
        by_index = {r["index"]: r for r in res["results"]}
        for (c, d), ic in zip(todo, ics):
            r = by_index[ic["index"]]
            row = {"d": d, "converged": r["converged"], "status": r["status"],
                   "final_error_m": r["final_position_error_m"],
                   "max_error_m": r["max_excursion_m"],
                   "settling_time_s": r["settling_time_s"], "reason": r.get("reason")}
            if c is None:
                nominal = row
                for cc in chains:
                    state[cc.name]["runs"][_key(0.0)] = dict(row)
            else:
                state[c.name]["runs"][_key(d)] = row
        for c in chains:
            st = state[c.name]
            if st["done"]:
                continue
            ev = sorted(st["runs"].values(), key=lambda r: r["d"])
            fails = [r["d"] for r in ev if not r["converged"]]
            if not fails:
                st.update(done=True, hi=None, lo=max(r["d"] for r in ev))
                continue
            f = min(fails)
            below = [r["d"] for r in ev if r["converged"] and r["d"] < f]
            if not below:
                st.update(done=True, hi=f, lo=None)
                continue
            st["lo"], st["hi"] = max(below), f
            if st["hi"] - st["lo"] <= c.resolution * (1 + 1e-9):
                st["done"] = True
        rnd += 1
        if all(state[c.name]["done"] for c in chains):
            break
    out: Dict[str, Any] = {"chains": {}, "runs": runs, "rounds": rnd, "points": points,
                           "duration_s": T, "nominal": nominal,
                           "wall_s": _time.perf_counter() - t0}
    for c in chains:
        st = state[c.name]
        ev = sorted(st["runs"].values(), key=lambda r: r["d"])
        for r in ev:
            r["value"] = c.value(r["d"])
        if st["hi"] is None:
            status, lo, hi = "no failure up to the range's end", c.value(st["lo"]), None
        elif st["lo"] is None:
            status, lo, hi = "fails at nominal", None, c.value(st["hi"])
        else:
            status, lo, hi = "bracketed", c.value(st["lo"]), c.value(st["hi"])
        out["chains"][c.name] = {
            "parameter": c.parameter, "origin": c.origin, "sign": c.sign,
            "max_delta": c.max_delta, "resolution": c.resolution, "status": status,
            "converged_up_to": lo, "first_failure": hi,
            "threshold": None if lo is None or hi is None else 0.5 * (lo + hi),
            "evaluations": ev}
    return out
