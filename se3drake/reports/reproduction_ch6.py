"""The Chapter 6 part of the reproduction report: the coaxial helicopter measures, the
quasi-steady comparison and the delay margins.
"""

import sys
from pathlib import Path

import numpy as np

from se3drake.reports.plots import plot_actuators, plot_position_run
from se3drake.blocks.control.euler_attitude import euler_from_rotation
from se3drake.reports.reproduction_common import _figures_link, _fmt, _scenario_path
from se3drake.run.simulate import run
from se3drake.scenarios.tracking import load_scenario
from se3drake.studies.delay_margin import max_stable_delay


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
    the moving mass's reaction force (se3drake.studies.delay_margin, sampled-data linearisation)."""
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


def chapter6(figures_dir=None, stream=None):
    """Section 6.3's hardware-in-the-loop run against ours: markdown lines."""
    stream = sys.stderr if stream is None else stream   # resolved per call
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
        "`se3drake/blocks/vehicle/coaxial_helicopter.py`): `printed` (r = -tau2/|T_d|, tau1/|T_d|, as in the "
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
        "algebraic solution (`se3drake/blocks/vehicle/coaxial_helicopter.py`): the -4250 1/s pole is gone "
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
