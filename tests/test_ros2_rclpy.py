"""vfkit's node against a stock ROS 2: real rclpy nodes (rmw_fastrtps_cpp, ROS 2's default
middleware) as the robot driver (sas, then CRTK topics) and the masters, with the Cyclone
configuration vfkit ships (examples/ros2/loopback.xml) and nothing set on the ROS side but
ROS_DOMAIN_ID and, on one machine, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.

The sas run also is the security check of docs/ros2.md: the driver lists its joints in
reverse order (they reach the right joints), a stray node's re-arm messages are refused, a
re-arm while the driver is silent is refused and one after it is back is accepted, and a
second publisher on a master's pose topic is refused."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
try:
    import rclpy  # noqa: F401
except ImportError:  # pragma: no cover - the wheels are in the ros extra (.ci/run installs it)
    pytest.skip("rclpy not installed (pip install 'vfkit[rclpy]': the ros-rclpy wheels)", allow_module_level=True)

from vfkit.workspace import build_workspace  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "examples" / "ros2" / "loopback.xml"
VFKIT = [sys.executable, "-m", "vfkit.cli", "ros2"]
PEERS = [sys.executable, "-m", "vfkit.ros2.rclpy_peers"]
#: the node's settings for a loaded 2-core test machine (the drivers are rclpy timers): the
#: watchdog is left to vfkit (derived from the drivers' period, at least 100 ms) but the
#: re-arm source must be named
CONFIG = """[ros2]
spin_us = 0.0
rearm_from = ["/vfkit_operator"]
"""


def _domain() -> int:
    """A domain of its own (the other ROS 2 tests use theirs, by process id)."""
    return 2 + random.Random(os.getpid() * 7919 + time.time_ns()).randrange(228)


def _envs(domain: int) -> tuple[dict[str, str], dict[str, str]]:
    """(vfkit's environment: the shipped configuration; the ROS side's: domain and range only)."""
    base = {k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "RMW_", "CYCLONEDDS", "FASTDDS"))}
    vf = base | {"ROS_DOMAIN_ID": str(domain), "CYCLONEDDS_URI": f"file://{SHIPPED}"}
    ros = base | {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return vf, ros


def _popen(cmd: list[str], env: dict[str, str]) -> subprocess.Popen:
    """A process whose stderr a thread reads (``p.err``, a ``_Stderr``)."""
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         stdin=subprocess.DEVNULL)
    p.err = _Stderr(p)
    return p


class _Stderr:
    """A process's stderr read line by line in a thread; ``until`` waits for a text."""

    def __init__(self, p: subprocess.Popen) -> None:
        import threading

        self.lines: list[str] = []
        self._t = threading.Thread(target=lambda: [self.lines.append(x) for x in p.stderr], daemon=True)
        self._t.start()

    def join(self, timeout: float = 30.0) -> str:
        """Everything the process said (after it ended: the reader reaches the end)."""
        self._t.join(timeout)
        return self.text

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def mark(self) -> int:
        """Where the text is now: ``until(..., since=mark)`` looks only after it."""
        return len(self.text)

    def until(self, text: str, timeout: float, since: int = 0) -> bool:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if text in self.text[since:]:
                return True
            time.sleep(0.05)
        return False


def _end(p: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 60.0) -> str:
    """Stop a process (``sig``) and its stdout."""
    if p.poll() is None:
        p.send_signal(sig)
    try:  # (stderr is left to its reader: communicate() would take it; stdout is one JSON text)
        p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
    return p.stdout.read()


def _json(out: str) -> dict:
    text = out.strip()
    return json.loads(text[text.index("{"):]) if "{" in text else {}


@pytest.fixture
def kill_all():
    procs: list[subprocess.Popen] = []
    yield procs
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_sas_driver_and_masters_in_rclpy_with_faults_and_rogues(tmp_path, kill_all):
    """rclpy robot (sas, joint names reversed) and masters; the node with the shipped
    configuration: graph, commands, wrenches, a silent driver, re-arm rules, a second
    publisher on a master topic, and SIGTERM's exit status and summary."""
    vf, ros = _envs(_domain())
    (tmp_path / "ros2.toml").write_text(CONFIG)
    q0 = build_workspace().q0
    robot = _popen(PEERS + ["robot", "--profile", "sas", "--reverse-names"], ros)
    masters = _popen(PEERS + ["masters"], ros)
    graph = _popen(PEERS + ["graph", "--seconds", "120", "--min-topics", "16"], ros)
    stray = _popen(PEERS + ["rogue", "--topic", "/vfkit/rearm", "--node-name", "stray"], ros)
    operator = _popen(PEERS + ["rogue", "--topic", "/vfkit/rearm", "--node-name", "vfkit_operator"], ros)
    node = _popen(VFKIT + ["run", "--preset", "A3", "--config", str(tmp_path / "ros2.toml"),
                           "--ready-timeout", "60"], vf)
    kill_all += [robot, masters, graph, stray, operator, node]
    err = node.err
    assert err.until("ready:", 90), err.text
    assert err.until("watchdog", 10) and "joint states every" in err.text, err.text
    # commands and wrenches flow (the peers say so at 200 each)
    assert robot.err.until("commands 200", 60) and masters.err.until("wrenches 200", 60), (err.text, robot.err.text)
    # (a loaded machine may stall the driver past the watchdog before this: each step below
    # looks only at what the node said after it)
    mark = err.mark()
    robot.send_signal(signal.SIGUSR1)  # the driver falls silent
    assert err.until("STOPPED", 30, since=mark), err.text
    stop_line = err.text[mark:].split("STOPPED", 1)[1].splitlines()[0]
    assert "joint states are" in stop_line and "is its driver running?" in stop_line, stop_line
    # the operator's re-arm while the driver is silent: refused
    assert err.until("re-arm refused: R", 10, since=mark), err.text
    assert "still stale" in err.text[mark:]
    mark = err.mark()
    robot.send_signal(signal.SIGUSR1)  # the driver is back: the operator's re-arm is taken
    assert err.until("re-armed (node /vfkit_operator)", 30, since=mark), err.text
    # the stray node's re-arms were refused all along
    assert err.until("re-arm refused: a message on /vfkit/rearm from /stray", 20), err.text
    # a second publisher on master 1's pose topic (a 50 mm jump if it were taken): refused
    rogue = _popen(PEERS + ["rogue", "--topic", "/vfkit/M1/measured_cp", "--node-name", "rogue_master"], ros)
    kill_all.append(rogue)
    assert err.until("refusing /vfkit/M1/measured_cp: 2 publishers", 30), err.text
    time.sleep(0.5)
    out = _json(_end(node))
    err.join()
    assert node.returncode == 143, err.text[-3000:]
    assert "terminated (SIGTERM): kept: the summary above" in err.text
    assert "Traceback" not in err.text
    assert out["stopped_by"] == "SIGTERM" and out["rearm_refused"].get("/stray", 0) > 0
    assert out["refused_samples"].get("/vfkit/M1/measured_cp", 0) > 0, out
    assert len(out["stops"]) >= 1 and out["commands_sent"] > 200, out
    # the ROS side: commands by name and wrenches, the graph
    r, m, g = (_json(_end(p)) for p in (robot, masters, graph))
    _end(stray), _end(operator), _end(rogue)
    assert min(r["commands"]) >= 200, r
    for a in range(2):  # the first command is where the arm is, joint by joint (names reversed)
        np.testing.assert_allclose(r["first_command"][a], q0[6 * a: 6 * a + 6], atol=2e-3)
    assert min(m["wrenches"]) >= 200 and all(np.isfinite(f).all() for f in m["last_force"]), m
    assert "/vfkit" in g["nodes"], g
    pubs = dict((t, ty) for t, ty in g["publishes"])
    subs = dict((t, ty) for t, ty in g["subscribes"])
    assert pubs["/vfkit/R1/set/target_joint_positions"] == ["std_msgs/msg/Float64MultiArray"]
    assert pubs["/vfkit/M2/servo_cf"] == ["geometry_msgs/msg/WrenchStamped"]
    assert pubs["/vfkit/diagnostics"] == ["diagnostic_msgs/msg/DiagnosticArray"]
    assert subs["/vfkit/R2/get/joint_states"] == ["sensor_msgs/msg/JointState"]
    assert subs["/vfkit/M1/measured_cp"] == ["geometry_msgs/msg/PoseStamped"]
    assert "/vfkit/R1/set/target_joint_positions" not in subs  # no start-up probe left
    # every endpoint on a topic has one type hash, rclpy's and vfkit's alike; QoS as documented
    for t, eps in g["endpoints"].items():
        assert len({e["hash"] for e in eps}) == 1, (t, eps)
    cmd = [e for e in g["endpoints"]["/vfkit/R1/set/target_joint_positions"] if "PUBLISHER" in e["kind"]]
    assert len(cmd) == 1 and cmd[0]["depth"] == 10 and "RELIABLE" in cmd[0]["reliability"], cmd
    assert "VOLATILE" in cmd[0]["durability"], cmd


def test_crtk_driver_in_rclpy_servo_jp_and_a_silent_driver(tmp_path, kill_all):
    """The CRTK profile: rclpy measured_js in, the node's servo_jp (JointState) out, wrenches
    to rclpy masters; a silent driver stops the node."""
    vf, ros = _envs(_domain())
    (tmp_path / "ros2.toml").write_text(CONFIG)
    robot = _popen(PEERS + ["robot", "--profile", "crtk"], ros)
    masters = _popen(PEERS + ["masters"], ros)
    node = _popen(VFKIT + ["run", "--preset", "A3", "--profile", "crtk", "--config", str(tmp_path / "ros2.toml"),
                           "--ready-timeout", "60"], vf)
    kill_all += [robot, masters, node]
    err = node.err
    assert err.until("ready:", 90), err.text
    assert "profile crtk" in err.text
    assert robot.err.until("commands 200", 60) and masters.err.until("wrenches 200", 60), (err.text, robot.err.text)
    mark = err.mark()
    robot.send_signal(signal.SIGUSR1)
    assert err.until("STOPPED", 30, since=mark) or "STOPPED" in err.text, err.text
    assert "joint states are" in err.text.split("STOPPED", 1)[1].splitlines()[0], err.text
    out = _json(_end(node, signal.SIGINT))
    err.join()
    assert node.returncode == 130, err.text[-2000:]
    assert "interrupted (Ctrl-C): kept: the summary above" in err.text
    assert out["stopped_by"] == "SIGINT" and out["commands_sent"] >= 200, out
    r, m = _json(_end(robot)), _json(_end(masters))
    q0 = build_workspace().q0
    assert min(r["commands"]) >= 200, r
    for a in range(2):
        np.testing.assert_allclose(r["first_command"][a], q0[6 * a: 6 * a + 6], atol=2e-3)
    assert min(m["wrenches"]) >= 200, m
