"""The markdown and figures of the robustness record (analysis/robustness.md) written from
the data of studies.robustness_record; ``python -m se3drake.reports.robustness_record
--record`` regenerates it.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any, Dict, List

import numpy as np

from se3drake.core.outputs import atomic_write_text, strict_json
from se3drake.core.files import analysis_dir
from se3drake.reports.robustness_integral import (
    PRICE_FIGURE,
    integral_every_run,
    integral_sections,
    plot_price,
)
from se3drake.reports.robustness_report import (DEFAULT_NAME, FIGURES, _figure, _save,
                                              bracket_text as _bracket)
from se3drake.studies.robustness_predictions import corrected_offset, steady_offset
from se3drake.studies.robustness_record import _law_of, _scenario_of, record_study


def _agreement(ch, value) -> str:
    """Where a predicted value lies against a chain's bracket."""
    if ch["status"] != "bracketed":
        return "–"
    lo, hi = sorted((ch["converged_up_to"], ch["first_failure"]))
    if lo <= value <= hi:
        return "inside"
    off = min(abs(value - lo), abs(value - hi))
    res = ch["resolution"]
    return (f"{off:.2g} outside (within the resolution {res:g})" if off <= res
            else f"{off:.2g} outside")


def _groups(loops):
    out: Dict[str, List[Dict[str, Any]]] = {}
    for e in loops:
        out.setdefault(e["label"].split(",")[0], []).append(e)
    return out


def _span(values, nd, scale=1.0):
    lo, hi = min(values) * scale, max(values) * scale
    return f"{lo:.{nd}f}" if f"{lo:.{nd}f}" == f"{hi:.{nd}f}" else f"{lo:.{nd}f}–{hi:.{nd}f}"


def _in_words(loops, tol, drag) -> str:
    """One sentence with the measured first failures, per vehicle."""
    parts = []
    for name, es in _groups(loops).items():
        w = [e["sweep"]["chains"]["wind"]["first_failure"] for e in es]
        up = [e["sweep"]["chains"]["mass_up"]["first_failure"] for e in es]
        dn = [e["sweep"]["chains"]["mass_down"]["first_failure"] for e in es]
        if any(v is None for v in w + up + dn):
            continue
        parts.append(f"the {name} loops first fail at a wind of {_span(w, 2)} m/s, at a "
                     f"mass {_span([u - 1 for u in up], 1, 100)} % heavier or "
                     f"{_span([1 - v for v in dn], 1, 100)} % lighter than the controller "
                     "believes")
    if not parts:
        return ""
    return (f"In words (first failures, {tol:g} m ball, rotor drag {drag:g} N s/m): "
            + "; ".join(parts) + ".")


def _static_ratio(loops) -> str:
    bits = []
    for e in loops:
        c = e["sweep"]["chains"]["wind"]
        if c["threshold"] is None:
            continue
        bits.append(f"{e['label']} ×{e['predictions']['wind_ball'] / c['threshold']:.2f}")
    return ("The static prediction overestimates the wind the loops take (static prediction "
            "over the measured bracket's midpoint: " + ", ".join(bits) + ").")


def _tilt_note(loops, drag) -> str:
    for e in loops:
        for h in e.get("holding", []):
            F = drag * h["wind_speed"]
            mg = e["predictions"]["mass"] * e["predictions"]["gravity"]
            th = math.atan2(F, mg)
            return (f"At {h['wind_speed']:.2f} m/s, {e['label']} tilts by about "
                    f"{math.degrees(th):.0f}°, so the rotor drag R D Rᵀ w along x is about "
                    f"{100 * (1 - math.cos(th) ** 2):.0f} % below d w, which the "
                    "predictions leave out.")
    return ""


def _gain_note(loops) -> str:
    """The trackers' gains and the resulting kappa, per vehicle (from the data)."""
    parts = []
    for name, es in _groups(loops).items():
        tk = es[0]["predictions"]["tracker"]
        ks = [e["predictions"]["kappa"] for e in es if e["predictions"]["kappa"] is not None]
        if tk["KR"] is None or not ks:
            continue
        parts.append(f"the {name} loops' tracker has K_R = {tk['KR']:g}, K_Ω = "
                     f"{tk['KOmega']:g}, so κ = {_span(ks, 2)}")
    return ("The ratio K_Ω/K_R sets the bias: " + "; ".join(parts) + "."
            if parts else "")


def _holding_note(loops) -> str:
    """A sentence when the attitude bias, not M1, sets how much wind a loop holds."""
    hit = [e["label"] for e in loops for h in e.get("holding", [])
           if math.isfinite(h["predicted_offset_m"])
           and not math.isfinite(h["predicted_offset_with_bias_m"])
           and h["final_speed_mps"] > 1e-2]
    if not hit:
        return ""
    return ("\nFor " + ", ".join(sorted(set(hit))) + " the static prediction holds the wind "
            "below the M1 limit but the one with the attitude bias does not, and the run "
            "drifts: there the attitude bias, not the inner level, sets the largest wind "
            "the loop holds.")


def _offset(v):
    return "∞" if v is None or not math.isfinite(v) else f"{v:.2f} m"


def _km(v, nd=2):
    return "–" if v is None or not math.isfinite(v) else f"{v:.{nd}f}"


def record_markdown(study: Dict[str, Any], figures_dir="figures") -> str:
    """``analysis/robustness.md`` from :func:`record_study`'s dict."""
    st = study["settings"]
    T, tol, d = st["duration_s"], st["tolerance_m"], st["rotor_drag"]
    loops = study["loops"]
    mass_checks = [_agreement(e["sweep"]["chains"][k], e["predictions"][p])
                   for e in loops for k, p in (("mass_up", "mass_up"),
                                               ("mass_down", "mass_down"))]
    n_mass_inside = sum(a == "inside" for a in mass_checks)
    lines = [
        "# Robustness to wind and mass error, measured", "",
        f"Regenerate with **`{study['command']}`** (also a step of `se3drake report`; "
        f"{study['total_wall_time_s'] / 60:.1f} min here with {study['workers']} workers on "
        f"{study['cpu_count']} CPUs, {study['runs']} simulations). Every measured number "
        "below comes from that run; the predictions are computed from the loops' gains.", "",
        "Chapter 7 of the thesis leaves robustness to disturbances, drag and parametric "
        "uncertainty open. For four loops, each with a 1-D sweep per parameter: at which "
        "mean wind speed, and at which mass error, does convergence to a "
        f"**{tol:g} m ball** first fail?", "",
        "Loops (within a pair only the translational stage differs; the saturated PD has "
        "the linear poles of the nested saturation: (5.1) linearised is "
        "e'' = −K1 e − (K2 + K1/K2) e', so kx = K1 = 1 and kv = K2 + K1/K2 = 2, a double "
        "pole at −1 per axis for both laws; its level M is the nested saturation's outer "
        "level M2):", ""]
    for e in loops:
        tk = e["predictions"]["tracker"]
        lines.append(f"* **{e['label']}**: [`{e['file']}`](../{e['file']}), {e['law']}; "
                     f"tracker (5.3) K_R = {tk['KR']:g}, K_Ω = {tk['KOmega']:g}")
    lines += [
        "", "**Method** (`se3drake.studies.robustness_sweep.sweep`, on the Monte Carlo's machinery through "
        "`se3drake.studies.robustness.run_robustness`). Each run starts from the file's initial "
        "state (rotation loop: upside down at rest at (1, 1, 1) m, target 0; quadrotor: "
        "upright at rest at (1.5, −1, 0) m, target (0, 0, −1) m, rotors at the plant's "
        f"hover speed) and lasts {T:g} s (compiled backend, the file's integrator); it "
        f"**converges** if it ran the whole {T:g} s and ends within {tol:g} m of the "
        "target. The plant is perturbed; the controller keeps the nominal model "
        "(`controller_model` = the files' mass 2 kg, inertia, gravity). **Wind**: "
        "`!ConstantWind` along +x through linear rotor drag "
        f"`rotor_drag: [{d[0]:g}, {d[1]:g}, {d[2]:g}]` N s/m (per body axis; neither file "
        f"has a drag), at hover the constant force F = d w = {d[0]:g} w N. **Mass**: the "
        "plant's mass is s times the controller's. **Search**: round 0 runs the nominal "
        f"loop, the end of the range and {st['points']} values evenly inside; each later "
        f"round runs {st['points']} values evenly inside the bracket (the largest converged "
        "value below the first failure, the first failure), until the bracket is at most "
        f"{st['wind_resolution']:g} m/s (wind in [0, {st['wind_max']:g}] m/s) or "
        f"{st['mass_resolution']:g} (s in 1 ± [0, {st['mass_max_delta']:g}]). A failure "
        "between two converged grid values, narrower than the grid, would be missed (the "
        "final errors listed at the end grow monotonically with each parameter).", "",
        "## Results", "",
        "| loop | wind (m/s): converged up to – first failure | predicted: static / with "
        "the attitude bias | heavier (s): converged up to – first failure | predicted | "
        "lighter (s): converged down to – first failure | predicted | runs |",
        "|---|---|---|---|---|---|---|---|"]
    for e in loops:
        c, p = e["sweep"]["chains"], e["predictions"]
        lines.append(
            f"| {e['label']} | **{_bracket(c['wind'], 3)}** | {p['wind_ball']:.3f} / "
            f"**{p['wind_ball_corrected']:.3f}** | **{_bracket(c['mass_up'], 4)}** | "
            f"{p['mass_up']:.4f} | **{_bracket(c['mass_down'], 4)}** | {p['mass_down']:.4f} | "
            f"{e['sweep']['runs']} |")
    lines += [
        "", _in_words(loops, tol, d[0]), "",
        "**Why so small: no integral action.** At rest the translational stage must "
        "supply the constant force, per axis m_c σ2(σ1(K1 e)) = F for (5.1) and "
        "m_c M tanh(kx e/M) = F for the saturated PD (`se3drake.studies.robustness_predictions.steady_offset`), "
        "so every constant force leaves the offset e = (M1/K1) atanh((M2/M1) "
        "atanh(F/(m_c M2))), resp. e = (M/kx) atanh(F/(m_c M)): about F/(m_c K1) while the "
        "saturations are linear. The 0.5 m ball is left at F = m_c M2 tanh((M1/M2) "
        "tanh(K1 · 0.5/M1)), resp. m_c M tanh(kx · 0.5/M), about 1 N for m_c = 2 kg and "
        "K1 = kx = 1. Mass: vertically F = (m − m_c) g, so s = 1 ± F/(m_c g); wind: "
        "F = d w (the static column).", "",
        "## The mass error: the static prediction holds", "",
        f"{n_mass_inside} of the {len(mass_checks)} predicted mass thresholds lie inside "
        "their measured brackets (" + ", ".join(
            f"{e['label']}: {_agreement(e['sweep']['chains']['mass_up'], e['predictions']['mass_up'])}"
            f" / {_agreement(e['sweep']['chains']['mass_down'], e['predictions']['mass_down'])}"
            for e in loops) + "). A mass error's force is vertical, along T_d; its "
        "modelled acceleration (below) does not turn the thrust.", "",
        "## The wind: the attitude bias", "",
        _static_ratio(loops) + " The stages take "
        "T_d's derivatives (the jet: the extraction's Ω_d and dΩ_d/dt, the tracker's "
        "feed-forward) along the *modelled* loop m_c dv/dt = m_c g e3 + T, which does not "
        "contain the drag. At rest in the wind the modelled acceleration is F/m_c, not 0, "
        "so the jet carries a constant dT_d/dt = k1 F and d²T_d/dt² = k2 F, the extraction "
        "a constant Ω_d = k1 F/|T_d| and dΩ_d/dt = k2 F/|T_d|, and (5.3) settles where "
        "K_R (tr A − a_2) θ = K_Ω Ω_d + J dΩ_d/dt: the thrust stays θ off the desired "
        "direction, toward the vertical, and the law must ask for κ times the force, "
        "κ = 1 + (K_Ω k1 + J k2)/(K_R (tr A − a_2)) (|T_d| cancels; "
        "`se3drake.studies.robustness_predictions.attitude_bias_factor`; k1 = σ2'(K2 + σ1' K1/K2), "
        "k2 = σ2' σ1' K1 for (5.1), k1 = kv c, k2 = kx c with c = 1 − tanh²(kx e/M) for the "
        "PD; the saturations' curvature, the rotors' dynamics and the tilt of the rotor "
        "drag are left out). The corrected threshold is the static one divided by κ at "
        "the 0.5 m offset. " + _gain_note(loops), "",
        "| loop | κ predicted at 0.5 m | κ measured at the first failure (T_d,x / thrust_x) | "
        "thrust off the desired direction (mrad) | wind threshold: static | with κ | "
        "measured | with κ against measured |", "|---|---|---|---|---|---|---|---|"]
    for e in loops:
        p, dg, c = e["predictions"], e.get("diagnostic") or {}, e["sweep"]["chains"]["wind"]
        lines.append(
            f"| {e['label']} | {_km(p['kappa'], 3)} | {_km(dg.get('kappa'), 3)} | "
            f"{_km(1e3 * dg['thrust_angle_rad'], 2) if dg else '–'} | {p['wind_ball']:.3f} | "
            f"{p['wind_ball_corrected']:.3f} | {_bracket(c, 3)} | "
            f"{_agreement(c, p['wind_ball_corrected'])} |")
    lines.append("")
    for e in loops:
        dg = e.get("diagnostic")
        if not dg:
            continue
        Td, th = dg["T_d"], dg["thrust"]
        m_c = e["predictions"]["mass"]
        e_td = steady_offset(_law_of(e), abs(Td[0]) / m_c, axis=0)
        lines.append(
            f"* {e['label']}, one run at the first failing wind "
            f"{dg['parameters']['wind_speed']:.3f} m/s (diagram backend), after {T:g} s: "
            f"offset ({', '.join(f'{v:.4f}' for v in dg['position_error'])}) m, speed "
            f"{dg['speed_mps']:.1e} m/s; the law asks T_d,x = {Td[0]:.4f} N, the thrust "
            f"applied is {th[0]:.4f} N (the drag is {d[0] * dg['parameters']['wind_speed']:.4f} N "
            f"at hover), the thrust is {1e3 * dg['thrust_angle_rad']:.2f} mrad off the "
            f"desired direction, dT_d/dt = ({', '.join(f'{v:.3f}' for v in dg['dT_d_dt'])}) "
            f"N/s at rest; the static inverse of the law's own T_d,x gives "
            f"e_x = {e_td:.4f} m (measured {dg['position_error'][0]:.4f} m).")
    lines += [""]
    # Against the saturation levels.
    lines += [
        "## Against the saturation levels", "",
        "The nested saturation's outer level M2 bounds the force it can counter, per axis "
        "m_c M2, so regulation must fail past w = m_c M2/d. The inner level binds earlier: "
        "at rest σ2's argument is σ1(K1 e), below M1, so the largest force held at all is "
        "m_c M2 tanh(M1/M2) (the offset grows without bound as the force approaches it; "
        "the saturated PD holds up to m_c M). The 0.5 m ball is lost much earlier still, "
        "by the offset and the attitude bias:", "",
        "| loop | 0.5 m ball lost, measured (m/s) | no equilibrium past (static; m/s) | "
        "outer bound m_c M2/d, resp. m_c M/d (m/s) |", "|---|---|---|---|"]
    for e in loops:
        c, p = e["sweep"]["chains"]["wind"], e["predictions"]
        hold = p["wind_holding"]
        lines.append(f"| {e['label']} | {_bracket(c, 3)} | {hold:.2f} | {p['wind_outer']:.2f} |")
    lines.append("")
    for e in loops:
        if "holding" not in e:
            continue
        parts = []
        for h in e["holding"]:
            moving = h["final_speed_mps"] > 1e-2
            pred = (f"predicted offset: static {_offset(h['predicted_offset_m'])}, with the "
                    f"attitude bias {_offset(h['predicted_offset_with_bias_m'])}")
            parts.append(f"at {h['factor']:g} × that ({h['wind_speed']:.2f} m/s) the vehicle "
                         + (f"is still moving at {h['final_speed_mps']:.2f} m/s, "
                            f"{h['final_error_m']:.1f} m from the target"
                            if moving else
                            f"holds {h['final_error_m']:.2f} m from the target "
                            f"(speed {h['final_speed_mps']:.1e} m/s)")
                         + f" after {st['holding_duration_s']:g} s ({pred})")
        lines.append(f"* Holding check, {e['label']}: " + "; ".join(parts) + ".")
    lines += [_holding_note(loops)]
    lines += [
        "", "(∞: a force past what the law holds at all. " + _tilt_note(loops, d[0])
        + ")", "",
        "![wind](" + f"{figures_dir}/{FIGURES[0]}" + ")", "",
        "![mass](" + f"{figures_dir}/{FIGURES[1]}" + ")", "",
        f"Every run of the sweeps (final distance after {T:g} s; filled: converged, hollow: "
        "not) against the predicted equilibrium offset (solid: static; dashed, wind: with "
        "the attitude bias). Runs far past a threshold may still be moving at the end.", ""]
    lines += integral_sections(study)
    lines += ["## Every run", ""]
    for e in loops:
        lines += [f"### {e['label']}", ""]
        for name in ("wind", "mass_up", "mass_down"):
            ch = e["sweep"]["chains"][name]
            unit = " m/s" if name == "wind" else ""
            lines.append(f"* {name} ({ch['parameter']}): " + ", ".join(
                f"{r['value']:.5g}{unit} → {r['final_error_m']:.3f} m"
                + ("" if r["converged"] else " ✗") for r in ch["evaluations"]))
        lines.append("")
    lines += integral_every_run(study)
    lines += ["✗: not converged (outside the ball at the end, or a run that did not "
              "complete).", ""]
    return "\n".join(lines)


def plot_record(study: Dict[str, Any], wind_path, mass_path):
    """The sweeps' runs and the predicted offsets: final distance against wind speed and
    against the mass scale, one colour per loop."""
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:red"]
    loops = study["loops"]
    st = study["settings"]
    d = st["rotor_drag"][0]
    tol = st["tolerance_m"]
    for which, path in (("wind", wind_path), ("mass", mass_path)):
        fig = _figure((8.0, 4.6))
        ax = fig.add_subplot(1, 1, 1)
        for e, col in zip(loops, colours):
            law = _law_of(e)
            m_c, g = e["predictions"]["mass"], e["predictions"]["gravity"]
            names = ["wind"] if which == "wind" else ["mass_down", "mass_up"]
            for k, name in enumerate(names):
                ev = e["sweep"]["chains"][name]["evaluations"]
                x = np.array([r["value"] for r in ev])
                y = np.array([max(r["final_error_m"], 1e-6) for r in ev])
                ok = np.array([r["converged"] for r in ev])
                ax.scatter(x[ok], y[ok], color=col, s=18, zorder=3,
                           label=e["label"] if k == 0 else None)
                ax.scatter(x[~ok], y[~ok], facecolors="none", edgecolors=col, s=18, zorder=3)
            if which == "wind":
                xs = np.linspace(0.0, st["wind_max"], 300)
                ys = [steady_offset(law, d * w / m_c, 0) for w in xs]
                yc = np.array([corrected_offset(_scenario_of(e), d * w / m_c, 0) for w in xs])
                yc = np.where(np.isfinite(yc), yc, np.nan)
                ax.plot(xs, np.maximum(yc, 1e-6), color=col, lw=1.0, ls="--", alpha=0.8)
            else:
                xs = np.linspace(1 - st["mass_max_delta"], 1 + st["mass_max_delta"], 300)
                ys = [steady_offset(law, abs(s - 1.0) * g, 2) for s in xs]
            ys = np.array([y if math.isfinite(y) else np.nan for y in ys])
            ax.plot(xs, np.maximum(ys, 1e-6), color=col, lw=1.0, alpha=0.8)
        ax.axhline(tol, color="0.3", lw=0.9, ls="--", label=f"{tol:g} m ball")
        ax.set_yscale("log")
        ax.set_ylim(1e-2, 30.0)
        ax.set_xlabel("wind speed (m/s), along +x" if which == "wind"
                      else "plant mass / controller's mass")
        ax.set_ylabel(f"‖x − xbar‖ after {st['duration_s']:g} s (m)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        ax.set_title("final distance (dots: runs, hollow: not converged; lines: predicted "
                     "offset)", fontsize=9)
        _save(fig, path)


def report(out=None, workers: int = 2, stream=None, settings=None,
           json_out=None) -> Dict[str, Any]:
    """Run the record's study and write ``out`` (markdown) and the figures in
    ``figures/`` beside it (``se3drake report``'s step); with ``json_out``, also the
    study's numbers as strict JSON there.  Returns the study."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    out = analysis_dir() / DEFAULT_NAME if out is None else Path(out)
    study = record_study(workers=workers, stream=stream, settings=settings)
    figs = out.parent / "figures"
    plot_record(study, figs / FIGURES[0], figs / FIGURES[1])
    plot_price(study, figs / PRICE_FIGURE)
    atomic_write_text(out, record_markdown(study) + "\n")
    if json_out is not None:
        atomic_write_text(Path(json_out), strict_json(study, indent=1))
    stream.write(f"robustness report: wrote {out} and {figs}/robustness_*.png in "
                 f"{study['total_wall_time_s']:.0f} s\n")
    return study


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m se3drake.reports.robustness_record",
                                description="Robustness to wind and mass error: the report "
                                "of record (analysis/robustness.md)")
    p.add_argument("--record", action="store_true",
                   help="run the sweeps and write analysis/robustness.md")
    p.add_argument("--out", default=None)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", default=None, metavar="FILE",
                   help="also write the study's numbers (strict JSON) to FILE")
    args = p.parse_args(argv)
    if not args.record:
        p.print_help()
        print("\nFor a study of one scenario use: se3drake robustness SCENARIO.yaml "
              "--samples N")
        return 2
    report(args.out, workers=args.workers, json_out=args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
