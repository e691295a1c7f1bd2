"""An output folder's results are never replaced by accident.

Every command that writes results into ``--out`` calls ``prepare_out`` first: a folder
that already holds that command's results is refused (one line naming the folder and
``--resume`` / ``--force``) unless the run resumes them or ``--force`` replaces them; an
``--out`` that is a file is refused before anything runs. A command that writes one file
(``render --out``, ``export --to``, ``calibrate --out``) calls ``prepare_out_file``: an
existing file is replaced only with ``--force``, in the same words.
``--force`` deletes only the files the command itself writes (``RESULTS``), so that old
and new results are not mixed; anything else in the folder is left alone.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from vfkit.errors import ConfigError

#: what each command writes into --out: globs relative to it (a folder's name in a glob,
#: e.g. "logs/*.npz": files vfkit writes in a folder of its own); "reproduce" has a folder
#: per part, each with that part's results
LOGS = ("logs/*.npz", "logs/*.json")  # trial logs, their set-up, saved rows, partial logs
RESULTS: dict[str, tuple[str, ...]] = {
    "study": (
        "trials.csv", "summary.json", "force_shaft_distance.png", "loop_paths.png", "distributions.png",
        *LOGS,
    ),
    "ablations": ("trials.csv", "summary.json", *LOGS),
    "why-vfi": ("why_vfi.csv", "why_vfi.json", "why_vfi.png"),
    "sweep": (
        "trials.parquet", "trials.csv", "sweep.json", "run.json", "summary.json", "report.md", "*.png",
        "parts/part-*.jsonl",
    ),
    "simulate": ("trial.npz", "trial.json", "metrics.json"),
    "stress": ("summary.json", "failing_case_*.json"),
}
RESULTS["experiment"] = RESULTS["study"]
REPRODUCE_PARTS = {
    "why_vfi": "why-vfi", "study": "study", "experiment": "experiment", "ablations": "ablations",
    "study_reactive": "study", "sweep": "sweep",
}
REPRODUCE_FILES = ("report.md", "timings.json")


#: the one way every command says how to get past an existing output (a folder of results, a
#: video, a bag, a workspace file); ``resume`` is "" or "--resume to ..., "
REPLACE_HINT = "rerun with {resume}--force to replace it, or give another {option}"


def prepare_out_file(path: str | Path, *, option: str, force: bool, extra: str = "") -> Path:
    """Check a file ``option`` (``--out FILE``, ``--to FILE``) names before a command writes
    it: an existing file is refused unless ``force`` (it is then replaced, atomically, by
    the writer), a folder always is; ``extra`` (e.g. "--update to merge into it, ") goes
    before ``--force`` in the hint. Returns the path."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(option, str(path), f"a file ({path} is a folder: give another {option})")
    if p.exists() and not force:
        hint = REPLACE_HINT.format(resume=extra, option=option)
        raise ConfigError(option, str(path), f"a file that does not exist yet (it does: {hint})")
    return p


def _found(out: Path, command: str) -> list[Path]:
    """The results of ``command`` that are in ``out`` (files and non-empty own folders)."""
    if not out.is_dir():
        return []
    if command == "reproduce":
        found = [out / f for f in REPRODUCE_FILES if (out / f).is_file()]
        for sub, part in REPRODUCE_PARTS.items():
            found += _found(out / sub, part)
        return found
    hits: list[Path] = []
    for pat in RESULTS[command]:
        hits += sorted(f for f in out.glob(pat) if f.is_file())
    return hits


def _describe(out: Path, hits: Iterable[Path]) -> str:
    """'trials.csv, summary.json, 108 files in logs/' (at most a few names)."""
    top: list[str] = []
    inner: dict[str, int] = {}
    for h in hits:
        rel = h.relative_to(out)
        if len(rel.parts) == 1:
            top.append(rel.name)
        else:
            key = str(Path(*rel.parts[:-1])) + "/"
            inner[key] = inner.get(key, 0) + 1
    parts = top[:3] + ([f"{len(top) - 3} more file{'s' if len(top) > 4 else ''}"] if len(top) > 3 else [])
    parts += [f"{n} file{'s' if n != 1 else ''} in {k}" for k, n in list(inner.items())[:4]]
    if len(inner) > 4:
        parts.append(f"{len(inner) - 4} more folders")
    return ", ".join(parts)


def prepare_out(out: str | Path, command: str, *, resume: bool = False, force: bool = False,
                can_resume: bool = True) -> list[Path]:
    """Check ``out`` before ``command`` writes its results there; returns what it found.

    * nothing of the command's there: go on;
    * results there and neither ``resume`` nor ``force``: ``ConfigError`` naming the folder,
      what is in it and the two options (only ``--force`` where ``can_resume`` is False);
    * ``resume``: go on (the run keeps what matches and says so);
    * ``force``: the command's own files are deleted first (``RESULTS``; nothing else).
    """
    out = Path(out)
    if command not in RESULTS and command != "reproduce":
        raise ConfigError("command", command, f"one of {sorted([*RESULTS, 'reproduce'])}")
    if resume and force:
        raise ConfigError(
            "--resume/--force", "both",
            "one of them: --resume keeps the results in --out, --force deletes them",
        )
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", str(out), f"a folder ({out} is a file: give another --out)")
    hits = _found(out, command)
    if not hits or resume:
        return hits
    if not force:
        how = "--resume to finish that run (trials already done are kept), " if can_resume else ""
        raise ConfigError(
            "--out", str(out),
            f"a folder without results of vfkit {command} (it holds {_describe(out, hits)}: "
            f"{REPLACE_HINT.format(resume=how, option='--out')})",
        )
    for h in hits:
        h.unlink(missing_ok=True)
    for d in sorted({h.parent for h in hits}, key=lambda p: len(p.parts), reverse=True):
        if d != out and d.is_dir() and not any(d.iterdir()):
            d.rmdir()
    return hits
