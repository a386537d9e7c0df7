"""The open loop a delay margin is computed on: the loop cut at the delayed channel,
linearised about hover.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.primitives import Linearize

from se3drake.blocks.vehicle.actuator import CONTROL_NAMES, hover_control
from se3drake.loops.position_loop import hover_command
from se3drake.run.simulate import build

# expm, zoh, zoh_expm, the simulation helpers and the writers (delay_margin_report, which
# does not import this module) are only re-exported: they were defined here first.
from se3drake.studies.sampled_data import sampled_data_matrix, spectrum
from se3drake.studies.stability import (
    analysis_scenario,
    linearizable,
    loop_bases,
    reduce_to_tangent,
    set_equilibrium,
    state_layout,
)


# --------------------------------------------------------------------------------------
# The continuous part of a scenario's loop, opened at the hold
# --------------------------------------------------------------------------------------

@dataclass
class OpenLoop:
    """The continuous part at hover, tangent-reduced (see module doc, 1).

    ``A, B, C, D``: ``dx/dt = A x + B w``, ``y = C x + D w`` in tangent coordinates;
    ``A_n``: the normal block (spurious); ``period``: h of the scenario's hold.
    """
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    A_n: np.ndarray
    period: float
    channels: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @classmethod
    def from_matrices(cls, A, B, C, D=None, period=1.0, channels=()):
        A = np.atleast_2d(np.asarray(A, dtype=float))
        B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
        m = B.shape[1]
        C = np.asarray(C, dtype=float).reshape(m, A.shape[0])
        D = np.zeros((m, m)) if D is None else np.asarray(D, dtype=float).reshape(m, m)
        return cls(A, B, C, D, np.zeros((0, 0)), float(period), list(channels), {})

    def matrix(self, delay, period=None):
        return sampled_data_matrix(self.A, self.B, self.C, self.D,
                                   self.period if period is None else period, delay)[0]

    def radius(self, delay, period=None):
        return spectrum(self.matrix(delay, period))[1]

    def continuous_closed_loop(self):
        """A + B (I - D)^-1 C: the loop with the hold replaced by a wire (h -> 0, d = 0)."""
        m = self.D.shape[0]
        return self.A + self.B @ np.linalg.solve(np.eye(m) - self.D, self.C)


def linearize_ports(diagram, context, input_port, output_port, equilibrium_tol=1e-8):
    """(A, B, C, D) of Drake's ``Linearize`` from one input port to one output port
    (names or ports; the context carries the operating point and the input's value)."""
    ip = diagram.GetInputPort(input_port) if isinstance(input_port, str) else input_port
    op = diagram.GetOutputPort(output_port) if isinstance(output_port, str) else output_port
    lin = Linearize(diagram, context, input_port_index=ip.get_index(),
                    output_port_index=op.get_index(),
                    equilibrium_check_tolerance=equilibrium_tol)
    return (np.array(lin.A()), np.array(lin.B()), np.array(lin.C()), np.array(lin.D()))


def build_cut_loop(scenario, log=False):
    """The scenario's loop opened at its sample-and-hold: :func:`se3drake.run.simulate.build`'s
    loop (every key of the scenario: the drag, the controller's model, a centre-of-mass
    offset, ...), cut there."""
    return build(scenario, log=log, cut_sample_and_hold=True)


def _channel_names(scenario):
    act = getattr(scenario, "actuator", None)
    return tuple(act.command_names) if act is not None else CONTROL_NAMES


def hover_hold_value(scenario, loop):
    """The held channels' values at hover: of u = (m g, 0, 0, 0), or of the actuator's
    hover command (:func:`~se3drake.loops.position_loop.hover_command`)."""
    plant = loop.plant
    idx = list(loop.sample_and_hold.channel_indices)
    if loop.actuator is not None:
        full = hover_command(loop.actuator.model, plant)
    else:
        full = hover_control(plant.mass, plant.gravity)
    return np.asarray(full, dtype=float)[idx]


def _check_analysable(scenario):
    if getattr(scenario, "sample_and_hold", None) is None:
        raise ValueError(f"{scenario.name}: no sample_and_hold: nothing to discretise "
                         "(add sample_and_hold: {period: h, delay: d, channels: [...]})")
    sc = copy.copy(scenario)
    sc.sample_and_hold = None
    why = linearizable(sc)
    if why is not None:
        raise ValueError(f"{scenario.name}: not analysed: {why}")


def open_loop(scenario, equilibrium_tol=1e-8):
    """The scenario's :class:`OpenLoop` (module doc, 1)."""
    _check_analysable(scenario)
    sc, removed = analysis_scenario(scenario)
    loop = build_cut_loop(sc)
    diagram = loop.diagram
    ctx = diagram.CreateDefaultContext()
    eq = set_equilibrium(sc, loop, ctx)
    w_hover = hover_hold_value(sc, loop)
    port_w = diagram.GetInputPort("hold_output")
    port_y = diagram.GetOutputPort("hold_input")
    w = w_hover.copy()
    for _ in range(20):                # the fixed point of the hold (D != 0 needs it)
        port_w.FixValue(ctx, w)
        y = np.array(port_y.Eval(ctx))
        if np.max(np.abs(y - w), initial=0.0) <= 1e-12 * max(1.0, np.max(np.abs(w))):
            break
        w = y
    f = diagram.EvalTimeDerivatives(ctx).CopyToVector()
    if np.max(np.abs(f)) > equilibrium_tol:
        raise ValueError(
            f"{scenario.name}: hover with the held channels at {w.tolist()} is not an "
            f"equilibrium of the loop (max |dx/dt| = {np.max(np.abs(f)):.3g})")
    A, B, C, D = linearize_ports(diagram, ctx, port_w, port_y, equilibrium_tol)
    T, N, groups = loop_bases(loop, ctx, eq["attitude"], eq["estimate"])
    A_t, A_n, resid = reduce_to_tangent(A, T, N)
    Bas = np.hstack([T, N])
    Bx = np.linalg.solve(Bas, B)
    k = T.shape[1]
    leak = float(np.max(np.abs(Bx[k:, :]), initial=0.0))
    names = _channel_names(sc)
    channels = [names[i] for i in loop.sample_and_hold.channel_indices]
    info = {
        "tangent_dimension": int(k),
        "embedding_dimension": int(A.shape[0]),
        "held_channels": channels,
        "hold_value": w.tolist(),
        "hover_hold_value": w_hover.tolist(),
        "hover_hold_mismatch": float(np.max(np.abs(w - w_hover), initial=0.0)),
        "max_abs_state_derivative": float(np.max(np.abs(f))),
        "max_abs_D": float(np.max(np.abs(D), initial=0.0)),
        "tangent_invariance_residual": resid,
        "input_normal_leak": leak,
        "groups": [(g, list(ix)) for g, ix in groups],
        "removed_for_analysis": removed,
        "embedding": (A, B, C, D),
        "tangent_basis": T,
        "layout": {sys.get_name(): (sl.start, sl.stop)
                   for sys, sl in state_layout(diagram, ctx).items()},
    }
    spec = sc.sample_and_hold
    return OpenLoop(A_t, Bx[:k, :], C @ T, D, A_n, float(spec.period), channels, info)
