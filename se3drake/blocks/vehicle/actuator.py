"""Physical actuators: the layer between the abstract input u = (u1, tau) and what a
vehicle really commands (Section 2.2, Chapter 6).

The thesis's model (2.9)-(2.10) is driven by u = (u1, u2, u3, u4): thrust and three
body torques.  A real vehicle commands rotor motor torques, reaction-wheel torques,
fin angles or a moving mass.  Every vehicle here is one *actuator model*, a plain
dataclass (YAML-tagged in scenarios) holding the mathematics as pure functions, in
its own module:

=====================================  ==============================================
:mod:`se3drake.blocks.vehicle.satellite`              thruster + three reaction wheels
:mod:`se3drake.blocks.vehicle.quadrotor`              four rotors with speed dynamics, mixing
:mod:`se3drake.blocks.vehicle.underwater_vehicle`     thrust + rudder and stern angles (u4 = 0)
:mod:`se3drake.blocks.vehicle.coaxial_helicopter`     two rotors + two-axis moving mass (Chapter 6)
=====================================  ==============================================

The protocol of an actuator model (checked for every model by ``tests/test_actuators.py``)::

    command_names: tuple[str, ...]   # physical inputs, in order (CSV columns use them)
    state_names:   tuple[str, ...]   # actuator states (rotor speeds, ...); may be ()
    check() -> self                  # parameters, ValueError naming the bad one
    equilibrium_state(u) -> array    # actuator state holding u = (u1, tau) steadily
    derivatives(command, state, vehicle) -> d(state)/dt
    wrench(command, state, vehicle) -> (u, force_I, torque_B)
        # u (4) acts through the plant's thrust/torque model; force_I (3, inertial
        # frame) and torque_B (3, body frame) are extra effects (gyroscopic, reaction
        # forces) added at the plant's ``disturbance`` input.
    allocate(u_d, state, vehicle) -> (command, clipped)
        # the controller's inverse: the command realising u_d; ``clipped`` (one 0/1
        # per command) marks commands clipped to the actuator's limits.

Optional, for a model whose fast actuator dynamics are replaced by their steady state
(the coaxial helicopter's ``rotor_model: quasi_steady``)::

    algebraic_state_names: tuple[str, ...]   # entries of state_names that are not
        # integrated but follow algebraically from the command (default: none)
    complete_state(command, integrated_state, vehicle) -> state
        # the state in state_names order from the integrated entries

``state`` everywhere above is then still the whole vector named by ``state_names``
(what the ``actuator_state`` port reports, the CSV columns, ``equilibrium_state``,
``initial.actuator_state``), so every consumer keeps its layout; ``derivatives``
returns the derivatives of the integrated entries only, and ``allocate`` must not read
``state`` (the algebraic entries depend on the command: reading them would close an
algebraic loop), so the :class:`Allocation` declares its outputs independent of its
``actuator_state`` input.

``vehicle`` is a :class:`VehicleSignals` (x, v, R, Omega).  Every function is
written with numpy on the scalar type it is given (float, AutoDiffXd), so the
LeafSystems below convert and Drake's ``Linearize`` differentiates through them.
``wrench`` and ``derivatives`` must also accept symbolic Expression: Drake's
``DiagramBuilder.Build()`` evaluates the Actuator symbolically to find its direct
feedthrough (clip with :func:`se3drake.core.scalar.clip_scalar`, exact on Expression).
``allocate`` may refuse Expression (a TypeError).

Two LeafSystems wrap any model, declared once for every scalar type:

* :class:`Actuator` (the physical layer: commands and actuator states -> u and
  the extra wrench), placed before the plant;
* :class:`Allocation` (the controller side: u_d -> commands), placed after the
  tracker.

:func:`actuated_vehicle` builds plant + actuator as **one block** (a Diagram with
the plant's ports and ``command`` as input); :func:`connect_actuator` adds the two
side by side to a builder (what :func:`~se3drake.loops.position_loop.build_position_loop`
does with ``actuator=``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pydrake.systems.framework import DiagramBuilder, LeafSystem_
from pydrake.systems.primitives import Adder

from se3drake.core._system import symbolic_quiet, template_system
from se3drake.core.geometry import STANDARD_GRAVITY


#: names of the abstract input u (used for delays placed on u itself).
CONTROL_NAMES = ("u1", "u2", "u3", "u4")


class VehicleSignals(NamedTuple):
    """What an actuator model may read of the vehicle: x, v (inertial), R, Omega (body)."""
    x: np.ndarray
    v: np.ndarray
    R: np.ndarray
    Omega: np.ndarray


def vehicle_signals(translational_state, rotational_state):
    """VehicleSignals from the plant's ``translational_state`` (6) and ``rotational_state`` (12)."""
    return VehicleSignals(translational_state[0:3], translational_state[3:6],
                          rotational_state[0:9].reshape(3, 3), rotational_state[9:12])


def hover_control(mass, gravity=STANDARD_GRAVITY):
    """u at hover: (m g, 0, 0, 0)."""
    return np.array([mass * gravity, 0.0, 0.0, 0.0])


def algebraic_state_names(model):
    """The model's ``algebraic_state_names`` (optional protocol member; default ())."""
    return tuple(getattr(model, "algebraic_state_names", ()))


def check_model(model):
    """Check a model against the protocol (names, sizes); returns the checked model."""
    for attr in ("command_names", "state_names", "check", "equilibrium_state",
                 "derivatives", "wrench", "allocate"):
        if not hasattr(model, attr):
            raise TypeError(f"{type(model).__name__} is not an actuator model: it lacks "
                            f"{attr!r} (see se3drake.blocks.vehicle.actuator)")
    checked = model.check()
    alg = algebraic_state_names(checked)
    if alg:
        unknown = [n for n in alg if n not in checked.state_names]
        if unknown or not hasattr(checked, "complete_state"):
            raise TypeError(f"{type(model).__name__}: algebraic_state_names {alg} must name "
                            "entries of state_names and the model needs complete_state "
                            "(see se3drake.blocks.vehicle.actuator)")
    return checked


def _calc_wrench(model, command, state, vehicle):
    u, f, tau = model.wrench(command, state, vehicle)
    return np.concatenate([u, f, tau])


@template_system("Actuator_")
def Actuator_(T):

    class Impl(LeafSystem_[T]):
        """The physical layer of a vehicle: commands (and actuator states) -> u.

        Args:
            model: an actuator model (see the module doc).

        Ports: ``command`` (the model's ``command_names``), ``translational_state``
        (x, v) and ``rotational_state`` (R row-major, Omega) of the plant; outputs
        ``control`` u (4) for the plant's ``control`` input, ``wrench`` (force in I,
        torque in B; 6) for its ``disturbance`` input, and ``actuator_state`` (all of
        ``state_names``; with ``algebraic_state_names`` the continuous state holds only
        the other entries and the port completes it from the command).

        .. pydrake_system::

            name: Actuator
            input_ports:
            - command
            - translational_state
            - rotational_state
            output_ports:
            - control
            - wrench
            - actuator_state
        """

        def _construct(self, model=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.model = check_model(model)
            self.n_command = len(model.command_names)
            self.n_state = len(model.state_names)
            alg = algebraic_state_names(model)
            self.algebraic = bool(alg)
            #: indices in state_names of the integrated (continuous) states.
            self.integrated = [i for i, n in enumerate(model.state_names) if n not in alg]
            self.n_integrated = len(self.integrated)
            self.command_port = self.DeclareVectorInputPort("command", self.n_command)
            self.translational_port = self.DeclareVectorInputPort("translational_state", 6)
            self.rotational_port = self.DeclareVectorInputPort("rotational_state", 12)
            if self.n_integrated:
                # Zero until set (simulate.initialize_context sets equilibrium_state(u0)).
                self.DeclareContinuousState(self.n_integrated)
            self.DeclareVectorOutputPort("control", 4, self._calc_control,
                                         prerequisites_of_calc={self.all_sources_ticket()})
            self.DeclareVectorOutputPort("wrench", 6, self._calc_wrench,
                                         prerequisites_of_calc={self.all_sources_ticket()})
            self.DeclareVectorOutputPort(
                "actuator_state", self.n_state, self._calc_state,
                prerequisites_of_calc={self.all_sources_ticket() if self.algebraic
                                       else self.all_state_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.model, converter=converter)

        def _inputs(self, context):
            c = self.command_port.Eval(context)
            s = (context.get_continuous_state_vector().CopyToVector() if self.n_integrated
                 else np.zeros(0))
            veh = vehicle_signals(self.translational_port.Eval(context),
                                  self.rotational_port.Eval(context))
            if self.algebraic:
                s = self.model.complete_state(c, s, veh)
            return c, s, veh

        def _all(self, context):
            return _calc_wrench(self.model, *self._inputs(context))

        @symbolic_quiet(T)
        def _calc_control(self, context, output):
            output.SetFromVector(self._all(context)[0:4])

        @symbolic_quiet(T)
        def _calc_wrench(self, context, output):
            output.SetFromVector(self._all(context)[4:10])

        @symbolic_quiet(T)
        def _calc_state(self, context, output):
            if self.algebraic:
                output.SetFromVector(self._inputs(context)[1])
            elif self.n_state:
                output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

        @symbolic_quiet(T)
        def DoCalcTimeDerivatives(self, context, derivatives):
            if self.n_integrated:
                derivatives.get_mutable_vector().SetFromVector(
                    self.model.derivatives(*self._inputs(context)))

        def set_actuator_state(self, context, state):
            """Set the actuator state from a vector in ``state_names`` order (the
            algebraic entries, if any, are not states: their values are ignored)."""
            state = np.asarray(state, dtype=float)
            if state.shape != (self.n_state,):
                raise ValueError(f"actuator state must have {self.n_state} entries "
                                 f"({', '.join(self.model.state_names)}), got {state.shape}")
            if self.n_integrated:
                context.SetContinuousState(state[self.integrated])

    return Impl


Actuator = Actuator_[None]


@template_system("Allocation_")
def Allocation_(T):

    class Impl(LeafSystem_[T]):
        """The controller's allocation: the desired u_d -> physical commands.

        Args:
            model: an actuator model (see the module doc); its ``allocate``.

        Ports: ``control`` u_d (4, the tracker's output), ``actuator_state`` (rotor
        speeds, ... for speed loops; not read when the model has algebraic states),
        ``translational_state``, ``rotational_state``;
        outputs ``command`` and ``clipped`` (one 0/1 per command: clipped to a limit).

        .. pydrake_system::

            name: Allocation
            input_ports:
            - control
            - actuator_state
            - translational_state
            - rotational_state
            output_ports:
            - command
            - clipped
        """

        def _construct(self, model=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.model = check_model(model)
            self.n_command = len(model.command_names)
            self.n_state = len(model.state_names)
            self.control_port = self.DeclareVectorInputPort("control", 4)
            self.state_port = self.DeclareVectorInputPort("actuator_state", self.n_state)
            self.translational_port = self.DeclareVectorInputPort("translational_state", 6)
            self.rotational_port = self.DeclareVectorInputPort("rotational_state", 12)
            # A model with algebraic states does not read them (module doc): the outputs
            # do not depend on actuator_state, which breaks the loop through the Actuator.
            self.reads_state = not algebraic_state_names(model)
            tickets = ({self.all_input_ports_ticket()} if self.reads_state else
                       {p.ticket() for p in (self.control_port, self.translational_port,
                                             self.rotational_port)})
            self.DeclareVectorOutputPort("command", self.n_command, self._calc_command,
                                         prerequisites_of_calc=tickets)
            self.DeclareVectorOutputPort("clipped", self.n_command, self._calc_clipped,
                                         prerequisites_of_calc=tickets)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.model, converter=converter)

        def _allocate(self, context):
            if not self.reads_state:     # not read by the model (NaN shows it if it were)
                s = np.full(self.n_state, np.nan)
            else:
                s = self.state_port.Eval(context) if self.n_state else np.zeros(0)
            veh = vehicle_signals(self.translational_port.Eval(context),
                                  self.rotational_port.Eval(context))
            return self.model.allocate(self.control_port.Eval(context), s, veh)

        @symbolic_quiet(T)
        def _calc_command(self, context, output):
            output.SetFromVector(np.asarray(self._allocate(context)[0]))

        @symbolic_quiet(T)
        def _calc_clipped(self, context, output):
            output.SetFromVector(np.asarray(self._allocate(context)[1]))

    return Impl


Allocation = Allocation_[None]


def channel_indices(names, channels, where="sample_and_hold.channels"):
    """Indices of ``channels`` (names) in ``names``; ValueError naming an unknown one."""
    idx = []
    for c in channels:
        if c not in names:
            raise ValueError(f"{where}: unknown channel {c!r} (the signal has "
                             f"{', '.join(names)})")
        idx.append(list(names).index(c))
    return idx


def add_wrench_sum(builder, plant, sources):
    """Connect the sum of several wrench ports to the plant's ``disturbance`` input."""
    sources = [s for s in sources if s is not None]
    if not sources:
        return None
    if len(sources) == 1:
        builder.Connect(sources[0], plant.GetInputPort("disturbance"))
        return sources[0]
    add = builder.AddSystem(Adder(len(sources), 6))
    add.set_name("wrench_sum")
    for i, s in enumerate(sources):
        builder.Connect(s, add.get_input_port(i))
    builder.Connect(add.get_output_port(0), plant.GetInputPort("disturbance"))
    return add.get_output_port(0)


def connect_actuator(builder, plant, model, translational_state=None):
    """Add an :class:`Actuator` for ``model`` in front of ``plant``.

    Connects actuator.control -> plant.control and the plant's state signals to the
    actuator.  The ``wrench`` output is returned unconnected (the caller adds it to
    the plant's ``disturbance`` with any other wrench, :func:`add_wrench_sum`).

    Returns:
        the Actuator system (named ``actuator``).
    """
    act = model if hasattr(model, "get_input_port") else Actuator(model)
    act.set_name("actuator")
    builder.AddSystem(act)
    builder.Connect(act.GetOutputPort("control"), plant.GetInputPort("control"))
    builder.Connect(translational_state if translational_state is not None
                    else plant.GetOutputPort("translational_state"),
                    act.GetInputPort("translational_state"))
    builder.Connect(plant.GetOutputPort("rotational_state"), act.GetInputPort("rotational_state"))
    return act


def actuated_vehicle(plant, model, name="actuated_vehicle", with_disturbance=False):
    """Plant + actuator as one block: a Diagram with input ``command`` (and, with
    ``with_disturbance=True``, ``disturbance``: an external wrench, force in I and
    torque in B, that must then be connected) and outputs the plant's ports plus
    ``actuator_state``, ``control`` (the u the actuator applies) and ``wrench``.

    ``diagram.plant`` and ``diagram.actuator`` give the parts (for setting states).
    """
    b = DiagramBuilder()
    b.AddSystem(plant)
    plant.set_name("plant")
    act = connect_actuator(b, plant, model)
    if with_disturbance:
        dist = b.AddSystem(Adder(2, 6))
        dist.set_name("wrench_sum")
        b.Connect(act.GetOutputPort("wrench"), dist.get_input_port(0))
        b.Connect(dist.get_output_port(0), plant.GetInputPort("disturbance"))
        b.ExportInput(dist.get_input_port(1), "disturbance")
    else:
        b.Connect(act.GetOutputPort("wrench"), plant.GetInputPort("disturbance"))
    b.ExportInput(act.GetInputPort("command"), "command")
    for i in range(plant.num_output_ports()):
        port = plant.get_output_port(i)
        b.ExportOutput(port, port.get_name())
    for name_ in ("actuator_state", "control", "wrench"):
        b.ExportOutput(act.GetOutputPort(name_), name_)
    d = b.Build()
    d.set_name(name)
    d.plant, d.actuator = plant, act
    return d
