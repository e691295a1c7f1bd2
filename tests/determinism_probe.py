"""Fingerprints of vfkit's numbers, printed as JSON: run by tests/test_determinism.py in
child processes under different CPU-kernel choices (OPENBLAS_CORETYPE, numpy's
NPY_DISABLE_CPU_FEATURES), which must all print the same. Not a test module itself.

Usage: python tests/determinism_probe.py [--steps N] [--study DIR]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import warnings

import numpy as np


def _h(*arrays: np.ndarray) -> str:
    m = hashlib.sha256()
    for a in arrays:
        m.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return m.hexdigest()[:16]


def closed_loop(preset: str, ws, steps: int, backend: str) -> str:
    """``steps`` 1 ms steps of ``preset`` tracking targets that sweep both tooltips through
    a few mm (so the fixtures' rows become active), from the workspace's start pose."""
    from vfkit.objectives import Pose
    from vfkit.presets import get_preset, make_controller

    ctrl = make_controller(get_preset(preset), ws, backend=backend)
    q = ws.q0.copy()
    s0 = ctrl.states(q)
    qs = np.empty((steps, q.size))
    for k in range(steps):
        t = k * 1e-3
        tg = [
            Pose(s.t + 0.012 * np.array([math.sin(3.0 * t + i), math.cos(2.0 * t) - 1.0, 0.3 * math.sin(t)]), s.r)
            for i, s in enumerate(s0)
        ]
        q = q + 1e-3 * ctrl.step(q, t, tg).q_dot
        qs[k] = q
    return _h(qs)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--reference-steps", type=int, default=300)
    ap.add_argument("--study", default=None, help="also run a 1-operator, 1-trial study into this folder")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    from vfkit.workspace import build_workspace

    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(64, 64)), rng.normal(size=(64, 64))
    x = rng.uniform(-3.0, 3.0, 4096)
    # controls: numbers that do depend on the kernel choice (so a run whose variants all
    # agree has really run under different kernels); vfkit must not use them
    ctl = {"control.blas": _h(A @ B, A[0] @ B[:, 0]), "control.numpy_simd": _h(np.tanh(x))}
    ws = build_workspace()
    out: dict[str, str] = {**ctl, "workspace": _h(ws.q0, *ws.entry_points, *ws.shaft_directions)}
    for name in ("A1", "A2", "A3", "B1", "B2"):
        out[f"compiled.{name}"] = closed_loop(name, ws, args.steps, "compiled")
    out["reference.A3"] = closed_loop("A3", ws, args.reference_steps, "reference")
    if args.study:
        from pathlib import Path

        from vfkit.experiments.study import run_study

        run_study(args.study, operators=1, trials=1, seed=4, jobs=1, figures=False)
        out["study.trials_csv"] = hashlib.sha256((Path(args.study) / "trials.csv").read_bytes()).hexdigest()[:16]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
