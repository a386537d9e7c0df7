"""Markdown and figures of the formation analyses: the delay-margin report and plot and the
Monte Carlo summary of a formation.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from se3drake.reports.figure import new_figure
from se3drake.core.outputs import strict_json


def write_delay_report(rep, out_dir):
    """DIR/delay_margin.json, DIR/delay_margin.md, DIR/spectral_radius.png and (with the
    check) DIR/simulation_check.png."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = ["delay_margin.json", "delay_margin.md", "spectral_radius.png"]
    plot_delay(rep, out / "spectral_radius.png", out / "simulation_check.png")
    if rep.get("simulation_check"):
        files.append("simulation_check.png")
    (out / "delay_margin.md").write_text(delay_markdown(rep))
    slim = copy.deepcopy(rep)
    for r in (slim.get("simulation_check") or {}).get("runs", []):
        r.pop("t", None)
        r.pop("deviation", None)
    slim["files"] = files
    (out / "delay_margin.json").write_text(strict_json(slim))
    return out


def delay_markdown(rep):
    ms = rep["max_stable_delay_s"]
    m = rep["margin"]
    lines = [f"# Link delay margin of `{rep['scenario']}`", "",
             f"Sample period h = {1e3 * rep['sample_period_s']:g} ms on every link; the file's "
             f"delay {1e3 * rep['scenario_delay_s']:g} ms: "
             f"{'stable' if rep['stable_at_scenario_delay'] else 'unstable'} (spectral radius "
             f"{rep['spectral_radius_at_scenario_delay']:.6f}).", "",
             ("Largest stable link delay: **unstable at zero delay**" if ms is None else
              f"Largest stable link delay: **{1e3 * ms:.2f} ms** ({ms / rep['sample_period_s']:.2f} "
              "periods)" + (" (the scan's limit)" if m["bounded_by_scan_limit"] else "")
              + (f"; first unstable {1e3 * m['first_unstable_delay_s']:.2f} ms" if
                 m["first_unstable_delay_s"] is not None else "") + "."), "",
             f"Method: {rep['method']}.", ""] + ([f"Note: {rep['note']}.", ""]
                                                  if rep.get("note") else [])
    sim = rep.get("simulation_check")
    if sim:
        lines += ["Simulation cross-check (the real nonlinear formation with the holds in "
                  "place):", "", "| delay / margin | delay (ms) | predicted | rho | observed "
                  "| fitted rate (1/s) | agrees |", "|---|---|---|---|---|---|---|"]
        for r in sim["runs"]:
            fr = "—" if r["observed_rate_per_s"] is None else f"{r['observed_rate_per_s']:.3f}"
            lines.append(f"| {r['delay_over_margin']:g} | {1e3 * r['delay_s']:.1f} | "
                         f"{'stable' if r['predicted_stable'] else 'unstable'} | "
                         f"{r['predicted_spectral_radius']:.5f} | {r['observed']} | {fr} | "
                         f"{'yes' if r['agrees'] else 'NO'} |")
        lines += ["", f"Start: {sim['start']}.", ""]
    return "\n".join(lines)


def plot_delay(rep, path, sim_path=None):
    fig = new_figure((6.5, 4.0), 110)
    ax = fig.add_subplot(1, 1, 1)
    m = rep["margin"]
    d = 1e3 * np.array(m["delays_s"])
    ax.plot(d, m["spectral_radius"], ".-", ms=3, lw=0.8)
    ax.axhline(1.0, color="0.4", lw=0.8)
    if rep["max_stable_delay_s"] is not None:
        ax.axvline(1e3 * rep["max_stable_delay_s"], color="tab:red", ls="--", lw=0.8,
                   label=f"margin {1e3 * rep['max_stable_delay_s']:.1f} ms")
    ax.axvline(1e3 * rep["scenario_delay_s"], color="tab:green", ls=":", lw=1.0,
               label="file's delay")
    ax.set_xlabel("link delay (ms)")
    ax.set_ylabel("spectral radius of the one-period map")
    ax.set_title(f"{rep['scenario']}: h = {1e3 * rep['sample_period_s']:g} ms", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.savefig(path)
    sim = rep.get("simulation_check")
    if sim and sim_path is not None:
        fig = new_figure((6.5, 4.0), 110)
        ax = fig.add_subplot(1, 1, 1)
        for r in sim["runs"]:
            ax.semilogy(r["t"], np.maximum(r["deviation"], 1e-12),
                        label=f"{r['delay_over_margin']:g} x margin "
                              f"({1e3 * r['delay_s']:.0f} ms): {r['observed']}")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("deviation from hover")
        ax.set_title(f"{rep['scenario']}: simulation cross-check", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        fig.savefig(sim_path)


def mc_markdown(rep):
    lo, hi = rep["wilson_95"]
    lines = [f"# Monte Carlo: `{rep['scenario']}` from random attitudes", "",
             f"{rep['converged']} of {rep['samples']} samples converged to the formation "
             f"(final formation error < {rep['tolerance_m']:g} m after {rep['duration_s']:g} s;"
             f" 95 % Wilson interval [{lo:.3f}, {hi:.3f}]); seed {rep['seed']}.", "",
             f"Drawn: {rep['drawn']}.", "",
             f"Largest final formation error {rep['max_final_formation_error_m']:.3g} m, "
             f"median {rep['median_final_formation_error_m']:.3g} m.", ""]
    if rep["failures"]:
        lines += ["Failures (replay: put the quaternions in the file's initial states):", ""]
        for r in rep["failures"][:20]:
            lines.append(f"- sample {r['index']}: {r['status']}, error "
                         f"{r['final_formation_error_m']}, quaternions {r['quaternions']}")
    return "\n".join(lines) + "\n"
