"""Runs of a compiled loop with the compiled integrator: Drake's ``runge_kutta3`` and the
Simulator's step loop in C (:mod:`se3drake.run.batch_c`), no Python per step.

A :class:`~se3drake.run.compiled.CompiledLoop` whose Drake part is only loggers (no
noise source, hold or delay feeding the compiled block), integrated with
``runge_kutta3``, runs here with the steps Drake takes and, bit for bit, the states
Drake reaches: the same generated functions, the same tableau, error control, step
limits, projections and publishes (``tests/test_batch.py`` checks the steps and the
final state of every shipped scenario that qualifies against Drake's ``Simulator``).
What the run watch checks (:class:`~se3drake.run.watch.RunWatch`: the position finite,
the divergence bound, the wall-clock, step and log-memory budgets) is checked in C at the
same steps, and a failure reads as it does on the Drake path: a failed guard is the same
:class:`~se3drake.core._system.SingularConfigurationError`, a step below the minimum
Drake's own message.

:func:`unsupported` says why a loop cannot run here (the caller then keeps Drake's
Simulator, with a one-line notice); :class:`CompiledIntegrator` runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Sequence

import numpy as np

from se3drake.run.batch_c import ST_SIZE
from se3drake.run.compiled import block_inputs_text, failure_error


#: Drake's runge_kutta3: the error estimate's order, its loosest and default accuracy,
#: the first step as a fraction of the maximum step (RungeKutta3Integrator::DoInitialize).
ERROR_ORDER = 3
LOOSEST_ACCURACY = 1e-1
DEFAULT_ACCURACY = 1e-3
FIRST_STEP_FRACTION = 0.1

#: Return codes of the C runner (module doc of :mod:`se3drake.run.batch_c`).
COMPLETED, FAILED, MIN_STEP, POSITION_NOT_FINITE, DIVERGED, WALL, STEPS, LOG_MEMORY, \
    STATE_NOT_FINITE, STEP_BUDGET, LOG_FULL, PAUSED = range(12)

#: the integrators the compiled integrator reproduces.
INTEGRATORS = ("runge_kutta3",)

#: who steps a compiled loop: the compiled integrator (the default) or Drake's Simulator
#: (``--stepper drake``: the path every loop can take).
STEPPERS = ("compiled", "drake")

#: a single run may also take the stiff compiled integrator (RADAU5 in C,
#: :mod:`se3drake.run.stiff`): ``se3drake simulate --stepper stiff``.
SIMULATE_STEPPERS = STEPPERS + ("stiff",)


def check_stepper(stepper: Optional[str], choices: Sequence[str] = STEPPERS) -> str:
    """``stepper`` checked against ``choices`` (None: ``compiled``)."""
    stepper = "compiled" if stepper is None else stepper
    if stepper not in choices:
        raise ValueError(f"stepper must be one of {', '.join(choices)}, got {stepper!r}")
    return stepper


def unsupported(loop, simulation) -> Optional[str]:
    """Why ``loop`` (a CompiledLoop) with ``simulation`` (its settings) cannot run on the
    compiled integrator, or None when it can."""
    if simulation.integrator not in INTEGRATORS:
        return f"the integrator is {simulation.integrator}, not runge_kutta3"
    fns = loop.system.functions
    if fns.run is None:
        return "the loop runs as generated Python (no C compiler)"
    if loop.plan["inputs"]:
        names = sorted({p["name"].split(".")[0] for p in loop.plan["inputs"]})
        return f"Drake blocks feed the compiled loop ({', '.join(names)})"
    types = [t for t, kept in zip(loop.plan["system_types"], loop.plan["kept"]) if kept]
    others = sorted({t for t in types if t != "VectorLogSink"})
    if others:
        return f"the loop keeps Drake blocks with state ({', '.join(others)})"
    return None


@dataclass
class Outcome:
    """The end of a compiled-integrator run.

    Attributes:
        code: the runner's return code (:data:`COMPLETED`, :data:`FAILED`, ...).
        t: the time reached (a failed function's: the stage's time).
        x: the continuous state at ``t`` (the compiled loop's order).
        steps: integrator steps taken (Drake's ``get_num_steps_taken()``).
        logs: per logger name, ``(sample_times, data)`` with data (rows, size).
        error: the exception a Drake run would have raised (FAILED, MIN_STEP), or None.
        diverged_at, divergence_error: where the divergence bound was first passed
            (a run that flags divergence without stopping), else None.
        watch_steps: the monitor's step count.
    """
    code: int
    t: float
    x: np.ndarray
    steps: int
    logs: Dict[str, Any] = field(default_factory=dict)
    error: Optional[BaseException] = None
    diverged_at: Optional[float] = None
    divergence_error: Optional[float] = None
    watch_steps: int = 0
    rows: int = 0
    min_step: float = math.nan


def accuracy_in_use(accuracy) -> float:
    """Drake's runge_kutta3 working accuracy: the target, at most 0.1 (1e-3 if unset)."""
    a = float(accuracy) if accuracy is not None else math.nan
    if a > LOOSEST_ACCURACY:
        return LOOSEST_ACCURACY
    return DEFAULT_ACCURACY if math.isnan(a) else a


class _CRun:
    """What the compiled and the stiff integrators share: the run state ``_st`` and the
    log ``_log`` of their C (one layout, :mod:`se3drake.run.batch_c`); subclasses give
    ``_call(cfg, bounds, log)`` (one call of their runner) and ``_outcome(code)``."""

    def resume(self):
        """Go on from where the last call returned (after :data:`PAUSED`)."""
        return self._outcome(self.proceed())

    def proceed(self) -> int:
        """:meth:`resume` returning only the runner's code (the log grown when full)."""
        ffi = self._ffi
        cfgp = ffi.cast("double*", self._cfg.ctypes.data)
        bp = ffi.cast("double*", self._bounds.ctypes.data)
        while True:
            code = self._call(cfgp, bp, ffi.cast("double*", self._log.ctypes.data))
            if code != LOG_FULL:
                return code
            grown = np.zeros((2 * self._log.shape[0] + 16, self.row_size))
            grown[:self._log.shape[0]] = self._log
            self._log = grown

    def outcome(self, code: int = PAUSED):
        """The outcome of the run as it is now (``code``: what the runner returned;
        after a Ctrl-C caught between calls, :data:`PAUSED`)."""
        return self._outcome(code)

    @property
    def time(self) -> float:
        """The time the run has reached."""
        return float(self._st[0])

    @property
    def watch_steps(self) -> int:
        """The monitor's step count so far."""
        return int(self._st[3])

    def rows(self) -> int:
        """The rows logged so far."""
        return int(self._st[5])


class CompiledIntegrator(_CRun):
    """A compiled loop run by the C integrator.

    Args:
        loop: the :class:`~se3drake.run.compiled.CompiledLoop` (:func:`unsupported` is
            None for it).
        simulation: the scenario's run settings (accuracy, max step, log period).
        loggers: name -> VectorLogSink of ``loop.diagram``: what each one logs is found
            from the diagram's wiring (the compiled block's outputs).
        finite: the state entries checked finite between boundaries (default: the
            plant's state).
        target: a compiled output (``block.port``, exposed by the loop) whose first
            three entries are the divergence check's target at the check's time (a
            moving reference's x_d(t)); None: the constant ``target`` of :meth:`start`.
    """

    def __init__(self, loop, simulation, loggers: Dict[str, Any],
                 finite: Optional[Sequence[int]] = None, target: Optional[str] = None):
        self.loop = loop
        self.plan = plan = loop.plan
        self.fns = fns = loop.system.functions
        self.n = n = plan["num_states"]
        names = list(fns.names)
        # what each logger reads: a compiled output (its function) or the whole state
        system = loop.system
        sources = {}
        for (sin, pin), (sout, pout) in loop.diagram.connection_map().items():
            sources[sin.get_name()] = (sout, int(pout))
        whole, funs, self._columns = [], [], {}
        for name, lg in loggers.items():
            src, port = sources[lg.get_name()]
            if src is not system:
                raise ValueError(f"logger {name!r} does not read the compiled block")
            out = plan["outputs"][port]
            if out.get("whole_state"):
                self._columns[name] = ("whole", len(whole), n)
                whole.extend(range(n))
            else:
                k = names.index(out["function"])
                self._columns[name] = ("fun", len(funs), k)
                funs.append(k)
        offsets, at = {}, 1 + len(whole)
        for j, k in enumerate(funs):
            offsets[j] = at
            at += fns.size[names[k]]
        self.row_size = at
        self._slices = {}
        for name, (kind, i, k) in self._columns.items():
            lo = 1 + i if kind == "whole" else offsets[i]
            size = n if kind == "whole" else fns.size[names[k]]
            self._slices[name] = slice(lo, lo + size)
        plant = plan["system_names"].index("plant")
        self.plant_index = list(plan["state_index"][str(plant)])
        finite = self.plant_index if finite is None else list(finite)
        self.log_row_bytes = sum(8 * (lg.get_input_port().size() + 1)
                                 for lg in loggers.values())
        acc = accuracy_in_use(simulation.accuracy)
        max_step = float(simulation.max_step)
        period = float(simulation.log_period or 0.0)
        self._cfg_head = [acc, max_step, max_step * FIRST_STEP_FRACTION, ERROR_ORDER, period]
        self._cfg_tail = ([len(funs)] + funs + [len(whole)] + whole
                          + [len(finite)] + finite)
        self.period = period
        self._target_fn = -1
        if target is not None:
            out = next((o for o in plan["outputs"] if o["name"] == target), None)
            if out is None or out.get("whole_state") or fns.size[out["function"]] < 3:
                raise ValueError(f"the compiled loop has no output {target!r} of at least "
                                 "three entries")
            self._target_fn = names.index(out["function"])
            funs_sized = funs + [self._target_fn]
        else:
            funs_sized = funs
        biggest = max([fns.size[names[k]] for k in funs_sized] + [1])
        self._work = np.zeros(5 * n + biggest)
        self._st = np.zeros(ST_SIZE)
        self._x = np.zeros(n)
        ffi = fns._cast
        self._ffi = ffi
        self._ptr = {key: ffi.cast("double*", a.ctypes.data)
                     for key, a in (("work", self._work), ("st", self._st), ("x", self._x),
                                    ("z", fns.z))}
        self._log = np.zeros((0, self.row_size))
        self._run = fns.run

    # -- a run ---------------------------------------------------------------------------
    def run(self, x0, boundaries: Sequence[float], **settings) -> Outcome:
        """Integrate from t = 0, ``x0``, through each ``AdvanceTo`` boundary in turn
        (the keywords of :meth:`start`); the :class:`Outcome`."""
        return self._outcome(self.start(x0, boundaries, **settings))

    def start(self, x0, boundaries: Sequence[float], *, position: bool = True,
              target=None, bound: float = math.inf, stop_on_divergence: bool = True,
              max_wall_time: Optional[float] = None, watch_max_steps: Optional[int] = None,
              boundary_max_steps: Optional[int] = None, max_log_memory: float = math.inf,
              pause: bool = False, pause_every: float = 0.0,
              expected_rows: Optional[int] = None) -> int:
        """:meth:`run` returning only the runner's code (:meth:`outcome` reads the rest).

        The watch: ``position`` (the plant's position checked finite and, with a
        ``target`` (3,) or the integrator's target output, against ``bound``),
        ``stop_on_divergence``, ``max_wall_time`` (s), ``watch_max_steps`` (RunWatch's
        ``max_steps``), ``max_log_memory`` (bytes); ``boundary_max_steps``: more steps
        than this at a boundary stops the run (:data:`STEP_BUDGET`, the Monte Carlo's
        budget).  ``pause`` returns at a boundary (:data:`PAUSED`; :meth:`resume` or
        :meth:`proceed` goes on): at every one, or with ``pause_every`` > 0 once that
        many wall seconds have passed in the call, at the next boundary or watch check
        (every 64 steps; a caller showing progress or waiting for Ctrl-C; a run resumed
        between two steps goes on exactly as if it had not returned: the same steps)."""
        start_run(self, boundaries, position, target, bound, stop_on_divergence,
                  max_wall_time, watch_max_steps, boundary_max_steps, max_log_memory,
                  pause_every)
        self._x[:] = x0
        rows = expected_rows or self._guess_rows(self._bounds[-1] if len(self._bounds) else 0)
        if self._log.shape[0] < rows:
            self._log = np.zeros((rows, self.row_size))
        self._pause = pause
        return self.proceed()

    def _guess_rows(self, T):
        if self.period > 0:
            return int(T / self.period) + 8
        return 4096

    def _call(self, cfgp, bp, logp) -> int:
        return self._run(cfgp, bp, len(self._bounds), self._ptr["st"], self._ptr["x"],
                         self._ptr["z"], self._ptr["work"], logp, self._log.shape[0],
                         1 if self._pause else 0)

    def _outcome(self, code) -> Outcome:
        return outcome_of(self, code)


def outcome_of(integrator, code, cls=Outcome, **extra) -> Outcome:
    """The :class:`Outcome` (or ``cls``, a subclass, with ``extra`` fields) of a C run's
    return ``code``, read from an integrator's run state ``_st``, log ``_log`` (columns
    ``_slices``) and state ``_x``: the logs, the divergence it flagged, and for a failed
    generated function or a step below the minimum the error a Drake run raises (the
    same text).  Shared by :class:`CompiledIntegrator` and the stiff integrator
    (:mod:`se3drake.run.stiff`), whose C keep the same run state."""
    st = integrator._st
    rows = int(st[5])
    data = integrator._log[:rows]
    logs = {name: (data[:, 0].copy(), data[:, sl].copy())
            for name, sl in integrator._slices.items()}
    t = float(st[0])
    x = integrator._x.copy()
    out = cls(code=int(code), t=t, x=x, steps=int(st[2]), logs=logs,
              watch_steps=int(st[3]), rows=rows, **extra)
    if not math.isnan(st[8]):
        out.diverged_at, out.divergence_error = float(st[8]), float(st[9])
    plan, fns = integrator.plan, integrator.fns
    if code == FAILED:
        name = fns.names[int(st[10])]
        fns.g[0] = st[13]
        z = fns.z
        z[0] = t
        z[1:1 + integrator.n] = x
        out.error = failure_error(plan, fns, name, int(st[11]), t, x,
                                  lambda block: block_inputs_text(plan, fns, block))
    elif code == MIN_STEP:
        out.min_step = float(st[12])
        out.error = RuntimeError(
            f"Error control wants to select step smaller than minimum allowed "
            f"({float(st[12]):g}). This is typically an indication that some part of "
            "your system *with continuous state* is going unstable and/or is producing "
            "excessively large derivatives.")
    return out


def start_run(integrator, boundaries, position, target, bound, stop_on_divergence,
              max_wall_time, watch_max_steps, boundary_max_steps, max_log_memory,
              pause_every):
    """Set an integrator's ``_cfg`` (the watch's numbers between its own head and tail:
    :mod:`se3drake.run.batch_c`'s layout, which the stiff C shares), ``_bounds`` and a
    fresh run state ``_st`` (returned): t = 0, no step size yet, the watch's mask."""
    tgt = np.zeros(3) if target is None else np.asarray(target, dtype=float)
    wms = math.inf if not watch_max_steps else float(watch_max_steps)
    checked = target is not None or integrator._target_fn >= 0
    cfg = integrator._cfg_head + [
        float(integrator.plant_index[0]) if position else -1.0, *map(float, tgt),
        float(bound) if checked else math.inf, 1.0 if stop_on_divergence else 0.0,
        math.inf if not max_wall_time or max_wall_time <= 0 else float(max_wall_time),
        wms, math.inf if boundary_max_steps is None else float(boundary_max_steps),
        float(integrator.log_row_bytes), float(max_log_memory)] + integrator._cfg_tail + [
        max(float(pause_every), 0.0), float(integrator._target_fn)]
    integrator._cfg = np.asarray(cfg, dtype=float)
    integrator._bounds = np.asarray(boundaries, dtype=float)
    st = integrator._st
    st[:] = 0.0
    st[1] = math.nan
    st[6] = 63.0 if wms > 64 else 0.0
    st[8] = math.nan
    return st
