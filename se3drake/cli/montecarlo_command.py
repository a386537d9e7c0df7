"""``se3drake montecarlo``: the verb's body (:func:`main`), called by :mod:`se3drake.cli.app`.

    se3drake montecarlo SCENARIO.yaml --samples N [--seed S] [--workers W] [--out DIR]
        [--force] [--duration T] [--max-wall-time S] [--oversubscribe]
        [--position-range P] [--velocity-range V] [--rate-range W]
        [--compare-unwinding] [--progress] [--backend compiled|diagram] [--debug]

In this order, before any sample runs:

1. the options are checked (:func:`check_options`): each bad one is an
   :class:`~se3drake.core.errors.InputError` (exit code 2, one line naming the option and
   the value);
2. the scenario is loaded and validated (with ``--duration``);
3. the number of workers is settled (:func:`settle_workers`): at most
   ``min(samples, CPUs)`` (``SE3DRAKE_MAX_WORKERS`` overrides the CPUs;
   ``--oversubscribe`` lifts that ceiling, not the one of the samples), with a
   one-line notice when it lowers ``--workers``;
4. ``--out`` is prepared (:func:`se3drake.core.outputs.prepare`): created, writable, and
   refused if it holds files se3drake did not write, unless ``--force`` (even then
   those files are not touched).

Then the study runs (:func:`se3drake.studies.montecarlo.run_montecarlo`, each sample under
the wall-clock budget ``--max-wall-time`` or ``simulation.max_wall_time``) and its
files are written through the prepared folder, ``montecarlo.json`` last.  Ctrl-C
stops the pool promptly and keeps the finished samples: ``montecarlo.json`` and
``montecarlo.md`` say ``"status": "interrupted"`` and the command exits with 130.  A
study that ran every sample says ``"status": "completed"`` and exits with 0
(samples that did not converge, diverged or ran out of their budget are results,
not errors).
"""

from __future__ import annotations

import math
import sys
from typing import Optional

from se3drake.core.errors import EXIT_INTERRUPTED, EXIT_OK, InputError
from se3drake.core.limits import check_duration, check_magnitude, cpu_count, limit
from se3drake.core.outputs import check_out_path, prepare, strict_json
from se3drake.reports.montecarlo_report import write_report
from se3drake.run.simulate import check_backend
from se3drake.run.summary import _hovers
from se3drake.scenarios.tracking import load_scenario, validate
from se3drake.scenarios.validation import check_positive, check_seed
from se3drake.studies.montecarlo import REPLAYS, run_montecarlo
from se3drake.studies.montecarlo_comparisons import unwinding_comparison
from se3drake.studies.montecarlo_sampling import (
    DEFAULT_POSITION_RANGE,
    DEFAULT_RATE_RANGE,
    DEFAULT_VELOCITY_RANGE,
)

#: the keys of ``montecarlo.json`` the command prints (stdout, JSON).
SHOWN = ("status", "measured_against", "samples", "requested_samples", "converged",
         "converged_fraction", "raised", "diverged", "budget_exceeded", "workers", "wall_time_s",
         "simulations_per_minute", "settling_time_s", "max_excursion_m", "rss_mb_first",
         "rss_mb_last", "rss_mb_max")


def _say(text):
    print(f"se3drake montecarlo: {text}", file=sys.stderr)


def _integer(value, option, minimum=1):
    if isinstance(value, bool) or value is None:
        raise InputError(f"{option} must be an integer >= {minimum}, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{option} must be an integer >= {minimum}, got {value!r}") from None
    if not (math.isfinite(v) and v.is_integer() and v >= minimum):
        raise InputError(f"{option} must be an integer >= {minimum}, got {value!r}")
    return int(v)


def check_options(args):
    """Every option of the verb, checked before anything is loaded or run: an
    InputError naming the option and the value."""
    samples = _integer(getattr(args, "samples", None), "--samples")
    top = limit("MAX_SAMPLES")
    if samples > top:
        raise InputError(f"--samples {samples} is past the ceiling {top:.6g} samples of a "
                         "study (SE3DRAKE_MAX_SAMPLES overrides it)")
    try:
        check_seed(getattr(args, "seed", 0), "--seed")
    except (TypeError, ValueError) as e:
        raise InputError(str(e) if isinstance(e, InputError) else
                         f"--seed must be an integer in [0, 2^32), got "
                         f"{getattr(args, 'seed', None)!r}") from None
    workers = getattr(args, "workers", None)
    if workers is not None:
        _integer(workers, "--workers")
    d = getattr(args, "duration", None)
    if d is not None:
        check_duration(d, "--duration")
    for option, name, unit in (("--position-range", "position_range", "m"),
                               ("--velocity-range", "velocity_range", "m/s"),
                               ("--rate-range", "rate_range", "rad/s")):
        value = getattr(args, name, None)
        if value is not None:
            check_positive(value, option, allow_zero=True)
            check_magnitude(value, option, unit)     # the drawn states stay sane
    w = getattr(args, "max_wall_time", None)
    if w is not None and not (w > 0):
        raise InputError(f"--max-wall-time must be > 0 (s), got {w!r}")
    out = getattr(args, "out", None)
    check_out_path(out)
    return samples


def settle_workers(requested: Optional[int], samples: int, oversubscribe: bool = False):
    """(workers, notice or None): ``requested`` (default: the CPUs) capped at the samples
    and, unless ``oversubscribe``, at the CPUs (``limit("MAX_WORKERS")``)."""
    cpus = int(limit("MAX_WORKERS"))
    want = cpu_count() if requested is None else int(requested)
    caps = [(samples, f"{samples} sample{'s' if samples != 1 else ''}")]
    if not oversubscribe:
        caps.append((cpus, f"{cpus} CPU{'s' if cpus != 1 else ''} "
                           "(--oversubscribe allows more)"))
    workers, why = want, None
    for cap, what in caps:
        if workers > cap:
            workers, why = cap, what
    workers = max(1, workers)
    notice = None
    if requested is not None and workers < requested:
        notice = f"--workers {requested} capped at {workers}: {why}"
    return workers, notice


def main(args) -> int:
    """Run the verb on parsed ``args`` (see :func:`se3drake.cli.app._parser`); returns the
    exit code."""

    samples = check_options(args)
    seed = int(getattr(args, "seed", 0))
    sc = load_scenario(args.scenario)
    backend = getattr(args, "backend", None)
    if backend is not None:
        import dataclasses

        sc = dataclasses.replace(sc, simulation=dataclasses.replace(
            sc.simulation, backend=check_backend(backend)))
    duration = getattr(args, "duration", None)
    validate(sc, duration=duration)
    compare_unwinding = bool(getattr(args, "compare_unwinding", False))
    if compare_unwinding and sc.tracker.representation != "quaternion":
        raise InputError("--compare-unwinding needs a quaternion loop (QuaternionPD "
                         f"tracker); {args.scenario} has {type(sc.tracker).__name__}")
    if compare_unwinding and not _hovers(sc):
        raise InputError(f"--compare-unwinding starts at rest at a hover point; "
                         f"{args.scenario}: reference (!{type(sc.reference).__name__}) "
                         "moves (run the comparison on a regulation scenario)")
    workers, notice = settle_workers(getattr(args, "workers", None), samples,
                                     bool(getattr(args, "oversubscribe", False)))
    if notice:
        _say(notice)
    out = prepare(args.out, force=bool(getattr(args, "force", False)),   # before the run
                  verb="montecarlo", claims=(REPLAYS,))
    T = duration if duration is not None else sc.simulation.duration
    max_wall_time = getattr(args, "max_wall_time", None)
    budget = max_wall_time if max_wall_time is not None else sc.simulation.max_wall_time
    print(f"se3drake: Monte Carlo of {sc.name}, {samples} samples (seed {seed}), "
          f"{T:g} s each, {workers} worker{'s' if workers != 1 else ''}"
          + (f", at most {budget:g} s of wall time per sample" if budget is not None
             and math.isfinite(budget) else ""), file=sys.stderr)
    ranges = {name: (default if getattr(args, name, None) is None else
                     float(getattr(args, name)))
              for name, default in (("position_range", DEFAULT_POSITION_RANGE),
                                    ("velocity_range", DEFAULT_VELOCITY_RANGE),
                                    ("rate_range", DEFAULT_RATE_RANGE))}
    res = run_montecarlo(sc, samples, seed, workers=workers, duration=duration, **ranges,
                         progress=True if getattr(args, "progress", False) else None,
                         scenario_file=args.scenario, max_wall_time=max_wall_time,
                         partial=True, stepper=getattr(args, "stepper", None))
    if res.get("stepper_note"):
        _say(f"the compiled integrator does not take this loop ({res['stepper_note']}): "
             "Drake's Simulator stepped the samples")
    unw = None
    if compare_unwinding and res["status"] == "completed":
        try:
            unw = unwinding_comparison(sc)
        except KeyboardInterrupt:
            res["status"] = "interrupted"
            res["status_reason"] = ("interrupted (Ctrl-C) during the unwinding comparison, "
                                    f"after all {res['samples']} samples")
    paths = write_report(res, out, sc, unwinding=unw)
    shown = {k: res.get(k) for k in SHOWN}
    shown["failures"] = len(res["failures"])
    if unw is not None:
        shown["unwinding"] = {s: {"angle_travelled_rad": r["angle_travelled_rad"],
                                  "max_excursion_m": r["max_excursion_m"]}
                              for s, r in unw["laws"].items()}
    print(strict_json(shown), end="")
    print(f"se3drake: wrote {paths['json'].name}, {paths['md'].name}, {paths['png'].name}"
          + (f" and {len(paths['failures'])} failure scenarios in failures/"
             if paths["failures"] else "") + f" to {args.out}", file=sys.stderr)
    if res["status"] == "interrupted":
        _say(f"{res['status_reason']}; the finished samples are in {paths['json']}")
        return EXIT_INTERRUPTED
    return EXIT_OK


__all__ = ["main", "check_options", "settle_workers", "SHOWN"]
