"""Trajectory guidance cylinder (TGC), paper Eqs. (13)-(14) with the square meant.

D_guide_err = D_{l_z1, t2} - r_guide^2 (squared line-to-point distance minus r_guide^2);
G_1 = (J_{l_z1 -> t2} q_dot_1 + eta_guide D_err)^2, G_2 = (J_{t2 -> l_z1} q_dot_2 + eta_guide D_err)^2.
G_1 moves R1 (its cylinder) toward R2's tooltip, G_2 moves R2's tooltip toward the cylinder.
"""

from __future__ import annotations

from collections.abc import Sequence

from vfkit.distances import line_to_point, point_to_line
from vfkit.objectives.base import ObjectiveTerm, Pose
from vfkit.quat import Array
from vfkit.robots import RobotState


class GuidanceCylinder(ObjectiveTerm):
    def __init__(self, *, weight: float, r_guide_m: float, eta_guide: float) -> None:
        self.weight = float(weight)
        self.r_guide_m = float(r_guide_m)
        self.eta_guide = float(eta_guide)

    def error(self, states: Sequence[RobotState]) -> float:
        """D_{l_z1,t2} - r_guide^2 (m^2)."""
        s1, s2 = states[0], states[1]
        D, _, _ = line_to_point(s1.l, s1.m, s1.J_l, s1.J_m, s2.t)
        return D - self.r_guide_m**2

    def add(
        self, H: Array, f: Array, states: Sequence[RobotState], targets: Sequence[Pose], t: float
    ) -> None:
        s1, s2 = states[0], states[1]
        D, J1, _ = line_to_point(s1.l, s1.m, s1.J_l, s1.J_m, s2.t)
        _, J2, _ = point_to_line(s2.t, s2.J_t, s1.l, s1.m)
        b = self.eta_guide * (D - self.r_guide_m**2)
        w = self.weight
        H[:6, :6] += w * (J1[:, None] * J1[None, :])
        H[6:, 6:] += w * (J2[:, None] * J2[None, :])
        f[:6] += (w * b) * J1
        f[6:] += (w * b) * J2
