"""Formations compiled one program per distinct member (se3drake.run.compiled_formation).

* FormationMemberController, fed its neighbours' signals, is the team block's jet bit for
  bit (live and held links, with and without a reference);
* the member-wise compiled formation equals the diagram backend (the mixed team with a
  yaw reference, live and held links: the same steps, states to 1e-9);
* many identical members (offsets and initial states differ) trace and compile exactly
  one program, a leader-follower tree two; a second build is read from the cache;
* a failed guard names the member's block (``AttitudeExtractor 'vehicle_2/extraction'``);
* without a C compiler the generated Python runs the same schedule.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from se3drake.blocks.control.attitude_extraction import RotationExtraction
from se3drake.blocks.control.attitude_stabilizer import (MagnitudeThrust, ModifiedTrace,
                                                         ProjectedThrust)
from se3drake.blocks.control.heading import LookAtPoint
from se3drake.blocks.formation.formation_system import FormationController, tx_jet_port
from se3drake.blocks.formation.graph import Graph
from se3drake.blocks.formation.law import FormationLaw
from se3drake.blocks.formation.member_system import FormationMemberController
from se3drake.blocks.sample_and_hold import SampleAndHold
from se3drake.core._system import SingularConfigurationError
from se3drake.core.geometry import so3_exp
from se3drake.loops.formation_loop import FormationVehicle, build_formation_loop
from se3drake.run.compiled_formation import compile_formation

from test_formation import TRIANGLE, WobbleSource, mixed_team, three_graph, wobble

LINKS = [None, SampleAndHold(period=0.05, delay=0.12)]


# -- the member block is the team block --------------------------------------------------

@pytest.mark.parametrize("reference_input,held_links", [(False, False), (True, False),
                                                        (False, True), (True, True)])
def test_member_controllers_are_the_team_block(reference_input, held_links):
    g = three_graph()                 # weights 1.5 and 1, a vehicle with two neighbours
    law = FormationLaw(g, TRIANGLE, reference_point=[0.5, -0.2, -2.0])
    masses = [2.0, 1.6, 2.4]
    tls = [MagnitudeThrust(), MagnitudeThrust(), ProjectedThrust()]
    team = FormationController(law, masses, tls, reference_input=reference_input,
                               held_links=held_links)
    rng = np.random.default_rng(11)
    xv = [rng.normal(size=6) * 2 for _ in range(3)]
    rw = [np.concatenate([so3_exp(rng.normal(size=3) * 2).reshape(9), rng.normal(size=3)])
          for _ in range(3)]
    held = {(i, j): rng.normal(size=6) for i in range(3) for j, _ in g.neighbours(i)}
    ctx = team.CreateDefaultContext()
    for p in range(team.num_input_ports()):
        name = team.get_input_port(p).get_name()
        parts = name.split("/")
        i = int(parts[0].split("_")[1]) if parts[0].startswith("vehicle_") else None
        if name == "reference":
            val = wobble(2.3)
        elif len(parts) == 3:
            val = held[(i, int(parts[1].split("_")[1]))]
        elif parts[1] == "rotational_state":
            val = rw[i]
        else:
            val = xv[i]
        team.get_input_port(p).FixValue(ctx, val)
    want = [team.GetOutputPort(tx_jet_port(i)).Eval(ctx).copy() for i in range(3)]
    members, ctxs = [], []
    for i in range(3):
        w, b = law.member_weights(i)
        m = FormationMemberController(law.member_gains(), w, b, masses[i], tls[i],
                                      reference_input=reference_input,
                                      held_links=held_links)
        c = m.CreateDefaultContext()
        m.GetInputPort("translational_state").FixValue(c, xv[i])
        m.GetInputPort("rotational_state").FixValue(c, rw[i])
        m.GetInputPort("offsets").FixValue(c, law.member_offsets(i, reference_input))
        if reference_input:
            m.GetInputPort("reference").FixValue(c, wobble(2.3))
        for k, (j, _) in enumerate(g.neighbours(i)):
            m.GetInputPort(f"neighbour_{k}/translational_state").FixValue(
                c, held[(i, j)] if held_links else xv[j])
        members.append(m)
        ctxs.append(c)
    if not held_links:                   # the neighbours' accelerations, then jerks
        for port in ("acceleration", "jerk"):
            values = [members[j].GetOutputPort(port).Eval(ctxs[j]).copy() for j in range(3)]
            for i in range(3):
                for k, (j, _) in enumerate(g.neighbours(i)):
                    members[i].GetInputPort(f"neighbour_{k}/{port}").FixValue(ctxs[i],
                                                                               values[j])
    for i in range(3):
        got = members[i].GetOutputPort("tx_jet").Eval(ctxs[i])
        assert np.array_equal(got, want[i]), (i, got - want[i])
        assert np.array_equal(members[i].GetOutputPort("acceleration").Eval(ctxs[i]),
                              want[i][15:18])
    ad = members[2].ToAutoDiffXd()
    c = ad.CreateDefaultContext()
    ad.FixInputPortsFrom(members[2], ctxs[2], c)
    got = np.array([v.value() for v in ad.GetOutputPort("tx_jet").Eval(c)])
    np.testing.assert_allclose(got, want[2], rtol=1e-13, atol=1e-13)


# -- the compiled formation is the diagram -------------------------------------------------

STATES = [((1.0, 2.0, -1.0), (0.0, 0.0, 0.0), np.diag([1.0, -1.0, -1.0]), (0.1, 0.0, 0.0)),
          ((-3.0, 0.0, -1.0), (1.0, 0.0, 0.0), np.eye(3), (0.0, 0.0, 0.0)),
          ((0.0, -3.0, -3.0), (0.0, 0.0, 0.0), so3_exp([0.3, 0.2, 0.0]), (0.0, 0.0, 0.0))]


def _run(diagram, setup, T):
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    setup(ctx)
    sim.Initialize()
    sim.AdvanceTo(T)
    return sim, ctx


@pytest.mark.parametrize("link_delay", LINKS, ids=["live", "held_links"])
def test_compiled_members_equal_the_diagram(tmp_path, monkeypatch, link_delay):
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path))
    g = Graph.leader_follower(3, [[1, 0], [2, 0], [2, 1]])
    law = FormationLaw(g, TRIANGLE, max_reference_acceleration=[1.0, 1.0, 0.6])
    cf = compile_formation(mixed_team(yaw_reference=True), g, law, reference=WobbleSource,
                           link_delay=link_delay)
    assert cf.kind == "c" and len(cf.programs) == 3        # three different vehicles
    sim, ctx = _run(cf.diagram, lambda c: cf.set_initial_states(c, STATES), 1.0)
    loop = build_formation_loop(mixed_team(yaw_reference=True), g, law,
                                reference=WobbleSource(), link_delay=link_delay)
    sim2, ctx2 = _run(loop.diagram, lambda c: loop.set_initial_states(c, STATES), 1.0)
    steps = sim.get_integrator().get_num_steps_taken()
    assert steps == sim2.get_integrator().get_num_steps_taken()
    xa = ctx2.get_continuous_state_vector().CopyToVector()
    xb = cf.state(ctx)              # the diagram's state, in its order
    assert np.max(np.abs(xa - xb) / np.maximum(1.0, np.abs(xa))) < 1e-9
    ta, Xa = loop.logged_positions(ctx2)
    tb, Xb = cf.logged_positions(ctx)
    assert np.allclose(ta, tb, rtol=1e-9, atol=1e-12) and np.max(np.abs(Xa - Xb)) < 1e-9
    for i in range(3):
        a = loop.loggers[i].FindLog(ctx2).data()
        b = cf.loggers[i].FindLog(ctx).data()
        assert a.shape == b.shape and np.max(np.abs(a - b)) < 1e-9


# -- one program for identical members ------------------------------------------------------

def _counting(monkeypatch):
    """Count the traces and the C compilations of loop programs (libraries that were not
    in the cache; not the schedule runner)."""
    import se3drake.run.compiled as compiled
    import se3drake.run.compiled_build as build
    from se3drake.run.member_schedule import SCHEDULER_C
    counts = {"traced": 0, "built": 0}
    trace, build_library = compiled.trace, build.build_library

    def counted_trace(*a, **k):
        counts["traced"] += 1
        return trace(*a, **k)

    def counted_build(source, *a, **k):
        before = set(build.cache_dir().glob("loop_*.so"))
        lib = build_library(source, *a, **k)
        if source != SCHEDULER_C and lib is not None and lib not in before:
            counts["built"] += 1
        return lib
    monkeypatch.setattr(compiled, "trace", counted_trace)
    monkeypatch.setattr(build, "build_library", counted_build)
    return counts


def test_identical_members_share_one_program(tmp_path, monkeypatch):
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path))
    counts = _counting(monkeypatch)
    n = 40
    ring = Graph.consensus(n, [[i, (i + 1) % n] for i in range(n)], kappa=0.5)
    offsets = [[2.0 * (i % 8), 2.0 * (i // 8), 0.0] for i in range(n)]
    law = FormationLaw(ring, offsets, K2=[1.5] * 3, reference_point=[0.0, 0.0, -3.0])
    team = [FormationVehicle(2.0, np.diag([1.2416] * 3), ModifiedTrace(KR=200.0, KOmega=8.0))
            for _ in range(n)]
    cf = compile_formation(team, ring, law)
    assert len(cf.programs) == 1 and cf.programs[0].members == list(range(n))
    assert counts == {"traced": 1, "built": 1}
    rng = np.random.default_rng(3)
    states = [(np.array(p) + rng.uniform(-0.5, 0.5, 3), np.zeros(3), np.eye(3), np.zeros(3))
              for p in offsets]
    sim, ctx = _run(cf.diagram, lambda c: cf.set_initial_states(c, states), 0.3)
    # each member ran on its own numbers: the same as the team block's diagram
    loop = build_formation_loop(team, ring, law)
    sim2, ctx2 = _run(loop.diagram, lambda c: loop.set_initial_states(c, states), 0.3)
    xa = ctx2.get_continuous_state_vector().CopyToVector()
    assert np.max(np.abs(xa - cf.state(ctx)) / np.maximum(1.0, np.abs(xa))) < 1e-9
    # a second build reads the trace and the library from the cache
    again = compile_formation(team, ring, law)
    assert counts == {"traced": 1, "built": 1} and again.timings["cached"]
    # a leader-follower tree: the leader and the followers, two programs
    tree = Graph.leader_follower(n, [[i, (i - 1) // 2] for i in range(1, n)])
    law2 = FormationLaw(tree, offsets, K2=[1.5] * 3, reference_point=[0.0, 0.0, -3.0])
    cf2 = compile_formation(team, tree, law2)
    assert [p.members[:2] for p in cf2.programs] == [[0], [1, 2]]
    assert counts == {"traced": 3, "built": 3}


# -- messages and the fallback -------------------------------------------------------------

def test_a_failed_guard_names_the_member_block(tmp_path, monkeypatch):
    """Vehicle 2 looks at a point straight above it while its thrust is vertical (every
    vehicle at rest in its place): b1d is undefined at t = 0."""
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path))
    g = Graph.leader_follower(3, [[1, 0], [2, 0]])
    law = FormationLaw(g, TRIANGLE, K2=[1.5] * 3, reference_point=[0.0, 0.0, -2.0])
    places = [law.target(i) for i in range(3)]
    team = [FormationVehicle(2.0), FormationVehicle(2.0),
            FormationVehicle(2.0, extraction=RotationExtraction(
                LookAtPoint(list(places[2] + [0.0, 0.0, -5.0]))))]
    cf = compile_formation(team, g, law)
    states = [(p, np.zeros(3), np.eye(3), np.zeros(3)) for p in places]
    with pytest.raises(SingularConfigurationError) as e:
        _run(cf.diagram, lambda c: cf.set_initial_states(c, states), 0.1)
    msg = str(e.value)
    assert msg.startswith("AttitudeExtractor 'vehicle_2/extraction' at t = 0"), msg
    assert "heading h parallel to the thrust" in msg and "(compiled loop)" in msg
    assert "tx_jet = [" in msg and "state = [" in msg


def test_generated_python_runs_the_same_schedule(tmp_path, monkeypatch):
    monkeypatch.setenv("SE3DRAKE_CACHE_DIR", str(tmp_path))
    g = Graph.leader_follower(3, [[1, 0], [2, 0], [2, 1]])
    law = FormationLaw(g, TRIANGLE, K2=[1.5] * 3, reference_point=[0.0, 0.0, -2.0])
    out = {}
    for prefer_c in (True, False):
        cf = compile_formation(mixed_team(), g, law, prefer_c=prefer_c, link_delay=LINKS[1])
        assert cf.kind == ("c" if prefer_c else "python")
        sim, ctx = _run(cf.diagram, lambda c: cf.set_initial_states(c, STATES), 0.2)
        out[prefer_c] = (sim.get_integrator().get_num_steps_taken(), cf.state(ctx))
    assert out[True][0] == out[False][0]
    assert np.max(np.abs(out[True][1] - out[False][1])) < 1e-9
