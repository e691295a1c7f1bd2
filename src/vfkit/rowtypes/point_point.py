"""Row type ``point_point``: the tooltip of arm a to a point p, squared ([VFI] Eq. 22).

e = t_a - p, D = |e|^2, J_a = 2 e . J_t. p is a workspace point moving by
``geometry.motion`` (flag 0: zeta = -2 e . p_dot) or the tooltip of arm b (flag 1:
J_b = -2 e . J_t). ``PointPoint`` uses it.
"""

from numba import njit

from vfkit.geometry import G_T, point_or_tooltip
from vfkit.rowtypes.base import Param, offsets, register_row_type

PARAMS = (Param("point", 3), Param("motion", 7))
P_POINT, P_MOTION = offsets(PARAMS)


@njit(cache=True)
def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):  # type: ignore[no-untyped-def]
    px, py, pz, vx, vy, vz = point_or_tooltip(p, P_POINT, P_MOTION, gb, flag, t)
    ex, ey, ez = ga[G_T] - px, ga[G_T + 1] - py, ga[G_T + 2] - pz
    ca[0], ca[1], ca[2] = 2.0 * ex, 2.0 * ey, 2.0 * ez
    cb[0], cb[1], cb[2] = -2.0 * ex, -2.0 * ey, -2.0 * ez
    return ex * ex + ey * ey + ez * ez, -2.0 * (ex * vx + ey * vy + ez * vz)


ROW = register_row_type("point_point", geometry, PARAMS, code=7, doc=__doc__ or "")
