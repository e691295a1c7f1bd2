"""Real ROS 2 peers of vfkit's node, written with rclpy (ROS 2's own Python client, Fast DDS
by default): a robot driver (sas or CRTK topics), the two masters, a rogue participant and
a graph probe. ``python -m vfkit.ros2.rclpy_peers ROLE ...`` runs one; it prints a JSON
summary on stdout when it ends (``--seconds``, SIGTERM or Ctrl-C).

They set nothing on the ROS side but what a lab would (``ROS_DOMAIN_ID`` and, on one
machine, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``): tests/test_ros2_rclpy.py and
``benchmarks/ros2_loop.py --driver rclpy`` run vfkit against them with the Cyclone
configuration vfkit ships (docs/ros2.md, "A stock ROS 2").
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from typing import Any

from vfkit.workspace import build_workspace

ARMS = ("/vfkit/R1", "/vfkit/R2")
MASTERS = ("/vfkit/M1", "/vfkit/M2")
#: the joints of each arm as vfkit's fake robot names them (vfkit.ros2.config.default_joint_names)
N_JOINTS = 6


class _StopError(Exception):
    pass


def _on_term(*_: Any) -> None:
    raise _StopError


def _qos(depth: int) -> Any:
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def _spin(node: Any, seconds: float | None, tick: Any = None, period_s: float = 0.001) -> None:
    """Spin ``node`` until ``seconds`` (None: until SIGTERM / Ctrl-C), calling ``tick(now)``
    every ``period_s`` (a timer of rclpy's, as a driver's loop)."""
    import rclpy

    t_end = math.inf if seconds is None else time.monotonic() + seconds
    if tick is not None:
        node.create_timer(period_s, lambda: tick(time.monotonic()))
    try:
        while time.monotonic() < t_end and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=min(0.05, max(t_end - time.monotonic(), 0.0)))
    except (_StopError, KeyboardInterrupt):
        pass


def robot(args: argparse.Namespace) -> dict[str, Any]:
    """Two arms behind sas_robot_driver's (or CRTK's) topics: joint states at ``--rate-hz``,
    positions taken as commanded; silent after ``--silent-after`` s; joint names reversed
    with ``--reverse-names`` (the values with them)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    node = _node("rclpy_robot_driver")
    if args.q0:
        q0 = [float(x) for x in args.q0.split(",")]
    else:
        q0 = [float(x) for x in build_workspace().q0]
    q = [q0[:N_JOINTS], q0[N_JOINTS:]]
    names = [[f"R{a + 1}_joint{j + 1}" for j in range(N_JOINTS)] for a in range(2)]
    sas = args.profile == "sas"
    got = [0, 0]
    first_cmd: list[list[float] | None] = [None, None]
    js_pub, lim_pub = [], []
    for a, ns in enumerate(ARMS):
        js_topic = f"{ns}/get/joint_states" if sas else f"{ns}/measured_js"
        js_pub.append(node.create_publisher(JointState, js_topic, _qos(1)))
        if sas:
            lo = node.create_publisher(Float64MultiArray, f"{ns}/get/joint_positions_min", _qos(1))
            hi = node.create_publisher(Float64MultiArray, f"{ns}/get/joint_positions_max", _qos(1))
            lim_pub.append((lo, hi))

        def on_cmd(msg: Any, a: int = a) -> None:
            vals = list(msg.data) if sas else list(msg.position)
            if len(vals) == N_JOINTS and all(map(math.isfinite, vals)):
                q[a] = vals
                got[a] += 1
                _progress("commands", got)
                if first_cmd[a] is None:
                    first_cmd[a] = vals

        if sas:
            node.create_subscription(Float64MultiArray, f"{ns}/set/target_joint_positions", on_cmd,
                                     _qos(args.depth))
        else:
            node.create_subscription(JointState, f"{ns}/servo_jp", on_cmd, _qos(args.depth))
    t0 = time.monotonic()
    sent = [0]
    silent = [False]  # SIGUSR1 toggles: the driver falls silent, then speaks again

    def toggle(*_: Any) -> None:
        silent[0] = not silent[0]

    signal.signal(signal.SIGUSR1, toggle)

    def tick(now: float) -> None:
        if silent[0] or (args.silent_after is not None and now - t0 > args.silent_after):
            return
        stamp = node.get_clock().now().to_msg()
        for a in range(2):
            m = JointState()
            m.header.stamp = stamp
            order = list(range(N_JOINTS))[::-1] if args.reverse_names else list(range(N_JOINTS))
            m.name = [names[a][j] for j in order]
            m.position = [float(q[a][j]) for j in order]
            js_pub[a].publish(m)
            if sas and sent[0] % 50 == 0:
                lo, hi = Float64MultiArray(), Float64MultiArray()
                lo.data, hi.data = [-6.0] * N_JOINTS, [6.0] * N_JOINTS
                lim_pub[a][0].publish(lo)
                lim_pub[a][1].publish(hi)
        sent[0] += 1

    _spin(node, args.seconds, tick, 1.0 / args.rate_hz)
    return {"published": sent[0], "commands": got, "q": q, "first_command": first_cmd}


def masters(args: argparse.Namespace) -> dict[str, Any]:
    """Two masters: poses (PoseStamped on ``measured_cp``, master 2 moving on a small circle
    of ``--radius-mm``) and the clutch (Joy, button 0 up), wrenches counted."""
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from sensor_msgs.msg import Joy

    node = _node("rclpy_masters")
    pose_pub = [node.create_publisher(PoseStamped, f"{ns}/measured_cp", _qos(1)) for ns in MASTERS]
    btn_pub = [node.create_publisher(Joy, f"{ns}/buttons", _qos(1)) for ns in MASTERS]
    wrenches = [0, 0]
    last_force: list[list[float]] = [[], []]
    for m, ns in enumerate(MASTERS):

        def on_wrench(msg: Any, m: int = m) -> None:
            wrenches[m] += 1
            _progress("wrenches", wrenches)
            f = msg.wrench.force
            last_force[m] = [f.x, f.y, f.z]

        node.create_subscription(WrenchStamped, f"{ns}/servo_cf", on_wrench, _qos(10))
    t0 = time.monotonic()
    sent = [0]
    r = args.radius_mm * 1e-3

    def tick(now: float) -> None:
        t = now - t0
        stamp = node.get_clock().now().to_msg()
        for m in range(2):
            p = PoseStamped()
            p.header.stamp = stamp
            p.header.frame_id = "master"
            phase = 2 * math.pi * 0.25 * t if m == 1 else 0.0
            p.pose.position.x = r * math.sin(phase)
            p.pose.position.y = r * (1 - math.cos(phase))
            p.pose.orientation.w = 1.0
            if args.nan_after is not None and t > args.nan_after:
                p.pose.position.x = math.nan
            pose_pub[m].publish(p)
            if sent[0] % 100 == 0:
                j = Joy()
                j.header.stamp = stamp
                j.buttons = [0]
                btn_pub[m].publish(j)
        sent[0] += 1

    _spin(node, args.seconds, tick, 1.0 / args.rate_hz)
    return {"published": sent[0], "wrenches": wrenches, "last_force": last_force}


def rogue(args: argparse.Namespace) -> dict[str, Any]:
    """A stray participant: publishes on ``--topic`` (a Joy on the re-arm topic, or a pose on
    a master's) every 0.1 s."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Joy

    node = _node(args.node_name)
    pose = args.topic.endswith("measured_cp")
    pub = node.create_publisher(PoseStamped if pose else Joy, args.topic, _qos(10))
    sent = [0]

    def tick(now: float) -> None:
        msg = PoseStamped() if pose else Joy()
        if pose:
            msg.pose.position.x = 0.05  # 50 mm from the anchor: a jump if it were taken
            msg.pose.orientation.w = 1.0
        pub.publish(msg)
        sent[0] += 1

    _spin(node, args.seconds, tick, 0.1)
    return {"sent": sent[0], "subscribers": pub.get_subscription_count()}


def graph(args: argparse.Namespace) -> dict[str, Any]:
    """What ROS 2's graph (rmw_fastrtps_cpp's) shows of ``--node`` once it has at least
    ``--min-topics`` topics (or after ``--seconds``): the nodes, the node's publications and
    subscriptions by type, and every endpoint on them (node name, type hash, QoS)."""
    import rclpy

    node = _node("rclpy_graph_probe")
    name = args.node.lstrip("/")
    t_end = time.monotonic() + (args.seconds if args.seconds is not None else 60.0)
    out: dict[str, Any] = {}
    try:
        while time.monotonic() < t_end:
            rclpy.spin_once(node, timeout_sec=0.1)
            nodes = [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]
            if "/" + name not in nodes:
                continue
            pubs = node.get_publisher_names_and_types_by_node(name, "/")
            subs = node.get_subscriber_names_and_types_by_node(name, "/")
            out = {"nodes": nodes, "publishes": pubs, "subscribes": subs, "endpoints": {}}
            if len(pubs) + len(subs) >= args.min_topics:
                break
        for t, _ in out.get("publishes", []) + out.get("subscribes", []):
            infos = node.get_publishers_info_by_topic(t) + node.get_subscriptions_info_by_topic(t)
            out["endpoints"][t] = [
                {"node": i.node_name, "kind": i.endpoint_type.name, "type": i.topic_type,
                 "hash": str(i.topic_type_hash), "reliability": i.qos_profile.reliability.name,
                 "durability": i.qos_profile.durability.name, "depth": i.qos_profile.depth}
                for i in infos
            ]
    except (_StopError, KeyboardInterrupt):
        pass
    return out


_SAID: set[tuple[str, int]] = set()


def _progress(what: str, counts: list[int]) -> None:
    """``WHAT N`` on stderr, once, when the smaller count reaches 1, 100, 200, 500, 1000, 2000 ..."""
    n = min(counts)
    if (n in (1, 100, 200, 500) or (n > 0 and n % 1000 == 0)) and (what, n) not in _SAID:
        _SAID.add((what, n))
        print(f"{what} {n}", file=sys.stderr, flush=True)


def _node(name: str) -> Any:
    import rclpy

    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    return rclpy.create_node(name)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vfkit.ros2.rclpy_peers", description=__doc__)
    s = p.add_subparsers(dest="role", required=True)
    r = s.add_parser("robot")
    r.add_argument("--profile", choices=("sas", "crtk"), default="sas")
    r.add_argument("--rate-hz", type=float, default=500.0)
    r.add_argument("--silent-after", type=float, default=None)
    r.add_argument("--reverse-names", action="store_true")
    r.add_argument("--q0", default=None, help="12 comma-separated joint positions (rad)")
    r.add_argument("--depth", type=int, default=1, help="command history (default 1)")
    m = s.add_parser("masters")
    m.add_argument("--rate-hz", type=float, default=500.0)
    m.add_argument("--radius-mm", type=float, default=5.0)
    m.add_argument("--nan-after", type=float, default=None)
    g = s.add_parser("rogue")
    g.add_argument("--topic", required=True)
    g.add_argument("--node-name", default="stray")
    q = s.add_parser("graph")
    q.add_argument("--node", default="vfkit")
    q.add_argument("--min-topics", type=int, default=1)
    for x in (r, m, g, q):
        x.add_argument("--seconds", type=float, default=None)
    args = p.parse_args(argv)
    signal.signal(signal.SIGTERM, _on_term)
    signal.signal(signal.SIGINT, _on_term)
    out = {"robot": robot, "masters": masters, "rogue": rogue, "graph": graph}[args.role](args)
    print(json.dumps(out), flush=True)
    import rclpy

    if rclpy.ok():
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
