"""Figures of se3drake.reports.plots: files exist, are PNGs of the right size, are not blank."""

import numpy as np
import pytest
from matplotlib.image import imread

from se3drake.reports import plots
from se3drake.run import summary
from se3drake.core.geometry import so3_exp

WIDTH, HEIGHT = (int(round(s * plots.DPI)) for s in plots.FIGSIZE)
TARGET = np.array([1.0, -0.5, -2.0])


def synthetic_run(n=400, t_end=10.0, mass=2.0, g=9.81):
    """Damped spiral from (0, 0, 0) into TARGET; R decays from a large tilt to I."""
    t = np.linspace(0.0, t_end, n)
    decay = np.exp(-0.6 * t)
    x = TARGET[None, :] + decay[:, None] * np.column_stack([
        -TARGET[0] * np.cos(2.0 * t), -TARGET[1] * np.cos(2.0 * t) + 0.8 * np.sin(2.0 * t),
        -TARGET[2] * np.ones_like(t)])
    v = np.gradient(x, t, axis=0)
    axis = np.array([1.0, 0.4, 0.2]) / np.linalg.norm([1.0, 0.4, 0.2])
    R = np.array([so3_exp(2.5 * d * axis) @ so3_exp(0.3 * d * np.sin(3 * tk) * np.array([0, 0, 1.0]))
                  for tk, d in zip(t, decay)])
    u = np.column_stack([mass * g * (1.0 + 0.5 * decay * np.cos(3.0 * t)),
                         decay * np.sin(4.0 * t), 0.5 * decay * np.cos(2.0 * t),
                         -0.3 * decay])
    return t, x, v, R, u


def assert_png(path):
    assert path.exists() and path.stat().st_size > 0
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = imread(path)
    assert img.shape[:2] == (HEIGHT, WIDTH), (path.name, img.shape)
    rgb = img[..., :3]
    # Not blank: a white canvas has variance 0; drawn lines and text give far more.
    assert rgb.var() > 1e-3, (path.name, rgb.var())
    # Something other than the white background covers a visible fraction.
    assert (rgb.min(axis=-1) < 0.9).mean() > 0.01, path.name
    return img


def test_synthetic_run_is_what_it_claims():
    t, x, v, R, u = synthetic_run()
    np.testing.assert_allclose(x[0], 0.0, atol=1e-12)
    assert np.linalg.norm(x[-1] - TARGET) < summary.SETTLING_BAND
    for Rk in R[::37]:
        np.testing.assert_allclose(Rk.T @ Rk, np.eye(3), atol=1e-12)
    assert plots.tilt_angle(R[0]) > 1.0 and plots.tilt_angle(R[-1]) < 0.05


def test_plot_position_run_writes_four_pngs(tmp_path):
    t, x, v, R, u = synthetic_run()
    paths = plots.plot_position_run(tmp_path / "run", t, x, v, R, u, TARGET, title="synthetic",
                                    prefix="case1_", hover_thrust=2.0 * 9.81)
    names = [p.name for p in paths]
    assert names == ["case1_trajectory.png", "case1_speed.png",
                     "case1_body_axes_sphere.png", "case1_inputs.png"]
    imgs = [assert_png(p) for p in paths]
    # Different figures, not the same picture four times.
    for i in range(len(imgs)):
        for j in range(i + 1, len(imgs)):
            assert np.abs(imgs[i][..., :3] - imgs[j][..., :3]).mean() > 1e-3


def test_plot_position_run_accepts_row_major_rotations(tmp_path):
    t, x, v, R, u = synthetic_run(n=60)
    a = plots.plot_position_run(tmp_path / "a", t, x, v, R, u, TARGET)
    b = plots.plot_position_run(tmp_path / "b", t, x, v, R.reshape(-1, 9), u, TARGET)
    sphere_a, sphere_b = (imread(p[2]) for p in (a, b))
    np.testing.assert_array_equal(sphere_a, sphere_b)
    with pytest.raises(ValueError):
        plots.plot_position_run(tmp_path / "c", t, x, v, R[:-1], u, TARGET)
    with pytest.raises(ValueError):
        plots.plot_position_run(tmp_path / "c", t, x[:, :2], v, R, u, TARGET)


def test_plot_overlay_writes_one_png(tmp_path):
    runs = []
    for k, (label, scale) in enumerate([("rotation matrix", 1.0), ("quaternion", 0.6),
                                        ("with noise", 1.3)]):
        t, x, v, R, u = synthetic_run(n=300 + 50 * k)
        runs.append((label, t, TARGET + scale * (x - TARGET), R, u * scale))
    paths = plots.plot_overlay(tmp_path, runs, TARGET, "compare")
    assert [p.name for p in paths] == ["compare.png"]
    assert_png(paths[0])
    with pytest.raises(ValueError):
        plots.plot_overlay(tmp_path, [], TARGET, "empty")


def test_tilt_angle_and_settling_time():
    # tilt of a rotation about e1 by a is a; a rotation about e3 does not tilt.
    for a in (0.0, 0.3, 1.5, 3.0):
        assert plots.tilt_angle(so3_exp([a, 0.0, 0.0])) == pytest.approx(a, abs=1e-9)
        assert plots.tilt_angle(so3_exp([0.0, 0.0, a])) == pytest.approx(0.0, abs=1e-7)
    t = np.linspace(0.0, 10.0, 1001)
    err = np.exp(-t)
    # exp(-t) < 0.05 for t > ln 20 ~ 2.996
    assert summary.settling_time(t, err) == pytest.approx(np.log(20.0), abs=0.011)
    assert summary.settling_time(t, np.ones_like(t)) is None
    bump = err.copy()
    bump[600] = 0.1                                     # leaves the band at t = 6
    assert summary.settling_time(t, bump) == pytest.approx(6.01)


def test_plots_leave_pyplot_and_the_backend_alone(tmp_path):
    """The module draws on Agg canvases: it neither imports pyplot nor switches backends."""
    import subprocess
    import sys
    code = (
        "import sys, numpy as np, matplotlib\n"
        "matplotlib.rcParams['backend'] = 'svg'\n"
        "from se3drake.reports import plots\n"
        "t = np.linspace(0, 1, 20); x = np.zeros((20, 3)); R = np.tile(np.eye(3), (20, 1, 1))\n"
        f"plots.plot_position_run({str(tmp_path)!r}, t, x, x, R, np.zeros((20, 4)), [0, 0, 0])\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "assert matplotlib.rcParams['backend'] == 'svg', matplotlib.rcParams['backend']\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert len(list(tmp_path.glob("*.png"))) == 4
