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
   ``mtsVFMesh``; the table in docs/anatomy.md), each the exact distance from the tool point
   to that feature: a face whose closest point is inside it gives the row of its plane group
   (faces of one plane, across flat edges, to the tolerances of ``TriMesh._tolerances``,
   share it, keyed by the group); on a flat edge or vertex, the distance to it under the same
   key; on any other edge or vertex (convex, concave, boundary, saddle), the merged row of
   that feature, the plane through the closest point c normal to x - c (every face meeting
   there gives that same row, once), never a face's plane (it would wall the tool off free
   space past a rim). A tooltip's edge and vertex rows that lie behind one of its plane rows
   are dropped (``drop_hidden``). A shaft's closest point moves along the segment, so its
   rows are all distances. Inside or outside comes from the angle-weighted pseudo-normal at
   the nearest face's closest point. The rows come in the order (distance, key);
3. the slots (``max_rows``): all rows when they fit, else those ``select_rows`` keeps (every
   direction of approach keeps its nearest row; counted, ``MeshKeepOut.budget_hits``); a
   feature keeps its slot from step to step while it stays in the set; unused slots are
   inert (zero coefficients, a large positive bound).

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

The package: ``trimesh`` (the mesh, hygiene, kinds, plane groups), ``closest`` (point and
segment to triangle), ``hierarchy`` (the boxes), ``search`` (heap, hash table, prefetch),
``records`` (keys and face records), ``query``, ``rows`` (rows and slots), ``step`` (one
step in one call, the row type ``mesh_slot``), ``loading`` (the thorax, files),
``constraint`` (``MeshKeepOut``), ``clearance`` (distances for metrics) and ``generate``
(adversarial test meshes). This module only re-exports them.
"""

from __future__ import annotations

from vfkit.constraints.mesh.clearance import mesh_clearance  # noqa: F401
from vfkit.constraints.mesh.closest import (  # noqa: F401
    closest_on_triangle,
    closest_segment_triangle,
)
from vfkit.constraints.mesh.constraint import (  # noqa: F401
    MeshKeepOut,
    _Row,
)
from vfkit.constraints.mesh.generate import (  # noqa: F401
    GeneratedMesh,
    generate_mesh,
    write_obj,
    write_stl,
)
from vfkit.constraints.mesh.hierarchy import (  # noqa: F401
    N_COUNT,
    N_FIRST,
    N_RIGHT,
    NODE_W,
    PRUNE_SLACK,
    W_COUNT,
    W_FIRST,
    W_N,
    W_REF,
    W_WORDS,
    _obb_d2,
    _obb_nodes,
    _seg_obb_d2,
    node_records,
    wide_nodes,
)
from vfkit.constraints.mesh.loading import (  # noqa: F401
    THORAX_LEVEL,
    _file_mesh,
    _thorax_mesh,
    icosphere,
    load_trimesh,
    thorax_mesh,
)
from vfkit.constraints.mesh.query import (  # noqa: F401
    query_point,
    query_point_w,
    query_segment,
    query_segment_w,
)
from vfkit.constraints.mesh.records import (  # noqa: F401
    FACE_B,
    FACE_W,
    K_EDGE,
    K_FACE,
    K_PLANE,
    K_VERTEX,
    KEY_BASE,
    KM_FACE,
    KM_SHAFT,
    KM_TIP,
    PK_MASK,
    PK_SHIFT,
    RI_FACE,
    RI_FLAGS,
    RI_GROUP,
    RI_KEY,
    _face_key_records,
    face_records,
    feature_keys,
    mesh_records,
    pack_bvh,
    plane_flags,
)
from vfkit.constraints.mesh.rows import (  # noqa: F401
    _REG_V0,
    _REG_V1,
    CONE_COS,
    COVER_M,
    HIDDEN_EPS_M,
    _nearest,
    assign_slots,
    drop_hidden,
    mesh_rows,
    select_rows,
    side_of,
    write_rows,
)
from vfkit.constraints.mesh.search import (  # noqa: F401
    _farthest,
    _hash,
    _heap_pop,
    _heap_push,
    _ht_delete,
    _keep,
    _leaf_ref,
    _prefetch,
    _prefetch_range,
    _prefetch_ref,
    _unpack_key,
    hash_size,
)
from vfkit.constraints.mesh.step import (  # noqa: F401
    C_DIMS,
    C_FM,
    C_FW,
    C_IM,
    C_IW,
    C_NFM,
    C_NFW,
    C_NIM,
    C_NIW,
    C_PRM,
    D_BASE,
    D_BOXES,
    D_CAP,
    D_CHANGED,
    D_CLOSED,
    D_FACES,
    D_MERGE,
    D_MOVING,
    D_NCHANGES,
    D_NE,
    D_NF,
    D_NN,
    D_NOVER,
    D_NR,
    D_NV,
    D_OVER,
    D_OWNLEN,
    D_RESID,
    D_ROWS,
    D_SHAFT,
    D_UPDATE,
    MESH_ROW,
    N_CTL,
    N_DIMS,
    N_PRM,
    P_BACK,
    P_DROW,
    P_ETA,
    P_L,
    P_LV,
    P_MOT,
    P_OD,
    P_R,
    P_SLOT,
    P_X,
    ROW_PARAMS,
    _f64_ptr,
    _i64_ptr,
    _work,
    kernel_geometry,
    kernel_slot,
    mesh_core,
    mesh_step,
    pack_mesh,
    work_sizes,
)
from vfkit.constraints.mesh.trimesh import (  # noqa: F401
    _LEAF,
    BOUNDARY,
    CONCAVE,
    CONVEX,
    FLAT,
    FLAT_ANGLE_RAD,
    FLAT_OFFSET_MIN_M,
    FLAT_OFFSET_REL,
    INERT_V,
    INERT_W,
    PARTS,
    R_EAB,
    R_EBC,
    R_ECA,
    R_FACE,
    R_VA,
    R_VB,
    R_VC,
    SADDLE,
    SIDES,
    MeshReport,
    TriMesh,
    _build_bvh,
    _weld,
)
