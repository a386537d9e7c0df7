"""The formation's compiled backend: one program per distinct member, every member run
through it (:func:`compile_formation`).

:func:`se3drake.run.compiled.compile_loop` of a whole formation traces the team block
``formation`` with every vehicle in it: one straight-line program whose size grows with
the team (50 vehicles took 91 s to build; 1000 gave 78 MB of C that gcc had not compiled
after 25 minutes).  Here the formation is split along its members instead:

1. each vehicle is a loop of its own (:func:`se3drake.loops.formation_members.add_member`:
   plant, state split, extraction, tracker and its share of the first stage, a
   FormationMemberController whose coupling inputs are its neighbours' signals and the
   run-time ``offsets``);
2. members with the same structure (:func:`~se3drake.loops.formation_members.member_key`:
   vehicle, laws, gains, weights, pinning; not the offsets nor the initial state) share
   one *program*: one member of each structure is traced (its coupling inputs fed by
   stand-ins, kept Drake blocks, so they become the program's inputs), with its
   translational state, acceleration, jerk and control exposed, and compiled once
   (cached on disk like every compiled loop: the trace keyed by the structure, the
   library by its source);
3. one :class:`~se3drake.run.member_schedule.MembersSystem` holds every member's state
   and runs the members' functions in dependency order (accelerations before the jerks
   that read them, jerks before the derivatives), in one C call per evaluation
   (:mod:`se3drake.run.member_schedule`);
4. the link holds stay one Drake SampleAndHoldDelay (every source's (x, v) in one
   vector: the same samples as one block per source), the loggers two VectorLogSinks (the
   whole state, every control); the handle gives per-vehicle views of them.

One block rather than N: a Python LeafSystem costs about 14 us per callback, so N
blocks would cost N callbacks per derivative; here a derivative is one callback and
one C loop over the members.  The state is the plain diagram's, in its order (vehicle
by vehicle), so Drake's integrator takes the same steps; the arithmetic is the team
block's (:mod:`se3drake.blocks.formation.member`).  A failed guard raises the
SingularConfigurationError of the compiled loop naming the member's block
(``AttitudeExtractor 'vehicle_3/extraction'``) with that member's state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Dict, List

import numpy as np
from pydrake.systems.framework import DiagramBuilder, LeafSystem, SystemBase
from pydrake.systems.primitives import Demultiplexer, LogVectorOutput

from se3drake.blocks.reference.trajectory import ReferenceTrajectory
from se3drake.blocks.sample_and_hold import SampleAndHoldDelay
from se3drake.core.progress import PhaseProgress
from se3drake.loops.formation_loop import FormationLoop, as_vehicle, fresh_reference
from se3drake.loops.formation_members import add_member, describe, member_key
from se3drake.run.compiled import _load_or_trace, _reference
from se3drake.run.compiled_build import CompileError
from se3drake.run.member_schedule import (
    Layout,
    Member,
    MembersSystem,
    Schedules,
    function_addresses,
)

#: the traced member's block names start with this (each member's with ``vehicle_{i}/``).
PREFIX = "member/"
_IN = PREFIX + "in/"


class _StandIn(LeafSystem):
    """What a traced member receives from outside (a neighbour's signal, its offsets):
    a kept block (it has discrete state), so the trace makes it a program input."""

    def __init__(self, size):
        LeafSystem.__init__(self)
        self.DeclareStateOutputPort("y", self.DeclareDiscreteState(int(size)))


@dataclass
class MemberProgram:
    """One program: the trace of one member of a structure, and the members it runs."""
    key: str
    plan: dict
    fns: Any
    blocks: Any              # the traced member's MemberBlocks (float; for parameters)
    diagram: Any             # the traced member's Diagram (never simulated)
    timings: dict
    members: List[int] = field(default_factory=list)
    addresses: Any = None    # {function: machine address} (C), None (generated Python)

    def output_function(self, block, port):
        name = f"{PREFIX}{block}.{port}"
        for o in self.plan["outputs"]:
            if o["name"] == name:
                return o["function"]
        raise CompileError(f"compile_formation: the member trace has no output {name}")

    def input_kinds(self):
        """Per input port of the program: (kind, neighbour slot): ``translational``,
        ``acceleration``, ``jerk`` (slot k) or ``offsets``."""
        out = []
        for p in self.plan["inputs"]:
            src = self.plan["system_names"][p["source"][0]]
            if not src.startswith(_IN):
                raise CompileError(f"compile_formation: block {src!r} of the member loop "
                                   "has discrete or abstract state; the member-wise "
                                   "compilation takes stateless references only")
            what = src[len(_IN):]
            if what == "offsets":
                out.append(("offsets", None))
            else:
                slot, kind = what.split("/")
                out.append((kind.replace("_state", ""), int(slot.split("_")[1])))
        return out


def _reference_factory(reference):
    """(a function giving a fresh reference system or None, a key text or None)."""
    if reference is None:
        return None, ""
    if hasattr(reference, "jet") and hasattr(reference, "check"):
        return (lambda: ReferenceTrajectory(reference)), describe(reference)
    if isinstance(reference, SystemBase):
        used = []

        def once():
            if used:
                raise CompileError("compile_formation: members of different structures "
                                   "need one reference system each; give a reference law "
                                   "or a function that makes the system")
            used.append(1)
            return reference
        return once, None
    if callable(reference):
        return reference, None
    raise ValueError(f"compile_formation: reference must be a reference law, a system or a "
                     f"function making one, got {reference!r}")


def _member_make(vehicle, law, i, make_reference, held):
    """``make(builder)``: member i's loop with stand-ins on its coupling inputs."""
    def make(b):
        ref_port = heading = None
        if make_reference is not None:
            ref = make_reference()
            ref.set_name("reference")
            b.AddSystem(ref)
            ref_port = ref.GetOutputPort("reference")
            ex_law = as_vehicle(vehicle, i).laws()[1]
            if getattr(ex_law, "uses_yaw_reference", False):
                split = b.AddSystem(Demultiplexer([15, 3]))
                split.set_name("reference_split")
                b.Connect(ref_port, split.get_input_port(0))
                heading = split.get_output_port(1)
        blocks = add_member(b, i, vehicle, law, prefix=PREFIX, reference_port=ref_port,
                            heading_port=heading, held_links=held)
        ctrl = blocks.controller

        def stand_in(port, size):
            s = b.AddSystem(_StandIn(size))
            s.set_name(_IN + port)
            b.Connect(s.get_output_port(0), ctrl.GetInputPort(port))
        for k in range(len(ctrl.weights)):
            stand_in(f"neighbour_{k}/translational_state", 6)
            if not held:
                stand_in(f"neighbour_{k}/acceleration", 3)
                stand_in(f"neighbour_{k}/jerk", 3)
        stand_in("offsets", ctrl.num_offsets)
        return blocks
    return make


def _programs(vehicles, law, make_reference, ref_key, held, prefer_c, progress):
    reference_input = make_reference is not None
    programs: Dict[str, MemberProgram] = {}
    order = []
    for i, v in enumerate(vehicles):
        k = member_key(v, law, i, reference_input=reference_input, held_links=held)
        p = programs.get(k)
        if p is None:
            p = programs[k] = MemberProgram(k, None, None, None, None, {})
            p.first = i
            order.append(p)
        p.members.append(i)
    expose = [(PREFIX + "state_split", "y0"), (PREFIX + "formation", "acceleration"),
              (PREFIX + "tracker", "control")] + (
                  [] if held else [(PREFIX + "formation", "jerk")])
    shown = PhaseProgress("compiling the formation", len(order), unit="program",
                          progress=progress)
    for n, p in enumerate(order):
        shown.step(n + 1, f"{len(p.members)} members")
        key = None
        if ref_key is not None and " at 0x" not in p.key + ref_key:
            key = f"formation member\n{p.key}\nreference: {ref_key}"
        make = _member_make(vehicles[p.first], law, p.first, make_reference, held)
        # A member's numbers stay constants of its program (no run-time parameters:
        # members with other numbers have another key, so another program).
        p.blocks, p.diagram, _ = _reference(make)
        # (the member's outputs are always these: no trace of every output)
        p.plan, p.fns, p.timings = _load_or_trace(p.diagram, [], key, expose, prefer_c,
                                                  progress, every_output=False)
        p.addresses = function_addresses(p.fns)
        for k, owner in enumerate(p.plan["state_owner"]):
            name = p.plan["system_names"][owner] if owner >= 0 else ""
            if not name.startswith(PREFIX):
                raise CompileError(f"compile_formation: block {name!r} has continuous "
                                   "state outside the member; not supported")
    shown.done(f"{len(order)} program{'s' if len(order) != 1 else ''}")
    return order


@dataclass
class CompiledFormation:
    """A formation run by :class:`~se3drake.run.member_schedule.MembersSystem`.

    Attributes:
        diagram: the Diagram to simulate (``compiled_formation``, ``link_hold``,
            ``state_logger``, ``control_logger``).
        system: the MembersSystem.
        programs: the :class:`MemberProgram` (one per distinct member structure).
        reference: a :class:`~se3drake.loops.formation_loop.FormationLoop` of the
            traced members' blocks (``plants[i]``, ``extractions[i]``: member i's
            program's, for parameters and states; ``diagram`` None).
        loggers, control_loggers: per vehicle views of the two sinks (``FindLog``).
        hold: the link hold (None without ``link_delay``); ``sources`` its vehicles.
        kind: ``"c"`` or ``"python"``; timings: ``trace_s``, ``compile_s``,
            ``cached``, ``programs``, ``build_s``.
    """
    diagram: Any
    system: Any
    programs: List[MemberProgram]
    reference: Any
    plant_index: List[np.ndarray]
    default_state: np.ndarray
    loggers: list
    control_loggers: list
    hold: Any
    sources: List[int]
    kind: str
    timings: Dict[str, Any]

    @property
    def num_vehicles(self):
        return len(self.plant_index)

    def set_initial_states(self, context, states):
        """Every vehicle's state (the forms of FormationLoop.native_state) and the hold
        (each source's initial (x, v) in every register).  Returns the native states."""
        if len(states) != self.num_vehicles:
            raise ValueError(f"CompiledFormation.set_initial_states: {self.num_vehicles} "
                             f"vehicles, got {len(states)} states")
        x = self.default_state.copy()
        out = []
        for i, st in enumerate(states):
            s = self.reference.native_state(i, st)
            x[self.plant_index[i]] = s
            out.append(s)
        self.system.GetMyMutableContextFromRoot(context).SetContinuousState(x)
        if self.hold is not None:
            y0 = np.concatenate([out[j][0:6] for j in self.sources])
            hc = self.hold.GetMyMutableContextFromRoot(context)
            hc.SetDiscreteState(0, np.tile(y0, self.hold.q + 1))
            hc.SetDiscreteState(1, y0)
        return out

    def state(self, context):
        return self.system.GetMyContextFromRoot(context).get_continuous_state_vector() \
            .CopyToVector()

    def plant_state(self, i, context):
        return self.state(context)[self.plant_index[i]]

    def plant_states(self, context):
        x = self.state(context)
        return [x[idx] for idx in self.plant_index]

    def positions(self, context):
        """(N, 3) positions."""
        return self.state(context)[self._positions]

    def __post_init__(self):
        self._positions = np.array([idx[0:3] for idx in self.plant_index], dtype=np.int64)

    def logs(self, context):
        """(t (K,), per vehicle (K, native) states, per vehicle (K, 4) controls or None)
        from the two sinks, read once."""
        slog = self.loggers[0].sink.FindLog(context)
        K = slog.num_samples()
        S = slog.data()
        U = None
        if self.control_loggers:
            clog = self.control_loggers[0].sink.FindLog(context)
            K = min(K, clog.num_samples())
            U = clog.data()
        t = slog.sample_times()[:K].copy()
        states = [S[idx, :K].T.copy() for idx in self.plant_index]
        controls = None if U is None else [U[4 * i:4 * i + 4, :K].T.copy()
                                           for i in range(self.num_vehicles)]
        return t, states, controls

    def logged_positions(self, context):
        """(t (K,), x (K, N, 3)) from the state logger."""
        if not self.loggers:
            raise ValueError("CompiledFormation.logged_positions: built without log")
        log = self.loggers[0].sink.FindLog(context)
        t = log.sample_times().copy()
        return t, np.transpose(log.data()[self._positions], (2, 0, 1)).copy()


class LogView:
    """Vehicle i's rows of a shared VectorLogSink (``FindLog(context)``: an object with
    ``sample_times()``, ``data()``, ``num_samples()``)."""

    def __init__(self, sink, rows):
        self.sink, self.rows = sink, np.asarray(rows, dtype=np.int64)

    def FindLog(self, context):
        log = self.sink.FindLog(context)
        rows = self.rows

        class _Rows:
            def num_samples(self):
                return log.num_samples()

            def sample_times(self):
                return log.sample_times()

            def data(self):
                return log.data()[rows]
        return _Rows()


def compile_formation(vehicles, graph, law, *, reference=None, link_delay=None, log=True,
                      log_period=0.0, prefer_c=True, progress=None) -> CompiledFormation:
    """The formation of :func:`~se3drake.loops.formation_loop.build_formation_loop` (same
    arguments: vehicle specifications, the law's graph, the law, a reference law or
    system, a SampleAndHold on the links), compiled one program per distinct member
    (module doc).  ``reference`` may also be a function that makes a fresh system (one
    per program).  Raises CompileError when a member cannot be compiled."""
    t0 = time.perf_counter()
    law.check()
    if graph is not law.graph and (graph.n != law.graph.n or
                                   not np.array_equal(graph.matrix(), law.graph.matrix())):
        raise ValueError("compile_formation: the graph is not the law's")
    graph = law.graph
    specs = [as_vehicle(v, k) for k, v in enumerate(vehicles)]
    n = graph.n
    if len(specs) != n:
        raise ValueError(f"compile_formation: the graph has {n} vehicles, got {len(specs)} "
                         "vehicle specifications")
    if reference is not None and hasattr(reference, "jet"):
        _, ref_law = fresh_reference(reference)
        law.check_reference(np.asarray(ref_law.check().peak_acceleration().abs, dtype=float))
    if link_delay is not None:
        link_delay.check()
    held = link_delay is not None
    make_reference, ref_key = _reference_factory(reference)
    programs = _programs(specs, law, make_reference, ref_key, held, prefer_c, progress)
    of = [None] * n
    for p in programs:
        for i in p.members:
            of[i] = p
    return _assemble(specs, law, graph, programs, of, link_delay, log, log_period,
                     reference is not None, t0)


def _assemble(specs, law, graph, programs, of, link_delay, log, log_period, reference_input,
              t0):
    n = graph.n
    held = link_delay is not None
    nbrs = [[j for j, _ in graph.neighbours(i)] for i in range(n)]
    x_off, total = [], 0
    for i in range(n):
        x_off.append(total)
        total += of[i].plan["num_states"]
    layout = Layout(1 + total)
    sources = sorted({j for js in nbrs for j in js}) if held else []
    src_pos = {j: k for k, j in enumerate(sources)}
    h0 = layout.take(6 * len(sources)) if held else None
    offsets = [law.member_offsets(i, reference_input) for i in range(n)]
    p_off, pos = [], 0
    for o in offsets:
        p_off.append(pos)
        pos += len(o)
    p0 = layout.take(pos)
    params = (p0, np.concatenate(offsets) if offsets else np.zeros(0))
    fn = {id(p): {"translational": p.output_function("state_split", "y0"),
                  "acceleration": p.output_function("formation", "acceleration"),
                  "control": p.output_function("tracker", "control"),
                  "jerk": None if held else p.output_function("formation", "jerk")}
          for p in programs}
    kinds = {id(p): p.input_kinds() for p in programs}
    box = {}

    def resolver(i):
        p = of[i]

        def resolve(pi):
            kind, k = kinds[id(p)][pi]
            size = p.plan["inputs"][pi]["size"]
            if kind == "offsets":
                return list(range(p0 + p_off[i], p0 + p_off[i] + size)), None
            j = nbrs[i][k]
            if held and kind == "translational":
                lo = h0 + 6 * src_pos[j]
                return list(range(lo, lo + 6)), None
            name = fn[id(of[j])][kind]
            lo = box["s"].output_base(j, name)
            return list(range(lo, lo + size)), (j, name)
        return resolve

    members = [Member(i, of[i], x_off[i], resolver(i),
                      lambda s, i=i: s.replace(PREFIX, f"vehicle_{i}/", 1))
               for i in range(n)]
    sched = box["s"] = Schedules(members, layout, total)
    deriv = sched.build([(i, "derivatives") for i in range(n)])
    outputs = {}
    if log:
        ctl = sched.build([(i, fn[id(of[i])]["control"]) for i in range(n)])
        idx = np.concatenate([np.arange(sched.output_base(i, fn[id(of[i])]["control"]),
                                        sched.output_base(i, fn[id(of[i])]["control"]) + 4)
                              for i in range(n)])
        outputs["control"] = (idx, ctl, True)
    if held:
        src = sched.build([(j, fn[id(of[j])]["translational"]) for j in sources])
        idx = np.concatenate([np.arange(sched.output_base(j, fn[id(of[j])]["translational"]),
                                        sched.output_base(j, fn[id(of[j])]["translational"])
                                        + 6) for j in sources])
        outputs["sources"] = (idx, src, False)
    projected = [m for m in members if m.program.plan["projections"]]
    projections = None
    if projected:
        addr = (np.array([m.program.addresses["project"] for m in projected], dtype=np.uint64)
                if all(m.program.addresses for m in projected) else None)
        projections = (addr, np.array([m.x_offset for m in projected], dtype=np.int64),
                       projected)
    system = MembersSystem(sched, deriv, outputs, held=(h0, 6 * len(sources)) if held
                           else None, params=params, projections=projections)
    system.set_name("compiled_formation")
    b = DiagramBuilder()
    b.AddSystem(system)
    hold = None
    if held:
        hold = b.AddSystem(SampleAndHoldDelay(6 * len(sources), link_delay.period,
                                              link_delay.delay))
        hold.set_name("link_hold")
        b.Connect(system.GetOutputPort("sources"), hold.get_input_port(0))
        b.Connect(hold.get_output_port(0), system.GetInputPort("held"))
    plant_index, default = [], []
    for i in range(n):
        p = of[i]
        k = p.plan["system_names"].index(PREFIX + "plant")
        plant_index.append(x_off[i] + np.array(p.plan["state_index"][str(k)], dtype=np.int64))
    for p in programs:
        p.default_state = p.diagram.CreateDefaultContext().get_continuous_state_vector() \
            .CopyToVector()
    default = np.concatenate([of[i].default_state for i in range(n)]) if n else np.zeros(0)
    loggers, control_loggers = [], []
    if log:
        slog = LogVectorOutput(system.GetOutputPort("state"), b, float(log_period or 0.0))
        slog.set_name("state_logger")
        clog = LogVectorOutput(system.GetOutputPort("control"), b, float(log_period or 0.0))
        clog.set_name("control_logger")
        loggers = [LogView(slog, idx) for idx in plant_index]
        control_loggers = [LogView(clog, range(4 * i, 4 * i + 4)) for i in range(n)]
    diagram = b.Build()
    diagram.set_name("compiled_formation_loop")
    ref = FormationLoop(None, [of[i].blocks.plant for i in range(n)],
                        [of[i].blocks.extraction for i in range(n)],
                        [of[i].blocks.tracker for i in range(n)], None, graph=graph, law=law)
    timings = {"trace_s": sum(p.timings["trace_s"] for p in programs),
               "compile_s": sum(p.timings["compile_s"] for p in programs),
               "cached": all(p.timings["cached"] for p in programs),
               "programs": len(programs), "build_s": time.perf_counter() - t0}
    return CompiledFormation(diagram, system, programs, ref, plant_index, default, loggers,
                             control_loggers, hold, sources, system.kind, timings)
