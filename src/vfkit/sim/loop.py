"""The fixed-step teleoperation loop (docs/controller.md).

Each step (dt = 1 ms by default):

    operator (hands) -> masters -> relative mapping -> controller QP -> Euler integration
    -> Cartesian impedance force feedback (applied to the masters at the next step).

The force of step k is computed from the slave state of step k and acts on the hands at
step k + 1 (one sample of device latency).

The cycle is ``vfkit.teleop.cycle.TeleopCycle`` (the one the live loops run) and the record
``vfkit.teleop.record.TrialLog``: every trial writes its time series to ``<log>.npz`` (and
``<log>.json`` with the set-up) in a ``finally`` block, so a failing run keeps what it logged.
Completion: the accumulated angle of R2's tooltip about R1's shaft reaches 4 pi (two
loops), or the timeout.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from vfkit.errors import ConfigError
from vfkit.presets import Preset, make_controller
from vfkit.sim.compiled import EV_DONE, EV_KERNEL, CompiledSteps
from vfkit.sim.operators import OperatorProfile, SimulatedOperator, View
from vfkit.sim.rowstats import RowExtremes
from vfkit.sim.servo import TrialServo, measured_poses, measured_rows
from vfkit.teleop.cycle import TeleopCycle
from vfkit.teleop.master import default_camera
from vfkit.teleop.numerics import limit_excess
from vfkit.teleop.record import (
    BULK_LOG_EVERY,
    LOG_DEFLATE,
    LOG_FIELDS,
    LOG_FLOAT32,
    STATUS_SERVO_STOP,
    AngleTracker,
    TrialLog,
    active_mask,
    derived_series,
    extremes,
    status_code,
)
from vfkit.workspace import Workspace, build_workspace, workspace_to_dict

#: the record's names, as the simulated trial's callers import them
__all__ = [
    "BULK_LOG_EVERY", "LOG_DEFLATE", "LOG_FIELDS", "LOG_FLOAT32", "AngleTracker", "TrialLog", "TrialSpec",
    "active_mask", "derived_series", "extremes", "run_trial", "status_code",
]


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


def run_trial(
    spec: TrialSpec,
    *,
    ws: Workspace | None = None,
    master_source: Callable[[float, TeleopCycle], bool] | None = None,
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
    run = _Trial(spec, ws, duration_s, stop_at_completion, row_extremes)
    try:
        if compiled is not False and run.op is not None and not row_extremes:
            run.runner = CompiledSteps.make(
                run.ctrl, run.tele, run.op, run.log, run.tracker, run.q, run.F, spec.dt, stop_at_completion,
                run.sv,
            )
        if compiled and run.runner is None:
            raise ConfigError(
                "compiled", True,
                "a trial with a simulated operator, the compiled backend and no row_extremes (see run_trial)",
            )
        if run.runner is not None:
            run.compiled_steps()
        else:
            run.python_steps(master_source)
    finally:
        run.finish()
    return {
        "log": run.log.arrays(), "meta": run.meta, "wall_s": run.wall, "workspace": run.ws, "final_q": run.q,
    }


def _duration(spec: TrialSpec, duration_s: float | None) -> float:
    """The simulated time of a trial: as given, else the spec's timeout, else 2.5 loop times
    + 5 s with an operator, else 60 s."""
    if duration_s is not None:
        return duration_s
    if spec.timeout_s is not None:
        return spec.timeout_s
    if spec.profile is not None:
        return 2.5 * spec.profile.loop_time_s + 5.0
    return 60.0


class _Trial:
    """One trial's state between ``run_trial``'s set-up, its steps and its record."""

    def __init__(
        self, spec: TrialSpec, ws: Workspace | None, duration_s: float | None, stop_at_completion: bool,
        row_extremes: bool,
    ) -> None:
        self.spec, self.stop_at_completion = spec, stop_at_completion
        self.ws = ws = ws or spec.workspace or build_workspace()
        preset = spec.preset
        self.ctrl = ctrl = make_controller(preset, ws)
        self.camera = camera = default_camera(ws.suture_site)
        self.tele = TeleopCycle(ws=ws, preset=preset, ctrl=ctrl, camera=camera)
        if not spec.guidance_force:
            self.tele.feedback.guidance = False
        duration_s = _duration(spec, duration_s)
        self.n = int(np.ceil(duration_s / spec.dt))
        self.op = None
        if spec.profile is not None:
            rng = np.random.default_rng(np.random.SeedSequence(spec.seed))
            self.op = SimulatedOperator(
                profile=spec.profile, rng=rng, camera=camera, mappings=self.tele.mappings,
                masters=self.tele.masters, entry_point_2=ws.entry_points[1],
                shaft_direction_2=ws.shaft_directions[1], r_guide_m=preset.r_guide_m, dt=spec.dt,
                duration_s=duration_s + 1.0, practice_index=spec.practice_index,
            )
        self.log = TrialLog(self.n, len(ws.q0))
        self.tracker = AngleTracker(camera.R[:, 2])
        self.q = ws.q0.copy()
        self.states = ctrl.states(self.q)
        self.F = (np.zeros(3), np.zeros(3))
        self.completion_s: float | None = None
        self.qp_failures = self.relaxed_steps = self.nonfinite = self.jl_count = 0
        self.failures: dict[str, int] = {}
        self.jl_max = 0.0
        self.masks: dict[tuple[str, ...], int] = {}
        self.t_wall = time.perf_counter()
        self.wall = 0.0
        self.meta: dict[str, Any] = {
            "preset": asdict(preset),
            "profile": asdict(spec.profile) if spec.profile else None,
            "seed": spec.seed,
            "trial": spec.trial,
            "dt": spec.dt,
            "constraint_labels": list(ctrl.labels),
            "active_bit_joint": 62,
            "camera_R": camera.R.tolist(),
            "entry_points": [e.tolist() for e in ws.entry_points],
            "instrument_length_m": ws.robots[0].instrument.length_m,
            "workspace": workspace_to_dict(ws),
        }
        self.rows = RowExtremes(ctrl.labels) if row_extremes else None
        self.runner: CompiledSteps | None = None
        self.sv = TrialServo.make(ctrl, ws, spec.servo, self.q, spec.dt)
        s1, s2 = self.states
        self.angle = self.tracker.update(s1.t, s1.l, s2.t)

    def _count(self, res: Any) -> int:
        """Count a step's relaxation and failure; its active-row mask."""
        if res.relaxed:
            self.relaxed_steps += 1
        if res.status != "optimal":
            self.qp_failures += 1
            self.failures[res.status] = self.failures.get(res.status, 0) + 1
        mask = self.masks.get(res.active)
        if mask is None:
            mask = self.masks[res.active] = active_mask(self.ctrl.labels, res.active)
        return mask

    def compiled_steps(self) -> None:
        """The steps as compiled blocks; a step the kernel did not solve goes through
        ``ctrl.step`` and is finished by the runner."""
        runner = self.runner
        assert runner is not None
        k = 0
        while k < self.n:
            k, event = runner.block(k, self.n)
            if event != EV_KERNEL:
                if event == EV_DONE:
                    break
                continue
            res = runner.kernel_result(k)
            mask = self._count(res)
            done = runner.finish(k, res.q_dot, status_code(res.status), mask)
            k += 1
            if done:
                break

    def python_steps(self, master_source: Callable[[float, TeleopCycle], bool] | None) -> None:
        """Every step through the Python objects (the compiled path's reference)."""
        tele, ctrl, sv, op, log, dt = self.tele, self.ctrl, self.sv, self.op, self.log, self.spec.dt
        q_min, q_max = ctrl.joint_limits.q_min, ctrl.joint_limits.q_max
        states, angle = self.states, self.angle
        d1, d2 = tele.masters
        zero3 = np.zeros(3)
        F = self.F
        for k in range(self.n):
            t = k * dt
            if op is not None:
                op.step(View(states[0].t, states[0].l, states[1].t, angle), F)
            else:
                assert master_source is not None
                if not master_source(t, tele):
                    break
                F = (zero3, zero3)
            if sv is not None and sv.stopped:
                ctrl.reset()  # the command stands still: no acceleration box around the last q_dot
            cyc = tele.step(self.q if sv is None or sv.commanded else sv.q_meas, t)
            res, targets, states = cyc.result, cyc.targets, cyc.states
            if self.rows is not None:
                self.rows.update(res)
            mask = self._count(res)
            s1, s2 = states
            tip1, l1, tip2 = s1.t, s1.l, s2.t
            angle = self.tracker.update(tip1, l1, tip2)
            F = tele.forces(states)
            q_dot = res.q_dot
            stopped = sv is not None and sv.check(t)
            log.record_step(
                t, angle, STATUS_SERVO_STOP if stopped else status_code(res.status), mask,
                self.q if sv is None else sv.q_meas,
                (tip1, tip2, l1, s2.l, targets[0].t, targets[1].t, d1.position, d2.position, F[0], F[1]),
            )
            if not math.isfinite(float(q_dot.sum())):
                self.nonfinite += 1
                q_dot = np.zeros_like(q_dot)
            if stopped:
                q_dot = np.zeros_like(q_dot)
            self.q = self.q + dt * q_dot
            if sv is not None:
                sv.advance(self.q)
            jl = limit_excess(self.q, q_min, q_max)
            if jl > 0.0:
                self.jl_count += 1
                self.jl_max = max(self.jl_max, jl)
            if self.completion_s is None and abs(angle) >= 4.0 * np.pi:
                self.completion_s = t
                if self.stop_at_completion:
                    break

    def finish(self) -> None:
        """The trial's record (also after a failure): counts into ``meta``, then the log."""
        self.wall = wall = time.perf_counter() - self.t_wall
        if self.runner is not None:
            self.q, self.completion_s, self.jl_count, self.jl_max, self.nonfinite = self.runner.results()
            self.runner.sync_servo()
        ctrl, log, dt = self.ctrl, self.log, self.spec.dt
        self.meta.update(
            completion_time_s=self.completion_s,
            completed=self.completion_s is not None,
            steps=log.k,
            qp_failures=self.qp_failures,
            relaxed_steps=self.relaxed_steps,
            relaxed_rows=dict(ctrl.relaxed_counts),
            qp_failure_kinds=self.failures,
            nonfinite_outputs=self.nonfinite,
            wall_s=wall,
            real_time_factor=(log.k * dt) / wall if wall > 0 else None,
            joint_limit_violations=self.jl_count,
            joint_limit_violation_rad=self.jl_max,
        )
        sv = self.sv
        if sv is not None:
            self.meta["servo"] = dict(sv.meta(), notes=list(ctrl.servo_notes), box_released=ctrl.box_released)
            measured_poses(ctrl, log)
            self.meta["servo"]["rows_measured"] = measured_rows(ctrl, log.q[: log.k], log.t[: log.k])
        if self.rows is not None:
            self.meta["rows"] = self.rows.as_dict()
            self.meta["rows_without_distance"] = self.rows.without_distance()
        spec = self.spec
        if spec.log_path is not None:
            derived = derived_series(log.arrays(), ws=self.ws, preset=spec.preset)
            self.meta.update(log_every=spec.log_every, extremes_1khz=extremes(derived))
            log.save(spec.log_path, self.meta, derived, every=spec.log_every)
