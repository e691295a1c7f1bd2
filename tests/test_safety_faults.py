"""Fault injection through the supervisor into the real controller (A3): solver failures,
a silenced master, NaN poses, bad solutions, and a start state outside the fixtures."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vfkit.ik import solve_tip_direction
from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller
from vfkit.safety import GuardConfig, SafetySupervisor
from vfkit.workspace import build_workspace

WS = build_workspace()
DT = 1e-3


def _setup(preset: str = "A3", q0: np.ndarray | None = None, **guard_kw: float):  # type: ignore[no-untyped-def]
    ctrl = make_controller(get_preset(preset), WS)
    q = WS.q0.copy() if q0 is None else q0.copy()
    states = ctrl.states(q)
    start = [Pose(s.t.copy(), s.r.copy()) for s in states]
    sup = SafetySupervisor(ctrl, start, config=GuardConfig(**guard_kw))
    return ctrl, sup, q, start


def _moving_targets(start: list[Pose], t: float) -> list[Pose]:
    """R2's target on a 4 mm circle at 1 Hz (enough to keep q_dot well away from zero)."""
    p = start[1].t + 0.004 * np.array([math.cos(2 * math.pi * t) - 1.0, math.sin(2 * math.pi * t), 0.0])
    return [start[0], Pose(p, start[1].r)]


def test_solver_failure_on_chosen_steps_is_a_logged_safe_stop_then_resumes() -> None:
    ctrl, sup, q, start = _setup()
    failing = {50, 51, 52, 200}
    ctrl.solver_hook = lambda k: k in failing
    statuses = []
    for k in range(300):
        out = sup.step(q, k * DT, _moving_targets(start, k * DT))
        statuses.append(out.status)
        if k + 1 in failing:
            assert out.status == "solver_fault"
            assert np.array_equal(out.q_dot, np.zeros(12))
            assert out.events and out.events[-1].reason == "solver_fault"
            assert "solver_error" in out.events[-1].detail
        else:
            assert out.status == "optimal"
        q = q + DT * out.q_dot
    assert statuses[53] == "optimal" and np.linalg.norm(sup.step(q, 0.3, _moving_targets(start, 0.3)).q_dot) > 0
    assert sup.counts["solver_fault"] == 4 and sup.safe_stops == 4


def replace(res, **changes):  # type: ignore[no-untyped-def]
    """ControlResult with some fields changed (a NamedTuple or a dataclass)."""
    if hasattr(res, "_replace"):
        return res._replace(**changes)
    return dataclasses.replace(res, **changes)


class _FakeController:
    """Wraps the real controller and corrupts its answer on chosen steps (test double for
    the cases the real QP does not produce on demand: infeasible, out-of-limit, NaN)."""

    def __init__(self, inner, bad: dict[int, str]) -> None:  # type: ignore[no-untyped-def]
        self.inner = inner
        self.joint_limits = inner.joint_limits
        self.constraints = inner.constraints
        self.bad = bad
        self.k = 0

    def states(self, q):  # type: ignore[no-untyped-def]
        return self.inner.states(q)

    def step(self, q, t, targets):  # type: ignore[no-untyped-def]
        self.k += 1
        res = self.inner.step(q, t, targets)
        kind = self.bad.get(self.k)
        if kind == "infeasible":
            return replace(res, q_dot=np.zeros(12), status="infeasible", message="daqp exitflag -1")
        if kind == "too_fast":
            return replace(res, q_dot=np.full(12, 2.0 * float(self.joint_limits.q_dot_max[0])))
        if kind == "nan":
            return replace(res, q_dot=np.full(12, math.nan))
        return res


@pytest.mark.parametrize(
    ("kind", "reason"),
    [("infeasible", "solver_fault"), ("too_fast", "velocity_limit"), ("nan", "non_finite_q_dot")],
)
def test_infeasible_or_out_of_limit_or_nan_result_is_a_safe_stop(kind: str, reason: str) -> None:
    ctrl, _, q, start = _setup()
    fake = _FakeController(ctrl, {10: kind})
    sup = SafetySupervisor(fake, start)
    for k in range(30):
        out = sup.step(q, k * DT, _moving_targets(start, k * DT))
        if k == 9:
            assert out.status == reason and np.array_equal(out.q_dot, np.zeros(12))
        else:
            assert out.status == "optimal"
            assert np.all(np.abs(out.q_dot) <= ctrl.joint_limits.q_dot_max)
        q = q + DT * out.q_dot
    assert sup.counts[reason] == 1


def test_silenced_master_stops_both_arms_within_the_bound_then_resumes() -> None:
    ctrl, sup, q, start = _setup(timeout_s=0.05, stop_time_s=0.1)
    vmax = ctrl.joint_limits.q_dot_max
    speeds, scales = [], []
    for k in range(900):
        t = k * DT
        targets = _moving_targets(start, t)
        packets: list[Pose | None] = list(targets)
        if 200 <= k < 600:
            packets[0] = None  # master 1 silent for 400 ms
        out = sup.step(q, t, packets)
        speeds.append(float(np.max(np.abs(out.q_dot))))
        scales.append(out.scale)
        assert out.status == "optimal"
        assert np.all(np.abs(out.q_dot) <= vmax * (1 + 1e-6))
        q = q + DT * out.q_dot
    # the last packet was at k = 199: timeout after 50 ms, zero within a further 100 ms
    assert speeds[190] > 1e-3
    assert max(speeds[199 + 50 + 100 + 2 : 600]) == 0.0
    # the velocity scale ramps down (never up) from the timeout to zero, and back up after
    down = scales[250:352]
    assert down[0] < 1.0 and down[-1] == 0.0 and all(b <= a for a, b in zip(down, down[1:]))
    assert speeds[252] > 0.0  # a ramp, not a jump to zero
    up = scales[600:702]
    assert up[0] > 0.0 and up[-1] == pytest.approx(1.0) and all(b >= a for a, b in zip(up, up[1:]))
    # resumes when master 1 sends again and tracks the moving target
    assert max(speeds[700:900]) > 1e-3
    assert sup.counts["master_timeout"] == 1 and sup.counts["master_resumed"] == 1
    assert set(sup.counts) == {"master_timeout", "master_resumed"}


def test_nan_poses_are_rejected_and_the_arms_keep_tracking_the_held_target() -> None:
    ctrl, sup, q, start = _setup()
    for k in range(400):
        t = k * DT
        packets: list[Pose | None] = list(_moving_targets(start, t))
        if 100 <= k < 140:
            packets[1] = Pose(np.array([math.nan, 0.0, 0.0]), start[1].r)
        if 120 <= k < 130:
            packets[0] = Pose(start[0].t, np.array([math.inf, 0.0, 0.0, 0.0]))
        out = sup.step(q, t, packets)
        assert out.status == "optimal" and np.isfinite(out.q_dot).all()
        q = q + DT * out.q_dot
    assert sup.counts["non_finite"] == 50 and sup.safe_stops == 0
    assert np.isfinite(q).all()


def test_non_finite_joint_reading_is_a_safe_stop_not_an_exception() -> None:
    _, sup, q, start = _setup()
    bad = q.copy()
    bad[3] = math.nan
    out = sup.step(bad, 0.0, start)
    assert out.status == "non_finite_state" and np.array_equal(out.q_dot, np.zeros(12))
    assert sup.step(q, 0.001, start).status == "optimal"


def _r2_moved(offset: np.ndarray) -> np.ndarray:
    """q0 with R2's tooltip moved by ``offset`` (m), its shaft still through its entry point."""
    ctrl = make_controller(get_preset("A3"), WS)
    s = ctrl.states(WS.q0)
    tip = s[1].t + offset
    d = tip - WS.entry_points[1]
    q2 = solve_tip_direction(WS.robots[1], tip=tip, direction=d / np.linalg.norm(d), q0=WS.q0[6:])
    return np.concatenate([WS.q0[:6], q2])


def _radial() -> np.ndarray:
    ctrl = make_controller(get_preset("A3"), WS)
    s = ctrl.states(WS.q0)
    l1, t2 = s[0].l, s[1].t
    r = t2 - (t2 @ l1) * l1
    return r / np.linalg.norm(r)


@pytest.mark.parametrize(
    ("name", "offset"),
    [
        ("lvf.cylinder", 0.014 * _radial()),  # 24 mm from R1's shaft (r_max 20 mm)
        ("lvf.plane_max", 0.010 * WS.shaft_directions[0]),  # 13 mm along R1's shaft (d_max 10 mm)
        ("lvf.plane_min", -0.014 * WS.shaft_directions[0]),  # -11 mm along R1's shaft (d_min -8 mm)
    ],
)
def test_start_outside_a_fixture_is_driven_back_without_infeasibility(name: str, offset: np.ndarray) -> None:
    q0 = _r2_moved(offset)
    ctrl, sup, q, start = _setup(q0=q0)
    states = ctrl.states(q)
    v0 = next(c for c in ctrl.constraints if c.name == name).violation(states, 0.0)
    assert v0 > 1e-3  # really outside, by more than a millimetre
    others = [c for c in ctrl.constraints if c.name != name and hasattr(c, "violation")]
    assert all(c.violation(states, 0.0) == 0.0 for c in others)
    history = []
    for k in range(800):
        out = sup.step(q, k * DT, start)  # the operator keeps asking for the outside pose
        assert out.status == "optimal", out.status
        st = out.result.states
        history.append(next(c for c in ctrl.constraints if c.name == name).violation(st, k * DT))
        assert all(c.violation(st, k * DT) <= 5e-5 for c in others)
        q = q + DT * out.q_dot
    assert all(b <= a + 1e-12 for a, b in zip(history, history[1:]))  # monotone approach
    assert history[-1] == 0.0
    assert sup.safe_stops == 0
