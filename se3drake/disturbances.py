"""Bounded random force and torque disturbances (Section 5.4) for the plant's
``disturbance`` input (force in the inertial frame, torque in the body frame).

"The disturbance includes an additive random noise on the applied force and
torque with maximum magnitude of 0.5 N and 0.5 N m respectively."  Here every
component is uniform in ``[-a/sqrt(3), a/sqrt(3)]``, so the magnitude is at
most a; the signal is sampled and held with an explicit period and seed (a
Drake ``RandomSource`` and an ``AffineSystem``, no Python callback).
"""


from dataclasses import dataclass

import numpy as np

from .sensors import add_uniform_noise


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


def add_disturbance(builder, plant, wrench, connect=True):
    """Connect a RandomWrench to ``plant``'s disturbance input; return [(source, seed)].

    With ``connect=False`` nothing is connected and (port, [(source, seed)]) is
    returned (the caller sums it with other wrenches, e.g. an actuator's)."""
    wrench = wrench.check()
    port, src = add_uniform_noise(builder, wrench.component_bounds(), wrench.period,
                                  "disturbance")
    if not connect:
        return port, [(src, int(wrench.seed))]
    builder.Connect(port, plant.GetInputPort("disturbance"))
    return [(src, int(wrench.seed))]
