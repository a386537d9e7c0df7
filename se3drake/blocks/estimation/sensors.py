"""IMU models: an attitude sensor (two inertial directions + TRIAD) and a biased rate gyro.

Attitude sensor
---------------
The vehicle measures, in the body frame, two known inertial directions: gravity
``a1 = e3`` (an accelerometer at hover) and a magnetic-field direction ``a2``.
Measurement noise is a random rotation: the sensor reads the directions of the
perturbed attitude ``R exp(S(n))``, ``v_i = exp(S(n))^T R^T a_i``, with every
component of ``n`` uniform in ``[-a, a]`` (Section 5.4: "random additive noise on
the attitude ... maximum magnitude 0.5 rad").  ``R_y`` is rebuilt from
``(v1, v2)`` by the TRIAD two-vector solution (:func:`triad`), which returns a
proper rotation for *any* two non-parallel vectors (noisy, unnormalised,
inconsistent), trusting ``v1`` fully and ``v2`` only for the heading.

Rate gyro
---------
``Omega_y = Omega + b + n_g`` with a constant bias b and ``n_g`` uniform in
``[-a_g, a_g]^3``, built from C++ primitives (Demultiplexer, constant source,
Adder): no Python callback.

Noise
-----
Every noise signal is a Drake ``RandomSource`` (uniform, sampled and held with
an explicit period) mapped affinely onto ``[-a, a]`` by an ``AffineSystem``
(bounded by construction, so error-controlled integration stays well-posed:
the signal is piecewise constant and every sample time is a step boundary).
Each source is seeded explicitly (:func:`seed_random_sources`), so runs are
reproducible.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.primitives import (
    Adder,
    AffineSystem,
    ConstantVectorSource,
    Demultiplexer,
    RandomSource,
)

from se3drake.core._system import symbolic_quiet, template_system
from se3drake.core.geometry import E3, so3_exp
from se3drake.core.parameters import NUMERIC


#: default magnetic-field direction (inertial, unit): north with a 60 degree dip
#: (z down), not parallel to gravity.
MAGNETIC_DIRECTION = [0.5, 0.0, float(np.sqrt(3.0) / 2.0)]


def _unit(v):
    return v / np.sqrt(v @ v)


def triad(v1, v2, a1, a2):
    """TRIAD: the rotation R with ``R v1 || a1`` exactly and ``R v2`` in the (a1, a2) plane.

    ``v1, v2``: the directions measured in the body frame; ``a1, a2``: the same
    directions known in the inertial frame.  The result is ``[s1 s2 s3][t1 t2 t3]^T``
    of two right-handed orthonormal triads, a proper rotation for any non-parallel
    inputs (any scalar type).
    """
    t1 = _unit(np.asarray(v1))
    t2 = _unit(np.cross(t1, np.asarray(v2)))
    t3 = np.cross(t1, t2)
    s1 = _unit(np.asarray(a1))
    s2 = _unit(np.cross(s1, np.asarray(a2)))
    s3 = np.cross(s1, s2)
    return np.column_stack([s1, s2, s3]) @ np.column_stack([t1, t2, t3]).T


@dataclass
class SensorSuite:
    """Attitude sensor and rate gyro parameters (Section 5.4).

    Attributes:
        attitude_noise: bound a (rad) of each component of the rotation noise n.
        gyro_noise: bound a_g (rad/s) of each component of the gyro noise.
        gyro_bias: constant bias b (rad/s), body frame.
        magnetic_direction: the second inertial direction a2 (gravity is e3).
        period: sampling period (s) of the noise (sample and hold).
        seed: seed of the attitude noise; the gyro noise uses seed + 1.
    """
    attitude_noise: float = 0.0
    gyro_noise: float = 0.0
    gyro_bias: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    magnetic_direction: list[float] = field(default_factory=lambda: list(MAGNETIC_DIRECTION))
    period: float = 0.01
    seed: int = 1

    #: the bias is a run-time parameter of the compiled loop (the value of the
    #: ``gyro_bias`` ConstantVectorSource, :mod:`se3drake.run.compiled_params`); the
    #: noise sources' period and seed are numbers of blocks that stay Drake systems.
    RUNTIME_FIELDS = ("gyro_bias", "period", "seed")

    def check(self):
        if not (self.attitude_noise >= 0 and self.gyro_noise >= 0):
            raise ValueError(f"sensors: noise bounds must be >= 0, got attitude_noise="
                             f"{self.attitude_noise}, gyro_noise={self.gyro_noise}")
        if self.attitude_noise >= np.pi / np.sqrt(3.0):
            raise ValueError("sensors.attitude_noise must be < pi/sqrt(3) rad (a rotation "
                             f"noise below pi), got {self.attitude_noise}")
        b = np.asarray(self.gyro_bias, dtype=float).reshape(-1)
        if b.size != 3 or not np.all(np.isfinite(b)):
            raise ValueError(f"sensors.gyro_bias must be 3 finite numbers, got {self.gyro_bias}")
        m = np.asarray(self.magnetic_direction, dtype=float).reshape(-1)
        if m.size != 3 or np.linalg.norm(np.cross(m, E3)) < 1e-3 * max(np.linalg.norm(m), 1e-300):
            raise ValueError("sensors.magnetic_direction must be 3 numbers not parallel to "
                             f"gravity e3, got {self.magnetic_direction}")
        if not self.period > 0:
            raise ValueError(f"sensors.period must be > 0, got {self.period}")
        return self


@template_system("AttitudeSensor_")
def AttitudeSensor_(T):

    class Impl(LeafSystem_[T]):
        """Two-vector attitude sensor: ``R_y = TRIAD(exp(S(n))^T R^T a_i)``.

        Args:
            magnetic_direction: a2 (inertial); a1 = e3 (gravity).

        .. pydrake_system::

            name: AttitudeSensor
            input_ports:
            - rotation_matrix
            - noise (optional)
            output_ports:
            - attitude_measurement
        """

        def _construct(self, magnetic_direction=MAGNETIC_DIRECTION, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.a1 = E3.copy()
            self.a2 = _unit(np.asarray(magnetic_direction, dtype=float).reshape(3))
            self.r_port = self.DeclareVectorInputPort("rotation_matrix", 9)
            self.n_port = self.DeclareVectorInputPort("noise", 3)
            self.DeclareVectorOutputPort("attitude_measurement", 9, self._calc,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.a2, converter=converter)

        @symbolic_quiet(T)
        def _calc(self, context, output):
            Rt = self.r_port.Eval(context).reshape(3, 3).T
            if self.n_port.HasValue(context):
                Rt = so3_exp(self.n_port.Eval(context)).T @ Rt
            output.SetFromVector(triad(Rt @ self.a1, Rt @ self.a2, self.a1, self.a2).reshape(9))

    return Impl


AttitudeSensor = AttitudeSensor_[None]


def add_uniform_noise(builder, amplitude, period, name):
    """Add ``RandomSource(uniform)`` -> affine map onto ``[-a_i, a_i]``; return (port, source).

    ``amplitude``: the bounds a_i (one per output).
    """
    a = np.asarray(amplitude, dtype=float).reshape(-1)
    n = a.size
    src = builder.AddSystem(RandomSource(RandomDistribution.kUniform, n, float(period)))
    src.set_name(f"{name}_random")
    aff = builder.AddSystem(AffineSystem(np.zeros((0, 0)), np.zeros((0, n)), np.zeros(0),
                                         np.zeros((n, 0)), np.diag(2.0 * a), -a))
    aff.set_name(f"{name}_scale")
    builder.Connect(src.get_output_port(0), aff.get_input_port(0))
    return aff.get_output_port(0), src


def _gyro_bias(suite):
    return np.asarray(suite.gyro_bias, dtype=float)


def sensor_parameters(suite=None):
    """The run-time parameters of the blocks :func:`add_sensors` adds, without building
    them: ``{"gyro_bias": {"numeric_parameter[0]": b}}`` (the bias source's value)."""
    suite = (SensorSuite() if suite is None else suite).check()
    return {"gyro_bias": {NUMERIC.format(0): np.array(_gyro_bias(suite), dtype=float)}}


def add_sensors(builder, plant, suite=None):
    """Add the attitude sensor and the rate gyro fed from ``plant``.

    Returns:
        (ports, sources): ``ports['attitude_measurement']`` (9) and
        ``ports['gyro_measurement']`` (3); ``sources`` a list of (RandomSource, seed).
    """
    suite = (SensorSuite() if suite is None else suite).check()
    sources = []
    sensor = builder.AddSystem(AttitudeSensor(suite.magnetic_direction))
    sensor.set_name("attitude_sensor")
    builder.Connect(plant.GetOutputPort("rotation_matrix"), sensor.GetInputPort("rotation_matrix"))
    if suite.attitude_noise > 0:
        port, src = add_uniform_noise(builder, [suite.attitude_noise] * 3, suite.period,
                                      "attitude_noise")
        builder.Connect(port, sensor.GetInputPort("noise"))
        sources.append((src, int(suite.seed)))
    split = builder.AddSystem(Demultiplexer([9, 3]))
    split.set_name("omega_split")
    builder.Connect(plant.GetOutputPort("rotational_state"), split.get_input_port(0))
    noisy = suite.gyro_noise > 0
    gyro = builder.AddSystem(Adder(3 if noisy else 2, 3))
    gyro.set_name("rate_gyro")
    bias = builder.AddSystem(ConstantVectorSource(_gyro_bias(suite)))
    bias.set_name("gyro_bias")
    builder.Connect(split.get_output_port(1), gyro.get_input_port(0))
    builder.Connect(bias.get_output_port(0), gyro.get_input_port(1))
    if noisy:
        port, src = add_uniform_noise(builder, [suite.gyro_noise] * 3, suite.period, "gyro_noise")
        builder.Connect(port, gyro.get_input_port(2))
        sources.append((src, int(suite.seed) + 1))
    return ({"attitude_measurement": sensor.GetOutputPort("attitude_measurement"),
             "gyro_measurement": gyro.get_output_port(0)}, sources)


def seed_random_sources(sources, root_context):
    """Draw each RandomSource's samples from ``RandomGenerator(seed)`` (reproducible)."""
    for src, seed in sources:
        src.SetRandomContext(src.GetMyMutableContextFromRoot(root_context),
                             RandomGenerator(int(seed)))
