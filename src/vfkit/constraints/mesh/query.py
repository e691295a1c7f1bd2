"""The proximity query: the nearest face per row key within a radius of a point or a segment
(best-first over the 4-wide box hierarchy, numba)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vfkit.constraints.mesh.closest import closest_on_triangle, closest_segment_triangle
from vfkit.constraints.mesh.hierarchy import PRUNE_SLACK, W_N, _obb_d2, _seg_obb_d2
from vfkit.constraints.mesh.records import RI_FACE, RI_KEY, _face_key_records
from vfkit.constraints.mesh.search import (
    _farthest,
    _heap_pop,
    _heap_push,
    _keep,
    _leaf_ref,
    _prefetch_ref,
    _unpack_key,
    hash_size,
)
from vfkit.quat import Array


@njit(cache=True)
def query_point_w(R, RI, nb, nbi, px, py, pz, r, back, out_f, out_reg, out_q, out_d,  # type: ignore[no-untyped-def]
                  out_key, out_j, hk, hn, ht, cnt):
    """The faces whose closest point to p is within r (and p at most ``back`` behind its
    plane), one per row key (the record's key of the region: ``face_records``; the nearest
    face of each): face, region, closest point, distance, key and the face's record (its leaf
    position) into the out arrays, the nearest keys kept when they are full (then only what
    is nearer than the farthest kept is searched; ``_keep``: ties broken by face and key, so
    the result does not depend on the search's order).
    The mesh as ``mesh_records`` lays it out (R, RI: per face in leaf order its record as
    float64 and as int32; nb, nbi: the 4-wide nodes (``W_WORDS``) as float32 and as int32:
    their children's oriented bounds, nodes and faces' ranges in R). Best-first: boxes leave
    a min-heap (hk, hn: up to 4 entries per node) nearest first, an opened node's nearest
    child within the radius is opened next without the heap when no queued box is nearer,
    and the search ends at the first box beyond the search radius (by more than
    ``PRUNE_SLACK``). ht: the kept keys' hash table (``hash_size``).
    cnt[0] += nodes and leaves opened, cnt[1] += faces measured. Returns how many were written."""
    cap = out_f.shape[0]
    n = 0
    far = 0
    r2 = r * r
    rs = r2 * (1.0 + PRUNE_SLACK)
    nbase, rbase = nb.ctypes.data, R.ctypes.data
    for i in range(ht.shape[0]):
        ht[i] = 0
    size = 0
    k = 0
    while True:
        cnt[0] += 1
        if k >= 0:  # a node: its children within the radius, the nearest opened next
            best, bd = np.int64(0), -1.0
            for i in range(nbi[k, W_N]):
                d = _obb_d2(nb, k, 12 * i, px, py, pz)
                if d > rs:
                    continue
                c = _leaf_ref(nbi, k, i)
                _prefetch_ref(c, nbase, rbase)
                if bd < 0.0 or d < bd:
                    if bd >= 0.0:
                        size = _heap_push(hk, hn, size, bd, best)
                    best, bd = c, d
                else:
                    size = _heap_push(hk, hn, size, d, c)
            if bd >= 0.0:
                if size == 0 or bd <= hk[0]:  # nothing queued is nearer: opened without the heap
                    k = best
                    continue
                size = _heap_push(hk, hn, size, bd, best)
        else:  # a leaf: its faces
            j0 = (-k - 1) >> 3
            for j in range(j0, j0 + ((-k - 1) & 7)):
                h = (px - R[j, 0]) * R[j, 9] + (py - R[j, 1]) * R[j, 10] + (pz - R[j, 2]) * R[j, 11]
                if h < -back or h * h > r2:
                    continue
                cnt[1] += 1
                qx, qy, qz, reg = closest_on_triangle(
                    px, py, pz, R[j, 0], R[j, 1], R[j, 2], R[j, 3], R[j, 4], R[j, 5], R[j, 6], R[j, 7],
                    R[j, 8],
                )
                dd = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
                if dd > r2:
                    continue
                key = np.int64(RI[j, RI_KEY + reg])
                f = np.int64(RI[j, RI_FACE])
                slot, n = _keep(key, dd, f, n, cap, far, out_key, out_d, out_f, ht)
                if slot < 0:
                    continue
                out_f[slot], out_reg[slot], out_key[slot], out_j[slot] = f, reg, key, j
                out_q[slot, 0], out_q[slot, 1], out_q[slot, 2] = qx, qy, qz
                out_d[slot] = dd
                if n == cap:  # full: only what is nearer than the farthest kept can enter
                    far = _farthest(out_d, out_key, n)
                    r2 = min(r2, out_d[far])
                    rs = r2 * (1.0 + PRUNE_SLACK)
        if size == 0:
            break
        kd2, k = hk[0], hn[0]
        size = _heap_pop(hk, hn, size)
        if kd2 > rs:
            break
    for i in range(n):
        out_d[i] = math.sqrt(out_d[i])
        out_key[i] = _unpack_key(out_key[i])
    return n


@njit(cache=True)
def query_segment_w(R, RI, nb, nbi, p0, p1, r, back, out_f, out_reg, out_q, out_s,  # type: ignore[no-untyped-def]
                    out_d, out_key, out_j, hk, hn, ht, cnt, bp):
    """``query_point_w`` for the segment p0 p1: per face within r also the segment parameter
    sigma in [0, 1] of the closest pair (out_s). Boxes by their exact distance to the
    segment (``_seg_obb_d2``; ``bp`` 17 floats of scratch), nearest first; a face is measured
    only if the segment is not wholly more than the search radius off its plane."""
    cap = out_f.shape[0]
    n = 0
    far = 0
    r2 = r * r
    dv = bp[8:11]
    for i in range(3):
        dv[i] = p1[i] - p0[i]
    nbase, rbase = nb.ctypes.data, R.ctypes.data
    for i in range(ht.shape[0]):
        ht[i] = 0
    size = 0
    k = 0
    while True:
        cnt[0] += 1
        if k >= 0:
            rs = r2 * (1.0 + PRUNE_SLACK)  # the box distance is exact but for round-off
            best, bd = np.int64(0), -1.0
            for i in range(nbi[k, W_N]):
                d = _seg_obb_d2(nb, k, 12 * i, p0, dv, bp)
                if d > rs:
                    continue
                c = _leaf_ref(nbi, k, i)
                _prefetch_ref(c, nbase, rbase)
                if bd < 0.0 or d < bd:
                    if bd >= 0.0:
                        size = _heap_push(hk, hn, size, bd, best)
                    best, bd = c, d
                else:
                    size = _heap_push(hk, hn, size, d, c)
            if bd >= 0.0:
                if size == 0 or bd <= hk[0]:
                    k = best
                    continue
                size = _heap_push(hk, hn, size, bd, best)
            if size == 0:
                break
            kd2, k = hk[0], hn[0]
            size = _heap_pop(hk, hn, size)
            if kd2 > r2 * (1.0 + PRUNE_SLACK):
                break
            continue
        j0 = (-k - 1) >> 3
        for j in range(j0, j0 + ((-k - 1) & 7)):
            nx, ny, nz = R[j, 9], R[j, 10], R[j, 11]
            h0 = (p0[0] - R[j, 0]) * nx + (p0[1] - R[j, 1]) * ny + (p0[2] - R[j, 2]) * nz
            h1 = h0 + dv[0] * nx + dv[1] * ny + dv[2] * nz
            hm = min(abs(h0), abs(h1))
            if h0 * h1 > 0.0 and hm * hm > r2 * (1.0 + 1e-9):
                continue
            cnt[1] += 1
            s, qx, qy, qz, reg, dist = closest_segment_triangle(
                p0[0], p0[1], p0[2], p1[0], p1[1], p1[2], R[j, 0], R[j, 1], R[j, 2],
                R[j, 3], R[j, 4], R[j, 5], R[j, 6], R[j, 7], R[j, 8], nx, ny, nz,
            )
            if dist * dist > r2:
                continue
            h = h0 + s * (h1 - h0)  # the closest shaft point's height over the face's plane
            if h < -back:
                continue
            key = np.int64(RI[j, RI_KEY + reg])
            f = np.int64(RI[j, RI_FACE])
            slot, n = _keep(key, dist * dist, f, n, cap, far, out_key, out_d, out_f, ht)
            if slot < 0:
                continue
            out_f[slot], out_reg[slot], out_s[slot], out_key[slot], out_j[slot] = f, reg, s, key, j
            out_q[slot, 0], out_q[slot, 1], out_q[slot, 2] = qx, qy, qz
            out_d[slot] = dist * dist
            if n == cap:
                far = _farthest(out_d, out_key, n)
                r2 = min(r2, out_d[far])
        if size == 0:
            break
        kd2, k = hk[0], hn[0]
        size = _heap_pop(hk, hn, size)
        if kd2 > r2 * (1.0 + PRUNE_SLACK):
            break
    for i in range(n):
        out_d[i] = math.sqrt(out_d[i])
        out_key[i] = _unpack_key(out_key[i])
    return n


def query_point(V: Array, F: np.ndarray, N: Array, lo: Array, hi: Array, child: np.ndarray, rng: np.ndarray,
                order: np.ndarray, px: float, py: float, pz: float, r: float, back: float, out_f: np.ndarray,
                out_reg: np.ndarray, out_q: Array, out_d: Array) -> int:
    """``query_point_w`` on a mesh and its boxes as ``TriMesh`` keeps them, one key per face
    (for tests and inspection: packs them each call)."""
    R, ob = _face_key_records(V, F, N, (lo, hi, child, rng, order))
    hk, hn = np.empty(4 * len(ob) + 1), np.empty(4 * len(ob) + 1, dtype=np.int64)
    z = np.zeros(len(out_f), dtype=np.int64)
    return int(query_point_w(R, R.view(np.int32), ob, ob.view(np.int32), float(px), float(py), float(pz),
                             float(r), float(back), out_f, out_reg, out_q, out_d, z, z.copy(), hk, hn,
                             np.zeros(hash_size(len(out_f)), dtype=np.int64), np.zeros(2, dtype=np.int64)))


def query_segment(V: Array, F: np.ndarray, N: Array, lo: Array, hi: Array, child: np.ndarray, rng: np.ndarray,
                  order: np.ndarray, p0: Array, p1: Array, r: float, back: float, out_f: np.ndarray,
                  out_reg: np.ndarray, out_q: Array, out_s: Array, out_d: Array) -> int:
    """``query_segment_w`` on a mesh as ``TriMesh`` keeps it, one key per face (for tests
    and inspection)."""
    R, ob = _face_key_records(V, F, N, (lo, hi, child, rng, order))
    hk, hn = np.empty(4 * len(ob) + 1), np.empty(4 * len(ob) + 1, dtype=np.int64)
    z = np.zeros(len(out_f), dtype=np.int64)
    return int(query_segment_w(R, R.view(np.int32), ob, ob.view(np.int32), np.asarray(p0, dtype=float),
                               np.asarray(p1, dtype=float), float(r), float(back), out_f, out_reg, out_q,
                               out_s, out_d, z, z.copy(), hk, hn,
                               np.zeros(hash_size(len(out_f)), dtype=np.int64), np.zeros(2, dtype=np.int64),
                               np.empty(17)))
