"""The mesh keep-out on meshes a lab brings (issue 30, docs/anatomy.md "What holds").

* one geometry as a float64 OBJ (m) and a float32 binary STL (mm), placed at random up to
  0.5 m from the origin: the same plane groups, edge and vertex kinds, and the same rows (to
  float32 rounding) at seeded random points;
* the coplanarity tolerances: one plane rounded to float32 is one group, two planes at
  twice the angle tolerance, or offset by ten times the offset tolerance, are two;
* the rows are exact: their smallest distance is the brute-force distance to the mesh, a
  plane row's distance is the distance to a face of its group (no plane row off its face);
* over budget, the rows kept leave no direction of approach without its nearest row
  (seeded random row sets, near-copies of one plane among them);
* the generated suite, a short seeded version (``vfkit.safety.mesh_suite``; the full one:
  ``python -m vfkit.safety.mesh_suite``);
* the small items: a relative mesh file in a TOML, the messages, the budget counter.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from vfkit.constraints import mesh as mk
from vfkit.constraints.mesh import MeshKeepOut, TriMesh
from vfkit.constraints.mesh.generate import generate_mesh, random_rotation, write_obj, write_stl
from vfkit.errors import ConfigError
from vfkit.safety.mesh_suite import _inside, _tri_dist

MM = 1e-3


def _rows_at(con, x):
    """The rows of ``con`` with its tool point at x (mesh frame): (keys, D, n)."""
    fm, im, dims, prm, fw, iw, v = con._buffers()[:7]
    prm[mk.P_X : mk.P_X + 3] = x
    dims[mk.D_UPDATE] = 0
    z = np.zeros(0)
    nr = int(mk.mesh_step(fm, im, dims, prm, fw, iw, np.zeros((0, 1)), z, z, z))
    return v["rkey"][:nr].copy(), v["rD"][:nr].copy(), v["rn"][:nr].copy()


def _placed(seed, kind, rng):
    g = generate_mesh(seed, kind=kind, fine=bool(rng.random() < 0.5), noise=False)
    return g.placed(random_rotation(rng), rng.uniform(-0.3, 0.3, 3))


def _pair(tmp_path, g):
    a = write_obj(tmp_path / f"{g.name}.obj", g.V, g.F)
    b = write_stl(tmp_path / f"{g.name}.stl", g.V, g.F, scale=1000.0)
    kw = dict(arm=1, d_safe_m=0.002, influence_m=0.008, max_rows=16)
    return MeshKeepOut(file=str(a), **kw), MeshKeepOut(file=str(b), units="mm", **kw)


@pytest.mark.parametrize("kind", ["crease", "corner3", "pit4", "saddle", "slab", "bowl"])
def test_obj_and_stl_give_the_same_groups_kinds_and_rows(tmp_path, kind):
    rng = np.random.default_rng(zlib.crc32(kind.encode()))
    g = _placed(int(rng.integers(1000)), kind, rng)
    ca, cb = _pair(tmp_path, g)
    a, b = ca.mesh, cb.mesh
    assert a.n_faces == b.n_faces == len(g.F)
    np.testing.assert_array_equal(a.plane_group, b.plane_group)
    np.testing.assert_array_equal(a.edge_kind[a.face_edges], b.edge_kind[b.face_edges])
    np.testing.assert_array_equal(a.vertex_kind[a.F], b.vertex_kind[b.F])
    compared = 0
    for _ in range(60):
        f = g.features[int(rng.integers(len(g.features)))]
        x = f.point + f.up * rng.uniform(1 * MM, 6 * MM) + rng.normal(scale=2 * MM, size=3)
        ka, Da, na = _rows_at(ca, x)
        kb, Db, nb = _rows_at(cb, x)
        if len(ka) == ca._cap or len(kb) == cb._cap:
            continue  # the cap cut the set: near-ties at its edge may differ
        # (a feature within rounding of the influence distance may be in one set only)
        ina, inb = np.abs(Da) < 0.008 - 1e-6, np.abs(Db) < 0.008 - 1e-6
        ka, Da, na, kb, Db, nb = ka[ina], Da[ina], na[ina], kb[inb], Db[inb], nb[inb]
        assert len(ka) == len(kb), (x, len(ka), len(kb))
        for i in range(len(ka)):  # each OBJ row has the STL's row of the same kind, to rounding
            same = ((ka[i] // mk.KEY_BASE == kb // mk.KEY_BASE) & (np.abs(Db - Da[i]) < 1e-6)
                    & (np.abs(nb - na[i]).max(axis=1) < 1e-4))
            assert same.any(), (kind, i, Da[i], na[i], ka[i])
        plane = ka // mk.KEY_BASE == mk.K_PLANE
        assert set(ka[plane]) == set(kb[kb // mk.KEY_BASE == mk.K_PLANE])  # the same groups' planes
        compared += len(ka)
    assert compared > 100


def test_the_coplanarity_tolerances_are_as_stated(tmp_path):
    rng = np.random.default_rng(5)
    for trial in range(6):
        R, o = random_rotation(rng), rng.uniform(-0.3, 0.3, 3)
        # a slab: top, bottom and sides planar, each tessellated; rounded to float32 in mm
        g = generate_mesh(trial, kind="slab", fine=True, noise=False).placed(R, o)
        m = MeshKeepOut(file=str(write_stl(tmp_path / f"s{trial}.stl", g.V, g.F, scale=1000.0)), units="mm",
                        arm=1).mesh
        assert len(np.unique(m.plane_group)) == 6, trial
        tol, cmin = m._tolerances()
        assert tol == max(mk.FLAT_OFFSET_MIN_M, mk.FLAT_OFFSET_REL * np.abs(m.V).max())
        # a fold of twice the angle tolerance along x = 0 on a flat top: two planes, not one
        for ang, expect in ((2 * mk.FLAT_ANGLE_RAD, 2), (0.0, 1)):
            h = lambda X, Y, a=ang: np.tan(a) * np.maximum(X, 0.0)  # noqa: E731
            V, F = mk.generate.heightfield_box(h, np.linspace(-0.01, 0.01, 21), bottom_m=-0.005)
            t = TriMesh(V @ R.T + o, F, "fold", "outside")
            top = np.flatnonzero(t.N @ (R @ [0, 0, 1.0]) > 0.99)
            assert len(np.unique(t.plane_group[top])) == expect, (trial, ang)
        # a step of ten times the offset tolerance between two parallel halves: two planes
        step = 10 * max(mk.FLAT_OFFSET_MIN_M, mk.FLAT_OFFSET_REL * 0.35)
        V, F = mk.generate.heightfield_box(lambda X, Y: np.where(X > 0.0, step, 0.0),
                                           np.linspace(-0.01, 0.01, 21), bottom_m=-0.005)
        t = TriMesh(V @ R.T + o, F, "step", "outside")
        top = np.flatnonzero(t.N @ (R @ [0, 0, 1.0]) > 0.99)
        assert len(np.unique(t.plane_group[top])) > 1


@pytest.mark.parametrize("kind", ["crease", "corner3", "pit4", "bowl", "smooth_saddle"])
def test_the_rows_are_exact_distances_and_no_plane_row_lies_off_its_face(tmp_path, kind):
    rng = np.random.default_rng(11 + len(kind))
    g = _placed(int(rng.integers(1000)), kind, rng)
    con, _ = _pair(tmp_path, g)
    m = con.mesh
    tri = m.V[m.F]
    checked = 0
    for _ in range(80):
        f = g.features[int(rng.integers(len(g.features)))]
        x = f.point + f.up * rng.uniform(0.5 * MM, 6 * MM) + rng.normal(scale=2 * MM, size=3)
        keys, D, n = _rows_at(con, x)
        true = float(_tri_dist(x[None], tri)[0])
        if len(keys) == 0 or true > 0.0079 or _inside(x, tri):
            continue
        assert abs(D.min() - true) < 1e-9, (kind, D.min(), true)
        assert (D >= true - 1e-9).all()  # every row is a distance to a part of the mesh
        for k, d, nk in zip(keys, D, n):
            g0 = k % mk.KEY_BASE
            if k // mk.KEY_BASE != mk.K_PLANE or nk @ m.group_normal[g0] < 1 - 1e-12:
                continue  # (a flat edge's or vertex's distance row under its plane's key)
            group = np.flatnonzero(m.plane_group == g0)
            assert abs(d - _tri_dist(x[None], tri[group])[0]) < 1e-9, (kind, d)
            checked += 1
    assert checked > 20


def _covers(k, j, D, n, c):
    """Kept row k covers row j: at most as far, and within the cone c or far enough behind."""
    return abs(D[k]) <= abs(D[j]) and (n[j] @ n[k] > c or abs(D[j]) - abs(D[k])
                                       >= mk.COVER_M * np.linalg.norm(n[j] - n[k]) - 1e-15)


def _greedy_count(order, D, n, c):
    kept = []
    for j in order:
        if not any(_covers(k, j, D, n, c) for k in kept):
            kept.append(j)
    return len(kept)


def test_over_budget_every_direction_keeps_its_nearest_row():
    rng = np.random.default_rng(2)
    for trial in range(300):
        m = int(rng.integers(1, 9))
        nr = int(rng.integers(m + 1, 40))
        base = rng.normal(size=(int(rng.integers(1, 6)), 3))
        n = base[rng.integers(len(base), size=nr)] + rng.normal(scale=10 ** rng.uniform(-6, -0.5), size=(nr, 3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        D = rng.uniform(-1e-3, 8e-3, nr)
        sel = np.zeros(m, dtype=np.int64)
        ns = mk.select_rows(nr, D, n, m, sel, np.zeros(nr, dtype=np.bool_), np.zeros(nr, dtype=np.int64))
        assert ns == m and len(set(sel.tolist())) == m
        order = np.argsort(np.abs(D), kind="stable")
        cone = next((c for c in mk.CONE_COS if _greedy_count(order, D, n, c) <= m), None)
        for j in set(range(nr)) - set(sel.tolist()):
            if cone is None:
                continue
            assert any(_covers(k, j, D, n, cone) for k in sel), (trial, j)
    # six copies of one plane nearer than a second plane: the second keeps a slot
    n = np.array([[0, 0, 1.0]] * 6 + [[1.0, 0, 0]])
    n[:6] += 1e-7 * rng.normal(size=(6, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    D = np.array([1.0, 1.01, 1.02, 1.03, 1.04, 1.05, 1.06]) * 1e-3
    sel = np.zeros(6, dtype=np.int64)
    mk.select_rows(7, D, n, 6, sel, np.zeros(7, dtype=np.bool_), np.zeros(7, dtype=np.int64))
    assert 6 in sel and 0 in sel


def test_the_generated_suite_short():
    from vfkit.safety.mesh_suite import run_suite

    # a crease (STL) and a pyramid pit (OBJ), two drives each
    summary, drives = run_suite(meshes=0, drives=2, seeds=[8, 3])
    print(summary)
    assert summary["drives"] >= 3 and summary["stl_drives"] >= 1
    assert summary["drives_crossing_beyond_0.05mm"] == 0
    assert summary["worst_margin_mm"] >= -0.05
    assert summary["qp_failures"] == 0
    assert summary["reach_targets"] >= 2
    assert summary["reached_within_0.1mm"] == summary["reach_targets"]


def test_a_relative_mesh_file_is_taken_from_the_toml_folder(tmp_path, monkeypatch):
    from vfkit.presets import load_presets

    g = generate_mesh(8, kind="crease")
    (tmp_path / "cfg").mkdir()
    write_stl(tmp_path / "cfg" / "rib.stl", g.V, g.F, scale=1000.0)
    toml = tmp_path / "cfg" / "mine.toml"
    toml.write_text('[MINE]\nbase = "A1"\n[[MINE.constraints]]\ntype = "mesh"\nfile = "rib.stl"\n'
                    'units = "mm"\narm = 2\nd_safe_mm = 2.0\n')
    monkeypatch.chdir(tmp_path)  # not the TOML's folder
    spec = dict(load_presets(toml)["MINE"].constraints[0])
    assert spec["file"] == str(tmp_path / "cfg" / "rib.stl")


def test_mesh_messages_name_the_key_and_the_file(tmp_path):
    g = generate_mesh(8, kind="crease")
    F = g.F.copy()
    F[3] = F[3, [0, 2, 1]]  # a flipped face
    flipped = write_obj(tmp_path / "bad_flipped.obj", g.V, F)
    with pytest.raises(ConfigError, match=r"mesh\.file = '.*bad_flipped\.obj'.*inconsistent winding"):
        MeshKeepOut(file=str(flipped), arm=1)
    open_mesh = write_obj(tmp_path / "open.obj", g.V, g.F[:-5])
    with pytest.raises(ConfigError, match=r"mesh\.side = 'outside'.*open\.obj is open"):
        MeshKeepOut(file=str(open_mesh), arm=1)
    (tmp_path / "rib.ply").write_text("ply\n")
    with pytest.raises(ConfigError, match=r"mesh\.file = '.*rib\.ply'"):
        MeshKeepOut(file=str(tmp_path / "rib.ply"), arm=1)
    with pytest.raises(ConfigError, match=r"mesh\.units = 'cm'"):
        MeshKeepOut(file=str(open_mesh), arm=1, units="cm")
    V = np.vstack([g.V, g.V[:1]])
    F2 = np.vstack([g.F, [[0, 1, len(V) - 1]]])  # a zero-area face (a repeated vertex)
    m = TriMesh(V, F2, "degenerate", "outside")
    assert m.report.degenerate_faces == 1


def test_the_budget_counter_counts_steps_over_max_rows(tmp_path):
    from vfkit.controller import OPTIMAL
    from vfkit.objectives import Pose
    from vfkit.presets import get_preset, make_controller
    from vfkit.workspace import build_workspace

    ws = build_workspace()
    s = ws.robots[1].state(ws.q0[6:])
    g = generate_mesh(5, kind="bowl", noise=True)  # curved and noisy: many rows near its bottom
    f = g.features[0]
    path = write_obj(tmp_path / "bowl.obj", g.V + (s.t - f.point - 2.5 * MM * f.up), g.F)
    con = MeshKeepOut(file=str(path), arm=1, d_safe_m=0.002, influence_m=0.008, max_rows=2)
    ctrl = make_controller(get_preset("A1"), ws, extra_constraints=[con])
    q = ws.q0.copy()
    hold = [Pose(x.t.copy(), x.r.copy()) for x in ctrl.states(q)]
    for k in range(20):
        res = ctrl.step(q, k * 1e-3, hold)
        assert res.status == OPTIMAL
        q = q + 1e-3 * res.q_dot
    assert con.budget_hits == 20
    assert res.row_budget_hits == 20


def test_the_anatomy_clearance_is_the_signed_brute_force_distance():
    from vfkit.constraints.mesh import mesh_clearance
    from vfkit.safety.mesh_suite import _shaft_points

    rng = np.random.default_rng(8)
    g = _placed(3, "pit4", rng)
    m = TriMesh(g.V, g.F, "pit", "outside")
    tri = m.V[m.F]
    P = g.V.mean(axis=0) + rng.normal(scale=0.012, size=(300, 3))
    c = mesh_clearance(m, P)
    true = _tri_dist(P, tri) * np.array([-1.0 if _inside(p, tri) else 1.0 for p in P])
    np.testing.assert_allclose(c, true, atol=1e-12)
    assert (c < 0).sum() > 20 and (c > 0).sum() > 20
    port = g.V.mean(axis=0) + np.array([0.0, 0.0, 0.3])
    segs = [p for p, d in zip(P, true) if d > 0][:40]
    cs = mesh_clearance(m, np.array(segs), np.array([(p - port) / np.linalg.norm(p - port) for p in segs]),
                        np.full(len(segs), 0.04))
    sampled = np.array([_tri_dist(_shaft_points(p, port), tri).min() for p in segs])
    assert (cs <= sampled + 1e-12).all() and (cs >= sampled - 0.26e-3).all()  # 0.5 mm samples
