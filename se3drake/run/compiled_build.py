"""Building and loading the compiled loop's shared library: the cache folder, the source
digest (the whole package, recursively), the C compiler and the cffi functions.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np
import pydrake

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock (each process builds its own)
    fcntl = None

from se3drake.core.files import PACKAGE_DIR
from se3drake.core.progress import PhaseProgress
from se3drake.run.batch_c import RUNNER_DECL, runner_source


#: bump when the plan's layout or the generator changes (invalidates the caches).
FORMAT_VERSION = 8


#: what this process has done: ``traces`` (loops traced), ``libraries`` (C compilations
#: run; a library found in the cache is not counted).  For studies' reports and tests.
COUNTS = {"traces": 0, "libraries": 0}


def note_miss(kind: str, what: str):
    """With ``$SE3DRAKE_CACHE_LOG`` set to a file, append one line to it for each trace,
    C compilation or compiled-loop request (``kind``): the time, the process, the
    kind and ``what`` (one ``write`` of one line, so processes sharing the file, such
    as the test suite's workers, do not mix their lines).  For measuring how often a
    run misses the caches; nothing is written without the variable."""
    path = os.environ.get("SE3DRAKE_CACHE_LOG")
    if not path:
        return
    line = f"{time.time():.3f} {os.getpid()} {kind} {what}\n".encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
    finally:
        os.close(fd)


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


@contextmanager
def file_lock(path: Path):
    """Hold an exclusive lock on ``<path>.lock`` while a file of the cache is built: a
    second process (or thread) building the same file waits, then finds it built
    instead of building it again (the test suite's workers, a study's worker pool on
    a cold cache).  Files are still written atomically; without ``fcntl`` there is no
    lock."""
    if fcntl is None:  # pragma: no cover
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(f"{path}.lock", "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


_SOURCE_DIGEST = None


def source_digest() -> str:
    """Digest of the package's Python source and Drake's version (part of every key)."""
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        h = hashlib.sha256(f"{FORMAT_VERSION} {pydrake.__file__}".encode())
        h.update(getattr(pydrake, "__version__", "").encode())
        for p in sorted(PACKAGE_DIR.rglob("*.py")):
            h.update(p.relative_to(PACKAGE_DIR).as_posix().encode())
            h.update(p.read_bytes())
        _SOURCE_DIGEST = h.hexdigest()
    return _SOURCE_DIGEST


def c_compiler() -> Optional[str]:
    """The C compiler used (``$CC``, else ``cc`` or ``gcc`` on the PATH), or None."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc) or (cc if os.path.exists(cc) else None)
    return shutil.which("cc") or shutil.which("gcc")


C_FLAGS = ("-O1", "-shared", "-fPIC", "-fno-fast-math")


def build_library(source: str, progress: Optional[bool] = None) -> Optional[Path]:
    """The shared library of ``source`` (built once, kept by the hash of the source,
    the compiler and the flags); None when there is no C compiler or it fails.  A
    compilation that lasts shows progress (``progress``: as
    :class:`~se3drake.core.progress.PhaseProgress`)."""
    cc = c_compiler()
    if cc is None:
        return None
    key = hashlib.sha256("\0".join((source, cc) + C_FLAGS).encode()).hexdigest()[:24]
    lib = cache_dir() / f"loop_{key}.so"
    if lib.exists():
        return lib
    with file_lock(lib):
        return lib if lib.exists() else _compile(source, cc, lib, progress)


def _compile(source, cc, lib, progress) -> Optional[Path]:
    """Compile ``source`` with ``cc`` into ``lib`` (a temporary name renamed into place)."""
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        c = Path(tmp) / "loop.c"
        c.write_text(source)
        so = Path(tmp) / "loop.so"
        COUNTS["libraries"] += 1
        note_miss("compile", f"{lib.name} {len(source)}")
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
        # z = [t, x, kept blocks' inputs..., run-time parameters...]
        self.z = np.zeros(plan["num_inputs"] + plan.get("num_parameters", 0))
        self.g = np.zeros(1)
        self.y = {n: np.zeros(max(1, s)) for n, s in self.size.items()}
        self.kind = "python"
        self._pbuf = None
        self.num_states = int(plan["num_states"])
        #: the compiled integrator (:mod:`se3drake.run.batch`), in the C library only.
        self.run = None
        runner = runner_source(self.names, [self.size[n] for n in self.names],
                               self.num_states)
        lib = build_library(c_source + runner, progress) if prefer_c else None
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
                               for n in self.names) + "void project(double*);\n" \
                    + RUNNER_DECL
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
            self.run = dl.se3_run
            self._cast = local
            self.kind = "c"
            self.library = lib
        else:
            ns: Dict[str, Any] = {}
            exec(compile(py_source, "<se3drake.run.compiled generated>", "exec"), ns)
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
