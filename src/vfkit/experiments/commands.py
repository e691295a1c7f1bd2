"""`vfkit why-vfi | study | experiment | reproduce`."""

from __future__ import annotations

import argparse
import json
import os
import time

from vfkit.cliutil import (
    add_conditions,
    add_config_workspace,
    add_force,
    add_jobs,
    add_out,
    add_resume,
    add_seed,
    check_out,
    parse_conditions,
    preset_sources,
    warn_unused_presets,
    workspace_from_args,
)
from vfkit.errors import ConfigError
from vfkit.sim.operators import OPERATOR_MODELS


def _bar(total: int, desc: str):  # type: ignore[no-untyped-def]
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="run")


def _jobs(v: int) -> int:
    if v < 1:
        raise ConfigError("--jobs", v, "an integer >= 1")
    return v


#: --log-every's default: vfkit.sim.loop.BULK_LOG_EVERY (written here so that the parser does
#: not import the simulator; tests/test_docs_drift.py checks that the two agree)
LOG_EVERY_DEFAULT = 10


def _log_every(v: int | None) -> int:
    """--log-every (None: the bulk default, ``vfkit.sim.loop.BULK_LOG_EVERY``)."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.teleop.record import BULK_LOG_EVERY

    if v is None:
        return BULK_LOG_EVERY
    if v < 1:
        raise ConfigError("--log-every", v, "an integer >= 1 (1: save every control step)")
    return v


def _config_presets(args: argparse.Namespace) -> dict | None:  # type: ignore[type-arg]
    """The presets of ``--config`` (None without it)."""
    if not getattr(args, "config", None):
        return None
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.presets import load_presets

    return load_presets(args.config)


def _conditions(
    args: argparse.Namespace, command: str, default: tuple[str, ...]
) -> tuple[tuple[str, ...], dict | None, dict[str, str]]:  # type: ignore[type-arg]
    """(the conditions to run, the --config presets or None, where each condition's preset
    comes from); warns about the file's presets that are not run."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.presets import PRESETS

    presets = _config_presets(args)
    conds = parse_conditions(args.conditions, default, presets or PRESETS, args.config)
    warn_unused_presets(
        command, args.config, conds,
        hint="--conditions {conditions} runs them too",
    )
    return conds, presets, preset_sources(conds, args.config)


def _why_vfi(args: argparse.Namespace) -> int:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.experiments.why_vfi import run_why_vfi
    from vfkit.presets import WHY_VFI, load_why_vfi

    why = load_why_vfi(args.config) if args.config else WHY_VFI
    check_out(args, "why-vfi")
    with _bar(4, "why-vfi") as bar:
        s = run_why_vfi(
            args.out, duration_s=args.duration_s, progress=bar, workspace=workspace_from_args(args), why=why
        )
    print(json.dumps(s, indent=2))
    return 0


def _study_analyse(args: argparse.Namespace) -> int:
    """``vfkit study --analyse DIR...``: the tables of people's (or simulated) trials."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.userstudy.analysis import analyse, json_text, render_tables

    res = analyse(args.analyse)
    sim = None
    if args.compare:
        sim = analyse([args.compare])
    text = render_tables(res, sim)
    print(text, end="")
    if args.out:
        from pathlib import Path

        from vfkit.fileio import write_text

        out = Path(args.out)
        write_text(out / "analysis.md", text)
        write_text(out / "analysis.json", json_text(res))
        print(f"wrote {out}/analysis.md and analysis.json")
    return 0


def _study_live(args: argparse.Namespace) -> int:
    """``vfkit study --live --participant ID --out DIR``: the protocol in the browser."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.userstudy.live_command import run_live

    return run_live(args)


def _study(args: argparse.Namespace) -> int:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.experiments.study import STUDY_CONDITIONS, run_study

    if args.analyse:
        return _study_analyse(args)
    if not args.out:
        raise ConfigError("--out", None, "an output directory (required unless --analyse)")
    if args.live:
        return _study_live(args)
    _jobs(args.jobs)
    conds, presets, sources = _conditions(args, "study", STUDY_CONDITIONS)
    ws = workspace_from_args(args)
    check_out(args, "study")
    with _bar(len(conds) * args.operators * args.trials, "study") as bar:
        s = run_study(
            args.out,
            operators=args.operators,
            trials=args.trials,
            seed=args.seed,
            jobs=args.jobs,
            progress=bar,
            resume=args.resume,
            presets=presets,
            workspace=ws,
            operator_model=args.operator_model,
            conditions=conds,
            sources=sources,
            log_every=_log_every(args.log_every),
        )
    print(summary_table(s, args.out))
    return 0


#: the columns of the printed summary: (header, key in a condition's summary, format)
_COLUMNS = (
    ("trials", "trials", "{:d}"), ("done", "completed", "{:d}"), ("time [s]", "median_time_s", "{:.2f}"),
    ("error [mm]", "mean_error_mm", "{:.2f}"), ("min shaft [mm]", "min_shaft_distance_mm", "{:.2f}"),
    ("shaft coll.", "shaft_collisions", "{:d}"), ("anatomy coll.", "anatomy_collisions", "{:d}"),
    ("peak force [N]", "peak_force_n", "{:.2f}"), ("QP fails", "qp_failures", "{:d}"),
)


def _cell(fmt: str, v: object) -> str:
    import math

    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return fmt.format(int(v) if fmt == "{:d}" else v)  # type: ignore[call-overload]


def summary_table(s: dict[str, object], out: str) -> str:
    """What `vfkit study` / `experiment` print: one line per condition (median completion
    time, mean guide error, closest shafts, collisions, peak force) and the paired Wilcoxon
    p-values ("n/a" with too few pairs); every number is in OUT/summary.json."""
    conds: dict[str, dict[str, object]] = s["conditions"]  # type: ignore[assignment]
    head = ["condition", *(h for h, _, _ in _COLUMNS)]
    rows = [[c, *(_cell(f, d.get(k)) for _, k, f in _COLUMNS)] for c, d in conds.items()]
    w = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(x.ljust(w[i]) if i == 0 else x.rjust(w[i]) for i, x in enumerate(r))
             for r in [head, *rows]]
    tests: dict[str, dict[str, object]] = s.get("wilcoxon") or {}  # type: ignore[assignment]
    if tests:
        lines.append("Wilcoxon signed-rank, paired by (operator, trial), two-tailed:")
        for pair, t in tests.items():
            n = int(t.get("pairs", 0))  # type: ignore[call-overload]
            note = "" if n >= 2 else " (a test needs 2 pairs or more)"
            lines.append(f"  {pair}: {n} pair{'s' if n != 1 else ''}, "
                         f"time p = {_cell('{:.3g}', t.get('time_p'))}, "
                         f"error p = {_cell('{:.3g}', t.get('error_p'))}{note}")
    lines.append(f"all numbers: {out}/summary.json; every trial: {out}/trials.csv")
    return "\n".join(lines)


def _experiment(args: argparse.Namespace) -> int:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.experiments.study import EXPERIMENT_CONDITIONS, run_experiment
    from vfkit.sim.operators import SURGEONS

    _jobs(args.jobs)
    conds, presets, sources = _conditions(args, "experiment", EXPERIMENT_CONDITIONS)
    ws = workspace_from_args(args)
    check_out(args, "experiment")
    with _bar(len(SURGEONS) * len(conds) * args.trials, "experiment") as bar:
        s = run_experiment(
            args.out, trials=args.trials, seed=args.seed, jobs=args.jobs, progress=bar, resume=args.resume,
            presets=presets, workspace=ws,
            operator_model=args.operator_model, conditions=conds, sources=sources,
            log_every=_log_every(args.log_every),
        )
    print(summary_table(s, args.out))
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.experiments.report import reproduce

    _jobs(args.jobs)
    if args.backend:
        os.environ["VFKIT_BACKEND"] = args.backend  # inherited by the worker processes
    if args.report_only:
        from vfkit.experiments.report import render_from_dir

        render_from_dir(args.out)
        print(f"re-rendered {args.out}/report.md")
        return 0
    t0 = time.perf_counter()
    from vfkit.experiments.report import REPRODUCE_CONDITIONS, reproduce_runs

    warn_unused_presets(
        "reproduce", args.config, REPRODUCE_CONDITIONS,
        hint="vfkit study (or experiment) --config FILE --conditions NAME,... runs them",
    )
    presets, ws = _config_presets(args), workspace_from_args(args)
    check_out(args, "reproduce")

    with _bar(reproduce_runs(), "reproduce") as bar:
        r = reproduce(
            args.out, jobs=args.jobs, seed=args.seed, progress=bar, resume=args.resume,
            presets=presets, workspace=ws, sources=preset_sources(REPRODUCE_CONDITIONS, args.config),
        )
    print(f"wrote {args.out}/report.md in {time.perf_counter() - t0:.0f} s")
    print(json.dumps(r["timings"], indent=2))
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("why-vfi", help="moving-plane comparison: VFI vs Kapoor (paper Fig. 3)")
    add_out(p, "output directory: why_vfi.csv, .json, .png")
    p.add_argument(
        "--duration-s", type=float, default=None,
        help="simulated time [s] (default: duration_s of the why_vfi preset, 30)",
    )
    p.add_argument(
        "--config", default=None, metavar="FILE",
        help="a TOML file whose [why_vfi] table overrides the plane's parameters (docs/toml.md); "
        "default: none",
    )
    add_config_workspace(p, config=False)
    add_force(p, resume=False)
    p.set_defaults(func=_why_vfi)

    resume_help = (
        "finish an interrupted run in --out: trials already done there are not run again (default off)"
    )
    out_help = "output directory: trials.csv, summary.json, figures, logs/"
    log_every_help = (
        f"the saved trial logs keep every N-th control step and the last (default {LOG_EVERY_DEFAULT}: "
        f"{1000 // LOG_EVERY_DEFAULT} Hz at the 1 ms step; "
        "1 keeps every step). The metrics are computed from every step either way (docs/index.md)"
    )
    model_help = (
        "how the simulated people move (docs/operators.md): paced = at their own pace whatever they "
        "feel; reactive = slower against resisting force and near the other shaft (default paced)"
    )
    p = sub.add_parser("study", help="simulation study A1/A2/A3 with naive simulated users (Table II); "
                       "--live: with people in the browser; --analyse: the tables of study folders")
    add_out(p, out_help + "; with --live the participants' sessions (DIR/ID/); with --analyse where "
            "analysis.md/.json go (default: required, except with --analyse: printed only)", required=False)
    p.add_argument("--operators", type=int, default=6, help="simulated naive users (default 6)")
    p.add_argument("--trials", type=int, default=5, help="trials per user and condition (default 5)")
    add_seed(p, "random seed of the users and their noise")
    add_jobs(p)
    add_resume(p, resume_help)
    add_force(p)
    add_config_workspace(p)
    add_conditions(p, ("A1", "A2", "A3"))
    p.add_argument("--operator-model", choices=OPERATOR_MODELS, default="paced", help=model_help)
    p.add_argument("--log-every", type=int, default=LOG_EVERY_DEFAULT, metavar="N",
                   help=log_every_help)
    g = p.add_argument_group("people (docs/user-study.md)")
    g.add_argument("--live", action="store_true",
                   help="run the protocol with a participant in the browser (default off)")
    g.add_argument("--participant", default=None, metavar="ID",
                   help="with --live: the participant's pseudonym ending in their number (P07; default none)")
    g.add_argument("--protocol", default=None, metavar="FILE",
                   help="with --live: the protocol TOML file (default: vfkit/presets/user_study.toml)")
    g.add_argument("--host", default="127.0.0.1", help="with --live: address to bind (default 127.0.0.1)")
    g.add_argument("--allow-remote", action="store_true",
                   help="with --live: allow a --host beyond loopback (default off; docs/security.md)")
    g.add_argument("--port", type=int, default=8080,
                   help="with --live: the study page's TCP port (default 8080; the 3D view takes a free one)")
    g.add_argument("--analyse", nargs="+", default=None, metavar="DIR",
                   help="pool the trials and NASA-TLX forms of these study folders (--live or simulated) "
                   "into the paper's tables (default: run a study)")
    g.add_argument("--compare", default=None, metavar="DIR",
                   help="with --analyse: a simulated study folder shown beside (default none)")
    p.set_defaults(func=_study)

    p = sub.add_parser("experiment", help="B1/B2 with expert and intermediate surgeon profiles (Table III)")
    add_out(p, out_help)
    p.add_argument("--trials", type=int, default=5, help="trials per surgeon and condition (default 5)")
    add_seed(p)
    add_jobs(p)
    add_resume(p, resume_help)
    add_force(p)
    add_config_workspace(p)
    add_conditions(p, ("B1", "B2"))
    p.add_argument("--operator-model", choices=OPERATOR_MODELS, default="paced", help=model_help)
    p.add_argument("--log-every", type=int, default=LOG_EVERY_DEFAULT, metavar="N",
                   help=log_every_help)
    p.set_defaults(func=_experiment)

    p = sub.add_parser("reproduce", help="run every experiment and write DIR/report.md")
    add_out(p, "output directory: one folder per experiment, report.md")
    add_seed(p)
    add_jobs(p)
    add_resume(p, resume_help)
    add_force(p)
    add_config_workspace(p)
    p.add_argument(
        "--report-only", action="store_true",
        help="re-render report.md from a previous run's files in --out (default off)",
    )
    p.add_argument(
        "--backend", choices=("compiled", "reference"), default=None,
        help="controller implementation (default: compiled; reference = the dqrobotics oracle, ~8x slower)",
    )
    p.set_defaults(func=_reproduce)
