"""Build the thesis's closed loop (Figure 4.1) by hand with Drake's DiagramBuilder.

This is what ``se3drake.build_position_loop`` does for you: four systems and six
connections.  Run: python examples/build_by_hand.py  (SE3DRAKE_EXAMPLES_QUICK=1: 3 s, not 20 s)
"""

import os

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

import se3drake as s

QUICK = os.environ.get("SE3DRAKE_EXAMPLES_QUICK", "") not in ("", "0")   # shorter runs (the tests)

builder = DiagramBuilder()
plant = builder.AddSystem(s.VehiclePlant(mass=2.0, inertia=np.diag([1.2416] * 3)))
outer = builder.AddSystem(s.TranslationalController(
    s.NestedSaturation(M1=[2, 2, 2], M2=[5, 5, 5], K1=[1, 1, 1], K2=[1, 1, 1]),
    mass=2.0, target_position=[0.0, 0.0, 0.0]))
extract = builder.AddSystem(s.AttitudeExtractor(s.RotationExtraction(s.ConstantHeading([1, 0, 0]))))
track = builder.AddSystem(s.AttitudeTracker(s.ModifiedTrace(KR=200, KOmega=8),
                                            inertia=np.diag([1.2416] * 3)))

builder.Connect(plant.GetOutputPort("translational_state"), outer.GetInputPort("translational_state"))
builder.Connect(plant.GetOutputPort("rotational_state"), outer.GetInputPort("rotational_state"))
builder.Connect(outer.GetOutputPort("tx_jet"), extract.GetInputPort("tx_jet"))
builder.Connect(extract.GetOutputPort("attitude_reference"), track.GetInputPort("attitude_reference"))
builder.Connect(plant.GetOutputPort("rotational_state"), track.GetInputPort("attitude_state"))
builder.Connect(track.GetOutputPort("control"), plant.GetInputPort("control"))
logger = LogVectorOutput(plant.GetOutputPort("state"), builder)
diagram = builder.Build()

simulator = Simulator(diagram)
context = simulator.get_mutable_context()
# Thesis case 2: start upside down at (1, 1, 1).
plant.set_state(plant.GetMyContextFromRoot(context), position=[1, 1, 1],
                attitude=np.diag([1.0, -1.0, -1.0]))
simulator.get_mutable_integrator().set_target_accuracy(1e-4)
simulator.AdvanceTo(3.0 if QUICK else 20.0)

x = logger.FindLog(context).data()[0:3]
print(f"final position {np.round(x[:, -1], 6)}, worst distance {np.linalg.norm(x, axis=0).max():.2f} m")
