"""The options of ``se3drake robustness`` (the verb's body is
:func:`se3drake.cli.robustness_command.main`).  Kept apart from the body so that
building the command line loads no study.
"""



#: the --stepper option's help (montecarlo, robustness, simulate).
STEPPER_HELP = ("compiled (default): the compiled integrator, Drake's runge_kutta3 steps "
                "and states bit for bit in C, no Python per step; drake: Drake's "
                "Simulator (a loop the compiled integrator does not take runs there "
                "anyway, and the summary's stepper_note says why)")

def add_parser(subparsers, common):
    """Register ``robustness`` on ``subparsers``; ``common(parser, out=..., budget=True)``
    adds the options every verb shares (:func:`se3drake.cli.app._common`: ``--debug``,
    ``--out``, ``--force``, ``--max-wall-time``).  Returns the parser."""
    p = subparsers.add_parser(
        "robustness", help="robustness to mass, inertia, wind, drag and gyro-bias "
        "uncertainty: convergence over sampled parameters, replayable failures")
    p.add_argument("scenario", help="scenario YAML; its optional 'robustness:' key gives "
                   "the parameter ranges")
    p.add_argument("--samples", type=int, required=True, help="number of samples")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: CPU count; 1 = serial, in-process)")
    common(p, out="out/robustness", budget=True)
    p.add_argument("--oversubscribe", action="store_true",
                   help="allow more workers than CPUs")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated time per sample (default: the scenario's)")
    p.add_argument("--random-attitude", action="store_true",
                   help="start each sample from the Monte Carlo's random initial state "
                   "(attitude uniform on SO(3)) instead of the scenario's")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=LO,HI",
                   help="vary a parameter uniformly in [LO, HI] (overrides the file; "
                   "NAME=V fixes it, NAME=off removes it): mass_scale, inertia_scale, "
                   "wind_speed, wind_direction_deg, turbulence, rotor_drag_scale, gyro_bias")
    p.add_argument("--tolerance", type=float, default=None, metavar="M",
                   help="converged: final distance to the target below M (m; default the "
                   "file's robustness.tolerance_m, 0.5)")
    p.add_argument("--settle-by", type=float, default=None, metavar="S",
                   help="converged also requires staying within the tolerance from S s on")
    p.add_argument("--progress", action="store_true", help="always show progress")
    p.add_argument("--backend", choices=("compiled", "diagram"), default=None,
                   help="compiled (default: the scenario's simulation.backend) or diagram")
    p.add_argument("--stepper", choices=("compiled", "drake"), default=None,
                   help=STEPPER_HELP)
    p.set_defaults(func="_cmd_robustness")
    return p
