"""``[ros2] transport = "rclpy"``: vfkit's node as an rclpy node (vfkit.ros2.transport).

In one process: the key's values and the error without rclpy; an rclpy participant's frames
written and taken as CDR bytes (no executor), one publisher counted, another node's publisher
found by the start-up look, and re-arm messages attributed to their node by rmw's graph.
Then ``vfkit ros2 run`` with the rclpy transport against a real rclpy robot driver and
masters (as tests/test_ros2_rclpy.py): commands and wrenches flow, and rclpy's
``get_publishers_info_by_topic`` names every endpoint of the node ``vfkit``."""

from __future__ import annotations

import io
import subprocess
import sys
import time

import pytest

pytest.importorskip("cyclonedds")
try:
    import rclpy  # noqa: F401
except ImportError:  # pragma: no cover - the wheels are in the rclpy extra (.ci/run installs it)
    pytest.skip("rclpy not installed (pip install 'vfkit[rclpy]': the ros-rclpy wheels)", allow_module_level=True)

from test_ros2_rclpy import PEERS, VFKIT, _domain, _end, _envs, _json, _popen, kill_all  # noqa: E402, F401
from vfkit.errors import ConfigError  # noqa: E402
from vfkit.ros2 import fastcdr  # noqa: E402
from vfkit.ros2.config import Ros2Config, config_from_table  # noqa: E402


def test_the_key_and_its_errors(monkeypatch):
    assert Ros2Config().transport == "cyclone"
    assert config_from_table({"transport": "rclpy"}).transport == "rclpy"
    with pytest.raises(ConfigError, match=r"\[ros2\]\.transport = 'zenoh' is not allowed: one of \['cyclone', 'rclpy'\]"):
        config_from_table({"transport": "zenoh"})
    from vfkit.ros2 import transport

    monkeypatch.setitem(sys.modules, "rclpy", None)  # as if rclpy were not installed
    with pytest.raises(ConfigError) as e:
        transport.participant("rclpy", "vfkit")
    assert "[ros2].transport = 'rclpy'" in str(e.value) and "pip install -e '.[rclpy]'" in str(e.value)


@pytest.fixture
def domain(monkeypatch):
    d = _domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return d


def _until(cond, timeout=10.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        got = cond()
        if got:
            return got
        time.sleep(0.01)
    return cond()


def test_frames_take_count_look_and_rearm_sources_over_rclpy(domain):
    from vfkit.ros2.guards import RearmSources
    from vfkit.ros2.transport import RclpyParticipant, close

    node = RclpyParticipant("vfkit")
    peer = RclpyParticipant("vfkit_operator")
    stray = RclpyParticipant("stray")
    try:
        # a wrench frame from the node, taken by the peer as bytes and decoded by vfkit's code
        w = node.publisher("/t/servo_cf", "geometry_msgs/msg/WrenchStamped")
        r = peer.subscription("/t/servo_cf", "geometry_msgs/msg/WrenchStamped", "default", 1)
        frame = fastcdr.Frame.wrench_stamped("master")
        frame.values[:] = (1.0, -2.0, 0.5)
        assert _until(lambda: w.subscription_count() == 1)

        def sent_and_taken():
            fastcdr.write_frame(w, frame)
            data, n, writer = fastcdr.take_newest_from(r)
            return (data, n, writer) if data is not None else None

        data, n, writer = _until(sent_and_taken)
        assert fastcdr.wrench_force(data) == (1.0, -2.0, 0.5) and n == 1 and writer not in (0, 1)
        from vfkit.ros2.endpoint import publication_count

        assert publication_count(r) == 1
        # the start-up look for other commanders sees the peer's publisher, never the node's own
        peer.publisher("/t/set/target_joint_positions", "std_msgs/msg/Float64MultiArray")
        node.publisher("/t/own", "std_msgs/msg/Float64MultiArray")
        found = node.other_publishers(["rt/t/set/target_joint_positions", "rt/t/own"], 1.0)
        assert found == {"rt/t/set/target_joint_positions": 1}, found
        # re-arm messages: the allowed node's taken, the stray's refused, both named by rmw's graph
        rearm_in = node.subscription("/t/rearm", "sensor_msgs/msg/Joy", "default", 10)
        src = RearmSources(node, rearm_in, ["/vfkit_operator"], stdin=io.StringIO(""))
        joy = fastcdr.JoyEncoder("", 1)(0, 0, (1,))
        pubs = {p: p.publisher("/t/rearm", "sensor_msgs/msg/Joy") for p in (peer, stray)}
        assert _until(lambda: rearm_in.publication_count() == 2)
        # (and rmw's graph names both writers' nodes: what the sources are decided by)
        names = lambda: sorted(i.node_name for i in node.node.get_publishers_info_by_topic("/t/rearm"))  # noqa: E731
        assert _until(lambda: names() == ["stray", "vfkit_operator"]), names()
        fastcdr.write_raw(pubs[stray], joy)
        fastcdr.write_raw(pubs[peer], joy)
        who = _until(src.poll, 5.0)
        assert who == "node /vfkit_operator"
        assert _until(lambda: src.refused.get("/stray"), 5.0), src.refused
    finally:
        for p in (node, peer, stray):
            close(p)
    close(node)  # twice: nothing more


#: a loaded 2-core machine may stall the rclpy timers of the driver for 100 ms: the watchdog
#: is wide here (what is tested is the transport; tests/test_ros2_rclpy.py tests the watchdog)
CONFIG = """[ros2]
spin_us = 0.0
watchdog_ms = 2000.0
transport = "rclpy"
"""


def test_run_over_rclpy_is_node_vfkit_per_endpoint(tmp_path, kill_all):  # noqa: F811
    """The node on the rclpy transport against rclpy's robot driver (sas) and masters:
    commands and wrenches flow; rclpy's graph names the node on every endpoint of its topics
    (``ros2 topic info -v``), with one type hash a topic; no subscription of vfkit's on a
    command topic (the start-up look makes none)."""
    vf, ros = _envs(_domain())
    vf = vf | {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}  # the node is a ROS 2 process now
    (tmp_path / "ros2.toml").write_text(CONFIG)
    robot = _popen(PEERS + ["robot", "--profile", "sas"], ros)
    masters = _popen(PEERS + ["masters"], ros)
    # it ends by itself once it sees the node's 17 topics (11 subscriptions, 5 publications and
    # rclpy's /parameter_events): the command publishers come last, when the node is ready
    graph = _popen(PEERS + ["graph", "--seconds", "120", "--min-topics", "17"], ros)
    node = _popen(VFKIT + ["run", "--preset", "A3", "--config", str(tmp_path / "ros2.toml"),
                           "--ready-timeout", "60"], vf)
    kill_all += [robot, masters, graph, node]
    err = node.err
    assert err.until("ready:", 90), err.text
    assert robot.err.until("commands 200", 60) and masters.err.until("wrenches 200", 60), (err.text, robot.err.text)
    try:
        graph.wait(timeout=60)
    except subprocess.TimeoutExpired:
        pass
    g = _json(_end(graph))
    out = _json(_end(node))
    err.join()
    assert node.returncode == 143 and "Traceback" not in err.text, err.text[-3000:]
    assert out["stopped_by"] == "SIGTERM" and out["commands_sent"] > 200, out
    r, m = _json(_end(robot)), _json(_end(masters))
    assert min(r["commands"]) >= 200 and min(m["wrenches"]) >= 200, (r, m)
    assert "/vfkit" in g["nodes"], g
    mine = {t for t, _ in g["publishes"]} | {t for t, _ in g["subscribes"]}
    for t in ("/vfkit/R1/set/target_joint_positions", "/vfkit/M2/servo_cf", "/vfkit/diagnostics",
              "/vfkit/R2/get/joint_states", "/vfkit/M1/measured_cp", "/vfkit/rearm"):
        assert t in mine, (t, g)
    for t, eps in g["endpoints"].items():
        if t == "/parameter_events":
            continue
        assert len({e["hash"] for e in eps}) == 1, (t, eps)
        ours = [e for e in eps if e["node"] == "vfkit"]
        assert ours and all(e["node"] != "_CREATED_BY_BARE_DDS_APP_" for e in eps), (t, eps)
        assert all("RELIABLE" in e["reliability"] and "VOLATILE" in e["durability"] for e in ours), (t, eps)
    cmd = g["endpoints"]["/vfkit/R1/set/target_joint_positions"]
    assert [e["node"] for e in cmd if "SUBSCRIPTION" in e["kind"]] == ["rclpy_robot_driver"], cmd
    assert [e["node"] for e in cmd if "PUBLISHER" in e["kind"]] == ["vfkit"], cmd
