"""Serial chains of any kind (vfkit.chain) against Pinocchio, an independent implementation:
the tool frame's pose, its translation Jacobian and its rotation Jacobian (LOCAL_WORLD_ALIGNED)
agree to 1e-12 at 10^4 seeded random configurations for a UR5 and a Panda (URDF files in
examples/robots), the VS050 as a URDF equivalent of its DH table and the dVRK PSM from its
published modified-DH parameters; the VS050 chain gives today's DH kernel state; the
reference path (dqrobotics products) agrees with the compiled one."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from vfkit.chain import (
    Chain,
    ChainKinematics,
    chain_kinematics,
    dq_from_matrix,
    dq_mul,
)
from vfkit.errors import ConfigError
from vfkit.robots import VS050_DH

DATA = Path(__file__).parent.parent / "examples" / "robots"
L = 0.25  # instrument length along the flange z axis
N_CONFIGS = 10_000
TOL = 1e-12

#: the dVRK PSM (large needle driver), modified DH (alpha_{j-1}, a_{j-1}, theta_j, d_j):
#: sawIntuitiveResearchKit share/kinematic/psm.json; rows theta, d, a, alpha, type
PSM_MDH = np.array([
    [math.pi / 2, -math.pi / 2, 0.0, 0.0, -math.pi / 2, -math.pi / 2],
    [0.0, 0.0, -0.4318, 0.4162, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0091],
    [math.pi / 2, -math.pi / 2, math.pi / 2, 0.0, -math.pi / 2, -math.pi / 2],
    [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
])


def _state(chain: Chain, q: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
    n = chain.n
    S = np.zeros(20 + 13 * n)
    work = np.zeros((n + 4, 8))
    b = np.array([1.0, 0, 0, 0, 0, 0, 0, 0]) if base is None else base
    chain_kinematics(chain.packed(), n, b, L, q, S, work)
    return S


def _rot(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (k x 3 x 3) of unit quaternions (k x 4)."""
    w, x, y, z = r.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def _omega(S: np.ndarray, n: int) -> np.ndarray:
    """The angular-velocity Jacobians 2 vec(J_r r*) from states S (k x size): k x 3 x n."""
    r = S[:, 0:4]
    K = S[:, 20:].reshape(len(S), 13, n)
    a0, a1, a2, a3 = (K[:, 9 + i, :] for i in range(4))
    b0, b1, b2, b3 = (r[:, 0:1], -r[:, 1:2], -r[:, 2:3], -r[:, 3:4])
    return 2.0 * np.stack((
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    ), axis=1)


def _compare(chain: Chain, model, fid: int, sample, n_configs: int = N_CONFIGS) -> float:  # type: ignore[no-untyped-def]
    """Worst difference over n_configs seeded configurations (pose, J_t, J_omega)."""
    data = model.createData()
    rng = np.random.default_rng(7)
    n = chain.n
    S = np.zeros((n_configs, 20 + 13 * n))
    t_pin = np.zeros((n_configs, 3))
    R_pin = np.zeros((n_configs, 3, 3))
    J_pin = np.zeros((n_configs, 6, n))
    work = np.zeros((n + 4, 8))
    ch = chain.packed()
    base = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for k in range(n_configs):
        q = sample(rng)
        chain_kinematics(ch, n, base, L, q, S[k], work)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        M = data.oMf[fid]
        t_pin[k], R_pin[k] = M.translation, M.rotation
        J_pin[k] = pin.computeFrameJacobian(model, data, q, fid, frame)
    K = S[:, 20:].reshape(n_configs, 13, n)
    return max(
        float(np.abs(S[:, 8:11] - t_pin).max()),
        float(np.abs(_rot(S[:, 0:4]) - R_pin).max()),
        float(np.abs(K[:, 0:3] - J_pin[:, :3]).max()),
        float(np.abs(_omega(S, n) - J_pin[:, 3:]).max()),
    )


def _tool_frame(model, link: str) -> int:  # type: ignore[no-untyped-def]
    f = model.frames[model.getFrameId(link)]
    place = f.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, L]))
    return model.addFrame(pin.Frame("vfkit_tool", f.parentJoint, model.getFrameId(link), place, pin.FrameType.OP_FRAME))


def _uniform(lo: np.ndarray, hi: np.ndarray):  # type: ignore[no-untyped-def]
    return lambda rng: rng.uniform(lo, hi)


@pytest.mark.parametrize(("urdf", "base", "tip"), [("ur5.urdf", "base_link", "tool0"), ("panda.urdf", "panda_link0", "panda_link8")])
def test_urdf_chain_agrees_with_pinocchio(urdf: str, base: str, tip: str) -> None:
    chain = Chain.from_urdf(DATA / urdf, base_link=base, tip_link=tip)
    model = pin.buildModelFromUrdf(str(DATA / urdf))
    if urdf == "panda.urdf":  # the arm only: the fingers locked at 0
        keep = [model.getJointId(f"panda_finger_joint{i}") for i in (1, 2)]
        model = pin.buildReducedModel(model, keep, pin.neutral(model))
    assert model.nq == chain.n == (6 if urdf == "ur5.urdf" else 7)
    fid = _tool_frame(model, tip)
    lo, hi = np.asarray(chain.q_min), np.asarray(chain.q_max)
    assert np.allclose(lo, model.lowerPositionLimit) and np.allclose(hi, model.upperPositionLimit)
    assert _compare(chain, model, fid, _uniform(lo, hi)) < TOL


def _dh_urdf(dh: np.ndarray, path: Path) -> None:
    """A URDF equivalent of a standard DH table (what a user of a DH robot would write)."""
    def rpy(R: np.ndarray) -> tuple[float, float, float]:
        return (math.atan2(R[2, 1], R[2, 2]), math.asin(-R[2, 0]), math.atan2(R[1, 0], R[0, 0]))

    lines = ['<?xml version="1.0"?>', '<robot name="dh">', '  <link name="base"/>']
    T = np.eye(4)
    prev = "base"
    for i in range(dh.shape[1]):
        th, d, a, al, _ = dh[:, i]
        Rz = np.array([[math.cos(th), -math.sin(th), 0, 0], [math.sin(th), math.cos(th), 0, 0], [0, 0, 1, d], [0, 0, 0, 1]])
        O = T @ Rz  # the previous joint's Tx(a) Rx(alpha), then Rz(theta) Tz(d)
        x, y, z = (float(v) for v in O[:3, 3])
        r = tuple(float(v) for v in rpy(O[:3, :3]))
        lines += [
            f'  <link name="l{i + 1}"/>',
            f'  <joint name="j{i + 1}" type="revolute"><parent link="{prev}"/><child link="l{i + 1}"/>'
            f'<origin xyz="{x!r} {y!r} {z!r}" rpy="{r[0]!r} {r[1]!r} {r[2]!r}"/><axis xyz="0 0 1"/>'
            '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>',
        ]
        T = np.array([[1, 0, 0, a], [0, math.cos(al), -math.sin(al), 0], [0, math.sin(al), math.cos(al), 0], [0, 0, 0, 1.0]])
        prev = f"l{i + 1}"
    x, y, z = (float(v) for v in T[:3, 3])
    r = tuple(float(v) for v in rpy(T[:3, :3]))
    lines += ['  <link name="flange"/>', f'  <joint name="flange_joint" type="fixed"><parent link="{prev}"/><child link="flange"/>'
              f'<origin xyz="{x!r} {y!r} {z!r}" rpy="{r[0]!r} {r[1]!r} {r[2]!r}"/></joint>', '</robot>']
    path.write_text("\n".join(lines) + "\n")


def test_vs050_as_urdf_agrees_with_pinocchio_and_with_its_dh_table(tmp_path: Path) -> None:
    from vfkit import kernel as kn

    _dh_urdf(VS050_DH, tmp_path / "vs050.urdf")
    chain = Chain.from_urdf(tmp_path / "vs050.urdf", base_link="base", tip_link="flange")
    model = pin.buildModelFromUrdf(str(tmp_path / "vs050.urdf"))
    fid = _tool_frame(model, "flange")
    sample = _uniform(np.full(6, -3.0), np.full(6, 3.0))
    assert _compare(chain, model, fid, sample) < TOL
    # the URDF chain, the DH chain and today's DH kernel give the same state
    dh_chain = Chain.from_dh(VS050_DH)
    rng = np.random.default_rng(3)
    base = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
    for _ in range(2000):
        q = sample(rng)
        S_dh = np.zeros(20 + 13 * 6)
        kn.arm_kinematics(VS050_DH, 6, base, L, q, S_dh, np.zeros((6 + kn.WORK_EXTRA, 8)))
        for S in (_state(chain, q), _state(dh_chain, q)):
            # the same pose up to the sign of its dual quaternion (the URDF's origins are
            # written with w >= 0), and with it the rotation rows of K
            sign = 1.0 if float(S[:4] @ S_dh[:4]) > 0 else -1.0
            K, K_dh = S[20:].reshape(13, 6), S_dh[20:].reshape(13, 6)
            assert np.abs(sign * S[:8] - S_dh[:8]).max() < TOL
            assert np.abs(S[8:20] - S_dh[8:20]).max() < TOL
            assert np.abs(K[:9] - K_dh[:9]).max() < TOL
            assert np.abs(sign * K[9:] - K_dh[9:]).max() < TOL


def _psm_pinocchio(mdh: np.ndarray):  # type: ignore[no-untyped-def]
    """The PSM as a Pinocchio model built joint by joint from its MDH rows (Pinocchio's own
    SE3 algebra, not vfkit's)."""
    model = pin.Model()
    parent = 0
    for i in range(mdh.shape[1]):
        th, d, a, al, kind = mdh[:, i]
        place = (
            pin.SE3(pin.utils.rotate("x", al), np.zeros(3)) * pin.SE3(np.eye(3), np.array([a, 0.0, 0.0]))
            * pin.SE3(pin.utils.rotate("z", th), np.zeros(3)) * pin.SE3(np.eye(3), np.array([0.0, 0.0, d]))
        )
        jm = pin.JointModelPZ() if kind == 1.0 else pin.JointModelRZ()
        parent = model.addJoint(parent, jm, place, f"j{i + 1}")
    tool = pin.SE3(np.eye(3), np.array([0.0, 0.0, L]))
    fid = model.addFrame(pin.Frame("vfkit_tool", parent, 0, tool, pin.FrameType.OP_FRAME))
    return model, fid


def test_psm_from_modified_dh_agrees_with_pinocchio_and_dqrobotics() -> None:
    from dqrobotics import E_, k_
    from dqrobotics.robot_modeling import DQ_SerialManipulatorMDH

    chain = Chain.from_mdh(PSM_MDH)
    assert list(chain.prismatic) == [False, False, True, False, False, False]
    model, fid = _psm_pinocchio(PSM_MDH)
    lo = np.array([-1.5, -0.8, 0.0, -3.0, -1.5, -1.5])
    hi = np.array([1.5, 0.8, 0.24, 3.0, 1.5, 1.5])
    assert _compare(chain, model, fid, _uniform(lo, hi)) < TOL
    # dqrobotics' own modified-DH model (the reference path's kind of oracle)
    kin = DQ_SerialManipulatorMDH(PSM_MDH)
    kin.set_effector(1 + E_ * 0.5 * L * k_)
    ref = ChainKinematics(chain, 1 + 0 * E_, L)
    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.uniform(lo, hi)
        x = np.asarray(kin.fkm(q).vec8())
        S = _state(chain, q)
        assert min(np.abs(x - S[:8]).max(), np.abs(x + S[:8]).max()) < TOL
        J_dq = np.asarray(kin.pose_jacobian(q))
        J_ref = ref.pose_jacobian(q)
        sign = 1.0 if np.abs(x - S[:8]).max() < TOL else -1.0
        assert np.abs(J_dq - sign * J_ref).max() < 1e-11
        assert np.abs(np.asarray(ref.fkm(q).vec8()) - sign * x).max() < TOL


def test_psm_tool_point_is_at_the_rcm_whatever_q() -> None:
    """The first four PSM joints (yaw, pitch, insertion, roll) with the tool frame at the
    remote centre: the shaft line always passes through the origin (the RCM) to 1e-12."""
    chain = Chain.from_mdh(PSM_MDH[:, :4])
    rng = np.random.default_rng(1)
    for _ in range(2000):
        q = rng.uniform([-1.5, -0.8, 0.05, -3.0], [1.5, 0.8, 0.24, 3.0])
        S = _state(chain, q)
        t, l_ = S[8:11], S[11:14]
        d = t - (t @ l_) * l_  # the origin's distance from the shaft line
        assert np.abs(d).max() < 1e-12


def test_reference_kinematics_agree_with_the_compiled_chain() -> None:
    chain = Chain.from_urdf(DATA / "panda.urdf", base_link="panda_link0", tip_link="panda_link8")
    from dqrobotics import DQ

    base = dq_mul(dq_from_matrix(np.array([[0, -1, 0, 0.3], [1, 0, 0, -0.2], [0, 0, 1, 0.1], [0, 0, 0, 1.0]])), np.array([1.0, 0, 0, 0, 0, 0, 0, 0]))
    ref = ChainKinematics(chain, DQ(base), L)
    rng = np.random.default_rng(2)
    for _ in range(300):
        q = rng.uniform(chain.q_min, chain.q_max)
        S = _state(chain, q, base)
        x = np.asarray(ref.fkm(q).vec8())
        assert np.abs(x - S[:8]).max() < TOL
        J = ref.pose_jacobian(q)
        # the rotation rows of the pose Jacobian are J_r of the state
        assert np.abs(J[:4] - S[20:].reshape(13, 7)[9:13]).max() < TOL


def _write(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "bad.urdf"
    p.write_text(f'<?xml version="1.0"?>\n<robot name="r">\n{body}\n</robot>\n')
    return p


_TWO = ('<link name="a"/><link name="b"/>'
        '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')


@pytest.mark.parametrize(("body", "base", "tip", "match"), [
    (_TWO + '<link name="c"/><joint name="j2" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0 0 0.1"/>'
     '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="j1"/></joint>',
     "a", "c", "mimic"),
    (_TWO + '<link name="c"/><joint name="j2" type="floating"><parent link="b"/><child link="c"/></joint>', "a", "c", "revolute, continuous or prismatic"),
    (_TWO, "a", "nowhere", "tip_link"),
    (_TWO + '<joint name="j2" type="revolute"><parent link="b"/><child link="zz"/><origin xyz="0 0 0.1"/>'
     '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>', "a", "b", "URDF"),
    (_TWO + '<link name="c"/><joint name="j2" type="revolute"><parent link="c"/><child link="b"/><origin xyz="0 0 0.1"/>'
     '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>', "a", "b", "URDF"),
    (_TWO.replace('xyz="0 0 0.1"', 'xyz="0 nan 0.1"'), "a", "b", r"origin element for joint \[j1\]"),
])
def test_bad_urdf_files_are_refused_with_the_element_and_the_reason(
    tmp_path: Path, body: str, base: str, tip: str, match: str
) -> None:
    p = _write(tmp_path, body)
    with pytest.raises(ConfigError, match=match) as e:
        Chain.from_urdf(p, base_link=base, tip_link=tip)
    assert str(p) in str(e.value)


def test_vs050_as_a_chain_gives_todays_rows() -> None:
    """The A3 controller with both VS050s given as general chains (Chain.from_dh) builds the
    rows, bounds and objective of today's DH arms to 1e-12 at seeded configurations."""
    import dataclasses

    from vfkit.objectives import Pose
    from vfkit.presets import get_preset, make_controller
    from vfkit.workspace import build_workspace

    ws = build_workspace()
    chained = dataclasses.replace(
        ws, robots=tuple(dataclasses.replace(r, chain=Chain.from_dh(r.dh)) for r in ws.robots)
    )
    assert all(r.chain is not None and r.n == 6 for r in chained.robots)
    a, b = make_controller(get_preset("A3"), ws), make_controller(get_preset("A3"), chained)
    rng = np.random.default_rng(11)
    for _ in range(50):
        q = ws.q0 + rng.normal(0.0, 0.05, ws.q0.shape)
        targets = [Pose(s.t + rng.normal(0, 1e-3, 3), s.r) for s in a.states(ws.q0)]
        qa, qb = a.build(a.states(q), 0.01, targets), b.build(b.states(q), 0.01, targets)
        for name in ("H", "f", "W", "w", "lb", "ub"):
            x, y = getattr(qa, name), getattr(qb, name)
            assert np.abs(x - y).max() <= TOL * max(1.0, float(np.abs(x).max())), name


def _random_chain_urdf(tmp_path: Path, rng: np.random.Generator, n: int) -> tuple[Path, list[str], list[str]]:
    """A serial URDF of ``n`` revolute joints with random link and joint names (and a fixed
    flange at the end); returns the file, its link names and its joint names."""
    import string

    def name(prefix: str) -> str:
        return prefix + "".join(rng.choice(list(string.ascii_lowercase), size=int(rng.integers(3, 8))))

    links = [name("l_") for _ in range(n + 2)]
    joints = [name("j_") for _ in range(n + 1)]
    body = "".join(f'<link name="{lk}"/>' for lk in links)
    for k, jn in enumerate(joints):
        kind = "fixed" if k == n else "revolute"
        lim = '<limit lower="-1" upper="1" effort="1" velocity="1"/>' if kind == "revolute" else ""
        body += (f'<joint name="{jn}" type="{kind}"><parent link="{links[k]}"/><child link="{links[k + 1]}"/>'
                 f'<origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>{lim}</joint>')
    return _write(tmp_path, body), links, joints


@pytest.mark.parametrize("n", [3, 30])
def test_a_tip_link_must_be_a_link_and_the_refusal_lists_the_real_links(tmp_path: Path, n: int) -> None:
    """A joint's name is refused as tip_link with the link that joint moves; a name that is
    nothing of the file gets its links (all of them for a small file, the nearest for a big one),
    never a joint; every link below the base is accepted with as many joints as lie above it."""
    rng = np.random.default_rng(n)
    p, links, joints = _random_chain_urdf(tmp_path, rng, n)
    for k in rng.choice(n, size=min(n, 4), replace=False):
        with pytest.raises(ConfigError) as e:
            Chain.from_urdf(p, base_link=links[0], tip_link=joints[k])
        msg = str(e.value)
        assert f"tip_link = '{joints[k]}'" in msg
        assert f"{joints[k]} is a joint, the link it moves is {links[k + 1]}" in msg
        assert str(p) in msg
        assert not any(f"{j}," in msg or msg.endswith(j) for j in joints if j != joints[k])
        k1 = int(k) + 1
        assert Chain.from_urdf(p, base_link=links[0], tip_link=links[k1]).n == k1
    typo = links[n][:-1] + "q"
    with pytest.raises(ConfigError) as e:
        Chain.from_urdf(p, base_link=links[0], tip_link=typo)
    msg = str(e.value)
    assert f"one of its {len(links)} links" in msg
    assert links[n] in msg
    listed = msg.split("links", 1)[1]
    assert not any(j in listed for j in joints)
    if len(links) <= 24:
        assert all(lk in msg for lk in links)
