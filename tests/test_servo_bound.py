"""The servo mode's stated bound (docs/controller.md, "On a real arm"): a model beyond the
largest margin refused with the field and the value that would do, the braking speed, stops
that brake within the servo's own acceleration (the controller's failed steps and the
safety supervisor's stops) and the supervisor's output kept within it."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from vfkit.controller.servo import (
    BRAKE_FACTOR,
    MAX_MARGIN_RAD,
    SERVO_PRESETS,
    ServoModel,
    braking_speed,
    limit_command,
)
from vfkit.errors import ConfigError
from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller
from vfkit.workspace import with_servos

DT = 1e-3


def test_a_servo_beyond_the_largest_margin_is_refused_naming_the_field_and_the_value(workspace: Any) -> None:
    slow = ServoModel(name="slow", delay_s=0.004, order=1, bandwidth_hz=3.0, a_max=40.0, a_cmd=5.0)
    assert slow.bound(DT).margin_rad > MAX_MARGIN_RAD
    with pytest.raises(ConfigError) as exc:
        make_controller(get_preset("A3"), with_servos(workspace, slow))
    e = exc.value
    assert e.field == "workspace.R1.servo.a_cmd_rad_s2" and e.value == 5.0
    assert "at most" in e.allowed and "Hz (bandwidth_hz)" in e.allowed and "docs/controller.md" in e.allowed
    a_ok = float(e.allowed.split("at most ")[1].split(" ")[0])
    hz = float(e.allowed.split("at least ")[1].split(" ")[0])
    # the values it names are within the bound
    assert dataclasses.replace(slow, a_cmd=0.999 * a_ok).bound(DT).margin_rad <= MAX_MARGIN_RAD
    assert dataclasses.replace(slow, bandwidth_hz=hz * 1.001).bound(DT).margin_rad <= MAX_MARGIN_RAD
    make_controller(get_preset("A3"), with_servos(workspace, dataclasses.replace(slow, a_cmd=0.999 * a_ok)))
    # a refused model changes nothing of a controller already built
    ctrl = make_controller(get_preset("A3"), with_servos(workspace, SERVO_PRESETS["industrial"]))
    before = (ctrl.buffers.servo.copy(), ctrl.joint_limits.q_dot_max.copy(), ctrl.servo_models)
    with pytest.raises(ConfigError):
        ctrl.set_servo([slow, slow])
    assert np.array_equal(before[0], ctrl.buffers.servo) and np.array_equal(before[1], ctrl.joint_limits.q_dot_max)
    assert ctrl.servo_models == before[2]
    noisy = dataclasses.replace(SERVO_PRESETS["industrial"], noise_rad=3e-3)
    with pytest.raises(ConfigError) as exc:
        make_controller(get_preset("A3"), with_servos(workspace, noisy))
    assert exc.value.field == "workspace.R1.servo.noise_rad"


def test_the_speed_is_clamped_so_that_a_braking_stop_slows_every_row_faster_than_its_gain(workspace: Any) -> None:
    m = SERVO_PRESETS["industrial"]
    ctrl = make_controller(get_preset("A3"), with_servos(workspace, m))
    eta = 30.0  # A3's largest row gain (the joint limits' is 10)
    v = m.a_max / m.bound(DT).gain_abs / (BRAKE_FACTOR * eta)
    assert braking_speed(m, m.bound(DT), eta) == pytest.approx(v)
    assert np.allclose(ctrl.joint_limits.q_dot_max, v) and any("braking" in n for n in ctrl.servo_notes)
    # no a_max: nothing to brake against, no clamp
    free = dataclasses.replace(m, a_max=0.0, v_max=0.0)
    assert braking_speed(free, free.bound(DT), eta) == math.inf
    assert np.all(make_controller(get_preset("A3"), with_servos(workspace, free)).joint_limits.q_dot_max == 1.5)


def _pushed(ctrl: Any, k: int, st: Any) -> list[Pose]:
    s = math.sin(math.pi * min(k * DT / 0.2, 1.0))
    return [Pose(st[i].t + s * np.array([0.006, -0.004, 0.003]), st[i].r.copy()) for i in range(2)]


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_a_failed_step_brakes_the_last_command_within_the_servo_acceleration(workspace: Any, backend: str) -> None:
    m = SERVO_PRESETS["industrial"]
    fail = set(range(60, 200))
    ctrl = make_controller(get_preset("A3"), with_servos(workspace, m), backend=backend)
    ctrl.solver_hook = lambda i: i in fail
    a_dt = m.a_max / m.bound(DT).gain_abs * DT
    q = workspace.q0.copy()
    st = ctrl.states(q)
    last = np.zeros(len(q))
    stopped_at = None
    for k in range(260):
        res = ctrl.step(q, k * DT, _pushed(ctrl, k, st))
        x = res.q_dot
        assert np.abs(x - last).max() <= a_dt * (1 + 1e-6) + 1e-12, k  # no velocity step
        if k + 1 in fail:
            assert res.status != "optimal"
            if np.any(last):  # braking along the last command: parallel, shorter
                s = fla_ratio(x, last)
                assert 0.0 <= s < 1.0 and np.allclose(x, s * last, atol=1e-12), k
            if stopped_at is None and not np.any(x):
                stopped_at = k
        last = x
        q = q + DT * x
    assert stopped_at is not None and stopped_at < 60 + 0.7 / a_dt + 2  # at most v / a steps to stand still


def fla_ratio(x: np.ndarray, last: np.ndarray) -> float:
    j = int(np.argmax(np.abs(last)))
    return float(x[j] / last[j])


def test_the_supervisor_stops_by_braking_and_limits_its_output(workspace: Any) -> None:
    from vfkit.safety import SafetySupervisor

    m = SERVO_PRESETS["industrial"]
    ctrl = make_controller(get_preset("A3"), with_servos(workspace, m))
    a_dt = m.a_max / m.bound(DT).gain_abs * DT
    q = workspace.q0.copy()
    st = ctrl.states(q)
    sup = SafetySupervisor(ctrl, [Pose(s.t.copy(), s.r.copy()) for s in st])
    last = np.zeros(len(q))
    for k in range(120):
        packets = _pushed(ctrl, k, st)
        if 60 <= k < 80:  # NaN packets: the guard's velocity scale ramps down (0.1 s)
            packets = [Pose(p.t * math.nan, p.r) for p in packets]
        if k == 70:
            q_in = q * math.nan  # a non-finite state: a safe stop, braking
            out = sup.step(q_in, k * DT, packets)
            assert out.status != "optimal" and np.any(out.q_dot) and np.all(np.abs(out.q_dot) <= np.abs(last))
        else:
            out = sup.step(q, k * DT, packets)
        assert np.abs(out.q_dot - last).max() <= a_dt * (1 + 1e-6) + 1e-12, k
        last = out.q_dot
        q = q + DT * out.q_dot
    # without a servo model the stop is a zero step, as before
    plain = make_controller(get_preset("A3"), workspace)
    sup = SafetySupervisor(plain, [Pose(s.t.copy(), s.r.copy()) for s in st])
    assert sup.step(workspace.q0, 0.0, [None, None]).status == "optimal"
    assert not np.any(sup.step(workspace.q0 * math.nan, 1e-3, [None, None]).q_dot)


def test_limit_command_keeps_the_direction_and_the_acceleration() -> None:
    rng = np.random.default_rng(2)
    for _ in range(200):
        last = rng.normal(size=6)
        want = last + rng.normal(size=6) * rng.choice([1e-3, 0.1])
        a = np.abs(rng.normal(size=6)) * 0.02
        a[rng.random(6) < 0.2] = 0.0  # no limit on those joints
        got, kept = want.copy(), last.copy()
        lam = limit_command(kept, got, a)
        assert np.array_equal(kept, got)
        assert np.allclose(got, last + lam * (want - last))
        assert np.all((np.abs(got - last) <= a * (1 + 1e-9) + 1e-15) | (a == 0.0))
        assert lam == 1.0 or np.any(np.isclose(np.abs(got - last), a) & (a > 0))


def test_stress_draws_servos_beyond_the_bound_and_checks_what_happens_to_them() -> None:
    """``vfkit stress``: a servo too slow for the largest margin is refused by set_servo with
    the field named (nothing runs, the case does not fail); an arm that is not its model is
    stopped by the follow check before it crosses anything."""
    from vfkit.safety.stress import case_seeds, draw_servo_case, run_case

    seeds = case_seeds(29, 200)
    drawn = {s: draw_servo_case(s) for s in seeds}
    kinds = [d["kind"] for d in drawn.values()]
    assert {"ideal", "inside", "beyond_margin", "not_the_model"} <= set(kinds)
    assert drawn == {s: draw_servo_case(s) for s in seeds}  # replayable
    slow = next(s for s in seeds if drawn[s]["kind"] == "beyond_margin")
    c = run_case(slow, 500)
    assert c["servo_refused_field"].startswith("workspace.R1.servo.") and not c["failed"], c["servo_refused"]
    other = next(s for s in seeds if drawn[s]["kind"] == "not_the_model" and drawn[s]["model"].order)
    c = run_case(other, 1500)
    assert c["follow_stop_step"] is not None and not c["crossings"] and not c["failed"], c
