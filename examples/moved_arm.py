"""R2's base moved 5 cm through examples/moved_arm.toml: the start pose is re-solved by IK,
a short A3 trial runs in that workspace, and its log records it (so `vfkit render` draws R2's
shaft through its port).   python examples/moved_arm.py"""

import tempfile
from pathlib import Path

import numpy as np

from vfkit.presets import get_preset
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import naive_profiles
from vfkit.viz.trial_log import load_trial_log
from vfkit.workspace import build_workspace, load_workspace

ws = load_workspace(Path(__file__).with_name("moved_arm.toml"))
default = build_workspace()
moved_mm = (ws.robots[1].base_position - default.robots[1].base_position) * 1e3
print(f"R2's base moved by {np.round(moved_mm, 3).tolist()} mm; "
      f"new start joints (deg): {np.round(np.rad2deg(ws.q0[6:]), 2).tolist()}")
with tempfile.TemporaryDirectory() as d:
    spec = TrialSpec(preset=get_preset("A3"), profile=naive_profiles(1)[0], seed=0, timeout_s=1.0,
                     log_path=str(Path(d) / "moved"), workspace=ws)
    r = run_trial(spec)
    log = load_trial_log(Path(d) / "moved.npz")
    s = log.workspace.robots[1].state(log.q[-1][6:])
    off = float(np.linalg.norm(np.cross(log.workspace.entry_points[1] - s.t, s.l)))
    print(f"1 s of A3: {r['meta']['qp_failures']} QP failures; the recorded workspace has R2's base at "
          f"{np.round(log.workspace.robots[1].base_position * 1e3, 1).tolist()} mm; R2's shaft passes "
          f"{off * 1e3:.3f} mm from its port at the end (entry sphere radius 2.5 mm)")
    assert off < 2.5e-3 + 5e-5
