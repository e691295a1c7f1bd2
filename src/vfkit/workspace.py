"""The infant-thorax workspace geometry: cavity, entry points, robot bases, start pose.

Pure geometry (no MuJoCo): ``vfkit.sim.scene`` builds the MuJoCo model from it. World frame:
origin at the suture site, z up, x from R1's side to R2's side. Millimetres never appear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from vfkit import fixedla as fla
from vfkit.anatomy import Thorax
from vfkit.ik import tip_direction_ik
from vfkit.quat import Array, axis_angle
from vfkit.robots import Instrument, Robot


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
    from vfkit.errors import ConfigError
    from vfkit.robots import DEFAULT_Q_DOT_MAX, VS050_DH, VS050_Q_MAX, VS050_Q_MIN

    thorax = thorax or Thorax()
    instrument = instrument or Instrument()
    site = np.zeros(3) if suture_site is None else np.asarray(suture_site, dtype=float)
    pl = tuple(a or ArmPlacement() for a in arms)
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
    robots = []
    qs = []
    entries = []
    for i, (l, tip, name) in enumerate(((l1, tip1, "R1"), (l2, tip2, "R2"))):
        p = pl[i]
        inst = p.instrument or instrument
        if p.entry_point is not None:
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
        else:
            entry = thorax.wall_point(tip, -l)
        flange = tip - inst.length_m * l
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
        if p.chain is not None:
            robot = _chain_robot(name, base, rot, inst, p, where)
            n = robot.n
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
        qs.append(q_ik)
        robots.append(robot)
        entries.append(entry)
    return Workspace(
        robots=(robots[0], robots[1]),
        entry_points=(entries[0], entries[1]),
        suture_site=site,
        thorax=thorax,
        q0=np.concatenate(qs),
        shaft_directions=(l1, l2),
        anatomy_mesh=anatomy_mesh,
        mesh_units=mesh_units,
        ports=(pl[0].port, pl[1].port),
    )


def _minus_z_along(l: Array, horiz: Array) -> Array:
    """A base rotation whose -z axis is ``l`` and whose x axis is as horizontal as it can be
    (toward ``horiz``), as a unit quaternion."""
    from vfkit.chain import dq_from_matrix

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
    from vfkit.errors import ConfigError
    from vfkit.robots import DEFAULT_Q_DOT_MAX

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


def chain_to_dict(ch: Any) -> dict[str, Any]:
    """A chain as plain data (``chain_from_dict``)."""
    return {
        "joints": [
            {"name": j.name, "origin": list(j.origin), "axis": list(j.axis), "prismatic": j.prismatic}
            for j in ch.joints
        ],
        "end": list(ch.end), "source": ch.source,
    }


def chain_from_dict(d: Any) -> Any:
    from vfkit.chain import Chain, ChainJoint

    joints = tuple(
        ChainJoint(str(j["name"]), tuple(float(x) for x in j["origin"]),
                   (float(j["axis"][0]), float(j["axis"][1]), float(j["axis"][2])), bool(j["prismatic"]))
        for j in d["joints"]
    )
    return Chain(joints, tuple(float(x) for x in d["end"]), source=str(d.get("source", "")))


def workspace_to_dict(ws: Workspace) -> dict[str, Any]:
    """The workspace as plain data (SI), as trial logs record it (``workspace_from_dict``)."""
    return {
        "robots": [
            {
                "name": r.name, "base_position_m": r.base_position.tolist(),
                "base_rotation": r.base_rotation.tolist(), "dh": np.asarray(r.dh, dtype=float).tolist(),
                "q_min_rad": r.q_min.tolist(), "q_max_rad": r.q_max.tolist(),
                "q_dot_max_rad_s": r.q_dot_max.tolist(),
                **({"chain": chain_to_dict(r.chain)} if r.chain is not None else {}),
                "instrument_length_m": r.instrument.length_m,
                "instrument_diameter_m": r.instrument.diameter_m,
            }
            for r in ws.robots
        ],
        "entry_points_m": [np.asarray(e, dtype=float).tolist() for e in ws.entry_points],
        "suture_site_m": np.asarray(ws.suture_site, dtype=float).tolist(),
        "thorax": {
            "center_m": ws.thorax.center.tolist(), "semi_axes_m": ws.thorax.semi_axes.tolist(),
            "rib_count": ws.thorax.rib_count, "rib_radius_m": ws.thorax.rib_radius_m,
        },
        "q0_rad": np.asarray(ws.q0, dtype=float).tolist(),
        "shaft_directions": [np.asarray(d, dtype=float).tolist() for d in ws.shaft_directions],
        "anatomy_mesh": ws.anatomy_mesh,
        "mesh_units": ws.mesh_units,
        **({"ports": list(ws.ports)} if ws.ports != (True, True) else {}),
        **({"servos": [_servo_dict(m) for m in ws.servos or ()]} if has_servo(ws) else {}),
    }


def has_servo(ws: Workspace) -> bool:
    """Some arm of ``ws`` has a servo model other than the ideal integrator."""
    return ws.servos is not None and not all(m is None or m.is_ideal for m in ws.servos)


def servo_models(ws: Workspace) -> tuple[Any, Any]:
    """Each arm's servo model (``ideal`` where none is given)."""
    from vfkit.controller.servo import SERVO_PRESETS

    ideal = SERVO_PRESETS["ideal"]
    if ws.servos is None:
        return ideal, ideal
    return tuple(m or ideal for m in ws.servos)  # type: ignore[return-value]


def _servo_dict(m: Any) -> dict[str, Any] | None:
    from vfkit.controller.servo import servo_to_table

    return None if m is None else servo_to_table(m)


def with_servos(ws: Workspace, servos: Any) -> Workspace:
    """``ws`` with these servo models (one per arm, or one for both; None: ideal)."""
    import dataclasses

    if servos is not None and not isinstance(servos, (tuple, list)):
        servos = (servos, servos)
    return dataclasses.replace(ws, servos=None if servos is None else tuple(servos))


def workspace_from_dict(d: Any, *, where: str = "workspace") -> Workspace:
    """The workspace ``workspace_to_dict`` wrote; errors name the field."""
    from vfkit.errors import ConfigError

    def vec(x: Any, n: int, field_name: str) -> Array:
        a = np.asarray(x, dtype=float)
        if a.shape != (n,) or not np.isfinite(a).all():
            raise ConfigError(f"{where}.{field_name}", x, f"{n} finite numbers")
        return a

    try:
        robots = []
        for i, r in enumerate(d["robots"]):
            robots.append(Robot(
                str(r["name"]), vec(r["base_position_m"], 3, f"robots[{i}].base_position_m"),
                vec(r["base_rotation"], 4, f"robots[{i}].base_rotation"),
                Instrument(float(r["instrument_length_m"]), float(r["instrument_diameter_m"])),
                np.asarray(r["dh"], dtype=float), np.asarray(r["q_min_rad"], dtype=float),
                np.asarray(r["q_max_rad"], dtype=float), np.asarray(r["q_dot_max_rad_s"], dtype=float),
                chain_from_dict(r["chain"]) if "chain" in r else None,
            ))
        th = d["thorax"]
        return Workspace(
            robots=(robots[0], robots[1]),
            entry_points=(vec(d["entry_points_m"][0], 3, "entry_points_m[0]"),
                          vec(d["entry_points_m"][1], 3, "entry_points_m[1]")),
            suture_site=vec(d["suture_site_m"], 3, "suture_site_m"),
            thorax=Thorax(
                vec(th["center_m"], 3, "thorax.center_m"), vec(th["semi_axes_m"], 3, "thorax.semi_axes_m"),
                int(th["rib_count"]), float(th["rib_radius_m"]),
            ),
            q0=np.asarray(d["q0_rad"], dtype=float),
            shaft_directions=(vec(d["shaft_directions"][0], 3, "shaft_directions[0]"),
                              vec(d["shaft_directions"][1], 3, "shaft_directions[1]")),
            anatomy_mesh=d.get("anatomy_mesh"),
            mesh_units=str(d.get("mesh_units", "m")),
            ports=(bool(d.get("ports", (True, True))[0]), bool(d.get("ports", (True, True))[1])),
            servos=_servos_from(d.get("servos"), where),
        )
    except (KeyError, IndexError, TypeError) as exc:
        raise ConfigError(
            where, "<recorded workspace>", f"the fields workspace_to_dict writes ({exc!r})"
        ) from None


def _servos_from(v: Any, where: str) -> tuple[Any, Any] | None:
    from vfkit.controller.servo import servo_from_table

    if v is None:
        return None
    return tuple(  # type: ignore[return-value]
        None if t is None else servo_from_table(t, where=f"{where}.servos[{i}]") for i, t in enumerate(v[:2])
    )


# ---------------------------------------------------------------------------------------
# the [workspace] TOML table (docs/toml.md, "The workspace table")
# ---------------------------------------------------------------------------------------
_TOP_KEYS = {
    "suture_site_mm", "base_distance_mm", "base_height_mm", "r2_offset_mm", "anatomy_mesh",
    "mesh_units", "thorax", "instrument", "R1", "R2", "servo",
}
_THORAX_KEYS = {"center_mm", "semi_axes_mm", "rib_count", "rib_radius_mm"}
_INSTRUMENT_KEYS = {"length_mm", "diameter_mm"}
_ARM_KEYS = {
    "tip_mm", "direction", "entry_point_mm", "base_position_mm", "base_offset_mm", "base_yaw_deg",
    "q_seed_deg", "q_min_deg", "q_max_deg", "q_dot_max_deg_s", "instrument", "dh",
    "mdh", "urdf", "base_link", "tip_link", "base_rotation", "tool_offset_mm",
    "q_seed_mm", "q_min_mm", "q_max_mm", "q_dot_max_mm_s", "port", "rcm", "servo",
}
_DH_KEYS = {"theta_deg", "theta_rad", "d_mm", "a_mm", "alpha_deg", "alpha_rad", "type"}


def _check_keys(table: Any, known: set[str], where: str) -> dict[str, Any]:
    from vfkit.errors import ConfigError, did_you_mean

    if not isinstance(table, dict):
        raise ConfigError(where, table, "a table")
    for k in table:
        if k not in known:
            hint = did_you_mean(k, known)
            raise ConfigError(f"{where}.{k}", table[k], f"a known key{hint}: {sorted(known)}")
    return table


def _num(v: Any, where: str, what: str = "a finite number") -> float:
    from vfkit.errors import ConfigError

    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise ConfigError(where, v, what)
    return float(v)


def _vec(v: Any, n: int | None, where: str, scale: float = 1.0) -> Array:
    from vfkit.errors import ConfigError

    what = f"{n} finite numbers" if n else "a list of finite numbers"
    if not isinstance(v, list) or (n is not None and len(v) != n) or not v:
        raise ConfigError(where, v, what)
    return np.array([_num(x, where, what) for x in v]) * scale


def workspace_from_table(
    table: Any, *, where: str = "workspace", base_dir: str | Path | None = None
) -> Workspace:
    """The workspace a ``[workspace]`` TOML table describes (millimetres and degrees at this
    edge, SI inside); every key is optional and defaults to the paper's infant-thorax set-up.
    A relative ``anatomy_mesh`` path is taken from ``base_dir`` (the TOML file's folder).
    Errors name the table and field (``where``), the value and what is allowed."""
    from vfkit.errors import ConfigError

    t = _check_keys(table, _TOP_KEYS, where)
    kw: dict[str, Any] = {"where": where}
    if "suture_site_mm" in t:
        kw["suture_site"] = _vec(t["suture_site_mm"], 3, f"{where}.suture_site_mm", 1e-3)
    if "base_distance_mm" in t:
        v = _num(t["base_distance_mm"], f"{where}.base_distance_mm")
        if not 0 < v <= 3000:
            raise ConfigError(f"{where}.base_distance_mm", v, "a distance in (0, 3000] mm")
        kw["base_distance_m"] = v * 1e-3
    if "base_height_mm" in t:
        kw["base_height_m"] = _num(t["base_height_mm"], f"{where}.base_height_mm") * 1e-3
    if "r2_offset_mm" in t:
        kw["r2_offset"] = _vec(t["r2_offset_mm"], 3, f"{where}.r2_offset_mm", 1e-3)
    if "thorax" in t:
        th = _check_keys(t["thorax"], _THORAX_KEYS, f"{where}.thorax")
        d = Thorax()
        axes = d.semi_axes
        if "semi_axes_mm" in th:
            axes = _vec(th["semi_axes_mm"], 3, f"{where}.thorax.semi_axes_mm", 1e-3)
        if np.any(axes <= 0):
            raise ConfigError(f"{where}.thorax.semi_axes_mm", (axes * 1e3).tolist(), "three lengths > 0 mm")
        rib_count = th.get("rib_count", d.rib_count)
        if isinstance(rib_count, bool) or not isinstance(rib_count, int) or not 0 <= rib_count <= 20:
            raise ConfigError(f"{where}.thorax.rib_count", rib_count, "an integer from 0 to 20")
        rib_r = d.rib_radius_m
        if "rib_radius_mm" in th:
            rib_r = _num(th["rib_radius_mm"], f"{where}.thorax.rib_radius_mm") * 1e-3
        if not 0 < rib_r < 0.02:
            raise ConfigError(f"{where}.thorax.rib_radius_mm", rib_r * 1e3, "a radius in (0, 20) mm")
        kw["thorax"] = Thorax(
            _vec(th["center_mm"], 3, f"{where}.thorax.center_mm", 1e-3) if "center_mm" in th else d.center,
            axes, rib_count, rib_r,
        )
    if "instrument" in t:
        kw["instrument"] = _instrument(t["instrument"], f"{where}.instrument")
    if "anatomy_mesh" in t:
        mesh = t["anatomy_mesh"]
        if not isinstance(mesh, str) or not mesh:
            raise ConfigError(f"{where}.anatomy_mesh", mesh, "a path to an .stl or .obj file")
        p = Path(mesh)
        if not p.is_absolute() and base_dir is not None:
            p = Path(base_dir) / p
        if not p.is_file() or p.suffix.lower() not in (".stl", ".obj"):
            raise ConfigError(
                f"{where}.anatomy_mesh", mesh, f"an existing .stl or .obj file (looked for {p})"
            )
        kw["anatomy_mesh"] = str(p.resolve())
    if "mesh_units" in t:
        if t["mesh_units"] not in ("m", "mm"):
            raise ConfigError(f"{where}.mesh_units", t["mesh_units"], '"m" or "mm"')
        kw["mesh_units"] = t["mesh_units"]
    arms = {n: {k: v for k, v in t[n].items() if k != "servo"} if isinstance(t.get(n), dict) else t.get(n)
            for n in ("R1", "R2")}
    kw["arms"] = tuple(_arm(arms[n], f"{where}.{n}", base_dir) if n in t else None for n in ("R1", "R2"))
    _refuse_far(t, kw, where)
    ws = build_workspace(**kw)
    both = _arm_servo(t, f"{where}.servo")  # [workspace.servo]: both arms, unless an arm has its own
    servos = tuple(_arm_servo(t.get(n), f"{where}.{n}.servo") or both for n in ("R1", "R2"))
    return ws if servos == (None, None) else with_servos(ws, servos)


def _arm_servo(arm: Any, where: str) -> Any:
    """The ``servo`` table of an arm's table (None when absent)."""
    from vfkit.controller.servo import servo_from_table

    if not isinstance(arm, dict) or "servo" not in arm:
        return None
    return servo_from_table(arm["servo"], where=where)


#: a workspace point further than this from the suture site (m) is refused as a unit slip
#: (the same limit as ``vfkit.presets.FAR_FROM_SUTURE_SITE_M``); a base may stand up to
#: ``base_distance_mm``'s 3 m away
FAR_POINT_M = 1.0
FAR_BASE_M = 3.0


def _refuse_far(t: dict[str, Any], kw: dict[str, Any], where: str) -> None:
    """Refuse tips, entry points, R2's offset and the thorax centre more than 1 m from the
    suture site and bases more than 3 m from it, naming the field, its value and the unit."""
    from vfkit.errors import ConfigError

    site = kw.get("suture_site", np.zeros(3))
    checks: list[tuple[str, Any, Array, float]] = []
    if "r2_offset" in kw:
        checks.append(("r2_offset_mm", t["r2_offset_mm"], site + kw["r2_offset"], FAR_POINT_M))
    if "thorax" in kw and "center_mm" in t["thorax"]:
        checks.append(("thorax.center_mm", t["thorax"]["center_mm"], kw["thorax"].center, FAR_POINT_M))
    for name, arm in zip(("R1", "R2"), kw["arms"]):
        if arm is None:
            continue
        for key, p, limit in (
            ("tip_mm", arm.tip, FAR_POINT_M), ("entry_point_mm", arm.entry_point, FAR_POINT_M),
            ("base_position_mm", arm.base_position, FAR_BASE_M),
        ):
            if p is not None:
                checks.append((f"{name}.{key}", t[name][key], p, limit))
    for key, user, p, limit in checks:
        far = float(fla.norm(np.asarray(p, dtype=float) - site))
        if far > limit:
            raise ConfigError(
                f"{where}.{key}", user,
                f"a point within {limit * 1e3:g} mm of the suture site; this one is {far:.3g} m from "
                f"it, outside any workspace (the field is in millimetres: {user!r} mm is {far:.3g} m "
                "away; a value written in another unit?)",
            )


def _instrument(table: Any, where: str) -> Instrument:
    from vfkit.errors import ConfigError

    it = _check_keys(table, _INSTRUMENT_KEYS, where)
    d = Instrument()
    length = _num(it["length_mm"], f"{where}.length_mm") * 1e-3 if "length_mm" in it else d.length_m
    dia = _num(it["diameter_mm"], f"{where}.diameter_mm") * 1e-3 if "diameter_mm" in it else d.diameter_m
    try:
        return Instrument(length, dia)
    except ConfigError as exc:
        name = "length_mm" if "length" in exc.field else "diameter_mm"
        raise ConfigError(f"{where}.{name}", (length if name == "length_mm" else dia) * 1e3,
                          exc.allowed.replace(" m", " m (in mm: x 1000)")) from None


def _arm(table: Any, where: str, base_dir: str | Path | None = None) -> ArmPlacement:
    from vfkit.errors import ConfigError

    a = _check_keys(table, _ARM_KEYS, where)
    kw: dict[str, Any] = {}
    for key, field_name, scale in (("tip_mm", "tip", 1e-3), ("entry_point_mm", "entry_point", 1e-3),
                                   ("base_position_mm", "base_position", 1e-3),
                                   ("base_offset_mm", "base_offset", 1e-3), ("direction", "direction", 1.0)):
        if key in a:
            kw[field_name] = _vec(a[key], 3, f"{where}.{key}", scale)
    if "direction" in kw and fla.norm(kw["direction"]) < 1e-9:
        raise ConfigError(f"{where}.direction", a["direction"], "a nonzero vector")
    if "base_yaw_deg" in a:
        kw["base_yaw"] = np.deg2rad(_num(a["base_yaw_deg"], f"{where}.base_yaw_deg"))
    if "base_rotation" in a:
        r = _vec(a["base_rotation"], 4, f"{where}.base_rotation")
        if abs(fla.norm(r) - 1.0) > 1e-6:
            raise ConfigError(f"{where}.base_rotation", a["base_rotation"],
                              "a unit quaternion [w, x, y, z]")
        if "base_yaw_deg" in a:
            raise ConfigError(f"{where}.base_yaw_deg", a["base_yaw_deg"],
                              "absent when base_rotation is given")
        kw["base_rotation"] = r / fla.norm(r)
    if "instrument" in a:
        kw["instrument"] = _instrument(a["instrument"], f"{where}.instrument")
    kinds = [k for k in ("dh", "mdh", "urdf") if k in a]
    if len(kinds) > 1:
        raise ConfigError(f"{where}.{kinds[1]}", kinds, "one of dh, mdh or urdf per arm")
    prismatic = None
    if "dh" in a:
        kw["dh"] = _dh(a["dh"], f"{where}.dh")
        prismatic = kw["dh"][4] != 0.0
    elif "mdh" in a:
        from vfkit.chain import Chain

        kw["chain"] = Chain.from_mdh(_dh(a["mdh"], f"{where}.mdh"), source=f"{where}.mdh")
    elif "urdf" in a:
        kw["chain"] = _urdf_chain(a, where, base_dir)
    for key in ("base_link", "tip_link"):
        if key in a and "urdf" not in a:
            raise ConfigError(f"{where}.{key}", a[key], "given with urdf only")
    if "tool_offset_mm" in a:
        if "chain" not in kw:
            raise ConfigError(f"{where}.tool_offset_mm", a["tool_offset_mm"], "given with mdh or urdf only")
        from vfkit.chain import with_tool_offset

        off = _vec(a["tool_offset_mm"], 3, f"{where}.tool_offset_mm", 1e-3)
        kw["chain"] = with_tool_offset(kw["chain"], off)
    if "chain" in kw:
        prismatic = kw["chain"].prismatic
    _joint_values(a, kw, where, prismatic)
    for key in ("port", "rcm"):
        if key in a:
            if not isinstance(a[key], bool):
                raise ConfigError(f"{where}.{key}", a[key], "true or false")
            kw[key] = a[key]
    if kw.get("rcm"):
        for key in ("base_position_mm", "base_rotation", "base_yaw_deg", "base_offset_mm"):
            if key in a:
                raise ConfigError(f"{where}.{key}", a[key],
                                  "absent with rcm = true (the base is at the entry point)")
        kw.setdefault("port", False)
    if "q_dot_max" in kw and np.any(kw["q_dot_max"] <= 0):
        raise ConfigError(f"{where}.q_dot_max_deg_s", a.get("q_dot_max_deg_s"), "speeds > 0")
    return ArmPlacement(**kw)


def _urdf_chain(a: dict[str, Any], where: str, base_dir: str | Path | None) -> Any:
    from vfkit.chain import Chain
    from vfkit.errors import ConfigError

    f = a["urdf"]
    if not isinstance(f, str) or not f:
        raise ConfigError(f"{where}.urdf", f, "a path to a URDF file")
    for key in ("base_link", "tip_link"):
        if not isinstance(a.get(key), str):
            raise ConfigError(f"{where}.{key}", a.get(key), "the name of a link of the URDF (with urdf)")
    p = Path(f)
    if not p.is_absolute() and base_dir is not None:
        p = Path(base_dir) / p
    if not p.is_file():
        raise ConfigError(f"{where}.urdf", f, f"an existing URDF file (looked for {p})")
    return Chain.from_urdf(p.resolve(), base_link=a["base_link"], tip_link=a["tip_link"])


def _joint_values(a: dict[str, Any], kw: dict[str, Any], where: str, prismatic: Array | None) -> None:
    """Joint limits and seeds in their units at the edge: the ``_deg`` lists hold the revolute
    joints' values, the ``_mm`` lists the prismatic joints' (each in joint order)."""
    from vfkit.errors import ConfigError

    for deg, mm, field_name in (
        ("q_seed_deg", "q_seed_mm", "q_seed"), ("q_min_deg", "q_min_mm", "q_min"),
        ("q_max_deg", "q_max_mm", "q_max"), ("q_dot_max_deg_s", "q_dot_max_mm_s", "q_dot_max"),
    ):
        if prismatic is None or not np.any(prismatic):
            if mm in a:
                raise ConfigError(f"{where}.{mm}", a[mm], "given for an arm with prismatic joints only")
            if deg in a:
                kw[field_name] = np.deg2rad(_vec(a[deg], None, f"{where}.{deg}"))
            continue
        pri = np.asarray(prismatic, dtype=bool)
        rev = np.logical_not(pri)
        if (deg in a) != (mm in a) and np.any(rev):
            missing = mm if deg in a else deg
            other = deg if deg in a else mm
            raise ConfigError(f"{where}.{missing}", None,
                              f"given with {other} (revolute joints in deg, prismatic in mm)")
        if mm not in a:
            continue
        n_rev, n_pri = int(rev.sum()), int(pri.sum())
        v = np.zeros(len(pri))
        if n_rev:
            v[rev] = np.deg2rad(_vec(a[deg], n_rev, f"{where}.{deg}"))
        v[pri] = _vec(a[mm], n_pri, f"{where}.{mm}", 1e-3)
        kw[field_name] = v


def _dh(table: Any, where: str) -> Array:
    """Standard DH rows (revolute joints) from ``theta_deg|theta_rad, d_mm, a_mm,
    alpha_deg|alpha_rad`` lists of equal length."""
    from vfkit.errors import ConfigError

    d = _check_keys(table, _DH_KEYS, where)
    rows = []
    n = None
    for base, units in (("theta", ("deg", "rad")), ("d", ("mm",)), ("a", ("mm",)), ("alpha", ("deg", "rad"))):
        given = [f"{base}_{u}" for u in units if f"{base}_{u}" in d]
        if len(given) != 1:
            raise ConfigError(f"{where}.{base}", sorted(given) or None,
                              f"exactly one of {[f'{base}_{u}' for u in units]}")
        key = given[0]
        v = _vec(d[key], n, f"{where}.{key}")
        n = len(v)
        unit = key.rsplit("_", 1)[1]
        rows.append(np.deg2rad(v) if unit == "deg" else v * 1e-3 if unit == "mm" else v)
    assert n is not None
    if not 1 <= n <= 12:
        raise ConfigError(f"{where}.theta", n, "from 1 to 12 joints")
    kinds = np.zeros(n)  # revolute joints unless "type" says otherwise
    if "type" in d:
        kinds = _vec(d["type"], n, f"{where}.type")
        if not np.all((kinds == 0.0) | (kinds == 1.0)):
            raise ConfigError(f"{where}.type", d["type"], f"{n} values, 0 (revolute) or 1 (prismatic)")
    rows.append(kinds)
    return np.vstack(rows)


def load_workspace(path: str | Path) -> Workspace:
    """The workspace of the ``[workspace]`` table of a TOML file (the default workspace if
    the file has none is refused: a file given as a workspace must describe one)."""
    from vfkit.errors import ConfigError
    from vfkit.fileio import read_toml

    p = Path(path)
    data = read_toml(p)
    if "workspace" not in data:
        raise ConfigError(f"{p}", sorted(data), "a file with a [workspace] table")
    return _from_file_table(data, p)


def _from_file_table(data: dict[str, Any], p: Path) -> Workspace:
    return workspace_from_table(data["workspace"], where=f"{p}: [workspace]", base_dir=p.parent)


def named_workspace(
    workspace_path: str | Path | None = None, config_path: str | Path | None = None
) -> Workspace | None:
    """The workspace ``--workspace FILE`` names, else the ``[workspace]`` table of the
    ``--config`` file if it has one; None when neither names one."""
    from vfkit.fileio import read_toml

    if workspace_path:
        return load_workspace(workspace_path)
    if config_path:
        data = read_toml(config_path)
        if "workspace" in data:
            return _from_file_table(data, Path(config_path))
    return None


def resolve_workspace(
    workspace_path: str | Path | None = None, config_path: str | Path | None = None
) -> Workspace:
    """``named_workspace``, else the default infant-thorax workspace."""
    ws = named_workspace(workspace_path, config_path)
    return ws if ws is not None else build_workspace()
