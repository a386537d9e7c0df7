"""The ``se3drake`` command line.

    se3drake simulate [SCENARIO] [--out DIR] [--duration S] [--meshcat] [--no-plots]
                      [--backend compiled|diagram] [--stepper compiled|drake|stiff]
    se3drake linearize [SCENARIO] [--out DIR]
    se3drake delay-margin SCENARIO [--out DIR] [--scale-gains NAME=f1,f2,...]
                          [--max-delay S] [--no-simulate]
    se3drake compare A B ... [--out DIR]
    se3drake reproduce [--out analysis/thesis_reproduction.md]
    se3drake benchmark [--out analysis/benchmarks.md]
    se3drake montecarlo SCENARIO --samples N [--seed S] [--workers W] [--out DIR] ...
    se3drake robustness SCENARIO --vary NAME=a,b ... [--out DIR]
    se3drake tune SCENARIO [--free NAME ...] [--weights NAME=V,...] [--out DIR] ...
    se3drake report [--out analysis] [--quick]
    se3drake scenarios
    se3drake show-scenario [SCENARIO]

A SCENARIO is a YAML file or the name of a shipped one (se3drake scenarios lists them:
thesis/fig5_2_rotation_upside_down, tracking/circle_r10_v3, ...).  With no scenario,
simulate runs the embedded default (thesis Figure 5.2).
"""

import argparse
import os
import sys

from se3drake.cli.messages import say as _say
from se3drake.cli.robustness_options import STEPPER_HELP
from se3drake.cli.robustness_options import add_parser as _robustness_parser
from se3drake.cli.tune_options import add_parser as _tune_parser
from se3drake.core.errors import (
    EXIT_INPUT,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_STOPPED,
    InputError,
)


def _backend_option(parser):
    parser.add_argument("--backend", choices=("compiled", "diagram"), default=None,
                        help="compiled: the loop's continuous part as one generated, "
                        "compiled block (fast); diagram: every block a Python LeafSystem "
                        "(default: the scenario's simulation.backend, compiled unless set)")


def _stepper_option(parser):
    parser.add_argument("--stepper", choices=("compiled", "drake"), default=None,
                        help=STEPPER_HELP)


def _common(parser, out=None, budget=False):
    """Options every verb shares."""
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error (also SE3DRAKE_DEBUG=1)")
    if out is not None:
        parser.add_argument("--out", default=out, help=f"output directory (default: {out})")
        parser.add_argument("--force", action="store_true",
                            help="write into a folder that holds files se3drake did not "
                            "write (only se3drake's own files are replaced), or replace "
                            "another verb's files under names this verb writes")
    if budget:
        parser.add_argument("--max-wall-time", type=float, default=None, metavar="S",
                            help="wall-clock budget per run (s; default: the scenario's "
                            "simulation.max_wall_time)")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version  # deferred: --version only
    try:
        return version("se3drake")
    except PackageNotFoundError:
        return "unknown (not installed)"


#: the help of a verb's scenario argument.
SCENARIO_HELP = ("a scenario YAML file or a shipped scenario's name (se3drake scenarios "
                 "lists them)")


def _debug(args) -> bool:
    return bool(getattr(args, "debug", False)) or os.environ.get("SE3DRAKE_DEBUG", "") \
        not in ("", "0")


def main(argv=None):
    """The ``se3drake`` command; returns its exit code (:mod:`se3drake.core.errors`)."""
    p = _parser()
    args = p.parse_args(argv)
    # A verb's layers (Drake's systems, the studies) load only when it runs, so that
    # `se3drake --help` and a bad option answer at once.
    from se3drake.cli import verbs  # deferred: the verbs' layers, loaded on use
    from se3drake.core._system import SingularConfigurationError  # deferred: pydrake
    try:
        verbs.resolve_names(args)
        return getattr(verbs, args.func)(args)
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
    p = argparse.ArgumentParser(
        prog="se3drake", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Motion control of thrust-propelled rigid bodies in SE(3) on Drake "
        "(Roza, 2012).\n\n" + __doc__.split("\n\n", 2)[2].strip())
    p.add_argument("--version", action="version", version=f"se3drake {_version()}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="run a scenario and write trajectory.csv, "
                       "summary.json and plots")
    s.add_argument("scenario", nargs="?", default=None,
                   help=SCENARIO_HELP + " (default: the embedded thesis Figure 5.2 case)")
    _common(s, out="out", budget=True)
    s.add_argument("--duration", type=float, default=None, help="simulated time (s)")
    s.add_argument("--meshcat", action="store_true",
                   help="also write animation.html (Meshcat replay, opens offline)")
    s.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    s.add_argument("--progress", action="store_true", help="always show progress")
    _backend_option(s)
    s.add_argument("--stepper", choices=("compiled", "drake", "stiff"), default=None,
                   help="compiled: the compiled integrator steps the loop in C, no Python "
                   "per step (the same steps and numbers as Drake's Simulator); drake: "
                   "Drake's Simulator; stiff: RADAU5 in C for the stiff Chapter 6 rotor "
                   "models (not radau3 step for step; also SE3DRAKE_STIFF=1) (default: "
                   "compiled where it runs the loop, else Drake's Simulator; asked for and "
                   "not possible, a one-line notice says why)")
    s.set_defaults(func="_cmd_simulate")

    lz = sub.add_parser("linearize", help="eigenvalue stability report at hover, reduced "
                        "to the tangent space of the state manifold")
    lz.add_argument("scenario", nargs="?", default=None,
                    help=SCENARIO_HELP + " (default: the embedded thesis Figure 5.2 case)")
    _common(lz, out="out")
    lz.set_defaults(func="_cmd_linearize")

    dmg = sub.add_parser("delay-margin", help="sampled-data loop with a delayed "
                         "sample-and-hold: exact discretisation, largest stable delay")
    dmg.add_argument("scenario", help=SCENARIO_HELP + ", with sample_and_hold: {period, "
                     "delay, channels}")
    _common(dmg, out="out/delay_margin")
    dmg.add_argument("--scale-gains", default=None, metavar="NAME=f1,f2,...",
                     help="a gain's dotted scenario field (tracker.KR, translational.K1, "
                     "...) and scale factors: the margin per factor")
    dmg.add_argument("--max-delay", type=float, default=None,
                     help="end of the delay scan (s; default max(50 h, 4 d))")
    dmg.add_argument("--no-simulate", action="store_true",
                     help="skip the simulation cross-check")
    dmg.set_defaults(func="_cmd_delay_margin")

    c = sub.add_parser("compare", help="run scenarios from the same initial condition and "
                       "tabulate settling, errors, tilt and control effort")
    c.add_argument("scenarios", nargs="+", metavar="scenario",
                   help="two or more scenario YAML files or shipped names; the first gives "
                   "the initial condition unless --own-initial")
    _common(c, out="out/compare", budget=True)
    c.add_argument("--duration", type=float, default=None,
                   help="simulated time of every run (s; default: each file's "
                   "simulation.duration)")
    c.add_argument("--own-initial", action="store_true",
                   help="keep each file's initial condition (default: the first file's)")
    _backend_option(c)
    c.set_defaults(func="_cmd_compare")

    r = sub.add_parser("reproduce", help="regenerate analysis/thesis_reproduction.md")
    r.add_argument("--out", default=None,
                   help="the report (a relative path is relative to the current folder; "
                   "default: analysis/thesis_reproduction.md of the checkout, or of the "
                   "current folder for an installed package); its figures go to "
                   "figures/ beside it")
    r.add_argument("--force", action="store_true",
                   help="replace --out even if se3drake did not write it")
    _common(r)
    r.set_defaults(func="_cmd_reproduce")

    b = sub.add_parser("benchmark", help="diagram vs fused-numpy speed; writes "
                       "analysis/benchmarks.md")
    b.add_argument("--out", default=None,
                   help="the report (a relative path is relative to the current folder; "
                   "default: analysis/benchmarks.md of the checkout, or of the current "
                   "folder for an installed package)")
    b.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    b.add_argument("--force", action="store_true",
                   help="replace --out even if se3drake did not write it")
    _common(b)
    b.set_defaults(func="_cmd_benchmark")

    mc = sub.add_parser("montecarlo", help="almost-global stability by Monte Carlo: random "
                        "initial states, convergence fraction, replayable failures")
    mc.add_argument("scenario", help=SCENARIO_HELP + " (its initial state is ignored)")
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
    _stepper_option(mc)
    mc.set_defaults(func="_cmd_montecarlo")

    _robustness_parser(sub, _common)
    _tune_parser(sub, _common)

    rp = sub.add_parser("report", help="regenerate the reports of record under analysis/ "
                        "(stability of every diagram, comparisons, reproduction, Monte Carlo)")
    rp.add_argument("--quick", action="store_true",
                    help="skip the Monte Carlo and robustness studies")
    rp.add_argument("--out", default=None,
                    help="the folder of the reports (a relative path is relative to the "
                    "current folder; default: analysis/ of the checkout, or ./analysis "
                    "for an installed package)")
    _common(rp)
    rp.set_defaults(func="_cmd_report")

    ls = sub.add_parser("scenarios", help="list the shipped scenarios and vehicle files "
                        "by name, with their descriptions")
    _common(ls)
    ls.set_defaults(func="_cmd_scenarios")

    v = sub.add_parser("show-scenario", help="print a scenario with all defaults filled in")
    v.add_argument("scenario", nargs="?", default=None,
                   help=SCENARIO_HELP + " (default: the embedded thesis Figure 5.2 case)")
    _common(v)
    v.set_defaults(func="_cmd_show")

    return p


if __name__ == "__main__":
    sys.exit(main())
