"""The package's architecture: layers, no import cycle, small modules, deferred imports."""

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "se3drake"
ROOT = PACKAGE.parent
MAX_LINES = 600


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(parts), path


MODULES = dict(_modules())


def _imports(name, path):
    """(target module, lineno, function-local) for every import of a package module."""
    tree = ast.parse(path.read_text())
    is_pkg = path.name == "__init__.py"
    local = set()
    type_checking = {id(x) for st in ast.walk(tree) if isinstance(st, ast.If)
                     and ast.unparse(st.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
                     for x in ast.walk(st)}
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for n in ast.walk(fn):
                local.add(id(n))
    for node in ast.walk(tree):
        targets = []
        if id(node) in type_checking:
            continue      # annotations only, never imported at run time
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod
                       for a in node.names]
        for t in targets:
            while t and t not in MODULES:
                t = t.rpartition(".")[0]
            if t and t != name:
                yield t, node.lineno, id(node) in local


def test_import_linter_contracts_pass():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    if not Path(exe).exists():
        pytest.skip("import-linter is not installed (pip install -e .[test])")
    r = subprocess.run([exe, "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_no_import_cycle_between_modules():
    """Function-local imports included: the module graph is a DAG.  The package
    ``__init__`` modules hold only docstrings, except the facade and cli's re-export."""
    graph = {m: set() for m in MODULES}
    for m, path in MODULES.items():
        for t, _, _ in _imports(m, path):
            if t == "se3drake" or m.startswith(t + "."):
                continue     # a module is always imported after its package __init__
            graph[m].add(t)
    state, stack = {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycle = stack[stack.index(t):] + [t]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    sys.setrecursionlimit(10000)
    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_every_module_is_at_most_600_lines():
    long = {m: n for m, p in MODULES.items()
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, long


def test_function_local_package_imports_say_why_they_are_deferred():
    missing = []
    for m, path in MODULES.items():
        lines = path.read_text().splitlines()
        for t, lineno, local in _imports(m, path):
            if not local:
                continue
            here, above = lines[lineno - 1], lines[lineno - 2] if lineno > 1 else ""
            if "# deferred:" not in here and "# deferred:" not in above:
                missing.append(f"{path.relative_to(ROOT)}:{lineno} -> {t}")
    assert not missing, "\n".join(missing)


def test_every_verb_of_the_command_line_has_a_body():
    """The parser names each verb's body by string (cli/verbs.py loads on use): every
    name must exist there, or the verb would be an internal error."""
    import argparse

    from se3drake.cli import app, verbs
    sub = next(a for a in app._parser()._actions if isinstance(a, argparse._SubParsersAction))
    names = {verb: p.get_default("func") for verb, p in sub.choices.items()}
    assert {"simulate", "linearize", "robustness", "montecarlo", "report"} <= set(names)
    missing = {verb: f for verb, f in names.items() if not callable(getattr(verbs, f, None))}
    assert not missing, missing
