"""Closed-loop behaviour at dt = 1 ms: each constraint pushed against, never crossed by
more than 0.05 mm (1e-3 rad for joints), the QP feasible throughout; and released targets
are reached. Plus the discrete-time pitfalls of docs/controller.md."""

import numpy as np
import pytest

from vfkit.constraints import JointLimits, moving_plane
from vfkit.constraints.plane import SinusoidalOffset
from vfkit.controller import OPTIMAL, Controller
from vfkit.distances import closest_parameters
from vfkit.errors import ConfigError, NonFiniteInputError
from vfkit.objectives import Damping, JointTracking, Pose, PoseTracking
from vfkit.presets import get_preset, make_controller

DT = 1e-3
TOL_M = 0.05e-3


def shaft_distance(states):
    a, b = states
    s, u = closest_parameters(a.shaft_start, a.t, b.shaft_start, b.t)
    c1 = a.shaft_start + s * (a.t - a.shaft_start)
    c2 = b.shaft_start + u * (b.t - b.shaft_start)
    return float(np.linalg.norm(c1 - c2))


def run(ctrl, q, target_fn, steps, t0=0.0):
    """Closed loop; returns final q and per-step (states, result)."""
    log = []
    for k in range(steps):
        t = t0 + k * DT
        states = ctrl.states(q)
        res = ctrl.step(q, t, target_fn(t, states))
        assert res.status == OPTIMAL, (k, res.status, res.message)
        assert np.all(np.isfinite(res.q_dot))
        log.append((states, res))
        q = q + DT * res.q_dot
    return q, log


def worst_violation(ctrl, log):
    worst = {c.name: 0.0 for c in ctrl.constraints}
    for states, _ in log:
        for c in ctrl.constraints:
            worst[c.name] = max(worst[c.name], c.violation(states, 0.0))
    return worst


@pytest.fixture()
def a2(workspace):
    return make_controller(get_preset("A2"), workspace)


@pytest.fixture()
def a3(workspace):
    return make_controller(get_preset("A3"), workspace)


def hold_targets(states):
    return [Pose(s.t.copy(), s.r.copy()) for s in states]


def test_r2_driven_through_r1_shaft(workspace, a2):
    q = workspace.q0.copy()
    s0 = a2.states(q)
    hold = hold_targets(s0)
    # a point on R1's shaft 10 mm behind its tip, and as far again on the other side
    through = s0[0].t - 0.010 * s0[0].l
    goal = s0[1].t + 2.0 * (through - s0[1].t)

    def target(t, states):
        a = min(t / 1.5, 1.0)
        return [hold[0], Pose(s0[1].t + a * (goal - s0[1].t), hold[1].r)]

    q, log = run(a2, q, target, 2500)
    dmin = min(shaft_distance(st) for st, _ in log)
    assert dmin >= get_preset("A2").r_min_m - TOL_M
    # it really pushed: the constraint was active at some step
    assert any("shaft_shaft" in r.active for _, r in log)
    assert all(v <= TOL_M for v in worst_violation(a2, log).values())
    # released: a free target 6 mm further from R1's shaft is reached
    s_end = a2.states(q)
    away = s_end[1].t - s_end[0].t
    away -= (away @ s_end[0].l) * s_end[0].l
    free = s_end[1].t + 0.006 * away / np.linalg.norm(away)

    q, log = run(a2, q, lambda t, st: [hold[0], Pose(free, s_end[1].r)], 1500)
    assert np.linalg.norm(a2.states(q)[1].t - free) < 0.5e-3


def test_entry_sphere_holds_and_release(workspace, a2):
    q = workspace.q0.copy()
    s0 = a2.states(q)
    hold = hold_targets(s0)
    # translate R1's tool sideways by 20 mm: the shaft would leave its entry sphere
    side = np.cross(s0[0].l, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    goal = s0[0].t + 0.02 * side
    q1, log = run(a2, q, lambda t, st: [Pose(goal, hold[0].r), hold[1]], 1500)
    worst = worst_violation(a2, log)
    assert worst["entry_sphere.R1"] <= TOL_M
    assert any("entry_sphere.R1" in r.active for _, r in log)
    # released: back to the start pose
    q1, log = run(a2, q1, lambda t, st: hold, 2000)
    assert np.linalg.norm(a2.states(q1)[0].t - s0[0].t) < 0.5e-3


@pytest.mark.parametrize(
    "direction, name",
    [("radial", "lvf.cylinder"), ("ahead", "lvf.plane_max"), ("behind", "lvf.plane_min")],
)
def test_lvf_region_holds(workspace, a3, direction, name):
    q = workspace.q0.copy()
    s0 = a3.states(q)
    hold = hold_targets(s0)
    l1 = s0[0].l
    radial = s0[1].t - s0[0].t
    radial -= (radial @ l1) * l1
    radial /= np.linalg.norm(radial)
    step = {"radial": 0.03 * radial, "ahead": 0.025 * l1, "behind": -0.025 * l1}[direction]
    goal = s0[1].t + step

    # A3 weights tracking by gamma = 0.01, so the target is only gently tracked: run long
    q, log = run(a3, q, lambda t, st: [hold[0], Pose(goal, hold[1].r)], 3000)
    worst = worst_violation(a3, log)
    assert all(v <= TOL_M for v in worst.values()), worst
    assert any(name in r.active for _, r in log), name


def test_joint_targets_beyond_limits(workspace):
    robots = workspace.robots
    jl = JointLimits(robots, eta=10.0)
    q0 = workspace.q0.copy()
    beyond = q0.copy()
    beyond[[0, 3, 7]] = jl.q_max[[0, 3, 7]] + 0.5
    beyond[[2, 10]] = jl.q_min[[2, 10]] - 0.5
    ctrl = Controller(
        robots=robots, constraints=[], objectives=[JointTracking(q_target=beyond, weight=1.0, eta=20.0)],
        joint_limits=jl,
    )
    hold = hold_targets(ctrl.states(q0))
    # start near the limits so the bound is reached within the run
    q = q0.copy()
    q[[0, 3, 7]] = jl.q_max[[0, 3, 7]] - 0.05
    q[[2, 10]] = jl.q_min[[2, 10]] + 0.05
    worst = 0.0
    for k in range(1500):
        res = ctrl.step(q, k * DT, hold)
        assert res.status == OPTIMAL
        assert np.all(np.abs(res.q_dot) <= jl.q_dot_max + 1e-9)
        q = q + DT * res.q_dot
        worst = max(worst, jl.violation(q))
    assert worst <= 1e-3
    # the target side was reached up to the limit
    assert q[0] == pytest.approx(jl.q_max[0], abs=2e-3)


def _why_vfi(workspace, use_residual, eta_d=30.0, seconds=12.0):
    robot = workspace.robots[0]
    q = workspace.q0[:6].copy()
    s0 = robot.state(q)
    offset = SinusoidalOffset(d0_m=float(s0.t[2]) - 0.030, amplitude_m=0.01, frequency_hz=0.1)
    ctrl = Controller(
        robots=[robot],
        constraints=moving_plane(arm=0, normal=[0, 0, 1], offset=offset, eta=eta_d, use_residual=use_residual),
        objectives=[PoseTracking(arm=0, weight=1.0, alpha=0.999, eta=150.0), Damping(arms=[0], weight=1.0, lam=0.02)],
        joint_limits=JointLimits([robot], q_dot_max=4.0),
    )
    out = []
    for k in range(int(seconds / DT)):
        t = k * DT
        ang = 2 * np.pi * t / 8.0
        target = s0.t + 0.01 * np.array([np.cos(ang) - 1.0, np.sin(ang), 0.0])
        res = ctrl.step(q, t, [Pose(target, s0.r)])
        assert res.status == OPTIMAL, (k, res.message)
        q = q + DT * res.q_dot
        out.append((t, float(robot.state(q).t[2] - offset(t + DT)[0])))
    return np.array(out)


def test_moving_plane_vfi_tracks_and_kapoor_lags(workspace):
    vfi = _why_vfi(workspace, True)
    kap = _why_vfi(workspace, False)
    assert vfi[0, 1] == pytest.approx(0.030, abs=2e-3)  # starts ~30 mm from the plane
    after = vfi[:, 0] > 2.0
    vfi_err = np.max(np.abs(vfi[after, 1]))
    kap_err = np.max(np.abs(kap[after, 1]))
    assert vfi_err < 0.5e-3
    # Kapoor's lag A w / sqrt(eta^2 + w^2) = 0.21 mm at eta_d = 30 (docs/paper.md)
    assert kap_err == pytest.approx(0.01 * 0.2 * np.pi / np.hypot(30.0, 0.2 * np.pi), rel=0.1)
    assert kap_err > 5 * vfi_err


def test_nonfinite_inputs_refused(workspace, a3):
    q = workspace.q0.copy()
    hold = hold_targets(a3.states(q))
    bad_q = q.copy()
    bad_q[4] = np.nan
    with pytest.raises(NonFiniteInputError, match="q"):
        a3.step(bad_q, 0.0, hold)
    with pytest.raises(NonFiniteInputError, match="^t"):
        a3.step(q, float("inf"), hold)
    with pytest.raises(NonFiniteInputError, match=r"targets\[1\].t"):
        a3.step(q, 0.0, [hold[0], Pose(np.array([0.0, np.nan, 0.0]), hold[1].r)])
    with pytest.raises(ConfigError, match="unit quaternion"):
        a3.step(q, 0.0, [hold[0], Pose(hold[1].t, 2.0 * hold[1].r)])


def test_failed_qp_is_a_safe_stop(workspace, a3):
    q = workspace.q0.copy()
    hold = hold_targets(a3.states(q))
    a3.solver_hook = lambda k: True
    res = a3.step(q, 0.0, hold)
    assert res.status == "solver_error" and np.all(res.q_dot == 0.0)
    a3.solver_hook = None
    # an entry sphere 50 mm away is violated, but relaxable (it may be returned to slowly)
    from vfkit.constraints import EntrySphere

    far = Controller(
        robots=workspace.robots,
        constraints=[EntrySphere(arm=0, center=workspace.entry_points[0] + np.array([0.05, 0, 0]), radius_m=0.001, eta=1e6)],
        objectives=a3.objectives,
    )
    res = far.step(q, 0.0, hold)
    assert res.status == "optimal" and res.relaxed == ("entry_sphere.R1",)
    # what no relaxation can satisfy (two boundaries that need opposite motions not to
    # grow) is a safe stop: tests/test_recovery.py::test_what_no_relaxation_satisfies_is_a_safe_stop


def test_daqp_tolerance_rows_hold_tightly(workspace, a3):
    """primal_tol 1e-10 and unit rows: the returned q_dot satisfies every row to 1e-9 of
    its (unit) scale, where daqp's default 1e-6 would accept visible violations."""
    q = workspace.q0.copy()
    s0 = a3.states(q)
    hold = hold_targets(s0)
    goal = Pose(s0[1].t + 0.03 * s0[0].l, hold[1].r)
    for k in range(300):
        st = a3.states(q)
        res = a3.step(q, k * DT, [hold[0], goal])
        qp = a3.build(st, k * DT, [hold[0], goal])
        norms = np.linalg.norm(qp.W, axis=1)
        viol = (qp.W @ res.q_dot - qp.w) / np.maximum(norms, 1e-12)
        assert np.max(viol) < 1e-9
        q = q + DT * res.q_dot


def test_damping_reading_is_an_option(workspace):
    lit = make_controller(get_preset("A3").replace(damping_reading="literal"), workspace)
    trk = make_controller(get_preset("A3"), workspace)
    q = workspace.q0.copy()
    st = trk.states(q)
    hold = hold_targets(st)
    H_lit = lit.build(st, 0.0, hold).H
    H_trk = trk.build(st, 0.0, hold).H
    lam2 = 0.02**2
    # literal: damping at full weight (plus gamma*beta inside F_1); tracking: gamma*beta only
    assert H_lit[0, 0] - H_trk[0, 0] == pytest.approx(lam2, rel=1e-9)
    with pytest.raises(ConfigError, match="damping_reading"):
        get_preset("A3").replace(damping_reading="other")


@pytest.mark.parametrize("preset", ["A2", "A3"])
def test_discrete_time_step_input_no_overshoot(workspace, preset):
    """docs/controller.md (discrete time): a 1 ms Euler step with fast joints can overshoot a continuous-time
    guarantee. vfkit's deliberate choice: joint velocity limits (1.5 rad/s) plus a 0.01 mm
    margin in every bound. A 3 cm step of R2's target (R2 snapping around R1) stays within
    0.05 mm of every boundary."""
    ctrl = make_controller(get_preset(preset), workspace)
    q = workspace.q0.copy()
    s0 = ctrl.states(q)
    hold = hold_targets(s0)
    worst = {c.name: 0.0 for c in ctrl.constraints}
    for goal in (s0[0].t - 0.03 * s0[0].l, s0[1].t + np.array([0.0, 0.03, -0.01]), s0[0].t + 0.02 * s0[0].l):
        q, log = run(ctrl, q, lambda t, st, g=goal: [hold[0], Pose(g, hold[1].r)], 800)
        for name, v in worst_violation(ctrl, log).items():
            worst[name] = max(worst[name], v)
        assert max(np.max(np.abs(r.q_dot)) for _, r in log) <= 1.5 + 1e-9
    assert all(v <= TOL_M for v in worst.values()), worst


def test_keep_out_plane_holds_while_the_target_goes_10_mm_beyond(workspace):
    """A fixed keep-out floor under R2's tooltip (TooltipPlane, 2 mm below it): the target is
    driven 10 mm through it; the tooltip stops at the plane (0.05 mm) and is pushed against it."""
    from vfkit.constraints import TooltipPlane

    base = make_controller(get_preset("A3"), workspace)
    s0 = base.states(workspace.q0)
    z0 = float(s0[1].t[2]) - 0.002
    floor = TooltipPlane(arm=1, normal=[0.0, 0.0, 1.0], offset_m=z0, side="above", eta=10.0)
    ctrl = make_controller(get_preset("A3"), workspace, extra_constraints=[floor])
    assert not ctrl.python_blocks  # it runs inside the compiled kernel
    hold = hold_targets(s0)
    goal = Pose(s0[1].t - np.array([0.0, 0.0, 0.012]), hold[1].r)
    q, log = run(ctrl, workspace.q0.copy(), lambda t, st: [hold[0], goal], 3000)
    lowest = min(float(st[1].t[2]) for st, _ in log)
    assert lowest >= z0 - TOL_M
    assert lowest < z0 + 0.5e-3  # it really pushed against the floor
    assert any(floor.name in r.active for _, r in log)
