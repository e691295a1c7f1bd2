"""The fixed-step teleoperation loop (docs/controller.md).

Each step (dt = 1 ms by default):

    operator (hands) -> masters -> relative mapping -> controller QP -> Euler integration
    -> Cartesian impedance force feedback (applied to the masters at the next step).

The force of step k is computed from the slave state of step k and acts on the hands at
step k + 1 (one sample of device latency).

Every trial writes its time series to ``<log>.npz`` (and ``<log>.json`` with the set-up);
the file is written in a ``finally`` block, so a failing run keeps what it logged.
Completion: the accumulated angle of R2's tooltip about R1's shaft reaches 4 pi (two
loops), or the timeout.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.errors import ConfigError
from vfkit.fileio import json_safe, save_npz, write_text
from vfkit.objectives import Pose
from vfkit.presets import Preset, make_controller
from vfkit.quat import Array
from vfkit.sim.compiled import EV_DONE, EV_KERNEL, CompiledSteps
from vfkit.sim.numerics import angle_of, limit_excess
from vfkit.sim.operators import OperatorProfile, SimulatedOperator, View
from vfkit.sim.rowstats import RowExtremes
from vfkit.sim.servo import TrialServo, measured_poses, measured_rows
from vfkit.teleop.feedback import ForceFeedback
from vfkit.teleop.master import CameraFrame, MasterDevice, RelativeMapping, cross3, default_camera
from vfkit.workspace import Workspace, build_workspace, workspace_to_dict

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


@dataclass
class TrialSpec:
    """One trial to run. ``seed`` fixes every random draw of the operator."""

    preset: Preset
    profile: OperatorProfile | None
    seed: int
    trial: int = 0
    practice_index: int = 0
    dt: float = 1e-3
    timeout_s: float | None = None
    log_path: str | None = None
    #: False switches off the guidance part of the master force (ablation: slave-side TGC only)
    guidance_force: bool = True
    #: the workspace (None: ``build_workspace()``, the default infant thorax); a ``ws``
    #: argument of ``run_trial`` takes precedence
    workspace: Workspace | None = None
    #: the saved log keeps every ``log_every``-th step and the last one (1: every step);
    #: ``run_trial``'s returned log always has every step
    log_every: int = 1
    #: the simulated arms' servo models (one ``ServoModel`` for both arms or one per arm; None:
    #: the workspace's ``servos``, ideal when it has none); the controller assumes the
    #: workspace's (a different one here tests the follow check, docs/controller.md)
    servo: Any = None

    def __post_init__(self) -> None:
        le = self.log_every
        if isinstance(le, bool) or not isinstance(le, (int, np.integer)) or le < 1:
            raise ConfigError("log_every", le, "an integer >= 1 (1: save every step)")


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


class Teleop:
    """Masters, mappings and force feedback of one two-arm set-up."""

    def __init__(self, *, ws: Workspace, preset: Preset, ctrl: Any, camera: CameraFrame) -> None:
        states = ctrl.states(ws.q0)
        self.masters = (MasterDevice(), MasterDevice())
        # master 1 held at the operator's left, master 2 at the right (master frame, m)
        self.masters[0].position = np.array([-0.10, 0.0, 0.0])
        self.masters[1].position = np.array([0.10, 0.0, 0.0])
        self.mappings: tuple[RelativeMapping, RelativeMapping] = tuple(  # type: ignore[assignment]
            RelativeMapping(
                camera=camera,
                motion_scaling=preset.motion_scaling,
                slave_position=states[i].t,
                slave_rotation=states[i].r,
                master_position=self.masters[i].position,
                master_orientation=self.masters[i].orientation,
            )
            for i in range(2)
        )
        self.feedback = ForceFeedback.from_preset(preset)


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


def derived_series(log: dict[str, np.ndarray], *, ws: Workspace, preset: Preset) -> dict[str, np.ndarray]:
    """The per-step distances computed from the logged poses (saved next to them, in m / N)."""
    from vfkit.sim.metrics import guide_error_series, line_point_distances, shaft_distance_series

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


def run_trial(
    spec: TrialSpec,
    *,
    ws: Workspace | None = None,
    master_source: Callable[[float, Teleop], bool] | None = None,
    duration_s: float | None = None,
    stop_at_completion: bool = True,
    row_extremes: bool = False,
    compiled: bool | None = None,
) -> dict[str, Any]:
    """Run one trial; returns the arrays (``log``), ``meta`` and wall-clock ``wall_s``.

    ``compiled`` (default: whenever it can) runs the steps of a simulated operator with the
    compiled controller as one compiled call per block of steps (``vfkit.sim.compiled``);
    False runs every step through the Python objects (the reference the compiled path is
    tested against: both give the same bits). Replays (``master_source``), ``row_extremes``,
    the reference backend and a controller with rows computed in Python use the Python path.

    With ``row_extremes`` every constraint row's worst distance and margin is tracked
    (``vfkit.sim.rowstats``; ``meta["rows"]`` by label in mm, ``meta["rows_without_distance"]``).

    With ``spec.profile`` a simulated operator drives the masters; otherwise
    ``master_source(t, teleop)`` sets ``teleop.masters`` each step and returns False when
    its data ends (the replay of a recorded master CSV).
    """
    ws = ws or spec.workspace or build_workspace()
    preset = spec.preset
    ctrl = make_controller(preset, ws)
    camera = default_camera(ws.suture_site)
    tele = Teleop(ws=ws, preset=preset, ctrl=ctrl, camera=camera)
    if not spec.guidance_force:
        tele.feedback.guidance = False
    dt = spec.dt
    if duration_s is None:
        if spec.timeout_s is not None:
            duration_s = spec.timeout_s
        elif spec.profile is not None:
            duration_s = 2.5 * spec.profile.loop_time_s + 5.0
        else:
            duration_s = 60.0
    n = int(np.ceil(duration_s / dt))
    op = None
    if spec.profile is not None:
        rng = np.random.default_rng(np.random.SeedSequence(spec.seed))
        op = SimulatedOperator(
            profile=spec.profile,
            rng=rng,
            camera=camera,
            mappings=tele.mappings,
            masters=tele.masters,
            entry_point_2=ws.entry_points[1],
            shaft_direction_2=ws.shaft_directions[1],
            r_guide_m=preset.r_guide_m,
            dt=dt,
            duration_s=duration_s + 1.0,
            practice_index=spec.practice_index,
        )
    log = TrialLog(n, len(ws.q0))
    tracker = AngleTracker(camera.R[:, 2])
    q = ws.q0.copy()
    states = ctrl.states(q)
    F = (np.zeros(3), np.zeros(3))
    labels = ctrl.labels
    completion_s: float | None = None
    qp_failures = 0
    relaxed_steps = 0
    nonfinite = 0
    failures: dict[str, int] = {}
    jl_count = 0
    q_min, q_max = ctrl.joint_limits.q_min, ctrl.joint_limits.q_max
    jl_max = 0.0
    t_wall = time.perf_counter()
    meta: dict[str, Any] = {
        "preset": asdict(preset),
        "profile": asdict(spec.profile) if spec.profile else None,
        "seed": spec.seed,
        "trial": spec.trial,
        "dt": dt,
        "constraint_labels": list(labels),
        "active_bit_joint": 62,
        "camera_R": camera.R.tolist(),
        "entry_points": [e.tolist() for e in ws.entry_points],
        "instrument_length_m": ws.robots[0].instrument.length_m,
        "workspace": workspace_to_dict(ws),
    }
    rows = RowExtremes(labels) if row_extremes else None
    runner: CompiledSteps | None = None
    sv = TrialServo.make(ctrl, ws, spec.servo, q, dt)
    try:
        angle = tracker.update(states[0].t, states[0].l, states[1].t)
        m1, m2 = tele.mappings
        d1, d2 = tele.masters
        feedback = tele.feedback
        zero3 = np.zeros(3)
        masks: dict[tuple[str, ...], int] = {}
        if compiled is not False and op is not None and not row_extremes:
            runner = CompiledSteps.make(ctrl, tele, op, log, tracker, q, F, dt, stop_at_completion, sv)
        if compiled and runner is None:
            raise ConfigError(
                "compiled", True,
                "a trial with a simulated operator, the compiled backend and no row_extremes (see run_trial)",
            )
        if runner is not None:
            k = 0
            while k < n:
                k, event = runner.block(k, n)
                if event != EV_KERNEL:
                    if event == EV_DONE:
                        break
                    continue
                res = runner.kernel_result(k)  # a step the kernel did not solve: as ctrl.step
                if res.relaxed:
                    relaxed_steps += 1
                if res.status != "optimal":
                    qp_failures += 1
                    failures[res.status] = failures.get(res.status, 0) + 1
                mask = masks.get(res.active)
                if mask is None:
                    mask = masks[res.active] = active_mask(labels, res.active)
                done = runner.finish(k, res.q_dot, status_code(res.status), mask)
                k += 1
                if done:
                    break
        else:
            for k in range(n):
                t = k * dt
                if op is not None:
                    op.step(View(states[0].t, states[0].l, states[1].t, angle), F)
                else:
                    assert master_source is not None
                    if not master_source(t, tele):
                        break
                    F = (zero3, zero3)
                targets = (Pose(*m1.update(d1)), Pose(*m2.update(d2)))  # fresh arrays each step
                if sv is not None and sv.stopped:
                    ctrl.reset()  # the command stands still: no acceleration box around the last q_dot
                res = ctrl.step(q if sv is None or sv.commanded else sv.q_meas, t, targets)
                states = res.states
                if rows is not None:
                    rows.update(res)
                if res.relaxed:
                    relaxed_steps += 1
                if res.status != "optimal":
                    qp_failures += 1
                    failures[res.status] = failures.get(res.status, 0) + 1
                s1, s2 = states
                tip1, l1, tip2 = s1.t, s1.l, s2.t
                angle = tracker.update(tip1, l1, tip2)
                F = feedback.forces(
                    mappings=tele.mappings, tips=(tip1, tip2), l1=l1,
                    master_velocities=(d1.velocity, d2.velocity),
                )
                mask = masks.get(res.active)
                if mask is None:
                    mask = masks[res.active] = active_mask(labels, res.active)
                q_dot = res.q_dot
                stopped = sv is not None and sv.check(t)
                log.record_step(
                    t, angle, STATUS_SERVO_STOP if stopped else status_code(res.status), mask,
                    q if sv is None else sv.q_meas,
                    (tip1, tip2, l1, s2.l, targets[0].t, targets[1].t, d1.position, d2.position, F[0], F[1]),
                )
                if not math.isfinite(float(q_dot.sum())):
                    nonfinite += 1
                    q_dot = np.zeros_like(q_dot)
                if stopped:
                    q_dot = np.zeros_like(q_dot)
                q = q + dt * q_dot
                if sv is not None:
                    sv.advance(q)
                jl = limit_excess(q, q_min, q_max)
                if jl > 0.0:
                    jl_count += 1
                    jl_max = max(jl_max, jl)
                if completion_s is None and abs(angle) >= 4.0 * np.pi:
                    completion_s = t
                    if stop_at_completion:
                        break
    finally:
        wall = time.perf_counter() - t_wall
        if runner is not None:
            q, completion_s, jl_count, jl_max, nonfinite = runner.results()
            runner.sync_servo()
        meta.update(
            completion_time_s=completion_s,
            completed=completion_s is not None,
            steps=log.k,
            qp_failures=qp_failures,
            relaxed_steps=relaxed_steps,
            relaxed_rows=dict(ctrl.relaxed_counts),
            qp_failure_kinds=failures,
            nonfinite_outputs=nonfinite,
            wall_s=wall,
            real_time_factor=(log.k * dt) / wall if wall > 0 else None,
            joint_limit_violations=jl_count,
            joint_limit_violation_rad=jl_max,
        )
        if sv is not None:
            meta["servo"] = dict(sv.meta(), notes=list(ctrl.servo_notes), box_released=ctrl.box_released)
            measured_poses(ctrl, log)
            meta["servo"]["rows_measured"] = measured_rows(ctrl, log.q[: log.k], log.t[: log.k])
        if rows is not None:
            meta["rows"] = rows.as_dict()
            meta["rows_without_distance"] = rows.without_distance()
        if spec.log_path is not None:
            derived = derived_series(log.arrays(), ws=ws, preset=preset)
            meta.update(log_every=spec.log_every, extremes_1khz=extremes(derived))
            log.save(spec.log_path, meta, derived, every=spec.log_every)
    return {"log": log.arrays(), "meta": meta, "wall_s": wall, "workspace": ws, "final_q": q}
