"""``se3drake robustness`` (issue 13 item 5).

* the ``robustness:`` key of a scenario file parses into a RobustnessSpec, is stripped
  before the scenario schema sees it, and bad ranges are InputErrors naming the field;
* ``mass_scale`` perturbs the plant, not the controller's model;
* a small parallel run writes its JSON (strict, with the study's keys), its report and
  one replay file per failed sample (the sample's own perturbed scenario);
* a tiny wind sweep finds the threshold the saturated law predicts;
* Ctrl-C goes through the Monte Carlo's interrupted path.
"""

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from se3drake.studies import montecarlo as mc
from se3drake.studies import workers
from se3drake.studies import robustness as rb
from se3drake.scenarios import robustness
from se3drake.scenarios import tracking
from se3drake.studies import robustness_sweep
from se3drake.studies import robustness_predictions
from se3drake.cli import robustness_command
from se3drake.cli.app import _common
from se3drake.cli.robustness_options import add_parser
from se3drake.core.errors import EXIT_INTERRUPTED, EXIT_OK, InputError
from se3drake.scenarios.tracking import dump_scenario, load_scenario

ROOT = Path(__file__).resolve().parent.parent
ROTATION = ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"
COAXIAL = ROOT / "diagrams/thesis/fig6_3_coaxial_self_consistent.yaml"

SPEC = """
robustness:
  mass_scale: [0.9, 1.1]
  wind_speed: [0.0, 4.0]
  wind_direction_deg: [0, 90]
  tolerance_m: 0.5
"""


def _strict(text):
    def refuse(c):
        raise ValueError(f"not strict JSON: {c}")
    return json.loads(text, parse_constant=refuse)


def _file(tmp_path, extra=SPEC, name="scenario.yaml", base=ROTATION):
    p = tmp_path / name
    p.write_text(base.read_text() + extra)
    return p


def _args(*argv):
    p = argparse.ArgumentParser(prog="se3drake")
    sub = p.add_subparsers(dest="command", required=True)
    add_parser(sub, _common)
    return p.parse_args(["robustness", *map(str, argv)])


# --------------------------------------------------------------------------
# The spec
# --------------------------------------------------------------------------
def test_spec_parses_strips_and_validates(tmp_path):
    sc, spec = tracking.load_robustness(_file(tmp_path))
    assert spec.mass_scale == [0.9, 1.1] and spec.wind_speed == [0.0, 4.0]
    assert spec.inertia_scale is None and spec.tolerance_m == 0.5
    assert spec.varied() == {"mass_scale": [0.9, 1.1], "wind_speed": [0.0, 4.0],
                             "wind_direction_deg": [0.0, 90.0]}
    # the scenario is the file without its robustness key
    assert dump_scenario(sc) == dump_scenario(load_scenario(ROTATION))
    # the key in the middle of the file, before other keys, is cut out too
    text = ROTATION.read_text().replace("target_position:", SPEC.strip() + "\ntarget_position:")
    (tmp_path / "mid.yaml").write_text(text)
    sc2, spec2 = tracking.load_robustness(tmp_path / "mid.yaml")
    assert dump_scenario(sc2) == dump_scenario(sc) and spec2.mass_scale == [0.9, 1.1]
    # a file without the key: the plain scenario and nothing varied
    sc3, spec3 = tracking.load_robustness(ROTATION)
    assert spec3.varied() == {} and dump_scenario(sc3) == dump_scenario(sc)
    spec.check(sc, 20.0)

    bad = [
        ("  mass_scale: [1.2, 0.8]\n", "robustness.mass_scale"),
        ("  mass_scale: [0.0, 1.2]\n", "robustness.mass_scale"),
        ("  inertia_scale: [0.9]\n", "robustness.inertia_scale"),
        ("  wind_speed: [-1.0, 2.0]\n", "robustness.wind_speed"),
        ("  turbulence: [.nan, 2.0]\n", "robustness.turbulence"),
        ("  mass_scale: fast\n", "mass_scale"),
        ("  mass_scales: [0.9, 1.1]\n", "mass_scales"),
        ("  tolerance_m: -0.5\n", "robustness.tolerance_m"),
        ("  rotor_drag: [0.3, -0.3, 0.0]\n", "robustness.rotor_drag"),
        ("  wind_direction_deg: [0, 90]\n", "wind_direction_deg"),
        ("  wind_speed: [0, 2]\n  turbulence: [0, 2]\n", "turbulence"),
    ]
    for body, field in bad:
        with pytest.raises(InputError) as e:
            tracking.load_robustness(_file(tmp_path, "robustness:\n" + body, name="bad.yaml"))
        msg = str(e.value)
        assert field in msg and "\n" not in msg and "bad.yaml" in msg, (body, msg)
    # against the scenario: a gyro bias needs an estimator
    sc4, spec4 = tracking.load_robustness(_file(tmp_path, "robustness:\n  gyro_bias: [0, 0.01]\n",
                                          name="gyro.yaml"))
    with pytest.raises(InputError, match="robustness.gyro_bias needs an estimator"):
        spec4.check(sc4, 20.0)
    # the command line's overrides
    s = robustness.with_overrides(spec, ["mass_scale=0.8,1.2", "wind_speed=off", "inertia_scale=1.1"],
                          tolerance=0.25)
    assert s.mass_scale == [0.8, 1.2] and s.wind_speed is None
    assert s.inertia_scale == [1.1, 1.1] and s.tolerance_m == 0.25
    assert spec.mass_scale == [0.9, 1.1]          # the file's spec is not modified
    for item, word in (("mass=1,2", "unknown parameter"), ("mass_scale", "NAME=LO,HI"),
                       ("mass_scale=1.2,0.8", "lo <= hi"), ("mass_scale=a,b", "numbers"),
                       ("wind_speed=1,2,3", "two numbers")):
        with pytest.raises(InputError, match=word):
            robustness.parse_vary([item])


def test_bad_options_are_input_errors_before_anything_runs(tmp_path):
    f = _file(tmp_path)
    out = tmp_path / "out"
    for extra, option in ((["--samples", "0"], "--samples"),
                          (["--samples", "2", "--tolerance", "-1"], "--tolerance"),
                          (["--samples", "2", "--vary", "nope=1,2"], "--vary"),
                          (["--samples", "2", "--duration", "nan"], "--duration"),
                          (["--samples", "2", "--settle-by", "30"], "--settle-by"),
                          (["--samples", "2", "--vary", "gyro_bias=0,0.01"], "gyro_bias")):
        with pytest.raises(InputError, match=option):
            robustness_command.main(_args(f, "--out", out, *extra))
    assert not out.exists()


# --------------------------------------------------------------------------
# A sample's scenario
# --------------------------------------------------------------------------
def test_mass_scale_perturbs_the_plant_not_the_controller():
    from se3drake.run.simulate import build
    sc = load_scenario(ROTATION)
    spec = robustness.RobustnessSpec(mass_scale=[0.8, 1.2], inertia_scale=[0.8, 1.2],
                             wind_speed=[0.0, 5.0])
    setup = rb.RobustnessSetup(spec, sc, 20.0)
    s2 = setup.scenario(sc, {"parameters": {"mass_scale": 1.2, "inertia_scale": 0.9,
                                            "wind_speed": 3.0}})
    assert s2.vehicle.mass == pytest.approx(2.4) and sc.vehicle.mass == 2.0  # base untouched
    loop = build(s2, log=False)
    assert loop.plant.mass == pytest.approx(2.4)
    assert loop.translational.mass == pytest.approx(2.0)     # the controller's model
    np.testing.assert_allclose(loop.plant.inertia, 0.9 * np.asarray(sc.vehicle.inertia))
    np.testing.assert_allclose(loop.tracker.inertia, np.asarray(sc.vehicle.inertia))
    assert s2.wind.velocity == [3.0, 0.0, 0.0]
    assert s2.drag.rotor_drag == robustness.DEFAULT_ROTOR_DRAG
    # a sample without wind keeps the scenario's (absent) drag
    assert setup.scenario(sc, {"parameters": {"mass_scale": 1.1}}).drag is None
    # a coaxial helicopter: the actuator's masses scale with the vehicle's, and their
    # sum stays vehicle.mass (validate checks it)
    co = load_scenario(COAXIAL)
    s3 = rb.RobustnessSetup(robustness.RobustnessSpec(mass_scale=[0.9, 1.1]), co, 5.0).scenario(
        co, {"parameters": {"mass_scale": 1.1}})
    assert s3.actuator.body_mass == pytest.approx(1.1 * co.actuator.body_mass)
    assert s3.actuator.moving_mass == pytest.approx(1.1 * co.actuator.moving_mass)
    assert s3.vehicle.mass == s3.actuator.total_mass
    assert s3.controller_model.mass == pytest.approx(co.vehicle.mass)
    from se3drake.scenarios.tracking import validate
    validate(s3)


# --------------------------------------------------------------------------
# A small parallel run through the command
# --------------------------------------------------------------------------
def test_small_parallel_run_writes_json_report_and_replays(tmp_path, capsys):
    f = _file(tmp_path)
    out = tmp_path / "out"
    rc = robustness_command.main(_args(f, "--samples", 4, "--workers", 2, "--seed", 3,
                                       "--duration", 3, "--out", out, "--oversubscribe"))
    assert rc == EXIT_OK
    data = _strict((out / "robustness.json").read_text())
    for key in ("status", "samples", "converged", "converged_fraction", "worst", "varied",
                "final_error_m", "max_error_m", "settling_time_s", "envelope", "failures",
                "by_parameter", "results", "tolerance_m", "nominal_controller_model",
                "drag", "files"):
        assert key in data, key
    assert data["status"] == "completed" and data["samples"] == 4 and data["workers"] == 2
    assert data["executor"] == "ProcessPoolExecutor"
    assert data["converged"] == sum(r["converged"] for r in data["results"])
    for q in ("median", "p10", "p90", "min", "max"):
        assert q in data["final_error_m"]
    assert len(data["envelope"]["t"]) == rb.CURVE_POINTS and data["envelope"]["samples"] == 4
    assert data["drag"]["source"] == "robustness.rotor_drag"
    shown = json.loads(capsys.readouterr().out)
    assert shown["samples"] == 4 and shown["status"] == "completed"
    # the parameters: drawn per sample, in range, the same whatever the workers
    sc, spec = tracking.load_robustness(f)
    setup = rb.RobustnessSetup(spec, sc, 3.0)
    drawn = [ic for block in setup.draw(sc, 4, 3, 1000) for ic in block]
    for r, ic in zip(data["results"], drawn):
        assert r["parameters"] == ic["parameters"]
        assert 0.9 <= r["parameters"]["mass_scale"] <= 1.1
        assert 0.0 <= r["parameters"]["wind_speed"] <= 4.0
    # a replay file per failure: the sample's own plant and wind, the nominal controller
    assert len(data["failures"]) == 4 - data["converged"]
    for fl in data["failures"]:
        rep = load_scenario(out / fl["replay"])
        p = fl["parameters"]
        assert rep.vehicle.mass == pytest.approx(2.0 * p["mass_scale"])
        assert rep.controller_model.mass == 2.0
        a = math.radians(p["wind_direction_deg"])
        np.testing.assert_allclose(rep.wind.velocity[:2], [p["wind_speed"] * math.cos(a),
                                                           p["wind_speed"] * math.sin(a)])
    md = (out / "robustness.md").read_text()
    assert "success.png" in md and "envelope.png" in md
    assert (out / "success.png").stat().st_size > 0 and (out / "envelope.png").exists()


# --------------------------------------------------------------------------
# The wind threshold against the saturation's prediction
# --------------------------------------------------------------------------
def test_wind_threshold_agrees_with_the_saturation_prediction():
    sc = load_scenario(ROTATION)
    sc.initial.position = [0.0, 0.0, 0.0]            # start at rest at the hover point
    sc.initial.attitude = np.eye(3).tolist()
    resolution = 0.25
    spec = robustness.RobustnessSpec(wind_speed=[0.0, 6.0], tolerance_m=0.5)
    chain = robustness_sweep.SweepChain("wind", "wind_speed", 0.0, 1.0, 6.0, resolution)
    with ProcessPoolExecutor(2, initializer=workers.ignore_sigint) as ex:
        out = robustness_sweep.sweep(sc, spec, [chain], points=3, duration=10.0, workers=2, executor=ex)
    c = out["chains"]["wind"]
    assert c["status"] == "bracketed", c
    assert c["first_failure"] - c["converged_up_to"] <= resolution + 1e-9
    # (5.1) holds a force F per unit mass at the offset e = (M1/K1) atanh((M2/M1)
    # atanh(F/(m M2))): 0.5 m is left at F = m M2 tanh((M1/M2) tanh(K1 0.5/M1)) = d w.
    law = sc.translational
    predicted = sc.vehicle.mass * robustness_predictions.force_for_offset(law, 0.5) / robustness.DEFAULT_ROTOR_DRAG[0]
    assert predicted == pytest.approx(
        2.0 * 5.0 * math.tanh(0.4 * math.tanh(0.25)) / 0.3, rel=1e-12)
    assert abs(c["threshold"] - predicted) <= resolution, (c, predicted)
    # the final errors grow with the wind, and the converged runs are the ones inside
    ev = c["evaluations"]
    errs = [r["final_error_m"] for r in ev]
    assert errs == sorted(errs)
    assert all(r["converged"] == (r["final_error_m"] < 0.5) for r in ev)
    assert out["runs"] <= 12


# --------------------------------------------------------------------------
# Ctrl-C: the Monte Carlo's interrupted path
# --------------------------------------------------------------------------
def test_interrupt_goes_through_the_montecarlo_code(tmp_path, monkeypatch, capsys):
    from se3drake.studies import montecarlo_runner
    calls = {"run_montecarlo": 0, "simulate": 0}
    real_run, real_sim = mc.run_montecarlo, montecarlo_runner.SampleRunner.simulate

    def spy_run(*a, **k):
        calls["run_montecarlo"] += 1
        assert isinstance(k.get("setup"), rb.RobustnessSetup)
        return real_run(*a, **k)

    def ctrl_c_on_third(self, *a, **k):
        calls["simulate"] += 1
        if calls["simulate"] == 3:
            raise KeyboardInterrupt
        return real_sim(self, *a, **k)

    monkeypatch.setattr(rb, "run_montecarlo", spy_run)
    monkeypatch.setattr(montecarlo_runner.SampleRunner, "simulate", ctrl_c_on_third)
    out = tmp_path / "out"
    rc = robustness_command.main(_args(_file(tmp_path), "--samples", 5, "--workers", 1,
                                       "--duration", 0.5, "--out", out))
    assert rc == EXIT_INTERRUPTED and calls["run_montecarlo"] == 1
    data = _strict((out / "robustness.json").read_text())
    assert data["status"] == "interrupted" and "Ctrl-C" in data["status_reason"]
    assert data["samples"] == 2 and data["requested_samples"] == 5
    assert [r["index"] for r in data["results"]] == [0, 1]
    assert "interrupted" in (out / "robustness.md").read_text()
    assert json.loads(capsys.readouterr().out)["status"] == "interrupted"
