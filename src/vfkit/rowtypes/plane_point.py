"""Row type ``plane_point``: the plane of arm a (normal l_a through its tooltip t_a, [VFI]
Eqs. 55-56) to a point p, signed: D = <p - t_a, l_a>, J_a = -l_a . J_t + (p - t_a) . J_l.

p is a workspace point moving by ``geometry.motion`` (flag 0: zeta = p_dot . l_a) or the
tooltip of arm b (flag 1: J_b = l_a . J_t, zeta = 0; the LVF planes). ``PlanePoint`` and
``LVFPlane`` use it.
"""

from numba import njit

from vfkit.geometry import G_L, G_T, point_or_tooltip
from vfkit.rowtypes.base import Param, offsets, register_row_type

PARAMS = (Param("point", 3), Param("motion", 7))
P_POINT, P_MOTION = offsets(PARAMS)


@njit(cache=True)
def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):  # type: ignore[no-untyped-def]
    nx, ny, nz = ga[G_L], ga[G_L + 1], ga[G_L + 2]
    px, py, pz, vx, vy, vz = point_or_tooltip(p, P_POINT, P_MOTION, gb, flag, t)
    dx, dy, dz = px - ga[G_T], py - ga[G_T + 1], pz - ga[G_T + 2]
    ca[0], ca[1], ca[2] = -nx, -ny, -nz
    ca[3], ca[4], ca[5] = dx, dy, dz
    if flag == 1:
        cb[0], cb[1], cb[2] = nx, ny, nz
        return dx * nx + dy * ny + dz * nz, 0.0
    return dx * nx + dy * ny + dz * nz, vx * nx + vy * ny + vz * nz


ROW = register_row_type("plane_point", geometry, PARAMS, code=9, doc=__doc__ or "")
