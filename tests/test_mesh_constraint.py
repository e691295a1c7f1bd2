"""The mesh keep-out constraint (vfkit.constraints.mesh, docs/anatomy.md, issue 17).

* the query against a brute-force float64 computation over all faces (another formulation:
  projection and barycentric coordinates, edges by clamped projection; segments by the
  clamped two-parameter minimum), to 1e-12 m, at 10^4 points and 2000 segments, points
  exactly over edges and vertices included, on a box, an L-shaped mesh (a concave crease)
  and an icosphere;
* the rows' Jacobians by finite differences at seeded configurations (tooltip and shaft);
* closed loop: R2's target driven 10 mm into the mesh over a face, along an edge, into a
  concave crease and onto a vertex: never more than 0.05 mm beyond d_safe; out of the crease
  again without sticking; row changes counted while sliding along an edge, merged and not;
* mesh hygiene: degenerate faces dropped, non-manifold edges, inconsistent winding and open
  meshes refused or reported by name and count.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from vfkit.constraints import CONSTRAINT_TYPES, MeshKeepOut, TriMesh, stacked_K
from vfkit.constraints import mesh as mk
from vfkit.controller import OPTIMAL
from vfkit.errors import ConfigError
from vfkit.objectives import Pose
from vfkit.presets import build_constraint, get_preset, make_controller
from vfkit.workspace import build_workspace

DT = 1e-3
TOL_M = 0.05e-3
MM = 1e-3


# -- test meshes ------------------------------------------------------------------------------------
_DIRS = {  # outward normal -> (u, w) tangents with u x w = n
    (1, 0, 0): ((0, 1, 0), (0, 0, 1)), (-1, 0, 0): ((0, 0, 1), (0, 1, 0)),
    (0, 1, 0): ((0, 0, 1), (1, 0, 0)), (0, -1, 0): ((1, 0, 0), (0, 0, 1)),
    (0, 0, 1): ((1, 0, 0), (0, 1, 0)), (0, 0, -1): ((0, 1, 0), (1, 0, 0)),
}


def voxel_mesh(cells, h):
    """The outward-wound surface of a union of cubes of side h at integer cells (i, j, k)."""
    cells = set(map(tuple, cells))
    V, F, index = [], [], {}

    def vid(p):
        if p not in index:
            index[p] = len(V)
            V.append(p)
        return index[p]

    for c in cells:
        for n, (u, w) in _DIRS.items():
            if tuple(np.add(c, n)) in cells:
                continue
            base = tuple(c[i] + (1 if n[i] > 0 else 0) for i in range(3))
            c0 = base
            c1 = tuple(np.add(base, u))
            c2 = tuple(np.add(np.add(base, u), w))
            c3 = tuple(np.add(base, w))
            a, b, cc, d = (vid(tuple(int(x) for x in p)) for p in (c0, c1, c2, c3))
            F += [(a, b, cc), (a, cc, d)]
    return np.array(V, dtype=float) * h, np.array(F, dtype=np.int64)


def box_cells(nx, ny, nz, x0=0, y0=0, z0=0):
    return [(x0 + i, y0 + j, z0 + k) for i in range(nx) for j in range(ny) for k in range(nz)]


def make_meshes():
    box = voxel_mesh(box_cells(2, 2, 2, -1, -1, -2), 10 * MM)  # top face z = 0, 8 faces a side
    ell = voxel_mesh(box_cells(4, 2, 1, -2, -1, -1) + box_cells(2, 2, 2, -2, -1, 0), 10 * MM)
    V, F = mk.icosphere(2)
    return {"box": box, "L": ell, "icosphere": (V * 20 * MM, F)}


# -- brute force ---------------------------------------------------------------------------------------
def _point_segment_d2(P, A, B):
    """|P - closest point of AB|^2 per row (P: (n, 3) or (3,))."""
    AB = B - A
    t = np.clip(((P - A) * AB).sum(-1) / (AB * AB).sum(-1), 0.0, 1.0)
    Q = A + t[..., None] * AB
    return ((P - Q) ** 2).sum(-1)


def _inside(X, A, e1, e2):
    """Whether X (projected on the plane) is inside each triangle, by the Gram system."""
    r = X - A
    g11, g12, g22 = (e1 * e1).sum(-1), (e1 * e2).sum(-1), (e2 * e2).sum(-1)
    b1, b2 = (r * e1).sum(-1), (r * e2).sum(-1)
    det = g11 * g22 - g12 * g12
    s = (b1 * g22 - b2 * g12) / det
    t = (b2 * g11 - b1 * g12) / det
    return (s >= 0) & (t >= 0) & (s + t <= 1)


def brute_point(V, F, p):
    """The distance from p (..., 1, 3) to every face: the projection when it lands inside
    (barycentric coordinates from the Gram system), else the nearest of the three edges."""
    return _brute_tri(p, V[F[:, 0]], V[F[:, 1]], V[F[:, 2]])


def _brute_tri(p, A, B, C):
    e1, e2 = B - A, C - A
    n = np.cross(e1, e2)
    n /= np.sqrt((n * n).sum(-1))[..., None]
    h = ((p - A) * n).sum(-1)
    X = p - h[..., None] * n
    edge = np.sqrt(np.minimum(np.minimum(_point_segment_d2(p, A, B), _point_segment_d2(p, B, C)),
                              _point_segment_d2(p, C, A)))
    return np.where(_inside(X, A, e1, e2), np.abs(h), edge)


def _seg_seg_brute(P0, P1, A, B):
    """Distance of segments P0P1 (..., 1, 3) to segments AB (F, 3): the unconstrained
    minimum if inside [0, 1]^2, else the best of the four sides of the square."""
    P0, P1 = np.broadcast_arrays(P0, P1)
    shape = np.broadcast_shapes(P0.shape, A.shape)
    P0, P1, A, B = (np.broadcast_to(x, shape) for x in (P0, P1, A, B))
    d1, d2, r = P1 - P0, B - A, P0 - A
    a, e, b = (d1 * d1).sum(-1), (d2 * d2).sum(-1), (d1 * d2).sum(-1)
    c, f = (d1 * r).sum(-1), (d2 * r).sum(-1)
    det = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (b * f - c * e) / det
        u = (a * f - b * c) / det
    ok = (det > 1e-20 * a * e) & (s >= 0) & (s <= 1) & (u >= 0) & (u <= 1)
    X = P0 + np.where(ok, s, 0.0)[..., None] * d1
    Y = A + np.where(ok, u, 0.0)[..., None] * d2
    inner = np.where(ok, ((X - Y) ** 2).sum(-1), np.inf)
    sides = np.minimum.reduce([
        _point_segment_d2(P0, A, B), _point_segment_d2(P1, A, B),
        _point_segment_d2(A, P0, P1), _point_segment_d2(B, P0, P1),
    ])
    return np.sqrt(np.minimum(inner, sides))


def brute_segment(V, F, p0, p1):
    """The distance from segments p0 p1 (..., 1, 3) to every face."""
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(B - A, C - A)
    n /= np.sqrt((n * n).sum(-1))[:, None]
    d = np.minimum.reduce([
        brute_point(V, F, p0), brute_point(V, F, p1),
        _seg_seg_brute(p0, p1, A, B), _seg_seg_brute(p0, p1, B, C), _seg_seg_brute(p0, p1, C, A),
    ])
    h0, h1 = ((p0 - A) * n).sum(-1), ((p1 - A) * n).sum(-1)
    cross = h0 * h1 < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        X = p0 + (h0 / (h0 - h1))[..., None] * (p1 - p0)
    return np.where(cross & _inside(X, A, B - A, C - A), 0.0, d)


# -- the query ------------------------------------------------------------------------------------------
def _query_all(m, p, r=1.0):
    cap = m.n_faces
    of, oreg, oq, od = np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros((cap, 3)), np.zeros(cap)
    lo, hi, child, rng, order = m.bvh
    k = mk.query_point(m.V, m.F, m.N, lo, hi, child, rng, order, p[0], p[1], p[2], r, 1e9, of, oreg, oq, od)
    return of[:k], oreg[:k], oq[:k], od[:k]


def test_a_full_query_keeps_the_nearest_faces():
    """With fewer slots than faces in range, the nearest ones are kept (the search then
    prunes by the farthest kept)."""
    V, F = make_meshes()["icosphere"]
    m = TriMesh(V, F, "icosphere", "outside")
    rng = np.random.default_rng(5)
    lo, hi, child, rngs, order = m.bvh
    for p in rng.uniform(-0.03, 0.03, size=(300, 3)):
        bd = np.sort(brute_point(m.V, m.F, p))
        cap = 8
        of, oreg, oq, od = np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros((cap, 3)), np.zeros(cap)
        k = mk.query_point(m.V, m.F, m.N, lo, hi, child, rngs, order, p[0], p[1], p[2], 0.05, 1e9, of, oreg, oq, od)
        want = bd[bd <= 0.05][:cap]
        assert k == len(want)
        np.testing.assert_allclose(np.sort(od[:k]), want, rtol=0, atol=1e-15)


def _query_seg(m, p0, p1, r=1.0):
    cap = m.n_faces
    of, oreg, oq, os_, od = (np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros((cap, 3)),
                             np.zeros(cap), np.zeros(cap))
    lo, hi, child, rng, order = m.bvh
    k = mk.query_segment(m.V, m.F, m.N, lo, hi, child, rng, order, p0, p1, r, 1e9, of, oreg, oq, os_, od)
    return of[:k], oreg[:k], oq[:k], os_[:k], od[:k]


def _special_points(m, rng, n):
    """Points exactly over vertices and edges (along a normal of a face there) and over face
    centroids, at 0 to 8 mm."""
    out = []
    for _ in range(n):
        f = int(rng.integers(m.n_faces))
        a, b, c = m.V[m.F[f]]
        kind = rng.integers(3)
        base = a if kind == 0 else (a + rng.uniform() * (b - a) if kind == 1 else (a + b + c) / 3)
        out.append(base + rng.uniform(0.0, 8 * MM) * m.N[f])
    return np.array(out)


@pytest.mark.parametrize("name", ["box", "L", "icosphere"])
def test_the_query_agrees_with_brute_force(name):
    V, F = make_meshes()[name]
    m = TriMesh(V, F, name, "outside")
    rng = np.random.default_rng(17)
    lo, hi = m.V.min(0) - 10 * MM, m.V.max(0) + 10 * MM
    n_total = {"box": 3400, "L": 3300, "icosphere": 3300}[name]  # 10^4 points over the three meshes
    pts = np.vstack([rng.uniform(lo, hi, size=(n_total - 1000, 3)), _special_points(m, rng, 1000)])
    worst, worst_point = 0.0, 0.0
    r_inf = 5 * MM
    BD = brute_point(m.V, m.F, pts[:, None, :])
    on_face = []
    for p, bd in zip(pts, BD):
        f, reg, q, d = _query_all(m, p)
        assert len(f) == m.n_faces  # r = 1 m: every face
        worst = max(worst, abs(d.min() - bd.min()))
        # the reported closest point is at the reported distance and on its face
        k = int(np.argmin(d))
        worst_point = max(worst_point, abs(np.sqrt(((p - q[k]) ** 2).sum()) - d[k]))
        on_face.append((q[k], f[k]))
        # within the influence distance: exactly the faces brute force finds (ties aside)
        f5, _, _, d5 = _query_all(m, p, r_inf)
        want = set(np.flatnonzero(bd <= r_inf - 1e-12)) | (set(f5) & set(np.flatnonzero(np.abs(bd - r_inf) <= 1e-12)))
        assert set(f5.tolist()) == want
    Q = np.array([x for x, _ in on_face])
    FF = m.F[[f for _, f in on_face]]
    worst_point = max(worst_point, float(_brute_tri(Q, m.V[FF[:, 0]], m.V[FF[:, 1]], m.V[FF[:, 2]]).max()))
    print(f"{name}: points, worst distance error {worst:.2e} m, closest point {worst_point:.2e} m")
    assert worst <= 1e-12, worst
    assert worst_point <= 1e-12, worst_point
    # segments (the shaft)
    worst = 0.0
    p0s = rng.uniform(lo, hi, size=(400, 3))
    p1s = p0s + rng.normal(size=(400, 3)) * 15 * MM
    BD = brute_segment(m.V, m.F, p0s[:, None, :], p1s[:, None, :])
    for p0, p1, bd in zip(p0s, p1s, BD):
        f, reg, q, s, d = _query_seg(m, p0, p1)
        worst = max(worst, abs(d.min() - bd.min()))
    print(f"{name}: segments, worst distance error {worst:.2e} m")
    assert worst <= 1e-12, worst


@njit(cache=False)
def _every_face(T, p0, p1, r, back, shaft, dd, reg):
    """Every face measured by the routines the search uses (the same floats): squared
    distance (inf beyond r or more than ``back`` behind the plane) and region."""
    for j in range(T.shape[0]):
        if shaft:
            s, qx, qy, qz, rg, dist = mk.closest_segment_triangle(
                p0[0], p0[1], p0[2], p1[0], p1[1], p1[2], T[j, 0], T[j, 1], T[j, 2], T[j, 3], T[j, 4],
                T[j, 5], T[j, 6], T[j, 7], T[j, 8], T[j, 9], T[j, 10], T[j, 11])
            d2 = dist * dist
            h0 = (p0[0] - T[j, 0]) * T[j, 9] + (p0[1] - T[j, 1]) * T[j, 10] + (p0[2] - T[j, 2]) * T[j, 11]
            h1 = (p1[0] - T[j, 0]) * T[j, 9] + (p1[1] - T[j, 1]) * T[j, 10] + (p1[2] - T[j, 2]) * T[j, 11]
            h = h0 + s * (h1 - h0)
        else:
            qx, qy, qz, rg = mk.closest_on_triangle(p0[0], p0[1], p0[2], T[j, 0], T[j, 1], T[j, 2], T[j, 3],
                                                     T[j, 4], T[j, 5], T[j, 6], T[j, 7], T[j, 8])
            d2 = (p0[0] - qx) ** 2 + (p0[1] - qy) ** 2 + (p0[2] - qz) ** 2
            h = (p0[0] - T[j, 0]) * T[j, 9] + (p0[1] - T[j, 1]) * T[j, 10] + (p0[2] - T[j, 2]) * T[j, 11]
        dd[j] = np.inf if (d2 > r * r or h < -back) else d2
        reg[j] = rg


def _brute_kept(T, order, KT, p0, p1, r, back, cap, shaft):
    """What the search must keep, from every face: per row key the first face in the order
    (distance, face) among those within r (and at most ``back`` behind their plane), then
    the first ``cap`` keys in the order (distance, key): {key: (distance, face, region)}."""
    dd, reg = np.empty(len(T)), np.empty(len(T), dtype=np.int64)
    _every_face(T, p0, p1, r, back, shaft, dd, reg)
    out = {}
    for j in np.flatnonzero(np.isfinite(dd)):
        key, f = int(KT[j, reg[j]]), int(order[j])
        if key not in out or (dd[j], f) < out[key][:2]:
            out[key] = (float(dd[j]), f, int(reg[j]))
    keep = sorted(out, key=lambda k: (out[k][0], k))[:cap]
    return {k: (float(np.sqrt(out[k][0])), out[k][1], out[k][2]) for k in keep}


@pytest.mark.parametrize("part", ["tip", "shaft"])
def test_the_box_search_keeps_exactly_what_every_face_gives(part):
    """The search (oriented boxes, nearest first, pruned by the farthest kept) against every
    face at 1500 random poses within the influence distance of a bumpy closed torus (convex,
    concave and saddle features) and of the thorax, with the row keys and the candidate cap
    the constraint uses: the same keys, distances (the same floats), faces and regions. The
    boxes only decide what is measured, so any search that misses nothing a bound allows
    gives this set (ties broken by face and key); mesh_rows makes the rows from it."""
    u = np.arange(60) * 2 * np.pi / 60
    w = np.arange(40) * 2 * np.pi / 40
    U, W = np.meshgrid(u, w, indexing="ij")
    rr = 0.012 * (1 + 0.08 * np.sin(7 * U) * np.sin(5 * W))
    Vt = np.stack([(0.03 + rr * np.cos(W)) * np.cos(U), (0.03 + rr * np.cos(W)) * np.sin(U), rr * np.sin(W)], -1)
    i, j = np.meshgrid(np.arange(60), np.arange(40), indexing="ij")
    a, b = i * 40 + j, ((i + 1) % 60) * 40 + j
    c, d = ((i + 1) % 60) * 40 + (j + 1) % 40, i * 40 + (j + 1) % 40
    Ft = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    rng = np.random.default_rng(23)
    shaft = part == "shaft"
    cap, r, back = 32, 0.01, 0.001
    checked = 0
    for m in (TriMesh(Vt.reshape(-1, 3), Ft, "torus", "outside"), mk.thorax_mesh()):
        T, _, order = mk.pack_bvh(m.V, m.F, m.N, m.bvh)
        KT = np.ascontiguousarray(mk.feature_keys(m, mk.KM_SHAFT if shaft else mk.KM_TIP)[order])
        R, ob = mk.mesh_records(m, mk.KM_SHAFT if shaft else mk.KM_TIP)
        RI, ni, oj, ht = R.view(np.int32), ob.view(np.int32), np.zeros(cap, np.int64), np.zeros(mk.hash_size(cap), np.int64)
        hk, hn = np.empty(4 * len(ob) + 1), np.empty(4 * len(ob) + 1, dtype=np.int64)
        of, oreg, ok = np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros(cap, np.int64)
        oq, os_, od = np.zeros((cap, 3)), np.zeros(cap), np.zeros(cap)
        cnt = np.zeros(2, dtype=np.int64)
        for _ in range(750):
            f = int(rng.integers(m.n_faces))
            x = m.V[m.F[f]].mean(axis=0) + rng.uniform(-0.0005, 0.8 * r) * m.N[f]
            if rng.uniform() < 0.3:  # exactly over a vertex or an edge
                x = (m.V[m.F[f, 0]] if rng.uniform() < 0.5 else m.V[m.F[f, :2]].mean(axis=0)) + rng.uniform(0, 0.8 * r) * m.N[f]
            x1 = x + rng.normal(size=3) * 0.01
            if shaft:
                k = mk.query_segment_w(R, RI, ob, ni, x, x1, r, back, of, oreg, oq, os_, od, ok, oj, hk, hn, ht, cnt,
                                       np.empty(17))
            else:
                k = mk.query_point_w(R, RI, ob, ni, x[0], x[1], x[2], r, back, of, oreg, oq, od, ok, oj, hk, hn, ht, cnt)
            got = {int(ok[i]): (float(od[i]), int(of[i]), int(oreg[i])) for i in range(k)}
            assert got == _brute_kept(T, order, KT, x, x1, r, back, cap, shaft)
            checked += 1
    assert checked == 1500


@njit(cache=False)
def _box_gap(nb, k, i, V):
    """The largest squared distance of the points V from child i's box of 4-wide node k."""
    worst = 0.0
    for v in range(V.shape[0]):
        worst = max(worst, mk._obb_d2(nb, k, 12 * i, V[v, 0], V[v, 1], V[v, 2]))
    return worst


def test_the_four_wide_hierarchy_covers_every_face_once_inside_its_boxes():
    """The 4-wide nodes the search walks (``wide_nodes``): 1 to 4 children each, every node
    but the root the child of exactly one node after it in depth-first order, the leaves'
    face ranges covering the face records exactly once, and every vertex of every face under
    a child inside that child's box (distance 0 as the search measures it)."""
    meshes = [TriMesh(*make_meshes()["icosphere"], "icosphere", "outside"), mk.thorax_mesh(),
              TriMesh(*make_meshes()["box"], "box", "outside")]
    for m in meshes:
        R, nb = mk.mesh_records(m, mk.KM_TIP)
        nbi = nb.view(np.int32)
        T = R[:, :9].reshape(-1, 3, 3)
        seen = np.zeros(len(R), dtype=np.int64)
        parents = np.zeros(len(nb), dtype=np.int64)

        def faces(k):  # the face records under node k
            out = []
            for i in range(nbi[k, mk.W_N]):
                c = nbi[k, mk.W_REF + i]
                out += faces(c) if c >= 0 else list(range(nbi[k, mk.W_FIRST + i], nbi[k, mk.W_FIRST + i] + nbi[k, mk.W_COUNT + i]))
            return out

        for k in range(len(nb)):
            nch = nbi[k, mk.W_N]
            assert 1 <= nch <= 4
            for i in range(nch):
                c = nbi[k, mk.W_REF + i]
                if c >= 0:
                    assert c > k
                    parents[c] += 1
                    under = faces(c)
                    assert nbi[k, mk.W_COUNT + i] == len(under)
                else:
                    j0, cnt = nbi[k, mk.W_FIRST + i], nbi[k, mk.W_COUNT + i]
                    assert 1 <= cnt <= 4
                    under = list(range(j0, j0 + cnt))
                    seen[j0 : j0 + cnt] += 1
                assert _box_gap(nb, k, i, np.ascontiguousarray(T[under].reshape(-1, 3))) == 0.0
        assert (seen == 1).all()
        assert parents[0] == 0 and (parents[1:] == 1).all()


# -- hygiene --------------------------------------------------------------------------------------------
def test_hygiene_reports_and_refuses(tmp_path):
    V, F = make_meshes()["box"]
    m = TriMesh(V, F, "box", "outside")
    assert m.report.closed and m.report.volume_m3 > 0 and m.report.degenerate_faces == 0
    assert set(np.unique(m.edge_kind)) == {mk.FLAT, mk.CONVEX}
    # a degenerate face is dropped and counted
    F2 = np.vstack([F, [[F[0, 0], F[0, 0], F[0, 1]]]])
    assert TriMesh(V, F2, "box", "outside").report.degenerate_faces == 1
    # inconsistent winding: one face flipped
    F3 = F.copy()
    F3[0] = F3[0, [0, 2, 1]]
    with pytest.raises(ConfigError, match="inconsistent winding"):
        TriMesh(V, F3, "flipped.stl", "outside")
    # non-manifold: a face repeated
    with pytest.raises(ConfigError, match="non-manifold"):
        TriMesh(V, np.vstack([F, F[:1]]), "fin.obj", "outside")
    # open: refused for "outside", allowed "front"
    with pytest.raises(ConfigError, match="open"):
        TriMesh(V, F[2:], "open.stl", "outside")
    assert TriMesh(V, F[2:], "open.stl", "front").report.boundary_edges > 0
    # inward-wound closed mesh: the outside is found from the volume's sign
    m2 = TriMesh(V, F[:, [0, 2, 1]], "inward", "outside")
    np.testing.assert_allclose(m2.N, m.N)
    # a file by name; errors name it
    obj = tmp_path / "flipped.obj"
    obj.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F3))
    with pytest.raises(ConfigError, match="flipped.obj"):
        MeshKeepOut(file=str(obj), arm=1)
    with pytest.raises(ConfigError, match="mesh.file"):
        MeshKeepOut(file=str(tmp_path / "missing.stl"), arm=1)


def test_the_thorax_is_a_closed_cavity_and_the_type_is_registered():
    assert CONSTRAINT_TYPES["mesh"] is MeshKeepOut
    m = mk.thorax_mesh()
    assert m.report.closed and m.side == "inside"
    assert set(np.unique(m.edge_kind)) == {mk.CONCAVE}  # seen from the cavity
    c = build_constraint((("arm", 2), ("d_safe_mm", 3.0), ("file", "thorax"), ("influence_mm", 10.0), ("type", "mesh")), None)
    assert c.d_safe_m == pytest.approx(0.003) and c.labels[0] == "mesh.R2.tip.0"


# -- Jacobians by finite differences --------------------------------------------------------------------
def _frame(ws):
    s2 = ws.robots[1].state(ws.q0[6:])
    side = np.cross(s2.l, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, s2.l)
    up /= np.linalg.norm(up)
    return s2.t.copy(), s2.l.copy(), side, up


def _placed(V, F, origin, e3, e1):
    """The mesh with its local z along e3 (its outward 'up'), local x along e1, at origin."""
    e3 = e3 / np.linalg.norm(e3)
    e1 = e1 - (e1 @ e3) * e3
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(e3, e1)
    R = np.column_stack([e1, e2, e3])
    return V @ R.T + origin, F


def _write_obj(path, V, F):
    path.write_text("".join(f"v {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in V)
                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
    return str(path)


@pytest.fixture(scope="module")
def ws():
    return build_workspace()


@pytest.mark.parametrize("name,part", [("icosphere", "tip"), ("L", "tip"), ("box", "shaft"), ("icosphere", "shaft")])
def test_row_jacobians_by_finite_differences(ws, tmp_path, name, part):
    t2, l2, side, up = _frame(ws)
    V, F = make_meshes()[name]
    rng = np.random.default_rng(3)
    checked = 0
    for trial in range(4):
        q = ws.q0.copy()
        q[6:] += rng.normal(scale=0.03, size=6)
        s = ws.robots[1].state(q[6:])
        # the mesh's feature region a few mm beside the tool
        off = np.array([3.0, 2.0, 0.0]) * MM if name != "icosphere" else np.zeros(3)
        if name == "icosphere":
            origin = s.t + (20 + 3 + trial) * MM * side
        else:
            origin = s.t + 4 * MM * side - s.l * (8 * MM if part == "shaft" else 0.0)
        Vp, Fp = _placed(V, F, origin + off, -side, up)
        path = _write_obj(tmp_path / f"{name}{trial}.obj", Vp, Fp)
        con = MeshKeepOut(file=path, arm=1, part=part, d_safe_m=0.001, influence_m=0.012, max_rows=16,
                          length_m=0.03 if part == "shaft" else None)
        states = [ws.robots[0].state(q[:6]), s]
        k = len(con.labels)
        C, w, v, rate = np.zeros((k, 26)), np.zeros(k), np.zeros(k), np.zeros(k)
        con.fill_rows(states, 0.0, C, w, v, rate)
        J = -(C @ stacked_K(states))
        rows = con.slots(states, 0.0)
        assert any(r is not None for r in rows)
        eps = 1e-7
        for j in range(6, 12):
            qp, qm = q.copy(), q.copy()
            qp[j] += eps
            qm[j] -= eps
            Dp = {r.key: r.D for r in con.candidates([states[0], ws.robots[1].state(qp[6:])], 0.0)}
            Dm = {r.key: r.D for r in con.candidates([states[0], ws.robots[1].state(qm[6:])], 0.0)}
            for i, r in enumerate(rows):
                if r is None or r.key not in Dp or r.key not in Dm:
                    continue
                fd = (Dp[r.key] - Dm[r.key]) / (2 * eps)
                assert J[i, j] == pytest.approx(fd, rel=1e-5, abs=1e-8), (name, part, r.label, j)
                checked += 1
    assert checked > 20


# -- closed loop ---------------------------------------------------------------------------------------
def _run(ws, con, goals, steps):
    """R2's target along the piecewise-linear ``goals`` [(time s, point)], A1 plus ``con``:
    (worst crossing of d_safe in m, the tip's last position, active-row changes, states)."""
    ctrl = make_controller(get_preset("A1"), ws, extra_constraints=[con])
    q = ws.q0.copy()
    s0 = ctrl.states(q)
    hold = [Pose(s.t.copy(), s.r.copy()) for s in s0]
    times = np.array([g[0] for g in goals])
    pts = np.array([g[1] for g in goals])
    worst, toggles, prev = 0.0, 0, None
    mine = set(con.labels)
    for k in range(steps):
        t = k * DT
        goal = np.array([np.interp(t, times, pts[:, i]) for i in range(3)])
        res = ctrl.step(q, t, [hold[0], Pose(goal, hold[1].r)])
        assert res.status == OPTIMAL, (k, res.status, res.message)
        worst = max(worst, con.violation(res.states, t))
        act = frozenset(a for a in res.active if a in mine)
        if prev is not None and act != prev:
            toggles += 1
        prev = act
        q = q + DT * res.q_dot
    st = ctrl.states(q)
    return worst, st[1].t.copy(), toggles, st


@pytest.mark.parametrize("case", ["face", "edge", "crease", "vertex"])
def test_closed_loop_never_crosses_d_safe(ws, tmp_path, case):
    t2, l2, side, up = _frame(ws)
    e2 = np.cross(-side, up)
    # the feature 6 mm ahead of the tip along +side; the target 10 mm into the mesh beyond it
    if case == "face":
        V, F = make_meshes()["box"]
        feature, into = np.array([3.0, 2.0, 0.0]), np.array([0.0, 0.0, -1.0])
    elif case == "edge":
        V, F = voxel_mesh(box_cells(2, 2, 2, -2, -1, -2), 10 * MM)  # an edge along local y at x = z = 0
        feature, into = np.array([0.0, 2.0, 0.0]), np.array([-1.0, 0.0, -1.0]) / np.sqrt(2)
    elif case == "crease":
        V, F = make_meshes()["L"]  # floor z = 0 for x > 0, a wall x = 0 for z > 0
        feature, into = np.array([0.0, 2.0, 0.0]), np.array([-1.0, 0.0, -1.0]) / np.sqrt(2)
    else:
        V, F = voxel_mesh(box_cells(2, 2, 2, -2, -2, -2), 10 * MM)  # a corner at the origin
        feature, into = np.zeros(3), -np.ones(3) / np.sqrt(3)
    R = np.column_stack([up, e2, -side])  # local x, y, z in the world
    if case in ("edge", "crease"):
        approach = R @ -into  # the tip comes along the bisector
    elif case == "vertex":
        approach = R @ -into
    else:
        approach = -side
    origin = t2 + 6 * MM * (-approach) - R @ (feature * MM)
    Vp = (V @ R.T) + origin
    path = _write_obj(tmp_path / f"{case}.obj", Vp, F)
    con = MeshKeepOut(file=path, arm=1, d_safe_m=0.002, influence_m=0.008, eta=20.0, max_rows=8)
    p_feat = origin + R @ (feature * MM)
    goal = p_feat + 10 * MM * (R @ into)
    goals = [(0.0, t2), (1.5, goal), (2.5, goal)]
    if case == "crease":  # then out along the floor: the tip must follow (no sticking)
        out = p_feat + R @ (np.array([8.0, 2.0, 4.0]) * MM - feature * MM)
        goals += [(3.5, out), (4.0, out)]
    worst, tip, _, states = _run(ws, con, goals, int(goals[-1][0] / DT))
    print(f"{case}: worst crossing of d_safe {worst * 1e3:.4f} mm")
    assert worst <= TOL_M, (case, worst)
    if case == "crease":
        assert np.linalg.norm(tip - out) < 0.5 * MM, np.linalg.norm(tip - out)
    else:  # pressed against the mesh: held at d_safe, not short of it
        assert con.nearest(states, 0.0) <= 0.002 + 0.1 * MM


def test_sliding_along_an_edge_row_changes_merged_and_not(ws, tmp_path):
    t2, l2, side, up = _frame(ws)
    e2 = np.cross(-side, up)
    R = np.column_stack([up, e2, -side])
    V, F = voxel_mesh(box_cells(2, 6, 2, -2, -3, -2), 5 * MM)  # a ridge along y at x = z = 0, 6 mesh edges
    into = np.array([-1.0, 0.0, -1.0]) / np.sqrt(2)
    approach = R @ -into
    origin = t2 + 6 * MM * (-approach) - R @ np.array([0.0, -10.0, 0.0]) * MM
    Vp = (V @ R.T) + origin
    path = _write_obj(tmp_path / "ridge.obj", Vp, F)
    a = origin + R @ (np.array([0.0, -10.0, 0.0]) * MM + 3 * MM * into)
    b = origin + R @ (np.array([0.0, 10.0, 0.0]) * MM + 3 * MM * into)
    goals = [(0.0, t2), (1.0, a), (1.2, a), (3.2, b), (3.4, b)]
    out = {}
    for merge in (True, False):
        con = MeshKeepOut(file=path, arm=1, d_safe_m=0.002, influence_m=0.006, eta=20.0, max_rows=12, merge=merge)
        worst, _, toggles, _ = _run(ws, con, goals, 3400)
        out[merge] = (worst, toggles, con.feature_changes)
    print("sliding along an edge (worst crossing m, active-set changes, feature-set changes):", out)
    assert out[True][0] <= TOL_M
    assert out[True][1] <= out[False][1]


def test_a_moving_mesh_is_tracked_with_its_residual_and_lagged_without(ws, tmp_path):
    """The box approaches R2's held tooltip (1 mm/s, plus a 1 mm 0.5 Hz oscillation): with
    the residual the tooltip gives way at d_safe; without it (use_residual=False), it lags."""
    t2, l2, side, up = _frame(ws)
    e2 = np.cross(-side, up)
    R = np.column_stack([up, e2, -side])
    V, F = make_meshes()["box"]
    origin = t2 + 3 * MM * side - R @ np.array([3.0, 2.0, 0.0]) * MM  # the top face 3 mm ahead
    path = _write_obj(tmp_path / "moving.obj", (V @ R.T) + origin, F)
    worst = {}
    for resid in (True, False):
        con = MeshKeepOut(file=path, arm=1, d_safe_m=0.002, influence_m=0.008, eta=20.0, max_rows=8,
                          velocity_m_s=(-0.01 * side).tolist(), amplitude_m=0.001, frequency_hz=0.5,
                          direction=side.tolist(), use_residual=resid)
        worst[resid], _, _, _ = _run(ws, con, [(0.0, t2), (1.5, t2)], 1500)
    print("moving mesh, worst crossing (m) with / without the residual:", worst)
    assert worst[True] <= TOL_M, worst
    assert worst[False] > 2 * worst[True] + 0.05 * MM, worst


def test_a3_anatomy_is_a_preset_with_the_thorax_on_both_tooltips(ws):
    p = get_preset("A3_ANATOMY")
    ctrl = make_controller(p, ws)
    mesh = [c for c in ctrl.constraints if isinstance(c, MeshKeepOut)]
    assert [(c.arm, c.part, c.file) for c in mesh] == [(0, "tip", "thorax"), (1, "tip", "thorax")]
    assert mesh[0].mesh is mk.thorax_mesh(ws)
    # the mesh rows run in the compiled step too (row type mesh_slot): no Python blocks
    assert not getattr(ctrl, "python_blocks", getattr(ctrl, "_py_blocks", None))


def test_the_compiled_step_s_mesh_rows_are_the_reference_s(ws):
    """A3 with the thorax on both tooltips (30 mm influence: rows filled) on the compiled step
    (the rows by the kernel through the row type mesh_slot) and on the reference path (Python
    ``fill_rows``), each with its own constraint objects: the same q_dot over 1500 steps of
    the double loop and the same per-row diagnostics."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from controller_step import double_loop_targets

    def ctrl(backend):
        cons = [MeshKeepOut(file="thorax", arm=a, d_safe_m=0.003, influence_m=0.03, eta=20.0, max_rows=6,
                            workspace=ws) for a in (0, 1)]
        return make_controller(get_preset("A3"), ws, extra_constraints=cons, backend=backend)

    comp, ref = ctrl("compiled"), ctrl("reference")
    assert not getattr(comp, "python_blocks", getattr(comp, "_py_blocks", None))
    targets = double_loop_targets(ws, comp, 1500)
    qa, qb = ws.q0.copy(), ws.q0.copy()
    worst, filled = 0.0, 0
    for k, tg in enumerate(targets):
        ra, rb = comp.step(qa, k * DT, tg), ref.step(qb, k * DT, tg)
        assert ra.status == rb.status == OPTIMAL
        worst = max(worst, float(np.abs(ra.q_dot - rb.q_dot).max()))
        if k % 100 == 0:
            da, db = ra.diagnostics(), rb.diagnostics()
            for label in da:
                if label.startswith("mesh."):
                    np.testing.assert_allclose(da[label][:3], db[label][:3], rtol=0, atol=1e-9, err_msg=label)
                    filled += np.isfinite(da[label].distance_m)
        qa, qb = qa + DT * ra.q_dot, qb + DT * rb.q_dot
    assert filled > 0
    assert worst <= 1e-9, worst


@pytest.mark.slow
def test_a_study_trial_with_a3_anatomy_holds():
    from vfkit.sim.loop import TrialSpec, run_trial
    from vfkit.sim.operators import naive_profiles

    out = run_trial(TrialSpec(preset=get_preset("A3_ANATOMY"), profile=naive_profiles()[0], seed=1,
                              timeout_s=20.0), row_extremes=True)
    meta = out["meta"]
    assert meta["completed"] and meta["qp_failures"] == 0 and meta["nonfinite_outputs"] == 0
    for label, r in meta["rows"].items():
        assert r["min_margin_mm"] >= -0.05, (label, r)


def test_a_tool_deep_on_the_wrong_side_of_a_closed_mesh_is_seen(ws, tmp_path):
    """Further inside a closed mesh than the influence distance (a start off the ports): the
    nearest faces give rows with negative distances, so the tool is pushed out, not ignored."""
    s = ws.robots[1].state(ws.q0[6:])
    V, F = make_meshes()["box"]  # 20 mm cube, top face at z = 0
    path = _write_obj(tmp_path / "deep.obj", V + s.t + np.array([0.0, 0.0, 0.01]), F)  # the tip at its centre
    con = MeshKeepOut(file=path, arm=1, d_safe_m=0.002, influence_m=0.005, max_rows=4)
    states = [ws.robots[0].state(ws.q0[:6]), s]
    rows = con.candidates(states, 0.0)
    assert rows and all(r.D < 0 for r in rows)
    assert max(r.D for r in rows) == pytest.approx(-0.01, abs=1e-9)  # the faces' planes, 10 mm away
    assert con.violation(states, 0.0) >= 0.012 - 1e-9  # (deeper features count deeper: conservative)
    open_con = MeshKeepOut(file=path, arm=1, d_safe_m=0.002, influence_m=0.005, max_rows=4, side="front")
    assert open_con.nearest(states, 0.0) == np.inf  # an open side: only what is near
