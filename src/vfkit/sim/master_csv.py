"""Recorded master trajectories (CSV) and their replay through the teleoperation loop.

Columns: t, m1_x, m1_y, m1_z, m1_qw, m1_qx, m1_qy, m1_qz, the same for m2_, and optional
m1_clutch, m2_clutch (0/1). Positions in metres in the master (camera) frame, time in
seconds, quaternions (w, x, y, z). A malformed file is refused with
``InputFormatError(path, line, reason)``: not UTF-8 text (a binary or damaged file), missing
column, empty or non-numeric value, NaN/inf, time not increasing, non-unit quaternion
(|norm - 1| > 1e-3), clutch not 0/1, a line longer than ``MAX_LINE`` bytes, a file larger
than ``MAX_BYTES`` or with more than ``MAX_ROWS`` rows (about 33 min at 1 kHz: split a longer
recording). The file is read line by line into arrays (~140 bytes a row), never whole.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vfkit import fixedla as fla
from vfkit.errors import InputFormatError
from vfkit.quat import Array

REQUIRED = ("t",) + tuple(f"m{i}_{c}" for i in (1, 2) for c in ("x", "y", "z", "qw", "qx", "qy", "qz"))
OPTIONAL = ("m1_clutch", "m2_clutch")
QUAT_TOL = 1e-3
#: the most data rows a master CSV may have (2 million: 33 min at 1 kHz)
MAX_ROWS = 2_000_000
#: the largest master CSV read (bytes; 2 million rows of 17 numbers take about 300 MB)
MAX_BYTES = 512 * 2**20
#: the longest line (bytes; a row of 17 numbers takes at most ~500)
MAX_LINE = 64 * 1024
#: rows are parsed into blocks of this many
_BLOCK = 1 << 16


@dataclass(frozen=True)
class MasterRecording:
    t: Array  # N
    position: Array  # 2 x N x 3
    orientation: Array  # 2 x N x 4
    clutch: np.ndarray  # 2 x N bool

    def sample(self, time_s: float) -> tuple[list[Array], list[Array], list[bool], list[Array]] | None:
        """Positions, orientations, clutch and velocities at time_s (None after the end)."""
        t = self.t
        if time_s > t[-1] + 1e-12:
            return None
        k = int(np.searchsorted(t, time_s, side="right") - 1)
        k = min(max(k, 0), len(t) - 2) if len(t) > 1 else 0
        if len(t) == 1:
            a = 0.0
            k1 = 0
        else:
            k1 = k + 1
            a = float(np.clip((time_s - t[k]) / (t[k1] - t[k]), 0.0, 1.0))
        pos, ori, cl, vel = [], [], [], []
        for i in range(2):
            p0, p1 = self.position[i, k], self.position[i, k1]
            pos.append(p0 + a * (p1 - p0))
            q0, q1 = self.orientation[i, k], self.orientation[i, k1]
            if fla.dot(q0, q1) < 0:
                q1 = -q1
            q = q0 + a * (q1 - q0)
            ori.append(q / fla.norm(q))
            cl.append(bool(self.clutch[i, k if a < 0.5 else k1]))
            vel.append((p1 - p0) / (t[k1] - t[k]) if k1 != k else np.zeros(3))
        return pos, ori, cl, vel


def read_text(path: str | Path) -> str:
    """The file as text (UTF-8, an Excel byte-order mark allowed); a binary or damaged file
    is refused, naming the line of its first bad byte."""
    p = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise InputFormatError(p, 0, f"cannot read the file ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputFormatError(
            p, line, f"byte {exc.start} (0x{raw[exc.start]:02x}) is not UTF-8 text: a CSV file of numbers "
            "is needed",
        ) from None
    if "\0" in text:
        line = text[: text.index("\0")].count("\n") + 1
        raise InputFormatError(p, line, "a NUL byte: binary data, not a CSV file of numbers")
    return text


def csv_rows(reader: Iterator[list[str]], p: str) -> Iterator[list[str]]:
    """The CSV reader's rows; a row it cannot parse is refused with its line."""
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise InputFormatError(p, getattr(reader, "line_num", 0), f"not a CSV row ({exc})") from None
        yield row


def text_lines(path: str | Path, *, max_bytes: int | None = None, max_line: int | None = None
               ) -> Iterator[str]:
    """The file's lines as text, read one at a time (UTF-8, an Excel byte-order mark
    allowed); a file larger than ``max_bytes`` (default ``MAX_BYTES``), a line longer than
    ``max_line`` (``MAX_LINE``), a byte that is not UTF-8 or a NUL is refused with its line."""
    p = str(path)
    max_bytes = MAX_BYTES if max_bytes is None else max_bytes
    max_line = MAX_LINE if max_line is None else max_line
    try:
        fh = open(path, "rb")  # noqa: SIM115 - closed below, the generator may stop early
    except OSError as exc:
        raise InputFormatError(p, 0, f"cannot read the file ({exc.strerror})") from None
    with fh:
        import os

        size = os.fstat(fh.fileno()).st_size
        if size > max_bytes:
            raise InputFormatError(
                p, 0, f"the file has {size} bytes; at most {max_bytes} ({max_bytes >> 20} MiB, about "
                f"{MAX_ROWS} rows) are read: split the recording into shorter files")
        line_no = 0
        while True:
            try:
                raw = fh.readline(max_line + 1)
            except OSError as exc:
                raise InputFormatError(p, line_no + 1, f"cannot read the file ({exc.strerror})") from None
            if not raw:
                return
            line_no += 1
            if len(raw) > max_line:
                raise InputFormatError(p, line_no, f"not a CSV row (the line is longer than {max_line} "
                                       "bytes; a row of 17 numbers takes at most ~500)")
            if line_no == 1 and raw.startswith(b"\xef\xbb\xbf"):
                raw = raw[3:]
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise InputFormatError(
                    p, line_no, f"byte {exc.start} of the line (0x{raw[exc.start]:02x}) is not UTF-8 text: "
                    "a CSV file of numbers is needed") from None
            if "\0" in text:
                raise InputFormatError(p, line_no, "a NUL byte: binary data, not a CSV file of numbers")
            yield text


def _count_lines(path: str | Path) -> int | None:
    """The file's lines (newlines, and a last line without one), counted in 1 MiB blocks up
    to ``MAX_BYTES`` (a larger file is refused by ``text_lines``); None if unreadable."""
    n, last = 0, b"\n"
    try:
        with open(path, "rb") as fh:
            while block := fh.read(1 << 20):
                n += block.count(b"\n")
                last = block[-1:]
                if fh.tell() > MAX_BYTES:
                    return None
    except OSError:
        return None
    return n + (last != b"\n")


def csv_number(cell: str, column: str, p: str, line_no: int) -> float:
    """A CSV cell as a finite float; else an ``InputFormatError`` naming the file ``p``, the
    line and the column (the calibration files are read with it too)."""
    s = cell.strip()
    try:
        v = float(s)
    except ValueError:
        raise InputFormatError(p, line_no, f"column '{column}' = {s!r} is not a number") from None
    if not np.isfinite(v):
        raise InputFormatError(p, line_no, f"column '{column}' = {s!r} is not finite (NaN or inf)")
    return v


def _row_values(row: list[str], idx: dict[str, int], p: str, line_no: int) -> list[float]:
    vals = []
    for c in REQUIRED + OPTIONAL:
        if c not in idx:
            vals.append(0.0)
            continue
        s = row[idx[c]].strip()
        v = csv_number(s, c, p, line_no)
        if c in OPTIONAL and v not in (0.0, 1.0):
            raise InputFormatError(p, line_no, f"column '{c}' = {s!r} must be 0 or 1")
        vals.append(v)
    for i, base in ((1, 4), (2, 11)):
        qn = fla.norm(vals[base : base + 4])
        if abs(qn - 1.0) > QUAT_TOL:
            raise InputFormatError(
                p, line_no, f"m{i} quaternion has norm {qn:.6g}, must be a unit quaternion (+-{QUAT_TOL})",
            )
    return vals


def read_master_csv(path: str | Path, *, max_rows: int | None = None) -> MasterRecording:
    """A master recording, read line by line (see the module docstring for what is refused);
    at most ``max_rows`` (default ``MAX_ROWS``) data rows."""
    p = str(path)
    max_rows = MAX_ROWS if max_rows is None else max_rows
    lines = _count_lines(path)
    if lines is not None and lines > max_rows + 1:  # refused at once, not after parsing max_rows
        raise InputFormatError(p, 0, f"{lines} lines: more than {max_rows} data rows (about "
                               f"{max_rows / 6e4:.0f} min at 1 kHz) and a header: split the recording")
    reader = csv.reader(text_lines(path))
    rows = csv_rows(reader, p)
    try:
        header = next(rows)
    except StopIteration:
        raise InputFormatError(p, 1, "empty file: a header row is required") from None
    header = [h.strip() for h in header]
    for col in REQUIRED:
        if col not in header:
            raise InputFormatError(p, 1, f"missing column '{col}' (required: {', '.join(REQUIRED)})")
    idx = {c: header.index(c) for c in REQUIRED + OPTIONAL if c in header}
    width = len(REQUIRED) + len(OPTIONAL)
    blocks: list[np.ndarray] = []
    block = np.empty((_BLOCK, width))
    k = n = 0
    prev_t = -np.inf
    for row in rows:
        line_no = reader.line_num
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise InputFormatError(p, line_no, f"{len(row)} fields, the header has {len(header)}")
        if n >= max_rows:
            raise InputFormatError(p, line_no, f"more than {max_rows} data rows (about "
                                   f"{max_rows / 6e4:.0f} min at 1 kHz): split the recording")
        vals = _row_values(row, idx, p, line_no)
        if vals[0] <= prev_t:
            raise InputFormatError(p, line_no,
                                   f"time t = {vals[0]!r} does not increase (previous {prev_t!r})")
        prev_t = vals[0]
        block[k] = vals
        k += 1
        n += 1
        if k == _BLOCK:
            blocks.append(block)
            block, k = np.empty((_BLOCK, width)), 0
    if n == 0:
        raise InputFormatError(p, 2, "no data rows")
    blocks.append(block[:k])
    a = np.concatenate(blocks) if len(blocks) > 1 else blocks[0]
    del blocks, block
    pos = np.stack([a[:, 1:4], a[:, 8:11]])
    ori = np.stack([a[:, 4:8], a[:, 11:15]])
    ori = ori / np.sqrt((ori * ori).sum(axis=2, keepdims=True))
    clutch = np.stack([a[:, 15] > 0.5, a[:, 16] > 0.5])
    return MasterRecording(a[:, 0] - a[0, 0], pos, ori, clutch)
