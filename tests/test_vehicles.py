"""Vehicle parameter sets (diagrams/vehicles/) and their loader (se3drake.scenarios.vehicles)."""

import re
from pathlib import Path

import numpy as np
import pytest

from se3drake.scenarios import vehicles
from se3drake.blocks.vehicle.coaxial_helicopter import CoaxialHelicopter
from se3drake.blocks.vehicle.quadrotor import Quadrotor
from se3drake.scenarios.tracking import load_scenario
from se3drake.scenarios.vehicles import (expand_vehicle, expand_vehicle_text, load_yaml,
                                         vehicle_drag, vehicle_names)

ROOT = Path(__file__).resolve().parents[1]
VEHICLES = ROOT / "diagrams" / "vehicles"
NAMES = ["coaxial_table_6_1", "crazyflie", "hummingbird", "thesis_table_5_1"]
HOVERS = ["hover_crazyflie", "hover_hummingbird"]
FIG5_2 = ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"
FIG6_3 = ROOT / "diagrams/thesis/fig6_3_coaxial_hil.yaml"

#: a complete, valid scenario around a vehicle reference (the loop's stages are irrelevant
#: to the vehicle tests; the rotation-matrix loop accepts any vehicle).
BODY = """name: vehicle_test
vehicle: {ref}
initial:
  position: [0.0, 0.0, 0.0]
  attitude: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
tracker: !ModifiedTrace
  KR: 1.0
  KOmega: 1.0
  a: [0.9, 1.0, 1.1]
"""


def _replace_vehicle_block(text, ref):
    """``text`` with its block-style ``vehicle:`` mapping replaced by ``vehicle: ref``."""
    out, n = re.subn(r"^vehicle:\n(?:[ ]+.*\n)+", f"vehicle: {ref}\n", text, flags=re.M)
    assert n == 1
    return out


def _drop_actuator_block(text):
    out, n = re.subn(r"^actuator: .*\n(?:[ ]+.*\n)+", "", text, flags=re.M)
    assert n == 1
    return out


# -- the files -------------------------------------------------------------------------

def test_the_vehicle_files_are_found_and_the_hover_scenarios_are_not_vehicles():
    assert vehicle_names() == NAMES
    for name in NAMES:
        assert vehicles.is_vehicle_file(VEHICLES / f"{name}.yaml")
    for name in HOVERS:
        assert not vehicles.is_vehicle_file(VEHICLES / f"{name}.yaml")


@pytest.mark.parametrize("name", NAMES)
def test_every_vehicle_file_loads_into_a_valid_scenario(name):
    doc = vehicles.load_vehicle_file(VEHICLES / f"{name}.yaml")
    assert set(doc) <= set(vehicles.VEHICLE_FILE_KEYS)
    sc = load_scenario(data=expand_vehicle_text(BODY.format(ref=name)))
    assert sc.vehicle.mass == doc["vehicle"]["mass"]
    np.testing.assert_array_equal(sc.vehicle.inertia, doc["vehicle"]["inertia"])
    if "actuator" in doc:
        assert type(sc.actuator).__name__ == doc["actuator"].tag
        for key, value in doc["actuator"].items():
            assert getattr(sc.actuator, key) == value, key
    else:
        assert sc.actuator is None


def _number_lines_without_source(text):
    """Lines holding a number in a value (not a key, not a comment) and no ``#``."""
    bad = []
    for i, line in enumerate(text.splitlines(), 1):
        content, hash_, _ = line.partition("#")
        stripped = content.strip()
        if not stripped:
            continue
        value = stripped.split(":", 1)[1] if ":" in stripped and not stripped.startswith("-") \
            else stripped
        if re.search(r"[0-9]", value) and not hash_:
            bad.append(f"{i}: {line}")
    return bad


@pytest.mark.parametrize("name", NAMES)
def test_every_number_in_a_vehicle_file_has_its_source_in_a_comment(name):
    text = (VEHICLES / f"{name}.yaml").read_text()
    assert _number_lines_without_source(text) == []
    # The check itself catches a bare number, in a mapping and in a list row.
    assert _number_lines_without_source("vehicle:\n  mass: 2.0\n") == ["2:   mass: 2.0"]
    assert _number_lines_without_source("  - [1.0, 0.0]\n") == ["1:   - [1.0, 0.0]"]
    assert _number_lines_without_source("  K5: 0.1  # Table 6.3\n  a: true\n") == []


def test_the_table_5_1_file_is_the_thesis_scenarios_vehicle():
    text = FIG5_2.read_text()
    expanded = expand_vehicle_text(_replace_vehicle_block(text, "thesis_table_5_1"), FIG5_2.parent)
    assert load_scenario(data=expanded) == load_scenario(FIG5_2)


def test_the_table_6_1_file_is_the_figure_6_3_scenarios_vehicle_and_actuator():
    text = _drop_actuator_block(_replace_vehicle_block(
        FIG6_3.read_text(), "{include: coaxial_table_6_1, representation: euler}"))
    assert "actuator" not in load_yaml(text)
    sc = load_scenario(data=expand_vehicle_text(text, FIG6_3.parent))
    ref = load_scenario(FIG6_3)
    assert isinstance(sc.actuator, CoaxialHelicopter)
    assert sc == ref
    assert sc.vehicle.mass == pytest.approx(sc.actuator.body_mass + sc.actuator.moving_mass)


@pytest.mark.parametrize("vehicle", ["crazyflie", "hummingbird"])
def test_the_hover_scenarios_fly_the_vehicle_files_numbers(vehicle):
    """hover_NAME.yaml says ``vehicle: NAME``: its loaded vehicle and rotors are the
    vehicle file's, number for number."""
    path = VEHICLES / f"hover_{vehicle}.yaml"
    assert re.search(rf"^vehicle: {vehicle}\b", path.read_text(), flags=re.M)
    hover = load_scenario(path)
    doc = load_yaml((VEHICLES / f"{vehicle}.yaml").read_text())
    assert hover.vehicle.mass == doc["vehicle"]["mass"]
    assert hover.vehicle.inertia == [list(map(float, r)) for r in doc["vehicle"]["inertia"]]
    assert isinstance(hover.actuator, Quadrotor)
    for key, value in doc["actuator"].items():
        assert getattr(hover.actuator, key) == value, key


# -- expansion -------------------------------------------------------------------------

def test_expansion_by_name_include_with_override_and_tags_survive():
    by_name = expand_vehicle_text(BODY.format(ref="crazyflie"))
    assert "!Quadrotor" in by_name and "!ModifiedTrace" in by_name
    sc = load_scenario(data=by_name)
    assert sc.vehicle.mass == 0.027 and isinstance(sc.actuator, Quadrotor)
    assert sc.actuator.gamma == 2.3e-08 and sc.tracker.KR == 1.0

    over = expand_vehicle_text(BODY.format(
        ref="{include: crazyflie, mass: 0.030, representation: quaternion}").replace(
        "tracker: !ModifiedTrace\n  KR: 1.0\n  KOmega: 1.0\n  a: [0.9, 1.0, 1.1]\n",
        "tracker: !QuaternionPD {KQ: 0.002, KOmega: 0.0004}\n"
        "extraction: !QuaternionExtraction {}\n"))
    sc = load_scenario(data=over)
    assert sc.vehicle.mass == 0.030 and sc.vehicle.representation == "quaternion"
    assert sc.vehicle.inertia[2][2] == 29.261652e-6
    assert type(sc.tracker).__name__ == "QuaternionPD"
    assert type(sc.extraction).__name__ == "QuaternionExtraction"


def test_the_scenarios_own_actuator_wins_and_null_keeps_the_rotors_out():
    own = BODY.format(ref="crazyflie") + "actuator: !Quadrotor {d: 0.05}\n"
    assert load_scenario(data=expand_vehicle_text(own)).actuator.d == 0.05
    none = BODY.format(ref="crazyflie") + "actuator: null\n"
    assert load_scenario(data=expand_vehicle_text(none)).actuator is None


def test_drag_is_dropped_unless_asked_for():
    doc = load_yaml(BODY.format(ref="hummingbird"))
    assert "drag" not in expand_vehicle(doc)
    with_drag = expand_vehicle(doc, include_drag=True)
    assert with_drag["drag"] == {"rotor_drag": [0.14247, 0.14247, 0.0], "thrust_scaled": True}
    assert vehicle_drag("crazyflie")["rotor_drag"][2] == pytest.approx(6.9982e-3)
    assert vehicle_drag("thesis_table_5_1") is None
    assert "drag:" in expand_vehicle_text(BODY.format(ref="crazyflie"), include_drag=True)


def test_nothing_to_expand_returns_the_text_unchanged():
    text = FIG5_2.read_text()
    assert expand_vehicle_text(text) is text
    doc = load_yaml(text)
    assert expand_vehicle(doc) is doc
    assert expand_vehicle_text("not: [valid") == "not: [valid"
    assert expand_vehicle_text("") == ""


def test_paths_are_relative_to_the_scenario_and_files_may_include_others(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "heavy.yaml").write_text(
        "vehicle:\n  include: crazyflie  # the base\n  mass: 0.040  # a test number\n")
    sc = load_scenario(data=expand_vehicle_text(BODY.format(ref="sub/heavy.yaml"), tmp_path))
    assert sc.vehicle.mass == 0.040 and sc.vehicle.inertia[0][0] == 16.571710e-6
    assert isinstance(sc.actuator, Quadrotor)        # inherited from the included file
    with pytest.raises(ValueError, match="not found"):
        expand_vehicle_text(BODY.format(ref="sub/missing.yaml"), tmp_path)


def test_unknown_names_list_the_known_ones():
    with pytest.raises(ValueError) as e:
        expand_vehicle_text(BODY.format(ref="crazyfly"))
    msg = str(e.value)
    assert "'crazyfly'" in msg and all(n in msg for n in NAMES)
    with pytest.raises(ValueError, match="unknown vehicle 'hover_crazyflie'"):
        expand_vehicle_text(BODY.format(ref="hover_crazyflie"))   # a scenario, not a vehicle


def test_malformed_vehicle_files_are_refused(tmp_path):
    (tmp_path / "novehicle.yaml").write_text("actuator: !Quadrotor {d: 0.1}\n")
    with pytest.raises(ValueError, match="needs a top-level 'vehicle:' mapping"):
        expand_vehicle_text(BODY.format(ref="novehicle.yaml"), tmp_path)
    (tmp_path / "extra.yaml").write_text("vehicle: {mass: 1.0}\ntracker: !ModifiedTrace {}\n")
    with pytest.raises(ValueError, match="unknown top-level key"):
        expand_vehicle_text(BODY.format(ref="extra.yaml"), tmp_path)
    (tmp_path / "a.yaml").write_text("vehicle: {include: b.yaml}\n")
    (tmp_path / "b.yaml").write_text("vehicle: {include: a.yaml}\n")
    with pytest.raises(ValueError, match="include cycle"):
        expand_vehicle_text(BODY.format(ref="a.yaml"), tmp_path)


def test_the_vehicles_folder_can_be_moved(tmp_path, monkeypatch):
    (tmp_path / "blimp.yaml").write_text("vehicle: {mass: 3.0}  # test\n")
    monkeypatch.setenv("SE3DRAKE_VEHICLES_DIR", str(tmp_path))
    assert vehicle_names() == ["blimp"]
    assert load_scenario(data=expand_vehicle_text(BODY.format(ref="blimp"))).vehicle.mass == 3.0
    monkeypatch.setenv("SE3DRAKE_VEHICLES_DIR", str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="does not exist"):
        expand_vehicle_text(BODY.format(ref="crazyflie"))


# -- the hover scenarios ---------------------------------------------------------------

@pytest.mark.parametrize("name", HOVERS)
def test_the_hover_scenarios_are_asymptotically_stable(name):
    """The linearisation `se3drake linearize` reports (stability.linearize_scenario)."""
    from se3drake.studies.stability import linearize_scenario
    sc = load_scenario(VEHICLES / f"{name}.yaml")
    rep = linearize_scenario(sc)
    assert rep["verdict"] == "asymptotically stable"
    # measured with the vehicle files' rotor drag: -1.325 (crazyflie), -1.351 (hummingbird) 1/s
    assert rep["spectral_abscissa"] < -1.2
    assert len(rep["eigenvalues"]) == 16                   # 12 of the body, 4 rotor speeds
    # Without the rotors and the drag the design holds exactly: (s + 2)^2 per axis, and the
    # attitude poles of J s^2 + K_Omega s + K_R (A - a_i) (pitch: omega_n = 15 rad/s,
    # zeta = 0.8).
    sc.actuator = None
    sc.drag = None
    bare = linearize_scenario(sc)
    assert bare["prediction_max_deviation"] < 1e-6
    lam = np.array(bare["eigenvalues"])
    assert np.max(lam[:, 0]) == pytest.approx(-2.0, abs=1e-6)
    J = np.asarray(sc.vehicle.inertia)
    wn = np.sqrt(2.0 * sc.tracker.KR / ((J[0, 0] + J[1, 1]) / 2))
    zeta = sc.tracker.KOmega / (2 * wn * (J[0, 0] + J[1, 1]) / 2)
    assert wn == pytest.approx(15.0, rel=0.01) and zeta == pytest.approx(0.8, rel=0.01)
