"""Heading laws: the free direction b1d(T, x) of the attitude extraction (Section 5.2).

The extraction fixes the body z axis by the thrust; the heading law gives a
direction ``h`` whose projection on the plane normal to the thrust becomes
``b1d`` (the body x axis).  A law returns the jet ``(h, dh/dt, d2h/dt2)`` from the
jet of the position ``(x, dx/dt, d2x/dt2)``.

* :class:`ConstantHeading` -- ``h`` constant (the thesis's b1d of Section 5.4).
* :class:`LookAtPoint` -- ``h = p - x``: the body x axis (say a camera) keeps
  pointing at the point ``p`` (the footnote of Section 4.3).
* :class:`YawReference` -- ``h = (cos psi_d, sin psi_d, 0)`` from a yaw reference
  ``(psi_d, dpsi_d/dt, d2psi_d/dt2)``: at hover ``R_d = Rz(psi_d)``.  The yaw jet is
  the extraction's ``heading_reference`` input (:class:`~se3drake.blocks.control.systems.AttitudeExtractor`
  declares it for this law), in the position loop the last three numbers of the
  reference source's 18-vector (:func:`~se3drake.loops.position_loop.build_position_loop`).

A law's ``heading_jet(x)`` takes the position jet; a law with ``uses_yaw_reference``
also takes the yaw jet: ``heading_jet(x, yaw)``.
"""

from dataclasses import dataclass, field

import numpy as np

#: Below this, the heading is (nearly) along the thrust: b1d is undefined.
MIN_HEADING = 1e-6


def _floats(v):
    """A vector as a plain list of floats (for messages)."""
    return [float(x) for x in np.asarray(v, dtype=float).reshape(-1)]


@dataclass
class ConstantHeading:
    """Constant heading direction ``h`` (inertial frame); b1d is its projection."""
    direction: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0])

    def check(self):
        h = np.asarray(self.direction, dtype=float).reshape(-1)
        if h.size != 3 or not np.all(np.isfinite(h)) or np.linalg.norm(h) < 1e-9:
            raise ValueError(f"heading (!ConstantHeading).direction must be a nonzero "
                             f"3-vector, got {self.direction!r}")
        if np.linalg.norm(h[:2]) < MIN_HEADING * np.linalg.norm(h):
            raise ValueError(
                f"heading (!ConstantHeading).direction = {_floats(h)} is vertical (along "
                "e3, the thrust at hover): b1d, its projection normal to the thrust, is "
                "undefined at hover; give it a horizontal part (e.g. [1.0, 0.0, 0.0])")
        self._h = h / np.linalg.norm(h)
        self._zero = np.zeros(3)
        return self

    def hover_heading(self, target_position):
        """Direction h at the hover point (used for the equilibrium attitude)."""
        return self._h

    def heading_jet(self, x):
        return (self._h, self._zero, self._zero)


@dataclass
class LookAtPoint:
    """Heading towards a fixed point ``p``: ``h = p - x`` (singular when p - x is along the thrust)."""
    point: list[float] = field(default_factory=lambda: [10.0, 0.0, 0.0])

    def check(self):
        p = np.asarray(self.point, dtype=float).reshape(-1)
        if p.size != 3 or not np.all(np.isfinite(p)):
            raise ValueError(f"heading (!LookAtPoint).point must be a 3-vector, got "
                             f"{self.point!r}")
        self._p = p
        return self

    def hover_heading(self, target_position):
        target = np.asarray(target_position, dtype=float).reshape(-1)
        h = self._p - target
        if np.linalg.norm(h[:2]) < 1e-6:
            raise ValueError(
                f"heading (!LookAtPoint).point = {_floats(self._p)} is straight above or "
                f"below (or at) the hover "
                f"point {_floats(target)}: the heading at hover is vertical (along the "
                "thrust), b1d is undefined; move the point off the vertical through the "
                "hover point")
        return h

    def heading_jet(self, x):
        return (self._p - x[0], -x[1], -x[2])


@dataclass
class YawReference:
    """Heading from a yaw reference: ``h = (cos psi, sin psi, 0)`` with its exact jet

        dh/dt   = dpsi (-sin psi, cos psi, 0)
        d2h/dt2 = d2psi (-sin psi, cos psi, 0) - dpsi^2 (cos psi, sin psi, 0)

    so b1d is the projection of the yawed x axis on the plane normal to the thrust
    (singular only when the thrust is horizontal and along h).

    Attributes:
        yaw: psi (rad) at hover (the equilibrium attitude ``Rz(yaw)``) and when no yaw
            jet is given (guards on floats without the input).
    """
    yaw: float = 0.0

    #: the extraction feeds it the yaw jet (psi, dpsi/dt, d2psi/dt2).
    uses_yaw_reference = True

    def check(self):
        if not np.isfinite(self.yaw):
            raise ValueError(f"YawReference.yaw must be finite, got {self.yaw!r}")
        return self

    def hover_heading(self, target_position):
        return np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])

    def heading_jet(self, x, yaw=None):
        """(h, dh/dt, d2h/dt2) from the yaw jet ``(psi, dpsi, d2psi)`` (any scalar type);
        with ``yaw=None`` the constant :attr:`yaw`."""
        if yaw is None:
            z = 0.0 * x[0]
            yaw = (self.yaw + z[0], z[0], z[0])
        psi, dpsi, ddpsi = yaw
        c, s = np.cos(psi), np.sin(psi)
        z = 0.0 * psi
        return (np.array([c, s, z]),
                np.array([-s * dpsi, c * dpsi, z]),
                np.array([-s * ddpsi - c * dpsi * dpsi, c * ddpsi - s * dpsi * dpsi, z]))
