"""`vfkit reproduce`: every experiment, then DIR/report.md with the paper's numbers beside ours.

The report is rendered from the named record ``ReportParts`` (``report_data``), one function
per section (``report_sections``; the discussion in ``report_discussion``, the sweep beside
the study in ``report_sweep``); ``render_from_dir`` renders it again from a run's files."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.experiments.report_data import (
    PAPER_WHY_VFI_KAPOOR_MM,
    POPULATION_PARAMS,
    UNITS,
    ReportParts,
    SweepFacts,
    a3_trial1,
    read_rows,
    study_population,
    sweep_facts,
)
from vfkit.experiments.report_sections import loop_paths_caption, render
from vfkit.experiments.servo import cases as servo_cases
from vfkit.experiments.servo import run_servo_table
from vfkit.experiments.study import (
    condition_summary,
    latin_square_tasks,
    progress_note,
    run_experiment,
    run_study,
    run_tasks,
    write_json,
    write_trials_csv,
)
from vfkit.experiments.why_vfi import run_why_vfi
from vfkit.fileio import write_text
from vfkit.presets import get_preset
from vfkit.sim.operators import naive_profiles
from vfkit.studyformat import PAPER_TABLE_II, PAPER_TABLE_III
from vfkit.sweep import load_spec, report_section, run_sweep, small_spec

#: the names the report's modules hand on here (where they were before the split)
__all__ = [
    "PAPER_TABLE_II", "PAPER_TABLE_III", "PAPER_WHY_VFI_KAPOOR_MM", "POPULATION_PARAMS",
    "REPRODUCE_CONDITIONS", "UNITS", "ReportParts", "SweepFacts", "loop_paths_caption", "render",
    "render_from_dir", "reproduce", "reproduce_runs", "run_ablations", "study_population", "sweep_facts",
]

#: the presets ``reproduce`` runs (a --config file's others are named in a warning)
REPRODUCE_CONDITIONS = ("A1", "A2", "A3", "B1", "B2")


def run_ablations(
    out: Path, *, seed: int, jobs: int, progress: Any, operators: int = 6, resume: bool = False,
    workspace: Any = None,
) -> dict[str, Any]:
    """Short extra A3 runs (trial 1 of each naive user, same seeds as the study's A3 trial 1):
    damping read literally, and A3 without the guidance part of the master force."""
    base = [
        t
        for t in latin_square_tasks(
            profiles=naive_profiles(operators, seed=seed),
            conditions=("A1", "A2", "A3"),
            trials=1,
            seed=seed,
            log_dir=out / "logs",
            workspace=workspace,
        )
        if t.condition == "A3"
    ]
    literal = get_preset("A3").replace(damping_reading="literal")
    tasks = [
        dataclasses.replace(t, preset=literal, condition="A3_literal", log_path=f"{t.log_path}_literal")
        for t in base
    ] + [
        dataclasses.replace(
            t, guidance_force=False, condition="A3_no_force_guidance", log_path=f"{t.log_path}_nofg"
        )
        for t in base
    ]
    rows = run_tasks(tasks, jobs=jobs, progress=progress, resume=resume)
    write_trials_csv(out / "trials.csv", rows)
    out_d = {
        c: condition_summary([r for r in rows if r["condition"] == c])
        for c in ("A3_literal", "A3_no_force_guidance")
    }
    a2 = [
        r
        for r in read_rows(out.parent / "study" / "trials.csv")
        if r["condition"] == "A2" and r["trial"] == 1
    ]
    a2_err = float(np.mean([r["mean_error_mm"] for r in a2])) if a2 else float("nan")
    write_json(out / "summary.json", {"conditions": out_d, "a2_trial1_error_mm": a2_err})
    return {"rows": rows, "conditions": out_d, "a2_trial1_error_mm": a2_err}


def reproduce(
    out: str | Path, *, jobs: int = 2, seed: int = 0, progress: Any = None, resume: bool = False,
    presets: dict[str, Any] | None = None, workspace: Any = None, sources: dict[str, str] | None = None,
) -> dict[str, Any]:
    """Every experiment and out/report.md; ``presets`` (e.g. from a --config TOML) replace the
    built-in A1..B2 where they define them (``sources``: where each came from, for the
    summaries and the report); ``workspace`` (``vfkit.workspace.Workspace``) replaces the
    infant-thorax set-up."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    why_vfi = run_why_vfi(out / "why_vfi", progress=progress, workspace=workspace)
    t1 = time.perf_counter()
    study = run_study(
        out / "study", seed=seed, jobs=jobs, progress=progress, resume=resume, presets=presets,
        workspace=workspace, sources=sources,
    )
    t2 = time.perf_counter()
    experiment = run_experiment(
        out / "experiment", seed=seed, jobs=jobs, progress=progress, resume=resume, presets=presets,
        workspace=workspace, sources=sources,
    )
    t3 = time.perf_counter()
    ablations = run_ablations(
        out / "ablations", seed=seed, jobs=jobs, progress=progress, resume=resume, workspace=workspace
    )
    t4 = time.perf_counter()
    # beyond the paper: the study again with operators who react to what they feel, and a
    # small parameter sweep (`vfkit sweep` runs large ones)
    reactive = run_study(
        out / "study_reactive", seed=seed, jobs=jobs, progress=progress, resume=resume, presets=presets,
        workspace=workspace, operator_model="reactive", sources=sources,
    )
    t5 = time.perf_counter()

    run_sweep(
        small_spec(), out / "sweep", jobs=jobs, resume=resume, progress=_Forward(progress),
        source="`vfkit.sweep.small_spec()`, the small sweep of `vfkit reproduce`",
    )
    t6 = time.perf_counter()
    servo = run_servo_table(out / "servo", jobs=jobs, progress=_Forward(progress))
    t7 = time.perf_counter()
    timings = {
        "why_vfi_s": t1 - t0,
        "study_s": t2 - t1,
        "experiment_s": t3 - t2,
        "ablations_s": t4 - t3,
        "study_reactive_s": t5 - t4,
        "sweep_s": t6 - t5,
        "servo_s": t7 - t6,
        "total_s": t7 - t0,
        "jobs": jobs,
    }
    parts = _report_parts(
        out, why_vfi=why_vfi, study=study, experiment=experiment, ablations=ablations, timings=timings,
        reactive=reactive, servo=servo, with_sweep=True,
    )
    write_text(out / "report.md", render(parts))
    write_json(out / "timings.json", timings)
    return {
        "why_vfi": why_vfi, "study": study, "experiment": experiment, "ablations": ablations["conditions"],
        "study_reactive": reactive, "timings": timings,
    }


def _report_parts(
    out: Path, *, why_vfi: Any, study: Any, experiment: Any, ablations: Any, timings: Any, reactive: Any,
    servo: Any, with_sweep: bool,
) -> ReportParts:
    """The parts' summaries with what the report reads of the run's files: the study's rows
    and, ``with_sweep``, the sweep's own section (written first, when its summary is not
    there yet) and its facts."""
    study_rows = read_rows(out / "study" / "trials.csv")
    sweep_md = report_section(out / "sweep", heading="###", title="A parameter sweep") if with_sweep else None
    return ReportParts(
        why_vfi=why_vfi, study=study, experiment=experiment, ablations=ablations, timings=timings,
        a3_trial1=a3_trial1(study_rows), reactive=reactive, sweep_md=sweep_md,
        sweep=sweep_facts(out / "sweep") if with_sweep else None, study_rows=study_rows, servo=servo,
    )


class _Forward:
    """The sweep's progress into reproduce's one bar (its total already counts the sweep)."""

    def __init__(self, bar: Any) -> None:
        self.bar = bar

    def start(self, *, total: int, done: int) -> None:
        if self.bar is not None and done:
            self.bar.update(done)

    def update(self, n: int = 1) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def write(self, msg: str, file: Any = None) -> None:
        progress_note(self.bar, msg)


def reproduce_runs(jobs: int = 2) -> int:
    """How many runs ``reproduce`` does (its progress bar's total)."""
    spec = load_spec(small_spec())
    return 4 + 90 + 20 + 12 + 90 + int(spec.n_trials) + len(servo_cases())


def render_from_dir(out: str | Path) -> str:
    """Re-render DIR/report.md from the files a previous ``reproduce`` wrote (no simulation)."""
    out = Path(out)

    def load(p: str) -> dict[str, Any]:
        return json.loads((out / p).read_text())

    def load_if(p: str) -> dict[str, Any] | None:
        return load(p) if (out / p).is_file() else None

    parts = _report_parts(
        out, why_vfi=load("why_vfi/why_vfi.json"), study=load("study/summary.json"),
        experiment=load("experiment/summary.json"), ablations=load("ablations/summary.json"),
        timings=load("timings.json"), reactive=load_if("study_reactive/summary.json"),
        servo=load_if("servo/summary.json"), with_sweep=(out / "sweep/sweep.json").is_file(),
    )
    text = render(parts)
    write_text(out / "report.md", text)
    return text
