"""Objective terms: each adds a weighted least-squares term w ||A q_dot + b||^2 to (H, f).

The QP solved is min 1/2 q_dot^T H q_dot + f^T q_dot, so a term adds w A^T A to H and
w A^T b to f (the common factor 2 is dropped from both).
"""

from __future__ import annotations

from abc import ABC
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from vfkit import fixedla as fla
from vfkit.constraints.base import stacked_K
from vfkit.errors import ConfigError
from vfkit.kernel import TERM_POSE, KernelTerm
from vfkit.layout import K_R, K_ROWS, K_T, arm_block
from vfkit.quat import Array
from vfkit.robots import RobotState, dq_from_pose


class Pose(NamedTuple):
    """A desired pose: translation t (m, world frame) and unit quaternion r (w, x, y, z)."""

    t: Array
    r: Array

    @classmethod
    def from_dq(cls, x: Any) -> Pose:
        """From a dqrobotics unit dual quaternion r + eps 1/2 t r."""
        return cls(np.asarray(x.translation().vec3(), dtype=float), np.asarray(x.P().vec4(), dtype=float))

    def to_dq(self) -> Any:
        """As a dqrobotics ``DQ`` (r + eps 1/2 t r)."""
        return dq_from_pose(self.t, self.r)


#: objective term types by name, for ``[[NAME.objectives]]`` specs (docs/toml.md)
OBJECTIVE_TYPES: dict[str, type] = {}


def register_objective(name: str) -> Any:
    """Class decorator: register an objective term type under ``name`` (for TOML specs)."""

    def deco(cls: type) -> type:
        if name in OBJECTIVE_TYPES and OBJECTIVE_TYPES[name] is not cls:
            taken = OBJECTIVE_TYPES[name].__name__
            raise ConfigError("objective type name", name, f"a name not taken (by {taken})")
        cls.type_name = name  # type: ignore[attr-defined]
        OBJECTIVE_TYPES[name] = cls
        return cls

    return deco


class ObjectiveTerm(ABC):
    """A term w ||A q_dot + b||^2. Terms with ``n_rows`` > 0 write sqrt(w) A and sqrt(w) b
    into the controller's stacked least-squares rows (``fill_rows``), so that H = A^T A and
    f = A^T b come from one product each; other terms add into (H, f) directly."""

    weight: float
    n_rows: int = 0
    #: (H, f) never change: the controller adds them once, at set-up
    constant: bool = False

    def kernel_term(self) -> Any:
        """This term as a ``vfkit.kernel.KernelTerm``, or None (computed in Python)."""
        return None

    def init_coefficients(self, C: Array) -> None:
        """Write the constant part of this term's coefficient rows (once, at set-up).

        Rows are over the stacked per-arm K = [J_t; J_l; J_m; J_r] (``layout.K_ROWS`` columns
        per arm): the least-squares rows are A = C blockdiag(K_1, K_2) (see ``Controller``)."""
        return None

    def fill_rows(
        self, C: Array, b: Array, states: Sequence[RobotState], targets: Sequence[Pose], t: float
    ) -> None:
        """Write this step's coefficient rows C (already scaled by sqrt(weight)) and b."""
        raise NotImplementedError

    def add(
        self, H: Array, f: Array, states: Sequence[RobotState], targets: Sequence[Pose], t: float
    ) -> None:
        """Add this term (already weighted) into H and f in place.

        For row terms this is derived from ``init_coefficients``/``fill_rows`` (one
        implementation of each term); other terms override it."""
        if self.n_rows <= 0:
            raise NotImplementedError(f"{type(self).__name__} defines neither add nor fill_rows")

        C = np.zeros((self.n_rows, K_ROWS * len(states)))
        b = np.zeros(self.n_rows)
        self.init_coefficients(C)
        self.fill_rows(C, b, states, targets, t)
        A = fla.matmul(C, stacked_K(states))
        H += fla.gram(A)
        f += fla.vecmat(b, A)


def _floats(v: Array | Sequence[float]) -> list[float]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


@register_objective("pose_tracking")
class PoseTracking(ObjectiveTerm):
    """alpha f_t + (1 - alpha) f_r for one arm (paper Eq. 2), times ``weight``.

    f_t = ||J_t q_dot + eta (t - t_d)||^2, f_r = ||J_r q_dot + eta r_tilde||^2.
    """

    def __init__(self, *, arm: int, weight: float, alpha: float, eta: float) -> None:
        self.arm = arm
        self.weight = float(weight)
        self.alpha = float(alpha)
        self.eta = float(eta)
        wt = self.weight * self.alpha
        wr = self.weight * (1.0 - self.alpha)
        self._sw = np.sqrt([wt, wt, wt, wr, wr, wr, wr])
        self._k_t = float(np.sqrt(wt) * self.eta)
        self._k_r = float(np.sqrt(wr) * self.eta)

    n_rows = 7

    def init_coefficients(self, C: Array) -> None:
        base = arm_block(self.arm).start
        sw = self._sw
        for i in range(3):
            C[i, base + K_T.start + i] = sw[i]  # sqrt(w_t) J_t
        for j in range(4):
            C[3 + j, base + K_R.start + j] = sw[3 + j]  # sqrt(w_r) J_r

    def kernel_term(self) -> Any:
        params = (float(self._sw[0]), float(self._sw[3]), self._k_t, self._k_r)
        return KernelTerm(TERM_POSE, (self.arm,), params)

    def fill_rows(
        self, C: Array, b: Array, states: Sequence[RobotState], targets: Sequence[Pose], t: float
    ) -> None:
        g = states[self.arm].geom
        target = targets[self.arm]
        dx, dy, dz = _floats(target.t)
        r0, r1, r2, r3 = states[self.arm].pose[:4].tolist()
        d0, d1, d2, d3 = _floats(target.r)
        # switching rotation error: r - r_d, or r + r_d when -r_d is the closer of the two
        if r0 * d0 + r1 * d1 + r2 * d2 + r3 * d3 < 0.0:
            d0, d1, d2, d3 = -d0, -d1, -d2, -d3
        kt, kr = self._k_t, self._k_r
        tx, ty, tz = g.t
        b[:] = (
            kt * (tx - dx), kt * (ty - dy), kt * (tz - dz),
            kr * (r0 - d0), kr * (r1 - d1), kr * (r2 - d2), kr * (r3 - d3),
        )


@register_objective("damping")
class Damping(ObjectiveTerm):
    """f_Lambda = ||Lambda q_dot||^2 with Lambda = lam I, times ``weight``, over ``arms``.

    Constant: the controller adds it into H once, not every step. ``joints``: each arm's
    joint count (default 6 each, the VS050), so that arms with other joint counts damp the
    right columns of q_dot.
    """

    constant = True

    def __init__(
        self, *, arms: Sequence[int], weight: float, lam: float, joints: Sequence[int] | None = None
    ) -> None:
        self.weight = float(weight)
        self.lam = float(lam)
        self.arms = tuple(int(a) for a in arms)
        nj = list(joints) if joints is not None else [6] * (max(self.arms, default=0) + 1)
        start = np.concatenate(([0], np.cumsum(nj))).astype(int)
        self.idx = np.concatenate([np.arange(start[a], start[a] + nj[a]) for a in self.arms])

    def add(
        self, H: Array, f: Array, states: Sequence[RobotState], targets: Sequence[Pose], t: float
    ) -> None:
        H[self.idx, self.idx] += self.weight * self.lam * self.lam


@register_objective("joint_tracking")
class JointTracking(ObjectiveTerm):
    """||q_dot + eta (q - q_d)||^2 over all joints, times ``weight`` (joint-space target)."""

    def __init__(self, *, q_target: Array, weight: float, eta: float) -> None:
        self.q_target = np.asarray(q_target, dtype=float)
        self.weight = float(weight)
        self.eta = float(eta)

    def add(
        self, H: Array, f: Array, states: Sequence[RobotState], targets: Sequence[Pose], t: float
    ) -> None:
        q = np.concatenate([s.q for s in states])
        n = q.shape[0]
        H[:n, :n] += self.weight * np.eye(n)
        f[:n] += self.weight * self.eta * (q - self.q_target)
