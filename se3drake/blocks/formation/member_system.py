"""One vehicle's share of the formation's first stage: :class:`FormationMemberController`.

The whole-team :class:`~se3drake.blocks.formation.formation_system.FormationController`
computes every vehicle's T_d jet in one block, because vehicle i's jet needs its
neighbours' accelerations and jerks along the closed loop.  Those are signals too: each
vehicle's acceleration ``a_i`` depends on the states only (its T_d and attitude), and its
jerk on the states and its neighbours' accelerations.  So one vehicle's share of the law
is a block that takes them on input ports and gives its own on output ports, with no
algebraic loop (acceleration reads no acceleration, jerk no jerk).  It computes with the
steps of :mod:`se3drake.blocks.formation.member`, the same arithmetic as the team block.

What differs between two vehicles of the same structure (weights, pinning, mass,
thrust law) is only numbers: the offsets ``p_i - p_j`` and the target, taken on the
``offsets`` port (:meth:`~se3drake.blocks.formation.law.FormationLaw.member_offsets`), so
one block's trace serves every such vehicle (:mod:`se3drake.run.compiled_formation`).

Ports (vehicle i with K neighbours, k = 0..K-1 in the order of ``graph.neighbours(i)``):

=========================================  ====  ========================================
``translational_state``                       6  (x_i, v_i)
``rotational_state``                         12  (R_i row-major, Omega_i)
``neighbour_{k}/translational_state``         6  (x_j, v_j) as i receives it (live, or held)
``neighbour_{k}/acceleration``                3  a_j (live links only)
``neighbour_{k}/jerk``                        3  da_j/dt (live links only)
``reference``                                18  (only with ``reference_input``)
``offsets``                        3 K (+ 3 pinned)  p_i - p_j per neighbour, then the target
``tx_jet`` (output)                          18  as the team block's ``vehicle_{i}/tx_jet``
``acceleration`` (output)                     3  a_i (reads no acceleration, no jerk)
``jerk`` (output)                             3  da_i/dt (reads no jerk)
=========================================  ====  ========================================
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem_

from se3drake.blocks.control.attitude_stabilizer import MAGNITUDE_THRUST
from se3drake.blocks.control.systems import REFERENCE_SIGNAL_SIZE, reference_jet
from se3drake.blocks.formation import member
from se3drake.core._system import symbolic_quiet, template_system


@template_system("FormationMemberController_")
def FormationMemberController_(T):

    class Impl(LeafSystem_[T]):
        """Vehicle i's T_d jet, acceleration and jerk (module doc for the ports).

        Args:
            gains: ``FormationLaw.member_gains()`` (M1, M2, K1, K2, K1/K2, g).
            weights: a_ij of the K vehicles i listens to (in neighbour order).
            pinning: b_i >= 0.
            mass: the controller's m_i.
            thrust_law: the tracker's thrust law (default u1 = |T_d|).
            reference_input: declare ``reference`` (18), the tracking form.
            held_links: the neighbours' (x, v) are held signals (derivatives 0): no
                acceleration and jerk inputs.

        .. pydrake_system::

            name: FormationMemberController
            input_ports:
            - translational_state
            - rotational_state
            - neighbour_{k}/translational_state (each k)
            - neighbour_{k}/acceleration (each k, live links)
            - neighbour_{k}/jerk (each k, live links)
            - reference (optional)
            - offsets
            output_ports:
            - tx_jet
            - acceleration
            - jerk
        """

        def _construct(self, gains=None, weights=(), pinning=0.0, mass=2.0, thrust_law=None,
                       reference_input=False, held_links=False, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if gains is None or len(gains) != 6:
                raise ValueError("FormationMemberController: gains must be "
                                 f"FormationLaw.member_gains(), got {gains!r}")
            w = [float(a) for a in weights]
            b = float(pinning)
            if not all(a > 0 for a in w) or not b >= 0 or (not w and b == 0):
                raise ValueError("FormationMemberController: weights must be > 0 and "
                                 f"pinning >= 0, not all absent; got {weights!r}, {pinning!r}")
            m = float(mass)
            if not (np.isfinite(m) and m > 0):
                raise ValueError(f"FormationMemberController: mass must be > 0, got {mass!r}")
            tl = MAGNITUDE_THRUST if thrust_law is None else thrust_law
            self.gains, self.weights, self.pinning, self.mass = tuple(gains), w, b, m
            self.thrust_law = tl
            self.reference_input, self.held_links = bool(reference_input), bool(held_links)
            k = len(w)
            self._tx = self.DeclareVectorInputPort("translational_state", 6)
            self._rot = self.DeclareVectorInputPort("rotational_state", 12)
            self._nb = [self.DeclareVectorInputPort(f"neighbour_{j}/translational_state", 6)
                        for j in range(k)]
            live = not self.held_links
            self._acc = [self.DeclareVectorInputPort(f"neighbour_{j}/acceleration", 3)
                         for j in range(k)] if live else []
            self._jerk = [self.DeclareVectorInputPort(f"neighbour_{j}/jerk", 3)
                          for j in range(k)] if live else []
            self._ref = (self.DeclareVectorInputPort("reference", REFERENCE_SIGNAL_SIZE)
                         if self.reference_input else None)
            self.num_offsets = 3 * k + (3 if b > 0 else 0)
            self._off = self.DeclareVectorInputPort("offsets", self.num_offsets)

            def ticket(ports):
                return {self.input_port_ticket(p.get_index()) for p in ports}
            base = [self._tx, self._rot, self._off] + self._nb + (
                [self._ref] if self._ref is not None else [])
            self.DeclareVectorOutputPort("acceleration", 3, self._calc_acceleration,
                                         prerequisites_of_calc=ticket(base))
            self.DeclareVectorOutputPort("jerk", 3, self._calc_jerk,
                                         prerequisites_of_calc=ticket(base + self._acc))
            self.DeclareVectorOutputPort("tx_jet", 18, self._calc_tx_jet,
                                         prerequisites_of_calc=ticket(
                                             base + self._acc + self._jerk))

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.gains, other.weights, other.pinning, other.mass,
                            other.thrust_law, other.reference_input, other.held_links,
                            converter=converter)

        def _first(self, context):
            """(x, v, R, Omega, reference jet or None, layer 1, layer 2)."""
            xv = self._tx.Eval(context)
            rw = self._rot.Eval(context)
            x, v, R, W = xv[0:3], xv[3:6], rw[0:9].reshape(3, 3), rw[9:12]
            ref = reference_jet(self._ref.Eval(context)) if self._ref is not None else None
            off = self._off.Eval(context)
            nbrs = []
            for k, w in enumerate(self.weights):
                y = self._nb[k].Eval(context)
                nbrs.append((w, y[0:3], y[3:6], off[3 * k:3 * k + 3]))
            pin = None
            if self.pinning > 0:
                p = off[3 * len(self.weights):3 * len(self.weights) + 3]
                pin = (p, None) if ref is None else (ref[0] + p, ref[1])
            e, ev = member.coupled_errors(x, v, nbrs, self.pinning, pin)
            ad = None if ref is None else ref[2]
            first = member.thrust(self.gains, e, ev, self.mass, ad)
            accel = member.acceleration(self.gains, first[3], R, W, self.thrust_law,
                                        self.mass)
            return x, v, ref, first, accel

        def _rate(self, context, v, ref, first, accel):
            ad, jd = (None, None) if ref is None else (ref[2], ref[3])
            if self.held_links:
                ed = member.rate_sum(v, self.weights, None, self.pinning,
                                     None if ref is None else ref[1])
                others = None
            else:
                ed = first[0]
                others = [p.Eval(context) for p in self._acc]
            ea = member.rate_sum(accel[3], self.weights, others, self.pinning, ad)
            return member.thrust_rate(self.gains, first, ed, ea, self.mass, jd)

        @symbolic_quiet(T)
        def _calc_acceleration(self, context, output):
            output.SetFromVector(self._first(context)[4][3])

        @symbolic_quiet(T)
        def _calc_jerk(self, context, output):
            x, v, ref, first, accel = self._first(context)
            rate = self._rate(context, v, ref, first, accel)
            output.SetFromVector(member.jerk(first, accel, rate, self.thrust_law, self.mass))

        @symbolic_quiet(T)
        def _calc_tx_jet(self, context, output):
            x, v, ref, first, accel = self._first(context)
            rate = self._rate(context, v, ref, first, accel)
            jerk = member.jerk(first, accel, rate, self.thrust_law, self.mass)
            others = None if self.held_links else [p.Eval(context) for p in self._jerk]
            jd, sd = (None, None) if ref is None else (ref[3], ref[4])
            ej = member.rate_sum(jerk, self.weights, others, self.pinning, jd)
            T2 = member.thrust_second(self.gains, first, rate, ej, self.mass, sd)
            output.SetFromVector(np.concatenate([first[3], rate[5], T2, x, v, accel[3]]))

    return Impl


FormationMemberController = FormationMemberController_[None]
