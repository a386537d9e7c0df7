"""The bodies of the ``se3drake`` verbs (:mod:`se3drake.cli.app` parses the options and
calls them).  Each verb goes through the Python API's table of scenario kinds
(:mod:`se3drake.api.kinds`), so one body serves every kind of file.
"""

import json
import math
import sys

from se3drake.api.kinds import kind_of_file
from se3drake.cli.formation_commands import montecarlo_command
from se3drake.cli.messages import say as _say
from se3drake.cli.montecarlo_command import main as montecarlo
from se3drake.cli.robustness_command import main as robustness
from se3drake.cli.tune_command import main as tune
from se3drake.core.errors import (
    EXIT_INTERRUPTED,
    InputError,
    exit_code,
)
from se3drake.core.files import check_report_file, report_path
from se3drake.core.limits import check_duration
from se3drake.core.outputs import prepare, strict_json, write_staged
from se3drake.reports.benchmark_report import main as benchmark
from se3drake.reports.compare_report import write_comparison
from se3drake.reports.report import main as report
from se3drake.reports.reproduction import main as reproduce
from se3drake.reports.stability_report import write_report as write_stability_report
from se3drake.run.tables import output_dir
from se3drake.scenarios import library
from se3drake.studies.compare import compare


def resolve_names(args):
    """A verb's scenario arguments, each a file or a shipped name, checked before any
    output folder is made (:func:`se3drake.scenarios.library.scenario_file`)."""
    if getattr(args, "scenario", None) is not None:
        args.scenario = library.scenario_file(args.scenario)
    if getattr(args, "scenarios", None):
        args.scenarios = [library.scenario_file(s) for s in args.scenarios]


def check_options(args):
    """The options every verb shares, checked as the scenario files are: one line
    naming the option and the value."""
    d = getattr(args, "duration", None)
    if d is not None:
        check_duration(d, "--duration")
    w = getattr(args, "max_wall_time", None)
    if w is not None and not (w > 0):
        raise InputError(f"--max-wall-time must be > 0 (s), got {w!r}")


def _cmd_simulate(args):
    check_options(args)
    kind = kind_of_file(args.scenario)
    sc = kind.load(args.scenario, duration=args.duration)
    out = prepare(args.out, force=args.force, verb="simulate")   # checked before the run
    for w in kind.warnings(sc):
        _say("simulate", w)
    print(f"se3drake: {kind.describe(sc, args.duration)}", file=sys.stderr)
    res = kind.run(sc, duration=args.duration, progress=True if args.progress else None,
                   backend=args.backend, partial=True, max_wall_time=args.max_wall_time,
                   stepper=args.stepper)
    summary = kind.write(res, out, plots=not args.no_plots, meshcat=args.meshcat)
    # strict JSON, as summary.json (a non-finite number is null, listed in null_values)
    print(strict_json({k: summary.get(k) for k in kind.printed_keys(summary)}), end="")
    print(f"se3drake: wrote {', '.join(summary['files'])} to {args.out}", file=sys.stderr)
    warnings = list(summary.get("warnings", []))
    if res.status == "completed" and res.status_reason and res.status_reason not in warnings:
        warnings.append(res.status_reason)
    for w in warnings:
        _say("simulate", f"warning: {w}")
    if res.status != "completed":
        _say("simulate", f"run {res.status}: {res.status_reason}")
    return exit_code(res.status, res.budget)


def _cmd_linearize(args):
    kind = kind_of_file(args.scenario)
    sc = kind.read(args.scenario)
    out = prepare(args.out, force=args.force, verb="linearize")
    report = kind.linearize(sc, args.scenario)
    write_staged(out, lambda d: write_stability_report(report, d), summary_name="stability.json")
    print(kind.linearize_text(report))
    print(f"se3drake: wrote stability.json, stability.md, pole_map.png to {args.out}",
          file=sys.stderr)
    return 0


def _cmd_delay_margin(args):
    kind = kind_of_file(args.scenario)
    sc = kind.read(args.scenario)
    scale = kind.delay_margin_options(sc, args.scenario, args.scale_gains)
    if args.max_delay is not None and not (math.isfinite(args.max_delay)
                                           and args.max_delay > 0):
        raise InputError(f"--max-delay must be a finite number > 0 (s), got {args.max_delay}")
    out = prepare(args.out, force=args.force, verb="delay-margin")
    rep = kind.delay_margin(sc, scale_gains=scale, max_delay=args.max_delay,
                            simulate=not args.no_simulate)
    write_staged(out, lambda d: kind.write_delay_margin(rep, d),
                 summary_name="delay_margin.json")
    print(kind.delay_margin_text(rep))
    files = json.loads((out.path / "delay_margin.json").read_text()).get("files")
    print(f"se3drake: wrote {', '.join(files) if files else 'delay_margin.json'} to "
          f"{out.path}", file=sys.stderr)
    return 0


def _cmd_compare(args):
    check_options(args)
    out = output_dir(args.out, force=args.force, verb="compare")
    rows, runs, first = compare(args.scenarios, own_initial=args.own_initial,
                                duration=args.duration, backend=args.backend,
                                max_wall_time=args.max_wall_time)
    cmd = "se3drake compare " + " ".join(args.scenarios) + f" --out {args.out}"
    path = write_comparison(rows, runs, first, out, command=cmd)
    print((path / "comparison.md").read_text())
    for r in rows:                       # also in comparison.md and each row's warnings
        for w in r.get("warnings", []):
            _say("compare", f"warning: {r['scenario']}: {w}")
    statuses = [r.get("status", "completed") for r in rows]
    if len(rows) < len(args.scenarios) or "interrupted" in statuses:
        return EXIT_INTERRUPTED
    bad = [s for s in statuses if s != "completed"]
    return exit_code(bad[0]) if bad else 0


def _cmd_show(args):
    kind = kind_of_file(args.scenario)
    print(kind.show(kind.read(args.scenario)), end="")
    return 0


def _cmd_scenarios(args):
    rows = library.entries()
    width = max(len(e.name) for e in rows)
    for kind, title in (("scenario", "Scenarios"), ("vehicle", "Vehicle files "
                        "(vehicle: NAME in a scenario, e.g. vehicle: crazyflie)")):
        print(f"{title}:")
        for e in rows:
            if e.kind == kind:
                name = e.name.split("/", 1)[1] if kind == "vehicle" else e.name
                print(f"  {name:<{width}}  {e.description}")
        print()
    print("Run one by name: se3drake simulate thesis/fig5_6_quaternion_upside_down; "
          "copy one: se3drake show-scenario NAME > mine.yaml")
    return 0


def _cmd_reproduce(args):
    return reproduce(args.out, force=args.force)


def _cmd_report(args):
    return report(quick=args.quick, out=args.out)


def _cmd_benchmark(args):
    out = report_path(args.out, "analysis/benchmarks.md")
    check_report_file(out, args.force)               # before the ten-minute run
    return benchmark(out, quick=args.quick, force=args.force)


#: the Monte Carlo verb's body per scenario kind (the kinds of se3drake.api.kinds): its
#: options differ by kind (a formation draws every vehicle's attitude, serially).
MONTECARLO_BODY = {"position": montecarlo, "formation": montecarlo_command}


def _cmd_montecarlo(args):
    check_options(args)
    kind = kind_of_file(args.scenario)
    if kind.name not in MONTECARLO_BODY:
        raise kind.not_for("montecarlo", args.scenario)
    return MONTECARLO_BODY[kind.name](args)


def _cmd_robustness(args):
    return robustness(args)


def _cmd_tune(args):
    return tune(args)
