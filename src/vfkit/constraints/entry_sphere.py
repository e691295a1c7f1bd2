"""Entry sphere: the shaft line of arm i stays within d_safe,rcm of its incision point.

Paper Eq. (8): J_{l_z,i -> p} q_dot_i <= eta_rcm (D_safe,rcm - D_rcm), a safe zone on the
squared line-to-point distance ([VFI] Eq. 34).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vfkit.constraints.base import CoeffBlocks, VFIConstraint, Zone
from vfkit.distances import line_to_point_coeffs
from vfkit.quat import Array
from vfkit.robots import RobotState


class EntrySphere(VFIConstraint):
    def __init__(
        self, *, arm: int, center: Array, radius_m: float, eta: float, margin_m: float = 0.0
    ) -> None:
        super().__init__(
            name=f"entry_sphere.R{arm + 1}",
            zone=Zone.SAFE,
            eta=eta,
            bound_m=radius_m,
            margin_m=margin_m,
        )
        self.arm = arm
        self.center = np.asarray(center, dtype=float)
        self._center_f = tuple(self.center.tolist())

    def coefficients(self, states: Sequence[RobotState], t: float) -> tuple[float, CoeffBlocks, float]:
        g = states[self.arm].geom
        D, c = line_to_point_coeffs(g[3:6], g[6:9], self._center_f)
        return D, ((self.arm, c),), 0.0
