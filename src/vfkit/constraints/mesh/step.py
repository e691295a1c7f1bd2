"""One step of a mesh keep-out in one numba call, its buffers' layout, and the row type
``mesh_slot`` the compiled kernel calls by address."""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import carray, njit, types
from numba.extending import intrinsic

from vfkit.constraints.mesh.hierarchy import W_WORDS
from vfkit.constraints.mesh.records import FACE_W, KM_TIP, mesh_records
from vfkit.constraints.mesh.rows import assign_slots, mesh_rows, write_rows
from vfkit.constraints.mesh.search import hash_size
from vfkit.constraints.mesh.trimesh import TriMesh
from vfkit.geometry import G_L, G_T, motion
from vfkit.quat import Array
from vfkit.rowtypes.base import Param, offsets, register_row_type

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
