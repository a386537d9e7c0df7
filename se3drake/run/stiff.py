"""Runs of a compiled loop with the stiff compiled integrator: RADAU5 (a 3-stage Radau IIA
method, :mod:`se3drake.run.radau_c`) in the Simulator's step loop in C, sample-and-hold
delay lines included (:mod:`se3drake.run.stiff_c`), no Python per step.

For the loops Drake integrates with ``radau3``: a stiff loop such as Chapter 6's full
rotor model (its rotor pole is near -4250 1/s) runs on the same generated functions, but
the implicit integrator, its Newton iterations and finite-difference Jacobian, the
holds' periodic updates, the loggers' publishes and the run watch are C.  It is *not*
Drake's radau3 step for step (another scheme, so not bit for bit): a fifth-order,
L-stable, stiffly accurate scheme, whose error at the same accuracy is smaller than
radau3's (``tests/test_stiff.py`` measures both against a tight-tolerance reference).
The step loop is Drake's: every step stops at the loggers' publish times, the holds'
sample and release times and the ``AdvanceTo`` boundaries; a hold updates at the start
of the step after its event, a logger publishes at the end of the step that reaches its
time; the watch (:class:`~se3drake.run.watch.RunWatch`) is checked at the steps
:mod:`se3drake.run.batch` checks it, with the same codes and :class:`Outcome`.

Why RADAU5: the loop is stiff (explicit runge_kutta3 needs 101246 steps), its steps are
mostly set by its events (a publish every 0.01 s, the hold's events), so the cost per
step decides; a fifth-order collocation method with one Jacobian and two small
factorisations for many steps converges in about one Newton iteration (three derivative
evaluations) per step, with an error estimate and a step control proven on stiff
problems, and it is stiffly accurate and L-stable (the rotor mode is damped, not
merely stable, at h = 0.01 s, h lambda = -42).

The C is one library for every loop (:func:`runner_library`, compiled once into the
cache folder), calling a loop's generated functions through their addresses: the loops'
own libraries are not touched (nor their compilation time).

The loops it takes: the compiled block, loggers that read it, and
:class:`~se3drake.blocks.sample_and_hold.SampleAndHoldDelay` blocks fed by the compiled
block and feeding only it (:func:`unsupported` says why another loop is not taken:
noise sources, zero-order holds, another integrator, no C compiler).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from se3drake.run.batch import (Outcome, _CRun, accuracy_in_use, outcome_of,
                                start_run)
from se3drake.run.compiled_build import build_library, cache_dir
from se3drake.run.compiled_trace import block_type
from se3drake.run.radau_c import work_size
from se3drake.run.stiff_c import (SCFG_HEAD, ST_EULER, ST_FACCON, ST_FACTORISATIONS,
                                  ST_FEVALS, ST_FIRST, ST_JACOBIANS, ST_NEWTON, ST_REJECTED,
                                  ST_SIZE, STIFF_DECL, stiff_source)

#: the Drake integrators this one stands in for.
INTEGRATORS = ("radau3",)

#: RADAU5's defaults: Newton iterations at most, the Jacobian kept while the Newton
#: contraction rate stays below ``THET``; an event-limited step of at most ``TINY``
#: max(1, t) is an explicit Euler step.
NIT = 7
THET = 0.001
TINY = 1e-12
#: the first step as a fraction of the maximum step (as batch's runge_kutta3).
FIRST_STEP_FRACTION = 0.1

_HOLD = "SampleAndHoldDelay"

#: the runner's library, loaded once per process: (ffi, lib), or None (no C compiler).
_RUNNER: Dict[str, Any] = {}


def runner_library():
    """(ffi, lib) of the stiff runner (:mod:`se3drake.run.stiff_c`), compiled once into
    the cache folder (about 1 s), or None without a C compiler."""
    key = str(cache_dir())
    if key not in _RUNNER:
        path = build_library(stiff_source())
        if path is None:
            _RUNNER[key] = None
        else:
            import cffi        # as compiled_build loads the loops' libraries
            ffi = cffi.FFI()
            ffi.cdef(STIFF_DECL)
            _RUNNER[key] = (ffi, ffi.dlopen(str(path)))
    return _RUNNER[key]


@dataclass
class Hold:
    """A sample-and-hold delay line run in C: the Drake ``system``, the generated
    ``function`` whose outputs it samples, the ``slot`` of its output in ``z`` and the
    ``offset`` of its discrete state in the runner's ``dst``."""
    name: str
    system: Any
    function: int
    slot: int
    offset: int

    @property
    def size(self) -> int:
        return int(self.system.size)

    @property
    def q(self) -> int:
        return int(self.system.q)

    @property
    def length(self) -> int:
        """Doubles of ``dst``: two flags, q + 1 samples, the register, a new sample."""
        return 2 + (self.q + 3) * self.size

    def config(self) -> List[float]:
        s = self.system
        return [float(s.size), float(s.q), float(s.period), float(s.r), float(self.function),
                float(self.slot), float(self.offset), 0.0]


def holds_of(loop):
    """``(holds, None)`` for a compiled loop the stiff integrator takes, else
    ``(None, why not)``."""
    plan, system = loop.plan, loop.system
    names = list(system.functions.names)
    by_name = {s.get_name(): s for s in loop.diagram.GetSystems()}
    others = sorted({block_type(t) for t, kept in zip(plan["system_types"], plan["kept"])
                     if kept and block_type(t) not in ("VectorLogSink", _HOLD)})
    if others:
        return None, f"the loop keeps Drake blocks with state ({', '.join(others)})"
    feeds: Dict[str, list] = {}          # system name -> [(input port, source, its port)]
    for (sin, pin), (sout, pout) in loop.diagram.connection_map().items():
        feeds.setdefault(sin.get_name(), []).append((int(pin), sout, int(pout)))
    holds, at = [], 0
    for k, kept in enumerate(plan["kept"]):
        if not kept or block_type(plan["system_types"][k]) != _HOLD:
            continue
        name = loop.kept_names[k]
        hold = by_name[name]
        src = feeds.get(name, [])
        if len(src) != 1 or src[0][1] is not system:
            return None, f"the hold {name!r} is not fed by the compiled loop"
        out = plan["outputs"][src[0][2]]
        if out.get("whole_state"):
            return None, f"the hold {name!r} samples the whole state"
        readers = {sin for sin, lst in feeds.items() for _, s, _ in lst if s is hold}
        if readers - {system.get_name()}:
            return None, f"the hold {name!r} feeds a block that is not compiled"
        slots = [p["slot"] for p in plan["inputs"] if p["source"][0] == k]
        if len(slots) != 1:
            return None, f"the hold {name!r} does not feed the compiled loop once"
        h = Hold(name, hold, names.index(out["function"]), int(slots[0]), at)
        holds.append(h)
        at += h.length
    stray = sorted({plan["system_names"][p["source"][0]] for p in plan["inputs"]
                    if block_type(plan["system_types"][p["source"][0]]) != _HOLD})
    if stray:
        return None, f"Drake blocks feed the compiled loop ({', '.join(stray)})"
    return holds, None


def unsupported(loop, simulation) -> Optional[str]:
    """Why ``loop`` (a CompiledLoop) with ``simulation`` (its settings) cannot run on the
    stiff compiled integrator, or None when it can."""
    if simulation.integrator not in INTEGRATORS:
        return (f"the integrator is {simulation.integrator}, not "
                f"{' or '.join(INTEGRATORS)}")
    if loop.system.functions.kind != "c":
        return "the loop runs as generated Python (no C compiler)"
    if runner_library() is None:
        return "the stiff runner's C did not compile"
    return holds_of(loop)[1]


@dataclass
class StiffOutcome(Outcome):
    """:class:`~se3drake.run.batch.Outcome` plus the integrator's counts (``stats``:
    ``derivative_evaluations``, ``jacobians``, ``factorisations``, ``rejected``
    (attempts), ``newton_iterations``, ``euler_steps``) and the holds' discrete state
    (``discrete``: name -> (buffer, register)); ``wall``: the C run's wall seconds."""
    stats: Dict[str, int] = field(default_factory=dict)
    wall: float = 0.0
    discrete: Dict[str, Any] = field(default_factory=dict)


class StiffIntegrator(_CRun):
    """A compiled loop run by the stiff C integrator.

    Args:
        loop: the :class:`~se3drake.run.compiled.CompiledLoop` (:func:`unsupported` is
            None for it).
        simulation: the run settings (``accuracy``: RADAU5's relative and absolute
            tolerance, at most 0.1, 1e-3 if unset; ``max_step``; ``log_period``).
        loggers: name -> VectorLogSink of ``loop.diagram``, each reading the compiled
            block.
        finite: the state entries checked finite between boundaries (default: the
            plant's state).
        target: a compiled output (``block.port``) whose first three entries are the
            divergence check's target at the check's time; None: :meth:`run`'s constant.
        thet: RADAU5's Jacobian reuse threshold (:data:`THET`).
    """

    def __init__(self, loop, simulation, loggers: Dict[str, Any],
                 finite: Optional[Sequence[int]] = None, target: Optional[str] = None,
                 thet: float = THET):
        why = unsupported(loop, simulation)
        if why is not None:
            raise ValueError(f"the stiff compiled integrator cannot run this loop: {why}")
        self.loop, self.plan = loop, loop.plan
        self.fns = fns = loop.system.functions
        self.n = n = self.plan["num_states"]
        self.holds = holds_of(loop)[0]
        names = list(fns.names)
        sources = {sin.get_name(): (sout, int(pout))
                   for (sin, _), (sout, pout) in loop.diagram.connection_map().items()}
        whole, funs, columns = [], [], {}
        for name, lg in loggers.items():
            src, port = sources[lg.get_name()]
            if src is not loop.system:
                raise ValueError(f"logger {name!r} does not read the compiled block")
            out = self.plan["outputs"][port]
            if out.get("whole_state"):
                columns[name] = slice(1 + len(whole), 1 + len(whole) + n)
                whole.extend(range(n))
            else:
                k = names.index(out["function"])
                columns[name] = (len(funs), fns.size[names[k]])
                funs.append(k)
        at = 1 + len(whole)
        self._slices = {}
        for name, c in columns.items():
            if isinstance(c, tuple):
                c = slice(at + sum(fns.size[names[k]] for k in funs[:c[0]]),
                          at + sum(fns.size[names[k]] for k in funs[:c[0]]) + c[1])
            self._slices[name] = c
        self.row_size = at + sum(fns.size[names[k]] for k in funs)
        plant = self.plan["system_names"].index("plant")
        self.plant_index = list(self.plan["state_index"][str(plant)])
        finite = self.plant_index if finite is None else list(finite)
        self._target_fn = -1
        if target is not None:
            out = next((o for o in self.plan["outputs"] if o["name"] == target), None)
            if out is None or out.get("whole_state") or fns.size[out["function"]] < 3:
                raise ValueError(f"the compiled loop has no output {target!r} of at least "
                                 "three entries")
            self._target_fn = names.index(out["function"])
        self.log_row_bytes = sum(8 * (lg.get_input_port().size() + 1)
                                 for lg in loggers.values())
        acc = accuracy_in_use(simulation.accuracy)
        self.max_step = max_step = float(simulation.max_step)
        self.period = float(simulation.log_period or 0.0)
        self._cfg_head = [acc, max_step, max_step * FIRST_STEP_FRACTION, 5.0, self.period]
        self._cfg_tail = ([len(funs)] + funs + [len(whole)] + whole
                          + [len(finite)] + finite)
        rtol = 0.1 * acc ** (2.0 / 3.0)           # RADAU5's transformed tolerances
        fnewt = max(10 * np.finfo(float).eps / rtol, min(0.03, math.sqrt(rtol)))
        scfg = [rtol, rtol, float(thet), fnewt, float(NIT), TINY, float(len(self.holds))]
        assert len(scfg) == SCFG_HEAD
        self._scfg = np.asarray(scfg + [v for h in self.holds for v in h.config()])
        self._dst = np.zeros(max(1, sum(h.length for h in self.holds)))
        self._work = np.zeros(work_size(n, max(list(fns.size.values()) + [1])))
        self._st = np.zeros(ST_SIZE)
        self._x = np.zeros(n)
        self._log = np.zeros((0, self.row_size))
        self._ffi, self._lib = ffi, lib = runner_library()
        self._bind(ffi, names)
        self._ptr = {key: ffi.cast("double*", a.ctypes.data) for key, a in (
            ("work", self._work), ("st", self._st), ("x", self._x), ("z", fns.z),
            ("scfg", self._scfg), ("dst", self._dst))}
        self._stiff = lib.se3_stiff_run

    def _bind(self, ffi, names):
        """The se3s_lib_t of the loop's library: its functions' and project's addresses."""
        fns = self.fns
        local, dl = fns._keep
        addr = [int(local.cast("intptr_t", getattr(dl, name))) for name in names]
        self._c_funs = ffi.new("se3s_fn_t[]", [ffi.cast("se3s_fn_t", a) for a in addr])
        self._c_sizes = ffi.new("int[]", [int(fns.size[name]) for name in names])
        self._c_lib = ffi.new("se3s_lib_t*")
        self._c_lib.f = self._c_funs
        self._c_lib.size = self._c_sizes
        self._c_lib.n = int(self.n)
        self._c_lib.project = ffi.cast("se3s_proj_t",
                                       int(local.cast("intptr_t", dl.project)))

    # -- the holds' state ----------------------------------------------------------------
    def set_discrete(self, discrete: Optional[Dict[str, Any]] = None, context=None):
        """The holds' discrete state: ``discrete`` (name -> (buffer, register)), else
        read from ``context`` (a root context of ``loop.diagram``), else each hold's
        initial output (a default context's)."""
        for h in self.holds:
            s, size, q = h.system, h.size, h.q
            if discrete is not None and h.name in discrete:
                buf, reg = discrete[h.name]
            elif context is not None:
                c = s.GetMyContextFromRoot(context)
                buf = c.get_discrete_state(0).CopyToVector()
                reg = c.get_discrete_state(1).CopyToVector()
            else:
                buf, reg = np.tile(s.initial_output, q + 1), s.initial_output
            d = self._dst[h.offset:h.offset + h.length]
            d[:] = 0.0
            d[2:2 + (q + 1) * size] = np.asarray(buf, dtype=float).reshape(-1)
            d[2 + (q + 1) * size:2 + (q + 2) * size] = np.asarray(reg, dtype=float).reshape(-1)

    def discrete(self) -> Dict[str, Any]:
        """The holds' discrete state now: name -> (buffer, register)."""
        out = {}
        for h in self.holds:
            q, size = h.q, h.size
            d = self._dst[h.offset:h.offset + h.length]
            out[h.name] = (d[2:2 + (q + 1) * size].copy(),
                           d[2 + (q + 1) * size:2 + (q + 2) * size].copy())
        return out

    # -- a run ---------------------------------------------------------------------------
    def run(self, x0, boundaries: Sequence[float], **settings) -> StiffOutcome:
        """Integrate from t = 0, ``x0``, through each ``AdvanceTo`` boundary in turn
        (the keywords of :meth:`start`); the :class:`StiffOutcome`."""
        return self._outcome(self.start(x0, boundaries, **settings))

    def start(self, x0, boundaries: Sequence[float], *, discrete=None, context=None,
              position: bool = True, target=None, bound: float = math.inf,
              stop_on_divergence: bool = True, max_wall_time: Optional[float] = None,
              watch_max_steps: Optional[int] = None,
              boundary_max_steps: Optional[int] = None, max_log_memory: float = math.inf,
              pause: bool = False, pause_every: float = 0.0,
              expected_rows: Optional[int] = None) -> int:
        """:meth:`run` returning only the runner's code (:meth:`outcome` reads the rest).

        The holds start from ``discrete`` or ``context`` (:meth:`set_discrete`).  The
        watch, as :meth:`se3drake.run.batch.CompiledIntegrator.run`'s: ``position``
        (the plant's position checked finite and, with a ``target`` (3,) or the
        integrator's target output, against ``bound``), ``stop_on_divergence``,
        ``max_wall_time`` (s), ``watch_max_steps``, ``max_log_memory`` (bytes),
        ``boundary_max_steps`` (:data:`~se3drake.run.batch.STEP_BUDGET`); ``pause``
        returns at a boundary (:data:`~se3drake.run.batch.PAUSED`), at every one or
        once ``pause_every`` wall seconds have passed."""
        self.set_discrete(discrete, context)
        st = start_run(self, boundaries, position, target, bound, stop_on_divergence,
                       max_wall_time, watch_max_steps, boundary_max_steps, max_log_memory,
                       pause_every)
        st[ST_FACCON] = 1.0
        st[ST_FIRST] = 1.0
        self._x[:] = x0
        T = self._bounds[-1] if len(self._bounds) else 0.0
        rows = expected_rows or (int(T / self.period) + 8 if self.period > 0 else 4096)
        if self._log.shape[0] < rows:
            self._log = np.zeros((rows, self.row_size))
        self._pause = pause
        return self.proceed()

    def _call(self, cfgp, bp, logp) -> int:
        p = self._ptr
        return self._stiff(self._c_lib, cfgp, bp, len(self._bounds), p["st"], p["x"],
                           p["z"], p["work"], logp, self._log.shape[0],
                           1 if self._pause else 0, p["scfg"], p["dst"])

    def stats(self) -> Dict[str, int]:
        """The integrator's counts so far (:class:`StiffOutcome`)."""
        st = self._st
        return {key: int(st[i]) for key, i in (
            ("derivative_evaluations", ST_FEVALS), ("jacobians", ST_JACOBIANS),
            ("factorisations", ST_FACTORISATIONS), ("rejected", ST_REJECTED),
            ("newton_iterations", ST_NEWTON), ("euler_steps", ST_EULER))}

    def _outcome(self, code) -> StiffOutcome:
        return outcome_of(self, code, StiffOutcome, stats=self.stats(),
                          discrete=self.discrete(), wall=float(self._st[7]))
