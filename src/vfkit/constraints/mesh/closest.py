"""Closest points of a point or a segment and a triangle (numba, scalar float64)."""

from __future__ import annotations

import math

from numba import njit

from vfkit.geometry import closest_parameters


# -- geometry (numba, scalar float64) --------------------------------------------------------------
@njit(cache=True)
def closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):  # type: ignore[no-untyped-def]
    """The point of triangle abc closest to p and its region (R_FACE, R_VA.., R_EAB..)
    (Ericson, Real-Time Collision Detection, 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, 1
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, 4
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 3
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, 6
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), 5
    den = 1.0 / (va + vb + vc)
    v = vb * den
    w = vc * den
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, 0


@njit(cache=True)
def closest_segment_triangle(p0x, p0y, p0z, p1x, p1y, p1z, ax, ay, az, bx, by, bz, cx, cy, cz, nx, ny, nz):  # type: ignore[no-untyped-def]
    """Closest points of the segment p0 p1 and triangle abc (unit normal n): (sigma in [0, 1]
    along the segment, the triangle's point, its region, the distance). A segment through
    the triangle gives distance 0 at the crossing."""
    best = 1e300
    bs, bqx, bqy, bqz, breg = 0.0, 0.0, 0.0, 0.0, 0
    # the endpoints against the triangle
    for k in range(2):
        sx, sy, sz = (p0x, p0y, p0z) if k == 0 else (p1x, p1y, p1z)
        qx, qy, qz, reg = closest_on_triangle(sx, sy, sz, ax, ay, az, bx, by, bz, cx, cy, cz)
        dd = (sx - qx) ** 2 + (sy - qy) ** 2 + (sz - qz) ** 2
        if dd < best:
            best, bs, bqx, bqy, bqz, breg = dd, float(k), qx, qy, qz, reg
    # the segment against each edge
    for k in range(3):
        if k == 0:
            ex0, ey0, ez0, ex1, ey1, ez1, r0, r1, re = ax, ay, az, bx, by, bz, 1, 2, 4
        elif k == 1:
            ex0, ey0, ez0, ex1, ey1, ez1, r0, r1, re = bx, by, bz, cx, cy, cz, 2, 3, 5
        else:
            ex0, ey0, ez0, ex1, ey1, ez1, r0, r1, re = cx, cy, cz, ax, ay, az, 3, 1, 6
        s, u = closest_parameters(p0x, p0y, p0z, p1x, p1y, p1z, ex0, ey0, ez0, ex1, ey1, ez1)
        sx, sy, sz = p0x + s * (p1x - p0x), p0y + s * (p1y - p0y), p0z + s * (p1z - p0z)
        qx, qy, qz = ex0 + u * (ex1 - ex0), ey0 + u * (ey1 - ey0), ez0 + u * (ez1 - ez0)
        dd = (sx - qx) ** 2 + (sy - qy) ** 2 + (sz - qz) ** 2
        if dd < best:
            reg = r0 if u <= 0.0 else (r1 if u >= 1.0 else re)
            best, bs, bqx, bqy, bqz, breg = dd, s, qx, qy, qz, reg
    # a crossing of the triangle's interior
    h0 = (p0x - ax) * nx + (p0y - ay) * ny + (p0z - az) * nz
    h1 = (p1x - ax) * nx + (p1y - ay) * ny + (p1z - az) * nz
    if (h0 < 0.0 < h1) or (h1 < 0.0 < h0):
        s = h0 / (h0 - h1)
        xx, xy, xz = p0x + s * (p1x - p0x), p0y + s * (p1y - p0y), p0z + s * (p1z - p0z)
        qx, qy, qz, reg = closest_on_triangle(xx, xy, xz, ax, ay, az, bx, by, bz, cx, cy, cz)
        if reg == 0:
            return s, xx, xy, xz, 0, 0.0
    return bs, bqx, bqy, bqz, breg, math.sqrt(best)
