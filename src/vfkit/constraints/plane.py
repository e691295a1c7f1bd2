"""A plane with a fixed normal and a moving offset d(t), and the Kapoor-style variant.

The "Why VFI" comparison (paper Section III): the tooltip of one arm is held on the plane
<p, n> = d(t), d(t) = d0 + A sin(2 pi f t). Two opposite rows (signed point-to-plane
distance [VFI] Eq. 59, residual zeta = -d_dot) leave d_dot = -eta_d D. The Kapoor-style
constraint (Kapoor et al., ICRA 2006) has the same geometry and no term for the plane's
velocity (``use_residual=False``), so it lags a moving plane.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.constraints.base import (
    CoeffBlocks,
    CompiledConstraint,
    KernelSpec,
    VFIConstraint,
    Zone,
    register_constraint,
)
from vfkit.constraints.pairs import PointPlane
from vfkit.errors import ConfigError
from vfkit.geometry import plane_offset, python_twin
from vfkit.quat import Array
from vfkit.robots import RobotState
from vfkit.rowtypes import point_plane

_plane_offset = python_twin(plane_offset)


@dataclass(frozen=True)
class SinusoidalOffset:
    """d(t) = d0 + amplitude sin(2 pi frequency t) (m, m, Hz)."""

    d0_m: float
    amplitude_m: float = 0.01
    frequency_hz: float = 0.1

    def __call__(self, t: float) -> tuple[float, float]:
        """(d(t), d_dot(t)) (``vfkit.geometry.plane_offset`` without a drift)."""
        return _plane_offset(self.d0_m, self.amplitude_m, self.frequency_hz, 0.0, t)  # type: ignore[no-any-return]


@register_constraint("moving_plane")
class MovingPlaneSide(CompiledConstraint):
    """One side of the moving plane: ``side='above'`` keeps D >= 0, ``'below'`` D <= 0.
    With a ``SinusoidalOffset`` it is the row type ``point_plane``; any other callable
    offset runs in Python."""

    @classmethod
    def example(cls, workspace: Any) -> MovingPlaneSide:
        off = SinusoidalOffset(d0_m=0.01)
        return cls(arm=1, normal=np.array([0.2, 0.1, 1.0]), offset=off, side="below", eta=30.0)

    squared = False

    def __init__(
        self,
        *,
        arm: int,
        normal: Array,
        offset: SinusoidalOffset,
        side: str,
        eta: float,
        use_residual: bool = True,
        slack: float = 1e-9,
    ) -> None:
        if side not in ("above", "below"):
            raise ConfigError("moving_plane.side", side, "'above' (keep D >= 0) or 'below' (D <= 0)")
        if not callable(offset):
            raise ConfigError(
                "moving_plane.offset", offset,
                "a SinusoidalOffset (Python only; in TOML use point_plane with motion)",
            )
        method = "vfi" if use_residual else "kapoor"
        super().__init__(
            name=f"plane_{method}.{side}",
            zone=Zone.RESTRICTED if side == "above" else Zone.SAFE,
            eta=eta,
            bound_m=0.0,
            use_residual=use_residual,
            slack=slack,
        )
        n = np.asarray(normal, dtype=float)
        self.normal = fla.unit(n)
        self._coeffs = (*self.normal.tolist(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.offset = offset
        self.arm = arm

    def coefficients(self, states: Sequence[RobotState], t: float) -> tuple[float, CoeffBlocks, float]:
        """Signed point-to-plane distance ([VFI] Eq. 59): J = n^T J_t, zeta = -d_dot."""
        if type(self.offset) is SinusoidalOffset:
            return super().coefficients(states, t)
        tx, ty, tz = states[self.arm].geom.t
        nx, ny, nz = self._coeffs[0:3]
        d, d_dot = self.offset(t)
        return tx * nx + ty * ny + tz * nz - d, ((self.arm, self._coeffs),), -d_dot

    def kernel_spec(self) -> KernelSpec | None:
        o = self.offset
        if type(o) is not SinusoidalOffset:
            return None
        return KernelSpec(
            point_plane.ROW, (self.arm,),
            {"normal": self._coeffs[0:3], "d0": o.d0_m, "amplitude": o.amplitude_m,
             "frequency": o.frequency_hz, "d_rate": 0.0},
        )


def moving_plane(
    *, arm: int, normal: Array, offset: SinusoidalOffset, eta: float, use_residual: bool = True
) -> list[VFIConstraint]:
    """Both rows that hold the tooltip on the moving plane."""
    return [
        MovingPlaneSide(
            arm=arm, normal=normal, offset=offset, side=side, eta=eta, use_residual=use_residual
        )
        for side in ("above", "below")
    ]


@register_constraint("tooltip_plane")
class TooltipPlane(PointPlane):
    """A fixed plane for one arm's tooltip: ``side='above'`` keeps ⟨t, n⟩ ≥ offset (a
    keep-out floor or wall, restricted zone), ``'below'`` keeps ⟨t, n⟩ ≤ offset (safe zone).
    The signed point-to-plane distance of docs/vfi.md section 2 ([VFI] Eq. 59): a fixed
    ``PointPlane`` labelled ``plane.R<arm>.<side>``."""

    @classmethod
    def example(cls, workspace: Any) -> TooltipPlane:
        return cls(arm=1, normal=np.array([0.0, 0.3, 1.0]), offset_m=-0.05, side="above", eta=10.0)

    def __init__(
        self, *, arm: int, normal: Array, offset_m: float, side: str = "above", eta: float = 10.0,
        margin_m: float = 1e-5, name: str | None = None,
    ) -> None:
        if side not in ("above", "below"):
            raise ConfigError("side", side, "'above' (keep <t, n> >= offset) or 'below'")
        super().__init__(
            arm=arm, normal=normal, offset_m=offset_m, zone=Zone.RESTRICTED if side == "above" else Zone.SAFE,
            eta=eta, margin_m=margin_m, name=name or f"plane.R{arm + 1}.{side}",
        )
