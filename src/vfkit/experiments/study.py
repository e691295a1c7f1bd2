"""The simulation study (A1-A3, naive users) and the surgeon experiment (B1-B2).

Design: replicated balanced Latin squares (Williams 1949). For three conditions the six
sequences ABC, BCA, CAB, ACB, CBA, BAC are carry-over balanced; operator o in block b
(the b-th replicate, one trial of each condition) uses sequence (o + b) mod 6, so users
and trial blocks are both blocking factors. The order sets the operator's practice index
(their drift shrinks a little with practice, ``OperatorProfile.learning``).

Seeds: each trial's operator noise comes from SeedSequence([seed, operator, condition,
trial]) -- distinct per condition, as a person never repeats a motion exactly -- so results
do not depend on how many processes (--jobs) run the trials or in which order.

Statistics: scipy.stats.wilcoxon (two-tailed signed-rank), paired by (operator, trial).
The row's columns, the sequences and the summary are ``vfkit.studyformat``'s (the study with
people uses the same), named here too.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import signal
from collections.abc import Sequence
from concurrent.futures import as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError, RunInterruptedError
from vfkit.experiments.figures import distribution_figure, force_distance_figure, loop_paths_figure
from vfkit.fileio import write_json as write_json_atomic
from vfkit.fileio import write_text
from vfkit.presets import PRESETS, Preset, get_preset
from vfkit.procs import raise_from_signal, stop_reason, worker_pool
from vfkit.sim.loop import BULK_LOG_EVERY, TrialSpec, run_trial
from vfkit.sim.operators import SURGEONS, OperatorProfile, naive_profiles, with_model
from vfkit.studyformat import MIN_WILCOXON_PAIRS as MIN_WILCOXON_PAIRS  # named here too
from vfkit.studyformat import (  # the row, the order and the summary (with vfkit.userstudy)
    TRIAL_COLUMNS,
    condition_summary,
    paired_wilcoxon,
    summarize,
    williams_sequences,
)
from vfkit.teleop.metrics import trial_metrics
from vfkit.workspace import Workspace, workspace_to_dict


@dataclass(frozen=True)
class Task:
    operator_index: int
    profile: OperatorProfile
    condition: str
    condition_index: int
    trial: int
    practice_index: int
    seed: int
    preset: Preset
    log_path: str | None
    guidance_force: bool = True
    timeout_s: float | None = None
    #: the workspace the trial runs in (``vfkit.workspace``); None = the default infant thorax
    workspace: Workspace | None = None
    #: the saved log keeps every ``log_every``-th step (docs/index.md, "Trial logs"); the
    #: metrics are computed from every step in memory, so this does not change a result (and
    #: is left out of the resume fingerprint)
    log_every: int = dataclasses.field(default=BULK_LOG_EVERY, repr=False)


def trial_seed(seed: int, operator: int, condition: int, trial: int) -> int:
    return int(np.random.SeedSequence([seed, operator, condition, trial]).generate_state(1)[0])


def study_tasks(
    order: str,
    *,
    profiles: Sequence[OperatorProfile],
    conditions: Sequence[str],
    trials: int,
    seed: int,
    log_dir: Path | None,
    presets: dict[str, Preset] | None = None,
    workspace: Workspace | None = None,
    log_every: int = BULK_LOG_EVERY,
) -> list[Task]:
    """Every operator's ``trials`` trials of every condition, each operator's in ``order``:
    "latin_square" (the study: replicated balanced Latin squares, operator o's block b in
    Williams sequence (o + b) mod len) or "random" (the experiment: a random order per
    operator). The k-th trial in an operator's order has practice index k."""
    orders = {"latin_square": _latin_square_order, "random": _random_order}
    if order not in orders:
        raise ConfigError("order", order, f"one of {sorted(orders)}")
    tasks = []
    for o, prof in enumerate(profiles):
        for k, (ci, b) in enumerate(orders[order](o, len(conditions), trials, seed)):
            tasks.append(_task(o, prof, conditions[ci], ci, b, k, seed=seed, log_dir=log_dir,
                               presets=presets, workspace=workspace, log_every=log_every))
    return tasks


def latin_square_tasks(**kw: Any) -> list[Task]:
    """The study's trials: ``study_tasks("latin_square", **kw)``."""
    return study_tasks("latin_square", **kw)


def random_order_tasks(**kw: Any) -> list[Task]:
    """The experiment: each surgeon does every condition ``trials`` times in a random order
    (``study_tasks("random", **kw)``)."""
    return study_tasks("random", **kw)


def _latin_square_order(o: int, n_conditions: int, trials: int, seed: int) -> list[tuple[int, int]]:
    """Operator ``o``'s (condition index, trial from 0), block b in Williams sequence (o + b) mod len."""
    seqs = williams_sequences(n_conditions)
    return [(ci, b) for b in range(trials) for ci in seqs[(o + b) % len(seqs)]]


def _random_order(o: int, n_conditions: int, trials: int, seed: int) -> list[tuple[int, int]]:
    """Operator ``o``'s (condition index, trial from 0) in a random order of their own (seeded)."""
    order = [(ci, b) for ci in range(n_conditions) for b in range(trials)]
    rng = np.random.default_rng(np.random.SeedSequence([seed, 104729, o]))
    return [order[i] for i in rng.permutation(len(order))]


def _task(
    o: int,
    prof: OperatorProfile,
    cond: str,
    ci: int,
    b: int,
    k: int,
    *,
    seed: int,
    log_dir: Path | None,
    presets: dict[str, Preset] | None,
    workspace: Workspace | None,
    log_every: int,
) -> Task:
    """Operator ``o``'s trial ``b`` (from 0) of condition ``cond`` (index ``ci``), their
    ``k``-th: its preset (the spec's, else the built-in one), seed and log path."""
    preset = (presets or {}).get(cond) or get_preset(cond)
    log = str(log_dir / f"{cond}_{prof.name}_t{b + 1}") if log_dir is not None else None
    return Task(o, prof, cond, ci, b + 1, k, trial_seed(seed, o, ci, b), preset, log,
                workspace=workspace, log_every=log_every)


#: a trial cut short (Ctrl-C, a stopped worker, an error) keeps its log under this name,
#: ``LOG.partial.npz`` / ``LOG.partial.json``: never read as a finished trial, run again on --resume
PARTIAL = ".partial"


def partial_paths(log_path: str | Path) -> tuple[Path, Path]:
    """Where the log of a trial that was cut short is kept (``LOG.partial.npz``, ``.json``)."""
    return Path(f"{log_path}{PARTIAL}.npz"), Path(f"{log_path}{PARTIAL}.json")


def _log_files(log_path: str | Path) -> tuple[Path, ...]:
    """Every file of one trial's log: LOG.npz, LOG.json, LOG.result.json and the partial ones."""
    return (Path(f"{log_path}.npz"), Path(f"{log_path}.json"), Path(f"{log_path}.result.json"),
            *partial_paths(log_path))


def _mark_partial(log_path: str, exc: BaseException) -> None:
    """Rename a cut-short trial's log to ``LOG.partial.*`` and flag it in its set-up JSON."""
    npz, js = Path(f"{log_path}.npz"), Path(f"{log_path}.json")
    pnpz, pjs = partial_paths(log_path)
    try:
        if npz.is_file():
            os.replace(npz, pnpz)
        if js.is_file():
            meta = json.loads(js.read_text())
            meta.update(partial=True, stopped_by=type(exc).__name__)
            write_text(pjs, json.dumps(meta, indent=1, allow_nan=False))
            js.unlink()
    except (OSError, ValueError):
        pass  # best effort on the way out: the run is stopping anyway


def _was_cut_short(task: Task) -> bool:
    return bool(task.log_path) and partial_paths(str(task.log_path))[0].is_file()


def run_task(task: Task) -> dict[str, Any]:
    """Run one trial and its metrics. Its log (if any) is ``LOG.npz`` / ``LOG.json`` when the
    trial ran to its end, ``LOG.partial.npz`` / ``.partial.json`` when it was cut short."""
    if task.log_path:
        for f in _log_files(task.log_path):  # what an earlier run left: this trial replaces it
            f.unlink(missing_ok=True)
    spec = TrialSpec(
        preset=task.preset,
        profile=task.profile,
        seed=task.seed,
        trial=task.trial,
        practice_index=task.practice_index,
        log_path=task.log_path,
        log_every=task.log_every,
        guidance_force=task.guidance_force,
        timeout_s=task.timeout_s,
        workspace=task.workspace,
    )
    try:
        r = run_trial(spec)
    except BaseException as exc:
        if task.log_path:
            _mark_partial(task.log_path, exc)
        raise
    ws = r["workspace"]
    m = trial_metrics(
        r["log"], r["meta"], preset=task.preset, entry_points=ws.entry_points, thorax=ws.thorax, workspace=ws
    )
    m.update(
        operator=task.profile.name,
        condition=task.condition,
        trial=task.trial,
        practice_index=task.practice_index,
        seed=task.seed,
        log=task.log_path,
        real_time_factor=r["meta"]["real_time_factor"],
    )
    return m


def _result_path(task: Task) -> Path | None:
    return Path(f"{task.log_path}.result.json") if task.log_path else None


def _fingerprint(task: Task) -> str:
    """Everything that decides a trial's outcome (not where its log goes)."""
    key = dataclasses.replace(task, log_path=None, workspace=None)
    ws = json.dumps(workspace_to_dict(task.workspace), sort_keys=True) if task.workspace else "default"
    return hashlib.sha256((repr(key) + ws).encode()).hexdigest()[:16]


def _save_result(task: Task, row: dict[str, Any]) -> None:
    p = _result_path(task)
    if p is None:
        return
    nan_keys = [k for k, v in row.items() if isinstance(v, float) and not math.isfinite(v)]
    clean = {k: (None if k in nan_keys else v) for k, v in row.items()}
    write_json_atomic(p, {"fingerprint": _fingerprint(task), "row": clean, "nan_keys": nan_keys})


def _load_result(task: Task) -> dict[str, Any] | None:
    """The saved row of a finished trial, if it is there and is this task's."""
    p = _result_path(task)
    if p is None or not p.is_file():
        return None
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError, RecursionError):  # damaged: the trial runs again
        return None
    if not isinstance(data, dict) or data.get("fingerprint") != _fingerprint(task):
        return None
    row = data.get("row")
    nan_keys = data.get("nan_keys", [])
    # a damaged result (a field missing or of another type) is no finished trial: it runs again
    if (not isinstance(row, dict) or not set(TRIAL_COLUMNS) <= row.keys() or not isinstance(nan_keys, list)
            or not all(isinstance(k, str) for k in nan_keys)):
        return None
    for k in nan_keys:
        row[k] = float("nan")
    return row


class _Terminated(BaseException):
    """Raised in a worker by SIGTERM (the parent stopping the pool), so that files being
    written are cleaned up on the way out (``fileio.atomic_path``) before it exits."""


_IN_TASK = False


def _on_sigterm(signum: int, frame: Any) -> None:
    if _IN_TASK:
        raise_from_signal(_Terminated(), signum, _on_sigterm)
    os._exit(128 + signum)  # idle: nothing to clean up


def ignore_sigint() -> None:
    """Worker initializer: Ctrl-C goes to the parent, which stops the workers itself (with
    SIGTERM, which unwinds the worker's stack: no half-written temporary file is left)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)


def in_worker(fn: Any, *args: Any) -> Any:
    """Call ``fn(*args)`` in a pool worker; a SIGTERM unwinds it (cleaning up) and then
    ends the process at once, as the default action of SIGTERM would have."""
    global _IN_TASK
    _IN_TASK = True
    try:
        return fn(*args)
    except _Terminated:
        os._exit(128 + signal.SIGTERM)
    finally:
        _IN_TASK = False


def progress_note(progress: Any, msg: str) -> None:
    """A line on stderr, above a tqdm bar (``progress.write``) when there is one."""
    import sys

    write = getattr(progress, "write", None)
    if callable(write):
        write(msg, file=sys.stderr)
    else:
        print(msg, file=sys.stderr, flush=True)


def run_tasks(
    tasks: Sequence[Task], *, jobs: int = 1, progress: Any = None, resume: bool = False
) -> list[dict[str, Any]]:
    """Run every task (in ``jobs`` processes); results in task order whatever ``jobs``.

    Each finished trial's row is saved next to its log (``LOG.result.json``, atomically) as
    soon as it finishes; a trial cut short leaves ``LOG.partial.npz`` and no row. With
    ``resume`` the trials whose saved row matches the task are not run again ("kept N,
    running M" on stderr, the bar starting at N). Ctrl-C, a killed worker or a write error
    stops the run within a second and raises ``RunInterruptedError`` (what finished is kept).
    """
    if jobs < 1:
        raise ConfigError("jobs", jobs, "an integer >= 1")
    results: list[dict[str, Any] | None] = [None] * len(tasks)
    todo = []
    for i, t in enumerate(tasks):
        row = _load_result(t) if resume else None
        if row is not None:
            results[i] = row
        else:
            todo.append(i)
    where = str(Path(tasks[0].log_path).parent) if tasks and tasks[0].log_path else "memory"
    if resume:
        n_kept = len(tasks) - len(todo)
        cut = sum(1 for i in todo if _was_cut_short(tasks[i]))
        progress_note(
            progress,
            f"resume {where}: kept {n_kept}, running {len(todo)}"
            + (f" ({cut} of them cut short before)" if cut else ""),
        )
        if progress is not None and n_kept:
            progress.update(n_kept)
            getattr(progress, "refresh", lambda: None)()

    def done(i: int, row: dict[str, Any]) -> None:
        _save_result(tasks[i], row)  # kept means saved: a failed write is not counted
        results[i] = row
        if progress is not None:
            progress.update(1)

    def kept() -> int:
        return sum(r is not None for r in results)

    try:
        if jobs == 1:
            for i in todo:
                done(i, run_task(tasks[i]))
        elif todo:
            with worker_pool(jobs, ignore_sigint) as ex:
                futs = {ex.submit(in_worker, run_task, tasks[i]): i for i in todo}
                for f in as_completed(futs):
                    done(futs[f], f.result())
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM in a CLI run (vfkit.procs)
        raise RunInterruptedError(stop_reason(exc), kept(), len(tasks), where) from None
    except BrokenProcessPool:
        raise RunInterruptedError("a worker process died", kept(), len(tasks), where) from None
    except OSError as exc:
        raise RunInterruptedError(f"could not write ({exc.strerror})", kept(), len(tasks), where) from None
    return [r for r in results if r is not None]


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if not np.isfinite(v) else f"{v:.6g}"
    return str(v)


def write_trials_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(TRIAL_COLUMNS)
    for r in rows:
        w.writerow([_fmt(r[c]) for c in TRIAL_COLUMNS])
    write_text(path, buf.getvalue())


def write_json(path: Path, data: dict[str, Any]) -> None:
    """JSON with NaN/inf written as null (standard readers refuse NaN), atomically."""
    write_json_atomic(path, data, indent=2)


#: the conditions of ``vfkit study`` and ``vfkit experiment`` (the paper's) unless told others
STUDY_CONDITIONS = ("A1", "A2", "A3")
EXPERIMENT_CONDITIONS = ("B1", "B2")


def _check_conditions(conditions: Sequence[str], presets: dict[str, Preset] | None) -> tuple[str, ...]:
    """The condition names as a tuple, each a preset of ``presets`` or a built-in one, none twice."""
    conds = tuple(conditions)
    if not conds or len(set(conds)) != len(conds):
        raise ConfigError("conditions", list(conds), "one or more preset names, each once")
    for c in conds:
        if c not in (presets or {}):
            get_preset(c)  # a ConfigError naming the built-in ones
    return conds


def describe_presets(
    conds: Sequence[str], presets: dict[str, Preset] | None, sources: dict[str, str] | None
) -> dict[str, dict[str, str]]:
    """Per condition: where its preset came from (``sources``, else "built in" for a
    built-in preset unchanged and "given" for one of ``presets`` that is not) and its
    description (for summary.json and the report)."""
    out = {}
    for c in conds:
        p = (presets or {}).get(c) or get_preset(c)
        src = (sources or {}).get(c) or ("built in" if PRESETS.get(c) == p else "given")
        out[c] = {"source": src, "description": p.description}
    return out


def run_study(
    out: str | Path,
    *,
    operators: int = 6,
    trials: int = 5,
    seed: int = 0,
    jobs: int = 1,
    progress: Any = None,
    figures: bool = True,
    resume: bool = False,
    presets: dict[str, Preset] | None = None,
    workspace: Workspace | None = None,
    operator_model: str = "paced",
    conditions: Sequence[str] = STUDY_CONDITIONS,
    sources: dict[str, str] | None = None,
    log_every: int = BULK_LOG_EVERY,
) -> dict[str, Any]:
    """The ``conditions`` (default A1, A2, A3; each a built-in preset or one of ``presets``,
    e.g. from a --config TOML) with ``operators`` naive users x ``trials``; writes
    trials.csv, summary.json, figures. ``sources`` says where each preset came from (for
    the summary; default "built in" or "given")."""
    if operators < 1 or trials < 1:
        raise ConfigError("operators/trials", (operators, trials), "integers >= 1")
    conds = _check_conditions(conditions, presets)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = latin_square_tasks(
        profiles=with_model(naive_profiles(operators, seed=seed), operator_model),
        conditions=conds,
        trials=trials,
        seed=seed,
        log_dir=out / "logs",
        presets=presets,
        workspace=workspace,
        log_every=log_every,
    )
    if progress is not None and getattr(progress, "total", None) is None:
        progress.total = len(tasks)
    rows = run_tasks(tasks, jobs=jobs, progress=progress, resume=resume)
    write_trials_csv(out / "trials.csv", rows)
    summary = summarize(rows, conds)
    summary["design"] = {
        "operators": operators,
        "trials": trials,
        "seed": seed,
        "conditions": list(conds),
        "presets": describe_presets(conds, presets, sources),
        "sequences": ["-".join(conds[i] for i in s) for s in williams_sequences(len(conds))],
        "operator_model": operator_model,
    }
    summary["real_time_factor_median"] = float(np.median([r["real_time_factor"] for r in rows]))
    write_json(out / "summary.json", summary)
    if figures:
        pick = [next(r for r in rows if r["condition"] == c) for c in conds]
        force_distance_figure(out / "force_shaft_distance.png", pick)
        loop_paths_figure(out / "loop_paths.png", pick)
        distribution_figure(out / "distributions.png", rows, conds)
    return summary


def run_experiment(
    out: str | Path,
    *,
    trials: int = 5,
    seed: int = 0,
    jobs: int = 1,
    progress: Any = None,
    profiles: Sequence[OperatorProfile] = SURGEONS,
    figures: bool = True,
    resume: bool = False,
    presets: dict[str, Preset] | None = None,
    workspace: Workspace | None = None,
    operator_model: str = "paced",
    conditions: Sequence[str] = EXPERIMENT_CONDITIONS,
    sources: dict[str, str] | None = None,
    log_every: int = BULK_LOG_EVERY,
) -> dict[str, Any]:
    """The ``conditions`` (default B1, B2) with the expert and intermediate surgeon profiles."""
    conds = _check_conditions(conditions, presets)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = random_order_tasks(
        profiles=with_model(profiles, operator_model), conditions=conds, trials=trials, seed=seed,
        log_dir=out / "logs", presets=presets,
        workspace=workspace, log_every=log_every,
    )
    rows = run_tasks(tasks, jobs=jobs, progress=progress, resume=resume)
    write_trials_csv(out / "trials.csv", rows)
    summary = summarize(rows, conds)
    summary["profiles"] = {}
    for p in profiles:
        pr = [r for r in rows if r["operator"] == p.name]
        summary["profiles"][p.name] = {
            "conditions": {c: condition_summary([r for r in pr if r["condition"] == c]) for c in conds},
            "wilcoxon": {
                f"{a}-{b}": paired_wilcoxon(pr, a, b) for i, a in enumerate(conds) for b in conds[i + 1:]
            },
        }
    summary["design"] = {
        "profiles": [p.name for p in profiles], "trials": trials, "seed": seed,
        "conditions": list(conds), "presets": describe_presets(conds, presets, sources),
        "operator_model": operator_model,
    }
    write_json(out / "summary.json", summary)
    if figures:
        pick = [next(r for r in rows if r["condition"] == c) for c in conds]
        force_distance_figure(out / "force_shaft_distance.png", pick)
        loop_paths_figure(out / "loop_paths.png", pick)
        distribution_figure(out / "distributions.png", rows, conds, by_operator=True)
    return summary
