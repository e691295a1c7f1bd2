"""The workspace a ``[workspace]`` TOML table describes (``workspace_from_table``; millimetres
and degrees at this edge, SI inside), and the workspace a file or the command line names
(``load_workspace``, ``named_workspace``, ``resolve_workspace``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.anatomy import Thorax
from vfkit.controller.servo import servo_from_table
from vfkit.errors import ConfigError
from vfkit.fileio import read_toml
from vfkit.quat import Array
from vfkit.workspace.arms import _arm, _instrument
from vfkit.workspace.build import Workspace, build_workspace
from vfkit.workspace.keys import _THORAX_KEYS, _TOP_KEYS, _check_keys, _num, _vec
from vfkit.workspace.record import with_servos


def workspace_from_table(
    table: Any, *, where: str = "workspace", base_dir: str | Path | None = None
) -> Workspace:
    """The workspace a ``[workspace]`` TOML table describes (millimetres and degrees at this
    edge, SI inside); every key is optional and defaults to the paper's infant-thorax set-up.
    A relative ``anatomy_mesh`` path is taken from ``base_dir`` (the TOML file's folder).
    Errors name the table and field (``where``), the value and what is allowed."""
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
        kw["thorax"] = _thorax(t["thorax"], f"{where}.thorax")
    if "instrument" in t:
        kw["instrument"] = _instrument(t["instrument"], f"{where}.instrument")
    if "anatomy_mesh" in t:
        kw["anatomy_mesh"] = _anatomy_mesh(t["anatomy_mesh"], f"{where}.anatomy_mesh", base_dir)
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


def _thorax(table: Any, where: str) -> Thorax:
    """The ``[workspace.thorax]`` table: the cavity's centre and semi-axes, its ribs."""
    th = _check_keys(table, _THORAX_KEYS, where)
    d = Thorax()
    axes = d.semi_axes
    if "semi_axes_mm" in th:
        axes = _vec(th["semi_axes_mm"], 3, f"{where}.semi_axes_mm", 1e-3)
    if np.any(axes <= 0):
        raise ConfigError(f"{where}.semi_axes_mm", (axes * 1e3).tolist(), "three lengths > 0 mm")
    rib_count = th.get("rib_count", d.rib_count)
    if isinstance(rib_count, bool) or not isinstance(rib_count, int) or not 0 <= rib_count <= 20:
        raise ConfigError(f"{where}.rib_count", rib_count, "an integer from 0 to 20")
    rib_r = d.rib_radius_m
    if "rib_radius_mm" in th:
        rib_r = _num(th["rib_radius_mm"], f"{where}.rib_radius_mm") * 1e-3
    if not 0 < rib_r < 0.02:
        raise ConfigError(f"{where}.rib_radius_mm", rib_r * 1e3, "a radius in (0, 20) mm")
    return Thorax(
        _vec(th["center_mm"], 3, f"{where}.center_mm", 1e-3) if "center_mm" in th else d.center,
        axes, rib_count, rib_r,
    )


def _anatomy_mesh(mesh: Any, where: str, base_dir: str | Path | None) -> str:
    """The ``anatomy_mesh`` file, a relative path taken from ``base_dir``: its absolute path."""
    if not isinstance(mesh, str) or not mesh:
        raise ConfigError(where, mesh, "a path to an .stl or .obj file")
    p = Path(mesh)
    if not p.is_absolute() and base_dir is not None:
        p = Path(base_dir) / p
    if not p.is_file() or p.suffix.lower() not in (".stl", ".obj"):
        raise ConfigError(where, mesh, f"an existing .stl or .obj file (looked for {p})")
    return str(p.resolve())


def _arm_servo(arm: Any, where: str) -> Any:
    """The ``servo`` table of an arm's table (None when absent)."""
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


def load_workspace(path: str | Path) -> Workspace:
    """The workspace of the ``[workspace]`` table of a TOML file (the default workspace if
    the file has none is refused: a file given as a workspace must describe one)."""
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
