"""The simulated arm behind its servo, for ``run_trial`` and its compiled loop
(docs/controller.md, "On a real arm").

The trial integrates the commanded joint velocity into the commanded joints ``q`` (exact,
as before); ``TrialServo`` passes each new command through the arms' servo models
(``vfkit.controller.servo``) into the measured joints, which the log keeps as ``q``. The
controller builds its rows from the command (``rows = "commanded"``, the guarantee) or from
the measured joints (``"measured"``, vfkit before servo models). A second copy of the
controller's own models, noise-free, predicts where the arm should be: when the measured
arm leaves that prediction by more than the model's ``follow_rad`` the trial stops the
command there (a latched safe stop, counted in ``meta["servo"]["stops"]``).

After the run the log's tooltips and shafts are recomputed from the measured joints and
every row's worst distance is taken at them (``measured_rows``): the excess of the real
arm, not of the command.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numba import njit

from vfkit import fixedla as fla
from vfkit.controller.servo import N_SP, N_ST, ServoArm, ServoModel, servo_to_table
from vfkit.objectives import Pose
from vfkit.sim.rowstats import RowExtremes
from vfkit.workspace import servo_models


@njit(cache=True)
def follow_joint(q_meas, q_pred, tol):  # type: ignore[no-untyped-def]
    """The first joint whose measured value is further than tol[j] from the prediction, or -1."""
    for j in range(q_meas.shape[0]):
        if abs(q_meas[j] - q_pred[j]) > tol[j]:
            return j
    return -1


def _noise_free(m: ServoModel) -> ServoModel:
    return dataclasses.replace(m, quantum_rad=0.0, noise_rad=0.0)


class TrialServo:
    """The arms' servos of one trial: the simulated arm (``actual`` models), the controller's
    prediction (its own models, noise-free) and the follow tolerance per joint."""

    def __init__(self, ctrl: Any, actual: tuple[ServoModel, ...], q0: np.ndarray, dt: float) -> None:
        joints = tuple(c.stop - c.start for c in ctrl.problem.cols)
        self.actual = actual
        self.assumed = ctrl.servo_models or actual
        self.arm = ServoArm(actual, joints, q0, dt)
        self.pred = ServoArm(tuple(_noise_free(m) for m in self.assumed), joints, q0, dt)
        # no follow check when the controller knows of no servo (vfkit before servo models)
        follow = [b.follow_rad for b in ctrl.servo_bounds] or [math.inf] * len(joints)
        self.tol = np.concatenate([np.full(nj, f) for f, nj in zip(follow, joints)])
        #: build the rows from the command (True) or from the measured joints
        self.commanded = ctrl.servo_rows == "commanded"
        self.stopped = False
        self.stops = 0
        self.stop_message = ""

    @classmethod
    def make(cls, ctrl: Any, ws: Any, actual: Any, q0: np.ndarray, dt: float) -> TrialServo | None:
        """The trial's servos, or None when every arm is ideal (the trial as before)."""
        models = servo_models(ws) if actual is None else (
            tuple(actual) if isinstance(actual, (tuple, list)) else (actual, actual)
        )
        if all(m.is_ideal for m in models) and not ctrl.servo_models:
            return None
        return cls(ctrl, models, q0, dt)

    @property
    def q_meas(self) -> np.ndarray:
        return self.arm.q_meas

    def check(self, t: float) -> bool:
        """True when the command is stopped from now on (the arm left the prediction)."""
        if self.stopped:
            return True
        j = follow_joint(self.arm.q_meas, self.pred.q_clean, self.tol)
        if j >= 0:
            self.stopped = True
            self.stops += 1
            self.stop_message = self.message(t, j, float(self.arm.q_meas[j] - self.pred.q_clean[j]))
        return self.stopped

    def message(self, t: float, j: int, d: float) -> str:
        """The follow check's message (joint j off the prediction by d rad at time t)."""
        return (
            f"t = {t:.3f} s: joint {j} is {d * 1e3:.3g} mrad from where the servo model puts it "
            f"(allowed {self.tol[j] * 1e3:.3g} mrad): the command is stopped"
        )

    def advance(self, q_cmd: np.ndarray) -> None:
        """The arm and the prediction after the new command."""
        self.arm.step(q_cmd)
        self.pred.step(q_cmd)

    def compiled_args(self) -> tuple[Any, ...]:
        """The arrays the compiled loop steps (arm, prediction, tolerance)."""
        a, p = self.arm, self.pred
        return (a.par, a.state, a.ring, a.head, a.rng, a.q_meas, a.q_clean,
                p.par, p.state, p.ring, p.head, p.rng, p.q_meas, p.q_clean, self.tol)

    def meta(self) -> dict[str, Any]:
        return {
            "actual": [servo_to_table(m) for m in self.actual],
            "assumed": [servo_to_table(m) for m in self.assumed],
            "rows": "commanded" if self.commanded else "measured",
            "stops": self.stops,
            "stop_message": self.stop_message,
        }


def idle_servo_args(n: int) -> tuple[Any, ...]:
    """Placeholder arrays for a compiled loop without servos (never stepped)."""
    par = np.zeros((n, N_SP))
    st = np.zeros((n, N_ST))
    ring = np.zeros((n, 1))
    head = np.zeros(1, dtype=np.int64)
    rng = np.ones(1, dtype=np.int64)
    z = np.zeros(n)
    return (par, st, ring, head, rng, z, z.copy(), par.copy(), st.copy(), ring.copy(), head.copy(),
            rng.copy(), z.copy(), z.copy(), z.copy())


def measured_rows(ctrl: Any, q_series: np.ndarray, t_series: np.ndarray) -> dict[str, dict[str, float]]:
    """Every row's worst distance and margin (mm, ``RowExtremes.as_dict``) at the measured
    joints of each step (the controller's buffers are reused: call after the run)."""
    rows = RowExtremes(ctrl.labels)
    ident = np.array([1.0, 0.0, 0.0, 0.0])
    targets = [Pose(np.zeros(3), ident) for _ in range(len(ctrl.robots))]

    class _Res:
        row_table = ctrl._row_table
        active: tuple[str, ...] = ()

        def diagnostics(self) -> dict[str, Any]:
            return self.row_table.diagnostics(self)  # type: ignore[no-any-return]

    res: Any = _Res()
    for k in range(len(t_series)):
        q = np.ascontiguousarray(q_series[k], dtype=np.float64)
        res.states, res.step_buffer = ctrl.backend.assemble(q, float(t_series[k]), targets)
        res.t = float(t_series[k])
        rows.update(res)
    return rows.as_dict()


def measured_poses(ctrl: Any, log: Any) -> None:
    """Overwrite the log's tooltips and shafts with those of its (measured) joints."""
    k = log.k
    for i in range(k):
        s1, s2 = ctrl.states(np.ascontiguousarray(log.q[i], dtype=np.float64))
        log.v3["tip1"][i], log.v3["tip2"][i] = s1.t, s2.t
        log.v3["l1"][i], log.v3["l2"][i] = s1.l, s2.l


def push_run(
    ctrl: Any, ws: Any, model: ServoModel, rng: np.random.Generator, *, seconds: float, dt: float = 1e-3,
    rows_from_measured: bool = False,
) -> dict[str, Any]:
    """The issue's protocol: targets push each tooltip 10-15 mm out in random directions and
    back in 0.3-0.5 s (``Controller.step`` at 1/dt); both arms behind ``model``. The rows
    from the command (``rows_from_measured``: from the measured joints, vfkit before servo
    models). Returns the measured arm's rows (``measured_rows``), the safe stops, the share
    of steps with a joint at its speed limit, the steps the acceleration box was widened and
    the mean tooltip tracking error (mm)."""
    q = ws.q0.copy()
    arm = ServoArm((model, model), tuple(r.n for r in ws.robots), q, dt)
    st = ctrl.states(q)
    home = [s.t.copy() for s in st]
    rot = [s.r.copy() for s in st]
    steps = int(round(seconds / dt))
    qm = np.zeros((steps, len(q)))
    pushes: list[tuple[float, float, list[np.ndarray]]] = []
    t0 = 0.0
    while t0 < seconds:
        dur = float(rng.uniform(0.3, 0.5))
        dirs = [rng.standard_normal(3) for _ in range(2)]
        pushes.append((t0, dur, [d / fla.norm(d) * rng.uniform(0.010, 0.015) for d in dirs]))
        t0 += dur
    stops = pinned = 0
    err = 0.0
    pi = 0
    vmax = ctrl.joint_limits.q_dot_max * (1 - 1e-9)
    for k in range(steps):
        t = k * dt
        while pi + 1 < len(pushes) and t >= pushes[pi + 1][0]:
            pi += 1
        ts, dur, amp = pushes[pi]
        s = math.sin(math.pi * min((t - ts) / dur, 1.0))
        targets = [Pose(home[i] + s * amp[i], rot[i]) for i in range(2)]
        res = ctrl.step(arm.q_meas.copy() if rows_from_measured else q, t, targets)
        stops += res.status != "optimal"
        pinned += int(np.any(np.abs(res.q_dot) >= vmax))
        q = q + dt * res.q_dot
        qm[k] = arm.step(q)
        if k % 10 == 0:
            s1, s2 = ctrl.states(np.ascontiguousarray(qm[k]))
            err += (fla.norm(s1.t - targets[0].t) + fla.norm(s2.t - targets[1].t)) / 2
    rows = measured_rows(ctrl, qm, np.arange(steps) * dt)
    return {
        "rows": rows, "stops": stops, "pinned": pinned / steps, "box_released": ctrl.box_released,
        "mean_tracking_error_mm": err / max(1, (steps + 9) // 10) * 1e3,
    }
