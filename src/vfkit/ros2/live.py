"""vfkit as the live ROS 2 node between two masters and two robots (``vfkit ros2 run``).

Per 1 ms cycle (``RealtimeRunner``): the latest joint states of both arms and the latest
master poses and buttons are taken from their topics; the masters drive the camera-frame
relative mappings (motion scaling, clutch re-anchoring) into pose packets; the
``SafetySupervisor`` checks them (``InputGuard``: NaN, jumps, non-unit quaternions, a
silent master) and solves the step's QP; the joint velocities (or the positions they lead
to) go out on each arm's command topic, the impedance and guidance forces on each master's
wrench topic, and every 100 ms the per-row distances, margins, relaxed rows and the status
on the diagnostics topic.

Safety, beyond the supervisor's: the loop starts only when every arm has sent joint states
(and, with the sas profile, its joint limits, which narrow the model's); it never publishes
a non-finite value; robot joint states older than ``watchdog_ms`` or a sample that moves a
joint by more than ``jump_rad`` stop the arms (a zero velocity command, then nothing) and
say why; after a stop the node waits for an explicit re-arm (any message on the ``rearm``
topic): the mappings then continue from where the arms are, never jumping to a target.
A second publisher already on a command topic keeps the node from starting.
"""

from __future__ import annotations

import math
import struct
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.errors import ConfigError, VfkitError
from vfkit.presets import make_controller
from vfkit.quat import Array
from vfkit.ros2 import fastcdr
from vfkit.ros2 import msgs as _msgs
from vfkit.ros2.config import WATCHDOG_FLOOR_MS, WATCHDOG_PERIODS, Ros2Config, Topic
from vfkit.ros2.cycle import advance as _advance
from vfkit.ros2.cycle import put_finite as _put_finite
from vfkit.ros2.endpoint import Ros2Participant, publication_count
from vfkit.ros2.guards import NamedJointStates, RearmSources, other_publishers
from vfkit.ros2.live_parts import (
    CommandFollow,
    DiagDraft,
    diag_values,
    percentiles,
    sigterm_stops,
    solve_state,
    warm_up,
)
from vfkit.ros2.names import dds_topic
from vfkit.ros2.sched import dds_threads_elsewhere, lock_memory
from vfkit.ros2.telemetry import Telemetry
from vfkit.ros2.transport import close as _close_transport
from vfkit.ros2.transport import participant as _participant
from vfkit.safety.guard import NON_FINITE, NON_UNIT_QUATERNION, SafetyEvent
from vfkit.safety.realtime import RealtimeRunner
from vfkit.teleop.cycle import TeleopCycle
from vfkit.teleop.master import default_camera

#: the ROS 2 node `vfkit ros2 run` is in ROS 2's graph (namespace /; vfkit.ros2.graph)
NODE_NAME = "vfkit"
#: the diagnostics' period (10 Hz: a monitoring channel; --record and --foxglove carry every step)
DIAG_PERIOD_S = 0.1
#: the re-arm topic is read on cycles k with k & REARM_POLL_MASK == 0 (every 16 ms at 1 kHz)
REARM_POLL_MASK = 15
LATENCY_CHUNK = 1 << 16

msgs: Any = _msgs  # Cyclone's IDL field types are not types mypy knows


class Ros2Error(VfkitError, RuntimeError):
    """The ROS 2 side is not as the node needs it (no robot, a second commander...)."""


class _DecodeJS:
    """A JointState topic's samples as (stamp s, positions)."""

    def __init__(self) -> None:
        self._d = fastcdr.JointStateDecoder()

    def __call__(self, b: bytes) -> tuple[float, tuple[float, ...]]:
        sec, nsec, pos = self._d(b)
        return sec + 1e-9 * nsec, pos


#: the hot topics' decoders (vfkit.ros2.fastcdr; a class: one decoder per subscription);
#: others are deserialised by Cyclone
_DECODERS: dict[str, Any] = {
    "sensor_msgs/msg/JointState": _DecodeJS,  # (stamp s, positions)
    "std_msgs/msg/Float64MultiArray": fastcdr.float64_data,  # data
    "geometry_msgs/msg/PoseStamped": fastcdr.pose_stamped,  # (position, (w, x, y, z))
    "sensor_msgs/msg/Joy": fastcdr.joy_buttons,  # buttons
}


class Latest:
    """The newest sample of a subscription (decoded) and when it arrived (monotonic s).

    An input topic has one publisher: once a sample comes from a second one, everything that
    arrives is refused while more than one is matched (counted in ``refused``; ``crowded``
    says how many publishers there were). The count is asked only then (the samples' writer
    handle is compared otherwise: nothing in the normal cycle)."""

    def __init__(self, part: Ros2Participant, topic: Topic, decode: Any = None) -> None:
        self.topic = topic
        self.reader = part.subscription(topic.name, topic.type, topic.qos, topic.depth)
        cls = _msgs.TYPES[topic.type][0]
        dec = decode or _DECODERS.get(topic.type, cls.deserialize)
        self._decode = dec() if isinstance(dec, type) else dec
        self.sample: Any = None
        self.t_s = -math.inf
        self.count = 0
        self.bad = 0
        self.refused = 0
        self.crowded = 0
        self._owner = 0  # the instance handle of the one writer whose samples are taken

    def poll(self, now_s: float) -> bool:
        """Take what arrived (the newest valid sample); True when something new did."""
        data, n, writer = fastcdr.take_newest_from(self.reader)
        if data is None:
            return False
        if writer != self._owner or self.crowded:  # another writer, or two seen: how many now?
            pubs = publication_count(self.reader)  # (a writer is matched before its data is taken)
            if pubs > 1:  # everything refused until one is left, the first writer's too
                self.crowded = pubs
                self.refused += n
                return False
            self._owner = writer  # the only one (the first, or a driver that came back)
        self.crowded = 0
        try:
            self.sample = self._decode(data)
        except (ValueError, struct.error, UnicodeDecodeError):
            self.bad += 1  # a malformed sample: as if nothing arrived
            return False
        self.t_s = now_s
        self.count += n
        return True


class LiveNode:
    """The live loop's state: subscriptions, publishers, controller, supervisor, mappings."""

    def __init__(
        self,
        *,
        preset: Any,
        workspace: Any,
        config: Ros2Config,
        part: Ros2Participant | None = None,
        log: Any = None,
    ) -> None:
        self.preset = preset
        self.ws = workspace
        self.cfg = config
        self.part = part or _participant(config.transport, NODE_NAME, gid_size=config.gid_size)
        self.log = log or (lambda msg: print(f"vfkit ros2: {msg}", file=sys.stderr, flush=True))
        self.n_arm = [r.n for r in workspace.robots]
        self.cols = [slice(sum(self.n_arm[:i]), sum(self.n_arm[: i + 1])) for i in range(2)]
        c = config
        self.js = [
            Latest(self.part, c.arm_topic(a, "joint_states"), NamedJointStates(c.joint_names_of(a, n)))
            for a, n in enumerate(self.n_arm)
        ]
        #: the watchdog in force (ms): [ros2].watchdog_ms, else derived at start (wait_ready)
        self.watchdog_ms = c.watchdog_ms if c.watchdog_ms is not None else WATCHDOG_FLOOR_MS
        self.lim = (
            [
                (Latest(self.part, c.arm_topic(a, "q_min")), Latest(self.part, c.arm_topic(a, "q_max")))
                for a in range(2)
            ]
            if c.profile == "sas"
            else []
        )
        self.pose = [Latest(self.part, c.master_topic(m, "pose")) for m in range(2)]
        self.buttons = [Latest(self.part, c.master_topic(m, "buttons")) for m in range(2)]
        self.rearm_in = RearmSources(
            self.part, self.part.subscription(c.rearm, "sensor_msgs/msg/Joy", "default", 10), c.rearm_from
        )
        self._said: dict[str, float] = {}  # what was said when (monotonic s), said again after 1 s
        self._command_topics = [c.arm_topic(a, "command") for a in range(2)]
        self.cmd_out: list[Any] = []
        self.wrench_out = [
            self.part.publisher(c.master_topic(m, "wrench").name, "geometry_msgs/msg/WrenchStamped")
            for m in range(2)
        ]
        #: the outgoing messages' buffers, updated in place each cycle (fastcdr.Frame)
        self._wrench_frames = [fastcdr.Frame.wrench_stamped("master") for _ in range(2)]
        self._positions = c.command == "positions"
        self._stamped_cmd = self._positions and c.profile != "sas"  # CRTK servo_jp: a JointState
        self._cmd_frames = [
            fastcdr.Frame.joint_state("", (), n) if self._stamped_cmd else fastcdr.Frame.float64_multiarray(n)
            for n in self.n_arm
        ]
        self._dt = 1.0 / c.rate_hz
        self._zero_q = np.zeros(sum(self.n_arm))
        self.diag_out = self.part.publisher(c.diagnostics, "diagnostic_msgs/msg/DiagnosticArray")
        self.stopped: str | None = "not started"
        self.stops: list[tuple[float, str]] = []
        self.q = np.zeros(sum(self.n_arm))
        self.q_cmd: Array | None = None
        #: per arm: the last joint-state sample's positions (a tuple; () before the first)
        self._prev_list: list[tuple[float, ...]] = [(), ()]
        self._prev_t = [0.0, 0.0]
        self._prev_arrival = [0.0, 0.0]
        self._zero_sent = False
        self._last_diag = -math.inf
        self._master_seen = [False, False]
        self._master_prev: list[tuple[float, Array] | None] = [None, None]
        self.commands_sent = 0
        self._cycle_k = 0
        self.seq = 0
        self._step_dt = 0.0
        self._now_s = 0.0
        #: what step() leaves for after_send(): its time, its supervisor output, whether to
        #: send wrenches (not while stopped)
        self._cycle_now = 0.0
        self._cycle_out: Any = None
        self._cycle_forces = False
        self._diag: DiagDraft | None = None  # the diagnostics message in the making
        self._master_stamp = [0.0, 0.0]
        self._fresh = [False, False]  # which master sent a new pose this cycle
        #: per master pose: wall time of the first command written after it arrived minus
        #: its stamp (s), the master-sample-to-command latency; kept in chunks of LATENCY_CHUNK
        #: (a new chunk is one allocation, its pages mapped as they are written: growing one
        #: array by a copy took a millisecond-long cycle once a run; ``latencies()``)
        self._latency_chunks = [np.empty(LATENCY_CHUNK)]
        self._latency_i = 0
        self.n_latency = 0
        self._last_step_s: float | None = None
        self.ctrl: Any = None
        self.follow: Any = None  # the servo mode's rule (vfkit.controller.servo.CommandFollow)
        self.sup: Any = None
        #: --record / --foxglove (vfkit.ros2.telemetry): fed each cycle by run_live
        self.telemetry: Any = None
        self.q_in: Array | None = None  # the q of the current step
        self.forces: tuple[Array, Array] = (np.zeros(3), np.zeros(3))  # last sent to the masters

    # -- start-up ------------------------------------------------------------------------
    def refuse_other_commanders(self, wait_s: float = 0.5) -> None:
        """Ros2Error when another node already publishes on a command topic (seen in DDS
        discovery's data: no probe endpoint that other vendors' graphs would list)."""
        names = {dds_topic(t.name): t.name for t in self._command_topics}
        for dds, n in other_publishers(self.part, list(names), wait_s).items():
            raise Ros2Error(
                f"another publisher is already on {names[dds]} ({n}): one node commands an arm "
                "(as sas_robot_driver accepts one); stop it first"
            )

    def wait_ready(self, timeout_s: float) -> None:
        """Block until every arm has sent joint states (and limits with sas); then build the
        controller with the model's joint limits narrowed to the drivers'."""
        t_end = time.monotonic() + timeout_s
        need = self.js + [x for pair in self.lim for x in pair]
        while True:
            now = time.monotonic()
            for s in need:
                s.poll(now)
            crowded = [f"{s.topic.name} ({s.crowded} publishers)" for s in need if s.crowded]
            if crowded:
                raise Ros2Error(f"more than one publisher on {', '.join(crowded)}: stop the other one")
            bad = [f"{s.topic.name}: {s.sample[2]}" for s in self.js if s.sample is not None and s.sample[2]]
            if bad:
                raise Ros2Error("; ".join(bad))
            missing = [s.topic.name for s in need if s.sample is None]
            if not missing:
                break
            if now > t_end:
                raise Ros2Error(
                    f"no message within {timeout_s:g} s on {', '.join(missing)}: is the robot driver running?"
                )
            time.sleep(0.005)
        self._derive_watchdog()
        robots = list(self.ws.robots)
        for a in range(2):
            q = np.asarray(self.js[a].sample[1], dtype=float)
            if q.shape != (self.n_arm[a],) or not np.isfinite(q).all():
                raise Ros2Error(
                    f"{self.js[a].topic.name}: {q.size} joint positions {q.tolist()}, expected "
                    f"{self.n_arm[a]} finite values for arm R{a + 1}"
                )
            if self.lim:
                lo = np.asarray(self.lim[a][0].sample, dtype=float)
                hi = np.asarray(self.lim[a][1].sample, dtype=float)
                if (
                    lo.shape != q.shape
                    or hi.shape != q.shape
                    or not (np.isfinite(lo).all() and np.isfinite(hi).all())
                ):
                    raise Ros2Error(
                        f"R{a + 1}: the driver's joint limits {lo.tolist()} .. {hi.tolist()} "
                        f"are not {q.size} finite values each"
                    )
                r = robots[a]
                q_min, q_max = np.maximum(r.q_min, lo), np.minimum(r.q_max, hi)
                if np.any(q_min >= q_max):
                    raise Ros2Error(f"R{a + 1}: the driver's joint limits do not overlap the model's")
                robots[a] = replace(r, q_min=q_min, q_max=q_max)
            self.q[self.cols[a]] = q
            self._prev_list[a] = tuple(q.tolist())
            self._prev_t[a] = self.js[a].sample[0] or self.js[a].t_s
            self._prev_arrival[a] = self.js[a].t_s
        self.ws = replace(self.ws, robots=tuple(robots))
        self._build()
        self.stopped = None
        self.log(f"ready: joint states from both arms; preset {self.preset.name}, profile {self.cfg.profile}")

    def _derive_watchdog(self, window_s: float = 0.3) -> None:
        """``watchdog_ms`` unset: WATCHDOG_PERIODS of the slower driver's joint-state period,
        observed over ``window_s``, and at least WATCHDOG_FLOOR_MS; said on stderr."""
        if self.cfg.watchdog_ms is not None:
            self.log(f"watchdog {self.watchdog_ms:g} ms ([ros2].watchdog_ms)")
            return
        c0 = [s.count for s in self.js]
        t0 = time.monotonic()
        while time.monotonic() - t0 < window_s:  # (a reader keeps the newest sample: polled each ms)
            time.sleep(0.001)
            for s in self.js:
                s.poll(time.monotonic())
        dt = time.monotonic() - t0
        periods = [dt / max(s.count - c, 1) for s, c in zip(self.js, c0)]
        self.watchdog_ms = max(WATCHDOG_FLOOR_MS, WATCHDOG_PERIODS * max(periods) * 1e3)
        self.log(
            f"watchdog {self.watchdog_ms:.0f} ms: joint states every "
            f"{' and '.join(f'{p * 1e3:.1f}' for p in periods)} ms (R1, R2); the larger of "
            f"{WATCHDOG_FLOOR_MS:g} ms and {WATCHDOG_PERIODS:g} periods ([ros2].watchdog_ms sets it)"
        )

    def _build(self) -> None:
        self.ctrl = make_controller(self.preset, self.ws)
        self.follow = CommandFollow.make(self.ctrl, self.q, self._dt)  # servo mode: rows at the command
        self._q_dot_max = np.asarray(self.ctrl.joint_limits.q_dot_max, dtype=float)
        #: per arm: 1.5 q_dot_max of each joint (the jump check, as floats)
        self._jump_v = [tuple((1.5 * self._q_dot_max[c]).tolist()) for c in self.cols]

        self._reasons = (NON_FINITE, NON_UNIT_QUATERNION)
        self._safety_event = SafetyEvent
        ws_now = replace(self.ws, q0=self.q.copy())
        self.tele = TeleopCycle(
            ws=ws_now, preset=self.preset, ctrl=self.ctrl, camera=default_camera(self.ws.suture_site),
            supervised=True,
        )
        self.sup = self.tele.sup
        self.states = self.tele.states
        self._warm_up()
        for t in self._command_topics:
            # keep last 10 (rmw's default) on the writer: a reader a moment behind still gets
            # every command (the readers keep the last one; docs/ros2.md, "Names, types, QoS")
            self.cmd_out.append(self.part.publisher(t.name, t.type, t.qos))

    def _warm_up(self, steps: int = 30) -> None:
        """The cycle's code run before the loop (vfkit.ros2.live_parts.warm_up)."""
        warm_up(self, steps)

    # -- the cycle -------------------------------------------------------------------------
    def read_q(self) -> Array:
        now = time.monotonic()
        for a, s in enumerate(self.js):
            if s.poll(now):
                t_pub, pos, problem = s.sample  # a tuple of floats (fastcdr): checked without numpy
                if problem is not None:
                    self._stop(f"R{a + 1} sent joint states on {s.topic.name} with {problem}")
                    continue
                if len(pos) != self.n_arm[a] or not all(map(math.isfinite, pos)):
                    self._stop(f"R{a + 1} sent joint states {list(pos)} (not {self.n_arm[a]} finite values)")
                    continue
                last = self._prev_list[a]
                if last and self.stopped is None:
                    # a joint can move q_dot_max dt between two samples dt apart; more is a fault.
                    # dt: the shorter of the driver's stamps' and the arrivals' (a stamp far
                    # ahead does not excuse a jump)
                    dt_stamp = (t_pub if t_pub > 0 else now) - self._prev_t[a]
                    dt_s = max(min(dt_stamp, now - self._prev_arrival[a]), 0.0)
                    jr = self.cfg.jump_rad
                    for x, p, v in zip(pos, last, self._jump_v[a]):  # (a loop: no generator each cycle)
                        if abs(x - p) > jr + v * dt_s:
                            self._jumped(a, pos, last, dt_s)
                            break
                self._prev_t[a] = t_pub or now
                self._prev_arrival[a] = now
                self._prev_list[a] = pos
                self.q[self.cols[a]] = pos
            elif s.crowded and self.stopped is None:
                self._stop(f"{s.crowded} publishers on {s.topic.name}: one driver per arm; stop the other")
            age_ms = (now - s.t_s) * 1e3
            if self.stopped is None and age_ms > self.watchdog_ms:
                self._stop(
                    f"R{a + 1}'s joint states are {age_ms:.1f} ms old "
                    f"(watchdog {self.watchdog_ms:g} ms): "
                    "is its driver running?"
                )
        return self.q if self.telemetry is None else self.q.copy()  # (the telemetry keeps each q)

    def _jumped(self, a: int, pos: Any, last: Any, dt_s: float) -> None:
        q, prev = np.array(pos), np.array(last)
        allowed = self.cfg.jump_rad + 1.5 * self._q_dot_max[self.cols[a]] * dt_s
        j = int(np.argmax(np.abs(q - prev) - allowed))
        self._stop(
            f"R{a + 1}'s joint {j + 1} jumped by {abs(q[j] - prev[j]):.4f} rad between two "
            f"samples {dt_s * 1e3:.1f} ms apart (allowed {allowed[j]:.4f} rad: jump_rad "
            f"{self.cfg.jump_rad:g} + 1.5 q_dot_max dt)"
        )

    def _stop(self, why: str) -> None:
        if self.stopped is None:
            self.stopped = why
            self.stops.append((time.monotonic(), why))
            nodes = ", ".join(self.cfg.rearm_from)
            src = f" or publish on {self.cfg.rearm} from {nodes}" if nodes else ""
            self.log(f"STOPPED: {why}; type 'rearm' here{src} to re-arm")
            self._zero_sent = False

    def _masters(self, now: float) -> list[bool]:
        """Update the master devices from their topics; which sent something new. Their arrays
        are written in place (``TeleopCycle.run``'s buffers): no array is made in the cycle."""
        fresh = [False, False]
        for m in range(2):
            dev = self.tele.masters[m]
            buttons, pose = self.buttons[m], self.pose[m]
            if buttons.poll(now):
                b = buttons.sample
                dev.clutch = bool(b and b[0])
            for s in (buttons, pose):
                if s.crowded:
                    self._say(f"refusing {s.topic.name}: {s.crowded} publishers (one device per master)")
            if pose.poll(now):
                pp, qq, self._master_stamp[m] = pose.sample
                reason = self._bad_master_pose(pp, qq)
                if reason is not None:  # refused before the mapping (it would normalise it)
                    self.sup.log.add(self._safety_event(self._now_s, m, reason, f"master {m + 1}: {pp} {qq}"))
                    continue
                prev = self._master_prev[m]
                if prev is not None and now > prev[0]:  # (pp is finite: checked above)
                    d = max(now - prev[0], 1e-3)  # as numpy's (pos - prev) / d, float by float
                    (x, y, z), (px, py, pz), v = pp, prev[1], dev.velocity
                    v[0], v[1], v[2] = (x - px) / d, (y - py) / d, (z - pz) / d
                self._master_prev[m] = (now, pp)
                if not self._master_seen[m]:  # the first sample anchors the mapping
                    self._master_seen[m] = True
                    mp = self.tele.mappings[m]  # (a bad pose was refused above)
                    mp.master_anchor_p = np.array(pp, dtype=float)
                    mp.master_anchor_r = fla.unit(np.array(qq, dtype=float))
                p, o = dev.position, dev.orientation  # (item by item: half a slice's cost from a tuple)
                p[0], p[1], p[2] = pp
                o[0], o[1], o[2], o[3] = qq
                fresh[m] = True
        return fresh

    def _bad_master_pose(self, pos: Any, ori: Any) -> str | None:
        """The guard's reason to refuse a master pose (position, w x y z) as it arrives, or
        None (on the decoded floats: a few of them, quicker without numpy)."""
        if not (all(map(math.isfinite, pos)) and all(map(math.isfinite, ori))):
            return self._reasons[0]
        w, x, y, z = ori
        if abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) > self.sup.guard.config.quat_norm_tol:
            return self._reasons[1]
        return None

    def step(self, q: Array, now_s: float) -> Array:
        """The supervised step: q_dot to send (zeros when stopped). Without telemetry (whose
        ring buffer keeps each cycle's own arrays) the cycle is ``TeleopCycle.run``: one
        compiled call when nothing unusual happens, its q_dot and forces in its buffers (the
        forces straight into the wrench messages), else the Python path as before."""
        now = time.monotonic()
        self._now_s = now_s
        self.q_in = q
        self._step_dt = now_s - self._last_step_s if self._last_step_s is not None else 0.0
        self._last_step_s = now_s
        self._cycle_k += 1
        if not self._cycle_k & REARM_POLL_MASK:  # (a person's action: read every 16th cycle)
            self._poll_rearm(now_s)
        fresh = self._fresh = self._masters(now)
        self._cycle_now, self._cycle_out, self._cycle_forces = now, None, False
        self._cycle_fast: Any = None
        if self.stopped is not None:
            if self.telemetry is not None:  # the recorded tooltips follow the arms while they hold
                self.states = self.ctrl.states(q)
            return np.zeros_like(q)
        # streaming positions, the arm is driven along the commanded path: the step is solved
        # where that path is (q_cmd), so that each command is one step of a QP whose rows hold
        # at its start; the measured q lags it by the transport and the driver (and is checked
        # against it: follow_rad)
        q_solve = self.q_cmd if (self.cfg.command == "positions" and self.q_cmd is not None) else q
        q_solve = solve_state(self, q, q_solve)  # a servo model: at the command sent (live_parts)
        if q_solve is None:
            return np.zeros_like(q)
        tele = self.tele
        if not any(self._master_seen):  # no master yet: the targets held, no timeout counted
            out = tele.hold(q_solve, now_s).supervised
        elif self.telemetry is None:
            w1, w2 = self._wrench_frames
            cs = tele.run(q_solve, now_s, fresh, (w1.values, w2.values))
            if cs is None:  # done in compiled code: q_dot finite, forces in the wrench messages
                self.states = tele.states
                self._cycle_fast, self._cycle_forces = tele.fast, True
                return tele.fast.q_dot  # type: ignore[no-any-return]
            out = cs.supervised
        else:
            out = tele.step(q_solve, now_s, fresh).supervised
        res = out.result
        if res is not None:
            self.states = res.states
        q_dot = np.asarray(out.q_dot, dtype=float)
        if not np.isfinite(q_dot).all():  # the supervisor never returns one; never publish one
            q_dot = np.zeros_like(q)
        self._cycle_out, self._cycle_forces = out, True
        return q_dot

    def after_send(self) -> None:
        """The cycle's work after its commands are out (RealtimeRunner's ``after``): the
        wrenches to the masters (from this step's tooltips), then the diagnostics every 100 ms.
        Neither delays the commands."""
        if self._cycle_forces:
            self._forces()
        out, fast = self._cycle_out, getattr(self, "_cycle_fast", None)
        if fast is not None and self._diag is None and self._cycle_now - self._last_diag >= DIAG_PERIOD_S:
            out = fast.supervised()  # a compiled cycle's outcome, made when the diagnostics take it
        self._diagnostics(self._cycle_now, out)

    def _forces(self) -> None:
        fast = getattr(self, "_cycle_fast", None)
        if fast is not None:  # the compiled cycle wrote the finite forces into the messages
            F = self.forces = fast.forces
            bits = fast.bits
        else:
            F = self.forces = self.tele.forces(self.states)
            bits = -1
        sec, nsec = divmod(time.time_ns(), 1_000_000_000)
        for m in range(2):
            frame = self._wrench_frames[m]
            sent = (bits >> m) & 1 if bits >= 0 else _put_finite(frame.values, F[m])
            if sent:  # a non-finite force is not sent
                frame.stamp[0], frame.stamp[1] = sec, nsec  # type: ignore[index]
                fastcdr.write_frame(self.wrench_out[m], frame)

    def send_q_dot(self, q_dot: Array) -> None:
        if not self.cmd_out:
            return
        if self.stopped is not None:
            if self._zero_sent or self._positions:
                return  # a stop sends one zero velocity, then nothing (a position command holds)
            q_dot = self._zero_q
            self._zero_sent = True
        # a position command moves the arm by q_dot over one period, the step the QP was solved
        # for, also when the loop fell behind: integrating a late step's q_dot over the longer
        # time would carry the arm past boundaries the rows hold for one period (1.4 mm past an
        # entry sphere was seen); a late loop moves the arm more slowly instead.
        # Streamed from the last commanded position, not the measured one: a measurement a
        # cycle old would take back part of the last command every cycle. One compiled call
        # (vfkit.ros2.cycle.advance) writes both arms' commands into their messages' buffers;
        # a non-finite q_dot is sent as zeros.
        positions = self._positions
        if positions and self.q_cmd is None:
            self.q_cmd = self.q.copy()
        f1, f2 = self._cmd_frames
        lags = _advance(
            self.q_cmd if positions else self.q, self.q, np.asarray(q_dot, dtype=float), self._dt,
            positions, self.n_arm[0], f1.values, f2.values,
        )
        if self._stamped_cmd:
            sec, nsec = divmod(time.time_ns(), 1_000_000_000)
            for f in self._cmd_frames:
                f.stamp[0], f.stamp[1] = sec, nsec  # type: ignore[index]
        fastcdr.write_frame(self.cmd_out[0], f1)
        fastcdr.write_frame(self.cmd_out[1], f2)
        if self.follow is not None:
            self.follow.advance(q_dot if lags[2] else self._zero_q)
        if positions and self.stopped is None:
            for a in range(2):
                if lags[a] > self.cfg.follow_rad:  # (_stop says only the first)
                    self._stop(
                        f"R{a + 1} does not follow its position commands: {lags[a]:.3f} rad behind "
                        f"(follow_rad {self.cfg.follow_rad:g})"
                    )
        self.commands_sent += 1
        if self.stopped is None:  # each master pose that arrived this cycle: its stamp to now
            t_now = time.time()
            for m in range(2):
                stamp = self._master_stamp[m]
                if self._fresh[m] and stamp > 0.0:
                    i = self._latency_i
                    if i == LATENCY_CHUNK:
                        self._latency_chunks.append(np.empty(LATENCY_CHUNK))
                        i = 0
                    self._latency_chunks[-1][i] = t_now - stamp
                    self._latency_i = i + 1
                    self.n_latency += 1

    def latencies(self) -> Array:
        """Every master-sample-to-command latency so far (s), in order."""
        return np.concatenate(self._latency_chunks)[: self.n_latency]

    def _say(self, msg: str, every_s: float = 1.0) -> None:
        """``log`` a message, at most once per ``every_s`` for the same text."""
        now = time.monotonic()
        if now - self._said.get(msg, -math.inf) >= every_s:
            self._said[msg] = now
            self.log(msg)

    def _poll_rearm(self, now_s: float) -> None:
        n0 = self.rearm_in.n_refused
        who = self.rearm_in.poll()
        if self.rearm_in.n_refused > n0:
            allowed = list(self.cfg.rearm_from) or "none: only 'rearm' typed on the node's terminal"
            self._say(
                f"re-arm refused: a message on {self.cfg.rearm} from {self.rearm_in.last_refused} "
                f"(allowed: [ros2].rearm_from = {allowed})"
            )
        if who is not None and self.stopped is not None:
            self._rearm(now_s, who)

    def _rearm(self, now_s: float, who: str = "") -> None:
        now = time.monotonic()
        stale = [a for a, s in enumerate(self.js) if (now - s.t_s) * 1e3 > self.watchdog_ms]
        if stale:
            self._say(f"re-arm refused: R{stale[0] + 1}'s joint states are still stale")
            return
        self.tele.reanchor(self.q, now_s)
        self.states = self.tele.states
        self.q_cmd = self.q.copy()
        if self.follow is not None:
            self.follow.reset(self.q)
        self.log(f"re-armed ({who}) after: {self.stopped}")
        self.stopped = None

    def _diagnostics(self, now: float, out: Any) -> None:
        """Every DIAG_PERIOD_S a DiagnosticArray of this step's rows, spread over four cycles
        so that no cycle carries much of it (the diagnostics cycles were the ones nearest to
        an overrun): this cycle keeps a copy of the step's buffer (the next step overwrites
        it), the next computes the rows from it, the one after formats them, the fourth
        encodes and writes the message (stamped with this step's time)."""
        d = self._diag
        if d is not None:
            if d.stage == "rows":
                d.rows = d.result.diagnostics() if d.result is not None else None
                d.stage = "format"
            elif d.stage == "format":
                d.values = diag_values(d.rows, d.relaxed, d.scale, d.sent)
                d.stage = "write"
            else:
                self._diag = None
                sec, nsec = divmod(d.t_ns, 1_000_000_000)  # the stamp of the step described
                status = (d.level, "vfkit", d.message, "vfkit", d.values)
                fastcdr.write_raw(self.diag_out, fastcdr.diagnostic_array(sec, nsec, "", [status]))
            return
        if now - self._last_diag < DIAG_PERIOD_S:
            return
        self._last_diag = now
        d = DiagDraft(t_ns=time.time_ns(), sent=self.commands_sent)
        if self.stopped is not None:
            d.level, d.message = msgs.ERROR, f"stopped: {self.stopped}"
        elif out is not None:
            if out.status != "optimal":
                d.level, d.message = msgs.WARN, f"safe stop this step: {out.status}"
            d.scale = out.scale
            res = out.result
            if res is not None:
                d.relaxed = res.relaxed
                rt = res.row_table
                if res.step_buffer is not None and rt is not None and all(k for _, _, k in rt.blocks):
                    # every row's distance is in the step's buffer: a copy is all this cycle keeps
                    d.result = res._replace(step_buffer=res.step_buffer.copy())
                else:  # rows computed from the arm states (views the next step changes): now
                    d.rows, d.stage = res.diagnostics(), "format"
        self._diag = d


def run_live(
    *,
    preset: Any,
    workspace: Any,
    config: Ros2Config,
    duration_s: float | None = None,
    ready_timeout_s: float = 10.0,
    log: Any = None,
    record: str | None = None,
    record_rate_hz: float | None = 100.0,
    foxglove_port: int | None = None,
    foxglove_host: str = "127.0.0.1",
    foxglove_rate_hz: float = 50.0,
) -> dict[str, Any]:
    """``vfkit ros2 run``: wait for the robots, then the fixed-rate loop until ``duration_s``
    (or Ctrl-C / SIGTERM); returns the loop's statistics and the node's stops.

    ``record``: write the export's channels to this .mcap while running (``record_rate_hz``,
    None: every cycle); ``foxglove_port``: stream them to Foxglove at ``foxglove_rate_hz``
    (vfkit.ros2.telemetry). The file is finished and renamed however the run ends."""
    from dataclasses import asdict

    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise ConfigError("--seconds", duration_s, "a duration > 0 s")
    tel = None
    if record is not None or foxglove_port is not None:
        tel = Telemetry(
            workspace=workspace, preset=preset, loop_rate_hz=config.rate_hz, record=record,
            record_rate_hz=record_rate_hz, foxglove_port=foxglove_port, foxglove_host=foxglove_host,
            foxglove_rate_hz=foxglove_rate_hz, log=log,
            meta={"ros2": asdict(config) | {"topics": {r: t.name for r, t, _ in config.topics()}}},
        )
    node = LiveNode(preset=preset, workspace=workspace, config=config, log=log)
    if tel is not None:
        tel.start()  # a file that cannot be written or a port in use: refused before anything moves
    stats = None
    scheduling = ""
    try:
        node.refuse_other_commanders()
        node.wait_ready(ready_timeout_s)
        if tel is not None:
            tel.ws = node.ws  # the drivers' joint limits, for the recorded set-up
        node.telemetry = tel

        class _Arms:
            n = int(sum(node.n_arm))

            def read_q(self) -> Array:
                return node.read_q()

            def send_q_dot(self, q_dot: Array) -> None:
                node.send_q_dot(q_dot)
                self.q_dot = q_dot

        arms = _Arms()

        def after() -> None:  # after the commands: wrenches, diagnostics, telemetry
            node.after_send()
            if tel is not None and node.q_in is not None:
                tel.push(node._now_s, node.q_in, arms.q_dot, node.states, node.sup.guard.targets, node.forces)  # noqa: SLF001

        runner = RealtimeRunner(
            robot=arms, step=node.step, rate_hz=config.rate_hz, spin_ns=int(config.spin_us * 1e3),
            after=after, rt_priority=config.rt_priority, cpu=config.cpu,
        )
        dds_note = dds_threads_elsewhere(config.cpu, config.rt_priority)
        mem_note = lock_memory(config.lock_memory)  # after the warm-up: its code is mapped
        try:
            with sigterm_stops(runner):
                stats = runner.run(duration_s=duration_s)
            scheduling = "; ".join(x for x in (runner.scheduling, dds_note, mem_note) if x)
            scheduling = scheduling or "not pinned, normal scheduler"
            node.log(f"loop scheduling: {scheduling}")
        finally:
            if node.stopped is None:  # the end of the run: one last zero velocity (positions hold)
                node.stopped = "the run ended"
                node._zero_sent = False  # noqa: SLF001
            node.send_q_dot(np.zeros(int(sum(node.n_arm))))
    finally:
        tel_summary = None
        if tel is not None:  # however the run ends (SIGTERM, Ctrl-C, an error): a complete file
            tel_summary = tel.close({
                "stops": "; ".join(why for _, why in node.stops) or "none",
                "commands_sent": str(node.commands_sent),
                "stopped_by": stats.stopped_by if stats is not None else "an exception (SIGTERM?)",
            })
        _close_transport(node.part)  # an rclpy node leaves the graph at once
    return _summary(node, stats, scheduling, tel_summary)


def _summary(node: LiveNode, stats: Any, scheduling: str, tel_summary: Any) -> dict[str, Any]:
    """What ``vfkit ros2 run`` prints when it ends: the loop's statistics, the stops, what was
    sent and refused, the watchdog in force, and the telemetry's summary."""
    out = {
        "stopped_by": stats.stopped_by,
        "loop": stats.summary(),
        "scheduling": scheduling,
        "late_per_10k": stats.late_per_10k,
        "late_by_cause": {
            k: 1e4 * v / max(stats.cycles, 1)
            for k, v in (("overrun", stats.late_overrun), ("preempted", stats.late_preempted),
                         ("wake-up", stats.late_wakeup))
        },
        "cycles": stats.cycles,
        "late_cycles": [c.line() for c in stats.late_cycles],
        "stops": [why for _, why in node.stops],
        "commands_sent": node.commands_sent,
        "safety_events": dict(node.sup.counts) if node.sup else {},
        "master_to_command_ms": percentiles(node.latencies() * 1e3),
        "bad_samples": {s.topic.name: s.bad for s in node.js + node.pose + node.buttons if s.bad},
        "refused_samples": {s.topic.name: s.refused for s in node.js + node.pose + node.buttons if s.refused},
        "rearm_refused": node.rearm_in.refused,
        "watchdog_ms": node.watchdog_ms,
    }
    if tel_summary is not None:
        out["telemetry"] = tel_summary
    return out
