"""The fixed-rate runner on simulated arms: rate, late-step counting, statistics, and a clean
shutdown (stop() and SIGINT) that commands zero joint velocity before anything else."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from vfkit import cli
from vfkit.errors import ConfigError
from vfkit.safety.commands import simulated_loop
from vfkit.safety.realtime import (
    CallbackArms,
    RealtimeRunner,
    RobotInterface,
    RobotInterfaceError,
    SimulatedArms,
)


class RecordingArms(SimulatedArms):
    """Simulated arms that also record every call in order."""

    def __init__(self, q0: np.ndarray) -> None:
        super().__init__(q0)
        self.calls: list[tuple[str, np.ndarray | None]] = []

    def read_q(self) -> np.ndarray:
        self.calls.append(("read", None))
        return super().read_q()

    def send_q_dot(self, q_dot: np.ndarray) -> None:
        self.calls.append(("send", np.array(q_dot)))
        super().send_q_dot(q_dot)


def _const_step(q: np.ndarray, now_s: float) -> np.ndarray:
    return np.full(q.shape, 0.1)


def test_backends_satisfy_the_protocol_and_check_their_inputs() -> None:
    arms = SimulatedArms(np.zeros(12))
    assert isinstance(arms, RobotInterface)
    arms.send_q_dot(np.ones(12))
    np.testing.assert_allclose(arms.read_q(), np.full(12, 1e-3))
    with pytest.raises(RobotInterfaceError):
        arms.send_q_dot(np.full(12, np.nan))
    sent: list[np.ndarray] = []
    hw = CallbackArms(n=12, read=lambda: np.zeros(12), send=sent.append)
    assert isinstance(hw, RobotInterface)
    hw.send_q_dot(np.zeros(12))
    assert len(sent) == 1
    with pytest.raises(RobotInterfaceError):
        hw.send_q_dot(np.zeros(6))
    with pytest.raises(RobotInterfaceError):
        CallbackArms(n=12, read=lambda: np.zeros(3), send=sent.append).read_q()
    with pytest.raises(ConfigError):
        RealtimeRunner(robot=arms, step=_const_step, rate_hz=0.0)
    with pytest.raises(ConfigError) as exc:
        RealtimeRunner(robot=arms, step=_const_step, spin_ns=1_000_000, rt_priority=50)
    assert exc.value.field == "spin_ns"


def test_runs_at_1khz_reports_stats_and_ends_with_zero_command() -> None:
    arms = RecordingArms(np.zeros(12))
    runner = RealtimeRunner(robot=arms, step=_const_step, rate_hz=1000.0)
    t0 = time.perf_counter()
    stats = runner.run(duration_s=1.0)
    wall = time.perf_counter() - t0
    assert wall >= 0.95  # it ran its whole duration (how late it ends is for benchmarks, not tests)
    assert stats.cycles + stats.skipped >= 990 and stats.cycles <= 1000
    assert 0 < stats.step_p50_s <= stats.step_p99_s <= stats.step_max_s
    assert 0 <= stats.late <= stats.cycles and stats.stopped_by == "duration"
    # every cycle reads then sends; the very last call is the zero command
    assert arms.calls[-1][0] == "send" and np.array_equal(arms.calls[-1][1], np.zeros(12))
    assert runner.zero_sent_on_stop
    assert "late steps" in stats.summary()


def test_late_steps_are_counted_and_missed_releases_skipped() -> None:
    slow_cycles = {100, 300, 301}

    def step(q: np.ndarray, now_s: float) -> np.ndarray:
        step.k += 1  # type: ignore[attr-defined]
        if step.k in slow_cycles:  # type: ignore[attr-defined]
            time.sleep(0.0035)  # overruns its 1 ms deadline by > 2 periods
        return np.zeros(q.shape)

    step.k = 0  # type: ignore[attr-defined]
    runner = RealtimeRunner(robot=SimulatedArms(np.zeros(12)), step=step, rate_hz=1000.0)
    stats = runner.run(max_cycles=500)
    assert stats.cycles == 500
    assert stats.late >= 3
    assert stats.skipped >= 6  # each 3.5 ms overrun skips at least 2 releases
    assert stats.step_max_s >= 0.0035
    # each late cycle's breakdown: the slow ones (cycle k is step call k) have their 3.5 ms
    # in the step, and a "preempted" cause (asleep: no CPU time); under load CI may add more
    detail = {c.index + 1: c for c in stats.late_cycles}
    assert slow_cycles <= set(detail)
    for k in slow_cycles:
        c = detail[k]
        assert c.step_s >= 0.0035 and c.cause == "preempted" and c.cpu_s < c.step_s
        assert c.step_s >= max(c.read_s, c.send_s, c.after_s)
        assert f"cycle {c.index}: preempted" in c.line()


def test_stop_from_another_thread_sends_zero_first() -> None:
    arms = RecordingArms(np.zeros(12))
    timer = threading.Timer(0.3, lambda: runner.stop())

    def step(q: np.ndarray, now_s: float) -> np.ndarray:
        if not timer.is_alive() and not timer.finished.is_set():
            timer.start()  # 0.3 s after the loop is running
        return _const_step(q, now_s)

    runner = RealtimeRunner(robot=arms, step=step, rate_hz=1000.0)
    stats = runner.run(duration_s=5.0)
    timer.join()
    # stopped by the timer, long before the 5 s duration (counts, not rates: CI is loaded)
    assert stats.stopped_by == "stop()" and 0 < stats.cycles and stats.cycles + stats.skipped < 4000
    assert np.array_equal(arms.calls[-1][1], np.zeros(12))
    assert np.array_equal(arms.last_q_dot, np.zeros(12))


@pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
def test_sigint_stops_the_loop_cleanly_with_the_arms_commanded_to_zero() -> None:
    arms = RecordingArms(np.zeros(12))
    previous = signal.getsignal(signal.SIGINT)
    timer = threading.Timer(0.4, os.kill, args=(os.getpid(), signal.SIGINT))

    def step(q: np.ndarray, now_s: float) -> np.ndarray:
        if not timer.is_alive() and not timer.finished.is_set():
            timer.start()
        return _const_step(q, now_s)

    runner = RealtimeRunner(robot=arms, step=step, rate_hz=1000.0)
    stats = runner.run(duration_s=5.0)  # no KeyboardInterrupt escapes
    timer.join()
    assert stats.stopped_by == "SIGINT" and stats.cycles + stats.skipped < 4000
    assert arms.calls[-1][0] == "send" and np.array_equal(arms.calls[-1][1], np.zeros(12))
    assert signal.getsignal(signal.SIGINT) is previous  # handler restored


def test_exception_in_step_still_stops_the_arms() -> None:
    arms = RecordingArms(np.zeros(12))

    def step(q: np.ndarray, now_s: float) -> np.ndarray:
        if now_s > 0.05:
            raise RuntimeError("driver fell over")
        return np.full(q.shape, 0.2)

    with pytest.raises(RuntimeError):
        RealtimeRunner(robot=arms, step=step).run(duration_s=1.0)
    assert np.array_equal(arms.calls[-1][1], np.zeros(12))


def test_controller_loop_on_simulated_arms_for_1_5_s() -> None:
    loop = simulated_loop(preset_name="A3", rate_hz=1000.0)
    stats = loop.runner.run(duration_s=1.5)
    print(stats.summary())
    assert stats.cycles + stats.skipped >= 1450
    assert stats.step_p50_s > 0 and stats.step_max_s >= stats.step_p99_s
    assert loop.supervisor.steps == stats.cycles and loop.supervisor.safe_stops == 0
    assert np.array_equal(loop.arms.last_q_dot, np.zeros(12))
    assert np.isfinite(loop.arms.q).all()
    # the arms did move (the simulated master draws a circle) and every fixture held
    states = loop.supervisor.controller.states(loop.arms.q)
    cons = [c for c in loop.supervisor.controller.constraints if hasattr(c, "violation")]
    assert all(c.violation(states, 1.5) <= 5e-5 for c in cons)


def test_cli_realtime_check_prints_the_numbers(capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["realtime-check", "--seconds", "0.5", "--preset", "A2", "--rate-hz", "500"])
    out = capsys.readouterr().out
    assert rc == 0
    for word in ("p50", "p99", "max", "late steps", "cycles at 500 Hz"):
        assert word in out
    assert cli.main(["realtime-check", "--seconds", "0", "--preset", "A3"]) == 2
    assert cli.main(["realtime-check", "--seconds", "1", "--preset", "Z9"]) == 2


def test_machine_stalls_benchmark_keeps_the_gaps_it_sees(monkeypatch) -> None:
    """benchmarks/machine_stalls.py (the control for the node's overruns): its step keeps a
    gap between clock reads with the CPU time charged over it, and the script runs."""
    import importlib.util
    import subprocess
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "machine_stalls.py"
    spec = importlib.util.spec_from_file_location("machine_stalls", path)
    ms = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ms)
    wall = iter([0, 10, 20, 5_020, 5_030, 9_000_030])  # two gaps: 5 us and 9 ms
    cpu = iter([0, 10, 20, 5_020, 5_030, 5_040])  # the first charged, the second not
    monkeypatch.setattr(ms.time, "perf_counter_ns", lambda: next(wall))
    monkeypatch.setattr(ms.time, "thread_time_ns", lambda: next(cpu))
    gaps: list = []
    step = ms.make_step(5, 1_000, gaps, 0)
    monkeypatch.undo()
    assert step(np.zeros(12), 0.0).shape == (12,)
    assert gaps == [(20, 5_000, 5_000), (5_030, 8_995_000, 10)]
    assert ms.cpu_counters(0).get("steal_ticks", 0) >= 0
    r = subprocess.run(
        [sys.executable, str(path), "--seconds", "0.3", "--rt-priority", "0", "--cpu", "0", "--no-lock-memory"],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "late steps" in r.stdout and "gaps between clock reads over 100 us" in r.stdout
