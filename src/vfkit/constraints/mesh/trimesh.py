"""The triangle mesh as the keep-out reads it: hygiene at load (``MeshReport``), edge and vertex
kinds, pseudo-normals, plane groups to stated tolerances (docs/anatomy.md), the box hierarchy's
binary tree. SI units."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.errors import ConfigError
from vfkit.quat import Array

#: the keep-out side of a mesh: closed meshes "outside"/"inside", open ones "front"/"back"
SIDES = ("outside", "inside", "front", "back")
PARTS = ("tip", "shaft")
#: edge and vertex kinds (``TriMesh.edge_kind`` / ``vertex_kind``)
FLAT, CONVEX, CONCAVE, BOUNDARY, SADDLE = 0, 1, 2, 3, 4
#: closest-feature regions of a triangle (a, b, c its vertices): ``query_point``'s codes
R_FACE, R_VA, R_VB, R_VC, R_EAB, R_EBC, R_ECA = 0, 1, 2, 3, 4, 5, 6
#: an inert row's bound (w) and excess (v): always satisfied, never relaxed
INERT_W = 1.0
INERT_V = -1.0
_LEAF = 4
#: the coplanarity tolerances (``TriMesh._tolerances``, docs/anatomy.md): faces are one plane
#: when their normals differ by at most this angle (rad) ...
FLAT_ANGLE_RAD = 1e-3
#: ... and each one's vertices lie within this fraction of the mesh's largest coordinate
#: magnitude (but at least ``FLAT_OFFSET_MIN_M``) of the other's plane
FLAT_OFFSET_REL = 2e-6
FLAT_OFFSET_MIN_M = 1e-9


# -- the mesh and its hygiene --------------------------------------------------------------------
@dataclass(frozen=True)
class MeshReport:
    """What the load found: faces dropped as degenerate, edges shared by more than two faces,
    edges whose two faces wind the same way, edges on an open boundary; closed or not, and
    the signed volume (m^3, of the mesh as loaded)."""

    name: str
    faces: int
    degenerate_faces: int
    non_manifold_edges: int
    inconsistent_winding: int
    boundary_edges: int
    closed: bool
    volume_m3: float

    def line(self) -> str:
        return (
            f"{self.name}: {self.faces} faces; degenerate faces {self.degenerate_faces} (dropped), "
            f"non-manifold edges {self.non_manifold_edges}, "
            f"inconsistent winding {self.inconsistent_winding}, "
            f"open boundary edges {self.boundary_edges}; {'closed' if self.closed else 'open'}"
        )


class TriMesh:
    """A checked triangle mesh, oriented so every face normal points to the free side, with
    its edges (kinds: flat, convex, concave, boundary), vertex kinds, plane groups (faces of
    one plane across flat edges) and a box hierarchy for the query. SI units."""

    def __init__(self, V: Array, F: np.ndarray, name: str, side: str) -> None:
        if side not in SIDES:
            raise ConfigError("mesh.side", side, f"one of {list(SIDES)}")
        V = np.ascontiguousarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        V, F = _weld(V, F)
        a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        cr = np.cross(b - a, c - a)
        area2 = np.sqrt((cr * cr).sum(axis=1))
        scale = float(max(np.ptp(V, axis=0).max(), 1e-12)) if len(V) else 1.0
        same = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
        bad = (area2 <= 1e-14 * scale * scale) | same
        n_degenerate = int(bad.sum())
        F = F[~bad]
        if len(F) == 0:
            raise ConfigError("mesh.file", name, f"a mesh with faces of nonzero area: all {n_degenerate} "
                              "faces are degenerate")
        # edges: each directed half-edge (i -> j) of each face
        he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        key = np.sort(he, axis=1)
        edges, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        inv = inv.reshape(-1)
        nf = len(F)
        face_edges = inv.reshape(3, nf).T.copy()  # columns: ab, bc, ca
        non_manifold = int((counts > 2).sum())
        boundary = int((counts == 1).sum())
        # winding: the two faces of a manifold edge traverse it in opposite directions
        forward = he[:, 0] < he[:, 1]
        fw = np.zeros(len(edges), dtype=np.int64)
        np.add.at(fw, inv, forward.astype(np.int64))
        two = counts == 2
        inconsistent = int((two & (fw != 1)).sum())
        a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        volume = float((a * np.cross(b, c)).sum() / 6.0)
        closed = boundary == 0 and non_manifold == 0
        self.report = MeshReport(
            name, nf, n_degenerate, non_manifold, inconsistent, boundary, closed, volume
        )
        if non_manifold or inconsistent:
            raise ConfigError(
                "mesh.file", name, f"a mesh with an outside for keep-out: {non_manifold} non-manifold edges, "
                f"{inconsistent} edges with inconsistent winding ({self.report.line()})",
            )
        flip = False
        if side in ("outside", "inside"):
            if not closed:
                raise ConfigError(
                    "mesh.side", side, f'"front" or "back": {name} is open ({boundary} boundary edges), '
                    "it has no outside or inside",
                )
            if abs(volume) <= 1e-18:
                raise ConfigError("mesh.side", side,
                                  f'"front" or "back": {name} is closed but encloses no volume')
            flip = (volume < 0.0) if side == "outside" else (volume > 0.0)
        elif side == "back":
            flip = True
        if flip:
            F = F[:, [0, 2, 1]].copy()
            face_edges = face_edges[:, [2, 1, 0]].copy()  # ab, bc, ca of (a, c, b): ac, cb, ba
        self.name, self.side = name, side
        self.V = V
        self.F = np.ascontiguousarray(F)
        a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        cr = np.cross(b - a, c - a)
        N = cr / np.sqrt((cr * cr).sum(axis=1))[:, None]
        self.N = np.ascontiguousarray(N)
        self.d = (N * a).sum(axis=1)
        self.edges = edges
        self.face_edges = np.ascontiguousarray(face_edges)
        self.edge_kind, self.vertex_kind = self._kinds(len(V))
        self.edge_normal, self.vertex_normal = self._pseudonormals()
        self.plane_group = self._plane_groups()
        self.bvh = _build_bvh(self.V, self.F)

    @property
    def n_faces(self) -> int:
        return int(len(self.F))

    def _edge_faces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per edge with two faces: (edge, face 1, its half-edge slot, face 2, its slot)."""
        nf = len(self.F)
        e_flat = self.face_edges.T.ravel()  # half-edge h = slot * nf + face
        order = np.argsort(e_flat, kind="stable")
        counts = np.bincount(e_flat, minlength=len(self.edges))
        start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        two = np.flatnonzero(counts == 2)
        h1, h2 = order[start[two]], order[start[two] + 1]
        return two, h1 % nf, h1 // nf, np.stack([h2 % nf, h2 // nf])

    def _tolerances(self) -> tuple[float, float]:
        """(offset m, cos of the angle): two faces are one plane when each one's vertices lie
        within ``FLAT_OFFSET_REL`` of the largest coordinate (at least ``FLAT_OFFSET_MIN_M``)
        of the other's plane and their normals within ``FLAT_ANGLE_RAD``: float32 rounding
        (an STL) moves a vertex by 6e-8 of its coordinate, far less."""
        big = float(np.abs(self.V).max()) if len(self.V) else 0.0
        return max(FLAT_OFFSET_MIN_M, FLAT_OFFSET_REL * big), math.cos(FLAT_ANGLE_RAD)

    def _kinds(self, nv: int) -> tuple[np.ndarray, np.ndarray]:
        """Edge kinds (flat: its faces one plane to the tolerances, ``_tolerances``; convex:
        face 2's third vertex behind face 1's plane; concave: in front; boundary: one face).
        Vertex kinds follow from their edges' (``vertex_kinds``)."""
        F, N, V = self.F, self.N, self.V
        tol, cmin = self._tolerances()
        kind = np.full(len(self.edges), BOUNDARY, dtype=np.int64)
        two, f1, k1, (f2, k2) = self._edge_faces()
        w2 = F[f2, (k2 + 2) % 3]
        w1 = F[f1, (k1 + 2) % 3]
        a = F[f1, k1]
        side = ((V[w2] - V[a]) * N[f1]).sum(axis=1)
        side1 = ((V[w1] - V[a]) * N[f2]).sum(axis=1)
        cosang = (N[f1] * N[f2]).sum(axis=1)
        flat = (cosang >= cmin) & (np.abs(side) <= tol) & (np.abs(side1) <= tol)
        kind[two] = np.where(flat, FLAT, np.where(side < 0.0, CONVEX, CONCAVE))
        return kind, self.vertex_kinds(kind, nv)

    def vertex_kinds(self, kind: np.ndarray, nv: int) -> np.ndarray:
        """Vertex kinds from their edges': flat (all flat), convex, boundary, concave, or
        saddle (concave and convex or boundary edges meet)."""
        seen = np.zeros((nv, 5), dtype=bool)
        seen[self.edges[:, 0], kind] = True
        seen[self.edges[:, 1], kind] = True
        convexish = seen[:, CONVEX] | seen[:, BOUNDARY]
        vk = np.full(nv, FLAT, dtype=np.int64)
        vk[seen[:, CONVEX]] = CONVEX
        vk[seen[:, BOUNDARY]] = BOUNDARY
        vk[seen[:, CONCAVE]] = CONCAVE
        vk[seen[:, CONCAVE] & convexish] = SADDLE
        return vk

    def _pseudonormals(self) -> tuple[Array, Array]:
        """The edges' normals (the sum of their faces') and the vertices' angle-weighted
        normals (Baerentzen & Aanaes 2005): the sign of <x - c, normal> at a closest point c on
        that feature tells the outside from the inside."""
        F, N, V = self.F, self.N, self.V
        en = np.zeros((len(self.edges), 3))
        vn = np.zeros((len(V), 3))
        for k in range(3):
            np.add.at(en, self.face_edges[:, k], N)
            a, b, c = V[F[:, k]], V[F[:, (k + 1) % 3]], V[F[:, (k + 2) % 3]]
            u, w = b - a, c - a
            cosang = (u * w).sum(1) / np.sqrt((u * u).sum(1) * (w * w).sum(1))
            ang = np.array([math.acos(x) for x in np.clip(cosang, -1.0, 1.0).tolist()])
            np.add.at(vn, F[:, k], ang[:, None] * N)
        en /= np.maximum(np.sqrt((en * en).sum(1)), 1e-300)[:, None]
        vn /= np.maximum(np.sqrt((vn * vn).sum(1)), 1e-300)[:, None]
        return np.ascontiguousarray(en), np.ascontiguousarray(vn)

    def _plane_groups(self) -> np.ndarray:
        """The faces' groups across flat edges, each one plane: a connected component whose
        faces all lie within the tolerances (``_tolerances``) of its lowest face's plane is
        one group; another is split, grown from its lowest unassigned face across flat edges
        to faces within the tolerances of that face's plane. Flat edges between groups become
        convex or concave (their side), and the vertex kinds follow. One plane row per group,
        named by its lowest face (whose plane the row is)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        nf = len(self.F)
        two, f1, _, (f2, _) = self._edge_faces()
        flat = self.edge_kind[two] == FLAT
        g = coo_matrix((np.ones(int(flat.sum())), (f1[flat], f2[flat])), shape=(nf, nf))
        _, labels = connected_components(g, directed=False)
        lowest = np.full(labels.max() + 1, nf, dtype=np.int64)
        np.minimum.at(lowest, labels, np.arange(nf))
        group = lowest[labels]
        bad = ~self._in_plane(group, *self._group_planes(group))
        if bad.any():
            group = self._split_groups(group, np.unique(group[bad]), f1[flat], f2[flat])
        self.group_normal, self.group_offset = self._group_planes(group)
        # flat edges between two groups are creases after all
        across = flat & (group[f1] != group[f2])
        if across.any():
            e = two[across]
            F, N, V = self.F, self.N, self.V
            _, _, k1, (ff2, k2) = self._edge_faces()
            w2 = F[ff2[across], (k2[across] + 2) % 3]
            side = ((V[w2] - V[F[f1[across], k1[across]]]) * N[f1[across]]).sum(axis=1)
            self.edge_kind[e] = np.where(side < 0.0, CONVEX, CONCAVE)
            self.vertex_kind = self.vertex_kinds(self.edge_kind, len(V))
        return group

    def _group_planes(self, group: np.ndarray) -> tuple[Array, Array]:
        """Per face index g, the plane of the group named g (faces x 3 unit normals, faces
        offsets; a face's own plane where it names no group): the area-weighted mean normal of
        the group's faces and their mean offset along it (area-weighted centroids), so the
        float32 rounding of one face does not tilt a large group's plane. A one-face group's
        plane is its face's, exactly."""
        F, V = self.F, self.V
        cr = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        area = np.sqrt((cr * cr).sum(axis=1))
        n = np.zeros_like(self.N)
        np.add.at(n, group, cr)
        count = np.bincount(group, minlength=len(F))
        n /= np.maximum(np.sqrt((n * n).sum(axis=1)), 1e-300)[:, None]
        cen = V[F].mean(axis=1)
        off = np.zeros(len(F))
        np.add.at(off, group, area * (cen * n[group]).sum(axis=1))
        wsum = np.zeros(len(F))
        np.add.at(wsum, group, area)
        off /= np.maximum(wsum, 1e-300)
        single = count <= 1
        n[single], off[single] = self.N[single], self.d[single]
        return np.ascontiguousarray(n), off

    def _in_plane(self, group: np.ndarray, gn: Array, gd: Array) -> np.ndarray:
        """Per face: its vertices within the offset tolerance of its group's plane (gn, gd:
        ``_group_planes``) and its normal within the angle tolerance of the group's."""
        tol, cmin = self._tolerances()
        n, d = gn[group], gd[group]
        P = self.V[self.F]  # (faces, 3 vertices, xyz): each vertex . n in a fixed order
        vn = P[:, :, 0] * n[:, None, 0] + P[:, :, 1] * n[:, None, 1] + P[:, :, 2] * n[:, None, 2]
        off = np.abs(vn - d[:, None]).max(axis=1)
        return (off <= tol) & ((self.N * n).sum(axis=1) >= cmin)

    def _split_groups(self, group: np.ndarray, comps: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The components ``comps`` (by their lowest face) that are not one plane, split by
        growing groups from their lowest unassigned face (``_plane_groups``)."""
        tol, cmin = self._tolerances()
        nbr: dict[int, list[int]] = {}
        sel = np.isin(group[a], comps)
        for i, j in zip(a[sel].tolist(), b[sel].tolist()):
            nbr.setdefault(i, []).append(j)
            nbr.setdefault(j, []).append(i)
        out = group.copy()
        todo = set(np.flatnonzero(np.isin(group, comps)).tolist())
        while todo:
            seed = min(todo)
            n, d = self.N[seed], self.d[seed]
            todo.discard(seed)
            out[seed] = seed
            stack = [seed]
            while stack:
                f = stack.pop()
                for h in nbr.get(f, ()):
                    if h not in todo:
                        continue
                    off = np.abs(fla.matvec(self.V[self.F[h]], n) - d).max()
                    if off <= tol and fla.dot(self.N[h], n) >= cmin:
                        todo.discard(h)
                        out[h] = seed
                        stack.append(h)
        return out

    def feature_name(self, f: int, region: int) -> str:
        """'face 12', 'edge 3-7' or 'vertex 5' (0-based indices of the welded mesh)."""
        if region == R_FACE:
            return f"face {f}"
        if region <= R_VC:
            return f"vertex {int(self.F[f, region - 1])}"
        a, b = self.edges[self.face_edges[f, region - R_EAB]]
        return f"edge {int(a)}-{int(b)}"


def _weld(V: Array, F: np.ndarray) -> tuple[Array, np.ndarray]:
    """Vertices with equal coordinates merged (an STL repeats them per facet)."""
    if len(V) == 0:
        return V, F
    uniq, inv = np.unique(V, axis=0, return_inverse=True)
    return np.ascontiguousarray(uniq), inv.reshape(-1)[F]


def _build_bvh(V: Array, F: np.ndarray) -> tuple[Array, Array, np.ndarray, np.ndarray, np.ndarray]:
    """Boxes over the faces, split at the median of the longest axis, leaves of <= 4 faces:
    (lo, hi (nodes x 3), child (nodes x 2, -1 for a leaf), range (nodes x 2: first, count)
    into ``order``) with ``order`` the faces in leaf order (the last array)."""
    tri = V[F]
    tlo, thi = tri.min(axis=1), tri.max(axis=1)
    cen = tri.mean(axis=1)
    lo_l: list[Any] = []
    hi_l: list[Any] = []
    child: list[list[int]] = []
    rng: list[list[int]] = []
    order = np.arange(len(F))

    def build(first: int, count: int) -> int:
        idx = order[first : first + count]
        node = len(lo_l)
        lo_l.append(tlo[idx].min(axis=0))
        hi_l.append(thi[idx].max(axis=0))
        child.append([-1, -1])
        rng.append([first, count])
        if count <= _LEAF:
            return node
        c = cen[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        srt = idx[np.argsort(c[:, axis], kind="stable")]
        order[first : first + count] = srt
        half = count // 2
        left = build(first, half)
        right = build(first + half, count - half)
        child[node] = [left, right]
        return node

    import sys

    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 10000))
    try:
        build(0, len(F))
    finally:
        sys.setrecursionlimit(old)
    return (
        np.ascontiguousarray(np.array(lo_l)), np.ascontiguousarray(np.array(hi_l)),
        np.array(child, dtype=np.int64), np.array(rng, dtype=np.int64), order.copy(),
    )
