"""Running many copies of a few compiled programs as one Drake block: the signal buffer,
the schedules and :class:`MembersSystem`.

A *program* is one member's trace (:func:`se3drake.run.compiled_trace.trace`: its
functions ``derivatives``, ``output_j``, ``inputs_k``, each ``f(z, y, g)``); a *member*
runs one program on its own slice of the state and its own inputs.  Everything the
members exchange lives in one float array ``S``: ``S[0]`` the time, then the state,
then what the kept Drake blocks give (``held``), the members' run-time numbers, the
derivatives and every member function's outputs.  A *call* is (member, function):
gather the function's ``z`` from ``S`` (the time, the member's state, the ports it
reads), call it, scatter its ``y`` into ``S``.  A *schedule* is the calls one result
needs (every member's derivatives, every member's control, ...) in an order where a
call comes after the calls whose outputs it reads (found from the plan's inputs:
a cycle is an algebraic loop and a CompileError).  The C path runs a whole schedule in
one C call (:data:`SCHEDULER_C`, function pointers into the programs' libraries); without
a compiler the same schedule runs the generated Python.
"""

from __future__ import annotations

from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
from pydrake.systems.framework import LeafSystem

from se3drake.run.compiled import block_inputs_text, failure_error
from se3drake.run.compiled_build import CompileError, build_library

#: the schedule runner: a whole schedule per call from Python (kept in the cache like
#: every generated library).
SCHEDULER_C = r"""
#include <stdint.h>
typedef int (*se3_fn)(const double*, double*, double*);
typedef void (*se3_pj)(double*);

int se3_run(int64_t ncalls, const uint64_t* fns, const int64_t* zoff, const int64_t* zdst,
            const int64_t* zsrc, const int64_t* yoff, const int64_t* ydst, double* S,
            double* z, double* y, double* g, int64_t* failed)
{
    for (int64_t c = 0; c < ncalls; ++c) {
        for (int64_t k = zoff[c]; k < zoff[c + 1]; ++k) z[zdst[k]] = S[zsrc[k]];
        int rc = ((se3_fn)(uintptr_t)fns[c])(z, y, g);
        if (rc) { failed[0] = c; return rc; }
        for (int64_t k = yoff[c]; k < yoff[c + 1]; ++k) S[ydst[k]] = y[k - yoff[c]];
    }
    return 0;
}

void se3_project(int64_t n, const uint64_t* fns, const int64_t* off, double* x)
{
    for (int64_t i = 0; i < n; ++i) ((se3_pj)(uintptr_t)fns[i])(x + off[i]);
}
"""

_SCHEDULER = None


def _scheduler(progress=None):
    """(ffi, lib) of :data:`SCHEDULER_C`, or None without a C compiler."""
    global _SCHEDULER
    if _SCHEDULER is None:
        import cffi
        path = build_library(SCHEDULER_C, progress)
        if path is None:
            return None
        ffi = cffi.FFI()
        ffi.cdef("int se3_run(int64_t, const uint64_t*, const int64_t*, const int64_t*, "
                 "const int64_t*, const int64_t*, const int64_t*, double*, double*, "
                 "double*, double*, int64_t*);\n"
                 "void se3_project(int64_t, const uint64_t*, const int64_t*, double*);")
        _SCHEDULER = (ffi, ffi.dlopen(str(path)))
    return _SCHEDULER


def function_addresses(fns) -> Optional[Dict[str, int]]:
    """The machine addresses of a C program's functions (``project`` included), None for
    generated Python.  The library is opened again (the same handle: dlopen counts)."""
    if fns.kind != "c":
        return None
    import cffi
    ffi = cffi.FFI()
    ffi.cdef("".join(f"int {n}(const double*, double*, double*);\n" for n in fns.names)
             + "void project(double*);")
    lib = ffi.dlopen(str(fns.library))
    out = {n: int(ffi.cast("uintptr_t", getattr(lib, n))) for n in fns.names}
    out["project"] = int(ffi.cast("uintptr_t", lib.project))
    fns._member_handles = (ffi, lib)           # kept open as long as the functions
    return out


class Member:
    """One member: its program (``program.plan``, ``program.fns``), its state offset in
    the whole state, and ``resolve(port index) -> (S indices, (member, function) or
    None)``: where each of its program's input ports is read from."""

    def __init__(self, index, program, x_offset, resolve: Callable, rename: Callable):
        self.index, self.program, self.x_offset = index, program, x_offset
        self.resolve, self.rename = resolve, rename
        self._plan = None

    @property
    def plan(self):
        """The program's plan with this member's block names (for messages)."""
        if self._plan is None:
            p = dict(self.program.plan)
            p["system_names"] = [self.rename(s) for s in p["system_names"]]
            p["state_names"] = [self.rename(s) for s in p["state_names"]]
            self._plan = p
        return self._plan


class Layout:
    """The signal buffer's layout: ``take(n)`` reserves n entries."""

    def __init__(self, start=0):
        self.size = start

    def take(self, n):
        lo = self.size
        self.size += int(n)
        return lo


class Schedules:
    """The members' calls, laid out in ``S`` (module doc).  ``outputs[(m, name)]`` is
    where call (m, name) writes; the derivatives of member m go to
    ``S[d0 + x_offset + i]``."""

    def __init__(self, members: List[Member], layout: Layout, num_states: int):
        self.members, self.layout, self.n = members, layout, num_states
        self.d0 = layout.take(num_states)
        self.outputs: Dict[Tuple[int, str], int] = {}
        self._fn = [{f["name"]: f for f in m.program.plan["functions"]} for m in members]

    def output_base(self, m, name):
        """S index of call (m, name)'s first output (reserved on first use)."""
        key = (m, name)
        base = self.outputs.get(key)
        if base is None:
            if name == "derivatives":
                base = self.d0 + self.members[m].x_offset
            else:
                base = self.layout.take(len(self._fn[m][name]["outputs"]))
            self.outputs[key] = base
        return base

    def _gather(self, m, ports):
        mem = self.members[m]
        plan = mem.program.plan
        n = plan["num_states"]
        dst = [0] + list(range(1, 1 + n))
        src = [0] + list(range(1 + mem.x_offset, 1 + mem.x_offset + n))
        deps = []
        for pi in ports:
            p = plan["inputs"][pi]
            idx, dep = mem.resolve(pi)
            dst += range(p["slot"], p["slot"] + p["size"])
            src += idx
            if dep is not None:
                deps.append(dep)
        return dst, src, deps

    def full_gather(self, m):
        """(z slots, S indices) of every input of member m (a failure's message)."""
        dst, src, _ = self._gather(m, range(len(self.members[m].program.plan["inputs"])))
        return np.array(dst, dtype=np.int64), np.array(src, dtype=np.int64)

    def build(self, roots) -> "Schedule":
        """The schedule of the calls ``roots`` need, dependencies first."""
        order, state, info = [], {}, {}

        def visit(node):
            st = state.get(node)
            if st == 2:
                return
            if st == 1:
                m, name = node
                raise CompileError(f"compile_formation: an algebraic loop through member "
                                   f"{m}'s function {name}")
            state[node] = 1
            m, name = node
            dst, src, deps = self._gather(m, self._fn[m][name]["inputs"])
            info[node] = (dst, src)
            for d in deps:
                visit(d)
            state[node] = 2
            order.append(node)

        for r in roots:
            visit(r)
        return Schedule(self, order, info)


class Schedule:
    """One schedule's calls as arrays for :data:`SCHEDULER_C` (and the Python path)."""

    def __init__(self, owner: Schedules, order, info):
        self.calls = order
        zoff, zdst, zsrc, yoff, ydst, fns = [0], [], [], [0], [], []
        self.py = []
        for m, name in order:
            dst, src = info[(m, name)]
            zdst += dst
            zsrc += src
            zoff.append(len(zdst))
            size = len(owner._fn[m][name]["outputs"])
            base = owner.output_base(m, name)
            ydst += range(base, base + size)
            yoff.append(len(ydst))
            prog = owner.members[m].program
            fns.append(prog.addresses[name] if prog.addresses else 0)
            self.py.append((prog.fns, name, np.array(dst, dtype=np.int64),
                            np.array(src, dtype=np.int64),
                            np.arange(base, base + size, dtype=np.int64)))
        a = lambda v, t=np.int64: np.ascontiguousarray(np.array(v, dtype=t))  # noqa: E731
        self.zoff, self.zdst, self.zsrc = a(zoff), a(zdst), a(zsrc)
        self.yoff, self.ydst, self.fns = a(yoff), a(ydst), a(fns, np.uint64)
        self.compiled = all(owner.members[m].program.addresses for m, _ in order)
        self.pointers = None


class MembersSystem(LeafSystem):
    """Every member's continuous state and functions as one LeafSystem (float only).

    Ports: ``state`` (the whole state, Drake's own port), ``held`` (input, what the kept
    hold gives, when there is one) and one vector output per entry of ``outputs``:
    ``{name: (S indices, schedule, reads held)}`` (``control``, ``sources``, ...).
    Built by :func:`se3drake.run.compiled_formation.compile_formation`."""

    def __init__(self, schedules: Schedules, derivatives: Schedule, outputs, held=None,
                 params=None, projections=None):
        LeafSystem.__init__(self)
        self.schedules = schedules
        n = schedules.n
        self._n = n
        self.S = np.zeros(schedules.layout.size)
        if params is not None:
            lo, values = params
            self.S[lo:lo + len(values)] = values
        xc = self.DeclareContinuousState(n)
        self.DeclareStateOutputPort("state", xc)
        self._held = None
        if held is not None:
            self._h0, size = held
            self._held = self.DeclareVectorInputPort("held", size)
        self._deriv = derivatives
        width = max([1] + [m.program.plan["num_inputs"] for m in schedules.members])
        ysize = max([1] + [len(f["outputs"]) for m in schedules.members
                           for f in m.program.plan["functions"]])
        self._z, self._y, self._g = np.zeros(width), np.zeros(ysize), np.zeros(1)
        self._failed = np.zeros(1, dtype=np.int64)
        sched = _scheduler() if derivatives.compiled else None
        self._c = sched
        if sched is not None:
            ffi = sched[0]
            self._ptr = {k: ffi.cast("double*", v.ctypes.data) for k, v in
                         (("S", self.S), ("z", self._z), ("y", self._y), ("g", self._g))}
            self._pfail = ffi.cast("int64_t*", self._failed.ctypes.data)
        for name, (idx, schedule, reads_held) in outputs.items():
            prereq = {self.time_ticket(), self.xc_ticket()}
            if reads_held and self._held is not None:
                prereq.add(self.input_port_ticket(self._held.get_index()))
            self.DeclareVectorOutputPort(
                name, len(idx), lambda c, o, idx=np.asarray(idx), s=schedule, h=reads_held:
                self._calc(c, o, idx, s, h), prerequisites_of_calc=prereq)
        self._proj = projections
        if projections is not None:
            self.DeclarePerStepUnrestrictedUpdateEvent(self._project)
        self.kind = "c" if sched is not None else "python"

    def _load(self, context, held=True):
        S = self.S
        S[0] = context.get_time()
        S[1:1 + self._n] = context.get_continuous_state_vector().CopyToVector()
        if held and self._held is not None:
            lo = self._h0
            v = self._held.Eval(context)
            S[lo:lo + len(v)] = v

    def _run(self, schedule: Schedule, context):
        if self._c is not None:
            args = schedule.pointers
            if args is None:
                ffi = self._c[0]
                args = schedule.pointers = tuple(
                    ffi.cast(t, v.ctypes.data) for t, v in
                    (("uint64_t*", schedule.fns), ("int64_t*", schedule.zoff),
                     ("int64_t*", schedule.zdst), ("int64_t*", schedule.zsrc),
                     ("int64_t*", schedule.yoff), ("int64_t*", schedule.ydst)))
            p = self._ptr
            rc = self._c[1].se3_run(len(schedule.calls), *args, p["S"], p["z"], p["y"],
                                    p["g"], self._pfail)
            if rc:
                self._fail(schedule, int(self._failed[0]), rc, context, self._z, self._g)
            return
        S = self.S
        for c, (fns, name, zdst, zsrc, ydst) in enumerate(schedule.py):
            fns.z[zdst] = S[zsrc]
            rc = fns.call[name]()
            if rc:
                self._fail(schedule, c, rc, context, fns.z, fns.g)
            S[ydst] = fns.y[name][:len(ydst)]

    def DoCalcTimeDerivatives(self, context, derivatives):
        self._load(context)
        self._run(self._deriv, context)
        d0 = self.schedules.d0
        derivatives.SetFromVector(self.S[d0:d0 + self._n])

    def _calc(self, context, output, idx, schedule, reads_held):
        self._load(context, reads_held)
        self._run(schedule, context)
        output.SetFromVector(self.S[idx])

    def _fail(self, schedule, c, rc, context, z, g):
        """The failed call's SingularConfigurationError, naming the member's block."""
        m, name = schedule.calls[c]
        mem = self.schedules.members[m]
        fns = mem.program.fns
        dst, src = self.schedules.full_gather(m)
        fns.z[:] = 0.0
        fns.z[dst] = self.S[src]
        fns.g[0] = g[0]
        x = self.S[1 + mem.x_offset:1 + mem.x_offset + mem.program.plan["num_states"]].copy()
        plan = mem.plan
        raise failure_error(plan, fns, name, rc, context.get_time(), x,
                            lambda block: block_inputs_text(plan, fns, block))

    def _project(self, context, state):
        xc = state.get_mutable_continuous_state().get_mutable_vector()
        x = np.ascontiguousarray(xc.CopyToVector())
        addresses, offsets, members = self._proj
        if self._c is not None and addresses is not None:
            ffi, lib = self._c
            lib.se3_project(len(offsets), ffi.cast("uint64_t*", addresses.ctypes.data),
                            ffi.cast("int64_t*", offsets.ctypes.data),
                            ffi.cast("double*", x.ctypes.data))
        else:
            for mem in members:
                lo = mem.x_offset
                hi = lo + mem.program.plan["num_states"]
                x[lo:hi] = mem.program.fns.project(x[lo:hi])
        xc.SetFromVector(x)
