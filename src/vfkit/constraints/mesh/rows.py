"""The rows of one step: one per distinct closest feature, hidden ones dropped, and the slots
(over budget: the rows that keep every direction of approach; docs/anatomy.md)."""

from __future__ import annotations

import math

from numba import njit

from vfkit.constraints.mesh.query import query_point_w, query_segment_w
from vfkit.constraints.mesh.records import RI_FLAGS, RI_GROUP


@njit(cache=True, inline="always")
def _nearest(cd, ck, k):  # type: ignore[no-untyped-def]
    """The first of k candidates in the order (distance, key)."""
    i0 = 0
    for i in range(1, k):
        if cd[i] < cd[i0] or (cd[i] == cd[i0] and ck[i] < ck[i0]):
            i0 = i
    return i0


@njit(cache=True, inline="always")
def _unchanged_far(x, p1, shaft, r, cache):  # type: ignore[no-untyped-def]
    """The last step found nothing within r and the tool on the free side, its nearest face
    cache[7] away: a tool moved by less than cache[7] - r still has nothing within r and has
    not crossed the mesh (the triangle inequality), so nothing changed."""
    moved = 0.0
    for i in range(3):
        moved += (x[i] - cache[1 + i]) ** 2
    moved = math.sqrt(moved)
    if shaft:
        m1 = 0.0
        for i in range(3):
            m1 += (p1[i] - cache[4 + i]) ** 2
        moved = max(moved, math.sqrt(m1))
    return moved < cache[7] - r


@njit(cache=True, inline="always")
def side_of(F, face_edges, en, vn, R, f, reg, j, vx, vy, vz):  # type: ignore[no-untyped-def]
    """<v, n> for v = x - c (c the closest point of face f, record j, in region reg) and n the
    (pseudo-)normal there: the face's normal, the edge's or the vertex's angle-weighted one
    (< 0: x is beyond the surface)."""
    if reg == 0:
        px, py, pz = R[j, 9], R[j, 10], R[j, 11]
    elif reg <= 3:
        vtx = F[f, reg - 1]
        px, py, pz = vn[vtx, 0], vn[vtx, 1], vn[vtx, 2]
    else:
        e = face_edges[f, reg - 4]
        px, py, pz = en[e, 0], en[e, 1], en[e, 2]
    return vx * px + vy * py + vz * pz


@njit(cache=True, inline="always")
def _order_rows(perm, cd, ck, k):  # type: ignore[no-untyped-def]
    """``perm[:k]``: the candidates in the order (distance cd, key ck), by insertion sort (k is
    at most the query's cap, small)."""
    for i in range(k):
        perm[i] = i
    for t in range(1, k):
        i = perm[t]
        u = t - 1
        while u >= 0 and (cd[perm[u]] > cd[i] or (cd[perm[u]] == cd[i] and ck[perm[u]] > ck[i])):
            perm[u + 1] = perm[u]
            u -= 1
        perm[u + 1] = i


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
    if closed and cache[0] != 0.0 and _unchanged_far(x, p1, shaft, r, cache):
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
        u = cs[i0] * L if shaft else 0.0
        h = side_of(F, face_edges, en, vn, R, cf[i0], creg[i0], cj[i0], x[0] - u * lvec[0] - cq[i0, 0],
                    x[1] - u * lvec[1] - cq[i0, 1], x[2] - u * lvec[2] - cq[i0, 2])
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
    _order_rows(perm, cd, ck, k)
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


#: a row is also covered by a kept one whose |D| is smaller by at least this length times the
#: difference of their unit normals (m): a step of less than it (1 m/s at 1 kHz) cannot bring
#: the covered feature nearer than the kept one's bound (docs/anatomy.md)
COVER_M = 1e-3


@njit(cache=True)
def select_rows(nr, out_D, out_n, m, sel, used, order):  # type: ignore[no-untyped-def]
    """The rows that fill m slots when there are more (nr > m): for the narrowest cone of
    ``CONE_COS`` for which it gives at most m, the rows in the order (|D|, row) skipping each
    covered by one already kept (its normal within the cone of the kept one's, or its |D|
    larger by ``COVER_M`` |n - n_kept| or more); then the nearest others up to m. Every row
    left out has a kept row at most as far that covers it: every direction of approach keeps
    its nearest row (docs/anatomy.md). Into sel (m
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
                dot = out_n[j, 0] * out_n[k, 0] + out_n[j, 1] * out_n[k, 1] + out_n[j, 2] * out_n[k, 2]
                # |n_j - n_k| = sqrt(2 - 2 dot); covered within the cone, or far enough behind
                if dot > c or abs(out_D[j]) - abs(out_D[k]) >= COVER_M * math.sqrt(max(0.0, 2.0 - 2.0 * dot)):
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
