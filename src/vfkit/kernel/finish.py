"""The compiled end of the step: the inputs' check, the QP data handed to daqp
(``finish_kernel``: the discrete-time correction of w, the joint-velocity bounds with the
servo model's limits, unit-norm rows) and the solution's acceptance (``accept_kernel``),
the same as the reference backend's (``vfkit.controller.backends``)."""

from __future__ import annotations

import math

from numba import njit

from vfkit.kernel.codes import BAD_INPUT, NON_FINITE_SOLUTION, OPTIMAL, OVER_VELOCITY_LIMITS


@njit(cache=True)
def check_inputs(q, t, targets):  # type: ignore[no-untyped-def]
    """``OPTIMAL`` if q, t and targets are finite and every target quaternion is unit (2e-6),
    else ``BAD_INPUT`` (``vfkit.kernel.codes``)."""
    acc = t
    for i in range(q.shape[0]):
        acc += q[i]
    for a in range(targets.shape[0]):
        for i in range(7):
            acc += targets[a, i]
    if not math.isfinite(acc):
        return BAD_INPUT
    for a in range(targets.shape[0]):
        n2 = 0.0
        for i in range(3, 7):
            n2 += targets[a, i] * targets[a, i]
        if abs(n2 - 1.0) > 2e-6:
            return BAD_INPUT
    return OPTIMAL


@njit(cache=True)
def finish_kernel(  # type: ignore[no-untyped-def]
    q, t, W, w, v, correct, prev, prev_v, prev_rate,
    q_min, q_max, q_dot_max, eta_jl, A_out, bu, bl, servo,
):
    """Discrete-time correction of w, joint-velocity bounds and unit-norm rows for daqp.

    prev = (valid, t_prev, q_dot_prev...): the previous optimal step's row excess prev_v,
    its predicted rate prev_rate and its solution (see ``ReferenceBackend.discrete_correction``).
    ``servo`` (``servo_size``; servo[0]: 0 off, 1 on, 2 on with the servo's own wider
    acceleration box, 0 in it: none) limits the command's acceleration (|q_dot - c| <= a_dt
    per joint, c the last command, which the Controller keeps across failed steps; the joint
    limits' bounds winning a conflict; those bounds also keep |q_dot| <= sqrt(2 a d), d the
    distance to the limit, so that the command can stop there) and moves every distance
    row's boundary in by eta_k sum_j |W_kj| e_j (docs/controller.md, "On a real arm")."""
    n = q.shape[0]
    m = W.shape[0]
    h = t - prev[1]
    use = prev[0] != 0.0 and 0.0 < h <= 0.1
    on = servo[0] != 0.0
    box = servo[0] == 1.0 or servo[0] == 2.0
    aw0 = 2 + 2 * n + m if servo[0] == 2.0 else 1
    for i in range(n):
        vmax = q_dot_max[i]
        ub = min(vmax, eta_jl * (q_max[i] - q[i]))
        lb = max(-vmax, -eta_jl * (q[i] - q_min[i]))
        if on:  # the joint limits' braking curve: stoppable within the command's acceleration
            a_brake = 2.0 * servo[1 + i] / servo[2 + 3 * n + m]
            ub = min(ub, math.sqrt(a_brake * max(q_max[i] - q[i], 0.0)))
            lb = max(lb, -math.sqrt(a_brake * max(q[i] - q_min[i], 0.0)))
        ub = max(ub, -vmax)
        lb = min(lb, vmax)
        if box:
            c = prev[2 + i]  # the last command (Controller keeps it across failed steps)
            a = servo[aw0 + i] if servo[aw0 + i] != 0.0 else 1e30
            lo = max(lb, c - a)
            hi = min(ub, c + a)
            if lo > hi:  # the acceleration box is outside the joint limits' range: theirs wins
                if lo > ub:  # the box above the range
                    lo = ub
                    hi = ub
                else:
                    lo = lb
                    hi = lb
            ub = hi
            lb = lo
        bu[i] = ub
        bl[i] = lb
    for k in range(m):
        wk = w[k]
        if use and correct[k] != 0.0:
            err = (v[k] - prev_v[k]) - prev_rate[k] * h
            if err > 0.0:
                wk = wk - err * correct[k] / h
        nrm = 0.0
        for j in range(n):
            nrm += W[k, j] * W[k, j]
        if on:
            g = servo[1 + 2 * n + k]
            if g != 0.0:
                mu = 0.0
                for j in range(n):
                    mu += abs(W[k, j]) * servo[1 + n + j]
                wk = wk - g * mu
        s = 1.0 / max(math.sqrt(nrm), 1e-12)
        for j in range(n):
            A_out[k, j] = W[k, j] * s
        bu[n + k] = wk * s
        bl[n + k] = -1e30


def servo_size(n: int, m: int) -> int:
    """Floats of the ``servo`` vector: on, a_dt (n), e (n), row gains (m), the count of steps
    solved in the wider box (the command's box made the QP infeasible), the wider a_dt (n), dt."""
    return 3 + 3 * n + m


@njit(cache=True)
def accept_kernel(x, v_accept, W, v, rate, t, prev, prev_v, prev_rate):  # type: ignore[no-untyped-def]
    """The step code of the solution x (``vfkit.kernel.codes``): ``OPTIMAL`` when x is finite
    and within |x| <= v_accept (the prediction for the next step's correction is then
    stored), else ``NON_FINITE_SOLUTION`` or ``OVER_VELOCITY_LIMITS`` (prev cleared)."""
    n = x.shape[0]
    acc = 0.0
    for i in range(n):
        acc += x[i]
    if not math.isfinite(acc):
        prev[0] = 0.0
        return NON_FINITE_SOLUTION
    for i in range(n):
        if abs(x[i]) > v_accept[i]:
            prev[0] = 0.0
            return OVER_VELOCITY_LIMITS
    for k in range(W.shape[0]):
        acc = rate[k]
        for j in range(n):
            acc += W[k, j] * x[j]
        prev_rate[k] = acc
        prev_v[k] = v[k]
    for i in range(n):
        prev[2 + i] = x[i]
    prev[0] = 1.0
    prev[1] = t
    return OPTIMAL
