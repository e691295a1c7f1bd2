"""A trial of a person recorded inside the demo's 1 kHz control loop, in the simulated
trial-log format (``vfkit.teleop.record.TrialLog``, ``LOG_FIELDS``): every control step's
time, joints, tooltips, shafts, targets, masters, forces, the angle of R2's tooltip about
R1's shaft (completion at 4 pi, two loops, as a simulated trial), the QP status and the
active rows. What is not recorded there (the page's input rate and latency) is added to
the trial's meta by the page's process."""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np

from vfkit.teleop.record import AngleTracker, TrialLog, active_mask, status_code
from vfkit.workspace import workspace_to_dict


class LiveTrialRecorder:
    """Started on a trial's first step (the arms at their start pose); ``record`` each step;
    ``done`` once two loops are made or the timeout is reached; ``finish`` gives
    ``(arrays, meta)`` for ``Session.record_trial``."""

    def __init__(
        self, *, ws: Any, preset: Any, ctrl: Any, camera: Any, timeout_s: float, dt: float = 1e-3
    ) -> None:
        self.n = int(math.ceil(timeout_s / dt))
        self.dt = dt
        self.log = TrialLog(self.n, len(ws.q0))
        self.tracker = AngleTracker(camera.R[:, 2])
        self.labels = tuple(ctrl.labels)
        self.completion_s: float | None = None
        self.qp_failures = 0
        self.relaxed_steps = 0
        self.ctrl = ctrl
        self.meta: dict[str, Any] = {
            "preset": asdict(preset), "profile": None, "seed": 0, "dt": dt,
            "constraint_labels": list(self.labels), "active_bit_joint": 62,
            "camera_R": camera.R.tolist(), "entry_points": [e.tolist() for e in ws.entry_points],
            "instrument_length_m": ws.robots[0].instrument.length_m, "workspace": workspace_to_dict(ws),
            "source": "live",
        }
        self._masks: dict[tuple[str, ...], int] = {}

    @property
    def done(self) -> bool:
        return self.completion_s is not None or self.log.k >= self.n

    def record(self, q: np.ndarray, res: Any, mappings: Any, masters: Any, forces: Any) -> None:
        """One control step: ``q`` before the step, its ``ControlResult``, the mappings (the
        targets), the master devices and the forces computed from the step's state."""
        if self.done:
            return
        k = self.log.k
        t = k * self.dt
        s1, s2 = res.states
        angle = self.tracker.update(s1.t, s1.l, s2.t)
        if res.status != "optimal":
            self.qp_failures += 1
        if getattr(res, "relaxed", ()):
            self.relaxed_steps += 1
        mask = self._masks.get(res.active)
        if mask is None:
            mask = self._masks[res.active] = active_mask(self.labels, res.active)
        self.log.record_step(
            t, angle, status_code(res.status), mask, q,
            (s1.t, s2.t, s1.l, s2.l, mappings[0].target_position, mappings[1].target_position,
             masters[0].position, masters[1].position, forces[0], forces[1]),
        )
        if self.completion_s is None and abs(angle) >= 4.0 * np.pi:
            self.completion_s = t

    def finish(self, *, wall_s: float, aborted: bool = False) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays = {k: np.array(v) for k, v in self.log.arrays().items()}
        steps = self.log.k
        self.meta.update(
            completion_time_s=self.completion_s, completed=self.completion_s is not None, steps=steps,
            qp_failures=self.qp_failures, relaxed_steps=self.relaxed_steps, aborted=aborted,
            relaxed_rows=dict(getattr(self.ctrl, "relaxed_counts", {})), nonfinite_outputs=0,
            wall_s=wall_s, real_time_factor=(steps * self.dt) / wall_s if wall_s > 0 else None,
        )
        return arrays, dict(self.meta)
