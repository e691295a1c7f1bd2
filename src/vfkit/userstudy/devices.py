"""The page's input devices as master handles: 6-DoF rate control.

The page samples its device (a gamepad through the Gamepad API, a SpaceMouse through
WebHID, or the keyboard) and sends, per sample, its time (the page's clock, ms) and per hand
six numbers in [-1, 1] (translation x, y, z and rotation about x, y, z, in the endoscope
camera's frame: x image right, y image up, z toward the viewer) and the clutch. Here they are
integrated into the master handles' poses (world frame): a full deflection moves the handle
at ``SPEED_M_S`` and turns it at ``RATE_RAD_S``. The handle is then a master as any other:
the demo's control loop maps it with the preset's motion scaling (``RelativeMapping``) and
passes every packet through the input guard (``SafetySupervisor``).

The integration uses the samples' own times (a gap over ``MAX_GAP_S`` counts as that
long), so a recorded trace gives the same handle path wherever and however fast it is
replayed. Samples with a non-finite number are dropped (counted in ``rejected``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vfkit.quat import Array, axis_angle, qmul

#: the handle's speed at full deflection (m/s, master side; the slave moves at the preset's
#: motion scaling times this) and its turn rate (rad/s)
SPEED_M_S = 0.04
RATE_RAD_S = 0.8
MAX_GAP_S = 0.1
DEVICES = ("gamepad", "spacemouse", "keyboard")


@dataclass
class InputStats:
    """Sampling and latency of one trial's input (for its meta)."""

    device: str = ""
    samples: int = 0
    rejected: int = 0
    first_ms: float = math.nan
    last_ms: float = math.nan
    latencies_ms: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        lat = np.array(self.latencies_ms, dtype=float)
        span = (self.last_ms - self.first_ms) * 1e-3
        return {
            "device": self.device, "samples": self.samples, "rejected": self.rejected,
            "rate_hz": (self.samples - 1) / span if self.samples > 1 and span > 0 else None,
            "latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
            "latency_ms_p95": float(np.percentile(lat, 95)) if lat.size else None,
            "latency_ms_max": float(lat.max()) if lat.size else None,
            "latency": "from the page's sample (Date.now()) to the handle written to the control "
                       "loop's shared table (the loop reads it at its next 1 ms step)",
        }


class RateIntegrator:
    """Two handles driven by rate commands (see the module docstring)."""

    def __init__(self, camera_R: Array, home: list[Array]) -> None:
        self.R = np.asarray(camera_R, dtype=float)
        self.pos = [np.array(h, dtype=float) for h in home]
        self.wxyz = [np.array([1.0, 0.0, 0.0, 0.0]) for _ in home]
        self.clutch = [False, False]
        self.t_ms: float | None = None
        self.stats = InputStats()

    def reset(self, home: list[Array]) -> None:
        self.pos = [np.array(h, dtype=float) for h in home]
        self.wxyz = [np.array([1.0, 0.0, 0.0, 0.0]) for _ in home]
        self.t_ms = None

    def sample(self, t_ms: Any, hands: Any) -> bool:
        """One sample; False (and not used) when malformed."""
        try:
            t = float(t_ms)
            vs = [np.clip(np.asarray(h["v"], dtype=float).reshape(6), -1.0, 1.0) for h in hands[:2]]
            cl = [bool(h.get("clutch", False)) for h in hands[:2]]
        except (KeyError, TypeError, ValueError, AttributeError):
            self.stats.rejected += 1
            return False
        if len(vs) != 2 or not math.isfinite(t) or not all(np.isfinite(v).all() for v in vs):
            self.stats.rejected += 1
            return False
        dt = 0.0 if self.t_ms is None else min(MAX_GAP_S, max(0.0, (t - self.t_ms) * 1e-3))
        self.t_ms = t
        for i in range(2):
            self.clutch[i] = cl[i]
            self.pos[i] = self.pos[i] + self.R @ (SPEED_M_S * dt * vs[i][:3])
            w = self.R @ (RATE_RAD_S * vs[i][3:])
            ang = float(np.linalg.norm(w)) * dt
            if ang > 0.0:
                q = qmul(axis_angle(w / np.linalg.norm(w), ang), self.wxyz[i])
                self.wxyz[i] = q / np.linalg.norm(q)
        st = self.stats
        st.samples += 1
        st.first_ms = t if st.samples == 1 else st.first_ms
        st.last_ms = t
        return True


#: a script for the page (Playwright ``add_init_script``, ``% trace_json``) that replays a
#: recorded gamepad trace (``{"dt_ms": ..., "samples": [[t_ms, 4 axes, 8 buttons], ...]}``)
#: through a stubbed ``navigator.getGamepads``, looped, from when ``window.__vfkitTraceStart``
#: is set (tests/test_user_study_browser.py, benchmarks/study_loop.py)
GAMEPAD_TRACE_STUB = """
(() => {
  const trace = %s;
  const rows = trace.samples, dt = trace.dt_ms, T = rows[rows.length - 1][0] + dt;
  window.__vfkitTraceStart = null;
  const pad = (r) => ({id: "recorded trace", index: 0, connected: true, mapping: "standard",
    timestamp: performance.now(), axes: r.slice(1, 5),
    buttons: r.slice(5, 13).map((v) => ({value: v, pressed: v > 0.5, touched: v > 0}))});
  navigator.getGamepads = () => {
    if (window.__vfkitTraceStart === null) return [pad([0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])];
    const t = (performance.now() - window.__vfkitTraceStart) %% T;
    return [pad(rows[Math.min(rows.length - 1, Math.floor(t / dt))])];
  };
})();
"""
