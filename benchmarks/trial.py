"""Benchmark: wall time of simulated study trials (controller, operator, teleop, feedback,
logging, saving the log) against the simulated time.

    python benchmarks/trial.py [--trials 6] [--preset A3]

Prints each trial's simulated and wall seconds and the real-time factor, then the median.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from vfkit.fixtures import get_preset
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import naive_profiles


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=6, help="number of trials, one per naive profile (default 6)")
    ap.add_argument("--preset", default="A3", help="preset (default A3)")
    args = ap.parse_args()
    profiles = naive_profiles()
    preset = get_preset(args.preset)
    run_trial(TrialSpec(preset=preset, profile=profiles[0], seed=99, timeout_s=0.5))  # warm-up
    rtf = []
    with tempfile.TemporaryDirectory() as d:
        for k in range(args.trials):
            spec = TrialSpec(preset=preset, profile=profiles[k % len(profiles)], seed=k,
                             log_path=str(Path(d) / f"trial{k}"))
            t0 = time.perf_counter()
            r = run_trial(spec)
            wall = time.perf_counter() - t0
            sim = r["meta"]["steps"] * spec.dt
            rtf.append(sim / wall)
            print(f"  trial {k} ({profiles[k % len(profiles)].name}): {sim:5.2f} s simulated in {wall:5.2f} s "
                  f"wall (log saved) = {sim / wall:5.1f}x real time")
    print(f"{args.preset}: median real-time factor {np.median(rtf):.1f}x over {args.trials} trials (target >= 15)")


if __name__ == "__main__":
    main()
