"""Compare closed loops: ``se3drake compare A.yaml B.yaml ... [--out DIR]``.

Runs each scenario from the same initial condition and to the same goal (the
first file's, unless ``--own-initial``), then writes ``DIR/comparison.md`` and ``DIR/comparison.json``
(one row per scenario: settling time, max position error, max tilt, control effort
as the integrals of ``|tau|^2`` and of ``u1``, final errors) and
``DIR/comparison.png`` (position error, tilt, |tau| and u1 overlaid).

The goal is what the position error is measured against: the file's ``reference:``,
x_d(t), when it has one (the tracking error of ``se3drake simulate``), else its
``target_position``.  Without ``--own-initial`` every run gets the first file's initial
condition *and* its goal: a comparison of controllers is the same task from the same
start, so a tracking first file makes every run track its reference and a regulating
first file makes every run regulate to its target (a file whose own goal is replaced
says so on stderr and in its row's ``warnings``).  The header of ``comparison.md``
and each row's ``error_measured_against`` say, per file, what the errors are measured
against.

A run that stops (a singular configuration, divergence, a budget) keeps its row
with its ``status`` and reason; the other rows are unaffected.
"""

import copy

import numpy as np

from .scenario import load_scenario
from .simulate import reference_positions, run, summarize

COLUMNS = (("settling_time_s", "settling (s)"), ("max_position_error_m", "max error (m)"),
           ("max_tilt_deg", "max tilt (deg)"), ("torque_effort_N2m2s", "∫‖τ‖² dt (N²m²s)"),
           ("thrust_effort_Ns", "∫u1 dt (N s)"), ("min_thrust_N", "min u1 (N)"), ("final_position_error_m", "final error (m)"),
           ("final_attitude_error_rad", "final attitude error (rad)"))


def _trapz(y, t):
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def compare(paths, own_initial=False, duration=None, backend=None, max_wall_time=None):
    """Run the scenarios; return (rows, runs, first) with rows a list of dicts and runs
    ``(name, t, x, R, u, x_d)`` per run that logged (x_d: its goal at the times t).
    ``backend``: ``compiled`` or ``diagram`` (default: each file's own).  Without
    ``own_initial`` every run starts from the first file's initial condition and
    tracks the first file's goal (its reference x_d(t), or its target).  Each row has the
    run's ``status``, ``error_measured_against`` and ``start_and_goal_from`` (the file
    whose initial condition and goal it ran)."""
    from .scenario import validate
    scenarios = [load_scenario(p) for p in paths]
    first = scenarios[0]
    notes = [[] for _ in scenarios]
    if not own_initial:
        for k, (p, sc) in enumerate(zip(paths, scenarios)):
            if k and _goal_key(sc) != _goal_key(first):
                notes[k].append(f"{p}: its own goal, {goal_text(sc)}, is replaced by "
                                f"{paths[0]}'s, {goal_text(first)}, as its initial condition "
                                "is (--own-initial keeps each file's)")
        scenarios = [_common_start(sc, first) for sc in scenarios]
    for p, sc in zip(paths, scenarios):      # every file checked before any run
        try:
            validate(sc, duration=duration)
        except ValueError as e:
            from .scenario import ScenarioError
            raise ScenarioError(f"{p}" + ("" if own_initial else
                                          " (with the first file's initial condition and "
                                          "goal)") + f": {e}") from e
    rows, runs = [], []
    for k, (p, sc) in enumerate(zip(paths, scenarios)):
        res = run(sc, duration=duration, progress=False, backend=backend, partial=True,
                  max_wall_time=max_wall_time)
        about = {"error_measured_against": goal_text(sc),
                 "start_and_goal_from": str(p if own_initial else paths[0])}
        if len(res.t) < 2:
            rows.append({"scenario": sc.name, "file": str(p), "status": res.status,
                         "status_reason": res.status_reason,
                         "stages": f"{type(sc.translational).__name__} / "
                                   f"{type(sc.extraction).__name__} / "
                                   f"{type(sc.tracker).__name__}"}
                        | {c: None for c, _ in COLUMNS} | about
                        | ({"warnings": notes[k]} if notes[k] else {}))
            if res.status == "interrupted":
                break
            continue
        s = summarize(res) | about
        if notes[k] or s.get("warnings"):
            s["warnings"] = notes[k] + list(s.get("warnings", []))
        tau2 = np.sum(res.u[:, 1:4] ** 2, axis=1)
        s["torque_effort_N2m2s"] = _trapz(tau2, res.t)
        s["thrust_effort_Ns"] = _trapz(res.u[:, 0], res.t)
        s["min_thrust_N"] = float(res.u[:, 0].min())
        s["file"] = str(p)
        s["stages"] = (f"{type(sc.translational).__name__} / {type(sc.extraction).__name__} / "
                       f"{type(sc.tracker).__name__}")
        rows.append(s)
        # x_d(t) last: the overlay plots the error to each run's own goal
        runs.append((sc.name, res.t, res.x, res.R, res.u, reference_positions(sc, res.t)))
        if res.status == "interrupted":      # Ctrl-C: stop here, keep the rows so far
            break
    return rows, runs, first


def goal_text(sc) -> str:
    """What a run's position error is measured against (its goal), in words."""
    ref = sc.reference
    if ref is None:
        return f"target_position {[float(a) for a in sc.target_position]}"
    from .reference import Hover
    if isinstance(ref, Hover):
        return f"the hover point {[float(a) for a in ref.position]} (reference !Hover)"
    return f"the reference x_d(t) (!{type(ref).__name__})"


def _goal_key(sc):
    """Equal for two scenarios with the same goal (the same reference law and fields, or
    the same target)."""
    import dataclasses
    ref = sc.reference
    if ref is None:
        return ("target", tuple(float(a) for a in sc.target_position))
    return (type(ref).__name__, repr([(f.name, getattr(ref, f.name))
                                      for f in dataclasses.fields(ref)]))


def _common_start(sc, first):
    """``sc`` starting from ``first``'s initial condition, with its goal (reference or
    target)."""
    sc = copy.deepcopy(sc)
    sc.initial = copy.deepcopy(first.initial)
    sc.target_position = list(first.target_position)
    sc.reference = copy.deepcopy(first.reference)
    if sc.vehicle.representation != "quaternion":
        sc.initial.quaternion = None
    if sc.actuator is None or type(sc.actuator) is not type(first.actuator):
        sc.initial.actuator_state = None
    return sc


def _fmt(v, key="settling_time_s"):
    if v is None:             # a settling time never reached; any other: not defined
        return "never" if key == "settling_time_s" else "n/a"
    if abs(v) != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
        return f"{v:.2e}"
    return f"{v:.3f}"


def write_comparison(rows, runs, first, out_dir, command=None, force=False):
    """Write comparison.json, comparison.md and comparison.png (staged, then renamed
    into place with comparison.json last); ``out_dir`` a folder or an OutputDir."""
    from .plots import plot_overlay
    from .simulate import output_dir
    out = output_dir(out_dir, force)
    try:
        _write_comparison(out, rows, runs, first, command, plot_overlay)
        out.commit(summary_name="comparison.json")
    finally:
        out.discard()
    return out.path


def _write_comparison(out, rows, runs, first, command, plot_overlay):
    lines = ["# Controller comparison", ""]
    if command:
        lines += [f"Regenerated by `{command}`.", ""]
    ic = first.initial
    sources = {r.get("start_and_goal_from") for r in rows}
    if len(sources) <= 1:
        lines += [f"Common initial condition: x0 = {list(ic.position)}, v0 = {list(ic.velocity)}, "
                  f"R0 rows = {[list(r) for r in ic.attitude]}, Omega0 = {list(ic.angular_velocity)}; "
                  f"common goal: {goal_text(first)}.", ""]
    else:
        lines += ["Each file runs from its own initial condition to its own goal "
                  "(`--own-initial`).", ""]
    # What settling, max error and final error are measured against, per file.
    lines += ["Position errors (settling, max error, final error) are ‖x − x_d(t)‖ to each "
              "run's goal:", ""]
    lines += [f"* `{r['scenario']}` (`{r.get('file')}`): "
              f"{r.get('error_measured_against', goal_text(first))}" for r in rows]
    lines += ["", "| scenario | stages | " + " | ".join(h for _, h in COLUMNS) + " |",
              "|---|---|" + "---|" * len(COLUMNS)]
    for r in rows:
        lines.append(f"| `{r['scenario']}` | {r['stages']} | "
                     + " | ".join(_fmt(r[k], k) for k, _ in COLUMNS) + " |")
    for r in rows:
        if r.get("status", "completed") != "completed":
            lines += ["", f"`{r['scenario']}` did not complete ({r['status']}): "
                      f"{r.get('status_reason')}"]
        for w in r.get("warnings", []):
            lines += ["", f"Warning (`{r['scenario']}`): {w}"]
    if any(r["min_thrust_N"] is not None and r["min_thrust_N"] < 0 for r in rows):
        lines += ["", "A negative min u1 means the law asked for thrust along +z_body, which "
                  "rotors cannot give (Lee et al.'s projected thrust -T_d . R e3 does this "
                  "while the vehicle is more than 90 deg from the desired thrust direction)."]
    lines += ["", "![overlay](comparison.png)", ""]
    out.write_text("comparison.md", "\n".join(lines))
    # each run's error to its own goal x_d(t): x - x_d(t) plotted against 0
    rel = [(r[0], r[1], np.asarray(r[2]) - np.asarray(r[5]), r[3], r[4]) if len(r) > 5 else
           (r[0], r[1], np.asarray(r[2]) - np.asarray(first.target_position, float), r[3], r[4])
           for r in runs]
    plot_overlay(out.staging, rel, np.zeros(3), "comparison", title="comparison")
    out.adopt("comparison.png")
    out.write_json("comparison.json", rows)
