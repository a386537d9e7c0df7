"""A centre-of-mass offset: the thrust line misses the mass centre, a body torque the
controller does not model (the disturbance of
:mod:`se3drake.blocks.control.attitude_integral`).

The plant (:mod:`se3drake.blocks.vehicle.vehicle_plant`) is written at the mass centre C
(x is C's position, J the inertia about C).  The controller believes the thrust acts at C;
it acts at the point O the rotors are placed about, ``O = C - r_cm`` in the body frame
(``r_cm``: from O to the true mass centre).  The thrust force ``-u1 e3`` (body) at O has the
moment about C

    delta = (O - C) x (-u1 e3) = u1 r_cm x e3 = u1 (r_cm2, -r_cm1, 0)        (body frame)

and no other effect (the force is the same; the rotors' reaction torques are free
vectors; the inertia about C is the plant's J).  At hover ``u1 = m g`` and
``delta* = m g r_cm x e3``.  A vertical offset (r_cm3) gives no torque.  The block reads
the u the plant receives (the tracker's, or the actuator's applied u).
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import LeafSystem_

from se3drake.core._system import symbolic_quiet, template_system
from se3drake.core.checks import vector3


@dataclass
class CentreOfMassOffset:
    """The scenario key ``com_offset`` (None: the mass centre is where the thrust acts).

    Attributes:
        offset: r_cm (m), body frame: from the point the thrust acts at to the true centre
            of mass.
    """
    offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def check(self):
        self._r = vector3("com_offset", "offset", self.offset)
        return self

    def torque(self, u1):
        """delta = u1 r_cm x e3 (body frame), any scalar type."""
        r = self._r
        return np.array([u1 * r[1], -u1 * r[0], 0.0 * u1])

    def hover_torque(self, mass, gravity):
        """delta at hover, u1 = m g (floats)."""
        return np.asarray(self.check().torque(float(mass) * float(gravity)), dtype=float)


@template_system("CentreOfMassOffsetTorque_")
def CentreOfMassOffsetTorque_(T):

    class Impl(LeafSystem_[T]):
        """The wrench (0, u1 r_cm x e3) of a :class:`CentreOfMassOffset` (force in the
        inertial frame, torque in the body frame) for the plant's ``disturbance`` sum.
        Stateless; converts to AutoDiffXd and Expression.

        .. pydrake_system::

            name: CentreOfMassOffsetTorque
            input_ports:
            - control
            output_ports:
            - disturbance
        """

        def _construct(self, offset=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.offset = (CentreOfMassOffset() if offset is None else offset).check()
            self.control_port = self.DeclareVectorInputPort("control", 4)
            self.DeclareVectorOutputPort("disturbance", 6, self._calc,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.offset, converter=converter)

        @symbolic_quiet(T)
        def _calc(self, context, output):
            u1 = self.control_port.Eval(context)[0]
            tau = self.offset.torque(u1)
            output.SetFromVector(np.concatenate([0.0 * tau, tau]))

    return Impl


CentreOfMassOffsetTorque = CentreOfMassOffsetTorque_[None]


def add_com_offset(builder, offset, control_port, name="com_offset"):
    """Add a :class:`CentreOfMassOffsetTorque` reading ``control_port`` (the u the plant
    receives); return its ``disturbance`` port, unconnected (sum it with the other
    wrenches, :func:`se3drake.blocks.vehicle.actuator.add_wrench_sum`)."""
    block = builder.AddSystem(CentreOfMassOffsetTorque(offset))
    block.set_name(name)
    builder.Connect(control_port, block.GetInputPort("control"))
    return block.GetOutputPort("disturbance")
