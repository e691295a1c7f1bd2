"""Who may talk to the live node (vfkit.ros2.guards, docs/ros2.md "Security"): joint states by
joint name (seeded random orders, missing, unknown and repeated names), the jump check on
arrival time as well as on the driver's stamps, a second publisher on a joint-state topic,
re-arm sources, and the [ros2] keys that configure them."""

from __future__ import annotations

import contextlib
import os
import random
import time

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from vfkit.errors import ConfigError  # noqa: E402
from vfkit.ros2 import fastcdr  # noqa: E402
from vfkit.ros2.config import Ros2Config, config_from_table  # noqa: E402
from vfkit.ros2.guards import NamedJointStates, default_joint_names  # noqa: E402

LOOPBACK = """<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>
<AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address="127.0.0.1"/></Peers>
<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex></Discovery>
</Domain></CycloneDDS>"""


def test_joint_states_are_mapped_by_name_in_any_order_and_bad_names_refused_with_them():
    rng = random.Random(20261224)
    names = default_joint_names(0, 6)
    dec = NamedJointStates(names)
    for _ in range(60):
        order = list(range(6))
        rng.shuffle(order)
        q = [rng.uniform(-3, 3) for _ in range(6)]
        data = fastcdr.joint_state_bytes(rng.randrange(1 << 30), rng.randrange(10**9), "R1",
                                         [names[j] for j in order], [q[j] for j in order])
        _, pos, problem = dec(data)
        assert problem is None and pos == tuple(q), order
    # unnamed: the configured order
    _, pos, problem = dec(fastcdr.joint_state_bytes(1, 0, "", [], [0.5] * 6))
    assert problem is None and pos == (0.5,) * 6
    for _ in range(30):
        bad = list(names)
        kind = rng.choice(["missing", "unknown", "repeated"])
        i = rng.randrange(6)
        if kind == "missing":
            del bad[i]
        elif kind == "unknown":
            bad[i] = f"joint_{rng.randrange(100)}x"
        else:
            bad[i] = bad[(i + 1) % 6]
        rng.shuffle(bad)
        _, _, problem = dec(fastcdr.joint_state_bytes(1, 0, "", bad, [0.0] * len(bad)))
        assert problem is not None, bad
        if kind == "missing":
            assert f"missing ['{names[i]}']" in problem and "[ros2].joint_names" in problem
        elif kind == "unknown":
            assert "unknown [" in problem and "x'" in problem
        else:
            assert f"missing ['{names[i]}']" in problem or "repeated" in problem
    # a count of names that does not match the positions
    _, _, problem = dec(fastcdr.joint_state_bytes(1, 0, "", list(names), [0.0] * 5))
    assert problem == "6 joint names for 5 positions"


@pytest.mark.parametrize("table,field", [
    ({"joint_names": [["a", "b"]]}, "[ros2].joint_names"),
    ({"joint_names": [["a", "a"], ["b", "c"]]}, "[ros2].joint_names"),
    ({"joint_names": "a"}, "[ros2].joint_names"),
    ({"rearm_from": ["operator"]}, "[ros2].rearm_from"),
    ({"rearm_from": ["/op-erator"]}, "[ros2].rearm_from"),
    ({"rearm_from": "/operator"}, "[ros2].rearm_from"),
    ({"watchdog_ms": 0}, "[ros2].watchdog_ms"),
    ({"watchdog_ms": float("nan")}, "[ros2].watchdog_ms"),
    ({"watchdog_ms": True}, "[ros2].watchdog_ms"),
])
def test_bad_security_keys_are_refused_naming_the_key(table, field):
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        config_from_table(table)


def test_good_security_keys():
    c = config_from_table({"joint_names": [[f"a{i}" for i in range(6)], [f"b{i}" for i in range(6)]],
                           "rearm_from": ["/console", "/lab/operator"], "watchdog_ms": 40})
    assert c.joint_names_of(1, 6) == tuple(f"b{i}" for i in range(6))
    with pytest.raises(ConfigError, match=r"\[ros2\]\.joint_names\[0\]"):
        c.joint_names_of(0, 7)
    assert Ros2Config().watchdog_ms is None  # derived at start-up


@contextlib.contextmanager
def _loopback(tmp):
    (tmp / "lo.xml").write_text(LOOPBACK)
    saved = dict(os.environ)
    os.environ.update(CYCLONEDDS_URI=f"file://{tmp / 'lo.xml'}",
                      ROS_DOMAIN_ID=str(2 + random.Random(os.getpid()).randrange(228)))
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def test_jump_on_arrival_time_and_a_second_joint_state_publisher_stop_the_arms(tmp_path):
    """A 0.3 rad jump stamped 10^6 s after the last sample (the stamps would allow it) stops
    the arms: the samples arrived a cycle apart. A second publisher on R2's joint states
    stops them too, naming the topic; a re-arm from a plain participant is refused."""
    from vfkit.presets import get_preset
    from vfkit.ros2.endpoint import Ros2Participant
    from vfkit.ros2.live import LiveNode
    from vfkit.workspace import build_workspace

    ws = build_workspace()
    cfg = Ros2Config(profile="crtk", arms=("/guard_test/R1", "/guard_test/R2"), masters=("/guard_test/M1", "/guard_test/M2"),
                     diagnostics="/guard_test/diagnostics", rearm="/guard_test/rearm", watchdog_ms=5000.0,
                     rearm_from=("/guard_operator",))
    said: list[str] = []
    with _loopback(tmp_path):
        drv = Ros2Participant(node="guard_driver")
        js = [drv.publisher(cfg.arm_topic(a, "joint_states").name, "sensor_msgs/msg/JointState") for a in range(2)]
        enc = [fastcdr.JointStateEncoder(f"R{a + 1}", default_joint_names(a, 6)) for a in range(2)]
        q = [ws.q0[:6].copy(), ws.q0[6:].copy()]
        stamp = [time.time()]

        def publish():
            sec, nsec = divmod(int(stamp[0] * 1e9), 1_000_000_000)
            for a in range(2):
                fastcdr.write_raw(js[a], enc[a](sec, nsec, q[a].tolist()))

        node = LiveNode(preset=get_preset("A3"), workspace=ws, config=cfg, log=said.append)
        t_end = time.monotonic() + 20.0
        while time.monotonic() < t_end and not all(s.poll(time.monotonic()) for s in node.js):
            publish()
            time.sleep(0.01)
        node.wait_ready(5.0)
        for _ in range(5):
            stamp[0] += 1e-3
            publish()
            time.sleep(0.002)
            node.read_q()
        assert node.stopped is None, node.stopped
        q[0][0] += 0.3
        stamp[0] += 1e6  # the driver's stamps say 10^6 s went by
        publish()
        t_end = time.monotonic() + 5.0
        while node.stopped is None and time.monotonic() < t_end:
            time.sleep(0.002)
            node.read_q()
        assert node.stopped is not None and "R1's joint 1 jumped by 0.3000 rad" in node.stopped, node.stopped
        # a plain participant's re-arm: refused (not a node [ros2].rearm_from names)
        rogue = Ros2Participant().publisher(cfg.rearm, "sensor_msgs/msg/Joy")
        t_end = time.monotonic() + 10.0
        while node.rearm_in.n_refused == 0 and time.monotonic() < t_end:
            fastcdr.write_raw(rogue, fastcdr.joy_bytes(0, 0, "", (), (1,)))
            time.sleep(0.02)
            node._poll_rearm(0.0)
        assert node.rearm_in.n_refused > 0 and node.stopped is not None
        assert any("re-arm refused: a message on /guard_test/rearm from a writer of no ROS 2 node" in s for s in said)
        # the allowed node re-arms
        op = Ros2Participant(node="guard_operator").publisher(cfg.rearm, "sensor_msgs/msg/Joy")
        t_end = time.monotonic() + 10.0
        while node.stopped is not None and time.monotonic() < t_end:
            stamp[0] += 1e-3
            publish()
            node.read_q()
            fastcdr.write_raw(op, fastcdr.joy_bytes(0, 0, "", (), (1,)))
            time.sleep(0.02)
            node._poll_rearm(0.0)
        assert node.stopped is None, said[-3:]
        assert any(s.startswith("re-armed (node /guard_operator) after: R1's joint 1 jumped") for s in said), said
        # a second driver on R2's joint states
        other = Ros2Participant().publisher(cfg.arm_topic(1, "joint_states").name, "sensor_msgs/msg/JointState")
        t_end = time.monotonic() + 10.0
        while node.stopped is None and time.monotonic() < t_end:
            stamp[0] += 1e-3
            publish()
            sec, nsec = divmod(int(stamp[0] * 1e9), 1_000_000_000)
            fastcdr.write_raw(other, enc[1](sec, nsec, (np.asarray(q[1]) + 0.01).tolist()))
            time.sleep(0.005)
            node.read_q()
        assert node.stopped == "2 publishers on /guard_test/R2/measured_js: one driver per arm; stop the other"
        assert node.js[1].refused > 0


def test_rearm_typed_on_the_terminal_and_nothing_else_typed(tmp_path):
    """`rearm` typed on the node's standard input re-arms (once per line); other lines, a
    closed input, and no allowed node: nothing."""
    import io

    from vfkit.ros2.endpoint import Ros2Participant
    from vfkit.ros2.guards import RearmSources

    with _loopback(tmp_path):
        part = Ros2Participant(node="guard_terminal")
        reader = part.subscription("/guard_terminal/rearm", "sensor_msgs/msg/Joy", "default", 10)
        src = RearmSources(part, reader, [], stdin=io.StringIO("hello\n  REARM \nrearm now\n"))
        t_end = time.monotonic() + 5.0
        who = None
        while who is None and time.monotonic() < t_end:
            who = src.poll()
            time.sleep(0.01)
        assert who == "the node's terminal"
        assert src.poll() is None  # one line, one re-arm
        quiet = RearmSources(part, reader, [], stdin=io.StringIO("re-arm\nyes\n"))
        time.sleep(0.2)
        assert quiet.poll() is None and quiet._info is None  # no allowed node: no discovery reader


def test_fake_master_honours_seconds_without_a_node(tmp_path):
    """`fake-master --seconds`: the run ends then, the wait for the node included (it used to
    wait 30 s and replay the whole recording whatever --seconds said)."""
    from vfkit.ros2.fakes import FakeMaster
    from vfkit.sim.master_csv import MasterRecording

    n = 20_000  # a 20 s recording
    rec = MasterRecording(np.arange(n) * 1e-3, np.zeros((2, n, 3)), np.tile([1.0, 0, 0, 0], (2, n, 1)),
                          np.zeros((2, n), dtype=bool))
    with _loopback(tmp_path):
        fm = FakeMaster(recording=rec, config=Ros2Config(masters=("/guard_fm/M1", "/guard_fm/M2")))
        t0 = time.monotonic()
        out = fm.run(wait_s=30.0, duration_s=0.5)
        took = time.monotonic() - t0
    assert took < 15.0, took  # not the 30 s wait, nor the 20 s recording
    assert out["samples"] == 0 and out["wrenches"] == 0  # no node answered: nothing replayed
