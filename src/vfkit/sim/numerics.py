"""Compiled (numba) per-step numerics of the simulated operator (the mapping, feedback and
angle it shares with the live cycles are in ``vfkit.teleop.numerics``).

Each function is the float-for-float port of the method named in its docstring (the
classes keep their interfaces and call these); a 15 s trial then spends its time in the
controller, not in a few hundred small numpy operations per step. Cached on disk like
``vfkit.kernel``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vfkit.geometry import closest_parameters
from vfkit.teleop.numerics import _basis, _unit_product

# operator state vector: progress, theta0 (nan until the first step), c_vis (3), h_prev (2 x 3);
# the reactive model's: its drift (4, the care-scaled copy of the drift trajectory), the
# low-passed force factor, the last speed factor (docs/operators.md)
OP_PROGRESS, OP_THETA0, OP_CVIS, OP_HPREV = 0, 1, 2, 5
OP_XDRIFT, OP_SF, OP_S = 11, 15, 16
OP_STATE = 17
# operator parameter vector (see SimulatedOperator.__init__); P_MODEL onwards are read by the
# reactive model only
(
    P_DT, P_DELAY, P_TOTAL, P_LOOP_T, P_MAX_LEAD, P_R_NOM, P_R_BIAS, P_AX_NOM, P_AX_BIAS,
    P_DEPTH, P_VGAIN, P_VLEAK, P_K, P_B, P_MASS,
    P_MODEL, P_DRIFT_A, P_F_TH, P_C_REF, P_CARE, P_S_MIN, P_TAU_F, P_CONTACT, P_SHAFT_L,
) = range(24)
N_OP_PARAMS = 24
#: values of par[P_MODEL]
MODEL_PACED, MODEL_REACTIVE = 0, 1


@njit(cache=True)
def rotation_between(ax, ay, az, bx, by, bz):  # type: ignore[no-untyped-def]
    """teleop.master.rotation_between as a 4-tuple."""
    na = math.sqrt(ax * ax + ay * ay + az * az)
    nb = math.sqrt(bx * bx + by * by + bz * bz)
    ax, ay, az = ax / na, ay / na, az / na
    bx, by, bz = bx / nb, by / nb, bz / nb
    c = ax * bx + ay * by + az * bz
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    s = math.sqrt(cx * cx + cy * cy + cz * cz)
    if s < 1e-12:
        if c > 0:
            return 1.0, 0.0, 0.0, 0.0
        if abs(ax) < 0.9:
            px, py, pz = 0.0, az, -ay  # a x (1, 0, 0)
        else:
            px, py, pz = -az, 0.0, ax  # a x (0, 1, 0)
        n = math.sqrt(px * px + py * py + pz * pz)
        return 0.0, px / n, py / n, pz / n
    half = 0.5 * math.atan2(s, c)
    sh = math.sin(half) / s
    return math.cos(half), cx * sh, cy * sh, cz * sh


# the operator's arrays as views of one buffer (offsets in a layout vector, n = steps)
(
    OB_N, OB_PAR, OB_ST, OB_VIEWS, OB_INTENTS, OB_DRIFT, OB_DEPTH, OB_TREMOR, OB_SPEED, OB_R1DRIFT,
    OB_R, OB_REF, OB_ENTRY2, OB_L20, OB_R20, OB_HOME1, OB_VIEW, OB_FORCES, OB_MPOS, OB_MVEL,
    OB_MORIENT2,
) = range(21)
N_OB = 21


def operator_slots(n: int) -> dict[int, tuple[int, ...]]:
    """Shapes of the operator buffer's parts, by layout slot."""
    return {
        OB_PAR: (N_OP_PARAMS,), OB_ST: (OP_STATE,), OB_VIEWS: (n, 10), OB_INTENTS: (n, 3),
        OB_DRIFT: (n, 4), OB_DEPTH: (n,), OB_TREMOR: (2, n, 3), OB_SPEED: (n,), OB_R1DRIFT: (n, 3),
        OB_R: (3, 3), OB_REF: (3,), OB_ENTRY2: (3,), OB_L20: (3,), OB_R20: (4,), OB_HOME1: (3,),
        OB_VIEW: (10,), OB_FORCES: (2, 3), OB_MPOS: (2, 3), OB_MVEL: (2, 3), OB_MORIENT2: (4,),
    }


def make_buffer(
    slots: dict[int, tuple[int, ...]], n_layout: int
) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray]]:
    """(layout, buffer, views): one float buffer with a view per slot."""
    lay = np.zeros(n_layout, dtype=np.int64)
    off = 0
    for slot, shape in slots.items():
        lay[slot] = off
        off += int(np.prod(shape))
    buf = np.zeros(off)
    views = {
        slot: buf[lay[slot] : lay[slot] + int(np.prod(shape))].reshape(shape) for slot, shape in slots.items()
    }
    return lay, buf, views


@njit(cache=True)
def operator_entry(k, lay, b, m_anchor_p, s_anchor_p, scaling, M):  # type: ignore[no-untyped-def]
    """``operator_step`` on the views of the operator buffer."""
    n = lay[OB_N]
    operator_step(
        k,
        b[lay[OB_PAR] : lay[OB_PAR] + N_OP_PARAMS],
        b[lay[OB_ST] : lay[OB_ST] + OP_STATE],
        b[lay[OB_VIEWS] : lay[OB_VIEWS] + 10 * n].reshape((n, 10)),
        b[lay[OB_INTENTS] : lay[OB_INTENTS] + 3 * n].reshape((n, 3)),
        b[lay[OB_DRIFT] : lay[OB_DRIFT] + 4 * n].reshape((n, 4)),
        b[lay[OB_DEPTH] : lay[OB_DEPTH] + n],
        b[lay[OB_TREMOR] : lay[OB_TREMOR] + 6 * n].reshape((2, n, 3)),
        b[lay[OB_SPEED] : lay[OB_SPEED] + n],
        b[lay[OB_R1DRIFT] : lay[OB_R1DRIFT] + 3 * n].reshape((n, 3)),
        b[lay[OB_R] : lay[OB_R] + 9].reshape((3, 3)),
        b[lay[OB_REF] : lay[OB_REF] + 3],
        m_anchor_p, s_anchor_p, scaling, M,
        b[lay[OB_ENTRY2] : lay[OB_ENTRY2] + 3],
        b[lay[OB_L20] : lay[OB_L20] + 3],
        b[lay[OB_R20] : lay[OB_R20] + 4],
        b[lay[OB_HOME1] : lay[OB_HOME1] + 3],
        b[lay[OB_VIEW] : lay[OB_VIEW] + 10],
        b[lay[OB_FORCES] : lay[OB_FORCES] + 6].reshape((2, 3)),
        b[lay[OB_MPOS] : lay[OB_MPOS] + 6].reshape((2, 3)),
        b[lay[OB_MVEL] : lay[OB_MVEL] + 6].reshape((2, 3)),
        b[lay[OB_MORIENT2] : lay[OB_MORIENT2] + 4],
    )


@njit(cache=True)
def operator_step(  # type: ignore[no-untyped-def]
    k, par, st, views, intents, drift, depth_drift, tremor, speed, r1_drift, R, ref,
    m_anchor_p, s_anchor_p, scaling, M, entry2, l2_0, r2_0, hand_home1,
    view, forces, mpos, mvel, morient2,
):
    """SimulatedOperator.step: both hands and masters advanced by one dt.

    views: n x 10 (t1, l1, t2, angle per step), intents: n x 3 (filled here), both used as
    rings of n entries beyond step n (n is far above the reaction delay);
    mpos, mvel: 2 x 3 master positions and velocities (updated in place); morient2: the
    new orientation of master 2."""
    n = drift.shape[0]
    kk = min(k, n - 1)
    dt = par[P_DT]
    delay = int(par[P_DELAY])
    kr = k % n
    for i in range(10):
        views[kr, i] = view[i]
    if math.isnan(st[OP_THETA0]):
        ux, uy, uz, vx, vy, vz = _basis(ref, view[3], view[4], view[5])
        dx, dy, dz = view[6] - view[0], view[7] - view[1], view[8] - view[2]
        st[OP_THETA0] = math.atan2(dx * vx + dy * vy + dz * vz, dx * ux + dy * uy + dz * uz)
    seen = views[max(0, k - delay) % n]
    omega = par[P_TOTAL] / par[P_LOOP_T] * min(1.0, (k * dt) / 1.0 + 0.05)
    if par[P_MODEL] == MODEL_REACTIVE:
        s = _reactive_factor(par, st, seen, R, ref, entry2, forces, scaling)
        st[OP_PROGRESS] = min(st[OP_PROGRESS] + omega * speed[kk] * s * dt, seen[9] + par[P_MAX_LEAD])
        _care_drift(k, n, par, st, drift, s)
        dr0, dr1, dr2, dr3 = st[OP_XDRIFT], st[OP_XDRIFT + 1], st[OP_XDRIFT + 2], st[OP_XDRIFT + 3]
    else:
        st[OP_PROGRESS] = min(st[OP_PROGRESS] + omega * speed[kk] * dt, seen[9] + par[P_MAX_LEAD])
        dr0, dr1, dr2, dr3 = drift[kk, 0], drift[kk, 1], drift[kk, 2], drift[kk, 3]
    theta = st[OP_THETA0] + st[OP_PROGRESS]
    # intended_point(seen, theta, k)
    lx, ly, lz = seen[3], seen[4], seen[5]
    ux, uy, uz, vx, vy, vz = _basis(ref, lx, ly, lz)
    r = par[P_R_NOM] + par[P_R_BIAS] + dr2
    a = par[P_AX_NOM] + par[P_AX_BIAS] + dr3
    depth = (1.0 / par[P_DEPTH] - 1.0) * depth_drift[kk]
    ct, sn = math.cos(theta), math.sin(theta)
    for i in range(3):
        ui = (ux, uy, uz)[i]
        vi = (vx, vy, vz)[i]
        centre = seen[i] + a * seen[3 + i] + dr0 * ui + dr1 * vi + depth * R[i, 2]
        intents[kr, i] = centre + r * (ct * ui + sn * vi)
    intent = intents[kr]
    if k + 1 > delay:
        old = intents[(k - delay) % n]
        e0, e1, e2 = old[0] - seen[6], old[1] - seen[7], old[2] - seen[8]
        for i in range(3):
            em = (R[0, i] * e0 + R[1, i] * e1 + R[2, i] * e2) / scaling
            if i == 2:
                em *= par[P_DEPTH]
            c = st[OP_CVIS + i]
            st[OP_CVIS + i] = c + dt * (par[P_VGAIN] * em - c / par[P_VLEAK])
    # hand targets: h2 = master_position_for(intent) + c_vis + tremor, h1 = home + drift + tremor
    d0, d1, d2 = intent[0] - s_anchor_p[0], intent[1] - s_anchor_p[1], intent[2] - s_anchor_p[2]
    h = np.empty((2, 3))
    for i in range(3):
        h[1, i] = (
            m_anchor_p[i] + (R[0, i] * d0 + R[1, i] * d1 + R[2, i] * d2) / scaling
            + st[OP_CVIS + i] + tremor[1, kk, i]
        )
        h[0, i] = hand_home1[i] + r1_drift[kk, i] + tremor[0, kk, i]
    # orientation of R2: the shaft pivoting about its entry point toward the intent
    q0, q1, q2, q3 = rotation_between(
        l2_0[0], l2_0[1], l2_0[2], intent[0] - entry2[0], intent[1] - entry2[1], intent[2] - entry2[2]
    )
    b0, b1, b2, b3 = r2_0[0], r2_0[1], r2_0[2], r2_0[3]
    rw = (
        q0 * b0 - q1 * b1 - q2 * b2 - q3 * b3,
        q0 * b1 + q1 * b0 + q2 * b3 - q3 * b2,
        q0 * b2 - q1 * b3 + q2 * b0 + q3 * b1,
        q0 * b3 + q1 * b2 - q2 * b1 + q3 * b0,
    )
    _unit_product(M, rw[0], rw[1], rw[2], rw[3], True, morient2)  # master_orientation_for
    Kh, Bh, mass = par[P_K], par[P_B], par[P_MASS]
    for hand in range(2):
        for i in range(3):
            hi = h[hand, i]
            h_dot = (hi - st[OP_HPREV + 3 * hand + i]) / dt
            acc = (Kh * (hi - mpos[hand, i]) + Bh * (h_dot - mvel[hand, i]) + forces[hand, i]) / mass
            mvel[hand, i] = mvel[hand, i] + dt * acc
            mpos[hand, i] = mpos[hand, i] + dt * mvel[hand, i]
            st[OP_HPREV + 3 * hand + i] = hi


@njit(cache=True)
def segment_distance(p0, p1, q0, q1):  # type: ignore[no-untyped-def]
    """Distance between the segments [p0, p1] and [q0, q1] (3-tuples), by the closest points
    of ``vfkit.geometry.closest_parameters`` (the one routine the constraint rows and the
    trial metrics use)."""
    s, t = closest_parameters(
        p0[0], p0[1], p0[2], p1[0], p1[1], p1[2], q0[0], q0[1], q0[2], q1[0], q1[1], q1[2]
    )
    n2 = 0.0
    for i in range(3):
        w = p0[i] + s * (p1[i] - p0[i]) - q0[i] - t * (q1[i] - q0[i])
        n2 += w * w
    return math.sqrt(n2)


@njit(cache=True)
def _reactive_factor(par, st, seen, R, ref, entry2, forces, scaling):  # type: ignore[no-untyped-def]
    """The reactive operator's speed factor s in [s_min, 1] (docs/operators.md).

    s = max(s_min, s_W * s_F): s_W = min(1, c / c_ref), the steering law's speed-width
    proportionality with c the seen clearance between the instruments; s_F the resistance
    term 1 - (F_res - F_th)+ / (B v_own), low-passed with the reaction time. Stores the
    low-passed s_F and s in the state."""
    dt = par[P_DT]
    # clearance: R1's shaft (its last P_SHAFT_L) against R2's shaft from its entry point to its tip
    L = par[P_SHAFT_L]
    p0 = (seen[0] - L * seen[3], seen[1] - L * seen[4], seen[2] - L * seen[5])
    p1 = (seen[0], seen[1], seen[2])
    q1 = (seen[6], seen[7], seen[8])
    q0 = (entry2[0], entry2[1], entry2[2])
    c = segment_distance(p0, p1, q0, q1) - par[P_CONTACT]
    s_w = min(1.0, max(c, 0.0) / par[P_C_REF])
    # resistance: the force on master 2 against the planned motion (the loop's tangent at the
    # current planned angle, seen from the master)
    theta = st[OP_THETA0] + st[OP_PROGRESS]
    ux, uy, uz, vx, vy, vz = _basis(ref, seen[3], seen[4], seen[5])
    ct, sn = math.cos(theta), math.sin(theta)
    tw = (-sn * ux + ct * vx, -sn * uy + ct * vy, -sn * uz + ct * vz)
    f_along = 0.0
    for i in range(3):
        f_along += forces[1, i] * (R[0, i] * tw[0] + R[1, i] * tw[1] + R[2, i] * tw[2])
    f_res = max(0.0, -f_along)
    v_own = par[P_TOTAL] / par[P_LOOP_T] * par[P_R_NOM] / scaling  # own master speed (m/s)
    s_f = max(0.0, 1.0 - max(0.0, f_res - par[P_F_TH]) / (par[P_B] * v_own))
    st[OP_SF] = st[OP_SF] + dt / par[P_TAU_F] * (s_f - st[OP_SF])
    s = max(par[P_S_MIN], s_w * st[OP_SF])
    st[OP_S] = s
    return s


@njit(cache=True)
def _care_drift(k, n, par, st, drift, s):  # type: ignore[no-untyped-def]
    """Signal-dependent noise: the drift's innovations scaled by s ** care.

    The pre-generated drift is an OU process x_k = a x_{k-1} + b w_k; the reactive operator's
    drift X_k = a X_{k-1} + s^care (x_k - a x_{k-1}) equals it while s = 1."""
    if k < 1 or k >= n:
        return
    a = par[P_DRIFT_A]
    g = s ** par[P_CARE]
    for j in range(4):
        st[OP_XDRIFT + j] = a * st[OP_XDRIFT + j] + g * (drift[k, j] - a * drift[k - 1, j])
