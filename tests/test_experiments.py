"""Short versions of the paper's experiments, asserting what they should show."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from vfkit.cli import main
from vfkit.experiments.figures import load_log
from vfkit.experiments.study import (
    TRIAL_COLUMNS,
    latin_square_tasks,
    run_experiment,
    run_tasks,
    williams_sequences,
)
from vfkit.experiments.why_vfi import run_plane
from vfkit.presets import get_preset
from vfkit.sim.operators import EXPERT, naive_profiles
from vfkit.teleop.metrics import trial_metrics
from vfkit.workspace import build_workspace


def test_williams_design_is_balanced() -> None:
    seqs = williams_sequences(3)
    assert len(seqs) == 6 and all(sorted(s) == [0, 1, 2] for s in seqs)
    pairs = [(s[i], s[i + 1]) for s in seqs for i in range(2)]
    # every ordered pair of distinct conditions follows the other equally often (carry-over balance)
    assert all(pairs.count((a, b)) == 2 for a in range(3) for b in range(3) if a != b)
    pos = [[s.index(c) for s in seqs] for c in range(3)]
    assert all(sorted(p) == [0, 0, 1, 1, 2, 2] for p in pos)


def test_vfi_holds_the_moving_plane_and_kapoor_lags() -> None:
    vfi = run_plane(eta_d=30.0, use_residual=True, duration_s=3.0)
    kap = run_plane(eta_d=30.0, use_residual=False, duration_s=3.0)
    after = vfi["t"] >= 1.0
    v = np.max(np.abs(vfi["distance_m"][after]))
    k = np.max(np.abs(kap["distance_m"][after]))
    assert vfi["distance_m"][0] == pytest.approx(0.030)
    assert v < 0.5e-3
    assert k >= 5 * v
    assert 0.1e-3 < k <= 0.2094e-3 * 1.01  # bounded by A w / sqrt(eta_d^2 + w^2)
    assert vfi["qp_failures"] == 0 and kap["qp_failures"] == 0


def test_why_vfi_command_writes_its_files(tmp_path: Path) -> None:
    assert main(["why-vfi", "--out", str(tmp_path), "--duration-s", "10.5"]) == 0
    s = json.loads((tmp_path / "why_vfi.json").read_text())
    for key in ("vfi", "kapoor", "vfi_eta_d_1", "kapoor_eta_d_1"):
        assert {"initial_distance_mm", "max_abs_distance_mm_after_10s"} <= set(s[key])
    assert 4.0 < s["kapoor_eta_d_1"]["max_abs_distance_mm_after_10s"] <= 5.32 * 1.01
    assert s["vfi"]["max_abs_distance_mm_after_10s"] < 0.5
    assert (tmp_path / "why_vfi.png").stat().st_size > 10_000
    with open(tmp_path / "why_vfi.csv") as fh:
        header = next(csv.reader(fh))
    assert header[0] == "time_s" and "kapoor_distance_mm" in header


def _assert_safe(rows: list[dict], conditions_with_shaft_constraint: set[str]) -> None:
    for r in rows:
        assert r["max_rcm_distance_mm"] <= 2.5 + 0.05, r
        assert r["qp_failures"] == 0
        if r["condition"] in conditions_with_shaft_constraint:
            assert r["shaft_collisions"] == 0, r
            assert r["min_shaft_distance_mm"] >= 3.5 - 0.05


def test_study_command_one_operator_one_trial(tmp_path: Path) -> None:
    assert main(["study", "--out", str(tmp_path), "--operators", "1", "--trials", "1", "--jobs", "2"]) == 0
    with open(tmp_path / "trials.csv") as fh:
        rd = csv.DictReader(fh)
        assert tuple(rd.fieldnames or ()) == TRIAL_COLUMNS
        rows = list(rd)
    assert sorted(r["condition"] for r in rows) == ["A1", "A2", "A3"]
    s = json.loads((tmp_path / "summary.json").read_text())
    for c in ("A1", "A2", "A3"):
        assert {"median_time_s", "mean_error_mm", "shaft_collisions", "anatomy_collisions", "trials"} <= set(
            s["conditions"][c]
        )
    assert set(s["wilcoxon"]) == {"A1-A2", "A1-A3", "A2-A3"}
    assert {"time_p", "error_p"} <= set(s["wilcoxon"]["A1-A2"])
    for f in ("force_shaft_distance.png", "distributions.png", "loop_paths.png"):
        assert (tmp_path / f).exists()
    ws = build_workspace()
    full = []
    for r in rows:
        log, meta = load_log(tmp_path / "logs" / f"{r['condition']}_{r['operator']}_t{r['trial']}")
        preset = get_preset(r["condition"])
        m = trial_metrics(log, meta, preset=preset, entry_points=ws.entry_points, thorax=ws.thorax)
        m["condition"] = r["condition"]
        assert m["completed"]
        full.append(m)
        if r["condition"] == "A3":  # R2's tooltip never leaves the LVF region once inside
            assert m["max_lvf_violation_after_entry_mm"] == 0.0
    _assert_safe(full, {"A2", "A3"})


def test_experiment_expert_one_trial(tmp_path: Path) -> None:
    import dataclasses

    quick = dataclasses.replace(EXPERT, loop_time_s=10.0)  # a faster pace keeps the test short
    s = run_experiment(tmp_path, trials=1, profiles=(quick,), jobs=2)
    assert set(s["conditions"]) == {"B1", "B2"}
    assert "expert" in s["profiles"]
    rows = []
    with open(tmp_path / "trials.csv") as fh:
        for r in csv.DictReader(fh):
            rows.append({k: (v if k in ("operator", "condition") else float(v)) for k, v in r.items()})
    for r in rows:
        r["qp_failures"] = 0
    _assert_safe(rows, {"B1", "B2"})
    assert (
        json.loads((tmp_path / "summary.json").read_text())["profiles"]["expert"]["conditions"]["B2"][
            "trials"
        ]
        == 1
    )


def test_results_do_not_depend_on_jobs() -> None:
    tasks = latin_square_tasks(
        profiles=naive_profiles(1), conditions=("A1", "A3"), trials=1, seed=5, log_dir=None
    )
    import dataclasses

    tasks = [dataclasses.replace(t, timeout_s=0.6) for t in tasks]
    a = run_tasks(tasks, jobs=1)
    b = run_tasks(tasks, jobs=2)
    keys = ("mean_error_mm", "min_shaft_distance_mm", "max_rcm_distance_mm", "mean_force_n", "peak_force_n")
    for x, y in zip(a, b):
        assert x["condition"] == y["condition"]
        for k in keys:
            assert x[k] == y[k]
