"""Reading logged trials for rendering and replay.

A trial log is an ``.npz`` with at least ``t`` (N,) in s and ``q`` (N, 12) in rad, and
optionally ``preset`` (a string, e.g. "A3"). Other arrays are kept as they are.

Logs of ``vfkit.sim`` that have no ``q`` but the tooltips and shaft directions (``tip1``,
``l1``, ``tip2``, ``l2``) are accepted too: q is then recovered by inverse kinematics
(warm-started, resampled to ``ik_rate_hz``; the roll about each shaft is not logged and
is left to the IK), and the preset is read from the sibling ``.json`` when it names one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError, InputFormatError
from vfkit.fileio import atomic_path, numeric, read_json, read_npz
from vfkit.ik import solve_tip_direction
from vfkit.presets import PRESETS, preset_from_dict
from vfkit.quat import Array
from vfkit.workspace import build_workspace, workspace_from_dict


@dataclass(frozen=True)
class TrialLog:
    t: Array
    q: Array
    preset: str = "A3"
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    #: the workspace the trial ran in (from its JSON record; None: the default workspace)
    workspace: Any = None
    #: the preset the trial ran with, every field as recorded (None: the built-in ``preset``)
    preset_record: Any = None

    @property
    def preset_used(self) -> Any:
        """The ``Preset`` to draw with: the recorded one, else the built-in of that name."""
        return self.preset_record if self.preset_record is not None else PRESETS[self.preset]

    def q_at(self, time_s: float) -> Array:
        """q at a time (s), linearly interpolated, clamped to the logged interval."""
        i = int(np.clip(np.searchsorted(self.t, time_s), 1, len(self.t) - 1))
        t0, t1 = self.t[i - 1], self.t[i]
        a = 0.0 if t1 <= t0 else float(np.clip((time_s - t0) / (t1 - t0), 0.0, 1.0))
        return (1 - a) * self.q[i - 1] + a * self.q[i]


def save_trial_log(path: str | Path, *, t: Array, q: Array, preset: str, **extra: Array) -> None:
    """The log as an .npz (``.npz`` added to a name without it, as numpy does), written
    atomically (``vfkit.fileio.atomic_path``)."""
    p = Path(path)
    if p.suffix != ".npz":
        p = p.with_name(p.name + ".npz")
    with atomic_path(p) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh, t=np.asarray(t, float), q=np.asarray(q, float), preset=np.array(preset), **extra  # type: ignore[arg-type]
        )


def _preset_from_json(p: Path) -> str:
    meta = _recorded_meta(p)
    if meta:
        for key in ("preset", "condition"):
            v = meta.get(key)
            if isinstance(v, dict):
                v = v.get("name")
            if isinstance(v, str) and v in PRESETS:
                return v
    return "A3"


def _q_from_tips(
    t: Array, data: dict[str, np.ndarray], rate_hz: float, ws: Any = None
) -> tuple[Array, Array]:
    ws = ws or build_workspace()
    nq = len(ws.q0)
    if len(t) < 2:
        return t, np.zeros((len(t), nq))
    ts = np.arange(t[0], t[-1] + 1e-12, 1.0 / rate_hz)
    idx = np.clip(np.searchsorted(t, ts), 0, len(t) - 1)
    q = np.zeros((len(ts), nq))
    seed = ws.q0.copy()
    cols = (slice(0, ws.robots[0].n), slice(ws.robots[0].n, nq))
    for k, i in enumerate(idx):
        for arm, robot in enumerate(ws.robots):
            tip = data[f"tip{arm + 1}"][i]
            l_dir = data[f"l{arm + 1}"][i]
            seed[cols[arm]] = solve_tip_direction(
                robot, tip=tip, direction=l_dir, q0=seed[cols[arm]], tol_m=1e-9
            )
        q[k] = seed
    return ts, q


def load_trial_log(path: str | Path, *, ik_rate_hz: float = 50.0) -> TrialLog:
    p = Path(path)
    if not p.is_file():
        raise ConfigError("trial_log", str(p), "an existing .npz trial log")
    data = read_npz(p)  # a damaged file: one InputFormatError naming it
    if "t" not in data:
        raise InputFormatError(str(p), 0, "array 't' is missing (needs t (N,) and q (N, 12))")
    t = numeric(data.pop("t"), "t", p).ravel()
    ws = _recorded_workspace(p)
    nq = len(ws.q0) if ws is not None else 12
    if "q" not in data and all(k in data for k in ("tip1", "l1", "tip2", "l2")):
        t, q = _q_from_tips(t, data, ik_rate_hz, ws)
    elif "q" not in data:
        raise InputFormatError(str(p), 0, f"array 'q' (N, {nq}) is missing (or tip1, l1, tip2, l2 for IK)")
    else:
        q = numeric(data.pop("q"), "q", p)
    if q.ndim != 2 or q.shape[1] != nq or q.shape[0] != t.shape[0] or len(t) < 2:
        raise InputFormatError(
            str(p), 0, f"q has shape {q.shape}, t {t.shape}: need (N, {nq}) and (N,), N >= 2"
        )
    if not (np.isfinite(t).all() and np.isfinite(q).all()) or np.any(np.diff(t) < 0):
        raise InputFormatError(str(p), 0, "t and q must be finite and t non-decreasing")
    record = _recorded_preset(p)
    if "preset" in data:
        preset = str(data.pop("preset"))
    elif record is not None:
        preset = record.name
    else:
        preset = _preset_from_json(p)
    if record is not None and record.name != preset:
        record = None
    if preset not in PRESETS and record is None:
        raise ConfigError(
            "trial_log.preset", preset, f"one of {sorted(PRESETS)} (or a preset the log's .json records)"
        )
    return TrialLog(t, q, preset, data, ws, record)


def _recorded_meta(p: Path) -> dict[str, Any]:
    """The JSON record a vfkit.sim log keeps beside it (LOG.json), or {} when there is none;
    a damaged one is refused (``InputFormatError``) rather than replaced by defaults."""
    js = p.with_suffix(".json")
    if not js.is_file():
        return {}
    meta = read_json(js)
    if not isinstance(meta, dict):
        what = type(meta).__name__
        raise InputFormatError(str(js), 0, f"a JSON object is needed (the trial's record), not {what}")
    return meta


def _recorded_workspace(p: Path) -> Any:
    """The workspace a vfkit.sim log recorded beside it (LOG.json), or None."""
    rec = _recorded_meta(p).get("workspace")
    if rec is None:
        return None

    return workspace_from_dict(rec, where=f"{p.with_suffix('.json')}: workspace")


def _recorded_preset(p: Path) -> Any:
    """The preset a vfkit.sim log recorded beside it (LOG.json ``preset``, all its fields), or None."""
    rec = _recorded_meta(p).get("preset")
    if not isinstance(rec, dict):
        return None

    return preset_from_dict(rec, where=f"{p.with_suffix('.json')}: preset")

