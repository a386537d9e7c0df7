"""Every block a scenario file can name, run through ``se3drake simulate`` (issue 18).

The members are DISCOVERED from the schemas: :func:`tagged_unions` walks the dataclass
fields of the three scenario kinds (position loop, path following, formation) and every
dataclass they hold, and yields each member of each ``Union`` of two or more blocks (the
``!Tag`` choices of the YAML files: references, winds, headings, translational stages,
extractions, trackers, estimators, disturbances, actuators, paths, ...).  A block added to
a schema later is therefore run here without editing this file, except that
:func:`test_every_discovered_member_has_a_case` fails until :data:`CASES` says how to
configure it (its fields, and what else the file needs with it).

Each case starts from a shipped scenario of its kind (:data:`BASES`), puts the member in
its place, writes the file to ``tmp_path`` and runs ``se3drake.cli.app.main(["simulate", ...,
"--duration", "0.3"])`` in-process: exit 0, a summary.json with ``status: completed`` and
a finite final error.

Backend: ``--backend diagram``, measured for 0.3 s runs (in-process, this machine): the
diagram backend takes 0.6-2 s per position or path case (6 s for the stiff coaxial rotor
loop) and about 2.3 s per three-vehicle formation case; the compiled backend takes
about 1.5 s per position case with a warm cache, but with a cold one (a fresh
SE3DRAKE_CACHE_DIR, as on CI) tracing and compiling dominate: 2.4 s for the Helix
position case, 7.5 s for a formation case, once per distinct loop, and nearly every case
here is a distinct loop.  The compiled path of the shipped scenarios is
tests/test_compiled.py's.
"""

import dataclasses
import json
import math
import typing
from pathlib import Path
from typing import NamedTuple, Optional, Union

import pytest

from se3drake.cli.app import main
from se3drake.scenarios.formation import FormationScenario
from se3drake.scenarios.path import PathScenario
from se3drake.scenarios.tracking import Scenario
from se3drake.scenarios.vehicles import Tagged, dump_yaml, load_yaml

ROOT = Path(__file__).resolve().parents[1]
BACKEND = "diagram"
DURATION = "0.3"

#: scenario kind: (schema, shipped file the cases start from, its final-error key).
BASES = {
    "position": (Scenario, "diagrams/thesis/fig5_2_rotation_upside_down.yaml",
                 "final_position_error_m"),
    "path": (PathScenario, "diagrams/thesis/fig3_4_path_circle_alpha3.yaml",
             "final_path_error_m"),
    "formation": (FormationScenario, "diagrams/formation/line_with_link_delay.yaml",
                  "final_formation_error_m"),
}


def tagged_unions(schema, path=(), seen=frozenset()):
    """(path, member class) for each member of each Union of two or more classes reachable
    from ``schema``'s fields.  ``path`` is a tuple of steps: a field name, ``"[]"`` (every
    item of a list) or ``"!Tag"`` (through that member of a Union)."""
    origin, args = typing.get_origin(schema), typing.get_args(schema)
    if origin is Union:
        classes = [a for a in args if a is not type(None)]
        for c in classes:
            if len(classes) > 1:
                yield path, c
                yield from tagged_unions(c, path + ("!" + c.__name__,), seen)
            else:
                yield from tagged_unions(c, path, seen)
    elif origin in (list, tuple, dict):
        for a in args:
            yield from tagged_unions(a, path + ("[]",), seen)
    elif dataclasses.is_dataclass(schema) and schema not in seen:
        hints = typing.get_type_hints(schema)
        for f in dataclasses.fields(schema):
            yield from tagged_unions(hints[f.name], path + (f.name,), seen | {schema})


def path_text(path):
    """("extraction", "!RotationExtraction", "heading") -> "extraction(!RotationExtraction).heading"."""
    out = ""
    for step in path:
        out += (f"({step})" if step.startswith("!") else step if step == "[]" or not out
                else "." + step)
    return out


def discovered():
    """{(kind, path text, tag): path steps} for every member of every union."""
    found = {}
    for kind, (schema, _, _) in BASES.items():
        for path, cls in tagged_unions(schema):
            found[(kind, path_text(path), cls.__name__)] = path
    return found


class Case(NamedTuple):
    """How to use one member: ``value`` is its YAML (the tag and the few fields it needs);
    ``also`` sets other keys the file needs with it ({key: YAML}), relative to the mapping
    that holds the member ("tracker", "vehicle.representation"), or to the file's top
    with a leading "/" ("/reference")."""
    value: str
    also: Optional[dict] = None


QUATERNION = {"vehicle.representation": "quaternion"}
EULER = {"vehicle.representation": "euler"}       # a formation member's Euler tracker needs it
EXTRACTIONS = {
    "RotationExtraction": Case("!RotationExtraction {}"),
    "QuaternionExtraction": Case("!QuaternionExtraction {}",
                                 {"tracker": "!QuaternionPD {}", **QUATERNION}),
    "EulerExtraction": Case("!EulerExtraction {}", {"tracker": "!EulerTracker {}", **EULER}),
}
HEADINGS = {
    "ConstantHeading": Case("!ConstantHeading {direction: [0.0, 1.0, 0.0]}"),
    "LookAtPoint": Case("!LookAtPoint {point: [10.0, 5.0, 0.0]}"),
    "YawReference": Case("!YawReference {}", {"/reference": "!Hover {}"}),
}
TRACKERS = {
    "ModifiedTrace": Case("!ModifiedTrace {}"),
    "QuaternionPD": Case("!QuaternionPD {}", {"extraction": "!QuaternionExtraction {}",
                                              **QUATERNION}),
    "LeeGeometric": Case("!LeeGeometric {}"),
    "EulerTracker": Case("!EulerTracker {}", {"extraction": "!EulerExtraction {}", **EULER}),
}
REFERENCES = {
    "Hover": Case("!Hover {}"),
    "Waypoints": Case("!Waypoints {points: [[1.0, 1.0, 1.0], [0.0, 0.0, -1.0]], "
                      "times: [0.0, 4.0]}"),
    "Circle": Case("!Circle {}"),
    "FigureEight": Case("!FigureEight {}"),
    # the README's example
    "Helix": Case("!Helix {center: [0, 0, -2], radius: 3, speed: 2, climb_rate: 0.5}"),
}
DRAG = {"/drag": "{rotor_drag: [0.3, 0.3, 0.0]}"}

#: {(kind, path text): {tag: Case}}.
CASES = {
    ("position", "translational"): {"NestedSaturation": Case("!NestedSaturation {}"),
                                    "SaturatedPD": Case("!SaturatedPD {}"),
                                    "IntegralNestedSaturation":
                                        Case("!IntegralNestedSaturation {}")},
    ("position", "extraction"): EXTRACTIONS,
    ("position", "extraction(!RotationExtraction).heading"): HEADINGS,
    ("position", "tracker"): TRACKERS,
    ("position", "disturbance"): {"RandomWrench": Case("!RandomWrench {}"),
                                  "WrenchPulse": Case("!WrenchPulse {}")},
    ("position", "estimator"): {"ComplementaryFilter": Case("!ComplementaryFilter {}"),
                                "MeasuredState": Case("!MeasuredState {}")},
    ("position", "actuator"): {
        # the vehicle's mass (2 kg) is the body's plus the moving mass; the slowest case
        # (its rotor loop is stiff: 850 steps in 0.3 s, as in the shipped Chapter 6 files)
        "CoaxialHelicopter": Case("!CoaxialHelicopter {body_mass: 1.5, moving_mass: 0.5}"),
        "Quadrotor": Case("!Quadrotor {}"),
        "Satellite": Case("!Satellite {}"),
        "UnderwaterVehicle": Case("!UnderwaterVehicle {}"),
    },
    ("position", "reference"): REFERENCES,
    ("position", "wind"): {"ConstantWind": Case("!ConstantWind {velocity: [2.0, 0.0, 0.0]}",
                                                DRAG),
                           "GustWind": Case("!GustWind {}", DRAG),
                           "DrydenWind": Case("!DrydenWind {}", DRAG)},
    ("path", "path"): {"HorizontalCircle": Case("!HorizontalCircle {radius: 10.0, "
                                                "height: 20.0}"),
                       "TiltedCircle": Case("!TiltedCircle {radius: 10.0}"),
                       "Ellipse": Case("!Ellipse {a: 10.0, b: 8.0}")},
    ("formation", "vehicles[].extraction"): EXTRACTIONS,
    ("formation", "vehicles[].extraction(!RotationExtraction).heading"): HEADINGS,
    ("formation", "vehicles[].tracker"): TRACKERS,
    ("formation", "reference"): REFERENCES,
}


#: block options beyond a member's defaults that change what the block computes: each
#: runs once more through the CLI like a member (its Case: the member with the option).
#: the attitude trackers' integral action runs with the torque it removes (com_offset).
COM_OFFSET = {"/com_offset": "{offset: [0.02, 0.03, 0.0]}"}
OPTION_CASES = {
    ("position", "actuator", "Quadrotor"): {
        "allocation: priority": Case("!Quadrotor {allocation: priority}"),
    },
    ("position", "tracker", "ModifiedTrace"): {
        "integral: KI": Case("!ModifiedTrace {integral: {KI: 100.0}}", COM_OFFSET)},
    ("position", "tracker", "QuaternionPD"): {
        "integral: KI": Case("!QuaternionPD {integral: {KI: 60.0}}",
                             {"extraction": "!QuaternionExtraction {}", **QUATERNION,
                              **COM_OFFSET})},
    ("position", "tracker", "LeeGeometric"): {
        "integral: KI": Case("!LeeGeometric {integral: {KI: 100.0}}", COM_OFFSET)},
    ("position", "tracker", "EulerTracker"): {
        # the base's J = 1.2416 I with Table 6.3's K3 = K4 = 0.017 needs a small c
        "integral: KI": Case("!EulerTracker {integral: {KI: 0.002, MI: [0.02, 0.02, 0.02], "
                             "c: 0.05}}", {"extraction": "!EulerExtraction {}", **EULER})},
}


def known():
    return {(kind, where, tag) for (kind, where), members in CASES.items() for tag in members}


def test_every_discovered_member_has_a_case():
    found = set(discovered())
    assert found - known() == set(), "members of the schemas without a Case in CASES"
    assert known() - found == set(), "Cases for members the schemas no longer hold"
    # the walk does find the blocks of every kind, the nested heading included
    tags = {tag for _, _, tag in found}
    assert {"Helix", "YawReference", "DrydenWind", "UnderwaterVehicle", "Ellipse",
            "EulerTracker"} <= tags


def _yaml_value(text):
    return load_yaml("v: " + text)["v"]


def _put(node, steps, value):
    """Set ``value`` at ``steps`` in a loaded document ("[]": in every item; "!Tag": the
    mapping there gets that tag, its fields kept if it already has it)."""
    step, rest = steps[0], steps[1:]
    if step == "[]":
        for item in node:
            _put(item, rest, value)
        return
    if not rest:
        node[step] = value
        return
    child = node.get(step)
    if rest[0].startswith("!"):
        tag, rest = rest[0][1:], rest[1:]
        if not (isinstance(child, Tagged) and child.tag == tag):
            child = Tagged(tag, child if isinstance(child, dict) and not
                           isinstance(child, Tagged) else {})
            node[step] = child
        if rest:
            _put(child, rest, value)
        return
    if not isinstance(child, (dict, list)):
        node[step] = child = {}
    _put(child, rest, value)


def scenario_text(kind, steps, case):
    """The base file of ``kind`` with ``case`` in the place ``steps``."""
    doc = load_yaml((ROOT / BASES[kind][1]).read_text())
    _put(doc, steps, _yaml_value(case.value))
    container = steps[:-1]
    for key, value in (case.also or {}).items():
        where = tuple(key[1:].split(".")) if key.startswith("/") else \
            container + tuple(key.split("."))
        _put(doc, where, _yaml_value(value))
    return dump_yaml(doc)


def run_cli(path, out, *extra):
    return main(["simulate", str(path), "--out", str(out), "--duration", DURATION,
                 "--no-plots", "--backend", BACKEND, *extra])


def check_summary(out, kind):
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed", summary.get("status_reason")
    assert summary["status_reason"] is None
    error = summary[BASES[kind][2]]
    assert isinstance(error, float) and math.isfinite(error), error
    assert summary["duration_s"] > 0.0
    return summary


MEMBERS = sorted(discovered().items())


@pytest.mark.parametrize("key,steps", MEMBERS, ids=[f"{k}:{w}:{t}" for (k, w, t), _ in MEMBERS])
def test_every_member_simulates(key, steps, tmp_path, capsys):
    kind, where, tag = key
    case = CASES.get((kind, where), {}).get(tag)
    if case is None:
        pytest.fail(f"no Case for {kind} {where} !{tag}: add one to CASES")
    text = scenario_text(kind, steps, case)
    assert f"!{tag}" in text
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(text)
    out = tmp_path / "out"
    code = run_cli(scenario, out)
    err = capsys.readouterr().err
    assert code == 0, f"exit {code}:\n{err}\n--- {scenario.name}:\n{text}"
    assert "internal error" not in err and "Traceback" not in err
    summary = check_summary(out, kind)
    if where == "reference":
        assert summary.get("reference", tag) == tag


OPTIONS = sorted((key, text, case) for key, cases in OPTION_CASES.items()
                 for text, case in cases.items())


@pytest.mark.parametrize("key,option,case", OPTIONS,
                         ids=[f"{k}:{w}:{t}:{o}" for (k, w, t), o, _ in OPTIONS])
def test_every_block_option_simulates(key, option, case, tmp_path, capsys):
    kind, where, tag = key
    steps = dict(MEMBERS)[key]
    text = scenario_text(kind, steps, case)
    assert f"!{tag}" in text and option.split(":")[0] in text
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(text)
    out = tmp_path / "out"
    code = run_cli(scenario, out)
    err = capsys.readouterr().err
    assert code == 0, f"exit {code}:\n{err}\n--- {scenario.name}:\n{text}"
    summary = check_summary(out, kind)
    if tag == "Quadrotor":
        assert summary["allocation"] == option.split(": ")[1]


# -- kind recognition: flow-style files (se3drake.scenarios.kinds) --------------------------------

FLOW_PATH = (
    "{name: flow_path, vehicle: {mass: 2.0, inertia: [1.2416, 1.2416, 1.2416]}, "
    "path: !HorizontalCircle {radius: 10.0, height: 20.0, speed: 3.0}, "
    "initial: {position: [0.0, 10.0, 20.0], velocity: [-1.0, 0.0, 0.0], zeta: 19.62}}\n")
FLOW_FORMATION = (
    "{name: flow_formation, vehicles: ["
    "{initial: {position: [1.0, 1.0, 0.0]}, offset: [0.0, 0.0, 0.0]}, "
    "{initial: {position: [-1.0, 2.0, -1.0]}, offset: [-2.0, 0.0, 0.0], "
    "tracker: !LeeGeometric {}}], "
    "graph: {kind: leader_follower, leader: 0, edges: [[1, 0]]}, "
    "target: {position: [0.0, 0.0, -2.0]}}\n")
FLOW_TEMPLATE = (
    "{name: flow_template, count: 2, template: {tracker: !ModifiedTrace {}}, "
    "overrides: [{offset: [1.0, 0.0, 0.0], initial: {position: [1.0, 0.0, 0.0]}}, "
    "{offset: [-1.0, 0.0, 0.0], initial: {position: [-1.0, 1.0, 0.0]}}], "
    "graph: {kind: consensus, kappa: 0.5, symmetric: true, edges: [[0, 1]]}}\n")


@pytest.mark.parametrize("text,kind", [
    (FLOW_PATH, "path"),
    (FLOW_FORMATION, "formation"),
    (FLOW_TEMPLATE, "formation"),
    ("{name: flow_position, target_position: [0.0, 0.0, -1.0]}", "position"),
    ("# a comment\n'path': !Ellipse {a: 3.0, b: 2.0}\n", "path"),
    ('"vehicles":\n  - {offset: [0, 0, 0]}\n', "formation"),
    ("count: 2\n", "position"),                        # count without template
    ("name: x\ndescription: |\n  path: in a text block\n", "position"),
    ("extraction: !RotationExtraction {heading: !YawReference {}}\nreference: !Hover {}\n",
     "position"),
    ("[1, 2]\n", "position"), ("{unclosed: [\n", "position"),   # the loader says why
])
def test_scenario_kind_reads_the_top_level_keys(text, kind):
    from se3drake.scenarios.kinds import is_formation_scenario_text
    from se3drake.scenarios.kinds import scenario_kind
    from se3drake.scenarios.kinds import is_path_scenario_text
    assert scenario_kind(text) == kind
    assert is_path_scenario_text(text) == (kind == "path")
    assert is_formation_scenario_text(text) == (kind == "formation")


def test_flow_style_path_file_simulates(tmp_path, capsys):
    f = tmp_path / "flow_path.yaml"
    f.write_text(FLOW_PATH)
    out = tmp_path / "out"
    assert run_cli(f, out) == 0, capsys.readouterr().err
    assert "path-following" in capsys.readouterr().err
    summary = check_summary(out, "path")
    assert summary["scenario"] == "flow_path"
    assert f.read_text() == FLOW_PATH                   # the input is left as it was


def test_flow_style_formation_file_simulates(tmp_path, capsys):
    f = tmp_path / "flow_formation.yaml"
    f.write_text(FLOW_FORMATION)
    out = tmp_path / "out"
    assert run_cli(f, out) == 0, capsys.readouterr().err
    summary = check_summary(out, "formation")
    assert summary["scenario"] == "flow_formation" and summary["num_vehicles"] == 2


def test_flow_style_template_formation_is_shown_as_a_formation(tmp_path, capsys):
    f = tmp_path / "flow_template.yaml"
    f.write_text(FLOW_TEMPLATE)
    assert main(["show-scenario", str(f)]) == 0, capsys.readouterr().err
    shown = capsys.readouterr().out
    assert "vehicles:" in shown and "flow_template" in shown
    assert shown.count("offset:") == 2


# -- the Helix (reference.py): Circle's closed form plus a climb ----------------------

def test_helix_is_the_circle_plus_a_climb():
    from se3drake.blocks.reference.analytic import Circle, Helix
    fields = dict(center=[1.0, -2.0, -3.0], radius=3.0, speed=2.0, phase=0.4, direction=-1.0,
                  yaw_mode="tangent", yaw=0.1)
    c, h = Circle(**fields).check(), Helix(**fields, climb_rate=0.5).check()
    assert h.angular_rate == c.angular_rate == -2.0 / 3.0
    assert Helix(period=4.0).angular_rate == Circle(period=4.0).angular_rate
    for t in (0.0, 0.7, 5.0):
        jc, jh = c.jet(t), h.jet(t)
        assert jh[2] == pytest.approx(jc[2] - 0.5 * t) and jh[5] == -0.5
        jh[2], jh[5] = jc[2], jc[5]
        assert jh == pytest.approx(jc, abs=1e-15)
    assert not isinstance(h, Circle)          # a law of its own (tag !Helix)
    with pytest.raises(ValueError, match=r"Helix\.radius must be > 0"):
        Helix(radius=0.0).check()


def test_first_lap_of_a_helix_is_one_turn():
    """simulate.first_lap_time (where every !Helix run failed: AttributeError
    'angular_rate'); the README's helix through the CLI is a case of
    test_every_member_simulates."""
    from se3drake.blocks.reference.analytic import Circle, Helix
    from se3drake.run.summary import first_lap_time
    helix = Helix(center=[0, 0, -2], radius=3, speed=2, climb_rate=0.5)
    assert first_lap_time(helix) == pytest.approx(2 * math.pi * 3 / 2)
    assert first_lap_time(Helix(period=7.0, direction=-1.0)) == pytest.approx(7.0)
    assert first_lap_time(helix) == first_lap_time(Circle(center=[0, 0, -2], radius=3,
                                                          speed=2))


def test_flow_style_robustness_section_is_found_and_refused_clearly(tmp_path, capsys):
    """The robustness section is found by the same top-level keys (it was a line match,
    so a flow-style one was "robustness: unknown key for Scenario")."""
    f = tmp_path / "flow_robustness.yaml"
    f.write_text("{name: x, robustness: {samples: 3}}\n")
    assert main(["show-scenario", str(f)]) == 2
    err = capsys.readouterr().err
    assert str(f) in err and "write 'robustness:' as a block" in err, err
    assert len(err.strip().splitlines()) == 1 and "unknown key" not in err
