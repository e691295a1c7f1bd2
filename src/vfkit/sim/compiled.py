"""The simulated millisecond as one compiled call (docs/controller.md, "The compiled trial").

``run_trial`` with a simulated operator and the compiled controller runs its steps here, a
block of up to ``BLOCK_STEPS`` steps per call: per step the operator model
(``numerics.operator_step``), both relative mappings
(``vfkit.teleop.numerics.mapping_update``), the control step
(``kernel.step_solve_entry2``: rows, objective, daqp's C solve, acceptance), the angle
about R1's shaft, the master forces (``vfkit.teleop.numerics.feedback_forces``), the log
row, the Euler step
and the joint-limit check. These are the functions the Python path calls, called in the
same order on the same numbers, so both paths give the same bits (``tests/test_sim.py``
compares them on every logged series).

A block returns to Python when the trial ends (its steps, or two loops completed), after
``BLOCK_STEPS`` steps (so Ctrl-C and SIGTERM are seen within a few tens of milliseconds),
and at a step whose QP the kernel did not solve to an accepted optimum: Python then makes
that step's ``ControlResult`` as ``Controller.step`` does (the relaxed QP, a safe stop),
and ``finish_step`` ends the step in compiled code with its q_dot.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vfkit import kernel as kn
from vfkit.controller.servo import servo_step
from vfkit.kernel import codes
from vfkit.objectives import Pose
from vfkit.sim import numerics
from vfkit.sim.servo import follow_joint, idle_servo_args
from vfkit.teleop import numerics as tnum
from vfkit.teleop.master import RelativeMapping

#: steps per compiled call at most
BLOCK_STEPS = 1000
#: what a block ended on
EV_END, EV_DONE, EV_KERNEL = 0, 1, 2

# trial scalars (float vector ``ts``)
TS_DT, TS_ANGLE, TS_PREV, TS_COMPLETION, TS_JLMAX, TS_STOP, TS_SERVO, TS_STOPPED, TS_STOP_DEV = range(9)
N_TS = 9
#: ts[TS_SERVO]: no servo (the arm is the command), rows from the command, rows from the
#: measured joints (``vfkit.sim.servo``)
SERVO_OFF, SERVO_COMMANDED, SERVO_MEASURED = 0.0, 1.0, 2.0
# trial counters (int vector ``ti``): joint-limit excess steps, non-finite outputs, the
# steps the block solved, the step it handed back (code, exitflag, iterations)
(TI_JL, TI_NONFINITE, TI_SOLVED, TI_CODE, TI_EXITFLAG, TI_ITER,
 TI_STOPS, TI_STOP_JOINT, TI_STOP_STEP) = range(9)
N_TI = 9
# feedback parameters (float vector ``fpar``)
FP_ETA_F, FP_ETA_V, FP_GAMMA, FP_GUIDANCE, FP_R_GUIDE, FP_F_MAX = range(6)
N_FP = 6
# mapping data (float vector ``mp``, per mapping i at i * MP_SIZE): master anchor (3),
# slave anchor (3), scaling, R (9, row-major), M (16, row-major), master orientation (4)
MP_MA, MP_SA, MP_SC, MP_R, MP_M, MP_OR = 0, 3, 6, 7, 16, 32
MP_SIZE = 36


@njit(cache=True)
def _front(k, ts, ti, op_lay, op_buf, mp, slots, ib, fb, q, S, tg, sv):  # type: ignore[no-untyped-def]
    """Operator, mappings and the control step of step k; returns the kernel's code.
    tg: 2 x 7 target poses (t, r) written here; the rows from the measured joints sv[5]
    when ts[TS_SERVO] says so, and no acceleration box once the command is stopped."""
    dt = ts[TS_DT]
    t = k * dt
    m2 = mp[MP_SIZE : 2 * MP_SIZE]
    numerics.operator_entry(
        k, op_lay, op_buf, m2[MP_MA : MP_MA + 3], m2[MP_SA : MP_SA + 3], m2[MP_SC],
        m2[MP_M : MP_M + 16].reshape((4, 4)),
    )
    o_pos, o_or2 = op_lay[numerics.OB_MPOS], op_lay[numerics.OB_MORIENT2]
    for i in range(2):
        m = mp[i * MP_SIZE : (i + 1) * MP_SIZE]
        orient = m[MP_OR : MP_OR + 4] if i == 0 else op_buf[o_or2 : o_or2 + 4]
        tnum.mapping_update(
            m[MP_MA : MP_MA + 3], m[MP_SA : MP_SA + 3], m[MP_SC], m[MP_R : MP_R + 9].reshape((3, 3)),
            m[MP_M : MP_M + 16].reshape((4, 4)), op_buf[o_pos + 3 * i : o_pos + 3 * i + 3], orient,
            tg[i, 0:3], tg[i, 3:7],
        )
    if ts[TS_STOPPED] != 0.0:  # Controller.reset: no previous step, the command standing still
        p0 = slots[kn.L_PREV]
        fb[p0] = 0.0
        for j in range(q.shape[0]):
            fb[p0 + 2 + j] = 0.0
    qr = sv[5] if ts[TS_SERVO] == SERVO_MEASURED else q
    code, exitflag, iterations, _, _ = kn.step_solve_entry2(
        slots, ib, fb, qr, t, S, tg[0, 0:3], tg[0, 3:7], tg[1, 0:3], tg[1, 3:7]
    )
    ti[TI_CODE], ti[TI_EXITFLAG], ti[TI_ITER] = code, exitflag, iterations
    return code


@njit(cache=True)
def _log_mask(slots, fb):  # type: ignore[no-untyped-def]
    """The log's active mask of an optimal step (``loop.active_mask``): bit j for row j with
    |lam| > active_tol, bit 62 for any active joint bound."""
    n, m = slots[kn.L_N], slots[kn.L_M]
    tol = fb[slots[kn.L_ACTIVE_TOL]]
    lam0 = slots[kn.L_LAM]
    mask = 0
    for i in range(n + m):
        if abs(fb[lam0 + i]) > tol:
            mask |= (1 << 62) if i < n else (1 << (i - n))
    return mask


@njit(cache=True)
def finish_step(  # type: ignore[no-untyped-def]
    k, ts, ti, op_lay, op_buf, mp, fpar, ref, S, tg, q, q_dot, status, mask, q_min, q_max,
    log_t, log_angle, log_status, log_active, log_q, log_vec, sv,
):
    """The rest of step k after its control step (q_dot, status code, active mask): the angle,
    the master forces, the follow check, the log row, the Euler step, the servos, the joint
    limits, completion. Returns True when two loops are completed and the trial stops there."""
    dt = ts[TS_DT]
    t = k * dt
    s1, s2 = kn.S_T, kn.S_L
    # AngleTracker.update
    a = tnum.angle_of(ref, S[0, s1 : s1 + 3], S[0, s2 : s2 + 3], S[1, s1 : s1 + 3])
    da = a - ts[TS_PREV]
    da = (da + math.pi) % (2 * math.pi) - math.pi
    ts[TS_ANGLE] += da
    ts[TS_PREV] = a
    angle = ts[TS_ANGLE]
    # ForceFeedback.forces: into the operator's force slot (felt at the next step)
    o_f, o_pos, o_vel = op_lay[numerics.OB_FORCES], op_lay[numerics.OB_MPOS], op_lay[numerics.OB_MVEL]
    F = op_buf[o_f : o_f + 6].reshape((2, 3))
    tnum.feedback_forces(
        tg[0, 0:3], tg[1, 0:3], S[0, s1 : s1 + 3], S[1, s1 : s1 + 3], S[0, s2 : s2 + 3],
        op_buf[o_vel : o_vel + 3], op_buf[o_vel + 3 : o_vel + 6],
        mp[MP_R : MP_R + 9].reshape((3, 3)), mp[MP_SIZE + MP_R : MP_SIZE + MP_R + 9].reshape((3, 3)),
        mp[MP_SC], mp[MP_SIZE + MP_SC], fpar[FP_ETA_F], fpar[FP_ETA_V], fpar[FP_GAMMA],
        fpar[FP_GUIDANCE] != 0.0, fpar[FP_R_GUIDE], fpar[FP_F_MAX], F,
    )
    # TrialServo.check
    servo = ts[TS_SERVO] != SERVO_OFF
    if servo and ts[TS_STOPPED] == 0.0:
        j = follow_joint(sv[5], sv[13], sv[14])
        if j >= 0:
            ts[TS_STOPPED] = 1.0
            ti[TI_STOPS] += 1
            ti[TI_STOP_JOINT] = j
            ti[TI_STOP_STEP] = k
            ts[TS_STOP_DEV] = sv[5][j] - sv[13][j]
    stopped = servo and ts[TS_STOPPED] != 0.0
    # TrialLog.record_step: tip1, tip2, l1, l2, target1, target2, master1, master2, F1, F2
    log_t[k] = t
    log_angle[k] = angle
    log_status[k] = 2 if stopped else status
    log_active[k] = mask
    qlog = sv[5] if servo else q
    for j in range(q.shape[0]):
        log_q[k, j] = qlog[j]
    for i in range(3):
        log_vec[k, 0, i] = S[0, s1 + i]
        log_vec[k, 1, i] = S[1, s1 + i]
        log_vec[k, 2, i] = S[0, s2 + i]
        log_vec[k, 3, i] = S[1, s2 + i]
        log_vec[k, 4, i] = tg[0, i]
        log_vec[k, 5, i] = tg[1, i]
        log_vec[k, 6, i] = op_buf[o_pos + i]
        log_vec[k, 7, i] = op_buf[o_pos + 3 + i]
        log_vec[k, 8, i] = F[0, i]
        log_vec[k, 9, i] = F[1, i]
    # the Euler step (a non-finite q_dot, never accepted by the kernel, counted and zeroed)
    finite = True
    for j in range(q.shape[0]):
        if not math.isfinite(q_dot[j]):
            finite = False
    if not finite:
        ti[TI_NONFINITE] += 1
    for j in range(q.shape[0]):
        q[j] = q[j] + dt * (q_dot[j] if finite and not stopped else 0.0)
    if servo:  # TrialServo.advance
        servo_step(sv[0], sv[1], sv[2], sv[3], sv[4], q, sv[5], sv[6])
        servo_step(sv[7], sv[8], sv[9], sv[10], sv[11], q, sv[12], sv[13])
    jl = tnum.limit_excess(q, q_min, q_max)
    if jl > 0.0:
        ti[TI_JL] += 1
        ts[TS_JLMAX] = max(ts[TS_JLMAX], jl)
    # the view the operator sees at the next step
    o_v = op_lay[numerics.OB_VIEW]
    for i in range(3):
        op_buf[o_v + i] = S[0, s1 + i]
        op_buf[o_v + 3 + i] = S[0, s2 + i]
        op_buf[o_v + 6 + i] = S[1, s1 + i]
    op_buf[o_v + 9] = angle
    if math.isnan(ts[TS_COMPLETION]) and abs(angle) >= 4.0 * math.pi:
        ts[TS_COMPLETION] = t
        if ts[TS_STOP] != 0.0:
            return True
    return False


@njit(cache=True)
def run_block(  # type: ignore[no-untyped-def]
    k0, k_end, ts, ti, op_lay, op_buf, mp, fpar, ref, slots, ib, fb, q, S, tg, q_min, q_max,
    log_t, log_angle, log_status, log_active, log_q, log_vec, sv,
):
    """Steps k0 .. k_end - 1 while each is solved; returns (the next step, event).

    EV_KERNEL: step k's control step was not an accepted optimum (``ti[TI_CODE]``): its
    operator, mappings and kernel call are done, the rest is Python's (then ``finish_step``)."""
    n, x0 = slots[kn.L_N], slots[kn.L_X]
    for k in range(k0, k_end):
        if _front(k, ts, ti, op_lay, op_buf, mp, slots, ib, fb, q, S, tg, sv) != codes.OPTIMAL:
            return k, EV_KERNEL
        ti[TI_SOLVED] += 1
        done = finish_step(
            k, ts, ti, op_lay, op_buf, mp, fpar, ref, S, tg, q, fb[x0 : x0 + n], 0, _log_mask(slots, fb),
            q_min, q_max, log_t, log_angle, log_status, log_active, log_q, log_vec, sv,
        )
        if done:
            return k + 1, EV_DONE
    return k_end, EV_END


def mapping_vector(mappings: tuple[RelativeMapping, RelativeMapping], orientation1: np.ndarray) -> np.ndarray:
    """The ``mp`` vector of two RelativeMappings (unclutched, their anchors fixed) and
    master 1's orientation (master 2's is the operator's)."""
    mp = np.zeros(2 * MP_SIZE)
    for i, m in enumerate(mappings):
        v = mp[i * MP_SIZE : (i + 1) * MP_SIZE]
        v[MP_MA : MP_MA + 3] = m.master_anchor_p
        v[MP_SA : MP_SA + 3] = m.slave_anchor_p
        v[MP_SC] = m.scaling
        v[MP_R : MP_R + 9] = m._R.ravel()
        v[MP_M : MP_M + 16] = m._M.ravel()
    mp[MP_OR : MP_OR + 4] = orientation1
    return mp


class CompiledSteps:
    """The compiled steps of one ``run_trial`` (its controller, masters, operator and log)."""

    def __init__(self, ctrl, tele, op, log, tracker, q, F, dt: float, stop: bool, sv=None) -> None:  # type: ignore[no-untyped-def]
        self.ctrl, self.log = ctrl, log
        #: the trial's servos (``vfkit.sim.servo.TrialServo``; None: the arm is the command)
        self.servo = sv
        d1 = tele.masters[0]
        fb = tele.feedback
        self.ts = np.zeros(N_TS)
        self.ts[TS_DT] = dt
        self.ts[TS_ANGLE] = tracker.total
        self.ts[TS_PREV] = tracker.prev
        self.ts[TS_COMPLETION] = math.nan
        self.ts[TS_STOP] = 1.0 if stop else 0.0
        if sv is None:
            self.sv = idle_servo_args(len(q))
        else:
            self.sv = sv.compiled_args()
            self.ts[TS_SERVO] = SERVO_COMMANDED if sv.commanded else SERVO_MEASURED
        self.ti = np.zeros(N_TI, dtype=np.int64)
        self.fpar = np.array(
            [fb.eta_f, fb.eta_v, fb.gamma, 1.0 if fb.guidance else 0.0, fb.r_guide_m, fb.force_limit_n]
        )
        self.mp = mapping_vector(tele.mappings, np.asarray(d1.orientation, dtype=float))
        self.ref = np.ascontiguousarray(tracker.ref, dtype=np.float64)
        self.q = np.array(q, dtype=np.float64)
        self.S = np.zeros(ctrl.buffers.S_shape)
        self.tg = np.zeros((2, 7))
        self.q_min = np.ascontiguousarray(ctrl.joint_limits.q_min, dtype=np.float64)
        self.q_max = np.ascontiguousarray(ctrl.joint_limits.q_max, dtype=np.float64)
        self.op_lay, self.op_buf = op._lay, op._buf
        # what op.step would copy in at step 0: the view, the forces, the masters' state
        states = ctrl.states(self.q)
        v = op._view
        v[0:3], v[3:6], v[6:9], v[9] = states[0].t, states[0].l, states[1].t, tracker.total
        op._forces[0], op._forces[1] = F[0], F[1]
        for i, m in enumerate(tele.masters):
            op._mpos[i], op._mvel[i] = m.position, m.velocity
        self._solved = 0

    @classmethod
    def make(cls, ctrl, tele, op, log, tracker, q, F, dt: float, stop: bool, sv=None) -> CompiledSteps | None:  # type: ignore[no-untyped-def]
        """The compiled steps of this set-up, or None where it needs the Python path: not the
        compiled fused step, a solver hook, not two arms, more than 62 rows (the log's active
        mask), a row labelled like a joint bound, a master clutched or a mapping in clutch."""
        if not (ctrl.fused and ctrl.solver_hook is None and len(ctrl.robots) == 2 and ctrl.m <= 62):
            return None
        if any(lab.startswith("joint.") for lab in ctrl.labels) or tracker.prev is None:
            return None
        if any(m.clutch for m in tele.masters) or any(mp._clutched for mp in tele.mappings):
            return None
        return cls(ctrl, tele, op, log, tracker, q, F, dt, stop, sv)

    def _logs(self) -> tuple[np.ndarray, ...]:
        lg = self.log
        return lg.t, lg.angle, lg.status, lg.active, lg.q, lg._step_block

    def _count(self) -> None:
        solved = int(self.ti[TI_SOLVED])
        self.ctrl._step_index += solved - self._solved
        self._solved = solved

    def block(self, k: int, n: int) -> tuple[int, int]:
        """Steps from k until an event, at most BLOCK_STEPS of them; (next step, event)."""
        c = self.ctrl
        k_next, event = run_block(  # type: ignore[call-arg]
            k, min(n, k + BLOCK_STEPS), self.ts, self.ti, self.op_lay, self.op_buf, self.mp, self.fpar,
            self.ref, c.buffers.slots, c.buffers.ib, c.buffers.fb, self.q, self.S, self.tg, self.q_min,
            self.q_max, *self._logs(), self.sv,
        )
        self.log.k = int(k_next)
        self._count()
        return int(k_next), int(event)

    def kernel_result(self, k: int):  # type: ignore[no-untyped-def]
        """The ControlResult of step k, handed back by the block (Controller.kernel_result)."""
        tg = self.tg
        targets = (Pose(tg[0, 0:3].copy(), tg[0, 3:7].copy()), Pose(tg[1, 0:3].copy(), tg[1, 3:7].copy()))
        out = (int(self.ti[TI_CODE]), int(self.ti[TI_EXITFLAG]), int(self.ti[TI_ITER]), -1, 0.0)
        t = k * self.ts[TS_DT]
        return self.ctrl.kernel_result(self.q.copy(), t, targets, self.S.copy(), out, 0.0, 0.0)

    def finish(self, k: int, q_dot: np.ndarray, status: int, mask: int) -> bool:
        """The rest of step k with the q_dot of its ControlResult; True when the trial stops."""
        done = finish_step(  # type: ignore[call-arg]
            k, self.ts, self.ti, self.op_lay, self.op_buf, self.mp, self.fpar, self.ref, self.S, self.tg,
            self.q, np.ascontiguousarray(q_dot, dtype=np.float64), status, mask, self.q_min, self.q_max,
            *self._logs(), self.sv,
        )
        self.log.k = k + 1
        return bool(done)

    def sync_servo(self) -> None:
        """The follow check's outcome into the ``TrialServo`` (its message as Python's)."""
        sv = self.servo
        if sv is None or self.ti[TI_STOPS] == 0 or sv.stopped:
            return
        j, k = int(self.ti[TI_STOP_JOINT]), int(self.ti[TI_STOP_STEP])
        sv.stopped, sv.stops = True, int(self.ti[TI_STOPS])
        sv.stop_message = sv.message(k * self.ts[TS_DT], j, float(self.ts[TS_STOP_DEV]))

    def results(self) -> tuple[np.ndarray, float | None, int, float, int]:
        """(q, completion time or None, joint-limit steps, worst excess, non-finite outputs)."""
        c = float(self.ts[TS_COMPLETION])
        return (
            self.q.copy(), None if math.isnan(c) else c, int(self.ti[TI_JL]), float(self.ts[TS_JLMAX]),
            int(self.ti[TI_NONFINITE]),
        )
