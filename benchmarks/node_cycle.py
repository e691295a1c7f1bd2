"""Benchmark: the ROS 2 node's cycle in one process, without the loop's scheduling
(docs/ros2.md): a ``LiveNode`` and a ``FakeRobot`` on a loopback domain, the masters
published from here, and each cycle's parts timed (``read_q``, ``step``, ``send_q_dot``,
``after_send``), beside the supervised step alone (``SafetySupervisor.step`` on the same
controller, the node's floor on the Python path) and the compiled cycle alone
(``TeleopCycle.run`` on its own controller, masters held: the floor of the compiled path)
measured in the same run. Prints medians and p99 (us) and the ratio of the node's command
path (read + step + send) to each.

    python benchmarks/node_cycle.py [--cycles 20000] [--preset A3] [--profile sas]
                                    [--command velocities|positions] [--marks]

Print only: speed is measured here, never asserted in a test.

Instruction counts (load-independent, unlike the times on a shared machine): with ``--marks``
the benchmark calls ``os.getppid()`` right before and after the node's cycles, the
supervised steps alone and the compiled cycles alone, so that

    valgrind --tool=callgrind --trace-children=yes --dump-before=getppid \
        python benchmarks/node_cycle.py --cycles 2000 --marks

writes one profile per part: callgrind.out.PID.2 holds the node's cycles (with the fake
master's and robot's writes from this process, the same in every run), .4 the supervised
steps alone, .6 the compiled cycles alone; divide their totals (``callgrind_annotate``'s
first line) by the cycles. The set-up under full instrumentation takes an hour on a loaded machine; with
``--instr-atstart=no`` and ``os.getppid`` replaced by callgrind's client requests
(``CALLGRIND_START_INSTRUMENTATION`` at the first mark, ``CALLGRIND_DUMP_STATS`` at the
others: a two-function C helper loaded with ctypes) it takes minutes, and the parts are
callgrind.out.PID.1 (the node's cycles), .3 (the supervised steps) and .5 (the compiled
cycles).
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

LOOPBACK = """<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>
<AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address="127.0.0.1"/></Peers>
<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex></Discovery>
</Domain></CycloneDDS>"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--preset", default="A3")
    ap.add_argument("--profile", default="sas", choices=("sas", "crtk"))
    ap.add_argument("--command", default="velocities", choices=("velocities", "positions"))
    ap.add_argument("--domain", type=int, default=97, help="ROS_DOMAIN_ID of this run (its own)")
    ap.add_argument("--marks", action="store_true", help="os.getppid() between the parts (callgrind)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="vfkit-node-cycle-"))
    (tmp / "lo.xml").write_text(LOOPBACK)
    os.environ.update(CYCLONEDDS_URI=f"file://{tmp / 'lo.xml'}", ROS_DOMAIN_ID=str(args.domain))

    from vfkit.objectives import Pose
    from vfkit.presets import get_preset, make_controller
    from vfkit.ros2 import fastcdr
    from vfkit.ros2.config import Ros2Config
    from vfkit.ros2.fakes import FakeRobot
    from vfkit.ros2.live import LiveNode
    from vfkit.safety.guard import SafetySupervisor
    from vfkit.workspace import build_workspace

    ws = build_workspace()
    preset = get_preset(args.preset)
    cfg = Ros2Config(
        profile=args.profile, command=args.command, arms=("/bench/R1", "/bench/R2"),
        masters=("/bench/M1", "/bench/M2"), diagnostics="/bench/diagnostics", rearm="/bench/rearm",
        watchdog_ms=60000.0,
    )
    robot = FakeRobot(workspace=ws, config=cfg)
    node = LiveNode(preset=preset, workspace=ws, config=cfg, log=lambda m: None)
    pose_out = [robot.part.publisher(t.name, t.type, t.qos) for t in (cfg.master_topic(m, "pose") for m in range(2))]
    pose_enc = fastcdr.PoseStampedEncoder("master")

    def publish(k: int | None) -> None:
        sec, nsec = divmod(time.time_ns(), 1_000_000_000)
        if k is not None:  # master 2 moves on a 5 mm circle, master 1 holds
            a = 2 * math.pi * k / 4000
            for m in range(2):
                p = [0.1 + (5e-3 * math.cos(a) if m else 0.0), 5e-3 * math.sin(a) if m else 0.0, 0.05]
                fastcdr.write_raw(pose_out[m], pose_enc(sec, nsec, p, (1.0, 0.0, 0.0, 0.0)))
        for i in range(2):
            fastcdr.write_raw(robot.js_out[i], robot._js_bytes[i](sec, nsec, robot.q[i].tolist()))  # noqa: SLF001
        if k is None:
            for i, (lo, hi) in enumerate(robot.lim_out):
                r = ws.robots[i]
                fastcdr.write_raw(lo, fastcdr.float64_multiarray(r.q_min.tolist()))
                fastcdr.write_raw(hi, fastcdr.float64_multiarray(r.q_max.tolist()))

    t_end = time.monotonic() + 20.0
    while time.monotonic() < t_end:  # discovery within the process
        publish(None)
        if all(s.poll(time.monotonic()) for s in node.js):
            break
        time.sleep(0.01)
    node.wait_ready(10.0)
    parts = np.zeros((args.cycles, 4))
    dt = 1.0 / cfg.rate_hz
    mark = os.getppid if args.marks else (lambda: 0)
    mark()
    for k in range(args.cycles):
        publish(k)
        robot_q = np.concatenate(robot.q)
        t0 = time.perf_counter_ns()
        q = node.read_q()
        t1 = time.perf_counter_ns()
        q_dot = node.step(q, k * dt)
        t2 = time.perf_counter_ns()
        node.send_q_dot(q_dot)
        t3 = time.perf_counter_ns()
        node.after_send()
        t4 = time.perf_counter_ns()
        parts[k] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3)
        n1 = len(robot.q[0])  # the robot integrates the command it would have received
        nxt = robot_q + dt * q_dot if args.command == "velocities" else robot_q
        robot.q[0][:], robot.q[1][:] = nxt[:n1], nxt[n1:]
    mark()
    if node.stopped:
        print(f"node stopped: {node.stopped}")

    # the floor: the supervised step alone, the same controller and targets, in this run
    ctrl = make_controller(preset, ws)
    st = ctrl.states(ws.q0)
    sup = SafetySupervisor(ctrl, [Pose(s.t.copy(), s.r.copy()) for s in st])
    targets = [Pose(s.t.copy(), s.r.copy()) for s in st]
    q = ws.q0.copy()
    floor = np.zeros(args.cycles)
    mark()
    for k in range(args.cycles):
        t0 = time.perf_counter_ns()
        out = sup.step(q, k * dt, targets)
        floor[k] = time.perf_counter_ns() - t0
        q = q + dt * out.q_dot
    mark()
    floors = [("supervised step alone", floor)]
    from vfkit.teleop.cycle import TeleopCycle

    if hasattr(TeleopCycle, "run"):  # the compiled cycle alone: masters held, no event
        tele = TeleopCycle(ws=ws, preset=preset, supervised=True)
        q = ws.q0.copy()
        fast = np.zeros(args.cycles)
        mark()
        for k in range(args.cycles):
            t0 = time.perf_counter_ns()
            cs = tele.run(q, k * dt)
            fast[k] = time.perf_counter_ns() - t0
            q = q + dt * (tele.fast.q_dot if cs is None else cs.q_dot)
        mark()
        floors.append(("compiled cycle alone", fast))
    warm = args.cycles // 10
    parts = parts[warm:] / 1e3
    floors = [(name, x[warm:] / 1e3) for name, x in floors]
    cmd = parts[:, :3].sum(axis=1)
    print(f"{args.cycles - warm} cycles (after {warm} warm-up), preset {args.preset}, {args.profile}, {args.command}; "
          f"load average {os.getloadavg()[0]:.2f}")
    for name, x in (("read_q", parts[:, 0]), ("step", parts[:, 1]), ("send_q_dot", parts[:, 2]),
                    ("after_send", parts[:, 3]), ("command path (read+step+send)", cmd), *floors):
        print(f"  {name:32s} p50 {np.median(x):7.1f} us   p99 {np.percentile(x, 99):7.1f} us")
    for name, x in floors:
        print(f"  command path / {name}: {np.median(cmd) / np.median(x):.2f}x (medians)")


if __name__ == "__main__":
    main()
