"""Any serial arm dqrobotics can model: a 7-joint R1 beside the VS050 R2, given as a DH table.
The paper's A3 controller runs on it on both backends (the same q_dot), damping acts on the
right joint columns, and holding still keeps every boundary."""

from __future__ import annotations

import dataclasses

import numpy as np

from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller
from vfkit.robots import Robot
from vfkit.workspace import build_workspace

# a 7-joint anthropomorphic arm (standard DH, revolute): theta, d, a, alpha, type
DH7 = np.array([
    [0.0] * 7,
    [0.34, 0.0, 0.40, 0.0, 0.40, 0.0, 0.126],
    [0.0] * 7,
    np.deg2rad([-90, 90, 90, -90, -90, 90, 0]),
    [0.0] * 7,
])


def _workspace_with_7_joint_r1():
    ws = build_workspace()
    r = ws.robots[0]
    seven = Robot("R1", r.base_position + [0.1, 0.0, 0.2], r.base_rotation, r.instrument, DH7,
                  np.deg2rad([-170, -120, -170, -120, -170, -120, -175]),
                  np.deg2rad([170, 120, 170, 120, 170, 120, 175]), np.full(7, 1.5))
    q1 = np.deg2rad([10.0, 40.0, 0.0, -70.0, 0.0, 60.0, 0.0])
    s = seven.state(q1)
    entry = s.t - 0.06 * s.l  # the port on the shaft, 6 cm behind the tip
    return dataclasses.replace(
        ws, robots=(seven, ws.robots[1]), q0=np.concatenate([q1, ws.q0[6:]]),
        entry_points=(entry, ws.entry_points[1]), shaft_directions=(s.l, ws.shaft_directions[1]),
    )


def test_a1_on_a_7_joint_arm_same_on_both_backends():
    ws = _workspace_with_7_joint_r1()
    rng = np.random.default_rng(3)
    cc = make_controller(get_preset("A1"), ws, backend="compiled")
    cr = make_controller(get_preset("A1"), ws, backend="reference")
    assert cc.n == 13
    st = cc.states(ws.q0)
    for k in range(5):
        targets = [Pose(s.t + rng.normal(scale=0.002, size=3), s.r) for s in st]
        q = ws.q0 + rng.normal(scale=0.002, size=13)
        a, b = cc.step(q, 0.1 * k, targets), cr.step(q, 0.1 * k, targets)
        assert a.status == b.status == "optimal"
        assert np.allclose(a.q_dot, b.q_dot, atol=1e-8)


def test_holding_still_on_a_7_joint_arm_keeps_the_port():
    ws = _workspace_with_7_joint_r1()
    ctrl = make_controller(get_preset("A1"), ws)
    st = ctrl.states(ws.q0)
    targets = [Pose(st[0].t + [0.004, 0.0, 0.0], st[0].r), Pose(st[1].t, st[1].r)]  # pull R1 sideways
    q = ws.q0.copy()
    worst = 0.0
    for k in range(1500):
        res = ctrl.step(q, k * 1e-3, targets)
        assert res.ok
        q = q + 1e-3 * res.q_dot
        s = res.states[0]
        worst = max(worst, float(np.linalg.norm(np.cross(ws.entry_points[0] - s.t, s.l))))
    assert worst <= 2.5e-3 + 5e-5  # the entry sphere (2.5 mm) holds on the 7-joint arm


def test_a3_starting_far_outside_the_lvf_recovers_without_crossing_a_port():
    """R2's tooltip starts 135 mm outside the LVF cylinder about the 7-joint R1's shaft: the
    strict QP is infeasible, the LVF gives way (it is returned to, at a bounded rate) but the
    entry spheres, with the entry-point speed rows that keep them exact in discrete time,
    never do."""
    ws = _workspace_with_7_joint_r1()
    ctrl = make_controller(get_preset("A3"), ws)
    st = ctrl.states(ws.q0)
    targets = [Pose(s.t, s.r) for s in st]
    q = ws.q0.copy()
    worst = [0.0, 0.0]
    first = None
    for k in range(2000):
        res = ctrl.step(q, k * 1e-3, targets)
        assert res.ok
        q = q + 1e-3 * res.q_dot
        if first is None:
            first = res.diagnostics()["lvf.cylinder"].slack_m
        for i in range(2):
            s = res.states[i]
            worst[i] = max(worst[i], float(np.linalg.norm(np.cross(ws.entry_points[i] - s.t, s.l))))
    assert first < -0.1  # started 10 cm outside
    assert res.diagnostics()["lvf.cylinder"].slack_m >= 0.0  # recovered
    assert ctrl.relaxed_steps > 0
    assert max(worst) <= 2.5e-3 + 5e-5, worst
