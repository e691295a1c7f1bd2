"""Base classes of the linear constraints ``W q_dot <= w`` of the control QP.

A ``RowConstraint`` owns a fixed number of rows over ALL joints of all arms, with stable
labels. ``VFIConstraint`` is the vector-field inequality of REFERENCE.md section 4: a
subclass supplies only the geometry (distance, Jacobian blocks, residual); the base class
turns it into a row for a safe zone (stay inside) or a restricted zone (stay outside).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from enum import Enum

import numpy as np

from vfkit.errors import ConfigError
from vfkit.quat import Array
from vfkit.robots import RobotState

#: arm index -> column slice of q_dot, for two 6-joint arms
ARM_COLUMNS = (slice(0, 6), slice(6, 12))


class Zone(Enum):
    SAFE = "safe"  # D <= D_safe: stay inside
    RESTRICTED = "restricted"  # D >= D_safe: stay outside


class RowConstraint(ABC):
    """A block of rows of ``W q_dot <= w``; row k always means the same thing."""

    name: str

    @property
    @abstractmethod
    def labels(self) -> tuple[str, ...]:
        """One stable label per row."""

    @abstractmethod
    def fill(self, states: Sequence[RobotState], t: float, W: Array, w: Array) -> None:
        """Write this block's rows into W (k x n_total, zeroed by the caller) and w (k,)."""

    def violation(self, states: Sequence[RobotState], t: float) -> float:
        """How far a geometric boundary is crossed (m); 0 for blocks without one (rate limits)."""
        return 0.0


Blocks = tuple[tuple[int, Array], ...]
#: (arm, 9 coefficients c) with J_block = c . [J_t; J_l; J_m] of that arm (RobotState.K[:9])
CoeffBlocks = tuple[tuple[int, tuple[float, ...]], ...]


class CoefficientRows(RowConstraint):
    """Rows given as plain-float coefficients over each arm's K (the controller's fast path).

    ``rows`` returns one (coefficient blocks, w) per row; row k is signs[k] * (c . K).
    """

    #: the constant sign of each row
    signs: tuple[float, ...]

    @abstractmethod
    def rows(self, states: Sequence[RobotState], t: float) -> list[tuple[CoeffBlocks, float]]:
        """The rows of this block."""

    def fill(self, states: Sequence[RobotState], t: float, W: Array, w: Array) -> None:
        for k, (cblocks, wk) in enumerate(self.rows(states, t)):
            w[k] = wk
            for arm, c in cblocks:
                W[k, ARM_COLUMNS[arm]] = self.signs[k] * (np.asarray(c) @ states[arm].K[:9])


class VFIConstraint(RowConstraint):
    """One vector-field inequality row ([VFI] Eqs. 13-14; REFERENCE.md section 4).

    Restricted zone (D >= D_safe):  -J q_dot <= eta (D - D_safe) + zeta_safe
    Safe zone       (D <= D_safe):   J q_dot <= eta (D_safe - D) - zeta_safe
    with zeta_safe = zeta - dD_safe/dt. With ``use_residual=False`` the residual and the
    boundary's own rate are dropped (the Kapoor-style constraint, for the comparison).

    ``bound_m`` is the boundary as a distance in metres (for squared distances
    D_safe = bound_m^2). ``margin_m`` moves the boundary into the allowed region by that
    much, a deliberate allowance for the 1 ms Euler step (REFERENCE.md section 10).
    ``slack`` (units of D per second) is added to w: 1e-9 lets two opposite rows that
    leave a single allowed value stay consistent.
    """

    squared: bool = True

    def __init__(
        self,
        *,
        name: str,
        zone: Zone,
        eta: float,
        bound_m: float,
        use_residual: bool = True,
        margin_m: float = 0.0,
        slack: float = 0.0,
    ) -> None:
        if not (np.isfinite(eta) and eta >= 0):
            raise ConfigError(f"{name}.eta", eta, "a finite gain >= 0 (1/s)")
        if not np.isfinite(bound_m) or (self.squared and bound_m <= 0):
            raise ConfigError(
                f"{name}.bound_m", bound_m, "a finite distance (> 0 m for a squared distance)"
            )
        if not (np.isfinite(margin_m) and margin_m >= 0):
            raise ConfigError(f"{name}.margin_m", margin_m, "a finite margin >= 0 m")
        self.name = name
        self.zone = zone
        self.eta = float(eta)
        self.bound_m = float(bound_m)
        self.use_residual = use_residual
        self.margin_m = float(margin_m)
        self.slack = float(slack)
        self._restricted = zone is Zone.RESTRICTED
        #: feed the previous step's measured linearisation error forward (Controller.step);
        #: on for squared distances, where sliding along the boundary costs D a second-order
        #: (v dt)^2 per step that the first-order row cannot see (REFERENCE.md section 10)
        self.discrete_correction = self.squared and use_residual
        # a boundary that does not move is turned into D_safe once, not every step
        self._static_safe = (
            self.safe_distance(0.0) if type(self).boundary is VFIConstraint.boundary else None
        )

    @property
    def labels(self) -> tuple[str, ...]:
        return (self.name,)

    @abstractmethod
    def coefficients(self, states: Sequence[RobotState], t: float) -> tuple[float, CoeffBlocks, float]:
        """(D, ((arm, c), ...), zeta) at time t; J_block = c . [J_t; J_l; J_m] (the geometry)."""

    def distance(self, states: Sequence[RobotState], t: float) -> tuple[float, Blocks, float]:
        """(D, ((arm, J_block), ...), zeta) at time t."""
        D, cblocks, zeta = self.coefficients(states, t)
        return D, tuple((arm, np.asarray(c) @ states[arm].K[:9]) for arm, c in cblocks), zeta

    @property
    def sign(self) -> float:
        """+1 for a safe zone (J q_dot <= ...), -1 for a restricted zone (-J q_dot <= ...)."""
        return 1.0 if self.zone is Zone.SAFE else -1.0

    def row(self, states: Sequence[RobotState], t: float) -> tuple[CoeffBlocks, float, float, float]:
        """The row as (unsigned coefficient blocks, w, v, rate); the row itself is sign * J.

        v = sign (D - D_safe) is the signed excess over the boundary (<= 0 allowed) and
        rate = sign zeta_safe what the moving primitives add to dv/dt, so that
        dv/dt = sign J q_dot + rate and w = -eta v - rate + slack.
        """
        D, cblocks, zeta = self.coefficients(states, t)
        static = self._static_safe
        D_safe, D_safe_dot = self.safe_distance(t) if static is None else static
        zeta_safe = (zeta - D_safe_dot) if self.use_residual else 0.0
        if self._restricted:
            v = D_safe - D
            return cblocks, self.eta * (D - D_safe) + zeta_safe + self.slack, v, -zeta_safe
        return cblocks, self.eta * (D_safe - D) - zeta_safe + self.slack, D - D_safe, zeta_safe

    def boundary(self, t: float) -> tuple[float, float]:
        """(bound in metres, its rate in m/s) at time t; override for a moving boundary."""
        return self.bound_m, 0.0

    def safe_distance(self, t: float) -> tuple[float, float]:
        """(D_safe, dD_safe/dt), the margin applied on the allowed side."""
        b, b_dot = self.boundary(t)
        b = b + self.margin_m if self.zone is Zone.RESTRICTED else b - self.margin_m
        if self.squared:
            return b * b, 2.0 * b * b_dot
        return b, b_dot

    def violation(self, states: Sequence[RobotState], t: float) -> float:
        """How far the true boundary (no margin) is crossed, in metres (0 when allowed)."""
        D, _, _ = self.coefficients(states, t)
        b, _ = self.boundary(t)
        dist = float(np.sqrt(max(D, 0.0))) if self.squared else D
        return max(0.0, b - dist) if self.zone is Zone.RESTRICTED else max(0.0, dist - b)

    def fill(self, states: Sequence[RobotState], t: float, W: Array, w: Array) -> None:
        cblocks, w[0], _, _ = self.row(states, t)
        row = W[0]
        sign = self.sign
        for arm, c in cblocks:
            row[ARM_COLUMNS[arm]] = sign * (np.asarray(c) @ states[arm].K[:9])
