"""The formation's first stage as one Drake system: :class:`FormationController`.

A thin wrapper of :meth:`se3drake.blocks.formation.law.FormationLaw.jets` (the mathematics and its
sources are in :mod:`se3drake.blocks.formation.law`).  One block for the whole team, because the
exact jets of T_d,i need the neighbours' closed-loop accelerations and jerks (layers
2-5 of :mod:`se3drake.blocks.formation.law`); each output feeds one vehicle's unchanged
AttitudeExtractor and AttitudeTracker.  The law is evaluated once per context for all
vehicles (a cache entry) and every output port reads its slice.

Ports (N vehicles, i, j = 0..N-1):

============================================  ====  =========================================
``vehicle_{i}/translational_state``              6  (x_i, v_i), live
``vehicle_{i}/rotational_state``                12  (R_i row-major, Omega_i), live
``vehicle_{i}/neighbour_{j}/translational_state`` 6  (x_j, v_j) as vehicle i receives it,
                                                     one per edge "i listens to j" (only
                                                     with ``held_links``)
``reference``                                   18  (x_d, v_d, a_d, j_d, s_d, yaw jet)
                                                     (only with ``reference_input``)
``vehicle_{i}/tx_jet`` (output)                 18  (T_d, dT_d, d2T_d, x, dx, d2x) of
                                                     vehicle i, as
                                                     :func:`se3drake.blocks.control.systems.translational_jet`
============================================  ====  =========================================

With ``held_links`` the neighbour terms read the neighbour ports (a sample-and-hold of
the link), whose time derivatives are zero between samples: exact for the held signal
(:mod:`se3drake.blocks.formation.law`); the neighbours' rotational states are then not used.
Without it the controller reads every vehicle's live state (no extra ports).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem_, ValueProducer

from se3drake.blocks.control.attitude_stabilizer import MAGNITUDE_THRUST
from se3drake.blocks.control.systems import REFERENCE_SIGNAL_SIZE, reference_jet
from se3drake.blocks.formation.law import FormationLaw
from se3drake.core._system import symbolic_quiet, template_system


def translational_port(i):
    return f"vehicle_{i}/translational_state"


def rotational_port(i):
    return f"vehicle_{i}/rotational_state"


def neighbour_port(i, j):
    return f"vehicle_{i}/neighbour_{j}/translational_state"


def tx_jet_port(i):
    return f"vehicle_{i}/tx_jet"


@template_system("FormationController_")
def FormationController_(T):

    class Impl(LeafSystem_[T]):
        """The formation law's T_d jets for every vehicle (module doc for the ports).

        Args:
            law: a :class:`~se3drake.blocks.formation.law.FormationLaw` (checked).
            masses: the controllers' m_i, one per vehicle.
            thrust_laws: per vehicle the thrust law its tracker applies (default
                u1 = |T_d|); the jets are taken along it (Remark 4.3.2).
            reference_input: declare ``reference`` (18) and run the tracking form.
            held_links: declare ``vehicle_{i}/neighbour_{j}/translational_state`` per
                edge and read the neighbours from them (held signals).

        .. pydrake_system::

            name: FormationController
            input_ports:
            - vehicle_{i}/translational_state (each i)
            - vehicle_{i}/rotational_state (each i)
            - vehicle_{i}/neighbour_{j}/translational_state (held_links, each edge)
            - reference (optional)
            output_ports:
            - vehicle_{i}/tx_jet (each i)
        """

        def _construct(self, law=None, masses=None, thrust_laws=None, reference_input=False,
                       held_links=False, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if not isinstance(law, FormationLaw):
                raise ValueError(f"FormationController needs a FormationLaw, got {law!r}")
            self.law = law.check()
            n = law.num_vehicles
            if masses is None or len(masses) != n:
                raise ValueError(f"FormationController: masses must give one m_i per vehicle "
                                 f"(N = {n}), got {masses!r}")
            m = [float(v) for v in masses]
            if not all(np.isfinite(v) and v > 0 for v in m):
                raise ValueError(f"FormationController: masses must be > 0, got {masses!r}")
            tls = [MAGNITUDE_THRUST] * n if thrust_laws is None else list(thrust_laws)
            if len(tls) != n or not all(hasattr(t, "value") and hasattr(t, "rate") for t in tls):
                raise ValueError(f"FormationController: thrust_laws must give one law "
                                 f"(value(T, b3), rate(...)) per vehicle, got {thrust_laws!r}")
            self.n, self.masses, self.thrust_laws = n, m, tls
            self.reference_input, self.held_links = bool(reference_input), bool(held_links)
            self._tx = [self.DeclareVectorInputPort(translational_port(i), 6) for i in range(n)]
            self._rot = [self.DeclareVectorInputPort(rotational_port(i), 12) for i in range(n)]
            self._nb = {}
            if self.held_links:
                for i in range(n):
                    for j, _ in law.graph.neighbours(i):
                        self._nb[(i, j)] = self.DeclareVectorInputPort(neighbour_port(i, j), 6)
            self._ref = (self.DeclareVectorInputPort("reference", REFERENCE_SIGNAL_SIZE)
                         if self.reference_input else None)
            deps = {self.all_input_ports_ticket()}
            self._cache = self.DeclareCacheEntry(
                "formation_jets", ValueProducer(allocate=lambda: AbstractValue.Make(object()),
                                                calc=self._calc_jets),
                prerequisites_of_calc=deps)
            for i in range(n):
                self.DeclareVectorOutputPort(tx_jet_port(i), 18,
                                             lambda c, o, i=i: self._calc_output(i, c, o),
                                             prerequisites_of_calc=deps)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, other.masses, other.thrust_laws,
                            other.reference_input, other.held_links, converter=converter)

        @symbolic_quiet(T)
        def _calc_jets(self, context, value):
            states = []
            for i in range(self.n):
                xv = self._tx[i].Eval(context)
                rw = self._rot[i].Eval(context)
                states.append((xv[0:3], xv[3:6], rw[0:9].reshape(3, 3), rw[9:12]))
            ref = (reference_jet(self._ref.Eval(context)) if self.reference_input else None)
            held = None
            if self.held_links:
                held = []
                for i in range(self.n):
                    d = {}
                    for j, _ in self.law.graph.neighbours(i):
                        y = self._nb[(i, j)].Eval(context)
                        d[j] = (y[0:3], y[3:6])
                    held.append(d)
            value.set_value(self.law.jets(states, self.masses, self.thrust_laws, ref, held))

        @symbolic_quiet(T)
        def _calc_output(self, i, context, output):
            output.SetFromVector(self._cache.Eval(context)[i])

    return Impl


FormationController = FormationController_[None]
