"""The MuJoCo scene builds chain arms (URDF, modified DH, prismatic joints) from the same
model as the controller: tooltip sites and instrument axes equal ``Robot.state``; the DH
VS050 scene is unchanged."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import mujoco
import numpy as np
import pytest

from vfkit.chain import Chain
from vfkit.mjscene import _arm_xml, build_mjcf, build_scene
from vfkit.robots import VS050_DH, Robot
from vfkit.workspace import build_workspace

PANDA = Path(__file__).parent.parent / "examples" / "robots" / "panda.urdf"
#: the dVRK PSM's modified DH (as tests/test_chain.py): yaw, pitch, insertion (prismatic), roll, wrist
PSM_MDH = np.array([
    [np.pi / 2, -np.pi / 2, 0.0, 0.0, -np.pi / 2, -np.pi / 2],
    [0.0, 0.0, -0.4318, 0.4162, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0091],
    [np.pi / 2, -np.pi / 2, np.pi / 2, 0.0, -np.pi / 2, -np.pi / 2],
    [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
])
PSM_LO = np.array([-1.5, -0.8, 0.0, -3.0, -1.5, -1.5])
PSM_HI = np.array([1.5, 0.8, 0.24, 3.0, 1.5, 1.5])
TOL = 1e-9


@pytest.fixture(scope="module")
def ws():
    return build_workspace()


def _panda(ws) -> Robot:
    chain = Chain.from_urdf(PANDA, base_link="panda_link0", tip_link="panda_link8")
    assert chain.q_min is not None and chain.q_max is not None
    return dataclasses.replace(
        ws.robots[0], chain=chain, q_min=np.array(chain.q_min), q_max=np.array(chain.q_max),
        q_dot_max=np.full(chain.n, 1.5),
    )


def _psm(ws) -> Robot:
    r = ws.robots[1]
    return Robot(
        "R2", r.base_position + [0.0, 0.0, 0.3], r.base_rotation, r.instrument,
        chain=Chain.from_mdh(PSM_MDH), q_min=PSM_LO, q_max=PSM_HI, q_dot_max=np.full(6, 1.0),
    )


def _with(ws, r1: Robot, r2: Robot):
    q0 = np.concatenate((0.5 * (r1.q_min + r1.q_max), 0.5 * (r2.q_min + r2.q_max)))
    return dataclasses.replace(ws, robots=(r1, r2), q0=q0)


def _check_tips(ws_c, seed: int, n: int = 20, sc=None) -> None:
    sc = build_scene(ws_c) if sc is None else sc
    n1, n2 = (r.n for r in ws_c.robots)
    assert sc.model.nq == n1 + n2
    rng = np.random.default_rng(seed)
    for _ in range(n):
        qs = [rng.uniform(r.q_min, r.q_max) for r in ws_c.robots]
        tips = sc.tooltips(np.concatenate(qs))
        for i, (robot, q) in enumerate(zip(ws_c.robots, qs)):
            st = robot.state(q)
            assert np.linalg.norm(tips[i] - st.t) < TOL
            # the tip site's frame is the flange's: its z is the instrument axis, flange -> tip
            z_site = sc.data.site_xmat[sc.tip_sites[i]].reshape(3, 3)[:, 2]
            assert np.linalg.norm(z_site - st.l) < 1e-12
            g = sc.shaft_geoms[i]
            axis = sc.data.geom_xmat[g].reshape(3, 3)[:, 2]  # a fromto capsule's z: either sense
            assert abs(abs(axis @ st.l) - 1.0) < 1e-12
            # the shaft capsule runs from the flange to the tooltip
            assert np.linalg.norm(sc.data.geom_xpos[g] - 0.5 * (st.t + st.shaft_start)) < TOL


@pytest.fixture(scope="module")
def chain_ws(ws):
    return _with(ws, _panda(ws), _psm(ws))


@pytest.fixture(scope="module")
def chain_scene(chain_ws):
    return build_scene(chain_ws)


def test_panda_and_psm_chain_arms_match_robot_state(chain_ws, chain_scene):
    assert [r.n for r in chain_ws.robots] == [7, 6]
    _check_tips(chain_ws, seed=16, sc=chain_scene)


def test_chain_joint_kinds_and_bodies(chain_ws, chain_scene):
    ws_c, sc = chain_ws, chain_scene
    m = sc.model
    kinds = [int(m.jnt_type[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"R2_q{j + 1}")]) for j in range(6)]
    slide, hinge = int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)
    assert kinds == [hinge, hinge, slide, hinge, hinge, hinge]
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "R2_q3")
    assert np.allclose(m.jnt_range[jid], [0.0, 0.24])
    for name in ("R1_flange", "R2_flange", "R1_link7", "R2_link6"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name) >= 0
    # the PSM's links along its insertion axis (its instrument's line) are drawn as thin as the
    # shaft, not as arm links through the port
    r_shaft = 0.5 * ws_c.robots[1].instrument.diameter_m
    for k in (2, 3):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"R2_link{k}_geom")
        assert m.geom_size[g, 0] == pytest.approx(1.5 * r_shaft)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "R2_rail3") >= 0
    # frames after each Panda joint agree with Robot.kinematics.fkm(q, i)
    rng = np.random.default_rng(3)
    r1 = ws_c.robots[0]
    q1 = rng.uniform(r1.q_min, r1.q_max)
    sc.set_q(np.concatenate((q1, ws_c.q0[7:])))
    for j in range(7):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"R1_link{j + 1}")
        t = np.asarray(r1.kinematics.fkm(q1, j).translation().vec3())
        assert np.linalg.norm(sc.data.xpos[b] - t) < TOL


def test_dh_arm_with_a_prismatic_row(ws):
    """A DH table with a prismatic row goes through Chain.from_dh: still Robot.state's tip."""
    dh = VS050_DH.copy()
    dh[4, 2] = 1.0  # joint 3 slides along its z
    lo, hi = ws.robots[1].q_min.copy(), ws.robots[1].q_max.copy()
    lo[2], hi[2] = -0.05, 0.1
    r2 = dataclasses.replace(ws.robots[1], dh=dh, q_min=lo, q_max=hi)
    assert list(r2.prismatic) == [False, False, True, False, False, False]
    _check_tips(_with(ws, ws.robots[0], r2), seed=5)


def test_bad_dh_type_refused(ws):
    from vfkit.errors import ConfigError

    r1 = dataclasses.replace(ws.robots[0])
    r1.dh = np.vstack((VS050_DH[:4], [[0, 0, 2, 0, 0, 0]]))  # after Robot's checks: the scene's own
    with pytest.raises(ConfigError, match="R1.dh"):
        build_mjcf(dataclasses.replace(ws, robots=(r1, ws.robots[1])))


#: sha256 of the arm MJCF of two VS050s on the fixed bases below, from scene.py before chain
#: arms existed (commit 0df7156): the DH path's output is unchanged
VS050_ARM_SHA256 = (
    "8a925153436c841758c4d8edd42f20e8f9407e1d5af5a12aba238e4a2d1a3981",
    "d02cae7330c905ed527e7bfaf7b3bb9246e66ec788dbbec6bffd34a0b87efd11",
)


def test_vs050_dh_scene_unchanged(ws):
    r1 = Robot("R1", base_position=np.array([-0.4, 0.1, -0.4]), base_rotation=np.array([0.5, 0.5, 0.5, 0.5]))
    r2 = Robot("R2", base_position=np.array([0.45, -0.05, -0.38]), base_rotation=np.array([0.0, 0.0, 0.0, 1.0]))
    w2 = dataclasses.replace(ws, robots=(r1, r2))
    for i in range(2):
        xml = _arm_xml(w2, i, link_radius_m=0.035)
        assert hashlib.sha256(xml.encode()).hexdigest() == VS050_ARM_SHA256[i]


def _inside_geoms(sc, ws_c, margin_m: float = 0.002) -> list[tuple[str, float, float]]:
    """(geom, its radius, the shaft radius of its arm) of every capsule or cylinder of an arm
    that reaches into the thorax (the ellipsoid shrunk by ``margin_m``) at the current q."""
    m, d = sc.model, sc.data
    c, ax = ws_c.thorax.center, ws_c.thorax.semi_axes - margin_m
    found = []
    for g in range(m.ngeom):
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g])) or ""
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"{body}: geom {g}"
        if not body.startswith(("R1_", "R2_")) or int(m.geom_type[g]) not in (
                int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
            continue
        z = d.geom_xmat[g].reshape(3, 3)[:, 2]
        pts = d.geom_xpos[g] + np.linspace(-1.0, 1.0, 41)[:, None] * m.geom_size[g, 1] * z
        if np.any((((pts - c) / ax) ** 2).sum(axis=1) < 1.0):
            arm = ws_c.robots[0 if name.startswith("R1_") else 1]
            found.append((name, float(m.geom_size[g, 0]), 0.5 * arm.instrument.diameter_m))
    return found


@pytest.mark.parametrize("toml", ["psm_pair.toml", "panda_vs050.toml", "ur5_vs050.toml", None])
def test_inside_the_patient_an_arm_is_only_its_thin_instrument(toml):
    """At the start pose and at seeded poses about it (the PSM's anywhere in its limits: its
    remote centre keeps the shaft in the port), nothing of an arm thicker than its instrument
    reaches into the thorax; at the start pose something of each arm (its instrument) does."""
    from vfkit.workspace import load_workspace

    ws_c = build_workspace() if toml is None else load_workspace(PANDA.parent / toml)
    sc = build_scene(ws_c)
    rng = np.random.default_rng(len(toml or ""))
    qs = [ws_c.q0]
    for _ in range(6):
        if toml == "psm_pair.toml":
            qs.append(np.concatenate([rng.uniform(r.q_min, r.q_max) for r in ws_c.robots]))
        else:
            qs.append(ws_c.q0 + rng.uniform(-0.02, 0.02, ws_c.q0.shape))
    for k, q in enumerate(qs):
        sc.set_q(q)
        inside = _inside_geoms(sc, ws_c)
        if k == 0:
            assert {n[:2] for n, _, _ in inside} == {"R1", "R2"}, inside
        thick = [(n, r, rs) for n, r, rs in inside if r > rs * (1 + 1e-9)]
        assert not thick, f"{toml}: drawn thicker than the instrument inside the patient: {thick}"
