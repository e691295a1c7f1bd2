"""Adversarial master streams and a closed-loop invariant checker (for tests and studies).

``AdversarialMasters`` turns a list of ``Segment`` s into one packet per arm per control
step: smooth drift, position jumps (glitches of up to 10 cm that last a segment), fast
rotations, 10-50 Hz oscillation, NaN bursts, non-unit quaternions, dropped packets and
clutching (the slave target frozen while the operator repositions the hand, then relative
motion from the frozen pose).

``run_closed_loop`` drives a ``SafetySupervisor`` + controller with them, integrates
q += dt q_dot (dt = 1 ms) and records, over every step, the largest excursion past every
fixture (from the moment the state is first inside it), past the joint limits, and the
largest |q_dot| / q_dot_max, plus the count of non-finite commands.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from vfkit import fixedla as fla
from vfkit.errors import ConfigError
from vfkit.objectives import Pose
from vfkit.quat import Array, axis_angle, qmul
from vfkit.safety.guard import SafetySupervisor

KINDS = ("hold", "drift", "jump", "spin", "oscillate", "nan", "nonunit", "drop", "clutch")


@dataclass(frozen=True)
class Segment:
    """``steps`` control steps of one behaviour on ``arm`` (0, 1, or 2 for both).

    ``amplitude``: m/s for drift, m for jump and oscillate, rad/s for spin; ``frequency_hz``
    for oscillate; ``direction``: the axis of the motion (normalised here).
    """

    kind: str
    steps: int
    arm: int = 2
    amplitude: float = 0.0
    frequency_hz: float = 0.0
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError("segment.kind", self.kind, f"one of {KINDS}")
        if self.steps < 1:
            raise ConfigError("segment.steps", self.steps, "at least 1")
        if self.arm not in (0, 1, 2):
            raise ConfigError("segment.arm", self.arm, "0, 1 or 2 (both)")


class AdversarialMasters:
    """Packets for both arms, step by step, from a list of segments (then hold)."""

    def __init__(self, start: Sequence[Pose], segments: Sequence[Segment], *, dt_s: float = 1e-3) -> None:
        self.start = [Pose(np.array(p.t, dtype=float), np.array(p.r, dtype=float)) for p in start]
        self.segments = list(segments)
        self.dt_s = float(dt_s)
        self._offset = [np.zeros(3) for _ in start]
        self._rot = [np.array([1.0, 0.0, 0.0, 0.0]) for _ in start]
        self._seg = 0
        self._k = 0  # step inside the current segment
        self.steps = 0

    def _pose(self, i: int, extra: Array | None = None) -> Pose:
        t = self.start[i].t + self._offset[i] + (extra if extra is not None else 0.0)
        return Pose(t, qmul(self._rot[i], self.start[i].r))

    def next(self) -> list[Pose | None]:
        """The packets of the next step (None: nothing arrived from that master)."""
        self.steps += 1
        if self._seg >= len(self.segments):
            return [self._pose(i) for i in range(len(self.start))]
        seg = self.segments[self._seg]
        d = np.asarray(seg.direction, dtype=float)
        nd = fla.norm(d)
        d = d / nd if nd > 1e-9 else np.array([1.0, 0.0, 0.0])
        out: list[Pose | None] = []
        for i in range(len(self.start)):
            if seg.arm not in (i, 2):
                out.append(self._pose(i))
                continue
            kind = seg.kind
            if kind == "drift":
                self._offset[i] = self._offset[i] + seg.amplitude * self.dt_s * d
                out.append(self._pose(i))
            elif kind == "jump":  # a glitch: offset by amplitude for the segment, then back
                out.append(self._pose(i, seg.amplitude * d))
            elif kind == "spin":
                self._rot[i] = qmul(axis_angle(d, seg.amplitude * self.dt_s), self._rot[i])
                out.append(self._pose(i))
            elif kind == "oscillate":
                s = math.sin(2.0 * math.pi * seg.frequency_hz * self._k * self.dt_s)
                out.append(self._pose(i, seg.amplitude * s * d))
            elif kind == "nan":
                p = self._pose(i)
                if self._k % 2 == 0:
                    t = p.t.copy()
                    t[self._k % 3] = math.nan
                    out.append(Pose(t, p.r))
                else:
                    r = p.r.copy()
                    r[self._k % 4] = math.inf if self._k % 3 else math.nan
                    out.append(Pose(p.t, r))
            elif kind == "nonunit":
                p = self._pose(i)
                out.append(Pose(p.t, p.r * (1.0 + max(0.01, abs(seg.amplitude)))))
            elif kind == "drop":
                out.append(None)
            else:  # hold, clutch: the slave target stays frozen (relative motion resumes after)
                out.append(self._pose(i))
        self._k += 1
        if self._k >= seg.steps:
            self._seg += 1
            self._k = 0
        return out


@dataclass
class LoopReport:
    """What ``run_closed_loop`` measured (metres, radians)."""

    steps: int = 0
    max_violation: dict[str, float] = field(default_factory=dict)
    max_joint_violation_rad: float = 0.0
    max_q_dot_ratio: float = 0.0
    non_finite_q_dot: int = 0
    statuses: Counter[str] = field(default_factory=Counter)
    never_inside: tuple[str, ...] = ()

    def merge(self, other: LoopReport) -> None:
        """Fold another run's report into this one (worst cases, sums)."""
        self.steps += other.steps
        for k, v in other.max_violation.items():
            self.max_violation[k] = max(self.max_violation.get(k, 0.0), v)
        self.max_joint_violation_rad = max(self.max_joint_violation_rad, other.max_joint_violation_rad)
        self.max_q_dot_ratio = max(self.max_q_dot_ratio, other.max_q_dot_ratio)
        self.non_finite_q_dot += other.non_finite_q_dot
        self.statuses.update(other.statuses)
        self.never_inside = tuple(sorted(set(self.never_inside) | set(other.never_inside)))

    def violations(self, *, tol_m: float = 5e-5, tol_rad: float = 1e-3) -> list[str]:
        """Human-readable list of everything beyond tolerance (empty when all is well)."""
        out = [f"{k}: {v * 1e3:.4f} mm" for k, v in self.max_violation.items() if v > tol_m]
        if self.max_joint_violation_rad > tol_rad:
            out.append(f"joint limits: {self.max_joint_violation_rad:.4g} rad")
        if self.max_q_dot_ratio > 1.0 + 1e-6:
            out.append(f"|q_dot| / q_dot_max = {self.max_q_dot_ratio:.6f}")
        if self.non_finite_q_dot:
            out.append(f"{self.non_finite_q_dot} non-finite q_dot")
        return out


def run_closed_loop(
    *, supervisor: SafetySupervisor, masters: AdversarialMasters, q0: Array, steps: int,
    dt_s: float = 1e-3, report: LoopReport | None = None,
) -> tuple[Array, LoopReport]:
    """Run ``steps`` control steps; returns the final q and the report (updated in place)."""
    ctrl = supervisor.controller
    rep = report or LoopReport()
    q = np.asarray(q0, dtype=float).copy()
    vmax = np.asarray(ctrl.joint_limits.q_dot_max, dtype=float)
    # fixtures with a geometric boundary (rate limits such as an entry-point speed have none)
    fixtures = [c for c in ctrl.constraints if callable(getattr(c, "violation", None))]
    inside = {c.name: False for c in fixtures}
    for c in fixtures:
        rep.max_violation.setdefault(c.name, 0.0)

    def check(states: Sequence[object], t: float) -> None:
        for c in fixtures:
            v = float(c.violation(states, t))
            if inside[c.name]:
                if v > rep.max_violation[c.name]:
                    rep.max_violation[c.name] = v
            elif v == 0.0:
                inside[c.name] = True

    t = 0.0
    for k in range(steps):
        t = k * dt_s
        out = supervisor.step(q, t, masters.next())
        res = out.result
        states = res.states if res is not None and res.states else ctrl.states(q)
        check(states, t)
        rep.max_joint_violation_rad = max(rep.max_joint_violation_rad, ctrl.joint_limits.violation(q))
        rep.statuses[out.status] += 1
        if not np.isfinite(out.q_dot).all():
            rep.non_finite_q_dot += 1
            continue
        rep.max_q_dot_ratio = max(rep.max_q_dot_ratio, float(np.max(np.abs(out.q_dot) / vmax)))
        q = q + dt_s * out.q_dot
        rep.steps += 1
    check(ctrl.states(q), t + dt_s)
    rep.max_joint_violation_rad = max(rep.max_joint_violation_rad, ctrl.joint_limits.violation(q))
    rep.never_inside = tuple(sorted(set(rep.never_inside) | {k for k, v in inside.items() if not v}))
    return q, rep
