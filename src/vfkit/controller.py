"""The control QP over both arms: assembly (``build``) and solution (``step``) with daqp.

Two backends compute the same QP: ``"compiled"`` (the default) runs ``vfkit.kernel``, one
numba call per step for kinematics, rows and objective; ``"reference"`` builds it from the
dqrobotics-backed ``Robot.state`` and each constraint's ``fill_rows``, and is the oracle
the compiled path is tested against (docs/controller.md).

min_{q_dot} 1/2 q_dot^T H q_dot + f^T q_dot  s.t.  W q_dot <= w,  lb <= q_dot <= ub.

Rows are normalised to unit norm before solving (zero rows guarded) and daqp runs with
``primal_tol = 1e-10``: its default absolute tolerance (1e-6) would accept violations of
squared-distance rows whose norms are about 1e-3 (docs/controller.md, discrete time).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from time import perf_counter as _clock
from typing import Any, NamedTuple

import daqp
import numpy as np

from vfkit import fixedla as fla
from vfkit import kernel as kn
from vfkit.chain import CH_WIDTH
from vfkit.constraints.base import RowConstraint
from vfkit.constraints.joint_limits import JointLimits
from vfkit.errors import ConfigError, NonFiniteInputError
from vfkit.layout import K_ROWS, arm_block
from vfkit.objectives.base import ObjectiveTerm, Pose
from vfkit.quat import Array
from vfkit.robots import Geom, Robot, RobotState, dq_from_pose

#: ControlResult.status values
OPTIMAL = "optimal"
INFEASIBLE = "infeasible"
SOLVER_ERROR = "solver_error"
LIMIT_VIOLATION = "velocity_limit_violation"

_DAQP_STATUS = {
    1: OPTIMAL,
    2: OPTIMAL,  # soft-optimal (no soft constraints used here)
    -1: INFEASIBLE,
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration_limit",
    -5: "nonconvex",
    -6: "overdetermined_initial_active_set",
}


class StepCode(IntEnum):
    """The first value the compiled step returns (``kernel.step_solve_entry``); codes 3 and
    4 are 2 + ``kernel.accept_kernel``'s code (1 non-finite, 2 over the velocity limits)."""

    OPTIMAL = 0
    BAD_INPUT = 1
    """A non-finite q, t or target (``Controller.validate_inputs`` names it)."""
    NOT_OPTIMAL = 2
    """daqp's exitflag is not 1 or 2 (the exitflag, -1 infeasible, says why)."""
    NON_FINITE_SOLUTION = 3
    OVER_VELOCITY_LIMITS = 4
    BUFFER_TOO_SMALL = 5
    """The state buffer S is smaller than ``kernel.step_buffer_shape``."""


#: ``kernel.step_entry``'s nonzero codes as StepCodes
_ENTRY_CODE = {1: StepCode.BAD_INPUT, 2: StepCode.BUFFER_TOO_SMALL}

#: the ControlResult status and message of a solution refused after the solve
_REFUSED = {
    StepCode.NON_FINITE_SOLUTION: (SOLVER_ERROR, "non-finite solution"),
    StepCode.OVER_VELOCITY_LIMITS: (LIMIT_VIOLATION, "solution outside the joint velocity limits"),
}


def _accept_code(acc: int) -> StepCode:
    """The StepCode of ``kernel.accept_kernel``'s / ``accept_entry``'s return value."""
    return StepCode(StepCode.NOT_OPTIMAL + acc) if acc != 0 else StepCode.OPTIMAL


def _not_optimal(code: StepCode, exitflag: int) -> tuple[str, str]:
    """(status, message) of a step that ends in a safe stop: daqp not optimal
    (``NOT_OPTIMAL`` with its exitflag) or a refused solution (``_REFUSED``)."""
    if code == StepCode.NOT_OPTIMAL:
        return _DAQP_STATUS.get(exitflag, f"daqp_exitflag_{exitflag}"), f"daqp exitflag {exitflag}"
    return _REFUSED[code]


_ROW_NORM_FLOOR = 1e-12
#: daqp's primal tolerance on the unit-norm rows (see ``excess_growth_tolerance``)
PRIMAL_TOL = 1e-10


def excess_growth_tolerance(row_norm: float, dt: float, primal_tol: float = PRIMAL_TOL) -> float:
    """The most a violated boundary row's excess may grow in one step of ``dt`` s under the
    relaxation's contract (docs/controller.md, "When rows conflict"): 2 dt primal_tol |W_k|,
    in the row's own unit (m for a signed distance, m^2 for a squared one).

    The relaxed QP bounds the row by W_k q_dot <= -rate_k - c_k (c_k the discrete-time
    correction): daqp holds the unit-norm row W_k / |W_k| to ``primal_tol`` and the slack's
    bound to ``primal_tol`` again, so W_k q_dot may exceed its bound by 2 primal_tol |W_k|
    for the step. Not in this bound: the change of the one-step linearisation error from
    one step to the next, which the correction (estimated at the previous step) cannot see;
    it is third order in dt."""
    return 2.0 * dt * primal_tol * row_norm
BACKENDS = ("compiled", "reference")


@dataclass(frozen=True)
class QP:
    """The assembled problem, testable on its own. W and w are before row normalisation."""

    H: Array
    f: Array
    W: Array
    w: Array
    lb: Array
    ub: Array
    labels: tuple[str, ...]
    bound_labels: tuple[str, ...]


class RowDiagnostic(NamedTuple):
    """One constraint row at one step (``ControlResult.diagnostics``), in metres.

    ``distance_m`` is the row's distance (the square root of a squared distance, or the
    signed one), ``bound_m`` its boundary at that time (without the margin), ``slack_m`` the
    signed room to the boundary: > 0 on the allowed side, < 0 when crossed by that much
    (bound - distance in a safe zone, distance - bound in a restricted one). Rows that are
    not distances (rate limits such as the entry-point speed) give NaN for all three.
    """

    distance_m: float
    """The row's distance (m): the square root of a squared distance, or the signed one
    (a plane's); NaN for a rate-limit row."""
    bound_m: float
    """The row's boundary at that time (m), without the constraint's ``margin_m`` allowance."""
    slack_m: float
    """The signed room to the boundary (m): > 0 on the allowed side, < 0 when crossed by
    that much (bound - distance in a safe zone, distance - bound in a restricted one)."""
    active: bool
    """Whether the row's multiplier was nonzero (it is in ``ControlResult.active``)."""


class _RowTable:
    """Which constraint owns each row and whether the kernel wrote its distance (built once
    per Controller; ``ControlResult.diagnostics`` uses it)."""

    __slots__ = ("blocks", "offset")

    def __init__(self, blocks: list[tuple[RowConstraint, slice, bool]], offset: int) -> None:
        self.blocks = tuple(blocks)
        #: flat index of row 0's distance in the step buffer (after the arm states)
        self.offset = offset

    def __repr__(self) -> str:
        labels = [label for con, _, _ in self.blocks for label in con.labels]
        kernel = sum(sl.stop - sl.start for _, sl, k in self.blocks if k)
        shown = ", ".join(labels[:4]) + (f", ... {labels[-1]}" if len(labels) > 4 else "")
        return (
            f"<row table: {len(labels)} rows in {len(self.blocks)} constraints ({shown}); "
            f"{kernel} computed by the kernel, {len(labels) - kernel} in Python>"
        )

    def diagnostics(self, res: ControlResult) -> dict[str, RowDiagnostic]:
        active = set(res.active)
        flat = res.step_buffer.reshape(-1) if res.step_buffer is not None else None
        out: dict[str, RowDiagnostic] = {}
        for con, sl, kernel in self.blocks:
            if kernel and flat is not None:
                D = flat[self.offset + sl.start : self.offset + sl.stop].tolist()
                vals = con.diagnostics_from_distances(D, res.t)
            else:
                vals = con.row_diagnostics(res.states, res.t)
            for label, (d, b, slack) in zip(con.labels, vals):
                out[label] = RowDiagnostic(float(d), float(b), float(slack), label in active)
        return out


class ControlResult(NamedTuple):
    """One step's outcome: q_dot (zero unless status is "optimal"), the reason, the labels of
    the active rows and bounds (nonzero multipliers), timings (s) and the arm states used.
    ``diagnostics()`` gives every row's distance, bound and slack by label."""

    q_dot: Array
    """The joint velocities to apply (rad/s, both arms' joints, R1's first); zero unless
    ``status`` is ``OPTIMAL``."""
    status: str
    """``OPTIMAL`` ("optimal"), ``INFEASIBLE``, ``SOLVER_ERROR``, ``LIMIT_VIOLATION`` or
    another daqp status; anything but ``OPTIMAL`` is a safe stop (zero ``q_dot``)."""
    active: tuple[str, ...]
    """Labels of the rows and joint bounds with a nonzero multiplier (the ones that shaped
    ``q_dot``)."""
    state_time_s: float
    """Wall-clock time (s) spent computing the arm states (0 when the compiled step does it
    all in one call)."""
    build_time_s: float
    """Wall-clock time (s) spent building the QP (rows, objective)."""
    solve_time_s: float
    """Wall-clock time (s) spent in the solver (daqp)."""
    states: tuple[RobotState, ...] = ()
    """The arm states (poses, Jacobians) the step used, one per arm."""
    iterations: int = 0
    """The solver's iterations (0 after a relaxed or failed solve)."""
    message: str = ""
    """Why the step did not give ``OPTIMAL``, or "relaxed"; empty otherwise."""
    relaxed: tuple[str, ...] = ()
    """Rows that gave way this step (the strict QP was infeasible; see ``Controller``)."""
    t: float = math.nan
    """The step's time (s)."""
    row_table: _RowTable | None = None
    """The controller's row table: which constraint owns each row (for ``diagnostics``)."""
    step_buffer: Array | None = None
    """The compiled step's output: the arm states, then each kernel row's distance
    (``vfkit.kernel.step_buffer_shape``); None on the reference backend."""

    @property
    def ok(self) -> bool:
        """``status == OPTIMAL``."""
        return self.status == OPTIMAL

    def diagnostics(self) -> dict[str, RowDiagnostic]:
        """Every constraint row of this step by label: (distance_m, bound_m, slack_m, active),
        see ``RowDiagnostic``. Computed on call from numbers the step kept (the compiled
        kernel's distances, or the states for rows computed in Python), so the step itself
        pays nothing for it. Empty for a result built without a controller."""
        if self.row_table is None or not self.states:
            return {}
        return self.row_table.diagnostics(self)


#: ``ControlResult.__new__``, which the step calls with keywords: a keyword call through the
#: class itself goes through a dict, about 1 us more per step at 1 kHz
_new_result = ControlResult.__new__
#: ``StepCode.OPTIMAL`` as a module global for the compiled step's one comparison (an enum
#: member read from its class costs several times an int comparison)
_STEP_OPTIMAL = StepCode.OPTIMAL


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


class KernelState:
    """One arm's kinematics from the compiled kernel, with the fields of ``RobotState``.

    Views into one step's state buffer (``vfkit.kernel`` S_* layout), made on access;
    ``J_pose`` (not needed by the controller) is computed by dqrobotics on demand.
    """

    __slots__ = ("robot", "_q", "_cols", "_S", "_n")

    def __init__(self, robot: Robot, q: Array, cols: slice, S: Array) -> None:
        self.robot = robot
        self._q = q
        self._cols = cols
        self._S = S
        self._n = robot.n

    @property
    def q(self) -> Array:
        return self._q[self._cols]

    @property
    def n(self) -> int:
        return self._n

    @property
    def pose(self) -> Array:
        return self._S[kn.S_POSE : kn.S_POSE + 8]

    @property
    def r(self) -> Array:
        return self._S[kn.S_POSE : kn.S_POSE + 4]

    @property
    def t(self) -> Array:
        return self._S[kn.S_T : kn.S_T + 3]

    @property
    def l(self) -> Array:  # noqa: E743 - RobotState's field name
        return self._S[kn.S_L : kn.S_L + 3]

    @property
    def m(self) -> Array:
        return self._S[kn.S_M : kn.S_M + 3]

    @property
    def shaft_start(self) -> Array:
        return self._S[kn.S_S : kn.S_S + 3]

    @property
    def K(self) -> Array:
        return self._S[kn.S_K : kn.S_K + K_ROWS * self._n].reshape(K_ROWS, self._n)

    @property
    def J_t(self) -> Array:
        return self.K[0:3]

    @property
    def J_l(self) -> Array:
        return self.K[3:6]

    @property
    def J_m(self) -> Array:
        return self.K[6:9]

    @property
    def J_r(self) -> Array:
        return self.K[9:13]

    @property
    def J_pose(self) -> Array:
        return np.asarray(self.robot.kinematics.pose_jacobian(self.q))

    @property
    def J_shaft_start(self) -> Array:
        return self.J_t - self.length_m * self.J_l

    @property
    def length_m(self) -> float:
        return self.robot.instrument.length_m

    @property
    def geom(self) -> Geom:
        g = self._S[kn.S_T : kn.S_K].tolist()
        return Geom(tuple(g[0:3]), tuple(g[3:6]), tuple(g[6:9]), tuple(g[9:12]))  # type: ignore[arg-type]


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
        if not robots:
            raise ConfigError("robots", robots, "one or two Robot objects")
        if backend not in BACKENDS:
            raise ConfigError("backend", backend, f"one of {BACKENDS}")
        self.backend = backend
        self.robots = tuple(robots)
        self.n = sum(r.n for r in self.robots)
        na = len(self.robots)
        self.constraints = tuple(constraints)
        self.objectives = tuple(objectives)
        self.joint_limits = joint_limits if joint_limits is not None else JointLimits(self.robots)
        labels: list[str] = []
        self._slices: list[slice] = []
        correct: list[bool] = []
        prio: list[int] = []
        bound: list[bool] = []
        for c in self.constraints:  # per row: label, correction, priority, boundary
            k = len(c.labels)
            self._slices.append(slice(len(labels), len(labels) + k))
            labels.extend(c.labels)
            for what, flags in (("corrections", tuple(c.corrections)), ("boundaries", tuple(c.boundaries))):
                if len(flags) != k:
                    raise ConfigError(f"{c.name}.{what}", flags, f"{k} flags (one per row)")
            correct.extend(c.corrections)
            bound.extend(c.boundaries)
            p = getattr(c, "priority", 2)
            if isinstance(p, bool) or not isinstance(p, int) or not 0 <= p <= 6:
                raise ConfigError(f"{c.name}.priority", p, "an integer from 0 to 6 (higher wins)")
            prio.extend([p] * k)
        if len(set(labels)) != len(labels):
            raise ConfigError("constraints", labels, "distinct row labels")
        #: the price of relaxing each row (per unit of its normalised rate), by priority
        self._relax_price = 10.0 ** np.array(prio, dtype=float)
        self._boundary = np.array(bound, dtype=bool)
        #: steps solved with relaxed rows, and how often each row gave way
        self.relaxed_steps = 0
        self.relaxed_counts: dict[str, int] = {}
        self.labels = tuple(labels)
        self.m = len(labels)
        self._correct = np.array(correct, dtype=float)
        cols = []
        j = 0
        for r in self.robots:
            cols.append(slice(j, j + r.n))
            j += r.n
        self._cols = cols
        self._robot_cols = tuple(zip(self.robots, cols))
        self._na, self._q_shape = na, (self.n,)
        # objective: constant terms (damping) are summed once, H and f
        self._H_const = np.zeros((self.n, self.n))
        self._f_const = np.zeros(self.n)
        kernel_terms: list[kn.KernelTerm] = []
        py_row_terms: list[ObjectiveTerm] = []
        self._py_add_terms: list[ObjectiveTerm] = []
        for term in self.objectives:
            if term.constant:
                term.add(self._H_const, self._f_const, (), (), 0.0)
                continue
            kt = term.kernel_term() if backend == "compiled" else None
            if kt is not None:
                kernel_terms.append(kt)
            elif term.n_rows > 0:
                py_row_terms.append(term)
            else:
                self._py_add_terms.append(term)
        # least-squares rows computed in Python (all of them on the reference path)
        self._py_row_terms: list[tuple[ObjectiveTerm, slice]] = []
        k = 0
        for term in py_row_terms:
            self._py_row_terms.append((term, slice(k, k + term.n_rows)))
            k += term.n_rows
        self._CA = np.zeros((k, K_ROWS * na))
        for term, sl in self._py_row_terms:
            term.init_coefficients(self._CA[sl])
        self._CA0 = self._CA.copy()
        self._b_obj = np.zeros(k)
        # constraint rows: kernel blocks and Python blocks
        krows: list[kn.KernelRow] = []
        kout: list[int] = []
        self._py_blocks: list[tuple[RowConstraint, slice]] = []
        table: list[tuple[RowConstraint, slice, bool]] = []
        for c, sl in zip(self.constraints, self._slices):
            kr = c.kernel_rows() if backend == "compiled" else None
            if kr is not None:
                if len(kr) != sl.stop - sl.start:
                    raise ConfigError(f"{c.name}.kernel_rows", len(kr), f"{sl.stop - sl.start} rows")
                for r in kr:  # the kernel reads arm states by index, unchecked
                    if not all(isinstance(a, int) and 0 <= a < na for a in r.arms):
                        raise ConfigError(f"{c.name}.arms", r.arms, f"arm indices 0 to {na - 1}")
                krows.extend(kr)
                kout.extend(range(sl.start, sl.stop))
            else:
                self._py_blocks.append((c, sl))
            table.append((c, sl, kr is not None))
        self._CW = np.zeros((self.m, K_ROWS * na))
        self._Kbd = np.zeros((K_ROWS * na, self.n))
        self._init_buffers(krows, kout, kernel_terms)
        self._row_table = _RowTable(table, na * self._ns)
        self.primal_tol = float(primal_tol)
        if self._use_c:
            kn.set_primal_tol(self._lay, self._fb, self.primal_tol)
        self.active_tol = float(active_tol)
        self._fb[self._lay[kn.L_ACTIVE_TOL]] = self.active_tol
        self._active_by_mask: dict[int, tuple[str, ...]] = {}
        self._sense = np.zeros(self.n + self.m, dtype=np.int32)
        self._zero = np.zeros(self.n)
        self._all_labels = self.joint_limits.labels + self.labels
        #: test hook: a callable(step_index) -> bool that makes the solver "fail" on that step
        self.solver_hook = solver_hook
        self._step_index = 0
        self._model: daqp.Model | None = None
        self._all_compiled = self._all_compiled_plan()
        self._active_cache: dict[bytes, tuple[str, ...]] = {}

    def _init_buffers(
        self, krows: list[kn.KernelRow], kout: list[int], kernel_terms: list[kn.KernelTerm]
    ) -> None:
        """Every work array as a view into one float and one int buffer (kernel.L_* layout):
        the compiled step is then one call with a handful of arguments."""
        na, n, m = len(self.robots), self.n, self.m
        nj = np.array([r.n for r in self.robots], dtype=np.int64)
        njmax = int(nj.max())
        nar = sum(kn.TERM_ROWS[t.op] for t in kernel_terms)
        fsz = kn.float_slots(n, m, na, njmax, len(krows), len(kernel_terms), nar)
        isz = kn.int_slots(na, len(krows), len(kernel_terms), n, m)
        lay = np.zeros(kn.N_LAYOUT, dtype=np.int64)
        lay[[kn.L_N, kn.L_M, kn.L_NA, kn.L_NJMAX]] = (n, m, na, njmax)
        lay[[kn.L_NKROWS, kn.L_NTERMS, kn.L_NAROWS]] = (len(krows), len(kernel_terms), nar)
        off = 0
        for slot, size in fsz.items():
            lay[slot] = off
            off += size
        fb = np.zeros(off)
        off = 0
        for slot, size in isz.items():
            lay[slot] = off
            off += size
        ib = np.zeros(max(off, 1), dtype=np.int64)
        self._lay, self._fb, self._ib = lay, fb, ib

        def fv(slot: int, *shape: int) -> Array:
            return fb[lay[slot] : lay[slot] + fsz[slot]].reshape(shape)

        def iv(slot: int, *shape: int) -> np.ndarray:
            return ib[lay[slot] : lay[slot] + isz[slot]].reshape(shape)

        self._nj, self._col0 = iv(kn.L_NJ, na), iv(kn.L_COL0, na)
        self._nj[:] = nj
        self._col0[:] = [c.start for c in self._cols]
        self._dh = fv(kn.L_DH, na, 5, njmax)
        self._chain = fv(kn.L_CHAIN, na, njmax + 1, CH_WIDTH)
        self._kind = iv(kn.L_KIND, na)
        for i, r in enumerate(self.robots):
            if r.chain is not None:  # a general chain (vfkit.chain): URDF, MDH, ...
                self._chain[i] = r.chain.packed(njmax)
                self._kind[i] = 1
            else:
                self._dh[i, :, : r.n] = np.asarray(r.dh, dtype=float)[:5]
        self._base = fv(kn.L_BASE, na, 8)
        self._base[:] = [dq_from_pose(r.base_position, r.base_rotation).vec8() for r in self.robots]
        self._L = fv(kn.L_LEN, na)
        self._L[:] = [r.instrument.length_m for r in self.robots]
        self._ns = kn.state_size(njmax)
        #: the per-step output of the kernel: arm states, then the row distances
        self._S_shape = kn.step_buffer_shape(na, self._ns, m)
        self._work = fv(kn.L_WORK, njmax + kn.WORK_EXTRA, 8)
        rip, rfp = kn.pack_rows(krows, kout)
        self._rip, self._rfp = iv(kn.L_RIP, len(krows), kn.N_IPAR), fv(kn.L_RFP, len(krows), kn.N_FPAR)
        self._rip[:] = rip
        self._rfp[:] = rfp
        tip, tfp = kn.pack_terms(kernel_terms)
        self._tip, self._tfp = iv(kn.L_TIP, len(kernel_terms), 4), fv(kn.L_TFP, len(kernel_terms), 8)
        self._tip[:] = tip
        self._tfp[:] = tfp
        self._W, self._w = fv(kn.L_W, m, n), fv(kn.L_w, m)
        self._v, self._rate = fv(kn.L_V, m), fv(kn.L_RATE, m)
        self._A_k, self._b_k = fv(kn.L_A, nar, n), fv(kn.L_B, nar)
        self._H, self._f = fv(kn.L_H, n, n), fv(kn.L_F, n)
        Hc, fc = self._H_const, self._f_const
        self._H_const, self._f_const = fv(kn.L_HC, n, n), fv(kn.L_FC, n)
        self._H_const[:] = Hc
        self._f_const[:] = fc
        corr = self._correct
        self._correct = fv(kn.L_CORR, m)
        self._correct[:] = corr
        self._prev = fv(kn.L_PREV, 2)  # (valid, t) of the previous optimal step
        self._prev_v, self._prev_rate = fv(kn.L_PREVV, m), fv(kn.L_PREVR, m)
        jl = self.joint_limits
        fv(kn.L_QMIN, n)[:] = jl.q_min
        fv(kn.L_QMAX, n)[:] = jl.q_max
        fv(kn.L_QDMAX, n)[:] = jl.q_dot_max
        fv(kn.L_ETAJL, 1)[:] = jl.eta
        self._A = fv(kn.L_AOUT, m, n)
        self._bupper, self._blower = fv(kn.L_BU, n + m), fv(kn.L_BL, n + m)
        self._blower[:] = -1e30
        self._targets = fv(kn.L_TG, na, 7)
        #: a solution beyond this |q_dot| is refused (limits plus solver round-off)
        self._v_accept = fv(kn.L_VACC, n)
        self._v_accept[:] = jl.q_dot_max * (1.0 + 1e-6) + 1e-9
        self._x, self._lam = fv(kn.L_X, n), fv(kn.L_LAM, n + m)
        #: the whole step (rows, objective and daqp) in one compiled call (kernel.daqp_c_ready)
        self._use_c = self._all_compiled_plan() and kn.daqp_c_ready()
        if self._use_c:
            kn.fill_daqp_structs(lay, ib, fb, n, m)

    def _all_compiled_plan(self) -> bool:
        return self.backend == "compiled" and not (
            self._py_blocks or self._py_row_terms or self._py_add_terms
        )

    # -- assembly ---------------------------------------------------------------------
    def states(self, q: Array) -> tuple[RobotState, ...]:
        """Each arm's RobotState at q (all joints); q must be finite."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ConfigError("q", q.shape, f"an array of shape ({self.n},)")
        if self.backend == "compiled":
            S = np.empty((len(self.robots), self._ns))
            kn.any_kinematics(
                self._dh, self._chain, self._kind, self._nj, self._base, self._L, self._col0, q, S, self._work
            )
            return self._kernel_states(q, S)
        return tuple(r.state_unchecked(q[c]) for r, c in zip(self.robots, self._cols))

    def _kernel_states(self, q: Array, S: Array) -> tuple[RobotState, ...]:
        rc = self._robot_cols
        out: Any
        if len(rc) == 2:  # the usual two arms without a generator (a 1 kHz loop pays for it)
            (r0, c0), (r1, c1) = rc
            out = (KernelState(r0, q, c0, S[0]), KernelState(r1, q, c1, S[1]))
        else:
            out = tuple(KernelState(r, q, c, S[i]) for i, (r, c) in enumerate(rc))
        return out  # KernelState has RobotState's fields (duck-typed)

    def _python_rows(self, states: Sequence[RobotState], t: float, targets: Sequence[Pose]) -> None:
        """The rows and terms computed in Python (all of them on the reference path)."""
        Kbd = self._Kbd
        for i, (s, c) in enumerate(zip(states, self._cols)):
            Kbd[arm_block(i), c] = s.K
        if self._py_blocks:
            C = self._CW
            C[:] = 0.0
            W, w, v, rate = self._W, self._w, self._v, self._rate
            for con, sl in self._py_blocks:
                con.fill_rows(states, t, C[sl], w[sl], v[sl], rate[sl])
                W[sl] = fla.matmul(C[sl], Kbd)
        if self._py_row_terms:
            C, b = self._CA, self._b_obj
            C[:] = self._CA0
            for term, sl in self._py_row_terms:
                term.fill_rows(C[sl], b[sl], states, targets, t)
            A = fla.matmul(C, Kbd)
            self._H += fla.gram(A)
            self._f += fla.vecmat(b, A)
        for term in self._py_add_terms:
            term.add(self._H, self._f, states, targets, t)

    def _fill(
        self, q: Array, t: float, targets: Sequence[Pose], finish: bool = False
    ) -> tuple[tuple[RobotState, ...], Array | None]:
        """Compute this step's states, W, w, v, rate, H and f into the work arrays; with
        ``finish`` (compiled, all rows in the kernel) also the daqp data of ``_qp_data``.
        Returns the states and the compiled step's output buffer (None on the reference path)."""
        if self.backend == "reference":
            states = self.states(q)
            self._H[:] = self._H_const
            self._f[:] = self._f_const
            self._python_rows(states, t, targets)
            return states, None
        self._pack_targets(targets)
        S = np.empty(self._S_shape)
        rc = kn.step_entry(self._lay, self._ib, self._fb, q, float(t), S, finish)
        if rc != 0:
            self._kernel_failed(_ENTRY_CODE[rc], q, t, targets)
        states = self._kernel_states(q, S)
        if not self._all_compiled:
            self._python_rows(states, t, targets)
        return states, S

    def _kernel_failed(self, code: StepCode, q: Array, t: float, targets: Sequence[Pose]) -> None:
        """Raise for ``BAD_INPUT`` (naming the input) or ``BUFFER_TOO_SMALL``."""
        if code == StepCode.BAD_INPUT:
            self.validate_inputs(q, t, targets)  # raises with the field's name
            raise NonFiniteInputError("inputs", "?")  # pragma: no cover - kernel and check agree
        raise RuntimeError(f"kernel step refused its buffers (code {int(code)})")  # pragma: no cover

    def _pack_targets(self, targets: Sequence[Pose]) -> None:
        tg = self._targets
        for i, p in enumerate(targets):
            try:
                tg[i, 0:3] = p.t
                tg[i, 3:7] = p.r
            except (ValueError, TypeError, AttributeError):
                raise ConfigError(
                    f"targets[{i}]", p, "a Pose: t of shape (3,) in m and r, a unit quaternion of shape (4,)"
                ) from None

    def build(self, states: Sequence[RobotState], t: float, targets: Sequence[Pose]) -> QP:
        """Assemble the continuous-time QP at the configuration of ``states`` (copies of the
        work arrays), e.g. for tests and inspection; ``step`` solves it with the
        discrete-time correction of its rows."""
        q = np.concatenate([s.q for s in states])
        if len(targets) != len(self.robots):
            targets = [Pose(s.t, s.r) for s in states]
        self._fill(q, t, targets)
        lb, ub = self.joint_limits.bounds(q)
        return QP(
            self._H.copy(), self._f.copy(), self._W.copy(), self._w.copy(), lb, ub,
            self.labels, self.joint_limits.labels,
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

    def _discrete_correction(self, t: float, w: Array) -> Array:
        """Tighten rows by what the previous 1 ms step actually lost to linearisation.

        The VFI guarantee is for continuous time; with an Euler step a squared distance also
        changes by a second-order term (sliding along an entry sphere at speed u adds about
        (u dt)^2 per step, unseen by the row). After each optimal step the predicted rate of
        each row's excess v is kept; at the next step the measured change of v minus the
        prediction is that error, and w is tightened by its positive part over the step.
        Skipped after a failed step, a reset or a time step outside (0, 0.1] s.
        (The compiled backend does the same in ``kernel.finish_kernel``.)
        """
        if self._prev[0] == 0.0 or not self.m:
            return w
        h = t - self._prev[1]
        if not 0.0 < h <= 0.1:
            return w
        err = (self._v - self._prev_v) - self._prev_rate * h
        return w - np.maximum(err, 0.0) * self._correct / h

    def _qp_data(self, q: Array, t: float) -> None:
        """Bounds, corrected w and unit-norm rows into the daqp arrays."""
        n = self.n
        if self.backend == "compiled":
            kn.finish_entry(self._lay, self._fb, q, float(t))
            return
        lb, ub = self.joint_limits.bounds(q)
        W = self._W
        w = self._discrete_correction(t, self._w)
        # unit-norm rows; a (near-)zero row keeps its sign through the floor
        scale = 1.0 / np.maximum(np.sqrt((W * W).sum(axis=1)), _ROW_NORM_FLOOR)
        self._A[:] = W * scale[:, None]
        self._bupper[:n] = ub
        self._bupper[n:] = w * scale
        self._blower[:n] = lb

    def _solve(self) -> tuple[Array, int, Array, int]:
        """One daqp solve with a workspace reused across steps (x, exitflag, lam, iterations)."""
        model = self._model
        if model is None:
            model = daqp.Model()
            flag, _ = model.setup(self._H, self._f, self._A, self._bupper, self._blower, self._sense)
            if flag < 0:
                return self._zero.copy(), int(flag), self._zero, 0
            settings = model.settings
            settings["primal_tol"] = self.primal_tol
            model.settings = settings
            self._model = model
        else:
            if self.m:
                model.update(H=self._H, f=self._f, A=self._A, bupper=self._bupper, blower=self._blower)
            else:  # daqp 0.11 cannot update an empty A
                model.update(H=self._H, f=self._f, bupper=self._bupper, blower=self._blower)
        x, _, exitflag, info = model.solve()
        return x, int(exitflag), info["lam"], int(info.get("iterations", 0))

    def _solve_relaxed(self) -> tuple[Array, int, tuple[str, ...], Array]:
        """The QP with the rows allowed to give way, when the strict one is infeasible.

        Each row k gets a slack s_k >= 0: W_k q_dot - s_k <= w_k, priced at
        10^priority s_k + 1e-3 s_k^2 / 2 (exact penalty: a row gives way only when nothing
        cheaper can). A boundary row may give way only down to "its excess does not grow"
        (W_k q_dot <= -rate_k, i.e. s_k <= max(0, -rate_k - w_k)): a violated boundary is
        returned to more slowly, never left further; a satisfied one is not relaxed at
        all. A rate-limit row (the entry-point speed) may give way entirely. Joint position
        and velocity limits stay hard. Returns (q_dot, exitflag, relaxed labels, lam).
        """
        n, m = self.n, self.m
        A = self._A
        bu_rows = self._bupper[n:]
        norms = np.maximum(np.sqrt((self._W * self._W).sum(axis=1)), _ROW_NORM_FLOOR)
        # W_k q_dot - s_k <= w_corr_k (this step's w with the discrete-time correction c_k =
        # w_k - w_corr_k >= 0) and s_k <= -rate_k - w_k give W_k q_dot <= -rate_k - c_k: the
        # excess does not grow over the step, its one-step linearisation error included
        # (bounded by -rate_k alone, a boundary sliding at u left by about (u dt)^2 a step)
        smax = np.where(self._boundary, np.maximum(0.0, -self._rate - self._w) / norms, 1e30)
        idx = np.flatnonzero(smax > 0.0)
        r = idx.size
        if r == 0:
            return self._zero.copy(), -1, (), np.zeros(n + m)
        H2 = np.zeros((n + r, n + r))
        H2[:n, :n] = self._H
        H2[n:, n:] = 1e-3 * np.eye(r)
        f2 = np.concatenate((self._f, self._relax_price[idx]))
        A2 = np.zeros((m, n + r))
        A2[:, :n] = A
        A2[idx, n + np.arange(r)] = -1.0
        bu2 = np.concatenate((self._bupper[:n], smax[idx], bu_rows))
        bl2 = np.concatenate((self._blower[:n], np.zeros(r), np.full(m, -1e30)))
        x, _, exitflag, info = daqp.solve(
            H2, f2, A2, bu2, bl2, np.zeros(n + r + m, dtype=np.int32), primal_tol=self.primal_tol
        )
        if exitflag not in (1, 2):
            return self._zero.copy(), int(exitflag), (), np.zeros(n + m)
        x = np.asarray(x, dtype=float)
        s = x[n:]
        gave = tuple(self.labels[int(k)] for k, sk in zip(idx, s) if sk > 1e-9)
        lam = info["lam"]
        lam_std = np.concatenate((lam[:n], lam[n + r :]))
        return x[:n].copy(), int(exitflag), gave, lam_std

    def _relaxed_result(
        self, t: float, states: tuple[RobotState, ...], times: tuple[float, float, float],
        S: Array | None,
    ) -> ControlResult:
        """Solve the relaxed QP after an infeasible strict one; a safe stop if even that fails."""
        x, exitflag, gave, lam = self._solve_relaxed()
        if exitflag not in (1, 2):
            self._prev[0] = 0.0
            return self._result(
                t, states, times, S, status=INFEASIBLE,
                message=f"infeasible even with every row relaxed to 'its excess does not grow' "
                f"(daqp exitflag {exitflag})",
            )
        code = _accept_code(kn.accept_kernel(
            x, self._v_accept, self._W, self._v, self._rate, float(t), self._prev, self._prev_v,
            self._prev_rate,
        ))
        if code != StepCode.OPTIMAL:
            return self._result(t, states, times, S, status=_REFUSED[code][0], message="relaxed solve")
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
        return _new_result(
            ControlResult, q_dot=self._zero.copy() if q_dot is None else q_dot, status=status, active=active,
            state_time_s=times[0], build_time_s=times[1], solve_time_s=times[2], states=states,
            iterations=iterations, message=message, relaxed=relaxed, t=float(t),
            row_table=self._row_table, step_buffer=S,
        )

    # -- solve ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous step (after a jump in q or time, e.g. a simulator reset)."""
        self._prev[0] = 0.0

    def _step_c(self, q: Array, t: float, targets: Sequence[Pose]) -> ControlResult:
        """``step`` as one compiled call: kernel, daqp's C solve and the acceptance checks."""
        t0 = _clock()
        S = np.empty(self._S_shape)
        arrays = _two_target_arrays(targets) if len(targets) == 2 else None
        if arrays is not None:
            out = kn.step_solve_entry2(self._lay, self._ib, self._fb, q, float(t), S, *arrays)
        else:
            if not all(isinstance(p, tuple) for p in targets):  # dqrobotics DQ targets
                targets = [p if isinstance(p, tuple) else Pose.from_dq(p) for p in targets]
            self._pack_targets(targets)
            out = kn.step_solve_entry(self._lay, self._ib, self._fb, q, float(t), S)
        return self._kernel_result(q, t, targets, S, out, t0, _clock())

    def _kernel_result(
        self, q: Array, t: float, targets: Sequence[Pose], S: Array,
        out: tuple[int, int, int, int, float], t0: float, t1: float,
    ) -> ControlResult:
        """The ControlResult of a compiled step that returned ``out`` = (code, exitflag,
        iterations, active mask, solve seconds) with its state buffer ``S`` (``_step_c``, and
        ``vfkit.sim.compiled`` for the steps its compiled loop hands back)."""
        code, exitflag, iterations, mask, solve_s = out
        if code != _STEP_OPTIMAL:
            return self._kernel_stop(StepCode(code), exitflag, q, t, targets, S, t1 - t0 - solve_s, solve_s)
        self._step_index += 1
        states = self._kernel_states(q, S)
        active = self._active_by_mask.get(mask) if mask >= 0 else None
        if active is None:
            active = self._active(self._lam)
            if mask >= 0 and len(self._active_by_mask) < 4096:
                self._active_by_mask[mask] = active
        return _new_result(
            ControlResult, q_dot=self._x.copy(), status=OPTIMAL, active=active, state_time_s=0.0,
            build_time_s=t1 - t0 - solve_s, solve_time_s=solve_s, states=states,
            iterations=iterations, message="", relaxed=(), t=float(t), row_table=self._row_table,
            step_buffer=S,
        )

    def _kernel_stop(
        self, code: StepCode, exitflag: int, q: Array, t: float, targets: Sequence[Pose], S: Array,
        build_s: float, solve_s: float,
    ) -> ControlResult:
        """``_kernel_result`` for any code but ``OPTIMAL``: raise for a bad input, else the
        relaxed solve (daqp infeasible) or a safe stop."""
        if code == StepCode.BAD_INPUT or code == StepCode.BUFFER_TOO_SMALL:
            self._kernel_failed(code, q, t, targets)
        self._step_index += 1
        states = self._kernel_states(q, S)
        times = (0.0, build_s, solve_s)
        if code == StepCode.NOT_OPTIMAL and exitflag == -1:
            return self._relaxed_result(t, states, times, S)
        status, msg = _not_optimal(code, exitflag)
        return self._result(t, states, times, S, status=status, message=msg)

    def step(self, q: Array, t: float, targets: Sequence[Pose]) -> ControlResult:
        """Solve one control step. Never raises for a failed QP; never returns NaN."""
        if (  # the compiled step with a float64 q as the live loop and the simulator pass it
            self._use_c and self.solver_hook is None and type(q) is _ND and q.dtype is _F64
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
        if self._use_c and self.solver_hook is None:
            if q.dtype != np.float64 or not q.flags.c_contiguous:
                q = np.ascontiguousarray(q, dtype=np.float64)
            return self._step_c(q, t, targets)
        t0 = time.perf_counter()
        if self.backend == "reference":
            self.validate_inputs(q, t, targets)
        fused = self._all_compiled
        states, S = self._fill(q, t, targets, finish=fused)
        t1 = time.perf_counter()
        if not fused:
            self._qp_data(q, t)
        t2 = time.perf_counter()
        self._step_index += 1
        try:
            if self.solver_hook is not None and self.solver_hook(self._step_index):  # type: ignore[operator]
                raise RuntimeError("solver failure injected by solver_hook")
            x, exitflag, lam, iterations = self._solve()
        except Exception as exc:  # noqa: BLE001 - a solver fault must not escape the loop
            self._prev[0] = 0.0
            self._model = None
            t3 = time.perf_counter()
            return self._result(
                t, states, (t1 - t0, t2 - t1, t3 - t2), S, status=SOLVER_ERROR, message=str(exc)
            )
        t3 = time.perf_counter()
        times = (t1 - t0, t2 - t1, t3 - t2)
        if exitflag == -1:
            return self._relaxed_result(t, states, times, S)
        if _DAQP_STATUS.get(exitflag) != OPTIMAL:
            self._prev[0] = 0.0
            status, msg = _not_optimal(StepCode.NOT_OPTIMAL, exitflag)
            return self._result(t, states, times, S, status=status, message=msg)
        x = np.asarray(x, dtype=float)
        code = _accept_code(kn.accept_entry(self._lay, self._fb, x, float(t)))
        if code != StepCode.OPTIMAL:
            status, msg = _not_optimal(code, exitflag)
            return self._result(t, states, times, S, status=status, message=msg)
        return self._result(t, states, times, S, q_dot=x, active=self._active(lam), iterations=iterations)

    def _active(self, lam: Array) -> tuple[str, ...]:
        """Labels of the bounds and rows with a nonzero multiplier (cached by index set)."""
        idx = (np.abs(lam) > self.active_tol).nonzero()[0]
        key = idx.tobytes()
        out = self._active_cache.get(key)
        if out is None:
            labels = self._all_labels
            out = tuple([labels[i] for i in idx.tolist()])
            if len(self._active_cache) < 4096:
                self._active_cache[key] = out
        return out
