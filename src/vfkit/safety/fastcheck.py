"""Compiled (numba) pose check of the input guard: the per-cycle fast path of
``InputGuard.check`` for well-formed packets (float arrays of shape (3,) and (4,)).

Returns a code (0 ok, 1 non-finite, 2 non-unit quaternion, 3 position jump, 4 rotation
jump) and the measured value (|r|, the jump in m or the angle in rad); on 0 the normalised
pose is written into ``out_t``, ``out_r``. ``InputGuard`` turns codes into its reasons and
messages; anything not well formed takes the Python path.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def q_dot_excess(q_dot, bound):  # type: ignore[no-untyped-def]
    """(finite, index of the worst joint, its excess |q_dot| - bound): one pass."""
    worst = -math.inf
    j = 0
    for i in range(q_dot.shape[0]):
        v = q_dot[i]
        if not math.isfinite(v):
            return False, i, math.inf
        e = abs(v) - bound[i]
        if e > worst:
            worst = e
            j = i
    return True, j, worst


@njit(cache=True)
def all_finite(a):  # type: ignore[no-untyped-def]
    for i in range(a.shape[0]):
        if not math.isfinite(a[i]):
            return False
    return True


@njit(cache=True)
def check_two(t1, r1, h1_t, h1_r, t2, r2, h2_t, h2_r, quat_tol, max_jump_m, max_jump_rad,  # type: ignore[no-untyped-def]
              o1_t, o1_r, o2_t, o2_r):
    """``check_pose`` for two arms in one call (packet, held target and output of arm 1,
    then of arm 2); True when both packets are accepted (the outputs then hold the new
    normalised targets; on False they may be partly written and are to be discarded)."""
    c1, _ = check_pose(t1, r1, h1_t, h1_r, quat_tol, max_jump_m, max_jump_rad, o1_t, o1_r)
    if c1 != 0:
        return False
    c2, _ = check_pose(t2, r2, h2_t, h2_r, quat_tol, max_jump_m, max_jump_rad, o2_t, o2_r)
    return c2 == 0


@njit(cache=True)
def check_pose(t, r, held_t, held_r, quat_tol, max_jump_m, max_jump_rad, out_t, out_r):  # type: ignore[no-untyped-def]
    acc = 0.0
    for i in range(3):
        acc += t[i]
    for i in range(4):
        acc += r[i]
    if not math.isfinite(acc):
        return 1, math.nan
    nr = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3])
    if abs(nr - 1.0) > quat_tol:
        return 2, nr
    d0, d1, d2 = t[0] - held_t[0], t[1] - held_t[1], t[2] - held_t[2]
    jump = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if jump > max_jump_m:
        return 3, jump
    c = abs((r[0] * held_r[0] + r[1] * held_r[1] + r[2] * held_r[2] + r[3] * held_r[3]) / nr)
    ang = 2.0 * math.acos(min(1.0, c))
    if ang > max_jump_rad:
        return 4, ang
    for i in range(3):
        out_t[i] = t[i]
    for i in range(4):
        out_r[i] = r[i] / nr
    return 0, 0.0
