"""The compiled objective of the step: the stacked least-squares rows of the kernel's terms
(``TERM_POSE``: pose tracking, ``TERM_GUIDE``: the guidance cylinder) into H and f, over the
arms' K (the same as ``vfkit.objectives``' ``fill_rows``, the reference path)."""

from __future__ import annotations

from numba import njit

from vfkit.kernel.rows import _coef_times_K
from vfkit.kernel.tables import S_K, S_T, TERM_GUIDE, TERM_POSE
from vfkit.layout import GEOM_ROWS
from vfkit.rowtypes import line_point


@njit(cache=True)
def objective(tip, tfp, S, L, nj, col0, targets, A, b, H, f, H_const, f_const, scratch):  # type: ignore[no-untyped-def]
    """Stacked least-squares rows A, b of the kernel terms; H = A^T A + H_const,
    f = A^T b + f_const. Each row of A is nonzero on one arm's columns only, so the
    products run over that arm's block."""
    ca = scratch[0:GEOM_ROWS]
    cb = scratch[GEOM_ROWS : 2 * GEOM_ROWS]
    n = H.shape[0]
    for i in range(n):
        f[i] = f_const[i]
        for j in range(n):
            H[i, j] = H_const[i, j]
    k = 0
    for i in range(tip.shape[0]):
        op = tip[i, 0]
        a = tip[i, 1]
        bb = tip[i, 2]
        if op == TERM_POSE:
            c0 = col0[a]
            na = nj[a]
            sw_t, sw_r, kt, kr = tfp[i, 0], tfp[i, 1], tfp[i, 2], tfp[i, 3]
            d0, d1, d2, d3 = targets[a, 3], targets[a, 4], targets[a, 5], targets[a, 6]
            if S[a, 0] * d0 + S[a, 1] * d1 + S[a, 2] * d2 + S[a, 3] * d3 < 0.0:
                d0, d1, d2, d3 = -d0, -d1, -d2, -d3
            for r in range(7):
                if r < 3:
                    kr_row, sw = r, sw_t  # sqrt(w_t) J_t
                    br = kt * (S[a, S_T + r] - targets[a, r])
                else:
                    kr_row, sw = 9 + (r - 3), sw_r  # sqrt(w_r) J_r
                    dd = (d0, d1, d2, d3)[r - 3]
                    br = kr * (S[a, r - 3] - dd)
                base = S_K + kr_row * na
                for j in range(n):
                    A[k + r, j] = 0.0
                for j in range(na):
                    A[k + r, c0 + j] = sw * S[a, base + j]
                b[k + r] = br
                _accumulate_row(A, b, k + r, c0, na, H, f)
            k += 7
        elif op == TERM_GUIDE:
            # objectives.guidance.GuidanceCylinder: line of arm a to the tooltip of arm bb
            # (row type line_point, flag 1: it reads no float params)
            for j in range(GEOM_ROWS):
                ca[j] = 0.0
                cb[j] = 0.0
            D, _ = line_point.geometry(
                S[a, S_T:S_K], S[bb, S_T:S_K], L[a], L[bb], tfp[i], 1, 0.0, ca, cb
            )
            sw, r2, eg = tfp[i, 0], tfp[i, 1], tfp[i, 2]
            for j in range(n):
                A[k, j] = 0.0
                A[k + 1, j] = 0.0
            _coef_times_K(ca, S, a, nj[a], sw, A, k, col0[a])
            _coef_times_K(cb, S, bb, nj[bb], sw, A, k + 1, col0[bb])
            b[k] = sw * eg * (D - r2)
            b[k + 1] = b[k]
            _accumulate_row(A, b, k, col0[a], nj[a], H, f)
            _accumulate_row(A, b, k + 1, col0[bb], nj[bb], H, f)
            k += 2


@njit(cache=True, inline="always")
def _accumulate_row(A, b, r, c0, na, H, f):  # type: ignore[no-untyped-def]
    """H += A_r^T A_r and f += A_r^T b_r for a row nonzero on columns c0 .. c0 + na."""
    br = b[r]
    for i in range(c0, c0 + na):
        ai = A[r, i]
        if ai != 0.0:
            f[i] += ai * br
            for j in range(c0, c0 + na):
                H[i, j] += ai * A[r, j]

