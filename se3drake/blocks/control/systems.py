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
``reference``                 18  (x_d, dx_d, d2x_d, d3x_d, d4x_d, psi_d, dpsi_d, d2psi_d)
                                   (optional input of the translational stage)
``heading_reference``          3  (psi_d, dpsi_d/dt, d2psi_d/dt2) (input of the
                                   extraction when its heading is a YawReference)
``attitude_reference``  16/11/10  (u1, R_d row-major | Q_d, Omega_d, dOmega_d/dt) or
                                   (u1, Phibar, dPhibar/dt, d2Phibar/dt2) (Chapter 6)
``control``                    4  u = (u1, tau1, tau2, tau3)
==========================  ====  ==================================================

The time derivatives in ``tx_jet`` are taken along the closed loop (4.1)-(4.2)
with the thrust ``u1(T_d, R)`` that the inner stage applies, using the measured
(R, Omega) (Remark 4.3.2, there with ``u1 = |T_d|``): the acceleration is
``g e3 - u1 R e3 / m`` and the jerk ``-(du1/dt R e3 + u1 R (Omega x e3)) / m``.
Each inner stage declares its thrust law (``thrust_law``,
:mod:`se3drake.blocks.control.attitude_stabilizer`): ``u1 = |T_d|`` for (4.6), (4.8) and
Section 6.1's controller (:class:`~se3drake.blocks.control.attitude_stabilizer.MagnitudeThrust`,
``du1/dt = T_d . dT_d/dt / |T_d|``), ``u1 = -T_d . R e3`` for Lee et al.'s tracker
(:class:`~se3drake.blocks.control.attitude_stabilizer.ProjectedThrust`,
``du1/dt = -(dT_d/dt . R e3 + T_d . R (Omega x e3))``).  The translational stage takes
it as its ``thrust_law`` argument (default: the magnitude) and
:func:`~se3drake.loops.position_loop.build_position_loop` gives it the tracker's, so
``Omega_d`` and ``dOmega_d/dt`` are the derivatives of R_d along the loop actually
simulated.  (With the magnitude law assumed under a projecting tracker they were
not: ``tests/test_feedforward_exact.py`` checks every tracker against a central
difference along the closed-loop vector field.)

With a ``reference`` input the translational law runs in its tracking form
(:mod:`se3drake.blocks.control.nested_saturation`): errors ``e = x - x_d``, ``e_v = v - v_d``, the
reference acceleration fed forward, and the jet along ``de/dt = e_v``,
``de_v/dt = a - a_d``, ``d2e_v/dt2 = jerk - j_d`` (using the reference's jerk and
snap).  ``tx_jet`` keeps the *vehicle's* x jet (the heading laws' input).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem_

from se3drake.blocks.control.attitude_extraction import QuaternionExtraction, RotationExtraction
from se3drake.blocks.control.attitude_stabilizer import (
    MAGNITUDE_THRUST,
    ModifiedTrace,
    thrust_law_of,
)
from se3drake.blocks.control.attitude_tracker import control as tracker_control
from se3drake.blocks.control.attitude_tracker import integral_rate as tracker_integral_rate
from se3drake.blocks.control.euler_attitude import EulerExtraction
from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.blocks.vehicle.vehicle_plant import check_inertia
from se3drake.core._system import (template_system, SingularConfigurationError, describe_state, symbolic_quiet,
                                   scalar_value, values)
from se3drake.core.geometry import E3, STANDARD_GRAVITY
from se3drake.core.parameters import (as_floats, law_parameters, own, set_attributes,
                                      with_law_parameters)


#: size of ``attitude_reference`` per representation of the extraction/tracker pair.
REFERENCE_SIZE = {"rotation_matrix": RotationExtraction.reference_size,
                  "quaternion": QuaternionExtraction.reference_size,
                  "euler": EulerExtraction.reference_size}


def _is_float_or_autodiff(T):
    from pydrake.autodiffutils import AutoDiffXd
    return T in (float, AutoDiffXd)


def translational_jet(law, x, v, xbar, R, Omega, mass, gravity, thrust_law=None,
                      reference=None, integral=None, drag=None, wind=None):
    """tx_jet of the translational stage: (T_d jet, x jet) along the closed loop.

    Args:
        law: the translational law (``thrust_jet``).
        x, v, R, Omega: the measured state.
        xbar: the target position (regulation; unused with ``reference``).
        mass, gravity: the controller's model.
        thrust_law: the inner stage's u1(T_d, R) (default
            :class:`~se3drake.blocks.control.attitude_stabilizer.MagnitudeThrust`, u1 = |T_d|).
        reference: None, or the reference jet (x_d, v_d, a_d, j_d, s_d) (five
            3-vectors): the law's tracking form.
        integral: the law's integrator state (a law with ``integral_states``, e.g.
            :class:`~se3drake.blocks.control.integral_saturation.IntegralNestedSaturation`),
            or None.
        drag: the controller's drag model (a
            :class:`~se3drake.blocks.environment.drag.Drag`) or None: the loop's
            acceleration is then ``g e3 - u1 R e3 / m + F(v - w, R, u1) / m`` and its jerk
            has ``dF/dt / m`` (:meth:`~se3drake.blocks.environment.drag.Drag.force_rate`,
            the wind ``wind`` taken constant), so Omega_d is exact for a model with drag.
        wind: the air's velocity the drag model sees (3; None: still air).
    """
    tl = MAGNITUDE_THRUST if thrust_law is None else thrust_law
    Re3 = R[:, 2]
    RWe3 = R @ np.array([Omega[1], -Omega[0], 0.0 * Omega[0]])  # R (Omega x e3)
    cache = {}
    v_rel = None if drag is None else (v if wind is None else v - wind)

    def acceleration(T0):
        u1 = tl.value(T0, Re3)
        cache["u1"] = u1
        a = gravity * E3 - (u1 / mass) * Re3
        if drag is not None:
            a = a + drag.force(v_rel, 0.0 * v_rel, R, u1, mass, gravity) / mass
        cache["a"] = a
        return a

    def jerk(T0, T1):
        u1 = cache["u1"]
        du1 = tl.rate(T0, T1, Re3, RWe3, u1)
        j = -(du1 * Re3 + u1 * RWe3) / mass
        if drag is not None:
            j = j + drag.force_rate(v_rel, cache["a"], R, Omega, u1, du1, mass, gravity) / mass
        return j

    extra = {} if integral is None else {"integral": integral}
    if reference is None:
        T0, T1, T2 = law.thrust_jet(x - xbar, v, mass, gravity, acceleration, jerk, **extra)
    else:
        xd, vd, ad, jd, sd = reference
        T0, T1, T2 = law.thrust_jet(x - xd, v, mass, gravity, acceleration, jerk,
                                    reference=(vd, ad, jd, sd), **extra)
    return np.concatenate([T0, T1, T2, x, v, cache["a"]])


#: size of the ``reference`` signal: (x_d, v_d, a_d, j_d, s_d) in its first 15 numbers,
#: then the yaw jet (psi_d, dpsi_d, d2psi_d).
REFERENCE_SIGNAL_SIZE = 18


def reference_jet(r):
    """(x_d, v_d, a_d, j_d, s_d) from the 18-vector ``reference`` (the yaw is the rest)."""
    return (r[0:3], r[3:6], r[6:9], r[9:12], r[12:15])


def _translational_spec(law, mass, gravity, target_position):
    """(law checked for g, m, g, xbar) of a TranslationalController, checked: what
    the block computes with (its constructor and :func:`translational_parameters`)."""
    law = (NestedSaturation() if law is None else law).check(gravity)
    for name, value in (("mass", mass), ("gravity", gravity)):
        if not (np.isfinite(value) and value > 0):      # as the scenario files
            raise ValueError(f"TranslationalController: {name} must be a finite "
                             f"number > 0, got {value!r}")
    xbar = np.asarray(target_position, dtype=float).reshape(-1)
    if xbar.size != 3 or not np.all(np.isfinite(xbar)):
        raise ValueError(f"TranslationalController: target_position must be 3 finite "
                         f"numbers, got {target_position!r}")
    return law, float(mass), float(gravity), xbar


def _translational_values(law, mass, gravity, target_position, drag):
    return {**as_floats({"mass": mass, "gravity": gravity,
                         "target_position": target_position}),
            **law_parameters("law", law),
            **({} if drag is None else law_parameters("drag", drag))}


def translational_parameters(law=None, mass=2.0, gravity=STANDARD_GRAVITY,
                             target_position=(0.0, 0.0, 0.0), drag=None):
    """The run-time parameters of a :class:`TranslationalController` built with these
    arguments, without building it: what its ``runtime_parameters()`` returns (the
    same functions compute both).  ``law`` is checked (``law.check(gravity)``, as the
    block does)."""
    law, mass, gravity, xbar = _translational_spec(law, mass, gravity, target_position)
    return _translational_values(law, mass, gravity, xbar,
                                 None if drag is None else drag.check())


@template_system("TranslationalController_")
def TranslationalController_(T):

    class Impl(LeafSystem_[T]):
        """Stage 1 of Figure 4.1: a thrust-vector feedback T_d(x, v) and its jet.

        Args:
            law: a translational law with ``check(g)`` and ``thrust_jet(...)``
                (:class:`~se3drake.blocks.control.nested_saturation.NestedSaturation`,
                :class:`~se3drake.blocks.control.saturated_pd.SaturatedPD`, ...).
            mass, gravity: the controller's model of m and g.
            target_position: xbar (used when there is no ``target_position`` input).
            target_input: declare a ``target_position`` input port (set-point
                changes, waypoints; its derivatives are taken as zero).
            thrust_law: the thrust u1(T_d, R) the inner stage applies, along which the
                jet is taken (default
                :class:`~se3drake.blocks.control.attitude_stabilizer.MagnitudeThrust`, u1 = |T_d|;
                Lee et al.'s tracker needs
                :class:`~se3drake.blocks.control.attitude_stabilizer.ProjectedThrust`).
                :func:`~se3drake.loops.position_loop.build_position_loop` gives the tracker's.
            reference_input: declare a ``reference`` input port (18: x_d, dx_d, d2x_d,
                d3x_d, d4x_d, psi_d, dpsi_d, d2psi_d; the yaw part is not used here) and
                run the law's tracking form (e = x - x_d, e_v = v - v_d, a_d fed
                forward; the jet uses the reference's jerk and snap).  Then
                ``target_position`` is not used; excludes ``target_input``.
            drag: the controller's drag model (a
                :class:`~se3drake.blocks.environment.drag.Drag`, its own coefficients), or
                None: the jet is taken along the model with that drag
                (:func:`translational_jet`), seeing the air's velocity at the input
                ``wind_velocity`` (still air when it is not connected).

        A law with integral action (``law.integral_states`` > 0, e.g.
        :class:`~se3drake.blocks.control.integral_saturation.IntegralNestedSaturation`) gives
        the block that many continuous states (the integrator zeta, zero at the start),
        with ``dzeta/dt = law.integral_rate(e, v, zeta, reference)``; T_d's jet includes
        their dynamics.

        .. pydrake_system::

            name: TranslationalController
            input_ports:
            - translational_state
            - rotational_state
            - target_position (optional)
            - reference (optional)
            - wind_velocity (with a drag model)
            output_ports:
            - tx_jet
        """

        def _construct(self, law=None, mass=2.0, gravity=STANDARD_GRAVITY,
                       target_position=(0.0, 0.0, 0.0), target_input=False, thrust_law=None,
                       reference_input=False, drag=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.law, self.mass, self.gravity, xbar = _translational_spec(
                law, mass, gravity, target_position)
            self.thrust_law = MAGNITUDE_THRUST if thrust_law is None else thrust_law
            if not (hasattr(self.thrust_law, "value") and hasattr(self.thrust_law, "rate")):
                raise ValueError(f"TranslationalController: thrust_law must have value(T, b3) "
                                 f"and rate(T, dT, b3, db3, u1), got {thrust_law!r}")
            self.target_position = xbar
            self.target_input = bool(target_input)
            self.reference_input = bool(reference_input)
            if self.reference_input and self.target_input:
                raise ValueError("TranslationalController: reference_input and target_input "
                                 "both give the desired position; use one")
            if self.reference_input and not hasattr(self.law, "check_reference"):
                raise ValueError(f"TranslationalController: {type(self.law).__name__} has no "
                                 "tracking form (reference_input needs a law with "
                                 "check_reference and thrust_jet(..., reference=...))")
            self.translational_port = self.DeclareVectorInputPort("translational_state", 6)
            self.rotational_port = self.DeclareVectorInputPort("rotational_state", 12)
            self.target_port = (self.DeclareVectorInputPort("target_position", 3)
                                if self.target_input else None)
            self.reference_port = (
                self.DeclareVectorInputPort("reference", REFERENCE_SIGNAL_SIZE)
                if self.reference_input else None)
            self.drag = None if drag is None else drag.check()
            self.wind_port = (self.DeclareVectorInputPort("wind_velocity", 3)
                              if self.drag is not None else None)
            self.num_integral = int(getattr(self.law, "integral_states", 0))
            if self.num_integral:
                self.DeclareContinuousState(self.num_integral)
            tickets = {self.all_input_ports_ticket()}
            if self.num_integral:
                tickets.add(self.all_state_ticket())
            self.DeclareVectorOutputPort("tx_jet", 18, self._calc,
                                         prerequisites_of_calc=tickets)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, other.mass, other.gravity, other.target_position,
                            other.target_input, other.thrust_law, other.reference_input,
                            other.drag, converter=converter)

        def runtime_parameters(self):
            """The controller's m and g, xbar and the law's gains (``law.K1``, ...) now:
            run-time parameters of the compiled loop (:mod:`se3drake.core.parameters`)."""
            return _translational_values(self.law, self.mass, self.gravity,
                                         self.target_position, self.drag)

        def use_runtime_parameters(self, values):
            """Compute the jet with these values (the symbolic clone of the trace)."""
            set_attributes(self, own(values))
            self.law = with_law_parameters("law", self.law, values)
            if self.drag is not None:
                self.drag = with_law_parameters("drag", self.drag, values)

        def set_integral(self, context, zeta):
            """Write the integrator state zeta (``law.integral_states`` numbers)."""
            context.SetContinuousState(np.asarray(zeta, dtype=float).reshape(-1))

        def _errors(self, context):
            """(x, v, xbar, reference jet or None) at ``context``."""
            xv = self.translational_port.Eval(context)
            xbar = (self.target_port.Eval(context) if self.target_input
                    else self.target_position)
            ref = (reference_jet(self.reference_port.Eval(context)) if self.reference_input
                   else None)
            return xv[0:3], xv[3:6], xbar, ref

        def _integral(self, context):
            if not self.num_integral:
                return None
            return context.get_continuous_state_vector().CopyToVector()

        @symbolic_quiet(T)
        def DoCalcTimeDerivatives(self, context, derivatives):
            if not self.num_integral:
                return
            x, v, xbar, ref = self._errors(context)
            e = x - (xbar if ref is None else ref[0])
            dz = self.law.integral_rate(e, v, self._integral(context),
                                        None if ref is None else ref[1:])
            derivatives.get_mutable_vector().SetFromVector(dz)

        @symbolic_quiet(T)
        def _calc(self, context, output):
            x, v, xbar, ref = self._errors(context)
            rw = self.rotational_port.Eval(context)
            wind = None
            if self.wind_port is not None and self.wind_port.HasValue(context):
                wind = self.wind_port.Eval(context)
            output.SetFromVector(translational_jet(
                self.law, x, v, xbar, rw[0:9].reshape(3, 3), rw[9:12],
                self.mass, self.gravity, self.thrust_law, ref, self._integral(context),
                self.drag, wind))

    return Impl


TranslationalController = TranslationalController_[None]


@template_system("AttitudeExtractor_")
def AttitudeExtractor_(T):

    class Impl(LeafSystem_[T]):
        """Stage 2a of Figure 4.1: attitude extraction R(T_d, x) or Q(T_d, x) (Section 5.2).

        Outputs the inner-loop reference (u1 = |T_d|, R_d or Q_d, Omega_d, dOmega_d/dt)
        with exact derivatives (Remarks 4.3.2, 4.3.5).  A run that reaches a
        singularity of the extraction (|T_d| = 0, heading along the thrust, t3 = 1)
        stops with an error giving the time and the input.

        When the law's heading takes a yaw reference
        (:class:`~se3drake.blocks.control.heading.YawReference`, ``law.uses_yaw_reference``), the
        block has the input ``heading_reference`` (3: psi_d, dpsi_d/dt, d2psi_d/dt2),
        which the heading law turns into h and its jet; nothing else changes.

        .. pydrake_system::

            name: AttitudeExtractor
            input_ports:
            - tx_jet
            - heading_reference (YawReference heading only)
            output_ports:
            - attitude_reference
        """

        def _construct(self, law=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.law = (RotationExtraction() if law is None else law).check()
            self.representation = self.law.representation
            self._check = _is_float_or_autodiff(T)
            self.yaw_input = bool(getattr(self.law, "uses_yaw_reference", False))
            self.tx_port = self.DeclareVectorInputPort("tx_jet", 18)
            self.heading_port = (self.DeclareVectorInputPort("heading_reference", 3)
                                 if self.yaw_input else None)
            self.DeclareVectorOutputPort("attitude_reference", self.law.reference_size,
                                         self._calc,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, converter=converter)

        def _yaw(self, context):
            if not self.yaw_input:
                return None
            y = self.heading_port.Eval(context)
            return (y[0], y[1], y[2])

        def compiled_guards(self, context):
            """The extraction's run-time conditions at this context (for the compiled
            loop, :mod:`se3drake.run.compiled`): the law's guards on (T_d, x)."""
            j = self.tx_port.Eval(context)
            if self.yaw_input:
                return list(self.law.guards(j[0:3], j[9:12], self._yaw(context)))
            return list(self.law.guards(j[0:3], j[9:12]))

        @symbolic_quiet(T)
        def _calc(self, context, output):
            j = self.tx_port.Eval(context)
            yaw = self._yaw(context)
            if self._check:
                if yaw is None:
                    why = self.law.singularity(values(j[0:3]), values(j[9:12]))
                else:
                    why = self.law.singularity(values(j[0:3]), values(j[9:12]),
                                               values(np.array(yaw)))
                if why is not None:
                    raise SingularConfigurationError(
                        f"AttitudeExtractor at t = {scalar_value(context.get_time()):.6g} s: "
                        f"{why}; tx_jet = {describe_state(values(j))}")
            Tj, xj = (j[0:3], j[3:6], j[6:9]), (j[9:12], j[12:15], j[15:18])
            if yaw is None:
                u1, Ad, W, W1 = self.law.reference(Tj, xj)
            else:
                u1, Ad, W, W1 = self.law.reference(Tj, xj, yaw)
            output.SetFromVector(np.concatenate([[u1], np.asarray(Ad).reshape(-1), W, W1]))

    return Impl


AttitudeExtractor = AttitudeExtractor_[None]


def _tracker_spec(stabilizer, inertia):
    """(stabilizer checked, J checked) of an AttitudeTracker (its constructor and
    :func:`tracker_parameters`)."""
    stabilizer = (ModifiedTrace() if stabilizer is None else stabilizer).check()
    return stabilizer, check_inertia(np.diag([1.2416] * 3) if inertia is None else inertia,
                                     "AttitudeTracker inertia J")


def _tracker_values(stabilizer, inertia):
    return {**as_floats({"inertia": inertia}), **law_parameters("stabilizer", stabilizer)}


def tracker_parameters(stabilizer=None, inertia=None):
    """The run-time parameters of an :class:`AttitudeTracker` built with these arguments,
    without building it: what its ``runtime_parameters()`` returns."""
    return _tracker_values(*_tracker_spec(stabilizer, inertia))


@template_system("AttitudeTracker_")
def AttitudeTracker_(T):

    class Impl(LeafSystem_[T]):
        """Stage 2b of Figure 4.1: feedback (4.6) (rotation matrices) or (4.8) (quaternions).

        Args:
            stabilizer: an almost-global attitude stabilizer tau_d
                (:class:`~se3drake.blocks.control.attitude_stabilizer.ModifiedTrace`,
                :class:`~se3drake.blocks.control.attitude_stabilizer.QuaternionPD`, ...).
            inertia: the controller's model of J.

        ``attitude_state`` is (R row-major, Omega) for a rotation-matrix stabilizer and
        (Q, Omega) for a quaternion one.  ``thrust_law`` is the stabilizer's
        (u1 = |T_d| unless it declares another, e.g. LeeGeometric's projection); the
        translational stage must take its jet along the same law
        (:func:`~se3drake.loops.position_loop.build_position_loop` sees to it).

        A stabilizer with integral action (``stabilizer.integral``, an
        :class:`~se3drake.blocks.control.attitude_integral.AttitudeIntegral`) gives the
        block 3 continuous states, zeta (zero at the start), with ``dzeta/dt = KI (Omegat
        + c e) - leak`` and the torque ``-sigma(zeta)`` beside tau_d; its linearisation
        with this J is checked to be stable at construction.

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
            self.stabilizer, self.inertia = _tracker_spec(stabilizer, inertia)
            self.representation = self.stabilizer.representation
            self.thrust_law = thrust_law_of(self.stabilizer)
            quat = self.representation == "quaternion"
            self._na = 4 if quat else 9
            ref_size = REFERENCE_SIZE[self.representation]
            self.reference_port = self.DeclareVectorInputPort("attitude_reference", ref_size)
            self.state_port = self.DeclareVectorInputPort("attitude_state", self._na + 3)
            law = getattr(self.stabilizer, "integral", None)
            self.num_integral = 0 if law is None else int(law.integral_states)
            tickets = {self.all_input_ports_ticket()}
            if self.num_integral:
                K, KOmega = self.stabilizer.linear_gains()
                law.check_linear(type(self.stabilizer).__name__, self.inertia, K, KOmega,
                                 self.stabilizer.error_gain())
                self.DeclareContinuousState(self.num_integral)
                tickets.add(self.all_state_ticket())
            self.DeclareVectorOutputPort("control", 4, self._calc,
                                         prerequisites_of_calc=tickets)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.stabilizer, other.inertia, converter=converter)

        def runtime_parameters(self):
            """The controller's J and the stabilizer's gains (``stabilizer.KR``, ...)
            now: run-time parameters of the compiled loop (:mod:`se3drake.core.parameters`)."""
            return _tracker_values(self.stabilizer, self.inertia)

        def use_runtime_parameters(self, values):
            """Compute (4.6)/(4.8) with these values (the symbolic clone of the trace)."""
            set_attributes(self, own(values))
            self.stabilizer = with_law_parameters("stabilizer", self.stabilizer, values)

        def set_integral(self, context, zeta):
            """Write the integrator state zeta (3 numbers)."""
            context.SetContinuousState(np.asarray(zeta, dtype=float).reshape(-1))

        def _inputs(self, context):
            """(reference tuple, native attitude, Omega) at ``context``."""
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
            return ref, att, s[na:na + 3]

        @symbolic_quiet(T)
        def DoCalcTimeDerivatives(self, context, derivatives):
            if not self.num_integral:
                return
            ref, att, W = self._inputs(context)
            zeta = context.get_continuous_state_vector().CopyToVector()
            derivatives.get_mutable_vector().SetFromVector(
                tracker_integral_rate(ref, att, W, self.stabilizer, zeta))

        @symbolic_quiet(T)
        def _calc(self, context, output):
            ref, att, W = self._inputs(context)
            zeta = (context.get_continuous_state_vector().CopyToVector()
                    if self.num_integral else None)
            u1, tau = tracker_control(ref, att, W, self.inertia, self.stabilizer,
                                      integral=zeta)
            output.SetFromVector(np.concatenate([[u1], tau]))

    return Impl


AttitudeTracker = AttitudeTracker_[None]
