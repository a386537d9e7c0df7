"""A misspelt key is named with its key path and the closest valid keys ("did you
mean"), and an error about a ``vehicle:`` reference names the key path once (issue 20)."""

import pytest

from se3drake.cli.app import main
from se3drake.scenarios.formation import load_formation
from se3drake.scenarios.path import load_path_scenario
from se3drake.scenarios.tracking import load_scenario


def _message(load, text):
    with pytest.raises(ValueError) as e:
        load(data=text)
    return str(e.value)


@pytest.mark.parametrize("text,where,hint", [
    ("tracker: !ModifiedTrace {KRR: 1.0}\n", "tracker.KRR: unknown key for ModifiedTrace",
     "did you mean KR?"),
    ("initail: {position: [0.0, 0.0, 0.0]}\n", "initail: unknown key for Scenario",
     "did you mean initial?"),
    ("vehicle: {Mas: 2.0}\n", "vehicle.Mas: unknown key for Vehicle", "did you mean mass?"),
    ("simulation: {max_stpes: 10}\n", "simulation.max_stpes: unknown key",
     "did you mean max_steps or max_step?"),
    ("robustnes: {mass_scale: [0.9, 1.1]}\n", "robustnes: unknown key for Scenario",
     "did you mean robustness?"),
    ("robustness: {mass_scal: [0.9, 1.1]}\n", "robustness.mass_scal: unknown key",
     "did you mean mass_scale?"),
    ("tracker: !ModifiedTrac {KR: 1.0}\n", "unknown tag !ModifiedTrac at tracker (line 1)",
     "did you mean !ModifiedTrace?"),
])
def test_a_misspelt_key_gets_the_closest_valid_one(text, where, hint):
    msg = _message(load_scenario, text)
    assert where in msg and hint in msg
    assert "known " in msg                    # the full list is still given
    assert msg.count("<yaml string>") == 1


def test_nothing_close_means_no_suggestion():
    msg = _message(load_scenario, "zzzzzz: 1\n")
    assert "zzzzzz: unknown key for Scenario" in msg and "did you mean" not in msg


def test_path_and_formation_keys_get_suggestions_too():
    msg = _message(load_path_scenario, "path: !HorizontalCircle {radious: 5.0}\n")
    assert "path.radious: unknown key for HorizontalCircle; did you mean radius?" in msg
    msg = _message(load_formation, "name: f\nvehicles:\n  - offst: [0.0, 0.0, 0.0]\n")
    assert "vehicles[0].offst: unknown key for FormationMember; did you mean offset?" in msg


def _cli_error(capsys, tmp_path, text, name="s.yaml"):
    f = tmp_path / name
    f.write_text(text)
    assert main(["show-scenario", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.count(str(f)) == 1, err
    return err


@pytest.mark.parametrize("text,expected", [
    ("vehicle: crazyfli\n", "s.yaml: vehicle: unknown vehicle 'crazyfli'"),
    ("vehicle: {include: crazyfli, mass: 0.03}\n",
     "s.yaml: vehicle.include: unknown vehicle 'crazyfli'"),
    ("vehicle: missing.yaml\n", "s.yaml: vehicle: file 'missing.yaml' not found"),
    ("vehicle: bad.yaml\n", "s.yaml: vehicle: file "),
    ("name: f\nvehicles:\n  - vehicle: crazyfli\n",
     "s.yaml: vehicles[0].vehicle: unknown vehicle 'crazyfli'"),
])
def test_a_vehicle_reference_error_names_the_key_path_once(capsys, tmp_path, text, expected):
    (tmp_path / "bad.yaml").write_text("vehicle: {mass: 1.0\n  x: [1\n")
    err = _cli_error(capsys, tmp_path, text)
    assert expected in err
    assert "vehicle: vehicle" not in err and err.count("vehicle:") <= 1, err
    if "crazyfli'" in expected:
        assert err.endswith("did you mean crazyflie?")


def test_a_robustness_error_names_the_file_once(capsys, tmp_path):
    err = _cli_error(capsys, tmp_path, "robustness: {mass_scale: [1.2, 0.9]}\n")
    assert "robustness.mass_scale" in err
