"""`vfkit presets` prints every preset under its own name, a gap between columns whatever
the names' lengths, and a unit in brackets only for a key that does not say it."""

from __future__ import annotations

import re
import string

import numpy as np

from vfkit import cli
from vfkit.presets import PRESETS, UNITS


def test_the_presets_table_has_each_name_apart_and_each_unit_once(tmp_path, capsys):
    rng = np.random.default_rng(4)
    long = "".join(rng.choice(list(string.ascii_uppercase), size=int(rng.integers(11, 18))))
    f = tmp_path / "mine.toml"
    f.write_text(f'[{long}]\nbase = "A3"\nr_max_mm = 25.0\n')
    assert cli.main(["presets", "--config", str(f)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == [*PRESETS, long]
    for line in lines[1:]:
        if not line.strip():
            break
        label = re.split(r"\s{2,}", line.strip())[0]
        key = label.split(" [")[0]
        assert not re.search(r"_(mm|mm_s|n) \[", label), label  # r_min_mm, not r_min_mm [mm]
        if key in UNITS and not re.search(r"_(mm|mm_s|n)$", key):
            assert label == f"{key} [{UNITS[key]}]", label
        assert len(line.split()) == len(PRESETS) + 2 + label.count(" "), line  # the label, a value each
