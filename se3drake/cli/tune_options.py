"""The options of ``se3drake tune`` (the verb's body is
:func:`se3drake.cli.tune_command.main`).  Kept apart from the body so that building the
command line loads no study.
"""


def add_parser(subparsers, common):
    """Register ``tune`` (``common``: :func:`se3drake.cli.app._common`)."""
    p = subparsers.add_parser(
        "tune", help="tune the gains for a cost over random attitudes (and robustness "
        "ranges) inside the laws' conditions; writes a tuned scenario file")
    p.add_argument("scenario", help="scenario YAML or a shipped name; its optional 'tune:' "
                   "key gives the settings")
    p.add_argument("--free", action="append", default=None, metavar="NAME",
                   help="a gain to tune (repeat, or comma-separated): translational.K1, "
                   "translational.M2[2], tracker.KR, ... (default: every gain of the "
                   "translational stage and the tracker)")
    p.add_argument("--weights", default=None, metavar="NAME=V,...",
                   help="the cost's weights: position, thrust, torque, settling, overshoot")
    p.add_argument("--samples", type=int, default=None, help="random initial states "
                   "besides the scenario's (default: tune.samples, 8)")
    p.add_argument("--held-out", type=int, default=None,
                   help="held-out random states for the before/after (default 8)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    p.add_argument("--iterations", type=int, default=None,
                   help="SNOPT's major-iteration limit (default 20)")
    p.add_argument("--max-evaluations", type=int, default=None,
                   help="a limit on the cost's evaluations (default 3 x iterations + 2)")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated time per run (default: the scenario's)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes sharing the runs (default 1)")
    p.add_argument("--robustness", action="store_true",
                   help="draw each run's plant from the file's robustness: ranges")
    p.add_argument("--bounds", default=None, metavar="LO,HI",
                   help="each gain within [LO, HI] times its initial value (default 0.2,5)")
    p.add_argument("--max-thrust", type=float, default=None, metavar="N",
                   help="thrust limit (N) on the law's |T_d| bound")
    p.add_argument("--max-torque", type=float, default=None, metavar="NM",
                   help="torque limit (N m) on the tuning runs' largest torque")
    p.add_argument("--delay-margin-factor", type=float, default=None, metavar="F",
                   help="with a sample_and_hold: delay margin >= F x its delay (default 2)")
    common(p, out="out/tune")
    p.set_defaults(func="_cmd_tune")
    return p
