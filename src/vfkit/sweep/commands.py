"""`vfkit sweep SPEC.toml --out DIR`: a parameter sweep and its report (docs/sweep.md)."""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any


class _Bar:
    """The progress bar (tqdm: trials done, trial rate, time left), made when the sweep knows
    how many trials it has and how many are already saved."""

    def __init__(self) -> None:
        self.bar: Any = None

    def start(self, *, total: int, done: int) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=done, desc="sweep", unit="trial", smoothing=0.1)

    def update(self, n: int = 1) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _cmd(args: argparse.Namespace) -> int:
    if args.report_only:
        # imported here, not at the top: `vfkit --help` and other commands start fast
        from vfkit.sweep.report import render_report

        s = render_report(args.out)
        print("\n".join(f"- {x}" for x in s["findings"]))
        print(f"re-rendered {args.out}/report.md")
        return 0
    from vfkit.sweep.run import run_sweep

    if args.spec is None:
        from vfkit.errors import ConfigError

        raise ConfigError("SPEC", None, "a sweep spec TOML file (only --report-only runs without one)")
    from vfkit.cliutil import check_out

    check_out(args, "sweep")
    bar = _Bar()
    t0 = time.perf_counter()
    try:
        r = run_sweep(
            args.spec,
            args.out,
            engine=args.engine,
            jobs=args.jobs,
            address=args.address,
            resume=args.resume,
            progress=bar,
        )
    finally:
        bar.close()
    rate = r["trial_rate_per_s"]
    print(
        f"{r['trials']} trials ({r['ran']} run now, {r['resumed']} resumed, {r['failed']} failed) in "
        f"{r['wall_s']:.0f} s of trials, {time.perf_counter() - t0:.0f} s in all"
        + (f" ({rate:.2f} trials/s)" if math.isfinite(rate) else "")
    )
    print(f"table: {r['table']}\nreport: {r.get('report')}")
    print(json.dumps(r.get("summary", {}).get("findings", []), indent=1))
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.cliutil import add_force, add_jobs, add_out, add_resume

    p = sub.add_parser(
        "sweep",
        help="a parameter sweep over presets/workspace with simulated operators, and its report",
        description="Run the trials of a sweep spec (TOML, docs/sweep.md) and write DIR/trials.parquet "
        "(and .csv), DIR/report.md and its figures.",
    )
    p.add_argument("spec", nargs="?", default=None, help="the sweep spec, a TOML file (docs/sweep.md)")
    add_out(p, "output directory: trials.parquet, report.md, figures, parts/")
    p.add_argument(
        "--engine",
        choices=("local", "ray"),
        default="local",
        help="where trials run: local = processes on this machine, ray = Ray remote functions "
        "(pip install 'vfkit[ray]') (default: local)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="the Ray cluster to run on, e.g. ray://head:10001 or auto (--engine ray only; "
        "default: none, a new local Ray instance)",
    )
    add_jobs(p, "worker processes (local), or CPUs of the local Ray instance")
    add_resume(p, "finish an interrupted sweep in --out: trials saved there are not run again (default: off)")
    add_force(p)
    p.add_argument(
        "--report-only",
        action="store_true",
        help="re-render report.md and the figures from the table in --out, run nothing (default: off)",
    )
    p.set_defaults(func=_cmd)
