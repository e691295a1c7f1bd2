"""The generic VFI primitive pairs (vfkit.constraints.pairs, docs/vfi.md section 5): every
variant (workspace primitive fixed or moving, or a primitive of the other arm) has its
Jacobian blocks and its residual checked by finite differences at seeded random
configurations, equals the independent functions of vfkit.distances, runs inside the
compiled kernel with the same rows as the reference backend; the paper's fixtures are
instances of them (same rows); each boundary holds in closed loop with the real Controller
to 0.05 mm in both zones, fixed and moving; and a pair is built from a TOML table."""

import zlib

import numpy as np
import pytest

from conftest import check_distance_fd
from vfkit import distances as dist
from vfkit.constraints import (
    EntrySphere,
    LineLine,
    LinePoint,
    LVFCylinder,
    LVFPlane,
    PlanePoint,
    PointLine,
    PointPlane,
    PointPoint,
    SegmentSegment,
    ShaftShaft,
    TooltipPlane,
    Zone,
)
from vfkit.constraints.pairs import Motion
from vfkit.controller import OPTIMAL, Controller
from vfkit.errors import ConfigError
from vfkit.objectives import Damping, Pose
from vfkit.presets import get_preset, load_presets, make_controller
from vfkit.rowtypes import line_line

DT = 1e-3
TOL_M = 0.05e-3
T_EVAL = 0.37  # a time at which every motion is mid-way (sin and cos both nonzero)


def _q0_states(ws):
    return ws.robots[0].state(ws.q0[:6]), ws.robots[1].state(ws.q0[6:])


def _states(ws, q):
    return ws.robots[0].state(q[:6]), ws.robots[1].state(q[6:])


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _frame(ws):
    """R2's tooltip t2, shaft l2 and two unit directions normal to it (side, up) at q0."""
    _, s2 = _q0_states(ws)
    side = _unit(np.cross(s2.l, [0.0, 0.0, 1.0]))
    up = _unit(np.cross(side, s2.l))
    return s2.t.copy(), s2.l.copy(), side, up


MOVE = dict(velocity_m_s=[0.0004, -0.0002, 0.0003], amplitude_m=0.0015, frequency_hz=0.7, direction=[0.3, 1.0, -0.2])


def variants(ws):
    """Every pair type in each of its forms: workspace primitive fixed, moving, other arm."""
    s1, s2 = _q0_states(ws)
    t2 = s2.t
    out = []
    for zone in ("safe", "restricted"):
        out += [
            PointPoint(arm=1, point=t2 + [0.002, 0, 0], radius_m=0.004, zone=zone),
            PointPoint(arm=1, point=t2 + [0.002, 0, 0], radius_m=0.004, zone=zone, **MOVE),
            PointPoint(arm=1, other_arm=0, radius_m=0.005, zone=zone),
            PointLine(arm=1, point=t2 + [0, 0, 0.003], axis=[1.0, 0.2, 0.1], radius_m=0.002, zone=zone),
            PointLine(arm=0, point=[0.0, 0.004, 0.0], axis=[0.2, 0.1, 1.0], radius_m=0.002, zone=zone, **MOVE),
            PointLine(arm=1, other_arm="R1", radius_m=0.015, zone=zone),
            LinePoint(arm=0, point=ws.entry_points[0], radius_m=0.0025, zone=zone),
            LinePoint(arm=1, point=t2 - 0.02 * s2.l, radius_m=0.003, zone=zone, **MOVE),
            LinePoint(arm=0, other_arm=1, radius_m=0.02, zone=zone),
            PointPlane(arm=1, normal=[0.0, 0.3, 1.0], offset_m=0.001, zone=zone),
            PointPlane(arm=0, normal=[0.2, -0.1, 1.0], offset_m=-0.002, zone=zone, **MOVE),
            PointPlane(arm=1, normal=[1.0, 0.0, 0.0], offset_m=0.0, zone=zone, amplitude_m=0.002, frequency_hz=0.3),
            PlanePoint(arm=0, point=s1.t + 0.005 * s1.l, offset_m=0.003, zone=zone),
            PlanePoint(arm=1, point=t2 + 0.004 * s2.l, offset_m=0.002, zone=zone, **MOVE),
            PlanePoint(arm=0, other_arm=1, offset_m=-0.008, zone=zone),
            LineLine(arm=1, point=t2 + [0, 0, 0.005], axis=[0.0, 1.0, 0.2], radius_m=0.002, zone=zone),
            LineLine(arm=0, point=[0.0, 0.0, 0.004], axis=[0.1, 1.0, 0.3], radius_m=0.002, zone=zone, **MOVE),
            LineLine(arm=0, other_arm=1, radius_m=0.002, zone=zone),
            SegmentSegment(radius_m=0.0035, zone=zone),
            SegmentSegment(arm=1, other_arm=0, radius_m=0.02, zone=zone),
        ]
    return out


def _n_variants():
    from vfkit.workspace import build_workspace

    return len(variants(build_workspace()))


IDS = range(_n_variants())


def _random_q(ws, rng, spread=0.3):
    lo = np.concatenate([r.q_min for r in ws.robots])
    hi = np.concatenate([r.q_max for r in ws.robots])
    return np.clip(ws.q0 + rng.normal(scale=spread, size=12), lo, hi)


def _seed(con, i):
    return zlib.crc32(f"{con.name}:{i}".encode())


# -- math ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("i", IDS)
def test_jacobian_blocks_fd(workspace, i):
    con = variants(workspace)[i]
    check_distance_fd(workspace, con, np.random.default_rng(_seed(con, i)), 20)


@pytest.mark.parametrize("i", IDS)
def test_residual_is_the_distance_rate_of_the_primitives_own_motion(workspace, i):
    """zeta = dD/dt at fixed q (central differences in t): moving primitives are tracked."""
    con = variants(workspace)[i]
    rng = np.random.default_rng(_seed(con, i))
    moving = con.motion.moving
    h = 1e-5
    largest = 0.0
    for _ in range(20):
        st = _states(workspace, _random_q(workspace, rng))
        t = float(rng.uniform(0.0, 5.0))
        _, _, zeta = con.coefficients(st, t)
        fd = (con.coefficients(st, t + h)[0] - con.coefficients(st, t - h)[0]) / (2 * h)
        assert zeta == pytest.approx(fd, rel=1e-6, abs=1e-10), con.name
        if not moving:
            assert zeta == 0.0
        largest = max(largest, abs(zeta))
    if moving:  # not vacuous
        assert largest > 1e-6


def _independent(con, st, t):
    """(D, J over 12 joints, zeta) of ``con`` from vfkit.distances' own functions."""
    a = con.arm
    b = con.other_arm
    sa = st[a]
    J = np.zeros(12)

    def put(arm, block):
        J[6 * arm : 6 * arm + 6] += block

    motion = con.motion
    o, od = (np.array(x) for x in motion(t))
    p = None if getattr(con, "point", None) is None else np.asarray(con.point) + o
    if isinstance(con, PointPoint):
        if b is None:
            D, Ja, zeta = dist.point_to_point(sa.t, sa.J_t, p, od)
        else:
            D, Ja, zeta = dist.point_to_point(sa.t, sa.J_t, st[b].t)
            put(b, dist.point_to_point(st[b].t, st[b].J_t, sa.t)[1])
        put(a, Ja)
    elif isinstance(con, PointLine):
        if b is None:
            u = np.asarray(con.axis)
            D, Ja, zeta = dist.point_to_line(sa.t, sa.J_t, u, np.cross(p, u), np.zeros(3), np.cross(od, u))
        else:
            D, Ja, zeta = dist.point_to_line(sa.t, sa.J_t, st[b].l, st[b].m)
            put(b, dist.line_to_point(st[b].l, st[b].m, st[b].J_l, st[b].J_m, sa.t)[1])
        put(a, Ja)
    elif isinstance(con, LinePoint):
        if b is None:
            D, Ja, zeta = dist.line_to_point(sa.l, sa.m, sa.J_l, sa.J_m, p, od)
        else:
            D, Ja, zeta = dist.line_to_point(sa.l, sa.m, sa.J_l, sa.J_m, st[b].t)
            put(b, dist.point_to_line(st[b].t, st[b].J_t, sa.l, sa.m)[1])
        put(a, Ja)
    elif isinstance(con, PointPlane):
        n = np.asarray(con.normal)
        d0 = con.offset_m + float(o @ n)
        D, Ja, zeta = dist.point_to_plane(sa.t, sa.J_t, n, d0, np.zeros(3), float(od @ n))
        put(a, Ja)
    elif isinstance(con, PlanePoint):
        # the plane of normal l through t: d = <t, l>, J_d = l^T J_t + t^T J_l
        n, d = sa.l, float(sa.t @ sa.l)
        J_d = n @ sa.J_t + sa.t @ sa.J_l
        q = st[b].t if b is not None else p
        D, Ja, zeta = dist.plane_to_point(n, d, sa.J_l, J_d, q, np.zeros(3) if b is not None else od)
        put(a, Ja)
        if b is not None:
            put(b, dist.point_to_plane(st[b].t, st[b].J_t, n, d)[1])
    elif isinstance(con, LineLine):
        if b is None:
            u = np.asarray(con.axis)
            D, Ja, zeta = dist.line_to_line(sa.l, sa.m, sa.J_l, sa.J_m, u, np.cross(p, u), np.zeros(3), np.cross(od, u))
        else:
            sb = st[b]
            D, Ja, zeta = dist.line_to_line(sa.l, sa.m, sa.J_l, sa.J_m, sb.l, sb.m)
            put(b, dist.line_to_line(sb.l, sb.m, sb.J_l, sb.J_m, sa.l, sa.m)[1])
        put(a, Ja)
    elif isinstance(con, SegmentSegment):
        sb = st[b]
        sd = dist.segment_to_segment(sa.shaft_start, sa.t, sa.J_shaft_start, sa.J_t, sb.shaft_start, sb.t, sb.J_shaft_start, sb.J_t)
        D, zeta = sd.value, 0.0
        put(a, sd.J1)
        put(b, sd.J2)
    else:  # pragma: no cover
        raise AssertionError(type(con))
    return D, J, zeta


@pytest.mark.parametrize("i", IDS)
def test_equals_the_distance_functions(workspace, i):
    con = variants(workspace)[i]
    rng = np.random.default_rng(_seed(con, i) + 1)
    for _ in range(20):
        st = _states(workspace, _random_q(workspace, rng))
        t = float(rng.uniform(0.0, 5.0))
        D, blocks, zeta = con.distance(st, t)
        J = np.zeros(12)
        for arm, Jb in blocks:
            J[6 * arm : 6 * arm + 6] += Jb
        D_ref, J_ref, zeta_ref = _independent(con, st, t)
        assert D == pytest.approx(D_ref, rel=1e-10, abs=1e-16), con.name
        np.testing.assert_allclose(J, J_ref, rtol=1e-9, atol=1e-12, err_msg=con.name)
        assert zeta == pytest.approx(zeta_ref, rel=1e-9, abs=1e-15), con.name


def test_line_line_parallel_branch(workspace):
    """Lines closer to parallel than the threshold use the parallel-line distance, in the
    kernel as in Python (and as distances.line_to_line)."""
    assert line_line.PARALLEL_SIN2_THRESHOLD == dist.PARALLEL_SIN2_THRESHOLD
    s1, s2 = _q0_states(workspace)
    for axis in (s2.l, -s2.l):
        con = LineLine(arm=1, point=s2.t + [0.0, 0.0, 0.004], axis=axis, radius_m=0.002, zone="restricted", **MOVE)
        D, blocks, zeta = con.distance((s1, s2), T_EVAL)
        o, od = (np.array(x) for x in con.motion(T_EVAL))
        u, p = np.asarray(con.axis), np.asarray(con.point) + o
        D_ref, J_ref, zeta_ref = dist.line_to_line(s2.l, s2.m, s2.J_l, s2.J_m, u, np.cross(p, u), np.zeros(3), np.cross(od, u))
        assert D == pytest.approx(D_ref, rel=1e-9)
        np.testing.assert_allclose(blocks[0][1], J_ref, atol=1e-12)
        assert zeta == pytest.approx(zeta_ref, rel=1e-9, abs=1e-15)
        _same_rows_on_both_backends(workspace, con, [workspace.q0], [T_EVAL])
    # two arms' parallel shafts: c2 = 0 exactly gives the parallel coefficients, with the
    # second line's moment block of opposite sign (s = sign(l1.l2))
    for s in (1.0, -1.0):
        ga = (0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.003, 0.0, 0.0, 0.0, 0.0)  # t, l, m, s
        gb = (0.0, 0.0, 0.0, 0.0, 0.0, s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        D, c1, c2, _ = line_line.ROW.evaluate(ga, gb, 0.1, 0.1, (0.0,) * line_line.ROW.size, 1, 0.0)
        assert D == pytest.approx(0.003**2)
        assert c1[6:] == tuple(-s * x for x in c2[6:]) and not any(c2[:6])


def _same_rows_on_both_backends(ws, con, qs, ts):
    kw = dict(robots=ws.robots, constraints=[con], objectives=[Damping(arms=[0, 1], weight=1.0, lam=0.1)])
    comp, ref = Controller(**kw), Controller(**kw, backend="reference")
    assert not comp.python_blocks, f"{con.name} runs on the Python fallback"
    for q, t in zip(qs, ts):
        st = _states(ws, q)
        a, b = comp.build(st, t, []), ref.build(st, t, [])
        for x, y in ((a.W, b.W), (a.w, b.w), (a.W, con.rows(st, t)[0]), (a.w, con.rows(st, t)[1])):
            scale = max(float(np.max(np.abs(y))), 1e-300)
            np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-10 * scale, err_msg=con.name)
        # one formula: at the kernel's own states the reference path's row (its row type's
        # geometry run as Python) has the kernel's distance, bound and excess to the bit
        sk = comp.states(q)
        comp.build(sk, t, [])
        _, w, v, rate = con.row(sk, t)
        assert (comp.buffers.w[0], comp.buffers.v[0], comp.buffers.rate[0]) == (w, v, rate), con.name


@pytest.mark.parametrize("i", IDS)
def test_runs_in_the_kernel_with_the_reference_rows(workspace, i):
    con = variants(workspace)[i]
    rng = np.random.default_rng(_seed(con, i) + 2)
    qs = [_random_q(workspace, rng) for _ in range(15)]
    _same_rows_on_both_backends(workspace, con, qs, list(rng.uniform(0.0, 5.0, len(qs))))


# -- the paper's fixtures are compositions of pairs ------------------------------------------------
def test_named_fixtures_are_generic_pairs(workspace):
    ws = workspace
    eta, m = 30.0, 1e-5
    pairs = [
        (EntrySphere(arm=0, center=ws.entry_points[0], radius_m=0.0025, eta=eta, margin_m=m),
         LinePoint(arm=0, point=ws.entry_points[0], radius_m=0.0025, zone="safe", eta=eta, margin_m=m)),
        (EntrySphere(arm=1, center=ws.entry_points[1], radius_m=0.0025, eta=eta, margin_m=m),
         LinePoint(arm=1, point=ws.entry_points[1], radius_m=0.0025, zone=Zone.SAFE, eta=eta, margin_m=m)),
        (LVFCylinder(r_max_m=0.02, eta=eta, margin_m=m),
         LinePoint(arm=0, other_arm=1, radius_m=0.02, zone="safe", eta=eta, margin_m=m)),
        (LVFPlane(side="min", offset_m=-0.008, eta=eta, margin_m=m),
         PlanePoint(arm=0, other_arm=1, offset_m=-0.008, zone="restricted", eta=eta, margin_m=m)),
        (LVFPlane(side="max", offset_m=0.010, eta=eta, margin_m=m),
         PlanePoint(arm=0, other_arm=1, offset_m=0.010, zone="safe", eta=eta, margin_m=m)),
        (ShaftShaft(r_min_m=0.0035, eta=eta, margin_m=m),
         SegmentSegment(radius_m=0.0035, zone="restricted", eta=eta, margin_m=m)),
        (TooltipPlane(arm=1, normal=[0.0, 0.3, 1.0], offset_m=-0.05, side="above", eta=eta, margin_m=m),
         PointPlane(arm=1, normal=[0.0, 0.3, 1.0], offset_m=-0.05, zone="restricted", eta=eta, margin_m=m)),
    ]
    rng = np.random.default_rng(21)
    for named, generic in pairs:
        # the same kernel row: same opcode, arms, zone, gains and geometry parameters
        kn_named, kn_generic = named.kernel_rows()[0], generic.kernel_rows()[0]
        assert kn_named._replace(params=()) == kn_generic._replace(params=()), named.name
        n = len(kn_named.params)
        assert tuple(kn_generic.params[:n]) == tuple(kn_named.params) and not any(kn_generic.params[n:])
        for _ in range(20):
            st = _states(ws, _random_q(ws, rng))
            t = float(rng.uniform(0.0, 5.0))
            (W1, w1), (W2, w2) = named.rows(st, t), generic.rows(st, t)
            np.testing.assert_array_equal(W1, W2, err_msg=named.name)
            np.testing.assert_array_equal(w1, w2, err_msg=named.name)
            assert named.violation(st, t) == generic.violation(st, t)
    # the LVF (cylinder and both planes) as one bundle inside the A3 controller
    a3 = make_controller(get_preset("A3"), ws)
    lvf = [c for c in a3.constraints if c.name.startswith("lvf.")]
    p = get_preset("A3")
    generic = [
        LinePoint(arm=0, other_arm=1, radius_m=p.r_max_m, zone="safe", eta=p.eta_d, margin_m=p.margin_m),
        PlanePoint(arm=0, other_arm=1, offset_m=p.d_pi_min_m, zone="restricted", eta=p.eta_d, margin_m=p.margin_m),
        PlanePoint(arm=0, other_arm=1, offset_m=p.d_pi_max_m, zone="safe", eta=p.eta_d, margin_m=p.margin_m),
    ]
    st = _q0_states(ws)
    for a, b in zip(lvf, generic, strict=True):
        np.testing.assert_array_equal(a.rows(st, 0.0)[0], b.rows(st, 0.0)[0])
        np.testing.assert_array_equal(a.rows(st, 0.0)[1], b.rows(st, 0.0)[1])


# -- closed loop ----------------------------------------------------------------------------------
def _hold(states):
    return [Pose(s.t.copy(), s.r.copy()) for s in states]


def _closed_loop(ws, con, goal, steps=2500, arm=1, ramp_s=1.5):
    """R2's (or ``arm``'s) target ramps to ``goal`` over ramp_s (None: hold still) with the A1
    preset plus ``con``; returns (worst crossing in m, smallest slack in m, was it active)."""
    ctrl = make_controller(get_preset("A1"), ws, extra_constraints=[con])
    assert not ctrl.python_blocks  # the pair runs inside the compiled kernel
    q = ws.q0.copy()
    s0 = ctrl.states(q)
    hold = _hold(s0)
    start = s0[arm].t.copy()
    worst, least, active = 0.0, np.inf, False
    for k in range(steps):
        t = k * DT
        targets = list(hold)
        if goal is not None:
            a = min(t / ramp_s, 1.0)
            targets[arm] = Pose(start + a * (np.asarray(goal) - start), hold[arm].r)
        res = ctrl.step(q, t, targets)
        assert res.status == OPTIMAL, (con.name, k, res.status, res.message)
        worst = max(worst, con.violation(res.states, t))
        (_, _, slack), = con.row_diagnostics(res.states, t)
        least = min(least, slack)
        active |= con.name in res.active
        q = q + DT * res.q_dot
    return worst, least, active


def closed_loop_cases(ws, use_residual=True):
    """(id, constraint, goal of R2's target or None to hold): each boundary pushed against by
    a target beyond it, or (moving) by the primitive itself."""

    def mk(cls, **kw):
        return cls(use_residual=use_residual, **kw)

    t2, l2, side, up = _frame(ws)
    s1, _ = _q0_states(ws)
    osc = dict(amplitude_m=0.003, frequency_hz=0.5)
    approach = dict(velocity_m_s=-0.003 * side)  # toward R2 from its +side
    cases = [
        # keep-in / keep-out spheres
        ("point_point safe fixed", mk(PointPoint, arm=1, point=t2, radius_m=0.004, zone="safe"), t2 + 0.012 * side),
        ("point_point safe moving", mk(PointPoint, arm=1, point=t2, radius_m=0.004, zone="safe", direction=up,
                                               velocity_m_s=0.001 * side, **osc), t2 + 0.012 * side),
        ("point_point restricted fixed", mk(PointPoint, arm=1, point=t2 + 0.006 * side, radius_m=0.003,
                                                    zone="restricted"), t2 + 0.012 * side),
        ("point_point restricted moving", mk(PointPoint, arm=1, point=t2 + 0.006 * side, radius_m=0.003,
                                                     zone="restricted", direction=up, amplitude_m=0.001,
                                                     frequency_hz=1.0, **approach), None),
        ("point_point restricted two arms", mk(PointPoint, arm=1, other_arm="R1", radius_m=0.006, zone="restricted"),
         s1.t.copy()),
        # cylinders about a workspace line
        ("point_line safe fixed", mk(PointLine, arm=1, point=t2, axis=up, radius_m=0.004, zone="safe"), t2 + 0.012 * side),
        ("point_line safe moving", mk(PointLine, arm=1, point=t2, axis=up, radius_m=0.004, zone="safe",
                                             direction=side, **osc), t2 + 0.012 * side),
        ("point_line restricted fixed", mk(PointLine, arm=1, point=t2 + 0.006 * side, axis=up, radius_m=0.003,
                                                  zone="restricted"), t2 + 0.012 * side),
        ("point_line restricted moving", mk(PointLine, arm=1, point=t2 + 0.006 * side, axis=up, radius_m=0.003,
                                                   zone="restricted", **approach), None),
        # the shaft line and a point (entry-sphere-like, and a point to keep clear of)
        ("line_point safe fixed", mk(LinePoint, arm=1, point=t2 - 0.015 * l2, radius_m=0.002, zone="safe"),
         t2 + 0.012 * side),
        ("line_point safe moving", mk(LinePoint, arm=1, point=t2 - 0.015 * l2, radius_m=0.002, zone="safe",
                                             direction=side, **osc), None),
        ("line_point restricted fixed", mk(LinePoint, arm=1, point=t2 + 0.006 * side, radius_m=0.003,
                                                  zone="restricted"), t2 + 0.012 * side),
        ("line_point restricted moving", mk(LinePoint, arm=1, point=t2 + 0.006 * side, radius_m=0.003,
                                                   zone="restricted", **approach), None),
        ("line_point safe two arms", mk(LinePoint, arm=0, other_arm=1, radius_m=0.012, zone="safe"),
         t2 + 0.02 * _unit(t2 - s1.t - ((t2 - s1.t) @ s1.l) * s1.l)),
        # walls
        ("point_plane safe fixed", mk(PointPlane, arm=1, normal=side, offset_m=float(t2 @ side) + 0.003, zone="safe"),
         t2 + 0.012 * side),
        ("point_plane safe moving", mk(PointPlane, arm=1, normal=side, offset_m=float(t2 @ side) + 0.003, zone="safe",
                                               **osc), t2 + 0.012 * side),
        ("point_plane restricted fixed", mk(PointPlane, arm=1, normal=side, offset_m=float(t2 @ side) - 0.003,
                                                    zone="restricted"), t2 - 0.012 * side),
        ("point_plane restricted moving", mk(PointPlane, arm=1, normal=side, offset_m=float(t2 @ side) - 0.004,
                                                     zone="restricted", velocity_m_s=0.003 * side,
                                                     amplitude_m=0.001, frequency_hz=1.0), None),
        # the tooltip's plane (normal along the shaft) and a point: depth stop and leash
        ("plane_point restricted fixed", mk(PlanePoint, arm=1, point=t2 + 0.005 * l2, offset_m=0.0, zone="restricted"),
         t2 + 0.012 * l2),
        ("plane_point restricted moving", mk(PlanePoint, arm=1, point=t2 + 0.005 * l2, offset_m=0.0, zone="restricted",
                                                     velocity_m_s=-0.003 * l2), None),
        ("plane_point safe fixed", mk(PlanePoint, arm=1, point=t2, offset_m=0.003, zone="safe"), t2 - 0.012 * l2),
        ("plane_point safe moving", mk(PlanePoint, arm=1, point=t2, offset_m=0.003, zone="safe", direction=l2, **osc),
         t2 - 0.012 * l2),
        # lines: a workspace line normal to the shaft, and the two shafts' lines
        ("line_line safe fixed", mk(LineLine, arm=1, point=t2 - 0.01 * l2, axis=side, radius_m=0.003, zone="safe"),
         t2 + 0.012 * up),
        ("line_line safe moving", mk(LineLine, arm=1, point=t2 - 0.01 * l2, axis=side, radius_m=0.003, zone="safe",
                                           direction=up, amplitude_m=0.004, frequency_hz=0.5), None),
        ("line_line restricted fixed", mk(LineLine, arm=1, point=t2 - 0.01 * l2 + 0.006 * up, axis=side,
                                                radius_m=0.003, zone="restricted"), t2 + 0.012 * up),
        ("line_line restricted moving", mk(LineLine, arm=1, point=t2 - 0.01 * l2 + 0.006 * up, axis=side,
                                                 radius_m=0.003, zone="restricted", velocity_m_s=-0.003 * up), None),
        ("line_line restricted two arms", mk(LineLine, arm=0, other_arm=1, radius_m=0.002, zone="restricted"),
         t2 + 2.0 * (s1.t - 0.010 * s1.l - t2)),
        # the two shaft segments
        ("segment_segment restricted two arms", mk(SegmentSegment, radius_m=0.0035, zone="restricted"),
         t2 + 2.0 * (s1.t - 0.010 * s1.l - t2)),
        ("segment_segment safe two arms", mk(SegmentSegment, radius_m=0.014, zone="safe"),
         t2 + 0.02 * _unit(t2 - s1.t)),
    ]
    return cases


def _case_ids():
    from vfkit.workspace import build_workspace

    return [c[0] for c in closed_loop_cases(build_workspace())]


@pytest.mark.parametrize("case", _case_ids())
def test_boundary_holds_in_closed_loop(workspace, case):
    (_, con, goal), = [c for c in closed_loop_cases(workspace) if c[0] == case]
    worst, least, active = _closed_loop(workspace, con, goal)
    assert worst <= TOL_M, (case, worst)
    assert least >= -TOL_M
    assert active, f"{case}: the row was never active (the target did not push against it)"
    assert least < 0.3e-3, f"{case}: it stayed {least * 1e3:.2f} mm from its boundary"


@pytest.mark.parametrize("case", ["point_plane safe moving", "line_point safe moving", "point_line restricted moving"])
def test_without_the_residual_a_moving_boundary_is_lagged_and_crossed(workspace, case):
    """The same loops with use_residual=False (the Kapoor-style row): the boundary's own
    motion is not in the row, so the arm lags it and crosses it by far more than 0.05 mm."""
    (_, con, goal), = [c for c in closed_loop_cases(workspace, use_residual=False) if c[0] == case]
    worst, _, _ = _closed_loop(workspace, con, goal)
    assert worst > 4 * TOL_M, (case, worst)


def test_every_type_and_zone_is_driven_in_closed_loop(workspace):
    cases = closed_loop_cases(workspace)
    seen = {(type(c).type_name, c.zone) for _, c, _ in cases}
    from vfkit.constraints.pairs import PAIR_TYPES

    for cls in PAIR_TYPES:
        for zone in Zone:
            assert (cls.type_name, zone) in seen, (cls.type_name, zone)
    moving = {type(c).type_name for _, c, _ in cases if c.motion.moving}
    assert moving == {cls.type_name for cls in PAIR_TYPES} - {"segment_segment"}


# -- TOML and parameter checks --------------------------------------------------------------------
def test_a_pair_from_a_toml_constraints_table(tmp_path, workspace):
    cfg = tmp_path / "pairs.toml"
    cfg.write_text(
        '[PAIRS]\nbase = "A1"\n\n'
        '[[PAIRS.constraints]]\ntype = "point_point"\narm = 2\npoint = "entry2"\nradius_mm = 60.0\n'
        'zone = "safe"\neta = 20.0\nvelocity_m_s = [0.0, 0.0, 0.001]\namplitude_mm = 2.0\n'
        'frequency_hz = 0.5\ndirection = [0.0, 1.0, 0.0]\n\n'
        '[[PAIRS.constraints]]\ntype = "segment_segment"\nradius_mm = 3.5\nzone = "restricted"\n'
        'other_arm = "R2"\npriority = 4\n\n'
        '[[PAIRS.constraints]]\ntype = "plane_point"\narm = 1\nother_arm = 2\noffset_mm = -8.0\n'
        'zone = "restricted"\neta = 30.0\n'
    )
    preset = load_presets(cfg)["PAIRS"]
    ctrl = make_controller(preset, workspace)
    built = {c.name: c for c in ctrl.constraints}
    pp = built["point_point.R2.safe"]
    assert isinstance(pp, PointPoint) and pp.arm == 1 and pp.zone is Zone.SAFE
    assert pp.point == pytest.approx(tuple(workspace.entry_points[1]))
    assert pp.bound_m == pytest.approx(0.06) and pp.eta == 20.0 and pp.margin_m == 1e-5
    assert pp.motion == Motion.build("x", [0, 0, 0.001], 0.002, 0.5, [0, 1, 0])
    ss = built["segment_segment.R1.R2.restricted"]
    assert ss.priority == 4 and ss.bound_m == pytest.approx(0.0035)
    lvf = built["plane_point.R1.R2.restricted"]
    st = _q0_states(workspace)
    np.testing.assert_allclose(lvf.rows(st, 0.0)[0], LVFPlane(side="min", offset_m=-0.008, eta=30.0, margin_m=1e-5).rows(st, 0.0)[0])
    assert not ctrl.python_blocks
    s0 = ctrl.states(workspace.q0)
    res = ctrl.step(workspace.q0, 0.0, _hold(s0))
    assert res.ok and "point_point.R2.safe" in res.diagnostics()


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: PointPoint(arm=0, point=[0, 0, 0], radius_m=0.01, zone="inside"), "point_point.zone"),
        (lambda: PointPoint(arm=0, point=[0, 0, 0], other_arm=1, radius_m=0.01, zone="safe"), "point_point.point"),
        (lambda: PointPoint(arm=0, radius_m=0.01, zone="safe"), "point_point.point"),
        (lambda: PointPoint(arm=1, other_arm="R2", radius_m=0.01, zone="safe"), "point_point.other_arm"),
        (lambda: PointPoint(arm=1, other_arm=0, radius_m=0.01, zone="safe", velocity_m_s=[0, 0, 1]), "point_point.other_arm"),
        (lambda: PointPoint(arm=0, point=[0, 0, 0], radius_m=0.01, zone="safe", amplitude_m=0.001), "point_point.direction"),
        (lambda: PointPoint(arm=0, point=[0, 0, 0], radius_m=0.0, zone="safe"), "point_point.radius_m"),
        (lambda: PointPoint(arm=0, point=[0, 0], radius_m=0.01, zone="safe"), "point_point.point"),
        (lambda: PointPoint(arm=0, point=[0, 0, 0], radius_m=0.01, zone="safe", frequency_hz=-1.0), "point_point.frequency_hz"),
        (lambda: PointPoint(arm=-1, point=[0, 0, 0], radius_m=0.01, zone="safe"), "point_point.arm"),
        (lambda: PointLine(arm=0, point=[0, 0, 0], radius_m=0.01, zone="safe"), "point_line.axis"),
        (lambda: PointLine(arm=0, point=[0, 0, 0], axis=[0, 0, 0], radius_m=0.01, zone="safe"), "point_line.axis"),
        (lambda: LineLine(arm=0, other_arm=1, axis=[0, 0, 1], radius_m=0.01, zone="safe"), "line_line.axis"),
        (lambda: PointPlane(arm=0, normal=[0, 0, 0], offset_m=0.0, zone="safe"), "point_plane.normal"),
        (lambda: PlanePoint(arm=0, point=[0, 0, 0], offset_m=float("nan"), zone="safe"), "plane_point.offset_m"),
        (lambda: SegmentSegment(radius_m=0.01, zone="safe", priority=7), "segment_segment.priority"),
        (lambda: LinePoint(arm=0, point=[0, 0, 0], radius_m=0.01, zone="safe", eta=-1.0), "line_point.eta"),
    ],
)
def test_bad_parameters_name_the_field(make, field):
    with pytest.raises(ConfigError) as e:
        make()
    assert e.value.field == field


def test_controller_refuses_kernel_rows_of_an_arm_it_does_not_have(workspace):
    con = PointPoint(arm=1, point=[0.0, 0.0, 0.0], radius_m=0.01, zone="safe")
    with pytest.raises(ConfigError, match="arm indices"):
        Controller(robots=workspace.robots[:1], constraints=[con], objectives=[Damping(arms=[0], weight=1.0, lam=0.1)])
