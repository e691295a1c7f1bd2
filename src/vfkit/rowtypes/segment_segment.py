"""Row type ``segment_segment``: the shaft segments [s, t] of arms a and b, squared distance
between their closest points (``geometry.closest_parameters``), envelope Jacobian.

The closest point of shaft a is t_a - k_a l_a with k_a = (1 - s) L_a, so with e = c_a - c_b
J_a = 2 e . (J_t - k_a J_l) and J_b = -2 e . (J_t - k_b J_l); zeta = 0 (both arms driven).
``SegmentSegment`` and ``ShaftShaft`` use it.
"""

from numba import njit

from vfkit.geometry import G_L, G_S, G_T, closest_parameters
from vfkit.rowtypes.base import register_row_type

PARAMS = ()


@njit(cache=True)
def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):  # type: ignore[no-untyped-def]
    s, u = closest_parameters(
        ga[G_S], ga[G_S + 1], ga[G_S + 2], ga[G_T], ga[G_T + 1], ga[G_T + 2],
        gb[G_S], gb[G_S + 1], gb[G_S + 2], gb[G_T], gb[G_T + 1], gb[G_T + 2],
    )
    k1 = (1.0 - s) * La
    k2 = (1.0 - u) * Lb
    ex = (ga[G_T] - k1 * ga[G_L]) - (gb[G_T] - k2 * gb[G_L])
    ey = (ga[G_T + 1] - k1 * ga[G_L + 1]) - (gb[G_T + 1] - k2 * gb[G_L + 1])
    ez = (ga[G_T + 2] - k1 * ga[G_L + 2]) - (gb[G_T + 2] - k2 * gb[G_L + 2])
    ax, ay, az = 2.0 * ex, 2.0 * ey, 2.0 * ez
    ca[0], ca[1], ca[2] = ax, ay, az
    ca[3], ca[4], ca[5] = -k1 * ax, -k1 * ay, -k1 * az
    cb[0], cb[1], cb[2] = -ax, -ay, -az
    cb[3], cb[4], cb[5] = k2 * ax, k2 * ay, k2 * az
    return ex * ex + ey * ey + ez * ez, 0.0


ROW = register_row_type("segment_segment", geometry, PARAMS, code=3, doc=__doc__ or "")
