"""The path-following law of Chapter 3 as a Drake LeafSystem (PathFollowingController),
scalar-type generic so the compiled backend can trace it.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector_, LeafSystem_, ValueProducer

from se3drake.blocks.path_following.law import MIN_COS, MIN_ZETA_RATIO
from se3drake.core._system import Guard, symbolic_quiet, template_system


# --------------------------------------------------------------------------
# The LeafSystem
# --------------------------------------------------------------------------
@template_system("PathFollowingController_")
def PathFollowingController_(T):

    class Impl(LeafSystem_[T]):
        """Feedback (3.7)-(3.8) with the dynamic extension (3.3).

        Input ``plant_state`` (12): (x, v, Phi, Omega) of the Euler-angle VehiclePlant.
        Continuous state (2): (zeta, zeta_dot).  Outputs ``control`` (4) =
        (zeta, tau) for the plant and ``path_outputs`` (4) = (h1, h2, h3, h4).
        ubar is computed once per context (a cache entry shared by the ``control``
        output and the time derivatives).

        Scalar types: float, AutoDiffXd (``ToAutoDiffXd()``; exact derivatives, so
        ``Linearize`` works; the singularity checks run on the values and raise
        SingularConfigurationError as for floats) and Expression (``ToSymbolic()``;
        the law is straight-line arithmetic, D^-1 by Cramer's rule; there are no
        values, so the singularity checks are skipped).

        .. pydrake_system::

            name: PathFollowingController
            input_ports:
            - plant_state
            output_ports:
            - control
            - path_outputs
        """

        def _construct(self, law=None, zeta0=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if law is None:
                raise ValueError("PathFollowingController needs a PathFollowingLaw")
            self.law = law
            z0 = law.mass * law.gravity if zeta0 is None else float(zeta0)
            self._zeta0 = z0
            self.DeclareContinuousState(BasicVector_[T](np.array([z0, 0.0])))
            self.state_port = self.DeclareVectorInputPort("plant_state", 12)
            deps = {self.all_input_ports_ticket(), self.xc_ticket()}
            self._ubar_cache = self.DeclareCacheEntry(
                "ubar", ValueProducer(allocate=lambda: AbstractValue.Make(object()),
                                      calc=self._calc_ubar),
                prerequisites_of_calc={self.input_port_ticket(self.state_port.get_index()),
                                       self.xc_ticket()})
            self.DeclareVectorOutputPort("control", 4, self._calc_control,
                                         prerequisites_of_calc=deps)
            self.DeclareVectorOutputPort("path_outputs", 4, self._calc_outputs,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, zeta0=other._zeta0, converter=converter)

        def _chi(self, context):
            s = self.state_port.Eval(context)
            z = context.get_continuous_state_vector().CopyToVector()
            return np.concatenate([s, z])

        @symbolic_quiet(T)
        def _calc_ubar(self, context, value):
            chi = self._chi(context)
            value.set_value(self.law.control(chi, context.get_time()))

        def _ubar(self, context):
            return self._ubar_cache.Eval(context)

        def set_extension(self, context, zeta, zeta_dot=0.0):
            context.SetContinuousState(np.array([zeta, zeta_dot], dtype=float))

        @symbolic_quiet(T)
        def DoCalcTimeDerivatives(self, context, derivatives):
            z = context.get_continuous_state_vector().CopyToVector()
            u = self._ubar(context)
            derivatives.get_mutable_vector().SetFromVector(np.array([z[1], u[0]]))

        @symbolic_quiet(T)
        def _calc_control(self, context, output):
            z = context.get_continuous_state_vector().CopyToVector()
            u = self._ubar(context)
            output.SetFromVector(np.array([z[0], u[1], u[2], u[3]]))

        @symbolic_quiet(T)
        def _calc_outputs(self, context, output):
            chi = self._chi(context)
            output.SetFromVector(self.law.outputs(chi))

        def compiled_guards(self, context):
            """The law's run-time conditions as guards (for :mod:`se3drake.run.compiled`):
            zeta, cos(phi), cos(theta) away from 0 (Lemma 3.2.1).  The float check's
            cond(D) < MAX_CONDITION has no straight-line form and is not generated; a
            D that becomes singular shows as a non-finite derivative instead."""
            chi = self._chi(context)
            law = self.law
            return [Guard(abs(chi[12]), MIN_ZETA_RATIO * law.mass * law.gravity,
                          "zeta = {value:.3g} ~ 0 (D singular, Lemma 3.2.1)"),
                    Guard(abs(np.cos(chi[6])), MIN_COS,
                          "|cos(phi)| = {value:.3g} ~ 0 (D singular, Lemma 3.2.1)"),
                    Guard(abs(np.cos(chi[7])), MIN_COS,
                          "|cos(theta)| = {value:.3g} ~ 0 (Euler-angle singularity)")]

    return Impl


PathFollowingController = PathFollowingController_[None]
