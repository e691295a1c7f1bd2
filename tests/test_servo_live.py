"""The live node's joint states under the servo mode's rule (vfkit.controller.servo.CommandFollow,
vfkit.ros2.live_parts.solve_state): the step solved at the command the node has sent, in
velocity mode too, the joint states only for the follow check; the same commands as the
simulator's servo mode, a stop when the arm leaves its model, nothing changed without one."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace
from typing import Any

import numpy as np

from vfkit.controller.servo import SERVO_PRESETS, CommandFollow, ServoArm
from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller
from vfkit.ros2.live_parts import solve_state
from vfkit.workspace import with_servos

DT = 1e-3


def _node(ctrl: Any, q0: np.ndarray) -> Any:
    node = SimpleNamespace(follow=CommandFollow.make(ctrl, q0, DT), stops=[])
    node._stop = node.stops.append
    return node


def _pushes(ctrl: Any, q0: np.ndarray, steps: int) -> list[list[Pose]]:
    st = ctrl.states(q0)
    rng = np.random.default_rng(4)
    push = [rng.standard_normal(3) * 0.004 for _ in range(2)]
    return [
        [Pose(st[i].t + math.sin(math.pi * min(k * DT / 0.15, 1.0)) * push[i], st[i].r.copy()) for i in range(2)]
        for k in range(steps)
    ]


def _live_run(ctrl: Any, ws: Any, actual: Any, targets: list[list[Pose]]) -> tuple[Any, np.ndarray]:
    """The node's cycle as ``LiveNode.step``/``send_q_dot`` run it in velocity mode: read the
    joint states, solve at ``solve_state``, send, advance; the arm behind ``actual``."""
    q0 = ws.q0.copy()
    node = _node(ctrl, q0)
    arm = ServoArm((actual, actual), tuple(r.n for r in ws.robots), q0, DT)
    out = []
    for k, tg in enumerate(targets):
        q_meas = arm.q_meas.copy()
        q_solve = solve_state(node, q_meas, q_meas)
        if q_solve is None:
            break
        q_dot = ctrl.step(q_solve, k * DT, tg).q_dot
        out.append(q_dot)
        node.follow.advance(q_dot)
        arm.step(node.follow.q_cmd)  # a velocity-commanded arm: its position follows the integral
    return node, np.array(out)


def test_the_live_rule_solves_at_the_command_as_the_simulator_does(workspace: Any) -> None:
    model = SERVO_PRESETS["surgical"]
    ws = with_servos(workspace, model)
    targets = _pushes(make_controller(get_preset("A3"), ws), ws.q0, 300)
    node, live = _live_run(make_controller(get_preset("A3"), ws), ws, model, targets)
    assert node.stops == [] and len(live) == 300
    # the simulator's servo mode: rows from the integrated command q
    ctrl = make_controller(get_preset("A3"), ws)
    q = ws.q0.copy()
    for k, tg in enumerate(targets):
        q_dot = ctrl.step(q, k * DT, tg).q_dot
        assert np.array_equal(q_dot, live[k]), k
        q = q + DT * q_dot
    assert np.array_equal(q, node.follow.q_cmd)


def test_the_live_rule_stops_an_arm_that_leaves_its_model(workspace: Any) -> None:
    assumed = SERVO_PRESETS["industrial"]
    ws = with_servos(workspace, assumed)
    targets = _pushes(make_controller(get_preset("A3"), ws), ws.q0, 400)
    slow = dataclasses.replace(assumed, bandwidth_hz=7.5)
    node, live = _live_run(make_controller(get_preset("A3"), ws), ws, slow, targets)
    assert len(node.stops) == 1 and "from where the servo model puts it" in node.stops[0]
    assert len(live) < 400
    node, live = _live_run(make_controller(get_preset("A3"), ws), ws, assumed, targets)
    assert node.stops == [] and len(live) == 400


def test_without_a_servo_model_the_node_solves_where_it_did(workspace: Any) -> None:
    for ws in (workspace, with_servos(workspace, SERVO_PRESETS["ideal"]),
               with_servos(workspace, dataclasses.replace(SERVO_PRESETS["industrial"], rows="measured"))):
        ctrl = make_controller(get_preset("A3"), ws)
        assert CommandFollow.make(ctrl, ws.q0, DT) is None
        node = _node(ctrl, ws.q0)
        q = ws.q0 + 0.01
        assert solve_state(node, q, q) is q
