"""Meshcat animation export (se3drake.reports.animation.write_animation).

The synthetic trajectory: 3 s in which the vehicle flips from upside down
(R = Rx(pi)) to upright (R = I) about its x axis while climbing and moving
sideways.  The page is checked for the recorded animation (decoded from the
embedded Meshcat commands) and, when Chromium is available, rendered headless
twice: early in the animation (vehicle still inverted, trail not yet drawn)
and after it has finished (upright, full trail).  The colours of the body,
the thrust arrow and the trail are hues that Meshcat's default scene does
not contain, so their pixel counts and centroids locate them in the picture.
"""

import base64
import os
import re
import shutil
import signal
import subprocess
import tempfile

import numpy as np
import pytest

from se3drake.reports.animation import write_animation

DURATION = 3.0
FPS = 30.0
MASS, G = 2.0, 9.81


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _flip_trajectory(n=601):
    t = np.linspace(0.0, DURATION, n)
    s = t / DURATION
    s = s * s * (3 - 2 * s)                                   # smoothstep 0 -> 1
    position = np.column_stack([2.0 * s, np.sin(np.pi * s), -1.5 * s])  # z down: climbs 1.5 m
    rotation = np.array([_rx(np.pi * (1.0 - si)) for si in s])          # Rx(pi) -> I
    thrust = MASS * G * (1.0 + 0.3 * np.sin(2 * np.pi * t / DURATION))
    return t, position, rotation, thrust


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    t, p, R, u = _flip_trajectory()
    path = tmp_path_factory.mktemp("anim") / "flip.html"
    out = write_animation(str(path), t, p, R, thrust=u, title="flip test",
                          hover_thrust=MASS * G, fps=FPS)
    assert out == str(path)
    return path


def _meshcat_commands(html_text):
    """The msgpack-encoded Meshcat commands embedded in a StaticHtml page."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html_text)
    return [base64.b64decode(b) for b in blobs]


def test_page_contains_the_recorded_animation(page):
    assert page.exists()
    assert page.stat().st_size > 100_000
    text = page.read_text(encoding="utf-8")
    assert "<title>flip test</title>" in text
    commands = _meshcat_commands(text)
    assert commands, "no embedded Meshcat commands found"
    animations = [c for c in commands if c[:40].find(b"set_animation") >= 0]
    assert len(animations) == 1
    anim = animations[0]
    assert b"/se3drake/vehicle" in anim
    assert b".quaternion" in anim and b".position" in anim
    # One key per frame for each of the vehicle's position and quaternion
    # tracks at least: a single recorded pose would not pass.
    n_frames = int(DURATION * FPS) + 1
    assert anim.count(b"\xa4time") >= 2 * n_frames
    # The geometry itself is sent as objects (the animation only moves them).
    objects = b"".join(c for c in commands if b"set_object" in c[:40])
    for name in (b"/se3drake/vehicle/body", b"/se3drake/vehicle/thrust/shaft",
                 b"/se3drake/trail/seg_000"):
        assert name in objects


def test_reused_meshcat_is_cleaned_and_kept(tmp_path):
    from pydrake.geometry import Meshcat, MeshcatParams, Rgba, Sphere
    params = MeshcatParams()
    params.host, params.port = "localhost", 0
    meshcat = Meshcat(params)
    meshcat.SetObject("/se3drake/stale", Sphere(0.1), Rgba(1, 0, 0, 1))
    t, p, R, _ = _flip_trajectory(n=31)
    out = write_animation(tmp_path / "a.html", t, p, R, meshcat=meshcat)
    assert os.path.getsize(out) > 100_000
    assert not meshcat.HasPath("/se3drake/stale")
    assert meshcat.HasPath("/se3drake/vehicle/body")
    assert meshcat.HasPath("/se3drake/vehicle/thrust/shaft")


def test_an_offline_replay_prints_no_listening_line(tmp_path, capfd, caplog):
    """Drake's "Meshcat listening for connections at http://..." (INFO, from the C++
    constructor) is not shown when only the offline page is written; the level of
    Drake's logger is restored after it (a Meshcat of the user's still says it)."""
    import logging
    from pydrake.geometry import Meshcat, MeshcatParams
    drake = logging.getLogger("drake")
    caplog.set_level(logging.INFO, logger="drake")
    t, p, R, _ = _flip_trajectory(n=31)
    write_animation(tmp_path / "a.html", t, p, R)
    from se3drake.reports.animation import write_formation_animation
    write_formation_animation(tmp_path / "f.html", t, np.stack([p, p + 2.0], axis=1),
                              np.stack([R, R], axis=1))
    captured = capfd.readouterr()
    assert "listening" not in captured.out + captured.err
    assert not [r for r in caplog.records if "listening" in r.getMessage()]
    assert drake.level == logging.INFO
    params = MeshcatParams()
    params.host, params.port = "localhost", 0
    Meshcat(params)                          # not ours: its line is still logged
    assert [r for r in caplog.records if "listening" in r.getMessage()]


@pytest.mark.parametrize("bad", ["position", "rotation", "time", "thrust"])
def test_bad_input_is_rejected(tmp_path, bad):
    t, p, R, u = _flip_trajectory(n=11)
    if bad == "position":
        p = p[:, :2]
    elif bad == "rotation":
        R = R.copy()
        R[4] *= 2.0                       # not orthogonal
    elif bad == "time":
        t = t[::-1].copy()
    else:
        u = u[:-1]
    with pytest.raises(ValueError):
        write_animation(tmp_path / "x.html", t, p, R, thrust=u)
    assert not (tmp_path / "x.html").exists()


# --------------------------------------------------------------------------
# Headless rendering
# --------------------------------------------------------------------------
def _screenshot(html_path, png_path, budget_ms, timeout=60.0, attempts=2):
    """Render with headless Chromium (SwiftShader WebGL); the command of pydrake-facts.md."""
    for attempt in range(attempts):
        profile = tempfile.mkdtemp(prefix="se3drake-chromium-")
        cmd = ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
               "--no-first-run", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}",
               "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
               "--window-size=800,600", f"--virtual-time-budget={int(budget_ms)}",
               f"--screenshot={png_path}", f"file://{os.path.abspath(html_path)}"]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                start_new_session=True)
        try:
            _, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)   # the browser and its children only
            proc.communicate()
            err = b"timed out"
        finally:
            shutil.rmtree(profile, ignore_errors=True)
        if proc.returncode == 0 and os.path.exists(png_path):
            return png_path
    pytest.fail(f"chromium did not render {html_path} ({attempts} attempts): "
                f"{err.decode(errors='replace')[-2000:]}")


def _hue_masks(png_path):
    import matplotlib.colors as mcolors
    import matplotlib.image as mimage
    img = mimage.imread(png_path)[..., :3]
    hsv = mcolors.rgb_to_hsv(img)
    hue, sat, val = hsv[..., 0] * 360.0, hsv[..., 1], hsv[..., 2]
    body = (hue > 315) & (hue < 350) & (sat > 0.5) & (val > 0.25)      # BODY_RGBA, hue 330
    arrow = (hue > 262) & (hue < 300) & (sat > 0.5) & (val > 0.25)     # THRUST_RGBA, hue 285
    trail = (hue > 135) & (hue < 180) & (sat > 0.2) & (val > 0.3)      # TRAIL_RGBA, hue 159
    return img, body, arrow, trail


def _row_centroid(mask):
    rows, _ = np.nonzero(mask)
    return rows.mean()


@pytest.fixture(scope="module")
def screenshots(page, tmp_path_factory):
    if shutil.which("chromium") is None:
        pytest.skip("chromium is not on PATH (CI installs it with .ci/install_chromium.sh)")
    d = tmp_path_factory.mktemp("shots")
    # 500 ms of virtual time: the animation has just started (attitude still
    # within ~15 deg of upside down); 8000 ms: it has finished (clamped on the
    # last frame, upright).
    early = _screenshot(page, str(d / "early.png"), 500)
    final = _screenshot(page, str(d / "final.png"), 8000)
    return early, final


def test_rendered_final_frame_is_upright_with_thrust_up_and_trail(screenshots):
    _, final = screenshots
    img, body, arrow, trail = _hue_masks(final)
    assert img.shape[:2] == (600, 800)
    assert body.sum() > 30, f"vehicle body not visible ({body.sum()} px)"
    assert arrow.sum() > 30, f"thrust arrow not visible ({arrow.sum()} px)"
    assert trail.sum() > 100, f"trail not visible ({trail.sum()} px)"
    # R = I: thrust -u1 R e3 points up in the world, i.e. up in the picture
    # (smaller row index) from the body.
    assert _row_centroid(arrow) < _row_centroid(body) - 10


def test_rendered_animation_starts_inverted_without_trail(screenshots):
    early, final = screenshots
    _, body, arrow, trail = _hue_masks(early)
    _, body_final, _, trail_final = _hue_masks(final)
    assert body.sum() > 30 and arrow.sum() > 30
    # Upside down (R = Rx(pi)): the thrust arrow points down in the picture.
    # This also shows that the page plays the recording (the scene's static
    # state is the last, upright frame).
    assert _row_centroid(arrow) > _row_centroid(body) + 10
    # The trail appears as the vehicle flies: hardly any of it yet.
    assert trail.sum() < 0.3 * trail_final.sum()
    # It climbs 1.5 m (z down: position z goes 0 -> -1.5): higher in the picture.
    assert _row_centroid(body_final) < _row_centroid(body) - 30
