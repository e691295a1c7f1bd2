"""The entry points of the compiled step: on the two buffers (``vfkit.kernel.slots``), one
call each. ``step_entry`` is the kinematics, every kernel row and the objective (and with
``finish`` the QP data); ``finish_entry`` and ``accept_entry`` the step's end around a
solve made elsewhere (the Python blocks' path); ``step_solve_entry`` (``step_solve_entry2``
with the targets as arrays) the whole step with daqp's C solve. Their codes are
``vfkit.kernel.codes``'.
"""

from __future__ import annotations

from numba import njit

from vfkit.chain import CH_WIDTH
from vfkit.kernel.codes import BUFFER_TOO_SMALL, NOT_OPTIMAL, OPTIMAL
from vfkit.kernel.daqp_c import RES_SETUP_TIME_WORD, RES_SOLVE_TIME_WORD, as_double, solve_entry
from vfkit.kernel.finish import accept_kernel, check_inputs, finish_kernel
from vfkit.kernel.kinematics import any_kinematics
from vfkit.kernel.objective import objective
from vfkit.kernel.rows import constraint_rows
from vfkit.kernel.slots import (
    L_A,
    L_ACTIVE_TOL,
    L_AOUT,
    L_B,
    L_BASE,
    L_BL,
    L_BU,
    L_CHAIN,
    L_COL0,
    L_CORR,
    L_DH,
    L_ETAJL,
    L_F,
    L_FC,
    L_H,
    L_HC,
    L_KIND,
    L_LAM,
    L_LEN,
    L_M,
    L_N,
    L_NA,
    L_NAROWS,
    L_NJ,
    L_NJMAX,
    L_NKROWS,
    L_NTERMS,
    L_PREV,
    L_PREVR,
    L_PREVV,
    L_QDMAX,
    L_QMAX,
    L_QMIN,
    L_RATE,
    L_RES,
    L_RFP,
    L_RIP,
    L_SCRATCH,
    L_SERVO,
    L_TFP,
    L_TG,
    L_TIP,
    L_V,
    L_VACC,
    L_W,
    L_WORK,
    L_X,
    WORK_EXTRA,
    L_w,
)
from vfkit.kernel.tables import N_FPAR, N_IPAR, S_K
from vfkit.layout import GEOM_ROWS, K_ROWS


@njit(cache=True)
def step_entry(slots, ib, fb, q, t, S, finish):  # type: ignore[no-untyped-def]
    """Kinematics, every kernel row and the objective on the views of the two buffers (see
    the L_* slots); with ``finish`` also ``finish_entry`` (when no Python block adds rows in
    between). S has the shape ``step_buffer_shape``: the arm states, then each kernel row's
    distance. Returns ``OPTIMAL``, ``BAD_INPUT`` (an input is not finite or a target
    quaternion is not unit) or ``BUFFER_TOO_SMALL`` (``vfkit.kernel.codes``)."""
    n, m, na, njmax = slots[L_N], slots[L_M], slots[L_NA], slots[L_NJMAX]
    ns = S.shape[1]
    if S.shape[0] * ns < na * ns + m or ns < S_K + K_ROWS * njmax:
        return BUFFER_TOO_SMALL
    dist = S.reshape(S.shape[0] * ns)[na * ns : na * ns + m]
    nkr, nt, nar = slots[L_NKROWS], slots[L_NTERMS], slots[L_NAROWS]
    nj = ib[slots[L_NJ] : slots[L_NJ] + na]
    col0 = ib[slots[L_COL0] : slots[L_COL0] + na]
    rip = ib[slots[L_RIP] : slots[L_RIP] + nkr * N_IPAR].reshape((nkr, N_IPAR))
    tip = ib[slots[L_TIP] : slots[L_TIP] + nt * 4].reshape((nt, 4))
    dh = fb[slots[L_DH] : slots[L_DH] + na * 5 * njmax].reshape((na, 5, njmax))
    ch = fb[slots[L_CHAIN] : slots[L_CHAIN] + na * (njmax + 1) * CH_WIDTH].reshape((na, njmax + 1, CH_WIDTH))
    kind = ib[slots[L_KIND] : slots[L_KIND] + na]
    base = fb[slots[L_BASE] : slots[L_BASE] + na * 8].reshape((na, 8))
    L = fb[slots[L_LEN] : slots[L_LEN] + na]
    rfp = fb[slots[L_RFP] : slots[L_RFP] + nkr * N_FPAR].reshape((nkr, N_FPAR))
    W = fb[slots[L_W] : slots[L_W] + m * n].reshape((m, n))
    w = fb[slots[L_w] : slots[L_w] + m]
    v = fb[slots[L_V] : slots[L_V] + m]
    rate = fb[slots[L_RATE] : slots[L_RATE] + m]
    tfp = fb[slots[L_TFP] : slots[L_TFP] + nt * 8].reshape((nt, 8))
    A = fb[slots[L_A] : slots[L_A] + nar * n].reshape((nar, n))
    b = fb[slots[L_B] : slots[L_B] + nar]
    H = fb[slots[L_H] : slots[L_H] + n * n].reshape((n, n))
    f = fb[slots[L_F] : slots[L_F] + n]
    Hc = fb[slots[L_HC] : slots[L_HC] + n * n].reshape((n, n))
    fc = fb[slots[L_FC] : slots[L_FC] + n]
    tg = fb[slots[L_TG] : slots[L_TG] + na * 7].reshape((na, 7))
    work = fb[slots[L_WORK] : slots[L_WORK] + (njmax + WORK_EXTRA) * 8].reshape((njmax + WORK_EXTRA, 8))
    scratch = fb[slots[L_SCRATCH] : slots[L_SCRATCH] + 2 * GEOM_ROWS + 1]
    rc = check_inputs(q, t, tg)
    if rc != OPTIMAL:
        return rc
    any_kinematics(dh, ch, kind, nj, base, L, col0, q, S, work)
    constraint_rows(rip, rfp, S, L, nj, col0, t, W, w, v, rate, scratch, dist)
    objective(tip, tfp, S, L, nj, col0, tg, A, b, H, f, Hc, fc, scratch)
    if finish:
        finish_entry(slots, fb, q, t)
    return OPTIMAL


@njit(cache=True)
def finish_entry(slots, fb, q, t):  # type: ignore[no-untyped-def]
    """``finish_kernel`` on the views of the float buffer."""
    n, m = slots[L_N], slots[L_M]
    finish_kernel(
        q, t,
        fb[slots[L_W] : slots[L_W] + m * n].reshape((m, n)),
        fb[slots[L_w] : slots[L_w] + m],
        fb[slots[L_V] : slots[L_V] + m],
        fb[slots[L_CORR] : slots[L_CORR] + m],
        fb[slots[L_PREV] : slots[L_PREV] + 2 + n],
        fb[slots[L_PREVV] : slots[L_PREVV] + m],
        fb[slots[L_PREVR] : slots[L_PREVR] + m],
        fb[slots[L_QMIN] : slots[L_QMIN] + n],
        fb[slots[L_QMAX] : slots[L_QMAX] + n],
        fb[slots[L_QDMAX] : slots[L_QDMAX] + n],
        fb[slots[L_ETAJL]],
        fb[slots[L_AOUT] : slots[L_AOUT] + m * n].reshape((m, n)),
        fb[slots[L_BU] : slots[L_BU] + n + m],
        fb[slots[L_BL] : slots[L_BL] + n + m],
        fb[slots[L_SERVO] : slots[L_SERVO] + 3 + 3 * n + m],
    )


@njit(cache=True)
def accept_entry(slots, fb, x, t):  # type: ignore[no-untyped-def]
    """``accept_kernel`` on the views of the float buffer."""
    n, m = slots[L_N], slots[L_M]
    return accept_kernel(
        x,
        fb[slots[L_VACC] : slots[L_VACC] + n],
        fb[slots[L_W] : slots[L_W] + m * n].reshape((m, n)),
        fb[slots[L_V] : slots[L_V] + m],
        fb[slots[L_RATE] : slots[L_RATE] + m],
        t,
        fb[slots[L_PREV] : slots[L_PREV] + 2 + n],
        fb[slots[L_PREVV] : slots[L_PREVV] + m],
        fb[slots[L_PREVR] : slots[L_PREVR] + m],
    )



@njit(cache=True)
def step_solve_entry2(slots, ib, fb, q, t, S, t1, r1, t2, r2):  # type: ignore[no-untyped-def]
    """``step_solve_entry`` for two arms with the targets (t_i, r_i) as arrays: the target
    table is filled here, not by numpy calls in Python (a 1 kHz loop runs with cold caches,
    where each numpy call costs several microseconds)."""
    tg = slots[L_TG]
    for i in range(3):
        fb[tg + i] = t1[i]
        fb[tg + 7 + i] = t2[i]
    for i in range(4):
        fb[tg + 3 + i] = r1[i]
        fb[tg + 10 + i] = r2[i]
    return step_solve_entry(slots, ib, fb, q, t, S)


@njit(cache=True)
def step_solve_entry(slots, ib, fb, q, t, S):  # type: ignore[no-untyped-def]
    """The whole compiled step: ``step_entry`` (with finish), daqp, ``accept_entry``.
    Returns (code, exitflag, iterations, active, solve time): code the step's
    (``vfkit.kernel.codes.StepCode``: ``step_entry``'s, ``NOT_OPTIMAL`` or
    ``accept_kernel``'s); ``active`` the bitmask of the bounds and rows with
    |lam| > active_tol (-1 when there are more than 62), then daqp's own solve + setup
    time (s)."""
    rc = step_entry(slots, ib, fb, q, t, S, True)
    if rc != OPTIMAL:
        return rc, 0, 0, 0, 0.0
    e, it = solve_entry(slots, ib, fb)
    sv = slots[L_SERVO]
    if (e == -1 or e == -2) and fb[sv] == 1.0:  # infeasible (or cycling) in the command's box: in the servo's
        n, m = slots[L_N], slots[L_M]
        fb[sv] = 2.0
        finish_entry(slots, fb, q, t)
        fb[sv] = 1.0
        fb[sv + 1 + 2 * n + m] += 1.0
        e, it = solve_entry(slots, ib, fb)
    res = slots[L_RES]
    solve_s = as_double(ib[res + RES_SOLVE_TIME_WORD]) + as_double(ib[res + RES_SETUP_TIME_WORD])
    if e != 1 and e != 2:
        fb[slots[L_PREV]] = 0.0
        return NOT_OPTIMAL, e, it, 0, solve_s
    n, m = slots[L_N], slots[L_M]
    acc = accept_entry(slots, fb, fb[slots[L_X] : slots[L_X] + n], t)
    if acc != OPTIMAL:
        return acc, e, it, 0, solve_s
    mask = 0
    if n + m <= 62:
        tol = fb[slots[L_ACTIVE_TOL]]
        lam0 = slots[L_LAM]
        for i in range(n + m):
            if abs(fb[lam0 + i]) > tol:
                mask |= 1 << i
    else:
        mask = -1
    return OPTIMAL, e, it, mask, solve_s
