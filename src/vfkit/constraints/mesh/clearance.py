"""Clearance of tooltips and shaft segments from a mesh, at any distance (for metrics).

The signed distance (m) of each point, or each segment, from a ``TriMesh``: positive on its
free side, negative beyond its surface (the sign from the angle-weighted pseudo-normal at the
closest feature, as the rows take it), by the same query as the rows with an unbounded
radius and one kept face.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vfkit.constraints.mesh.query import query_point_w, query_segment_w
from vfkit.constraints.mesh.records import KM_FACE, mesh_records
from vfkit.constraints.mesh.rows import side_of
from vfkit.constraints.mesh.search import hash_size
from vfkit.constraints.mesh.trimesh import TriMesh
from vfkit.quat import Array

#: the search radius of a clearance (m): everything
_FAR = 1e3


@njit(cache=True)
def _clearances(R, RI, nb, nbi, F, fe, en, vn, P, Lv, Ls, shaft, out):  # type: ignore[no-untyped-def]
    """out[k]: the signed distance of point P[k] (or of the segment P[k] - s Ls[k] Lv[k],
    s in [0, 1], with ``shaft``) from the mesh."""
    cf = np.zeros(1, dtype=np.int64)
    creg = np.zeros(1, dtype=np.int64)
    cq = np.zeros((1, 3))
    cs = np.zeros(1)
    cd = np.zeros(1)
    ck = np.zeros(1, dtype=np.int64)
    cj = np.zeros(1, dtype=np.int64)
    hk = np.empty(4 * nb.shape[0] + 1)
    hn = np.empty(4 * nb.shape[0] + 1, dtype=np.int64)
    ht = np.zeros(hash_size(1), dtype=np.int64)
    cnt = np.zeros(2, dtype=np.int64)
    bp = np.empty(17)
    p1 = np.empty(3)
    for k in range(P.shape[0]):
        x = P[k]
        u = 0.0
        if shaft:  # the tooltip's distance bounds the segment's: the search's radius
            n = query_point_w(R, RI, nb, nbi, x[0], x[1], x[2], _FAR, 1e300, cf, creg, cq, cd, ck, cj, hk, hn,
                              ht, cnt)
            r = cd[0] * (1.0 + 1e-9) + 1e-12 if n > 0 else _FAR
            for i in range(3):
                p1[i] = x[i] - Ls[k] * Lv[k, i]
            n = query_segment_w(R, RI, nb, nbi, x, p1, r, 1e300, cf, creg, cq, cs, cd, ck, cj, hk, hn, ht,
                                cnt, bp)
            u = cs[0] * Ls[k]
        else:
            n = query_point_w(R, RI, nb, nbi, x[0], x[1], x[2], _FAR, 1e300, cf, creg, cq, cd, ck, cj, hk, hn,
                              ht, cnt)
        if n == 0:
            out[k] = math.inf
            continue
        lx, ly, lz = (Lv[k, 0], Lv[k, 1], Lv[k, 2]) if shaft else (0.0, 0.0, 0.0)
        h = side_of(F, fe, en, vn, R, cf[0], creg[0], cj[0], x[0] - u * lx - cq[0, 0],
                    x[1] - u * ly - cq[0, 1], x[2] - u * lz - cq[0, 2])
        out[k] = -cd[0] if h < 0.0 else cd[0]


def mesh_clearance(m: TriMesh, points: Array, directions: Array | None = None,
                   lengths_m: Array | None = None) -> Array:
    """The signed clearance (m) from the mesh of each point (N x 3), or with ``directions``
    (N x 3 unit, the shafts' l) and ``lengths_m`` (N) of each segment [p - L l, p]: positive
    on the free side, negative beyond the surface."""
    R, nb = mesh_records(m, KM_FACE)
    P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    shaft = directions is not None
    Lv = np.ascontiguousarray(directions if shaft else np.zeros_like(P), dtype=np.float64).reshape(-1, 3)
    Ls = np.ascontiguousarray(lengths_m if lengths_m is not None else np.zeros(len(P)), dtype=np.float64)
    out = np.empty(len(P))
    _clearances(R, R.view(np.int32), nb, nb.view(np.int32), m.F, m.face_edges, m.edge_normal, m.vertex_normal,
                P, Lv, Ls, shaft, out)
    return out
