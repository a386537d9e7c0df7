"""The speed benchmark's report of record: ``se3drake benchmark``, ``analysis/benchmarks.md``.

:func:`main` runs the measurements of :mod:`se3drake.studies.benchmark` (whole runs, the
accuracy study) and :mod:`se3drake.studies.benchmark_costs` (where one evaluation's time goes),
prints the timing table as it goes and writes the markdown report, with the recorded
'before' numbers (:data:`BEFORE`) and the analysis kept with the code
(:data:`FINDINGS`, :data:`OPTIMISATIONS`).
"""

from __future__ import annotations

import datetime
import os
import platform
import sys
import time
from pathlib import Path
from typing import List

import numpy as np

from se3drake.core.files import report_path
from se3drake.core.outputs import atomic_write_text
from se3drake.reports.benchmark_findings import (
    TARGET_MC_PER_MINUTE,
    TARGETS,
    _before_after,
    _findings,
    _quasi_steady_remark,
)
from se3drake.scenarios.tracking import load_scenario
from se3drake.reports.benchmark_steppers_report import steppers_markdown
from se3drake.studies import benchmark_backends, benchmark_steppers
from se3drake.studies.benchmark import (
    ACCURACIES,
    LAST_RUN,
    POSITION_TOLERANCE,
    REFERENCE,
    REFERENCE_CHECK,
    SCENARIOS,
    TARGET_RATIO,
    TARGET_REALTIME,
    ScenarioResult,
    coaxial_integrator_runs,
    load_thesis_scenario,
    montecarlo_rates,
    run_scenario,
    scenario_file,
)
from se3drake.studies.benchmark_costs import (
    diagram_callback_costs,
    framework_callback_costs,
    numpy_op_costs,
    path_following_timings,
    profile_run,
    pure_callback_costs,
)


def _cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _versions():
    from importlib.metadata import PackageNotFoundError, version
    try:
        drake = version("drake")
    except PackageNotFoundError:
        drake = "unknown"
    return platform.python_version(), drake, np.__version__


def _loadavg():
    try:
        return "%.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        return "n/a"


def _g(x, digits=3):
    return "n/a" if x is None else f"{x:.{digits}g}"


# --------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------
TABLE_HEADER = ("| scenario | accuracy | wall s per sim s | real-time factor | fused wall s per "
                "sim s | ratio diagram/fused | steps | derivative evals | us per eval | max "
                "position deviation from reference m | fused steps / evals | fused us per eval "
                "| cpu s per sim s | final state diff diagram-fused |")


TABLE_RULE = "|" + "---|" * 14


def _table_row(name, r, bold=False):
    d, f = r["diagram"], r["fused"]
    acc = f"**{r['accuracy']:g}**" if bold else f"{r['accuracy']:g}"
    return (f"| {name} | {acc} | {d.wall_per_sim_s:.4f} | {d.realtime_factor:.1f} | "
            f"{f.wall_per_sim_s:.4f} | {d.wall_s / f.wall_s:.2f} | {d.steps} | {d.evals} | "
            f"{d.us_per_eval:.0f} | {_g(r['deviation'], 2)} | {f.steps} / {f.evals} | "
            f"{f.us_per_eval:.0f} | {d.cpu_s / d.duration:.4f} | {r['final_diff']:.2g} |")


def _scenario_section(res: ScenarioResult):
    L = [f"### {res.name}", "", TABLE_HEADER, TABLE_RULE]
    for r in res.rows:
        L.append(_table_row(res.name, r, r["accuracy"] == res.scenario_accuracy))
    L.append("")
    row = res.row(res.scenario_accuracy)
    if row is not None:
        d, f = row["diagram"], row["fused"]
        ratio = d.wall_s / f.wall_s
        L.append(f"At the scenario's accuracy {res.scenario_accuracy:g}: the diagram runs "
                 f"{d.realtime_factor:.0f}x real time ({d.us_per_eval:.0f} us per evaluation), "
                 f"the fused loop {f.realtime_factor:.0f}x ({f.us_per_eval:.0f} us); ratio "
                 f"{ratio:.2f} (target <= {TARGET_RATIO:g}: "
                 f"{'met' if ratio <= TARGET_RATIO else 'NOT met'}); real-time target "
                 f"{TARGET_REALTIME:.0f}x: "
                 f"{'met' if d.realtime_factor >= TARGET_REALTIME else 'NOT met'}.  The two "
                 f"final states differ by {row['final_diff']:.2g} (same steps and evaluations: "
                 f"{'yes' if (d.steps, d.evals) == (f.steps, f.evals) else 'no'}).  Position "
                 f"deviation from the reference {row['deviation']:.2g} m: the "
                 f"{POSITION_TOLERANCE:g} m requirement is "
                 f"{'met' if row['deviation'] <= POSITION_TOLERANCE else 'NOT met'}.")
    if res.loosest_ok is not None:
        r = res.row(res.loosest_ok)
        L.append(f"Loosest accuracy of the sweep from which every tighter setting keeps the "
                 f"position within {POSITION_TOLERANCE:g} m of the reference: "
                 f"**{res.loosest_ok:g}** (deviation {r['deviation']:.2g} m; there the diagram "
                 f"runs {r['diagram'].realtime_factor:.0f}x real time, "
                 f"{r['diagram'].wall_per_sim_s:.4f} wall s per sim s).")
    else:
        L.append(f"No accuracy of the sweep keeps the position within "
                 f"{POSITION_TOLERANCE:g} m of the reference.")
    chk = ("" if res.reference_self_check is None else
           f"; its own error (max position difference from a {REFERENCE_CHECK[0]} run at "
           f"{REFERENCE_CHECK[1]:g}, 2001 common times of the dense outputs): "
           f"{res.reference_self_check:.2g} m")
    L.append(f"Reference ({res.reference[0]} at {res.reference[1]:g}): "
             f"{res.reference_steps} steps{chk}.")
    L.append("")
    return L


def _accuracy_section(results):
    accs = sorted({r["accuracy"] for res in results for r in res.rows}, reverse=True)
    L = ["## Accuracy study", ""]
    L.append(f"Max position deviation (m) of the diagram's run from the reference over the "
             f"whole run, by integrator accuracy (requirement {POSITION_TOLERANCE:g} m):")
    L.append("")
    L.append("| scenario | " + " | ".join(f"{a:g}" for a in accs)
             + f" | loosest meeting {POSITION_TOLERANCE:g} m | scenario's setting meets it |")
    L.append("|---|" + "---|" * (len(accs) + 2))
    for res in results:
        devs = " | ".join(_g(res.row(a)["deviation"], 2) if res.row(a) else "" for a in accs)
        row = res.row(res.scenario_accuracy)
        meets = ("n/a" if row is None else
                 ("yes" if row["deviation"] <= POSITION_TOLERANCE else "no"))
        L.append(f"| {res.name} | {devs} | {_g(res.loosest_ok)} | {meets} |")
    L.append("")
    return L


# --------------------------------------------------------------------------
# Other loops
# --------------------------------------------------------------------------
def montecarlo_throughput(quick=False):
    """Monte Carlo simulations per minute, serial and with 2 workers (markdown lines)."""
    r = montecarlo_rates(quick)
    n, dur = r["samples"], r["duration_s"]
    L = ["## Monte Carlo throughput", "",
         f"`run_montecarlo` (compiled backend) on {n} samples (seed 1, {dur:g} s each, the "
         "same samples in both "
         "columns; the full study is `analysis/montecarlo.md`):", "",
         "| loop | serial sims/min | 2 workers sims/min | speed-up |", "|---|---|---|---|"]
    for name, rate in r["rates"].items():
        L.append(f"| {name} | {rate[1]:.1f} | {rate[2]:.1f} | {rate[2] / rate[1]:.2f} |")
    L += ["", "The 2-worker column includes starting the worker processes (each builds its "
          "diagram once).", ""]
    return L


def path_following_markdown(timings: dict) -> str:
    """The path-following table of :func:`se3drake.studies.benchmark_costs.path_following_timings`."""
    out, reps = timings, timings["repeats"]
    L = [f"Path following (Chapter 3): cost of one evaluation at the initial state of "
         f"Section 3.3 (best of {reps} round-robin repeats, load average {_loadavg()}; "
         "the machine may be shared, so timings are noisy).", "",
         "| path | `control` (us) | `evaluate`: xi, b, D (us) | `control` on AutoDiffXd, "
         "14 derivatives (us) | AutoDiffXd controller `control` port (us) | build PathSpec "
         "(ms) | build PathFollowingLaw (ms) | `ToAutoDiffXd()` (ms) |",
         "|---|---|---|---|---|---|---|---|"]
    for key in ("circle", "ellipse"):
        r = out[key]
        L.append(f"| {r['label']} | {r['control_us']:.0f} | {r['evaluate_us']:.0f} | "
                 f"{r['autodiff_control_us']:.0f} | {r['autodiff_system_us']:.0f} | "
                 f"{r['construct_path_ms']:.1f} | {r['construct_law_ms']:.1f} | "
                 f"{r['to_autodiff_ms']:.1f} |")
    L += ["", "`control` - `evaluate` is the singularity checks, cond(D) and the 4x4 solve; "
          "the Lie derivatives are the Taylor-mode evaluation of the outputs along the "
          "position jet (exact).  The controller computes ubar once per context (a cache "
          "entry shared by its `control` output and its time derivatives).", ""]
    return "\n".join(L)


def path_following_cost(quick=False) -> dict:
    """:func:`~se3drake.studies.benchmark_costs.path_following_timings` and its table:
    ``{"circle": {...}, "ellipse": {...}, "markdown": str}``."""
    t = path_following_timings(quick)
    return {"circle": t["circle"], "ellipse": t["ellipse"],
            "markdown": path_following_markdown(t)}


def coaxial_integrators(quick=False):
    """Markdown: wall time per simulated second of the Chapter 6 loop (stiff rotor speed
    loop, sample-and-hold events every 0.03 s) with runge_kutta3 and radau3."""
    r = coaxial_integrator_runs(quick)
    T, rows = r["duration_s"], r["runs"]
    L = ["## Chapter 6 loop: explicit against implicit integration", "",
         f"`diagrams/thesis/fig6_3_coaxial_hil.yaml` (compiled backend), first {T:g} s, "
         "accuracy 1e-4 (the file's). The rotor speed loop is stiff (pole near -4250 1/s).",
         "",
         "| integrator | wall (s) | steps | wall per simulated s | ratio to runge_kutta3 |",
         "|---|---|---|---|---|"]
    base = rows[0][1]
    for integ, wall, steps, _ in rows:
        L.append(f"| {integ} | {wall:.2f} | {steps} | {wall / T:.2f} | {wall / base:.2f} |")
    dx = float(np.linalg.norm(rows[0][3] - rows[1][3]))
    L += ["", f"Position difference between the two at t = {T:g} s: {dx:.2e} m.", ""]
    return L


def backends_markdown(study) -> List[str]:
    """The backends section (:func:`se3drake.studies.benchmark_backends.run`)."""
    L = ["## Backends: compiled against diagram against fused numpy", "",
         "Each row runs one shipped scenario from its initial condition with the "
         "scenario's integrator and accuracy, no loggers, best of the repeats, the three "
         "backends alternately in the same process (`se3drake/studies/benchmark_backends.py`). "
         "*same steps*: the compiled loop took exactly the diagram's integrator steps; "
         "*max diff*: the largest difference of the final plant states.", "",
         "| scenario | row | sim s | diagram x real time | compiled x real time | fused x "
         "real time | compiled / diagram | compiled / fused | us per eval (compiled) | "
         "steps | same steps | max diff | target |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in study["rows"]:
        d, c, f = r["runs"]["diagram"], r["runs"]["compiled"], r["runs"].get("fused")
        target = TARGETS.get(r["label"])
        met = ("" if target is None else
               f"{target:g}x: {'met' if c.realtime_factor >= target else 'not met'}")
        fused = "" if f is None else f"{f.realtime_factor:.1f}"
        over = r["speedup_over_fused"]
        over = "" if over is None else f"{over:.1f}"
        L.append(f"| {r['scenario']} | {r['label']} | {r['duration_s']:g} | "
                 f"{d.realtime_factor:.1f} | **{c.realtime_factor:.0f}** | "
                 f"{fused} | {r['speedup']:.1f} | {over} | "
                 f"{c.us_per_eval:.1f} | {c.steps} | {'yes' if r['same_steps'] else 'no'} | "
                 f"{r['max_state_difference']:.1e} | {met} |")
    L.append("")
    for r in study["rows"]:
        c = r["runs"]["compiled"]
        target = TARGETS.get(r["label"])
        if target is None or c.realtime_factor >= target:
            continue
        per_step = 1e6 * c.wall_s / max(c.steps, 1)
        L.append(f"* {r['scenario']} ({r['label']}) misses {target:g}x: {c.steps} steps "
                 f"and {c.evals} derivative evaluations for {r['duration_s']:g} s "
                 f"({c.evals / max(c.steps, 1):.1f} evaluations and {per_step:.0f} us a step). "
                 + ("Its integrator is implicit (radau3, chosen for the stiff rotor-speed "
                    "pole near -4250 1/s): every step solves Newton iterations and rebuilds "
                    "the Jacobian from extra evaluations.  " + _quasi_steady_remark(study)
                    if "radau" in load_scenario(scenario_file(r["scenario"]))
                    .simulation.integrator else
                    "The evaluations are cheap; the per-step work of Drake's integrator and "
                    "events dominates."))
    lim = study["limits"]
    L += ["", "### What limits the compiled rows", "",
          f"On Figure 5.2's loop ({lim['operations']} operations after sharing; "
          f"backend {lim['kind']}): the generated function itself costs "
          f"{lim['generated_function_us']:.2f} us a call through cffi; "
          f"`CalcTimeDerivatives` of the compiled block called from Python costs "
          f"{lim['compiled_block_derivatives_us']:.1f} us (Drake's dispatch into a Python "
          "LeafSystem, the state copy and the write-back: the floor of this design), "
          f"the whole compiled diagram's {lim['compiled_diagram_derivatives_us']:.1f} us, "
          f"against {lim['diagram_diagram_derivatives_us']:.0f} us for the diagram of "
          "Python blocks.  What remains of a compiled run's wall time is Drake's own per-step "
          "work (error control, the per-step attitude projection, which is a Python "
          "callback too, and the event machinery), not the model.", ""]
    L += ["### Tracing and compiling", "",
          "An empty cache folder; *first build* traces the blocks, generates C and compiles "
          "it; *cached build* is the second `compiled_loop` of the same scenario (trace and "
          "library loaded from the cache).", "",
          "| scenario | operations | trace s | compile + load s | first build s | cached "
          "build s |", "|---|---|---|---|---|---|"]
    for t in study["tracing"]:
        L.append(f"| {t['scenario']} | {t['operations']} | {t['trace_s']:.2f} | "
                 f"{t['compile_and_load_s']:.2f} | {t['first_build_s']:.2f} | "
                 f"{t['cached_build_s']:.3f} |")
    L += ["", "### Monte Carlo throughput (Figure 5.2's loop, random attitudes)", "",
          f"Target: {TARGET_MC_PER_MINUTE:g} runs of 20 s per minute on 2 cores (wall time "
          "of the whole `run_montecarlo`, building the loop in each worker included).", "",
          "| backend | workers | samples | s per sample | runs per minute | converged | "
          "median sample wall s |", "|---|---|---|---|---|---|---|"]
    for m in study["montecarlo"]:
        L.append(f"| {m['backend']} | {m['workers']} | {m['samples']} | {m['duration_s']:g} | "
                 f"**{m['runs_per_minute']:.0f}** | {m['converged']} | "
                 f"{m['median_sample_wall_s']:.3f} |")
    best = max((m for m in study["montecarlo"] if m["backend"] == "compiled"),
               key=lambda m: m["runs_per_minute"], default=None)
    if best is not None:
        verdict = "met" if best["runs_per_minute"] >= TARGET_MC_PER_MINUTE else "not met"
        steps = best["median_steps"]
        L += ["", f"Target {TARGET_MC_PER_MINUTE:g} runs per minute: {verdict} "
              f"({best['runs_per_minute']:.0f} with {best['workers']} workers).  A sample is "
              f"one Simulator run of {steps:.0f} integrator steps (median): its median wall "
              f"time ({best['median_sample_wall_s'] * 1e3:.0f} ms, "
              f"{1e6 * best['median_sample_wall_s'] / max(steps, 1):.0f} us a step) is the "
              "derivative calls (each the Python dispatch measured above) plus Drake's "
              "per-step work (error control, the per-step attitude projection callback, "
              "the state logger); the workers add their start-up and the loading of the "
              "compiled loop.  A batched integrator (many samples per call, in compiled "
              "code) would remove the per-step Python and is not built."]
    L.append("")
    return L


def main(out=None, quick=False, force=False) -> int:
    """Run the benchmark, print the tables and write the report to ``out`` (relative: to
    the current folder; None: ``analysis/benchmarks.md`` of the checkout).

    ``quick``: 2 s runs, one repeat, only the scenario's accuracy, a looser reference
    (runge_kutta5 at 1e-8) without its self-check, short micro-benchmarks, one Monte
    Carlo worker, a 0.5 s profile.
    """
    t_start = time.perf_counter()
    duration = 2.0 if quick else 20.0
    repeats = 1 if quick else 3
    accuracies = None if quick else ACCURACIES
    reference = ("runge_kutta5", 1e-8) if quick else REFERENCE
    reference_check = None if quick else REFERENCE_CHECK
    started = datetime.datetime.now().astimezone()
    load0 = _loadavg()
    py, drake, npv = _versions()
    L = ["# Speed benchmark of record", ""]
    L.append(f"Regenerated by `se3drake benchmark{' --quick' if quick else ''}` "
             "(`se3drake/studies/benchmark.py`; `--out` names another file).")
    L.append("")
    L.append(f"* date: {started.isoformat(timespec='seconds')}")
    L.append(f"* machine: nproc {os.cpu_count()}, CPU {_cpu_model()}; Python {py}, "
             f"drake {drake}, numpy {npv}")
    how = ("1 run" if quick else "at least 3 runs (5 at the scenario's accuracy; up to 15 "
                                 "until each system has run 2 s)")
    L.append(f"* load average at start: {load0} (the machine may be shared: every timing is "
             f"the best of {how}, diagram and fused alternately; *cpu s per sim s* is the "
             "process CPU time)")
    L.append(f"* runs: {duration:g} s of simulated time from each scenario's initial condition; "
             "integrator and max_step as in the scenario file (runge_kutta3, 0.1 s); no "
             "loggers in the timed runs")
    L.append("")
    L.append("Columns: *wall s per sim s*, *real-time factor*, *steps*, *derivative evals*, "
             "*us per eval* (= wall / evals) are the diagram's (`se3drake.run.simulate.build`, "
             "Figure 4.1 as Drake LeafSystems).  *fused* is the same closed loop as one numpy "
             "function `f(t, s)` in one LeafSystem (`FusedLoop`, `FusedSystem`: the same pure "
             "functions, the same per-step attitude projection, the same integrator and "
             "accuracy); *ratio* = diagram wall / fused wall.  *max position deviation* = max "
             "over the diagram run's integrator steps of |x(t_k) - x_ref(t_k)|, x_ref the dense "
             f"output of a {reference[0]} run at accuracy {reference[1]:g}.  *final state diff* "
             "= max_i |s_diagram(T)_i - s_fused(T)_i| over the native state.")
    L.append("")
    print("backends: compiled, diagram, fused ...", file=sys.stderr)
    L.extend(backends_markdown(benchmark_backends.run(quick)))
    print("steppers: compiled integrator, Drake's Simulator ...", file=sys.stderr)
    L.extend(steppers_markdown(benchmark_steppers.run(quick)))
    print(TABLE_HEADER)
    print(TABLE_RULE)
    results = []
    for name in SCENARIOS:
        accs = accuracies or (load_thesis_scenario(name).simulation.accuracy,)
        results.append(run_scenario(name, duration, accs, repeats, reference, reference_check,
                                    log=lambda name, row, own: print(
                                        _table_row(name, row, own)),
                                    main_repeats=None if quick else 5,
                                    min_total_s=0.0 if quick else 2.0))
    LAST_RUN[:] = results

    L.append("## Results per scenario")
    L.append("")
    for res in results:
        L.extend(_scenario_section(res))

    L.extend(_accuracy_section(results))

    print("micro-benchmarks, callback costs, profile ...", file=sys.stderr)
    pure = pure_callback_costs(quick)
    L.append("## Pure callbacks (micro-benchmark)")
    L.append("")
    L.append("us per call (best of repeats, `timeit`), at the state at t = 0.5 s of the "
             "Fig 5.2 (rotation) and Fig 5.6 (quaternion) runs:")
    L.append("")
    L.append("| function | us per call |")
    L.append("|---|---|")
    for k, v in pure.items():
        L.append(f"| {k} | {v:.1f} |")
    L.append("")

    L.append("Building blocks, us per call:")
    L.append("")
    L.append("| operation | us per call |")
    L.append("|---|---|")
    for k, v in numpy_op_costs(quick).items():
        L.append(f"| `{k}` | {v:.2f} |")
    for k, v in framework_callback_costs(quick).items():
        L.append(f"| {k} | {v:.2f} |")
    L.append("")

    costs = {}
    for name in ("fig5_2_rotation_upside_down", "fig5_6_quaternion_upside_down"):
        costs[name] = diagram_callback_costs(load_thesis_scenario(name), quick)
    L.append("## Cost of each callback inside the diagram")
    L.append("")
    L.append("Cumulative port evaluations after invalidating the caches, in pipeline order "
             "(`diagram_callback_costs`), at the state at t = 0.5 s; each row is the "
             "increment, so it includes the C++ -> Python dispatch, the port reads and writes "
             "and the wrapper's checks (the first row also three `Eval` calls from Python, "
             "about 1 us each).  us:")
    L.append("")
    L.append("| stage | " + " | ".join(costs) + " |")
    L.append("|---|" + "---|" * len(costs))
    names = [k for k, _ in next(iter(costs.values()))]
    for i, k in enumerate(names):
        L.append(f"| {k} | " + " | ".join(f"{c[i][1]:.1f}" for c in costs.values()) + " |")
    L.append("")

    prof_sc = load_thesis_scenario("fig5_2_rotation_upside_down")
    prof_T = 0.5 if quick else duration
    tot, evals, top = profile_run(prof_sc, prof_T)
    L.append(f"## Profile (cProfile over a {prof_T:g} s diagram run of Fig 5.2)")
    L.append("")
    L.append(f"{evals} derivative evaluations in {tot:.2f} s under the profiler "
             f"({1e6 * tot / max(evals, 1):.0f} us per evaluation, inflated by the profiler). "
             "Top functions by tottime:")
    L.append("")
    L.append("| tottime s | cumtime s | calls | calls per eval | function |")
    L.append("|---|---|---|---|---|")
    for tt, ct, nc, fn in top:
        L.append(f"| {tt:.3f} | {ct:.3f} | {nc} | {nc / max(evals, 1):.1f} | `{fn}` |")
    L.append("")

    L.extend(montecarlo_throughput(quick))
    L.extend(["## Path following (Chapter 3): cost of the exact Lie derivatives", "",
              path_following_cost(quick)["markdown"], ""])
    L.extend(coaxial_integrators(quick))
    L.extend(_before_after(results, duration))
    L.extend(_findings(results, pure, costs))
    L.append(f"Benchmark wall time {time.perf_counter() - t_start:.0f} s; load average at "
             f"end: {_loadavg()}.")
    text = "\n".join(L) + "\n"
    out = report_path(out, "analysis/benchmarks.md")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, text)
    print(f"se3drake benchmark: wrote {out}", file=sys.stderr)
    return 0
