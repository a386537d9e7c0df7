"""The text of ``se3drake show-scenario``: a scenario as a YAML file that runs as it is,
keeps every ``!Tag`` and lists every optional key, commented, with its default.

Drake's ``yaml_dump_typed`` writes what loads back, but it leaves out the tag of a
union's first variant (``translational: !NestedSaturation`` comes out as
``translational:``, which ``yaml_load_typed`` reads as the first variant anyway) and every
``Optional`` key left at None, so a copied file neither shows the tag syntax nor what
else a scenario can hold.  :func:`show_text` writes the file itself, from the dataclass
schema:

* every key with its value, in the schema's order; a value of a union field (a
  ``typing.Union`` of blocks, optional or not) always with its tag, written as a block
  (``key: !Tag`` and its fields below, ``key: !Tag {}`` when it has none); lists in
  flow style when they fit on a line;
* every ``Optional`` key left at None as comments at its place: the field's
  documentation (the ``#:`` comments of its dataclass, or the ``Attributes:`` section of
  its docstring), then ``# key: ...`` with a typical value, the block's own defaults
  (``# wind: !ConstantWind {velocity: [0.0, 0.0, 0.0]}``), and the tags the key accepts;
  a plain optional value (a number, a list) shows ``# key: null``, its default, and what
  it takes.  Uncommenting a line gives a key the loader accepts (whether the scenario
  then passes its checks depends on the rest, e.g. ``wind`` needs ``drag``).

Reloading the text gives a scenario equal to the one shown (floats are written with
``repr``, which round-trips).  Extra top-level blocks the schema does not hold (the
``robustness:`` ranges of a position-loop file) are appended by the caller with
:func:`block_text` or :func:`commented_block_text`.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
import re
import textwrap
import typing
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import yaml

from se3drake.scenarios.kinds import top_level_keys
from se3drake.scenarios.robustness import RobustnessSpec, parse_spec, split_robustness
from se3drake.scenarios.tune import TuneSpec, parse_tune, split_tune
from se3drake.scenarios.validation import read_scenario_text

#: lines longer than this are written in block style (a list: one row per line).
WIDTH = 96
_INDENT = "  "


# -- the schema -------------------------------------------------------------------------

def _union_parts(hint) -> Tuple[List[Any], bool]:
    """(the non-None alternatives of ``hint``, whether None is allowed)."""
    if typing.get_origin(hint) is Union:
        args = typing.get_args(hint)
        return [a for a in args if a is not type(None)], type(None) in args
    return [hint], False


def _is_tagged(hint) -> bool:
    """Whether a value of ``hint`` is written with its tag: a union of two or more blocks."""
    parts, _ = _union_parts(hint)
    return len(parts) > 1 and all(dataclasses.is_dataclass(p) for p in parts)


def _hints(cls) -> Dict[str, Any]:
    return typing.get_type_hints(cls)


_DOC_CACHE: Dict[type, Dict[str, str]] = {}


def field_docs(cls) -> Dict[str, str]:
    """{field: its documentation} of a dataclass: the ``#:`` comment lines above a field,
    a comment at the end of its line, or its entry in the docstring's ``Attributes:``."""
    if cls in _DOC_CACHE:
        return _DOC_CACHE[cls]
    docs: Dict[str, str] = {}
    names = {f.name for f in dataclasses.fields(cls)}
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        source = ""
    pending: List[str] = []
    for line in source.splitlines():
        s = line.strip()
        if s.startswith("#:"):
            pending.append(s[2:].strip())
            continue
        m = re.match(r"([A-Za-z_]\w*)\s*:", s)
        if m and m.group(1) in names and m.group(1) not in docs:
            tail = s.split("#", 1)[1].strip() if "#" in s and not pending else ""
            text = " ".join(pending) or tail
            if text and not text.startswith("noqa"):
                docs[m.group(1)] = text
        pending = []
    attrs = re.split(r"\n\s*Attributes:\s*\n", inspect.getdoc(cls) or "", maxsplit=1)
    if len(attrs) == 2:
        current, base = None, None
        for line in attrs[1].splitlines():
            if not line.strip():
                break                                  # the end of the section
            depth = len(line) - len(line.lstrip())
            base = depth if base is None else base
            m = re.match(r"(\w+(?:\s*,\s*\w+)*)\s*:\s*(.*)", line.strip())
            if depth == base and m:
                current = [n.strip() for n in m.group(1).split(",")]
                for n in current:
                    if n in names and n not in docs:
                        docs[n] = m.group(2).strip()
            elif depth > base and current and len(current) == 1 and current[0] in docs:
                docs[current[0]] += " " + line.strip()
    _DOC_CACHE[cls] = docs
    return docs


# -- values -------------------------------------------------------------------------------

def _plain(value):
    """numpy scalars and arrays as Python numbers and lists."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def scalar_text(value) -> str:
    """One YAML scalar: a number as PyYAML writes it (``repr``, which round-trips, with the
    ``.0`` YAML 1.1 needs before an exponent), a string quoted when needed."""
    value = _plain(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value != value:
            return ".nan"
        if value in (float("inf"), float("-inf")):
            return ".inf" if value > 0 else "-.inf"
        text = repr(value).lower()
        return text.replace("e", ".0e", 1) if "." not in text and "e" in text else text
    if value is None:
        return "null"
    return _string_text(str(value))


@functools.lru_cache(maxsize=1024)
def _string_text(value: str) -> str:
    if "\n" in value or not value.isprintable():
        return json.dumps(value)          # a JSON string is a YAML double-quoted scalar
    text = yaml.safe_dump(value, default_flow_style=True, width=float("inf"),
                          allow_unicode=True)
    if text.endswith("\n...\n"):
        text = text[:-5]
    return text.strip()


def _tag_of(value, hint) -> str:
    return f"!{type(value).__name__}" if _is_tagged(hint) else ""


def _fields(value) -> List[Tuple[str, Any, Any]]:
    hints = _hints(type(value))
    return [(f.name, getattr(value, f.name), hints[f.name])
            for f in dataclasses.fields(value)]


def _item_hint(hint):
    parts, _ = _union_parts(hint)
    args = typing.get_args(parts[0])
    return args[0] if args else Any


def flow_text(value, hint=Any, nulls: bool = False) -> str:
    """``value`` in YAML flow style (a block as ``!Tag {key: value, ...}``; its optional
    keys left at None left out, or written ``key: null`` with ``nulls``)."""
    value = _plain(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        body = ", ".join(f"{k}: {flow_text(v, h, nulls)}" for k, v, h in _fields(value)
                         if v is not None or nulls)
        tag = _tag_of(value, hint)
        return f"{tag} {{{body}}}" if tag else f"{{{body}}}"
    if isinstance(value, (list, tuple)):
        inner = _item_hint(hint)
        return "[" + ", ".join(flow_text(v, inner, nulls) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{scalar_text(k)}: {flow_text(v)}"
                               for k, v in value.items()) + "}"
    return scalar_text(value)


def _is_block(value) -> bool:
    return dataclasses.is_dataclass(value) and not isinstance(value, type)


# -- block style ----------------------------------------------------------------------------

def _comment(lines: Sequence[str], indent: str) -> List[str]:
    return [f"{indent}# {ln[len(indent):]}" if ln.startswith(indent) else f"{indent}# {ln}"
            for ln in lines]


def _doc_lines(doc: str, indent: str) -> List[str]:
    width = max(40, WIDTH - len(indent) - 2)
    return [f"{indent}# {ln}" for ln in textwrap.wrap(doc, width)]


def _type_words(hint) -> str:
    """What a plain optional value takes, in words."""
    parts, _ = _union_parts(hint)
    h = parts[0]
    origin = typing.get_origin(h)
    if origin is list:
        inner = typing.get_args(h)[0] if typing.get_args(h) else Any
        if typing.get_origin(inner) is list:
            return "a matrix (a list of rows)"
        return {float: "a list of numbers", int: "a list of integers",
                str: "a list of strings"}.get(inner, "a list")
    return {float: "a number", int: "an integer", str: "a string",
            bool: "true or false"}.get(h, getattr(h, "__name__", str(h)))


def optional_lines(key: str, hint, indent: str = "", doc: str = "") -> List[str]:
    """The comment lines of an optional key left at None: its documentation, a typical
    value (a block's defaults), the tags it accepts."""
    parts, _ = _union_parts(hint)
    out = _doc_lines(doc, indent) if doc else []
    blocks = [p for p in parts if dataclasses.is_dataclass(p)]
    if not blocks:
        out.append(f"{indent}# {key}: null    # unset by default; or {_type_words(hint)}")
        return out
    example = blocks[0]()
    tags = " or ".join(", ".join("!" + b.__name__ for b in blocks).rsplit(", ", 1))
    what = (f"one of {tags}; e.g. !{blocks[0].__name__} with its defaults:"
            if len(blocks) > 1 else "e.g. with its defaults:")
    out += _doc_lines(f"{key}: unset by default; {what}", indent)
    one = f"{key}: {flow_text(example, hint, nulls=True)}"
    if len(indent) + 2 + len(one) <= WIDTH:
        out.append(f"{indent}# {one}")
    else:
        out += _comment(field_lines(key, example, hint, indent, optional_comments=False,
                                    nulls=True), indent)
    return out


def field_lines(key: str, value, hint, indent: str = "", *,
                optional_comments: bool = True, doc: str = "",
                nulls: bool = False) -> List[str]:
    """The lines of ``key: value`` at ``indent`` (block style).  An optional key left at
    None: its comment lines (``optional_comments``), ``key: null`` with its documentation
    at the end of the line (``nulls``), or nothing."""
    value = _plain(value)
    _, nullable = _union_parts(hint)
    if value is None:
        if nullable and optional_comments:
            return optional_lines(key, hint, indent, doc)
        if nullable and not nulls:
            return []
        return [f"{indent}{key}: null" + (f"    # {doc}" if doc else "")]
    if _is_block(value):
        tag = _tag_of(value, hint)
        head = f"{indent}{key}:" + (f" {tag}" if tag else "")
        body = mapping_lines(value, indent + _INDENT, optional_comments=optional_comments,
                             nulls=nulls)
        if not any(not ln.lstrip().startswith("#") for ln in body):
            head += " {}"                  # only comments below: the mapping is empty
        return [head] + body
    if isinstance(value, (list, tuple)):
        inner = _item_hint(hint)
        if value and all(_is_block(v) for v in value):
            out = [f"{indent}{key}:"]
            for v in value:
                out += _list_item_lines(v, inner, indent, optional_comments)
            return out
        one = f"{indent}{key}: {flow_text(value, hint)}"
        if len(one) <= WIDTH or not value:
            return [one]
        return [f"{indent}{key}:"] + [f"{indent}- {flow_text(v, inner)}" for v in value]
    return [f"{indent}{key}: {flow_text(value, hint)}"]


def _list_item_lines(value, hint, indent, optional_comments) -> List[str]:
    tag = _tag_of(value, hint)
    body = mapping_lines(value, indent + _INDENT, optional_comments=optional_comments)
    real = [i for i, ln in enumerate(body) if not ln.lstrip().startswith("#")]
    if tag or not real:
        return [f"{indent}- " + (tag or "{}") + (" {}" if tag and not real else "")] + body
    first = real[0]
    return (body[:first] + [f"{indent}- " + body[first][len(indent) + 2:]] + body[first + 1:])


def mapping_lines(value, indent: str = "", *, optional_comments: bool = True,
                  nulls: bool = False) -> List[str]:
    """The lines of a dataclass's fields at ``indent``."""
    docs = field_docs(type(value)) if optional_comments or nulls else {}
    out: List[str] = []
    for key, v, hint in _fields(value):
        out += field_lines(key, v, hint, indent, optional_comments=optional_comments,
                           doc=docs.get(key, ""), nulls=nulls)
    return out


def show_text(sc, *, header: Optional[str] = None, extra: Sequence[str] = ()) -> str:
    """The YAML text of a scenario dataclass (module doc): ``header`` as comment lines
    first, ``extra`` (lines of more top-level keys) last."""
    lines = [f"# {ln}" if ln else "#" for ln in (header or "").splitlines()]
    lines += mapping_lines(sc)
    lines += list(extra)
    return "\n".join(lines) + "\n"


def block_text(key: str, value, doc: str = "") -> List[str]:
    """The lines of a top-level ``key:`` block (a dataclass) the schema does not hold."""
    return _doc_lines(doc, "") + field_lines(key, value, type(value))


def commented_block_text(key: str, value, doc: str = "") -> List[str]:
    """The same block, every line commented (an optional top-level block left out); its
    own optional keys as ``key: null`` with their documentation."""
    return _doc_lines(doc, "") + [f"# {ln}" for ln in
                                   field_lines(key, value, type(value),
                                               optional_comments=False, nulls=True)]


def header_for(kind: str) -> str:
    return (f"A {kind} scenario with every key and its value (defaults filled in); it runs "
            "as it is.\nOptional keys left out are listed commented, with their default "
            "and the tags they take:\nuncomment one (and edit it) to use it.")


# -- the position loop's robustness: block ------------------------------------------------

ROBUSTNESS_DOC = ("robustness: the parameter ranges 'se3drake robustness' samples (only that "
                  "verb reads them; [lo, hi] per varied parameter, null: not varied).")


def read_robustness(path) -> Optional["RobustnessSpec"]:
    """The ``robustness:`` block of a position-loop file (None: the file has none).  The
    file has been loaded (and the block checked) by ``load_scenario`` already."""
    if path is None:
        return None
    text = read_scenario_text(path)
    if "robustness" not in top_level_keys(text):
        return None
    _, snippet = split_robustness(text, str(path))
    return parse_spec(snippet, str(path))


TUNE_DOC = ("tune: what 'se3drake tune' minimises, over which runs and under which limits "
            "(only that verb reads it; se3drake.scenarios.tune).")


def read_tune_block(path) -> Optional["TuneSpec"]:
    """The ``tune:`` block of a position-loop file (None: the file has none)."""
    if path is None:
        return None
    text = read_scenario_text(path)
    if "tune" not in top_level_keys(text):
        return None
    return parse_tune(split_tune(text, str(path))[1], str(path))


def show_position_text(sc, robustness: Optional["RobustnessSpec"] = None,
                       tune: Optional["TuneSpec"] = None) -> str:
    """``show-scenario`` of a position-loop scenario: :func:`show_text` and the file's
    ``robustness:`` and ``tune:`` blocks (None: the block, commented, with its
    defaults)."""
    if robustness is not None:
        extra = block_text("robustness", robustness, ROBUSTNESS_DOC)
    else:
        extra = commented_block_text("robustness", RobustnessSpec(), ROBUSTNESS_DOC
                                     + " Unset by default: nothing varied; e.g.:")
    if tune is not None:
        extra = extra + block_text("tune", tune, TUNE_DOC)
    else:
        extra = extra + commented_block_text("tune", TuneSpec(), TUNE_DOC
                                             + " Unset by default: these defaults:")
    return show_text(sc, header=header_for("position-loop"), extra=extra)
