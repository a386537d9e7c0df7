"""Formation scenarios: N vehicles, a communication graph and the formation law of
:mod:`se3drake.blocks.formation.law`, as one YAML file (schema, validation, run, outputs).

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
    reference: !Circle {...}                 # a reference law x_d(t) (se3drake.blocks.reference.analytic)
    link_delay: {period: 0.05, delay: 0.1}   # optional: a sample-and-hold on every link
    simulation: {duration: 20.0}             # the single scenarios' Simulation

Each entry: ``vehicle`` (mass, inertia 3x3, gravity, representation; or a vehicle file's
name/path, :mod:`se3drake.scenarios.vehicles`; the file's actuator and drag are not used: a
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
:class:`~se3drake.core.errors.InputError` naming the file and the key): every number
finite, masses and gravity > 0 (one g for the team), inertias physical, attitudes on
SO(3), block pairings (extraction and tracker representations, quaternion trackers on
quaternion plants), the graph (indices, weights, reachability from the pinned set), the
law's conditions (Section 5.1, Theorem 4.3.1 (i) with the reference's peak acceleration,
Ren's condition per eigenvalue of L + B), the link delay and the run settings.

:func:`run_formation` runs the compiled loop (one program per distinct member,
:func:`se3drake.run.compiled_formation.compile_formation`) under a
:class:`~se3drake.run.watch.RunWatch` whose divergence measure is the formation error.
:func:`write_formation_outputs` writes ``trajectory.csv`` (t, then per vehicle
``v{i}_x1..3, v{i}_v1..3, v{i}_R11..R33, v{i}_w1..3, v{i}_u1..u4``), ``summary.json``,
``formation.png`` and with ``--meshcat`` ``animation.html`` (every vehicle).
"""

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

import numpy as np
from pydrake.common.yaml import yaml_load_typed

from se3drake.blocks.control.attitude_extraction import QuaternionExtraction, RotationExtraction
from se3drake.blocks.control.attitude_stabilizer import ModifiedTrace, QuaternionPD
from se3drake.blocks.control.euler_attitude import EulerExtraction, EulerTracker
from se3drake.blocks.control.geometric_tracker import LeeGeometric
from se3drake.blocks.control.heading import ConstantHeading, LookAtPoint, YawReference  # noqa: F401 (YAML tags)
from se3drake.blocks.formation.graph import Graph
from se3drake.blocks.formation.law import FormationLaw
from se3drake.blocks.reference.analytic import Circle, FigureEight, Helix, Hover
from se3drake.blocks.reference.waypoints import Waypoints
from se3drake.blocks.vehicle.vehicle_plant import REPRESENTATIONS
from se3drake.core.errors import InputError
from se3drake.core.geometry import (
    check_rotation,
    check_unit_quaternion,
    euler_to_rotation,
    quat_to_rotation,
)
from se3drake.core.limits import check_magnitude
from se3drake.scenarios.common import Simulation, Vehicle, _first_line, locate_schema_error
from se3drake.scenarios.kinds import is_formation_scenario_text
from se3drake.scenarios.validation import (
    BACKENDS,
    check_block,
    MAGNITUDE_UNITS,
    check_delay,
    check_events,
    check_inertia,
    check_numbers,
    check_positive,
    check_simulation,
    check_yaml_document,
    duration_key,
    read_scenario_text,
)
from se3drake.scenarios.vehicles import dump_yaml, expand_vehicle, load_yaml, reference_error


# -- schema ---------------------------------------------------------------------------

@dataclass
class FormationInitial:
    """A member's initial state; ``attitude`` (rows), ``euler`` or ``quaternion``.

    Defaults (a key the file omits): at the origin, upright (none of ``attitude``,
    ``euler``, ``quaternion``: the identity) and at rest (zero velocity and rate)."""
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    attitude: Optional[list[list[float]]] = None
    euler: Optional[list[float]] = None
    quaternion: Optional[list[float]] = None
    angular_velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class FormationMember:
    """One vehicle of the formation.  Defaults (a key the entry omits): Table 5.1's
    vehicle, :class:`FormationInitial`'s state (upright, at rest), offset 0, the
    rotation-matrix extraction and tracker (5.3) with their defaults, k_manifold 10."""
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
    """N vehicles on a graph (module doc).  Defaults (a key the file omits): ``name`` the
    file's stem (``formation`` for YAML text without a file), ``description`` empty, a
    leader-follower graph, the gains of Table 5.2, the target at the origin, no
    reference, no link delay, the single scenarios' run settings."""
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


# -- the document before the schema: templates and vehicle files ----------------------

def _merge(base, over):
    """Deep merge of YAML documents: mappings merged key by key (a tagged mapping with a
    different tag replaces the base), anything else replaced."""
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
            raise InputError(reference_error(f"vehicles[{k}].vehicle", ex)) from ex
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
    """The :class:`~se3drake.blocks.formation.graph.Graph` of a scenario (InputError naming the key)."""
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
    """The :class:`~se3drake.blocks.formation.law.FormationLaw` (InputError naming the key)."""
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
        check_block(m.extraction, f"{key}.extraction")
        check_block(m.tracker, f"{key}.tracker")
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
    if filename is not None and "name" not in doc:
        sc.name = Path(filename).stem            # a file without a name: its stem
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


def initial_states(sc: FormationScenario):
    """Per vehicle (x, v, attitude, Omega) for FormationLoop.set_initial_states."""
    return [(np.asarray(m.initial.position, float), np.asarray(m.initial.velocity, float),
             initial_attitude(m), np.asarray(m.initial.angular_velocity, float))
            for m in sc.vehicles]


def reference_position(sc, t):
    """x_d(t) (3,) or (K, 3) for an array of times (the target without a reference)."""
    if sc.reference is None:
        x = np.asarray(sc.target.position, dtype=float)
        return x if np.ndim(t) == 0 else np.tile(x, (len(t), 1))
    if np.ndim(t) == 0:
        return np.asarray(sc.reference.jet(float(t))[0:3], dtype=float)
    return np.array([np.asarray(sc.reference.jet(float(s))[0:3], dtype=float) for s in t])
