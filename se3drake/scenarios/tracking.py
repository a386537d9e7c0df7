"""Scenario files: dataclass schemas loaded with Drake's ``yaml_load_typed``.

A scenario names the vehicle, the initial condition, the target, and which
block fills each stage of Figure 4.1.  Each stage is one key holding a tagged
value, so swapping a block is editing one line::

    translational: !NestedSaturation {M1: [2, 2, 2], M2: [5, 5, 5]}
    translational: !SaturatedPD {kx: [1, 1, 1], kv: [2, 2, 2]}
    translational: !IntegralNestedSaturation {KI: [0.5, 0.5, 0.5], MI: [1, 1, 1]}
    tracker: !ModifiedTrace {integral: {KI: 100.0, MI: [1, 1, 1], c: 2.0}}

A key a file omits takes the default of its dataclass, stated in each docstring: the
vehicle of Table 5.1, upright (identity attitude) and at rest (zero velocity and
rate) at (1, 1, 1) m, the target at the origin, the thesis's blocks with the gains of
Table 5.2 and Section 5.4.1, the scenario named after the file (its stem) with an empty
description.  The *embedded default scenario*, run when no file is given
(``se3drake simulate`` without an argument, ``load_scenario(None)``), is the thesis's
Figure 5.2 case (:func:`figure_5_2`: vehicle initially upside down); no file inherits
its name, description or attitude.  Unknown keys and wrong types fail with the file
and the key named.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Tuple, Union

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from se3drake.blocks.control.attitude_extraction import QuaternionExtraction, RotationExtraction
from se3drake.blocks.control.attitude_stabilizer import ModifiedTrace, QuaternionPD
from se3drake.blocks.control.euler_attitude import EulerExtraction, EulerTracker
from se3drake.blocks.control.geometric_tracker import LeeGeometric
from se3drake.blocks.control.heading import ConstantHeading, LookAtPoint, YawReference  # noqa: F401 (tags in YAML)
from se3drake.blocks.control.integral_saturation import IntegralNestedSaturation
from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.blocks.control.saturated_pd import SaturatedPD
from se3drake.blocks.environment.com_offset import CentreOfMassOffset
from se3drake.blocks.environment.disturbances import RandomWrench, WrenchPulse
from se3drake.blocks.environment.drag import Drag
from se3drake.blocks.environment.wind import ConstantWind, DrydenWind, GustWind
from se3drake.blocks.estimation.complementary_filter import ComplementaryFilter, MeasuredState
from se3drake.blocks.estimation.sensors import SensorSuite
from se3drake.blocks.reference.analytic import Circle, FigureEight, Helix, Hover
from se3drake.blocks.reference.trajectory import check_thrust_margin
from se3drake.blocks.reference.waypoints import Waypoints
from se3drake.blocks.sample_and_hold import SampleAndHold
from se3drake.blocks.vehicle.actuator import CONTROL_NAMES
from se3drake.blocks.vehicle.coaxial_helicopter import CoaxialHelicopter
from se3drake.blocks.vehicle.quadrotor import Quadrotor
from se3drake.blocks.vehicle.satellite import Satellite
from se3drake.blocks.vehicle.underwater_vehicle import UnderwaterVehicle
from se3drake.blocks.vehicle.vehicle_plant import REPRESENTATIONS
from se3drake.core.errors import InputError
from se3drake.core.geometry import check_rotation, check_unit_quaternion, quat_to_rotation
from se3drake.core.limits import check_magnitude
from se3drake.scenarios.common import Simulation, Vehicle, _first_line, locate_schema_error
from se3drake.scenarios.kinds import is_empty_document, is_path_scenario_text, top_level_keys
from se3drake.scenarios.robustness import RobustnessSpec, parse_spec, split_robustness
from se3drake.scenarios.tune import parse_tune, split_tune
from se3drake.scenarios.validation import (
    BACKENDS,
    check_block,
    MAGNITUDE_UNITS,
    check_delay,
    check_events,
    check_inertia,
    check_numbers,
    check_positive,
    check_seed,
    check_simulation,
    check_yaml_document,
    duration_key,
    read_scenario_text,
)
from se3drake.scenarios.vehicles import (check_not_vehicle_file, expand_vehicle_text,
                                         reference_error)


#: the attitude of Figure 5.2's case 2 (upside down: R = diag(1, -1, -1)).
UPSIDE_DOWN = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]


@dataclass
class InitialCondition:
    """Initial state (Section 5.4).  ``attitude`` is a rotation matrix (rows);
    ``quaternion`` (scalar first), when given, sets the quaternion plant's sign.

    Defaults (a key the file omits): ``position`` (1, 1, 1) m (Section 5.4's x0),
    ``velocity`` 0, ``attitude`` the identity (upright), ``angular_velocity`` 0,
    ``quaternion`` none (the plant's from ``attitude``: eta >= 0), ``actuator_state``
    the actuator's hover equilibrium.  Figure 5.2's upside-down start is
    :data:`UPSIDE_DOWN`, given by its file (and by :func:`figure_5_2`), never a default."""
    position: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    attitude: list[list[float]] = field(
        default_factory=lambda: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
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
    difference, an offset in ``final_position_error_m`` (without integral action;
    ``translational: !IntegralNestedSaturation`` removes it up to its holding limit).

    ``drag``: the controller's drag model (its own coefficients, which may differ from
    the plant's ``drag``): the translational stage takes T_d's derivatives along the
    model with that drag, seeing the scenario's ``wind``, so Omega_d is exact when the
    model is right (at rest in a wind it is zero).  None: the model has no drag.
    """
    mass: Optional[float] = None
    inertia: Optional[list[list[float]]] = None
    gravity: Optional[float] = None
    #: the controller's drag model for the translational feed-forward (None: no drag).
    drag: Optional[Drag] = None

    #: run-time parameters of the compiled loop (:mod:`se3drake.core.parameters`).
    RUNTIME_FIELDS = ("mass", "inertia", "gravity")


@dataclass
class Scenario:
    """One closed loop of Figure 4.1 and how to run it.

    Defaults (a key the file omits): ``name`` the file's stem (``scenario`` for YAML text
    without a file), ``description`` empty, ``vehicle`` Table 5.1's (2 kg, J = 1.2416 I
    kg m^2, g = 9.81, rotation-matrix plant), ``initial`` upright and at rest at
    (1, 1, 1) m (:class:`InitialCondition`), ``target_position`` the origin,
    ``translational`` (5.1) with Table 5.2's gains, ``extraction`` rotation matrices
    with the heading (1, 0, 0), ``tracker`` (5.3) with Section 5.4.1's gains,
    ``simulation`` :class:`~se3drake.scenarios.common.Simulation`'s, and none of the
    optional blocks.  The embedded default scenario (no file) is :func:`figure_5_2`."""
    name: str = "scenario"
    description: str = ""
    vehicle: Vehicle = field(default_factory=Vehicle)
    initial: InitialCondition = field(default_factory=InitialCondition)
    target_position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    translational: Union[NestedSaturation, SaturatedPD, IntegralNestedSaturation] = field(
        default_factory=NestedSaturation)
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
    #: (rotors, wheels, fins, moving mass) with their allocation (se3drake.blocks.vehicle.actuator).
    actuator: Optional[Union[CoaxialHelicopter, Quadrotor, Satellite, UnderwaterVehicle]] = None
    #: a sample-and-hold delay on named command channels (Section 6.3's moving mass).
    sample_and_hold: Optional[SampleAndHold] = None
    #: None: regulate to ``target_position`` (hover, as in the thesis); otherwise a
    #: time-parameterised reference x_d(t) (:mod:`se3drake.blocks.reference.analytic`) the
    #: translational stage tracks (its tracking form), ``target_position`` unused.
    reference: Optional[Union[Hover, Waypoints, Circle, FigureEight, Helix]] = None
    #: the air's velocity (inertial frame) seen by ``drag`` (None: still air).
    wind: Optional[Union[ConstantWind, GustWind, DrydenWind]] = None
    #: rotor (induced) and quadratic body drag into the plant's disturbance (None: none).
    drag: Optional[Drag] = None
    #: the controller's model of mass, inertia and gravity (None: exact, the plant's).
    controller_model: Optional[ControllerModel] = None
    #: the mass centre off the thrust line: the body torque u1 r_cm x e3 the controller
    #: does not model (None: none; a tracker's ``integral`` removes its offset).
    com_offset: Optional[CentreOfMassOffset] = None

    #: run-time parameters of the compiled loop (:mod:`se3drake.core.parameters`; the
    #: other blocks' are their own classes').
    RUNTIME_FIELDS = ("target_position",)


class ScenarioError(InputError):
    """A scenario file that does not fit the schema, or whose values break a condition."""


#: the embedded default scenario's name and description (:func:`figure_5_2`).
FIGURE_5_2_NAME = "fig5_2_rotation_upside_down"
FIGURE_5_2_DESCRIPTION = ("Thesis Figure 5.2: rotation-matrix loop, case 2 (vehicle initially "
                          "upside down, desired heading (1, 0, 0)).")


def figure_5_2() -> Scenario:
    """The embedded default scenario: the thesis's Figure 5.2 case (rotation matrices,
    vehicle initially upside down, Tables 5.1-5.2, gains of Section 5.4.1), what
    ``se3drake simulate`` runs without a file; the scenario of
    ``diagrams/thesis/fig5_2_rotation_upside_down.yaml`` (``tests/test_scenarios.py``).
    The schema's defaults differ from it only in the name, the description and the
    attitude (upright)."""
    sc = Scenario(name=FIGURE_5_2_NAME, description=FIGURE_5_2_DESCRIPTION)
    sc.initial.attitude = [list(row) for row in UPSIDE_DOWN]
    return sc


def _name_from_file(sc: Scenario, text: str, path):
    """A file without a ``name:`` key is named after its stem."""
    if path is not None and "name" not in top_level_keys(text):
        sc.name = Path(path).stem
    return sc


def load_scenario(path=None, *, data=None) -> Scenario:
    """Load a scenario from a YAML file (or a YAML string ``data``); None gives the
    embedded default, :func:`figure_5_2`.  A key the text omits takes the schema's
    default (:class:`Scenario`: upright, at rest, named after the file).

    Raises:
        ScenarioError: naming the file and the offending key or value (a vehicle file
            is refused: it is not a scenario).
    """
    if path is None and data is None:
        return figure_5_2()
    where = str(path) if path is not None else "<yaml string>"
    try:
        if path is not None:
            check_not_vehicle_file(path)
        text = read_scenario_text(path) if path is not None else data
        if path is None:
            check_yaml_document(text, where)
    except InputError as e:
        raise ScenarioError(str(e)) from e
    if "robustness" in top_level_keys(text):      # block or flow style
        # the parameter ranges of `se3drake robustness` (se3drake.studies.robustness): checked
        # here, used only by that verb
        text, snippet = split_robustness(text, where)
        try:
            parse_spec(snippet, where).check()
        except InputError as e:      # parse_spec's message names the file already
            msg = str(e)
            raise ScenarioError(msg if msg.startswith(f"{where}: ") else f"{where}: {msg}") \
                from e
    if "tune" in top_level_keys(text):      # what `se3drake tune` minimises: checked here
        text, snippet = split_tune(text, where)
        try:
            parse_tune(snippet, where)
        except InputError as e:
            msg = str(e)
            raise ScenarioError(msg if msg.startswith(f"{where}: ") else f"{where}: {msg}") \
                from e
    if is_empty_document(text):
        # nothing left but the side blocks cut above: every key takes its default
        text = "{}\n"
    try:      # ``vehicle: crazyflie`` (a vehicle file of diagrams/vehicles) expanded
        text = expand_vehicle_text(text, Path(path).parent if path is not None else None,
                                   include_drag=True)
    except ValueError as e:
        raise ScenarioError(f"{where}: {reference_error('vehicle', e)}") from e
    if is_path_scenario_text(text):
        raise ScenarioError(f"{where}: is a path-following scenario (it has a top-level "
                            "'path:' key); this command takes a position-loop scenario "
                            "(path-following files are run by 'se3drake simulate' and shown by 'se3drake show-scenario')")
    try:
        sc = yaml_load_typed(schema=Scenario, data=text, defaults=Scenario())
    except Exception as e:  # noqa: BLE001 - yaml_load_typed raises RuntimeError/ValueError
        located = locate_schema_error(text, Scenario, extra_keys=("robustness", "tune"))
        raise ScenarioError(f"{where}: {located or _first_line(e)}") from e
    _name_from_file(sc, text, path)
    try:
        validate(sc)
    except ValueError as e:
        raise ScenarioError(f"{where}: {e}") from e
    return sc


def dump_scenario(sc: Scenario) -> str:
    """The YAML text of a scenario (round-trips through :func:`load_scenario`)."""
    return yaml_dump_typed(sc)


def validate(sc: Scenario, duration=None):
    """Check a scenario's values (gains against the theorems' conditions, rotations,
    physically possible parameters, run settings) before anything is built.

    ``duration`` is a ``--duration`` override.  Raises InputError (a ValueError)
    naming the key path and the value."""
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
    check_block(sc.translational, "translational", v.gravity)
    check_block(sc.extraction, "extraction")
    check_block(sc.tracker, "tracker")
    if getattr(sc.tracker, "integral", None) is not None:
        K, KOmega = sc.tracker.linear_gains()
        J = np.asarray(controller_value(sc, "inertia"), dtype=float)
        try:
            sc.tracker.integral.check_linear(type(sc.tracker).__name__, J, K, KOmega,
                                             sc.tracker.error_gain())
        except ValueError as e:
            raise InputError(f"tracker (!{type(sc.tracker).__name__}) with the controller's "
                             f"inertia: {e}") from e
    if sc.com_offset is not None:
        check_block(sc.com_offset, "com_offset")
    if sc.extraction.representation != sc.tracker.representation:
        raise InputError(f"extraction ({type(sc.extraction).__name__}) and tracker "
                         f"({type(sc.tracker).__name__}) work on different attitude "
                         "representations")
    if sc.tracker.representation == "quaternion" and v.representation != "quaternion":
        raise InputError("a quaternion tracker needs vehicle.representation: quaternion")
    if sc.reference is not None:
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
    try:
        hover_attitude(sc)
    except ValueError as e:
        point = "target_position" if sc.reference is None else "the reference at t = 0"
        raise InputError(f"extraction (!{type(sc.extraction).__name__}): {e} (the hover "
                         f"point: {point})") from e
    for key in ("wind", "drag"):
        if getattr(sc, key) is not None:
            check_block(getattr(sc, key), key)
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
        if cm.drag is not None:
            check_block(cm.drag, "controller_model.drag")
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
        names = (sc.actuator.command_names if getattr(sc, "actuator", None) is not None
                 else CONTROL_NAMES)
        sc.sample_and_hold.check(names)
        h = sc.sample_and_hold
        check_events(h.period, T, "sample_and_hold.period", delay=h.delay)
        check_delay(h.delay, T, "sample_and_hold.delay", duration_key(duration))
    s = sc.simulation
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


def model_offset(sc) -> Tuple[float, np.ndarray]:
    """(rho, delta) at hover: the controller's mass over the vehicle's, and the constant
    acceleration (controller's units) its model of mass and gravity misses,
    ``delta = (m g / m_c - g_c) e3``; (1, 0) for an exact model (or an object without a
    ``controller_model``)."""
    cm = getattr(sc, "controller_model", None)
    if cm is None or (cm.mass is None and cm.gravity is None):
        return 1.0, np.zeros(3)
    m, g = float(sc.vehicle.mass), float(sc.vehicle.gravity)
    mc, gc = (float(controller_value(sc, k)) for k in ("mass", "gravity"))
    return mc / m, np.array([0.0, 0.0, m * g / mc - gc])


def hover_torque_offset(sc) -> np.ndarray:
    """The constant body torque (N m) at hover the controller does not model: a
    ``com_offset``'s ``m g r_cm x e3`` (the vehicle's m and g), zeros without one."""
    off = getattr(sc, "com_offset", None)
    if off is None:
        return np.zeros(3)
    return off.hover_torque(sc.vehicle.mass, sc.vehicle.gravity)


def unheld_torque_offset(sc) -> Optional[str]:
    """Why hover at the target is not an equilibrium because of ``com_offset`` (no
    tracker integral, or one that cannot hold the torque), or None."""
    if getattr(sc, "com_offset", None) is None:
        return None
    integral = getattr(sc.tracker, "integral", None)
    if integral is None:
        return ("the mass centre is off the thrust line (com_offset): hover at the target "
                "is not an equilibrium without the tracker's integral (the loop settles "
                "with an attitude offset)")
    try:
        integral.check(type(sc.tracker).__name__).equilibrium_integral(hover_torque_offset(sc))
    except ValueError as e:
        return f"com_offset: {e}"
    return None


def load_robustness(path=None, *, data=None) -> Tuple[Scenario, RobustnessSpec]:
    """(scenario, spec) of a scenario file with an optional ``robustness:`` key
    (or of the YAML text ``data``); the spec is checked on its own (the checks
    against the scenario come with :meth:`RobustnessSpec.check`)."""
    where = str(path) if path is not None else "<yaml string>"
    text = read_scenario_text(path) if path is not None else data
    rest, snippet = split_robustness(text, where)
    spec = parse_spec(snippet, where)
    try:
        spec.check()
    except InputError as e:
        raise InputError(f"{where}: {e}") from e
    if snippet is None and path is not None:
        return load_scenario(path), spec
    try:
        rest = expand_vehicle_text(rest, Path(path).parent if path is not None else None,
                                   include_drag=True)
    except ValueError as e:
        raise ScenarioError(f"{where}: {reference_error('vehicle', e)}") from e
    try:
        sc = load_scenario(data=rest)
    except ScenarioError as e:
        raise ScenarioError(str(e).replace("<yaml string>", where, 1)) from e
    return _name_from_file(sc, rest, path), spec


def target_function(scenario: Scenario):
    """``x_d(t)``: the reference's position (float t), or the constant target."""
    if scenario.reference is None:
        xbar = np.asarray(scenario.target_position, dtype=float)
        return lambda t: xbar
    law = scenario.reference.check()
    return lambda t: np.asarray(law.jet(float(t))[0:3], dtype=float)


def reference_positions(scenario: Scenario, t) -> np.ndarray:
    """x_d at the times ``t`` (N, 3) (the target repeated without a reference)."""
    f = target_function(scenario)
    return np.array([f(tk) for tk in np.asarray(t)]).reshape(-1, 3)


def hover_attitude(scenario: Scenario):
    """The attitude at the hover point: R(-m g e3, xbar) of the scenario's extraction
    (xbar: a hover reference's position when there is one)."""
    ex = scenario.extraction.check()
    return ex.hover_attitude(target_function(scenario)(0.0))
