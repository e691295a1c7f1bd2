"""Numerical inverse kinematics for set-up (not for control): damped least squares.

Solves for a configuration whose tooltip is at ``tip`` and whose shaft points along
``direction`` (5 DOF; the roll about the shaft is left to a secondary preference).
"""

from __future__ import annotations

import math

import numpy as np

from vfkit import fixedla as fla
from vfkit.errors import KinematicsError
from vfkit.quat import Array
from vfkit.robots import Robot


def solve_tip_direction(
    robot: Robot,
    *,
    tip: Array,
    direction: Array,
    q0: Array,
    tol_m: float = 1e-10,
    iterations: int = 500,
) -> Array:
    """A configuration (inside the joint limits) whose tooltip is at ``tip`` (m) with the
    shaft along ``direction``, by damped least squares from ``q0``; raises
    ``KinematicsError`` with the remaining position and angle errors when it is not reached."""
    q, err, ang = tip_direction_ik(
        robot, tip=tip, direction=direction, q0=q0, tol_m=tol_m, iterations=iterations
    )
    if err > 1e-7 or ang > 1e-6:
        d = np.asarray(direction, dtype=float)
        raise KinematicsError(
            f"{robot.name}: inverse kinematics did not reach tip {np.asarray(tip, dtype=float).tolist()} "
            "along "
            f"{fla.unit(d).tolist()} (position error {err:.3g} m, angle error {ang:.3g} rad)"
        )
    return q


def _normal_pair(l: Array) -> tuple[Array, Array]:
    """Two unit vectors u, v with (u, v, l) orthonormal, for a unit l."""
    a = np.array([1.0, 0.0, 0.0]) if abs(l[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = fla.unit(np.cross(l, a))
    return u, np.cross(l, u)


def tip_direction_ik(
    robot: Robot,
    *,
    tip: Array,
    direction: Array,
    q0: Array,
    tol_m: float = 1e-10,
    iterations: int = 500,
) -> tuple[Array, float, float]:
    """``solve_tip_direction`` without the check: (q, position error m, angle error rad)."""
    tip = np.asarray(tip, dtype=float)
    d = np.asarray(direction, dtype=float)
    d = fla.unit(d)
    q = np.asarray(q0, dtype=float).copy()
    mid = 0.5 * (robot.q_min + robot.q_max)
    for _ in range(iterations):
        s = robot.state(q)
        e = np.concatenate((tip - s.t, 0.3 * (d - s.l)))
        if fla.norm(e) < tol_m:
            break
        J = np.vstack((s.J_t, 0.3 * s.J_l))
        lam = 1e-6
        JJt = fla.matmul(J, J.T) + lam * np.eye(6)
        dq = fla.vecmat(fla.solve(JJt, e), J)  # J^T (J J^T + lam I)^-1 e
        # null-space pull toward mid-range keeps the arm away from its limits, through the
        # exact projector onto the null space of the 5 independent task rows: J's rows
        # span those of J_t and of J_l along two directions u, v normal to l (l^T J_l = 0,
        # since |l| = 1). numpy's pinv(J) @ J is the same projector in exact arithmetic but
        # leaves the sixth, near-zero singular value to its cut-off and the CPU's BLAS kernel;
        # a damped one would leak into the task and stall the error near 1e-7 m.
        u, v = _normal_pair(s.l)
        J5 = np.vstack((s.J_t, 0.3 * fla.vecmat(u, s.J_l), 0.3 * fla.vecmat(v, s.J_l)))
        N = np.eye(robot.n) - fla.matmul(J5.T, fla.solve(fla.matmul(J5, J5.T) + 1e-14 * np.eye(5), J5))
        dq += 0.005 * fla.matvec(N, mid - q)
        step = fla.norm(dq)
        if step > 0.2:
            dq *= 0.2 / step
        q = np.clip(q + dq, robot.q_min + 1e-3, robot.q_max - 1e-3)
    s = robot.state(q)
    err = fla.norm(tip - s.t)
    ang = math.acos(min(1.0, max(-1.0, fla.dot(s.l, d))))
    return q, err, ang
