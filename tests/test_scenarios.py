"""Scenario files, the CLI, and the thesis's four Chapter 5 closed loops."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from se3drake.scenarios.tracking import Scenario, ScenarioError, dump_scenario, load_scenario
from se3drake.run.tables import CSV_COLUMNS
from se3drake.run.simulate import run
from se3drake.run.summary import summarize

ROOT = Path(__file__).resolve().parent.parent
#: The four noise-free Chapter 5 loops (Figures 5.1, 5.2, 5.5, 5.6).
THESIS = [ROOT / "diagrams" / "thesis" / f"{n}.yaml" for n in (
    "fig5_1_rotation_upright", "fig5_2_rotation_upside_down",
    "fig5_5_quaternion_upright", "fig5_6_quaternion_upside_down")]


def test_the_four_chapter5_files_are_shipped():
    names = {p.stem for p in THESIS}
    assert {"fig5_1_rotation_upright", "fig5_2_rotation_upside_down",
            "fig5_5_quaternion_upright", "fig5_6_quaternion_upside_down"} <= names


@pytest.mark.parametrize("path", THESIS, ids=lambda p: p.stem)
def test_thesis_scenario_converges_to_hover(path):
    """Section 5.4: every case converges to the desired equilibrium (x, v, R, Omega)."""
    sc = load_scenario(path)
    res = run(sc, progress=False)
    s = summarize(res)
    assert s["final_position_error_m"] < 1e-3
    assert s["settling_time_s"] is not None and s["settling_time_s"] < 18.0
    assert s["final_attitude_error_rad"] < 1e-3
    assert np.linalg.norm(res.v[-1]) < 1e-3 and np.linalg.norm(res.Omega[-1]) < 1e-3
    # Thrust magnitude stays within the bounds of (5.1): m (g - M23) <= u1 <= m |g e3 + M2|.
    m, g = sc.vehicle.mass, sc.vehicle.gravity
    M2 = np.asarray(sc.translational.M2)
    assert res.u[:, 0].min() >= m * (g - M2[2]) - 1e-9
    assert res.u[:, 0].max() <= m * np.sqrt(M2[0] ** 2 + M2[1] ** 2 + (g + M2[2]) ** 2) + 1e-9


def test_case2_drift_and_KR():
    """Section 5.4.1: the upside-down case drifts while flipping; a larger K_R drifts less."""
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml")
    d200 = summarize(run(sc, progress=False))["max_position_error_m"]
    sc.tracker.KR = 800.0
    d800 = summarize(run(sc, progress=False))["max_position_error_m"]
    assert 4.0 < d200 < 8.0        # the thesis: "around 6 m"
    assert d800 < 0.75 * d200


def test_default_scenario_is_figure_5_2():
    """The embedded default (no file) is Figure 5.2; the schema's defaults, what a file
    that omits a key gets, differ from it only in the name, the description and the
    attitude (upright: tests/test_defaults.py)."""
    file_sc = load_scenario(ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml")
    assert dump_scenario(file_sc) == dump_scenario(load_scenario(None))
    neutral = Scenario()
    neutral.name, neutral.description = file_sc.name, file_sc.description
    neutral.initial.attitude = file_sc.initial.attitude
    assert dump_scenario(neutral) == dump_scenario(file_sc)


def test_scenario_round_trips_through_yaml():
    for p in THESIS:
        sc = load_scenario(p)
        again = load_scenario(data=dump_scenario(sc))
        assert dump_scenario(again) == dump_scenario(sc)


def test_swapping_a_stage_is_one_key(tmp_path):
    text = (ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml").read_text()
    start = text.index("translational: !NestedSaturation")
    end = text.index("\n# ", start)
    swapped = text[:start] + "translational: !SaturatedPD {kx: [1, 1, 1], kv: [2, 2, 2]}" \
        + text[end:]
    sc = load_scenario(data=swapped)
    assert type(sc.translational).__name__ == "SaturatedPD"
    s = summarize(run(sc, progress=False))
    assert s["final_position_error_m"] < 1e-3


@pytest.mark.parametrize("text,pattern", [
    ("translational: !NestedSaturation {K9: 1}", r"translational\.K9: unknown key"),
    ("vehicle: {mass: heavy}", r"vehicle\.mass: expected a number, got 'heavy'"),
    ("bogus: 1", r"bogus: unknown key for Scenario"),
    ("translational: !PID {}", r"unknown tag !PID at translational \(line 1\); known tags "
                               r"here: !NestedSaturation, !SaturatedPD"),
    ("initial: {attitude: [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}",
     r"initial\.attitude is not a rotation matrix: det R = -1"),
    ("translational: !NestedSaturation {M1: [3, 2, 2]}", r"M1j < M2j/2 .* axis j=1"),
    ("translational: !NestedSaturation {M2: [5, 5, 10]}", r"M23 < g"),
    ("tracker: !ModifiedTrace {KR: -1}", r"K_R > 0"),
    ("tracker: !QuaternionPD {}", r"different attitude"),
    ("extraction: !QuaternionExtraction {}\ntracker: !QuaternionPD {}",
     r"quaternion tracker needs vehicle.representation: quaternion"),
])
def test_bad_scenarios_name_the_file_and_the_key(tmp_path, text, pattern):
    p = tmp_path / "bad.yaml"
    p.write_text(text + "\n")
    with pytest.raises(ScenarioError, match=pattern) as e:
        load_scenario(p)
    assert str(p) in str(e.value)


def test_cli_simulate_writes_the_documented_files(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "se3drake", "simulate", "--out", str(out),
                        "--duration", "12"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with open(out / "trajectory.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0][:len(CSV_COLUMNS)] == CSV_COLUMNS
    data = np.array(rows[1:], dtype=float)
    t = data[:, 0]
    assert abs(t[-1] - 12.0) < 1e-9 and np.all(np.diff(t) >= 0)
    R = data[:, 7:16].reshape(-1, 3, 3)
    assert np.allclose(R[0], np.diag([1.0, -1.0, -1.0]))            # Fig. 5.2's start
    assert np.max(np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3))) < 1e-6
    summary = json.loads((out / "summary.json").read_text())
    for key in ("scenario", "duration_s", "final_position_error_m", "max_position_error_m",
                "settling_time_s", "final_attitude_error_rad", "max_thrust_N",
                "max_torque_Nm", "wall_time_s"):
        assert key in summary
    assert summary["scenario"] == "fig5_2_rotation_upside_down"
    err = np.linalg.norm(data[:, 1:4], axis=1)
    assert summary["max_position_error_m"] == pytest.approx(err.max(), rel=1e-6)
    assert summary["final_position_error_m"] == pytest.approx(err[-1], rel=1e-5, abs=1e-9)
    for png in ("trajectory.png", "speed.png", "body_axes_sphere.png", "inputs.png"):
        assert (out / png).stat().st_size > 10_000


def test_cli_reports_a_bad_file_cleanly(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("vehicle: {massive: 2}\n")
    r = subprocess.run([sys.executable, "-m", "se3drake", "simulate", str(p), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "vehicle.massive: unknown key" in r.stderr and str(p) in r.stderr
    assert "Traceback" not in r.stderr


def test_a_run_that_meets_a_singularity_stops_with_time_and_state(tmp_path):
    """LookAtPoint straight above the vehicle while its thrust is vertical: b1d is
    undefined.  The run must stop with a clear error (time, condition, state), never NaN.
    (A point straight above the *target* is refused at load; this start's velocity
    cancels the horizontal part of T_d, so the thrust is vertical under the point.)"""
    from se3drake.core._system import SingularConfigurationError
    p = tmp_path / "singular.yaml"
    p.write_text("initial: {position: [0, 0, 0], velocity: [-0.49475991368027483, 0, 0], "
                 "attitude: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}\n"
                 "target_position: [-1, 0, 0]\n"
                 "extraction: !RotationExtraction {heading: !LookAtPoint {point: [0, 0, -5]}}\n")
    sc = load_scenario(p)
    with pytest.raises(SingularConfigurationError) as e:
        run(sc, duration=1.0, progress=False)
    msg = str(e.value)
    assert "t = 0" in msg and "heading h parallel to the thrust" in msg and "tx_jet" in msg
    r = subprocess.run([sys.executable, "-m", "se3drake", "simulate", str(p), "--out",
                        str(tmp_path / "o"), "--no-plots"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 3 and "run stopped" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("side", ["tune:\n  samples: 2\n",
                                  "robustness:\n  mass_scale: [0.9, 1.1]\n"])
def test_a_file_of_only_a_side_block_is_the_default_scenario(tmp_path, side):
    """A file holding only ``tune:`` or ``robustness:`` (and comments) is the neutral
    default scenario with that block: every key at its default (it used to fail with
    "expected str, bytes or os.PathLike object, not NoneType")."""
    from se3drake.scenarios.tracking import Scenario
    p = tmp_path / "only.yaml"
    p.write_text("# a side block only\n" + side + "# end\n")
    sc = load_scenario(p)
    ref = Scenario()
    assert sc.name == "only" and sc.vehicle == ref.vehicle
    assert sc.translational == ref.translational and sc.tracker == ref.tracker
