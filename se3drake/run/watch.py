"""The watch kept over a running simulation: budgets, divergence, progress, Ctrl-C.

:class:`RunWatch` is installed as the Drake ``Simulator``'s monitor (called at
the end of every integrator step).  It stops the run, by returning
``EventStatus.ReachedTermination``, when

* the wall-clock budget (``simulation.max_wall_time``, ``--max-wall-time``), the
  step budget (``simulation.max_steps``) or the log-memory budget (the bytes the
  diagram's VectorLogSinks hold: ``simulation.max_log_memory``, at most the ceiling
  ``SE3DRAKE_MAX_LOG_MEMORY``, 128 MiB, :mod:`se3drake.core.limits`) runs out: status
  ``stopped`` (what was logged so far is kept);
* the position error grows past its bound, ``divergence_factor`` times the
  initial distance to the target (at least ``divergence_factor`` metres), or the
  state stops being finite: status ``diverged`` (unless the scenario sets
  ``stop_on_divergence: false``);

and it shows progress (simulated time, wall time) on every run that lasts more
than :data:`PROGRESS_AFTER_S` seconds, so a stiff or runaway run says so
instead of looking hung.  The checks run every few steps: a monitor call is a
Python call per step, kept lean (the log-memory check reads one sink's sample count:
every sink of a run logs at the same times, so rows times the bytes of one row of
every sink is what the logs hold).

:class:`PhaseProgress` shows the same kind of line for the long phases before the
integration (building a formation of many vehicles, tracing and compiling the loop).
"""

from __future__ import annotations

import sys
import time
from typing import Callable, Optional

import numpy as np

from se3drake.core._system import SingularConfigurationError, describe_state, ieee_arithmetic
from se3drake.core.limits import format_bytes, limit
from se3drake.core.progress import PROGRESS_AFTER_S




#: the checks run every this many steps (wall clock, divergence): a power of two.
CHECK_EVERY = 64


#: the stops of :meth:`RunWatch.message` (the compiled integrator's return codes,
#: :mod:`se3drake.run.batch_c`).
POSITION_NOT_FINITE, DIVERGED, WALL, STEPS, LOG_MEMORY = 3, 4, 5, 6, 7
WATCH_CODES = (POSITION_NOT_FINITE, DIVERGED, WALL, STEPS, LOG_MEMORY)




def log_sinks(system):
    """Every VectorLogSink of a diagram (nested diagrams searched), in its order."""
    from pydrake.systems.primitives import VectorLogSink
    out = []
    for s in system.GetSystems() if hasattr(system, "GetSystems") else ():
        if isinstance(s, VectorLogSink):
            out.append(s)
        elif hasattr(s, "GetSystems"):
            out.extend(log_sinks(s))
    return out


class RunWatch:
    """Budgets, divergence and progress for one simulation.

    Args:
        duration: the simulated time the run is to reach (s).
        position: ``position(context) -> x`` (3,), or None (no divergence check).
        target: the point the error is measured to (3,), or a function ``target(t)``
            (a moving reference x_d(t)).
        x0: the initial position (the error bound is relative to its distance).
        divergence_factor: the bound is ``factor * max(|x0 - target|, 1 m)``.
        stop_on_divergence: stop a diverging run (else only flag it).
        max_wall_time: wall-clock budget (s), None or inf for none.
        max_steps: integrator step budget, None for none.
        max_log_memory: bytes the diagram's log sinks may hold (None: the ceiling
            ``SE3DRAKE_MAX_LOG_MEMORY``); checked once :meth:`install` found the sinks.
        progress: True always, None after :data:`PROGRESS_AFTER_S`, False never.
        state: ``state(context)`` for the finiteness check and the messages.
    """

    def __init__(self, duration: float, *, position: Optional[Callable] = None,
                 target=None, x0=None, divergence_factor: float = 100.0,
                 stop_on_divergence: bool = True, max_wall_time: Optional[float] = None,
                 max_steps: Optional[int] = None, progress: Optional[bool] = None,
                 stream=None, state: Optional[Callable] = None, label: str = "",
                 max_log_memory: Optional[float] = None):
        self.duration = float(duration)
        self.position = position
        self.state = state
        if target is None or callable(target):
            self.target_at = target
        else:
            fixed = self._constant_target = np.asarray(target, dtype=float)
            self.target_at = lambda t: fixed
        self.target = self.target_at
        if position is not None and self.target is not None and x0 is not None:
            d0 = float(np.linalg.norm(np.asarray(x0, dtype=float) - self.target_at(0.0)))
            self.bound = float(divergence_factor) * max(d0, 1.0)
        else:
            self.bound = np.inf
        self.stop_on_divergence = bool(stop_on_divergence)
        self.max_wall_time = (np.inf if max_wall_time is None or max_wall_time <= 0
                              else float(max_wall_time))
        self.max_steps = np.inf if not max_steps else int(max_steps)
        self._mask = CHECK_EVERY - 1 if self.max_steps > CHECK_EVERY else 0
        #: where the log-memory budget comes from (for the message).
        self.log_budget_source = ("simulation.max_log_memory" if max_log_memory is not None
                                  else "SE3DRAKE_MAX_LOG_MEMORY")
        self.max_log_memory = float(limit("MAX_LOG_MEMORY") if max_log_memory is None
                                    else max_log_memory)
        self._log_probe = None           # one sink (its sample count), set by install
        self.log_row_bytes = 0           # bytes of one row of every sink
        self.progress = progress
        # resolved per run, not at import: a default argument would keep the stream
        # of the moment the module was imported (closed by then in-process)
        self.stream = sys.stderr if stream is None else stream
        self.label = label
        self.status = "completed"
        self.reason: Optional[str] = None
        self.diverged_at: Optional[float] = None
        self.steps = 0
        self._shown = False
        self._last_shown = 0.0
        self.wall0 = time.perf_counter()

    def install(self, simulator):
        from pydrake.systems.framework import EventStatus
        self._terminate = lambda msg: EventStatus.ReachedTermination(None, msg)
        self._ok = EventStatus.Succeeded()
        self.wall0 = time.perf_counter()
        sinks = log_sinks(simulator.get_system())
        self._log_probe = sinks[0] if sinks else None
        self.log_row_bytes = sum(8 * (lg.get_input_port().size() + 1) for lg in sinks)
        simulator.set_monitor(self)
        return self

    def log_rows(self, context) -> int:
        """The rows the sinks hold now (0 without sinks)."""
        if self._log_probe is None:
            return 0
        return int(self._log_probe.FindLog(context).num_samples())

    @property
    def stopped(self) -> bool:
        return self.status != "completed"

    def __call__(self, context):
        # Called by the Simulator after every step: one increment and one test on the
        # common path (a Python call per step is the cost of the watch).
        self.steps += 1
        if self.steps & self._mask:
            return None
        return self.check(context)

    def check(self, context):
        """Every check now (also called between the run's chunks)."""
        if self.max_steps - self.steps < CHECK_EVERY:
            self._mask = 0            # near the step budget: check every step
        t = context.get_time()
        wall = time.perf_counter() - self.wall0
        if self.position is not None and self.status == "completed":
            x = np.asarray(self.position(context), dtype=float)
            if not np.all(np.isfinite(x)):
                return self._stop(*self.message(POSITION_NOT_FINITE, t))
            if self.target is not None:
                e = float(np.linalg.norm(x - self.target_at(t)))
                if e > self.bound and self.diverged_at is None:
                    self.diverged_at = t
                    if self.stop_on_divergence:
                        return self._stop(*self.message(DIVERGED, t, error=e))
                    self.reason = self.message(DIVERGED, t, error=e)[1]
        if wall > self.max_wall_time:
            return self._stop(*self.message(WALL, t))
        if self.steps >= self.max_steps:
            return self._stop(*self.message(STEPS, t))
        if self._log_probe is not None:
            rows = self.log_rows(context)
            if rows * self.log_row_bytes > self.max_log_memory:
                return self._stop(*self.message(LOG_MEMORY, t, rows=rows))
        self.show(t, wall)
        return None

    def message(self, code, t, error=None, rows=None):
        """``(status, reason, t, budget)`` of a stop: ``code`` one of
        :data:`POSITION_NOT_FINITE`, :data:`DIVERGED` (``error``: the position error),
        :data:`WALL`, :data:`STEPS`, :data:`LOG_MEMORY` (``rows`` logged), at time ``t``
        (what :meth:`check` says, and the compiled integrator's stops,
        :meth:`apply`)."""
        if code == POSITION_NOT_FINITE:
            return "diverged", f"the position stopped being finite at t = {t:.6g} s", t, False
        if code == DIVERGED:
            return ("diverged", f"the position error reached {error:.4g} m at t = {t:.6g} s, "
                    f"past the divergence bound {self.bound:.4g} m (divergence_factor x the "
                    "initial distance)", t, False)
        if code == WALL:
            return ("stopped", f"the wall-clock budget of {self.max_wall_time:g} s ran out at "
                    f"t = {t:.6g} s of {self.duration:g} s ({self.steps} steps)", t, True)
        if code == STEPS:
            return ("stopped", f"the step budget of {self.max_steps} steps ran out at "
                    f"t = {t:.6g} s of {self.duration:g} s", t, True)
        if code == LOG_MEMORY:
            return ("stopped", f"the log-memory budget of {format_bytes(self.max_log_memory)} "
                    f"({self.log_budget_source} = {self.max_log_memory:.0f} bytes) ran out at "
                    f"t = {t:.6g} s of {self.duration:g} s: {rows} rows of "
                    f"{self.log_row_bytes} bytes logged in {self.steps} steps; raise "
                    "SE3DRAKE_MAX_LOG_MEMORY (bytes; simulation.max_log_memory sets it per "
                    "scenario) or log less often (simulation.log_period > 0)", t, True)
        raise ValueError(f"no watch stop has code {code!r}")

    def apply(self, outcome):
        """Take the watch's part of a compiled-integrator run
        (:class:`se3drake.run.batch.Outcome`): its steps, the divergence it flagged, and
        the stop it made (the same status and message as :meth:`check` on the Drake
        path); True when the run stopped on the watch."""
        self.steps = outcome.watch_steps
        if outcome.diverged_at is not None and self.diverged_at is None:
            self.diverged_at = outcome.diverged_at
            if outcome.code != DIVERGED:
                self.reason = self.message(DIVERGED, outcome.diverged_at,
                                           error=outcome.divergence_error)[1]
        if outcome.code in WATCH_CODES:
            err = outcome.divergence_error if outcome.code == DIVERGED else None
            self._stop(*self.message(outcome.code, outcome.t, error=err,
                                     rows=outcome.rows))
            return True
        return False

    def settings(self):
        """The watch's numbers for the compiled integrator
        (:meth:`se3drake.run.batch.CompiledIntegrator.run` keywords)."""
        constant = getattr(self, "_constant_target", None)
        return dict(position=self.position is not None,
                    target=constant, bound=self.bound,
                    stop_on_divergence=self.stop_on_divergence,
                    max_wall_time=self.max_wall_time,
                    watch_max_steps=None if self.max_steps == np.inf else self.max_steps,
                    max_log_memory=self.max_log_memory)

    def _stop(self, status, reason, t, budget=False):
        self.status, self.reason, self.budget = status, reason, budget
        return self._terminate(reason) if hasattr(self, "_terminate") else None

    def show(self, t, wall, final=False):
        if self.progress is False:
            return
        if not (self.progress or wall > PROGRESS_AFTER_S):
            return
        tty = getattr(self.stream, "isatty", lambda: False)()
        if not final and self._shown and wall - self._last_shown < (0.25 if tty else 5.0):
            return
        self._last_shown = wall
        self._shown = True
        frac = min(max(t / self.duration, 0.0), 1.0) if self.duration > 0 else 1.0
        n = 30
        k = int(round(frac * n))
        rate = t / wall if wall > 0 else 0.0
        line = (f"  {self.label}[{'#' * k}{'.' * (n - k)}] {100 * frac:3.0f}%  "
                f"t = {t:8.3f} s  wall {wall:6.1f} s  ({rate:.3g} sim-s per s, "
                f"{self.steps} steps)")
        self.stream.write(("\r" + line) if tty else (line + "\n"))
        self.stream.flush()

    def finish(self):
        if self._shown and getattr(self.stream, "isatty", lambda: False)():
            self.stream.write("\n")
            self.stream.flush()

    @property
    def wall(self) -> float:
        return time.perf_counter() - self.wall0


def failure_message(e, context, state=None) -> str:
    """One line for an error raised inside a run: what raised, the time and the state
    (unless the message already gives a time)."""
    msg = " ".join(str(e).split()) or type(e).__name__
    if not isinstance(e, SingularConfigurationError):
        msg = f"{type(e).__name__}: {msg}"
    if "t =" not in msg:
        where = f"at t = {context.get_time():.6g} s"
        if state is not None:
            try:
                where += f", state {describe_state(state(context))}"
            except Exception:  # noqa: BLE001 - the message must not fail
                pass
        msg = f"{msg} ({where})"
    return msg


@ieee_arithmetic
def advance(simulator, T: float, watch: RunWatch, state: Callable, *, chunks: int = 1,
            reword: Callable[[str], str] = lambda s: s):
    """Initialise ``simulator``, install ``watch`` and advance to ``T`` (in ``chunks``,
    checking the state between them); returns None for a run that reached T, or
    ``(status, reason, cause)``:

    * an error raised at initialisation or inside the integration (a singular
      configuration, an overflow in a profile): ``stopped``, with the time and state;
    * the watch's budget or divergence: its status, reason reworded by ``reword``;
    * a state that stopped being finite: ``diverged``;
    * Ctrl-C: ``interrupted``.

    The one loop behind :func:`se3drake.run.simulate.run`,
    :func:`se3drake.run.path_run.run_path_scenario` and
    :func:`se3drake.run.formation_run.run_formation`."""
    ctx = simulator.get_mutable_context()
    try:
        try:
            simulator.Initialize()
        except KeyboardInterrupt:
            raise
        except Exception as e:  # noqa: BLE001 - a stage is singular at the initial state
            return ("stopped", failure_message(e, ctx, state).replace(
                f"at t = {ctx.get_time():.6g} s", f"at t = {ctx.get_time():.6g} s, the "
                "initial state", 1), e)
        watch.install(simulator)
        for k in range(1, chunks + 1):
            try:
                simulator.AdvanceTo(T * k / chunks)
            except KeyboardInterrupt:
                raise
            except Exception as e:  # noqa: BLE001 - a callback raised inside the run
                return ("stopped", failure_message(e, ctx, state), e)
            if not watch.stopped:
                st = np.asarray(state(ctx), dtype=float)
                if not np.all(np.isfinite(st)):
                    return ("diverged", f"the state stopped being finite at t = "
                            f"{ctx.get_time():.6g} s: {describe_state(st)}", None)
                watch.check(ctx)           # the steps after the watch's last check
            if watch.stopped:
                return (watch.status, reword(watch.reason or ""), None)
    except KeyboardInterrupt as e:
        return ("interrupted", f"interrupted (Ctrl-C) at t = {ctx.get_time():.6g} s of "
                f"{T:g} s", e)
    return None


def conclude(failure, watch: RunWatch, partial: bool, reword=lambda s: s):
    """Raise for an early end unless ``partial`` (KeyboardInterrupt as itself, the rest
    as SingularConfigurationError); else return ``(status, reason, budget)`` for the
    result (a completed run that only flagged divergence keeps that reason)."""
    watch.finish()
    if failure is None:
        return ("completed", None if watch.reason is None else reword(watch.reason), False)
    if not partial:
        if isinstance(failure[2], KeyboardInterrupt):
            raise failure[2]
        raise SingularConfigurationError(failure[1]) from failure[2]
    budget = bool(getattr(watch, "budget", False)) and failure[0] == "stopped" \
        and failure[2] is None
    return failure[0], failure[1], budget
