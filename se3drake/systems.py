"""Thin Drake wrappers of the control stages of Figure 4.1.

Each LeafSystem holds a plain *law* object (the mathematics, in its own module)
and only moves numbers between ports and the law, so tests and the fused
benchmark call the very same code.  Every wrapper is declared once for all
scalar types with ``TemplateSystem``; ``ToAutoDiffXd()`` and ``ToSymbolic()``
work, so ``Linearize`` differentiates exactly.

Signals (all vectors):

==========================  ====  ==================================================
``translational_state``        6  (x, v)
``rotational_state``          12  (R row-major, Omega)
``quaternion_state``           7  (Q scalar first, Omega)
``tx_jet``                    18  (T_d, dT_d/dt, d2T_d/dt2, x, dx/dt, d2x/dt2)
``attitude_reference``  16/11/10  (u1, R_d row-major | Q_d, Omega_d, dOmega_d/dt) or
                                   (u1, Phibar, dPhibar/dt, d2Phibar/dt2) (Chapter 6)
``control``                    4  u = (u1, tau1, tau2, tau3)
==========================  ====  ==================================================

The time derivatives in ``tx_jet`` are taken along the closed loop (4.1)-(4.2)
with ``u1 = |T_d|``, using the measured (R, Omega) (Remark 4.3.2): the
acceleration is ``g e3 - |T_d| R e3 / m`` and the jerk
``-(d|T_d|/dt R e3 + |T_d| R (Omega x e3)) / m``.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from ._system import SingularConfigurationError, describe_state, scalar_value, values
from .attitude_extraction import QuaternionExtraction, RotationExtraction
from .attitude_stabilizer import ModifiedTrace, QuaternionPD
from .attitude_tracker import control as tracker_control
from .euler_attitude import EulerExtraction
from .geometry import E3, STANDARD_GRAVITY
from .nested_saturation import NestedSaturation

#: size of ``attitude_reference`` per representation of the extraction/tracker pair.
REFERENCE_SIZE = {"rotation_matrix": RotationExtraction.reference_size,
                  "quaternion": QuaternionExtraction.reference_size,
                  "euler": EulerExtraction.reference_size}


def _is_float_or_autodiff(T):
    from pydrake.autodiffutils import AutoDiffXd
    return T in (float, AutoDiffXd)


def translational_jet(law, x, v, xbar, R, Omega, mass, gravity):
    """tx_jet of the translational stage: (T_d jet, x jet) along the closed loop."""
    Re3 = R[:, 2]
    RWe3 = R @ np.array([Omega[1], -Omega[0], 0.0 * Omega[0]])  # R (Omega x e3)
    cache = {}

    def acceleration(T0):
        u1 = np.sqrt(T0 @ T0)
        cache["u1"] = u1
        a = gravity * E3 - (u1 / mass) * Re3
        cache["a"] = a
        return a

    def jerk(T0, T1):
        u1 = cache["u1"]
        du1 = (T0 @ T1) / u1
        return -(du1 * Re3 + u1 * RWe3) / mass

    T0, T1, T2 = law.thrust_jet(x - xbar, v, mass, gravity, acceleration, jerk)
    return np.concatenate([T0, T1, T2, x, v, cache["a"]])


@TemplateSystem.define("TranslationalController_")
def TranslationalController_(T):

    class Impl(LeafSystem_[T]):
        """Stage 1 of Figure 4.1: a thrust-vector feedback T_d(x, v) and its jet.

        Args:
            law: a translational law with ``check(g)`` and ``thrust_jet(...)``
                (:class:`~se3drake.nested_saturation.NestedSaturation`,
                :class:`~se3drake.saturated_pd.SaturatedPD`, ...).
            mass, gravity: the controller's model of m and g.
            target_position: xbar (used when there is no ``target_position`` input).
            target_input: declare a ``target_position`` input port (set-point
                changes, waypoints; its derivatives are taken as zero).

        .. pydrake_system::

            name: TranslationalController
            input_ports:
            - translational_state
            - rotational_state
            - target_position (optional)
            output_ports:
            - tx_jet
        """

        def _construct(self, law=None, mass=2.0, gravity=STANDARD_GRAVITY,
                       target_position=(0.0, 0.0, 0.0), target_input=False, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.law = (NestedSaturation() if law is None else law).check(gravity)
            if not mass > 0:
                raise ValueError(f"TranslationalController: mass must be > 0, got {mass!r}")
            self.mass, self.gravity = float(mass), float(gravity)
            xbar = np.asarray(target_position, dtype=float).reshape(-1)
            if xbar.size != 3 or not np.all(np.isfinite(xbar)):
                raise ValueError(f"TranslationalController: target_position must be 3 finite "
                                 f"numbers, got {target_position!r}")
            self.target_position = xbar
            self.target_input = bool(target_input)
            self.translational_port = self.DeclareVectorInputPort("translational_state", 6)
            self.rotational_port = self.DeclareVectorInputPort("rotational_state", 12)
            self.target_port = (self.DeclareVectorInputPort("target_position", 3)
                                if self.target_input else None)
            self.DeclareVectorOutputPort("tx_jet", 18, self._calc,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, other.mass, other.gravity, other.target_position,
                            other.target_input, converter=converter)

        def _calc(self, context, output):
            xv = self.translational_port.Eval(context)
            rw = self.rotational_port.Eval(context)
            xbar = (self.target_port.Eval(context) if self.target_input
                    else self.target_position)
            output.SetFromVector(translational_jet(
                self.law, xv[0:3], xv[3:6], xbar, rw[0:9].reshape(3, 3), rw[9:12],
                self.mass, self.gravity))

    return Impl


TranslationalController = TranslationalController_[None]


@TemplateSystem.define("AttitudeExtractor_")
def AttitudeExtractor_(T):

    class Impl(LeafSystem_[T]):
        """Stage 2a of Figure 4.1: attitude extraction R(T_d, x) or Q(T_d, x) (Section 5.2).

        Outputs the inner-loop reference (u1 = |T_d|, R_d or Q_d, Omega_d, dOmega_d/dt)
        with exact derivatives (Remarks 4.3.2, 4.3.5).  A run that reaches a
        singularity of the extraction (|T_d| = 0, heading along the thrust, t3 = 1)
        stops with an error giving the time and the input.

        .. pydrake_system::

            name: AttitudeExtractor
            input_ports:
            - tx_jet
            output_ports:
            - attitude_reference
        """

        def _construct(self, law=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.law = (RotationExtraction() if law is None else law).check()
            self.representation = self.law.representation
            self._check = _is_float_or_autodiff(T)
            self.tx_port = self.DeclareVectorInputPort("tx_jet", 18)
            self.DeclareVectorOutputPort("attitude_reference", self.law.reference_size,
                                         self._calc,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, converter=converter)

        def compiled_guards(self, context):
            """The extraction's run-time conditions at this context (for the compiled
            loop, :mod:`se3drake.compiled`): the law's guards on (T_d, x)."""
            j = self.tx_port.Eval(context)
            return list(self.law.guards(j[0:3], j[9:12]))

        def _calc(self, context, output):
            j = self.tx_port.Eval(context)
            if self._check:
                why = self.law.singularity(values(j[0:3]), values(j[9:12]))
                if why is not None:
                    raise SingularConfigurationError(
                        f"AttitudeExtractor at t = {scalar_value(context.get_time()):.6g} s: "
                        f"{why}; tx_jet = {describe_state(values(j))}")
            u1, Ad, W, W1 = self.law.reference((j[0:3], j[3:6], j[6:9]),
                                               (j[9:12], j[12:15], j[15:18]))
            output.SetFromVector(np.concatenate([[u1], np.asarray(Ad).reshape(-1), W, W1]))

    return Impl


AttitudeExtractor = AttitudeExtractor_[None]


@TemplateSystem.define("AttitudeTracker_")
def AttitudeTracker_(T):

    class Impl(LeafSystem_[T]):
        """Stage 2b of Figure 4.1: feedback (4.6) (rotation matrices) or (4.8) (quaternions).

        Args:
            stabilizer: an almost-global attitude stabilizer tau_d
                (:class:`~se3drake.attitude_stabilizer.ModifiedTrace`,
                :class:`~se3drake.attitude_stabilizer.QuaternionPD`, ...).
            inertia: the controller's model of J.

        ``attitude_state`` is (R row-major, Omega) for a rotation-matrix stabilizer and
        (Q, Omega) for a quaternion one.

        .. pydrake_system::

            name: AttitudeTracker
            input_ports:
            - attitude_reference
            - attitude_state
            output_ports:
            - control
        """

        def _construct(self, stabilizer=None, inertia=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            from .vehicle_plant import check_inertia
            self.stabilizer = (ModifiedTrace() if stabilizer is None else stabilizer).check()
            self.inertia = check_inertia(np.diag([1.2416] * 3) if inertia is None else inertia,
                                         "AttitudeTracker inertia J")
            self.representation = self.stabilizer.representation
            quat = self.representation == "quaternion"
            self._na = 4 if quat else 9
            ref_size = REFERENCE_SIZE[self.representation]
            self.reference_port = self.DeclareVectorInputPort("attitude_reference", ref_size)
            self.state_port = self.DeclareVectorInputPort("attitude_state", self._na + 3)
            self.DeclareVectorOutputPort("control", 4, self._calc,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.stabilizer, other.inertia, converter=converter)

        def _calc(self, context, output):
            r = self.reference_port.Eval(context)
            s = self.state_port.Eval(context)
            na = self._na
            if self.representation == "euler":
                ref = (r[0], r[1:4], r[4:7], r[7:10])
                att = s[0:9].reshape(3, 3)
            elif na == 9:
                ref = (r[0], r[1:10].reshape(3, 3), r[10:13], r[13:16])
                att = s[0:9].reshape(3, 3)
            else:
                ref = (r[0], r[1:5], r[5:8], r[8:11])
                att = s[0:4]
            u1, tau = tracker_control(ref, att, s[na:na + 3], self.inertia, self.stabilizer)
            output.SetFromVector(np.concatenate([[u1], tau]))

    return Impl


AttitudeTracker = AttitudeTracker_[None]
