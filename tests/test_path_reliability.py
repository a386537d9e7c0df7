"""Path-following scenarios are as reliable as the position loop (issue 11).

Every bad path file is one line on stderr, exit code 2, naming the file, the key
path and the value, and nothing is run or written; an error raised during a run
(a division by zero in a speed expression, a failing callback), divergence, a
budget or Ctrl-C end the run with a partial, strict-JSON summary saying so; a
user's files in ``--out`` are never touched; ``--meshcat`` writes animation.html;
``show-scenario`` prints YAML that loads back; ``linearize`` refuses a path file.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from se3drake.cli.app import main
from se3drake.core.errors import (EXIT_BUDGET, EXIT_DIVERGED, EXIT_INPUT, EXIT_INTERRUPTED,
                                  EXIT_STOPPED, InputError)
from se3drake.run.path_run import CSV_COLUMNS
from se3drake.scenarios.path import (PathScenarioError, dump_path_scenario, load_path_scenario,
                                     validate_path_scenario)

ROOT = Path(__file__).resolve().parent.parent
BASE_FILE = ROOT / "diagrams" / "thesis" / "fig3_4_path_circle_alpha3.yaml"
BASE = BASE_FILE.read_text()


def _sub(old, new, count=1):
    assert old in BASE, old
    return BASE.replace(old, new, count)


#: a speed profile that divides by zero at run time: smooth and positive on C (r = 10 m
#: about the origin) but singular at (5, 0, x3), where the vehicle starts.
DIVIDE = (_sub("  speed: 3.0\n", '  alpha_expr: "3 + 0.01/((x1 - 5)**2 + x2**2)"\n')
          .replace("  position: [0.0, 10.0, 20.0]\n", "  position: [5.0, 0.0, 20.0]\n"))

#: (id, file text (None: special), what stderr must name)
BAD = [
    ("negative_mass", _sub("  mass: 2.0\n", "  mass: -2.0\n"), "vehicle.mass"),
    ("mass_not_a_number", _sub("  mass: 2.0\n", "  mass: heavy\n"), "vehicle.mass"),
    ("zero_gravity", _sub("  gravity: 9.81\n", "  gravity: 0.0\n"), "vehicle.gravity"),
    ("inertia_not_positive", _sub("  inertia: [1.2416, 1.2416, 1.2416]\n",
                                  "  inertia: [1.2416, -1.0, 1.2416]\n"), "vehicle.inertia"),
    ("inertia_triangle", _sub("  inertia: [1.2416, 1.2416, 1.2416]\n",
                              "  inertia: [1.0, 1.0, 5.0]\n"), "vehicle.inertia"),
    ("inertia_count", _sub("  inertia: [1.2416, 1.2416, 1.2416]\n",
                           "  inertia: [1.2416, 1.2416]\n"), "vehicle.inertia"),
    ("positive_pole", _sub("  speed: [-1.0, -1.5, -2.0]\n", "  speed: [-1.0, 1.5, -2.0]\n"),
     "poles.speed[1]"),
    ("zero_pole", _sub("  path: [-1.0, -1.5, -2.0, -2.5]\n", "  path: [-1.0, -1.5, 0.0, -2.5]\n"),
     "poles.path[2]"),
    ("pole_count", _sub("  yaw: [-2.0, -3.0]\n", "  yaw: [-2.0]\n"), "poles.yaw"),
    ("unknown_integrator", _sub("runge_kutta3", "runge_kutta99"), "simulation.integrator"),
    ("max_step_zero", _sub("  max_step: 0.1\n", "  max_step: 0.0\n"), "simulation.max_step"),
    ("max_step_nan", _sub("  max_step: 0.1\n", "  max_step: .nan\n"), "simulation.max_step"),
    ("negative_log_period", _sub("  log_period: 0.05\n", "  log_period: -0.05\n"),
     "simulation.log_period"),
    ("infinite_duration", _sub("  duration: 60.0\n", "  duration: .inf\n"),
     "simulation.duration"),
    ("unknown_backend", _sub("  log_period: 0.05\n", "  log_period: 0.05\n  backend: fast\n"),
     "simulation.backend"),
    ("non_finite_position", _sub("  position: [0.0, 10.0, 20.0]\n",
                                 "  position: [0.0, .nan, 20.0]\n"), "initial.position[1]"),
    ("euler_singular", _sub("  euler: [0.39269908169872414, 0.39269908169872414,",
                            "  euler: [0.39269908169872414, 1.5707963267948966,"),
     "initial.euler[1]"),
    ("zero_thrust", _sub("  zeta: 19.62\n", "  zeta: 0.0\n"), "initial.zeta"),
    ("zero_radius", _sub("  radius: 10.0\n", "  radius: 0.0\n"), "radius"),
    ("zero_speed", _sub("  speed: 3.0\n", "  speed: 0.0\n"), "speed"),
    ("unknown_path_block", _sub("path: !HorizontalCircle", "path: !Square"), "!Square"),
    ("unsafe_expression", _sub("  speed: 3.0\n", "  alpha_expr: \"__import__('os')\"\n"),
     "alpha_expr"),
    ("speed_changes_sign", _sub("  speed: 3.0\n", '  alpha_expr: "x1"\n'),
     "changes sign"),
    ("path_cannot_be_built", _sub("  speed: 3.0\n", '  alpha_expr: "sqrt(-1 - x1*x1)"\n'),
     "path (!HorizontalCircle)"),
    ("unknown_key", _sub("  gravity: 9.81\n", "  gravity: 9.81\n  gravityy: 9.8\n"),
     "vehicle.gravityy"),
    ("duplicate_key", _sub("  mass: 2.0\n", "  mass: 2.0\n  mass: 3.0\n"), "'mass'"),
    ("empty_file", "", None),
    ("comments_only", "# nothing here\n# path: !HorizontalCircle {}\n", None),
    ("directory", None, None),
    ("not_utf8", None, None),
]


def _write_bad(tmp_path, name, text):
    f = tmp_path / f"{name}.yaml"
    if name == "directory":
        f.mkdir()
    elif name == "not_utf8":
        f.write_bytes(BASE.encode("utf-8").replace(b"Thesis Figure 3.4", b"Th\xe9se \xff"))
    else:
        f.write_text(text)
    return f


@pytest.mark.parametrize("name, text, key", BAD, ids=[b[0] for b in BAD])
def test_bad_path_file_is_one_line_exit_2_naming_the_key(tmp_path, capsys, name, text, key):
    f = _write_bad(tmp_path, name, text)
    out = tmp_path / "out"
    rc = main(["simulate", str(f), "--out", str(out), "--backend", "diagram"])
    cap = capsys.readouterr()
    assert rc == EXIT_INPUT, cap.err
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert len(lines) == 1, cap.err
    assert lines[0].startswith("se3drake simulate: ")
    assert str(f) in lines[0]
    if key is not None:
        assert key in lines[0], lines[0]
    assert "Traceback" not in cap.err + cap.out
    assert not out.exists()            # checked before anything was built or written


def test_validate_names_the_key_without_a_file():
    sc = load_path_scenario(BASE_FILE)
    with pytest.raises(InputError, match="--duration must be a finite number"):
        validate_path_scenario(sc, duration=float("inf"))
    sc.simulation.log_period = 10.0
    with pytest.raises(ValueError, match="simulation.log_period"):
        validate_path_scenario(sc, duration=1.0)
    with pytest.raises(PathScenarioError, match="<yaml string>: vehicle.mass must be"):
        load_path_scenario(data=_sub("  mass: 2.0\n", "  mass: -1.0\n"))
    with pytest.raises(PathScenarioError, match="is not a path-following scenario"):
        load_path_scenario(data="name: x\ntranslational: !SaturatedPD {}\n")


def test_duration_override_is_checked_against_the_file(tmp_path, capsys):
    rc = main(["simulate", str(BASE_FILE), "--out", str(tmp_path / "o"), "--duration", "0.06"])
    err = capsys.readouterr().err
    assert rc == EXIT_INPUT and "simulation.log_period" in err and str(BASE_FILE) in err
    assert not (tmp_path / "o").exists()


def _summary(folder):
    text = (folder / "summary.json").read_text()

    def refuse(c):
        raise AssertionError(f"non-strict JSON constant {c}")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("backend", ["diagram", "compiled"])
def test_speed_expression_dividing_by_zero_stops_the_run(tmp_path, capsys, backend):
    # smooth and positive on C, but singular at (5, 0, x3), where the vehicle starts
    f = tmp_path / "divide.yaml"
    f.write_text(DIVIDE)
    out = tmp_path / "out"
    rc = main(["simulate", str(f), "--out", str(out), "--duration", "0.3",
               "--backend", backend])
    cap = capsys.readouterr()
    assert rc == EXIT_STOPPED
    assert "Traceback" not in cap.err + cap.out
    s = _summary(out)
    assert s["status"] == "stopped"
    assert "t = 0 s" in s["status_reason"]
    if backend == "diagram":
        assert "ZeroDivisionError" in s["status_reason"]
    assert "run stopped" in cap.err and json.loads(cap.out)["status"] == "stopped"
    assert (out / "trajectory.csv").read_text().splitlines()[0].split(",") == CSV_COLUMNS


def _raise_after(monkeypatch, t_stop, exc):
    from se3drake.blocks.path_following.law import PathFollowingLaw
    control = PathFollowingLaw.control

    def failing(self, chi, t=None):
        if t is not None and float(t) > t_stop:
            raise exc
        return control(self, chi, t)
    monkeypatch.setattr(PathFollowingLaw, "control", failing)


def test_callback_error_mid_run_keeps_the_partial_result(tmp_path, capsys, monkeypatch):
    _raise_after(monkeypatch, 0.2, RuntimeError("the callback failed"))
    out = tmp_path / "out"
    rc = main(["simulate", str(BASE_FILE), "--out", str(out), "--duration", "1.0",
               "--backend", "diagram", "--no-plots"])
    cap = capsys.readouterr()
    assert rc == EXIT_STOPPED and "Traceback" not in cap.err
    s = _summary(out)
    assert s["status"] == "stopped" and s["requested_duration_s"] == 1.0
    assert "RuntimeError: the callback failed" in s["status_reason"]
    assert 0.1 < s["duration_s"] < 0.3 and s["final_path_error_m"] is not None
    rows = (out / "trajectory.csv").read_text().splitlines()
    assert len(rows) > 3


def test_ctrl_c_writes_the_interrupted_run(tmp_path, capsys, monkeypatch):
    _raise_after(monkeypatch, 0.2, KeyboardInterrupt())
    out = tmp_path / "out"
    rc = main(["simulate", str(BASE_FILE), "--out", str(out), "--duration", "1.0",
               "--backend", "diagram", "--no-plots"])
    assert rc == EXIT_INTERRUPTED
    s = _summary(out)
    assert s["status"] == "interrupted" and "Ctrl-C" in s["status_reason"]


def test_divergence_from_the_path_is_reported(tmp_path, capsys):
    f = tmp_path / "fast.yaml"
    f.write_text(_sub("  velocity: [-1.0, 0.0, 0.0]\n", "  velocity: [-40.0, 0.0, 25.0]\n")
                 .replace("  accuracy: 1.0e-6\n", "  accuracy: 1.0e-3\n")
                 .replace("  log_period: 0.05\n", "  log_period: 0.0\n"
                          "  divergence_factor: 1.5\n"))
    out = tmp_path / "out"
    rc = main(["simulate", str(f), "--out", str(out), "--duration", "2.0",
               "--backend", "diagram", "--no-plots"])
    cap = capsys.readouterr()
    assert rc == EXIT_DIVERGED, cap.err
    s = _summary(out)
    assert s["status"] == "diverged"
    assert "distance to the path" in s["status_reason"]
    assert s["duration_s"] < 2.0


def test_wall_clock_budget_stops_the_run(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["simulate", str(BASE_FILE), "--out", str(out), "--duration", "30",
               "--backend", "diagram", "--no-plots", "--max-wall-time", "0.2"])
    assert rc == EXIT_BUDGET
    s = _summary(out)
    assert s["status"] == "stopped" and "wall-clock budget" in s["status_reason"]
    assert s["duration_s"] < 30.0


def test_user_files_in_out_are_untouched_and_need_force(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    (out / "summary.json").write_text("my own summary\n")
    args = ["simulate", str(BASE_FILE), "--out", str(out), "--duration", "0.2",
            "--backend", "diagram", "--no-plots"]
    rc = main(args)
    cap = capsys.readouterr()
    assert rc == EXIT_INPUT and "--force" in cap.err and "notes.txt" in cap.err
    assert "running" not in cap.err                      # refused before the run
    assert (out / "summary.json").read_text() == "my own summary\n"
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "summary.json"]
    rc = main(args + ["--force"])
    assert rc == 0
    assert (out / "notes.txt").read_text() == "mine\n"
    s = _summary(out)
    assert s["status"] == "completed" and s["files"] == ["trajectory.csv", "summary.json"]
    # notes.txt is still not se3drake's: the next run needs --force again, and replaces
    # only se3drake's files
    assert main(args[:-1]) == EXIT_INPUT
    assert (out / "trajectory.csv").exists() and (out / "summary.json").exists()
    rc = main(args[:-1] + ["--force"])
    assert rc == 0 and (out / "path_following.png").exists()
    assert (out / "notes.txt").read_text() == "mine\n"
    assert not any(p.name.startswith(".se3drake-staging") for p in out.iterdir())


def test_meshcat_writes_the_animation_for_a_path_file(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["simulate", str(BASE_FILE), "--out", str(out), "--duration", "0.3",
               "--backend", "diagram", "--no-plots", "--meshcat"])
    assert rc == 0
    page = out / "animation.html"
    assert page.stat().st_size > 100_000 and "<html" in page.read_text()[:2000].lower()
    assert "animation.html" in _summary(out)["files"]


@pytest.mark.parametrize("text", [
    BASE,
    _sub("path: !HorizontalCircle\n  radius: 10.0\n  height: 20.0\n  center: [0.0, 0.0]\n"
         "  speed: 3.0\n  yaw: 0.0\n",
         "path: !Ellipse\n  a: 12.0\n  b: 8.0\n  height: 20.0\n"
         "  alpha_expr: \"3 + 0.5*sin(atan2(x2, x1))\"\n  beta_expr: \"0.1*x1\"\n"),
], ids=["circle", "ellipse_expressions"])
def test_show_scenario_prints_yaml_that_loads_back(tmp_path, capsys, text):
    f = tmp_path / "s.yaml"
    f.write_text(text)
    rc = main(["show-scenario", str(f)])
    cap = capsys.readouterr()
    assert rc == 0
    assert "path: !" in cap.out
    sc = load_path_scenario(f)
    back = load_path_scenario(data=cap.out)
    assert back == sc
    assert dump_path_scenario(back) == cap.out


def test_linearize_refuses_a_path_file(tmp_path, capsys):
    rc = main(["linearize", str(BASE_FILE), "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    assert rc == EXIT_INPUT
    assert "path-following scenario" in cap.err and str(BASE_FILE) in cap.err
    assert "Traceback" not in cap.err


def test_no_traceback_from_the_command(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(_sub("  mass: 2.0\n", "  mass: -2.0\n"))
    divide = tmp_path / "divide.yaml"
    divide.write_text(DIVIDE)
    cmd = [sys.executable, "-m", "se3drake", "simulate"]
    p = subprocess.run(cmd + [str(bad), "--out", str(tmp_path / "o1")], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == EXIT_INPUT
    assert p.stderr.strip().splitlines() == [
        f"se3drake simulate: {bad}: vehicle.mass must be a finite number > 0, got -2.0"]
    p = subprocess.run(cmd + [str(divide), "--out", str(tmp_path / "o2"), "--duration", "0.2",
                              "--backend", "diagram"], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == EXIT_STOPPED
    assert "Traceback" not in p.stderr and "run stopped: ZeroDivisionError" in p.stderr
    assert json.loads((tmp_path / "o2" / "summary.json").read_text())["status"] == "stopped"
