"""The guarantee on a real arm, measured (docs/controller.md, "On a real arm"; the report's
section beyond the paper): the worst excess of the measured arm beyond every boundary
against the servo's delay and bandwidth, vfkit before servo models (rows from the joint
states as read) beside the servo mode (rows from the command, acceleration box, margins,
follow check), on two tasks:

- **task**: the paper's looping task with A3 and a simulated naive operator
  (``run_trial``; the arms behind the servo; the excess computed from the measured joints);
- **pushes**: the adversarial protocol of the issue (targets pushing each tooltip 10-15 mm
  out and back in 0.3-0.5 s, ``vfkit.sim.servo.push_run``);
- **anatomy task** and **anatomy pushes**: both again with A3_ANATOMY (A3 with the thorax
  as a mesh keep-out on both tooltips, docs/anatomy.md), for the slower models of the grid
  and the presets (``ANATOMY_MODELS``).

``run_servo_table(out, jobs=...)`` writes ``out/cases.csv``, ``out/summary.json`` and
``out/servo_excess.png``; ``servo_section(summary)`` is the report's markdown.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from concurrent.futures import as_completed
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.controller.servo import SERVO_PRESETS, ServoModel
from vfkit.fileio import write_json, write_text
from vfkit.presets import get_preset, make_controller
from vfkit.procs import worker_pool
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import naive_profiles
from vfkit.sim.servo import measured_rows, push_run
from vfkit.teleop.metrics import guide_error_series
from vfkit.workspace import build_workspace, with_servos

#: the delays (ms) and lags (name, order, bandwidth Hz) of the grid; then the presets
DELAYS_MS = (0.0, 2.0, 5.0, 10.0, 20.0)
LAGS = (("no lag", 0, 0.0), ("30 Hz", 1, 30.0), ("10 Hz", 1, 10.0))
PRESET_CASES = ("industrial", "surgical")
#: the presets again with this delay (ms): their bandwidths, limits and encoders at 10 ms
PRESET_DELAY_MS = 10.0
CONTROLLERS = ("before", "servo mode")
#: the rows reported (label, column); a label ending in "." is every row it begins (the
#: mesh keep-out's rows, A3_ANATOMY only)
FIXTURES = (
    ("entry_sphere.R1", "entry R1"), ("entry_sphere.R2", "entry R2"), ("shaft_shaft", "shaft-shaft"),
    ("lvf.cylinder", "LVF cylinder"), ("lvf.plane_min", "LVF plane min"), ("lvf.plane_max", "LVF plane max"),
    ("mesh.R1.", "mesh R1"), ("mesh.R2.", "mesh R2"),
)
#: the tasks: (name, preset, trial or pushes)
TASKS = (
    ("task", "A3", "task"), ("pushes", "A3", "pushes"),
    ("anatomy task", "A3_ANATOMY", "task"), ("anatomy pushes", "A3_ANATOMY", "pushes"),
)
#: the models the anatomy tasks run (the grid's names, and the presets)
ANATOMY_MODELS = ("10 ms, 30 Hz", "10 ms, 10 Hz", "industrial", "surgical")
TASK_SECONDS = 25.0
PUSH_SECONDS = 6.0


def cases() -> list[dict[str, Any]]:
    """Every (servo model, controller, task) of the table, in its order."""
    out: list[dict[str, Any]] = []
    models: list[tuple[str, ServoModel]] = []
    for lag, order, bw in LAGS:
        for d in DELAYS_MS:
            m = ServoModel(name=f"{d:g} ms, {lag}", delay_s=d * 1e-3, order=order, bandwidth_hz=bw)
            models.append((lag, m))
    for name in PRESET_CASES:
        models.append(("preset", SERVO_PRESETS[name]))
    for name in PRESET_CASES:
        m = SERVO_PRESETS[name]
        models.append(("preset", dataclasses.replace(
            m, name=f"{name}, {PRESET_DELAY_MS:g} ms", delay_s=PRESET_DELAY_MS * 1e-3)))
    for task, _, _ in TASKS:
        for lag, m in models:
            if task.startswith("anatomy") and m.name not in ANATOMY_MODELS:
                continue
            for c in CONTROLLERS:
                out.append({"task": task, "lag": lag, "model": m, "controller": c})
    return out


def _worst(rows: dict[str, Any], label: str) -> float:
    """A column's worst excess (mm, > 0 crossed; NaN: the task has no such row, or its rows
    never had a feature within reach, as a mesh keep-out's beyond its influence distance)."""
    if label.endswith("."):
        vals = [-float(r["min_margin_mm"]) for lab, r in rows.items() if lab.startswith(label)]
        vals = [v for v in vals if math.isfinite(v)]
        return max(vals) if vals else math.nan
    r = rows.get(label)
    return -float(r["min_margin_mm"]) if r else math.nan


def run_case(case: dict[str, Any]) -> dict[str, Any]:
    """One case's row: worst excess per fixture (mm, > 0 crossed), stops, cost."""
    m: ServoModel = case["model"]
    before = case["controller"] == "before"
    assumed = dataclasses.replace(m, rows="measured") if before else m
    ws = with_servos(build_workspace(), assumed)
    _, preset_name, kind = next(t for t in TASKS if t[0] == case["task"])
    preset = get_preset(preset_name)
    row: dict[str, Any] = {
        "task": case["task"], "servo": m.name, "delay_ms": m.delay_s * 1e3, "lag": case["lag"],
        "order": m.order, "bandwidth_hz": m.bandwidth_hz, "controller": case["controller"],
    }
    if kind == "task":
        spec = TrialSpec(preset=preset, profile=naive_profiles()[1], seed=3, timeout_s=TASK_SECONDS,
                         workspace=ws, servo=m)
        r = run_trial(spec)
        meta = r["meta"]
        log = r["log"]
        sv = meta.get("servo") or {"stops": 0, "box_released": 0}  # an ideal arm: the trial as before
        rows = sv["rows_measured"] if "rows_measured" in sv else measured_rows(
            make_controller(preset, ws), log["q"], log["t"]
        )
        ct = meta["completion_time_s"]
        k = len(log["t"]) if ct is None else int(round(ct / 1e-3)) + 1
        err, _, _ = guide_error_series({kk: v[:k] for kk, v in log.items()}, preset.r_guide_m)
        row.update(
            safe_stops=int(meta["qp_failures"]), relaxed_steps=int(meta["relaxed_steps"]),
            follow_stops=int(sv["stops"]), box_widened=int(sv["box_released"]),
            completion_time_s=ct if ct is not None else math.nan,
            cost_mm=float(np.abs(err).mean() * 1e3), pinned=math.nan,
        )
    else:
        ctrl = make_controller(preset, ws)
        rng = np.random.default_rng(29)
        out = push_run(ctrl, ws, m, rng, seconds=PUSH_SECONDS, rows_from_measured=before)
        rows = out["rows"]
        row.update(
            safe_stops=int(out["stops"]), relaxed_steps=int(ctrl.relaxed_steps), follow_stops=0,
            box_widened=int(out["box_released"]), completion_time_s=math.nan,
            cost_mm=float(out["mean_tracking_error_mm"]), pinned=float(out["pinned"]),
        )
    for label, col in FIXTURES:
        row[col] = _worst(rows, label)
    row["worst"] = max(row[c] for _, c in FIXTURES if math.isfinite(row[c]))
    return row


COLUMNS = (
    "task", "servo", "delay_ms", "lag", "order", "bandwidth_hz", "controller", *[c for _, c in FIXTURES],
    "worst", "safe_stops", "relaxed_steps", "follow_stops", "box_widened", "pinned", "completion_time_s",
    "cost_mm",
)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.6g}"
    return str(v)


def run_servo_table(out: str | Path, *, jobs: int = 2, progress: Any = None) -> dict[str, Any]:
    """Every case (``cases``) on ``jobs`` processes; writes cases.csv, summary.json and the
    figure; returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    todo = cases()
    rows: list[dict[str, Any] | None] = [None] * len(todo)
    if jobs <= 1:
        for i, c in enumerate(todo):
            rows[i] = run_case(c)
            if progress is not None:
                progress.update(1)
    else:
        with worker_pool(jobs) as ex:
            futs = {ex.submit(run_case, c): i for i, c in enumerate(todo)}
            for f in as_completed(futs):
                rows[futs[f]] = f.result()
                if progress is not None:
                    progress.update(1)
    done = [r for r in rows if r is not None]
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(COLUMNS)
    for r in done:
        w.writerow([_fmt(r[c]) for c in COLUMNS])
    write_text(out / "cases.csv", buf.getvalue())
    summary = {"rows": done, "fixtures": [c for _, c in FIXTURES], "task_seconds": TASK_SECONDS,
               "push_seconds": PUSH_SECONDS}
    write_json(out / "summary.json", json.loads(json.dumps(summary, default=_nan_none)))
    figure(done, out / "servo_excess.png")
    return summary


def _nan_none(v: Any) -> Any:
    return None


def figure(rows: list[dict[str, Any]], path: Path) -> None:
    """Worst excess over the fixtures against the delay, per lag, before and in servo mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8), sharey=True)
    colors = {"no lag": "tab:blue", "30 Hz": "tab:orange", "10 Hz": "tab:green"}
    for ax, task in zip(axes, ("task", "pushes")):
        for lag, _, _ in LAGS:
            for c, style in zip(CONTROLLERS, ("--", "-")):
                pts = sorted((r["delay_ms"], r["worst"]) for r in rows
                             if r["task"] == task and r["lag"] == lag and r["controller"] == c)
                if pts:
                    x, y = zip(*pts)
                    ax.plot(x, y, style, marker="o", color=colors[lag], label=f"{lag}, {c}")
        ax.axhline(0.05, color="k", lw=0.8, ls=":")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_yscale("symlog", linthresh=0.05)
        ax.set_xlabel("transport delay [ms]")
        ax.set_title(
            "the paper's task (A3, simulated operator)" if task == "task" else "pushes (10-15 mm, 0.3-0.5 s)"
        )
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("worst excess of the measured arm [mm]\n(> 0: a boundary crossed; dotted: 0.05 mm)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _cell(v: Any, nd: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, float):
        s = f"{v:+.{nd}f}"
        return f"**{s}**" if v > 0.05 else s
    return str(v)


def servo_table_md(summary: dict[str, Any], task: str) -> list[str]:
    """One task's rows as a markdown table (the columns of the fixtures it has)."""
    preset = next((p for t, p, _ in TASKS if t == task), "A3")
    fx = [c for lab, c in FIXTURES
          if c in summary["fixtures"] and (preset == "A3_ANATOMY" or not lab.startswith("mesh"))]
    trial = task.endswith("task")
    L = ["| servo | controller | " + " | ".join(fx) + " | safe stops | box widened | cost [mm] |"
         + (" time [s] |" if trial else " at speed limit |")]
    L.append("|---" * (len(fx) + 5 + 1) + "|")
    for r in summary["rows"]:
        if r["task"] != task:
            continue
        ct = r["completion_time_s"]
        done = ct is not None and math.isfinite(ct)
        last = (f"{ct:.2f}" if done else "not done") if trial else f"{100 * r['pinned']:.0f}%"
        L.append(
            f"| {r['servo']} | {r['controller']} | " + " | ".join(_cell(r[c]) for c in fx)
            + f" | {r['safe_stops']} | {r['box_widened']} | {r['cost_mm']:.3f} | {last} |"
        )
    return L


def servo_section(summary: dict[str, Any], *, heading: str = "###") -> list[str]:
    """The report's section beyond the paper: the tables and the figure."""
    L = [f"{heading} The guarantee on a real arm: servo delay and bandwidth\n"]
    L.append(
        "Each arm behind a servo: a transport delay, a first-order lag of the stated bandwidth (or none), "
        "and the two presets of `vfkit.controller.servo` (docs/controller.md, \"On a real arm\"). Worst "
        "excess of the *measured* arm beyond each boundary in mm (> 0: crossed; bold beyond 0.05 mm), "
        "computed from the measured joints. *before*: the rows built from the joint states as read "
        "(vfkit without a servo model); *servo mode*: the rows from the command, the command's "
        "acceleration box, the margin from the lag bound and the follow check. Cost: mean distance of "
        "R2's tooltip to the guide cylinder (task) or mean tooltip tracking error (pushes).\n"
    )
    L.append(
        f"**The paper's task** (A3, one simulated naive operator, at most {summary['task_seconds']:g} s):\n"
    )
    L += servo_table_md(summary, "task")
    L.append(f"\n**Pushes** (the tooltips pushed 10-15 mm out and back in 0.3-0.5 s for "
             f"{summary['push_seconds']:g} s):\n")
    L += servo_table_md(summary, "pushes")
    if any(r["task"].startswith("anatomy") for r in summary["rows"]):
        L.append("\n**With the anatomy** (A3_ANATOMY: the thorax as a mesh keep-out on both tooltips, "
                 "docs/anatomy.md; the paper's task, then the pushes; a mesh column's \u2013: that tooltip "
                 "never came within the mesh's influence distance):\n")
        L += servo_table_md(summary, "anatomy task")
        L.append("")
        L += servo_table_md(summary, "anatomy pushes")
    L.append("\n![worst excess against delay](servo/servo_excess.png)\n")
    return L
