"""What a study prints and its paired tests: too few pairs give no p-value ("n/a", null in
summary.json), never a p of 1.0 that reads as a finding; the printed summary is a table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vfkit.experiments.commands import summary_table
from vfkit.experiments.study import MIN_WILCOXON_PAIRS, paired_wilcoxon


def _rows(rng: np.random.Generator, operators: int, trials: int) -> list[dict]:
    rows = []
    for o in range(operators):
        for t in range(trials):
            base = rng.uniform(10.0, 16.0)
            for c, shift in (("A1", 0.0), ("A2", rng.normal(-0.5, 0.3)), ("A3", rng.normal(-0.8, 0.3))):
                rows.append({
                    "operator": f"naive{o + 1}", "trial": t + 1, "condition": c,
                    "completion_time_s": base + shift, "mean_error_mm": rng.uniform(1.0, 3.0),
                })
    return rows


@pytest.mark.parametrize("seed", range(4))
def test_too_few_pairs_give_no_p_value_and_enough_give_one(seed):
    rng = np.random.default_rng(seed)
    operators, trials = int(rng.integers(1, 4)), int(rng.integers(1, 3))
    rows = _rows(rng, operators, trials)
    w = paired_wilcoxon(rows, "A1", "A3")
    assert w["pairs"] == operators * trials
    for key in ("time_p", "error_p"):
        if w["pairs"] < MIN_WILCOXON_PAIRS:
            assert math.isnan(w[key]), w
        else:
            assert 0.0 < w[key] <= 1.0, w


def test_the_printed_summary_is_a_table_with_n_a_for_one_pair():
    rng = np.random.default_rng(9)
    rows = _rows(rng, 1, 1)
    conds = ["A1", "A2", "A3"]
    s = {  # the keys vfkit.experiments.study.condition_summary gives a real run
        "conditions": {c: {"trials": 1, "completed": 1, "median_time_s": 13.2, "mean_error_mm": 1.7,
                           "min_shaft_distance_mm": 3.5, "shaft_collisions": 0, "anatomy_collisions": 0,
                           "peak_force_n": 0.5, "qp_failures": 0} for c in conds},
        "wilcoxon": {f"{a}-{b}": paired_wilcoxon(rows, a, b) for i, a in enumerate(conds) for b in conds[i + 1:]},
    }
    text = summary_table(s, "out/x")
    lines = text.splitlines()
    assert lines[0].split()[:3] == ["condition", "trials", "done"]
    assert [ln.split()[0] for ln in lines[1:4]] == ["A1", "A2", "A3"]
    assert "A1-A3: 1 pair, time p = n/a, error p = n/a" in text
    assert "{" not in text and len(lines) < 12
    assert lines[-1] == "all numbers: out/x/summary.json; every trial: out/x/trials.csv"


@pytest.mark.parametrize("seed", range(3))
def test_the_loop_path_caption_says_when_its_one_trial_ranks_otherwise_than_all(seed):
    from vfkit.experiments.report import loop_paths_caption

    rng = np.random.default_rng(seed)
    rows = _rows(rng, int(rng.integers(2, 5)), int(rng.integers(2, 4)))
    first = {c: next(r for r in rows if r["condition"] == c) for c in ("A1", "A2", "A3")}
    first["A1"]["mean_error_mm"] = 2.3
    first["A2"]["mean_error_mm"], first["A3"]["mean_error_mm"] = 1.58, 1.71  # this trial: A3 worse
    for r in rows[3:]:  # every other trial: A3 better than A2
        r["mean_error_mm"] = {"A1": 2.5, "A2": 1.6, "A3": 1.2}[r["condition"]]
    text = loop_paths_caption(rows, ["A1", "A2", "A3"])
    assert "naive1's trial 1 in each condition" in text and "A2 1.58 mm, A3 1.71 mm" in text
    assert "ranks the conditions A2 < A3 < A1" in text and "ranks them A3 < A2 < A1" in text, text
    first["A3"]["mean_error_mm"] = 1.0  # now the one trial agrees with the means: no such sentence
    assert "ranks" not in loop_paths_caption(rows, ["A1", "A2", "A3"])
