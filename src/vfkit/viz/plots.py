"""Report figures: R2's tooltip path about R1's shaft, with the guide cylinder.

Positions are given in R1's shaft frame (m): z along R1's shaft (tip-pointing), origin at
R1's tooltip, so the guide cylinder is the surface x^2 + y^2 = r_guide^2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError
from vfkit.quat import Array


def to_shaft_frame(points: Array, t1: Array, l1: Array, ref: Array | None = None) -> Array:
    """World points (N x 3) into R1's shaft frame at each instant (t1, l1 of N x 3 or 3,)."""
    p = np.atleast_2d(points) - np.atleast_2d(t1)
    z = np.atleast_2d(l1) / np.linalg.norm(np.atleast_2d(l1), axis=1, keepdims=True)
    r = np.array([0.0, 0.0, 1.0]) if ref is None else np.asarray(ref, dtype=float)
    x = r - (z @ r)[:, None] * z
    bad = np.linalg.norm(x, axis=1) < 1e-9
    x[bad] = np.cross(z[bad], [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.column_stack((np.sum(p * x, 1), np.sum(p * y, 1), np.sum(p * z, 1)))


def plot_loop_3d(
    path_shaft_frame_m: Array,
    *,
    r_guide_m: float,
    d_min_m: float | None = None,
    d_max_m: float | None = None,
    r_max_m: float | None = None,
    ax: Any = None,
    out: str | Path | None = None,
    title: str = "R2 tooltip about R1's shaft",
) -> Any:
    """3D view (mm) of the path, R1's shaft, the guide cylinder and, if given, the LVF."""
    import matplotlib

    if out is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    P = np.asarray(path_shaft_frame_m, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or not np.isfinite(P).all():
        raise ConfigError("path_shaft_frame_m", getattr(P, "shape", None), "a finite (N, 3) array in m")
    if ax is None:
        fig = plt.figure(figsize=(5.5, 5.0))
        ax = fig.add_subplot(projection="3d")
    P_mm = 1e3 * P
    z_lo = min(P_mm[:, 2].min(), 1e3 * d_min_m if d_min_m is not None else 0.0) - 2
    z_hi = max(P_mm[:, 2].max(), 1e3 * d_max_m if d_max_m is not None else 0.0) + 2
    th = np.linspace(0, 2 * np.pi, 60)
    zz = np.linspace(z_lo, z_hi, 2)
    T, Z = np.meshgrid(th, zz)
    rg = 1e3 * r_guide_m
    ax.plot_surface(rg * np.cos(T), rg * np.sin(T), Z, color="gold", alpha=0.25, linewidth=0)
    if r_max_m is not None:
        ax.plot_wireframe(1e3 * r_max_m * np.cos(T), 1e3 * r_max_m * np.sin(T), Z, color="royalblue",
                          alpha=0.3, rstride=1, cstride=6)
    for d in (d_min_m, d_max_m):
        if d is not None and r_max_m is not None:
            ax.plot(1e3 * r_max_m * np.cos(th), 1e3 * r_max_m * np.sin(th), 1e3 * d, color="royalblue")
    ax.plot([0, 0], [0, 0], [z_lo - 20, 0], color="gray", linewidth=4, label="R1 shaft")
    ax.plot(P_mm[:, 0], P_mm[:, 1], P_mm[:, 2], color="crimson", linewidth=1.5, label="R2 tooltip")
    ax.scatter(*P_mm[0], color="crimson", s=15)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("along R1's shaft (mm)")
    ax.set_title(title)
    ax.legend(loc="upper left")
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        ax.figure.savefig(out, dpi=150, bbox_inches="tight")
    return ax
