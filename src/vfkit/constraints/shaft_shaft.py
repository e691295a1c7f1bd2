"""Shaft-shaft collision avoidance: the two instrument shafts (segments) stay r_min apart.

A restricted zone on the squared segment-segment distance between the shaft centre lines
([VFI] Eq. 64 with segments, docs/vfi.md section 2). r_min is the sum of the two radii
(3.5 mm for two 3.5 mm shafts).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from vfkit.constraints.base import CoeffBlocks, VFIConstraint, Zone, register_constraint
from vfkit.distances import shaft_to_shaft_coeffs
from vfkit.robots import RobotState


@register_constraint("shaft_shaft")
class ShaftShaft(VFIConstraint):

    @classmethod
    def example(cls, workspace: Any) -> ShaftShaft:
        return cls(r_min_m=0.0035, eta=30.0)
    priority = 4
    def __init__(self, *, r_min_m: float, eta: float, margin_m: float = 0.0) -> None:
        super().__init__(
            name="shaft_shaft", zone=Zone.RESTRICTED, eta=eta, bound_m=r_min_m, margin_m=margin_m
        )

    def coefficients(self, states: Sequence[RobotState], t: float) -> tuple[float, CoeffBlocks, float]:
        D, c1, c2, _, _ = shaft_to_shaft_coeffs(states[0], states[1])
        return D, ((0, c1), (1, c2)), 0.0

    def kernel_geometry(self) -> tuple[int, tuple[int, ...], tuple[float, ...], int]:
        from vfkit.kernel import OP_SEGMENT_SEGMENT

        return OP_SEGMENT_SEGMENT, (0, 1), (), 0
