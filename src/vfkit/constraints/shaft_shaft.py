"""Shaft-shaft collision avoidance: the two instrument shafts (segments) stay r_min apart.

A restricted zone on the squared segment-segment distance between the shaft centre lines
([VFI] Eq. 64 with segments, docs/vfi.md section 2). r_min is the sum of the two radii
(3.5 mm for two 3.5 mm shafts). A ``SegmentSegment`` under its own name.
"""

from __future__ import annotations

from typing import Any

from vfkit.constraints.base import Zone, register_constraint
from vfkit.constraints.pairs import SegmentSegment


@register_constraint("shaft_shaft")
class ShaftShaft(SegmentSegment):
    """The shafts of R1 and R2 at least ``r_min_m`` apart: a restricted ``SegmentSegment``
    labelled ``shaft_shaft``, priority 4."""

    priority = 4

    @classmethod
    def example(cls, workspace: Any) -> ShaftShaft:
        return cls(r_min_m=0.0035, eta=30.0)

    def __init__(self, *, r_min_m: float, eta: float, margin_m: float = 0.0) -> None:
        super().__init__(
            radius_m=r_min_m, zone=Zone.RESTRICTED, arm=0, other_arm=1, eta=eta, margin_m=margin_m,
            priority=4, name="shaft_shaft",
        )
