"""Benchmark: wall time of simulated study trials (operator, teleop, feedback, controller,
logging, saving the log) against the simulated time, and the control step inside them.

    python benchmarks/trial.py [--trials 6] [--preset A3] [--cpu 1]

Each trial runs twice in this process: as ``vfkit study`` runs it (the compiled trial,
``vfkit.sim.compiled``: one compiled call per block of steps) and through the Python path
(``run_trial(..., compiled=False)``, the reference the compiled trial is tested against), in
which every ``Controller.step`` call is timed. Printed per trial and as medians: the
real-time factor of both, the simulated step's wall time (trial wall time / steps, log
saving included), the control step's (``Controller.step``, as a user calls it, mean and
median), and their ratio (target: simulated step within 2x the control step).

Print only: speed is measured here, never asserted in a test.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.controller import Controller
from vfkit.presets import get_preset
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import naive_profiles


def _timed_python_trial(spec: TrialSpec) -> tuple[dict[str, Any], float, np.ndarray]:
    """The Python path with every Controller.step call timed: (result, wall s, step times s)."""
    orig = Controller.step
    times: list[float] = []
    clock = time.perf_counter

    def step(self, q, t, targets):  # type: ignore[no-untyped-def]
        t0 = clock()
        r = orig(self, q, t, targets)
        times.append(clock() - t0)
        return r

    Controller.step = step  # type: ignore[method-assign]
    try:
        t0 = clock()
        r = run_trial(spec, compiled=False)
        wall = clock() - t0
    finally:
        Controller.step = orig  # type: ignore[method-assign]
    return r, wall, np.array(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=6, help="number of trials, one per naive profile (default 6)")
    ap.add_argument("--preset", default="A3", help="preset (default A3)")
    ap.add_argument("--cpu", type=int, default=None, help="pin this process to one CPU (default: not pinned)")
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    profiles = naive_profiles()
    preset = get_preset(args.preset)
    warm = TrialSpec(preset=preset, profile=profiles[0], seed=99, timeout_s=0.5)
    run_trial(warm)  # compile / load both paths
    run_trial(warm, compiled=False)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for k in range(args.trials):
            prof = profiles[k % len(profiles)]
            spec = TrialSpec(preset=preset, profile=prof, seed=k, log_path=str(Path(d) / f"trial{k}"))
            t0 = time.perf_counter()
            rc = run_trial(spec)
            wall_c = time.perf_counter() - t0
            steps = rc["meta"]["steps"]
            sim = steps * spec.dt
            rp, wall_p, st = _timed_python_trial(spec)
            assert rp["meta"]["steps"] == steps
            sim_step = wall_c / steps
            row = {
                "rtf_c": sim / wall_c, "rtf_p": sim / wall_p, "sim_step": sim_step, "py_step": wall_p / steps,
                "ctrl_mean": float(st.mean()), "ctrl_median": float(np.median(st)),
            }
            row["ratio"] = sim_step / row["ctrl_mean"]
            rows.append(row)
            print(
                f"  trial {k} ({prof.name}): {sim:5.2f} s simulated | compiled trial {wall_c:5.2f} s wall "
                f"= {row['rtf_c']:5.1f}x real time, {1e6 * sim_step:6.1f} us per simulated step | Python path "
                f"{wall_p:5.2f} s = {row['rtf_p']:4.1f}x, {1e6 * row['py_step']:6.1f} us per step | "
                f"Controller.step {1e6 * row['ctrl_mean']:5.1f} us mean, {1e6 * row['ctrl_median']:5.1f} median "
                f"| simulated / control step {row['ratio']:4.2f}"
            )

    def med(key: str) -> float:
        return float(np.median([r[key] for r in rows]))

    pin = f"pinned to CPU {args.cpu}" if args.cpu is not None else "not pinned"
    print(f"{args.preset}, {args.trials} trials, {pin} (medians):")
    print(f"  real-time factor: compiled trial {med('rtf_c'):.1f}x, Python path {med('rtf_p'):.1f}x "
          f"(ratio {med('rtf_c') / med('rtf_p'):.2f})")
    print(f"  simulated step {1e6 * med('sim_step'):.1f} us (log saving included) vs control step "
          f"{1e6 * med('ctrl_mean'):.1f} us mean / {1e6 * med('ctrl_median'):.1f} us median: "
          f"ratio {med('ratio'):.2f} (target <= 2)")


if __name__ == "__main__":
    main()
