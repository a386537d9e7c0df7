"""The C of forward sensitivities: the tangent (JVP) of a compiled loop's straight-line
program, generated from the *same* program as its derivatives, and the augmented step
the compiled integrator takes beside the state (:mod:`se3drake.run.sensitivity` drives it).

**Forward mode on the program.**  A traced loop is a hash-consed table of operations
(:class:`~se3drake.run.codegen.Program`, kept in the plan as ``plan["program"]``).  For
directions ``theta_1..theta_P`` (the chosen parameter slots), every operation
``v = op(a, b, ...)`` gets the tangent ``dv = sum_k (d op / d a_k) da_k``: the partial
derivatives are computed once beside the value, then the tangents in one straight-line
sweep per direction (scalars, in the program's order): the chain rule through the
diagram is the program's own node order, so no symbolic Jacobian is ever formed (Drake's would rebuild the trees:
``shared/notes``).  Seeds: the state input ``x_i`` carries the row ``S[i, :]`` of the
sensitivity matrix S = dx/dtheta, the chosen parameter slot ``k`` the unit vector e_j, and
everything else (time, constants, the other parameters) is passive: operations whose
arguments are all passive have no tangent code at all.  The rules, per operation
(``t`` its value): add ``sum da``; mul ``sum_k (prod_{l != k} a_l) da_k`` (no division);
div ``(da - t db) / b``; pow ``b a^(b-1) da + t log(a) db`` (a constant exponent 2, 3,
-1, 1/2 as the value's C has it); atan2(y, x) ``(x dy - y dx) / (x^2 + y^2)``; the unary
functions their derivative (sqrt ``da / 2t``, tanh ``(1 - t^2) da``, ...); comparisons,
logic, floor and ceil have zero tangent.

*Non-differentiable points* take the derivative of the branch the value takes, as
Drake's ``AutoDiffXd`` does: ``ite(c, a, b)`` the tangent of the branch taken; ``fmin(a,
b)`` that of ``b`` when ``b < a``, else of ``a`` (``std::min``'s choice, also at a tie),
``fmax`` that of ``b`` when ``a < b``; ``fabs`` ``-da`` for ``a < 0``, else ``+da`` (pydrake's
``min``, ``max`` and ``abs`` of AutoDiffXd at a tie and at 0 do the same).  One departure:
a derivative that is infinite (sqrt at 0, asin at 1, ...) times a zero tangent is zero
here, where AutoDiffXd gives NaN (the value does not depend on the directions there).

**The augmented step.**  The runner of :mod:`se3drake.run.batch_c` is reused through its
hooks (``SE3_AUG_*``): the state and its error control are untouched, so the steps are
the nominal run's, bit for bit; after each *accepted* step the augmented state
``a = (S, dJ/dtheta, J)`` is advanced by the same Kutta tableau on the stage states the
step used (saved by ``SE3_AUG_SAVE``), with the stage derivatives

    dS/dt = f_x S + f_theta,    dJ/dt = L,    d(dJ/dtheta)/dt = L_x S + L_theta,

``L = sum_terms w t^p |y - r|^2`` (the cost's integrand, added to the program as
operations, so its tangent ``2 w t^p (y - r)^T (y_x S + y_theta)`` comes from the same
rules).  After the per-step projection of x (the attitude back on SO(3) or the unit
sphere) S is mapped by the projection's derivative at the projected point:
``dR -> R skew(R^T dR)`` (the derivative of the polar factor at an orthogonal R) and
``dq -> (I - q q^T) dq``, so S stays in the tangent space as the projected x stays on
the manifold.
"""

from __future__ import annotations

from typing import List, Sequence, Tuple

from se3drake.run import codegen

#: the index written as the failed function of an augmented step whose tangent is not
#: finite (``st[10]``; the loop's own functions are 0, 1, ...).
AUGMENT_FAILED = -1

#: operations with a value but no tangent (booleans, integer-valued functions).
_PASSIVE = frozenset({"gt", "ge", "lt", "le", "eq", "ne", "and", "or", "not", "floor",
                      "ceil"})

#: d op(a) / da as C, from the operand ``a`` and the value ``t``.
_UNARY_DERIVATIVE = {
    "sin": "cos({a})", "cos": "-sin({a})", "tan": "1.0 + {t} * {t}",
    "asin": "1.0 / sqrt(1.0 - {a} * {a})", "acos": "-1.0 / sqrt(1.0 - {a} * {a})",
    "atan": "1.0 / (1.0 + {a} * {a})", "exp": "{t}", "log": "1.0 / {a}",
    "sqrt": "0.5 / {t}", "fabs": "({a} < 0.0 ? -1.0 : 1.0)", "sinh": "cosh({a})",
    "cosh": "sinh({a})", "tanh": "1.0 - {t} * {t}",
}


#: the unary functions whose derivative is infinite somewhere (sqrt at 0, ...).
_UNBOUNDED = frozenset({"sqrt", "asin", "acos", "log"})


class Tangents:
    """Which nodes of ``program`` carry a tangent, and the C naming them.

    Args:
        program: the loop's program.
        num_states: n; inputs ``z[1..n]`` are the state (``z[0]`` is time).
        slots: the chosen parameter slots, in direction order.
    """

    def __init__(self, program, num_states: int, slots: Sequence[int]):
        self.program = program
        self.n = int(num_states)
        self.direction = {int(k): j for j, k in enumerate(slots)}
        self.P = len(slots)
        self.active = set()
        #: operations with tangent code.
        self.operations = 0

    def seed(self, i) -> bool:
        """Mark node ``i`` active if it is (nodes in topological order); True if so."""
        node = self.program.nodes[i]
        op = node[0]
        if op == "in":
            on = 1 <= node[1] <= self.n
        elif op == "par":
            on = node[1] in self.direction
        elif op == "const" or op in _PASSIVE:
            on = False
        else:
            args = node[2:] if op == "ite" else node[1:]
            on = any(a in self.active for a in args)
            self.operations += on
        if on:
            self.active.add(i)
        return on

    def ref(self, i) -> str:
        """C of active node ``i``'s tangent in direction ``j`` (inside the sweep)."""
        node = self.program.nodes[i]
        if node[0] == "in":
            return f"S[{(node[1] - 1) * self.P} + j]"
        if node[0] == "par":
            return f"(j == {self.direction[node[1]]} ? 1.0 : 0.0)"
        return f"d{i}"


def _rule(tg: Tangents, i) -> Tuple[List[str], str]:
    """Operation ``i``'s rule (module doc): the C of its coefficients (computed once,
    beside the value) and of its tangent in direction ``j`` (the sweep)."""
    prog = tg.program
    node = prog.nodes[i]
    op, args = node[0], node[1:]
    name = lambda k: codegen.c_operand(prog, k)  # noqa: E731
    t = name(i)
    terms: List[Tuple[str, int]] = []         # (coefficient C or "", argument node)
    guarded = False
    if op == "add":
        terms = [("", k) for k in args if k in tg.active]
    elif op == "mul":
        for pos, k in enumerate(args):
            if k in tg.active:
                others = [name(m) for q, m in enumerate(args) if q != pos]
                terms.append((" * ".join(others) or "1.0", k))
    elif op == "div":
        a, b = args
        terms = [(f"1.0 / {name(b)}", a), (f"-{t} / {name(b)}", b)]
    elif op == "pow":
        a, b = args
        bn = prog.nodes[b]
        p = float.fromhex(bn[1]) if bn[0] == "const" else None
        coef = {2.0: f"2.0 * {name(a)}", 3.0: f"3.0 * {name(a)} * {name(a)}",
                -1.0: f"-{t} * {t}", 0.5: f"0.5 / {t}"}.get(p) if p is not None else None
        terms = [(coef or f"{name(b)} * pow({name(a)}, {name(b)} - 1.0)", a),
                 (f"{t} * log({name(a)})", b)]
        guarded = p not in (2.0, 3.0, -1.0) and not (p is not None and p >= 1.0)
    elif op == "atan2":
        y, x = args
        den = f"({name(x)} * {name(x)} + {name(y)} * {name(y)})"
        terms = [(f"{name(x)} / {den}", y), (f"-{name(y)} / {den}", x)]
    elif op in ("fmin", "fmax", "ite"):
        if op == "ite":
            cond, a, b = f"({name(args[0])} != 0.0)", args[1], args[2]
        else:
            a, b = args
            cond = f"!({name(b)} {'<' if op == 'fmin' else '>'} {name(a)})"
        da = tg.ref(a) if a in tg.active else "0.0"
        db = tg.ref(b) if b in tg.active else "0.0"
        return [f"  const int b{i} = {cond};"], f"b{i} ? {da} : {db}"
    elif op in _UNARY_DERIVATIVE:
        terms = [(_UNARY_DERIVATIVE[op].format(a=name(args[0]), t=t), args[0])]
        guarded = op in _UNBOUNDED
    else:
        raise codegen.ProgramError(f"sensitivities: no tangent rule for operation {op!r}")
    terms = [(c, k) for c, k in terms if k in tg.active]
    coefs = [f"  const double c{i}_{q} = {c};" for q, (c, _) in enumerate(terms) if c]
    parts = []
    for q, (c, k) in enumerate(terms):
        d = tg.ref(k)
        term = f"c{i}_{q} * {d}" if c else d
        if guarded:      # an infinite derivative times a zero tangent is zero
            term = f"({d} != 0.0 ? {term} : 0.0)"
        parts.append(term)
    return coefs, " + ".join(parts) or "0.0"


def emit_tangent_function(program, outputs: Sequence[int], num_states: int,
                          slots: Sequence[int], fname: str = "se3_sens_rhs") -> str:
    """C of ``int fname(const double* z, const double* S, double* y, double* dy)``: the
    values of ``outputs`` into ``y`` and their tangents into ``dy`` (row k: ``dy[k P ..
    k P + P)``) for the state tangents ``S`` (n x P, row-major) and the unit tangents of
    ``slots``.  The values and each rule's coefficients are computed once, then one
    straight-line sweep of scalar tangents per direction.  Returns 0, or -1 when a value
    or a tangent is not finite."""
    tg = Tangents(program, num_states, slots)
    P = tg.P
    lines = [f"int {fname}(const double* z, const double* S, double* y, double* dy) {{"]
    sweep = []
    for i in program.cone(list(outputs)):
        node = program.nodes[i]
        if node[0] not in codegen._LEAVES:
            lines.append(codegen.c_assignment(program, i))
        if tg.seed(i) and node[0] not in codegen._LEAVES:
            coefs, tangent = _rule(tg, i)
            lines += coefs
            sweep.append(f"    const double d{i} = {tangent};")
    for k, o in enumerate(outputs):
        lines.append(f"  y[{k}] = {codegen.c_operand(program, o)};")
        sweep.append(f"    dy[{k * P} + j] = {tg.ref(o) if o in tg.active else '0.0'};")
    lines += ["  for (int j = 0; j < SE3_P; ++j) {"] + sweep + ["  }"]
    lines += [f"  for (int k = 0; k < {len(outputs)}; ++k) if (!isfinite(y[k])) return -1;",
              f"  for (int k = 0; k < {len(outputs) * P}; ++k) if (!isfinite(dy[k])) return -1;",
              "  return 0;", "}", ""]
    return f"#define SE3_P {P}\n" + "\n".join(lines)


_PROJECT_SO3 = r"""
/* S's rows of R (9 rows from r0) mapped by the polar factor's derivative at the
   orthogonal R: dR -> R skew(R^T dR), for each direction */
static void se3_aug_project_so3(const double* R, double* S, int r0) {
  for (int j = 0; j < SE3_P; ++j) {
    double E[9], A[9];
    for (int k = 0; k < 9; ++k) E[k] = S[(r0 + k) * SE3_P + j];
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c)
        A[3 * r + c] = R[r] * E[c] + R[3 + r] * E[3 + c] + R[6 + r] * E[6 + c];
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        double v = 0.0;
        for (int m = 0; m < 3; ++m) v += R[3 * r + m] * 0.5 * (A[3 * m + c] - A[3 * c + m]);
        S[(r0 + 3 * r + c) * SE3_P + j] = v;
      }
  }
}

/* dq -> (I - q q^T) dq at the unit q */
static void se3_aug_project_unit_quaternion(const double* q, double* S, int r0) {
  for (int j = 0; j < SE3_P; ++j) {
    double s = 0.0;
    for (int k = 0; k < 4; ++k) s += q[k] * S[(r0 + k) * SE3_P + j];
    for (int k = 0; k < 4; ++k) S[(r0 + k) * SE3_P + j] -= s * q[k];
  }
}
"""


_STEP = r"""
/* the augmented state a = (S, dJ/dtheta, J) and its stage buffers, after the runner's
   own work (5 n + the largest function's outputs) */
#define SE3_NA (SE3_N * SE3_P + SE3_P + 1)
#define SE3_AUG(k) (work + SE3_AUG_OFFSET + (k) * SE3_NA)

/* k = (dS/dt, dL/dtheta, L) at (t, x, a) */
static int se3_aug_rhs(double* z, double t, const double* x, const double* a, double* k,
                       double* y) {
  z[0] = t;
  memcpy(z + 1, x, sizeof(double) * SE3_N);
  const int rc = se3_sens_rhs(z, a, y, k);
  k[SE3_NA - 1] = y[SE3_N];
  return rc;
}

/* one accepted step of the augmented state with the state's tableau and stage states:
   x0 (from t0), xm (t0 + h/2), xe (t0 + h) */
static int se3_aug_step(double* work, double* z, double t0, double h, const double* x0) {
  double* a = SE3_AUG(0);
  double* as = SE3_AUG(1);
  double* k0 = SE3_AUG(2);
  double* k1 = SE3_AUG(3);
  double* k2 = SE3_AUG(4);
  double* xm = SE3_AUG(5);
  double* xe = xm + SE3_N;
  double* y = xe + SE3_N;
  if (se3_aug_rhs(z, t0, x0, a, k0, y)) return -1;
  const double ha = h / 2;
  for (int i = 0; i < SE3_NA; ++i) as[i] = a[i] + k0[i] * ha;
  if (se3_aug_rhs(z, t0 + h / 2, xm, as, k1, y)) return -1;
  const double mh = -h, h2 = 2 * h;
  for (int i = 0; i < SE3_NA; ++i) as[i] = a[i] + (k0[i] * mh + k1[i] * h2);
  if (se3_aug_rhs(z, t0 + h, xe, as, k2, y)) return -1;
  const double h6 = h / 6.0, h46 = 4 * h6;
  for (int i = 0; i < SE3_NA; ++i) a[i] += k0[i] * h6 + k1[i] * h46 + k2[i] * h6;
  return 0;
}

#define SE3_AUG_SAVE(stage, xx) \
  memcpy(SE3_AUG(5) + ((stage) - 1) * SE3_N, (xx), sizeof(double) * SE3_N)
#define SE3_AUG_STEP(tt0, hh, xx0) do { \
    if (se3_aug_step(work, z, (tt0), (hh), (xx0))) SE3_FAIL(SE3_AUG_FAILED, -1, (tt0), (xx0)); \
  } while (0)
"""


def augment_source(program, derivative_nodes: Sequence[int], cost_node: int,
                   num_states: int, slots: Sequence[int], projections, work_offset: int
                   ) -> Tuple[str, int]:
    """The C defining the runner's hooks for an augmented run (module doc): the tangent
    function of (f, L), the projection's derivative and the accepted step.  Returns
    (source, doubles of work after ``work_offset`` the augmented run needs)."""
    n = int(num_states)
    tangent = emit_tangent_function(program, list(derivative_nodes) + [cost_node],
                                           n, slots)
    proj = [f"se3_aug_project_{kind}(xx + {int(off)}, SE3_AUG(0), {int(off)});"
            for off, kind in projections]
    na = n * len(slots) + len(slots) + 1
    src = "\n".join([
        "/* ---- se3drake.run.sensitivity_c: the augmented run ---- */",
        f"#define SE3_N {n}", f"#define SE3_AUG_OFFSET {int(work_offset)}",
        f"#define SE3_AUG_FAILED {AUGMENT_FAILED}",
        tangent, _PROJECT_SO3, _STEP,
        "#define SE3_AUG_PROJECT(xx) do { " + " ".join(proj) + " } while (0)", ""])
    return src, 5 * na + 3 * n + 1
