"""A participant's session on disk: ``OUT/<ID>/``.

* ``session.json``: the protocol (and its digest), the condition order, every step of the
  session in order and, for each step done, what it gave (consent given, a trial's metrics
  row, a NASA-TLX form, the open answer), and ``position`` (the first step not done).
* ``logs/<cond>_<ID>_t<n>.npz`` / ``.json`` / ``.result.json``: each trial of a condition,
  in the simulated study's trial-log format (``vfkit.teleop.record``; ``operator = ID``) and
  its metrics row as ``vfkit study`` saves it (what the analysis reads).
* ``practice/``: the practice trials, the same files (not analysed).

Every file is written atomically (a temporary file renamed over it); a trial's log and row
are written before the step is marked done in ``session.json``. A closed tab, a reload or a
crash therefore loses at most the step in progress: ``Session.open`` on the same folder
resumes at ``position`` (a trial in progress starts again; its half is not kept).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError
from vfkit.fileio import read_json, write_json
from vfkit.teleop.metrics import trial_metrics
from vfkit.teleop.record import TrialLog, derived_series, extremes
from vfkit.tlx import score
from vfkit.userstudy.protocol import Protocol, condition_order, participant_number

SESSION_FILE = "session.json"
VERSION = 1


def session_steps(protocol: Protocol, order: tuple[str, ...]) -> list[dict[str, Any]]:
    """consent, instructions, the practice trials, per condition (in ``order``) its trials
    then its NASA-TLX form, the open question, done."""
    steps: list[dict[str, Any]] = [{"kind": "consent"}, {"kind": "instructions"}]
    for i in range(protocol.practice_trials):
        steps.append({"kind": "practice", "condition": protocol.practice_condition, "trial": i + 1})
    for c in order:
        for t in range(protocol.trials_per_condition):
            steps.append({"kind": "trial", "condition": c, "trial": t + 1})
        steps.append({"kind": "tlx", "condition": c})
    steps.append({"kind": "open_question"})
    steps.append({"kind": "done"})
    for i, s in enumerate(steps):
        s["index"] = i
    return steps


class Session:
    """One participant's session (``Session.open`` creates or resumes it)."""

    def __init__(self, folder: Path, state: dict[str, Any], protocol: Protocol) -> None:
        self.folder = folder
        self.state = state
        self.protocol = protocol

    # -- opening ---------------------------------------------------------------------------
    @classmethod
    def open(cls, out: str | Path, participant: str, protocol: Protocol) -> Session:
        number = participant_number(participant)
        folder = Path(out) / participant
        path = folder / SESSION_FILE
        if path.is_file():
            state = read_json(path)
            if not isinstance(state, dict) or state.get("version") != VERSION:
                raise ConfigError(str(path), "<file>", f"a vfkit session file (version {VERSION})")
            if state.get("protocol_digest") != protocol.digest():
                raise ConfigError(
                    "--protocol", protocol.source,
                    f"the protocol {path} was started with (a session resumes with the same protocol; "
                    "use another --out or --participant for a new one)",
                )
            s = cls(folder, state, protocol)
            s.state["resumed"] = s.state.get("resumed", 0) + 1
            s.save()
            return s
        order = condition_order(protocol, number)
        state = {
            "version": VERSION,
            "participant": participant,
            "number": number,
            "protocol": protocol.as_dict(),
            "protocol_digest": protocol.digest(),
            "order": list(order),
            "steps": session_steps(protocol, order),
            "position": 0,
            "results": {},
            "started_unix": time.time(),
            "resumed": 0,
        }
        s = cls(folder, state, protocol)
        s.save()
        return s

    def save(self) -> None:
        write_json(self.folder / SESSION_FILE, self.state, indent=1)

    # -- the steps ---------------------------------------------------------------------------
    @property
    def participant(self) -> str:
        return str(self.state["participant"])

    @property
    def position(self) -> int:
        return int(self.state["position"])

    @property
    def current(self) -> dict[str, Any]:
        return dict(self.state["steps"][self.position])

    def log_path(self, step: dict[str, Any]) -> Path:
        """Where a trial step's log goes (without suffix), named as the simulated study's."""
        if step["kind"] == "practice":
            return self.folder / "practice" / f"{step['condition']}_{self.participant}_p{step['trial']}"
        return self.folder / "logs" / f"{step['condition']}_{self.participant}_t{step['trial']}"

    def complete(self, index: int, result: dict[str, Any]) -> None:
        """Mark step ``index`` (the current one) done with ``result``; saved at once."""
        if index != self.position:
            raise ConfigError("step", index, f"the current step {self.position}")
        kind = self.state["steps"][index]["kind"]
        if kind == "done":
            raise ConfigError("step", index, "a step before the end (the session is done)")
        if kind == "tlx":
            sc = score(result.get("ratings", {}), result.get("choices"))
            result = {"ratings": sc.ratings, "choices": dict(result.get("choices") or {}), **sc.as_dict()}
        elif kind == "consent" and result.get("consent") is not True:
            raise ConfigError("consent", result.get("consent"), "true (the participant agreed)")
        elif kind == "open_question":
            ans = result.get("answer")
            if not isinstance(ans, str):
                raise ConfigError("answer", ans, "text (may be empty)")
            result = {"answer": ans}
        result = dict(result, completed_unix=time.time())
        self.state["results"][str(index)] = result
        self.state["position"] = index + 1
        self.save()

    def record_trial(
        self, index: int, arrays: dict[str, np.ndarray], meta: dict[str, Any], *,
        workspace: Any, log_every: int = 10,
    ) -> dict[str, Any]:
        """A finished trial of step ``index``: its log and metrics row saved as the simulated
        study saves them, then the step marked done. Returns the row."""
        step = self.state["steps"][index]
        if step["kind"] not in ("trial", "practice") or index != self.position:
            raise ConfigError("step", index, f"the current trial step ({self.position})")
        preset = self.protocol.presets[step["condition"]]
        path = self.log_path(step)
        meta = dict(meta, operator=self.participant, trial=step["trial"], log_every=log_every,
                    participant_number=self.state["number"], condition=step["condition"])
        derived = derived_series(arrays, ws=workspace, preset=preset)
        meta["extremes_1khz"] = extremes(derived)
        save_log(path, arrays, meta, derived, every=log_every)
        m = trial_metrics(arrays, meta, preset=preset, entry_points=workspace.entry_points,
                          thorax=workspace.thorax, workspace=workspace)
        practice = sum(1 for s in self.state["steps"][:index] if s["kind"] in ("trial", "practice"))
        m.update(operator=self.participant, condition=step["condition"], trial=step["trial"],
                 practice_index=practice, seed=0, log=str(path),
                 real_time_factor=meta.get("real_time_factor") or 1.0)
        save_row(path, m)
        keep = {k: m[k] for k in ("completion_time_s", "mean_error_mm", "shaft_collisions", "completed")}
        self.complete(index, {"log": str(path.relative_to(self.folder)), "metrics": keep,
                              "input": meta.get("input", {})})
        return m


def save_log(
    path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any], derived: dict[str, np.ndarray],
    *, every: int,
) -> None:
    """``path.npz`` / ``path.json`` exactly as ``vfkit.teleop.record.TrialLog.save`` writes them."""
    class _Given(TrialLog):
        def __init__(self) -> None:
            self.k = len(arrays["t"])

        def arrays(self) -> dict[str, np.ndarray]:
            return arrays

    _Given().save(path, meta, derived, every=every)


def save_row(path: Path, row: dict[str, Any]) -> None:
    """``path.result.json`` in the simulated study's format (``vfkit.experiments.study``)."""
    import math

    nan_keys = [k for k, v in row.items() if isinstance(v, float) and not math.isfinite(v)]
    clean = {k: (None if k in nan_keys else v) for k, v in row.items()}
    write_json(Path(f"{path}.result.json"), {"fingerprint": "live", "row": clean, "nan_keys": nan_keys})


def tlx_forms(folder: Path) -> list[dict[str, Any]]:
    """The NASA-TLX forms of a session folder (``{"participant", "condition", "ratings",
    "choices"}`` each), for ``vfkit.tlx.workload_table``."""
    state = read_json(folder / SESSION_FILE)
    out = []
    for i, s in enumerate(state["steps"]):
        r = state["results"].get(str(i))
        if s["kind"] == "tlx" and r is not None:
            out.append({"participant": state["participant"], "condition": s["condition"],
                        "ratings": r["ratings"], "choices": r.get("choices") or None})
    return out
