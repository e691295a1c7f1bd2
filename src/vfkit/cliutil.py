"""Options shared by the sub-commands, each declared once here: ``--config`` and
``--workspace`` (docs/toml.md), ``--out``, ``--seed``, ``--jobs``, ``--resume``, ``--force``
and ``--conditions``."""

from __future__ import annotations

import argparse
from typing import Any

CONFIG_HELP = (
    "a TOML file of preset overrides and new presets ([NAME] tables, [[NAME.constraints]]) and "
    "optionally a [workspace] table{tables} (docs/toml.md); default: none, the built-in presets"
)
WORKSPACE_HELP = (
    "a TOML file whose [workspace] table places the arms (bases, DH tables, instruments, entry "
    "points, suture site, anatomy mesh; docs/toml.md); default: {default}the paper's "
    "infant-thorax set-up"
)


def add_config_workspace(p: argparse.ArgumentParser, *, config: bool = True, tables: str = "") -> None:
    """Add ``--config FILE`` (unless ``config`` is False; ``tables`` names the other tables
    the command reads from it, e.g. " and a [ros2] table (...)") and ``--workspace FILE``
    (whose help names --config's [workspace] only where there is a --config)."""
    if config:
        p.add_argument("--config", default=None, metavar="FILE", help=CONFIG_HELP.format(tables=tables))
    default = "the [workspace] of --config, else " if config else ""
    p.add_argument("--workspace", default=None, metavar="FILE", help=WORKSPACE_HELP.format(default=default))


def add_out(p: argparse._ActionsContainer, what: str, *, default: str | None = None,
            metavar: str = "DIR", required: bool | None = None) -> None:
    """Add ``--out``: ``what`` says what is written there (e.g. "trial.npz, trial.json");
    required unless a ``default`` is given (or ``required`` says otherwise)."""
    req = default is None if required is None else required
    tail = " (required)" if req else f" (default {default})" if default is not None else ""
    p.add_argument("--out", required=req, default=default, metavar=metavar, help=f"{what}{tail}")


def _int_at_least(text: str, low: int) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an integer (allowed: an integer >= {low})"
        ) from None
    if v < low:
        raise argparse.ArgumentTypeError(f"{v} is below {low} (allowed: an integer >= {low})")
    return v


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0 (a seed)."""
    return _int_at_least(text, 0)


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (worker processes)."""
    return _int_at_least(text, 1)


def add_seed(p: argparse.ArgumentParser, what: str = "random seed", default: int = 0) -> None:
    """Add ``--seed N`` (an integer >= 0)."""
    p.add_argument(
        "--seed", type=nonnegative_int, default=default, metavar="N", help=f"{what} (default {default})"
    )


#: ``--jobs`` of every command that has it: one process unless the user asks for more
JOBS_DEFAULT = 1


def add_jobs(p: argparse.ArgumentParser, what: str = "worker processes") -> None:
    """Add ``--jobs N``: worker processes (an integer >= 1, default ``JOBS_DEFAULT`` for
    every command, so that no command uses more of the machine than another unasked)."""
    p.add_argument(
        "--jobs", type=positive_int, default=JOBS_DEFAULT, metavar="N",
        help=f"{what} (default {JOBS_DEFAULT})",
    )


def add_resume(p: argparse.ArgumentParser, what: str) -> None:
    """Add ``--resume``: ``what`` says what is kept and what is run again."""
    p.add_argument("--resume", action="store_true", help=what)


def workspace_from_args(args: argparse.Namespace) -> Any:
    """The workspace the options name (``vfkit.workspace.named_workspace``), or None when
    neither names one (the callee's default, the infant thorax, without building it twice)."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.workspace import named_workspace

    return named_workspace(getattr(args, "workspace", None), getattr(args, "config", None))


CONDITIONS_HELP = (
    "the presets to run, comma-separated: built-in ones (vfkit presets) or ones --config defines, "
    "e.g. A2,A3,MINE (default {default})"
)


def add_conditions(p: argparse.ArgumentParser, default: tuple[str, ...]) -> None:
    """Add ``--conditions A,B,...`` (the presets a study or experiment compares)."""
    p.add_argument(
        "--conditions", default=None, metavar="A,B,...",
        help=CONDITIONS_HELP.format(default=",".join(default)),
    )


def file_preset_names(config: str | None) -> list[str]:
    """The preset tables a ``--config`` file has (overrides of built-in presets and new ones),
    in the file's order; [] without a file."""
    if not config:
        return []
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.fileio import read_toml
    from vfkit.presets import NON_PRESET_TABLES

    return [k for k in read_toml(config, "a readable file") if k not in NON_PRESET_TABLES]


def parse_conditions(
    text: str | None, default: tuple[str, ...], presets: Any, config: str | None
) -> tuple[str, ...]:
    """The names of ``--conditions`` (``default`` when not given), each checked against
    ``presets`` (the built-in ones, with those of ``config`` when given)."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.errors import ConfigError, did_you_mean

    if text is None:
        return default
    names = tuple(s.strip() for s in str(text).split(","))
    if not names or any(not s for s in names):
        raise ConfigError(
            "--conditions", text, "preset names separated by commas, e.g. A2,A3,MINE (no empty name)"
        )
    seen: set[str] = set()
    for s in names:
        if s in seen:
            raise ConfigError("--conditions", text, f"each preset once ({s} is named twice)")
        seen.add(s)
        if s not in presets:
            where = f"built in or defined in {config}" if config else "built in; --config FILE adds a file's"
            hint = did_you_mean(s, presets)
            raise ConfigError("--conditions", s, f"one of {sorted(presets)} ({where}){hint}")
    return names


def preset_sources(names: Any, config: str | None) -> dict[str, str]:
    """Where each preset of ``names`` comes from: ``config`` (the file defines or overrides
    it) or "built in"."""
    in_file = set(file_preset_names(config))
    return {n: (str(config) if n in in_file else "built in") for n in names}


def warn_unused_presets(command: str, config: str | None, run: Any, *, hint: str | None = None) -> list[str]:
    """One line on stderr naming the presets ``config`` defines that ``command`` will not run
    (those not in ``run``); returns their names. ``{conditions}`` in ``hint`` becomes the
    run's conditions and the unused ones, comma-separated."""
    import sys

    unused = [n for n in file_preset_names(config) if n not in set(run)]
    if unused:
        tables = ", ".join(f"[{n}]" for n in unused)
        print(
            f"vfkit {command}: warning: {config} defines {tables}, which this run does not use "
            f"(it runs {', '.join(run)})"
            + (f"; {hint.replace('{conditions}', ','.join([*run, *unused]))}" if hint else ""),
            file=sys.stderr,
        )
    return unused


FORCE_HELP = (
    "replace the results already in --out: the files this command writes there are deleted first, "
    "nothing else (default off: a folder holding results is refused{unless})"
)


def add_force(p: argparse.ArgumentParser, *, resume: bool = True) -> None:
    """Add ``--force`` (for a command that refuses to write over the results in --out)."""
    unless = " unless --resume or --force" if resume else ""
    p.add_argument("--force", action="store_true", help=FORCE_HELP.format(unless=unless))


def check_out(args: argparse.Namespace, command: str) -> None:
    """Refuse an --out that holds results of ``command`` unless --resume or --force (and with
    --force delete them first): ``vfkit.outdir.prepare_out``."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.outdir import prepare_out

    prepare_out(
        args.out, command, resume=bool(getattr(args, "resume", False)),
        force=bool(getattr(args, "force", False)), can_resume=hasattr(args, "resume"),
    )
