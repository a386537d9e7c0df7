"""``se3drake tune``: gains chosen to minimise a stated cost over a set of runs, inside
the laws' own conditions (issue 23).

The problem
    minimise over the free gains g (:mod:`se3drake.studies.tune_gains`) the mean over
    the runs (:mod:`se3drake.studies.tune_runs`: the scenario's initial state and
    ``samples`` random ones, optionally with the robustness ranges' plants) of the cost
    of :mod:`se3drake.scenarios.tune` (position error, thrust and torque effort, a
    time-weighted settling term), subject to
      * every condition of the laws that is linear in the gains (Section 5.1's
        ``M1j < M2j/2``, ``M23 < g``, the integral law's ``MIj < M1j``, (5.3)'s
        distinct weights) as linear constraints, positivity and ``tune.bounds`` as
        bounds (each gain within [lo, hi] times its initial value);
      * ``max_thrust``: the bound the outer saturation puts on |T_d| below the limit
        (a smooth nonlinear constraint of the gains);
    and, checked on a candidate before it is returned (it is not smooth in the gains):
      * ``max_torque``: the largest torque over the tuning runs below the limit;
      * with a ``sample_and_hold``: the largest stable delay
        (:func:`se3drake.studies.delay_margin.max_stable_delay`) at least
        ``delay_margin_factor`` times the hold's delay.  The runs then fly the loop
        without the hold (the compiled integrator runs no Drake block with state);
    and finally the laws' own ``check()``: the tuned scenario is validated
    (:func:`se3drake.scenarios.tracking.validate`), i.e. every law is constructed with
    the tuned gains.  Candidates are tried from the lowest cost up: the best one that
    passes is returned, never one that fails.

The optimiser
    Drake's ``MathematicalProgram`` solved by **SNOPT** (``SnoptSolver``, which the pip
    wheel of Drake ships): a sparse SQP method for smooth problems with few variables
    and a costly objective.  It needs only the cost's value and gradient (no Hessian,
    which IPOPT would approximate anyway with its limited-memory option), takes few
    evaluations per iteration (the cost of an evaluation is the runs), keeps every
    iterate inside the linear constraints and bounds, and stops on a major-iteration
    limit (``tune.iterations``) or an evaluation limit (``tune.max_evaluations``).  The
    variables are the gains over their initial values
    (y = g / g0, all of order 1); the cost is over the initial cost.  The gradient is
    the sensitivity integrator's (the class passed as ``integrator``; by default
    :data:`se3drake.studies.tune_runs.DEFAULT_INTEGRATOR`, the exact forward
    sensitivities of :class:`se3drake.run.sensitivity.SensitivityIntegrator`: the
    tangent of the same generated program as the compiled loop, integrated beside the
    state in C, one run per initial state and plant for every gain at once).

Progress and Ctrl-C
    Every evaluation of the cost prints one line on stderr (``tune: evaluation k:
    cost ..., best feasible ...``) and is recorded (``evaluations``: the cost, the
    gains, whether feasible; SNOPT's major iterations take one or more evaluations
    each).  Ctrl-C (or a ``callback`` raising KeyboardInterrupt) stops the solver and
    returns the best feasible point so far (``status: interrupted``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import sys
import time
from typing import Any, Callable, Dict, List, Optional

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue
from pydrake.solvers import MathematicalProgram, SnoptSolver, SolverOptions

from se3drake.core.errors import InputError
from se3drake.run.batch import INTEGRATORS
from se3drake.scenarios.robustness import RobustnessSpec
from se3drake.scenarios.tracking import Scenario, validate
from se3drake.scenarios.tune import TuneSpec
from se3drake.studies.delay_margin import max_stable_delay
from se3drake.studies.stability import linearize_scenario
from se3drake.studies.tune_gains import (free_gains, gain_values, linear_constraints,
                                         thrust_bound, with_gains)
from se3drake.studies.tune_runs import (DEFAULT_INTEGRATOR, FAILED_COST, Evaluator,
                                        ParallelEvaluator, draw_runs)

class _EvaluationLimit(Exception):
    """Raised in the cost when ``tune.max_evaluations`` is reached (SNOPT stops)."""


#: a constraint within this (relative) of its bound is reported active.
ACTIVE_TOL = 1e-3


def _run_scenario(scenario: Scenario, spec: TuneSpec) -> Scenario:
    """The scenario the runs fly: the tune's duration, without the hold (module doc)."""
    sc = copy.deepcopy(scenario)
    if spec.duration is not None:
        sc.simulation = dataclasses.replace(sc.simulation, duration=float(spec.duration))
    sc.sample_and_hold = None
    return sc


def check_tunable(scenario: Scenario, spec: TuneSpec, robustness: RobustnessSpec):
    """InputError when the scenario cannot be tuned (what and why)."""
    if scenario.simulation.integrator not in INTEGRATORS:
        raise InputError(f"simulation.integrator is {scenario.simulation.integrator}: the "
                         "tuner's runs are the compiled integrator's, which reproduces "
                         f"{', '.join(INTEGRATORS)} (set simulation.integrator to it)")
    if scenario.reference is not None:
        raise InputError("the scenario tracks a reference; the tuner measures "
                         "regulation to target_position (remove 'reference:')")
    if spec.robustness and not robustness.varied():
        raise InputError("tune.robustness is true but the scenario has no robustness: "
                         "ranges to draw from (add a 'robustness:' block)")
    if spec.robustness:
        robustness.check(scenario)
        if robustness.turbulence is not None or robustness.gyro_bias is not None:
            raise InputError("robustness.turbulence and robustness.gyro_bias need "
                             "Drake's noise sources, which the compiled runs do not take; "
                             "vary mass, inertia, wind_speed or rotor drag")
    for key in ("disturbance", "sensors", "estimator"):
        if getattr(scenario, key) is not None:
            raise InputError(f"the scenario has '{key}:' (noise sources or sampled "
                             "sensors, which the compiled runs do not take)")


class Tuner:
    """One tuning (module doc); :meth:`solve` returns the result dict."""

    def __init__(self, scenario: Scenario, spec: TuneSpec, robustness: RobustnessSpec,
                 integrator=None, progress: Optional[bool] = True,
                 stream=None, callback: Optional[Callable[[Dict[str, Any]], None]] = None):
        self.t0 = time.perf_counter()
        self.scenario, self.spec, self.robustness = scenario, spec.check(), robustness
        check_tunable(scenario, spec, robustness)
        self.run_sc = _run_scenario(scenario, spec)
        validate(self.run_sc)
        self.gains = free_gains(scenario, spec.free)
        self.g0 = gain_values(scenario, self.gains)
        if np.any(self.g0 <= 0):
            bad = [g.name for g, v in zip(self.gains, self.g0) if v <= 0]
            raise InputError(f"the free gains must start > 0: {', '.join(bad)}")
        self.A, self.b, self.texts = linear_constraints(scenario, self.gains,
                                                      spec.min_thrust_fraction)
        self.progress, self.stream, self.callback = progress, stream, callback
        self.runs = draw_runs(self.run_sc, spec, robustness)
        self.held = draw_runs(self.run_sc, spec, robustness, held_out=True)
        integrator = DEFAULT_INTEGRATOR if integrator is None else integrator
        self.integrator_name = f"{integrator.__module__}.{integrator.__name__}"
        # the held-out runs, in this process (also checks that the loop can run here)
        self.held_out = Evaluator(self.run_sc, spec, self.gains, self.held, integrator) \
            if self.held else None
        self.evaluator = ParallelEvaluator(self.run_sc, spec, self.gains, self.runs,
                                           integrator, spec.workers)
        self.evaluations: List[Dict[str, Any]] = []
        self.J0: Optional[float] = None
        self.interrupted = False
        self.limited = False
        self.build_s = time.perf_counter() - self.t0

    # -- feasibility ----------------------------------------------------------------------
    def thrust(self, g) -> Optional[float]:
        return thrust_bound(with_gains(self.scenario, self.gains, g))

    def feasible_linear(self, g) -> bool:
        lo, hi = self.spec.bounds
        y = np.asarray(g) / self.g0
        if np.any(y < lo * (1 - 1e-9)) or np.any(y > hi * (1 + 1e-9)):
            return False
        if self.A.size and np.any(self.A @ g > self.b + 1e-12 * (1 + np.abs(self.b))):
            return False
        T = self.thrust(g)
        return not (self.spec.max_thrust is not None and T is not None
                    and T > self.spec.max_thrust)

    def violations(self, g) -> List[str]:
        """What a candidate breaks (module doc's checks; empty: it may be returned)."""
        out = []
        sc = with_gains(self.scenario, self.gains, g)
        try:
            validate(sc)
        except ValueError as e:
            out.append(f"law check: {e}")
        if not self.feasible_linear(g):
            out.append("bounds, linear conditions or thrust limit")
        recs = self.evaluator.measure(g)
        if not all(r["completed"] for r in recs):
            out.append("a tuning run did not complete")
        elif self.spec.max_torque is not None:
            tau = max(r["max_torque_Nm"] for r in recs)
            if tau > self.spec.max_torque:
                out.append(f"max torque {tau:.4g} N m > max_torque {self.spec.max_torque:g}")
        if self.scenario.sample_and_hold is not None:
            d = self.scenario.sample_and_hold.delay
            m = max_stable_delay(sc)["max_stable_delay_s"]
            if m is None or m < self.spec.delay_margin_factor * d:
                out.append(f"delay margin {m} s < {self.spec.delay_margin_factor:g} x the "
                           f"hold's delay {d:g} s")
        return out

    # -- the cost as SNOPT sees it -------------------------------------------------------
    def _cost(self, y_ad):
        if len(self.evaluations) >= self.spec.evaluation_limit():
            self.limited = True
            raise _EvaluationLimit(f"{len(self.evaluations)} evaluations")
        y = np.asarray(ExtractValue(y_ad), dtype=float).reshape(-1)
        dy = ExtractGradient(y_ad)
        g = self.g0 * y
        try:
            J, grad, costs = self.evaluator.evaluate(g)
        except KeyboardInterrupt:
            self.interrupted = True
            raise
        except ValueError:         # a law refuses g (SNOPT steps within its tolerance)
            J, grad, costs = FAILED_COST, np.zeros_like(g), [math.inf]
        ok = all(math.isfinite(c) for c in costs)
        if self.J0 is None:
            self.J0 = J if ok and J > 0 else 1.0
        rec = {"evaluation": len(self.evaluations) + 1, "cost": float(J) if ok else None,
               "gains": g.tolist(), "feasible": bool(ok and self.feasible_linear(g)),
               "failed_runs": int(sum(not math.isfinite(c) for c in costs)),
               "wall_s": time.perf_counter() - self.t0}
        self.evaluations.append(rec)
        self._show(rec)
        if self.callback is not None:
            try:
                self.callback(rec)
            except KeyboardInterrupt:
                self.interrupted = True
                raise
        value = J / self.J0
        gy = (grad * self.g0) / self.J0 if ok else np.zeros_like(g)
        return AutoDiffXd(float(value), np.asarray(gy) @ dy)

    def _best(self) -> Optional[Dict[str, Any]]:
        ok = [r for r in self.evaluations if r["feasible"] and r["cost"] is not None]
        return min(ok, key=lambda r: r["cost"]) if ok else None

    def _show(self, rec):
        if self.progress is False:
            return
        best = self._best()
        s = self.stream if self.stream is not None else sys.stderr
        cost = "failed run(s)" if rec["cost"] is None else f"{rec['cost']:.6g}"
        s.write(f"  tune: evaluation {rec['evaluation']}: cost {cost}, best feasible "
                f"{best['cost']:.6g} (start {self.evaluations[0]['cost'] or math.nan:.6g}), "
                f"wall {rec['wall_s']:.1f} s\n" if best else
                f"  tune: evaluation {rec['evaluation']}: cost {cost}, wall "
                f"{rec['wall_s']:.1f} s\n")
        s.flush()

    def _program(self):
        n = len(self.gains)
        prog = MathematicalProgram()
        y = prog.NewContinuousVariables(n, "y")
        lo, hi = self.spec.bounds
        prog.AddBoundingBoxConstraint(np.full(n, lo), np.full(n, hi), y)
        if self.A.size:
            prog.AddLinearConstraint(self.A * self.g0[None, :], np.full(len(self.b), -np.inf),
                                     self.b, y)
        if self.spec.max_thrust is not None and any(g.field in ("M2", "M") for g in self.gains):
            prog.AddConstraint(self._thrust_constraint, [-np.inf], [self.spec.max_thrust], y)
        prog.AddCost(self._cost, y)
        return prog, y

    def _thrust_constraint(self, y):
        # (5.1)'s bound m sqrt(M21^2 + M22^2 + (g + M23)^2), in the free M2 (or M)
        sc = self.scenario
        field = "M2" if hasattr(sc.translational, "M2") else "M"
        M = [float(a) for a in getattr(sc.translational, field)]
        M = np.array(M, dtype=object)
        for i, gn in enumerate(self.gains):
            if gn.stage == "translational" and gn.field == field:
                M[gn.index] = self.g0[i] * y[i]
        T0 = thrust_bound(sc)
        M0 = np.asarray(getattr(sc.translational, field), dtype=float)
        scale = T0 / math.sqrt(M0[0] ** 2 + M0[1] ** 2 + (self._gravity() + M0[2]) ** 2)
        r = M[0] * M[0] + M[1] * M[1] + (self._gravity() + M[2]) * (self._gravity() + M[2])
        return np.array([scale * np.sqrt(r)])

    def _gravity(self):
        cm = self.scenario.controller_model
        g = None if cm is None else cm.gravity
        return float(self.scenario.vehicle.gravity if g is None else g)

    # -- the solve -----------------------------------------------------------------------
    def solve(self) -> Dict[str, Any]:
        prog, y = self._program()
        solver = SnoptSolver()
        opts = SolverOptions()
        sid = solver.solver_id()
        opts.SetOption(sid, "Major iterations limit", int(self.spec.iterations))
        opts.SetOption(sid, "Major optimality tolerance", 1e-4)
        opts.SetOption(sid, "Major step limit", 0.5)
        opts.SetOption(sid, "Verify level", -1)
        status, message = "converged", None
        t_solve = time.perf_counter()
        try:
            res = solver.Solve(prog, np.ones(len(self.gains)), opts)
            info = res.get_solver_details().info
            message = f"SNOPT info {info}"
            status = "converged" if res.is_success() else "stopped"
        except (RuntimeError, KeyboardInterrupt, _EvaluationLimit) as e:
            if self.interrupted:
                status, message = "interrupted", f"stopped by Ctrl-C ({type(e).__name__})"
            elif self.limited:
                status, message = "stopped", (f"the evaluation limit "
                                              f"({self.spec.evaluation_limit()}) was reached")
            else:
                self.evaluator.close(now=True)
                raise
        return self._result(status, message, time.perf_counter() - t_solve)

    def close(self):
        self.evaluator.close(now=self.interrupted)

    def _result(self, status, message, solve_s) -> Dict[str, Any]:
        start = self.evaluations[0] if self.evaluations else None
        cands = sorted((r for r in self.evaluations if r["feasible"] and r["cost"] is not None),
                       key=lambda r: r["cost"])
        refused, chosen = [], None
        for r in cands[:8]:          # the best few: each check runs the tuning runs
            why = self.violations(np.asarray(r["gains"]))
            if not why:
                chosen = r
                break
            refused.append({"evaluation": r["evaluation"], "violations": why})
        out: Dict[str, Any] = {
            "scenario": self.scenario.name, "free": [g.name for g in self.gains],
            "solver": "SNOPT (pydrake.solvers.SnoptSolver)",
            "integrator": self.integrator_name,
            "status": status, "solver_message": message,
            "interrupted": self.interrupted, "runs": len(self.runs),
            "held_out_runs": len(self.held), "duration_s": self.run_sc.simulation.duration,
            "weights": self.spec.weights(), "spec": dataclasses.asdict(self.spec),
            "gains_before": dict(zip([g.name for g in self.gains], self.g0.tolist())),
            "evaluations": self.evaluations, "refused": refused,
            "build_s": self.build_s, "solve_s": solve_s,
        }
        if chosen is None:
            out.update(status="infeasible", gains_after=None, tuned_scenario=None,
                       cost_before=start and start["cost"], cost_after=None)
            out["wall_s"] = time.perf_counter() - self.t0
            return out
        g = np.asarray(chosen["gains"])
        out.update(gains_after=dict(zip([gn.name for gn in self.gains], g.tolist())),
                   chosen_evaluation=chosen["evaluation"],
                   cost_before=start["cost"], cost_after=chosen["cost"],
                   active_constraints=self.active(g),
                   tuned_scenario=with_gains(self.scenario, self.gains, g))
        out["wall_s"] = time.perf_counter() - self.t0
        return out

    def active(self, g) -> List[str]:
        """The constraints at their bound (within :data:`ACTIVE_TOL` relative)."""
        out = []
        lo, hi = self.spec.bounds
        for gn, v, v0 in zip(self.gains, g, self.g0):
            if abs(v / v0 - lo) <= ACTIVE_TOL * lo:
                out.append(f"{gn.name} at its lower bound {lo:g} x {v0:g}")
            if abs(v / v0 - hi) <= ACTIVE_TOL * hi:
                out.append(f"{gn.name} at its upper bound {hi:g} x {v0:g}")
        if self.A.size:
            for a, b, text in zip(self.A, self.b, self.texts):
                if abs(a @ g - b) <= ACTIVE_TOL * max(1.0, abs(b), float(np.abs(a) @ np.abs(g))):
                    out.append(text)
        T = self.thrust(g)
        if self.spec.max_thrust is not None and T is not None and \
                abs(T - self.spec.max_thrust) <= ACTIVE_TOL * self.spec.max_thrust:
            out.append(f"|T_d| bound {T:.4g} N at max_thrust {self.spec.max_thrust:g} N")
        return out


def compare_runs(tuner: Tuner, result: Dict[str, Any]) -> Dict[str, Any]:
    """Before/after numbers (the report's): the tuning runs and the held-out runs at the
    start gains and the tuned ones, the manifold eigenvalues (``linearize``) and the
    delay margin where there is a hold."""
    out: Dict[str, Any] = {}
    if result.get("gains_after") is None:
        return out
    g1 = np.array(list(result["gains_after"].values()))
    held = tuner.held_out
    for label, g in (("before", tuner.g0), ("after", g1)):
        out[label] = {"tuning_runs": _summary(tuner.evaluator.measure(g)),
                      "held_out_runs": _summary(held.measure(g)) if held else None}
        sc = with_gains(tuner.scenario, tuner.gains, g)
        try:
            lin = linearize_scenario(sc)
            out[label]["eigenvalues"] = lin["eigenvalues"]
            out[label]["spectral_abscissa"] = lin.get("spectral_abscissa")
            out[label]["verdict"] = lin.get("verdict")
        except ValueError as e:
            out[label]["eigenvalues"], out[label]["verdict"] = None, f"not analysed: {e}"
        if sc.sample_and_hold is not None:
            out[label]["delay_margin_s"] = max_stable_delay(sc)["max_stable_delay_s"]
    return out


def _summary(recs) -> Dict[str, Any]:
    done = [r for r in recs if r["completed"]]

    def mean(k):
        v = [r[k] for r in done if r[k] is not None]
        return float(np.mean(v)) if v else None
    settle = [r["settling_time_s"] for r in done]
    return {"runs": len(recs), "completed": len(done),
            "mean_cost": mean("cost"), "mean_settling_time_s":
                float(np.mean(settle)) if settle and all(s is not None for s in settle) else None,
            "settled": int(sum(s is not None for s in settle)),
            "max_settling_time_s": max((s for s in settle if s is not None), default=None),
            "largest_error_m": max((r["max_error_m"] for r in done), default=None),
            "largest_overshoot_m": max((r["overshoot_m"] for r in done
                                        if r["overshoot_m"] is not None), default=None),
            "mean_effort": mean("effort"),
            "max_thrust_N": max((r["max_thrust_N"] for r in done), default=None),
            "max_torque_Nm": max((r["max_torque_Nm"] for r in done), default=None),
            "per_run_cost": [r["cost"] for r in recs]}


def tune(scenario: Scenario, spec: Optional[TuneSpec] = None, *,
         robustness: Optional[RobustnessSpec] = None, integrator=None,
         progress: Optional[bool] = True, stream=None, callback=None,
         compare: bool = True) -> Dict[str, Any]:
    """Tune the scenario's gains (module doc); the result dict (``gains_before``,
    ``gains_after``, ``evaluations``, ``active_constraints``, ``tuned_scenario``, and
    with ``compare`` the before/after numbers under ``comparison``)."""
    tuner = Tuner(scenario, spec or TuneSpec(), robustness or RobustnessSpec(),
                  integrator=integrator, progress=progress, stream=stream, callback=callback)
    try:
        result = tuner.solve()
        if compare:
            result["comparison"] = compare_runs(tuner, result)
    finally:
        tuner.close()
    result["wall_s"] = time.perf_counter() - tuner.t0
    return result
