"""The workspace built: both arms placed about the thorax, their entry points and the start
configuration solved by inverse kinematics (``build_workspace``; ``Workspace``, ``ArmPlacement``).

Pure geometry (no MuJoCo): ``vfkit.mjscene`` builds the MuJoCo model from it. World frame:
origin at the suture site, z up, x from R1's side to R2's side. Millimetres never appear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from vfkit import fixedla as fla
from vfkit.anatomy import Thorax
from vfkit.chain import dq_from_matrix
from vfkit.errors import ConfigError
from vfkit.ik import tip_direction_ik
from vfkit.quat import Array, axis_angle
from vfkit.robots import DEFAULT_Q_DOT_MAX, VS050_DH, VS050_Q_MAX, VS050_Q_MIN, Instrument, Robot


def _unit(v: ArrayLike) -> Array:
    v = np.asarray(v, dtype=float)
    return fla.unit(v)


@dataclass(frozen=True)
class Workspace:
    """Both arms, their entry points and the computed start configuration."""

    robots: tuple[Robot, Robot]
    entry_points: tuple[Array, Array]
    suture_site: Array
    thorax: Thorax
    q0: Array  # start configuration (both arms' joints, R1's first)
    shaft_directions: tuple[Array, Array]
    #: a user's anatomy mesh (STL or OBJ path) instead of the parametric thorax, and its units
    anatomy_mesh: str | None = None
    mesh_units: str = "m"
    #: per arm: True when it enters through a port (entry sphere and entry-point speed rows)
    ports: tuple[bool, bool] = (True, True)
    #: per arm: its servo (``vfkit.controller.servo.ServoModel``; None: the ideal integrator,
    #: the arm is the command), from ``[workspace.R*.servo]`` (docs/controller.md, "On a real arm")
    servos: tuple[Any, Any] | None = None


#: Shaft directions (tip-pointing) at the start: R1 enters from the left lateral chest wall,
#: R2 from the right, both tilted down; 112 degrees apart, so that R2 can loop around R1's
#: tip with its shaft passing beyond it (docs/controller.md, discrete time, "looping needs segments").
DEFAULT_DIRECTIONS = (_unit([1.0, 0.3, -0.6]), _unit([-1.0, 0.3, -0.6]))


@dataclass(frozen=True)
class ArmPlacement:
    """How one arm is placed (all optional; None = the default placement). SI units.

    ``tip``/``direction``: the start tooltip and the shaft direction (tip-pointing; it is
    normalized). ``entry_point``: where the shaft enters the body; when given without a
    ``direction``, the direction is from the entry point to the tip; when neither is given
    the entry point is where the shaft line leaves the cavity. ``base_position`` (m) and
    ``base_yaw`` (rad about world z): the arm's base frame; by default the base stands on the
    floor ``base_distance_m`` beyond the flange, facing the entry point. ``base_offset``
    shifts whatever base position results. ``dh`` (5 x n: theta, d, a, alpha, type), the
    joint limits (rad, rad/s) and ``q_seed`` (the inverse kinematics' start) default to the
    VS050's. ``instrument`` defaults to the workspace's.
    """

    tip: Array | None = None
    direction: Array | None = None
    entry_point: Array | None = None
    base_position: Array | None = None
    base_offset: Array | None = None
    base_yaw: float | None = None
    dh: Array | None = None
    q_min: Array | None = None
    q_max: Array | None = None
    q_dot_max: Array | None = None
    q_seed: Array | None = None
    instrument: Instrument | None = None
    #: any serial chain (``vfkit.chain.Chain``: a URDF, a modified DH table, prismatic
    #: joints) instead of ``dh``; its limits (from the URDF) are the defaults of q_min/q_max
    chain: Any = None
    #: the base's full rotation (unit quaternion w, x, y, z); overrides ``base_yaw``
    base_rotation: Array | None = None
    #: the arm holds its instrument through a port (an entry sphere and the entry-point speed
    #: limit at ``entry_point``); False for an arm with a mechanical remote centre (the PSM)
    port: bool = True
    #: the arm's base origin is its remote centre of motion, its instrument along the base's
    #: -z axis at q = 0 (the dVRK PSM): the base is placed at the entry point, -z along the
    #: start shaft direction (``base_position``/``base_rotation`` then must be absent)
    rcm: bool = False


#: the IK seed of the default arm (rad): elbow up, wrist bent toward the patient
DEFAULT_Q_SEED = np.array([0.0, 0.3, 1.2, 0.0, 0.8, 0.0])


#: how closely the start pose's inverse kinematics must reach the start tooltip (m) and shaft
#: direction (rad) for a workspace to be built (docs/toml.md, "The workspace table"): the
#: trial starts where the table says, not near it
START_TIP_TOL_M = 1e-7
START_ANGLE_TOL_RAD = 1e-6


def build_workspace(
    *,
    thorax: Thorax | None = None,
    instrument: Instrument | None = None,
    directions: tuple[Array, Array] = DEFAULT_DIRECTIONS,
    r2_offset: Array | None = None,
    base_distance_m: float = 0.42,
    base_height_m: float = -0.40,
    suture_site: Array | None = None,
    arms: tuple[ArmPlacement | None, ArmPlacement | None] = (None, None),
    anatomy_mesh: str | None = None,
    mesh_units: str = "m",
    where: str = "workspace",
) -> Workspace:
    """Place both arms' bases, the entry points and solve the start configuration by IK.

    By default R1's tooltip is at the suture site (world origin) and R2's beside it, 10 mm
    from R1's shaft (on the guidance cylinder), or at ``suture_site + r2_offset``; an
    ``ArmPlacement`` overrides any part of an arm's placement. When the start pose cannot be
    reached (IK does not converge, or only outside the joint limits) the error names the arm
    (``where``.R1 / .R2) and says by how much it misses.
    """
    thorax = thorax or Thorax()
    instrument = instrument or Instrument()
    site = np.zeros(3) if suture_site is None else np.asarray(suture_site, dtype=float)
    pl = (arms[0] or ArmPlacement(), arms[1] or ArmPlacement())
    starts = _start_tips(pl, site, directions, r2_offset)
    placed = [
        _place_arm(name, i, pl[i], tip, l, instrument=pl[i].instrument or instrument, thorax=thorax,
                   base_distance_m=base_distance_m, base_height_m=base_height_m, where=where)
        for i, (name, (tip, l)) in enumerate(zip(("R1", "R2"), starts))
    ]
    return Workspace(
        robots=(placed[0].robot, placed[1].robot),
        entry_points=(placed[0].entry, placed[1].entry),
        suture_site=site,
        thorax=thorax,
        q0=np.concatenate([a.q0 for a in placed]),
        shaft_directions=(starts[0][1], starts[1][1]),
        anatomy_mesh=anatomy_mesh,
        mesh_units=mesh_units,
        ports=(pl[0].port, pl[1].port),
    )


class _PlacedArm(NamedTuple):
    """One arm as ``build_workspace`` placed it: its robot, entry point and start joints."""

    robot: Robot
    entry: Array
    q0: Array


def _start_tips(
    pl: tuple[ArmPlacement, ArmPlacement], site: Array, directions: tuple[Array, Array],
    r2_offset: Array | None,
) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
    """Each arm's start tooltip and shaft direction (tip-pointing, unit): R1's at the suture
    site, R2's beside it (``r2_offset``, by default 10 mm from R1's shaft), unless the
    placements say otherwise; a direction not given comes from the entry point if that is."""
    l1 = _unit(pl[0].direction if pl[0].direction is not None else directions[0])
    tip1 = site if pl[0].tip is None else np.asarray(pl[0].tip, dtype=float)
    if pl[0].entry_point is not None and pl[0].direction is None:
        l1 = _unit(tip1 - np.asarray(pl[0].entry_point, dtype=float))
    if pl[1].tip is not None:
        tip2 = np.asarray(pl[1].tip, dtype=float)
    else:
        if r2_offset is None:
            # perpendicular to l1, toward R2's side and slightly ahead along l1
            side = _unit(np.cross(l1, [0.0, 1.0, 0.0]))
            if side[0] < 0:
                side = -side
            r2_offset = 0.010 * _unit(np.cross(np.cross(l1, side), l1)) + 0.003 * l1
        tip2 = site + np.asarray(r2_offset, dtype=float)
    l2 = _unit(pl[1].direction if pl[1].direction is not None else directions[1])
    if pl[1].entry_point is not None and pl[1].direction is None:
        l2 = _unit(tip2 - np.asarray(pl[1].entry_point, dtype=float))
    return (tip1, l1), (tip2, l2)


def _place_arm(
    name: str, i: int, p: ArmPlacement, tip: Array, l: Array, *, instrument: Instrument, thorax: Thorax,
    base_distance_m: float, base_height_m: float, where: str,
) -> _PlacedArm:
    """Arm ``i`` (``name``) with its tooltip at ``tip`` along ``l``: its entry point, base,
    robot and the start joints that reach the tip (errors name ``where``.``name``)."""
    entry = _entry_point(name, p, tip, l, instrument, thorax, where)
    flange = tip - instrument.length_m * l
    base, rot = _base_pose(i, p, tip, l, entry, flange, base_distance_m, base_height_m)
    robot = _arm_robot(name, base, rot, instrument, p, where)
    q0 = _start_joints(name, p, robot, tip, l, flange, base, where)
    return _PlacedArm(robot, entry, q0)


def _entry_point(
    name: str, p: ArmPlacement, tip: Array, l: Array, inst: Instrument, thorax: Thorax, where: str
) -> Array:
    """The placement's entry point, checked to lie on the start shaft line within the
    instrument's length behind the tip; else where the shaft line leaves the cavity."""
    if p.entry_point is None:
        return thorax.wall_point(tip, -l)
    entry = np.asarray(p.entry_point, dtype=float)
    off = fla.norm(np.cross(entry - tip, l))
    if off > 1e-6:
        raise ConfigError(
            f"{where}.{name}.entry_point_mm", (entry * 1e3).round(3).tolist(),
            f"a point on the start shaft line through tip {np.round(tip * 1e3, 3).tolist()} mm "
            f"along {np.round(l, 4).tolist()} (it is {off * 1e3:.3g} mm off it; "
            "omit direction to take it from the entry point)",
        )
    if fla.dot(tip - entry, l) >= inst.length_m:
        raise ConfigError(
            f"{where}.{name}.entry_point_mm", (entry * 1e3).round(3).tolist(),
            f"less than the instrument length ({inst.length_m * 1e3:.0f} mm) behind the tip",
        )
    return entry


def _base_pose(
    i: int, p: ArmPlacement, tip: Array, l: Array, entry: Array, flange: Array, base_distance_m: float,
    base_height_m: float,
) -> tuple[Array, Array]:
    """The arm's base position and rotation (unit quaternion): as the placement gives them,
    at the entry point for a remote-centre arm (-z along the shaft), else on the floor
    ``base_distance_m`` beyond the flange, facing the entry point."""
    horiz = np.array([flange[0] - tip[0], flange[1] - tip[1], 0.0])
    if fla.norm(horiz) < 1e-9:
        horiz = np.array([1.0, 0.0, 0.0]) * (1.0 if i == 1 else -1.0)
    horiz = _unit(horiz)
    if p.rcm:  # the base origin is the remote centre: at the entry point, -z along the shaft
        base = entry.copy()
    elif p.base_position is not None:
        base = np.asarray(p.base_position, dtype=float).copy()
    else:
        base = flange + base_distance_m * horiz
        base[2] = base_height_m
    if p.base_offset is not None:
        base = base + np.asarray(p.base_offset, dtype=float)
    yaw = math.atan2(-horiz[1], -horiz[0]) if p.base_yaw is None else float(p.base_yaw)
    rot = (axis_angle([0, 0, 1], yaw) if p.base_rotation is None
           else np.asarray(p.base_rotation, dtype=float))
    if p.rcm:
        rot = _minus_z_along(l, horiz)
    return base, rot


def _arm_robot(name: str, base: Array, rot: Array, inst: Instrument, p: ArmPlacement, where: str) -> Robot:
    """The arm's Robot: a chain arm's (``_chain_robot``), else a DH table's (the VS050's by
    default) with the placement's joint limits, each checked against its joint count."""
    if p.chain is not None:
        robot = _chain_robot(name, base, rot, inst, p, where)
    else:
        dh = VS050_DH.copy() if p.dh is None else np.asarray(p.dh, dtype=float)
        n = dh.shape[1]
        if p.dh is not None and n != 6 and (p.q_min is None or p.q_max is None):
            raise ConfigError(f"{where}.{name}.q_min_deg", None,
                              f"joint limits for the {n}-joint DH table (q_min_deg and q_max_deg)")
        for fname, arr in (("q_min_deg", p.q_min), ("q_max_deg", p.q_max),
                           ("q_dot_max_deg_s", p.q_dot_max)):
            if arr is not None and np.asarray(arr).shape != (n,):
                raise ConfigError(f"{where}.{name}.{fname}", np.rad2deg(arr).tolist(),
                                  f"{n} values (one per joint of the DH table)")
        robot = Robot(
            name, base, rot, inst, dh,
            VS050_Q_MIN.copy() if p.q_min is None else np.asarray(p.q_min, dtype=float),
            VS050_Q_MAX.copy() if p.q_max is None else np.asarray(p.q_max, dtype=float),
            (DEFAULT_Q_DOT_MAX.copy() if n == 6 else np.full(n, DEFAULT_Q_DOT_MAX[0]))
            if p.q_dot_max is None else np.asarray(p.q_dot_max, dtype=float),
        )
    if np.any(robot.q_min >= robot.q_max):
        raise ConfigError(f"{where}.{name}.q_min_deg", np.rad2deg(robot.q_min).tolist(),
                          "below q_max_deg joint by joint")
    return robot


def _start_joints(
    name: str, p: ArmPlacement, robot: Robot, tip: Array, l: Array, flange: Array, base: Array, where: str
) -> Array:
    """The joints that put the tooltip at ``tip`` along ``l`` (IK from the placement's seed,
    the VS050's default one, or mid-range), refused when they miss by more than the start
    tolerances."""
    n = robot.n
    if p.q_seed is not None:
        seed = np.asarray(p.q_seed, dtype=float)
    elif n == 6 and p.chain is None:
        seed = DEFAULT_Q_SEED
    else:
        seed = 0.5 * (robot.q_min + robot.q_max)
    if seed.shape != (n,):
        raise ConfigError(f"{where}.{name}.q_seed_deg", np.rad2deg(seed).tolist(), f"{n} joint values")
    q_ik, err, ang = tip_direction_ik(robot, tip=tip, direction=l, q0=seed)
    if err > START_TIP_TOL_M or ang > START_ANGLE_TOL_RAD:
        reach = fla.norm(flange - base)
        raise ConfigError(
            f"{where}.{name}",
            {"base_position_mm": np.round(base * 1e3, 1).tolist(),
             "tip_mm": np.round(tip * 1e3, 2).tolist(), "direction": np.round(l, 4).tolist()},
            f"a placement from which the start pose is reachable inside the joint limits: the "
            f"inverse kinematics misses the tip by {err * 1e3:.3g} mm and the shaft direction by "
            f"{np.rad2deg(ang):.3g} deg (it must reach both within {START_TIP_TOL_M * 1e3:g} mm and "
            f"{np.rad2deg(START_ANGLE_TOL_RAD):.2g} deg; the flange is {reach * 1e3:.0f} mm from the "
            "base); move the base nearer the entry point, change the tip or the direction, or give "
            "q_seed_deg",
        )
    return q_ik


def _minus_z_along(l: Array, horiz: Array) -> Array:
    """A base rotation whose -z axis is ``l`` and whose x axis is as horizontal as it can be
    (toward ``horiz``), as a unit quaternion."""
    z = -_unit(l)
    x = np.asarray(horiz, dtype=float) - fla.dot(np.asarray(horiz, dtype=float), z) * z
    if fla.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x = _unit(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, y, z
    return dq_from_matrix(T)[:4]


def _chain_robot(name: str, base: Array, rot: Array, inst: Instrument, p: ArmPlacement, where: str) -> Robot:
    """The Robot of a chain arm: limits from the placement, else the chain's (URDF)."""
    ch = p.chain
    n = ch.n
    lim = {}
    for key, given, own in (("q_min", p.q_min, ch.q_min), ("q_max", p.q_max, ch.q_max),
                            ("q_dot_max", p.q_dot_max, ch.q_dot_max)):
        v = given if given is not None else own
        if v is None and key == "q_dot_max":
            v = np.where(ch.prismatic, 0.1, DEFAULT_Q_DOT_MAX[0])  # 0.1 m/s, 1.5 rad/s
        if v is None:
            raise ConfigError(f"{where}.{name}.{key}_deg", None,
                              f"joint limits for the {n}-joint chain ({ch.source}: it gives none)")
        v = np.asarray(v, dtype=float)
        if v.shape != (n,) or not np.isfinite(v).all():
            # as the user wrote it: the revolute joints' values in degrees (a chain with
            # prismatic joints has had its _deg and _mm lists' lengths checked already)
            user = f"{key}_deg_s" if key == "q_dot_max" else f"{key}_deg"
            raise ConfigError(f"{where}.{name}.{user}", np.round(np.rad2deg(v), 9).tolist(),
                              f"{n} finite values, one per joint of the {n}-joint chain ({ch.source})")
        lim[key] = v
    return Robot(name, base, rot, inst, chain=ch, q_min=lim["q_min"], q_max=lim["q_max"],
                 q_dot_max=lim["q_dot_max"])
