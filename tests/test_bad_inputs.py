"""Every class of bad position-loop input is one line naming the key, exit code 2, no traceback.

Each case is a scenario file (or options) a user could write; the command must refuse it
before anything is built, name the file and the key path (or the option) and the value in
one line on stderr, exit with code 2, and leave the output folder untouched.
"""

import subprocess
import sys
from pathlib import Path

import pytest

from se3drake.cli.app import main

ROOT = Path(__file__).resolve().parents[1]

#: (id, YAML text, text the message must contain)
BAD_FILES = [
    ("infinite_mass", "vehicle: {mass: .inf}\n", "vehicle.mass"),
    ("nan_gravity", "vehicle: {gravity: .nan}\n", "vehicle.gravity"),
    ("negative_mass", "vehicle: {mass: -2.0}\n", "vehicle.mass"),
    ("zero_gravity", "vehicle: {gravity: 0.0}\n", "vehicle.gravity"),
    ("inertia_triangle", "vehicle: {inertia: [[1, 0, 0], [0, 1, 0], [0, 0, 3]]}\n",
     "triangle inequality"),
    ("inertia_not_spd", "vehicle: {inertia: [[1, 0, 0], [0, -1, 0], [0, 0, 1]]}\n",
     "vehicle.inertia"),
    ("unknown_representation", "vehicle: {representation: euler_angles}\n",
     "vehicle.representation"),
    ("nonfinite_target", "target_position: [0.0, .inf, 0.0]\n", "target_position[1]"),
    ("nonfinite_initial", "initial: {velocity: [.nan, 0, 0]}\n", "initial.velocity[0]"),
    ("not_a_rotation", "initial: {attitude: [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}\n",
     "initial.attitude"),
    ("unknown_key", "vehicle: {mass: 2.0, colour: red}\n", "vehicle.colour"),
    ("unknown_block", "tracker: !PID {}\n", "!PID"),
    ("wrong_type", "vehicle: {mass: heavy}\n", "vehicle.mass"),
    ("duplicate_key", "vehicle: {mass: 2.0}\nvehicle: {mass: 3.0}\n", "given twice"),
    ("gain_breaks_theorem", "translational: !NestedSaturation {M1: [3, 3, 3], M2: [5, 5, 5]}\n",
     "M1j < M2j/2"),
    ("integrator", "simulation: {integrator: rk4}\n", "simulation.integrator"),
    ("max_step_zero", "simulation: {max_step: 0.0}\n", "simulation.max_step"),
    ("max_step_nan", "simulation: {max_step: .nan}\n", "simulation.max_step"),
    ("log_period_negative", "simulation: {log_period: -0.1}\n", "simulation.log_period"),
    ("log_period_too_long", "simulation: {duration: 5.0, log_period: 10.0}\n",
     "simulation.log_period"),
    ("duration_infinite", "simulation: {duration: .inf}\n", "simulation.duration"),
    ("duration_huge", "simulation: {duration: 1.0e9}\n", "simulation.duration"),
    ("accuracy", "simulation: {accuracy: 2.0}\n", "simulation.accuracy"),
    ("budget", "simulation: {max_wall_time: -1.0}\n", "simulation.max_wall_time"),
    ("negative_seed", "disturbance: {force: 0.5, torque: 0.5, period: 0.01, seed: -3}\n",
     "disturbance.seed"),
    ("hold_buffer", "sample_and_hold: {period: 1.0e-9, delay: 0.2}\n", "sample_and_hold"),
    ("sensors_without_estimator", "sensors: {}\n", "sensors"),
    ("coaxial_mass_mismatch",
     (ROOT / "diagrams/thesis/fig6_3_coaxial_hil.yaml").read_text().replace(
         "  mass: 2.5306", "  mass: 2.0"), "vehicle.mass"),
    ("actuator_state_without_actuator", "initial: {actuator_state: [1, 2, 3, 4]}\n",
     "initial.actuator_state"),
    ("backend", "simulation: {backend: gpu}\n", "simulation.backend"),
]


def _run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def _assert_clean_error(code, err, needle):
    assert code == 2, err
    assert "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert needle in lines[0], lines[0]


@pytest.mark.parametrize("case", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_scenario_file_is_one_line_naming_the_key(case, tmp_path, capsys):
    name, text, needle = case
    f = tmp_path / f"{name}.yaml"
    f.write_text(text)
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("a user's file")
    for verb in (["simulate"], ["linearize"], ["show-scenario"]):
        argv = verb + [str(f)] + (["--out", str(out), "--force"] if verb[0] != "show-scenario"
                                  else [])
        code, _, err = _run(argv, capsys)
        _assert_clean_error(code, err, needle)
        assert str(f) in err
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]


@pytest.mark.parametrize("what", ["folder", "empty", "comments", "binary", "missing", "list"])
def test_files_that_are_not_scenarios(what, tmp_path, capsys):
    f = tmp_path / "s.yaml"
    if what == "folder":
        f.mkdir()
    elif what == "empty":
        f.write_text("")
    elif what == "comments":
        f.write_text("# nothing here\n# at all\n")
    elif what == "binary":
        f.write_bytes(b"\xff\xfe\x00name: x")
    elif what == "list":
        f.write_text("- 1\n- 2\n")
    for verb in ("simulate", "show-scenario", "linearize", "delay-margin"):
        code, _, err = _run([verb, str(f)] + (["--out", str(tmp_path / "o")]
                                              if verb != "show-scenario" else []), capsys)
        assert code == 2 and "Traceback" not in err, err
        assert str(f) in err


@pytest.mark.parametrize("argv,needle", [
    (["simulate", "--duration", "0"], "--duration"),
    (["simulate", "--duration", "nan"], "--duration"),
    (["simulate", "--duration", "inf"], "--duration"),
    (["simulate", "--duration", "-1"], "--duration"),
    (["simulate", "--max-wall-time", "0"], "--max-wall-time"),
    (["simulate", "--out", ""], "--out"),
    (["compare", "diagrams/compare/tracker_quaternion.yaml", "--duration", "0"], "--duration"),
    (["delay-margin", "diagrams/thesis/fig6_3_coaxial_hil.yaml", "--max-delay", "-1"],
     "--max-delay"),
    (["delay-margin", "diagrams/thesis/fig6_3_coaxial_hil.yaml", "--max-delay", "inf"],
     "--max-delay"),
])
def test_bad_options_are_one_line(argv, needle, capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(ROOT)
    if "--out" not in argv:
        argv = argv + ["--out", str(tmp_path / "o")]
    code, _, err = _run(argv, capsys)
    _assert_clean_error(code, err, needle)


def test_out_that_cannot_be_a_folder(tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("keep me")
    for out, needle in ((f, "is a file"), (f / "sub", "under the file")):
        code, _, err = _run(["simulate", "--out", str(out), "--duration", "0.1"], capsys)
        _assert_clean_error(code, err, needle)
    assert f.read_text() == "keep me"


def test_path_following_file_on_a_position_loop_verb(capsys, tmp_path):
    f = ROOT / "diagrams/thesis/fig3_4_path_circle_alpha3.yaml"
    for verb in ("linearize", "delay-margin", "compare"):
        code, _, err = _run([verb, str(f), "--out", str(tmp_path / verb)], capsys)
        _assert_clean_error(code, err, "path-following scenario")


def test_compare_runs_every_file_to_the_first_files_target(tmp_path):
    """The header claims a common initial condition and target: both are copied."""
    from se3drake.studies.compare import compare
    a = tmp_path / "a.yaml"
    b = tmp_path / "b.yaml"
    a.write_text("target_position: [1.0, 0.0, 0.0]\nsimulation: {duration: 0.5}\n")
    b.write_text("target_position: [0.0, 5.0, 0.0]\nsimulation: {duration: 0.5}\n"
                 "initial: {position: [9.0, 9.0, 9.0]}\n")
    rows, runs, first = compare([a, b])
    assert [r["status"] for r in rows] == ["completed", "completed"]
    # same start and the same target: the same run
    assert rows[0]["final_position_error_m"] == pytest.approx(rows[1]["final_position_error_m"])
    assert runs[0][2][0] == pytest.approx(runs[1][2][0])


def test_compare_keeps_the_other_rows_when_one_run_stops(tmp_path, capsys):
    """A run stopped at a singularity keeps its row (status stopped); the others stay."""
    import json
    good = tmp_path / "good.yaml"
    good.write_text("name: good\n")                   # the default: starts at (1, 1, 1)
    bad = tmp_path / "singular.yaml"
    # The heading looks at the start point itself: h = p - x = 0 at once.
    bad.write_text("name: singular\nextraction: !RotationExtraction\n"
                   "  heading: !LookAtPoint {point: [1.0, 1.0, 1.0]}\n")
    out = tmp_path / "cmp"
    code = main(["compare", str(good), str(bad), "--out", str(out), "--duration", "1"])
    err = capsys.readouterr().err
    rows = json.loads((out / "comparison.json").read_text())
    assert [r["scenario"] for r in rows] == ["good", "singular"]
    assert rows[0]["status"] == "completed"
    assert rows[1]["status"] == "stopped" and "heading" in rows[1]["status_reason"]
    assert code == 3
    assert "Traceback" not in err


def test_no_traceback_reaches_the_user_in_a_fresh_process(tmp_path):
    """The installed command (a new interpreter), a bad file: one line, exit 2."""
    f = tmp_path / "bad.yaml"
    f.write_text("vehicle: {mass: .inf}\n")
    r = subprocess.run([sys.executable, "-m", "se3drake", "simulate", str(f), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "vehicle.mass" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = subprocess.run([sys.executable, "-m", "se3drake", "simulate", str(f), "--out",
                        str(tmp_path / "o"), "--debug"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode != 0 and "Traceback" in r.stderr
