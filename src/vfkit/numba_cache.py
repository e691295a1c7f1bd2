"""Where vfkit's compiled (numba) code is cached, keyed by vfkit's own sources.

numba caches each ``cache=True`` function on disk and reuses it while that function's own
source file is unchanged; it does not look at the files of the functions it calls. vfkit's
compiled paths call across files (the kernel calls ``vfkit.chain`` and the row types of
``vfkit.rowtypes``, the compiled trial calls the kernel), so after an edit or an upgrade that
changes a callee but not its caller, numba would load the caller's stale machine code, which
may read the kernel's buffers by an old layout: wrong numbers, without an error.

So the cache is one directory per state of vfkit's compiled sources: ``<base>/vfkit-<key>``,
the key a hash of every ``.py`` file of the package that defines compiled code or holds
constants compiled code reads (``MARKER``), by relative path, size and modification time. The
base is ``NUMBA_CACHE_DIR`` when set, else ``VFKIT_CACHE_DIR``, else
``$XDG_CACHE_HOME/vfkit/numba`` (``~/.cache/vfkit/numba``). Directories of earlier states
are removed when more than ``KEEP`` are there and they are older than a day. This module
runs when ``vfkit`` is imported, before any compiled function is defined.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
from pathlib import Path

#: cache directories of earlier source states kept (newest first)
KEEP = 4
#: a module without compiled code whose constants compiled code reads (frozen in at compile
#: time: ``vfkit.layout``, ``vfkit.daqp_abi``) says so with this phrase and is hashed too
MARKER = b"numba: compiled constants"


def source_key(root: Path | None = None) -> str:
    """A hash of the package's compiled sources: relative path, size and modification time
    of each .py file that defines compiled code (``njit``, ``cfunc``) or is marked as holding
    its constants (``MARKER``); the others cannot change it."""
    root = root or Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        try:
            st = p.stat()
            text = p.read_bytes()
            if b"njit" not in text and b"cfunc" not in text and MARKER not in text:
                continue
        except OSError:  # pragma: no cover - a file removed while we list
            continue
        h.update(f"{p.relative_to(root)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def cache_base() -> Path:
    env = os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("VFKIT_CACHE_DIR")
    if env:
        p = Path(env)
        return p.parent if p.name.startswith("vfkit-") else p  # a parent process's choice
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "vfkit" / "numba"


def _prune(base: Path, current: Path) -> None:
    try:
        old = sorted((d for d in base.glob("vfkit-*") if d.is_dir() and d != current),
                     key=lambda d: d.stat().st_mtime, reverse=True)
    except OSError:
        return
    day = time.time() - 86400
    for d in old[KEEP - 1:]:
        try:
            if d.stat().st_mtime < day:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


def configure() -> Path:
    """Point numba's cache at this source state's directory (also for numba already imported)."""
    base = cache_base()
    d = base / f"vfkit-{source_key()}"
    try:
        d.mkdir(parents=True, exist_ok=True)
        os.utime(d)
    except OSError:  # a read-only home: numba then caches where it can (or not at all)
        return d
    _prune(base, d)
    if "numba" in sys.modules:
        from numba.core import config

        config.CACHE_DIR = str(d)  # type: ignore[attr-defined]
    # children (pool workers, subprocesses) get the same directory
    os.environ["NUMBA_CACHE_DIR"] = str(d)
    return d
