"""The two ways to compute one ``Problem``, behind one interface (``Backend``).

- ``CompiledBackend`` (the default): ``vfkit.kernel`` computes the kinematics, every row
  whose constraint has a ``kernel_rows`` form and every objective term with a
  ``kernel_term``, in one numba call; rows and terms without one (a user's own types) run
  through ``PythonRows`` into the same arrays. When everything is compiled and daqp's C
  entry point is usable (``kernel.daqp_c_ready``), the whole step, daqp and the acceptance
  checks included, is one call (``fused``).
- ``ReferenceBackend``: the dqrobotics-backed ``Robot.state`` and each constraint's
  ``fill_rows``, all in Python: the oracle the compiled one is tested against.

Both write the QP into the same named arrays (``StepBuffers``); the controller solves it,
relaxes it and maps the outcome to a ``ControlResult`` the same way for both.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit import kernel as kn
from vfkit.constraints.base import RowConstraint
from vfkit.controller.buffers import StepBuffers
from vfkit.controller.problem import Problem, PythonRows
from vfkit.controller.result import KernelState, RowTable, StepCode
from vfkit.errors import ConfigError
from vfkit.objectives.base import ObjectiveTerm, Pose
from vfkit.quat import Array
from vfkit.robots import RobotState

#: row norms below this are floored (a zero row keeps its sign, no division by zero)
ROW_NORM_FLOOR = 1e-12


class KernelStepError(Exception):
    """The kernel refused its inputs (``code``: ``StepCode.BAD_INPUT`` or ``BUFFER_TOO_SMALL``);
    the controller turns it into an error that names the input."""

    def __init__(self, code: StepCode) -> None:
        super().__init__(int(code))
        self.code = code


class Backend:
    """What a backend gives the controller: the arm states at q, the QP's arrays filled for
    (q, t, targets), and the daqp data (bounds, corrected and unit-norm rows)."""

    name = ""
    #: every row and term in the kernel: assembly and the daqp data in one call
    all_compiled = False
    #: the whole step, daqp included, in one compiled call (``CompiledBackend`` only)
    fused = False

    def __init__(
        self, problem: Problem, buffers: StepBuffers, python: PythonRows, table: RowTable,
    ) -> None:
        self.problem = problem
        self.buffers = buffers
        #: the rows and terms this backend computes in Python
        self.python = python
        self.row_table = table

    @property
    def python_blocks(self) -> tuple[tuple[RowConstraint, slice], ...]:
        """(constraint, rows) of the constraints whose rows are computed in Python."""
        return self.python.blocks

    def pack_targets(self, targets: Sequence[Pose]) -> None:
        tg = self.buffers.targets
        for i, p in enumerate(targets):
            try:
                tg[i, 0:3] = p.t
                tg[i, 3:7] = p.r
            except (ValueError, TypeError, AttributeError):
                raise ConfigError(
                    f"targets[{i}]", p, "a Pose: t of shape (3,) in m and r, a unit quaternion of shape (4,)"
                ) from None

    def states(self, q: Array) -> tuple[RobotState, ...]:
        raise NotImplementedError

    def assemble(
        self, q: Array, t: float, targets: Sequence[Pose], finish: bool = False
    ) -> tuple[tuple[RobotState, ...], Array | None]:
        """This step's states, W, w, v, rate, H and f into the buffers; with ``finish``
        (compiled, everything in the kernel) also the daqp data. Returns the states and the
        kernel's state buffer (None on the reference backend)."""
        raise NotImplementedError

    def qp_data(self, q: Array, t: float) -> None:
        """Bounds, discrete-time corrected w and unit-norm rows into daqp's arrays."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<{type(self).__name__}: {self.row_table!r}>"


class CompiledBackend(Backend):
    """``vfkit.kernel`` for the kinematics and every compiled row and term."""

    name = "compiled"

    def __init__(self, problem: Problem) -> None:
        na = problem.na
        kernel_terms: list[kn.KernelTerm] = []
        row_terms: list[ObjectiveTerm] = []
        add_terms: list[ObjectiveTerm] = []
        for term in problem.varying_terms:
            kt = term.kernel_term()
            if kt is not None:
                kernel_terms.append(kt)
            elif term.n_rows > 0:
                row_terms.append(term)
            else:
                add_terms.append(term)
        krows: list[kn.KernelRow] = []
        kout: list[int] = []
        py_blocks: list[tuple[RowConstraint, slice]] = []
        table: list[tuple[RowConstraint, slice, bool]] = []
        for c, sl in problem.blocks():
            kr = c.kernel_rows()
            if kr is not None:
                if len(kr) != sl.stop - sl.start:
                    raise ConfigError(f"{c.name}.kernel_rows", len(kr), f"{sl.stop - sl.start} rows")
                for r in kr:  # the kernel reads arm states by index, unchecked
                    if not all(isinstance(a, int) and 0 <= a < na for a in r.arms):
                        raise ConfigError(f"{c.name}.arms", r.arms, f"arm indices 0 to {na - 1}")
                krows.extend(kr)
                kout.extend(range(sl.start, sl.stop))
            else:
                py_blocks.append((c, sl))
            table.append((c, sl, kr is not None))
        buffers = StepBuffers(problem, krows, kout, kernel_terms)
        python = PythonRows(problem, py_blocks, row_terms, add_terms)
        super().__init__(problem, buffers, python, RowTable(table, na * buffers.ns))
        #: everything is in the kernel: assembly and the daqp data in one call
        self.all_compiled = not python
        self.fused = self.all_compiled and kn.daqp_c_ready()
        self._robot_cols = tuple(zip(problem.robots, problem.cols))

    def solve_fused(self, q: Array, t: float, targets: Sequence[Pose], arrays: Any) -> tuple[Any, Array]:
        """The whole step in one compiled call (``kernel.step_solve_entry``): returns its
        (code, exitflag, iterations, active mask, solve seconds) and the state buffer."""
        b = self.buffers
        S = np.empty(b.S_shape)
        if arrays is not None:
            return kn.step_solve_entry2(b.slots, b.ib, b.fb, q, float(t), S, *arrays), S
        self.pack_targets(targets)
        return kn.step_solve_entry(b.slots, b.ib, b.fb, q, float(t), S), S

    def states(self, q: Array) -> tuple[RobotState, ...]:
        b = self.buffers
        S = np.empty((self.problem.na, b.ns))
        kn.any_kinematics(b.dh, b.chain, b.kind, b.nj, b.base, b.length, b.col0, q, S, b.work)
        return self.kernel_states(q, S)

    def kernel_states(self, q: Array, S: Array) -> tuple[RobotState, ...]:
        rc = self._robot_cols
        out: Any
        if len(rc) == 2:  # the usual two arms without a generator (a 1 kHz loop pays for it)
            (r0, c0), (r1, c1) = rc
            out = (KernelState(r0, q, c0, S[0]), KernelState(r1, q, c1, S[1]))
        else:
            out = tuple(KernelState(r, q, c, S[i]) for i, (r, c) in enumerate(rc))
        return out  # KernelState has RobotState's fields (duck-typed)

    def assemble(
        self, q: Array, t: float, targets: Sequence[Pose], finish: bool = False
    ) -> tuple[tuple[RobotState, ...], Array | None]:
        b = self.buffers
        self.pack_targets(targets)
        S = np.empty(b.S_shape)
        rc = kn.step_entry(b.slots, b.ib, b.fb, q, float(t), S, finish)
        if rc != StepCode.OPTIMAL:
            raise KernelStepError(StepCode(rc))
        states = self.kernel_states(q, S)
        if not self.all_compiled:
            self.python.fill(states, t, targets, b.W, b.w, b.v, b.rate, b.H, b.f)
        return states, S

    def qp_data(self, q: Array, t: float) -> None:
        b = self.buffers
        kn.finish_entry(b.slots, b.fb, q, float(t))


class ReferenceBackend(Backend):
    """Every row and term in Python, on dqrobotics' kinematics (``Robot.state``)."""

    name = "reference"

    def __init__(self, problem: Problem) -> None:
        row_terms = [t for t in problem.varying_terms if t.n_rows > 0]
        add_terms = [t for t in problem.varying_terms if t.n_rows <= 0]
        blocks = problem.blocks()
        buffers = StepBuffers(problem, [], [], [])
        python = PythonRows(problem, blocks, row_terms, add_terms)
        table = RowTable([(c, sl, False) for c, sl in blocks], problem.na * buffers.ns)
        super().__init__(problem, buffers, python, table)
        self._q = np.zeros(problem.n)  # the step's q, for ``servo_limits``

    def states(self, q: Array) -> tuple[RobotState, ...]:
        return tuple(r.state_unchecked(q[c]) for r, c in zip(self.problem.robots, self.problem.cols))

    def assemble(
        self, q: Array, t: float, targets: Sequence[Pose], finish: bool = False
    ) -> tuple[tuple[RobotState, ...], Array | None]:
        b = self.buffers
        states = self.states(q)
        b.H[:] = b.H_const
        b.f[:] = b.f_const
        self.python.fill(states, t, targets, b.W, b.w, b.v, b.rate, b.H, b.f)
        return states, None

    def discrete_correction(self, t: float, w: Array) -> Array:
        """Tighten rows by what the previous 1 ms step actually lost to linearisation.

        The VFI guarantee is for continuous time; with an Euler step a squared distance also
        changes by a second-order term (sliding along an entry sphere at speed u adds about
        (u dt)^2 per step, unseen by the row). After each optimal step the predicted rate of
        each row's excess v is kept; at the next step the measured change of v minus the
        prediction is that error, and w is tightened by its positive part over the step.
        Skipped after a failed step, a reset or a time step outside (0, 0.1] s.
        (The compiled backend does the same in ``kernel.finish_kernel``.)
        """
        b = self.buffers
        if b.prev[0] == 0.0 or not self.problem.m:
            return w
        h = t - b.prev[1]
        if not 0.0 < h <= 0.1:
            return w
        err = (b.v - b.prev_v) - b.prev_rate * h
        return w - np.maximum(err, 0.0) * b.correct / h

    def qp_data(self, q: Array, t: float) -> None:
        b, n = self.buffers, self.problem.n
        lb, ub = self.problem.joint_limits.bounds(q)
        W = b.W
        w = self.discrete_correction(t, b.w)
        # unit-norm rows; a (near-)zero row keeps its sign through the floor
        scale = 1.0 / np.maximum(np.sqrt((W * W).sum(axis=1)), ROW_NORM_FLOOR)
        if b.servo[0] != 0.0:
            self._q = q
            lb, ub, w = self.servo_limits(t, lb, ub, w)
        b.A[:] = W * scale[:, None]
        b.bupper[:n] = ub
        b.bupper[n:] = w * scale
        b.blower[:n] = lb

    def servo_limits(self, t: float, lb: Array, ub: Array, w: Array) -> tuple[Array, Array, Array]:
        """The servo model's acceleration box and row margins (``kernel.finish_kernel``)."""
        b, n = self.buffers, self.problem.n
        sv = b.servo
        m = self.problem.m
        jl = self.problem.joint_limits
        q = self._q
        a_brake = 2.0 * sv[1 : 1 + n] / sv[2 + 3 * n + m]
        ub = np.maximum(np.minimum(ub, np.sqrt(a_brake * np.maximum(jl.q_max - q, 0.0))), -jl.q_dot_max)
        lb = np.minimum(np.maximum(lb, -np.sqrt(a_brake * np.maximum(q - jl.q_min, 0.0))), jl.q_dot_max)
        c = b.prev[2:].copy()  # the last command (the Controller keeps it across failed steps)
        a = sv[1 : 1 + n] if sv[0] == 1.0 else sv[2 + 2 * n + m : 2 + 3 * n + m]  # 2: the servo's box
        a = np.where(a == 0.0, 1e30, a)
        lo, hi = np.maximum(lb, c - a), np.minimum(ub, c + a)
        bad = lo > hi
        above = bad & (lo > ub)
        lo = np.where(above, ub, np.where(bad, lb, lo))
        hi = np.where(above, ub, np.where(bad, lb, hi))
        mu = fla.matvec(np.abs(b.W), sv[1 + n : 1 + 2 * n])
        return lo, hi, w - sv[1 + 2 * n : 1 + 2 * n + m] * mu


BACKENDS: dict[str, Callable[[Problem], Backend]] = {
    "compiled": CompiledBackend, "reference": ReferenceBackend,
}
