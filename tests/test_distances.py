"""Distance functions: finite-difference Jacobians and residuals on seeded random
configurations, cross-checks against dqrobotics and an independent numpy computation,
and the near-parallel behaviour."""

import numpy as np
import pytest
from dqrobotics import DQ, E_
from dqrobotics.robot_modeling import DQ_Kinematics
from dqrobotics.utils import DQ_Geometry
from scipy.optimize import minimize

from conftest import random_q
from vfkit import distances as dist
from vfkit.quat import axis_angle
from vfkit.robots import Instrument, Robot

N = 50
H = 1e-7
TOL = 1e-6  # absolute, for Jacobians of size ~1 (m^2/rad scaled distances are << 1)


@pytest.fixture(scope="module")
def arms():
    r1 = Robot("R1", np.array([-0.4, 0.0, 0.0]), axis_angle([0, 0, 1], 0.0), Instrument(0.25))
    r2 = Robot("R2", np.array([0.4, 0.0, 0.0]), axis_angle([0, 0, 1], np.pi), Instrument(0.25))
    return r1, r2


def fd(fun, q, h=H):
    base = np.asarray(fun(q), dtype=float)
    out = np.zeros((base.size, q.size))
    for j in range(q.size):
        dq = np.zeros_like(q)
        dq[j] = h
        out[:, j] = (np.asarray(fun(q + dq)) - np.asarray(fun(q - dq))).ravel() / (2 * h)
    return out.reshape(-1) if base.ndim == 0 else out


def test_point_to_point_fd_and_residual(arms):
    r, _ = arms
    rng = np.random.default_rng(10)
    for _ in range(N):
        q = random_q(rng, r)
        p0, v = rng.normal(size=3) * 0.3, rng.normal(size=3)
        D, J, zeta = dist.point_to_point(r.state(q).t, r.state(q).J_t, p0, v)
        np.testing.assert_allclose(J, fd(lambda x: dist.point_to_point(r.state(x).t, r.state(x).J_t, p0)[0], q), atol=TOL)
        # residual: d/dt D with the point moving as p0 + v t, q fixed
        Dt = lambda tt: dist.point_to_point(r.state(q).t, r.state(q).J_t, p0 + v * tt)[0]  # noqa: E731
        np.testing.assert_allclose(zeta, (Dt(H) - Dt(-H)) / (2 * H), atol=TOL)


def _moving_line(rng):
    l0 = rng.normal(size=3)
    l0 /= np.linalg.norm(l0)
    p0 = rng.normal(size=3) * 0.2
    w = rng.normal(size=3)  # angular velocity of the line
    v = rng.normal(size=3)  # velocity of its point

    def line(tt):
        ang = np.linalg.norm(w) * tt
        R = axis_angle(w, ang)
        from vfkit.quat import rotation_matrix

        l = rotation_matrix(R) @ l0
        p = p0 + v * tt
        return l, np.cross(p, l)

    l, m = line(0.0)
    l_dot = np.cross(w, l)
    m_dot = np.cross(v, l) + np.cross(p0, l_dot)
    return line, l, m, l_dot, m_dot


def test_point_to_line_fd_and_residual(arms):
    r, _ = arms
    rng = np.random.default_rng(11)
    for _ in range(N):
        q = random_q(rng, r)
        line, l, m, l_dot, m_dot = _moving_line(rng)
        s = r.state(q)
        D, J, zeta = dist.point_to_line(s.t, s.J_t, l, m, l_dot, m_dot)
        assert D == pytest.approx(np.linalg.norm(np.cross(s.t, l) - m) ** 2)
        np.testing.assert_allclose(J, fd(lambda x: dist.point_to_line(r.state(x).t, r.state(x).J_t, l, m)[0], q), atol=TOL)
        Dt = lambda tt: dist.point_to_line(s.t, s.J_t, *line(tt))[0]  # noqa: E731
        np.testing.assert_allclose(zeta, (Dt(H) - Dt(-H)) / (2 * H), atol=TOL)


def test_line_to_point_fd_and_residual(arms):
    r, _ = arms
    rng = np.random.default_rng(12)
    for _ in range(N):
        q = random_q(rng, r)
        p0, v = rng.normal(size=3) * 0.3, rng.normal(size=3)
        s = r.state(q)
        D, J, zeta = dist.line_to_point(s.l, s.m, s.J_l, s.J_m, p0, v)

        def Dq(x):
            st = r.state(x)
            return dist.line_to_point(st.l, st.m, st.J_l, st.J_m, p0)[0]

        np.testing.assert_allclose(J, fd(Dq, q), atol=TOL)
        Dt = lambda tt: dist.line_to_point(s.l, s.m, s.J_l, s.J_m, p0 + v * tt)[0]  # noqa: E731
        np.testing.assert_allclose(zeta, (Dt(H) - Dt(-H)) / (2 * H), atol=TOL)


def test_plane_distances_fd_and_residual(arms):
    r, _ = arms
    rng = np.random.default_rng(13)
    for _ in range(N):
        q = random_q(rng, r)
        s = r.state(q)
        n0 = rng.normal(size=3)
        n0 /= np.linalg.norm(n0)
        d0, d_dot = rng.normal() * 0.1, rng.normal()
        # point to a moving-offset plane (Why-VFI): residual = -d_dot
        D, J, zeta = dist.point_to_plane(s.t, s.J_t, n0, d0, d_dot=d_dot)
        np.testing.assert_allclose(J, fd(lambda x: dist.point_to_plane(r.state(x).t, r.state(x).J_t, n0, d0)[0], q), atol=TOL)
        Dt = lambda tt: dist.point_to_plane(s.t, s.J_t, n0, d0 + d_dot * tt)[0]  # noqa: E731
        np.testing.assert_allclose(zeta, (Dt(H) - Dt(-H)) / (2 * H), atol=TOL)
        # robot plane (normal = shaft, through tooltip) to a moving point
        p0, v = rng.normal(size=3) * 0.3, rng.normal(size=3)

        def plane_args(st):
            return st.l, float(st.t @ st.l), st.J_l, st.l @ st.J_t + st.t @ st.J_l

        D, J, zeta = dist.plane_to_point(*plane_args(s), p0, v)
        np.testing.assert_allclose(J, fd(lambda x: dist.plane_to_point(*plane_args(r.state(x)), p0)[0], q), atol=TOL)
        Dt = lambda tt: dist.plane_to_point(*plane_args(s), p0 + v * tt)[0]  # noqa: E731
        np.testing.assert_allclose(zeta, (Dt(H) - Dt(-H)) / (2 * H), atol=TOL)


def test_line_to_line_fd_and_residual(arms):
    r, _ = arms
    rng = np.random.default_rng(14)
    for _ in range(N):
        q = random_q(rng, r)
        s = r.state(q)
        line, l, m, l_dot, m_dot = _moving_line(rng)

        def Dq(x):
            st = r.state(x)
            return dist.line_to_line(st.l, st.m, st.J_l, st.J_m, l, m)[0]

        D, J, zeta = dist.line_to_line(s.l, s.m, s.J_l, s.J_m, l, m, l_dot, m_dot)
        np.testing.assert_allclose(J, fd(Dq, q), rtol=1e-5, atol=TOL)
        Dt = lambda tt: dist.line_to_line(s.l, s.m, s.J_l, s.J_m, *line(tt))[0]  # noqa: E731
        np.testing.assert_allclose(zeta, (Dt(H) - Dt(-H)) / (2 * H), rtol=1e-5, atol=TOL)


def _segments(s1, s2):
    return dist.segment_to_segment(
        s1.shaft_start, s1.t, s1.J_shaft_start, s1.J_t, s2.shaft_start, s2.t, s2.J_shaft_start, s2.J_t
    )


def test_segment_to_segment_fd_both_blocks(arms):
    r1, r2 = arms
    rng = np.random.default_rng(15)
    checked = 0
    while checked < N:
        q1, q2 = random_q(rng, r1), random_q(rng, r2)
        sd = _segments(r1.state(q1), r2.state(q2))
        # stay off the closest-point switches (s or u within 1e-4 of a clamp boundary)
        if any(abs(v - b) < 1e-4 for v in (sd.s, sd.u) for b in (0.0, 1.0)) and not (
            sd.s in (0.0, 1.0) or sd.u in (0.0, 1.0)
        ):
            continue
        J1 = fd(lambda x: _segments(r1.state(x), r2.state(q2)).value, q1)
        J2 = fd(lambda x: _segments(r1.state(q1), r2.state(x)).value, q2)
        np.testing.assert_allclose(sd.J1, J1, atol=TOL)
        np.testing.assert_allclose(sd.J2, J2, atol=TOL)
        checked += 1


def _brute_segment_distance(a1, b1, a2, b2):
    """Dense grid over (s, u) in [0, 1]^2, then a bounded local refinement."""
    g = np.linspace(0.0, 1.0, 201)
    P1 = a1 + g[:, None] * (b1 - a1)
    P2 = a2 + g[:, None] * (b2 - a2)
    D = np.sum((P1[:, None, :] - P2[None, :, :]) ** 2, axis=2)
    i, j = np.unravel_index(np.argmin(D), D.shape)
    res = minimize(
        lambda x: np.sum((a1 + x[0] * (b1 - a1) - a2 - x[1] * (b2 - a2)) ** 2),
        [g[i], g[j]], bounds=[(0, 1), (0, 1)], method="L-BFGS-B", options={"ftol": 1e-16, "gtol": 1e-14},
    )
    return min(res.fun, D[i, j])


def _dq_point(p):
    return DQ([0.0, *p])


def _dq_line(p, l):
    return DQ([0.0, *l]) + E_ * DQ([0.0, *np.cross(p, l)])


def test_cross_check_independent_and_dqrobotics():
    rng = np.random.default_rng(16)
    for _ in range(N):
        a1, b1, a2, b2 = (rng.normal(size=3) * 0.05 for _ in range(4))
        s, u = dist.closest_parameters(a1, b1, a2, b2)
        ours = float(np.sum((a1 + s * (b1 - a1) - a2 - u * (b2 - a2)) ** 2))
        assert ours == pytest.approx(_brute_segment_distance(a1, b1, a2, b2), rel=1e-6, abs=1e-14)
        l1 = (b1 - a1) / np.linalg.norm(b1 - a1)
        l2 = (b2 - a2) / np.linalg.norm(b2 - a2)
        dq = DQ_Geometry.line_segment_to_line_segment_squared_distance(
            _dq_line(a1, l1), _dq_point(a1), _dq_point(b1), _dq_line(a2, l2), _dq_point(a2), _dq_point(b2)
        )
        assert ours == pytest.approx(dq, rel=1e-9, abs=1e-15)
        # point-line and point-plane against plain numpy and dqrobotics
        p = rng.normal(size=3) * 0.1
        Dpl, _, _ = dist.point_to_line(p, np.zeros((3, 1)), l1, np.cross(a1, l1))
        proj = a1 + ((p - a1) @ l1) * l1
        assert Dpl == pytest.approx(np.sum((p - proj) ** 2), rel=1e-10, abs=1e-16)
        assert Dpl == pytest.approx(
            DQ_Geometry.point_to_line_squared_distance(_dq_point(p), _dq_line(a1, l1)), rel=1e-9, abs=1e-16
        )
        n = l2
        d_off = float(a2 @ n)
        Dpp, _, _ = dist.point_to_plane(p, np.zeros((3, 1)), n, d_off)
        assert Dpp == pytest.approx((p - a2) @ n, abs=1e-15)
        plane = DQ([0.0, *n]) + E_ * d_off
        assert Dpp == pytest.approx(DQ_Geometry.point_to_plane_distance(_dq_point(p), plane), abs=1e-14)


def test_segment_jacobian_matches_dqrobotics_dispatch(arms):
    """dqrobotics' line_segment_to_line_segment_distance_jacobian (arm 1 block) agrees."""
    r1, r2 = arms
    rng = np.random.default_rng(17)
    agreed = 0
    for _ in range(N):
        q1, q2 = random_q(rng, r1), random_q(rng, r2)
        s1, s2 = r1.state(q1), r2.state(q2)
        sd = _segments(s1, s2)
        Jline = np.vstack((np.zeros((1, 6)), s1.J_l, np.zeros((1, 6)), s1.J_m))
        Jp1 = np.vstack((np.zeros((1, 6)), s1.J_shaft_start))
        Jp2 = np.vstack((np.zeros((1, 6)), s1.J_t))
        Jdq = DQ_Kinematics.line_segment_to_line_segment_distance_jacobian(
            Jline, Jp1, Jp2, _dq_line(s1.t, s1.l), _dq_point(s1.shaft_start), _dq_point(s1.t),
            _dq_line(s2.t, s2.l), _dq_point(s2.shaft_start), _dq_point(s2.t),
        )
        np.testing.assert_allclose(np.ravel(Jdq), sd.J1, atol=1e-9)
        agreed += 1
    assert agreed == N


def test_near_parallel_lines_do_not_blow_up(arms):
    """At exactly parallel and at 1e-9 rad, the line-line value and Jacobian stay bounded
    and continuous; the case is not symmetric (offset and rotated about a generic axis)."""
    r, _ = arms
    q = np.array([0.3, -0.2, 0.9, 0.4, 0.7, -0.5])
    s = r.state(q)
    offset = np.array([0.004, -0.0023, 0.0011])
    offset -= (offset @ s.l) * s.l  # 4.6 mm perpendicular offset
    axis = np.cross(s.l, [0.3, 0.5, 0.8])
    results = []
    for ang in (0.0, 1e-9, 1e-7, 1e-5):
        from vfkit.quat import rotation_matrix

        l2 = rotation_matrix(axis_angle(axis, ang)) @ s.l
        p2 = s.t + offset + 0.07 * s.l
        D, J, _ = dist.line_to_line(s.l, s.m, s.J_l, s.J_m, l2, np.cross(p2, l2))
        assert np.isfinite(D) and np.all(np.isfinite(J))
        assert np.max(np.abs(J)) < 1.0
        results.append(D)
    np.testing.assert_allclose(results[:3], offset @ offset, rtol=1e-3)
    # the segment formulation is smooth there too
    for ang in (0.0, 1e-9):
        from vfkit.quat import rotation_matrix

        l2 = rotation_matrix(axis_angle(axis, ang)) @ s.l
        a2 = s.shaft_start + offset + 0.05 * s.l
        b2 = a2 + 0.25 * l2
        sd = dist.segment_to_segment(s.shaft_start, s.t, s.J_shaft_start, s.J_t, a2, b2, np.zeros((3, 6)), np.zeros((3, 6)))
        assert sd.value == pytest.approx(offset @ offset, rel=1e-6)
        assert np.max(np.abs(sd.J1)) < 1.0
