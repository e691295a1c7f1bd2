"""Adversarial test meshes for the mesh keep-out (docs/anatomy.md, "The generated suite").

Each mesh is a closed box whose top is a height field z = h(x, y) over [-W, W]^2 (the free
side above it, the box down to z = -T below its lowest point): a V-shaped crease of any
opening angle, a concave corner of two or three planes, a pyramid pit (four planes meeting
in a concave vertex), a piecewise-planar saddle (a concave crease crossing a convex ridge), a
smooth bowl and saddle (curved: every face its own plane), or a flat slab thinner than
``2 d_safe``. The grid holds every kink of a piecewise-planar h (its lines are grid lines or
diagonals of cells split in four), so the creases are sharp; a fine or a coarse spacing;
optionally small noise on the top's heights. Each mesh lists its features (a point, the
direction the free side lies in, and the direction along a crease or rim) for drives into
them. ``write_obj`` (float64) and ``write_stl`` (binary, float32 as every STL) write it.
SI units (m).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.quat import Array

#: the kinds ``generate_mesh`` draws from
KINDS = ("crease", "corner2", "corner3", "pit4", "saddle", "bowl", "smooth_saddle", "slab")
#: the kinds whose top is piecewise planar (their creases are exact in the mesh)
PLANAR = ("crease", "corner2", "corner3", "pit4", "saddle", "slab")


@dataclass(frozen=True)
class Feature:
    """A place to drive the tool into: ``point`` on the mesh, ``up`` the unit direction of
    its free side (the tool comes from there), ``along`` a unit direction along its crease or
    rim (zero for a vertex), ``kind`` 'crease', 'corner', 'vertex', 'rim', 'saddle', 'face'."""

    kind: str
    point: Array
    up: Array
    along: Array


@dataclass(frozen=True)
class GeneratedMesh:
    """A generated closed mesh (outward winding) with its features, in its local frame (m)."""

    name: str
    kind: str
    V: Array
    F: np.ndarray
    features: tuple[Feature, ...] = field(default_factory=tuple)
    #: the crease's opening angle (deg) for kind 'crease', else nan
    angle_deg: float = math.nan

    def placed(self, R: Array, origin: Array) -> GeneratedMesh:
        """The mesh and its features moved rigidly: x -> R x + origin."""
        feats = tuple(
            Feature(f.kind, fla.matvec(R, f.point) + origin, fla.matvec(R, f.up), fla.matvec(R, f.along))
            for f in self.features
        )
        V = fla.matmul(self.V, R.T) + origin
        return GeneratedMesh(self.name, self.kind, V, self.F, feats, self.angle_deg)


def _unit(v: Any) -> Array:
    return np.asarray(v, dtype=float) / fla.norm(v)


def _grid(half_m: float, step_m: float, breaks: list[float]) -> Array:
    """Grid coordinates over [-half, half]: a uniform spacing, with the kinks' coordinates
    (``breaks``) in it (grid points closer than a quarter step to one are dropped)."""
    n = max(2, int(round(2 * half_m / step_m)))
    u = np.linspace(-half_m, half_m, n + 1)
    b = np.array(sorted({round(x, 12) for x in breaks if -half_m < x < half_m}))
    if len(b):
        u = u[np.abs(u[:, None] - b[None, :]).min(axis=1) > 0.25 * step_m]
    return np.unique(np.concatenate([u, b, [-half_m, half_m]]))


def heightfield_box(
    h: Callable[[Array, Array], Any], xs: Array, *, bottom_m: float, crossed: bool = True,
    noise_m: float = 0.0,
    rng: np.random.Generator | None = None,
) -> tuple[Array, np.ndarray]:
    """A closed box: the top z = h(x, y) on the grid xs x xs (each cell split in four at its
    centre, or ``crossed`` False in two along alternating diagonals), vertical sides, a flat
    bottom at z = bottom_m; outward winding. ``noise_m``: N(0, noise) on the inner top heights."""
    n = len(xs)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    Z = np.array(h(X, Y), dtype=np.float64)
    if noise_m > 0.0 and rng is not None:
        Z[1:-1, 1:-1] += rng.normal(scale=noise_m, size=(n - 2, n - 2))
    V = [np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])]
    vid = np.arange(n * n).reshape(n, n)
    F: list[tuple[int, int, int]] = []
    nv = n * n
    if crossed:
        CX, CY = np.meshgrid(0.5 * (xs[:-1] + xs[1:]), 0.5 * (xs[:-1] + xs[1:]), indexing="ij")
        CZ = np.array(h(CX, CY), dtype=np.float64)
        if noise_m > 0.0 and rng is not None:
            CZ += rng.normal(scale=noise_m, size=CZ.shape)
        V.append(np.column_stack([CX.ravel(), CY.ravel(), CZ.ravel()]))
        cid = nv + np.arange((n - 1) ** 2).reshape(n - 1, n - 1)
        nv += (n - 1) ** 2
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = vid[i, j], vid[i + 1, j], vid[i + 1, j + 1], vid[i, j + 1]  # ccw from above
            if crossed:
                m = int(cid[i, j])
                F += [(a, b, m), (b, c, m), (c, d, m), (d, a, m)]
            elif (i + j) % 2 == 0:
                F += [(a, b, c), (a, c, d)]
            else:
                F += [(a, b, d), (b, c, d)]
    # the boundary of the top, counter-clockwise from above
    ring = ([vid[i, 0] for i in range(n - 1)] + [vid[n - 1, j] for j in range(n - 1)]
            + [vid[i, n - 1] for i in range(n - 1, 0, -1)] + [vid[0, j] for j in range(n - 1, 0, -1)])
    top = np.concatenate(V)
    bot = top[ring].copy()
    bot[:, 2] = bottom_m
    b0 = nv
    bc = nv + len(ring)
    allV = np.vstack([top, bot, [[0.0, 0.0, bottom_m]]])
    k = len(ring)
    for i in range(k):
        t0, t1 = ring[i], ring[(i + 1) % k]
        s0, s1 = b0 + i, b0 + (i + 1) % k
        F += [(t1, t0, s0), (t1, s0, s1)]  # the side, outward
        F += [(s1, s0, bc)]  # the bottom, facing down
    return allV, np.array(F, dtype=np.int64)


def _feature_list(kind: str, p: dict[str, float]) -> list[Feature]:
    """The features of a generated top (local frame), from its parameters."""
    z = np.array([0.0, 0.0, 1.0])
    ex, ey = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    out: list[Feature] = []
    if kind == "crease":
        half = math.radians(p["angle"]) / 2
        xr = p["depth"] * math.tan(half)
        out.append(Feature("crease", np.array([0.0, 0.0, -p["depth"]]), z, ey))
        for s in (-1.0, 1.0):
            up = _unit(z + s * ex * math.tan(0.5 * (math.pi / 2 - half)))
            out.append(Feature("rim", np.array([s * xr, 0.0, 0.0]), up, ey))
    elif kind == "corner2":
        x0 = -p["depth"] / p["slope"]
        wall = _unit([-p["slope"], 0.0, 1.0])
        out.append(Feature("crease", np.array([x0, 0.0, -p["depth"]]), _unit(z + wall), ey))
        out.append(Feature("rim", np.zeros(3), _unit(z + wall), ey))
    elif kind == "corner3":
        x0 = -p["depth"] / p["slope"]
        w1, w2 = _unit([-p["slope"], 0.0, 1.0]), _unit([0.0, -p["slope"], 1.0])
        out.append(Feature("corner", np.array([x0, x0, -p["depth"]]), _unit(z + w1 + w2), np.zeros(3)))
        out.append(Feature("crease", np.array([0.5 * x0, 0.5 * x0, -0.5 * p["depth"]]), _unit(w1 + w2),
                           _unit([1.0, 1.0, p["slope"]])))
        out.append(Feature("crease", np.array([x0, 0.5 * x0, -p["depth"]]), _unit(z + w1), ey))
    elif kind == "pit4":
        out.append(Feature("vertex", np.array([0.0, 0.0, -p["depth"]]), z, np.zeros(3)))
        r = p["depth"] / p["slope"]
        mid = np.array([0.5 * r, 0.5 * r, -0.5 * p["depth"]])
        out.append(Feature("crease", mid, z, _unit([1.0, 1.0, 0.0])))
        out.append(Feature("rim", np.array([r, 0.0, 0.0]), _unit(z + _unit([-p["slope"], 0.0, 1.0])), ey))
    elif kind == "saddle":
        out.append(Feature("saddle", np.zeros(3), z, ey))
        out.append(Feature("crease", np.array([0.0, 3e-3, -p["b"] * 3e-3]), z, ey))
    elif kind == "bowl":
        out.append(Feature("vertex", np.array([0.0, 0.0, -p["depth"]]), z, ex))
        out.append(Feature("rim", np.array([p["r"], 0.0, 0.0]), _unit(z + ex), ey))
    elif kind == "smooth_saddle":
        out.append(Feature("saddle", np.zeros(3), z, _unit([1.0, 1.0, 0.0])))
    else:  # slab
        out.append(Feature("face", np.zeros(3), z, ex))
        out.append(Feature("rim", np.array([p["half"], 0.0, 0.0]), _unit(z + ex), ey))
        out.append(Feature("rim", np.array([p["half"], 0.0, -p["thick"]]), _unit(ex - z), ey))
    return out


def _top(kind: str, rng: np.random.Generator, half: float, d_safe: float
         ) -> tuple[Callable[[Array, Array], Any], list[float], dict[str, float]]:
    """The height function of a top, its kinks' grid coordinates and its parameters."""
    p: dict[str, float] = {}
    if kind == "crease":
        p["angle"] = float(rng.uniform(20.0, 170.0))
        t = math.tan(math.radians(p["angle"]) / 2)
        p["depth"] = min(float(rng.uniform(4e-3, 9e-3)), 0.6 * half / t)
        xr = p["depth"] * t
        return (lambda X, Y: np.minimum(0.0, -p["depth"] + np.abs(X) / t)), [0.0, -xr, xr], p
    if kind in ("corner2", "corner3", "pit4"):
        p["slope"] = float(rng.uniform(0.3, 3.0))
        p["depth"] = min(float(rng.uniform(4e-3, 9e-3)), 0.5 * half * p["slope"])
        s, dep = p["slope"], p["depth"]
        x0 = -dep / s
        if kind == "corner2":
            return (lambda X, Y: np.clip(s * X, -dep, 0.0)), [x0, 0.0], p
        if kind == "corner3":
            return (lambda X, Y: np.clip(np.maximum(s * X, s * Y), -dep, 0.0)), [x0, 0.0], p
        pit = lambda X, Y: np.minimum(0.0, np.maximum(s * np.abs(X), s * np.abs(Y)) - dep)  # noqa: E731
        return pit, [0.0, x0, -x0], p
    if kind == "saddle":
        p["a"], p["b"] = float(rng.uniform(0.2, 2.0)), float(rng.uniform(0.2, 2.0))
        a, b = p["a"], p["b"]
        return (lambda X, Y: np.clip(b * np.abs(X) - a * np.abs(Y), -8e-3, 8e-3)), [0.0], p
    if kind == "bowl":
        p["r"] = float(rng.uniform(0.4, 0.8)) * half
        p["depth"] = float(rng.uniform(3e-3, 8e-3))
        r, dep = p["r"], p["depth"]
        return (lambda X, Y: np.minimum(0.0, dep * ((X * X + Y * Y) / (r * r) - 1.0))), [], p
    if kind == "smooth_saddle":
        p["c"] = float(rng.uniform(20.0, 60.0))
        return (lambda X, Y: np.clip(p["c"] * X * Y, -8e-3, 8e-3)), [], p
    p["thick"] = float(rng.uniform(0.6, 1.9)) * d_safe
    p["half"] = half
    return (lambda X, Y: np.zeros_like(X)), [], p


def generate_mesh(seed: int, *, kind: str | None = None, d_safe_m: float = 0.002,
                  fine: bool | None = None, noise: bool | None = None) -> GeneratedMesh:
    """One adversarial mesh from ``seed`` (kind, tessellation and noise drawn unless given)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 40961]))
    kind = kind if kind is not None else str(rng.choice(KINDS))
    if kind not in KINDS:
        raise ValueError(f"kind {kind!r}: one of {KINDS}")
    fine = bool(rng.random() < 0.5) if fine is None else fine
    noise = bool(rng.random() < 0.3) if noise is None else noise
    half = float(rng.uniform(12e-3, 18e-3))
    h, breaks, p = _top(kind, rng, half, d_safe_m)
    if kind not in PLANAR:
        fine = True  # a curved top needs its faces small
    step = float(rng.uniform(0.7e-3, 1.3e-3)) if fine else float(rng.uniform(3e-3, 8e-3))
    xs = _grid(half, step, breaks)
    crossed = kind in ("corner3", "pit4") or bool(rng.random() < 0.5)
    lowest = -p.get("depth", 8e-3) if kind != "slab" else 0.0
    bottom = -p["thick"] if kind == "slab" else lowest - float(rng.uniform(4e-3, 10e-3))
    V, F = heightfield_box(h, xs, bottom_m=bottom, crossed=crossed, noise_m=2e-6 if noise else 0.0, rng=rng)
    name = f"{kind}-{seed}-{'fine' if fine else 'coarse'}{'-noisy' if noise else ''}"
    feats = tuple(_feature_list(kind, p))
    return GeneratedMesh(name, kind, V, F, feats, p.get("angle", math.nan))


def random_rotation(rng: np.random.Generator) -> Array:
    """A uniformly random rotation matrix."""
    q = rng.normal(size=4)
    w, x, y, z = q / fla.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def write_obj(path: str | Path, V: Array, F: np.ndarray, *, scale: float = 1.0) -> Path:
    """An OBJ of the mesh, float64 coordinates (round-trip repr) times ``scale``."""
    p = Path(path)
    Vs = np.asarray(V, dtype=np.float64) * scale
    p.write_text("".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in Vs.tolist())
                 + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in np.asarray(F).tolist()))
    return p


def write_stl(path: str | Path, V: Array, F: np.ndarray, *, scale: float = 1.0) -> Path:
    """A binary STL of the mesh: per facet its normal and three vertices as float32 (times
    ``scale``: 1000 for a file in mm), as a CAD or segmentation tool writes it."""
    p = Path(path)
    tri = (np.asarray(V, dtype=np.float64) * scale)[np.asarray(F)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(fla.row_norms(n), 1e-300)[:, None]
    rec = np.zeros(len(tri), dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")]))
    rec["n"] = n
    rec["v"] = tri
    with p.open("wb") as fh:
        fh.write(b"vfkit generated mesh".ljust(80, b" "))
        fh.write(np.uint32(len(tri)).tobytes())
        fh.write(rec.tobytes())
    return p
