"""The search's machinery (numba): prefetch intrinsics, the box heap, and the hash table of
the kept row keys with the keep rule that makes the result independent of the search order."""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from vfkit.constraints.mesh.hierarchy import W_COUNT, W_FIRST, W_REF, W_WORDS
from vfkit.constraints.mesh.records import FACE_B, KEY_BASE, PK_MASK, PK_SHIFT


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
