"""Vehicle parameter sets: ``vehicle: crazyflie`` in a scenario file.

A *vehicle file* (``diagrams/vehicles/<name>.yaml``) holds one vehicle's published
numbers, each with its source in a comment, under at most three top-level keys::

    vehicle:  {mass: ..., inertia: [[...], [...], [...]], gravity: ...}   # required
    actuator: !Quadrotor {gamma: ..., b: ..., I_rz: ..., d: ..., ...}      # optional
    drag:     {rotor_drag: [dx, dy, dz]}                                   # optional

A scenario names one instead of writing its numbers out::

    vehicle: crazyflie                                   # a name in VEHICLES_DIR
    vehicle: my_vehicles/blimp.yaml                      # a path, inside the scenario's folder
    vehicle: {include: crazyflie, mass: 0.030, representation: quaternion}

:func:`expand_vehicle` (on a parsed document) and :func:`expand_vehicle_text` (on YAML
text, for :func:`se3drake.scenarios.tracking.load_scenario` before ``yaml_load_typed``) replace
that value by the file's ``vehicle`` mapping updated by the scenario's own keys (the
include mapping's other keys: a shallow update, so ``inertia`` is replaced whole).

Rules
-----
* **Names and paths.**  A value without a path separator and without a ``.yaml`` /
  ``.yml`` suffix is a *name*, looked up as ``VEHICLES_DIR/<name>.yaml`` (only vehicle
  files count, :func:`vehicle_names`; the hover scenarios beside them do not); it must
  be one of those names.  Anything else is a *path*: relative to ``base_dir`` (the
  scenario file's folder; the current directory when ``base_dir`` is None), ending in
  ``.yaml`` / ``.yml``, and inside that folder once resolved (no absolute path, no
  ``..`` or symbolic link leading out of it; a vehicle file's own ``include`` stays in
  the same folder, a library file's in the library).  Anything else is refused with
  the known names listed, before any file is opened.
* **Actuator.**  If the scenario has no ``actuator`` key and the vehicle file has one, it
  is inserted; a scenario's own ``actuator`` always wins, whole (``actuator: null`` keeps
  a vehicle file's rotors out: the thesis's loop, with u applied directly).
* **Drag.**  The file's ``drag`` mapping is **dropped** by default, because
  :class:`se3drake.scenarios.tracking.Scenario` has no ``drag`` field yet and ``yaml_load_typed``
  rejects unknown keys.  ``include_drag=True`` inserts it as the top-level ``drag`` key
  (unless the scenario has its own), for when the scenario schema carries the rotor/body
  drag model of ``se3drake.blocks.environment.drag``; :func:`vehicle_drag` returns it on its own.
* **Nesting.**  A vehicle file's own ``vehicle`` may itself be ``{include: other, ...}``
  (a variant of another vehicle); cycles are an error.
* **Errors** are :class:`ValueError` with the file and the problem named: an unknown name
  (listing the known names), a path outside the folder, a missing file, a file that is
  not YAML (its line and column, never its text), a file without a ``vehicle:``
  mapping or with other top-level keys.  The caller names the key with
  :func:`reference_error` (``vehicle: ...``, the key path once).

Where ``VEHICLES_DIR`` is
-------------------------
``diagrams/`` is not package data (``pyproject.toml`` packages ``se3drake*`` only), so the
folder is found from the package's location, ``<checkout>/diagrams/vehicles`` (the same
convention as :mod:`se3drake.reports.report`'s ``ROOT``): it works from a source checkout and an
editable install (``pip install -e .``).  ``$SE3DRAKE_VEHICLES_DIR`` overrides it (for a
wheel install, or a private set of vehicles); a missing folder makes a *name* an error
that says so, while paths keep working.

Text round trip
---------------
:func:`expand_vehicle_text` parses with a loader that keeps ``!Tag`` values
(:class:`Tagged`; the ``!Quadrotor {...}`` blocks of a scenario and of a vehicle file)
and writes them back with their tags, keys in their order.  Text with nothing to expand
is returned unchanged (comments and all); expanded text loses the comments.
"""

import os
import re
from pathlib import Path

import yaml

from se3drake.core.errors import InputError
from se3drake.core.files import DIAGRAMS
from se3drake.scenarios.common import did_you_mean
from se3drake.scenarios.validation import _not_regular, read_file_bytes


#: top-level keys a vehicle file may hold.
VEHICLE_FILE_KEYS = ("vehicle", "actuator", "drag")


_DEFAULT_DIR = DIAGRAMS / "vehicles"


def _vehicles_dir():
    env = os.environ.get("SE3DRAKE_VEHICLES_DIR")
    return Path(env).expanduser().resolve() if env else _DEFAULT_DIR


#: the folder names are resolved in (``$SE3DRAKE_VEHICLES_DIR`` at import, else
#: ``<checkout>/diagrams/vehicles``); the functions re-read the variable on each call.
VEHICLES_DIR = _vehicles_dir()


# -- YAML that keeps tags -----------------------------------------------------------------

class Tagged(dict):
    """A ``!Tag {...}`` mapping: a dict with its tag (without the ``!``) in ``.tag``."""

    def __init__(self, tag, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.tag = tag

    def __repr__(self):
        return f"!{self.tag} {dict.__repr__(self)}"

    def __eq__(self, other):
        if not isinstance(other, dict):
            return NotImplemented
        return dict.__eq__(self, other) and getattr(other, "tag", None) == self.tag

    __hash__ = None


class TaggedSequence(list):
    """A ``!Tag [...]`` sequence."""

    def __init__(self, tag, *args):
        super().__init__(*args)
        self.tag = tag


class TaggedScalar(str):
    """A ``!Tag scalar`` (its text kept as written)."""

    def __new__(cls, tag, value):
        s = super().__new__(cls, value)
        s.tag = tag
        return s


class _Loader(yaml.SafeLoader):
    """SafeLoader keeping ``!Tag`` values, reading YAML 1.2 floats (``1e-5``) as floats."""


_FLOAT_12 = re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$")


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def _construct_tagged(loader, suffix, node):
    if isinstance(node, yaml.MappingNode):
        return Tagged(suffix, loader.construct_mapping(node, deep=True))
    if isinstance(node, yaml.SequenceNode):
        return TaggedSequence(suffix, loader.construct_sequence(node, deep=True))
    return TaggedScalar(suffix, loader.construct_scalar(node))


_Loader.add_multi_constructor("!", _construct_tagged)


class _Dumper(yaml.SafeDumper):
    """SafeDumper writing :class:`Tagged` values (and dicts with a ``__tag__`` key, the
    form of ``se3drake.scenarios.common._TagLoader``) back with their tags."""

    def ignore_aliases(self, data):
        return True


def _represent_tagged(dumper, data):
    return dumper.represent_mapping("!" + data.tag, dict(data))


def _represent_dict(dumper, data):
    if "__tag__" in data:
        body = {k: v for k, v in data.items() if k != "__tag__"}
        return dumper.represent_mapping("!" + str(data["__tag__"]), body)
    return dumper.represent_dict(data)


_Dumper.add_representer(Tagged, _represent_tagged)


_Dumper.add_representer(dict, _represent_dict)


_Dumper.add_representer(
    TaggedSequence, lambda d, data: d.represent_sequence("!" + data.tag, list(data)))


_Dumper.add_representer(
    TaggedScalar, lambda d, data: d.represent_scalar("!" + data.tag, str(data)))


def load_yaml(text):
    """Parse YAML text keeping tags (:class:`Tagged`, :class:`TaggedSequence`,
    :class:`TaggedScalar`)."""
    return yaml.load(text, Loader=_Loader)


def dump_yaml(doc):
    """YAML text of a document from :func:`load_yaml` (tags written back, key order
    kept, no line folding)."""
    return yaml.dump(doc, Dumper=_Dumper, sort_keys=False, default_flow_style=None,
                     allow_unicode=True, width=1 << 30)


# -- vehicle files ------------------------------------------------------------------------

def _yaml_problem(e):
    """Where and what of a YAML error, without the file's text (PyYAML's message quotes
    the offending line; a vehicle path may name any file, so nothing of it is shown)."""
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    problem = getattr(e, "problem", None)
    what = f": {problem[:80]}" if isinstance(problem, str) and problem else ""
    return f"not valid YAML{at}{what}"


def _read_mapping(path):
    try:
        # a regular file of at most SE3DRAKE_MAX_FILE_SIZE: a FIFO or a device is
        # refused before it is opened
        raw = read_file_bytes(path, "vehicle file")
    except InputError as e:
        msg = str(e)
        raise ValueError(msg if msg.startswith("vehicle file") else f"vehicle file {msg}") \
            from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"vehicle file {path}: is not UTF-8 text (byte {e.start}); a "
                         "vehicle file is YAML") from None
    try:
        doc = load_yaml(text)
    except yaml.YAMLError as e:
        raise ValueError(f"vehicle file {path}: {_yaml_problem(e)}") from None
    return doc


def is_vehicle_file(path):
    """True when ``path`` is a YAML mapping with a ``vehicle`` key holding a mapping (the
    parameters, or an ``include``) and no top-level keys other than
    :data:`VEHICLE_FILE_KEYS` (a scenario file has ``name``, ``tracker``, ...; a scenario
    of only ``vehicle: crazyflie`` names a vehicle, it is not one).  For the globs over
    ``diagrams/**/*.yaml`` that expect scenarios, and for the verbs, which refuse a
    vehicle file (:func:`check_not_vehicle_file`)."""
    try:
        doc = _read_mapping(path)
    except ValueError:
        return False
    return (isinstance(doc, dict) and isinstance(doc.get("vehicle"), dict)
            and all(k in VEHICLE_FILE_KEYS for k in doc))


def _scenario_using(name):
    """A shipped scenario that includes the library vehicle ``name`` (its library name,
    e.g. ``vehicles/hover_crazyflie``), or None."""
    pattern = re.compile(rf"^vehicle:\s*(?:{re.escape(name)}\s*(?:#.*)?$|\{{\s*include:\s*"
                         rf"{re.escape(name)}\b)", re.M)
    for p in sorted(DIAGRAMS.rglob("*.yaml")):
        try:
            if pattern.search(p.read_text(encoding="utf-8")):
                return p.relative_to(DIAGRAMS).with_suffix("").as_posix()
        except (OSError, UnicodeDecodeError):
            continue
    return None


#: a block-style top-level key (column 0): ``name:``, ``tracker: !ModifiedTrace``, ...
_BLOCK_KEY = re.compile(r"^([A-Za-z_][A-Za-z0-9_-]*)[ \t]*:(?:[ \t]|$)", re.M)


def _in_library(p: Path) -> bool:
    """``p`` is in the vehicles folder (a vehicle file there is one of :func:`vehicle_names`)."""
    try:
        return (p.resolve().parent == _vehicles_dir().resolve()
                and p.suffix == ".yaml" and bool(_NAME.fullmatch(p.stem)))
    except (OSError, RuntimeError):
        return False


def defines_vehicle(path) -> bool:
    """True when ``path`` is a vehicle file in the sense of the verbs: one of the
    library's vehicle files (:func:`vehicle_names`), or a file of only
    :data:`VEHICLE_FILE_KEYS` whose ``vehicle:`` defines a body (both ``mass`` and
    ``inertia``, no ``include``), as the library's do.  A scenario that only overrides
    part of the default vehicle (``vehicle: {mass: 3.0}``) or names one
    (``vehicle: crazyflie``, ``vehicle: {include: hummingbird, mass: 0.7}``) is a
    scenario, not a vehicle file."""
    if path is None:
        return False
    try:
        head = read_file_bytes(path, "scenario file").decode("utf-8", "replace")
    except InputError:
        return False                  # the scenario loader says what is wrong with it
    if any(m.group(1) not in VEHICLE_FILE_KEYS for m in _BLOCK_KEY.finditer(head)):
        return False                  # a block-style top-level key of a scenario: no parse
    if not is_vehicle_file(path):
        return False
    if _in_library(Path(path)):
        return True
    try:
        body = _read_mapping(path)["vehicle"]
    except (ValueError, KeyError, TypeError):
        return False
    return "mass" in body and "inertia" in body and "include" not in body


def check_not_vehicle_file(path):
    """InputError when ``path`` is a vehicle file (:func:`defines_vehicle`) given where a
    scenario is expected: it says what the file is and how a scenario uses it (a vehicle
    file holds no controller, no initial state and no run settings; run as a scenario it
    would fly the default scenario's gains)."""
    if not defines_vehicle(path):
        return
    p = Path(path)
    in_library = _in_library(p)
    if in_library:
        how = f"`vehicle: {p.stem}`"
        example = _scenario_using(p.stem)
        if example is not None:
            how += f" (as {example} does)"
    else:
        how = (f"`vehicle: {p.name}` (a path relative to the scenario's folder) or "
               f"`vehicle: {{include: {p.name}}}`")
    raise InputError(f"{path} is a vehicle file, not a scenario: use it from a scenario "
                     f"with {how}")


def vehicle_names():
    """Sorted names of the vehicle files in the vehicles folder (not the scenarios there)."""
    d = _vehicles_dir()
    if not d.is_dir():
        return []
    return sorted(p.stem for p in d.glob("*.yaml") if is_vehicle_file(p))


#: the file suffixes of a vehicle *path*.
_SUFFIXES = (".yaml", ".yml")


#: a vehicle *name*: letters, digits, ``_``, ``.``, ``-`` (no separator).
_NAME = re.compile(r"[A-Za-z0-9_.-]+")


def _is_name(ref):
    return ("/" not in ref and "\\" not in ref and os.sep not in ref
            and not ref.lower().endswith(_SUFFIXES))


def _known():
    names = vehicle_names()
    return ", ".join(names) if names else "none"


def _refused(ref, why):
    return ValueError(f"{ref!r} {why}; give the name of a vehicle of the library (known "
                      f"vehicles: {_known()}) or a relative path ending in .yaml inside "
                      "the scenario's folder")


def vehicle_path(ref, base_dir=None, root=None):
    """The file a ``vehicle:`` reference designates; ValueError if none (module doc).

    Args:
        ref: a name of the library (:func:`vehicle_names`) or a relative ``.yaml`` path.
        base_dir: the folder a path is relative to (None: the current directory).
        root: the folder a path must stay inside once resolved (symbolic links
            followed); None: ``base_dir``.
    """
    if not isinstance(ref, str) or not ref.strip():
        raise _refused(ref, "is not a vehicle name or file path")
    ref = ref.strip()
    if _is_name(ref):
        d = _vehicles_dir()
        names = vehicle_names()
        if not _NAME.fullmatch(ref) or ref not in names:
            where = (f"in {d}" if d.is_dir() else
                     f"({d} does not exist; set SE3DRAKE_VEHICLES_DIR or give a path)")
            known = ", ".join(names) if names else "none"
            raise ValueError(f"unknown vehicle {ref!r} {where}; known vehicles: {known}"
                             f"{did_you_mean(ref, names)}")
        return d / f"{ref}.yaml"
    if Path(ref).is_absolute() or ref.startswith(("~", "\\")) or re.match(r"[A-Za-z]:", ref):
        raise _refused(ref, "is an absolute path")
    if "\x00" in ref or not ref.lower().endswith(_SUFFIXES):
        raise _refused(ref, "is neither a vehicle name (letters, digits, _ . -) nor a path "
                       "ending in .yaml")
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    top = Path(root) if root is not None else base
    try:
        top = top.resolve()
        p = (base / ref).resolve()
    except (OSError, RuntimeError):          # a symbolic-link loop
        raise _refused(ref, "cannot be resolved (a loop of symbolic links)") from None
    if not p.is_relative_to(top):
        raise _refused(ref, f"leads out of the folder {top} (through '..' or a symbolic "
                       "link)")
    if p.exists() and not p.is_file():        # stat only: a FIFO is never opened
        raise ValueError(f"vehicle file {ref!r} ({p}) is {_not_regular(p.stat().st_mode)}, "
                         "not a vehicle file; give a regular YAML file")
    if not p.is_file():
        raise ValueError(f"vehicle file {ref!r} not found (looked for {p})")
    return p


def load_vehicle_file(path):
    """The checked mapping of a vehicle file (its ``vehicle`` not yet expanded)."""
    doc = _read_mapping(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("vehicle"), dict):
        raise ValueError(f"vehicle file {path}: needs a top-level 'vehicle:' mapping "
                         "(mass, inertia, gravity)")
    extra = [k for k in doc if k not in VEHICLE_FILE_KEYS]
    if extra:
        hint = did_you_mean(extra[0], VEHICLE_FILE_KEYS) if len(extra) == 1 else ""
        raise ValueError(f"vehicle file {path}: unknown top-level key(s) "
                         f"{', '.join(map(str, extra))}{hint} (a vehicle file holds "
                         f"{', '.join(VEHICLE_FILE_KEYS)})")
    if "drag" in doc and doc["drag"] is not None and not isinstance(doc["drag"], dict):
        raise ValueError(f"vehicle file {path}: 'drag:' must be a mapping")
    return doc


def _resolve(ref, base_dir, seen, root=None):
    """(vehicle mapping, actuator or None, drag or None, path) of a reference, with the
    file's own ``vehicle: {include: ...}`` followed (inside ``root``: the scenario's
    folder, or the library for a library file)."""
    if root is None:
        root = base_dir if base_dir is not None else Path.cwd()
    path = vehicle_path(ref, base_dir, root).resolve()
    if path in seen:
        chain = " -> ".join(str(p) for p in (*seen, path))
        raise ValueError(f"include cycle {chain}")
    doc = load_vehicle_file(path)
    vehicle = dict(doc["vehicle"])
    actuator, drag = doc.get("actuator"), doc.get("drag")
    if "include" in vehicle:
        inner = vehicle.pop("include")
        inner_root = _vehicles_dir() if isinstance(ref, str) and _is_name(ref.strip()) \
            else root
        try:
            base, a2, d2, _ = _resolve(inner, path.parent, (*seen, path), inner_root)
        except ValueError as e:
            if str(e).startswith(("vehicle file ", "include cycle ")):
                raise
            raise ValueError(f"vehicle file {path}: vehicle.include: {e}") from None
        base.update(vehicle)
        vehicle = base
        actuator = actuator if "actuator" in doc else a2
        drag = drag if "drag" in doc else d2
    return vehicle, actuator, drag, path


def _reference(value):
    """(reference, overrides) if a ``vehicle`` value asks for expansion, else None."""
    if isinstance(value, str) and not isinstance(value, TaggedScalar):
        return value, {}
    if isinstance(value, dict) and not isinstance(value, Tagged) and "include" in value:
        over = {k: v for k, v in value.items() if k != "include"}
        return value["include"], over
    return None


def needs_expansion(doc):
    """True when a parsed scenario's ``vehicle`` is a name, a path or an include."""
    return isinstance(doc, dict) and _reference(doc.get("vehicle")) is not None


def expand_vehicle(doc: dict, base_dir=None, *, include_drag: bool = False) -> dict:
    """A copy of scenario document ``doc`` with its ``vehicle`` reference expanded (see
    the module doc); ``doc`` itself when there is nothing to expand.

    Args:
        doc: the scenario parsed into Python (:func:`load_yaml`, or any mapping).
        base_dir: the folder relative paths are taken from (the scenario file's);
            None: the current directory.
        include_drag: insert the vehicle file's ``drag`` mapping as the top-level
            ``drag`` key (unless ``doc`` has one); default False: dropped.
    Raises:
        ValueError: unknown name (with the known names), missing or malformed file.
    """
    if not needs_expansion(doc):
        return doc
    ref, over = _reference(doc["vehicle"])
    try:
        vehicle, actuator, drag, _ = _resolve(ref, base_dir, ())
    except ValueError as e:
        if isinstance(doc["vehicle"], dict) and not str(e).startswith(
                ("vehicle file ", "include cycle ")):
            raise ValueError(f"include: {e}") from None      # the include's own value
        raise
    vehicle.update(over)
    out = {}
    for key, value in doc.items():
        out[key] = vehicle if key == "vehicle" else value
    if "actuator" not in doc and actuator is not None:
        out["actuator"] = actuator
    if include_drag and "drag" not in doc and drag is not None:
        out["drag"] = drag
    return out


def reference_error(key: str, e) -> str:
    """``key: problem`` of a ``vehicle:`` reference's error, the key path named once:
    ``vehicle: 'x' is an absolute path ...``, ``vehicle.include: ...``, ``vehicle: file
    /f.yaml: not valid YAML (line 2 ...)`` (not ``vehicle: vehicle file ...``)."""
    msg = str(e)
    for head in (f"{key}: ", f"{key.rsplit('.', 1)[-1]}: "):
        if msg.startswith(head):             # the message names the key already
            msg = msg[len(head):]
    if msg.startswith("include: "):
        return f"{key}.include: {msg[len('include: '):]}"
    if msg.startswith("vehicle file "):
        return f"{key}: file {msg[len('vehicle file '):]}"
    return f"{key}: {msg}"


def vehicle_drag(ref, base_dir=None):
    """The ``drag`` mapping of a vehicle (name or path), or None if the file has none."""
    return _resolve(ref, base_dir, ())[2]


def expand_vehicle_text(text: str, base_dir=None, *, include_drag: bool = False) -> str:
    """:func:`expand_vehicle` on YAML text: the scenario text with its ``vehicle``
    reference written out (tags kept), or ``text`` unchanged when there is nothing to
    expand (or it is not a YAML mapping: the schema loader reports that)."""
    try:
        doc = load_yaml(text)
    except yaml.YAMLError:
        return text
    if not needs_expansion(doc):
        return text
    return dump_yaml(expand_vehicle(doc, base_dir, include_drag=include_drag))
