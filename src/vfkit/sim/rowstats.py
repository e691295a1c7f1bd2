"""Every constraint row's worst distance and margin over a run (``vfkit simulate``'s
``rows``), user rows included.

For each row, at the step where its margin was smallest: the distance (the worst one: the
smallest for a keep-out row, the largest for a keep-in one), the margin and the bound. The
margin is ``RowDiagnostic.slack_m``: the signed room to the row's true boundary (without
the constraint's ``margin_m`` allowance), > 0 on the allowed side, < 0 when crossed by that
much. The distance is the row's distance (not squared), as ``RowDiagnostic.distance_m``.

Cost per step (about 3 us, some 3 % of an A3 step; only runs that ask, such as ``vfkit
simulate``): for the compiled kernel's rows with a fixed boundary (most rows) a running
minimum and maximum (one compiled call) of the row distances the step kept
(``ControlResult.step_buffer``); their distance and margin are monotone in that number, so
the extremes give the worst values after the run. Only rows computed in Python, rows with
a moving boundary and rows of other types are evaluated each step
(``RowConstraint.diagnostics_from_distances`` / ``row_diagnostics``), and the reference
backend (no step buffer) asks ``ControlResult.diagnostics()``.
"""

from __future__ import annotations

import math
from typing import Any, TypeGuard

import numpy as np
from numba import njit

from vfkit.constraints.base import RowConstraint, VFIConstraint


@njit(cache=True)
def _fold(buf, offset, lo, hi):  # type: ignore[no-untyped-def]
    """lo = min(lo, D), hi = max(hi, D) in place, D = the flat ``buf`` from ``offset`` on
    (NaN distances are skipped)."""
    flat = buf.reshape(-1)
    for i in range(lo.shape[0]):
        d = flat[offset + i]
        if d < lo[i]:
            lo[i] = d
        if d > hi[i]:
            hi[i] = d


def _fixed_vfi(con: RowConstraint) -> TypeGuard[VFIConstraint]:
    """A VFI row whose report is VFIConstraint's and whose boundary does not move."""
    if not isinstance(con, VFIConstraint):
        return False
    cls = type(con)
    return (
        cls.boundary is VFIConstraint.boundary
        and cls.report is VFIConstraint.report
        and cls.diagnostics_from_distances is VFIConstraint.diagnostics_from_distances
    )


class RowExtremes:
    """Running per-row minima of one controller's rows; ``update`` once per step with the
    step's ``ControlResult``, ``as_dict`` after the run."""

    def __init__(self, labels: tuple[str, ...]) -> None:
        self.labels = labels
        self.steps = 0
        #: label -> [distance, margin, bound] (m) at the step of the smallest margin, for the
        #: rows evaluated each step
        self._worst: dict[str, list[float]] = {}
        self._table: Any = None
        self._fast: list[tuple[str, VFIConstraint, int]] = []
        self._slow: list[tuple[RowConstraint, slice, bool]] = []
        self._lo = np.empty(0)
        self._hi = np.empty(0)
        self._offset = 0
        self._m = 0

    def _setup(self, table: Any) -> None:
        self._table = table
        self._offset = int(table.offset)
        self._m = max((sl.stop for _, sl, _ in table.blocks), default=0)
        self._lo = np.full(self._m, np.inf)
        self._hi = np.full(self._m, -np.inf)
        for con, sl, kernel in table.blocks:
            cls = type(con)
            if kernel and _fixed_vfi(con):
                for j, label in enumerate(con.labels):
                    self._fast.append((label, con, sl.start + j))
            elif (kernel and cls.diagnostics_from_distances is RowConstraint.diagnostics_from_distances) or (
                not kernel and cls.row_diagnostics is RowConstraint.row_diagnostics
            ):
                continue  # no distance (a rate limit): nothing to track
            else:
                self._slow.append((con, sl, kernel))

    def _note(self, label: str, d: float, b: float, slack: float) -> None:
        w = self._worst.get(label)
        if w is None:
            self._worst[label] = [d, slack, b]
        elif slack < w[1] or math.isnan(w[1]):
            w[0], w[1], w[2] = d, slack, b

    def update(self, res: Any) -> None:
        """Fold one step's rows in (``res``: a ``ControlResult``)."""
        table = res.row_table
        if table is None or not res.states:
            return
        self.steps += 1
        buf = res.step_buffer
        if buf is None:  # reference backend: every row from the states
            for label, rd in res.diagnostics().items():
                self._note(label, rd.distance_m, rd.bound_m, rd.slack_m)
            return
        if table is not self._table:
            self._setup(table)
        _fold(buf, self._offset, self._lo, self._hi)
        if not self._slow:
            return
        D = buf.reshape(-1)[self._offset : self._offset + self._m]
        for con, sl, kernel in self._slow:
            if kernel:
                vals = con.diagnostics_from_distances(D[sl.start : sl.stop].tolist(), res.t)
            else:
                vals = con.row_diagnostics(res.states, res.t)
            for label, (d, b, slack) in zip(con.labels, vals):
                self._note(label, float(d), float(b), float(slack))

    def worst(self) -> dict[str, tuple[float, float, float]]:
        """label -> (distance m, margin m, bound m) at the row's smallest margin over the
        run (the worst distance: the smallest for a keep-out row, the largest for a keep-in
        one); NaN for rows without a distance (rate limits); in the controller's row order."""
        out: dict[str, tuple[float, float, float]] = {}
        fast: dict[str, tuple[float, float, float]] = {}
        if self.steps:
            for label, con, i in self._fast:
                lo, hi = float(self._lo[i]), float(self._hi[i])
                if not (math.isfinite(lo) and math.isfinite(hi)):
                    fast[label] = (math.nan, math.nan, math.nan)
                    continue
                d_lo, b, s_lo = con.report(lo, 0.0)
                d_hi, _, s_hi = con.report(hi, 0.0)
                fast[label] = (d_lo, s_lo, b) if s_lo <= s_hi else (d_hi, s_hi, b)
        nan3 = (math.nan, math.nan, math.nan)
        for label in self.labels:
            if label in fast:
                out[label] = fast[label]
            else:
                w = self._worst.get(label)
                out[label] = (w[0], w[1], w[2]) if w is not None else nan3
        return out

    def as_dict(self) -> dict[str, dict[str, float]]:
        """label -> {worst_distance_mm, min_margin_mm, bound_mm} for JSON, the rows that have
        a distance (``without_distance`` lists the others)."""
        return {
            label: {
                "worst_distance_mm": round(d * 1e3, 6), "min_margin_mm": round(s * 1e3, 6),
                "bound_mm": round(b * 1e3, 6),
            }
            for label, (d, s, b) in self.worst().items()
            if math.isfinite(d) and math.isfinite(s) and math.isfinite(b)
        }

    def without_distance(self) -> list[str]:
        """The rows that have no distance (rate limits such as the entry-point speed)."""
        w = self.worst()
        return [label for label in self.labels if not math.isfinite(w[label][1])]
