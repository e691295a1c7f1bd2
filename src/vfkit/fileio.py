"""Atomic file writes: a run that fails half-way never leaves a half-written file.

Each writer writes to a temporary file in the target's directory and renames it over the
target (``os.replace`` is atomic on POSIX), so a reader sees the old file or the new one.
``save_npz`` writes an .npz that ``np.load`` reads, stored without compression by default:
a trial log's float64 series deflate by only ~10% (5.9 -> 5.3 MB) at 14x the write time;
``deflate=NAMES`` compresses only the arrays that pay for it (a trial log's ``t``, ``status``
and ``active``: 110 kB -> 34 kB, 0.2 kB in a few ms; measured in docs/index.md, "Trial logs").

The readers of a user's files (``read_npz``, ``read_json``, ``read_toml``) turn a damaged
file into one error naming the file and what is wrong (``InputFormatError``, ``ConfigError``).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import zipfile
from collections.abc import Collection, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError, InputFormatError, TomlSyntaxError


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path next to ``path``; renamed over it when the block ends normally."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a written file gets the usual mode
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def save_figure(fig: Any, path: str | Path, **kwargs: Any) -> None:
    """``fig.savefig(path, **kwargs)`` written atomically (a temporary file renamed over
    ``path``); a failed write (a full disk) is an ``OSError`` naming ``path`` (one line from
    the CLI) and leaves no partial figure."""
    p = Path(path)
    kwargs.setdefault("format", p.suffix.lstrip(".") or "png")
    try:
        with atomic_path(p) as tmp:
            fig.savefig(tmp, **kwargs)
    except OSError as exc:
        if exc.filename is not None and str(exc.filename) == str(p):
            raise
        raise OSError(exc.errno, exc.strerror or str(exc), str(p)) from None


def json_safe(o: Any) -> Any:
    """``o`` with every NaN or infinity replaced by null (standard JSON has neither); in a
    mapping, ``KEY_note`` beside it says what the value was."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, np.floating | np.integer):
        return json_safe(o.item())
    if isinstance(o, np.ndarray):
        return json_safe(o.tolist())
    if isinstance(o, dict):
        out: dict[Any, Any] = {}
        for k, v in o.items():
            if isinstance(v, float | np.floating) and not math.isfinite(float(v)):
                out[k] = None
                out[f"{k}_note"] = f"{float(v)} (not a number: undefined or never reached in this run)"
            else:
                out[k] = json_safe(v)
        return out
    if isinstance(o, list | tuple):
        return [json_safe(v) for v in o]
    return o


def write_json(path: str | Path, data: Any, **kwargs: Any) -> None:
    """Standard JSON (NaN/inf as null, see ``json_safe``), written atomically."""
    kwargs.setdefault("allow_nan", False)
    write_text(path, json.dumps(json_safe(data), **kwargs))


def save_npz(
    path: str | Path, arrays: Mapping[str, Any], *, level: int = 0, deflate: Collection[str] = ()
) -> None:
    """Arrays to an .npz that ``np.load`` reads, written atomically; ``level`` 1-9 deflates
    every array, ``deflate`` names the only arrays to deflate (at ``level``, default 1)."""
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w") as zf:
            for name, value in arrays.items():
                a = np.asanyarray(value)
                packed = name in deflate or (level > 0 and not deflate)
                # ZipFile.open(name, "w") takes the member's method from these two attributes
                zf.compression = zipfile.ZIP_DEFLATED if packed else zipfile.ZIP_STORED
                zf.compresslevel = (level or 1) if packed else None
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, a, allow_pickle=False)


def read_toml(path: str | Path, what: str = "a readable file") -> dict[str, Any]:
    """A TOML file's tables; a missing, unreadable, non-UTF-8 or invalid file is a
    ``ConfigError`` naming the file and why (``what`` says what the file should be)."""
    import tomllib

    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        import re

        # tomllib ends its message with "(at line L, column C)" (3.11; lineno from 3.14)
        m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", str(exc))
        line = int(getattr(exc, "lineno", 0) or (m.group(1) if m else 0))
        reason = str(exc)[: m.start()] if m else str(exc)
        if m:
            reason += f" (column {m.group(2)})"
        raise TomlSyntaxError(str(p), line, reason) from None
    except (RecursionError, MemoryError):
        raise ConfigError(str(p), "<file>", f"TOML nested at most {MAX_NESTING} deep (it nests deeper "
                          "than can be read)") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(str(p), "<file>", f"UTF-8 text (byte {exc.start} is not)") from None
    except OSError as exc:
        raise ConfigError(str(p), "<file>", f"{what} ({exc.strerror})") from None
    depth = nesting_depth(data)
    if depth > MAX_NESTING:
        raise ConfigError(str(p), "<file>", f"TOML nested at most {MAX_NESTING} deep (it nests {depth}+)")
    return data


#: the deepest nesting of arrays and tables a TOML or JSON file of vfkit's may have (a preset
#: nests 4 deep, a trial's meta 5)
MAX_NESTING = 64


def nesting_depth(obj: Any, limit: int = MAX_NESTING) -> int:
    """How deep lists and dicts nest in ``obj`` (a scalar: 0), counted without recursion and
    only up to ``limit + 1``."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(obj, 0)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict):
            o = list(o.values())
        elif not isinstance(o, list):
            continue
        deepest = max(deepest, d + 1)
        if deepest > limit:
            return deepest
        stack.extend((v, d + 1) for v in o if isinstance(v, dict | list))
    return deepest


def loads_bounded(text: str | bytes, *, what: str) -> Any:
    """``json.loads`` of a request body or file; deeper than ``MAX_NESTING``, or not JSON, is
    a ``ConfigError`` naming ``what``."""
    try:
        data = json.loads(text)
    except (RecursionError, MemoryError):
        raise ConfigError(what, "<json>", f"JSON nested at most {MAX_NESTING} deep") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(what, "<json>", f"valid JSON ({exc})") from None
    if nesting_depth(data) > MAX_NESTING:
        raise ConfigError(what, "<json>", f"JSON nested at most {MAX_NESTING} deep")
    return data


# ---------------------------------------------------------------------------------------
# reading a user's files: a damaged file is one error naming it and what is wrong
# ---------------------------------------------------------------------------------------
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a zip's first entry, or an empty zip
_NPZ_IS = "an .npz (a zip archive of .npy arrays, as vfkit study and simulate write)"


def _looks_like(head: bytes) -> str:
    """A few words on what a file's first bytes are, for an error message."""
    if head.startswith(b"\x93NUMPY"):
        return "a single .npy array"
    if head.startswith((b"\x1f\x8b", b"BZh", b"\xfd7zXZ", b"\x28\xb5\x2f\xfd")):
        return "a compressed file (gzip, bzip2, xz or zstd)"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = ""
    if not text or any(ord(c) < 32 and c not in "\t\n\r" for c in text):
        return f"binary data starting {head[:8]!r}"
    first = text.strip().splitlines()[0][:40] if text.strip() else ""
    return f"text starting {first!r}" if first else "blank text"


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of an .npz file, read now (no pickled objects). An unreadable, empty,
    truncated or otherwise damaged file, or one that is no .npz, is an ``InputFormatError``
    naming the file and what is wrong (never a zipfile or numpy traceback)."""
    import zlib

    p = Path(path)

    def bad(reason: str) -> InputFormatError:
        return InputFormatError(str(p), 0, reason)

    try:
        with p.open("rb") as fh:
            head = fh.read(64)
            size = os.fstat(fh.fileno()).st_size
    except OSError as exc:
        raise bad(f"cannot be read ({exc.strerror})") from None
    if size == 0:
        raise bad(f"the file is empty (0 bytes); {_NPZ_IS} is needed")
    if not head.startswith(_ZIP_MAGIC):
        raise bad(f"not a readable .npz file: it holds {_looks_like(head)}; {_NPZ_IS} is needed")
    if not zipfile.is_zipfile(p):
        raise bad(
            f"truncated or damaged: the zip archive's directory (at its end) is missing, {size} bytes "
            "(a write or copy cut short?)"
        )
    def what(exc: BaseException) -> str:
        name = type(exc).__name__
        return f"{type(exc).__module__}.{name}: {exc}" if name == "error" else f"{name}: {exc}"

    damaged = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError,
               RuntimeError, KeyError, MemoryError)
    out: dict[str, np.ndarray] = {}
    try:
        z = np.load(p, allow_pickle=False)
    except damaged as exc:
        raise bad(f"damaged .npz ({what(exc)})") from None
    with z:
        for name in z.files:
            try:
                out[name] = z[name]
            except ValueError as exc:
                if "allow_pickle" in str(exc):
                    reason = f"array '{name}' holds Python objects (pickled), which vfkit does not load"
                    raise bad(reason) from None
                raise bad(f"array '{name}' is damaged or not a .npy array ({exc})") from None
            except damaged as exc:
                raise bad(f"array '{name}' is damaged ({what(exc)})") from None
    return out


def numeric(a: np.ndarray, name: str, path: str | Path) -> np.ndarray:
    """An array read from a file as float64; one of strings, objects or other non-numbers
    is an ``InputFormatError`` naming the file and the array."""
    if a.dtype.kind not in "biuf":
        raise InputFormatError(str(path), 0, f"array '{name}' holds {a.dtype} values, not numbers")
    return np.asarray(a, dtype=float)


def read_json(path: str | Path) -> Any:
    """A JSON file's content; an unreadable, non-UTF-8 or invalid file is an
    ``InputFormatError`` naming the file (and the line of a syntax error)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputFormatError(str(p), 0, f"cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        reason = f"not UTF-8 text (byte {exc.start} is not): not a JSON file"
        raise InputFormatError(str(p), 0, reason) from None
    if not text.strip():
        raise InputFormatError(str(p), 0, "the file is empty: JSON is needed")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        reason = f"not valid JSON ({exc.msg}, column {exc.colno})"
        raise InputFormatError(str(p), exc.lineno, reason) from None
    except (RecursionError, MemoryError):
        raise InputFormatError(str(p), 0, f"JSON nested at most {MAX_NESTING} deep is needed (it nests "
                               "deeper than can be read)") from None
    depth = nesting_depth(data)
    if depth > MAX_NESTING:
        raise InputFormatError(str(p), 0, f"JSON nested at most {MAX_NESTING} deep is needed (it nests "
                               f"{depth}+)")
    return data
