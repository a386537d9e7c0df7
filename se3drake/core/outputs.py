"""Output folders that never lose a user's file and never mix two runs.

Every verb that writes files (``simulate``, ``compare``, ``linearize``,
``delay-margin``, ``montecarlo``) goes through :class:`OutputDir`:

* :func:`prepare` runs **before** the work: ``--out`` is created and checked
  (not empty, not an existing file, not under a file, writable), so a bad
  folder is an error in the first second, not after the simulation.
* A folder the tool writes into holds a manifest, ``.se3drake-files.json``, the
  list of files it wrote there.  A folder holding any other file is refused
  (:class:`~se3drake.core.errors.InputError`, exit code 2) unless ``force=True``
  (``--force``); even then only the tool's own file names are replaced and no
  other file is touched.
* The manifest is never trusted for paths: only plain relative paths of files under
  the folder (no ``..``, not absolute, no NUL, neither a symlink nor under one) are
  ever replaced or removed.  A manifest listing anything else is refused by
  :func:`prepare` (InputError naming the manifest and the entry); a manifest that is not
  valid JSON counts as a file the tool did not write (``--force`` then removes nothing
  it lists).  Nothing is written through a symlinked sub-folder, and an ``--out`` under
  a kernel pseudo-filesystem (``/proc``, ``/sys``, ``/dev``) is refused.
* Files are written to a staging folder inside ``--out`` and renamed into place
  by :meth:`OutputDir.commit`: the previous run's summary goes first, the new
  summary comes last, and files of the previous run that this run did not write
  are removed (they are in the manifest, so the tool wrote them).  A folder
  therefore holds either one complete run, with its summary, or (after a crash
  mid-commit) files without a summary: never a new trajectory beside an old
  summary.

:func:`strict_json` writes JSON without ``NaN`` or ``Infinity``: a non-finite
number becomes ``null`` and its key path is listed under ``"null_values"`` with
the reason; in ``summary.json`` every other null (an absent value) is listed there too,
with its meaning.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import stat
import tempfile
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional

from se3drake.core.errors import InputError
from se3drake.core.output_manifest import (
    _STAGING_PREFIX,
    MANIFEST,
    _check_manifest,
    _entry_problem,
    _foreign_files,
    _name_problem,
    _pseudo_filesystem,
    _read_manifest,
)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path, data: bytes):
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def atomic_write_text(path, text: str):
    atomic_write_bytes(path, text.encode("utf-8"))


def _finite_copy(obj, path, nulls, absent=None):
    if isinstance(obj, float) and not math.isfinite(obj):
        nulls[path or "<root>"] = ("nan" if math.isnan(obj) else
                                   ("+inf" if obj > 0 else "-inf"))
        return None
    if obj is None and absent is not None:
        absent.append(path or "<root>")
        return None
    if isinstance(obj, dict):
        return {k: _finite_copy(v, f"{path}.{k}" if path else str(k), nulls, absent)
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_copy(v, f"{path}[{i}]", nulls, absent) for i, v in enumerate(obj)]
    try:  # numpy scalars
        import numpy as np
        if isinstance(obj, np.generic):
            return _finite_copy(obj.item(), path, nulls, absent)
        if isinstance(obj, np.ndarray):
            return _finite_copy(obj.tolist(), path, nulls, absent)
    except ImportError:  # pragma: no cover
        pass
    return obj


#: what an absent value (None) of a summary is listed as when its key has no meaning given.
ABSENT = "absent (no value)"


def _key_name(path: str) -> str:
    """The last key of a key path (``results[0].settling_time_s`` -> ``settling_time_s``)."""
    return path.rsplit(".", 1)[-1].split("[", 1)[0]


def strict_json(obj, indent=2, *, absent: Optional[Dict[str, str]] = None) -> str:
    """JSON text of ``obj`` with every non-finite number replaced by ``null``; the
    replaced key paths and what they held are listed under ``"null_values"`` (for a
    mapping at the top level), as ``"not finite (nan)"`` (``+inf``, ``-inf``).

    A null can also be a value that is legitimately absent (Python None: a settling
    time when the run never settles, ``status_reason`` of a completed run, ...).  With
    ``absent`` (a mapping, possibly empty; ``summary.json`` passes the meanings of its
    keys, :data:`se3drake.run.summary.ABSENT_MEANINGS`), those are listed too, so that
    every null of the file is in ``null_values``: ``"absent: <meaning>"``, the meaning
    of the path's last key in ``absent``, else :data:`ABSENT`.  Without it (the other
    JSON files and the summary ``simulate`` prints), a null that is not listed is an
    absent value, never a non-finite number."""
    nulls: Dict[str, str] = {}
    missing: Optional[List[str]] = [] if absent is not None else None
    clean = _finite_copy(obj, "", nulls, missing)
    listed = {k: f"not finite ({v})" for k, v in nulls.items()}
    for path in missing or ():
        meaning = absent.get(_key_name(path))
        listed[path] = f"absent: {meaning}" if meaning else ABSENT
    if listed and isinstance(clean, dict):
        clean["null_values"] = listed
    return json.dumps(clean, indent=indent, allow_nan=False) + "\n"


def check_out_path(out, option="--out") -> Path:
    """``out`` as a Path, or InputError if it cannot be an output folder."""
    if out is None or str(out).strip() == "":
        raise InputError(f"{option} is empty: give a folder name (e.g. {option} out)")
    if "\x00" in str(out):
        raise InputError(f"{option} {out!r}: holds a NUL character, not a folder name")
    p = Path(out)
    pseudo = _pseudo_filesystem(p)
    if pseudo is not None:
        raise InputError(f"{option} {out}: is under {pseudo}, a kernel pseudo-filesystem, "
                         "not a place for output files; choose a folder on a disk")
    for parent in [p] + list(p.parents):
        if parent.exists() and not parent.is_dir():
            what = "is a file" if parent == p else f"is under the file {parent}"
            raise InputError(f"{option} {out}: {what}, not a folder")
        if parent.exists():
            break
    return p


class OutputDir:
    """An output folder checked before a run and written atomically after it.

    Use::

        out = prepare(args.out, force=args.force)     # before the work
        ...
        out.write_text("trajectory.csv", text)         # staged
        out.path_for("plot.png")                        # a staged path to save into
        out.commit(summary_name="summary.json")         # rename into place, summary last
    """

    def __init__(self, path: Path, force: bool = False, option: str = "--out"):
        self.path = path
        self.force = force
        self.option = option
        self._staging: Optional[Path] = None
        self._written: List[str] = []

    # -- before the run ------------------------------------------------------------
    def prepare(self):
        p = check_out_path(self.path, self.option)
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"{self.option} {p}: cannot create the folder ({e.strerror})") \
                from e
        if not os.access(p, os.W_OK | os.X_OK):
            raise InputError(f"{self.option} {p}: the folder is not writable")
        try:
            fd, probe = tempfile.mkstemp(dir=p, prefix=_STAGING_PREFIX + "probe-")
            os.close(fd)
            os.unlink(probe)
        except OSError as e:
            raise InputError(f"{self.option} {p}: cannot write into the folder "
                             f"({e.strerror})") from e
        own, corrupt = _check_manifest(p, self.option)    # InputError on a hostile entry
        foreign = _foreign_files(p, own)
        if corrupt is not None:         # not trusted: the folder holds foreign files
            foreign = [f"{MANIFEST} ({corrupt})"] + [f for f in foreign if f != MANIFEST]
        if foreign and not self.force:
            shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
            raise InputError(
                f"{self.option} {p}: the folder holds files se3drake did not write "
                f"({shown}); choose another folder or pass --force (then only "
                "se3drake's own files are replaced, nothing else is touched)")
        return self

    # -- staging ---------------------------------------------------------------------
    @property
    def staging(self) -> Path:
        if self._staging is None:
            self._staging = Path(tempfile.mkdtemp(dir=self.path, prefix=_STAGING_PREFIX))
        return self._staging

    def path_for(self, name: str) -> Path:
        """A staged path for ``name`` (relative; sub-folders are created); the file
        counts as written by this run."""
        why = _name_problem(name)
        if why is not None:
            raise ValueError(f"output file name {name!r} {why}")
        target = self.staging / name
        target.parent.mkdir(parents=True, exist_ok=True)
        if name not in self._written:
            self._written.append(name)
        return target

    def write_text(self, name: str, text: str) -> Path:
        p = self.path_for(name)
        p.write_text(text, encoding="utf-8")
        return p

    def write_json(self, name: str, obj, absent: Optional[Dict[str, str]] = None) -> Path:
        """``name`` as :func:`strict_json` (``absent``: list every null, summary.json)."""
        return self.write_text(name, strict_json(obj, absent=absent))

    def adopt(self, name: str):
        """Count a file already in the staging folder (written by other code) as
        written by this run."""
        if not (self.staging / name).exists():
            raise FileNotFoundError(self.staging / name)
        if name not in self._written:
            self._written.append(name)

    def adopt_all(self):
        """Count every file in the staging folder as written by this run."""
        for p in sorted(self.staging.rglob("*")):
            if p.is_file():
                self.adopt(p.relative_to(self.staging).as_posix())

    @property
    def written(self) -> List[str]:
        return list(self._written)

    # -- commit ----------------------------------------------------------------------
    def commit(self, summary_name: Optional[str] = None, keep: Iterable[str] = ()):
        """Move the staged files into place: the old summary is removed first, the new
        one is renamed last; the previous run's other files that this run did not write
        are removed (unless listed in ``keep``); the manifest lists this run's files."""
        old = _read_manifest(self.path)          # only the entries safe to touch
        for name in self._written:               # nothing written through a symlink
            why = _write_problem(self.path, name)
            if why is not None:
                raise InputError(f"{self.option} {self.path}: cannot write {name}: {why}; "
                                 "nothing was written")
        if summary_name is not None and summary_name in old \
                and os.path.lexists(self.path / summary_name):
            (self.path / summary_name).unlink()
        names = [n for n in self._written if n != summary_name]
        for name in names:
            dst = self.path / name
            _make_parents(self.path, name, self.option)
            os.replace(self.staging / name, dst)
        keep = set(keep)
        for name in old:
            if name in self._written or name in keep or name == MANIFEST:
                continue
            stale = self.path / name
            if _entry_problem(self.path, name) is None and stale.is_file() \
                    and not stale.is_symlink():
                stale.unlink()
        files = list(self._written) + [k for k in keep if k not in self._written]
        atomic_write_text(self.path / MANIFEST, json.dumps({"files": files}, indent=1) + "\n")
        if summary_name is not None and summary_name in self._written:
            os.replace(self.staging / summary_name, self.path / summary_name)
        self.discard()
        return files

    def discard(self):
        """Remove the staging folder (nothing staged reaches the folder)."""
        if self._staging is not None:
            shutil.rmtree(self._staging, ignore_errors=True)
            self._staging = None


def _write_problem(folder: Path, name: str) -> Optional[str]:
    """Why the staged file ``name`` cannot be renamed to ``folder / name`` without
    going through a symlink or replacing a folder, or None.  (A symlink at ``name``
    itself is fine: the rename replaces the link, not what it points to.)"""
    why = _name_problem(name)
    if why is not None:
        return f"the name {why}"
    parts = name.split("/")
    cur = Path(folder)
    for i, part in enumerate(parts):
        cur = cur / part
        try:
            st = os.lstat(cur)
        except (FileNotFoundError, NotADirectoryError):
            return None
        last = i == len(parts) - 1
        if last:
            return "a folder is in the way" if stat.S_ISDIR(st.st_mode) else None
        if stat.S_ISLNK(st.st_mode):
            return f"{'/'.join(parts[:i + 1])} is a symlink (se3drake never writes through one)"
        if not stat.S_ISDIR(st.st_mode):
            return f"{'/'.join(parts[:i + 1])} is a file, not a folder"
    return None


def _make_parents(folder: Path, name: str, option: str = "--out"):
    """Create the sub-folders of ``name`` under ``folder`` one by one, never through a
    symlink (InputError if one is found)."""
    parts = name.split("/")[:-1]
    cur = Path(folder)
    for i, part in enumerate(parts):
        cur = cur / part
        try:
            os.mkdir(cur)
        except FileExistsError:
            pass
        if os.path.islink(cur) or not cur.is_dir():
            raise InputError(f"{option} {folder}: cannot write {name}: "
                             f"{'/'.join(parts[:i + 1])} is not a plain folder")


def prepare(out, force: bool = False, option: str = "--out") -> OutputDir:
    """An :class:`OutputDir` for ``out``, created and checked now (InputError if not
    usable)."""
    return OutputDir(check_out_path(out, option), force=force, option=option).prepare()


def write_staged(out, write, summary_name: Optional[str] = None, force: bool = False):
    """Run ``write(folder)`` on the staging folder of ``out`` (a path, prepared now, or
    an OutputDir), then move everything it wrote into place, ``summary_name`` last.
    Returns what ``write`` returned."""
    if not isinstance(out, OutputDir):
        out = prepare(out, force=force)
    try:
        result = write(out.staging)
        out.adopt_all()
        out.commit(summary_name=summary_name)
    finally:
        out.discard()
    return result


def own_files(folder) -> List[str]:
    """The files the tool wrote in ``folder`` (its manifest)."""
    return _read_manifest(Path(folder))


__all__ = ["MANIFEST", "OutputDir", "prepare", "strict_json", "atomic_write_text",
           "atomic_write_bytes", "check_out_path", "own_files", "write_staged", "InputError",
           "report_path", "checkout_root"]


def summary_status(status: str, reason: Optional[str] = None) -> Dict[str, Any]:
    """The ``status`` and ``status_reason`` keys of a summary."""
    if status not in STATUSES:
        raise ValueError(f"status must be one of {STATUSES}, got {status!r}")
    out: Dict[str, Any] = {"status": status}
    out["status_reason"] = reason
    return out


#: what a summary's ``status`` can say.
STATUSES = ("completed", "interrupted", "stopped", "diverged")
