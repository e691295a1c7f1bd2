"""Trajectory guidance cylinder (TGC), paper Eqs. (13)-(14) with the square meant.

D_guide_err = D_{l_z1, t2} - r_guide^2 (squared line-to-point distance minus r_guide^2);
G_1 = (J_{l_z1 -> t2} q_dot_1 + eta_guide D_err)^2, G_2 = (J_{t2 -> l_z1} q_dot_2 + eta_guide D_err)^2.
G_1 moves R1 (its cylinder) toward R2's tooltip, G_2 moves R2's tooltip toward the cylinder.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from vfkit.kernel import TERM_GUIDE, KernelTerm
from vfkit.layout import arm_geom_block
from vfkit.objectives.base import ObjectiveTerm, Pose, register_objective
from vfkit.quat import Array
from vfkit.robots import RobotState
from vfkit.rowtypes import line_point

_NO_PARAMS = (0.0,) * line_point.ROW.size


@register_objective("guidance_cylinder")
class GuidanceCylinder(ObjectiveTerm):
    def __init__(self, *, weight: float, r_guide_m: float, eta_guide: float) -> None:
        self.weight = float(weight)
        self.r_guide_m = float(r_guide_m)
        self.eta_guide = float(eta_guide)

    n_rows = 2

    def fill_rows(
        self, C: Array, b: Array, states: Sequence[RobotState], targets: Sequence[Pose], t: float
    ) -> None:
        # R1's shaft line to R2's tooltip: the row type line_point with flag 1 (as the kernel)
        s1, s2 = states[0], states[1]
        g1, g2 = s1.geom, s2.geom
        D, c1, c2, _ = line_point.ROW.evaluate(
            g1[0] + g1[1] + g1[2] + g1[3], g2[0] + g2[1] + g2[2] + g2[3], s1.length_m, s2.length_m,
            _NO_PARAMS, 1, t,
        )
        sw = math.sqrt(self.weight)
        C[0, arm_geom_block(0)] = [sw * x for x in c1]
        C[1, arm_geom_block(1)] = [sw * x for x in c2]
        b[:] = sw * self.eta_guide * (D - self.r_guide_m**2)

    def kernel_term(self) -> Any:
        return KernelTerm(TERM_GUIDE, (0, 1), (math.sqrt(self.weight), self.r_guide_m**2, self.eta_guide))
