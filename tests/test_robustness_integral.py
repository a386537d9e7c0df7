"""The robustness record's integral rows (issue 22 item 4), on a reduced study.

* physics: with integral action the first failing wind and mass errors are much larger
  than (5.1)'s (the integral removes the constant-force offset that sets today's
  thresholds), the wind's where the leak-balance prediction with the attitude bias
  says; below the no-offset limit the integral's runs end at the target;
* the manoeuvre's price: the integral overshoots where (5.1) does not and settles later;
* the report renders the new rows from the study's data, and today's text is the same
  with and without them.
"""

import io
from concurrent.futures import ProcessPoolExecutor

import pytest

from se3drake.core.files import shipped
from se3drake.reports.robustness_integral import (
    PRICE_FIGURE,
    integral_every_run,
    integral_sections,
    plot_price,
)
from se3drake.reports.robustness_record import record_markdown
from se3drake.scenarios.tracking import load_scenario
from se3drake.studies import robustness_integral as ri
from se3drake.studies.robustness import RobustnessSetup, drag_of
from se3drake.studies.robustness_predictions import steady_offset
from se3drake.studies.robustness_record import RECORD, RECORD_COMMAND, predictions
from se3drake.studies.robustness_sweep import sweep
from se3drake.studies.workers import ignore_sigint

REL = "diagrams/thesis/fig5_2_rotation_upside_down.yaml"
LABEL = "rotation, nested saturation (5.1)"
#: coarser than the record (0.1 m/s, 0.000625): a few rounds each.
REDUCED = dict(RECORD, wind_resolution=0.5, mass_resolution=0.01)


@pytest.fixture(scope="module")
def study():
    sc = load_scenario(shipped(REL))
    loops = [(LABEL, REL, sc)]
    with ProcessPoolExecutor(2, initializer=ignore_sigint) as ex:
        today = sweep(sc, ri._spec(REDUCED), ri._chains(REDUCED), points=3,
                      duration=REDUCED["duration_s"], workers=2, executor=ex,
                      stream=io.StringIO())
        integral = ri.integral_study(loops, REDUCED, ex, 2, stream=io.StringIO(),
                                     settings={"variants": ["integral"], "parts": ["price"],
                                               "wind_max": 16.0})
    entry = {"label": LABEL, "file": REL, "scenario": sc.name, "law": "(5.1)",
             "sweep": today, "predictions": predictions(sc, REDUCED["rotor_drag"][0],
                                                         REDUCED["tolerance_m"])}
    return {"command": RECORD_COMMAND, "settings": REDUCED, "workers": 2, "cpu_count": 2,
            "loops": [entry], "integral": integral, "total_wall_time_s": 1.0,
            "runs": today["runs"] + integral["runs"]}


def _chains(study):
    return (study["loops"][0]["sweep"]["chains"],
            ri.variant_entries(study["integral"], LABEL)[0]["sweep"]["chains"])


def test_the_integral_moves_the_thresholds_past_the_offsets(study):
    today, integral = _chains(study)
    for name in ("wind", "mass_up", "mass_down"):
        assert today[name]["status"] == "bracketed" and integral[name]["status"] == "bracketed"
    # today's wind threshold is the 0.5 m static offset's (about 3.2 m/s); the integral
    # holds that force with no offset and fails only where the leak's balance reaches 0.5 m
    assert integral["wind"]["converged_up_to"] > 3.0 * today["wind"]["first_failure"]
    for name in ("mass_up", "mass_down"):
        t = abs(today[name]["first_failure"] - 1.0)
        i = abs(integral[name]["converged_up_to"] - 1.0)
        assert i > 2.5 * t, (name, t, i)
    p = ri.variant_entries(study["integral"], LABEL)[0]["predictions"]
    mid = integral["wind"]["threshold"]
    assert abs(p["wind_ball_corrected"] - mid) < 0.05 * mid + 0.5, (p, integral["wind"])
    assert p["wind_ball_corrected"] < p["wind_ball"]            # kappa > 1 without the FF
    # below the no-offset limit the integral's runs end at the target; (5.1) at the same
    # wind is predicted offset by the static balance
    law = load_scenario(shipped(REL)).translational
    held = [r for r in integral["wind"]["evaluations"]
            if 0.0 < r["value"] <= 0.8 * p["wind_no_offset"]]
    assert held
    for r in held:
        assert r["final_error_m"] < 1e-3, r
        assert steady_offset(law, REDUCED["rotor_drag"][0] * r["value"] / 2.0) > 0.3


def test_the_price_is_overshoot_and_a_later_settling(study):
    (p,) = study["integral"]["price"]
    without, with_ = p["without"], p["with"]
    assert without["initial_distance_m"] == with_["initial_distance_m"] > 1.0
    assert without["overshoot_m"] < 1e-3 < 0.05 < with_["overshoot_m"]
    assert with_["settling_time_5cm_s"] > without["settling_time_5cm_s"]
    assert with_["final_error_m"] < 1e-3 and without["final_error_m"] < 1e-3


def test_the_report_renders_the_new_rows_beside_todays(study, tmp_path):
    md = record_markdown(study)
    assert f"](figures/{PRICE_FIGURE})" in md
    assert plot_price(study, tmp_path / PRICE_FIGURE).stat().st_size > 10_000
    today, integral = _chains(study)
    e = ri.variant_entries(study["integral"], LABEL)[0]
    w = integral["wind"]
    row = (f"| {LABEL} | + integral | **{w['converged_up_to']:.3f} – "
           f"{w['first_failure']:.3f}** | {e['predictions']['wind_ball']:.3f} / "
           f"**{e['predictions']['wind_ball_corrected']:.3f}**")
    assert row in md
    t = today["wind"]
    assert (f"| {LABEL} | today's | {t['converged_up_to']:.3f} – {t['first_failure']:.3f} |"
            in md)
    up = integral["mass_up"]
    assert f"**{up['converged_up_to']:.4f} – {up['first_failure']:.4f}**" in md
    (p,) = study["integral"]["price"]
    assert (f"| {LABEL} | + integral | {p['with']['overshoot_m']:.3f} "
            f"({100 * p['with']['overshoot_fraction']:.1f} %)") in md
    assert "## The price of the integral" in md
    # parts not run are not rendered
    assert "## A wind and a mass error the integral removes" not in md
    assert "**Delay margin**" not in md
    # today's text is the same with and without the new sections
    plain = record_markdown({k: v for k, v in study.items() if k != "integral"})
    added = "\n".join(integral_sections(study)) + "\n"
    runs = "\n".join(integral_every_run(study)) + "\n"
    assert added in md and runs in md
    assert md.replace(added, "", 1).replace(runs, "", 1) == plain


def test_a_sample_keeps_the_controllers_drag_model():
    """The feed-forward rows need it: RobustnessSetup sets the nominal mass, inertia and
    gravity of the controller's model and keeps its drag (before, every sample dropped
    it); the plant's drag is the spec's, the wind the sample's."""
    sc = load_scenario(shipped(REL))
    spec = ri._spec(REDUCED)
    v = ri.variant(sc, "integral + feed-forward", drag_of(spec, sc)[0])
    s2 = RobustnessSetup(spec, v, 1.0).scenario(v, {"parameters": {"wind_speed": 2.0,
                                                                       "mass_scale": 1.1}})
    assert s2.controller_model.drag.rotor_drag == REDUCED["rotor_drag"] == s2.drag.rotor_drag
    assert s2.controller_model.drag is not v.controller_model.drag
    assert s2.controller_model.mass == 2.0 and s2.vehicle.mass == pytest.approx(2.2)
    assert s2.wind.velocity == [2.0, 0.0, 0.0]
    plain = RobustnessSetup(spec, sc, 1.0).scenario(sc, {"parameters": {}})
    assert plain.controller_model.drag is None
