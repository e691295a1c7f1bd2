"""The MuJoCo scene: same kinematics as the controller, anatomy meshes, distance queries."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from vfkit.errors import ConfigError
from vfkit.mjscene import build_scene, load_mesh
from vfkit.workspace import build_workspace


@pytest.fixture(scope="module")
def ws():
    return build_workspace()


@pytest.fixture(scope="module")
def scene(ws):
    return build_scene(ws)


def test_tooltip_sites_match_controller_kinematics(ws, scene):
    rng = np.random.default_rng(1234)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 12)
        tips = scene.tooltips(q)
        for i, robot in enumerate(ws.robots):
            st = robot.state(q[6 * i : 6 * i + 6])
            assert np.linalg.norm(tips[i] - st.t) < 1e-9
            # the shaft geom runs along the same line, from the flange to the tooltip
            g = scene.shaft_geoms[i]
            axis = scene.data.geom_xmat[g].reshape(3, 3)[:, 2]
            assert abs(abs(axis @ st.l) - 1.0) < 1e-12
            assert np.linalg.norm(scene.data.geom_xpos[g] - 0.5 * (st.t + st.shaft_start)) < 1e-9


def test_parametric_thorax_has_ports_and_clear_start(ws, scene):
    m = scene.model
    assert any(n.startswith("rib_") for n in scene.geom_names)
    assert any(n.startswith("wall_") for n in scene.geom_names)
    for i in range(2):
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"entry_{i + 1}")
        assert np.allclose(m.geom_pos[gid], ws.entry_points[i])
    res = scene.anatomy_distances(ws.q0)
    assert not res.collision
    assert np.all(res.distance_m > 0.0)


def test_distance_is_exact_against_brute_force(ws, scene):
    rng = np.random.default_rng(7)
    fromto = np.zeros(6)
    for _ in range(5):
        q = ws.q0 + rng.normal(0.0, 0.02, 12)
        res = scene.anatomy_distances(q, distmax_m=0.05)
        for i, gs in enumerate(scene.shaft_geoms):
            brute = min(
                mujoco.mj_geomDistance(scene.model, scene.data, gs, int(g), 0.05, fromto)
                for g in scene.anatomy_geoms
            )
            assert res.distance_m[i] == pytest.approx(brute, abs=1e-12)


def test_collision_flag_when_a_shaft_hits_the_anatomy(ws, scene):
    # pivoting the arms away from their entry points sooner or later drives a shaft into a rib
    # or the wall: the flag is set exactly when a distance is negative
    rng = np.random.default_rng(3)
    found = False
    for _ in range(200):
        res = scene.anatomy_distances(ws.q0 + rng.normal(0.0, 0.03, 12))
        assert res.collision == bool(np.any(res.distance_m < 0))
        found |= res.collision
    assert found


def _plate_obj(path: Path, center: np.ndarray, half: float) -> None:
    c = center
    v = [c + [-half, -half, 0], c + [half, -half, 0], c + [half, half, 0], c + [-half, half, 0]]
    lines = [f"v {p[0]:.9f} {p[1]:.9f} {p[2]:.9f}" for p in v] + ["f 1 2 3", "f 1 3 4"]
    path.write_text("\n".join(lines) + "\n")


def test_anatomy_mesh_file_distance(ws, tmp_path):
    # a 20 mm plate (in mm units) 6 mm below R1's tooltip, horizontal
    tip = ws.robots[0].state(ws.q0[:6]).t
    obj = tmp_path / "plate.obj"
    _plate_obj(obj, (tip + [0.0, 0.0, -0.006]) * 1e3, 10.0)
    verts, faces = load_mesh(obj, units="mm")
    assert faces.shape == (2, 3)
    assert np.allclose(verts[:, 2], tip[2] - 0.006, atol=1e-9)
    sc = build_scene(ws, anatomy_mesh=obj, mesh_units="mm")
    assert "anatomy_visual" in sc.geom_names
    res = sc.anatomy_distances(ws.q0)
    # R1's shaft points down-ward to its tooltip: the tooltip is its closest point
    expected = 0.006 - 0.5 * ws.robots[0].instrument.diameter_m - 1e-5
    assert res.distance_m[0] == pytest.approx(expected, abs=2e-5)
    assert not res.collision


def test_stl_mesh_and_bad_files(ws, tmp_path):
    import struct

    stl = tmp_path / "tri.stl"
    tri = np.array([[0.0, 0.0, -0.02], [0.02, 0.0, -0.02], [0.0, 0.02, -0.02]])
    with stl.open("wb") as fh:
        fh.write(b"\0" * 80 + struct.pack("<I", 1))
        fh.write(struct.pack("<12fH", 0, 0, 1, *tri.ravel(), 0))
    sc = build_scene(ws, anatomy_mesh=stl)
    assert np.all(np.isfinite(sc.anatomy_distances(ws.q0).distance_m))
    with pytest.raises(ConfigError, match="anatomy_mesh"):
        build_scene(ws, anatomy_mesh=tmp_path / "missing.obj")
    with pytest.raises(ConfigError, match="anatomy_mesh"):
        build_scene(ws, anatomy_mesh=tmp_path / "x.ply")
