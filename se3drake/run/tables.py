"""A run's trajectory as CSV: the columns, the trajectory, actuator and estimator tables,
the bounded CSV text (:func:`csv_rows`: at most ``SE3DRAKE_MAX_CSV_SIZE`` bytes) and the
output folder.
"""

from __future__ import annotations

import math
from typing import Any, Dict, NamedTuple

import numpy as np

from se3drake.core.limits import limit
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


class CsvTable(NamedTuple):
    """A trajectory's CSV text and how it was decimated (:func:`csv_rows`)."""
    text: str
    #: every k-th logged sample was written (1: all of them).
    every: int
    #: rows written (without the header) and rows logged.
    rows: int
    logged: int
    #: the byte budget the text was kept within.
    max_bytes: float

    def note(self, summary: Dict[str, Any]) -> Dict[str, Any]:
        """``summary`` with ``trajectory_csv`` (rows, logged_samples, every, max_bytes)
        and a line in ``warnings`` when the table was decimated; unchanged when every
        sample was written."""
        if self.every == 1:
            return summary
        summary["trajectory_csv"] = {"rows": self.rows, "logged_samples": self.logged,
                                     "every": self.every, "max_bytes": self.max_bytes}
        summary["warnings"] = list(summary.get("warnings", [])) + [
            f"trajectory.csv keeps 1 in {self.every} of the {self.logged} logged samples "
            f"({self.rows} rows, the first and the last included) to stay within "
            f"{self.max_bytes / 1e6:g} MB (SE3DRAKE_MAX_CSV_SIZE raises it; "
            "simulation.log_period > 0 logs less); the summary is computed from every "
            "sample"]
        return summary


def _format(cols, rows) -> str:
    lines = [",".join(cols)]
    lines += [",".join(f"{v:.10g}" for v in row) for row in rows]
    return "\n".join(lines) + "\n"


def _every(n, k):
    """Indices 0, k, 2k, ... and n - 1 of n rows."""
    return np.unique(np.r_[np.arange(0, n, k), n - 1]) if n else np.arange(0)


def csv_rows(cols, data, max_bytes=None) -> CsvTable:
    """The CSV text of ``data`` (rows) under ``cols``, at most ``max_bytes`` long (None:
    the ceiling ``SE3DRAKE_MAX_CSV_SIZE``, 50 MB, :mod:`se3drake.core.limits`).

    A run that logged more rows than fit (every integrator step of a stiff loop: a
    row of a vehicle with rotors is about 0.5 kB) is decimated by row: every k-th row,
    the first and the last always kept, k the smallest that fits (from the mean width
    of 256 rows spread over the run, checked on the text).  Only the file is
    decimated: the summary and the figures use every logged sample."""
    data = np.asarray(data, dtype=float).reshape(len(data), -1) if len(data) else \
        np.zeros((0, len(cols)))
    cap = float(limit("MAX_CSV_SIZE") if max_bytes is None else max_bytes)
    n = len(data)
    head = len(",".join(cols)) + 1
    k = 1
    if n:
        sample = data[np.unique(np.linspace(0, n - 1, min(n, 256)).astype(int))]
        width = (len(_format(cols, sample)) - head) / len(sample)
        k = max(1, math.ceil(n * width / max(cap - head, 1.0)))
    while True:
        idx = _every(n, k)
        text = _format(cols, data[idx] if k > 1 else data)
        if len(text) <= cap or len(idx) <= 2:
            return CsvTable(text, k, len(idx), n, cap)
        k = max(k + 1, math.ceil(k * len(text) / cap))


def csv_text(cols, data, max_bytes=None) -> str:
    """The text of :func:`csv_rows` (decimated past ``SE3DRAKE_MAX_CSV_SIZE``)."""
    return csv_rows(cols, data, max_bytes).text


def write_csv(path, cols, data):
    atomic_write_text(path, csv_text(cols, data))


def output_dir(out, force=False, verb=None):
    """``out`` as a prepared :class:`~se3drake.core.outputs.OutputDir` (a path is prepared
    now for ``verb``, whose files it will hold; an OutputDir is used as it is)."""
    return out if isinstance(out, OutputDir) else prepare(out, force=force, verb=verb)
