"""Straight-line programs from pydrake symbolic expressions, emitted as C or Python.

pydrake shows an :class:`~pydrake.symbolic.Expression` to Python as a *tree*: a
sub-expression shared a thousand times in C++ is walked a thousand times, and no
node identity is exposed (``hash`` and ``to_string`` walk the tree too).  A
:class:`Program` therefore walks each tree once, dispatching on the function that
``Expression.Unapply()`` returns (about 10x cheaper than ``get_kind()``: see
``shared/notes``), and *hash-conses* every node bottom-up into a table of
operations keyed by ``(op, child ids)``: structurally equal sub-expressions become
one operation (common-subexpression elimination), whatever tree they came from.

A program has numbered inputs ``z[0..n)`` and numbered *parameters* (the numbers of
the blocks that a run sets, not each call: mass, inertia, gains, ...), which the
emitted functions read after the inputs, from ``z[n + k]``; it yields, for a list of
output nodes and *guards*, one straight-line function.  A guard is ``(node, minimum)``: the
function fails with code ``k + 1`` when guard ``k``'s value is not ``>= minimum``
(NaN fails), before anything else is written; it fails with ``-1`` when an output
is not finite.  The same program is emitted as C (:func:`emit_c`, compiled by the
system's C compiler) or as plain Python on floats (:func:`emit_python`, the
fallback without a compiler).

No Drake systems here: :mod:`se3drake.run.compiled` traces a Diagram into a Program.
"""

from __future__ import annotations

import math
import re
import sys

import pydrake.symbolic as sym


_x, _y = sym.Variable("x"), sym.Variable("y")


def _head(e):
    return e.Unapply()[0]


#: Unapply() function -> op name (found by unapplying samples, not by name).
#: the longest list of candidates :meth:`Program._walk` compares a sub-expression with.
_MAX_BUCKET = 64
_CONSTANT = sym.ExpressionKind.Constant
_ZEROS = (float(0.0).hex(), float(-0.0).hex())


def _arg_key(a):
    """An argument of an expression's head, as :meth:`Program._walk` buckets it: a
    constant by its bits (Drake's EqualTo holds 0.0 and -0.0 equal; the program keeps
    them apart), a variable by its id, any other expression, and an if-then-else's
    condition, by its kind (hashing a Formula walks its whole tree: 4 s for one output
    of the priority allocation's if-then-else)."""
    if isinstance(a, sym.Formula):
        return a.get_kind()
    if isinstance(a, sym.Expression):
        k = a.get_kind()
        return float(a.Evaluate()).hex() if k == _CONSTANT else k
    if isinstance(a, sym.Variable):
        return a.get_id()
    return float(a).hex() if isinstance(a, float) else a

_FUNCTIONS = {
    _head(_x + _y + 1.0): "add",
    _head(_x * _y * 2.0): "mul",
    _head(_x / _y): "div",
    _head(sym.pow(_x, _y)): "pow",
    _head(sym.atan2(_x, _y)): "atan2",
    _head(sym.min(_x, _y)): "fmin",
    _head(sym.max(_x, _y)): "fmax",
    _head(sym.if_then_else(_x > _y, _x, _y)): "ite",
}


_UNARY = ("sin", "cos", "tan", "asin", "acos", "atan", "exp", "log", "sqrt", "abs",
          "sinh", "cosh", "tanh", "floor", "ceil")


for _name in _UNARY:
    _FUNCTIONS[_head(getattr(sym, _name)(_x))] = "fabs" if _name == "abs" else _name


_FORMULAS = {
    (_x > _y).Unapply()[0]: "gt", (_x >= _y).Unapply()[0]: "ge",
    (_x < _y).Unapply()[0]: "lt", (_x <= _y).Unapply()[0]: "le",
    (_x == _y).Unapply()[0]: "eq", (_x != _y).Unapply()[0]: "ne",
    sym.logical_and(_x > _y, _y > _x).Unapply()[0]: "and",
    sym.logical_or(_x > _y, _y > _x).Unapply()[0]: "or",
    sym.logical_not(_x > _y).Unapply()[0]: "not",
}


_BINARY_C = {"gt": ">", "ge": ">=", "lt": "<", "le": "<=", "eq": "==", "ne": "!=",
             "and": "&&", "or": "||"}


_BINARY_PY = {"gt": ">", "ge": ">=", "lt": "<", "le": "<=", "eq": "==", "ne": "!=",
              "and": "and", "or": "or"}


#: the heads of a program's leaves (no operation): inputs, parameters, constants.
_LEAVES = ("in", "par", "const")


class ProgramError(ValueError):
    """An expression the generator cannot translate (an unsupported function, or a
    variable that is neither an input nor bound)."""


class Program:
    """A hash-consed table of operations over inputs ``z[0..num_inputs)``.

    Nodes are tuples ``(op, a, b, ...)`` whose arguments are earlier node ids, or
    ``("in", k)`` / ``("par", k)`` / ``("const", hex)``; a node's id is its index in
    :attr:`nodes`, so the table is in topological order.  Parameter ``k`` is read
    from ``z[num_inputs + k]`` (slots after every input, whenever it was added).

    Args:
        variables: the symbolic Variables standing for ``z[0], z[1], ...``.
        resolve: called with a Variable that is not an input and not bound; returns
            the node id it stands for (lazy binding of a block's input variables to
            the upstream block's outputs), or raises.
    """

    def __init__(self, variables=(), resolve=None):
        self.nodes = []
        self._intern = {}
        self._var = {}
        self.num_inputs = 0
        self.num_parameters = 0
        self._resolve = resolve
        self._seen = {}          # (head, argument kinds) -> [(Expression, node id)]
        self._zero = set()       # the nodes with a constant 0.0 or -0.0 in their cone
        for v in variables:
            self.add_input(v)

    # -- building --------------------------------------------------------------------
    def _node(self, key):
        n = self._intern.get(key)
        if n is None:
            n = len(self.nodes)
            self.nodes.append(key)
            self._intern[key] = n
            head = key[0]
            if (key[1] in _ZEROS if head == "const" else
                    head not in _LEAVES and any(c in self._zero for c in key[1:])):
                self._zero.add(n)
        return n

    def add_input(self, variable):
        """A new input slot z[k] for ``variable``; returns its node id."""
        n = self._node(("in", self.num_inputs))
        self.num_inputs += 1
        self._var[variable.get_id()] = n
        return n

    def add_parameter(self, variable):
        """A new parameter slot (``z[num_inputs + k]``) for ``variable``; returns its
        node id."""
        n = self._node(("par", self.num_parameters))
        self.num_parameters += 1
        self._var[variable.get_id()] = n
        return n

    @classmethod
    def from_nodes(cls, nodes, num_inputs, num_parameters):
        """The program of a node table (:attr:`nodes`, e.g. as a plan keeps it in JSON:
        lists for tuples), to add operations to (:meth:`operation`) and emit again."""
        prog = cls()
        for node in nodes:
            prog._node(tuple(node))
        prog.num_inputs, prog.num_parameters = int(num_inputs), int(num_parameters)
        return prog

    def operation(self, op, *args):
        """Node id of ``(op, *args)`` (arguments: node ids), hash-consed."""
        return self._node((op,) + tuple(int(a) for a in args))

    def bind(self, variable, node):
        """Let ``variable`` stand for an existing node."""
        self._var[variable.get_id()] = node

    def constant(self, value):
        return self._node(("const", float(value).hex()))

    def add(self, expression):
        """Node id of an Expression (or a float), walking its tree once."""
        if isinstance(expression, sym.Variable):
            return self._variable(expression)
        if not isinstance(expression, sym.Expression):
            return self.constant(float(expression))
        limit = sys.getrecursionlimit()
        sys.setrecursionlimit(max(limit, 20000))
        try:
            return self._walk(expression)
        finally:
            sys.setrecursionlimit(limit)

    def _variable(self, v):
        n = self._var.get(v.get_id())
        if n is None:
            if self._resolve is None:
                raise ProgramError(f"variable {v.get_name()} is not an input of the program")
            n = self._resolve(v)
            self._var[v.get_id()] = n
        return n

    def _walk(self, e):
        f, args = e.Unapply()
        # A shared sub-expression (the blocks reuse their intermediate results) is
        # walked once: pydrake gives no identity or hash of an Expression, so candidates
        # are looked up by the node's head and its arguments (:func:`_arg_key`), and
        # confirmed with Drake's EqualTo (structural; a shared cell compares at once).
        # Structurally equal expressions get the same node id from the interning in
        # _node anyway, so the program is the same with or without this shortcut, only
        # built faster.  Exactly the same: EqualTo compares constants with ==, which
        # holds 0.0 and -0.0 equal while the program keeps them apart, so an expression
        # with a zero constant anywhere in it is never a candidate (any other constant
        # equal by == has the same bits).  A long bucket is not scanned (bounded cost).
        key = (f, tuple(_arg_key(a) for a in args))
        bucket = self._seen.get(key)
        if bucket is None:
            bucket = self._seen[key] = []
        elif len(bucket) <= _MAX_BUCKET:
            for prev, n in bucket:
                if prev.EqualTo(e):
                    return n
        n = self._walk_new(e, f, args)
        if len(bucket) <= _MAX_BUCKET and n not in self._zero:
            bucket.append((e, n))
        return n

    def _walk_new(self, e, f, args):
        op = _FUNCTIONS.get(f)
        if op is None:
            if f is sym.Expression:
                a = args[0]
                return self._variable(a) if isinstance(a, sym.Variable) else self.constant(a)
            raise ProgramError(f"unsupported expression {f!r} in {e.to_string()[:200]}")
        if op in ("add", "mul"):
            c, terms = float(args[0]), args[1:]
            ids = [self._walk(t) for t in terms]
            unit = 0.0 if op == "add" else 1.0
            if c != unit or not ids:
                ids.insert(0, self.constant(c))
            return ids[0] if len(ids) == 1 else self._node((op,) + tuple(ids))
        if op == "ite":
            return self._node(("ite", self._formula(args[0]), self._walk(args[1]),
                               self._walk(args[2])))
        return self._node((op,) + tuple(self._walk(a) for a in args))

    def _formula(self, F):
        if F.EqualTo(sym.Formula.True_()):
            return self.constant(1.0)
        if F.EqualTo(sym.Formula.False_()):
            return self.constant(0.0)
        f, args = F.Unapply()
        op = _FORMULAS.get(f)
        if op is None:
            raise ProgramError(f"unsupported formula {F.to_string()[:200]}")
        if op in ("and", "or", "not"):
            ids = [self._formula(a) for a in args]
            if op == "not":
                return self._node(("not", ids[0]))
            n = ids[0]
            for m in ids[1:]:
                n = self._node((op, n, m))
            return n
        return self._node((op, self._walk(args[0]), self._walk(args[1])))

    # -- queries ---------------------------------------------------------------------
    def cone(self, roots):
        """The ids of every node ``roots`` depend on, sorted (topological order)."""
        seen, stack = set(), list(roots)
        while stack:
            n = stack.pop()
            if n in seen:
                continue
            seen.add(n)
            node = self.nodes[n]
            if node[0] not in _LEAVES:
                stack.extend(node[1:])
        return sorted(seen)

    def inputs_of(self, roots):
        """Sorted input slots ``k`` that ``roots`` depend on."""
        return sorted(self.nodes[n][1] for n in self.cone(roots) if self.nodes[n][0] == "in")

    def num_operations(self, roots=None):
        ids = range(len(self.nodes)) if roots is None else self.cone(roots)
        return sum(1 for n in ids if self.nodes[n][0] not in _LEAVES)


# -- emission -------------------------------------------------------------------------

def _c_const(h):
    v = float.fromhex(h)
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return f"({v!r})"


def _py_const(h):
    v = float.fromhex(h)
    if math.isnan(v) or math.isinf(v):
        return f"float({str(v)!r})"
    return repr(v)


def _pow_c(a, b, nodes, name):
    node = nodes[b]
    if node[0] == "const":
        p = float.fromhex(node[1])
        if p == 2.0:
            return f"{a} * {a}"
        if p == 3.0:
            return f"{a} * {a} * {a}"
        if p == -1.0:
            return f"1.0 / {a}"
        if p == 0.5:
            return f"sqrt({a})"
    return f"pow({a}, {name(b)})"


#: per language: n-ary joiners, templates (a, b, c: operand texts), boolean coercion.
_SYNTAX = {
    "c": {"ite": "({a} != 0.0) ? {b} : {c}", "not": "(double)!({a} != 0.0)",
          "logic": "(double)(({a} != 0.0) {op} ({b} != 0.0))", "compare": "(double)({a} {op} {b})",
          "ops": _BINARY_C},
    "py": {"ite": "({b} if {a} else {c})", "not": "float(not {a})",
           "logic": "float(bool({a}) {op} bool({b}))", "compare": "float({a} {op} {b})",
           "ops": _BINARY_PY},
}


def _expr(node, name, nodes, lang):
    """The right-hand side of one operation in C (``lang="c"``) or Python (``"py"``)."""
    op, args = node[0], node[1:]
    a = [name(i) for i in args]
    syn = _SYNTAX[lang]
    if op == "add":
        return " + ".join(a)
    if op == "mul":
        return " * ".join(a)
    if op == "div":
        return f"{a[0]} / {a[1]}"
    if op == "pow":
        return _pow_c(a[0], args[1], nodes, name) if lang == "c" else f"_pow({a[0]}, {a[1]})"
    if op in ("atan2", "fmin", "fmax"):
        return f"{op}({a[0]}, {a[1]})"
    if op == "ite":
        return syn["ite"].format(a=a[0], b=a[1], c=a[2])
    if op == "not":
        return syn["not"].format(a=a[0])
    if op in ("and", "or"):
        return syn["logic"].format(a=a[0], b=a[1], op=syn["ops"][op])
    if op in syn["ops"]:
        return syn["compare"].format(a=a[0], b=a[1], op=syn["ops"][op])
    return f"{op}({a[0]})"


def c_operand(program, i) -> str:
    """How the C of :func:`emit_c` names node ``i``: ``z[k]``, a constant or ``tK``."""
    node = program.nodes[i]
    if node[0] == "in":
        return f"z[{node[1]}]"
    if node[0] == "par":
        return f"z[{program.num_inputs + node[1]}]"
    if node[0] == "const":
        return _c_const(node[1])
    return f"t{i}"


def c_assignment(program, i) -> str:
    """The C line of :func:`emit_c` computing operation ``i`` (``const double tI = ...;``)."""
    return _LINES["c"]["assign"].format(
        i=i, e=_expr(program.nodes[i], lambda j: c_operand(program, j), program.nodes, "c"))


def _plan(program, outputs, guards):
    """(guard nodes' cone, the rest of the outputs' cone) in topological order."""
    gcone = program.cone([g for g, _ in guards])
    gset = set(gcone)
    rest = [n for n in program.cone(outputs) if n not in gset]
    return gcone, rest


#: per language: constants, and the lines of an assignment, a guard and an output write.
_LINES = {
    "c": {"const": _c_const, "assign": "  const double t{i} = {e};",
          "guard": ["  if (!({v} >= {m})) {{ g[0] = {v}; return {k}; }}"],
          "out": "  y[{k}] = {v};"},
    "py": {"const": _py_const, "assign": "        t{i} = {e}",
           "guard": ["        if not ({v} >= {m}):", "            g[0] = {v}",
                     "            return {k}"],
           "out": "        y[{k}] = {v}"},
}


def _statements(program, outputs, guards, lang):
    """The body of one generated function: the guards' cone, the guard checks, the
    rest of the outputs' cone, the output writes."""
    nodes, syn = program.nodes, _LINES[lang]
    first_parameter = program.num_inputs

    def name(i):
        node = nodes[i]
        if node[0] == "in":
            return f"z[{node[1]}]"
        if node[0] == "par":
            return f"z[{first_parameter + node[1]}]"
        if node[0] == "const":
            return syn["const"](node[1])
        return f"t{i}"

    gcone, rest = _plan(program, outputs, guards)
    body = []
    for seq, check in ((gcone, True), (rest, False)):
        body += [syn["assign"].format(i=i, e=_expr(nodes[i], name, nodes, lang))
                 for i in seq if nodes[i][0] not in _LEAVES]
        if check:
            for k, (gnode, minimum) in enumerate(guards):
                v, m = name(gnode), syn["const"](float(minimum).hex())
                body += [t.format(v=v, m=m, k=k + 1) for t in syn["guard"]]
    return body + [syn["out"].format(k=k, v=name(o)) for k, o in enumerate(outputs)]


def emit_c(program, functions):
    """C source of ``int NAME(const double* z, double* y, double* g)`` for each
    ``(NAME, output node ids, guards)``; guards are ``(node, minimum)``.

    Returns 0, ``k + 1`` when guard k failed (its value written to ``g[0]``), or -1
    when an output is not finite (its index written to ``g[0]``)."""
    out = ["/* generated by se3drake.run.codegen: do not edit */", "#include <math.h>", ""]
    for fname, outputs, guards in functions:
        out.append(f"int {fname}(const double* z, double* y, double* g) {{")
        out += _statements(program, outputs, guards, "c")
        if outputs:
            out.append(f"  for (int k = 0; k < {len(outputs)}; ++k) "
                       "if (!isfinite(y[k])) { g[0] = k; return -1; }")
        out += ["  return 0;", "}", ""]
    return "\n".join(out)


def select_c(source: str, names) -> str:
    """The C of :func:`emit_c` (and whatever follows it: the projections) with only the
    functions ``names``, in that order: the same text for each function, so a library of
    some of a program's functions computes what the library of all of them does.

    Raises:
        ProgramError: a name that is not a function of ``source``."""
    head, blocks, pending, current, last = [], {}, [], None, None
    for line in source.split("\n"):
        if current is not None:
            blocks[current].append(line)
            if line == "}":
                current = None
            continue
        m = _FUNCTION_LINE.match(line)
        if m is None:
            (pending if blocks else head).append(line)
            continue
        if last is not None:               # the blank line after a function is its own
            blocks[last] += pending
            pending = []
        current = last = m.group(1)
        blocks[current] = [line]
    tail = pending
    missing = [n for n in names if n not in blocks]
    if missing:
        raise ProgramError(f"no generated function {', '.join(missing)}")
    return "\n".join(head + [line for n in names for line in blocks[n]] + tail)


_FUNCTION_LINE = re.compile(r"^int (\w+)\(const double\* z, double\* y, double\* g\) \{$")


#: so3_project(x, offsets...) and the quaternion normalisation used after each step.
C_PROJECTIONS = r"""
/* The nearest rotation to a 3x3 matrix (row-major, in place): Newton's iteration for
   the polar factor, X <- (X + X^-T) / 2 (Higham 1986), which agrees with the SVD's
   U V^T to round-off for the near-orthogonal matrices left by one integrator step. */
void se3_project_so3(double* R) {
  for (int it = 0; it < 30; ++it) {
    const double a = R[0], b = R[1], c = R[2], d = R[3], e = R[4], f = R[5],
                 g = R[6], h = R[7], i = R[8];
    const double A = e * i - f * h, B = -(d * i - f * g), C = d * h - e * g;
    const double det = a * A + b * B + c * C;
    if (!(fabs(det) > 1e-300)) return;
    /* X^-T = cofactor(X) / det */
    const double cof[9] = {A, B, C,
                           -(b * i - c * h), a * i - c * g, -(a * h - b * g),
                           b * f - c * e, -(a * f - c * d), a * e - b * d};
    double delta = 0.0;
    for (int k = 0; k < 9; ++k) {
      const double next = 0.5 * (R[k] + cof[k] / det);
      delta = fmax(delta, fabs(next - R[k]));
      R[k] = next;
    }
    if (delta < 1e-15) return;
  }
}

void se3_project_unit_quaternion(double* q) {
  const double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (int k = 0; k < 4; ++k) q[k] /= n;
}
"""


def emit_c_projections(projections):
    """C of ``void project(double* x)``: the listed manifold projections in place,
    ``projections`` = [(offset, "so3" | "unit_quaternion"), ...]."""
    lines = [C_PROJECTIONS, "void project(double* x) {"]
    for offset, kind in projections:
        lines.append(f"  se3_project_{kind}(x + {int(offset)});")
    lines.append("}")
    return "\n".join(lines) + "\n"


_PY_PRELUDE = '''\
from math import (sin, cos, tan, asin, acos, atan, exp, log, sqrt, fabs, sinh, cosh,
                  tanh, floor, ceil, atan2, isfinite)
fmin, fmax = min, max


def _pow(a, b):
    return a ** b

'''


def emit_python(program, functions):
    """Python source of ``NAME(z, y, g) -> int`` with the contract of :func:`emit_c`,
    on floats (``math``); a math domain error counts as a non-finite output."""
    out = ["# generated by se3drake.run.codegen: do not edit", _PY_PRELUDE]
    for fname, outputs, guards in functions:
        out += [f"def {fname}(z, y, g):", "    try:"]
        out += _statements(program, outputs, guards, "py") or ["        pass"]
        out += ["    except (ArithmeticError, ValueError):",
                "        g[0] = float('nan')",
                "        return -1",
                f"    for k in range({len(outputs)}):",
                "        if not isfinite(y[k]):",
                "            g[0] = k",
                "            return -1",
                "    return 0", ""]
    return "\n".join(out)


PY_PROJECTIONS = '''
def project(x):
    import numpy as _np
    for offset, kind in PROJECTIONS:
        if kind == "so3":
            R = _np.array(x[offset:offset + 9]).reshape(3, 3)
            for _ in range(30):
                nxt = 0.5 * (R + _np.linalg.inv(R).T)
                done = _np.max(_np.abs(nxt - R)) < 1e-15
                R = nxt
                if done:
                    break
            x[offset:offset + 9] = R.reshape(9)
        else:
            q = _np.array(x[offset:offset + 4])
            x[offset:offset + 4] = q / _np.sqrt(q @ q)
'''


def emit_python_projections(projections):
    return f"PROJECTIONS = {list(map(tuple, projections))!r}\n" + PY_PROJECTIONS
