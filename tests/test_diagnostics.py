"""ControlResult.diagnostics(): every constraint row's distance, bound and signed slack (m) by
label, and whether it was active. The compiled kernel writes each row's distance into the
step's output buffer; the reference backend (and rows computed in Python) recompute them
from the kept states on call. Both backends agree to 1e-9 m at seeded random
configurations, and the values equal distances computed independently with
vfkit.distances (docs/controller.md, docs/vfi.md)."""

import math

import numpy as np
import pytest

from vfkit import distances as dist
from vfkit.constraints import (
    EntryPointSpeed,
    EntrySphere,
    LineLine,
    LVFCylinder,
    LVFPlane,
    PointPlane,
    PointPoint,
    ShaftShaft,
    VFIConstraint,
    Zone,
)
from vfkit.controller import Controller, RowDiagnostic
from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller


class PythonKeepIn(VFIConstraint):
    """A type without a kernel form (it runs in Python inside the compiled step)."""

    def __init__(self, *, arm, center, radius_m):
        super().__init__(name=f"py_keep_in.R{arm + 1}", zone=Zone.SAFE, eta=10.0, bound_m=radius_m)
        self.arm = arm
        self.center = tuple(float(x) for x in center)

    def coefficients(self, states, t):
        tx, ty, tz = states[self.arm].geom.t
        e = (tx - self.center[0], ty - self.center[1], tz - self.center[2])
        return e[0] ** 2 + e[1] ** 2 + e[2] ** 2, ((self.arm, (2 * e[0], 2 * e[1], 2 * e[2], 0, 0, 0, 0, 0, 0)),), 0.0


def _extra(ws, python_block):
    s2 = ws.robots[1].state(ws.q0[6:])
    out = [
        PointPoint(arm=1, point=s2.t + [0.002, 0.0, 0.0], radius_m=0.008, zone="safe",
                   velocity_m_s=[0.0005, 0.0, 0.0], amplitude_m=0.002, frequency_hz=0.5, direction=[0, 1, 0]),
        PointPlane(arm=0, normal=[0.0, 0.2, 1.0], offset_m=-0.004, zone="restricted", amplitude_m=0.001,
                   frequency_hz=0.3, name="floor.R1"),
        LineLine(arm=0, other_arm=1, radius_m=0.002, zone="restricted"),
    ]
    if python_block:
        out.append(PythonKeepIn(arm=1, center=s2.t, radius_m=0.03))
    return out


def _pair(ws, python_block):
    comp = make_controller(get_preset("A3"), ws, backend="compiled", extra_constraints=_extra(ws, python_block))
    ref = make_controller(get_preset("A3"), ws, backend="reference", extra_constraints=_extra(ws, python_block))
    return comp, ref


def _targets(states, rng):
    out = []
    for s in states:
        r = s.r + rng.normal(scale=0.05, size=4)
        out.append(Pose(s.t + rng.normal(scale=0.005, size=3), r / np.linalg.norm(r)))
    return out


def _independent(con, st, t):
    """(distance_m, bound_m) from vfkit.distances, not from the constraint's own code."""
    s1, s2 = st
    if isinstance(con, EntrySphere):
        s = st[con.arm]
        return math.sqrt(dist.line_to_point(s.l, s.m, s.J_l, s.J_m, con.center)[0]), con.bound_m
    if isinstance(con, ShaftShaft):
        sd = dist.segment_to_segment(s1.shaft_start, s1.t, s1.J_shaft_start, s1.J_t, s2.shaft_start, s2.t, s2.J_shaft_start, s2.J_t)
        return math.sqrt(sd.value), con.bound_m
    if isinstance(con, LVFCylinder):
        return math.sqrt(dist.line_to_point(s1.l, s1.m, s1.J_l, s1.J_m, s2.t)[0]), con.bound_m
    if isinstance(con, LVFPlane):
        n = s1.l
        return dist.plane_to_point(n, float(s1.t @ n), s1.J_l, n @ s1.J_t, s2.t)[0], con.bound_m
    if isinstance(con, PointPoint):
        o, _ = con.motion(t)
        return math.sqrt(dist.point_to_point(s2.t, s2.J_t, np.asarray(con.point) + o)[0]), con.bound_m
    if isinstance(con, PointPlane):
        n = np.asarray(con.normal)
        o, _ = con.motion(t)
        return dist.point_to_plane(s1.t, s1.J_t, n, con.offset_m + float(np.asarray(o) @ n))[0], 0.0
    if isinstance(con, LineLine):
        return math.sqrt(dist.line_to_line(s1.l, s1.m, s1.J_l, s1.J_m, s2.l, s2.m)[0]), con.bound_m
    if isinstance(con, PythonKeepIn):
        return float(np.linalg.norm(st[con.arm].t - np.asarray(con.center))), con.bound_m
    raise AssertionError(type(con))  # pragma: no cover


@pytest.mark.parametrize("python_block", [False, True])
def test_both_backends_give_the_same_diagnostics_equal_to_independent_distances(workspace, python_block):
    comp, ref = _pair(workspace, python_block)
    assert bool(comp.python_blocks) == python_block
    rng = np.random.default_rng(17 + python_block)
    strict = 0
    for spread in (0.0, 0.0003, 0.002, 0.05, 0.2):
        q = workspace.q0 + rng.normal(scale=spread, size=12)
        t = float(rng.uniform(0.0, 4.0))
        targets = _targets(ref.states(q), rng)
        a, b = comp.step(q, t, targets), ref.step(q, t, targets)
        da, db = a.diagnostics(), b.diagnostics()
        assert list(da) == list(comp.labels) == list(db)
        assert a.step_buffer is not None and b.step_buffer is None  # the kernel's own numbers
        for label in comp.labels:
            x, y = da[label], db[label]
            assert isinstance(x, RowDiagnostic)
            for u, v in zip(x[:3], y[:3]):
                assert (math.isnan(u) and math.isnan(v)) or abs(u - v) <= 1e-9, (label, x, y)
            assert x.active == (label in a.active) and y.active == (label in b.active)
        assert (a.status, a.relaxed) == (b.status, b.relaxed)
        assert [da[k].active for k in comp.labels] == [db[k].active for k in comp.labels]
        strict += a.ok and not a.relaxed
        st = b.states
        for con in ref.constraints:
            for label in con.labels:
                d = db[label]
                if isinstance(con, EntryPointSpeed):  # a rate limit: no distance
                    assert math.isnan(d.distance_m) and math.isnan(d.bound_m) and math.isnan(d.slack_m)
                    continue
                distance, bound = _independent(con, st, t)
                assert d.distance_m == pytest.approx(distance, abs=1e-12), label
                assert d.bound_m == bound
                expected = bound - distance if con.zone is Zone.SAFE else distance - bound
                assert d.slack_m == pytest.approx(expected, abs=1e-12), label
                assert max(0.0, -d.slack_m) == pytest.approx(con.violation(st, t), abs=1e-12)
    assert strict >= 2  # some of the configurations need no relaxation


def test_diagnostics_are_kept_by_the_result(workspace):
    """The step buffer is new every step: an earlier result's diagnostics do not change
    when the controller steps again, and they describe that step's configuration."""
    ctrl = make_controller(get_preset("A3"), workspace, extra_constraints=_extra(workspace, False))
    assert ctrl.fused or not ctrl.python_blocks
    q = workspace.q0.copy()
    s0 = ctrl.states(q)
    hold = [Pose(s.t.copy(), s.r.copy()) for s in s0]
    first = ctrl.step(q, 0.0, hold)
    before = first.diagnostics()
    goal = Pose(s0[1].t + 0.02 * s0[0].l, hold[1].r)
    for k in range(1, 400):
        res = ctrl.step(q, k * 1e-3, [hold[0], goal])
        q = q + 1e-3 * res.q_dot
    assert first.diagnostics() == before
    later = res.diagnostics()
    assert later["lvf.plane_max"].distance_m > before["lvf.plane_max"].distance_m + 1e-3
    assert later["lvf.plane_max"].slack_m >= -0.05e-3
    assert "lvf.plane_max" in res.active and later["lvf.plane_max"].active


def test_diagnostics_of_a_failed_step_and_of_a_bare_result(workspace):
    ctrl = make_controller(get_preset("A2"), workspace)
    q = workspace.q0.copy()
    hold = [Pose(s.t.copy(), s.r.copy()) for s in ctrl.states(q)]
    ctrl.solver_hook = lambda k: True
    res = ctrl.step(q, 0.0, hold)
    assert res.status == "solver_error"
    d = res.diagnostics()
    assert set(d) == set(ctrl.labels) and not any(x.active for x in d.values())
    assert d["shaft_shaft"].distance_m == pytest.approx(0.0104403, abs=1e-6)
    from vfkit.controller import ControlResult

    assert ControlResult(np.zeros(12), "optimal", (), 0.0, 0.0, 0.0).diagnostics() == {}


def test_the_kernel_writes_each_rows_distance(workspace):
    """The compiled step's buffer holds D (squared or signed) of each kernel row after the
    arm states, as the reference constraint computes it."""
    ctrl = make_controller(get_preset("A3"), workspace, extra_constraints=_extra(workspace, False))
    ref = Controller(robots=ctrl.robots, constraints=ctrl.constraints, objectives=ctrl.objectives,
                     joint_limits=ctrl.joint_limits, backend="reference")
    rng = np.random.default_rng(5)
    q = workspace.q0 + rng.normal(scale=0.05, size=12)
    res = ctrl.step(q, 1.3, [Pose(s.t, s.r) for s in ctrl.states(q)])
    flat = res.step_buffer.reshape(-1)
    st = ref.states(q)
    k = 0
    for con in ctrl.constraints:
        for _ in con.labels:
            if isinstance(con, VFIConstraint):
                D = con.coefficients(st, 1.3)[0]
                assert flat[2 * ctrl.buffers.ns + k] == pytest.approx(D, rel=1e-10, abs=1e-18), con.name
            k += 1
