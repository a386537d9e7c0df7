"""One trace and one library per loop structure, whatever its loggers and exposed outputs.

``compile_loop`` with a key traces the loop without its loggers and gives every output
of its compiled blocks a function of its own (se3drake.run.compiled_trace.trace,
``every_output``); each logging or exposure variant takes the functions it reads
(``variant_plan``) from a library of the functions asked for so far.  Checked on
Figure 5.2's loop: ``log=True``, ``"state"``, ``False`` and the Monte Carlo exposure
share one trace (and two libraries: the exposure adds a function), each compiled
block has exactly the ports its variant reads, and all of them compute the plain
diagram's derivatives (the same derivative function: bit for bit among themselves).  An output that cannot be traced is no obstacle until a variant asks for it.
"""

from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.framework import LeafSystem_

from se3drake.core._system import template_system
from se3drake.run import compiled_build
from se3drake.run.compiled import compile_loop
from se3drake.run.compiled_build import CompileError
from se3drake.run.compiled_params import agrees_with_reference
from se3drake.run.simulate import build, compiled_loop
from se3drake.scenarios.tracking import load_scenario

ROOT = Path(__file__).resolve().parents[1]
FIG5_2 = ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"
MONTE_CARLO = (("extraction", "attitude_reference"),)


def _derivatives(loop, x, t):
    ctx = loop.diagram.CreateDefaultContext()
    ctx.SetTime(t)
    loop.system.GetMyMutableContextFromRoot(ctx).SetContinuousState(x)
    return loop.diagram.EvalTimeDerivatives(ctx).CopyToVector()


def test_every_logging_and_exposure_variant_shares_one_trace(tmp_path, monkeypatch):
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path / "cache"))
    sc = load_scenario(FIG5_2)
    before = dict(compiled_build.COUNTS)
    variants = {(True, ()): ["plant.state", "tracker.control"],
                ("state", ()): ["plant.state"],
                (False, ()): [],
                ("state", MONTE_CARLO): ["plant.state", "extraction.attitude_reference"]}
    loops = {v: compiled_loop(sc, log=v[0], expose=v[1]) for v in variants}
    again = compiled_loop(sc, log=True)
    assert compiled_build.COUNTS["traces"] - before["traces"] == 1
    assert [loop.timings["cached"] for loop in loops.values()] == [False, True, True, True]
    # the library holds what the variants asked for so far: "state" and False call
    # nothing log=True's lacks; the exposure adds a function (the union is built once,
    # and serves log=True from then on)
    c = "c" in {loop.kind for loop in loops.values()}
    assert compiled_build.COUNTS["libraries"] - before["libraries"] == (2 if c else 0)
    libraries = [str(loop.system.functions.library) for loop in loops.values()]
    assert len(set(libraries[:3])) == 1 and str(again.system.functions.library) == libraries[3]
    for v, ports in variants.items():
        system = loops[v].system
        assert [system.get_output_port(i).get_name()
                for i in range(system.num_output_ports())] == ports, v
        assert agrees_with_reference(loops[v], tol=1e-12), v
    # the same derivative function in every variant: the same bits; and the diagram's
    # derivatives (a perturbed upside-down state, t = 0.3 s) to round-off
    ref = loops[(True, ())]
    rctx = ref.reference_diagram.CreateDefaultContext()
    x0 = rctx.get_continuous_state_vector().CopyToVector()
    x = x0 + 0.1 * np.random.default_rng(7).uniform(-1, 1, x0.size)
    rctx.SetTime(0.3)
    rctx.SetContinuousState(x)
    expected = ref.reference_diagram.EvalTimeDerivatives(rctx).CopyToVector()
    got = [_derivatives(loop, x, 0.3) for loop in list(loops.values()) + [again]]
    for g in got[1:]:
        assert np.array_equal(g, got[0])
    assert np.max(np.abs(got[0] - expected)) <= 1e-12 * max(1.0, np.max(np.abs(expected)))
    assert np.linalg.norm(expected) > 0.1       # a state the loop acts on


@template_system("Probe_")
def Probe_(T):

    class Impl(LeafSystem_[T]):
        """A stateless test block with a port the generator takes and one it cannot
        (a branch on the value of its input)."""

        def _construct(self, converter=None):
            LeafSystem_[T].__init__(self, converter)
            u = self.DeclareVectorInputPort("u", 6)
            # (prerequisites given: no symbolic sparsity test of the ports in Build)
            self.DeclareVectorOutputPort("doubled", 6, self._doubled,
                                         prerequisites_of_calc={u.ticket()})
            self.DeclareVectorOutputPort("branchy", 6, self._branchy,
                                         prerequisites_of_calc={u.ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, converter=converter)

        def _doubled(self, context, output):
            output.SetFromVector(2.0 * self.get_input_port(0).Eval(context))

        def _branchy(self, context, output):
            u = self.get_input_port(0).Eval(context)
            output.SetFromVector(u if u[0] > 0 else -u)

    return Impl


def test_an_output_that_cannot_be_traced_matters_only_when_asked_for(tmp_path, monkeypatch):
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path / "cache"))
    sc = load_scenario(FIG5_2)

    def make(b):
        loop = build(sc, log="state", builder=b)
        probe = b.AddSystem(Probe_[float]())
        probe.set_name("probe")
        b.Connect(loop.plant.GetOutputPort("translational_state"), probe.get_input_port(0))
        return loop

    before = compiled_build.COUNTS["traces"]
    plain = compile_loop(make, key="probe loop")
    assert "probe.branchy" in plain.plan["unavailable"]
    doubled = compile_loop(make, key="probe loop", expose=[("probe", "doubled")])
    assert compiled_build.COUNTS["traces"] - before == 1
    ctx = doubled.diagram.CreateDefaultContext()
    x = ctx.get_continuous_state_vector().CopyToVector()
    y = doubled.output_port("probe", "doubled").Eval(
        doubled.system.GetMyContextFromRoot(ctx))
    assert np.array_equal(y, 2.0 * x[0:6])
    with pytest.raises(CompileError, match="'probe' output 'branchy'"):
        compile_loop(make, key="probe loop", expose=[("probe", "branchy")])
    with pytest.raises(CompileError, match="no block named 'nobody'"):
        compile_loop(make, key="probe loop", expose=[("nobody", "y")])


def test_a_library_of_some_functions_has_their_text():
    """select_c keeps each function's text: all of them give the source back."""
    from se3drake.run.codegen import select_c
    from se3drake.run.compiled_trace import trace
    sc = load_scenario(FIG5_2)
    plan, c, _ = trace(build(sc).diagram, progress=False, every_output=True)
    names = [f["name"] for f in plan["functions"]]
    assert names[0] == "derivatives" and len(names) > 3
    assert select_c(c, names) == c
    part = select_c(c, [names[0], names[2]])
    assert part.count("\nint ") == 2 and part.endswith(c[c.index("/* The nearest"):])
    with pytest.raises(ValueError, match="no generated function"):
        select_c(c, ["nothing"])


def test_two_builds_of_one_cold_loop_at_once_trace_and_compile_it_once(tmp_path,
                                                                       monkeypatch):
    """The cache is shared by processes and threads (the suite's workers, a study's
    pool): a second build of a loop that is being traced waits for it (a file lock),
    then reads it, instead of tracing and compiling it again."""
    import threading
    import time
    from se3drake.run import compiled
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path / "cache"))
    sc = load_scenario(FIG5_2)
    traced, plain = [], compiled.trace

    def slow_trace(*args, **kwargs):          # both builds are in the trace at once
        traced.append(1)
        time.sleep(0.5)
        return plain(*args, **kwargs)
    monkeypatch.setattr(compiled, "trace", slow_trace)
    before = compiled_build.COUNTS["libraries"]
    loops = []
    threads = [threading.Thread(target=lambda: loops.append(compiled_loop(sc, log=log)))
               for log in (True, True)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(loops) == 2 and len(traced) == 1
    assert sorted(loop.timings["cached"] for loop in loops) == [False, True]
    if "c" in {loop.kind for loop in loops}:
        assert compiled_build.COUNTS["libraries"] - before == 1
