"""A run's trajectory as CSV: the columns, the trajectory, actuator and estimator tables
and the output folder.
"""

from __future__ import annotations

import numpy as np

from se3drake.core.outputs import OutputDir, atomic_write_text, prepare
from se3drake.run.simulate import RunResult
from se3drake.scenarios.tracking import reference_positions


CSV_COLUMNS = (["t", "x1", "x2", "x3", "v1", "v2", "v3"]
               + [f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)]
               + ["w1", "w2", "w3", "u1", "u2", "u3", "u4"])


#: appended to trajectory.csv when a complementary filter is in the loop.
ESTIMATOR_COLUMNS = ([f"Rhat{i}{j}" for i in range(1, 4) for j in range(1, 4)]
                     + ["bhat1", "bhat2", "bhat3"])


def trajectory_table(res: RunResult):
    """(columns, rows) of ``trajectory.csv``: attitude always as R, row-major."""
    cols = list(CSV_COLUMNS)
    data = np.column_stack([res.t, res.x, res.v, res.R.reshape(-1, 9), res.Omega, res.u])
    if res.scenario.vehicle.representation == "quaternion":
        na = 4
        cols += ["Q0", "Q1", "Q2", "Q3"]
        data = np.column_stack([data, res.state[:, 6:6 + na]])
    elif res.scenario.vehicle.representation == "euler":
        cols += ["phi", "theta", "psi"]
        data = np.column_stack([data, res.state[:, 6:9]])
    if "b_hat" in res.extra:
        cols += ESTIMATOR_COLUMNS
        data = np.column_stack([data, res.extra["R_hat"].reshape(-1, 9), res.extra["b_hat"]])
    if "applied_command" in res.extra:
        c, d = actuator_table(res)
        cols += c
        data = np.column_stack([data, d])
    if res.scenario.reference is not None:
        cols += ["xd1", "xd2", "xd3"]
        data = np.column_stack([data, reference_positions(res.scenario, res.t)])
    return cols, data


def actuator_columns(actuator):
    """Columns appended with an actuator: for each command ``NAME`` the applied value
    (``NAME``, after any sample-and-hold delay: what the mechanism does) and the
    commanded one (``NAME_cmd``, the allocation's output), the actuator states, the
    u the actuator applies (``u1_applied..u4_applied``) and the clip flags.  For the
    coaxial helicopter: ``rx, ry, tau_t, tau_b, rx_cmd, ry_cmd, tau_t_cmd, tau_b_cmd,
    Omega_t, Omega_b, ...`` (issue 4's columns)."""
    names = list(actuator.command_names)
    return (names + [f"{n}_cmd" for n in names] + list(actuator.state_names)
            + [f"u{i}_applied" for i in range(1, 5)] + [f"{n}_clipped" for n in names])


def actuator_table(res: RunResult):
    act = res.scenario.actuator
    e = res.extra
    return actuator_columns(act), np.column_stack([
        e["applied_command"], e["command"], e["actuator_state"], e["applied_control"],
        e["clipped"]])


def csv_text(cols, data) -> str:
    lines = [",".join(cols)]
    lines += [",".join(f"{v:.10g}" for v in row) for row in data]
    return "\n".join(lines) + "\n"


def write_csv(path, cols, data):
    atomic_write_text(path, csv_text(cols, data))


def output_dir(out, force=False, verb=None):
    """``out`` as a prepared :class:`~se3drake.core.outputs.OutputDir` (a path is prepared
    now for ``verb``, whose files it will hold; an OutputDir is used as it is)."""
    return out if isinstance(out, OutputDir) else prepare(out, force=force, verb=verb)
