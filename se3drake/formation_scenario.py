"""Formation scenarios: N vehicles, a communication graph and the formation law of
:mod:`se3drake.formation`, as one YAML file (schema, validation, run, outputs).

A formation file has a top-level ``vehicles:`` list (or ``count:`` with ``template:``);
that is how ``se3drake simulate`` tells it from a position-loop or a path file::

    name: triangle
    vehicles:
      - vehicle: {mass: 2.0, inertia: [[1.2, 0, 0], [0, 1.2, 0], [0, 0, 1.2]]}  # or: vehicle: crazyflie
        initial: {position: [1, 2, 0], attitude: [[1, 0, 0], [0, -1, 0], [0, 0, -1]]}
        offset: [0, 0, 0]                    # its place in the formation (p_i)
        extraction: !RotationExtraction {}
        tracker: !ModifiedTrace {}
      - ...
    graph: {kind: leader_follower, leader: 0, edges: [[1, 0], [2, 0]]}
    formation: {M1: [2, 2, 2], M2: [5, 5, 5], K1: [1, 1, 1], K2: [1, 1, 1]}
    target: {position: [0, 0, -2]}           # x_d (regulation), or
    reference: !Circle {...}                 # a reference law x_d(t) (se3drake.reference)
    link_delay: {period: 0.05, delay: 0.1}   # optional: a sample-and-hold on every link
    simulation: {duration: 20.0}             # the single scenarios' Simulation

Each entry: ``vehicle`` (mass, inertia 3x3, gravity, representation; or a vehicle file's
name/path, :mod:`se3drake.vehicles`; the file's actuator and drag are not used: a
formation member is the bare rigid body), ``initial`` (position, velocity, attitude as
rows *or* ``euler`` (ZYX roll, pitch, yaw, rad) *or* ``quaternion`` (scalar first, a
quaternion plant), angular_velocity), ``offset``, and the tagged ``extraction`` and
``tracker`` blocks of single scenario files (defaults RotationExtraction and
ModifiedTrace).  With ``count: N`` and ``template: {...}`` (one entry) the N entries are
the template deep-merged with ``overrides`` (a list of up to N partial entries, or a
mapping ``{index: partial entry}``); a tagged block in an override with a different tag
replaces the template's whole.  Validation errors then name ``vehicles[k]`` of the
expanded list.

``graph``: ``edges`` ``[i, j]`` or ``[i, j, w]`` ("i listens to j", weight w),
``symmetric``, ``kind``: ``leader_follower`` (only ``leader`` pinned, with
``leader_gain``), ``consensus`` (every vehicle pinned with ``kappa``: a rendezvous at the
target) or ``pinned`` (explicit ``pinning``: one b_i per vehicle).

Validation (:func:`validate_formation`, before anything is built; every failure an
:class:`~se3drake.errors.InputError` naming the file and the key): every number
finite, masses and gravity > 0 (one g for the team), inertias physical, attitudes on
SO(3), block pairings (extraction and tracker representations, quaternion trackers on
quaternion plants), the graph (indices, weights, reachability from the pinned set), the
law's conditions (Section 5.1, Theorem 4.3.1 (i) with the reference's peak acceleration,
Ren's condition per eigenvalue of L + B), the link delay and the run settings.

:func:`run_formation` runs the compiled loop (:func:`se3drake.compiled.compile_loop`, key:
the scenario without its initial states, name and run settings) under a
:class:`~se3drake.watch.RunWatch` whose divergence measure is the formation error.
:func:`write_formation_outputs` writes ``trajectory.csv`` (t, then per vehicle
``v{i}_x1..3, v{i}_v1..3, v{i}_R11..R33, v{i}_w1..3, v{i}_u1..u4``), ``summary.json``,
``formation.png`` and with ``--meshcat`` ``animation.html`` (every vehicle).
"""



import copy
import math
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional, Union

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from ._system import SingularConfigurationError, describe_state
from .attitude_extraction import QuaternionExtraction, RotationExtraction
from .attitude_stabilizer import ModifiedTrace, QuaternionPD
from .errors import InputError
from .euler_attitude import EulerExtraction, EulerTracker
from .geometric_tracker import LeeGeometric
from .heading import ConstantHeading, LookAtPoint, YawReference  # noqa: F401 (YAML tags)
from .reference import Circle, FigureEight, Helix, Hover, Waypoints
from .scenario import Simulation, Vehicle

#: final formation error below this counts as converged (m), unless the file says
#: otherwise (``simulation.target_tolerance``).
CONVERGED_M = 0.05


# -- schema ---------------------------------------------------------------------------

@dataclass
class FormationInitial:
    """A member's initial state; ``attitude`` (rows), ``euler`` or ``quaternion``."""
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    attitude: Optional[list[list[float]]] = None
    euler: Optional[list[float]] = None
    quaternion: Optional[list[float]] = None
    angular_velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class FormationMember:
    vehicle: Vehicle = field(default_factory=Vehicle)
    initial: FormationInitial = field(default_factory=FormationInitial)
    offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    extraction: Union[RotationExtraction, QuaternionExtraction, EulerExtraction] = field(
        default_factory=RotationExtraction)
    tracker: Union[ModifiedTrace, QuaternionPD, LeeGeometric, EulerTracker] = field(
        default_factory=ModifiedTrace)
    k_manifold: float = 10.0


@dataclass
class GraphSpec:
    kind: str = "leader_follower"
    edges: list[list[float]] = field(default_factory=list)
    symmetric: bool = False
    leader: int = 0
    leader_gain: float = 1.0
    kappa: float = 0.1
    pinning: Optional[list[float]] = None


@dataclass
class FormationGains:
    M1: list[float] = field(default_factory=lambda: [2.0, 2.0, 2.0])
    M2: list[float] = field(default_factory=lambda: [5.0, 5.0, 5.0])
    K1: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    K2: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])


@dataclass
class FormationTarget:
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class LinkDelay:
    """A sample-and-hold on every link: period h (s) and delay d (s)."""
    period: float = 0.05
    delay: float = 0.0


@dataclass
class FormationScenario:
    name: str = "formation"
    description: str = ""
    vehicles: list[FormationMember] = field(default_factory=list)
    graph: GraphSpec = field(default_factory=GraphSpec)
    formation: FormationGains = field(default_factory=FormationGains)
    target: FormationTarget = field(default_factory=FormationTarget)
    reference: Optional[Union[Hover, Waypoints, Circle, FigureEight, Helix]] = None
    link_delay: Optional[LinkDelay] = None
    simulation: Simulation = field(default_factory=lambda: Simulation(duration=20.0))


GRAPH_KINDS = ("leader_follower", "consensus", "pinned")


class FormationScenarioError(InputError):
    """A formation file that does not fit the schema or breaks a condition (exit 2)."""


def is_formation_scenario_text(text: str) -> bool:
    """True when the YAML text has a top-level ``vehicles`` key, or ``count`` and
    ``template`` (block or flow style: :func:`se3drake.kinds.scenario_kind`)."""
    from .kinds import scenario_kind
    return scenario_kind(text) == "formation"


def is_formation_file(path) -> bool:
    """True for an existing file whose text is a formation scenario (read errors: False,
    the loader of the other kinds reports them)."""
    try:
        if not Path(path).is_file():
            return False
        from .validation import read_scenario_text
        return is_formation_scenario_text(read_scenario_text(path))
    except (InputError, OSError):
        return False


# -- the document before the schema: templates and vehicle files ----------------------

def _merge(base, over):
    """Deep merge of YAML documents: mappings merged key by key (a tagged mapping with a
    different tag replaces the base), anything else replaced."""
    from .vehicles import Tagged
    if isinstance(base, dict) and isinstance(over, dict):
        if getattr(base, "tag", None) != getattr(over, "tag", None):
            return copy.deepcopy(over)
        out = copy.deepcopy(base)
        for k, v in over.items():
            out[k] = _merge(base[k], v) if k in base else copy.deepcopy(v)
        return out
    return copy.deepcopy(over)


def expand_document(doc, base_dir=None):
    """The formation document with ``count``/``template``/``overrides`` written out as
    ``vehicles`` and every member's ``vehicle: NAME`` expanded.  InputError naming the
    key."""
    from .vehicles import expand_vehicle
    doc = dict(doc)
    if "count" in doc or "template" in doc or "overrides" in doc:
        if "vehicles" in doc:
            raise InputError("vehicles: give either 'vehicles:' (a list) or 'count:' with "
                             "'template:', not both")
        n = doc.pop("count", None)
        tpl = doc.pop("template", None)
        over = doc.pop("overrides", None)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InputError(f"count must be an integer >= 1 (the number of vehicles), got "
                             f"{n!r}")
        if not isinstance(tpl, dict):
            raise InputError(f"template must be a mapping (one vehicles entry), got {tpl!r}")
        if over is None:
            over = {}
        elif isinstance(over, list):
            if len(over) > n:
                raise InputError(f"overrides has {len(over)} entries for count: {n} vehicles")
            over = dict(enumerate(over))
        elif not isinstance(over, dict):
            raise InputError(f"overrides must be a list of entries or a mapping "
                             f"{{index: entry}}, got {over!r}")
        for k, v in over.items():
            if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < n:
                raise InputError(f"overrides: {k!r} is not a vehicle index 0..{n - 1}")
            if v is not None and not isinstance(v, dict):
                raise InputError(f"overrides[{k}] must be a mapping (a partial vehicles "
                                 f"entry), got {v!r}")
        doc["vehicles"] = [_merge(tpl, over.get(i) or {}) for i in range(n)]
    vs = doc.get("vehicles")
    if not isinstance(vs, list):
        raise InputError(f"vehicles must be a list of vehicle entries, got {vs!r}")
    out = []
    for k, entry in enumerate(vs):
        if not isinstance(entry, dict):
            raise InputError(f"vehicles[{k}] must be a mapping (vehicle, initial, offset, "
                             f"extraction, tracker), got {entry!r}")
        for key in ("actuator", "drag"):
            if key in entry:
                raise InputError(f"vehicles[{k}].{key}: a formation member is the bare rigid "
                                 f"body (no actuator or drag yet); remove the key")
        try:
            e = dict(expand_vehicle(entry, base_dir))
        except ValueError as ex:
            raise InputError(f"vehicles[{k}].vehicle: {ex}") from ex
        e.pop("actuator", None)            # a vehicle file's actuator: not used here
        e.pop("drag", None)
        out.append(e)
    doc["vehicles"] = out
    return doc


# -- loading and validation -------------------------------------------------------------

def _three(values, key, what="3 finite numbers"):
    a = np.asarray(values, dtype=float).reshape(-1)
    if a.size != 3 or not np.all(np.isfinite(a)):
        raise InputError(f"{key} must be {what}, got {values!r}")
    return a


def _law_key(msg):
    """A formation law's / graph's ValueError message with its field as a file key."""
    for old, new in (("FormationLaw.max_reference_acceleration", "reference"),
                     ("FormationLaw.K1/K2", "formation.K1/K2"),
                     ("FormationLaw.", "formation."),
                     ("Graph.num_vehicles", "vehicles"),
                     ("Graph.edges", "graph.edges"), ("Graph.pinning", "graph.pinning")):
        if msg.startswith(old):
            return new + msg[len(old):]
    if msg.startswith("Graph: "):
        return "graph.edges: " + msg[len("Graph: "):]
    return msg


def make_graph(sc: FormationScenario):
    """The :class:`~se3drake.formation.Graph` of a scenario (InputError naming the key)."""
    from .formation import Graph
    g = sc.graph
    n = len(sc.vehicles)
    if g.kind not in GRAPH_KINDS:
        raise InputError(f"graph.kind must be one of {', '.join(GRAPH_KINDS)}, got {g.kind!r}")
    try:
        if g.kind == "leader_follower":
            if g.pinning is not None:
                raise InputError("graph.pinning is for kind: pinned (leader_follower pins "
                                 "graph.leader with graph.leader_gain)")
            if not (float(g.leader).is_integer() and 0 <= g.leader < n):
                raise InputError(f"graph.leader must be a vehicle index 0..{n - 1}, got "
                                 f"{g.leader!r}")
            if not g.leader_gain > 0:
                raise InputError(f"graph.leader_gain must be > 0, got {g.leader_gain!r}")
            return Graph.leader_follower(n, g.edges, int(g.leader), g.leader_gain, g.symmetric)
        if g.kind == "consensus":
            if not g.kappa > 0:
                raise InputError(f"graph.kappa must be > 0 (every vehicle's pull to the "
                                 f"target; 0 leaves L singular), got {g.kappa!r}")
            return Graph.consensus(n, g.edges, g.kappa, g.symmetric)
        if g.pinning is None:
            raise InputError("graph.pinning: kind: pinned needs one b_i >= 0 per vehicle")
        return Graph(n, list(g.edges), list(g.pinning), g.symmetric).check()
    except InputError:
        raise
    except ValueError as e:
        raise InputError(_law_key(str(e))) from e


def reference_peak(sc):
    """Peak |a_d| per axis of the scenario's reference (zeros without one)."""
    if sc.reference is None:
        return np.zeros(3)
    return np.asarray(sc.reference.check().peak_acceleration().abs, dtype=float)


def make_law(sc: FormationScenario, graph=None):
    """The :class:`~se3drake.formation.FormationLaw` (InputError naming the key)."""
    from .formation import FormationLaw
    graph = make_graph(sc) if graph is None else graph
    f = sc.formation
    try:
        return FormationLaw(graph, [list(m.offset) for m in sc.vehicles], list(f.M1),
                            list(f.M2), list(f.K1), list(f.K2),
                            reference_point=list(sc.target.position),
                            gravity=float(sc.vehicles[0].vehicle.gravity),
                            max_reference_acceleration=list(reference_peak(sc)))
    except ValueError as e:
        raise InputError(_law_key(str(e))) from e


def initial_attitude(member: FormationMember, key="initial"):
    """The member's initial attitude: R (3x3), or its quaternion for a quaternion plant
    when ``quaternion`` is given."""
    from .geometry import (check_rotation, check_unit_quaternion, euler_to_rotation,
                           quat_to_rotation)
    ic = member.initial
    given = [k for k in ("attitude", "euler", "quaternion") if getattr(ic, k) is not None]
    if len(given) > 1:
        raise InputError(f"{key}: give one of attitude, euler, quaternion, not "
                         f"{' and '.join(given)}")
    try:
        if ic.quaternion is not None:
            q = check_unit_quaternion(ic.quaternion, f"{key}.quaternion")
            if member.vehicle.representation == "quaternion":
                return np.asarray(q, dtype=float)
            return quat_to_rotation(np.asarray(q, dtype=float))
        if ic.euler is not None:
            e = _three(ic.euler, f"{key}.euler", "3 numbers (roll, pitch, yaw; rad)")
            return euler_to_rotation(e)
        if ic.attitude is not None:
            return check_rotation(ic.attitude, f"{key}.attitude")
    except InputError:
        raise
    except ValueError as e:
        raise InputError(str(e)) from e
    return np.eye(3)


#: Two members closer than this (m) at the start, or two formation places (offsets) closer
#: than this, are the same point.  The members are point masses to the law and the plants
#: (no vehicle has a size in the schema), so there is no physical minimum to use; a pair
#: at the same point is a copy-paste mistake: the formation would report a minimum
#: separation of 0 m (a collision) or ask two vehicles to fly to the same place.
COINCIDENT_M = 1e-6


def _check_distinct(sc: FormationScenario):
    """InputError naming the pair when two members start at the same point or share a
    place in the formation (offset)."""
    for what, get in (("initial.position", lambda m: m.initial.position),
                      ("offset", lambda m: m.offset)):
        pts = np.array([np.asarray(get(m), dtype=float).reshape(3) for m in sc.vehicles])
        D = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
        close = np.argwhere(np.triu(D < COINCIDENT_M, k=1))
        if len(close):
            i, j = (int(k) for k in close[0])         # the first pair, in index order
            place = ("start at the same point" if what == "initial.position" else
                     "have the same place in the formation")
            raise InputError(
                f"vehicles[{i}].{what} and vehicles[{j}].{what} are both {pts[i].tolist()} "
                f"({D[i, j]:.3g} m apart, under {COINCIDENT_M:g} m): vehicles {i} and {j} "
                f"{place}; give each vehicle its own")


def validate_formation(sc: FormationScenario, duration=None):
    """Check a formation scenario's values before anything is built (module doc).
    ``duration`` is a ``--duration`` override.  Returns (graph, law)."""
    from .compiled import BACKENDS
    from .validation import (MAGNITUDE_UNITS, check_delay, check_events, check_inertia,
                             check_magnitude, check_numbers, check_positive,
                             check_simulation, duration_key)
    from .vehicle_plant import REPRESENTATIONS
    check_numbers(sc)
    n = len(sc.vehicles)
    if n < 1:
        raise InputError("vehicles: the formation has no vehicle")
    g0 = None
    for k, m in enumerate(sc.vehicles):
        key = f"vehicles[{k}]"
        v = m.vehicle
        if v.representation not in REPRESENTATIONS:
            raise InputError(f"{key}.vehicle.representation must be one of "
                             f"{', '.join(REPRESENTATIONS)}, got {v.representation!r}")
        check_positive(v.mass, f"{key}.vehicle.mass")
        check_positive(v.gravity, f"{key}.vehicle.gravity")
        if g0 is None:
            g0 = float(v.gravity)
        elif float(v.gravity) != g0:
            raise InputError(f"{key}.vehicle.gravity = {v.gravity!r} differs from "
                             f"vehicles[0]'s {g0!r}: the team shares one g (the law's)")
        check_inertia(v.inertia, f"{key}.vehicle.inertia")
        check_positive(m.k_manifold, f"{key}.k_manifold")
        for name in ("position", "velocity", "angular_velocity"):
            check_magnitude(_three(getattr(m.initial, name), f"{key}.initial.{name}"),
                            f"{key}.initial.{name}", MAGNITUDE_UNITS[name])
        initial_attitude(m, f"{key}.initial")
        check_magnitude(_three(m.offset, f"{key}.offset", "3 finite numbers (the vehicle's "
                               "place in the formation, m)"), f"{key}.offset")
        for name, law in (("extraction", m.extraction), ("tracker", m.tracker)):
            try:
                law.check()
            except InputError:
                raise
            except ValueError as e:
                raise InputError(f"{key}.{name} (!{type(law).__name__}): {e}") from e
        if m.extraction.representation != m.tracker.representation:
            raise InputError(f"{key}: extraction (!{type(m.extraction).__name__}) and tracker "
                             f"(!{type(m.tracker).__name__}) work on different attitude "
                             "representations")
        if m.tracker.representation == "quaternion" and v.representation != "quaternion":
            raise InputError(f"{key}.vehicle.representation: the quaternion tracker "
                             f"!{type(m.tracker).__name__} needs representation: quaternion")
        if m.tracker.representation == "euler" and v.representation != "euler":
            raise InputError(f"{key}.vehicle.representation: the Euler tracker needs "
                             "representation: euler")
        if getattr(getattr(m.extraction, "heading", None), "uses_yaw_reference", False) \
                and sc.reference is None:
            raise InputError(f"{key}.extraction.heading is !YawReference but the scenario "
                             "has no reference (its yaw is the heading)")
    check_magnitude(_three(sc.target.position, "target.position"), "target.position")
    _check_distinct(sc)
    if sc.reference is not None:
        try:
            sc.reference.check()
        except ValueError as e:
            raise InputError(f"reference (!{type(sc.reference).__name__}): {e}") from e
        with np.errstate(all="ignore"):      # an overflow is the value refused here
            check_magnitude(np.asarray(sc.reference.jet(0.0)[0:3], dtype=float),
                            f"reference (!{type(sc.reference).__name__}) position x_d(0)")
    T = check_simulation(sc.simulation, "simulation", duration=duration)
    if sc.simulation.backend not in BACKENDS:
        raise InputError(f"simulation.backend must be one of {', '.join(BACKENDS)}, got "
                         f"{sc.simulation.backend!r}")
    if sc.link_delay is not None:
        check_positive(sc.link_delay.period, "link_delay.period")
        check_positive(sc.link_delay.delay, "link_delay.delay", allow_zero=True)
        check_events(sc.link_delay.period, T, "link_delay.period", delay=sc.link_delay.delay)
        check_delay(sc.link_delay.delay, T, "link_delay.delay", duration_key(duration))
    graph = make_graph(sc)
    law = make_law(sc, graph)
    return graph, law


def load_formation(filename=None, *, data=None) -> FormationScenario:
    """Load and validate a formation file (or YAML text ``data``); FormationScenarioError
    (exit 2) naming the file and the key."""
    from .scenario import _first_line, locate_schema_error
    from .validation import check_yaml_document, read_scenario_text
    from .vehicles import dump_yaml, load_yaml
    where = str(filename) if filename is not None else "<yaml string>"
    try:
        if filename is not None:
            text = read_scenario_text(filename)
        else:
            text = data
            check_yaml_document(text, where)
        if not is_formation_scenario_text(text):
            raise InputError(f"{where}: is not a formation scenario (no top-level "
                             "'vehicles:' list, nor 'count:' with 'template:')")
        doc = expand_document(load_yaml(text),
                              Path(filename).parent if filename is not None else None)
        text = dump_yaml(doc)
    except FormationScenarioError:
        raise
    except InputError as e:
        msg = str(e)
        raise FormationScenarioError(msg if msg.startswith(where) else f"{where}: {msg}") \
            from e
    try:
        sc = yaml_load_typed(schema=FormationScenario, data=text)
    except Exception as e:  # noqa: BLE001 - yaml_load_typed raises RuntimeError/ValueError
        located = locate_schema_error(text, FormationScenario)
        raise FormationScenarioError(f"{where}: {located or _first_line(e)}") from e
    try:
        validate_formation(sc)
    except InputError as e:
        raise FormationScenarioError(f"{where}: {e}") from e
    return sc


def formation_key(sc: FormationScenario) -> str:
    """What determines a formation's generated code: the scenario's YAML without its name,
    description, initial states and run settings."""
    from pydrake.common.yaml import yaml_dump_typed
    s = copy.deepcopy(sc)
    s.name, s.description, s.simulation = "", "", Simulation()
    for m in s.vehicles:
        m.initial = FormationInitial()
    if s.link_delay is not None:
        # the link holds stay Drake systems (not compiled): their period and delay do not
        # enter the generated code, only that the links are held
        s.link_delay = LinkDelay(1.0, 0.0)
    return "formation\n" + yaml_dump_typed(s)


# -- building ---------------------------------------------------------------------------

def formation_vehicles(sc: FormationScenario):
    """The :class:`~se3drake.formation_loop.FormationVehicle` specifications."""
    from .formation_loop import FormationVehicle
    return [FormationVehicle(float(m.vehicle.mass), np.asarray(m.vehicle.inertia, dtype=float),
                             m.tracker, m.extraction, m.vehicle.representation,
                             float(m.k_manifold)) for m in sc.vehicles]


def link_hold(sc):
    from .sample_and_hold import SampleAndHold
    if sc.link_delay is None:
        return None
    return SampleAndHold(period=float(sc.link_delay.period), delay=float(sc.link_delay.delay))


def initial_states(sc: FormationScenario):
    """Per vehicle (x, v, attitude, Omega) for FormationLoop.set_initial_states."""
    return [(np.asarray(m.initial.position, float), np.asarray(m.initial.velocity, float),
             initial_attitude(m), np.asarray(m.initial.angular_velocity, float))
            for m in sc.vehicles]


def make_builder(sc, graph, law, log=True, link_delay="scenario", log_period=None,
                 progress=None, stream=None):
    """``make(builder)`` for compile_loop: the formation loop, with control loggers
    (``control_loggers`` on the handle) when ``log``; ``progress``: the build's
    ``building formation: vehicle k/N`` lines (:func:`build_formation_loop`)."""
    from pydrake.systems.primitives import LogVectorOutput
    from .formation_loop import build_formation_loop
    vehicles = formation_vehicles(sc)
    hold = link_hold(sc) if link_delay == "scenario" else link_delay
    lp = float(sc.simulation.log_period if log_period is None else log_period)

    def make(builder=None):
        from pydrake.systems.framework import DiagramBuilder
        own = builder is None
        b = DiagramBuilder() if own else builder
        loop = build_formation_loop(vehicles, graph, law, reference=sc.reference, builder=b,
                                    log=log, link_delay=hold, log_period=lp,
                                    progress=progress, stream=stream)
        loop.control_loggers = []
        if log:
            for i, tk in enumerate(loop.trackers):
                lg = LogVectorOutput(tk.GetOutputPort("control"), b, lp)
                lg.set_name(f"vehicle_{i}/control_logger")
                loop.control_loggers.append(lg)
        if own:
            loop.diagram = b.Build()
            loop.diagram.set_name("formation_loop")
        return loop
    return make


class FormationRunner:
    """A formation's loop ready to simulate with either backend: ``diagram``, ``loop``
    (the handle: loggers), :meth:`initialize` and :meth:`positions`."""

    def __init__(self, sc, graph, law, backend=None, log=True, link_delay="scenario",
                 stream=None, progress=None):
        stream = sys.stderr if stream is None else stream
        from .simulate import check_backend
        self.scenario, self.graph, self.law = sc, graph, law
        self.backend = check_backend(backend or sc.simulation.backend)
        # progress: the build's and the compilation's lines (after ~2 s by default)
        make = make_builder(sc, graph, law, log=log, link_delay=link_delay,
                            progress=progress, stream=stream)
        self.compiled = None
        if self.backend == "compiled":
            from .compiled import CompileError, compile_loop
            hold = link_hold(sc) if link_delay == "scenario" else link_delay
            key = formation_key(sc) + f"\nlog: {log}\nheld: {hold is not None}\n"
            try:
                self.compiled = compile_loop(make, key=key, progress=progress)
            except CompileError as e:
                stream.write(f"se3drake: {e}; running the diagram backend instead\n")
                self.backend = "diagram"
        if self.compiled is not None:
            self.loop, self.diagram = self.compiled.handle, self.compiled.diagram
            self.plants = self.compiled.reference.plants
        else:
            self.loop = make()
            self.diagram = self.loop.diagram
            self.plants = self.loop.plants
        self.n = len(self.plants)

    def initialize(self, ctx, states):
        """Write the vehicles' states (and the link holds) into a root context."""
        if self.compiled is not None:
            cl = self.compiled
            rctx = cl.reference_diagram.CreateDefaultContext()
            native = cl.reference.set_initial_states(rctx, states)
            cl.set_state_from(rctx, ctx)
            return native
        return self.loop.set_initial_states(ctx, states)

    def plant_state(self, i, ctx):
        if self.compiled is not None:
            return self.compiled.state_of(f"vehicle_{i}/plant", ctx)
        return self.plants[i].GetMyContextFromRoot(ctx).get_continuous_state_vector() \
            .CopyToVector()

    def positions(self, ctx):
        return np.array([self.plant_state(i, ctx)[0:3] for i in range(self.n)])


def configure(simulator, sim):
    ResetIntegratorFromFlags(simulator, sim.integrator, sim.max_step)
    try:
        simulator.get_mutable_integrator().set_target_accuracy(sim.accuracy)
    except RuntimeError:
        pass


def reference_position(sc, t):
    """x_d(t) (3,) or (K, 3) for an array of times (the target without a reference)."""
    if sc.reference is None:
        x = np.asarray(sc.target.position, dtype=float)
        return x if np.ndim(t) == 0 else np.tile(x, (len(t), 1))
    if np.ndim(t) == 0:
        return np.asarray(sc.reference.jet(float(t))[0:3], dtype=float)
    return np.array([np.asarray(sc.reference.jet(float(s))[0:3], dtype=float) for s in t])


def _errors(X, P, ref):
    """Per-sample per-vehicle distance to the place in the formation: (K, N)."""
    return np.linalg.norm(X - P[None] - ref[:, None, :], axis=2)


@dataclass
class FormationRunResult:
    scenario: FormationScenario
    graph: object
    law: object
    t: np.ndarray
    states: list            # per vehicle (K, native) plant states
    x: np.ndarray           # (K, N, 3)
    v: np.ndarray
    R: np.ndarray           # (K, N, 3, 3)
    w: np.ndarray           # (K, N, 3)
    u: np.ndarray           # (K, N, 4)
    wall_time_s: float
    steps: int
    status: str = "completed"
    status_reason: Optional[str] = None
    budget: bool = False
    requested_duration: Optional[float] = None
    backend: str = "compiled"

    @property
    def formation_errors(self):
        """(K, N): each vehicle's distance to its place x_d(t) + p_i."""
        ref = reference_position(self.scenario, self.t)
        return _errors(self.x, self.law.offset_array, np.atleast_2d(ref))


def run_formation(sc: FormationScenario, duration=None, backend=None, *, partial=True,
                  max_wall_time=None, progress=None, stream=None, states=None,
                  graph=None, law=None, runner=None, log=True) -> FormationRunResult:
    """Simulate a formation under a :class:`~se3drake.watch.RunWatch` (divergence: the
    formation error past ``divergence_factor * max(initial error, 1 m)``).

    Args:
        duration: overrides ``simulation.duration``.
        backend: ``compiled`` (default from the file) or ``diagram``.
        partial: an early end (a singular configuration, divergence, a budget, Ctrl-C)
            returns what was logged with its status instead of raising.
        states: initial states overriding the file's (Monte Carlo).
        runner: a :class:`FormationRunner` to reuse (its backend).
    """
    from .simulate import check_duration
    from .watch import RunWatch, advance, conclude
    if graph is None or law is None:
        graph, law = validate_formation(sc, duration=duration)
    sim = sc.simulation
    T = check_duration(float(sim.duration if duration is None else duration),
                       "simulation.duration" if duration is None else "duration")
    runner = runner or FormationRunner(sc, graph, law, backend=backend, stream=stream,
                                       progress=progress)
    simulator = Simulator(runner.diagram)
    configure(simulator, sim)
    ctx = simulator.get_mutable_context()
    runner.initialize(ctx, initial_states(sc) if states is None else states)
    P = law.offset_array

    def ferr(c):
        X = runner.positions(c)
        ref = reference_position(sc, c.get_time())
        return np.array([float(np.max(np.linalg.norm(X - P - ref, axis=1))), 0.0, 0.0])
    e0 = ferr(ctx)
    watch = RunWatch(T, position=ferr, target=np.zeros(3), x0=e0,
                     divergence_factor=sim.divergence_factor,
                     stop_on_divergence=sim.stop_on_divergence,
                     max_wall_time=sim.max_wall_time if max_wall_time is None
                     else max_wall_time, max_steps=sim.max_steps, progress=progress,
                     stream=stream, max_log_memory=sim.max_log_memory)
    def reword(why):
        return why.replace("position error", "formation error")

    def states(c):
        return np.concatenate([runner.plant_state(i, c) for i in range(runner.n)])
    failure = advance(simulator, T, watch, states, reword=reword)
    status, reason, budget = conclude(failure, watch, partial, reword=reword)
    res = collect(sc, graph, law, runner, ctx, watch.wall,
                  simulator.get_integrator().get_num_steps_taken(), T) if log else \
        FormationRunResult(sc, graph, law, np.array([ctx.get_time()]),
                           [runner.plant_state(i, ctx)[None] for i in range(runner.n)],
                           runner.positions(ctx)[None], None, None, None, None, watch.wall,
                           simulator.get_integrator().get_num_steps_taken(),
                           requested_duration=T, backend=runner.backend)
    res.status, res.status_reason, res.budget = status, reason, budget
    return res


def collect(sc, graph, law, runner, ctx, wall, steps, T):
    """The run's logs as a :class:`FormationRunResult`."""
    loop = runner.loop
    logs = [lg.FindLog(ctx) for lg in loop.loggers]
    ulogs = [lg.FindLog(ctx) for lg in loop.control_loggers]
    K = min([lg.num_samples() for lg in logs] + [lg.num_samples() for lg in ulogs])
    t = logs[0].sample_times()[:K].copy()
    states, X, V, R, W, U = [], [], [], [], [], []
    for i, plant in enumerate(runner.plants):
        S = logs[i].data()[:, :K].T.copy()
        states.append(S)
        X.append(S[:, 0:3])
        V.append(S[:, 3:6])
        W.append(S[:, -3:])
        with np.errstate(all="ignore"):
            if plant.representation == "rotation_matrix":
                Ri = S[:, 6:15].reshape(-1, 3, 3)
            else:
                Ri = np.array([plant.rotation_from_state(s) for s in S]).reshape(-1, 3, 3)
        R.append(Ri)
        U.append(ulogs[i].data()[:, :K].T.copy())
    st = lambda A: np.stack(A, axis=1)  # noqa: E731
    return FormationRunResult(sc, graph, law, t, states, st(X), st(V), st(R), st(W), st(U),
                              wall, steps, requested_duration=T, backend=runner.backend)


# -- outputs ------------------------------------------------------------------------------

def csv_columns(n):
    cols = ["t"]
    for i in range(n):
        p = f"v{i}_"
        cols += [p + f"x{k}" for k in (1, 2, 3)] + [p + f"v{k}" for k in (1, 2, 3)]
        cols += [p + f"R{a}{b}" for a in (1, 2, 3) for b in (1, 2, 3)]
        cols += [p + f"w{k}" for k in (1, 2, 3)] + [p + f"u{k}" for k in (1, 2, 3, 4)]
    return cols


def trajectory_table(res: FormationRunResult):
    K, n = res.x.shape[0], res.x.shape[1]
    blocks = [res.t[:, None]]
    for i in range(n):
        blocks += [res.x[:, i], res.v[:, i], res.R[:, i].reshape(K, 9), res.w[:, i],
                   res.u[:, i]]
    return csv_columns(n), np.hstack(blocks)


def summarize_formation(res: FormationRunResult):
    """The keys of summary.json."""
    from .simulate import run_keys
    from .formation import min_separation
    sc = res.scenario
    n = len(sc.vehicles)
    tol = float(sc.simulation.target_tolerance or CONVERGED_M)
    out = {"scenario": sc.name, "kind": "formation", "num_vehicles": n,
           "duration_s": float(res.t[-1]) if len(res.t) else 0.0}
    if len(res.t):
        with np.errstate(all="ignore"):
            E = res.formation_errors
            fe = E.max(axis=1)
            d, k, pair = min_separation(res.x)
            tilt = np.degrees(np.arccos(np.clip(res.R[:, :, 2, 2], -1, 1)))
            out.update({
                "final_formation_error_m": float(fe[-1]),
                "initial_formation_error_m": float(fe[0]),
                "max_formation_error_m": float(fe.max()),
                "final_error_per_vehicle_m": [float(e) for e in E[-1]],
                "converged": bool(fe[-1] < tol),
                "convergence_tolerance_m": tol,
                "settling_time_s": _settling(res.t, fe, tol),
                "min_separation_m": float(d),
                "min_separation_pair": [int(pair[0]), int(pair[1])],
                "min_separation_time_s": float(res.t[k]),
                "max_tilt_deg": float(np.nanmax(tilt)),
                "final_tilt_deg": [float(a) for a in tilt[-1]],
                "max_thrust_N": [float(a) for a in np.nanmax(res.u[:, :, 0], axis=0)],
                "max_torque_Nm": [float(a) for a in
                                  np.nanmax(np.linalg.norm(res.u[:, :, 1:4], axis=2), axis=0)],
            })
    else:
        out.update({k: None for k in ("final_formation_error_m", "min_separation_m",
                                      "max_formation_error_m", "converged")})
    ev = res.graph.eigenvalues()
    out.update({
        "graph_eigenvalues": [[float(z.real), float(z.imag)] for z in
                              sorted(ev, key=lambda z: (z.real, z.imag))],
        "unit_tree": bool(res.graph.is_unit_tree()),
        "link_delay": (None if sc.link_delay is None else
                       {"period_s": float(sc.link_delay.period),
                        "delay_s": float(sc.link_delay.delay)}),
        **run_keys(res, sc.simulation),
    })
    return out


def _settling(t, fe, tol):
    """First time after which the formation error stays below tol (None if never)."""
    above = np.flatnonzero(~(fe < tol))
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return None
    return float(t[above[-1] + 1])


def plot_formation_run(out_dir, res: FormationRunResult, name="formation.png"):
    """Every path in three views (top x1-x2, side x1-x3, front x2-x3; x3 down drawn up)
    with the places in the formation at the end, and the formation error (log scale)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(9.0, 7.0), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    X = res.x
    n = X.shape[1]
    ref_end = reference_position(res.scenario, res.t[-1])
    places = res.law.offset_array + ref_end
    colors = [f"C{i % 10}" for i in range(n)]
    views = ((0, 1, "x1 (m)", "x2 (m)", "top view"), (0, 2, "x1 (m)", "-x3 (m, up)",
                                                      "side view"),
             (1, 2, "x2 (m)", "-x3 (m, up)", "front view"))
    for k, (a, b, la, lb, title) in enumerate(views):
        ax = fig.add_subplot(2, 2, k + 1)
        sb = -1.0 if b == 2 else 1.0
        for i in range(n):
            ax.plot(X[:, i, a], sb * X[:, i, b], color=colors[i], lw=1.0, label=f"vehicle {i}")
            ax.plot(X[0, i, a], sb * X[0, i, b], "o", color=colors[i], ms=4)
            ax.plot(places[i, a], sb * places[i, b], "x", color="k", ms=6)
        ax.set_xlabel(la)
        ax.set_ylabel(lb)
        ax.set_title(title, fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        if k == 0:
            ax.legend(fontsize=7, loc="best")
    ax = fig.add_subplot(2, 2, 4)
    E = res.formation_errors
    for i in range(n):
        ax.semilogy(res.t, np.maximum(E[:, i], 1e-12), color=colors[i], lw=0.8, alpha=0.7)
    ax.semilogy(res.t, np.maximum(E.max(axis=1), 1e-12), color="k", lw=1.4,
                label="max over vehicles")
    ax.axhline(float(res.scenario.simulation.target_tolerance or CONVERGED_M), color="0.5",
               ls="--", lw=0.8, label="tolerance")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance to place (m)")
    ax.set_title("formation error", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle(f"{res.scenario.name}: o start, x place at the end")
    path = Path(out_dir) / name
    fig.savefig(path, format="png")
    return [path]


def write_formation_outputs(res: FormationRunResult, out_dir, plots=True, meshcat=False,
                            force=False, stream=None, csv=True, extra=None):
    """trajectory.csv (unless ``csv`` is False), summary.json (last, strict JSON),
    formation.png and with ``meshcat`` animation.html, staged and renamed into place;
    ``extra``: {file name: text} written beside them (the same staging)."""
    stream = sys.stderr if stream is None else stream
    from .scenario import _first_line
    from .simulate import csv_text, output_dir
    out = output_dir(out_dir, force)
    try:
        files = ["summary.json"]
        if csv:
            cols, data = trajectory_table(res)
            out.write_text("trajectory.csv", csv_text(cols, data))
            files.insert(0, "trajectory.csv")
        for name, text in (extra or {}).items():
            out.write_text(name, text)
            files.append(name)
        summary = summarize_formation(res)
        if plots and len(res.t) >= 2:
            try:
                for p in plot_formation_run(out.staging, res):
                    out.adopt(Path(p).name)
                    files.append(Path(p).name)
            except Exception as e:  # noqa: BLE001 - a figure is not worth the run's data
                summary["plot_error"] = f"{type(e).__name__}: {_first_line(e)}"
                stream.write(f"se3drake: formation.png not drawn ({summary['plot_error']})\n")
        if meshcat:
            ok = np.all(np.isfinite(res.x), axis=(1, 2)) & np.all(
                np.isfinite(res.R), axis=(1, 2, 3)) & np.all(np.isfinite(res.u[:, :, 0]),
                                                             axis=1)
            if ok.sum() >= 2:
                from .animation import write_formation_animation
                sc = res.scenario
                try:
                    write_formation_animation(
                        out.staging / "animation.html", res.t[ok], res.x[ok], res.R[ok],
                        thrust=res.u[ok, :, 0], title=sc.name,
                        hover_thrust=[m.vehicle.mass * m.vehicle.gravity
                                      for m in sc.vehicles])
                    out.adopt("animation.html")
                    files.append("animation.html")
                except Exception as e:  # noqa: BLE001
                    summary["animation_error"] = f"{type(e).__name__}: {_first_line(e)}"
                    stream.write(f"se3drake: animation.html not written "
                                 f"({summary['animation_error']})\n")
            else:
                summary["animation_error"] = "fewer than two finite logged samples"
        summary["files"] = files
        out.write_json("summary.json", summary)
        out.commit(summary_name="summary.json")
    finally:
        out.discard()
    return summary


PRINTED_KEYS = ("status", "num_vehicles", "final_formation_error_m", "converged",
                "settling_time_s", "min_separation_m", "min_separation_pair",
                "min_separation_time_s", "max_tilt_deg", "wall_time_s")


def load_checked(args):
    """The scenario of ``args.scenario`` with ``--duration`` checked: (sc, graph, law)."""
    sc = load_formation(args.scenario)
    duration = getattr(args, "duration", None)
    try:
        graph, law = validate_formation(sc, duration=duration)
    except InputError as e:
        raise FormationScenarioError(f"{args.scenario}: {e}") from e
    return sc, graph, law


def simulate_command(args) -> int:
    """``se3drake simulate`` on a formation file: validate, prepare ``--out``, run, write,
    print the summary; returns the exit code."""
    from .cli import exit_code
    from .outputs import prepare, strict_json
    sc, graph, law = load_checked(args)
    out = prepare(getattr(args, "out", "out"), force=getattr(args, "force", False))
    duration = getattr(args, "duration", None)
    T = sc.simulation.duration if duration is None else duration
    print(f"se3drake: running formation {sc.name} ({len(sc.vehicles)} vehicles, "
          f"graph {sc.graph.kind}) for {T:g} s", file=sys.stderr)
    res = run_formation(sc, duration=duration, backend=getattr(args, "backend", None),
                        partial=True, max_wall_time=getattr(args, "max_wall_time", None),
                        progress=True if getattr(args, "progress", False) else None,
                        graph=graph, law=law)
    summary = write_formation_outputs(res, out, plots=not getattr(args, "no_plots", False),
                                      meshcat=getattr(args, "meshcat", False))
    print(strict_json({k: summary.get(k) for k in PRINTED_KEYS}), end="")
    print(f"se3drake: wrote {', '.join(summary['files'])} to {out.path}", file=sys.stderr)
    if res.status != "completed":
        print(f"se3drake simulate: run {res.status}: {res.status_reason}", file=sys.stderr)
    elif res.status_reason:
        print(f"se3drake simulate: warning: {res.status_reason}", file=sys.stderr)
    return exit_code(res.status, res.budget)


def show_command(args) -> int:
    """``se3drake show-scenario`` on a formation file: the expanded, typed scenario."""
    from pydrake.common.yaml import yaml_dump_typed
    sc = load_formation(args.scenario)
    print(yaml_dump_typed(sc), end="")
    return 0
