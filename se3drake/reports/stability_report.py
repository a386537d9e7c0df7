"""The linearisation report of ``se3drake linearize``: the markdown and the pole map.
"""

from pathlib import Path

import numpy as np

from se3drake.reports.figure import new_figure
from se3drake.core.outputs import strict_json


def write_report(report, out_dir):
    """DIR/stability.json, DIR/stability.md and DIR/pole_map.png."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "stability.json").write_text(strict_json(report))
    tc = report["slowest_time_constant_s"]
    slow = (f"slowest time constant {tc:.3g} s" if tc is not None
            else "a mode does not decay")
    lines = [f"# Stability of `{report['scenario']}` at hover", "",
             f"Verdict: **{report['verdict']}** (spectral abscissa "
             f"{report['spectral_abscissa']:.4g} 1/s; {slow})."
             + (f" The vehicle: **{report['vehicle_verdict']}**; marginal because "
                f"{report['marginal_reason']}." if "vehicle_verdict" in report else ""), "",
             f"Linearised by Drake (`Linearize`, AutoDiffXd) in the "
             f"{report['embedding_dimension']}-dimensional embedding, reduced to the "
             f"{report['tangent_dimension']}-dimensional tangent space of the state manifold "
             f"(invariance residual {report['tangent_invariance_residual']:.1e}).", "",
             "| eigenvalue | natural freq. (rad/s) | damping | time constant (s) | lives in |",
             "|---|---|---|---|---|"]
    for m in report["modes"]:
        re, im = m["eigenvalue"]
        z = f"{re:.4f} {'+' if im >= 0 else '-'} {abs(im):.4f}j"
        tc = "—" if m["time_constant_s"] is None else f"{m['time_constant_s']:.3g}"
        dr = "—" if m["damping_ratio"] is None else f"{m['damping_ratio']:.3f}"
        lines.append(f"| {z} | {m['natural_frequency_radps']:.4f} | {dr} | {tc} | "
                     f"{', '.join(m['lives_in'])} |")
    sp = ", ".join(f"{a:.4g}{b:+.4g}j" for a, b in report["spurious_eigenvalues"]) or "none"
    lines += ["", f"Spurious (normal to the manifold, not stability information): {sp}. "
              f"Why: {report['spurious_reason']}.", "",
              (f"Design check: the {report['prediction']} predict the spectrum to within "
               f"{report['prediction_max_deviation']:.2e}." if report.get(
                   "prediction_max_deviation") is not None
               else f"Design check: {report['prediction']}."), ""]
    if report.get("removed_for_analysis"):
        lines += [f"Removed for the analysis (noise is not part of the equilibrium): "
                  f"{'; '.join(report['removed_for_analysis'])}.", ""]
    (out / "stability.md").write_text("\n".join(lines))
    _pole_map(report, out / "pole_map.png")
    return out


def _pole_map(report, path):
    fig = new_figure((7, 5), 120, layout=None)
    ax = fig.add_subplot(1, 1, 1)
    lam = np.array(report["eigenvalues"])
    spur = np.array(report["spurious_eigenvalues"]).reshape(-1, 2)
    pred = np.array(report["predicted_eigenvalues"] or []).reshape(-1, 2)
    ax.axvline(0.0, color="0.3", lw=1)
    ax.axhline(0.0, color="0.7", lw=0.8)
    if len(pred):
        ax.scatter(pred[:, 0], pred[:, 1], s=120, facecolors="none", edgecolors="tab:green",
                   label="design prediction", zorder=2)
    ax.scatter(lam[:, 0], lam[:, 1], marker="x", s=60, color="tab:blue",
               label="closed loop (tangent space)", zorder=3)
    if len(spur):
        ax.scatter(spur[:, 0], spur[:, 1], marker="s", s=30, color="tab:gray",
                   label="spurious (normal to manifold)", zorder=1)
    ax.set_xlabel("Re λ (1/s)")
    ax.set_ylabel("Im λ (rad/s)")
    ax.set_title(f"{report['scenario']}: {report['verdict']}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path)
