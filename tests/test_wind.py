"""Wind models (se3drake/blocks/environment/wind.py): Dryden statistics from the Drake diagram, the
shaping filters against the MIL-F-8785C autocorrelations, seeding, parameter checks,
gust timing, and scalar conversion of the WindSource.

Frames: inertial z down; the turbulence (u, v, w) is in the mean-wind axes.
"""

import numpy as np
import pytest
import pydrake.symbolic as sym
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.analysis import (DiscreteTimeApproximation, ResetIntegratorFromFlags,
                                      Simulator)
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Integrator, LinearSystem, LogVectorOutput

from se3drake.blocks.estimation.sensors import seed_random_sources
from se3drake.blocks.environment.wind import (ConstantWind, DrydenWind, GustWind, WindSource,
                                              add_wind, set_stationary_turbulence)

FT = 0.3048


# ---------------------------------------------------------------------------
# The standard's formulas and the filters (deterministic)
# ---------------------------------------------------------------------------
def test_scale_lengths_and_intensities_follow_mil_f_8785c():
    w = DrydenWind(mean_speed=8.0, altitude=10.0).check()
    h = 10.0 / FT
    Lu = h / (0.177 + 0.000823 * h) ** 1.2 * FT
    np.testing.assert_allclose(w.scale_lengths(), [Lu, Lu, 10.0], rtol=1e-12)
    sw = 0.8
    su = sw / (0.177 + 0.000823 * h) ** 0.4
    np.testing.assert_allclose(w.intensities(), [su, su, sw], rtol=1e-12)
    # At 1000 ft the low-altitude model meets the medium/high-altitude one:
    # L_u = L_v = L_w = 1000 ft and sigma_u = sigma_v = sigma_w.
    top = DrydenWind(mean_speed=8.0, altitude=1000 * FT).check()
    np.testing.assert_allclose(top.scale_lengths(), [1000 * FT] * 3, rtol=1e-12)
    np.testing.assert_allclose(top.intensities(), [0.8] * 3, rtol=1e-12)
    # Override, frozen speed, axes, mean.
    o = DrydenWind(mean_speed=4.0, direction=90.0, intensity=[1.0, 2.0, 3.0],
                   airspeed=12.0).check()
    np.testing.assert_allclose(o.intensities(), [1, 2, 3])
    assert o.frozen_speed() == 12.0
    np.testing.assert_allclose(o.mean_velocity(), [0.0, 4.0, 0.0], atol=1e-15)
    A = o.axes()
    np.testing.assert_allclose(A.T @ A, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(A), 1.0)
    np.testing.assert_allclose(A[:, 2], [0, 0, 1])
    assert DrydenWind(mean_speed=4.0).frozen_speed() == 4.0


@pytest.mark.parametrize("altitude, speed", [(2.0, 3.0), (10.0, 5.0), (150.0, 15.0)])
def test_filters_have_the_dryden_variance_and_autocorrelation(altitude, speed):
    """Exactly (no sampling): C e^{A tau} P C^T of each filter, P its stationary
    covariance under unit-intensity white noise, equals R(tau) of MIL-F-8785C."""
    w = DrydenWind(mean_speed=speed, altitude=altitude).check()
    A, B, C, D = w.state_space()
    P = w.stationary_covariance()
    T = w.time_constants()
    s2 = w.intensities() ** 2
    np.testing.assert_allclose(np.diag(C @ P @ C.T), s2, rtol=1e-10)
    for tau in (0.1 * T[2], 0.5 * T[2], T[2], 0.5 * T[0], T[0], 3.0 * T[0]):
        Phi = DiscreteTimeApproximation(LinearSystem(A, B, C, D), tau).A()   # e^{A tau}
        got = np.diag(C @ Phi @ P @ C.T)
        want = [s2[0] * np.exp(-tau / T[0]),
                s2[1] * (1 - tau / (2 * T[1])) * np.exp(-tau / T[1]),
                s2[2] * (1 - tau / (2 * T[2])) * np.exp(-tau / T[2])]
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-12 * s2.max())
    np.testing.assert_allclose(w.autocorrelation([0.0])[:, 0], s2)


def test_sampled_white_noise_scaling_error_is_small():
    """Held N(0,1) samples scaled by 1/sqrt(dt): the exact time-averaged variance of
    the filters is within 2.5 % of sigma^2 at the largest period allowed (0.05 L_w/V),
    and the error shrinks with dt (first order)."""
    base = dict(mean_speed=6.0, altitude=5.0)
    T_w = DrydenWind(**base).check().time_constants()[2]
    errs = []
    for frac in (0.05, 0.01):
        w = DrydenWind(period=frac * T_w, **base).check()
        r = w.sampled_variances() / w.intensities() ** 2
        assert np.all(r <= 1.0) and np.all(r >= 0.975), r
        errs.append(1.0 - r)
    assert np.all(errs[1] < 0.25 * errs[0])


# ---------------------------------------------------------------------------
# The Drake diagram: statistics, reproducibility
# ---------------------------------------------------------------------------
def simulate_wind(wind, duration, stationary=True, log_period=None, fixed_step=True):
    b = DiagramBuilder()
    port, sources = add_wind(b, wind)
    log = LogVectorOutput(port, b, publish_period=log_period or wind.period)
    d = b.Build()
    sim = Simulator(d)
    if fixed_step:   # one step per noise sample (the filters are linear, RK3 is ample)
        ResetIntegratorFromFlags(sim, "runge_kutta3", wind.period).set_fixed_step_mode(True)
    ctx = sim.get_mutable_context()
    seed_random_sources(sources, ctx)
    if stationary:
        set_stationary_turbulence(d, ctx, wind)
    sim.AdvanceTo(duration)
    lg = log.FindLog(ctx)
    return lg.sample_times(), lg.data()


def _integral_of_squared(rho, T):
    """int_{-inf}^{inf} rho(tau)^2 d tau for a normalised autocorrelation (numerically)."""
    tau = np.linspace(0.0, 40.0 * T, 200001)
    return 2.0 * np.trapezoid(rho(tau) ** 2, tau)


def test_dryden_diagram_variance_and_autocorrelation_match_the_model():
    """A 40000 s run (about 5000 correlation times of u).

    Tolerances: the sample variance (and the autocovariance at any lag, Bartlett's
    formula bounded by Cauchy-Schwarz) of a Gaussian process has standard deviation
    sigma^2 sqrt(2 I / D), I = int rho^2 d tau (= T for u's exponential, 0.625 T for
    the Dryden form of v, w), D the duration; we allow 4 of them plus the exact
    discretisation bias of the sampled noise (``sampled_variances``, below 1 % here).
    """
    wind = DrydenWind(mean_speed=10.0, direction=30.0, altitude=200.0, airspeed=40.0,
                      period=0.1, seed=5).check()
    T = wind.time_constants()
    assert wind.period <= 0.02 * T.min()
    duration = 40000.0
    t, data = simulate_wind(wind, duration)
    y = wind.axes().T @ (data - wind.mean_velocity()[:, None])     # (u, v, w)
    s2 = wind.intensities() ** 2
    bias = np.abs(wind.sampled_variances() / s2 - 1.0)
    assert np.all(bias < 0.01)
    rhos = [lambda x, T=T[0]: np.exp(-x / T),
            lambda x, T=T[1]: (1 - x / (2 * T)) * np.exp(-x / T),
            lambda x, T=T[2]: (1 - x / (2 * T)) * np.exp(-x / T)]
    dt = wind.period
    for k in range(3):
        I = _integral_of_squared(rhos[k], T[k])
        if k == 0:
            assert np.isclose(I, T[0], rtol=1e-6)
        else:
            assert np.isclose(I, 0.625 * T[k], rtol=1e-6)
        rel_std = np.sqrt(2.0 * I / duration)
        tol = 4.0 * rel_std + bias[k]
        x = y[k]
        # mean: std sigma sqrt(int rho / D)
        tau = np.linspace(0.0, 40.0 * T[k], 200001)
        mean_std = np.sqrt(s2[k] * 2.0 * np.trapezoid(rhos[k](tau), tau) / duration)
        assert abs(x.mean()) < 4.0 * mean_std, (k, x.mean(), mean_std)
        x = x - x.mean()
        var = x @ x / x.size
        assert abs(var / s2[k] - 1.0) < tol, (k, var / s2[k], tol)
        for lag_T in (0.5, 1.0, 2.0):
            lag = int(round(lag_T * T[k] / dt))
            c = x[:-lag] @ x[lag:] / (x.size - lag)
            model = wind.autocorrelation([lag * dt])[k, 0]
            assert abs(c - model) < tol * s2[k], (k, lag_T, c / s2[k], model / s2[k], tol)


def test_dryden_seeded_runs_reproduce_and_seeds_differ():
    wind = DrydenWind(mean_speed=6.0, altitude=5.0, period=0.01, seed=3)
    _, a = simulate_wind(wind, 20.0)
    _, b = simulate_wind(wind, 20.0)
    np.testing.assert_array_equal(a, b)
    _, c = simulate_wind(DrydenWind(mean_speed=6.0, altitude=5.0, period=0.01, seed=4), 20.0)
    assert np.max(np.abs(a - c)) > 0.1
    # Started at rest (no stationary draw) the turbulence is zero at t = 0.
    t, d = simulate_wind(wind, 1.0, stationary=False)
    np.testing.assert_allclose(d[:, 0], wind.mean_velocity(), atol=1e-12)


def test_dryden_without_turbulence_is_the_mean_wind():
    b = DiagramBuilder()
    port, sources = add_wind(b, DrydenWind(mean_speed=0.0, direction=45.0))
    assert sources == []
    d = b.Build()
    np.testing.assert_allclose(port.Eval(port.get_system().GetMyContextFromRoot(
        d.CreateDefaultContext())), 0.0)
    b = DiagramBuilder()
    port, sources = add_wind(b, DrydenWind(mean_speed=2.0, intensity=[0.0, 0.0, 0.0]))
    assert sources == []
    ctx = b.Build().CreateDefaultContext()
    np.testing.assert_allclose(port.Eval(port.get_system().GetMyContextFromRoot(ctx)),
                               [2.0, 0.0, 0.0])


# ---------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("model, field, value", [
    (ConstantWind, "velocity", [1.0, 2.0]),
    (ConstantWind, "velocity", [1.0, float("nan"), 0.0]),
    (GustWind, "base", "abc"),
    (GustWind, "gust", [0.0, 0.0]),
    (GustWind, "onset", float("inf")),
    (GustWind, "rise_time", -0.1),
    (GustWind, "shape", "square"),
    (DrydenWind, "mean_speed", -1.0),
    (DrydenWind, "altitude", 0.0),
    (DrydenWind, "altitude", 400.0),
    (DrydenWind, "airspeed", -2.0),
    (DrydenWind, "period", 0.0),
    (DrydenWind, "period", 0.5),          # > 0.05 L_w / V
    (DrydenWind, "intensity", [1.0, -1.0, 0.0]),
    (DrydenWind, "intensity", [1.0, 1.0]),
    (DrydenWind, "seed", 1.5),
    (DrydenWind, "direction", "north"),
])
def test_bad_parameters_raise_naming_the_field(model, field, value):
    with pytest.raises(ValueError, match=rf"{model.__name__}\.{field}") as e:
        model(**{field: value}).check()
    assert repr(value)[:6] in str(e.value) or field == "period"


def test_turbulence_without_a_frozen_speed_is_refused():
    with pytest.raises(ValueError, match=r"DrydenWind\.airspeed"):
        DrydenWind(mean_speed=0.0, intensity=[1.0, 1.0, 1.0]).check()
    DrydenWind(mean_speed=0.0, intensity=[1.0, 1.0, 1.0], airspeed=5.0).check()


def test_add_wind_refuses_other_objects():
    with pytest.raises(TypeError, match="add_wind"):
        add_wind(DiagramBuilder(), {"velocity": [1, 2, 3]})


# ---------------------------------------------------------------------------
# Gusts and the WindSource
# ---------------------------------------------------------------------------
def _eval(system, t):
    ctx = system.CreateDefaultContext()
    ctx.SetTime(t)
    return system.GetOutputPort("wind_velocity").Eval(ctx)


def test_gust_onset_and_ramp_are_exact():
    base, gust = np.array([1.0, 0.0, 0.0]), np.array([2.0, -1.0, 0.5])
    step = WindSource(GustWind(base=base, gust=gust, onset=2.0))
    np.testing.assert_array_equal(_eval(step, np.nextafter(2.0, 0.0)), base)
    np.testing.assert_array_equal(_eval(step, 2.0), base + gust)
    np.testing.assert_array_equal(_eval(step, 0.0), base)
    lin = WindSource(GustWind(base=base, gust=gust, onset=2.0, rise_time=0.5))
    np.testing.assert_array_equal(_eval(lin, 2.0), base)
    np.testing.assert_allclose(_eval(lin, 2.25), base + 0.5 * gust, rtol=1e-15)
    np.testing.assert_array_equal(_eval(lin, 2.5), base + gust)
    np.testing.assert_array_equal(_eval(lin, 9.0), base + gust)
    cos = WindSource(GustWind(base=base, gust=gust, onset=2.0, rise_time=0.5, shape="cosine"))
    np.testing.assert_allclose(_eval(cos, 2.25), base + 0.5 * gust, rtol=1e-15)
    np.testing.assert_allclose(_eval(cos, 2.125), base + 0.5 * (1 - np.cos(np.pi / 4)) * gust,
                               rtol=1e-14)
    np.testing.assert_allclose(_eval(cos, 2.5), base + gust, rtol=1e-15)
    np.testing.assert_array_equal(_eval(WindSource(ConstantWind([3.0, 2.0, 1.0])), 7.0),
                                  [3.0, 2.0, 1.0])


@pytest.mark.parametrize("rise", [0.0, 0.3])
def test_simulator_lands_on_the_gust_breakpoints(rise):
    """The Simulator's steps end exactly at the onset (and at the end of the rise),
    a time no step would hit by chance: the WindSource's events.  The integral of a
    ramp gust is then exact to round-off; a step is discontinuous, and the stage at
    the end of the step that lands on the onset sees the gust already (one stage of
    one step, bounded by the integrator's error control)."""
    base, gust, t0, T = np.array([0.5, 0.0, 0.0]), np.array([2.0, -1.0, 0.5]), 1.2345678, 3.0
    b = DiagramBuilder()
    port, sources = add_wind(b, GustWind(base=base, gust=gust, onset=t0, rise_time=rise))
    assert sources == []
    integ = b.AddSystem(Integrator(3))
    b.Connect(port, integ.get_input_port())
    log = LogVectorOutput(port, b)          # every step
    d = b.Build()
    sim = Simulator(d)
    sim.get_mutable_integrator().set_maximum_step_size(1.0)
    sim.AdvanceTo(T)
    times = log.FindLog(sim.get_context()).sample_times()
    assert np.any(times == t0)
    if rise > 0:
        assert np.any(times == t0 + rise)
    got = integ.GetMyContextFromRoot(sim.get_context()).get_continuous_state_vector() \
        .CopyToVector()
    want = base * T + gust * (T - t0 - 0.5 * rise)
    tol = 1e-12 if rise > 0 else 1e-5
    np.testing.assert_allclose(got, want, rtol=0, atol=tol * np.abs(gust).max())


@pytest.mark.parametrize("wind", [
    ConstantWind([1.0, -2.0, 0.5]),
    GustWind(base=[1.0, 0.0, 0.0], gust=[0.0, 2.0, 1.0], onset=1.0),
    GustWind(base=[1.0, 0.0, 0.0], gust=[0.0, 2.0, 1.0], onset=1.0, rise_time=0.4),
    GustWind(base=[1.0, 0.0, 0.0], gust=[0.0, 2.0, 1.0], onset=1.0, rise_time=0.4,
             shape="cosine"),
])
def test_wind_source_converts_to_autodiff_and_symbolic(wind):
    src = WindSource(wind)
    ad = src.ToAutoDiffXd()
    sy = src.ToSymbolic()
    tv = sym.Variable("t")
    sctx = sy.CreateDefaultContext()
    sctx.SetTime(sym.Expression(tv))
    expr = sy.GetOutputPort("wind_velocity").Eval(sctx)
    for t in (0.0, 0.9, 1.0, 1.1, 1.2, 1.4, 1.5, 5.0):
        f = _eval(src, t)
        actx = ad.CreateDefaultContext()
        actx.SetTime(AutoDiffXd(t, [1.0]))
        a = ad.GetOutputPort("wind_velocity").Eval(actx)
        np.testing.assert_allclose([x.value() for x in a], f, rtol=1e-15, atol=0)
        np.testing.assert_allclose([e.Evaluate({tv: t}) for e in expr], f, rtol=1e-14, atol=0)
    # d/dt of the linear ramp inside the rise is gust / rise_time (AutoDiff through time).
    if isinstance(wind, GustWind) and wind.rise_time > 0 and wind.shape == "linear":
        actx = ad.CreateDefaultContext()
        actx.SetTime(AutoDiffXd(1.2, [1.0]))
        a = ad.GetOutputPort("wind_velocity").Eval(actx)
        np.testing.assert_allclose([x.derivatives()[0] for x in a],
                                   np.asarray(wind.gust) / wind.rise_time, rtol=1e-14)


def test_models_load_from_tagged_yaml():
    """Scenario files tag the models (``wind: !DrydenWind {...}``); field types must be
    real types (no ``from __future__ import annotations`` in se3drake/blocks/environment/wind.py)."""
    from dataclasses import dataclass
    from typing import Optional, Union
    from pydrake.common.yaml import yaml_load_typed

    @dataclass
    class Scenario:
        wind: Optional[Union[ConstantWind, GustWind, DrydenWind]] = None

    s = yaml_load_typed(schema=Scenario, data="wind: !DrydenWind {mean_speed: 7.0, "
                        "intensity: [1, 1, 0.5], seed: 4}")
    assert s.wind == DrydenWind(mean_speed=7.0, intensity=[1.0, 1.0, 0.5], seed=4)
    s = yaml_load_typed(schema=Scenario, data="wind: !GustWind {gust: [2, 0, 0], onset: 3.0, "
                        "rise_time: 0.5, shape: cosine}")
    assert s.wind.check().breakpoints() == [3.0, 3.5]
    s = yaml_load_typed(schema=Scenario, data="wind: !ConstantWind {velocity: [2, 0, 0]}")
    assert s.wind.check().velocity == [2.0, 0.0, 0.0]
