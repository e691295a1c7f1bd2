"""Report figures: R2's tooltip path about R1's shaft, with the guide cylinder.

Positions are given in R1's shaft frame (m): z along R1's shaft (tip-pointing), origin at
R1's tooltip, so the guide cylinder is the surface x^2 + y^2 = r_guide^2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError
from vfkit.fileio import save_figure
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


#: what the elements of ``plot_loop_3d`` are (a figure caption)
LOOP_CAPTION = (
    "Guide cylinder (gold): the surface the guide error is measured to; in a condition with the TGC "
    "(trajectory guidance) the controller and the master force pull R2's tooltip onto it.\n"
    "LVF (looping virtual fixture, blue): R2's tooltip is kept inside the cylinder r_max about R1's "
    "shaft and between the two planes across it (rings), so the loop stays around R1's shaft."
)


def loop_limits(
    paths_mm: list[Array], radii_mm: list[float], z_marks_mm: list[float], margin_mm: float = 2.0
) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """Axis limits (mm) that hold every path, cylinder radius and plane height given: one
    scale for several panels (x and y centred on R1's shaft, the same span)."""
    extents = [float(np.abs(P[:, :2]).max()) for P in paths_mm if len(P)] + [float(x) for x in radii_mm]
    r = max(extents, default=1.0)
    r = max(r, 1.0) + margin_mm
    zs = [float(z) for P in paths_mm if len(P) for z in (P[:, 2].min(), P[:, 2].max())]
    zs += [float(z) for z in z_marks_mm]
    z_lo, z_hi = (min(zs), max(zs)) if zs else (-1.0, 1.0)
    return (-r, r), (-r, r), (z_lo - margin_mm, z_hi + margin_mm)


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
    limits: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] | None = None,
    tgc: bool | None = None,
    legend: bool = True,
) -> Any:
    """3D view (mm) of the path, R1's shaft, the guide cylinder and, if given, the LVF.

    ``limits`` ((x), (y), (z) in mm, e.g. ``loop_limits`` of several trials) gives panels
    one scale (the box is drawn to scale); ``tgc`` says whether the trajectory guidance
    pulled the tooltip onto the guide cylinder (said in the legend; None: not said). The
    legend names every element: the guide cylinder (the reference of the guide error), the
    LVF cylinder and planes (or their absence), R1's shaft and R2's tooltip path
    (``LOOP_CAPTION`` says what they are, for a figure's caption)."""
    import matplotlib

    if out is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    P = np.asarray(path_shaft_frame_m, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or not np.isfinite(P).all():
        raise ConfigError("path_shaft_frame_m", getattr(P, "shape", None), "a finite (N, 3) array in m")
    if ax is None:
        fig = plt.figure(figsize=(5.5, 5.0))
        ax = fig.add_subplot(projection="3d")
    P_mm = 1e3 * P
    if limits is None:
        limits = loop_limits(
            [P_mm], [1e3 * r_guide_m] + ([1e3 * r_max_m] if r_max_m is not None else []),
            [1e3 * d for d in (d_min_m, d_max_m) if d is not None] + [0.0],
        )
    (x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi) = limits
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
    ax.plot([0, 0], [0, 0], [z_lo, 0], color="gray", linewidth=4)
    ax.plot(P_mm[:, 0], P_mm[:, 1], P_mm[:, 2], color="crimson", linewidth=1.2)
    ax.scatter(*P_mm[0], color="crimson", s=15)
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    ax.set_zlim(z_lo, z_hi)
    ax.set_box_aspect((x_hi - x_lo, y_hi - y_lo, z_hi - z_lo))  # to scale: a circle looks round
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("along R1's shaft (mm)", labelpad=2)
    from matplotlib.ticker import MaxNLocator

    ax.zaxis.set_major_locator(MaxNLocator(5))
    ax.set_title(title, fontsize=10)
    if legend:
        tgc_txt = "" if tgc is None else (": TGC on" if tgc else ": no TGC")
        handles = [
            Patch(facecolor="gold", alpha=0.45, label=f"guide cylinder, r = {rg:g} mm{tgc_txt}"),
            Line2D([], [], color="royalblue",
                   label=(f"LVF: cylinder r_max = {1e3 * r_max_m:g} mm, planes at "
                          + " / ".join(f"{1e3 * d:g}" for d in (d_min_m, d_max_m) if d is not None) + " mm")
                   if r_max_m is not None else "no LVF"),
            Line2D([], [], color="gray", lw=4, label="R1's shaft (tip at 0)"),
            Line2D([], [], color="crimson", marker="o", ms=3, markevery=[0],
                   label="R2's tooltip (dot: start)"),
        ]
        if r_max_m is None:
            handles[1].set_alpha(0.0)
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.02), ncol=2, fontsize=7.5,
                  frameon=False)
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        save_figure(ax.figure, out, dpi=150, bbox_inches="tight")
    return ax
