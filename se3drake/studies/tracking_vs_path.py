"""Trajectory tracking versus path following, measured (issue 12 item 4).

    python -m se3drake.reports.tracking_vs_path_report [--out analysis/tracking_vs_path.md]

The thesis's argument (Chapter 1, the introduction of Chapter 3): "the key
requirement in path following is that of invariance of the path.  Namely, if the
vehicle is initialized on the path with velocity tangent to it, the vehicle must
stay on the path at all time.  This is in contrast with the trajectory tracking
approach [...]: if the vehicle is initialized on the path but not at the same
location as the reference point, then the vehicle will leave the path [...].  Also,
if the vehicle is temporarily slowed down by a disturbance such as wind, the
reference signal will continue to move along the desired path, causing the vehicle
to catch up with it."  This module measures both halves on Table 3.1's circle
(r = 10 m in the plane x3 = 20 m, 3 m/s), flown by

* the path-following loop of Chapter 3, ``diagrams/thesis/fig3_4_path_circle_alpha3.yaml``
  (feedback linearisation, :mod:`se3drake.blocks.path_following.law`), and
* the two-stage position loop of Figure 4.1 tracking the moving point
  ``x_d(t) = (10 cos th, 10 sin th, 20)``, ``th = pi/2 - 0.3 t``, in the same direction,
  ``diagrams/tracking/circle_r10_v3.yaml`` (nested saturation in its tracking form),

both from Section 3.3's initial state (x = (0, 10, 20), v = (-1, 0, 0), Euler angles
(pi/8, pi/8, pi/2), zeta = m g).  Runs (:func:`study`):

``path``, ``tracking``
    the two files as they are (``duration`` s);
``path_pulse``, ``tracking_pulse``
    the same with a :class:`~se3drake.blocks.environment.disturbances.WrenchPulse` of ``pulse_force`` N
    during ``[pulse_start, pulse_start + pulse_duration)``, well after both have
    converged.  **Direction:** each run's own outward radial direction at the moment
    the pulse starts (from its undisturbed twin's position at ``pulse_start``), held
    fixed in the inertial frame while it acts.  At first it pushes the vehicle
    straight off the circle; as the vehicle moves on (3 m/s for 5 s is 86 degrees of
    the circle) the fixed force turns into a component against the motion, so the
    pulse also slows the vehicle down -- the thesis's "temporarily slowed down by a
    disturbance such as wind";
``path_on_path``, ``tracking_on_path``
    both loops started *on* the path-following manifold Gamma* of the circle (on the
    circle, velocity 3 m/s tangent to it, the attitude, thrust and rates of Lemma
    3.2.3, :class:`~se3drake.blocks.path_following.law.ManifoldMap`) but ``on_path_lag_deg``
    degrees of the circle behind where the reference point starts: the thesis's
    first case, "initialized on the path but not at the same location as the
    reference point".

Measured for every run, over time: the **distance to the circle as a set**,
``sqrt((sqrt(x1^2 + x2^2) - r)^2 + (x3 - 20)^2)`` (the same formula for both loops --
not the distance to the moving reference point), the **speed error** ``|v| - 3``
and the along-path speed error (the component of v along the circle's tangent in
the direction of travel, minus 3); for the tracking loop also the **distance to the
reference point** and the **along-track lag** ``r * (angle from the vehicle to the
reference point, in the direction of travel)`` (positive: behind the reference;
the phase error times r).  For the pulsed runs: the largest distance to the circle
while the pulse acts and after it ends, the time after the end of the pulse until
the distance is back within 5 cm and 1 cm for good (:func:`recovery_time`), the
largest lag, and how far behind its own undisturbed twin each run ends (along the
circle).  An accuracy check reruns the undisturbed runs and the path-following start
on the path with the integrator's accuracy 100 times tighter: what shrinks with it
is integration error, not a property of the loop.

This module computes only (a dict of numbers and time series);
:mod:`se3drake.reports.tracking_vs_path_report` renders it (``analysis/tracking_vs_path.md``
and ``analysis/figures/tracking_vs_path*.png``), and ``se3drake report`` runs it.
"""

from __future__ import annotations

import copy
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from se3drake.core.files import shipped
from se3drake.core.geometry import euler_to_rotation
from se3drake.scenarios.path import load_path_scenario
from se3drake.scenarios.tracking import load_scenario
from se3drake.studies.tracking_vs_path_findings import findings
from se3drake.studies.tracking_vs_path_metrics import (
    _max,
    _window,
    behind_twin,
    nominal_metrics,
    on_path_metrics,
    pulse_metrics,
)
from se3drake.studies.tracking_vs_path_runs import (
    circle_of,
    on_path_start,
    path_series,
    radial_pulse,
    tracking_series,
)


PATH_FILE = "diagrams/thesis/fig3_4_path_circle_alpha3.yaml"


TRACKING_FILE = "diagrams/tracking/circle_r10_v3.yaml"


#: the command that regenerates the report alone.
COMMAND = "python -m se3drake.reports.tracking_vs_path_report"


#: run keys, in the order of the report, with what each is.
RUNS = {
    "path": "path following, undisturbed",
    "tracking": "trajectory tracking, undisturbed",
    "path_pulse": "path following, side-force pulse",
    "tracking_pulse": "trajectory tracking, side-force pulse",
    "path_on_path": "path following, started on the path behind the reference point",
    "tracking_on_path": "trajectory tracking, started on the path behind the reference point",
}


@dataclass
class StudySettings:
    """What the study runs (defaults: the report of record).

    Attributes:
        duration: simulated time of every run (s).
        pulse_start, pulse_duration: the side-force pulse (s).
        pulse_force: its magnitude (N), along each run's outward radial direction at
            ``pulse_start`` (fixed in the inertial frame while it acts).
        tolerances: distances (m) for the time to come back to the circle.
        settled_from: undisturbed runs are judged from this time on (s), after the
            initial transient.
        on_path_lag_deg: the on-path start is this far (degrees of the circle) behind
            the reference point's start.
        backend: ``compiled`` or ``diagram``.
        accuracy_check: also rerun runs ``path``, ``tracking`` and ``path_on_path`` with
            the integrator's accuracy ``accuracy_factor`` times tighter, to tell the
            distance's floor after convergence (integration error, when it shrinks with
            the accuracy) from an offset of the loop (:func:`accuracy_check`).
    """
    duration: float = 60.0
    pulse_start: float = 30.0
    pulse_duration: float = 5.0
    pulse_force: float = 0.5
    tolerances: Sequence[float] = (0.05, 0.01)
    settled_from: float = 20.0
    on_path_lag_deg: float = 45.0
    backend: str = "compiled"
    accuracy_check: bool = True
    accuracy_factor: float = 100.0

    def check(self):
        for name in ("duration", "pulse_duration", "pulse_force", "settled_from"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"StudySettings.{name} must be a finite number > 0, got {v!r}")
        if not (0 < self.settled_from < self.pulse_start
                and self.pulse_start + self.pulse_duration < self.duration):
            raise ValueError(
                "StudySettings: need 0 < settled_from < pulse_start and pulse_start + "
                f"pulse_duration < duration, got settled_from={self.settled_from}, "
                f"pulse_start={self.pulse_start}, pulse_duration={self.pulse_duration}, "
                f"duration={self.duration}")
        if not self.tolerances or any(not (tol > 0) for tol in self.tolerances):
            raise ValueError(f"StudySettings.tolerances must be numbers > 0, got "
                             f"{self.tolerances!r}")
        if not (isinstance(self.accuracy_factor, (int, float)) and self.accuracy_factor > 1):
            raise ValueError(f"StudySettings.accuracy_factor must be a number > 1, got "
                             f"{self.accuracy_factor!r}")
        if not (0 < self.on_path_lag_deg < 180):
            raise ValueError(f"StudySettings.on_path_lag_deg must be in (0, 180), got "
                             f"{self.on_path_lag_deg!r}")
        return self


# -- the study -------------------------------------------------------------------------

def load_files(root=None):
    """(path-following scenario, tracking scenario) of the study's two files (under
    ``root``; None: the shipped library)."""
    where = shipped if root is None else (lambda rel: Path(root) / rel)
    return load_path_scenario(where(PATH_FILE)), load_scenario(where(TRACKING_FILE))


def check_same_start(path_scenario, tracking_scenario):
    """Both files start from Section 3.3's state (x, v, attitude, Omega); ValueError if not."""
    pi, ti = path_scenario.initial, tracking_scenario.initial
    pairs = {"position": (pi.position, ti.position), "velocity": (pi.velocity, ti.velocity),
             "angular_velocity": (pi.angular_velocity, ti.angular_velocity),
             "attitude": (euler_to_rotation(np.asarray(pi.euler, float)), ti.attitude)}
    for what, (a, b) in pairs.items():
        if not np.allclose(np.asarray(a, float), np.asarray(b, float), atol=1e-12):
            raise ValueError(f"tracking_vs_path: the two files start from different {what}: "
                             f"{np.asarray(a).tolist()} vs {np.asarray(b).tolist()}")


def run_all(settings: StudySettings, path_scenario, tracking_scenario, stream=None):
    """The six runs of the study, as Series keyed as :data:`RUNS`."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    st = settings.check()
    circle = circle_of(path_scenario, tracking_scenario)
    check_same_start(path_scenario, tracking_scenario)
    T, be = float(st.duration), st.backend
    runs = {}
    stream.write("tracking_vs_path: undisturbed runs\n")
    runs["path"] = path_series("path", path_scenario, circle, T, be, stream=stream)
    runs["tracking"] = tracking_series("tracking", tracking_scenario, circle, T, be,
                                       stream=stream)
    stream.write("tracking_vs_path: pulsed runs\n")
    for loop in ("path", "tracking"):
        pulse = radial_pulse(runs[loop], circle, st.pulse_start, st.pulse_duration,
                             st.pulse_force)
        key = f"{loop}_pulse"
        if loop == "path":
            runs[key] = path_series(key, path_scenario, circle, T, be, pulse=pulse,
                                    stream=stream)
        else:
            runs[key] = tracking_series(key, tracking_scenario, circle, T, be, pulse=pulse,
                                        stream=stream)
    stream.write("tracking_vs_path: started on the path\n")
    chi0, state0 = on_path_start(path_scenario, circle, tracking_scenario, st.on_path_lag_deg)
    runs["path_on_path"] = path_series("path_on_path", path_scenario, circle, T, be,
                                       chi0=chi0, stream=stream)
    runs["tracking_on_path"] = tracking_series("tracking_on_path", tracking_scenario, circle,
                                               T, be, initial=state0, stream=stream)
    return circle, runs


def study(settings: Optional[StudySettings] = None, root=None, stream=None) -> dict:
    """Run the study and measure it: a dict with ``settings``, ``circle``, ``files``,
    ``runs`` (the Series), ``nominal``, ``pulse`` and ``on_path`` (rows of metrics, keyed
    by run) and ``findings`` (sentences computed from those numbers)."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    st = (StudySettings() if settings is None else settings).check()
    psc, tsc = load_files(root)
    circle, runs = run_all(st, psc, tsc, stream=stream)
    tol = tuple(float(x) for x in st.tolerances)
    rep = {
        "settings": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(st).items()},
        "circle": asdict(circle),
        "files": {"path": PATH_FILE, "tracking": TRACKING_FILE},
        "command": COMMAND,
        "runs": runs,
        "nominal": {k: nominal_metrics(runs[k], st.settled_from, st.pulse_start, tol)
                    for k in ("path", "tracking")},
        "pulse": {k: pulse_metrics(runs[f"{k}_pulse"], runs[k], circle, tol)
                  for k in ("path", "tracking")},
        "on_path": {k: on_path_metrics(runs[f"{k}_on_path"]) for k in ("path", "tracking")},
        "behind_twin": {k: behind_twin(runs[f"{k}_pulse"], runs[k], circle)
                        for k in ("path", "tracking")},
        "gains": {"path_poles": asdict(psc.poles),
                  "tracking_translational": {"law": type(tsc.translational).__name__,
                                             **asdict(tsc.translational)}},
        "integration": {"path": asdict(psc.simulation), "tracking": asdict(tsc.simulation)},
        "accuracy_check": (accuracy_check(st, psc, tsc, circle, runs, stream=stream)
                           if st.accuracy_check else None),
    }
    for key, row in (rep["accuracy_check"] or {}).items():
        (rep["nominal"] if key in rep["nominal"] else rep["on_path"])[
            key.replace("_on_path", "")]["tight_accuracy_m"] = row["tight_value_m"]
    rep["findings"] = findings(rep)
    return rep


def accuracy_check(st: StudySettings, psc, tsc, circle, runs, stream=None) -> dict:
    """Runs again with the integrator's accuracy ``st.accuracy_factor`` times tighter, to
    tell integration error (it shrinks with the accuracy) from a property of the loop.

    Rows: ``path`` and ``tracking`` (undisturbed: the floor, the largest distance to the
    circle for t >= pulse_start) and ``path_on_path`` (started on the path: the largest
    distance to the circle over the run), each at both accuracies (``value_m``,
    ``tight_value_m``)."""
    stream = sys.stderr if stream is None else stream   # resolved per call
    stream.write("tracking_vs_path: accuracy check\n")
    T, be = float(st.duration), st.backend

    def tight(sc):
        out = copy.deepcopy(sc)
        out.simulation.accuracy = sc.simulation.accuracy / st.accuracy_factor
        return out
    chi0, _ = on_path_start(psc, circle, tsc, st.on_path_lag_deg)
    again = {"path": path_series("path_tight", tight(psc), circle, T, be, stream=stream),
             "tracking": tracking_series("tracking_tight", tight(tsc), circle, T, be,
                                         stream=stream),
             "path_on_path": path_series("path_on_path_tight", tight(psc), circle, T, be,
                                         chi0=chi0, stream=stream)}
    out = {}
    for key, run_ in again.items():
        sc = tsc if key == "tracking" else psc
        if key == "path_on_path":
            metric, value = "largest distance to the circle", (
                lambda s: float(np.max(s.distance)))
        else:
            metric, value = f"largest distance to the circle for t >= {st.pulse_start:g} s", (
                lambda s: _max(s.distance, _window(s, st.pulse_start)))
        out[key] = {"metric": metric, "accuracy": float(sc.simulation.accuracy),
                    "tight_accuracy": float(sc.simulation.accuracy / st.accuracy_factor),
                    "value_m": value(runs[key]), "tight_value_m": value(run_),
                    "tight_steps": int(run_.steps), "status": run_.status}
    return out
