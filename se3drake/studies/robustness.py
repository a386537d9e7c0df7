"""Robustness to parametric uncertainty and wind: ``se3drake robustness``.

    se3drake robustness SCENARIO.yaml --samples N [--seed S] [--workers W] [--out DIR]
        [--force] [--duration T] [--max-wall-time S] [--oversubscribe]
        [--backend compiled|diagram] [--random-attitude] [--vary NAME=LO,HI ...]
        [--tolerance M] [--settle-by S] [--progress]
    python -m se3drake.reports.robustness_record --record     # analysis/robustness.md

Chapter 7 of the thesis leaves robustness to disturbances, drag and parametric
uncertainty open.  This study runs the scenario's closed loop many times, each
sample with plant parameters and a wind drawn from uniform ranges, and reports
which samples still converge.

The ranges (:class:`RobustnessSpec`)
    An optional top-level key of the scenario file (read here: the scenario schema
    does not know it, so :func:`load_robustness` strips it from the text before
    :func:`se3drake.scenarios.tracking.load_scenario` and parses it with ``yaml_load_typed``)::

        robustness:
          mass_scale: [0.8, 1.2]        # plant mass = scale * nominal
          inertia_scale: [0.9, 1.1]     # plant inertia = scale * nominal
          wind_speed: [0.0, 5.0]        # m/s, a constant horizontal wind...
          wind_direction_deg: [0, 360]  # ...toward this azimuth (from x toward y)
          turbulence: [0.0, 5.0]        # or a Dryden wind of this mean speed W20 (m/s)
          rotor_drag_scale: [0.5, 1.5]  # the drag's rotor-drag coefficients scaled
          gyro_bias: [-0.02, 0.02]      # rad/s, each body axis (needs an estimator)
          tolerance_m: 0.5              # converged: final distance below this
          settle_by_s: 15.0             # ...and inside it from this time on (optional)
          rotor_drag: [0.3, 0.3, 0.0]   # N s/m, the drag when the scenario has none

    A parameter that is absent is not varied (its nominal value: scale 1, no wind,
    direction 0 deg, the scenario's drag and gyro bias); ``[a, a]`` fixes it at a.
    ``--vary NAME=LO,HI`` (or ``NAME=V``, or ``NAME=off``) overrides the file.

What a sample changes (:meth:`RobustnessSetup.scenario`)
    * ``mass_scale`` scales the **plant**: ``vehicle.mass`` and every mass of the
      actuator (a coaxial helicopter's ``body_mass`` and ``moving_mass``, so that
      ``vehicle.mass`` stays their sum); ``inertia_scale`` scales ``vehicle.inertia``.
      The controller keeps the nominal values: ``controller_model`` is set to the
      scenario's model (its ``controller_model`` where given, else the vehicle's
      nominal mass, inertia and gravity; its drag model, for the drag-aware
      feed-forward, where given), so at scale 1.2 the controller's model is 20 % light.
    * ``wind_speed`` (with ``wind_direction_deg``) is a ``!ConstantWind`` of that
      horizontal velocity; ``turbulence`` a ``!DrydenWind`` (``mean_speed`` W20,
      ``direction``, ``altitude: 10 m``, a seed drawn per sample).  Either replaces
      the scenario's wind.  Wind acts only through drag: the scenario's ``drag`` is
      used when it has one, otherwise ``Drag(rotor_drag=spec.rotor_drag)`` (default
      0.3 N s/m per horizontal body axis, none vertically; ``robustness.json`` says
      which under ``drag``).  A constant wind w through the rotor drag D is, at
      hover, the constant force ``D w``.
    * ``rotor_drag_scale`` scales that drag's ``rotor_drag``; ``gyro_bias`` sets
      ``sensors.gyro_bias`` (each axis drawn in the range).  A sample whose
      parameters hold neither a wind nor a drag scale keeps the scenario's drag (or
      none).

A sample and its classification (:meth:`RobustnessSetup.record`)
    A sample starts at the scenario's initial state or, with ``--random-attitude``,
    at the Monte Carlo's random initial state of the same index
    (:func:`se3drake.studies.montecarlo_sampling.iter_initial_conditions`: attitude uniform on SO(3),
    x in xbar +- 2 m, v in +- 1 m/s, Omega in +- 1 rad/s).  The parameters come from
    their own stream, ``numpy.random.default_rng([seed, 1])``, one sample after the
    other in the order of :data:`PARAMETERS`, so sample k is the same whatever the
    number of samples or of workers.  A sample has *converged* if it ran its whole
    duration (status ``completed``: it did not raise, diverge or run out of its
    wall-clock budget) and its final distance to the target is below
    ``tolerance_m`` (and, with ``settle_by_s``, it stayed inside that ball from
    ``settle_by_s`` on).  The record keeps the final and the largest distance, the
    settling time into the ``tolerance_m`` ball (``settling_time_s``; the Monte
    Carlo's 5 cm one is ``settling_time_5cm_s``), the parameters and the distance
    on a grid of :data:`CURVE_POINTS` times (for the envelope plot; kept for the
    first :data:`ENVELOPE_SAMPLES` samples only, so the parent's memory stays small).

The machinery is the Monte Carlo's
    :func:`run_robustness` is :func:`se3drake.studies.montecarlo.run_montecarlo` with a
    :class:`~se3drake.studies.montecarlo_sampling.SampleSetup` (:class:`RobustnessSetup`): the same
    executors (a local ``ProcessPoolExecutor`` whose workers ignore SIGINT, or any
    ``concurrent.futures.Executor`` such as Dask's ``client.get_executor()``), lazy
    chunked draws, bounded submission, per-sample wall-clock budgets and divergence
    checks, Ctrl-C keeping the finished samples (``"status": "interrupted"``), the
    per-worker runner cache and the replay files ``failures/sample_*.yaml`` (each
    the sample's own perturbed scenario at its initial state:
    ``se3drake simulate`` on it replays the run).

Sweeps and predictions (the report of record, :mod:`se3drake.reports.robustness_report`)
    :func:`sweep` finds, per parameter, the first value whose run fails (a k-section
    on 1-D chains, every round's runs one :func:`run_robustness` call).
    :func:`steady_offset` / :func:`force_for_offset` / :func:`holding_limit` are the
    saturated laws' equilibria against a constant force (no integral action: every
    constant force leaves an offset), and :func:`attitude_bias_factor` the factor by
    which a horizontal force is amplified because the stages differentiate T_d along
    the modelled loop, which lacks the force (its derivation is in the docstring).

Backend: compiled, one trace per loop structure (measured)
    The numbers a sample varies (the plant's mass and inertia, the wind's velocity,
    the rotor drag, the gyro bias; the controller's model stays nominal) are
    run-time parameters of the compiled loop's generated code
    (:mod:`se3drake.run.compiled`, :mod:`se3drake.core.parameters`), not constants:
    the samples of a study share one trace and one C library, and a sample's build is
    two diagram builds and a check of the loaded code against its Diagram.  Not
    shared: ``turbulence`` (the Dryden filters are Drake ``LinearSystem`` and
    ``AffineSystem`` blocks whose matrices are constants of the code: one trace per
    mean speed and direction), the coaxial helicopter's moving and body masses
    (``mass_scale`` on Chapter 6's vehicle: the actuator model's numbers are
    constants), and a sample whose values change the structure (an entry 0 or 1, or
    two equal entries of a parameter made unequal: the nominal sample of a sweep with
    no wind, say).  Measured on this machine (2 shared cores, load average 2-2.8),
    ``se3drake robustness FILE --samples 16 --workers 1 --vary mass_scale=0.9,1.1
    --vary inertia_scale=0.9,1.1 --vary wind_speed=0,3 --vary rotor_drag_scale=0.5,1.5``
    (fresh cache; each sample with its own parameters, 20 s simulated):

    =================================  ===================  ===================
    loop                               constants (before)   parameters (now)
    =================================  ===================  ===================
    fig5_2, 600-860 steps: builds      11.7 s (16 traces    2.2 s (1 trace and
    (sum), simulation (sum), study     and compiles), 1.0   compile, median
    wall time                          s, 12.9 s            0.085 s a sample),
                                                            0.8 s, 3.1 s
    quadrotor_hover with rotors,       11.1 s, 2.6 s,       2.5 s, 2.4 s, 4.9 s
    ~2500 steps                        13.8 s
    =================================  ===================  ===================

    with the same integration steps and results (final errors equal to 2e-16), and
    2 cache files instead of 32.  The samples run on the scenario's backend
    (``compiled`` by default, ``--backend diagram`` to avoid the compiler; the
    diagram backend takes 2-4 s for fig5_2's 20 s sample and 6-12 s for the
    quadrotor's).  Samples with equal parameters (a sweep's grid point with several
    initial states) share one built loop: consecutive samples go to one task and the
    worker keeps its runners.  On the compiled integrator a worker's runner takes each
    sample of other run-time values in place (:meth:`SampleRunner.retarget`: the
    blocks' values computed as their constructors compute them, no block built), so
    its memory stays flat (0.003 MB a sample measured on fig5_2, against 0.50 MB when
    a diagram was built per sample to read them).  A built loop still costs its worker
    about 2 MB that Python does not return (1.9 MB measured for fig5_2, 2.4 MB before),
    so when the samples build (Drake's Simulator, a loop the compiled integrator does
    not take: :func:`in_place_runner`) a local pool replaces a worker after
    :data:`RECYCLE_SAMPLES` samples when a worker would run more than that
    (``ProcessPoolExecutor(max_tasks_per_child=...)``, started with ``spawn``).
"""

import copy
import dataclasses
import math
import sys
from typing import Any, Dict, Iterator, List, Optional

import numpy as np

from se3drake.blocks.environment.drag import Drag
from se3drake.blocks.environment.wind import ConstantWind, DrydenWind
from se3drake.blocks.estimation.sensors import SensorSuite
from se3drake.core.errors import InputError
from se3drake.core.geometry import rotation_to_quaternion
from se3drake.run.batch import check_stepper
from se3drake.run.simulate import check_backend
from se3drake.run.summary import settling_time
from se3drake.scenarios.robustness import RobustnessSpec, _short
from se3drake.scenarios.tracking import ControllerModel, Scenario, controller_value, validate
from se3drake.studies.montecarlo import keep_runner, run_montecarlo
from se3drake.studies.montecarlo_runner import SampleRunner
from se3drake.studies.montecarlo_sampling import SampleSetup
from se3drake.studies.montecarlo_sampling import (
    DEFAULT_POSITION_RANGE,
    DEFAULT_RATE_RANGE,
    DEFAULT_VELOCITY_RANGE,
    iter_initial_conditions,
)


#: Times (including 0 and the duration) of each sample's distance curve.
CURVE_POINTS = 101


#: Samples (by index) whose distance curve is kept for the envelope.
ENVELOPE_SAMPLES = 2000


#: Samples per task (consecutive samples: a sweep's grid point stays on one worker).
TASK_SAMPLES = 8


#: A local pool's worker is replaced after about this many samples (flat memory).
RECYCLE_SAMPLES = 200


#: Second word of the parameters' seed sequence ``[seed, PARAMETER_STREAM]``.
PARAMETER_STREAM = 1


#: Worst samples listed in robustness.json.
WORST = 10


# --------------------------------------------------------------------------
# A sample: the scenario it runs, and its record
# --------------------------------------------------------------------------
def nominal_model(scenario: Scenario) -> Dict[str, Any]:
    """The controller's model of the scenario: mass, inertia, gravity."""
    return {"mass": float(controller_value(scenario, "mass")),
            "inertia": np.asarray(controller_value(scenario, "inertia"), dtype=float).tolist(),
            "gravity": float(controller_value(scenario, "gravity"))}


def _scale_actuator_masses(actuator, s):
    """A copy of the actuator with every float field named ``*mass`` scaled by s."""
    if actuator is None or not dataclasses.is_dataclass(actuator):
        return actuator
    changes = {f.name: float(getattr(actuator, f.name)) * s
               for f in dataclasses.fields(actuator)
               if f.name.endswith("mass") and isinstance(getattr(actuator, f.name), (int, float))
               and not isinstance(getattr(actuator, f.name), bool)}
    return dataclasses.replace(actuator, **changes) if changes else actuator


def drag_of(spec: RobustnessSpec, base: Scenario):
    """(the drag the samples use, where it comes from) when wind or drag is varied."""
    if base.drag is not None:
        return copy.deepcopy(base.drag), "scenario"
    return Drag(rotor_drag=[float(d) for d in spec.rotor_drag]), "robustness.rotor_drag"


def needs_drag(spec: RobustnessSpec) -> bool:
    v = spec.varied()
    return any(k in v for k in ("wind_speed", "turbulence", "rotor_drag_scale"))


class RobustnessSetup(SampleSetup):
    """The study's :class:`~se3drake.studies.montecarlo_sampling.SampleSetup` (module doc).

    Args:
        spec: the ranges and the tolerance.
        base: the scenario (nominal).
        duration: simulated time of a sample (s).
        random_attitude: start from the Monte Carlo's random initial states instead
            of the scenario's initial state.
        position_range, velocity_range, rate_range: the Monte Carlo's boxes (with
            ``random_attitude``).
    """
    label = "Robustness"
    name_suffix = "robust"
    keep_trajectory = True

    def __init__(self, spec: RobustnessSpec, base: Scenario, duration: float,
                 random_attitude: bool = False, position_range=DEFAULT_POSITION_RANGE,
                 velocity_range=DEFAULT_VELOCITY_RANGE, rate_range=DEFAULT_RATE_RANGE):
        self.spec = spec
        self.duration = float(duration)
        self.random_attitude = bool(random_attitude)
        self.ranges = (float(position_range), float(velocity_range), float(rate_range))
        self.xbar = [float(a) for a in base.target_position]

    # -- the samples ------------------------------------------------------------------
    def fixed_initial(self, scenario: Scenario, k: int) -> Dict[str, Any]:
        """Sample k starting at the scenario's initial state."""
        ic = scenario.initial
        q = ic.quaternion if ic.quaternion is not None else \
            rotation_to_quaternion(np.asarray(ic.attitude, dtype=float)).tolist()
        d = {"index": int(k), "position": [float(a) for a in ic.position],
             "velocity": [float(a) for a in ic.velocity],
             "quaternion": [float(a) for a in q],
             "attitude": [[float(a) for a in row] for row in ic.attitude],
             "angular_velocity": [float(a) for a in ic.angular_velocity]}
        if ic.actuator_state is not None:
            d["actuator_state"] = [float(a) for a in ic.actuator_state]
        return d

    def draw(self, scenario, samples, seed, chunk, position_range=None, velocity_range=None,
             rate_range=None) -> Iterator[List[Dict[str, Any]]]:
        rng = np.random.default_rng([int(seed), PARAMETER_STREAM])
        if self.random_attitude:
            blocks = iter_initial_conditions(scenario, samples, seed, *self.ranges,
                                             chunk=chunk)
        else:
            def fixed():
                k, n = 0, int(samples)
                while k < n:
                    m = min(int(chunk), n - k)
                    yield [self.fixed_initial(scenario, k + i) for i in range(m)]
                    k += m
            blocks = fixed()
        for block in blocks:
            for ic in block:
                ic["parameters"] = self.spec.draw(rng)
            yield block

    def scenario(self, base: Scenario, sample: Dict[str, Any]) -> Scenario:
        """The sample's scenario: the plant, wind, drag and gyro bias of its
        ``parameters``, the controller's model nominal (module doc)."""
        p = sample.get("parameters") or {}
        sc = copy.deepcopy(base)
        nom = nominal_model(base)
        sc.controller_model = ControllerModel(
            mass=nom["mass"], inertia=nom["inertia"], gravity=nom["gravity"],
            drag=copy.deepcopy(getattr(base.controller_model, "drag", None)))
        s = p.get("mass_scale")
        if s is not None:
            sc.vehicle.mass = float(base.vehicle.mass) * float(s)
            sc.actuator = _scale_actuator_masses(sc.actuator, float(s))
            total = getattr(sc.actuator, "total_mass", None)
            if total is not None:        # keep vehicle.mass their sum, to the last digit
                sc.vehicle.mass = float(total)
        s = p.get("inertia_scale")
        if s is not None:
            sc.vehicle.inertia = (np.asarray(base.vehicle.inertia, dtype=float)
                                  * float(s)).tolist()
        az = float(p.get("wind_direction_deg", 0.0))
        if "wind_speed" in p:
            w = float(p["wind_speed"])
            a = math.radians(az)
            sc.wind = ConstantWind(velocity=[w * math.cos(a), w * math.sin(a), 0.0])
        elif "turbulence" in p:
            sc.wind = DrydenWind(mean_speed=float(p["turbulence"]), direction=az,
                                 altitude=float(self.spec.altitude),
                                 seed=int(p.get("turbulence_seed", 11)))
        if any(k in p for k in ("wind_speed", "turbulence", "rotor_drag_scale")):
            sc.drag = drag_of(self.spec, base)[0]
            s = p.get("rotor_drag_scale")
            if s is not None:
                sc.drag.rotor_drag = [float(d) * float(s) for d in sc.drag.rotor_drag]
        if "gyro_bias" in p:
            sc.sensors = copy.deepcopy(base.sensors) if base.sensors is not None \
                else SensorSuite()
            sc.sensors.gyro_bias = [float(b) for b in p["gyro_bias"]]
        return sc

    def record(self, rec: Dict[str, Any], sample: Dict[str, Any]) -> Dict[str, Any]:
        """The robustness record: converged by ``tolerance_m``, the settling time into
        that ball, the parameters and the distance curve (module doc)."""
        tr = rec.pop("trajectory", None)
        tol = float(self.spec.tolerance_m)
        T = self.duration
        grid = np.linspace(0.0, T, CURVE_POINTS)
        if tr is not None and len(tr["t"]):
            t = np.asarray(tr["t"], dtype=float)
            dist = np.linalg.norm(np.asarray(tr["state"])[:, 0:3] - np.asarray(self.xbar),
                                  axis=1)
        else:
            t = np.zeros(1)
            dist = np.array([rec["initial_distance_m"]])
        rec["settling_time_5cm_s"] = rec.get("settling_time_s")
        settled = settling_time(t, dist, tol)
        rec["settling_time_s"] = settled
        rec["parameters"] = sample.get("parameters") or {}
        ok = rec["error"] is None and rec["status"] == "completed" \
            and rec["final_position_error_m"] < tol
        late = (ok and self.spec.settle_by_s is not None
                and (settled is None or settled > float(self.spec.settle_by_s)))
        rec["converged"] = bool(ok and not late)
        if rec["error"] is None and rec["status"] == "completed" and not rec["converged"]:
            if late:
                rec["reason"] = (f"settled into the {tol:g} m ball at t = {settled:.4g} s, "
                                 f"after settle_by_s = {self.spec.settle_by_s:g} s")
            else:
                rec["reason"] = (f"not converged after {T:g} s: |x - xbar| = "
                                 f"{rec['final_position_error_m']:.4g} m (tolerance {tol:g} m)")
        elif rec["converged"]:
            rec["reason"] = None
        if int(sample.get("index", 0)) < ENVELOPE_SAMPLES:
            inside = grid <= t[-1] + 1e-12
            curve = np.full(grid.shape, np.nan)
            curve[inside] = np.interp(grid[inside], t, dist)
            rec["distance_curve"] = [c if math.isfinite(c) else None for c in curve.tolist()]
        return rec


# --------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------
def _pct(values) -> Dict[str, Any]:
    """n, min, p10, median, p90, max of the non-None values."""
    a = np.array([v for v in values if v is not None], dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"n": 0, "min": None, "p10": None, "median": None, "p90": None, "max": None}
    return {"n": int(a.size), "min": float(a.min()), "p10": float(np.percentile(a, 10)),
            "median": float(np.median(a)), "p90": float(np.percentile(a, 90)),
            "max": float(a.max())}


def parameter_value(name: str, value) -> Optional[float]:
    """A parameter as one number for plots and bins (the norm of a gyro bias)."""
    if value is None:
        return None
    if name == "gyro_bias":
        return float(np.linalg.norm(np.asarray(value, dtype=float)))
    return float(value)


def _by_parameter(results, varied, bins=5) -> Dict[str, Any]:
    out = {}
    for name, (lo, hi) in varied.items():
        if name == "gyro_bias":
            lo, hi = 0.0, float(np.sqrt(3.0) * max(abs(lo), abs(hi)))
        edges = np.linspace(lo, hi, bins + 1) if hi > lo else np.array([lo, hi])
        rows = []
        for i in range(len(edges) - 1):
            a, b = float(edges[i]), float(edges[i + 1])
            last = i == len(edges) - 2
            sel = [r for r in results
                   if (v := parameter_value(name, r["parameters"].get(name))) is not None
                   and a <= v and (v <= b if last else v < b)]
            rows.append({"from": a, "to": b, "samples": len(sel),
                         "converged": sum(r["converged"] for r in sel),
                         "converged_fraction": (sum(r["converged"] for r in sel) / len(sel)
                                                if sel else None)})
        out[name] = rows
    return out


def _envelope(results, duration) -> Dict[str, Any]:
    curves = [r["distance_curve"] for r in results if r.get("distance_curve")]
    t = np.linspace(0.0, duration, CURVE_POINTS).tolist()
    if not curves:
        return {"t": t, "samples": 0}
    C = np.array([[np.nan if c is None else c for c in cv] for cv in curves], dtype=float)
    out: Dict[str, Any] = {"t": t, "samples": int(C.shape[0])}
    with np.errstate(all="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for key, q in (("p10", 10), ("p50", 50), ("p90", 90)):
                out[key] = np.nanpercentile(C, q, axis=0).tolist()
            out["min"] = np.nanmin(C, axis=0).tolist()
            out["max"] = np.nanmax(C, axis=0).tolist()
    return out


def summarize(res: Dict[str, Any], setup: RobustnessSetup, scenario: Scenario
              ) -> Dict[str, Any]:
    """``robustness.json`` from :func:`~se3drake.studies.montecarlo.run_montecarlo`'s result."""
    spec = setup.spec
    results = res["results"]
    n = len(results)
    conv = [r for r in results if r["converged"]]
    varied = spec.varied()
    drag = None
    if needs_drag(spec):
        d, src = drag_of(spec, scenario)
        drag = {"source": src, "rotor_drag": [float(x) for x in d.rotor_drag],
                "thrust_scaled": bool(d.thrust_scaled), "area": float(d.area)}
    wind_model = ("ConstantWind" if "wind_speed" in varied else
                  "DrydenWind" if "turbulence" in varied else None)
    worst = sorted(results, key=lambda r: (r["converged"], -r["final_position_error_m"]))
    failures = {f["index"]: f["replay"] for f in res["failures"]}
    out: Dict[str, Any] = {
        "study": "robustness",
        "scenario": res["scenario"], "scenario_file": res["scenario_file"],
        "status": res["status"], "status_reason": res["status_reason"],
        "samples": n, "requested_samples": res["requested_samples"],
        "finished_samples": n,
        "converged": len(conv), "converged_fraction": len(conv) / n if n else None,
        "tolerance_m": float(spec.tolerance_m), "settle_by_s": spec.settle_by_s,
        "seed": res["seed"], "duration_s": res["duration_s"],
        "random_attitude": setup.random_attitude,
        "initial_state": ("random (Monte Carlo)" if setup.random_attitude
                          else "the scenario's initial state"),
        "varied": varied,
        "nominal_controller_model": nominal_model(scenario),
        "plant_nominal": {"mass": float(scenario.vehicle.mass),
                          "inertia": np.asarray(scenario.vehicle.inertia, float).tolist()},
        "drag": drag, "wind_model": wind_model,
        "wind_direction_deg_default": 0.0 if wind_model and
        "wind_direction_deg" not in varied else None,
        "final_error_m": _pct(r["final_position_error_m"] for r in results),
        "max_error_m": _pct(r["max_excursion_m"] for r in results),
        "settling_time_s": _pct(r["settling_time_s"] for r in conv),
        "raised": res["raised"], "diverged": res["diverged"],
        "budget_exceeded": res["budget_exceeded"], "sample_status": res["sample_status"],
        "worst": [{"index": r["index"], "converged": r["converged"], "status": r["status"],
                   "final_error_m": r["final_position_error_m"],
                   "max_error_m": r["max_excursion_m"], "settling_time_s": r["settling_time_s"],
                   "parameters": r["parameters"], "reason": r.get("reason"),
                   "replay": failures.get(r["index"])} for r in worst[:WORST]],
        "by_parameter": _by_parameter(results, varied),
        "envelope": _envelope(results, res["duration_s"]),
        "failures": res["failures"],
        "workers": res["workers"], "executor": res["executor"],
        "chunksize": res["chunksize"], "backend": res["backend"],
        "stepper": res.get("stepper"), "stepper_note": res.get("stepper_note"),
        "integrator": res["integrator"], "accuracy": res["accuracy"],
        "max_step_s": res["max_step_s"], "max_wall_time_s": res["max_wall_time_s"],
        "wall_time_s": res["wall_time_s"],
        "simulations_per_minute": res["simulations_per_minute"],
        "sample_wall_s": res["sample_wall_s"],
        "sample_build_s": _pct(r.get("build_s") for r in results),
        "diagrams_built": res["diagrams_built"],
        "rss_mb_first": res["rss_mb_first"], "rss_mb_last": res["rss_mb_last"],
        "rss_mb_max": res["rss_mb_max"], "rss_mb_growth": res["rss_mb_growth"],
        "cpu_count": res["cpu_count"],
    }
    if setup.random_attitude:
        out.update(position_range_m=setup.ranges[0], velocity_range_mps=setup.ranges[1],
                   rate_range_radps=setup.ranges[2])
    out["results"] = [{k: v for k, v in r.items() if k != "distance_curve"} for r in results]
    return out


def run_robustness(scenario: Scenario, spec: RobustnessSpec, samples: int, seed: int = 0, *,
                   workers: Optional[int] = None, executor=None,
                   duration: Optional[float] = None, random_attitude: bool = False,
                   backend: Optional[str] = None, max_wall_time: Optional[float] = None,
                   partial: bool = False, progress: Optional[bool] = None, stream=None,
                   scenario_file: Optional[str] = None,
                   initial_conditions: Optional[List[Dict[str, Any]]] = None,
                   chunksize: Optional[int] = None, mp_context=None,
                   sample_chunk: Optional[int] = None,
                   stepper: Optional[str] = None) -> Dict[str, Any]:
    """Run the study (module doc) and return ``robustness.json``'s dict.

    ``initial_conditions``: explicit samples (each with ``index``, an initial state
    and ``parameters``) instead of the drawn ones (the report's sweeps).  The other
    arguments are :func:`~se3drake.studies.montecarlo.run_montecarlo`'s.
    """
    stream = sys.stderr if stream is None else stream   # resolved per call
    if backend is not None:
        scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(
            scenario.simulation, backend=check_backend(backend)))
    T = float(scenario.simulation.duration if duration is None else duration)
    validate(scenario, duration=T)
    spec.check(scenario, T)
    check_against(spec, scenario, T)
    setup = RobustnessSetup(spec, scenario, T, random_attitude)
    n = len(initial_conditions) if initial_conditions is not None else int(samples)
    w = int(workers) if workers else 1
    if chunksize is None:
        chunksize = max(1, min(TASK_SAMPLES, math.ceil(n / (4 * w))))
    recycle, probe = None, None
    if executor is None and spec.varied():
        probe = in_place_runner(setup, scenario, spec, T, stepper)
        if probe is not None:
            keep_runner(probe, stepper)      # the local workers start with it (fork)
    if executor is None and w > 1 and spec.varied() and n > RECYCLE_SAMPLES * w and \
            probe is None:
        recycle = max(1, RECYCLE_SAMPLES // int(chunksize))
    res = run_montecarlo(scenario, n, seed, executor=executor, workers=workers, duration=T,
                         chunksize=chunksize, progress=progress, stream=stream,
                         scenario_file=scenario_file, initial_conditions=initial_conditions,
                         max_wall_time=max_wall_time, partial=partial, setup=setup,
                         max_tasks_per_child=recycle, mp_context=mp_context,
                         sample_chunk=sample_chunk, stepper=stepper)
    out = summarize(res, setup, scenario)
    out["diagrams_built"] += int(probe is not None)
    out["max_tasks_per_child"] = recycle
    return out


def _end_parameters(spec: RobustnessSpec, end: int) -> Dict[str, Any]:
    """A sample's ``parameters`` at the low (``end`` 0) or high (1) end of the ranges."""
    p = {}
    for name, (lo, hi) in spec.varied().items():
        v = (lo, hi)[end]
        p[name] = [v, v, v] if name == "gyro_bias" else v
    if "turbulence" in p:
        p["turbulence_seed"] = 0
    return p


def in_place_runner(setup: RobustnessSetup, scenario: Scenario, spec: RobustnessSpec,
                    duration, stepper: Optional[str] = None) -> Optional[SampleRunner]:
    """A runner of the sweep's sample at the low end of the ranges when the samples run
    on it without building anything (the compiled integrator, retargeted per sample:
    :meth:`~se3drake.studies.montecarlo_runner.SampleRunner.retargets_in_place`), else
    None: then each sample builds a diagram, and a local pool replaces its workers
    after :data:`RECYCLE_SAMPLES` (module doc)."""
    if check_stepper(stepper) != "compiled":
        return None
    sc = setup.scenario(scenario, {"parameters": _end_parameters(spec, 0)})
    runner = SampleRunner(sc, duration, stepper=stepper)
    return runner if runner.retargets_in_place() else None


def check_against(spec: RobustnessSpec, scenario: Scenario, duration):
    """The study check of a robustness spec against its scenario: the scenario
    at both ends of the varied ranges must be valid (raises InputError)."""
    setup = RobustnessSetup(spec, scenario, duration or scenario.simulation.duration)
    for end in (0, 1):
        p = _end_parameters(spec, end)
        try:
            validate(setup.scenario(scenario, {"parameters": p}), duration=duration)
        except ValueError as e:
            which = "low" if end == 0 else "high"
            raise InputError(f"robustness: the scenario at the {which} end of the ranges "
                             f"({', '.join(f'{k}={_short(v)}' for k, v in p.items())}) "
                             f"is not valid: {e}") from e


def setup_for(summary: Dict[str, Any], scenario: Scenario, spec: RobustnessSpec
              ) -> RobustnessSetup:
    """The :class:`RobustnessSetup` of a finished study (for its replay files)."""
    kw = {}
    if summary.get("random_attitude"):
        kw = dict(position_range=summary["position_range_m"],
                  velocity_range=summary["velocity_range_mps"],
                  rate_range=summary["rate_range_radps"])
    return RobustnessSetup(spec, scenario, summary["duration_s"],
                           bool(summary.get("random_attitude")), **kw)


__all__ = [
    "RobustnessSpec", "RobustnessSetup", "run_robustness", "summarize", "setup_for",
    "nominal_model"]
