"""The ``[ros2]`` table of a TOML file: which topics vfkit's live node uses (docs/ros2.md).

```toml
[ros2]
profile = "sas"                    # sas (sas_robot_driver) or crtk (dVRK-style) robots
arms = ["/vfkit/R1", "/vfkit/R2"]  # each robot driver's namespace
masters = ["/vfkit/M1", "/vfkit/M2"]  # each haptic device's namespace (CRTK)
command = "positions"              # sas: positions (q + dt q_dot, held if vfkit stalls) or velocities
watchdog_ms = 100.0                # robot joint states older than this stop the arms (default:
                                   # the larger of 100 ms and 10 driver periods, said at start)
joint_names = [["R1_joint1", ...], ["R2_joint1", ...]]  # each arm's JointState names (any order)
rearm_from = ["/operator_console"]  # ROS 2 nodes whose messages on rearm re-arm (default: none,
                                   # only `rearm` typed on the node's terminal)
master_timeout_ms = 100.0          # master poses older than this hold the arms
diagnostics = "/vfkit/diagnostics"
rearm = "/vfkit/rearm"             # a message here re-arms after a stop
spin_us = 200.0                    # busy wait before each 1 ms release (0: sleep only)
cpu = 1                            # pin the node's loop to this CPU (default: not pinned)
rt_priority = 50                   # the loop (and its DDS receive thread) SCHED_FIFO (0: off, default)
fakes_cpu = 0                      # pin fake-robot and fake-master to this CPU (default: not pinned)
fakes_rt_priority = 40             # their threads SCHED_FIFO: master 40, robot 41 (0: off, default)
lock_memory = true                 # mlockall: the node's and stand-ins' pages stay in RAM (default: false)
gid_size = 16                      # ROS 2 graph gids: 16 (Iron, Jazzy and later) or 24 (Humble)
transport = "cyclone"              # the node's endpoints: Cyclone DDS (default) or "rclpy" (the
                                   # rclpy extra: the node under its name in every graph query)

[ros2.remap]                       # any topic by its role, e.g.
"R1.joint_states" = "/my_robot/get/joint_states"
```

Roles of an arm (R1, R2): ``joint_states``, ``q_min``, ``q_max`` (sas only), ``command``; of a
master (M1, M2): ``pose``, ``buttons``, ``wrench``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from vfkit.errors import ConfigError
from vfkit.ros2.names import check_topic

PROFILES = ("sas", "crtk")
ARM_ROLES = ("joint_states", "q_min", "q_max", "command")
MASTER_ROLES = ("pose", "buttons", "wrench")
_KEYS = (
    "profile",
    "arms",
    "masters",
    "command",
    "watchdog_ms",
    "master_timeout_ms",
    "diagnostics",
    "rearm",
    "remap",
    "rate_hz",
    "jump_rad",
    "spin_us",
    "follow_rad",
    "gid_size",
    "cpu",
    "rt_priority",
    "fakes_cpu",
    "fakes_rt_priority",
    "lock_memory",
    "joint_names",
    "rearm_from",
    "transport",
)
#: the node's transports (vfkit.ros2.transport; docs/ros2.md, "Transports")
TRANSPORTS = ("cyclone", "rclpy")
#: the watchdog when ``watchdog_ms`` is not set: the larger of this and WATCHDOG_PERIODS of
#: the joint-state period seen at start-up (docs/ros2.md, "What the node guarantees")
WATCHDOG_FLOOR_MS = 100.0
WATCHDOG_PERIODS = 10.0


@dataclass(frozen=True)
class Topic:
    """One topic of the live node: its ROS 2 name, type and QoS profile."""

    name: str
    type: str
    qos: str = "default"
    depth: int | None = None


@dataclass(frozen=True)
class Ros2Config:
    profile: str = "sas"
    arms: tuple[str, ...] = ("/vfkit/R1", "/vfkit/R2")
    masters: tuple[str, ...] = ("/vfkit/M1", "/vfkit/M2")
    #: positions: q + dt q_dot each cycle, which a driver holds if vfkit stalls (as the authors'
    #: VS050 driver takes them); velocities are held too, and run on while vfkit stalls
    command: str = "positions"
    #: joint states older than this stop the arms; None: derived at start-up from the
    #: drivers' period (WATCHDOG_FLOOR_MS, WATCHDOG_PERIODS), said on stderr
    watchdog_ms: float | None = None
    master_timeout_ms: float = 100.0
    diagnostics: str = "/vfkit/diagnostics"
    rearm: str = "/vfkit/rearm"
    rate_hz: float = 1000.0
    #: a joint-state sample that moves a joint by more than this from the last one is a fault
    jump_rad: float = 0.05
    #: with position commands: an arm more than this behind its commanded position is a fault
    follow_rad: float = 0.1
    #: the loop's busy wait before each release (RealtimeRunner.spin_ns); 0 sleeps only
    spin_us: float = 200.0
    #: the size of a gid on ros_discovery_info (vfkit.ros2.graph): rmw_dds_common/msg/Gid is
    #: 16 octets from Iron on, 24 in Humble; every ROS 2 process on the network must agree
    gid_size: int = 16
    #: the CPU the node's loop thread is pinned to (its DDS receive thread goes to the other
    #: CPUs, so its busy wait never keeps it from a sample); None: not pinned
    cpu: int | None = None
    #: SCHED_FIFO priority of the node's loop thread (and priority - 1 for its DDS receive
    #: thread); 0: the normal scheduler. Best effort: refused, the node says so and runs on
    rt_priority: int = 0
    #: the CPU `vfkit ros2 fake-robot` and `fake-master` are pinned to (all their threads);
    #: None: not pinned
    fakes_cpu: int | None = None
    #: SCHED_FIFO priority of every thread of fake-master, fake-robot one above (0: the
    #: normal scheduler)
    fakes_rt_priority: int = 0
    #: lock every page of the node and of the stand-ins in RAM (mlockall; best effort, needs
    #: an unlimited RLIMIT_MEMLOCK), so that no cycle waits for a page the kernel dropped
    lock_memory: bool = False
    remap: dict[str, str] = field(default_factory=dict)
    #: each arm's joint names as its JointState lists them (any order); None: R1_joint1 ...
    joint_names: tuple[tuple[str, ...], ...] | None = None
    #: the ROS 2 nodes (fully qualified) whose messages on ``rearm`` re-arm the node
    rearm_from: tuple[str, ...] = ()
    #: how ``vfkit ros2 run`` makes its endpoints: a Cyclone DDS participant (``cyclone``) or
    #: an rclpy node (``rclpy``, the rclpy extra); the stand-ins always use Cyclone
    transport: str = "cyclone"

    def __post_init__(self) -> None:
        if self.transport not in TRANSPORTS:
            why = f"one of {list(TRANSPORTS)} (docs/ros2.md, \"Transports\")"
            raise ConfigError("[ros2].transport", self.transport, why)
        if self.profile not in PROFILES:
            raise ConfigError("[ros2].profile", self.profile, f"one of {list(PROFILES)}")
        if self.command not in ("velocities", "positions"):
            raise ConfigError("[ros2].command", self.command, "velocities or positions")
        if self.profile == "crtk" and self.command != "positions":
            object.__setattr__(self, "command", "positions")  # CRTK servo_jp is a position command
        if not (isinstance(self.spin_us, (int, float)) and 0 <= self.spin_us < 1e6 / self.rate_hz):
            raise ConfigError("[ros2].spin_us", self.spin_us, "0 or more, under one period")
        for key in ("cpu", "fakes_cpu"):
            v = getattr(self, key)
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
                raise ConfigError(f"[ros2].{key}", v, "a CPU number >= 0 (leave it out: not pinned)")
        for key, top in (("rt_priority", 99), ("fakes_rt_priority", 98)):  # fake-robot: one above
            r = getattr(self, key)
            if not isinstance(r, int) or isinstance(r, bool) or not 0 <= r <= top:
                raise ConfigError(f"[ros2].{key}", r, f"0 (off) or a SCHED_FIFO priority in 1..{top}")
        r = self.rt_priority
        if r and self.spin_us >= 0.9e6 / self.rate_hz:
            raise ConfigError(
                "[ros2].spin_us", self.spin_us,
                "under 90% of the period with rt_priority (Linux stalls a SCHED_FIFO task that never sleeps)",
            )
        if not isinstance(self.lock_memory, bool):
            raise ConfigError("[ros2].lock_memory", self.lock_memory, "true or false")
        if self.gid_size not in (16, 24) or isinstance(self.gid_size, bool):
            raise ConfigError("[ros2].gid_size", self.gid_size, "16 (ROS 2 Iron and later) or 24 (Humble)")
        if self.joint_names is not None:
            jn = self.joint_names
            ok = len(jn) == 2 and all(
                len(set(a)) == len(a) and all(isinstance(x, str) and x for x in a) for a in jn
            )
            if not ok:
                raise ConfigError("[ros2].joint_names", jn, "two lists of distinct joint names, one per arm")
        # imported here, not at the top: the ros2 extra (Cyclone DDS) loads only when used
        from vfkit.ros2.graph import check_node_name

        for who in self.rearm_from:
            ns, _, name = str(who).rpartition("/")
            try:
                if not str(who).startswith("/"):
                    raise ConfigError("", "", "")
                check_node_name(name, ns or "/")
            except ConfigError:
                why = "fully qualified ROS 2 node names: /operator_console"
                raise ConfigError("[ros2].rearm_from", who, why) from None
        if self.watchdog_ms is not None:
            v = self.watchdog_ms
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise ConfigError("[ros2].watchdog_ms", v, "a finite number > 0 (left out: derived at start)")
        for key in ("master_timeout_ms", "rate_hz", "jump_rad", "follow_rad"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"[ros2].{key}", v, "a finite number > 0")
        if len(self.arms) != 2 or len(self.masters) != 2:
            raise ConfigError("[ros2].arms/masters", (self.arms, self.masters), "two namespaces each")
        for i, ns in enumerate(self.arms + self.masters):
            check_topic(ns, f"[ros2].{'arms' if i < 2 else 'masters'}[{i % 2}]")
        valid = {f"R{i}.{r}" for i in (1, 2) for r in ARM_ROLES} | {
            f"M{i}.{r}" for i in (1, 2) for r in MASTER_ROLES
        }
        for k, v in self.remap.items():
            if k not in valid:
                raise ConfigError(f"[ros2.remap].{k}", v, f"a role: one of {sorted(valid)}")
            check_topic(v, f"[ros2.remap].{k}")

    def arm_topic(self, arm: int, role: str) -> Topic:
        ns = check_topic(self.arms[arm])
        if self.profile == "sas":
            name, typ = {
                "joint_states": (f"{ns}/get/joint_states", "sensor_msgs/msg/JointState"),
                "q_min": (f"{ns}/get/joint_positions_min", "std_msgs/msg/Float64MultiArray"),
                "q_max": (f"{ns}/get/joint_positions_max", "std_msgs/msg/Float64MultiArray"),
                "command": (f"{ns}/set/target_joint_{self.command}", "std_msgs/msg/Float64MultiArray"),
            }[role]
            depth = 1  # sas_robot_driver's publishers and subscriptions keep the last sample
        else:
            if role in ("q_min", "q_max"):
                raise ConfigError("[ros2].profile", "crtk", "a profile with joint limits on topics (sas)")
            name, typ = {
                "joint_states": (f"{ns}/measured_js", "sensor_msgs/msg/JointState"),
                "command": (f"{ns}/servo_jp", "sensor_msgs/msg/JointState"),
            }[role]
            depth = 1
        return Topic(self.remap.get(f"R{arm + 1}.{role}", name), typ, "default", depth)

    def master_topic(self, master: int, role: str) -> Topic:
        ns = check_topic(self.masters[master])
        name, typ = {
            "pose": (f"{ns}/measured_cp", "geometry_msgs/msg/PoseStamped"),
            "buttons": (f"{ns}/buttons", "sensor_msgs/msg/Joy"),
            "wrench": (f"{ns}/servo_cf", "geometry_msgs/msg/WrenchStamped"),
        }[role]
        return Topic(self.remap.get(f"M{master + 1}.{role}", name), typ, "default", 1)

    def joint_names_of(self, arm: int, n: int) -> tuple[str, ...]:
        """The joint names arm ``arm`` (0, 1) with ``n`` joints lists in its JointState."""
        # imported here, not at the top: the ros2 extra (Cyclone DDS) loads only when used
        from vfkit.ros2.guards import default_joint_names

        if self.joint_names is None:
            return default_joint_names(arm, n)
        names = tuple(self.joint_names[arm])
        if len(names) != n:
            raise ConfigError(f"[ros2].joint_names[{arm}]", list(names), f"{n} names (R{arm + 1}'s joints)")
        return names

    def topics(self) -> list[tuple[str, Topic, str]]:
        """Every topic: (role, topic, "in" or "out" for the live node)."""
        out = []
        for a in range(2):
            for role in ARM_ROLES:
                if self.profile == "crtk" and role in ("q_min", "q_max"):
                    continue
                out.append(
                    (f"R{a + 1}.{role}", self.arm_topic(a, role), "out" if role == "command" else "in")
                )
        for m in range(2):
            for role in MASTER_ROLES:
                out.append(
                    (f"M{m + 1}.{role}", self.master_topic(m, role), "out" if role == "wrench" else "in")
                )
        out.append(("diagnostics", Topic(self.diagnostics, "diagnostic_msgs/msg/DiagnosticArray"), "out"))
        out.append(("rearm", Topic(self.rearm, "sensor_msgs/msg/Joy"), "in"))
        return out


def config_from_table(table: Any, where: str = "[ros2]") -> Ros2Config:
    """A Ros2Config from a parsed ``[ros2]`` table (unknown keys refused with their name)."""
    if table is None:
        return Ros2Config()
    if not isinstance(table, dict):
        raise ConfigError(where, table, "a table")
    for k in table:
        if k not in _KEYS:
            # imported here, not at the top: the ros2 extra (Cyclone DDS) loads only when used
            from vfkit.errors import did_you_mean

            raise ConfigError(f"{where}.{k}", table[k], f"a known key{did_you_mean(k, _KEYS)}: {list(_KEYS)}")
    kw: dict[str, Any] = {}
    for k, v in table.items():
        if k in ("arms", "masters"):
            if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                raise ConfigError(f"{where}.{k}", v, "a list of two namespaces")
            kw[k] = tuple(v)
        elif k == "joint_names":
            if not (isinstance(v, list) and len(v) == 2 and all(isinstance(a, list) for a in v)):
                raise ConfigError(f"{where}.joint_names", v, "two lists of joint names, one per arm")
            kw[k] = tuple(tuple(a) for a in v)
        elif k == "rearm_from":
            if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                raise ConfigError(f"{where}.rearm_from", v, "a list of ROS 2 node names: /operator_console")
            kw[k] = tuple(v)
        elif k == "remap":
            if not isinstance(v, dict) or not all(isinstance(x, str) for x in v.values()):
                raise ConfigError(f"{where}.remap", v, "a table of role = topic")
            kw[k] = dict(v)
        else:
            kw[k] = v
    try:
        return Ros2Config(**kw)
    except ConfigError as exc:  # a value refused: named with the file, as the keys are
        if where == "[ros2]" or not exc.field.startswith("[ros2"):
            raise
        raise ConfigError(where.rsplit("[ros2]", 1)[0] + exc.field, exc.value, exc.allowed) from None


def load_config(path: str | None, profile: str | None = None) -> Ros2Config:
    """The ``[ros2]`` table of a TOML file (defaults without one), with ``profile`` overriding."""
    table: dict[str, Any] = {}
    if path:
        # imported here, not at the top: the ros2 extra (Cyclone DDS) loads only when used
        from vfkit.fileio import read_toml

        table = dict(read_toml(path).get("ros2", {}))
    if profile:
        table["profile"] = profile
    return config_from_table(table, where=f"{path}: [ros2]" if path else "[ros2]")
