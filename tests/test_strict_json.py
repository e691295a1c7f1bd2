"""Every JSON file a run writes is strict JSON (no NaN, Infinity or -Infinity, which Python's
json module writes by default and other readers refuse): over a reproduce-sized run (slow)
and, in CI, over a small study and the why-vfi run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def _refuse(name: str) -> float:
    raise ValueError(f"non-strict JSON constant {name}")


def strict_json_problems(root: Path) -> list[str]:
    bad = []
    files = sorted(root.rglob("*.json"))
    for f in files:
        try:
            json.loads(f.read_text(encoding="utf-8"), parse_constant=_refuse)
        except ValueError as exc:
            bad.append(f"{f.relative_to(root)}: {exc}")
    return bad


def _vfkit(*args: str) -> None:
    r = subprocess.run([sys.executable, "-m", "vfkit.cli", *args], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]


def test_a_small_run_writes_strict_json(tmp_path):
    _vfkit("study", "--out", str(tmp_path / "study"), "--operators", "1", "--trials", "1", "--jobs", "2")
    _vfkit("why-vfi", "--out", str(tmp_path / "why"))
    files = list(tmp_path.rglob("*.json"))
    assert len(files) >= 5, files
    assert not strict_json_problems(tmp_path)


@pytest.mark.slow
def test_a_reproduce_run_writes_strict_json(tmp_path):
    _vfkit("reproduce", "--out", str(tmp_path / "out"), "--jobs", "2")
    files = list((tmp_path / "out").rglob("*.json"))
    assert len(files) > 100, len(files)
    assert not strict_json_problems(tmp_path / "out")
