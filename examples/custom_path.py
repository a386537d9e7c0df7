"""A user-defined closed path in a few lines: a rounded rectangle (superellipse
(x1/12)^4 + (x2/6)^4 = 1) at x3 = 15 m, speed 2 m/s, constant yaw 0.2 rad.

    python examples/custom_path.py      (SE3DRAKE_EXAMPLES_QUICK=1: 3 s of flight, not 30 s)

h1, h2, alpha and beta are plain numpy callables of x; ``sample`` is a rough
parametrisation of C (projected onto it).  The controller derives every Lie
derivative exactly from these callables.
"""
import os

import numpy as np
from pydrake.systems.analysis import Simulator

import se3drake as s
from se3drake.blocks.path_following.law import ManifoldMap, PathFollowingLaw
from se3drake.loops.path_following_loop import build_path_following_loop, set_loop_state
from se3drake.blocks.path_following.paths import PathSpec, acceleration_bound

QUICK = os.environ.get("SE3DRAKE_EXAMPLES_QUICK", "") not in ("", "0")   # shorter runs (the tests)

# C: (x1/12)^4 + (x2/6)^4 = 1 at x3 = 15 (a rounded rectangle); speed 2 m/s; yaw 0.2 rad.
path = PathSpec(h1=lambda x: (x[0] / 12.0) ** 4 + (x[1] / 6.0) ** 4 - 1.0,
                h2=lambda x: x[2] - 15.0,
                alpha=lambda x: 2.0 + 0.0 * x[0],
                beta=lambda x: 0.2 + 0.0 * x[0],
                sample=lambda u: np.array([12 * np.cos(2 * np.pi * u), 6 * np.sin(2 * np.pi * u),
                                           15.0]),
                name="superellipse")
print("Remark 3.2.1 bound:", acceleration_bound(path))

law = PathFollowingLaw(path, mass=2.0, poles=dict(path=[-1, -1.5, -2, -2.5],
                                                  speed=[-1, -1.5, -2], yaw=[-2, -3]))
plant = s.VehiclePlant(mass=2.0, representation="euler")
loop = build_path_following_loop(plant, law)
sim = Simulator(loop.diagram)
ctx = sim.get_mutable_context()
chi0 = ManifoldMap(path)([12.0, 0.0, 15.0])   # on Gamma* ...
chi0[0:3] += [1.0, 0.5, -1.0]                  # ... then displaced 1.5 m off the path
set_loop_state(loop, ctx, chi0)
sim.get_mutable_integrator().set_target_accuracy(1e-6)
sim.AdvanceTo(3.0 if QUICK else 30.0)
h = loop.loggers["outputs"].FindLog(ctx).data()[:, -1]
print("final (h1, h2, speed error, yaw error):", h)
