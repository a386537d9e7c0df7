"""The Monte Carlo's reports: a run's files, and ``analysis/montecarlo.md`` of record.

    python -m se3drake.reports.montecarlo_report --report      # regenerates analysis/montecarlo.md

:func:`write_report` writes one run of :func:`se3drake.studies.montecarlo.run_montecarlo`
(``montecarlo.json``, ``montecarlo.md``, ``histograms.png``, ``failures/*.yaml`` ready
to replay and, with the unwinding comparison, ``unwinding.png``); :func:`report` runs
the studies of :data:`REPORT_RUNS` and writes the report of record.  The studies
themselves are :mod:`se3drake.studies.montecarlo`.

Every file of a run goes through a :class:`~se3drake.core.outputs.OutputDir`: staged,
then renamed into place with ``montecarlo.json`` (the summary) last.  The folder's
manifest lists the files the tool wrote, so the replay files of a previous run into
the same folder are removed when this run's are committed, while a file the tool did
not write (``failures/my_notes.yaml``) is never touched; a folder holding such files
needs ``force`` (``--force``).  ``montecarlo.json`` is strict JSON
(:func:`~se3drake.core.outputs.strict_json`: a non-finite number is ``null``, listed under
``null_values``).
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from se3drake.reports.figure import new_figure
from se3drake.core.files import shipped
from se3drake.core.outputs import OutputDir, atomic_write_text, prepare, strict_json
from se3drake.scenarios.tracking import Scenario, dump_scenario, load_scenario
from se3drake.studies.montecarlo import REPLAYS, run_montecarlo
from se3drake.studies.montecarlo_comparisons import (
    failure_scenario,
    memory_comparison,
    paired_sign_comparison,
    rotation_damping_check,
    unwinding_comparison,
)
from se3drake.studies.montecarlo_runner import ATTITUDE_TOL, POSITION_TOL
from se3drake.studies.montecarlo_sampling import (
    DEFAULT_POSITION_RANGE,
    DEFAULT_RATE_RANGE,
    DEFAULT_VELOCITY_RANGE,
)


# --------------------------------------------------------------------------
# One run: montecarlo.json, montecarlo.md, plots, replay files
# --------------------------------------------------------------------------
def _failure_text(result, f, scenario: Scenario, final_path, setup=None) -> str:
    sc = failure_scenario(scenario, f, result["duration_s"], f["reason"], result["seed"],
                          setup=setup)
    label = getattr(setup, "label", None) or "Monte Carlo"
    head = (f"# {label} failure: sample {f['index']} of {scenario.name}, seed "
            f"{result['seed']}.\n# {' '.join(str(f['reason']).split())[:400]}\n"
            f"# Replay: se3drake simulate {final_path} --out out/{sc.name}\n")
    return head + dump_scenario(sc)


def write_failures(result: Dict[str, Any], out_dir, scenario: Scenario,
                   setup=None) -> List[Path]:
    """One ready-to-run scenario YAML per failed sample in ``out_dir/failures``.

    ``out_dir`` is an :class:`~se3drake.core.outputs.OutputDir` (the files are staged and
    reach the folder at its commit, which also removes the replay files of the tool's
    previous run there) or a folder path (each file written in place, atomically; no
    other file is removed).  ``setup``: the run's
    :class:`~se3drake.studies.montecarlo_sampling.SampleSetup` (each file is then the sample's own
    scenario).  Returns the final paths."""
    paths = []
    staged = isinstance(out_dir, OutputDir)
    folder = out_dir.path if staged else Path(out_dir)
    for f in result["failures"]:
        final = folder / f["replay"]
        text = _failure_text(result, f, scenario, final, setup)
        if staged:
            out_dir.write_text(f["replay"], text)
        else:
            final.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(final, text)
        paths.append(final)
    return paths


def _fmt(v, nd=3):
    if v is None:
        return "–"
    if isinstance(v, (int, np.integer)):
        return str(v)
    v = float(v)
    if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
        return f"{v:.2e}"
    return f"{v:.{nd}f}"


def _dist_row(name, d, unit):
    return (f"| {name} ({unit}) | {d['n']} | {_fmt(d['min'])} | {_fmt(d['median'])} | "
            f"{_fmt(d['p90'])} | {_fmt(d['max'])} |")


def summary_markdown(result: Dict[str, Any], heading="#") -> List[str]:
    """Markdown lines summarising one Monte Carlo run."""
    r = result
    frac = r["converged_fraction"]
    status = r.get("status", "completed")
    lines = [f"{heading} Monte Carlo: `{r['scenario']}`", ""]
    if status != "completed":
        lines += [f"**Status: {status}** ({r.get('status_reason') or ''}): "
                  f"{r['samples']} of {r.get('requested_samples', r['samples'])} samples "
                  "finished; the figures below are over the finished samples only.", ""]
    # a tracking study's errors are to x_d(t) and R_d(t), a regulation study's to xbar
    moving = r.get("reference") not in (None, "Hover")
    x0, xe, att = (("x_d(0)", "x_d(t)", "R_d(T)") if moving else ("xbar", "xbar", "hover"))
    if moving:
        lines += [f"Tracking study: every error is measured against "
                  f"{r.get('measured_against')}.", ""]
    lines += [
              f"{r['samples']} samples (seed {r['seed']}), {r['representation']} plant, "
              f"{r['tracker']}; attitudes uniform on SO(3), x in {x0} ± {r['position_range_m']:g} m, "
              f"v in ± {r['velocity_range_mps']:g} m/s, Omega in ± {r['rate_range_radps']:g} rad/s; "
              f"{r['duration_s']:g} s each, `{r['integrator']}` at accuracy {r['accuracy']:g}. "
              f"Converged: final ‖x − {xe}‖ < {r['position_tol_m']:g} m and attitude error "
              + (f"to {att} " if moving else "") +
              f"< {r['attitude_tol_rad']:g} rad, having run the whole duration (never raised, "
              "diverged or ran out of its wall-clock budget).", "",
              f"* **converged: {r['converged']} / {r['samples']} "
              f"({'–' if frac is None else f'{100 * frac:.1f}'} %)**; raised: {r['raised']}; "
              + (f"diverged: {r['diverged']}; " if "diverged" in r else "")
              + (f"over the wall-clock budget ({_fmt(r.get('max_wall_time_s'), 1)} s per "
                 f"sample): {r['budget_exceeded']}; " if "budget_exceeded" in r else "")
              + f"failures: {len(r['failures'])}"
              + (" (replay files in `failures/`)" if r["failures"] else ""),
              f"* wall time {r['wall_time_s']:.1f} s with {r['executor']} "
              f"({r['workers']} worker{'s' if r['workers'] != 1 else ''}): "
              f"{_fmt(r['simulations_per_minute'], 1)} simulations per minute; on average "
              f"{_fmt(r['busy_workers'], 2)} workers busy (sum of the samples' wall times / "
              "wall time)",
              f"* memory (VmRSS, largest over workers): first {_fmt(r['rss_mb_first'], 1)} MB, "
              f"last {_fmt(r['rss_mb_last'], 1)} MB, max {_fmt(r['rss_mb_max'], 1)} MB, growth "
              f"{_fmt(r['rss_mb_growth'], 2)} MB; diagrams built: {r['diagrams_built']}", "",
              "| quantity | n | min | median | p90 | max |", "|---|---|---|---|---|---|",
              _dist_row("settling time, converged", r["settling_time_s"], "s"),
              _dist_row(f"max ‖x − {xe}‖ over the run", r["max_excursion_m"], "m"),
              _dist_row("rotation angle travelled ∫‖Ω‖dt", r["angle_travelled_rad"], "rad"),
              _dist_row("integrator steps", r["steps"], "–"),
              _dist_row("wall time per sample", r["sample_wall_s"], "s"), ""]
    qs = r.get("quaternion_sign")
    if qs:
        a, b = qs["angle_travelled_rad_eta0_negative"], qs["angle_travelled_rad_eta0_positive"]
        lines += [f"Quaternion error sign at the start: {qs['initial_eta_negative']} of "
                  f"{r['samples']} samples start with eta = (Q_d⁻¹Q)₀ < 0; their median angle "
                  f"travelled is {_fmt(a['median'], 2)} rad against {_fmt(b['median'], 2)} rad "
                  f"for eta₀ ≥ 0. {qs['final_eta_positive']} of {r['samples']} end at eta > 0 "
                  "relative to the hover quaternion.", ""]
    if r["failures"]:
        lines += ["Failures:", ""]
        for f in r["failures"][:20]:
            lines.append(f"* sample {f['index']}: {f['reason']} (`{f['replay']}`)")
        if len(r["failures"]) > 20:
            lines.append(f"* ... {len(r['failures']) - 20} more in `montecarlo.json`")
        lines.append("")
    return lines


def plot_histograms(result: Dict[str, Any], path) -> Path:
    """Histograms of settling times, excursions and angles travelled (PNG)."""
    fig = new_figure((10.0, 3.6), 110)
    res = result["results"]
    panels = [
        ([r["settling_time_s"] for r in res if r["converged"]],
         "settling time (s), converged samples"),
        ([r["max_excursion_m"] for r in res], "max ‖x − xbar‖ over the run (m)"),
        ([r["angle_travelled_rad"] for r in res], "rotation angle travelled ∫‖Ω‖dt (rad)"),
    ]
    for i, (vals, label) in enumerate(panels):
        ax = fig.add_subplot(1, 3, i + 1)
        v = np.array([x for x in vals if x is not None], dtype=float)
        if v.size:
            ax.hist(v, bins=min(30, max(5, v.size // 5)), color="tab:blue", alpha=0.8)
            med = np.median(v)   # _fmt: a diverged 1e150 in .2f outgrows the figure's layout
            ax.axvline(med, color="tab:red", lw=1, label=f"median {_fmt(med, 2)}")
            ax.legend(fontsize=8)
        ax.set_xlabel(label, fontsize=9)
        ax.set_ylabel("samples", fontsize=9)
        ax.tick_params(labelsize=8)
    fig.suptitle(f"{result['scenario']}: {result['converged']}/{result['samples']} converged "
                 f"({result['duration_s']:g} s, seed {result['seed']})", fontsize=10)
    path = Path(path)
    fig.savefig(path)
    return path


def write_report(result: Dict[str, Any], out_dir, scenario: Scenario,
                 unwinding: Optional[Dict[str, Any]] = None, force: bool = False
                 ) -> Dict[str, Path]:
    """Write montecarlo.json, montecarlo.md, histograms.png and failures/*.yaml to out_dir.

    ``out_dir`` is a folder (prepared now: a folder holding files se3drake did not
    write needs ``force``) or a prepared :class:`~se3drake.core.outputs.OutputDir`.  The
    files are staged and renamed into place, ``montecarlo.json`` last; montecarlo's
    files of a previous run there that this run did not write are removed, nothing
    else (another verb's files stay).  Returns the final paths."""
    out = out_dir if isinstance(out_dir, OutputDir) else prepare(
        out_dir, force=force, verb="montecarlo", claims=(REPLAYS,))
    try:
        paths: Dict[str, Any] = {"failures": write_failures(result, out, scenario)}
        data = dict(result)
        if unwinding is not None:
            data["unwinding"] = _strip(unwinding)
        plot_histograms(result, out.path_for("histograms.png"))
        paths["png"] = out.path / "histograms.png"
        lines = summary_markdown(result)
        lines += ["![histograms](histograms.png)", ""]
        if unwinding is not None:
            lines += unwinding_markdown(unwinding, heading="##")
            plot_unwinding(unwinding, out.path_for("unwinding.png"))
            paths["unwinding_png"] = out.path / "unwinding.png"
            lines += ["![unwinding](unwinding.png)", ""]
        out.write_text("montecarlo.md", "\n".join(lines))
        paths["md"] = out.path / "montecarlo.md"
        paths["json"] = out.path / "montecarlo.json"
        out.commit_summary("montecarlo.json", data, indent=1)
    finally:
        out.discard()
    return paths


# --------------------------------------------------------------------------
# Unwinding
# --------------------------------------------------------------------------
def _strip(unwinding):
    """The comparison without its trajectories (for JSON)."""
    u = copy.deepcopy(unwinding)
    for rec in u["laws"].values():
        rec.pop("trajectory", None)
    return u


def unwinding_markdown(u: Dict[str, Any], heading="#") -> List[str]:
    lines = [f"{heading} Quaternion unwinding: `sign: wen` against `sign: short_way`", "",
             f"Base `{u['scenario']}`. Start at rest at xbar, at the hover attitude rotated by "
             f"{u['perturbation_rad']:g} rad about the body axis {tuple(u['axis'])}, with the "
             f"opposite quaternion: the quaternion error starts at eta = {u['initial_eta']:.4f} "
             f"(physical attitude error {u['perturbation_rad']:g} rad). {u['duration_s']:g} s.", "",
             "| law | angle travelled ∫‖Ω‖dt (rad) | max ‖x − xbar‖ (m) | eta start → end | "
             "final ‖x − xbar‖ (m) | final attitude error (rad) | settling (s) |",
             "|---|---|---|---|---|---|---|"]
    for sign, r in u["laws"].items():
        lines.append(f"| `{sign}` | {_fmt(r['angle_travelled_rad'])} | "
                     f"{_fmt(r['max_excursion_m'])} | {_fmt(r['initial_eta'], 4)} → "
                     f"{_fmt(r.get('final_eta'), 4)} | {_fmt(r['final_position_error_m'])} | "
                     f"{_fmt(r['final_attitude_error_rad'])} | "
                     f"{_fmt(r['settling_time_s'], 2)} |")
    w, s = u["laws"].get("wen"), u["laws"].get("short_way")
    if w and s:
        lines += ["", f"Wen's continuous law unwinds: it drives eta from "
                  f"{w['initial_eta']:.3f} to +1, a rotation of {w['angle_travelled_rad']:.2f} rad "
                  f"(2π − {u['perturbation_rad']:g} = {2 * np.pi - u['perturbation_rad']:.2f}), "
                  f"and the thrust sweeping around carries the vehicle {w['max_excursion_m']:.2f} m "
                  f"from its hover point. The discontinuous sign(eta) law settles at eta = −1 "
                  f"(the same rotation) after {s['angle_travelled_rad']:.2f} rad and "
                  f"{s['max_excursion_m']:.3f} m.", ""]
    return lines


def plot_unwinding(u: Dict[str, Any], path) -> Path:
    fig = new_figure((10.0, 3.4), 110)
    axes = [fig.add_subplot(1, 3, i + 1) for i in range(3)]
    for (sign, r), c in zip(u["laws"].items(), ("tab:red", "tab:blue", "tab:green")):
        tr = r.get("trajectory")
        if not tr:
            continue
        axes[0].plot(tr["t"], tr["angle_travelled_rad"], color=c, label=sign)
        axes[1].plot(tr["t"], tr["distance_m"], color=c, label=sign)
        axes[2].plot(tr["t"], tr["eta"], color=c, label=sign)
    axes[0].axhline(2 * np.pi, color="gray", lw=0.8, ls="--")
    for ax, lab in zip(axes, ("angle travelled (rad)", "‖x − xbar‖ (m)",
                              "eta of Qbar⁻¹Q")):
        ax.set_xlabel("t (s)", fontsize=9)
        ax.set_ylabel(lab, fontsize=9)
        ax.tick_params(labelsize=8)
        ax.legend(fontsize=8)
    fig.suptitle(f"Unwinding from eta = {u['initial_eta']:.3f} ({u['scenario']})", fontsize=10)
    path = Path(path)
    fig.savefig(path)
    return path


# --------------------------------------------------------------------------
# analysis/montecarlo.md
# --------------------------------------------------------------------------
REPORT_COMMAND = "python -m se3drake.reports.montecarlo_report --report"


#: (label, scenario file, also run the first samples serially)
REPORT_RUNS = [
    ("rotation", "diagrams/thesis/fig5_2_rotation_upside_down.yaml", True),
    ("quaternion", "diagrams/thesis/fig5_5_quaternion_upright.yaml", True),
    ("quaternion_short_way", "diagrams/montecarlo/quaternion_short_way.yaml", False),
]


def paired_markdown(p: Dict[str, Any], heading="###") -> List[str]:
    lines = [f"{heading} Unwinding in the Monte Carlo: the same 200 starts under both laws", "",
             "The `quaternion` and `quaternion_short_way` runs share their seed, so they start "
             "from the same states; split by the sign of the initial quaternion error "
             "eta0 = (Q_d⁻¹Q)(0):", "",
             "| starts | n | law | converged | angle travelled median / max (rad) | "
             "max ‖x − xbar‖ median / p90 / max (m) | settling median / max (s) |",
             "|---|---|---|---|---|---|---|"]
    for name, label in (("eta0_negative", "eta0 < 0"), ("eta0_nonnegative", "eta0 ≥ 0")):
        row = p[name]
        for law in ("wen", "short_way"):
            r = row[law]
            an, ex, st = r["angle_travelled_rad"], r["max_excursion_m"], r["settling_time_s"]
            lines.append(f"| {label} | {row['n']} | `{law}` | {r['converged']} | "
                         f"{_fmt(an['median'], 2)} / {_fmt(an['max'], 2)} | "
                         f"{_fmt(ex['median'], 2)} / {_fmt(ex['p90'], 2)} / {_fmt(ex['max'], 2)} | "
                         f"{_fmt(st['median'], 2)} / {_fmt(st['max'], 2)} |")
    lines.append("")
    for f in p["wen_failures"]:
        lines.append(
            f"Wen's failure, sample {f['index']}: eta0 = {f['initial_eta']:.3f}; it unwinds "
            f"({f['wen_angle_travelled_rad']:.2f} rad), is carried "
            f"{f['wen_max_excursion_m']:.1f} m away and is still "
            f"{f['reason'].split('|x - xbar| = ')[-1].split(' m')[0]} m from xbar at the end "
            "(converging, but not within the duration). The short-way law from the same start: "
            f"{_fmt(f['short_way_angle_travelled_rad'], 2)} rad, "
            f"{_fmt(f['short_way_max_excursion_m'], 2)} m, settled at "
            f"{_fmt(f['short_way_settling_time_s'], 2)} s.")
        lines.append("")
    return lines


def rotation_damping_markdown(sc: Scenario, run: Dict[str, Any], heading="##", n_check=4,
                              run_seed=1, run_duration=25.0) -> List[str]:
    """Why the rotation loop travels a large angle: the damping of (5.3)'s linearisation
    (:func:`se3drake.studies.montecarlo_comparisons.rotation_damping_check`)."""
    d = rotation_damping_check(sc, n_check, run_seed, run_duration)
    J, A, KOmega, zeta = d["J"], d["A"], d["KOmega"], d["zeta"]
    a0, a1, z1 = d["angle_travelled_rad"], d["angle_travelled_rad_stiff"], d["stiff_zeta"]
    an = run["angle_travelled_rad"]
    qt = load_scenario(shipped(REPORT_RUNS[1][1])).tracker
    return [f"{heading} Note on the rotation loop's angle travelled", "",
            f"The rotation-matrix loop travels a median {an['median']:.2f} rad although no "
            "attitude is more than π from hover: its attitude error oscillates. (5.3) "
            f"linearised at I is J θ'' + K_Ω θ' + K_R (A − a_i) θ = 0 per axis, with "
            f"J = {J:g}, K_Ω = {KOmega:g}, K_R = {d['KR']:g}, A − a_i = "
            f"{', '.join(f'{A - a:.2f}' for a in d['a'])}: damping ratios "
            f"{', '.join(f'{z:.2f}' for z in zeta)} (Section 5.4.1's gains). The quaternion "
            f"PD, J θ'' + K_Ω θ' + (K_Q/2) θ = 0 with K_Q = {qt.KQ:g}, K_Ω = {qt.KOmega:g}, has "
            f"damping ratio {qt.KOmega / (2.0 * np.sqrt(J * qt.KQ / 2.0)):.2f}. Check: the "
            f"first {n_check} samples travel {', '.join(f'{x:.2f}' for x in a0)} rad with "
            f"K_Ω = {KOmega:g} and {', '.join(f'{x:.2f}' for x in a1)} rad with "
            f"K_Ω = {5 * KOmega:g} (damping ratio ≈ {z1:.2f}).", ""]


def throughput_note(runs: Dict[str, Any], workers: int, serial_samples: int) -> str:
    """A sentence on the measured speed-up, and whether other load shared the CPUs."""
    parts = []
    for label, r in runs.items():
        ser = r.get("serial")
        if not ser:
            continue
        speed = r["simulations_per_minute"] / ser["simulations_per_minute"]
        slow = r["mean_sample_wall_s_parallel_same_samples"] / r["mean_sample_wall_s_serial"]
        parts.append(f"{label}: ×{speed:.2f} ({_fmt(r['busy_workers'], 2)} workers busy on "
                     f"average; the first {serial_samples} samples took ×{slow:.2f} their serial "
                     f"time each in the pool, all {r['samples']} samples "
                     f"{r['mean_sample_wall_s_parallel_all']:.3f} s on average against "
                     f"{r['mean_sample_wall_s_serial']:.3f} s serially)")
    return (f"Throughput: {workers} workers against serial, " + "; ".join(parts) + ". "
            f"With {workers} idle cores the speed-up is close to the number of busy workers; "
            "a per-sample time in the pool above the serial one means other processes were "
            "sharing the CPUs during the pooled run (this machine is shared).")


def _loadavg():
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def _same_results(a, b):
    keys = ("converged", "final_position_error_m", "final_attitude_error_rad",
            "max_excursion_m", "settling_time_s", "angle_travelled_rad", "steps")
    return all(ra[k] == rb[k] for ra, rb in zip(a, b) for k in keys) and len(a) == len(b)


def report(out="analysis/montecarlo.md", samples=200, seed=1, workers=2, duration=25.0,
           serial_samples=20, memory_samples=40, stream=None) -> Dict[str, Any]:
    """Run the Monte Carlo studies and write ``out`` (+ ``.json`` and per-run folders).

    For each of :data:`REPORT_RUNS`: ``samples`` samples with ``workers`` processes
    (what ``se3drake montecarlo FILE --samples ... --out analysis/montecarlo/LABEL``
    writes), and for the first two the first ``serial_samples`` samples again in
    this process (serial throughput; the per-sample results must be identical).
    Then :func:`~se3drake.studies.montecarlo_comparisons.unwinding_comparison` and
    :func:`~se3drake.studies.montecarlo_comparisons.memory_comparison`.
    """
    stream = sys.stderr if stream is None else stream   # resolved per call
    import datetime
    import platform
    t_start = time.perf_counter()
    load0 = _loadavg()
    out = Path(out)
    if out.is_absolute() and out.is_relative_to(Path.cwd()):
        out = out.relative_to(Path.cwd())   # the report shows the paths a user types
    base_dir = out.with_suffix("")          # analysis/montecarlo/
    data: Dict[str, Any] = {"command": REPORT_COMMAND, "runs": {}}
    sections = []
    full: Dict[str, Dict[str, Any]] = {}
    for label, rel, with_serial in REPORT_RUNS:
        sc = load_scenario(shipped(rel))
        stream.write(f"montecarlo report: {label} ({rel}), {samples} samples, "
                     f"{workers} workers, {duration:g} s\n")
        res = run_montecarlo(sc, samples, seed, workers=workers, duration=duration,
                             scenario_file=rel, progress=True, stream=stream)
        # force: the folders of record hold this report's own files, some written
        # before the manifests existed; only the file names written here are replaced.
        paths = write_report(res, base_dir / label, sc, force=True)
        entry = {
            "scenario_file": rel, "out_dir": str(base_dir / label),
            **{k: res[k] for k in ("samples", "converged", "converged_fraction", "raised",
                                   "wall_time_s", "simulations_per_minute", "settling_time_s",
                                   "max_excursion_m", "angle_travelled_rad", "steps",
                                   "rss_mb_first", "rss_mb_last", "rss_mb_max",
                                   "rss_mb_growth", "diagrams_built", "busy_workers",
                                   "sample_wall_s")},
            "failures": len(res["failures"]),
            "mean_sample_wall_s_parallel_all": float(np.mean([r["wall_s"]
                                                              for r in res["results"]])),
        }
        if "quaternion_sign" in res:
            entry["quaternion_sign"] = res["quaternion_sign"]
        sec = summary_markdown(res, heading="##")
        sec[0] = (f"## {label.replace('_', ' ').capitalize()}: `{rel}` (details: "
                  f"[`{base_dir.name}/{label}/montecarlo.md`]({base_dir.name}/{label}/montecarlo.md))")
        if with_serial and serial_samples:
            stream.write(f"montecarlo report: {label}, the first {serial_samples} samples "
                         "serially (throughput, worker independence)\n")
            ser = run_montecarlo(sc, serial_samples, seed, workers=1, duration=duration,
                                 scenario_file=rel, progress=True, stream=stream)
            same = _same_results(ser["results"], res["results"][:serial_samples])
            entry["serial"] = {k: ser[k] for k in (
                "samples", "wall_time_s", "simulations_per_minute", "rss_mb_first",
                "rss_mb_last", "rss_mb_max", "rss_mb_growth", "diagrams_built")}
            entry["serial_matches_parallel"] = same
            entry["mean_sample_wall_s_serial"] = float(np.mean(
                [r["wall_s"] for r in ser["results"]]))
            entry["mean_sample_wall_s_parallel_same_samples"] = float(np.mean(
                [r["wall_s"] for r in res["results"][:serial_samples]]))
            sec += [f"Serial run of the first {serial_samples} samples in this process: "
                    f"{ser['wall_time_s']:.1f} s, **{ser['simulations_per_minute']:.1f} "
                    f"simulations per minute** (against {res['simulations_per_minute']:.1f} "
                    f"with {workers} workers over all {samples}; mean wall time per sample "
                    f"{entry['mean_sample_wall_s_serial']:.3f} s serial, "
                    f"{entry['mean_sample_wall_s_parallel_same_samples']:.3f} s for the same "
                    f"samples in the {workers}-worker run). Per-sample results identical to the "
                    f"{workers}-worker run: **{'yes' if same else 'NO'}**. Serial memory: "
                    f"first {ser['rss_mb_first']:.1f} MB, last {ser['rss_mb_last']:.1f} MB, "
                    f"growth {ser['rss_mb_growth']:.2f} MB.", ""]
        sec += [f"![histograms]({base_dir.name}/{label}/{paths['png'].name})", ""]
        data["runs"][label] = entry
        sections.append(sec)
        full[label] = res

    stream.write("montecarlo report: unwinding comparison\n")
    unw_file = "diagrams/thesis/fig5_5_quaternion_upright.yaml"
    unw = unwinding_comparison(load_scenario(shipped(unw_file)))
    data["unwinding"] = _strip(unw)
    plot_unwinding(unw, base_dir / "unwinding.png")

    stream.write(f"montecarlo report: memory, {memory_samples} samples reusing one diagram "
                 "vs rebuilding it for each\n")
    mem = memory_comparison(load_scenario(shipped(REPORT_RUNS[0][1])), samples=memory_samples,
                            duration=1.0, seed=seed)
    data["memory"] = mem
    total = time.perf_counter() - t_start
    data["total_wall_time_s"] = total
    data["load_average_start"], data["load_average_end"] = load0, _loadavg()
    paired = paired_sign_comparison(full["quaternion"], full["quaternion_short_way"])
    data["wen_vs_short_way_same_samples"] = paired

    runs = data["runs"]
    lines = [
        "# Almost-global stability by Monte Carlo", "",
        f"Regenerate with **`{REPORT_COMMAND}`** ({total / 60:.1f} min here, "
        f"{os.cpu_count()} CPUs). It runs", "",
        "```",
        *[f"se3drake montecarlo {rel} --samples {samples} --seed {seed} --workers {workers} "
          f"--duration {duration:g} --out {base_dir}/{label}" for label, rel, _ in REPORT_RUNS],
        "```", "",
        f"then the first {serial_samples} samples of the first two again serially (throughput; "
        "the results must not depend on the number of workers), the unwinding comparison "
        f"(also `se3drake montecarlo {unw_file} --samples ... --compare-unwinding`) and a "
        f"memory probe, and writes this file and `{out.with_suffix('.json')}`.", "",
        f"Generated {datetime.datetime.now().isoformat(timespec='seconds')}, Python "
        f"{platform.python_version()}; total wall time {total:.0f} s; load average "
        f"{load0} at the start, {_loadavg()} at the end (a load above 0 from other "
        "processes lowers the parallel speed-up).", "",
        "## Summary", "",
        f"Each sample: attitude uniform on SO(3) (quaternion = normalised 4-D Gaussian; the "
        f"quaternion plant keeps the drawn sign), x uniform in xbar ± {DEFAULT_POSITION_RANGE:g} m "
        f"per axis, v in ± {DEFAULT_VELOCITY_RANGE:g} m/s, Omega in ± {DEFAULT_RATE_RANGE:g} "
        f"rad/s; {duration:g} s with the scenario's integrator (`runge_kutta3`, accuracy 1e-4, "
        f"max step 0.1 s); converged if the final ‖x − xbar‖ < {POSITION_TOL:g} m and the "
        f"final attitude is within {ATTITUDE_TOL:g} rad of hover, without an error. "
        "Duration: the thesis's 20 s runs start at rest 1.7 m from xbar; these start up to "
        "3.5 m away, moving and tumbling, hence 25 s.", "",
        "| loop | samples | converged | raised | settling median / p90 / max (s) | "
        "max ‖x − xbar‖ median / max (m) | angle travelled median / max (rad) | "
        f"sims/min serial | sims/min {workers} workers |",
        "|---|---|---|---|---|---|---|---|---|"]
    for label, rel, _ in REPORT_RUNS:
        r = runs[label]
        st, ex, an = r["settling_time_s"], r["max_excursion_m"], r["angle_travelled_rad"]
        ser = r.get("serial")
        lines.append(
            f"| {label} | {r['samples']} | {r['converged']} ({100 * r['converged_fraction']:.1f} %)"
            f" | {r['raised']} | {_fmt(st['median'], 2)} / {_fmt(st['p90'], 2)} / "
            f"{_fmt(st['max'], 2)} | {_fmt(ex['median'], 2)} / {_fmt(ex['max'], 2)} | "
            f"{_fmt(an['median'], 2)} / {_fmt(an['max'], 2)} | "
            f"{_fmt(ser['simulations_per_minute'], 1) if ser else '–'} | "
            f"{r['simulations_per_minute']:.1f} |")
    lines += ["", throughput_note(runs, workers, serial_samples), ""]
    for sec in sections:
        lines += sec
    lines += unwinding_markdown(unw, heading="##")
    lines += [f"![unwinding]({base_dir.name}/unwinding.png)", ""]
    lines += paired_markdown(paired, heading="###")
    lines += rotation_damping_markdown(load_scenario(shipped(REPORT_RUNS[0][1])),
                                       runs["rotation"], heading="##", run_seed=seed,
                                       run_duration=duration)
    ru, rb = mem["reuse"], mem["rebuild"]
    lines += ["## Memory: one diagram per process", "",
              f"`{REPORT_RUNS[0][1]}`, {memory_samples} samples of 1 s, each mode in a fresh "
              "process, VmRSS after every sample:", "",
              "| mode | RSS after the 1st sample (MB) | after the last (MB) | growth (MB) | "
              "slope (MB/sample) | wall (s) |", "|---|---|---|---|---|---|",
              f"| one diagram reset per sample (what `montecarlo` does) | "
              f"{ru['rss_mb_trace'][0]:.1f} | {ru['rss_mb_trace'][-1]:.1f} | "
              f"{ru['rss_mb_growth']:.2f} | {ru['rss_mb_per_sample']:.3f} | {ru['wall_s']:.1f} |",
              f"| a new diagram and simulator per sample | {rb['rss_mb_trace'][0]:.1f} | "
              f"{rb['rss_mb_trace'][-1]:.1f} | {rb['rss_mb_growth']:.2f} | "
              f"{rb['rss_mb_per_sample']:.3f} | {rb['wall_s']:.1f} |", "",
              f"Rebuilding costs about {rb['rss_mb_per_sample']:.2f} MB per diagram that is "
              f"never returned (10 000 samples: {10000 * rb['rss_mb_per_sample'] / 1024:.1f} GB "
              f"per worker). With one diagram per process the {samples}-sample runs above grew "
              "by " + ", ".join(f"{runs[label]['rss_mb_growth']:.2f} MB ({label})"
                                for label, _, _ in REPORT_RUNS) + " per worker.", ""]
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, "\n".join(lines))
    atomic_write_text(out.with_suffix(".json"), strict_json(data, indent=1))
    stream.write(f"montecarlo report: wrote {out} and {out.with_suffix('.json')} "
                 f"in {total:.0f} s\n")
    return data


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m se3drake.studies.montecarlo",
                                description="Monte Carlo studies of almost-global stability")
    p.add_argument("--report", action="store_true",
                   help="run the studies and write analysis/montecarlo.md")
    p.add_argument("--out", default="analysis/montecarlo.md")
    p.add_argument("--samples", type=int, default=200)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--duration", type=float, default=25.0)
    args = p.parse_args(argv)
    if not args.report:
        p.print_help()
        print("\nFor a single scenario use: se3drake montecarlo SCENARIO.yaml --samples N")
        return 2
    report(args.out, samples=args.samples, seed=args.seed, workers=args.workers,
           duration=args.duration)
    return 0


if __name__ == "__main__":
    sys.exit(main())
