"""The manifest of an output folder: which files the tool wrote there and which verb wrote
each, the checks that keep a run from deleting files it did not write, and the pseudo
filesystems an output folder must not be placed on.

The manifest is JSON: ``{"files": [name, ...], "verbs": {name: verb, ...}}``.  ``files``
lists every file se3drake wrote in the folder (any verb); ``verbs`` names the verb that
wrote each (``simulate``, ``linearize``, ``delay-margin``, ``compare``, ``montecarlo``,
``robustness``).  A manifest written before ``verbs`` existed (only ``files``) was written
by one verb, which replaced the whole folder: its entries are attributed to the verb whose
summary it lists (:data:`LEGACY_SUMMARIES`), or, when it lists none or several of them,
to :data:`UNKNOWN`, an owner any verb may replace and none removes.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Dict, Iterable, List, Optional

from se3drake.core.errors import InputError


#: the manifest of the files the tool wrote in a folder.
MANIFEST = ".se3drake-files.json"


_STAGING_PREFIX = ".se3drake-staging-"


#: the owner of a file whose verb is not known (a manifest older than the ``verbs`` field
#: that names no summary, or a file written by :func:`se3drake.core.outputs.prepare`
#: without a verb): any verb may replace such a file, none removes it as stale (only
#: a writer without a verb, whose own files they are).
UNKNOWN = "unknown"


#: the summary each verb writes last: how the files of a manifest without ``verbs`` (one
#: verb's, the folder's writer then replaced everything) are attributed to their verb.
LEGACY_SUMMARIES = {"summary.json": "simulate", "stability.json": "linearize",
                    "delay_margin.json": "delay-margin", "comparison.json": "compare",
                    "montecarlo.json": "montecarlo", "robustness.json": "robustness"}


def _name_problem(name) -> Optional[str]:
    """Why ``name`` is not a plain relative file path (``a/b.csv``: no ``..``, ``.`` or
    empty component, not absolute, no NUL), or None."""
    if not isinstance(name, str):
        return f"is a {type(name).__name__}, not a file name"
    if name == "":
        return "is empty"
    if "\x00" in name:
        return "holds a NUL character"
    if name.startswith("/") or os.path.isabs(name):
        return "is an absolute path"
    parts = name.split("/")
    if ".." in parts:
        return "climbs out of the folder (a '..' component)"
    if any(part in ("", ".") for part in parts):
        return "is not a plain relative path (an empty or '.' component)"
    return None


def _entry_problem(folder: Path, name) -> Optional[str]:
    """Why the file ``name`` (relative to ``folder``) may not be replaced or removed by
    the tool, or None: not a plain relative path, a symlink, under a symlinked folder,
    or resolving outside ``folder``."""
    why = _name_problem(name)
    if why is not None:
        return why
    parts = name.split("/")
    cur = Path(folder)
    for i, part in enumerate(parts):
        cur = cur / part
        try:
            st = os.lstat(cur)
        except (FileNotFoundError, NotADirectoryError):
            break                       # absent: nothing there to replace or remove
        except OSError as e:
            return f"cannot be checked ({e.strerror})"
        if stat.S_ISLNK(st.st_mode):
            return ("is a symlink" if i == len(parts) - 1 else
                    f"goes through the symlink {'/'.join(parts[:i + 1])}")
        if i < len(parts) - 1 and not stat.S_ISDIR(st.st_mode):
            break                       # under a file: cannot exist
    real_folder = os.path.realpath(folder)
    real = os.path.realpath(os.path.join(folder, name))
    if os.path.commonpath([real_folder, real]) != real_folder:
        return "resolves outside the folder"
    return None


def _load_manifest(folder: Path):
    """``(entries, verbs, why)``: the manifest's ``files`` list as it is (not checked),
    the verb of each entry that is a string (:func:`_entry_verbs`), and why the manifest
    cannot be used (None when it is absent or readable)."""
    mf = Path(folder) / MANIFEST
    try:
        st = os.lstat(mf)
    except (FileNotFoundError, NotADirectoryError):
        return [], {}, None
    except OSError as e:
        return [], {}, f"cannot be read ({e.strerror})"
    if stat.S_ISLNK(st.st_mode):
        return [], {}, "is a symlink, not a manifest se3drake wrote"
    if not stat.S_ISREG(st.st_mode):
        return [], {}, "is not a regular file"
    try:
        data = json.loads(mf.read_text(encoding="utf-8"))
    except OSError as e:
        return [], {}, f"cannot be read ({e.strerror})"
    except ValueError:                  # JSONDecodeError, UnicodeDecodeError
        return [], {}, "is not valid JSON"
    if not isinstance(data, dict) or not isinstance(data.get("files"), list):
        return [], {}, 'has no "files" list'
    verbs = data.get("verbs")
    if verbs is not None and not (isinstance(verbs, dict) and all(
            isinstance(k, str) and isinstance(v, str) and v for k, v in verbs.items())):
        return [], {}, 'has a "verbs" field that is not a mapping of file names to verbs'
    return data["files"], _entry_verbs(data["files"], verbs), None


def _entry_verbs(entries, verbs: Optional[Dict[str, str]]) -> Dict[str, str]:
    """{entry: the verb that wrote it} for the string entries: from ``verbs`` (an entry
    it does not name is :data:`UNKNOWN`) or, for a manifest without it, the verb whose
    summary the entries list (:data:`LEGACY_SUMMARIES`; none or several: UNKNOWN)."""
    names = [n for n in entries if isinstance(n, str)]
    if verbs is None:
        found = {LEGACY_SUMMARIES[n] for n in names if n in LEGACY_SUMMARIES}
        owner = found.pop() if len(found) == 1 else UNKNOWN
        return {n: owner for n in names}
    return {n: verbs.get(n, UNKNOWN) for n in names}


def _read_manifest(folder: Path) -> List[str]:
    """The manifest's entries that the tool may replace or remove (plain relative paths
    of files under ``folder``, not through a symlink); any other entry is left out."""
    return list(_read_owners(folder))


def _read_owners(folder: Path) -> Dict[str, str]:
    """{entry: the verb that wrote it} for the manifest's entries that the tool may
    replace or remove (as :func:`_read_manifest`), in the manifest's order."""
    entries, verbs, _ = _load_manifest(folder)
    return {n: verbs[n] for n in entries
            if _entry_problem(Path(folder), n) is None and n != MANIFEST}


def _check_manifest(folder: Path, option: str = "--out"):
    """``(own, why)``: the manifest's entries and why it cannot be used (corrupt: None
    when fine); InputError naming the manifest and the entry if an entry is not a plain
    relative path of a file under ``folder``."""
    entries, _, why = _load_manifest(folder)
    for i, name in enumerate(entries):
        bad = _entry_problem(Path(folder), name)
        if bad is not None:
            raise InputError(
                f"{option} {folder}: the manifest {Path(folder) / MANIFEST} lists "
                f"files[{i}] = {name!r}, which {bad}; se3drake only replaces or removes "
                "plain relative paths under the folder: remove that entry (or the "
                "manifest) and rerun")
    return [str(n) for n in entries], why


def _walk_files(folder: Path):
    """Relative paths of everything in ``folder`` but folders, recursively, symlinks
    (to files or folders) included and never followed; the staging folders left out."""
    out = []

    def walk(d: Path, rel: str):
        try:
            entries = sorted(os.scandir(d), key=lambda e: e.name)
        except OSError:
            return
        for e in entries:
            r = f"{rel}{e.name}"
            if not rel and e.name.startswith(_STAGING_PREFIX):
                continue
            if e.is_dir(follow_symlinks=False):
                walk(Path(e.path), r + "/")
            else:
                out.append(r)

    walk(Path(folder), "")
    return out


def _foreign_files(folder: Path, own: Iterable[str]) -> List[str]:
    """Files (relative paths, recursively; a symlink counts as a file) in ``folder``
    that the manifest does not list."""
    own = set(own) | {MANIFEST}
    out = []
    for rel in _walk_files(folder):
        if rel not in own:
            out.append(rel)
            if len(out) > 5:      # enough to refuse and to name a few
                break
    return out


def _pseudo_filesystem(p: Path) -> Optional[str]:
    """The kernel pseudo-filesystem (``/proc``, ``/sys``, ``/dev``) ``p`` would be in
    (after symlinks), or None."""
    real = os.path.realpath(p)
    for root in _PSEUDO_ROOTS:
        if real == root or real.startswith(root + "/"):
            if root == "/dev" and (real == "/dev/shm" or real.startswith("/dev/shm/")):
                return None             # tmpfs: an ordinary place for files
            return root
    try:                                # the same kinds of filesystem mounted elsewhere
        best, kind = "", None
        with open("/proc/self/mounts", encoding="utf-8", errors="replace") as f:
            for line in f:
                fields = line.split()
                if len(fields) < 3:
                    continue
                mnt = fields[1].replace("\\040", " ")
                if (real == mnt or real.startswith(mnt.rstrip("/") + "/")) \
                        and len(mnt) >= len(best):
                    best, kind = mnt, fields[2]
        if kind in _PSEUDO_FS_TYPES:
            return f"{best} ({kind})"
    except OSError:
        pass
    return None


_PSEUDO_ROOTS = ("/proc", "/sys", "/dev")


_PSEUDO_FS_TYPES = {"proc", "sysfs", "devtmpfs", "devpts", "cgroup", "cgroup2", "debugfs",
                    "securityfs", "tracefs", "pstore", "bpf", "configfs", "fusectl",
                    "mqueue", "binfmt_misc", "efivarfs", "nsfs"}
