"""Row type ``entry_speed``: one lateral-speed row of the shaft at its incision point p.

u . de/dt = (u x p) . dl - u . dm for e = p x l - m and u one of the two unit directions
normal to the shaft (``geometry.normal_basis``; flag 0: u, flag 1: v = l x u). D = 0 and
zeta = 0: the row is a rate limit, its bound (speed_max) is the row's slack
(``EntryPointSpeed``).
"""

from numba import njit

from vfkit.geometry import G_L, normal_basis
from vfkit.rowtypes.base import Param, offsets, register_row_type

PARAMS = (Param("point", 3),)
(P_POINT,) = offsets(PARAMS)


@njit(cache=True)
def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):  # type: ignore[no-untyped-def]
    ux, uy, uz = normal_basis(ga[G_L], ga[G_L + 1], ga[G_L + 2], flag)
    px, py, pz = p[P_POINT], p[P_POINT + 1], p[P_POINT + 2]
    ca[3] = uy * pz - uz * py
    ca[4] = uz * px - ux * pz
    ca[5] = ux * py - uy * px
    ca[6], ca[7], ca[8] = -ux, -uy, -uz
    return 0.0, 0.0


ROW = register_row_type("entry_speed", geometry, PARAMS, code=2, doc=__doc__ or "")
