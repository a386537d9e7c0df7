"""Exact gradients of a run's cost (se3drake.run.sensitivity): forward sensitivities from
the compiled loop's own program, integrated beside the state.

Checks on two loops (Figure 5.2's rotation-matrix loop and Figure 5.6's unit-quaternion
loop, upside down, 2 s unless said):

* the run itself is the nominal compiled run (the same steps, the same final state bit
  for bit: the error control sees x only), and its cost is the integral of the nominal
  run's logged signals (trapezoid on the every-step log);
* the gradient equals central differences of the cost computed by the same integrator
  at accuracy 1e-9, to 1e-6 relative (measured: 2e-7 at most; 1e-5 to 1e-3 at the
  scenarios' own 1e-4, where the differences are noisy: a changed theta changes the
  adaptive steps, a jump of ~ accuracy / h in J; at 1e-9 with h = 1e-5 |theta| that
  noise and the differences' truncation error, ~h^2, are both below 1e-6);
* the gradient equals Drake's own forward-mode derivative: the scalar-generic diagram
  converted with ``ToAutoDiffXd()``, the chosen parameters set as AutoDiffXd through the
  blocks' ``use_runtime_parameters`` protocol, the cost a state of the diagram, integrated
  by ``Simulator_[AutoDiffXd]`` with runge_kutta5 (a different integrator, without the
  per-step projection), against this integrator at 1e-10: each entry to 1e-6 relative
  (measured: 4e-7 at most on Figure 5.2 over 0.5 s with AutoDiffXd at 1e-10, 4e-8 on
  Figure 5.6 over 2 s at 1e-8; AutoDiffXd at 1e-11 and this integrator at 1e-9 over
  2 s: 2e-9 at most on both, after 36 s of AutoDiffXd simulation).
* every operation the program can hold has its derivative as tangent (central
  differences of the generated values), and a kink takes AutoDiffXd's branch.
"""

import sys

import cffi
import numpy as np
import pytest
import pydrake.symbolic as sym
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator_
from pydrake.systems.framework import DiagramBuilder, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from se3drake.run import batch, codegen
from se3drake.run.compiled_build import build_library
from se3drake.run.sensitivity_c import emit_tangent_function
from se3drake.run.compiled_run import CompiledStepper
from se3drake.run.sensitivity import (CostTerm, SensitivityIntegrator, slot_index,
                                      parameter_slots, slot_jacobian, slot_names)
from se3drake.run.simulate import LoopRunner, build, initialize_context
from se3drake.scenarios.library import resolve
from se3drake.scenarios.tracking import load_scenario

DURATION = 2.0
CHUNKS = [DURATION * k / 100 for k in range(1, 101)]

#: the position error, and a time-weighted effort on the torques.
COST = (CostTerm("state", (0, 1, 2), reference=(0.1, -0.2, 0.0)),
        CostTerm("tracker.control", (1, 2, 3), weight=1e-3, time_power=1))

CASES = {
    "thesis/fig5_2_rotation_upside_down": ["tracker.stabilizer.KR", "translational.law.M1[0]",
                                           "plant.mass"],
    "thesis/fig5_6_quaternion_upside_down": ["tracker.stabilizer.KOmega",
                                             "translational.law.M2[1]"],
}


def _scenario(name, accuracy=None):
    sc = load_scenario(resolve(name))
    if accuracy is not None:
        sc.simulation.accuracy = accuracy
    return sc


_RUNNERS = {}


def _setup(name, accuracy=None):
    """(scenario, runner, x0, SensitivityIntegrator) of a case, kept for the module."""
    key = (name, accuracy)
    if key not in _RUNNERS:
        sc = _scenario(name, accuracy)
        runner = LoopRunner(sc, "compiled")
        x0 = CompiledStepper(runner, sc.simulation).initial_state(sc)
        si = SensitivityIntegrator(runner.loop, sc.simulation, CASES[name], COST)
        _RUNNERS[key] = sc, runner, x0, si
    return _RUNNERS[key]


# -- the AutoDiffXd reference --------------------------------------------------------

@TemplateSystem.define("CostIntegral_")
def CostIntegral_(T):

    class Impl(LeafSystem_[T]):
        """State J, dJ/dt = sum_k w_k t^p_k |u_k[idx] - r_k|^2 (one input per term)."""

        def _construct(self, sizes=(), terms=(), converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.sizes, self.terms = tuple(sizes), tuple(terms)
            self.ports = [self.DeclareVectorInputPort(f"y{k}", s) for k, s in enumerate(sizes)]
            self.DeclareContinuousState(1)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.sizes, other.terms, converter=converter)

        def DoCalcTimeDerivatives(self, context, derivatives):
            t = context.get_time()
            total = 0.0 * t
            for port, term in zip(self.ports, self.terms):
                y = port.Eval(context)
                idx = list(term.indices) or list(range(len(y)))
                r = list(term.reference) or [0.0] * len(idx)
                e = [y[i] - ri for i, ri in zip(idx, r)]
                total = total + term.weight * t ** term.time_power * sum(v * v for v in e)
            derivatives.get_mutable_vector().SetFromVector([total])

    return Impl


CostIntegral = CostIntegral_[None]


def test_the_cost_block_converts_to_autodiff_and_symbolic():
    block = CostIntegral([3], [COST[0]])
    assert block.ToAutoDiffXd() is not None and block.ToSymbolic() is not None


def _autodiff_cost(sc, names, cost, accuracy=1e-11):
    """(J, dJ/dtheta) from Drake's AutoDiffXd simulation of the scenario's diagram."""
    b = DiagramBuilder()
    loop = build(sc, log=False, builder=b)
    blocks = {s.get_name(): s for s in b.GetSystems()}
    sizes, sources = [], []
    for term in cost:
        block, port = ("plant", "state") if term.source == "state" else term.source.split(".")
        sources.append(blocks[block].GetOutputPort(port))
        sizes.append(sources[-1].size())
    J = b.AddSystem(CostIntegral(sizes, list(cost)))
    for k, src in enumerate(sources):
        b.Connect(src, J.get_input_port(k))
    diagram = b.Build()
    ctx = diagram.CreateDefaultContext()
    initialize_context(sc, loop, ctx)
    x0 = ctx.get_continuous_state_vector().CopyToVector()

    ad = diagram.ToAutoDiffXd()
    ad_blocks = {s.get_name(): s for s in ad.GetSystems()}
    P = len(names)
    for j, name in enumerate(names):
        block, _, rest = name.partition(".")
        pname, _, index = rest.partition("[")
        float_block = blocks[block]
        value = np.asarray(float_block.runtime_parameters()[pname], dtype=float)
        flat = value.reshape(-1)
        # the entries sharing the slot (the layout's group): equal when traced
        i = int(index[:-1]) if index else 0
        group = [k for k in range(flat.size) if flat[k] == flat[i]]
        seeded = np.array([AutoDiffXd(v, np.eye(P)[j] if k in group else np.zeros(P))
                           for k, v in enumerate(flat)], dtype=object).reshape(value.shape)
        ad_blocks[block].use_runtime_parameters(
            {pname: seeded if value.ndim else seeded.reshape(()).item()})
    sim = Simulator_[AutoDiffXd](ad)
    ResetIntegratorFromFlags(sim, "runge_kutta5", sc.simulation.max_step)
    sim.get_mutable_integrator().set_target_accuracy(accuracy)
    actx = sim.get_mutable_context()
    actx.SetContinuousState(np.array([AutoDiffXd(v, np.zeros(P)) for v in x0], dtype=object))
    # numpy checks the floating-point flags after each object-array loop: under pytest,
    # after the loops were traced in the process (a cold cache), an AutoDiffXd
    # subtraction in the translational law of Figure 5.6's loop reported "invalid value"
    # (every time; never outside pytest, nor with numpy's "call" mode to inspect it: a
    # flag of pydrake's object arithmetic, as for Expression, drake#17898).  The values
    # are compared below: a real NaN fails there.
    with np.errstate(invalid="ignore"):
        sim.Initialize()
        sim.AdvanceTo(DURATION)
    Jad = actx.get_continuous_state_vector().CopyToVector()[-1]
    return Jad.value(), np.asarray(Jad.derivatives())


def _run(name, accuracy, duration=DURATION, theta=None):
    sc, runner, x0, si = _setup(name, accuracy)
    return si.run(x0, duration, theta)


# -- the run and its cost ------------------------------------------------------------

def test_the_run_is_the_nominal_run_and_its_cost_is_the_integral_of_its_signals():
    name = "thesis/fig5_2_rotation_upside_down"
    sc, runner, x0, si = _setup(name)            # the scenario's own accuracy (1e-4)
    r = si.run(x0, DURATION)
    out = batch.CompiledIntegrator(runner.loop, sc.simulation, runner.loggers).run(x0, CHUNKS)
    assert r.outcome.code == batch.COMPLETED and r.outcome.error is None
    assert r.steps == out.steps and r.outcome.t == out.t == DURATION
    assert np.array_equal(r.final_state, out.x)           # bit for bit: x's steps only
    # J from the every-step log (log_period 0), by the trapezoid rule
    t, state = out.logs["state"]
    _, control = out.logs["control"]
    e = state[:, 0:3] - np.array(COST[0].reference)
    L = np.sum(e * e, axis=1) + 1e-3 * t * np.sum(control[:, 1:4] ** 2, axis=1)
    J = float(np.sum(0.5 * (L[1:] + L[:-1]) * np.diff(t)))
    assert r.cost == pytest.approx(J, rel=2e-3)
    assert r.cost > 1.0


def test_a_run_without_parameters_gives_the_cost_alone():
    name = "thesis/fig5_6_quaternion_upside_down"
    sc, runner, x0, si = _setup(name)
    alone = SensitivityIntegrator(runner.loop, sc.simulation, [], COST)
    a, b = alone.run(x0, DURATION), si.run(x0, DURATION)
    assert a.gradient.shape == (0,) and a.cost == b.cost and a.steps == b.steps


# -- the gradient --------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(CASES))
def test_the_gradient_is_the_central_difference_of_the_cost(name):
    sc, runner, x0, si = _setup(name, 1e-9)
    r = si.run(x0, DURATION)
    theta = runner.loop.system.parameter_vector()
    for j, pname in enumerate(CASES[name]):
        k = slot_index(runner.loop.plan, pname)
        h = 1e-5 * abs(theta[k])
        up, down = theta.copy(), theta.copy()
        up[k] += h
        down[k] -= h
        fd = (si.run(x0, DURATION, up).cost - si.run(x0, DURATION, down).cost) / (2 * h)
        assert r.gradient[j] == pytest.approx(fd, rel=1e-6), pname
        assert abs(fd) > 1e-3 * r.cost / abs(theta[k])      # a derivative worth checking


#: (duration, Drake's runge_kutta5 accuracy): the AutoDiffXd diagram costs 1-2.5 ms per
#: derivative evaluation, so Figure 5.2's stiff flip (K_R = 200) is checked over 0.5 s,
#: at 1e-10 (its M1 derivative, 1 % of the gradient there, agrees to 7e-6 at 1e-9 and
#: 4e-7 at 1e-10: the AutoDiffXd run's own error; 4.9 s of AutoDiffXd simulation).
AUTODIFF = {"thesis/fig5_2_rotation_upside_down": (0.5, 1e-10),
            "thesis/fig5_6_quaternion_upside_down": (2.0, 1e-8)}


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_gradient_is_drakes_autodiff_derivative_of_the_cost(name, monkeypatch):
    duration, accuracy = AUTODIFF[name]
    r = _run(name, 1e-10, duration)
    monkeypatch.setattr(sys.modules[__name__], "DURATION", duration)
    J, dJ = _autodiff_cost(_scenario(name), CASES[name], COST, accuracy)
    assert r.cost == pytest.approx(J, rel=1e-6)
    # every entry to 1e-6 relative
    assert np.all(np.abs(r.gradient - dJ) <= 1e-6 * np.abs(dJ)), (r.gradient, dJ)


# -- the names -----------------------------------------------------------------------

def test_names_read_their_slot_and_bad_names_say_why():
    sc, runner, x0, si = _setup("thesis/fig5_2_rotation_upside_down")
    plan = runner.loop.plan
    names = slot_names(plan)
    assert len(names) == plan["num_parameters"]
    assert [slot_index(plan, nm) for nm in names] == list(range(len(names)))
    # M1 = (2, 2, 2) is one slot: every entry names it
    k = slot_index(plan, "translational.law.M1")
    assert slot_index(plan, "translational.law.M1[2]") == k
    assert names[k] == "translational.law.M1[0]"
    assert names[slot_index(plan, "tracker.stabilizer.KR")] == "tracker.stabilizer.KR"
    with pytest.raises(ValueError, match="constant of the generated code"):
        slot_index(plan, "translational.law.K1[0]")          # K1 = 1: structure
    with pytest.raises(ValueError, match="2 slots; name one entry"):
        slot_index(plan, "tracker.stabilizer.a")
    # a whole parameter: each of its slots; none for one held as constants (K1 = 1)
    a = parameter_slots(plan, "tracker.stabilizer.a")
    assert a == [slot_index(plan, "tracker.stabilizer.a[0]"),
                 slot_index(plan, "tracker.stabilizer.a[2]")]
    assert parameter_slots(plan, "translational.law.K1") == []
    with pytest.raises(ValueError, match="no parameter 'tracker.KP'"):
        slot_index(plan, "tracker.KP")
    with pytest.raises(ValueError, match="out of range"):
        slot_index(plan, "translational.law.M2[3]")
    with pytest.raises(ValueError, match="not the state or an output"):
        SensitivityIntegrator(runner.loop, sc.simulation, [], [CostTerm("tracker.torque")])
    with pytest.raises(ValueError, match="time_power must be 0 or 1"):
        SensitivityIntegrator(runner.loop, sc.simulation, [], [CostTerm("state", time_power=2)])


# -- the tangent rules, operation by operation ---------------------------------------

def _program_of_every_operation():
    t, x0, x1, x2, p = (sym.Variable(n) for n in ("t", "x0", "x1", "x2", "p"))
    prog = codegen.Program([t, x0, x1, x2])
    prog.add_parameter(p)
    a, b, c = x0 + 0.3 * p, x1 * p, x2 - t
    exprs = [a + b * c + 2.0, a * b * c * p, a / (b + 3.0), a ** 2, b ** 3, 1.0 / (a + 2.0),
             sym.sqrt(a * a + 1.0), (a * a + 1.0) ** 1.7, (a * a + 1.0) ** (b * 0.1),
             sym.atan2(a, b), sym.atan2(b, -a), sym.min(a, b), sym.max(a, b),
             sym.if_then_else(sym.logical_and(a > b, c <= 0.5), a * c, b - c),
             sym.if_then_else(sym.logical_or(sym.logical_not(a < b), c >= 9.0), a, b * b),
             sym.sin(a), sym.cos(b), sym.tan(0.3 * c), sym.asin(0.2 * a), sym.acos(0.2 * b),
             sym.atan(c), sym.exp(0.5 * a), sym.log(b * b + 0.5), sym.abs(c), sym.sinh(a),
             sym.cosh(b), sym.tanh(c), sym.floor(a) * b, sym.ceil(b) + c]
    return prog, [prog.add(e) for e in exprs]


def test_every_operation_has_its_derivative_as_tangent():
    prog, outs = _program_of_every_operation()
    dl, ffi = _tangent_library(prog, outs, 3, [0])
    ptr = lambda a: ffi.cast("double*", a.ctypes.data)  # noqa: E731

    def values(z):
        y, g = np.zeros(len(outs)), np.zeros(1)
        assert dl.f(ptr(z), ptr(y), ptr(g)) == 0
        return y

    rng = np.random.default_rng(7)
    for _ in range(5):
        z = np.concatenate([[rng.uniform(0, 2)], rng.uniform(-1.5, 1.5, 3), [rng.uniform(0.5, 2)]])
        S = rng.normal(size=3)                  # the state's tangent (one direction)
        y, dy = np.zeros(len(outs)), np.zeros(len(outs))
        assert dl.se3_sens_rhs(ptr(z), ptr(S), ptr(y), ptr(dy)) == 0
        assert np.array_equal(y, values(z))       # the same values as the program's C
        seed = np.concatenate([[0.0], S, [1.0]])
        h = 1e-6
        fd = (values(z + h * seed) - values(z - h * seed)) / (2 * h)
        np.testing.assert_allclose(dy, fd, rtol=1e-6, atol=1e-7)


def _tangent_library(prog, outs, n, slots):
    """(dl, ffi) of the tangent C of ``outs`` and its values as ``f``."""
    tangent = emit_tangent_function(prog, outs, n, slots)
    lib = build_library(codegen.emit_c(prog, [("f", outs, [])]) + "\n" + tangent)
    ffi = cffi.FFI()
    ffi.cdef("int f(const double*, double*, double*);"
             "int se3_sens_rhs(const double*, const double*, double*, double*);")
    return ffi.dlopen(str(lib)), ffi


def test_a_kink_takes_the_derivative_of_the_branch_taken():
    """At a tie min and max take their first argument's tangent (std::min / std::max,
    as Drake's AutoDiffXd), |u| at 0 takes +du."""
    t, x0, x1, p = (sym.Variable(n) for n in ("t", "x0", "x1", "p"))
    prog = codegen.Program([t, x0, x1])
    prog.add_parameter(p)
    outs = [prog.add(e) for e in (sym.min(x0, x1), sym.max(x0, x1), sym.abs(x0 - x1),
                                  sym.min(x1, x0))]
    dl, ffi = _tangent_library(prog, outs, 2, [0])
    ptr = lambda a: ffi.cast("double*", a.ctypes.data)  # noqa: E731
    z = np.array([0.0, 0.7, 0.7, 1.0])
    for S, expect in (([1.0, 0.0], [1.0, 1.0, 1.0, 0.0]), ([0.0, 1.0], [0.0, 0.0, -1.0, 1.0])):
        S = np.array(S)
        y, dy = np.zeros(4), np.zeros(4)
        assert dl.se3_sens_rhs(ptr(z), ptr(S), ptr(y), ptr(dy)) == 0
        assert dy.tolist() == expect


def test_the_slot_jacobian_chains_a_gain_into_its_derived_slot():
    """A gain that also sets a derived slot: the Jacobian is 1 on its own slot and the
    derived one's derivative on the other (here a stand-in map, KOmega = KR^2)."""
    sc, runner, x0, si = _setup("thesis/fig5_2_rotation_upside_down")
    plan, base = runner.loop.plan, runner.loop.system.parameter_vector()
    k = slot_index(plan, "tracker.stabilizer.KR")

    def vector_of(g):
        v = base.copy()
        v[k] = g[0]
        v[k + 1] = g[0] ** 2          # a stand-in derived slot: KOmega = KR^2
        return v

    J = slot_jacobian(vector_of, [200.0])
    assert J.shape == (len(base), 1)
    assert J[k, 0] == pytest.approx(1.0, rel=1e-9)
    assert J[k + 1, 0] == pytest.approx(400.0, rel=1e-9)
    assert np.count_nonzero(J) == 2


def test_a_run_that_meets_a_singularity_returns_its_outcome(tmp_path):
    """test_batch's singular run (LookAtPoint straight above a vertical thrust): the
    result carries the compiled run's outcome, the same error, not an exception."""
    p = tmp_path / "singular.yaml"
    p.write_text("target_position: [-1, 0, 0]\n"
                 "extraction: !RotationExtraction {heading: !LookAtPoint {point: [0, 0, -5]}}\n")
    sc = load_scenario(p)
    runner = LoopRunner(sc, "compiled")
    x0 = runner.plant.make_state(velocity=[-0.49475991368027483, 0, 0])
    si = SensitivityIntegrator(runner.loop, sc.simulation, ["tracker.stabilizer.KR"], COST)
    r = si.run(x0, 1.0)
    ref = batch.CompiledIntegrator(runner.loop, sc.simulation, {}).run(x0, [k / 100 for k in
                                                                            range(1, 101)])
    assert r.outcome.code == ref.code == batch.FAILED
    assert "heading h parallel to the thrust" in str(r.outcome.error)
    assert str(r.outcome.error) == str(ref.error) and r.outcome.t == ref.t
    assert r.cost == np.inf and np.all(np.isnan(r.gradient))


def test_a_whole_parameter_gives_one_entry_per_slot():
    name = "thesis/fig5_2_rotation_upside_down"
    sc, runner, x0, si = _setup(name)
    whole = SensitivityIntegrator(runner.loop, sc.simulation,
                                  ["tracker.stabilizer.a", "translational.law.K1"], COST)
    each = SensitivityIntegrator(runner.loop, sc.simulation,
                                 ["tracker.stabilizer.a[0]", "tracker.stabilizer.a[2]"], COST)
    a, b = whole.run(x0, DURATION), each.run(x0, DURATION)
    assert a.gradient.shape == (2,) and np.array_equal(a.gradient, b.gradient)


def test_the_loops_tangent_is_the_derivative_of_its_derivatives():
    """f_x S + f_theta of Figure 5.2's loop at its start, against central differences
    of the generated derivatives along (S, e_theta)."""
    sc, runner, x0, si = _setup("thesis/fig5_2_rotation_upside_down")
    theta = runner.loop.system.parameter_vector()
    P = len(si.slots)
    S = np.random.default_rng(3).normal(size=(x0.size, P)) * 0.1
    x = x0 + 0.05
    f, L, dS, dL = si.tangent(0.3, x, S)
    for j, k in enumerate(si.slots):
        h = 1e-6 * abs(theta[k])
        up, down = theta.copy(), theta.copy()
        up[k] += h
        down[k] -= h
        fu, Lu, _, _ = si.tangent(0.3, x + h * S[:, j], S, up)
        fd, Ld, _, _ = si.tangent(0.3, x - h * S[:, j], S, down)
        np.testing.assert_allclose(dS[:, j], (fu - fd) / (2 * h), rtol=1e-6, atol=1e-6)
        assert dL[j] == pytest.approx((Lu - Ld) / (2 * h), rel=1e-6)


def test_receding_term_charges_only_a_growing_distance():
    """CostTerm(receding=...): the integrand max(0, e . v)^2 with e the position error and
    v its rate; its value is the every-step log's integral of that (trapezoid, to the
    integration error), zero for a run that only approaches, and its gradient the
    central difference of the cost (accuracy 1e-9)."""
    sc = _scenario("thesis/fig5_2_rotation_upside_down", accuracy=1e-9)
    runner = LoopRunner(sc, "compiled")
    loop = runner.loop
    x0 = CompiledStepper(runner, sc.simulation).initial_state(sc)
    xbar = tuple(float(a) for a in sc.target_position)
    term = CostTerm("state", (0, 1, 2), xbar, 1.0, 0, receding=(3, 4, 5))
    names = ["tracker.stabilizer.KOmega", "translational.law.M1[0]"]
    res = SensitivityIntegrator(loop, sc.simulation, names, [term]).run(x0, 4.0)
    log = batch.CompiledIntegrator(loop, sc.simulation, runner.loggers).run(x0, [4.0])
    t, S = log.logs["state"]
    f = np.maximum(0.0, np.sum((S[:, 0:3] - xbar) * S[:, 3:6], axis=1)) ** 2
    assert res.cost > 0 and res.cost == pytest.approx(float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t))), rel=1e-3)
    # a vehicle at rest at the target, upright: nothing recedes, the cost is 0
    still = SensitivityIntegrator(loop, sc.simulation, names, [term])
    x_rest = x0.copy()
    x_rest[0:6] = list(xbar) + [0.0, 0.0, 0.0]
    x_rest[6:15] = np.eye(3).ravel()
    x_rest[15:18] = 0.0
    assert still.run(x_rest, 1.0).cost == pytest.approx(0.0, abs=1e-20)
    base = loop.system.parameter_vector()
    for k, name in enumerate(names):
        slot = slot_index(loop.plan, name)
        h = 1e-5 * abs(base[slot])
        costs = []
        for s in (h, -h):
            p = base.copy()
            p[slot] += s
            costs.append(SensitivityIntegrator(loop, sc.simulation, names, [term])
                         .run(x0, 4.0, p).cost)
        assert res.gradient[k] == pytest.approx((costs[0] - costs[1]) / (2 * h), rel=1e-5)
