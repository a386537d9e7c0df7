"""``se3drake robustness``: the verb's body (:func:`main`) and its parser
(:func:`add_parser`), registered by :mod:`se3drake.cli.app`.

    se3drake robustness SCENARIO.yaml --samples N [--seed S] [--workers W] [--out DIR]
        [--force] [--duration T] [--max-wall-time S] [--oversubscribe]
        [--backend compiled|diagram] [--random-attitude] [--vary NAME=LO,HI ...]
        [--tolerance M] [--settle-by S] [--progress] [--debug]

The ranges are the scenario file's ``robustness:`` key (:mod:`se3drake.studies.robustness`),
each overridable with ``--vary`` (``mass_scale=0.8,1.2``; ``NAME=V`` fixes a value,
``NAME=off`` stops varying it).  In this order, before any sample runs, as for
``se3drake montecarlo`` (:mod:`se3drake.cli.montecarlo_command`):

1. the options are checked (:func:`check_options`): each bad one is an
   :class:`~se3drake.core.errors.InputError` (exit code 2, one line naming the option and
   the value);
2. the scenario and its ranges are loaded and checked together (a bad range names
   ``robustness.<field>``);
3. the workers are capped at the samples and the CPUs (``--oversubscribe``);
4. ``--out`` is prepared (:func:`se3drake.core.outputs.prepare`): a folder holding files
   se3drake did not write is refused unless ``--force``.

Then the study runs (:func:`se3drake.studies.robustness.run_robustness`) and its files are
written (:func:`se3drake.reports.robustness_report.write_report`), ``robustness.json`` last.
Ctrl-C keeps the finished samples: ``"status": "interrupted"``, exit code 130; a
study that ran every sample exits with 0 (samples that did not converge are
results, not errors).
"""

from __future__ import annotations

import math
import sys

from se3drake.cli.montecarlo_command import check_options as montecarlo_options
from se3drake.cli.montecarlo_command import settle_workers
from se3drake.core.errors import EXIT_INTERRUPTED, EXIT_OK, InputError
from se3drake.core.outputs import prepare, strict_json
from se3drake.reports.robustness_report import write_report
from se3drake.run.simulate import check_backend
from se3drake.scenarios.robustness import parse_vary, with_overrides
from se3drake.scenarios.tracking import load_robustness, validate
from se3drake.studies.montecarlo import REPLAYS
from se3drake.studies.robustness import check_against, run_robustness

#: the keys of ``robustness.json`` the command prints (stdout, JSON).
SHOWN = ("status", "samples", "requested_samples", "converged", "converged_fraction",
         "tolerance_m", "varied", "final_error_m", "max_error_m", "settling_time_s",
         "raised", "diverged", "budget_exceeded", "workers", "backend", "wall_time_s",
         "simulations_per_minute")


def _say(text):
    print(f"se3drake robustness: {text}", file=sys.stderr)


def check_options(args):
    """Every option, checked before anything is loaded or run (InputError naming the
    option and the value); returns the number of samples."""
    samples = montecarlo_options(args)
    parse_vary(getattr(args, "vary", None))
    for option, name, minimum in (("--tolerance", "tolerance", None),
                                  ("--settle-by", "settle_by", 0.0)):
        v = getattr(args, name, None)
        if v is None:
            continue
        ok = isinstance(v, (int, float)) and math.isfinite(v) and \
            (v > 0 if minimum is None else v >= minimum)
        if not ok:
            bound = "> 0" if minimum is None else ">= 0"
            raise InputError(f"{option} must be a finite number {bound}, got {v!r}")
    return samples


def _located(e, scenario, vary):
    """The spec's error ``e`` located where its value came from: the file's ranges were
    checked when it was loaded, so a ``robustness.<name>`` overridden by ``--vary`` is
    the option's (``--vary <name> ...``); the rest is the file's."""
    msg = str(e)
    given = [n for n, r in parse_vary(vary).items() if r is not None]
    for name in given:
        key = f"robustness.{name}"
        if msg.startswith(key) and msg[len(key):len(key) + 1] in (" ", ":"):
            return InputError(f"--vary {name}{msg[len(key):]}")
    if given:
        msg += f" (the file's robustness: ranges with --vary {', '.join(given)})"
    return InputError(f"{scenario}: {msg}")


def main(args) -> int:
    """Run the verb on parsed ``args``; returns the exit code."""

    samples = check_options(args)
    seed = int(getattr(args, "seed", 0))
    sc, spec = load_robustness(args.scenario)
    spec = with_overrides(spec, getattr(args, "vary", None), getattr(args, "tolerance", None),
                          getattr(args, "settle_by", None))
    backend = getattr(args, "backend", None)
    if backend is not None:
        import dataclasses

        sc = dataclasses.replace(sc, simulation=dataclasses.replace(
            sc.simulation, backend=check_backend(backend)))
    duration = getattr(args, "duration", None)
    validate(sc, duration=duration)
    T = float(duration if duration is not None else sc.simulation.duration)
    settle_by = getattr(args, "settle_by", None)
    if settle_by is not None and settle_by > T:
        raise InputError(f"--settle-by {settle_by:g} is after the end of the run ({T:g} s)")
    try:
        spec.check(sc, T)
        check_against(spec, sc, T)
    except InputError as e:
        raise _located(e, args.scenario, getattr(args, "vary", None)) from e
    workers, notice = settle_workers(getattr(args, "workers", None), samples,
                                     bool(getattr(args, "oversubscribe", False)))
    if notice:
        _say(notice)
    out = prepare(args.out, force=bool(getattr(args, "force", False)),   # before the run
                  verb="robustness", claims=(REPLAYS,))
    max_wall_time = getattr(args, "max_wall_time", None)
    varied = spec.varied()
    print(f"se3drake: robustness of {sc.name}, {samples} samples (seed {seed}), {T:g} s each, "
          f"{workers} worker{'s' if workers != 1 else ''}; varied: "
          + (", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in varied.items())
             or "nothing (the nominal loop)"), file=sys.stderr)
    res = run_robustness(sc, spec, samples, seed, workers=workers, duration=T,
                         random_attitude=bool(getattr(args, "random_attitude", False)),
                         max_wall_time=max_wall_time, partial=True,
                         progress=True if getattr(args, "progress", False) else None,
                         scenario_file=args.scenario, stepper=getattr(args, "stepper", None))
    if res.get("stepper_note"):
        _say(f"the compiled integrator does not take this loop ({res['stepper_note']}): "
             "Drake's Simulator stepped the samples")
    paths = write_report(res, out, sc, spec)
    shown = {k: res.get(k) for k in SHOWN}
    shown["failures"] = len(res["failures"])
    print(strict_json(shown), end="")
    print(f"se3drake: wrote {paths['json'].name}, {paths['md'].name}, "
          f"{paths['success_png'].name}, {paths['envelope_png'].name}"
          + (f" and {len(paths['failures'])} failure scenarios in failures/"
             if paths["failures"] else "") + f" to {args.out}", file=sys.stderr)
    if res["status"] == "interrupted":
        _say(f"{res['status_reason']}; the finished samples are in {paths['json']}")
        return EXIT_INTERRUPTED
    return EXIT_OK


__all__ = [
    "main", "check_options", "SHOWN"]
