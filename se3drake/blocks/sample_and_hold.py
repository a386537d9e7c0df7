"""Sample-and-hold with a delay: the block behind Chapter 6's moving-mass command.

The thesis's experiment (Section 6.3) observed that the moving mass follows its
command as a sample-and-hold with period h = 0.03 s and a delay d = 0.2 s.

Semantics
---------
The input is sampled at the instants ``t_k = k h`` (k = 0, 1, 2, ...).  The output
at time t is the sample taken at the last sampling instant not later than ``t - d``:

    y(t) = u(t_k),   k = max{ k : k h <= t - d },     and y(t) = y0 for t < d.

Write ``d = q h + r`` with ``q = floor(d / h)`` and ``0 <= r < h``.  The output then
changes at the instants ``t_k + d = (k + q) h + r``.  The block keeps the last
``q + 1`` samples in a discrete state and updates:

* at ``k h`` (period h, offset 0): push the new sample;
* at ``k h + r`` (period h, offset r): the output register takes the sample
  taken q periods earlier.  When ``r = 0`` both happen in one update.

Any ``d >= 0`` works, not only multiples of h.  As with Drake's ``ZeroOrderHold``,
the output is piecewise constant and right-continuous: at an update instant
itself, a context shows the value before the update until the simulator has
handled the event, and the new value just after.  For ``d = 0`` the block equals
Drake's ``ZeroOrderHold(h)``, and for ``d = q h`` Drake's ``DiscreteTimeDelay(h, q)``
fed by the continuous signal (``tests/test_sample_and_hold.py``).  (A
``ZeroOrderHold(h)`` followed by ``DiscreteTimeDelay(h, q)`` delays by one period
more: the delay line samples the hold's output just before the hold updates.)  Note for
linearisation: with ``r > 0`` the block has two periodic updates with different
offsets, so a sampled-data analysis must take the loop over one period h.

.. pydrake_system::

    name: SampleAndHoldDelay
    input_ports:
    - u
    output_ports:
    - y
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import BasicVector_, LeafSystem_

from se3drake.core._system import template_system
from se3drake.blocks.vehicle.actuator import channel_indices


def delay_split(period, delay):
    """(q, r) with ``delay = q period + r``, ``0 <= r < period`` (r snapped to 0 within 1e-12)."""
    q = math.floor(delay / period + 1e-12)
    r = delay - q * period
    if abs(r) < 1e-12 * max(1.0, delay) or abs(r - period) < 1e-12 * max(1.0, delay):
        q, r = (q + 1, 0.0) if r > period / 2 else (q, 0.0)
    return q, r


@template_system("SampleAndHoldDelay_")
def SampleAndHoldDelay_(T):

    class Impl(LeafSystem_[T]):
        """Sample every ``period`` seconds, output the sample from ``delay`` seconds ago.

        Args:
            size: dimension of u and y.
            period: h > 0 (s).
            delay: d >= 0 (s).
            initial_output: y0, the output before the first delayed sample (default 0).
        """

        def _construct(self, size, period, delay=0.0, initial_output=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if not (isinstance(size, (int, np.integer)) and size > 0):
                raise ValueError(f"SampleAndHoldDelay: size must be a positive integer, got {size!r}")
            if not (np.isfinite(period) and period > 0):
                raise ValueError(f"SampleAndHoldDelay: period h must be > 0, got {period!r}")
            if not (np.isfinite(delay) and delay >= 0):
                raise ValueError(f"SampleAndHoldDelay: delay d must be >= 0, got {delay!r}")
            y0 = np.zeros(size) if initial_output is None else \
                np.asarray(initial_output, dtype=float).reshape(-1)
            if y0.size != size:
                raise ValueError(f"SampleAndHoldDelay: initial_output must have {size} entries")
            self.size, self.period, self.delay = int(size), float(period), float(delay)
            self.initial_output = y0
            self.q, self.r = delay_split(self.period, self.delay)
            self.u_port = self.DeclareVectorInputPort("u", self.size)
            # Group 0: the last q + 1 samples, newest first; group 1: the output register.
            self._buffer = self.DeclareDiscreteState(BasicVector_[T](np.tile(y0, self.q + 1)))
            self._out = self.DeclareDiscreteState(BasicVector_[T](y0))
            self.DeclareStateOutputPort("y", self._out)
            if self.r == 0.0:
                self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._sample_and_release)
            else:
                self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._sample)
                self.DeclarePeriodicDiscreteUpdateEvent(self.period, self.r, self._release)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.size, other.period, other.delay, other.initial_output,
                            converter=converter)

        def _pushed(self, context):
            b = context.get_discrete_state(self._buffer).get_value()
            u = self.u_port.Eval(context)
            n = self.size
            return np.concatenate([u, b[:n * self.q]]) if self.q > 0 else np.asarray(u)

        def _sample(self, context, state):
            state.get_mutable_vector(self._buffer).SetFromVector(self._pushed(context))

        def _release(self, context, state):
            b = context.get_discrete_state(self._buffer).get_value()
            n = self.size
            state.get_mutable_vector(self._out).SetFromVector(b[n * self.q:n * (self.q + 1)])

        def _sample_and_release(self, context, state):
            b = self._pushed(context)
            n = self.size
            state.get_mutable_vector(self._buffer).SetFromVector(b)
            state.get_mutable_vector(self._out).SetFromVector(b[n * self.q:n * (self.q + 1)])

    return Impl


SampleAndHoldDelay = SampleAndHoldDelay_[None]


@dataclass
class SampleAndHold:
    """Scenario block: a :class:`SampleAndHoldDelay` on some channels of the command.

    Placed between the controller and the vehicle: on the actuator's commands when the
    scenario has an ``actuator`` (names from its ``command_names``, e.g. ``rx, ry`` of
    the coaxial helicopter, Section 6.3), otherwise on u = (u1, u2, u3, u4).

    Attributes:
        period: h (s), the sampling period (Section 6.3: 0.03 s).
        delay: d (s), any d >= 0 (Section 6.3: 0.2 s).
        channels: names of the delayed channels (empty: all).
    """
    period: float = 0.03
    delay: float = 0.2
    channels: list[str] = field(default_factory=list)

    #: numbers of a block that stays a Drake system (discrete state): not in the compiled
    #: loop's generated code, so not part of its structure (:mod:`se3drake.core.parameters`).
    RUNTIME_FIELDS = ("period", "delay")

    def check(self, names=None):
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"sample_and_hold.period must be > 0, got {self.period}")
        if not (np.isfinite(self.delay) and self.delay >= 0):
            raise ValueError(f"sample_and_hold.delay must be >= 0, got {self.delay}")
        if names is not None:
            channel_indices(names, self.channels)
        return self

    def indices(self, names):
        """Indices of the delayed channels in ``names`` (all when ``channels`` is empty)."""
        return list(range(len(names))) if not self.channels else channel_indices(
            names, self.channels)


def add_channel_delay(builder, source_port, names, spec: SampleAndHold, initial_output=None,
                      name="sample_and_hold", cut=False):
    """Insert a SampleAndHoldDelay on the channels ``spec.channels`` of ``source_port``.

    The untouched channels pass through (Drake Demultiplexer/Multiplexer, C++).
    With ``cut=True`` (sampled-data analysis) the loop is opened where the block would
    be: a ``PassThrough`` named ``<name>_cut`` stands in for it and the caller exports
    its input (the held signal, "hold_output") and the block's would-be input
    ("hold_input").
    Returns (output port carrying all channels, the SampleAndHoldDelay or PassThrough,
    the port that feeds the block).
    """
    from pydrake.systems.primitives import Demultiplexer, Multiplexer, PassThrough
    spec.check(names)
    n = len(names)
    idx = spec.indices(names)
    y0 = None if initial_output is None else np.asarray(initial_output, dtype=float)[idx]
    if cut:
        hold = builder.AddSystem(PassThrough(len(idx)))
        hold.set_name(f"{name}_cut")
    else:
        hold = builder.AddSystem(SampleAndHoldDelay(len(idx), spec.period, spec.delay, y0))
        hold.set_name(name)
    hold.channel_indices = idx
    if len(idx) == n and idx == list(range(n)):
        if not cut:
            builder.Connect(source_port, hold.get_input_port(0))
        return hold.get_output_port(0), hold, source_port
    split = builder.AddSystem(Demultiplexer(n, 1))
    split.set_name(f"{name}_split")
    builder.Connect(source_port, split.get_input_port(0))
    gather = builder.AddSystem(Multiplexer([1] * len(idx)))
    gather.set_name(f"{name}_gather")
    for k, i in enumerate(idx):
        builder.Connect(split.get_output_port(i), gather.get_input_port(k))
    if not cut:
        builder.Connect(gather.get_output_port(0), hold.get_input_port(0))
    spread = builder.AddSystem(Demultiplexer(len(idx), 1))
    spread.set_name(f"{name}_spread")
    builder.Connect(hold.get_output_port(0), spread.get_input_port(0))
    join = builder.AddSystem(Multiplexer([1] * n))
    join.set_name(f"{name}_join")
    for i in range(n):
        port = spread.get_output_port(idx.index(i)) if i in idx else split.get_output_port(i)
        builder.Connect(port, join.get_input_port(i))
    return join.get_output_port(0), hold, gather.get_output_port(0)
