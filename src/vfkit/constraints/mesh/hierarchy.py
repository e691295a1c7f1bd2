"""The oriented-box hierarchy over a mesh's faces: its binary nodes' boxes, the 4-wide nodes
the query walks, and the point/segment-to-box distances (numba)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vfkit.quat import Array

#: a node of the binary box hierarchy (``node_records``; the query walks it 4-wide,
#: ``wide_nodes``): one 64-byte record, 16 float32 that are also 16 int32: the centre c (3),
#: two axes x, y (3 each; the third is z = x cross y, computed in float64), the half extents
#: e (3), then as int32 the right child
#: (-1 for a leaf; the left one is the next node), the first face and the face count. A point
#: p is at distance sum_i max(0, |M_i (p - c)| - e_i)^2 from the box (M: rows x, y, z).
NODE_W = 16
N_RIGHT, N_FIRST, N_COUNT = 12, 13, 14
#: the search prunes a node only when its bound exceeds the radius by this much (relative):
#: the float32 axes are orthonormal to 1e-6 (checked at the build), the bound is exact but
#: for that and round-off (the extents are padded for it, ``_obb_nodes``)
PRUNE_SLACK = 1e-5


@njit(cache=True, inline="always")
def _normal_box(T, f0, f1, zx, zy, zz, mx, my, mz, cost, m):  # type: ignore[no-untyped-def]
    """The box along the unit normal z of faces f0 .. f1 - 1 of T (in-plane axes along the
    principal direction of their vertices about (mx, my, mz)): when its surface measure is
    below ``cost`` its frame goes into m (rows x, y, z) and its centre is returned, else
    (mx, my, mz)."""
    ccx, ccy, ccz = mx, my, mz
    # a first in-plane axis: z crossed with the coordinate axis least along it
    if abs(zx) <= abs(zy) and abs(zx) <= abs(zz):
        ax, ay, az = 0.0, zz, -zy
    elif abs(zy) <= abs(zz):
        ax, ay, az = -zz, 0.0, zx
    else:
        ax, ay, az = zy, -zx, 0.0
    na = math.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / na, ay / na, az / na
    bx_, by_, bz_ = zy * az - zz * ay, zz * ax - zx * az, zx * ay - zy * ax
    # the principal direction of the vertices in that plane
    suu = suv = svv = su = sv = 0.0
    nvx = 0
    for j in range(f0, f1):
        for v in range(3):
            px, py, pz = T[j, 3 * v] - mx, T[j, 3 * v + 1] - my, T[j, 3 * v + 2] - mz
            uu = px * ax + py * ay + pz * az
            vv = px * bx_ + py * by_ + pz * bz_
            su += uu
            sv += vv
            suu += uu * uu
            suv += uu * vv
            svv += vv * vv
            nvx += 1
    su /= nvx
    sv /= nvx
    phi = 0.5 * math.atan2(2.0 * (suv / nvx - su * sv), (suu / nvx - su * su) - (svv / nvx - sv * sv))
    cp, sp = math.cos(phi), math.sin(phi)
    xx, xy, xz = cp * ax + sp * bx_, cp * ay + sp * by_, cp * az + sp * bz_
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    l0 = l1 = l2 = 1e300
    h0 = h1 = h2 = -1e300
    for j in range(f0, f1):
        for v in range(3):
            px, py, pz = T[j, 3 * v] - mx, T[j, 3 * v + 1] - my, T[j, 3 * v + 2] - mz
            w0 = xx * px + xy * py + xz * pz
            w1 = yx * px + yy * py + yz * pz
            w2 = zx * px + zy * py + zz * pz
            l0, h0 = min(l0, w0), max(h0, w0)
            l1, h1 = min(l1, w1), max(h1, w1)
            l2, h2 = min(l2, w2), max(h2, w2)
    e0, e1, e2 = h0 - l0, h1 - l1, h2 - l2
    if e0 * e1 + e1 * e2 + e2 * e0 < cost:
        m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8] = xx, xy, xz, yx, yy, yz, zx, zy, zz
        c0, c1, c2 = 0.5 * (l0 + h0), 0.5 * (l1 + h1), 0.5 * (l2 + h2)
        ccx = mx + c0 * xx + c1 * yx + c2 * zx
        ccy = my + c0 * xy + c1 * yy + c2 * zy
        ccz = mz + c0 * xz + c1 * yz + c2 * zz
    return ccx, ccy, ccz


@njit(cache=True)
def _obb_nodes(T, rng):  # type: ignore[no-untyped-def]
    """Each node's oriented box over its faces (T's rows rng[k, 0] .. + rng[k, 1], leaf
    order; the first 12 float32 of its record, ``NODE_W``): the smaller (by surface) of its
    axis-aligned box and the box along its faces' area-weighted normal, with the in-plane axes
    along the principal direction of its vertices. Near a surface a node's faces are a thin
    curved patch, so this box is thin along the normal where the axis-aligned one, on a tilted
    patch, is not. The centre and axes are rounded to float32 (a frame whose rows are not
    orthonormal to 1e-6 by Gershgorin's bound on M M^T is replaced by the identity), and the
    half extents are the largest |M_i (v - c)| over the vertices v, computed as the query
    computes it, padded (1e-6 relative, 1e-12 m) for round-off and rounded to float32: every
    face's points are in the box, so its distance is a lower bound on theirs (to the factor
    the axes' norm allows, which ``PRUNE_SLACK`` covers)."""
    nn = rng.shape[0]
    out = np.zeros((nn, 12), dtype=np.float32)
    m = np.empty(9)  # the frame's rows x, y, z
    for k in range(nn):
        f0, f1 = rng[k, 0], rng[k, 0] + rng[k, 1]
        sx = sy = sz = 0.0
        area = 0.0
        lx = ly = lz = 1e300
        hx = hy = hz = -1e300
        for j in range(f0, f1):
            ux, uy, uz = T[j, 3] - T[j, 0], T[j, 4] - T[j, 1], T[j, 5] - T[j, 2]
            wx, wy, wz = T[j, 6] - T[j, 0], T[j, 7] - T[j, 1], T[j, 8] - T[j, 2]
            cx, cy, cz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
            sx += cx
            sy += cy
            sz += cz
            area += math.sqrt(cx * cx + cy * cy + cz * cz)
            for v in range(3):
                lx, hx = min(lx, T[j, 3 * v]), max(hx, T[j, 3 * v])
                ly, hy = min(ly, T[j, 3 * v + 1]), max(hy, T[j, 3 * v + 1])
                lz, hz = min(lz, T[j, 3 * v + 2]), max(hz, T[j, 3 * v + 2])
        mx, my, mz = 0.5 * (lx + hx), 0.5 * (ly + hy), 0.5 * (lz + hz)
        ex, ey, ez = hx - lx, hy - ly, hz - lz
        cost = ex * ey + ey * ez + ez * ex
        # the identity frame (the axis-aligned box)
        for i in range(9):
            m[i] = 0.0
        m[0] = m[4] = m[8] = 1.0
        ccx, ccy, ccz = mx, my, mz
        nrm = math.sqrt(sx * sx + sy * sy + sz * sz)
        if nrm > 1e-3 * area:
            ccx, ccy, ccz = _normal_box(T, f0, f1, sx / nrm, sy / nrm, sz / nrm, mx, my, mz, cost, m)
        # rounded to float32 as stored; the third axis as the query computes it
        x0, x1, x2 = np.float64(np.float32(m[0])), np.float64(np.float32(m[1])), np.float64(np.float32(m[2]))
        y0, y1, y2 = np.float64(np.float32(m[3])), np.float64(np.float32(m[4])), np.float64(np.float32(m[5]))
        z0, z1, z2 = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0
        gxx, gyy, gzz = x0 * x0 + x1 * x1 + x2 * x2, y0 * y0 + y1 * y1 + y2 * y2, z0 * z0 + z1 * z1 + z2 * z2
        gxy, gxz, gyz = x0 * y0 + x1 * y1 + x2 * y2, x0 * z0 + x1 * z1 + x2 * z2, y0 * z0 + y1 * z1 + y2 * z2
        sig2 = max(gxx + abs(gxy) + abs(gxz), abs(gxy) + gyy + abs(gyz), abs(gxz) + abs(gyz) + gzz)
        if sig2 > 1.0 + 1e-6:  # (never seen) the axis-aligned box
            x0, x1, x2, y0, y1, y2, z0, z1, z2 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
            ccx, ccy, ccz = mx, my, mz
        c0, c1, c2 = np.float64(np.float32(ccx)), np.float64(np.float32(ccy)), np.float64(np.float32(ccz))
        out[k, 0], out[k, 1], out[k, 2] = c0, c1, c2
        out[k, 3], out[k, 4], out[k, 5] = x0, x1, x2
        out[k, 6], out[k, 7], out[k, 8] = y0, y1, y2
        # the half extents about the centre as stored, computed as the query computes them
        e0 = e1 = e2 = 0.0
        for j in range(f0, f1):
            for v in range(3):
                dx, dy, dz = T[j, 3 * v] - c0, T[j, 3 * v + 1] - c1, T[j, 3 * v + 2] - c2
                e0 = max(e0, abs(x0 * dx + x1 * dy + x2 * dz))
                e1 = max(e1, abs(y0 * dx + y1 * dy + y2 * dz))
                e2 = max(e2, abs(z0 * dx + z1 * dy + z2 * dz))
        out[k, 9] = e0 * (1.0 + 1e-6) + 1e-12
        out[k, 10] = e1 * (1.0 + 1e-6) + 1e-12
        out[k, 11] = e2 * (1.0 + 1e-6) + 1e-12
    return out


def node_records(T: Array, child: np.ndarray, rng: np.ndarray) -> np.ndarray:
    """The binary hierarchy's nodes (nodes x ``NODE_W`` float32; as int32 the right child,
    first face and count): the boxes of ``_obb_nodes``, from which ``wide_nodes`` builds the
    4-wide nodes the query walks. The nodes are in
    depth-first order, a node's left child the next one (``_build_bvh``)."""
    inner = child[:, 0] >= 0
    if not np.array_equal(child[inner, 0], np.flatnonzero(inner) + 1):
        raise AssertionError("the box hierarchy's nodes are not in depth-first order")
    rec = np.zeros((len(child), NODE_W), dtype=np.float32)
    rec[:, :12] = _obb_nodes(T, np.ascontiguousarray(rng, dtype=np.int64))
    ri = rec.view(np.int32)
    ri[:, N_RIGHT] = child[:, 1]
    ri[:, N_FIRST] = rng[:, 0]
    ri[:, N_COUNT] = rng[:, 1]
    return rec


#: a node of the 4-wide hierarchy the query searches (``wide_nodes``): 64 four-byte words,
#: four cache lines: the oriented boxes of its up to four children (12 float32 each, as in
#: ``NODE_W``: child i at words 12 i .. 12 i + 11), then as int32 per child its node (>= 0; -1
#: for a leaf), first face and face count (``W_REF``, ``W_FIRST``, ``W_COUNT`` + i), and the
#: number of children (``W_N``). A node's children are its binary node's grandchildren (a leaf
#: child stands for itself): half the levels, and opening a node reads its children's boxes
#: from one record.
W_WORDS = 64
W_REF, W_FIRST, W_COUNT, W_N = 48, 52, 56, 60


def wide_nodes(rec: np.ndarray, child: np.ndarray, rng: np.ndarray) -> np.ndarray:
    """The 4-wide nodes (nodes x ``W_WORDS`` float32, as int32 the references) from the binary
    hierarchy's records (``node_records``), children and face ranges; node 0 is the root, the
    nodes in depth-first order (a node's children after it)."""
    out: list[np.ndarray] = []
    ri = rec.view(np.int32)

    def make(members: list[int]) -> int:
        node = len(out)
        w = np.zeros(W_WORDS, dtype=np.float32)
        out.append(w)
        wi = w.view(np.int32)
        wi[W_N] = len(members)
        for i, c in enumerate(members):
            w[12 * i : 12 * i + 12] = rec[c, :12]
            wi[W_FIRST + i], wi[W_COUNT + i] = ri[c, N_FIRST], ri[c, N_COUNT]
            wi[W_REF + i] = -1
        for i, c in enumerate(members):
            if child[c, 0] >= 0:
                wi[W_REF + i] = make(grand(c))
        return node

    def grand(k: int) -> list[int]:
        m: list[int] = []
        for c in (int(child[k, 0]), int(child[k, 1])):
            m += [c] if child[c, 0] < 0 else [int(child[c, 0]), int(child[c, 1])]
        return m

    import sys

    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 10000))
    try:
        make(grand(0) if child[0, 0] >= 0 else [0])
    finally:
        sys.setrecursionlimit(old)
    return np.ascontiguousarray(np.array(out, dtype=np.float32))


@njit(cache=True, inline="always")
def _obb_d2(ob, k, o, px, py, pz):  # type: ignore[no-untyped-def]
    """Squared distance from the point p to the oriented box at words o .. o + 11 of record k
    (its centre, two axes and half extents, as in ``NODE_W``; 0 inside)."""
    dx, dy, dz = px - ob[k, o], py - ob[k, o + 1], pz - ob[k, o + 2]
    x0, x1, x2 = np.float64(ob[k, o + 3]), np.float64(ob[k, o + 4]), np.float64(ob[k, o + 5])
    y0, y1, y2 = np.float64(ob[k, o + 6]), np.float64(ob[k, o + 7]), np.float64(ob[k, o + 8])
    d = 0.0
    w = abs(x0 * dx + x1 * dy + x2 * dz) - ob[k, o + 9]
    if w > 0.0:
        d += w * w
    w = abs(y0 * dx + y1 * dy + y2 * dz) - ob[k, o + 10]
    if w > 0.0:
        d += w * w
    w = abs((x1 * y2 - x2 * y1) * dx + (x2 * y0 - x0 * y2) * dy + (x0 * y1 - x1 * y0) * dz) - ob[k, o + 11]
    if w > 0.0:
        d += w * w
    return d


@njit(cache=True)
def _seg_obb_d2(ob, k, o, p0, dv, bp):  # type: ignore[no-untyped-def]
    """Squared distance from the segment p0 + s dv (s in [0, 1]) to the oriented box at words
    o .. o + 11 of record k (``_obb_d2``): the
    segment in the box's frame (bp[11:17] of scratch) against the axis-aligned box there, the
    minimum of a convex piecewise quadratic over the pieces between the s where a coordinate
    enters or leaves the box's slab (each piece's quadratic minimised in closed form).
    ``bp``: 17 floats (0:8 the pieces' ends, 8:11 the caller's dv)."""
    l0 = bp[11:14]
    ld = bp[14:17]
    dx, dy, dz = p0[0] - ob[k, o], p0[1] - ob[k, o + 1], p0[2] - ob[k, o + 2]
    x0, x1, x2 = np.float64(ob[k, o + 3]), np.float64(ob[k, o + 4]), np.float64(ob[k, o + 5])
    y0, y1, y2 = np.float64(ob[k, o + 6]), np.float64(ob[k, o + 7]), np.float64(ob[k, o + 8])
    for i in range(3):
        if i == 0:
            m0, m1, m2 = x0, x1, x2
        elif i == 1:
            m0, m1, m2 = y0, y1, y2
        else:
            m0, m1, m2 = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0
        l0[i] = m0 * dx + m1 * dy + m2 * dz
        ld[i] = m0 * dv[0] + m1 * dv[1] + m2 * dv[2]
    bp[0], bp[1] = 0.0, 1.0
    nb = 2
    for i in range(3):
        if ld[i] != 0.0:
            e = np.float64(ob[k, o + 9 + i])
            for b in (-e, e):
                s = (b - l0[i]) / ld[i]
                if 0.0 < s < 1.0:
                    bp[nb] = s
                    nb += 1
    for i in range(1, nb):  # insertion sort (at most 8)
        x = bp[i]
        j = i - 1
        while j >= 0 and bp[j] > x:
            bp[j + 1] = bp[j]
            j -= 1
        bp[j + 1] = x
    best = 1e300
    for j in range(nb - 1):
        s0, s1 = bp[j], bp[j + 1]
        if s1 <= s0 and nb > 2:
            continue
        sm = 0.5 * (s0 + s1)
        qa, qb = 0.0, 0.0
        for i in range(3):
            e = np.float64(ob[k, o + 9 + i])
            x = l0[i] + sm * ld[i]
            if x < -e:
                g = l0[i] + e
            elif x > e:
                g = l0[i] - e
            else:
                continue
            qa += ld[i] * ld[i]
            qb += ld[i] * g
        s = s0
        if qa > 0.0:
            s = min(max(-qb / qa, s0), s1)
        val = 0.0
        for i in range(3):
            e = np.float64(ob[k, o + 9 + i])
            x = l0[i] + s * ld[i]
            if x < -e:
                val += (-e - x) ** 2
            elif x > e:
                val += (x - e) ** 2
        if val < best:
            best = val
    return best
