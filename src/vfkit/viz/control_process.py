"""The demo's 1 kHz control loop in its own process, talking to the page through shared memory.

A thread of the web server's process cannot hold 1 kHz: the server's threads keep the GIL
for milliseconds at a time (serialising scene messages, handling the websocket), measured
at 860-880 Hz with ~50 late steps per 1,000 while a page was connected. Here the loop owns a
process (and its GIL); the page's process writes the masters' handles and commands into a
small shared float64 table and reads back q, forces, tooltips, status and loop statistics.

Both directions use a sequence counter (a seqlock): the writer makes it odd, writes, makes
it even; a reader retries until it sees the same even value before and after its copy, so it
never uses a half-written pose.

What the page sets (a dragged handle, numbers typed into the offset boxes) is where the
master should go: the master handle moves there at a hand's pace (at most 0.25 m/s and
3 rad/s), and every master packet passes the same input guard as any master
(``SafetySupervisor``, with the clutch re-anchoring kept in step with it).
"""

from __future__ import annotations

import math
import time
import traceback
from multiprocessing import shared_memory
from typing import Any

import numpy as np
from numba import njit

from vfkit.controller import ControlResult
from vfkit.objectives import Pose
from vfkit.procs import bind_to_parent, raise_from_signal
from vfkit.quat import conj, qmul
from vfkit.safety import GuardConfig
from vfkit.safety.realtime import late_cause, next_release
from vfkit.teleop import default_camera
from vfkit.teleop.cycle import TeleopCycle
from vfkit.userstudy.recorder import LiveTrialRecorder
from vfkit.workspace import build_workspace

#: the shared table (float64 slots)
IN_SEQ = 0
IN_HPOS = 1  # 2 x 3 handle positions (world m)
IN_HWXYZ = 7  # 2 x 4 handle orientations
IN_CLUTCH = 15  # 2
IN_PRESET = 17  # index into the demo's presets (the tuple given to control_main)
IN_RESET = 18  # incremented by each reset request
IN_STOP = 19
OUT_SEQ = 20
OUT_Q = 21  # 12
OUT_T = 33
OUT_FORCES = 34  # 2 x 3 (master frame, N)
OUT_TIPS = 40  # 2 x 3
OUT_STATUS = 46  # index into STATUSES, -1 other
OUT_ACTIVE = 47  # bitmask over the controller's bound and row labels (-1: too many)
OUT_STEPS = 48
OUT_LATE = 49
OUT_SKIPPED = 50
OUT_WALL = 51
OUT_MAX_STEP = 52
OUT_WARM_UP = 53
OUT_READY = 54
OUT_ERROR = 55
OUT_LATE_OVERRUN = 56  # late steps whose own CPU time exceeded the period
OUT_LATE_WAKE = 57  # late steps that woke late or were descheduled (the rest)
OUT_PRIORITY = 58  # 2: SCHED_FIFO, 1: raised nice level, 0: normal
#: a recorded trial (``vfkit study --live``): the page sets IN_TRIAL to the trial's serial
#: number (> 0; 0 = none, or abort the one running) after IN_TRIAL_TIMEOUT (s); the loop
#: starts it from the start pose, records every step (``vfkit.userstudy.recorder``) and,
#: after two loops or the timeout, sends the log through its ``record`` pipe and sets
#: OUT_TRIAL_DONE to the serial. Written as single slots, outside the seqlocks.
IN_TRIAL = 59
IN_TRIAL_TIMEOUT = 60
OUT_TRIAL_DONE = 61
OUT_TRIAL_STEPS = 62  # steps recorded so far in the running trial
OUT_ANGLE = 63  # its angle of R2's tooltip about R1's shaft (rad; 4 pi = two loops)
SIZE = 64

STATUSES = ("optimal", "infeasible", "solver_error", "velocity_limit_violation", "iteration_limit")
DT = 1e-3
#: how fast the master handle follows what the page sets (m/s, rad/s)
HANDLE_SPEED_M_S = 0.25
HANDLE_RATE_RAD_S = 3.0


def write_seq(a: np.ndarray, seq: int, fields: dict[int, Any]) -> None:
    a[seq] += 1.0
    for k, v in fields.items():
        v = np.asarray(v, dtype=float).ravel()
        a[k : k + v.size] = v
    a[seq] += 1.0


def read_seq(a: np.ndarray, seq: int, lo: int, hi: int) -> np.ndarray:
    """A consistent copy of slots lo..hi (the writer is never half-way through)."""
    while True:
        s1 = a[seq]
        if int(s1) % 2 == 0:
            out = a[lo:hi].copy()
            if a[seq] == s1:
                return out
        time.sleep(0)


@njit(cache=True)
def _teleop(h, goal, RT, qc, prev, vel, pose, step, rstep, dt):  # type: ignore[no-untyped-def]
    """One step of the masters (the compiled form of ``_Control._follow`` then
    ``_Control.master_pose`` and the velocity low-pass, per hand): the handles ``h``
    (updated in place) move toward ``goal`` by at most ``step`` (m) and ``rstep`` (rad);
    ``pose[i]`` = the master's position (camera frame) and orientation conj(qc) * h * qc;
    ``vel[i]`` low-passed (20 ms) from the position change since ``prev[i]`` (updated)."""
    for i in range(2):
        o = 3 * i
        d0, d1, d2 = goal[o] - h[o], goal[o + 1] - h[o + 1], goal[o + 2] - h[o + 2]
        n = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if n <= step:
            h[o], h[o + 1], h[o + 2] = goal[o], goal[o + 1], goal[o + 2]
        else:
            f = step / n
            h[o], h[o + 1], h[o + 2] = h[o] + d0 * f, h[o + 1] + d1 * f, h[o + 2] + d2 * f
        r = 6 + 4 * i
        a0, a1, a2, a3 = h[r], h[r + 1], h[r + 2], h[r + 3]
        b0, b1, b2, b3 = goal[r], goal[r + 1], goal[r + 2], goal[r + 3]
        dot = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3
        if dot < 0.0:
            b0, b1, b2, b3, dot = -b0, -b1, -b2, -b3, -dot
        ang = 2.0 * math.acos(min(1.0, abs(dot)))
        w = 1.0 if ang <= rstep else rstep / ang
        u = 1.0 - w
        x0, x1, x2, x3 = u * a0 + w * b0, u * a1 + w * b1, u * a2 + w * b2, u * a3 + w * b3
        nx = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2 + x3 * x3)
        x0, x1, x2, x3 = x0 / nx, x1 / nx, x2 / nx, x3 / nx
        h[r], h[r + 1], h[r + 2], h[r + 3] = x0, x1, x2, x3
        for k in range(3):  # position: R.T @ h
            p = RT[k, 0] * h[o] + RT[k, 1] * h[o + 1] + RT[k, 2] * h[o + 2]
            vel[i, k] = 0.95 * vel[i, k] + 0.05 * ((p - prev[i, k]) / dt)
            prev[i, k] = p
            pose[i, k] = p
        # orientation: conj(qc) * x * qc
        c0, c1, c2, c3 = qc[0], -qc[1], -qc[2], -qc[3]
        y0 = c0 * x0 - c1 * x1 - c2 * x2 - c3 * x3
        y1 = c0 * x1 + c1 * x0 + c2 * x3 - c3 * x2
        y2 = c0 * x2 - c1 * x3 + c2 * x0 + c3 * x1
        y3 = c0 * x3 + c1 * x2 - c2 * x1 + c3 * x0
        e0, e1, e2, e3 = qc[0], qc[1], qc[2], qc[3]
        pose[i, 3] = y0 * e0 - y1 * e1 - y2 * e2 - y3 * e3
        pose[i, 4] = y0 * e1 + y1 * e0 + y2 * e3 - y3 * e2
        pose[i, 5] = y0 * e2 - y1 * e3 + y2 * e0 + y3 * e1
        pose[i, 6] = y0 * e3 + y1 * e2 - y2 * e1 + y3 * e0


def read_seq_or_last(a: np.ndarray, seq: int, lo: int, hi: int, last: np.ndarray) -> np.ndarray:
    """The control loop's read: a consistent copy of slots lo..hi, or ``last`` when the
    writer is half-way through (its sequence number odd, or changed during the copy).

    The loop never waits for the writer: with SCHED_FIFO it would spin on the writer's CPU
    while the writer (a normal thread of the page's process, preempted mid-write) waits for
    that CPU, a priority inversion that cost up to seconds of skipped releases. The inputs
    one period old are used instead; the next period reads the new ones."""
    s1 = a[seq]
    if int(s1) % 2 == 0:
        out = a[lo:hi].copy()
        if a[seq] == s1:
            return out
    return last


def _on_sigterm(signum: int, frame: Any) -> None:
    # unwinds: the shared memory is closed on the way out (never lost in a finalizer)
    raise_from_signal(SystemExit(128 + signum), signum, _on_sigterm)


def control_main(
    shm_name: str, presets: Any, cpu: int | None = None, workspace: Any = None,
    parent_pid: int | None = None, record: Any = None,
) -> None:
    """The control process: the demo's controller, mappings and feedback at 1 kHz
    (pinned to ``cpu`` when given). ``presets``: the demo's conditions (``Preset`` s, the
    page selects one by index); ``workspace``: a ``Workspace`` (None: the infant thorax).
    ``parent_pid``: the demo's process (its ``os.getpid()``); this process ends when that
    one does, however it ends (``vfkit.procs``). ``record``: the sending end of a
    ``multiprocessing.Pipe`` for recorded trials (see IN_TRIAL; None: no trials). Ctrl-C
    is left to the demo, which stops this process through the shared table; SIGTERM
    stops it at once."""
    import os
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    if parent_pid is not None:
        bind_to_parent(parent_pid)
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, AttributeError):
            pass
    shm = shared_memory.SharedMemory(name=shm_name)
    try:
        _run(np.ndarray((SIZE,), dtype=np.float64, buffer=shm.buf), tuple(presets), workspace, record)
    except Exception:  # noqa: BLE001 - reported to the page's process, which stops
        traceback.print_exc()
        a = np.ndarray((SIZE,), dtype=np.float64, buffer=shm.buf)
        a[OUT_ERROR] = 1.0
    finally:
        shm.close()


class _Control:
    """Controller, masters and mappings of one preset (rebuilt on a preset change or reset)."""

    def __init__(
        self, ws: Any, preset: Any, camera: Any, q: np.ndarray, handles: np.ndarray, clutch: np.ndarray
    ) -> None:
        self.camera = camera
        self.tele = TeleopCycle(
            ws=ws, preset=preset, camera=camera, q=q,
            masters=[self.master_pose(handles, i) for i in range(2)], clutch=[bool(c) for c in clutch[:2]],
            supervised=True, guard_config=GuardConfig(),
        )
        self.ctrl, self.sup = self.tele.ctrl, self.tele.sup
        self.masters, self.mappings = self.tele.masters, self.tele.mappings
        labels = self.ctrl.joint_limits.labels + self.ctrl.labels
        self.n_labels = len(labels)
        self.handles = np.array(handles, dtype=float).copy()  # where the masters are now
        self._RT = np.ascontiguousarray(camera.R.T)
        self._qc = np.asarray(camera.rotation, dtype=float).copy()
        # _teleop's state and output: each master's last position, its low-passed velocity
        # (camera frame) and its pose (position, orientation)
        self._prev = np.array([m.position for m in self.masters], dtype=float)
        self._vel = np.zeros((2, 3))
        self._pose = np.zeros((2, 7))

    def master_pose(self, handles: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Handle pose (world) -> master device pose (camera frame)."""
        qc = self.camera.rotation
        pos = handles[IN_HPOS - IN_HPOS + 3 * i : IN_HPOS - IN_HPOS + 3 * i + 3]
        wxyz = handles[IN_HWXYZ - IN_HPOS + 4 * i : IN_HWXYZ - IN_HPOS + 4 * i + 4]
        return self.camera.R.T @ pos, qmul(qmul(conj(qc), wxyz), qc)

    def warm_up(self, q: np.ndarray, steps: int = 1000) -> None:
        states = self.ctrl.states(q)
        hold = [Pose(s.t.copy(), s.r.copy()) for s in states]
        x = q.copy()
        for k in range(steps):
            x = x + DT * self.ctrl.step(x, k * DT, hold).q_dot
        self.ctrl.reset()

    def _follow(self, goal: np.ndarray) -> None:
        """Move the master handles toward what the page set, at a hand's pace (the Python
        reference of ``_teleop``'s first half, which the loop runs; tests/test_user_study.py)."""
        h = self.handles
        for i in range(2):
            p = slice(3 * i, 3 * i + 3)
            d = goal[p] - h[p]
            n = float(np.linalg.norm(d))
            step = HANDLE_SPEED_M_S * DT
            h[p] = goal[p] if n <= step else h[p] + d * (step / n)
            r = slice(6 + 4 * i, 6 + 4 * i + 4)
            a, b = h[r], goal[r]
            if a @ b < 0.0:
                b = -b
            ang = 2.0 * math.acos(min(1.0, abs(float(a @ b))))
            rstep = HANDLE_RATE_RAD_S * DT
            w = 1.0 if ang <= rstep else rstep / ang
            x = (1.0 - w) * a + w * b
            h[r] = x / np.linalg.norm(x)

    def step(self, q: np.ndarray, t: float, handles: np.ndarray, clutch: np.ndarray) -> tuple[Any, Any, Any]:
        """One cycle: the step's ControlResult (its q_dot and status the supervisor's), the
        master forces and the supervisor's output (None when the compiled cycle did it: its
        result and forces are then on that cycle's buffers, for this cycle only)."""
        # _follow, master_pose and the velocity filter in one compiled call (_teleop)
        _teleop(self.handles, np.asarray(handles, dtype=float), self._RT, self._qc, self._prev, self._vel,
                self._pose, HANDLE_SPEED_M_S * DT, HANDLE_RATE_RAD_S * DT, DT)
        for i in range(2):  # in place: the compiled cycle's buffers (TeleopCycle.run)
            m = self.masters[i]
            pose = self._pose[i]
            m.position[:], m.orientation[:], m.velocity[:] = pose[:3], pose[3:], self._vel[i]
            m.clutch = bool(clutch[i])
        cs = self.tele.run(q, t)
        if cs is None:  # the compiled cycle: optimal, its q_dot scaled by the guard's scale
            fast = self.tele.fast
            return fast.result()._replace(q_dot=fast.q_dot), fast.forces, None
        out = cs.supervised
        if out.result is None:  # the supervisor stopped before the controller ran: hold still

            res = ControlResult(out.q_dot, out.status, (), 0.0, 0.0, 0.0, self.ctrl.states(q))
        else:
            res = out.result._replace(q_dot=out.q_dot, status=out.status)
        return res, self.tele.forces(res.states), out


def _realtime_priority() -> str:
    """Best effort: SCHED_FIFO (the loop sleeps most of each period, so RT throttling does
    not apply), else the highest nice level; what was obtained, for the page."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return "SCHED_FIFO 10"
    except (OSError, AttributeError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, -10)
        return "nice -10"
    except (OSError, AttributeError):
        return "normal priority"


def _run(a: np.ndarray, presets: tuple[Any, ...], workspace: Any = None, record: Any = None) -> None:
    ws = workspace or build_workspace()
    camera = default_camera(ws.suture_site)
    q = ws.q0.copy()
    inputs = read_seq(a, IN_SEQ, IN_HPOS, IN_STOP + 1)
    preset_idx = int(inputs[IN_PRESET - IN_HPOS])
    reset_count = inputs[IN_RESET - IN_HPOS]
    preset = presets[preset_idx if 0 <= preset_idx < len(presets) else 0]
    t0 = time.perf_counter()
    ctl = _Control(ws, preset, camera, q, inputs, inputs[IN_CLUTCH - IN_HPOS : IN_CLUTCH - IN_HPOS + 2])
    ctl.warm_up(q)
    warm = time.perf_counter() - t0
    res, f, _ = ctl.step(q, 0.0, inputs, inputs[IN_CLUTCH - IN_HPOS : IN_CLUTCH - IN_HPOS + 2])
    if record is not None:
        _warm_up_recorder(ws, preset, ctl, camera, q, res, f)
    ctl.ctrl.reset()
    _publish_ready(a, q, res, warm)
    late_overrun = late_wake = 0
    cpu_clock = time.thread_time_ns
    period = int(DT * 1e9)
    spin = 150_000
    t_wall0 = time.perf_counter_ns()
    release = t_wall0 + period
    k = steps = late = skipped = 0
    max_step = 0.0
    trial = 0.0  # the serial of the recorded trial running (0: none)
    rec: Any = None
    rec_t0 = 0.0
    while a[IN_STOP] == 0.0:
        remaining = release - time.perf_counter_ns()
        if remaining > spin:
            time.sleep((remaining - spin) * 1e-9)
            continue
        while time.perf_counter_ns() < release:
            pass
        ts = time.perf_counter_ns()
        c0 = cpu_clock()
        inputs = read_seq_or_last(a, IN_SEQ, IN_HPOS, IN_STOP + 1, inputs)
        clutch = inputs[IN_CLUTCH - IN_HPOS : IN_CLUTCH - IN_HPOS + 2]
        new_idx = int(inputs[IN_PRESET - IN_HPOS])
        new_reset = inputs[IN_RESET - IN_HPOS]
        if new_idx != preset_idx or new_reset != reset_count:
            if new_reset != reset_count:
                q = ws.q0.copy()
            preset_idx, reset_count = new_idx, new_reset
            preset = presets[preset_idx if 0 <= preset_idx < len(presets) else 0]
            ctl = _Control(ws, preset, camera, q, inputs, clutch)
        if record is not None and a[IN_TRIAL] != trial:
            trial = float(a[IN_TRIAL])
            rec = None  # a trial stopped by the page (0) or replaced is not kept
            if trial > 0:  # a new trial starts from the start pose, its mappings anchored anew

                q = ws.q0.copy()
                ctl = _Control(ws, preset, camera, q, inputs, clutch)
                rec = LiveTrialRecorder(ws=ws, preset=preset, ctrl=ctl.ctrl, camera=camera,
                                        timeout_s=float(a[IN_TRIAL_TIMEOUT]) or 120.0, dt=DT)
                rec_t0 = time.perf_counter()
        res, f, _ = ctl.step(q, k * DT, inputs, clutch)
        if rec is not None:
            rec.record(q, res, ctl.mappings, ctl.masters, f)
            a[OUT_TRIAL_STEPS] = rec.log.k
            a[OUT_ANGLE] = rec.tracker.total
            if rec.done:  # between trials: the send's late steps are counted, not in a trial
                arrays, meta = rec.finish(wall_s=time.perf_counter() - rec_t0)
                record.send((trial, arrays, meta))
                a[OUT_TRIAL_DONE] = trial
                rec = None
        q = q + DT * res.q_dot
        k += 1
        status = STATUSES.index(res.status) if res.status in STATUSES else -1
        mask = _active_mask(ctl.ctrl.joint_limits.labels + ctl.ctrl.labels, res.active)
        te = time.perf_counter_ns()
        c1 = cpu_clock()
        steps += 1
        max_step = max(max_step, (te - ts) * 1e-9)
        cause = late_cause(release_ns=release, woke_ns=ts, done_ns=te, cpu_ns=c1 - c0, period_ns=period)
        if cause is not None:
            late += 1
            if cause == "overrun":
                late_overrun += 1
            else:  # preempted or woke late: not scheduled in time
                late_wake += 1
        release, missed = next_release(release, period, te)
        skipped += missed
        write_seq(a, OUT_SEQ, {
            OUT_Q: q, OUT_T: k * DT, OUT_FORCES: np.concatenate(f),
            OUT_TIPS: np.concatenate([s.t for s in res.states]), OUT_STATUS: status, OUT_ACTIVE: mask,
            OUT_STEPS: steps, OUT_LATE: late, OUT_SKIPPED: skipped, OUT_WALL: (te - t_wall0) * 1e-9,
            OUT_MAX_STEP: max_step, OUT_LATE_OVERRUN: late_overrun, OUT_LATE_WAKE: late_wake,
        })


def _warm_up_recorder(
    ws: Any, preset: Any, ctl: _Control, camera: Any, q: np.ndarray, res: Any, f: Any
) -> None:
    """A first recorder costs about a second (imports, first calls); paid before the loop
    starts, not at the first trial's start (where it skipped about 1,200 releases)."""
    warm_rec = LiveTrialRecorder(ws=ws, preset=preset, ctrl=ctl.ctrl, camera=camera, timeout_s=0.01, dt=DT)
    warm_rec.record(q, res, ctl.mappings, ctl.masters, f)
    warm_rec.finish(wall_s=DT)


def _publish_ready(a: np.ndarray, q: np.ndarray, res: Any, warm: float) -> None:
    """The start pose, the warm-up time and the scheduling priority, then ready."""
    write_seq(a, OUT_SEQ, {OUT_Q: q, OUT_TIPS: np.concatenate([s.t for s in res.states]), OUT_WARM_UP: warm})
    prio = _realtime_priority()
    a[OUT_PRIORITY] = 2.0 if prio.startswith("SCHED") else 1.0 if prio.startswith("nice") else 0.0
    a[OUT_READY] = 1.0


def _active_mask(labels: Any, active: Any) -> int:
    """The active rows as a bit mask over ``labels`` (-1: more rows than the 52 bits a float
    holds exactly)."""
    if len(labels) > 52:
        return -1
    mask = 0
    for lab in active:
        mask |= 1 << labels.index(lab)
    return mask
