"""What ``vfkit ros2 run``'s cycle runs besides the step (vfkit.ros2.live): the warm-up of
the cycle's compiled code before the loop, the diagnostics message in the making, and the
state the step is solved at behind a servo model (``solve_state``)."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from vfkit.controller.servo import CommandFollow
from vfkit.objectives import Pose
from vfkit.ros2 import cycle, fastcdr
from vfkit.ros2 import msgs as _msgs
from vfkit.teleop.cycle import TeleopCycle
from vfkit.teleop.master import default_camera

msgs: Any = _msgs


def warm_up(node: Any, steps: int = 30) -> None:
    """The cycle's code run before the loop, on a throwaway controller, supervisor and
    mappings at the arms' q (numba loads each compiled function's machine code from its
    cache at the first call: up to 50 ms for the first step, a few ms for the guard's path
    with master packets, for the force feedback, for the diagnostics; in the loop each
    would be a late step). Nothing is sent; the node's own state is untouched."""
    ws = replace(node.ws, q0=node.q.copy())
    tele = TeleopCycle(ws=ws, preset=node.preset, camera=default_camera(ws.suture_site), supervised=True)
    sup = tele.sup
    sup.log.add = lambda *a, **k: None  # no events said from here
    dt = 1.0 / node.cfg.rate_hz
    t = 0.0
    for k in range(steps):
        # the guard's paths: no packet, both, one of either, a clutch, a rejected jump and
        # NaN (its general path), a master silent past the timeout and back
        t += dt if k != steps - 8 else 0.2
        for dev in tele.masters:  # the masters move 0.05 mm a step
            dev.position = dev.position + np.array([5e-5, 0.0, 0.0])
            dev.velocity = np.array([0.05, 0.0, 0.0])
            dev.clutch = steps - 14 <= k < steps - 12
        packets: list[Any] = [None, None]
        if k:
            packets = list(sup.follow_mappings(tele.mappings, tele.masters, t))
        if k == steps - 11:
            packets[0] = None
        elif k == steps - 10:
            packets[1] = None
        elif k == steps - 9:
            packets[1] = Pose(packets[1].t + 0.1, packets[1].r)
        elif k == steps - 8:
            packets = [None, None]
        elif k == steps - 6:
            packets[0] = Pose(packets[0].t * math.nan, packets[0].r)
        out = sup.step(node.q, t, packets)
        if out.result is not None:
            tele.forces(out.result.states)
            if k == steps - 1:
                out.result.diagnostics()
    wrench = tuple(fastcdr.Frame.wrench_stamped("master").values for _ in range(2))  # (the node's kind)
    for _ in range(3):  # the compiled cycle (TeleopCycle.run), and its result for the diagnostics
        t += dt
        for dev in tele.masters:
            dev.position[:] = dev.position + np.array([5e-5, 0.0, 0.0])
        if tele.run(node.q, t, [True, True], wrench) is None:
            tele.fast.supervised().result.diagnostics()
    fastcdr.diagnostic_array(0, 0, "", [(0, "vfkit", "running", "vfkit", [("a", "1")])])

    cycle.warm_up()



@dataclass
class DiagDraft:
    """A diagnostics message in the making (``LiveNode._diagnostics``): its next stage
    (rows, format, write) and what the stages need."""

    t_ns: int
    sent: int
    stage: str = "rows"
    level: int = msgs.OK
    message: str = "running"
    result: Any = None  # the step's result with its own copy of the step's buffer
    rows: Any = None
    relaxed: Any = ()
    scale: float | None = None
    values: list[tuple[str, str]] = field(default_factory=list)


def diag_values(rows: Any, relaxed: Any, scale: float | None, sent: int) -> list[tuple[str, str]]:
    """The diagnostics' key-value pairs: each row's distance and margin (mm), the relaxed
    rows, the velocity scale, the commands sent."""
    values: list[tuple[str, str]] = []
    if rows is not None:
        for label, d in rows.items():
            if math.isfinite(d.distance_m):
                values.append((f"{label}.distance_mm", f"{d.distance_m * 1e3:.4f}"))
                values.append((f"{label}.margin_mm", f"{d.slack_m * 1e3:.4f}"))
    if relaxed:
        values.append(("relaxed", ",".join(relaxed)))
    if scale is not None:
        values.append(("velocity_scale", f"{scale:.3f}"))
    values.append(("commands_sent", str(sent)))
    return values




__all__ = ["CommandFollow", "DiagDraft", "diag_values", "solve_state", "warm_up"]


def solve_state(node: Any, q: Any, q_solve: Any) -> Any:
    """The joint state the node's step is solved at: ``q_solve`` as the node chose it (the
    joint states as read, or the streamed position command), or, when the controller is in
    servo mode (``node.follow``, a ``CommandFollow``), the command the node has sent, in
    velocity and in position mode alike (docs/controller.md, "On a real arm"). None when
    the joint states ``q`` left the servo model's prediction: the node is stopped."""
    follow = node.follow
    if follow is None:
        return q_solve
    why = follow.check(q)
    if why is not None:
        node._stop(why)  # noqa: SLF001 - the node's own stop
        return None
    return follow.q_cmd


@contextlib.contextmanager
def sigterm_stops(runner: Any) -> Iterator[None]:
    """While the loop runs, SIGTERM stops it as Ctrl-C does (at the next cycle, the summary
    kept; ``stopped_by`` SIGTERM): the handler in place before is put back after."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, lambda signum, frame: runner.stop("SIGTERM"))
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def percentiles(x: np.ndarray) -> dict[str, float]:
    if not x.size:
        return {}
    out = {f"p{p}": round(float(np.percentile(x, p)), 3) for p in (50, 90, 99)}
    return out | {"max": round(float(x.max()), 3)}
