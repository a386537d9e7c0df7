"""Reference trajectories (se3drake.blocks.reference.analytic): exact jets, minimum snap, validation."""

import math
from dataclasses import dataclass, field
from typing import Union

import numpy as np
import pytest
import pydrake.symbolic as sym
from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.yaml import yaml_load_typed

from se3drake.run import codegen
from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.blocks.reference.trajectory import (REFERENCE_SIZE, ReferenceTrajectory,
                                                  check_thrust_margin, initial_state)
from se3drake.blocks.reference.analytic import Circle, FigureEight, Helix, Hover
from se3drake.blocks.reference.waypoints import Waypoints
from se3drake.blocks.control.saturated_pd import SaturatedPD

#: component k's time derivative is component NEXT[k] (position .. jerk, yaw, yaw rate)
NEXT = {k: k + 3 for k in range(12)}
NEXT.update({15: 16, 16: 17})

WAYPOINTS = dict(points=[[0.0, 0.0, -1.0], [2.0, 1.0, -2.0], [3.0, -1.0, -2.5],
                         [1.0, -2.0, -1.5], [0.0, 0.0, -1.0]],
                 times=[0.5, 2.0, 3.5, 5.5, 7.0], yaws=[0.0, 0.5, 1.0, 0.2, -0.3])


def laws():
    return {
        "hover": Hover(position=[1.0, -2.0, -3.0], yaw=0.7),
        "circle": Circle(center=[1.0, 2.0, -3.0], radius=2.0, speed=3.0, phase=0.4),
        "circle_tangent": Circle(radius=1.5, period=4.0, direction=-1.0, yaw_mode="tangent",
                                 yaw=0.1),
        "figure_eight": FigureEight(center=[0.0, 1.0, -2.0], a=3.0, b=2.0, period=6.0, yaw=0.3),
        "helix": Helix(radius=2.0, speed=2.0, climb_rate=0.7, yaw_mode="tangent"),
        "waypoints": Waypoints(**WAYPOINTS),
    }


SAMPLE_TIMES = [0.05, 0.9, 1.7, 2.6, 4.1, 5.0, 6.3, 6.9]


@pytest.fixture(scope="module")
def all_laws():
    return {k: v.check() for k, v in laws().items()}


# --------------------------------------------------------------------------
# exact derivatives
# --------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(laws()))
def test_derivatives_match_central_differences(all_laws, name):
    law = all_laws[name]
    h = 1e-5
    for t in SAMPLE_TIMES:
        fd = (law.jet(t + h) - law.jet(t - h)) / (2 * h)
        j = law.jet(t)
        for k, nxt in NEXT.items():
            scale = 1.0 + abs(j[nxt])
            assert abs(fd[k] - j[nxt]) < 2e-6 * scale, (name, t, k, fd[k], j[nxt])


@pytest.mark.parametrize("name", list(laws()))
def test_autodiff_gradient_is_the_next_derivative(all_laws, name):
    law = all_laws[name]
    for t in SAMPLE_TIMES + [-1.0, 8.0]:
        jad = law.jet(AutoDiffXd(t, np.array([1.0])))
        assert jad.shape == (REFERENCE_SIZE,)
        value = np.array([e.value() for e in jad])
        np.testing.assert_allclose(value, law.jet(t), rtol=1e-12, atol=1e-12)
        grad = np.array([e.derivatives()[0] for e in jad])
        j = law.jet(t)
        for k, nxt in NEXT.items():
            assert abs(grad[k] - j[nxt]) < 1e-9 * (1.0 + abs(j[nxt])), (name, t, k)


@pytest.mark.parametrize("name", list(laws()))
def test_system_converts_and_symbolic_output_matches_float(all_laws, name):
    law = all_laws[name]
    system = ReferenceTrajectory(law)
    assert system.num_input_ports() == 0
    port = system.GetOutputPort("reference")
    assert port.size() == REFERENCE_SIZE
    ctx = system.CreateDefaultContext()
    symbolic = system.ToSymbolic()
    sctx = symbolic.CreateDefaultContext()
    tv = sym.Variable("t")
    sctx.SetTime(sym.Expression(tv))
    out = symbolic.GetOutputPort("reference").Eval(sctx)
    autodiff = system.ToAutoDiffXd()
    actx = autodiff.CreateDefaultContext()
    for t in [-0.5, 0.0, 0.5, 1.3, 3.5, 6.8, 7.0, 9.0]:
        ctx.SetTime(t)
        expected = port.Eval(ctx)
        np.testing.assert_allclose(expected, law.jet(t), rtol=0, atol=0)
        env = {tv: t}
        got = np.array([e.Evaluate(env) for e in out])
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
        actx.SetTime(AutoDiffXd(t, np.array([1.0])))
        ad = autodiff.GetOutputPort("reference").Eval(actx)
        np.testing.assert_allclose([e.value() for e in ad], expected, rtol=1e-12, atol=1e-12)


def test_symbolic_jet_compiles_with_codegen(all_laws):
    """The compiled fast path's generator accepts the nested if_then_else (Python backend)."""
    law = all_laws["waypoints"]
    tv = sym.Variable("t")
    prog = codegen.Program([tv])
    nodes = [prog.add(e) for e in law.jet(tv)]
    namespace = {}
    exec(codegen.emit_python(prog, [("f", nodes, [])]), namespace)
    for t in [0.0, 1.0, 2.0, 4.4, 7.0, 7.5]:
        y = [0.0] * REFERENCE_SIZE
        assert namespace["f"]([t], y, [0.0]) == 0
        np.testing.assert_allclose(y, law.jet(t), rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------
# minimum snap
# --------------------------------------------------------------------------
def test_min_snap_passes_through_waypoints_and_holds_outside(all_laws):
    law = all_laws["waypoints"]
    P, T, Y = (np.array(WAYPOINTS["points"]), WAYPOINTS["times"], WAYPOINTS["yaws"])
    assert law.solver_name == "EqConstrainedQP"
    assert law.end_time() == 7.0
    for i, t in enumerate(T):
        j = law.jet(t)
        np.testing.assert_allclose(j[0:3], P[i], atol=1e-10)
        assert abs(j[15] - Y[i]) < 1e-10
    for t, i in [(-3.0, 0), (0.2, 0), (7.0, -1), (100.0, -1)]:
        j = law.jet(t)
        np.testing.assert_array_equal(j[0:3], P[i])
        np.testing.assert_array_equal(j[3:15], 0.0)
        assert j[15] == Y[i] and j[16] == 0.0 and j[17] == 0.0
    x0, v0 = initial_state(law)
    np.testing.assert_array_equal(x0, P[0])
    np.testing.assert_array_equal(v0, 0.0)


def test_min_snap_continuity_up_to_snap_and_rest_at_the_ends(all_laws):
    law = all_laws["waypoints"]
    N = len(WAYPOINTS["points"]) - 1
    for i in range(N - 1):
        left, right = law.segment_jet(i, 1.0), law.segment_jet(i + 1, 0.0)
        np.testing.assert_allclose(left, right, rtol=1e-9, atol=1e-9)
        assert np.max(np.abs(right[3:6])) > 0.1  # passes interior waypoints moving
    for j in (law.segment_jet(0, 0.0), law.segment_jet(N - 1, 1.0)):
        np.testing.assert_allclose(j[3:15], 0.0, atol=1e-9)
        np.testing.assert_allclose(j[16:18], 0.0, atol=1e-9)
    # a closer look: the crackle (5th derivative, not stored) jumps, the snap does not
    pp = law.to_piecewise_polynomial()
    for i, t in enumerate(law.breaks):
        if 0 < i < N:
            np.testing.assert_allclose(pp.derivative(4).value(t).ravel(),
                                       law.segment_jet(i - 1, 1.0)[12:15], atol=1e-8)
    for t in [0.7, 2.9, 6.1]:
        for r in range(5):
            np.testing.assert_allclose(pp.derivative(r).value(t).ravel(),
                                       law.jet(t)[3 * r:3 * r + 3], rtol=1e-9, atol=1e-9)


def _gauss_snap_cost(law, n=12):
    """Integral of |snap|^2 by Gauss-Legendre quadrature of the jet, per segment."""
    s, w = np.polynomial.legendre.leggauss(n)
    b = law.breaks
    total = 0.0
    for t0, t1 in zip(b[:-1], b[1:]):
        ts = 0.5 * (t1 - t0) * s + 0.5 * (t1 + t0)
        total += 0.5 * (t1 - t0) * sum(wk * np.sum(law.jet(tk)[12:15] ** 2)
                                       for wk, tk in zip(w, ts))
    return total


def _null_space(A, tol=1e-10):
    u, sv, vt = np.linalg.svd(A)
    rank = int(np.sum(sv > tol * sv[0]))
    return vt[rank:].T


def test_min_snap_is_optimal(all_laws):
    law = all_laws["waypoints"]
    cost = law.snap_cost()
    assert cost > 0
    assert abs(_gauss_snap_cost(law) - cost) < 1e-9 * cost
    H, A, B = law.qp_matrices()
    Z = law.coefficients
    ns = _null_space(A)
    assert ns.shape[1] == A.shape[1] - A.shape[0] > 0
    rng = np.random.default_rng(0)
    for axis in range(4):
        z = Z[:, axis, :].reshape(-1)
        np.testing.assert_allclose(A @ z, B[:, axis], atol=1e-9)
        # KKT: the gradient H z has no component along feasible directions
        g = ns.T @ (H @ z)
        assert np.max(np.abs(g)) < 1e-8 * (1.0 + np.max(np.abs(H @ z)))
        for _ in range(5):
            dz = ns @ rng.normal(size=ns.shape[1]) * 1e-2
            assert (z + dz) @ H @ (z + dz) >= z @ H @ z


def test_min_snap_beats_stop_at_every_waypoint():
    """Another feasible interpolant: rest-to-rest degree-9 smoothstep on every segment
    (C^4 at the waypoints since all its derivatives vanish there)."""
    law = Waypoints(points=WAYPOINTS["points"], times=WAYPOINTS["times"]).check()
    P, T = np.array(WAYPOINTS["points"]), np.array(WAYPOINTS["times"])
    smooth = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
    snap2 = (smooth.deriv(4) ** 2).integ()
    unit = snap2(1.0) - snap2(0.0)
    assert abs(smooth(1.0) - 1.0) < 1e-12
    alt = sum(unit * np.sum((P[i + 1] - P[i]) ** 2) / (T[i + 1] - T[i]) ** 7
              for i in range(len(T) - 1))
    assert law.snap_cost() < alt
    # with two waypoints the QP has no freedom: it *is* the smoothstep
    two = Waypoints(points=[[0.0, 0.0, 0.0], [1.0, -2.0, 3.0]], times=[1.0, 3.0]).check()
    for t in [1.3, 2.0, 2.9]:
        np.testing.assert_allclose(two.jet(t)[0:3], np.array([1.0, -2.0, 3.0])
                                   * smooth((t - 1.0) / 2.0), atol=1e-10)


def test_min_snap_degree_7_and_large_coordinates():
    pts = [[1000.0, -500.0, -100.0], [1010.0, -495.0, -102.0], [1025.0, -490.0, -101.0]]
    law = Waypoints(points=pts, times=[0.0, 4.0, 9.0], degree=7).check()
    for t, p in zip([0.0, 4.0], pts):
        np.testing.assert_allclose(law.jet(t)[0:3], p, atol=1e-8)
    np.testing.assert_allclose(law.segment_jet(0, 1.0), law.segment_jet(1, 0.0), atol=1e-8)
    np.testing.assert_allclose(law.segment_jet(1, 1.0)[3:15], 0.0, atol=1e-8)
    with pytest.raises(ValueError, match="degree = 7 is too low for 1 segment"):
        Waypoints(points=pts[:2], times=[0.0, 1.0], degree=7).check()


def test_times_from_cruise_speed():
    law = Waypoints(points=[[0, 0, 0], [3, 4, 0], [3, 4, -6], [3, 4, -8]], speed=2.0).check()
    np.testing.assert_allclose(law.breaks, [0.0, 5.0, 8.0, 10.0])  # 2*5/2, 6/2, 2*2/2
    assert Waypoints(points=[[0, 0, 0], [3, 4, 0]], speed=1.0).check().end_time() == 10.0
    # constant yaw when yaws is empty
    j = law.jet(6.0)
    assert j[15] == 0.0 and j[16] == 0.0 and j[17] == 0.0


# --------------------------------------------------------------------------
# closed forms
# --------------------------------------------------------------------------
def test_closed_forms_at_t0_and_geometry():
    c = Circle(center=[1.0, 2.0, -3.0], radius=2.0, speed=3.0, phase=0.5).check()
    x0, v0 = initial_state(c)
    np.testing.assert_allclose(x0, [1 + 2 * math.cos(0.5), 2 + 2 * math.sin(0.5), -3.0])
    assert abs(np.linalg.norm(v0) - 3.0) < 1e-12
    for t in [0.3, 2.0, 5.0]:
        j = c.jet(t)
        assert abs(np.linalg.norm(j[0:3] - [1, 2, -3]) - 2.0) < 1e-12
        assert abs(np.linalg.norm(j[6:9]) - 4.5) < 1e-12  # v^2 / r
    assert abs(Circle(period=5.0, speed=100.0).check().angular_rate - 2 * math.pi / 5) < 1e-15
    ct = Circle(radius=1.5, period=4.0, direction=-1.0, yaw_mode="tangent").check()
    for t in [0.0, 1.1, 3.7]:
        j = ct.jet(t)
        heading = np.array([math.cos(j[15]), math.sin(j[15])])
        np.testing.assert_allclose(heading, j[3:5] / np.linalg.norm(j[3:5]), atol=1e-12)
    hx = Helix(center=[0, 0, -1.0], climb_rate=0.5).check()
    assert hx.jet(4.0)[2] == -3.0 and hx.jet(4.0)[5] == -0.5
    f8 = FigureEight(center=[0, 0, -2.0], a=3.0, b=2.0, period=6.0).check()
    x0, v0 = initial_state(f8)
    w = 2 * math.pi / 6.0
    np.testing.assert_allclose(x0, [0, 0, -2.0], atol=1e-15)
    np.testing.assert_allclose(v0, [3 * w, 2 * w, 0.0], atol=1e-12)
    np.testing.assert_allclose(f8.jet(6.0)[0:3], [0, 0, -2.0], atol=1e-12)  # periodic


@pytest.mark.parametrize("name", ["circle", "circle_tangent", "figure_eight", "helix",
                                  "waypoints", "hover"])
def test_peak_acceleration_matches_dense_sampling(all_laws, name):
    law = all_laws[name]
    peak = law.peak_acceleration()
    ts = np.linspace(0.0, 12.0, 6001)
    acc = np.array([law.jet(t)[6:9] for t in ts])
    sampled = np.max(np.abs(acc), axis=0)
    assert np.all(sampled <= peak.abs + 1e-9)
    np.testing.assert_allclose(sampled, peak.abs, rtol=1e-4, atol=1e-9)
    for j in range(3):
        assert abs(abs(law.jet(peak.times[j])[6 + j]) - peak.abs[j]) < 1e-9 * (1 + peak.abs[j])
    assert abs(max(0.0, acc[:, 2].max()) - peak.max_down) < 1e-4 * (1 + peak.max_down)


# --------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    (dict(points=[[0, 0, 0]], times=[0.0]), r"Waypoints\.points needs at least 2 waypoints, got 1"),
    (dict(points=[], speed=1.0), r"Waypoints\.points needs at least 2"),
    (dict(points=[[0, 0, 0], [1, 0, 0], [2, 0, 0]], times=[0.0, 1.0, 1.0]),
     r"Waypoints\.times must increase strictly: times\[2\] = 1 <= times\[1\] = 1"),
    (dict(points=[[0, 0, 0], [1, 0, 0]], times=[1.0, 0.5]), r"times\[1\] = 0\.5 <= times\[0\]"),
    (dict(points=[[0, 0, 0], [1, 0, 0]], times=[0.0, 1.0, 2.0]),
     r"Waypoints\.times has 3 entries but points has 2"),
    (dict(points=[[0, 0, 0], [1, float("nan"), 0]], times=[0.0, 1.0]),
     r"Waypoints\.points\[1\] must be 3 finite numbers"),
    (dict(points=[[0, 0, 0], [1, 0]], times=[0.0, 1.0]), r"Waypoints\.points\[1\] must be 3"),
    (dict(points=[[0, 0, 0], [1, 0, 0]], times=[0.0, float("nan")]),
     r"Waypoints\.times\[1\] must be finite, got nan"),
    (dict(points=[[0, 0, 0], [1, 0, 0]], times=[0.0, 1.0], yaws=[0.0]),
     r"Waypoints\.yaws has 1 entries but points has 2"),
    (dict(points=[[0, 0, 0], [1, 0, 0]], times=[0.0, 1.0], yaw=float("inf")),
     r"Waypoints\.yaw must be finite"),
    (dict(points=[[0, 0, 0], [1, 0, 0]], times=[0.0, 1.0], speed=2.0),
     r"either times or speed, not both"),
    (dict(points=[[0, 0, 0], [1, 0, 0]]), r"Waypoints\.speed must be a finite number > 0"),
    (dict(points=[[0, 0, 0], [1, 0, 0], [1, 0, 0]], speed=1.0),
     r"Waypoints\.points\[2\] equals points\[1\]"),
    (dict(points=[[0, 0, 0], [1, 0, 0]], times=[0.0, 1.0], degree=6),
     r"Waypoints\.degree must be between 7 and 15, got 6"),
])
def test_bad_waypoints_raise_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Waypoints(**kwargs).check()


@pytest.mark.parametrize("law, match", [
    (Circle(radius=-1.0), r"Circle\.radius must be > 0, got -1"),
    (Circle(speed=0.0), r"Circle\.speed must be > 0"),
    (Circle(period=-2.0), r"Circle\.period must be >= 0"),
    (Circle(center=[0.0, float("nan"), 0.0]), r"Circle\.center must be 3 finite numbers"),
    (Circle(direction=2.0), r"Circle\.direction must be \+1 or -1, got 2"),
    (Circle(yaw_mode="sideways"), r"Circle\.yaw_mode must be 'constant' or 'tangent'"),
    (Helix(climb_rate=float("nan")), r"Helix\.climb_rate must be finite"),
    (FigureEight(period=0.0), r"FigureEight\.period must be > 0"),
    (FigureEight(b=-1.0), r"FigureEight\.b must be > 0"),
    (Hover(position=[0.0, 0.0]), r"Hover\.position must be 3 finite numbers"),
])
def test_bad_closed_forms_raise_naming_the_field(law, match):
    with pytest.raises(ValueError, match=match):
        law.check()
    with pytest.raises(ValueError, match=match):
        ReferenceTrajectory(law)


# --------------------------------------------------------------------------
# thrust margin
# --------------------------------------------------------------------------
@pytest.mark.parametrize("stage", [NestedSaturation(), SaturatedPD()])
def test_check_thrust_margin_circle(stage):
    fast = Circle(radius=10.0, speed=15.0)  # a = v^2/r = 22.5 m/s^2
    field_name = "M2" if isinstance(stage, NestedSaturation) else "M"
    with pytest.raises(ValueError, match=(rf"axis 1: \|a_d1\| reaches 22\.5 m/s\^2 at t = 0 s "
                                          rf"along the reference, exceeding "
                                          rf"{type(stage).__name__}\.{field_name}\[0\] = 5 "
                                          rf"m/s\^2 by 17\.5 m/s\^2")):
        check_thrust_margin(fast, stage, 9.81)
    peak = check_thrust_margin(Circle(radius=10.0, speed=3.0), stage, 9.81)
    np.testing.assert_allclose(peak.abs, [0.9, 0.9, 0.0])


def test_check_thrust_margin_vertical():
    dive = Waypoints(points=[[0, 0, -10.0], [0, 0, 0.0]], times=[0.0, 1.5])
    a3 = dive.check().peak_acceleration().abs[2]
    assert a3 > 9.81
    # through the stage's own check_reference (vertical condition only)
    with pytest.raises(ValueError, match=r"vertical acceleration \|a_d3\| = .* \(at t = "):
        check_thrust_margin(dive, NestedSaturation(), 9.81, per_axis=False)

    @dataclass
    class OldStage:  # a stage without check_reference: the fallback
        M2: list = field(default_factory=lambda: [5.0, 5.0, 5.0])

    with pytest.raises(ValueError, match=r"vertical: g - max a_d3 = 9\.81 - .* short by"):
        check_thrust_margin(dive, OldStage(), 9.81, per_axis=False)
    slow = Waypoints(points=[[0, 0, -10.0], [0, 0, 0.0]], times=[0.0, 20.0])
    check_thrust_margin(slow, OldStage(), 9.81)
    check_thrust_margin(slow, NestedSaturation(), 9.81)


# --------------------------------------------------------------------------
# scenarios
# --------------------------------------------------------------------------
def test_yaml_tags():
    @dataclass
    class Scenario:
        reference: Union[Hover, Waypoints, Circle, FigureEight, Helix] = field(
            default_factory=Hover)

    r = yaml_load_typed(schema=Scenario, data="reference: !Waypoints {points: [[0, 0, 0], "
                        "[1, 2, -3]], times: [0, 2]}").reference
    assert isinstance(r, Waypoints) and r.check().end_time() == 2.0
    r = yaml_load_typed(schema=Scenario, data="reference: !Circle {radius: 2.0, "
                        "yaw_mode: tangent}").reference
    assert isinstance(r, Circle) and r.radius == 2.0
    assert isinstance(yaml_load_typed(schema=Scenario, data="reference: !Hover {}").reference,
                      Hover)
    with pytest.raises(Exception, match="radius2"):
        yaml_load_typed(schema=Scenario, data="reference: !Circle {radius2: 1.0}")
