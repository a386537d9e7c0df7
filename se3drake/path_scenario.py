"""Path-following scenarios (thesis Section 3.3): schema, run, CSV, summary, plots.

A scenario file has a top-level ``path:`` key (that is how ``se3drake simulate``
tells it from a position-loop scenario)::

    name: fig3_4_path_circle_alpha3
    vehicle: {mass: 2.0, inertia: [1.2416, 1.2416, 1.2416], gravity: 9.81}
    path: !HorizontalCircle {radius: 10.0, height: 20.0, speed: 3.0, yaw: 0.0}
    poles: {path: [-1, -1.5, -2, -2.5], speed: [-1, -1.5, -2], yaw: [-2, -3]}
    initial: {position: [0, 10, 20], velocity: [-1, 0, 0], euler: [0.3927, 0.3927, 1.5708],
              angular_velocity: [0, 0, 0], zeta: 19.62, zeta_dot: 0}
    simulation: {duration: 60.0, integrator: runge_kutta3, accuracy: 1.0e-6, max_step: 0.1}

Speed and yaw may also be profiles of the position, written as expressions
(:func:`se3drake.paths.expression_profile`: numbers, ``x1 x2 x3``, ``pi``,
``+ - * / **``, unary minus, ``sin cos tan exp sqrt atan2 tanh abs``; parsed with
``ast``, never ``eval``-ed)::

    path: !HorizontalCircle {radius: 10.0, height: 20.0,
                             alpha_expr: "3 + 0.5*sin(atan2(x2, x1))", beta_expr: "0.1*x1"}

``alpha_expr`` replaces ``speed`` and ``beta_expr`` replaces ``yaw`` (giving an
expression together with a non-default number is an error).

trajectory.csv columns: t, x1..x3, v1..v3, R11..R33, w1..w3, u1..u4 (u1 = zeta, the
thrust), phi, theta, psi, zeta, zeta_dot, h1, h2 (path), h3 (speed error along C:
mu . v - alpha), h4 (yaw error psi - beta).
"""



import dataclasses
import json
import sys
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from ._system import SingularConfigurationError, describe_state
from .geometry import euler_to_rotation
from .path_following import (DEFAULT_POLES, PathFollowingLaw, build_path_following_loop,
                             set_loop_state)
from .paths import (ProfileExpressionError, acceleration_bound, ellipse, expression_profile,
                    horizontal_circle, tilted_circle)
from .scenario import Simulation
from .vehicle_plant import VehiclePlant


def _profiles(spec):
    """(alpha, beta) of a path block: the numbers ``speed``, ``yaw`` or the expression
    profiles ``alpha_expr``, ``beta_expr``."""
    tag = type(spec).__name__
    defaults = {f.name: f.default for f in dataclasses.fields(spec)}
    out = []
    for num, ex in (("speed", "alpha_expr"), ("yaw", "beta_expr")):
        text = getattr(spec, ex)
        if text is None:
            out.append(getattr(spec, num))
            continue
        if getattr(spec, num) != defaults[num]:
            raise ProfileExpressionError(
                f"path (!{tag}): give either {num} ({getattr(spec, num)!r}) or {ex} "
                f"({text!r}), not both")
        out.append(expression_profile(text, key=f"path (!{tag}).{ex}"))
    return out


@dataclass
class HorizontalCircle:
    radius: float = 10.0
    height: float = 20.0
    center: List[float] = field(default_factory=lambda: [0.0, 0.0])
    speed: float = 3.0
    yaw: float = 0.0
    alpha_expr: Optional[str] = None
    beta_expr: Optional[str] = None

    def make(self):
        return horizontal_circle(self.radius, self.height, self.center, *_profiles(self))


@dataclass
class TiltedCircle:
    radius: float = 10.0
    center: List[float] = field(default_factory=lambda: [0.0, 0.0, 20.0])
    normal: List[float] = field(default_factory=lambda: [0.3, 0.0, 1.0])
    speed: float = 3.0
    yaw: float = 0.0
    alpha_expr: Optional[str] = None
    beta_expr: Optional[str] = None

    def make(self):
        return tilted_circle(self.radius, self.center, self.normal, *_profiles(self))


@dataclass
class Ellipse:
    a: float = 12.0
    b: float = 8.0
    height: float = 20.0
    center: List[float] = field(default_factory=lambda: [0.0, 0.0])
    speed: float = 3.0
    yaw: float = 0.0
    alpha_expr: Optional[str] = None
    beta_expr: Optional[str] = None

    def make(self):
        return ellipse(self.a, self.b, self.height, self.center, *_profiles(self))


@dataclass
class PathVehicle:
    mass: float = 2.0
    inertia: List[float] = field(default_factory=lambda: [1.2416, 1.2416, 1.2416])
    gravity: float = 9.81


@dataclass
class Poles:
    path: List[float] = field(default_factory=lambda: list(DEFAULT_POLES["path"]))
    speed: List[float] = field(default_factory=lambda: list(DEFAULT_POLES["speed"]))
    yaw: List[float] = field(default_factory=lambda: list(DEFAULT_POLES["yaw"]))


@dataclass
class PathInitial:
    position: List[float] = field(default_factory=lambda: [0.0, 10.0, 20.0])
    velocity: List[float] = field(default_factory=lambda: [-1.0, 0.0, 0.0])
    euler: List[float] = field(default_factory=lambda: [np.pi / 8, np.pi / 8, np.pi / 2])
    angular_velocity: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    zeta: Optional[float] = None          # default m g
    zeta_dot: float = 0.0


@dataclass
class PathScenario:
    name: str = "path_following"
    description: str = ""
    vehicle: PathVehicle = field(default_factory=PathVehicle)
    path: typing.Union[HorizontalCircle, TiltedCircle, Ellipse] = field(
        default_factory=HorizontalCircle)
    poles: Poles = field(default_factory=Poles)
    initial: PathInitial = field(default_factory=PathInitial)
    simulation: Simulation = field(
        default_factory=lambda: Simulation(duration=60.0, accuracy=1.0e-6))


def is_path_scenario_text(text: str) -> bool:
    """True when the YAML text has a top-level ``path:`` key."""
    return any(line.startswith("path:") for line in text.splitlines())


def load_path_scenario(filename) -> PathScenario:
    """Load (and check the profile expressions of) a path scenario file."""
    sc = yaml_load_typed(schema=PathScenario, data=Path(filename).read_text())
    try:
        _profiles(sc.path)
    except ProfileExpressionError as e:
        raise ProfileExpressionError(f"{filename}: scenario {sc.name!r}: {e}") from None
    return sc


def make_path(sc: PathScenario):
    """The PathSpec of a scenario (errors name the scenario)."""
    try:
        return sc.path.make()
    except ProfileExpressionError as e:
        raise ProfileExpressionError(f"scenario {sc.name!r}: {e}") from None


def make_law(sc: PathScenario):
    path = make_path(sc)
    v = sc.vehicle
    law = PathFollowingLaw(path, mass=v.mass, inertia=np.asarray(v.inertia), gravity=v.gravity,
                           poles=dict(path=sc.poles.path, speed=sc.poles.speed,
                                      yaw=sc.poles.yaw))
    return law


def initial_chi(sc: PathScenario):
    ic = sc.initial
    z = sc.vehicle.mass * sc.vehicle.gravity if ic.zeta is None else ic.zeta
    return np.concatenate([ic.position, ic.velocity, ic.euler, ic.angular_velocity,
                           [z, ic.zeta_dot]]).astype(float)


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


def path_scenario_key(sc: PathScenario) -> str:
    """What determines a path scenario's generated code (its YAML less the name,
    the initial condition and the run settings)."""
    import copy
    from pydrake.common.yaml import yaml_dump_typed
    s = copy.copy(sc)
    s.name, s.description, s.initial, s.simulation = "", "", PathInitial(), Simulation()
    return "path\n" + yaml_dump_typed(s)


def run_path_scenario(sc: PathScenario, duration=None, stream=sys.stderr,
                      backend=None) -> PathRunResult:
    """Simulate; raises SingularConfigurationError (time, state, condition) on a singularity.

    ``backend``: ``compiled`` or ``diagram`` (default: ``simulation.backend``)."""
    from .simulate import check_backend
    law = make_law(sc)
    v = sc.vehicle
    backend = check_backend(backend or sc.simulation.backend)

    def make(builder=None):
        plant = VehiclePlant(mass=v.mass, inertia=np.asarray(v.inertia), gravity=v.gravity,
                             representation="euler")
        return build_path_following_loop(plant, law, log_period=sc.simulation.log_period,
                                         builder=builder)
    if backend == "compiled":
        from .compiled import CompileError, compile_loop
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
    ResetIntegratorFromFlags(simulator, sc.simulation.integrator, sc.simulation.max_step)
    try:
        simulator.get_mutable_integrator().set_target_accuracy(sc.simulation.accuracy)
    except RuntimeError:
        pass
    ctx = simulator.get_mutable_context()
    if backend == "compiled":
        rctx = cl.reference_diagram.CreateDefaultContext()
        set_loop_state(cl.reference, rctx, initial_chi(sc))
        cl.set_state_from(rctx, ctx)
    else:
        set_loop_state(loop, ctx, initial_chi(sc))
    T = float(sc.simulation.duration if duration is None else duration)
    wall0 = time.perf_counter()
    try:
        simulator.AdvanceTo(T)
    except Exception as e:  # noqa: BLE001 - a callback raised inside the integration
        msg = str(e)
        if "t =" not in msg:
            s = (cl.state_of("plant", ctx) if backend == "compiled" else
                 loop.plant.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector())
            msg = f"{msg} (at t = {ctx.get_time():.6g} s, plant state {describe_state(s)})"
        raise SingularConfigurationError(msg) from e
    wall = time.perf_counter() - wall0
    S = loop.loggers["state"].FindLog(ctx)
    t = S.sample_times()
    X = S.data().T
    U = loop.loggers["control"].FindLog(ctx).data().T
    H = loop.loggers["outputs"].FindLog(ctx).data().T
    n = min(len(t), len(U), len(H))
    # zeta_dot is not logged by a port: recover it from the thrust samples.
    zd = np.gradient(U[:n, 0], t[:n]) if n > 1 else np.zeros(n)
    return PathRunResult(sc, law, t[:n], X[:n], U[:n], H[:n], zd, wall,
                         simulator.get_integrator().get_num_steps_taken(),
                         acceleration_bound(law.path, v.gravity))


CSV_COLUMNS = (["t", "x1", "x2", "x3", "v1", "v2", "v3"]
               + [f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)]
               + ["w1", "w2", "w3", "u1", "u2", "u3", "u4", "phi", "theta", "psi",
                  "zeta", "zeta_dot", "h1", "h2", "h3", "h4"])


def path_distance(path, x):
    """Distance (m) from x to C: |x - p(x)| with p the Gauss-Newton projection onto C."""
    return float(np.linalg.norm(np.asarray(x, float) - path.project(x)))


def summarize_path(res: PathRunResult):
    X, H = res.state, res.h
    R = np.array([euler_to_rotation(p) for p in X[:, 6:9]])
    tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1, 1)))
    tail = res.t >= 0.5 * res.t[-1]
    return {
        "scenario": res.scenario.name,
        "duration_s": float(res.t[-1]),
        "final_path_error_m": path_distance(res.law.path, X[-1, 0:3]),
        "max_path_error_second_half_m": max(path_distance(res.law.path, x)
                                            for x in X[tail, 0:3][::10]),
        "final_h1_h2": [float(H[-1, 0]), float(H[-1, 1])],
        "final_speed_error_mps": float(abs(H[-1, 2])),
        "final_yaw_error_rad": float(abs(H[-1, 3])),
        "max_tilt_deg": float(tilt.max()),
        "max_abs_roll_deg": float(np.degrees(np.abs(X[:, 6]).max())),
        "max_abs_pitch_deg": float(np.degrees(np.abs(X[:, 7]).max())),
        "max_abs_roll_pitch_second_half_deg": float(np.degrees(np.abs(X[tail, 6:8]).max())),
        "max_thrust_N": float(res.u[:, 0].max()),
        "min_thrust_N": float(res.u[:, 0].min()),
        "max_torque_Nm": float(np.linalg.norm(res.u[:, 1:4], axis=1).max()),
        "final_speed_mps": float(np.linalg.norm(X[-1, 3:6])),
        "bound_max_path_acceleration_mps2": res.bound["max_acceleration"],
        "bound_holds": res.bound["holds"],
        "poles": [list(p) for p in res.law.poles],
        "integrator": res.scenario.simulation.integrator,
        "accuracy": res.scenario.simulation.accuracy,
        "steps": int(res.steps),
        "wall_time_s": float(res.wall_time_s),
    }


def write_path_outputs(res: PathRunResult, out_dir, plots=True):
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    X = res.state
    R = np.array([euler_to_rotation(p) for p in X[:, 6:9]]).reshape(-1, 9)
    data = np.column_stack([res.t, X[:, 0:6], R, X[:, 9:12], res.u, X[:, 6:9], res.u[:, 0],
                            res.zeta_dot, res.h])
    with open(out / "trajectory.csv", "w") as f:
        f.write(",".join(CSV_COLUMNS) + "\n")
        for row in data:
            f.write(",".join(f"{v:.10g}" for v in row) + "\n")
    summary = summarize_path(res)
    files = ["trajectory.csv", "summary.json"]
    if plots:
        files += [p.name for p in plot_path_run(out, res)]
    summary["files"] = files
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def plot_path_run(out_dir, res: PathRunResult):
    """Figures 3.4-3.5: 3D path, speed, roll/pitch/yaw, thrust (one PNG, 2x2)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401
    fig = Figure(figsize=(8.0, 6.0), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    X, t = res.state, res.t
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    C = res.law.path.points
    ax.plot(C[:, 0], C[:, 1], C[:, 2], color="tab:red", lw=0.8, ls="--", label="C")
    ax.plot(X[:, 0], X[:, 1], X[:, 2], color="tab:blue", lw=1.0, label="vehicle")
    ax.invert_yaxis()
    ax.invert_zaxis()   # z down: draw physically up
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.set_zlabel("x3 (down)")
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(2, 2, 2)
    ax2.plot(t, np.linalg.norm(X[:, 3:6], axis=1), color="tab:blue")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("speed (m/s)")
    ax3 = fig.add_subplot(2, 2, 3)
    for k, (nm, c) in enumerate((("roll", "tab:green"), ("pitch", "tab:blue"),
                                 ("yaw", "tab:red"))):
        ax3.plot(t, np.degrees(X[:, 6 + k]), color=c, label=nm)
    ax3.set_xlabel("time (s)")
    ax3.set_ylabel("angle (degrees)")
    ax3.legend(fontsize=7)
    ax4 = fig.add_subplot(2, 2, 4)
    ax4.plot(t, res.u[:, 0], color="tab:purple")
    ax4.set_xlabel("time (s)")
    ax4.set_ylabel("thrust zeta (N)")
    fig.suptitle(res.scenario.name)
    path = Path(out_dir) / "path_following.png"
    fig.savefig(path, dpi=120, format="png")
    return [path]


def bound_warning(sc: PathScenario):
    """Text of the Proposition 3.2.2 / Remark 3.2.1 warning, or None when it holds."""
    b = acceleration_bound(make_path(sc), sc.vehicle.gravity)
    if b["holds"]:
        return None
    return (f"warning: the sufficient condition of Proposition 3.2.2 / Remark 3.2.1 fails: "
            f"max over C of |dv/dt| on Gamma* = {b['max_acceleration']:.4g} m/s^2 >= g = "
            f"{b['gravity']:.4g} (max |alpha| = {b['K1']:.4g} m/s); the relative degree on "
            "Gamma* is not guaranteed")
