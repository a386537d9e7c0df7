"""Tracing a closed loop's blocks into C: each continuous or stateless leaf evaluated once
on symbolic variables, its guards kept.
"""

from __future__ import annotations

import copy
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import pydrake.symbolic as sym
from pydrake.systems.framework import PortDataType

from se3drake.run import codegen
from se3drake.run.compiled_build import COUNTS, FORMAT_VERSION, CompileError, note_miss
from se3drake.run.compiled_params import parameter_layout, symbolic_values, use_symbolic
from se3drake.core.progress import PhaseProgress
from se3drake.core.scalar import symbolic_arithmetic


# -- naming blocks in messages -------------------------------------------------------------------------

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
    elif kind == "AttitudeTracker" and getattr(system, "num_integral", 0):
        labels = list(system.stabilizer.integral.state_labels)
    elif hasattr(system, "integrated") and hasattr(getattr(system, "model", None),
                                                    "state_names"):
        labels = [str(system.model.state_names[i]) for i in system.integrated]
    return labels if labels is not None and len(labels) == n else None


class _naming:
    """Turn a :class:`~se3drake.run.codegen.ProgramError` (an expression the generator cannot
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



def kept_block(system) -> bool:
    """Blocks that stay Drake systems: loggers and anything with discrete or abstract
    state (noise sources, holds, delays)."""
    return (is_logger(system)
            or system.num_discrete_state_groups() > 0 or system.num_abstract_states() > 0)


def is_logger(system) -> bool:
    """A VectorLogSink: it reads the loop and changes nothing in it, so it is no part of
    the loop's structure (the trace leaves the loggers out, :func:`variant_plan` wires
    them)."""
    return type(system).__name__ == "VectorLogSink"


def structural_systems(diagram) -> list:
    """The diagram's systems without its loggers, in the diagram's order: the blocks a
    trace indexes (every logging variant of a loop has the same)."""
    return [s for s in diagram.GetSystems() if not is_logger(s)]


def _add_exposed(wanted, expose, index, kept, systems):
    """Append to ``wanted`` the (block, port) of every ``(block name, port name)`` of
    ``expose`` that a compiled block computes (a kept block's output is its own)."""
    for bname, pname in expose:
        if bname not in index:
            raise CompileError(f"compile_loop: no block named {bname!r} to expose")
        ks = index[bname]
        if kept[ks]:
            continue
        ps = int(systems[ks].GetOutputPort(pname).get_index())
        if (ks, ps) not in wanted:
            wanted.append((ks, ps))


def trace(diagram, expose: Sequence[Tuple[str, str]] = (), progress: Optional[bool] = None,
          layout: Optional[List[dict]] = None,
          every_output: bool = False) -> Tuple[dict, str, str]:
    """Trace a float Diagram: returns (plan, C source, Python source).

    The plan is the loop's *structure*: its blocks are the diagram's without the
    loggers (:func:`structural_systems`; block ``k`` of the plan is the ``k``-th of
    them) and it has one function per traced output; :func:`variant_plan` gives, for a
    diagram of that structure with its loggers, the plan a
    :class:`~se3drake.run.compiled.CompiledLoopSystem` is built from (the outputs it
    gives, in the diagram's block numbers).

    The blocks' run-time parameters (:mod:`se3drake.run.compiled_params`; ``layout``:
    :func:`~se3drake.run.compiled_params.parameter_layout` of the structural blocks,
    found here when not given) are read by the generated functions from ``z`` after
    the inputs: the plan's ``parameters`` (each with its ``offset`` in that part of ``z``).

    Outputs traced: those the kept blocks other than loggers read, then
    ``every_output``: every vector output port of every compiled block (what any
    logger or caller may ask for: one trace and one library serve every logging
    variant; a port that cannot be traced is listed in the plan's ``unavailable``,
    with the error a variant asking for it raises), else the ports the loggers read
    and ``expose``: extra (block name, output port name) signals to give as outputs of
    the compiled block.  The derivative function is the same either way (each output
    is a function of its own).  ``progress``: show the
    blocks traced (True), after ~2 s (None) or never (False):
    :class:`~se3drake.core.progress.PhaseProgress`.  The blocks run on Expression
    arrays here: :func:`~se3drake.core.scalar.symbolic_arithmetic` (numpy's spurious
    "invalid value" of drake#17898 is no warning: with ``-W error`` it would be a
    CompileError and the run would fall back to the diagram)."""
    COUNTS["traces"] += 1
    note_miss("trace", diagram.get_name())
    with symbolic_arithmetic():
        return _trace(diagram, expose, progress, layout, every_output)


def _trace(diagram, expose, progress, layout, every_output):
    t0 = time.perf_counter()
    if diagram.num_input_ports() or diagram.num_output_ports():
        raise CompileError("compile_loop: the diagram has exported ports; the fast path "
                           "compiles closed loops only")
    systems = structural_systems(diagram)
    names = [s.get_name() for s in systems]
    index = {n: k for k, n in enumerate(names)}
    shown = PhaseProgress("compiling the loop: symbolic", len(systems), unit="block",
                          progress=progress)
    conn, logged = {}, []
    for (sin, pin), (sout, pout) in diagram.connection_map().items():
        src = (index[sout.get_name()], int(pout))
        if is_logger(sin):
            logged.append(src)            # what the loggers read (not every_output)
        else:
            conn[(index[sin.get_name()], int(pin))] = src
    kept = [kept_block(s) for s in systems]
    layout = copy.deepcopy(parameter_layout(systems, kept) if layout is None else layout)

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
        try:
            use_symbolic(ss, c, symbolic_values(prog, layout, k, names[k]))
        except Exception as e:  # noqa: BLE001
            raise CompileError(f"compile_loop: block {names[k]!r} ({type(s).__name__}) does "
                               f"not take its run-time parameters symbolically: {e}") from e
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

    # Outputs: what kept blocks read, then every port (or the loggers' and the caller's).
    wanted, optional = [], set()
    for (k, p), (ks, ps) in sorted(conn.items()):
        if kept[k] and not kept[ks] and (ks, ps) not in wanted:
            wanted.append((ks, ps))
    if every_output:
        for ks, s in enumerate(systems):
            for ps in range(0 if kept[ks] else s.num_output_ports()):
                port = s.get_output_port(ps)
                if (ks, ps) not in wanted and port.get_data_type() == PortDataType.kVectorValued:
                    wanted.append((ks, ps))
                    optional.add((ks, ps))
    else:
        wanted += [w for w in sorted(set(logged)) if not kept[w[0]] and w not in wanted]
        _add_exposed(wanted, expose, index, kept, systems)
    outputs, unavailable = [], {}
    state_nodes = [prog.nodes.index(("in", 1 + i)) for i in range(n)]
    shown.label, shown.total = "compiling the loop: outputs", len(wanted)
    for j, (ks, ps) in enumerate(wanted):
        shown.step(j + 1, names[ks])
        name = f"{names[ks]}.{systems[ks].get_output_port(ps).get_name()}"
        try:
            nodes = output_nodes(ks, ps)
        except Exception as e:  # noqa: BLE001 - an optional port: raised if asked for
            if (ks, ps) not in optional:
                raise
            unavailable[name] = (str(e) if isinstance(e, CompileError) else
                                 f"compile_loop: block {names[ks]!r} output {name!r} cannot "
                                 f"be evaluated symbolically: {e}")
            continue
        outputs.append({"name": name, "size": len(nodes), "block": [ks, ps], "nodes": nodes,
                        "whole_state": n > 0 and nodes == state_nodes})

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
        "format": FORMAT_VERSION, "num_states": n, "num_inputs": prog.num_inputs,
        "num_parameters": prog.num_parameters, "parameters": layout,
        "state_names": state_names, "state_owner": state_owner, "system_names": names,
        "system_types": [type(s).__name__ for s in systems],
        "kept": kept, "state_index": {str(k): v for k, v in state_index.items()},
        "inputs": [{k: v for k, v in p.items() if k != "nodes"} for p in inputs],
        "outputs": [{k: v for k, v in o.items() if k != "nodes"} for o in outputs],
        "functions": [{k: v for k, v in f.items() if k != "outputs"} | {
            "outputs": list(range(len(f["outputs"])))} for f in functions],
        "guards": [{k: v for k, v in g.items() if k != "node"} for g in guards],
        "guard_reports": reports, "unavailable": unavailable, "every_output": every_output,
        "projections": projections,
        "operations": prog.num_operations(),
        # the program itself (node table, each function's output nodes): forward
        # sensitivities are generated from it (:mod:`se3drake.run.sensitivity_c`)
        "program": {"nodes": [list(node) for node in prog.nodes],
                    "functions": [[name, [int(o) for o in roots],
                                   [[int(g), float(m)] for g, m in gds]]
                                  for name, roots, gds in spec]},
        "trace_s": time.perf_counter() - t0,
    }
    return plan, c_source, py_source


# -- one structure, many variants ----------------------------------------------------------

def variant_plan(plan: dict, diagram, expose: Sequence[Tuple[str, str]] = ()) -> dict:
    """The plan of ``diagram`` (a loop of ``plan``'s structure, with its loggers) from the
    structure's trace ``plan`` (:func:`trace`): the diagram's block numbers, and as
    outputs of the compiled block the signals its kept blocks read (loggers included)
    and ``expose``, in that order (the order of a trace of this diagram alone); the
    functions they use (the derivatives, their output functions, the guards' reports)
    and the inputs those read.  The generated library is the structure's (every
    function of ``plan``: ``_Functions`` is built from ``plan``, not from this).

    Raises:
        CompileError: the diagram is not of the plan's structure, an exposed block does
            not exist, or a wanted output could not be traced (the trace's error).
    """
    systems = list(diagram.GetSystems())
    names = [s.get_name() for s in systems]
    at = [k for k, s in enumerate(systems) if not is_logger(s)]    # structural -> here
    if ([names[k] for k in at] != plan["system_names"]
            or [type(systems[k]).__name__ for k in at] != plan["system_types"]):
        raise CompileError("compile_loop: the cached trace does not fit the loop "
                           "(delete the cache folder)")
    index = {nm: k for k, nm in enumerate(names)}
    kept = [kept_block(s) for s in systems]
    conn = {(index[sin.get_name()], int(pin)): (index[sout.get_name()], int(pout))
            for (sin, pin), (sout, pout) in diagram.connection_map().items()}
    wanted = []
    for (k, p), (ks, ps) in sorted(conn.items()):
        if kept[k] and not kept[ks] and (ks, ps) not in wanted:
            wanted.append((ks, ps))
    _add_exposed(wanted, expose, index, kept, systems)
    traced = {(at[o["block"][0]], o["block"][1]): o for o in plan["outputs"]}
    fn = {f["name"]: f for f in plan["functions"]}
    outputs = []
    for ks, ps in wanted:
        o = traced.get((ks, ps))
        if o is None:
            name = f"{names[ks]}.{systems[ks].get_output_port(ps).get_name()}"
            raise CompileError(plan.get("unavailable", {}).get(name) or
                               f"compile_loop: the trace has no output {name!r}")
        outputs.append(dict(o, block=[ks, ps], sinks=[
            [k, p] for (k, p), src in sorted(conn.items()) if src == (ks, ps) and kept[k]]))
    used = (["derivatives"] + [o["function"] for o in outputs]
            + [r["function"] for r in plan["guard_reports"].values()])
    read = sorted({i for f in used for i in fn[f]["inputs"]})
    renumber = {i: j for j, i in enumerate(read)}
    out = dict(plan)
    out.update(
        system_names=names, system_types=[type(s).__name__ for s in systems], kept=kept,
        state_owner=[at[k] if k >= 0 else -1 for k in plan["state_owner"]],
        state_index={str(at[int(k)]): v for k, v in plan["state_index"].items()},
        parameters=[dict(p, block=at[p["block"]]) for p in plan["parameters"]],
        inputs=[dict(plan["inputs"][i], source=[at[plan["inputs"][i]["source"][0]],
                                               plan["inputs"][i]["source"][1]])
                for i in read],
        outputs=outputs,
        functions=[dict(fn[f], inputs=[renumber[i] for i in fn[f]["inputs"]]) for f in used],
        guards=[dict(g, block=at[g["block"]]) for g in plan["guards"]],
        guard_reports={str(at[int(k)]): r for k, r in plan["guard_reports"].items()})
    return out
