"""Serial chains of any kind: per joint a fixed transform and an axis, revolute or prismatic
(URDF semantics, which cover standard and modified DH), then a fixed end transform to the
flange, where the straight instrument is mounted along the flange z axis (docs/robots.md).

The pose of the instrument tip is

    x = B (O_1 M_1(q_1)) (O_2 M_2(q_2)) ... (O_n M_n(q_n)) E (1 + eps L/2 k)

with B the arm's base in the world, O_j the joint's fixed origin (its parent frame to the
joint frame at q_j = 0), M_j the motion about or along the unit axis a_j of the joint frame
(rotation cos(q/2) + sin(q/2) a, or translation 1 + eps q/2 a), E the end transform and L
the instrument length. Three implementations, each the check of the others:

- ``chain_kinematics``: compiled (numba), the state buffer of ``vfkit.kernel`` with the
  geometric Jacobian (axis w and origin p of each joint in the world);
- ``ChainKinematics``: dqrobotics ``DQ`` products and the pose Jacobian by the product rule
  (d x / d q_j = prefix_j dM_j suffix_j), the reference path of ``vfkit.robots.Robot``;
- Pinocchio, in the tests only (``tests/test_chain.py``).

Chains come from a standard DH table (``Chain.from_dh``, the same numbers as
``DQ_SerialManipulatorDH``), a modified (Craig) DH table (``Chain.from_mdh``) or a URDF file
(``Chain.from_urdf``, parsed by Pinocchio).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from vfkit.errors import ConfigError
from vfkit.quat import Array

#: per joint row of the packed chain: origin vec8, axis (3), kind (0 revolute, 1 prismatic)
CH_ORIGIN, CH_AXIS, CH_KIND = 0, 8, 11
CH_WIDTH = 12
REVOLUTE, PRISMATIC = 0, 1


# -- dual quaternions as vec8 (plain numpy; the set-up, not the step) -------------------------
def _qmul(a: Array, b: Array) -> Array:
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return np.array([
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    ])


def dq_mul(x: Array, y: Array) -> Array:
    """x y for vec8 dual quaternions."""
    return np.concatenate((_qmul(x[:4], y[:4]), _qmul(x[:4], y[4:]) + _qmul(x[4:], y[:4])))


def dq_rotation(axis: Array, angle: float) -> Array:
    """A rotation by ``angle`` about the unit ``axis`` as vec8."""
    a = np.asarray(axis, dtype=np.float64)
    h = 0.5 * angle
    return np.array([math.cos(h), *(math.sin(h) * a), 0.0, 0.0, 0.0, 0.0])


def dq_translation(v: Array) -> Array:
    """A translation by ``v`` (m) as vec8."""
    v = np.asarray(v, dtype=np.float64)
    return np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]])


_X, _Z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
_IDENTITY = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _chain_dq(*parts: Array) -> Array:
    out = np.array(_IDENTITY)
    for p in parts:
        out = dq_mul(out, p)
    return out


def dq_from_matrix(T: Array) -> Array:
    """The unit dual quaternion (vec8, w >= 0) of a 4 x 4 homogeneous transform."""
    R = np.asarray(T, dtype=np.float64)[:3, :3]
    t = np.asarray(T, dtype=np.float64)[:3, 3]
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        r = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        r = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        r = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        r = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    rq = np.array(r)
    rq = rq / math.sqrt(float((rq * rq).sum()))
    if rq[0] < 0.0:
        rq = -rq
    d = 0.5 * _qmul(np.array([0.0, *t]), rq)
    return np.concatenate((rq, d))


# -- the model -------------------------------------------------------------------------------
@dataclass(frozen=True)
class ChainJoint:
    """One joint: ``origin`` (vec8: parent frame -> joint frame at q = 0), the unit ``axis`` in
    the joint frame, revolute (rad) or ``prismatic`` (m)."""

    name: str
    origin: tuple[float, ...]
    axis: tuple[float, float, float]
    prismatic: bool = False


@dataclass(frozen=True)
class Chain:
    """A serial chain: its joints, the ``end`` transform (last joint frame -> flange, vec8)
    and, where the source gives them, joint limits (rad or m)."""

    joints: tuple[ChainJoint, ...]
    end: tuple[float, ...] = _IDENTITY
    q_min: tuple[float, ...] | None = None
    q_max: tuple[float, ...] | None = None
    q_dot_max: tuple[float, ...] | None = None
    source: str = ""
    _packed: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.joints:
            raise ConfigError(f"{self.source or 'chain'}.joints", 0, "at least one joint")
        for j in self.joints:
            o = np.asarray(j.origin, dtype=np.float64)
            a = np.asarray(j.axis, dtype=np.float64)
            if o.shape != (8,) or a.shape != (3,) or not (np.isfinite(o).all() and np.isfinite(a).all()):
                raise ConfigError(f"{self.source or 'chain'}.{j.name}", j, "a finite origin (8) and axis (3)")
            if abs(float(np.sqrt((a * a).sum())) - 1.0) > 1e-9:
                raise ConfigError(f"{self.source or 'chain'}.{j.name}.axis", a.tolist(), "a unit vector")
            if abs(float(np.sqrt((o[:4] * o[:4]).sum())) - 1.0) > 1e-9:
                raise ConfigError(
                    f"{self.source or 'chain'}.{j.name}.origin", o.tolist(), "a unit dual quaternion"
                )
        e = np.asarray(self.end, dtype=np.float64)
        if e.shape != (8,) or not np.isfinite(e).all():
            raise ConfigError(f"{self.source or 'chain'}.end", self.end, "a finite vec8")
        packed = np.zeros((len(self.joints) + 1, CH_WIDTH))
        for i, j in enumerate(self.joints):
            packed[i, CH_ORIGIN : CH_ORIGIN + 8] = j.origin
            packed[i, CH_AXIS : CH_AXIS + 3] = j.axis
            packed[i, CH_KIND] = PRISMATIC if j.prismatic else REVOLUTE
        packed[len(self.joints), 0:8] = self.end
        object.__setattr__(self, "_packed", packed)

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def prismatic(self) -> Array:
        """Per joint: True for a prismatic joint (its q in m)."""
        return np.array([j.prismatic for j in self.joints], dtype=bool)

    def packed(self, njmax: int | None = None) -> Array:
        """(njmax + 1) x CH_WIDTH: the joints' rows, then the end transform's (row n)."""
        n = self.n
        njmax = n if njmax is None else njmax
        out = np.zeros((njmax + 1, CH_WIDTH))
        out[:n] = self._packed[:n]
        out[n] = self._packed[n]
        return out

    # -- sources ---------------------------------------------------------------------------
    @classmethod
    def from_dh(cls, dh: Array, *, source: str = "dh") -> Chain:
        """A standard DH table (5 x n: theta, d, a, alpha, type 0 revolute / 1 prismatic), as
        dqrobotics' DQ_SerialManipulatorDH: A_j = Rz(theta_j) Tz(d_j) Tx(a_j) Rx(alpha_j),
        q_j added to theta_j (revolute) or d_j (prismatic)."""
        dh = np.asarray(dh, dtype=np.float64)
        if dh.ndim != 2 or dh.shape[0] != 5 or dh.shape[1] < 1 or not np.isfinite(dh).all():
            raise ConfigError(source, dh.shape, "a finite 5 x n standard DH table (theta, d, a, alpha, type)")
        joints = []
        prev = np.array(_IDENTITY)  # Tx(a_{j-1}) Rx(alpha_{j-1}) of the previous joint
        for i in range(dh.shape[1]):
            th, d, a, al, kind = dh[:, i]
            pris = _kind(kind, f"{source}[type][{i}]")
            # revolute: Rz(theta) Rz(q) Tz(d) = Rz(theta) Tz(d) Rz(q); prismatic: Rz(theta) Tz(d) Tz(q)
            origin = _chain_dq(prev, dq_rotation(_Z, th), dq_translation(d * _Z))
            joints.append(ChainJoint(f"joint{i + 1}", tuple(origin), (0.0, 0.0, 1.0), pris))
            prev = _chain_dq(dq_translation(a * _X), dq_rotation(_X, al))
        return cls(tuple(joints), tuple(prev), source=source)

    @classmethod
    def from_mdh(cls, mdh: Array, *, source: str = "mdh") -> Chain:
        """A modified (Craig) DH table (5 x n: theta, d, a, alpha, type), as dqrobotics'
        DQ_SerialManipulatorMDH: A_j = Rx(alpha_{j-1}) Tx(a_{j-1}) Rz(theta_j) Tz(d_j), with
        row j holding alpha_{j-1} and a_{j-1}; q_j added to theta_j or d_j."""
        mdh = np.asarray(mdh, dtype=np.float64)
        if mdh.ndim != 2 or mdh.shape[0] != 5 or mdh.shape[1] < 1 or not np.isfinite(mdh).all():
            raise ConfigError(
                source, mdh.shape, "a finite 5 x n modified DH table (theta, d, a, alpha, type)"
            )
        joints = []
        for i in range(mdh.shape[1]):
            th, d, a, al, kind = mdh[:, i]
            pris = _kind(kind, f"{source}[type][{i}]")
            origin = _chain_dq(
                dq_rotation(_X, al), dq_translation(a * _X), dq_rotation(_Z, th), dq_translation(d * _Z)
            )
            joints.append(ChainJoint(f"joint{i + 1}", tuple(origin), (0.0, 0.0, 1.0), pris))
        return cls(tuple(joints), _IDENTITY, source=source)

    @classmethod
    def from_urdf(cls, path: str | Path, *, base_link: str, tip_link: str) -> Chain:
        """The chain from ``base_link`` to ``tip_link`` of a URDF file, parsed by Pinocchio
        (fixed joints folded into the origins; revolute, continuous and prismatic joints on
        any axis). A mimic joint, a floating or planar joint, a missing link, a tip not below
        the base and non-finite numbers are refused with the file, the element and the reason."""
        return _chain_from_urdf(Path(path), base_link, tip_link)


def with_tool_offset(chain: Chain, offset: Array) -> Chain:
    """The chain with its flange moved by ``offset`` (m, in the flange frame): where the
    instrument is mounted, its shaft along the flange z axis."""
    end = dq_mul(np.asarray(chain.end, dtype=np.float64), dq_translation(offset))
    return Chain(chain.joints, tuple(end), chain.q_min, chain.q_max, chain.q_dot_max, source=chain.source)


def _kind(v: float, where: str) -> bool:
    if v == 0.0:
        return False
    if v == 1.0:
        return True
    raise ConfigError(where, v, "0 (revolute) or 1 (prismatic)")


def _se3_dq(M: Any) -> Array:
    """vec8 of a Pinocchio SE3."""
    T = np.asarray(M.homogeneous, dtype=np.float64)
    return dq_from_matrix(T)


def _chain_from_urdf(p: Path, base_link: str, tip_link: str) -> Chain:
    try:
        import pinocchio as pin
    except ImportError:  # pragma: no cover - pin is a dependency
        raise ConfigError(str(p), "urdf", "pip install pin (Pinocchio parses URDF files)") from None
    if not p.is_file():
        raise ConfigError(str(p), "<file>", "an existing URDF file")
    model, why = _parse_urdf(pin, p)
    if model is None:
        raise ConfigError(str(p), "urdf", f"a URDF Pinocchio can read: {why}")
    for link, what in ((base_link, "base_link"), (tip_link, "tip_link")):
        _check_link(pin, model, p, link=link, what=what)
    data = model.createData()
    q0 = pin.neutral(model)
    pin.forwardKinematics(model, data, q0)
    pin.updateFramePlacements(model, data)
    fb = model.getFrameId(base_link)
    ft = model.getFrameId(tip_link)
    # the joints from the tip's parent joint up to the base frame's parent joint
    jb = model.frames[fb].parentJoint
    path = []
    j = model.frames[ft].parentJoint
    while j != jb:
        if j == 0:
            raise ConfigError(f"{p}: tip_link", tip_link, f"a link below base_link {base_link!r}")
        path.append(j)
        j = model.parents[j]
    path.reverse()
    joints: list[ChainJoint] = []
    q_min: list[float] = []
    q_max: list[float] = []
    vmax: list[float] = []
    # origin of the first joint relative to the base link frame: base_link^-1 * jointPlacement
    prev = _se3_dq(model.frames[fb].placement.inverse())
    for jid in path:
        jm = model.joints[jid]
        sc = jm.shortname()
        pl = np.asarray(model.jointPlacements[jid].homogeneous, dtype=np.float64)
        if not np.isfinite(pl).all():
            raise ConfigError(f"{p}: joint {model.names[jid]} origin", pl[:3].tolist(), "finite numbers")
        if "Mimic" in sc:
            raise ConfigError(
                f"{p}: joint {model.names[jid]}", "mimic", "no mimic joints (lock or remove it)"
            )
        continuous = "RUB" in sc or "Unbounded" in sc
        if jm.nv != 1 or (jm.nq != 1 and not continuous):
            raise ConfigError(f"{p}: joint {model.names[jid]}", sc, _ONE_DOF)
        axis = _joint_axis(jm, sc, p, model.names[jid])
        pris = sc.startswith("JointModelP")
        origin = dq_mul(prev, _se3_dq(model.jointPlacements[jid]))
        joints.append(ChainJoint(model.names[jid], tuple(origin), tuple(axis), pris))
        iq = jm.idx_q
        lo, hi = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
        if continuous:  # one turn either way
            lo, hi = -2.0 * math.pi, 2.0 * math.pi
        q_min.append(lo)
        q_max.append(hi)
        vmax.append(float(model.velocityLimit[jm.idx_v]))
        prev = np.array(_IDENTITY)
    if not joints:
        raise ConfigError(f"{p}: tip_link", tip_link, f"a link moved by a joint below {base_link!r}")
    for fid, what in ((fb, base_link), (ft, tip_link)):
        if not np.isfinite(np.asarray(model.frames[fid].placement.homogeneous, dtype=np.float64)).all():
            raise ConfigError(f"{p}: link {what}", "placement", "finite numbers in the joints above it")
    end = _se3_dq(model.frames[ft].placement)
    finite = [v for v in q_min + q_max if math.isfinite(v)]
    return Chain(
        tuple(joints), tuple(end), tuple(q_min) if len(finite) == 2 * len(q_min) else None,
        tuple(q_max) if len(finite) == 2 * len(q_max) else None,
        tuple(vmax) if all(v > 0 and math.isfinite(v) for v in vmax) else None,
        source=f"{p.name}:{base_link}->{tip_link}",
    )


#: a file with at most this many links has them all listed when a name is not one of them
_LIST_ALL_LINKS = 24


def _check_link(pin: Any, model: Any, p: Path, *, link: str, what: str) -> None:
    """Refuse a ``base_link``/``tip_link`` that is not a link (a ``<link>``) of the file: a
    joint's name says which link that joint moves; any other name gets the file's links (all
    of them in the file's order for a small file, else the nearest matches)."""
    import difflib

    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    if link in links:
        return
    joint = next((f for i, f in enumerate(model.frames) if i > 0 and f.name == link), None)
    if joint is not None:
        fid = model.getFrameId(link, joint.type)
        child = [f.name for f in model.frames if f.type == pin.FrameType.BODY and _previous(f) == fid]
        hint = f"; {link} is a joint, the link it moves is {child[0]}" if child else f"; {link} is a joint"
    else:
        close = difflib.get_close_matches(link, links, n=3)
        hint = f' (did you mean "{close[0]}"?)' if close else ""
    if len(links) <= _LIST_ALL_LINKS:
        listed = f"one of its {len(links)} links: {', '.join(links)}"
    else:
        near = difflib.get_close_matches(link, links, n=6, cutoff=0.0)
        listed = f"one of its {len(links)} links, e.g. the nearest: {', '.join(near)}"
    raise ConfigError(f"{p}: {what}", link, f"a <link> of the file, {listed}{hint}")


def _previous(frame: Any) -> int:
    """The frame a Pinocchio frame hangs from (``parentFrame``; ``previousFrame`` before 3.0)."""
    return int(frame.parentFrame if hasattr(frame, "parentFrame") else frame.previousFrame)


def _parse_urdf(pin: Any, p: Path) -> tuple[Any, str]:
    """(Pinocchio model or None, why not): urdfdom explains a refusal on the C stderr only,
    so that is captured and its reasons (the element named) go into the message."""
    import os
    import tempfile

    with tempfile.TemporaryFile() as tmp:
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            model = pin.buildModelFromUrdf(str(p), mimic=True)
            err = ""
        except (RuntimeError, ValueError, IndexError) as exc:
            model, err = None, str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        said = tmp.read().decode(errors="replace")
    reasons = [ln.split("Error:", 1)[1].strip() for ln in said.splitlines() if "Error:" in ln]
    return model, "; ".join(reasons) if reasons else err


_ONE_DOF = "revolute, continuous or prismatic joints (no floating, planar or spherical ones)"


def _joint_axis(jm: Any, sc: str, p: Path, name: str) -> Array:
    """The unit axis of a one-dof Pinocchio joint model, in its joint frame."""
    for suffix, ax in (("X", (1.0, 0.0, 0.0)), ("Y", (0.0, 1.0, 0.0)), ("Z", (0.0, 0.0, 1.0))):
        if sc in (f"JointModelR{suffix}", f"JointModelP{suffix}", f"JointModelRUB{suffix}"):
            return np.array(ax)
    if "Unaligned" in sc or "RevoluteUnbounded" in sc:
        a = np.asarray(jm.axis, dtype=np.float64).ravel()
        return a / math.sqrt(float((a * a).sum()))
    raise ConfigError(f"{p}: joint {name}", sc, _ONE_DOF)


# -- compiled kinematics ---------------------------------------------------------------------
@njit(cache=True, inline="always")
def qmul4(a0, a1, a2, a3, b0, b1, b2, b3):  # type: ignore[no-untyped-def]
    """The quaternion product of (a0..a3) and (b0..b3), as a 4-tuple (the kernel's too)."""
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    )


@njit(cache=True, inline="always")
def joint_column(K, j, revolute, wx, wy, wz, ex, ey, ez, tx, ty, tz, lx, ly, lz, r0, r1, r2, r3):  # type: ignore[no-untyped-def]
    """Column ``j`` of the coefficient matrix K = [J_t; J_l; J_m; J_r] for a joint of world
    axis w (unit), through (e = t - p, p on the axis) for a revolute joint, of a tool at t
    with shaft l and rotation r: J_t = w x e, J_l = w x l, J_m = J_t x l + t x J_l,
    J_r = 1/2 w r; a prismatic joint moves t along w. The one formula the chains' compiled
    kinematics and the kernel's DH kinematics share."""
    if revolute:
        jtx, jty, jtz = wy * ez - wz * ey, wz * ex - wx * ez, wx * ey - wy * ex
        jlx, jly, jlz = wy * lz - wz * ly, wz * lx - wx * lz, wx * ly - wy * lx
        jr = qmul4(0.0, wx, wy, wz, r0, r1, r2, r3)
        K[9, j], K[10, j], K[11, j], K[12, j] = 0.5 * jr[0], 0.5 * jr[1], 0.5 * jr[2], 0.5 * jr[3]
    else:
        jtx, jty, jtz = wx, wy, wz
        jlx, jly, jlz = 0.0, 0.0, 0.0
        K[9, j], K[10, j], K[11, j], K[12, j] = 0.0, 0.0, 0.0, 0.0
    K[0, j], K[1, j], K[2, j] = jtx, jty, jtz
    K[3, j], K[4, j], K[5, j] = jlx, jly, jlz
    K[6, j] = (jty * lz - jtz * ly) + (ty * jlz - tz * jly)
    K[7, j] = (jtz * lx - jtx * lz) + (tz * jlx - tx * jlz)
    K[8, j] = (jtx * ly - jty * lx) + (tx * jly - ty * jlx)


@njit(cache=True)
def dqmul8(x, y, out):  # type: ignore[no-untyped-def]
    """out = x y for dual quaternions as vec8 (out may not alias x or y; the kernel's too)."""
    p = qmul4(x[0], x[1], x[2], x[3], y[0], y[1], y[2], y[3])
    d1 = qmul4(x[0], x[1], x[2], x[3], y[4], y[5], y[6], y[7])
    d2 = qmul4(x[4], x[5], x[6], x[7], y[0], y[1], y[2], y[3])
    for i in range(4):
        out[i] = p[i]
        out[4 + i] = d1[i] + d2[i]


@njit(cache=True)
def chain_kinematics(ch, nj, base, L, q, S, work):  # type: ignore[no-untyped-def]
    """Kinematics of one chain arm into its state buffer S (``vfkit.kernel`` S_* layout).

    ch: (njmax + 1) x CH_WIDTH packed chain (``Chain.packed``); work: (njmax + 4) x 8 scratch
    (rows 0..nj-1 the joint frames P_j = x_{j-1} O_j, then three rows of products)."""
    S_POSE, S_T, S_L, S_M, S_S, S_K = 0, 8, 11, 14, 17, 20
    nw = work.shape[0]
    F = work[nw - 1]
    M = work[nw - 2]
    T = work[nw - 3]
    for i in range(8):
        F[i] = base[i]
    for j in range(nj):
        P = work[j]
        dqmul8(F, ch[j, 0:8], P)
        ax, ay, az = ch[j, 8], ch[j, 9], ch[j, 10]
        if ch[j, 11] == 0.0:
            h = 0.5 * q[j]
            c, s = math.cos(h), math.sin(h)
            M[0], M[1], M[2], M[3] = c, s * ax, s * ay, s * az
            M[4], M[5], M[6], M[7] = 0.0, 0.0, 0.0, 0.0
        else:
            h = 0.5 * q[j]
            M[0], M[1], M[2], M[3] = 1.0, 0.0, 0.0, 0.0
            M[4], M[5], M[6], M[7] = 0.0, h * ax, h * ay, h * az
        dqmul8(P, M, F)
    dqmul8(F, ch[nj, 0:8], T)  # the flange
    for i in range(8):
        M[i] = 0.0
    M[0] = 1.0
    M[7] = 0.5 * L
    dqmul8(T, M, F)  # the instrument tip: 1 + eps L/2 k
    x = F
    for i in range(8):
        S[S_POSE + i] = x[i]
    r0, r1, r2, r3 = x[0], x[1], x[2], x[3]
    tt = qmul4(x[4], x[5], x[6], x[7], r0, -r1, -r2, -r3)
    tx, ty, tz = 2.0 * tt[1], 2.0 * tt[2], 2.0 * tt[3]
    lx = 2.0 * (r1 * r3 + r0 * r2)
    ly = 2.0 * (r2 * r3 - r0 * r1)
    lz = 1.0 - 2.0 * (r1 * r1 + r2 * r2)
    S[S_T], S[S_T + 1], S[S_T + 2] = tx, ty, tz
    S[S_L], S[S_L + 1], S[S_L + 2] = lx, ly, lz
    S[S_M], S[S_M + 1], S[S_M + 2] = ty * lz - tz * ly, tz * lx - tx * lz, tx * ly - ty * lx
    S[S_S], S[S_S + 1], S[S_S + 2] = tx - L * lx, ty - L * ly, tz - L * lz
    K = S[S_K : S_K + 13 * nj].reshape((13, nj))
    for j in range(nj):
        P = work[j]
        # the joint axis in the world: w = r_P a r_P^*; the frame origin p
        a = (ch[j, 8], ch[j, 9], ch[j, 10])
        u = qmul4(P[0], P[1], P[2], P[3], 0.0, a[0], a[1], a[2])
        w = qmul4(u[0], u[1], u[2], u[3], P[0], -P[1], -P[2], -P[3])
        wx, wy, wz = w[1], w[2], w[3]
        revolute = ch[j, 11] == 0.0
        ex = ey = ez = 0.0
        if revolute:
            pp = qmul4(P[4], P[5], P[6], P[7], P[0], -P[1], -P[2], -P[3])
            ex, ey, ez = tx - 2.0 * pp[1], ty - 2.0 * pp[2], tz - 2.0 * pp[3]
        joint_column(K, j, revolute, wx, wy, wz, ex, ey, ez, tx, ty, tz, lx, ly, lz, r0, r1, r2, r3)


# -- reference kinematics (dqrobotics) -------------------------------------------------------
class ChainKinematics:
    """A chain's pose and pose Jacobian through dqrobotics ``DQ`` products: the reference
    path of a chain arm (the subset of ``DQ_SerialManipulatorDH``'s interface vfkit uses:
    ``fkm(q[, i])``, ``pose_jacobian(q)``)."""

    def __init__(self, chain: Chain, base: Any, length_m: float) -> None:
        from dqrobotics import DQ, E_, k_

        self.chain = chain
        self._base: Any = base
        self._origins = [DQ(np.asarray(j.origin, dtype=np.float64)) for j in chain.joints]
        self._axes = [np.asarray(j.axis, dtype=np.float64) for j in chain.joints]
        self._end = DQ(np.asarray(chain.end, dtype=np.float64))
        self._eff = 1 + E_ * 0.5 * length_m * k_
        self._DQ = DQ

    def _motion(self, j: int, qj: float) -> tuple[Any, Any]:
        """(M_j(q_j), dM_j/dq_j) as DQ."""
        DQ, a = self._DQ, self._axes[j]
        if self.chain.joints[j].prismatic:
            M = DQ([1.0, 0.0, 0.0, 0.0, 0.0, *(0.5 * qj * a)])
            dM = DQ([0.0, 0.0, 0.0, 0.0, 0.0, *(0.5 * a)])
        else:
            h = 0.5 * qj
            M = DQ([math.cos(h), *(math.sin(h) * a), 0.0, 0.0, 0.0, 0.0])
            dM = 0.5 * DQ([0.0, *a, 0.0, 0.0, 0.0, 0.0]) * M
        return M, dM

    def fkm(self, q: Array, i: int | None = None) -> Any:
        """The tip pose (DQ), or with ``i`` the frame after joint i (0-based), as dqrobotics."""
        x = self._base
        n = self.chain.n if i is None else i + 1
        for j in range(n):
            x = x * self._origins[j] * self._motion(j, float(q[j]))[0]
        if i is None:
            x = x * self._end * self._eff
        return x

    def pose_jacobian(self, q: Array) -> Array:
        """8 x n: column j = vec8(prefix_j dM_j suffix_j) (the product rule)."""
        n = self.chain.n
        motions = [self._motion(j, float(q[j])) for j in range(n)]
        prefix = [self._base * self._origins[0]]
        for j in range(1, n):
            prefix.append(prefix[-1] * motions[j - 1][0] * self._origins[j])
        suffix = [self._end * self._eff]
        for j in range(n - 1, 0, -1):
            suffix.append(self._origins[j] * motions[j][0] * suffix[-1])
        suffix.reverse()
        J = np.zeros((8, n))
        for j in range(n):
            J[:, j] = np.asarray((prefix[j] * motions[j][1] * suffix[j]).vec8())
        return J
