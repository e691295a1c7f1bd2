"""The sweep report's figures: each parameter's effect, the Pareto front, the sensitivity
indices, the power curves and the means at each design point."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.fileio import save_figure
from vfkit.sweep.report_data import _Data, _label, _p, _plt, anova_says_noise
from vfkit.sweep.stats import POWER_METRICS, REPORT_METRICS

_MARKERS = "osD^v<>p*h"


def _fig_effect(path: Path, d: _Data, name: str, eff: Mapping[str, Any]) -> None:
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    xs = eff["x"]
    n = len(eff["groups"])
    xpos = np.asarray(xs, dtype=float) if xs is not None else np.arange(n, dtype=float)
    span = (xpos.max() - xpos.min()) if n > 1 else 1.0
    nc = len(d.conditions)
    for ax, (metric, label, unit) in zip(axes.flat, REPORT_METRICS):
        for ci, c in enumerate(d.conditions):
            r = eff["metrics"][metric][c]
            m, lo, hi = (np.asarray(r[k], dtype=float) for k in ("mean", "low", "high"))
            off = (ci - (nc - 1) / 2) * 0.015 * span
            ax.errorbar(
                xpos + off, m, yerr=[m - lo, hi - m], marker=_MARKERS[ci % len(_MARKERS)], capsize=4, label=c
            )
        if not any(
            np.isfinite(np.asarray(eff["metrics"][metric][c]["mean"], dtype=float)).any()
            for c in d.conditions
        ):
            ax.text(
                0.5,
                0.5,
                "no value (no trial completed)" if metric == "completion_time_s" else "no value",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
        ax.set_ylabel(f"{label} ({unit})")
        ax.set_xlabel(name)
        if xs is None:
            ax.set_xticks(xpos, eff["groups"], rotation=20)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(title="condition")
    what = "binned design values" if d.kind == "random" else "averaged over the other parameters"
    fig.suptitle(f"{name}: mean over {d.n_ops} operators ({what}); 95 % bootstrap CI resampling operators")
    fig.tight_layout()
    save_figure(fig, path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _group_label(d: _Data, idx: Sequence[int]) -> str:
    """One label for design points that (nearly) coincide: the values they share once, the
    others listed, e.g. "r_guide_mm 8, gamma 0.003 / 0.01"."""
    if len(idx) == 1:
        return d.point_label(idx[0])
    keys = list(d.points[idx[0]]["values"])
    parts = []
    for k in keys:
        vals = []
        for i in idx:
            v = _label(d.points[i]["values"][k])
            if v not in vals:
                vals.append(v)
        parts.append(f"{k} {' / '.join(vals)}")
    return ", ".join(parts)


def place_labels(ax: Any, items: Sequence[tuple[float, float, str]], *, fontsize: float = 7.0) -> list[Any]:
    """Annotate each (x, y, text) next to its point where the label overlaps neither an
    earlier label nor another labelled point (the first free spot among offsets around the
    point, farther out if need be; else the least crowded one). Returns the annotations."""
    fig = ax.figure
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    offsets = [(5, 5), (5, -5), (-5, 5), (-5, -5), (5, 16), (5, -16), (-5, 16), (-5, -16), (14, 0), (-14, 0),
               (5, 28), (5, -28), (-5, 28), (-5, -28)]
    pts = [ax.transData.transform((x, y)) for x, y, _ in items]
    placed: list[Any] = []
    out = []
    for k, (x, y, text) in enumerate(items):
        best = None
        for dx, dy in offsets:
            ann = ax.annotate(
                text, (x, y), xytext=(dx, dy), textcoords="offset points", fontsize=fontsize,
                ha="left" if dx >= 0 else "right", va="bottom" if dy >= 0 else "top",
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
            )
            bb = ann.get_window_extent(renderer).expanded(1.02, 1.05)
            hits = sum(bb.overlaps(o) for o in placed) + sum(
                bb.contains(*pts[j]) for j in range(len(items)) if j != k
            )
            inside = ax.bbox.contains(bb.x0, bb.y0) and ax.bbox.contains(bb.x1, bb.y1)
            score = hits + (0 if inside else 0.5)
            if best is None or score < best[0]:
                if best is not None:
                    best[1].remove()
                best = (score, ann, bb)
            else:
                ann.remove()
            if score == 0:
                break
        assert best is not None
        placed.append(best[2])
        out.append(best[1])
    return out


def _fig_pareto(
    path: Path, d: _Data, pp: Mapping[str, Any], front: Mapping[str, list[int]],
    sens: Mapping[str, Any] | None = None,
) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9.0, 7.2))
    labels: list[tuple[float, float, str]] = []
    for ci, c in enumerate(d.conditions):
        e = pp[c]["mean_error_mm"]
        t = pp[c]["completion_time_s"]
        em, el, eh = (np.asarray(e[k]) for k in ("mean", "low", "high"))
        tm, tl, th = (np.asarray(t[k]) for k in ("mean", "low", "high"))
        col = f"C{ci}"
        ax.errorbar(
            em,
            tm,
            xerr=[em - el, eh - em],
            yerr=[tm - tl, th - tm],
            fmt=_MARKERS[ci % len(_MARKERS)],
            color=col,
            alpha=0.55,
            capsize=2,
            label=f"{c} design points (bars: 95 % CI)",
        )
        f = sorted(front[c], key=lambda i: em[i])
        if f:
            ax.plot(em[f], tm[f], "-", color=col, lw=2, label=f"{c} Pareto front")
            # points on the front that (nearly) coincide get one label listing them all, so
            # that labels do not print over each other (a parameter without effect, e.g. gamma
            # in A2 with common random numbers, gives identical points)
            xs = np.concatenate([el, eh])
            ys = np.concatenate([tl, th])
            tol_x = 0.025 * float(np.nanmax(xs) - np.nanmin(xs) or 1.0)
            tol_y = 0.025 * float(np.nanmax(ys) - np.nanmin(ys) or 1.0)
            groups: list[list[int]] = []
            for i in f:
                g = groups[-1] if groups else None
                if g and abs(em[i] - em[g[0]]) <= tol_x and abs(tm[i] - tm[g[0]]) <= tol_y:
                    g.append(i)
                else:
                    groups.append([i])
            labels += [(float(em[g[0]]), float(tm[g[0]]), f"{c}: {_group_label(d, g)}") for g in groups]
    if not any(
        np.isfinite(np.asarray(pp[c]["completion_time_s"]["mean"], dtype=float)).any() for c in d.conditions
    ):
        ax.text(
            0.5,
            0.5,
            "no trial completed two loops: no completion time",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
    if d.nominal is not None:
        c = d.primary
        ax.plot(
            pp[c]["mean_error_mm"]["mean"][d.nominal],
            pp[c]["completion_time_s"]["mean"][d.nominal],
            "k*",
            ms=14,
            mfc="none",
            label=f"{c} at the paper's values",
        )
    ax.set_xlabel("mean guide error (mm), lower is better")
    ax.set_ylabel("completion time (s), lower is better")
    ax.set_title(f"Error against time over design points (mean of {d.n_ops} operators)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    place_labels(ax, labels)
    note = (
        f"Error bars: 95 % bootstrap interval of each point's mean over the {d.n_ops} operators "
        "(resampling operators): they hold the operators' spread from one another. Overlapping bars do not "
        "make points alike: the same operators are at every point, so their own level cancels out of the "
        "differences between points, which the two-way ANOVA tests"
    )
    if sens and sens.get("conditions") and d.kind == "grid":
        bits = []
        for c in d.conditions:
            r = sens["conditions"][c]
            pe = r["mean_error_mm"].get("anova_p", math.nan)
            pt = r["completion_time_s"].get("anova_p", math.nan)
            bits.append(f"{c}: error p = {_p(pe)}, time p = {_p(pt)}")
        note += " (" + "; ".join(bits) + "; p >= 0.05: not distinguishable from noise)."
    else:
        note += " (report.md, 'Which parameters matter')."
    import textwrap

    fig.text(0.01, 0.01, textwrap.fill(note, 150), fontsize=7.5, ha="left", va="bottom")
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _fig_sensitivity(path: Path, d: _Data, sens: Mapping[str, Any]) -> None:
    """The indices per metric and condition; for a grid, where the ANOVA says the design
    points are not distinguishable from the operators' noise the bars are hatched and pale
    and the panel says so (the indices then only split noise)."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(REPORT_METRICS), figsize=(14, 4.6), sharey=d.kind == "grid")
    names = [p["name"] for p in d.params] if d.kind == "grid" else sens.get("parameters", [])
    k = len(names)
    nc = len(d.conditions)
    w = 0.8 / max(nc, 1)
    any_noise = False
    for ax, (metric, label, _) in zip(axes, REPORT_METRICS):
        notes = []
        for ci, c in enumerate(d.conditions):
            r = sens["conditions"][c][metric]
            key = "S1" if d.kind == "grid" else "SRC"
            v = np.asarray(r[key], dtype=float)
            lo = np.asarray(r.get(f"{key}_low", v), dtype=float)
            hi = np.asarray(r.get(f"{key}_high", v), dtype=float)
            x = np.arange(k) + (ci - (nc - 1) / 2) * w
            noise = d.kind == "grid" and anova_says_noise(r)
            any_noise |= noise
            ax.bar(
                x,
                v,
                w,
                yerr=[np.clip(v - lo, 0, None), np.clip(hi - v, 0, None)],
                capsize=3,
                label=c,
                color=f"C{ci}",
                alpha=0.3 if noise else 1.0,
                hatch="//" if noise else None,
                edgecolor=f"C{ci}",
            )
            if d.kind == "grid":
                ax.plot(x, r["ST"], "k_", ms=12, mew=2, label="total index" if ci == 0 else None)
                pa = r.get("anova_p", math.nan)
                notes.append(f"{c}: ANOVA p = {_p(pa)}" + (" (noise)" if noise else ""))
        ax.set_xticks(np.arange(k), names, rotation=15)
        ax.set_title(label)
        if d.kind == "grid":
            ax.set_ylim(min(0.0, ax.get_ylim()[0]), 1.35)  # S1 <= 1: room above for the notes
        ax.axhline(0, color="k", lw=0.5)
        ax.grid(alpha=0.3, axis="y")
        if notes:
            ax.text(0.02, 0.98, "\n".join(notes), transform=ax.transAxes, ha="left", va="top", fontsize=7.5,
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.7", "alpha": 0.9})
    axes[0].set_ylabel(
        "first-order Sobol index S1" if d.kind == "grid" else "standardized regression coefficient"
    )
    axes[-1].legend(fontsize=8, loc="upper right")
    fig.suptitle(f"Which parameters matter: {sens['method']} (95 % bootstrap CI over operators)")
    if any_noise:
        fig.text(
            0.5, 0.005,
            "Hatched, pale bars: the ANOVA finds the design points not distinguishable from the operators' "
            "noise (p >= 0.05); their indices only split that noise between the parameters, and no "
            "parameter can be said to matter.",
            ha="center", va="bottom", fontsize=8,
        )
    fig.tight_layout(rect=(0, 0.05 if any_noise else 0, 1, 1))
    save_figure(fig, path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _fig_power(path: Path, d: _Data, pw: Mapping[str, Any]) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(14, 4.4), sharey=True)
    a, b = pw["pair"]
    for ax, (_, short) in zip(axes, POWER_METRICS):
        for row in pw["points"]:
            curve = row[short]["curve"]
            ns = sorted(curve)
            nominal = row["point"] == d.nominal
            ax.plot(
                ns,
                [curve[n] for n in ns],
                "-k" if nominal else "-",
                lw=2.5 if nominal else 1,
                alpha=1 if nominal else 0.6,
                label=("paper's values: " if nominal else "") + d.point_label(row["point"]),
            )
        if pw.get("pooled"):
            curve = pw["pooled"][short]["curve"]
            ns = sorted(curve)
            ax.plot(ns, [curve[n] for n in ns], "--", color="m", lw=2.5, label="pooled over all points")
        ax.axhline(0.8, ls="--", color="r", lw=1)
        ax.axvline(d.n_ops, ls=":", color="grey", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel("operators n (resampled with replacement)")
        ax.set_title(f"{a} vs {b}, {short}: paired Wilcoxon p < 0.05")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("power")
    axes[1].legend(
        fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), title="design point", title_fontsize=8
    )
    fig.tight_layout()
    save_figure(fig, path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _fig_heatmap(path: Path, d: _Data, pp: Mapping[str, Any]) -> None:
    plt = _plt()
    p0, p1 = d.params
    n0, n1 = len(p0["values"]), len(p1["values"])
    fig, axes = plt.subplots(
        len(d.conditions),
        len(REPORT_METRICS),
        figsize=(3.4 * len(REPORT_METRICS), 3.0 * len(d.conditions)),
        squeeze=False,
    )
    for ri, c in enumerate(d.conditions):
        for ax, (metric, label, unit) in zip(axes[ri], REPORT_METRICS):
            G = np.asarray(pp[c][metric]["mean"], dtype=float).reshape(n0, n1)
            im = ax.imshow(G, origin="lower", aspect="auto", cmap="viridis")
            lo, hi = (float(np.nanmin(G)), float(np.nanmax(G))) if np.isfinite(G).any() else (0.0, 1.0)
            for i in range(n0):
                for j in range(n1):
                    light = math.isfinite(G[i, j]) and G[i, j] > lo + 0.6 * (hi - lo)
                    ax.text(
                        j,
                        i,
                        f"{G[i, j]:.2f}",
                        ha="center",
                        va="center",
                        color="k" if light else "w",
                        fontsize=8,
                    )
            ax.set_xticks(range(n1), [_label(v) for v in p1["values"]])
            ax.set_yticks(range(n0), [_label(v) for v in p0["values"]])
            ax.set_xlabel(p1["name"])
            ax.set_ylabel(p0["name"])
            ax.set_title(f"{c}: {label} ({unit})", fontsize=9)
            fig.colorbar(im, ax=ax, fraction=0.046)
    fig.suptitle(f"Mean over {d.n_ops} operators at each design point")
    fig.tight_layout()
    save_figure(fig, path, dpi=100, bbox_inches="tight")
    plt.close(fig)
