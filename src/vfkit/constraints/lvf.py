"""Looping virtual fixtures (LVFs): a cylinder about R1's shaft cut by two planes.

Paper Eq. (11) with the correction in docs/vfi.md section 4: R2's tooltip t2 stays within r_max of R1's
shaft line (safe zone, squared line-to-point distance), and its signed offset along R1's
shaft from R1's tooltip, s = <t2 - t1, l1>, stays in [d_min, d_max] (the planes pi_min and
pi_max, normal l1, through t1 + d l1; one offset only, not the paper's double one).
Each row has a q1 block (the fixture moves with R1) and a q2 block (t2 moves with R2).
Both are generic pairs under their own names: ``LVFCylinder`` a ``LinePoint`` and
``LVFPlane`` a ``PlanePoint`` from R1 to R2.
"""

from __future__ import annotations

from typing import Any

from vfkit.constraints.base import Zone, register_constraint
from vfkit.constraints.pairs import LinePoint, PlanePoint
from vfkit.errors import ConfigError


@register_constraint("lvf_cylinder")
class LVFCylinder(LinePoint):
    """R2's tooltip within ``r_max_m`` of R1's shaft line: a safe ``LinePoint(arm=0,
    other_arm=1)`` labelled ``lvf.cylinder``."""

    @classmethod
    def example(cls, workspace: Any) -> LVFCylinder:
        return cls(r_max_m=0.02, eta=30.0)

    def __init__(self, *, r_max_m: float, eta: float, margin_m: float = 0.0) -> None:
        super().__init__(
            arm=0, other_arm=1, radius_m=r_max_m, zone=Zone.SAFE, eta=eta, margin_m=margin_m,
            name="lvf.cylinder",
        )


@register_constraint("lvf_plane")
class LVFPlane(PlanePoint):
    """``side='min'``: s >= d_min (restricted); ``side='max'``: s <= d_max (safe). A
    ``PlanePoint(arm=0, other_arm=1)`` labelled ``lvf.plane_<side>``."""

    @classmethod
    def example(cls, workspace: Any) -> LVFPlane:
        return cls(side="min", offset_m=-0.008, eta=30.0)

    def __init__(self, *, side: str, offset_m: float, eta: float, margin_m: float = 0.0) -> None:
        if side not in ("min", "max"):
            allowed = "'min' (R2's tooltip beyond offset) or 'max' (before it)"
            raise ConfigError("lvf_plane.side", side, allowed)
        super().__init__(
            arm=0, other_arm=1, offset_m=offset_m, zone=Zone.RESTRICTED if side == "min" else Zone.SAFE,
            eta=eta, margin_m=margin_m, name=f"lvf.plane_{side}",
        )
        self.side = side
