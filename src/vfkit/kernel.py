"""The compiled control step (numba): kinematics, constraint rows, objective and QP data.

One call per step (``step_entry``) computes, for every arm, the DH kinematics (pose, the
stacked K = [J_t; J_l; J_m; J_r] of ``vfkit.layout``, tooltip, shaft line and shaft start),
then every built-in constraint row and the objective's H and f, the discrete-time
correction, the joint-velocity bounds and the unit-norm rows handed to daqp, all written
into arrays the ``Controller`` preallocates; each row's distance goes into the step's
fresh output array S (after the arm states), which ``ControlResult.diagnostics`` reads
later at no cost to the step. The dqrobotics path (``backend="reference"``)
computes the same numbers and is the oracle of this module's tests.

Constraints and objective terms describe themselves to the kernel as rows of two small
tables (``KernelRow`` / ``KernelTerm``, built once): a code, integer parameters (arms, a
flag) and float parameters (gains, then the row type's own). Anything without a kernel form
falls back to its Python ``fill_rows`` (see ``docs/extending.md``), between ``step_entry``
and ``finish_entry``.

A constraint row's geometry is its row type's (``vfkit.rowtypes``, one module each: a numba
function and its named parameter schema; ``_row_geometry`` dispatches on the code); the
reference backend runs the same functions as plain Python, and the formulas are in
``docs/vfi.md``. Compiled once per machine and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, types

from vfkit import daqp_abi as abi
from vfkit.chain import CH_WIDTH, chain_kinematics
from vfkit.chain import dqmul8 as _dqmul
from vfkit.chain import qmul4 as _qmul
from vfkit.geometry import PARALLEL_SIN2_THRESHOLD  # noqa: F401 - re-exported (tests)
from vfkit.layout import GEOM_ROWS, K_ROWS
from vfkit.rowtypes import ROW_TYPES_BY_CODE
from vfkit.rowtypes import entry_speed as rt_entry_speed
from vfkit.rowtypes import line_line as rt_line_line
from vfkit.rowtypes import line_point as rt_line_point
from vfkit.rowtypes import plane_point as rt_plane_point
from vfkit.rowtypes import point_line as rt_point_line
from vfkit.rowtypes import point_plane as rt_point_plane
from vfkit.rowtypes import point_point as rt_point_point
from vfkit.rowtypes import segment_segment as rt_segment_segment
from vfkit.rowtypes.base import FIRST_EXTERN_CODE, MAX_PARAMS, call_extern

# -- the state buffer, per arm ------------------------------------------------------------
#: pose (vec8 of the tooltip frame's unit dual quaternion)
S_POSE = 0
#: tooltip t, shaft direction l, moment m = t x l, shaft start s = t - L l (3 each)
S_T = 8
S_L = 11
S_M = 14
S_S = 17
#: K = [J_t; J_l; J_m; J_r], K_ROWS x n_joints, row-major
S_K = 20


def state_size(n_joints: int) -> int:
    return S_K + K_ROWS * n_joints


# -- constraint rows: the compiled row types of vfkit.rowtypes -------------------------------
#: a row's code is its row type's (``vfkit.rowtypes``, one module per type: the geometry, its
#: parameter schema and its doc); codes from ``FIRST_EXTERN_CODE`` on are types outside vfkit,
#: called through their C entry point. The names below are the built-in codes.
ROW_LINE_TO_POINT = rt_line_point.ROW.code  # shaft line to a point (i6 = 1: arm b's tooltip)
ROW_ENTRY_SPEED = rt_entry_speed.ROW.code  # one of the 4 lateral-speed rows (i6 = direction 0/1)
ROW_SEGMENT_SEGMENT = rt_segment_segment.ROW.code  # shaft segments of arm_a and arm_b (squared)
ROW_TOOLTIP_TO_PLANE = rt_point_plane.ROW.code  # <t_a, n> - d(t)
ROW_POINT_TO_POINT = rt_point_point.ROW.code  # |t_a - p|^2 (i6 = 1: p the tooltip of arm_b)
ROW_POINT_TO_LINE = rt_point_line.ROW.code  # tooltip of arm_a to a moving workspace line
ROW_PLANE_TO_POINT = rt_plane_point.ROW.code  # <p - t_a, l_a> (i6 = 1: p the tooltip of arm_b)
ROW_LINE_TO_LINE = rt_line_line.ROW.code  # shaft line of arm_a to a moving line (i6 = 1: arm_b's shaft)

#: objective terms
TERM_POSE = 1  # PoseTracking: 7 rows over arm_a (floats: sw_t, sw_r, k_t, k_r)
TERM_GUIDE = 2  # GuidanceCylinder: 2 rows (floats: sw, r_guide^2, eta_guide)

N_IPAR = 9
N_FPAR = 20
# float params of a constraint row: eta, D_safe, D_safe_dot, slack, sign, then the row type's
# params (its schema, packed by RowType.pack)
F_ETA, F_DSAFE, F_DSAFE_DOT, F_SLACK, F_SIGN, F_P = 0, 1, 2, 3, 4, 5
#: int params: the row type's code, the arms, zone, residual, correction, the type's flag
#: (i6), the output row, and the C entry point's address for a type outside vfkit
I_OP, I_A, I_B, I_RESTRICTED, I_RESIDUAL, I_CORRECT, I_6, I_OUT, I_FN = range(9)
assert N_FPAR - F_P == MAX_PARAMS


class KernelRow(NamedTuple):
    """One constraint row as the kernel sees it: ``op`` the row type's code, ``params`` its
    float parameters packed by ``RowType.pack``, ``iparam`` the type's flag (built by
    ``VFIConstraint.kernel_rows``)."""

    op: int
    arms: tuple[int, ...]
    restricted: bool
    use_residual: bool
    correct: bool
    eta: float
    d_safe: float
    d_safe_dot: float
    slack: float
    sign: float
    params: tuple[float, ...] = ()
    iparam: int = 0


class KernelTerm(NamedTuple):
    """One objective term as the kernel sees it."""

    op: int
    arms: tuple[int, ...]
    params: tuple[float, ...]


def pack_rows(rows: list[KernelRow], out_rows: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's constraint tables; row k is written to W[out_rows[k]]."""
    ip = np.zeros((len(rows), N_IPAR), dtype=np.int64)
    fp = np.zeros((len(rows), N_FPAR))
    for k, r in enumerate(rows):
        a = r.arms[0] if r.arms else 0
        b = r.arms[1] if len(r.arms) > 1 else a
        rt = ROW_TYPES_BY_CODE.get(r.op)
        if rt is None:
            raise ValueError(f"kernel row {k}: no row type with code {r.op} (vfkit.rowtypes)")
        fn = 0 if rt.builtin else rt.extern_address()
        ip[k, :] = (
            r.op, a, b, int(r.restricted), int(r.use_residual), int(r.correct), r.iparam, out_rows[k], fn,
        )
        fp[k, :5] = (r.eta, r.d_safe, r.d_safe_dot, r.slack, r.sign)
        if len(r.params) > N_FPAR - F_P:
            raise ValueError(f"kernel row {k}: at most {N_FPAR - F_P} float params")
        fp[k, F_P : F_P + len(r.params)] = r.params
    return ip, fp


def pack_terms(terms: list[KernelTerm]) -> tuple[np.ndarray, np.ndarray]:
    ip = np.zeros((len(terms), 4), dtype=np.int64)
    fp = np.zeros((len(terms), 8))
    for k, term in enumerate(terms):
        a = term.arms[0]
        b = term.arms[1] if len(term.arms) > 1 else a
        ip[k, :3] = (term.op, a, b)
        fp[k, : len(term.params)] = term.params
    return ip, fp


TERM_ROWS = {TERM_POSE: 7, TERM_GUIDE: 2}


# -- quaternion helpers ----------------------------------------------------------------------
@njit(cache=True)
def _dh_dq(theta, d, a, alpha, out):  # type: ignore[no-untyped-def]
    """Rz(theta) Tz(d) Tx(a) Rx(alpha) as a unit dual quaternion (standard DH)."""
    ct, st = math.cos(0.5 * theta), math.sin(0.5 * theta)
    ca, sa = math.cos(0.5 * alpha), math.sin(0.5 * alpha)
    # rotation r = rz(theta) rx(alpha)
    r0, r1, r2, r3 = ct * ca, ct * sa, st * sa, st * ca
    # translation p = rz(theta) (a, 0, d) rz(theta)^*  (Tz(d) Tx(a) after Rz)
    px, py, pz = a * math.cos(theta), a * math.sin(theta), d
    dd = _qmul(0.0, px, py, pz, r0, r1, r2, r3)
    out[0], out[1], out[2], out[3] = r0, r1, r2, r3
    out[4], out[5], out[6], out[7] = 0.5 * dd[0], 0.5 * dd[1], 0.5 * dd[2], 0.5 * dd[3]


@njit(cache=True, inline="always")
def _translation(x):  # type: ignore[no-untyped-def]
    """t = 2 D(x) P(x)^* (vector part)."""
    tt = _qmul(x[4], x[5], x[6], x[7], x[0], -x[1], -x[2], -x[3])
    return 2.0 * tt[1], 2.0 * tt[2], 2.0 * tt[3]


@njit(cache=True)
def arm_kinematics(dh, nj, base, L, q, S, work):  # type: ignore[no-untyped-def]
    """Kinematics of one arm into its state buffer S (see S_* offsets).

    dh: 5 x nj (theta, d, a, alpha, type: 0 revolute, 1 prismatic); base: vec8 of the
    reference frame; L: instrument length along the flange z axis; q: nj joint values;
    work: (njmax + WORK_EXTRA) x 8 scratch (the frames, then two rows for the joint and
    effector dual quaternions: nothing is allocated per call). Same convention and products
    as dqrobotics' DQ_SerialManipulatorDH with the effector 1 + eps L/2 k.
    """
    frames = work  # frames[i] = pose of frame i-1 (frames[0] = base)
    for i in range(8):
        frames[0, i] = base[i]
    jd = work[work.shape[0] - 2]
    eff = work[work.shape[0] - 1]
    for i in range(nj):
        if dh[4, i] == 0.0:
            _dh_dq(dh[0, i] + q[i], dh[1, i], dh[2, i], dh[3, i], jd)
        else:
            _dh_dq(dh[0, i], dh[1, i] + q[i], dh[2, i], dh[3, i], jd)
        _dqmul(frames[i], jd, frames[i + 1])
    for i in range(8):
        eff[i] = 0.0
    eff[0] = 1.0
    eff[7] = 0.5 * L
    x = frames[nj + 1]
    _dqmul(frames[nj], eff, x)
    for i in range(8):
        S[S_POSE + i] = x[i]
    r0, r1, r2, r3 = x[0], x[1], x[2], x[3]
    tx, ty, tz = _translation(x)
    # l = r k r^*
    lx = 2.0 * (r1 * r3 + r0 * r2)
    ly = 2.0 * (r2 * r3 - r0 * r1)
    lz = 1.0 - 2.0 * (r1 * r1 + r2 * r2)
    mx, my, mz = ty * lz - tz * ly, tz * lx - tx * lz, tx * ly - ty * lx
    S[S_T], S[S_T + 1], S[S_T + 2] = tx, ty, tz
    S[S_L], S[S_L + 1], S[S_L + 2] = lx, ly, lz
    S[S_M], S[S_M + 1], S[S_M + 2] = mx, my, mz
    S[S_S], S[S_S + 1], S[S_S + 2] = tx - L * lx, ty - L * ly, tz - L * lz
    K = S[S_K : S_K + K_ROWS * nj].reshape((K_ROWS, nj))
    for i in range(nj):
        f = frames[i]
        # joint axis z_{i-1} in the world and the frame origin p_{i-1}
        wx = 2.0 * (f[1] * f[3] + f[0] * f[2])
        wy = 2.0 * (f[2] * f[3] - f[0] * f[1])
        wz = 1.0 - 2.0 * (f[1] * f[1] + f[2] * f[2])
        if dh[4, i] == 0.0:
            px, py, pz = _translation(f)
            ex, ey, ez = tx - px, ty - py, tz - pz
            # J_t = w x (t - p), J_l = w x l, J_m = J_t x l + t x J_l, J_r = 1/2 w r
            jtx, jty, jtz = wy * ez - wz * ey, wz * ex - wx * ez, wx * ey - wy * ex
            jlx, jly, jlz = wy * lz - wz * ly, wz * lx - wx * lz, wx * ly - wy * lx
            jr = _qmul(0.0, wx, wy, wz, r0, r1, r2, r3)
            K[9, i], K[10, i], K[11, i], K[12, i] = 0.5 * jr[0], 0.5 * jr[1], 0.5 * jr[2], 0.5 * jr[3]
        else:
            jtx, jty, jtz = wx, wy, wz
            jlx, jly, jlz = 0.0, 0.0, 0.0
            K[9, i], K[10, i], K[11, i], K[12, i] = 0.0, 0.0, 0.0, 0.0
        K[0, i], K[1, i], K[2, i] = jtx, jty, jtz
        K[3, i], K[4, i], K[5, i] = jlx, jly, jlz
        K[6, i] = (jty * lz - jtz * ly) + (ty * jlz - tz * jly)
        K[7, i] = (jtz * lx - jtx * lz) + (tz * jlx - tx * jlz)
        K[8, i] = (jtx * ly - jty * lx) + (tx * jly - ty * jlx)


@njit(cache=True)
def all_kinematics(dh, nj, base, L, col0, q, S, work):  # type: ignore[no-untyped-def]
    """Every arm's kinematics into S[arm] (S may have more rows: see step_buffer_shape)."""
    for a in range(dh.shape[0]):
        arm_kinematics(dh[a], nj[a], base[a], L[a], q[col0[a] : col0[a] + nj[a]], S[a], work)


@njit(cache=True)
def any_kinematics(dh, ch, kind, nj, base, L, col0, q, S, work):  # type: ignore[no-untyped-def]
    """``all_kinematics`` where an arm may be a general chain (kind[a] = 1: ``ch[a]``, the
    packed ``vfkit.chain.Chain``) or a DH table (kind[a] = 0: ``dh[a]``)."""
    for a in range(dh.shape[0]):
        qa = q[col0[a] : col0[a] + nj[a]]
        if kind[a] == 1:
            chain_kinematics(ch[a], nj[a], base[a], L[a], qa, S[a], work)
        else:
            arm_kinematics(dh[a], nj[a], base[a], L[a], qa, S[a], work)


@njit(cache=True)
def _row_geometry(rip, rfp, kk, S, L, t, ca, cb, zb):  # type: ignore[no-untyped-def]
    """(D, zeta) of one constraint row; its row type's ``geometry`` writes the coefficient
    blocks ca (arm a) and cb (arm b). ``zb``: one float, the residual of a type outside vfkit."""
    op = rip[kk, I_OP]
    ia = rip[kk, I_A]
    ib = rip[kk, I_B]
    for i in range(GEOM_ROWS):
        ca[i] = 0.0
        cb[i] = 0.0
    ga = S[ia, S_T:S_K]
    gb = S[ib, S_T:S_K]
    p = rfp[kk, F_P:]
    La, Lb, flag = L[ia], L[ib], rip[kk, I_6]
    if op == ROW_LINE_TO_POINT:
        return rt_line_point.geometry(ga, gb, La, Lb, p, flag, t, ca, cb)
    if op == ROW_POINT_TO_POINT:
        return rt_point_point.geometry(ga, gb, La, Lb, p, flag, t, ca, cb)
    if op == ROW_POINT_TO_LINE:
        return rt_point_line.geometry(ga, gb, La, Lb, p, flag, t, ca, cb)
    if op == ROW_PLANE_TO_POINT:
        return rt_plane_point.geometry(ga, gb, La, Lb, p, flag, t, ca, cb)
    if op == ROW_LINE_TO_LINE:
        return rt_line_line.geometry(ga, gb, La, Lb, p, flag, t, ca, cb)
    if op == ROW_SEGMENT_SEGMENT:
        return rt_segment_segment.geometry(ga, gb, La, Lb, p, flag, t, ca, cb)
    if op == ROW_TOOLTIP_TO_PLANE:
        return rt_point_plane.geometry(ga, gb, La, Lb, p, flag, t, ca, cb)
    if op == ROW_ENTRY_SPEED:
        return rt_entry_speed.geometry(ga, gb, La, Lb, p, flag, t, ca, cb)
    if op >= FIRST_EXTERN_CODE:
        D = call_extern(
            rip[kk, I_FN], ga.ctypes.data, gb.ctypes.data, La, Lb, p.ctypes.data, flag, t,
            ca.ctypes.data, cb.ctypes.data, zb.ctypes.data,
        )
        return D, zb[0]
    return math.nan, math.nan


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
        D, zeta = _row_geometry(rip, rfp, kk, S, L, t, ca, cb, zb)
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
            D, _ = rt_line_point.geometry(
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


@njit(cache=True)
def check_inputs(q, t, targets):  # type: ignore[no-untyped-def]
    """0 if q, t and targets are finite and every target quaternion is unit (2e-6), else 1."""
    acc = t
    for i in range(q.shape[0]):
        acc += q[i]
    for a in range(targets.shape[0]):
        for i in range(7):
            acc += targets[a, i]
    if not math.isfinite(acc):
        return 1
    for a in range(targets.shape[0]):
        n2 = 0.0
        for i in range(3, 7):
            n2 += targets[a, i] * targets[a, i]
        if abs(n2 - 1.0) > 2e-6:
            return 1
    return 0


@njit(cache=True)
def finish_kernel(  # type: ignore[no-untyped-def]
    q, t, W, w, v, correct, prev, prev_v, prev_rate,
    q_min, q_max, q_dot_max, eta_jl, A_out, bu, bl, servo,
):
    """Discrete-time correction of w, joint-velocity bounds and unit-norm rows for daqp.

    prev = (valid, t_prev, q_dot_prev...): the previous optimal step's row excess prev_v,
    its predicted rate prev_rate and its solution (see ``ReferenceBackend.discrete_correction``).
    ``servo`` (``servo_size``; servo[0]: 0 off, 1 on, 2 on with the braking box) limits the
    command's acceleration (|q_dot - c| <= a_dt per joint, c the last command, the joint
    limits' bounds winning a conflict; in the braking box a joint may also slow towards 0 by
    up to the servo's own a_dt, 0: none; the joint bounds keep |q_dot| <= sqrt(2 a d), d the
    distance to the limit) and moves every distance row's boundary in by
    eta_k sum_j |W_kj| e_j (docs/controller.md, "On a real arm")."""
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
    """0: x is finite and within |x| <= v_accept, and the prediction for the next step's
    correction is stored; 1: non-finite; 2: over the velocity limits (prev cleared)."""
    n = x.shape[0]
    acc = 0.0
    for i in range(n):
        acc += x[i]
    if not math.isfinite(acc):
        prev[0] = 0.0
        return 1
    for i in range(n):
        if abs(x[i]) > v_accept[i]:
            prev[0] = 0.0
            return 2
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
    return 0


# -- one buffer per type: the step is one call with a handful of arguments ----------------------
# (numba's dispatcher spends ~0.1 us per array argument; the Controller's work arrays are
# numpy views into one float buffer and one int buffer, and the entry points below cut the
# same views from them)
#: the slot table (``slots``, an int64 vector): offsets into fbuf / ibuf and the sizes
N_SLOTS = 54
(
    L_N, L_M, L_NA, L_NJMAX, L_NKROWS, L_NTERMS, L_NAROWS,
    # int buffer
    L_NJ, L_COL0, L_RIP, L_TIP,
    # float buffer
    L_DH, L_BASE, L_LEN, L_RFP, L_W, L_w, L_V, L_RATE, L_TFP, L_A, L_B, L_H, L_F, L_HC, L_FC,
    L_CORR, L_PREV, L_PREVV, L_PREVR, L_QMIN, L_QMAX, L_QDMAX, L_ETAJL, L_AOUT, L_BU, L_BL,
    L_TG, L_WORK, L_VACC,
    # the daqp C call: x, lam and the settings struct (float buffer); the problem and result
    # structs and the int32 sense vector (int buffer); their addresses
    L_X, L_LAM, L_SETTINGS, L_PROB, L_RES, L_SENSE, L_ADDR_PROB, L_ADDR_RES, L_ADDR_SET,
    L_ACTIVE_TOL, L_SCRATCH,
    # arms given as general chains (vfkit.chain): per arm 0 (DH table in L_DH) or 1 (packed
    # chain in L_CHAIN) in the int buffer
    L_CHAIN, L_KIND,
    # the servo model's command limits and row margins (``finish_kernel``)
    L_SERVO,
) = range(N_SLOTS)
#: rows of the kinematics scratch beyond the n_joints + 2 frames (joint and effector DQs)
WORK_EXTRA = 4
#: sizes (in 8-byte words) reserved for daqp's structs (``vfkit.daqp_abi``): the declared
#: fields, the rest zero (NULL pointers, zero counts: no hierarchy, no binaries)
DAQP_STRUCT_WORDS = abi.STRUCT_WORDS
DAQP_SETTINGS_WORDS = abi.SETTINGS_WORDS


def float_slots(n: int, m: int, na: int, njmax: int, nkrows: int, nterms: int, narows: int) -> dict[int, int]:
    """Sizes of the float buffer's parts, by slot."""
    return {
        L_DH: na * 5 * njmax, L_BASE: na * 8, L_LEN: na, L_RFP: nkrows * N_FPAR,
        L_W: m * n, L_w: m, L_V: m, L_RATE: m, L_TFP: nterms * 8, L_A: narows * n, L_B: narows,
        L_H: n * n, L_F: n, L_HC: n * n, L_FC: n, L_CORR: m, L_PREV: 2 + n, L_PREVV: m, L_PREVR: m,
        L_QMIN: n, L_QMAX: n, L_QDMAX: n, L_ETAJL: 1, L_AOUT: m * n, L_BU: n + m, L_BL: n + m,
        L_TG: na * 7, L_WORK: (njmax + WORK_EXTRA) * 8, L_VACC: n, L_SCRATCH: 2 * GEOM_ROWS + 1,
        L_X: n, L_LAM: n + m, L_SETTINGS: DAQP_SETTINGS_WORDS, L_ACTIVE_TOL: 1,
        L_CHAIN: na * (njmax + 1) * CH_WIDTH, L_SERVO: servo_size(n, m),
    }


def int_slots(na: int, nkrows: int, nterms: int, n: int = 0, m: int = 0) -> dict[int, int]:
    return {
        L_NJ: na, L_COL0: na, L_RIP: nkrows * N_IPAR, L_TIP: nterms * 4,
        L_PROB: DAQP_STRUCT_WORDS, L_RES: DAQP_STRUCT_WORDS, L_SENSE: (n + m + 1) // 2,
        L_KIND: na,
    }


def step_buffer_shape(na: int, ns: int, m: int) -> tuple[int, int]:
    """Shape of the per-step output S of ``step_entry``: one state row (``state_size``) per
    arm, then as many rows as hold the m row distances (flat from S[na, 0]). S is new
    every step, so a ControlResult keeps its distances without a copy."""
    return na + (m + ns - 1) // ns, ns


@njit(cache=True)
def step_entry(slots, ib, fb, q, t, S, finish):  # type: ignore[no-untyped-def]
    """Kinematics, every kernel row and the objective on the views of the two buffers (see
    the L_* slots); with ``finish`` also ``finish_entry`` (when no Python block adds rows in
    between). S has the shape ``step_buffer_shape``: the arm states, then each kernel row's
    distance. Returns 1 when an input is not finite or a target quaternion is not unit,
    2 when S is too small."""
    n, m, na, njmax = slots[L_N], slots[L_M], slots[L_NA], slots[L_NJMAX]
    ns = S.shape[1]
    if S.shape[0] * ns < na * ns + m or ns < S_K + K_ROWS * njmax:
        return 2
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
    if check_inputs(q, t, tg) != 0:
        return 1
    any_kinematics(dh, ch, kind, nj, base, L, col0, q, S, work)
    constraint_rows(rip, rfp, S, L, nj, col0, t, W, w, v, rate, scratch, dist)
    objective(tip, tfp, S, L, nj, col0, tg, A, b, H, f, Hc, fc, scratch)
    if finish:
        finish_entry(slots, fb, q, t)
    return 0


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


# -- the QP solve inside the kernel: daqp's C entry point --------------------------------------
# daqp_quadprog(DAQPResult*, DAQPProblem*, DAQPSettings*) is exported by the daqp wheel's
# extension module. vfkit calls it from the compiled step (no Python in between) only for the
# daqp versions whose struct layout it was checked against (``daqp_c_ready``); any other
# version takes the Python ``daqp.Model`` path, with the same results.
TESTED_DAQP_VERSIONS = abi.TESTED_DAQP_VERSIONS
_daqp_quadprog = types.ExternalFunction("daqp_quadprog", types.int32(types.int64, types.int64, types.int64))
_DAQP_C: bool | None = None


def _load_daqp_library() -> bool:
    try:
        from importlib.metadata import version

        import daqp
        import llvmlite.binding as llb

        if version("daqp") not in TESTED_DAQP_VERSIONS:
            return False
        llb.load_library_permanently(daqp.__file__)
        return True
    except Exception:  # noqa: BLE001 - any failure means: use the Python path
        return False


def fill_daqp_structs(slots, ib, fb, n: int, m: int) -> None:  # type: ignore[no-untyped-def]
    """Write daqp's problem, result and settings structs into the buffers by field
    (``vfkit.daqp_abi``; once per Controller: the arrays they point to never move) and
    their addresses into ``slots``."""
    import ctypes

    import daqp

    def addr_f(slot: int) -> int:
        return int(fb.ctypes.data + 8 * slots[slot])

    def addr_i(slot: int) -> int:
        return int(ib.ctypes.data + 8 * slots[slot])

    ib[slots[L_PROB] : slots[L_PROB] + DAQP_STRUCT_WORDS] = 0
    ib[slots[L_RES] : slots[L_RES] + DAQP_STRUCT_WORDS] = 0
    fb[slots[L_SETTINGS] : slots[L_SETTINGS] + DAQP_SETTINGS_WORDS] = 0.0
    # n, m (the n simple bounds and the m rows), ms = n simple bounds
    abi.write_problem(
        addr_i(L_PROB), n, n + m, n, addr_f(L_H), addr_f(L_F), addr_f(L_AOUT), addr_f(L_BU),
        addr_f(L_BL), addr_i(L_SENSE),
    )
    abi.write_result(addr_i(L_RES), addr_f(L_X), addr_f(L_LAM))
    abi.default_settings(ctypes.CDLL(daqp.__file__), addr_f(L_SETTINGS))
    slots[L_ADDR_PROB], slots[L_ADDR_RES] = addr_i(L_PROB), addr_i(L_RES)
    slots[L_ADDR_SET] = addr_f(L_SETTINGS)


def set_primal_tol(slots, fb, tol: float) -> None:  # type: ignore[no-untyped-def]
    fb[slots[L_SETTINGS] + abi.SET_PRIMAL_TOL_WORD] = tol  # DAQPSettings.primal_tol


_RES_EXITFLAG_WORD, _RES_EXITFLAG_SHIFT = abi.RES_EXITFLAG_WORD, abi.RES_EXITFLAG_SHIFT
_RES_ITER_WORD, _RES_ITER_SHIFT = abi.RES_ITER_WORD, abi.RES_ITER_SHIFT
_RES_SOLVE_TIME_WORD, _RES_SETUP_TIME_WORD = abi.RES_SOLVE_TIME_WORD, abi.RES_SETUP_TIME_WORD


@njit(cache=True)
def _int32_field(word, shift):  # type: ignore[no-untyped-def]
    """The signed int32 at bit ``shift`` of the int64 ``word``."""
    e = (word >> shift) & 0xFFFFFFFF
    if e >= 0x80000000:
        e -= 0x100000000
    return e


@njit(cache=True)
def _exitflag(slots, ib):  # type: ignore[no-untyped-def]
    """DAQPResult.exitflag and .iter (``vfkit.daqp_abi``)."""
    res = slots[L_RES]
    return (
        _int32_field(ib[res + _RES_EXITFLAG_WORD], _RES_EXITFLAG_SHIFT),
        _int32_field(ib[res + _RES_ITER_WORD], _RES_ITER_SHIFT),
    )


@njit(cache=True)
def solve_entry(slots, ib, fb):  # type: ignore[no-untyped-def]
    """daqp_quadprog on the buffers' QP; returns (exitflag, iterations)."""
    n, m = slots[L_N], slots[L_M]
    for i in range(slots[L_SENSE], slots[L_SENSE] + (n + m + 1) // 2):
        ib[i] = 0
    _daqp_quadprog(slots[L_ADDR_RES], slots[L_ADDR_PROB], slots[L_ADDR_SET])
    return _exitflag(slots, ib)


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
    Returns (code, exitflag, iterations, active): code (``vfkit.controller.StepCode``) 0
    optimal, 1 bad input, 2 daqp not optimal, 3 non-finite solution, 4 solution over the
    velocity limits, 5 S smaller than ``step_buffer_shape``; ``active`` the
    bitmask of the bounds and rows with |lam| > active_tol (-1 when there are more than 62),
    then daqp's own solve + setup time (s)."""
    rc = step_entry(slots, ib, fb, q, t, S, True)
    if rc != 0:
        return (1 if rc == 1 else 5), 0, 0, 0, 0.0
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
    solve_s = _as_double(ib[res + _RES_SOLVE_TIME_WORD]) + _as_double(ib[res + _RES_SETUP_TIME_WORD])
    if e != 1 and e != 2:
        fb[slots[L_PREV]] = 0.0
        return 2, e, it, 0, solve_s
    n, m = slots[L_N], slots[L_M]
    acc = accept_entry(slots, fb, fb[slots[L_X] : slots[L_X] + n], t)
    if acc != 0:
        return 2 + acc, e, it, 0, solve_s
    mask = 0
    if n + m <= 62:
        tol = fb[slots[L_ACTIVE_TOL]]
        lam0 = slots[L_LAM]
        for i in range(n + m):
            if abs(fb[lam0 + i]) > tol:
                mask |= 1 << i
    else:
        mask = -1
    return 0, e, it, mask, solve_s


@njit(cache=True)
def _as_double(word):  # type: ignore[no-untyped-def]
    """The float64 whose bits are the int64 ``word``."""
    a = np.empty(1, dtype=np.int64)
    a[0] = word
    return a.view(np.float64)[0]


def daqp_c_ready() -> bool:
    """True when the compiled step may call daqp's C entry point: a tested daqp version,
    its library loaded, and a check QP solved through it equal to ``daqp.solve``."""
    global _DAQP_C
    if _DAQP_C is not None:
        return _DAQP_C
    ok = _load_daqp_library()
    if ok:
        try:
            ok = _self_check()
        except Exception:  # noqa: BLE001
            ok = False
    _DAQP_C = ok
    return ok


def _self_check() -> bool:
    import daqp

    rng = np.random.default_rng(0)
    n, m = 4, 3
    slots = np.zeros(N_SLOTS, dtype=np.int64)
    slots[L_N], slots[L_M] = n, m
    fs = {L_H: n * n, L_F: n, L_AOUT: m * n, L_BU: n + m, L_BL: n + m, L_X: n, L_LAM: n + m,
          L_SETTINGS: DAQP_SETTINGS_WORDS}
    off = 0
    for k, v in fs.items():
        slots[k] = off
        off += v
    fb = np.zeros(off)
    slots[L_PROB], slots[L_RES], slots[L_SENSE] = 0, DAQP_STRUCT_WORDS, 2 * DAQP_STRUCT_WORDS
    ib = np.zeros(2 * DAQP_STRUCT_WORDS + (n + m + 1) // 2, dtype=np.int64)
    fill_daqp_structs(slots, ib, fb, n, m)
    settings = abi.DAQPSettings.from_address(int(fb.ctypes.data + 8 * slots[L_SETTINGS]))
    if not abi.layout_matches(settings, daqp.Model().settings):
        return False  # the declared struct is not this library's
    set_primal_tol(slots, fb, 1e-10)
    M = rng.normal(size=(n, n))
    H = M @ M.T + n * np.eye(n)
    f = rng.normal(size=n)
    A = rng.normal(size=(m, n))
    bu = np.concatenate((np.full(n, 0.3), rng.uniform(-0.2, 0.2, m)))
    bl = np.concatenate((np.full(n, -0.3), np.full(m, -1e30)))
    for slot, arr in ((L_H, H.ravel()), (L_F, f), (L_AOUT, A.ravel()), (L_BU, bu), (L_BL, bl)):
        fb[slots[slot] : slots[slot] + arr.size] = arr
    e, _ = solve_entry(slots, ib, fb)
    x_ref, _, e_ref, info = daqp.solve(H, f, A, bu, bl, np.zeros(n + m, dtype=np.int32), primal_tol=1e-10)
    x = fb[slots[L_X] : slots[L_X] + n]
    lam = fb[slots[L_LAM] : slots[L_LAM] + n + m]
    return bool(
        e == e_ref and np.allclose(x, x_ref, atol=1e-12) and np.allclose(lam, info["lam"], atol=1e-12)
    )
