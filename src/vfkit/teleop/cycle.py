"""The teleoperation cycle, one object for every loop that drives the two instruments
(docs/controller.md): masters -> relative mappings -> safety supervisor -> controller ->
master force feedback.

The simulated trial's Python path (``vfkit.sim.loop.run_trial``, the oracle of the compiled
trial), the demo's and the live study's control process (``vfkit.viz.control_process``) and
the ROS 2 node (``vfkit.ros2.live``) all build a ``TeleopCycle`` and call it the same way;
what differs between them is only where the master poses come from and where the command
goes. The simulated trial runs it unsupervised (the paper's loop: the targets go to the
controller as mapped); the live loops run it with the ``SafetySupervisor`` between the
mappings and the controller.

The force of step k is computed from the slave state of step k and acts on the masters at
step k + 1 (one sample of device latency).

The live loops call ``run``: the supervised cycle as one compiled call when nothing unusual
happens (``vfkit.teleop.fastcycle``), ``step`` (its oracle) otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from time import perf_counter as _clock
from typing import Any

import numpy as np

from vfkit.objectives import Pose
from vfkit.presets import make_controller
from vfkit.quat import Array
from vfkit.safety.guard import SafetySupervisor
from vfkit.teleop.fastcycle import FastCycle
from vfkit.teleop.feedback import ForceFeedback
from vfkit.teleop.master import CameraFrame, MasterDevice, RelativeMapping, default_camera

#: where the simulated operator holds the masters at the start (master frame, m): master 1
#: at the operator's left, master 2 at the right
MASTER_HOME_M = ((-0.10, 0.0, 0.0), (0.10, 0.0, 0.0))


@dataclass
class CycleStep:
    """One cycle's outcome: the q_dot to send, the controller's result (None when the
    supervisor stopped before the controller ran), the supervisor's output (None
    unsupervised) and the arm states the forces and the record are computed from."""

    q_dot: Array
    status: str
    result: Any
    supervised: Any
    states: Any
    #: the targets the controller was given (the mapped ones; supervised: the guard's)
    targets: Any


class TeleopCycle:
    """Masters, mappings, (supervisor,) controller and force feedback of one two-arm set-up.

    ``ws``, ``preset``: the set-up; ``ctrl``: its controller (``make_controller(preset, ws)``
    when None); ``camera``: the endoscope frame (``default_camera(ws.suture_site)``);
    ``q``: where the arms are (``ws.q0``); ``masters``: the devices' start poses (position,
    orientation) each (``MASTER_HOME_M`` and the identity); ``supervised``: put a
    ``SafetySupervisor`` (``guard_config``) between the mappings and the controller."""

    def __init__(
        self, *, ws: Any, preset: Any, ctrl: Any = None, camera: CameraFrame | None = None,
        q: Array | None = None, masters: Sequence[tuple[Array, Array]] | None = None,
        clutch: Sequence[bool] = (False, False), supervised: bool = False, guard_config: Any = None,
    ) -> None:
        if ctrl is None:
            ctrl = make_controller(preset, ws)
        self.ctrl = ctrl
        self.camera = camera if camera is not None else default_camera(ws.suture_site)
        q = ws.q0 if q is None else q
        states = ctrl.states(q)
        if masters is None:
            self.masters = (MasterDevice(), MasterDevice())
            for dev, home in zip(self.masters, MASTER_HOME_M):
                dev.position = np.array(home)
        else:
            self.masters = tuple(  # type: ignore[assignment]
                MasterDevice(position=p, orientation=r, clutch=bool(c)) for (p, r), c in zip(masters, clutch)
            )
        self.mappings: tuple[RelativeMapping, RelativeMapping] = tuple(  # type: ignore[assignment]
            RelativeMapping(
                camera=self.camera,
                motion_scaling=preset.motion_scaling,
                slave_position=states[i].t,
                slave_rotation=states[i].r,
                master_position=self.masters[i].position,
                master_orientation=self.masters[i].orientation,
            )
            for i in range(2)
        )
        self.feedback = ForceFeedback.from_preset(preset)
        self.sup: Any = None
        if supervised:
            start = [Pose(s.t.copy(), s.r.copy()) for s in states]
            self.sup = SafetySupervisor(ctrl, start, config=guard_config)
        self.states = states
        #: the compiled cycle (``vfkit.teleop.fastcycle``), made by the first ``run``
        self.fast: Any = None

    # -- the cycle ---------------------------------------------------------------------------
    def targets(self) -> tuple[Pose, Pose]:
        """The slave targets the masters ask for now (each mapping's ``update``; fresh arrays)."""
        (m1, m2), (d1, d2) = self.mappings, self.masters
        return Pose(*m1.update(d1)), Pose(*m2.update(d2))

    def step(self, q: Array, t: float, fresh: Sequence[bool] | None = None) -> CycleStep:
        """One step at the arms' ``q`` and time ``t``: the mappings, then (supervised) the
        guard and the controller, else the controller on the mapped targets. ``fresh``
        (supervised): which masters sent a new pose this cycle; a stale one's packet is
        left out (the guard holds its target and times it out)."""
        if self.sup is None:
            targets = self.targets()
            res = self.ctrl.step(q, t, targets)
            self.states = res.states
            return CycleStep(res.q_dot, res.status, res, None, res.states, targets)
        packets: list[Any] = self.sup.follow_mappings(self.mappings, self.masters, t)
        if fresh is not None:
            packets = [p if f else None for p, f in zip(packets, fresh)]
        out = self.sup.step(q, t, packets)
        if out.result is not None:
            self.states = out.result.states
        return CycleStep(out.q_dot, out.status, out.result, out, self.states, self.sup.guard.targets)

    def run(
        self, q: Array, t: float, fresh: Sequence[bool] | None = None, wrench: Any = None
    ) -> CycleStep | None:
        """``step`` (supervised) as one compiled call when nothing unusual happens
        (``vfkit.teleop.fastcycle``): None then, its q_dot in ``self.fast.q_dot``, its forces
        (the ``forces()`` of its states) in ``self.fast.forces`` and, when finite, in
        ``wrench`` (two arrays of 3; ``self.fast.result()`` is its ControlResult); else the
        ``CycleStep`` of the Python path, the same as ``step`` gives for the same inputs."""
        sv = getattr(self.sup, "_servo", None)
        if sv is not None and sv[0] != 0.0:  # the servo mode's output limit: the Python path
            return self.step(q, t, fresh)
        fast = self.fast
        if fast is None:
            if self.sup is None or not self.ctrl.fused or len(self.ctrl.robots) != 2:
                return self.step(q, t, fresh)

            fast = self.fast = FastCycle(self)
        t0 = _clock()
        r = fast.cycle(q, t, fresh, wrench)
        if r >= 0:
            return None
        if r == -1 or r == -4:  # fastcycle.EV_GUARD, EV_PYTHON: the Python path, from the start
            return self.step(q, t, fresh)
        out = fast.finish(r, q, t, t0)  # a joint state or a step to judge: from there on
        if out.result is not None:
            self.states = out.result.states
        return CycleStep(out.q_dot, out.status, out.result, out, self.states, self.sup.guard.targets)

    def hold(self, q: Array, t: float) -> CycleStep:
        """A supervised step before any master has sent a pose: the targets held where the
        arms are, with no master timeout counted."""
        guard = self.sup.guard
        guard._last_time = t  # noqa: SLF001 - no master yet: hold without a timeout
        for a in guard._arms:  # noqa: SLF001
            a.last_packet_s = t
        out = self.sup.step(q, t, [None, None])
        if out.result is not None:
            self.states = out.result.states
        return CycleStep(out.q_dot, out.status, out.result, out, self.states, guard.targets)

    def forces(self, states: Any = None) -> tuple[Array, Array]:
        """The master forces (master frame, N) from the arm states (this step's by default)."""
        s1, s2 = states if states is not None else self.states
        d1, d2 = self.masters
        return self.feedback.forces(
            mappings=self.mappings, tips=(s1.t, s2.t), l1=s1.l, master_velocities=(d1.velocity, d2.velocity)
        )

    def reanchor(self, q: Array, now_s: float) -> None:
        """Start again from where the arms are (a re-arm, a new trial): the controller reset,
        each mapping re-anchored to its master's pose now, the guard's targets there."""
        self.ctrl.reset()
        states = self.ctrl.states(q)
        for i in range(2):
            pose = Pose(states[i].t.copy(), states[i].r.copy())
            self.mappings[i].reanchor_to(pose.t, pose.r, self.masters[i])
            if self.sup is not None:
                self.sup.guard.resync(i, pose, now_s=now_s)
        self.states = states
