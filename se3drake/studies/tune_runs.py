"""The runs ``se3drake tune`` averages its cost over, and their evaluation.

The runs: the scenario's own initial state, then ``samples`` initial states of the Monte
Carlo sampler (:func:`se3drake.studies.montecarlo_sampling.draw_initial_conditions`:
attitudes uniform on SO(3), positions, velocities and rates from its boxes), with the
robustness study's plant drawn per run when asked
(:class:`se3drake.studies.robustness.RobustnessSetup`: mass, inertia, wind, drag; the
controller's model nominal).  The held-out runs are drawn the same way from another
seed.

:class:`Evaluator` holds, per loop structure among its runs, the compiled loop of the
*generic* scenario (:func:`se3drake.studies.tune_gains.generic`) built by
:class:`~se3drake.run.simulate.LoopRunner` (cached on disk like every compiled loop), a
sensitivity integrator on it (by default the exact one,
:class:`se3drake.run.sensitivity.SensitivityIntegrator`; a class of the same signature
may be passed)
and each run's initial state and parameter vector.  :meth:`Evaluator.evaluate` gives the
mean cost and its gradient with respect to the free gains (the slots' gradient chained
through :class:`~se3drake.studies.tune_gains.GainMap`'s Jacobian);
:meth:`Evaluator.measure` the runs' numbers for the report (the cost again, settling
time, largest error, control effort, largest thrust and torque) from the compiled
integrator's logs.  :class:`ParallelEvaluator` splits the runs over worker processes.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from se3drake.core.errors import InputError
from se3drake.run.batch import COMPLETED, CompiledIntegrator, unsupported
from se3drake.run.compiled_params import ParameterError
from se3drake.run.simulate import LoopRunner, scenario_key, set_loop_parameters
from se3drake.run.summary import SETTLING_RADIUS, settling_time
from se3drake.scenarios.robustness import RobustnessSpec
from se3drake.scenarios.tracking import Scenario, controller_value
from se3drake.scenarios.tune import TuneSpec
from se3drake.studies.montecarlo_runner import initial_condition
from se3drake.studies.montecarlo_sampling import draw_initial_conditions, goal_point
from se3drake.studies.robustness import RobustnessSetup
from se3drake.studies.tune_gains import Gain, GainMap, generic
# The one line to change when the exact sensitivities are merged:
from se3drake.run.sensitivity import CostTerm, SensitivityIntegrator as DEFAULT_INTEGRATOR
from se3drake.studies.workers import ignore_sigint, stop_pool

#: the cost of a run that did not complete (diverged, raised): the optimiser backs off.
FAILED_COST = 1e12


def draw_runs(scenario: Scenario, spec: TuneSpec, robustness: RobustnessSpec, *,
              held_out: bool = False) -> List[Tuple[Scenario, Dict[str, Any]]]:
    """(the run's scenario, its initial-condition dict) of every run (module doc)."""
    setup = RobustnessSetup(robustness, scenario, 1.0)
    seed = spec.seed + (1 if held_out else 0)
    n = spec.held_out if held_out else spec.samples
    ics = draw_initial_conditions(scenario, n, seed)
    if not held_out:
        ics = [setup.fixed_initial(scenario, 0)] + ics
    rng = np.random.default_rng([seed, 23])
    out = []
    for k, ic in enumerate(ics):
        ic = dict(ic, index=k)
        sc = scenario
        if spec.robustness and robustness.varied():
            sc = setup.scenario(scenario, {"parameters": robustness.draw(rng)})
        out.append((sc, ic))
    return out


def cost_terms(scenario: Scenario, spec: TuneSpec, duration: float, plant_index
               ) -> List[CostTerm]:
    """The cost of :mod:`se3drake.scenarios.tune` as :class:`CostTerm` s, each weight over
    the duration (a mean over time, so the weights do not depend on it)."""
    xbar = tuple(float(a) for a in goal_point(scenario))
    pos = tuple(int(i) for i in plant_index[0:3])
    hover = float(controller_value(scenario, "mass")) * float(controller_value(scenario,
                                                                              "gravity"))
    w = spec.weights()
    terms = []
    if w["position"] > 0:
        terms.append(CostTerm("state", pos, xbar, w["position"] / duration, 0))
    if w["thrust"] > 0:
        terms.append(CostTerm("tracker.control", (0,), (hover,), w["thrust"] / duration, 0))
    if w["torque"] > 0:
        terms.append(CostTerm("tracker.control", (1, 2, 3), (0.0, 0.0, 0.0),
                              w["torque"] / duration, 0))
    if w["settling"] > 0:
        terms.append(CostTerm("state", pos, xbar, w["settling"] / duration ** 2, 1))
    if w["overshoot"] > 0:           # max(0, e . v)^2: the distance to the target growing
        vel = tuple(int(i) for i in plant_index[3:6])
        terms.append(CostTerm("state", pos, xbar, w["overshoot"] / duration, 0,
                              receding=vel))
    return terms


class Evaluator:
    """The runs' cost and gradient for a gains vector (module doc).

    Args:
        scenario: the scenario tuned (its duration the runs').
        spec: the tuning's settings.
        gains: the free gains.
        runs: (scenario, initial-condition dict) per run (:func:`draw_runs`).
        integrator: the sensitivity class (``(loop, simulation, parameters, cost)``;
            None: :data:`DEFAULT_INTEGRATOR`).
    """

    def __init__(self, scenario: Scenario, spec: TuneSpec, gains: Sequence[Gain],
                 runs: Sequence[Tuple[Scenario, Dict[str, Any]]], integrator=None):
        integrator = DEFAULT_INTEGRATOR if integrator is None else integrator
        self.scenario, self.spec, self.gains = scenario, spec, list(gains)
        self.duration = float(scenario.simulation.duration)
        self.map = GainMap(scenario, self.gains)
        names = set(self.map.values(self.start))
        self.loops: Dict[str, Dict[str, Any]] = {}
        self.runs = []
        for sc, ic in runs:
            gsc = generic(sc, self.gains)
            base_key = scenario_key(gsc, True)
            entry, key = None, base_key
            for k in range(len(self.loops) + 1):      # one loop per structure
                key = f"{base_key}#{k}"
                entry = self.loops.get(key)
                if entry is None:
                    break
                try:
                    set_loop_parameters(entry["loop"], gsc)
                    break
                except ParameterError:
                    entry = None
            if entry is None:
                runner = LoopRunner(gsc, "compiled", log=True,
                                    expose=[("tracker", "control")])
                loop = runner.loop
                why = ("the backend is the diagram" if runner.backend != "compiled"
                       else unsupported(loop, sc.simulation))
                if why is not None:
                    raise InputError(f"the compiled integrator does not run this loop "
                                     f"({why}), and the tuner's runs are its runs")
                plan = loop.plan
                plant = plan["system_names"].index("plant")
                pidx = plan["state_index"][str(plant)]
                sn = plan["system_names"]
                pnames = [f"{sn[p['block']]}.{p['name']}" for p in GainMap.rows(plan, names)]
                terms = cost_terms(sc, spec, self.duration, pidx)
                entry = {"runner": runner, "loop": loop, "names": pnames, "terms": terms,
                         "sens": integrator(loop, sc.simulation, pnames, terms),
                         "context": runner.diagram.CreateDefaultContext()}
                entry["slots"] = _slots(plan, pnames)
                self.loops[key] = entry
            runner, loop = entry["runner"], entry["loop"]
            # this run's parameters (its plant, wind...) and its initial state
            set_loop_parameters(loop, gsc)
            vector = loop.system.parameter_vector()
            ctx = entry["context"]
            runner.initialize(ctx, dataclasses.replace(
                gsc, initial=initial_condition(ic, runner.plant.representation)))
            x0 = loop.system.GetMyContextFromRoot(ctx).get_continuous_state_vector() \
                .CopyToVector()
            self.runs.append({"key": key, "x0": x0, "vector": vector, "index": ic["index"]})

    @property
    def start(self) -> np.ndarray:
        return np.array([float(getattr(getattr(self.scenario, g.stage), g.field)
                               if g.index is None else
                               getattr(getattr(self.scenario, g.stage), g.field)[g.index])
                         for g in self.gains])

    def evaluate(self, g) -> Tuple[float, np.ndarray, List[float]]:
        """(mean cost, its gradient d/d gains, each run's cost) at the gains ``g``."""
        values = self.map.values(g)
        jac = self.map.jacobian(g)
        total, grad, costs = 0.0, np.zeros(len(self.gains)), []
        for run in self.runs:
            entry = self.loops[run["key"]]
            plan = entry["loop"].plan
            p, J = GainMap.write(plan, run["vector"], values, jac)
            res = entry["sens"].run(run["x0"], self.duration, p)
            c = float(res.cost)
            if not (math.isfinite(c) and np.all(np.isfinite(res.gradient))):
                costs.append(math.inf)
                total += FAILED_COST
                continue
            costs.append(c)
            total += c
            grad += np.asarray(res.gradient) @ J[entry["slots"], :]
        n = max(len(self.runs), 1)
        return total / n, grad / n, costs

    def measure(self, g) -> List[Dict[str, Any]]:
        """Each run's numbers at the gains ``g`` (module doc), from the compiled
        integrator's logs (every step)."""
        values = self.map.values(g)
        out = []
        for run in self.runs:
            entry = self.loops[run["key"]]
            loop = entry["loop"]
            integ = entry.get("plain")
            if integ is None:
                integ = entry["plain"] = CompiledIntegrator(loop, self.scenario.simulation,
                                                            loop.loggers)
            p, _ = GainMap.write(loop.plan, run["vector"], values)
            loop.system.set_parameter_vector(p)
            with np.errstate(all="ignore"):
                res = integ.run(run["x0"], [self.duration], position=False)
            out.append(_numbers(res, entry["terms"], run["index"]))
        return out


def _numbers(res, terms, index) -> Dict[str, Any]:
    t, S = res.logs["state"]
    _, U = res.logs["control"]
    rec: Dict[str, Any] = {"index": int(index), "completed": res.code == COMPLETED,
                           "steps": int(res.steps)}
    if res.code != COMPLETED or len(t) < 2:
        rec.update(cost=None, settling_time_s=None, max_error_m=None, effort=None,
                   max_thrust_N=None, max_torque_Nm=None, final_error_m=None,
                   overshoot_m=None)
        return rec
    cost = 0.0
    pos = next((tm for tm in terms if tm.source == "state"), None)
    for tm in terms:
        data = S if tm.source == "state" else U
        e = data[:, list(tm.indices)] - np.asarray(tm.reference)
        if tm.receding:              # max(0, e . de/dt)^2 (CostTerm.receding)
            f = np.maximum(0.0, np.sum(e * data[:, list(tm.receding)], axis=1)) ** 2
        else:
            f = np.sum(e * e, axis=1)
        f = f * (t ** tm.time_power if tm.time_power else 1.0)
        cost += tm.weight * float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))
    xbar = np.asarray(pos.reference if pos is not None else (0.0, 0.0, 0.0))
    dist = np.linalg.norm(S[:, 0:3] - xbar, axis=1)
    hover = next((tm.reference[0] for tm in terms if tm.indices == (0,)), None)
    du = U[:, 0] - (hover if hover is not None else U[-1, 0])
    eff = du ** 2 + np.sum(U[:, 1:4] ** 2, axis=1)
    rec.update(cost=cost, settling_time_s=settling_time(t, dist, SETTLING_RADIUS),
               max_error_m=float(dist.max()), final_error_m=float(dist[-1]),
               overshoot_m=_overshoot(S[:, 0:3] - xbar),
               effort=float(np.sum(0.5 * (eff[1:] + eff[:-1]) * np.diff(t))),
               max_thrust_N=float(np.max(np.abs(U[:, 0]))),
               max_torque_Nm=float(np.max(np.linalg.norm(U[:, 1:4], axis=1))))
    return rec


#: a start closer to the target than this has no direction to overshoot along (m).
OVERSHOOT_MIN_START = 0.01


def _overshoot(e) -> Optional[float]:
    """How far the position passes the target along the initial error (m): the largest
    ``max(0, -e(t) . e(0)/|e(0)|)``, the step response's overshoot for a vector step;
    None for a start within :data:`OVERSHOOT_MIN_START` of the target."""
    n0 = float(np.linalg.norm(e[0]))
    if not n0 >= OVERSHOOT_MIN_START:
        return None
    return float(max(0.0, np.max(-(e @ (e[0] / n0)))))


def _slots(plan, names) -> List[int]:
    sn = plan["system_names"]
    rows = {f"{sn[p['block']]}.{p['name']}": p for p in plan.get("parameters", ())}
    return [rows[n]["offset"] + j for n in names for j in range(len(rows[n]["groups"]))]


# --------------------------------------------------------------------------
# Worker processes
# --------------------------------------------------------------------------
_WORKER: Dict[str, Any] = {}


def _init_worker(args):
    ignore_sigint()
    _WORKER["ev"] = Evaluator(*args)


def _evaluate_in_worker(g):
    return _WORKER["ev"].evaluate(g)


def _measure_in_worker(g):
    return _WORKER["ev"].measure(g)


class ParallelEvaluator:
    """:class:`Evaluator`'s interface over ``workers`` processes, each with a share of
    the runs (every ``workers``-th), which builds its loops once; 1 worker: in-process."""

    def __init__(self, scenario, spec, gains, runs, integrator, workers: int = 1):
        self.workers = max(1, min(int(workers), len(runs)))
        self.n = len(runs)
        self.order = [k for w in range(self.workers) for k in range(w, len(runs), self.workers)]
        if self.workers == 1:
            self.local = Evaluator(scenario, spec, gains, runs, integrator)
            self.pools = []
            return
        self.local = None
        self.pools = []
        for w in range(self.workers):
            share = [runs[k] for k in range(w, len(runs), self.workers)]
            self.pools.append(ProcessPoolExecutor(
                max_workers=1, initializer=_init_worker,
                initargs=((scenario, spec, gains, share, integrator),)))

    def evaluate(self, g):
        if self.local is not None:
            return self.local.evaluate(g)
        futures = [p.submit(_evaluate_in_worker, np.asarray(g)) for p in self.pools]
        parts = [f.result() for f in futures]
        total = sum(c * len(costs) for c, _, costs in parts)
        grad = sum(gr * len(costs) for _, gr, costs in parts)
        costs = self._ordered([costs for _, _, costs in parts])
        return total / self.n, grad / self.n, costs

    def measure(self, g):
        if self.local is not None:
            return self.local.measure(g)
        parts = [f.result() for f in [p.submit(_measure_in_worker, np.asarray(g))
                                      for p in self.pools]]
        return self._ordered(parts)

    def _ordered(self, parts):
        flat = [x for part in parts for x in part]
        out = [None] * self.n
        for k, x in zip(self.order, flat):
            out[k] = x
        return out

    def close(self, now: bool = False):
        for p in self.pools:
            if now:
                stop_pool(p)
            else:
                p.shutdown(wait=True)
        self.pools = []
