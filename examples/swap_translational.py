"""Swap the translational stage: nested saturation (5.1) against a saturated PD.

The point of the thesis's Chapter 4: any stage can be replaced without touching
the others.  Here it is one argument.  Run: python examples/swap_translational.py
(SE3DRAKE_EXAMPLES_QUICK=1: 6 s runs, not 15 s)
"""

import os

import numpy as np
from pydrake.systems.analysis import Simulator

import se3drake as s

QUICK = os.environ.get("SE3DRAKE_EXAMPLES_QUICK", "") not in ("", "0")   # shorter runs (the tests)


def fly(translational):
    plant = s.VehiclePlant(mass=2.0, inertia=np.diag([1.2416] * 3))
    loop = s.build_position_loop(plant, translational,
                                 s.RotationExtraction(s.ConstantHeading([0, 1, 0])),
                                 s.ModifiedTrace())
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    plant.set_state(plant.GetMyContextFromRoot(ctx), position=[1, 1, 1])
    sim.AdvanceTo(6.0 if QUICK else 15.0)
    log = loop.loggers["state"].FindLog(ctx)
    err = np.linalg.norm(log.data()[0:3], axis=0)
    settled = log.sample_times()[np.nonzero(err >= 0.05)[0][-1] + 1]
    return err[-1], settled


for law in (s.NestedSaturation(), s.SaturatedPD(kx=[1, 1, 1], kv=[2, 2, 2], M=[5, 5, 5])):
    final, settled = fly(law)
    print(f"{type(law).__name__:17s} final error {final:.2e} m, settled at {settled:.2f} s")
