"""The compiled constraint rows of the step: every kernel row's W (over the arms' K), w, the
signed excess v, the moving primitives' rate and the row's distance, from its row type's
geometry (``vfkit.kernel.dispatch.row_geometry``) and the VFI row of docs/vfi.md section 3
(the same as ``VFIConstraint.row``, the reference path)."""

from __future__ import annotations

from numba import njit

from vfkit.kernel.dispatch import row_geometry
from vfkit.kernel.tables import (
    F_DSAFE,
    F_DSAFE_DOT,
    F_ETA,
    F_SIGN,
    F_SLACK,
    I_A,
    I_B,
    I_OUT,
    I_RESIDUAL,
    I_RESTRICTED,
    S_K,
)
from vfkit.layout import GEOM_ROWS


@njit(cache=True)
def _coef_times_K(c, S, arm, nj, scale, out, row, col):  # type: ignore[no-untyped-def]
    """out[row, col + j] += scale * sum_i c[i] K_arm[i, j] over the GEOM_ROWS rows of K."""
    for i in range(GEOM_ROWS):
        ci = c[i] * scale
        if ci != 0.0:
            base = S_K + i * nj
            for j in range(nj):
                out[row, col + j] += ci * S[arm, base + j]


@njit(cache=True)
def constraint_rows(rip, rfp, S, L, nj, col0, t, W, w, v, rate, scratch, dist):  # type: ignore[no-untyped-def]
    """Every kernel constraint row: W (zeroed here), w, v (signed excess), rate, and the
    row's distance D into dist[row] (ControlResult.diagnostics reads it).
    ``scratch``: 2 GEOM_ROWS + 1 floats for the two coefficient blocks and a residual.
    A rate limit (entry-point speed) is a row with eta = 0, D = 0 and its bound as slack."""
    ca = scratch[0:GEOM_ROWS]
    cb = scratch[GEOM_ROWS : 2 * GEOM_ROWS]
    zb = scratch[2 * GEOM_ROWS : 2 * GEOM_ROWS + 1]
    for kk in range(rip.shape[0]):
        k = rip[kk, I_OUT]
        for j in range(W.shape[1]):
            W[k, j] = 0.0
        D, zeta = row_geometry(rip, rfp, kk, S, L, t, ca, cb, zb)
        dist[k] = D
        sign = rfp[kk, F_SIGN]
        a, b = rip[kk, I_A], rip[kk, I_B]
        _coef_times_K(ca, S, a, nj[a], sign, W, k, col0[a])
        if b != a:
            _coef_times_K(cb, S, b, nj[b], sign, W, k, col0[b])
        d_safe = rfp[kk, F_DSAFE]
        zeta_safe = (zeta - rfp[kk, F_DSAFE_DOT]) if rip[kk, I_RESIDUAL] != 0 else 0.0
        eta = rfp[kk, F_ETA]
        if rip[kk, I_RESTRICTED] != 0:
            v[k] = d_safe - D
            w[k] = eta * (D - d_safe) + zeta_safe + rfp[kk, F_SLACK]
            rate[k] = -zeta_safe
        else:
            v[k] = D - d_safe
            w[k] = eta * (d_safe - D) - zeta_safe + rfp[kk, F_SLACK]
            rate[k] = zeta_safe

