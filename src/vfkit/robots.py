"""DENSO VS050 with a straight instrument, and the per-step kinematic state of one arm.

dqrobotics computes the pose and the pose Jacobian (DQ_SerialManipulatorDH); everything a
constraint or objective needs is derived from them once per step into an immutable
``RobotState`` (docs/vfi.md section 1), as 3-vectors: the pure-quaternion rows of the
dqrobotics formulas without their always-zero real part.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from dqrobotics import DQ, E_, k_
from dqrobotics.robot_modeling import DQ_Kinematics, DQ_SerialManipulatorDH

from vfkit import fixedla as fla
from vfkit.chain import Chain, ChainKinematics
from vfkit.errors import ConfigError, NonFiniteInputError
from vfkit.layout import K_L, K_M, K_R, K_T
from vfkit.quat import Array, haminus4

PI = np.pi

#: Standard DH of the DENSO VS050 (docs/paper.md): rows theta, d, a, alpha, type.
VS050_DH: Array = np.array(
    [
        [0.0, -PI / 2, -PI / 2, 0.0, 0.0, 0.0],
        [0.345, 0.0, 0.0, 0.255, 0.0, 0.070],
        [0.0, 0.250, 0.010, 0.0, 0.0, 0.0],
        [-PI / 2, 0.0, -PI / 2, PI / 2, -PI / 2, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ]
)
VS050_Q_MIN: Array = np.deg2rad([-170.0, -120.0, -120.0, -270.0, -120.0, -360.0])
VS050_Q_MAX: Array = np.deg2rad([170.0, 120.0, 151.0, 270.0, 120.0, 360.0])
#: Joint velocity limit used by the controller (rad/s). Well below the VS050's rated speeds:
#: it keeps the 1 ms Euler step's second-order overshoot far under 0.05 mm (docs/controller.md).
DEFAULT_Q_DOT_MAX: Array = np.full(6, 1.5)



_C4D = np.array([1.0, -1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Instrument:
    """A straight rigid instrument along the flange z axis."""

    length_m: float = 0.25
    diameter_m: float = 0.0035

    def __post_init__(self) -> None:
        if not (np.isfinite(self.length_m) and 0.01 <= self.length_m <= 1.0):
            raise ConfigError("instrument.length_m", self.length_m, "a length from 0.01 to 1.0 m")
        if not (np.isfinite(self.diameter_m) and 0.0 < self.diameter_m <= 0.02):
            raise ConfigError("instrument.diameter_m", self.diameter_m, "0 < diameter <= 0.02 m")


Vec3f = tuple[float, float, float]


class Geom(NamedTuple):
    """The state's points and vectors as plain floats (fast scalar math in Python)."""

    t: Vec3f  # tooltip
    l: Vec3f  # shaft direction
    m: Vec3f  # Plücker moment t x l
    s: Vec3f  # shaft start t - L l


class RobotState(NamedTuple):
    """Kinematics of one arm at one configuration (world frame, SI).

    Jacobians are 3 x n (or 4 x n, 8 x n) with respect to this arm's joints only.
    ``t`` is the tooltip; the shaft runs from ``shaft_start`` (at the flange) to ``t``
    along the unit direction ``l``; ``m = t x l`` is its Plücker moment.
    """

    q: Array
    pose: Array  # vec8 of the unit dual quaternion of the tooltip frame
    J_pose: Array  # 8 x n
    r: Array  # vec4 rotation
    J_r: Array  # 4 x n
    t: Array  # 3, tooltip
    J_t: Array  # 3 x n
    l: Array  # 3, shaft direction (unit), flange -> tip
    J_l: Array  # 3 x n
    m: Array  # 3, Plücker moment t x l
    J_m: Array  # 3 x n
    shaft_start: Array  # 3
    K: Array  # 13 x n stacked [J_t; J_l; J_m; J_r] (J_t, J_l, J_m, J_r are views of it)
    length_m: float  # instrument length: shaft_start = t - length_m l
    geom: Geom  # t, l, m, shaft_start as plain floats (for scalar math)

    @property
    def n(self) -> int:
        return int(self.q.shape[0])

    @property
    def J_shaft_start(self) -> Array:
        """3 x n Jacobian of shaft_start (computed on demand: the controller does not need it)."""
        return self.J_t - self.length_m * self.J_l


def dq_from_pose(position: Array, rotation: Array) -> DQ:
    """Unit dual quaternion r + eps 1/2 t r from a position (m) and a unit quaternion."""
    r = DQ(np.asarray(rotation, dtype=float))
    t = DQ(np.concatenate(([0.0], np.asarray(position, dtype=float))))
    return r + E_ * 0.5 * t * r


@dataclass
class Robot:
    """One arm holding a straight instrument, with its base frame in the world: the VS050's
    standard DH table by default, another ``dh`` table (5 x n: theta, d, a, alpha, type), or
    any serial ``chain`` (``vfkit.chain.Chain``: URDF, modified DH, prismatic joints; it then
    replaces ``dh``). The instrument is mounted along the flange z axis (docs/robots.md)."""

    name: str
    base_position: Array = field(default_factory=lambda: np.zeros(3))
    base_rotation: Array = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    instrument: Instrument = field(default_factory=Instrument)
    dh: Array = field(default_factory=lambda: VS050_DH.copy())
    q_min: Array = field(default_factory=lambda: VS050_Q_MIN.copy())
    q_max: Array = field(default_factory=lambda: VS050_Q_MAX.copy())
    q_dot_max: Array = field(default_factory=lambda: DEFAULT_Q_DOT_MAX.copy())
    chain: Chain | None = None

    def __post_init__(self) -> None:
        self.base_position = np.asarray(self.base_position, dtype=float)
        br = np.asarray(self.base_rotation, dtype=float)
        nrm = fla.norm(br)
        if not np.isfinite(nrm) or abs(nrm - 1.0) > 1e-6:
            raise ConfigError(f"{self.name}.base_rotation", br.tolist(), "a unit quaternion (w, x, y, z)")
        self.base_rotation = br / nrm
        base = dq_from_pose(self.base_position, self.base_rotation)
        self._kin: Any
        if self.chain is not None:
            self._kin = ChainKinematics(self.chain, base, self.instrument.length_m)
            self.n = self.chain.n
            self.dh = np.zeros((5, 0))
        else:
            self._kin = DQ_SerialManipulatorDH(np.asarray(self.dh, dtype=float))
            self._kin.set_reference_frame(base)
            self._kin.set_base_frame(base)
            self._kin.set_effector(1 + E_ * 0.5 * self.instrument.length_m * k_)
            self.n = int(self.dh.shape[1])
        for name in ("q_min", "q_max", "q_dot_max"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (self.n,):
                raise ConfigError(f"{self.name}.{name}", v.tolist(), f"{self.n} values (one per joint)")
            setattr(self, name, v)

    @property
    def prismatic(self) -> Array:
        """Per joint: True where the joint is prismatic (its q in m, q_dot in m/s)."""
        if self.chain is not None:
            return self.chain.prismatic
        return np.asarray(self.dh, dtype=float)[4] != 0.0

    def __getstate__(self) -> dict[str, object]:
        """Pickled without the dqrobotics model (rebuilt on unpickling), so that a
        workspace can go to worker processes (spawn, Ray)."""
        return {k: v for k, v in self.__dict__.items() if k != "_kin"}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self.__post_init__()

    @property
    def kinematics(self) -> Any:
        """The dqrobotics model (base frame and instrument effector set): a
        DQ_SerialManipulatorDH, or for a ``chain`` its ``ChainKinematics`` (fkm, pose_jacobian)."""
        return self._kin

    def state(self, q: Array) -> RobotState:
        """Compute, once, every kinematic quantity of this arm at q."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ConfigError(f"{self.name}.q", q.shape, f"an array of shape ({self.n},)")
        if not np.isfinite(q).all():
            raise NonFiniteInputError(f"{self.name}.q", q.tolist())
        return self.state_unchecked(q)

    def state_unchecked(self, q: Array) -> RobotState:
        """``state`` without input checks, for callers that validated q already.

        dqrobotics' C++ DQ_Kinematics gives the translation and line Jacobians
        (docs/vfi.md section 1); the pure-quaternion rows 1:4 are the 3-vector forms.
        """
        kin = self._kin
        x = kin.fkm(q)
        J = kin.pose_jacobian(q)
        Jt4 = DQ_Kinematics.translation_jacobian(J, x)
        Jl8 = DQ_Kinematics.line_jacobian(J, x, k_)
        x8 = x.vec8()
        w, xq, yq, zq, d0, d1, d2, d3 = x8.tolist()
        # t = 2 D(x) P(x)^*,  l = r k r^*,  m = t x l
        tx = 2.0 * (-d0 * xq + d1 * w - d2 * zq + d3 * yq)
        ty = 2.0 * (-d0 * yq + d1 * zq + d2 * w - d3 * xq)
        tz = 2.0 * (-d0 * zq - d1 * yq + d2 * xq + d3 * w)
        lx = 2.0 * (xq * zq + w * yq)
        ly = 2.0 * (yq * zq - w * xq)
        lz = 1.0 - 2.0 * (xq * xq + yq * yq)
        L = self.instrument.length_m
        K = np.concatenate((Jt4[1:4], Jl8[1:4], Jl8[5:8], J[:4]))  # layout.K_T, K_L, K_M, K_R
        mx, my, mz = ty * lz - tz * ly, tz * lx - tx * lz, tx * ly - ty * lx
        sx, sy, sz = tx - L * lx, ty - L * ly, tz - L * lz
        return RobotState(
            q,
            x8,
            J,
            x8[:4],
            K[K_R],
            np.array((tx, ty, tz)),
            K[K_T],
            np.array((lx, ly, lz)),
            K[K_L],
            np.array((mx, my, mz)),
            K[K_M],
            np.array((sx, sy, sz)),
            K,
            L,
            Geom((tx, ty, tz), (lx, ly, lz), (mx, my, mz), (sx, sy, sz)),
        )

    def angular_velocity_jacobian(self, state: RobotState) -> Array:
        """J_w (3 x n) with omega = J_w q_dot: vec3 of 2 J_r-part of (r_dot r*)."""
        rc = state.r * _C4D
        return (2.0 * fla.matmul(haminus4(rc), state.J_r))[1:]
