"""The control QP over both arms: assembly (``build``) and solution (``step``) with daqp.

min_{q_dot} 1/2 q_dot^T H q_dot + f^T q_dot  s.t.  W q_dot <= w,  lb <= q_dot <= ub.

Rows are normalised to unit norm before solving (zero rows guarded) and daqp runs with
``primal_tol = 1e-10``: its default absolute tolerance (1e-6) would accept violations of
squared-distance rows whose norms are about 1e-3 (REFERENCE.md section 10).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import daqp
import numpy as np

from vfkit.constraints.base import CoefficientRows, RowConstraint, VFIConstraint
from vfkit.constraints.joint_limits import JointLimits
from vfkit.errors import ConfigError, NonFiniteInputError
from vfkit.objectives.base import ObjectiveTerm, Pose
from vfkit.quat import Array
from vfkit.robots import Robot, RobotState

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

_ROW_NORM_FLOOR = 1e-12
_PAD4 = (0.0, 0.0, 0.0, 0.0)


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


class ControlResult(NamedTuple):
    """One step's outcome: q_dot (zero unless status is "optimal"), the reason, the labels of
    the active rows and bounds (nonzero multipliers), timings (s) and the arm states used."""

    q_dot: Array
    status: str
    active: tuple[str, ...]
    state_time_s: float
    build_time_s: float
    solve_time_s: float
    states: tuple[RobotState, ...] = ()
    iterations: int = 0
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status == OPTIMAL


def _check_finite(name: str, value: Array | float) -> None:
    a = np.asarray(value, dtype=float)
    if not np.isfinite(a).all():
        raise NonFiniteInputError(name, a.tolist())


class Controller:
    """One QP per control step over q_dot = [q_dot_1; q_dot_2]."""

    def __init__(
        self,
        *,
        robots: Sequence[Robot],
        constraints: Sequence[RowConstraint],
        objectives: Sequence[ObjectiveTerm],
        joint_limits: JointLimits | None = None,
        primal_tol: float = 1e-10,
        active_tol: float = 1e-9,
        solver_hook: object = None,
    ) -> None:
        if not robots:
            raise ConfigError("robots", robots, "one or two Robot objects")
        self.robots = tuple(robots)
        self.n = sum(r.n for r in self.robots)
        self.constraints = tuple(constraints)
        self.objectives = tuple(objectives)
        self.joint_limits = joint_limits if joint_limits is not None else JointLimits(self.robots)
        labels: list[str] = []
        self._slices: list[slice] = []
        for c in self.constraints:
            k = len(c.labels)
            self._slices.append(slice(len(labels), len(labels) + k))
            labels.extend(c.labels)
        if len(set(labels)) != len(labels):
            raise ConfigError("constraints", labels, "distinct row labels")
        self.labels = tuple(labels)
        self.m = len(labels)
        # Rows of W and of the least-squares objective A are linear in each arm's stacked
        # K = [J_t; J_l; J_m; J_r] (13 x 6): the terms write plain-float coefficients C and
        # one product C blockdiag(K_1, K_2) per step replaces a few small products per row.
        na = len(self.robots)
        self._Kbd = np.zeros((13 * na, self.n))
        self._kb_rows = [slice(13 * i, 13 * i + 13) for i in range(na)]
        cols = []
        j = 0
        for r in self.robots:
            cols.append(slice(j, j + r.n))
            j += r.n
        self._kb_cols = cols
        self._fast: list[tuple[VFIConstraint, int]] = []
        self._multi: list[tuple[CoefficientRows, slice]] = []
        self._generic: list[tuple[RowConstraint, slice]] = []
        sgn = np.ones(self.m)
        for c, sl in zip(self.constraints, self._slices):
            if isinstance(c, VFIConstraint):
                self._fast.append((c, sl.start))
                sgn[sl.start] = c.sign
            elif isinstance(c, CoefficientRows):
                self._multi.append((c, sl))
                sgn[sl] = c.signs
            else:
                self._generic.append((c, sl))
        self._sgn = sgn[:, None]
        self._CW = np.zeros((self.m, 13 * na))
        self._v = np.zeros(self.m)
        self._rate = np.zeros(self.m)
        mask = np.zeros(self.m)
        for c, k in self._fast:
            mask[k] = 1.0 if c.discrete_correction else 0.0
        self._correct = mask
        self._prev: tuple[float, Array, Array] | None = None  # (t, v, dv/dt predicted)
        # coefficient rows are assembled as tuples (one array built per step); generic rows
        # stay zero here and are written after the product
        zero_row = (0.0,) * (13 * na)
        self._rows: list[tuple[float, ...]] = [zero_row] * self.m
        self._pads = [((0.0,) * (13 * i), (0.0,) * (13 * (na - i) - 9)) for i in range(na)]
        # terms whose (H, f) never change (damping) are summed once here
        self._H_const = np.zeros((self.n, self.n))
        f_const = np.zeros(self.n)
        self._varying = []
        self._row_terms: list[tuple[ObjectiveTerm, slice]] = []
        k = 0
        for term in self.objectives:
            if getattr(term, "constant", False):
                term.add(self._H_const, f_const, (), (), 0.0)
            elif term.n_rows > 0:
                self._row_terms.append((term, slice(k, k + term.n_rows)))
                k += term.n_rows
            else:
                self._varying.append(term)
        self._CA = np.zeros((k, 13 * na))
        for term, sl in self._row_terms:
            term.init_coefficients(self._CA[sl])
        self._b_obj = np.zeros(k)
        self.primal_tol = float(primal_tol)
        self.active_tol = float(active_tol)
        self._W = np.zeros((self.m, self.n))
        self._w = np.zeros(self.m)
        self._blower = np.full(self.n + self.m, -1e30)
        self._bupper = np.zeros(self.n + self.m)
        self._sense = np.zeros(self.n + self.m, dtype=np.int32)
        self._zero = np.zeros(self.n)
        self._all_labels = self.joint_limits.labels + self.labels
        #: a solution beyond this |q_dot| is refused (limits plus solver round-off)
        self._v_accept = self.joint_limits.q_dot_max * (1.0 + 1e-6) + 1e-9
        #: test hook: a callable(step_index) -> bool that makes the solver "fail" on that step
        self.solver_hook = solver_hook
        self._step_index = 0

    # -- assembly ---------------------------------------------------------------------
    def states(self, q: Array) -> tuple[RobotState, ...]:
        """Each arm's RobotState at q (all 12 joints); q must be finite."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ConfigError("q", q.shape, f"an array of shape ({self.n},)")
        out = []
        i = 0
        for r in self.robots:
            out.append(r.state_unchecked(q[i : i + r.n]))
            i += r.n
        return tuple(out)

    def _fill(
        self, states: Sequence[RobotState], t: float, targets: Sequence[Pose]
    ) -> tuple[Array, Array]:
        Kbd = self._Kbd
        for s, krows, kcols in zip(states, self._kb_rows, self._kb_cols):
            Kbd[krows, kcols] = s.K
        C, b = self._CA, self._b_obj
        for term, sl in self._row_terms:
            term.fill_rows(C[sl], b[sl], states, targets, t)
        A = C @ Kbd
        H = A.T @ A + self._H_const
        f = A.T @ b
        for term in self._varying:
            term.add(H, f, states, targets, t)
        w = self._w
        rows = self._rows
        pad = self._pads
        v, rate = self._v, self._rate
        for vfi, k in self._fast:
            cblocks, w[k], v[k], rate[k] = vfi.row(states, t)
            if len(cblocks) == 1:
                arm, coeffs = cblocks[0]
                rows[k] = pad[arm][0] + coeffs + pad[arm][1]
            elif len(cblocks) == 2 and cblocks[0][0] == 0 and cblocks[1][0] == 1:
                rows[k] = cblocks[0][1] + _PAD4 + cblocks[1][1] + _PAD4
            else:
                full = [0.0] * (13 * len(self.robots))
                for arm, coeffs in cblocks:
                    full[13 * arm : 13 * arm + 9] = coeffs
                rows[k] = tuple(full)
        for mc, sl in self._multi:
            k = sl.start
            for cblocks, w[k] in mc.rows(states, t):
                arm, coeffs = cblocks[0]
                rows[k] = pad[arm][0] + coeffs + pad[arm][1]
                k += 1
        CW = np.array(rows) if rows else self._CW
        W = (CW @ Kbd) * self._sgn
        for other, sl in self._generic:
            other.fill(states, t, W[sl], w[sl])
        self._W = W
        return H, f

    def build(self, states: Sequence[RobotState], t: float, targets: Sequence[Pose]) -> QP:
        """Assemble the continuous-time QP (copies of the work arrays), e.g. for tests and
        inspection; ``step`` solves it with the discrete-time correction of its rows."""
        q = np.concatenate([s.q for s in states])
        H, f = self._fill(states, t, targets)
        lb, ub = self.joint_limits.bounds(q)
        return QP(H, f, self._W.copy(), self._w.copy(), lb, ub, self.labels, self.joint_limits.labels)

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
        """
        prev = self._prev
        if prev is None or not self.m:
            return w
        t_prev, v_prev, rate_prev = prev
        h = t - t_prev
        if not 0.0 < h <= 0.1:
            return w
        err = (self._v - v_prev) - rate_prev * h
        return w - np.maximum(err, 0.0) * self._correct / h

    # -- solve ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous step (after a jump in q or time, e.g. a simulator reset)."""
        self._prev = None

    def step(self, q: Array, t: float, targets: Sequence[Pose]) -> ControlResult:
        """Solve one control step. Never raises for a failed QP; never returns NaN."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ConfigError("q", q.shape, f"an array of shape ({self.n},)")
        self.validate_inputs(q, t, targets)
        t0 = time.perf_counter()
        states = self.states(q)
        t1 = time.perf_counter()
        H, f = self._fill(states, t, targets)
        lb, ub = self.joint_limits.bounds(q)
        W, w = self._W, self._w
        w = self._discrete_correction(t, w)
        # unit-norm rows; a (near-)zero row keeps its sign through the floor
        scale = 1.0 / np.maximum(np.sqrt((W * W).sum(axis=1)), _ROW_NORM_FLOOR)
        A = W * scale[:, None]
        bu = self._bupper
        bu[: self.n] = ub
        bu[self.n :] = w * scale
        bl = self._blower
        bl[: self.n] = lb
        t2 = time.perf_counter()
        self._step_index += 1
        try:
            if self.solver_hook is not None and self.solver_hook(self._step_index):  # type: ignore[operator]
                raise RuntimeError("solver failure injected by solver_hook")
            x, _, exitflag, info = daqp.solve(
                H, f, A, bu, bl, self._sense, primal_tol=self.primal_tol
            )
        except Exception as exc:  # noqa: BLE001 - a solver fault must not escape the loop
            self._prev = None
            t3 = time.perf_counter()
            return ControlResult(
                self._zero.copy(), SOLVER_ERROR, (), t1 - t0, t2 - t1, t3 - t2, states,
                message=str(exc),
            )
        t3 = time.perf_counter()
        status = _DAQP_STATUS.get(int(exitflag), f"daqp_exitflag_{int(exitflag)}")
        if status != OPTIMAL:
            self._prev = None
            return ControlResult(
                self._zero.copy(), status, (), t1 - t0, t2 - t1, t3 - t2, states,
                message=f"daqp exitflag {int(exitflag)}",
            )
        x = np.asarray(x, dtype=float)
        if not math.isfinite(float(x.sum())):
            self._prev = None
            return ControlResult(
                self._zero.copy(), SOLVER_ERROR, (), t1 - t0, t2 - t1, t3 - t2, states,
                message="non-finite solution",
            )
        if (np.abs(x) > self._v_accept).any():
            self._prev = None
            return ControlResult(
                self._zero.copy(), LIMIT_VIOLATION, (), t1 - t0, t2 - t1, t3 - t2, states,
                message="solution outside the joint velocity limits",
            )
        self._prev = (t, self._v.copy(), W @ x + self._rate)
        lam = info["lam"]
        labels = self._all_labels
        active = tuple([labels[i] for i in (np.abs(lam) > self.active_tol).nonzero()[0].tolist()])
        return ControlResult(
            x, OPTIMAL, active, t1 - t0, t2 - t1, t3 - t2, states, int(info.get("iterations", 0))
        )
