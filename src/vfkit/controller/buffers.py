"""The compiled step's memory: every work array of one controller as a named view into one
float and one int buffer, at the offsets of the kernel's slot table (``kernel.L_*``).

The kernel is then one call with a handful of arguments (slots, ints, floats, q, t, the
state buffer), and the Python side reads and writes the same arrays by name. Both backends
use these arrays (the reference backend fills them in Python).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from vfkit import kernel as kn
from vfkit.chain import CH_WIDTH
from vfkit.controller.problem import Problem
from vfkit.quat import Array
from vfkit.robots import dq_from_pose


class StepBuffers:
    """One controller's float buffer ``fb`` and int buffer ``ib``, their slot table
    ``slots`` (offsets by ``kernel.L_*``) and named views of every part."""

    def __init__(
        self, problem: Problem, krows: Sequence[kn.KernelRow], kout: Sequence[int],
        kernel_terms: Sequence[kn.KernelTerm],
    ) -> None:
        na, n, m = problem.na, problem.n, problem.m
        nj = np.array([r.n for r in problem.robots], dtype=np.int64)
        njmax = int(nj.max())
        nar = sum(kn.TERM_ROWS[t.op] for t in kernel_terms)
        fsz = kn.float_slots(n, m, na, njmax, len(krows), len(kernel_terms), nar)
        isz = kn.int_slots(na, len(krows), len(kernel_terms), n, m)
        slots = np.zeros(kn.N_SLOTS, dtype=np.int64)
        slots[[kn.L_N, kn.L_M, kn.L_NA, kn.L_NJMAX]] = (n, m, na, njmax)
        slots[[kn.L_NKROWS, kn.L_NTERMS, kn.L_NAROWS]] = (len(krows), len(kernel_terms), nar)
        off = 0
        for slot, size in fsz.items():
            slots[slot] = off
            off += size
        fb = np.zeros(off)
        off = 0
        for slot, size in isz.items():
            slots[slot] = off
            off += size
        ib = np.zeros(max(off, 1), dtype=np.int64)
        #: the slot table (offsets and sizes by ``kernel.L_*``), the float and int buffers
        self.slots, self.fb, self.ib = slots, fb, ib

        def fv(slot: int, *shape: int) -> Array:
            return fb[slots[slot] : slots[slot] + fsz[slot]].reshape(shape)

        def iv(slot: int, *shape: int) -> np.ndarray:
            return ib[slots[slot] : slots[slot] + isz[slot]].reshape(shape)

        self.nj, self.col0 = iv(kn.L_NJ, na), iv(kn.L_COL0, na)
        self.nj[:] = nj
        self.col0[:] = [c.start for c in problem.cols]
        self.dh = fv(kn.L_DH, na, 5, njmax)
        self.chain = fv(kn.L_CHAIN, na, njmax + 1, CH_WIDTH)
        self.kind = iv(kn.L_KIND, na)
        for i, r in enumerate(problem.robots):
            if r.chain is not None:  # a general chain (vfkit.chain): URDF, MDH, ...
                self.chain[i] = r.chain.packed(njmax)
                self.kind[i] = 1
            else:
                self.dh[i, :, : r.n] = np.asarray(r.dh, dtype=float)[:5]
        self.base = fv(kn.L_BASE, na, 8)
        self.base[:] = [dq_from_pose(r.base_position, r.base_rotation).vec8() for r in problem.robots]
        self.length = fv(kn.L_LEN, na)
        self.length[:] = [r.instrument.length_m for r in problem.robots]
        #: floats per arm state in the state buffer
        self.ns = kn.state_size(njmax)
        #: the shape of the per-step output of the kernel: arm states, then the row distances
        self.S_shape = kn.step_buffer_shape(na, self.ns, m)
        self.work = fv(kn.L_WORK, njmax + kn.WORK_EXTRA, 8)
        rip, rfp = kn.pack_rows(list(krows), list(kout))
        iv(kn.L_RIP, len(krows), kn.N_IPAR)[:] = rip
        fv(kn.L_RFP, len(krows), kn.N_FPAR)[:] = rfp
        tip, tfp = kn.pack_terms(list(kernel_terms))
        iv(kn.L_TIP, len(kernel_terms), 4)[:] = tip
        fv(kn.L_TFP, len(kernel_terms), 8)[:] = tfp
        self.W, self.w = fv(kn.L_W, m, n), fv(kn.L_w, m)
        self.v, self.rate = fv(kn.L_V, m), fv(kn.L_RATE, m)
        self.H, self.f = fv(kn.L_H, n, n), fv(kn.L_F, n)
        self.H_const, self.f_const = fv(kn.L_HC, n, n), fv(kn.L_FC, n)
        self.H_const[:] = problem.H_const
        self.f_const[:] = problem.f_const
        self.correct = fv(kn.L_CORR, m)
        self.correct[:] = problem.correct
        #: (valid, t, q_dot...) of the previous optimal step; its excesses and predicted rates
        self.prev = fv(kn.L_PREV, 2 + n)
        self.prev_v, self.prev_rate = fv(kn.L_PREVV, m), fv(kn.L_PREVR, m)
        jl = problem.joint_limits
        fv(kn.L_QMIN, n)[:] = jl.q_min
        fv(kn.L_QMAX, n)[:] = jl.q_max
        fv(kn.L_QDMAX, n)[:] = jl.q_dot_max
        fv(kn.L_ETAJL, 1)[:] = jl.eta
        #: daqp's data: unit-norm rows, upper and lower bounds (joint bounds first)
        self.A = fv(kn.L_AOUT, m, n)
        self.bupper, self.blower = fv(kn.L_BU, n + m), fv(kn.L_BL, n + m)
        self.blower[:] = -1e30
        self.targets = fv(kn.L_TG, na, 7)
        #: a solution beyond this |q_dot| is refused (limits plus solver round-off)
        self.v_accept = fv(kn.L_VACC, n)
        self.v_accept[:] = jl.q_dot_max * (1.0 + 1e-6) + 1e-9
        self.x, self.lam = fv(kn.L_X, n), fv(kn.L_LAM, n + m)
        #: the servo model's command limits and row margins (all zero: off; ``Controller.set_servo``)
        self.servo = fv(kn.L_SERVO, kn.servo_size(n, m))
        self._c_solver = False

    def attach_daqp(self, primal_tol: float) -> None:
        """Write daqp's C structs into the buffers, for the compiled step's own solve."""
        kn.fill_daqp_structs(self.slots, self.ib, self.fb, len(self.x), len(self.w))
        kn.set_primal_tol(self.slots, self.fb, primal_tol)
        self._c_solver = True

    def set_active_tol(self, tol: float) -> None:
        self.fb[self.slots[kn.L_ACTIVE_TOL]] = tol

    def new_state_buffer(self) -> Array:
        return np.empty(self.S_shape)


def set_speed_limits(buffers: Any, joint_limits: Any, q_dot_max: Array) -> None:
    """The joint speed limits (rad/s, m/s) and what the step derives from them: the
    acceptance bound ``v_accept`` and the kernel's copy in ``fb`` (``Controller.set_servo``)."""
    b, jl = buffers, joint_limits
    jl.q_dot_max[:] = q_dot_max
    b.v_accept[:] = jl.q_dot_max * (1.0 + 1e-6) + 1e-9
    n = len(jl.q_dot_max)
    b.fb[b.slots[kn.L_QDMAX] : b.slots[kn.L_QDMAX] + n] = jl.q_dot_max
