"""The distributed loop on one machine: `vfkit ros2 run`, `vfkit ros2 fake-robot` and
`vfkit ros2 fake-master` as three processes speaking ROS 2 over Cyclone DDS on loopback (a
unicast peer, no multicast). The fixtures hold, computed from the joint states the fake
robot published, and the double loop agrees with `vfkit simulate` of the same recording;
faults (a killed robot, a killed master, bad master packets, a second commander) are each
handled as docs/ros2.md says."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from vfkit.presets import get_preset, make_controller  # noqa: E402
from vfkit.quat import qmul  # noqa: E402
from vfkit.teleop.cycle import TeleopCycle  # noqa: E402
from vfkit.teleop.master import default_camera, rotation_between  # noqa: E402
from vfkit.teleop.record import AngleTracker  # noqa: E402
from vfkit.workspace import build_workspace  # noqa: E402

LOOPBACK = """<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>
<AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address="127.0.0.1"/></Peers>
<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex></Discovery>
</Domain></CycloneDDS>"""
#: a loaded 2-core test machine misses 1 ms deadlines by tens of ms; the watchdog must not
#: take that for a dead driver (a real set-up keeps the 20 ms default, docs/ros2.md)
CONFIG = """[ros2]
watchdog_ms = 300.0
spin_us = 0.0
rearm_from = ["/vfkit_test_operator"]
"""
VFKIT = [sys.executable, "-m", "vfkit.cli", "ros2"]
LOOP_S = 8.0
DURATION_S = 10.0


#: each test run has its own five DDS domains (by its process id): two runs at once on one
#: machine (loopback peers) on the same domain would see each other's robots and nodes
DOMAIN0 = 1 + 5 * (os.getpid() % 46)


def _env(tmp: Path, k: int) -> dict[str, str]:
    """The processes' environment: loopback only, on this run's domain ``k`` (0..4)."""
    (tmp / "lo.xml").write_text(LOOPBACK)
    env = dict(os.environ)
    env.update(CYCLONEDDS_URI=f"file://{tmp / 'lo.xml'}", ROS_DOMAIN_ID=str(DOMAIN0 + k))
    return env


@contextlib.contextmanager
def _on_domain(env: dict[str, str]):
    """The test process itself on the processes' DDS domain and loopback configuration while
    the block runs (Cyclone reads both variables as a participant is made); the environment
    is restored after."""
    saved = dict(os.environ)
    try:
        os.environ.update(CYCLONEDDS_URI=env["CYCLONEDDS_URI"], ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"])
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def write_loop_recording(path: Path, *, loops: float = 2.0) -> None:
    """Master 2 drives R2's tooltip twice around R1's shaft on the guidance circle (entering it
    over the first second), its shaft pivoting about its entry point, in LOOP_S s, then holds;
    master 1 holds still: the masters an ideal operator would move, through the inverse of
    the relative mapping."""
    ws = build_workspace()
    preset = get_preset("A3")
    ctrl = make_controller(preset, ws)
    cam = default_camera(ws.suture_site)
    tele = TeleopCycle(ws=ws, preset=preset, ctrl=ctrl, camera=cam)
    s = ctrl.states(ws.q0)
    t1, l1, t2, r2 = s[0].t, s[0].l, s[1].t, s[1].r
    c = t1 + float((t2 - t1) @ l1) * l1
    u = t2 - c
    rho = float(np.linalg.norm(u))
    u /= rho
    v = np.cross(l1, u)
    l2_0 = s[1].l
    entry = ws.entry_points[1]
    m1 = tele.mappings[0].master_anchor_p
    cols = ["t"] + [f"m{i}_{k}" for i in (1, 2) for k in ("x", "y", "z", "qw", "qx", "qy", "qz")]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k in range(int(DURATION_S * 1000) + 1):
            t = k * 1e-3
            x = min(t / LOOP_S, 1.0)
            phase = loops * 2 * math.pi * x * x * (3 - 2 * x)  # smooth start and stop
            radius = rho + (preset.r_guide_m - rho) * min(t, 1.0)
            p = c + radius * (math.cos(phase) * u + math.sin(phase) * v)
            d = p - entry
            rot = qmul(rotation_between(l2_0, d / np.linalg.norm(d)), r2)
            mp = tele.mappings[1].master_position_for(p)
            mr = tele.mappings[1].master_orientation_for(rot)
            w.writerow([f"{t:.3f}", *m1, 1.0, 0.0, 0.0, 0.0, *mp, *mr])


def _robot(tmp: Path, env: dict[str, str], *, seconds: float, record: str = "robot.npz", args=()):
    return subprocess.Popen(
        VFKIT + ["fake-robot", "--config", str(tmp / "ros2.toml"), "--seconds", str(seconds), "--record",
                 str(tmp / record), *args],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _start(tmp: Path, env: dict[str, str], *, seconds: float, master: bool = True, node_args=()):
    (tmp / "ros2.toml").write_text(CONFIG)
    cfg = ["--config", str(tmp / "ros2.toml")]
    robot = _robot(tmp, env, seconds=seconds + 30)
    node = subprocess.Popen(
        VFKIT + ["run", "--preset", "A3", *cfg, "--seconds", str(seconds + 3), "--ready-timeout", "30", *node_args],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    mast = None
    if master:
        mast = subprocess.Popen(
            VFKIT + ["fake-master", *cfg, "--master-csv", str(tmp / "masters.csv"), "--log", str(tmp / "wrench.npz"),
                     "--wait", "40"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
    return robot, node, mast


def _finish(robot, node, mast=None, timeout: float = 90.0):
    """Wait for the node to end, then stop the stand-ins (SIGTERM: they save what they
    recorded and exit); (stdout, stderr) of each."""
    out = {}
    for name, p in (("node", node), ("robot", robot), ("master", mast)):
        if p is None:
            out[name] = ("", "")
            continue
        if name != "node" and p.poll() is None:
            p.terminate()
        try:
            so, se = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            so, se = p.communicate()
        out[name] = (so, se)
    return out["robot"], out["node"], out["master"]


def _fixture_excess(q: np.ndarray) -> dict[str, float]:
    """The worst excess over each A3 fixture of the arms at the published joint states."""
    ws = build_workspace()
    ctrl = make_controller(get_preset("A3"), ws)
    worst: dict[str, float] = {}
    for qk in q[:: 5]:
        st = ctrl.states(qk)
        for c in ctrl.constraints:
            worst[c.name] = max(worst.get(c.name, 0.0), c.violation(st, 0.0))
    return worst


def _loop_metrics(t: np.ndarray, tip1, l1, tip2, r_guide: float) -> tuple[float, float | None]:
    """(mean |radial error| mm over the looping, completion time s) of a tooltip series."""
    d = tip2 - tip1
    ax = (d * l1).sum(axis=1)
    rad = np.linalg.norm(d - ax[:, None] * l1, axis=1)
    tr = AngleTracker(default_camera(build_workspace().suture_site).R[:, 2])
    done = None
    for k in range(len(t)):
        a = tr.update(tip1[k], l1[k], tip2[k])
        if done is None and abs(a) >= 4 * math.pi:
            done = float(t[k])
    sel = (t >= 1.0) & (t <= (done if done is not None else LOOP_S))  # on the circle
    return float(np.mean(np.abs(rad[sel] - r_guide))) * 1e3, done


def test_distributed_loop_holds_the_fixtures_and_agrees_with_simulate(tmp_path):
    write_loop_recording(tmp_path / "masters.csv")
    env = _env(tmp_path, 0)
    robot, node, mast = _start(tmp_path, env, seconds=DURATION_S)
    (rs, re_), (ns, ne), (ms, me) = _finish(robot, node, mast)
    assert node.returncode == 0, ne[-3000:]
    assert "ready" in ne and "STOPPED" not in ne, ne[-2000:]
    rec = np.load(tmp_path / "robot.npz")
    w = np.load(tmp_path / "wrench.npz")
    t0 = float(w["t0_monotonic"][0])
    q = rec["q"]
    t = rec["t_monotonic"] - t0
    keep = (t >= 0.0) & (t <= DURATION_S)
    assert keep.sum() > 0.3 * DURATION_S * 1000  # the fake robot published (1 kHz, less on a loaded machine)
    # every fixture holds to 0.05 mm, at the joint states the robot published
    worst = _fixture_excess(q[keep])
    assert max(worst.values()) <= 0.05e-3, worst
    # the same recording through vfkit simulate
    from vfkit.sim.commands import simulate

    simulate(preset_name="A3", master_csv=tmp_path / "masters.csv", out=tmp_path / "sim")
    log = np.load(tmp_path / "sim" / "trial.npz")
    e_sim, done_sim = _loop_metrics(log["t"], log["tip1"], log["l1"], log["tip2"], get_preset("A3").r_guide_m)
    ctrl = make_controller(get_preset("A3"), build_workspace())
    every = 2  # every 2nd published sample (~2 ms): finer than the completion tolerance
    st = [ctrl.states(qk) for qk in q[keep][::every]]
    e_live, done_live = _loop_metrics(
        t[keep][::every], np.array([s[0].t for s in st]), np.array([s[0].l for s in st]), np.array([s[1].t for s in st]),
        get_preset("A3").r_guide_m,
    )
    assert done_sim is not None and done_live is not None, (done_sim, done_live)
    # the live loop sees each master sample after the DDS transport and its own cycle
    # (measured: a few ms here, up to ~50 ms when the machine stalls): its tooltip runs that
    # much behind simulate's, so the loop ends up to that much later (0.25 s allows five
    # such stalls); it can also end a few ms earlier, as the two clocks are sampled at the
    # robot's and the master's own ~1 ms cycles; the radial error moves by at most the
    # tooltip's radial speed (< 5 mm/s here) times that delay
    assert -0.02 <= done_live - done_sim <= 0.25, (done_sim, done_live)
    assert abs(e_live - e_sim) <= 0.25, (e_sim, e_live)
    assert w["force"].shape[0] > 1000  # the masters received the node's wrenches


def _hold_recording(path: Path, seconds: float, *, bad: dict[int, str] | None = None) -> None:
    """Masters holding still for ``seconds`` (so the arms hold), with ``bad`` rows: at sample k
    a NaN, a 10 cm jump or a non-unit quaternion on master 2 (the CSV reader refuses those, so
    these go out through FakeMaster's publisher directly: see _bad_master)."""
    cols = ["t"] + [f"m{i}_{k}" for i in (1, 2) for k in ("x", "y", "z", "qw", "qx", "qy", "qz")]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k in range(int(seconds * 1000) + 1):
            w.writerow([f"{k * 1e-3:.3f}", -0.1, 0.0, 0.0, 1, 0, 0, 0, 0.1, 0.0, 0.0, 1, 0, 0, 0])


def _excess_during(tmp: Path) -> float:
    rec = np.load(tmp / "robot.npz")
    return max(_fixture_excess(rec["q"]).values())


def _node_stderr_until(node, text: str, timeout: float = 40.0, poke=None) -> str:
    """Read the node's stderr (raw, from its file descriptor) until ``text`` appears or the
    timeout: what it said so far. ``poke()`` is called every 0.2 s meanwhile."""
    import selectors

    fd = node.stderr.fileno()
    sel = selectors.DefaultSelector()
    sel.register(fd, selectors.EVENT_READ)
    seen = b""
    t_end = time.monotonic() + timeout
    while text.encode() not in seen and time.monotonic() < t_end:
        if poke is not None:
            poke()
        if sel.select(timeout=0.2):
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            seen += chunk
    sel.close()
    return seen.decode(errors="replace")


@pytest.mark.slow  # three processes for ~20 s; CI runs the distributed loop and the second publisher
def test_robot_killed_mid_run_stops_within_the_watchdog_and_only_a_rearm_restarts_without_a_jump(tmp_path):
    """The fake robot killed: the node stops commanding within its watchdog and says why. A
    re-arm while the joint states are still stale is refused. The driver restarted with R1's
    wrist rolled 0.05 rad from where the node last commanded it: the node holds (no command)
    until a message on the rearm topic; then its first command is the measured position, not
    the old target. The node runs with --record and is ended by SIGTERM: the bag is complete,
    with the stop in it."""
    from vfkit.ros2 import fastcdr
    from vfkit.ros2.config import load_config
    from vfkit.ros2.endpoint import Ros2Participant, matched_publications

    _hold_recording(tmp_path / "masters.csv", 40.0)
    env = _env(tmp_path, 1)
    bag = tmp_path / "live.mcap"
    robot, node, mast = _start(tmp_path, env, seconds=30.0, node_args=["--record", str(bag), "--record-rate-hz", "50"])
    said = _node_stderr_until(node, "ready")
    assert "ready" in said, said
    time.sleep(0.5)
    robot.send_signal(signal.SIGKILL)
    t_kill = time.monotonic()
    said += _node_stderr_until(node, "STOPPED", timeout=10.0)
    t_said = time.monotonic()
    assert "STOPPED" in said and "joint states are" in said and "watchdog" in said, said
    # it stopped when the last joint state was just over the watchdog (300 ms here) old, by its
    # own clock (a cycle late at most; a loaded 2-core machine stalls a process for up to a few
    # hundred ms)...
    age_ms = float(re.search(r"joint states are ([0-9.]+) ms old", said).group(1))
    assert 300.0 <= age_ms < 300.0 + 500.0, said  # stopped when the age reaches the watchdog
    # ...and said so at once (the test reads its stderr: slower when other processes share the cores)
    assert t_said - t_kill < 0.3 + 2.0, t_said - t_kill
    c = load_config(str(tmp_path / "ros2.toml"))
    ws = build_workspace()
    q_new = ws.q0.copy()
    q_new[5] += 0.05  # R1's wrist roll: the tooltip stays, its frame turns
    robot2 = None
    with _on_domain(env):
        part = Ros2Participant(node="vfkit_test_operator")  # a re-arm source [ros2].rearm_from names
        rearm = part.publisher(c.rearm, "sensor_msgs/msg/Joy")

        def poke():
            fastcdr.write_raw(rearm, fastcdr.joy_bytes(0, 0, "", (), (1,)))

        said += _node_stderr_until(node, "re-arm refused: R1", timeout=10.0, poke=poke)
        assert "re-arm refused: R1's joint states are still stale" in said, said
        cmd_t = c.arm_topic(0, "command")
        cmds = part.subscription(cmd_t.name, cmd_t.type, "default", 4096)
        js = part.subscription(c.arm_topic(0, "joint_states").name, "sensor_msgs/msg/JointState", "default", 1)
        robot2 = _robot(tmp_path, env, seconds=60, record="robot2.npz", args=["--q0=" + ",".join(repr(float(v)) for v in q_new)])
        t_end = time.monotonic() + 40.0
        q_meas = None
        while (q_meas is None or not matched_publications(cmds)) and time.monotonic() < t_end and robot2.poll() is None:
            data, _ = fastcdr.take_newest_bytes(js)
            if data is not None:
                q_meas = np.array(fastcdr.joint_state(data)[2])
            time.sleep(0.02)
        assert matched_publications(cmds) == 1  # the node's command writer sees this reader
        assert q_meas is not None, ("the restarted robot published no joint states", robot2.poll(),
                                    robot2.stderr.read() if robot2.poll() is not None else "")
        np.testing.assert_allclose(q_meas, q_new[:6], atol=1e-12)
        time.sleep(0.3)  # fresh joint states, no re-arm yet: the node holds
        assert not [x for x in cmds.take(N=4096) if hasattr(x, "data")], "commanded before a re-arm"
        assert "re-armed" not in said
        said += _node_stderr_until(node, "re-armed (node /vfkit_test_operator) after", timeout=10.0, poke=poke)
        assert "after: R" in said and "joint states are" in said.split("re-armed (")[1], said
        time.sleep(0.3)
        got = [np.array(x.data) for x in cmds.take(N=4096) if hasattr(x, "data")]
    node.send_signal(signal.SIGTERM)
    (_, _), (ns, ne), _ = _finish(robot2, node, mast)
    assert len(got) >= 10, (len(got), said[-1500:], ne[-1500:])  # it commands again
    # the first command is where the arm is (one step of a holding arm away), not the old target
    # 0.05 rad back; and it stays there
    assert np.max(np.abs(got[0] - q_meas)) < 1e-3, (got[0] - q_meas).tolist()
    assert max(np.max(np.abs(g - q_meas)) for g in got) < 2e-3
    # SIGTERM: the node sent its last command, finished the bag and exited as vfkit does
    assert node.returncode == 143, ne[-2000:]
    assert "Traceback" not in ne and f"to {bag}" in ne, ne[-2000:]
    assert bag.is_file() and not (tmp_path / "live.partial.mcap").exists()
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(bag, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        rec = {m.name: m.metadata for m in r.iter_metadata()}
        q_bag = np.array([m.position for _, ch, _, m in r.iter_decoded_messages(topics=["/vfkit/joint_states"])])
    assert "joint states are" in rec["vfkit.ros2.record"]["stops"], rec
    assert int(rec["vfkit.ros2.record"]["rows_written"]) == len(q_bag) > 50 * 3  # 50 Hz over the run
    assert np.max(np.abs(q_bag[-1, :6] - q_new[:6])) < 2e-3  # up to the end: the arm where the new driver put it


@pytest.mark.slow  # three processes; the bad-packets test (also slow) ends with its master falling silent too
def test_master_killed_the_arms_hold(tmp_path):
    _hold_recording(tmp_path / "masters.csv", 30.0)
    env = _env(tmp_path, 2)
    from vfkit.ros2 import fastcdr
    from vfkit.ros2.config import load_config
    from vfkit.ros2.endpoint import Ros2Participant

    robot, node, mast = _start(tmp_path, env, seconds=8.0)
    said = _node_stderr_until(node, "ready")
    with _on_domain(env):  # the master is publishing (it starts slowly on a loaded machine)
        c = load_config(str(tmp_path / "ros2.toml"))
        seen = Ros2Participant().subscription(c.master_topic(1, "pose").name, "geometry_msgs/msg/PoseStamped")
        t_end = time.monotonic() + 30.0
        while fastcdr.take_newest_bytes(seen)[0] is None and time.monotonic() < t_end:
            time.sleep(0.05)
    time.sleep(1.5)
    mast.send_signal(signal.SIGKILL)
    (_, _), (ns, ne), _ = _finish(robot, node, mast)
    assert "STOPPED" not in said + ne, said + ne
    out = json.loads(ns)
    assert out["safety_events"].get("master_timeout", 0) >= 1, out  # the guard saw the silence
    rec = np.load(tmp_path / "robot.npz")
    q = rec["q"]
    # after the master died the arms hold: no joint moves more than 1 mrad over the rest
    t = rec["t_monotonic"]
    late = q[t > t[-1] - 2.0]  # the last 2 s, well after the master died
    assert late.size and np.max(np.abs(late - late[0])) < 1e-3
    assert _excess_during(tmp_path) <= 0.05e-3


@pytest.mark.slow  # three processes for ~12 s; the guard's rejections are also tested in process
def test_bad_master_packets_are_rejected_and_no_boundary_is_crossed(tmp_path):
    """NaN, a 10 cm jump and a non-unit quaternion published on master 2's pose topic."""
    from vfkit.ros2 import fastcdr
    from vfkit.ros2.config import load_config
    from vfkit.ros2.endpoint import Ros2Participant

    env = _env(tmp_path, 3)
    (tmp_path / "ros2.toml").write_text(CONFIG)
    cfg = ["--config", str(tmp_path / "ros2.toml")]
    robot = subprocess.Popen(
        VFKIT + ["fake-robot", *cfg, "--seconds", "12", "--record", str(tmp_path / "robot.npz")],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    node = subprocess.Popen(
        VFKIT + ["run", "--preset", "A3", *cfg, "--seconds", "7", "--ready-timeout", "30"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    with _on_domain(env):
        part = Ros2Participant()
        c = load_config(str(tmp_path / "ros2.toml"))
        pose = [part.publisher(c.master_topic(m, "pose").name, "geometry_msgs/msg/PoseStamped") for m in range(2)]
        said = _node_stderr_until(node, "ready")
        assert "ready" in said, said
        t_end = time.monotonic() + 20.0  # the node's readers matched (discovery is slower on a loaded machine)
        while min(w.get_publication_matched_status().current_count for w in pose) < 1 and time.monotonic() < t_end:
            time.sleep(0.02)
        good = [(-0.1, 0.0, 0.0), (0.1, 0.0, 0.0)]
        # each bad packet sent for 10 samples: the node takes the newest sample of each cycle
        bad = {k0 + i: v for k0, v in ((800, (float("nan"), 0.0, 0.0)), (1600, (0.2, 0.0, 0.0)), (2400, "quat"))
               for i in range(10)}
        for k in range(3200):  # 3.2 s of master packets
            for m in range(2):
                p, q = good[m], (1.0, 0.0, 0.0, 0.0)
                if m == 1 and k in bad:
                    if bad[k] == "quat":
                        q = (0.7, 0.0, 0.0, 0.0)
                    else:
                        p = bad[k]
                fastcdr.write_raw(pose[m], fastcdr.pose_stamped_bytes(0, 0, "master", p, q))
            time.sleep(0.001)
        t_silent = time.monotonic()  # then the masters fall silent, as a killed master process does
    (_, _), (ns, ne), _ = _finish(robot, node)
    out = json.loads(ns)
    ev = out["safety_events"]
    assert ev.get("non_finite", 0) >= 1 and ev.get("position_jump", 0) >= 1, out
    assert ev.get("non_unit_quaternion", 0) >= 1, out
    assert ev.get("master_timeout", 0) >= 1, out  # the silence was seen
    assert _excess_during(tmp_path) <= 0.05e-3
    rec = np.load(tmp_path / "robot.npz")
    t, q = rec["t_monotonic"], rec["q"]
    late = q[(t > t_silent + 0.5) & (t < t_silent + 2.0)]  # the arms hold once the masters are silent
    assert late.size and np.max(np.abs(late - late[0])) < 1e-3


def test_a_second_publisher_on_a_command_topic_is_refused(tmp_path):
    from vfkit.ros2.config import load_config
    from vfkit.ros2.endpoint import Ros2Participant

    env = _env(tmp_path, 4)
    (tmp_path / "ros2.toml").write_text(CONFIG)
    cfg = ["--config", str(tmp_path / "ros2.toml")]
    robot = subprocess.Popen(
        VFKIT + ["fake-robot", *cfg, "--seconds", "8"], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )
    with _on_domain(env):
        part = Ros2Participant()
        c = load_config(str(tmp_path / "ros2.toml"))
        t = c.arm_topic(0, "command")
        other = part.publisher(t.name, t.type)  # another node commanding R1
        node = subprocess.run(
            VFKIT + ["run", "--preset", "A3", *cfg, "--seconds", "2", "--ready-timeout", "20"],
            env=env, capture_output=True, text=True, timeout=120,
        )
        from vfkit.ros2 import fastcdr

        # two publishers on R1's command topic: the fake robot refuses both, as sas does
        other2 = Ros2Participant().publisher(t.name, t.type)
        for _ in range(400):
            fastcdr.write_raw(other, fastcdr.float64_multiarray([0.3] * 6))
            fastcdr.write_raw(other2, fastcdr.float64_multiarray([0.3] * 6))
            time.sleep(0.002)
    assert node.returncode != 0 and "another publisher is already on" in node.stderr, node.stderr
    assert "Traceback" not in node.stderr
    robot.terminate()
    _, re_ = robot.communicate(timeout=30)
    assert "refusing commands on /vfkit/R1/set/target_joint_positions: 2 publishers" in re_, re_
