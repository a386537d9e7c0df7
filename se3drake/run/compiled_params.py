"""The run-time parameters of a compiled loop: the numbers of its blocks (mass, inertia,
gains, wind, drag, ...) that the generated code reads from its input vector instead
of holding them as constants, so that one program serves every value.

What a block declares is :mod:`se3drake.core.parameters`' protocol
(``runtime_parameters()``, ``use_runtime_parameters(values)``); a Drake leaf's numeric
parameters (``ConstantVectorSource``'s value: a sensor bias, a mean wind) are run-time
parameters too, named ``numeric_parameter[i]``.

The *layout* (:func:`parameter_layout`) lists, for every compiled block, each parameter's
name, shape, which of its entries are constants of the code (0, 1 or not finite:
:func:`se3drake.core.parameters.structural`) and which of the others are equal (one
variable each group: ``groups``); it is part of the loop's structure, so of the cache
key of its trace.  Equal entries share a variable as the constants they replace did:
the gyroscopic term ``Omega x J Omega`` of an isotropic J is 0 in the code, as in the
code with constants, and a diagonal J costs what it did (a study that scales J keeps
the pattern; one that makes two equal moments differ is another structure, traced
once more).  A block lists in ``RUNTIME_UNTIED`` the parameters whose equal entries are
equal by round-off only (the plant's ``inertia_inv``: ``numpy.linalg.inv`` of a
symmetric J is not symmetric to the last bit, and which entries agree changes with the
values); theirs are not shared.  The trace (:mod:`se3drake.run.compiled_trace`) gives each group a
symbolic variable and a parameter slot of the program (``z`` after the inputs);
:func:`parameter_vector` reads the values of a float loop of that structure into those
slots, and :func:`agrees_with_reference` checks a loop built from a cached trace.
"""

from __future__ import annotations

from typing import Any, Dict, List, Mapping, Sequence

import numpy as np
import pydrake.symbolic as sym

from se3drake.core.parameters import NUMERIC, structural


class ParameterError(ValueError):
    """Values that do not fit a compiled loop's parameters (an unknown name, another
    shape, or another structure: an entry traced as a constant that differs)."""


def block_parameters(system) -> Dict[str, np.ndarray]:
    """A float block's run-time parameters now, {name: float array}: its
    ``runtime_parameters()`` and its Drake numeric parameters (their default values,
    which the diagram's contexts start from)."""
    out: Dict[str, np.ndarray] = {}
    get = getattr(system, "runtime_parameters", None)
    if get is not None:
        out.update({k: np.array(v, dtype=float) for k, v in get().items()})
    if system.num_numeric_parameter_groups():
        ctx = system.CreateDefaultContext()
        for i in range(system.num_numeric_parameter_groups()):
            out[NUMERIC.format(i)] = np.array(ctx.get_numeric_parameter(i).CopyToVector(),
                                              dtype=float)
    return out


def parameter_layout(systems: Sequence[Any], kept: Sequence[bool]) -> List[dict]:
    """The parameters of the compiled blocks of a loop (module doc), in block order:
    ``{"block": k, "name", "shape", "constants": {flat index: float hex},
    "groups": [[flat indices of equal entries], ...]}`` (JSON-ready; one slot of z per
    group, in order)."""
    layout = []
    for k, s in enumerate(systems):
        if kept[k]:
            continue
        untied = set(getattr(s, "RUNTIME_UNTIED", ()))
        for name, v in block_parameters(s).items():
            flat = v.reshape(-1)
            const = {str(j): float(x).hex() for j, x in enumerate(flat) if structural(x)}
            groups: Dict[str, List[int]] = {}
            for j, x in enumerate(flat):
                if str(j) not in const:
                    groups.setdefault(str(j) if name in untied else float(x).hex(),
                                      []).append(j)
            layout.append({"block": k, "name": name, "shape": list(v.shape),
                           "constants": const, "groups": list(groups.values())})
    return layout


def symbolic_values(prog, layout: Sequence[dict], k: int, label: str) -> Dict[str, Any]:
    """Block ``k``'s parameters for its symbolic clone: each group of equal entries one
    new Variable with a parameter slot of ``prog`` (the first slot's ``offset`` recorded
    in ``layout``), the constants as floats.  {name: object array of the parameter's
    shape}."""
    out = {}
    for p in layout:
        if p["block"] != k:
            continue
        size = int(np.prod(p["shape"], dtype=int))
        a = np.empty(size, dtype=object)
        for j, h in p["constants"].items():
            a[int(j)] = float.fromhex(h)
        p["offset"] = prog.num_parameters
        for group in p["groups"]:
            v = sym.Variable(f"{label}.{p['name']}[{group[0]}]")
            prog.add_parameter(v)
            for j in group:
                a[j] = sym.Expression(v)
        out[p["name"]] = a.reshape(p["shape"])
    return out


def use_symbolic(system, context, values: Mapping[str, Any]):
    """Make a symbolic clone (``system``, its ``context``) compute with ``values``."""
    rest = {}
    for name, v in values.items():
        if name.startswith("numeric_parameter["):
            i = int(name[len("numeric_parameter["):-1])
            flat = [x if isinstance(x, sym.Expression) else sym.Expression(float(x))
                    for x in np.asarray(v, dtype=object).reshape(-1)]
            context.get_mutable_numeric_parameter(i).SetFromVector(np.array(flat, dtype=object))
        else:
            rest[name] = v
    if rest:
        system.use_runtime_parameters(rest)


def parameter_vector(plan, systems: Sequence[Any]) -> np.ndarray:
    """The values of the plan's parameter slots (``z[num_inputs:]``) read from the float
    blocks ``systems`` (a loop of the plan's structure, in the plan's block order).

    Raises:
        ParameterError: a block lacks a parameter, has another shape, or an entry the
            code holds as a constant has another value (another structure).
    """
    out = np.zeros(plan.get("num_parameters", 0))
    values: Dict[int, Dict[str, np.ndarray]] = {}
    for p in plan.get("parameters", ()):
        k = p["block"]
        if k not in values:
            values[k] = block_parameters(systems[k])
        v = values[k].get(p["name"])
        where = f"{plan['system_names'][k]}.{p['name']}"
        if v is None or list(v.shape) != list(p["shape"]):
            raise ParameterError(f"compiled loop: {where} is not a parameter of shape "
                                 f"{p['shape']} of this block")
        out[p["offset"]:p["offset"] + len(p["groups"])] = _fit(where, p, v)
    return out


def parameter_names(plan) -> List[str]:
    """The plan's parameters, ``block.name``, in slot order."""
    return [f"{plan['system_names'][p['block']]}.{p['name']}" for p in plan.get("parameters", ())]


def parameter_vector_of(plan, values: Mapping[str, Any]) -> np.ndarray:
    """The values of the plan's parameter slots from ``values`` (``{"block.name": value}``
    with every parameter of the plan, derived ones included, as the blocks of a loop of
    this structure built for those values hold them:
    :func:`se3drake.run.simulate.parameter_values`); what :func:`parameter_vector` reads
    from the built blocks, without them.

    Raises:
        ParameterError: a parameter missing, of another shape, or an entry the code holds
            as a constant with another value (another structure).
    """
    out = np.zeros(plan.get("num_parameters", 0))
    for p, where in zip(plan.get("parameters", ()), parameter_names(plan)):
        v = values.get(where)
        if v is None or list(np.shape(v)) != list(p["shape"]):
            raise ParameterError(f"compiled loop: {where} is not given as a parameter of "
                                 f"shape {p['shape']}")
        out[p["offset"]:p["offset"] + len(p["groups"])] = _fit(where, p, v)
    return out


_STRUCTURE = ("(which entries are 0, 1 or not finite, and which are equal, is part of the "
              "loop's structure: build the loop for these values)")


def _fit(where, p, v) -> np.ndarray:
    """The values of ``v``'s groups (``p``: a layout row), after checking that ``v`` has
    the row's structure."""
    flat = np.asarray(v, dtype=float).reshape(-1)
    for j, h in p["constants"].items():
        if float(flat[int(j)]).hex() != h:
            raise ParameterError(
                f"compiled loop: {where}[{j}] = {flat[int(j)]!r} but the code was generated "
                f"with the constant {float.fromhex(h)!r} there {_STRUCTURE}")
    out = np.empty(len(p["groups"]))
    for g, group in enumerate(p["groups"]):
        x = flat[group[0]]
        if structural(x) or any(flat[j] != x for j in group):
            what = "these entries as one parameter" if len(group) > 1 else "this entry"
            raise ParameterError(f"compiled loop: {where}{group} = {flat[group].tolist()}: "
                                 f"the code reads {what} {_STRUCTURE}")
        out[g] = x
    return out


def named_parameters(plan, vector) -> Dict[str, np.ndarray]:
    """{``block.name``: value (float array of its shape)} from a parameter vector."""
    out = {}
    for p in plan.get("parameters", ()):
        a = np.zeros(int(np.prod(p["shape"], dtype=int)))
        for j, h in p["constants"].items():
            a[int(j)] = float.fromhex(h)
        for g, group in enumerate(p["groups"]):
            a[group] = vector[p["offset"] + g]
        out[f"{plan['system_names'][p['block']]}.{p['name']}"] = a.reshape(p["shape"])
    return out


def set_named(plan, vector, values: Mapping[str, Any]) -> np.ndarray:
    """A copy of ``vector`` with the parameters ``values`` ({``block.name``: value}) set."""
    rows = {f"{plan['system_names'][p['block']]}.{p['name']}": p
            for p in plan.get("parameters", ())}
    out = np.array(vector, dtype=float)
    for name, value in values.items():
        p = rows.get(name)
        if p is None:
            raise ParameterError(f"compiled loop: no parameter {name!r} (the loop's are "
                                 f"{', '.join(rows) or 'none'})")
        v = np.asarray(value, dtype=float)
        if list(v.shape) != list(p["shape"]):
            raise ParameterError(f"compiled loop: {name} has shape {p['shape']}, got "
                                 f"{list(v.shape)}")
        out[p["offset"]:p["offset"] + len(p["groups"])] = _fit(name, p, v)
    return out


#: the times at which :func:`agrees_with_reference` compares a loop with its Diagram.
PROBE_TIMES = (0.25, 250.0)


def agrees_with_reference(loop, tol: float = 1e-9) -> bool:
    """Whether a :class:`~se3drake.run.compiled.CompiledLoop` computes what its plain
    Diagram (``loop.reference_diagram``) does: the time derivatives and every compiled
    output, at the default state perturbed (a fixed draw, 5 % of each entry's size
    plus 0.05; the kept blocks' discrete states, such as noise samples, copied) and at
    :data:`PROBE_TIMES`, to ``tol`` (relative to the larger of 1 and the values; NaN
    only where both are NaN).  False also when either raises there.  A loop built
    from a cached trace is checked so (:func:`~se3drake.run.compiled.compile_loop`): a
    number its key left out that is not a run-time parameter shows here."""
    ref, new = loop.reference_diagram, loop.diagram
    rc, nc = ref.CreateDefaultContext(), new.CreateDefaultContext()
    x0 = rc.get_continuous_state_vector().CopyToVector()
    x = x0 + 0.05 * (1.0 + np.abs(x0)) * np.random.default_rng(2026).uniform(-1, 1, x0.size)
    ref_systems = list(ref.GetSystems())
    sctx = loop.system.GetMyContextFromRoot(nc)
    try:
        with np.errstate(all="ignore"):
            for t in PROBE_TIMES:
                rc.SetTime(t)
                rc.SetContinuousState(x)
                nc.SetTime(t)
                loop.set_state_from(rc, nc)     # and the kept blocks' (noise samples)
                a = [ref.EvalTimeDerivatives(rc).CopyToVector()]
                b = [new.EvalTimeDerivatives(nc).CopyToVector()]
                for j, out in enumerate(loop.plan["outputs"]):
                    ks, ps = out["block"]
                    s = ref_systems[ks]
                    a.append(np.asarray(s.get_output_port(ps).Eval(s.GetMyContextFromRoot(rc))))
                    b.append(np.asarray(loop.system.get_output_port(j).Eval(sctx)))
                for u, v in zip(a, b):
                    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
                    if u.shape != v.shape or not np.array_equal(np.isnan(u), np.isnan(v)):
                        return False
                    ok = ~np.isnan(u)
                    scale = np.maximum(1.0, np.maximum(np.abs(u[ok]), np.abs(v[ok])))
                    if np.any(~(np.abs(u[ok] - v[ok]) <= tol * scale)):
                        return False
    except Exception:  # noqa: BLE001 - a probe that cannot run proves nothing
        return False
    return True
