"""``study`` and ``experiment --conditions``: a study of a preset a --config file defines,
recorded in the summary; the file's presets the run does not use named in a warning; bad
names refused in one line."""

import csv
import json

import pytest

from vfkit import cli

CONFIG = """
[SPHERE]
base = "A3"
description = "A3 with a wider LVF cylinder"
r_max_mm = 22.0

[UNUSED]
base = "A2"
r_min_mm = 4.0
"""


def test_a_study_of_a_config_preset_has_its_rows(tmp_path, capsys):
    cfg = tmp_path / "sphere.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "st"
    args = ["study", "--out", str(out), "--operators", "1", "--trials", "1", "--config", str(cfg)]
    assert cli.main([*args, "--conditions", "SPHERE"]) == 0
    err = capsys.readouterr().err
    warn = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "[UNUSED]" in warn[0] and "[SPHERE]" not in warn[0], err
    assert "--conditions SPHERE,UNUSED" in warn[0]
    with open(out / "trials.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["condition"] for r in rows] == ["SPHERE"]
    meta = json.loads((out / "logs" / "SPHERE_naive1_t1.json").read_text())
    assert meta["preset"]["name"] == "SPHERE" and meta["preset"]["r_max_mm"] == 22.0
    design = json.loads((out / "summary.json").read_text())["design"]
    assert design["conditions"] == ["SPHERE"]
    assert design["presets"]["SPHERE"] == {"source": str(cfg), "description": "A3 with a wider LVF cylinder"}


def test_conditions_are_checked_before_anything_runs(tmp_path, capsys):
    cfg = tmp_path / "sphere.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "x"
    base = ["study", "--out", str(out), "--operators", "1", "--trials", "1"]
    for value, expect in (
        ("A2,SPHER", 'did you mean "SPHERE"'),
        ("A2,,A3", "no empty name"),
        ("A2,A2", "A2 is named twice"),
    ):
        assert cli.main([*base, "--config", str(cfg), "--conditions", value]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("vfkit: error: --conditions") and expect in err[0], err
    assert cli.main([*base, "--conditions", "SPHERE"]) == 2  # without the file: not a preset
    err = capsys.readouterr().err
    assert "built in; --config FILE" in err and "A1" in err
    assert not out.exists()


def test_reproduce_names_the_presets_it_will_not_run(tmp_path, capsys):
    from vfkit.cliutil import warn_unused_presets

    cfg = tmp_path / "sphere.toml"
    cfg.write_text(CONFIG + "\n[A3]\nr_max_mm = 21.0\n")
    assert warn_unused_presets("reproduce", str(cfg), ("A1", "A2", "A3", "B1", "B2")) == ["SPHERE", "UNUSED"]
    err = capsys.readouterr().err
    assert "vfkit reproduce: warning:" in err and "[SPHERE], [UNUSED]" in err and "[A3]" not in err
    assert warn_unused_presets("study", None, ("A1",)) == []


def test_the_library_refuses_an_unknown_condition(tmp_path):
    from vfkit.errors import ConfigError
    from vfkit.experiments.study import run_study

    with pytest.raises(ConfigError, match="Z9"):
        run_study(tmp_path, operators=1, trials=1, conditions=("A1", "Z9"), figures=False)
    with pytest.raises(ConfigError, match="each once"):
        run_study(tmp_path, operators=1, trials=1, conditions=("A1", "A1"), figures=False)
