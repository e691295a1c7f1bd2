"""The example workspaces of other arms (examples/robots): two dVRK PSMs, a Panda beside a
VS050, a UR5 beside a VS050. Each runs a study trial (A3, one simulated operator) in which every
boundary holds to 0.05 mm; the PSMs' shafts stay on their remote centres to 1e-9 m by
construction, checked from the logged q by forward kinematics."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vfkit.presets import get_preset
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import naive_profiles
from vfkit.teleop.metrics import trial_metrics
from vfkit.workspace import load_workspace

EXAMPLES = Path(__file__).parent.parent / "examples" / "robots"
TOL_MM = 0.05


@pytest.mark.parametrize("name", ["psm_pair", "panda_vs050", "ur5_vs050"])
def test_a_study_trial_on_another_arm_holds_every_boundary(name: str) -> None:
    ws = load_workspace(EXAMPLES / f"{name}.toml")
    preset = get_preset("A3")
    r = run_trial(TrialSpec(preset=preset, profile=naive_profiles()[0], seed=3), ws=ws)
    meta = r["meta"]
    assert meta["qp_failures"] == 0 and meta["nonfinite_outputs"] == 0
    assert meta["joint_limit_violations"] == 0
    m = trial_metrics(r["log"], meta, preset=preset, entry_points=ws.entry_points, thorax=ws.thorax, workspace=ws)
    assert m["min_shaft_distance_mm"] >= preset.r_min_mm - TOL_MM
    assert m["max_lvf_violation_after_entry_mm"] <= TOL_MM
    for arm, port in enumerate(ws.ports):
        if port:  # the entry sphere of an arm through a port
            assert m["max_rcm_distance_mm_per_arm"][arm] <= preset.d_safe_rcm_mm + TOL_MM
    # the loop is being done: R2 goes around R1's shaft
    assert abs(r["log"]["angle"][-1]) > math.pi


def test_the_psms_shafts_stay_on_their_remote_centres() -> None:
    ws = load_workspace(EXAMPLES / "psm_pair.toml")
    assert ws.ports == (False, False)
    r = run_trial(TrialSpec(preset=get_preset("A3"), profile=naive_profiles()[1], seed=4, timeout_s=6.0), ws=ws)
    q = r["log"]["q"]
    n1 = ws.robots[0].n
    worst = 0.0
    for k in range(0, len(q), 25):
        for arm, (robot, cols) in enumerate(((ws.robots[0], slice(0, n1)), (ws.robots[1], slice(n1, None)))):
            s = robot.state(q[k, cols])
            d = ws.entry_points[arm] - s.t
            worst = max(worst, float(np.linalg.norm(d - (d @ s.l) * s.l)))
    assert worst < 1e-9
