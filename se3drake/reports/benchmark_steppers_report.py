"""The benchmark of record's section on the compiled integrator: rendered from
:func:`se3drake.studies.benchmark_steppers.run` (a study returns data, this renders it)."""

from __future__ import annotations

from typing import Any, Dict, List


def _met(value, target):
    return f"{target:,}: {'met' if value >= target else 'not met'}"


def steppers_markdown(study: Dict[str, Any]) -> List[str]:
    L = ["## The compiled integrator against Drake's Simulator", "",
         "The same compiled loop stepped two ways, one after the other in the same run: "
         "*compiled*, Drake's runge_kutta3 and the Simulator's step loop in C "
         "(`se3drake/run/batch.py`, `--stepper compiled`, the default), and *drake*, "
         "Drake's Simulator calling the compiled block from Python (`--stepper drake`).  "
         "The compiled integrator takes Drake's steps to Drake's states bit for bit "
         "(`tests/test_batch.py`), so the rows compare the same runs.", ""]
    mc = study.get("montecarlo")
    if mc:
        c, d = mc["compiled"], mc["drake"]
        L += [f"### Monte Carlo ({mc['scenario']}, {mc['duration_s']:g} s samples, "
              f"{mc['workers']} workers)", "",
              "Wall time of the whole `run_montecarlo` (the workers' start and loop builds, "
              "sampling and classification included).", "",
              "| stepper | samples | wall s | runs per minute | converged | target |",
              "|---|---|---|---|---|---|",
              f"| compiled | {c['samples']} | {c['wall_s']:.2f} | **{c['runs_per_minute']:,.0f}** "
              f"| {c['converged']} | {_met(c['runs_per_minute'], mc['target'])} |",
              f"| drake | {d['samples']} | {d['wall_s']:.2f} | {d['runs_per_minute']:,.0f} "
              f"| {d['converged']} | |", "",
              f"Ratio {c['runs_per_minute'] / d['runs_per_minute']:.1f}x.  On the "
              f"{mc['compared']} samples both ran: the verdicts, statuses, step counts and "
              f"final errors {'are equal' if mc['same_records'] else 'DIFFER'}.", ""]
    rb = study.get("robustness")
    if rb:
        c, d = rb["compiled"], rb["drake"]
        L += [f"### Robustness sweep ({rb['scenario']}, {', '.join(rb['varied'])}, "
              f"{rb['duration_s']:g} s samples, {rb['workers']} workers)", "",
              "The compiled stepper builds the loop once per worker and moves its run-time "
              "parameters per sample (`SampleRunner.retarget`); Drake's builds a loop per "
              "sample (its trace and library from the cache).", "",
              "| stepper | samples | wall s | runs per minute | loops built | converged | "
              "target |", "|---|---|---|---|---|---|---|",
              f"| compiled | {c['samples']} | {c['wall_s']:.2f} | **{c['runs_per_minute']:,.0f}** "
              f"| {c['diagrams_built']} | {c['converged']} | "
              f"{_met(c['runs_per_minute'], rb['target'])} |",
              f"| drake | {d['samples']} | {d['wall_s']:.2f} | {d['runs_per_minute']:,.0f} "
              f"| {d['diagrams_built']} | {d['converged']} | |", "",
              f"Ratio {c['runs_per_minute'] / d['runs_per_minute']:.1f}x.  The study's numbers "
              f"on {rb['compared']} samples run by both "
              f"{'are equal' if rb['same_results'] else 'DIFFER'}.", ""]
        if c["runs_per_minute"] < rb["target"]:
            L += ["What stops the target: per sample, the compiled integration itself is "
                  "about a millisecond; the rest is Python the sample's scenario costs "
                  "before it runs: the perturbed scenario (a deep copy), its validation, and "
                  "the blocks built for it so that every parameter value (J^-1 included) is "
                  "the one a loop built for the sample computes.", ""]
    for extra in study.get("extra_sections", []):
        L += extra
    return L
