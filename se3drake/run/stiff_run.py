"""A scenario's run on the stiff compiled integrator (:mod:`se3drake.run.stiff`), given
its :class:`~se3drake.run.simulate.LoopRunner`: the RunResult that
:func:`se3drake.run.simulate.run` gives, from a run with no Python per step.

:func:`run_on` sets the compiled loop's initial state with the runner's own helpers,
runs it through the ``AdvanceTo`` boundaries :func:`~se3drake.run.simulate.run` uses
(``chunks`` of the duration) under the same :class:`~se3drake.run.watch.RunWatch`
numbers, and collects the loggers' rows into the same RunResult (the type is passed in:
this module does not import :mod:`se3drake.run.simulate`, which calls it).
:func:`stiff_unsupported` says why a scenario cannot run here (the caller keeps Drake's
Simulator).  :func:`run_if_opted_in` is simulate.run's opt-in hook
(``stepper="stiff"``, ``se3drake simulate --stepper stiff``, or ``SE3DRAKE_STIFF=1``
for every run of a process); :func:`se3drake.run.stiff_scenario.run_stiff` is the entry from
a scenario alone.

What it leaves to the Drake path: progress lines while the C runs (a 60 s Chapter 6
run takes a few hundredths of a second), a moving reference's divergence check (only
the position's finiteness is checked then), Ctrl-C inside the C call.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Optional

import numpy as np

from se3drake.core.geometry import euler_to_rotation
from se3drake.core.limits import check_duration
from se3drake.run.batch import FAILED, MIN_STEP
from se3drake.run.stiff import StiffIntegrator, unsupported
from se3drake.run.watch import RunWatch, conclude, failure_message
from se3drake.scenarios.tracking import Scenario, target_function

#: AdvanceTo calls of a run, as :func:`se3drake.run.simulate.run` makes them.
CHUNKS = 100

#: the environment variable that opts simulate.run in (``1``: the stiff compiled
#: integrator for every scenario it takes, Drake's Simulator for the others).
OPT_IN = "SE3DRAKE_STIFF"


def stiff_unsupported(scenario: Scenario, runner) -> Optional[str]:
    """Why ``scenario`` (its LoopRunner ``runner``) cannot run on the stiff compiled
    integrator, or None."""
    if runner.backend != "compiled":
        return "the loop is not compiled (diagram backend)"
    return unsupported(runner.loop, scenario.simulation)


def opted_in() -> bool:
    """``SE3DRAKE_STIFF`` is set to 1 (or true, yes, on)."""
    return os.environ.get(OPT_IN, "").strip().lower() in ("1", "true", "yes", "on")


def run_if_opted_in(scenario: Scenario, runner, duration: float, *, result_type,
                    partial: bool = False, max_wall_time: Optional[float] = None,
                    asked: bool = False):
    """simulate.run's hook: when the stiff stepper was ``asked`` for (``--stepper stiff``)
    or ``SE3DRAKE_STIFF=1`` is set, and the stiff compiled integrator takes the
    scenario, its RunResult (:func:`run_on`); otherwise None (a one-line notice says
    why, when it was asked for), and the caller runs Drake's Simulator."""
    if not (asked or opted_in()):
        return None
    why = stiff_unsupported(scenario, runner)
    if why is not None:
        who = "--stepper stiff" if asked else OPT_IN
        sys.stderr.write(f"se3drake: {who}: the stiff compiled integrator does not take "
                         f"this scenario ({why}); running Drake's Simulator\n")
        return None
    return run_on(scenario, runner, duration, result_type=result_type, partial=partial,
                  max_wall_time=max_wall_time)


def run_on(scenario: Scenario, runner, duration: Optional[float] = None, *,
           result_type: Any, partial: bool = False, max_wall_time: Optional[float] = None,
           chunks: int = CHUNKS, thet: Optional[float] = None):
    """Simulate ``scenario`` on its LoopRunner ``runner`` with the stiff compiled
    integrator (as :func:`se3drake.run.simulate.run`: ``duration``, ``partial``,
    ``max_wall_time``); a ``result_type`` (RunResult) with ``extra["stiff"]`` the
    integrator's counts.

    Raises:
        ValueError: the scenario cannot run here (:func:`stiff_unsupported`).
        SingularConfigurationError: as :func:`se3drake.run.simulate.run`."""
    sim = scenario.simulation
    T = float(sim.duration if duration is None else duration)
    check_duration(T, "duration")
    why = stiff_unsupported(scenario, runner)
    if why is not None:
        raise ValueError(f"the stiff compiled integrator cannot run this scenario: {why}")
    cl = runner.loop
    ctx = cl.diagram.CreateDefaultContext()
    runner.initialize(ctx)
    x0 = cl.system.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
    constant = scenario.reference is None
    watch = RunWatch(T, position=lambda c: runner.plant_state(c)[0:3],
                     target=(np.asarray(scenario.target_position, dtype=float) if constant
                             else target_function(scenario)),
                     x0=scenario.initial.position, divergence_factor=sim.divergence_factor,
                     stop_on_divergence=sim.stop_on_divergence,
                     max_wall_time=sim.max_wall_time if max_wall_time is None else max_wall_time,
                     max_steps=sim.max_steps, progress=False,
                     max_log_memory=sim.max_log_memory)
    kw = {} if thet is None else {"thet": thet}
    integ = StiffIntegrator(cl, sim, cl.loggers, **kw)
    watch.log_row_bytes = integ.log_row_bytes
    settings = watch.settings()
    if not constant:
        settings.update(target=None)
    out = integ.run(x0, [T * k / chunks for k in range(1, chunks + 1)], context=ctx,
                    **settings)
    failure = None
    if not watch.apply(out):
        if out.code in (FAILED, MIN_STEP):
            ctx.SetTime(out.t)
            failure = ("stopped", failure_message(out.error, ctx), out.error)
        elif out.code == 8:       # the state stopped being finite (between boundaries)
            failure = ("diverged", f"the state stopped being finite at t = {out.t:.6g} s",
                       None)
        elif out.code != 0:
            failure = ("stopped", f"the stiff compiled integrator stopped (code {out.code}) "
                       f"at t = {out.t:.6g} s", None)
    else:
        failure = (watch.status, watch.reason or "", None)
    status, reason, budget = conclude(failure, watch, partial)
    res = _result(scenario, runner, out, result_type)
    res.requested_duration = T
    res.diverged_at = watch.diverged_at
    res.status, res.status_reason, res.budget = status, reason, budget
    res.extra["stiff"] = dict(out.stats)
    return res


def _result(scenario, runner, out, result_type):
    """The RunResult of the loggers' rows (as :func:`se3drake.run.simulate.run`'s)."""
    logs = out.logs
    t, S = logs["state"]
    U = logs["control"][1]
    n = min(len(t), U.shape[0])
    t, S, U = t[:n], S[:n], U[:n]
    plant = runner.plant
    with np.errstate(all="ignore"):
        if plant.representation == "euler" and S.shape[1] == 12:
            # every row at once (the same arithmetic as rotation_from_state's)
            R = np.moveaxis(euler_to_rotation(S[:, 6:9].T), -1, 0).reshape(-1, 3, 3)
        else:
            R = np.array([plant.rotation_from_state(s) for s in S]).reshape(-1, 3, 3)
    na = plant.num_states - 9
    extra = {key: logs[key][1][:n] for key in ("command", "applied_command", "clipped",
                                               "actuator_state", "applied_control")
             if key in logs}
    res = result_type(scenario, t, S, S[:, 0:3], S[:, 3:6], R, S[:, 6 + na:9 + na], U,
                      out.wall, out.steps, runner.loop, extra, "compiled")
    res.stepper = "stiff"
    return res
