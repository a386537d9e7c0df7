"""The compiled fast path (se3drake.run.compiled, se3drake.run.codegen) against the diagram.

* the generator: hash-consing shares structurally equal sub-expressions, and the C and
  Python programs evaluate to what pydrake's own Expression.Evaluate gives;
* every shipped scenario: the compiled loop takes the same integrator steps as the
  diagram of Python LeafSystems and agrees with it to 1e-9 (short runs);
* the blocks' run-time checks fire from compiled code with the same error class, the
  block, the condition, the time and the state;
* the cache: a second build neither traces nor compiles; without a C compiler the
  same program runs as generated Python, with a notice.
"""

import glob
import math
from pathlib import Path

import numpy as np
import pydrake.symbolic as sym
import pytest

from se3drake.run import codegen
from se3drake.run import compiled
from se3drake.run import compiled_build
from se3drake.core._system import SingularConfigurationError
from se3drake.core.scalar import symbolic_arithmetic
from se3drake.scenarios.kinds import is_path_scenario_text
from se3drake.scenarios.path import load_path_scenario
from se3drake.run.path_run import run_path_scenario
from se3drake.scenarios.tracking import load_scenario
from se3drake.scenarios.kinds import is_formation_file
from se3drake.scenarios.vehicles import is_vehicle_file
from se3drake.run.simulate import run

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(f for f in glob.glob(str(ROOT / "diagrams" / "**" / "*.yaml"), recursive=True)
                 if not is_vehicle_file(f) and not is_formation_file(f))   # own tests
#: simulated seconds per scenario: long enough to leave the initial transient's start
#: (the flips, the helicopter's first moving-mass samples), short enough for the suite.
DURATION = 1.0


# -- the generator ---------------------------------------------------------------------

def _evaluate_both(exprs, variables, point):
    prog = codegen.Program(variables)
    nodes = [prog.add(e) for e in exprs]
    spec = [("f", nodes, [])]
    ns = {}
    exec(codegen.emit_python(prog, spec) + codegen.emit_python_projections([]), ns)
    y, g = [0.0] * len(nodes), [0.0]
    assert ns["f"](list(point), y, g) == 0
    lib = compiled_build.build_library(codegen.emit_c(prog, spec) + codegen.emit_c_projections([]))
    yc = None
    if lib is not None:
        import cffi
        ffi = cffi.FFI()
        ffi.cdef("int f(const double*, double*, double*); void project(double*);")
        dl = ffi.dlopen(str(lib))
        z = np.asarray(point, dtype=float)
        yc = np.zeros(len(nodes))
        gc = np.zeros(1)
        rc = dl.f(ffi.cast("double*", z.ctypes.data), ffi.cast("double*", yc.ctypes.data),
                  ffi.cast("double*", gc.ctypes.data))
        assert rc == 0
    return prog, np.array(y), yc


def test_generated_programs_equal_pydrake_evaluation():
    x, y, w = sym.Variable("x"), sym.Variable("y"), sym.Variable("w")
    exprs = [x + 2 * y - 3, x * y * x / (1 + w ** 2), sym.sin(x) * sym.cos(y) + sym.tan(w),
             sym.sqrt(x * x + y * y), sym.atan2(y, -x), sym.asin(w / 2), sym.acos(-w / 3),
             sym.exp(-x) + sym.log(y + 5), sym.tanh(x - y), sym.abs(x - 3),
             sym.min(x, y), sym.max(x, w), x ** 3 - y ** -1 + w ** 0.5 + x ** y,
             sym.if_then_else(sym.logical_and(x > y, w <= 1.0), x, -y),
             sym.if_then_else(sym.logical_not(x >= y), 1.0, 0.0),
             sym.floor(3 * w) + sym.ceil(y)]
    point = [0.7, 1.3, 0.4]
    prog, yp, yc = _evaluate_both(exprs, [x, y, w], point)
    env = dict(zip([x, y, w], point))
    expected = np.array([e.Evaluate(env) for e in exprs])
    np.testing.assert_allclose(yp, expected, rtol=1e-14, atol=1e-15)
    if yc is not None:
        np.testing.assert_allclose(yc, expected, rtol=1e-14, atol=1e-15)


def test_hash_consing_shares_equal_subtrees():
    """A tree that holds 2^12 copies of x is a program of 3 operations per level
    (sin, cos, their product): equal sub-expressions are one node, whatever tree they
    are in."""
    x = sym.Variable("x")
    e = sym.Expression(x)
    for _ in range(12):
        e = sym.sin(e) * sym.cos(e)
    prog = codegen.Program([x])
    prog.add(e)
    assert prog.num_operations() == 36
    assert len(e.to_string()) > 4000


def test_guards_fail_before_outputs_and_name_their_index():
    x = sym.Variable("x")
    prog = codegen.Program([x])
    n = prog.add(sym.sqrt(x))
    g = prog.add(x)
    spec = [("f", [n], [(g, 0.0)])]
    ns = {}
    exec(codegen.emit_python(prog, spec), ns)
    y, gv = [0.0], [0.0]
    assert ns["f"]([4.0], y, gv) == 0 and y[0] == 2.0
    assert ns["f"]([-1.0], y, gv) == 1 and gv[0] == -1.0
    assert ns["f"]([float("nan")], y, gv) == 1            # NaN fails a guard


# -- every shipped scenario: same steps, same numbers ----------------------------------

def _position_files():
    return [f for f in SHIPPED if not is_path_scenario_text(Path(f).read_text())]


def _path_files():
    return [f for f in SHIPPED if is_path_scenario_text(Path(f).read_text())]


def _close(a, b, what, tol=1e-9):
    scale = np.maximum(1.0, np.abs(a))
    err = np.max(np.abs(a - b) / scale)
    assert err < tol, f"{what}: compiled and diagram differ by {err:.3g} (relative)"


#: Loops so ill-conditioned that round-off alone changes the diagram's own steps:
#: Chapter 6's self-consistent moving-mass law is unstable with its 0.2 s delay, and
#: moving the diagram's initial position by 1e-13 m changes its steps from 428 to 439
#: within 0.2 s (measured).  They are compared over a shorter run.
SENSITIVE = {"fig6_3_coaxial_self_consistent": 0.05}


@pytest.mark.parametrize("path", _position_files(), ids=lambda p: Path(p).stem)
def test_compiled_loop_equals_diagram_on_every_shipped_scenario(path):
    sc = load_scenario(path)
    if sc.simulation.integrator == "runge_kutta5" and sc.sample_and_hold is not None:
        pytest.skip("compared with the uncached diagram below (a stale cache of the "
                    "diagram under runge_kutta5 with discrete events)")
    T = SENSITIVE.get(Path(path).stem, DURATION)
    a = run(sc, duration=T, progress=False, backend="diagram")
    b = run(sc, duration=T, progress=False, backend="compiled")
    assert b.backend == "compiled" and a.backend == "diagram"
    assert b.steps == a.steps
    assert b.state.shape == a.state.shape
    _close(a.t, b.t, "sample times")
    _close(a.state, b.state, "state")
    _close(a.u, b.u, "control")
    for key in a.extra:
        _close(np.asarray(a.extra[key]), np.asarray(b.extra[key]), key)


def _run_plain(sc, backend, duration, caching=True):
    """(final plant state, steps) of a run in 100 chunks as simulate.run integrates."""
    from pydrake.systems.analysis import Simulator
    from se3drake.run.simulate import LoopRunner, configure_simulator
    r = LoopRunner(sc, backend, log=False)
    sim = Simulator(r.diagram)
    configure_simulator(sim, sc.simulation)
    ctx = sim.get_mutable_context()
    r.initialize(ctx)
    if not caching:
        ctx.DisableCaching()
    sim.Initialize()
    for k in range(1, 101):
        sim.AdvanceTo(duration * k / 100)
    return r.plant_state(ctx), sim.get_integrator().get_num_steps_taken()


def test_runge_kutta5_with_held_commands_matches_the_uncached_diagram():
    """With runge_kutta5 and the sample-and-hold's discrete events, the diagram of
    Python blocks gives another result when Drake's caching is disabled (3e-6 by
    t = 0.3 s here): a stale cached value in the diagram.  The compiled loop equals the
    diagram evaluated without caches (measured 2e-15) and is insensitive to caching."""
    sc = load_scenario(ROOT / "diagrams/thesis/fig6_3_coaxial_hil_quasi_steady.yaml")
    assert sc.simulation.integrator == "runge_kutta5"
    x_ref, n_ref = _run_plain(sc, "diagram", DURATION, caching=False)
    for caching in (True, False):
        x, n = _run_plain(sc, "compiled", DURATION, caching=caching)
        assert n == n_ref
        _close(x_ref, x, f"compiled (caching {caching}) vs uncached diagram")


@pytest.mark.parametrize("path", _path_files(), ids=lambda p: Path(p).stem)
def test_compiled_path_following_equals_diagram(path):
    sc = load_path_scenario(path)
    a = run_path_scenario(sc, duration=DURATION, backend="diagram")
    b = run_path_scenario(sc, duration=DURATION, backend="compiled")
    assert b.steps == a.steps and b.state.shape == a.state.shape
    _close(a.state, b.state, "state")
    _close(a.u, b.u, "control")
    _close(a.h, b.h, "path outputs")


# -- the checks are generated ------------------------------------------------------------

#: a start straight below a LookAtPoint whose velocity cancels the horizontal part of
#: the nested saturation's T_d (K2 v + M1 tanh((K1 e + K1/K2 v) / M1) = 0 for e = 1 m,
#: the default gains): the thrust is vertical at t = 0, so h = p - x is along it.  (A
#: point straight above the *target* is refused when the file is loaded.)
SINGULAR_START = ("initial: {position: [0, 0, 0], velocity: [-0.49475991368027483, 0, 0], "
                  "attitude: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}\n"
                  "target_position: [-1, 0, 0]\n"
                  "extraction: !RotationExtraction {heading: !LookAtPoint {point: [0, 0, -5]}}\n")


def test_singular_extraction_stops_compiled_run_with_time_condition_and_state(tmp_path):
    """LookAtPoint straight above the vehicle while the thrust is vertical: b1d is
    undefined.  Symbolic blocks skip their float checks, so without generated guards the
    compiled loop would integrate NaN; it must raise as the diagram does, naming the
    same block (its class, and the compiled one also its Drake system name)."""
    p = tmp_path / "singular.yaml"
    p.write_text(SINGULAR_START)
    sc = load_scenario(p)
    msgs = {}
    for backend in ("diagram", "compiled"):
        with pytest.raises(SingularConfigurationError) as e:
            run(sc, duration=1.0, progress=False, backend=backend)
        msgs[backend] = str(e.value)
    msg = msgs["compiled"]
    assert "AttitudeExtractor 'extraction'" in msg and "t = 0" in msg
    assert "heading h parallel to the thrust" in msg and "state = [" in msg
    assert msgs["diagram"].startswith("AttitudeExtractor at t = 0")
    assert "heading h parallel to the thrust" in msgs["diagram"]


def test_generated_extraction_guards_agree_with_the_float_checks():
    """The guards the compiled code checks are the laws' own: the generated program
    fails exactly where ``singularity`` names a condition, with the same message."""
    from se3drake.blocks.control.attitude_extraction import (QuaternionExtraction,
                                                             RotationExtraction)
    from se3drake.blocks.control.heading import ConstantHeading
    for law in (RotationExtraction(ConstantHeading([1.0, 0.0, 0.0])).check(),
                QuaternionExtraction().check()):
        x = sym.MakeVectorVariable(3, "T")
        with symbolic_arithmetic():      # numpy on Expression arrays (drake#17898)
            guards = list(law.guards(np.array([sym.Expression(v) for v in x]), np.zeros(3)))
        prog = codegen.Program(list(x))
        spec = [("f", [], [(prog.add(g.value), g.minimum) for g in guards])]
        ns = {}
        exec(codegen.emit_python(prog, spec), ns)
        for T, expected in (([0.0, 0.0, -20.0], None), ([0.0, 0.0, 0.0], "|T|")):
            rc = ns["f"](T, [], [0.0])
            why = law.singularity(np.array(T), np.zeros(3))
            assert (rc == 0) == (why is None)
            if expected:
                assert expected in why and expected in guards[rc - 1].message


def test_euler_plant_guard_fires_from_compiled_code():
    """Chapter 6's Euler-angle plant at pitch pi/2: Y(Phi) of (2.8) is singular."""
    sc = load_scenario(ROOT / "diagrams/thesis/fig6_3_coaxial_hil.yaml")
    th = np.pi / 2 - 1e-4                                    # cos(theta) = 1e-4 < 1e-3
    sc.initial.attitude = [[np.cos(th), 0.0, np.sin(th)], [0.0, 1.0, 0.0],
                           [-np.sin(th), 0.0, np.cos(th)]]
    for backend in ("diagram", "compiled"):
        with pytest.raises(SingularConfigurationError) as e:
            run(sc, duration=0.5, progress=False, backend=backend)
        msg = str(e.value)
        assert "t = 0" in msg and "cos(theta) = 0.0001" in msg and "state" in msg, msg
        assert msg.startswith("VehiclePlant"), msg       # the same block in both
        if backend == "compiled":
            assert msg.startswith("VehiclePlant 'plant' at t = 0"), msg


# -- cache and fallback ------------------------------------------------------------------

def test_second_build_is_cached_and_python_fallback_agrees(tmp_path, monkeypatch, capsys):
    from se3drake.run.simulate import compiled_loop
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path / "cache"))
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_6_quaternion_upside_down.yaml")
    first = compiled_loop(sc)
    assert first.kind in ("c", "python") and not first.timings["cached"]
    libs = sorted((tmp_path / "cache").glob("loop_*.so"))
    mtimes = [p.stat().st_mtime_ns for p in libs]
    second = compiled_loop(sc)
    assert second.timings["cached"] and second.timings["trace_s"] == 0.0
    assert [p.stat().st_mtime_ns for p in sorted((tmp_path / "cache").glob("loop_*.so"))] \
        == mtimes
    # No C compiler: the same program as Python, with a one-line notice.
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setattr(compiled_build, "_NOTICE_SHOWN", False)
    a = run(sc, duration=0.5, progress=False, backend="compiled")
    assert "no C compiler" in capsys.readouterr().err
    monkeypatch.delenv("CC")
    b = run(sc, duration=0.5, progress=False, backend="compiled")
    assert a.steps == b.steps
    _close(a.state, b.state, "python vs C", tol=1e-12)


def test_compiled_block_projects_like_the_plant():
    """The generated Newton polar iteration equals the SVD projection the plant uses."""
    from se3drake.core.geometry import project_to_so3
    rng = np.random.default_rng(3)
    prog = codegen.Program([])
    src = codegen.emit_c(prog, []) + codegen.emit_c_projections([(0, "so3"), (9, "unit_quaternion")])
    lib = compiled_build.build_library(src)
    if lib is None:
        pytest.skip("no C compiler")
    import cffi
    ffi = cffi.FFI()
    ffi.cdef("void project(double*);")
    dl = ffi.dlopen(str(lib))
    for _ in range(20):
        A = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        A *= np.sign(np.linalg.det(A))
        M = A + 1e-4 * rng.normal(size=(3, 3))
        q = rng.normal(size=4)
        x = np.concatenate([M.reshape(9), q])
        dl.project(ffi.cast("double*", x.ctypes.data))
        assert np.max(np.abs(x[0:9] - project_to_so3(M).reshape(9))) < 1e-14
        assert math.isclose(np.linalg.norm(x[9:13]), 1.0, rel_tol=1e-15)


def test_a_loop_that_cannot_compile_runs_as_the_diagram_with_a_notice(tmp_path, monkeypatch,
                                                                       capsys):
    """A block the generator cannot translate is no dead end: the diagram runs it."""
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path / "cache"))

    def refuse(*args, **kwargs):
        raise compiled_build.CompileError("compile_loop: block 'custom' cannot be evaluated "
                                    "symbolically")
    monkeypatch.setattr(compiled, "trace", refuse)
    sc = load_scenario(ROOT / "diagrams/thesis/fig5_6_quaternion_upside_down.yaml")
    res = run(sc, duration=0.3, progress=False, backend="compiled")
    assert res.backend == "diagram" and res.steps > 0
    err = capsys.readouterr().err
    assert "block 'custom'" in err and "running the diagram backend" in err
