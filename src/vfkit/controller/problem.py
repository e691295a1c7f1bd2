"""The control problem as one table, independent of how it is computed.

``Problem`` holds what the QP is made of: the arms and their columns of q_dot, every
constraint row (label, owner, discrete-time correction flag, boundary flag, priority and the
price of relaxing it), the joint limits and the objective terms, with the constant terms
(damping) summed once. Both backends (``vfkit.controller.backends``) compute this problem;
``PythonRows`` is the part either of them runs in Python: rows through
``RowConstraint.fill_rows`` and objective terms through ``fill_rows`` / ``add``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vfkit import fixedla as fla
from vfkit.constraints.base import PRIORITIES as PRIORITIES  # the priorities a row may have (checked once)
from vfkit.constraints.base import RowConstraint, check_priority
from vfkit.constraints.joint_limits import JointLimits
from vfkit.errors import ConfigError
from vfkit.layout import K_ROWS, arm_block
from vfkit.objectives.base import ObjectiveTerm, Pose
from vfkit.quat import Array
from vfkit.robots import Robot, RobotState


class Problem:
    """The rows, terms, labels and priorities of one controller's QP (built once)."""

    def __init__(
        self,
        robots: Sequence[Robot],
        constraints: Sequence[RowConstraint],
        objectives: Sequence[ObjectiveTerm],
        joint_limits: JointLimits | None = None,
    ) -> None:
        if not robots:
            raise ConfigError("robots", robots, "one or two Robot objects")
        self.robots = tuple(robots)
        self.na = len(self.robots)
        self.n = sum(r.n for r in self.robots)
        cols, j = [], 0
        for r in self.robots:
            cols.append(slice(j, j + r.n))
            j += r.n
        #: each arm's columns of q_dot
        self.cols = tuple(cols)
        self.constraints = tuple(constraints)
        self.objectives = tuple(objectives)
        self.joint_limits = joint_limits if joint_limits is not None else JointLimits(self.robots)
        labels: list[str] = []
        slices: list[slice] = []
        correct: list[bool] = []
        prio: list[int] = []
        bound: list[bool] = []
        for c in self.constraints:  # per row: label, correction, priority, boundary
            k = len(c.labels)
            slices.append(slice(len(labels), len(labels) + k))
            labels.extend(c.labels)
            for what, flags in (("corrections", tuple(c.corrections)), ("boundaries", tuple(c.boundaries))):
                if len(flags) != k:
                    raise ConfigError(f"{c.name}.{what}", flags, f"{k} flags (one per row)")
            correct.extend(c.corrections)
            bound.extend(c.boundaries)
            prio.extend([check_priority(getattr(c, "priority", 2), f"{c.name}.priority")] * k)
        if len(set(labels)) != len(labels):
            raise ConfigError("constraints", labels, "distinct row labels")
        #: the row labels, in row order
        self.labels = tuple(labels)
        self.m = len(labels)
        #: each constraint's rows
        self.slices = tuple(slices)
        #: per row: 1.0 when the discrete-time correction applies
        self.correct = np.array(correct, dtype=float)
        #: per row: a boundary (may give way only down to "its excess does not grow")
        self.boundary = np.array(bound, dtype=bool)
        self.priority = np.array(prio, dtype=np.int64)
        #: the price of relaxing each row (per unit of its normalised rate), by priority
        self.relax_price = 10.0 ** self.priority.astype(float)
        #: the joint bounds' labels, then the rows' (the multipliers' order)
        self.all_labels = self.joint_limits.labels + self.labels
        # objective: constant terms (damping) are summed once
        self.H_const = np.zeros((self.n, self.n))
        self.f_const = np.zeros(self.n)
        varying = []
        for term in self.objectives:
            if term.constant:
                term.add(self.H_const, self.f_const, (), (), 0.0)
            else:
                varying.append(term)
        #: the terms that change with the state (the constant ones are in H_const, f_const)
        self.varying_terms: tuple[ObjectiveTerm, ...] = tuple(varying)

    def blocks(self) -> list[tuple[RowConstraint, slice]]:
        """(constraint, its rows) in row order."""
        return list(zip(self.constraints, self.slices))

    def __repr__(self) -> str:
        return (
            f"<Problem: {self.na} arms, {self.n} joints, {self.m} rows in {len(self.constraints)} "
            f"constraints, {len(self.objectives)} objective terms>"
        )


class PythonRows:
    """The rows and terms computed in Python (all of them on the reference backend): each
    constraint's ``fill_rows`` into coefficients over the arms' K, mapped to W = C Kbd, and
    the least-squares and additive objective terms into H and f."""

    def __init__(
        self, problem: Problem, blocks: Sequence[tuple[RowConstraint, slice]],
        row_terms: Sequence[ObjectiveTerm], add_terms: Sequence[ObjectiveTerm],
    ) -> None:
        na = problem.na
        self.cols = problem.cols
        self.blocks = tuple(blocks)
        self.add_terms = tuple(add_terms)
        terms: list[tuple[ObjectiveTerm, slice]] = []
        k = 0
        for term in row_terms:
            terms.append((term, slice(k, k + term.n_rows)))
            k += term.n_rows
        self.row_terms = tuple(terms)
        self._CA = np.zeros((k, K_ROWS * na))
        for term, sl in self.row_terms:
            term.init_coefficients(self._CA[sl])
        self._CA0 = self._CA.copy()
        self._b_obj = np.zeros(k)
        self._CW = np.zeros((problem.m, K_ROWS * na))
        self._Kbd = np.zeros((K_ROWS * na, problem.n))

    def __bool__(self) -> bool:
        return bool(self.blocks or self.row_terms or self.add_terms)

    def fill(
        self, states: Sequence[RobotState], t: float, targets: Sequence[Pose],
        W: Array, w: Array, v: Array, rate: Array, H: Array, f: Array,
    ) -> None:
        Kbd = self._Kbd
        for i, (s, c) in enumerate(zip(states, self.cols)):
            Kbd[arm_block(i), c] = s.K
        if self.blocks:
            C = self._CW
            C[:] = 0.0
            for con, sl in self.blocks:
                con.fill_rows(states, t, C[sl], w[sl], v[sl], rate[sl])
                W[sl] = fla.matmul(C[sl], Kbd)
        if self.row_terms:
            C, b = self._CA, self._b_obj
            C[:] = self._CA0
            for term, sl in self.row_terms:
                term.fill_rows(C[sl], b[sl], states, targets, t)
            A = fla.matmul(C, Kbd)
            H += fla.gram(A)
            f += fla.vecmat(b, A)
        for term in self.add_terms:
            term.add(H, f, states, targets, t)
