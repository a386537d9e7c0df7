"""The public Python API (se3drake.api.verbs through the facade): the verbs' results
agree with the layers below them, and the README's tour runs as written."""

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed

import se3drake as s
from se3drake.run.simulate import run
from se3drake.scenarios.tracking import load_scenario as load_position
from se3drake.studies.stability import linearize_scenario

ROOT = Path(__file__).resolve().parents[1]
FIG5_2 = ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"


def _complex_set(z, digits=6):
    return sorted((round(float(np.real(w)), digits), round(float(np.imag(w)), digits))
                  for w in np.asarray(z))


def test_the_facade_exports_the_models_and_the_verbs():
    from se3drake import (CoaxialHelicopter, Quadrotor, Satellite,  # noqa: F401
                          UnderwaterVehicle, actuated_vehicle, linearize, load_scenario,
                          simulate)
    assert callable(simulate) and callable(linearize)     # functions, not modules
    assert simulate.__module__ == "se3drake.api.verbs"
    for name in ("compare", "delay_margin", "monte_carlo", "robustness", "SimulationResult",
                 "LinearizationResult", "build_position_loop", "Quadrotor"):
        assert name in s.__all__
    assert [n for n in s.__all__ if n != "__version__" and not hasattr(s, n)] == []


@pytest.fixture(scope="module")
def simulated():
    return s.simulate(str(FIG5_2), duration=2.0)


def test_simulate_a_file_is_the_run_of_the_layer_below(simulated):
    res = simulated
    assert res.kind == "position" and res.status == "completed"
    R = res.R
    assert R.shape == (len(res.t), 3, 3)
    assert np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3), atol=1e-6)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-6)
    ref = run(load_position(FIG5_2), duration=2.0)
    assert res.t[-1] == pytest.approx(2.0)
    for a, b in ((res.x, ref.x), (res.v, ref.v), (res.R, ref.R), (res.Omega, ref.Omega)):
        assert np.allclose(a[-1], b[-1], atol=1e-9)
    assert res.summary["final_position_error_m"] == pytest.approx(
        float(np.linalg.norm(ref.x[-1])), rel=1e-9)


def test_simulate_write_writes_what_the_command_writes(simulated, tmp_path):
    summary = simulated.write(tmp_path / "out", plots=False)
    on_disk = json.loads((tmp_path / "out/summary.json").read_text())
    assert on_disk["final_position_error_m"] == pytest.approx(summary["final_position_error_m"])
    assert (tmp_path / "out/trajectory.csv").is_file()


def test_linearize_a_file_gives_the_reports_eigenvalues_as_complex(tmp_path):
    lz = s.linearize(str(FIG5_2))
    rep = linearize_scenario(load_position(FIG5_2))
    assert np.iscomplexobj(lz.eigenvalues) and np.iscomplexobj(lz.spurious_eigenvalues)
    assert _complex_set(lz.eigenvalues) == _complex_set(
        [complex(a, b) for a, b in rep["eigenvalues"]])
    assert np.all(lz.eigenvalues.real < 0) and lz.stable
    assert lz.verdict == "asymptotically stable" and lz.spectral_abscissa < 0
    assert lz.predicted_eigenvalues is not None and len(lz.modes) == len(lz.eigenvalues)
    lz.write(tmp_path / "lin")
    assert json.loads((tmp_path / "lin/stability.json").read_text())["eigenvalues"] \
        == rep["eigenvalues"]
    assert (tmp_path / "lin/pole_map.png").is_file()


def _readme_tour():
    text = (ROOT / "README.md").read_text()
    section = text.split("## A tour of the Python API", 1)[1].split("\n## ", 1)[0]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_readme_tour_runs_and_agrees_with_the_scenario(tmp_path, monkeypatch, capsys):
    code = _readme_tour()
    assert "s.build_position_loop(" in code and "s.linearize(loop).eigenvalues" in code
    monkeypatch.chdir(tmp_path)
    (tmp_path / "diagrams").symlink_to(ROOT / "diagrams")
    ns = {}
    exec(compile(code, "README.md (tour)", "exec"), ns)
    # the loop built in Python is the scenario file's: same gains, same eigenvalues
    thesis = s.linearize(ns["thesis"])
    assert _complex_set(thesis.eigenvalues, 5) == _complex_set(s.linearize(
        str(FIG5_2)).eigenvalues, 5)
    assert thesis.stable and np.all(thesis.eigenvalues.real < 0)
    for name in ("lee", "quat"):
        assert s.linearize(ns[name]).stable
    assert ns["run"].status == "completed" and ns["run"].R.shape[1:] == (3, 3)
    for f in ("fig5_2/summary.json", "fig5_2_stability/stability.json",
              "compare/comparison.json", "delay/delay_margin.json",
              "montecarlo/montecarlo.json", "robustness/robustness.json"):
        assert (tmp_path / "out" / f).is_file(), f


def test_simulate_a_loop_from_a_given_initial_state():
    plant = s.VehiclePlant(mass=2.0, inertia=np.diag([1.2416] * 3))
    loop = s.build_position_loop(plant, s.NestedSaturation(M1=[2, 2, 2], M2=[5, 5, 5]),
                                 s.RotationExtraction(s.ConstantHeading([1, 0, 0])),
                                 s.ModifiedTrace(KR=200, KOmega=8))
    res = s.simulate(loop, duration=2.0, initial=dict(position=[1, 1, 1],
                                                      attitude=np.diag([1.0, -1.0, -1.0])))
    ref = run(load_position(FIG5_2), duration=2.0, backend="diagram")
    assert res.kind == "loop" and res.status == "completed"
    assert np.allclose(res.x[0], [1, 1, 1]) and np.allclose(res.x[-1], ref.x[-1], atol=1e-6)
    assert res.summary["final_position_error_m"] == pytest.approx(
        np.linalg.norm(res.x[-1]))


def test_the_old_gain_spelling_loads_and_equals_the_new():
    with warnings.catch_warnings():
        # the old spelling's DeprecationWarning is asserted below (pytest.warns); here
        # only the values it loads are compared
        warnings.simplefilter("ignore", DeprecationWarning)
        old = yaml_load_typed(schema=s.LeeGeometric, data="kR: 37.0\nkOmega: 5.0\n").check()
        py = s.LeeGeometric(kR=37.0, kOmega=5.0)
    new = yaml_load_typed(schema=s.LeeGeometric, data="KR: 37.0\nKOmega: 5.0\n").check()
    assert (old.KR, old.KOmega) == (new.KR, new.KOmega) == (py.KR, py.KOmega) == (37.0, 5.0)
    assert old == new == py
    with pytest.warns(DeprecationWarning, match="kR is deprecated"):
        s.LeeGeometric(kR=37.0)
    with pytest.raises(ValueError, match="both"):
        s.LeeGeometric(KR=30.0, kR=37.0)


def test_the_plant_refuses_an_inertia_the_scenario_files_refuse():
    with pytest.raises(ValueError, match="triangle inequality"):
        s.VehiclePlant(inertia=np.diag([1.0, 1.0, 3.0]))
    with pytest.raises(ValueError, match="triangle inequality"):
        s.PathFollowingLaw(s.horizontal_circle(), inertia=np.diag([1.0, 1.0, 3.0]))
    with pytest.raises(ValueError, match="mass"):
        s.TranslationalController(s.NestedSaturation(), mass=float("inf"))


def test_compare_and_robustness_take_shipped_names_like_every_verb(tmp_path, monkeypatch):
    """A shipped scenario's name works for compare and robustness as for simulate (the
    notebooks in examples/ call them so), from any folder; an unknown name is refused."""
    monkeypatch.chdir(tmp_path)
    cmp = s.compare(["thesis/fig5_2_rotation_upside_down", "compare/tracker_lee_geometric"],
                    duration=0.5, backend="diagram")
    assert len(cmp.rows) == 2 and cmp.paths[0] == "thesis/fig5_2_rotation_upside_down"
    rb = s.robustness("thesis/fig5_1_rotation_upright", 1, duration=0.3, backend="diagram",
                      vary=["mass_scale=0.99,1.01"], progress=False)
    assert rb.data["samples"] == 1 and rb.data["scenario"] == "fig5_1_rotation_upright"
    for call in (lambda: s.compare(["thesis/no_such_figure"]),
                 lambda: s.robustness("thesis/no_such_figure", 1)):
        with pytest.raises(s.InputError, match="no_such_figure"):
            call()
