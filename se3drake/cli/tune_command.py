"""``se3drake tune``: the verb's body (:func:`main`; its parser is
:mod:`se3drake.cli.tune_options`).

    se3drake tune SCENARIO [--free NAME ...] [--weights NAME=V,...] [--samples N]
        [--held-out N] [--seed S] [--iterations N] [--max-evaluations N] [--duration T]
        [--workers W]
        [--robustness] [--bounds LO,HI] [--max-thrust N] [--max-torque NM]
        [--delay-margin-factor F] [--out DIR] [--force] [--debug]

The settings are the file's ``tune:`` key (:mod:`se3drake.scenarios.tune`), each
overridden by its option.  Before anything runs, the options, the file, the names of
``--free`` and the weights are checked (exit code 2, one line naming what and where),
then ``--out`` is prepared.  The study is :func:`se3drake.studies.tune.tune`; its files
(:mod:`se3drake.reports.tune_report`): ``tuned_scenario.yaml``, ``cost.png``,
``tune.md``, ``tune.json`` (last).  Ctrl-C returns the best feasible point so far and
exits with 130; no point passing every check is exit code 3 (nothing tuned: the files
say what each candidate broke).
"""

from __future__ import annotations

import dataclasses
import sys

from se3drake.api.kinds import kind_of_file
from se3drake.core.errors import EXIT_INTERRUPTED, EXIT_OK, EXIT_STOPPED, InputError
from se3drake.core.outputs import prepare, strict_json
from se3drake.reports.tune_report import write_report
from se3drake.scenarios.tracking import load_robustness
from se3drake.scenarios.tune import parse_weights, read_tune
from se3drake.scenarios.validation import read_scenario_text
from se3drake.studies.tune import check_tunable, tune
from se3drake.studies.tune_gains import free_gains

#: the keys of ``tune.json`` printed on stdout.
SHOWN = ("status", "cost_before", "cost_after", "gains_before", "gains_after",
         "active_constraints", "runs", "held_out_runs", "wall_s")

#: option -> TuneSpec field, for the numeric options.
OPTIONS = {"samples": "samples", "held_out": "held_out", "seed": "seed",
           "iterations": "iterations", "max_evaluations": "max_evaluations",
           "duration": "duration", "workers": "workers",
           "max_thrust": "max_thrust", "max_torque": "max_torque",
           "delay_margin_factor": "delay_margin_factor"}


def settings(args, file_spec):
    """The file's spec with the options over it, checked (InputError naming the option)."""
    changes = {field: getattr(args, opt) for opt, field in OPTIONS.items()
               if getattr(args, opt, None) is not None}
    if getattr(args, "robustness", False):
        changes["robustness"] = True
    if getattr(args, "free", None):
        changes["free"] = [n.strip() for item in args.free for n in item.split(",")
                           if n.strip()]
    if getattr(args, "bounds", None):
        try:
            changes["bounds"] = [float(x) for x in args.bounds.split(",")]
        except ValueError:
            raise InputError(f"--bounds {args.bounds!r}: write LO,HI (e.g. 0.2,5)") from None
    try:
        spec = dataclasses.replace(file_spec, **changes).check()
    except InputError as e:
        msg = str(e)
        for opt, field in list(OPTIONS.items()) + [("bounds", "bounds"), ("free", "free")]:
            if msg.startswith(f"tune.{field} ") and field in changes:
                msg = f"--{opt.replace('_', '-')}" + msg[len(f"tune.{field}"):]
                break
        raise InputError(msg) from e
    return parse_weights(getattr(args, "weights", None), spec)


def main(args) -> int:
    """Run the verb on parsed ``args``; returns the exit code."""
    kind = kind_of_file(args.scenario)
    if kind.name != "position":
        raise kind.not_for("tune", args.scenario)
    sc, rspec = load_robustness(args.scenario)
    spec = settings(args, read_tune(args.scenario))
    free_gains(sc, spec.free)                # a bad --free name before any folder is made
    check_tunable(sc, spec, rspec)
    out = prepare(args.out, force=bool(getattr(args, "force", False)), verb="tune")
    print(f"se3drake: tuning {sc.name}: {1 + spec.samples} runs"
          f"{' (robustness ranges drawn)' if spec.robustness else ''}, SNOPT, at most "
          f"{spec.iterations} major iterations", file=sys.stderr)
    res = tune(sc, spec, robustness=rspec)
    res["source"] = str(args.scenario)
    paths = write_report(res, out, spec, read_scenario_text(args.scenario))
    print(strict_json({k: res.get(k) for k in SHOWN}), end="")
    print(f"se3drake: wrote {', '.join(p.name for p in paths.values())} to {args.out}",
          file=sys.stderr)
    if res["status"] == "interrupted":
        print("se3drake tune: interrupted (Ctrl-C): the best feasible point so far is in "
              f"{paths['json']}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if res.get("gains_after") is None:
        print("se3drake tune: no evaluated point passed every check; nothing tuned (see "
              f"{paths['md']})", file=sys.stderr)
        return EXIT_STOPPED
    return EXIT_OK


__all__ = ["main", "settings", "SHOWN"]
