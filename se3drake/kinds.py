"""Which kind of scenario a YAML text is, from the keys of its top-level mapping.

Three kinds of scenario file share the ``se3drake`` verbs:

* ``formation`` (:mod:`se3drake.formation_scenario`): a top-level ``vehicles`` list, or
  ``count`` with ``template``;
* ``path`` (:mod:`se3drake.path_scenario`): a top-level ``path`` block;
* ``position`` (:mod:`se3drake.scenario`): anything else, the position loop of
  Figure 4.1.

The keys are read by parsing the YAML (a safe parse that builds the node tree and
constructs none of the values, so a ``!Tag`` needs no constructor), not by matching
lines, so a file written in flow style (``{vehicles: [...], ...}`` or ``{path: !Circle
{...}, ...}`` on one line), with quoted keys or with comments is recognised as well as
a block-style one.  :func:`scenario_kind` is the one place this is decided;
``is_path_scenario_text`` and ``is_formation_scenario_text`` and the CLI's ``simulate``
and ``show-scenario`` call it; :func:`top_level_keys` also finds a position scenario's
``robustness`` section (:func:`se3drake.scenario.load_scenario`).
"""

import yaml

__all__ = ["KINDS", "top_level_keys", "scenario_kind"]

#: the scenario kinds :func:`scenario_kind` returns.
KINDS = ("position", "path", "formation")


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
