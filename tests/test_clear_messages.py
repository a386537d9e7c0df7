"""Issue 18: each bad input is one clear line naming the file and the key or option
(exit code 2, no traceback), and a compiled run's stop names the block as the
diagram's does.  Every case goes through ``se3drake.cli.app.main`` in-process."""

import json
import re
import sys
import warnings
from pathlib import Path

import pytest

from se3drake.cli.app import main

ROOT = Path(__file__).resolve().parents[1]
PATH_CIRCLE = ROOT / "diagrams/thesis/fig3_4_path_circle_alpha3.yaml"

#: a short position-loop scenario (0.1 s) the cases below edit.
BASE = """name: clear_messages
tracker: !ModifiedTrace
  KR: 1.0
  KOmega: 1.0
  a: [0.9, 1.0, 1.1]
simulation:
  duration: 0.1
"""

#: a start straight below a LookAtPoint while the nested saturation's T_d is vertical
#: (the velocity cancels its horizontal part for e = 1 m and the default gains): the
#: heading is along the thrust at t = 0, a singular configuration in flight (the point
#: is not above the target, so the file is valid).
SINGULAR = """name: singular_heading
initial: {position: [0, 0, 0], velocity: [-0.49475991368027483, 0, 0],
          attitude: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
target_position: [-1, 0, 0]
extraction: !RotationExtraction {heading: !LookAtPoint {point: [0, 0, -5]}}
simulation: {duration: 0.1}
"""


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _one_clear_line(err, *words):
    """The error is one line naming every word (the file, the key), no traceback."""
    assert "Traceback" not in err and "__tag__" not in err, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def _write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


# -- 1. the compiled backend names the block, as the diagram backend does --------------

def test_a_singular_stop_names_the_same_block_in_both_backends(tmp_path, capsys):
    f = _write(tmp_path, SINGULAR)
    stops = {}
    for backend in ("diagram", "compiled"):
        out = tmp_path / f"out_{backend}"
        rc, _, err = _cli(capsys, "simulate", f, "--backend", backend, "--no-plots",
                          "--out", out)
        assert rc == 3, err
        stops[backend] = [ln for ln in err.splitlines() if "run stopped:" in ln][-1]
        summary = json.loads((out / "summary.json").read_text())
        assert summary["status"] == "stopped"
        assert "AttitudeExtractor" in summary["status_reason"]
    for msg in stops.values():            # the block by class, the condition, the time
        assert "AttitudeExtractor" in msg and "t = 0" in msg
        assert "heading h parallel to the thrust" in msg
    assert "AttitudeExtractor 'extraction'" in stops["compiled"]   # and by Drake name
    assert "compiled loop" in stops["compiled"]


def test_compiled_non_finite_entries_are_named_by_block_state_and_port(tmp_path):
    """The generated functions report a non-finite entry by its index; the message says
    which block's state (by name) or which output port of which block."""
    from se3drake.core._system import SingularConfigurationError
    from se3drake.scenarios.tracking import load_scenario
    from se3drake.run.simulate import compiled_loop
    cl = compiled_loop(load_scenario(_write(tmp_path, SINGULAR)), log=True)
    system, plan = cl.system, cl.plan
    ctx = system.GetMyContextFromRoot(cl.diagram.CreateDefaultContext())
    i = plan["state_names"].index("plant[6] (R[0,0])")
    system.functions.g[0] = float(i)
    with pytest.raises(SingularConfigurationError) as e:
        system._fail("derivatives", -1, ctx)
    msg = str(e.value)
    assert msg.startswith("VehiclePlant 'plant' at t = 0 s: the derivative of its state "
                          "plant[6] (R[0,0]) is not finite"), msg
    assert not re.search(r"\bx\d+\b|output_\d", msg)
    out = next(o for o in plan["outputs"] if o["name"] == "tracker.control")
    system.functions.g[0] = 1.0
    with pytest.raises(SingularConfigurationError) as e:
        system._fail(out["function"], -1, ctx)
    msg = str(e.value)
    assert msg.startswith("AttitudeTracker 'tracker' at t = 0 s: its output 'control'[1] "
                          "is not finite"), msg
    assert "output_" not in msg


# -- 2. a gain the linearisation overflows on ----------------------------------------------

@pytest.mark.parametrize("edit, key", [
    (("KR: 1.0", "KR: 1.0e+308"), "tracker.KR"),
    (("name: clear_messages\n", "name: clear_messages\ntranslational: !SaturatedPD "
      "{kx: [1.0e+300, 1.0e+300, 1.0e+300], kv: [2.0e+300, 2.0, 2.0]}\n"),
     "translational.kv[0]")])
def test_linearize_names_the_gain_that_overflows(tmp_path, capsys, edit, key):
    f = _write(tmp_path, BASE.replace(*edit))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rc, _, err = _cli(capsys, "linearize", f, "--out", tmp_path / "lin")
    assert rc == 2, err
    line = _one_clear_line(err, str(f), key, "not finite")
    assert "Array must not contain" not in line
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]


# -- 3. --vary is the option's, not the file's ---------------------------------------------

def test_a_bad_vary_range_names_the_option(tmp_path, capsys):
    f = _write(tmp_path, BASE)
    out = tmp_path / "rob"
    rc, _, err = _cli(capsys, "robustness", f, "--samples", "2", "--vary", "mass_scale=-1,1",
                      "--out", out)
    assert rc == 2
    line = _one_clear_line(err, "--vary mass_scale", "> 0")
    assert "robustness.mass_scale" not in line
    assert not out.exists()


# -- 4. a vertical heading -------------------------------------------------------------------

@pytest.mark.parametrize("heading, words", [
    ("!ConstantHeading {direction: [0.0, 0.0, 1.0]}", ("heading", "direction", "vertical")),
    ("!LookAtPoint {point: [0.0, 0.0, -5.0]}", ("heading", "point", "straight above"))])
@pytest.mark.parametrize("verb", ["simulate", "linearize"])
def test_a_vertical_heading_names_the_file_and_the_key(tmp_path, capsys, heading, words,
                                                       verb):
    f = _write(tmp_path, BASE + f"extraction: !RotationExtraction {{heading: {heading}}}\n")
    out = tmp_path / "out"
    rc, _, err = _cli(capsys, verb, f, "--out", out)
    assert rc == 2
    _one_clear_line(err, f"{f}: extraction", *words)
    assert not out.exists()


# -- 5. deep expressions ---------------------------------------------------------------------

def _path_file(tmp_path, expr):
    text = PATH_CIRCLE.read_text().replace("  speed: 3.0\n", f'  alpha_expr: "{expr}"\n')
    assert "alpha_expr" in text
    return _write(tmp_path, text, "expr.yaml")


@pytest.mark.parametrize("expr", [
    "(" * 995 + "3" + ")" * 995,                 # deep parentheses
    "-" * 1990 + "3",                            # a deep chain of unary minus
    "(1+" * 497 + "x1" + ")" * 497,              # right-nested sums
    "-(" * 300 + "3" + ")" * 300,
    "sin(" * 300 + "x1" + ")" * 300])
def test_too_deep_an_expression_is_refused_naming_the_key(tmp_path, capsys, expr):
    assert len(expr) < 2000
    rc, _, err = _cli(capsys, "show-scenario", _path_file(tmp_path, expr))
    assert rc == 2
    line = _one_clear_line(err, "expr.yaml", "alpha_expr", "nests too deeply")
    assert "RecursionError" not in line and len(line) < 600


def test_a_long_flat_sum_is_evaluated_without_recursion(tmp_path, capsys):
    expr = "1+1+1+" + "+".join(["0*x1"] * 390)           # 1955 characters, 393 terms
    assert len(expr) < 2000
    rc, out, err = _cli(capsys, "show-scenario", _path_file(tmp_path, expr))
    assert rc == 0, err
    assert "alpha_expr" in out
    from se3drake.blocks.path_following.paths import expression_profile
    import numpy as np
    f = expression_profile("+".join(["1"] * 996), "k")      # 1991 characters

    def deep(n):                 # evaluated deep in the stack, as inside a simulation
        return f(np.array([1.0, 2.0, 3.0])) if n == 0 else deep(n - 1)
    assert deep(sys.getrecursionlimit() - 150) == 996.0


# -- 6. an unknown gain of --scale-gains -----------------------------------------------------

@pytest.mark.parametrize("gain", ["name=1,2", "tracker.K9=0.5,2", "estimator.k=2"])
def test_an_unknown_scale_gain_names_the_option_and_lists_the_gains(tmp_path, capsys, gain):
    f = _write(tmp_path, "name: held\nsample_and_hold: {period: 0.005, delay: 0.01, "
                         "channels: [u2, u3, u4]}\n")
    out = tmp_path / "dm"
    rc, _, err = _cli(capsys, "delay-margin", f, "--scale-gains", gain, "--no-simulate",
                      "--out", out)
    assert rc == 2
    _one_clear_line(err, f"--scale-gains {gain.split('=')[0]}", "tracker.KR",
                    "translational.K1")
    assert not out.exists()


# -- 7. a tag the loader does not know -------------------------------------------------------

@pytest.mark.parametrize("text, words", [
    ("tracker: !include foo.yaml\n",
     ("unknown tag !include at tracker (line 2)", "known tags here: !ModifiedTrace")),
    ("vehicle:\n  mass: !include foo.yaml\n",
     ("unknown tag !include at vehicle.mass (line 3)", "known tags here: none")),
    ("simulation: !include foo.yaml\n",
     ("unknown tag !include at simulation (line 2)", "known tags here: none")),
    ("extraction: !RotationExtraction\n  heading: !include foo.yaml\n",
     ("unknown tag !include at extraction.heading (line 3)", "!ConstantHeading"))])
def test_an_unknown_tag_names_the_key_and_the_line(tmp_path, capsys, text, words):
    f = _write(tmp_path, "name: tags\n" + text)
    rc, _, err = _cli(capsys, "show-scenario", f)
    assert rc == 2
    _one_clear_line(err, str(f), *words)


# -- 8. vehicle files come from the library or the scenario's folder -------------------------

SECRET = "secret-token-1234"


@pytest.fixture
def folders(tmp_path):
    """(the scenario folder, a file outside it holding a secret line)."""
    scen = tmp_path / "scenarios"
    (scen / "sub").mkdir(parents=True)
    outside = tmp_path / "outside.yaml"
    outside.write_text(f"{SECRET}: [1\n")
    return scen, outside


def _with_vehicle(scen, ref):
    return _write(scen, BASE.replace("name: clear_messages\n",
                                     f"name: clear_messages\nvehicle: {json.dumps(ref)}\n"))


@pytest.mark.parametrize("ref", ["../../../../etc/passwd", "/etc/passwd", "../outside.yaml",
                                 "sub/link.yaml", "OUTSIDE", "~/x.yaml", "crazy/../flie"])
def test_vehicle_references_outside_the_folder_are_refused(folders, capsys, ref):
    scen, outside = folders
    (scen / "sub" / "link.yaml").symlink_to(outside)
    if ref == "OUTSIDE":
        ref = str(outside)
    rc, _, err = _cli(capsys, "show-scenario", _with_vehicle(scen, ref))
    assert rc == 2
    line = _one_clear_line(err, "s.yaml: vehicle:", "crazyflie", "thesis_table_5_1")
    assert SECRET not in line and "root:" not in line


def test_a_vehicle_file_that_is_not_yaml_gives_its_line_not_its_text(folders, capsys):
    scen, _ = folders
    (scen / "sub" / "bad.yaml").write_text(f"vehicle: {{mass: 1.0\n  {SECRET}: [x\n")
    rc, _, err = _cli(capsys, "show-scenario", _with_vehicle(scen, "sub/bad.yaml"))
    assert rc == 2
    line = _one_clear_line(err, "vehicle:", "bad.yaml", "not valid YAML (line 2")
    assert SECRET not in line


def test_library_names_and_files_in_the_folder_still_load(folders, capsys):
    scen, _ = folders
    (scen / "sub" / "heavy.yaml").write_text("vehicle: {include: crazyflie, mass: 0.04}\n")
    for ref in ("crazyflie", "sub/heavy.yaml", "sub/../sub/heavy.yaml"):
        rc, out, err = _cli(capsys, "show-scenario", _with_vehicle(scen, ref))
        assert rc == 0, err
        assert "mass: 0.0" in out
