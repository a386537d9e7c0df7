"""Benchmark study of the compiled integrator (:mod:`se3drake.run.batch`) against Drake's
Simulator stepping the same compiled loop (``stepper="drake"``), each row measured in one
run on this machine, the two paths one after the other on the same samples.

* :func:`montecarlo_row`: the Monte Carlo of Figure 5.2's loop (20 s samples, random
  attitudes, sampling and classification included: the wall time of the whole
  ``run_montecarlo``, the workers' start and their loop builds included), and whether
  the verdicts, statuses and step counts of the common samples agree;
* :func:`robustness_row`: a robustness sweep with the mass and the inertia varied (one
  compile: the loop is retargeted per sample, :meth:`SampleRunner.retarget`), and the
  agreement of the study's numbers on a common set of samples.

Rendered by :func:`se3drake.reports.benchmark_report.steppers_markdown`.
"""

from __future__ import annotations

import time
from typing import Any, Dict

from se3drake.scenarios.robustness import RobustnessSpec, with_overrides
from se3drake.scenarios.tracking import load_scenario
from se3drake.studies.benchmark import scenario_file
from se3drake.studies.montecarlo import run_montecarlo
from se3drake.studies.montecarlo_sampling import draw_initial_conditions
from se3drake.studies.robustness import run_robustness

#: the issue's targets (runs of 20 s per minute on 2 workers).
MONTECARLO_TARGET = 50_000
ROBUSTNESS_TARGET = 20_000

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
                   name="fig5_2_rotation_upside_down") -> Dict[str, Any]:
    """A sweep of ``samples`` with :data:`VARY` on both steppers (the Drake one on
    ``drake_samples``); the study's numbers compared on ``drake_samples`` run by both."""
    sc = load_scenario(scenario_file(name))
    spec = with_overrides(RobustnessSpec(), list(VARY))

    def study(n, stepper):
        return run_robustness(sc, spec, n, 0, workers=workers, duration=duration,
                              progress=False, stepper=stepper)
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
                         "converged": fast["converged"]},
            "drake": {"samples": drake_samples, "wall_s": wall_d,
                      "runs_per_minute": 60.0 * drake_samples / wall_d,
                      "diagrams_built": slow["diagrams_built"],
                      "converged": slow["converged"]},
            "same_results": all(check[k] == slow[k] for k in keys),
            "compared": drake_samples, "target": ROBUSTNESS_TARGET}


def run(quick=False) -> Dict[str, Any]:
    """The study: ``{"montecarlo", "robustness"}`` (``quick``: a few short samples)."""
    if quick:
        return {"montecarlo": montecarlo_row(40, 8, 1, 2.0),
                "robustness": robustness_row(16, 4, 1, 2.0)}
    return {"montecarlo": montecarlo_row(), "robustness": robustness_row()}
