"""The protocol file of a live study: a TOML file the researcher edits (its keys in
docs/user-study.md; the default ``vfkit/presets/user_study.toml``), and the counterbalanced
order of a participant's conditions.

Order: the participant number n (the digits that end the participant ID, P07 -> 7) picks
Williams sequence (n - 1) mod len(sequences) of the conditions, the same sequences
(``vfkit.studyformat.williams_sequences``) as the simulated study's operators.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from vfkit.errors import ConfigError
from vfkit.fileio import read_toml
from vfkit.presets import PRESETS, Preset, load_presets
from vfkit.studyformat import williams_sequences

#: a participant ID: a pseudonym of letters, digits, '-' or '_' that ends in the participant number
#: a participant ID, matched whole (``fullmatch``: no trailing newline) and ASCII only (no
#: other script's digits: "P\u0661" would be a second copy of participant 1)
PARTICIPANT_RE = re.compile(r"[A-Za-z0-9_-]{0,31}?([0-9]+)", re.ASCII)
KEYS = {
    "title": str, "conditions": list, "trials_per_condition": int, "practice_trials": int,
    "practice_condition": str, "trial_timeout_s": float, "config": str, "consent": str,
    "instructions": str, "open_question": str,
}
REQUIRED = ("conditions", "trials_per_condition", "consent", "instructions", "open_question")


@dataclass(frozen=True)
class Protocol:
    conditions: tuple[str, ...]
    trials_per_condition: int
    consent: str
    instructions: str
    open_question: str
    title: str = "vfkit user study"
    practice_trials: int = 0
    practice_condition: str = ""
    trial_timeout_s: float = 120.0
    #: the --config file of the protocol's presets (absolute), or ""
    config: str = ""
    #: where it was read from
    source: str = ""
    presets: dict[str, Preset] = field(default_factory=dict, compare=False, repr=False)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("presets")
        d["conditions"] = list(self.conditions)
        return d

    def digest(self) -> str:
        """A hash of what the protocol asks of a participant (not where it was read from)."""
        d = self.as_dict()
        d.pop("source")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def default_protocol_path() -> Path:
    return Path(str(resources.files("vfkit") / "presets" / "user_study.toml"))


def load_protocol(path: str | Path | None = None) -> Protocol:
    """The protocol of ``path`` (default: the package's); every mistake is a ConfigError
    naming the file and the field (``study.trials_per_condition``)."""
    p = Path(path) if path is not None else default_protocol_path()
    data = read_toml(p, "a protocol file (TOML)")
    where = str(p)

    def bad(key: str, value: Any, allowed: str) -> ConfigError:
        return ConfigError(f"{where}: study.{key}" if key else where, value, allowed)

    unknown_tables = sorted(set(data) - {"study"})
    if unknown_tables:
        raise bad("", unknown_tables[0], "one table, [study] (an unknown table)")
    if "study" not in data or not isinstance(data["study"], dict):
        raise bad("", "<file>", "a [study] table")
    st = data["study"]
    for k in st:
        if k not in KEYS:
            raise bad(k, st[k], f"one of the keys {sorted(KEYS)}")
    for k in REQUIRED:
        if k not in st:
            raise bad(k, None, "a value (the key is missing)")
    vals: dict[str, Any] = {}
    for k, typ in KEYS.items():
        if k not in st:
            continue
        v = st[k]
        if typ is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if isinstance(v, bool) or not isinstance(v, typ):
            raise bad(k, v, f"a {typ.__name__}")
        vals[k] = v
    for k in ("consent", "instructions", "open_question"):
        if not vals[k].strip():
            raise bad(k, vals[k], "some text")
        vals[k] = vals[k].strip()
    if vals["trials_per_condition"] < 1:
        raise bad("trials_per_condition", vals["trials_per_condition"], "an integer >= 1")
    if vals.get("practice_trials", 0) < 0:
        raise bad("practice_trials", vals["practice_trials"], "an integer >= 0")
    t = vals.get("trial_timeout_s", 120.0)
    if not math.isfinite(t) or not 5.0 <= t <= 1800.0:
        raise bad("trial_timeout_s", t, "a number of seconds from 5 to 1800")
    presets: dict[str, Preset] = dict(PRESETS)
    if "config" in vals:
        cfg = (p.parent / vals["config"]).resolve()
        vals["config"] = str(cfg)
        presets = load_presets(cfg)
    conds = vals["conditions"]
    if not conds or not all(isinstance(c, str) for c in conds) or len(set(conds)) != len(conds):
        raise bad("conditions", conds, "a list of preset names, each once")
    for c in conds:
        if c not in presets:
            raise bad("conditions", c, f"a preset name, one of {sorted(presets)}")
    pc = vals.get("practice_condition") or conds[-1]
    if pc not in presets:
        raise bad("practice_condition", pc, f"a preset name, one of {sorted(presets)}")
    vals["practice_condition"] = pc
    vals["conditions"] = tuple(conds)
    used = {c: presets[c] for c in (*conds, pc)}
    return Protocol(**vals, source=where, presets=used)


def participant_number(participant: str) -> int:
    """The number that ends a participant ID (P07 -> 7); a ConfigError otherwise."""
    m = PARTICIPANT_RE.fullmatch(participant) if isinstance(participant, str) else None
    if m is None or int(m.group(1)) < 1:
        raise ConfigError(
            "--participant", participant,
            "a pseudonym of up to 32 letters, digits, '-' or '_' ending in the participant number "
            ">= 1 (P07); never a name",
        )
    return int(m.group(1))


def condition_order(protocol: Protocol, number: int) -> tuple[str, ...]:
    """The conditions in participant ``number``'s order (Williams sequence (number - 1) mod
    len, as the simulated study's operator number - 1 in its first block)."""
    seqs = williams_sequences(len(protocol.conditions))
    return tuple(protocol.conditions[i] for i in seqs[(number - 1) % len(seqs)])
