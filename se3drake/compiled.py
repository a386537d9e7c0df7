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
   such as |T_d| > 0 in the attitude extraction, see :class:`~se3drake._system.Guard`)
   and its manifold projections (``manifold_projections()``);
3. hash-conses all of it into one straight-line :class:`~se3drake.codegen.Program`
   (a block's input variables stand for the upstream block's output nodes), and
   emits one function for the loop's time derivatives and one per output port the
   rest of the diagram reads (loggers, sampled sensors, sample-and-hold);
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

Cache: the generated code is keyed by its SHA-256 and the shared library is kept in
``$SE3DRAKE_CACHE_DIR`` (default ``~/.cache/se3drake``); a trace is also kept,
keyed by the caller's description of the loop (for a scenario: its YAML without the
initial condition and run settings) and a digest of the package's source, so a
second run of the same scenario neither traces nor compiles.  Files are written to
a temporary name and renamed into place (concurrent workers are safe).

The compiled block is float-only by nature (it is machine code); ``Linearize`` and
every analysis keep using the scalar-generic Diagram.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
import pydrake
import pydrake.symbolic as sym
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from . import codegen
from ._system import SingularConfigurationError, describe_state

#: bump when the plan's layout or the generator changes (invalidates the caches).
FORMAT_VERSION = 5
BACKENDS = ("compiled", "diagram")


class CompileError(RuntimeError):
    """The loop cannot be compiled (a block that does not convert to Expression, a
    branch on values, ...).  The message names the block."""


# -- the cache -----------------------------------------------------------------------

def cache_dir() -> Path:
    """Where built libraries and traces are kept (``$SE3DRAKE_CACHE_DIR``)."""
    d = os.environ.get("SE3DRAKE_CACHE_DIR")
    return Path(d) if d else Path.home() / ".cache" / "se3drake"


def _atomic_write(path: Path, data: bytes):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


_SOURCE_DIGEST = None


def source_digest() -> str:
    """Digest of the package's Python source and Drake's version (part of every key)."""
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        h = hashlib.sha256(f"{FORMAT_VERSION} {pydrake.__file__}".encode())
        h.update(getattr(pydrake, "__version__", "").encode())
        for p in sorted(Path(__file__).parent.glob("*.py")):
            h.update(p.name.encode())
            h.update(p.read_bytes())
        _SOURCE_DIGEST = h.hexdigest()
    return _SOURCE_DIGEST


def c_compiler() -> Optional[str]:
    """The C compiler used (``$CC``, else ``cc`` or ``gcc`` on the PATH), or None."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc) or (cc if os.path.exists(cc) else None)
    return shutil.which("cc") or shutil.which("gcc")


C_FLAGS = ("-O2", "-shared", "-fPIC", "-fno-fast-math")


def build_library(source: str, progress: Optional[bool] = None) -> Optional[Path]:
    """The shared library of ``source`` (built once, kept by the hash of the source,
    the compiler and the flags); None when there is no C compiler or it fails.  A
    compilation that lasts shows progress (``progress``: as
    :class:`~se3drake.watch.PhaseProgress`)."""
    cc = c_compiler()
    if cc is None:
        return None
    key = hashlib.sha256("\0".join((source, cc) + C_FLAGS).encode()).hexdigest()[:24]
    lib = cache_dir() / f"loop_{key}.so"
    if lib.exists():
        return lib
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        c = Path(tmp) / "loop.c"
        c.write_text(source)
        so = Path(tmp) / "loop.so"
        from .watch import PhaseProgress
        shown = PhaseProgress("compiling the loop", progress=progress)
        what = f"{len(source) / 1e3:.0f} kB of generated C with {Path(cc).name}"
        proc = subprocess.Popen([cc, *C_FLAGS, "-o", str(so), str(c), "-lm"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            while True:
                try:
                    _, err = proc.communicate(timeout=0.25)
                    break
                except subprocess.TimeoutExpired:
                    shown.step(None, what)
        except BaseException:        # Ctrl-C: the compiler does not outlive the run
            proc.kill()
            proc.wait()
            raise
        shown.done(f"{what}: done")
        if proc.returncode != 0:
            sys.stderr.write(f"se3drake: the C compiler failed ({cc}): "
                             f"{err.strip()[:500]}; using generated Python\n")
            return None
        os.replace(so, lib)
    return lib


_LOADED: Dict[str, Any] = {}
_NOTICE_SHOWN = False


def _notice(text):
    global _NOTICE_SHOWN
    if not _NOTICE_SHOWN:
        sys.stderr.write(f"se3drake: {text}\n")
        _NOTICE_SHOWN = True


class _Functions:
    """The generated functions, called as ``f(name) -> callable() -> int`` on the
    shared buffers ``z`` (inputs), ``y`` (outputs), ``g`` (guard value)."""

    def __init__(self, plan, c_source, py_source, prefer_c=True, progress=None):
        self.names = [f["name"] for f in plan["functions"]]
        self.size = {f["name"]: len(f["outputs"]) for f in plan["functions"]}
        self.z = np.zeros(plan["num_inputs"])
        self.g = np.zeros(1)
        self.y = {n: np.zeros(max(1, s)) for n, s in self.size.items()}
        self.kind = "python"
        self._pbuf = None
        lib = build_library(c_source, progress) if prefer_c else None
        if lib is not None:
            try:
                import cffi
            except ImportError:  # pragma: no cover - cffi is a dependency
                lib = None
                _notice("cffi is not installed; the compiled loop runs as generated Python")
        elif prefer_c:
            _notice("no C compiler found (set CC); the compiled loop runs as generated "
                    "Python (slower)")
        if lib is not None:
            handle = _LOADED.get(str(lib))
            if handle is None:
                decl = "".join(f"int {n}(const double*, double*, double*);\n"
                               for n in self.names) + "void project(double*);\n"
                local = cffi.FFI()
                local.cdef(decl)
                handle = (local, local.dlopen(str(lib)))
                _LOADED[str(lib)] = handle
            local, dl = handle
            zp = local.cast("double*", self.z.ctypes.data)
            gp = local.cast("double*", self.g.ctypes.data)
            self._keep = (local, dl)
            self.call = {n: partial(getattr(dl, n), zp, local.cast("double*", self.y[n].ctypes.data), gp)
                         for n in self.names}
            self._project = dl.project
            self._cast = local
            self.kind = "c"
            self.library = lib
        else:
            ns: Dict[str, Any] = {}
            exec(compile(py_source, "<se3drake.compiled generated>", "exec"), ns)
            self.call = {n: self._py_call(ns[n], n) for n in self.names}
            self._py_project = ns["project"]
            self.library = None

    def _py_call(self, f, name):
        y, z, g = self.y[name], self.z, self.g

        def call():
            yl = [0.0] * len(y)
            gl = [0.0]
            rc = f(z.tolist(), yl, gl)
            y[:len(yl)] = yl
            g[0] = gl[0]
            return rc
        return call

    def project(self, x):
        """The float array ``x`` with the manifold projections applied (a buffer of
        this object's, overwritten by the next call)."""
        buf = self._pbuf
        if buf is None or len(buf) != len(x):
            self._pbuf = buf = np.array(x, dtype=float)
            if self.kind == "c":
                self._pptr = self._cast.cast("double*", buf.ctypes.data)
        else:
            buf[:] = x
        if self.kind == "c":
            self._project(self._pptr)
        else:
            self._py_project(buf)
        return buf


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
    """

    def __init__(self, plan, functions: _Functions):
        LeafSystem.__init__(self)
        self.plan = plan
        self.functions = functions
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
        """The SingularConfigurationError of a failed generated function: the block by
        class and Drake system name (``VehiclePlant 'plant'``, as the diagram backend's
        messages name it by class), the failed condition or the entry that is not
        finite (a state by name, an output by port and index), the time and state."""
        t = context.get_time()
        x = context.get_continuous_state_vector().CopyToVector()
        value = float(self.functions.g[0])
        f = self._fn[name]
        plan = self.plan
        if rc > 0:
            guard = plan["guards"][f["guards"][rc - 1]]
            why = guard["message"].format(value=value)
            raise SingularConfigurationError(
                f"{block_label(plan, guard['block'])} at t = {t:.6g} s: {why}; "
                f"{self._block_inputs(guard['block'], context)}state = {describe_state(x)} "
                "(compiled loop)")
        owner = plan.get("state_owner")
        out = next((o for o in plan["outputs"] if o.get("function") == name), None)
        finite = np.isfinite(value)
        if name == "derivatives":
            i = int(value) if finite and 0 <= value < self._n else None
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
        raise SingularConfigurationError(
            f"{who} at t = {t:.6g} s: {what} {how}; state = {describe_state(x)} "
            "(compiled loop)")

    def _block_inputs(self, block, context):
        """'port = [...]; ' for the inputs of a compiled block (for error messages)."""
        rep = self.plan.get("guard_reports", {}).get(str(block))
        if rep is None:
            return ""
        name = rep["function"]
        for port, lo, hi in self._slots[name]:
            self._z[lo:hi] = port.Eval(context)
        self.functions.call[name]()
        y = self.functions.y[name]
        text, i = "", 0
        for port, size in rep["ports"]:
            text += f"{port} = {describe_state(y[i:i + size])}; "
            i += size
        return text

    def _project(self, context, state):
        xc = state.get_mutable_continuous_state().get_mutable_vector()
        xc.SetFromVector(self.functions.project(xc.CopyToVector()))


# -- tracing -------------------------------------------------------------------------

def block_type(name: str) -> str:
    """A Drake system's class name without its scalar-type suffix
    (``VehiclePlant_𝓣float𝓤`` -> ``VehiclePlant``), as the diagram's messages name it."""
    return name.split("_\U0001d4e3")[0]


def block_label(plan, k) -> str:
    """``VehiclePlant 'plant'``: block ``k`` of a plan by class and Drake system name."""
    return f"{block_type(plan['system_types'][k])} {plan['system_names'][k]!r}"


#: the entries of a vehicle plant's state per attitude representation.
_ATTITUDE_LABELS = {"rotation_matrix": [f"R[{i},{j}]" for i in range(3) for j in range(3)],
                    "quaternion": [f"q[{i}]" for i in range(4)],
                    "euler": ["phi", "theta", "psi"]}


def state_labels(system, n) -> Optional[List[str]]:
    """What each of a leaf's ``n`` continuous state entries is (``x[0]``, ``R[0,1]``,
    ``Omega[2]``, a rotor speed, ...), for messages; None when unknown."""
    kind = block_type(type(system).__name__)
    labels = None
    if kind == "VehiclePlant" and getattr(system, "representation", None) in _ATTITUDE_LABELS:
        labels = ([f"x[{i}]" for i in range(3)] + [f"v[{i}]" for i in range(3)]
                  + _ATTITUDE_LABELS[system.representation]
                  + [f"Omega[{i}]" for i in range(3)])
    elif kind == "ComplementaryFilterSystem":
        labels = ([f"R_hat[{i},{j}]" for i in range(3) for j in range(3)]
                  + [f"b_hat[{i}]" for i in range(3)])
    elif kind == "PathFollowingController":
        labels = ["zeta", "zeta_dot"]
    elif hasattr(system, "integrated") and hasattr(getattr(system, "model", None),
                                                    "state_names"):
        labels = [str(system.model.state_names[i]) for i in system.integrated]
    return labels if labels is not None and len(labels) == n else None


class _naming:
    """Turn a :class:`~se3drake.codegen.ProgramError` (an expression the generator cannot
    translate) into a :class:`CompileError` naming the block and what was traced, so the
    run falls back to the diagram with a message about the block, not a generated
    variable."""

    def __init__(self, name, system, what):
        self.where = (f"compile_loop: block {name!r} "
                      f"({block_type(type(system).__name__)}) {what}")

    def __enter__(self):
        return self

    def __exit__(self, kind, e, tb):
        if kind is not None and issubclass(kind, codegen.ProgramError):
            raise CompileError(f"{self.where}: {e}") from e
        return False


def _kept(system) -> bool:
    """Blocks that stay Drake systems: loggers and anything with discrete or abstract
    state (noise sources, holds, delays)."""
    return (type(system).__name__ == "VectorLogSink"
            or system.num_discrete_state_groups() > 0 or system.num_abstract_states() > 0)


def trace(diagram, expose: Sequence[Tuple[str, str]] = (), progress: Optional[bool] = None
          ) -> Tuple[dict, str, str]:
    """Trace a float Diagram: returns (plan, C source, Python source).

    ``expose``: extra (block name, output port name) signals to give as outputs of the
    compiled block (besides those the kept blocks read).  ``progress``: show the
    blocks traced (True), after ~2 s (None) or never (False):
    :class:`~se3drake.watch.PhaseProgress`."""
    from .watch import PhaseProgress
    t0 = time.perf_counter()
    if diagram.num_input_ports() or diagram.num_output_ports():
        raise CompileError("compile_loop: the diagram has exported ports; the fast path "
                           "compiles closed loops only")
    systems = list(diagram.GetSystems())
    names = [s.get_name() for s in systems]
    index = {n: k for k, n in enumerate(names)}
    shown = PhaseProgress("compiling the loop: symbolic", len(systems), unit="block",
                          progress=progress)
    conn = {}
    for (sin, pin), (sout, pout) in diagram.connection_map().items():
        conn[(index[sin.get_name()], int(pin))] = (index[sout.get_name()], int(pout))
    kept = [_kept(s) for s in systems]

    # The diagram's continuous state, leaf by leaf (found, not assumed).
    ctx = diagram.CreateDefaultContext()
    n = ctx.num_continuous_states()
    ctx.SetContinuousState(np.arange(n, dtype=float))
    state_index = {}
    for k, s in enumerate(systems):
        if s.num_continuous_states():
            if kept[k]:
                raise CompileError(f"compile_loop: block {names[k]!r} has both continuous "
                                   "and discrete/abstract state; not supported")
            v = s.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
            state_index[k] = [int(i) for i in v]
    state_names = [f"x{i}" for i in range(n)]
    state_owner = [-1] * n                # the block of each state entry (messages)
    for k, idx in state_index.items():
        labels = state_labels(systems[k], len(idx))
        for j, i in enumerate(idx):
            state_names[i] = f"{names[k]}[{j}]" + (f" ({labels[j]})" if labels else "")
            state_owner[i] = k

    t_var = sym.Variable("t")
    x_vars = [sym.Variable(f"x{i}") for i in range(n)]
    inputs: List[dict] = []           # compiled block's input ports (from kept blocks)
    input_of: Dict[Tuple[int, int], int] = {}
    pending: Dict[int, Tuple[int, int, int]] = {}   # variable id -> (block, port, element)
    prog_ref: List[codegen.Program] = []

    def ext_input(k, p):
        """Input port of the compiled block for kept block k's output port p."""
        i = input_of.get((k, p))
        if i is None:
            port = systems[k].get_output_port(p)
            prog = prog_ref[0]
            vars_ = [sym.Variable(f"in{len(inputs)}_{e}") for e in range(port.size())]
            slot = prog.num_inputs
            nodes = [prog.add_input(v) for v in vars_]
            i = len(inputs)
            inputs.append({"name": f"{names[k]}.{port.get_name()}", "size": port.size(),
                           "slot": slot, "source": [k, p], "nodes": nodes})
            input_of[(k, p)] = i
        return i

    out_nodes: Dict[Tuple[int, int], List[int]] = {}
    sym_sys, sym_ctx, owned = {}, {}, {}

    def output_nodes(k, p):
        nodes = out_nodes.get((k, p))
        if nodes is None:
            try:
                values = sym_sys[k].get_output_port(p).Eval(sym_ctx[k])
            except Exception as e:  # noqa: BLE001 - re-raised with the block's name
                raise CompileError(f"compile_loop: block {names[k]!r} output "
                                   f"{systems[k].get_output_port(p).get_name()!r} cannot be "
                                   f"evaluated symbolically: {e}") from e
            with _naming(names[k], systems[k],
                         f"output {systems[k].get_output_port(p).get_name()!r}"):
                nodes = [prog_ref[0].add(v)
                         for v in np.asarray(values, dtype=object).reshape(-1)]
            out_nodes[(k, p)] = nodes
            owned.setdefault(k, set()).update(nodes)
        return nodes

    def resolve(v):
        where = pending.get(v.get_id())
        if where is None:
            raise CompileError(f"compile_loop: variable {v.get_name()} belongs to no port")
        k, p, e = where
        src = conn[(k, p)]
        if kept[src[0]]:
            return inputs[ext_input(*src)]["nodes"][e]
        return output_nodes(*src)[e]

    prog = codegen.Program([t_var] + x_vars, resolve=resolve)
    prog_ref.append(prog)
    for k, s in enumerate(systems):
        shown.step(k + 1, names[k])
        if kept[k]:
            continue
        try:
            ss = s.ToSymbolic()
        except Exception as e:  # noqa: BLE001
            raise CompileError(f"compile_loop: block {names[k]!r} ({type(s).__name__}) does "
                               f"not convert to Expression: {e}") from e
        c = ss.CreateDefaultContext()
        c.SetTime(sym.Expression(t_var))
        if k in state_index:
            c.SetContinuousState(np.array([sym.Expression(x_vars[i]) for i in state_index[k]],
                                          dtype=object))
        for p in range(s.num_input_ports()):
            if (k, p) not in conn:
                continue
            port = ss.get_input_port(p)
            vars_ = [sym.Variable(f"{names[k]}_{p}_{e}") for e in range(port.size())]
            for e, v in enumerate(vars_):
                pending[v.get_id()] = (k, p, e)
            port.FixValue(c, np.array([sym.Expression(v) for v in vars_], dtype=object))
        sym_sys[k], sym_ctx[k] = ss, c

    # Derivatives, in the diagram's state order.
    deriv = [None] * n
    shown.label, shown.total = "compiling the loop: derivatives", len(state_index)
    for j, (k, idx) in enumerate(state_index.items()):
        shown.step(j + 1, names[k])
        try:
            d = sym_sys[k].EvalTimeDerivatives(sym_ctx[k]).CopyToVector()
        except Exception as e:  # noqa: BLE001
            raise CompileError(f"compile_loop: block {names[k]!r}'s derivatives cannot be "
                               f"evaluated symbolically: {e}") from e
        with _naming(names[k], systems[k], "derivatives"):
            nodes = [prog.add(v) for v in d]
        owned.setdefault(k, set()).update(nodes)
        for i, node in zip(idx, nodes):
            deriv[i] = node

    # Exposed outputs: what kept blocks read, and what the caller asked for.
    wanted = []
    for (k, p), (ks, ps) in sorted(conn.items()):
        if kept[k] and not kept[ks] and (ks, ps) not in wanted:
            wanted.append((ks, ps))
    for bname, pname in expose:
        if bname not in index:
            raise CompileError(f"compile_loop: no block named {bname!r} to expose")
        ks = index[bname]
        if kept[ks]:
            continue
        ps = systems[ks].GetOutputPort(pname).get_index()
        if (ks, int(ps)) not in wanted:
            wanted.append((ks, int(ps)))
    outputs = []
    state_nodes = [prog.nodes.index(("in", 1 + i)) for i in range(n)]
    shown.label, shown.total = "compiling the loop: outputs", len(wanted)
    for j, (ks, ps) in enumerate(wanted):
        shown.step(j + 1, names[ks])
        nodes = output_nodes(ks, ps)
        outputs.append({"name": f"{names[ks]}.{systems[ks].get_output_port(ps).get_name()}",
                        "size": len(nodes), "block": [ks, ps], "nodes": nodes,
                        "whole_state": n > 0 and nodes == state_nodes,
                        "sinks": [[k, p] for (k, p), src in sorted(conn.items())
                                  if src == (ks, ps) and kept[k]]})

    # Guards: the blocks' run-time checks, now as nodes.
    guards = []
    for k in sorted(sym_sys):
        get = getattr(sym_sys[k], "compiled_guards", None)
        if get is None:
            continue
        for gd in get(sym_ctx[k]):
            with _naming(names[k], systems[k], "run-time check"):
                node = prog.add(gd.value)
            guards.append({"system": names[k], "node": node,
                           "minimum": float(gd.minimum), "message": gd.message, "block": k})

    # Projections after each step, in the diagram's state coordinates.
    projections = []
    for k, idx in state_index.items():
        get = getattr(systems[k], "manifold_projections", None)
        for offset, kind in (get() if get is not None else []):
            size = 9 if kind == "so3" else 4
            where = idx[offset:offset + size]
            if where != list(range(where[0], where[0] + size)):
                raise CompileError(f"compile_loop: {names[k]!r}'s projected state is not "
                                   "contiguous in the diagram's state")
            projections.append([where[0], kind])

    # One function per signal; each carries the guards of the blocks it evaluates.
    nin = prog.num_inputs

    def function(name, roots):
        cone = set(prog.cone(roots))
        used = {k for k, nodes in owned.items() if nodes & cone}
        gids = [i for i, g in enumerate(guards) if g["block"] in used]
        slots = prog.inputs_of(roots + [guards[i]["node"] for i in gids])
        ports = sorted({i for i, p in enumerate(inputs)
                        for s in slots if p["slot"] <= s < p["slot"] + p["size"]})
        return {"name": name, "outputs": roots, "guards": gids, "inputs": ports}

    shown.label, shown.total = "compiling the loop: functions", len(outputs) + 1
    shown.unit = "function"
    shown.step(1, "derivatives")
    functions = [function("derivatives", deriv)]
    for j, out in enumerate(outputs):
        shown.step(j + 2, f"output_{j}")
        f = function(f"output_{j}", out["nodes"])
        out["function"] = f["name"]
        functions.append(f)
    # For the error message of a failed guard: the guarded block's inputs, unguarded.
    reports = {}
    for k in sorted({g["block"] for g in guards}):
        nodes, ports = [], []
        for p in range(systems[k].num_input_ports()):
            src = conn.get((k, p))
            if src is None:
                continue
            nn = (inputs[ext_input(*src)]["nodes"] if kept[src[0]] else output_nodes(*src))
            ports.append([systems[k].get_input_port(p).get_name(), len(nn)])
            nodes += nn
        f = function(f"inputs_{k}", nodes)
        f["guards"] = []
        functions.append(f)
        reports[str(k)] = {"function": f["name"], "ports": ports}
    spec = [(f["name"], f["outputs"],
             [(guards[i]["node"], guards[i]["minimum"]) for i in f["guards"]])
            for f in functions]
    shown.label, shown.total = "compiling the loop", None
    shown.step(None, f"writing the C and Python code ({prog.num_operations()} operations)")
    c_source = codegen.emit_c(prog, spec) + codegen.emit_c_projections(projections)
    py_source = codegen.emit_python(prog, spec) + codegen.emit_python_projections(projections)
    shown.done("traced")
    plan = {
        "format": FORMAT_VERSION, "num_states": n, "num_inputs": nin,
        "state_names": state_names, "state_owner": state_owner, "system_names": names,
        "system_types": [type(s).__name__ for s in systems],
        "kept": kept, "state_index": {str(k): v for k, v in state_index.items()},
        "inputs": [{k: v for k, v in p.items() if k != "nodes"} for p in inputs],
        "outputs": [{k: v for k, v in o.items() if k != "nodes"} for o in outputs],
        "functions": [{k: v for k, v in f.items() if k != "outputs"} | {
            "outputs": list(range(len(f["outputs"])))} for f in functions],
        "guards": [{k: v for k, v in g.items() if k != "node"} for g in guards],
        "guard_reports": reports,
        "projections": projections,
        "operations": prog.num_operations(),
        "trace_s": time.perf_counter() - t0,
    }
    return plan, c_source, py_source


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


def _load_or_trace(make, key, expose, prefer_c, progress=None):
    """(plan, functions, reference handle, reference diagram, timings)."""
    b = DiagramBuilder()
    ref = make(b)
    ref_diagram = b.Build()
    timings = {"cached": False, "trace_s": 0.0, "compile_s": 0.0}
    entry = None
    if key is not None:
        kh = hashlib.sha256(json.dumps([key, list(map(list, expose)), source_digest()])
                            .encode()).hexdigest()[:24]
        entry = cache_dir() / f"trace_{kh}.json"
        if entry.exists():
            try:
                data = json.loads(entry.read_text())
                plan, c_source, py_source = data["plan"], data["c"], data["python"]
                if plan.get("format") != FORMAT_VERSION:
                    raise ValueError("old format")
                timings["cached"] = True
            except (ValueError, KeyError, OSError):
                entry.unlink(missing_ok=True)
                timings["cached"] = False
    if not timings["cached"]:
        plan, c_source, py_source = trace(ref_diagram, expose, progress=progress)
        timings["trace_s"] = plan["trace_s"]
        if entry is not None:
            _atomic_write(entry, json.dumps({"plan": plan, "c": c_source,
                                             "python": py_source}).encode())
    names = [s.get_name() for s in ref_diagram.GetSystems()]
    types = [type(s).__name__ for s in ref_diagram.GetSystems()]
    if types != plan["system_types"] or len(names) != len(plan["system_names"]):
        raise CompileError("compile_loop: the cached trace does not fit the loop "
                           "(delete the cache folder)")
    t0 = time.perf_counter()
    fns = _Functions(plan, c_source, py_source, prefer_c=prefer_c, progress=progress)
    timings["compile_s"] = time.perf_counter() - t0
    return plan, fns, ref, ref_diagram, timings


def compile_loop(make: Callable[[DiagramBuilder], Any], *, key: Optional[str] = None,
                 expose: Sequence[Tuple[str, str]] = (), prefer_c: bool = True,
                 progress: Optional[bool] = None) -> CompiledLoop:
    """Compile the loop that ``make(builder)`` adds to a DiagramBuilder.

    ``make`` is called twice (the plain loop to trace and initialise from, and a
    second build whose compiled blocks are replaced by the compiled block); it must
    add the same blocks in the same order each time and return a handle (for the
    position loop: a :class:`~se3drake.position_loop.PositionLoop`).

    Args:
        key: a text that determines the generated code (for a scenario, its YAML
            without the initial condition and run settings); with a key, the trace
            is cached on disk as well as the library.
        expose: extra (block, output port) signals of compiled blocks to give as
            outputs of the compiled block.
        prefer_c: False forces the generated Python.
        progress: show the tracing and the C compilation (True), once they last ~2 s
            (None: a long first compilation says so) or never (False).
    Raises:
        CompileError: a block cannot be compiled (the message names it).
    """
    plan, fns, ref, ref_diagram, timings = _load_or_trace(make, key, expose, prefer_c,
                                                          progress)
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
    system = b.AddSystem(CompiledLoopSystem(plan, fns))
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
