"""Path specifications for path following (thesis Chapter 3, Definitions 3.1.1-3.1.3).

A path specification is a pair ``h1(x), h2(x)`` whose common zero set
``C = {h1 = h2 = 0}`` is a closed (Jordan) curve on which ``dh1, dh2`` are
independent; a speed profile ``alpha(x)`` (its sign picks the direction of
travel along ``mu = (dh1 x dh2)/|dh1 x dh2|``) and a yaw profile ``beta(x)``.
All four are plain Python callables written with numpy operations, so they work
on floats, ``AutoDiffXd`` and ``pydrake.symbolic.Expression`` alike.

Each :class:`PathSpec` also takes ``sample(s)``, ``s`` in [0, 1), a rough
parametrisation of C; the points are projected onto C (Gauss-Newton on
(h1, h2)) and used to check regularity and to evaluate the bound of
Proposition 3.2.2 / Remark 3.2.1 (:func:`acceleration_bound`).

Derivatives are exact: the callables are traced once into symbolic
expressions (:mod:`pydrake.symbolic`) and compiled into straight-line Python
by :func:`compile_expressions`.
"""

from __future__ import annotations

import ast
import math
from typing import Callable

import numpy as np
from pydrake import symbolic as sym

from se3drake.core.errors import InputError
from se3drake.core.geometry import STANDARD_GRAVITY
from se3drake.core.scalar import symbolic_arithmetic


__all__ = ["PathSpec", "horizontal_circle", "tilted_circle", "ellipse", "compile_expressions",
           "acceleration_bound", "constant", "expression_profile", "ProfileExpressionError"]


# --------------------------------------------------------------------------
# A tiny code generator over pydrake.symbolic Expression trees
# --------------------------------------------------------------------------
class _Key:
    __slots__ = ("e", "h")

    def __init__(self, e):
        self.e, self.h = e, hash(e.to_string())

    def __hash__(self):
        return self.h

    def __eq__(self, other):
        return self.e.EqualTo(other.e)


_UNARY = {"Sin": "sin", "Cos": "cos", "Tan": "tan", "Asin": "asin", "Acos": "acos",
          "Atan": "atan", "Exp": "exp", "Log": "log", "Sqrt": "sqrt", "Abs": "fabs",
          "Sinh": "sinh", "Cosh": "cosh", "Tanh": "tanh"}


_NUMPY = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos,
          "atan": np.arctan, "exp": np.exp, "log": np.log, "sqrt": np.sqrt, "fabs": np.abs,
          "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "atan2": np.arctan2,
          "fmin": np.minimum, "fmax": np.maximum}


_MATH = {"sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin,
         "acos": math.acos, "atan": math.atan, "exp": math.exp, "log": math.log,
         "sqrt": math.sqrt, "fabs": abs, "sinh": math.sinh, "cosh": math.cosh,
         "tanh": math.tanh, "atan2": math.atan2, "fmin": min, "fmax": max}


def compile_expressions(exprs, variables, scalar="float"):
    """A Python function ``f(z) -> ndarray`` evaluating ``exprs`` at ``variables = z``.

    The expression DAG is turned into straight-line code with one assignment per
    distinct sub-expression (common sub-expressions are shared), then ``exec``-ed.
    ``scalar="float"`` uses :mod:`math` (fast on floats); ``"numpy"`` uses numpy
    functions, so the function also runs on object arrays of AutoDiffXd/Expression.
    """
    exprs = [sym.Expression(e) if not isinstance(e, sym.Expression) else e
             for e in np.asarray(exprs, dtype=object).reshape(-1)]
    var_index = {v.get_id(): i for i, v in enumerate(variables)}
    memo, lines = {}, []
    K = sym.ExpressionKind

    def emit(e):
        if not isinstance(e, sym.Expression):
            return repr(float(e))
        kind = e.get_kind()
        if kind == K.Constant:
            return repr(float(e.Evaluate()))
        if kind == K.Var:
            v = e.GetVariables()
            (var,) = list(v)
            return f"z[{var_index[var.get_id()]}]"
        key = _Key(e)
        name = memo.get(key)
        if name is not None:
            return name
        _, args = e.Unapply()
        a = [emit(t) for t in args]
        kn = kind.name
        if kn == "Add":
            code = " + ".join(a)
        elif kn == "Mul":
            code = " * ".join(a)
        elif kn == "Div":
            code = f"{a[0]} / {a[1]}"
        elif kn == "Pow":
            code = f"{a[0]} ** {a[1]}"
        elif kn in _UNARY:
            code = f"{_UNARY[kn]}({a[0]})"
        elif kn == "Atan2":
            code = f"atan2({a[0]}, {a[1]})"
        elif kn == "Min":
            code = f"fmin({a[0]}, {a[1]})"
        elif kn == "Max":
            code = f"fmax({a[0]}, {a[1]})"
        else:
            raise ValueError(f"compile_expressions: unsupported expression kind {kn} in {e}")
        name = f"t{len(lines)}"
        lines.append(f"    {name} = {code}")
        memo[key] = name
        return name

    outs = [emit(e) for e in exprs]
    src = "def _f(z):\n" + "\n".join(lines) + f"\n    return [{', '.join(outs)}]\n"
    ns = dict(_MATH if scalar == "float" else _NUMPY)
    exec(compile(src, "<se3drake.blocks.path_following.paths generated>", "exec"), ns)
    raw = ns["_f"]
    if scalar == "float":
        def f(z):
            return np.array(raw(np.asarray(z, dtype=float).tolist()))
    else:
        def f(z):
            return np.array(raw(list(z)), dtype=object)
    f.source = src
    f.num_operations = len(lines)
    return f


def constant(value):
    """A profile ``x -> value`` (works for any scalar type)."""
    value = float(value)
    return lambda x: value + 0.0 * x[0]


# --------------------------------------------------------------------------
# Profiles written as text (YAML): a restricted, safe evaluator
# --------------------------------------------------------------------------
class ProfileExpressionError(InputError):
    """A profile expression uses something outside the allowed grammar (bad input: an
    :class:`~se3drake.core.errors.InputError`, so a ValueError, exit code 2)."""


def _atan2(y, x):
    # y + 0 x, x + 0 y give both arguments the richer type (Taylor, AutoDiffXd,
    # Expression), since numpy calls y.arctan2(x) on object scalars.
    return np.arctan2(y + 0.0 * x, x + 0.0 * y)


def _abs(u):
    # numpy's abs on numbers, AutoDiffXd and Taylor series.  When PathSpec traces the
    # profile symbolically, |u| = exp(log(u^2)/2): pydrake.symbolic differentiates
    # abs (and sqrt(u^2), which it simplifies to abs) into an if-then-else, which
    # compile_expressions does not compile; this form has the derivative u'/u |u|.
    if isinstance(u, (sym.Expression, sym.Variable)):
        return sym.exp(0.5 * sym.log(u * u))
    return np.abs(u)


#: The functions a profile expression may call, and their number of arguments.
PROFILE_FUNCTIONS = {"sin": (np.sin, 1), "cos": (np.cos, 1), "tan": (np.tan, 1),
                     "exp": (np.exp, 1), "sqrt": (np.sqrt, 1), "tanh": (np.tanh, 1),
                     "atan2": (_atan2, 2), "abs": (_abs, 1)}


PROFILE_NAMES = {"x1": 0, "x2": 1, "x3": 2}


_BINOPS = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b,
           ast.Pow: lambda a, b: a ** b}


_OTHER_OPS = {"Mod": "%", "FloorDiv": "//", "MatMult": "@", "BitXor": "^ (use ** for powers)",
              "BitAnd": "&", "BitOr": "|", "LShift": "<<", "RShift": ">>", "Not": "not",
              "Invert": "~"}


#: The longest profile expression (characters) and its deepest nesting: operations
#: inside one another (``sin(-(x1 ** (2 + x2)))`` is 5 deep; a chain ``a + b - c * d``
#: read left to right counts one level however long, so ``1 + 1 + ... + 1`` is fine).
#: Deeper is refused (a clear error, never Python's RecursionError).
MAX_EXPRESSION_LENGTH = 2000


MAX_EXPRESSION_DEPTH = 100


def _shown(text, n=80):
    """``text`` for a message: whole when short, else its start and its length."""
    text = str(text)
    return repr(text) if len(text) <= n else f"{text[:n]!r}... ({len(text)} characters)"


def expression_profile(text, key="expression"):
    """A profile ``x -> value`` from text such as ``"3 + 0.5*sin(atan2(x2, x1))"``.

    The grammar is checked on Python's ``ast`` and nothing is ``eval``-ed: numbers,
    the names ``x1 x2 x3`` (the position) and ``pi``, binary ``+ - * / **``, unary
    ``-`` (and ``+``), calls of ``sin cos tan exp sqrt atan2 tanh abs`` (numpy
    functions, so the profile works on floats, AutoDiffXd, Expression and the
    controller's Taylor series; in the symbolic trace of :class:`PathSpec`,
    ``abs(u)`` is written ``exp(log(u*u)/2)`` so that pydrake.symbolic's Jacobian
    has no if-then-else; it is not differentiable where u = 0).  Anything else raises
    :class:`ProfileExpressionError` naming ``key`` and the offending token, as does
    text longer than :data:`MAX_EXPRESSION_LENGTH` or nested deeper than
    :data:`MAX_EXPRESSION_DEPTH` (a left-to-right chain ``a + b * c - d ...`` is
    evaluated in a loop, one level however long).
    """
    if not isinstance(text, str):
        raise ProfileExpressionError(f"{key}: expected an expression string, got "
                                     f"{_shown(text)}")

    def bad(what):
        return ProfileExpressionError(
            f"{key}: {what} is not allowed in the profile expression {_shown(text)} "
            "(allowed: numbers, x1 x2 x3, pi, + - * / **, unary -, and the functions "
            f"{' '.join(PROFILE_FUNCTIONS)})")

    def too_deep():
        return ProfileExpressionError(
            f"{key}: the profile expression {_shown(text, 40)} nests too deeply (more "
            f"than {MAX_EXPRESSION_DEPTH} operations, or 200 parentheses, inside one "
            "another: unary minus, powers, calls, bracketed terms); write it with less "
            "nesting")

    if len(text) > MAX_EXPRESSION_LENGTH:
        raise ProfileExpressionError(f"{key}: the profile expression is too long "
                                     f"({len(text)} > {MAX_EXPRESSION_LENGTH} characters)")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as e:
        if "too many nested" in str(e.msg):
            raise too_deep() from None
        raise ProfileExpressionError(f"{key}: cannot parse the profile expression "
                                     f"{_shown(text)}: {e.msg}") from None
    except (RecursionError, MemoryError):
        raise too_deep() from None
    except ValueError as e:
        raise ProfileExpressionError(f"{key}: cannot parse the profile expression "
                                     f"{_shown(text)}: {e}") from None

    def binop(node):
        op = _BINOPS.get(type(node.op))
        if op is None:
            nm = type(node.op).__name__
            raise bad(f"the operator '{_OTHER_OPS.get(nm, nm)}'")
        return op

    def build(node, depth=0):
        # Every recursive call is one level deeper: bounded by MAX_EXPRESSION_DEPTH, so
        # neither this nor the evaluation of the closures can exhaust Python's stack.
        if depth > MAX_EXPRESSION_DEPTH:
            raise too_deep()
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise bad(f"the constant {v!r}")
            v = float(v)
            return lambda x: v
        if isinstance(node, ast.Name):
            if node.id == "pi":
                return lambda x: math.pi
            if node.id in PROFILE_NAMES:
                i = PROFILE_NAMES[node.id]
                return lambda x: x[i]
            raise bad(f"the name '{node.id}'")
        if isinstance(node, ast.BinOp):
            # the left spine ((a op b) op c) op d ... as a loop: a long chain such as
            # 1 + 1 + ... + 1 is one level, not one per term
            steps = []
            while isinstance(node, ast.BinOp):
                steps.append((binop(node), node.right))
                node = node.left
            steps.reverse()
            first = build(node, depth + 1)
            rest = [(op, build(right, depth + 1)) for op, right in steps]
            if len(rest) == 1:
                (op, fb), = rest
                return lambda x: op(first(x), fb(x))

            def chain(x):
                acc = first(x)
                for op, f in rest:
                    acc = op(acc, f(x))
                return acc
            return chain
        if isinstance(node, ast.UnaryOp):
            if not isinstance(node.op, (ast.USub, ast.UAdd)):
                nm = type(node.op).__name__
                raise bad(f"the unary operator '{_OTHER_OPS.get(nm, nm)}'")
            fa = build(node.operand, depth + 1)
            if isinstance(node.op, ast.USub):
                return lambda x: -fa(x)
            return fa
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name):
                try:
                    what = ast.unparse(node.func)
                except RecursionError:
                    what = type(node.func).__name__
                raise bad(f"the call of '{what}'")
            name = node.func.id
            if name not in PROFILE_FUNCTIONS:
                raise bad(f"the function '{name}'")
            if node.keywords:
                raise bad(f"the keyword argument '{node.keywords[0].arg}' of {name}")
            fn, nargs = PROFILE_FUNCTIONS[name]
            if len(node.args) != nargs:
                raise ProfileExpressionError(
                    f"{key}: {name} takes {nargs} argument(s), got {len(node.args)} in "
                    f"{_shown(text)}")
            fs = [build(a, depth + 1) for a in node.args]
            if nargs == 1:
                f0 = fs[0]
                return lambda x: fn(f0(x))
            return lambda x: fn(*[f(x) for f in fs])
        token = ast.get_source_segment(text.strip(), node) or type(node).__name__
        raise bad(f"{_shown(token, 40)} ({type(node).__name__})")

    body = build(tree.body)

    def profile(x):
        return body(x) + 0.0 * x[0]        # the scalar type of x even for a constant

    profile.source = text
    return profile


def _as_expr(e):
    if isinstance(e, sym.Expression):
        return e
    if isinstance(e, sym.Variable):
        return sym.Expression(e)
    return sym.Expression(float(e))


# --------------------------------------------------------------------------
# Path specifications
# --------------------------------------------------------------------------
class PathSpec:
    """h1, h2 (the path C), alpha (speed along mu), beta (yaw) as numpy callables of x.

    Args:
        h1, h2: callables ``x -> scalar``; C = {h1 = h2 = 0} must be a closed curve.
        alpha: speed profile ``x -> scalar`` (non-zero on C).
        beta: yaw profile ``x -> scalar`` (rad).
        sample: callable ``s -> approximate point of C`` for s in [0, 1) (projected onto C).
        name: label.
        n_samples: points of C used for the regularity check and the bound.
        tol: smallest accepted ``|dh1 x dh2| / (|dh1| |dh2|)`` on C.

    Raises:
        ValueError: a sample does not project onto C, or dh1, dh2 are (nearly)
            dependent at a sampled point of C, or alpha vanishes on C.
    """

    def __init__(self, h1: Callable, h2: Callable, alpha: Callable, beta: Callable,
                 sample: Callable, name: str = "path", n_samples: int = 200, tol: float = 1e-6):
        self.h1, self.h2, self.alpha, self.beta = h1, h2, alpha, beta
        self.sample, self.name = sample, name
        xs = sym.MakeVectorContinuousVariable(3, "x")
        self.symbols = xs
        with symbolic_arithmetic():      # the callables and their derivatives, traced
            self._trace(h1, h2, alpha, beta, xs)
        self.points = self._project_samples(n_samples, tol)

    def _trace(self, h1, h2, alpha, beta, xs):
        name = self.name
        H = np.array([_as_expr(h1(xs)), _as_expr(h2(xs))])
        A, B = _as_expr(alpha(xs)), _as_expr(beta(xs))
        dH = sym.Jacobian(H, xs)                              # 2 x 3
        c = np.array([dH[0, 1] * dH[1, 2] - dH[0, 2] * dH[1, 1],
                      dH[0, 2] * dH[1, 0] - dH[0, 0] * dH[1, 2],
                      dH[0, 0] * dH[1, 1] - dH[0, 1] * dH[1, 0]])
        try:
            mu = c / sym.sqrt(c @ c)
        except RuntimeError as e:  # dh1 x dh2 is identically zero
            raise ValueError(f"PathSpec {name}: grad h1 x grad h2 vanishes identically ({e}); "
                             "h1, h2 do not define a curve (Definition 3.1.1)") from e
        w = mu * A                                           # the velocity field on Gamma*
        acc = sym.Jacobian(w, xs) @ w                        # dv/dt = dw_x w on Gamma*
        dA = sym.Jacobian([A], xs)[0]
        self.expr = dict(H=H, dH=dH, mu=mu, alpha=A, beta=B, w=w, acc=acc, dalpha=dA)
        self._f_exprs = np.concatenate([H, dH.reshape(6), mu, [A, B], acc, dA])
        self._f = compile_expressions(self._f_exprs, xs)
        self._f_numpy = None
        self._fh = compile_expressions(np.concatenate([H, dH.reshape(6)]), xs)

    # numeric helpers (floats) ---------------------------------------------
    def evaluate(self, x):
        """dict of h (2), dh (2x3), mu (3), alpha, beta, acc (3), dalpha (3) at x.

        Floats use the :mod:`math` compilation; an object array (AutoDiffXd,
        Expression) uses the numpy one (compiled on first use)."""
        if isinstance(x, np.ndarray) and x.dtype == object:
            if self._f_numpy is None:
                self._f_numpy = compile_expressions(self._f_exprs, self.symbols, scalar="numpy")
            z = self._f_numpy(x)
        else:
            z = self._f(x)
        return dict(h=z[0:2], dh=z[2:8].reshape(2, 3), mu=z[8:11], alpha=z[11], beta=z[12],
                    acc=z[13:16], dalpha=z[16:19])

    def project(self, x, iterations=50, tol=1e-12):
        """The point of C near x (Gauss-Newton on (h1, h2), minimum-norm steps)."""
        x = np.asarray(x, dtype=float).reshape(3).copy()
        for _ in range(iterations):
            e = self._fh(x)
            if np.max(np.abs(e[0:2])) < tol:
                return x
            x = x - np.linalg.pinv(e[2:8].reshape(2, 3)) @ e[0:2]
        e = dict(h=self._fh(x)[0:2])
        if np.max(np.abs(e["h"])) > 1e-8:
            raise ValueError(f"PathSpec {self.name}: the point does not project onto C "
                             f"(h = {e['h'].tolist()} after {iterations} steps at x = "
                             f"{x.tolist()})")
        return x

    def _project_samples(self, n, tol):
        pts = []
        for s in np.arange(n) / n:
            x = self.project(self.sample(float(s)))
            g1, g2 = self._fh(x)[2:8].reshape(2, 3)
            ratio = np.linalg.norm(np.cross(g1, g2)) / max(
                np.linalg.norm(g1) * np.linalg.norm(g2), 1e-300)
            if not ratio > tol:
                raise ValueError(
                    f"PathSpec {self.name}: grad h1 = {g1.tolist()} and grad h2 = {g2.tolist()} "
                    f"are linearly dependent at x = {x.tolist()} on C (s = {s:.4g}, "
                    f"|dh1 x dh2|/(|dh1||dh2|) = {ratio:.3g} <= {tol:g}); zero must be a "
                    "regular value of (h1, h2) (Definition 3.1.1)")
            try:
                alpha = self.evaluate(x)["alpha"]
            except (ValueError, ZeroDivisionError, OverflowError) as e:
                raise ValueError(
                    f"PathSpec {self.name}: h1, h2, alpha, beta or their derivatives cannot "
                    f"be evaluated at x = {x.tolist()} on C ({type(e).__name__}: {e}); a "
                    "profile must be smooth on C (e.g. abs(u) is not differentiable where "
                    "u = 0)") from e
            if abs(alpha) == 0.0:
                raise ValueError(f"PathSpec {self.name}: alpha vanishes at x = {x.tolist()} on C")
            pts.append(x)
        return np.array(pts)

    def length(self):
        """Length of C from the sampled points (closed polygon)."""
        d = np.diff(np.vstack([self.points, self.points[:1]]), axis=0)
        return float(np.linalg.norm(d, axis=1).sum())


def acceleration_bound(path: PathSpec, gravity: float = STANDARD_GRAVITY):
    """Proposition 3.2.2 / Remark 3.2.1 on the sampled points of C.

    On Gamma*, ``v = mu(x) alpha(x)`` and ``dv/dt = dmu_x(mu alpha^2) + mu dalpha_x(mu alpha)``.
    The sufficient condition for a well-defined relative degree on Gamma* is
    ``max_C |dv/dt| < g``.  Returns a dict with ``max_acceleration`` (m/s^2),
    ``K1 = max |alpha|``, ``K2 = max |dalpha|``, ``gravity``, ``holds`` (bool) and
    ``worst_point``.
    """
    acc, K1, K2 = [], 0.0, 0.0
    for x in path.points:
        e = path.evaluate(x)
        acc.append(np.linalg.norm(e["acc"]))
        K1, K2 = max(K1, abs(e["alpha"])), max(K2, float(np.linalg.norm(e["dalpha"])))
    acc = np.array(acc)
    i = int(np.argmax(acc))
    return dict(max_acceleration=float(acc[i]), K1=float(K1), K2=float(K2),
                gravity=float(gravity), holds=bool(acc[i] < gravity),
                worst_point=path.points[i].tolist())


# --------------------------------------------------------------------------
# Shipped paths
# --------------------------------------------------------------------------
def _profile(p):
    """A number (constant), a callable of x, or an expression string
    (:func:`expression_profile`)."""
    if isinstance(p, str):
        return expression_profile(p)
    return p if callable(p) else constant(p)


def horizontal_circle(radius=10.0, height=20.0, center=(0.0, 0.0), speed=3.0, yaw=0.0):
    """Table 3.1: ``h1 = (x1-c1)^2 + (x2-c2)^2 - r^2``, ``h2 = x3 - height``,
    ``alpha = speed``, ``beta = yaw`` (numbers or callables of x).

    mu = (x2 - c2, -(x1 - c1), 0)/r, so alpha > 0 travels clockwise seen from above
    (z down)."""
    r, c1, c2, hz = float(radius), float(center[0]), float(center[1]), float(height)
    if not r > 0:
        raise ValueError(f"horizontal_circle: radius must be > 0, got {radius!r}")
    return PathSpec(lambda x: (x[0] - c1) ** 2 + (x[1] - c2) ** 2 - r * r,
                    lambda x: x[2] - hz, _profile(speed), _profile(yaw),
                    lambda s: np.array([c1 + r * np.cos(2 * np.pi * s),
                                        c2 + r * np.sin(2 * np.pi * s), hz]),
                    name=f"horizontal_circle(r={r:g})")


def tilted_circle(radius=10.0, center=(0.0, 0.0, 20.0), normal=(0.3, 0.0, 1.0), speed=3.0,
                  yaw=0.0):
    """A circle in the plane through ``center`` normal to ``normal``: the sphere
    ``h1 = |x - c|^2 - r^2`` cut by the plane ``h2 = n . (x - c)``."""
    r = float(radius)
    c = np.asarray(center, dtype=float).reshape(3)
    n = np.asarray(normal, dtype=float).reshape(3)
    if not r > 0 or not np.linalg.norm(n) > 0:
        raise ValueError("tilted_circle: radius must be > 0 and normal non-zero")
    n = n / np.linalg.norm(n)
    e1 = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    return PathSpec(lambda x: (x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2 + (x[2] - c[2]) ** 2 - r * r,
                    lambda x: n[0] * (x[0] - c[0]) + n[1] * (x[1] - c[1]) + n[2] * (x[2] - c[2]),
                    _profile(speed), _profile(yaw),
                    lambda s: c + r * (np.cos(2 * np.pi * s) * e1 + np.sin(2 * np.pi * s) * e2),
                    name=f"tilted_circle(r={r:g})")


def ellipse(a=12.0, b=8.0, height=20.0, center=(0.0, 0.0), speed=3.0, yaw=0.0):
    """Horizontal ellipse ``h1 = ((x1-c1)/a)^2 + ((x2-c2)/b)^2 - 1``, ``h2 = x3 - height``."""
    a, b, hz = float(a), float(b), float(height)
    c1, c2 = float(center[0]), float(center[1])
    if not (a > 0 and b > 0):
        raise ValueError("ellipse: semi-axes must be > 0")
    return PathSpec(lambda x: ((x[0] - c1) / a) ** 2 + ((x[1] - c2) / b) ** 2 - 1.0,
                    lambda x: x[2] - hz, _profile(speed), _profile(yaw),
                    lambda s: np.array([c1 + a * np.cos(2 * np.pi * s),
                                        c2 + b * np.sin(2 * np.pi * s), hz]),
                    name=f"ellipse(a={a:g}, b={b:g})")
