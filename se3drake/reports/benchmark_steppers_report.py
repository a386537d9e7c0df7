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
              "The compiled stepper builds the loop once (before the pool: the workers "
              "inherit it) and moves its run-time parameters per sample, computed from the "
              "sample's scenario without building a block (`SampleRunner.retarget`); "
              "Drake's builds a loop per sample (its trace and library from the cache).", "",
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
        pr = rb.get("probe")
        if c["runs_per_minute"] < rb["target"] and pr:
            L += [f"What stops the target, measured here in one process over {pr['samples']} "
                  f"samples through one retargeted runner: a sample costs "
                  f"{pr['ms_per_sample']:.2f} ms, of which the C integration "
                  f"{pr['integration_ms_per_sample']:.2f} ms (the C run and its outcome); the "
                  "rest is the Python around it: the perturbed scenario (a copy), its "
                  "validation, its parameter values (computed from the scenario as the "
                  "blocks' constructors compute them, no block built), the initial state and "
                  f"the record.  A sample leaves {pr['rss_mb_per_sample']:.3f} MB "
                  f"({pr['rss_growth_mb']:.1f} MB over the {pr['samples']}), so the workers "
                  f"are not replaced ({c['diagrams_built']} loop built in the sweep above, "
                  "before the pool: the workers inherit it)."]
            if "worker_ms_per_sample" in c:
                busy = c["worker_ms_per_sample"] * c["samples"] / 1e3 / rb["workers"]
                L[-1] += (f"  In the sweep above a worker spent {c['worker_ms_per_sample']:.2f} "
                          f"ms a sample (its scenario, run and record), {busy:.2f} s of the "
                          f"{c['wall_s']:.2f} s wall on each of the {rb['workers']} workers "
                          "(the rest: the pool, the drawing and the summary); the ratio of "
                          "that time to the one-process sample above is what the cores' "
                          "other load added.")
            L.append("")
    runs = study.get("single_runs")
    if runs:
        L += ["### One run (`se3drake.run.simulate.run`)", "",
              "x real time, medians of interleaved rounds: *drake* and *compiled* are whole "
              "`run(...)` calls (the compiled stepper's runner kept between calls: the "
              "initial state, the C run, the RunResult), *bare* the compiled integrator "
              "alone (the same loggers, watch and 100 boundaries), *first* a call that "
              "builds its runner (trace and library from the caches, as a fresh `se3drake "
              "simulate` process); *same*: both steppers' steps and states equal.", "",
              "| scenario | sim s | steps | drake | compiled | bare | first | compiled / "
              "bare | same | target |", "|---|---|---|---|---|---|---|---|---|---|"]
        for r in runs:
            if "skipped" in r:
                L.append(f"| {r['scenario']} | | | | not taken: {r['skipped']} | | | | | |")
                continue
            L.append(f"| {r['scenario']} | {r['duration_s']:g} | {r['steps']} | "
                     f"{r['drake_x_real_time']:,.0f} | **{r['compiled_x_real_time']:,.0f}** | "
                     f"{r['bare_x_real_time']:,.0f} | {r['first_x_real_time']:,.0f} | "
                     f"{r['compiled_over_bare']:.2f} | {'yes' if r['same'] else 'NO'} | "
                     f"{_met(r['compiled_x_real_time'], r['target'])} |")
        done = [r for r in runs if "skipped" not in r]
        worst = max((r["compiled_over_bare"] for r in done), default=float("nan"))
        over = [r.get("overhead_ms", 1e3 * r["duration_s"] * (
            1 / r["compiled_x_real_time"] - 1 / r["bare_x_real_time"])) for r in done]
        bare = [1e3 * r["duration_s"] / r["bare_x_real_time"] for r in done]
        met = [r["scenario"] for r in done if r["compiled_over_bare"] <= 1.2]
        L += ["", "*compiled / bare*: medians of rounds of the two calls alone, adjacent, "
              f"in alternating order; at most {worst:.2f} (target: within 20 %: "
              f"{'met' if len(met) == len(done) else f'met on {len(met)} of {len(done)}'})."
              f"  What it is: a call's Python around the C run, {min(over, default=0):.3f} "
              f"to {max(over, default=0):.3f} ms a call (the difference of the medians; the "
              "initial state set by the loop's own helpers, the kept stepper found by "
              "comparing the scenario, the watch's numbers, the RunResult; its attitudes R "
              "are computed from the logged states on first read, so a run that does not "
              "read them does not pay for them), against the bare C runs' "
              f"{min(bare, default=0):.2f} to {max(bare, default=0):.2f} ms.  *first* pays "
              "for building the diagrams and loading the library.", ""]
    ch6 = study.get("chapter6")
    if ch6:
        d, s6 = ch6["drake"], ch6["stiff"]
        L += [f"### Chapter 6, full rotor model ({ch6['scenario']}, {ch6['duration_s']:g} s)",
              "", "The stiff compiled integrator (`se3drake/run/stiff.py`: RADAU5, the "
              "3-stage Radau IIA of Hairer and Wanner, in C with a finite-difference "
              "Jacobian kept while Newton converges, the sample-and-hold delay lines as "
              "discrete state at Drake's event times; `se3drake simulate --stepper stiff`) "
              "against Drake's radau3 stepping the compiled loop (what `se3drake simulate` "
              "runs).  x real time of the integration (`wall_time_s`) and of the whole "
              "call.", "",
              "| integrator | steps | x real time | whole call | max position error | "
              "final position error | target |", "|---|---|---|---|---|---|---|"]
        for label, r in (("Drake radau3", d), ("stiff compiled (RADAU5)", s6)):
            err = (f"{r['max_position_error_m']:.2g} m" if "max_position_error_m" in r
                   else "")
            fin = (f"{r['final_position_error_m']:.2g} m" if "final_position_error_m" in r
                   else "")
            L.append(f"| {label} | {r['steps']} | **{r['x_real_time']:,.0f}** | "
                     f"{r['call_x_real_time']:,.0f} | {err} | {fin} | "
                     + (_met(r["x_real_time"], ch6["target"]) if r is s6 else "") + " |")
        if "reference" in ch6:
            ref = ch6["reference"]
            L.append("")
            L.append(f"Errors against {ref['integrator']} at accuracy {ref['accuracy']:g} "
                     f"({ref['steps']} steps), the largest over the logged trajectory.")
        L.append("")
    return L
