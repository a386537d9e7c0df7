"""Compose the closed loop of Figure 4.1 as a Drake Diagram.

::

    plant --translational_state--> TranslationalController --tx_jet--> AttitudeExtractor
      |   --rotational_state----->        (stage 1)                      (stage 2a)
      |                                                                       |
      |<--control-- AttitudeTracker <--attitude_reference---------------------+
      |   --attitude_state-->  (stage 2b)

Each stage is one argument of :func:`build_position_loop`; swapping a stage is
replacing that argument (a LeafSystem, or a law object that is wrapped for you).

``translational_state`` (x, v), the first six numbers of the plant's native state,
is cut from its ``state`` port by a Drake ``Demultiplexer`` (named ``state_split``):
the same numbers as the plant's port of that name without a Python callback per
evaluation.  The attitude signals (``rotational_state``, ``quaternion_state``) are
the plant's own output ports, which report the attitude as the plant defines it.

**Thrust law.**  The translational stage takes the derivatives of T_d along the
closed loop, whose acceleration depends on the thrust the tracker applies
(``u1 = |T_d|`` for (4.6)/(4.8), ``-T_d . R e3`` for Lee et al.'s tracker).  The
tracker declares it (``thrust_law``, :mod:`se3drake.blocks.control.attitude_stabilizer`); a
translational stage given as a law is built with the tracker's, and one given as a
system must carry the same ``thrust_law`` (a ValueError says so otherwise: the loop
is not silently altered; a custom system without the attribute is not checked).

**Reference.**  ``reference``: a system with the output ``reference`` (18: x_d and its
derivatives up to the snap, then psi_d, dpsi_d, d2psi_d), added as ``reference``,
wired to the translational stage's ``reference`` input (its tracking form) and, when
the extraction's heading is a :class:`~se3drake.blocks.control.heading.YawReference`, its last three
numbers (a Drake ``Demultiplexer``, ``reference_split``) to the extraction's
``heading_reference`` input.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Dict, Optional

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, LogVectorOutput

from se3drake.blocks.control.attitude_stabilizer import thrust_law_of
from se3drake.blocks.control.systems import (
    REFERENCE_SIGNAL_SIZE,
    AttitudeExtractor,
    AttitudeTracker,
    TranslationalController,
    tracker_parameters,
    translational_parameters,
)
from se3drake.blocks.environment.com_offset import add_com_offset
from se3drake.blocks.environment.disturbances import add_disturbance
from se3drake.blocks.environment.drag import add_drag, drag_parameters
from se3drake.blocks.environment.wind import add_wind, wind_parameters
from se3drake.blocks.estimation.complementary_filter import (
    ComplementaryFilter,
    ComplementaryFilterSystem,
    MeasuredState,
)
from se3drake.blocks.estimation.sensors import add_sensors, seed_random_sources, sensor_parameters
from se3drake.blocks.sample_and_hold import add_channel_delay
from se3drake.blocks.vehicle.actuator import (
    CONTROL_NAMES,
    Allocation,
    VehicleSignals,
    add_wrench_sum,
    connect_actuator,
    hover_control,
)
from se3drake.blocks.vehicle.vehicle_plant import plant_parameters


@dataclass
class PositionLoop:
    """A built closed loop: the diagram and handles to its parts.

    Attributes:
        diagram: the Drake Diagram.
        plant, translational, extraction, tracker: the subsystems (named
            ``plant``, ``translational``, ``extraction``, ``tracker``).
        loggers: ``state`` (native plant state) and ``control`` VectorLogSinks, if logged.
    """
    diagram: Any
    plant: Any
    translational: Any
    extraction: Any
    tracker: Any
    loggers: Dict[str, Any] = field(default_factory=dict)
    #: the estimator block (None: the stages read the true state).
    estimator: Any = None
    #: (RandomSource, seed) pairs of the noise and disturbance sources.
    random_sources: list = field(default_factory=list)
    #: the Actuator and Allocation blocks (None without an actuator).
    actuator: Any = None
    allocation: Any = None
    #: the SampleAndHoldDelay block (None without one).
    sample_and_hold: Any = None
    #: the reference source (None: regulation to the target position).
    reference: Any = None

    def seed_random_sources(self, root_context):
        """Give every noise/disturbance source its explicit seed (reproducible runs)."""
        seed_random_sources(self.random_sources, root_context)

    def subsystem_context(self, system, root_context):
        return system.GetMyContextFromRoot(root_context)


def _wrap(stage, kind, plant, target_position, target_input=False, thrust_law=None,
          reference_input=False):
    """A LeafSystem for a stage given as a system or as a law."""
    if hasattr(stage, "get_input_port"):
        return stage
    if kind == "translational":
        return TranslationalController(stage, plant.mass, plant.gravity, target_position,
                                       target_input=target_input, thrust_law=thrust_law,
                                       reference_input=reference_input,
                                       drag=getattr(plant, "drag", None))
    if kind == "extraction":
        return AttitudeExtractor(stage)
    return AttitudeTracker(stage, plant.inertia)


def _controller_model(plant, model):
    """(mass, gravity, inertia, drag) the stages use: ``model``'s where given, else the
    plant's (the drag model: ``model.drag`` or none, the translational jet without drag)."""
    def pick(name):
        v = None if model is None else getattr(model, name, None)
        return getattr(plant, name) if v is None else v
    return SimpleNamespace(mass=float(pick("mass")), gravity=float(pick("gravity")),
                           inertia=np.asarray(pick("inertia"), dtype=float),
                           drag=None if model is None else getattr(model, "drag", None))


def _state_signals(plant, builder):
    """Output ports feeding the stages: (x, v) from a Demultiplexer on the plant's
    ``state`` port (C++, no Python callback), the attitude signals from the plant."""
    signals = {name: plant.GetOutputPort(name)
               for name in ("rotational_state", "quaternion_state")
               if plant.HasOutputPort(name)}
    split = builder.AddSystem(Demultiplexer([6, plant.num_states - 6]))
    split.set_name("state_split")
    builder.Connect(plant.GetOutputPort("state"), split.get_input_port(0))
    signals["translational_state"] = split.get_output_port(0)             # (x, v)
    return signals


def _estimator_signals(estimator, sensors, plant, b):
    """Sensors fed from the plant and the estimator fed from them: (estimator, sources)."""
    from pydrake.systems.primitives import Multiplexer

    ports, sources = add_sensors(b, plant, sensors)
    if isinstance(estimator, MeasuredState):
        est = b.AddSystem(Multiplexer([9, 3]))
        est.set_name("estimator")
        b.Connect(ports["attitude_measurement"], est.get_input_port(0))
        b.Connect(ports["gyro_measurement"], est.get_input_port(1))
        # Multiplexer's output is named "output"; give the estimator's name.
        return _Renamed(est, {"attitude_estimate": est.get_output_port(0)}), sources
    if isinstance(estimator, ComplementaryFilter):
        estimator = ComplementaryFilterSystem(estimator)
    if not hasattr(estimator, "get_input_port"):
        raise ValueError(f"build_position_loop: unknown estimator {estimator!r}")
    estimator.set_name("estimator")
    b.AddSystem(estimator)
    b.Connect(ports["attitude_measurement"], estimator.GetInputPort("attitude_measurement"))
    b.Connect(ports["gyro_measurement"], estimator.GetInputPort("gyro_measurement"))
    return estimator, sources


class _Renamed:
    """A system seen through named output ports (for a primitive used as an estimator)."""

    def __init__(self, system, ports):
        self.system, self._ports = system, ports

    def GetOutputPort(self, name):
        return self._ports[name]

    def HasOutputPort(self, name):
        return name in self._ports

    def __getattr__(self, name):
        return getattr(self.system, name)


def build_position_loop(plant, translational, extraction, tracker, *,
                        target_position=(0.0, 0.0, 0.0), target_input=False, log=True,
                        log_period: Optional[float] = 0.0, builder=None,
                        estimator=None, sensors=None, disturbance=None,
                        actuator=None, sample_and_hold=None, cut_sample_and_hold=False,
                        reference=None, wind=None, drag=None, controller_model=None,
                        com_offset=None):
    """Connect plant, translational stage, attitude extraction and tracker.

    Args:
        plant: a :class:`~se3drake.blocks.vehicle.vehicle_plant.VehiclePlant` (any representation).
        translational: a TranslationalController, or a law (NestedSaturation, SaturatedPD);
            a law is wrapped with the tracker's thrust law (module doc) and, with
            ``reference``, with a ``reference`` input.
        extraction: an AttitudeExtractor, or a law (RotationExtraction, QuaternionExtraction).
        tracker: an AttitudeTracker, or a stabilizer (ModifiedTrace, QuaternionPD,
            LeeGeometric, EulerTracker).
        target_position: xbar, used when ``translational`` is given as a law (not with
            ``reference``).
        target_input: give the translational stage a ``target_position`` input port
            (set-point changes, waypoints) and export it as the diagram's input
            ``target_position`` (or leave it to the caller when ``builder`` is given).
        log: add VectorLogSinks for the plant state and the control (and the
            actuator's and the estimator's signals); ``"state"``: the plant state only.
        log_period: logger period; 0 logs every integrator step.
        builder: add to an existing DiagramBuilder (then the diagram is not built here
            and ``PositionLoop.diagram`` is None).
        estimator: None (the stages read the true state), a
            :class:`~se3drake.blocks.estimation.complementary_filter.ComplementaryFilter` law (wrapped in
            a ComplementaryFilterSystem, named ``estimator``),
            :class:`~se3drake.blocks.estimation.complementary_filter.MeasuredState` (the raw
            measurements), or a LeafSystem with inputs ``attitude_measurement``,
            ``gyro_measurement`` and output ``attitude_estimate`` (R_hat, Omega_hat).
            Then the tracker's ``attitude_state`` and the translational stage's
            ``rotational_state`` are (R_hat, Omega_hat) as in (4.10), while (x, v)
            stay true.  Rotation-matrix trackers only.
        sensors: a :class:`~se3drake.blocks.estimation.sensors.SensorSuite` (default: exact, no bias);
            used only with an estimator.
        disturbance: a :class:`~se3drake.blocks.environment.disturbances.RandomWrench` into the plant's
            ``disturbance`` input.
        actuator: None (the tracker's u drives the plant), or an actuator model
            (:mod:`se3drake.blocks.vehicle.actuator`): then the tracker's u is the *desired* u_d, an
            ``allocation`` block turns it into physical commands and an ``actuator``
            block (with its own states: rotor speeds, ...) turns those into the u and
            extra wrench the plant receives.
        sample_and_hold: a :class:`~se3drake.blocks.sample_and_hold.SampleAndHold`: a
            SampleAndHoldDelay (named ``sample_and_hold``) on the named channels of
            the commands (the actuator's, or u's when there is no actuator).
        cut_sample_and_hold: open the loop at the sample-and-hold for a sampled-data
            analysis: no SampleAndHoldDelay; the diagram gets the input ``hold_output``
            (the held channels) and the output ``hold_input`` (what the block would
            sample).  ``PositionLoop.sample_and_hold`` is then the PassThrough.
        reference: None (regulation to ``target_position``), or a system with an
            output port ``reference`` of size 18 (x_d, dx_d, d2x_d, d3x_d, d4x_d,
            psi_d, dpsi_d, d2psi_d), added to the diagram as ``reference``: the
            translational stage tracks it, and a YawReference heading takes its yaw
            (module doc; the other extractions keep their own constant yaw:
            QuaternionExtraction.theta, EulerExtraction.yaw).  Excludes
            ``target_input``.  A fresh system per call (a System joins one diagram).
        wind: a wind model (:mod:`se3drake.blocks.environment.wind`: ConstantWind, GustWind, DrydenWind):
            the air's velocity, seen by ``drag`` (a Dryden wind's noise source is seeded
            with the loop's other sources).
        drag: a :class:`~se3drake.blocks.environment.drag.Drag`: rotor and body drag (block ``drag``) summed
            into the plant's ``disturbance`` input, reading the wind and the u the plant
            receives.
        controller_model: an object with ``mass``, ``inertia``, ``gravity`` (None each:
            the plant's) and optionally ``drag`` (a
            :class:`~se3drake.blocks.environment.drag.Drag` or None): what the stages given as
            laws believe the vehicle is (model mismatch,
            :class:`se3drake.scenarios.tracking.ControllerModel`); with a drag model the
            translational jet is taken along the model with that drag, reading the air's
            velocity from ``wind`` (still air without one).  The actuator and its
            allocation keep the physical vehicle.
        com_offset: a :class:`~se3drake.blocks.environment.com_offset.CentreOfMassOffset`:
            the body torque ``u1 r_cm x e3`` of a mass centre off the thrust line (block
            ``com_offset``, reading the u the plant receives) summed into the plant's
            ``disturbance`` input.
    Returns:
        PositionLoop.
    Raises:
        ValueError: when the stages do not fit together (a quaternion tracker needs a
        quaternion plant and a quaternion extraction, a translational system's thrust
        law must be the tracker's, ...).
    """
    own = builder is None
    b = DiagramBuilder() if own else builder
    if reference is not None:
        if target_input:
            raise ValueError("build_position_loop: reference and target_input both give the "
                             "desired position; use one")
        if not (hasattr(reference, "HasOutputPort") and reference.HasOutputPort("reference")
                and reference.GetOutputPort("reference").size() == REFERENCE_SIGNAL_SIZE):
            raise ValueError(f"build_position_loop: reference must be a system with an output "
                             f"port 'reference' of size {REFERENCE_SIGNAL_SIZE} (x_d and its "
                             f"derivatives up to the snap, psi_d and two derivatives), got "
                             f"{reference!r}")
    model = _controller_model(plant, controller_model)
    tk = _wrap(tracker, "tracker", model, target_position)
    thrust_law = thrust_law_of(tk)
    tr = _wrap(translational, "translational", model, target_position, target_input,
               thrust_law=thrust_law, reference_input=reference is not None)
    ex = _wrap(extraction, "extraction", model, target_position)
    tr_law = getattr(tr, "thrust_law", None)
    if tr_law is not None and tr_law != thrust_law:
        raise ValueError(
            f"build_position_loop: the translational stage takes its jet along the thrust "
            f"law {type(tr_law).__name__} but the tracker applies {type(thrust_law).__name__}: "
            "Omega_d and dOmega_d/dt would not be the derivatives of R_d along the loop; build "
            "TranslationalController(..., thrust_law=tracker.thrust_law) or pass the law")
    if reference is not None and not tr.HasInputPort("reference"):
        raise ValueError("build_position_loop: with a reference, the translational stage "
                         "needs a 'reference' input (TranslationalController(..., "
                         "reference_input=True), or pass the law)")
    yaw_input = ex.HasInputPort("heading_reference")
    if yaw_input and reference is None and own:
        raise ValueError("build_position_loop: the extraction's heading (YawReference) takes "
                         "the yaw from a reference; give reference=... (a system with the "
                         "output 'reference') or use another heading law")
    if ex.representation != tk.representation:
        raise ValueError(
            f"build_position_loop: the extraction gives a {ex.representation} reference but the "
            f"tracker's stabilizer works on {tk.representation}s; pair RotationExtraction "
            "with a rotation-matrix stabilizer and QuaternionExtraction with a quaternion one")
    if tk.representation == "quaternion" and plant.representation != "quaternion":
        raise ValueError(
            "build_position_loop: a quaternion tracker needs the plant's quaternion "
            f"(its sign matters), but the plant carries {plant.representation}; build "
            "VehiclePlant(representation='quaternion')")
    for sys, name in ((plant, "plant"), (tr, "translational"), (ex, "extraction"),
                      (tk, "tracker")):
        sys.set_name(name)
        b.AddSystem(sys)
    signals = _state_signals(plant, b)
    sources = []
    est = None
    if estimator is not None:
        if tk.representation == "quaternion":
            raise ValueError("build_position_loop: an estimator gives (R_hat, Omega_hat); "
                             "use a rotation-matrix or Euler-angle tracker with it")
        est, est_sources = _estimator_signals(estimator, sensors, plant, b)
        sources += est_sources
        signals["rotational_state"] = est.GetOutputPort("attitude_estimate")
    wrenches = []
    if disturbance is not None:
        port, srcs = add_disturbance(b, plant, disturbance, connect=False)
        wrenches.append(port)
        sources += srcs
    b.Connect(signals["translational_state"], tr.GetInputPort("translational_state"))
    b.Connect(signals["rotational_state"], tr.GetInputPort("rotational_state"))
    if reference is not None:
        reference.set_name("reference")
        b.AddSystem(reference)
        b.Connect(reference.GetOutputPort("reference"), tr.GetInputPort("reference"))
        if yaw_input:
            split = b.AddSystem(Demultiplexer([15, 3]))
            split.set_name("reference_split")
            b.Connect(reference.GetOutputPort("reference"), split.get_input_port(0))
            b.Connect(split.get_output_port(1), ex.GetInputPort("heading_reference"))
    b.Connect(tr.GetOutputPort("tx_jet"), ex.GetInputPort("tx_jet"))
    b.Connect(ex.GetOutputPort("attitude_reference"),
              tk.GetInputPort("attitude_reference"))
    att = "quaternion_state" if tk.representation == "quaternion" else "rotational_state"
    b.Connect(signals[att], tk.GetInputPort("attitude_state"))
    act = alloc = hold = None
    command_port = tk.GetOutputPort("control")
    if actuator is None:
        names = CONTROL_NAMES
        if sample_and_hold is not None:
            u0 = hover_control(plant.mass, plant.gravity)
            command_port, hold, hold_in = add_channel_delay(
                b, command_port, names, sample_and_hold, u0, cut=cut_sample_and_hold)
        b.Connect(command_port, plant.GetInputPort("control"))
    else:
        act = connect_actuator(b, plant, actuator, signals["translational_state"])
        model = act.model
        alloc = b.AddSystem(Allocation(model))
        alloc.set_name("allocation")
        b.Connect(command_port, alloc.GetInputPort("control"))
        b.Connect(act.GetOutputPort("actuator_state"), alloc.GetInputPort("actuator_state"))
        b.Connect(signals["translational_state"], alloc.GetInputPort("translational_state"))
        b.Connect(signals["rotational_state"], alloc.GetInputPort("rotational_state"))
        command_port = alloc.GetOutputPort("command")
        if sample_and_hold is not None:
            c0 = hover_command(model, plant)
            command_port, hold, hold_in = add_channel_delay(
                b, command_port, model.command_names, sample_and_hold, c0,
                cut=cut_sample_and_hold)
        b.Connect(command_port, act.GetInputPort("command"))
        wrenches.append(act.GetOutputPort("wrench"))
    if drag is not None:
        wind_port = None
        if wind is not None:
            wind_port, wind_sources = add_wind(b, wind)
            sources += wind_sources
            if tr.HasInputPort("wind_velocity"):       # the controller's drag model
                b.Connect(wind_port, tr.GetInputPort("wind_velocity"))
        applied = command_port if act is None else act.GetOutputPort("control")
        wrenches.append(add_drag(b, drag, plant, wind_port, control_port=applied))
    elif wind is not None:
        raise ValueError("build_position_loop: wind acts only through drag; give drag too")
    if com_offset is not None:
        wrenches.append(add_com_offset(
            b, com_offset, command_port if act is None else act.GetOutputPort("control")))
    add_wrench_sum(b, plant, wrenches)
    if hold is not None and cut_sample_and_hold:
        if not own:
            raise ValueError("build_position_loop: cut_sample_and_hold needs its own builder")
        b.ExportInput(hold.get_input_port(0), "hold_output")
        b.ExportOutput(hold_in, "hold_input")
    if own and getattr(tr, "target_input", False):
        b.ExportInput(tr.GetInputPort("target_position"), "target_position")
    loggers = {}
    if log:
        p = 0.0 if log_period is None else log_period
        loggers["state"] = LogVectorOutput(plant.GetOutputPort("state"), b, p)
        loggers["state"].set_name("state_logger")
    if log and log != "state":
        loggers["control"] = LogVectorOutput(tk.GetOutputPort("control"), b, p)
        loggers["control"].set_name("control_logger")
        if act is not None:
            for key, port in (("command", alloc.GetOutputPort("command")),
                              ("applied_command", command_port),
                              ("clipped", alloc.GetOutputPort("clipped")),
                              ("actuator_state", act.GetOutputPort("actuator_state")),
                              ("applied_control", act.GetOutputPort("control"))):
                loggers[key] = LogVectorOutput(port, b, p)
                loggers[key].set_name(f"{key}_logger")
        elif hold is not None:
            loggers["applied_control"] = LogVectorOutput(command_port, b, p)
            loggers["applied_control"].set_name("applied_control_logger")
        if est is not None and est.HasOutputPort("filter_state"):
            loggers["estimator"] = LogVectorOutput(est.GetOutputPort("filter_state"), b, p)
            loggers["estimator"].set_name("estimator_logger")
    diagram = b.Build() if own else None
    if diagram is not None:
        diagram.set_name("position_loop")
    return PositionLoop(diagram, plant, tr, ex, tk, loggers, est, sources, act, alloc, hold,
                        reference)


def hover_command(model, plant):
    """The physical command that holds hover (u = (m g, 0, 0, 0)) in steady state."""
    u0 = hover_control(plant.mass, plant.gravity)
    s0 = np.asarray(model.equilibrium_state(u0), dtype=float)
    veh = VehicleSignals(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    return np.asarray(model.allocate(u0, s0, veh)[0], dtype=float)


def position_loop_parameters(vehicle, translational, extraction, tracker, *,
                             target_position=(0.0, 0.0, 0.0), estimator=None, sensors=None,
                             wind=None, drag=None, controller_model=None, **_):
    """The run-time parameters of the loop :func:`build_position_loop` builds from a
    plant of ``vehicle``'s mass, inertia and gravity and these arguments (the stages as
    laws), without building a block: ``{"block.name": float array}``, block by block
    what its ``runtime_parameters()`` (or a Drake source's numeric parameter) holds in
    the built loop (each block's values come from the function its constructor uses:
    ``plant_parameters``, ``translational_parameters``, ...).  The blocks without
    run-time parameters (the extraction, the actuator, the delay, the noise sources) are
    not listed; a stage given as a system has its own: ValueError.  The keyword
    arguments of :func:`build_position_loop` that give no parameters are accepted and
    ignored."""
    for stage in (translational, extraction, tracker):
        if hasattr(stage, "get_input_port"):
            raise ValueError("position_loop_parameters: the stages must be laws")
    out = {}

    def add(block, values):
        out.update({f"{block}.{k}": v for k, v in values.items()})
    plant = plant_parameters(vehicle.mass, vehicle.inertia, vehicle.gravity)
    add("plant", plant)
    real = SimpleNamespace(mass=float(plant["mass"]), gravity=float(plant["gravity"]),
                           inertia=plant["inertia"])
    model = _controller_model(real, controller_model)
    add("translational", translational_parameters(translational, model.mass, model.gravity,
                                                  target_position, model.drag))
    add("tracker", tracker_parameters(tracker, model.inertia))
    if estimator is not None:
        for block, values in sensor_parameters(sensors).items():
            add(block, values)
    if drag is not None:
        if wind is not None:
            for block, values in wind_parameters(wind).items():
                add(block, values)
        add("drag", drag_parameters(drag, real.mass, real.gravity))
    return out
