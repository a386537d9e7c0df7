"""The Chapter 5 part of the reproduction report: the quadrotor figures and the Section 5.4
estimation study.
"""

import copy
import sys
from pathlib import Path

import numpy as np

from se3drake.reports.plots import plot_estimator, plot_position_run
from se3drake.core.files import shipped
from se3drake.core.geometry import rotation_angle
from se3drake.reports.reproduction_common import _figures_link, _fmt, _scenario_path
from se3drake.run.simulate import run
from se3drake.run.summary import summarize
from se3drake.scenarios.tracking import load_scenario


CHAPTER5 = [
    ("fig5_1_rotation_upright", "Rotation matrix, case 1 (upright, heading (0,1,0))"),
    ("fig5_2_rotation_upside_down", "Rotation matrix, case 2 (upside down)"),
    ("fig5_5_quaternion_upright", "Unit quaternion, case 1 (upright, yaw pi)"),
    ("fig5_6_quaternion_upside_down", "Unit quaternion, case 2 (upside down)"),
]


def _oscillations(res, threshold=0.05):
    """Sign changes of the roll, pitch and yaw rates with |Omega_i| > threshold (rad/s)."""
    n = 0
    for i in range(3):
        w = res.Omega[:, i]
        w = w[np.abs(w) > threshold]
        n += int(np.sum(np.sign(w[1:]) != np.sign(w[:-1])))
    return n


def chapter5(figures_dir=None, stream=None):
    """Run Section 5.4's four cases and the gain studies; return (markdown lines, data)."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    rows, data = [], {}
    for name, label in CHAPTER5:
        stream.write(f"reproduce: {name}\n")
        sc = load_scenario(_scenario_path(name))
        res = run(sc, progress=False)
        s = summarize(res)
        s["oscillations"] = _oscillations(res)
        data[name] = s
        if figures_dir is not None:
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
            "see `se3drake/blocks/control/attitude_stabilizer.py`; with that sign we measure "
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
    ang = np.array([rotation_angle(a.T @ b) for a, b in zip(res.extra["R_hat"], res.R)])
    berr = np.linalg.norm(res.extra["b_hat"] - np.asarray(res.scenario.sensors.gyro_bias),
                          axis=1)
    below = np.nonzero(ang >= 1e-2)[0]
    t_1e2 = float(res.t[below[-1] + 1]) if len(below) and below[-1] + 1 < len(res.t) else None
    return ang, berr, t_1e2


def section_5_4_estimation(exact, figures_dir=None, stream=None):
    """Section 5.4's disturbed runs and Section 5.4.3's filter runs (markdown lines, data).

    ``exact``: the chapter-5 data of the exact-measurement cases (for the comparison).
    """
    stream = sys.stderr if stream is None else stream   # resolved per call
    data, rows = {}, []
    for name, ref, label in SECTION_5_4_ESTIMATION:
        stream.write(f"reproduce: {name}\n")
        sc = load_scenario(shipped(f"{ESTIMATION}/{name}.yaml"))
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
                plot_estimator(Path(figures_dir) / name, res.t, res.extra["R_hat"], res.R,
                               res.extra["b_hat"], sc.sensors.gyro_bias, title=name)
        if figures_dir is not None:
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
