"""The robustness study's reports: a run's files, and ``analysis/robustness.md``.

    python -m se3drake.reports.robustness_record --record [--out analysis/robustness.md]
        [--workers 2]

:func:`write_report` writes one run of :func:`se3drake.studies.robustness.run_robustness`
(what ``se3drake robustness`` writes): ``robustness.json`` (strict JSON, last),
``robustness.md``, ``success.png`` (final error against each varied parameter,
coloured by converged), ``envelope.png`` (distance to the target over time: the
10-90 % band, the median and the extremes over the samples) and one replay file per
failed sample, ``failures/sample_*.yaml`` (the sample's own scenario), all through an
:class:`~se3drake.core.outputs.OutputDir` as the Monte Carlo's files are.

:func:`report` (``--record``; ``se3drake report`` calls it) answers, for the thesis's
rotation-matrix loop and the quadrotor with rotor dynamics, each with the nested
saturation (5.1) and with the saturated PD of the same linear poles: at which wind
speed and at which mass error does convergence to a 0.5 m ball first fail?  One
1-D sweep per parameter (:func:`se3drake.studies.robustness_sweep.sweep`), compared with the
steady-state predictions of the saturated laws
(:func:`se3drake.studies.robustness_predictions.steady_offset`), written to ``analysis/robustness.md``
with ``analysis/figures/robustness_wind.png`` and ``robustness_mass.png``.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any, Dict, List

import numpy as np

from se3drake.reports.figure import new_figure
from se3drake.core.outputs import OutputDir, atomic_write_bytes, prepare
from se3drake.reports.montecarlo_report import write_failures
from se3drake.scenarios.robustness import UNITS, RobustnessSpec
from se3drake.scenarios.tracking import Scenario
from se3drake.studies.montecarlo import REPLAYS
from se3drake.studies.robustness import parameter_value, setup_for


#: the report of record, under :func:`se3drake.core.files.analysis_dir`.
DEFAULT_NAME = "robustness.md"


FIGURES = ("robustness_wind.png", "robustness_mass.png")



def bracket_text(ch, nd=3) -> str:
    """A threshold chain's bracket as the records print it: ``converged up to –
    first failure``, or why there is none."""
    if ch["status"] == "bracketed":
        return f"{ch['converged_up_to']:.{nd}f} – {ch['first_failure']:.{nd}f}"
    if ch["status"] == "fails at nominal":
        return "fails at nominal"
    return f"no failure up to {ch['converged_up_to']:.{nd}f}"

def _fmt(v, nd=3):
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(v)
    v = float(v)
    if not math.isfinite(v):
        return "∞" if v > 0 else "–"
    if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
        return f"{v:.2e}"
    return f"{v:.{nd}f}"


def _params_text(p: Dict[str, Any]) -> str:
    parts = []
    for k, v in p.items():
        if isinstance(v, list):
            parts.append(f"{k} = (" + ", ".join(f"{x:.4g}" for x in v) + ")")
        elif isinstance(v, float):
            parts.append(f"{k} = {v:.4g}")
        else:
            parts.append(f"{k} = {v}")
    return ", ".join(parts) or "nominal"


def _figure(size):
    return new_figure(size, 110)


def _save(fig, path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())
    return path


# --------------------------------------------------------------------------
# One run: robustness.json, robustness.md, plots, replay files
# --------------------------------------------------------------------------
def plot_success(summary: Dict[str, Any], path) -> Path:
    """Final distance to the target against each varied parameter (log scale), green
    converged, red not, the tolerance dashed."""
    res = summary["results"]
    names = list(summary["varied"]) or ["index"]
    cols = min(3, len(names))
    rows = math.ceil(len(names) / cols)
    fig = _figure((4.2 * cols, 3.4 * rows))
    tol = summary["tolerance_m"]
    for i, name in enumerate(names):
        ax = fig.add_subplot(rows, cols, i + 1)
        for ok, colour, lab in ((True, "tab:green", "converged"),
                                (False, "tab:red", "not converged")):
            sel = [r for r in res if r["converged"] == ok]
            if not sel:
                continue
            x = [r["index"] if name == "index" else
                 parameter_value(name, r["parameters"].get(name)) for r in sel]
            y = [max(r["final_position_error_m"], 1e-6) for r in sel]
            ax.scatter(x, y, s=12, color=colour, alpha=0.75, label=f"{lab} ({len(sel)})")
        ax.axhline(tol, color="0.3", lw=0.9, ls="--", label=f"tolerance {tol:g} m")
        ax.set_yscale("log")
        xl = ("sample" if name == "index" else
              f"|{name}| ({UNITS[name]})" if name == "gyro_bias" else
              f"{name} ({UNITS[name]})")
        ax.set_xlabel(xl, fontsize=9)
        ax.set_ylabel("final ‖x − xbar‖ (m)", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{summary['scenario']}: {summary['converged']}/{summary['samples']} "
                 f"converged (within {tol:g} m after {summary['duration_s']:g} s)",
                 fontsize=10)
    return _save(fig, path)


def plot_envelope(summary: Dict[str, Any], path) -> Path:
    """Distance to the target over time over the samples: 10-90 % band, median,
    min and max (log scale), the tolerance dashed."""
    env = summary["envelope"]
    fig = _figure((7.5, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    t = np.asarray(env["t"], dtype=float)
    if env.get("samples"):
        def arr(k):
            return np.maximum(np.array([np.nan if v is None else v for v in env[k]],
                                       dtype=float), 1e-6)
        ax.fill_between(t, arr("p10"), arr("p90"), color="tab:blue", alpha=0.25,
                        label="10–90 % of the samples")
        ax.plot(t, arr("p50"), color="tab:blue", lw=1.5, label="median")
        ax.plot(t, arr("max"), color="tab:red", lw=1.0, label="max")
        ax.plot(t, arr("min"), color="tab:green", lw=1.0, label="min")
    ax.axhline(summary["tolerance_m"], color="0.3", lw=0.9, ls="--",
               label=f"tolerance {summary['tolerance_m']:g} m")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("‖x − xbar‖ (m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{summary['scenario']}: distance to the target, "
                 f"{env.get('samples', 0)} samples", fontsize=10)
    return _save(fig, path)


def _pct_row(name, d, unit):
    return (f"| {name} ({unit}) | {d['n']} | {_fmt(d['min'])} | {_fmt(d['p10'])} | "
            f"{_fmt(d['median'])} | {_fmt(d['p90'])} | {_fmt(d['max'])} |")


def summary_markdown(r: Dict[str, Any], heading="#") -> List[str]:
    """Markdown lines of one robustness run."""
    frac = r["converged_fraction"]
    lines = [f"{heading} Robustness: `{r['scenario']}`", ""]
    if r["status"] != "completed":
        lines += [f"**Status: {r['status']}** ({r.get('status_reason') or ''}): "
                  f"{r['samples']} of {r['requested_samples']} samples finished; the "
                  "figures below are over the finished samples only.", ""]
    settle = (f" and inside it from t = {r['settle_by_s']:g} s on"
              if r.get("settle_by_s") is not None else "")
    lines += [f"{r['samples']} samples (seed {r['seed']}) from {r['initial_state']}, "
              f"{r['duration_s']:g} s each, `{r['backend']}` backend, `{r['integrator']}` "
              f"at accuracy {r['accuracy']:g}. Converged: ran the whole duration (never "
              "raised, diverged or ran out of its wall-clock budget) and the final "
              f"‖x − xbar‖ < {r['tolerance_m']:g} m{settle}.", ""]
    if r["varied"]:
        lines += ["| parameter | uniform range | unit |", "|---|---|---|"]
        for k, (lo, hi) in r["varied"].items():
            extra = " (each body axis)" if k == "gyro_bias" else ""
            lines.append(f"| `{k}` | [{lo:g}, {hi:g}]{extra} | {UNITS[k]} |")
        lines.append("")
    else:
        lines += ["No parameter is varied: every sample is the nominal loop.", ""]
    nm = r["nominal_controller_model"]
    diag = ", ".join(f"{nm['inertia'][i][i]:g}" for i in range(3))
    lines.append(f"The controller keeps the nominal model (mass {nm['mass']:g} kg, inertia "
                 f"diag ({diag}) kg m², gravity {nm['gravity']:g} m/s²); the scales act on "
                 "the plant.")
    if r.get("drag"):
        d = r["drag"]
        src = ("the scenario's drag" if d["source"] == "scenario" else
               "the default rotor drag of the robustness spec (the scenario has no drag)")
        lines.append(f"Drag: {src}, rotor_drag = ({', '.join(f'{x:g}' for x in d['rotor_drag'])}) "
                     "N s/m per body axis" + (", thrust-scaled" if d["thrust_scaled"] else "")
                     + (f", body area {d['area']:g} m²" if d["area"] else "") + ".")
    if r.get("wind_model"):
        az = ("drawn per sample" if "wind_direction_deg" in r["varied"]
              else "toward azimuth 0° (+x)")
        lines.append(f"Wind: `!{r['wind_model']}`, direction {az}.")
    lines += ["",
              f"* **converged: {r['converged']} / {r['samples']} "
              f"({'–' if frac is None else f'{100 * frac:.1f}'} %)**; raised: {r['raised']}; "
              f"diverged: {r['diverged']}; over the wall-clock budget: {r['budget_exceeded']}; "
              f"failures: {len(r['failures'])}"
              + (" (replay files in `failures/`)" if r["failures"] else ""),
              f"* wall time {r['wall_time_s']:.1f} s with {r['executor']} ({r['workers']} "
              f"worker{'s' if r['workers'] != 1 else ''}): "
              f"{_fmt(r['simulations_per_minute'], 1)} simulations per minute; loops built: "
              f"{r['diagrams_built']} (median build {_fmt(r['sample_build_s']['median'], 2)} s, "
              f"median run {_fmt(r['sample_wall_s']['median'], 2)} s per sample)", "",
              "| quantity | n | min | p10 | median | p90 | max |", "|---|---|---|---|---|---|---|",
              _pct_row("final ‖x − xbar‖", r["final_error_m"], "m"),
              _pct_row("max ‖x − xbar‖ over the run", r["max_error_m"], "m"),
              _pct_row(f"settling into {r['tolerance_m']:g} m, converged",
                       r["settling_time_s"], "s"), ""]
    if r["by_parameter"]:
        lines += ["Convergence by parameter (bins of each range; `gyro_bias` by its norm):", "",
                  "| parameter | bin | samples | converged | fraction |", "|---|---|---|---|---|"]
        for k, rows in r["by_parameter"].items():
            for b in rows:
                lines.append(f"| `{k}` | [{b['from']:.4g}, {b['to']:.4g}] | {b['samples']} | "
                             f"{b['converged']} | {_fmt(b['converged_fraction'], 2)} |")
        lines.append("")
    lines += ["![success](success.png)", "", "![envelope](envelope.png)", ""]
    if r["worst"]:
        lines += ["Worst samples (not converged first, then by final error):", "",
                  "| sample | converged | status | final error (m) | max error (m) | "
                  "settling (s) | parameters | replay |", "|---|---|---|---|---|---|---|---|"]
        for w in r["worst"]:
            lines.append(f"| {w['index']} | {_fmt(w['converged'])} | {w['status']} | "
                         f"{_fmt(w['final_error_m'])} | {_fmt(w['max_error_m'])} | "
                         f"{_fmt(w['settling_time_s'], 2)} | {_params_text(w['parameters'])} | "
                         + (f"`{w['replay']}`" if w["replay"] else "–") + " |")
        lines.append("")
    if r["failures"]:
        lines += ["Failures:", ""]
        for f in r["failures"][:20]:
            lines.append(f"* sample {f['index']} ({_params_text(f.get('parameters', {}))}): "
                         f"{f['reason']} (`{f['replay']}`)")
        if len(r["failures"]) > 20:
            lines.append(f"* ... {len(r['failures']) - 20} more in `robustness.json`")
        lines.append("")
    return lines


def write_report(summary: Dict[str, Any], out_dir, scenario: Scenario, spec: RobustnessSpec,
                 force: bool = False) -> Dict[str, Any]:
    """Write robustness.json (last), robustness.md, success.png, envelope.png and
    failures/*.yaml to ``out_dir`` (a folder, prepared now, or a prepared
    :class:`~se3drake.core.outputs.OutputDir`).  Returns the final paths."""
    out = out_dir if isinstance(out_dir, OutputDir) else prepare(
        out_dir, force=force, verb="robustness", claims=(REPLAYS,))
    try:
        paths: Dict[str, Any] = {"failures": write_failures(
            summary, out, scenario, setup=setup_for(summary, scenario, spec))}
        plot_success(summary, out.path_for("success.png"))
        plot_envelope(summary, out.path_for("envelope.png"))
        paths["success_png"] = out.path / "success.png"
        paths["envelope_png"] = out.path / "envelope.png"
        out.write_text("robustness.md", "\n".join(summary_markdown(summary)))
        paths["md"] = out.path / "robustness.md"
        paths["json"] = out.path / "robustness.json"
        out.commit_summary("robustness.json", dict(summary), indent=1)
    finally:
        out.discard()
    return paths
