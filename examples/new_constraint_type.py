"""A new constraint type in user code: R2's tooltip kept inside a sphere (a keep-in zone)
around where it starts, with the point-to-point distance of docs/vfi.md. No edit of vfkit.

    python examples/new_constraint_type.py"""

import numpy as np

from vfkit.constraints import VFIConstraint, Zone
from vfkit.presets import get_preset, make_controller
from vfkit.objectives import Pose
from vfkit.workspace import build_workspace


class TooltipKeepIn(VFIConstraint):
    """||t - c||^2 <= r^2 for one arm's tooltip (safe zone, squared distance)."""

    priority = 2

    def __init__(self, *, arm, center, radius_m, eta=10.0):
        super().__init__(name=f"keep_in.R{arm + 1}", zone=Zone.SAFE, eta=eta, bound_m=radius_m, margin_m=1e-5)
        self.arm = arm
        self.center = tuple(float(x) for x in center)

    def coefficients(self, states, t):
        tx, ty, tz = states[self.arm].geom.t
        ex, ey, ez = tx - self.center[0], ty - self.center[1], tz - self.center[2]
        # D = |t - c|^2, J = 2 (t - c)^T J_t: coefficients on [J_t; J_l; J_m]
        return ex * ex + ey * ey + ez * ez, ((self.arm, (2 * ex, 2 * ey, 2 * ez, 0, 0, 0, 0, 0, 0)),), 0.0


ws = build_workspace()
s0 = make_controller(get_preset("A2"), ws).states(ws.q0)
keep_in = TooltipKeepIn(arm=1, center=s0[1].t, radius_m=0.005)
ctrl = make_controller(get_preset("A2"), ws, extra_constraints=[keep_in])
q = ws.q0.copy()
goal = [Pose(s0[0].t, s0[0].r), Pose(s0[1].t + np.array([0.015, 0.0, 0.0]), s0[1].r)]  # 15 mm out
worst = 0.0
for k in range(2000):
    res = ctrl.step(q, k * 1e-3, goal)
    q = q + 1e-3 * res.q_dot
    worst = max(worst, keep_in.violation(res.states, k * 1e-3))
d = float(np.linalg.norm(ctrl.states(q)[1].t - s0[1].t))
print(f"keep-in radius 5.000 mm, target 15 mm away: tooltip ends {d * 1e3:.3f} mm from the centre, "
      f"worst crossing {worst * 1e3:.4f} mm")
assert worst <= 5e-5 and d > 0.0049
