"""A scenario on the stiff compiled integrator, from the scenario alone:
:func:`run_stiff` builds its :class:`~se3drake.run.simulate.LoopRunner` (the compiled
loop, from the cache after the first run) and runs it with
:func:`se3drake.run.stiff_run.run_on`; :func:`why_not_stiff` says why a scenario cannot
run there.
"""

from __future__ import annotations

from typing import Optional

from se3drake.run.simulate import LoopRunner, RunResult
from se3drake.run.stiff_run import CHUNKS, run_on, stiff_unsupported
from se3drake.scenarios.tracking import Scenario


def why_not_stiff(scenario: Scenario, runner: Optional[LoopRunner] = None) -> Optional[str]:
    """Why ``scenario`` cannot run on the stiff compiled integrator, or None."""
    return stiff_unsupported(scenario, LoopRunner(scenario) if runner is None else runner)


def run_stiff(scenario: Scenario, duration: Optional[float] = None, *, partial: bool = False,
              max_wall_time: Optional[float] = None, chunks: int = CHUNKS,
              runner: Optional[LoopRunner] = None, thet: Optional[float] = None) -> RunResult:
    """Simulate ``scenario`` on the stiff compiled integrator: the
    :class:`~se3drake.run.simulate.RunResult` of :func:`se3drake.run.simulate.run`
    (``duration``, ``partial``, ``max_wall_time`` as there; ``runner``: a LoopRunner of
    the scenario to reuse; ``thet``: RADAU5's Jacobian reuse threshold), with
    ``extra["stiff"]`` the integrator's counts.

    Raises:
        ValueError: the scenario cannot run here (:func:`why_not_stiff`).
        SingularConfigurationError: as :func:`se3drake.run.simulate.run`."""
    runner = LoopRunner(scenario) if runner is None else runner
    return run_on(scenario, runner, duration, result_type=RunResult, partial=partial,
                  max_wall_time=max_wall_time, chunks=chunks, thet=thet)
