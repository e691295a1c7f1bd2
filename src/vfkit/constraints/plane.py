"""A plane with a fixed normal and a moving offset d(t), and the Kapoor-style variant.

The "Why VFI" comparison (paper Section III): the tooltip of one arm is held on the plane
<p, n> = d(t), d(t) = d0 + A sin(2 pi f t). Two opposite rows (signed point-to-plane
distance [VFI] Eq. 59, residual zeta = -d_dot) leave d_dot = -eta_d D. The Kapoor-style
constraint (Kapoor et al., ICRA 2006) has the same geometry and no term for the plane's
velocity (``use_residual=False``), so it lags a moving plane.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.constraints.base import CoeffBlocks, VFIConstraint, Zone, register_constraint
from vfkit.quat import Array
from vfkit.robots import RobotState


@dataclass(frozen=True)
class SinusoidalOffset:
    """d(t) = d0 + amplitude sin(2 pi frequency t) (m, m, Hz)."""

    d0_m: float
    amplitude_m: float = 0.01
    frequency_hz: float = 0.1

    def __call__(self, t: float) -> tuple[float, float]:
        w = 2.0 * math.pi * self.frequency_hz
        return (
            self.d0_m + self.amplitude_m * math.sin(w * t),
            self.amplitude_m * w * math.cos(w * t),
        )


@register_constraint("moving_plane")
class MovingPlaneSide(VFIConstraint):
    """One side of the moving plane: ``side='above'`` keeps D >= 0, ``'below'`` D <= 0."""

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
            from vfkit.errors import ConfigError

            raise ConfigError("moving_plane.side", side, "'above' (keep D >= 0) or 'below' (D <= 0)")
        if not callable(offset):
            from vfkit.errors import ConfigError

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
        tx, ty, tz = states[self.arm].geom.t
        nx, ny, nz = self._coeffs[0:3]
        d, d_dot = self.offset(t)
        return tx * nx + ty * ny + tz * nz - d, ((self.arm, self._coeffs),), -d_dot

    def kernel_geometry(self) -> tuple[int, tuple[int, ...], tuple[float, ...], int] | None:
        from vfkit.kernel import OP_TOOLTIP_TO_PLANE

        o = self.offset
        if type(o) is not SinusoidalOffset:
            return None
        params = (*self._coeffs[0:3], o.d0_m, o.amplitude_m, o.frequency_hz)
        return OP_TOOLTIP_TO_PLANE, (self.arm,), params, 0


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
class TooltipPlane(VFIConstraint):
    """A fixed plane for one arm's tooltip: ``side='above'`` keeps ⟨t, n⟩ ≥ offset (a
    keep-out floor or wall, restricted zone), ``'below'`` keeps ⟨t, n⟩ ≤ offset (safe zone).
    The signed point-to-plane distance of docs/vfi.md section 2 ([VFI] Eq. 59)."""

    @classmethod
    def example(cls, workspace: Any) -> TooltipPlane:
        return cls(arm=1, normal=np.array([0.0, 0.3, 1.0]), offset_m=-0.05, side="above", eta=10.0)

    squared = False

    def __init__(
        self, *, arm: int, normal: Array, offset_m: float, side: str = "above", eta: float = 10.0,
        margin_m: float = 1e-5, name: str | None = None,
    ) -> None:
        from vfkit.errors import ConfigError

        if side not in ("above", "below"):
            raise ConfigError("side", side, "'above' (keep <t, n> >= offset) or 'below'")
        n = np.asarray(normal, dtype=float)
        nn = fla.norm(n) if n.shape == (3,) else 0.0
        if not (math.isfinite(nn) and nn > 1e-9):
            raise ConfigError("normal", np.asarray(normal).tolist(), "a finite nonzero 3-vector")
        if not math.isfinite(offset_m):
            raise ConfigError("offset_m", offset_m, "a finite offset (m)")
        super().__init__(
            name=name or f"plane.R{arm + 1}.{side}",
            zone=Zone.RESTRICTED if side == "above" else Zone.SAFE,
            eta=eta, bound_m=0.0, margin_m=margin_m,
        )
        self.normal = n / nn
        self.offset_m = float(offset_m)
        self.arm = arm
        self._coeffs = (*self.normal.tolist(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def coefficients(self, states: Sequence[RobotState], t: float) -> tuple[float, CoeffBlocks, float]:
        tx, ty, tz = states[self.arm].geom.t
        nx, ny, nz = self._coeffs[0:3]
        return tx * nx + ty * ny + tz * nz - self.offset_m, ((self.arm, self._coeffs),), 0.0

    def kernel_geometry(self) -> tuple[int, tuple[int, ...], tuple[float, ...], int]:
        from vfkit.kernel import OP_TOOLTIP_TO_PLANE

        return OP_TOOLTIP_TO_PLANE, (self.arm,), (*self._coeffs[0:3], self.offset_m, 0.0, 0.0), 0
