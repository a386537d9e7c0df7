"""The fast path: a closed loop compiled once from the blocks' own law code.

A Python callback per block per evaluation is what makes a diagram of small Python
LeafSystems slow (about 14 us of dispatch per call, plus numpy's per-call overhead
on 3-vectors).  :func:`compile_loop` keeps every law written once and generic: it

1. builds the loop's float Diagram and converts each *continuous or stateless*
   leaf with ``ToSymbolic()`` (the same classes, the same ``_construct``);
2. evaluates each leaf once, alone, with fresh symbolic variables on its state,
   its time and its input ports (never the whole diagram as one tree: whole-loop
   expressions are tens of millions of characters), and asks it for its run-time
   *guards* (``compiled_guards(context)``: the conditions its float code checks,
   such as |T_d| > 0 in the attitude extraction, see :class:`~se3drake.core._system.Guard`)
   and its manifold projections (``manifold_projections()``);
3. hash-conses all of it into one straight-line :class:`~se3drake.run.codegen.Program`
   (a block's input variables stand for the upstream block's output nodes), and
   emits one function for the loop's time derivatives and one per output port of
   the compiled blocks (without a cache key: per port the rest of the diagram reads,
   loggers, sampled sensors, sample-and-hold, and per port asked for);
4. compiles the C with the system's compiler and loads it through cffi, or, with no
   compiler, ``exec``-s the same program as Python (a one-line notice says so);
5. puts one :class:`CompiledLoopSystem` in place of the compiled leaves in a fresh
   build of the same loop: blocks with discrete or abstract state (noise sources,
   zero-order holds, the sample-and-hold delay) and the loggers stay Drake systems,
   wired to the compiled block through named ports (``plant.state``,
   ``tracker.control``, ...).

The compiled block's continuous state is the original Diagram's, in the same order,
so Drake's integrator takes the same steps; its per-step projections are the
plant's and the filter's (Newton's polar iteration in C, equal to the SVD to
round-off).  A failed guard raises the same :class:`SingularConfigurationError`
(the block, the condition, the time and the state); a non-finite derivative too.

Run-time parameters: the numbers a study varies (mass, inertia, gains, wind, drag
coefficients, a sensor bias) are not constants of the generated code but *parameters*,
read from ``z`` after the inputs (:mod:`se3drake.run.compiled_params`; the blocks
declare them, :mod:`se3drake.core.parameters`).  The compiled block takes their values
from the reference blocks when the loop is built; :meth:`CompiledLoop.set_parameters`
changes them.  So the code depends on the loop's *structure* only, and one trace and
one library serve every value of those numbers.

Cache: the generated code is keyed by its SHA-256 and the shared library is kept in
``$SE3DRAKE_CACHE_DIR`` (default ``~/.cache/se3drake``); a trace is also kept (on disk,
and in memory for the process), keyed by the caller's description of the loop's
structure (for a scenario: its YAML without the initial condition, the run settings
and the values of the run-time parameters, :func:`se3drake.run.simulate.scenario_key`),
the parameter layout of the blocks built (names, shapes, and which entries are
constants: 0, 1 or not finite) and a digest of the package's source, so a second run
of the same scenario, or of one that differs only in those values, neither traces nor
compiles.  The loggers are no part of the key nor of the trace: it is the loop's
without them, with a function for every output, so every logging and exposure variant
of a loop (``log=True``, ``"state"``, ``False``, any ``expose`` list) shares one trace,
and each variant's compiled block declares the ports it is read through and calls
their functions only (:func:`~se3drake.run.compiled_trace.variant_plan`; the derivative
function is the same in all of them, the other outputs are functions of their own).
The library holds the functions the structure's variants have asked for so far
(:func:`_library_functions`): a loop built in one variant compiles no more than it
calls, and the variants that ask for nothing new share its library.  A loop built from a cached trace is checked against its plain Diagram (the
derivatives and the compiled outputs at a perturbed state, at two times): if a number
the key left out was not a parameter after all, the loop is traced again (the key
is the caller's promise; the check keeps a broken promise from giving wrong numbers).
Files are written to a temporary name and renamed into place (concurrent workers are
safe), and a trace or a library another process is building is waited for, not built
again (a lock file beside it: :func:`~se3drake.run.compiled_build.file_lock`).

The compiled block is float-only by nature (it is machine code); ``Linearize`` and
every analysis keep using the scalar-generic Diagram.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Callable, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from se3drake.core._system import SingularConfigurationError, describe_state
from se3drake.run.codegen import select_c
from se3drake.run.compiled_build import (
    FORMAT_VERSION,
    CompileError,
    _atomic_write,
    _Functions,
    cache_dir,
    file_lock,
    note_miss,
    source_digest,
)
from se3drake.run.compiled_params import (
    ParameterError,
    agrees_with_reference,
    named_parameters,
    parameter_layout,
    parameter_vector,
    parameter_vector_of,
    set_named,
)
from se3drake.run.compiled_trace import (
    block_label,
    is_logger,
    kept_block,
    structural_systems,
    trace,
    variant_plan,
)


# -- the compiled block ---------------------------------------------------------------

class CompiledLoopSystem(LeafSystem):
    """The compiled part of a closed loop as one LeafSystem (float only).

    Its continuous state is the original Diagram's continuous state, in the same
    order; ``plant.state``-style output ports give the compiled blocks' outputs that
    the rest of the diagram reads, and its input ports take the outputs of the blocks
    that stayed Drake systems.  Built by :func:`compile_loop`, not by hand.

    .. pydrake_system::

        name: CompiledLoopSystem
        input_ports:
        - <block>.<port> (one per signal from a block that is not compiled)
        output_ports:
        - <block>.<port> (one per compiled signal the rest of the diagram reads)

    ``parameters``: the values of the run-time parameters
    (:func:`~se3drake.run.compiled_params.parameter_vector`), held by the system, not by
    a context (every context of the diagram computes with them).
    """

    def __init__(self, plan, functions: _Functions, parameters=None):
        LeafSystem.__init__(self)
        self.plan = plan
        self.functions = functions
        self._p0 = plan["num_inputs"]
        self.set_parameter_vector(np.zeros(plan.get("num_parameters", 0))
                                  if parameters is None else parameters)
        n = plan["num_states"]
        self._n = n
        xc = self.DeclareContinuousState(n)
        self._inputs = [self.DeclareVectorInputPort(p["name"], p["size"])
                        for p in plan["inputs"]]
        fn = {f["name"]: f for f in plan["functions"]}
        self._fn = fn
        d = fn["derivatives"]
        self._d_call = functions.call["derivatives"]
        self._d_y = functions.y["derivatives"][:n]
        self._d_inputs = self._port_slots(d["inputs"])
        # the input ports (and their slots in z) each output function reads, found once
        self._slots = {name: self._port_slots(f["inputs"]) for name, f in fn.items()}
        self._z = functions.z
        for out in plan["outputs"]:
            if out.get("whole_state"):
                # the whole state (a plant alone in the loop): Drake's own port, no callback
                self.DeclareStateOutputPort(out["name"], xc)
                continue
            f = fn[out["function"]]
            prereq = {self.time_ticket(), self.xc_ticket()} | {
                self.input_port_ticket(self._inputs[i].get_index()) for i in f["inputs"]}
            self.DeclareVectorOutputPort(out["name"], out["size"],
                                         partial(self._calc_output, f["name"]),
                                         prerequisites_of_calc=prereq)
        if plan["projections"]:
            self.DeclarePerStepUnrestrictedUpdateEvent(self._project)

    def set_parameter_vector(self, values):
        """Set the run-time parameters (``z`` after the inputs) the functions read."""
        values = np.asarray(values, dtype=float).reshape(-1)
        if values.size != self.plan.get("num_parameters", 0):
            raise ParameterError(f"compiled loop: {self.plan.get('num_parameters', 0)} "
                                 f"parameter values expected, got {values.size}")
        self.functions.z[self._p0:] = values

    def parameter_vector(self) -> np.ndarray:
        """The run-time parameters' values now (a copy)."""
        return self.functions.z[self._p0:].copy()

    def _port_slots(self, indices):
        return [(self._inputs[i], self.plan["inputs"][i]["slot"],
                 self.plan["inputs"][i]["slot"] + self.plan["inputs"][i]["size"])
                for i in indices]

    def DoCalcTimeDerivatives(self, context, derivatives):
        z = self._z
        z[0] = context.get_time()
        z[1:1 + self._n] = context.get_continuous_state_vector().CopyToVector()
        for port, lo, hi in self._d_inputs:
            z[lo:hi] = port.Eval(context)
        rc = self._d_call()
        if rc:
            self._fail("derivatives", rc, context)
        derivatives.SetFromVector(self._d_y)

    def _calc_output(self, name, context, output):
        z = self._z
        z[0] = context.get_time()
        z[1:1 + self._n] = context.get_continuous_state_vector().CopyToVector()
        for port, lo, hi in self._slots[name]:
            z[lo:hi] = port.Eval(context)
        rc = self.functions.call[name]()
        if rc:
            self._fail(name, rc, context)
        output.SetFromVector(self.functions.y[name][:self.functions.size[name]])

    def _fail(self, name, rc, context):
        """Raise the SingularConfigurationError of a failed generated function (see
        :func:`failure_error`), at the context's time and state."""
        inputs = self._block_inputs_at(context)
        raise failure_error(self.plan, self.functions, name, rc, context.get_time(),
                            context.get_continuous_state_vector().CopyToVector(), inputs)

    def _block_inputs_at(self, context):
        def text(block):
            rep = self.plan.get("guard_reports", {}).get(str(block))
            if rep is None:
                return ""
            for port, lo, hi in self._slots[rep["function"]]:
                self._z[lo:hi] = port.Eval(context)
            return block_inputs_text(self.plan, self.functions, block)
        return text

    def _project(self, context, state):
        xc = state.get_mutable_continuous_state().get_mutable_vector()
        xc.SetFromVector(self.functions.project(xc.CopyToVector()))


def failure_error(plan, functions, name, rc, t, x, block_inputs=None):
    """The SingularConfigurationError of a failed generated function ``name`` (its
    return code ``rc``, the guard value in ``functions.g``) at time ``t`` and continuous
    state ``x``: the block by class and Drake system name (``VehiclePlant 'plant'``, as
    the diagram backend's messages name it by class), the failed condition or the entry
    that is not finite (a state by name, an output by port and index), the time and
    state.  ``block_inputs(block)`` gives the guarded block's inputs as text (the
    function's ``z`` already holds the time, state and any kept inputs); the Drake
    block and the batched integrator (:mod:`se3drake.run.batch`) both raise this."""
    value = float(functions.g[0])
    f = next(f for f in plan["functions"] if f["name"] == name)
    if rc > 0:
        guard = plan["guards"][f["guards"][rc - 1]]
        why = guard["message"].format(value=value)
        inputs = block_inputs(guard["block"]) if block_inputs is not None else ""
        return SingularConfigurationError(
            f"{block_label(plan, guard['block'])} at t = {t:.6g} s: {why}; "
            f"{inputs}state = {describe_state(x)} (compiled loop)")
    n = plan["num_states"]
    owner = plan.get("state_owner")
    out = next((o for o in plan["outputs"] if o.get("function") == name), None)
    finite = np.isfinite(value)
    if name == "derivatives":
        i = int(value) if finite and 0 <= value < n else None
        k = owner[i] if owner and i is not None else -1
        who = block_label(plan, k) if k >= 0 else "compiled loop"
        what = ("the derivatives" if i is None else
                f"the derivative of {'its state ' if k >= 0 else ''}"
                f"{plan['state_names'][i]}")
    elif out is not None:
        ks, ps = out["block"]
        who = block_label(plan, ks)
        port = out["name"].split(".", 1)[-1]
        what = (f"its output {port!r}[{int(value)}]" if finite and
                0 <= value < out["size"] else f"its output {port!r}")
    else:
        who, what = "compiled loop", f"the function {name}"
    how = "is not finite" + ("" if finite else
                             " (a math domain error in the generated Python)")
    return SingularConfigurationError(
        f"{who} at t = {t:.6g} s: {what} {how}; state = {describe_state(x)} "
        "(compiled loop)")


def block_inputs_text(plan, functions, block) -> str:
    """'port = [...]; ' for the inputs of compiled block ``block`` (for a failed guard's
    message), evaluated by its unguarded inputs function on the ``z`` already set."""
    rep = plan.get("guard_reports", {}).get(str(block))
    if rep is None:
        return ""
    name = rep["function"]
    functions.call[name]()
    y = functions.y[name]
    text, i = "", 0
    for port, size in rep["ports"]:
        text += f"{port} = {describe_state(y[i:i + size])}; "
        i += size
    return text


# -- putting it together --------------------------------------------------------------

@dataclass
class CompiledLoop:
    """A loop whose continuous part runs as one compiled block.

    Attributes:
        diagram: the Diagram to simulate (the compiled block plus the kept blocks).
        system: the :class:`CompiledLoopSystem` (named ``compiled_loop``).
        handle: what the loop builder returned for the *new* diagram (its kept
            blocks, loggers and random sources are live; its compiled blocks are not
            in the diagram: use :attr:`reference` for their parameters).
        reference: the loop built as a plain Diagram (same blocks, float): used for
            the initial state and for parameters, never simulated here.
        plan: the trace's layout (ports, guards, projections, operation count).
        kind: ``"c"`` (compiled C through cffi) or ``"python"`` (generated Python).
        timings: ``trace_s``, ``compile_s`` (0 when loaded from the cache), ``cached``.
    """
    diagram: Any
    system: CompiledLoopSystem
    handle: Any
    reference: Any
    reference_diagram: Any
    plan: dict
    kind: str
    timings: Dict[str, Any] = field(default_factory=dict)
    #: names, in :attr:`diagram`, of the blocks that stayed Drake systems (by index).
    kept_names: Dict[int, str] = field(default_factory=dict)

    @property
    def loggers(self):
        return self.handle.loggers

    def state_of(self, block_name: str, root_context) -> np.ndarray:
        """The continuous state of a compiled block (by name) in a context of
        :attr:`diagram`."""
        k = self.plan["system_names"].index(block_name)
        idx = self.plan["state_index"][str(k)]
        x = self.system.GetMyContextFromRoot(root_context).get_continuous_state_vector()
        return x.CopyToVector()[idx]

    def parameters(self) -> Dict[str, np.ndarray]:
        """The run-time parameters the compiled code computes with now, by
        ``block.name`` (``plant.mass``, ``tracker.stabilizer.KR``, ...; floats of each
        parameter's shape, its constant entries included)."""
        return named_parameters(self.plan, self.system.parameter_vector())

    def set_parameters(self, source):
        """Compute with other values of the run-time parameters, with no new trace or
        compilation.

        ``source``: a Diagram (or a DiagramBuilder's systems) of the same structure,
        float, built for the new values (a study's next sample: every value, derived
        ones such as J^-1 included, as the blocks compute them), or a mapping
        ``{"plant.mass": 2.2, ...}`` of raw values (derived parameters are not
        recomputed: give ``plant.inertia_inv`` with ``plant.inertia``).  Only the
        compiled code changes: :attr:`reference` and the handle's compiled blocks keep
        the values they were built with.

        Raises:
            ParameterError: an unknown name, another shape, or another structure (an
                entry the code holds as a constant, 0, 1 or not finite, would change).
        """
        if isinstance(source, Mapping):
            p = set_named(self.plan, self.system.parameter_vector(), source)
        else:
            systems = list(source.GetSystems() if hasattr(source, "GetSystems") else source)
            if [type(s).__name__ for s in systems] != self.plan["system_types"]:
                raise ParameterError("compiled loop: set_parameters takes a loop of the same "
                                     "blocks, in the same order")
            p = parameter_vector(self.plan, systems)
        self.system.set_parameter_vector(p)

    def set_parameter_values(self, values: Mapping[str, Any]):
        """Compute with ``values``: every run-time parameter of the loop,
        ``{"block.name": value}`` as the blocks of a loop of this structure built for
        them would hold them (:func:`se3drake.run.simulate.parameter_values`, which
        builds no block); what :meth:`set_parameters` with that built loop does.

        Raises:
            ParameterError: a parameter missing, of another shape, or another structure.
        """
        self.system.set_parameter_vector(parameter_vector_of(self.plan, values))

    def output_port(self, block_name: str, port_name: str):
        """The compiled block's output port carrying ``block_name``'s ``port_name``."""
        return self.system.GetOutputPort(f"{block_name}.{port_name}")

    def set_state_from(self, reference_context, root_context):
        """Copy the continuous state of a context of :attr:`reference_diagram` (set up
        with the plain loop's own helpers) and the kept blocks' discrete states into a
        context of :attr:`diagram`."""
        x = reference_context.get_continuous_state_vector().CopyToVector()
        self.system.GetMyContextFromRoot(root_context).SetContinuousState(x)
        ref_systems = list(self.reference_diagram.GetSystems())
        new = {s.get_name(): s for s in self.diagram.GetSystems()}
        for k, keep in enumerate(self.plan["kept"]):
            if not keep:
                continue
            src = ref_systems[k]
            dst = new.get(self.kept_names[k])
            if dst is None or not src.num_discrete_state_groups():
                continue
            a = src.GetMyContextFromRoot(reference_context)
            b = dst.GetMyMutableContextFromRoot(root_context)
            for g in range(src.num_discrete_state_groups()):
                b.SetDiscreteState(g, a.get_discrete_state(g).CopyToVector())


#: traces of this process by key (plan, C source, Python source): a study's next
#: sample of the same structure reads no file.
_TRACES: Dict[Tuple[str, str], Tuple[dict, str, str]] = {}


_MAX_TRACES = 16


_TRACES_LOCK = threading.Lock()


def _reference(make):
    """(handle, diagram, parameter layout of its structural blocks) of the plain loop
    ``make`` builds."""
    b = DiagramBuilder()
    ref = make(b)
    diagram = b.Build()
    systems = structural_systems(diagram)
    return ref, diagram, parameter_layout(systems, [kept_block(s) for s in systems])


def _logged_and_exposed(diagram, expose) -> list:
    """What a trace of ``diagram`` alone gives beyond the kept blocks' inputs: the
    signals its loggers read (``block.port``) and ``expose`` (part of such a trace's key)."""
    logged = sorted({f"{src.get_name()}.{src.get_output_port(int(p)).get_name()}"
                     for (sink, _), (src, p) in diagram.connection_map().items()
                     if is_logger(sink)})
    return [logged, list(map(list, expose))]


def _read_trace(entry):
    """(plan, C, Python) of a trace file of the cache, or None (missing, or of an older
    format: removed)."""
    if not entry.exists():
        return None
    try:
        d = json.loads(entry.read_text())
        if d["plan"].get("format") != FORMAT_VERSION:
            raise ValueError("old format")
        return d["plan"], d["c"], d["python"]
    except (ValueError, KeyError, OSError):
        entry.unlink(missing_ok=True)
        return None


def _load_or_trace(ref_diagram, layout, key, expose, prefer_c, progress=None, retrace=False,
                   every_output=True):
    """(plan, functions, timings) of the reference diagram: its trace from the caches
    (in memory, then on disk) when ``key`` is given and ``retrace`` is not, else traced
    (and stored).

    With a key and ``every_output`` (compile_loop's), the trace is the structure's: every
    output of the compiled blocks, keyed by ``key`` and the layout only, so every
    logging and exposure variant of a loop shares one trace
    (:func:`~se3drake.run.compiled_trace.trace`); the plan returned is the diagram's view
    of it (:func:`~se3drake.run.compiled_trace.variant_plan`) and its library holds
    the functions :func:`_library_functions` gives.  Otherwise the trace has the outputs this diagram's
    loggers read and ``expose`` (in the key).  A trace or a library being built by
    another process is waited for, not built twice (:func:`file_lock`)."""
    timings = {"cached": False, "trace_s": 0.0, "compile_s": 0.0}
    every = key is not None and every_output
    entry = kh = data = None
    traced = False
    if key is not None:
        outputs = "every output" if every else _logged_and_exposed(ref_diagram, expose)
        kh = hashlib.sha256(json.dumps([key, outputs, source_digest(),
                                        layout]).encode()).hexdigest()[:24]
        entry = cache_dir() / f"trace_{kh}.json"
        memo = (str(cache_dir()), kh)
        data = None if retrace else (_TRACES.get(memo) or _read_trace(entry))
    if data is None:
        with file_lock(entry) if entry is not None else nullcontext():
            # (another process may have traced it while this one waited)
            data = None if retrace or entry is None else _read_trace(entry)
            if data is None:
                data = trace(ref_diagram, expose, progress=progress, layout=layout,
                             every_output=every)
                timings["trace_s"], traced = data[0]["trace_s"], True
                if entry is not None:
                    _atomic_write(entry, json.dumps({"plan": data[0], "c": data[1],
                                                     "python": data[2]}).encode())
    timings["cached"] = entry is not None and not traced
    if kh is not None:
        with _TRACES_LOCK:                 # (Dask runs tasks in threads)
            if len(_TRACES) >= _MAX_TRACES and memo not in _TRACES:
                _TRACES.pop(next(iter(_TRACES)))
            _TRACES[memo] = data
    plan, c_source, py_source = data
    view = variant_plan(plan, ref_diagram, expose)
    names = set(_library_functions(plan, view, kh) if every else
                [f["name"] for f in plan["functions"]])
    library = dict(plan, functions=[f for f in plan["functions"] if f["name"] in names])
    t0 = time.perf_counter()
    fns = _Functions(library, select_c(c_source, [f["name"] for f in library["functions"]]),
                     py_source, prefer_c=prefer_c, progress=progress)
    timings["compile_s"] = time.perf_counter() - t0
    outs = [o["name"] for o in view["outputs"]]
    note_miss("loop", f"{cache_dir()} {kh} "
              f"{hashlib.sha256(json.dumps(outs).encode()).hexdigest()[:10]} "
              f"{'cached' if timings['cached'] else 'traced'} {','.join(outs) or '-'} "
              f"{len(fns.names)}")
    return view, fns, timings


def _library_functions(plan, view, kh) -> list:
    """The functions of the library the variant ``view`` of the structure ``plan`` (trace
    key ``kh``) runs on: every function a variant of this structure has asked for so far
    (``functions_<kh>.json`` in the cache folder), these included.  So a loop built
    in one variant compiles the functions it calls and no more, and a variant that asks
    for nothing new (``log=False`` after ``log=True``) finds its library built; one that
    does builds the union, which serves every variant seen.  (Two processes adding
    different functions at once: one of the unions is kept, the other is built again
    when asked for; no result depends on it.)"""
    needed = {f["name"] for f in view["functions"]}
    index = cache_dir() / f"functions_{kh}.json"
    try:
        known = set(json.loads(index.read_text()))
    except (OSError, ValueError):
        known = set()
    if not needed <= known:
        known |= needed
        _atomic_write(index, json.dumps(sorted(known)).encode())
    return [f["name"] for f in plan["functions"] if f["name"] in known]


def compile_loop(make: Callable[[DiagramBuilder], Any], *, key: Optional[str] = None,
                 expose: Sequence[Tuple[str, str]] = (), prefer_c: bool = True,
                 progress: Optional[bool] = None) -> CompiledLoop:
    """Compile the loop that ``make(builder)`` adds to a DiagramBuilder.

    ``make`` is called twice (the plain loop to trace and initialise from, and a
    second build whose compiled blocks are replaced by the compiled block); it must
    add the same blocks in the same order each time and return a handle (for the
    position loop: a :class:`~se3drake.loops.position_loop.PositionLoop`).

    Args:
        key: a text that determines the loop's structure: everything of the generated
            code but the values of the blocks' run-time parameters (for a scenario,
            :func:`se3drake.run.simulate.scenario_key`); with a key, the trace is cached
            (on disk and for the process) as well as the library, and shared by every
            loop of that key and parameter layout (module doc; a loop built from a
            cached trace is checked against its Diagram and traced again if it
            differs: ``timings["retraced"]``).
        expose: extra (block, output port) signals of compiled blocks to give as
            outputs of the compiled block.
        prefer_c: False forces the generated Python.
        progress: show the tracing and the C compilation (True), once they last ~2 s
            (None: a long first compilation says so) or never (False).
    Raises:
        CompileError: a block cannot be compiled (the message names it).
    """
    ref, ref_diagram, layout = _reference(make)
    plan, fns, timings = _load_or_trace(ref_diagram, layout, key, expose, prefer_c, progress)
    loop = _assemble(make, plan, fns, ref, ref_diagram, timings)
    if timings["cached"] and not agrees_with_reference(loop):
        # The key left out a number that is not a run-time parameter: trace this loop.
        plan, fns, timings = _load_or_trace(ref_diagram, layout, key, expose, prefer_c,
                                            progress, retrace=True)
        loop = _assemble(make, plan, fns, ref, ref_diagram, timings)
        loop.timings["retraced"] = True
    return loop


def _assemble(make, plan, fns, ref, ref_diagram, timings) -> CompiledLoop:
    """The second build of the loop, its compiled blocks replaced by the compiled block
    (with the reference blocks' parameter values)."""
    b = DiagramBuilder()
    handle = make(b)
    new_systems = list(b.GetSystems())
    if [type(s).__name__ for s in new_systems] != plan["system_types"]:
        raise CompileError("compile_loop: make(builder) built different blocks twice")
    kept_names = {k: new_systems[k].get_name() for k, keep in enumerate(plan["kept"]) if keep}
    removed = {id(new_systems[k]) for k, keep in enumerate(plan["kept"]) if not keep}
    if hasattr(handle, "__dict__"):
        # The handle's compiled blocks leave the builder: point at the reference's
        # (same parameters, never in a diagram that is simulated here).
        for attr, value in list(vars(handle).items()):
            if id(value) in removed:
                setattr(handle, attr, getattr(ref, attr, None))
    for k, keep in enumerate(plan["kept"]):
        if not keep:
            b.RemoveSystem(new_systems[k])
    system = b.AddSystem(CompiledLoopSystem(
        plan, fns, parameter_vector(plan, list(ref_diagram.GetSystems()))))
    system.set_name("compiled_loop")
    for i, p in enumerate(plan["inputs"]):
        k, port = p["source"]
        b.Connect(new_systems[k].get_output_port(port), system.get_input_port(i))
    for j, out in enumerate(plan["outputs"]):
        for k, port in out["sinks"]:
            b.Connect(system.get_output_port(j), new_systems[k].get_input_port(port))
    diagram = b.Build()
    diagram.set_name("compiled_position_loop")
    return CompiledLoop(diagram, system, handle, ref, ref_diagram, plan, fns.kind, timings,
                        kept_names)
