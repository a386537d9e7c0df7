"""The robustness record's sections on integral action and the drag-aware feed-forward
(analysis/robustness.md), written from :func:`se3drake.studies.robustness_integral.integral_study`'s
dict (``study["integral"]`` of the record study).
"""

from __future__ import annotations

import math
from typing import Any, Dict, List

from se3drake.reports.robustness_report import bracket_text as _bracket, _figure, _save
from se3drake.studies.robustness_integral import VARIANTS, variant_entries

#: The price figure, beside the record's (``figures/``).
PRICE_FIGURE = "robustness_integral_price.png"


def _against(ch, value) -> str:
    """A predicted value against a chain's bracket (in units of the bracket's width)."""
    if ch["status"] != "bracketed":
        return "–"
    lo, hi = sorted((ch["converged_up_to"], ch["first_failure"]))
    if lo <= value <= hi:
        return "inside"
    mid = 0.5 * (lo + hi)
    return f"{100 * (value - mid) / mid:+.1f} %"


def _e(v):
    return "–" if v is None else (f"{v:.1e}" if v < 1e-3 else f"{v:.3f}")


def _t(v):
    return "never" if v is None else f"{v:.2f}"


def _rows(record_loops, integral) -> List[str]:
    lines = [
        "| loop | stage | wind (m/s): converged up to – first failure | predicted: static / "
        "with κ (with κ against the measured midpoint) | wind held with no offset, "
        "predicted | heavier (s): converged up to – first failure | predicted | "
        "lighter (s): converged down to – first failure | predicted | runs |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for base in record_loops:
        c, p = base["sweep"]["chains"], base["predictions"]
        lines.append(
            f"| {base['label']} | today's | {_bracket(c['wind'], 3)} | {p['wind_ball']:.3f} / "
            f"{p['wind_ball_corrected']:.3f} | – | {_bracket(c['mass_up'], 4)} | "
            f"{p['mass_up']:.4f} | {_bracket(c['mass_down'], 4)} | {p['mass_down']:.4f} | "
            f"{base['sweep']['runs']} |")
        for e in variant_entries(integral, base["label"]):
            c, p = e["sweep"]["chains"], e["predictions"]
            if "mass_up" in c:
                mass = (f"**{_bracket(c['mass_up'], 4)}** | {p['mass_up']:.4f} | "
                        f"**{_bracket(c['mass_down'], 4)}** | {p['mass_down']:.4f}")
            elif e["variant"] == "feed-forward":
                mass = "today's¹ | | | "
            else:
                mass = "the integral's¹ | | | "
            held = (f"{p['wind_no_offset']:.2f}" if "wind_no_offset" in p else "–")
            lines.append(
                f"| {e['label']} | + {e['variant']} | **{_bracket(c['wind'], 3)}** | "
                f"{p['wind_ball']:.3f} / **{p['wind_ball_corrected']:.3f}** "
                f"({_against(c['wind'], p['wind_ball_corrected'])}) | {held} | {mass} | "
                f"{e['sweep']['runs']} |")
    return lines


def _ratio_words(record_loops, integral) -> str:
    parts = []
    for base in record_loops:
        t0 = base["sweep"]["chains"]["wind"]["first_failure"]
        bits = []
        for e in variant_entries(integral, base["label"]):
            ff = e["sweep"]["chains"]["wind"]["first_failure"]
            if t0 and ff:
                bits.append(f"{e['variant']} ×{ff / t0:.2f}")
        if bits:
            parts.append(f"{base['label']}: " + ", ".join(bits))
    return ("The first failing wind against today's: " + "; ".join(parts) + "." if parts
            else "")


def _long_note(integral, tol) -> List[str]:
    out = []
    for r in integral.get("long", []):
        unit = " m/s" if r["parameter"] == "wind_speed" else ""
        inside = r["final_error_m"] < tol
        out.append(f"* {r['label']}, + {r['variant']}, {r['chain']} at its first failure "
                   f"{r['value']:.5g}{unit}: after {r['duration_s']:g} s "
                   f"{r['final_error_m']:.3f} m from the target, speed "
                   f"{r['final_speed_mps']:.1e} m/s"
                   + (" (inside the ball: the bracket is the record's duration's, not the "
                      "equilibrium's)" if inside else " (still outside)") + ".")
    return out


def _kappa_words(record_loops) -> str:
    ks = [f"{e['label']} κ = {e['predictions']['kappa']:.2f}" for e in record_loops
          if e["predictions"].get("kappa") is not None]
    return ("The feed-forward alone removes today's attitude bias (at the 0.5 m offset: "
            + ", ".join(ks) + "), so its threshold is the static prediction's.") if ks else ""


def _tilt_words(integral, drag) -> str:
    """How far the thrust tilts at the largest wind held, and the rotor drag's loss."""
    best = None
    for e in integral["variants"]:
        c = e["sweep"]["chains"]["wind"]
        if c["status"] == "bracketed" and (best is None or c["first_failure"] >
                                           best[1]["sweep"]["chains"]["wind"]["first_failure"]):
            best = (c["first_failure"], e)
    if best is None:
        return ""
    w, e = best
    F = drag * w
    th = math.atan2(F, e["predictions"]["mass"] * e["predictions"]["gravity"])
    c = e["sweep"]["chains"]["wind"]
    return (f"At {w:.2f} m/s ({e['label']}, + {e['variant']}) the vehicle tilts by about "
            f"{math.degrees(th):.0f}°, so the rotor drag R D Rᵀ w along x is about "
            f"{100 * (1 - math.cos(th) ** 2):.0f} % below d w, which the predictions leave "
            f"out: that row's prediction lies "
            f"{_against(c, e['predictions']['wind_ball_corrected'])} from its measured "
            "midpoint.")


def _short_words(integral) -> str:
    bits = []
    for rem in integral["removal"]:
        for e in variant_entries(integral, rem["label"]):
            if e["variant"] != "integral":
                continue
            p = e["predictions"]
            w = p["wind_no_offset"]
            bits.append(f"{rem['label']}, κ = {p['kappa_at_rest']:.2f} at rest, "
                        f"{w:.2f} m/s, " + ("below" if w < rem["wind_speed"] else "above")
                        + f" this row's {rem['wind_speed']:g} m/s")
    return "; ".join(bits)


def integral_sections(study: Dict[str, Any]) -> List[str]:
    """The markdown lines of the integral sections (empty without ``study["integral"]``)."""
    integral = study.get("integral")
    if not integral:
        return []
    st, ist = study["settings"], integral["settings"]
    T, tol, d = st["duration_s"], st["tolerance_m"], st["rotor_drag"]
    base_loops = study["loops"]
    gains = []
    for e in integral["variants"]:
        if e["variant"] == "integral":
            gains.append(f"{e['label']}: {e['law']}")
    lines = [
        "## With integral action and the drag-aware feed-forward", "",
        f"The same sweeps (criterion, initial states, {T:g} s, {tol:g} m ball, resolutions) "
        "for three more translational stages beside today's, the ranges widened to wind in "
        f"[0, {ist['wind_max']:g}] m/s and s in 1 ± [0, {ist['mass_max_delta']:g}] "
        f"({integral['runs']} more simulations, {integral['wall_time_s']:.0f} s; "
        "`se3drake.studies.robustness_integral`):", "",
        "* **+ feed-forward**: the row's law with `controller_model: {drag: ...}` the plant's "
        f"drag (rotor drag [{d[0]:g}, {d[1]:g}, {d[2]:g}] N s/m, the right model): the "
        "translational jet differentiates the model with the drag, reading the wind, so at "
        "rest Ω_d = 0 and κ = 1 (`attitude_bias_factor` with d_c = d).",
        "* **+ integral**: (5.1) replaced by `!IntegralNestedSaturation` with the same levels "
        "and gains, KI = K1²/(2 K2) and MI = M1/2 per axis (" + "; ".join(gains) + "). At "
        "a = 1 the linearisation's cubic is (λ + K2)(λ² + (K1/K2) λ + KI/K2): (5.1)'s pole "
        "at −K2 stays and the integral turns the one at −K1/K2 into a pair of damping "
        "1/√2, the law's default KI = 0.5 for K1 = K2 = 1, (λ + 1)(λ² + λ + ½). MI = M1/2: "
        "held with no offset up to M2 tanh(MI/M2), and the anti-windup bound "
        "Z = (MI + M1)/2 leaves M1 − Z = M1/4 of the inner level to steer home whatever "
        "the integrator holds. Both laws pass their construction checks (`check(g)`, "
        "`check_model()`: Routh–Hurwitz with the nominal model). Only the (5.1) loops: the "
        "package has no integral law for the saturated PD.",
        "* **+ integral + feed-forward**: both.", "",
        "Predicted (`se3drake.studies.robustness_predictions`, the integral law's static "
        "equilibrium): at rest with an offset e > 0 the leak balances the integrand, "
        "λ (z − MI)² = (KI/K1) M1 t (1 − t²), t = tanh(K1 e/M1), so "
        "z = MI + (M1 − MI) √(t (1 − t²)/(4 G)) (KI cancels) and the law supplies "
        "m_c M2 tanh((M1 t + z)/M2); up to m_c M2 tanh(MI/M2) it supplies the force with no "
        "offset (z* = M2 atanh(a/M2) ≤ MI). Without the feed-forward the law must supply κ "
        "times the wind's force (κ from the jet gains with the integrator's d²z/dt²: "
        "k1 = σ2'(K2 + σ1' K1/K2), k2 = σ2' σ1' (K1 + (KI/K2)(1 − 3 tanh²)), σ2' at "
        "σ1 + z); with it κ = 1.", ""]
    lines += _rows(base_loops, integral)
    lines += [
        "", "¹ The mass sweeps' plant has no drag (the record adds it with the wind only), "
        "so the feed-forward's drag model has nothing to cancel there; the feed-forward "
        "rows' mass thresholds are their stage's without it and are not run again.", "",
        _ratio_words(base_loops, integral) + " " + _kappa_words(base_loops) + " The "
        "integral moves the ball's edge from the static offset's to the leak's balance, and "
        "with the feed-forward it no longer spends its authority on κ.", ""]
    if integral.get("long"):
        lines += ["Runs at the integral rows' first failures for longer "
                  f"({ist['removal_duration_s']:g} s: is the bracket the equilibrium's or "
                  f"the {T:g} s criterion's?):", ""] + _long_note(integral, tol) + [""]
    lines += [_tilt_words(integral, d[0]), ""]
    lines += _removal_lines(integral, ist)
    lines += _price_lines(integral)
    lines += _delay_lines(integral.get("delay_margin"))
    return lines


def _removal_lines(integral, ist) -> List[str]:
    """The runs where the integral removes the offset."""
    if not integral.get("removal"):
        return []
    lines = [
        "## A wind and a mass error the integral removes", "",
        f"Per (5.1) loop, a wind and a mass error at {ist['removal_fraction']:g} of what the "
        "integral with the feed-forward holds with no offset (wind m_c M2 tanh(MI/M2)/d, "
        "mass s = 1 + M2 tanh(MI/M2)/g, rounded), every stage from the file's initial "
        f"state for {ist['removal_duration_s']:g} s; final distance to the target (m), "
        "the runs' final speeds in brackets:", "",
        "| loop | case | today's | + feed-forward | + integral | + integral + feed-forward |",
        "|---|---|---|---|---|---|"]
    for rem in integral["removal"]:
        for case, what in (("wind", f"wind {rem['wind_speed']:g} m/s"),
                           ("mass", f"mass s = {rem['mass_scale']:g}")):
            cells = []
            for law in ("today's",) + VARIANTS:
                r = [x for x in rem["runs"] if x["law"] == law and x["case"] == case]
                cells.append(f"{_e(r[0]['final_error_m'])} ({r[0]['final_speed_mps']:.0e} m/s)"
                             if r else "–¹")
            lines.append(f"| {rem['label']} | {what} | " + " | ".join(cells) + " |")
    removed = [x for rem in integral["removal"] for x in rem["runs"]
               if x["law"] == "integral + feed-forward"
               or (x["law"] == "integral" and x["case"] == "mass")]
    lim = ist["removal_tolerance_m"]
    n_ok = sum(x["final_error_m"] < lim for x in removed)
    lines += [
        "", f"{n_ok} of the {len(removed)} runs with the integral (with the feed-forward in "
        f"the wind) end below {lim:g} m. Without the feed-forward the integral alone "
        "must hold κ times the wind's force, so it holds with no offset only up to "
        "m_c M2 tanh(MI/M2)/(κ d): " + _short_words(integral) + ".", ""]
    return lines


def _price_lines(integral) -> List[str]:
    """Overshoot and settling of the loops' manoeuvres with and without the integral."""
    if not integral.get("price"):
        return []
    lines = [
        "## The price of the integral", "",
        "**Overshoot and settling**: each (5.1) loop's own manoeuvre (the file's initial "
        "state, no wind, no mass error, the nominal model; rotation loop: the upside-down "
        "recovery of Figure 5.2 from rest at (1, 1, 1) m to the origin; quadrotor: upright "
        "at rest at (1.5, −1, 0) m to a hover at (0, 0, −1) m), with (5.1) and with the "
        "integral of the rows above, one run each (compiled backend). Overshoot: how far "
        "the vehicle passes the target along the initial offset x(0) − xbar.", "",
        "| loop | stage | overshoot (m, % of the initial distance) | largest distance (m) | "
        "settling into 2 % of the initial distance (s) | into 5 cm (s) | final distance "
        f"after {integral['price'][0]['duration_s']:g} s (m) |",
        "|---|---|---|---|---|---|---|"]
    for p in integral["price"]:
        for which, name in (("without", "today's (5.1)"), ("with", "+ integral")):
            m = p[which]
            lines.append(f"| {p['label']} | {name} | {m['overshoot_m']:.3f} "
                         f"({100 * m['overshoot_fraction']:.1f} %) | {m['max_distance_m']:.2f} | "
                         f"{_t(m['settling_time_band_s'])} | {_t(m['settling_time_5cm_s'])} | "
                         f"{_e(m['final_error_m'])} |")
    if all("curve" in p[w] for p in integral["price"] for w in ("without", "with")):
        lines += ["", f"![the price](figures/{PRICE_FIGURE})", "",
                  "The manoeuvres: the offset along the initial one, (x − xbar)·u with "
                  "u = (x(0) − xbar)/|x(0) − xbar| (below 0: past the target), with (5.1) "
                  "and with the integral; the band is 2 % of the initial distance."]
    return lines + [""]


def plot_price(study: Dict[str, Any], path):
    """The price runs' offsets along the initial one against time, per loop (with and
    without the integral); None when the study has no curves."""
    integral = study.get("integral") or {}
    price = [p for p in integral.get("price", [])
             if "curve" in p["without"] and "curve" in p["with"]]
    if not price:
        return None
    fig = _figure((8.0, 3.2 * len(price)))
    for k, p in enumerate(price):
        ax = fig.add_subplot(len(price), 1, k + 1)
        for which, name, col in (("without", "(5.1)", "tab:blue"),
                                 ("with", "(5.1) + integral", "tab:red")):
            c = p[which]["curve"]
            ax.plot(c["t"], c["along_m"], color=col, lw=1.2, label=name)
        b = p["band"] * p["without"]["initial_distance_m"]
        ax.axhspan(-b, b, color="0.85", zorder=0, label=f"±{100 * p['band']:g} % of the "
                   "initial distance")
        ax.axhline(0.0, color="0.3", lw=0.8)
        ax.set_title(p["label"], fontsize=9)
        ax.set_ylabel("(x − xbar)·u (m)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("t (s)")
    _save(fig, path)
    return path


def _delay_lines(dm) -> List[str]:
    """The delay margin of Chapter 6's loop with the integral off and on."""
    if not dm:
        return []
    lines = [
        f"**Delay margin** of Chapter 6's sampled-data loop ([`{dm['file']}`](../{dm['file']}): "
        "the coaxial helicopter whose moving mass follows its command through a "
        f"sample-and-hold, h = {1e3 * dm['period_s']:g} ms, d = {1e3 * dm['delay_s']:g} ms; "
        "`se3drake.studies.delay_margin`: the loop opened at the hold, linearised at hover, "
        "the exact one-period map), its (5.1) (M1 = "
        f"{dm['M1']:g}, K1 = {dm['K1']:g}, K2 = {dm['K2']:g}) against "
        "`!IntegralNestedSaturation` with the same levels and gains, MI = M1/2 and KI as "
        "listed (each passes `check(g)` and `check_model()`; the cubic's roots are the "
        "translational stage's alone, a = 1):", "",
        f"| translational stage | KI | cubic's roots (1/s) | largest stable delay (ms) | "
        f"spectral radius at {1e3 * dm['delay_s']:g} ms | stable at "
        f"{1e3 * dm['delay_s']:g} ms |", "|---|---|---|---|---|---|"]
    rows = list(dm["rows"]) + ([dm["largest_stable"]] if dm.get("largest_stable") else [])
    for r in rows:
        roots = ("–" if not r["cubic_roots"] else ", ".join(
            f"{a:.3f}" if abs(b) < 1e-6 else f"{a:.3f} ± {abs(b):.3f}i"
            for a, b in r["cubic_roots"] if b >= -1e-6))
        name = "(5.1)" if r["KI"] is None else "+ integral"
        why = f" ({r['why']})" if r["why"] and r["KI"] is not None else ""
        ki = "–" if r["KI"] is None else f"{r['KI']:.4g}"
        lines.append(f"| {name}{why} | {ki} | {roots} | {1e3 * r['max_stable_delay_s']:.2f} | "
                     f"{r['spectral_radius_at_delay']:.6f} | "
                     f"{'yes' if r['stable_at_delay'] else '**no**'} |")
    plain = dm["rows"][0]["max_stable_delay_s"]
    rule = [r for r in dm["rows"] if r.get("rule")]
    best = dm.get("largest_stable")
    words = [f"(5.1) keeps {1e3 * plain:.0f} ms"]
    if rule:
        words.append(f"the integral with the rows' rule KI = K1²/(2 K2) = {rule[0]['KI']:.3g} "
                     f"keeps {1e3 * rule[0]['max_stable_delay_s']:.0f} ms, "
                     + ("below" if not rule[0]["stable_at_delay"] else "above")
                     + f" the thesis's {1e3 * dm['delay_s']:g} ms")
    if best:
        words.append(f"the largest KI with the {1e3 * dm['delay_s']:g} ms delay stable is "
                     f"{best['KI']:.3g}")
    lines += ["", "The integral's phase lag costs delay margin: " + "; ".join(words) + ". "
              "For the sampled-data loop the integral must be slower than the rows' rule: "
              "a pole pair with damping 1/√2 at K1/K2's speed is too much with a "
              f"{dm['delay_s']:g} s delay.", ""]
    return lines


def integral_every_run(study: Dict[str, Any]) -> List[str]:
    """The integral rows' runs (the record's "Every run" format)."""
    integral = study.get("integral")
    if not integral:
        return []
    lines = ["### With integral action and the feed-forward", ""]
    for e in integral["variants"]:
        for name, ch in e["sweep"]["chains"].items():
            unit = " m/s" if name == "wind" else ""
            lines.append(f"* {e['label']}, + {e['variant']}, {name}: " + ", ".join(
                f"{r['value']:.5g}{unit} → {r['final_error_m']:.3f} m"
                + ("" if r["converged"] else " ✗") for r in ch["evaluations"]))
    lines.append("")
    return lines


__all__ = ["integral_sections", "integral_every_run", "plot_price", "PRICE_FIGURE"]
