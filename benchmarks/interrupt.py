"""Benchmark: how fast `vfkit study --jobs 2` stops on Ctrl-C (SIGINT to its process group,
as a terminal sends it), after a few trials have finished.

    python benchmarks/interrupt.py [--after 10]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--after", type=int, default=10, help="finished trials before the Ctrl-C (default 10)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "study"
        p = subprocess.Popen(
            [sys.executable, "-m", "vfkit.cli", "study", "--operators", "6", "--trials", "5", "--jobs", "2",
             "--out", str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        while len(list((out / "logs").glob("*.result.json")) if (out / "logs").is_dir() else []) < args.after:
            if p.poll() is not None:
                raise SystemExit("the study ended before the interrupt")
            time.sleep(0.02)
        t0 = time.perf_counter()
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate()
        took = time.perf_counter() - t0
    print(f"stopped {took:.2f} s after Ctrl-C, exit code {p.returncode}: {err.strip().splitlines()[-1]}")


if __name__ == "__main__":
    main()
