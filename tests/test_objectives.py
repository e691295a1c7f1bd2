"""Objective terms against their formulas written out independently (docs/controller.md),
through the same path the controller uses (``add`` is derived from the stacked rows)."""

import numpy as np
import pytest

from vfkit.distances import line_to_point, point_to_line
from vfkit.objectives import GuidanceCylinder, Pose, PoseTracking
from vfkit.presets import get_preset, make_controller


def _states_and_targets(ws, rng):
    q = ws.q0 + rng.normal(scale=0.2, size=12)
    st = ws.robots[0].state(q[:6]), ws.robots[1].state(q[6:])
    targets = []
    for s in st:
        r = s.r + rng.normal(scale=0.3, size=4)
        r /= np.linalg.norm(r)
        targets.append(Pose(s.t + rng.normal(scale=0.01, size=3), r))
    return st, targets


def test_pose_tracking_formula(workspace):
    rng = np.random.default_rng(21)
    alpha, eta, w = 0.999, 150.0, 0.6
    for _ in range(20):
        st, tg = _states_and_targets(workspace, rng)
        for arm in (0, 1):
            H = np.zeros((12, 12))
            f = np.zeros(12)
            PoseTracking(arm=arm, weight=w, alpha=alpha, eta=eta).add(H, f, st, tg, 0.0)
            s, p = st[arm], tg[arm]
            r_err = s.r - p.r if s.r @ p.r >= 0 else s.r + p.r  # switching error
            sl = slice(6 * arm, 6 * arm + 6)
            H_ref = w * (alpha * s.J_t.T @ s.J_t + (1 - alpha) * s.J_r.T @ s.J_r)
            f_ref = w * eta * (alpha * s.J_t.T @ (s.t - p.t) + (1 - alpha) * s.J_r.T @ r_err)
            np.testing.assert_allclose(H[sl, sl], H_ref, atol=1e-12)
            np.testing.assert_allclose(f[sl], f_ref, atol=1e-12)
            other = slice(6 * (1 - arm), 6 * (1 - arm) + 6)
            assert not H[other].any() and not f[other].any()


def test_guidance_cylinder_formula(workspace):
    rng = np.random.default_rng(22)
    w, eta_g, r_g = 0.99, 1.0, 0.010
    for _ in range(20):
        st, tg = _states_and_targets(workspace, rng)
        H = np.zeros((12, 12))
        f = np.zeros(12)
        GuidanceCylinder(weight=w, r_guide_m=r_g, eta_guide=eta_g).add(H, f, st, tg, 0.0)
        s1, s2 = st
        D, J1, _ = line_to_point(s1.l, s1.m, s1.J_l, s1.J_m, s2.t)
        _, J2, _ = point_to_line(s2.t, s2.J_t, s1.l, s1.m)
        err = eta_g * (D - r_g**2)
        # G_1 = (J1 q1 + err)^2 and G_2 = (J2 q2 + err)^2: separate blocks, no coupling
        np.testing.assert_allclose(H[:6, :6], w * np.outer(J1, J1), atol=1e-15)
        np.testing.assert_allclose(H[6:, 6:], w * np.outer(J2, J2), atol=1e-15)
        assert not H[:6, 6:].any()
        np.testing.assert_allclose(f, w * err * np.concatenate((J1, J2)), atol=1e-15)


def test_controller_objective_is_the_sum_of_its_terms(workspace):
    """The controller's batched H, f equal the terms' own add() summed (A3 preset)."""
    ctrl = make_controller(get_preset("A3"), workspace)
    rng = np.random.default_rng(23)
    st, tg = _states_and_targets(workspace, rng)
    qp = ctrl.build(st, 0.0, tg)
    H = np.zeros((12, 12))
    f = np.zeros(12)
    for term in ctrl.objectives:
        term.add(H, f, st, tg, 0.0)
    np.testing.assert_allclose(qp.H, H, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(qp.f, f, rtol=1e-12, atol=1e-16)
    assert qp.H[0, 0] > 0 and np.all(np.linalg.eigvalsh(qp.H) > 0)


def test_make_controller_does_not_change_the_workspace(workspace):
    before = [r.q_dot_max.copy() for r in workspace.robots]
    c = make_controller(get_preset("A3").replace(q_dot_max=0.7), workspace)
    assert np.all(c.joint_limits.q_dot_max == 0.7)
    for r, v in zip(workspace.robots, before):
        np.testing.assert_array_equal(r.q_dot_max, v)
    with pytest.raises(Exception, match="q_dot_max"):
        make_controller(get_preset("A3").replace(q_dot_max=-1.0), workspace)
