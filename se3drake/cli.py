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
import os
import sys
from pathlib import Path

from .errors import (EXIT_BUDGET, EXIT_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, STATUS_EXIT,
                     InputError)


def check_options(args):
    """The options every verb shares, checked as the scenario files are: one line
    naming the option and the value."""
    from .simulate import check_duration
    d = getattr(args, "duration", None)
    if d is not None:
        check_duration(d, "--duration")
    w = getattr(args, "max_wall_time", None)
    if w is not None and not (w > 0):
        raise InputError(f"--max-wall-time must be > 0 (s), got {w!r}")


def exit_code(status, budget=False):
    """The command's exit code for a summary's ``status``."""
    if status == "stopped" and budget:
        return EXIT_BUDGET
    return STATUS_EXIT[status]


def _say(verb, text):
    print(f"se3drake {verb}: {text}", file=sys.stderr)


def _cmd_simulate(args):
    check_options(args)
    if args.scenario is not None and Path(args.scenario).is_file():
        from .kinds import scenario_kind
        from .validation import read_scenario_text
        kind = scenario_kind(read_scenario_text(args.scenario))
        if kind == "formation":
            from .formation_scenario import simulate_command as formation_simulate
            return formation_simulate(args)
        if kind == "path":
            from .path_scenario import simulate_command
            return simulate_command(args)
    from .scenario import load_scenario, validate
    from .simulate import output_dir, run, write_outputs
    sc = load_scenario(args.scenario)
    validate(sc, duration=args.duration)
    out = output_dir(args.out, force=args.force)          # checked before the run
    print(f"se3drake: running {sc.name} for "
          f"{args.duration if args.duration is not None else sc.simulation.duration:g} s "
          f"({sc.vehicle.representation} plant, {type(sc.translational).__name__} -> "
          f"{type(sc.extraction).__name__} -> {type(sc.tracker).__name__})", file=sys.stderr)
    res = run(sc, duration=args.duration, progress=True if args.progress else None,
              backend=args.backend, partial=True, max_wall_time=args.max_wall_time)
    summary = write_outputs(res, out, plots=not args.no_plots, meshcat=args.meshcat)
    keys = ("status", "reached_target", "final_position_error_m", "max_position_error_m",
            "settling_time_s", "final_attitude_error_rad", "max_thrust_N", "max_torque_Nm",
            "wall_time_s")
    if "rms_tracking_error_m" in summary:       # a reference: the error to x_d(t)
        keys += ("reference", "tracking_error_from_s", "rms_tracking_error_m",
                 "max_tracking_error_m")
    # strict JSON, as summary.json (a non-finite number is null, listed in null_values)
    from .outputs import strict_json
    print(strict_json({k: summary.get(k) for k in keys}), end="")
    print(f"se3drake: wrote {', '.join(summary['files'])} to {args.out}", file=sys.stderr)
    for w in summary.get("warnings", []):
        _say("simulate", f"warning: {w}")
    if res.status != "completed":
        _say("simulate", f"run {res.status}: {res.status_reason}")
    return exit_code(res.status, res.budget)


def _cmd_linearize(args):
    from .formation_scenario import is_formation_file
    if args.scenario is not None and is_formation_file(args.scenario):
        from .formation_analysis import linearize_command
        return linearize_command(args)
    from .outputs import prepare, write_staged
    from .scenario import load_scenario
    from .stability import linearize_scenario, write_report
    sc = load_scenario(args.scenario)
    out = prepare(args.out, force=args.force)
    try:
        report = linearize_scenario(sc)
    except InputError as e:           # a number the linearisation overflows on
        raise InputError(f"{args.scenario}: {e}" if args.scenario else str(e)) from e
    write_staged(out, lambda d: write_report(report, d), summary_name="stability.json")
    print(f"{report['scenario']}: {report['verdict']} (spectral abscissa "
          f"{report['spectral_abscissa']:.4g} 1/s, {len(report['eigenvalues'])} tangent "
          f"eigenvalues, {len(report['spurious_eigenvalues'])} spurious normal ones)")
    print(f"se3drake: wrote stability.json, stability.md, pole_map.png to {args.out}",
          file=sys.stderr)
    return 0


def _cmd_delay_margin(args):
    import math
    from .formation_scenario import is_formation_file
    if is_formation_file(args.scenario):
        from .formation_analysis import delay_margin_command
        return delay_margin_command(args)
    from .delay_margin import delay_margin_report, parse_scale_gains
    from .delay_margin_report import write_report
    from .outputs import prepare, write_staged
    from .scenario import load_scenario
    sc = load_scenario(args.scenario)
    scale = parse_scale_gains(args.scale_gains, sc) if args.scale_gains else None
    if args.max_delay is not None and not (math.isfinite(args.max_delay)
                                           and args.max_delay > 0):
        raise InputError(f"--max-delay must be a finite number > 0 (s), got {args.max_delay}")
    out = prepare(args.out, force=args.force)
    rep = delay_margin_report(sc, scale_gains=scale, max_delay=args.max_delay,
                              simulate=not args.no_simulate)
    write_staged(out, lambda d: write_report(rep, d), summary_name="delay_margin.json")
    out = out.path
    ms = rep["max_stable_delay_s"]
    margin = ("unstable at zero delay" if ms is None else
              f"max stable delay {1e3 * ms:.3f} ms"
              + (" (scan limit)" if rep["margin"]["bounded_by_scan_limit"] else ""))
    print(f"{rep['scenario']}: {margin} (h = {1e3 * rep['sample_period_s']:g} ms); at the "
          f"scenario's delay {1e3 * rep['scenario_delay_s']:g} ms: "
          f"{'stable' if rep['stable_at_scenario_delay'] else 'unstable'}, spectral radius "
          f"{rep['spectral_radius_at_scenario_delay']:.6f}")
    for row in rep.get("curve", []):
        v = row["max_stable_delay_s"]
        print(f"  {row['field']} x {row['scale']:g}: "
              + ("—" if v is None else f"{1e3 * v:.3f} ms")
              + (f" ({row['error']})" if row.get("error") else ""))
    sim = rep.get("simulation_check") or {}
    for r in sim.get("runs", []):
        print(f"  simulation at {r['delay_over_margin']:g} x margin: {r['observed']} "
              f"(predicted {'stable' if r['predicted_stable'] else 'unstable'})")
    print(f"se3drake: wrote {', '.join(json.loads((out / 'delay_margin.json').read_text())['files'])}"
          f" to {out}", file=sys.stderr)
    return 0


def _cmd_compare(args):
    from .compare import compare, write_comparison
    from .simulate import output_dir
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
    from .scenario import dump_scenario, load_scenario
    if args.scenario is not None and Path(args.scenario).is_file():
        from .kinds import scenario_kind
        from .validation import read_scenario_text
        kind = scenario_kind(read_scenario_text(args.scenario))
        if kind == "formation":
            from .formation_scenario import show_command
            return show_command(args)
        if kind == "path":
            from .path_scenario import dump_path_scenario, load_path_scenario
            print(dump_path_scenario(load_path_scenario(args.scenario)), end="")
            return 0
    print(dump_scenario(load_scenario(args.scenario)), end="")
    return 0


def _cmd_reproduce(args):
    from .reproduction import main as reproduce
    return reproduce(args.out, force=args.force)


def _cmd_report(args):
    from .outputs import checkout_root
    if checkout_root() is None:      # the reports of record and diagrams/ are a checkout's
        raise InputError("report: regenerates analysis/ of a source checkout, and se3drake "
                         "runs from an installed package; run it from a checkout (pip "
                         "install -e .) or use simulate/compare/linearize with --out")
    from .report import main as report
    return report(quick=args.quick)


def _cmd_benchmark(args):
    from .benchmark_report import main as benchmark
    from .outputs import check_report_file, report_path
    out = report_path(args.out, "analysis/benchmarks.md")
    check_report_file(out, args.force)               # before the ten-minute run
    return benchmark(out, quick=args.quick, force=args.force)


def _cmd_montecarlo(args):
    from .montecarlo_command import main as montecarlo
    check_options(args)
    from .formation_scenario import is_formation_file
    if is_formation_file(args.scenario):
        from .formation_analysis import montecarlo_command
        return montecarlo_command(args)
    return montecarlo(args)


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
    """The ``se3drake`` command; returns its exit code (:mod:`se3drake.errors`)."""
    p = _parser()
    args = p.parse_args(argv)
    from ._system import SingularConfigurationError
    from .errors import EXIT_STOPPED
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

    from .robustness_command import add_parser as _robustness_parser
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
