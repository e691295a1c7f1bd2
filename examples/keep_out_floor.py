"""The keep-out floor of examples/keep_out_floor.toml (TOML only: the A3 preset plus one
fixed plane under R2's tooltip) holds while the operator's target goes 10 mm through it.
   python examples/keep_out_floor.py"""

from pathlib import Path

import numpy as np

from vfkit.presets import load_presets, make_controller
from vfkit.objectives import Pose
from vfkit.workspace import build_workspace

preset = load_presets(Path(__file__).with_name("keep_out_floor.toml"))["FLOOR"]
ws = build_workspace()
ctrl = make_controller(preset, ws)
s0 = ctrl.states(ws.q0)
z_floor = 0.005  # the TOML's offset_mm, in m
target_z = z_floor - 0.010  # 10 mm beyond the floor
q = ws.q0.copy()
targets = [Pose(s0[0].t, s0[0].r), Pose(np.array([s0[1].t[0], s0[1].t[1], target_z]), s0[1].r)]
lowest = np.inf
for k in range(3000):  # 3 s at 1 kHz
    res = ctrl.step(q, k * 1e-3, targets)
    q = q + 1e-3 * res.q_dot
    lowest = min(lowest, float(res.states[1].t[2]))
print(f"floor at z = {z_floor * 1e3:.3f} mm; target at {target_z * 1e3:.1f} mm (10 mm beyond it); "
      f"lowest tooltip z = {lowest * 1e3:.4f} mm ({(lowest - z_floor) * 1e3:+.4f} mm from the floor)")
assert lowest >= z_floor - 5e-5, "the floor was crossed by more than 0.05 mm"
