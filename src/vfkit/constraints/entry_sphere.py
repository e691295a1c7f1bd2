"""Entry sphere: the shaft line of arm i stays within d_safe,rcm of its incision point.

Paper Eq. (8): J_{l_z,i -> p} q_dot_i <= eta_rcm (D_safe,rcm - D_rcm), a safe zone on the
squared line-to-point distance ([VFI] Eq. 34).

``EntryPointSpeed`` is vfkit's addition for discrete time: the row above only limits the
shaft's motion toward the sphere's surface, so within one 1 ms step the shaft may slide
along it at any speed, and sliding by u dt at the 2.5 mm sphere raises the distance by a
second-order (u dt)^2 / (2 d) that no first-order row sees (0.25 mm measured with 1.5 rad/s
joints). Limiting the lateral speed of the shaft at the incision to u_max bounds that to
u_max^2 dt^2 / d per step (4 um at 0.1 m/s); the controller's discrete-time correction
removes what still accumulates while sliding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from vfkit.constraints.base import RowConstraint, Zone, register_constraint
from vfkit.constraints.pairs import LinePoint
from vfkit.errors import ConfigError
from vfkit.geometry import normal_basis, python_twin
from vfkit.kernel import KernelRow
from vfkit.layout import GEOM_ROWS, K_ROWS
from vfkit.quat import Array
from vfkit.robots import RobotState
from vfkit.rowtypes import entry_speed

_basis = python_twin(normal_basis)


@register_constraint("entry_sphere")
class EntrySphere(LinePoint):
    """The entry sphere of arm ``arm``: a safe ``LinePoint`` from its shaft line to the
    incision point ``center`` (label ``entry_sphere.R<arm>``, priority 3, no margin by default)."""

    priority = 3

    @classmethod
    def example(cls, workspace: Any) -> EntrySphere:
        return cls(arm=0, center=workspace.entry_points[0], radius_m=0.0025, eta=30.0)

    def __init__(
        self, *, arm: int, center: Array, radius_m: float, eta: float, margin_m: float = 0.0
    ) -> None:
        super().__init__(
            arm=arm, point=center, radius_m=radius_m, zone=Zone.SAFE, eta=eta, margin_m=margin_m,
            priority=3, name=f"entry_sphere.R{arm + 1}",
        )
        self.center = np.asarray(center, dtype=float)


@register_constraint("entry_point_speed")
class EntryPointSpeed(RowConstraint):
    """|u_k . de/dt| <= speed_max for two directions u_k normal to the shaft, where
    e = p x l - m is the shaft line's offset from the incision point p (4 rows)."""

    @classmethod
    def example(cls, workspace: Any) -> EntryPointSpeed:
        return cls(arm=1, center=workspace.entry_points[1], speed_max_m_s=0.1)

    #: the entry sphere's own rank: these rows are what keeps the sphere exact in discrete time
    #: (docs/controller.md), so they give way only where the sphere would
    priority = 3

    def __init__(self, *, arm: int, center: Array, speed_max_m_s: float) -> None:
        if not (math.isfinite(speed_max_m_s) and speed_max_m_s > 0):
            raise ConfigError(f"entry_speed.R{arm + 1}.speed_max_m_s", speed_max_m_s, "a speed > 0 m/s")
        self.name = f"entry_speed.R{arm + 1}"
        self.arm = arm
        self.center = np.asarray(center, dtype=float)
        self._p = tuple(self.center.tolist())
        self.speed_max_m_s = float(speed_max_m_s)
        self._labels = tuple(f"{self.name}.{d}" for d in ("u+", "u-", "v+", "v-"))

    @property
    def labels(self) -> tuple[str, ...]:
        return self._labels

    @property
    def boundaries(self) -> tuple[bool, ...]:
        return (False, False, False, False)

    def directions(self, state: RobotState) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The two unit directions u, v normal to the shaft (u, v, l right-handed;
        ``vfkit.geometry.normal_basis``)."""
        lx, ly, lz = state.geom.l
        return _basis(lx, ly, lz, 0), _basis(lx, ly, lz, 1)

    def fill_rows(
        self, states: Sequence[RobotState], t: float, C: Array, w: Array, v: Array, rate: Array
    ) -> None:
        # u . de = (u x p) . dl - u . dm (row type entry_speed); each direction twice (+1, -1)
        st = states[self.arm]
        g = st.geom
        ga = g[0] + g[1] + g[2] + g[3]
        base = K_ROWS * self.arm
        for k in range(2):
            _, c, _, _ = entry_speed.ROW.evaluate(ga, ga, st.length_m, st.length_m, self._p, k, t)
            for j, sign in enumerate((1.0, -1.0)):
                C[2 * k + j, base : base + GEOM_ROWS] = [sign * x for x in c]
        w[:] = self.speed_max_m_s
        v[:] = 0.0
        rate[:] = 0.0

    def kernel_rows(self) -> list[Any]:
        """Four ``entry_speed`` rows: a rate limit is a row with eta = 0 and D = 0 whose
        bound speed_max is its slack (w = speed_max, v = rate = 0)."""
        p = entry_speed.ROW.pack({"point": self._p}, self.name)
        speed, code = self.speed_max_m_s, entry_speed.ROW.code
        return [
            KernelRow(code, (self.arm,), False, False, False, 0.0, 0.0, 0.0, speed, sign, p, k)
            for k in (0, 1)
            for sign in (1.0, -1.0)
        ]
