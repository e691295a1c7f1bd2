"""The sweep report's methods (docs/sweep.md, "The report"), each usable on any table:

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

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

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
