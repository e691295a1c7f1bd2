"""Small CLI promises: --version, and JSON outputs that standard readers accept (no NaN)."""

import json

import pytest

from vfkit import cli
from vfkit.fileio import json_safe, write_json


def _strict(text):
    def refuse(c):
        raise ValueError(f"non-standard JSON constant {c}")

    return json.loads(text, parse_constant=refuse)


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("vfkit ")


def test_json_written_is_standard_with_the_reason_beside_a_null(tmp_path):
    write_json(tmp_path / "a.json", {"x": float("nan"), "y": [1.0, float("inf")], "z": 2})
    d = _strict((tmp_path / "a.json").read_text())
    assert d["x"] is None and "not a number" in d["x_note"] and d["y"] == [1.0, None] and d["z"] == 2
    assert json_safe({"k": 1.5}) == {"k": 1.5}


def test_why_vfi_short_run_writes_standard_json(tmp_path):
    assert cli.main(["why-vfi", "--out", str(tmp_path), "--duration-s", "2"]) == 0
    d = _strict((tmp_path / "why_vfi.json").read_text())
    assert d["vfi"]["max_abs_distance_mm_after_10s"] is None  # 2 s < 10 s: undefined, said so
    assert "max_abs_distance_mm_after_10s_note" in d["vfi"]
