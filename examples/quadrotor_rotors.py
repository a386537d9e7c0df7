"""A quadrotor with its rotor dynamics (thesis Section 2.2): rotor speeds are states.

1. Plant + rotors as one block (``se3drake.blocks.vehicle.actuator.actuated_vehicle``), driven by
   four motor torques: more torque on rotors 1 and 3 yaws the body (the motors'
   reactions, the row (1, -1, 1, -1) of the thesis's mixing matrix).
2. The closed loop of Figure 4.1 with the rotors in it
   (``build_position_loop(..., actuator=Quadrotor())``): the tracker's u_d is
   allocated to motor torques, and the rotors settle at the hover speeds.

Run: python examples/quadrotor_rotors.py  (SE3DRAKE_EXAMPLES_QUICK=1: a 2 s closed loop, not 12 s)
"""

import os

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

import se3drake as s
from se3drake.blocks.vehicle.actuator import actuated_vehicle, hover_control
from se3drake.blocks.vehicle.quadrotor import Quadrotor

QUICK = os.environ.get("SE3DRAKE_EXAMPLES_QUICK", "") not in ("", "0")   # shorter runs (the tests)

rotors = Quadrotor()
hover = hover_control(2.0)                       # u = (m g, 0, 0, 0)
Omega0 = rotors.equilibrium_state(hover)         # 404 rad/s each
print("hover rotor speeds (rad/s):", np.round(Omega0, 1))

# -- 1. one block: motor torques in, vehicle out ---------------------------------
plant = s.VehiclePlant(mass=2.0, inertia=np.diag([1.2416] * 3))
vehicle = actuated_vehicle(plant, rotors)
b = DiagramBuilder()
b.AddSystem(vehicle)
tau = rotors.b * Omega0 ** 2 * np.array([1.02, 1.0, 1.02, 1.0])   # 2 % more on 1 and 3
src = b.AddSystem(ConstantVectorSource(tau))
b.Connect(src.get_output_port(), vehicle.GetInputPort("command"))
sim = Simulator(b.Build())
ctx = sim.get_mutable_context()
vehicle.actuator.set_actuator_state(vehicle.actuator.GetMyContextFromRoot(ctx), Omega0)
sim.AdvanceTo(1.0)
Omega = vehicle.actuator.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
w = plant.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()[15:18]
print("open loop, 1 s:  rotor speeds", np.round(Omega, 1), " yaw rate w3 = %.4f rad/s" % w[2])

# -- 2. the closed loop with the rotors in it ---------------------------------------
plant = s.VehiclePlant(mass=2.0, inertia=np.diag([1.2416] * 3))
loop = s.build_position_loop(
    plant, s.NestedSaturation(M1=[1, 1, 1], M2=[3, 3, 3]),
    s.RotationExtraction(s.ConstantHeading([1, 0, 0])), s.ModifiedTrace(KR=5.0, KOmega=5.0),
    target_position=[0.0, 0.0, -1.0], actuator=rotors)
sim = Simulator(loop.diagram)
ctx = sim.get_mutable_context()
plant.set_state(plant.GetMyContextFromRoot(ctx), position=[1.5, -1.0, 0.0])
loop.actuator.set_actuator_state(loop.actuator.GetMyContextFromRoot(ctx), Omega0)
T = 2.0 if QUICK else 12.0
sim.AdvanceTo(T)
x = plant.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()[0:3]
speeds = loop.loggers["actuator_state"].FindLog(ctx).data()
print(f"closed loop, {T:g} s: position", np.round(x, 4), " rotor speeds", np.round(speeds[:, -1], 1))
print("  rotor speed range over the flight (rad/s): %.0f .. %.0f" % (speeds.min(), speeds.max()))
