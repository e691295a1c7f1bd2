"""Shaft-shaft collision avoidance: the two instrument shafts (segments) stay r_min apart.

A restricted zone on the squared segment-segment distance between the shaft centre lines
([VFI] Eq. 64 with segments, REFERENCE.md section 3). r_min is the sum of the two radii
(3.5 mm for two 3.5 mm shafts).
"""

from __future__ import annotations

from collections.abc import Sequence

from vfkit.constraints.base import Blocks, VFIConstraint, Zone
from vfkit.distances import segment_to_segment
from vfkit.robots import RobotState


class ShaftShaft(VFIConstraint):
    def __init__(self, *, r_min_m: float, eta: float, margin_m: float = 0.0) -> None:
        super().__init__(
            name="shaft_shaft", zone=Zone.RESTRICTED, eta=eta, bound_m=r_min_m, margin_m=margin_m
        )

    def distance(self, states: Sequence[RobotState], t: float) -> tuple[float, Blocks, float]:
        a, b = states[0], states[1]
        sd = segment_to_segment(
            a.shaft_start, a.t, a.J_shaft_start, a.J_t, b.shaft_start, b.t, b.J_shaft_start, b.J_t
        )
        return sd.value, ((0, sd.J1), (1, sd.J2)), 0.0
