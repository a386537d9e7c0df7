"""Which kind of scenario a YAML text is, from the keys of its top-level mapping.

Three kinds of scenario file share the ``se3drake`` verbs:

* ``formation`` (:mod:`se3drake.scenarios.formation`): a top-level ``vehicles`` list, or
  ``count`` with ``template``;
* ``path`` (:mod:`se3drake.scenarios.path`): a top-level ``path`` block;
* ``position`` (:mod:`se3drake.scenarios.tracking`): anything else, the position loop of
  Figure 4.1.

The keys are read by parsing the YAML (a safe parse that builds the node tree and
constructs none of the values, so a ``!Tag`` needs no constructor), not by matching
lines, so a file written in flow style (``{vehicles: [...], ...}`` or ``{path: !Circle
{...}, ...}`` on one line), with quoted keys or with comments is recognised as well as
a block-style one.  :func:`scenario_kind` is the one place this is decided;
``is_path_scenario_text`` and ``is_formation_scenario_text`` and the CLI's ``simulate``
and ``show-scenario`` call it; :func:`top_level_keys` also finds a position scenario's
``robustness`` section (:func:`se3drake.scenarios.tracking.load_scenario`).
"""

from pathlib import Path

import yaml

from se3drake.core.errors import InputError
from se3drake.scenarios.validation import read_scenario_text


__all__ = ["KINDS", "top_level_keys", "scenario_kind"]


#: the scenario kinds :func:`scenario_kind` returns.
KINDS = ("position", "path", "formation")


def is_empty_document(text: str) -> bool:
    """The text holds no YAML node (nothing, or comments only): for a scenario, every
    key at its default."""
    try:
        return yaml.compose(text, Loader=yaml.SafeLoader) is None
    except yaml.YAMLError:
        return False


def top_level_keys(text: str) -> frozenset:
    """The (scalar) keys of the YAML document's top-level mapping, block or flow style;
    tags are ignored.  Empty when the text is not one valid YAML document holding a
    mapping: the loader of the kind then reports what is wrong with it."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return frozenset()
    if not isinstance(node, yaml.MappingNode):
        return frozenset()
    return frozenset(key.value for key, _ in node.value if isinstance(key, yaml.ScalarNode))


def scenario_kind(text: str) -> str:
    """``"formation"``, ``"path"`` or ``"position"`` (one of :data:`KINDS`) for a scenario's
    YAML text: a formation has a top-level ``vehicles`` key, or ``count`` and
    ``template``; a path-following scenario a top-level ``path`` key; anything else is a
    position-loop scenario (its loader names any unknown key)."""
    keys = top_level_keys(text)
    if "vehicles" in keys or {"count", "template"} <= keys:
        return "formation"
    if "path" in keys:
        return "path"
    return "position"


def is_formation_scenario_text(text: str) -> bool:
    """True when the YAML text has a top-level ``vehicles`` key, or ``count`` and
    ``template`` (block or flow style: :func:`se3drake.scenarios.kinds.scenario_kind`)."""
    return scenario_kind(text) == "formation"


def is_formation_file(path) -> bool:
    """True for an existing file whose text is a formation scenario (read errors: False,
    the loader of the other kinds reports them)."""
    try:
        if not Path(path).is_file():
            return False
        return is_formation_scenario_text(read_scenario_text(path))
    except (InputError, OSError):
        return False


def is_path_scenario_text(text: str) -> bool:
    """True when the YAML text has a top-level ``path`` key and is not a formation
    (block or flow style: :func:`se3drake.scenarios.kinds.scenario_kind`)."""
    return scenario_kind(text) == "path"
