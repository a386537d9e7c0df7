"""Output folders that never lose a user's file, never mix two runs of a verb, and where
no verb erases another verb's results.

Every verb that writes files (``simulate``, ``linearize``, ``delay-margin``, ``compare``,
``montecarlo``, ``robustness``) goes through :class:`OutputDir`, on behalf of its name:

* :func:`prepare` runs **before** the work: ``--out`` is checked (not empty, not an
  existing file, not under a file, can be created, writable), so a bad folder is an
  error in the first second, not after the simulation.  A folder that did not exist is
  created for the check and removed again; it is made when the first file is staged, so
  a verb that refuses its input (or fails before it writes) leaves no ``--out`` folder.
* A folder the tool writes into holds a manifest, ``.se3drake-files.json``, the list of
  files it wrote there and, for each, the verb that wrote it.  A folder holding any
  other file is refused (:class:`~se3drake.core.errors.InputError`, exit code 2) unless
  ``force=True`` (``--force``); even then only the tool's own file names are replaced
  and no other file is touched.
* **One verb's files per verb.**  A verb replaces and removes only its own earlier files
  (a rerun of ``simulate`` with ``--no-plots`` drops ``simulate``'s old plots) and leaves
  every other verb's files in place, byte for byte: ``simulate`` then ``linearize`` into
  ``out`` leaves the trajectory, summary and plots beside the stability report.  A file
  another verb wrote under a name this verb must write (``montecarlo`` and
  ``robustness`` both write ``failures/sample_*.yaml``) is refused, not replaced: before
  the run when the verb declares the names up front (``claims``), else at the commit
  (nothing written); ``--force`` lets the verb replace it, and it becomes that verb's.
  A manifest older than the verbs (only ``files``) is attributed to the verb whose
  summary it lists (``summary.json``: ``simulate``, ``stability.json``: ``linearize``,
  ...), else to the owner ``unknown``, whose files any verb may replace and none
  removes (:mod:`se3drake.core.output_manifest`).
* The manifest is never trusted for paths: only plain relative paths of files under
  the folder (no ``..``, not absolute, no NUL, neither a symlink nor under one) are
  ever replaced or removed.  A manifest listing anything else is refused by
  :func:`prepare` (InputError naming the manifest and the entry); a manifest that is not
  valid JSON (or whose ``verbs`` is not a mapping of names to verbs) counts as a file
  the tool did not write (``--force`` then removes nothing it lists).  Nothing is
  written through a symlinked sub-folder, and an ``--out`` under a kernel
  pseudo-filesystem (``/proc``, ``/sys``, ``/dev``) is refused.
* Files are written to a staging folder inside ``--out`` and renamed into place
  by :meth:`OutputDir.commit`: the verb's previous summary goes first, the new
  summary comes last, and the verb's files of its previous run that this run did not
  write are removed (they are in the manifest as its own).  A folder therefore holds,
  per verb, either one complete run, with its summary, or (after a crash mid-commit)
  files without a summary: never a new trajectory beside an old summary.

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
    _read_owners,
    UNKNOWN,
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
    """An output folder checked before a run and written atomically after it, on behalf
    of one verb (``verb``: the files it commits are recorded in the manifest as that
    verb's; see the module for the rule).

    Use::

        out = prepare(args.out, force=args.force, verb="simulate")   # before the work
        ...
        out.write_text("trajectory.csv", text)         # staged
        out.path_for("plot.png")                        # a staged path to save into
        out.commit(summary_name="summary.json")         # rename into place, summary last

    ``claims``: names (``a.csv``) or folder prefixes (``failures/``) the verb may write
    whose exact names are known only after the run; another verb's files among them
    are refused by :meth:`prepare`, before the work, unless ``force``.
    """

    def __init__(self, path: Path, force: bool = False, option: str = "--out",
                 verb: Optional[str] = None, claims: Iterable[str] = ()):
        self.path = path
        self.force = force
        self.option = option
        self.verb = verb or UNKNOWN
        self.claims = tuple(claims)
        self._staging: Optional[Path] = None
        self._written: List[str] = []
        self._created: List[Path] = []      # folders made for the staging, deepest first
        self._committed = False

    # -- before the run ------------------------------------------------------------
    def prepare(self):
        p = check_out_path(self.path, self.option)
        created = _missing_folders(p)
        try:
            self._check_writable(p)
        finally:
            # A folder made only for the check goes again: a verb that refuses its
            # input, or fails before writing, leaves no --out folder behind.
            _remove_empty(created)
        if created:
            return self                 # a new folder: nothing in it to check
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
        if not self.force:
            owners = _read_owners(p)
            self._refuse_clashes(p, [n for n in owners if _claimed(n, self.claims)],
                                 owners, "")
        return self

    def _check_writable(self, p: Path):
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

    def _refuse_clashes(self, p: Path, names, owners: Dict[str, str], when: str):
        """InputError if one of ``names`` is another verb's file still in the folder
        (UNKNOWN ones are free to replace); ``when`` is added to the message after
        "results"."""
        clash = [n for n in names if owners.get(n, self.verb) not in (self.verb, UNKNOWN)
                 and os.path.lexists(p / n)]
        if not clash:
            return
        by = sorted({owners[n] for n in clash})
        shown = ", ".join(clash[:5]) + (", ..." if len(clash) > 5 else "")
        raise InputError(
            f"{self.option} {p}: the folder holds files {' and '.join(by)} wrote ({shown}) "
            f"under names {self.verb} writes, and no verb replaces another verb's results"
            f"{when}: choose another folder, or pass --force to let {self.verb} replace "
            "them")

    # -- staging ---------------------------------------------------------------------
    @property
    def staging(self) -> Path:
        if self._staging is None:
            missing = _missing_folders(self.path)
            try:
                self.path.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise InputError(f"{self.option} {self.path}: cannot create the folder "
                                 f"({e.strerror})") from e
            self._created = missing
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
    def commit_summary(self, name: str, data: Dict[str, Any], *, indent: int = 2,
                       absent: Optional[Dict[str, str]] = None):
        """The run's summary ``name`` written last, as :func:`strict_json` of ``data``
        with ``data["files"]`` every file of the run (the summary included), then
        :meth:`commit` (the summary renamed into place last).  Returns commit's files."""
        data["files"] = self.written + [name]
        self.write_text(name, strict_json(data, indent=indent, absent=absent))
        return self.commit(summary_name=name)

    def commit(self, summary_name: Optional[str] = None, keep: Iterable[str] = ()):
        """Move the staged files into place: the old summary is removed first, the new
        one is renamed last; this verb's earlier files that this run did not write are
        removed (unless listed in ``keep``), every other verb's are left in place; the
        manifest lists this run's files (as this verb's) and the other verbs' still
        there.  A staged name that is another verb's file is refused (InputError,
        nothing written) unless ``force``: then it is replaced and becomes this verb's.
        Returns the files of this run (and ``keep``)."""
        old = _read_owners(self.path)            # only the entries safe to touch
        for name in self._written:               # nothing written through a symlink
            why = _write_problem(self.path, name)
            if why is not None:
                raise InputError(f"{self.option} {self.path}: cannot write {name}: {why}; "
                                 "nothing was written")
        if not self.force:
            self._refuse_clashes(self.path, self._written, old, "; nothing was written")
        if summary_name is not None and summary_name in old \
                and (old[summary_name] == self.verb or summary_name in self._written) \
                and os.path.lexists(self.path / summary_name):
            (self.path / summary_name).unlink()
        names = [n for n in self._written if n != summary_name]
        for name in names:
            dst = self.path / name
            _make_parents(self.path, name, self.option)
            os.replace(self.staging / name, dst)
        keep = set(keep)
        for name, owner in old.items():
            if name in self._written or name in keep or owner != self.verb:
                continue                         # written now, kept, or another verb's
            stale = self.path / name
            if _entry_problem(self.path, name) is None and stale.is_file() \
                    and not stale.is_symlink():
                stale.unlink()
        files = list(self._written) + sorted(k for k in keep if k not in self._written)
        verbs = {n: (old.get(n, self.verb) if n in keep and n not in self._written
                     else self.verb) for n in files}
        for name, owner in old.items():          # the other verbs' files still there
            if name not in verbs and owner != self.verb and _is_plain_file(self.path, name):
                files.append(name)
                verbs[name] = owner
        atomic_write_text(self.path / MANIFEST,
                          json.dumps({"files": files, "verbs": verbs}, indent=1) + "\n")
        if summary_name is not None and summary_name in self._written:
            os.replace(self.staging / summary_name, self.path / summary_name)
        self._committed = True
        self.discard()
        return [n for n in files if verbs[n] == self.verb or n in keep]

    def discard(self):
        """Remove the staging folder (nothing staged reaches the folder); before a
        commit, also the folders made for it if they are empty."""
        if self._staging is not None:
            shutil.rmtree(self._staging, ignore_errors=True)
            self._staging = None
        if not self._committed:
            _remove_empty(self._created)
        self._created = []


def _is_plain_file(folder: Path, name: str) -> bool:
    p = Path(folder) / name
    return _entry_problem(Path(folder), name) is None and p.is_file() and not p.is_symlink()


def _claimed(name: str, claims: Iterable[str]) -> bool:
    """``name`` is one of ``claims`` or under one ending in ``/``."""
    return any(name == c or (c.endswith("/") and name.startswith(c)) for c in claims)


def _missing_folders(p: Path) -> List[Path]:
    """``p`` and its parents that do not exist (not even as a link), deepest first."""
    out = []
    for d in [Path(p)] + list(Path(p).parents):
        if os.path.lexists(d):
            break
        out.append(d)
    return out


def _remove_empty(folders: Iterable[Path]):
    """Remove each of ``folders`` (deepest first) while it is empty; never a link."""
    for d in folders:
        try:
            os.rmdir(d)
        except OSError:
            break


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


def prepare(out, force: bool = False, option: str = "--out", verb: Optional[str] = None,
            claims: Iterable[str] = ()) -> OutputDir:
    """An :class:`OutputDir` for ``out`` written on behalf of ``verb`` (``simulate``,
    ``linearize``, ...; None: :data:`UNKNOWN`), checked now (InputError if not usable).
    A folder that does not exist yet is created for the check and removed again: it is
    made when the first file is staged.  ``claims``: see :class:`OutputDir`."""
    return OutputDir(check_out_path(out, option), force=force, option=option, verb=verb,
                     claims=claims).prepare()


def write_staged(out, write, summary_name: Optional[str] = None, force: bool = False,
                 verb: Optional[str] = None):
    """Run ``write(folder)`` on the staging folder of ``out`` (a path, prepared now for
    ``verb``, or an OutputDir), then move everything it wrote into place,
    ``summary_name`` last.  Returns what ``write`` returned."""
    if not isinstance(out, OutputDir):
        out = prepare(out, force=force, verb=verb)
    try:
        result = write(out.staging)
        out.adopt_all()
        out.commit(summary_name=summary_name)
    finally:
        out.discard()
    return result


def own_files(folder) -> List[str]:
    """The files the tool wrote in ``folder`` (its manifest, every verb's)."""
    return _read_manifest(Path(folder))


def file_verbs(folder) -> Dict[str, str]:
    """{file: the verb that wrote it} for the files the tool wrote in ``folder``
    (:data:`UNKNOWN` for a file of an old manifest whose verb cannot be told)."""
    return _read_owners(Path(folder))


__all__ = [
    "MANIFEST", "OutputDir", "prepare", "strict_json", "atomic_write_text",
    "atomic_write_bytes", "check_out_path", "own_files", "file_verbs", "write_staged",
    "InputError", "UNKNOWN"]


def summary_status(status: str, reason: Optional[str] = None) -> Dict[str, Any]:
    """The ``status`` and ``status_reason`` keys of a summary."""
    if status not in STATUSES:
        raise ValueError(f"status must be one of {STATUSES}, got {status!r}")
    out: Dict[str, Any] = {"status": status}
    out["status_reason"] = reason
    return out


#: what a summary's ``status`` can say.
STATUSES = ("completed", "interrupted", "stopped", "diverged")
