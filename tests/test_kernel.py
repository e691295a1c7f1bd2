"""The compiled kernel against its oracle, the dqrobotics reference path: kinematics, every
row, W, w, H and f at 200+ seeded random configurations (1e-10 relative), 5,000-step closed
loops of each preset giving the same q (1e-9 rad), the Python fallback for blocks the kernel
does not know, and two bugs of the previous assembly (each test fails on it)."""

import zlib
from collections.abc import Sequence

import daqp
import numpy as np
import pytest

from vfkit.constraints import JointLimits, RowConstraint, moving_plane
from vfkit.constraints.plane import SinusoidalOffset
from vfkit.controller import OPTIMAL, Controller
from vfkit.layout import K_ROWS, K_T
from vfkit.objectives import Damping, ObjectiveTerm, Pose, PoseTracking
from vfkit.presets import PRESETS, get_preset, make_controller

N_CONFIGS = 200


def _pair(c: Controller, backend: str) -> Controller:
    return Controller(
        robots=c.robots, constraints=c.constraints, objectives=c.objectives,
        joint_limits=c.joint_limits, backend=backend,
    )


def _close(a, b, what):
    scale = max(float(np.max(np.abs(b))), 1e-300) if np.size(b) else 1.0
    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * scale, err_msg=what)


def test_kernel_kinematics_equal_dqrobotics(workspace):
    comp = make_controller(get_preset("A3"), workspace)
    ref = _pair(comp, "reference")
    rng = np.random.default_rng(11)
    for _ in range(N_CONFIGS):
        q = workspace.q0 + rng.normal(scale=0.6, size=12)
        for a, b in zip(comp.states(q), ref.states(q)):
            for name in ("pose", "t", "l", "m", "shaft_start", "K", "J_t", "J_l", "J_m", "J_r", "r"):
                np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-13, err_msg=name)
            np.testing.assert_allclose(np.array(a.geom), np.array(b.geom), rtol=0, atol=1e-13)
            assert a.length_m == b.length_m
        np.testing.assert_allclose(comp.states(q)[1].J_pose, ref.states(q)[1].J_pose, atol=1e-13)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_compiled_qp_equals_reference(workspace, name):
    comp = make_controller(get_preset(name), workspace)
    # its own constraint objects: a mesh keep-out's row slots follow its history (docs/anatomy.md)
    ref = make_controller(get_preset(name), workspace, backend="reference")
    # all of every preset is compiled (the mesh keep-out's slots too: row type mesh_slot)
    assert not comp.python_blocks and not comp.backend.python.row_terms, comp.python_blocks
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    for _ in range(N_CONFIGS):
        q = workspace.q0 + rng.normal(scale=0.15, size=12)
        t = float(rng.uniform(0, 20))
        st = ref.states(q)
        targets = []
        for s in st:
            r = s.r + rng.normal(scale=0.2, size=4)
            targets.append(Pose(s.t + rng.normal(scale=0.01, size=3), r / np.linalg.norm(r)))
        a, b = comp.build(st, t, targets), ref.build(st, t, targets)
        # every row but a mesh keep-out's: with a tooltip centimetres outside the thorax many
        # faces are nearly tied for its capped slots, and which one fills the last slot
        # follows a 1e-16 difference in the states (seen at 1 of 200 configurations);
        # tests/test_mesh_constraint.py checks its rows, compiled against reference
        keep = np.ones(comp.m, dtype=bool)
        for con, sl in zip(comp.constraints, comp.problem.slices):
            if type(con).__name__ == "MeshKeepOut":
                keep[sl] = False
        for f in ("H", "f", "lb", "ub"):
            _close(getattr(a, f), getattr(b, f), f"{name} {f}")
        _close(a.W[keep], b.W[keep], f"{name} W")
        _close(a.w[keep], b.w[keep], f"{name} w")
        for k in np.flatnonzero(keep):  # each row on its own scale
            _close(a.W[k], b.W[k], f"{name} row {comp.labels[k]}")


def test_compiled_moving_plane_equals_reference(workspace):
    robot = workspace.robots[0]
    off = SinusoidalOffset(d0_m=0.02, amplitude_m=0.01, frequency_hz=0.3)
    for use_residual in (True, False):
        comp = Controller(
            robots=[robot],
            constraints=moving_plane(arm=0, normal=np.array([0.1, 0.2, 1.0]), offset=off, eta=30.0, use_residual=use_residual),
            objectives=[PoseTracking(arm=0, weight=1.0, alpha=0.999, eta=150.0), Damping(arms=[0], weight=1.0, lam=0.02)],
            joint_limits=JointLimits([robot], q_dot_max=4.0),
        )
        ref = _pair(comp, "reference")
        rng = np.random.default_rng(5)
        for _ in range(N_CONFIGS):
            q = workspace.q0[:6] + rng.normal(scale=0.3, size=6)
            t = float(rng.uniform(0, 30))
            st = ref.states(q)
            tg = [Pose(st[0].t + 0.01, st[0].r)]
            a, b = comp.build(st, t, tg), ref.build(st, t, tg)
            for f in ("H", "f", "W", "w"):
                _close(getattr(a, f), getattr(b, f), f)


def _moving_targets(s0, k, dt):
    """R2's target on a circle about R1's tooltip (1 turn in 2.5 s) and R1 nudged sideways."""
    ang = 2 * np.pi * k * dt / 2.5
    r1 = s0[0].t + 0.004 * np.array([np.sin(ang), 0.0, 0.0])
    r2 = s0[1].t + 0.015 * np.array([np.cos(ang) - 1.0, np.sin(ang), 0.3 * np.sin(2 * ang)])
    return [Pose(r1, s0[0].r), Pose(r2, s0[1].r)]


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_closed_loop_same_q(workspace, name):
    comp = make_controller(get_preset(name), workspace)
    ref = _pair(comp, "reference")
    s0 = ref.states(workspace.q0)
    dt = 1e-3
    qa = workspace.q0.copy()
    qb = workspace.q0.copy()
    worst = 0.0
    active = set()
    for k in range(5000):
        tg = _moving_targets(s0, k, dt)
        ra = comp.step(qa, k * dt, tg)
        rb = ref.step(qb, k * dt, tg)
        assert ra.status == rb.status == OPTIMAL
        assert ra.active == rb.active
        active.update(ra.active)
        qa = qa + dt * ra.q_dot
        qb = qb + dt * rb.q_dot
        worst = max(worst, float(np.max(np.abs(qa - qb))))
    assert worst < 1e-9, worst
    assert np.max(np.abs(qa - workspace.q0)) > 0.05  # the arms really moved
    assert any(not a.startswith("joint") for a in active)  # some constraint row was active


def test_step_solution_is_daqp_of_the_built_qp(workspace):
    """The reused daqp workspace returns what a fresh daqp.solve of the same QP does."""
    ctrl = make_controller(get_preset("A3"), workspace)
    s0 = ctrl.states(workspace.q0)
    q = workspace.q0.copy()
    for k in range(300):
        tg = _moving_targets(s0, k, 1e-3)
        ctrl.reset()  # no discrete-time correction: the step solves exactly build()'s QP
        res = ctrl.step(q, k * 1e-3, tg)
        qp = ctrl.build(ctrl.states(q), k * 1e-3, tg)
        scale = 1.0 / np.maximum(np.linalg.norm(qp.W, axis=1), 1e-12)
        bu = np.concatenate([qp.ub, qp.w * scale])
        bl = np.concatenate([qp.lb, np.full(ctrl.m, -1e30)])
        x, _, flag, _ = daqp.solve(qp.H, qp.f, qp.W * scale[:, None], bu, bl, np.zeros(12 + ctrl.m, np.int32), primal_tol=1e-10)
        assert flag == 1
        np.testing.assert_allclose(res.q_dot, x, atol=1e-9)
        q = q + 1e-3 * res.q_dot


class TipOffset(RowConstraint):
    """A user block the kernel does not know: two rows over BOTH arms,
    |(t1 - t2)_x| <= 1 m (rows +x and -x), written through fill_rows."""

    name = "tip_offset"
    labels = ("tip_offset.x+", "tip_offset.x-")

    def fill_rows(self, states, t, C, w, v, rate):
        for k, sign in enumerate((1.0, -1.0)):
            C[k, K_T.start] = sign  # + sign * J_t1[x]
            C[k, K_ROWS + K_T.start] = -sign  # - sign * J_t2[x]
            w[k] = 1.0
            v[k] = 0.0
            rate[k] = 0.0


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_python_block_with_both_arms_keeps_both(workspace, backend):
    """Fails on the previous assembly, which kept only the first arm's block of such rows."""
    base = make_controller(get_preset("A2"), workspace)
    ctrl = Controller(
        robots=base.robots, constraints=[*base.constraints, TipOffset()], objectives=base.objectives,
        joint_limits=base.joint_limits, backend=backend,
    )
    assert backend == "reference" or len(ctrl.python_blocks) == 1
    q = workspace.q0 + 0.05
    st = ctrl.states(q)
    qp = ctrl.build(st, 0.0, [Pose(s.t, s.r) for s in st])
    row = qp.W[ctrl.labels.index("tip_offset.x+")]
    np.testing.assert_allclose(row[:6], st[0].J_t[0], atol=1e-15)
    np.testing.assert_allclose(row[6:], -st[1].J_t[0], atol=1e-15)
    np.testing.assert_allclose(qp.W[ctrl.labels.index("tip_offset.x-")], -row, atol=1e-15)
    # FD of the quantity the row bounds
    fd = np.zeros(12)
    for j in range(12):
        dq = np.zeros(12)
        dq[j] = 1e-7
        a, b = ctrl.states(q + dq), ctrl.states(q - dq)
        fd[j] = ((a[0].t[0] - a[1].t[0]) - (b[0].t[0] - b[1].t[0])) / 2e-7
    np.testing.assert_allclose(row, fd, atol=1e-7)


class ConstantPull(ObjectiveTerm):
    """A constant term ||q_dot - g||^2 (H = I, f = -g): fails on the previous assembly,
    which summed constant terms' f and dropped it."""

    constant = True
    weight = 1.0

    def __init__(self, g):
        self.g = np.asarray(g, dtype=float)

    def add(self, H, f, states, targets, t):
        n = self.g.shape[0]
        H[:n, :n] += np.eye(n)
        f[:n] -= self.g


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_constant_terms_keep_their_linear_part(workspace, backend):
    g = np.linspace(-0.2, 0.3, 12)
    ctrl = Controller(robots=workspace.robots, constraints=[], objectives=[ConstantPull(g)], backend=backend)
    st = ctrl.states(workspace.q0)
    hold = [Pose(s.t, s.r) for s in st]
    qp = ctrl.build(st, 0.0, hold)
    np.testing.assert_allclose(qp.f, -g)
    res = ctrl.step(workspace.q0, 0.0, hold)
    np.testing.assert_allclose(res.q_dot, g, atol=1e-9)


class Floor(RowConstraint):
    """A Python block with a boundary (R2's tooltip z >= z0, eta 10): the compiled path
    must run it through fill_rows with the same rows as the reference."""

    name = "floor"
    labels = ("floor",)

    def __init__(self, z0):
        self.z0 = z0

    def fill_rows(self, states: Sequence, t, C, w, v, rate):
        z = states[1].geom.t[2]
        C[0, K_ROWS + K_T.start + 2] = -1.0
        w[0] = 10.0 * (z - self.z0)
        v[0] = self.z0 - z
        rate[0] = 0.0


def test_mixed_compiled_and_python_blocks_equal_reference(workspace):
    base = make_controller(get_preset("A3"), workspace)
    z0 = float(base.states(workspace.q0)[1].t[2]) - 0.01
    cons = [*base.constraints, Floor(z0)]
    comp = Controller(robots=base.robots, constraints=cons, objectives=base.objectives, joint_limits=base.joint_limits)
    ref = _pair(comp, "reference")
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = workspace.q0 + rng.normal(scale=0.1, size=12)
        st = ref.states(q)
        tg = [Pose(s.t + 0.002, s.r) for s in st]
        a, b = comp.build(st, 0.0, tg), ref.build(st, 0.0, tg)
        for f in ("H", "f", "W", "w"):
            _close(getattr(a, f), getattr(b, f), f)


def test_make_controller_takes_extra_constraints(workspace):
    z0 = float(make_controller(get_preset("A3"), workspace).states(workspace.q0)[1].t[2]) - 0.01
    ctrl = make_controller(get_preset("A3"), workspace, extra_constraints=[Floor(z0)])
    assert ctrl.labels[-1] == "floor" and len(ctrl.python_blocks) == 1


def test_targets_may_be_dqrobotics_dq(workspace):
    ctrl = make_controller(get_preset("A3"), workspace)
    st = ctrl.states(workspace.q0)
    poses = [Pose(s.t + 0.001, s.r) for s in st]
    dqs = [p.to_dq() for p in poses]
    back = Pose.from_dq(dqs[1])
    np.testing.assert_allclose(back.t, poses[1].t, atol=1e-15)
    np.testing.assert_allclose(back.r, poses[1].r, atol=1e-15)
    a = ctrl.step(workspace.q0, 0.0, poses)
    ctrl.reset()
    b = ctrl.step(workspace.q0, 0.0, dqs)
    np.testing.assert_allclose(a.q_dot, b.q_dot, atol=1e-12)


def test_arms_with_different_joint_counts(workspace):
    """A 7-joint arm beside a 6-joint VS050: compiled and reference agree (any serial DH arm)."""
    from vfkit.constraints import EntrySphere, ShaftShaft
    from vfkit.robots import VS050_DH, Robot

    dh7 = np.zeros((5, 7))
    dh7[:, :6] = VS050_DH
    dh7[:, 6] = [0.0, 0.05, 0.0, np.pi / 2, 0.0]
    r1 = Robot("A", dh=dh7, q_min=np.full(7, -3.0), q_max=np.full(7, 3.0), q_dot_max=np.full(7, 1.5),
               base_position=np.array([-0.5, 0.0, 0.0]))
    r2 = Robot("B", base_position=np.array([0.5, 0.0, 0.0]))
    kw = dict(
        robots=[r1, r2],
        constraints=[EntrySphere(arm=0, center=[0.0, 0.0, 0.3], radius_m=0.5, eta=10.0), ShaftShaft(r_min_m=0.0035, eta=10.0)],
        objectives=[PoseTracking(arm=0, weight=1.0, alpha=0.9, eta=10.0), PoseTracking(arm=1, weight=1.0, alpha=0.9, eta=10.0),
                    Damping(arms=[0, 1], weight=1.0, lam=0.1)],
        joint_limits=JointLimits([r1, r2]),
    )
    comp, ref = Controller(**kw), Controller(**kw, backend="reference")
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = rng.uniform(-1.0, 1.0, 13)
        st = ref.states(q)
        tg = [Pose(s.t + 0.01, s.r) for s in st]
        a, b = comp.build(st, 0.0, tg), ref.build(st, 0.0, tg)
        for f in ("H", "f", "W", "w"):
            _close(getattr(a, f), getattr(b, f), f)
        np.testing.assert_allclose(comp.states(q)[0].K, st[0].K, atol=1e-13)


def test_malformed_targets_name_the_field(workspace):
    from vfkit.errors import ConfigError

    ctrl = make_controller(get_preset("A3"), workspace)
    st = ctrl.states(workspace.q0)
    with pytest.raises(ConfigError, match=r"targets\[1\]"):
        ctrl.step(workspace.q0, 0.0, [Pose(st[0].t, st[0].r), Pose([0.0, 1.0], st[1].r)])
    # lists are fine (the slower packing path)
    res = ctrl.step(workspace.q0, 0.0, [Pose(list(st[0].t), list(st[0].r)), Pose(st[1].t, st[1].r)])
    assert res.status == OPTIMAL
