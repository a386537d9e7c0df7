"""Results that used to be silently wrong (issue 18): each is now the right number, an
input error naming the file and the key (exit 2), or a warning on stderr that the
summary also records.

1. A tracking file given to ``montecarlo`` or ``compare`` is measured against its
   reference x_d(t) (the tracking error of ``simulate``), never against a
   ``target_position`` it does not use; compare's header says per file what the error
   is measured against.
2. Waypoint times no run can reach are an input error; a first lap or leg that ends
   after the run gives errors over the whole run (from t = 0) with a warning, never
   errors "from" a time after the end.
3. Two formation members at the same start or the same place are refused at load.
4. A link delay or a sample-and-hold delay not shorter than the run is refused.
5. Absurd positions, targets and velocities are refused; the printed summary is strict
   JSON (no ``Infinity``).
"""

import json
from pathlib import Path

import numpy as np
import pytest

from se3drake.cli.app import main

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "diagrams/formation/triangle_leader_follower.yaml"
PATH = ROOT / "diagrams/thesis/fig3_4_path_circle_alpha3.yaml"
#: a slow circle 20 m from the origin (the target_position it does not use), flown by the
#: default loop from the reference's start: short runs take few steps.
TRACKING = """name: slow_circle
initial: {position: [1.0, 0.0, -20.0], attitude: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
reference: !Circle {center: [0.0, 0.0, -20.0], radius: 1.0, speed: 0.5}
simulation: {duration: 20.0, log_period: 0.02}
"""
#: a regulation file with another tracker (to the origin, from the default start)
REGULATION = "name: lee_hover\ntracker: !LeeGeometric {}\n"


@pytest.fixture
def files(tmp_path):
    (tmp_path / "circle.yaml").write_text(TRACKING)
    (tmp_path / "lee.yaml").write_text(REGULATION)
    return tmp_path / "circle.yaml", tmp_path / "lee.yaml"


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _input_error(code, out, err, *needles):
    assert code == 2, err
    assert "Traceback" not in err and "Warning" not in err
    assert len(err.strip().splitlines()) == 1, err
    for n in needles:
        assert n in err, (n, err)
    assert "Infinity" not in out


def _strict(text):
    """JSON text that must not hold NaN or Infinity."""
    def refuse(c):
        raise AssertionError(f"non-strict JSON constant {c} in {text!r}")
    return json.loads(text, parse_constant=refuse)


def _json(path):
    return _strict(Path(path).read_text())


# -- 1. tracking files in montecarlo and compare ---------------------------------------

def test_montecarlo_of_a_tracking_file_measures_the_tracking_error(files, tmp_path,
                                                                    capsys):
    circle, _ = files
    out = tmp_path / "mc"
    code, stdout, err = _run(["montecarlo", circle, "--samples", 2, "--workers", 1,
                              "--duration", 0.3, "--backend", "diagram", "--out", out],
                             capsys)
    assert code == 0, err
    shown = _strict(stdout)
    assert "x_d(t)" in shown["measured_against"] and "Circle" in shown["measured_against"]
    data = _json(out / "montecarlo.json")
    assert data["reference"] == "Circle"
    assert "x_d(t)" in (out / "montecarlo.md").read_text()
    # the samples start within 2 m per axis of x_d(0) = (1, 0, -20), not of the origin
    for r in data["results"]:
        assert r["initial_distance_m"] <= 2.0 * np.sqrt(3) + 1e-9
        assert r["final_position_error_m"] < 6.0
    # The replay of sample 0 under `simulate` reports the same final error as its
    # tracking error to x_d(t) (the same run, the same measure), and the distance to the
    # unused target_position (the origin), the old number, is some 20 m.
    f0 = data["failures"][0]
    r0 = next(r for r in data["results"] if r["index"] == f0["index"])
    rep = tmp_path / "replay"
    code, stdout, err = _run(["simulate", out / f0["replay"], "--backend", "diagram",
                              "--no-plots", "--out", rep], capsys)
    assert code == 0, err
    s = _json(rep / "summary.json")
    assert s["final_tracking_error_m"] == pytest.approx(f0["final_position_error_m"],
                                                        rel=1e-9)
    assert s["max_tracking_error_m"] == pytest.approx(r0["max_excursion_m"], rel=1e-9)
    last = np.loadtxt(rep / "trajectory.csv", delimiter=",", skiprows=1)[-1]
    assert np.linalg.norm(last[1:4] - last[-3:]) == pytest.approx(
        f0["final_position_error_m"], rel=1e-6)              # x - x_d, the csv's columns
    assert np.linalg.norm(last[1:4]) > 15.0 > f0["final_position_error_m"]


def test_montecarlo_unwinding_comparison_refuses_a_moving_reference(tmp_path, capsys):
    f = tmp_path / "quat_circle.yaml"
    f.write_text("vehicle: {representation: quaternion}\n"
                 "extraction: !QuaternionExtraction {}\ntracker: !QuaternionPD {}\n"
                 "reference: !Circle {center: [0, 0, -2], radius: 1.0, speed: 0.5}\n")
    code, out, err = _run(["montecarlo", f, "--samples", 1, "--workers", 1, "--duration",
                           0.2, "--compare-unwinding", "--out", tmp_path / "o"], capsys)
    _input_error(code, out, err, "--compare-unwinding", str(f), "Circle")


def test_compare_a_tracking_and_a_regulation_file(files, tmp_path, capsys):
    circle, lee = files
    out = tmp_path / "cmp"
    code, stdout, err = _run(["compare", circle, lee, "--duration", 0.3, "--backend",
                              "diagram", "--out", out], capsys)
    assert code == 0, err
    rows = _json(out / "comparison.json")
    md = (out / "comparison.md").read_text()
    # the header says what the errors are measured against, per file; no common target
    assert "common target" not in md and "common goal: the reference x_d(t)" in md
    for r in rows:
        assert "x_d(t)" in r["error_measured_against"]
        assert f"`{r['scenario']}` (`{r['file']}`): the reference x_d(t) (!Circle)" in md
        assert r["start_and_goal_from"] == str(circle)
    # the regulation file's own goal was replaced by the first file's reference: said on
    # stderr and in its row
    assert any("is replaced by" in w and "target_position" in w for w in rows[1]["warnings"])
    assert "se3drake compare: warning: lee_hover" in err
    # the circle's row is the tracking error of `simulate` on the same file
    sim = tmp_path / "sim"
    code, _, err2 = _run(["simulate", circle, "--duration", 0.3, "--backend", "diagram",
                          "--no-plots", "--out", sim], capsys)
    assert code == 0, err2
    s = _json(sim / "summary.json")
    assert rows[0]["final_position_error_m"] == pytest.approx(s["final_tracking_error_m"],
                                                              rel=1e-9)
    assert rows[0]["max_position_error_m"] == pytest.approx(s["max_tracking_error_m"],
                                                            rel=1e-9)
    # both run from the circle's start, tracking it: errors of centimetres, not the 20 m
    # to the origin the old header claimed as the common target
    for r in rows:
        assert r["final_position_error_m"] < 0.5
    # a moving reference has no hover attitude: "n/a", not "never"
    assert "| n/a |" in md
    # the first lap (12.6 s) ends after the 0.3 s run: whole-run errors, with a warning
    assert rows[0]["tracking_error_from_s"] == 0.0
    assert any("first lap" in w and "whole run" in w for w in rows[0]["warnings"])


def test_compare_own_initial_names_each_files_goal(files, tmp_path, capsys):
    circle, lee = files
    out = tmp_path / "own"
    code, _, err = _run(["compare", lee, circle, "--own-initial", "--duration", 0.1,
                         "--backend", "diagram", "--out", out], capsys)
    assert code == 0, err
    md = (out / "comparison.md").read_text()
    rows = _json(out / "comparison.json")
    assert "own initial condition" in md and "Common initial condition" not in md
    assert rows[0]["error_measured_against"] == "target_position [0.0, 0.0, 0.0]"
    assert "x_d(t)" in rows[1]["error_measured_against"]
    assert f"`lee_hover` (`{lee}`): target_position [0.0, 0.0, 0.0]" in md
    assert [r["start_and_goal_from"] for r in rows] == [str(lee), str(circle)]
    assert not any("is replaced by" in w for r in rows for w in r.get("warnings", []))
    assert rows[1]["final_position_error_m"] < 0.5        # tracking its own circle


# -- 2. waypoint times and the tracking window ----------------------------------------

WAYPOINTS = ("reference: !Waypoints\n  points: [[0, 0, 0], [1, 0, 0], [2, 0, 0]]\n"
             "  times: [0.0, {t1}, {t2}]\nsimulation: {{duration: 22.0}}\n")


def test_waypoint_times_no_run_reaches_are_an_input_error(tmp_path, capsys):
    f = tmp_path / "far.yaml"
    f.write_text(WAYPOINTS.format(t1="1.0e9", t2="2.0e9"))
    code, out, err = _run(["simulate", f, "--out", tmp_path / "o"], capsys)
    _input_error(code, out, err, str(f), "Waypoints.times[1]", "1e+09")
    f.write_text("reference: !Waypoints {points: [[0, 0, 0], [1, 0, 0]], speed: 1.0e-12}\n")
    code, out, err = _run(["simulate", f, "--out", tmp_path / "o"], capsys)
    _input_error(code, out, err, str(f), "Waypoints.speed")


def test_a_first_leg_after_the_end_gives_whole_run_errors_with_a_warning(tmp_path, capsys):
    f = tmp_path / "slow.yaml"
    f.write_text(WAYPOINTS.format(t1="100.0", t2="200.0"))
    out = tmp_path / "o"
    code, stdout, err = _run(["simulate", f, "--duration", 0.1, "--backend", "diagram",
                              "--no-plots", "--out", out], capsys)
    assert code == 0, err
    shown = _strict(stdout)
    s = _json(out / "summary.json")
    # the window is inside the run: from its start, not "from t = 100 s"
    assert s["tracking_error_from_s"] == shown["tracking_error_from_s"] == 0.0
    assert s["rms_tracking_error_m"] == pytest.approx(s["rms_tracking_error_whole_run_m"])
    assert len(s["warnings"]) == 1 and "first leg" in s["warnings"][0]
    assert "t = 100 s" in s["warnings"][0]
    assert "se3drake simulate: warning: the first leg" in err
    # a first leg inside the run keeps its settled window, without a warning
    f.write_text("reference: !Waypoints\n  points: [[0, 0, 0], [5.0e-4, 0, 0], [1.0e-3, 0, 0]]\n"
                 "  times: [0.0, 0.05, 0.1]\n")
    code, _, err = _run(["simulate", f, "--duration", 0.1, "--backend", "diagram",
                         "--no-plots", "--out", out], capsys)
    assert code == 0, err
    s = _json(out / "summary.json")
    assert s["tracking_error_from_s"] == pytest.approx(0.05) and "warnings" not in s


# -- 3. formation members at the same point or place -----------------------------------

PAIR = """name: pair
vehicles:
  - initial: {{position: {p0}}}
    offset: {o0}
  - initial: {{position: [2.0, 0.0, 0.0]}}
    offset: [1.0, 0.0, 0.0]
  - initial: {{position: [0.0, 3.0, 0.0]}}
    offset: [0.0, 1.0, 0.0]
graph: {{kind: leader_follower, leader: 0, edges: [[1, 0], [2, 0]]}}
target: {{position: [0.0, 0.0, -2.0]}}
simulation: {{duration: 5.0}}
"""


@pytest.mark.parametrize("p0, o0, key", [
    ("[0.0, 3.0, 0.0]", "[0.0, 0.0, 0.0]", "initial.position"),       # 0 on top of 2
    ("[0.0, 0.0, 0.0]", "[1.0, 0.0, 0.0]", "offset"),                 # 0's place is 1's
    ("[0.0, 3.0, 0.0000000001]", "[0.0, 0.0, 0.0]", "initial.position"),  # 1e-10 m apart
], ids=["same_start", "same_offset", "within_tolerance"])
def test_formation_members_at_the_same_point_are_refused(tmp_path, capsys, p0, o0, key):
    f = tmp_path / "pair.yaml"
    f.write_text(PAIR.format(p0=p0, o0=o0))
    code, out, err = _run(["simulate", f, "--out", tmp_path / "o"], capsys)
    pair = ("vehicles[0]", "vehicles[2]") if key == "initial.position" else \
        ("vehicles[0]", "vehicles[1]")
    _input_error(code, out, err, str(f), f"{pair[0]}.{key}", f"{pair[1]}.{key}")
    assert not (tmp_path / "o").exists()


def test_distinct_formation_members_load(tmp_path, capsys):
    f = tmp_path / "pair.yaml"
    f.write_text(PAIR.format(p0="[0.0, 0.0, 0.0]", o0="[0.0, 0.0, 0.0]"))
    code, out, err = _run(["show-scenario", f], capsys)
    assert code == 0, err


# -- 4. delays not shorter than the run ------------------------------------------------

def test_a_link_delay_not_shorter_than_the_run_is_refused(tmp_path, capsys):
    f = tmp_path / "delayed.yaml"
    f.write_text(PAIR.format(p0="[0.0, 0.0, 0.0]", o0="[0.0, 0.0, 0.0]")
                 + "link_delay: {period: 0.05, delay: 1000.0}\n")
    code, out, err = _run(["simulate", f, "--out", tmp_path / "o"], capsys)
    _input_error(code, out, err, str(f), "link_delay.delay", "1000",
                 "simulation.duration = 5")
    # a delay that fits the file's run but not --duration: the option is named
    f.write_text(PAIR.format(p0="[0.0, 0.0, 0.0]", o0="[0.0, 0.0, 0.0]")
                 + "link_delay: {period: 0.05, delay: 0.5}\n")
    code, out, err = _run(["simulate", f, "--duration", 0.3, "--out", tmp_path / "o"],
                          capsys)
    _input_error(code, out, err, str(f), "link_delay.delay", "--duration = 0.3")


def test_a_sample_and_hold_delay_not_shorter_than_the_run_is_refused(tmp_path, capsys):
    f = tmp_path / "held.yaml"
    f.write_text("sample_and_hold: {period: 0.01, delay: 1000.0}\n"
                 "simulation: {duration: 5.0}\n")
    for verb in ("simulate", "compare", "montecarlo"):
        extra = ["--samples", 1] if verb == "montecarlo" else []
        code, out, err = _run([verb, f, *extra, "--out", tmp_path / verb], capsys)
        _input_error(code, out, err, str(f), "sample_and_hold.delay", "1000")
    f.write_text("sample_and_hold: {period: 0.01, delay: 0.3}\n")
    code, out, err = _run(["simulate", f, "--duration", 0.3, "--out", tmp_path / "o"],
                          capsys)
    _input_error(code, out, err, "sample_and_hold.delay", "--duration = 0.3")


# -- 5. absurd magnitudes and the printed summary ---------------------------------------

@pytest.mark.parametrize("text, key", [
    ("initial: {position: [1.0e308, 0.0, 0.0]}\n", "initial.position"),
    ("target_position: [0.0, -1.0e308, 0.0]\n", "target_position"),
    ("initial: {velocity: [0.0, 0.0, 1.0e308]}\n", "initial.velocity"),
    ("initial: {angular_velocity: [1.0e300, 0.0, 0.0]}\n", "initial.angular_velocity"),
    ("target_position: [2.0e9, 0.0, 0.0]\n", "target_position"),
    ("reference: !Hover {position: [1.0e308, 0.0, 0.0]}\n", "x_d(0)"),
    ("reference: !Waypoints {points: [[0, 0, 0], [1.0e308, 0, 0]], times: [0, 1]}\n",
     "Waypoints.points[1]"),
], ids=["position", "target", "velocity", "rate", "target_2e9", "hover", "waypoint"])
def test_absurd_position_loop_values_are_input_errors(tmp_path, capsys, text, key):
    f = tmp_path / "big.yaml"
    f.write_text(text)
    for verb in ("simulate", "compare"):
        code, out, err = _run([verb, f, "--duration", 0.2, "--out", tmp_path / verb],
                              capsys)
        _input_error(code, out, err, str(f), key)


def test_absurd_path_and_formation_values_are_input_errors(tmp_path, capsys):
    path = tmp_path / "path.yaml"
    path.write_text(PATH.read_text().replace("position: [0.0, 10.0, 20.0]",
                                             "position: [1.0e308, 10.0, 20.0]"))
    assert "1.0e308" in path.read_text()
    code, out, err = _run(["simulate", path, "--out", tmp_path / "p"], capsys)
    _input_error(code, out, err, str(path), "initial.position")
    tri = TRIANGLE.read_text()
    for old, new, key in (("position: [1.0, 2.0, 0.0]", "position: [1.0e308, 2.0, 0.0]",
                           "vehicles[0].initial.position"),
                          ("target: {position: [0.0, 0.0, -2.0]}",
                           "target: {position: [1.0e308, 0.0, -2.0]}", "target.position"),
                          ("offset: [-1.5, 1.2, 0.0]", "offset: [-1.5e308, 1.2, 0.0]",
                           "vehicles[1].offset")):
        f = tmp_path / "formation.yaml"
        f.write_text(tri.replace(old, new))
        assert new in f.read_text()
        code, out, err = _run(["simulate", f, "--out", tmp_path / "f"], capsys)
        _input_error(code, out, err, str(f), key)


def test_montecarlo_ranges_past_the_ceiling_are_input_errors(files, tmp_path, capsys):
    code, out, err = _run(["montecarlo", files[0], "--samples", 1, "--position-range",
                           "1e308", "--out", tmp_path / "o"], capsys)
    _input_error(code, out, err, "--position-range")


def test_the_printed_summary_is_strict_json(tmp_path, capsys, monkeypatch):
    """A non-finite number in the summary prints as null (listed under null_values), as
    in summary.json, never as the non-JSON ``Infinity``."""
    from se3drake.api import kinds as simulate        # where the verb looks it up
    real = simulate.write_outputs

    def with_infinity(res, out, **kw):
        s = real(res, out, **kw)
        s["max_position_error_m"] = float("inf")
        return s
    monkeypatch.setattr(simulate, "write_outputs", with_infinity)
    code, out, err = _run(["simulate", "--duration", 0.2, "--backend", "diagram",
                           "--no-plots", "--out", tmp_path / "o"], capsys)
    assert code == 0, err
    shown = _strict(out)
    assert shown["max_position_error_m"] is None
    assert shown["null_values"] == {"max_position_error_m": "not finite (+inf)"}
