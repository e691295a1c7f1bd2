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


def test_study_and_simulate_take_a_config(tmp_path):
    cfg = tmp_path / "my.toml"
    cfg.write_text("[A3]\nr_max_mm = 25.0\n\n[MINE]\nbase = \"A2\"\nr_min_mm = 4.0\n")
    out = tmp_path / "st"
    assert cli.main(["study", "--out", str(out), "--operators", "1", "--trials", "1", "--config", str(cfg)]) == 0
    meta = json.loads((out / "logs" / "A3_naive1_t1.json").read_text())
    assert meta["preset"]["r_max_mm"] == 25.0
    assert meta["log_every"] == 10  # the study's saved logs keep every 10th step by default
    from vfkit.presets import resolve_preset

    assert resolve_preset("MINE", cfg).r_min_mm == 4.0
    with pytest.raises(Exception, match="MINE2"):
        resolve_preset("MINE2", cfg)


def test_experiment_takes_a_config(tmp_path):
    cfg = tmp_path / "b2.toml"
    cfg.write_text("[B2]\nr_max_mm = 22.0\n")
    out = tmp_path / "ex"
    assert cli.main(["experiment", "--out", str(out), "--trials", "1", "--config", str(cfg)]) == 0
    meta = json.loads((out / "logs" / "B2_expert_t1.json").read_text())
    assert meta["preset"]["r_max_mm"] == 22.0


def test_log_every_below_one_is_refused_by_name(tmp_path, capsys):
    rc = cli.main(["study", "--out", str(tmp_path / "x"), "--operators", "1", "--trials", "1",
                   "--log-every", "0"])
    assert rc != 0
    assert "--log-every" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
