"""``run_sweep``: plan a sweep, run what is not saved yet, finalize the table, write the report
(docs/sweep.md)."""

from __future__ import annotations

import time
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from vfkit.errors import ConfigError, RunInterruptedError, did_you_mean
from vfkit.experiments.study import progress_note
from vfkit.fileio import write_json
from vfkit.procs import stop_reason
from vfkit.sweep.engines import ENGINES, import_ray, run_local, run_ray
from vfkit.sweep.report import render_report
from vfkit.sweep.spec import PRESET_PARAMETERS, SweepSpec, build_plan, load_spec
from vfkit.sweep.table import PartWriter, build_rows, read_parts, write_table

SPEC_JSON = "sweep.json"
RUN_JSON = "run.json"


def _start_progress(progress: Any, total: int, done: int) -> None:
    """A tqdm-like bar: ``start(total=, done=)`` if it has one, else ``total`` and ``update``."""
    if progress is None:
        return
    start = getattr(progress, "start", None)
    if callable(start):
        start(total=total, done=done)
        return
    if hasattr(progress, "total"):
        progress.total = total
    if done:
        progress.update(done)


def primary_condition(spec: SweepSpec) -> str:
    """The condition the report leads with: the last one with the guidance cylinder (TGC), else the last."""
    tgc = [c for c in spec.conditions if spec.presets[c].has_guidance]
    return (tgc or list(spec.conditions))[-1]


def nominal_point(spec: SweepSpec, points: list[dict[str, Any]]) -> int | None:
    """The design point with the primary condition's own (the paper's) values, if the design has it."""
    if any(p.kind != "preset" for p in spec.parameters):
        return None
    base = spec.presets[primary_condition(spec)]
    for pt in points:
        if all(pt["values"][k] == getattr(base, k) for k in pt["values"] if k in PRESET_PARAMETERS):
            return int(pt["point"])
    return None


def run_sweep(
    spec_or_path: SweepSpec | dict[str, Any] | str | Path,
    out: str | Path,
    *,
    engine: str = "local",
    jobs: int = 1,
    address: str | None = None,
    resume: bool = False,
    progress: Any = None,
    report: bool = True,
    source: str | None = None,
) -> dict[str, Any]:
    """Run a sweep (a spec, its dict or its TOML file) into ``out``: ``trials.parquet`` (and
    ``.csv``), ``sweep.json``, ``run.json``, ``report.md`` and its figures (docs/sweep.md).

    ``engine``: "local" (``jobs`` processes here) or "ray" (a local Ray instance with ``jobs``
    CPUs, or the cluster at ``address``). ``resume``: the trials saved in ``out`` (whose
    fingerprint matches) are not run again; without it every trial runs. ``progress``: a
    tqdm-like bar (``update(n)``; ``start(total=, done=)`` if it has one). Ctrl-C, a dead
    worker or a write error raise ``RunInterruptedError``; what finished is kept. ``source``
    names a spec given as a dict (in errors, sweep.json and the report; a file is named by its
    path). Returns the run's numbers (and with ``report`` the report's summary)."""
    _check_engine(engine, jobs, address)
    spec = load_spec(spec_or_path, source=source)
    points, plan = build_plan(spec)
    out = Path(out)
    # without resume every trial runs again; rows saved earlier stay in parts/ (a saved row
    # is valid for its fingerprint whenever it was written)
    saved = read_parts(out) if resume else {}
    out.mkdir(parents=True, exist_ok=True)
    results: dict[tuple[int, ...], dict[str, Any]] = {}
    for p in plan:
        m = saved.get(p.key, {}).get(p.fingerprint)
        if m is not None:
            results[p.key] = m
    resumed = len(results)
    _write_spec_json(out, spec, points)
    by_key = {p.key: p for p in plan}
    todo = [(p.key, p.task) for p in plan if p.key not in results]
    if resume:
        progress_note(progress, f"resume {out}: kept {resumed}, running {len(todo)}")
    _start_progress(progress, len(plan), resumed)
    writer = PartWriter(out)

    def on_result(key: Any, metrics: dict[str, Any]) -> None:
        p = by_key[key]
        writer.write(key, p.fingerprint, p.base, metrics)  # saved before it counts
        results[key] = metrics
        if progress is not None:
            progress.update(1)

    t0 = time.perf_counter()
    _run_trials(todo, engine=engine, jobs=jobs, address=address, on_result=on_result, writer=writer,
                done=results, total=len(plan), where=str(out))
    wall = time.perf_counter() - t0
    ran = len(results) - resumed
    names, types, rows = build_rows(plan, results)
    table = write_table(out, names, types, rows)
    failed = sum(1 for r in rows if r.get("error"))
    info = {
        "engine": engine,
        "jobs": jobs,
        "address": address,
        "trials": len(plan),
        "ran": ran,
        "resumed": resumed,
        "failed": failed,
        "wall_s": wall,
        "trial_rate_per_s": ran / wall if ran and wall > 0 else float("nan"),
    }
    write_json(out / RUN_JSON, info, indent=2)
    result: dict[str, Any] = {"out": str(out), "table": str(table), **info}
    if report:
        summary = render_report(out)
        result["report"] = str(out / "report.md")
        result["summary"] = summary
    return result


def _check_engine(engine: str, jobs: int, address: str | None) -> None:
    """Refuse a bad engine, job count or address (and a missing Ray) before anything is planned."""
    if engine not in ENGINES:
        raise ConfigError("--engine", engine, f"one of {list(ENGINES)}{did_you_mean(str(engine), ENGINES)}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError("--jobs", jobs, "an integer >= 1")
    if address is not None and engine != "ray":
        raise ConfigError("--address", address, "nothing unless --engine ray (the Ray cluster to run on)")
    if engine == "ray":
        import_ray()  # a missing Ray is refused before anything is planned


def _write_spec_json(out: Path, spec: SweepSpec, points: Any) -> None:
    """sweep.json: the checked spec, its parameters, design points and nominal point."""
    nominal = nominal_point(spec, points)
    write_json(
        out / SPEC_JSON,
        {
            **spec.describe(),
            "parameters": [
                {
                    "name": p.name,
                    "kind": p.kind,
                    "numeric": p.numeric,
                    "values": list(p.values) if p.values is not None else None,
                    "dist": p.dist.describe() if p.dist is not None else None,
                }
                for p in spec.parameters
            ],
            "points": points,
            "primary_condition": primary_condition(spec),
            "nominal_point": nominal,
            "spec": dict(spec.data),
        },
        indent=2,
    )


def _run_trials(
    todo: list[tuple[Any, Any]],
    *,
    engine: str,
    jobs: int,
    address: str | None,
    on_result: Any,
    writer: PartWriter,
    done: dict[tuple[int, ...], dict[str, Any]],
    total: int,
    where: str,
) -> None:
    """Run ``todo`` on the engine; Ctrl-C, a dead worker, a write error or Ray stopping raise
    ``RunInterruptedError`` (with ``len(done)`` of ``total`` finished); the parts writer is
    closed whatever happens."""
    try:
        if engine == "local":
            run_local(todo, jobs=jobs, on_result=on_result)
        else:
            run_ray(todo, jobs=jobs, address=address, on_result=on_result)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM in a CLI run (vfkit.procs)
        raise RunInterruptedError(stop_reason(exc), len(done), total, where) from None
    except BrokenProcessPool:
        raise RunInterruptedError("a worker process died", len(done), total, where) from None
    except OSError as exc:
        raise RunInterruptedError(
            f"could not write ({exc.strerror})", len(done), total, where
        ) from None
    except Exception as exc:
        if type(exc).__module__.startswith("ray"):
            raise RunInterruptedError(
                f"Ray stopped ({type(exc).__name__})", len(done), total, where
            ) from exc
        raise
    finally:
        writer.close()
