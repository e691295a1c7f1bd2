"""Benchmark: does this machine itself stall a 1 kHz real-time loop? (docs/ros2.md)

The control: vfkit's own fixed-rate loop (``RealtimeRunner``, the loop ``vfkit ros2 run``
uses) with the ROS 2 node's placement (``--cpu``, ``--rt-priority``, memory locked) but a
step that does a fixed, tiny amount of work: a calibrated number of iterations reading two
clocks (``--busy-us`` of CPU at the median, about the node's cycle), no allocation, no
I/O, no system call but the clocks. Whatever makes such a step late, or an "overrun" (a
cycle charged more than the period of CPU time), is the machine's (the kernel's interrupts
and soft interrupts, which this kernel charges to the running thread when
``CONFIG_IRQ_TIME_ACCOUNTING`` is off, or the hypervisor), not vfkit's code.

Inside each step every gap between two consecutive clock reads over ``--gap-us`` is kept
with the thread CPU time charged over it: a gap the thread was charged for (CPU ~= wall)
is time taken from it below the scheduler (an interrupt, a soft interrupt, or a hypervisor
exit not reported as steal); a gap it was not charged for is time it was descheduled.

    python benchmarks/machine_stalls.py [--seconds 60] [--cpu 1] [--rt-priority 50]
                                        [--busy-us 250] [--gap-us 100] [--load-other]

``--load-other`` keeps the other CPUs busy (one Python spin each, as the node's stand-ins
and DDS threads are) during the run. Prints the runner's late steps by cause, the gaps
by size with the worst ten, and this CPU's steal, interrupt and soft-interrupt counts over
the run. Print only: measured here, never asserted in a test.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def cpu_counters(cpu: int) -> dict[str, int]:
    """This CPU's steal time (ticks), interrupts and soft interrupts so far (from /proc)."""
    out: dict[str, int] = {}
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith(f"cpu{cpu} "):
                    fields = line.split()
                    out["steal_ticks"] = int(fields[8])
                    out["irq_ticks"] = int(fields[6])
                    out["softirq_ticks"] = int(fields[7])
        for name in ("interrupts", "softirqs"):
            with open(f"/proc/{name}") as f:
                header = f.readline().split()
                col = header.index(f"CPU{cpu}") + 1
                for line in f:
                    parts = line.split()
                    if len(parts) > col and parts[col].isdigit():
                        key = f"{name}:{parts[0].rstrip(':')}"
                        out[key] = int(parts[col])
    except (OSError, ValueError):
        pass
    return out


def make_step(n_iter: int, gap_ns: int, gaps: list[tuple[int, int, int]], t0: int):
    """The control step: ``n_iter`` iterations of two clock reads; gaps over ``gap_ns``
    appended to ``gaps`` as (ns since t0, wall ns, thread CPU ns)."""
    wall = time.perf_counter_ns
    cpu = time.thread_time_ns
    zero = np.zeros(12)

    def step(q: np.ndarray, now_s: float) -> np.ndarray:
        w_prev = wall()
        c_prev = cpu()
        for _ in range(n_iter):
            w = wall()
            c = cpu()
            if w - w_prev > gap_ns:
                gaps.append((w_prev - t0, w - w_prev, c - c_prev))
            w_prev = w
            c_prev = c
        return zero

    return step


def calibrate(busy_ns: int) -> int:
    """Iterations of the step's loop that take ``busy_ns`` of CPU (median of 51 tries)."""
    gaps: list[tuple[int, int, int]] = []
    step = make_step(1000, 1 << 62, gaps, 0)
    q = np.zeros(12)
    per = []
    for _ in range(51):
        c0 = time.thread_time_ns()
        step(q, 0.0)
        per.append((time.thread_time_ns() - c0) / 1000)
    return max(1, int(busy_ns / float(np.median(per))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--cpu", type=int, default=(os.cpu_count() or 1) - 1)
    ap.add_argument("--rt-priority", type=int, default=50)
    ap.add_argument("--busy-us", type=float, default=250.0)
    ap.add_argument("--gap-us", type=float, default=100.0)
    ap.add_argument("--load-other", action="store_true")
    ap.add_argument("--no-lock-memory", action="store_true")
    args = ap.parse_args()

    from vfkit.safety.realtime import RealtimeRunner, SimulatedArms

    locked = "not asked"
    if not args.no_lock_memory:
        from vfkit.ros2.sched import lock_memory

        locked = lock_memory(True)
    load = []
    if args.load_other:
        for c in sorted(set(range(os.cpu_count() or 1)) - {args.cpu}):
            load.append(subprocess.Popen(
                [sys.executable, "-c", f"import os; os.sched_setaffinity(0, {{{c}}})\nwhile True: pass"]
            ))
    try:
        os.sched_setaffinity(0, {args.cpu})
        n_iter = calibrate(int(args.busy_us * 1e3))
        gaps: list[tuple[int, int, int]] = []
        t0 = time.perf_counter_ns()
        arms = SimulatedArms(np.zeros(12))
        arms.send_q_dot(np.zeros(12))  # its finiteness check is compiled: load it first
        runner = RealtimeRunner(
            robot=arms, step=make_step(n_iter, int(args.gap_us * 1e3), gaps, t0),
            rt_priority=args.rt_priority, cpu=args.cpu,
        )
        before = cpu_counters(args.cpu)
        stats = runner.run(duration_s=args.seconds)
        after = cpu_counters(args.cpu)
    finally:
        for p in load:
            p.kill()
            p.wait()
    print(f"machine stalls: {args.seconds:.0f} s on CPU {args.cpu}, {runner.scheduling}; memory lock: {locked}; "
          f"other CPUs {'busy' if load else 'idle'}")
    print(f"  step: {n_iter} iterations of two clock reads, p50 {stats.step_p50_s * 1e6:.0f} us, "
          f"p99 {stats.step_p99_s * 1e6:.0f} us, max {stats.step_max_s * 1e6:.0f} us")
    print(f"  {stats.summary()}")
    for c in stats.late_cycles:
        print(f"    late {c.line()}")
    g = np.array(gaps, dtype=float).reshape(-1, 3)
    print(f"  gaps between clock reads over {args.gap_us:.0f} us: {len(g)}")
    for lo in (100, 250, 500, 1000, 2000):
        sel = g[:, 1] > lo * 1e3 if len(g) else np.zeros(0, bool)
        charged = int(np.sum(g[sel, 2] > 0.9 * g[sel, 1])) if sel.any() else 0
        print(f"    > {lo:5d} us: {int(sel.sum()):4d}  (charged to the thread as CPU time: {charged})")
    if len(g):
        print("  the ten longest (s into the run, wall us, thread CPU us):")
        for t, w, c in sorted(g.tolist(), key=lambda r: -r[1])[:10]:
            print(f"    {t * 1e-9:8.3f}  {w * 1e-3:8.0f}  {c * 1e-3:8.0f}")
    tick = os.sysconf("SC_CLK_TCK")
    diff = {k: after[k] - before.get(k, 0) for k in after}
    print(f"  CPU {args.cpu} over the run: steal {diff.get('steal_ticks', 0) / tick * 1e3:.0f} ms, "
          f"irq {diff.get('irq_ticks', 0) / tick * 1e3:.0f} ms, softirq {diff.get('softirq_ticks', 0) / tick * 1e3:.0f} ms "
          "(tick-sampled)")
    counts = sorted(((v, k) for k, v in diff.items() if ":" in k and v > 0), reverse=True)[:8]
    print("  interrupts / soft interrupts on it: " + ", ".join(f"{k.split(':', 1)[1]} {v}" for v, k in counts))


if __name__ == "__main__":
    main()
