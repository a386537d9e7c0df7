"""The shipped scenario library (issue 20): installed with the package, reachable by name
from any folder, listed by ``se3drake scenarios``; reports written under ``./analysis``
of an installed package, never into it."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

import se3drake
from se3drake.cli import main
from se3drake.core import files
from se3drake.reports import report as report_module
from se3drake.scenarios import library
from se3drake.scenarios.tracking import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def test_the_wheel_ships_every_file_of_diagrams_and_every_package():
    """pyproject's package list is every package folder and every folder of diagrams/
    (mapped to se3drake.library), and the package data of each library folder is its
    YAML files: every shipped file, nothing else there."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    code = {p.parent.relative_to(ROOT).as_posix().replace("/", ".")
            for p in (ROOT / "se3drake").rglob("__init__.py")}
    folders = {p.parent for p in (ROOT / "diagrams").rglob("*") if p.is_file()}
    library = {".".join(("se3drake.library",) + f.relative_to(ROOT / "diagrams").parts)
               for f in folders}
    assert set(conf["packages"]) == code | library
    assert conf["package-dir"] == {"se3drake.library": "diagrams"}
    assert conf["package-data"] == {name: ["*.yaml"] for name in library}
    shipped = [p for p in (ROOT / "diagrams").rglob("*") if p.is_file()]
    assert shipped and all(p.suffix == ".yaml" for p in shipped)


def test_scenarios_lists_every_shipped_file_with_a_description(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    entries = library.entries()
    assert len(entries) == len(list(files.DIAGRAMS.rglob("*.yaml")))
    for e in entries:
        shown = e.name.split("/", 1)[1] if e.kind == "vehicle" else e.name
        line = next(ln for ln in out.splitlines() if ln.split()[:1] == [shown])
        assert e.description and e.description[:30] in line, e.name
    assert {e.kind for e in entries} == {"scenario", "vehicle"}
    assert "vehicles/crazyflie" in library.names("vehicle")
    assert "vehicles/hover_crazyflie" in library.names("scenario")


def test_a_shipped_name_runs_from_an_empty_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "thesis/fig5_5_quaternion_upright", "--duration", "0.2",
                 "--no-plots", "--out", "o", "--backend", "diagram"]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["scenario"] == "fig5_5_quaternion_upright" and s["status"] == "completed"
    # with or without .yaml and diagrams/, the same file; a file in the folder wins
    for ref in ("thesis/fig5_5_quaternion_upright.yaml",
                "diagrams/thesis/fig5_5_quaternion_upright"):
        assert Path(library.resolve(ref)) == files.DIAGRAMS / "thesis" / \
            "fig5_5_quaternion_upright.yaml"
    (tmp_path / "thesis").mkdir()
    mine = tmp_path / "thesis" / "fig5_5_quaternion_upright.yaml"
    mine.write_text("name: mine\n")
    assert library.resolve("thesis/fig5_5_quaternion_upright.yaml") == \
        "thesis/fig5_5_quaternion_upright.yaml"
    assert se3drake.load_scenario("thesis/fig5_5_quaternion_upright.yaml").name == "mine"
    assert se3drake.load_scenario("thesis/fig5_6_quaternion_upside_down").name == \
        "fig5_6_quaternion_upside_down"


def test_a_name_that_is_not_shipped_says_what_is(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["linearize", "thesis/fig5_6_quaternion", "--out", "o"]) == 2
    err = capsys.readouterr().err
    assert "scenario file not found: thesis/fig5_6_quaternion" in err
    assert "did you mean" in err and "thesis/fig5_6_quaternion_upside_down" in err
    assert not (tmp_path / "o").exists()
    for bad in ("../thesis/fig5_2_rotation_upside_down", "/thesis/x", ""):
        assert library.shipped_path(bad) is None


def test_an_installed_package_writes_its_reports_under_the_current_folder(
        tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(files, "checkout_root", lambda: None)
    assert files.analysis_dir() == tmp_path / "analysis"
    assert files.report_path(None, "analysis/benchmarks.md") == \
        tmp_path / "analysis" / "benchmarks.md"
    assert files.analysis_dir("elsewhere") == tmp_path / "elsewhere"
    # shipped paths name the same files wherever the library is
    p = files.shipped("diagrams/thesis/fig5_2_rotation_upside_down.yaml")
    assert p == files.shipped("thesis/fig5_2_rotation_upside_down.yaml") and p.is_file()
    assert files.shipped_name(p) == "diagrams/thesis/fig5_2_rotation_upside_down.yaml"


def test_report_refuses_a_folder_it_did_not_write(tmp_path, monkeypatch):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(se3drake.InputError, match="did not write"):
        report_module._check_folder(foreign)
    assert (foreign / "notes.txt").read_text() == "keep me"
    assert report_module._check_folder(tmp_path / "new") is False
    marked = tmp_path / "marked"
    marked.mkdir()
    (marked / report_module.MARKER).write_text("")
    (marked / "stability.md").write_text("old")
    assert report_module._check_folder(marked) is False


def test_load_vehicle_reads_a_shipped_vehicle_as_a_scenario_would():
    v = se3drake.load_vehicle("crazyflie")
    sc = load_scenario(data="vehicle: crazyflie\n")
    assert v.mass == sc.vehicle.mass == 0.027
    assert (v.inertia == np.asarray(sc.vehicle.inertia)).all()
    assert v.actuator_type == type(sc.actuator).__name__ == "Quadrotor"
    assert v.actuator_type == "Quadrotor" and v.actuator["gamma"] == sc.actuator.gamma
    assert v.drag["thrust_scaled"] is True
    same = se3drake.load_vehicle(str(files.DIAGRAMS / "vehicles" / "crazyflie.yaml"))
    assert same.mass == v.mass and same.path == v.path
    with pytest.raises(ValueError, match="did you mean crazyflie"):
        se3drake.load_vehicle("crazyfly")
