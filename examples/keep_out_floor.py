"""A keep-out floor under R2's tooltip, added to the A3 preset, holds while the operator's
target goes 10 mm through it.   python examples/keep_out_floor.py"""

import numpy as np

from vfkit.constraints import TooltipPlane
from vfkit.fixtures import get_preset, make_controller
from vfkit.objectives import Pose
from vfkit.workspace import build_workspace

ws = build_workspace()
s0 = make_controller(get_preset("A3"), ws).states(ws.q0)
z_floor = float(s0[1].t[2]) - 0.002  # 2 mm under R2's tooltip (world z, m)
floor = TooltipPlane(arm=1, normal=[0.0, 0.0, 1.0], offset_m=z_floor, side="above", eta=10.0)
ctrl = make_controller(get_preset("A3"), ws, extra_constraints=[floor])

q = ws.q0.copy()
targets = [Pose(s0[0].t, s0[0].r), Pose(s0[1].t - np.array([0.0, 0.0, 0.012]), s0[1].r)]
lowest = np.inf
for k in range(3000):  # 3 s at 1 kHz
    res = ctrl.step(q, k * 1e-3, targets)
    q = q + 1e-3 * res.q_dot
    lowest = min(lowest, float(res.states[1].t[2]))
print(f"floor at z = {z_floor * 1e3:.3f} mm; target {10.0:.1f} mm below it; "
      f"lowest tooltip z = {lowest * 1e3:.3f} mm ({(lowest - z_floor) * 1e3:+.4f} mm from the floor)")
assert lowest >= z_floor - 5e-5
