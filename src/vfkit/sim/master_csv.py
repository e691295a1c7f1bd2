"""Recorded master trajectories (CSV) and their replay through the teleoperation loop.

Columns: t, m1_x, m1_y, m1_z, m1_qw, m1_qx, m1_qy, m1_qz, the same for m2_, and optional
m1_clutch, m2_clutch (0/1). Positions in metres in the master (camera) frame, time in
seconds, quaternions (w, x, y, z). A malformed file is refused with
``InputFormatError(path, line, reason)``: not UTF-8 text (a binary or damaged file), missing
column, empty or non-numeric value, NaN/inf, time not increasing, non-unit quaternion
(|norm - 1| > 1e-3), clutch not 0/1.
"""

from __future__ import annotations

import csv
import io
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


def read_master_csv(path: str | Path) -> MasterRecording:
    p = str(path)
    fh = io.StringIO(read_text(path), newline="")
    with fh:
        reader = csv_rows(csv.reader(fh), p)
        try:
            header = next(reader)
        except StopIteration:
            raise InputFormatError(p, 1, "empty file: a header row is required") from None
        header = [h.strip() for h in header]
        for col in REQUIRED:
            if col not in header:
                raise InputFormatError(p, 1, f"missing column '{col}' (required: {', '.join(REQUIRED)})")
        idx = {c: header.index(c) for c in REQUIRED + OPTIONAL if c in header}
        rows: list[list[float]] = []
        prev_t = -np.inf
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) < len(header):
                raise InputFormatError(p, line_no, f"{len(row)} fields, the header has {len(header)}")
            vals = []
            for c in REQUIRED + OPTIONAL:
                if c not in idx:
                    vals.append(0.0)
                    continue
                s = row[idx[c]].strip()
                try:
                    v = float(s)
                except ValueError:
                    raise InputFormatError(p, line_no, f"column '{c}' = {s!r} is not a number") from None
                if not np.isfinite(v):
                    raise InputFormatError(p, line_no, f"column '{c}' = {s!r} is not finite (NaN or inf)")
                if c in OPTIONAL and v not in (0.0, 1.0):
                    raise InputFormatError(p, line_no, f"column '{c}' = {s!r} must be 0 or 1")
                vals.append(v)
            if vals[0] <= prev_t:
                raise InputFormatError(
                    p, line_no, f"time t = {vals[0]!r} does not increase (previous {prev_t!r})"
                )
            prev_t = vals[0]
            for i, base in ((1, 4), (2, 11)):
                qn = fla.norm(vals[base : base + 4])
                if abs(qn - 1.0) > QUAT_TOL:
                    raise InputFormatError(
                        p,
                        line_no,
                        f"m{i} quaternion has norm {qn:.6g}, must be a unit quaternion (+-{QUAT_TOL})",
                    )
            rows.append(vals)
    if not rows:
        raise InputFormatError(p, 2, "no data rows")
    a = np.array(rows)
    pos = np.stack([a[:, 1:4], a[:, 8:11]])
    ori = np.stack([a[:, 4:8], a[:, 11:15]])
    ori = ori / np.sqrt((ori * ori).sum(axis=2, keepdims=True))
    clutch = np.stack([a[:, 15] > 0.5, a[:, 16] > 0.5])
    return MasterRecording(a[:, 0] - a[0, 0], pos, ori, clutch)

