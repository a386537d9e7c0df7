"""What ``se3drake delay-margin`` writes: ``delay_margin.json``, ``delay_margin.md``, plots.

The study (the dict rendered here) is :func:`se3drake.studies.delay_margin.delay_margin_report`;
this module only writes it: ``DIR/delay_margin.json``, ``DIR/delay_margin.md``,
``DIR/spectral_radius.png`` and, when present in the dict, ``DIR/gain_scaling.png``
and ``DIR/simulation_check.png``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from se3drake.reports.figure import new_figure
from se3drake.core.outputs import strict_json


def write_report(rep, out_dir):
    """DIR/delay_margin.json, DIR/delay_margin.md and the PNGs; returns the Path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = ["delay_margin.json", "delay_margin.md", "spectral_radius.png"]
    _plot_radius(rep, out / "spectral_radius.png")
    if rep.get("curve"):
        _plot_curve(rep, out / "gain_scaling.png")
        files.append("gain_scaling.png")
    sim = rep.get("simulation_check") or {}
    if sim.get("runs"):
        _plot_simulation(rep, out / "simulation_check.png")
        files.append("simulation_check.png")
    rep = dict(rep, files=files)
    (out / "delay_margin.json").write_text(strict_json(rep))
    (out / "delay_margin.md").write_text(markdown(rep))
    return out


def _ms(x):
    return "—" if x is None else f"{1e3 * x:.2f} ms"


def markdown(rep):
    m = rep["margin"]
    ms = rep["max_stable_delay_s"]
    lines = [f"# Delay margin of `{rep['scenario']}`", ""]
    if ms is None:
        head = "the loop is **unstable already at zero delay** with this sample period"
    elif m["bounded_by_scan_limit"]:
        head = f"stable for every delay scanned, up to {_ms(ms)} (the scan's end)"
    else:
        head = (f"largest delay with every smaller delay stable: **{_ms(ms)}** "
                f"({m['max_stable_delay_periods']:.2f} sample periods)")
    lines += [f"Sample-and-hold on {', '.join(rep['held_channels'])}: period "
              f"h = {_ms(rep['sample_period_s'])}; {head}.", "",
              f"At the scenario's delay d = {_ms(rep['scenario_delay_s'])} (q = "
              f"{rep['delay_split']['q']}, r = {_ms(rep['delay_split']['r_s'])}): spectral "
              f"radius {rep['spectral_radius_at_scenario_delay']:.6f}, "
              f"**{'stable' if rep['stable_at_scenario_delay'] else 'unstable'}** "
              f"(augmented state of dimension {rep['augmented_dimension']}).", ""]
    if rep["neutral_eigenvalues_at_scenario_delay"]:
        lines += [f"Eigenvalues on the unit circle (neutral): "
                  f"{rep['neutral_eigenvalues_at_scenario_delay']}.", ""]
    lines += [f"At zero delay (plain zero-order hold): spectral radius "
              f"{rep['spectral_radius_at_zero_delay']:.6f}; without the hold (continuous "
              f"loop) the spectral abscissa is {rep['continuous_loop_spectral_abscissa']:.4g} 1/s.",
              ""]
    if m["restabilises"]:
        lines += ["Stability is **not monotone** in the delay here: the loop is stable "
                  "again on " + ", ".join(f"[{_ms(a)}, {_ms(b)}]"
                                          for a, b in m["restabilised_intervals"])
                  + " (grid points), after losing it at "
                  + _ms(m["first_unstable_delay_s"]) + "; the margin counts only [0, d].", ""]
    cp = rep["continuous_part"]
    lines += [f"Method: {rep['method']}. Continuous part: {cp['embedding_dimension']} states "
              f"reduced to {cp['tangent_dimension']} tangent ones (invariance residual "
              f"{cp['tangent_invariance_residual']:.1e}, input leak into normal directions "
              f"{cp['input_normal_leak']:.1e}); spurious discrete eigenvalues "
              f"{len(rep['spurious_discrete_eigenvalues'])} ({rep['spurious_reason']}).", ""]
    if cp.get("removed_for_analysis"):
        lines += [f"Removed for the analysis: {'; '.join(cp['removed_for_analysis'])}.", ""]
    lines += ["| eigenvalue at the scenario's delay | modulus |", "|---|---|"]
    for re_, im in rep["eigenvalues_at_scenario_delay"][:8]:
        lines.append(f"| {re_:.6f} {'+' if im >= 0 else '-'} {abs(im):.6f}j | "
                     f"{math.hypot(re_, im):.6f} |")
    lines.append("")
    if rep.get("curve"):
        sg = rep["scale_gains"]
        lines += [f"## Gain scaling: `{sg['field']}` (nominal {sg['nominal']})", "",
                  "| scale | largest stable delay | spectral radius at scenario delay | note |",
                  "|---|---|---|---|"]
        for row in rep["curve"]:
            rr = row.get("spectral_radius_at_scenario_delay")
            note = row.get("error", "")
            if row.get("bounded_by_scan_limit"):
                note = "stable to the scan's end"
            elif row.get("restabilises"):
                note = "stability returns at larger delays"
            lines.append(f"| {row['scale']:g} | {_ms(row['max_stable_delay_s'])} | "
                         f"{'—' if rr is None else f'{rr:.6f}'} | {note} |")
        lines.append("")
    sim = rep.get("simulation_check")
    if sim:
        lines += ["## Simulation cross-check", ""]
        if "skipped" in sim:
            lines += [f"Skipped: {sim['skipped']}.", ""]
        else:
            lines += [f"Start: {sim['start']}, of size {sim['perturbation']:g} in the "
                      f"plant's (m, m/s, rad, rad/s); deviation: {sim['deviation']}.", "",
                      "| delay | / margin | predicted radius | predicted rate (1/s) | "
                      "simulation | observed rate (1/s) | agrees |", "|---|---|---|---|---|---|---|"]
            for r in sim["runs"]:
                orate = r["observed_rate_per_s"]
                lines.append(f"| {_ms(r['delay_s'])} | {r['delay_over_margin']:g} | "
                             f"{r['predicted_spectral_radius']:.6f} | "
                             f"{r['predicted_rate_per_s']:.3g} | {r['observed']} "
                             f"({r['initial_deviation']:.2g} -> {r['final_deviation']:.2g} in "
                             f"{r['simulated_s']:.3g} s) | "
                             f"{'—' if orate is None else f'{orate:.3g}'} | "
                             f"{'yes' if r['agrees'] else 'NO'} |")
            lines.append("")
    return "\n".join(lines)


def _figure(size=(7, 4.5)):
    return new_figure(size, 120, layout=None)


def _plot_radius(rep, path):
    m = rep["margin"]
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    d = 1e3 * np.array(m["delays_s"])
    ax.plot(d, m["spectral_radius"], "-", color="tab:blue", lw=1.2, label="spectral radius")
    ax.axhline(1.0, color="0.3", lw=1)
    if rep["max_stable_delay_s"] is not None:
        ax.axvline(1e3 * rep["max_stable_delay_s"], color="tab:green", ls="--",
                   label=f"margin {1e3 * rep['max_stable_delay_s']:.2f} ms")
    ax.axvline(1e3 * rep["scenario_delay_s"], color="tab:red", ls=":",
               label=f"scenario delay {1e3 * rep['scenario_delay_s']:.2f} ms")
    ax.set_xlabel("delay d (ms)")
    ax.set_ylabel("spectral radius of the one-period map")
    ax.set_title(f"{rep['scenario']}: h = {1e3 * rep['sample_period_s']:.3g} ms")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path)


def _plot_curve(rep, path):
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    rows = [r for r in rep["curve"] if r.get("max_stable_delay_s") is not None]
    s = [r["scale"] for r in rows]
    y = [1e3 * r["max_stable_delay_s"] for r in rows]
    ax.plot(s, y, "o-", color="tab:blue", label="largest stable delay")
    ax.axhline(1e3 * rep["scenario_delay_s"], color="tab:red", ls=":",
               label="scenario delay")
    ax.axvline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel(f"scale of {rep['scale_gains']['field']}")
    ax.set_ylabel("largest stable delay (ms)")
    ax.set_title(f"{rep['scenario']}: delay margin vs gain")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path)


def _plot_simulation(rep, path):
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    for r in rep["simulation_check"]["runs"]:
        ax.semilogy(r["t"], r["deviation"],
                    label=f"d = {1e3 * r['delay_s']:.2f} ms ({r['delay_over_margin']:g} x "
                          f"margin): {r['observed']}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("deviation from hover")
    ax.set_title(f"{rep['scenario']}: the real sampled-data loop")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path)
