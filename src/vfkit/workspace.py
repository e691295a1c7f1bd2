"""The infant-thorax workspace geometry: cavity, entry points, robot bases, start pose.

Pure geometry (no MuJoCo): ``scene.py`` builds the MuJoCo model from it. World frame:
origin at the suture site, z up, x from R1's side to R2's side. Millimetres never appear.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from vfkit.ik import solve_tip_direction
from vfkit.quat import Array, axis_angle
from vfkit.robots import Instrument, Robot


def _unit(v: ArrayLike) -> Array:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class Thorax:
    """An ellipsoidal infant thoracic cavity (semi-axes in m) centred at ``center``.

    Default 45 x 35 x 30 mm semi-axes: 4/3 pi abc = 198 cm^3, inside the 200 cm^3 of a
    "constrained workspace" (paper Section I).
    """

    center: Array = field(default_factory=lambda: np.array([0.0, 0.0, 0.008]))
    semi_axes: Array = field(default_factory=lambda: np.array([0.045, 0.035, 0.030]))
    rib_count: int = 7
    rib_radius_m: float = 0.0025

    @property
    def volume_m3(self) -> float:
        a, b, c = self.semi_axes
        return float(4.0 / 3.0 * np.pi * a * b * c)

    def wall_point(self, origin: Array, direction: Array) -> Array:
        """Where the ray origin + s direction (s > 0) leaves the ellipsoid."""
        o = (np.asarray(origin, dtype=float) - self.center) / self.semi_axes
        d = np.asarray(direction, dtype=float) / self.semi_axes
        a = d @ d
        b = 2 * o @ d
        c = o @ o - 1.0
        s = (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)
        return np.asarray(origin, dtype=float) + s * np.asarray(direction, dtype=float)

    def inside(self, p: Array) -> bool:
        o = (np.asarray(p, dtype=float) - self.center) / self.semi_axes
        return bool(o @ o <= 1.0)


@dataclass(frozen=True)
class Workspace:
    """Both arms, their entry points and the computed start configuration."""

    robots: tuple[Robot, Robot]
    entry_points: tuple[Array, Array]
    suture_site: Array
    thorax: Thorax
    q0: Array  # 12, start configuration
    shaft_directions: tuple[Array, Array]


#: Shaft directions (tip-pointing) at the start: R1 enters from the left lateral chest wall,
#: R2 from the right, both tilted down; 112 degrees apart, so that R2 can loop around R1's
#: tip with its shaft passing beyond it (docs/controller.md, discrete time, "looping needs segments").
DEFAULT_DIRECTIONS = (_unit([1.0, 0.3, -0.6]), _unit([-1.0, 0.3, -0.6]))


def build_workspace(
    *,
    thorax: Thorax | None = None,
    instrument: Instrument | None = None,
    directions: tuple[Array, Array] = DEFAULT_DIRECTIONS,
    r2_offset: Array | None = None,
    base_distance_m: float = 0.42,
) -> Workspace:
    """Place both VS050 bases, the entry points and solve the start configuration.

    R1's tooltip is at the suture site (world origin); R2's tooltip is beside it, 10 mm
    from R1's shaft (on the guidance cylinder) by default, ``r2_offset`` otherwise.
    """
    thorax = thorax or Thorax()
    instrument = instrument or Instrument()
    site = np.zeros(3)
    l1, l2 = (_unit(d) for d in directions)
    if r2_offset is None:
        # perpendicular to l1, toward R2's side and slightly ahead along l1
        side = _unit(np.cross(l1, [0.0, 1.0, 0.0]))
        if side @ np.array([1.0, 0.0, 0.0]) < 0:
            side = -side
        r2_offset = 0.010 * _unit(np.cross(np.cross(l1, side), l1)) + 0.003 * l1
    tip2 = site + np.asarray(r2_offset, dtype=float)
    entries = (thorax.wall_point(site, -l1), thorax.wall_point(tip2, -l2))
    robots = []
    qs = []
    for l, tip, name in ((l1, site, "R1"), (l2, tip2, "R2")):
        # base on the floor beside the patient, rotated to face the entry point
        flange = tip - instrument.length_m * l
        horiz = _unit([flange[0] - tip[0], flange[1] - tip[1], 0.0])
        base = flange + base_distance_m * horiz
        base[2] = -0.40
        yaw = float(np.arctan2(-horiz[1], -horiz[0]))
        robot = Robot(name, base, axis_angle([0, 0, 1], yaw), instrument)
        q_seed = np.array([0.0, 0.3, 1.2, 0.0, 0.8, 0.0])
        qs.append(solve_tip_direction(robot, tip=tip, direction=l, q0=q_seed))
        robots.append(robot)
    return Workspace(
        robots=(robots[0], robots[1]),
        entry_points=(entries[0], entries[1]),
        suture_site=site,
        thorax=thorax,
        q0=np.concatenate(qs),
        shaft_directions=(l1, l2),
    )


def workspace_to_dict(ws: Workspace) -> dict[str, Any]:
    """The workspace as plain data (SI), as trial logs record it (``workspace_from_dict``)."""
    return {
        "robots": [
            {
                "name": r.name, "base_position_m": r.base_position.tolist(),
                "base_rotation": r.base_rotation.tolist(), "dh": np.asarray(r.dh, dtype=float).tolist(),
                "q_min_rad": r.q_min.tolist(), "q_max_rad": r.q_max.tolist(),
                "q_dot_max_rad_s": r.q_dot_max.tolist(),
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
    }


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
        )
    except (KeyError, IndexError, TypeError) as exc:
        raise ConfigError(
            where, "<recorded workspace>", f"the fields workspace_to_dict writes ({exc!r})"
        ) from None
