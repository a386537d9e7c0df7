"""One member of a formation as a loop of its own: :func:`add_member`, :func:`member_key`.

The formation of :func:`~se3drake.loops.formation_loop.build_formation_loop` couples its
vehicles through the one team block ``formation``.  Vehicle i alone is its plant,
state split, attitude extraction and tracker, wired as there, with its share of the
first stage, a :class:`~se3drake.blocks.formation.member_system.FormationMemberController`
(``{prefix}formation``), whose coupling inputs are what i receives of its neighbours
(their (x, v), live or held, and with live links their accelerations and jerks) and the
run-time numbers ``offsets`` (:meth:`FormationLaw.member_offsets`).  :func:`add_member`
adds those blocks and leaves the coupling inputs to the caller, who wires them to the
neighbours' outputs or, to trace one member (:mod:`se3drake.run.compiled_formation`), to
stand-ins.

:func:`member_key` is the member's *structure*: everything that enters its blocks except
the offsets and the initial state (vehicle, laws, gains, its weights and pinning, the
links' kind, whether there is a reference).  Members with the same key are the same
program with other numbers on ``offsets``.

::

    {prefix}plant --state--> {prefix}state_split --(x, v)--> {prefix}formation --tx_jet-->
        {prefix}extraction --> {prefix}tracker --control--> {prefix}plant
    (coupling: {prefix}formation's neighbour_{k}/..., offsets; its acceleration, jerk)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydrake.systems.primitives import Demultiplexer

from se3drake.blocks.control.attitude_stabilizer import thrust_law_of
from se3drake.blocks.formation.member_system import FormationMemberController
from se3drake.loops.formation_loop import as_vehicle, vehicle_blocks


@dataclass
class MemberBlocks:
    """The blocks :func:`add_member` added (``controller``: the member's
    FormationMemberController, whose coupling inputs the caller connects)."""
    plant: Any
    split: Any
    extraction: Any
    tracker: Any
    controller: Any


def add_member(builder, i, vehicle, law, *, prefix, reference_port=None, heading_port=None,
               held_links=False):
    """Add vehicle ``i``'s blocks (named ``{prefix}plant``, ``{prefix}state_split``,
    ``{prefix}extraction``, ``{prefix}tracker``, ``{prefix}formation``) to ``builder``,
    wired inside; ``reference_port`` feeds the controller's reference (tracking) and
    ``heading_port`` a YawReference heading's yaw.  Returns :class:`MemberBlocks`."""
    v = as_vehicle(vehicle, i)
    plant, ex, tk = vehicle_blocks(i, v, law, reference_port is not None)
    weights, pinning = law.member_weights(i)
    ctrl = FormationMemberController(law.member_gains(), weights, pinning, plant.mass,
                                     thrust_law_of(tk), reference_input=reference_port
                                     is not None, held_links=held_links)
    split = Demultiplexer([6, plant.num_states - 6])
    for sys, name in ((plant, "plant"), (ex, "extraction"), (tk, "tracker"),
                      (ctrl, "formation"), (split, "state_split")):
        sys.set_name(prefix + name)
        builder.AddSystem(sys)
    b = builder
    b.Connect(plant.GetOutputPort("state"), split.get_input_port(0))
    b.Connect(split.get_output_port(0), ctrl.GetInputPort("translational_state"))
    b.Connect(plant.GetOutputPort("rotational_state"), ctrl.GetInputPort("rotational_state"))
    b.Connect(ctrl.GetOutputPort("tx_jet"), ex.GetInputPort("tx_jet"))
    b.Connect(ex.GetOutputPort("attitude_reference"), tk.GetInputPort("attitude_reference"))
    att = "quaternion_state" if tk.representation == "quaternion" else "rotational_state"
    b.Connect(plant.GetOutputPort(att), tk.GetInputPort("attitude_state"))
    b.Connect(tk.GetOutputPort("control"), plant.GetInputPort("control"))
    if reference_port is not None:
        b.Connect(reference_port, ctrl.GetInputPort("reference"))
    if ex.yaw_input:
        b.Connect(heading_port, ex.GetInputPort("heading_reference"))
    return MemberBlocks(plant, split, ex, tk, ctrl)


def describe(value) -> str:
    """A text that determines a law's or a number's effect on the generated code: a
    dataclass by type and fields (recursively), numbers in full precision."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = ", ".join(f"{f.name}={describe(getattr(value, f.name))}"
                           for f in dataclasses.fields(value))
        return f"{type(value).__module__}.{type(value).__qualname__}({fields})"
    if isinstance(value, np.ndarray):
        return f"array({describe(value.tolist())})"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(describe(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{describe(k)}: {describe(v)}" for k, v in
                               sorted(value.items(), key=lambda kv: repr(kv[0]))) + "}"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return repr(value)


def member_key(vehicle, law, i, *, reference_input=False, held_links=False) -> str:
    """Member ``i``'s structure (module doc): equal keys, one program."""
    v = as_vehicle(vehicle, i)
    tk, ex, rep = v.laws()
    inertia = None if v.inertia is None else np.asarray(v.inertia, dtype=float)
    weights, pinning = law.member_weights(i)
    return describe({"mass": float(v.mass), "inertia": inertia, "representation": rep,
                     "k_manifold": float(v.k_manifold), "tracker": tk, "extraction": ex,
                     "gains": [np.asarray(g, dtype=float) for g in law.member_gains()],
                     "weights": weights, "pinning": pinning,
                     "reference": bool(reference_input), "held": bool(held_links)})
