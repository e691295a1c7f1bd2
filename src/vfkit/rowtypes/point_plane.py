"""Row type ``point_plane``: the tooltip of arm a to a moving plane <x, n> = d(t), signed
([VFI] Eq. 59): D = <t, n> - d(t), J = n . J_t, zeta = -d_dot, with
d(t) = d0 + d_rate t + amplitude sin(2 pi frequency t) (``geometry.plane_offset``).
``PointPlane``, ``TooltipPlane`` and ``MovingPlaneSide`` use it.
"""

from numba import njit

from vfkit.geometry import G_T, plane_offset
from vfkit.rowtypes.base import Param, offsets, register_row_type

PARAMS = (Param("normal", 3), Param("d0"), Param("amplitude"), Param("frequency"), Param("d_rate"))
P_NORMAL, P_D0, P_AMPLITUDE, P_FREQUENCY, P_D_RATE = offsets(PARAMS)


@njit(cache=True)
def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):  # type: ignore[no-untyped-def]
    nx, ny, nz = p[P_NORMAL], p[P_NORMAL + 1], p[P_NORMAL + 2]
    d, d_dot = plane_offset(p[P_D0], p[P_AMPLITUDE], p[P_FREQUENCY], p[P_D_RATE], t)
    ca[0], ca[1], ca[2] = nx, ny, nz
    return ga[G_T] * nx + ga[G_T + 1] * ny + ga[G_T + 2] * nz - d, -d_dot


ROW = register_row_type("point_plane", geometry, PARAMS, code=6, doc=__doc__ or "")
