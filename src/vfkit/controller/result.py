"""What one control step returns, and why: ``ControlResult``, the step codes of the compiled
step (``StepCode``, the kernel's own: ``vfkit.kernel.codes``), the one mapping from a code and
daqp's exitflag to a status and message (``stop_reason``), the per-row diagnostics and the
assembled ``QP`` (docs/controller.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vfkit import kernel as kn
from vfkit.constraints.base import RowConstraint
from vfkit.kernel.codes import StepCode
from vfkit.layout import K_ROWS
from vfkit.quat import Array
from vfkit.robots import Geom, Robot, RobotState

#: ControlResult.status values
OPTIMAL = "optimal"
INFEASIBLE = "infeasible"
SOLVER_ERROR = "solver_error"
LIMIT_VIOLATION = "velocity_limit_violation"

DAQP_STATUS = {
    1: OPTIMAL,
    2: OPTIMAL,  # soft-optimal (no soft constraints used here)
    -1: INFEASIBLE,
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration_limit",
    -5: "nonconvex",
    -6: "overdetermined_initial_active_set",
}


#: the ControlResult status and message of a solution refused after the solve
REFUSED = {
    StepCode.NON_FINITE_SOLUTION: (SOLVER_ERROR, "non-finite solution"),
    StepCode.OVER_VELOCITY_LIMITS: (LIMIT_VIOLATION, "solution outside the joint velocity limits"),
}


def accept_code(acc: int) -> StepCode:
    """``kernel.accept_kernel``'s / ``accept_entry``'s return value (a step code) as a StepCode."""
    return StepCode(acc)


def stop_reason(code: StepCode, exitflag: int) -> tuple[str, str]:
    """(status, message) of a step that ends in a safe stop: daqp not optimal
    (``NOT_OPTIMAL`` with its exitflag) or a refused solution (``REFUSED``)."""
    if code == StepCode.NOT_OPTIMAL:
        return DAQP_STATUS.get(exitflag, f"daqp_exitflag_{exitflag}"), f"daqp exitflag {exitflag}"
    return REFUSED[code]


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


class RowTable:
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
    row_table: RowTable | None = None
    """The controller's row table: which constraint owns each row (for ``diagnostics``)."""
    step_buffer: Array | None = None
    """The compiled step's output: the arm states, then each kernel row's distance
    (``vfkit.kernel.step_buffer_shape``); None on the reference backend."""

    @property
    def ok(self) -> bool:
        """``status == OPTIMAL``."""
        return self.status == OPTIMAL

    @property
    def row_budget_hits(self) -> int:
        """How many steps so far found more mesh keep-out rows than a constraint's
        ``max_rows`` (summed over the controller's mesh keep-outs, as of now: a counter that
        the step increments; docs/anatomy.md). 0 for a result built without a controller."""
        if self.row_table is None:
            return 0
        return sum(int(getattr(con, "budget_hits", 0)) for con, _, _ in self.row_table.blocks)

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
new_result = ControlResult.__new__
#: ``StepCode.OPTIMAL`` as a module global for the compiled step's one comparison (an enum
#: member read from its class costs several times an int comparison)
STEP_OPTIMAL = StepCode.OPTIMAL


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


