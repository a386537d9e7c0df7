"""Run-time parameters of the compiled loop (se3drake.run.compiled_params, issue 21 item 2).

* the generator reads a program's parameters from z after its inputs;
* a robustness sweep of mass and inertia traces and compiles its loop once, with the
  results of the diagram backend;
* every field a scenario lists in RUNTIME_FIELDS is a parameter: a scenario with all of
  them changed loads the same trace (no new trace, no retrace) and agrees with its
  Diagram;
* ``CompiledLoop.set_parameters`` gives the loop built for the new values; a value that
  would change the structure is refused;
* a key that leaves out a number that is not a parameter is caught (traced again).
"""

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pydrake.symbolic as sym
import pytest
from pydrake.systems.framework import DiagramBuilder

from se3drake.core.parameters import structural
from se3drake.run import codegen, compiled_build
from se3drake.run.compiled import agrees_with_reference, compile_loop
from se3drake.run.compiled_params import ParameterError
from se3drake.run.simulate import build, compiled_loop, run, scenario_key
from se3drake.scenarios.robustness import RobustnessSpec
from se3drake.scenarios.tracking import load_scenario
from se3drake.studies.robustness import run_robustness

ROOT = Path(__file__).resolve().parents[1]
FIG5_2 = ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def scaled(obj, factor):
    """A copy of a scenario with every RUNTIME_FIELDS number times ``factor`` (the
    entries 0, 1 or not finite, which are structure, kept; a seed the next one)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = copy.copy(obj)
        runtime = set(getattr(type(obj), "RUNTIME_FIELDS", ()))
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            object.__setattr__(out, f.name, _scale(v, factor) if f.name in runtime
                               else scaled(v, factor))
        return out
    if isinstance(obj, (list, tuple)):
        return type(obj)(scaled(v, factor) for v in obj)
    return obj


def _scale(v, factor):
    if v is None or isinstance(v, (str, bool)):
        return v
    if isinstance(v, (list, tuple)):
        return type(v)(_scale(x, factor) for x in v)
    if isinstance(v, int):
        return v + 1                                    # a seed: another one
    return v if structural(float(v)) else float(v) * factor


def test_a_program_reads_its_parameters_after_its_inputs():
    x, p, q = sym.Variable("x"), sym.Variable("p"), sym.Variable("q")
    prog = codegen.Program([x])
    prog.add_parameter(p)
    y = prog.add(sym.Expression(p) * x + sym.Expression(q) * 0.0)   # q folds away
    prog.add_parameter(q)
    spec = [("f", [y], [])]
    ns = {}
    exec(codegen.emit_python(prog, spec), ns)
    out = [0.0]
    assert ns["f"]([3.0, 2.0, 7.0], out, [0.0]) == 0 and out == [6.0]
    assert prog.num_inputs == 1 and prog.num_parameters == 2
    c = codegen.emit_c(prog, spec)
    assert "z[1] * z[0]" in c or "z[0] * z[1]" in c             # p is z[1], after x
    assert prog.num_operations() == 1


def test_a_robustness_sweep_of_mass_and_inertia_traces_and_compiles_once(cache):
    """Six samples with their own mass and inertia: one trace and one C compilation
    (before run-time parameters: six of each), and the diagram backend's results."""
    sc = load_scenario(FIG5_2)
    spec = RobustnessSpec(mass_scale=[0.8, 1.2], inertia_scale=[0.8, 1.2])
    before = dict(compiled_build.COUNTS)
    res = run_robustness(sc, spec, 6, 3, workers=1, duration=3.0, backend="compiled",
                         progress=False)
    assert compiled_build.COUNTS["traces"] - before["traces"] == 1
    if compiled_build.c_compiler() is not None:
        assert compiled_build.COUNTS["libraries"] - before["libraries"] == 1
    assert len(list(cache.glob("trace_*.json"))) == 1
    assert len({tuple(r["parameters"].values()) for r in res["results"]}) == 6
    ref = run_robustness(sc, spec, 6, 3, workers=1, duration=3.0, backend="diagram",
                         progress=False)
    for a, b in zip(ref["results"], res["results"]):
        assert a["parameters"] == b["parameters"] and a["steps"] == b["steps"]
        assert abs(a["final_position_error_m"] - b["final_position_error_m"]) < 1e-9


#: loops with every kind of run-time parameter: the plant, stages and gains, noise and a
#: gyro bias, the filter, a full inertia, rotors, a satellite, a reference, drag.
LOOPS = ["thesis/fig5_2_rotation_upside_down", "thesis/fig5_3_rotation_upright_disturbed",
         "thesis/fig5_6_quaternion_upside_down", "thesis/fig5_10_filter_upside_down",
         "thesis/fig6_4_coaxial_hil_filter", "quadrotor_hover", "satellite_reposition",
         "tracking/figure_eight", "compare/translational_saturated_pd",
         "compare/tracker_lee_geometric", "vehicles/hover_crazyflie"]


@pytest.mark.parametrize("name", LOOPS)
def test_every_run_time_field_is_a_parameter_of_the_generated_code(name, cache):
    sc = load_scenario(ROOT / "diagrams" / f"{name}.yaml")
    other = scaled(sc, 1.0137)
    if getattr(sc.actuator, "total_mass", None) is not None:
        other.vehicle.mass = sc.vehicle.mass       # the sum of the actuator's masses
    assert scenario_key(other) == scenario_key(sc)
    first = compiled_loop(sc)
    before = dict(compiled_build.COUNTS)
    second = compiled_loop(other)
    assert second.timings["cached"] and not second.timings.get("retraced")
    assert compiled_build.COUNTS == before                 # no trace, no compilation
    changed = [k for k, v in first.parameters().items()
               if not np.array_equal(v, second.parameters()[k])]
    assert "plant.mass" in changed or sc.actuator is not None
    assert "plant.inertia" in changed and "tracker.inertia" in changed
    assert agrees_with_reference(second)


def test_a_perturbed_scenario_runs_on_the_shared_code_as_its_diagram(cache):
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_3_rotation_upright_disturbed.yaml")
    sc.sensors.gyro_bias = [0.02, 0.01, -0.01]      # (a zero bias is another structure)
    compiled_loop(sc)
    other = scaled(sc, 0.95)
    other.sensors.gyro_bias = [0.01, -0.02, 0.005]
    a = run(other, duration=1.0, progress=False, backend="diagram")
    b = run(other, duration=1.0, progress=False, backend="compiled")
    assert b.backend == "compiled" and a.steps == b.steps
    assert np.max(np.abs(a.state - b.state)) < 1e-9
    assert len(list(cache.glob("trace_*.json"))) == 1


def _diagram(sc):
    b = DiagramBuilder()
    build(sc, builder=b)
    return b.Build()


def test_set_parameters_gives_the_loop_built_for_the_values(cache):
    sc = load_scenario(FIG5_2)
    other = scaled(sc, 1.1)
    loop = compiled_loop(sc)
    fresh = compiled_loop(other)
    loop.set_parameters(_diagram(other))
    p, q = loop.parameters(), fresh.parameters()
    assert p.keys() == q.keys() and all(np.array_equal(p[k], q[k]) for k in p)
    assert float(p["plant.mass"]) == pytest.approx(2.2)
    # the reference blocks keep their own (float) values; the law was not touched
    assert loop.reference.plant.mass == 2.0
    assert all(isinstance(a, np.ndarray) and a.dtype == float
               for a in loop.reference.translational.law._arrays)
    loop.set_parameters({"plant.mass": 2.5, "translational.mass": 2.5})
    assert float(loop.parameters()["plant.mass"]) == 2.5


def test_values_that_change_the_structure_are_refused(cache):
    loop = compiled_loop(load_scenario(FIG5_2))
    J = np.diag([1.3, 1.3, 1.3])
    J[0, 1] = J[1, 0] = 0.01
    with pytest.raises(ParameterError, match=r"constant 0.0"):
        loop.set_parameters({"plant.inertia": J})            # a zero entry of J
    with pytest.raises(ParameterError, match="part of the loop's structure"):
        loop.set_parameters({"plant.mass": 1.0})             # 1 folds in the code
    with pytest.raises(ParameterError, match="one parameter"):
        loop.set_parameters({"plant.inertia": np.diag([1.3, 1.2, 1.3])})   # tied moments
    with pytest.raises(ParameterError, match="no parameter 'plant.masss'"):
        loop.set_parameters({"plant.masss": 2.0})
    with pytest.raises(ParameterError, match="shape"):
        loop.set_parameters({"plant.inertia": [1.0, 2.0]})


def test_a_key_that_leaves_out_a_constant_is_caught(cache):
    """Two loops given one key that differ in a number that is not a run-time parameter
    (the heading): the second, loaded from the first's trace, disagrees with its Diagram
    and is traced again."""
    sc = load_scenario(FIG5_2)
    other = copy.deepcopy(sc)
    other.extraction.heading.direction = [0.0, 1.0, 0.0]
    assert scenario_key(other) != scenario_key(sc)
    compile_loop(lambda b: build(sc, builder=b), key="one key")
    loop = compile_loop(lambda b: build(other, builder=b), key="one key")
    assert loop.timings["retraced"] and not loop.timings["cached"]
    assert agrees_with_reference(loop)


@pytest.mark.parametrize("wind", ["constant", "gust"])
def test_wind_and_rotor_drag_are_parameters(wind, cache):
    from se3drake.blocks.environment.drag import Drag
    from se3drake.blocks.environment.wind import ConstantWind, GustWind
    sc = load_scenario(FIG5_2)
    sc.drag = Drag(rotor_drag=[0.3, 0.25, 0.1], thrust_scaled=True)
    sc.wind = (ConstantWind(velocity=[2.0, 0.5, 0.2]) if wind == "constant" else
               GustWind(base=[0.5, 0.2, 0.1], gust=[2.0, 0.7, 0.3], onset=0.1, rise_time=0.3))
    compiled_loop(sc)
    other = scaled(sc, 1.3)
    loop = compiled_loop(other)
    assert loop.timings["cached"] and not loop.timings.get("retraced")
    p = loop.parameters()
    assert np.allclose(p["drag.drag.rotor_drag"], [0.39, 0.325, 0.13])
    assert ("wind.wind.velocity" in p) == (wind == "constant")
    a = run(other, duration=1.0, progress=False, backend="diagram")
    b = run(other, duration=1.0, progress=False, backend="compiled")
    assert a.steps == b.steps and np.max(np.abs(a.state - b.state)) < 1e-9
