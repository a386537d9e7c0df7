"""The speed benchmark of record: ``se3drake benchmark`` writes ``analysis/benchmarks.md``.

For each thesis scenario of Chapter 5 (Figures 5.1, 5.2, 5.5, 5.6) it measures

* the **diagram**: the scenario's Drake Diagram (:func:`se3drake.run.simulate.build`, four
  LeafSystems) run with the scenario's integrator at a given accuracy;
* the **fused baseline**: the same closed loop written as one numpy function
  ``f(t, s) -> ds/dt`` (:class:`FusedLoop`) calling the very same pure functions
  (:func:`~se3drake.blocks.control.systems.translational_jet`, the extraction's ``reference``,
  :func:`~se3drake.blocks.control.attitude_tracker.control`,
  :func:`~se3drake.blocks.vehicle.vehicle_plant.vehicle_derivatives`), wrapped in one LeafSystem
  (:class:`FusedSystem`) and integrated by the same Drake integrator;
* the **accuracy**: the largest position deviation of the diagram's run from a
  tight-tolerance reference run (runge_kutta5 at 1e-12, dense output), over every
  integrator step of the whole trajectory, for accuracies 1e-3 ... 1e-6;
* a **profile** of a diagram run (cProfile, top functions by tottime), the cost of
  each LeafSystem callback inside the diagram, and a micro-benchmark of the pure
  callbacks.

Timings are the best of a few repeats, the diagram and the fused loop alternately
(the machine may be shared); the run's load average is printed in the header.
``quick=True`` (the smoke test) runs 2 s instead of 20 s, once, at the scenario's
accuracy only, against a looser reference.

Modules: this one measures whole runs (the diagram against the fused loop, the
accuracy study, the Chapter 6 loop's integrators, the Monte Carlo's throughput) and
returns the numbers; :mod:`se3drake.studies.benchmark_costs` measures where one evaluation's
time goes (micro-benchmarks, per-callback costs, the profile, the path-following law);
:mod:`se3drake.reports.benchmark_report` writes ``analysis/benchmarks.md``
(:func:`~se3drake.reports.benchmark_report.main`; its names stay importable from here).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, LeafSystem

from se3drake.blocks.control.attitude_tracker import control as tracker_control
from se3drake.blocks.control.systems import translational_jet
from se3drake.blocks.vehicle.vehicle_plant import (
    attitude_on_manifold,
    attitude_to_rotation,
    project_attitude,
    vehicle_derivatives,
)
from se3drake.core.files import DIAGRAMS
from se3drake.run.simulate import build, configure_simulator, initial_state, make_plant, run
from se3drake.scenarios.tracking import Scenario, load_scenario, validate
from se3drake.studies.montecarlo import run_montecarlo


#: The four thesis scenarios of Chapter 5 (files in ``diagrams/thesis``).
SCENARIOS = ("fig5_1_rotation_upright", "fig5_2_rotation_upside_down",
             "fig5_5_quaternion_upright", "fig5_6_quaternion_upside_down")


#: Accuracies of the accuracy study.
ACCURACIES = (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 1e-6)


#: The position deviation from the reference that a setting must keep (m).
POSITION_TOLERANCE = 1e-4


#: The reference run (integrator, accuracy) and its self-check accuracy.
REFERENCE = ("runge_kutta5", 1e-12)


REFERENCE_CHECK = ("runge_kutta5", 1e-11)


#: Targets reported against (not tests).
TARGET_RATIO = 1.5


TARGET_REALTIME = 100.0


def scenario_file(name):
    """Path of a thesis scenario file (repository checkout, else the working directory)."""
    here = DIAGRAMS / "thesis" / f"{name}.yaml"
    if here.exists():
        return here
    return Path("diagrams") / "thesis" / f"{name}.yaml"


def load_thesis_scenario(name) -> Scenario:
    return load_scenario(scenario_file(name))


def with_accuracy(scenario: Scenario, accuracy=None, integrator=None, log_period=None):
    """A copy of the scenario with other simulation settings."""
    s = scenario.simulation
    sim = dataclasses.replace(
        s, accuracy=s.accuracy if accuracy is None else float(accuracy),
        integrator=s.integrator if integrator is None else integrator,
        log_period=s.log_period if log_period is None else float(log_period))
    return dataclasses.replace(scenario, simulation=sim)


# --------------------------------------------------------------------------
# The fused baseline
# --------------------------------------------------------------------------
class FusedLoop:
    """The closed loop of Figure 4.1 for a scenario as ONE numpy function.

    ``f(t, s)`` maps the plant's native state ``s = (x, v, attitude, Omega)`` to its
    time derivative by calling the same pure functions as the diagram's LeafSystems,
    in the same order and with the same arguments, without ports in between.
    """

    def __init__(self, scenario: Scenario):
        validate(scenario)
        self.scenario = scenario
        self.plant = make_plant(scenario)  # parameters and make_state only
        p = self.plant
        self.representation = p.representation
        self.mass, self.gravity = p.mass, p.gravity
        self.J, self.J_inv, self.k_manifold = p.inertia, p.inertia_inv, p.k_manifold
        self.law = scenario.translational.check(p.gravity)
        self.extraction = scenario.extraction.check()
        self.stabilizer = scenario.tracker.check()
        self.xbar = np.asarray(scenario.target_position, dtype=float)
        self.num_states = p.num_states
        na = p.num_states - 9
        self._att = slice(6, 6 + na)
        self._om = slice(6 + na, 9 + na)
        self._quat = self.stabilizer.representation == "quaternion"
        self._zero3 = np.zeros(3)

    def initial_state(self):
        return initial_state(self.scenario, self.plant)

    def f(self, t, s):
        """ds/dt of the closed loop at the native state s."""
        x, v, att, W = s[0:3], s[3:6], s[self._att], s[self._om]
        # The attitude as the plant's output ports report it to the controllers.
        att_out = attitude_on_manifold(att, self.representation)
        R = attitude_to_rotation(att_out, self.representation)
        j = translational_jet(self.law, x, v, self.xbar, R, W, self.mass, self.gravity)
        ref = self.extraction.reference((j[0:3], j[3:6], j[6:9]), (j[9:12], j[12:15], j[15:18]))
        u1, tau = tracker_control(ref, att_out if self._quat else R, W, self.J,
                                  self.stabilizer)
        u = np.array([u1, tau[0], tau[1], tau[2]])
        dx, dv, dA, dW = vehicle_derivatives(x, v, att, W, u, self._zero3, self._zero3,
                                             self.mass, self.gravity, self.J, self.J_inv,
                                             self.representation, self.k_manifold)
        return np.concatenate([dx, dv, dA, dW])


class FusedSystem(LeafSystem):
    """One LeafSystem with one continuous state whose derivative is ``FusedLoop.f``.

    Like the plant, it projects the attitude back on its manifold after every step
    (:func:`~se3drake.blocks.vehicle.vehicle_plant.project_attitude`), so both integrate the same
    model step by step.
    """

    def __init__(self, loop: FusedLoop):
        LeafSystem.__init__(self)
        self.loop = loop
        self._f = loop.f
        index = self.DeclareContinuousState(BasicVector(loop.initial_state()))
        self.DeclareStateOutputPort("state", index)
        if getattr(loop.plant, "project", False) and loop.representation != "euler":
            self.DeclarePerStepUnrestrictedUpdateEvent(self._project)

    def DoCalcTimeDerivatives(self, context, derivatives):
        s = context.get_continuous_state_vector().CopyToVector()
        derivatives.get_mutable_vector().SetFromVector(self._f(context.get_time(), s))

    def _project(self, context, state):
        xc = state.get_mutable_continuous_state().get_mutable_vector()
        s = xc.CopyToVector()
        s[self.loop._att] = project_attitude(s[self.loop._att], self.loop.representation)
        xc.SetFromVector(s)


# --------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------
@dataclass
class Timing:
    """One timed integration (the best of ``repeats``)."""
    kind: str
    accuracy: float
    duration: float
    wall_s: float
    cpu_s: float
    steps: int
    evals: int
    final_state: np.ndarray
    repeats: int = 1

    @property
    def wall_per_sim_s(self):
        return self.wall_s / self.duration

    @property
    def realtime_factor(self):
        return self.duration / self.wall_s

    @property
    def us_per_eval(self):
        return 1e6 * self.wall_s / max(self.evals, 1)


def _diagram_setup(scenario):
    loop = build(scenario, log=False)
    x0 = initial_state(scenario, loop.plant)

    def set_state(ctx):
        loop.plant.GetMyContextFromRoot(ctx).SetContinuousState(x0)

    def get_state(ctx):
        return loop.plant.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
    return loop.diagram, set_state, get_state


def _fused_setup(scenario):
    system = FusedSystem(FusedLoop(scenario))
    x0 = system.loop.initial_state()

    def set_state(ctx):
        ctx.SetContinuousState(x0)

    def get_state(ctx):
        return ctx.get_continuous_state_vector().CopyToVector()
    return system, set_state, get_state


def time_once(kind, setup, settings, duration, repeats=1) -> Timing:
    """One timed integration of ``setup = (system, set_state(ctx), get_state(ctx))``
    with the simulation ``settings``."""
    system, set_state, get_state = setup
    sim = Simulator(system)
    configure_simulator(sim, settings)
    ctx = sim.get_mutable_context()
    set_state(ctx)
    sim.Initialize()
    w0, c0 = time.perf_counter(), time.process_time()
    sim.AdvanceTo(duration)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    integ = sim.get_integrator()
    return Timing(kind, settings.accuracy, duration, wall, cpu, integ.get_num_steps_taken(),
                  integ.get_num_derivative_evaluations(), np.asarray(get_state(ctx)), repeats)


def timed_run(kind, scenario, accuracy, duration, repeats=1, setup=None) -> Timing:
    """Integrate the diagram (``kind="diagram"``) or the fused loop (``"fused"``)."""
    setup = setup or (
        _diagram_setup(scenario) if kind == "diagram" else _fused_setup(scenario))
    settings = with_accuracy(scenario, accuracy).simulation
    return min((time_once(kind, setup, settings, duration, repeats)
                for _ in range(max(1, repeats))), key=lambda r: r.wall_s)


def timed_pair(scenario, accuracy, duration, repeats=1, setups=None, min_total_s=0.0,
               max_repeats=15):
    """(diagram, fused) Timings, the best of ``repeats`` runs each (more, up to
    ``max_repeats``, until each has run ``min_total_s``), taken alternately so that a
    burst of load on a shared machine hits both alike."""
    dsetup, fsetup = setups or (_diagram_setup(scenario), _fused_setup(scenario))
    best = [None, None]
    total = [0.0, 0.0]
    n = 0
    while n < max(1, repeats) or (min(total) < min_total_s and n < max_repeats):
        for k, (kind, setup) in enumerate((("diagram", dsetup), ("fused", fsetup))):
            run = timed_run(kind, scenario, accuracy, duration, 1, setup)
            total[k] += run.wall_s
            if best[k] is None or run.wall_s < best[k].wall_s:
                best[k] = run
        n += 1
    for b in best:
        b.repeats = n
    return best[0], best[1]


def reference_trajectory(scenario, duration, integrator=REFERENCE[0], accuracy=REFERENCE[1]):
    """Dense output (PiecewisePolynomial of the native state) of a tight-tolerance run of
    the fused loop (the same vector field as the diagram; see the final-state check)."""
    system, set_state, _ = _fused_setup(scenario)
    settings = with_accuracy(scenario, accuracy, integrator).simulation
    sim = Simulator(system)
    configure_simulator(sim, settings)
    ctx = sim.get_mutable_context()
    set_state(ctx)
    sim.Initialize()
    integ = sim.get_mutable_integrator()
    integ.StartDenseIntegration()
    sim.AdvanceTo(duration)
    traj = integ.StopDenseIntegration()
    return traj, integ.get_num_steps_taken()


def position_deviation(scenario, accuracy, duration, reference):
    """Max over the diagram's integrator steps of |x(t_k) - x_ref(t_k)| (m)."""
    sc = with_accuracy(scenario, accuracy, log_period=0.0)
    loop = build(sc, log=True)
    sim = Simulator(loop.diagram)
    configure_simulator(sim, sc.simulation)
    ctx = sim.get_mutable_context()
    loop.plant.GetMyContextFromRoot(ctx).SetContinuousState(initial_state(sc, loop.plant))
    sim.Initialize()
    sim.AdvanceTo(duration)
    log = loop.loggers["state"].FindLog(ctx)
    t, X = log.sample_times(), log.data()
    keep = t <= reference.end_time()
    t, X = t[keep], X[:, keep]
    Xref = reference.vector_values(t)
    return float(np.max(np.linalg.norm(X[0:3] - Xref[0:3], axis=0)))


def trajectory_difference(a, b, duration, n=2001):
    """Max position difference of two dense trajectories on n common times (m)."""
    t = np.linspace(0.0, min(duration, a.end_time(), b.end_time()), n)
    return float(np.max(np.linalg.norm(a.vector_values(t)[0:3] - b.vector_values(t)[0:3],
                                       axis=0)))


# --------------------------------------------------------------------------
# One scenario: the diagram and the fused loop at each accuracy
# --------------------------------------------------------------------------
@dataclass
class ScenarioResult:
    """The rows of one scenario (one per accuracy) and its reference run."""
    name: str
    scenario_accuracy: float
    rows: List[dict] = field(default_factory=list)
    reference: tuple = REFERENCE
    reference_steps: int = 0
    reference_self_check: Optional[float] = None
    loosest_ok: Optional[float] = None

    def row(self, accuracy):
        return next((r for r in self.rows if r["accuracy"] == accuracy), None)


def run_scenario(name, duration, accuracies, repeats, reference=REFERENCE,
                 reference_check=REFERENCE_CHECK, log=None, main_repeats=None,
                 min_total_s=0.0) -> ScenarioResult:
    """Timings (best of ``repeats``, ``main_repeats`` at the scenario's own accuracy, more
    until each system has run ``min_total_s``), final-state agreement and position
    deviation for each accuracy; ``log`` (None: quiet) is called as
    ``log(name, row, is_scenario_accuracy)`` for each row as soon as it is measured."""
    sc = load_thesis_scenario(name)
    res = ScenarioResult(name, sc.simulation.accuracy, reference=reference)
    ref, res.reference_steps = reference_trajectory(sc, duration, *reference)
    if reference_check is not None:
        chk, _ = reference_trajectory(sc, duration, *reference_check)
        res.reference_self_check = trajectory_difference(ref, chk, duration)
    setups = (_diagram_setup(sc), _fused_setup(sc))
    for acc in accuracies:
        n = main_repeats if (main_repeats and acc == res.scenario_accuracy) else repeats
        d, f = timed_pair(sc, acc, duration, n, setups, min_total_s)
        dev = position_deviation(sc, acc, duration, ref)
        diff = float(np.max(np.abs(d.final_state - f.final_state)))
        res.rows.append({"accuracy": acc, "diagram": d, "fused": f, "deviation": dev,
                         "final_diff": diff})
        if log is not None:             # the row as the report's table prints it
            log(name, res.rows[-1], acc == res.scenario_accuracy)
    # The loosest accuracy from which every tighter one of the sweep meets the tolerance.
    for r in sorted(res.rows, key=lambda r: r["accuracy"]):
        if r["deviation"] > POSITION_TOLERANCE:
            break
        res.loosest_ok = r["accuracy"]
    return res


#: The results of the last :func:`~se3drake.reports.benchmark_report.main` (for the smoke test
#: and interactive use).
LAST_RUN: List[ScenarioResult] = []


# --------------------------------------------------------------------------
# Other loops: the Chapter 6 integrators, the Monte Carlo's throughput
# --------------------------------------------------------------------------
def coaxial_integrator_runs(quick=False) -> dict:
    """The Chapter 6 loop (stiff rotor speed loop, sample-and-hold events every 0.03 s)
    with runge_kutta3 and radau3: ``{"duration_s", "runs": [(integrator, wall s, steps,
    final position)]}``."""
    T = 1.0 if quick else 5.0
    rows = []
    for integ in ("runge_kutta3", "radau3"):
        sc = load_scenario(scenario_file("fig6_3_coaxial_hil"))
        sc.simulation.integrator = integ
        res = run(sc, duration=T, progress=False, backend="compiled")
        rows.append((integ, res.wall_time_s, res.steps, res.x[-1].copy()))
    return {"duration_s": T, "runs": rows}


def montecarlo_rates(quick=False) -> dict:
    """Monte Carlo simulations per minute, serial and with 2 workers, on the same samples:
    ``{"samples", "duration_s", "rates": {scenario: {workers: sims per minute}}}``."""
    n = 4 if quick else 20
    dur = 2.0 if quick else 25.0
    rates = {}
    for name in ("fig5_2_rotation_upside_down", "fig5_5_quaternion_upright"):
        sc = load_thesis_scenario(name)
        rate = {}
        for w in (1, 2):
            t0 = time.perf_counter()
            run_montecarlo(sc, n, seed=1, workers=w, duration=dur, progress=False,
                           backend="compiled", stepper="drake")
            rate[w] = 60.0 * n / (time.perf_counter() - t0)
        rates[name] = rate
    return {"samples": n, "duration_s": dur, "rates": rates}
