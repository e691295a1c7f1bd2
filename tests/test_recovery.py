"""Never stuck: starts outside the fixtures (shafts outside their entry spheres, R2's tooltip
outside the LVF, shafts touching, a joint at its limit) and random bumps of the start pose.
The strict QP is infeasible there; rows give way by priority, a violated boundary only down to
"its excess does not grow", so every step is solved, each violated boundary is returned to and
no hard boundary is crossed. Closed loop at dt = 1 ms."""

import os

import numpy as np
import pytest

from vfkit.constraints import JointLimits, RowConstraint
from vfkit.controller import INFEASIBLE, OPTIMAL, PRIMAL_TOL, Controller, excess_growth_tolerance
from vfkit.distances import line_to_point
from vfkit.layout import K_T
from vfkit.objectives import Damping, Pose, PoseTracking
from vfkit.presets import get_preset, make_controller

DT = 1e-3
TOL_M = 0.05e-3
#: how much a violated boundary's distance may grow in one step beyond the Euler step's
#: second-order term (docs/controller.md, "When rows conflict"): excess_growth_tolerance with
#: |W_k| <= 2 d |grad d| for a squared distance row (D = d^2, so a growth of D by x is one of d
#: by x / 2d), |grad d| <= sqrt(12) m/rad (no point of the VS050 and its instrument is 1 m
#: from a joint axis), plus the round-off of evaluating d from 0.5 m coordinates (a few ulp:
#: 1e-15 m). About 7e-13 m.
STEP_TOL_M = excess_growth_tolerance(np.sqrt(12.0) * 1.0, DT, PRIMAL_TOL) + 1e-15


def step_allowance(e0, e1):
    """The most a keep-in squared-distance row's distance |e| may grow over one step with a
    non-increasing first-order prediction: D = |e|^2 changes by 2 e0.de + |de|^2 with the
    first part <= 0 (up to the solver: STEP_TOL_M), so d grows by at most
    |de|^2 / (|e0| + |e1|) (docs/controller.md, "The tolerance")."""
    de = np.asarray(e1) - np.asarray(e0)
    return float(de @ de) / (float(np.linalg.norm(e0)) + float(np.linalg.norm(e1))) + STEP_TOL_M


def entry_offset(ws, states, arm):
    """e = p x l - m: the offset of the entry point from the shaft line (|e| its distance)."""
    g = states[arm].geom
    return np.cross(ws.entry_points[arm], g.l) - np.asarray(g.m)


def never_grows(offsets, until):
    """(worst growth beyond the allowance, step) over the steps before ``until``."""
    d = [float(np.linalg.norm(e)) for e in offsets]
    worst = max((d[k + 1] - d[k] - step_allowance(offsets[k], offsets[k + 1]), k) for k in range(until))
    return worst
SLOW = bool(os.environ.get("VFKIT_SLOW"))


def entry_distance(ws, states, arm):
    s = states[arm]
    return float(np.sqrt(line_to_point(s.l, s.m, s.J_l, s.J_m, ws.entry_points[arm])[0]))


def moved(ws, arm, offset, steps=2500):
    """q with ``arm``'s tooltip moved by ``offset`` (world m), orientation held, by a
    controller with joint limits only (no fixture)."""
    robots = ws.robots
    free = Controller(
        robots=robots, constraints=[],
        objectives=[PoseTracking(arm=i, weight=1.0, alpha=0.999, eta=50.0) for i in range(2)]
        + [Damping(arms=[0, 1], weight=1.0, lam=0.02)],
        joint_limits=JointLimits(robots, q_dot_max=1.5),
    )
    q = ws.q0.copy()
    s0 = free.states(q)
    goal = [Pose(s.t.copy(), s.r.copy()) for s in s0]
    goal[arm] = Pose(s0[arm].t + offset, s0[arm].r.copy())
    for k in range(steps):
        q = q + DT * free.step(q, k * DT, goal).q_dot
    return q


def lateral(ws, arm):
    """A unit vector normal to ``arm``'s shaft at the start pose."""
    l = ws.robots[arm].state(ws.q0[6 * arm : 6 * arm + 6]).l
    u = np.cross(l, [0.0, 0.0, 1.0])
    return u / np.linalg.norm(u)


def hold(states):
    return [Pose(s.t.copy(), s.r.copy()) for s in states]


def recover(ctrl, q, steps, targets=None):
    """Closed loop from q; returns the per-step states, results and final q."""
    log = []
    tg = targets or hold(ctrl.states(q))
    for k in range(steps):
        res = ctrl.step(q, k * DT, tg)
        log.append(res)
        q = q + DT * res.q_dot
    return log, q


@pytest.mark.parametrize("arm", [0, 1])
@pytest.mark.parametrize("outside_mm", [5, 10, 20, 50])
def test_shaft_outside_its_entry_sphere_returns(workspace, arm, outside_mm):
    ctrl = make_controller(get_preset("A3"), workspace)
    r = ctrl.constraints[arm].bound_m
    q0 = moved(workspace, arm, (r + outside_mm * 1e-3) * lateral(workspace, arm))
    d_start = entry_distance(workspace, ctrl.states(q0), arm)
    assert d_start > r + 0.8 * outside_mm * 1e-3  # really outside by about that much
    log, q = recover(ctrl, q0, 2000)
    assert all(res.status == OPTIMAL for res in log), {res.status for res in log}
    d = [entry_distance(workspace, res.states, arm) for res in log]  # at q_k, before step k
    inside = next(k for k, v in enumerate(d) if v <= r)
    # the distance never grows (beyond the solver's tolerance and the Euler step's second-order
    # term) until the shaft is back inside
    worst, k = never_grows([entry_offset(workspace, res.states, arm) for res in log], inside)
    assert worst <= 0.0, (worst, k)
    assert inside * DT < 2.0
    assert max(d[inside:]) <= r + TOL_M  # and stays inside
    # no hard boundary crossed on the way: joint limits; the other arm stays in its sphere
    jl = ctrl.joint_limits
    assert max(jl.violation(np.concatenate([s.q for s in res.states])) for res in log) <= 1e-9  # solver tolerance
    other = 1 - arm
    assert max(entry_distance(workspace, res.states, other) for res in log) <= r + TOL_M
    if outside_mm >= 20:  # there the strict QP is infeasible: rows gave way, and said so
        assert ctrl.relaxed_steps > 0 and any(res.relaxed for res in log)


def _violations(ctrl, states, t=0.0):
    return {c.name: c.violation(states, t) for c in ctrl.constraints}


def test_tooltip_outside_the_lvf_returns(workspace):
    ctrl = make_controller(get_preset("A3"), workspace)
    s0 = ctrl.states(workspace.q0)
    radial = s0[1].t - s0[0].t
    radial -= (radial @ s0[0].l) * s0[0].l
    radial /= np.linalg.norm(radial)
    r_now = float(np.linalg.norm(np.cross(s0[1].t - s0[0].t, s0[0].l)))
    q0 = moved(workspace, 1, (get_preset("A3").r_max_m - r_now + 0.006) * radial)
    v0 = _violations(ctrl, ctrl.states(q0))
    assert v0["lvf.cylinder"] > 0.004
    log, _ = recover(ctrl, q0, 2000)
    assert all(res.status == OPTIMAL for res in log)
    v = [_violations(ctrl, res.states)["lvf.cylinder"] for res in log]
    back = next(k for k, x in enumerate(v) if x == 0.0)
    # R2's tooltip's offset from R1's shaft line: t2 x l1 - m1
    offs = [np.cross(res.states[1].t, res.states[0].l) - res.states[0].m for res in log]
    worst, k = never_grows(offs, back)
    assert worst <= 0.0, (worst, k)
    assert back * DT < 2.0
    for res in log:  # nothing that held at the start is crossed on the way
        for name, x in _violations(ctrl, res.states).items():
            if v0[name] == 0.0:
                assert x <= TOL_M, (name, x)


def test_touching_shafts_separate(workspace):
    ctrl = make_controller(get_preset("A2"), workspace)
    s0 = ctrl.states(workspace.q0)
    # R2's tooltip onto R1's shaft, 10 mm behind R1's tip: the shafts touch (0 < r_min)
    through = s0[0].t - 0.010 * s0[0].l
    q0 = moved(workspace, 1, through - s0[1].t, steps=4000)
    v0 = _violations(ctrl, ctrl.states(q0))
    assert v0["shaft_shaft"] > 0.002
    log, _ = recover(ctrl, q0, 2000)
    assert all(res.status == OPTIMAL for res in log)
    v = [_violations(ctrl, res.states)["shaft_shaft"] for res in log]
    back = next(k for k, x in enumerate(v) if x == 0.0)
    assert max(v[k + 1] - v[k] for k in range(back)) <= STEP_TOL_M
    assert back * DT < 2.0


def test_joint_at_its_limit(workspace):
    """R2's shaft 20 mm outside its sphere while two of its joints sit at their limits (the
    limits are set at the start values): the return uses the other joints, and no limit is
    crossed."""
    base = make_controller(get_preset("A3"), workspace)
    r = base.constraints[1].bound_m
    q0 = moved(workspace, 1, (r + 0.020) * lateral(workspace, 1))
    jl = JointLimits(workspace.robots, eta=base.joint_limits.eta, q_dot_max=1.5)
    jl.q_max[7] = q0[7]  # joint 2 of R2 at its upper limit
    jl.q_min[9] = q0[9]  # joint 4 of R2 at its lower limit
    ctrl = Controller(robots=base.robots, constraints=base.constraints, objectives=base.objectives, joint_limits=jl)
    log, _ = recover(ctrl, q0, 2000)
    assert all(res.status == OPTIMAL for res in log)
    assert max(jl.violation(np.concatenate([s.q for s in res.states])) for res in log) <= 1e-9  # solver tolerance
    d = [entry_distance(workspace, res.states, 1) for res in log]
    inside = next(k for k, v in enumerate(d) if v <= r)
    worst, k = never_grows([entry_offset(workspace, res.states, 1) for res in log], inside)
    assert worst <= 0.0, (worst, k)
    assert max(_violations(ctrl, log[-1].states).values()) == 0.0


@pytest.mark.parametrize("n_configs", [200 if SLOW else 40])
def test_random_bumps_never_stuck(workspace, n_configs):
    """ws.q0 + N(0, 0.05 rad) (shafts 10-160 mm from their entry points): every step is
    solved and every boundary is back within 2 s (200 configurations with VFKIT_SLOW=1)."""
    ctrl = make_controller(get_preset("A3"), workspace)
    rng = np.random.default_rng(2026)
    worst_return = 0.0
    for _ in range(n_configs):
        q = workspace.q0 + rng.normal(scale=0.05, size=12)
        ctrl.reset()
        tg = hold(ctrl.states(q))
        back = None
        for k in range(2000):
            res = ctrl.step(q, k * DT, tg)
            assert res.status == OPTIMAL, (res.status, res.message)
            q = q + DT * res.q_dot
            if max(_violations(ctrl, res.states).values()) == 0.0:
                back = k * DT
                break
        assert back is not None
        worst_return = max(worst_return, back)
    assert worst_return < 2.0


class Runaway(RowConstraint):
    """A violated boundary that runs away: v = 1, dv/dt = sign * vx_1 + 0.1 where vx_1 is
    R1's tooltip x velocity. Not growing needs sign * vx_1 <= -0.1 m/s."""

    def __init__(self, sign):
        self.sign = sign
        self.name = f"runaway{'+' if sign > 0 else '-'}"

    @property
    def labels(self):
        return (self.name,)

    def fill_rows(self, states, t, C, w, v, rate):
        C[0, K_T.start] = self.sign
        v[0] = 1.0
        rate[0] = 0.1
        w[0] = -1.0


def test_what_no_relaxation_satisfies_is_a_safe_stop(workspace):
    """Two violated boundaries, one needing vx_1 <= -0.1 and the other vx_1 >= 0.1 not to
    grow: no relaxation satisfies both, so the step is a safe stop (zero q_dot)."""
    robots = workspace.robots
    ctrl = Controller(
        robots=robots, constraints=[Runaway(1.0), Runaway(-1.0)],
        objectives=[Damping(arms=[0, 1], weight=1.0, lam=0.1)], joint_limits=JointLimits(robots),
    )
    q = workspace.q0.copy()
    res = ctrl.step(q, 0.0, hold(ctrl.states(q)))
    assert res.status == INFEASIBLE and np.all(res.q_dot == 0.0), res
    assert "relaxed" in res.message
    # one of them alone is relaxable: the step is solved, the row is reported as given way
    one = Controller(
        robots=robots, constraints=[Runaway(1.0)], objectives=[Damping(arms=[0, 1], weight=1.0, lam=0.1)],
        joint_limits=JointLimits(robots),
    )
    res = one.step(q, 0.0, hold(one.states(q)))
    assert res.status == OPTIMAL and res.relaxed == ("runaway+",)
    vx = (one.states(q)[0].J_t[0] @ res.q_dot[:6])
    assert vx <= -0.1 + 1e-9  # exactly "does not grow", no further relaxation
    assert one.relaxed_steps == 1 and one.relaxed_counts == {"runaway+": 1}
