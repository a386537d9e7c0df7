"""One run of a position-loop scenario on the compiled integrator (the default stepper of
:func:`se3drake.run.simulate.run` and ``se3drake simulate``): no Python per step.

:class:`CompiledStepper` holds a compiled :class:`~se3drake.run.simulate.LoopRunner`,
its :class:`~se3drake.run.batch.CompiledIntegrator` over every logger of the run and a
context of its diagram (the initial state is set there by the runner's own helpers; the
final time and state are put back in it).  :meth:`CompiledStepper.advance` is
:func:`se3drake.run.watch.advance` for it: the same 100 ``AdvanceTo`` boundaries (so the
same steps, states and logs as Drake's Simulator, bit for bit), the same checks of
:class:`~se3drake.run.watch.RunWatch` (done in C at the same steps) and the same
``(status, reason, cause)`` of an early end: a singular configuration or a step below the
minimum (``stopped``, the same message; ``the initial state`` when the first publish
failed), a state that stopped being finite or the divergence bound (``diverged``), a
budget (``stopped``), Ctrl-C (``interrupted``).

The C integrator returns to Python once :data:`PAUSE_EVERY_S` of wall time has passed in
a call, at the next chunk boundary or watch check (every 64 steps, so a stiff chunk does
not hold it): there the progress line is shown (``RunWatch.show``) and a Ctrl-C pressed
during the call is taken.  A short run is one call; the boundaries, and so the steps,
are the same however often it returns (a run resumed between two steps goes on as if
it had not returned).

A moving reference x_d(t) is the divergence check's target at each check: the compiled
loop exposes the reference block's output (``reference.reference``) and the C evaluates
it there.

:func:`stepper_for` builds a scenario's stepper, or says why it cannot run here
(:func:`se3drake.run.batch.unsupported`, a logger reading a Drake block, the diagram
backend); the steppers built are kept for the process (:data:`KEEP` of them, keyed by
the whole scenario, the backend, ``$SE3DRAKE_CACHE_DIR`` and ``$CC``), so the next run of the
same scenario builds no diagram.
"""

from __future__ import annotations

import copy
import os
import threading
import time
from typing import Callable, List, Optional, Tuple

import numpy as np

from se3drake.core._system import describe_state
from se3drake.run.batch import (COMPLETED, FAILED, MIN_STEP, PAUSED, STATE_NOT_FINITE,
                                CompiledIntegrator, unsupported)
from se3drake.run.watch import RunWatch, failure_message

#: the C integrator comes back to Python (progress, Ctrl-C) after this many wall seconds
#: in a call (at the next boundary or watch check).
PAUSE_EVERY_S = 0.05

#: the compiled output giving x_d(t) for the divergence check (a moving reference).
REFERENCE_OUTPUT = ("reference", "reference")

#: how many built steppers the process keeps.
KEEP = 8


def fallback_notice(why: str) -> str:
    """The line said when the compiled stepper was asked for and Drake's Simulator runs."""
    return f"se3drake: the compiled stepper cannot run this loop ({why}); running Drake's " \
        "Simulator instead\n"


def expose_for(scenario) -> tuple:
    """The compiled outputs the stepper needs beyond the loggers' (the reference's)."""
    return (REFERENCE_OUTPUT,) if scenario.reference is not None else ()


class CompiledStepper:
    """A compiled runner (``runner.backend == "compiled"``) on the C integrator.

    Raises:
        ValueError: a logger reads a Drake block, not the compiled one.
    """

    def __init__(self, runner, simulation, target: Optional[str] = None):
        self.runner = runner
        self.loop = runner.loop
        self.integrator = CompiledIntegrator(runner.loop, simulation, runner.loggers,
                                             target=target)
        self.context = runner.diagram.CreateDefaultContext()
        self._system_context = self.loop.system.GetMyMutableContextFromRoot(self.context)
        self.plant_index = self.integrator.plant_index
        self._x0 = None

    def initial_state(self, scenario) -> np.ndarray:
        """The compiled block's initial continuous state for ``scenario``'s initial
        condition (set by the runner's helpers, as on the Drake path; kept for the
        next run of an equal scenario, the only one this stepper serves)."""
        kept = self._x0
        if kept is not None and _same(kept[0], scenario.initial):
            return kept[1].copy()
        self.context.SetTime(0.0)
        self.runner.initialize(self.context, scenario)
        x0 = self._system_context.get_continuous_state_vector().CopyToVector()
        self._x0 = (copy.deepcopy(scenario.initial), x0.copy())
        return x0

    def plant_state(self, x) -> np.ndarray:
        return np.asarray(x)[self.plant_index]

    def set_context(self, t, x):
        """Put time ``t`` and state ``x`` into :attr:`context`."""
        self.context.SetTime(float(t))
        self._system_context.SetContinuousState(x)

    def advance(self, x0, T: float, watch: RunWatch, *, chunks: int = 100):
        """Run from ``x0`` to ``T`` in ``chunks`` boundaries under ``watch``; returns
        ``(failure, outcome)``: ``failure`` as :func:`se3drake.run.watch.advance` returns
        it (None for a run that reached T), ``outcome`` the integrator's
        :class:`~se3drake.run.batch.Outcome` (the logs, the steps, the final state)."""
        ci = self.integrator
        bounds = [T * k / chunks for k in range(1, chunks + 1)]
        watch.log_row_bytes = ci.log_row_bytes
        watch.wall0 = time.perf_counter()
        try:
            code = ci.start(x0, bounds, pause=True, pause_every=PAUSE_EVERY_S,
                            **watch.settings())
            while code == PAUSED:
                watch.steps = ci.watch_steps
                watch.show(ci.time, watch.wall)
                code = ci.proceed()
        except KeyboardInterrupt as e:
            out = ci.outcome(PAUSED)
            watch.apply(out)
            self.set_context(out.t, out.x)
            return ("interrupted", f"interrupted (Ctrl-C) at t = {out.t:.6g} s of "
                    f"{T:g} s", e), out
        out = ci.outcome(code)
        self.set_context(out.t, out.x)
        stopped = watch.apply(out)
        if code == COMPLETED:
            watch.show(out.t, watch.wall)        # the last boundary's check shows it too
            return None, out
        if code in (FAILED, MIN_STEP):
            msg = failure_message(out.error, self.context, self._plant_state_of)
            if code == FAILED and out.steps == 0 and out.rows == 0:   # Initialize's publish
                msg = msg.replace(f"at t = {out.t:.6g} s",
                                  f"at t = {out.t:.6g} s, the initial state", 1)
            return ("stopped", msg, out.error), out
        if code == STATE_NOT_FINITE:
            return ("diverged", f"the state stopped being finite at t = {out.t:.6g} s: "
                    f"{describe_state(self.plant_state(out.x))}", None), out
        if stopped:
            return (watch.status, watch.reason or "", None), out
        raise RuntimeError(f"the compiled integrator returned code {code}")

    def _plant_state_of(self, context):
        return self.plant_state(self._system_context.get_continuous_state_vector()
                                .CopyToVector())


# -- the steppers of the process ------------------------------------------------------

_KEPT: List[Tuple[object, tuple, CompiledStepper]] = []
_LOCK = threading.Lock()


def _environment(backend) -> tuple:
    return (backend, os.environ.get("SE3DRAKE_CACHE_DIR"), os.environ.get("CC"))


def _same(a, b) -> bool:
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001 - a field that does not compare (an array): not equal
        return False


def take(scenario, backend) -> Optional[CompiledStepper]:
    """A kept stepper of an equal scenario (out of the store while in use), or None."""
    env = _environment(backend)
    with _LOCK:
        for i, (sc, e, stepper) in enumerate(_KEPT):
            if e == env and _same(sc, scenario):
                del _KEPT[i]
                stepper._kept_as = (sc, e)
                return stepper
    return None


def keep(scenario, backend, stepper: CompiledStepper):
    """Keep ``stepper`` for the next run of a scenario equal to ``scenario`` (as it is
    now: a copy is kept; the oldest stepper goes past :data:`KEEP`)."""
    entry = getattr(stepper, "_kept_as", None)
    if entry is None or not _same(entry[0], scenario):
        entry = (copy.deepcopy(scenario), _environment(backend))
    with _LOCK:
        _KEPT.insert(0, (entry[0], entry[1], stepper))
        del _KEPT[KEEP:]


def forget():
    """Drop every kept stepper."""
    with _LOCK:
        _KEPT.clear()


def stepper_for(scenario, backend: str, make_runner: Callable):
    """``(stepper, None, None)`` for a scenario the compiled integrator runs, else
    ``(None, why, runner)`` (``runner``: the one built to find out, for Drake's Simulator,
    or None when none was built).  ``make_runner(expose)`` builds a LoopRunner with those compiled outputs
    exposed; ``backend`` is the resolved backend."""
    if backend != "compiled":
        return None, "the diagram backend runs every block as a Python system", None
    kept = take(scenario, backend)
    if kept is not None:
        return kept, None, None
    expose = expose_for(scenario)
    # (the reference's output exposed or not, the loop computes the same: Drake's
    # Simulator may run this runner too)
    runner = make_runner(expose)
    if runner.backend != "compiled":
        return None, "the loop runs on the diagram backend", runner
    why = unsupported(runner.loop, scenario.simulation)
    if why is not None:
        return None, why, runner
    try:
        target = ".".join(REFERENCE_OUTPUT) if expose else None
        return CompiledStepper(runner, scenario.simulation, target=target), None, None
    except ValueError as e:            # a logger reading a Drake block
        return None, str(e), runner
