"""Row type ``line_point``: a shaft line (l, m) of arm a to a point p, squared ([VFI] Eq. 34).

e = p x l - m, D = |e|^2, J_a = 2 (e x p) . J_l - 2 e . J_m. p is a workspace point
moving by ``geometry.motion`` (flag 0: zeta = 2 e . (p_dot x l)) or the tooltip of arm b
(flag 1: J_b = 2 (l x e) . J_t, zeta = 0). ``LinePoint``, ``EntrySphere``, ``LVFCylinder``,
``PointLine`` with ``other_arm`` and the guidance term (``GuidanceCylinder``) use it.
"""

from numba import njit

from vfkit.geometry import G_L, G_M, point_or_tooltip
from vfkit.rowtypes.base import Param, offsets, register_row_type

PARAMS = (Param("point", 3), Param("motion", 7))
P_POINT, P_MOTION = offsets(PARAMS)


@njit(cache=True)
def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):  # type: ignore[no-untyped-def]
    lx, ly, lz = ga[G_L], ga[G_L + 1], ga[G_L + 2]
    px, py, pz, vx, vy, vz = point_or_tooltip(p, P_POINT, P_MOTION, gb, flag, t)
    ex = py * lz - pz * ly - ga[G_M]
    ey = pz * lx - px * lz - ga[G_M + 1]
    ez = px * ly - py * lx - ga[G_M + 2]
    ca[3] = 2.0 * (ey * pz - ez * py)
    ca[4] = 2.0 * (ez * px - ex * pz)
    ca[5] = 2.0 * (ex * py - ey * px)
    ca[6], ca[7], ca[8] = -2.0 * ex, -2.0 * ey, -2.0 * ez
    if flag == 1:
        # the tooltip's own block: 2 (l x e) . J_t   (distances.point_to_line)
        cb[0] = 2.0 * (ly * ez - lz * ey)
        cb[1] = 2.0 * (lz * ex - lx * ez)
        cb[2] = 2.0 * (lx * ey - ly * ex)
        return ex * ex + ey * ey + ez * ez, 0.0
    zeta = 2.0 * (ex * (vy * lz - vz * ly) + ey * (vz * lx - vx * lz) + ez * (vx * ly - vy * lx))
    return ex * ex + ey * ey + ez * ez, zeta


ROW = register_row_type("line_point", geometry, PARAMS, code=1, doc=__doc__ or "")
