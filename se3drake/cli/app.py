"""The ``se3drake`` command line.

    se3drake simulate [SCENARIO.yaml] [--out DIR] [--duration S] [--meshcat] [--no-plots]
    se3drake linearize [SCENARIO.yaml] [--out DIR]
    se3drake delay-margin SCENARIO.yaml [--out DIR] [--scale-gains NAME=f1,f2,...]
                          [--max-delay S] [--no-simulate]
    se3drake compare A.yaml B.yaml ... [--out DIR]
    se3drake reproduce [--out analysis/thesis_reproduction.md]
    se3drake benchmark [--out analysis/benchmarks.md]
    se3drake montecarlo SCENARIO.yaml --samples N [--seed S] [--workers W] [--out DIR] ...
    se3drake show-scenario [SCENARIO.yaml]

With no scenario, ``simulate`` runs the embedded default (thesis Figure 5.2).
"""

import argparse
import json
import math
import os
import sys

from se3drake.cli.formation_commands import montecarlo_command
from se3drake.cli.montecarlo_command import main as montecarlo
from se3drake.cli.robustness_command import add_parser as _robustness_parser
from se3drake.api.kinds import kind_of_file
from se3drake.core._system import SingularConfigurationError
from se3drake.core.errors import (
    EXIT_INPUT,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_STOPPED,
    InputError,
    exit_code,
)
from se3drake.core.files import check_report_file, checkout_root, report_path
from se3drake.core.limits import check_duration
from se3drake.core.outputs import prepare, strict_json, write_staged
from se3drake.reports.benchmark_report import main as benchmark
from se3drake.reports.compare_report import write_comparison
from se3drake.reports.report import main as report
from se3drake.reports.reproduction import main as reproduce
from se3drake.reports.stability_report import write_report as write_stability_report
from se3drake.run.tables import output_dir
from se3drake.studies.compare import compare


def check_options(args):
    """The options every verb shares, checked as the scenario files are: one line
    naming the option and the value."""
    d = getattr(args, "duration", None)
    if d is not None:
        check_duration(d, "--duration")
    w = getattr(args, "max_wall_time", None)
    if w is not None and not (w > 0):
        raise InputError(f"--max-wall-time must be > 0 (s), got {w!r}")


def _say(verb, text):
    print(f"se3drake {verb}: {text}", file=sys.stderr)


def _cmd_simulate(args):
    check_options(args)
    kind = kind_of_file(args.scenario)
    sc = kind.load(args.scenario, duration=args.duration)
    out = prepare(args.out, force=args.force)             # checked before the run
    for w in kind.warnings(sc):
        _say("simulate", w)
    print(f"se3drake: {kind.describe(sc, args.duration)}", file=sys.stderr)
    res = kind.run(sc, duration=args.duration, progress=True if args.progress else None,
                   backend=args.backend, partial=True, max_wall_time=args.max_wall_time)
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
    out = prepare(args.out, force=args.force)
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
    out = prepare(args.out, force=args.force)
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
    out = output_dir(args.out, force=args.force)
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


def _cmd_reproduce(args):
    return reproduce(args.out, force=args.force)


def _cmd_report(args):
    if checkout_root() is None:      # the reports of record and diagrams/ are a checkout's
        raise InputError("report: regenerates analysis/ of a source checkout, and se3drake "
                         "runs from an installed package; run it from a checkout (pip "
                         "install -e .) or use simulate/compare/linearize with --out")
    return report(quick=args.quick)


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


def _backend_option(parser):
    parser.add_argument("--backend", choices=("compiled", "diagram"), default=None,
                        help="compiled: the loop's continuous part as one generated, "
                        "compiled block (fast); diagram: every block a Python LeafSystem "
                        "(default: the scenario's simulation.backend, compiled unless set)")


def _common(parser, out=None, budget=False):
    """Options every verb shares."""
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error (also SE3DRAKE_DEBUG=1)")
    if out is not None:
        parser.add_argument("--out", default=out, help=f"output directory (default: {out})")
        parser.add_argument("--force", action="store_true",
                            help="write into a folder that holds files se3drake did not "
                            "write (only se3drake's own files are replaced)")
    if budget:
        parser.add_argument("--max-wall-time", type=float, default=None, metavar="S",
                            help="wall-clock budget per run (s; default: the scenario's "
                            "simulation.max_wall_time)")


def _debug(args) -> bool:
    return bool(getattr(args, "debug", False)) or os.environ.get("SE3DRAKE_DEBUG", "") \
        not in ("", "0")


def main(argv=None):
    """The ``se3drake`` command; returns its exit code (:mod:`se3drake.core.errors`)."""
    p = _parser()
    args = p.parse_args(argv)
    try:
        return args.func(args)
    except InputError as e:
        if _debug(args):
            raise
        _say(args.command, e)
        return EXIT_INPUT
    except KeyboardInterrupt:
        if _debug(args):
            raise
        _say(args.command, "interrupted (Ctrl-C); nothing more was written")
        return EXIT_INTERRUPTED
    except SingularConfigurationError as e:
        if _debug(args):
            raise
        _say(args.command, f"run stopped: {e}")
        return EXIT_STOPPED
    except ValueError as e:          # a law's check() on a value the schema allowed
        if _debug(args):
            raise
        _say(args.command, e)
        return EXIT_INPUT
    except Exception as e:  # noqa: BLE001 - never a traceback for a user
        if _debug(args):
            raise
        first = (str(e).strip().splitlines() or [""])[0]
        _say(args.command, f"internal error: {type(e).__name__}: {first} (this is a bug; "
             "rerun with --debug for the traceback and report it)")
        return EXIT_INTERNAL


def _parser():
    p = argparse.ArgumentParser(prog="se3drake", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="run a scenario and write trajectory.csv, "
                       "summary.json and plots")
    s.add_argument("scenario", nargs="?", default=None,
                   help="scenario YAML (default: the embedded thesis Figure 5.2 case)")
    _common(s, out="out", budget=True)
    s.add_argument("--duration", type=float, default=None, help="simulated time (s)")
    s.add_argument("--meshcat", action="store_true",
                   help="also write animation.html (Meshcat replay, opens offline)")
    s.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    s.add_argument("--progress", action="store_true", help="always show progress")
    _backend_option(s)
    s.set_defaults(func=_cmd_simulate)

    lz = sub.add_parser("linearize", help="eigenvalue stability report at hover, reduced "
                        "to the tangent space of the state manifold")
    lz.add_argument("scenario", nargs="?", default=None)
    _common(lz, out="out")
    lz.set_defaults(func=_cmd_linearize)

    dmg = sub.add_parser("delay-margin", help="sampled-data loop with a delayed "
                         "sample-and-hold: exact discretisation, largest stable delay")
    dmg.add_argument("scenario", help="scenario YAML with sample_and_hold: {period, delay, "
                     "channels}")
    _common(dmg, out="out/delay_margin")
    dmg.add_argument("--scale-gains", default=None, metavar="NAME=f1,f2,...",
                     help="a gain's dotted scenario field (tracker.KR, translational.K1, "
                     "...) and scale factors: the margin per factor")
    dmg.add_argument("--max-delay", type=float, default=None,
                     help="end of the delay scan (s; default max(50 h, 4 d))")
    dmg.add_argument("--no-simulate", action="store_true",
                     help="skip the simulation cross-check")
    dmg.set_defaults(func=_cmd_delay_margin)

    c = sub.add_parser("compare", help="run scenarios from the same initial condition and "
                       "tabulate settling, errors, tilt and control effort")
    c.add_argument("scenarios", nargs="+")
    _common(c, out="out/compare", budget=True)
    c.add_argument("--duration", type=float, default=None)
    c.add_argument("--own-initial", action="store_true",
                   help="keep each file's initial condition (default: the first file's)")
    _backend_option(c)
    c.set_defaults(func=_cmd_compare)

    r = sub.add_parser("reproduce", help="regenerate analysis/thesis_reproduction.md")
    r.add_argument("--out", default=None,
                   help="the report (a relative path is relative to the current folder; "
                   "default: analysis/thesis_reproduction.md of the checkout)")
    r.add_argument("--force", action="store_true",
                   help="replace --out even if se3drake did not write it")
    _common(r)
    r.set_defaults(func=_cmd_reproduce)

    b = sub.add_parser("benchmark", help="diagram vs fused-numpy speed; writes "
                       "analysis/benchmarks.md")
    b.add_argument("--out", default=None,
                   help="the report (a relative path is relative to the current folder; "
                   "default: analysis/benchmarks.md of the checkout)")
    b.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    b.add_argument("--force", action="store_true",
                   help="replace --out even if se3drake did not write it")
    _common(b)
    b.set_defaults(func=_cmd_benchmark)

    mc = sub.add_parser("montecarlo", help="almost-global stability by Monte Carlo: random "
                        "initial states, convergence fraction, replayable failures")
    mc.add_argument("scenario", help="scenario YAML (its initial state is ignored)")
    mc.add_argument("--samples", type=int, required=True, help="number of initial states")
    mc.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    mc.add_argument("--workers", type=int, default=None,
                    help="worker processes (default: CPU count; 1 = serial, in-process)")
    _common(mc, out="out/montecarlo", budget=True)
    mc.add_argument("--oversubscribe", action="store_true",
                    help="allow more workers than CPUs (default: capped at the CPUs and the "
                    "samples)")
    mc.add_argument("--duration", type=float, default=None,
                    help="simulated time per sample (default: the scenario's)")
    mc.add_argument("--position-range", type=float, default=2.0,
                    help="x uniform in target +- P per axis (m, default 2)")
    mc.add_argument("--velocity-range", type=float, default=1.0,
                    help="v uniform in +- V per axis (m/s, default 1)")
    mc.add_argument("--rate-range", type=float, default=1.0,
                    help="Omega uniform in +- W per axis (rad/s, default 1)")
    mc.add_argument("--compare-unwinding", action="store_true",
                    help="also compare QuaternionPD sign 'wen' and 'short_way' from a start "
                    "near eta = -1 (quaternion loops)")
    mc.add_argument("--progress", action="store_true", help="always show progress")
    _backend_option(mc)
    mc.set_defaults(func=_cmd_montecarlo)

    _robustness_parser(sub, _common)

    rp = sub.add_parser("report", help="regenerate the reports of record under analysis/ "
                        "(stability of every diagram, comparisons, reproduction, Monte Carlo)")
    rp.add_argument("--quick", action="store_true",
                    help="skip the Monte Carlo and robustness studies")
    _common(rp)
    rp.set_defaults(func=_cmd_report)

    v = sub.add_parser("show-scenario", help="print a scenario with all defaults filled in")
    v.add_argument("scenario", nargs="?", default=None)
    _common(v)
    v.set_defaults(func=_cmd_show)

    return p


if __name__ == "__main__":
    sys.exit(main())
