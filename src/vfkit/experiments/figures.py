"""Figures of the study and the experiment (matplotlib, Agg)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.fileio import save_figure
from vfkit.teleop.metrics import shaft_distance_series
from vfkit.viz.plots import LOOP_CAPTION, loop_limits, plot_loop_3d, to_shaft_frame


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def load_log(prefix: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    p = Path(prefix)
    with np.load(p.with_suffix(".npz")) as z:
        log = {k: z[k] for k in z.files}
    meta = json.loads(p.with_suffix(".json").read_text())
    return log, meta


def force_distance_figure(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Paper Fig. 9: force norm on the right master (top), shaft-shaft distance (bottom)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    r_min = None
    for r in rows:
        log, meta = load_log(r["log"])
        t = log["t"]
        a1.plot(
            t,
            np.linalg.norm(log["force2"], axis=1),
            label=f"{r['condition']} ({r['operator']}, trial {r['trial']})",
        )
        d = shaft_distance_series(log, meta["instrument_length_m"])
        r_min = meta["preset"]["r_min_mm"]
        a2.plot(t, d * 1e3 - r_min, label=r["condition"])
    a1.set_ylabel("|force| right master [N]")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    a2.axhline(0.0, color="k", lw=0.8)
    a2.set_ylabel(f"shaft-shaft distance - r_min ({r_min} mm) [mm]")
    a2.set_xlabel("time [s]")
    a2.grid(alpha=0.3)
    a2.legend(fontsize=8)
    a2.set_title("signed distance between shaft surfaces (< 0: collision)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def distribution_figure(
    path: Path, rows: Sequence[dict[str, Any]], conditions: Sequence[str], *, by_operator: bool = False
) -> None:
    """Box plots of the mean guide error and of the completion time per condition (per
    operator and condition with ``by_operator``), every trial drawn once as a dot over them
    (the boxes draw no outlier markers of their own)."""
    plt = _plt()
    groups: list[tuple[str, list[dict[str, Any]]]] = []
    if by_operator:
        ops = sorted({r["operator"] for r in rows})
        for o in ops:
            for c in conditions:
                groups.append((f"{o}\n{c}", [r for r in rows if r["operator"] == o and r["condition"] == c]))
    else:
        groups = [(c, [r for r in rows if r["condition"] == c]) for c in conditions]
    fig, axes = plt.subplots(1, 2, figsize=(max(9.0, 1.2 * len(groups) + 4.0), 4.4))
    xlabel = "surgeon profile / condition" if by_operator else "condition"
    for ax, key, label in (
        (axes[0], "mean_error_mm", "mean guide error [mm]"),
        (axes[1], "completion_time_s", "completion time [s]"),
    ):
        data = [[x[key] for x in g if np.isfinite(x[key])] for _, g in groups]
        ax.boxplot(data, showfliers=False, medianprops={"color": "k"}, widths=0.5)
        ax.set_xticks(range(1, len(groups) + 1), [g[0] for g in groups], fontsize=8)
        for i, d in enumerate(data):
            ax.plot(np.full(len(d), i + 1) + np.linspace(-0.12, 0.12, len(d)), d, ".", color=f"C{i % 10}",
                    alpha=0.7)
        missing = [len(g) - len(d) for (_, g), d in zip(groups, data)]
        if any(missing):
            ax.set_title(f"{sum(missing)} trial(s) without a value left out (not completed)", fontsize=8)
        ax.set_ylabel(label)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    fig.suptitle(
        "One dot per trial; box: quartiles and median, whiskers to the last trial within 1.5 IQR", fontsize=9
    )
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def loop_paths_figure(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """R2's tooltip path about R1's shaft in R1's shaft frame, with the guide cylinder (and
    the LVF cylinder and planes where the condition has them), one 3D panel per trial, every
    panel to the same scale; each panel's legend says what its cylinders are."""
    plt = _plt()
    panels = []
    for r in rows:
        log, meta = load_log(r["log"])
        p = meta["preset"]
        P = to_shaft_frame(log["tip2"], log["tip1"], log["l1"])
        panels.append((r, p, P, bool(p.get("lvf"))))
    limits = loop_limits(
        [1e3 * P for _, _, P, _ in panels],
        [x for _, p, _, lvf in panels for x in ([p["r_guide_mm"]] + ([p["r_max_mm"]] if lvf else []))],
        [x for _, p, _, lvf in panels for x in ([p["d_pi_min_mm"], p["d_pi_max_mm"]] if lvf else [])] + [0.0],
    )
    fig = plt.figure(figsize=(5.2 * len(rows), 5.6))
    for k, (r, p, P, lvf) in enumerate(panels):
        ax = fig.add_subplot(1, len(rows), k + 1, projection="3d")
        plot_loop_3d(
            P,
            r_guide_m=p["r_guide_mm"] * 1e-3,
            r_max_m=p["r_max_mm"] * 1e-3 if lvf else None,
            d_min_m=p["d_pi_min_mm"] * 1e-3 if lvf else None,
            d_max_m=p["d_pi_max_mm"] * 1e-3 if lvf else None,
            ax=ax,
            limits=limits,
            tgc=bool(p.get("tgc")),
            title=f"{r['condition']} ({r['operator']}, trial {r['trial']}): "
            f"mean error {r['mean_error_mm']:.2f} mm",
        )
    fig.suptitle(
        "R2's tooltip about R1's shaft, in R1's shaft frame (all panels to one scale, mm)", fontsize=11
    )
    fig.text(0.5, 0.03, LOOP_CAPTION, ha="center", va="bottom", fontsize=8.5, wrap=True)
    fig.subplots_adjust(left=0.02, right=0.96, top=0.9, bottom=0.24, wspace=0.12)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
