"""Objective terms: each adds a weighted least-squares term w ||A q_dot + b||^2 to (H, f).

The QP solved is min 1/2 q_dot^T H q_dot + f^T q_dot, so a term adds w A^T A to H and
w A^T b to f (the common factor 2 is dropped from both).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from vfkit.quat import Array
from vfkit.robots import RobotState


class Pose(NamedTuple):
    """A desired pose: translation t (m, world frame) and unit quaternion r (w, x, y, z)."""

    t: Array
    r: Array


class ObjectiveTerm(ABC):
    weight: float

    @abstractmethod
    def add(
        self, H: Array, f: Array, states: Sequence[RobotState], targets: Sequence[Pose], t: float
    ) -> None:
        """Add this term (already weighted) into H and f in place."""


def switching_rotation_error(r: Array, r_d: Array) -> Array:
    """r - r_d or r + r_d, whichever is smaller (r and -r_d are the same rotation)."""
    return r - r_d if float(r @ r_d) >= 0.0 else r + r_d


class PoseTracking(ObjectiveTerm):
    """alpha f_t + (1 - alpha) f_r for one arm (paper Eq. 2), times ``weight``.

    f_t = ||J_t q_dot + eta (t - t_d)||^2, f_r = ||J_r q_dot + eta r_tilde||^2.
    """

    def __init__(self, *, arm: int, weight: float, alpha: float, eta: float) -> None:
        self.arm = arm
        self.weight = float(weight)
        self.alpha = float(alpha)
        self.eta = float(eta)
        self.cols = slice(6 * arm, 6 * arm + 6)

    def add(
        self, H: Array, f: Array, states: Sequence[RobotState], targets: Sequence[Pose], t: float
    ) -> None:
        s = states[self.arm]
        target = targets[self.arm]
        wt = self.weight * self.alpha
        wr = self.weight * (1.0 - self.alpha)
        et = self.eta * (s.t - target.t)
        er = self.eta * switching_rotation_error(s.r, target.r)
        Jt, Jr = s.J_t, s.J_r
        H[self.cols, self.cols] += wt * (Jt.T @ Jt) + wr * (Jr.T @ Jr)
        f[self.cols] += wt * (et @ Jt) + wr * (er @ Jr)


class Damping(ObjectiveTerm):
    """f_Lambda = ||Lambda q_dot||^2 with Lambda = lam I, times ``weight``, over ``arms``."""

    def __init__(self, *, arms: Sequence[int], weight: float, lam: float) -> None:
        self.weight = float(weight)
        self.lam = float(lam)
        self.idx = np.concatenate([np.arange(6 * a, 6 * a + 6) for a in arms])

    def add(
        self, H: Array, f: Array, states: Sequence[RobotState], targets: Sequence[Pose], t: float
    ) -> None:
        H[self.idx, self.idx] += self.weight * self.lam * self.lam
