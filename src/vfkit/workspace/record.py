"""The workspace as plain data (SI), as trial logs record it: ``workspace_to_dict`` and
``workspace_from_dict`` (errors name the field); the arms' servo models (``has_servo``,
``servo_models``, ``with_servos``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vfkit.anatomy import Thorax
from vfkit.chain import Chain, ChainJoint
from vfkit.controller.servo import SERVO_PRESETS, servo_from_table, servo_to_table
from vfkit.errors import ConfigError
from vfkit.quat import Array
from vfkit.robots import Instrument, Robot
from vfkit.workspace.build import Workspace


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
    ideal = SERVO_PRESETS["ideal"]
    if ws.servos is None:
        return ideal, ideal
    return tuple(m or ideal for m in ws.servos)  # type: ignore[return-value]


def _servo_dict(m: Any) -> dict[str, Any] | None:
    return None if m is None else servo_to_table(m)


def with_servos(ws: Workspace, servos: Any) -> Workspace:
    """``ws`` with these servo models (one per arm, or one for both; None: ideal)."""
    import dataclasses

    if servos is not None and not isinstance(servos, (tuple, list)):
        servos = (servos, servos)
    return dataclasses.replace(ws, servos=None if servos is None else tuple(servos))


def workspace_from_dict(d: Any, *, where: str = "workspace") -> Workspace:
    """The workspace ``workspace_to_dict`` wrote; errors name the field."""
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
    if v is None:
        return None
    return tuple(  # type: ignore[return-value]
        None if t is None else servo_from_table(t, where=f"{where}.servos[{i}]") for i, t in enumerate(v[:2])
    )
