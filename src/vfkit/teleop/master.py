"""Master devices and the relative-motion mapping to the slaves, in the endoscope frame.

The master frame is the endoscopic camera's point of view (paper footnote on Eqs. 15-16):
x to the right of the image, y up in the image, z out of the screen toward the operator.
A master displacement dp (master frame, m) asks the slave for R_cam dp * motion_scaling
(world frame); rotations are mapped without scaling, conjugated by the camera rotation.

Clutch convention: ``clutch = True`` means the pedal is pressed, the master is decoupled
and moving it does nothing; when the clutch is released the mapping re-anchors (the
master's pose at that instant and the slave's current desired pose become the new
reference), so no jump is commanded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from vfkit import fixedla as fla
from vfkit.errors import ConfigError
from vfkit.quat import Array, conj, from_matrix, haminus4, hamiplus4, qmul, rotation_matrix
from vfkit.teleop.numerics import mapping_update


def _unit(v: Array) -> Array:
    return fla.unit(v)


@dataclass(frozen=True)
class CameraFrame:
    """The endoscope camera: position (m, world) and rotation matrix world <- camera.

    Columns of ``R`` are the camera (= master) x (image right), y (image up) and
    z (toward the viewer) axes in world coordinates.
    """

    position: Array
    R: Array

    @property
    def rotation(self) -> Array:
        """The camera rotation as a unit quaternion (w, x, y, z)."""
        return from_matrix(self.R)


def look_at(*, position: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> CameraFrame:
    """A camera at ``position`` looking at ``target`` with the world ``up`` up in the image."""
    p = np.asarray(position, dtype=float)
    view = _unit(np.asarray(target, dtype=float) - p)
    z = -view
    x = np.cross(view, np.asarray(up, dtype=float))
    if fla.norm(x) < 1e-9:
        raise ConfigError(
            "camera.up", np.asarray(up).tolist(), "a direction not parallel to the view direction"
        )
    x = _unit(x)
    y = np.cross(z, x)
    return CameraFrame(p, np.column_stack((x, y, z)))


def default_camera(suture_site: Array | None = None) -> CameraFrame:
    """The endoscope used in vfkit's simulations.

    It enters from the patient's front (world -y side, between the two instruments, which
    come from -x and +x) 60 mm from the suture site and 40 mm above it, looking down at the
    site: R1 appears on the left of the image, R2 on the right, as in the paper's
    endoscopic view; "up" in the image is world +z projected.
    """
    site = np.zeros(3) if suture_site is None else np.asarray(suture_site, dtype=float)
    return look_at(position=site + np.array([0.0, -0.060, 0.040]), target=site)


@dataclass
class MasterDevice:
    """One master interface: handle position (m) and orientation in the master frame, clutch."""

    position: Array = field(default_factory=lambda: np.zeros(3))
    orientation: Array = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    velocity: Array = field(default_factory=lambda: np.zeros(3))
    clutch: bool = False


class RelativeMapping:
    """Relative master -> slave mapping with motion scaling and clutch re-anchoring.

    t_d = t_anchor + s R_cam (p - p_anchor);  r_d = (q_cam dr q_cam*) r_anchor,
    dr = r_master r_master_anchor*.  One instance per master-slave pair.
    """

    def __init__(
        self,
        *,
        camera: CameraFrame,
        motion_scaling: float,
        slave_position: Array,
        slave_rotation: Array,
        master_position: Array,
        master_orientation: Array,
    ) -> None:
        if not (np.isfinite(motion_scaling) and motion_scaling > 0):
            raise ConfigError("motion_scaling", motion_scaling, "a finite value > 0")
        self.camera = camera
        self.scaling = float(motion_scaling)
        self._qc = camera.rotation
        self._R = camera.R
        self.target_position = np.asarray(slave_position, dtype=float).copy()
        self.target_rotation = np.asarray(slave_rotation, dtype=float).copy()
        self._anchor(master_position, master_orientation)
        self._clutched = False
        #: True on the update that re-anchored (the clutch was just released)
        self.reanchored = False

    def _anchor(self, master_position: Array, master_orientation: Array) -> None:
        self.master_anchor_p = np.asarray(master_position, dtype=float).copy()
        self.master_anchor_r = np.asarray(master_orientation, dtype=float).copy()
        self.slave_anchor_p = self.target_position.copy()
        self.slave_anchor_r = self.target_rotation.copy()
        # r_d = q_c r_m r_ma* q_c* r_sa is linear in r_m: r_d = M r_m (M orthogonal)
        right = qmul(qmul(conj(self.master_anchor_r), conj(self._qc)), self.slave_anchor_r)
        self._M = fla.matmul(hamiplus4(self._qc), haminus4(right))

    @property
    def master_anchor_r(self) -> Array:
        return self._master_anchor_r

    @master_anchor_r.setter
    def master_anchor_r(self, r: Array) -> None:
        self._master_anchor_r = np.asarray(r, dtype=float).copy()
        if hasattr(self, "slave_anchor_r"):
            right = qmul(qmul(conj(self._master_anchor_r), conj(self._qc)), self.slave_anchor_r)
            self._M = fla.matmul(hamiplus4(self._qc), haminus4(right))

    def update(self, master: MasterDevice) -> tuple[Array, Array]:
        """The desired slave pose (position m, world; unit quaternion) for this master state."""
        self.reanchored = False
        if master.clutch:
            self._clutched = True
            return self.target_position, self.target_rotation
        if self._clutched:  # clutch released: re-anchor, no jump
            self._anchor(master.position, master.orientation)
            self._clutched = False
            self.reanchored = True

        p = np.empty(3)
        r = np.empty(4)
        mapping_update(
            self.master_anchor_p, self.slave_anchor_p, self.scaling, self._R, self._M,
            np.asarray(master.position, dtype=float), np.asarray(master.orientation, dtype=float), p, r,
        )
        self.target_position = p
        self.target_rotation = r
        return p, r

    def reanchor_to(self, slave_position: Array, slave_rotation: Array, master: MasterDevice) -> None:
        """Continue from this slave pose (e.g. the target the safety guard holds) with the
        master where it is now: the next update asks for exactly this pose."""
        self.target_position = np.asarray(slave_position, dtype=float).copy()
        self.target_rotation = np.asarray(slave_rotation, dtype=float).copy()
        self._anchor(master.position, master.orientation)

    def master_position_for(self, slave_position: Array) -> Array:
        """The master position that would ask for ``slave_position`` (the mapping's inverse)."""
        d = np.asarray(slave_position, dtype=float) - self.slave_anchor_p
        return self.master_anchor_p + fla.vecmat(d, self._R) / self.scaling

    def master_orientation_for(self, slave_rotation: Array) -> Array:
        """The master orientation that would ask for ``slave_rotation``."""
        r = fla.vecmat(np.asarray(slave_rotation, dtype=float), self._M)
        return r / fla.norm(r)

    def slave_to_master_vector(self, v_world: Array) -> Array:
        """A slave-side displacement (m, world) as the master displacement that commands it."""
        return fla.vecmat(np.asarray(v_world, dtype=float), self._R) / self.scaling


def cross3(a: Array, b: Array) -> Array:
    """a x b for 3-vectors (faster than np.cross for one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def rotation_between(a: Array, b: Array) -> Array:
    """The smallest rotation (unit quaternion) taking unit vector a to unit vector b."""
    a = a / fla.norm(a)
    b = b / fla.norm(b)
    c = fla.dot(a, b)
    axis = cross3(a, b)
    s = fla.norm(axis)
    if s < 1e-12:
        if c > 0:
            return np.array([1.0, 0.0, 0.0, 0.0])
        perp = _unit(np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0]))
        return np.concatenate(([0.0], perp))
    half = 0.5 * math.atan2(s, c)
    sh = math.sin(half) / s
    return np.array([math.cos(half), axis[0] * sh, axis[1] * sh, axis[2] * sh])


__all__ = [
    "CameraFrame",
    "MasterDevice",
    "RelativeMapping",
    "default_camera",
    "look_at",
    "rotation_between",
    "rotation_matrix",
]
