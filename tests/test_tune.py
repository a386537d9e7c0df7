"""``se3drake tune`` (issue 23): the tuned gains keep every law's conditions, lower the
cost on runs the tuner did not see, and are written as a scenario that runs; bad input
is exit code 2; Ctrl-C returns the best feasible point; the gains -> slots map and the
laws' linear conditions are exact.  Short runs, few iterations: a few seconds."""

import json

import numpy as np
import pytest

import se3drake
from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.cli.app import main as cli
from se3drake.core.errors import EXIT_INPUT, EXIT_OK
from se3drake.scenarios.library import scenario_file
from se3drake.scenarios.robustness import RobustnessSpec
from se3drake.scenarios.tracking import load_scenario, validate
from se3drake.scenarios.tune import TuneSpec
from se3drake.studies.tune_gains import (GainMap, free_gains, gain_values, law_conditions,
                                         linear_constraints, with_gains)
from se3drake.studies.tune_runs import Evaluator, draw_runs

F = "thesis/fig5_2_rotation_upside_down"
QUICK = dict(samples=1, held_out=2, duration=3.0, iterations=3)


@pytest.fixture(scope="module")
def tuned():
    return se3drake.tune(F, progress=False, **QUICK)


def test_tuned_gains_keep_every_law_condition(tuned):
    d = tuned.data
    assert d["gains_after"] is not None and d["status"] in ("converged", "stopped")
    sc = tuned.scenario
    validate(sc)                                     # every law's check(), as loading does
    law = sc.translational
    NestedSaturation(law.M1, law.M2, law.K1, law.K2).check(sc.vehicle.gravity)
    sc.tracker.check()
    for c in law_conditions(sc):
        lhs = sum(w * gain_values(sc, [g])[0] for g, w in c.coeffs.items())
        assert lhs <= c.bound, c.text
    # the gains moved, within their bounds
    g0 = np.array(list(d["gains_before"].values()))
    g1 = np.array(list(d["gains_after"].values()))
    assert np.max(np.abs(g1 / g0 - 1)) > 1e-3
    lo, hi = d["spec"]["bounds"]
    assert np.all(g1 / g0 >= lo * (1 - 1e-9)) and np.all(g1 / g0 <= hi * (1 + 1e-9))


def test_cost_falls_on_the_tuning_and_on_held_out_runs(tuned):
    d = tuned.data
    assert d["cost_after"] < d["cost_before"]
    assert d["cost_after"] == min(r["cost"] for r in d["evaluations"] if r["feasible"])
    comp = d["comparison"]
    before, after = comp["before"]["held_out_runs"], comp["after"]["held_out_runs"]
    assert before["runs"] == after["runs"] == QUICK["held_out"]
    assert after["mean_cost"] < before["mean_cost"]
    # the tuning runs' cost measured again from the logs is the tuner's cost at the start:
    # the tuner integrates it beside the state (the RK3 tableau), the measure by the
    # trapezoid rule on the every-step log, so they agree to the integration error
    assert comp["before"]["tuning_runs"]["mean_cost"] == pytest.approx(d["cost_before"],
                                                                        rel=1e-3)
    assert comp["after"]["verdict"] == "asymptotically stable"
    assert all(z[0] < 0 for z in comp["after"]["eigenvalues"])


def test_tuned_file_loads_with_the_gains_and_runs(tuned, tmp_path, capsys):
    out = tmp_path / "tune"
    tuned.write(out)
    names = json.loads((out / "tune.json").read_text())["files"]
    assert set(names) == {"tuned_scenario.yaml", "cost.png", "tune.md", "tune.json"}
    data = json.loads((out / "tune.json").read_text())
    assert data["cost_per_evaluation"][0] == data["cost_before"]
    text = (out / "tuned_scenario.yaml").read_text()
    assert text.startswith("# Gains tuned by `se3drake tune`")
    sc = load_scenario(out / "tuned_scenario.yaml")
    gains = free_gains(sc)
    assert np.allclose(gain_values(sc, gains), list(tuned.gains.values()), rtol=1e-15)
    assert "| mean cost, held-out runs |" in (out / "tune.md").read_text()
    rc = cli(["simulate", str(out / "tuned_scenario.yaml"), "--duration", "2", "--no-plots",
              "--out", str(tmp_path / "sim")])
    assert rc == EXIT_OK
    assert (tmp_path / "sim" / "summary.json").exists()


def test_ctrl_c_returns_the_best_feasible_point_so_far():
    seen = []

    def stop_at_third(rec):
        seen.append(rec)
        if rec["evaluation"] == 3:
            raise KeyboardInterrupt
    res = se3drake.tune(F, progress=False, callback=stop_at_third, samples=0, held_out=0,
                        duration=2.0, iterations=5).data
    assert res["status"] == "interrupted" and res["interrupted"]
    assert len(res["evaluations"]) == 3
    best = min((r for r in seen if r["feasible"]), key=lambda r: r["cost"])
    assert res["gains_after"] == dict(zip(res["free"], best["gains"]))


def test_the_evaluation_limit_stops_with_the_best_point():
    res = se3drake.tune(F, progress=False, samples=0, held_out=0, duration=2.0,
                        iterations=5, max_evaluations=2).data
    assert len(res["evaluations"]) == 2 and res["status"] == "stopped"
    assert "evaluation limit" in res["solver_message"]
    assert res["cost_after"] == min(r["cost"] for r in res["evaluations"] if r["feasible"])


def test_a_point_over_the_torque_limit_is_never_returned():
    res = se3drake.tune(F, progress=False, samples=0, held_out=0, duration=2.0,
                        iterations=1, max_torque=1.0).data
    assert res["status"] == "infeasible" and res["gains_after"] is None
    assert res["refused"] and all("max torque" in " ".join(r["violations"])
                                  for r in res["refused"])


@pytest.mark.parametrize("argv, what", [
    (["--free", "translational.K9"], "translational.K9"),
    (["--free", "tracker.KR[3]"], "tracker.KR"),
    (["--weights", "position=-1"], "position"),
    (["--weights", "speed=1"], "speed=1"),
    (["--weights", "position=0,thrust=0,torque=0"], "nothing to minimise"),
    (["--samples", "-1"], "--samples"),
])
def test_bad_input_is_exit_2_naming_it(tmp_path, capsys, argv, what):
    out = tmp_path / "never"
    rc = cli(["tune", F, "--out", str(out)] + argv)
    err = capsys.readouterr().err
    assert rc == EXIT_INPUT
    assert what in err and "se3drake tune:" in err and "Traceback" not in err
    assert not out.exists()


def test_a_bad_tune_block_in_the_file_names_the_key(tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text("tune: {torque: -0.5}\n")
    rc = cli(["simulate", str(f), "--out", str(tmp_path / "o")])
    assert rc == EXIT_INPUT
    assert "tune.torque must be >= 0" in capsys.readouterr().err


def test_the_slot_map_chains_the_derived_ratio_exactly():
    sc = load_scenario(scenario_file(F))
    gains = free_gains(sc, ["translational.K1", "translational.K2"])
    g = np.array([1.3, 2.0, 0.7, 0.9, 1.1, 2.5])
    gm = GainMap(sc, gains)
    J = gm.jacobian(g)["translational.law.K1_over_K2"]          # d(K1/K2)_j / d g
    K1, K2 = g[:3], g[3:]
    exact = np.hstack([np.diag(1.0 / K2), np.diag(-K1 / K2 ** 2)])
    assert np.allclose(J, exact, rtol=1e-7, atol=1e-9)
    assert np.allclose(gm.jacobian(g)["translational.law.K1"], np.hstack(
        [np.eye(3), np.zeros((3, 3))]), atol=1e-8)


def test_the_chained_gradient_is_the_cost_s_directional_derivative():
    """The exact forward sensitivities (se3drake.run.sensitivity) chained through the
    gains -> slots map are the derivative of the mean cost along a random direction of
    the gains (central differences of the cost at a tight accuracy, so that the
    adaptive steps' change with the gains is below the difference's own error)."""
    sc = load_scenario(scenario_file(F))
    sc.simulation.duration = 3.0
    sc.simulation.accuracy = 1e-9
    gains = free_gains(sc)
    ev = Evaluator(sc, TuneSpec(samples=0), gains, draw_runs(sc, TuneSpec(samples=0),
                                                             RobustnessSpec()))
    g = gain_values(sc, gains)
    J, grad, _ = ev.evaluate(g)
    d = np.random.default_rng(1).standard_normal(len(g)) * g      # relative directions
    eps = 1e-4
    up = ev.evaluate(g + eps * d)[0]
    dn = ev.evaluate(g - eps * d)[0]
    assert grad @ d == pytest.approx((up - dn) / (2 * eps), rel=1e-4)
    assert abs(grad @ d) > 1e-3 * J


def test_linear_conditions_are_the_law_check():
    sc = load_scenario(scenario_file(F))
    gains = free_gains(sc, ["translational.M1", "translational.M2"])
    A, b, _ = linear_constraints(sc, gains)
    rng = np.random.default_rng(4)
    agree = 0
    for _ in range(200):
        g = rng.uniform(0.5, 12.0, 6)
        inside = bool(np.all(A @ g <= b))
        try:
            with_gains(sc, gains, g).translational.check(sc.vehicle.gravity)
            ok = True
        except ValueError:
            ok = False
        margin = np.min(np.abs(A @ g - b))
        if margin > 1e-2:                       # away from the margins of MARGIN
            assert inside == ok, g
            agree += 1
    assert agree > 150


def test_robustness_ranges_are_drawn_per_run_and_required(tmp_path, capsys):
    text = ("vehicle: {mass: 2.0}\ninitial: {position: [1.0, 0.0, 0.0]}\n"
            "robustness: {mass_scale: [0.8, 1.2]}\n"
            "tune: {robustness: true, samples: 1, held_out: 1, duration: 2.0, "
            "iterations: 1, free: [tracker.KR, tracker.KOmega]}\n")
    f = tmp_path / "robust.yaml"
    f.write_text(text)
    rc = cli(["tune", str(f), "--out", str(tmp_path / "o")])
    assert rc == EXIT_OK
    data = json.loads((tmp_path / "o" / "tune.json").read_text())
    assert data["runs"] == 2 and data["free"] == ["tracker.KR", "tracker.KOmega"]
    assert data["spec"]["robustness"] is True
    g = tmp_path / "plain.yaml"
    g.write_text("vehicle: {mass: 2.0}\ntune: {robustness: true}\n")
    capsys.readouterr()
    assert cli(["tune", str(g), "--out", str(tmp_path / "p")]) == EXIT_INPUT
    assert "no robustness: ranges" in capsys.readouterr().err


def test_the_overshoot_weight_charges_a_receding_distance():
    """--weights overshoot=W adds W/T int max(0, e . v)^2 dt: the position error against
    the velocity, each from the loop's plant state; a run that overshoots (Figure 5.2's
    upside-down recovery swings past the target: its measured overshoot is positive)
    pays a positive cost for it."""
    from se3drake.scenarios.tune import parse_weights
    from se3drake.studies.tune_runs import cost_terms
    sc = load_scenario(scenario_file(F))
    spec = parse_weights("position=0,thrust=0,torque=0,overshoot=2", TuneSpec(samples=0))
    terms = cost_terms(sc, spec, 10.0, list(range(18)))
    assert len(terms) == 1 and terms[0].receding == (3, 4, 5)
    assert terms[0].indices == (0, 1, 2) and terms[0].weight == pytest.approx(0.2)
    sc.simulation.duration = 6.0
    gains = free_gains(sc, ["tracker.KR"])
    ev = Evaluator(sc, spec, gains, draw_runs(sc, spec, RobustnessSpec()))
    J, grad, _ = ev.evaluate(gain_values(sc, gains))
    rec = ev.measure(gain_values(sc, gains))[0]
    assert J > 0 and np.isfinite(grad).all()
    # the measured overshoot: past the target along the initial error, for a vector step
    from se3drake.studies.tune_runs import _overshoot
    e = np.array([[1.0, 0.0, 0.0], [0.2, 0.1, 0.0], [-0.3, 0.4, 0.0], [0.0, 0.0, 0.0]])
    assert _overshoot(e) == pytest.approx(0.3) and _overshoot(e[[3, 0]]) is None
    assert rec["overshoot_m"] is None or rec["overshoot_m"] >= 0.0


def test_a_path_following_file_is_refused_naming_what_the_verb_takes(capsys):
    """tune on a path-following file: exit 2, one line saying it takes position-loop
    scenarios (not formations, which linearize and delay-margin also take)."""
    path = scenario_file("thesis/fig3_4_path_circle_alpha3")
    assert cli(["tune", str(path)]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert "takes position-loop scenarios" in err and "formations" not in err
    assert cli(["linearize", str(path)]) == EXIT_INPUT
    assert "position-loop scenarios (and formations)" in capsys.readouterr().err
