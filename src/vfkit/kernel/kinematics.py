"""The compiled kinematics of the step: every arm's pose, the stacked K = [J_t; J_l; J_m; J_r]
of ``vfkit.layout``, tooltip, shaft line and shaft start into its state buffer (the ``S_*``
layout of ``vfkit.kernel.tables``), from a DH table or a general chain (``vfkit.chain``).
The same convention and products as dqrobotics' ``DQ_SerialManipulatorDH``, the oracle of
``tests/test_kernel.py``."""

from __future__ import annotations

import math

from numba import njit

from vfkit.chain import chain_kinematics, joint_column
from vfkit.chain import dqmul8 as _dqmul
from vfkit.chain import qmul4 as _qmul
from vfkit.kernel.tables import S_K, S_L, S_M, S_POSE, S_S, S_T
from vfkit.layout import K_ROWS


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
        revolute = dh[4, i] == 0.0
        ex = ey = ez = 0.0
        if revolute:
            px, py, pz = _translation(f)
            ex, ey, ez = tx - px, ty - py, tz - pz
        joint_column(K, i, revolute, wx, wy, wz, ex, ey, ez, tx, ty, tz, lx, ly, lz, r0, r1, r2, r3)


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

