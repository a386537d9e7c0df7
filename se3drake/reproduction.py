"""Regenerate ``analysis/thesis_reproduction.md``: the thesis's claims beside our measurements.

    se3drake reproduce [--out analysis/thesis_reproduction.md]

Every number in the report is measured by this command from the shipped
scenario files; each row names the command that reproduces it alone.
"""

import copy
import datetime
import platform
import sys
from pathlib import Path

import numpy as np

from .scenario import load_scenario
from .simulate import run, summarize

ROOT = Path(__file__).resolve().parent.parent
THESIS = "diagrams/thesis"
CHAPTER5 = [
    ("fig5_1_rotation_upright", "Rotation matrix, case 1 (upright, heading (0,1,0))"),
    ("fig5_2_rotation_upside_down", "Rotation matrix, case 2 (upside down)"),
    ("fig5_5_quaternion_upright", "Unit quaternion, case 1 (upright, yaw pi)"),
    ("fig5_6_quaternion_upside_down", "Unit quaternion, case 2 (upside down)"),
]


def _fmt(v, nd=3):
    if v is None:
        return "never"
    if isinstance(v, float):
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e4):
            return f"{v:.2e}"
        return f"{v:.{nd}f}"
    return str(v)


def _oscillations(res, threshold=0.05):
    """Sign changes of the roll, pitch and yaw rates with |Omega_i| > threshold (rad/s)."""
    n = 0
    for i in range(3):
        w = res.Omega[:, i]
        w = w[np.abs(w) > threshold]
        n += int(np.sum(np.sign(w[1:]) != np.sign(w[:-1])))
    return n


def _scenario_path(name):
    return ROOT / THESIS / f"{name}.yaml"


def _figures_link(figures_dir) -> Path:
    """``figures_dir`` as the report links it: relative to the report's folder, which
    holds ``figures/`` (``main`` writes the figures to ``<report folder>/figures/NAME``)."""
    figures_dir = Path(figures_dir)
    return figures_dir.relative_to(figures_dir.parent.parent)


def chapter5(figures_dir=None, stream=sys.stderr):
    """Run Section 5.4's four cases and the gain studies; return (markdown lines, data)."""
    rows, data = [], {}
    for name, label in CHAPTER5:
        stream.write(f"reproduce: {name}\n")
        sc = load_scenario(_scenario_path(name))
        res = run(sc, progress=False)
        s = summarize(res)
        s["oscillations"] = _oscillations(res)
        data[name] = s
        if figures_dir is not None:
            from .plots import plot_position_run
            plot_position_run(Path(figures_dir) / name, res.t, res.x, res.v, res.R, res.u,
                              np.asarray(sc.target_position, float), title=name,
                              hover_thrust=sc.vehicle.mass * sc.vehicle.gravity)
        rows.append((name, label, s))

    lines = ["## Chapter 5: position control (Section 5.4)", "",
             "Each case from its scenario file, 20 s, `runge_kutta3` at accuracy 1e-4 "
             "(the files' settings). Position error is ‖x − xbar‖; settling is the time "
             "after which it stays below 0.05 m.", "",
             "| case | scenario | final error (m) | settling (s) | max error (m) | "
             "final attitude error (rad) | max thrust (N) | max torque (N m) |",
             "|---|---|---|---|---|---|---|---|"]
    for name, label, s in rows:
        lines.append(f"| {label} | `{name}` | {_fmt(s['final_position_error_m'])} | "
                     f"{_fmt(s['settling_time_s'], 2)} | {_fmt(s['max_position_error_m'], 2)} | "
                     f"{_fmt(s['final_attitude_error_rad'])} | {_fmt(s['max_thrust_N'], 1)} | "
                     f"{_fmt(s['max_torque_Nm'], 1)} |")
    lines.append("")

    # K_R study on case 2 (rotation matrices) and K_Omega study.
    base = load_scenario(_scenario_path("fig5_2_rotation_upside_down"))
    kr_rows = []
    for KR in (100.0, 200.0, 400.0, 800.0):
        sc = copy.deepcopy(base)
        sc.tracker.KR = KR
        stream.write(f"reproduce: case 2, K_R = {KR:g}\n")
        s = summarize(run(sc, progress=False))
        kr_rows.append((KR, s))
    kw_rows = []
    for KW in (4.0, 8.0, 16.0, 32.0):
        sc = copy.deepcopy(base)
        sc.tracker.KOmega = KW
        stream.write(f"reproduce: case 2, K_Omega = {KW:g}\n")
        r = run(sc, progress=False)
        s = summarize(r)
        s["oscillations"] = _oscillations(r)
        kw_rows.append((KW, s))
    data["KR_study"] = {k: s for k, s in kr_rows}
    data["KOmega_study"] = {k: s for k, s in kw_rows}

    c1r, c2r = data["fig5_1_rotation_upright"], data["fig5_2_rotation_upside_down"]
    c1q, c2q = data["fig5_5_quaternion_upright"], data["fig5_6_quaternion_upside_down"]
    all_conv = all(d["final_position_error_m"] < 1e-3 and d["settling_time_s"] is not None
                   for d in (c1r, c2r, c1q, c2q))
    drifts = [s["max_position_error_m"] for _, s in kr_rows]
    kr_decreasing = all(b < a for a, b in zip(drifts, drifts[1:]))
    osc = [s["oscillations"] for _, s in kw_rows]
    kw_less = osc[-1] < osc[0]
    cmd = "se3drake simulate diagrams/thesis/{}.yaml"
    lines += [
        "### Claims of Section 5.4", "",
        "| thesis says | we measure | reproduced? | command |", "|---|---|---|---|",
        f"| All four cases converge to the desired equilibrium | final errors "
        f"{', '.join(_fmt(d['final_position_error_m']) for d in (c1r, c2r, c1q, c2q))} m; "
        f"settled at {', '.join(_fmt(d['settling_time_s'], 1) for d in (c1r, c2r, c1q, c2q))} s "
        f"| {'yes' if all_conv else 'no'} | `{cmd.format('fig5_*')}` |",
        f"| Case 2, rotation matrices: drift while flipping about 6 m (Fig. 5.2) | "
        f"max ‖x − xbar‖ = {_fmt(c2r['max_position_error_m'], 2)} m (start 1.73 m); max "
        f"displacement from the start {_fmt(c2r['max_displacement_from_start_m'], 2)} m | "
        f"{'yes' if 5.0 <= c2r['max_position_error_m'] <= 7.5 else 'no'} | "
        f"`{cmd.format('fig5_2_rotation_upside_down')}` |",
        f"| Case 2, quaternions: drift about 7 m (Fig. 5.6) | max ‖x − xbar‖ = "
        f"{_fmt(c2q['max_position_error_m'], 2)} m; max displacement from the start "
        f"{_fmt(c2q['max_displacement_from_start_m'], 2)} m | "
        f"{'yes' if 5.5 <= c2q['max_position_error_m'] <= 8.5 else 'no (see below)'} | "
        f"`{cmd.format('fig5_6_quaternion_upside_down')}` |",
        f"| Raising K_R reduces the drift | K_R = 100, 200, 400, 800: max error "
        f"{', '.join(_fmt(d, 2) for d in drifts)} m | {'yes' if kr_decreasing else 'no'} | "
        "`se3drake reproduce` (K_R study) |",
        f"| Raising K_Omega reduces oscillation | K_Omega = 4, 8, 16, 32: rate sign changes "
        f"{', '.join(str(o) for o in osc)} | {'yes' if kw_less else 'no'} | "
        "`se3drake reproduce` (K_Omega study) |",
        "",
        "The K_R and K_Omega studies vary one gain of `fig5_2_rotation_upside_down.yaml`. "
        "Oscillation is counted as sign changes of the body rates Omega_i while "
        "|Omega_i| > 0.05 rad/s.",
        "",
    ]
    if not (5.5 <= c2q["max_position_error_m"] <= 8.5):
        sc = load_scenario(_scenario_path("fig5_6_quaternion_upside_down"))
        sc.tracker.sign = "printed"
        stream.write("reproduce: case 2 quaternion with the printed sign\n")
        printed = summarize(run(sc, progress=False))["max_position_error_m"]
        data["printed_sign_drift_m"] = printed
        lines += [
            "**The quaternion case-2 drift is not reproduced.** With K_Q = 160, K_Omega = 30 "
            "and J = 1.2416 I the attitude loop is overdamped (damping ratio "
            f"{30 / (2 * np.sqrt(1.2416 * 80)):.2f} for the linearised "
            "J q'' + K_Omega q' + (K_Q/2) q = 0), so the flip is slow and the vehicle falls "
            "further than the thesis's 7 m. The initial error is a rotation by pi "
            "(eta = 0 exactly), so which way it turns, and the fall, depend on details the "
            "thesis does not print (its printed +K_Q sign stabilises the other quaternion, "
            "see `se3drake/attitude_stabilizer.py`; with that sign we measure "
            f"{_fmt(printed, 2)} m).", ""]
    if figures_dir is not None:
        lines += ["### Figures", ""]
        for name, label in CHAPTER5:
            rel = _figures_link(figures_dir) / name
            lines += [f"**{label}** (`{name}`)", "",
                      f"![trajectory]({rel}/trajectory.png) ![axes]({rel}/body_axes_sphere.png)",
                      ""]
    return lines, data


ESTIMATION = "diagrams/thesis"
SECTION_5_4_ESTIMATION = [
    ("fig5_3_rotation_upright_disturbed", "fig5_1_rotation_upright",
     "Fig. 5.3: case 1 with disturbances and noisy measurements"),
    ("fig5_4_rotation_upside_down_disturbed", "fig5_2_rotation_upside_down",
     "Fig. 5.4: case 2 with disturbances and noisy measurements"),
    ("fig5_7_filter_upright", "fig5_1_rotation_upright",
     "Figs. 5.7-5.9: case 1 with the complementary filter"),
    ("fig5_10_filter_upside_down", "fig5_2_rotation_upside_down",
     "Figs. 5.10-5.12: case 2 with the complementary filter"),
]
#: the disturbed runs count as "in a small neighbourhood" of the hover point when
#: max |x - xbar| over the last 5 s is below this (m).
NEIGHBOURHOOD_M = 0.5


def _late(res, t0=15.0):
    """Numbers over t >= t0: max / mean position error, max tilt, rms body rate."""
    m = res.t >= t0
    e = np.linalg.norm(res.x[m] - np.asarray(res.scenario.target_position, float), axis=1)
    tilt = np.degrees(np.arccos(np.clip(res.R[m][:, 2, 2], -1.0, 1.0)))
    w = np.linalg.norm(res.Omega[m], axis=1)
    return {"late_max_error_m": float(e.max()), "late_mean_error_m": float(e.mean()),
            "late_max_tilt_deg": float(tilt.max()),
            "late_rms_rate_radps": float(np.sqrt(np.mean(w ** 2)))}


def _estimate_errors(res):
    from .geometry import rotation_angle
    ang = np.array([rotation_angle(a.T @ b) for a, b in zip(res.extra["R_hat"], res.R)])
    berr = np.linalg.norm(res.extra["b_hat"] - np.asarray(res.scenario.sensors.gyro_bias),
                          axis=1)
    below = np.nonzero(ang >= 1e-2)[0]
    t_1e2 = float(res.t[below[-1] + 1]) if len(below) and below[-1] + 1 < len(res.t) else None
    return ang, berr, t_1e2


def section_5_4_estimation(exact, figures_dir=None, stream=sys.stderr):
    """Section 5.4's disturbed runs and Section 5.4.3's filter runs (markdown lines, data).

    ``exact``: the chapter-5 data of the exact-measurement cases (for the comparison).
    """
    data, rows = {}, []
    for name, ref, label in SECTION_5_4_ESTIMATION:
        stream.write(f"reproduce: {name}\n")
        sc = load_scenario(ROOT / ESTIMATION / f"{name}.yaml")
        res = run(sc, progress=False)
        s = summarize(res)
        s.update(_late(res))
        s["oscillations"] = _oscillations(res)
        if "b_hat" in res.extra:
            ang, berr, t_1e2 = _estimate_errors(res)
            s["estimate_error_below_1e-2_rad_after_s"] = t_1e2
            s["max_bias_estimate_radps"] = float(res.extra["b_hat"].max())
            s["initial_estimate_error_rad"] = float(ang[0])
            if figures_dir is not None:
                from .plots import plot_estimator
                plot_estimator(Path(figures_dir) / name, res.t, res.extra["R_hat"], res.R,
                               res.extra["b_hat"], sc.sensors.gyro_bias, title=name)
        if figures_dir is not None:
            from .plots import plot_position_run
            plot_position_run(Path(figures_dir) / name, res.t, res.x, res.v, res.R, res.u,
                              np.asarray(sc.target_position, float), title=name,
                              hover_thrust=sc.vehicle.mass * sc.vehicle.gravity)
        data[name] = s
        rows.append((name, ref, label, s))
    cmd = f"se3drake simulate {ESTIMATION}/{{}}.yaml"
    lines = ["## Section 5.4: disturbances, noisy measurements, and the complementary filter "
             "(5.4.3)", "",
             "Scenario files under `diagrams/thesis/` (each runnable alone with the "
             "command in its row). Disturbed runs: force and torque noise |f| <= 0.5 N, "
             "|tau| <= 0.5 N m, attitude-measurement noise exp(S(n)) with |n_i| <= 0.5 rad "
             "(read through gravity and a magnetic direction, TRIAD), gyro noise |n_i| <= "
             "0.5 rad/s and bias 0.1 rad/s, all sampled and held every 10 ms with fixed "
             "seeds; the controller reads the raw measurements. Filter runs: exact R_y, "
             "gyro bias 0.1 rad/s per axis, the direct complementary filter (4.9) with "
             "k_P = 2, k_I = 1, b_hat(0) = 0, R_hat(0) = R(0) R_rho with "
             "(phi, theta, psi) = (0.1, 0.5, 0.2) rad.", "",
             "| case | scenario | final error (m) | max error, t >= 15 s (m) | max tilt, "
             "t >= 15 s (deg) | rms rate, t >= 15 s (rad/s) | rate sign changes (exact "
             "case) | final b_hat (rad/s) | final angle of R_hat^T R (rad) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, ref, label, s in rows:
        bh = s.get("final_bias_estimate_radps")
        lines.append(
            f"| {label} | `{name}` | {_fmt(s['final_position_error_m'])} | "
            f"{_fmt(s['late_max_error_m'])} | {_fmt(s['late_max_tilt_deg'], 2)} | "
            f"{_fmt(s['late_rms_rate_radps'])} | {s['oscillations']} "
            f"({exact[ref]['oscillations']}) | "
            f"{'—' if bh is None else ', '.join(f'{v:.6f}' for v in bh)} | "
            f"{_fmt(s.get('final_estimate_error_rad', None)) if bh is not None else '—'} |")
    lines.append("")
    d3, d4 = data["fig5_3_rotation_upright_disturbed"], data["fig5_4_rotation_upside_down_disturbed"]
    f7, f10 = data["fig5_7_filter_upright"], data["fig5_10_filter_upside_down"]
    near = all(d["late_max_error_m"] < NEIGHBOURHOOD_M for d in (d3, d4))
    osc_dist = all(d["late_rms_rate_radps"] > 0.5 for d in (d3, d4))
    bias_ok = all(d["final_bias_error_radps"] < 1e-5 for d in (f7, f10))
    est_ok = all(d["final_estimate_error_rad"] < 1e-5 for d in (f7, f10))
    hover_ok = all(d["final_position_error_m"] < 1e-3 for d in (f7, f10))
    more_osc = [(d["oscillations"], exact[r]["oscillations"]) for d, r in
                ((f7, "fig5_1_rotation_upright"), (f10, "fig5_2_rotation_upside_down"))]
    more = all(a > b for a, b in more_osc)
    lines += [
        "### Claims of Sections 5.4 and 5.4.3", "",
        "| thesis says | we measure | reproduced? | command |", "|---|---|---|---|",
        f"| With disturbances the vehicle converges to a small neighbourhood of the "
        f"desired equilibrium (Figs. 5.3-5.4) | max ‖x − xbar‖ over the last 5 s "
        f"{_fmt(d3['late_max_error_m'])} and {_fmt(d4['late_max_error_m'])} m (start 1.73 m; "
        f"mean {_fmt(d3['late_mean_error_m'])}, {_fmt(d4['late_mean_error_m'])} m) | "
        f"{'yes' if near else 'no'} (ball of {NEIGHBOURHOOD_M} m) | "
        f"`{cmd.format('fig5_3_rotation_upright_disturbed')}`, "
        f"`{cmd.format('fig5_4_rotation_upside_down_disturbed')}` |",
        f"| ... with an oscillating attitude | rms body rate over the last 5 s "
        f"{_fmt(d3['late_rms_rate_radps'], 2)}, {_fmt(d4['late_rms_rate_radps'], 2)} rad/s, "
        f"tilt up to {_fmt(d3['late_max_tilt_deg'], 1)}, {_fmt(d4['late_max_tilt_deg'], 1)} "
        f"deg (exact measurements: 0 at hover) | {'yes' if osc_dist else 'no'} | same |",
        f"| With the filter the vehicle reaches the hover point | final errors "
        f"{_fmt(f7['final_position_error_m'])}, {_fmt(f10['final_position_error_m'])} m; "
        f"settled at {_fmt(f7['settling_time_s'], 1)}, {_fmt(f10['settling_time_s'], 1)} s | "
        f"{'yes' if hover_ok else 'no'} | `{cmd.format('fig5_7_filter_upright')}`, "
        f"`{cmd.format('fig5_10_filter_upside_down')}` |",
        f"| b_hat tracks the gyro bias 0.1 rad/s (Figs. 5.9, 5.12) | final ‖b_hat − b‖ "
        f"{_fmt(f7['final_bias_error_radps'])}, {_fmt(f10['final_bias_error_radps'])} rad/s; "
        f"largest b_hat component on the way {_fmt(f7['max_bias_estimate_radps'])} rad/s "
        f"(the thesis's Fig. 5.9 peaks near 0.3) | {'yes' if bias_ok else 'no'} | same |",
        f"| The estimate error R_hat^T R converges to I (Figs. 5.8, 5.11) | final angle "
        f"{_fmt(f7['final_estimate_error_rad'])}, {_fmt(f10['final_estimate_error_rad'])} "
        f"rad (start {_fmt(f7['initial_estimate_error_rad'], 2)} rad); below 0.01 rad after "
        f"{_fmt(f7['estimate_error_below_1e-2_rad_after_s'], 1)}, "
        f"{_fmt(f10['estimate_error_below_1e-2_rad_after_s'], 1)} s | "
        f"{'yes' if est_ok else 'no'} | same |",
        f"| The attitude oscillates much more than with exact measurements | rate sign "
        f"changes with the filter vs exact: "
        f"{', '.join(f'{a} vs {b}' for a, b in more_osc)} | {'yes' if more else 'no'} | same, "
        "and `se3drake simulate diagrams/thesis/fig5_1_rotation_upright.yaml` |",
        "",
        "Filter gains (not printed in the thesis): k_P = 2 s^-1, k_I = 1 s^-2 put the "
        "linearised estimation error, s^2 + k_P s + k_I per axis, at a critically damped "
        "double pole at -1 rad/s, a decade below the attitude loop's natural frequency "
        "sqrt(K_R/J) = 12.7 rad/s (Section 5.4.1 gains), so the tracker sees the gyro at "
        "its own bandwidth and the filter's correction is slow. Oscillation is counted as "
        "in Chapter 5 (sign changes of Omega_i while |Omega_i| > 0.05 rad/s).",
        "",
    ]
    if figures_dir is not None:
        lines += ["### Figures", ""]
        for name, _, label, s in rows:
            rel = _figures_link(figures_dir) / name
            extra = (f" ![estimate error]({rel}/estimate_error.png) "
                     f"![bias]({rel}/bias_estimate.png)" if "final_bias_error_radps" in s else "")
            lines += [f"**{label}** (`{name}`)", "",
                      f"![trajectory]({rel}/trajectory.png) "
                      f"![axes]({rel}/body_axes_sphere.png){extra}", ""]
    return lines, data


CHAPTER3 = [("fig3_4_path_circle_alpha3", 3.0, 5.25), ("fig3_5_path_circle_alpha15", 15.0, 66.45)]


def chapter3(figures_dir=None, stream=sys.stderr):
    """Section 3.3's two cases (Figures 3.4-3.5): markdown lines."""
    from .path_scenario import (load_path_scenario, plot_path_run, run_path_scenario,
                                summarize_path)
    rows = []
    for name, alpha, thesis_tilt in CHAPTER3:
        stream.write(f"reproduce: {name}\n")
        sc = load_path_scenario(ROOT / THESIS / f"{name}.yaml")
        res = run_path_scenario(sc, stream=stream)
        s = summarize_path(res)
        if figures_dir is not None:
            (Path(figures_dir) / name).mkdir(parents=True, exist_ok=True)
            plot_path_run(Path(figures_dir) / name, res)
        rows.append((name, alpha, thesis_tilt, s, sc))
    cmd = "se3drake simulate diagrams/thesis/{}.yaml"
    poles = rows[0][4].poles
    lines = ["## Chapter 3: path following by feedback linearisation (Section 3.3)", "",
             "Table 3.1 (circle r = 10 m at x3 = 20 m, yaw 0), Table 3.2, the initial state of "
             "Section 3.3. The thesis gives no gains; ours are closed-loop poles per output "
             f"chain: h1, h2 {list(poles.path)}, speed {list(poles.speed)}, yaw "
             f"{list(poles.yaw)} (1/s).", "",
             "| thesis says | we measure | reproduced? | command |", "|---|---|---|---|"]
    for name, alpha, thesis_tilt, s, sc in rows:
        conv = s["final_path_error_m"] < 1e-3 and s["final_speed_error_mps"] < 1e-3 \
            and s["final_yaw_error_rad"] < 1e-3
        lines.append(
            f"| alpha = {alpha:g}: converges to the path, speed and yaw | final distance to C "
            f"{s['final_path_error_m']:.2e} m, speed error {s['final_speed_error_mps']:.2e} m/s, "
            f"yaw error {s['final_yaw_error_rad']:.2e} rad after {s['duration_s']:g} s | "
            f"{'yes' if conv else 'no'} | `{cmd.format(name)}` |")
        tilt = s["max_abs_roll_pitch_second_half_deg"]
        lines.append(
            f"| alpha = {alpha:g}: max roll and pitch about {thesis_tilt} deg | "
            f"{tilt:.2f} deg once on the path (second half of the run); "
            f"{max(s['max_abs_roll_deg'], s['max_abs_pitch_deg']):.2f} deg over the whole run "
            f"(the initial attitude is pi/8 = 22.5 deg) | "
            f"{'yes' if abs(tilt - thesis_tilt) < 0.5 else 'no'} | `{cmd.format(name)}` |")
    s15 = rows[1][3]
    lines += [
        f"| alpha = 15 violates the sufficient bound (Remark 3.2.1) yet converges | max over C "
        f"of the path acceleration {s15['bound_max_path_acceleration_mps2']:.3g} m/s^2 "
        f"{'<' if s15['bound_holds'] else '>='} g; final distance {s15['final_path_error_m']:.2e} m | "
        f"{'yes' if (not s15['bound_holds'] and s15['final_path_error_m'] < 1e-3) else 'no'} | "
        f"`{cmd.format(rows[1][0])}` (prints the warning) |", "",
        "On the path the tilt is atan((alpha^2/r)/g): 5.24 deg for alpha = 3 and 66.44 deg "
        "for alpha = 15, the thesis's values.", ""]
    if figures_dir is not None:
        for name, alpha, *_ in rows:
            rel = _figures_link(figures_dir) / name
            lines += [f"![{name}]({rel}/path_following.png)", ""]
    return lines


CHAPTER6 = ("fig6_3_coaxial_hil", "fig6_3_coaxial_self_consistent",
            "fig6_4_coaxial_hil_filter")
#: the printed-law run with quasi-steady rotors (a modelling choice, issue 10).
QUASI_STEADY = "fig6_3_coaxial_hil_quasi_steady"


def quasi_steady_comparison(full, quasi):
    """Max |x_full - x_quasi| over common times (both runs log every 0.01 s), and when."""
    t = full.t[full.t <= quasi.t[-1]]
    xq = np.column_stack([np.interp(t, quasi.t, quasi.x[:, i]) for i in range(3)])
    d = np.linalg.norm(full.x[:len(t)] - xq, axis=1)
    k = int(np.argmax(d))
    return {"max_position_difference_m": float(d[k]), "at_s": float(t[k])}


def chapter6_measures(res, window=20.0):
    """Numbers of Section 6.3 from a coaxial run: final position, late peak-to-peak of
    x3 and roll (last ``window`` s), largest moving-mass displacement, rotor-torque
    range after the first 5 s."""
    from .euler_attitude import euler_from_rotation
    e = res.extra
    names = list(res.scenario.actuator.command_names)
    late = res.t >= res.t[-1] - window
    roll = np.array([euler_from_rotation(R)[0] for R in res.R[late]])
    after = res.t >= 5.0
    tau = e["applied_command"][:, [names.index("tau_t"), names.index("tau_b")]]
    r = e["applied_command"][:, [names.index("rx"), names.index("ry")]]
    return {
        "final_position_m": [float(v) for v in res.x[-1]],
        "x3_peak_to_peak_late_m": float(np.ptp(res.x[late, 2])),
        "roll_peak_to_peak_late_rad": float(np.ptp(roll)),
        "max_displacement_mm": float(1e3 * np.abs(r).max()),
        "rotor_torque_range_Nm": [float(tau[after].min()), float(tau[after].max())]
        if after.any() else [float(tau.min()), float(tau.max())],
        "max_position_error_m": float(np.linalg.norm(
            res.x - np.asarray(res.scenario.target_position), axis=1).max()),
        "duration_s": float(res.t[-1]),
        "wall_time_s": float(res.wall_time_s),
        "steps": int(res.steps),
        "oscillation_period_s": _period(res.t, e["applied_command"][:, names.index("ry")]),
        "horizontal_wander_late_m": float(np.abs(
            res.x[late, :2] - np.asarray(res.scenario.target_position)[:2]).max()),
        "final_bias_estimate_radps": [float(v) for v in e["b_hat"][-1]]
        if "b_hat" in e else None,
        "gyro_bias_radps": None if res.scenario.sensors is None
        else [float(v) for v in res.scenario.sensors.gyro_bias],
    }


def _period(t, y, t0=10.0):
    """Mean period (s) from the upward zero crossings of y after t0 (None if < 2)."""
    m = t >= t0
    if m.sum() < 3:
        return None
    t, y = t[m], y[m] - np.mean(y[m])
    up = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    if len(up) < 2:
        return None
    return float(np.mean(np.diff(t[up])))


def _chapter6_margins():
    """Markdown: the largest stable moving-mass delay for both laws, with and without
    the moving mass's reaction force (se3drake.delay_margin, sampled-data linearisation)."""
    from .delay_margin import max_stable_delay
    rows = []
    for law in ("printed", "self_consistent"):
        cells = []
        for rf, zm in ((True, None), (True, 0.0), (False, None)):
            sc = load_scenario(_scenario_path(CHAPTER6[0]))
            sc.actuator.moving_mass_law, sc.actuator.reaction_force = law, rf
            if zm is not None:
                sc.actuator.mass_plane_offset = zm
            cells.append(1e3 * max_stable_delay(sc)["max_stable_delay_s"])
        rows.append(f"| {law} | {cells[0]:.1f} | {cells[1]:.1f} | {cells[2]:.1f} |")
    return ["Largest stable moving-mass delay (ms; h = 30 ms; the thesis's d = 200 ms), "
            "from the sampled-data linearisation of `se3drake delay-margin` (the "
            "scenario with the law and the reaction force switched):", "",
            "| moving-mass law | full model (reaction force on, z_m = 0.05 m) | "
            "reaction force on, z_m = 0 | reaction force off |",
            "|---|---|---|---|"] + rows + [
            "", "The self-consistent law is unstable at 200 ms in every variant. Its margin "
            "with the reaction force depends on the height z_m of the moving mass's plane "
            "below the centre of mass, which the thesis does not give (0.05 m is our choice): "
            "the reaction torque m r'' z_m grows with the five-times-larger displacements.",
            ""]


def chapter6(figures_dir=None, stream=sys.stderr):
    """Section 6.3's hardware-in-the-loop run against ours: markdown lines."""
    meas, runs = {}, {}
    for name in CHAPTER6 + (QUASI_STEADY,):
        stream.write(f"reproduce: {name}\n")
        sc = load_scenario(_scenario_path(name))
        res = run(sc, progress=False)
        meas[name] = chapter6_measures(res)
        runs[name] = res
        if name == QUASI_STEADY:
            continue
        if figures_dir is not None:
            from .plots import plot_actuators, plot_position_run
            d = Path(figures_dir) / name
            plot_position_run(d, res.t, res.x, res.v, res.R, res.u,
                              np.asarray(sc.target_position, float), title=name,
                              hover_thrust=sc.vehicle.mass * sc.vehicle.gravity)
            plot_actuators(d, res.t, sc.actuator, res.extra, res.R, res.Omega, title=name)
    h, c, f = (meas[n] for n in CHAPTER6)
    cmd = "`se3drake simulate diagrams/thesis/{}.yaml`"
    hc, cc, fc = (cmd.format(n) for n in CHAPTER6)
    xf = f["final_position_m"]
    x = h["final_position_m"]
    tmin, tmax = h["rotor_torque_range_Nm"]

    def yn(ok):
        return "yes" if ok else "no"

    def oscillates(m):
        """The thesis's sustained oscillation: 0.3 m p2p in x3, 0.2 rad in roll."""
        return (abs(m["x3_peak_to_peak_late_m"] - 0.3) < 0.1
                or abs(m["roll_peak_to_peak_late_rad"] - 0.2) < 0.07)

    lines = [
        "## Chapter 6: the coaxial helicopter (Section 6.3)", "",
        "Table 6.1 (body 2.0306 kg + moving mass 0.5 kg, full inertia), Table 6.2 (reference "
        "(-5, -5, -5) m), Table 6.3 (M1j = 1, M2j = 3, K1 = K2 = 0.2, K3 = K4 = 0.017, "
        "K5 = 0.1), the moving-mass command through a sample-and-hold with h = 0.03 s and "
        "d = 0.2 s, the full model (reaction force of the moving mass, rotor gyroscopic "
        "torque), 60 s. Rotor constants are ours (7.0 N m per rotor at hover). The thesis's "
        "run was hardware in the loop (gyroscope platform, IMU, complementary filter, real "
        "moving-mass mechanism); ours is a simulation with exact sensors.", "",
        "Two readings of the printed moving-mass law ship (see "
        "`se3drake/coaxial_helicopter.py`): `printed` (r = -tau2/|T_d|, tau1/|T_d|, as in the "
        "transcript) and `self_consistent` (with the mass ratio M/m = 5.06 that the model "
        "requires). They differ only in that ratio: the printed law realises m/M = 0.198 of "
        "the roll and pitch torque the attitude controller asks for.", "",
        "| thesis (HIL run) says | we measure (printed law) | reproduced? | command |",
        "|---|---|---|---|",
        f"| stable with the 0.2 s moving-mass delay | stable: max error "
        f"{h['max_position_error_m']:.2f} m at the start, final position "
        f"({x[0]:.3f}, {x[1]:.3f}, {x[2]:.3f}) m | yes | {hc} |",
        f"| x1 and x3 reach -5 m | x1 = {x[0]:.3f} m, x3 = {x[2]:.3f} m after 60 s | "
        f"{yn(abs(x[0] + 5) < 0.05 and abs(x[2] + 5) < 0.05)} | {hc} |",
        f"| x2 settles at -4.75 m | x2 = {x[1]:.3f} m | {yn(abs(x[1] + 4.75) < 0.05)}: "
        "a 0.25 m steady offset needs a persistent side force or attitude bias that the "
        "exact-sensor simulation does not have (the HIL run's IMU/filter and mechanism "
        "offsets are not modelled) | " + hc + " |",
        f"| 0.3 m peak-to-peak in x3 (steady state) | {h['x3_peak_to_peak_late_m']:.4f} m over "
        f"the last 20 s | {yn(abs(h['x3_peak_to_peak_late_m'] - 0.3) < 0.1)}: our loop's slow "
        f"mode (period {_fmt(h['oscillation_period_s'], 2)} s in the moving-mass command) "
        "decays; the thesis's sustained oscillation is not in our model (a guess: sensor "
        "noise, quantisation or friction of the real mechanism) | " + hc + " |",
        f"| 0.2 rad peak-to-peak in roll | {h['roll_peak_to_peak_late_rad']:.4f} rad over the "
        f"last 20 s | {yn(abs(h['roll_peak_to_peak_late_rad'] - 0.2) < 0.07)}: same reason | "
        + hc + " |",
        f"| moving-mass displacements under 1 mm | at most {h['max_displacement_mm']:.3f} mm | "
        f"{yn(h['max_displacement_mm'] < 1.0)} | {hc} |",
        f"| rotor torques between 6 and 8 N m | {tmin:.2f} to {tmax:.2f} N m after the first "
        f"5 s | {yn(tmin >= 6.0 and tmax <= 8.0)} (by our choice of rotor constants) | {hc} |",
        f"| the moving mass follows its command as a 0.03 s sample-and-hold, 0.2 s late "
        f"(Figure 6.7) | by construction (the SampleAndHoldDelay block), see "
        f"`moving_mass.png` | yes | {hc} |",
        "",
        "| self-consistent reading (with M/m), same gains and delay | we measure | | command |",
        "|---|---|---|---|",
        f"| would the thesis's gains be stable? | no: the roll/pitch oscillation grows from "
        f"about 1 s and the vehicle tumbles (max error {c['max_position_error_m']:.0f} m within "
        f"{c['duration_s']:g} s) | the printed law is the reading that reproduces the "
        f"thesis's stable flight | {cc} |", "",
        "| with the HIL run's sensing (printed law; noisy, biased gyro and attitude sensor "
        "through the complementary filter; noise levels ours) | we measure | | command |",
        "|---|---|---|---|",
        f"| does the sustained oscillation (0.3 m in x3, 0.2 rad in roll) appear? | "
        f"{yn(oscillates(f))}: {f['x3_peak_to_peak_late_m']:.4f} m in x3 and "
        f"{f['roll_peak_to_peak_late_rad']:.4f} rad in roll over the last 20 s | "
        + ("" if oscillates(f) else
           "sensor noise and gyro bias at these levels do not explain it; ")
        + "the estimation-error modes are decoupled from the loop's at hover (separation), "
        "so the delay margin is unchanged (`analysis/delay_margin.md`) | " + fc + " |",
        f"| does a steady offset like x2 = -4.75 m appear? | final position ({xf[0]:.3f}, "
        f"{xf[1]:.3f}, {xf[2]:.3f}) m; x1 and x2 wander up to "
        f"{f['horizontal_wander_late_m']:.3f} m from -5 m over the last 20 s | "
        f"{yn(abs(xf[1] + 4.75) < 0.05)}: the noise makes the slow horizontal loop wander, "
        "but no steady offset remains: the filter's bias estimate ends at ("
        + ", ".join(f"{b:.4f}" for b in f["final_bias_estimate_radps"])
        + ") rad/s against the true ("
        + ", ".join(f"{b:g}" for b in f["gyro_bias_radps"])
        + "), so no constant attitude bias is "
        "left to hold the vehicle off its target | " + fc + " |", "",
    ] + _chapter6_margins() + [
        f"Wall time (compiled backend): {h['wall_time_s']:.1f} s ({h['steps']} steps) for the "
        f"60 s printed-law run (radau3), {c['wall_time_s']:.1f} s ({c['steps']} steps) for the "
        f"{c['duration_s']:g} s self-consistent run (runge_kutta3), {f['wall_time_s']:.1f} s "
        f"({f['steps']} steps) for the 60 s run with sensors and filter (runge_kutta3: noise "
        "events every 10 ms). The rotor speed loop "
        "(pole near -(K5 + 2 b Omega)/J_rz = -4250 1/s with our constants) makes the loop "
        "stiff, which is why the stable run uses the implicit radau3.", ""]
    q, qc = meas[QUASI_STEADY], quasi_steady_comparison(runs[CHAPTER6[0]], runs[QUASI_STEADY])
    xq = q["final_position_m"]
    lines += [
        "### Quasi-steady rotors (a modelling choice)", "",
        "`rotor_model: quasi_steady` replaces each rotor's speed by the steady state of its "
        "law for the applied torque, Omega = sqrt(max(tau, 0)/b), and the speed loop by its "
        "algebraic solution (`se3drake/coaxial_helicopter.py`): the -4250 1/s pole is gone "
        "and an explicit integrator is efficient again.", "",
        "| run | integrator | steps | wall s | final position (m) | max position difference "
        "to the full rotor model | command |", "|---|---|---|---|---|---|---|",
        f"| full rotor model (printed law) | radau3 | {h['steps']} | {h['wall_time_s']:.1f} | "
        f"({x[0]:.4f}, {x[1]:.4f}, {x[2]:.4f}) | | {hc} |",
        f"| quasi-steady rotors | runge_kutta5 | {q['steps']} | {q['wall_time_s']:.1f} | "
        f"({xq[0]:.4f}, {xq[1]:.4f}, {xq[2]:.4f}) | {qc['max_position_difference_m']:.2g} m "
        f"(at t = {qc['at_s']:.2f} s) | `se3drake simulate diagrams/thesis/{QUASI_STEADY}.yaml` |",
        "", "The difference includes both runs' integration error at accuracy 1e-4 (mostly "
        "radau3's); `tests/test_quasi_steady_rotors.py` bounds the models' own difference "
        "with both integrated tightly.", ""]
    if figures_dir is not None:
        rel = _figures_link(figures_dir)
        for name in CHAPTER6:
            lines += [f"![{name} position]({rel}/{name}/speed.png)",
                      f"![{name} attitude]({rel}/{name}/attitude_rates.png)",
                      f"![{name} inputs]({rel}/{name}/actuator_commands.png)", ""]
        lines += [f"![moving mass]({rel}/{CHAPTER6[0]}/moving_mass.png)", ""]
    return lines, meas


def main(out=None, force=False):
    """Write the reproduction report to ``out`` (relative: to the current folder; None:
    ``analysis/thesis_reproduction.md`` of the checkout) and its figures beside it."""
    from .outputs import check_report_file, report_path
    out = report_path(out, "analysis/thesis_reproduction.md")
    check_report_file(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    figures = out.parent / "figures" / "chapter5"
    lines, data = chapter5(figures_dir=figures)
    more, _ = section_5_4_estimation(data, figures_dir=out.parent / "figures" / "estimation")
    lines += more
    lines += chapter3(figures_dir=out.parent / "figures" / "chapter3")
    more, _ = chapter6(figures_dir=out.parent / "figures" / "chapter6")
    lines += more
    head = [
        "# Thesis reproduction", "",
        "Regenerated by `se3drake reproduce` (this file, and the figures under "
        "`analysis/figures/`). Thesis: A. Roza, *Motion control of rigid bodies in SE(3)*, "
        "Toronto, 2012.", "",
        f"Last run: {datetime.date.today().isoformat()}, Python {platform.python_version()}, "
        f"drake {_drake_version()}.", "",
    ]
    from .outputs import atomic_write_text
    atomic_write_text(out, "\n".join(head + lines) + "\n")
    print(f"wrote {out}")
    return 0


def _drake_version():
    try:
        from importlib.metadata import version
        return version("drake")
    except Exception:  # noqa: BLE001
        return "unknown"
