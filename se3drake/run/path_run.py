"""Running a path scenario: the run result, the offset from the path, the run itself, its
CSV columns and its summary.
"""

import sys
from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from se3drake.blocks.path_following.law import PathFollowingLaw
from se3drake.blocks.path_following.paths import acceleration_bound
from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant
from se3drake.core.geometry import euler_to_rotation
from se3drake.core.limits import check_duration
from se3drake.loops.path_following_loop import build_path_following_loop, set_loop_state
from se3drake.run.compiled import compile_loop
from se3drake.run.compiled_build import CompileError
from se3drake.run.simulate import check_backend
from se3drake.run.summary import ABSENT_MEANINGS, NO_SAMPLE, run_keys
from se3drake.run.watch import RunWatch, advance, conclude
from se3drake.scenarios.common import Simulation
from se3drake.scenarios.path import PathInitial, PathScenario, initial_chi, make_law


@dataclass
class PathRunResult:
    scenario: PathScenario
    law: PathFollowingLaw
    t: np.ndarray
    state: np.ndarray        # (N, 12) plant (x, v, Phi, Omega)
    u: np.ndarray            # (N, 4) (zeta, tau)
    h: np.ndarray            # (N, 4)
    zeta_dot: np.ndarray
    wall_time_s: float
    steps: int
    bound: dict
    #: ``completed``, ``stopped``, ``diverged`` or ``interrupted``.
    status: str = "completed"
    status_reason: Optional[str] = None
    #: the run was stopped by its wall-clock or step budget.
    budget: bool = False
    #: the simulated time asked for (s).
    requested_duration: Optional[float] = None
    #: ``compiled`` or ``diagram``: how the loop was run.
    backend: str = "diagram"


def path_scenario_key(sc: PathScenario) -> str:
    """What determines a path scenario's generated code (its YAML less the name,
    the initial condition and the run settings)."""
    import copy

    from pydrake.common.yaml import yaml_dump_typed
    s = copy.copy(sc)
    s.name, s.description, s.initial, s.simulation = "", "", PathInitial(), Simulation()
    return "path\n" + yaml_dump_typed(s)


def path_offset(path, x):
    """x - (a point of C near x), for the distance to C; never raises.

    The Gauss-Newton projection (:meth:`PathSpec.project`) when it converges, else
    (or when it is farther) the nearest of the sampled points of C.  A non-finite x
    is returned as it is."""
    x = np.asarray(x, dtype=float).reshape(3)
    if not np.all(np.isfinite(x)):
        return x
    with np.errstate(all="ignore"):
        d = x - path.points
        best = d[int(np.argmin(np.einsum("ij,ij->i", d, d)))]
        try:
            off = x - path.project(x)
            if np.all(np.isfinite(off)) and np.linalg.norm(off) <= np.linalg.norm(best):
                best = off
        except Exception:  # noqa: BLE001 - far from C the projection may not converge
            pass
    return best


def _distance(path, x) -> float:
    return float(np.linalg.norm(path_offset(path, x)))


def _divergence_text(why):
    return (why.replace("the position error", "the distance to the path C")
            .replace("the initial distance)", "the initial distance to C, at least 1 m)"))


def run_path_scenario(sc: PathScenario, duration=None, stream=None,
                      backend=None, *, partial: bool = False,
                      max_wall_time: Optional[float] = None,
                      progress: Optional[bool] = None, law=None) -> PathRunResult:
    """Simulate under a :class:`~se3drake.run.watch.RunWatch`.

    Args:
        duration: overrides ``simulation.duration``.
        backend: ``compiled`` or ``diagram`` (default: ``simulation.backend``).
        partial: a run that ends early (an error raised during the run: a singular
            configuration, a division by zero or an overflow in a profile, a failing
            callback; divergence; a budget; Ctrl-C) returns what it logged with
            ``status`` ``stopped``, ``diverged`` or ``interrupted`` and the reason,
            instead of raising.
        max_wall_time: overrides ``simulation.max_wall_time`` (s).
        progress: show progress (True), never (False), or after ~2 s (None).
        law: the scenario's PathFollowingLaw when already built (:func:`build_law`).
    Raises:
        SingularConfigurationError: (without ``partial``) the run ended early; the
            message gives the reason, the time and the state.
    """
    stream = sys.stderr if stream is None else stream
    law = make_law(sc) if law is None else law
    v = sc.vehicle
    sim = sc.simulation
    backend = check_backend(backend or sim.backend)
    T = check_duration(float(sim.duration if duration is None else duration),
                       "simulation.duration" if duration is None else "duration")

    def make(builder=None):
        plant = VehiclePlant(mass=v.mass, inertia=np.asarray(v.inertia), gravity=v.gravity,
                             representation="euler")
        return build_path_following_loop(plant, law, log_period=sim.log_period,
                                         builder=builder)
    if backend == "compiled":
        try:
            cl = compile_loop(make, key=path_scenario_key(sc))
        except CompileError as e:
            stream.write(f"se3drake: {e}; running the diagram backend instead\n")
            backend = "diagram"
    if backend == "compiled":
        loop, diagram = cl.handle, cl.diagram
    else:
        loop = make()
        diagram = loop.diagram
    simulator = Simulator(diagram)
    ResetIntegratorFromFlags(simulator, sim.integrator, sim.max_step)
    try:
        simulator.get_mutable_integrator().set_target_accuracy(sim.accuracy)
    except RuntimeError:
        pass
    ctx = simulator.get_mutable_context()
    chi0 = initial_chi(sc)
    if backend == "compiled":
        rctx = cl.reference_diagram.CreateDefaultContext()
        set_loop_state(cl.reference, rctx, chi0)
        cl.set_state_from(rctx, ctx)

        def plant_state(c):
            return cl.state_of("plant", c)
    else:
        set_loop_state(loop, ctx, chi0)

        def plant_state(c):
            return loop.plant.GetMyContextFromRoot(c).get_continuous_state_vector() \
                .CopyToVector()
    path = law.path
    watch = RunWatch(T, position=lambda c: path_offset(path, plant_state(c)[0:3]),
                     target=np.zeros(3), x0=path_offset(path, chi0[0:3]),
                     divergence_factor=sim.divergence_factor,
                     stop_on_divergence=sim.stop_on_divergence,
                     max_wall_time=sim.max_wall_time if max_wall_time is None
                     else max_wall_time,
                     max_steps=sim.max_steps, progress=progress, stream=stream,
                     state=plant_state, max_log_memory=sim.max_log_memory)
    # an overflow or a division by zero in a profile stops the run where it happens
    with np.errstate(divide="raise", over="raise", invalid="raise"):
        failure = advance(simulator, T, watch, plant_state, reword=_divergence_text)
    status, reason, budget = conclude(failure, watch, partial, reword=_divergence_text)
    S = loop.loggers["state"].FindLog(ctx)
    t = S.sample_times()
    X = S.data().T
    U = loop.loggers["control"].FindLog(ctx).data().T
    H = loop.loggers["outputs"].FindLog(ctx).data().T
    n = min(len(t), len(U), len(H))
    # zeta_dot is not logged by a port: recover it from the thrust samples.
    with np.errstate(all="ignore"):
        zd = np.gradient(U[:n, 0], t[:n]) if n > 1 else np.zeros(n)
    res = PathRunResult(sc, law, t[:n], X[:n], U[:n], H[:n], zd, watch.wall,
                        simulator.get_integrator().get_num_steps_taken(),
                        acceleration_bound(law.path, v.gravity), requested_duration=T,
                        backend=backend)
    res.status, res.status_reason, res.budget = status, reason, budget
    return res


CSV_COLUMNS = (["t", "x1", "x2", "x3", "v1", "v2", "v3"]
               + [f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)]
               + ["w1", "w2", "w3", "u1", "u2", "u3", "u4", "phi", "theta", "psi",
                  "zeta", "zeta_dot", "h1", "h2", "h3", "h4"])


def path_distance(path, x):
    """Distance (m) from x to C: |x - p(x)| with p the Gauss-Newton projection onto C."""
    return float(np.linalg.norm(np.asarray(x, float) - path.project(x)))


#: the keys of summary.json that need at least one logged sample.
_SAMPLE_KEYS = ("final_path_error_m", "max_path_error_second_half_m", "final_h1_h2",
                "final_speed_error_mps", "final_yaw_error_rad", "max_tilt_deg",
                "max_abs_roll_deg", "max_abs_pitch_deg", "max_abs_roll_pitch_second_half_deg",
                "max_thrust_N", "min_thrust_N", "max_torque_Nm", "final_speed_mps")


#: the meanings of summary.json's nulls (ABSENT_MEANINGS with the sample keys).
PATH_ABSENT_MEANINGS = ABSENT_MEANINGS | {k: NO_SAMPLE for k in _SAMPLE_KEYS}


def _rotations(X):
    return np.array([euler_to_rotation(p) for p in X[:, 6:9]]).reshape(-1, 3, 3)


def summarize_path(res: PathRunResult):
    """The keys of summary.json (a run stopped before its first sample has the
    sample keys null); ``status``, ``status_reason``, ``requested_duration_s`` and
    ``backend`` say how the run ended."""
    X, H = res.state, res.h
    out = {"scenario": res.scenario.name,
           "duration_s": float(res.t[-1]) if len(res.t) else 0.0}
    if len(res.t):
        with np.errstate(all="ignore"):
            R = _rotations(X)
            tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1, 1)))
            tail = res.t >= 0.5 * res.t[-1]
            path = res.law.path
            out.update({
                "final_path_error_m": _distance(path, X[-1, 0:3]),
                "max_path_error_second_half_m": max(_distance(path, x)
                                                    for x in X[tail, 0:3][::10]),
                "final_h1_h2": [float(H[-1, 0]), float(H[-1, 1])],
                "final_speed_error_mps": float(abs(H[-1, 2])),
                "final_yaw_error_rad": float(abs(H[-1, 3])),
                "max_tilt_deg": float(tilt.max()),
                "max_abs_roll_deg": float(np.degrees(np.abs(X[:, 6]).max())),
                "max_abs_pitch_deg": float(np.degrees(np.abs(X[:, 7]).max())),
                "max_abs_roll_pitch_second_half_deg":
                    float(np.degrees(np.abs(X[tail, 6:8]).max())),
                "max_thrust_N": float(res.u[:, 0].max()),
                "min_thrust_N": float(res.u[:, 0].min()),
                "max_torque_Nm": float(np.linalg.norm(res.u[:, 1:4], axis=1).max()),
                "final_speed_mps": float(np.linalg.norm(X[-1, 3:6])),
            })
    else:
        out.update({k: None for k in _SAMPLE_KEYS})
    out.update({
        "bound_max_path_acceleration_mps2": res.bound["max_acceleration"],
        "bound_holds": res.bound["holds"],
        "poles": [list(p) for p in res.law.poles],
        **run_keys(res, res.scenario.simulation),
    })
    return out
