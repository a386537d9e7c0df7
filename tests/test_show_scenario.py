"""``se3drake show-scenario`` writes a file that runs as it is, keeps every ``!Tag`` and
lists every optional key, commented, with its default (issue 20; se3drake.scenarios.show).

The shipped files checked are a few that together hold every tag of the library (the
first test checks that they do, from the files' text, without loading them all)."""

import dataclasses
import re
import typing
from pathlib import Path

import pytest
from pydrake.common.yaml import yaml_load_typed

import se3drake
from se3drake.api.kinds import kind_named, kind_of_file
from se3drake.cli.app import main
from se3drake.scenarios.tracking import Scenario, load_robustness, load_scenario

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
#: every kind, every tag of the library's scenarios, and most optional blocks set.
CHOSEN = ["thesis/fig6_4_coaxial_hil_filter", "thesis/fig5_3_rotation_upright_disturbed",
          "tracking/waypoints_box", "tracking/figure_eight", "tracking/circle_r10_v3",
          "quadrotor_hover", "satellite_reposition", "thesis/fig3_4_path_circle_alpha3",
          "formation/triangle_leader_follower", "formation/line_with_link_delay",
          "design/crazyflie_wind_integral"]


def _tags(text):
    """The tags of a YAML text's lines that are not comments."""
    body = "\n".join(ln.split(" #", 1)[0] for ln in text.splitlines()
                     if not ln.lstrip().startswith("#"))
    return set(re.findall(r"!(\w+)", body))


def _shipped():
    return [p for p in sorted(DIAGRAMS.rglob("*.yaml"))
            if p.relative_to(DIAGRAMS).parts[0] not in ("broken", "vehicles")]


def _file(name):
    return DIAGRAMS / f"{name}.yaml"


def _optional_none(sc):
    """The top-level Optional fields of a scenario left at None."""
    hints = typing.get_type_hints(type(sc))
    return [f.name for f in dataclasses.fields(sc)
            if type(None) in typing.get_args(hints[f.name]) and getattr(sc, f.name) is None]


def test_the_chosen_files_hold_every_tag_of_the_library():
    every = set().union(*(_tags(p.read_text()) for p in _shipped()))
    chosen = set().union(*(_tags(_file(n).read_text()) for n in CHOSEN))
    assert every and every <= chosen, every - chosen


@pytest.mark.parametrize("name", CHOSEN)
def test_shown_file_keeps_the_tags_reloads_equal_and_lists_optional_keys(name, tmp_path):
    path = _file(name)
    kind = kind_of_file(path)
    sc = kind.read(path)
    text = kind.show(sc)
    assert _tags(path.read_text()) <= _tags(text)
    mine = tmp_path / "mine.yaml"
    mine.write_text(text)
    back = se3drake.load_scenario(str(mine))      # validated for a run, nothing uncommented
    assert back == sc
    for key in _optional_none(sc):
        assert re.search(rf"^# {key}: ", text, re.M), key
    if kind.name == "position":
        assert "\n# robustness:\n" in text


def test_show_scenario_without_argument_is_the_embedded_default(capsys):
    assert main(["show-scenario"]) == 0
    out = capsys.readouterr().out
    for line in ("translational: !NestedSaturation", "extraction: !RotationExtraction",
                 "  heading: !ConstantHeading", "tracker: !ModifiedTrace"):
        assert f"\n{line}\n" in out
    assert load_scenario(data=out) == load_scenario(None)      # Figure 5.2
    for key in ("disturbance", "sensors", "estimator", "actuator", "sample_and_hold",
                "reference", "wind", "drag", "controller_model", "robustness"):
        assert re.search(rf"^# {key}: ", out, re.M), key
    assert "# wind: !ConstantWind {velocity: [0.0, 0.0, 0.0]}" in out
    assert "!ConstantWind, !GustWind or !DrydenWind" in out
    assert "  # max_steps: null" in out                    # nested optional keys too


def _example(text, key):
    """The commented example of an optional top-level key, uncommented."""
    lines = text.splitlines()
    starts = [i for i, ln in enumerate(lines)
              if ln == f"# {key}:" or ln.startswith((f"# {key}: !", f"# {key}: {{"))]
    assert starts, key
    i = starts[-1]
    block = [lines[i][2:]]
    for ln in lines[i + 1:]:
        if not ln.startswith("#   "):
            break
        block.append(ln[2:])
    return "\n".join(block) + "\n"


def test_every_commented_example_fits_the_schema():
    text = kind_named("position").show(Scenario())
    for key in _optional_none(Scenario()):
        sc = yaml_load_typed(schema=Scenario, data=text + _example(text, key))
        assert getattr(sc, key) is not None, key
    _, spec = load_robustness(data=text + _example(text, "robustness"))
    assert spec.varied() == {} and spec.tolerance_m == 0.5


def test_a_robustness_block_is_kept_uncommented(tmp_path, capsys):
    f = tmp_path / "r.yaml"
    f.write_text("name: r\nrobustness:\n  mass_scale: [0.9, 1.1]\n  settle_by_s: 5.0\n")
    assert main(["show-scenario", str(f)]) == 0
    out = capsys.readouterr().out
    assert "\nrobustness:\n  mass_scale: [0.9, 1.1]\n" in out and "\n# robustness:\n" not in out
    assert "  # inertia_scale: null" in out                  # its unset ranges, commented
    assert load_robustness(data=out) == load_robustness(f)
