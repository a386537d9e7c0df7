"""Quasi-steady rotors of the coaxial helicopter (``rotor_model: quasi_steady``).

The rotor speeds are replaced by the steady state of the full model's rotor law
``J_rz dOmega/dt = tau - b Omega^2`` for the applied motor torque, Omega = sqrt(tau/b)
(se3drake/blocks/vehicle/coaxial_helicopter.py).  Checked here: the option is validated and off by
default; the quasi-steady wrench is the full model's at a rotor equilibrium; the
protocol (the speeds reported, not integrated; the allocation reads no state, so the
loop has no algebraic loop); scalar conversion; and the Chapter 6 run against the
full model's.
"""

from pathlib import Path

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.symbolic import Evaluate, Expression, MakeVectorVariable
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from se3drake.blocks.vehicle.actuator import Actuator, Allocation, VehicleSignals
from se3drake.blocks.vehicle.coaxial_helicopter import ROTOR_MODELS, CoaxialHelicopter
from se3drake.core.geometry import STANDARD_GRAVITY, so3_exp
from se3drake.scenarios.tracking import load_scenario
from se3drake.scenarios.vehicles import is_vehicle_file

ROOT = Path(__file__).resolve().parent.parent
FULL = ROOT / "diagrams" / "thesis" / "fig6_3_coaxial_hil.yaml"
QUASI = ROOT / "diagrams" / "thesis" / "fig6_3_coaxial_hil_quasi_steady.yaml"
M = CoaxialHelicopter().total_mass
G = STANDARD_GRAVITY
RNG = np.random.default_rng(62)

#: the option's combinations with the full model's effects (gyroscopic, reaction force)
OPTIONS = [dict(), dict(rotor_gyroscopic=True), dict(rotor_gyroscopic=True, reaction_force=True)]
OPTION_IDS = ["plain", "gyroscopic", "gyroscopic+reaction"]


def _pair(**kw):
    return (CoaxialHelicopter(**kw).check(),
            CoaxialHelicopter(rotor_model="quasi_steady", **kw).check())


def _u_d():
    """A feasible u_d around hover (no limit active)."""
    return np.array([M * G * RNG.uniform(0.85, 1.2), RNG.uniform(-0.1, 0.1),
                     RNG.uniform(-0.1, 0.1), RNG.uniform(-0.8, 0.8)])


def _vehicle():
    return VehicleSignals(RNG.normal(size=3), RNG.normal(size=3) * 0.5,
                          so3_exp(RNG.normal(size=3)), RNG.normal(size=3) * 0.5)


def _ports(veh):
    return np.concatenate([veh.x, veh.v]), np.concatenate([veh.R.reshape(9), veh.Omega])


# -- the option ---------------------------------------------------------------------------
def test_rotor_model_defaults_to_full_and_unknown_values_are_refused():
    assert CoaxialHelicopter().rotor_model == "full" == ROTOR_MODELS[0]
    assert CoaxialHelicopter().algebraic_state_names == ()
    with pytest.raises(ValueError, match=r"rotor_model.*'full'.*'quasi_steady'.*'steady'"):
        CoaxialHelicopter(rotor_model="steady").check()
    # as a scenario key (YAML), refused when the scenario is validated
    from se3drake.scenarios.tracking import validate
    sc = load_scenario(QUASI)
    assert sc.actuator.rotor_model == "quasi_steady"
    sc.actuator.rotor_model = "algebraic"
    with pytest.raises(ValueError, match="rotor_model"):
        validate(sc)


def test_shipped_scenarios_keep_the_full_rotors_except_the_quasi_steady_copy():
    seen = 0
    for path in sorted((ROOT / "diagrams").rglob("*.yaml")):
        if "!CoaxialHelicopter" not in path.read_text() or is_vehicle_file(path):
            continue                  # a vehicle file is not a scenario (loaded refused)
        seen += 1
        expected = "quasi_steady" if path == QUASI else "full"
        assert load_scenario(path).actuator.rotor_model == expected, path.name
    assert seen >= 4


def test_quasi_steady_file_is_the_full_file_with_quasi_steady_rotors():
    from se3drake.scenarios.tracking import dump_scenario
    a, b = load_scenario(FULL), load_scenario(QUASI)
    assert b.actuator.rotor_model == "quasi_steady"
    b.actuator.rotor_model = "full"
    b.name, b.description, b.simulation = a.name, a.description, a.simulation
    assert dump_scenario(a) == dump_scenario(b)


# -- the physics ----------------------------------------------------------------------------
@pytest.mark.parametrize("kw", OPTIONS, ids=OPTION_IDS)
def test_quasi_steady_wrench_equals_the_full_wrench_at_the_rotor_equilibrium(kw):
    full, quasi = _pair(**kw)
    for _ in range(20):
        u_d, veh = _u_d(), _vehicle()
        s = full.equilibrium_state(u_d)
        np.testing.assert_array_equal(quasi.equilibrium_state(u_d), s)
        cmd, clipped = full.allocate(u_d, s, veh)
        # at the equilibrium the speed loop's feedback is zero: the same command
        cmd_q, clipped_q = quasi.allocate(u_d, s, veh)
        np.testing.assert_allclose(cmd_q, cmd, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(clipped_q, clipped)
        # the rotors at rest in their law: Omega = sqrt(tau / b) are the states
        np.testing.assert_allclose(quasi.quasi_steady_speeds(cmd), s[0:2], rtol=1e-12)
        np.testing.assert_allclose(full.derivatives(cmd, s, veh)[0:2], 0.0, atol=1e-6)
        for a, b in zip(full.wrench(cmd, s, veh), quasi.wrench(cmd, s, veh)):
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-14)
        if kw.get("rotor_gyroscopic"):
            assert np.linalg.norm(full.wrench(cmd, s, veh)[2]) > 0   # the term is there
        # the quasi-steady wrench ignores the state's speeds (it follows the command)
        s_off = s.copy()
        s_off[0:2] *= 1.1
        for a, b in zip(quasi.wrench(cmd, s, veh), quasi.wrench(cmd, s_off, veh)):
            np.testing.assert_array_equal(a, b)


def test_quasi_steady_speed_is_the_stable_zero_of_the_rotor_law_and_zero_without_torque():
    full, quasi = _pair()
    b = full.drag_coefficient
    veh = _vehicle()
    for tau in (0.5, 7.0, 30.0):
        W = quasi.quasi_steady_speeds([0.0, 0.0, tau, 2 * tau])
        np.testing.assert_allclose(W, np.sqrt([tau / b, 2 * tau / b]), rtol=1e-14)
        np.testing.assert_allclose(full.derivatives([0, 0, tau, 2 * tau], np.array(W), veh),
                                   0.0, atol=1e-8)
        # stable: a faster rotor slows down, a slower one speeds up
        d = full.derivatives([0, 0, tau, tau], np.array(W[0]) * np.array([1.01, 0.99]), veh)
        assert d[0] < 0 < d[1]
    W = quasi.quasi_steady_speeds([0.0, 0.0, -3.0, 0.0])     # no steady turning rotor
    assert W == (0.0, 0.0)


@pytest.mark.parametrize("kw", OPTIONS, ids=OPTION_IDS)
def test_actuator_reports_the_speeds_and_integrates_only_the_other_states(kw):
    full, quasi = _pair(**kw)
    u_d, veh = _u_d(), _vehicle()
    trans, rot = _ports(veh)
    s = full.equilibrium_state(u_d)
    if full.reaction_force:
        s[2:6] += RNG.normal(size=4) * 1e-3        # the servo off its rest
    cmd, _ = full.allocate(u_d, s, veh)
    out = {}
    for model in (full, quasi):
        act = Actuator(model)
        assert act.n_state == len(model.state_names) == len(full.state_names)
        ctx = act.CreateDefaultContext()
        assert ctx.num_continuous_states() == len(s) - (2 if model is quasi else 0)
        for name, value in (("command", cmd), ("translational_state", trans),
                            ("rotational_state", rot)):
            act.GetInputPort(name).FixValue(ctx, value)
        act.set_actuator_state(ctx, s)
        out[model.rotor_model] = [act.GetOutputPort(p).Eval(ctx)
                                  for p in ("control", "wrench", "actuator_state")]
        d = act.EvalTimeDerivatives(ctx).CopyToVector()
        if model is quasi:
            assert d.shape == (len(s) - 2,)
            np.testing.assert_array_equal(d, np.asarray(full.derivatives(cmd, s, veh))[2:])
            np.testing.assert_array_equal(quasi.derivatives(cmd, s, veh), d)
    for a, b in zip(out["full"], out["quasi_steady"]):
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-12)


def test_allocation_does_not_read_the_speeds_so_the_speed_loop_has_no_algebraic_loop():
    full, quasi = _pair(rotor_gyroscopic=True, reaction_force=True)
    veh = _vehicle()
    u_d = _u_d()
    a1 = quasi.allocate(u_d, np.full(6, np.nan), veh)
    a2 = quasi.allocate(u_d, quasi.equilibrium_state(u_d) * 1.3, veh)
    for x, y in zip(a1, a2):
        np.testing.assert_array_equal(x, y)
    alloc, act = Allocation(quasi), Actuator(quasi)
    state_in = alloc.GetInputPort("actuator_state").get_index()
    assert not any(alloc.HasDirectFeedthrough(state_in, k)
                   for k in range(alloc.num_output_ports()))
    assert act.HasDirectFeedthrough(act.GetInputPort("command").get_index(),
                                    act.GetOutputPort("actuator_state").get_index())
    assert Allocation(full).HasDirectFeedthrough(state_in, 0)
    # Actuator + Allocation closed: builds, and applies u_d from the start
    b = DiagramBuilder()
    act, alloc = b.AddSystem(act), b.AddSystem(alloc)
    trans, rot = _ports(VehicleSignals(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3)))
    for port, value in ((alloc.GetInputPort("control"), u_d),
                        (alloc.GetInputPort("translational_state"), trans),
                        (alloc.GetInputPort("rotational_state"), rot),
                        (act.GetInputPort("translational_state"), trans),
                        (act.GetInputPort("rotational_state"), rot)):
        b.Connect(b.AddSystem(ConstantVectorSource(value)).get_output_port(), port)
    b.Connect(alloc.GetOutputPort("command"), act.GetInputPort("command"))
    b.Connect(act.GetOutputPort("actuator_state"), alloc.GetInputPort("actuator_state"))
    d = b.Build()
    ctx = d.CreateDefaultContext()
    actx = act.GetMyContextFromRoot(ctx)
    # servo at its commanded displacement (at rest): u is u_d exactly
    s0 = quasi.equilibrium_state(u_d)
    act.set_actuator_state(actx, s0)
    np.testing.assert_allclose(act.GetOutputPort("control").Eval(actx), u_d, rtol=1e-10)
    np.testing.assert_allclose(act.GetOutputPort("actuator_state").Eval(actx), s0, rtol=1e-10)


# -- scalar conversion ------------------------------------------------------------------------
def _evaluate(system, inputs, state):
    ctx = system.CreateDefaultContext()
    for i, v in enumerate(inputs):
        system.get_input_port(i).FixValue(ctx, v)
    if len(state):
        ctx.SetContinuousState(state)
    out = [np.asarray(system.get_output_port(i).Eval(ctx)).reshape(-1)
           for i in range(system.num_output_ports())]
    if len(state):
        out.append(np.asarray(system.EvalTimeDerivatives(ctx).CopyToVector()).reshape(-1))
    return np.concatenate(out)


@pytest.mark.parametrize("kw", OPTIONS, ids=OPTION_IDS)
def test_quasi_steady_systems_convert_to_autodiff_and_symbolic(kw):
    _, quasi = _pair(**kw)
    u_d, veh = _u_d(), _vehicle()
    trans, rot = _ports(veh)
    s = quasi.equilibrium_state(u_d) * (1 + 0.01 * RNG.uniform(-1, 1, len(quasi.state_names)))
    cmd, clipped = quasi.allocate(u_d, s, veh)
    assert not np.any(clipped)
    x = s[2:]                                       # the integrated states (servo)
    for system, parts, state in ((Actuator(quasi), [cmd, trans, rot], x),
                                 (Allocation(quasi), [u_d, s, trans, rot], np.zeros(0))):
        sizes = [len(p) for p in parts] + [len(state)]
        split = np.cumsum(sizes)[:-1]
        z = np.concatenate(parts + [state])

        def f(z):
            p = np.split(z, split)
            return _evaluate(system, p[:-1], p[-1])

        y = f(z)
        assert np.all(np.isfinite(y))
        ad = system.ToAutoDiffXd()
        p = np.split(InitializeAutoDiff(z).reshape(-1), split)
        ya = _evaluate(ad, p[:-1], p[-1])
        np.testing.assert_allclose(ExtractValue(ya).reshape(-1), y, rtol=1e-12, atol=1e-12)
        J = ExtractGradient(ya)
        h = 1e-6 * np.maximum(1.0, np.abs(z))
        E = np.eye(len(z))
        Jfd = np.column_stack([(f(z + h[k] * E[k]) - f(z - h[k] * E[k])) / (2 * h[k])
                               for k in range(len(z))])
        assert np.max(np.abs(J - Jfd) / np.maximum(1.0, np.abs(Jfd))) < 1e-5
        sym = system.ToSymbolic()               # converts (the allocation branches on
        assert sym.num_input_ports() == system.num_input_ports()   # values: float/AD only)
    # The Actuator evaluates symbolically (Drake's feedthrough analysis, the compiled
    # loop): inside the limits and with a motor torque below zero.
    act = Actuator(quasi)
    sym_act = act.ToSymbolic()
    vs = [MakeVectorVariable(len(p), f"p{i}") for i, p in enumerate([cmd, trans, rot, x])]
    ex = [np.array([Expression(v) for v in vv]) for vv in vs]
    ys = _evaluate(sym_act, ex[:-1], ex[-1])
    for c in (cmd, cmd * np.array([1, 1, -1, 1])):
        vals = [c, trans, rot, x]
        env = {v: val for vv, pp in zip(vs, vals) for v, val in zip(vv, pp)}
        y = _evaluate(act, vals[:-1], vals[-1])
        np.testing.assert_allclose(Evaluate(ys, env).reshape(-1), y, rtol=1e-12, atol=1e-12)


def test_quasi_steady_chapter6_loop_converts_to_autodiff_with_two_states_fewer():
    from se3drake.run.simulate import build, initialize_context
    sq, sf = load_scenario(QUASI), load_scenario(FULL)
    loop, loop_f = build(sq, log=False), build(sf, log=False)
    ctx = loop.diagram.CreateDefaultContext()
    assert (ctx.num_continuous_states()
            == loop_f.diagram.CreateDefaultContext().num_continuous_states() - 2)
    initialize_context(sq, loop, ctx)
    d_ad = loop.diagram.ToAutoDiffXd()
    c_ad = d_ad.CreateDefaultContext()       # the same default holds as ctx's
    xc = ctx.get_continuous_state_vector().CopyToVector()
    c_ad.SetContinuousState(InitializeAutoDiff(xc).reshape(-1))
    f = loop.diagram.EvalTimeDerivatives(ctx).CopyToVector()
    f_ad = d_ad.EvalTimeDerivatives(c_ad).CopyToVector()
    np.testing.assert_allclose(ExtractValue(f_ad).reshape(-1), f, rtol=1e-12, atol=1e-12)
    assert np.all(np.isfinite(ExtractGradient(f_ad)))


# -- the Chapter 6 run ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def chapter6_runs():
    """The first 10 s of the two shipped files, and of the quasi-steady one with the full
    file's integrator (the same scheme isolates the model's difference)."""
    from se3drake.run.simulate import run
    same = load_scenario(QUASI)
    same.simulation = load_scenario(FULL).simulation
    return {"full": run(load_scenario(FULL), duration=10.0, progress=False),
            "quasi_steady": run(load_scenario(QUASI), duration=10.0, progress=False),
            "quasi_steady_radau3": run(same, duration=10.0, progress=False)}


def _max_position_difference(a, b):
    np.testing.assert_allclose(a.t, b.t)
    return np.max(np.linalg.norm(a.x - b.x, axis=1))


def test_quasi_steady_chapter6_run_stays_close_to_the_full_one(chapter6_runs):
    """First 10 s of Figure 6.3, the vehicle climbing 6.8 m towards (-5, -5, -5).
    Measured max |x_full - x_quasi_steady|: 4.8e-4 m between the shipped files (full:
    radau3, quasi-steady: runge_kutta5, both at accuracy 1e-4; mostly radau3's own error,
    3.5e-4 m against a 1e-10 reference), 8.6e-5 m with the same radau3 for both (the
    model's difference: 8.6e-5 m between 1e-10 references).  Asserted about 3x above."""
    full = chapter6_runs["full"]
    assert np.max(np.linalg.norm(full.x - full.x[0], axis=1)) > 5.0       # it flew
    err = _max_position_difference(full, chapter6_runs["quasi_steady"])
    assert err < 1.5e-3, err
    err_same = _max_position_difference(full, chapter6_runs["quasi_steady_radau3"])
    assert err_same < 3e-4, err_same
    # the logged speeds agree after the full rotors' first milliseconds (at t = 0 the
    # full rotors start at hover speed, the quasi-steady ones at the commanded speed)
    late = full.t > 0.05
    quasi = chapter6_runs["quasi_steady"]
    dW = np.abs(quasi.extra["actuator_state"][late, 0:2] - full.extra["actuator_state"][late, 0:2])
    assert dW.max() < 0.01, dW.max()          # rad/s, of about 200; measured 2.1e-3


def test_quasi_steady_trajectory_table_keeps_the_rotor_speed_columns(chapter6_runs):
    from se3drake.run.summary import summarize
    from se3drake.run.tables import trajectory_table
    res = chapter6_runs["quasi_steady"]
    cols, data = trajectory_table(res)
    cols_full, _ = trajectory_table(chapter6_runs["full"])
    assert cols == cols_full
    col = {c: data[:, i] for i, c in enumerate(cols)}
    b = res.scenario.actuator.drag_coefficient
    for r in ("t", "b"):          # the speeds are those of the applied motor torques
        np.testing.assert_allclose(col[f"Omega_{r}"], np.sqrt(col[f"tau_{r}"] / b), rtol=1e-9)
    assert np.all(col["Omega_t"] > 150)
    s = summarize(res)
    assert set(s["final_actuator_state"]) >= {"Omega_t", "Omega_b"}
