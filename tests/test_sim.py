"""Simulated operators, the teleoperation loop, metrics, and the master-CSV replay."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vfkit.cli import main
from vfkit.errors import InputFormatError
from vfkit.presets import get_preset
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.master_csv import REQUIRED, read_master_csv
from vfkit.sim.operators import EXPERT, INTERMEDIATE, naive_profiles
from vfkit.teleop.metrics import line_point_distances, segment_distances


def test_naive_profiles_are_seeded_and_distinct() -> None:
    a = naive_profiles(6, seed=3)
    b = naive_profiles(6, seed=3)
    assert a == b
    assert len({p.name for p in a}) == 6
    assert len({p.hand_stiffness_n_per_m for p in a}) == 6
    assert naive_profiles(6, seed=4) != a
    for p in a:
        assert 8.0 <= p.tremor_freq_hz <= 12.0
        assert 0.15 <= p.reaction_delay_s <= 0.25
    # the expert holds the master more softly (paper's conjecture)
    assert EXPERT.hand_stiffness_n_per_m < INTERMEDIATE.hand_stiffness_n_per_m
    assert EXPERT.hand_stiffness_n_per_m < min(p.hand_stiffness_n_per_m for p in a)


def test_segment_distance_matches_brute_force() -> None:
    rng = np.random.default_rng(1)
    p0, p1, q0, q1 = (rng.normal(size=(50, 3)) for _ in range(4))
    d = segment_distances(p0, p1, q0, q1)
    s = np.linspace(0, 1, 401)
    for k in range(50):
        a = p0[k] + s[:, None] * (p1[k] - p0[k])
        b = q0[k] + s[:, None] * (q1[k] - q0[k])
        brute = np.min(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2))
        assert d[k] <= brute + 1e-12
        assert d[k] >= brute - 5e-3
    # parallel segments
    assert segment_distances(
        np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.array([[0.5, 1.0, 0]]), np.array([[2.0, 1.0, 0]])
    )[0] == pytest.approx(1.0)
    assert (
        line_point_distances(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), np.array([3.0, 4.0, 7.0]))[0] == 5.0
    )


def test_the_shaft_metric_and_the_shaft_constraint_agree() -> None:
    """segment_distances (the collision metric) is the square root of the segment_segment
    row's D, near-parallel shafts included: one closest-points routine, one threshold."""
    from vfkit.rowtypes import segment_segment

    rng = np.random.default_rng(2)
    t1, t2 = rng.normal(scale=0.05, size=(40, 3)), rng.normal(scale=0.05, size=(40, 3))
    l1 = rng.normal(size=(40, 3))
    l2 = rng.normal(size=(40, 3))
    l2[:20] = l1[:20] + rng.normal(scale=1e-8, size=(20, 3))  # sin^2 about 1e-16: near parallel
    l1 /= np.linalg.norm(l1, axis=1)[:, None]
    l2 /= np.linalg.norm(l2, axis=1)[:, None]
    L = 0.25
    d = segment_distances(t1 - L * l1, t1, t2 - L * l2, t2)
    for k in range(40):
        ga = (*t1[k], *l1[k], *np.cross(t1[k], l1[k]), *(t1[k] - L * l1[k]))
        gb = (*t2[k], *l2[k], *np.cross(t2[k], l2[k]), *(t2[k] - L * l2[k]))
        D = segment_segment.ROW.evaluate(ga, gb, L, L, (), 0, 0.0)[0]
        assert d[k] == pytest.approx(np.sqrt(D), rel=1e-9, abs=1e-15), k


def test_short_trial_is_reproducible_and_logs_survive_a_failure(tmp_path: Path) -> None:
    spec = TrialSpec(
        preset=get_preset("A3"),
        profile=naive_profiles(1)[0],
        seed=11,
        timeout_s=0.4,
        log_path=str(tmp_path / "a"),
    )
    r1 = run_trial(spec)
    r2 = run_trial(TrialSpec(preset=get_preset("A3"), profile=naive_profiles(1)[0], seed=11, timeout_s=0.4))
    assert np.array_equal(r1["log"]["tip2"], r2["log"]["tip2"])
    assert (tmp_path / "a.npz").exists() and (tmp_path / "a.json").exists()
    assert r1["meta"]["steps"] == 400
    calls = {"n": 0}

    def source(t: float, tele: object) -> bool:
        calls["n"] += 1
        if calls["n"] > 50:
            raise RuntimeError("device lost")
        return True

    with pytest.raises(RuntimeError):
        run_trial(
            TrialSpec(preset=get_preset("A1"), profile=None, seed=0, log_path=str(tmp_path / "b")),
            master_source=source,
            duration_s=1.0,
        )
    with np.load(tmp_path / "b.npz") as z:
        assert len(z["t"]) == 50


def _write_csv(path: Path, rows: list[list[str]], header: list[str] | None = None) -> None:
    hdr = header if header is not None else list(REQUIRED) + ["m1_clutch", "m2_clutch"]
    path.write_text("\n".join([",".join(hdr)] + [",".join(r) for r in rows]) + "\n")


def _good_rows(n: int = 300, dt: float = 1e-3) -> list[list[str]]:
    rows = []
    for k in range(n):
        t = k * dt
        m1 = [-0.10, 0.0, 0.0, 1, 0, 0, 0]
        m2 = [0.10 + 0.004 * np.sin(2 * np.pi * t), 0.002 * t, 0.0, 1, 0, 0, 0]
        rows.append([f"{t:.4f}"] + [f"{v:.6f}" for v in m1 + m2] + ["0", "1" if 0.1 < t < 0.15 else "0"])
    return rows


def test_simulate_command_replays_a_master_csv(tmp_path: Path) -> None:
    csv_path = tmp_path / "m.csv"
    _write_csv(csv_path, _good_rows())
    rec = read_master_csv(csv_path)
    assert rec.position.shape == (2, 300, 3) and rec.clutch[1].any()
    out = tmp_path / "out"
    assert main(["simulate", "--preset", "A3", "--master-csv", str(csv_path), "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    for key in (
        "min_shaft_distance_mm",
        "max_rcm_distance_mm",
        "max_lvf_violation_mm",
        "joint_limit_violations",
        "qp_failures",
        "nonfinite_outputs",
        "mean_error_mm",
    ):
        assert key in m
    assert len(m["max_rcm_distance_mm"]) == 2
    assert max(m["max_rcm_distance_mm"]) <= 2.55
    assert m["max_lvf_violation_mm"] == 0.0
    assert m["qp_failures"] == 0 and m["nonfinite_outputs"] == 0 and m["joint_limit_violations"] == 0
    assert (out / "trial.npz").exists()


@pytest.mark.parametrize(
    "kind, reason",
    [
        ("missing", "missing column 'm2_qz'"),
        ("nan", "not finite"),
        ("backwards", "does not increase"),
        ("quat", "unit quaternion"),
        ("text", "is not a number"),
        ("clutch", "must be 0 or 1"),
    ],
)
def test_malformed_master_csv_is_refused(tmp_path: Path, kind: str, reason: str) -> None:
    rows = _good_rows(10)
    header = None
    line = 5
    if kind == "missing":
        header = [c for c in list(REQUIRED) + ["m1_clutch", "m2_clutch"] if c != "m2_qz"]
        line = 1
    elif kind == "nan":
        rows[3][2] = "nan"
    elif kind == "backwards":
        rows[3][0] = "0.0005"
    elif kind == "quat":
        rows[3][4] = "0.9"
    elif kind == "text":
        rows[3][9] = "abc"
    elif kind == "clutch":
        rows[3][15] = "2"
    p = tmp_path / "bad.csv"
    _write_csv(p, rows, header)
    with pytest.raises(InputFormatError) as ei:
        read_master_csv(p)
    assert ei.value.line == line
    assert reason in ei.value.reason
    assert ei.value.path == str(p)
    # the CLI reports it as an error (exit 2), not a traceback
    assert main(["simulate", "--preset", "A1", "--master-csv", str(p), "--out", str(tmp_path / "o")]) == 2


def _plate(path: Path, center_mm: np.ndarray, half_mm: float) -> None:
    c = center_mm
    v = [c + [-half_mm, -half_mm, 0], c + [half_mm, -half_mm, 0], c + [half_mm, half_mm, 0], c + [-half_mm, half_mm, 0]]
    lines = [f"v {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}" for p in v] + ["f 1 2 3", "f 1 3 4"]
    path.write_text("\n".join(lines) + "\n")


def test_simulate_with_a_user_anatomy_mesh(tmp_path: Path) -> None:
    """--anatomy-mesh: collisions are measured against the user's mesh (here a plate that
    R1's shaft passes through, then one far away)."""
    from vfkit.workspace import build_workspace

    ws = build_workspace()
    s1 = ws.robots[0].state(ws.q0[:6])
    crossing = s1.t - 0.020 * s1.l  # a point on R1's shaft, 20 mm behind its tip
    csv_path = tmp_path / "m.csv"
    _write_csv(csv_path, _good_rows(200))
    results = {}
    for name, center in (("through", crossing), ("far", crossing + [0.0, 0.0, 0.03])):
        mesh = tmp_path / f"{name}.obj"
        _plate(mesh, center * 1e3, 4.0)
        out = tmp_path / name
        args = ["simulate", "--preset", "A2", "--master-csv", str(csv_path), "--out", str(out)]
        assert main([*args, "--anatomy-mesh", str(mesh), "--mesh-units", "mm"]) == 0
        results[name] = json.loads((out / "metrics.json").read_text())
        assert results[name]["anatomy"] == str(mesh)
    assert results["through"]["anatomy_collisions"] >= 1
    assert results["far"]["anatomy_collisions"] == 0
    bad = tmp_path / "bad.ply"
    bad.write_text("ply\n")
    assert main(["simulate", "--preset", "A2", "--master-csv", str(csv_path), "--out", str(tmp_path / "x"),
                 "--anatomy-mesh", str(bad)]) == 2
