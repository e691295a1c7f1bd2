"""The trial record of the teleoperation cycle: the per-step log every trial writes
(simulated, in the browser, over ROS 2), its derived series and extremes, the angle of R2's
tooltip about R1's shaft, and the small codes a log stores (docs/index.md, "Trial logs").

Every trial writes its time series to ``<log>.npz`` (and ``<log>.json`` with the set-up);
the file is written in a ``finally`` block by its caller, so a failing run keeps what it
logged.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.fileio import json_safe, save_npz, write_text
from vfkit.quat import Array
from vfkit.teleop.master import cross3
from vfkit.teleop.metrics import guide_error_series, line_point_distances, shaft_distance_series
from vfkit.teleop.numerics import angle_of

#: log columns (SI); the npz holds one array per name
LOG_FIELDS = (
    "t",
    "tip1",
    "tip2",
    "l1",
    "l2",
    "target1",
    "target2",
    "master1",
    "master2",
    "force1",
    "force2",
    "angle",
    "status",
    "active",
)

#: series a saved log holds as float32 (7 significant digits, 1e-8 m on a master or target
#: position): no metric, figure table or comparison is computed from them. Every other float
#: series (t, q, the tooltips and shafts, the forces, the distances saved beside them) stays
#: float64, so metrics of a re-read log equal those of the run (docs/index.md, "Trial logs").
LOG_FLOAT32 = frozenset({"angle", "target1", "target2", "master1", "master2"})
#: the arrays deflated on save (the others are float noise below the 4th byte: deflate gains
#: ~10% on them at ~20x the write time)
LOG_DEFLATE = ("t", "status", "active")
#: the saved log of a study, experiment, sweep or reproduce trial keeps every 10th step
#: (100 Hz; ``--log-every 1`` keeps all): the metrics are computed from every step in
#: memory before the log is saved, and the run's 1 kHz extremes are in its .json
#: (``meta["extremes_1khz"]``), so this changes no result (docs/index.md, "Trial logs")
BULK_LOG_EVERY = 10


class TrialLog:
    """Preallocated per-step arrays, saved to npz (also on failure); ``n`` steps, ``nq`` the
    workspace's joints (both arms', ``len(ws.q0)``)."""

    def __init__(self, n: int, nq: int) -> None:
        self.n = n
        self.k = 0
        self.t = np.zeros(n)
        self.v3 = {k: np.zeros((n, 3)) for k in LOG_FIELDS if k not in ("t", "angle", "status", "active")}
        # record_step writes the STEP_FIELDS of one step with one assignment
        self._step_block = np.zeros((n, len(self.STEP_FIELDS), 3))
        for i, name in enumerate(self.STEP_FIELDS):
            self.v3[name] = self._step_block[:, i, :]
        self.angle = np.zeros(n)
        self.status = np.zeros(n, dtype=np.int8)
        self.active = np.zeros(n, dtype=np.int64)
        self.q = np.zeros((n, nq))  # both arms' joints, R1's then R2's

    #: the order of ``record_step``'s vectors
    STEP_FIELDS = (
        "tip1", "tip2", "l1", "l2", "target1", "target2", "master1", "master2", "force1", "force2",
    )

    def record_step(
        self, t: float, angle: float, status: int, active: int, q: Array, vectors: tuple[Array, ...]
    ) -> None:
        """One step: scalars, q, and the vectors of STEP_FIELDS in that order (one assignment)."""
        k = self.k
        self.q[k] = q
        self.t[k] = t
        self.angle[k] = angle
        self.status[k] = status
        self.active[k] = active
        self._step_block[k] = vectors
        self.k += 1

    def arrays(self) -> dict[str, np.ndarray]:
        k = self.k
        out: dict[str, np.ndarray] = {
            "t": self.t[:k],
            "angle": self.angle[:k],
            "status": self.status[:k],
            "active": self.active[:k],
            "q": self.q[:k],
        }
        out.update({name: a[:k] for name, a in self.v3.items()})
        return out

    def save(
        self, path: str | Path, meta: dict[str, Any], derived: dict[str, np.ndarray] | None = None,
        *, every: int = 1,
    ) -> None:
        """Write ``path.npz`` and ``path.json``; with ``every`` > 1 the npz keeps steps 0,
        every, 2 every, ... and the last step (the values of those steps, bit for bit)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: (a.astype(np.float32) if k in LOG_FLOAT32 else a) for k, a in self.arrays().items()}
        arrays.update(derived or {})
        if every > 1 and self.k > 0:
            keep = np.arange(0, self.k, every)
            if keep[-1] != self.k - 1:
                keep = np.append(keep, self.k - 1)
            arrays = {k: a[keep] for k, a in arrays.items()}
        save_npz(p.with_suffix(".npz"), arrays, deflate=LOG_DEFLATE)
        text = json.dumps(json_safe(meta), indent=1, default=str, allow_nan=False)
        write_text(p.with_suffix(".json"), text)


def angle_basis(l1: Array, ref: Array) -> tuple[Array, Array]:
    """An orthonormal pair (u, v) normal to the unit axis ``l1``, u the part of ``ref``
    normal to it: the frame in which R2's tooltip's angle about R1's shaft is measured."""
    u = ref - fla.dot(ref, l1) * l1
    u = u / fla.norm(u)
    return u, cross3(l1, u)


class AngleTracker:
    """Accumulated angle of R2's tooltip about R1's shaft line (rad, unwrapped)."""

    def __init__(self, ref: Array) -> None:
        self.ref = np.asarray(ref, dtype=float)
        self.prev: float | None = None
        self.total = 0.0

    def update(self, t1: Array, l1: Array, t2: Array) -> float:
        f64 = np.float64
        a = angle_of(
            self.ref, np.asarray(t1, dtype=f64), np.asarray(l1, dtype=f64), np.asarray(t2, dtype=f64)
        )
        if self.prev is not None:
            da = a - self.prev
            da = (da + np.pi) % (2 * np.pi) - np.pi
            self.total += da
        self.prev = a
        return self.total


_STATUS_CODES = {"optimal": 0}
#: the log's status of a step whose command the follow check stopped (``vfkit.sim.servo``)
STATUS_SERVO_STOP = 2


def status_code(status: str) -> int:
    """The small integer a trial log stores for a controller status (unknown ones: 1)."""
    return _STATUS_CODES.get(status, 1)


def active_mask(labels: tuple[str, ...], active: tuple[str, ...]) -> int:
    """The active rows of one step as a bitmask over ``labels`` (bit i: labels[i] active;
    bit ``meta["active_bit_joint"]``: some joint bound active)."""
    m = 0
    for a in active:
        if a.startswith("joint."):
            m |= 1 << 62
        elif a in labels:
            m |= 1 << labels.index(a)
    return m


def derived_series(log: dict[str, np.ndarray], *, ws: Any, preset: Any) -> dict[str, np.ndarray]:
    """The per-step distances computed from the logged poses (saved next to them, in m / N)."""
    if len(log["t"]) == 0:
        return {}
    err, ax, _ = guide_error_series(log, preset.r_guide_m)
    return {
        "shaft_distance": shaft_distance_series(log, ws.robots[0].instrument.length_m),
        "guide_error": err,
        "axial_offset": ax,
        "entry_distance1": line_point_distances(log["tip1"], log["l1"], ws.entry_points[0]),
        "entry_distance2": line_point_distances(log["tip2"], log["l2"], ws.entry_points[1]),
        "force1_norm": fla.row_norms(log["force1"]),
        "force2_norm": fla.row_norms(log["force2"]),
    }


#: (series of ``derived_series``, "min" or "max") in each trial's ``meta["extremes_1khz"]``
EXTREMES = (
    ("shaft_distance", "min"), ("guide_error", "max"), ("entry_distance1", "max"),
    ("entry_distance2", "max"), ("force1_norm", "max"), ("force2_norm", "max"),
)


def extremes(derived: dict[str, np.ndarray]) -> dict[str, float | None]:
    """Each series' worst value over every step (SI), whatever steps the saved log keeps."""
    out: dict[str, float | None] = {}
    for name, how in EXTREMES:
        a = derived.get(name)
        if a is None or len(a) == 0 or not np.isfinite(a).any():
            out[f"{how}_{name}"] = None
        else:
            out[f"{how}_{name}"] = float(np.nanmin(a) if how == "min" else np.nanmax(a))
    return out
