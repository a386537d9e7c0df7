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

from se3drake.blocks.reference.analytic import Hover
from se3drake.run.simulate import run
from se3drake.scenarios.tracking import reference_positions
from se3drake.run.summary import summarize
from se3drake.scenarios.tracking import ScenarioError, load_scenario, validate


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
        with np.errstate(all="ignore"):    # a diverged run's efforts print as null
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
