"""Calibration with an optical tracker, as the paper did it: the tooltip by pivoting and the
robot bases from paired points (docs/robots.md, "Calibration").

* **Pivot** (``pivot_calibration``): the instrument's tip rests in a divot while the tracked
  frame (a marker on the instrument, or the flange from the robot's forward kinematics)
  is tilted about it. Each pose (R_i, p_i) puts the tip at the same point:
  ``R_i t_tip + p_i = p_pivot``, linear in ``t_tip`` (tracked frame) and ``p_pivot``
  (tracker frame), solved by least squares over all poses. Rotations about one axis only
  leave the tip's position along that axis undetermined, and little rotation leaves it
  poorly determined: the poses are refused when their rotation spread (below) is under
  ``MIN_SPREAD_DEG``.
* **Base** (``base_calibration``): points measured in the robot's base frame (the tooltip
  from its forward kinematics) and in the tracker frame at the same instants; the rigid
  transform ``tracker = R robot + t`` (no scale) by SVD (Kabsch / Umeyama), so the base
  frame's pose in the tracker frame is (t, R).

Both report residual RMS (mm at the edges, SI inside) and the worst pose or pair by its CSV
line. The CSV readers refuse a damaged file in one line naming the file, the line and the
column (``InputFormatError``). numpy's SVD and lstsq are used here: calibration is not on
the control step's path.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError, InputFormatError
from vfkit.fileio import read_toml
from vfkit.quat import Array, from_matrix, rotation_matrix
from vfkit.sim.master_csv import csv_number, csv_rows, read_text

#: columns of a tracked-pose CSV: the tracked frame's position (mm, tracker frame) and its
#: orientation as a unit quaternion (w, x, y, z); other columns (e.g. a time) are ignored
POSE_COLUMNS = ("x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz")
#: columns of a paired-point CSV: the same point in the robot's base frame and in the
#: tracker frame (mm)
PAIR_COLUMNS = ("robot_x_mm", "robot_y_mm", "robot_z_mm", "tracker_x_mm", "tracker_y_mm", "tracker_z_mm")
#: |norm - 1| allowed of a quaternion in a CSV (it is normalised after), as for master CSVs
QUAT_TOL = 1e-3

#: Pivoting must rotate the tracked frame at least this much (deg, the rotation spread about
#: the least-rotated axis). The tip's standard error along that axis is about
#: noise / (sqrt(N) spread[rad]): at the 10 deg minimum, 0.25 mm of tracker noise and 50
#: poses that is 0.2 mm (0.4 mm at 2 sigma, inside the 0.5 mm vfkit aims at); at 5 deg it
#: is twice that, and a pivot about one axis has a spread of 0 (the tip's position along
#: the axis is not determined at all). A sweep of +-30 deg in two directions spreads ~20 deg.
MIN_SPREAD_DEG = 10.0
#: the minimum number of poses for a pivot calibration (6 unknowns, 3 equations a pose;
#: more than twice that so that the residuals say something)
MIN_POSES = 8
#: a pivot whose tip standard error exceeds this (m) is warned about
TIP_STD_WARN_M = 0.25e-3
#: a residual RMS over this (m) is warned about (the tip slipped in its divot, a marker
#: partly occluded, a unit slip in one column)
RMS_WARN_M = 1.0e-3
#: paired points whose RMS distance from their best-fit line is under this (m) are refused
#: as collinear: the rotation about that line is not determined
MIN_LINE_SPREAD_M = 1.0e-3
#: the predicted standard error of a base's rotation warned about (deg)
BASE_ROT_STD_WARN_DEG = 0.1
#: a calibrated base tilted more than this (deg) from upright is said so (it is written: the
#: [workspace] table takes the full base_rotation)
TILT_WARN_DEG = 0.2
#: a calibrated instrument whose tip is further than this (m) off the tracked frame's z axis
#: is warned about: vfkit's instrument is straight along the flange z axis
LATERAL_WARN_M = 0.5e-3
#: a calibrated length this far (m) from --instrument-length-mm is warned about
LENGTH_WARN_M = 1.0e-3


# ---------------------------------------------------------------------------------------
# reading the CSV files
# ---------------------------------------------------------------------------------------
def _read_csv(path: str | Path, columns: Sequence[str], what: str) -> tuple[Array, np.ndarray]:
    """The ``columns`` of a CSV file with a header (any order, other columns ignored), as
    floats (N x len(columns)), and each row's line in the file. A damaged file is one
    ``InputFormatError`` naming the file, the line and the column."""
    p = str(path)
    fh = io.StringIO(read_text(path), newline="")
    reader = csv_rows(csv.reader(fh), p)
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise InputFormatError(p, 1, f"empty file: a header row is required ({', '.join(columns)})") from None
    for col in columns:
        if col not in header:
            raise InputFormatError(p, 1, f"missing column '{col}' ({what} needs {', '.join(columns)})")
    idx = [header.index(c) for c in columns]
    rows: list[list[float]] = []
    lines: list[int] = []
    for line_no, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise InputFormatError(p, line_no, f"{len(row)} fields, the header has {len(header)}")
        rows.append([csv_number(row[i], c, p, line_no) for c, i in zip(columns, idx)])
        lines.append(line_no)
    if not rows:
        raise InputFormatError(p, 2, f"no data rows ({what} needs one per line after the header)")
    return np.array(rows), np.array(lines, dtype=np.int64)


@dataclass(frozen=True)
class TrackedPoses:
    """Poses of a tracked frame in the tracker frame (SI): positions N x 3 (m), unit
    quaternions N x 4 (w, x, y, z), and each pose's line in its file."""

    position: Array
    quaternion: Array
    lines: np.ndarray
    source: str = "<poses>"

    @property
    def rotations(self) -> Array:
        return np.array([rotation_matrix(q) for q in self.quaternion])


def read_tracked_poses(path: str | Path) -> TrackedPoses:
    """A tracked-pose CSV (``POSE_COLUMNS``: mm and a unit quaternion w, x, y, z)."""
    a, lines = _read_csv(path, POSE_COLUMNS, "a tracked-pose file")
    q = a[:, 3:7]
    n = np.sqrt((q * q).sum(axis=1))
    bad = np.flatnonzero(np.abs(n - 1.0) > QUAT_TOL)
    if bad.size:
        k = int(bad[0])
        raise InputFormatError(
            str(path), int(lines[k]),
            f"columns 'qw', 'qx', 'qy', 'qz' have norm {n[k]:.6g}: a unit quaternion (w, x, y, z) is "
            f"needed (+-{QUAT_TOL})",
        )
    return TrackedPoses(a[:, :3] * 1e-3, q / n[:, None], lines, str(path))


@dataclass(frozen=True)
class PointPairs:
    """The same points in the robot's base frame and in the tracker frame (N x 3, m)."""

    robot: Array
    tracker: Array
    lines: np.ndarray
    source: str = "<pairs>"


def read_point_pairs(path: str | Path) -> PointPairs:
    """A paired-point CSV (``PAIR_COLUMNS``, mm)."""
    a, lines = _read_csv(path, PAIR_COLUMNS, "a paired-point file")
    return PointPairs(a[:, :3] * 1e-3, a[:, 3:6] * 1e-3, lines, str(path))


# ---------------------------------------------------------------------------------------
# pivot calibration
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PivotResult:
    """A pivot calibration (SI). ``tip_offset``: the tip in the tracked frame (m);
    ``pivot_point``: the tip in the tracker frame (m); ``residuals``: per pose, the distance
    of R_i t_tip + p_i from the pivot point (m); ``tip_std``: the tip's standard error along
    its least-determined direction (m); ``spread_deg``: the rotation spread about the
    least-rotated axis; ``max_angle_deg``: the largest angle between two poses."""

    tip_offset: Array
    pivot_point: Array
    residuals: Array
    lines: np.ndarray
    rms: float
    tip_std: float
    spread_deg: float
    max_angle_deg: float
    source: str
    warnings: list[str] = field(default_factory=list)

    @property
    def worst(self) -> tuple[int, float]:
        """(line of the worst pose, its residual in m)."""
        k = int(np.argmax(self.residuals))
        return int(self.lines[k]), float(self.residuals[k])

    @property
    def length(self) -> float:
        """The tip's distance along the tracked frame's z axis (m): the instrument length when
        the tracked frame is the flange (z along the shaft)."""
        return float(self.tip_offset[2])

    @property
    def lateral(self) -> float:
        """The tip's distance from the tracked frame's z axis (m)."""
        return float(math.hypot(self.tip_offset[0], self.tip_offset[1]))


def rotation_spread(R: Array) -> tuple[float, float]:
    """(spread, largest pairwise angle), both in degrees, of rotations R (N x 3 x 3); the
    largest angle is taken over at most 1000 of them, evenly spaced.

    The spread is the smallest singular value of the stacked deviations R_i - mean(R),
    over sqrt(N), as an angle: the RMS rotation of the poses away from their mean about the
    least-rotated axis (small-angle), which sets how well the pivot determines the tip along
    that axis. Rotations about one axis have a spread of 0."""
    n = len(R)
    M = (R - R.mean(axis=0)).reshape(3 * n, 3)
    s_min = float(np.linalg.svd(M, compute_uv=False)[-1])
    spread = math.degrees(math.asin(min(1.0, s_min / math.sqrt(n))))
    # the angle between R_i and R_j from trace(R_i^T R_j) = 1 + 2 cos(angle), over at most
    # 1000 evenly spaced poses (a long tracker recording would need an N x N table)
    S = R[:: max(1, -(-n // 1000))]
    tr = np.einsum("iab,jab->ij", S, S)
    cos = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    return spread, math.degrees(float(np.arccos(cos.min())))


def pivot_calibration(
    poses: TrackedPoses, *, min_spread_deg: float = MIN_SPREAD_DEG
) -> PivotResult:
    """The tip offset and pivot point by least squares over every pose; refused (a
    ``ConfigError`` with the measured spread and the minimum) when the poses rotate too
    little about some axis, or are fewer than ``MIN_POSES``."""
    src = poses.source
    if not (math.isfinite(min_spread_deg) and 1.0 <= min_spread_deg <= 60.0):
        raise ConfigError("--min-spread-deg", min_spread_deg, "an angle from 1 to 60 deg (a spread of 0 "
                          "leaves the tip undetermined along the rotation axis)")
    n = len(poses.position)
    if n < MIN_POSES:
        raise ConfigError(src, f"{n} poses", f"at least {MIN_POSES} poses of the tip pivoting in its divot")
    R = poses.rotations
    spread, max_angle = rotation_spread(R)
    if spread < min_spread_deg:
        raise ConfigError(
            src, f"{n} poses",
            f"poses that rotate about the tip by at least {min_spread_deg:g} deg about every axis: these "
            f"spread {spread:.3g} deg about their least-rotated axis (the largest angle between two poses is "
            f"{max_angle:.3g} deg), too little to find the tip along that axis"
            + (" (a rotation about one axis only)" if spread < 0.5 and max_angle > 2 * min_spread_deg else "")
            + "; tilt the instrument further, in two directions, while its tip stays in the divot",
        )
    A = np.zeros((3 * n, 6))
    A[:, :3] = R.reshape(3 * n, 3)
    A[:, 3:] = -np.tile(np.eye(3), (n, 1))
    b = -poses.position.reshape(3 * n)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    tip, pivot = np.asarray(x[:3], dtype=float), np.asarray(x[3:], dtype=float)
    e = (A @ x - b).reshape(n, 3)
    res = np.sqrt((e * e).sum(axis=1))
    rms = float(np.sqrt(np.mean(res * res)))
    dof = max(3 * n - 6, 1)
    sigma2 = float((e * e).sum()) / dof
    cov = sigma2 * np.linalg.pinv(A.T @ A)
    tip_std = float(math.sqrt(max(np.linalg.eigvalsh(cov[:3, :3]).max(), 0.0)))
    r = PivotResult(tip, pivot, res, poses.lines, rms, tip_std, spread, max_angle, src)
    line, worst = r.worst
    if tip_std > TIP_STD_WARN_M:
        r.warnings.append(
            f"the tip is determined to {tip_std * 1e3:.2f} mm (standard error along its least-determined "
            f"direction; the poses spread {spread:.3g} deg): more poses or more tilt would pin it down"
        )
    _residual_warnings(r.warnings, rms, line, worst, what="pose", off="the pivot point",
                       question="did the tip slip in its divot, or a marker get partly hidden?")
    return r


# ---------------------------------------------------------------------------------------
# base calibration
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BaseResult:
    """A robot base in the tracker frame (SI): ``tracker = rotation robot + position``.
    ``residuals``: per pair, |R robot_i + t - tracker_i| (m); ``rotation_std_deg``: the
    predicted standard error of the rotation (its largest axis); ``position_std``: of the
    base origin (m), which lies far from the points, so rotation errors move it most."""

    position: Array
    rotation_matrix: Array
    residuals: Array
    lines: np.ndarray
    rms: float
    rotation_std_deg: float
    position_std: float
    line_spread: float
    source: str
    warnings: list[str] = field(default_factory=list)

    @property
    def quaternion(self) -> Array:
        return from_matrix(self.rotation_matrix)

    @property
    def worst(self) -> tuple[int, float]:
        k = int(np.argmax(self.residuals))
        return int(self.lines[k]), float(self.residuals[k])

    @property
    def yaw_deg(self) -> float:
        """The rotation about world z nearest (Frobenius) to the calibrated rotation."""
        R = self.rotation_matrix
        return math.degrees(math.atan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1]))

    @property
    def tilt_deg(self) -> float:
        """The angle of the calibrated rotation from its nearest rotation about world z."""
        y = math.radians(self.yaw_deg)
        c, s = math.cos(y), math.sin(y)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return _angle_deg(Rz.T @ self.rotation_matrix)


def _angle_deg(R: Array) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))))


def _skew(v: Array) -> Array:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def base_calibration(pairs: PointPairs) -> BaseResult:
    """The rigid transform (no scale) that best maps the robot-frame points onto the
    tracker-frame ones (Kabsch / Umeyama: SVD of the cross-covariance, a reflection
    excluded); refused for fewer than 3 pairs, collinear points, or point sets of different
    sizes (a unit slip)."""
    src = pairs.source
    P, Q = pairs.robot, pairs.tracker
    n = len(P)
    if n < 3:
        raise ConfigError(src, f"{n} pairs", "at least 3 pairs of points, not all on one line")
    p0, q0 = P.mean(axis=0), Q.mean(axis=0)
    Pc, Qc = P - p0, Q - q0
    sP = np.linalg.svd(Pc, compute_uv=False)
    line_spread = float(math.sqrt(float((sP[1:] ** 2).sum()) / n))
    if line_spread < MIN_LINE_SPREAD_M:
        raise ConfigError(
            src, f"{n} pairs",
            f"points not all on one line: the robot-frame points are {line_spread * 1e3:.3g} mm (RMS) from "
            f"their best-fit line, under {MIN_LINE_SPREAD_M * 1e3:g} mm, so the rotation about that line is "
            "not determined; measure points spread over the workspace in all three directions",
        )
    size_p = float(math.sqrt((Pc * Pc).sum() / n))
    size_q = float(math.sqrt((Qc * Qc).sum() / n))
    if not 0.8 <= size_q / size_p <= 1.25:
        raise ConfigError(
            src, f"{n} pairs",
            f"the same points in both frames: the tracker points spread {size_q * 1e3:.4g} mm (RMS about "
            f"their centre), the robot points {size_p * 1e3:.4g} mm ({size_q / size_p:.3g} x): a column in "
            "another unit? Both are millimetres",
        )
    H = Pc.T @ Qc
    U, _, Vt = np.linalg.svd(H)
    d = 1.0 if np.linalg.det(Vt.T @ U.T) > 0 else -1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    t = q0 - R @ p0
    e = P @ R.T + t - Q
    res = np.sqrt((e * e).sum(axis=1))
    rms = float(np.sqrt(np.mean(res * res)))
    # linearised: e_i = dtheta x (R Pc_i) + dt_c; cov(dtheta) = s^2 (sum [x]^T [x])^-1
    sigma2 = float((e * e).sum()) / max(3 * n - 6, 1)
    X = Pc @ R.T
    G = sum(_skew(x).T @ _skew(x) for x in X)
    cov_th = sigma2 * np.linalg.inv(G) if np.linalg.matrix_rank(G) == 3 else np.full((3, 3), np.inf)
    rot_std = math.degrees(math.sqrt(max(float(np.linalg.eigvalsh(cov_th).max()), 0.0)))
    # the base origin is at t = c - R p0 with c the tracker centroid: d(origin) = dt_c - dtheta x (R p0)
    S = _skew(R @ p0)
    cov_o = sigma2 / n * np.eye(3) + S @ cov_th @ S.T
    pos_std = float(math.sqrt(max(float(np.linalg.eigvalsh(cov_o).max()), 0.0)))
    r = BaseResult(t, R, res, pairs.lines, rms, rot_std, pos_std, line_spread, src)
    line, worst = r.worst
    if rot_std > BASE_ROT_STD_WARN_DEG:
        r.warnings.append(
            f"the base rotation is determined to {rot_std:.2g} deg (standard error; the base origin to "
            f"{pos_std * 1e3:.2g} mm): spread the points further apart or measure more of them"
        )
    _residual_warnings(r.warnings, rms, line, worst, what="pair", off="the fit",
                       question="are the pairs measured at the same instants, and the tooltip calibrated?")
    return r


def _residual_warnings(
    out: list[str], rms: float, line: int, worst: float, *, what: str, off: str, question: str
) -> None:
    """A fit's residual warnings into ``out``: its RMS over RMS_WARN_M (``question`` asks what
    went wrong), else one ``what`` (a pose, a pair) far off ``off`` (an outlier)."""
    if rms > RMS_WARN_M:
        out.append(
            f"residual RMS {rms * 1e3:.2f} mm (over {RMS_WARN_M * 1e3:g} mm): {question} The worst {what} is "
            f"line {line} ({worst * 1e3:.2f} mm)"
        )
    elif worst > max(3.0 * rms, RMS_WARN_M):
        out.append(
            f"the {what} on line {line} is {worst * 1e3:.2f} mm off {off}, {worst / rms:.1f} x the RMS: an "
            "outlier? (remove it and calibrate again)"
        )


# ---------------------------------------------------------------------------------------
# the [workspace] table the results give
# ---------------------------------------------------------------------------------------
def _mm(v: Array) -> list[float]:
    return [round(float(x) * 1e3, 4) for x in v]


def pivot_table(
    r: PivotResult, *, arm: int | None = None, diameter_mm: float | None = None
) -> dict[str, Any]:
    """The ``[workspace]`` table of a pivot calibration: the instrument length (the tip along
    the tracked frame's z axis) of both arms' instrument or of ``arm``'s."""
    inst: dict[str, Any] = {"length_mm": round(r.length * 1e3, 4)}
    if diameter_mm is not None:
        inst["diameter_mm"] = diameter_mm
    return {"instrument": inst} if arm is None else {f"R{arm}": {"instrument": inst}}


def base_table(r: BaseResult, *, arm: int) -> dict[str, Any]:
    """The ``[workspace]`` table of a base calibration: ``base_position_mm`` and the full
    ``base_rotation`` (w, x, y, z; its tilt included) of arm ``arm`` (the tracker frame taken
    as vfkit's world frame)."""
    q = np.asarray(r.quaternion, dtype=float)
    q = q / float(np.sqrt((q * q).sum()))
    rot = [round(float(x), 12) for x in q]
    return {f"R{arm}": {"base_position_mm": _mm(r.position), "base_rotation": rot}}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        import json

        return json.dumps(v)
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _plain(v: Any) -> bool:
    """A value ``table_toml`` writes back as it was read (numbers, strings, lists of them,
    tables of them)."""
    if isinstance(v, dict):
        return all(isinstance(k, str) and _plain(x) for k, x in v.items())
    if isinstance(v, list):
        return all(not isinstance(x, dict) and _plain(x) for x in v)
    return isinstance(v, (bool, int, float, str))


def merge_tables(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """``old`` with ``new``'s keys set (sub-tables merged key by key)."""
    out = dict(old)
    for k, v in new.items():
        out[k] = merge_tables(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def updated_table(path: str | Path, new: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """The ``[workspace]`` table of the TOML file ``path`` with ``new`` merged in, and the
    file's leading comment lines (``--update``). A file with anything else than a
    ``[workspace]`` table of plain values (which rewriting would lose) is refused."""
    data = read_toml(path)
    other = sorted(k for k in data if k != "workspace")
    if other or not _plain(data.get("workspace", {})):
        raise ConfigError(
            str(path), other or "[workspace]",
            "a file holding only a [workspace] table of numbers, strings and lists (--update rewrites the "
            "file; merge the printed table into this one by hand)",
        )
    comments = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        comments.append(line[1:].strip())
    return merge_tables(data.get("workspace", {}), new), comments


def table_toml(table: dict[str, Any], comments: Sequence[str] = ()) -> str:
    """``table`` as the ``[workspace]`` table of a TOML file (sub-tables below it)."""
    lines = [f"# {c}" for c in comments]
    lines.append("[workspace]")

    def emit(prefix: str, t: dict[str, Any]) -> None:
        for k, v in t.items():
            if not isinstance(v, dict):
                lines.append(f"{k} = {_toml_value(v)}")
        for k, v in t.items():
            if isinstance(v, dict):
                lines.append("")
                lines.append(f"[{prefix}.{k}]")
                emit(f"{prefix}.{k}", v)

    emit("workspace", table)
    return "\n".join(lines) + "\n"
