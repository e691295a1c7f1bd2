"""What the sweep report reads (a sweep directory's table and spec, grouped as the report
needs) and how it writes numbers (intervals, p-values, operator counts)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.sweep.stats import POWER_NS, _sort_key, operator_means
from vfkit.sweep.table import read_table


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


ALPHA = 0.05


def anova_says_noise(r: Mapping[str, Any]) -> bool:
    """True when the ANOVA of a grid's points (``points_anova``) does not find them different
    beyond the operators' noise (p >= 0.05, or no p)."""
    pa = r.get("anova_p", math.nan)
    return not (isinstance(pa, (int, float)) and math.isfinite(pa) and pa < ALPHA)


def _f2(v: Any) -> str:
    return f"{v:.2f}" if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"


def _n80(n: int | None) -> str:
    return str(n) if n is not None else f"> {POWER_NS[-1]}"


def _n80_text(n: int | None) -> str:
    """'n80 = 15' or 'n80 > 200' (the operators for 80 % power)."""
    return f"n80 = {n}" if n is not None else f"n80 > {POWER_NS[-1]}"


def _p(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.3g}"
