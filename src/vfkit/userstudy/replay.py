"""A device trace replayed offline through the live study's code: the page's samples
(``{"t_ms", "hands"}``, as ``POST /api/input`` receives them) integrated into the master
handles (``RateIntegrator``) and stepped through the demo's control-loop step
(``control_process._Control``: hand-paced following, motion scaling, input guard, QP) and
the trial recorder at exactly 1 ms per step, each sample applied at the first step at or
after its time. Unlike a live trial (where the real-time loop samples the handles when they
arrive), the result depends on the trace alone: two replays give the same log bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from vfkit.teleop import default_camera
from vfkit.userstudy.devices import RateIntegrator
from vfkit.userstudy.recorder import LiveTrialRecorder
from vfkit.viz.control_process import DT, IN_CLUTCH, IN_HPOS, IN_STOP, _Control
from vfkit.viz.demo import HANDLE_OFFSETS
from vfkit.workspace import build_workspace


def replay_samples(
    samples: Sequence[dict[str, Any]], preset: Any, *, ws: Any = None, timeout_s: float = 10.0,
) -> tuple[dict[str, np.ndarray], dict[str, Any], Any]:
    """(arrays, meta, workspace) of the trial the samples drive (times from the first)."""
    ws = ws or build_workspace()
    cam = default_camera(ws.suture_site)
    q = ws.q0.copy()
    n1 = ws.robots[0].n
    tips = (ws.robots[0].state(q[:n1]).t, ws.robots[1].state(q[n1:]).t)
    home = [tips[i] + HANDLE_OFFSETS[i] for i in range(2)]
    rates = RateIntegrator(cam.R, home)
    inputs = np.zeros(IN_STOP + 1 - IN_HPOS)

    def fill() -> None:
        inputs[0:6] = np.concatenate(rates.pos)
        inputs[6:14] = np.concatenate(rates.wxyz)
        inputs[IN_CLUTCH - IN_HPOS: IN_CLUTCH - IN_HPOS + 2] = np.array(rates.clutch, dtype=float)

    fill()
    clutch = inputs[IN_CLUTCH - IN_HPOS: IN_CLUTCH - IN_HPOS + 2]
    ctl = _Control(ws, preset, cam, q, inputs, clutch)
    rec = LiveTrialRecorder(ws=ws, preset=preset, ctrl=ctl.ctrl, camera=cam, timeout_s=timeout_s, dt=DT)
    t0 = float(samples[0]["t_ms"]) if samples else 0.0
    j = 0
    k = 0
    while not rec.done:
        now_ms = k * DT * 1e3
        while j < len(samples) and float(samples[j]["t_ms"]) - t0 <= now_ms + 1e-9:
            rates.sample(float(samples[j]["t_ms"]) - t0, samples[j]["hands"])
            j += 1
        fill()
        res, f, _ = ctl.step(q, k * DT, inputs, inputs[IN_CLUTCH - IN_HPOS: IN_CLUTCH - IN_HPOS + 2])
        rec.record(q, res, ctl.mappings, ctl.masters, f)
        q = q + DT * res.q_dot
        k += 1
    arrays, meta = rec.finish(wall_s=k * DT)
    meta["input"] = rates.stats.as_dict() | {"replayed": True}
    return arrays, meta, ws


def gamepad_samples(rows: Sequence[Sequence[float]], hand: int = 1) -> list[dict[str, Any]]:
    """A gamepad trace (``[t_ms, 4 axes, 8 buttons]`` rows, standard mapping) as the page's
    samples for one pad driving ``hand`` (the mapping of ``vfkit.userstudy.page``)."""
    out = []
    for r in rows:
        ax = [0.0 if abs(a) < 0.08 else float(a) for a in r[1:5]]
        b = [float(x) for x in r[5:13]]
        v = [ax[0], -ax[1], b[7] - b[6], -ax[3], ax[2], b[5] - b[4]]
        hands: list[dict[str, Any]] = [{"v": [0.0] * 6, "clutch": False}, {"v": [0.0] * 6, "clutch": False}]
        hands[hand] = {"v": v, "clutch": b[0] > 0.5}
        out.append({"t_ms": float(r[0]), "hands": hands})
    return out
