"""Compiled (numba) numerics of the teleoperation cycle: the relative mapping, the master
force feedback, the angle of R2's tooltip about R1's shaft and the joint-limit excess.

Each function is the float-for-float port of the method named in its docstring
(``RelativeMapping.update``, ``ForceFeedback.forces``, ``AngleTracker.update``); the classes
keep their interfaces and call these, and the compiled trial (``vfkit.sim.compiled``) and the
live cycles call the same functions, so every path computes the same bits. Cached on disk
like ``vfkit.kernel``.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def _basis(ref, lx, ly, lz):  # type: ignore[no-untyped-def]
    """u: ref made normal to l (unit), v = l x u (SimulatedOperator._basis, angle_basis)."""
    d = ref[0] * lx + ref[1] * ly + ref[2] * lz
    ux, uy, uz = ref[0] - d * lx, ref[1] - d * ly, ref[2] - d * lz
    n = math.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / n, uy / n, uz / n
    return ux, uy, uz, ly * uz - lz * uy, lz * ux - lx * uz, lx * uy - ly * ux



@njit(cache=True)
def mapping_update(m_anchor_p, s_anchor_p, scaling, R, M, position, orientation, out_p, out_r):  # type: ignore[no-untyped-def]
    """RelativeMapping.update (unclutched): t_d = t_a + s R (p - p_a), r_d = M r_m / |M r_m|."""
    d0 = position[0] - m_anchor_p[0]
    d1 = position[1] - m_anchor_p[1]
    d2 = position[2] - m_anchor_p[2]
    for i in range(3):
        out_p[i] = s_anchor_p[i] + scaling * (R[i, 0] * d0 + R[i, 1] * d1 + R[i, 2] * d2)
    _unit_product(M, orientation[0], orientation[1], orientation[2], orientation[3], False, out_r)



@njit(cache=True)
def _unit_product(M, v0, v1, v2, v3, transpose, out):  # type: ignore[no-untyped-def]
    """out = M v / |M v| (or M^T v) for a 4 x 4 M (the mapping's rotation map)."""
    v = (v0, v1, v2, v3)
    nrm = 0.0
    for i in range(4):
        acc = 0.0
        for j in range(4):
            acc += (M[j, i] if transpose else M[i, j]) * v[j]
        out[i] = acc
        nrm += acc * acc
    nrm = math.sqrt(nrm)
    for i in range(4):
        out[i] /= nrm



@njit(cache=True)
def feedback_forces(  # type: ignore[no-untyped-def]
    target1, target2, tip1, tip2, l1, vel1, vel2, R1, R2, s1, s2,
    eta_f, eta_v, gamma, guidance, r_guide, f_max, out,
):
    """ForceFeedback.forces: out (2 x 3, master frame, N), saturated at f_max; R_i and s_i
    are mapping i's camera rotation (world <- master) and motion scaling."""
    # guide_error(t1, l1, t2, r_guide)
    d0, d1, d2 = tip2[0] - tip1[0], tip2[1] - tip1[1], tip2[2] - tip1[2]
    ax = d0 * l1[0] + d1 * l1[1] + d2 * l1[2]
    rx, ry, rz = d0 - ax * l1[0], d1 - ax * l1[1], d2 - ax * l1[2]
    rho = math.sqrt(rx * rx + ry * ry + rz * rz)
    if rho < 1e-12:
        gx, gy, gz = 0.0, 0.0, 0.0
    else:
        e = (rho - r_guide) / rho
        gx, gy, gz = e * rx, e * ry, e * rz
    for arm in range(2):
        if arm == 0:
            s, R, target, tip, vel, sign = s1, R1, target1, tip1, vel1, 1.0
        else:
            s, R, target, tip, vel, sign = s2, R2, target2, tip2, vel2, -1.0
        e0 = target[0] - tip[0]
        e1 = target[1] - tip[1]
        e2 = target[2] - tip[2]
        n2 = 0.0
        for i in range(3):
            t_err = (R[0, i] * e0 + R[1, i] * e1 + R[2, i] * e2) / s
            F = -eta_f * gamma * t_err - eta_v * vel[i]
            if guidance:
                g = (R[0, i] * gx + R[1, i] * gy + R[2, i] * gz) / s
                F = F + sign * eta_f * (1.0 - gamma) * g
            out[arm, i] = F
            n2 += F * F
        nrm = math.sqrt(n2)
        if nrm > f_max:
            for i in range(3):
                out[arm, i] *= f_max / nrm



@njit(cache=True)
def limit_excess(q, q_min, q_max):  # type: ignore[no-untyped-def]
    """max over joints of (q - q_max, q_min - q): > 0 when a limit is crossed (rad)."""
    worst = -math.inf
    for i in range(q.shape[0]):
        worst = max(worst, q[i] - q_max[i], q_min[i] - q[i])
    return worst



@njit(cache=True)
def angle_of(ref, t1, l1, t2):  # type: ignore[no-untyped-def]
    """The angle of t2 about the line (t1, l1) in the basis of angle_basis(l1, ref)."""
    ux, uy, uz, vx, vy, vz = _basis(ref, l1[0], l1[1], l1[2])
    d0, d1, d2 = t2[0] - t1[0], t2[1] - t1[1], t2[2] - t1[2]
    return math.atan2(d0 * vx + d1 * vy + d2 * vz, d0 * ux + d1 * uy + d2 * uz)
