"""Every constraint's distance: FD of both arms' Jacobian blocks on seeded random
configurations, the row types' coefficient form equal to the direct distance functions,
and the row signs of safe and restricted zones."""

import numpy as np
import pytest

from conftest import check_distance_fd
from vfkit import distances as dist
from vfkit.constraints import EntrySphere, LVFCylinder, LVFPlane, ShaftShaft, Zone
from vfkit.constraints.plane import MovingPlaneSide, SinusoidalOffset, TooltipPlane
from vfkit.controller import Controller
from vfkit.objectives import Damping

N = 50
H = 1e-7


def all_constraints(ws):
    return [
        EntrySphere(arm=0, center=ws.entry_points[0], radius_m=0.0025, eta=30.0),
        EntrySphere(arm=1, center=ws.entry_points[1], radius_m=0.0025, eta=30.0),
        ShaftShaft(r_min_m=0.0035, eta=30.0),
        LVFCylinder(r_max_m=0.02, eta=30.0),
        LVFPlane(side="min", offset_m=-0.008, eta=30.0),
        LVFPlane(side="max", offset_m=0.010, eta=30.0),
        MovingPlaneSide(arm=1, normal=[0.2, 0.1, 1.0], offset=SinusoidalOffset(d0_m=0.01), side="below", eta=30.0),
        TooltipPlane(arm=1, normal=[0.0, 0.3, 1.0], offset_m=-0.05, side="above", eta=10.0),
    ]


def _states(ws, q):
    return ws.robots[0].state(q[:6]), ws.robots[1].state(q[6:])


def _random_pair(ws, rng):
    q = ws.q0 + rng.normal(scale=0.3, size=12)
    return np.clip(q, np.concatenate([r.q_min for r in ws.robots]), np.concatenate([r.q_max for r in ws.robots]))


def _count():
    from vfkit.workspace import build_workspace

    return len(all_constraints(build_workspace()))


@pytest.mark.parametrize("index", range(_count()))  # every type in all_constraints, no list to keep
def test_constraint_jacobian_blocks_fd(workspace, index):
    check_distance_fd(workspace, all_constraints(workspace)[index], np.random.default_rng(100 + index), N)


def test_row_types_match_the_direct_distance_functions(workspace):
    """The fixtures' rows (their row types run as Python) against vfkit.distances' own
    full-Jacobian functions, written independently."""
    cyl, shafts = LVFCylinder(r_max_m=0.02, eta=30.0), ShaftShaft(r_min_m=0.0035, eta=30.0)
    plane = LVFPlane(side="min", offset_m=-0.008, eta=30.0)
    rng = np.random.default_rng(7)
    for _ in range(N):
        q = _random_pair(workspace, rng)
        s1, s2 = _states(workspace, q)
        D, J1, _ = dist.line_to_point(s1.l, s1.m, s1.J_l, s1.J_m, s2.t)
        _, J2, _ = dist.point_to_line(s2.t, s2.J_t, s1.l, s1.m)
        Dc, blocks, _ = cyl.distance((s1, s2), 0.0)
        assert Dc == pytest.approx(D, rel=1e-12, abs=1e-18)
        np.testing.assert_allclose(dict(blocks)[0], J1, atol=1e-14)
        np.testing.assert_allclose(dict(blocks)[1], J2, atol=1e-14)
        sd = dist.segment_to_segment(s1.shaft_start, s1.t, s1.J_shaft_start, s1.J_t, s2.shaft_start, s2.t, s2.J_shaft_start, s2.J_t)
        Dc, blocks, _ = shafts.distance((s1, s2), 0.0)
        assert Dc == pytest.approx(sd.value, rel=1e-10, abs=1e-18)
        np.testing.assert_allclose(dict(blocks)[0], sd.J1, atol=1e-13)
        np.testing.assert_allclose(dict(blocks)[1], sd.J2, atol=1e-13)
        # independent: the plane of normal l1 through t1 (q1 block) and t2 (q2 block)
        n, d = s1.l, float(s1.t @ s1.l)
        off, J1, _ = dist.plane_to_point(n, d, s1.J_l, n @ s1.J_t + s1.t @ s1.J_l, s2.t)
        _, J2, _ = dist.point_to_plane(s2.t, s2.J_t, n, d)
        offc, blocks, _ = plane.distance((s1, s2), 0.0)
        assert offc == pytest.approx(off, abs=1e-15)
        np.testing.assert_allclose(dict(blocks)[0], J1, atol=1e-13)
        np.testing.assert_allclose(dict(blocks)[1], J2, atol=1e-13)


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_controller_rows_equal_each_constraints_own_rows(workspace, backend):
    """The controller's assembled rows equal each constraint's own fill_rows (both paths)."""
    cons = all_constraints(workspace)
    ctrl = Controller(
        robots=workspace.robots, constraints=cons, objectives=[Damping(arms=[0, 1], weight=1, lam=0.1)],
        backend=backend,
    )
    rng = np.random.default_rng(8)
    for _ in range(10):
        q = _random_pair(workspace, rng)
        st = _states(workspace, q)
        qp = ctrl.build(st, 0.7, [])
        for k, c in enumerate(cons):
            W, w = c.rows(st, 0.7)
            np.testing.assert_allclose(qp.W[k], W[0], rtol=1e-12, atol=1e-15)
            assert qp.w[k] == pytest.approx(w[0], rel=1e-12, abs=1e-18)


def test_zone_signs(workspace):
    """A safe zone row bounds +J q_dot from above, a restricted zone bounds -J q_dot."""
    q = workspace.q0.copy()
    st = _states(workspace, q)
    for c in all_constraints(workspace):
        D, blocks, zeta = c.distance(st, 0.0)
        W, w = c.rows(st, 0.0)
        arm, J = blocks[0]
        sign = 1.0 if c.zone is Zone.SAFE else -1.0
        np.testing.assert_allclose(W[0, 6 * arm : 6 * arm + 6], sign * J, atol=1e-15)
        D_safe, _ = c.safe_distance(0.0)
        expected = c.eta * (D_safe - D) - zeta if c.zone is Zone.SAFE else c.eta * (D - D_safe) + zeta
        assert w[0] == pytest.approx(expected + c.slack, rel=1e-12, abs=1e-15)


def test_entry_point_speed_rows_fd(workspace):
    """Row k of EntryPointSpeed is (+1, -1)[k % 2] u_(k // 2) . de/dq with e = p x l - m (FD-checked)."""
    from vfkit.constraints import EntryPointSpeed

    con = EntryPointSpeed(arm=1, center=workspace.entry_points[1], speed_max_m_s=0.1)
    rng = np.random.default_rng(9)
    for _ in range(N):
        q = _random_pair(workspace, rng)
        st = _states(workspace, q)
        W, w = con.rows(st, 0.0)
        assert np.all(w == 0.1)
        directions = con.directions(st[1])

        def e_of(x):
            s = workspace.robots[1].state(x[6:])
            return np.cross(workspace.entry_points[1], s.l) - s.m

        J_e = np.zeros((3, 6))
        for j in range(6):
            dq = np.zeros(12)
            dq[6 + j] = H
            J_e[:, j] = (e_of(q + dq) - e_of(q - dq)) / (2 * H)
        for k in range(4):
            u = np.asarray(directions[k // 2])
            sign = (1.0, -1.0)[k % 2]
            assert abs(u @ st[1].l) < 1e-12 and abs(np.linalg.norm(u) - 1) < 1e-12
            np.testing.assert_allclose(W[k, 6:], sign * (u @ J_e), atol=1e-6)
