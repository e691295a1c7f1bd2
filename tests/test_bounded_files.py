"""Bounded input: a master CSV past its row or size limit, a TOML or JSON file
nested too deep, participant IDs matched whole and ASCII only, a damaged saved result: one
line and exit status 2 (or the trial run again), never a traceback or a MemoryError."""

from __future__ import annotations

import json
import random
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from vfkit.cli import main
from vfkit.errors import ConfigError, InputFormatError
from vfkit.fileio import MAX_NESTING, loads_bounded, read_json, read_toml
from vfkit.sim import master_csv
from vfkit.sim.master_csv import OPTIONAL, REQUIRED, read_master_csv


def _rows(n: int, rng: random.Random) -> str:
    t = 0.0
    out = []
    for _ in range(n):
        t += rng.uniform(5e-4, 2e-3)
        out.append(",".join([repr(t)] + ["0", "0", "0", "1", "0", "0", "0"] * 2 + ["0", "0"]))
    return ",".join(REQUIRED + OPTIONAL) + "\n" + "\n".join(out) + "\n"


def _one_line(err: str, *phrases: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("vfkit: error: ") and all(p in lines[0] for p in phrases), err


def test_a_master_csv_past_its_row_or_size_limit_is_one_line(tmp_path, monkeypatch, capsys):
    rng = random.Random(5)
    n = rng.randint(30, 60)
    p = tmp_path / "m.csv"
    p.write_text(_rows(n, rng))
    assert len(read_master_csv(p, max_rows=n).t) == n
    with pytest.raises(InputFormatError, match=f"{n + 1} lines: more than {n - 1} data rows") as e:
        read_master_csv(p, max_rows=n - 1)  # refused before any row is parsed
    assert e.value.line == 0
    monkeypatch.setattr(master_csv, "MAX_ROWS", n - 1)
    argv = ["simulate", "--preset", "A3", "--master-csv", str(p), "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    _one_line(capsys.readouterr().err, str(p), "data rows", "split the recording")
    monkeypatch.setattr(master_csv, "MAX_ROWS", 10 * n)
    monkeypatch.setattr(master_csv, "MAX_BYTES", p.stat().st_size - 1)
    assert main(argv) == 2
    _one_line(capsys.readouterr().err, str(p), f"has {p.stat().st_size} bytes")
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


@pytest.mark.slow
def test_simulate_on_a_ten_million_row_master_csv_stays_small(tmp_path):
    """10^7 rows (2.8 h at 1 kHz, ~430 MB): refused in one line (its lines counted before any
    row is parsed), the process's peak memory under 1.5 GB."""
    p = tmp_path / "big.csv"
    zeros = ",0,0,0,1,0,0,0,0,0,0,1,0,0,0,0,0\n"
    with p.open("w") as fh:
        fh.write(",".join(REQUIRED + OPTIONAL) + "\n")
        for b in range(100):
            fh.write("".join(f"{k}e-3{zeros}" for k in range(b * 100_000 + 1, (b + 1) * 100_000 + 1)))
    r = subprocess.run([sys.executable, "-m", "vfkit.cli", "simulate", "--preset", "A3", "--master-csv", str(p),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=900)
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    assert r.returncode == 2, r.stderr
    _one_line(r.stderr, str(p), f"more than {master_csv.MAX_ROWS} data rows")
    assert peak_mb < 1536, peak_mb


def _deep(kind: str, depth: int) -> str:
    if kind == "toml":
        return "x = " + "[" * depth + "]" * depth + "\n"
    return "[" * depth + "]" * depth


@pytest.mark.parametrize("depth", [MAX_NESTING + 1, 50_000])
def test_a_file_nested_too_deep_is_one_line(tmp_path, capsys, depth):
    t = tmp_path / "deep.toml"
    t.write_text(_deep("toml", depth))
    with pytest.raises(ConfigError, match="nested at most"):
        read_toml(t)
    assert main(["presets", "--config", str(t)]) == 2
    _one_line(capsys.readouterr().err, str(t), "nested at most")
    j = tmp_path / "deep.json"
    j.write_text(_deep("json", 2 * depth))
    with pytest.raises(InputFormatError, match="nested at most"):
        read_json(j)
    with pytest.raises(ConfigError, match="nested at most"):
        loads_bounded(_deep("json", 2 * depth), what="a body")
    ok = tmp_path / "ok.json"
    ok.write_text(_deep("json", MAX_NESTING))
    assert read_json(ok) is not None


def test_participant_ids_are_matched_whole_and_ascii_only():
    from vfkit.userstudy.protocol import participant_number

    rng = random.Random(11)
    for _ in range(200):
        n = rng.randint(1, 999)
        pid = rng.choice(["P", "p", "S-", "lab_", ""]) + f"{n:0{rng.randint(1, 4)}d}"
        assert participant_number(pid) == n
        bad = rng.choice([pid + "\n", pid + " ", " " + pid, pid + "\r", pid.replace(str(n)[-1], "\u0661"),
                          pid + "\u0663", "P\uff11", pid + "\x00"])
        with pytest.raises(ConfigError, match="--participant"):
            participant_number(bad)


def test_a_damaged_saved_result_is_run_again_not_a_key_error(tmp_path, capsys):
    from vfkit.experiments import study

    out = tmp_path / "s"
    argv = dict(operators=1, trials=1, seed=1, jobs=1, conditions=("A3",))
    study.run_study(out, **argv)
    res = sorted(out.rglob("*.result.json"))
    assert res
    data = json.loads(res[0].read_text())
    del data["row"]["operator"]
    res[0].write_text(json.dumps(data))
    s = study.run_study(out, resume=True, **argv)  # reruns that trial, no KeyError
    assert json.loads(res[0].read_text())["row"]["operator"]
    assert s["conditions"]
    data = json.loads(res[0].read_text())
    del data["row"]["operator"]
    res[0].write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["study", "--analyse", str(out)]) == 2  # --analyse: one line naming the file
    _one_line(capsys.readouterr().err, f"{res[0]}: row.operator")
    res[0].write_text("[" * 100_000 + "]" * 100_000)
    assert main(["study", "--analyse", str(out)]) == 2
    _one_line(capsys.readouterr().err, str(res[0]), "nested at most")


def test_a_command_that_only_lists_imports_no_plugin(tmp_path, capsys):
    """``vfkit presets --config`` lists a file's presets without running its ``plugins``
    (a constraint of a type only they register is listed, unchecked); a command that uses
    the presets does import them."""
    marker = tmp_path / "ran"
    (tmp_path / "vfkit_plugin_marker.py").write_text(f"open({str(marker)!r}, 'w').write('x')\n")
    cfg = tmp_path / "c.toml"
    cfg.write_text('plugins = ["vfkit_plugin_marker.py"]\n\n[BALL]\nbase = "A3"\n\n[[BALL.constraints]]\n'
                   'type = "some_plugin_type"\narm = 2\n')
    assert main(["presets", "--config", str(cfg)]) == 0
    out = capsys.readouterr().out
    assert "BALL" in out and "some_plugin_type" in out
    assert not marker.exists()
    from vfkit.presets import load_presets

    with pytest.raises(ConfigError, match="some_plugin_type"):
        load_presets(cfg)  # a command that uses the presets imports the plugins (no such type here)
    assert marker.exists()


def test_the_docs_say_plugins_are_code():
    text = (Path(__file__).parent.parent / "docs" / "toml.md").read_text()
    assert "plugins" in text and "runs" in text.lower() and "code" in text.lower()


def test_security_page_is_in_the_docs_nav():
    root = Path(__file__).parent.parent
    assert "security.md" in (root / "mkdocs.yml").read_text()
    text = (root / "docs" / "security.md").read_text()
    for word in ("token", "Origin", "Host", "--allow-remote", "viewer", "Foxglove"):
        assert word in text, word


def test_a_repeated_safety_event_is_logged_once_a_second_with_a_count(caplog):
    import logging

    from vfkit.safety.guard import LOG_EVERY_S, EventLog, SafetyEvent

    rng = random.Random(9)
    ev = EventLog()
    n = rng.randint(2500, 3500)
    with caplog.at_level(logging.WARNING, logger="vfkit.safety"):
        for k in range(n):  # a NaN master pose held at 1 kHz, and a second kind now and then
            ev.add(SafetyEvent(k * 1e-3, 0, "non-finite pose", "held"))
            if k % 700 == 0:
                ev.add(SafetyEvent(k * 1e-3, 1, "jump", ""))
    lines = [r.getMessage() for r in caplog.records if "non-finite pose" in r.getMessage()]
    assert len(lines) == int((n - 1) * 1e-3 / LOG_EVERY_S) + 1  # one a second of event time
    assert all("more like it not logged" in ln for ln in lines[1:]) and "999 more" in lines[1]
    assert ev.counts["non-finite pose"] == n and ev.total == n + len(range(0, n, 700))
    want, last = 0, -9.0  # every 0.7 s: logged when a second has passed since the last logged one
    for k in range(0, n, 700):
        if k * 1e-3 - last >= LOG_EVERY_S:
            want, last = want + 1, k * 1e-3
    assert sum("jump" in r.getMessage() for r in caplog.records) == want


def test_a_full_disk_at_the_figure_stage_is_one_line_and_keeps_what_was_written(tmp_path, monkeypatch, capsys):
    """The figure's writer fails as PIL does on a full disk (an OSError naming no file): one
    line naming the figure, exit 1, no half-written figure, the data files written before it
    kept."""
    import errno

    from matplotlib.figure import Figure

    def full(self, fname, *a, **k):  # PIL writes a part, then the disk is full
        with open(fname, "wb") as fh:
            fh.write(b"\x89PNG partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", full)
    out = tmp_path / "w"
    assert main(["why-vfi", "--out", str(out), "--duration-s", "1"]) == 1
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and "why-vfi" not in ln.split(":")[0]]
    assert len([ln for ln in lines if ln.startswith("vfkit: error:")]) == 1 and "Traceback" not in err, err
    assert f"{out / 'why_vfi.png'}: No space left on device" in err
    assert (out / "why_vfi.csv").is_file() and (out / "why_vfi.json").is_file()  # kept
    assert not (out / "why_vfi.png").exists() and not list(out.glob(".why_vfi.png.*"))  # no partial figure
