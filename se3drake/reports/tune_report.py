"""The files of ``se3drake tune`` (:func:`write_report`): the tuned scenario
(``tuned_scenario.yaml``: the input file with the gains replaced and a comment saying how
they were found; it runs as it is), ``cost.png`` (the cost over the evaluations),
``tune.md`` (before/after) and ``tune.json`` (last: the evaluations, the gains before and
after, the active constraints, the comparison).
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
import yaml

from se3drake.core.outputs import OutputDir, atomic_write_bytes, prepare
from se3drake.reports.figure import new_figure
from se3drake.scenarios.show import show_position_text
from se3drake.scenarios.tune import TuneSpec

#: the files the verb writes (tune.json last).
FILES = ("tuned_scenario.yaml", "cost.png", "tune.md", "tune.json")


def _f(v, nd=4) -> str:
    if v is None:
        return "–"
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(v)
    v = float(v)
    if not math.isfinite(v):
        return str(v)
    return f"{v:.{nd}g}"


# --------------------------------------------------------------------------
# The tuned scenario file
# --------------------------------------------------------------------------
def _flow(v) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(repr(float(x)) for x in v) + "]"
    return repr(float(v))


def _replace_in_text(text: str, scenario) -> Optional[str]:
    """The input text with each tuned stage's gain values replaced in place (comments and
    layout kept); None when a gain is not written in the file (then the full scenario
    is written instead)."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return None
    if not isinstance(root, yaml.MappingNode):
        return None
    edits = []
    for stage, fields in (("translational", getattr(scenario.translational,
                                                     "RUNTIME_FIELDS", ())),
                          ("tracker", ("KR", "KOmega", "KQ", "a"))):
        node = next((v for k, v in root.value if k.value == stage), None)
        if node is None or not isinstance(node, yaml.MappingNode):
            return None
        law = getattr(scenario, stage)
        given = {k.value: v for k, v in node.value}
        for f in fields:
            if not hasattr(law, f):
                continue
            if f not in given:
                return None
            v = given[f]
            edits.append((v.start_mark.index, v.end_mark.index, _flow(getattr(law, f))))
    for lo, hi, new in sorted(edits, reverse=True):
        text = text[:lo] + new + text[hi:]
    return text


def tuned_text(result: Dict[str, Any], source_text: Optional[str], spec: TuneSpec) -> str:
    """The tuned scenario file (module doc)."""
    sc = result["tuned_scenario"]
    head = [
        f"# Gains tuned by `se3drake tune` from {result.get('source') or sc.name}: "
        f"{result['solver']}",
        f"# minimising the mean cost over {result['runs']} runs of {result['duration_s']:g} s "
        f"(the scenario's start and {result['runs'] - 1} random attitudes, seed "
        f"{spec.seed}{', robustness ranges drawn' if spec.robustness else ''}),",
        "# weights " + ", ".join(f"{k} {v:g}" for k, v in result["weights"].items())
        + f"; gradient: {result['integrator']}.",
        f"# Cost {_f(result['cost_before'])} -> {_f(result['cost_after'])} "
        f"(evaluation {result['chosen_evaluation']} of {len(result['evaluations'])}, "
        f"status {result['status']}); every law's check() holds (verified: the laws "
        "constructed with these gains).",
        "# Free gains before -> after: " + "; ".join(
            f"{k} {_f(result['gains_before'][k])} -> {_f(v)}"
            for k, v in result["gains_after"].items()),
    ]
    body = _replace_in_text(source_text, sc) if source_text else None
    if body is None:
        body = show_position_text(sc, getattr(sc, "_robustness", None))
    return "\n".join(head) + "\n" + body


# --------------------------------------------------------------------------
# tune.md and cost.png
# --------------------------------------------------------------------------
def plot_cost(result: Dict[str, Any], path) -> Path:
    ev = result["evaluations"]
    fig = new_figure((6.4, 3.4), 110)
    ax = fig.add_subplot(1, 1, 1)
    k = [r["evaluation"] for r in ev if r["cost"] is not None]
    c = [r["cost"] for r in ev if r["cost"] is not None]
    best, b = [], math.inf
    for r in ev:
        if r["feasible"] and r["cost"] is not None:
            b = min(b, r["cost"])
        best.append(b)
    ax.semilogy(k, c, "o", ms=3, color="0.55", label="cost of the evaluation")
    ax.semilogy([r["evaluation"] for r in ev], best, "-", color="C0",
                label="best feasible so far")
    ax.set_xlabel("evaluation of the cost (SNOPT)")
    ax.set_ylabel("mean cost over the tuning runs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def _eig_text(eigs, n=6) -> str:
    if not eigs:
        return "–"
    z = sorted((complex(a, b) for a, b in eigs), key=lambda w: -w.real)
    out = []
    for w in z:
        tiny = abs(w.imag) <= 1e-6 * max(1.0, abs(w.real))
        if w.imag < 0 and not tiny:
            continue
        out.append(f"{w.real:.3g}" + ("" if tiny else f" ± {abs(w.imag):.3g}j"))
    return ", ".join(out[:n]) + (" …" if len(out) > n else "")


def markdown(result: Dict[str, Any], heading: str = "#") -> List[str]:
    """The lines of ``tune.md`` (also a section of the report of record)."""
    name = result["scenario"]
    lines = [f"{heading} Tuning `{name}`", ""]
    lines += [f"{result['solver']}, gradient from `{result['integrator']}`; {result['runs']} "
              f"tuning runs of {result['duration_s']:g} s and {result['held_out_runs']} "
              f"held-out runs (random attitudes the tuner did not see). Status: "
              f"**{result['status']}** ({result.get('solver_message') or ''}); "
              f"{len(result['evaluations'])} evaluations, wall time "
              f"{result['wall_s']:.1f} s (building {result['build_s']:.1f} s).", ""]
    if result.get("gains_after") is None:
        lines += ["No evaluated point passed every check: nothing is returned.", ""]
    lines += ["| gain | before | after |", "|---|---|---|"]
    for k, v in result["gains_before"].items():
        after = (result.get("gains_after") or {}).get(k)
        lines.append(f"| `{k}` | {_f(v)} | {_f(after)} |")
    lines.append("")
    comp = result.get("comparison") or {}
    if comp:
        lines += ["| | before | after |", "|---|---|---|"]
        rows = [("mean cost, tuning runs", "tuning_runs", "mean_cost"),
                ("mean cost, held-out runs", "held_out_runs", "mean_cost"),
                ("held-out runs settled (0.05 m)", "held_out_runs", "settled"),
                ("mean settling time, held-out (s)", "held_out_runs", "mean_settling_time_s"),
                ("largest settling time, held-out (s)", "held_out_runs", "max_settling_time_s"),
                ("largest error, held-out (m)", "held_out_runs", "largest_error_m"),
                ("largest overshoot, held-out (m: past the target along the initial "
                 "error)", "held_out_runs", "largest_overshoot_m"),
                ("mean control effort ∫(u1−mg)²+|τ|², held-out", "held_out_runs",
                 "mean_effort"),
                ("largest thrust, held-out (N)", "held_out_runs", "max_thrust_N"),
                ("largest torque, held-out (N m)", "held_out_runs", "max_torque_Nm")]
        for label, group, key in rows:
            b = (comp["before"].get(group) or {}).get(key)
            a = (comp["after"].get(group) or {}).get(key)
            lines.append(f"| {label} | {_f(b)} | {_f(a)} |")
        lines.append(f"| spectral abscissa on the manifold (1/s) | "
                     f"{_f(comp['before'].get('spectral_abscissa'))} | "
                     f"{_f(comp['after'].get('spectral_abscissa'))} |")
        lines.append(f"| verdict (`linearize`) | {comp['before'].get('verdict')} | "
                     f"{comp['after'].get('verdict')} |")
        if "delay_margin_s" in comp["before"]:
            lines.append(f"| delay margin (s) | {_f(comp['before']['delay_margin_s'])} | "
                         f"{_f(comp['after']['delay_margin_s'])} |")
        lines.append("")
        for label in ("before", "after"):
            lines.append(f"Manifold eigenvalues {label} (slowest first): "
                         f"{_eig_text(comp[label].get('eigenvalues'))}.")
        lines.append("")
    act = result.get("active_constraints") or []
    lines += ["Active constraints at the tuned point: "
              + ("; ".join(act) if act else "none") + ".", ""]
    for r in result.get("refused") or []:
        lines.append(f"Refused evaluation {r['evaluation']}: {'; '.join(r['violations'])}.")
    if result.get("refused"):
        lines.append("")
    return lines


def json_data(result: Dict[str, Any]) -> Dict[str, Any]:
    """``tune.json``'s dict (the result without the scenario object)."""
    data = {k: v for k, v in result.items() if k != "tuned_scenario"}
    data["cost_per_evaluation"] = [r["cost"] for r in result["evaluations"]]
    return data


def write_report(result: Dict[str, Any], out_dir, spec: TuneSpec,
                 source_text: Optional[str] = None, force: bool = False) -> Dict[str, Path]:
    """Write the verb's files (module doc) to ``out_dir`` (a folder, prepared now, or a
    prepared :class:`~se3drake.core.outputs.OutputDir`), ``tune.json`` last."""
    out = out_dir if isinstance(out_dir, OutputDir) else prepare(out_dir, force=force,
                                                                 verb="tune")
    paths: Dict[str, Path] = {}
    try:
        if result.get("tuned_scenario") is not None:
            out.write_text("tuned_scenario.yaml", tuned_text(result, source_text, spec))
            paths["yaml"] = out.path / "tuned_scenario.yaml"
        plot_cost(result, out.path_for("cost.png"))
        paths["png"] = out.path / "cost.png"
        out.write_text("tune.md", "\n".join(markdown(result) + ["![cost over the evaluations]"
                                                                "(cost.png)", ""]))
        paths["md"] = out.path / "tune.md"
        paths["json"] = out.path / "tune.json"
        out.commit_summary("tune.json", json_data(result), indent=1)
    finally:
        out.discard()
    return paths
