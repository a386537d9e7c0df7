"""Figures of closed-loop runs, in the style of the thesis (Section 5.4).

"The translational plots show the vehicle trajectory projected onto the
xi-yi, yi-zi and xi-zi planes, and the linear velocity given by
sqrt(v1^2 + v2^2 + v3^2).  The attitude plot shows the three body axes plotted
on a unit sphere."

Every function writes PNG files into a directory and returns their paths.
Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas, so
nothing here touches pyplot's state or a user's interactive backend.

Display convention
------------------
The inertial z axis points **down** (``geometry.E3``).  All views are drawn as
an observer with "up on the page = physically up" would see them, without
mirroring:

* side views (x2-x3, x1-x3) have the x3 axis inverted (labelled "x3 (down)");
* the top view (x1-x2) is seen from above, which in a z-down frame means the
  x2 axis increases downwards on the page;
* 3D views invert both x2 and x3 (a rotation by pi about x1 of the display
  frame), so the picture is a proper rotation of the physical scene.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from se3drake.reports.figure import new_figure
from se3drake.blocks.control.euler_attitude import euler_from_rotation
from se3drake.run.summary import SETTLING_BAND, settling_time


__all__ = ["plot_position_run", "plot_overlay", "plot_estimator", "tilt_angle", "settling_time",
           "FIGSIZE", "DPI", "SETTLING_BAND"]


#: Figure size (inches) and resolution: every PNG is 960 x 720 pixels.
FIGSIZE = (8.0, 6.0)


DPI = 120


#: Smallest half-width (m) of a trajectory view, so a hover does not zoom to noise.
MIN_HALF_SPAN = 0.1


# One colour per axis index (x1/b1/tau1, x2/b2/tau2, x3/b3/tau3).
AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")


TRAJ_COLOR = "tab:blue"


START_COLOR = "tab:green"


TARGET_COLOR = "tab:red"


THRUST_COLOR = "tab:purple"


RUN_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple",
              "tab:brown", "tab:pink", "tab:gray", "tab:olive", "tab:cyan")


_LOG_FLOOR = 1e-12


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def _new_figure():
    return new_figure(FIGSIZE, DPI, three_d=True)


def _save(fig, out_dir, name):
    path = Path(out_dir) / name
    # No bbox_inches="tight": every file has the same, predictable pixel size.
    fig.savefig(path, dpi=DPI, format="png")
    return path


def _as_rotations(R, n):
    R = np.asarray(R, dtype=float)
    if R.ndim == 2 and R.shape[1] == 9:      # row-major flattening (geometry.py)
        R = R.reshape(-1, 3, 3)
    if R.shape != (n, 3, 3):
        raise ValueError(f"R must have shape ({n}, 3, 3) or ({n}, 9), got {R.shape}")
    return R


def _check(t, **arrays):
    t = np.asarray(t, dtype=float).reshape(-1)
    n = t.size
    if n < 2:
        raise ValueError("need at least two samples")
    out = [t]
    for name, (a, width) in arrays.items():
        a = np.asarray(a, dtype=float)
        if a.ndim == 1 and width == 1:
            a = a.reshape(-1, 1)
        if a.shape != (n, width):
            raise ValueError(f"{name} must have shape ({n}, {width}), got {a.shape}")
        out.append(a)
    return out


def tilt_angle(R):
    """Angle (rad) between the body z axis ``R e3`` and ``e3``, for (N,3,3) or (3,3) R."""
    R = np.asarray(R, dtype=float)
    return np.arccos(np.clip(R[..., 2, 2], -1.0, 1.0))


def _style(ax, xlabel, ylabel, title=None):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.35)


def _set_3d_equal(ax, points):
    """Equal-scale cube around ``points`` (M,3), x2 and x3 inverted (z-down display)."""
    lo = points.min(axis=0)
    hi = points.max(axis=0)
    mid = 0.5 * (lo + hi)
    half = max(0.5 * float(np.max(hi - lo)), MIN_HALF_SPAN) * 1.08
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] + half, mid[1] - half)   # inverted
    ax.set_zlim(mid[2] + half, mid[2] - half)   # inverted: down is down
    ax.set_box_aspect((1.0, 1.0, 1.0))


# --------------------------------------------------------------------------
# single run
# --------------------------------------------------------------------------
def _trajectory_figure(t, x, target, title):
    fig = _new_figure()
    axes = fig.subplots(2, 2)
    start = x[0]
    ref = target if target.ndim == 2 else None       # a moving reference x_d(t)
    if ref is not None:
        target = ref[-1]
    pts = np.vstack([x, target[None, :]] + ([ref] if ref is not None else []))
    # (horizontal index, vertical index, invert horizontal?, invert vertical?, title)
    views = [
        (axes[0, 0], 0, 1, False, True, "top view: x1–x2 (seen from above)"),
        (axes[0, 1], 1, 2, False, True, "side view: x2–x3"),
        (axes[1, 0], 0, 2, False, True, "side view: x1–x3"),
    ]
    names = ("x1 (m)", "x2 (m)", "x3 (down) (m)")
    for ax, i, j, inv_h, inv_v, ttl in views:
        if ref is not None:
            ax.plot(ref[:, i], ref[:, j], color=TARGET_COLOR, lw=1.2, ls="--",
                    label="reference x_d(t)", zorder=4)
        ax.plot(x[:, i], x[:, j], color=TRAJ_COLOR, lw=1.5, label="trajectory")
        ax.plot(start[i], start[j], "o", color=START_COLOR, ms=7, mec="k", mew=0.6,
                label="start", zorder=5)
        ax.plot(target[i], target[j], "X", color=TARGET_COLOR, ms=9, mec="k", mew=0.6,
                label="target" if ref is None else "reference at the end", zorder=5)
        # Equal scale; the data limits grow along the short direction to fill the
        # panel.  A nearly stationary run still gets a +-MIN_HALF_SPAN m window.
        mid = 0.5 * (pts[:, [i, j]].min(axis=0) + pts[:, [i, j]].max(axis=0))
        ax.update_datalim([mid - MIN_HALF_SPAN, mid + MIN_HALF_SPAN])
        ax.autoscale_view()
        ax.margins(0.08)
        ax.set_aspect("equal", adjustable="datalim")
        if inv_h:
            ax.invert_xaxis()
        if inv_v:
            ax.invert_yaxis()
        _style(ax, names[i], names[j], ttl)
    axes[0, 0].legend(loc="best", fontsize=8, framealpha=0.85)

    # 3D view replaces the fourth panel.
    axes[1, 1].remove()
    ax3 = fig.add_subplot(2, 2, 4, projection="3d")
    if ref is not None:
        ax3.plot(ref[:, 0], ref[:, 1], ref[:, 2], color=TARGET_COLOR, lw=1.0, ls="--")
    ax3.plot(x[:, 0], x[:, 1], x[:, 2], color=TRAJ_COLOR, lw=1.5)
    ax3.scatter(*start, color=START_COLOR, s=40, edgecolors="k", depthshade=False)
    ax3.scatter(*target, color=TARGET_COLOR, marker="X", s=60, edgecolors="k",
                depthshade=False)
    _set_3d_equal(ax3, pts)
    ax3.set_xlabel("x1 (m)", fontsize=8, labelpad=-2)
    ax3.set_ylabel("x2 (m)", fontsize=8, labelpad=-2)
    ax3.set_zlabel("x3 (down) (m)", fontsize=8, labelpad=-2)
    ax3.tick_params(labelsize=7, pad=0)
    ax3.set_title("3D view (up is up)", fontsize=10)
    fig.suptitle(title or "Trajectory")
    return fig


def _speed_figure(t, x, v, target, title, band):
    fig = _new_figure()
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    speed = np.linalg.norm(v, axis=1)
    moving = target.ndim == 2
    err = np.linalg.norm(x - (target if moving else target[None, :]), axis=1)
    ax1.plot(t, speed, color=TRAJ_COLOR, lw=1.5)
    _style(ax1, "", "|v| (m/s)", "linear speed  sqrt(v1² + v2² + v3²)")
    ax1.set_ylim(bottom=0.0)

    ax2.semilogy(t, np.maximum(err, _LOG_FLOOR), color="tab:orange", lw=1.5,
                 label="|x − x_d(t)|" if moving else "|x − target|")
    positive = err[err > 0]
    ymin = min(band / 10.0, float(positive.min()) / 2.0) if positive.size else band / 10
    ymax = max(band * 2.0, float(err.max()) * 2.0)
    ax2.set_ylim(ymin, ymax)
    ax2.axhspan(ymin, band, color="tab:green", alpha=0.12, lw=0)
    ax2.axhline(band, color="tab:green", ls="--", lw=1.0,
                label=f"{band:g} m settling band")
    ts = settling_time(t, err, band)
    if ts is not None:
        ax2.axvline(ts, color="0.3", ls=":", lw=1.0, label=f"settled at t = {ts:.2f} s")
    _style(ax2, "t (s)", "position error (m)",
           "distance to the reference point (log scale)" if moving
           else "distance to target (log scale)")
    ax2.legend(loc="upper right", fontsize=8, framealpha=0.85)
    ax2.set_xlim(t[0], t[-1])
    fig.suptitle(title or "Speed and position error")
    return fig


def _sphere_wireframe(ax):
    u = np.linspace(0.0, 2.0 * np.pi, 37)
    w = np.linspace(0.0, np.pi, 19)
    xs = np.outer(np.cos(u), np.sin(w))
    ys = np.outer(np.sin(u), np.sin(w))
    zs = np.outer(np.ones_like(u), np.cos(w))
    ax.plot_wireframe(xs, ys, zs, color="0.6", lw=0.45, rstride=2, cstride=2, alpha=0.45)
    # equator (the horizontal plane) and the two vertical great circles, a bit darker
    c, s = np.cos(u), np.sin(u)
    zero = np.zeros_like(u)
    for curve in ((c, s, zero), (c, zero, s), (zero, c, s)):
        ax.plot(*curve, color="0.45", lw=0.8, alpha=0.7)
    # inertial axes e1, e2, e3 (e3 points down)
    for k, name in enumerate(("e1", "e2", "e3 (down)")):
        d = np.zeros(3)
        d[k] = 1.25
        ax.plot([0, d[0]], [0, d[1]], [0, d[2]], color="0.35", lw=0.8, ls="--")
        ax.text(*(1.08 * d), name, color="0.25", fontsize=8)


def _body_axes_figure(t, R, title):
    fig = _new_figure()
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    _sphere_wireframe(ax)
    for k in range(3):
        b = R[:, :, k]              # k-th body axis in inertial coordinates
        c = AXIS_COLORS[k]
        ax.plot(b[:, 0], b[:, 1], b[:, 2], color=c, lw=1.8, label=f"b{k + 1} = R e{k + 1}")
        ax.scatter(*b[0], color=c, s=45, marker="o", edgecolors="k", depthshade=False)
        ax.scatter(*b[-1], color=c, s=90, marker="*", edgecolors="k", depthshade=False)
    # proxies for the marker legend
    ax.scatter([], [], [], color="w", edgecolors="k", marker="o", s=45, label="start")
    ax.scatter([], [], [], color="w", edgecolors="k", marker="*", s=90, label="end")
    lim = 1.05
    ax.set_xlim(-lim, lim)
    ax.set_ylim(lim, -lim)      # inverted
    ax.set_zlim(lim, -lim)      # inverted: e3 points down on the page
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=1.15)
    ticks = [-1.0, -0.5, 0.0, 0.5, 1.0]
    ax.set_xticks(ticks)
    ax.set_yticks(ticks)
    ax.set_zticks(ticks)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((1.0, 1.0, 1.0, 0.0))
        try:  # lighter grid; private attribute, so tolerate its absence
            axis._axinfo["grid"]["color"] = (0.85, 0.85, 0.85, 1.0)
        except (AttributeError, KeyError, TypeError):
            pass
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.set_zlabel("x3 (down)")
    ax.tick_params(labelsize=7)
    ax.view_init(elev=20, azim=-60)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.85)
    ax.set_title("body axes (columns of R) on the unit sphere; up is up", fontsize=10)
    fig.suptitle(title or "Attitude")
    return fig


def _inputs_figure(t, u, title, hover_thrust):
    fig = _new_figure()
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, u[:, 0], color=THRUST_COLOR, lw=1.5, label="u1")
    if hover_thrust is not None:
        ax1.axhline(hover_thrust, color="0.3", ls="--", lw=1.0,
                    label=f"hover m g = {hover_thrust:.3g} N")
        ax1.legend(loc="best", fontsize=8, framealpha=0.85)
    _style(ax1, "", "u1 (N)", "thrust magnitude")
    for k in range(3):
        ax2.plot(t, u[:, k + 1], color=AXIS_COLORS[k], lw=1.3, label=f"τ{k + 1}")
    ax2.axhline(0.0, color="0.5", lw=0.6)
    _style(ax2, "t (s)", "torque (N·m)", "body torques")
    ax2.legend(loc="best", fontsize=8, ncol=3, framealpha=0.85)
    ax2.set_xlim(t[0], t[-1])
    fig.suptitle(title or "Control inputs")
    return fig


def plot_position_run(out_dir, t, x, v, R, u, target, title=None, prefix="",
                      hover_thrust=None, band=SETTLING_BAND):
    """Write the four figures of one position-control run; return their paths.

    Parameters: ``t`` (N,), ``x`` (N,3), ``v`` (N,3), ``R`` (N,3,3) or (N,9)
    row-major, ``u`` (N,4) = (u1, tau1, tau2, tau3), ``target`` (3,).
    ``hover_thrust`` (N), when given, is drawn as a dashed line on the thrust
    plot; ``band`` (m) is the settling band of the error plot.

    Files (each 960 x 720 px), prefixed by ``prefix``: ``trajectory.png``,
    ``speed.png``, ``body_axes_sphere.png``, ``inputs.png``.
    """
    t, x, v, u = _check(t, x=(x, 3), v=(v, 3), u=(u, 4))
    R = _as_rotations(R, t.size)
    target = np.asarray(target, dtype=float)
    target = target.reshape(-1, 3) if target.size > 3 else target.reshape(3)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    def sub(s):
        return f"{title} — {s}" if title else None

    paths = [
        _save(_trajectory_figure(t, x, target, sub("trajectory")), out_dir,
              f"{prefix}trajectory.png"),
        _save(_speed_figure(t, x, v, target, sub("speed and position error"), band),
              out_dir, f"{prefix}speed.png"),
        _save(_body_axes_figure(t, R, sub("attitude")), out_dir,
              f"{prefix}body_axes_sphere.png"),
        _save(_inputs_figure(t, u, sub("control inputs"), hover_thrust), out_dir,
              f"{prefix}inputs.png"),
    ]
    return paths


# --------------------------------------------------------------------------
# several runs
# --------------------------------------------------------------------------
def plot_overlay(out_dir, runs, target, name, title=None, band=SETTLING_BAND):
    """Overlay several runs in one figure ``name.png``; return ``[path]``.

    ``runs`` is a list of ``(label, t, x, R, u)`` with the shapes of
    :func:`plot_position_run`.  Panels: position error |x - target| (log),
    tilt angle between the body z axis and e3 (deg), |tau| (N·m), u1 (N).
    """
    if not runs:
        raise ValueError("runs is empty")
    target = np.asarray(target, dtype=float).reshape(3)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    fig = _new_figure()
    axes = fig.subplots(2, 2, sharex=True)
    ax_err, ax_tilt, ax_tau, ax_u1 = axes.ravel()
    t_min, t_max = np.inf, -np.inf
    err_min, err_max = np.inf, 0.0
    for k, (label, t, x, R, u) in enumerate(runs):
        t, x, u = _check(t, x=(x, 3), u=(u, 4))
        R = _as_rotations(R, t.size)
        c = RUN_COLORS[k % len(RUN_COLORS)]
        with np.errstate(all="ignore"):    # a diverged run's samples may overflow
            err = np.linalg.norm(x - target[None, :], axis=1)
            tau = np.linalg.norm(u[:, 1:], axis=1)
        ax_err.semilogy(t, np.maximum(err, _LOG_FLOOR), color=c, lw=1.4, label=str(label))
        ax_tilt.plot(t, np.degrees(tilt_angle(R)), color=c, lw=1.4)
        ax_tau.plot(t, tau, color=c, lw=1.4)
        ax_u1.plot(t, u[:, 0], color=c, lw=1.4)
        t_min, t_max = min(t_min, t[0]), max(t_max, t[-1])
        pos = err[err > 0]
        if pos.size:
            err_min = min(err_min, float(pos.min()))
        err_max = max(err_max, float(err.max()))
    ymin = min(band / 10.0, err_min / 2.0) if np.isfinite(err_min) else band / 10.0
    ymax = max(2.0 * band, 2.0 * err_max)
    ax_err.set_ylim(ymin, ymax)
    ax_err.axhspan(ymin, band, color="tab:green", alpha=0.12, lw=0)
    ax_err.axhline(band, color="tab:green", ls="--", lw=1.0)
    _style(ax_err, "", "|x − target| (m)", "position error (log)")
    _style(ax_tilt, "", "tilt (deg)", "angle between body z and e3")
    ax_tilt.set_ylim(bottom=0.0)
    _style(ax_tau, "t (s)", "|τ| (N·m)", "torque magnitude")
    ax_tau.set_ylim(bottom=0.0)
    _style(ax_u1, "t (s)", "u1 (N)", "thrust")
    ax_err.set_xlim(t_min, t_max)
    ax_err.legend(loc="upper right", fontsize=8, framealpha=0.85)
    fig.suptitle(title or name)
    return [_save(fig, out_dir, f"{name}.png")]


# --------------------------------------------------------------------------
# estimator (Figures 5.8-5.9, 5.11-5.12)
# --------------------------------------------------------------------------
def plot_estimator(out_dir, t, R_hat, R, b_hat, bias=None, title=None, prefix=""):
    """Write the estimator's figures; return their paths.

    ``estimate_error.png``: the entries of the estimate error ``R_tilde = R_hat^T R``
    (Figures 5.8, 5.11: it converges to I) and its angle; ``bias_estimate.png``: the
    components of ``b_hat`` with the true bias ``bias`` dashed (Figures 5.9, 5.12).
    """
    t, b_hat = _check(t, b_hat=(b_hat, 3))
    R_hat = _as_rotations(R_hat, t.size)
    R = _as_rotations(R, t.size)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    Rt = np.einsum("nji,njk->nik", R_hat, R)

    def sub(s):
        return f"{title} — {s}" if title else s

    fig = _new_figure()
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for i in range(3):
        for j in range(3):
            ax1.plot(t, Rt[:, i, j], lw=1.1, color=AXIS_COLORS[j],
                     ls="-" if i == j else ":", label=f"R̃{i + 1}{j + 1}")
    _style(ax1, "", "entries of R̂ᵀR", "rotation estimate error")
    ax1.legend(loc="best", fontsize=7, ncol=3, framealpha=0.85)
    # angle = atan2(sin, cos): |R - R^T|_F = 2 sqrt(2) sin(angle), trace = 1 + 2 cos(angle)
    # (arccos alone loses everything below ~1e-8 rad).
    sin = np.linalg.norm(Rt - np.transpose(Rt, (0, 2, 1)), axis=(1, 2)) / (2.0 * np.sqrt(2.0))
    ang = np.arctan2(sin, 0.5 * (np.trace(Rt, axis1=1, axis2=2) - 1.0))
    ax2.semilogy(t, np.maximum(ang, _LOG_FLOOR), color=TRAJ_COLOR, lw=1.3)
    _style(ax2, "t (s)", "angle of R̂ᵀR (rad)")
    ax2.set_xlim(t[0], t[-1])
    fig.suptitle(sub("estimate error R̃ = R̂ᵀR"))
    paths = [_save(fig, out_dir, f"{prefix}estimate_error.png")]

    fig = _new_figure()
    ax = fig.subplots()
    for k in range(3):
        ax.plot(t, b_hat[:, k], color=AXIS_COLORS[k], lw=1.3, label=f"b̂{k + 1}")
        if bias is not None:
            ax.axhline(float(np.asarray(bias).reshape(3)[k]), color=AXIS_COLORS[k], ls="--",
                       lw=0.9)
    _style(ax, "t (s)", "gyro bias estimate (rad/s)", None)
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    ax.set_xlim(t[0], t[-1])
    fig.suptitle(sub("bias estimate b̂ (dashed: true bias)"))
    paths.append(_save(fig, out_dir, f"{prefix}bias_estimate.png"))
    return paths


# --------------------------------------------------------------------------
# actuators (Chapter 6, Figures 6.4-6.7)
# --------------------------------------------------------------------------
#: displayed in mm (the moving mass of Chapter 6).
_MM_CHANNELS = ("rx", "ry")


def _attitude_rates_figure(t, R, Omega, title):
    Phi = np.array([euler_from_rotation(r) for r in R])
    fig = _new_figure()
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for k, name in enumerate(("φ (roll)", "θ (pitch)", "ψ (yaw)")):
        ax1.plot(t, Phi[:, k], color=AXIS_COLORS[k], lw=1.3, label=name)
        ax2.plot(t, Omega[:, k], color=AXIS_COLORS[k], lw=1.3, label=f"Ω{k + 1}")
    _style(ax1, "", "angle (rad)", "Euler angles (ZYX)")
    _style(ax2, "t (s)", "rate (rad/s)", "body angular velocity")
    for ax in (ax1, ax2):
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.legend(loc="best", fontsize=8, ncol=3, framealpha=0.85)
    ax2.set_xlim(t[0], t[-1])
    fig.suptitle(title or "Attitude and angular velocity")
    return fig


def _commands_figure(t, names, applied, commanded, title):
    n = len(names)
    fig = _new_figure()
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True))
    for i, (ax, name) in enumerate(zip(axes, names)):
        k = 1e3 if name in _MM_CHANNELS else 1.0
        unit = "mm" if name in _MM_CHANNELS else ""
        ax.plot(t, k * commanded[:, i], color="0.35", ls="--", lw=1.0, label="commanded")
        ax.plot(t, k * applied[:, i], color=RUN_COLORS[i % len(RUN_COLORS)], lw=1.3,
                label="applied")
        _style(ax, "t (s)" if i == n - 1 else "", f"{name} {unit}".strip())
        ax.legend(loc="best", fontsize=7, ncol=2, framealpha=0.85)
    axes[-1].set_xlim(t[0], t[-1])
    fig.suptitle(title or "Physical inputs")
    return fig


def _states_figure(t, names, S, title):
    fig = _new_figure()
    ax = fig.subplots(1, 1)
    for i, name in enumerate(names):
        ax.plot(t, S[:, i], color=RUN_COLORS[i % len(RUN_COLORS)], lw=1.3, label=name)
    _style(ax, "t (s)", "state", "actuator states")
    ax.legend(loc="best", fontsize=8, ncol=2, framealpha=0.85)
    ax.set_xlim(t[0], t[-1])
    fig.suptitle(title or "Actuator states")
    return fig


def plot_actuators(out_dir, t, actuator, extra, R, Omega, title=None, prefix=""):
    """Figures of an actuated run; return their paths.

    ``attitude_rates.png`` (Figures 6.4-6.5: Euler angles, body rates),
    ``actuator_commands.png`` (Figure 6.6: each physical input applied and commanded;
    moving-mass displacements in mm), ``actuator_states.png`` (rotor speeds, ...) and,
    for a vehicle with a moving mass, ``moving_mass.png`` (Figure 6.7: actual versus
    commanded displacement).
    """
    t = np.asarray(t, dtype=float)
    R = _as_rotations(R, t.size)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = list(actuator.command_names)

    def sub(s):
        return f"{title} — {s}" if title else None

    paths = [_save(_attitude_rates_figure(t, R, np.asarray(Omega), sub("attitude")),
                   out_dir, f"{prefix}attitude_rates.png"),
             _save(_commands_figure(t, names, extra["applied_command"], extra["command"],
                                    sub("physical inputs")),
                   out_dir, f"{prefix}actuator_commands.png")]
    if len(actuator.state_names):
        paths.append(_save(_states_figure(t, list(actuator.state_names),
                                          extra["actuator_state"], sub("actuator states")),
                           out_dir, f"{prefix}actuator_states.png"))
    mm = [i for i, n in enumerate(names) if n in _MM_CHANNELS]
    if mm:
        paths.append(_save(_commands_figure(t, [names[i] for i in mm],
                                            extra["applied_command"][:, mm],
                                            extra["command"][:, mm],
                                            sub("moving mass: actual vs commanded")),
                           out_dir, f"{prefix}moving_mass.png"))
    return paths
