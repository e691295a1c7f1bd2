"""The same bits whatever kernels the CPU gets: OpenBLAS picks its kernels by CPU (an EPYC
and a Haswell take the AVX2 ones, older machines SSE ones; ``OPENBLAS_CORETYPE`` forces a
choice) and numpy its SIMD loops (``NPY_DISABLE_CPU_FEATURES``). vfkit's step path uses
neither (``vfkit.fixedla``), so the workspace's start pose, 2,000-step closed loops of every
preset (compiled backend) and a reference-backend loop are identical under each choice, and
a study's trials.csv under each OpenBLAS core type. Controls in the probe show that each choice really changes what BLAS
and numpy compute (else the test is skipped: e.g. a CPU on which the core types do not
exist)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = Path(__file__).with_name("determinism_probe.py")
ENVS = {
    "Haswell": {"OPENBLAS_CORETYPE": "Haswell"},
    "Zen": {"OPENBLAS_CORETYPE": "Zen"},
    "Prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "numpy-baseline-simd": {"NPY_DISABLE_CPU_FEATURES": "X86_V3"},
}


def _run_all(envs: dict[str, dict[str, str]], args: list[str], tmp_path: Path) -> dict[str, dict[str, str]]:
    """The probe under each environment, two at a time (a 2-core machine)."""
    out: dict[str, dict[str, str]] = {}
    names = list(envs)
    for i in range(0, len(names), 2):
        procs = {}
        for name in names[i : i + 2]:
            env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES")}
            env.update(envs[name])
            # the study under the three OpenBLAS core types; numpy's SIMD level with the loops only
            extra = ["--study", str(tmp_path / name)] if "--study" in args and "OPENBLAS_CORETYPE" in envs[name] else []
            cmd = [sys.executable, str(PROBE), *[a for a in args if a != "--study"], *extra]
            procs[name] = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name, p in procs.items():
            so, se = p.communicate(timeout=600)
            assert p.returncode == 0, f"{name}: {se[-2000:]}"
            out[name] = json.loads(so.strip().splitlines()[-1])
    return out


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="OpenBLAS core types named here are x86's")
def test_same_bits_under_every_blas_kernel_and_numpy_simd_level(tmp_path):
    res = _run_all(ENVS, ["--steps", "2000", "--study"], tmp_path)
    base = res["Haswell"]
    if res["Prescott"]["control.blas"] == base["control.blas"]:
        pytest.skip("OPENBLAS_CORETYPE did not change OpenBLAS's results here: nothing to compare")
    # (numpy's control differs only where the CPU has X86_V3 (AVX2) loops to disable)
    keys = [k for k in base if not k.startswith("control.")]
    assert {"workspace", "compiled.A3", "reference.A3", "study.trials_csv"} <= set(keys)
    for name, r in res.items():
        diff = {k: (base[k], r[k]) for k in keys if k in r and r[k] != base[k]}
        assert not diff, f"{name} differs from Haswell: {diff}"
    # the trials.csv files themselves, byte for byte
    csv = {name: (tmp_path / name / "trials.csv").read_bytes() for name in res if "study.trials_csv" in res[name]}
    assert len(csv) == 3
    assert len(set(csv.values())) == 1
    assert csv["Haswell"].count(b"\n") == 4  # header + A1, A2, A3 of the one operator
