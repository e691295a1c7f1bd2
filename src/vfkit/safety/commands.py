"""`vfkit realtime-check`: the real-time loop on simulated arms with the real clock."""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.cliutil import add_config_workspace, add_force, add_jobs, add_out, add_seed, workspace_from_args
from vfkit.errors import ConfigError
from vfkit.objectives import Pose
from vfkit.quat import Array
from vfkit.safety.guard import GuardConfig, SafetySupervisor
from vfkit.safety.realtime import LoopStats, RealtimeRunner, SimulatedArms


@dataclass
class CircleMasters:
    """A simulated pair of masters: R1 held still, R2's target on a circle about its start
    tooltip (radius m, period s) in the plane normal to R1's shaft; one packet per call."""

    start: tuple[Pose, Pose]
    axis: Array
    radius_m: float = 0.003
    period_s: float = 2.0

    def __post_init__(self) -> None:
        a = fla.unit(self.axis)
        u = np.cross(a, [0.0, 0.0, 1.0])
        if fla.norm(u) < 1e-6:
            u = np.cross(a, [1.0, 0.0, 0.0])
        self._u = fla.unit(u)
        self._v = np.cross(a, self._u)

    def __call__(self, now_s: float) -> list[Pose]:
        ph = 2.0 * math.pi * now_s / self.period_s
        p2 = self.start[1].t + self.radius_m * ((math.cos(ph) - 1.0) * self._u + math.sin(ph) * self._v)
        return [self.start[0], Pose(p2, self.start[1].r)]


@dataclass
class SimulatedLoop:
    runner: RealtimeRunner
    supervisor: SafetySupervisor
    arms: SimulatedArms
    masters: CircleMasters


def simulated_loop(
    *, preset_name: str = "A3", rate_hz: float = 1000.0, config_path: str | None = None,
    spin_us: float = 200.0, rt_priority: int = 0, cpu: int | None = None, workspace: Any = None,
) -> SimulatedLoop:
    """The loop of ``vfkit realtime-check``: workspace, preset controller, supervisor,
    simulated arms (integrating at 1/rate) and the circle masters."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.presets import get_preset, load_presets, make_controller
    from vfkit.workspace import build_workspace

    if config_path:
        presets = load_presets(config_path)
        if preset_name not in presets:
            raise ConfigError("preset", preset_name, f"one of {sorted(presets)}")
        preset = presets[preset_name]
    else:
        preset = get_preset(preset_name)
    ws = workspace or build_workspace()
    ctrl = make_controller(preset, ws)
    states = ctrl.states(ws.q0)
    start = (Pose(states[0].t.copy(), states[0].r.copy()), Pose(states[1].t.copy(), states[1].r.copy()))
    sup = SafetySupervisor(ctrl, start, config=GuardConfig())
    arms = SimulatedArms(ws.q0, dt_s=1.0 / rate_hz)
    masters = CircleMasters(start=start, axis=states[0].l.copy())

    def step(q: Array, now_s: float) -> Array:
        return sup.step(q, now_s, masters(now_s)).q_dot

    runner = RealtimeRunner(
        robot=arms, step=step, rate_hz=rate_hz, spin_ns=int(spin_us * 1e3), rt_priority=rt_priority, cpu=cpu
    )
    return SimulatedLoop(runner, sup, arms, masters)


def warm_up(loop: SimulatedLoop, steps: int = 2000) -> None:
    """Run the loop's controller ``steps`` times off the clock, through a throw-away
    supervisor on a copy of the arms (loads or compiles the numba kernel, sets up daqp's
    workspace, warms the caches); the real arms, supervisor and counts are untouched."""
    ctrl = loop.supervisor.controller
    sup = SafetySupervisor(ctrl, loop.masters.start, config=GuardConfig())
    q = loop.arms.q.copy()
    dt = 1.0 / loop.runner.rate_hz
    for k in range(steps):
        q = q + dt * sup.step(q, k * dt, loop.masters(k * dt)).q_dot
    ctrl.reset()


def format_report(stats: LoopStats, sup: SafetySupervisor) -> str:
    lines = [
        f"realtime-check: {stats.cycles} cycles at {stats.rate_hz:g} Hz in {stats.duration_s:.2f} s "
        f"(stopped by {stats.stopped_by})",
        f"  control step  p50 {stats.step_p50_s * 1e6:8.1f} us   p99 {stats.step_p99_s * 1e6:8.1f} us   "
        f"max {stats.step_max_s * 1e6:8.1f} us",
        f"  wake-up late  p99 {stats.wake_p99_s * 1e6:8.1f} us   max {stats.wake_max_s * 1e6:8.1f} us",
        f"  late steps    {stats.late} ({stats.late_per_10k:.2f} per 10,000; target < 1)   "
        f"skipped releases {stats.skipped}",
        f"    by cause: overrun {stats.late_overrun} (the step needed more CPU time than the period; "
        f"must be 0), preempted {stats.late_preempted} (descheduled during the step), "
        f"wake-up {stats.late_wakeup} (not scheduled in time)",
        f"  safety events {dict(sup.counts) or 'none'}; safe stops {sup.safe_stops}",
    ]
    lines += [f"    {c.line()}" for c in stats.late_cycles]
    return "\n".join(lines)


def _realtime_check(args: argparse.Namespace) -> int:
    spin_us = args.spin_us
    if spin_us is None:
        spin_us = 200.0 if args.rt_priority else 1e6 / args.rate_hz if args.rate_hz > 0 else 200.0
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise ConfigError("--seconds", args.seconds, "a duration > 0 s")
    loop = simulated_loop(
        preset_name=args.preset, rate_hz=args.rate_hz, config_path=args.config, spin_us=spin_us,
        rt_priority=args.rt_priority, cpu=args.cpu, workspace=workspace_from_args(args),
    )
    t0 = time.perf_counter()
    warm_up(loop)
    print(f"warm-up: {time.perf_counter() - t0:.2f} s (compiled kernel loaded, caches warm)", flush=True)
    print(
        f"running {args.seconds:g} s at {args.rate_hz:g} Hz, preset {args.preset}, simulated arms "
        "(Ctrl-C stops the arms and prints the numbers so far)",
        flush=True,
    )
    stats = loop.runner.run(duration_s=args.seconds)
    if loop.runner.scheduling:
        print(f"  scheduling: {loop.runner.scheduling}")
    print(format_report(stats, loop.supervisor))
    return 0


def _stress(args: argparse.Namespace) -> int:
    import json

    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.safety.stress import run_case, run_stress

    if args.replay is not None:
        c = run_case(args.replay, args.case_steps, workspace=workspace_from_args(args))
        c.pop("segments")
        print(json.dumps(c, indent=2))
        return 1 if c["failed"] else 0
    from tqdm import tqdm

    from vfkit.cliutil import check_out

    check_out(args, "stress")
    with tqdm(total=args.steps, desc="stress", unit="step", unit_scale=True) as bar:
        s = run_stress(
            steps=args.steps, jobs=args.jobs, seed=args.seed, out=args.out, progress=bar,
            workspace=workspace_from_args(args),
        )
    print(json.dumps(s, indent=2))
    print(f"wrote {args.out}/summary.json")
    return 1 if s["failing_seeds"] else 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    s = sub.add_parser(
        "stress",
        help="seeded adversarial master streams through guard, controller and simulated arms; "
        "writes DIR/summary.json (crossings, non-finite outputs, relaxed steps, safe stops)",
    )
    s.add_argument("--steps", type=int, default=100_000, help="control steps in all (default 100000)")
    add_jobs(s)
    add_seed(s, "seed of the case seeds")
    # --out is required as for every command that writes results, except with --replay,
    # which prints its one case and writes nothing: one of the two, as argparse checks it
    one = s.add_mutually_exclusive_group(required=True)
    add_out(one, "output directory: summary.json, failing_case_*.json (required unless --replay)",
            required=False)
    one.add_argument(
        "--replay", type=int, default=None, metavar="SEED",
        help="run the one case of this case seed and print it, writing nothing (default: none; "
        "required unless --out)",
    )
    add_force(s, resume=False)
    s.add_argument("--case-steps", type=int, default=5000, help="steps of a replayed case (default 5000)")
    add_config_workspace(s, config=False)
    s.set_defaults(func=_stress)

    p = sub.add_parser(
        "realtime-check",
        help="run the fixed-rate control loop on simulated arms and report step times and late steps",
    )
    p.add_argument("--seconds", type=float, default=60.0, help="how long to run [s] (default 60)")
    p.add_argument("--preset", default="A3", help="fixture preset (default A3)")
    p.add_argument("--rate-hz", type=float, default=1000.0, help="loop rate [Hz] (default 1000)")
    p.add_argument(
        "--spin-us", type=float, default=None,
        help="busy-wait before each release [us] (default: the whole period, a pure busy wait, which "
        "keeps the CPU warm and the deadlines met; 200 with --rt-priority, which refuses a pure spin)",
    )
    add_config_workspace(p)
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority 1..99 (0: off, default)")
    p.add_argument("--cpu", type=int, default=None, help="pin the loop to this CPU (default: not pinned)")
    p.set_defaults(func=_realtime_check)
