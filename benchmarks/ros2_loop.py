"""Benchmark: the distributed loop over ROS 2 on this machine (docs/ros2.md).

Starts `vfkit ros2 fake-robot`, `vfkit ros2 run --preset A3` and `vfkit ros2 fake-master`
(a recording of the double loop, repeated at the test's pace over 80 % of the duration,
then held) on loopback, then prints: master-sample-to-command latency p50/p90/p99/max (for
each master pose, the time the first command after it was written minus its stamp: the
transport, the wait for the node's next cycle and the step), the node's
late steps per 10^4 by cause, commands sent by the node and received by the robot (lost =
sent - received; reliable QoS, the robot's reader keeps 256), and each process's CPU use.

    python benchmarks/ros2_loop.py [--seconds 60] [--watchdog-ms 20] [--spin-us 200]
                                   [--no-realtime] [--cpu 1 --rt-priority 50 --fakes-cpu 0 ...]
                                   [--driver vfkit|rclpy] [--transport cyclone|rclpy|both]

``--driver rclpy``: the robot and the masters are real ROS 2 nodes (``vfkit.ros2.rclpy_peers``,
rclpy on rmw_fastrtps_cpp, 1 kHz timers; the masters move on a small circle instead of the
recording) with nothing set on their side but the domain and the discovery range; their
scheduling is the system's (the fakes_* keys do not apply to them).

``--transport``: the node's ``[ros2].transport`` (docs/ros2.md, "Transports"); ``both`` runs
the three processes twice, the node on Cyclone and then on rclpy, and ends with a table of
both: master-to-command latency p50/p99, commands lost per arm, late steps per 10^4, the
node's step p50/p99 and its CPU.

By default (``--realtime``) the processes run as a real-time deployment runs them: ``--cpu N-1
--rt-priority 50 --fakes-cpu 0 --fakes-rt-priority 40 --lock-memory`` on an N-CPU machine (the node's loop
on its own CPU at SCHED_FIFO, its DDS threads and the stand-ins on another, below it: the
``[ros2]`` keys of docs/ros2.md; best effort: what the system refused is printed).
``--no-realtime``: as the scheduler places them (the ``[ros2]`` defaults). The configuration
used is printed first.

Print only: speed is measured here, never asserted in a test.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def cpu_s(pid: int) -> float:
    """utime + stime of a process so far (s), from /proc."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _version(dist: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "?"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--watchdog-ms", type=float, default=None,
                    help="[ros2].watchdog_ms (default 20 with vfkit's stand-ins; with rclpy: left to the node)")
    ap.add_argument("--spin-us", type=float, default=200.0)
    ap.add_argument("--cpu", type=int, default=None, help="[ros2].cpu: the node's loop on this CPU")
    ap.add_argument("--rt-priority", type=int, default=0, help="[ros2].rt_priority (0: off)")
    ap.add_argument("--fakes-cpu", type=int, default=None, help="[ros2].fakes_cpu: the stand-ins on this CPU")
    ap.add_argument("--fakes-rt-priority", type=int, default=0, help="[ros2].fakes_rt_priority (0: off)")
    ap.add_argument("--lock-memory", action="store_true", help="[ros2].lock_memory (on with --realtime)")
    ap.add_argument("--transport", choices=("cyclone", "rclpy", "both"), default="cyclone",
                    help="[ros2].transport of the node: cyclone (default), rclpy, or both, one after the "
                    "other, with a table comparing them")
    ap.add_argument("--driver", choices=("vfkit", "rclpy"), default="vfkit",
                    help="the robot and masters: vfkit's stand-ins (default) or rclpy nodes (the rclpy extra)")
    ap.add_argument(
        "--realtime", action=argparse.BooleanOptionalAction, default=True,
        help="--cpu N-1 --rt-priority 50 --fakes-cpu 0 --fakes-rt-priority 40 --lock-memory (the default; --no-realtime: "
        "the processes as the scheduler places them, unless --cpu... are given)",
    )
    args = ap.parse_args()
    if args.watchdog_ms is None and args.driver == "vfkit":
        args.watchdog_ms = 20.0
    if args.realtime:
        n_cpu = len(os.sched_getaffinity(0))
        args.cpu = n_cpu - 1 if args.cpu is None else args.cpu
        args.rt_priority = args.rt_priority or 50
        args.fakes_cpu = 0 if args.fakes_cpu is None else args.fakes_cpu
        args.fakes_rt_priority = args.fakes_rt_priority or 40
        args.lock_memory = True
    transports = ("cyclone", "rclpy") if args.transport == "both" else (args.transport,)
    rows = [run(args, tr) for tr in transports]
    if len(rows) > 1:
        print()
        print("node transport | master->command p50 / p99 ms | lost per arm | late per 10^4 | "
              "node step p50 / p99 us | node CPU")
        for r in rows:
            print(f"{r['transport']} | {r['lat_p50']} / {r['lat_p99']} | {r['lost']} | {r['late']:.1f} | "
                  f"{r['step_p50']} / {r['step_p99']} | {r['cpu']:.0f}%")


def run(args: argparse.Namespace, transport: str) -> dict[str, Any]:
    """One run of the three processes with the node on ``transport``; prints its report and
    returns the numbers of the comparison table."""
    import test_ros2_live as t

    tmp = Path(tempfile.mkdtemp(prefix="vfkit-ros2-bench-"))
    # the recording outlasts the node (which stops first, --seconds + 4 after it is ready): no
    # second of the run without master samples; the loops take the benchmark's --seconds
    t.DURATION_S = args.seconds + 10.0
    t.LOOP_S = args.seconds * 0.8
    t.write_loop_recording(tmp / "masters.csv", loops=2.0 * args.seconds / 10.0)
    (tmp / "lo.xml").write_text(t.LOOPBACK)
    table = f"[ros2]\nspin_us = {args.spin_us}\nrt_priority = {args.rt_priority}\n"
    table += f"transport = \"{transport}\"\n"
    table += f"watchdog_ms = {args.watchdog_ms}\n" if args.watchdog_ms is not None else ""
    table += f"fakes_rt_priority = {args.fakes_rt_priority}\nlock_memory = {str(args.lock_memory).lower()}\n"
    table += "".join(f"{k} = {v}\n" for k, v in (("cpu", args.cpu), ("fakes_cpu", args.fakes_cpu)) if v is not None)
    (tmp / "ros2.toml").write_text(table)
    load = os.getloadavg()
    print(f"{os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; cyclonedds "
          f"{_version('cyclonedds')}, rclpy {_version('ros-rclpy')}; the processes' [ros2] table: " + "; ".join(table.split("\n")[1:-1]))
    env = dict(os.environ, CYCLONEDDS_URI=f"file://{tmp / 'lo.xml'}", ROS_DOMAIN_ID=str(100 + os.getpid() % 100))  # (not a test's domain)
    cfg = ["--config", str(tmp / "ros2.toml")]
    vf = [sys.executable, "-m", "vfkit.cli", "ros2"]
    pipes = dict(stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peers = [sys.executable, "-m", "vfkit.ros2.rclpy_peers"]
    ros_pipes = dict(pipes, env=dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    if args.driver == "rclpy":
        robot = subprocess.Popen(peers + ["robot", "--rate-hz", "1000", "--depth", "256",
                                          "--seconds", str(args.seconds + 12)], **ros_pipes)
    else:
        robot = subprocess.Popen(vf + ["fake-robot", *cfg, "--seconds", str(args.seconds + 12)], **pipes)
    # the node on rclpy is a ROS 2 process: the ROS side's environment (the discovery range)
    node_pipes = ros_pipes if transport == "rclpy" else pipes
    node = subprocess.Popen(vf + ["run", "--preset", "A3", *cfg, "--seconds", str(args.seconds + 4)], **node_pipes)
    time.sleep(2.0)
    if args.driver == "rclpy":
        master = subprocess.Popen(peers + ["masters", "--rate-hz", "1000", "--seconds", str(args.seconds + 8)],
                                  **ros_pipes)
    else:
        master = subprocess.Popen(vf + ["fake-master", *cfg, "--master-csv", str(tmp / "masters.csv")], **pipes)
    rname, mname = ("rclpy robot", "rclpy masters") if args.driver == "rclpy" else ("fake-robot", "fake-master")
    procs = {rname: robot, "node": node, mname: master}
    t0 = time.monotonic()
    c0 = {k: cpu_s(p.pid) for k, p in procs.items()}
    time.sleep(args.seconds)
    wall = time.monotonic() - t0
    c1 = {k: cpu_s(p.pid) for k, p in procs.items() if p.poll() is None}
    outs = {k: p.communicate(timeout=120) for k, p in procs.items()}
    n = json.loads(outs["node"][0])
    r = json.loads(outs[rname][0].strip().splitlines()[-1])
    print(f"driver: {args.driver} (robot and masters); node transport: {transport}")
    wd = f"{args.watchdog_ms:g} ms" if args.watchdog_ms is not None else f"{n.get('watchdog_ms', 0):g} ms (derived)"
    print(f"{args.seconds:g} s of the double loop, watchdog {wd}, spin {args.spin_us:g} us")
    print(f"node scheduling: {n.get('scheduling') or 'not reported'}")
    for k in (rname, mname):
        said = [x.split(": ", 1)[1] for x in outs[k][1].splitlines() if "pinn" in x or "SCHED_FIFO" in x or "memory" in x]
        print(f"{k} scheduling: {'; '.join(said) if said else 'not pinned, normal scheduler'}")
    print(f"master sample -> command latency (ms): {n['master_to_command_ms']}")
    print(f"node loop: {n['loop']}")
    lc = n.get("late_by_cause", {})
    print(f"late steps per 10^4: {n['late_per_10k']:.1f}"
          + (f" (overrun {lc['overrun']:.1f}, preempted {lc['preempted']:.1f}, wake-up {lc['wake-up']:.1f})" if lc else ""))
    for line in n.get("late_cycles", []):
        print(f"  late {line}")
    print(f"node stops: {n['stops'] or 'none'}")
    sent, got = n["commands_sent"], r["commands"]
    print(f"commands sent {sent}, received by the robot {got} (lost per arm: {[sent - g for g in got]})")
    for k in procs:
        if k in c1:
            print(f"CPU {k}: {100 * (c1[k] - c0[k]) / wall:.0f}% of one core")
    for k, (_, err) in outs.items():
        tail = [x for x in err.splitlines() if x.strip()][-3:]
        if tail:
            print(f"{k} said: " + " | ".join(tail))
    lat = n["master_to_command_ms"]
    step = re.search(r"step p50 (\d+) us, p99 (\d+) us", n["loop"])
    return {
        "transport": transport, "lat_p50": lat.get("p50"), "lat_p99": lat.get("p99"),
        "lost": [sent - g for g in got], "late": n["late_per_10k"],
        "step_p50": step.group(1) if step else "?", "step_p99": step.group(2) if step else "?",
        "cpu": 100 * (c1["node"] - c0["node"]) / wall if "node" in c1 else float("nan"),
    }


if __name__ == "__main__":
    main()
