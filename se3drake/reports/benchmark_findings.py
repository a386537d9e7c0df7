"""The benchmark report's fixed text: the before/after timings, the findings, the
optimisations and the targets the measurements are reported against.
"""

from __future__ import annotations

from typing import Dict, List

from se3drake.studies.benchmark import TARGET_REALTIME


# --------------------------------------------------------------------------
# Before / after, and the analysis kept with the code
# --------------------------------------------------------------------------
#: 'Before' numbers: the diagram and the fused loop of commit 5e39365 (the code before
#: the optimisations listed in OPTIMISATIONS), measured with
#: :func:`~se3drake.studies.benchmark.timed_pair` (20 s, scenario accuracy, best of 3 sessions x 3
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
