"""The ``montecarlo`` verb for formation scenario files (its options differ from the
position loop's: every vehicle's attitude drawn on SO(3), serially).  The other verbs
reach a formation through the table of kinds, :mod:`se3drake.api.kinds`.
"""

from __future__ import annotations

import sys
from pathlib import Path

from se3drake.core.errors import InputError
from se3drake.core.limits import limit
from se3drake.core.outputs import prepare, strict_json, write_staged
from se3drake.reports.formation_analysis_report import mc_markdown
from se3drake.scenarios.formation import load_formation
from se3drake.scenarios.validation import check_seed
from se3drake.studies.formation_analysis import (
    montecarlo_formation,
)


def montecarlo_command(args) -> int:
    if not (isinstance(args.samples, int) and args.samples >= 1):
        raise InputError(f"--samples must be an integer >= 1, got {args.samples!r}")
    check_seed(args.seed, "--seed")
    if args.samples > limit("MAX_SAMPLES"):
        raise InputError(f"--samples {args.samples} is past the ceiling "
                         f"{limit('MAX_SAMPLES'):.3g} (SE3DRAKE_MAX_SAMPLES)")
    # A formation's Monte Carlo draws every vehicle's attitude only, serially: options
    # it would ignore are refused instead of silently ignored.
    for option, value, default in (("--workers", getattr(args, "workers", None), None),
                                   ("--position-range", getattr(args, "position_range", 2.0),
                                    2.0),
                                   ("--velocity-range", getattr(args, "velocity_range", 1.0),
                                    1.0),
                                   ("--rate-range", getattr(args, "rate_range", 1.0), 1.0),
                                   ("--compare-unwinding",
                                    getattr(args, "compare_unwinding", False), False)):
        if value != default:
            raise InputError(f"{option} is not supported for a formation file (its Monte "
                             "Carlo draws every vehicle's attitude uniformly on SO(3) from "
                             "the file's positions, serially)")
    sc = load_formation(args.scenario)
    out = prepare(args.out, force=args.force, verb="montecarlo")
    rep = montecarlo_formation(sc, args.samples, args.seed, duration=args.duration,
                               backend=getattr(args, "backend", None),
                               max_wall_time=getattr(args, "max_wall_time", None),
                               progress=getattr(args, "progress", False))

    def write(d):
        (Path(d) / "montecarlo.md").write_text(mc_markdown(rep))
        (Path(d) / "montecarlo.json").write_text(strict_json(rep))
    write_staged(out, write, summary_name="montecarlo.json")
    lo, hi = rep["wilson_95"]
    print(f"{rep['scenario']}: {rep['converged']}/{rep['samples']} converged to the formation "
          f"(95 % [{lo:.3f}, {hi:.3f}]), max final error "
          f"{rep['max_final_formation_error_m']:.3g} m")
    print(f"se3drake: wrote montecarlo.json, montecarlo.md to {args.out}", file=sys.stderr)
    return 0
