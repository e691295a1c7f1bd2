"""The analysis of a study (``vfkit study --analyse DIR...``): participants pooled into the
paper's tables.

The trial rows are read from the ``*.result.json`` files beside the trial logs (the rows
``vfkit study`` saves for simulated operators, and ``vfkit study --live`` for people) and
go through the simulated study's own summary, ``vfkit.studyformat.summarize`` (median
time, mean tooltip error, collisions; the two-tailed Wilcoxon signed-rank between
conditions paired by (operator, trial)), so a simulated study's folder gives the tables of
its ``summary.json``. The workload (NASA-TLX: each subscale, raw, weighted and summed,
Wilcoxon of the summed workload paired by participant) comes from the sessions' forms
(``vfkit.tlx.workload_table``); a simulated study has none.

A DIR may be a ``vfkit study --live`` output folder (a folder per participant), one
participant's folder, or a ``vfkit study`` output folder (``logs/``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vfkit.errors import ConfigError
from vfkit.fileio import json_safe, read_json
from vfkit.studyformat import PAPER_TABLE_II, TRIAL_COLUMNS, summarize
from vfkit.tlx import SUBSCALES, workload_table
from vfkit.userstudy.session import SESSION_FILE, tlx_forms


def _rows_of(logs: Path) -> list[dict[str, Any]]:
    rows = []
    for p in sorted(logs.glob("*.result.json")):
        if ".partial" in p.name:
            continue

        data = read_json(p)
        if not isinstance(data, dict) or not isinstance(data.get("row"), dict):
            raise ConfigError(str(p), "<file>", "a trial row as vfkit study writes it")
        row = dict(data["row"])
        missing = [k for k in TRIAL_COLUMNS if k not in row]
        if missing:
            raise ConfigError(f"{p}: row.{missing[0]}", None, "a value: the trial's row lacks it (a damaged "
                              "file: delete it and rerun that trial with vfkit study --resume)")
        nan_keys = data.get("nan_keys", [])
        if not isinstance(nan_keys, list) or not all(isinstance(k, str) for k in nan_keys):
            raise ConfigError(f"{p}: nan_keys", nan_keys, "a list of field names")
        for k in nan_keys:
            row[k] = float("nan")
        rows.append(row)
    return rows


def _session_state(s: Path) -> dict[str, Any]:
    """A participant's ``session.json``, its fields checked (a damaged one: one error)."""
    p = s / SESSION_FILE
    state = read_json(p)
    ok = (isinstance(state, dict) and isinstance(state.get("participant"), str)
          and isinstance(state.get("protocol"), dict)
          and isinstance(state["protocol"].get("conditions"), list)
          and isinstance(state.get("steps"), list) and isinstance(state.get("results"), dict)
          and all(isinstance(st, dict) and isinstance(st.get("kind"), str) for st in state["steps"]))
    if not ok:
        raise ConfigError(str(p), "<file>", "a session as vfkit study --live writes it (participant, "
                          "protocol, steps, results)")
    return state


def _sources(d: Path) -> tuple[list[Path], list[Path]]:
    """(session folders, simulated logs folders) under ``d``."""
    if (d / SESSION_FILE).is_file():
        return [d], []
    sessions = sorted(p.parent for p in d.glob(f"*/{SESSION_FILE}"))
    sims = [d / "logs"] if (d / "logs").is_dir() and not sessions else []
    return sessions, sims


def load_study(dirs: Sequence[str | Path]) -> dict[str, Any]:
    """Every trial row, NASA-TLX form and open answer of ``dirs``, and the conditions in
    their protocol's (or the simulated study's) order."""
    rows: list[dict[str, Any]] = []
    forms: list[dict[str, Any]] = []
    answers: dict[str, str] = {}
    conds: list[str] = []
    participants: list[str] = []
    for d in map(Path, dirs):
        if not d.is_dir():
            raise ConfigError("--analyse", str(d), "a folder written by vfkit study (--live or not)")
        sessions, sims = _sources(d)
        if not sessions and not sims:
            raise ConfigError("--analyse", str(d), "a folder with participants' sessions or a logs/ folder")
        for s in sessions:
            state = _session_state(s)
            pid = str(state["participant"])
            if pid in participants:
                raise ConfigError("--analyse", str(s), f"each participant once ({pid} is given twice)")
            participants.append(pid)
            conds += [c for c in state["protocol"]["conditions"] if c not in conds]
            if (s / "logs").is_dir():
                rows += _rows_of(s / "logs")
            forms += tlx_forms(s)
            for i, st in enumerate(state["steps"]):
                r = state["results"].get(str(i))
                if st["kind"] == "open_question" and isinstance(r, dict):
                    answers[pid] = str(r.get("answer", ""))
        for logs in sims:
            summ = logs.parent / "summary.json"
            if summ.is_file():
                design = read_json(summ).get("design", {})
                conds += [c for c in design.get("conditions", []) if c not in conds]
            new = _rows_of(logs)
            participants += sorted({r["operator"] for r in new} - set(participants))
            rows += new
    conds += [r["condition"] for r in rows if r["condition"] not in conds]
    return {"rows": rows, "forms": forms, "answers": answers, "conditions": conds,
            "participants": participants}


def analyse(dirs: Sequence[str | Path]) -> dict[str, Any]:
    """The tables of ``dirs`` (see the module docstring)."""
    data = load_study(dirs)
    conds = [c for c in data["conditions"] if any(r["condition"] == c for r in data["rows"])]
    formed = {f["condition"] for f in data["forms"]}
    conds += [c for c in data["conditions"] if c not in conds and c in formed]
    out = summarize(data["rows"], conds)
    out["workload"] = workload_table(data["forms"], conds) if data["forms"] else None
    out["participants"] = data["participants"]
    out["trials"] = len(data["rows"])
    out["answers"] = data["answers"]
    return out


def _f(v: Any, nd: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def render_tables(res: dict[str, Any], simulated: dict[str, Any] | None = None) -> str:
    """The tables as markdown: per condition the people's (and, given ``simulated``, the
    simulated operators') time and error beside the paper's Table II, collisions, the
    workload, and the Wilcoxon p values."""
    conds = list(res["conditions"])
    L = [f"Participants: {len(res['participants'])}, trials: {res['trials']}", ""]
    head = "| | " + " | ".join(conds) + " |"
    sep = "|---" * (len(conds) + 1) + "|"
    L += [head, sep]

    def line(name: str, vals: list[str]) -> None:
        L.append(f"| {name} | " + " | ".join(vals) + " |")

    C = res["conditions"]
    line("median time (s)", [_f(C[c]["median_time_s"]) for c in conds])
    if simulated:
        line("  simulated", [_f(simulated["conditions"].get(c, {}).get("median_time_s")) for c in conds])
    line("  paper", [_f(PAPER_TABLE_II[c].median_time_s) if c in PAPER_TABLE_II else "-" for c in conds])
    line("mean error (mm)", [_f(C[c]["mean_error_mm"], 3) for c in conds])
    if simulated:
        line("  simulated", [_f(simulated["conditions"].get(c, {}).get("mean_error_mm"), 3) for c in conds])
    line("  paper", [_f(PAPER_TABLE_II[c].mean_error_mm, 3) if c in PAPER_TABLE_II else "-" for c in conds])
    line("shaft collisions", [str(C[c]["shaft_collisions"]) for c in conds])
    line("anatomy collisions", [str(C[c]["anatomy_collisions"]) for c in conds])
    line("trials (completed)", [f"{C[c]['trials']} ({C[c]['completed']})" for c in conds])
    w = res.get("workload")
    if w:
        for s in (*SUBSCALES, "raw", "weighted", "summed"):
            line(f"TLX {s}", [_f(w["conditions"][c][s], 1) for c in conds])
    L += ["", "Wilcoxon signed-rank (two-tailed) p:", "", "| pair | time | error | workload (summed) |",
          "|---|---|---|---|"]
    for k, v in res["wilcoxon"].items():
        wl = (w or {}).get("wilcoxon", {}).get(k, {}).get("summed_p") if w else None
        L.append(f"| {k} ({v['pairs']} pairs) | {_f(v['time_p'], 4)} | {_f(v['error_p'], 4)} | {_f(wl, 4)} |")
    return "\n".join(L) + "\n"


def json_text(res: dict[str, Any]) -> str:
    return json.dumps(json_safe(res), indent=2, allow_nan=False)
