"""Anatomy as a constraint: keep an arm's tooltip, or its shaft, out of a triangle mesh.

``MeshKeepOut`` (type ``mesh``, docs/anatomy.md) has a fixed number of rows (``max_rows``),
so the QP keeps its size and the compiled step's buffers do not change. In the compiled
step its rows are kernel rows of the row type ``mesh_slot`` (``kernel_rows``: the kernel
calls it by address; slot 0 runs the step from the constraint's buffers, whose address is
the rows' flag); the reference path calls the same numba code through ``fill_rows``. Each
step:

1. the proximity query: a bounding-volume hierarchy (oriented boxes over the faces, each
   thin along its patch's normal where it can be, ``_obb_nodes``; built once at load as a
   binary tree and walked 4-wide, ``wide_nodes``: a node one 256-byte record with its
   children's boxes; faces in leaf order, a face one record with everything the query and the
   rows read, ``face_records``) is searched nearest box first by one numba call that keeps,
   per row key (step 2), the face nearest the tooltip (or the shaft segment) whose closest
   point lies within ``influence_m``, with that closest point, the closest feature (the
   face's interior, one of its edges or vertices) and the distance, all in float64
   (``query_point_w``, ``query_segment_w``); the nearest ``max(16, 4 max_rows)`` keys are
   kept (a hash table finds them) and the search is pruned by the farthest kept (ties broken
   by face and key: the result does not depend on the search's order); a queued box's node
   or faces are prefetched;
2. rows, one per distinct closest feature (Li, Ishii & Taylor, T-RO 2007; sawConstraintController
   ``mtsVFMesh``; the table in docs/anatomy.md): a face whose closest point is inside it
   gives the row of its plane (faces of one plane, across flat edges, share it, keyed by the
   plane); on a flat edge or vertex, the distance to it under the same key; on a convex,
   boundary or saddle edge or vertex, the merged row of that feature, the plane through the
   closest point c normal to x - c (every face meeting there gives that same row, once); on a
   concave one, for a tooltip, the face's own plane, which near a concave crease is the exact
   boundary (the free space is the intersection of the faces' half-spaces there). A shaft's
   closest point moves along the segment, so its rows are all distances (a plane's value at
   that point is no distance). Inside or outside comes from the angle-weighted pseudo-normal
   at the nearest face's closest point. The rows come in the order (distance, key);
3. the rows nearest the mesh fill the slots (``max_rows``, the nearest kept); a feature keeps
   its slot from step to step while it stays in the set; unused slots are inert (zero
   coefficients, a large positive bound).

Each row is a VFI restricted zone on the signed distance D = <x - c, n> of the tool point x
(the tooltip, or the closest shaft point x = t - u l with u held: the envelope theorem) from
the row's plane: -n^T (J_t - u J_l) q_dot <= eta (D - D_safe) + zeta, D_safe = d_safe +
radius + margin. A mesh that moves rigidly by o(t) (``Motion``) is queried in its own frame
(x - o(t)) and gives zeta = -<n, o_dot>: the mesh is tracked, not lagged.

The mesh's free side: a closed mesh keeps the tool ``"outside"`` (an organ) or ``"inside"`` (a
cavity, e.g. the thorax); an open one (a surface patch) on its ``"front"`` (the side its
counter-clockwise winding faces) or ``"back"``. Hygiene at load (``MeshReport``):
degenerate faces are dropped, non-manifold edges and inconsistent winding refuse the mesh
(it has no outside), open boundaries refuse ``"outside"``/``"inside"``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from llvmlite import ir
from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from vfkit.constraints.base import RowConstraint, RowReport, register_constraint
from vfkit.constraints.pairs import Motion, arm_index, finite_value
from vfkit.errors import ConfigError
from vfkit.geometry import G_L, G_T, closest_parameters, motion
from vfkit.layout import K_ROWS
from vfkit.quat import Array
from vfkit.robots import RobotState
from vfkit.rowtypes.base import Param, offsets, register_row_type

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
            raise ConfigError(f"{name}: mesh.side", side, f"one of {list(SIDES)}")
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
            raise ConfigError(name, "mesh", f"faces with area: all {n_degenerate} faces are degenerate")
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
                name, "mesh", f"a mesh with an outside for keep-out: {non_manifold} non-manifold edges, "
                f"{inconsistent} edges with inconsistent winding ({self.report.line()})",
            )
        flip = False
        if side in ("outside", "inside"):
            if not closed:
                raise ConfigError(
                    name, side, f'"front" or "back": the mesh is open ({boundary} boundary edges), '
                    "it has no outside or inside",
                )
            if abs(volume) <= 1e-18:
                raise ConfigError(name, side, '"front" or "back": the closed mesh encloses no volume')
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
        off = np.abs(np.einsum("fkj,fj->fk", self.V[self.F], n) - d[:, None]).max(axis=1)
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
                    off = np.abs(self.V[self.F[h]] @ n - d).max()
                    if off <= tol and float(self.N[h] @ n) >= cmin:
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
            zx, zy, zz = sx / nrm, sy / nrm, sz / nrm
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


@intrinsic
def _prefetch(typingctx, addr):  # type: ignore[no-untyped-def]
    """A hint to the CPU to load the cache line at address ``addr`` (llvm.prefetch: read,
    keep): the search asks for a box's children and faces when it queues the box, so the
    loads of the boxes it will open overlap instead of waiting one after another."""
    sig = types.void(types.int64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]), "llvm.prefetch.p0"
        )
        builder.call(fn, [builder.inttoptr(args[0], i8p), ir.Constant(i32, 0), ir.Constant(i32, 3),
                          ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True, inline="always")
def _prefetch_range(start, end):  # type: ignore[no-untyped-def]
    """Prefetch the cache lines of the bytes [start, end)."""
    a = start
    while a < end:
        _prefetch(a)
        a += 64
    _prefetch(end - 1)


@njit(cache=True, inline="always")
def _prefetch_ref(ref, nbase, rbase):  # type: ignore[no-untyped-def]
    """A child is queued (``ref``: a node, >= 0, or a leaf, ``_leaf_ref``): prefetch what opening
    it reads (the node's record, or the leaf's faces' records)."""
    if ref >= 0:
        a = nbase + ref * (4 * W_WORDS)
        _prefetch(a)
        _prefetch(a + 64)
        _prefetch(a + 128)
        _prefetch(a + 192)
    else:
        j0 = (-ref - 1) >> 3
        _prefetch_range(rbase + FACE_B * j0, rbase + FACE_B * (j0 + ((-ref - 1) & 7)))


@njit(cache=True, inline="always")
def _leaf_ref(nbi, k, i):  # type: ignore[no-untyped-def]
    """Child i of node k as a heap entry: its node (>= 0), or its leaf's faces as
    -(first * 8 + count) - 1 (a leaf has at most 4 faces)."""
    c = nbi[k, W_REF + i]
    if c >= 0:
        return np.int64(c)
    return -(np.int64(nbi[k, W_FIRST + i]) * 8 + nbi[k, W_COUNT + i]) - 1


@njit(cache=True, inline="always")
def _heap_push(hk, hn, size, key, node):  # type: ignore[no-untyped-def]
    """Push (key, node) on the min-heap hk/hn of ``size`` entries; returns the new size."""
    i = size
    while i > 0:
        par = (i - 1) >> 1
        if hk[par] <= key:
            break
        hk[i], hn[i] = hk[par], hn[par]
        i = par
    hk[i], hn[i] = key, node
    return size + 1


@njit(cache=True, inline="always")
def _heap_pop(hk, hn, size):  # type: ignore[no-untyped-def]
    """Remove the smallest entry of the min-heap (read hk[0], hn[0] before); the new size."""
    size -= 1
    key, node = hk[size], hn[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and hk[c + 1] < hk[c]:
            c += 1
        if hk[c] >= key:
            break
        hk[i], hn[i] = hk[c], hn[c]
        i = c
    hk[i], hn[i] = key, node
    return size


@njit(cache=True, inline="always")
def _farthest(out_d, out_key, n):  # type: ignore[no-untyped-def]
    """The kept entry last in the order (distance, key)."""
    j = 0
    for i in range(1, n):
        if out_d[i] > out_d[j] or (out_d[i] == out_d[j] and out_key[i] > out_key[j]):
            j = i
    return j


#: a row's key: KIND * KEY_BASE + index (a plane group, an edge, a vertex or, unmerged, a face)
KEY_BASE = 1 << 40
K_PLANE, K_EDGE, K_VERTEX, K_FACE = 0, 1, 2, 3
#: the query's keying (``kmode``): one entry per face, per merged tooltip feature, per merged shaft feature
KM_FACE, KM_TIP, KM_SHAFT = 0, 1, 2


def feature_keys(m: TriMesh, kmode: int) -> np.ndarray:
    """Per face, the row key of each closest-feature region (R_FACE, R_VA .. R_ECA: faces x 7)
    under ``kmode`` (the merging rule of ``mesh_rows``: KM_FACE one key per face, KM_TIP and
    KM_SHAFT per feature: the interior, a flat edge or a flat vertex is the face's plane group;
    any other edge or vertex is itself, whatever its kind)."""
    nf = m.n_faces
    if kmode == KM_FACE:
        return np.repeat((K_FACE * KEY_BASE + np.arange(nf, dtype=np.int64))[:, None], 7, axis=1)
    plane = K_PLANE * KEY_BASE + m.plane_group.astype(np.int64)
    out = np.empty((nf, 7), dtype=np.int64)
    out[:, R_FACE] = plane
    for k in range(3):
        vtx = m.F[:, k]
        out[:, R_VA + k] = np.where(m.vertex_kind[vtx] == FLAT, plane, K_VERTEX * KEY_BASE + vtx)
        e = m.face_edges[:, k]
        out[:, R_EAB + k] = np.where(m.edge_kind[e] == FLAT, plane, K_EDGE * KEY_BASE + e)
    return out


#: a face as the query and the rows read it: one record of ``FACE_W`` float64 words in leaf
#: order (``face_records``): its vertices a, b, c (words 0-8), unit normal (9-11) and plane
#: offset d (12, <x, n> - d is the signed distance), then as int32 (columns of the int32
#: view) its seven region keys (``RI_KEY``..+6, packed: kind << ``PK_SHIFT`` | index, in the
#: order of the row keys), the face's index (``RI_FACE``), a mask (``RI_FLAGS``, bit r:
#: region r's tooltip row is the face's plane: the interior, a concave edge or vertex) and
#: its plane group (``RI_GROUP``). Everything the query and the rows read of a face is in one
#: contiguous record, and the faces of a box are contiguous: no face-ordered lookups.
FACE_W = 18
FACE_B = 8 * FACE_W
RI_KEY, RI_FACE, RI_FLAGS, RI_GROUP = 26, 33, 34, 35
PK_SHIFT = 29
PK_MASK = (1 << PK_SHIFT) - 1


def face_records(T: Array, order: np.ndarray, KT: np.ndarray, d: Array, flags: np.ndarray,
                 group: np.ndarray) -> Array:
    """The faces' records (``FACE_W``) in leaf order from T (faces x 12 in leaf order:
    ``pack_bvh``), order (T's row j is face order[j]), KT (the row keys in leaf order,
    ``feature_keys``), and per face in the mesh's order its plane offset d, region mask and
    plane group."""
    nf = len(T)
    KT = np.asarray(KT, dtype=np.int64)
    kind, idx = np.divmod(KT, KEY_BASE)
    if nf and (idx.max() > PK_MASK or kind.max() > 3 or kind.min() < 0 or idx.min() < 0):
        raise ConfigError("mesh", f"{nf} faces", f"fewer than {PK_MASK + 1} faces, edges and vertices")
    R = np.zeros((nf, FACE_W))
    R[:, :12] = T[:, :12]
    R[:, 12] = np.asarray(d)[order]
    RI = R.view(np.int32)
    RI[:, RI_KEY : RI_KEY + 7] = (kind << PK_SHIFT) | idx
    RI[:, RI_FACE] = order
    RI[:, RI_FLAGS] = np.asarray(flags)[order]
    RI[:, RI_GROUP] = np.asarray(group)[order]
    return np.ascontiguousarray(R)


def plane_flags(m: TriMesh) -> np.ndarray:
    """Per face the ``RI_FLAGS`` mask: bit R_FACE (the interior's tooltip row is the face's
    plane). An edge's or vertex's row is its distance whatever its kind: a plane row where the
    closest point is not inside the face could wall the tool off free space beyond it."""
    return np.ones(m.n_faces, dtype=np.int64)


def mesh_records(m: TriMesh, kmode: int) -> tuple[Array, np.ndarray]:
    """The mesh's face records under ``kmode`` and its 4-wide nodes: (R, nb)."""
    T, ob, order = pack_bvh(m.V, m.F, m.N, m.bvh)
    R = face_records(T, order, feature_keys(m, kmode)[order], m.d, plane_flags(m), m.plane_group)
    return R, wide_nodes(ob, m.bvh[2], m.bvh[3])


@njit(cache=True, inline="always")
def _unpack_key(pk):  # type: ignore[no-untyped-def]
    """A packed key (``face_records``) as the row key (KIND * KEY_BASE + index)."""
    return (pk >> PK_SHIFT) * KEY_BASE + (pk & PK_MASK)


@njit(cache=True, inline="always")
def _hash(key, mask):  # type: ignore[no-untyped-def]
    """A packed key's home in the hash table of the kept keys (``_keep``)."""
    return ((key * 2654435761) >> 16) & mask


@njit(cache=True)
def hash_size(cap):  # type: ignore[no-untyped-def]
    """The kept keys' hash table's size: a power of two, at least 4 cap (at most a quarter full)."""
    h = 4
    while h < 4 * cap:
        h *= 2
    return h


@njit(cache=True, inline="always")
def _ht_delete(ht, mask, out_key, key):  # type: ignore[no-untyped-def]
    """Remove ``key`` (kept) from the hash table (linear probing, backward-shift deletion)."""
    p = _hash(key, mask)
    while out_key[ht[p] - 1] != key:
        p = (p + 1) & mask
    ht[p] = 0
    q = p
    while True:
        q = (q + 1) & mask
        if ht[q] == 0:
            return
        home = _hash(out_key[ht[q] - 1], mask)
        stay = (p < home <= q) if p <= q else (home > p or home <= q)  # its home cyclically in (p, q]
        if not stay:
            ht[p] = ht[q]
            ht[q] = 0
            p = q


@njit(cache=True, inline="always")
def _keep(key, dd, f, n, cap, far, out_key, out_d, out_f, ht):  # type: ignore[no-untyped-def]
    """Where face f at squared distance dd with ``key`` goes among the n kept (one per key,
    the first in the order (distance, face); when full, the first cap keys in the order
    (distance, key)): its slot, or -1 (not before what it would replace), and the new n.
    The orders are total, so what is kept does not depend on the order faces come in. The
    kept keys are found through ``ht`` (slot + 1 per key, 0 empty; linear probing), which
    this keeps up to date (the caller writes the key into the slot)."""
    mask = ht.shape[0] - 1
    p = _hash(key, mask)
    while ht[p] != 0:
        i = ht[p] - 1
        if out_key[i] == key:
            return (i if (dd < out_d[i] or (dd == out_d[i] and f < out_f[i])) else -1), n
        p = (p + 1) & mask
    if n < cap:
        ht[p] = n + 1
        return n, n + 1
    if dd < out_d[far] or (dd == out_d[far] and key < out_key[far]):
        _ht_delete(ht, mask, out_key, out_key[far])
        p = _hash(key, mask)
        while ht[p] != 0:
            p = (p + 1) & mask
        ht[p] = far + 1
        return far, n
    return -1, n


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


def pack_bvh(
    V: Array, F: np.ndarray, N: Array, bvh: tuple[Any, ...]
) -> tuple[Array, np.ndarray, np.ndarray]:
    """The query's layout of a mesh and its boxes: T (faces x 12, in leaf order: a, b, c, n),
    the nodes (boxes x ``NODE_W`` float32, ``node_records``) and ``order`` (T's row j is face
    order[j])."""
    lo, hi, child, rng, order = bvh
    T = np.ascontiguousarray(np.concatenate([V[F[order, 0]], V[F[order, 1]], V[F[order, 2]], N[order]],
                                            axis=1))
    return T, node_records(T, child, rng), np.ascontiguousarray(order, dtype=np.int64)


def _face_key_records(V: Array, F: np.ndarray, N: Array, bvh: tuple[Any, ...]) -> tuple[Array, Array]:
    """The face and box records of a mesh with one key per face (K_FACE: no merging)."""
    T, ob, order = pack_bvh(V, F, N, bvh)
    nf = len(F)
    KT = np.repeat((K_FACE * KEY_BASE + order)[:, None], 7, axis=1)
    d = (N * V[F[:, 0]]).sum(axis=1)
    R = face_records(T, order, KT, d, np.ones(nf, dtype=np.int64), np.arange(nf))
    return R, wide_nodes(ob, bvh[2], bvh[3])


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


@njit(cache=True, inline="always")
def _nearest(cd, ck, k):  # type: ignore[no-untyped-def]
    """The first of k candidates in the order (distance, key)."""
    i0 = 0
    for i in range(1, k):
        if cd[i] < cd[i0] or (cd[i] == cd[i0] and ck[i] < ck[i0]):
            i0 = i
    return i0


@njit(cache=True)
def mesh_rows(F, N, d, face_edges, en, vn, R, RI, ob, ni,  # type: ignore[no-untyped-def]
              x, lvec, L, shaft, r, back, merge, closed, cf, creg, cq, cs, cd, cj, perm,
              out_key, out_D, out_n, out_u, out_f, out_reg, ck, hk, hn, ht, cnt, bp, p1, cache):
    """The query and the rows of one step: every face within ``r`` of the point x (or of the
    segment x, x - L l with ``shaft``), one row per distinct key (the query's keys, one
    candidate each): the plane of the face's plane group when its closest point is inside it
    or (for a tooltip) on a concave edge or vertex, else the plane through the closest point
    c normal to x - c (the merged row of a convex, boundary, saddle or flat feature, keyed by
    the feature or, flat, by the plane); with ``merge`` False one row per face. The rows are
    in the order (distance of the face, key). Out: key, signed distance D, unit normal n, shaft parameter u
    (m back from the tip), the face and region that gave the row. Work: ck, cj (the
    candidates' keys and records), perm (cap ints), hk, hn (a heap, one entry per box), ht
    (``hash_size(cap)`` ints), cnt (2 counters), bp
    (17 floats), p1 (3), cache (8: where a closed mesh was last seen far, ``mesh_core``
    clears it). Returns the number of rows."""
    for i in range(3):
        p1[i] = x[i] - L * lvec[i]
    if closed and cache[0] != 0.0:
        # the last step found nothing within r and the tool on the free side, its nearest face
        # cache[7] away: a tool moved by less than cache[7] - r still has nothing within r and
        # has not crossed the mesh (the triangle inequality), so nothing changed
        moved = 0.0
        for i in range(3):
            moved += (x[i] - cache[1 + i]) ** 2
        moved = math.sqrt(moved)
        if shaft:
            m1 = 0.0
            for i in range(3):
                m1 += (p1[i] - cache[4 + i]) ** 2
            moved = max(moved, math.sqrt(m1))
        if moved < cache[7] - r:
            return 0
    cache[0] = 0.0
    if shaft:
        k = query_segment_w(R, RI, ob, ni, x, p1, r, back, cf, creg, cq, cs, cd, ck, cj, hk, hn, ht, cnt, bp)
    else:
        k = query_point_w(R, RI, ob, ni, x[0], x[1], x[2], r, back, cf, creg, cq, cd, ck, cj, hk, hn, ht, cnt)
    if k == 0 and closed:
        # nothing near: the tool may be deep on the wrong side of a closed mesh (a start off
        # the ports); the nearest faces at any distance tell, and if it is, all are searched
        m = 1  # the nearest face's side decides
        if shaft:
            k = query_segment_w(R, RI, ob, ni, x, p1, 1e3, 1e300, cf[:m], creg[:m], cq[:m], cs[:m],
                                cd[:m], ck[:m], cj[:m], hk, hn, ht, cnt, bp)
        else:
            k = query_point_w(R, RI, ob, ni, x[0], x[1], x[2], 1e3, 1e300, cf[:m], creg[:m], cq[:m],
                              cd[:m], ck[:m], cj[:m], hk, hn, ht, cnt)
        inside_check = True
    else:
        inside_check = False
    # inside or outside: the (pseudo-)normal test at the nearest face's closest point (the
    # sign of every distance row; a plane row has its own)
    sg = 1.0
    if k > 0:
        i0 = _nearest(cd, ck, k)
        f, reg, j = cf[i0], creg[i0], cj[i0]
        u = cs[i0] * L if shaft else 0.0
        if reg == 0:
            px, py, pz = R[j, 9], R[j, 10], R[j, 11]
        elif reg <= 3:
            vtx = F[f, reg - 1]
            px, py, pz = vn[vtx, 0], vn[vtx, 1], vn[vtx, 2]
        else:
            e = face_edges[f, reg - 4]
            px, py, pz = en[e, 0], en[e, 1], en[e, 2]
        h = ((x[0] - u * lvec[0] - cq[i0, 0]) * px + (x[1] - u * lvec[1] - cq[i0, 1]) * py
             + (x[2] - u * lvec[2] - cq[i0, 2]) * pz)
        if h < 0.0:
            sg = -1.0
    if inside_check:
        if sg > 0.0:
            if k > 0:  # nothing near, the free side: remember where and how far (above)
                cache[0] = 1.0
                for i in range(3):
                    cache[1 + i] = x[i]
                    cache[4 + i] = p1[i]
                cache[7] = cd[0]
            k = 0
        elif shaft:  # inside: all slots (the nearest few: an arbitrary pick among ties)
            k = query_segment_w(R, RI, ob, ni, x, p1, 1e3, 1e300, cf, creg, cq, cs, cd, ck, cj, hk, hn,
                                ht, cnt, bp)
        else:
            k = query_point_w(R, RI, ob, ni, x[0], x[1], x[2], 1e3, 1e300, cf, creg, cq, cd, ck, cj, hk,
                              hn, ht, cnt)
    # one row per candidate (the query keeps one per key), in the order (distance, key): the
    # rows do not depend on the order the search met the faces. Everything read of a face is
    # in its record, next to what the query read
    for i in range(k):
        perm[i] = i
    for t in range(1, k):  # insertion sort (k <= cap is small)
        i = perm[t]
        u = t - 1
        while u >= 0 and (cd[perm[u]] > cd[i] or (cd[perm[u]] == cd[i] and ck[perm[u]] > ck[i])):
            perm[u + 1] = perm[u]
            u -= 1
        perm[u + 1] = i
    for t in range(k):
        i = perm[t]
        f = cf[i]
        reg = creg[i]
        j = cj[i]
        u = cs[i] * L if shaft else 0.0
        xx, xy, xz = x[0] - u * lvec[0], x[1] - u * lvec[1], x[2] - u * lvec[2]
        # the plane of the face's group (N, d: ``TriMesh.group_normal``, ``group_offset``;
        # unmerged, the face's) for a tooltip whose closest point is inside the face; else
        # the distance (a shaft's closest point moves along it)
        if not shaft and (RI[j, RI_FLAGS] >> reg) & 1 != 0:
            if not merge:
                nx, ny, nz = R[j, 9], R[j, 10], R[j, 11]
                D = xx * nx + xy * ny + xz * nz - R[j, 12]
            else:
                g0 = RI[j, RI_GROUP]
                nx, ny, nz = N[g0, 0], N[g0, 1], N[g0, 2]
                D = xx * nx + xy * ny + xz * nz - d[g0]
        else:
            ex, ey, ez = xx - cq[i, 0], xy - cq[i, 1], xz - cq[i, 2]
            dist = math.sqrt(ex * ex + ey * ey + ez * ez)
            if dist < 1e-12:
                nx, ny, nz = R[j, 9], R[j, 10], R[j, 11]
                D = 0.0
            else:
                nx, ny, nz = sg * ex / dist, sg * ey / dist, sg * ez / dist
                D = sg * dist
        out_key[t], out_D[t], out_u[t], out_f[t], out_reg[t] = ck[i], D, u, f, reg
        out_n[t, 0], out_n[t, 1], out_n[t, 2] = nx, ny, nz
    if merge and not shaft:
        return drop_hidden(k, x, R, RI, cj, perm, out_key, out_D, out_n, out_u, out_f, out_reg)
    return k


#: a feature at most this far in front of a plane row's plane counts as behind it (m)
HIDDEN_EPS_M = 1e-6
#: a region's vertices in a face record (R_FACE unused; a vertex, then an edge's two)
_REG_V0 = (0, 0, 1, 2, 0, 1, 2)
_REG_V1 = (0, 0, 1, 2, 1, 2, 0)


@njit(cache=True)
def drop_hidden(k, x, R, RI, cj, perm, out_key, out_D, out_n, out_u, out_f, out_reg):  # type: ignore[no-untyped-def]
    """The tooltip's rows without the edge and vertex rows whose feature lies wholly behind
    (or at most ``HIDDEN_EPS_M`` in front of) the plane of one of the plane rows: for every
    point y, |y - p| >= <y - p, n> >= (<y, n> - d) - eps for each such feature point p, so the
    plane row keeps the feature at least d_safe - eps away and its row adds nothing. The rows
    keep their order; returns how many are left (row t's candidate is perm[t], its face
    record cj[perm[t]]; x the tooltip)."""
    out = 0
    for t in range(k):
        reg = out_reg[t]
        j = cj[perm[t]]
        hidden = False
        if not ((RI[j, RI_FLAGS] >> reg) & 1 != 0):  # an edge or vertex row
            a, b = _REG_V0[reg], _REG_V1[reg]
            for p in range(k):
                jp = cj[perm[p]]
                if (RI[jp, RI_FLAGS] >> out_reg[p]) & 1 == 0:
                    continue  # not a plane row
                nx, ny, nz = out_n[p, 0], out_n[p, 1], out_n[p, 2]
                # the plane row's plane: <y, n> - (<x, n> - D) at the tool point x
                ha = R[j, 3 * a] * nx + R[j, 3 * a + 1] * ny + R[j, 3 * a + 2] * nz
                hb = R[j, 3 * b] * nx + R[j, 3 * b + 1] * ny + R[j, 3 * b + 2] * nz
                off = x[0] * nx + x[1] * ny + x[2] * nz - out_D[p]  # the row's plane: <y, n> = off
                if max(ha, hb) - off <= HIDDEN_EPS_M:
                    hidden = True
                    break
        if hidden:
            continue
        if out != t:
            out_key[out], out_D[out], out_u[out], out_f[out], out_reg[out] = (
                out_key[t], out_D[t], out_u[t], out_f[t], out_reg[t])
            out_n[out, 0], out_n[out, 1], out_n[out, 2] = out_n[t, 0], out_n[t, 1], out_n[t, 2]
            perm[out] = perm[t]
        out += 1
    return out


#: the cones of ``select_rows`` (cosines of their half-angles: 0.5, 2, 5, 10, 20, 30, 45, 60, 90
#: and 180 degrees), tried in turn until the rows they keep fit the budget
CONE_COS = (0.9999619230641713, 0.9993908270190958, 0.9961946980917455, 0.984807753012208,
            0.9396926207859084, 0.8660254037844387, 0.7071067811865476, 0.5, 0.0, -1.0)


@njit(cache=True)
def select_rows(nr, out_D, out_n, m, sel, used, order):  # type: ignore[no-untyped-def]
    """The rows that fill m slots when there are more (nr > m): for the narrowest cone of
    ``CONE_COS`` for which it gives at most m, the rows in the order (|D|, row) skipping each
    whose normal is within the cone of one already kept; then the nearest others up to m.
    Every row left out has a kept row at most as far whose normal is within that cone of its
    own: every direction of approach keeps its nearest row (docs/anatomy.md). Into sel (m
    ints); work: used (nr bools), order (nr ints). Returns how many (m)."""
    for i in range(nr):
        order[i] = i
    for t in range(1, nr):  # insertion sort by |D| (nr is small)
        i = order[t]
        u = t - 1
        while u >= 0 and abs(out_D[order[u]]) > abs(out_D[i]):
            order[u + 1] = order[u]
            u -= 1
        order[u + 1] = i
    ns = 0
    for ci in range(len(CONE_COS)):
        c = CONE_COS[ci]
        ns = 0
        for t in range(nr):
            j = order[t]
            ok = True
            for q in range(ns):
                k = sel[q]
                if out_n[j, 0] * out_n[k, 0] + out_n[j, 1] * out_n[k, 1] + out_n[j, 2] * out_n[k, 2] > c:
                    ok = False
                    break
            if ok:
                if ns == m:
                    ns = m + 1
                    break
                sel[ns] = j
                ns += 1
        if ns <= m:
            break
    if ns > m:  # (m = 1 and two opposite rows) the nearest
        ns = 0
    for j in range(nr):
        used[j] = False
    for q in range(ns):
        used[sel[q]] = True
    t = 0
    while ns < m and t < nr:
        j = order[t]
        if not used[j]:
            sel[ns] = j
            used[j] = True
            ns += 1
        t += 1
    return ns


@njit(cache=True)
def assign_slots(nr, out_key, out_D, out_n, prev_keys, slot_idx, new_keys, sel, used, order):  # type: ignore[no-untyped-def]
    """The rows into the slots: all of them when they fit, else those ``select_rows`` keeps;
    each key in the slot it had (``prev_keys``, -1 free); slot_idx[s] the row in slot s (-1
    inert), new_keys[s] its key. Work: sel (len(prev_keys) ints), used, order (nr each)."""
    m = prev_keys.shape[0]
    ns = min(nr, m)
    if nr > m:
        select_rows(nr, out_D, out_n, m, sel, used, order)
    else:
        for i in range(ns):
            sel[i] = i
    for j in range(nr):
        used[j] = False
    for s in range(m):
        slot_idx[s] = -1
        new_keys[s] = -1
        if prev_keys[s] < 0:
            continue
        for i in range(ns):
            j = sel[i]
            if out_key[j] == prev_keys[s]:
                slot_idx[s] = j
                new_keys[s] = out_key[j]
                used[j] = True
                break
    s = 0
    for i in range(ns):
        j = sel[i]
        if used[j]:
            continue
        while slot_idx[s] >= 0:
            s += 1
        slot_idx[s] = j
        new_keys[s] = out_key[j]
    return ns


@njit(cache=True)
def write_rows(slot_idx, out_D, out_n, out_u, base, d_row, eta, ox, oy, oz, use_residual, C, w, v, rate):  # type: ignore[no-untyped-def]
    """Each slot's VFI row (restricted zone on D, bound d_row; the mesh's velocity o_dot gives
    zeta = -<n, o_dot>): -n . (J_t - u J_l) q_dot <= eta (D - d_row) + zeta; inert slots
    zero with w = INERT_W, v = INERT_V."""
    for s in range(slot_idx.shape[0]):
        for c in range(C.shape[1]):
            C[s, c] = 0.0
        j = slot_idx[s]
        if j < 0:
            w[s], v[s], rate[s] = 1.0, -1.0, 0.0
            continue
        nx, ny, nz = out_n[j, 0], out_n[j, 1], out_n[j, 2]
        zeta = -(nx * ox + ny * oy + nz * oz) if use_residual else 0.0
        u = out_u[j]
        C[s, base], C[s, base + 1], C[s, base + 2] = -nx, -ny, -nz
        C[s, base + 3], C[s, base + 4], C[s, base + 5] = u * nx, u * ny, u * nz
        D = out_D[j]
        w[s] = eta * (D - d_row) + zeta
        v[s] = d_row - D
        rate[s] = -zeta


#: mesh_step's integer settings (``dims``) and float parameters (``prm``)
(D_NV, D_NF, D_NN, D_NE, D_CAP, D_ROWS, D_BASE, D_SHAFT, D_MERGE, D_RESID, D_UPDATE, D_NR,
 D_CHANGED, D_CLOSED, D_BOXES, D_FACES, D_NCHANGES, D_MOVING, D_OWNLEN, D_OVER, D_NOVER) = range(21)
N_DIMS = 21
P_R, P_BACK, P_L, P_DROW, P_ETA, P_X, P_LV, P_OD, P_MOT = 0, 1, 2, 3, 4, 5, 8, 11, 14
N_PRM = 21


def work_sizes(cap: int, rows: int, nn: int) -> tuple[int, int]:
    """The float and int work buffers' sizes (``_work``'s layout)."""
    return 10 * cap + 4 * nn + 1 + 28, 10 * cap + 4 * rows + 4 * nn + 1 + int(hash_size(cap))


def pack_mesh(m: TriMesh, kmode: int = KM_TIP) -> tuple[Array, np.ndarray, int]:
    """The mesh as one float and one int buffer (``mesh_core``'s layout: the 4-wide nodes,
    then the face records with the row keys of ``kmode``, ``mesh_records``) and the number of
    nodes. The float buffer starts on a 64-byte boundary with the nodes, so each node is four
    whole cache lines."""
    R, ob = mesh_records(m, kmode)
    parts = [ob.view(np.float64).ravel(), R.ravel(), m.V.ravel(), m.group_normal.ravel(), m.group_offset,
             m.edge_normal.ravel(),
             m.vertex_normal.ravel()]
    size = sum(len(x) for x in parts)
    buf = np.empty(size + 8)
    skip = (-buf.ctypes.data % 64) // 8
    fm = buf[skip : skip + size]
    np.concatenate(parts, out=fm)
    im = np.concatenate([m.F.ravel(), m.face_edges.ravel(), m.edge_kind, m.vertex_kind,
                         m.plane_group]).astype(np.int64)
    return fm, np.ascontiguousarray(im), len(ob)


@njit(cache=True)
def _work(fw, iw, cap, m, nn):  # type: ignore[no-untyped-def]
    """Views of the work buffers: the candidates (cq, cs, cd; cf, creg, cj, perm), the rows (rD, rn, ru;
    rkey, rf, rreg), the slots (slot, keys), the search heap (hk, hn), the kept keys'
    hash table (ht) and scratch."""
    cq = fw[0 : 3 * cap].reshape(cap, 3)
    cs = fw[3 * cap : 4 * cap]
    cd = fw[4 * cap : 5 * cap]
    rD = fw[5 * cap : 6 * cap]
    rn = fw[6 * cap : 9 * cap].reshape(cap, 3)
    ru = fw[9 * cap : 10 * cap]
    o = 10 * cap
    hk = fw[o : o + 4 * nn + 1]
    o += 4 * nn + 1
    bp = fw[o : o + 17]
    p1 = fw[o + 17 : o + 20]
    cache = fw[o + 20 : o + 28]
    cf = iw[0:cap]
    creg = iw[cap : 2 * cap]
    rkey = iw[2 * cap : 3 * cap]
    rf = iw[3 * cap : 4 * cap]
    rreg = iw[4 * cap : 5 * cap]
    o = 5 * cap
    slot = iw[o : o + m]
    keys = iw[o + m : o + 2 * m]
    new_keys = iw[o + 2 * m : o + 3 * m]
    sel = iw[o + 3 * m : o + 4 * m]
    o += 4 * m
    used = iw[o : o + cap]
    ck = iw[o + cap : o + 2 * cap]
    o += 2 * cap
    hn = iw[o : o + 4 * nn + 1]
    o += 4 * nn + 1
    cj = iw[o : o + cap]
    perm = iw[o + cap : o + 2 * cap]
    o += 2 * cap
    ht = iw[o : o + hash_size(cap)]
    o += hash_size(cap)
    order = iw[o : o + cap]
    return (cq, cs, cd, rD, rn, ru, hk, bp, p1, cf, creg, rkey, rf, rreg, slot, keys, new_keys, sel, used, ck,
            hn, cache, cj, perm, ht, order)


@njit(cache=True)
def mesh_core(fm, im, dims, prm, fw, iw):  # type: ignore[no-untyped-def]
    """The query, the rows (``mesh_rows``) and the slots (``assign_slots``, kept in iw unless
    dims[D_UPDATE] is 0) of one step, from the tool in prm (P_X, P_LV, P_L; the mesh frame).
    dims[D_NR] gets the number of rows found, dims[D_CHANGED] 1 when the slots' features
    changed (dims[D_NCHANGES] counts those of updating calls), dims[D_BOXES] and
    dims[D_FACES] the nodes and leaves opened and the faces measured. Returns the number of
    rows."""
    nv, nf, nn, ne, cap, m = dims[D_NV], dims[D_NF], dims[D_NN], dims[D_NE], dims[D_CAP], dims[D_ROWS]
    o = (W_WORDS // 2) * nn
    ob = fm[0:o].view(np.float32).reshape(nn, W_WORDS)
    ni = fm[0:o].view(np.int32).reshape(nn, W_WORDS)
    R = fm[o : o + FACE_W * nf].reshape(nf, FACE_W)
    RI = fm[o : o + FACE_W * nf].view(np.int32).reshape(nf, 2 * FACE_W)
    o += FACE_W * nf
    o += 3 * nv  # V
    N = fm[o : o + 3 * nf].reshape(nf, 3)
    o += 3 * nf
    d = fm[o : o + nf]
    o += nf
    en = fm[o : o + 3 * ne].reshape(ne, 3)
    o += 3 * ne
    vn = fm[o : o + 3 * nv].reshape(nv, 3)
    F = im[0 : 3 * nf].reshape(nf, 3)
    fe = im[3 * nf : 6 * nf].reshape(nf, 3)
    (cq, cs, cd, rD, rn, ru, hk, bp, p1, cf, creg, rkey, rf, rreg, slot, keys, new_keys, sel, used, ck,
     hn, cache, cj, perm, ht, order) = _work(fw, iw, cap, m, nn)
    cnt = dims[D_BOXES : D_FACES + 1]
    cnt[0] = 0
    cnt[1] = 0
    nr = mesh_rows(F, N, d, fe, en, vn, R, RI, ob, ni, prm[P_X : P_X + 3],
                   prm[P_LV : P_LV + 3], prm[P_L], dims[D_SHAFT] != 0, prm[P_R], prm[P_BACK],
                   dims[D_MERGE] != 0, dims[D_CLOSED] != 0, cf, creg, cq, cs, cd, cj, perm, rkey, rD, rn, ru,
                   rf, rreg, ck, hk, hn, ht, cnt, bp, p1, cache)
    dims[D_NR] = nr
    assign_slots(nr, rkey, rD, rn, keys, slot, new_keys, sel, used, order)
    dims[D_OVER] = nr > m
    changed = 0
    for s in range(m):
        if new_keys[s] != keys[s]:
            changed = 1
    dims[D_CHANGED] = changed
    if dims[D_UPDATE] != 0:
        dims[D_NCHANGES] += changed
        dims[D_NOVER] += nr > m
        for s in range(m):
            keys[s] = new_keys[s]
    return nr


@njit(cache=True)
def mesh_step(fm, im, dims, prm, fw, iw, C, w, v, rate):  # type: ignore[no-untyped-def]
    """One step of a mesh constraint in one call: ``mesh_core``, then the rows into C, w, v,
    rate (``write_rows``; skipped when C has no rows)."""
    nr = mesh_core(fm, im, dims, prm, fw, iw)
    if C.shape[0] > 0:
        w_ = _work(fw, iw, dims[D_CAP], dims[D_ROWS], dims[D_NN])
        write_rows(w_[14], w_[3], w_[4], w_[5], dims[D_BASE], prm[P_DROW], prm[P_ETA], prm[P_OD],
                   prm[P_OD + 1], prm[P_OD + 2], dims[D_RESID] != 0, C, w, v, rate)
    return nr


# -- the rows in the compiled step: a row type called by address from the kernel ------------------
@intrinsic
def _f64_ptr(typingctx, addr):  # type: ignore[no-untyped-def]
    """The int64 ``addr`` as a float64 pointer."""
    sig = types.CPointer(types.float64)(types.int64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], ir.DoubleType().as_pointer())

    return sig, codegen


@intrinsic
def _i64_ptr(typingctx, addr):  # type: ignore[no-untyped-def]
    """The int64 ``addr`` as an int64 pointer."""
    sig = types.CPointer(types.int64)(types.int64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], ir.IntType(64).as_pointer())

    return sig, codegen


#: the control table a kernel row's flag points to: the constraint's buffers' addresses, sizes
C_FM, C_NFM, C_IM, C_NIM, C_DIMS, C_PRM, C_FW, C_NFW, C_IW, C_NIW = range(10)
N_CTL = 10


@njit(cache=True)
def kernel_slot(ctl, ga, La, t, s):  # type: ignore[no-untyped-def]
    """Slot s of a mesh constraint in the compiled step, from its buffers (``ctl``: their
    addresses): slot 0, the first of the block's rows the kernel evaluates, runs the step
    (``mesh_core`` at the tool of ``ga``, the mesh at o(t)); every slot then reads its row.
    Returns (D, zeta, n, u, active)."""
    fm = carray(_f64_ptr(ctl[C_FM]), ctl[C_NFM])
    im = carray(_i64_ptr(ctl[C_IM]), ctl[C_NIM])
    dims = carray(_i64_ptr(ctl[C_DIMS]), N_DIMS)
    prm = carray(_f64_ptr(ctl[C_PRM]), N_PRM)
    fw = carray(_f64_ptr(ctl[C_FW]), ctl[C_NFW])
    iw = carray(_i64_ptr(ctl[C_IW]), ctl[C_NIW])
    ox = oy = oz = 0.0
    if s == 0:
        if dims[D_MOVING] != 0:
            ox, oy, oz, vx, vy, vz = motion(prm, P_MOT, t)
            prm[P_OD], prm[P_OD + 1], prm[P_OD + 2] = vx, vy, vz
        prm[P_X], prm[P_X + 1], prm[P_X + 2] = ga[G_T] - ox, ga[G_T + 1] - oy, ga[G_T + 2] - oz
        if dims[D_SHAFT] != 0:
            prm[P_LV], prm[P_LV + 1], prm[P_LV + 2] = ga[G_L], ga[G_L + 1], ga[G_L + 2]
            if dims[D_OWNLEN] == 0:
                prm[P_L] = La
        dims[D_UPDATE] = 1
        mesh_core(fm, im, dims, prm, fw, iw)
    w_ = _work(fw, iw, dims[D_CAP], dims[D_ROWS], dims[D_NN])
    j = w_[14][s]
    if j < 0:  # inert: w = eta (D - D_safe) + zeta = 1, v = -1
        return prm[P_DROW] + 1.0, 1.0 - prm[P_ETA], 0.0, 0.0, 0.0, 0.0, False
    rn = w_[4]
    nx, ny, nz = rn[j, 0], rn[j, 1], rn[j, 2]
    zeta = 0.0
    if dims[D_RESID] != 0:
        zeta = -(nx * prm[P_OD] + ny * prm[P_OD + 1] + nz * prm[P_OD + 2])
    return w_[3][j], zeta, nx, ny, nz, w_[5][j], True


ROW_PARAMS = (Param("slot"),)
(P_SLOT,) = offsets(ROW_PARAMS)


@njit(cache=True)
def kernel_geometry(ga, gb, La, Lb, p, flag, t, ca, cb):  # type: ignore[no-untyped-def]
    """The row type ``mesh_slot``: slot p[P_SLOT] of the mesh constraint whose control table
    is at address ``flag`` (``kernel_slot``); D = <x - c, n>, the tool point x = t - u l,
    so dD = n . (J_t - u J_l)."""
    ctl = carray(_i64_ptr(flag), N_CTL)
    D, zeta, nx, ny, nz, u, _ = kernel_slot(ctl, ga, La, t, int(p[P_SLOT]))
    ca[0], ca[1], ca[2] = nx, ny, nz
    ca[3], ca[4], ca[5] = -u * nx, -u * ny, -u * nz
    return D, zeta


#: the mesh slot as a compiled row type (called by address from the kernel, vfkit.rowtypes)
MESH_ROW = register_row_type("mesh_slot", kernel_geometry, ROW_PARAMS, doc=kernel_geometry.__doc__ or "")


# -- loading ----------------------------------------------------------------------------------------
def icosphere(level: int) -> tuple[Array, np.ndarray]:
    """A unit icosphere (outward winding), ``level`` subdivisions (20 * 4^level faces)."""
    t = (1.0 + math.sqrt(5.0)) / 2.0
    V = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    F = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(v, dtype=float) / math.sqrt(1.0 + t * t) for v in V]
    faces = [tuple(f) for f in F]
    def midpoint(mid: dict[tuple[int, int], int], i: int, j: int) -> int:
        k = (min(i, j), max(i, j))
        if k not in mid:
            m = verts[i] + verts[j]
            verts.append(m / math.sqrt(float((m * m).sum())))
            mid[k] = len(verts) - 1
        return mid[k]

    for _ in range(level):
        mid: dict[tuple[int, int], int] = {}
        nf: list[tuple[int, ...]] = []
        for a, b, c in faces:
            ab, bc, ca = midpoint(mid, a, b), midpoint(mid, b, c), midpoint(mid, c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = nf
    return np.array(verts), np.array(faces, dtype=np.int64)


#: the thorax as a mesh: an icosphere of this level (1280 faces) on the cavity's ellipsoid
THORAX_LEVEL = 3


@lru_cache(maxsize=8)
def _thorax_mesh(center: tuple[float, ...], axes: tuple[float, ...], level: int) -> TriMesh:
    V, F = icosphere(level)
    V = V * np.array(axes) + np.array(center)
    return TriMesh(V, F, "thorax", "inside")


def thorax_mesh(workspace: Any = None, level: int = THORAX_LEVEL) -> TriMesh:
    """The thorax cavity's ellipsoid (``workspace.thorax``, else the default ``Thorax``) as a
    closed mesh whose free side is its inside (the ribs are not in it)."""
    from vfkit.workspace import Thorax

    th = workspace.thorax if workspace is not None else Thorax()
    return _thorax_mesh(tuple(th.center.tolist()), tuple(th.semi_axes.tolist()), int(level))


@lru_cache(maxsize=16)
def _file_mesh(path: str, mtime: float, units: str, side: str) -> TriMesh:
    from vfkit.sim.scene import load_mesh

    V, F = load_mesh(path, units=units)
    return TriMesh(V, F, path, side)


def load_trimesh(file: str, *, units: str = "m", side: str = "outside", workspace: Any = None) -> TriMesh:
    """A mesh by name: ``"thorax"`` (``thorax_mesh``) or an STL/OBJ file, checked (MeshReport)."""
    if file == "thorax":
        if side != "inside":
            raise ConfigError("mesh.side", side, '"inside" for the thorax (the tools are in the cavity)')
        return thorax_mesh(workspace)
    p = Path(file)
    if not p.is_file():
        raise ConfigError("mesh.file", file, '"thorax" or an existing .stl / .obj file')
    return _file_mesh(str(p.resolve()), p.stat().st_mtime, units, side)


# -- the constraint ------------------------------------------------------------------------------
class _Row:
    __slots__ = ("key", "D", "n", "u", "label")

    def __init__(self, key: int, D: float, n: tuple[float, float, float], u: float, label: str) -> None:
        self.key, self.D, self.n, self.u, self.label = key, D, n, u, label


@register_constraint("mesh")
class MeshKeepOut(RowConstraint):
    """The tooltip (``part="tip"``) or the shaft segment (``"shaft"``: the last ``length_m``
    of the instrument, all of it by default, as a capsule of ``radius_m``) of ``arm`` stays
    ``d_safe_m`` away from a triangle mesh (``file``: an STL/OBJ path or ``"thorax"``), one
    VFI row per distinct closest feature within ``influence_m`` (module docstring,
    docs/anatomy.md), at most ``max_rows`` rows. ``merge=False`` gives one row per face
    instead (for comparison). The mesh may move rigidly (``velocity_m_s``, ``amplitude_m``,
    ``frequency_hz``, ``direction`` as a pair's workspace primitive)."""

    priority = 3
    #: the compiled step computes its rows itself (``kernel_rows``: the row type ``mesh_slot``,
    #: called by address; the first slot runs the query); the reference path uses ``fill_rows``
    python_rows = False

    def __init__(
        self, *, file: str, arm: Any, part: str = "tip", d_safe_m: float = 0.002,
        influence_m: float = 0.01, eta: float = 10.0, max_rows: int = 8, side: str | None = None,
        units: str = "m", radius_m: float = 0.0, length_m: float | None = None, margin_m: float = 1e-5,
        backface_m: float = 0.001, merge: bool = True, velocity_m_s: Any = None, amplitude_m: float = 0.0,
        frequency_hz: float = 0.0, direction: Any = None, use_residual: bool = True, priority: int = 3,
        name: str | None = None, workspace: Any = None,
    ) -> None:
        a = arm_index(arm, "mesh.arm")
        if part not in PARTS:
            raise ConfigError("mesh.part", part, '"tip" (the tooltip) or "shaft" (the shaft segment)')
        if not isinstance(file, str) or not file:
            raise ConfigError("mesh.file", file, '"thorax" or a path to an .stl / .obj file')
        self.d_safe_m = finite_value(d_safe_m, "mesh.d_safe_m", "a finite distance >= 0 m", minimum=0.0)
        self.influence_m = finite_value(
            influence_m, "mesh.influence_m", "a finite distance > d_safe (m)", minimum=0.0
        )
        self.radius_m = finite_value(radius_m, "mesh.radius_m", "a finite radius >= 0 m", minimum=0.0)
        self.margin_m = finite_value(margin_m, "mesh.margin_m", "a finite margin >= 0 m", minimum=0.0)
        self.backface_m = finite_value(backface_m, "mesh.backface_m", "a finite depth >= 0 m", minimum=0.0)
        if self.influence_m <= self.d_safe_m + self.radius_m + self.margin_m:
            raise ConfigError(
                "mesh.influence_m", influence_m,
                "an influence distance greater than d_safe + radius + margin "
                f"({self.d_safe_m + self.radius_m + self.margin_m:g} m)",
            )
        self.eta = finite_value(eta, "mesh.eta", "a finite gain >= 0 (1/s)", minimum=0.0)
        if isinstance(max_rows, bool) or not isinstance(max_rows, int) or not 1 <= max_rows <= 64:
            raise ConfigError("mesh.max_rows", max_rows, "an integer from 1 to 64")
        if length_m is not None:
            length_m = finite_value(length_m, "mesh.length_m", "a finite length > 0 m", minimum=0.0)
            if length_m <= 0.0:
                raise ConfigError("mesh.length_m", length_m, "a finite length > 0 m")
        if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= 6:
            raise ConfigError("mesh.priority", priority, "an integer from 0 to 6 (higher wins)")
        if units not in ("m", "mm"):
            raise ConfigError("mesh.units", units, '"m" or "mm" (the file\'s unit)')
        if side is None:
            side = "inside" if file == "thorax" else "outside"
        if side not in SIDES:
            raise ConfigError("mesh.side", side, f"one of {list(SIDES)}")
        self.motion = Motion.build("mesh", velocity_m_s, amplitude_m, frequency_hz, direction)
        self.file, self.side, self.units = file, side, units
        self.arm, self.part, self.max_rows = a, part, max_rows
        self.length_m = length_m
        self.merge = bool(merge)
        self.use_residual = bool(use_residual)
        self.priority = priority
        self.name = name or f"mesh.R{a + 1}.{part}"
        self._labels = tuple(f"{self.name}.{k}" for k in range(max_rows))
        self._workspace = workspace
        self._mesh: TriMesh | None = None
        if file != "thorax":
            self._mesh = load_trimesh(file, units=units, side=side)
        #: the step's D_safe (the bound as the rows see it) and the true boundary
        self._d_row = self.d_safe_m + self.radius_m + self.margin_m
        self._bound = self.d_safe_m + self.radius_m
        self._cap = max(16, 4 * max_rows)
        self._packed: tuple[Any, ...] | None = None
        self._ctl: np.ndarray | None = None
        self._last_key: Any = None

    @classmethod
    def example(cls, workspace: Any) -> MeshKeepOut:
        return cls(file="thorax", arm=1, part="tip", d_safe_m=0.003, influence_m=0.03, eta=20.0, max_rows=6,
                   workspace=workspace)

    @property
    def mesh(self) -> TriMesh:
        if self._mesh is None:
            self._mesh = load_trimesh(self.file, units=self.units, side=self.side, workspace=self._workspace)
        return self._mesh

    @property
    def labels(self) -> tuple[str, ...]:
        return self._labels

    @property
    def feature_changes(self) -> int:
        """How often the set of row features changed between successive steps (fills or
        compiled steps; a counter for tests)."""
        return 0 if self._packed is None else int(self._packed[2][D_NCHANGES])

    @property
    def budget_hits(self) -> int:
        """How many steps (fills or compiled steps) found more rows than ``max_rows``: their
        slots got the rows ``select_rows`` keeps (every direction of approach)."""
        return 0 if self._packed is None else int(self._packed[2][D_NOVER])

    # -- the query and the rows ------------------------------------------------------------------
    def _offset(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        if not self.motion.moving:
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        return self.motion(t)

    def _buffers(self) -> tuple[Any, ...]:
        """The packed mesh, settings, parameters and work buffers (made at first use), with
        views of the row outputs."""
        if self._packed is None:
            m = self.mesh
            km = KM_FACE if not self.merge else (KM_SHAFT if self.part == "shaft" else KM_TIP)
            fm, im, nn = pack_mesh(m, km)
            cap, rows = self._cap, self.max_rows
            dims = np.zeros(N_DIMS, dtype=np.int64)
            dims[D_CLOSED] = m.report.closed and m.side in ("outside", "inside")
            sizes = (len(m.V), len(m.F), nn, len(m.edges), cap, rows)
            dims[[D_NV, D_NF, D_NN, D_NE, D_CAP, D_ROWS]] = sizes
            dims[D_BASE] = K_ROWS * self.arm
            dims[D_SHAFT] = self.part == "shaft"
            dims[D_MERGE] = self.merge
            dims[D_RESID] = self.use_residual
            dims[D_MOVING] = self.motion.moving
            dims[D_OWNLEN] = self.length_m is not None
            prm = np.zeros(N_PRM)
            prm[P_R], prm[P_BACK] = self.influence_m, self.backface_m
            prm[P_DROW], prm[P_ETA] = self._d_row, self.eta
            prm[P_MOT : P_MOT + 7] = self.motion.params
            if self.length_m is not None:
                prm[P_L] = self.length_m
            nfw, niw = work_sizes(cap, rows, nn)
            fw = np.zeros(nfw)
            iw = np.zeros(niw, dtype=np.int64)
            iw[5 * cap + rows : 5 * cap + 2 * rows] = -1  # no keys yet
            views = dict(
                rD=fw[5 * cap : 6 * cap], rn=fw[6 * cap : 9 * cap].reshape(cap, 3), ru=fw[9 * cap : 10 * cap],
                rkey=iw[2 * cap : 3 * cap], rf=iw[3 * cap : 4 * cap], rreg=iw[4 * cap : 5 * cap],
                slot=iw[5 * cap : 5 * cap + rows], keys=iw[5 * cap + rows : 5 * cap + 2 * rows],
            )
            self._packed = (fm, im, dims, prm, fw, iw, views, np.zeros((0, 1)), np.zeros(0))
        return self._packed

    def _control(self) -> np.ndarray:
        """The control table (``N_CTL``: the buffers' addresses and sizes) the kernel rows'
        flag points to; it and the buffers live as long as this constraint."""
        if self._ctl is None:
            fm, im, dims, prm, fw, iw = self._buffers()[:6]
            ctl = np.zeros(N_CTL, dtype=np.int64)
            ctl[[C_FM, C_NFM, C_IM, C_NIM]] = (fm.ctypes.data, fm.size, im.ctypes.data, im.size)
            ctl[[C_DIMS, C_PRM]] = (dims.ctypes.data, prm.ctypes.data)
            ctl[[C_FW, C_NFW, C_IW, C_NIW]] = (fw.ctypes.data, fw.size, iw.ctypes.data, iw.size)
            self._ctl = ctl
        return self._ctl

    def kernel_rows(self) -> list[Any] | None:
        """The slots as rows of the compiled step (row type ``mesh_slot``: slot s reads the
        buffers at the address in its flag; slot 0 runs the query): restricted-zone VFI rows
        on D with bound d_safe + radius + margin, sign -1."""
        from vfkit.kernel import KernelRow

        addr = int(self._control().ctypes.data)
        return [
            KernelRow(MESH_ROW.code, (self.arm,), True, True, False, self.eta, self._d_row, 0.0, 0.0, -1.0,
                      MESH_ROW.pack({"slot": float(s)}, self.name), addr)
            for s in range(self.max_rows)
        ]

    def diagnostics_from_distances(self, D: Sequence[float], t: float) -> tuple[RowReport, ...]:
        """``row_diagnostics`` from the kernel's distances: NaN in an inert slot (the slots
        as the last step left them)."""
        b = self._bound
        slot = self._buffers()[6]["slot"]
        return tuple((math.nan, b, math.nan) if slot[k] < 0 else (float(D[k]), b, float(D[k]) - b)
                     for k in range(self.max_rows))

    def _run(self, states: Sequence[RobotState], t: float, C: Any = None, w: Any = None, v: Any = None,
             rate: Any = None, update: bool = False) -> int:
        fm, im, dims, prm, fw, iw, _, C0, z0 = self._buffers()
        g = states[self.arm].geom
        if self.motion.moving:
            (ox, oy, oz), (vx, vy, vz) = self.motion(t)
            prm[P_OD], prm[P_OD + 1], prm[P_OD + 2] = vx, vy, vz
        else:
            ox = oy = oz = 0.0
        tt = g.t
        prm[P_X], prm[P_X + 1], prm[P_X + 2] = tt[0] - ox, tt[1] - oy, tt[2] - oz
        if self.part == "shaft":
            ll = g.l
            prm[P_LV], prm[P_LV + 1], prm[P_LV + 2] = ll[0], ll[1], ll[2]
            if self.length_m is None:
                prm[P_L] = states[self.arm].length_m
        dims[D_UPDATE] = update
        self._last_key = None
        if C is None:
            return int(mesh_step(fm, im, dims, prm, fw, iw, C0, z0, z0, z0))
        return int(mesh_step(fm, im, dims, prm, fw, iw, C, w, v, rate))

    def _evaluate(self, states: Sequence[RobotState], t: float) -> int:
        """The query and the rows at ``states`` into the row buffers (slots unchanged); the
        number of rows."""
        return self._run(states, t)

    def _row(self, j: int) -> _Row:
        b = self._buffers()[6]
        n = b["rn"][j]
        key = int(b["rkey"][j])
        return _Row(key, float(b["rD"][j]), (float(n[0]), float(n[1]), float(n[2])), float(b["ru"][j]),
                    self._label(key, int(b["rf"][j]), int(b["rreg"][j])))

    def _label(self, key: int, f: int, reg: int) -> str:
        kind, idx = divmod(key, KEY_BASE)
        if kind == K_PLANE:
            return f"plane of face {idx}"
        if kind == K_FACE:
            return f"face {idx} ({self.mesh.feature_name(f, reg)})"
        return self.mesh.feature_name(f, reg)

    def candidates(self, states: Sequence[RobotState], t: float) -> list[_Row]:
        """Every row at ``states`` (one per distinct closest feature within the influence
        distance), before the cap, in no order."""
        return [self._row(j) for j in range(self._evaluate(states, t))]

    def fill_rows(
        self, states: Sequence[RobotState], t: float, C: Array, w: Array, v: Array, rate: Array
    ) -> None:
        self._run(states, t, C, w, v, rate, update=True)
        self._last_key = (float(t), states[self.arm].geom)

    def _state_key(self, states: Sequence[RobotState], t: float) -> tuple[Any, ...]:
        g = states[self.arm].geom
        return (float(t), g.t, g.l)

    def slots(self, states: Sequence[RobotState], t: float) -> list[_Row | None]:
        """The rows as ``fill_rows`` placed them at ``states`` (the last fill's when they match;
        else evaluated with the current slot assignment, which this does not change)."""
        b = self._buffers()[6]
        if self._last_key != (float(t), states[self.arm].geom):
            self._evaluate(states, t)
        return [None if j < 0 else self._row(int(j)) for j in b["slot"]]

    def row_diagnostics(self, states: Sequence[RobotState], t: float) -> tuple[RowReport, ...]:
        out: list[RowReport] = []
        b = self._bound
        for r in self.slots(states, t):
            if r is None:
                out.append((math.nan, b, math.nan))
            else:
                out.append((r.D, b, r.D - b))
        return tuple(out)

    def features(self, states: Sequence[RobotState], t: float) -> tuple[str, ...]:
        """Per row, the mesh feature it stands for ('plane of face 3', 'edge 2-5', 'vertex 4'),
        '' for an inert row (the row label of the per-row diagnostics)."""
        return tuple("" if r is None else r.label for r in self.slots(states, t))

    def violation(self, states: Sequence[RobotState], t: float) -> float:
        nr = self._evaluate(states, t)
        if nr == 0:
            return 0.0
        return max(0.0, self._bound - float(self._buffers()[6]["rD"][:nr].min()))

    def nearest(self, states: Sequence[RobotState], t: float) -> float:
        """The smallest row distance within the influence distance (inf beyond it)."""
        nr = self._evaluate(states, t)
        return float(self._buffers()[6]["rD"][:nr].min()) if nr else math.inf
