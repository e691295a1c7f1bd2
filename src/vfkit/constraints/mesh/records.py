"""Row keys and face records: what the query and the rows read of each face, in leaf order."""

from __future__ import annotations

from typing import Any

import numpy as np

from vfkit.constraints.mesh.hierarchy import node_records, wide_nodes
from vfkit.constraints.mesh.trimesh import FLAT, R_EAB, R_FACE, R_VA, TriMesh
from vfkit.errors import ConfigError
from vfkit.quat import Array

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
