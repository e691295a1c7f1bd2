"""The infant-thorax workspace as a MuJoCo model, and instrument-anatomy distance queries.

The MJCF is generated in code from a ``vfkit.workspace.Workspace``:

- each arm is a chain of bodies built from the SAME kinematics the controller uses. A DH arm
  (``Robot.dh``, the VS050's by default, all joints revolute): body i sits at frame i-1, its
  hinge turns about that frame's z axis, and the fixed part Rz(theta_i) Tz(d_i) Tx(a_i)
  Rx(alpha_i) places the next body. A ``Robot.chain`` arm (URDF, modified DH, prismatic
  joints; a DH table with prismatic rows goes this way as ``Chain.from_dh``): body j sits at
  joint j's fixed origin, with a hinge about or a slide along the joint's axis, and the
  flange body at the chain's ``end``. Either way the instrument is a capsule along the
  flange z axis with a ``R*_tip`` site at the instrument length, so the site is
  ``Robot.state(q).t``;
- the thorax is either parametric (an ellipsoidal cavity wall tiled with thin boxes, ribs as
  capsule chains outside it, holes in the wall at the two entry points, which lie in
  intercostal spaces) or a user's anatomy mesh (STL or OBJ), drawn as given and split into
  small convex patches for distance queries (MuJoCo collides meshes by their convex hull, so a
  whole cavity mesh would be "inside" everywhere);
- the entry spheres are visual only.

All geoms have contype = conaffinity = 0: the model is kinematic (no contacts are generated
by mj_forward); distances come from ``mujoco.mj_geomDistance`` on the anatomy geoms near each
instrument (bounding-sphere broad phase in numpy, exact branch and bound after it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from vfkit.anatomy import load_mesh
from vfkit.chain import Chain, dq_mul, dq_rotation, dq_translation
from vfkit.errors import ConfigError, KinematicsError
from vfkit.quat import Array, axis_angle, conj, from_matrix, qmul, rotation_matrix
from vfkit.workspace import Workspace

ARM_NAMES = ("R1", "R2")
ARM_RGBA = ("0.55 0.62 0.75 1", "0.75 0.62 0.55 1")
SHAFT_RGBA = "0.85 0.85 0.88 1"
WALL_RGBA = "0.90 0.55 0.55 0.12"
RIB_RGBA = "0.95 0.92 0.82 1"
MESH_RGBA = "0.90 0.60 0.60 0.45"
ENTRY_RGBA = "0.2 0.8 0.3 0.45"
#: geom groups (MuJoCo visual groups 0..5)
GROUP_ROBOT, GROUP_ANATOMY, GROUP_ENTRY, GROUP_COLLISION_ONLY = 0, 1, 2, 3

_EX, _EZ = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])


def _f(v: Array | list[float] | tuple[float, ...]) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.asarray(v, dtype=float).ravel())


def _unit(v: Array) -> Array:
    return np.asarray(v, dtype=float) / float(np.linalg.norm(v))


def _quat_z_to(n: Array, x_hint: Array) -> Array:
    """Unit quaternion (w, x, y, z) of a frame with z along n and x near x_hint."""
    z = _unit(n)
    x = np.asarray(x_hint, dtype=float) - (np.asarray(x_hint, dtype=float) @ z) * z
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    x = _unit(x)
    return from_matrix(np.column_stack((x, np.cross(z, x), z)))


# ---------------------------------------------------------------------------------------
# robots
# ---------------------------------------------------------------------------------------
def _arm_xml(ws: Workspace, i: int, *, link_radius_m: float) -> str:
    """One arm's bodies: from its ``chain`` when it has one, else from its DH rows (all
    revolute: the DH path below; with prismatic rows: as ``Chain.from_dh`` of them)."""
    robot = ws.robots[i]
    name = ARM_NAMES[i]
    if robot.chain is not None:
        return _chain_arm_xml(ws, i, robot.chain, link_radius_m=link_radius_m)
    dh = np.asarray(robot.dh, dtype=float)
    if dh.ndim != 2 or dh.shape[0] != 5 or not np.all((dh[4] == 0) | (dh[4] == 1)):
        raise ConfigError(
            f"{name}.dh", dh.tolist(), "standard DH rows (theta, d, a, alpha, type 0 revolute / 1 prismatic)"
        )
    if np.any(dh[4] == 1):
        return _chain_arm_xml(ws, i, Chain.from_dh(dh, source=f"{name}.dh"), link_radius_m=link_radius_m)
    return _dh_arm_xml(ws, i, dh, link_radius_m=link_radius_m)


def _dh_arm_xml(ws: Workspace, i: int, dh: Array, *, link_radius_m: float) -> str:
    """A revolute standard-DH arm: body j at DH frame j-1, its hinge about that frame's z."""
    robot = ws.robots[i]
    name = ARM_NAMES[i]
    L = robot.instrument.length_m
    r_shaft = 0.5 * robot.instrument.diameter_m
    lines = [
        f'<body name="{name}_base" pos="{_f(robot.base_position)}" quat="{_f(robot.base_rotation)}">',
        f'<geom name="{name}_pedestal" type="cylinder" size="{1.6 * link_radius_m:.6g} 0.02" '
        f'pos="0 0 0.02" rgba="0.3 0.3 0.33 1" group="{GROUP_ROBOT}"/>',
    ]
    depth = 1
    prev_pos, prev_quat = "0 0 0", "1 0 0 0"
    for j in range(robot.n):
        theta, d, a, alpha = dh[0, j], dh[1, j], dh[2, j], dh[3, j]
        lo, hi = robot.q_min[j], robot.q_max[j]
        lines.append(f'<body name="{name}_link{j + 1}" pos="{prev_pos}" quat="{prev_quat}">')
        lines.append(
            f'<joint name="{name}_q{j + 1}" type="hinge" axis="0 0 1" range="{lo:.17g} {hi:.17g}"/>'
        )
        # visual link from this joint to the next frame's origin (via the z offset d)
        elbow = np.array([0.0, 0.0, d])
        nxt = np.array([a * np.cos(theta), a * np.sin(theta), d])
        rad = link_radius_m * (0.8 if j >= 3 else 1.0)
        if abs(d) > 1e-9:
            lines.append(
                f'<geom type="capsule" fromto="0 0 0 {_f(elbow)}" size="{rad:.6g}" '
                f'rgba="{ARM_RGBA[i]}" group="{GROUP_ROBOT}"/>'
            )
        if abs(a) > 1e-9:
            lines.append(
                f'<geom type="capsule" fromto="{_f(elbow)} {_f(nxt)}" size="{rad:.6g}" '
                f'rgba="{ARM_RGBA[i]}" group="{GROUP_ROBOT}"/>'
            )
        if abs(d) <= 1e-9 and abs(a) <= 1e-9:
            lines.append(
                f'<geom type="sphere" size="{rad:.6g}" rgba="{ARM_RGBA[i]}" group="{GROUP_ROBOT}"/>'
            )
        q_fixed = qmul(axis_angle(_EZ, theta), axis_angle(_EX, alpha))
        prev_pos, prev_quat = _f(nxt), _f(q_fixed)
        depth += 1
    # flange frame = DH frame n; the instrument runs along its z axis
    lines.append(f'<body name="{name}_flange" pos="{prev_pos}" quat="{prev_quat}">')
    lines.append(
        f'<geom name="{name}_shaft" type="capsule" fromto="0 0 0 0 0 {L:.17g}" size="{r_shaft:.6g}" '
        f'rgba="{SHAFT_RGBA}" group="{GROUP_ROBOT}"/>'
    )
    lines.append(
        f'<geom type="cylinder" size="{0.6 * link_radius_m:.6g} 0.015" pos="0 0 -0.005" '
        f'rgba="0.25 0.25 0.3 1" group="{GROUP_ROBOT}"/>'
    )
    lines.append(f'<site name="{name}_tip" pos="0 0 {L:.17g}" size="{r_shaft:.6g}" rgba="1 0.3 0.1 1"/>')
    lines.append("</body>")
    lines.extend(["</body>"] * depth)
    return "\n".join(lines)


def _origin_pos_quat(x: Array | tuple[float, ...]) -> tuple[Array, Array]:
    """(translation, rotation quaternion w x y z) of a unit dual quaternion (vec8):
    r = x[:4], t = 2 D(x) r^* (its vector part)."""
    x = np.asarray(x, dtype=float)
    r = x[:4]
    t = 2.0 * qmul(x[4:], conj(r))[1:]
    return t, r


def _limits_attr(lo: float, hi: float) -> str:
    """A joint's ``range`` attribute, or none for unbounded or empty limits."""
    if np.isfinite(lo) and np.isfinite(hi) and lo < hi:
        return f' range="{lo:.17g} {hi:.17g}"'
    return ""


def _sample_q(chain: Chain, lo: Array, hi: Array, count: int = 4) -> list[Array]:
    """Configurations that probe a chain's geometry: the middle of its limits and ``count``
    seeded draws inside them (unbounded joints: one turn, or 0.1 m, either way)."""
    pris = chain.prismatic
    span = np.where(pris, 0.1, np.pi)
    lo = np.where(np.isfinite(lo), lo, -span)
    hi = np.where(np.isfinite(hi) & (hi > lo), hi, lo + 2 * span)
    rng = np.random.default_rng(0)
    return [0.5 * (lo + hi)] + [rng.uniform(lo, hi) for _ in range(count)]


def _dq_inverse(x: Array) -> Array:
    """The inverse of a unit dual quaternion (vec8): both parts conjugated."""
    return np.concatenate((conj(x[:4]), conj(x[4:])))


def _instrument_splits(chain: Chain, *, q_min: Array, q_max: Array) -> dict[int, tuple[float, float]]:
    """The links on the instrument's line: link k (k = 0: base -> joint 1, k: joint k ->
    joint k + 1, n: joint n -> flange) -> (s, u), where the flange is at the fraction ``s``
    of the link (from its start) and ``u`` = +1 when the tooltip lies toward the link's end
    (-1 toward its start), the same in every configuration probed. The part of such a link in
    front of the flange is the instrument (a roll joint's offset back along the tool, an
    insertion stage through the dVRK PSM's remote centre) and is drawn as the shaft; the part
    behind the flange is the robot's, outside the patient, and is drawn as a link."""
    found: dict[int, tuple[float, float]] | None = None
    for q in _sample_q(chain, np.asarray(q_min, dtype=float), np.asarray(q_max, dtype=float)):
        frames = [np.array([1.0, 0, 0, 0, 0, 0, 0, 0])]
        for j, joint in enumerate(chain.joints):
            ax = np.asarray(joint.axis, dtype=float)
            motion = dq_translation(ax * q[j]) if joint.prismatic else dq_rotation(ax, float(q[j]))
            frames.append(dq_mul(dq_mul(frames[-1], np.asarray(joint.origin)), motion))
        flange = dq_mul(frames[-1], np.asarray(chain.end))
        here: dict[int, tuple[float, float]] = {}
        for k in range(chain.n + 1):
            to = _origin_pos_quat(chain.joints[k].origin if k < chain.n else chain.end)[0]
            length = float(np.linalg.norm(to))
            if length < 1e-9:
                continue
            f, r = _origin_pos_quat(dq_mul(_dq_inverse(frames[k]), flange))  # the flange in body k
            z = rotation_matrix(r)[:, 2]
            off = [(p - f) - ((p - f) @ z) * z for p in (np.zeros(3), to)]
            if max(float(np.linalg.norm(o)) for o in off) < 1e-6:
                here[k] = (float(f @ to) / length**2, float(np.sign(z @ to)))
        if found is None:
            found = here
        else:
            found = {k: v for k, v in found.items() if k in here and np.allclose(here[k], v, atol=1e-9)}
    return found or {}


class _ChainLinks:
    """The link geoms of a chain arm's bodies (``_chain_arm_xml``): link k runs from body k's
    origin to the next joint's (k = 0: the base's to joint 1's; k = n: joint n's to the
    flange), as a tapered capsule, an insertion stage's thin rod, or, in front of the flange
    on the instrument's line, the instrument itself (``_instrument_splits``)."""

    def __init__(self, chain: Chain, *, name: str, rgba: str, r_shaft: float, link_radius_m: float,
                 splits: dict[int, tuple[float, float]]) -> None:
        self.chain, self.name, self.rgba, self.r_shaft = chain, name, rgba, r_shaft
        self.link_radius_m, self.splits = link_radius_m, splits
        self.poses = [_origin_pos_quat(j.origin) for j in chain.joints]

    def axis_in_parent(self, j: int) -> Array:
        """Joint j's axis in its parent body (j - 1's, or the base's)."""
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, self.poses[j][1])
        return R.reshape(3, 3) @ np.asarray(self.chain.joints[j].axis, dtype=float)

    def on_insertion(self, k: int, to: Array) -> bool:
        """Link k (in body k) lies along a prismatic joint's axis line: joint k's own (it
        carries the link along it) or joint k + 1's (the link leads to it)."""
        u, joints = _unit(to), self.chain.joints
        if k >= 1 and joints[k - 1].prismatic:
            if abs(abs(u @ np.asarray(joints[k - 1].axis, dtype=float)) - 1.0) < 1e-9:
                return True
        if k >= self.chain.n or not joints[k].prismatic:
            return False
        return bool(abs(abs(u @ self.axis_in_parent(k)) - 1.0) < 1e-9)

    def radius(self, k: int, length: float) -> float:
        """Link k's radius: tapering from the base, at most half its length, at least 1.5 shafts."""
        taper = self.link_radius_m * (1.0 - 0.6 * k / self.chain.n)
        return max(min(taper, 0.5 * length), min(taper, 1.5 * self.r_shaft))

    def capsule(self, k: int, a: Array, b: Array, size: float, color: str, part: str = "") -> str:
        return (f'<geom name="{self.name}_link{k}{part}_geom" type="capsule" fromto="{_f(a)} {_f(b)}" '
                f'size="{size:.6g}" rgba="{color}" group="{GROUP_ROBOT}"/>')

    def robot_part(self, k: int, a: Array, b: Array) -> list[str]:
        """Link k from a to b (body k), outside the patient: an insertion stage's rod or a link."""
        length = float(np.linalg.norm(b - a))
        if length <= 1e-9:
            return []
        if self.on_insertion(k, b - a):
            return [self.capsule(k, a, b, 1.5 * self.r_shaft, SHAFT_RGBA)]
        return [self.capsule(k, a, b, self.radius(k, length), self.rgba)]

    def link(self, k: int, to: Array) -> list[str]:
        """The geoms of link k, from body k's origin to ``to``."""
        if float(np.linalg.norm(to)) <= 1e-9:
            if k == 0:
                return []
            # nothing drawn, but a moving body needs a mass (the model is kinematic only)
            return ['<inertial pos="0 0 0" mass="1e-3" diaginertia="1e-9 1e-9 1e-9"/>']
        if k not in self.splits:
            return self.robot_part(k, np.zeros(3), to)
        s_f, u = self.splits[k]
        at = float(np.clip(s_f, 0.0, 1.0)) * to  # the flange's point on the link
        front, back = (to, np.zeros(3)) if u > 0 else (np.zeros(3), to)
        out = self.robot_part(k, back, at)
        if np.linalg.norm(front - at) > 1e-9:  # in front of the flange: the instrument
            out.append(self.capsule(k, at, front, self.r_shaft, SHAFT_RGBA, "_instrument" if out else ""))
        return out


def _chain_arm_xml(ws: Workspace, i: int, chain: Chain, *, link_radius_m: float) -> str:
    """A serial chain arm (``vfkit.chain.Chain``): body j at joint j's origin in body j-1 (the
    base for j = 1), a hinge about (revolute) or slide along (prismatic) the joint's axis, a
    capsule from each joint's origin to the next's (the base's to the first joint's in the
    base body), then the flange body at ``chain.end`` holding the instrument along its z axis,
    exactly as the DH path mounts it.

    Link radii taper from ``link_radius_m`` at the base to 0.4 of it at the flange, and a
    link is never thicker than half its length (but at least 1.5 shaft radii), so that short
    wrist offsets stay small; zero-length links (coincident joint origins, as a URDF's
    shoulder and wrist often have) draw nothing, their neighbours' capsule caps cover them.
    The base stands on a pedestal unless the first joint sits at the base frame itself (the
    dVRK PSM's base frame is its remote centre of motion, in the patient's port).
    A prismatic joint also draws its travel (q_min to q_max along the axis) as a thin rail
    in the parent body, and a link lying along a prismatic joint's axis line (the link the
    joint carries along it, or the one leading to it) is an insertion stage's instrument: it
    is drawn as thin as the shaft (1.5 shaft radii). A link on the instrument's own line
    (``_instrument_splits``: a roll joint's offset back along the tool, an insertion stage
    reaching through the port) is the instrument in front of the flange, drawn as the shaft
    itself, and a link only behind it. The dVRK PSM, whose chain is its instrument's line
    through a virtual remote centre, is thus drawn as its insertion rail and rod outside the
    patient and its 3.5 mm instrument inside, not as a fat link through the port (a test
    checks that nothing thicker than the instrument of any example arm reaches into the thorax).
    """
    robot = ws.robots[i]
    name = ARM_NAMES[i]
    n = chain.n
    if robot.n != n:
        raise ConfigError(f"{name}.chain", n, f"{robot.n} joints, as the robot has")
    L = robot.instrument.length_m
    r_shaft = 0.5 * robot.instrument.diameter_m
    d = _ChainLinks(chain, name=name, rgba=ARM_RGBA[i], r_shaft=r_shaft, link_radius_m=link_radius_m,
                    splits=_instrument_splits(chain, q_min=robot.q_min, q_max=robot.q_max))
    poses, radius, axis_in_parent, link = d.poses, d.radius, d.axis_in_parent, d.link
    end_pos, end_quat = _origin_pos_quat(chain.end)

    lines = [f'<body name="{name}_base" pos="{_f(robot.base_position)}" quat="{_f(robot.base_rotation)}">']
    if np.linalg.norm(poses[0][0]) > 1e-9:  # a base frame at the first joint (the PSM's RCM) has none
        lines.append(
            f'<geom name="{name}_pedestal" type="cylinder" size="{1.6 * radius(0, np.inf):.6g} 0.02" '
            f'pos="0 0 0.02" rgba="0.3 0.3 0.33 1" group="{GROUP_ROBOT}"/>'
        )
    lines.extend(link(0, poses[0][0]))
    for j, joint in enumerate(chain.joints):
        pos, quat = poses[j]
        axis = np.asarray(joint.axis, dtype=float)
        lo, hi = float(robot.q_min[j]), float(robot.q_max[j])
        if joint.prismatic and np.isfinite(lo) and np.isfinite(hi) and hi > lo:
            # the travel, in the parent body: origin + R(origin) axis q for q in [lo, hi]
            ax_parent = axis_in_parent(j)
            lines.append(
                f'<geom name="{name}_rail{j + 1}" type="capsule" '
                f'fromto="{_f(pos + lo * ax_parent)} {_f(pos + hi * ax_parent)}" '
                f'size="{max(0.3 * radius(j, np.inf), r_shaft):.6g}" rgba="0.35 0.35 0.4 1" '
                f'group="{GROUP_ROBOT}"/>'
            )
        lines.append(f'<body name="{name}_link{j + 1}" pos="{_f(pos)}" quat="{_f(quat)}">')
        kind = "slide" if joint.prismatic else "hinge"
        lines.append(
            f'<joint name="{name}_q{j + 1}" type="{kind}" axis="{_f(axis)}"{_limits_attr(lo, hi)}/>'
        )
        lines.extend(link(j + 1, poses[j + 1][0] if j + 1 < n else end_pos))
    # the flange (chain.end) and the instrument along its z axis, as in the DH path
    lines.append(f'<body name="{name}_flange" pos="{_f(end_pos)}" quat="{_f(end_quat)}">')
    lines.append(
        f'<geom name="{name}_shaft" type="capsule" fromto="0 0 0 0 0 {L:.17g}" size="{r_shaft:.6g}" '
        f'rgba="{SHAFT_RGBA}" group="{GROUP_ROBOT}"/>'
    )
    lines.append(
        f'<geom type="cylinder" size="{max(0.6 * radius(n, np.inf), 1.2 * r_shaft):.6g} 0.015" '
        f'pos="0 0 -0.005" rgba="0.25 0.25 0.3 1" group="{GROUP_ROBOT}"/>'
    )
    lines.append(f'<site name="{name}_tip" pos="0 0 {L:.17g}" size="{r_shaft:.6g}" rgba="1 0.3 0.1 1"/>')
    lines.append("</body>")
    lines.extend(["</body>"] * (n + 1))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------
# parametric thorax
# ---------------------------------------------------------------------------------------
def rib_positions(ws: Workspace, *, spacing_m: float = 0.020) -> Array:
    """y of each rib plane (m): the entry points sit midway in one intercostal space.

    20 mm centre to centre: each shaft (1.75 mm radius) may sway 2.5 mm inside its entry
    sphere and crosses the rib plane obliquely, and the two entry points are 3 mm apart
    in y, so a 5 mm rib leaves a narrower space touching the shafts at the start pose.
    """
    th = ws.thorax
    b = float(th.semi_axes[1])
    y_gap = float(np.mean([e[1] for e in ws.entry_points])) - float(th.center[1])
    ks = np.arange(-20, 20)
    ys = y_gap + (ks + 0.5) * spacing_m
    ys = ys[np.abs(ys) < 0.95 * b]
    ys = ys[np.argsort(np.abs(ys - y_gap))][: th.rib_count]
    return np.sort(ys) + float(th.center[1])


def _thorax_xml(ws: Workspace, *, port_radius_m: float, n_lat: int = 16, n_lon: int = 32) -> str:
    th = ws.thorax
    c = np.asarray(th.center, dtype=float)
    a, b, cz = (float(x) for x in th.semi_axes)
    out: list[str] = []
    # cavity wall: thin boxes tangent to the ellipsoid, outside it, none near an entry point
    thick = 0.0015
    for i in range(n_lat):
        v = -np.pi / 2 + (i + 0.5) * np.pi / n_lat  # latitude about the y (long) axis
        for k in range(n_lon):
            u = (k + 0.5) * 2 * np.pi / n_lon
            # the patient's long axis is y: rings in x-z planes
            e = np.array([np.cos(v) * np.cos(u), np.sin(v), np.cos(v) * np.sin(u)])
            p = c + e * np.array([a, b, cz])
            nrm = _unit((p - c) / np.array([a * a, b * b, cz * cz]))
            du = np.array([-np.sin(u) * a, 0.0, np.cos(u) * cz]) * np.cos(v)
            dv = np.array([-np.sin(v) * np.cos(u) * a, np.cos(v) * b, -np.sin(v) * np.sin(u) * cz])
            hu = 0.5 * np.linalg.norm(du) * 2 * np.pi / n_lon * 1.05 + 2e-4
            hv = 0.5 * np.linalg.norm(dv) * np.pi / n_lat * 1.05
            # the port: no tile reaches within port_radius_m of an entry point
            if min(np.linalg.norm(p - ep) for ep in ws.entry_points) - np.hypot(hu, hv) < port_radius_m:
                continue
            quat = _quat_z_to(nrm, du)
            out.append(
                f'<geom name="wall_{i}_{k}" type="box" size="{hu:.6g} {hv:.6g} {thick / 2:.6g}" '
                f'pos="{_f(p + nrm * thick / 2)}" quat="{_f(quat)}" rgba="{WALL_RGBA}" '
                f'group="{GROUP_ANATOMY}"/>'
            )
    # ribs: rings in the planes y = y_k just outside the wall, as chains of capsules
    rr = float(th.rib_radius_m)
    for j, y in enumerate(rib_positions(ws)):
        s = np.sqrt(max(1.0 - ((y - c[1]) / b) ** 2, 0.0))
        ax, az = a * s, cz * s
        n_seg = 24
        angles = np.linspace(0.0, 2 * np.pi, n_seg + 1)
        pts = [
            c + np.array([(ax + rr) * np.cos(t), y - c[1], (az + rr) * np.sin(t)]) for t in angles
        ]
        for k in range(n_seg):
            out.append(
                f'<geom name="rib_{j}_{k}" type="capsule" fromto="{_f(pts[k])} {_f(pts[k + 1])}" '
                f'size="{rr:.6g}" rgba="{RIB_RGBA}" group="{GROUP_ANATOMY}"/>'
            )
    return "\n".join(out)


def _mesh_xml(
    path: Path, ws: Workspace, *, units: str, port_radius_m: float, patch_m: float
) -> tuple[str, str]:
    """(asset xml, geom xml): the mesh drawn whole, and convex patches for distances."""
    verts, faces = load_mesh(path, units=units)
    tri = verts[faces]  # F x 3 x 3
    # drawn whole, as given (one extra unused-by-faces vertex keeps a flat mesh's hull valid)
    lift = verts.mean(axis=0) + 1e-5 * _unit(np.cross(tri[0, 1] - tri[0, 0], tri[0, 2] - tri[0, 0]) + 1e-30)
    face_str = " ".join(map(str, faces.ravel()))
    assets = [
        f'<mesh name="anatomy" vertex="{_f(np.vstack((verts, lift)))}" face="{face_str}" inertia="shell"/>'
    ]
    geoms = [
        f'<geom name="anatomy_visual" type="mesh" mesh="anatomy" rgba="{MESH_RGBA}" '
        f'group="{GROUP_ANATOMY}"/>'
    ]
    cen = tri.mean(axis=1)
    keep = np.ones(len(faces), dtype=bool)
    for ep in ws.entry_points:
        keep &= np.linalg.norm(cen - ep, axis=1) >= port_radius_m
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nn = np.linalg.norm(nrm, axis=1)
    keep &= nn > 1e-16
    nrm = nrm / np.maximum(nn, 1e-300)[:, None]
    cells = np.floor(cen / patch_m).astype(np.int64)
    groups: dict[tuple[int, int, int], list[int]] = {}
    for fi in np.flatnonzero(keep):
        groups.setdefault(tuple(cells[fi]), []).append(int(fi))
    half = 1e-5  # patches get 20 um of thickness so that their convex hull has a volume
    for g, idx in enumerate(groups.values()):
        pts = tri[idx].reshape(-1, 3)
        ofs = np.repeat(nrm[idx], 3, axis=0) * half
        cloud = np.unique(np.round(np.vstack((pts + ofs, pts - ofs)), 12), axis=0)
        assets.append(f'<mesh name="patch_{g}" vertex="{_f(cloud)}" inertia="shell"/>')
        geoms.append(
            f'<geom name="patch_{g}" type="mesh" mesh="patch_{g}" rgba="1 0 0 0.2" '
            f'group="{GROUP_COLLISION_ONLY}"/>'
        )
    if not groups:
        raise ConfigError("anatomy_mesh", str(path), "a mesh with faces away from the entry points")
    return "\n".join(assets), "\n".join(geoms)


# ---------------------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------------------
def build_mjcf(
    ws: Workspace,
    *,
    anatomy_mesh: str | Path | None = None,
    mesh_units: str | None = None,
    entry_radius_m: float = 0.0025,
    port_radius_m: float = 0.006,
    patch_m: float = 0.008,
    link_radius_m: float = 0.035,
    cameras: dict[str, tuple[Array, Array]] | None = None,
) -> str:
    """MJCF of both arms, the anatomy and the entry spheres (see the module docstring).

    ``cameras`` adds named cameras: name -> (position m, rotation matrix world <- camera,
    columns x = image right, y = image up, z = toward the viewer), e.g. the endoscope.
    ``anatomy_mesh`` / ``mesh_units`` default to the workspace's (``Workspace.anatomy_mesh``).
    """
    if anatomy_mesh is None:
        anatomy_mesh = ws.anatomy_mesh
        mesh_units = mesh_units or ws.mesh_units
    mesh_units = mesh_units or "m"
    for fname, v in (("entry_radius_m", entry_radius_m), ("port_radius_m", port_radius_m),
                     ("patch_m", patch_m), ("link_radius_m", link_radius_m)):
        if not (np.isfinite(v) and 0 < v < 0.2):
            raise ConfigError(fname, v, "a length from 0 to 0.2 m")
    assets = ""
    if anatomy_mesh is None:
        anatomy = _thorax_xml(ws, port_radius_m=port_radius_m)
    else:
        assets, anatomy = _mesh_xml(
            Path(anatomy_mesh), ws, units=mesh_units, port_radius_m=port_radius_m, patch_m=patch_m
        )
    entries = "\n".join(
        f'<geom name="entry_{i + 1}" type="sphere" size="{entry_radius_m:.6g}" pos="{_f(ep)}" '
        f'rgba="{ENTRY_RGBA}" group="{GROUP_ENTRY}"/>'
        for i, ep in enumerate(ws.entry_points)
    )
    arms = "\n".join(_arm_xml(ws, i, link_radius_m=link_radius_m) for i in range(2))
    cams = "\n".join(
        f'<camera name="{n}" pos="{_f(p)}" xyaxes="{_f(np.asarray(R)[:, :2].T)}" fovy="70"/>'
        for n, (p, R) in (cameras or {}).items()
    )
    return f"""<mujoco model="vfkit_infant_thorax">
<compiler angle="radian" autolimits="true"/>
<option gravity="0 0 0"/>
<visual>
  <global offwidth="1280" offheight="960"/>
  <quality shadowsize="0" offsamples="2"/>
  <map znear="0.004"/>
  <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
</visual>
<default><geom contype="0" conaffinity="0"/></default>
<asset>
  <texture name="grid" type="2d" builtin="checker" rgb1="0.22 0.24 0.28" rgb2="0.18 0.2 0.23"
    width="256" height="256"/>
  <material name="floor" texture="grid" texrepeat="8 8"/>
{assets}
</asset>
<worldbody>
<light pos="0 0 1.5" dir="0 0 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
<light pos="0.5 -0.8 1.0" dir="-0.4 0.6 -0.7" diffuse="0.4 0.4 0.4" castshadow="false"/>
<geom name="floor" type="plane" size="1.2 1.2 0.01" pos="0 0 -0.4" material="floor" group="{GROUP_ROBOT}"/>
<camera name="overview" pos="0.0 -0.95 0.42" xyaxes="1 0 0 0 0.42 0.91" fovy="45"/>
{cams}
{arms}
{anatomy}
{entries}
</worldbody>
</mujoco>
"""


class AnatomyDistance(NamedTuple):
    """Per instrument: smallest signed distance to the anatomy (m, surface to surface;
    negative = penetration), the anatomy geom's name and the closest points (2 x 3)."""

    distance_m: Array  # (2,)
    geom: tuple[str, str]
    fromto: Array  # (2, 6): instrument point, anatomy point
    collision: bool


@dataclass
class Scene:
    """A compiled MuJoCo model of a workspace, with q -> kinematics and distance queries."""

    workspace: Workspace
    model: mujoco.MjModel
    data: mujoco.MjData
    xml: str

    @classmethod
    def build(cls, ws: Workspace, **kwargs: object) -> Scene:
        xml = build_mjcf(ws, **kwargs)  # type: ignore[arg-type]
        try:
            model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            raise KinematicsError(f"scene: MuJoCo could not compile the generated model ({exc})") from None
        scene = cls(ws, model, mujoco.MjData(model), xml)
        scene._setup()
        return scene

    def _setup(self) -> None:
        m = self.model
        self.nq = sum(r.n for r in self.workspace.robots)
        if m.nq != self.nq:
            raise KinematicsError(f"scene: expected {self.nq} joints, the model has {m.nq}")
        self.tip_sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{n}_tip") for n in ARM_NAMES]
        self.shaft_geoms = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_shaft") for n in ARM_NAMES]
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)]
        self.geom_names = names
        self.anatomy_geoms = np.array(
            [g for g, n in enumerate(names) if n.startswith(("wall_", "rib_", "patch_"))], dtype=np.int64
        )
        self.set_q(self.workspace.q0)
        self._anat_center = self.data.geom_xpos[self.anatomy_geoms].copy()
        self._anat_rbound = m.geom_rbound[self.anatomy_geoms].copy()
        self._shaft_radius = np.array([0.5 * r.instrument.diameter_m for r in self.workspace.robots])
        self._fromto = np.zeros(6)

    def set_q(self, q: Array) -> None:
        """Joint positions (both arms', R1's first) -> MuJoCo kinematics (mj_kinematics)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ConfigError("q", q.shape, f"an array of shape ({self.nq},)")
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def tooltips(self, q: Array | None = None) -> Array:
        """Tooltip positions (2 x 3, m) from MuJoCo's sites."""
        if q is not None:
            self.set_q(q)
        return np.array([self.data.site_xpos[s] for s in self.tip_sites])

    def anatomy_distances(self, q: Array | None = None, *, distmax_m: float = 0.05) -> AnatomyDistance:
        """Smallest instrument-anatomy distance per instrument (mj_geomDistance).

        Broad phase: a lower bound |shaft segment - geom centre| - rbound - shaft radius for
        every anatomy geom; then exact distances in increasing order of that bound until the
        bound exceeds the best distance found. Distances above ``distmax_m`` are reported as
        ``distmax_m``.
        """
        if q is not None:
            self.set_q(q)
        m, d = self.model, self.data
        dist = np.full(2, distmax_m)
        geoms = ["", ""]
        fromto = np.zeros((2, 6))
        for i, g_shaft in enumerate(self.shaft_geoms):
            a = d.geom_xpos[g_shaft]
            R = d.geom_xmat[g_shaft].reshape(3, 3)
            half = m.geom_size[g_shaft, 1]
            p0, p1 = a - half * R[:, 2], a + half * R[:, 2]
            seg = p1 - p0
            s = np.clip((self._anat_center - p0) @ seg / (seg @ seg), 0.0, 1.0)
            lb = (
                np.linalg.norm(self._anat_center - (p0 + s[:, None] * seg), axis=1)
                - self._anat_rbound
                - self._shaft_radius[i]
            )
            order = np.argsort(lb)
            for k in order:
                if lb[k] >= dist[i]:
                    break
                g = int(self.anatomy_geoms[k])
                val = mujoco.mj_geomDistance(m, d, g_shaft, g, float(dist[i]), self._fromto)
                if val < dist[i]:
                    dist[i] = val
                    geoms[i] = self.geom_names[g]
                    fromto[i] = self._fromto
        return AnatomyDistance(dist, (geoms[0], geoms[1]), fromto, bool(np.any(dist < 0.0)))


def build_scene(ws: Workspace, **kwargs: object) -> Scene:
    """``Scene.build``: see ``build_mjcf`` for the options."""
    return Scene.build(ws, **kwargs)
