"""The sweep's table: rows stream to append-only part files as trials finish, and are
finalized into one sorted table (docs/sweep.md, "The table").

* ``DIR/parts/part-*.jsonl``: one JSON line per finished trial (its key, its fingerprint,
  its metrics and the whole row), written and flushed (``fsync``) before the trial counts as
  done. Each run appends to a new part file and never rewrites an old one, so a kill at any
  moment loses at most the trials in flight; a line cut short by the kill has no newline
  and is ignored when the parts are read.
* ``DIR/trials.parquet`` (and the same rows as ``DIR/trials.csv``): every trial of the plan,
  sorted by (point, operator, condition, trial), written atomically at the end. Its
  columns are the plan's (design values, operator parameters, condition, seed) and the
  metrics'; a resumed run writes the same bytes as an uninterrupted one.

No NaN in JSON: a NaN metric is written as null in a part line and read back as NaN.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from vfkit.fileio import atomic_path, write_text

#: the per-trial metrics kept in the table (vfkit.teleop.metrics.trial_metrics; wall-clock
#: timings are left out: they differ from run to run and the table must not)
METRICS: tuple[tuple[str, str], ...] = (
    ("completed", "bool"),
    ("completion_time_s", "float"),
    ("mean_error_mm", "float"),
    ("peak_force_n", "float"),
    ("mean_force_n", "float"),
    ("peak_force_left_n", "float"),
    ("min_shaft_distance_mm", "float"),
    ("shaft_collisions", "int"),
    ("shaft_collision_time_s", "float"),
    ("anatomy_collisions", "int"),
    ("anatomy_collision_time_s", "float"),
    ("cavity_wall_exits", "int"),
    ("max_rcm_distance_mm", "float"),
    ("min_anatomy_clearance_tip_r1_mm", "float"),
    ("min_anatomy_clearance_tip_r2_mm", "float"),
    ("min_anatomy_clearance_shaft_r1_mm", "float"),
    ("min_anatomy_clearance_shaft_r2_mm", "float"),
    ("max_lvf_violation_mm", "float"),
    ("max_lvf_violation_after_entry_mm", "float"),
    ("qp_failures", "int"),
    ("nonfinite_outputs", "int"),
    ("joint_limit_violations", "int"),
    ("steps", "int"),
    ("error", "str"),
)
METRIC_TYPES = dict(METRICS)
TABLE_NAME = "trials.parquet"
CSV_NAME = "trials.csv"
PARTS_DIR = "parts"


def pick_metrics(m: Mapping[str, Any]) -> dict[str, Any]:
    """The table's metrics from a ``trial_metrics`` row (a missing one: NaN / None)."""
    out: dict[str, Any] = {}
    for k, t in METRICS:
        v = m.get(k)
        if t == "float":
            out[k] = float(v) if v is not None else math.nan
        elif t == "int":
            out[k] = int(v) if v is not None else None
        elif t == "bool":
            out[k] = bool(v) if v is not None else None
        else:
            out[k] = str(v) if v else ""
    return out


def failed_metrics(message: str) -> dict[str, Any]:
    """The metrics of a trial that raised: NaN / None, and what it raised."""
    return pick_metrics({"error": message})


def _json_value(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _restore(metrics: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(metrics)
    for k, t in METRICS:
        if t == "float" and out.get(k) is None:
            out[k] = math.nan
        elif t == "str" and out.get(k) is None:
            out[k] = ""
    return out


class PartWriter:
    """Appends finished trials to a new part file (created on the first row)."""

    def __init__(self, out: str | Path) -> None:
        self.dir = Path(out) / PARTS_DIR
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
        self.path = self.dir / f"part-{stamp}-{os.getpid()}-{time.monotonic_ns() % 10**9:09d}.jsonl"
        self._f: Any = None
        self.rows = 0

    def write(
        self, key: Sequence[int], fingerprint: str, base: Mapping[str, Any], metrics: Mapping[str, Any]
    ) -> None:
        if self._f is None:
            self.dir.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - kept open for the run
        rec = {
            "key": list(key),
            "fp": fingerprint,
            "metrics": {k: _json_value(v) for k, v in metrics.items()},
            "row": {k: _json_value(v) for k, v in {**base, **metrics}.items()},
        }
        self._f.write(json.dumps(rec, allow_nan=False, separators=(",", ":")) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        self.rows += 1

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


def read_parts(out: str | Path) -> dict[tuple[int, ...], dict[str, dict[str, Any]]]:
    """Every saved trial: key -> {fingerprint: metrics}. Cut-short or unreadable lines are
    skipped (the trial runs again)."""
    found: dict[tuple[int, ...], dict[str, dict[str, Any]]] = {}
    d = Path(out) / PARTS_DIR
    if not d.is_dir():
        return found
    for p in sorted(d.glob("part-*.jsonl")):
        try:
            text = p.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        for line in text.split("\n")[:-1]:  # the piece after the last newline is cut short
            try:
                rec = json.loads(line)
                key = tuple(int(x) for x in rec["key"])
                fp = str(rec["fp"])
                metrics = _restore(rec["metrics"])
            except (ValueError, KeyError, TypeError):
                continue
            found.setdefault(key, {}).setdefault(fp, metrics)
    return found


def _column_type(values: Iterable[Any]) -> str:
    vals = [v for v in values if v is not None]
    if vals and all(isinstance(v, bool) for v in vals):
        return "bool"
    if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return "int"
    if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return "float"
    return "str"


def _cell(v: Any, t: str) -> Any:
    if v is None:
        return None
    if t == "float":
        return float(v)
    if t == "str" and not isinstance(v, str):
        return json.dumps(v)
    return v


def build_rows(
    plan: Sequence[Any], results: Mapping[tuple[int, ...], Mapping[str, Any]]
) -> tuple[list[str], dict[str, str], list[dict[str, Any]]]:
    """(column names, their types, the rows in plan order) of the trials in ``results``."""
    rows = [{**p.base, **results[p.key]} for p in plan if p.key in results]
    names: list[str] = list(plan[0].base) if plan else []
    types = {n: _column_type(r.get(n) for r in rows) for n in names}
    for k, t in METRICS:
        names.append(k)
        types[k] = t
    for r in rows:
        for n in names:
            r[n] = _cell(r.get(n), types[n])
    return names, types, rows


def write_table(
    out: str | Path, names: Sequence[str], types: Mapping[str, str], rows: Sequence[Mapping[str, Any]]
) -> Path:
    """``DIR/trials.parquet`` and ``DIR/trials.csv``, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pa_types = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(), "str": pa.string()}
    schema = pa.schema([(n, pa_types[types[n]]) for n in names])
    table = pa.table({n: [r.get(n) for r in rows] for n in names}, schema=schema)
    out = Path(out)
    path = out / TABLE_NAME
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for r in rows:
        w.writerow([_csv(r.get(n)) for n in names])
    write_text(out / CSV_NAME, buf.getvalue())
    return path


def _csv(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else "nan"
    return str(v)


def read_table(path: str | Path) -> dict[str, list[Any]]:
    """A sweep table (``trials.parquet``, or the directory holding it) as column -> values."""
    import pyarrow.parquet as pq

    p = Path(path)
    if p.is_dir():
        p = p / TABLE_NAME
    return pq.read_table(p).to_pydict()
