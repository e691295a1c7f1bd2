"""Joint position limits at velocity level (Cheng 1994) and joint velocity limits.

They enter the QP as simple bounds lb <= q_dot <= ub (daqp handles them without rows):
ub = min(q_dot_max, eta_jl (q_max - q)), lb = max(-q_dot_max, -eta_jl (q - q_min)).
With eta_jl dt <= 1 the Euler step q + dt q_dot can never cross a position limit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vfkit.errors import ConfigError
from vfkit.quat import Array
from vfkit.robots import Robot


class JointLimits:
    def __init__(
        self, robots: Sequence[Robot], *, eta: float = 10.0, q_dot_max: float | None = None
    ) -> None:
        """``q_dot_max`` (rad/s, every revolute joint) overrides the robots' own velocity
        limits; prismatic joints keep theirs (m/s)."""
        if not (np.isfinite(eta) and eta > 0):
            raise ConfigError("joint_limits.eta", eta, "a finite gain > 0 (1/s)")
        if q_dot_max is not None and not (np.isfinite(q_dot_max) and q_dot_max > 0):
            raise ConfigError("joint_limits.q_dot_max", q_dot_max, "a finite speed > 0 rad/s")
        self.eta = float(eta)
        self.q_min = np.concatenate([r.q_min for r in robots])
        self.q_max = np.concatenate([r.q_max for r in robots])
        self.q_dot_max = np.concatenate([r.q_dot_max for r in robots])
        if q_dot_max is not None:  # rad/s: the revolute joints (a prismatic one keeps its m/s)
            prismatic = np.concatenate([r.prismatic for r in robots])
            self.q_dot_max = np.where(prismatic, self.q_dot_max, float(q_dot_max))
        self.labels = tuple(
            f"joint.{r.name}.q{j + 1}" for r in robots for j in range(r.n)
        )

    def bounds(self, q: Array) -> tuple[Array, Array]:
        vmax = self.q_dot_max
        ub = np.minimum(vmax, self.eta * (self.q_max - q))
        lb = np.maximum(-vmax, -self.eta * (q - self.q_min))
        # beyond a limit both bounds point back inside; keep lb <= ub and within |v| <= vmax
        ub = np.maximum(ub, -vmax)
        lb = np.minimum(lb, vmax)
        return lb, ub

    def violation(self, q: Array) -> float:
        """Largest excursion beyond a position limit (rad), 0 when inside."""
        return float(max(0.0, np.max(q - self.q_max), np.max(self.q_min - q)))
