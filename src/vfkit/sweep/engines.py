"""Where a sweep's trials run (docs/sweep.md, "Engines").

* ``local``: this machine; ``jobs`` worker processes (forked, like ``vfkit study``'s pool),
  or the calling process itself with ``jobs = 1``.
* ``ray``: the same trials as Ray remote functions; a local Ray instance with ``jobs`` CPUs
  by default, the cluster at ``address`` otherwise (every node needs vfkit installed).
  Ray is optional: ``pip install 'vfkit[ray]'``.

Either engine calls ``on_result(key, metrics)`` in the calling process as each trial
finishes (in whatever order they finish); a trial's outcome depends only on its task, so
the finished table is the same on every engine. A trial that raises is recorded with its
error (``metrics["error"]``) and NaN metrics, not retried.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, wait
from typing import Any

from vfkit.errors import ConfigError
from vfkit.experiments.study import Task, ignore_sigint, in_worker, run_task
from vfkit.procs import worker_pool
from vfkit.sweep.table import failed_metrics, pick_metrics

ENGINES = ("local", "ray")
OnResult = Callable[[Any, dict[str, Any]], None]
RAY_HINT = "pip install 'vfkit[ray]'"


def trial_row(task: Task) -> dict[str, Any]:
    """Run one trial; its table metrics (a trial that raises: its error and NaN metrics)."""
    try:
        return pick_metrics(run_task(task))
    except Exception as exc:  # noqa: BLE001 - recorded in the table, the sweep goes on
        return failed_metrics(f"{type(exc).__name__}: {exc}")


def run_local(items: Sequence[tuple[Any, Task]], *, jobs: int, on_result: OnResult) -> None:
    """Run ``items`` (key, task) here (``jobs = 1``) or in ``jobs`` forked processes."""
    if jobs == 1 or len(items) <= 1:
        for key, task in items:
            on_result(key, trial_row(task))
        return
    with worker_pool(jobs, ignore_sigint) as ex:
        # a bounded window of submitted trials: a stop cancels little, memory stays small
        it = iter(items)
        pending: dict[Any, Any] = {}

        def refill() -> None:
            while len(pending) < 4 * jobs:
                nxt = next(it, None)
                if nxt is None:
                    return
                pending[ex.submit(in_worker, trial_row, nxt[1])] = nxt[0]

        refill()
        while pending:
            done, _ = wait(list(pending), timeout=0.5, return_when=FIRST_COMPLETED)
            for f in done:
                key = pending.pop(f)
                on_result(key, f.result())
            refill()


def import_ray() -> Any:
    """The ``ray`` module, or a ConfigError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--engine", "ray", f"an installed engine: Ray is not installed here ({RAY_HINT})"
        ) from None
    return ray


def run_ray(
    items: Sequence[tuple[Any, Task]], *, jobs: int, address: str | None, on_result: OnResult
) -> None:
    """Run ``items`` as Ray tasks: on a new local instance with ``jobs`` CPUs, on the cluster
    at ``address``, or on the Ray this process is already connected to."""
    import logging

    ray = import_ray()
    started = False
    if not ray.is_initialized():
        kw: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "logging_level": logging.ERROR,
            "configure_logging": True,
        }
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=jobs, **kw)
        started = True
    pending: dict[Any, Any] = {}
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(trial_row)
        window = max(2, 4 * int(ray.cluster_resources().get("CPU", jobs)))
        it = iter(items)

        def refill() -> None:
            while len(pending) < window:
                nxt = next(it, None)
                if nxt is None:
                    return
                pending[remote.remote(nxt[1])] = nxt[0]

        refill()
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                key = pending.pop(ref)
                on_result(key, ray.get(ref))
            refill()
    except BaseException:
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - finished or gone
                pass
        raise
    finally:
        if started:
            ray.shutdown()
