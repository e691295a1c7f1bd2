"""Replay a recorded master CSV through a preset (here a synthetic recording: master 2 draws a
10 mm circle in 4 s), as `vfkit simulate --preset A3 --master-csv FILE --out DIR` does.

    python examples/replay_master_csv.py [OUT_DIR]"""

import csv
import math
import sys
import tempfile
from pathlib import Path

from vfkit.sim.commands import simulate

out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp()) / "replay"
out.mkdir(parents=True, exist_ok=True)
path = out / "masters.csv"
cols = ["t"] + [f"m{i}_{k}" for i in (1, 2) for k in ("x", "y", "z", "qw", "qx", "qy", "qz")]
with open(path, "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(cols)
    for k in range(4001):
        t = k * 1e-3
        a = 2 * math.pi * t / 4.0
        m2 = (0.10 + 0.01 * (math.cos(a) - 1.0), 0.01 * math.sin(a), 0.0)  # master frame (m)
        w.writerow([f"{t:.3f}", -0.10, 0.0, 0.0, 1, 0, 0, 0, *m2, 1, 0, 0, 0])
m = simulate(preset_name="A3", master_csv=path, out=out)
print(f"replayed {m['duration_s']:.1f} s: min shaft distance {m['min_shaft_distance_mm']:.2f} mm, "
      f"QP failures {m['qp_failures']}; log {m['log']}")
