"""Meshes by name: the thorax (an icosphere on the cavity's ellipsoid) and STL/OBJ files."""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.constraints.mesh.trimesh import TriMesh
from vfkit.errors import ConfigError
from vfkit.quat import Array


# -- loading ----------------------------------------------------------------------------------------
def icosphere(level: int) -> tuple[Array, np.ndarray]:
    """A unit icosphere (outward winding), ``level`` subdivisions (20 * 4^level faces)."""
    t = (1.0 + math.sqrt(5.0)) / 2.0
    V = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    F = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(v, dtype=float) / math.sqrt(1.0 + t * t) for v in V]
    faces = [tuple(f) for f in F]
    def midpoint(mid: dict[tuple[int, int], int], i: int, j: int) -> int:
        k = (min(i, j), max(i, j))
        if k not in mid:
            m = verts[i] + verts[j]
            verts.append(m / math.sqrt(float((m * m).sum())))
            mid[k] = len(verts) - 1
        return mid[k]

    for _ in range(level):
        mid: dict[tuple[int, int], int] = {}
        nf: list[tuple[int, ...]] = []
        for a, b, c in faces:
            ab, bc, ca = midpoint(mid, a, b), midpoint(mid, b, c), midpoint(mid, c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = nf
    return np.array(verts), np.array(faces, dtype=np.int64)


#: the thorax as a mesh: an icosphere of this level (1280 faces) on the cavity's ellipsoid
THORAX_LEVEL = 3


@lru_cache(maxsize=8)
def _thorax_mesh(center: tuple[float, ...], axes: tuple[float, ...], level: int) -> TriMesh:
    V, F = icosphere(level)
    V = V * np.array(axes) + np.array(center)
    return TriMesh(V, F, "thorax", "inside")


def thorax_mesh(workspace: Any = None, level: int = THORAX_LEVEL) -> TriMesh:
    """The thorax cavity's ellipsoid (``workspace.thorax``, else the default ``Thorax``) as a
    closed mesh whose free side is its inside (the ribs are not in it)."""
    from vfkit.anatomy import Thorax

    th = workspace.thorax if workspace is not None else Thorax()
    return _thorax_mesh(tuple(th.center.tolist()), tuple(th.semi_axes.tolist()), int(level))


@lru_cache(maxsize=16)
def _file_mesh(path: str, mtime: float, units: str, side: str) -> TriMesh:
    from vfkit.anatomy import load_mesh

    V, F = load_mesh(path, units=units)
    m = TriMesh(V, F, path, side)
    if m.report.degenerate_faces:
        import logging

        logging.getLogger("vfkit").warning("mesh.file %s: %d degenerate faces (zero area) dropped",
                                           path, m.report.degenerate_faces)
    return m


def load_trimesh(file: str, *, units: str = "m", side: str = "outside", workspace: Any = None) -> TriMesh:
    """A mesh by name: ``"thorax"`` (``thorax_mesh``) or an STL/OBJ file, checked (MeshReport)."""
    if file == "thorax":
        if side != "inside":
            raise ConfigError("mesh.side", side, '"inside" for the thorax (the tools are in the cavity)')
        return thorax_mesh(workspace)
    p = Path(file)
    if p.suffix.lower() not in (".stl", ".obj"):
        raise ConfigError("mesh.file", file, '"thorax" or an .stl / .obj file')
    if not p.is_file():
        raise ConfigError("mesh.file", file, '"thorax" or an existing .stl / .obj file')
    if units not in ("m", "mm"):
        raise ConfigError("mesh.units", units, '"m" or "mm" (the file\'s unit)')
    return _file_mesh(str(p.resolve()), p.stat().st_mtime, units, side)


def mesh_file_from(path: Path, spec: dict[str, Any]) -> dict[str, Any]:
    """A ``[[X.constraints]]`` mesh table's relative ``file`` taken from the folder of the TOML
    file ``path`` (as the workspace's ``anatomy_mesh`` is); "thorax", an absolute path or a
    table not read from a file unchanged."""
    f = spec.get("file")
    if not isinstance(f, str) or f == "thorax" or Path(f).is_absolute() or not path.is_file():
        return spec
    return {**spec, "file": str(path.parent / f)}
