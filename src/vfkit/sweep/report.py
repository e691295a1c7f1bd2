"""The sweep report: DIR/report.md, its figures and DIR/summary.json (docs/sweep.md, "The
report").

Methods (each function below is one of them, usable on any table):

* ``operator_means``: a metric's mean per operator and group (over the operator's trials
  in that group; NaN values, e.g. the completion time of a trial that timed out, left out).
* ``bootstrap_mean_ci``: the mean over operators with a percentile bootstrap interval that
  resamples operators (not trials): the operators are the population the sweep samples.
* ``sobol_grid``: first-order and total variance-based (Sobol) indices of a full grid,
  computed exactly from the grid of design-point means (the ANOVA decomposition of a full
  factorial with equal weights), with a bootstrap interval over operators, and whether the
  points differ beyond the operators' noise at all (``points_anova``: F, p and the noise
  ratio 1 / F, the variance between point means noise alone would give over the one seen).
* ``src_indices``: standardized regression coefficients (SRC) of the design-point means on
  the design values, for random designs; SRC^2 sums to R^2 for independent inputs.
* ``power_curve``: the power of the study's test (two-sided paired Wilcoxon signed-rank on
  per-operator means, p < 0.05) with ``n`` operators, resampling ``n`` operators with
  replacement from the sweep's; ``n_for_power``: the smallest ``n`` with power >= 0.8.
* ``pareto_mask``: the design points no other point beats on both error and time.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.fileio import save_figure, write_json, write_text

#: (column, label, unit) of the metrics plotted against each parameter
REPORT_METRICS = (
    ("mean_error_mm", "mean guide error", "mm"),
    ("completion_time_s", "completion time", "s"),
    ("peak_force_n", "peak master force", "N"),
    ("min_shaft_distance_mm", "min. shaft distance", "mm"),
)
POWER_METRICS = (("mean_error_mm", "error"), ("completion_time_s", "time"))
POWER_NS = (5, 6, 8, 10, 12, 15, 20, 25, 30, 40, 50, 60, 80, 100, 125, 150, 200)
POWER_PAIR = ("A2", "A3")
LEVEL = 0.95
N_BOOT = 2000
N_POWER_REPS = 1000


# ---------------------------------------------------------------------------------------
# statistics
# ---------------------------------------------------------------------------------------
def _nanmean(a: np.ndarray, axis: int) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(a, axis=axis)


def operator_means(
    operators: Sequence[int],
    groups: Sequence[Any],
    values: Sequence[float],
    *,
    n_operators: int | None = None,
    group_order: Sequence[Any] | None = None,
) -> tuple[list[Any], np.ndarray]:
    """(groups, M) with M[o, g] the mean of ``values`` of operator o in group g (NaN
    values left out; NaN where an operator has none)."""
    ops = np.asarray(operators, dtype=int)
    vals = np.asarray(values, dtype=float)
    order = list(group_order) if group_order is not None else sorted(set(groups), key=_sort_key)
    gi = {g: i for i, g in enumerate(order)}
    n_ops = int(n_operators if n_operators is not None else (ops.max() + 1 if len(ops) else 0))
    s = np.zeros((n_ops, len(order)))
    c = np.zeros((n_ops, len(order)))
    for o, g, v in zip(ops, groups, vals):
        if g in gi and math.isfinite(v):
            s[o, gi[g]] += v
            c[o, gi[g]] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        M = np.where(c > 0, s / np.maximum(c, 1), np.nan)
    return order, M


def _sort_key(v: Any) -> tuple[int, Any]:
    if isinstance(v, bool):
        return (0, int(v))
    if isinstance(v, (int, float)):
        return (1, float(v))
    return (2, str(v))


def bootstrap_indices(n: int, *, n_boot: int = N_BOOT, seed: int = 0) -> np.ndarray:
    """(n_boot, n) operator indices drawn with replacement (one row per bootstrap sample)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xB0075]))
    return rng.integers(0, n, size=(n_boot, n))


def bootstrap_mean_ci(
    M: np.ndarray, *, n_boot: int = N_BOOT, level: float = LEVEL, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, low, high) over operators (axis 0 of M, one column per group), the interval a
    percentile bootstrap that resamples operators."""
    M = np.asarray(M, dtype=float)
    if M.ndim == 1:
        M = M[:, None]
    est = _nanmean(M, 0)
    if M.shape[0] < 2:
        return est, np.full_like(est, np.nan), np.full_like(est, np.nan)
    idx = bootstrap_indices(M.shape[0], n_boot=n_boot, seed=seed)
    boot = _nanmean(M[idx], 1)  # (B, G)
    a = (1.0 - level) / 2.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lo = np.nanquantile(boot, a, axis=0)
        hi = np.nanquantile(boot, 1.0 - a, axis=0)
    return est, lo, hi


def sobol_from_grid(Y: np.ndarray, shape: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """First-order and total Sobol indices of the grid means ``Y`` (..., P) with P = prod(shape)
    (the last axis in grid order, the last parameter fastest), exactly: S_i = Var(E[Y|x_i]) / Var(Y),
    ST_i = 1 - Var(E[Y|x_~i]) / Var(Y), equal weight on every grid value."""
    Y = np.asarray(Y, dtype=float)
    lead = Y.shape[:-1]
    k = len(shape)
    G = Y.reshape(*lead, *shape)
    axes = tuple(range(len(lead), len(lead) + k))
    V = G.var(axis=axes)
    S = np.zeros((*lead, k))
    ST = np.zeros((*lead, k))
    for i in range(k):
        ax_i = len(lead) + i
        others = tuple(a for a in axes if a != ax_i)
        cond = G.mean(axis=others) if others else G
        S[..., i] = cond.var(axis=-1)
        not_i = G.mean(axis=ax_i)
        ST[..., i] = V - not_i.reshape(*lead, -1).var(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return S / V[..., None], ST / V[..., None]


def points_anova(M: np.ndarray) -> dict[str, Any]:
    """Do the design points differ beyond the operators' noise? The two-way ANOVA without
    replication of per-operator point means M (operators x points; the same operators at
    every point, so an operator's own level cancels out of the differences between points):
    F = MS_points / MS_residual with (P - 1, (O - 1)(P - 1)) degrees of freedom, its p-value,
    and the noise ratio 1 / F: the variance between point means that the operator x point
    noise alone would give, over the variance seen (a ratio, not a share: about 1 or more when
    the points differ no more than noise would make them, near 0 when the differences are far
    beyond noise). Operators without a value at every point are left out."""
    from scipy.stats import f as f_dist

    M = np.asarray(M, dtype=float)
    M = M[np.all(np.isfinite(M), axis=1)]
    O, P = M.shape
    if O < 2 or P < 2:
        return {"F": math.nan, "p": math.nan, "noise_ratio": math.nan, "operators": int(O)}
    pm = M.mean(axis=0)
    r = M - M.mean(axis=1, keepdims=True) - pm[None, :] + M.mean()
    ms_points = O * float(((pm - pm.mean()) ** 2).sum()) / (P - 1)
    ms_res = float((r**2).sum()) / ((O - 1) * (P - 1))
    if ms_res <= 0:
        return {"F": math.inf, "p": 0.0, "noise_ratio": 0.0, "operators": int(O)}
    F = ms_points / ms_res
    return {
        "F": F,
        "p": float(f_dist.sf(F, P - 1, (O - 1) * (P - 1))),
        "noise_ratio": 1.0 / F if F > 0 else math.inf,
        "operators": int(O),
    }


def sobol_grid(
    M: np.ndarray, shape: Sequence[int], *, n_boot: int = N_BOOT, level: float = LEVEL, seed: int = 0
) -> dict[str, Any]:
    """Sobol indices of a grid from per-operator point means M (operators x points), with
    percentile bootstrap intervals over operators, and ``points_anova`` (do the points differ
    beyond noise at all)."""
    M = np.asarray(M, dtype=float)
    Y = _nanmean(M, 0)
    if not np.all(np.isfinite(Y)):
        return {
            "S1": [math.nan] * len(shape),
            "ST": [math.nan] * len(shape),
            "note": "a design point has no value",
        }
    S, ST = sobol_from_grid(Y, shape)
    idx = bootstrap_indices(M.shape[0], n_boot=n_boot, seed=seed)
    Yb = _nanmean(M[idx], 1)
    Sb, STb = sobol_from_grid(Yb, shape)
    a = (1.0 - level) / 2.0
    an = points_anova(M)
    return {
        "S1": S.tolist(),
        "S1_low": np.nanquantile(Sb, a, axis=0).tolist(),
        "S1_high": np.nanquantile(Sb, 1 - a, axis=0).tolist(),
        "ST": ST.tolist(),
        "ST_low": np.nanquantile(STb, a, axis=0).tolist(),
        "ST_high": np.nanquantile(STb, 1 - a, axis=0).tolist(),
        "variance": float(Y.var()),
        "noise_ratio": an["noise_ratio"],
        "anova_F": an["F"],
        "anova_p": an["p"],
    }


def src_from_points(X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(SRC (..., k), R^2 (...)) of point means Y (..., P) on design values X (P, k)."""
    X = np.asarray(X, dtype=float)
    Y = np.atleast_2d(np.asarray(Y, dtype=float))
    sx = X.std(axis=0)
    Xz = (X - X.mean(axis=0)) / np.where(sx > 0, sx, 1.0)
    A = np.column_stack([np.ones(len(X)), Xz])
    sy = Y.std(axis=1, keepdims=True)
    Yz = (Y - Y.mean(axis=1, keepdims=True)) / np.where(sy > 0, sy, 1.0)
    coef, *_ = np.linalg.lstsq(A, Yz.T, rcond=None)
    res = Yz.T - A @ coef
    r2 = 1.0 - (res**2).sum(axis=0) / np.maximum((Yz.T**2).sum(axis=0), 1e-300)
    return coef[1:].T, r2


def src_indices(
    M: np.ndarray, X: np.ndarray, *, n_boot: int = N_BOOT, level: float = LEVEL, seed: int = 0
) -> dict[str, Any]:
    """Standardized regression coefficients of the point means (per-operator means M,
    operators x points) on X (points x parameters), bootstrap intervals over operators."""
    M = np.asarray(M, dtype=float)
    Y = _nanmean(M, 0)
    ok = np.isfinite(Y)
    if ok.sum() < X.shape[1] + 2:
        return {"SRC": [math.nan] * X.shape[1], "R2": math.nan, "note": "too few design points with a value"}
    c, r2 = src_from_points(X[ok], Y[ok])
    idx = bootstrap_indices(M.shape[0], n_boot=n_boot, seed=seed)
    Yb = _nanmean(M[idx], 1)[:, ok]
    good = np.all(np.isfinite(Yb), axis=1)
    cb, _ = src_from_points(X[ok], Yb[good])
    a = (1.0 - level) / 2.0
    return {
        "SRC": c[0].tolist(),
        "SRC_low": np.quantile(cb, a, axis=0).tolist(),
        "SRC_high": np.quantile(cb, 1 - a, axis=0).tolist(),
        "R2": float(r2[0]),
    }


def power_curve(
    a: Sequence[float],
    b: Sequence[float],
    ns: Sequence[int] = POWER_NS,
    *,
    reps: int = N_POWER_REPS,
    alpha: float = 0.05,
    seed: int = 0,
) -> dict[int, float]:
    """Power of the two-sided paired Wilcoxon signed-rank test (p < alpha) of a vs b (paired
    per operator) with n operators, each n resampled ``reps`` times with replacement."""
    from scipy.stats import wilcoxon

    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d = d[np.isfinite(d)]
    out: dict[int, float] = {}
    if len(d) < 2 or np.all(d == 0):
        return {int(n): 0.0 for n in ns}
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x90E7]))
    for n in ns:
        D = d[rng.integers(0, len(d), size=(reps, int(n)))]
        A = np.sort(np.abs(D), axis=1)
        tied = np.any(A[:, 1:] == A[:, :-1], axis=1) | np.any(D == 0, axis=1)
        nz = np.any(D != 0, axis=1)
        sig = np.zeros(reps, dtype=bool)
        # scipy's "auto" per sample: exact without ties up to 50, else the normal approximation
        # (with ties it would take a permutation test up to n = 13; the approximation here)
        for rows, method in ((~tied, "exact" if n <= 50 else "asymptotic"), (tied & nz, "asymptotic")):
            if rows.any():
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    p = np.asarray(wilcoxon(D[rows], axis=1, alternative="two-sided", method=method).pvalue)
                sig[rows] = p < alpha
        out[int(n)] = float(sig.mean())
    return out


def n_for_power(curve: Mapping[int, float], target: float = 0.8) -> int | None:
    """The smallest n of the curve with power >= target (None: not within the curve)."""
    for n in sorted(curve):
        if curve[n] >= target:
            return int(n)
    return None


def pareto_mask(xs: Sequence[float], ys: Sequence[float]) -> np.ndarray:
    """True for the points no other point beats on both (lower is better on both)."""
    x = np.asarray(xs, dtype=float)
    y = np.asarray(ys, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y)
    out = keep.copy()
    for i in np.flatnonzero(keep):
        dom = keep & (x <= x[i]) & (y <= y[i]) & ((x < x[i]) | (y < y[i]))
        if dom.any():
            out[i] = False
    return out


# ---------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _ci(m: float, lo: float, hi: float, nd: int = 2) -> str:
    if not math.isfinite(m):
        return "n/a"
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{m:.{nd}f}"
    return f"{m:.{nd}f} [{lo:.{nd}f}, {hi:.{nd}f}]"


def _label(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


class _Data:
    """The table and spec of a sweep directory, with the groupings the report needs."""

    def __init__(self, out: Path) -> None:
        from vfkit.sweep.table import read_table

        self.out = out
        self.spec = json.loads((out / "sweep.json").read_text())
        run = out / "run.json"
        self.run = json.loads(run.read_text()) if run.is_file() else {}
        self.t = read_table(out)
        self.conditions: list[str] = list(self.spec["conditions"])
        self.params: list[dict[str, Any]] = list(self.spec["parameters"])
        self.n_ops = int(self.spec["operators"]["n"])
        self.points = list(self.spec["points"])
        self.kind = self.spec["design"]["kind"]
        self.primary = self.spec.get("primary_condition", self.conditions[-1])
        self.nominal = self.spec.get("nominal_point")
        self.cond = np.asarray(self.t["condition"], dtype=object)
        self.op = np.asarray(self.t["operator"], dtype=int)
        self.point = np.asarray(self.t["point"], dtype=int)

    def col(self, name: str) -> np.ndarray:
        return np.asarray([math.nan if v is None else v for v in self.t[name]], dtype=float)

    def point_label(self, i: int) -> str:
        vals = self.points[i]["values"]
        return ", ".join(f"{k} {_label(v)}" for k, v in vals.items()) or "the single point"

    def groups_of(self, param: dict[str, Any]) -> tuple[list[Any], list[Any], list[float] | None]:
        """(group label per row, group order, numeric x per group or None) for a parameter: its
        values for a grid, quantile bins of them for a random design with many values."""
        name = param["name"]
        raw = list(self.t[name])
        if self.kind == "grid" or not param.get("numeric", True):
            order = sorted(set(raw), key=_sort_key)
            xs = (
                [float(v) for v in order]
                if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in order)
                else None
            )
            return raw, order, xs
        vals = np.asarray(raw, dtype=float)
        uniq = np.unique(vals)
        if len(uniq) <= 6:
            order = [float(u) for u in uniq]
            return [float(v) for v in vals], order, order
        edges = np.quantile(uniq, np.linspace(0, 1, 6))
        b = np.clip(np.searchsorted(edges, vals, side="right") - 1, 0, 4)
        centers = [float(np.mean(uniq[(uniq >= edges[i]) & (uniq <= edges[i + 1])])) for i in range(5)]
        return [int(x) for x in b], list(range(5)), centers

    def M(self, metric: str, condition: str, groups: Sequence[Any], order: Sequence[Any]) -> np.ndarray:
        mask = self.cond == condition
        vals = self.col(metric)
        g = [x for x, m in zip(groups, mask) if m]
        _, M = operator_means(self.op[mask], g, vals[mask], n_operators=self.n_ops, group_order=order)
        return M


def _effects(d: _Data) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pi, par in enumerate(d.params):
        groups, order, xs = d.groups_of(par)
        res: dict[str, Any] = {"groups": [_label(g) for g in order], "x": xs, "metrics": {}}
        for metric, _, _ in REPORT_METRICS:
            res["metrics"][metric] = {}
            for c in d.conditions:
                est, lo, hi = bootstrap_mean_ci(d.M(metric, c, groups, order), seed=pi)
                res["metrics"][metric][c] = {"mean": est.tolist(), "low": lo.tolist(), "high": hi.tolist()}
        comp = {}
        for c in d.conditions:
            mask = d.cond == c
            done = np.asarray(d.t["completed"], dtype=object)
            comp[c] = [
                float(
                    np.mean(
                        [float(bool(x)) for x, gg, m in zip(done, groups, mask) if m and gg == g]
                        or [math.nan]
                    )
                )
                for g in order
            ]
        res["completed_share"] = comp
        out[par["name"]] = res
    return out


def _per_point(d: _Data) -> dict[str, Any]:
    """Per condition and metric: the mean over operators at each design point with its interval."""
    order = list(range(len(d.points)))
    out: dict[str, Any] = {}
    for c in d.conditions:
        out[c] = {}
        for metric, _, _ in REPORT_METRICS:
            M = d.M(metric, c, list(d.point), order)
            est, lo, hi = bootstrap_mean_ci(M, seed=7)
            out[c][metric] = {"mean": est.tolist(), "low": lo.tolist(), "high": hi.tolist(), "M": M}
    return out


def _sensitivity(d: _Data, pp: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"method": None, "conditions": {}}
    if not d.params:
        return out
    if d.kind == "grid":
        out["method"] = "first-order and total Sobol indices from the grid means"
        shape = [len(p["values"]) for p in d.params]
        for c in d.conditions:
            out["conditions"][c] = {
                m: sobol_grid(pp[c][m]["M"], shape, seed=11) for m, _, _ in REPORT_METRICS
            }
    else:
        out["method"] = "standardized regression coefficients (SRC) of the design-point means"
        num = [p for p in d.params if p.get("numeric", True)]
        out["parameters"] = [p["name"] for p in num]
        if not num:
            return out
        X = np.array([[float(d.points[i]["values"][p["name"]]) for p in num] for i in range(len(d.points))])
        for c in d.conditions:
            out["conditions"][c] = {m: src_indices(pp[c][m]["M"], X, seed=11) for m, _, _ in REPORT_METRICS}
    return out


def _pair_test(xa: np.ndarray, xb: np.ndarray, seed: int) -> dict[str, Any]:
    """b - a per operator: the mean difference (bootstrap interval), the study's test with
    every operator, and the power curve."""
    from scipy.stats import wilcoxon

    ok = np.isfinite(xa) & np.isfinite(xb)
    diff = xb[ok] - xa[ok]
    nan = np.array([math.nan])
    est, lo, hi = bootstrap_mean_ci(diff[:, None], seed=13) if ok.sum() else (nan, nan, nan)
    p = math.nan
    if ok.sum() >= 2 and np.any(diff != 0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = float(wilcoxon(xa[ok], xb[ok]).pvalue)
    curve = power_curve(xa[ok], xb[ok], seed=seed)
    return {
        "diff": float(est[0]),
        "diff_low": float(lo[0]),
        "diff_high": float(hi[0]),
        "p_all": p,
        "operators": int(ok.sum()),
        "curve": curve,
        "n80": n_for_power(curve),
    }


def _power(d: _Data, pp: Mapping[str, Any]) -> dict[str, Any] | None:
    """A2 vs A3 at each design point, and pooled (each operator's mean over every point)."""
    a, b = POWER_PAIR
    if a not in d.conditions or b not in d.conditions:
        return None
    out: dict[str, Any] = {"pair": [a, b], "ns": list(POWER_NS), "points": []}
    for i in range(len(d.points)):
        row: dict[str, Any] = {"point": i}
        for metric, short in POWER_METRICS:
            row[short] = _pair_test(pp[a][metric]["M"][:, i], pp[b][metric]["M"][:, i], 17 + i)
        out["points"].append(row)
    if len(d.points) > 1:
        pooled: dict[str, Any] = {"point": None}
        every = ["all"] * len(d.point)
        for metric, short in POWER_METRICS:
            xa = d.M(metric, a, every, ["all"])[:, 0]
            xb = d.M(metric, b, every, ["all"])[:, 0]
            pooled[short] = _pair_test(xa, xb, 16)
        out["pooled"] = pooled
    return out


def _pareto(d: _Data, pp: Mapping[str, Any]) -> dict[str, Any]:
    out = {}
    for c in d.conditions:
        e = pp[c]["mean_error_mm"]["mean"]
        t = pp[c]["completion_time_s"]["mean"]
        out[c] = [int(i) for i in np.flatnonzero(pareto_mask(e, t))]
    return out


# ---------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------
# text
# ---------------------------------------------------------------------------------------
def _findings(
    d: _Data,
    pp: Mapping[str, Any],
    sens: Mapping[str, Any],
    pw: Mapping[str, Any] | None,
    front: Mapping[str, list[int]],
) -> list[str]:
    lines = []
    c = d.primary
    for metric, label, unit in REPORT_METRICS[:2]:
        r = pp[c][metric]
        m = np.asarray(r["mean"], dtype=float)
        if not np.isfinite(m).any() or len(m) < 2:
            continue
        ib, iw = int(np.nanargmin(m)), int(np.nanargmax(m))
        s = (
            f"{c}, {label}: lowest at {d.point_label(ib)}: {_ci(m[ib], r['low'][ib], r['high'][ib])} {unit}; "
            f"highest at {d.point_label(iw)}: {_ci(m[iw], r['low'][iw], r['high'][iw])} {unit}"
        )
        if d.nominal is not None:
            n = d.nominal
            s += (
                f"; at the paper's values ({d.point_label(n)}): {_ci(m[n], r['low'][n], r['high'][n])} {unit}"
            )
        lines.append(s + ".")
    if sens.get("conditions"):
        names = [p["name"] for p in d.params] if d.kind == "grid" else sens.get("parameters", [])
        key = "S1" if d.kind == "grid" else "SRC"
        for metric, label, _ in REPORT_METRICS:
            r = sens["conditions"][c][metric]
            v = np.asarray(r[key], dtype=float)
            if not names or not np.isfinite(v).any():
                continue
            i = int(np.nanargmax(np.abs(v)))
            ci = _ci(v[i], r[key + "_low"][i], r[key + "_high"][i])
            lines.append(sensitivity_finding(c, label, names[i], key, ci, r, grid=d.kind == "grid",
                                             only=len(names) == 1))
    if front.get(c):
        lines.append(
            f"{c}: Pareto front of error against time: " + "; ".join(d.point_label(i) for i in front[c]) + "."
        )
    if pw is not None:
        a, b = pw["pair"]
        for _, short in POWER_METRICS:
            ns = [row[short]["n80"] for row in pw["points"]]
            txt = []
            if d.nominal is not None:
                r = pw["points"][d.nominal][short]
                txt.append(
                    f"at the paper's values {_n80_text(r['n80'])} (difference {b} - {a} "
                    f"{_ci(r['diff'], r['diff_low'], r['diff_high'], 3)}, p = {_p(r['p_all'])} with all "
                    f"{r['operators']})"
                )
            if pw.get("pooled"):
                r = pw["pooled"][short]
                txt.append(
                    f"pooled over the {len(d.points)} points (each operator's mean over them) difference "
                    f"{_ci(r['diff'], r['diff_low'], r['diff_high'], 3)}, p = {_p(r['p_all'])} with "
                    f"{r['operators']} operators, {_n80_text(r['n80'])}"
                )
            found = [n for n in ns if n is not None]
            rng = f"{min(found)} to {max(found)}" if found else "none"
            txt.append(
                f"{len(found)} of {len(ns)} design points reach 80 % power within {POWER_NS[-1]} operators "
                f"(n from {rng})"
            )
            lines.append(f"{a} vs {b}, {short}: " + "; ".join(txt) + ".")
    failed = int(sum(1 for e in d.t["error"] if e))
    timeouts = int(sum(1 for x in d.t["completed"] if x is False))
    lines.append(
        f"{len(d.t['condition'])} trials: {timeouts} did not complete two loops in time, {failed} raised an "
        "error."
    )
    return lines


ALPHA = 0.05


def anova_says_noise(r: Mapping[str, Any]) -> bool:
    """True when the ANOVA of a grid's points (``points_anova``) does not find them different
    beyond the operators' noise (p >= 0.05, or no p)."""
    pa = r.get("anova_p", math.nan)
    return not (isinstance(pa, (int, float)) and math.isfinite(pa) and pa < ALPHA)


def sensitivity_finding(
    c: str, label: str, name: str, key: str, ci: str, r: Mapping[str, Any], *, grid: bool, only: bool
) -> str:
    """One finding on which parameter matters, worded by the ANOVA for a grid: a parameter
    "matters most" only when the points differ beyond the operators' noise."""
    if not grid:
        return (
            f"{c}, {label}: {name} has the largest standardized regression coefficient ({key} {ci}"
            + (", the only parameter" if only else "")
            + f"; R^2 {r['R2']:.2f})."
        )
    pa = r.get("anova_p", math.nan)
    ratio = r.get("noise_ratio", math.nan)
    if anova_says_noise(r):
        return (
            f"{c}, {label}: the design points do not differ beyond the operators' noise (ANOVA p = "
            f"{_p(pa)}; noise ratio 1/F = {_f2(ratio)}), so no parameter can be said to matter; the "
            f"Sobol indices (largest: {name}, {key} {ci}) then only split that noise."
        )
    return (
        f"{c}, {label}: {name} matters most ({key} {ci}" + (", the only parameter" if only else "")
        + f"; the design points differ beyond the operators' noise: ANOVA p = {_p(pa)}, noise ratio "
        f"1/F = {_f2(ratio)})."
    )


def _f2(v: Any) -> str:
    return f"{v:.2f}" if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"


def _n80(n: int | None) -> str:
    return str(n) if n is not None else f"> {POWER_NS[-1]}"


def _n80_text(n: int | None) -> str:
    """'n80 = 15' or 'n80 > 200' (the operators for 80 % power)."""
    return f"n80 = {n}" if n is not None else f"n80 > {POWER_NS[-1]}"


def _p(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.3g}"


def render_report(out: str | Path) -> dict[str, Any]:
    """Write ``out``/report.md, its figures and summary.json from the sweep's table."""
    out = Path(out)
    d = _Data(out)
    eff = _effects(d)
    pp = _per_point(d)
    sens = _sensitivity(d, pp)
    pw = _power(d, pp)
    front = _pareto(d, pp)
    figs: dict[str, str] = {}
    for name in eff:
        fn = f"effect_{_safe(name)}.png"
        _fig_effect(out / fn, d, name, eff[name])
        figs[f"effect:{name}"] = fn
    _fig_pareto(out / "pareto.png", d, pp, front, sens)
    figs["pareto"] = "pareto.png"
    if sens.get("conditions") and (d.kind == "grid" or sens.get("parameters")):
        _fig_sensitivity(out / "sensitivity.png", d, sens)
        figs["sensitivity"] = "sensitivity.png"
    if pw is not None:
        _fig_power(out / "power.png", d, pw)
        figs["power"] = "power.png"
    if d.kind == "grid" and len(d.params) == 2:
        _fig_heatmap(out / "grid.png", d, pp)
        figs["grid"] = "grid.png"
    findings = _findings(d, pp, sens, pw, front)
    summary = {
        "findings": findings,
        "effects": eff,
        "points": {
            c: {m: {k: v for k, v in r.items() if k != "M"} for m, r in pm.items()} for c, pm in pp.items()
        },
        "sensitivity": sens,
        "pareto": front,
        "power": pw,
        "figures": figs,
        "run": d.run,
    }
    write_json(out / "summary.json", summary, indent=2)
    write_text(out / "report.md", _markdown(_ReportParts(d, eff, pp, sens, pw, front, figs, findings)))
    return summary


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)


@dataclass(frozen=True)
class _ReportParts:
    """What report.md is written from: the trials and the analyses of ``write_report``."""

    data: _Data
    effects: Mapping[str, Any]  # parameter name -> its groups and each condition's metric intervals
    per_point: Mapping[str, Any]  # condition -> metric -> mean, low, high at each design point
    sensitivity: Mapping[str, Any]  # the indices of each condition and metric
    power: Mapping[str, Any] | None  # None without both conditions of POWER_PAIR
    front: Mapping[str, list[int]]  # condition -> the design points on its Pareto front
    figures: Mapping[str, str]  # figure key -> file name
    findings: list[str]


def _markdown(parts: _ReportParts) -> str:
    """report.md, one section after the other."""
    sections = (_md_header, _md_findings, _md_effects, _md_pareto, _md_sensitivity, _md_power, _md_methods)
    L: list[str] = []
    for section in sections:
        L.extend(section(parts))
    return "\n".join(L)



def _md_header(parts: _ReportParts) -> list[str]:
    """The title, the design and its parameters, the operators, the last run, the intervals."""
    d = parts.data
    s = d.spec
    L: list[str] = [f"# Sweep: {s['name']}", ""]
    L.append(
        f"{s['design']['kind'].capitalize()} design of {len(d.points)} points x {d.n_ops} simulated "
        "operators x "
        f"{len(d.conditions)} condition(s) ({', '.join(d.conditions)}) x {s['trials']} trial(s) = "
        f"{s['total_trials']} trials; seed {s['seed']}"
        + ("; common random numbers across design points" if s.get("common_random_numbers") else "")
        + (f"; simulated time limit {s['timeout_s']:g} s per trial" if s.get("timeout_s") else "")
        + f". Spec: {_spec_source(s['source'])}. Table: `trials.parquet` (also `trials.csv`), one row per "
        "trial."
    )
    L.append("")
    if d.params:
        L.append("| parameter | values |")
        L.append("| --- | --- |")
        for p in d.params:
            v = ", ".join(_label(x) for x in p["values"]) if p["values"] is not None else p["dist"]
            L.append(f"| `{p['name']}` | {v} |")
        L.append("")
    L.append("Operators: " + "; ".join(f"{k} {v}" for k, v in s["operators"].items() if k != "n") + ".")
    L.append("")
    if d.run:
        r = d.run
        rate = r.get("trial_rate_per_s")
        rate_txt = f"{rate:.2f} trials/s" if isinstance(rate, (int, float)) and math.isfinite(rate) else "n/a"
        L.append(
            f"Last run: engine {r.get('engine')}, {r.get('jobs')} job(s); ran {r.get('ran')} trials "
            f"({r.get('resumed')} resumed from an earlier run) in {r.get('wall_s', float('nan')):.0f} s wall "
            f"({rate_txt})."
        )
        L.append("")
    L.append(
        "Every interval is a 95 % percentile bootstrap interval that resamples operators "
        f"({N_BOOT} resamples), not trials."
    )
    L.append("")
    return L


def _md_findings(parts: _ReportParts) -> list[str]:
    """The findings and the figure of the means at each design point."""
    figs = parts.figures
    findings = parts.findings
    L: list[str] = []
    L.append("## Findings")
    L.append("")
    L.extend(f"- {x}" for x in findings)
    L.append("")
    if "grid" in figs:
        L.append(f"![means at each design point]({figs['grid']})")
        L.append("")
    return L


def _md_effects(parts: _ReportParts) -> list[str]:
    """Each parameter's effect: a table of intervals per value and its figure."""
    d = parts.data
    eff = parts.effects
    figs = parts.figures
    L: list[str] = []
    L.append("## Effect of each parameter")
    L.append("")
    for name, e in eff.items():
        L.append(f"### `{name}`")
        L.append("")
        hdr = ["value"] + [f"{c} {lab} ({u})" for c in d.conditions for _, lab, u in REPORT_METRICS]
        L.append("| " + " | ".join(hdr) + " |")
        L.append("|" + " --- |" * len(hdr))
        for gi, g in enumerate(e["groups"]):
            x = e["x"][gi] if e["x"] is not None and d.kind == "random" else None
            cells = [g if x is None else f"bin {g} (about {x:g})"]
            for c in d.conditions:
                for metric, _, _ in REPORT_METRICS:
                    r = e["metrics"][metric][c]
                    cells.append(_ci(r["mean"][gi], r["low"][gi], r["high"][gi]))
            L.append("| " + " | ".join(str(x) for x in cells) + " |")
        L.append("")
        L.append(f"![{name}]({figs['effect:' + name]})")
        L.append("")
    return L


def _md_pareto(parts: _ReportParts) -> list[str]:
    """Error against completion time: each design point and whether it is on the front."""
    d = parts.data
    pp = parts.per_point
    front = parts.front
    figs = parts.figures
    L: list[str] = []
    L.append("## Error against time: the Pareto front")
    L.append("")
    L.append(
        "Each design point's mean error and mean completion time (over operators; a trial that did not "
        "complete is left out of the time). A point is on the front when no other point of the same "
        "condition has both a lower error and a lower time."
    )
    L.append("")
    L.append("| condition | point | error (mm) | time (s) | completed | front |")
    L.append("| --- | --- | --- | --- | --- | --- |")
    done = np.asarray([bool(x) for x in d.t["completed"]])
    for c in d.conditions:
        e = pp[c]["mean_error_mm"]
        t = pp[c]["completion_time_s"]
        for i in range(len(d.points)):
            m = (d.cond == c) & (d.point == i)
            share = f"{done[m].mean() * 100:.0f} %" if m.any() else "n/a"
            L.append(
                f"| {c} | {d.point_label(i)} | {_ci(e['mean'][i], e['low'][i], e['high'][i])} | "
                f"{_ci(t['mean'][i], t['low'][i], t['high'][i])} | {share} | "
                f"{'yes' if i in front[c] else ''} |"
            )
    L.append("")
    L.append(f"![Pareto front]({figs['pareto']})")
    L.append("")
    return L


def _md_sensitivity(parts: _ReportParts) -> list[str]:
    """Which parameters matter: Sobol indices on a grid, regression coefficients otherwise."""
    d = parts.data
    sens = parts.sensitivity
    figs = parts.figures
    L: list[str] = []
    L.append("## Which parameters matter")
    L.append("")
    if not sens.get("conditions"):
        L.append("The design has no parameter (or none with numeric values).")
    elif d.kind == "grid":
        L.append(
            "First-order Sobol indices S1 = Var(E[Y | x_i]) / Var(Y) and total indices ST = 1 - Var(E[Y | "
            "x_~i]) / Var(Y), "
            "computed exactly from the grid of design-point means Y (the ANOVA decomposition of the full "
            "factorial, "
            "every grid value weighted equally), with bootstrap intervals over operators. ST - S1 is the "
            "part of "
            "x_i's effect that comes through interactions. Whether the points differ beyond noise at all: "
            "the two-way ANOVA (operators x points, no replication; the same operators at every point) "
            "F = MS_points / MS_residual and its p-value; the noise ratio 1 / F is the variance between "
            "point means that the operator x point noise alone would give, over the variance seen (a "
            "ratio, not a share: about 1 or more when the points differ no more than noise would make "
            "them). With p >= 0.05 the points are not distinguishable from noise and the indices only "
            "split that noise between the parameters: such rows are marked *noise*."
        )
        L.append("")
        names = [p["name"] for p in d.params]
        L.append(
            "| condition | metric | "
            + " | ".join(f"S1 {n}" for n in names)
            + " | "
            + " | ".join(f"ST {n}" for n in names)
            + " | noise ratio 1/F | ANOVA p |"
        )
        L.append("|" + " --- |" * (4 + 2 * len(names)))
        for c in d.conditions:
            for metric, label, _ in REPORT_METRICS:
                r = sens["conditions"][c][metric]
                if "S1_low" not in r:
                    L.append(f"| {c} | {label} | " + " | ".join(["n/a"] * (2 * len(names) + 2)) + " |")
                    continue
                s1 = [_ci(r["S1"][i], r["S1_low"][i], r["S1_high"][i]) for i in range(len(names))]
                st = [_ci(r["ST"][i], r["ST_low"][i], r["ST_high"][i]) for i in range(len(names))]
                L.append(
                    f"| {c} | {label} | "
                    + " | ".join(s1 + st)
                    + f" | {_f2(r['noise_ratio'])} | {_p(r.get('anova_p', math.nan))}"
                    + (" (*noise*)" if anova_says_noise(r) else "") + " |"
                )
    else:
        L.append(
            "Standardized regression coefficients: the design-point means Y regressed linearly on the design "
            "values, "
            "both standardized (SRC_i = b_i sd(x_i) / sd(Y)); for independent inputs SRC_i^2 is the share of "
            "Var(Y) "
            "that x_i explains linearly and R^2 says how much a linear model explains at all. Bootstrap "
            "intervals over operators."
        )
        L.append("")
        names = sens.get("parameters", [])
        L.append("| condition | metric | " + " | ".join(f"SRC {n}" for n in names) + " | R^2 |")
        L.append("|" + " --- |" * (3 + len(names)))
        for c in d.conditions:
            for metric, label, _ in REPORT_METRICS:
                r = sens["conditions"][c][metric]
                if "SRC_low" not in r:
                    L.append(f"| {c} | {label} | " + " | ".join(["n/a"] * (len(names) + 1)) + " |")
                    continue
                v = [_ci(r["SRC"][i], r["SRC_low"][i], r["SRC_high"][i]) for i in range(len(names))]
                L.append(f"| {c} | {label} | " + " | ".join(v) + f" | {r['R2']:.2f} |")
    L.append("")
    if "sensitivity" in figs:
        L.append(f"![sensitivity]({figs['sensitivity']})")
        L.append("")
    return L


def _md_power(parts: _ReportParts) -> list[str]:
    """Power of the study test for POWER_PAIR: the operators needed at each design point."""
    d = parts.data
    pw = parts.power
    figs = parts.figures
    L: list[str] = []
    L.append(f"## Power: how many operators for {POWER_PAIR[0]} vs {POWER_PAIR[1]}")
    L.append("")
    if pw is None:
        L.append(f"Needs both {POWER_PAIR[0]} and {POWER_PAIR[1]} among the conditions.")
    else:
        a, b = pw["pair"]
        L.append(
            f"The study's test: a two-sided paired Wilcoxon signed-rank test of {a} against {b} on "
            "per-operator means "
            "(over the operator's trials at that design point), significant at p < 0.05. Power with n "
            "operators: the share of "
            f"{N_POWER_REPS} resamples of n operators (with replacement, from the sweep's {d.n_ops}) in "
            "which the test "
            f"is significant; n80 is the smallest n tried ({', '.join(map(str, POWER_NS))}) with power >= "
            "0.8. Beyond "
            f"{d.n_ops} this extrapolates from the sweep's operators."
        )
        L.append("")
        L.append(f"| point | error: {b} - {a} (mm) | p (all) | n80 | time: {b} - {a} (s) | p (all) | n80 |")
        L.append("| --- | --- | --- | --- | --- | --- | --- |")
        for row in pw["points"]:
            cells = [d.point_label(row["point"]) + (" (paper)" if row["point"] == d.nominal else "")]
            for _, short in POWER_METRICS:
                r = row[short]
                cells += [_ci(r["diff"], r["diff_low"], r["diff_high"], 3), _p(r["p_all"]), _n80(r["n80"])]
            L.append("| " + " | ".join(cells) + " |")
        if pw.get("pooled"):
            cells = [f"pooled: each operator's mean over all {len(d.points)} points"]
            for _, short in POWER_METRICS:
                r = pw["pooled"][short]
                cells += [_ci(r["diff"], r["diff_low"], r["diff_high"], 3), _p(r["p_all"]), _n80(r["n80"])]
            L.append("| " + " | ".join(cells) + " |")
        L.append("")
        L.append(f"![power]({figs['power']})")
    L.append("")
    return L


def _md_methods(parts: _ReportParts) -> list[str]:
    """How the operators and the intervals were made."""
    L: list[str] = []
    L.append("## Methods")
    L.append("")
    L.append(
        "Each operator is a simulated person (vfkit.sim.operators) with parameters drawn from the spec's "
        "distributions; "
        "every operator runs every condition at every design point (a session per point, conditions in a "
        "Williams "
        "Latin-square order as in `vfkit study`). Means are first taken per operator (over their trials), "
        "then over "
        "operators; intervals resample operators with replacement. Completion time averages the trials that "
        "completed "
        "two loops. See docs/sweep.md."
    )
    L.append("")
    return L


def _spec_source(source: str) -> str:
    """The spec's name for the report: its file, or what gave it as a dict."""
    if source == "spec":
        return "given as a dict to `vfkit.sweep.run_sweep` (no file); written out in full in `sweep.json`"
    if source.endswith(".toml"):
        return f"`{source}` (also written out in full in `sweep.json`)"
    return f"{source} (written out in full in `sweep.json`)"


def report_section(
    out: str | Path, *, link_prefix: str | None = None, heading: str = "##", title: str | None = None
) -> str:
    """A markdown summary of the sweep in ``out`` (its findings and two figures) for another
    report; figure links are ``link_prefix``/FILE (default: the folder's name, for a report
    in ``out``'s parent); ``title`` replaces "Beyond the paper: a parameter sweep (NAME)"."""
    out = Path(out)
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        render_report(out)
    summary = json.loads(summary_path.read_text())
    spec = json.loads((out / "sweep.json").read_text())
    prefix = out.name if link_prefix is None else link_prefix
    pre = f"{prefix}/" if prefix else ""
    L = [f"{heading} {title or 'Beyond the paper: a parameter sweep'} ({spec['name']})", ""]
    params = ", ".join(f"`{p['name']}`" for p in spec["parameters"]) or "no parameter"
    L.append(
        f"A {spec['design']['kind']} design over {params} ({len(spec['points'])} points), "
        f"{spec['operators']['n']} "
        f"simulated operators, conditions {', '.join(spec['conditions'])}: {spec['total_trials']} trials "
        f"(95 % bootstrap intervals over operators). Full report: [{pre}report.md]({pre}report.md)."
    )
    L.append("")
    L.extend(f"- {x}" for x in summary["findings"])
    L.append("")
    figs = summary.get("figures", {})
    for key, alt in (
        ("pareto", "error against time over design points"),
        ("sensitivity", "which parameters matter"),
    ):
        if key in figs:
            L.append(f"![{alt}]({pre}{figs[key]})")
            L.append("")
    return "\n".join(L)
