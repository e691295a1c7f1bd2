"""The anatomy as geometry: the infant thoracic cavity (``Thorax``, an ellipsoid) and the
mesh files (STL, OBJ) a user's own anatomy comes in (``load_mesh``).

Pure geometry and file reading, below everything that uses them: the workspace
(``vfkit.workspace``), the mesh keep-out (``vfkit.constraints.mesh``) and the MuJoCo scene
(``vfkit.mjscene``). SI units (m) inside.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vfkit import fixedla as fla
from vfkit.errors import ConfigError, InputFormatError
from vfkit.quat import Array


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

    def wall_point(self, origin: Array, direction: Array) -> Array:
        """Where the ray origin + s direction (s > 0) leaves the ellipsoid."""
        o = (np.asarray(origin, dtype=float) - self.center) / self.semi_axes
        d = np.asarray(direction, dtype=float) / self.semi_axes
        a = fla.dot(d, d)
        b = 2 * fla.dot(o, d)
        c = fla.dot(o, o) - 1.0
        s = (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)
        return np.asarray(origin, dtype=float) + s * np.asarray(direction, dtype=float)

    def inside(self, p: Array) -> bool:
        o = (np.asarray(p, dtype=float) - self.center) / self.semi_axes
        return bool(fla.dot(o, o) <= 1.0)


#: a mesh file's units (``load_mesh``'s ``units``, the workspace's ``mesh_units``): metres per unit
MESH_UNITS = {"m": 1.0, "mm": 1e-3}


def _read_obj(p: Path, raw: bytes) -> tuple[Array, np.ndarray]:
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    if b"\0" in raw:
        at = raw[: raw.index(b"\0")].count(b"\n") + 1
        raise InputFormatError(str(p), at, "a NUL byte: binary data, not an OBJ (text) mesh")
    for ln, line in enumerate(raw.decode(errors="replace").splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        try:
            if parts[0] == "v":
                if len(parts) < 4:
                    raise ValueError("a vertex needs x y z")
                verts.append([float(x) for x in parts[1:4]])
            elif parts[0] == "f":
                idx = [int(x.split("/")[0]) for x in parts[1:]]
                if len(idx) < 3:
                    raise ValueError("a face needs 3 vertices or more")
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
        except (ValueError, IndexError):
            reason = f"not an OBJ vertex or face line: {line.strip()[:80]!r}"
            raise InputFormatError(str(p), ln, reason) from None
    return np.array(verts, dtype=float).reshape(-1, 3), np.array(faces, dtype=np.int64).reshape(-1, 3)


def _read_stl(p: Path, raw: bytes) -> tuple[Array, np.ndarray]:
    n = int(np.frombuffer(raw[80:84], dtype="<u4")[0]) if len(raw) >= 84 else -1
    if n >= 0 and len(raw) == 84 + 50 * n:
        rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
        tri = np.frombuffer(raw[84:], dtype=rec, count=n)["v"].astype(float)
        return tri.reshape(-1, 3), np.arange(3 * n, dtype=np.int64).reshape(-1, 3)
    if not raw.lstrip().startswith(b"solid") or b"\0" in raw:
        if n >= 0:
            raise InputFormatError(
                str(p), 0, f"not a whole binary STL: its header counts {n} triangles ({84 + 50 * n} bytes), "
                f"the file has {len(raw)} bytes (truncated or damaged?), and it is no ASCII STL "
                "('solid ...')",
            )
        raise InputFormatError(
            str(p), 0, f"{len(raw)} bytes: too short for a binary STL (an 84-byte header) and no ASCII STL "
            "('solid ...')",
        )
    pts = []
    for ln, line in enumerate(raw.decode(errors="replace").splitlines(), 1):
        parts = line.split()
        if parts and parts[0] == "vertex":
            try:
                if len(parts) != 4:
                    raise ValueError
                pts.append([float(x) for x in parts[1:4]])
            except ValueError:
                reason = f"not an STL vertex line (vertex x y z): {line.strip()[:80]!r}"
                raise InputFormatError(str(p), ln, reason) from None
    if not pts:
        raise InputFormatError(str(p), 0, "an ASCII STL without a single 'vertex' line")
    if len(pts) % 3:
        raise InputFormatError(
            str(p), 0, f"{len(pts)} vertex lines, not 3 per facet (an ASCII STL cut short?)"
        )
    return np.array(pts, dtype=float), np.arange(len(pts), dtype=np.int64).reshape(-1, 3)


def load_mesh(path: str | Path, *, units: str = "m") -> tuple[Array, np.ndarray]:
    """Vertices (world frame, m) and triangles (F x 3 indices) of an STL or OBJ file. A
    damaged file is an ``InputFormatError`` naming it (and the line) and what is wrong."""
    p = Path(path)
    if p.suffix.lower() not in (".stl", ".obj"):
        raise ConfigError("anatomy_mesh", str(p), "an .stl or .obj file")
    if not p.is_file():
        raise ConfigError("anatomy_mesh", str(p), "an existing file")
    if units not in MESH_UNITS:
        raise ConfigError("mesh_units", units, f"one of {sorted(MESH_UNITS)}")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputFormatError(str(p), 0, f"cannot be read ({exc.strerror})") from None
    if not raw.strip():
        raise InputFormatError(str(p), 0, "the file is empty: an STL or OBJ mesh is needed")
    verts, faces = _read_obj(p, raw) if p.suffix.lower() == ".obj" else _read_stl(p, raw)
    if len(faces) == 0:
        raise InputFormatError(
            str(p), 0, f"no triangles ({len(verts)} vertices): a mesh with faces is needed"
        )
    if faces.min() < 0 or faces.max() >= len(verts):
        out = (faces < 0) | (faces >= len(verts))
        k = int(np.flatnonzero(out.any(axis=1))[0])
        v = int(faces[k][out[k]][0])
        raise InputFormatError(
            str(p), 0, f"triangle {k + 1} uses vertex {v + 1 if v >= 0 else v}, the file has {len(verts)} "
            f"vertices (indices from 1 to {len(verts)})",
        )
    if not np.isfinite(verts).all():
        k = int(np.flatnonzero(~np.isfinite(verts).all(axis=1))[0])
        raise InputFormatError(str(p), 0, f"vertex {k + 1} = {verts[k].tolist()} is not finite (NaN or inf)")
    return verts * MESH_UNITS[units], faces
