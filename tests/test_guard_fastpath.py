"""The input guard's compiled per-cycle path (``InputGuard._update_two`` and the per-packet
``_fast_accept``) changes nothing but the speed: over a seeded random packet stream with
NaN and inf, jumps, non-unit quaternions, bad shapes, other dtypes, resyncs, silences
long enough to time out and a clock that now and then stands still or steps back, it gives the same outputs and the same events, bit for bit, as the
guard's Python path alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vfkit.objectives import Pose
from vfkit.quat import axis_angle, qmul
from vfkit.safety import GuardConfig, InputGuard

R0 = axis_angle([0.3, -0.2, 0.9], 0.7)
START = [Pose(np.zeros(3), R0.copy()), Pose(np.array([0.01, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))]


def _python_only(g: InputGuard) -> InputGuard:
    g._update_two = lambda now_s, packets: None  # type: ignore[method-assign]  # noqa: SLF001
    g._fast_accept = lambda a, p: False  # type: ignore[method-assign]  # noqa: SLF001
    return g


def _packet(rng: np.random.Generator, held: Pose) -> object:
    kind = rng.choice(
        ["good"] * 12 + ["antipodal", "near_unit", "non_unit", "nan", "inf", "pos_jump", "rot_jump",
                         "bad_shape", "int", "list", "not_pose", "zero_quat"]
    )
    t = held.t + rng.normal(scale=1e-3, size=3)
    r = qmul(axis_angle(rng.normal(size=3), float(rng.uniform(0.0, 0.05))), held.r)
    if kind == "antipodal":
        r = -r
    elif kind == "near_unit":
        r = r * (1.0 + float(rng.uniform(-9e-4, 9e-4)))
    elif kind == "non_unit":
        r = r * (1.0 + float(rng.choice([-1.0, 1.0])) * float(rng.uniform(2e-3, 0.3)))
    elif kind == "zero_quat":
        r = np.zeros(4)
    elif kind in ("nan", "inf"):
        bad = math.nan if kind == "nan" else -math.inf
        if rng.random() < 0.5:
            t[rng.integers(3)] = bad
        else:
            r[rng.integers(4)] = bad
    elif kind == "pos_jump":
        t = held.t + rng.normal(size=3) / np.sqrt(3) * float(rng.uniform(0.0105, 0.1))
    elif kind == "rot_jump":
        r = qmul(axis_angle(rng.normal(size=3), float(rng.uniform(0.36, 3.0))), held.r)
    elif kind == "bad_shape":
        t = t[:2]
    elif kind == "int":
        t = np.zeros(3, dtype=np.int64)
    elif kind == "list":
        return Pose(t.tolist(), r.tolist())
    elif kind == "not_pose":
        return "not a pose"
    return Pose(t, r)


@pytest.mark.parametrize("seed", range(3))
def test_compiled_path_gives_the_python_paths_outputs_and_events(seed: int) -> None:
    cfg = GuardConfig(timeout_s=0.01, stop_time_s=0.02)
    fast = InputGuard(START, config=cfg)
    slow = _python_only(InputGuard(START, config=cfg))
    rng = np.random.default_rng(seed)
    silent_until = [0, 0]
    now = 0.0
    n_fast = 0
    for k in range(1, 2500):
        u = rng.random()  # now and then the same time again, or a time before the last
        now = now if u < 0.01 else now - 2e-3 if u < 0.03 else now + 1e-3
        packets: list[object] = []
        for i in range(2):
            if k >= silent_until[i] and rng.random() < 0.005:
                silent_until[i] = k + int(rng.integers(2, 40))  # up to 40 ms: beyond the timeout
            if k < silent_until[i] or rng.random() < 0.2:
                packets.append(None)
            else:
                packets.append(_packet(rng, fast.targets[i]))
        if rng.random() < 0.003:
            arm = int(rng.integers(2))
            pose = Pose(START[arm].t + rng.normal(scale=0.05, size=3), START[arm].r.copy())
            fast.resync(arm, pose, now_s=now)
            slow.resync(arm, pose, now_s=now)
        n_before = fast.log.total
        a = fast.update(now, packets)
        n_fast += fast.log.total == n_before and a.rejected == (None, None) and not a.stopped
        b = slow.update(now, packets)
        assert (a.scale, a.stopped, a.rejected) == (b.scale, b.stopped, b.rejected), k
        for ta, tb in zip(a.targets, b.targets):
            assert ta.t.tobytes() == tb.t.tobytes() and ta.r.tobytes() == tb.r.tobytes(), k
    assert fast.log.total == slow.log.total and fast.log.counts == slow.log.counts
    assert list(fast.log.events) == list(slow.log.events)
    # the stream exercised every path: quiet cycles, each rejection, timeouts and resumptions
    assert n_fast > 1000
    for reason in ("non_finite", "non_unit_quaternion", "position_jump", "rotation_jump", "bad_shape",
                   "master_timeout", "master_resumed", "resync"):
        assert fast.log.counts[reason] > 0, reason
