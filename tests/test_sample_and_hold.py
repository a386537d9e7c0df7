"""SampleAndHoldDelay: exact semantics at sample boundaries, and agreement with Drake's
ZeroOrderHold + DiscreteTimeDelay where both apply."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (ConstantVectorSource, DiscreteTimeDelay, Integrator,
                                        ZeroOrderHold)

from se3drake.blocks.sample_and_hold import SampleAndHoldDelay, delay_split


def _ramp_diagram(block):
    """u(t) = (t, 2 t) into the block."""
    b = DiagramBuilder()
    one = b.AddSystem(ConstantVectorSource([1.0, 2.0]))
    ramp = b.AddSystem(Integrator(2))
    b.Connect(one.get_output_port(), ramp.get_input_port())
    blk = b.AddSystem(block)
    b.Connect(ramp.get_output_port(), blk.get_input_port(0))
    return b, blk


def _probe(diagram, port_of, times):
    sim = Simulator(diagram)
    sim.Initialize()
    out = []
    for t in times:
        sim.AdvanceTo(t)
        out.append(np.array(port_of(sim.get_context())))
    return np.array(out)


def expected(t, h, d, y0=(0.0, 0.0)):
    """The docstring's semantics for u(t) = (t, 2t)."""
    if t < d - 1e-12:
        return np.array(y0)
    k = math.floor((t - d) / h + 1e-9)
    tk = k * h
    return np.array([tk, 2.0 * tk])


@pytest.mark.parametrize("h,d", [(0.03, 0.2), (0.03, 0.0), (0.03, 0.09), (0.05, 0.012),
                                 (0.1, 0.35)])
def test_output_is_the_sample_from_delay_ago(h, d):
    b, blk = _ramp_diagram(SampleAndHoldDelay(2, h, d, initial_output=[-1.0, -2.0]))
    diagram = b.Build()
    q, r = delay_split(h, d)
    # Probe just before and just after every change instant (k + q) h + r, and mid-way.
    changes = [(k + q) * h + r for k in range(12)]
    times = sorted({max(1e-9, c - 1e-7) for c in changes} | {c + 1e-7 for c in changes}
                   | {c + h / 2 for c in changes})
    y = _probe(diagram, lambda ctx: blk.get_output_port(0).Eval(
        blk.GetMyContextFromRoot(ctx)), times)
    for t, yt in zip(times, y):
        np.testing.assert_allclose(yt, expected(t, h, d, (-1.0, -2.0)), atol=1e-9,
                                   err_msg=f"t = {t}, h = {h}, d = {d}")


def test_delay_split():
    assert delay_split(0.03, 0.2) == (6, pytest.approx(0.02))
    assert delay_split(0.03, 0.09) == (3, 0.0)
    assert delay_split(0.1, 0.0) == (0, 0.0)


@pytest.mark.parametrize("q", [0, 1, 4])
def test_equals_drake_zero_order_hold_or_discrete_time_delay(q):
    """d = 0: Drake's ZeroOrderHold(h); d = q h: Drake's DiscreteTimeDelay(h, q), which
    samples its input every h and outputs the sample from q updates ago."""
    h = 0.04
    b, blk = _ramp_diagram(SampleAndHoldDelay(2, h, q * h))
    ref = b.AddSystem(ZeroOrderHold(h, 2) if q == 0 else DiscreteTimeDelay(h, q, 2))
    src = [s for s in b.GetSystems() if isinstance(s, Integrator)][0]
    b.Connect(src.get_output_port(), ref.get_input_port())
    diagram = b.Build()
    times = np.arange(0.013, 0.6, 0.017)
    ours = _probe(diagram, lambda c: blk.get_output_port(0).Eval(blk.GetMyContextFromRoot(c)),
                  times)
    theirs = _probe(diagram, lambda c: ref.get_output_port().Eval(ref.GetMyContextFromRoot(c)),
                    times)
    np.testing.assert_allclose(ours, theirs, atol=1e-12)
    assert np.ptp(ours[:, 0]) > 0.3       # the signal really moved


def test_converts_to_autodiff_and_symbolic():
    blk = SampleAndHoldDelay(3, 0.03, 0.2)
    for conv in (blk.ToAutoDiffXd(), blk.ToSymbolic()):
        ctx = conv.CreateDefaultContext()
        conv.get_input_port(0).FixValue(ctx, np.ones(3))
        assert conv.get_output_port(0).Eval(ctx).shape == (3,)
        assert conv.delay == 0.2 and conv.q == 6


@pytest.mark.parametrize("kwargs,pattern", [
    (dict(size=2, period=0.0, delay=0.1), "period h must be > 0"),
    (dict(size=2, period=0.03, delay=-0.1), "delay d must be >= 0"),
    (dict(size=0, period=0.03, delay=0.1), "size must be a positive integer"),
    (dict(size=2, period=0.03, delay=0.1, initial_output=[1.0]), "initial_output"),
])
def test_bad_arguments(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        SampleAndHoldDelay(**kwargs)
