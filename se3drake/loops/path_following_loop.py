"""The path-following closed loop (Chapter 3): the plant and the PathFollowingController
wired into one diagram, and setting its initial state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from se3drake.blocks.path_following.controller import PathFollowingController


@dataclass
class PathFollowingLoop:
    diagram: object
    plant: object
    controller: object
    loggers: dict


def build_path_following_loop(plant, law, log=True, log_period=0.0, builder=None):
    """Diagram: Euler VehiclePlant <-> PathFollowingController, with loggers
    ``state`` (plant, 12), ``extension`` (zeta, zeta_dot), ``control`` (4), ``outputs`` (h).
    With ``builder`` the blocks are added to it and ``diagram`` is None."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput
    if plant.representation != "euler":
        raise ValueError("path following needs the Euler-angle plant (representation='euler')")
    b = DiagramBuilder() if builder is None else builder
    b.AddSystem(plant)
    plant.set_name("plant")
    ctrl = b.AddSystem(PathFollowingController(law))
    ctrl.set_name("controller")
    b.Connect(plant.GetOutputPort("state"), ctrl.GetInputPort("plant_state"))
    b.Connect(ctrl.GetOutputPort("control"), plant.GetInputPort("control"))
    loggers = {}
    if log:
        kw = {} if log_period <= 0 else dict(publish_period=log_period)
        loggers["state"] = LogVectorOutput(plant.GetOutputPort("state"), b, **kw)
        loggers["control"] = LogVectorOutput(ctrl.GetOutputPort("control"), b, **kw)
        loggers["outputs"] = LogVectorOutput(ctrl.GetOutputPort("path_outputs"), b, **kw)
    return PathFollowingLoop(b.Build() if builder is None else None, plant, ctrl, loggers)


def set_loop_state(loop, root_context, chi):
    """Set the 14-vector chi: plant (x, v, Phi, Omega) and controller (zeta, zeta_dot)."""
    chi = np.asarray(chi, dtype=float)
    loop.plant.GetMyContextFromRoot(root_context).SetContinuousState(chi[0:12])
    loop.controller.GetMyContextFromRoot(root_context).SetContinuousState(chi[12:14])
