"""The supervised teleoperation cycle as one compiled call (``TeleopCycle.run``): the live
loops' counterpart of the compiled trial (``vfkit.sim.compiled``).

Per cycle, in one numba call on preallocated buffers: both relative mappings
(``numerics.mapping_update``; a clutched master holds its mapping's target), the input
guard's common case (``InputGuard._update_two``: ``fastcheck.check_two`` / ``check_pose``,
the master timeouts, the velocity scale's ramp), the joint state's check, the controller's
compiled step (``kernel.step_solve_entry2``, the entry ``Controller.step`` calls, on the
controller's own buffers), the q_dot checks of ``SafetySupervisor.judge`` (finite, within
the speed limits; scaled) and the master forces (``numerics.feedback_forces``, copied into
the caller's wrench buffers when finite). These are the functions the Python path
(``TeleopCycle.step``) calls, on the same numbers in the same order, so both give the same
bits (``tests/test_fast_cycle.py`` drives both with the same inputs).

Anything unusual goes back to Python at the point where it happens, so every event is
handled and logged as on the Python path: a packet the guard would not take on its fast path
(a rejection, a timeout, a resumption) before anything is changed (the Python path then runs
the whole cycle); a non-finite joint state, or a step the kernel did not solve to an accepted
optimum (a relaxed QP, a safe stop, a q_dot refused), after the guard and the kernel ran
(Python then makes the step's ``ControlResult`` and judges it, ``Controller.kernel_result``
and ``SafetySupervisor.judge``). A clutch being pressed or released, a solver hook, a master
timed out: the Python path.

The Python objects stay the state's owners: the mappings' targets, the masters' position,
orientation and velocity and the guard's held targets are views into this cycle's buffer
(updated in place), bound again (their values copied in) whenever something replaced them;
the anchors are copied in whenever a mapping re-anchored, the guard's limits and the force
feedback's parameters whenever their objects are replaced (they are read once then, not each
cycle); the guard's clocks and scale, the step counters and ``TeleopCycle.states`` are
written back after each call.
"""

from __future__ import annotations

import math
from time import perf_counter as _clock
from typing import Any

import numpy as np
from numba import njit

from vfkit import kernel as kn
from vfkit.controller.result import OPTIMAL, ControlResult, new_result
from vfkit.errors import NonFiniteInputError
from vfkit.objectives import Pose
from vfkit.safety import fastcheck as fc
from vfkit.safety.guard import NON_FINITE_STATE, SupervisedResult
from vfkit.teleop import numerics as tnum

#: what a call ended on (negative: an event for Python; >= 0: done, the bits of the masters
#: whose force was finite and copied into the wrench buffers)
EV_GUARD, EV_STATE, EV_RESULT, EV_PYTHON = -1, -2, -3, -4

# the cycle's float buffer ``cb``: per mapping i at MAP0 + i MAP_SIZE: master anchor (3), slave
# anchor (3), scaling, R (9, row-major), M (16); per mapping i its target (t 3, r 4) at
# TGT0 + 7 i; per master i at MST0 + 10 i: position (3), orientation (4), velocity (3); the
# guard's held target of arm i at HELD0 + 7 i; scratch (14); the forces (2 x 3); the guard's
# limits (quat_norm_tol, max_jump_m, max_jump_rad, timeout_s, stop_time_s) and its new scale;
# the force feedback's parameters; daqp's solve time; then the q_dot to send and the step's q
# (n each)
MA, SA, SC, MR, MM, MAP_SIZE = 0, 3, 6, 7, 16, 32
MAP0 = 0
TGT0 = 2 * MAP_SIZE
MST0 = TGT0 + 14
MST_SIZE = 10
HELD0 = MST0 + 2 * MST_SIZE
SCR0 = HELD0 + 14
FRC0 = SCR0 + 14
GP0 = FRC0 + 6
G_SCALE = GP0 + 5
FP0 = G_SCALE + 1
SOLVE_S = FP0 + 6
BASE = SOLVE_S + 1


@njit(cache=True)
def _take(cb, src, dst, n):  # type: ignore[no-untyped-def]
    for i in range(n):
        cb[dst + i] = cb[src + i]


@njit(cache=True)
def _guard(cb, fresh1, fresh2, now, last1, last2):  # type: ignore[no-untyped-def]
    """InputGuard._update_two on the mapped packets: True when it takes them (the held
    targets then updated), False (nothing changed) when its general path must run."""
    tol, mj, mr, timeout = cb[GP0], cb[GP0 + 1], cb[GP0 + 2], cb[GP0 + 3]
    p1, p2, h1, h2, s = TGT0, TGT0 + 7, HELD0, HELD0 + 7, SCR0
    if fresh1 and fresh2:
        if not fc.check_two(
            cb[p1 : p1 + 3], cb[p1 + 3 : p1 + 7], cb[h1 : h1 + 3], cb[h1 + 3 : h1 + 7],
            cb[p2 : p2 + 3], cb[p2 + 3 : p2 + 7], cb[h2 : h2 + 3], cb[h2 + 3 : h2 + 7], tol, mj, mr,
            cb[s : s + 3], cb[s + 3 : s + 7], cb[s + 7 : s + 10], cb[s + 10 : s + 14],
        ):
            return False
        _take(cb, s, h1, 14)
    elif not fresh1 and not fresh2:
        if now - last1 > timeout or now - last2 > timeout:
            return False
    else:
        p, h, quiet = (p1, h1, last2) if fresh1 else (p2, h2, last1)
        if now - quiet > timeout:
            return False
        code, _ = fc.check_pose(
            cb[p : p + 3], cb[p + 3 : p + 7], cb[h : h + 3], cb[h + 3 : h + 7], tol, mj, mr,
            cb[s : s + 3], cb[s + 3 : s + 7],
        )
        if code != 0:
            return False
        _take(cb, s, h, 7)
    return True


@njit(cache=True)
def cycle_entry(  # type: ignore[no-untyped-def]
    cb, ci, slots, ib, fb, q, S, now, fresh1, fresh2, clutch1, clutch2, last1, last2, last_time, scale,
    bound, w1, w2,
):
    """One supervised cycle (see the module's docstring); returns EV_* or the force bits.
    ``ci``: the kernel's (code, exitflag, iterations, active mask)."""
    n = q.shape[0]
    for i in range(2):  # TeleopCycle.targets / SafetySupervisor.follow_mappings
        if not (clutch1 if i == 0 else clutch2):
            m, d, t = MAP0 + i * MAP_SIZE, MST0 + i * MST_SIZE, TGT0 + 7 * i
            tnum.mapping_update(
                cb[m + MA : m + MA + 3], cb[m + SA : m + SA + 3], cb[m + SC],
                cb[m + MR : m + MR + 9].reshape((3, 3)), cb[m + MM : m + MM + 16].reshape((4, 4)),
                cb[d : d + 3], cb[d + 3 : d + 7], cb[t : t + 3], cb[t + 3 : t + 7],
            )
    if not _guard(cb, fresh1, fresh2, now, last1, last2):
        return EV_GUARD
    dt = now - last_time
    if scale != 1.0:  # (1.0 + a rate >= 0, capped at 1.0, is 1.0)
        scale = min(1.0, scale + max(0.0, dt) / cb[GP0 + 4])
    cb[G_SCALE] = scale
    if not fc.all_finite(q):
        return EV_STATE
    qb = cb[BASE + n : BASE + 2 * n]
    for j in range(n):
        qb[j] = q[j]
    h1, h2 = HELD0, HELD0 + 7
    code, exitflag, iterations, mask, solve_s = kn.step_solve_entry2(
        slots, ib, fb, qb, now, S, cb[h1 : h1 + 3], cb[h1 + 3 : h1 + 7], cb[h2 : h2 + 3], cb[h2 + 3 : h2 + 7]
    )
    ci[0], ci[1], ci[2], ci[3] = code, exitflag, iterations, mask
    cb[SOLVE_S] = solve_s
    if code != 0:
        return EV_RESULT
    x0 = slots[kn.L_X]
    x = fb[x0 : x0 + n]
    finite, _, excess = fc.q_dot_excess(x, bound)
    if not finite or excess > 0.0:
        return EV_RESULT
    for j in range(n):
        cb[BASE + j] = x[j] if scale == 1.0 else x[j] * scale
    F = cb[FRC0 : FRC0 + 6].reshape((2, 3))
    st, sl = kn.S_T, kn.S_L
    d1, d2, m2 = MST0 + 7, MST0 + MST_SIZE + 7, MAP_SIZE
    tnum.feedback_forces(
        cb[TGT0 : TGT0 + 3], cb[TGT0 + 7 : TGT0 + 10], S[0, st : st + 3], S[1, st : st + 3],
        S[0, sl : sl + 3], cb[d1 : d1 + 3], cb[d2 : d2 + 3], cb[MR : MR + 9].reshape((3, 3)),
        cb[m2 + MR : m2 + MR + 9].reshape((3, 3)), cb[SC], cb[m2 + SC], cb[FP0], cb[FP0 + 1],
        cb[FP0 + 2], cb[FP0 + 3] != 0.0, cb[FP0 + 4], cb[FP0 + 5], F,
    )
    bits = 0
    for a in range(2):
        w = w1 if a == 0 else w2
        if math.isfinite(F[a, 0]) and math.isfinite(F[a, 1]) and math.isfinite(F[a, 2]):
            w[0], w[1], w[2] = F[a, 0], F[a, 1], F[a, 2]
            bits |= 1 << a
    return bits


class FastCycle:
    """The compiled cycle's buffers for one supervised ``TeleopCycle`` (two arms, the
    controller's fused compiled step), and the Python around its one call."""

    def __init__(self, tele: Any) -> None:
        self.tele = tele
        self.ctrl = ctrl = tele.ctrl
        self.sup = sup = tele.sup
        self.guard = sup.guard
        n = self.n = ctrl.n
        self.cb = cb = np.zeros(BASE + 2 * n)
        self.ci = np.zeros(4, dtype=np.int64)
        self.bufs = ctrl.buffers
        self.S = np.zeros(ctrl.buffers.S_shape)
        #: the q_dot to send after a cycle done here (the guard's scale applied)
        self.q_dot = cb[BASE : BASE + n]
        self.q = cb[BASE + n : BASE + 2 * n]
        #: the arm states of the last cycle done here (views into its state buffer)
        self.states = ctrl.backend.kernel_states(self.q, self.S)
        F = cb[FRC0 : FRC0 + 6].reshape((2, 3))
        #: the master forces of the last cycle done here (N, master frame)
        self.forces = (F[0], F[1])
        self._wrench = (np.zeros(3), np.zeros(3))
        self._tp = [cb[TGT0 + 7 * i : TGT0 + 7 * i + 3] for i in range(2)]
        self._tr = [cb[TGT0 + 7 * i + 3 : TGT0 + 7 * i + 7] for i in range(2)]
        m = [MST0 + MST_SIZE * i for i in range(2)]
        self._mp = [cb[o : o + 3] for o in m]
        self._mo = [cb[o + 3 : o + 7] for o in m]
        self._mv = [cb[o + 7 : o + 10] for o in m]
        self._held = [Pose(cb[HELD0 + 7 * i : HELD0 + 7 * i + 3], cb[HELD0 + 7 * i + 3 : HELD0 + 7 * i + 7])
                      for i in range(2)]
        self._seen: tuple[Any, ...] = ()
        #: the time of the last cycle done here, and which of its forces were finite (bits)
        self.t = math.nan
        self.bits = 0
        self.bind()

    def bind(self) -> None:
        """Copy the Python objects' state in and make their arrays this buffer's views again
        (after anything replaced them: the Python path, a re-anchoring, a new master pose)."""
        cb, tele = self.cb, self.tele
        seen: list[Any] = []
        for i, (mp, dev, arm) in enumerate(zip(tele.mappings, tele.masters, self.guard._arms)):  # noqa: SLF001
            o = MAP0 + i * MAP_SIZE
            cb[o + MA : o + MA + 3] = mp.master_anchor_p
            cb[o + SA : o + SA + 3] = mp.slave_anchor_p
            cb[o + SC] = mp.scaling
            cb[o + MR : o + MR + 9] = np.asarray(mp._R, dtype=float).ravel()  # noqa: SLF001
            cb[o + MM : o + MM + 16] = np.asarray(mp._M, dtype=float).ravel()  # noqa: SLF001
            seen += [mp._M, mp.master_anchor_p, mp.slave_anchor_p]  # noqa: SLF001
            for view, obj, name in (
                (self._tp[i], mp, "target_position"), (self._tr[i], mp, "target_rotation"),
                (self._mp[i], dev, "position"), (self._mo[i], dev, "orientation"),
                (self._mv[i], dev, "velocity"),
            ):
                cur = getattr(obj, name)
                if cur is not view:
                    view[:] = cur
                    setattr(obj, name, view)
            held = self._held[i]
            if arm.target is not held:
                held.t[:], held.r[:] = arm.target.t, arm.target.r
                arm.target = held
        g = self.guard.config
        cb[GP0 : GP0 + 5] = (g.quat_norm_tol, g.max_jump_m, g.max_jump_rad, g.timeout_s, g.stop_time_s)
        f = tele.feedback
        guide = 1.0 if f.guidance else 0.0
        cb[FP0 : FP0 + 6] = (f.eta_f, f.eta_v, f.gamma, guide, f.r_guide_m, f.force_limit_n)
        self._seen = (*seen, g, f)

    def _bound(self) -> bool:
        """The Python objects still hold this buffer's views and the anchors copied in."""
        (m1, m2), (d1, d2) = self.tele.mappings, self.tele.masters
        a1, a2 = self.guard._arms  # noqa: SLF001
        s = self._seen
        tp, tr, mp, mo, mv, h = self._tp, self._tr, self._mp, self._mo, self._mv, self._held
        return (
            m1._M is s[0] and m1.master_anchor_p is s[1] and m1.slave_anchor_p is s[2]  # noqa: SLF001
            and m2._M is s[3] and m2.master_anchor_p is s[4] and m2.slave_anchor_p is s[5]  # noqa: SLF001
            and self.guard.config is s[6] and self.tele.feedback is s[7]
            and m1.target_position is tp[0] and m1.target_rotation is tr[0]
            and m2.target_position is tp[1] and m2.target_rotation is tr[1]
            and d1.position is mp[0] and d1.orientation is mo[0] and d1.velocity is mv[0]
            and d2.position is mp[1] and d2.orientation is mo[1] and d2.velocity is mv[1]
            and a1.target is h[0] and a2.target is h[1]
        )

    def cycle(self, q: Any, t: float, fresh: Any, wrench: Any) -> int:
        """One cycle here when it can be (EV_PYTHON: it cannot; nothing was changed)."""
        tele, ctrl, guard = self.tele, self.ctrl, self.guard
        (m1, m2), (d1, d2) = tele.mappings, tele.masters
        a1, a2 = guard._arms  # noqa: SLF001
        c1, c2 = d1.clutch, d2.clutch
        if (
            c1 != m1._clutched or c2 != m2._clutched or a1.timed_out or a2.timed_out  # noqa: SLF001
            or ctrl.solver_hook is not None or type(q) is not np.ndarray or q.dtype is not _F64
            or q.shape != self.q.shape or not q.flags.c_contiguous
        ):
            return EV_PYTHON
        if not self._bound():
            self.bind()
        f1, f2 = (True, True) if fresh is None else fresh
        now = float(t)
        scale = guard._scale  # noqa: SLF001
        w1, w2 = self._wrench if wrench is None else wrench
        b = self.bufs
        r: int = cycle_entry(
            self.cb, self.ci, b.slots, b.ib, b.fb, q, self.S, now, bool(f1), bool(f2), bool(c1), bool(c2),
            a1.last_packet_s, a2.last_packet_s, guard._last_time, scale, self.sup._q_dot_bound, w1, w2,  # noqa: SLF001
        )
        if r == EV_GUARD:
            return r
        # the guard took the packets: its state as _update_two leaves it
        if f1:
            a1.last_packet_s = now
        if f2:
            a2.last_packet_s = now
        guard._last_time = now  # noqa: SLF001
        if scale != 1.0:
            guard._scale = float(self.cb[G_SCALE])  # noqa: SLF001
        sup = self.sup
        sup.steps += 1
        sup._n_before = sup.log.total  # noqa: SLF001
        m1.reanchored = m2.reanchored = False
        if r >= 0:
            ctrl._step_index += 1  # noqa: SLF001
            tele.states = self.states
            self.t, self.bits = now, r
        return r

    def finish(self, r: int, q: Any, t: float, t0: float) -> Any:
        """The SupervisedResult of a cycle that ended on EV_STATE or EV_RESULT, as the Python
        path makes it from there (``SafetySupervisor.control`` / ``judge``)."""
        sup, guard, now = self.sup, self.guard, float(t)
        scale = guard._scale  # noqa: SLF001
        if r == EV_STATE:
            return sup.control(q, now, guard.targets, scale)
        ci = self.ci
        out = (int(ci[0]), int(ci[1]), int(ci[2]), int(ci[3]), float(self.cb[SOLVE_S]))
        targets = [Pose(p.t.copy(), p.r.copy()) for p in guard.targets]
        try:
            res = self.ctrl.kernel_result(q, now, targets, self.S.copy(), out, t0, _clock())
        except NonFiniteInputError as exc:  # as SafetySupervisor.control
            return sup._stop(now, NON_FINITE_STATE, str(exc), scale, None)  # noqa: SLF001
        return sup.judge(now, res, scale)

    def supervised(self) -> Any:
        """The SupervisedResult of the last cycle done here, on copies of its buffers (for the
        ROS 2 node's diagnostics, which read it over the next cycles)."""
        return SupervisedResult(self.q_dot.copy(), OPTIMAL, self.guard._scale, self.result(copy=True), [])  # noqa: SLF001

    def result(self, *, copy: bool = False) -> ControlResult:
        """The ControlResult of the last cycle done here (``Controller.kernel_result``'s, its
        q_dot not scaled); with ``copy`` on its own copies of the state buffer and q, else on
        this cycle's buffers (which the next cycle changes)."""
        ctrl = self.ctrl
        mask = int(self.ci[3])
        active = ctrl._active_by_mask.get(mask) if mask >= 0 else None  # noqa: SLF001
        if active is None:
            active = ctrl._active(ctrl._lam)  # noqa: SLF001
            if mask >= 0 and len(ctrl._active_by_mask) < 4096:  # noqa: SLF001
                ctrl._active_by_mask[mask] = active  # noqa: SLF001
        S, q = (self.S.copy(), self.q.copy()) if copy else (self.S, self.q)
        states = ctrl.backend.kernel_states(q, S) if copy else self.states
        solve_s = float(self.cb[SOLVE_S])
        return new_result(  # type: ignore[no-any-return]
            ControlResult, q_dot=ctrl._x.copy() if copy else ctrl._x, status=OPTIMAL, active=active,  # noqa: SLF001
            state_time_s=0.0, build_time_s=0.0, solve_time_s=solve_s, states=states,
            iterations=int(self.ci[2]), message="", relaxed=(), t=self.t, row_table=ctrl._row_table,  # noqa: SLF001
            step_buffer=S,
        )


_F64 = np.dtype(np.float64)
