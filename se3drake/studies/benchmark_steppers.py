"""Benchmark study of the compiled integrator (:mod:`se3drake.run.batch`) against Drake's
Simulator stepping the same compiled loop (``stepper="drake"``), each row measured in one
run on this machine, the two paths one after the other on the same samples.

* :func:`montecarlo_row`: the Monte Carlo of Figure 5.2's loop (20 s samples, random
  attitudes, sampling and classification included: the wall time of the whole
  ``run_montecarlo``, the workers' start and their loop builds included), and whether
  the verdicts, statuses and step counts of the common samples agree;
* :func:`robustness_row`: a robustness sweep with the mass and the inertia varied (one
  compile: the loop is retargeted per sample, :meth:`SampleRunner.retarget`), and the
  agreement of the study's numbers on a common set of samples;
* :func:`single_run_row`: one ``se3drake.run.simulate.run`` of a scenario on the compiled
  stepper, on Drake's Simulator, and the bare compiled integrator
  (``CompiledIntegrator.run`` alone, the same loggers, watch and 100 boundaries),
  interleaved, median of the repeats; ``first`` builds its runner (trace and library
  from the caches, as a fresh ``se3drake simulate`` process does);
* :func:`chapter6_row`: Chapter 6's full rotor model (radau3 at 1e-4, the
  sample-and-hold) on the stiff compiled integrator (:mod:`se3drake.run.stiff`, RADAU5
  in C) against Drake's radau3, interleaved, and both against runge_kutta5 at 1e-10.

Rendered by :func:`se3drake.reports.benchmark_report.steppers_markdown`.
"""

from __future__ import annotations

import copy
import statistics
import time
from typing import Any, Dict

import numpy as np

from se3drake.run import compiled_run
from se3drake.run.batch import unsupported
from se3drake.run.simulate import LoopRunner
from se3drake.run.simulate import _watch, run as simulate_run
from se3drake.run.stiff_scenario import run_stiff
from se3drake.scenarios.robustness import RobustnessSpec, with_overrides
from se3drake.scenarios.tracking import load_scenario, target_function
from se3drake.studies.benchmark import scenario_file
from se3drake.studies.montecarlo import run_montecarlo
from se3drake.studies.montecarlo_sampling import draw_initial_conditions
from se3drake.studies.montecarlo_runner import SampleRunner, rss_mb
from se3drake.studies.robustness import RobustnessSetup, run_robustness

#: the issue's targets (runs of 20 s per minute on 2 workers; x real time).
MONTECARLO_TARGET = 50_000
ROBUSTNESS_TARGET = 20_000
SINGLE_RUN_TARGET = 3000
CHAPTER6_TARGET = 500

#: the single-run rows (Chapter 5) and the Chapter 6 row.
SINGLE_RUNS = ("fig5_1_rotation_upright", "fig5_2_rotation_upside_down",
               "fig5_5_quaternion_upright", "fig5_6_quaternion_upside_down",
               "fig5_7_filter_upright", "fig5_10_filter_upside_down",
               "fig5_3_rotation_upright_disturbed")
CHAPTER6 = "fig6_3_coaxial_hil"

#: the varied parameters of the robustness row.
VARY = ("mass_scale=0.8,1.2", "inertia_scale=0.8,1.2")


def _timed(f):
    t0 = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t0


def montecarlo_row(samples=20_000, drake_samples=400, workers=2, duration=20.0,
                   name="fig5_2_rotation_upside_down") -> Dict[str, Any]:
    """Runs per minute of both steppers, and the agreement on the first
    ``drake_samples`` samples (the same initial states)."""
    sc = load_scenario(scenario_file(name))
    ics = draw_initial_conditions(sc, samples, 1)
    fast, wall_c = _timed(lambda: run_montecarlo(
        sc, samples, workers=workers, duration=duration, progress=False,
        initial_conditions=ics, stepper="compiled"))
    slow, wall_d = _timed(lambda: run_montecarlo(
        sc, drake_samples, workers=workers, duration=duration, progress=False,
        initial_conditions=ics[:drake_samples], stepper="drake"))
    common = {r["index"]: r for r in fast["results"][:drake_samples]}
    keys = ("converged", "status", "steps", "final_position_error_m",
            "final_attitude_error_rad", "settling_time_s", "angle_travelled_rad")
    same = all(all(common[r["index"]][k] == r[k] for k in keys) for r in slow["results"])
    return {"scenario": name, "duration_s": duration, "workers": workers,
            "compiled": {"samples": samples, "wall_s": wall_c,
                         "runs_per_minute": 60.0 * samples / wall_c,
                         "converged": fast["converged"], "stepper": fast["stepper"]},
            "drake": {"samples": drake_samples, "wall_s": wall_d,
                      "runs_per_minute": 60.0 * drake_samples / wall_d,
                      "converged": slow["converged"], "stepper": slow["stepper"]},
            "same_records": bool(same), "compared": len(slow["results"]),
            "target": MONTECARLO_TARGET}


def robustness_row(samples=1000, drake_samples=100, workers=2, duration=20.0,
                   name="fig5_2_rotation_upside_down", probe_samples=300) -> Dict[str, Any]:
    """A sweep of ``samples`` with :data:`VARY` on both steppers (the Drake one on
    ``drake_samples``); the study's numbers compared on ``drake_samples`` run by both."""
    sc = load_scenario(scenario_file(name))
    spec = with_overrides(RobustnessSpec(), list(VARY))

    def study(n, stepper):
        return run_robustness(sc, spec, n, 0, workers=workers, duration=duration,
                              progress=False, stepper=stepper)
    probe = retarget_probe(sc, spec, duration, probe_samples)
    fast, wall_c = _timed(lambda: study(samples, "compiled"))
    slow, wall_d = _timed(lambda: study(drake_samples, "drake"))
    check = study(drake_samples, "compiled")
    keys = ("final_error_m", "max_error_m", "settling_time_s", "worst", "by_parameter",
            "envelope", "sample_status", "converged")
    return {"scenario": name, "duration_s": duration, "workers": workers,
            "varied": list(VARY),
            "compiled": {"samples": samples, "wall_s": wall_c,
                         "runs_per_minute": 60.0 * samples / wall_c,
                         "diagrams_built": fast["diagrams_built"],
                         "converged": fast["converged"],
                         "worker_ms_per_sample": _worker_ms(fast)},
            "drake": {"samples": drake_samples, "wall_s": wall_d,
                      "runs_per_minute": 60.0 * drake_samples / wall_d,
                      "diagrams_built": slow["diagrams_built"],
                      "converged": slow["converged"]},
            "same_results": all(check[k] == slow[k] for k in keys),
            "compared": drake_samples, "target": ROBUSTNESS_TARGET, "probe": probe}


def _worker_ms(study) -> float:
    """The wall time a worker spent on a sample of a study, ms (its scenario and
    retarget, its run and its record: the records' ``build_s`` and ``wall_s``)."""
    res = study["results"]
    return 1e3 * sum(r["wall_s"] + r.get("build_s", 0.0) for r in res) / max(len(res), 1)


def retarget_probe(sc, spec, duration, samples=300) -> Dict[str, Any]:
    """In one process, ``samples`` robustness samples through one retargeted runner: the
    wall time of a sample (its scenario, the retarget, the run, the record), of the C
    integration alone, and the resident-set growth a sample leaves (what a sweep pays
    besides the integration)."""
    setup = RobustnessSetup(spec, sc, duration)
    ics = [ic for block in setup.draw(sc, samples, 0, samples) for ic in block]
    runner = SampleRunner(setup.scenario(sc, ics[0]), duration)
    integrate = 0.0
    run_c = runner._run_compiled

    def timed_run(*a, **k):
        nonlocal integrate
        t0 = time.perf_counter()
        out = run_c(*a, **k)
        integrate += time.perf_counter() - t0
        return out
    runner._run_compiled = timed_run
    rss0, t0 = rss_mb(), time.perf_counter()
    for ic in ics:
        if not runner.retarget(setup.scenario(sc, ic)):
            raise RuntimeError("a robustness sample did not retarget the loop")
        runner.simulate(ic)
    wall = time.perf_counter() - t0
    return {"samples": samples, "ms_per_sample": 1e3 * wall / samples,
            "integration_ms_per_sample": 1e3 * integrate / samples,
            "rss_growth_mb": rss_mb() - rss0,
            "rss_mb_per_sample": (rss_mb() - rss0) / samples}


def _bare(stepper, sc, T):
    """(wall s, Outcome) of one CompiledIntegrator.run of a kept stepper's integrator."""
    target = (np.asarray(sc.target_position, dtype=float) if sc.reference is None
              else target_function(sc))
    watch = _watch(sc, T, lambda context: None, target, False, None, None)
    x0 = stepper.initial_state(sc)
    bounds = [T * k / 100 for k in range(1, 101)]
    t0 = time.perf_counter()
    out = stepper.integrator.run(x0, bounds, **watch.settings())
    return time.perf_counter() - t0, out


def _timed_call(kind, sc, T, backend) -> float:
    """Wall time (s) of one run of ``sc`` for ``T`` s: ``bare`` (the kept stepper's
    integrator alone, :func:`_bare`) or a whole ``run(...)`` on ``kind``'s stepper."""
    if kind == "bare":
        st = compiled_run.take(sc, backend)
        try:
            return _bare(st, sc, T)[0]
        finally:
            compiled_run.keep(sc, backend, st)
    t0 = time.perf_counter()
    simulate_run(sc, duration=T, progress=False, stepper=kind)
    return time.perf_counter() - t0


def single_run_row(name, repeats=15, duration=None) -> Dict[str, Any]:
    """Real-time factors of one run: ``drake``, ``compiled`` (``run(...)``, its runner
    kept), ``bare``, ``first`` (a run that builds its runner); medians of ``repeats``
    interleaved rounds; a scenario the compiled stepper does not run gives the reason."""
    sc = load_scenario(scenario_file(name))
    T = float(sc.simulation.duration if duration is None else duration)
    res = simulate_run(sc, duration=T, progress=False)
    if res.stepper != "compiled":
        loop = LoopRunner(sc, "compiled").loop
        return {"scenario": name, "skipped": unsupported(loop, sc.simulation)}
    drake = simulate_run(sc, duration=T, progress=False, stepper="drake")
    same = drake.steps == res.steps and bool(np.array_equal(drake.state, res.state))
    backend = sc.simulation.backend
    walls = {"drake": [], "compiled": [], "bare": []}
    for i in range(repeats):
        for kind in ("drake", "compiled", "bare") if i % 2 else ("drake", "bare", "compiled"):
            walls[kind].append(_timed_call(kind, sc, T, backend))
    compiled_run.forget()
    t0 = time.perf_counter()
    simulate_run(sc, duration=T, progress=False)
    first = time.perf_counter() - t0
    med = {k: float(np.median(v)) for k, v in walls.items()}
    ratio, overhead = _compiled_against_bare(sc, T, backend, repeats)
    return {"scenario": name, "duration_s": T, "steps": res.steps, "same": same,
            **{f"{k}_x_real_time": T / v for k, v in med.items()},
            "first_x_real_time": T / first, "compiled_over_bare": ratio,
            "overhead_ms": overhead, "target": SINGLE_RUN_TARGET}


def _compiled_against_bare(sc, T, backend, repeats):
    """(median ``run(...)`` wall / median bare wall, median difference in ms) over
    ``repeats`` rounds of the two calls alone, adjacent, in alternating order, after a
    warm-up of each (no Drake run between them: a run of another workload before one
    of them would charge it the caches' refill)."""
    walls = {"compiled": [], "bare": []}
    for i in range(repeats + 1):
        for kind in ("compiled", "bare") if i % 2 else ("bare", "compiled"):
            w = _timed_call(kind, sc, T, backend)
            if i:                                   # round 0 warms both up
                walls[kind].append(w)
    c, b = (np.array(walls[k]) for k in ("compiled", "bare"))
    return float(np.median(c) / np.median(b)), 1e3 * float(np.median(c) - np.median(b))


def chapter6_row(repeats=3, duration=None, reference=True) -> Dict[str, Any]:
    """The full rotor model on the stiff compiled integrator against Drake's radau3
    (``RunResult.wall_time_s``, the integration, and the whole call), medians of
    ``repeats`` interleaved runs; both against runge_kutta5 at 1e-10."""
    sc = load_scenario(scenario_file(CHAPTER6))
    T = float(sc.simulation.duration if duration is None else duration)
    if duration is not None:
        sc = copy.deepcopy(sc)
        sc.simulation.duration = T
    paths = {"drake": lambda: simulate_run(sc, progress=False),
             "stiff": lambda: run_stiff(sc)}
    for f in paths.values():
        f()                                        # warm: the caches, first-call costs
    times = {k: ([], []) for k in paths}
    results = {}
    for _ in range(repeats):
        for name, f in paths.items():
            t0 = time.perf_counter()
            res = f()
            times[name][1].append(time.perf_counter() - t0)
            times[name][0].append(res.wall_time_s)
            results[name] = res
    out = {"scenario": CHAPTER6, "duration_s": T, "target": CHAPTER6_TARGET}
    for name, (integ, call) in times.items():
        out[name] = {"steps": results[name].steps,
                     "x_real_time": T / statistics.median(integ),
                     "call_x_real_time": T / statistics.median(call)}
    if reference:
        rs = copy.deepcopy(sc)
        rs.simulation.integrator, rs.simulation.accuracy = "runge_kutta5", 1e-10
        ref = simulate_run(rs, progress=False)
        for name, res in results.items():
            e = np.linalg.norm(res.x - ref.x, axis=1)
            out[name]["max_position_error_m"] = float(e.max())
            out[name]["final_position_error_m"] = float(e[-1])
        out["reference"] = {"integrator": "runge_kutta5", "accuracy": 1e-10,
                            "steps": ref.steps}
    return out


def run(quick=False) -> Dict[str, Any]:
    """The study: ``{"montecarlo", "robustness", "single_runs", "chapter6"}``
    (``quick``: a few short samples and runs)."""
    if quick:
        return {"montecarlo": montecarlo_row(40, 8, 1, 2.0),
                "robustness": robustness_row(16, 4, 1, 2.0, probe_samples=10),
                "single_runs": [single_run_row("fig5_2_rotation_upside_down", 1, 2.0)],
                "chapter6": chapter6_row(1, 1.0, reference=False)}
    return {"montecarlo": montecarlo_row(), "robustness": robustness_row(),
            "single_runs": [single_run_row(n) for n in SINGLE_RUNS],
            "chapter6": chapter6_row()}
