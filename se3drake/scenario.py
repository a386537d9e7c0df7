"""Scenario files: dataclass schemas loaded with Drake's ``yaml_load_typed``.

A scenario names the vehicle, the initial condition, the target, and which
block fills each stage of Figure 4.1.  Each stage is one key holding a tagged
value, so swapping a block is editing one line::

    translational: !NestedSaturation {M1: [2, 2, 2], M2: [5, 5, 5]}
    translational: !SaturatedPD {kx: [1, 1, 1], kv: [2, 2, 2]}

The defaults of :class:`Scenario` are the embedded default scenario: the
thesis's Figure 5.2 case (rotation matrices, vehicle initially upside down,
Tables 5.1-5.2, gains of Section 5.4.1).  Unknown keys and wrong types fail
with the file and the key named.
"""


import copy
import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from .attitude_extraction import QuaternionExtraction, RotationExtraction
from .attitude_stabilizer import ModifiedTrace, QuaternionPD
from .coaxial_helicopter import CoaxialHelicopter
from .quadrotor import Quadrotor
from .satellite import Satellite
from .underwater_vehicle import UnderwaterVehicle
from .quadrotor import Quadrotor
from .satellite import Satellite
from .underwater_vehicle import UnderwaterVehicle
from .complementary_filter import ComplementaryFilter, MeasuredState
from .euler_attitude import EulerExtraction, EulerTracker
from .disturbances import RandomWrench, WrenchPulse
from .sample_and_hold import SampleAndHold
from .sensors import SensorSuite
from .geometric_tracker import LeeGeometric
from .errors import InputError
from .geometry import STANDARD_GRAVITY
from .heading import ConstantHeading, LookAtPoint, YawReference  # noqa: F401 (tags in YAML)
from .reference import Circle, FigureEight, Helix, Hover, Waypoints
from .wind import ConstantWind, DrydenWind, GustWind
from .drag import Drag
from .nested_saturation import NestedSaturation
from .saturated_pd import SaturatedPD

_J_TABLE_5_1 = [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], [0.0, 0.0, 1.2416]]


@dataclass
class Vehicle:
    """Physical parameters (Table 5.1) and the plant's attitude representation."""
    mass: float = 2.0
    inertia: list[list[float]] = field(default_factory=lambda: copy.deepcopy(_J_TABLE_5_1))
    gravity: float = STANDARD_GRAVITY
    #: rotation_matrix | quaternion | euler
    representation: str = "rotation_matrix"


@dataclass
class InitialCondition:
    """Initial state (Section 5.4).  ``attitude`` is a rotation matrix (rows);
    ``quaternion`` (scalar first), when given, sets the quaternion plant's sign."""
    position: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    attitude: list[list[float]] = field(
        default_factory=lambda: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    quaternion: Optional[list[float]] = None
    angular_velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    #: actuator states (rotor speeds, ...) in the order of the actuator's
    #: ``state_names``; None: the actuator's equilibrium at hover.
    actuator_state: Optional[list[float]] = None


@dataclass
class ControllerModel:
    """What the controller believes the vehicle is, when it differs from the plant
    (model mismatch; None keeps the plant's value).

    The translational stage uses ``mass`` and ``gravity`` in T_d (5.1) and its jet; the
    tracker uses ``inertia`` in (4.6)/(4.8); the allocation and the actuator keep the
    physical vehicle.  With a wrong mass the hover thrust is wrong, ``m_c g`` instead of
    ``m g``; the saturated feedback then settles where its position term supplies the
    difference, an offset in ``final_position_error_m`` (no integral action).
    """
    mass: Optional[float] = None
    inertia: Optional[list[list[float]]] = None
    gravity: Optional[float] = None


@dataclass
class Simulation:
    """Integration settings.

    Attributes:
        duration: simulated time (s).
        integrator: a Drake integrator scheme name (``runge_kutta3``, ``runge_kutta5``, ...).
        accuracy: the error-controlled integrator's target accuracy.
        max_step: largest step (s).
        log_period: logging period (s); 0 logs every integrator step.
        backend: ``compiled`` (the continuous part of the loop generated as one
            compiled block, :mod:`se3drake.compiled`) or ``diagram`` (every block a
            Python LeafSystem); the same steps and results to round-off.
        max_wall_time, max_steps, max_log_memory, divergence_factor, stop_on_divergence,
            target_tolerance: when a run stops early and what counts as reaching
            the target (:mod:`se3drake.watch`).
    """
    duration: float = 20.0
    integrator: str = "runge_kutta3"
    accuracy: float = 1e-4
    max_step: float = 0.1
    log_period: float = 0.0
    backend: str = "compiled"
    #: wall-clock budget (s): a run past it stops with ``"status": "stopped"``.
    max_wall_time: float = 3600.0
    #: integrator step budget (None: none).
    max_steps: Optional[int] = None
    #: bytes the run's logs may hold (None: the ceiling SE3DRAKE_MAX_LOG_MEMORY,
    #: 128 MiB); past it the run stops with ``"status": "stopped"``.
    max_log_memory: Optional[float] = None
    #: a position error past ``divergence_factor * max(initial distance, 1 m)``
    #: is divergence: the run stops with ``"status": "diverged"``...
    divergence_factor: float = 100.0
    #: ... unless this is false (then the summary only flags it).
    stop_on_divergence: bool = True
    #: ``reached_target`` in the summary: final position error below this (m).
    target_tolerance: float = 0.05


@dataclass
class Scenario:
    """One closed loop of Figure 4.1 and how to run it (defaults: Figure 5.2's case)."""
    name: str = "fig5_2_rotation_upside_down"
    description: str = ("Thesis Figure 5.2: rotation-matrix loop, case 2 (vehicle initially "
                        "upside down, desired heading (1, 0, 0)).")
    vehicle: Vehicle = field(default_factory=Vehicle)
    initial: InitialCondition = field(default_factory=InitialCondition)
    target_position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    translational: Union[NestedSaturation, SaturatedPD] = field(default_factory=NestedSaturation)
    extraction: Union[RotationExtraction, QuaternionExtraction, EulerExtraction] = field(
        default_factory=lambda: RotationExtraction(ConstantHeading([1.0, 0.0, 0.0])))
    tracker: Union[ModifiedTrace, QuaternionPD, LeeGeometric, EulerTracker] = field(
        default_factory=ModifiedTrace)
    simulation: Simulation = field(default_factory=Simulation)
    #: Section 5.4: bounded random force/torque into the plant (None: no disturbance).
    disturbance: Optional[Union[RandomWrench, WrenchPulse]] = None
    #: attitude sensor and rate gyro (used only with an estimator; None: exact).
    sensors: Optional[SensorSuite] = None
    #: None: the stages read the true state; !MeasuredState: the raw measurements;
    #: !ComplementaryFilter: the filter (4.9), the loop of Theorem 4.4.1.
    estimator: Optional[Union[ComplementaryFilter, MeasuredState]] = None
    #: None: the tracker's u drives the plant; otherwise the physical actuators
    #: (rotors, wheels, fins, moving mass) with their allocation (se3drake.actuator).
    actuator: Optional[Union[CoaxialHelicopter, Quadrotor, Satellite, UnderwaterVehicle]] = None
    #: a sample-and-hold delay on named command channels (Section 6.3's moving mass).
    sample_and_hold: Optional[SampleAndHold] = None
    #: None: regulate to ``target_position`` (hover, as in the thesis); otherwise a
    #: time-parameterised reference x_d(t) (:mod:`se3drake.reference`) the
    #: translational stage tracks (its tracking form), ``target_position`` unused.
    reference: Optional[Union[Hover, Waypoints, Circle, FigureEight, Helix]] = None
    #: the air's velocity (inertial frame) seen by ``drag`` (None: still air).
    wind: Optional[Union[ConstantWind, GustWind, DrydenWind]] = None
    #: rotor (induced) and quadratic body drag into the plant's disturbance (None: none).
    drag: Optional[Drag] = None
    #: the controller's model of mass, inertia and gravity (None: exact, the plant's).
    controller_model: Optional[ControllerModel] = None


class ScenarioError(InputError):
    """A scenario file that does not fit the schema, or whose values break a condition."""


def load_scenario(path=None, *, data=None) -> Scenario:
    """Load a scenario from a YAML file (or a YAML string ``data``); None gives the default.

    Raises:
        ScenarioError: naming the file and the offending key or value.
    """
    if path is None and data is None:
        return Scenario()
    where = str(path) if path is not None else "<yaml string>"
    from .validation import check_yaml_document, read_scenario_text
    try:
        text = read_scenario_text(path) if path is not None else data
        if path is None:
            check_yaml_document(text, where)
    except InputError as e:
        raise ScenarioError(str(e)) from e
    from .kinds import top_level_keys
    if "robustness" in top_level_keys(text):      # block or flow style
        # the parameter ranges of `se3drake robustness` (se3drake.robustness): checked
        # here, used only by that verb
        from .robustness import parse_spec, split_robustness
        text, snippet = split_robustness(text, where)
        try:
            parse_spec(snippet, where).check()
        except InputError as e:
            raise ScenarioError(f"{where}: {e}") from e
    from .vehicles import expand_vehicle_text
    try:      # ``vehicle: crazyflie`` (a vehicle file of diagrams/vehicles) expanded
        text = expand_vehicle_text(text, Path(path).parent if path is not None else None,
                                   include_drag=True)
    except ValueError as e:
        raise ScenarioError(f"{where}: vehicle: {e}") from e
    from .path_scenario import is_path_scenario_text
    if is_path_scenario_text(text):
        raise ScenarioError(f"{where}: is a path-following scenario (it has a top-level "
                            "'path:' key); this command takes a position-loop scenario "
                            "(path-following files are run by 'se3drake simulate' and shown by 'se3drake show-scenario')")
    try:
        sc = yaml_load_typed(schema=Scenario, data=text, defaults=Scenario())
    except Exception as e:  # noqa: BLE001 - yaml_load_typed raises RuntimeError/ValueError
        located = locate_schema_error(text, Scenario)
        raise ScenarioError(f"{where}: {located or _first_line(e)}") from e
    try:
        validate(sc)
    except ValueError as e:
        raise ScenarioError(f"{where}: {e}") from e
    return sc


def _first_line(e):
    lines = [ln for ln in str(e).splitlines() if ln.strip()]
    return lines[0] if lines else type(e).__name__


class _TagLoader(yaml.SafeLoader):
    """A YAML loader that keeps ``!Tag`` mappings as dicts with a ``__tag__`` key."""


class _TaggedValue(dict):
    """A ``!Tag`` value of :class:`_TagLoader`: a dict with a ``__tag__`` key, and the
    tag's line in the file (``line``, 1-based) for the unknown-tag message."""
    line = None


def _construct_tagged(loader, suffix, node):
    value = loader.construct_mapping(node, deep=True) if isinstance(node, yaml.MappingNode) \
        else {}
    value = _TaggedValue(value)
    value["__tag__"] = suffix
    value.line = node.start_mark.line + 1
    return value


def _unknown_tag(value, path, known=(), mapping=False):
    """The message for a ``!tag`` the schema has no block of at ``path``."""
    line = getattr(value, "line", None)
    at = f"at {path or 'the top level'}" + (f" (line {line})" if line else "")
    here = (", ".join("!" + n for n in known) if known else
            f"none (write the {'mapping' if mapping else 'value'} itself, without a tag)")
    return f"unknown tag !{value['__tag__']} {at}; known tags here: {here}"


_TagLoader.add_multi_constructor("!", _construct_tagged)


def _type_problem(value, schema, path):
    """A message for the first place where ``value`` does not fit ``schema``, or None."""
    origin = typing.get_origin(schema)
    args = typing.get_args(schema)
    if origin is Union:
        if type(None) in args and value is None:
            return None
        classes = [a for a in args if a is not type(None)]
        if len(classes) == 1:
            return _type_problem(value, classes[0], path)
        names = [c.__name__ for c in classes]
        tag = value.get("__tag__") if isinstance(value, dict) else None
        if tag is None:
            return _type_problem(value, classes[0], path)
        if tag not in names:
            return _unknown_tag(value, path, names)
        body = {k: v for k, v in value.items() if k != "__tag__"}      # the chosen block
        return _type_problem(body, classes[names.index(tag)], path)
    if isinstance(value, dict) and "__tag__" in value:      # a tag where no block is chosen
        return _unknown_tag(value, path, mapping=dataclasses.is_dataclass(schema))
    if origin is list:
        if not isinstance(value, list):
            return f"{path}: expected a list, got {value!r}"
        for i, item in enumerate(value):
            why = _type_problem(item, args[0], f"{path}[{i}]")
            if why:
                return why
        return None
    if dataclasses.is_dataclass(schema):
        if not isinstance(value, dict):
            return f"{path}: expected a mapping of {schema.__name__} fields, got {value!r}"
        hints = typing.get_type_hints(schema)
        known = [f.name for f in dataclasses.fields(schema)]
        for key, item in value.items():
            if key == "__tag__":
                continue
            sub = f"{path}.{key}" if path else key
            if key not in known:
                return (f"{sub}: unknown key for {schema.__name__} "
                        f"(known keys: {', '.join(known)})")
            why = _type_problem(item, hints[key], sub)
            if why:
                return why
        return None
    if schema is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{path}: expected a number, got {value!r}"
        return None
    if schema is str:
        if not isinstance(value, str):
            return f"{path}: expected a string, got {value!r}"
        return None
    return None


def locate_schema_error(text, schema):
    """Name the key where a YAML text fails its schema (None if not found)."""
    try:
        doc = yaml.load(text, Loader=_TagLoader)
    except yaml.YAMLError as e:
        return f"not valid YAML: {e}"
    if doc is None:
        return None
    return _type_problem(doc, schema, "")


def dump_scenario(sc: Scenario) -> str:
    """The YAML text of a scenario (round-trips through :func:`load_scenario`)."""
    return yaml_dump_typed(sc)


def validate(sc: Scenario, duration=None):
    """Check a scenario's values (gains against the theorems' conditions, rotations,
    physically possible parameters, run settings) before anything is built.

    ``duration`` is a ``--duration`` override.  Raises InputError (a ValueError)
    naming the key path and the value."""
    from .vehicle_plant import REPRESENTATIONS
    from .geometry import check_rotation, check_unit_quaternion
    from .validation import (MAGNITUDE_UNITS, check_delay, check_events, check_inertia,
                             check_magnitude, check_numbers, check_positive, check_seed,
                             check_simulation, duration_key)
    check_numbers(sc)
    v = sc.vehicle
    if v.representation not in REPRESENTATIONS:
        raise InputError(f"vehicle.representation must be one of {REPRESENTATIONS}, got "
                         f"{v.representation!r}")
    check_positive(v.mass, "vehicle.mass")
    check_positive(v.gravity, "vehicle.gravity")
    check_inertia(v.inertia, "vehicle.inertia")
    check_rotation(sc.initial.attitude, "initial.attitude")
    if sc.initial.quaternion is not None:
        q = check_unit_quaternion(sc.initial.quaternion, "initial.quaternion")
        from .geometry import quat_to_rotation
        if np.linalg.norm(quat_to_rotation(q) - np.asarray(sc.initial.attitude)) > 1e-6:
            raise InputError("initial.quaternion and initial.attitude describe different "
                             "rotations")
        if v.representation != "quaternion":
            raise InputError("initial.quaternion is given but vehicle.representation is "
                             f"{v.representation!r}")
    for key in ("position", "velocity", "angular_velocity"):
        a = np.asarray(getattr(sc.initial, key), dtype=float)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise InputError(f"initial.{key} must be 3 finite numbers, got {a.tolist()}")
        check_magnitude(a, f"initial.{key}", MAGNITUDE_UNITS[key])
    xbar = np.asarray(sc.target_position, dtype=float)
    if xbar.shape != (3,):
        raise InputError(f"target_position must be 3 numbers, got {sc.target_position}")
    check_magnitude(xbar, "target_position")
    T = check_simulation(sc.simulation, duration=duration)
    for key, law, arg in (("translational", sc.translational, (v.gravity,)),
                          ("extraction", sc.extraction, ()), ("tracker", sc.tracker, ())):
        try:
            law.check(*arg)
        except InputError:
            raise
        except ValueError as e:
            raise InputError(f"{key} (!{type(law).__name__}): {e}") from e
    if sc.extraction.representation != sc.tracker.representation:
        raise InputError(f"extraction ({type(sc.extraction).__name__}) and tracker "
                         f"({type(sc.tracker).__name__}) work on different attitude "
                         "representations")
    if sc.tracker.representation == "quaternion" and v.representation != "quaternion":
        raise InputError("a quaternion tracker needs vehicle.representation: quaternion")
    if sc.reference is not None:
        from .reference import check_thrust_margin
        tag = f"reference (!{type(sc.reference).__name__})"
        try:
            sc.reference.check()
        except ValueError as e:
            raise InputError(f"{tag}: {e}") from e
        with np.errstate(all="ignore"):      # an overflow is the value refused here
            check_magnitude(np.asarray(sc.reference.jet(0.0)[0:3], dtype=float),
                            f"{tag} position x_d(0)")
        try:
            check_thrust_margin(sc.reference, sc.translational, v.gravity)
        except ValueError as e:
            raise InputError(f"{tag} against translational "
                             f"(!{type(sc.translational).__name__}): {e}") from e
    if getattr(getattr(sc.extraction, "heading", None), "uses_yaw_reference", False) \
            and sc.reference is None:
        raise InputError("extraction.heading is !YawReference but the scenario has no "
                         "reference: give 'reference:' (its yaw is the heading) or use "
                         "!ConstantHeading")
    from .simulate import hover_attitude      # the heading at the hover point is defined
    try:
        hover_attitude(sc)
    except ValueError as e:
        point = "target_position" if sc.reference is None else "the reference at t = 0"
        raise InputError(f"extraction (!{type(sc.extraction).__name__}): {e} (the hover "
                         f"point: {point})") from e
    for key in ("wind", "drag"):
        block = getattr(sc, key)
        if block is not None:
            try:
                block.check()
            except InputError:
                raise
            except ValueError as e:
                raise InputError(f"{key} (!{type(block).__name__}): {e}") from e
    if sc.wind is not None:
        if sc.drag is None:
            raise InputError("wind is given but there is no drag: the air's velocity acts "
                             "on the vehicle only through drag, so the wind would be "
                             "ignored; add 'drag: {rotor_drag: [...]}' (or a vehicle file "
                             "with one) or remove wind")
        if hasattr(sc.wind, "seed"):
            check_seed(sc.wind.seed, "wind.seed")
        if hasattr(sc.wind, "period"):
            check_events(sc.wind.period, T, "wind.period")
    cm = sc.controller_model
    if cm is not None:
        if cm.mass is not None:
            check_positive(cm.mass, "controller_model.mass")
        if cm.gravity is not None:
            check_positive(cm.gravity, "controller_model.gravity")
        if cm.inertia is not None:
            check_inertia(cm.inertia, "controller_model.inertia")
        if cm.gravity is not None or cm.mass is not None:
            try:
                sc.translational.check(controller_value(sc, "gravity"))
            except ValueError as e:
                raise InputError(f"translational (!{type(sc.translational).__name__}) with "
                                 f"controller_model.gravity: {e}") from e
    if sc.disturbance is not None:
        sc.disturbance.check()
        if hasattr(sc.disturbance, "seed"):
            check_seed(sc.disturbance.seed, "disturbance.seed")
        if hasattr(sc.disturbance, "period"):
            check_events(sc.disturbance.period, T, "disturbance.period")
    if sc.sensors is not None:
        if sc.estimator is None:
            raise InputError("sensors is given but there is no estimator: the stages read "
                             "the true state, so the sensors would be ignored; add "
                             "'estimator: !MeasuredState {}' or '!ComplementaryFilter {...}', "
                             "or remove sensors")
        sc.sensors.check()
        check_seed(sc.sensors.seed, "sensors.seed")
        check_events(sc.sensors.period, T, "sensors.period")
    if sc.actuator is not None:
        sc.actuator.check()
        total = getattr(sc.actuator, "total_mass", None)
        if total is not None and abs(total - v.mass) > 1e-9 * max(1.0, v.mass):
            raise InputError(
                f"vehicle.mass = {v.mass:g} kg but the actuator "
                f"(!{type(sc.actuator).__name__}) has body_mass + moving_mass = "
                f"{sc.actuator.body_mass:g} + {sc.actuator.moving_mass:g} = {total:g} kg; "
                "the vehicle's mass is their sum")
        a0 = sc.initial.actuator_state
        if a0 is not None and len(a0) != len(sc.actuator.state_names):
            raise InputError(f"initial.actuator_state must have {len(sc.actuator.state_names)} "
                             f"entries ({', '.join(sc.actuator.state_names)}), got {len(a0)}")
    elif sc.initial.actuator_state is not None:
        raise InputError("initial.actuator_state is given but the scenario has no actuator")
    if sc.estimator is not None:
        if sc.tracker.representation == "quaternion":
            raise InputError("estimator: (R_hat, Omega_hat) feed a rotation-matrix tracker; "
                             f"{type(sc.tracker).__name__} works on quaternions")
        if isinstance(sc.estimator, ComplementaryFilter):
            sc.estimator.check()
    if sc.sample_and_hold is not None:
        from .actuator import CONTROL_NAMES
        names = (sc.actuator.command_names if getattr(sc, "actuator", None) is not None
                 else CONTROL_NAMES)
        sc.sample_and_hold.check(names)
        h = sc.sample_and_hold
        check_events(h.period, T, "sample_and_hold.period", delay=h.delay)
        check_delay(h.delay, T, "sample_and_hold.delay", duration_key(duration))
    s = sc.simulation
    from .compiled import BACKENDS
    if s.backend not in BACKENDS:
        raise InputError(f"simulation.backend must be one of {', '.join(BACKENDS)}, got "
                         f"{s.backend!r}")
    return sc


def controller_value(sc: Scenario, name: str):
    """The controller's ``mass``, ``inertia`` or ``gravity``: ``controller_model``'s when
    given, else the vehicle's (exact)."""
    cm = sc.controller_model
    value = None if cm is None else getattr(cm, name)
    return getattr(sc.vehicle, name) if value is None else value
