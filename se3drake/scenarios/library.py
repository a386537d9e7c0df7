"""The shipped scenario library: every scenario and vehicle file that comes with the
package, by name, from any folder.

A *name* is a file's path in the library without ``.yaml``: ``thesis/fig5_2_rotation_upside_down``,
``tracking/circle_r10_v3``, ``vehicles/crazyflie``.  The library is ``diagrams/`` of the
repository (its one source), installed with the package as ``se3drake/library``
(:data:`se3drake.core.files.DIAGRAMS`).  ``se3drake scenarios`` lists it; every verb
that takes a scenario file takes a name too (:func:`resolve`): a path that exists is
always the file, so a user's ``thesis/x.yaml`` in the current folder wins over the
shipped one of the same name.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import yaml

from se3drake.core.errors import InputError
from se3drake.core.files import DIAGRAMS
from se3drake.scenarios.vehicles import check_not_vehicle_file, is_vehicle_file


@dataclass(frozen=True)
class Entry:
    """One shipped file: its ``name``, ``kind`` (``scenario`` or ``vehicle``), ``path``
    and one-line ``description``."""

    name: str
    kind: str
    path: Path
    description: str


def _description(path: Path) -> str:
    """The file's ``description:``, else its first comment line."""
    text = path.read_text(encoding="utf-8")
    try:
        doc = yaml.compose(text)
    except yaml.YAMLError:
        doc = None
    if isinstance(doc, yaml.MappingNode):
        for k, v in doc.value:
            if getattr(k, "value", None) == "description" and isinstance(v, yaml.ScalarNode):
                if str(v.value).strip():
                    return str(v.value).strip()
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("#") and s.lstrip("# ").strip():
            return s.lstrip("# ").strip()
    return ""


def name_of(path: Path) -> str:
    """The library name of a shipped file (its path under the library, no ``.yaml``)."""
    return Path(path).relative_to(DIAGRAMS).with_suffix("").as_posix()


def entries() -> List[Entry]:
    """Every shipped file, scenarios first, each group sorted by name."""
    out = []
    for p in sorted(DIAGRAMS.rglob("*.yaml")):
        kind = "vehicle" if is_vehicle_file(p) else "scenario"
        out.append(Entry(name_of(p), kind, p, _description(p)))
    return sorted(out, key=lambda e: (e.kind != "scenario", e.name))


def names(kind: Optional[str] = None) -> List[str]:
    """The shipped names (of one ``kind``, if given)."""
    return [e.name for e in entries() if kind is None or e.kind == kind]


def shipped_path(name) -> Optional[Path]:
    """The shipped file called ``name`` (with or without ``.yaml``, with or without a
    leading ``diagrams/``), or None."""
    parts = Path(str(name)).parts
    if not parts or any(p in ("..", "") for p in parts) or Path(str(name)).is_absolute():
        return None
    if parts[0] == "diagrams":
        parts = parts[1:]
    if not parts:
        return None
    p = DIAGRAMS.joinpath(*parts)
    for cand in (p, p.with_name(p.name + ".yaml")):
        if cand.suffix in (".yaml", ".yml") and cand.is_file():
            return cand
    return None


def resolve(ref):
    """The file a verb's scenario argument means: ``ref`` itself when it exists (or is
    None: the embedded default), else the shipped file of that name; else ``ref``
    unchanged, for the loader to say it is not found (with :func:`not_found_hint`).  A
    shipped file comes back as a str, like the argument: verbs join, print and write it
    to JSON (a Path there was an internal error of compare, montecarlo and robustness)."""
    if ref is None:
        return None
    s = str(ref)
    if Path(s).exists() or s.strip() == "":
        return ref
    hit = shipped_path(s)
    return str(hit) if hit is not None else ref


def not_found_hint(ref) -> str:
    """What to say after "scenario file not found: REF": the closest shipped names."""
    stem = Path(str(ref)).with_suffix("").as_posix()
    if stem.startswith("diagrams/"):
        stem = stem[len("diagrams/"):]
    every = [name_of(p) for p in sorted(DIAGRAMS.rglob("*.yaml"))]   # no file is read
    close = difflib.get_close_matches(stem, every, n=3, cutoff=0.5)
    if not close:
        close = [n for n in every if Path(n).name == Path(stem).name][:3]
    tip = "; `se3drake scenarios` lists the shipped ones by name"
    return (f" (did you mean {', '.join(close)}?{tip})" if close else f" ({tip[2:]})")


def scenario_file(ref):
    """What a scenario argument names, checked once for every verb and the Python API:
    the file itself or the shipped one of that name (:func:`resolve`); InputError if it
    is neither (:func:`check_found`) or a vehicle file, which is no scenario
    (:func:`se3drake.scenarios.vehicles.check_not_vehicle_file`).  None stays None (the
    embedded default)."""
    ref = resolve(ref)
    check_found(ref)
    if ref is not None:
        check_not_vehicle_file(ref)
    return ref


def check_found(ref):
    """InputError naming ``ref`` and the shipped names close to it, when it is neither a
    file nor a shipped name."""
    if ref is not None and not Path(str(ref)).exists() and shipped_path(ref) is None:
        raise InputError(f"scenario file not found: {ref}{not_found_hint(ref)}")
