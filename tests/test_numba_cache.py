"""vfkit's numba cache is keyed by its compiled sources (vfkit.numba_cache): numba itself only
checks a cached function's own file, so a kernel change under an unchanged caller (the compiled
trial calls the kernel) would load stale machine code that reads the buffers by an old layout."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from vfkit import numba_cache


def _pkg(tmp_path: Path) -> Path:
    root = tmp_path / "pkg"
    root.mkdir()
    (root / "kernel.py").write_text("from numba import njit\n")
    (root / "caller.py").write_text("from numba import njit\n")
    (root / "cli.py").write_text("print('no compiled code')\n")
    return root


def test_the_key_follows_every_compiled_file_and_only_those(tmp_path: Path) -> None:
    root = _pkg(tmp_path)
    k0 = numba_cache.source_key(root)
    os.utime(root / "cli.py", ns=(1, 1))
    assert numba_cache.source_key(root) == k0  # not a numba file
    os.utime(root / "kernel.py", ns=(2, 2))  # a callee edited, its callers untouched
    k1 = numba_cache.source_key(root)
    assert k1 != k0
    (root / "caller.py").write_text("from numba import njit  # edited\n")
    assert numba_cache.source_key(root) not in (k0, k1)


def test_a_module_of_compiled_constants_is_in_the_key(tmp_path: Path) -> None:
    """A file without compiled code whose constants the kernel freezes in (layout.py, daqp_abi.py)
    says so with the marker phrase, and an edit to it changes the key."""
    root = _pkg(tmp_path)
    (root / "layout.py").write_text('"""(numba: compiled constants)"""\nK_ROWS = 13\n')
    k0 = numba_cache.source_key(root)
    os.utime(root / "layout.py", ns=(3, 3))
    assert numba_cache.source_key(root) != k0
    src = Path(numba_cache.__file__).parent
    # vfkit's own such modules carry the marker
    for name in ("layout.py", "daqp_abi.py", "kernel/tables.py", "kernel/slots.py", "kernel/codes.py"):
        assert numba_cache.MARKER in (src / name).read_bytes(), name


def test_numba_caches_in_the_keyed_directory_and_children_share_it(tmp_path: Path) -> None:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "base"))
    code = "import os, vfkit; from numba.core import config; print(os.environ['NUMBA_CACHE_DIR'], config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    env_dir, numba_dir = out.stdout.split()
    assert env_dir == numba_dir
    assert Path(env_dir).parent == tmp_path / "base"
    assert Path(env_dir).name == f"vfkit-{numba_cache.source_key()}"
    # a child started with the parent's environment keeps the same directory (not nested)
    env2 = dict(os.environ, NUMBA_CACHE_DIR=env_dir)
    out2 = subprocess.run([sys.executable, "-c", code], env=env2, capture_output=True, text=True, check=True)
    assert out2.stdout.split() == [env_dir, env_dir]


def test_a_warm_start_loads_the_step_without_compiling_the_generated_dispatch() -> None:
    """The row-type dispatch is generated at import (``vfkit.kernel.dispatch``, not cached
    itself); the step that calls it is, so a process after the first loads the step from the
    cache and compiles neither the dispatch nor the rows."""
    code = (
        "from vfkit import kernel; from vfkit.objectives import Pose; from vfkit.presets import get_preset, "
        "make_controller; from vfkit.workspace import build_workspace\n"
        "ws = build_workspace(); c = make_controller(get_preset('A3'), ws); st = c.states(ws.q0)\n"
        "assert c.step(ws.q0, 0.0, [Pose(s.t, s.r) for s in st]).ok\n"
        "entry = kernel.step_solve_entry2 if kernel.daqp_c_ready() else kernel.step_entry\n"
        "print(sum(entry.stats.cache_hits.values()), len(kernel.dispatch.row_geometry.signatures),"
        " len(kernel.constraint_rows.signatures))\n"
    )
    env = dict(os.environ)
    for _ in range(2):  # the first may compile (a cold cache), the second must not
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=1800)
        assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["1", "0", "0"], out.stdout
