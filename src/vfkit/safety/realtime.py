"""A fixed-rate control loop for a hardware (or simulated) pair of arms.

Each cycle k has a release time ``t0 + k T`` and a deadline ``t0 + (k + 1) T`` (T = 1/rate).
The loop waits for the release with a hybrid sleep (``time.sleep`` until ``spin_ns`` before
it, then a busy wait on ``time.perf_counter_ns``), reads q, runs the control step (the
supervisor: guard -> QP -> fault handling), sends q_dot and measures the step. A cycle
whose q_dot is sent after its deadline is late; when the loop falls more than a whole
period behind, the missed releases are skipped (and counted) instead of run back to back.

``after`` (optional) is the cycle's work that must not delay the command (a live node's
wrenches to the masters, its diagnostics, its telemetry): it runs right after q_dot is
sent, its wall time is reported apart (``after_p50_s``...), and its CPU time counts in the
cycle's (below), so a cycle whose work does not fit the period is still an overrun.

Each late step gets one cause, from the step's wall time and its CPU time
(``time.thread_time_ns``; the cycle's, with ``after``):

* ``overrun``: the cycle itself needed more CPU time than the period (the code is too slow:
  this must be 0). Where the kernel charges interrupts to the thread they interrupt (no
  ``CONFIG_IRQ_TIME_ACCOUNTING``) or a hypervisor takes time from a running virtual CPU
  without reporting it as steal, such a stall counts here too: ``benchmarks/machine_stalls.py``
  measures how often the machine alone causes it (docs/ros2.md, "Timing");
* ``preempted``: the step's wall time was over budget but its CPU time was not (the
  process was descheduled during the step);
* ``wake-up``: the step fitted its budget but the loop woke too late (the process was not
  scheduled in time; no code prevents that on a virtual machine).

The first ``LATE_DETAIL_MAX`` late cycles of a run are kept phase by phase
(``LoopStats.late_cycles``: how late the loop woke, the wall time of read, step, send and
``after``, and the cycle's CPU time), so a late cycle shows where its time went.

``rt_priority`` > 0 asks for SCHED_FIFO at that priority and ``cpu`` pins the loop to one
CPU (best effort, restored after the run; the outcome is in ``scheduling``). A pure busy
wait (``spin_ns`` >= the period) keeps caches and the CPU warm (measured here: step p50 166
instead of 280 us) but must not be combined with SCHED_FIFO: RT throttling then stalls the
loop ~50 ms every second, so that combination is refused.

Shutdown (``stop()``, SIGINT while ``run`` is active, or an exception in the step) always
sends a zero q_dot to the arms first, then returns the statistics.

Two back ends behind ``RobotInterface``: ``SimulatedArms`` (an Euler integrator of the
commanded q_dot, for tests and ``vfkit realtime-check``) and ``CallbackArms``, which adapts
a hardware driver's read/send functions and refuses to pass a non-finite or wrongly shaped
command on. No driver lives here.
"""

from __future__ import annotations

import gc
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from vfkit.errors import ConfigError, VfkitError
from vfkit.quat import Array
from vfkit.safety.fastcheck import all_finite


class RobotInterfaceError(VfkitError, RuntimeError):
    """A robot back end got or returned something it must not (shape, NaN)."""


@runtime_checkable
class RobotInterface(Protocol):
    """What the loop needs from the arms: read all joint positions, command all velocities."""

    n: int

    def read_q(self) -> Array:
        """Joint positions of both arms (rad), shape (n,)."""
        ...

    def send_q_dot(self, q_dot: Array) -> None:
        """Command joint velocities (rad/s), shape (n,); held until the next command."""
        ...


class SimulatedArms:
    """Both arms as an integrator: each command is applied for ``dt_s`` (q += dt q_dot)."""

    def __init__(self, q0: Array, *, dt_s: float = 1e-3) -> None:
        q0 = np.asarray(q0, dtype=float)
        if q0.ndim != 1 or not np.isfinite(q0).all():
            raise ConfigError("q0", q0.tolist(), "a finite 1-D joint vector (rad)")
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ConfigError("dt_s", dt_s, "a finite step > 0 s")
        self.q = q0.copy()
        self.n = int(q0.size)
        self.dt_s = float(dt_s)
        self.last_q_dot = np.zeros(self.n)
        self.sends = 0

    def read_q(self) -> Array:
        return self.q.copy()

    def send_q_dot(self, q_dot: Array) -> None:
        q_dot = np.asarray(q_dot, dtype=float)
        if q_dot.shape != (self.n,) or not all_finite(q_dot):
            raise RobotInterfaceError(f"q_dot must be finite with shape ({self.n},), got {q_dot!r}")
        self.last_q_dot = q_dot.copy()
        self.q += self.dt_s * q_dot
        self.sends += 1


class CallbackArms:
    """Adapter for a hardware driver: ``read()`` -> q, ``send(q_dot)``; checks both ways."""

    def __init__(self, *, n: int, read: Callable[[], Any], send: Callable[[Array], None]) -> None:
        if n < 1:
            raise ConfigError("n", n, "a joint count >= 1")
        self.n = int(n)
        self._read = read
        self._send = send

    def read_q(self) -> Array:
        q = np.asarray(self._read(), dtype=float)
        if q.shape != (self.n,):
            raise RobotInterfaceError(f"driver returned q of shape {q.shape}, expected ({self.n},)")
        return q

    def send_q_dot(self, q_dot: Array) -> None:
        q_dot = np.asarray(q_dot, dtype=float)
        if q_dot.shape != (self.n,) or not np.isfinite(q_dot).all():
            raise RobotInterfaceError(f"refusing to send q_dot {q_dot!r}: not finite with shape ({self.n},)")
        self._send(q_dot)


#: how many late cycles a run keeps the breakdown of (``LoopStats.late_cycles``)
LATE_DETAIL_MAX = 32


@dataclass(frozen=True)
class LateCycle:
    """Where a late cycle's time went: wall time of each phase, the cycle's CPU time (s)."""

    index: int
    cause: str
    wake_s: float  #: how late the loop woke after the release
    read_s: float  #: read q
    step_s: float  #: the step
    send_s: float  #: send q_dot
    after_s: float  #: the ``after`` work (0 without one)
    cpu_s: float  #: thread CPU time of the whole cycle (read to the end of ``after``)

    def line(self) -> str:
        phases = (self.wake_s, self.read_s, self.step_s, self.send_s, self.after_s, self.cpu_s)
        us = [round(x * 1e6) for x in phases]
        return (
            f"cycle {self.index}: {self.cause}; woke {us[0]} us late; read {us[1]} us, step {us[2]} us, "
            f"send {us[3]} us, after {us[4]} us (wall); CPU {us[5]} us"
        )


@dataclass(frozen=True)
class LoopStats:
    """Timing of a run. Step times are of the control step alone (read q to q_dot sent)."""

    cycles: int
    late: int
    skipped: int
    late_overrun: int
    late_preempted: int
    late_wakeup: int
    rate_hz: float
    duration_s: float
    step_p50_s: float
    step_p99_s: float
    step_max_s: float
    wake_p99_s: float
    wake_max_s: float
    stopped_by: str
    #: wall time of the ``after`` work (0 without one)
    after_p50_s: float = 0.0
    after_p99_s: float = 0.0
    after_max_s: float = 0.0
    #: the first ``LATE_DETAIL_MAX`` late cycles, phase by phase
    late_cycles: tuple[LateCycle, ...] = ()

    @property
    def late_per_10k(self) -> float:
        return 1e4 * self.late / self.cycles if self.cycles else 0.0

    def summary(self) -> str:
        return (
            f"cycles {self.cycles} in {self.duration_s:.2f} s at {self.rate_hz:g} Hz; "
            f"step p50 {self.step_p50_s * 1e6:.0f} us, p99 {self.step_p99_s * 1e6:.0f} us, "
            f"max {self.step_max_s * 1e6:.0f} us; "
            + (
                f"after the command p50 {self.after_p50_s * 1e6:.0f} us, "
                f"p99 {self.after_p99_s * 1e6:.0f} us, "
                f"max {self.after_max_s * 1e6:.0f} us; "
                if self.after_max_s
                else ""
            )
            + f"wake-up lateness p99 {self.wake_p99_s * 1e6:.0f} us, "
            f"max {self.wake_max_s * 1e6:.0f} us; late steps {self.late} "
            f"({self.late_per_10k:.2f} per 10,000: {self.late_overrun} overrun, "
            f"{self.late_preempted} preempted, {self.late_wakeup} wake-up), skipped releases {self.skipped}; "
            f"stopped by {self.stopped_by}"
        )


StepFn = Callable[[Array, float], Array]


def late_cause(*, release_ns: int, woke_ns: int, done_ns: int, cpu_ns: int, period_ns: int) -> str | None:
    """None for a step done by its deadline (release + period), else why it was late:
    "overrun" (its own CPU time exceeded the period), "preempted" (its wall time did, its
    CPU time did not) or "wake-up" (it fitted, but the loop woke too late)."""
    if done_ns <= release_ns + period_ns:
        return None
    if cpu_ns > period_ns:
        return "overrun"
    if done_ns - woke_ns > period_ns:
        return "preempted"
    return "wake-up"


def next_release(release_ns: int, period_ns: int, done_ns: int) -> tuple[int, int]:
    """(the next release, releases skipped): a loop more than a whole period behind skips
    the missed releases instead of running steps back to back."""
    nxt = release_ns + period_ns
    if done_ns > nxt + period_ns:
        behind = (done_ns - nxt) // period_ns
        return nxt + behind * period_ns, int(behind)
    return nxt, 0


class RealtimeRunner:
    """Fixed-rate loop: ``step(q, now_s) -> q_dot`` on ``robot`` at ``rate_hz``."""

    def __init__(
        self, *, robot: RobotInterface, step: StepFn, rate_hz: float = 1000.0,
        spin_ns: int = 200_000, disable_gc: bool = True, rt_priority: int = 0, cpu: int | None = None,
        after: Callable[[], None] | None = None,
    ) -> None:
        if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= 20_000.0):
            raise ConfigError("rate_hz", rate_hz, "a rate in [1, 20000] Hz")
        if spin_ns < 0:
            raise ConfigError("spin_ns", spin_ns, "a busy-wait time >= 0 ns")
        self.robot = robot
        self.step_fn = step
        self.after_fn = after
        self.rate_hz = float(rate_hz)
        self.period_ns = int(round(1e9 / rate_hz))
        self.spin_ns = int(spin_ns)
        self.disable_gc = disable_gc
        if not 0 <= rt_priority <= 99:
            raise ConfigError("rt_priority", rt_priority, "0 (off) or a SCHED_FIFO priority in 1..99")
        if rt_priority and self.spin_ns >= 0.9 * self.period_ns:
            raise ConfigError(
                "spin_ns", spin_ns,
                "under 90% of the period with rt_priority (Linux RT throttling stalls a SCHED_FIFO task "
                "that never sleeps for ~50 ms each second)",
            )
        self.rt_priority = int(rt_priority)
        self.cpu = cpu
        #: what the scheduling request achieved ("" when none was asked for)
        self.scheduling = ""
        self._stop = threading.Event()
        self._stopped_by = "duration"
        self.zero_sent_on_stop = False

    def stop(self, reason: str = "stop()") -> None:
        """Ask the loop to stop at the next cycle (safe from a signal handler or thread)."""
        self._stopped_by = reason
        self._stop.set()

    def _wait_until(self, t_ns: int) -> None:
        remaining = t_ns - time.perf_counter_ns()
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) * 1e-9)
        while time.perf_counter_ns() < t_ns:
            pass

    def _enter_realtime(self) -> Any:
        """Ask for SCHED_FIFO and/or a CPU (best effort; Linux). Returns what to restore."""
        saved: dict[str, Any] = {}
        notes = []
        if self.cpu is not None and hasattr(os, "sched_setaffinity"):
            try:
                saved["affinity"] = os.sched_getaffinity(0)
                os.sched_setaffinity(0, {self.cpu})
                notes.append(f"pinned to CPU {self.cpu}")
            except OSError as exc:
                notes.append(f"CPU pinning refused ({exc.strerror})")
        if self.rt_priority and hasattr(os, "sched_setscheduler"):
            try:
                saved["policy"] = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
                notes.append(f"SCHED_FIFO priority {self.rt_priority}")
            except OSError as exc:
                saved.pop("policy", None)
                notes.append(f"SCHED_FIFO refused ({exc.strerror})")
        self.scheduling = "; ".join(notes)
        return saved

    @staticmethod
    def _leave_realtime(saved: dict[str, Any]) -> None:
        if "policy" in saved:
            policy, param = saved["policy"]
            os.sched_setscheduler(0, policy, param)
        if "affinity" in saved:
            os.sched_setaffinity(0, saved["affinity"])

    def _send_zero(self) -> None:
        self.robot.send_q_dot(np.zeros(self.robot.n))
        self.zero_sent_on_stop = True

    def run(self, *, duration_s: float | None = None, max_cycles: int | None = None) -> LoopStats:
        """Run until ``duration_s``, ``max_cycles``, ``stop()`` or SIGINT; zero q_dot is sent
        to the arms before returning (also on an exception, which is then re-raised)."""
        self._stop.clear()
        self._stopped_by = "duration" if duration_s is not None else "max_cycles"
        self.zero_sent_on_stop = False
        old_handler = None
        if threading.current_thread() is threading.main_thread():
            old_handler = signal.signal(signal.SIGINT, lambda signum, frame: self.stop("SIGINT"))
        cap = max_cycles if max_cycles is not None else (
            int(math.ceil(duration_s * self.rate_hz)) if duration_s is not None else 1 << 62
        )
        steps = np.zeros(min(cap, 50_000_000) if cap < (1 << 62) else 1 << 20)
        wakes = np.zeros_like(steps)
        afters = np.zeros_like(steps) if self.after_fn is not None else None
        after_fn = self.after_fn
        count = late = skipped = 0
        overrun = preempted = wakeup = 0
        late_cycles: list[LateCycle] = []
        cpu_clock = time.thread_time_ns
        period = self.period_ns
        gc_was_enabled = gc.isenabled()
        if self.disable_gc:
            gc.collect()
            gc.disable()
        saved = self._enter_realtime()
        t_start = time.perf_counter_ns()
        release = t_start + period
        end_ns = t_start + int(duration_s * 1e9) if duration_s is not None else None
        try:
            while not self._stop.is_set() and count < cap:
                if end_ns is not None and release > end_ns:
                    break
                self._wait_until(release)
                woke = time.perf_counter_ns()
                cpu0 = cpu_clock()
                q = self.robot.read_q()
                t_read = time.perf_counter_ns()
                q_dot = self.step_fn(q, (release - t_start) * 1e-9)
                t_step = time.perf_counter_ns()
                self.robot.send_q_dot(q_dot)
                done = time.perf_counter_ns()
                after_done = done
                if after_fn is not None:
                    after_fn()
                    after_done = time.perf_counter_ns()
                cpu1 = cpu_clock()
                if count >= steps.size:  # unbounded run: grow the buffers
                    steps = np.concatenate([steps, np.zeros_like(steps)])
                    wakes = np.concatenate([wakes, np.zeros_like(wakes)])
                    if afters is not None:
                        afters = np.concatenate([afters, np.zeros_like(afters)])
                steps[count] = (done - woke) * 1e-9
                wakes[count] = (woke - release) * 1e-9
                if afters is not None:
                    afters[count] = (after_done - done) * 1e-9
                count += 1
                cause = late_cause(
                    release_ns=release, woke_ns=woke, done_ns=done, cpu_ns=cpu1 - cpu0, period_ns=period
                )
                if cause is not None:
                    late += 1
                    overrun += cause == "overrun"
                    preempted += cause == "preempted"
                    wakeup += cause == "wake-up"
                    if len(late_cycles) < LATE_DETAIL_MAX:
                        late_cycles.append(LateCycle(
                            index=count - 1, cause=cause, wake_s=(woke - release) * 1e-9,
                            read_s=(t_read - woke) * 1e-9, step_s=(t_step - t_read) * 1e-9,
                            send_s=(done - t_step) * 1e-9, after_s=(after_done - done) * 1e-9,
                            cpu_s=(cpu1 - cpu0) * 1e-9,
                        ))
                release, missed = next_release(release, period, after_done)
                skipped += missed
        finally:
            self._send_zero()
            self._leave_realtime(saved)
            if self.disable_gc and gc_was_enabled:
                gc.enable()
            if old_handler is not None:
                signal.signal(signal.SIGINT, old_handler)
        duration = (time.perf_counter_ns() - t_start) * 1e-9
        s = steps[:count]
        wk = wakes[:count]
        af = afters[:count] if afters is not None else np.zeros(0)

        def pct(a: Array, p: float) -> float:
            return float(np.percentile(a, p)) if a.size else 0.0

        return LoopStats(
            cycles=count, late=late, skipped=skipped, late_overrun=overrun, late_preempted=preempted,
            late_wakeup=wakeup, rate_hz=self.rate_hz, duration_s=duration,
            step_p50_s=pct(s, 50), step_p99_s=pct(s, 99), step_max_s=float(s.max()) if s.size else 0.0,
            wake_p99_s=pct(wk, 99), wake_max_s=float(wk.max()) if wk.size else 0.0,
            stopped_by=self._stopped_by,
            after_p50_s=pct(af, 50), after_p99_s=pct(af, 99), after_max_s=float(af.max()) if af.size else 0.0,
            late_cycles=tuple(late_cycles),
        )
