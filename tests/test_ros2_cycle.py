"""The live node's lean cycle: its compiled command arithmetic (vfkit.ros2.cycle) against the
plain formulas, its in-place message buffers (fastcdr.Frame) against the encoders and Cyclone,
and a node driven cycle by cycle in this process (a fake robot on the same domain): the
commands the robot receives are the ones the formulas give, and the diagnostics, spread over
four cycles, carry the rows of the step they describe, value for value."""

from __future__ import annotations

import contextlib
import math
import os
import time

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from vfkit.ros2 import cycle, fastcdr, msgs  # noqa: E402
from vfkit.ros2.config import Ros2Config  # noqa: E402

LOOPBACK = """<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>
<AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address="127.0.0.1"/></Peers>
<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex></Discovery>
</Domain></CycloneDDS>"""
#: this run's domain (tests/test_ros2_live.py's scheme, its fifth domain); the topics are this
#: file's own namespace besides
DOMAIN = 1 + 5 * (os.getpid() % 46) + 4


def _plain_advance(q_cmd, q, q_dot, dt, positions, n1):
    v = q_dot if np.isfinite(q_dot).all() else np.zeros_like(q_dot)
    out = q_cmd + dt * v if positions else v.copy()
    lag = np.abs(out - q) if positions else np.zeros_like(q)
    return out, float(lag[:n1].max()), float(lag[n1:].max())


@pytest.mark.parametrize("positions", [True, False])
def test_advance_is_the_formula(positions):
    rng = np.random.default_rng(3)
    for k in range(300):
        n1, n2 = int(rng.integers(1, 8)), int(rng.integers(1, 8))
        q_cmd, q, q_dot = rng.normal(size=(3, n1 + n2))
        if k % 7 == 0:
            q_dot[rng.integers(n1 + n2)] = [math.nan, math.inf, -math.inf][k % 3]
        want, lag1, lag2 = _plain_advance(q_cmd, q, q_dot, 1e-3, positions, n1)
        o1, o2 = np.full(n1, 9.0), np.full(n2, 9.0)
        qc = q_cmd.copy()
        got = cycle.advance(qc, q, q_dot, 1e-3, positions, n1, o1, o2)
        assert np.array_equal(np.concatenate((o1, o2)), want)
        assert got[:2] == (lag1, lag2)
        assert got[2] == bool(np.isfinite(q_dot).all())
        assert np.array_equal(qc, want if positions else q_cmd)  # the commanded path moves on


def test_put_finite_copies_only_finite_values():
    dst = np.array([1.0, 2.0, 3.0])
    assert cycle.put_finite(dst, np.array([4.0, 5.0, 6.0])) and dst.tolist() == [4.0, 5.0, 6.0]
    for bad in (math.nan, math.inf):
        assert not cycle.put_finite(dst, np.array([7.0, bad, 8.0]))
        assert dst.tolist() == [4.0, 5.0, 6.0]


@pytest.mark.parametrize("frame_id", ["", "master", "R1", "a_longer_frame/é"])
def test_frames_give_the_encoders_bytes(frame_id):
    rng = np.random.default_rng(len(frame_id))
    w = fastcdr.Frame.wrench_stamped(frame_id)
    enc = fastcdr.WrenchStampedEncoder(frame_id)
    names = [f"j{i}" for i in range(5)]
    for _ in range(20):
        sec, nsec = int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))
        f = rng.normal(size=3)
        w.values[:] = f
        w.stamp[0], w.stamp[1] = sec, nsec
        assert w.bytes() == fastcdr.padded(enc(sec, nsec, f.tolist(), (0.0, 0.0, 0.0)))
        for n in range(1, 8):
            v = rng.normal(size=n)
            a = fastcdr.Frame.float64_multiarray(n)
            a.values[:] = v
            assert a.bytes() == fastcdr.padded(fastcdr.float64_multiarray(v.tolist()))
        for nm, n in ((names, None), ((), 6)):
            j = fastcdr.Frame.joint_state(frame_id, nm, n)
            p = rng.normal(size=j.values.size)
            j.values[:] = p
            j.stamp[0], j.stamp[1] = sec, nsec
            assert j.bytes() == fastcdr.padded(fastcdr.JointStateEncoder(frame_id, nm, n)(sec, nsec, p.tolist()))
    for fr in (w, a, j):  # the doubles 8-aligned in memory: compiled code writes them in place
        assert fr.values.flags.aligned and fr.values.ctypes.data % 8 == 0 and fr.values.flags.c_contiguous


@contextlib.contextmanager
def _loopback(tmp):
    (tmp / "lo.xml").write_text(LOOPBACK)
    saved = dict(os.environ)
    os.environ.update(CYCLONEDDS_URI=f"file://{tmp / 'lo.xml'}", ROS_DOMAIN_ID=str(DOMAIN))
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def test_cyclone_copies_a_frame_as_it_is_written(tmp_path):
    from vfkit.ros2.endpoint import Ros2Participant

    with _loopback(tmp_path):
        part = Ros2Participant()
        wr = part.publisher("/cycle_test/copy", "std_msgs/msg/Float64MultiArray")
        rd = part.subscription("/cycle_test/copy", "std_msgs/msg/Float64MultiArray", "default", 10)
        f = fastcdr.Frame.float64_multiarray(3)
        got = []
        for k in range(5):
            f.values[:] = [k, k + 0.5, -k]
            fastcdr.write_frame(wr, f)
            f.values[:] = math.nan  # changed right after the write: what was sent must not change
        t_end = time.monotonic() + 5.0
        while len(got) < 5 and time.monotonic() < t_end:
            got += [fastcdr.float64_data(bytes(s.serialize())) for s in rd.take(N=10)]
            time.sleep(0.01)
        assert got == [(k, k + 0.5, -k) for k in range(5)]


def _step_result(node):
    """The ControlResult of the node's last step: the Python path's, or the compiled cycle's
    (on that cycle's own buffers)."""
    if node._cycle_out is not None:
        return node._cycle_out.result
    return node._cycle_fast.result()


@pytest.mark.parametrize(
    "profile,command", [("sas", "positions"), ("sas", "velocities"), ("crtk", "positions")]
)
def test_a_node_cycle_by_cycle_sends_the_formulas_and_its_steps_rows(tmp_path, monkeypatch, profile, command):
    """A LiveNode and a FakeRobot in this process, stepped by hand (no loop, no timing): each
    cycle's commands, as the robot decodes them, are the formula applied to the step's
    q_dot; each DiagnosticArray has every row of the step it is stamped with, with the values
    that step's own result gives (computed right after the step, before the next one)."""
    from vfkit.presets import get_preset
    from vfkit.ros2 import live
    from vfkit.ros2.fakes import FakeRobot
    from vfkit.ros2.live import LiveNode
    from vfkit.ros2.live_parts import diag_values as _diag_values

    monkeypatch.setattr(live, "DIAG_PERIOD_S", 0.02)  # six messages in these 120 cycles
    monkeypatch.setattr(live, "LATENCY_CHUNK", 7)  # the latencies cross many chunks
    from vfkit.workspace import build_workspace

    ws = build_workspace()
    cfg = Ros2Config(
        profile=profile, command=command, arms=("/cycle_test/R1", "/cycle_test/R2"),
        masters=("/cycle_test/M1", "/cycle_test/M2"), diagnostics="/cycle_test/diagnostics",
        rearm="/cycle_test/rearm", watchdog_ms=5000.0,
    )
    with _loopback(tmp_path):
        robot = FakeRobot(workspace=ws, config=cfg)
        node = LiveNode(preset=get_preset("A3"), workspace=ws, config=cfg, log=lambda m: None)
        diag_rd = robot.part.subscription(cfg.diagnostics, "diagnostic_msgs/msg/DiagnosticArray", "default", 64)

        pose_tp = [cfg.master_topic(m, "pose") for m in range(2)]
        pose_out = [robot.part.publisher(t.name, t.type, t.qos) for t in pose_tp]
        pose_enc = fastcdr.PoseStampedEncoder("master")

        def publish(k=None):
            sec, nsec = divmod(time.time_ns(), 1_000_000_000)
            if k is not None:  # master 2 moves 0.05 mm a cycle along x, master 1 holds
                for m in range(2):
                    p = [0.1 + (5e-5 * k if m else 0.0), 0.0, 0.05]
                    fastcdr.write_raw(pose_out[m], pose_enc(sec, nsec, p, (1.0, 0.0, 0.0, 0.0)))
            for a in range(2):
                fastcdr.write_raw(robot.js_out[a], robot._js_bytes[a](sec, nsec, robot.q[a].tolist()))
            for a, (lo, hi) in enumerate(robot.lim_out):
                r = ws.robots[a]
                fastcdr.write_raw(lo, fastcdr.float64_multiarray(r.q_min.tolist()))
                fastcdr.write_raw(hi, fastcdr.float64_multiarray(r.q_max.tolist()))

        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:  # discovery within the process
            publish()
            if all(s.poll(time.monotonic()) for s in node.js):
                break
            time.sleep(0.01)
        node.wait_ready(5.0)
        expected: dict[int, list[tuple[str, str]]] = {}
        n1 = node.n_arm[0]
        for k in range(120):
            publish(k)
            q = node.read_q()
            q_cmd_before = None if node.q_cmd is None else node.q_cmd.copy()
            q_dot = node.step(q, k * 1e-3)
            node.send_q_dot(q_dot)
            node.after_send()
            d = node._diag
            if d is not None and d.stage == "rows":  # a message begun this cycle
                rows = _step_result(node).diagnostics()  # from the step itself, not the copy
                expected[d.t_ns] = _diag_values(rows, d.relaxed, d.scale, d.sent)
            # what the robot receives is the formula on this step's q_dot
            now = time.monotonic()
            robot._take_commands(now)
            got = np.concatenate(robot.q_dot if command == "velocities" else robot.q)
            if command == "velocities":
                want = q_dot
            else:
                base = q if q_cmd_before is None else q_cmd_before
                want = base + 1e-3 * q_dot
                want = np.concatenate([np.clip(want[:n1], ws.robots[0].q_min, ws.robots[0].q_max),
                                       np.clip(want[n1:], ws.robots[1].q_min, ws.robots[1].q_max)])
            assert np.array_equal(got, want), k
            if command == "velocities":
                for a in range(2):
                    r = ws.robots[a]
                    robot.q[a] = np.clip(robot.q[a] + 1e-3 * robot.q_dot[a], r.q_min, r.q_max)
            time.sleep(0.0015)  # 120 cycles: about six diagnostics periods of 20 ms
        assert node.stopped is None, node.stopped
        assert node.tele.mappings[1].target_position[0] != node.tele.mappings[0].target_position[0]
        lat = node.latencies()  # one per master pose that arrived in a running cycle, in order
        assert lat.size == node.n_latency >= 200 and len(node._latency_chunks) > 20
        assert np.isfinite(lat).all() and (lat > 0).all() and (lat < 1.0).all()
        moved = np.abs(np.concatenate(robot.q) - ws.q0).max()
        assert moved > 1e-4  # the masters drove the arms: the commands above were not all zero
        got_msgs = []
        t_end = time.monotonic() + 5.0
        while len(got_msgs) < len(expected) - 1 and time.monotonic() < t_end:
            got_msgs += diag_rd.take(N=64)
            time.sleep(0.01)
    assert node._cycle_fast is not None  # the compiled cycle ran (TeleopCycle.run)
    rows = _step_result(node).diagnostics()
    labels = {lab for lab, d in rows.items() if math.isfinite(d.distance_m)}  # (speed rows: no distance)
    assert len(labels) >= 6, sorted(rows)
    assert len(expected) >= 4 and len(got_msgs) >= len(expected) - 1  # the last may be in the making
    for m in got_msgs:
        t_ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        (status,) = m.status
        assert status.level == msgs.OK and status.message == "running"
        kv = [(x.key, x.value) for x in status.values]
        assert kv == expected[t_ns]
        keys = {x[0] for x in kv}
        assert {f"{lab}.distance_mm" for lab in labels} <= keys
        assert {f"{lab}.margin_mm" for lab in labels} <= keys
