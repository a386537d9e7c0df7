"""Render the tracking-versus-path-following study: markdown and figures.

    python -m se3drake.reports.tracking_vs_path_report [--out analysis/tracking_vs_path.md]
                                               [--backend compiled|diagram]

The study (the dict rendered here) is :func:`se3drake.studies.tracking_vs_path.study`; this
module only writes it: ``OUT`` (markdown, through
:func:`se3drake.core.outputs.atomic_write_text`) and, in ``figures/`` beside it,
``tracking_vs_path.png`` (distance to the circle, log scale, the four runs with and
without the pulse; speed error; along-track lag) and
``tracking_vs_path_on_path.png`` (the two runs started on the path).  Every number
in the markdown is a value of the study's rows, formatted here; the sentences are
:func:`se3drake.studies.tracking_vs_path_findings.findings`.  ``se3drake report`` calls :func:`report`.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np

from se3drake.reports.figure import new_figure
from se3drake.core.files import analysis_dir
from se3drake.core.outputs import atomic_write_bytes, atomic_write_text
from se3drake.studies.tracking_vs_path import COMMAND, RUNS, StudySettings, study
from se3drake.studies.tracking_vs_path_findings import _m, _s


#: the report of record, under :func:`se3drake.core.files.analysis_dir`.
DEFAULT_NAME = "tracking_vs_path.md"


FIGURES = ("tracking_vs_path.png", "tracking_vs_path_on_path.png")


COLORS = {"path": "tab:blue", "tracking": "tab:red"}


def _mps(x):
    return "—" if x is None else (f"{x:.1e} m/s" if abs(x) < 1e-4 else f"{x:.3f} m/s")


def _vec(f):
    return "(" + ", ".join(f"{c:.3f}" for c in f) + ")"


def _rows(items, a, b):
    """Table lines ``| quantity | a[key] | b[key] |`` for (label, key, formatter)."""
    lines = []
    for label, get, fmt in items:
        lines.append(f"| {label} | {fmt(get(a))} | {fmt(get(b))} |")
    return lines


def _tight_label(rep, what):
    f = rep["settings"]["accuracy_factor"]
    return f"… {what} with the integrator's accuracy {f:g} times tighter"


def nominal_table(rep):
    a, b = rep["nominal"]["path"], rep["nominal"]["tracking"]
    T0, T1 = rep["settings"]["settled_from"], rep["settings"]["pulse_start"]
    tols = [k for k in a if k.startswith("within_")]
    items = [(f"back within {k.split('_')[1][:-2]} cm of the circle for good after "
              "(s from t = 0)", lambda r, k=k: r[k], _s) for k in tols]
    items += [
        ("largest distance to the circle, whole run", lambda r: r["max_distance_whole_run_m"], _m),
        (f"largest distance to the circle for t ≥ {T0:g} s", lambda r: r["max_distance_m"], _m),
        (f"largest distance to the circle for t ≥ {T1:g} s (the floor)",
         lambda r: r["floor_m"], _m),
    ]
    if rep.get("accuracy_check"):
        items.append((_tight_label(rep, "the floor"), lambda r: r.get("tight_accuracy_m"), _m))
    items += [
        ("final distance to the circle", lambda r: r["final_distance_m"], _m),
        (f"largest \\|\\|v\\| − 3\\| for t ≥ {T0:g} s", lambda r: r["max_abs_speed_error_mps"],
         _mps),
        (f"largest \\|along-path speed − 3\\| for t ≥ {T0:g} s",
         lambda r: r["max_abs_along_speed_error_mps"], _mps),
        (f"largest distance to the reference point for t ≥ {T0:g} s",
         lambda r: r.get("max_reference_distance_m"), _m),
        ("run", lambda r: r["status"], str),
    ]
    return (["| undisturbed (runs a, b) | path following | tracking |", "|---|---|---|"]
            + _rows(items, a, b))


def pulse_table(rep):
    a, b = rep["pulse"]["path"], rep["pulse"]["tracking"]
    tols = list(a["recovery_s"])
    items = [
        ("force (N, inertial frame; outward radial at the start)", lambda r: r["force_N"], _vec),
        ("largest distance to the circle while the pulse acts",
         lambda r: r["max_distance_during_m"], _m),
        ("… reached at (s)", lambda r: r["max_distance_time_s"], lambda x: f"{x:.2f}"),
        ("distance to the circle when the pulse ends", lambda r: r["distance_at_end_of_pulse_m"],
         _m),
        ("largest distance to the circle after the pulse", lambda r: r["max_distance_after_m"],
         _m),
    ]
    for t in tols:
        items.append((f"back within {t} cm of the circle, after the end of the pulse",
                      lambda r, t=t: r["recovery_s"][t], _s))
    items += [
        ("final distance to the circle", lambda r: r["final_distance_m"], _m),
        ("largest \\|\\|v\\| − 3\\| since the pulse started",
         lambda r: r["max_abs_speed_error_mps"], _mps),
        ("slowest / fastest speed since the pulse started",
         lambda r: (r["min_speed_mps"], r["max_speed_mps"]),
         lambda p: f"{p[0]:.3f} / {p[1]:.3f} m/s"),
        ("along-track lag behind the reference point when the pulse ends",
         lambda r: r.get("lag_at_end_of_pulse_m"), _m),
        ("largest along-track lag behind the reference point", lambda r: r.get("max_lag_m"), _m),
    ]
    for t in tols:
        items.append((f"lag back within {t} cm, after the end of the pulse",
                      lambda r, t=t: (r.get("lag_recovery_s") or {}).get(t, "—"),
                      lambda x: x if x == "—" else _s(x)))
    items += [
        ("largest distance to the reference point since the pulse started",
         lambda r: r.get("max_reference_distance_m"), _m),
        ("ends behind its undisturbed run by (arc length)", lambda r: r["final_behind_twin_m"],
         _m),
        ("run", lambda r: r["status"], str),
    ]
    return (["| side-force pulse (runs c, d) | path following | tracking |", "|---|---|---|"]
            + _rows(items, a, b))


def on_path_table(rep):
    a, b = rep["on_path"]["path"], rep["on_path"]["tracking"]
    items = [
        ("initial distance to the circle", lambda r: r["initial_distance_m"], _m),
        ("initial along-track lag behind the reference point", lambda r: r.get("initial_lag_m"),
         _m),
        ("largest distance to the circle", lambda r: r["max_distance_m"], _m),
        ("… reached at (s)", lambda r: r["max_distance_time_s"], lambda x: f"{x:.2f}"),
    ]
    if rep.get("accuracy_check"):
        items.append((_tight_label(rep, "the largest distance"),
                      lambda r: r.get("tight_accuracy_m"), _m))
    items += [
        ("final distance to the circle", lambda r: r["final_distance_m"], _m),
        ("largest \\|\\|v\\| − 3\\|", lambda r: r["max_abs_speed_error_mps"], _mps),
        ("final along-track lag behind the reference point", lambda r: r.get("final_lag_m"), _m),
        ("run", lambda r: r["status"], str),
    ]
    return (["| started on the path (runs e, f) | path following | tracking |",
             "|---|---|---|"] + _rows(items, a, b))


def markdown(rep, figures_dir="figures"):
    st, c = rep["settings"], rep["circle"]
    files = rep["files"]
    pp = rep["gains"]["path_poles"]
    tr = rep["gains"]["tracking_translational"]
    ip, it = rep["integration"]["path"], rep["integration"]["tracking"]
    runs = rep["runs"]
    pulse = rep["pulse"]["path"]
    lines = [
        "# Trajectory tracking versus path following, measured", "",
        f"Regenerate alone: `{rep['command']}` (also a step of `se3drake report`). "
        "Every number below is measured by that command; the sentences are computed from "
        "the numbers (`se3drake.studies.tracking_vs_path_findings.findings`).", "",
        "The thesis (Chapter 1; Chapter 3's introduction) argues for path following over "
        "trajectory tracking because *the path is invariant* under path following: started "
        "on the path with the velocity tangent to it, the vehicle stays on it, whereas a "
        "tracking loop chases a reference point that moves along the path on a schedule, so "
        "it leaves the path when it does not start at that point, and after a disturbance "
        "slows it down it must catch up with the point. Here both loops fly Table 3.1's "
        f"circle (r = {c['radius']:g} m in the plane x3 = {c['height']:g} m, "
        f"{c['speed']:g} m/s) from Section 3.3's initial state (x = (0, 10, 20) m, "
        "v = (−1, 0, 0) m/s, Euler angles (π/8, π/8, π/2), ζ = m g):", "",
        f"* **path following**: [`{files['path']}`](../{files['path']}) (feedback "
        "linearisation of Chapter 3, poles " + ", ".join(
            f"{k} {v}" for k, v in pp.items()) + ");",
        f"* **tracking**: [`{files['tracking']}`](../{files['tracking']}) (the two-stage "
        f"loop of Figure 4.1, !{tr['law']} in its tracking form, "
        + ", ".join(f"{k} = {tr[k]}" for k in ("M1", "M2", "K1", "K2") if k in tr)
        + ", tracking x_d(t) on the circle in the same direction).", "",
        "Runs: (a) and (b) the two files as they are; (c) and (d) the same with a constant "
        f"force of {st['pulse_force']:g} N for {st['pulse_duration']:g} s from "
        f"t = {st['pulse_start']:g} s, after both have converged — its direction is each "
        "run's **outward radial direction at the moment the pulse starts** (from its "
        "undisturbed run), held fixed in the inertial frame while it acts, so it first "
        "pushes the vehicle off the circle and then, as the vehicle moves on, more and "
        "more against its motion (it slows the vehicle down); (e) and (f) both loops "
        "started *on* the path-following manifold (on the circle, 3 m/s along its tangent, "
        "the attitude, thrust and rates of Lemma 3.2.3) but "
        f"{st['on_path_lag_deg']:g} degrees of the circle behind where the reference "
        f"point starts. Every run lasts {st['duration']:g} s.", "",
        "Measured for both loops alike: the **distance to the circle as a set**, "
        "√((√(x1² + x2²) − r)² + (x3 − 20)²) — not the distance to the moving reference "
        "point —, the **speed error** \\|v\\| − 3 and the along-path speed error; for the "
        "tracking loop also the distance to its reference point and its **along-track lag** "
        "(r times the angle from the vehicle to the reference point along the direction of "
        "travel: the phase error; positive means behind). \"Back within 5 cm after\" is the "
        "time from the end of the pulse to the last crossing of 5 cm (crossings "
        "interpolated linearly between the logged samples).", "",
        "## What the numbers show", ""]
    lines += [f"* {s}" for s in rep["findings"]]
    lines += ["", "The sizes of the excursions under the pulse depend on each loop's gains, "
              "which come with the two files and were not tuned against each other: run "
              "(c) against (d) compares these two tunings. The start on the path (e, f) "
              "does not rest on a tuning: the path-following manifold is invariant under "
              "the feedback (3.7)–(3.8) whatever the poles (Section 3.2), and the tracking "
              "loop is driven towards a point that is not where the vehicle is.", ""]
    lines += ["## Undisturbed", ""] + nominal_table(rep) + [""]
    lines += ["## Side-force pulse", ""] + pulse_table(rep) + [""]
    lines += ["## Started on the path, behind the reference point", ""] + on_path_table(rep)
    lines += ["", "## Figures", "",
              f"![distance to the circle, speed error and along-track lag]"
              f"({figures_dir}/{FIGURES[0]})", "",
              f"*Top: distance to the circle (log scale) of runs (a)–(d); the pulse is shaded. "
              f"Middle: \\|v\\| − 3 (the axis is set by t ≥ {st['settled_from']:g} s; the "
              "initial transient runs off it). Bottom: along-track lag of the tracking loop "
              "behind its reference point, and of each pulsed run behind its undisturbed "
              "run.*", "",
              f"![started on the path]({figures_dir}/{FIGURES[1]})", "",
              "*Runs (e) and (f): distance to the circle (log scale) and, for tracking, to "
              "the reference point.*", "",
              "## Method", "",
              f"Integration as in the files: path following {ip['integrator']} (accuracy "
              f"{ip['accuracy']:g}, max step {ip['max_step']:g} s), tracking "
              f"{it['integrator']} (accuracy {it['accuracy']:g}, max step "
              f"{it['max_step']:g} s); logged every {ip['log_period']:g} s / "
              f"{it['log_period']:g} s; backend "
              f"{', '.join(sorted({r.backend for r in runs.values()}))}. "
              "The pulse is a `WrenchPulse` (`se3drake.blocks.environment.disturbances`) into the plant's "
              "`disturbance` input (the tracking runs through the scenario's `disturbance:` "
              "key and `se3drake.run.simulate.run`; the path-following runs through "
              "`se3drake.studies.tracking_vs_path_runs.run_path_with_disturbance`, which builds "
              "`build_path_following_loop` on its own builder and adds the pulse); the "
              "integrator's steps land on both edges of the pulse. Undisturbed path-following "
              "runs are `se3drake.run.path_run.run_path_scenario`. "
              + ("" if not rep.get("accuracy_check") else
                 f"The accuracy check reruns (a), (b) and (e) with the accuracy "
                 f"{st['accuracy_factor']:g} times tighter: a distance that shrinks with it "
                 "is integration error, not a property of the loop. ")
              + "Integrator steps: "
              + ", ".join(f"{k} {runs[k].steps}" for k in RUNS) + ".",
              f"The pulse's force on the path-following run is {_vec(pulse['force_N'])} N, on "
              f"the tracking run {_vec(rep['pulse']['tracking']['force_N'])} N: the two "
              "vehicles are at different points of the circle at "
              f"t = {st['pulse_start']:g} s (path following keeps no schedule).", ""]
    return "\n".join(lines)


# -- figures ----------------------------------------------------------------------------

def _figure(size):
    return new_figure(size, 110, layout=None)


def _save(fig, path):
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())


def _floor(d):
    return np.maximum(np.asarray(d, float), 1e-10)


def plot_main(rep, path):
    runs, st = rep["runs"], rep["settings"]
    t0, t1 = st["pulse_start"], st["pulse_start"] + st["pulse_duration"]
    fig = _figure((8, 9.5))
    ax1, ax2, ax3 = (fig.add_subplot(3, 1, k) for k in (1, 2, 3))
    for loop in ("path", "tracking"):
        name = "path following" if loop == "path" else "tracking"
        a, b = runs[loop], runs[f"{loop}_pulse"]
        ax1.semilogy(a.t, _floor(a.distance), color=COLORS[loop], lw=1, ls="--",
                     label=f"{name}, undisturbed")
        ax1.semilogy(b.t, _floor(b.distance), color=COLORS[loop], lw=1.3,
                     label=f"{name}, pulse")
        ax2.plot(a.t, a.speed_error, color=COLORS[loop], lw=1, ls="--",
                 label=f"{name}, undisturbed")
        ax2.plot(b.t, b.speed_error, color=COLORS[loop], lw=1.3, label=f"{name}, pulse")
        ax3.plot(b.t, rep["behind_twin"][loop], color=COLORS[loop], lw=1.3, ls=":",
                 label=f"{name}, pulse: behind its undisturbed run")
    b = runs["tracking_pulse"]
    ax3.plot(b.t, b.lag, color=COLORS["tracking"], lw=1.3,
             label="tracking, pulse: behind its reference point")
    ax3.plot(runs["tracking"].t, runs["tracking"].lag, color=COLORS["tracking"], lw=1, ls="--",
             label="tracking, undisturbed: behind its reference point")
    for ax in (ax1, ax2, ax3):
        ax.axvspan(t0, t1, color="0.85", zorder=0)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    for tol in st["tolerances"]:
        ax1.axhline(tol, color="0.4", lw=0.7, ls=":")
    ax1.set_ylabel("distance to the circle (m)")
    ax1.set_title(f"Table 3.1's circle: {st['pulse_force']:g} N side force during "
                  f"[{t0:g}, {t1:g}) s")
    m = np.concatenate([r.speed_error[r.t >= st["settled_from"]]
                        for r in (runs["path"], runs["tracking"], runs["path_pulse"],
                                  runs["tracking_pulse"])])
    span = max(float(np.max(np.abs(m))), 1e-3)
    ax2.set_ylim(-1.2 * span, 1.2 * span)
    ax2.set_ylabel("|v| − 3 (m/s)")
    ax3.set_ylabel("along-track lag (m)")
    lag = np.concatenate([b.lag[b.t >= st["settled_from"]]]
                         + [np.asarray(v)[runs[f"{k}_pulse"].t >= st["settled_from"]]
                            for k, v in rep["behind_twin"].items()])
    lo, hi = float(np.min(lag)), float(np.max(lag))
    pad = 0.1 * max(hi - lo, 1e-3)
    ax3.set_ylim(lo - pad, hi + pad)
    ax3.set_xlabel("t (s)")
    fig.tight_layout()
    _save(fig, path)


def plot_on_path(rep, path):
    runs, st = rep["runs"], rep["settings"]
    fig = _figure((8, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    a, b = runs["path_on_path"], runs["tracking_on_path"]
    ax.semilogy(a.t, _floor(a.distance), color=COLORS["path"], label="path following: "
                "distance to the circle")
    ax.semilogy(b.t, _floor(b.distance), color=COLORS["tracking"], label="tracking: "
                "distance to the circle")
    ax.semilogy(b.t, _floor(b.reference_distance), color=COLORS["tracking"], ls="--",
                label="tracking: distance to its reference point")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance (m)")
    ax.set_title(f"Started on the path, {st['on_path_lag_deg']:g}° behind the reference point")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def write_report(rep, out=None):
    """OUT (markdown) and figures/tracking_vs_path*.png beside it; returns the paths."""
    out = analysis_dir() / DEFAULT_NAME if out is None else Path(out)
    figs = out.parent / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    paths = [figs / FIGURES[0], figs / FIGURES[1]]
    plot_main(rep, paths[0])
    plot_on_path(rep, paths[1])
    atomic_write_text(out, markdown(rep, figures_dir="figures") + "\n")
    return [out] + paths


def report(out=None, settings=None, stream=None):
    """Run the study and write it (``se3drake report``'s step); returns the study."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    rep = study(settings, stream=stream)
    write_report(rep, out)
    return rep


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m se3drake.reports.tracking_vs_path_report",
                                 description="Regenerate the tracking-versus-path-following "
                                             "report (analysis/tracking_vs_path.md).")
    ap.add_argument("--out", default=None, help="markdown file to write "
                    "(figures go to figures/ beside it)")
    ap.add_argument("--backend", default="compiled", choices=("compiled", "diagram"))
    args = ap.parse_args(argv)
    rep = report(args.out, StudySettings(backend=args.backend))
    print(f"{COMMAND}: wrote {args.out or analysis_dir() / DEFAULT_NAME}")
    for s in rep["findings"]:
        print(f"* {s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
