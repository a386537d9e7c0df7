"""The reference as a Drake LeafSystem (ReferenceTrajectory): the position and its
derivatives up to snap and the yaw jet that the tracking stage needs (Remarks 4.3.2 and
4.3.5), the initial state on the reference and the thrust-margin check.
"""

import inspect

import numpy as np
from pydrake.systems.framework import LeafSystem_

from se3drake.blocks.reference.analytic import POSITION, VELOCITY, Hover
from se3drake.core._system import symbolic_quiet, template_system
from se3drake.core.checks import vector3
from se3drake.core.geometry import STANDARD_GRAVITY

#: size of the ``reference`` output.
REFERENCE_SIZE = 18


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def initial_state(reference):
    """(x_d(0), v_d(0)) as float 3-vectors: where to start the vehicle."""
    j = reference.check().jet(0.0)
    return np.array(j[POSITION], dtype=float), np.array(j[VELOCITY], dtype=float)


def _outer_levels(law):
    """(field name, outer saturation levels per axis) of a translational law."""
    name = type(law).__name__
    for field_name in ("M2", "M"):
        if hasattr(law, field_name):
            return field_name, vector3(name, field_name, getattr(law, field_name))
    raise TypeError(f"check_thrust_margin: {name} has neither check_reference() nor "
                    "saturation levels M2 / M to compare the reference with")


def check_thrust_margin(reference, translational_law, gravity=STANDARD_GRAVITY, per_axis=True):
    """Check that the reference's acceleration fits inside the stage's saturation.

    Two conditions, with ``M`` the stage's outer saturation levels (``M2`` of
    NestedSaturation, ``M`` of SaturatedPD):

    * vertical (condition (i) of Theorem 4.3.1 for a reference): delegated to
      ``translational_law.check_reference(peak |a_d,j| per axis (3,), gravity)`` when
      the law has that method (it checks ``max |a_d3| < g - M_3``); otherwise checked
      here as ``g - max_t a_d3(t) > M_3`` (signed, z down);
    * per axis (``per_axis=True``): ``max_t |a_d,j(t)| < M_j``, the feed-forward
      stays inside the feedback's authority.  The stages feed a_d forward outside
      their saturations, so this is not needed for stability; it bounds the peak
      thrust, ``|T_d,j| <= m (|a_d,j| + M_j) < 2 m M_j``, and refuses references far
      beyond what the gains were tuned for (a 10 m circle at 15 m/s asks 22.5 m/s^2,
      2.3 g, sideways).

    Returns:
        the reference's :class:`PeakAcceleration`.
    Raises:
        ValueError: saying by how much and at which time along the reference the
            margin is exceeded (all failed conditions in one message).
    """
    peak = reference.check().peak_acceleration()
    name = type(reference).__name__
    law_name = type(translational_law).__name__
    problems = []
    check = getattr(translational_law, "check_reference", None)
    if check is not None:
        try:
            params = inspect.signature(check).parameters
        except (TypeError, ValueError):
            params = {}
        try:
            if "time" in params:
                check(np.array(peak.abs, dtype=float), float(gravity), time=float(peak.times[2]))
            else:
                check(np.array(peak.abs, dtype=float), float(gravity))
        except ValueError as e:
            problems.append(f"{e} (peak |a_d3| at t = {peak.times[2]:.6g} s along the "
                            "reference)" if "time" not in params else str(e))
    levels = None
    if check is None or per_axis:
        field_name, levels = _outer_levels(translational_law)
    if check is None:
        margin = gravity - peak.max_down - levels[2]
        if not margin > 0:
            problems.append(
                f"vertical: g - max a_d3 = {gravity:g} - {peak.max_down:.6g} (at t = "
                f"{peak.max_down_time:.6g} s along the reference) must exceed {law_name}."
                f"{field_name}[2] = {levels[2]:g} m/s^2; short by {-margin:.6g} m/s^2 "
                "(the thrust could vanish)")
    if per_axis:
        for j in range(3):
            if not peak.abs[j] < levels[j]:
                problems.append(
                    f"axis {j + 1}: |a_d{j + 1}| reaches {peak.abs[j]:.6g} m/s^2 at t = "
                    f"{peak.times[j]:.6g} s along the reference, exceeding {law_name}."
                    f"{field_name}[{j}] = {levels[j]:g} m/s^2 by "
                    f"{peak.abs[j] - levels[j]:.6g} m/s^2")
    if problems:
        raise ValueError(f"check_thrust_margin: reference {name} does not fit inside the "
                         f"saturation of {law_name}: " + "; ".join(problems))
    return peak


# --------------------------------------------------------------------------
# the Drake system
# --------------------------------------------------------------------------
@template_system("ReferenceTrajectory_")
def ReferenceTrajectory_(T):

    class Impl(LeafSystem_[T]):
        """A reference source: no inputs, output ``reference`` = law.jet(t) (18 numbers,
        layout in the module doc).

        Args:
            law: :class:`Waypoints`, :class:`Circle`, :class:`FigureEight`,
                :class:`Helix` or :class:`Hover` (default: Hover at the origin).

        .. pydrake_system::

            name: ReferenceTrajectory
            output_ports:
            - reference
        """

        def _construct(self, law=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.law = (Hover() if law is None else law).check()
            self.DeclareVectorOutputPort("reference", REFERENCE_SIZE, self._calc,
                                         prerequisites_of_calc={self.time_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, converter=converter)

        @symbolic_quiet(T)
        def _calc(self, context, output):
            output.SetFromVector(self.law.jet(context.get_time()))

    return Impl


ReferenceTrajectory = ReferenceTrajectory_[None]
