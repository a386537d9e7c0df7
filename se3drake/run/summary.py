"""The numbers of a run's summary.json: settling, first lap, tracking, actuator and
estimator summaries and the run keys every summary shares.
"""

from __future__ import annotations

from typing import Any, Dict

import numpy as np

from se3drake.blocks.reference.analytic import Circle, FigureEight, Helix, Hover
from se3drake.blocks.reference.waypoints import Waypoints
from se3drake.blocks.vehicle.desaturation import saturation_summary
from se3drake.core.geometry import rotation_angle
from se3drake.run.simulate import RunResult
from se3drake.scenarios.tracking import hover_attitude, reference_positions


#: a summary key's value missing because the run logged no sample.
NO_SAMPLE = "no logged sample (the run stopped before its first)"

#: What a null (None) of summary.json means, by key, listed under ``null_values``
#: (:func:`se3drake.core.outputs.strict_json`): every null of summary.json is listed
#: there, a non-finite number as ``not finite (nan)``, an absent value with its meaning.
ABSENT_MEANINGS: Dict[str, str] = {
    "settling_time_s": "never settled (outside the settling band at the run's last "
                       "sample)",
    "status_reason": "none (the run completed)",
    "diverged_at_s": "the run did not diverge",
    "requested_duration_s": "no --duration (the scenario's simulation.duration)",
    "final_attitude_error_rad": "a moving reference has no hover attitude",
    "realtime_factor": "the run took no measurable wall-clock time",
    "link_delay": "the formation has no link delay",
}


#: Radius (m) of the position band used for the settling time.
SETTLING_BAND = 0.05


def settling_time(t, error, band=SETTLING_BAND):
    """First time after which ``error`` stays below ``band``; None if it never settles."""
    t = np.asarray(t, dtype=float)
    outside = np.nonzero(np.asarray(error) >= band)[0]
    if outside.size == 0:
        return float(t[0])
    last = outside[-1]
    if last == t.size - 1:
        return None
    return float(t[last + 1])


#: ||x - xbar|| below this counts as settled (m).
SETTLING_RADIUS = 0.05


def first_lap_time(reference) -> float:
    """When the tracking summary's settled part starts: one period of a closed
    reference (circle, helix, figure eight), the second waypoint's time (the first
    leg), 0 for a hover reference."""
    law = reference.check()
    if isinstance(law, (Circle, Helix)):
        return float(2.0 * np.pi / abs(law.angular_rate))
    if isinstance(law, FigureEight):
        return float(law.period)
    if isinstance(law, Waypoints):
        return float(law.breaks[1])
    return 0.0


def summarize(res: RunResult) -> Dict[str, Any]:
    """The keys of ``summary.json`` (see the README).  A diverged run's samples may be
    huge or not finite: the keys then print as null (``null_values`` says why), with no
    RuntimeWarning from numpy on the way."""
    with np.errstate(all="ignore"):
        return _summarize(res)


def _summarize(res: RunResult) -> Dict[str, Any]:
    sc = res.scenario
    xd = reference_positions(sc, res.t)
    err = np.linalg.norm(res.x - xd, axis=1)
    if len(err) == 0:            # stopped before the first logged sample
        return {"scenario": sc.name, "duration_s": 0.0, "status": res.status,
                "status_reason": res.status_reason, "reached_target": False,
                "backend": res.backend, "stepper": getattr(res, "stepper", "drake")}
    settling = settling_time(res.t, err, SETTLING_RADIUS)
    Rbar = hover_attitude(sc)
    tilt = np.degrees(np.arccos(np.clip(res.R[:, 2, 2], -1.0, 1.0)))
    duration = float(res.t[-1])
    return {
        "scenario": sc.name,
        "duration_s": duration,
        "final_position_error_m": float(err[-1]),
        "max_position_error_m": float(err.max()),
        "settling_time_s": settling,
        # to the hover attitude (a moving reference has none: null)
        "final_attitude_error_rad": (rotation_angle(Rbar.T @ res.R[-1])
                                     if _hovers(sc) else None),
        "max_thrust_N": float(res.u[:, 0].max()),
        "max_torque_Nm": float(np.linalg.norm(res.u[:, 1:4], axis=1).max()),
        "max_displacement_from_start_m": float(np.linalg.norm(res.x - res.x[0], axis=1).max()),
        "max_tilt_deg": float(tilt.max()),
        "final_speed_mps": float(np.linalg.norm(res.v[-1])),
        **run_keys(res, sc.simulation),
        "realtime_factor": float(duration / res.wall_time_s) if res.wall_time_s > 0 else None,
    } | _status_summary(res, err) | _tracking_summary(res, err) | _estimator_summary(res) \
        | _actuator_summary(res)


def _hovers(sc) -> bool:
    return sc.reference is None or isinstance(sc.reference, Hover)


def _tracking_summary(res: RunResult, err) -> Dict[str, Any]:
    """With a reference: ``rms_tracking_error_m`` and ``max_tracking_error_m`` of
    |x - x_d(t)| over the settled part (after the first lap or leg, from
    ``tracking_error_from_s``), and ``final_tracking_error_m``.  When the first lap or
    leg does not end before the run does, the window is the whole run
    (``tracking_error_from_s`` is the run's start) and ``warnings`` says so."""
    sc = res.scenario
    if sc.reference is None:
        return {}
    t0 = first_lap_time(sc.reference)
    warnings = []
    if t0 > 0 and t0 >= res.t[-1]:
        # The first lap or leg ends after the run: there is no settled part, and errors
        # "from" a time after the end would describe nothing that was flown.  The window
        # is then the whole run (start-up transient included), and the summary says so.
        lap = "leg" if type(sc.reference).__name__ == "Waypoints" else "lap"
        warnings.append(f"the first {lap} of the reference (!{type(sc.reference).__name__}) "
                        f"ends at t = {t0:g} s, not before the run's last sample "
                        f"(t = {res.t[-1]:g} s): the tracking errors are over the whole run, "
                        "start-up transient included")
        t0 = float(res.t[0])
    keep = res.t >= t0
    part = err[keep] if np.any(keep) else err[-1:]
    tt = res.t[keep] if np.any(keep) else res.t[-1:]
    if len(tt) >= 2:
        rms = float(np.sqrt(np.trapezoid(part ** 2, tt) / (tt[-1] - tt[0])))
    else:
        rms = float(part[0])
    return {"reference": type(sc.reference).__name__,
            "tracking_error_from_s": t0,
            "rms_tracking_error_m": rms,
            "max_tracking_error_m": float(part.max()),
            "final_tracking_error_m": float(err[-1]),
            "rms_tracking_error_whole_run_m": float(np.sqrt(np.trapezoid(err ** 2, res.t)
                                                            / max(res.t[-1] - res.t[0],
                                                                  1e-300)))
            if len(res.t) >= 2 else float(err[-1])} | ({"warnings": warnings} if warnings
                                                        else {})


def run_keys(res, simulation) -> Dict[str, Any]:
    """The summary keys every scenario kind shares: how the run was integrated and how
    it ended (``res`` has ``steps``, ``wall_time_s``, ``status``, ``status_reason``,
    ``requested_duration``, ``backend``)."""
    return {"integrator": simulation.integrator, "accuracy": simulation.accuracy,
            "steps": int(res.steps), "wall_time_s": float(res.wall_time_s),
            "status": res.status, "status_reason": res.status_reason,
            "requested_duration_s": (None if res.requested_duration is None
                                     else float(res.requested_duration)),
            "backend": res.backend, "stepper": getattr(res, "stepper", "drake")}


def _status_summary(res: RunResult, err) -> Dict[str, Any]:
    """``status`` (completed | stopped | diverged | interrupted), its reason, and whether
    the run reached the target (final error within ``simulation.target_tolerance``)."""
    tol = float(res.scenario.simulation.target_tolerance)
    return {"reached_target": bool(res.status == "completed" and err[-1] <= tol),
            "diverged_at_s": res.diverged_at,
            "target_tolerance_m": tol}


def _actuator_summary(res: RunResult) -> Dict[str, Any]:
    """Per command: largest |applied| value and the fraction of samples clipped;
    per actuator state: final value; the time saturated and, for the quadrotor, the
    torque its allocation dropped (:func:`~se3drake.blocks.vehicle.desaturation.saturation_summary`)
    (only with an actuator)."""
    if "applied_command" not in res.extra:
        return {}
    act = res.scenario.actuator
    out = {"actuator": type(act).__name__}
    A, C = res.extra["applied_command"], res.extra["clipped"]
    out["max_abs_command"] = {n: float(np.abs(A[:, i]).max())
                              for i, n in enumerate(act.command_names)}
    out["clipped_fraction"] = {n: float((C[:, i] > 0.5).mean())
                               for i, n in enumerate(act.command_names)}
    S = res.extra["actuator_state"]
    out["final_actuator_state"] = {n: float(S[-1, i]) for i, n in enumerate(act.state_names)}
    # time saturated and the torque the allocation dropped (se3drake.blocks.vehicle.desaturation)
    return out | saturation_summary(act, res.t, res.u, C)


def _gyro_bias(scenario):
    s = scenario.sensors
    return np.zeros(3) if s is None else np.asarray(s.gyro_bias, dtype=float)


def _estimator_summary(res: RunResult) -> Dict[str, Any]:
    """final_bias_error_radps = |b_hat - b| and final_estimate_error_rad = angle of
    R_hat^T R at the end (only with a filter in the loop)."""
    if "b_hat" not in res.extra:
        return {}
    b = _gyro_bias(res.scenario)
    return {
        "final_bias_error_radps": float(np.linalg.norm(res.extra["b_hat"][-1] - b)),
        "final_estimate_error_rad": rotation_angle(res.extra["R_hat"][-1].T @ res.R[-1]),
        "final_bias_estimate_radps": [float(v) for v in res.extra["b_hat"][-1]],
    }
