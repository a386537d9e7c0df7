"""Disturbance wrenches for the plant's ``disturbance`` input (force in the inertial
frame, torque in the body frame): bounded random ones (Section 5.4) and a pulse.

"The disturbance includes an additive random noise on the applied force and
torque with maximum magnitude of 0.5 N and 0.5 N m respectively."  Here every
component is uniform in ``[-a/sqrt(3), a/sqrt(3)]``, so the magnitude is at
most a; the signal is sampled and held with an explicit period and seed (a
Drake ``RandomSource`` and an ``AffineSystem``, no Python callback).

:class:`WrenchPulse` is a deterministic disturbance: a constant wrench switched on
during ``[start, start + duration)`` and zero otherwise (a side gust that slows or
pushes the vehicle for a while, as in the thesis's Chapter 1 argument for path
following).  Its block, :class:`WrenchPulseSource`, is stateless and converts to
AutoDiffXd and Expression (``if_then_else`` on the symbolic time), so the compiled
fast path (:mod:`se3drake.run.compiled`) traces it like any other law.  The pulse's two
edges are discontinuities in time: a :class:`StepLanding` block (no ports, a dummy
discrete state so that the compiled loop keeps it as a Drake system) declares a
publish event at each of them, so the Simulator's steps land on both edges with
either backend.  :func:`add_disturbance` takes either model.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import LeafSystem_

from se3drake.blocks.estimation.sensors import add_uniform_noise
from se3drake.core._system import symbolic_quiet, template_system
from se3drake.core.checks import vector3
from se3drake.core.scalar import both, select


@dataclass
class RandomWrench:
    """Bounded random disturbance wrench.

    Attributes:
        force: bound (N) of |f|, inertial frame.
        torque: bound (N m) of |tau|, body frame.
        period: sampling period (s) (sample and hold).
        seed: seed of the random source.
    """
    force: float = 0.5
    torque: float = 0.5
    period: float = 0.01
    seed: int = 7

    #: numbers of the random source, a block that stays a Drake system: not in the
    #: compiled loop's generated code (:mod:`se3drake.core.parameters`).
    RUNTIME_FIELDS = ("period", "seed")

    def check(self):
        if not (self.force >= 0 and self.torque >= 0):
            raise ValueError(f"disturbance: force and torque bounds must be >= 0, got "
                             f"force={self.force}, torque={self.torque}")
        if not self.period > 0:
            raise ValueError(f"disturbance.period must be > 0, got {self.period}")
        return self

    def component_bounds(self):
        """Per-component bounds (6,): a/sqrt(3) so that |f| <= force and |tau| <= torque."""
        c = 1.0 / np.sqrt(3.0)
        return np.array([self.force * c] * 3 + [self.torque * c] * 3)


@dataclass
class WrenchPulse:
    """A constant wrench during ``[start, start + duration)``, zero otherwise.

    The interval is half-open (right-continuous at both edges, like a step): the
    wrench is on at ``t = start`` and off again at ``t = start + duration``.

    Attributes:
        force: force (N) in the inertial frame (z down).
        torque: torque (N m) in the body frame.
        start: time (s) the pulse switches on, >= 0.
        duration: how long (s) it lasts, > 0.
    """
    force: list[float] = field(default_factory=lambda: [0.5, 0.0, 0.0])
    torque: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    start: float = 1.0
    duration: float = 1.0

    def check(self):
        vector3("WrenchPulse", "force", self.force)
        vector3("WrenchPulse", "torque", self.torque)
        for name, low, strict in (("start", 0.0, False), ("duration", 0.0, True)):
            value = getattr(self, name)
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"WrenchPulse.{name} must be a number, got {value!r}") from None
            if not math.isfinite(v) or (v <= low if strict else v < low):
                raise ValueError(f"WrenchPulse.{name} must be a finite number "
                                 f"{'>' if strict else '>='} {low:g} (s), got {value!r}")
        return self

    @property
    def end(self) -> float:
        """When the pulse switches off (s)."""
        return float(self.start) + float(self.duration)

    def wrench(self):
        """The wrench while the pulse acts (6,): (force in I, torque in B)."""
        return np.concatenate([vector3("WrenchPulse", "force", self.force), vector3("WrenchPulse", "torque", self.torque)])

    def active(self, t):
        """``start <= t < end``: a bool for float and AutoDiffXd t, a symbolic Formula
        for an Expression t."""
        return both(t >= float(self.start), t < self.end)

    def wrench_at(self, t):
        """The wrench (6,) at time t, of t's scalar type (float, AutoDiffXd, Expression)."""
        on = select(self.active(t), 1.0 + 0.0 * t, 0.0 * t)
        return np.array([float(w) * on for w in self.wrench()])

    def breakpoints(self):
        """Times where the signal jumps: the start and the end."""
        return [float(self.start), self.end]


@template_system("WrenchPulseSource_")
def WrenchPulseSource_(T):

    class Impl(LeafSystem_[T]):
        """The wrench of a :class:`WrenchPulse` as a function of time.

        Stateless; converts to AutoDiffXd and Expression (the compiled fast path
        traces it with time symbolic).  The float system also declares a no-op publish
        event at each edge of the pulse, so that a Simulator running the plain diagram
        lands its steps on them (the compiled loop keeps a :class:`StepLanding` for
        that; :func:`add_disturbance` adds one).

        .. pydrake_system::

            name: WrenchPulseSource
            output_ports:
            - disturbance
        """

        def _construct(self, pulse=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.pulse = (WrenchPulse() if pulse is None else pulse).check()
            self.DeclareVectorOutputPort("disturbance", 6, self._calc,
                                         prerequisites_of_calc={self.time_ticket()})
            if T == float:
                _declare_landing_events(self, self.pulse.breakpoints())

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.pulse, converter=converter)

        def _noop(self, context):
            pass

        @symbolic_quiet(T)
        def _calc(self, context, output):
            output.SetFromVector(self.pulse.wrench_at(context.get_time()))

    return Impl


WrenchPulseSource = WrenchPulseSource_[None]


def _declare_landing_events(system, times):
    """A no-op publish event at each time > 0 (Drake has no one-shot timed event: the
    period is longer than any run), so that a Simulator's steps land on them."""
    for tb in sorted(set(float(t) for t in times)):
        if tb > 0:
            system.DeclarePeriodicPublishEvent(1e12, tb, system._noop)


@template_system("StepLanding_")
def StepLanding_(T):

    class Impl(LeafSystem_[T]):
        """Makes a Simulator's steps land on given times (a signal's discontinuities).

        No ports.  The float system declares a no-op publish event at each time; a
        one-number discrete state, never updated, makes the compiled fast path keep
        the block as a Drake system (it keeps blocks with discrete state, and its
        compiled block has no events of its own), so both backends step alike.
        """

        def _construct(self, times=(), converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.times = tuple(float(t) for t in times)
            self.DeclareDiscreteState(1)
            if T == float:
                _declare_landing_events(self, self.times)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.times, converter=converter)

        def _noop(self, context):
            pass

    return Impl


StepLanding = StepLanding_[None]


#: the disturbance models :func:`add_disturbance` takes.
DISTURBANCE_MODELS = (RandomWrench, WrenchPulse)


def add_disturbance(builder, plant, wrench, connect=True, name="disturbance"):
    """Connect a disturbance wrench to ``plant``'s ``disturbance`` input.

    ``wrench``: a :class:`RandomWrench` (blocks ``<name>_random``, a RandomSource,
    and ``<name>_scale``) or a :class:`WrenchPulse` (blocks ``<name>``, a
    WrenchPulseSource, and ``<name>_landing``, a StepLanding).  Returns the list of
    (RandomSource, seed) to seed (empty for a pulse).

    With ``connect=False`` nothing is connected and (port, [(source, seed)]) is
    returned (the caller sums it with other wrenches, e.g. an actuator's)."""
    if not isinstance(wrench, DISTURBANCE_MODELS):
        raise TypeError(f"add_disturbance: expected one of "
                        f"{[c.__name__ for c in DISTURBANCE_MODELS]}, got {type(wrench).__name__}")
    wrench = wrench.check()
    if isinstance(wrench, WrenchPulse):
        src = builder.AddSystem(WrenchPulseSource(wrench))
        src.set_name(name)
        landing = builder.AddSystem(StepLanding(wrench.breakpoints()))
        landing.set_name(f"{name}_landing")
        port, sources = src.GetOutputPort("disturbance"), []
    else:
        port, src = add_uniform_noise(builder, wrench.component_bounds(), wrench.period, name)
        sources = [(src, int(wrench.seed))]
    if not connect:
        return port, sources
    builder.Connect(port, plant.GetInputPort("disturbance"))
    return sources
