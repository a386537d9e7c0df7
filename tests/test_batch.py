"""The compiled integrator (se3drake.run.batch) against Drake's Simulator.

Same generated functions, so the same arithmetic: the C reproduces Drake's runge_kutta3,
its error control and step limits, the Simulator's per-step projections and the
loggers' publishes operation for operation, and the states must be *equal*, bit for
bit, not close: every step, every logged row, the final state, the step count.
"""

import glob
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from se3drake.run import batch
from se3drake.run.simulate import LoopRunner, configure_simulator
from se3drake.scenarios.kinds import is_formation_file, is_path_scenario_text
from se3drake.scenarios.tracking import load_scenario
from se3drake.scenarios.vehicles import is_vehicle_file
from se3drake.studies.montecarlo_runner import SampleRunner
from se3drake.studies.montecarlo_sampling import draw_initial_conditions

ROOT = Path(__file__).resolve().parents[1]
POSITION_LOOPS = sorted(
    f for f in glob.glob(str(ROOT / "diagrams" / "**" / "*.yaml"), recursive=True)
    if not (is_vehicle_file(f) or is_formation_file(f) or "broken" in f
            or is_path_scenario_text(Path(f).read_text())))

#: why a shipped loop is not for the compiled integrator (the Drake path runs it).
REASONS = ("Drake blocks feed the compiled loop", "the integrator is")

DURATION = 2.0
BOUNDARIES = [DURATION * k / 100 for k in range(1, 101)]


def _drake_run(runner, sc):
    sim = Simulator(runner.diagram)
    configure_simulator(sim, sc.simulation)
    ctx = sim.get_mutable_context()
    runner.initialize(ctx)
    system = runner.loop.system
    x0 = system.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
    sim.Initialize()
    for b in BOUNDARIES:
        sim.AdvanceTo(b)
    x = system.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
    logs = {k: lg.FindLog(ctx) for k, lg in runner.loggers.items()}
    return x0, x, sim.get_integrator().get_num_steps_taken(), ctx.get_time(), logs


@pytest.mark.parametrize("path", POSITION_LOOPS, ids=lambda p: Path(p).stem)
def test_the_compiled_integrator_takes_drakes_steps_to_drakes_states(path):
    sc = load_scenario(path)
    runner = LoopRunner(sc, "compiled")          # every logger simulate writes
    why = batch.unsupported(runner.loop, sc.simulation)
    if why is not None:
        assert why.startswith(REASONS), why
        pytest.skip(why)
    x0, x, steps, t, logs = _drake_run(runner, sc)
    out = batch.CompiledIntegrator(runner.loop, sc.simulation, runner.loggers).run(
        x0, BOUNDARIES)
    assert out.code == batch.COMPLETED and out.error is None
    assert out.steps == steps and out.t == t
    assert np.array_equal(out.x, x)                               # bit for bit
    for name, log in logs.items():
        ts, data = out.logs[name]
        assert np.array_equal(ts, log.sample_times()), name
        assert np.array_equal(data, log.data().T), name


def _records(runner, ics):
    out = []
    for ic in ics:
        r = dict(runner.simulate(ic))
        r.pop("wall_s")
        out.append(r)
    return out


@pytest.mark.parametrize("name, samples, duration", [
    ("thesis/fig5_2_rotation_upside_down", 6, 6.0),
    ("thesis/fig5_6_quaternion_upside_down", 6, 6.0),
    # the thesis's random starts are too much for the quadrotor file's gains: most of
    # its samples leave the divergence bound (the watch's stop, in C)
    ("quadrotor_hover", 4, 12.0),
])
def test_monte_carlo_samples_are_drakes_records(name, samples, duration):
    sc = load_scenario(ROOT / "diagrams" / f"{name}.yaml")
    ics = draw_initial_conditions(sc, samples, 3)
    fast = SampleRunner(sc, duration=duration)
    assert fast.stepper == "compiled" and fast.stepper_note is None
    slow = SampleRunner(sc, duration=duration, stepper="drake")
    a, b = _records(slow, ics), _records(fast, ics)
    assert a == b
    if name == "quadrotor_hover":
        assert {r["status"] for r in a} >= {"diverged"}


def test_a_singularity_and_the_step_budget_read_as_on_drakes_path(tmp_path):
    """LookAtPoint straight above the vehicle while its thrust is vertical (the run of
    test_scenarios' singularity): the same SingularConfigurationError text, time and
    state; a step budget of 5: the same RuntimeError."""
    p = tmp_path / "singular.yaml"
    p.write_text("target_position: [-1, 0, 0]\n"
                 "extraction: !RotationExtraction {heading: !LookAtPoint {point: [0, 0, -5]}}\n")
    sc = load_scenario(p)
    ic = {"index": 0, "position": [0.0, 0.0, 0.0], "velocity": [-0.49475991368027483, 0, 0],
          "attitude": np.eye(3).tolist(), "quaternion": [1.0, 0, 0, 0],
          "angular_velocity": [0.0, 0, 0]}
    fast, slow = SampleRunner(sc, duration=1.0), SampleRunner(sc, duration=1.0, stepper="drake")
    a, b = _records(slow, [ic]), _records(fast, [ic])
    assert a == b and a[0]["status"] == "raised"
    assert "heading h parallel to the thrust" in a[0]["error"]
    ok = dict(ic, velocity=[0.0, 0, 0], position=[1.0, 1.0, 1.0])
    fast = SampleRunner(sc, duration=1.0, max_steps=5)
    slow = SampleRunner(sc, duration=1.0, max_steps=5, stepper="drake")
    a, b = _records(slow, [ok]), _records(fast, [ok])
    assert a == b and "step budget exceeded" in a[0]["error"]


def test_a_loop_it_does_not_take_runs_on_drakes_simulator_and_says_why():
    sc = load_scenario(ROOT / "diagrams" / "thesis" / "fig6_3_coaxial_hil.yaml")
    r = SampleRunner(sc, duration=0.1)
    assert r.stepper == "drake" and "radau3" in r.stepper_note
    with pytest.raises(ValueError, match="stepper must be one of"):
        batch.check_stepper("euler")


def test_a_robustness_sweep_runs_one_loop_and_gives_drakes_results():
    """Mass and inertia varied: the compiled stepper builds the loop once and moves its
    run-time parameters per sample (SampleRunner.retarget); every number of the study
    is the one of a loop built per sample and stepped by Drake."""
    from se3drake.scenarios.robustness import RobustnessSpec, with_overrides
    from se3drake.studies.robustness import run_robustness
    sc = load_scenario(ROOT / "diagrams" / "thesis" / "fig5_2_rotation_upside_down.yaml")
    spec = with_overrides(RobustnessSpec(), ["mass_scale=0.9,1.1", "inertia_scale=0.8,1.2"])
    a, b = (run_robustness(sc, spec, 6, 0, workers=1, duration=4.0, progress=False,
                           stepper=s) for s in ("drake", "compiled"))
    assert (a["stepper"], b["stepper"]) == ("drake", "compiled")
    assert a["diagrams_built"] == 6 and b["diagrams_built"] == 1
    for key in ("final_error_m", "max_error_m", "settling_time_s", "worst", "by_parameter",
                "envelope", "sample_status", "converged"):
        assert a[key] == b[key], key
