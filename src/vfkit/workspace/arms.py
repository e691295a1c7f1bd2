"""An arm's table of the ``[workspace]`` TOML table (``[workspace.R1]``, ``[workspace.R2]``) as an
``ArmPlacement``: its points and base, its kinematics (``dh``, ``mdh`` or ``urdf``), its joint
limits and seeds in their units, its instrument (docs/toml.md, "The arms").
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.chain import Chain, with_tool_offset
from vfkit.errors import ConfigError
from vfkit.quat import Array
from vfkit.robots import Instrument
from vfkit.workspace.build import ArmPlacement
from vfkit.workspace.keys import _ARM_KEYS, _DH_KEYS, _INSTRUMENT_KEYS, _check_keys, _num, _vec


def _instrument(table: Any, where: str) -> Instrument:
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
        kw["chain"] = Chain.from_mdh(_dh(a["mdh"], f"{where}.mdh"), source=f"{where}.mdh")
    elif "urdf" in a:
        kw["chain"] = _urdf_chain(a, where, base_dir)
    for key in ("base_link", "tip_link"):
        if key in a and "urdf" not in a:
            raise ConfigError(f"{where}.{key}", a[key], "given with urdf only")
    if "tool_offset_mm" in a:
        if "chain" not in kw:
            raise ConfigError(f"{where}.tool_offset_mm", a["tool_offset_mm"], "given with mdh or urdf only")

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
