"""Input guard between the masters and the controller, and the supervisory layer.

``InputGuard`` checks every master packet (a desired slave pose per arm) before it reaches
the controller: a pose with NaN or inf, a quaternion that is not unit, or a jump from the
last good target larger than ``max_jump_m`` (position) or ``max_jump_rad`` (rotation) is
rejected, and the last good target is held. A master silent for longer than ``timeout_s``
makes BOTH arms stop smoothly: a velocity scale on the commanded q_dot ramps linearly from
its current value to 0 within ``stop_time_s`` and back up (over the same time) when every
master sends again.

Scaling q_dot by s in [0, 1] keeps every VFI row satisfied: inside the allowed region
``w >= 0`` so ``W (s q_dot) <= s w <= w``; outside it (``w < 0``) the scaled step still
moves back toward the region, only slower. The joint-limit bounds contain 0, so they hold too.

``SafetySupervisor`` wraps a controller: guard -> ``Controller.step`` -> fault handling
(a failed, infeasible or out-of-limit result is a zero-velocity safe stop for that step,
logged as an event; the next step runs normally) -> velocity scale. Everything is counted
and logged with its reason (logger ``vfkit.safety``).
"""

from __future__ import annotations

import logging
import math
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.controller.servo import limit_command, stop_q_dot
from vfkit.errors import ConfigError, NonFiniteInputError
from vfkit.objectives import Pose
from vfkit.quat import Array
from vfkit.safety.fastcheck import all_finite, check_pose, check_two, q_dot_excess

log = logging.getLogger("vfkit.safety")

#: rejection reasons (GuardEvent.reason)
NON_FINITE = "non_finite"
NON_UNIT_QUATERNION = "non_unit_quaternion"
POSITION_JUMP = "position_jump"
ROTATION_JUMP = "rotation_jump"
BAD_SHAPE = "bad_shape"
#: master-link events
MASTER_TIMEOUT = "master_timeout"
MASTER_RESUMED = "master_resumed"
#: supervisor events
SOLVER_FAULT = "solver_fault"
VELOCITY_LIMIT = "velocity_limit"
NON_FINITE_STATE = "non_finite_state"
NON_FINITE_Q_DOT = "non_finite_q_dot"
RELAXED = "relaxed"

REJECTIONS = (NON_FINITE, NON_UNIT_QUATERNION, POSITION_JUMP, ROTATION_JUMP, BAD_SHAPE)


@dataclass(frozen=True)
class GuardConfig:
    """Limits of the input guard (SI: m, rad, s).

    ``max_jump_m`` / ``max_jump_rad``: largest accepted change from the last good target in
    one packet. ``quat_norm_tol``: largest accepted | |r| - 1 |; accepted quaternions are
    renormalised exactly. ``timeout_s``: a master silent for longer stops both arms.
    ``stop_time_s``: the velocity scale goes from 1 to 0 (and back) in this time.
    """

    max_jump_m: float = 0.01
    max_jump_rad: float = 0.35
    quat_norm_tol: float = 1e-3
    timeout_s: float = 0.05
    stop_time_s: float = 0.1
    max_events: int = 10_000

    def __post_init__(self) -> None:
        for name in ("max_jump_m", "max_jump_rad", "quat_norm_tol", "timeout_s", "stop_time_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"guard.{name}", v, "a finite number > 0")
        if self.max_jump_rad > math.pi:
            raise ConfigError("guard.max_jump_rad", self.max_jump_rad, "at most pi rad")
        if self.quat_norm_tol >= 0.5:
            raise ConfigError("guard.quat_norm_tol", self.quat_norm_tol, "less than 0.5")
        if isinstance(self.max_events, bool) or not isinstance(self.max_events, int) or self.max_events < 1:
            raise ConfigError("guard.max_events", self.max_events, "an integer >= 1")


@dataclass(frozen=True)
class SafetyEvent:
    """One logged event: ``arm`` is None for events that concern both arms."""

    time_s: float
    arm: int | None
    reason: str
    detail: str = ""


def _all_finite(*arrays: Array) -> bool:
    """No NaN or inf in any array: one float sum each on the fast path (NaN and inf
    propagate into it); only when the sum is not finite (perhaps an overflow) the full test."""
    for a in arrays:
        if not math.isfinite(float(a.sum())) and not bool(np.isfinite(a).all()):
            return False
    return True


def rotation_angle(r_a: Array, r_b: Array) -> float:
    """Angle (rad, in [0, pi]) of the rotation between two unit quaternions (r and -r equal)."""
    c = abs(fla.dot(r_a, r_b))
    return 2.0 * math.acos(min(1.0, c))


#: a repeated event (the same arm and reason) is logged at most once per this much of its
#: time (s), with the count of those not logged since (a held NaN pose at 1 kHz would be
#: 1000 lines a second)
LOG_EVERY_S = 1.0


class EventLog:
    """Counted, bounded event log shared by the guard and the supervisor. Every event is
    kept and counted; the logging module hears of a repeated one at most once per
    ``LOG_EVERY_S`` of event time, with how many were not logged since."""

    def __init__(self, max_events: int = 10_000) -> None:
        self.events: deque[SafetyEvent] = deque(maxlen=max_events)
        self.counts: Counter[str] = Counter()
        self.total = 0
        self._logged: dict[tuple[int | None, str], tuple[float, int]] = {}  # last logged t, not logged since

    def since(self, total_before: int) -> list[SafetyEvent]:
        """The events added after ``total`` was ``total_before`` (those still kept)."""
        k = min(self.total - total_before, len(self.events))
        return list(self.events)[len(self.events) - k :] if k > 0 else []

    def add(self, event: SafetyEvent, *, level: int = logging.WARNING) -> None:
        self.events.append(event)
        self.total += 1
        self.counts[event.reason] += 1
        key = (event.arm, event.reason)
        last = self._logged.get(key)
        if last is not None and 0.0 <= event.time_s - last[0] < LOG_EVERY_S:
            self._logged[key] = (last[0], last[1] + 1)
            return
        self._logged[key] = (event.time_s, 0)
        arm = "both arms" if event.arm is None else f"arm {event.arm + 1}"
        more = f" ({last[1]} more like it not logged since t={last[0]:.4f} s)" if last and last[1] else ""
        log.log(level, "t=%.4f s %s: %s %s%s", event.time_s, arm, event.reason, event.detail, more)


@dataclass
class GuardOutput:
    """What the guard passes on: targets to track and the velocity scale in [0, 1]."""

    targets: list[Pose]
    scale: float
    stopped: bool
    rejected: tuple[str | None, ...]


@dataclass
class _ArmState:
    target: Pose
    last_packet_s: float
    timed_out: bool = False


_F64 = np.dtype(np.float64)


def _pose_arrays(t: Any, r: Any) -> bool:
    """t, r float64 arrays of shape (3,) and (4,): the compiled checks' fast path (a dtype
    object that is not numpy's own float64 one only takes the general path)."""
    return (
        type(t) is np.ndarray and type(r) is np.ndarray and t.dtype is _F64 and r.dtype is _F64
        and t.shape == (3,) and r.shape == (4,)
    )


def _well_formed(p: Any) -> bool:
    """A pose of float64 arrays of shape (3,) and (4,) (the compiled checks' fast path)."""
    t = getattr(p, "t", None)
    r = getattr(p, "r", None)
    return (
        type(t) is np.ndarray and type(r) is np.ndarray and t.dtype == np.float64
        and r.dtype == np.float64 and t.shape == (3,) and r.shape == (4,)
    )


class InputGuard:
    """Validates master packets; holds the last good target; stops both arms on silence."""

    def __init__(
        self, initial_targets: Sequence[Pose], *, config: GuardConfig | None = None,
        start_time_s: float = 0.0, events: EventLog | None = None,
    ) -> None:
        self.config = config or GuardConfig()
        self.log = events or EventLog(self.config.max_events)
        self._arms: list[_ArmState] = []
        for i, p in enumerate(initial_targets):
            good, reason, detail = self._check_alone(p)
            if not good:
                raise ConfigError(
                    f"initial_targets[{i}]", p, f"a finite pose with a unit quaternion ({reason}: {detail})"
                )
            self._arms.append(_ArmState(self._normalised(p), float(start_time_s)))
        self._scale = 1.0
        self._last_time = float(start_time_s)

    # -- checks -------------------------------------------------------------------------
    def _check_alone(self, p: Any) -> tuple[bool, str, str]:
        try:
            t = np.asarray(p.t, dtype=float)
            r = np.asarray(p.r, dtype=float)
        except (AttributeError, TypeError, ValueError) as exc:
            return False, BAD_SHAPE, f"not a pose ({exc})"
        if t.shape != (3,) or r.shape != (4,):
            return False, BAD_SHAPE, f"shapes t{t.shape} r{r.shape}, expected (3,) and (4,)"
        if not _all_finite(t, r):
            return False, NON_FINITE, f"t={t.tolist()} r={r.tolist()}"
        nr = fla.norm(r)
        if abs(nr - 1.0) > self.config.quat_norm_tol:
            return False, NON_UNIT_QUATERNION, f"|r| = {nr:.6g}"
        return True, "", ""

    @staticmethod
    def _normalised(p: Pose) -> Pose:
        r = np.array(p.r, dtype=float)
        r /= fla.norm(r)
        return Pose(np.array(p.t, dtype=float), r)

    def check(self, arm: int, pose: Any) -> tuple[str | None, str]:
        """(None, "") if ``pose`` is acceptable for ``arm`` now, else (reason, detail)."""
        good, reason, detail = self._check_alone(pose)
        if not good:
            return reason, detail
        held = self._arms[arm].target
        dt = np.asarray(pose.t, dtype=float) - held.t
        jump = fla.norm(dt)
        if jump > self.config.max_jump_m:
            return POSITION_JUMP, f"{jump * 1e3:.3f} mm > {self.config.max_jump_m * 1e3:.3f} mm"
        r = np.asarray(pose.r, dtype=float)
        ang = rotation_angle(r / fla.norm(r), held.r)
        if ang > self.config.max_jump_rad:
            return ROTATION_JUMP, f"{ang:.4f} rad > {self.config.max_jump_rad:.4f} rad"
        return None, ""

    # -- per cycle ------------------------------------------------------------------------
    @property
    def targets(self) -> list[Pose]:
        return [a.target for a in self._arms]

    @property
    def scale(self) -> float:
        return self._scale

    def resync(self, arm: int, pose: Pose, *, now_s: float) -> None:
        """Accept ``pose`` as the held target without the jump check (e.g. after a deliberate
        re-anchoring by the teleop mapping). It must still be finite with a unit quaternion."""
        good, reason, detail = self._check_alone(pose)
        if not good:
            raise ConfigError(f"resync[{arm}]", pose, f"a finite pose with a unit quaternion ({reason})")
        self._arms[arm].target = self._normalised(pose)
        self.log.add(SafetyEvent(now_s, arm, "resync", ""), level=logging.INFO)

    def _fast_accept(self, a: _ArmState, p: Any) -> bool:
        """The compiled check for a well-formed, acceptable packet: True when accepted (the
        held target is then the normalised packet); False sends it through ``check``."""
        if not _well_formed(p):
            return False
        t, r = p.t, p.r
        cfg = self.config
        nt, nr = np.empty(3), np.empty(4)
        code, _ = check_pose(
            t, r, a.target.t, a.target.r, cfg.quat_norm_tol, cfg.max_jump_m, cfg.max_jump_rad, nt, nr
        )
        if code != 0:
            return False
        a.target = Pose(nt, nr)
        return True

    def _update_two(self, now_s: float, packets: Sequence[Any | None]) -> GuardOutput | None:
        """The common cycle of two arms without an event, in at most one compiled call: each
        packet well formed and acceptable, or None from a master not yet silent for longer
        than the timeout, and no arm timed out. It changes nothing and returns None when
        anything else happens (a rejection, a timeout, a resumption, a bad shape): the
        general path of ``update`` then handles the cycle (and logs what happened). On this
        path nothing but the output and the new targets is allocated."""
        arms = self._arms
        if len(arms) != 2 or len(packets) != 2:
            return None
        a1, a2 = arms
        if a1.timed_out or a2.timed_out:
            return None
        p1, p2 = packets
        now = float(now_s)
        cfg = self.config
        h1, h2 = a1.target, a2.target
        if p1 is not None and p2 is not None:
            t1, r1 = getattr(p1, "t", None), getattr(p1, "r", None)
            t2, r2 = getattr(p2, "t", None), getattr(p2, "r", None)
            if not (_pose_arrays(t1, r1) and _pose_arrays(t2, r2)):
                return None
            n1t, n1r, n2t, n2r = np.empty(3), np.empty(4), np.empty(3), np.empty(4)
            if not check_two(t1, r1, h1.t, h1.r, t2, r2, h2.t, h2.r, cfg.quat_norm_tol, cfg.max_jump_m,
                             cfg.max_jump_rad, n1t, n1r, n2t, n2r):
                return None
            a1.last_packet_s = a2.last_packet_s = now
            a1.target = h1 = Pose(n1t, n1r)
            a2.target = h2 = Pose(n2t, n2r)
        elif p1 is None and p2 is None:
            if now - a1.last_packet_s > cfg.timeout_s or now - a2.last_packet_s > cfg.timeout_s:
                return None
        else:
            a, p, quiet = (a1, p1, a2) if p2 is None else (a2, p2, a1)
            if now - quiet.last_packet_s > cfg.timeout_s:
                return None
            t, r = getattr(p, "t", None), getattr(p, "r", None)
            if not _pose_arrays(t, r):
                return None
            nt, nr = np.empty(3), np.empty(4)
            code, _ = check_pose(t, r, a.target.t, a.target.r, cfg.quat_norm_tol, cfg.max_jump_m,
                                 cfg.max_jump_rad, nt, nr)
            if code != 0:
                return None
            a.last_packet_s = now
            a.target = Pose(nt, nr)
            h1, h2 = a1.target, a2.target
        dt = now - self._last_time
        self._last_time = now
        if self._scale != 1.0:  # (1.0 + a rate >= 0, capped at 1.0, is 1.0)
            self._scale = min(1.0, self._scale + max(0.0, dt) / cfg.stop_time_s)
        return GuardOutput([h1, h2], self._scale, False, (None, None))

    def update(self, now_s: float, packets: Sequence[Any | None]) -> GuardOutput:
        """One control cycle: ``packets[i]`` is the pose master i sent since the last cycle,
        or None if nothing arrived. Returns the targets to track and the velocity scale."""
        if len(packets) != len(self._arms):
            raise ConfigError("packets", len(packets), f"one entry per arm ({len(self._arms)})")
        fast = self._update_two(now_s, packets)
        if fast is not None:
            return fast
        cfg = self.config
        dt = max(0.0, float(now_s) - self._last_time)
        self._last_time = float(now_s)
        rejected: list[str | None] = []
        for i, (a, p) in enumerate(zip(self._arms, packets)):
            if p is None:
                rejected.append(None)
            else:
                a.last_packet_s = float(now_s)
                if self._fast_accept(a, p):
                    rejected.append(None)
                else:
                    reason, detail = self.check(i, p)
                    rejected.append(reason)
                    if reason is None:
                        a.target = self._normalised(p)
                    else:
                        self.log.add(SafetyEvent(now_s, i, reason, detail))
            silent = float(now_s) - a.last_packet_s > cfg.timeout_s
            if silent and not a.timed_out:
                a.timed_out = True
                self.log.add(SafetyEvent(
                    now_s, i, MASTER_TIMEOUT,
                    f"no packet for {(now_s - a.last_packet_s) * 1e3:.1f} ms; stopping both arms",
                ))
            elif not silent and a.timed_out:
                a.timed_out = False
                self.log.add(SafetyEvent(now_s, i, MASTER_RESUMED, ""), level=logging.INFO)
        stopped = any(a.timed_out for a in self._arms)
        rate = dt / cfg.stop_time_s
        self._scale = max(0.0, self._scale - rate) if stopped else min(1.0, self._scale + rate)
        return GuardOutput(self.targets, self._scale, stopped, tuple(rejected))


@dataclass
class SupervisedResult:
    """The q_dot to send (already safe: finite, within limits, scaled) and what happened."""

    q_dot: Array
    status: str
    scale: float
    result: Any = None
    events: list[SafetyEvent] = field(default_factory=list)


class SafetySupervisor:
    """Guard + controller + fault handling: the one call a control loop makes per cycle."""

    def __init__(
        self, controller: Any, initial_targets: Sequence[Pose], *,
        config: GuardConfig | None = None, start_time_s: float = 0.0,
    ) -> None:
        self.controller = controller
        self.guard = InputGuard(initial_targets, config=config, start_time_s=start_time_s)
        self.log = self.guard.log
        self.q_dot_max = np.asarray(controller.joint_limits.q_dot_max, dtype=float)
        self._zero = np.zeros(self.q_dot_max.shape)
        self._q_dot_bound = self.q_dot_max * (1.0 + 1e-6) + 1e-9
        self.steps = 0
        self.safe_stops = 0
        self._n_before = 0
        #: a controller's servo vector (its servo mode on when [0] != 0) and the last command sent
        self._servo = getattr(getattr(controller, "buffers", None), "servo", None)
        self._sent = np.zeros(self.q_dot_max.shape)
        #: cycles whose command the servo's acceleration limit shortened (``_servo_limit``)
        self.servo_limited = 0

    def _servo_limit(self, q_dot: Array) -> Array:
        """In servo mode: no joint's command changes by more than the servo's own a_max/sum|k|
        in a cycle (the velocity scale's ramp on top of the controller's acceleration box
        could), the step shortened along its direction (docs/controller.md, "On a real arm")."""
        sv = self._servo
        if sv is None or sv[0] == 0.0:
            return q_dot
        n = len(q_dot)
        m = (len(sv) - 3 - 3 * n)
        q_dot = np.array(q_dot, dtype=float)
        if limit_command(self._sent, q_dot, sv[2 + 2 * n + m : 2 + 3 * n + m]) < 1.0:
            self.servo_limited += 1
        return q_dot

    @property
    def counts(self) -> Counter[str]:
        return self.log.counts

    def follow_mappings(self, mappings: Sequence[Any], masters: Sequence[Any], now_s: float) -> list[Pose]:
        """The packets of teleoperated masters (``RelativeMapping.update`` of each), with the
        guard kept in step with the mappings: when a mapping re-anchors (clutch released),
        it continues from the target the guard holds (after a rejected jump that is not the
        mapping's own), and ``InputGuard.resync`` is called, so that a clutch followed by a
        large hand move is a re-positioning, not a jump."""
        packets = []
        for i, (mp, m) in enumerate(zip(mappings, masters)):
            tp, tr = mp.update(m)
            if mp.reanchored:
                held = self.guard.targets[i]
                mp.reanchor_to(held.t, held.r, m)
                self.guard.resync(i, held, now_s=now_s)
                tp, tr = mp.target_position, mp.target_rotation
            packets.append(Pose(np.array(tp, dtype=float), np.array(tr, dtype=float)))
        return packets

    def _stop(self, now_s: float, reason: str, detail: str, scale: float, result: Any) -> SupervisedResult:
        self.log.add(SafetyEvent(now_s, None, reason, detail))
        self.safe_stops += 1
        q_dot = self._zero.copy()
        if getattr(self.controller, "servo_rows", "") == "commanded":  # an arm behind a servo model:
            # the stop brakes within the servo's own acceleration (docs/controller.md, "On a real arm")
            q_dot = result.q_dot.copy() if reason == SOLVER_FAULT and result is not None else stop_q_dot(
                self.controller
            )
            q_dot = self._servo_limit(q_dot * scale)
        return SupervisedResult(q_dot, reason, scale, result, self.log.since(self._n_before))

    def step(self, q: Array, now_s: float, packets: Sequence[Any | None]) -> SupervisedResult:
        """One cycle: returns the joint velocities to send. Never raises for bad inputs,
        solver faults or bad solutions; they all give a zero q_dot and a logged event."""
        self.steps += 1
        self._n_before = self.log.total
        out = self.guard.update(now_s, packets)
        return self.control(q, now_s, out.targets, out.scale)

    def control(self, q: Array, now_s: float, targets: Sequence[Pose], scale: float) -> SupervisedResult:
        """``step`` after the guard (its targets and velocity scale): the joint state's check,
        the controller, then ``judge``."""
        if type(q) is not np.ndarray or q.dtype is not _F64:
            q = np.asarray(q, dtype=float)
        if q.shape != self._zero.shape or not all_finite(q):
            return self._stop(now_s, NON_FINITE_STATE, f"q = {q.tolist()}", scale, None)
        try:
            res = self.controller.step(q, now_s, targets)
        except NonFiniteInputError as exc:  # cannot happen through the guard; defence in depth
            return self._stop(now_s, NON_FINITE_STATE, str(exc), scale, None)
        return self.judge(now_s, res, scale)

    def judge(self, now_s: float, res: Any, scale: float) -> SupervisedResult:
        """The controller's result as the q_dot to send: a failed step, a non-finite q_dot or
        one over the speed limits is a safe stop (logged); a relaxed step is logged; the
        q_dot is scaled by the guard's ``scale``. (``step``, and the compiled live cycle,
        ``vfkit.teleop.fastcycle``, for the steps it hands back.)"""
        n_before = self._n_before
        if res.status != "optimal":
            return self._stop(now_s, SOLVER_FAULT, f"{res.status}: {res.message}", scale, res)
        q_dot = res.q_dot
        if type(q_dot) is not np.ndarray or q_dot.dtype is not _F64:
            q_dot = np.asarray(q_dot, dtype=float)
        if q_dot.shape != self._zero.shape:
            return self._stop(now_s, NON_FINITE_Q_DOT, f"q_dot = {q_dot.tolist()}", scale, res)
        finite, _, excess_max = q_dot_excess(q_dot, self._q_dot_bound)
        if not finite:
            return self._stop(now_s, NON_FINITE_Q_DOT, f"q_dot = {q_dot.tolist()}", scale, res)
        if excess_max > 0.0:
            excess = np.abs(q_dot) - self.q_dot_max
            j = int(np.argmax(excess))
            return self._stop(
                now_s, VELOCITY_LIMIT,
                f"joint {j}: |q_dot| = {abs(q_dot[j]):.6g} > {self.q_dot_max[j]:.6g} rad/s", scale, res,
            )
        if getattr(res, "relaxed", ()):  # the strict QP was infeasible: the rows that gave way
            self.log.add(SafetyEvent(now_s, None, RELAXED, ", ".join(res.relaxed)), level=logging.INFO)
        new_events = self.log.since(n_before) if self.log.total > n_before else []
        q_dot = q_dot if scale == 1.0 else q_dot * scale
        if self._servo is not None and self._servo[0] != 0.0:
            q_dot = self._servo_limit(q_dot)
        return SupervisedResult(q_dot, res.status, scale, res, new_events)
