"""Row type ``point_line``: the tooltip of arm a to a moving workspace line through p(t)
along the unit ``axis`` u, squared ([VFI] Eq. 32).

e = t_a x u - p x u, D = |e|^2, J_a = 2 (u x e) . J_t, zeta = -2 e . (p_dot x u).
``PointLine`` uses it (with ``other_arm`` it is a ``line_point`` row of that arm's shaft).
"""

from numba import njit

from vfkit.geometry import G_T, motion
from vfkit.rowtypes.base import Param, offsets, register_row_type

PARAMS = (Param("point", 3), Param("axis", 3), Param("motion", 7))
P_POINT, P_AXIS, P_MOTION = offsets(PARAMS)


@njit(cache=True)
def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):  # type: ignore[no-untyped-def]
    ox, oy, oz, vx, vy, vz = motion(p, P_MOTION, t)
    px, py, pz = p[P_POINT] + ox, p[P_POINT + 1] + oy, p[P_POINT + 2] + oz
    ux, uy, uz = p[P_AXIS], p[P_AXIS + 1], p[P_AXIS + 2]
    dx, dy, dz = ga[G_T] - px, ga[G_T + 1] - py, ga[G_T + 2] - pz
    ex, ey, ez = dy * uz - dz * uy, dz * ux - dx * uz, dx * uy - dy * ux
    ca[0] = 2.0 * (uy * ez - uz * ey)
    ca[1] = 2.0 * (uz * ex - ux * ez)
    ca[2] = 2.0 * (ux * ey - uy * ex)
    zeta = -2.0 * (ex * (vy * uz - vz * uy) + ey * (vz * ux - vx * uz) + ez * (vx * uy - vy * ux))
    return ex * ex + ey * ey + ez * ez, zeta


ROW = register_row_type("point_line", geometry, PARAMS, code=8, doc=__doc__ or "")
