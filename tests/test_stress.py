"""`vfkit stress`: seeded adversarial cases through guard, controller and simulated arms.
CI runs 10^5 steps (10^6 with VFKIT_SLOW=1 or -m slow); a case replays from its seed."""

import json
import os

from vfkit import cli
from vfkit.safety.stress import draw_case, run_case, run_stress, servo_refused

STEPS = 1_000_000 if os.environ.get("VFKIT_SLOW") else 100_000


def test_stress_summary_holds_every_boundary(tmp_path):
    s = run_stress(steps=STEPS, jobs=2, seed=11, out=tmp_path)
    assert s["steps"] == STEPS
    assert s["failing_seeds"] == [], s
    assert s["cases_with_crossing_by_constraint"] == {}
    assert all(v <= 0.05 for v in s["worst_crossing_mm"].values()), s["worst_crossing_mm"]
    assert s["non_finite_outputs"] == 0 and s["max_q_dot_ratio"] <= 1.0 + 1e-6
    assert s["max_joint_violation_rad"] <= 1e-3
    # the adversarial mix really happened: bumped starts, several presets
    assert s["cases_started_outside"] > 0 and len(s["presets"]) >= 3
    data = json.loads((tmp_path / "summary.json").read_text())  # standard JSON, no NaN
    assert data["steps"] == STEPS


def test_a_case_replays_from_its_seed():
    a, b = run_case(12345, 1500), run_case(12345, 1500)
    for k in ("worst_crossing_m", "statuses", "relaxed_steps", "safe_stops", "max_q_dot_ratio"):
        assert a[k] == b[k], k
    c = draw_case(12345)
    assert c["toml"].startswith(f"[{c['preset']}]")


def test_the_mesh_preset_is_among_the_cases():
    """A3_ANATOMY (the thorax as a mesh keep-out) is drawn, with overrides that make it valid,
    and its mesh constraints are measured as fixtures (a short case holds)."""
    seeds = [s for s in range(200) if draw_case(s, 10)["preset"] == "A3_ANATOMY" and not servo_refused(s)]
    assert len(seeds) > 15
    c = run_case(seeds[0], 1500)
    assert {"mesh.R1.tip", "mesh.R2.tip"} <= set(c["worst_crossing_m"]) and not c["failed"], c


def test_cli_stress_and_replay(tmp_path, capsys):
    assert cli.main(["stress", "--steps", "3000", "--jobs", "1", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "summary.json").read_text())["steps"] == 3000
    assert cli.main(["stress", "--replay", "7", "--case-steps", "500"]) == 0
    assert '"seed": 7' in capsys.readouterr().out


def test_random_generated_meshes_are_among_the_cases():
    """A share of cases gets a random generated mesh (vfkit.constraints.mesh.generate: a crease,
    corner, pit, saddle, bowl or thin slab, OBJ or float32 STL) on one arm's tooltip and shaft,
    measured as fixtures (a short case holds) and replayed from its seed."""
    seeds = [s for s in range(60) if draw_case(s, 1500)["mesh"] is not None and not servo_refused(s)]
    assert len(seeds) > 10
    c = run_case(seeds[0], 1500)
    arm = draw_case(seeds[0], 1500)["mesh"]["arm"] + 1
    assert {f"mesh.R{arm}.tip.random", f"mesh.R{arm}.shaft.random"} <= set(c["worst_crossing_m"]), c
    assert not c["failed"] and c["mesh"] is not None, c
