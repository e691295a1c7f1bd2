"""What a study is, whoever its operators are: the trial row's columns, the order of the
conditions, the summary with its tests, and the paper's own numbers to set beside it.

Shared by the study with simulated operators (``vfkit.experiments.study``, which runs the
trials and writes these rows) and the study with people (``vfkit.userstudy``: its protocol
orders the conditions as the simulated operators' are, its analysis summarizes the rows the
same way), so that both give the same tables.

Design: replicated balanced Latin squares (Williams 1949, ``williams_sequences``).
Statistics: scipy.stats.wilcoxon (two-tailed signed-rank), paired by (operator, trial).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from scipy.stats import wilcoxon


class PaperResult(NamedTuple):
    """One condition's result in the paper: median completion time and mean guide error."""

    median_time_s: float
    mean_error_mm: float


#: the paper's Table II (simulation study, naive users) and Table III (experiment, surgeons)
PAPER_TABLE_II = {
    "A1": PaperResult(14.56, 2.267), "A2": PaperResult(17.12, 1.261), "A3": PaperResult(17.10, 1.211),
}
PAPER_TABLE_III = {
    "expert": {"B1": PaperResult(33.0, 0.89), "B2": PaperResult(32.0, 0.59)},
    "intermediate": {"B1": PaperResult(31.5, 2.16), "B2": PaperResult(28.0, 1.92)},
    "total": {"B1": PaperResult(32.0, 1.82), "B2": PaperResult(31.0, 1.40)},
}

#: one trial's row (trials.csv, ``LOG.result.json``): these columns, then any others
TRIAL_COLUMNS = (
    "operator",
    "condition",
    "trial",
    "completion_time_s",
    "mean_error_mm",
    "shaft_collisions",
    "min_shaft_distance_mm",
    "anatomy_collisions",
    "max_rcm_distance_mm",
    "mean_force_n",
    "peak_force_n",
)


def williams_sequences(k: int) -> list[list[int]]:
    """Carry-over balanced sequences of k conditions (2k of them for odd k, k for even k)."""
    base = [0]
    lo, hi = 1, k - 1
    for j in range(1, k):
        if j % 2 == 1:
            base.append(lo)
            lo += 1
        else:
            base.append(hi)
            hi -= 1
    seqs = [[(c + r) % k for c in base] for r in range(k)]
    if k % 2 == 1:
        seqs += [list(reversed(s)) for s in seqs]
    return seqs


def condition_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    times = np.array([r["completion_time_s"] for r in rows], dtype=float)
    errs = np.array([r["mean_error_mm"] for r in rows], dtype=float)
    return {
        "median_time_s": float(np.nanmedian(times)) if np.isfinite(times).any() else float("nan"),
        "mean_error_mm": float(np.nanmean(errs)) if np.isfinite(errs).any() else float("nan"),
        "shaft_collisions": int(sum(r["shaft_collisions"] for r in rows)),
        "anatomy_collisions": int(sum(r["anatomy_collisions"] for r in rows)),
        "trials_with_anatomy_collision": int(sum(r["anatomy_collisions"] > 0 for r in rows)),
        "anatomy_collision_time_s": float(sum(r.get("anatomy_collision_time_s", 0.0) for r in rows)),
        "anatomy_geoms_hit": sorted({g for r in rows for g in r.get("anatomy_geoms_hit", [])}),
        "cavity_wall_exits": int(sum(r.get("cavity_wall_exits", 0) for r in rows)),
        "trials": len(rows),
        "completed": int(sum(bool(r["completed"]) for r in rows)),
        "trials_with_shaft_collision": int(sum(r["shaft_collisions"] > 0 for r in rows)),
        "shaft_collision_time_s": float(sum(r["shaft_collision_time_s"] for r in rows)),
        "min_shaft_distance_mm": float(min(r["min_shaft_distance_mm"] for r in rows)),
        "max_rcm_distance_mm": float(max(r["max_rcm_distance_mm"] for r in rows)),
        "mean_force_n": float(np.mean([r["mean_force_n"] for r in rows])),
        "peak_force_n": float(max(r["peak_force_n"] for r in rows)),
        "qp_failures": int(sum(r["qp_failures"] for r in rows)),
        "median_error_mm": float(np.nanmedian(errs)) if np.isfinite(errs).any() else float("nan"),
    }


#: fewer usable pairs than this give no p-value (NaN, written null, shown "n/a"): a signed-rank
#: test of one pair has p = 1 whatever the difference, which would read as a finding
MIN_WILCOXON_PAIRS = 2


def paired_wilcoxon(rows: Sequence[dict[str, Any]], a: str, b: str) -> dict[str, Any]:
    """Two-tailed Wilcoxon signed-rank of condition a vs b, paired by (operator, trial); a
    metric with fewer than ``MIN_WILCOXON_PAIRS`` usable pairs has p = NaN (no test)."""
    ka = {(r["operator"], r["trial"]): r for r in rows if r["condition"] == a}
    kb = {(r["operator"], r["trial"]): r for r in rows if r["condition"] == b}
    keys = sorted(set(ka) & set(kb))
    out: dict[str, Any] = {"pairs": len(keys)}
    for metric, name in (("completion_time_s", "time_p"), ("mean_error_mm", "error_p")):
        x = np.array([ka[k][metric] for k in keys], dtype=float)
        y = np.array([kb[k][metric] for k in keys], dtype=float)
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() < MIN_WILCOXON_PAIRS or np.all(x[ok] == y[ok]):
            out[name] = float("nan") if ok.sum() < MIN_WILCOXON_PAIRS else 1.0
            continue
        out[name] = float(wilcoxon(x[ok], y[ok], alternative="two-sided").pvalue)
    return out


def summarize(rows: Sequence[dict[str, Any]], conditions: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {
        "conditions": {c: condition_summary([r for r in rows if r["condition"] == c]) for c in conditions},
        "wilcoxon": {},
    }
    for i in range(len(conditions)):
        for j in range(i + 1, len(conditions)):
            a, b = conditions[i], conditions[j]
            out["wilcoxon"][f"{a}-{b}"] = paired_wilcoxon(rows, a, b)
    return out
