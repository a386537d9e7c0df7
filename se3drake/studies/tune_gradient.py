"""A stand-in for the exact sensitivities: the cost of a run and its gradient with
respect to a compiled loop's parameter slots, by central differences of compiled runs.

The interface is the one of ``se3drake.run.sensitivity`` (forward sensitivities
integrated beside the state in the generated C, issue 23 item 2): :class:`CostTerm`,
:class:`SensitivityResult` and a class taking ``(loop, simulation, parameters, cost)``
with ``run(x0, duration, parameter_vector=None)``.  :class:`FiniteDifferenceSensitivity`
computes the same numbers another way: each run is a run of the compiled integrator
(:class:`~se3drake.run.batch.CompiledIntegrator`, Drake's ``runge_kutta3`` step for
step) logging every step, the cost is the trapezoidal rule over the logged steps, and
the gradient is ``(J(p + h e_i) - J(p - h e_i)) / 2h`` per slot, ``h = step * max(1,
|p_i|)``: 2 P + 1 runs for P slots, accurate to O(h^2) plus the integrator's error
control, which chooses other steps for other parameters (on Figure 5.2's loop, 10 s runs
at accuracy 1e-4, the gradient chained to the gains agreed with central differences of
the cost at 1 % steps to 0.05-8 % per gain; ``tests/test_tune.py`` checks a directional
derivative to 2 %: it agreed to 0.01-0.5 %).  The tuner takes the class as a parameter
(:func:`se3drake.studies.tune.tune`'s ``integrator``), so switching to the exact one is
one line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, List, Sequence, Tuple

import numpy as np

from se3drake.run.batch import COMPLETED, CompiledIntegrator


@dataclass(frozen=True)
class CostTerm:
    """J += weight * integral_0^T t**time_power * |y(t) - reference|^2 dt

    ``source``: ``"state"`` (entries ``indices`` of the compiled loop's continuous
    state) or ``"block.port"`` (an exposed output, e.g. ``"tracker.control"``)."""
    source: str
    indices: Tuple[int, ...] = ()
    reference: Tuple[float, ...] = ()
    weight: float = 1.0
    time_power: int = 0


@dataclass
class SensitivityResult:
    """One run: the cost, its gradient (one entry per parameter name's slot), the
    final continuous state, the integrator's outcome and its steps."""
    cost: float
    gradient: np.ndarray
    final_state: np.ndarray
    outcome: Any
    steps: int


_NAME = re.compile(r"^(?P<name>[^\[\]]+)(\[(?P<i>\d+)\])?$")


def parameter_slots(plan, names: Sequence[str]) -> List[int]:
    """The parameter slots (indices into the parameter vector) of ``names``:
    ``block.name`` (every slot of the parameter, in order) or ``block.name[i]`` (the
    slot of flat entry i).  ValueError for an unknown name or an entry the code holds
    as a constant."""
    rows = {f"{plan['system_names'][p['block']]}.{p['name']}": p
            for p in plan.get("parameters", ())}
    out: List[int] = []
    for name in names:
        m = _NAME.match(str(name))
        p = rows.get(m.group("name")) if m else None
        if p is None:
            raise ValueError(f"compiled loop: no parameter {name!r} (the loop's are "
                             f"{', '.join(rows) or 'none'})")
        if m.group("i") is None:
            out.extend(p["offset"] + g for g in range(len(p["groups"])))
            continue
        i = int(m.group("i"))
        g = next((g for g, group in enumerate(p["groups"]) if i in group), None)
        if g is None:
            raise ValueError(f"compiled loop: {name} is a constant of the generated code "
                             "(0, 1 or not finite when it was traced), not a slot")
        out.append(p["offset"] + g)
    return out


class FiniteDifferenceSensitivity:
    """The stand-in (module doc) for ``se3drake.run.sensitivity.SensitivityIntegrator``.

    Args:
        loop: a :class:`~se3drake.run.compiled.CompiledLoop` the compiled integrator
            runs, with loggers: the whole state (``state``) and one per ``block.port``
            source of the cost.
        simulation: the run settings (accuracy, max step).
        parameters: the names (:func:`parameter_slots`) the gradient is taken for.
        cost: the :class:`CostTerm` s.
        step: the relative difference step.
    """

    def __init__(self, loop, simulation, parameters: Sequence[str],
                 cost: Sequence[CostTerm], step: float = 1e-3):
        self.loop = loop
        self.slots = parameter_slots(loop.plan, parameters)
        self.cost = tuple(cost)
        self.step = float(step)
        loggers = loop.loggers
        outputs = loop.plan["outputs"]
        self.integrator = CompiledIntegrator(loop, simulation, loggers)
        sources = {sin.get_name(): int(pout) for (sin, _), (sout, pout)
                   in loop.diagram.connection_map().items() if sout is loop.system}
        by_output = {}
        for name, lg in loggers.items():
            out = outputs[sources[lg.get_name()]]
            by_output[out["name"]] = (name, bool(out.get("whole_state")))
        plant = loop.plan["system_names"].index("plant")
        plant_index = list(loop.plan["state_index"][str(plant)])
        self._reads = []
        for term in self.cost:
            if term.source == "state":
                name, whole = by_output.get("plant.state", (None, False))
                if name is None:
                    raise ValueError("the loop logs no state (build it with log=True)")
                cols = list(term.indices) if whole else [plant_index.index(i)
                                                         for i in term.indices]
            else:
                if term.source not in by_output:
                    raise ValueError(f"the loop logs no output {term.source!r} (the "
                                     f"logged: {', '.join(by_output) or 'none'})")
                name, _ = by_output[term.source]
                cols = list(term.indices)
            self._reads.append((name, np.asarray(cols, dtype=int),
                                np.asarray(term.reference, dtype=float)))

    def _cost(self, x0, duration, p) -> Tuple[float, Any]:
        self.loop.system.set_parameter_vector(p)
        out = self.integrator.run(x0, [float(duration)], position=False)
        if out.code != COMPLETED:
            return float("inf"), out
        J = 0.0
        for term, (name, cols, ref) in zip(self.cost, self._reads):
            t, data = out.logs[name]
            e = data[:, cols] - ref
            f = np.sum(e * e, axis=1) * (t ** term.time_power if term.time_power else 1.0)
            J += term.weight * float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))
        return J, out

    @np.errstate(all="ignore")
    def run(self, x0, duration, parameter_vector=None) -> SensitivityResult:
        """Cost and gradient of the run from ``x0`` over ``duration`` (s) with the
        parameter vector (None: the loop's now); the loop's parameters are left as given."""
        p0 = (self.loop.system.parameter_vector() if parameter_vector is None
              else np.asarray(parameter_vector, dtype=float).copy())
        grad = np.zeros(len(self.slots))
        for k, s in enumerate(self.slots):
            h = self.step * max(1.0, abs(p0[s]))
            p = p0.copy()
            p[s] = p0[s] + h
            jp, _ = self._cost(x0, duration, p)
            p[s] = p0[s] - h
            jm, _ = self._cost(x0, duration, p)
            grad[k] = (jp - jm) / (2 * h)
        J, out = self._cost(x0, duration, p0)
        return SensitivityResult(cost=J, gradient=grad, final_state=out.x, outcome=out,
                                 steps=out.steps)
