"""The controller: ``Controller``, which runs a step on either backend the same way (the
package's docstring, ``vfkit.controller``, says where each part lives)."""


from __future__ import annotations

import math
import time
from collections.abc import Sequence
from time import perf_counter as _clock
from typing import Any

import numpy as np

from vfkit import kernel as kn
from vfkit.constraints.base import RowConstraint
from vfkit.constraints.joint_limits import JointLimits
from vfkit.controller.backends import (
    BACKENDS as _BACKEND_TYPES,
)
from vfkit.controller.backends import (
    Backend,
    CompiledBackend,
    KernelStepError,
    ReferenceBackend,
)
from vfkit.controller.buffers import StepBuffers, set_speed_limits
from vfkit.controller.problem import Problem, PythonRows
from vfkit.controller.result import (
    DAQP_STATUS,
    INFEASIBLE,
    LIMIT_VIOLATION,
    OPTIMAL,
    PRIMAL_TOL,
    QP,
    REFUSED,
    SOLVER_ERROR,
    STEP_OPTIMAL,
    ControlResult,
    KernelState,
    RowDiagnostic,
    RowTable,
    StepCode,
    accept_code,
    excess_growth_tolerance,
    new_result,
    stop_reason,
)
from vfkit.controller.servo import ServoModel, braking_speed_clamp, check_bound, stop_q_dot
from vfkit.controller.solver import DaqpSolver
from vfkit.errors import ConfigError, NonFiniteInputError
from vfkit.objectives.base import ObjectiveTerm, Pose
from vfkit.quat import Array
from vfkit.robots import Robot, RobotState

__all__ = [
    "BACKENDS", "INFEASIBLE", "LIMIT_VIOLATION", "OPTIMAL", "PRIMAL_TOL", "QP", "SOLVER_ERROR",
    "Backend", "CompiledBackend", "ControlResult", "Controller", "DaqpSolver", "KernelState",
    "Problem", "PythonRows", "ReferenceBackend", "RowDiagnostic", "RowTable", "StepBuffers",
    "StepCode", "excess_growth_tolerance", "stop_reason",
]

#: the backends' names
BACKENDS = tuple(_BACKEND_TYPES)


def _check_finite(name: str, value: Array | float) -> None:
    a = np.asarray(value, dtype=float)
    if not np.isfinite(a).all():
        raise NonFiniteInputError(name, a.tolist())


_F64 = np.dtype(np.float64)
_ND = np.ndarray


def _two_target_arrays(targets: Sequence[Pose]) -> tuple[Array, Array, Array, Array] | None:
    """(t1, r1, t2, r2) when both targets are float64 arrays of shape (3,) and (4,) (checked
    with ``is``: a few hundred nanoseconds, where isinstance and dtype equality take microseconds)."""
    try:
        (t1, r1), (t2, r2) = targets
    except (TypeError, ValueError):
        return None
    if (
        type(t1) is _ND and type(r1) is _ND and type(t2) is _ND and type(r2) is _ND
        and t1.dtype is _F64 and r1.dtype is _F64 and t2.dtype is _F64 and r2.dtype is _F64
        and t1.shape == (3,) and r1.shape == (4,) and t2.shape == (3,) and r2.shape == (4,)
    ):
        return t1, r1, t2, r2
    return None


class Controller:
    """One QP per control step over q_dot = [q_dot_1; q_dot_2].

    Every constraint writes its rows through ``RowConstraint.fill_rows`` as coefficients
    over each arm's K = [J_t; J_l; J_m; J_r] (``vfkit.layout``); the compiled backend
    runs the blocks that have a ``kernel_rows`` form inside ``vfkit.kernel`` and the
    others (a user's own types) through ``fill_rows``, into the same arrays.
    """

    def __init__(
        self,
        *,
        robots: Sequence[Robot],
        constraints: Sequence[RowConstraint],
        objectives: Sequence[ObjectiveTerm],
        joint_limits: JointLimits | None = None,
        primal_tol: float = PRIMAL_TOL,
        active_tol: float = 1e-9,
        solver_hook: object = None,
        backend: str = "compiled",
    ) -> None:
        if backend not in _BACKEND_TYPES:
            raise ConfigError("backend", backend, f"one of {BACKENDS}")
        #: the problem as one table (rows, terms, labels, priorities)
        self.problem = p = Problem(robots, constraints, objectives, joint_limits)
        #: the backend that computes it (``.name``: "compiled" or "reference")
        self.backend: Backend = _BACKEND_TYPES[backend](p)
        self.robots, self.n, self.m = p.robots, p.n, p.m
        self.constraints, self.objectives, self.joint_limits = p.constraints, p.objectives, p.joint_limits
        self.labels = p.labels
        #: the work arrays the backend writes (``StepBuffers``)
        self.buffers = b = self.backend.buffers
        self.primal_tol = float(primal_tol)
        self.active_tol = float(active_tol)
        #: the whole step (rows, objective and daqp) in one compiled call (kernel.daqp_c_ready)
        self.fused = self.backend.fused
        if self.fused:
            b.attach_daqp(self.primal_tol)
        b.set_active_tol(self.active_tol)
        self._solver = DaqpSolver(p, b, self.primal_tol)
        #: steps solved with relaxed rows, and how often each row gave way
        self.relaxed_steps = 0
        self.relaxed_counts: dict[str, int] = {}
        #: test hook: a callable(step_index) -> bool that makes the solver "fail" on that step
        self.solver_hook = solver_hook
        self._step_index = 0
        self._row_table = self.backend.row_table
        self._na, self._q_shape = p.na, (p.n,)
        self._zero = np.zeros(p.n)
        self._prev = b.prev
        self._x, self._lam = b.x, b.lam
        self._active_by_mask: dict[int, tuple[str, ...]] = {}
        self._active_cache: dict[bytes, tuple[str, ...]] = {}
        self._all_compiled = self.backend.all_compiled
        self._solve_fused = self.backend.solve_fused if self.fused else None  # type: ignore[attr-defined]
        #: the arms' servo models, their bounds and the notes of ``set_servo`` (none: ideal)
        self.servo_models: tuple[ServoModel, ...] = ()
        self.servo_bounds: tuple[Any, ...] = ()
        self.servo_notes: tuple[str, ...] = ()
        #: the speed limits before any servo clamped them (``set_servo`` starts from these)
        self._q_dot_max_unclamped = self.joint_limits.q_dot_max.copy()

    # -- a real arm's servo ---------------------------------------------------------------
    def set_servo(self, models: Sequence[ServoModel], *, dt: float = 1e-3) -> tuple[str, ...]:
        """Keep the boundaries on arms behind these servos (one ``ServoModel`` per arm;
        docs/controller.md, "On a real arm"): the command's acceleration is limited to each
        model's ``a_cmd`` (a step that box makes infeasible: the servo's own a_max/sum|k|),
        its speed clamped to the servo's ``v_cmd`` and to the braking speed
        (``servo.braking_speed``; notes say so), every distance row's boundary moves in by
        eta sum_j |W_kj| e_j, e_j the model's ``margin_rad``, and a failed step brakes the
        last command within a_max/sum|k| (``servo.stop_q_dot``). A model beyond the stated
        bound (``servo.check_bound``) is refused with a ConfigError naming its field, and
        nothing is changed. All ideal, or any model with ``rows = "measured"``: off (the
        controller as before, its rows from the joint states as read). Returns the notes."""
        if len(models) != self._na:
            raise ConfigError("servo", len(models), f"one servo model per arm ({self._na})")
        off = all(m.is_ideal for m in models) or any(m.rows == "measured" for m in models)
        bounds = () if off else tuple(m.bound(dt) for m in models)
        for arm, (m, bd) in enumerate(zip(models, bounds)):
            check_bound(arm, m, bd, dt)  # beyond the stated bound: refused (naming the field), nothing set
        b, jl = self.buffers, self.joint_limits
        sv = b.servo
        sv[:] = 0.0
        set_speed_limits(b, jl, self._q_dot_max_unclamped)  # a second call starts from the arms' own
        self.servo_models = tuple(models)
        self.servo_bounds = ()
        self.servo_notes = ()
        if off:
            return ()
        n = self.n
        notes = []
        for arm, (m, bd, cols) in enumerate(zip(models, bounds, self.problem.cols)):
            sv[1 + cols.start : 1 + cols.stop] = bd.a_cmd * dt
            sv[1 + n + cols.start : 1 + n + cols.stop] = bd.margin_rad
            # the wider box of a step the command's makes infeasible: the servo's own limit
            w0 = 2 + 2 * n + self.m
            wide = (m.a_max / bd.gain_abs) * dt * (1 - 1e-6) if m.a_max else 0.0
            sv[w0 + cols.start : w0 + cols.stop] = wide
            v_cmd = bd.v_cmd * (1 - 1e-6)  # the QP's round-off below the servo's own limit
            over = jl.q_dot_max[cols] > v_cmd
            if over.any():
                notes.append(
                    f"R{arm + 1}: q_dot_max {float(jl.q_dot_max[cols].max()):g} rad/s clamped to the servo "
                    f"{m.name!r}'s {v_cmd:.4g} rad/s (its v_max over the lag's gain)"
                )
                jl.q_dot_max[cols] = np.minimum(jl.q_dot_max[cols], v_cmd)
        sv[2 + 3 * n + self.m] = dt
        for c, sl in self.problem.blocks():
            eta = getattr(c, "eta", 0.0)
            if isinstance(c, JointLimits) or not isinstance(eta, (int, float)):
                continue
            sv[1 + 2 * n + sl.start : 1 + 2 * n + sl.stop] = float(eta)
        gains = sv[1 + 2 * n : 1 + 2 * n + self.m]
        notes += braking_speed_clamp(jl, models, bounds, self.problem.cols, gains)
        set_speed_limits(b, jl, jl.q_dot_max.copy())
        sv[0] = 1.0
        self.servo_bounds = bounds
        self.servo_notes = tuple(notes)
        return self.servo_notes

    @property
    def box_released(self) -> int:
        """Steps solved without the servo's acceleration box (it made the QP infeasible)."""
        return int(self.buffers.servo[1 + 2 * self.n + self.m])

    @property
    def servo_rows(self) -> str:
        """Which joint state the rows are built from: "commanded" (the guarantee with a servo
        model set) or "measured" (the state as read; always with no servo model)."""
        models = self.servo_models
        if not models or all(m.is_ideal for m in models):
            return "measured"
        return "measured" if any(m.rows == "measured" for m in models) else "commanded"

    def __repr__(self) -> str:
        return f"<Controller ({self.backend.name}{', fused' if self.fused else ''}): {self._row_table!r}>"

    @property
    def python_blocks(self) -> tuple[tuple[RowConstraint, slice], ...]:
        """(constraint, rows) of the constraints the backend computes in Python (on the
        compiled backend: those without a ``kernel_rows`` form)."""
        return self.backend.python_blocks

    # -- assembly ---------------------------------------------------------------------
    def states(self, q: Array) -> tuple[RobotState, ...]:
        """Each arm's RobotState at q (all joints); q must be finite."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ConfigError("q", q.shape, f"an array of shape ({self.n},)")
        return self.backend.states(q)

    def _assemble(
        self, q: Array, t: float, targets: Sequence[Pose], finish: bool = False
    ) -> tuple[tuple[RobotState, ...], Array | None]:
        try:
            return self.backend.assemble(q, t, targets, finish)
        except KernelStepError as exc:
            self._kernel_failed(exc.code, q, t, targets)
            raise  # pragma: no cover - _kernel_failed raises

    def _kernel_failed(self, code: StepCode, q: Array, t: float, targets: Sequence[Pose]) -> None:
        """Raise for ``BAD_INPUT`` (naming the input) or ``BUFFER_TOO_SMALL``."""
        if code == StepCode.BAD_INPUT:
            self.validate_inputs(q, t, targets)  # raises with the field's name
            raise NonFiniteInputError("inputs", "?")  # pragma: no cover - kernel and check agree
        raise RuntimeError(f"kernel step refused its buffers (code {int(code)})")  # pragma: no cover

    def build(self, states: Sequence[RobotState], t: float, targets: Sequence[Pose]) -> QP:
        """Assemble the continuous-time QP at the configuration of ``states`` (copies of the
        work arrays), e.g. for tests and inspection; ``step`` solves it with the
        discrete-time correction of its rows."""
        q = np.concatenate([s.q for s in states])
        if len(targets) != len(self.robots):
            targets = [Pose(s.t, s.r) for s in states]
        self._assemble(q, t, targets)
        lb, ub = self.joint_limits.bounds(q)
        b = self.buffers
        return QP(
            b.H.copy(), b.f.copy(), b.W.copy(), b.w.copy(), lb, ub, self.labels, self.joint_limits.labels
        )

    def validate_inputs(self, q: Array, t: float, targets: Sequence[Pose]) -> None:
        """Refuse NaN/inf (NonFiniteInputError) and non-unit target quaternions (ConfigError)."""
        if len(targets) != len(self.robots):
            raise ConfigError("targets", len(targets), f"one Pose per arm ({len(self.robots)})")
        # fast path: one sum is finite iff every term is (a NaN or inf propagates)
        parts = [q]
        for p in targets:
            parts.append(p.t)
            parts.append(p.r)
        if not math.isfinite(float(np.concatenate(parts).sum()) + float(t)):
            _check_finite("q", q)
            _check_finite("t", t)
            for i, p in enumerate(targets):
                _check_finite(f"targets[{i}].t", p.t)
                _check_finite(f"targets[{i}].r", p.r)
        for i, p in enumerate(targets):
            r0, r1, r2, r3 = np.asarray(p.r, dtype=float).tolist()
            if abs(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3 - 1.0) > 2e-6:
                raise ConfigError(f"targets[{i}].r", [r0, r1, r2, r3], "a unit quaternion (w, x, y, z)")

    # -- results ------------------------------------------------------------------------
    def _relaxed_result(
        self, t: float, states: tuple[RobotState, ...], times: tuple[float, float, float],
        S: Array | None,
    ) -> ControlResult:
        """Solve the relaxed QP after an infeasible strict one; a safe stop if even that fails."""
        x, exitflag, gave, lam = self._solver.solve_relaxed()
        if exitflag not in (1, 2):
            self._prev[0] = 0.0
            return self._result(
                t, states, times, S, status=INFEASIBLE,
                message=f"infeasible even with every row relaxed to 'its excess does not grow' "
                f"(daqp exitflag {exitflag})",
            )
        b = self.buffers
        code = accept_code(kn.accept_kernel(
            x, b.v_accept, b.W, b.v, b.rate, float(t), b.prev, b.prev_v, b.prev_rate,
        ))
        if code != StepCode.OPTIMAL:
            return self._result(t, states, times, S, status=REFUSED[code][0], message="relaxed solve")
        self.relaxed_steps += 1
        for lab in gave:
            self.relaxed_counts[lab] = self.relaxed_counts.get(lab, 0) + 1
        return self._result(
            t, states, times, S, q_dot=x, active=self._active(lam), message="relaxed", relaxed=gave
        )

    def _result(
        self, t: float, states: tuple[RobotState, ...], times: tuple[float, float, float],
        S: Array | None, *, status: str = OPTIMAL, q_dot: Array | None = None,
        active: tuple[str, ...] = (), iterations: int = 0, message: str = "",
        relaxed: tuple[str, ...] = (),
    ) -> ControlResult:
        """A step's ControlResult; ``q_dot`` None: zero (a safe stop)."""
        return new_result(
            ControlResult, q_dot=stop_q_dot(self) if q_dot is None else q_dot, status=status, active=active,
            state_time_s=times[0], build_time_s=times[1], solve_time_s=times[2], states=states,
            iterations=iterations, message=message, relaxed=relaxed, t=float(t),
            row_table=self._row_table, step_buffer=S,
        )

    # -- solve ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous step (after a jump in q or time, e.g. a simulator reset; in
        servo mode the command is taken to stand still)."""
        self._prev[0] = 0.0
        self._prev[2:] = 0.0

    def _step_c(self, q: Array, t: float, targets: Sequence[Pose]) -> ControlResult:
        """``step`` as one compiled call: kernel, daqp's C solve and the acceptance checks."""
        t0 = _clock()
        arrays = _two_target_arrays(targets) if len(targets) == 2 else None
        if arrays is None and not all(isinstance(p, tuple) for p in targets):  # dqrobotics DQ targets
            targets = [p if isinstance(p, tuple) else Pose.from_dq(p) for p in targets]
        out, S = self._solve_fused(q, t, targets, arrays)  # type: ignore[misc]
        return self.kernel_result(q, t, targets, S, out, t0, _clock())

    def kernel_result(
        self, q: Array, t: float, targets: Sequence[Pose], S: Array,
        out: tuple[int, int, int, int, float], t0: float, t1: float,
    ) -> ControlResult:
        """The ControlResult of a compiled step that returned ``out`` = (code, exitflag,
        iterations, active mask, solve seconds) with its state buffer ``S`` (``_step_c``, and
        ``vfkit.sim.compiled`` for the steps its compiled loop hands back)."""
        code, exitflag, iterations, mask, solve_s = out
        if code != STEP_OPTIMAL:
            return self._kernel_stop(StepCode(code), exitflag, q, t, targets, S, t1 - t0 - solve_s, solve_s)
        self._step_index += 1
        states = self.backend.kernel_states(q, S)  # type: ignore[attr-defined]
        active = self._active_by_mask.get(mask) if mask >= 0 else None
        if active is None:
            active = self._active(self._lam)
            if mask >= 0 and len(self._active_by_mask) < 4096:
                self._active_by_mask[mask] = active
        return new_result(
            ControlResult, q_dot=self._x.copy(), status=OPTIMAL, active=active, state_time_s=0.0,
            build_time_s=t1 - t0 - solve_s, solve_time_s=solve_s, states=states,
            iterations=iterations, message="", relaxed=(), t=float(t), row_table=self._row_table,
            step_buffer=S,
        )

    def _kernel_stop(
        self, code: StepCode, exitflag: int, q: Array, t: float, targets: Sequence[Pose], S: Array,
        build_s: float, solve_s: float,
    ) -> ControlResult:
        """``kernel_result`` for any code but ``OPTIMAL``: raise for a bad input, else the
        relaxed solve (daqp infeasible) or a safe stop."""
        if code == StepCode.BAD_INPUT or code == StepCode.BUFFER_TOO_SMALL:
            self._kernel_failed(code, q, t, targets)
        self._step_index += 1
        states = self.backend.kernel_states(q, S)  # type: ignore[attr-defined]
        times = (0.0, build_s, solve_s)
        if code == StepCode.NOT_OPTIMAL and exitflag == -1:
            return self._relaxed_result(t, states, times, S)
        status, msg = stop_reason(code, exitflag)
        return self._result(t, states, times, S, status=status, message=msg)

    def step(self, q: Array, t: float, targets: Sequence[Pose]) -> ControlResult:
        """Solve one control step. Never raises for a failed QP; never returns NaN."""
        if (  # the compiled step with a float64 q as the live loop and the simulator pass it
            self.fused and self.solver_hook is None and type(q) is _ND and q.dtype is _F64
            and q.shape == self._q_shape and q.flags.c_contiguous
        ):
            if len(targets) != self._na:
                raise ConfigError("targets", len(targets), f"one Pose per arm ({self._na})")
            return self._step_c(q, t, targets)
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ConfigError("q", q.shape, f"an array of shape ({self.n},)")
        if len(targets) != len(self.robots):
            raise ConfigError("targets", len(targets), f"one Pose per arm ({len(self.robots)})")
        if not all(isinstance(p, tuple) for p in targets):  # dqrobotics DQ targets
            targets = [p if isinstance(p, tuple) else Pose.from_dq(p) for p in targets]
        if self.fused and self.solver_hook is None:
            if q.dtype != np.float64 or not q.flags.c_contiguous:
                q = np.ascontiguousarray(q, dtype=np.float64)
            return self._step_c(q, t, targets)
        t0 = time.perf_counter()
        if self.backend.name == "reference":
            self.validate_inputs(q, t, targets)
        fused = self._all_compiled
        states, S = self._assemble(q, t, targets, finish=fused)
        t1 = time.perf_counter()
        if not fused:
            self.backend.qp_data(q, t)
        t2 = time.perf_counter()
        self._step_index += 1
        b = self.buffers
        try:
            if self.solver_hook is not None and self.solver_hook(self._step_index):  # type: ignore[operator]
                raise RuntimeError("solver failure injected by solver_hook")
            x, exitflag, lam, iterations = self._solver.solve()
        except Exception as exc:  # noqa: BLE001 - a solver fault must not escape the loop
            self._prev[0] = 0.0
            self._solver.reset()
            t3 = time.perf_counter()
            return self._result(
                t, states, (t1 - t0, t2 - t1, t3 - t2), S, status=SOLVER_ERROR, message=str(exc)
            )
        if exitflag in (-1, -2) and b.servo[0] == 1.0:  # as the kernel: once more in the wider box
            b.servo[0] = 2.0
            self.backend.qp_data(q, t)
            b.servo[0] = 1.0
            b.servo[1 + 2 * self.n + self.m] += 1.0
            try:
                x, exitflag, lam, iterations = self._solver.solve()
            except Exception as exc:  # noqa: BLE001 - as above
                self._prev[0] = 0.0
                self._solver.reset()
                times = (t1 - t0, t2 - t1, 0.0)
                return self._result(t, states, times, S, status=SOLVER_ERROR, message=str(exc))
        t3 = time.perf_counter()
        times = (t1 - t0, t2 - t1, t3 - t2)
        if exitflag == -1:
            return self._relaxed_result(t, states, times, S)
        if DAQP_STATUS.get(exitflag) != OPTIMAL:
            self._prev[0] = 0.0
            status, msg = stop_reason(StepCode.NOT_OPTIMAL, exitflag)
            return self._result(t, states, times, S, status=status, message=msg)
        x = np.asarray(x, dtype=float)
        code = accept_code(kn.accept_entry(b.slots, b.fb, x, float(t)))
        if code != StepCode.OPTIMAL:
            status, msg = stop_reason(code, exitflag)
            return self._result(t, states, times, S, status=status, message=msg)
        return self._result(t, states, times, S, q_dot=x, active=self._active(lam), iterations=iterations)

    def _active(self, lam: Array) -> tuple[str, ...]:
        """Labels of the bounds and rows with a nonzero multiplier (cached by index set)."""
        idx = (np.abs(lam) > self.active_tol).nonzero()[0]
        key = idx.tobytes()
        out = self._active_cache.get(key)
        if out is None:
            labels = self.problem.all_labels
            out = tuple([labels[i] for i in idx.tolist()])
            if len(self._active_cache) < 4096:
                self._active_cache[key] = out
        return out

