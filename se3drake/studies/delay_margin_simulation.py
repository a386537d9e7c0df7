"""The simulation cross-check of a delay margin: the real sampled-data loop.

:func:`simulation_check` runs the real loop (the SampleAndHoldDelay in place, nothing
linearised) from a small perturbation of hover, at 0.8 and 1.25 times the margin: the
deviation must decay, then grow, at rates close to ``ln(rho) / h``.  The linear
analysis that predicts them is :mod:`se3drake.studies.delay_margin`.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from se3drake.blocks.vehicle.vehicle_plant import project_attitude
from se3drake.core._system import SingularConfigurationError, ieee_arithmetic
from se3drake.core.geometry import project_to_so3, so3_exp, so3_log
from se3drake.run.simulate import LoopRunner, configure_simulator
from se3drake.studies.delay_margin_open_loop import open_loop
from se3drake.studies.sampled_data import NEUTRAL_TOL, spectrum
from se3drake.studies.stability import analysis_scenario, set_equilibrium


#: perturbation directions (unit-ish) of position, attitude (rotation vector), Omega.
_PERTURB = (np.array([1.0, -0.6, 0.8]), np.array([0.7, 1.0, -0.5]), np.array([-0.4, 0.9, 0.6]))


def _deviation(plant, s, x0, Rbar):
    R = plant.rotation_from_state(s)
    na = plant.num_states - 9
    return float(np.linalg.norm(np.concatenate([
        s[0:3] - x0[0:3], s[3:6], so3_log(Rbar.T @ R), s[6 + na:9 + na]])))


def dominant_mode_perturbation(part, delay, size=1e-3):
    """The x-part of the eigenvector of the one-period map with the largest |z| at
    ``delay``, as a perturbation of each subsystem's state ({name: vector}, embedding
    coordinates), scaled so that its plant part has norm ``size``."""
    M = part.matrix(delay)
    lam, V = np.linalg.eig(M)
    n = part.A.shape[0]
    v = V[:n, int(np.argmax(np.abs(lam)))]
    xi = v.real if np.linalg.norm(v.real) >= 0.3 * np.linalg.norm(v) else v.imag
    plant_ix = [i for g, ix in part.info["groups"] if g in
                ("position", "velocity", "attitude", "angular_velocity") for i in ix]
    scale = np.linalg.norm(xi[plant_ix]) if plant_ix else np.linalg.norm(xi)
    X = part.info["tangent_basis"] @ (xi * (size / max(scale, 1e-300)))
    return {name: X[a:b] for name, (a, b) in part.info["layout"].items()}


@ieee_arithmetic
def simulate_deviation(scenario, delay, duration, perturbation=1e-3, grow_factor=100.0,
                       samples=400, direction=None, backend="compiled"):
    """Simulate the real loop (SampleAndHoldDelay with delay ``delay``) from hover
    perturbed by ``perturbation`` (m, rad, rad/s along fixed directions), or by
    ``direction`` ({subsystem name: state increment}, e.g.
    :func:`dominant_mode_perturbation`; attitudes put back on their manifold).

    Returns (t, deviation, note): deviation the norm of (x - xbar, v, log(Rbar^T R),
    Omega), sampled ``samples`` times; stops early once it exceeds ``grow_factor``
    times its start (``note`` says why a run stopped).  ``backend``: the loop is set up
    in a context of the plain diagram (its equilibrium, the perturbation) and, compiled,
    run by :mod:`se3drake.run.compiled` from the same state.
    """
    from pydrake.systems.analysis import Simulator

    sc, _ = analysis_scenario(scenario)
    sc.sample_and_hold = copy.deepcopy(sc.sample_and_hold)
    sc.sample_and_hold.delay = float(delay)
    runner = LoopRunner(sc, backend, log=False)
    sim = Simulator(runner.diagram)
    configure_simulator(sim, sc.simulation)
    ctx = sim.get_mutable_context()
    if runner.backend == "compiled":
        loop, diagram = runner.loop.reference, runner.loop.reference_diagram
        setup = diagram.CreateDefaultContext()
    else:
        loop, diagram, setup = runner.loop, runner.diagram, ctx
    eq = set_equilibrium(sc, loop, setup)
    plant = loop.plant
    x0, Rbar = eq["plant_state"], eq["rotation"]
    if direction is None:
        e = float(perturbation)
        dp, da, dw = (e * v for v in _PERTURB)
        s0 = plant.make_state(x0[0:3] + dp, np.zeros(3), Rbar @ so3_exp(da), dw)
    else:
        for sys in diagram.GetSystems():
            dx = direction.get(sys.get_name())
            if dx is None or sys is plant:
                continue
            sub = sys.GetMyMutableContextFromRoot(setup)
            xs = sub.get_continuous_state_vector().CopyToVector() + dx
            if sys is loop.estimator and xs.size == 12:
                xs[0:9] = project_to_so3(xs[0:9].reshape(3, 3)).reshape(9)
            sub.SetContinuousState(xs)
        s0 = x0 + direction["plant"]
        att = slice(6, plant.num_states - 3)
        s0[att] = project_attitude(s0[att], plant.representation)
    plant.GetMyContextFromRoot(setup).SetContinuousState(s0)
    if runner.backend == "compiled":
        runner.loop.set_state_from(setup, ctx)
    sim.Initialize()
    dev0 = _deviation(plant, s0, x0, Rbar)
    ts, devs = [0.0], [dev0]
    note = None
    for k in range(1, samples + 1):
        t = duration * k / samples
        try:
            sim.AdvanceTo(t)
        except (RuntimeError, SingularConfigurationError) as ex:
            note = f"stopped at t = {ctx.get_time():.4g} s: {str(ex)[:200]}"
            break
        s = runner.plant_state(ctx)
        if not np.all(np.isfinite(s)):
            note = f"state not finite at t = {t:.4g} s"
            break
        ts.append(t)
        devs.append(_deviation(plant, s, x0, Rbar))
        if devs[-1] > grow_factor * dev0:
            note = f"deviation exceeded {grow_factor:g} x its start at t = {t:.4g} s"
            break
    return np.array(ts), np.array(devs), note


def _fit_rate(t, dev, t_from):
    """Exponential rate (1/s) of the envelope of ``dev`` after ``t_from``: a line
    through the log of the maxima of 8 equal windows."""
    sel = t >= t_from
    t, dev = t[sel], dev[sel]
    if len(t) < 16:
        return None
    edges = np.linspace(t[0], t[-1], 9)
    tc, lm = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        w = (t >= a) & (t <= b)
        if np.any(w) and np.max(dev[w]) > 0:
            j = np.argmax(np.where(w, dev, -np.inf))
            tc.append(t[j])
            lm.append(math.log(dev[j]))
    if len(tc) < 3:
        return None
    return float(np.polyfit(tc, lm, 1)[0])


def simulation_check(scenario, margin, part=None, factors=(0.8, 1.25), perturbation=1e-3,
                     max_duration=10.0, along_mode=True):
    """Simulate the real loop at ``factor * margin`` for each factor (module doc).

    The start is hover perturbed along the dominant mode of the one-period map at that
    delay (``along_mode``; the hold's buffer starts at its hover value, which excites
    the other, faster modes a little) or along fixed directions.
    """
    if part is None:
        part = open_loop(scenario)
    h = part.period
    runs = []
    for f in factors:
        d = float(f * margin)
        lam, rho = spectrum(part.matrix(d))
        predicted_stable = rho < 1.0 - NEUTRAL_TOL
        rate = math.log(rho) / h if rho > 0 else -np.inf
        # long enough to see the slowest mode move by e^-5 (decay) or e^5 (growth), at most
        # max_duration
        duration = float(np.clip(5.0 / max(abs(rate), 1e-3), 2.0, max_duration))
        direction = dominant_mode_perturbation(part, d, perturbation) if along_mode else None
        t, dev, note = simulate_deviation(scenario, d, duration, perturbation,
                                          direction=direction)
        dev0 = dev[0]
        early = float(np.max(dev[t <= 0.25 * t[-1]]))
        tail = float(np.max(dev[t >= 0.9 * t[-1]]))
        fit_from = 0.25 * t[-1]
        fitted = _fit_rate(t, dev, fit_from)
        grew = bool((note is not None and "exceeded" in note) or tail > 3.0 * early
                    or (fitted is not None and fitted > 0 and tail > early))
        decayed = bool(not grew and (tail < 0.1 * early
                                     or (fitted is not None and fitted < 0 and tail < early)))
        observed = "grows" if grew else ("decays" if decayed else "inconclusive")
        fit_from = 0.25 * t[-1]
        runs.append({
            "delay_s": d, "delay_over_margin": float(f),
            "predicted_spectral_radius": rho, "predicted_stable": bool(predicted_stable),
            "predicted_rate_per_s": float(rate),
            "observed": observed, "observed_rate_per_s": fitted,
            "agrees": (observed == "decays") == predicted_stable and observed != "inconclusive",
            "initial_deviation": float(dev0), "final_deviation": float(dev[-1]),
            "max_deviation": float(np.max(dev)), "simulated_s": float(t[-1]),
            "note": note,
            "t": t.tolist(), "deviation": dev.tolist(),
        })
    return {"perturbation": float(perturbation),
            "start": ("hover + the dominant mode of the one-period map at each delay"
                      if along_mode else "hover + fixed directions"),
            "deviation": "|(x - xbar, v, log(Rbar^T R), Omega)| of the real loop "
                         "(SampleAndHoldDelay in place, nonlinear)",
            "runs": runs, "agrees": all(r["agrees"] for r in runs)}
