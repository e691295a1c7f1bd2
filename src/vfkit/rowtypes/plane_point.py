"""Row type ``plane_point``: the plane of arm a (normal l_a through its tooltip t_a, [VFI]
Eqs. 55-56) to a point p, signed: D = <p - t_a, l_a>, J_a = -l_a . J_t + (p - t_a) . J_l.

p is a workspace point moving by ``geometry.motion`` (flag 0: zeta = p_dot . l_a) or the
tooltip of arm b (flag 1: J_b = l_a . J_t, zeta = 0; the LVF planes). ``PlanePoint`` and
``LVFPlane`` use it.
"""

from numba import njit

from vfkit.geometry import G_L, G_T, motion
from vfkit.rowtypes.base import Param, offsets, register_row_type

PARAMS = (Param("point", 3), Param("motion", 7))
P_POINT, P_MOTION = offsets(PARAMS)


@njit(cache=True)
def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):  # type: ignore[no-untyped-def]
    nx, ny, nz = ga[G_L], ga[G_L + 1], ga[G_L + 2]
    if flag == 1:
        dx, dy, dz = gb[G_T] - ga[G_T], gb[G_T + 1] - ga[G_T + 1], gb[G_T + 2] - ga[G_T + 2]
        ca[0], ca[1], ca[2] = -nx, -ny, -nz
        ca[3], ca[4], ca[5] = dx, dy, dz
        cb[0], cb[1], cb[2] = nx, ny, nz
        return dx * nx + dy * ny + dz * nz, 0.0
    ox, oy, oz, vx, vy, vz = motion(p, P_MOTION, t)
    dx = p[P_POINT] + ox - ga[G_T]
    dy = p[P_POINT + 1] + oy - ga[G_T + 1]
    dz = p[P_POINT + 2] + oz - ga[G_T + 2]
    ca[0], ca[1], ca[2] = -nx, -ny, -nz
    ca[3], ca[4], ca[5] = dx, dy, dz
    return dx * nx + dy * ny + dz * nz, vx * nx + vy * ny + vz * nz


ROW = register_row_type("plane_point", geometry, PARAMS, code=9, doc=__doc__ or "")
