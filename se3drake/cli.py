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
import sys
from pathlib import Path


def _cmd_simulate(args):
    if args.scenario is not None and Path(args.scenario).is_file():
        from .path_scenario import is_path_scenario_text
        if is_path_scenario_text(Path(args.scenario).read_text()):
            return _simulate_path(args)
    from .scenario import ScenarioError, load_scenario
    from .simulate import run, write_outputs
    from ._system import SingularConfigurationError
    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as e:
        print(f"se3drake simulate: {e}", file=sys.stderr)
        return 2
    print(f"se3drake: running {sc.name} for "
          f"{args.duration if args.duration is not None else sc.simulation.duration:g} s "
          f"({sc.vehicle.representation} plant, {type(sc.translational).__name__} -> "
          f"{type(sc.extraction).__name__} -> {type(sc.tracker).__name__})", file=sys.stderr)
    try:
        res = run(sc, duration=args.duration, progress=True if args.progress else None,
                  backend=args.backend)
    except SingularConfigurationError as e:
        print(f"se3drake simulate: run stopped: {e}", file=sys.stderr)
        return 3
    summary = write_outputs(res, args.out, plots=not args.no_plots, meshcat=args.meshcat)
    keys = ("final_position_error_m", "max_position_error_m", "settling_time_s",
            "final_attitude_error_rad", "max_thrust_N", "max_torque_Nm", "wall_time_s")
    print(json.dumps({k: summary[k] for k in keys}, indent=2))
    print(f"se3drake: wrote {', '.join(summary['files'])} to {args.out}", file=sys.stderr)
    return 0


def _simulate_path(args):
    from .path_scenario import (bound_warning, load_path_scenario, run_path_scenario,
                                write_path_outputs)
    from ._system import SingularConfigurationError
    try:
        sc = load_path_scenario(args.scenario)
        warn = bound_warning(sc)
    except (RuntimeError, ValueError) as e:
        print(f"se3drake simulate: {e}", file=sys.stderr)
        return 2
    if warn:
        print(f"se3drake simulate: {warn}", file=sys.stderr)
    print(f"se3drake: running path-following scenario {sc.name} for "
          f"{args.duration if args.duration is not None else sc.simulation.duration:g} s",
          file=sys.stderr)
    try:
        res = run_path_scenario(sc, duration=args.duration, backend=args.backend)
    except SingularConfigurationError as e:
        print(f"se3drake simulate: run stopped: {e}", file=sys.stderr)
        return 3
    summary = write_path_outputs(res, args.out, plots=not args.no_plots)
    keys = ("final_path_error_m", "final_speed_error_mps", "final_yaw_error_rad",
            "max_tilt_deg", "max_abs_roll_deg", "max_abs_pitch_deg",
            "max_abs_roll_pitch_second_half_deg", "max_thrust_N", "bound_holds", "wall_time_s")
    print(json.dumps({k: summary[k] for k in keys}, indent=2))
    print(f"se3drake: wrote {', '.join(summary['files'])} to {args.out}", file=sys.stderr)
    return 0


def _cmd_linearize(args):
    from .scenario import ScenarioError, load_scenario
    from .stability import linearize_scenario, write_report
    try:
        sc = load_scenario(args.scenario)
        report = linearize_scenario(sc)
    except (ScenarioError, ValueError) as e:
        print(f"se3drake linearize: {e}", file=sys.stderr)
        return 2
    out = write_report(report, args.out)
    print(f"{report['scenario']}: {report['verdict']} (spectral abscissa "
          f"{report['spectral_abscissa']:.4g} 1/s, {len(report['eigenvalues'])} tangent "
          f"eigenvalues, {len(report['spurious_eigenvalues'])} spurious normal ones)")
    print(f"se3drake: wrote stability.json, stability.md, pole_map.png to {out}",
          file=sys.stderr)
    return 0


def _cmd_delay_margin(args):
    from .delay_margin import delay_margin_report, parse_scale_gains
    from .delay_margin_report import write_report
    from .scenario import ScenarioError, load_scenario
    try:
        sc = load_scenario(args.scenario)
        scale = parse_scale_gains(args.scale_gains) if args.scale_gains else None
        if args.max_delay is not None and not args.max_delay > 0:
            raise ValueError(f"--max-delay must be > 0, got {args.max_delay}")
        rep = delay_margin_report(sc, scale_gains=scale, max_delay=args.max_delay,
                                  simulate=not args.no_simulate)
    except (ScenarioError, ValueError) as e:
        print(f"se3drake delay-margin: {e}", file=sys.stderr)
        return 2
    out = write_report(rep, args.out)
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
    from .scenario import ScenarioError
    try:
        rows, runs, first = compare(args.scenarios, own_initial=args.own_initial,
                                    duration=args.duration, backend=args.backend)
    except ScenarioError as e:
        print(f"se3drake compare: {e}", file=sys.stderr)
        return 2
    cmd = "se3drake compare " + " ".join(args.scenarios) + f" --out {args.out}"
    out = write_comparison(rows, runs, first, args.out, command=cmd)
    print((out / "comparison.md").read_text())
    return 0


def _cmd_show(args):
    from .scenario import dump_scenario, load_scenario
    print(dump_scenario(load_scenario(args.scenario)), end="")
    return 0


def _cmd_reproduce(args):
    from .reproduction import main as reproduce
    return reproduce(args.out)


def _cmd_report(args):
    from .report import main as report
    return report(quick=args.quick)


def _cmd_benchmark(args):
    from .benchmark_report import main as benchmark
    return benchmark(args.out, quick=args.quick)


def _cmd_montecarlo(args):
    from .montecarlo import run_montecarlo, unwinding_comparison
    from .montecarlo_report import write_report
    from .scenario import ScenarioError, load_scenario
    try:
        sc = load_scenario(args.scenario)
    except ScenarioError as e:
        print(f"se3drake montecarlo: {e}", file=sys.stderr)
        return 2
    if args.samples < 1 or (args.workers is not None and args.workers < 1):
        print("se3drake montecarlo: --samples and --workers must be >= 1", file=sys.stderr)
        return 2
    if args.compare_unwinding and sc.tracker.representation != "quaternion":
        print("se3drake montecarlo: --compare-unwinding needs a quaternion loop "
              "(QuaternionPD tracker)", file=sys.stderr)
        return 2
    print(f"se3drake: Monte Carlo of {sc.name}, {args.samples} samples (seed {args.seed}), "
          f"{args.duration if args.duration is not None else sc.simulation.duration:g} s each",
          file=sys.stderr)
    res = run_montecarlo(sc, args.samples, args.seed, workers=args.workers,
                         duration=args.duration, position_range=args.position_range,
                         velocity_range=args.velocity_range, rate_range=args.rate_range,
                         progress=True if args.progress else None, scenario_file=args.scenario,
                         backend=args.backend)
    unw = unwinding_comparison(sc) if args.compare_unwinding else None
    paths = write_report(res, args.out, sc, unwinding=unw)
    keys = ("samples", "converged", "converged_fraction", "raised", "wall_time_s",
            "simulations_per_minute", "settling_time_s", "max_excursion_m", "rss_mb_first",
            "rss_mb_last", "rss_mb_max")
    shown = {k: res[k] for k in keys}
    shown["failures"] = len(res["failures"])
    if unw is not None:
        shown["unwinding"] = {s: {"angle_travelled_rad": r["angle_travelled_rad"],
                                  "max_excursion_m": r["max_excursion_m"]}
                              for s, r in unw["laws"].items()}
    print(json.dumps(shown, indent=2))
    print(f"se3drake: wrote {paths['json'].name}, {paths['md'].name}, {paths['png'].name}"
          + (f" and {len(paths['failures'])} failure scenarios in failures/"
             if paths["failures"] else "") + f" to {args.out}", file=sys.stderr)
    return 0


def _backend_option(parser):
    parser.add_argument("--backend", choices=("compiled", "diagram"), default=None,
                        help="compiled: the loop's continuous part as one generated, "
                        "compiled block (fast); diagram: every block a Python LeafSystem "
                        "(default: the scenario's simulation.backend, compiled unless set)")


def main(argv=None):
    p = argparse.ArgumentParser(prog="se3drake", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="run a scenario and write trajectory.csv, "
                       "summary.json and plots")
    s.add_argument("scenario", nargs="?", default=None,
                   help="scenario YAML (default: the embedded thesis Figure 5.2 case)")
    s.add_argument("--out", default="out", help="output directory (default: out)")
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
    lz.add_argument("--out", default="out", help="output directory (default: out)")
    lz.set_defaults(func=_cmd_linearize)

    dmg = sub.add_parser("delay-margin", help="sampled-data loop with a delayed "
                         "sample-and-hold: exact discretisation, largest stable delay")
    dmg.add_argument("scenario", help="scenario YAML with sample_and_hold: {period, delay, "
                     "channels}")
    dmg.add_argument("--out", default="out/delay_margin", help="output directory")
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
    c.add_argument("--out", default="out/compare")
    c.add_argument("--duration", type=float, default=None)
    c.add_argument("--own-initial", action="store_true",
                   help="keep each file's initial condition (default: the first file's)")
    _backend_option(c)
    c.set_defaults(func=_cmd_compare)

    r = sub.add_parser("reproduce", help="regenerate analysis/thesis_reproduction.md")
    r.add_argument("--out", default="analysis/thesis_reproduction.md")
    r.set_defaults(func=_cmd_reproduce)

    b = sub.add_parser("benchmark", help="diagram vs fused-numpy speed; writes "
                       "analysis/benchmarks.md")
    b.add_argument("--out", default="analysis/benchmarks.md")
    b.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    b.set_defaults(func=_cmd_benchmark)

    mc = sub.add_parser("montecarlo", help="almost-global stability by Monte Carlo: random "
                        "initial states, convergence fraction, replayable failures")
    mc.add_argument("scenario", help="scenario YAML (its initial state is ignored)")
    mc.add_argument("--samples", type=int, required=True, help="number of initial states")
    mc.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    mc.add_argument("--workers", type=int, default=None,
                    help="worker processes (default: CPU count; 1 = serial, in-process)")
    mc.add_argument("--out", default="out/montecarlo", help="output directory")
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

    rp = sub.add_parser("report", help="regenerate the reports of record under analysis/ "
                        "(stability of every diagram, comparisons, reproduction, Monte Carlo)")
    rp.add_argument("--quick", action="store_true", help="skip the Monte Carlo study")
    rp.set_defaults(func=_cmd_report)

    v = sub.add_parser("show-scenario", help="print a scenario with all defaults filled in")
    v.add_argument("scenario", nargs="?", default=None)
    v.set_defaults(func=_cmd_show)

    args = p.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
