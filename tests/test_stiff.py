"""The stiff compiled integrator (se3drake.run.stiff: RADAU5 and the step loop in C, the
sample-and-hold in C) against known solutions and against Drake.

* a stiff linear loop (eigenvalues -0.67, -4.1, -1e4) with a known solution, without
  and with a sample-and-hold delay line: the exact sampled-data solution under the
  event times Drake schedules (its ``GetNextSampleTime``) is met to the accuracy asked,
  better than Drake's radau3 at the same accuracy, and the C schedules the hold's
  events as Drake does (the states agree with Drake's run to its error, row by row);
* Chapter 6's full rotor model (fig6_3_coaxial_hil, a few seconds): the trajectory's
  error against a runge_kutta5 run at accuracy 1e-10 is smaller than Drake's radau3's
  at the scenario's accuracy, and the moving mass follows its command as the hold's
  semantics say, in both runs.
"""

import json
import math
import types

import numpy as np
import pytest
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.primitives import (LinearSystem, LogVectorOutput, MatrixGain,
                                        ZeroOrderHold)

from se3drake.blocks.sample_and_hold import SampleAndHoldDelay, delay_split
from se3drake.run.batch import COMPLETED, PAUSED
from se3drake.run.compiled import compile_loop
from se3drake.run.simulate import run
from se3drake.run.stiff import StiffIntegrator, unsupported
from se3drake.run.stiff_scenario import run_stiff
from se3drake.scenarios.common import Simulation
from se3drake.scenarios.tracking import load_scenario

LAM = np.array([-1.0, -3.0, -1.0e4])
V = np.array([[1.0, 0.2, 0.1], [0.3, 1.0, -0.2], [0.1, 0.4, 1.0]])
VI = np.linalg.inv(V)
A = V @ np.diag(LAM) @ VI
B = np.array([[0.0], [1.0], [0.5]])
K = np.array([[-2.0, -1.0, 0.5]])
PERIOD, DELAY, Y0 = 0.05, 0.12, 0.3
LOG = 0.01
X0 = np.array([1.0, -0.5, 2.0])
T = 2.0


def _loop(hold=None, delay=DELAY):
    """x' = A x + B u, u = K x (``hold``: through a SampleAndHoldDelay, or ``"zoh"``)."""
    def build(b):
        plant = b.AddSystem(LinearSystem(A, B, np.eye(3), np.zeros((3, 1))))
        plant.set_name("plant")
        gain = b.AddSystem(MatrixGain(K))
        gain.set_name("gain")
        b.Connect(plant.get_output_port(), gain.get_input_port())
        if hold is None:
            b.Connect(gain.get_output_port(), plant.get_input_port())
        else:
            sh = b.AddSystem(ZeroOrderHold(PERIOD, 1) if hold == "zoh" else
                             SampleAndHoldDelay(1, PERIOD, delay, np.array([Y0])))
            sh.set_name("sample_and_hold")
            b.Connect(gain.get_output_port(), sh.get_input_port())
            b.Connect(sh.get_output_port(), plant.get_input_port())
        lg = LogVectorOutput(plant.get_output_port(), b, LOG)
        lg.set_name("state_logger")
        return types.SimpleNamespace(plant=plant, loggers={"state": lg})
    return compile_loop(build)


def _settings(accuracy, integrator="radau3"):
    s = Simulation()
    s.integrator, s.accuracy, s.max_step, s.log_period = integrator, accuracy, 0.1, LOG
    return s


def _next(offset, period, t):
    """Drake's LeafSystem GetNextSampleTime."""
    if t < offset:
        return offset
    k = math.ceil((t - offset) / period)
    nxt = offset + k * period
    return nxt if nxt > t else offset + (k + 1) * period


def _propagate(x, u, dt):
    """The exact flow of x' = A x + B u over dt, u constant."""
    w = VI @ x
    return V @ (np.exp(LAM * dt) * w + np.expm1(LAM * dt) / LAM * (VI @ B[:, 0]) * u)


def _exact_rows(hold, delay=DELAY):
    """The logged rows of the exact solution, events at Drake's times: a row at an update
    time is published before the update (the hold's sample pushes K x, its release
    copies the sample q periods old)."""
    q, r = delay_split(PERIOD, delay)
    buf, y = [Y0] * (q + 1), Y0
    t, x, rows = 0.0, X0.copy(), [X0.copy()]
    due = {"S"}                                  # offset-0 events at t = 0
    while t < T:
        if hold:
            if "R" in due:
                y = buf[q]
            if "S" in due:
                buf = [float((K @ x)[0])] + buf[:q]
                if r == 0.0:
                    y = buf[q]
        times = {"L": _next(0.0, LOG, t), "S": _next(0.0, PERIOD, t), "R": _next(r, PERIOD, t)}
        if r == 0.0:
            times.pop("R")          # one event: sample, then release from the new buffer
        te = min(times.values())
        x = _propagate(x, y, te - t) if hold else _free(x, te - t)
        t, due = te, {k for k, v in times.items() if v == te}
        if "L" in due:
            rows.append(x.copy())
    return np.array(rows)


def _free(x, dt):
    lam, W = np.linalg.eig(A + B @ K)
    return (W @ (np.exp(lam * dt) * np.linalg.solve(W, x))).real


def _drake(loop, accuracy):
    s = Simulator(loop.diagram)
    ResetIntegratorFromFlags(s, "radau3", 0.1)
    s.get_mutable_integrator().set_target_accuracy(accuracy)
    c = s.get_mutable_context()
    loop.system.GetMyContextFromRoot(c).SetContinuousState(X0)
    s.Initialize()
    s.AdvanceTo(T)
    return loop.loggers["state"].FindLog(c).data().T, c


@pytest.mark.parametrize("hold, delay", [(False, DELAY), (True, DELAY), (True, 2 * PERIOD)],
                         ids=["no_hold", "sample_and_hold", "delay_two_periods"])
def test_stiff_linear_loop_meets_its_exact_solution(hold, delay):
    """(delay 0.12 s = 2 periods + 0.02 s: a sample and a release event; 0.1 s: one.)"""
    loop = _loop(hold=True if hold else None, delay=delay)
    exact = _exact_rows(hold, delay)
    errors = {}
    for acc in (1e-4, 1e-9):
        integ = StiffIntegrator(loop, _settings(acc), loop.loggers)
        out = integ.run(X0, [T])
        assert out.code == COMPLETED and out.t == T
        ts, rows = out.logs["state"]
        assert len(ts) == len(exact) and np.allclose(ts, np.arange(len(ts)) * LOG, atol=1e-12)
        errors[acc] = np.abs(rows - exact).max()
    # RADAU5's tolerance semantics: the error about the accuracy asked, or below
    assert errors[1e-4] < 1e-6
    assert errors[1e-9] < 1e-8
    # Drake's radau3 at the scenario accuracy 1e-4: the same rows (the hold's events at
    # the same times), with a larger error
    drake, c = _drake(loop, 1e-4)
    assert np.abs(drake - exact).max() > 4 * errors[1e-4]
    assert np.abs(rows - drake).max() < 2 * np.abs(drake - exact).max()
    if hold:
        # the hold's register at the end is the sample q periods old, as Drake's
        sh = next(s for s in loop.diagram.GetSystems() if s.get_name() == "sample_and_hold")
        reg = sh.GetMyContextFromRoot(c).get_discrete_state(1).CopyToVector()
        buf = sh.GetMyContextFromRoot(c).get_discrete_state(0).CopyToVector()
        assert np.abs(out.discrete["sample_and_hold"][1] - reg).max() < 1e-5
        assert np.abs(out.discrete["sample_and_hold"][0] - buf).max() < 1e-5


def test_stiff_run_paused_at_every_boundary_is_the_same_run():
    loop = _loop(hold=True)
    integ = StiffIntegrator(loop, _settings(1e-6), loop.loggers)
    bounds = [T * k / 10 for k in range(1, 11)]
    whole = integ.run(X0, bounds)
    out = integ.run(X0, bounds, pause=True)
    pauses = 0
    while out.code == PAUSED:
        pauses += 1
        out = integ.resume()
    assert out.code == COMPLETED and pauses == 9
    assert out.steps == whole.steps and np.array_equal(out.x, whole.x)
    assert np.array_equal(out.logs["state"][1], whole.logs["state"][1])


def test_stiff_unsupported_says_why():
    loop = _loop(hold=True)
    assert unsupported(loop, _settings(1e-4)) is None
    assert "runge_kutta3" in unsupported(loop, _settings(1e-4, "runge_kutta3"))
    zoh = _loop(hold="zoh")
    assert "ZeroOrderHold" in unsupported(zoh, _settings(1e-4))
    with pytest.raises(ValueError, match="ZeroOrderHold"):
        StiffIntegrator(zoh, _settings(1e-4), zoh.loggers)


# -- Chapter 6: the coaxial helicopter with its full rotor model ---------------------------

HIL = "diagrams/thesis/fig6_3_coaxial_hil.yaml"
SECONDS = 2.0


def _held_as_promised(res, scenario):
    """Rows of the applied rx, ry against the command sampled q periods before the last
    release strictly before the row's time (release times as Drake computes them,
    ``r + j period``: a row at a release time shows the value before it); the largest
    difference relative to the largest applied value (the printed law's displacements
    are tens of micrometres)."""
    h = scenario.sample_and_hold
    q, r = delay_split(h.period, h.delay)
    idx = [0, 1]                                  # (rx, ry, tau_t, tau_b)
    t, cmd, applied = res.t, res.extra["command"][:, idx], res.extra["applied_command"][:, idx]
    worst = 0.0
    for i in range(1, len(t)):
        j = math.floor((t[i] - r) / h.period) + 1
        while r + j * h.period >= t[i]:
            j -= 1                                # the last release before t[i]
        k = j - q                                 # the sample it released
        want = cmd[int(round(k * h.period / 0.01))] if k >= 0 else applied[0]
        worst = max(worst, float(np.abs(applied[i] - want).max()))
    scale = float(np.abs(applied).max())
    assert scale > 1e-5
    return worst / scale


def test_chapter6_full_rotor_model_is_more_accurate_than_drakes_radau3():
    sc = load_scenario(HIL)
    assert sc.simulation.integrator == "radau3" and sc.simulation.accuracy == 1e-4
    stiff = run_stiff(sc, duration=SECONDS)
    drake = run(sc, duration=SECONDS, backend="compiled", progress=False)
    ref_sc = load_scenario(HIL)
    ref_sc.simulation.integrator, ref_sc.simulation.accuracy = "runge_kutta5", 1e-10
    ref = run(ref_sc, duration=SECONDS, backend="compiled", progress=False)
    assert stiff.status == "completed" and stiff.backend == "compiled"
    assert np.array_equal(stiff.t, ref.t) and np.array_equal(drake.t, ref.t)

    def err(res):
        return np.linalg.norm(res.x - ref.x, axis=1).max()
    # the trajectory: a smaller error than Drake's radau3 at the same accuracy
    assert err(stiff) < 0.5 * err(drake)
    assert err(stiff) < 1e-5
    assert np.abs(stiff.state[-1] - ref.state[-1]).max() < 3e-5
    assert np.linalg.norm(stiff.x - drake.x, axis=1).max() < 2 * err(drake)
    # the stiff states: the rotor speeds (about 200 rad/s) and the moving-mass servo
    act = np.abs(stiff.extra["actuator_state"] - ref.extra["actuator_state"]).max(0)
    assert act[:2].max() < 2e-5 and act[2:].max() < 5e-6
    # the moving mass follows its command as a sample-and-hold with the delay, in both
    assert _held_as_promised(stiff, sc) < 1e-12
    assert _held_as_promised(drake, sc) < 1e-12


def test_simulate_run_takes_the_stiff_integrator_when_opted_in(monkeypatch, capsys):
    sc = load_scenario(HIL)
    direct = run_stiff(sc, duration=0.5)
    monkeypatch.setenv("SE3DRAKE_STIFF", "1")
    hooked = run(sc, duration=0.5, progress=False)
    assert hooked.extra["stiff"] == direct.extra["stiff"] and hooked.steps == direct.steps
    assert np.array_equal(hooked.state, direct.state)
    other = load_scenario(HIL)
    other.simulation.integrator = "runge_kutta3"
    drake = run(other, duration=0.1, progress=False)
    assert "stiff" not in drake.extra and drake.status == "completed"
    assert "runge_kutta3" in capsys.readouterr().err


def test_stepper_stiff_on_the_command_line(tmp_path, capsys):
    """``se3drake simulate --stepper stiff``: the run the stiff integrator makes (the same
    steps and final state as run_stiff), recorded as ``stepper: stiff`` in summary.json;
    a loop it does not take runs on Drake's Simulator with one line saying why."""
    from se3drake.cli.app import main
    direct = run_stiff(load_scenario(HIL), duration=0.5)
    out = tmp_path / "stiff"
    assert main(["simulate", str(HIL), "--stepper", "stiff", "--duration", "0.5",
                 "--no-plots", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stepper"] == "stiff" and summary["steps"] == direct.steps
    assert summary["final_position_error_m"] == pytest.approx(
        float(np.linalg.norm(direct.x[-1] - direct.scenario.target_position)), rel=1e-12)
    other = load_scenario(HIL)
    other.simulation.integrator = "runge_kutta3"
    capsys.readouterr()
    res = run(other, duration=0.1, progress=False, stepper="stiff")
    assert res.stepper == "drake" and "stiff" not in res.extra
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--stepper stiff" in err and "runge_kutta3" in err
