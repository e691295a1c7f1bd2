"""The input guard on its own: rejections (held target, counted, logged), timeout stop/ramp."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from vfkit.errors import ConfigError
from vfkit.objectives import Pose
from vfkit.quat import axis_angle, qmul
from vfkit.safety import GuardConfig, InputGuard, rotation_angle

R0 = axis_angle([0.3, -0.2, 0.9], 0.7)
START = [Pose(np.zeros(3), R0.copy()), Pose(np.array([0.01, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))]


def _guard(**kw: float) -> InputGuard:
    return InputGuard(START, config=GuardConfig(**kw))


def test_good_packets_pass_and_are_renormalised() -> None:
    g = _guard()
    r = R0 * (1.0 + 5e-4)  # within quat_norm_tol
    out = g.update(0.001, [Pose(np.array([0.002, 0.0, 0.0]), r), None])
    assert out.rejected == (None, None)
    np.testing.assert_allclose(out.targets[0].t, [0.002, 0.0, 0.0])
    assert abs(np.linalg.norm(out.targets[0].r) - 1.0) < 1e-15
    np.testing.assert_allclose(out.targets[1].t, START[1].t)  # nothing sent: held
    assert out.scale == 1.0 and not out.stopped
    assert sum(g.log.counts.values()) == 0


@pytest.mark.parametrize(
    ("pose", "reason"),
    [
        (Pose(np.array([math.nan, 0.0, 0.0]), R0), "non_finite"),
        (Pose(np.array([0.0, math.inf, 0.0]), R0), "non_finite"),
        (Pose(np.zeros(3), np.array([math.nan, 0.0, 0.0, 1.0])), "non_finite"),
        (Pose(np.zeros(3), np.array([-math.inf, 0.0, 0.0, 0.0])), "non_finite"),
        (Pose(np.zeros(3), R0 * 1.01), "non_unit_quaternion"),
        (Pose(np.zeros(3), np.zeros(4)), "non_unit_quaternion"),
        (Pose(np.array([0.0, 0.0, 0.0101]), R0), "position_jump"),
        (Pose(np.array([0.1, 0.0, 0.0]), R0), "position_jump"),
        (Pose(np.zeros(3), qmul(axis_angle([1.0, 0.0, 0.0], 0.4), R0)), "rotation_jump"),
        (Pose(np.zeros(2), R0), "bad_shape"),
        ("not a pose", "bad_shape"),
    ],
)
def test_bad_packet_is_rejected_target_held_counted_and_logged(
    pose: Pose, reason: str, caplog: pytest.LogCaptureFixture
) -> None:
    g = _guard()
    with caplog.at_level(logging.WARNING, logger="vfkit.safety"):
        out = g.update(0.001, [pose, START[1]])
    assert out.rejected == (reason, None)
    np.testing.assert_array_equal(out.targets[0].t, START[0].t)
    np.testing.assert_allclose(out.targets[0].r, START[0].r, rtol=0, atol=1e-15)
    assert g.log.counts[reason] == 1
    assert g.log.events[-1].reason == reason and g.log.events[-1].arm == 0
    assert reason in caplog.text and "arm 1" in caplog.text
    # a good packet afterwards is accepted again (the jump is measured from the held target)
    out = g.update(0.002, [Pose(np.array([0.001, 0.0, 0.0]), R0), START[1]])
    assert out.rejected == (None, None)
    np.testing.assert_allclose(out.targets[0].t, [0.001, 0.0, 0.0])


def test_jump_limits_are_configurable_and_antipodal_quaternion_is_no_jump() -> None:
    g = _guard(max_jump_m=0.2, max_jump_rad=1.0)
    out = g.update(0.001, [Pose(np.array([0.1, 0.0, 0.0]), -R0), START[1]])
    assert out.rejected == (None, None)  # -r is the same rotation
    rot = qmul(axis_angle([0.0, 1.0, 0.0], 0.9), R0)
    assert abs(rotation_angle(rot, R0) - 0.9) < 1e-12
    assert g.update(0.002, [Pose(np.array([0.1, 0.0, 0.0]), rot), START[1]]).rejected == (None, None)
    assert g.update(0.003, [Pose(np.array([0.1, 0.0, 0.0]), R0), START[1]]).rejected == (None, None)
    rot2 = qmul(axis_angle([0.0, 1.0, 0.0], 1.1), R0)
    assert g.update(0.004, [Pose(np.array([0.1, 0.0, 0.0]), rot2), START[1]]).rejected == ("rotation_jump", None)


def test_silent_master_ramps_both_arms_to_zero_within_bound_then_back() -> None:
    cfg = GuardConfig(timeout_s=0.05, stop_time_s=0.1)
    g = InputGuard(START, config=cfg)
    dt = 1e-3
    scales = []
    t = 0.0
    for k in range(1, 400):
        t = k * dt
        silent = 100 <= k < 300  # master 2 silent for 200 ms
        out = g.update(t, [START[0], None if silent else START[1]])
        scales.append((t, out.scale, out.stopped))
    by_t = {round(t * 1e3): (s, stopped) for t, s, stopped in scales}
    assert by_t[148][0] == 1.0 and not by_t[148][1]  # 49 ms silence: still within the timeout
    assert by_t[151][1]  # > 50 ms: stopped
    # monotone ramp down to 0 reached no later than timeout + stop_time after the last packet
    downs = [by_t[k][0] for k in range(151, 300)]
    assert all(b <= a for a, b in zip(downs, downs[1:]))
    assert by_t[99 + 50 + 100 + 2][0] == 0.0
    assert by_t[299][0] == 0.0
    # resumed at k = 300: ramps back up to 1 within stop_time
    assert not by_t[300][1] and 0.0 < by_t[300][0] < 0.05
    assert by_t[401 - 2][0] == pytest.approx(1.0)
    assert g.log.counts["master_timeout"] == 1 and g.log.counts["master_resumed"] == 1
    assert g.log.events[0].arm == 1


def test_timeout_while_other_master_sends_still_stops_both_and_counts_once() -> None:
    g = _guard(timeout_s=0.01, stop_time_s=0.02)
    for k in range(1, 60):
        out = g.update(k * 1e-3, [None, START[1]])
    assert out.stopped and out.scale == 0.0
    assert g.log.counts["master_timeout"] == 1


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"max_jump_m": 0.0}, "guard.max_jump_m"),
        ({"max_jump_m": math.nan}, "guard.max_jump_m"),
        ({"max_jump_rad": 4.0}, "guard.max_jump_rad"),
        ({"timeout_s": -1.0}, "guard.timeout_s"),
        ({"stop_time_s": math.inf}, "guard.stop_time_s"),
        ({"quat_norm_tol": 0.7}, "guard.quat_norm_tol"),
        ({"timeout_s": True}, "guard.timeout_s"),
        ({"max_events": 0}, "guard.max_events"),
    ],
)
def test_bad_guard_config_names_the_field(kw: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError) as exc:
        GuardConfig(**kw)
    assert exc.value.field == field


def test_bad_initial_target_and_packet_count_are_config_errors() -> None:
    with pytest.raises(ConfigError) as exc:
        InputGuard([Pose(np.array([math.nan, 0, 0]), R0), START[1]])
    assert exc.value.field == "initial_targets[0]"
    with pytest.raises(ConfigError):
        _guard().update(0.0, [None])


def test_event_log_is_bounded_but_counts_everything() -> None:
    g = InputGuard(START, config=GuardConfig(max_events=5))
    for k in range(20):
        g.update(k * 1e-3, [Pose(np.array([math.nan] * 3), R0), START[1]])
    assert len(g.log.events) == 5 and g.log.counts["non_finite"] == 20 and g.log.total == 20
    assert len(g.log.since(g.log.total - 3)) == 3
