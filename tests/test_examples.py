"""Every script in examples/ runs to the end and prints what it promises (a user copies
them: a broken example is a broken interface).

The notebooks (``examples/tour.py``, ``crazyflie_gains.py``, ``montecarlo_and_robustness.py``,
``formation.py``) are jupytext percent-format scripts; every example runs here in its quick
mode (``SE3DRAKE_EXAMPLES_QUICK=1``: shorter runs, fewer samples), with the current
directory and ``SE3DRAKE_EXAMPLES_OUT`` in ``tmp_path``, and must leave the repository as
it found it.

Each example runs as ``python examples/NAME.py`` would (``__main__``, its own process,
its own cwd and environment, stdout and stderr to files), but forked from one
interpreter that has already imported numpy, matplotlib (Agg) and se3drake's API, which
saves the 2 s or so each fresh interpreter spends importing Drake's scalar-templated
systems.  ``SE3DRAKE_EXAMPLES_FORK=0`` (or a platform without ``os.fork``) starts a fresh
interpreter per example instead.
"""

import json
import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
NOTEBOOKS = [p for p in EXAMPLES if p.read_text(encoding="utf-8").startswith("# ---\n# jupyter:")]
TIMEOUT = 300.0

#: the interpreter the examples are forked from: imports, then one JSON job per line.
ZYGOTE = r"""
import atexit, json, os, runpy, signal, sys, time, traceback
os.environ["MPLBACKEND"] = "Agg"
import numpy, matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot
import se3drake, se3drake.api.verbs, se3drake.api.results
print("ready", flush=True)
for line in sys.stdin:
    job = json.loads(line)
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            os.chdir(job["cwd"])
            os.environ.update(job["env"])
            for fd, name, flags in ((0, os.devnull, os.O_RDONLY),
                                    (1, job["stdout"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC),
                                    (2, job["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC)):
                os.dup2(os.open(name, flags, 0o644), fd)
            sys.argv = [job["script"]]
            sys.path[0] = os.path.dirname(job["script"])
            try:
                runpy.run_path(job["script"], run_name="__main__")
                code = 0
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            except BaseException:
                traceback.print_exc()
            atexit._run_exitfuncs()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    deadline = time.monotonic() + job["timeout"]
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            rc = os.waitstatus_to_exitcode(status)
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            rc = "timeout"
            break
        time.sleep(0.02)
    print(json.dumps({"rc": rc}), flush=True)
"""


class Zygote:
    """One interpreter with the imports done; ``run`` forks it per example."""

    def __init__(self):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
        self.proc = subprocess.Popen([sys.executable, "-c", ZYGOTE], cwd=ROOT, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        if self._line(120.0) != "ready":
            raise RuntimeError("the examples' interpreter did not start")

    def _line(self, timeout):
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        return self.proc.stdout.readline().strip() if ready else None

    def run(self, script, cwd, env):
        out, err = Path(cwd) / ".stdout", Path(cwd) / ".stderr"
        job = dict(script=str(script), cwd=str(cwd), env=env, stdout=str(out),
                   stderr=str(err), timeout=TIMEOUT)
        self.proc.stdin.write(json.dumps(job) + "\n")
        self.proc.stdin.flush()
        reply = self._line(TIMEOUT + 30.0)
        rc = json.loads(reply)["rc"] if reply else "no answer"
        text = out.read_text(errors="replace"), err.read_text(errors="replace")
        out.unlink()
        err.unlink()
        return rc, *text

    def close(self):
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()          # else a ResourceWarning, an error in the suite


@pytest.fixture(scope="module")
def runner():
    if not hasattr(os, "fork") or os.environ.get("SE3DRAKE_EXAMPLES_FORK", "1") == "0":
        yield None
        return
    z = Zygote()
    yield z
    z.close()


def _fresh(script, cwd, env):
    r = subprocess.run([sys.executable, str(script)], cwd=cwd, capture_output=True, text=True,
                       check=False,
                       timeout=TIMEOUT, env=dict(os.environ, **env))
    return r.returncode, r.stdout, r.stderr


def _snapshot():
    """The files of examples/ and the repository's top level (an example writes neither)."""
    return ({p.name for p in ROOT.iterdir()}
            | {str(p.relative_to(ROOT)) for p in (ROOT / "examples").rglob("*")
               if "__pycache__" not in p.parts})


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(script, tmp_path, runner):
    env = {"SE3DRAKE_EXAMPLES_QUICK": "1", "SE3DRAKE_EXAMPLES_OUT": str(tmp_path / "out"),
           "MPLBACKEND": "Agg"}
    before = _snapshot()
    t0 = time.monotonic()
    rc, stdout, stderr = (runner.run if runner else _fresh)(script, tmp_path, env)
    assert rc == 0, f"exit {rc} after {time.monotonic() - t0:.1f} s:\n{stderr[-3000:]}"
    assert stdout.strip(), "an example prints its result"
    assert not re.search(r"\bnan\b", stdout.lower()), stdout
    assert _snapshot() == before, "an example wrote into the repository"


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_percent_format(notebook):
    """What jupytext reads: its header, then cells opened by ``# %%`` lines; a markdown
    cell holds comment lines only (else the text would not be markdown)."""
    lines = notebook.read_text(encoding="utf-8").splitlines()
    end = lines.index("# ---", 1)
    assert "#       format_name: percent" in lines[:end]
    cells, kind = [], None
    for line in lines[end + 1:]:
        if line.startswith("# %%"):
            kind = "markdown" if line.strip() == "# %% [markdown]" else "code"
            cells.append((kind, []))
        elif cells:
            cells[-1][1].append(line)
        else:
            assert not line.strip(), f"text before the first cell: {line!r}"
    kinds = [k for k, _ in cells]
    assert kinds[0] == "markdown" and kinds.count("markdown") >= 4 and "code" in kinds
    for k, body in cells:
        if k == "markdown":
            bad = [ln for ln in body if ln.strip() and not ln.startswith("#")]
            assert not bad, f"code in a markdown cell: {bad[:2]}"
        else:
            assert any(ln.strip() and not ln.startswith("#") for ln in body), "an empty code cell"
    source = "\n".join(lines)
    assert "SE3DRAKE_EXAMPLES_QUICK" in source and "jupytext --to notebook" in source
