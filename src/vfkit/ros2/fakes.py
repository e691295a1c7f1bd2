"""Stand-ins for the hardware on the same ROS 2 topics, each its own process:
``vfkit ros2 fake-robot`` (both arms behind a sas_robot_driver-style interface, or CRTK) and
``vfkit ros2 fake-master`` (two haptic devices replaying a recorded master CSV).

The fake robot integrates the commands it receives (velocities held until the next one, for
at most ``command_timeout_s``; positions taken as they come), publishes joint states at
``rate_hz`` (optionally late by ``latency_ms`` and dropping a fraction ``dropout`` of
them) and its joint limits at 10 Hz, and refuses commands while more than one publisher is
on a command topic (as sas_robot_driver does). With a ``servo`` model (``--servo NAME``, or
the workspace's ``[workspace.R*.servo]``) the arms reach the commanded joints through it
(``vfkit.controller.servo``: delay, lag, limits, quantization, noise; docs/controller.md)
and the joint states are what their encoders read. ``record`` saves what it published: t, q.
"""

from __future__ import annotations

import collections
import math
import struct
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.controller.servo import ServoArm, ServoModel, get_servo
from vfkit.errors import ConfigError
from vfkit.fileio import save_npz
from vfkit.quat import Array
from vfkit.ros2 import fastcdr
from vfkit.ros2 import msgs as _msgs
from vfkit.ros2.config import Ros2Config
from vfkit.ros2.endpoint import Ros2Participant, publication_count
from vfkit.ros2.sched import fifo_process, lock_memory, pin_process

#: the ROS 2 nodes of `vfkit ros2 fake-robot` and `vfkit ros2 fake-master` (namespace /)
ROBOT_NODE_NAME = "vfkit_fake_robot"
MASTER_NODE_NAME = "vfkit_fake_master"

msgs: Any = _msgs  # Cyclone's IDL field types are not types mypy knows


def _log(msg: str) -> None:
    print(f"vfkit ros2: {msg}", file=sys.stderr, flush=True)


def _pin(config: Ros2Config) -> str:
    """``[ros2].fakes_cpu``: this stand-in's threads on that CPU (said on stderr)."""
    note = pin_process(config.fakes_cpu)
    if note:
        _log(note)
    return note


def _fifo(config: Ros2Config, above: int) -> str:
    """``[ros2].fakes_rt_priority`` (+ ``above``): every thread of this stand-in (its DDS
    threads made by now) SCHED_FIFO (said on stderr)."""
    note = fifo_process(config.fakes_rt_priority + above if config.fakes_rt_priority else 0)
    if note:
        _log(note)
    return f"; {note}" if note else ""


def _lock(config: Ros2Config) -> str:
    """``[ros2].lock_memory``: this stand-in's pages locked in RAM (said on stderr)."""
    note = lock_memory(config.lock_memory)
    if note:
        _log(note)
    return f"; {note}" if note else ""


def _gc_off() -> bool:
    """The cyclic garbage collector off for a stand-in's 1 kHz loop, as for the node's
    (RealtimeRunner): a full collection over a long run's logs takes tens of ms. Whether it
    was on."""
    import gc

    on = gc.isenabled()
    gc.collect()
    gc.disable()
    return on


def _gc_restore(on: bool) -> None:
    import gc

    if on:
        gc.enable()


def _sleep_until(t: float) -> None:
    """Sleep (no busy wait: the stand-ins share the machine with the node)."""
    d = t - time.monotonic()
    if d > 0:
        time.sleep(d)


def _servo_arm(workspace: Any, servo: Any, n: list[int], q0: Array, dt: float) -> Any:
    """The fake robot's servos: ``servo`` (a model or a preset name) for both arms, else the
    workspace's models; None when every arm is ideal."""
    if isinstance(servo, str):
        servo = get_servo(servo, where="--servo")
    models = (servo, servo) if isinstance(servo, ServoModel) else getattr(workspace, "servos", None)
    if models is None or all(m is None or m.is_ideal for m in models):
        return None
    ideal = get_servo("ideal")
    return ServoArm(tuple(m or ideal for m in models), tuple(n), q0, dt)


class FakeRobot:
    def __init__(
        self,
        *,
        workspace: Any,
        config: Ros2Config,
        rate_hz: float = 1000.0,
        latency_ms: float = 0.0,
        dropout: float = 0.0,
        seed: int = 0,
        command_timeout_s: float = 0.05,
        q0: Any = None,
        servo: Any = None,
    ) -> None:
        self.ws = workspace
        self.cfg = config
        self.scheduling = _pin(config)  # before the participant: its threads inherit the CPU
        self.part = Ros2Participant(node=ROBOT_NODE_NAME, gid_size=config.gid_size)
        # one above the master's: it preempts it (one FIFO priority does not preempt itself)
        self.scheduling += _fifo(config, 1)
        self.scheduling += _lock(config)
        self.n = [r.n for r in workspace.robots]
        q_start = np.asarray(workspace.q0 if q0 is None else q0, dtype=float)
        if q_start.shape != (sum(self.n),):
            raise ConfigError("q0", q_start.tolist(), f"{sum(self.n)} joint positions (rad), both arms")
        self.q = [q_start[sum(self.n[:a]) : sum(self.n[: a + 1])].copy() for a in range(2)]
        self.q_dot = [np.zeros(k) for k in self.n]
        self.cmd_t = [-math.inf, -math.inf]
        self.rate_hz = float(rate_hz)
        #: the arms behind their servos (None: the arm is the command, as before)
        self.servo = _servo_arm(workspace, servo, self.n, q_start, 1.0 / self.rate_hz)
        self.latency_s = float(latency_ms) * 1e-3
        self.dropout = float(dropout)
        self.rng = np.random.default_rng(seed)
        self.command_timeout_s = float(command_timeout_s)
        c = config
        self.js_out = [
            self.part.publisher(c.arm_topic(a, "joint_states").name, "sensor_msgs/msg/JointState")
            for a in range(2)
        ]
        self.lim_out = (
            [
                (
                    self.part.publisher(c.arm_topic(a, "q_min").name, "std_msgs/msg/Float64MultiArray"),
                    self.part.publisher(c.arm_topic(a, "q_max").name, "std_msgs/msg/Float64MultiArray"),
                )
                for a in range(2)
            ]
            if c.profile == "sas"
            else []
        )
        self.cmd_topics = [c.arm_topic(a, "command") for a in range(2)]
        self.cmd_in = [self.part.subscription(t.name, t.type, t.qos, 256) for t in self.cmd_topics]
        self.refusing = [False, False]
        self.names = [[f"R{a + 1}_joint{j + 1}" for j in range(self.n[a])] for a in range(2)]
        self._js_bytes = [fastcdr.JointStateEncoder(f"R{a + 1}", self.names[a]) for a in range(2)]
        self.history: list[tuple[float, Array]] = []
        self.commands = [0, 0]

    def _take_commands(self, now: float) -> None:
        for a in range(2):
            n_pubs = publication_count(self.cmd_in[a])
            if n_pubs > 1:
                if not self.refusing[a]:
                    _log(
                        f"refusing commands on {self.cmd_topics[a].name}: {n_pubs} publishers "
                        "(one node may command an arm)"
                    )
                self.refusing[a] = True
                self.q_dot[a][:] = 0.0
                self.cmd_in[a].take(N=64)
                continue
            if self.refusing[a]:
                _log(f"{self.cmd_topics[a].name}: one publisher again, accepting commands")
            self.refusing[a] = False
            data, n_got = fastcdr.take_newest_bytes(self.cmd_in[a], 256)
            if data is None:
                continue
            try:
                vals = (
                    fastcdr.float64_data(data) if self.cfg.profile == "sas" else fastcdr.joint_state(data)[2]
                )
            except (ValueError, struct.error, UnicodeDecodeError):
                _log(f"ignored a malformed command on {self.cmd_topics[a].name}")
                continue
            v = np.asarray(vals, dtype=float)
            if v.shape != (self.n[a],) or not np.isfinite(v).all():
                _log(f"ignored a command on {self.cmd_topics[a].name}: {v.tolist()}")
                continue
            self.commands[a] += n_got
            self.cmd_t[a] = now
            if self.cfg.command == "velocities":
                self.q_dot[a] = v
            else:
                self.q[a] = np.clip(v, self.ws.robots[a].q_min, self.ws.robots[a].q_max)
                self.q_dot[a][:] = 0.0

    def run(self, duration_s: float | None = None, record: str | None = None) -> dict[str, Any]:
        dt = 1.0 / self.rate_hz
        gc_on = _gc_off()  # (its full collection before the first release)
        t0 = time.monotonic()
        k = 0
        pending: collections.deque[tuple[float, list[Array]]] = collections.deque()
        try:
            while duration_s is None or time.monotonic() - t0 < duration_s:
                release = t0 + k * dt
                _sleep_until(release)
                now = time.monotonic()
                self._take_commands(now)
                for a in range(2):
                    if now - self.cmd_t[a] > self.command_timeout_s:
                        self.q_dot[a][:] = 0.0  # a driver's own watchdog
                    r = self.ws.robots[a]
                    self.q[a] = np.clip(self.q[a] + dt * self.q_dot[a], r.q_min, r.q_max)
                qs_now = self.q
                if self.servo is not None:
                    qm = self.servo.step(np.concatenate(self.q))
                    qs_now = [qm[: self.n[0]], qm[self.n[0] :]]
                self.history.append((now, np.concatenate(qs_now)))
                pending.append((now + self.latency_s, [q.copy() for q in qs_now]))
                while pending and pending[0][0] <= now:
                    _, qs = pending.popleft()
                    if self.dropout and self.rng.random() < self.dropout:
                        continue
                    sec, nsec = divmod(time.time_ns(), 1_000_000_000)
                    for a in range(2):
                        fastcdr.write_raw(self.js_out[a], self._js_bytes[a](sec, nsec, qs[a].tolist()))
                if k % max(1, int(self.rate_hz / 10)) == 0:
                    for a, (lo, hi) in enumerate(self.lim_out):
                        r = self.ws.robots[a]
                        fastcdr.write_raw(lo, fastcdr.float64_multiarray(r.q_min.tolist()))
                        fastcdr.write_raw(hi, fastcdr.float64_multiarray(r.q_max.tolist()))
                k += 1
        except KeyboardInterrupt:
            pass
        finally:
            _gc_restore(gc_on)
            if record:
                t = np.array([h[0] for h in self.history])
                q = np.array([h[1] for h in self.history]) if self.history else np.zeros((0, sum(self.n)))

                # t: time.monotonic() (one clock for every process of the machine)
                save_npz(Path(record), {"t_monotonic": t, "q": q})
        return {"steps": k, "commands": self.commands}


class FakeMaster:
    """Two masters replaying a recording: poses at ``rate_hz`` from the moment the node
    answers with a wrench (the first sample is repeated until then, so the node anchors its
    mappings there), buttons (clutch) as a CRTK device publishes them: when they change, and
    again every ``buttons_keepalive_s`` for a reader that came later; the wrenches received
    are logged."""

    #: the buttons are sent again after this long without a change (s)
    buttons_keepalive_s = 0.1

    def __init__(self, *, recording: Any, config: Ros2Config, rate_hz: float = 1000.0) -> None:
        self.rec = recording
        self.cfg = config
        self.rate_hz = float(rate_hz)
        self.scheduling = _pin(config)
        self.part = Ros2Participant(node=MASTER_NODE_NAME, gid_size=config.gid_size)
        self.scheduling += _fifo(config, 0)
        self.scheduling += _lock(config)
        self.pose_out = [
            self.part.publisher(config.master_topic(m, "pose").name, "geometry_msgs/msg/PoseStamped")
            for m in range(2)
        ]
        self.btn_out = [
            self.part.publisher(config.master_topic(m, "buttons").name, "sensor_msgs/msg/Joy")
            for m in range(2)
        ]
        self.wrench_in = [
            self.part.subscription(
                config.master_topic(m, "wrench").name, "geometry_msgs/msg/WrenchStamped", "default", 64
            )
            for m in range(2)
        ]
        self.wrenches: list[tuple[float, int, Array]] = []
        self._pose_bytes = fastcdr.PoseStampedEncoder("master")
        self._joy_bytes = fastcdr.JoyEncoder("", 1)
        self._buttons_sent: list[tuple[float, int] | None] = [None, None]  # (when, value)

    def _publish(self, sample: Any) -> None:
        pos, ori, cl, _ = sample
        now = time.monotonic()
        sec, nsec = divmod(time.time_ns(), 1_000_000_000)  # both poses sampled now
        for m in range(2):
            fastcdr.write_raw(self.pose_out[m], self._pose_bytes(sec, nsec, pos[m].tolist(), ori[m].tolist()))
        for m in range(2):
            b = int(bool(cl[m]))
            last = self._buttons_sent[m]
            if last is None or last[1] != b or now - last[0] >= self.buttons_keepalive_s:
                sec, nsec = divmod(time.time_ns(), 1_000_000_000)
                fastcdr.write_raw(self.btn_out[m], self._joy_bytes(sec, nsec, (b,)))
                self._buttons_sent[m] = (now, b)

    def _take_wrenches(self, t: float) -> bool:
        got = False
        for m in range(2):
            for data in fastcdr.take_all_bytes(self.wrench_in[m], 64):  # valid samples only
                try:
                    f = fastcdr.wrench_force(data)
                except (ValueError, struct.error, UnicodeDecodeError):
                    _log("ignored a malformed wrench")
                    continue
                self.wrenches.append((t, m, np.array(f)))
                got = True
        return got

    def run(
        self, *, wait_s: float = 30.0, log: str | None = None, duration_s: float | None = None
    ) -> dict[str, Any]:
        """Replay (after the wait for the node); ``duration_s``: the process's whole run, the
        wait included, the recording's last sample held once it ends (None: until it ends)."""
        dt = 1.0 / self.rate_hz
        gc_on = _gc_off()  # before the first sample (its full collection took ~50 ms at the replay's start)
        first = self.rec.sample(0.0)
        t_start = time.monotonic()
        t_end = math.inf if duration_s is None else t_start + duration_s
        t_wait = min(time.monotonic() + wait_s, t_end)
        while not self._take_wrenches(-1.0):
            if time.monotonic() > t_wait:
                waited = min(wait_s, t_end - t_start)
                _log(f"no wrench from the node within {waited:g} s; replaying anyway")
                break
            self._publish(first)
            time.sleep(dt)
        t0 = self.t0 = time.monotonic()
        k = 0
        last = first
        try:
            while t0 + k * dt < t_end:
                _sleep_until(t0 + k * dt)
                t = k * dt
                s = self.rec.sample(t)
                if s is None:
                    if duration_s is None:
                        break
                    s = last  # held until --seconds
                last = s
                self._publish(s)
                self._take_wrenches(t)
                k += 1
        except KeyboardInterrupt:
            pass
        finally:
            _gc_restore(gc_on)
            if log:

                w = self.wrenches
                save_npz(
                    Path(log),
                    {
                        # when the replay started, on time.monotonic() (the fake robot's clock too)
                        "t0_monotonic": np.array([getattr(self, "t0", math.nan)]),
                        "t": np.array([x[0] for x in w]),
                        "master": np.array([x[1] for x in w], dtype=np.int64),
                        "force": np.array([x[2] for x in w]) if w else np.zeros((0, 3)),
                    },
                )
        return {"samples": k, "wrenches": len(self.wrenches)}
