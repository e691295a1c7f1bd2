"""Every script in examples/ runs (as a user would run it) and says what it shows."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.py"))


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(script, tmp_path):
    args = [sys.executable, str(script)] + ([str(tmp_path / "out")] if script.name == "replay_master_csv.py" else [])
    r = subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip(), "an example prints what it shows"


def test_there_are_examples():
    assert len(EXAMPLES) >= 3
