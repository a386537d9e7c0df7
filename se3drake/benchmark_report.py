"""The speed benchmark's report of record: ``se3drake benchmark``, ``analysis/benchmarks.md``.

:func:`main` runs the measurements of :mod:`se3drake.benchmark` (whole runs, the
accuracy study) and :mod:`se3drake.benchmark_costs` (where one evaluation's time goes),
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
from typing import Dict, List

import numpy as np

from .scenario import load_scenario
from .benchmark import (scenario_file,
                        ACCURACIES, LAST_RUN, POSITION_TOLERANCE, REFERENCE, REFERENCE_CHECK,
                        SCENARIOS, TARGET_RATIO, TARGET_REALTIME, ScenarioResult,
                        coaxial_integrator_runs, load_thesis_scenario, montecarlo_rates,
                        run_scenario)
from .benchmark_costs import (diagram_callback_costs, framework_callback_costs,
                              numpy_op_costs, path_following_timings, profile_run,
                              pure_callback_costs)


def _cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _versions():
    from importlib.metadata import version, PackageNotFoundError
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
    """The path-following table of :func:`se3drake.benchmark_costs.path_following_timings`."""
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
    """:func:`~se3drake.benchmark_costs.path_following_timings` and its table:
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


# --------------------------------------------------------------------------
# Before / after, and the analysis kept with the code
# --------------------------------------------------------------------------
#: 'Before' numbers: the diagram and the fused loop of commit 5e39365 (the code before
#: the optimisations listed in OPTIMISATIONS), measured with
#: :func:`~se3drake.benchmark.timed_pair` (20 s, scenario accuracy, best of 3 sessions x 3
#: alternating runs) on a copy of that commit (2026-12-12 21:32 UTC, the machine of the
#: committed analysis/benchmarks.md).
BEFORE: Dict[str, Dict[str, float]] = {
    "fig5_1_rotation_upright": dict(
        diagram_wall_s=0.9365, diagram_evals=2256, diagram_us_per_eval=415.1,
        fused_wall_s=0.8355, fused_us_per_eval=370.3),
    "fig5_2_rotation_upside_down": dict(
        diagram_wall_s=1.1501, diagram_evals=2754, diagram_us_per_eval=417.6,
        fused_wall_s=1.0032, fused_us_per_eval=364.3),
    "fig5_5_quaternion_upright": dict(
        diagram_wall_s=0.4109, diagram_evals=942, diagram_us_per_eval=436.2,
        fused_wall_s=0.3704, fused_us_per_eval=393.2),
    "fig5_6_quaternion_upside_down": dict(
        diagram_wall_s=0.524, diagram_evals=1206, diagram_us_per_eval=434.5,
        fused_wall_s=0.4736, fused_us_per_eval=392.7),
}
BEFORE_NOTE = ("'Before' is commit 5e39365 (before the changes below), measured with "
               "`timed_pair` on a copy of that commit (20 s, scenario accuracy, best of 3 x 3 "
               "alternating runs) on this machine, 2026-12-12 21:32 UTC; 'after' is "
               "this run.  Since 5e39365 the plant also changed (its attitude output ports "
               "apply `attitude_on_manifold`, one Newton step of the projection, and the "
               "number of evaluations changed slightly): 'after' includes that extra work.")


def _before_after(results, duration):
    L = ["## Before / after the optimisations", ""]
    if not BEFORE:
        L += ["(no 'before' numbers recorded)", ""]
        return L
    L.append(BEFORE_NOTE)
    L.append("")
    L.append("Changes measured:")
    L.append("")
    L.extend(f"* {o}" for o in OPTIMISATIONS)
    L.append("")
    if duration != 20.0:
        L += [f"(This run is {duration:g} s: the before/after table needs the 20 s runs.)", ""]
        return L
    L.append("| scenario | diagram us/eval before | after | fused us/eval before | after | "
             "evals before | after | diagram wall s per sim s before | after | real-time "
             "factor before | after | speed-up | ratio diagram/fused before | after |")
    L.append("|---|" + "---|" * 13)
    for res in results:
        b = BEFORE.get(res.name)
        row = res.row(res.scenario_accuracy)
        if row is None or not b:
            continue
        d, f = row["diagram"], row["fused"]
        bw = b["diagram_wall_s"] / 20.0
        L.append(f"| {res.name} | {b['diagram_us_per_eval']:.0f} | {d.us_per_eval:.0f} | "
                 f"{b['fused_us_per_eval']:.0f} | {f.us_per_eval:.0f} | "
                 f"{b['diagram_evals']} | {d.evals} | {bw:.4f} | "
                 f"{d.wall_per_sim_s:.4f} | {1 / bw:.0f} | {d.realtime_factor:.0f} | "
                 f"{bw / d.wall_per_sim_s:.1f}x | "
                 f"{b['diagram_wall_s'] / b['fused_wall_s']:.2f} | {d.wall_s / f.wall_s:.2f} |")
    L.append("")
    return L


def _findings(results, pure, costs):
    """What limits the speed: numbers from this run, then the analysis (FINDINGS)."""
    L = ["## What limits the speed of the diagram backend", "",
         "(Every Python block a LeafSystem; for the compiled backend see *What limits the "
         "compiled rows* above.)", ""]
    for res in results:
        row = res.row(res.scenario_accuracy)
        if row is None:
            continue
        d, f = row["diagram"], row["fused"]
        L.append(f"* {res.name}: the fused loop alone costs {f.us_per_eval:.0f} of the "
                 f"diagram's {d.us_per_eval:.0f} us per evaluation "
                 f"({100 * f.us_per_eval / d.us_per_eval:.0f}%); 100x real time at this "
                 f"accuracy needs <= {1e6 * d.duration / (TARGET_REALTIME * d.evals):.0f} us "
                 "per evaluation.")
    L.append("")
    L.extend(FINDINGS)
    L.append("")
    return L


#: The analysis written from the profiles and the tables (kept with the code).
FINDINGS: List[str] = [
    "What one derivative evaluation costs, from the tables above:",
    "",
    "1. **numpy's per-call overhead on 3-vectors dominates.**  A ufunc, `@` or `np.array` on "
    "a 3-vector costs 0.3-1 us whatever its size (the building-blocks table), so the "
    "130-150 us of the fused loop are a few hundred such calls: the thrust jet (5.1) with "
    "its two time derivatives, the jets of b3, b1, b2 (or of Q) and the feed-forward of "
    "(4.6).  That is 75-80% of the diagram's cost (*fused us per eval*).  No work is "
    "repeated any more; going faster means writing the laws component by component in "
    "Python floats (about 40 ns an operation, but float-only, which the AutoDiffXd / "
    "Expression conversions used by `Linearize` rule out, and much harder to read against "
    "the thesis) or in C++.",
    "2. **The framework's cost per Python callback** is about 2 us for the C++ -> Python "
    "dispatch plus about 1 us per port read or write (the building-blocks table).  The "
    "diagram runs five Python callbacks per evaluation (the plant's `rotational_state`, "
    "`tx_jet`, `attitude_reference`, `control`, the plant's derivatives; six in the "
    "quaternion loop, whose tracker reads the plant's `quaternion_state` too) plus the "
    "extractor's singularity check (about 6 us): about 35-45 us in all, the ratio "
    "diagram/fused of about 1.2-1.35, within the 1.5 target.",
    "3. **The number of evaluations.**  At accuracy 1e-4 the upside-down rotation-matrix "
    "case takes about 2600 evaluations for 20 s (the flip under K_R = 200 is fast), so 100x "
    "real time would need about 75 us per evaluation, below what the fused numpy loop "
    "itself costs; the quaternion cases need about 1000-1200 evaluations and reach roughly "
    "100x.  The accuracy study gives the loosest accuracy that still keeps the position "
    "within 1e-4 m of the reference.",
    "",
    "Checked while writing this module and not kept: `BasicVector.value()` is no cheaper "
    "than `CopyToVector()` (0.87 vs 0.81 us, and a read-only view); `port.HasValue` costs 0.3 us (negligible); a "
    "Demultiplexer for the attitude signals would bypass the plant's `rotational_state` / "
    "`quaternion_state` ports, which apply one Newton step of the projection "
    "(`attitude_on_manifold`) and so differ from the raw state by the one-step error: only "
    "`translational_state` (a plain slice of the state) comes from the Demultiplexer.  "
    "The per-step attitude projection (`project_to_so3`, an SVD, about 16 us per step) is "
    "under 5% of a run.",
]


#: The optimisations measured by this benchmark (the before/after table).
OPTIMISATIONS: List[str] = [
    "`geometry.cross`: the cross product of two 3-vectors written out (the same products "
    "and differences as `np.cross`, hence the same floats); `np.cross` costs about 16 us a "
    "call through its general-shape code, and one evaluation made 13 of them (jets.cross, "
    "the tracker (4.6), the stabilizer, the quaternion product, Euler's equation): more "
    "than half of the time before.",
    "`ModifiedTrace.torque`: sum_i a_i (R^T e_i) x e_i written as S^-1(A R - R^T A) "
    "(and the printed form as S^-1(R A - A R^T)), the same floats.",
    "`RotationExtraction.reference`: R_d and its derivatives built with `np.array(...).T` "
    "instead of `np.column_stack` (2.5 us a call).",
    "`QuaternionExtraction.reference`: the jet of Q = P * Y with the constant yaw "
    "quaternion Y is P's jet times Y (four quaternion products by zero dropped).",
    "`quat_multiply`, `quat_conjugate`, `quat_to_rotation`, `vehicle_derivatives`: no "
    "`np.concatenate` of a scalar and a vector, no `np.eye(3)` per call.",
    "`NestedSaturation.thrust_jet`: tanh(b0/M1) computed once.",
    "`RotationExtraction.singularity`, `QuaternionExtraction.singularity` (the extractor's "
    "run-time check): `np.sqrt(T @ T)` instead of `np.linalg.norm`.",
    "`build_position_loop`: `translational_state` from a C++ Demultiplexer on the plant's "
    "`state` port (one Python callback fewer per evaluation; the plant keeps its port).",
]


# --------------------------------------------------------------------------
# analysis/benchmarks.md
# --------------------------------------------------------------------------
#: Targets of issue 10 (reported against, not tests).
TARGETS = {"Chapter 5": 300.0, "Chapter 6, full rotor model": 50.0,
           "Chapter 6, quasi-steady rotors": 50.0, "Chapter 6 with sensors and filter": 5.0}
TARGET_MC_PER_MINUTE = 2000.0


def _quasi_steady_remark(study):
    q = next((r for r in study["rows"] if r["label"] == "Chapter 6, quasi-steady rotors"), None)
    if q is None:
        return "The quasi-steady rotor model removes the stiffness (not measured in this run)."
    f = q["runs"]["compiled"].realtime_factor
    return (f"The quasi-steady rotor model removes the stiffness: {f:.0f}x real time with "
            f"an explicit integrator ({'meets' if f >= TARGETS[q['label']] else 'misses'} "
            "the target).")


def backends_markdown(study) -> List[str]:
    """The backends section (:func:`se3drake.benchmark_backends.run`)."""
    L = ["## Backends: compiled against diagram against fused numpy", "",
         "Each row runs one shipped scenario from its initial condition with the "
         "scenario's integrator and accuracy, no loggers, best of the repeats, the three "
         "backends alternately in the same process (`se3drake/benchmark_backends.py`). "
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
    (runge_kutta5 at 1e-10) without its self-check, short micro-benchmarks.
    """
    t_start = time.perf_counter()
    duration = 2.0 if quick else 20.0
    repeats = 1 if quick else 3
    accuracies = None if quick else ACCURACIES
    reference = ("runge_kutta5", 1e-10) if quick else REFERENCE
    reference_check = None if quick else REFERENCE_CHECK
    started = datetime.datetime.now().astimezone()
    load0 = _loadavg()
    py, drake, npv = _versions()
    L = ["# Speed benchmark of record", ""]
    L.append(f"Regenerated by `se3drake benchmark{' --quick' if quick else ''}` "
             "(`se3drake/benchmark.py`; `--out` names another file).")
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
             "*us per eval* (= wall / evals) are the diagram's (`se3drake.simulate.build`, "
             "Figure 4.1 as Drake LeafSystems).  *fused* is the same closed loop as one numpy "
             "function `f(t, s)` in one LeafSystem (`FusedLoop`, `FusedSystem`: the same pure "
             "functions, the same per-step attitude projection, the same integrator and "
             "accuracy); *ratio* = diagram wall / fused wall.  *max position deviation* = max "
             "over the diagram run's integrator steps of |x(t_k) - x_ref(t_k)|, x_ref the dense "
             f"output of a {reference[0]} run at accuracy {reference[1]:g}.  *final state diff* "
             "= max_i |s_diagram(T)_i - s_fused(T)_i| over the native state.")
    L.append("")
    from . import benchmark_backends
    print("backends: compiled, diagram, fused ...", file=sys.stderr)
    L.extend(backends_markdown(benchmark_backends.run(quick)))
    print(TABLE_HEADER)
    print(TABLE_RULE)
    results = []
    for name in SCENARIOS:
        accs = accuracies or (load_thesis_scenario(name).simulation.accuracy,)
        results.append(run_scenario(name, duration, accs, repeats, reference, reference_check,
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
    tot, evals, top = profile_run(prof_sc, duration)
    L.append(f"## Profile (cProfile over a {duration:g} s diagram run of Fig 5.2)")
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
    from .outputs import report_path
    out = report_path(out, "analysis/benchmarks.md")
    out.parent.mkdir(parents=True, exist_ok=True)
    from .outputs import atomic_write_text
    atomic_write_text(out, text)
    print(f"se3drake benchmark: wrote {out}", file=sys.stderr)
    return 0

