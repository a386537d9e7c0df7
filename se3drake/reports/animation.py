"""Export a vehicle trajectory as a self-contained Meshcat animation (one HTML file).

:func:`write_animation` draws a quadrotor-like vehicle, its thrust arrow and a
growing trail of past positions in Drake's Meshcat, records the motion as a
Meshcat animation, and saves ``meshcat.StaticHtml()``: a single page (about
2 MB) that plays the animation in any WebGL browser with no server and no
network connection.

Frames
------
* se3drake's inertial frame I has its z axis **down** (gravity ``+g e3``);
  Meshcat's world W has its z axis **up**.  They are related by the fixed
  rotation by pi about the x axis, ``F = diag(1, -1, -1)`` (``F = F^T = F^-1``,
  ``det F = +1``): a point with I-coordinates ``p`` has W-coordinates ``F p``.
* ``rotation[k]`` is ``R``, body -> inertial (its columns are the body axes in
  I).  The vehicle's geometry is defined in its own body frame B (x forward,
  z **down** through the landing legs, rotors on the -z side), so its pose in
  W is ``X_WB = X_WI X_IB``: ``p_W = F p`` and ``R_WB = F R``.  For ``R = I``
  the body z axis (blue) points down in the picture and the thrust arrow,
  drawn along ``-z_B`` because the thrust is ``T = -u1 R e3``, points up.
  (``F R F`` would be the pose of the *flipped* body frame ``B' = B F``; it
  is the right matrix only for geometry modelled z-up.  Drawing B itself with
  ``F R F`` shows a hovering vehicle upside down.)

What is drawn (all under the Meshcat path ``/se3drake``)
--------------------------------------------------------
* ``vehicle/``: a pink central box, four dark arms in "+" configuration
  (along body +-x and +-y), four translucent rotor discs on the ``-z_B`` side,
  four landing legs on the ``+z_B`` side and a body-axes triad (x red, y green,
  z blue).  Its size follows the trajectory's extent (arm length
  ``max(0.25 m, 8 % of the bounding-box diagonal)``) so it stays visible.
* ``vehicle/thrust``: a violet arrow along ``-z_B`` whose length is
  proportional to ``u1 / hover_thrust`` (``hover_thrust`` is ``m g``; if not
  given, the median positive thrust, which is ``m g`` for a trajectory that
  mostly hovers), clipped to three hover lengths; a fixed length when
  ``thrust`` is None.
* ``trail/``: the path as a green polyline split into segments, each made
  visible in the animation once the vehicle has flown past it (so the trail
  shows past positions only).

The animation is sampled at ``fps`` frames per second of trajectory time
(positions interpolated linearly, attitudes geodesically,
``R_k exp(a log(R_k^T R_k+1))``), starts at ``t[0]``, plays once and stays
on the last frame.  The scene outside the animation (what a browser shows if
it does not play it) is the last frame.  The camera is aimed at the centre
of the trajectory's bounding box from a distance that keeps all of it in
view; Meshcat's default background and grid are kept.
"""

from __future__ import annotations

import contextlib
import html as _html
import logging
import os

import numpy as np

from se3drake.core.geometry import project_to_so3, so3_exp, so3_log
from se3drake.core.outputs import atomic_write_text


#: Root of everything this module draws in a Meshcat scene.
MESHCAT_PREFIX = "/se3drake"


#: Fixed rotation from se3drake's z-down inertial frame to Meshcat's z-up world.
FLIP = np.diag([1.0, -1.0, -1.0])


#: Colours (RGBA) -- saturated hues that are not in Meshcat's default scene,
#: so that a rendering can be checked for them.
#: (Meshcat's default world axes already use red-orange-yellow, green and
#: cyan-blue, so those hues are avoided.)
BODY_RGBA = (1.0, 0.0, 0.5, 1.0)      # hot pink, hue 330 deg


THRUST_RGBA = (0.75, 0.0, 1.0, 1.0)   # violet, hue 285 deg


TRAIL_RGBA = (0.0, 0.85, 0.55, 1.0)   # spring green, hue 159 deg


ARM_RGBA = (0.2, 0.2, 0.22, 1.0)


ROTOR_RGBA = (0.1, 0.1, 0.1, 0.45)


LEG_RGBA = (0.3, 0.3, 0.3, 1.0)


_FOV_DEG = 75.0          # Meshcat's default perspective camera (vertical fov)


_MAX_TRAIL_SEGMENTS = 60


_MAX_THRUST_RATIO = 3.0


# --------------------------------------------------------------------------
# Input handling and resampling
# --------------------------------------------------------------------------
def _validate(t, position, rotation, thrust):
    t = np.asarray(t, dtype=float).reshape(-1)
    n = t.size
    if n < 1:
        raise ValueError("write_animation: t is empty")
    position = np.asarray(position, dtype=float)
    rotation = np.asarray(rotation, dtype=float)
    if position.shape != (n, 3):
        raise ValueError(f"write_animation: position must have shape ({n}, 3), got {position.shape}")
    if rotation.shape == (n, 9):
        rotation = rotation.reshape(n, 3, 3)       # row-major rows, as in the CSV/state
    if rotation.shape != (n, 3, 3):
        raise ValueError(f"write_animation: rotation must have shape ({n}, 3, 3), got {rotation.shape}")
    for name, a in (("t", t), ("position", position), ("rotation", rotation)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"write_animation: {name} has non-finite entries")
    if np.any(np.diff(t) < 0):
        raise ValueError("write_animation: t must be non-decreasing")
    err = np.linalg.norm(np.einsum("kji,kjl->kil", rotation, rotation) - np.eye(3), axis=(1, 2))
    det = np.linalg.det(rotation)
    bad = np.flatnonzero((err > 1e-2) | (det <= 0))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"write_animation: rotation[{k}] is not in SO(3) "
                         f"(|R^T R - I| = {err[k]:.3g}, det = {det[k]:.3g})")
    if thrust is not None:
        thrust = np.asarray(thrust, dtype=float).reshape(-1)
        if thrust.size != n:
            raise ValueError(f"write_animation: thrust must have shape ({n},), got {thrust.shape}")
        if not np.all(np.isfinite(thrust)):
            raise ValueError("write_animation: thrust has non-finite entries")
    return t, position, rotation, thrust


def _frame_times(t, fps):
    """Sample times t[0], t[0] + 1/fps, ..., ending exactly at t[-1]."""
    duration = t[-1] - t[0]
    n = int(np.floor(duration * fps + 1e-9))
    times = t[0] + np.arange(n + 1) / fps
    if duration - (times[-1] - t[0]) > 0.25 / fps:
        times = np.append(times, t[-1])
    return times


def _resample(t, position, rotation, thrust, times):
    """Interpolate the trajectory at ``times`` (linear in p and u1, geodesic in R)."""
    n = t.size
    p = np.column_stack([np.interp(times, t, position[:, i]) for i in range(3)])
    u = None if thrust is None else np.interp(times, t, thrust)
    Rs = np.empty((times.size, 3, 3))
    if n == 1:
        Rs[:] = project_to_so3(rotation[0])
        return p, Rs, u
    idx = np.clip(np.searchsorted(t, times, side="right") - 1, 0, n - 2)
    for j, (tj, i) in enumerate(zip(times, idx)):
        dt = t[i + 1] - t[i]
        a = 0.0 if dt <= 0 else float(np.clip((tj - t[i]) / dt, 0.0, 1.0))
        R0 = rotation[i]
        if a == 0.0:
            R = R0
        elif a == 1.0:
            R = rotation[i + 1]
        else:
            R = R0 @ so3_exp(a * so3_log(project_to_so3(R0.T @ rotation[i + 1])))
        Rs[j] = project_to_so3(R)
    return p, Rs, u


# --------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------
def _draw_vehicle(meshcat, path, a, thrust_shown):
    """Vehicle geometry in its body frame (x forward, z down), arm length ``a``."""
    from pydrake.geometry import Box, Cylinder, MeshcatCone, Rgba
    from pydrake.math import RigidTransform, RotationMatrix

    def put(name, shape, rgba, X=None):
        meshcat.SetObject(f"{path}/{name}", shape, Rgba(*rgba))
        meshcat.SetTransform(f"{path}/{name}", X if X is not None else RigidTransform())

    put("body", Box(0.55 * a, 0.55 * a, 0.22 * a), BODY_RGBA)
    put("arm_x", Box(2.0 * a, 0.09 * a, 0.07 * a), ARM_RGBA)
    put("arm_y", Box(0.09 * a, 2.0 * a, 0.07 * a), ARM_RGBA)
    for k, (x, y) in enumerate([(a, 0.0), (0.0, a), (-a, 0.0), (0.0, -a)]):
        # Motor under the rotor, rotor disc on the -z_B (top) side.
        put(f"motor_{k}", Cylinder(0.08 * a, 0.16 * a), ARM_RGBA,
            RigidTransform([x, y, -0.08 * a]))
        put(f"rotor_{k}", Cylinder(0.45 * a, 0.02 * a), ROTOR_RGBA,
            RigidTransform([x, y, -0.17 * a]))
    for k, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)]):
        # Landing legs on the +z_B (bottom) side.
        put(f"leg_{k}", Cylinder(0.025 * a, 0.3 * a), LEG_RGBA,
            RigidTransform([0.2 * a * sx, 0.2 * a * sy, 0.11 * a + 0.15 * a]))
    # Body-axes triad: cylinders along x (red), y (green), z (blue).
    L, r = 0.9 * a, 0.018 * a
    put("triad/x", Cylinder(r, L), (0.9, 0.1, 0.1, 1.0),
        RigidTransform(RotationMatrix.MakeYRotation(np.pi / 2), [L / 2, 0, 0]))
    put("triad/y", Cylinder(r, L), (0.1, 0.75, 0.1, 1.0),
        RigidTransform(RotationMatrix.MakeXRotation(-np.pi / 2), [0, L / 2, 0]))
    put("triad/z", Cylinder(r, L), (0.1, 0.2, 0.9, 1.0),
        RigidTransform([0, 0, L / 2]))
    if thrust_shown:
        # Shaft of unit length along -z_B under a node whose z scale is the
        # arrow length; the head (apex at its frame origin, extending +z) is
        # moved to the shaft's tip frame by frame.
        meshcat.SetTransform(f"{path}/thrust", RigidTransform())
        put("thrust/shaft/cyl", Cylinder(0.045 * a, 1.0), THRUST_RGBA,
            RigidTransform([0, 0, -0.5]))
        put("thrust_head", MeshcatCone(0.3 * a, 0.12 * a, 0.12 * a), THRUST_RGBA)


def _camera(meshcat, points_W, radius_pad):
    lo, hi = points_W.min(axis=0), points_W.max(axis=0)
    center = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo)) + radius_pad
    distance = radius / np.sin(np.radians(_FOV_DEG / 2))
    # Looking from the +x, -y side, about 20 deg above the horizon.  (Some
    # nearby directions made headless Chromium/SwiftShader draw the edges of
    # Meshcat's background cube map; this one renders cleanly.)
    direction = np.array([3.2, -4.0, 1.8])
    direction /= np.linalg.norm(direction)
    meshcat.SetCameraPose(center + distance * direction, center)


def _make_meshcat():
    """A Meshcat of our own, on localhost, for an offline page: its server is never
    offered to anyone, so Drake's "Meshcat listening for connections at http://..."
    line (an INFO message of the C++ constructor, through spdlog) is kept off the
    terminal: the ``drake`` logger is raised to WARNING while it is built (pydrake syncs
    spdlog's level to it; with native C++ logging, spdlog's own level is raised)."""
    from pydrake.geometry import Meshcat, MeshcatParams
    params = MeshcatParams()
    params.host = "localhost"     # never listen on other interfaces
    params.port = 0               # any free port
    params.show_stats_plot = False
    with _quiet_drake_info():
        return Meshcat(params)


@contextlib.contextmanager
def _quiet_drake_info():
    """Drake's INFO messages off while the block runs (warnings and errors still shown);
    the levels are restored after it."""
    import pydrake.common as drake_common   # deferred: pydrake only when a page is made
    logger = logging.getLogger("drake")
    old_level = logger.level
    native = not getattr(logger, "_tied_to_spdlog", False)
    set_spdlog = getattr(drake_common, "_set_log_level", None) if native else None
    raised = logger.getEffectiveLevel() < logging.WARNING
    if raised:
        logger.setLevel(logging.WARNING)     # the sync sets spdlog's level too
    old_spdlog = set_spdlog("warn") if set_spdlog is not None else None   # C++ to stderr
    try:
        yield
    finally:
        if raised:
            logger.setLevel(old_level)
        if old_spdlog:
            set_spdlog(old_spdlog)


def _add_title(page, title):
    text = _html.escape(str(title))
    page = page.replace("<title>Drake MeshCat</title>", f"<title>{text}</title>", 1)
    label = ('<div id="se3drake-title" style="position:fixed;left:10px;top:8px;'
             'font:15px sans-serif;color:#222;z-index:10;pointer-events:none">'
             f"{text}</div>")
    return page.replace("<body>", "<body>\n  " + label, 1)


# --------------------------------------------------------------------------
# Public entry point
# --------------------------------------------------------------------------
def write_animation(path, t, position, rotation, thrust=None, title=None, meshcat=None,
                    *, hover_thrust=None, fps=30.0):
    """Write a self-contained HTML page that animates a vehicle trajectory in Meshcat.

    Args:
        path: output file (.html); parent directories are created.
        t: (N,) non-decreasing times (s).  The animation starts at ``t[0]`` and
            runs in real time over ``t[-1] - t[0]``.
        position: (N, 3) positions in se3drake's inertial frame (z **down**).
        rotation: (N, 3, 3) attitudes ``R`` (body -> inertial); (N, 9) row-major
            rows are accepted too.
        thrust: optional (N,) collective thrust u1 (N); it sets the length of
            the thrust arrow (``-z_B``), proportional to ``u1 / hover_thrust``.
            Without it the arrow has a fixed length.
        title: optional text for the page title and a label in its corner.
        meshcat: a ``pydrake.geometry.Meshcat`` to reuse (e.g. one a browser is
            watching).  Its ``/se3drake`` subtree and its recording are deleted
            first; the new animation is left published in it and its camera
            is moved to frame the trajectory.  If None, a
            private instance listening on localhost only is made and dropped.
        hover_thrust: keyword only; ``m g``, the thrust that draws the
            reference arrow length.  Default: the median positive thrust.
        fps: keyword only; animation frames per second (default 30).

    Returns:
        ``path``.

    The inertial-to-Meshcat mapping is ``p_W = F p``, ``R_WB = F R`` with
    ``F = diag(1, -1, -1)`` (rotation by pi about x); see the module docstring
    for the drawing conventions.
    """
    from pydrake.geometry import Rgba
    from pydrake.math import RigidTransform, RotationMatrix

    t, position, rotation, thrust = _validate(t, position, rotation, thrust)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"write_animation: fps must be > 0, got {fps!r}")

    times = _frame_times(t, float(fps))
    p_I, R_I, u = _resample(t, position, rotation, thrust, times)
    p_W = p_I @ FLIP.T                        # F p for each row
    R_W = np.einsum("ij,kjl->kil", FLIP, R_I)  # F R
    rec_times = times - t[0]

    extent = float(np.linalg.norm(position.max(axis=0) - position.min(axis=0)))
    a = max(0.25, 0.08 * extent)              # arm length of the drawn vehicle
    L_ref = 1.6 * a                           # thrust arrow length at hover (or fixed)
    if u is not None:
        if hover_thrust is None:
            positive = thrust[thrust > 0]
            hover_thrust = float(np.median(positive)) if positive.size else 1.0
        if not (np.isfinite(hover_thrust) and hover_thrust > 0):
            raise ValueError(f"write_animation: hover_thrust must be > 0, got {hover_thrust!r}")
        lengths = L_ref * np.clip(u / hover_thrust, 0.0, _MAX_THRUST_RATIO)
    else:
        lengths = np.full(times.size, L_ref)
    lengths = np.maximum(lengths, 1e-3 * a)   # a zero scale would be degenerate

    owned = meshcat is None
    if owned:
        meshcat = _make_meshcat()
    root = MESHCAT_PREFIX
    vehicle = f"{root}/vehicle"
    try:
        meshcat.StopRecording()
        meshcat.DeleteRecording()
        meshcat.Delete(root)

        _draw_vehicle(meshcat, vehicle, a, thrust_shown=True)

        # Trail: K segments of the resampled path, each shown once passed.
        m = times.size
        K = int(min(_MAX_TRAIL_SEGMENTS, max(m - 1, 0)))
        bounds = np.linspace(0, m - 1, K + 1).round().astype(int) if K else np.array([0])
        segments = []
        for k in range(K):
            i0, i1 = int(bounds[k]), int(bounds[k + 1])
            if i1 <= i0:
                continue
            name = f"{root}/trail/seg_{k:03d}"
            meshcat.SetLine(name, np.ascontiguousarray(p_W[i0:i1 + 1].T), 3.0, Rgba(*TRAIL_RGBA))
            segments.append((name, i1))

        meshcat.StartRecording(frames_per_second=float(fps),
                               set_visualizations_while_recording=True)
        for name, _ in segments:
            meshcat.SetProperty(name, "visible", False, time_in_recording=0.0)
        for j in range(m):
            tr = float(rec_times[j])
            meshcat.SetTransform(vehicle, RigidTransform(RotationMatrix(R_W[j]), p_W[j]),
                                 time_in_recording=tr)
            L = float(lengths[j])
            meshcat.SetProperty(f"{vehicle}/thrust/shaft", "scale", [1.0, 1.0, L],
                                time_in_recording=tr)
            meshcat.SetTransform(f"{vehicle}/thrust_head", RigidTransform([0.0, 0.0, -L - 0.3 * a]),
                                 time_in_recording=tr)
        _publish(meshcat, segments, rec_times)

        _camera(meshcat, p_W, radius_pad=1.3 * a + float(lengths.max()))
        page = meshcat.StaticHtml()
    finally:
        if owned:
            del meshcat
    return _write_page(path, page, title)


# --------------------------------------------------------------------------
# Several vehicles (formations)
# --------------------------------------------------------------------------

#: trail colours of a formation's vehicles (RGBA), cycled.
FORMATION_TRAIL_RGBA = ((0.0, 0.85, 0.55, 1.0), (0.1, 0.45, 1.0, 1.0), (1.0, 0.55, 0.0, 1.0),
                        (0.6, 0.2, 0.9, 1.0), (0.9, 0.1, 0.3, 1.0), (0.4, 0.7, 0.1, 1.0))


def write_formation_animation(path, t, positions, rotations, thrust=None, title=None,
                              meshcat=None, *, hover_thrust=None, fps=30.0):
    """:func:`write_animation` for N vehicles flying together: one drawn vehicle (with its
    thrust arrow) and one trail per vehicle, ``/se3drake/vehicle_{i}``,
    ``/se3drake/trail_{i}/``.

    Args:
        t: (K,) times; positions (K, N, 3); rotations (K, N, 3, 3) (or (K, N, 9));
        thrust: (K, N) or None; hover_thrust: one m_i g per vehicle (or one number).
    Returns ``path``."""
    from pydrake.geometry import Rgba
    from pydrake.math import RigidTransform, RotationMatrix
    t = np.asarray(t, dtype=float).reshape(-1)
    P = np.asarray(positions, dtype=float)
    if P.ndim != 3 or P.shape[0] != t.size or P.shape[2] != 3:
        raise ValueError(f"write_formation_animation: positions must be (K, N, 3) with "
                         f"K = {t.size}, got {P.shape}")
    n = P.shape[1]
    Rot = np.asarray(rotations, dtype=float).reshape(t.size, n, 3, 3)
    U = None if thrust is None else np.asarray(thrust, dtype=float).reshape(t.size, n)
    hov = (np.full(n, np.nan) if hover_thrust is None
           else np.broadcast_to(np.asarray(hover_thrust, dtype=float), (n,)).copy())
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"write_formation_animation: fps must be > 0, got {fps!r}")
    per = [_validate(t, P[:, i], Rot[:, i], None if U is None else U[:, i])
           for i in range(n)]
    times = _frame_times(t, float(fps))
    rec_times = times - t[0]
    allp = P.reshape(-1, 3)
    extent = float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0)))
    a = max(0.2, 0.04 * extent)
    L_ref = 1.6 * a
    frames = []
    for i, (ti, pi, Ri, ui) in enumerate(per):
        p_I, R_I, u = _resample(ti, pi, Ri, ui, times)
        if u is not None:
            h = hov[i]
            if not np.isfinite(h):
                pos = ui[ui > 0]
                h = float(np.median(pos)) if pos.size else 1.0
            if not h > 0:
                raise ValueError(f"write_formation_animation: hover_thrust[{i}] must be > 0")
            lengths = L_ref * np.clip(u / h, 0.0, _MAX_THRUST_RATIO)
        else:
            lengths = np.full(times.size, L_ref)
        frames.append((p_I @ FLIP.T, np.einsum("ij,kjl->kil", FLIP, R_I),
                       np.maximum(lengths, 1e-3 * a)))
    owned = meshcat is None
    if owned:
        meshcat = _make_meshcat()
    root = MESHCAT_PREFIX
    try:
        meshcat.StopRecording()
        meshcat.DeleteRecording()
        meshcat.Delete(root)
        m = times.size
        K = int(min(_MAX_TRAIL_SEGMENTS, max(m - 1, 0)))
        bounds = np.linspace(0, m - 1, K + 1).round().astype(int) if K else np.array([0])
        segments = []
        for i, (p_W, _, _) in enumerate(frames):
            _draw_vehicle(meshcat, f"{root}/vehicle_{i}", a, thrust_shown=True)
            rgba = FORMATION_TRAIL_RGBA[i % len(FORMATION_TRAIL_RGBA)]
            for k in range(K):
                i0, i1 = int(bounds[k]), int(bounds[k + 1])
                if i1 <= i0:
                    continue
                name = f"{root}/trail_{i}/seg_{k:03d}"
                meshcat.SetLine(name, np.ascontiguousarray(p_W[i0:i1 + 1].T), 3.0,
                                Rgba(*rgba))
                segments.append((name, i1))
        meshcat.StartRecording(frames_per_second=float(fps),
                               set_visualizations_while_recording=True)
        for name, _ in segments:
            meshcat.SetProperty(name, "visible", False, time_in_recording=0.0)
        for j in range(m):
            tr = float(rec_times[j])
            for i, (p_W, R_W, lengths) in enumerate(frames):
                vehicle = f"{root}/vehicle_{i}"
                meshcat.SetTransform(vehicle, RigidTransform(RotationMatrix(R_W[j]), p_W[j]),
                                     time_in_recording=tr)
                L = float(lengths[j])
                meshcat.SetProperty(f"{vehicle}/thrust/shaft", "scale", [1.0, 1.0, L],
                                    time_in_recording=tr)
                meshcat.SetTransform(f"{vehicle}/thrust_head",
                                     RigidTransform([0.0, 0.0, -L - 0.3 * a]),
                                     time_in_recording=tr)
        _publish(meshcat, segments, rec_times)
        pts = np.vstack([f[0] for f in frames])
        _camera(meshcat, pts, radius_pad=1.3 * a + max(float(f[2].max()) for f in frames))
        page = meshcat.StaticHtml()
    finally:
        if owned:
            del meshcat
    return _write_page(path, page, title)


def _publish(meshcat, segments, rec_times):
    """Show each trail segment from its time on, then publish the recording (played
    once, held at the end)."""
    for name, i1 in segments:
        meshcat.SetProperty(name, "visible", True, time_in_recording=float(rec_times[i1]))
    recording = meshcat.get_mutable_recording()
    recording.set_autoplay(True)
    recording.set_repetitions(1)
    recording.set_clamp_when_finished(True)
    meshcat.PublishRecording()
    meshcat.StopRecording()


def _write_page(path, page, title):
    """Write the self-contained page (with its title) atomically; return ``path``."""
    if title is not None:
        page = _add_title(page, title)
    parent = os.path.dirname(os.fspath(path))
    if parent:
        os.makedirs(parent, exist_ok=True)
    atomic_write_text(path, page)
    return path
