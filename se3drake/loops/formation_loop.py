"""A formation of N vehicles as one Drake Diagram: :func:`build_formation_loop`.

::

    vehicle_{i}/plant --state--> vehicle_{i}/state_split --(x, v)--+
          |  --rotational_state---------------------------------+  |
          |                                                     v  v
          |                         formation (FormationController, all vehicles)
          |                                       | vehicle_{i}/tx_jet
          |                                       v
          |<--control-- vehicle_{i}/tracker <-- vehicle_{i}/extraction
                          ^ attitude_state (rotational_state, or quaternion_state)

Each vehicle has its own :class:`~se3drake.blocks.vehicle.vehicle_plant.VehiclePlant`,
:class:`~se3drake.blocks.control.systems.AttitudeExtractor` and
:class:`~se3drake.blocks.control.systems.AttitudeTracker` (any stabiliser: ModifiedTrace, QuaternionPD on
a quaternion plant, LeeGeometric, ...; mixed teams allowed), wired as one vehicle of
:func:`~se3drake.loops.position_loop.build_position_loop` except that the translational stage
is the shared ``formation`` block.  Drake accepts ``/`` in system and port names, so the
blocks are ``vehicle_{i}/plant``, ``vehicle_{i}/state_split``, ``vehicle_{i}/extraction``,
``vehicle_{i}/tracker``, ``vehicle_{i}/state_logger`` (a LogVectorOutput of the plant's
native ``state``), ``formation``, and with a reference ``reference`` (and
``reference_split`` when an extraction takes its yaw, a YawReference heading).  The
formation block takes its jet for vehicle i along vehicle i's tracker's thrust law.

**Links with a sample-and-hold** (``link_delay``, a
:class:`~se3drake.blocks.sample_and_hold.SampleAndHold`): what a vehicle receives of another's
(x, v) is sampled every ``period`` and delayed by ``delay``.  One
:class:`~se3drake.blocks.sample_and_hold.SampleAndHoldDelay` per *source* vehicle j that anyone
listens to (``vehicle_{j}/link_hold``: every edge from j carries the same held signal,
which is what one broadcast per period gives; with one period and one delay for all links
that equals one block per edge), feeding the formation block's
``vehicle_{i}/neighbour_{j}/translational_state`` for every edge "i listens to j".  The
vehicle's own state and the reference stay live.  Between samples the held signals are
constant, so the jets (with zero derivatives for them) are exact for what the vehicle
receives.  :meth:`FormationLoop.set_initial_states` fills each hold with its source's
initial (x, v) (the link has been carrying it since before t = 0).

Every block is created afresh by each call (a System joins one diagram), so
``compile_loop(lambda b: build_formation_loop(vehicles, graph, law, builder=b))`` works
(one program for the whole team: fine for a few vehicles; the scenarios' compiled
backend compiles one program per distinct member instead,
:mod:`se3drake.run.compiled_formation`, whose members are
:func:`se3drake.loops.formation_members.add_member`'s):
``vehicles`` are specifications (:class:`FormationVehicle`, or a VehiclePlant whose
parameters are copied, or a tuple (plant, extraction, tracker) with laws), and the
reference a law (``Circle(...)``, ``Waypoints(...)``: wrapped in a fresh
ReferenceTrajectory) or a fresh system per call.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, LogVectorOutput

from se3drake.blocks.control.attitude_extraction import QuaternionExtraction, RotationExtraction
from se3drake.blocks.control.attitude_stabilizer import ModifiedTrace, QuaternionPD, thrust_law_of
from se3drake.blocks.control.systems import (
    REFERENCE_SIGNAL_SIZE,
    AttitudeExtractor,
    AttitudeTracker,
)
from se3drake.blocks.formation.formation_system import (
    FormationController,
    neighbour_port,
    rotational_port,
    translational_port,
    tx_jet_port,
)
from se3drake.blocks.formation.graph import Graph
from se3drake.blocks.formation.law import FormationLaw
from se3drake.blocks.reference.trajectory import ReferenceTrajectory
from se3drake.blocks.sample_and_hold import SampleAndHoldDelay
from se3drake.blocks.vehicle.vehicle_plant import VehiclePlant, check_inertia
from se3drake.core.progress import PhaseProgress


@dataclass
class FormationVehicle:
    """One member of the team: its plant's parameters and its inner-stage laws.

    Attributes:
        mass: m (kg) (the plant's and the controllers').
        inertia: J (3x3 or its diagonal; default diag(1.2416)).
        tracker: the attitude stabiliser law (default ModifiedTrace()).
        extraction: the attitude extraction law (default RotationExtraction() for a
            rotation-matrix stabiliser, QuaternionExtraction() for a quaternion one).
        representation: the plant's attitude coordinates (default: ``quaternion`` for a
            quaternion stabiliser, else ``rotation_matrix``).
        k_manifold: the plant's manifold stabilisation rate.
    """
    mass: float = 2.0
    inertia: Any = None
    tracker: Any = None
    extraction: Any = None
    representation: Optional[str] = None
    k_manifold: float = 10.0

    def laws(self):
        """(tracker law, extraction law, representation), defaults filled in."""
        tk = ModifiedTrace() if self.tracker is None else self.tracker
        rep_t = getattr(tk, "representation", "rotation_matrix")
        ex = self.extraction
        if ex is None:
            ex = QuaternionExtraction() if rep_t == "quaternion" else RotationExtraction()
        rep = self.representation
        if rep is None:
            rep = "quaternion" if rep_t == "quaternion" else (
                "euler" if rep_t == "euler" else "rotation_matrix")
        return tk, ex, rep


def as_vehicle(spec, k=0):
    """A :class:`FormationVehicle` from a FormationVehicle, a VehiclePlant (its
    parameters; default laws for its representation) or (plant, extraction, tracker)."""
    if isinstance(spec, FormationVehicle):
        return spec
    if isinstance(spec, tuple):
        if len(spec) != 3:
            raise ValueError(f"build_formation_loop: vehicles[{k}] as a tuple must be "
                             f"(plant, extraction, tracker), got {len(spec)} items")
        plant, ex, tk = spec
        v = as_vehicle(plant, k)
        return FormationVehicle(v.mass, v.inertia, tk, ex, v.representation, v.k_manifold)
    if hasattr(spec, "representation") and hasattr(spec, "mass") and hasattr(spec, "inertia"):
        tk = QuaternionPD() if spec.representation == "quaternion" else None
        return FormationVehicle(float(spec.mass), np.asarray(spec.inertia, dtype=float), tk,
                                None, spec.representation,
                                float(getattr(spec, "k_manifold", 10.0)))
    raise ValueError(f"build_formation_loop: vehicles[{k}] must be a FormationVehicle, a "
                     f"VehiclePlant or (plant, extraction, tracker), got {spec!r}")


@dataclass
class FormationLoop:
    """A built formation loop and handles to its parts.

    Attributes:
        diagram: the Diagram (None when built into a caller's builder).
        plants, extractions, trackers: per vehicle (``vehicle_{i}/plant``, ...).
        controller: the FormationController (``formation``).
        loggers: per vehicle the VectorLogSink of its native plant state
            (``vehicle_{i}/state_logger``; empty without ``log``).
        holds: {j: the SampleAndHoldDelay of vehicle j's (x, v)} (``link_delay``).
        reference: the reference system (None: regulation to the law's point).
        graph, law: the formation's.

    In the handle of a :func:`se3drake.run.compiled.compile_loop` of this loop the lists
    ``plants``, ``extractions``, ``trackers`` name blocks that the compiled block replaced
    (``controller`` is pointed at the plain build's): read parameters from the
    CompiledLoop's ``reference`` and states with ``state_of("vehicle_{i}/plant", ctx)``;
    ``loggers`` and ``holds`` stay live Drake systems.
    """
    diagram: Any
    plants: List[Any]
    extractions: List[Any]
    trackers: List[Any]
    controller: Any
    loggers: List[Any] = field(default_factory=list)
    holds: Dict[int, Any] = field(default_factory=dict)
    reference: Any = None
    graph: Any = None
    law: Any = None
    random_sources: list = field(default_factory=list)

    @property
    def num_vehicles(self):
        return len(self.plants)

    def seed_random_sources(self, root_context):
        """No noise sources in this loop (for the runners' interface)."""

    def native_state(self, i, state):
        """Vehicle i's native plant state from a native vector, a dict (``position``,
        ``velocity``, ``attitude``, ``angular_velocity``) or a tuple (x, v, attitude,
        Omega) (attitude as 3x3 R, or Q for a quaternion plant), checked."""
        p = self.plants[i]
        if isinstance(state, dict):
            return p.make_state(**state)
        if isinstance(state, tuple):
            return p.make_state(*state)
        s = np.asarray(state, dtype=float).reshape(-1)
        if s.size != p.num_states or not np.all(np.isfinite(s)):
            raise ValueError(f"FormationLoop: vehicle {i}'s native state must be "
                             f"{p.num_states} finite numbers, got {s.size}")
        return s

    def set_initial_states(self, context, states):
        """Write every vehicle's state into a root context of :attr:`diagram` (see
        :meth:`native_state` for the forms), and fill each link hold with its source's
        initial (x, v) (buffer and output).  Returns the native states."""
        if len(states) != self.num_vehicles:
            raise ValueError(f"FormationLoop.set_initial_states: {self.num_vehicles} "
                             f"vehicles, got {len(states)} states")
        out = []
        for i, st in enumerate(states):
            s = self.native_state(i, st)
            self.plants[i].GetMyMutableContextFromRoot(context).SetContinuousState(s)
            out.append(s)
        for j, hold in self.holds.items():
            y0 = out[j][0:6]
            hc = hold.GetMyMutableContextFromRoot(context)
            hc.SetDiscreteState(0, np.tile(y0, hold.q + 1))
            hc.SetDiscreteState(1, y0)
        return out

    def plant_states(self, context):
        """Every vehicle's native state in a root context of :attr:`diagram`."""
        return [p.GetMyContextFromRoot(context).get_continuous_state_vector().CopyToVector()
                for p in self.plants]

    def logged_positions(self, context):
        """(t (K,), x (K, N, 3)) from the state loggers (same sample times: one
        simulator logs every step)."""
        if not self.loggers:
            raise ValueError("FormationLoop.logged_positions: built without log")
        logs = [lg.FindLog(context) for lg in self.loggers]
        t = logs[0].sample_times().copy()
        X = np.stack([lg.data()[0:3, :].T for lg in logs], axis=1)
        return t, X


def fresh_reference(reference):
    """A fresh reference system (and its law, when given as one)."""
    if reference is None:
        return None, None
    if hasattr(reference, "jet") and hasattr(reference, "check"):
        return ReferenceTrajectory(reference), reference
    if (hasattr(reference, "HasOutputPort") and reference.HasOutputPort("reference")
            and reference.GetOutputPort("reference").size() == REFERENCE_SIGNAL_SIZE):
        return reference, getattr(reference, "law", None)
    raise ValueError(f"build_formation_loop: reference must be a reference law (Circle, "
                     f"Waypoints, ...) or a system with an output port 'reference' of size "
                     f"{REFERENCE_SIGNAL_SIZE}, got {reference!r}")


def vehicle_blocks(i, v, law, has_reference):
    """Vehicle i's fresh (plant, extraction, tracker) from its :class:`FormationVehicle`
    ``v`` (the law's g), checked: the pairings of representations, a heading that needs
    a reference (``has_reference``)."""
    tk_law, ex_law, rep = v.laws()
    inertia = check_inertia(np.diag([1.2416] * 3) if v.inertia is None else v.inertia,
                            f"vehicles[{i}].inertia")
    plant = VehiclePlant(mass=v.mass, inertia=inertia, gravity=law.gravity,
                         representation=rep, k_manifold=v.k_manifold)
    tk = AttitudeTracker(tk_law, inertia)
    ex = AttitudeExtractor(ex_law)
    if ex.representation != tk.representation:
        raise ValueError(
            f"build_formation_loop: vehicle {i}'s extraction gives a {ex.representation} "
            f"reference but its tracker works on {tk.representation}s")
    if tk.representation == "quaternion" and rep != "quaternion":
        raise ValueError(f"build_formation_loop: vehicle {i}'s quaternion tracker needs a "
                         f"quaternion plant (representation: quaternion), got {rep}")
    if ex.yaw_input and not has_reference:
        raise ValueError(f"build_formation_loop: vehicle {i}'s heading (YawReference) "
                         "takes the yaw from a reference; give reference=...")
    return plant, ex, tk


def build_formation_loop(vehicles, graph, law, *, reference=None, builder=None, log=True,
                         link_delay=None, log_period=0.0, progress=None, stream=None):
    """Connect N vehicles and the shared formation controller (module doc).

    Args:
        vehicles: N specifications (:class:`FormationVehicle`, VehiclePlant, or a tuple
            (plant, extraction law, tracker law)); fresh systems are made from them.
        graph: the :class:`~se3drake.blocks.formation.graph.Graph` (must be the law's).
        law: the :class:`~se3drake.blocks.formation.law.FormationLaw`; its gravity must be the
            plants' (the vehicles share one g).
        reference: None (regulation to ``law.reference_point``), a reference law (its
            peak acceleration is checked against the law's thrust margin) or a system
            with the 18-output ``reference`` (fresh per call).
        builder: add to this DiagramBuilder (the diagram is then not built).
        log: add per-vehicle state loggers.
        link_delay: None, or a SampleAndHold (period, delay) on every link (module doc).
        log_period: the loggers' period (0: every step).
        progress: show ``building formation: vehicle k/N`` on ``stream`` (stderr)
            always (True), once the build lasts ~2 s (None) or never (False)
            (:class:`~se3drake.core.progress.PhaseProgress`).
    Returns:
        :class:`FormationLoop`.
    """
    if not isinstance(law, FormationLaw):
        raise ValueError(f"build_formation_loop: law must be a FormationLaw, got {law!r}")
    law.check()
    if not isinstance(graph, Graph):
        raise ValueError(f"build_formation_loop: graph must be a Graph, got {graph!r}")
    graph.check()
    if graph is not law.graph and (graph.n != law.graph.n or
                                   not np.array_equal(graph.matrix(), law.graph.matrix())):
        raise ValueError("build_formation_loop: the graph is not the law's (the law's checks "
                         "were made on law.graph)")
    graph = law.graph
    specs = [as_vehicle(v, k) for k, v in enumerate(vehicles)]
    n = graph.n
    if len(specs) != n:
        raise ValueError(f"build_formation_loop: the graph has {n} vehicles, got "
                         f"{len(specs)} vehicle specifications")
    ref_sys, ref_law = fresh_reference(reference)
    if ref_law is not None and hasattr(ref_law, "peak_acceleration"):
        law.check_reference(np.asarray(ref_law.check().peak_acceleration().abs, dtype=float))
    if link_delay is not None:
        link_delay.check()
    shown = PhaseProgress("building formation", n, unit="vehicle", progress=progress,
                          stream=stream)
    own = builder is None
    b = DiagramBuilder() if own else builder
    plants, extractions, trackers = [], [], []
    for i, v in enumerate(specs):
        shown.step(i + 1, "(blocks)")
        plant, ex, tk = vehicle_blocks(i, v, law, ref_sys is not None)
        plants.append(plant)
        trackers.append(tk)
        extractions.append(ex)
    ctrl = FormationController(law, [p.mass for p in plants],
                               [thrust_law_of(tk) for tk in trackers],
                               reference_input=ref_sys is not None,
                               held_links=link_delay is not None)
    for i in range(n):
        shown.step(i + 1, "(adding)")
        for sys, name in ((plants[i], "plant"), (extractions[i], "extraction"),
                          (trackers[i], "tracker")):
            sys.set_name(f"vehicle_{i}/{name}")
            b.AddSystem(sys)
    ctrl.set_name("formation")
    b.AddSystem(ctrl)
    xv = []
    for i, plant in enumerate(plants):
        shown.step(i + 1, "(wiring)")
        split = b.AddSystem(Demultiplexer([6, plant.num_states - 6]))
        split.set_name(f"vehicle_{i}/state_split")
        b.Connect(plant.GetOutputPort("state"), split.get_input_port(0))
        xv.append(split.get_output_port(0))
        b.Connect(split.get_output_port(0), ctrl.GetInputPort(translational_port(i)))
        b.Connect(plant.GetOutputPort("rotational_state"), ctrl.GetInputPort(rotational_port(i)))
        b.Connect(ctrl.GetOutputPort(tx_jet_port(i)), extractions[i].GetInputPort("tx_jet"))
        b.Connect(extractions[i].GetOutputPort("attitude_reference"),
                  trackers[i].GetInputPort("attitude_reference"))
        att = ("quaternion_state" if trackers[i].representation == "quaternion"
               else "rotational_state")
        b.Connect(plant.GetOutputPort(att), trackers[i].GetInputPort("attitude_state"))
        b.Connect(trackers[i].GetOutputPort("control"), plant.GetInputPort("control"))
    holds = {}
    if link_delay is not None:
        sources = sorted({j for (_, j, _) in graph.edge_list()})
        for j in sources:
            hold = b.AddSystem(SampleAndHoldDelay(6, link_delay.period, link_delay.delay))
            hold.set_name(f"vehicle_{j}/link_hold")
            b.Connect(xv[j], hold.get_input_port(0))
            holds[j] = hold
        for (i, j, _) in graph.edge_list():
            b.Connect(holds[j].get_output_port(0), ctrl.GetInputPort(neighbour_port(i, j)))
    if ref_sys is not None:
        ref_sys.set_name("reference")
        b.AddSystem(ref_sys)
        b.Connect(ref_sys.GetOutputPort("reference"), ctrl.GetInputPort("reference"))
        if any(ex.yaw_input for ex in extractions):
            split = b.AddSystem(Demultiplexer([15, 3]))
            split.set_name("reference_split")
            b.Connect(ref_sys.GetOutputPort("reference"), split.get_input_port(0))
            for ex in extractions:
                if ex.yaw_input:
                    b.Connect(split.get_output_port(1), ex.GetInputPort("heading_reference"))
    loggers = []
    if log:
        for i, plant in enumerate(plants):
            shown.step(i + 1, "(loggers)")
            lg = LogVectorOutput(plant.GetOutputPort("state"), b, float(log_period or 0.0))
            lg.set_name(f"vehicle_{i}/state_logger")
            loggers.append(lg)
    if own:
        shown.step(n, "(assembling the diagram)")
    diagram = b.Build() if own else None
    if diagram is not None:
        diagram.set_name("formation_loop")
    shown.done("built")
    return FormationLoop(diagram, plants, extractions, trackers, ctrl, loggers, holds,
                         ref_sys, graph, law)


# -- linearisation helpers --------------------------------------------------------------

def hover_states(loop, reference_position=None):
    """Every vehicle's native state at the formation's hover: ``x_i = x_d + p_i``,
    ``v = 0``, the extraction's hover attitude, ``Omega = 0``; and the attitudes."""
    states, atts = [], []
    for i, (plant, ex) in enumerate(zip(loop.plants, loop.extractions)):
        xbar = loop.law.target(i, reference_position)
        if plant.representation == "quaternion":
            att = ex.law.hover_quaternion(xbar)
        else:
            att = ex.law.hover_attitude(xbar)
        states.append(plant.make_state(xbar, np.zeros(3), att, np.zeros(3)))
        atts.append(att)
    return states, atts
