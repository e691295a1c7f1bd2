"""One error style for every command family: a bad input is one line on stderr, exit 2, no
traceback, naming the file and the key (or the option) as the user wrote them, the value,
what is allowed and, for a near miss, the nearest allowed name. The misspellings are drawn
from the loaders' own key lists."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from vfkit import cli

ROOT = Path(__file__).resolve().parents[1]


def _near_miss(rng: np.random.Generator, word: str) -> str:
    """``word`` with two neighbouring letters swapped or one dropped (still close to it)."""
    k = int(rng.integers(1, len(word) - 1))
    if rng.random() < 0.5 and word[k] != word[k + 1]:
        return word[:k] + word[k + 1] + word[k] + word[k + 2:]
    return word[:k] + word[k + 1:]


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _key_error(capsys, argv: list[str], *, file: Path, key: str, value: str, meant: str) -> str:
    assert cli.main(argv) == 2, argv
    line = _one_line(capsys)
    assert line.startswith("vfkit: error: "), line
    assert str(file) in line and key in line and value in line, line
    assert f'did you mean "{meant}"?' in line, line
    return line


def _keys(name: str) -> list[str]:
    from vfkit.presets import Preset
    from vfkit.ros2 import config as ros2
    from vfkit.sweep import spec
    from vfkit.workspace import keys as w

    return {
        "preset": sorted(f.name for f in __import__("dataclasses").fields(Preset) if len(f.name) > 5),
        "arm": sorted(k for k in w._ARM_KEYS if len(k) > 5),
        "ros2": sorted(k for k in ros2._KEYS if len(k) > 5),
        "sweep": sorted(k for k in spec.TOP_KEYS if len(k) > 5),
    }[name]


@pytest.mark.parametrize("seed", [0, 1])
def test_toml_loaders_name_the_file_the_key_the_value_and_the_nearest_key(tmp_path, capsys, seed):
    rng = np.random.default_rng(seed)

    def pick(family: str) -> tuple[str, str]:
        import difflib

        keys = _keys(family)
        for _ in range(50):
            good = str(rng.choice(keys))
            bad = _near_miss(rng, good)
            if bad not in keys and difflib.get_close_matches(bad, keys, n=1) == [good]:
                return good, bad
        raise AssertionError(f"no near miss found among {keys}")

    good, bad = pick("preset")  # a preset table (vfkit presets --config)
    f = tmp_path / "presets.toml"
    f.write_text(f"[A3]\n{bad} = 1\n")
    _key_error(capsys, ["presets", "--config", str(f)], file=f, key=f"[A3].{bad}", value="1", meant=good)

    good, bad = pick("arm")  # a workspace arm table (--workspace)
    f = tmp_path / "ws.toml"
    f.write_text(f"[workspace.R2]\n{bad} = 7\n")
    _key_error(capsys, ["presets", "--workspace", str(f)], file=f, key=f"R2.{bad}", value="7", meant=good)

    good, bad = pick("ros2")  # the [ros2] table (vfkit ros2 ... --config)
    f = tmp_path / "ros2.toml"
    f.write_text(f"[ros2]\n{bad} = 3\n")
    _key_error(capsys, ["ros2", "fake-robot", "--config", str(f), "--seconds", "0.01"],
               file=f, key=f"[ros2].{bad}", value="3", meant=good)

    good, bad = pick("sweep")  # a sweep spec's top level
    f = tmp_path / "spec.toml"
    f.write_text(f'{bad} = 2\nconditions = ["A3"]\n[operators]\nn = 1\n')
    _key_error(capsys, ["sweep", str(f), "--out", str(tmp_path / "sw")], file=f, key=bad, value="2", meant=good)


def test_a_toml_syntax_error_is_file_colon_line(tmp_path, capsys):
    rng = np.random.default_rng(3)
    n_ok = int(rng.integers(1, 6))
    f = tmp_path / "syntax.toml"
    f.write_text("[A3]\n" + "".join(f"eta_d = {i}.0\n" if i == 0 else f"# line {i}\n" for i in range(n_ok))
                 + "r_max_mm 25\n")
    assert cli.main(["presets", "--config", str(f)]) == 2
    line = _one_line(capsys)
    assert re.fullmatch(rf"vfkit: error: {re.escape(str(f))}:{n_ok + 2}: .+ \(not valid TOML\)", line), line


def test_a_joint_list_of_the_wrong_length_is_named_as_written_in_degrees(tmp_path, capsys):
    rng = np.random.default_rng(5)
    panda = ROOT / "examples" / "robots" / "panda.urdf"
    vals = [int(v) for v in rng.integers(-90, -5, size=int(rng.integers(2, 6)))]
    f = tmp_path / "ws.toml"
    f.write_text(f'[workspace.R1]\nurdf = "{panda}"\nbase_link = "panda_link0"\ntip_link = "panda_link8"\n'
                 f"q_min_deg = {vals}\n")
    assert cli.main(["presets", "--workspace", str(f)]) == 2
    line = _one_line(capsys)
    assert f"R1.q_min_deg = {[float(v) for v in vals]}" in line and "7 finite values" in line, line


@pytest.mark.parametrize(("argv", "option", "value"), [
    (["export", "x.npz", "--to", "out.bag"], "--to", "'out.bag'"),
    (["render", "x.npz", "--out", "out.avi"], "--out", "'out.avi'"),
    (["study", "--out", "o", "--conditions", "A3,A9"], "--conditions", "'A9'"),
    (["sweep", "--out", "o"], "SPEC", "None"),
])
def test_options_are_named_as_written_with_their_value(tmp_path, capsys, monkeypatch, argv, option, value):
    monkeypatch.chdir(tmp_path)
    assert cli.main(argv) == 2
    line = _one_line(capsys)
    assert line.startswith(f"vfkit: error: {option} = {value} is not allowed: "), line
