"""The ``[workspace]`` TOML table's keys (docs/toml.md, "The workspace table") and the checks
of its values: a table of known keys, a finite number, a vector of n numbers (scaled to SI).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vfkit.errors import ConfigError, did_you_mean
from vfkit.quat import Array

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
    if not isinstance(table, dict):
        raise ConfigError(where, table, "a table")
    for k in table:
        if k not in known:
            hint = did_you_mean(k, known)
            raise ConfigError(f"{where}.{k}", table[k], f"a known key{hint}: {sorted(known)}")
    return table


def _num(v: Any, where: str, what: str = "a finite number") -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise ConfigError(where, v, what)
    return float(v)


def _vec(v: Any, n: int | None, where: str, scale: float = 1.0) -> Array:
    what = f"{n} finite numbers" if n else "a list of finite numbers"
    if not isinstance(v, list) or (n is not None and len(v) != n) or not v:
        raise ConfigError(where, v, what)
    return np.array([_num(x, where, what) for x in v]) * scale
