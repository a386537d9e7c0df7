"""The files a run writes: the CSV trajectory, summary.json, the figures and the replay of
the position, path and formation runs.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Dict

import numpy as np

from se3drake.reports.plots import plot_actuators, plot_estimator, plot_position_run
from se3drake.reports.figure import new_figure
from se3drake.reports.animation import write_animation, write_formation_animation
from se3drake.run.formation_run import (CONVERGED_M, FORMATION_ABSENT_MEANINGS,
                                        FormationRunResult, summarize_formation)
from se3drake.run.formation_run import trajectory_table as formation_trajectory_table
from se3drake.run.path_run import (CSV_COLUMNS, PATH_ABSENT_MEANINGS, PathRunResult, _rotations,
                                   summarize_path)
from se3drake.run.simulate import RunResult
from se3drake.scenarios.tracking import reference_positions
from se3drake.run.summary import ABSENT_MEANINGS, _gyro_bias, summarize
from se3drake.run.tables import csv_rows, output_dir, trajectory_table
from se3drake.scenarios.common import _first_line
from se3drake.scenarios.formation import reference_position


def _draw_figures(out, files, summary, stream, draw, what):
    """Figures drawn by ``draw(staging folder) -> paths`` into the staging folder and
    counted as written; a figure that cannot be drawn is reported (``plot_error``), not
    fatal: a figure is not worth the run's data."""
    try:
        for p in draw(out.staging):
            out.adopt(Path(p).name)
            files.append(Path(p).name)
    except Exception as e:  # noqa: BLE001
        summary["plot_error"] = f"{type(e).__name__}: {_first_line(e)}"
        stream.write(f"se3drake: {what} not drawn ({summary['plot_error']})\n")


def _draw_animation(out, files, summary, stream, ok, draw):
    """``animation.html`` drawn by ``draw(path)`` from the samples ``ok`` (at least two
    finite ones needed); a failure is reported (``animation_error``), not fatal."""
    if ok.sum() < 2:
        summary["animation_error"] = "fewer than two finite logged samples"
        stream.write("se3drake: animation.html not written (fewer than two finite "
                     "logged samples)\n")
        return
    try:
        draw(out.staging / "animation.html")
        out.adopt("animation.html")
        files.append("animation.html")
    except Exception as e:  # noqa: BLE001
        summary["animation_error"] = f"{type(e).__name__}: {_first_line(e)}"
        stream.write(f"se3drake: animation.html not written "
                     f"({summary['animation_error']})\n")


def _commit(out, files, summary, absent):
    """summary.json (strict JSON, listing ``files``; every null listed under
    ``null_values``, an absent value with its meaning in ``absent``) last, then
    everything into place."""
    summary["files"] = files
    out.write_json("summary.json", summary, absent=absent)
    out.commit(summary_name="summary.json")


#: above this many vehicles the formation figure draws every path as one collection
#: and names no vehicle in a legend (a legend of 1000 entries took 40 s and left no room
#: for the axes).
PLOT_NAMED_VEHICLES = 10


def plot_formation_run(out_dir, res: FormationRunResult, name="formation.png"):
    """Every path in three views (top x1-x2, side x1-x3, front x2-x3; x3 down drawn up)
    with the places in the formation at the end, and the formation error (log scale)."""
    from matplotlib.collections import LineCollection  # deferred: matplotlib, only to draw
    fig = new_figure((9.0, 7.0), 110)
    X = res.x
    n = X.shape[1]
    named = n <= PLOT_NAMED_VEHICLES
    ref_end = reference_position(res.scenario, res.t[-1])
    places = res.law.offset_array + ref_end
    colors = [f"C{i % 10}" for i in range(n)]
    views = ((0, 1, "x1 (m)", "x2 (m)", "top view"), (0, 2, "x1 (m)", "-x3 (m, up)",
                                                      "side view"),
             (1, 2, "x2 (m)", "-x3 (m, up)", "front view"))
    for k, (a, b, la, lb, title) in enumerate(views):
        ax = fig.add_subplot(2, 2, k + 1)
        sb = -1.0 if b == 2 else 1.0
        if named:
            for i in range(n):
                ax.plot(X[:, i, a], sb * X[:, i, b], color=colors[i], lw=1.0,
                        label=f"vehicle {i}")
                ax.plot(X[0, i, a], sb * X[0, i, b], "o", color=colors[i], ms=4)
                ax.plot(places[i, a], sb * places[i, b], "x", color="k", ms=6)
        else:
            paths = np.stack([X[:, :, a], sb * X[:, :, b]], axis=2).transpose(1, 0, 2)
            ax.add_collection(LineCollection(paths, colors=colors, linewidths=0.6))
            ax.scatter(X[0, :, a], sb * X[0, :, b], s=4, c=colors, marker="o")
            ax.scatter(places[:, a], sb * places[:, b], s=6, c="k", marker="x",
                       linewidths=0.6)
            ax.autoscale_view()
        ax.set_xlabel(la)
        ax.set_ylabel(lb)
        ax.set_title(title, fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        if k == 0 and named:
            ax.legend(fontsize=7, loc="best")
    ax = fig.add_subplot(2, 2, 4)
    E = res.formation_errors
    if named:
        for i in range(n):
            ax.semilogy(res.t, np.maximum(E[:, i], 1e-12), color=colors[i], lw=0.8,
                        alpha=0.7)
    else:
        ax.set_yscale("log")
        lines = np.stack([np.broadcast_to(res.t[:, None], E.shape),
                          np.maximum(E, 1e-12)], axis=2).transpose(1, 0, 2)
        ax.add_collection(LineCollection(lines, colors=colors, linewidths=0.5, alpha=0.5))
        ax.autoscale_view()
    ax.semilogy(res.t, np.maximum(E.max(axis=1), 1e-12), color="k", lw=1.4,
                label="max over vehicles")
    ax.axhline(float(res.scenario.simulation.target_tolerance or CONVERGED_M), color="0.5",
               ls="--", lw=0.8, label="tolerance")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance to place (m)")
    ax.set_title("formation error" + ("" if named else f" ({n} vehicles)"), fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle(f"{res.scenario.name}: o start, x place at the end")
    path = Path(out_dir) / name
    fig.savefig(path, format="png")
    return [path]


def write_formation_outputs(res: FormationRunResult, out_dir, plots=True, meshcat=False,
                            force=False, stream=None, csv=True, extra=None):
    """trajectory.csv (unless ``csv`` is False), summary.json (last, strict JSON),
    formation.png and with ``meshcat`` animation.html, staged and renamed into place;
    ``extra``: {file name: text} written beside them (the same staging)."""
    stream = sys.stderr if stream is None else stream
    out = output_dir(out_dir, force, verb="simulate")
    try:
        files, table = ["summary.json"], None
        if csv:
            table = csv_rows(*formation_trajectory_table(res))
            out.write_text("trajectory.csv", table.text)
            files.insert(0, "trajectory.csv")
        for name, text in (extra or {}).items():
            out.write_text(name, text)
            files.append(name)
        summary = summarize_formation(res)
        if table is not None:
            table.note(summary)
        if plots and len(res.t) >= 2:
            _draw_figures(out, files, summary, stream,
                          lambda d: plot_formation_run(d, res), "formation.png")
        if meshcat:
            ok = np.all(np.isfinite(res.x), axis=(1, 2)) & np.all(
                np.isfinite(res.R), axis=(1, 2, 3)) & np.all(np.isfinite(res.u[:, :, 0]),
                                                             axis=1)
            sc = res.scenario
            _draw_animation(out, files, summary, stream, ok, lambda path: (
                write_formation_animation(
                    path, res.t[ok], res.x[ok], res.R[ok], thrust=res.u[ok, :, 0],
                    title=sc.name,
                    hover_thrust=[m.vehicle.mass * m.vehicle.gravity for m in sc.vehicles])))
        _commit(out, files, summary, FORMATION_ABSENT_MEANINGS)
    finally:
        out.discard()
    return summary


def write_path_outputs(res: PathRunResult, out_dir, plots=True, meshcat=False, force=False,
                       stream=None):
    """Write trajectory.csv, summary.json, path_following.png (and animation.html with
    ``meshcat``) into ``out_dir``: a folder (checked as :func:`se3drake.core.outputs.prepare`
    does; one holding files se3drake did not write needs ``force``) or a prepared
    OutputDir.  Every file is staged and renamed into place, summary.json last; the
    JSON is strict (every null listed under ``null_values``: a non-finite number, or an
    absent value with its meaning).
    A figure that cannot be drawn is reported (``plot_error``), not fatal."""
    stream = sys.stderr if stream is None else stream
    out = output_dir(out_dir, force, verb="simulate")
    try:
        X = res.state
        R = _rotations(X)
        data = np.column_stack([res.t, X[:, 0:6], R.reshape(-1, 9), X[:, 9:12], res.u,
                                X[:, 6:9], res.u[:, 0], res.zeta_dot, res.h])
        table = csv_rows(CSV_COLUMNS, data)
        out.write_text("trajectory.csv", table.text)
        summary = table.note(summarize_path(res))
        files = ["trajectory.csv", "summary.json"]
        if plots and len(res.t) >= 2:
            _draw_figures(out, files, summary, stream, lambda d: plot_path_run(d, res),
                          "path_following.png")
        if meshcat:
            ok = np.all(np.isfinite(X[:, 0:9]), axis=1) & np.isfinite(res.u[:, 0])
            sc = res.scenario
            _draw_animation(out, files, summary, stream, ok, lambda path: write_animation(
                path, res.t[ok], X[ok, 0:3], R[ok], thrust=res.u[ok, 0], title=sc.name,
                hover_thrust=sc.vehicle.mass * sc.vehicle.gravity))
        _commit(out, files, summary, PATH_ABSENT_MEANINGS)
    finally:
        out.discard()
    return summary


def plot_path_run(out_dir, res: PathRunResult):
    """Figures 3.4-3.5: 3D path, speed, roll/pitch/yaw, thrust (one PNG, 2x2)."""
    fig = new_figure((8.0, 6.0), 120, three_d=True)
    X, t = res.state, res.t
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    C = res.law.path.points
    ax.plot(C[:, 0], C[:, 1], C[:, 2], color="tab:red", lw=0.8, ls="--", label="C")
    ax.plot(X[:, 0], X[:, 1], X[:, 2], color="tab:blue", lw=1.0, label="vehicle")
    ax.invert_yaxis()
    ax.invert_zaxis()   # z down: draw physically up
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.set_zlabel("x3 (down)")
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(2, 2, 2)
    ax2.plot(t, np.linalg.norm(X[:, 3:6], axis=1), color="tab:blue")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("speed (m/s)")
    ax3 = fig.add_subplot(2, 2, 3)
    for k, (nm, c) in enumerate((("roll", "tab:green"), ("pitch", "tab:blue"),
                                 ("yaw", "tab:red"))):
        ax3.plot(t, np.degrees(X[:, 6 + k]), color=c, label=nm)
    ax3.set_xlabel("time (s)")
    ax3.set_ylabel("angle (degrees)")
    ax3.legend(fontsize=7)
    ax4 = fig.add_subplot(2, 2, 4)
    ax4.plot(t, res.u[:, 0], color="tab:purple")
    ax4.set_xlabel("time (s)")
    ax4.set_ylabel("thrust zeta (N)")
    fig.suptitle(res.scenario.name)
    path = Path(out_dir) / "path_following.png"
    fig.savefig(path, dpi=120, format="png")
    return [path]


def write_outputs(res: RunResult, out_dir, plots=True, meshcat=False,
                  force=False) -> Dict[str, Any]:
    """Write trajectory.csv, summary.json, PNG plots (and animation.html) into out_dir.

    ``out_dir`` is a folder (checked as :func:`se3drake.core.outputs.prepare` does; a folder
    holding files se3drake did not write needs ``force``) or a prepared OutputDir.
    Every file is staged and renamed into place, ``summary.json`` last (strict JSON:
    every null listed under ``null_values``, see :func:`se3drake.core.outputs.strict_json`)."""
    out = output_dir(out_dir, force, verb="simulate")
    try:
        table = csv_rows(*trajectory_table(res))
        out.write_text("trajectory.csv", table.text)
        summary = table.note(summarize(res))
        stage = out.staging
        if plots and len(res.t) >= 2:
            sc = res.scenario
            target = (reference_positions(sc, res.t) if sc.reference is not None
                      else np.asarray(sc.target_position, dtype=float))
            paths = plot_position_run(stage, res.t, res.x, res.v, res.R, res.u, target,
                                      title=sc.name,
                                      hover_thrust=sc.vehicle.mass * sc.vehicle.gravity)
            if "b_hat" in res.extra:
                paths += plot_estimator(stage, res.t, res.extra["R_hat"], res.R,
                                        res.extra["b_hat"], _gyro_bias(sc), title=sc.name)
            if "applied_command" in res.extra:
                paths += plot_actuators(stage, res.t, sc.actuator, res.extra, res.R,
                                        res.Omega, title=sc.name)
            for p in paths:
                out.adopt(Path(p).name)
        if meshcat and len(res.t) >= 2:
            sc = res.scenario
            write_animation(out.path_for("animation.html"), res.t, res.x, res.R,
                            thrust=res.u[:, 0], title=sc.name,
                            hover_thrust=sc.vehicle.mass * sc.vehicle.gravity)
        out.commit_summary("summary.json", summary, absent=ABSENT_MEANINGS)
    finally:
        out.discard()
    return summary
