"""The findings of the tracking-versus-path study, stated from its metrics.
"""

from __future__ import annotations

from typing import List

import numpy as np

from se3drake.studies.tracking_vs_path_metrics import integration_error


# -- sentences from the numbers ----------------------------------------------------------

def _m(x):
    """A length: scientific below 1 um, mm below 1 cm, cm below 1 m, else m."""
    if x is None:
        return "—"
    x = float(x)
    if x == 0:
        return "0 m"
    if abs(x) < 1e-6:
        return f"{x:.1e} m"
    if abs(x) < 0.01:
        return f"{1e3 * x:.2f} mm"
    if abs(x) < 1.0:
        return f"{100 * x:.1f} cm"
    return f"{x:.2f} m"


def _s(x):
    return "not within the run" if x is None else f"{x:.1f} s"


def _ratio(a, b):
    """'N times as far as', 'about as far as' or 'N times less far than' for a / b."""
    if a is None or b is None or b == 0:
        return "—"
    r = a / b
    if 0.9 <= r <= 1.1:
        return "about as far as"
    if r > 1:
        return f"{r:.1f} times as far as"
    return f"{1 / r:.1f} times less far than"


def _behind(x):
    return f"{_m(abs(x))} {'behind' if x >= 0 else 'ahead of'}"


def findings(rep) -> List[str]:
    """Sentences stating what the numbers show (each computed from ``rep``'s rows)."""
    st, nom, pul, onp = rep["settings"], rep["nominal"], rep["pulse"], rep["on_path"]
    V = rep["circle"]["speed"]
    out = []
    a, b = nom["path"], nom["tracking"]
    text = (f"Undisturbed, from t = {st['settled_from']:g} s on, both loops stay on the circle: "
            f"the path-following run within {_m(a['max_distance_m'])} of it and the tracking "
            f"run within {_m(b['max_distance_m'])} (and within "
            f"{_m(b['max_reference_distance_m'])} of its reference point)")
    text += (f"; from t = {st['pulse_start']:g} s on (where the pulse starts in the "
             f"pulsed runs) within {_m(a['floor_m'])} and {_m(b['floor_m'])}")
    errs = [integration_error(rep, k) for k in ("path", "tracking")]
    if None not in errs:
        chk = rep["accuracy_check"]
        text += (f", which become {_m(chk['path']['tight_value_m'])} and "
                 f"{_m(chk['tracking']['tight_value_m'])} with the integrator's accuracy "
                 f"{st['accuracy_factor']:g} times tighter")
        if all(errs):
            text += (": what is left is integration error, and converged and undisturbed "
                     "the two loops cannot be told apart by their distance to the path")
        else:
            which = " and ".join(k for k, e in zip(("path following", "tracking"), errs)
                                 if not e)
            text += f": the remainder of {which} is not (only) integration error"
    out.append(text + ".")
    p, q = pul["path"], pul["tracking"]
    f = float(np.linalg.norm(p["force_N"]))
    out.append(
        f"A {f:g} N side force for {p['pulse_end_s'] - p['pulse_start_s']:g} s pushes the "
        f"path-following loop up to {_m(p['max_distance_during_m'])} off the circle and "
        f"the tracking loop up to {_m(q['max_distance_during_m'])} while it acts (path "
        f"following is pushed {_ratio(p['max_distance_during_m'], q['max_distance_during_m'])}"
        f" tracking); when it ends they are {_m(p['distance_at_end_of_pulse_m'])} and "
        f"{_m(q['distance_at_end_of_pulse_m'])} off, and the largest distance after the end "
        f"is {_m(p['max_distance_after_m'])} and {_m(q['max_distance_after_m'])}.")
    tols = list(p["recovery_s"])
    rec = "; ".join(
        f"within {t} cm {_s(p['recovery_s'][t])} (path following) and "
        f"{_s(q['recovery_s'][t])} (tracking) after the end" for t in tols)
    out.append(f"Back to the circle: {rec}.")
    catch = q["max_speed_mps"] - V
    text = (f"Only the tracking loop has a schedule to keep: when the pulse ends it is "
            f"{_m(q['lag_at_end_of_pulse_m'])} behind its moving reference point (at most "
            f"{_m(q['max_lag_m'])}); ")
    if catch > 1e-3:
        text += (f"it catches up by flying up to {catch:.3f} m/s "
                 f"({100 * catch / V:.1f} % of the path's speed) faster than {V:g} m/s, ")
    else:
        text += f"it never flies faster than {V:g} m/s to catch up (fastest " \
                f"{q['max_speed_mps']:.3f} m/s), "
    text += (f"its lag is back within {tols[0]} cm {_s(q['lag_recovery_s'][tols[0]])} after "
             f"the end, and it ends {_behind(q['final_behind_twin_m'])} its undisturbed run. ")
    fast = p["max_speed_mps"] - V
    text += (f"Path following keeps no schedule: slowed to {p['min_speed_mps']:.3f} m/s by "
             f"the pulse, it ")
    text += ("never flies faster than the path's speed to make up the distance lost "
             f"(fastest {p['max_speed_mps']:.3f} m/s) " if fast <= 1e-3 else
             f"flies up to {fast:.3f} m/s faster than {V:g} m/s ")
    text += f"and ends {_behind(p['final_behind_twin_m'])} its undisturbed run."
    out.append(text)
    a, b = onp["path"], onp["tracking"]
    err = integration_error(rep, "path_on_path")
    ratio = b["max_distance_m"] / max(a["max_distance_m"], 1e-300)
    tight = (rep.get("accuracy_check") or {}).get("path_on_path")
    out.append(
        f"Started on the circle with the velocity tangent to it (on the path-following "
        f"manifold), {st['on_path_lag_deg']:g} degrees ({_m(b['initial_lag_m'])} of arc) "
        f"behind the reference point, the path-following loop never leaves the circle by "
        f"more than {_m(a['max_distance_m'])}"
        + ("" if tight is None else
           f" ({_m(tight['tight_value_m'])} with the accuracy {st['accuracy_factor']:g} "
           "times tighter" + (": integration error — the path is invariant under path "
                              "following, as the thesis requires)" if err else ")"))
        + f"; the tracking loop leaves it by up to {_m(b['max_distance_m'])} (at t = "
          f"{b['max_distance_time_s']:.1f} s, {ratio:.1e} times as far) on its way to the "
          "reference point"
        + (": the path is not invariant under tracking." if ratio > 1e3 else "."))
    return out
