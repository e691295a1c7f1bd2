"""Row type ``line_line``: the shaft line of arm a to a second line, squared ([VFI] Eqs.
39-47, ``distances.line_to_line``).

Line 2 is the shaft of arm b (flag 1) or the workspace line through p(t) along the unit
``axis`` u (flag 0: l2 = u, m2 = p x u, m2_dot = p_dot x u). Not parallel
(|l1 x l2|^2 > ``geometry.PARALLEL_SIN2_THRESHOLD``): D = r^2 / |c|^2, r = l1.m2 + m1.l2,
c = l1 x l2; parallel: D = |l1 x (m1 - s m2)|^2, s = sign(l1.l2). ``LineLine`` uses it.
"""

from numba import njit

from vfkit.geometry import G_L, G_M, PARALLEL_SIN2_THRESHOLD, motion
from vfkit.rowtypes.base import Param, offsets, register_row_type

PARAMS = (Param("point", 3), Param("axis", 3), Param("motion", 7))
P_POINT, P_AXIS, P_MOTION = offsets(PARAMS)


@njit(cache=True)
def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):  # type: ignore[no-untyped-def]
    l1x, l1y, l1z = ga[G_L], ga[G_L + 1], ga[G_L + 2]
    m1x, m1y, m1z = ga[G_M], ga[G_M + 1], ga[G_M + 2]
    wx, wy, wz = 0.0, 0.0, 0.0  # m2_dot
    if flag == 1:
        l2x, l2y, l2z = gb[G_L], gb[G_L + 1], gb[G_L + 2]
        m2x, m2y, m2z = gb[G_M], gb[G_M + 1], gb[G_M + 2]
    else:
        ox, oy, oz, vx, vy, vz = motion(p, P_MOTION, t)
        px, py, pz = p[P_POINT] + ox, p[P_POINT + 1] + oy, p[P_POINT + 2] + oz
        l2x, l2y, l2z = p[P_AXIS], p[P_AXIS + 1], p[P_AXIS + 2]
        m2x, m2y, m2z = py * l2z - pz * l2y, pz * l2x - px * l2z, px * l2y - py * l2x
        wx, wy, wz = vy * l2z - vz * l2y, vz * l2x - vx * l2z, vx * l2y - vy * l2x
    cx, cy, cz = l1y * l2z - l1z * l2y, l1z * l2x - l1x * l2z, l1x * l2y - l1y * l2x
    c2 = cx * cx + cy * cy + cz * cz
    if c2 > PARALLEL_SIN2_THRESHOLD:
        recip = l1x * m2x + l1y * m2y + l1z * m2z + m1x * l2x + m1y * l2y + m1z * l2z
        D = recip * recip / c2
        g = 2.0 * recip / c2
        h = 2.0 * D / c2
        # d recip = m2 . dl1 + l2 . dm1 + m1 . dl2 + l1 . dm2
        # d |l1 x l2|^2 = 2 (l2 x c) . dl1 + 2 (c x l1) . dl2
        ca[3] = g * m2x - h * (l2y * cz - l2z * cy)
        ca[4] = g * m2y - h * (l2z * cx - l2x * cz)
        ca[5] = g * m2z - h * (l2x * cy - l2y * cx)
        ca[6], ca[7], ca[8] = g * l2x, g * l2y, g * l2z
        cb[3] = g * m1x - h * (cy * l1z - cz * l1y)
        cb[4] = g * m1y - h * (cz * l1x - cx * l1z)
        cb[5] = g * m1z - h * (cx * l1y - cy * l1x)
        cb[6], cb[7], cb[8] = g * l1x, g * l1y, g * l1z
        return D, g * (l1x * wx + l1y * wy + l1z * wz)
    # parallel: e = l1 x (m1 - s m2), s = sign(l1 . l2), D = |e|^2
    s = 1.0 if l1x * l2x + l1y * l2y + l1z * l2z >= 0.0 else -1.0
    dx, dy, dz = m1x - s * m2x, m1y - s * m2y, m1z - s * m2z
    ex, ey, ez = l1y * dz - l1z * dy, l1z * dx - l1x * dz, l1x * dy - l1y * dx
    # de = dl1 x dm + l1 x (dm1 - s dm2):  2 (dm x e) . dl1 + 2 (e x l1) . (dm1 - s dm2)
    fx, fy, fz = ey * l1z - ez * l1y, ez * l1x - ex * l1z, ex * l1y - ey * l1x
    ca[3] = 2.0 * (dy * ez - dz * ey)
    ca[4] = 2.0 * (dz * ex - dx * ez)
    ca[5] = 2.0 * (dx * ey - dy * ex)
    ca[6], ca[7], ca[8] = 2.0 * fx, 2.0 * fy, 2.0 * fz
    cb[6], cb[7], cb[8] = -2.0 * s * fx, -2.0 * s * fy, -2.0 * s * fz
    return ex * ex + ey * ey + ez * ez, -2.0 * s * (fx * wx + fy * wy + fz * wz)


ROW = register_row_type("line_line", geometry, PARAMS, code=10, doc=__doc__ or "")
