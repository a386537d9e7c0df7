"""Exact gradients of a run's cost with respect to a compiled loop's run-time parameters:
forward sensitivities integrated beside the state by the compiled integrator.

The closed loop is ``dx/dt = f(t, x, theta)`` (the compiled loop's derivatives, theta its
parameter slots, :mod:`se3drake.run.compiled_params`) and the cost

    J(theta) = sum_terms w_k integral_0^T t^(p_k) |y_k(t) - r_k|^2 dt

with y_k entries of the state or of an exposed output ``y(t, x, theta)`` (a
:class:`CostTerm` each).  With S = dx/dtheta (n x P, S(0) = 0: the initial state does
not depend on the gains),

    dS/dt = f_x S + f_theta,
    dJ/dtheta = sum_terms 2 w_k integral_0^T t^(p_k) (y_k - r_k)^T (y_x S + y_theta) dt,

both integrated beside x: :mod:`se3drake.run.sensitivity_c` generates the tangents from
the *same* program as the compiled derivatives (forward mode, one vectorised tangent per
operation) and the augmented step, which the runner of :mod:`se3drake.run.batch_c`
takes after each accepted step.  Drake's ``runge_kutta3`` error control sees x only, so
the steps (and the state, bit for bit) are the nominal run's: the gradient is the exact
derivative of the discrete run for those steps (the step sizes held fixed), which agrees
with the derivative of the continuous-time cost to the integrator's accuracy (the tests:
central differences and Drake's ``AutoDiffXd`` simulation, 1e-6 relative).  J itself is
integrated by the same tableau on the same stages, so it is not a trapezoid rule on the
logged steps: on Figure 5.2's loop over 2 s at its accuracy 1e-4 the two differ by 3e-5
relative, each within 2e-5 of the value at accuracy 1e-10.

Parameters are named ``block.name[i]`` (its flat entry i: one gradient entry) or
``block.name`` (every slot of the parameter, in order: one entry each; one for a scalar),
as :meth:`~se3drake.run.compiled.CompiledLoop.parameters` names them
(:func:`parameter_slots`).  The derivative is with respect to the *slot* an entry
reads: entries of a parameter that
were equal when the loop was traced share one slot (the layout's ``groups``: the thesis's
``M1 = (2, 2, 2)`` is one number of the code), so ``law.M1[0]`` and ``law.M1[2]`` both give
dJ/d(that slot), the derivative for all three entries moved together.  Derived slots
(``translational.law.K1_over_K2``, ``plant.inertia_inv``) are slots of their own: a gain
that also enters a derived slot is chained by the caller (:func:`slot_index`,
:func:`slot_names`, :func:`slot_jacobian`).  Entries held as constants of the code (0,
1, not finite) have no slot: naming one as ``block.name[i]`` is an error (build the loop
with another value); ``block.name`` of a parameter without a slot gives no entry.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional, Sequence, Tuple

import cffi
import numpy as np

from se3drake.run import codegen
from se3drake.run.batch import COMPLETED, FAILED, CompiledIntegrator, Outcome, unsupported
from se3drake.run.batch_c import RUNNER_DECL, runner_source
from se3drake.run.compiled_build import build_library
from se3drake.run.sensitivity_c import AUGMENT_FAILED, augment_source

#: the AdvanceTo boundaries of a run, as the compiled stepper's (the same steps).
CHUNKS = 100


@dataclass(frozen=True)
class CostTerm:
    """J += weight * integral_0^T t**time_power * |y(t) - reference|^2 dt

    ``source``: ``"state"`` (entries of the compiled loop's continuous state) or
    ``"block.port"`` (an output the loop exposes, e.g. ``"tracker.control"``);
    ``indices``: entries of that vector (empty: all); ``reference``: a constant of the
    same length (empty: zeros); ``time_power`` 0 or 1 (1: time-weighted, a smooth
    settling-time term).

    ``receding``: the entries of the same source holding dy/dt (for the position, the
    velocity's state entries), one per index.  Given, the integrand is instead
    ``t**time_power * max(0, (y - r) . dy/dt)**2``: the squared rate at which
    ``|y - r|^2 / 2`` grows, zero while y approaches r.  Regulating to a constant r, a
    response that passes r and swings back (an overshoot) or drifts away pays; a
    monotone approach does not (the smooth overshoot term of ``se3drake tune``; C^1,
    its derivative ``2 max(0, s) ds``)."""
    source: str
    indices: Tuple[int, ...] = ()
    reference: Tuple[float, ...] = ()
    weight: float = 1.0
    time_power: int = 0
    receding: Tuple[int, ...] = ()


@dataclass
class SensitivityResult:
    """A run with its cost and gradient.

    Attributes:
        cost: J.
        gradient: dJ/dtheta, one entry per slot named (the names' order,
            :func:`parameter_slots`).
        final_state: x(T) (the compiled loop's order).
        outcome: the run's :class:`~se3drake.run.batch.Outcome` (``code``, ``t``,
            ``error``, ``steps``, ...); a run that stopped early (``code`` !=
            :data:`~se3drake.run.batch.COMPLETED`) has an infinite cost and NaN
            gradient and sensitivities (a partial integral is not the run's cost).
        steps: integrator steps taken.
        sensitivity: S(T) = dx(T)/dtheta (n x the slots named).
    """
    cost: float
    gradient: np.ndarray
    final_state: np.ndarray
    outcome: Any
    steps: int
    sensitivity: Optional[np.ndarray] = field(default=None)


_NAME = re.compile(r"^(?P<base>.+?)(\[(?P<index>\d+)\])?$")


def slot_names(plan) -> List[str]:
    """The name of each parameter slot of a plan: ``block.name`` for a parameter with
    one slot, else ``block.name[i]`` (i: the first flat entry of the slot's group)."""
    out = [""] * int(plan.get("num_parameters", 0))
    for p in plan.get("parameters", ()):
        base = f"{plan['system_names'][p['block']]}.{p['name']}"
        one = len(p["groups"]) == 1 and int(np.prod(p["shape"], dtype=int)) == 1
        for g, group in enumerate(p["groups"]):
            out[p["offset"] + g] = base if one else f"{base}[{group[0]}]"
    return out


def parameter_slots(plan, name: str) -> List[int]:
    """The slots a parameter name reads (module doc): ``block.name[i]`` the slot of flat
    entry i; ``block.name`` every slot of the parameter, in order (one for a scalar or
    a parameter whose entries share one; none when all its entries are constants of
    the code).

    Raises:
        ValueError: no such parameter, an index out of range, or an entry the code
            holds as a constant.
    """
    rows = {f"{plan['system_names'][p['block']]}.{p['name']}": p
            for p in plan.get("parameters", ())}
    m = _NAME.match(name)
    base, index = (m.group("base"), m.group("index")) if m else (name, None)
    if base not in rows and name in rows:    # a name with brackets of its own
        base, index = name, None            # (a Drake leaf's numeric_parameter[i])
    p = rows.get(base)
    if p is None:
        raise ValueError(f"sensitivities: no parameter {name!r} in the compiled loop (its "
                         f"parameters are {', '.join(rows) or 'none'})")
    if index is None:
        return [p["offset"] + g for g in range(len(p["groups"]))]
    size = int(np.prod(p["shape"], dtype=int))
    i = int(index)
    if i >= size:
        raise ValueError(f"sensitivities: {name}: index {i} out of range (size {size})")
    for g, group in enumerate(p["groups"]):
        if i in group:
            return [p["offset"] + g]
    raise ValueError(f"sensitivities: {name} = {float.fromhex(p['constants'][str(i)])!r} is "
                     "a constant of the generated code (0, 1 or not finite are structure): "
                     "build the loop with another value to differentiate with respect to it")


def slot_index(plan, name: str) -> int:
    """The one slot a parameter name reads (:func:`parameter_slots`).

    Raises:
        ValueError: as :func:`parameter_slots`, or ``block.name`` of a parameter with
            several slots or none.
    """
    slots = parameter_slots(plan, name)
    if len(slots) != 1:
        what = "no slot (its entries are constants of the code)" if not slots \
            else f"{len(slots)} slots"
        raise ValueError(f"sensitivities: {name} has {what}; name one entry, {name}[i]")
    return slots[0]


def slot_jacobian(vector_of: Callable[[np.ndarray], np.ndarray], gains,
                  step: float = 1e-6) -> np.ndarray:
    """d theta / d gains (slots x gains) of a map ``vector_of(gains) -> parameter vector``
    (the caller's: the gains set in a law or a scenario and the loop's slots read back,
    e.g. with :func:`~se3drake.run.compiled_params.set_named`), by central differences
    with the step ``step`` (1 + |gain|): a slot that copies a gain to round-off (~1e-10
    relative for the default step), a derived one (``K1_over_K2``, ``inertia_inv``) to
    ~step^2 more.  The gradient
    with respect to the gains is then ``dJ/dtheta @ slot_jacobian(...)`` over the slots."""
    g = np.asarray(gains, dtype=float).reshape(-1)
    columns = []
    for i in range(g.size):
        h = step * (1.0 + abs(g[i]))
        up, down = g.copy(), g.copy()
        up[i] += h
        down[i] -= h
        columns.append((np.asarray(vector_of(up), dtype=float)
                        - np.asarray(vector_of(down), dtype=float)) / (2 * h))
    return np.stack(columns, axis=1) if columns else np.zeros((0, 0))


def _source_nodes(prog, plan, term: CostTerm) -> List[int]:
    """The program nodes of a cost term's whole source vector."""
    if term.source == "state":
        return [prog._intern[("in", 1 + i)] for i in range(int(plan["num_states"]))]
    out = next((o for o in plan["outputs"] if o["name"] == term.source), None)
    if out is None:
        names = ", ".join(["state"] + [o["name"] for o in plan["outputs"]])
        raise ValueError(f"sensitivities: cost term source {term.source!r} is not the "
                         f"state or an output of the compiled loop ({names}; build the "
                         "loop with the output exposed)")
    roots = {f[0]: f[1] for f in plan["program"]["functions"]}
    return list(roots[out["function"]])


def _term_nodes(prog, plan, term: CostTerm) -> Tuple[List[int], str]:
    """The program nodes of a cost term's vector y, and its label for messages."""
    if not isinstance(term, CostTerm):
        raise TypeError(f"sensitivities: a cost term must be a CostTerm, got {term!r}")
    nodes = all_nodes = _source_nodes(prog, plan, term)
    idx = list(term.indices) if term.indices else list(range(len(nodes)))
    bad = [i for i in idx if not 0 <= int(i) < len(nodes)]
    if bad:
        raise ValueError(f"sensitivities: cost term {term.source!r}: indices {bad} out of "
                         f"range (size {len(nodes)})")
    ref = list(term.reference) if term.reference else [0.0] * len(idx)
    if len(ref) != len(idx) or not all(math.isfinite(float(r)) for r in ref):
        raise ValueError(f"sensitivities: cost term {term.source!r}: the reference must be "
                         f"{len(idx)} finite numbers, got {list(term.reference)}")
    if term.time_power not in (0, 1):
        raise ValueError(f"sensitivities: cost term {term.source!r}: time_power must be 0 or "
                         f"1, got {term.time_power!r}")
    if not math.isfinite(float(term.weight)):
        raise ValueError(f"sensitivities: cost term {term.source!r}: the weight must be "
                         f"finite, got {term.weight!r}")
    if term.receding:
        rate = list(term.receding)
        if len(rate) != len(idx) or not all(0 <= int(i) < len(all_nodes) for i in rate):
            raise ValueError(f"sensitivities: cost term {term.source!r}: receding must be "
                             f"{len(idx)} indices of the same vector (size {len(all_nodes)}),"
                             f" got {list(term.receding)}")
    return [nodes[int(i)] for i in idx], ref


def _rate_nodes(prog, plan, term: CostTerm) -> List[int]:
    """The nodes of a receding term's dy/dt entries (``term.receding``)."""
    nodes = _source_nodes(prog, plan, term)
    return [nodes[int(i)] for i in term.receding]


def cost_node(prog, plan, cost: Sequence[CostTerm]) -> int:
    """Add the cost's integrand L(t, x, theta) = sum w t^p |y - r|^2 to ``prog`` as
    operations; its node id."""
    terms = []
    for term in cost:
        nodes, ref = _term_nodes(prog, plan, term)
        errors = [node if float(r) == 0.0 else
                  prog.operation("add", prog.constant(-float(r)), node)
                  for node, r in zip(nodes, ref)]
        if term.receding:            # max(0, (y - r) . dy/dt)^2
            products = [prog.operation("mul", d, v)
                        for d, v in zip(errors, _rate_nodes(prog, plan, term))]
            dot = products[0] if len(products) == 1 else prog.operation("add", *products)
            grow = prog.operation("fmax", prog.constant(0.0), dot)
            s = prog.operation("mul", grow, grow)
        else:
            squares = [prog.operation("mul", d, d) for d in errors]
            s = squares[0] if len(squares) == 1 else prog.operation("add", *squares)
        factors = [prog.constant(float(term.weight))]
        if term.time_power == 1:
            factors.append(prog._intern[("in", 0)])
        terms.append(prog.operation("mul", *factors, s))
    if not terms:
        return prog.constant(0.0)
    return terms[0] if len(terms) == 1 else prog.operation("add", *terms)


class _AugmentedIntegrator(CompiledIntegrator):
    """The compiled integrator on the augmented library's runner ``run``: no loggers, its
    own ``z`` (the run's parameter values: integrators of one loop may run in threads)
    and a work array of ``work`` doubles (the augmented state after the runner's own)."""

    def __init__(self, loop, simulation, run, work: int):
        super().__init__(loop, simulation, {})
        cast = self.fns._cast.cast
        self._work = np.zeros(work)
        self._z = self.fns.z.copy()
        self._ptr["work"] = cast("double*", self._work.ctypes.data)
        self._ptr["z"] = cast("double*", self._z.ctypes.data)
        self._run = run


class SensitivityIntegrator:
    """Runs of a compiled loop with the cost and its gradient (module doc).

    Args:
        loop: a :class:`~se3drake.run.compiled.CompiledLoop` the compiled integrator runs
            (:func:`~se3drake.run.batch.unsupported` is None), built with the outputs the
            cost reads exposed.
        simulation: the scenario's run settings (runge_kutta3, accuracy, max step, log
            period: the publishes are step limits, so they are kept).
        parameters: the names differentiated with respect to (module doc).
        cost: the :class:`CostTerm` s.
        project_sensitivities: map S by the derivative of the per-step projection
            (the default; False leaves S alone, for measuring what it changes: on the
            two loops of the tests, 3e-5 of the gradient at accuracy 1e-4, 3e-10 at
            1e-9, below the integrator's own error both times).

    An instance runs one run at a time (its C keeps the run's state); threads each take
    their own (they share the library, built once and cached with the loop's).
    :attr:`slots` are the distinct slots differentiated, in the order of the C's
    directions.

    Raises:
        ValueError: a loop the compiled integrator does not run, an unknown parameter or
            cost source, a loop traced before its program was kept (trace it again).
    """

    def __init__(self, loop, simulation, parameters: Sequence[str], cost: Sequence[CostTerm],
                 *, project_sensitivities: bool = True):
        why = unsupported(loop, simulation)
        if why is not None:
            raise ValueError(f"sensitivities: the compiled integrator cannot run this loop "
                             f"({why})")
        plan = loop.plan
        if "program" not in plan:
            raise ValueError("sensitivities: the compiled loop's plan has no program (a trace "
                             "of an older version: delete the cache folder)")
        self.loop, self.plan = loop, plan
        self.parameters = list(parameters)
        self.cost = list(cost)
        named = [k for name in self.parameters for k in parameter_slots(plan, name)]
        self.slots = sorted(set(named))
        self._column = [self.slots.index(k) for k in named]
        n = self.n = int(plan["num_states"])
        prog = codegen.Program.from_nodes(plan["program"]["nodes"], plan["num_inputs"],
                                          plan["num_parameters"])
        spec = [(name, roots, [tuple(g) for g in gds])
                for name, roots, gds in plan["program"]["functions"]]
        L = cost_node(prog, plan, self.cost)
        names = [f[0] for f in spec]
        sizes = [len(f[1]) for f in spec]
        offset = 5 * n + max(sizes + [1])
        aug, extra = augment_source(prog, spec[0][1], L, n, self.slots,
                                    plan["projections"] if project_sensitivities else [],
                                    offset)
        source = (codegen.emit_c(prog, spec) + codegen.emit_c_projections(plan["projections"])
                  + runner_source(names, sizes, n, augment=aug))
        lib = build_library(source)
        if lib is None:
            raise ValueError("sensitivities: no C compiler (set CC): the sensitivities run "
                             "in the compiled integrator only")
        ffi = cffi.FFI()
        ffi.cdef(RUNNER_DECL + "int se3_sens_rhs(const double*, const double*, double*, "
                 "double*);\n")
        self._dl = ffi.dlopen(str(lib))
        self.library = lib
        self._integrator = _AugmentedIntegrator(loop, simulation, self._dl.se3_run,
                                                offset + extra)
        self._aug = slice(offset, offset + n * len(self.slots) + len(self.slots) + 1)
        self._ffi = ffi

    def run(self, x0: np.ndarray, duration: float,
            parameter_vector: Optional[np.ndarray] = None) -> SensitivityResult:
        """Integrate from t = 0, ``x0`` to ``duration`` (the compiled stepper's
        :data:`CHUNKS` boundaries) with the slots ``parameter_vector`` (default: the
        loop's now); the cost, its gradient, the final state and the outcome."""
        ci, plan = self._integrator, self.plan
        first = int(plan["num_inputs"])
        theta = (self.loop.system.parameter_vector() if parameter_vector is None
                 else np.asarray(parameter_vector, dtype=float))
        if theta.shape != (int(plan["num_parameters"]),):
            raise ValueError(f"sensitivities: the parameter vector has shape {theta.shape}, "
                             f"the loop {plan['num_parameters']} slots")
        ci._z[first:] = theta
        ci._work[self._aug] = 0.0
        T = float(duration)
        code = ci.start(np.asarray(x0, dtype=float), [T * k / CHUNKS for k in
                                                       range(1, CHUNKS + 1)])
        outcome = self._outcome(code, theta)
        P, n = len(self.slots), self.n
        a = ci._work[self._aug]
        S, dJ, J = a[:n * P].reshape(n, P), a[n * P:n * P + P], float(a[-1])
        if code != COMPLETED:       # the integral so far is not the run's cost
            J, dJ, S = math.inf, np.full(P, math.nan), np.full((n, P), math.nan)
        return SensitivityResult(cost=J, gradient=dJ[self._column].copy(),
                                 final_state=outcome.x, outcome=outcome, steps=outcome.steps,
                                 sensitivity=S[:, self._column].copy())

    def _outcome(self, code, theta) -> Outcome:
        ci = self._integrator
        if code == FAILED and int(ci._st[10]) == AUGMENT_FAILED:
            out = Outcome(code=FAILED, t=float(ci._st[0]), x=ci._x.copy(),
                          steps=int(ci._st[2]))
            out.error = FloatingPointError(
                f"sensitivities: the tangent of the derivatives or of the cost is not finite "
                f"in the step from t = {out.t:.6g} s")
            return out
        if code == FAILED:      # the failure's message evaluates with the run's values
            fns = ci.fns
            kept = fns.z.copy()
            fns.z[int(self.plan["num_inputs"]):] = theta
            try:
                return ci._outcome(code)
            finally:
                fns.z[:] = kept
        return ci._outcome(code)

    def tangent(self, t: float, x: np.ndarray, S: np.ndarray,
                parameter_vector: Optional[np.ndarray] = None):
        """One evaluation of the generated tangent function (a check of its rules):
        ``(f, L, dS/dt, dL/dtheta)`` at ``t``, ``x`` and the sensitivities ``S`` (n x P, P
        the distinct slots, :attr:`slots`)."""
        plan, ci = self.plan, self._integrator
        P, n = len(self.slots), self.n
        z = ci._z.copy()
        z[0], z[1:1 + n] = t, x
        if parameter_vector is not None:
            z[int(plan["num_inputs"]):] = parameter_vector
        Sa = np.ascontiguousarray(np.asarray(S, dtype=float).reshape(n * P) if P else [0.0])
        y, dy = np.zeros(n + 1), np.zeros(max(1, (n + 1) * P))
        c = self._ffi.cast
        rc = self._dl.se3_sens_rhs(c("double*", z.ctypes.data), c("double*", Sa.ctypes.data),
                                   c("double*", y.ctypes.data), c("double*", dy.ctypes.data))
        if rc:
            raise FloatingPointError("sensitivities: the tangent is not finite")
        d = dy[:(n + 1) * P].reshape(n + 1, P)
        return y[:n], float(y[n]), d[:n], d[n]
