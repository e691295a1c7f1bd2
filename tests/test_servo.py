"""The servo model (vfkit.controller.servo), the trial's simulated arm behind it
(vfkit.sim.servo) and the controller's servo mode: the lag bound, the boundaries of the
measured arm under seeded random servo models and pushes, the compiled trial against the
Python path, the ideal model as before, the follow check and the table's errors."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from vfkit.controller.servo import SERVO_PRESETS, ServoArm, ServoModel, servo_from_table, servo_to_table
from vfkit.errors import ConfigError
from vfkit.presets import get_preset, make_controller
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import naive_profiles
from vfkit.sim.servo import push_run
from vfkit.workspace import with_servos, workspace_from_table

DT = 1e-3


def random_model(rng: np.random.Generator, *, limits: bool = True, name: str = "random") -> ServoModel:
    """A servo model drawn as ``vfkit stress`` draws them: delay 0-20 ms, no lag or a first-
    or second-order lag of 8-60 Hz, limits and measurement errors sometimes."""
    order = int(rng.integers(0, 3))
    return ServoModel(
        name=name, delay_s=float(rng.choice([0.0, 0.002, 0.005, 0.010, 0.020]) + rng.uniform(0, 1e-3)),
        order=order, bandwidth_hz=float(rng.uniform(8.0, 60.0)) if order else 0.0,
        zeta=float(rng.uniform(0.7, 1.5)),
        v_max=float(rng.uniform(1.0, 3.0)) if limits and rng.random() < 0.5 else 0.0,
        a_max=float(rng.uniform(10.0, 60.0)) if limits and rng.random() < 0.5 else 0.0,
        quantum_rad=float(rng.choice([0.0, 1e-6, 1e-5])), noise_rad=float(rng.choice([0.0, 5e-6, 2e-5])),
        a_cmd=float(rng.uniform(2.0, 8.0)), seed=int(rng.integers(0, 1 << 30)),
    )


# -- the lag bound ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_the_noise_free_arm_stays_within_the_lag_bound_of_the_delayed_command(seed: int) -> None:
    """Random command streams with |q_ddot| <= a_cmd, |q_dot| <= v_cmd (bang-bang and random
    accelerations): the arm is within ``lag_rad`` of the command delayed by ``delay_eq_s``."""
    rng = np.random.default_rng(seed)
    m = dataclasses.replace(random_model(rng), quantum_rad=0.0, noise_rad=0.0)
    b = m.bound(DT)
    n, steps = 4, 3000
    v_cmd = min(b.v_cmd, 1.5)
    arm = ServoArm((m,), (n,), np.zeros(n), DT)
    q, v = np.zeros(n), np.zeros(n)
    qc, qm = np.zeros((steps, n)), np.zeros((steps, n))
    for k in range(steps):
        qc[k] = q
        qm[k] = arm.q_clean
        a = b.a_cmd * (np.sign(rng.standard_normal(n)) if (k // 150) % 2 else rng.uniform(-1, 1, n))
        v = np.clip(v + DT * a, -v_cmd, v_cmd)
        q = q + DT * v
        arm.step(q)
    t = np.arange(steps) * DT
    start = int(np.ceil(b.delay_eq_s / DT)) + 1
    for j in range(n):
        ref = np.interp(t[start:] - b.delay_eq_s, t, qc[:, j])
        err = np.abs(qm[start:, j] - ref).max()
        assert err <= b.lag_rad * (1 + 1e-9) + 1e-12, (j, err, b.lag_rad, m)


def test_a_pure_delay_has_no_lag_and_the_ideal_model_is_the_command() -> None:
    b = ServoModel(name="d", delay_s=0.007).bound(DT)
    assert b.delay_eq_s == pytest.approx(0.007) and b.lag_rad == 0.0
    arm = ServoArm((SERVO_PRESETS["ideal"],), (3,), np.zeros(3), DT)
    for k in range(5):
        assert np.array_equal(arm.step(np.full(3, 0.1 * k)), np.full(3, 0.1 * k))


# -- the controller's servo mode on an arm pushed at its boundaries ----------------------------
def _push_run(ctrl: Any, ws: Any, model: ServoModel, rng: np.random.Generator, seconds: float) -> dict[str, Any]:
    return push_run(ctrl, ws, model, rng, seconds=seconds)


@pytest.mark.parametrize("seed", range(3))
def test_the_measured_arm_keeps_every_boundary_under_random_servos_and_pushes(workspace: Any, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    model = random_model(rng)
    ws = with_servos(workspace, model)
    ctrl = make_controller(get_preset("A3"), ws)
    state = rng.bit_generator.state
    out = _push_run(ctrl, ws, model, rng, 1.2)
    worst = {lab: -r["min_margin_mm"] for lab, r in out["rows"].items()}
    assert max(worst.values()) <= 0.05, (worst, model)
    # no chatter: no safe stop, and the joints no more often at their speed limit than
    # with an ideal arm under the same pushes (the wrists are near a singularity at the start)
    rng.bit_generator.state = state
    ideal = _push_run(make_controller(get_preset("A3"), workspace), workspace, SERVO_PRESETS["ideal"], rng, 1.2)
    assert out["stops"] == 0 and out["pinned"] <= ideal["pinned"] + 0.02, (out, ideal, model)


# -- trials ----------------------------------------------------------------------------------
def _trial(ws: Any, *, compiled: bool, servo: Any = None, seconds: float = 0.6) -> dict[str, Any]:
    spec = TrialSpec(preset=get_preset("A3"), profile=naive_profiles()[2], seed=7, timeout_s=seconds,
                     workspace=ws, servo=servo)
    return run_trial(spec, compiled=compiled)


def _same(py: dict[str, Any], c: dict[str, Any]) -> None:
    for k, a in py["log"].items():
        assert np.array_equal(a, c["log"][k]), k
    clock = ("wall_s", "real_time_factor")
    assert {k: v for k, v in py["meta"].items() if k not in clock} == {
        k: v for k, v in c["meta"].items() if k not in clock
    }


@pytest.mark.parametrize("name", ["industrial", "surgical", "random", "today"])
def test_the_compiled_trial_equals_the_python_path_with_every_servo_model(workspace: Any, name: str) -> None:
    rng = np.random.default_rng(5)
    model = random_model(rng) if name == "random" else SERVO_PRESETS["industrial" if name == "today" else name]
    ws = workspace if name == "today" else with_servos(workspace, model)  # today: rows from the measured q
    py, c = _trial(ws, compiled=False, servo=model), _trial(ws, compiled=True, servo=model)
    _same(py, c)
    assert py["meta"]["servo"]["rows"] == ("measured" if name == "today" else "commanded")


def test_the_ideal_model_is_the_trial_as_before(workspace: Any) -> None:
    before = _trial(workspace, compiled=True)
    ideal = _trial(with_servos(workspace, SERVO_PRESETS["ideal"]), compiled=True, servo=SERVO_PRESETS["ideal"])
    assert "servo" not in before["meta"] and "servo" not in ideal["meta"]
    _same(before, ideal)


def test_an_arm_that_does_not_follow_is_stopped_once_not_chattering(workspace: Any) -> None:
    """The controller assumes the industrial servo; the arm is four times slower: the follow
    check stops the command with a message naming the joint, and it stays stopped."""
    assumed = SERVO_PRESETS["industrial"]
    actual = dataclasses.replace(assumed, bandwidth_hz=7.5)
    for compiled in (False, True):
        out = _trial(with_servos(workspace, assumed), compiled=compiled, servo=actual, seconds=1.0)
        sv = out["meta"]["servo"]
        assert sv["stops"] == 1 and "from where the servo model puts it" in sv["stop_message"]
        st = out["log"]["status"]
        first = int(np.argmax(st == 2))
        assert (st[first:] == 2).all()
    assert _trial(with_servos(workspace, assumed), compiled=True, seconds=1.0)["meta"]["servo"]["stops"] == 0


# -- the table -------------------------------------------------------------------------------
def test_the_servo_table_reads_presets_and_fields_with_their_units() -> None:
    m = servo_from_table({"preset": "industrial", "delay_ms": 5, "bandwidth_hz": 20}, where="w.R1.servo")
    assert m.delay_s == pytest.approx(0.005) and m.bandwidth_hz == 20.0 and m.order == 1
    back = servo_from_table(servo_to_table(m), where="x")
    assert dataclasses.replace(back, name=m.name, source=m.source) == m
    assert servo_from_table("surgical", where="x") is SERVO_PRESETS["surgical"]
    ws = workspace_from_table({"R1": {"servo": {"preset": "surgical"}}, "R2": {"servo": "industrial"}})
    assert ws.servos is not None and ws.servos[0].name == "surgical" and ws.servos[1].name == "industrial"


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"delay_ms": -1}, "w.delay_ms"), ({"delay_ms": 500}, "w.delay_ms"),
        ({"order": 1, "bandwidth_hz": 0}, "w.bandwidth_hz"), ({"order": 3}, "w.order"),
        ({"rows": "both"}, "w.rows"), ({"preset": "robot"}, "w.preset"), ({"dealy_ms": 1}, "w.dealy_ms"),
        ({"a_max_rad_s2": "fast"}, "w.a_max_rad_s2"),
    ],
)
def test_a_bad_servo_field_is_named_as_written(table: dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError) as exc:
        servo_from_table(table, where="w")
    assert exc.value.field == field, exc.value


def test_the_controller_clamps_its_speed_to_the_servo_and_says_so(workspace: Any) -> None:
    slow = dataclasses.replace(SERVO_PRESETS["industrial"], v_max=1.0)
    ctrl = make_controller(get_preset("A3"), with_servos(workspace, slow))
    assert np.all(ctrl.joint_limits.q_dot_max <= 1.0 + 1e-9)
    assert ctrl.servo_notes and "clamped" in ctrl.servo_notes[0]
    # set again, to the ideal arm: the arms' own limits are back, in the step's copies too
    own = make_controller(get_preset("A3"), workspace).joint_limits.q_dot_max
    assert ctrl.set_servo([SERVO_PRESETS["ideal"]] * 2) == ()
    assert np.array_equal(ctrl.joint_limits.q_dot_max, own) and np.any(own > 1.0)
    b = ctrl.buffers
    assert np.array_equal(b.v_accept, own * (1.0 + 1e-6) + 1e-9)


# -- the fake robot ----------------------------------------------------------------------------
def test_the_fake_robot_puts_the_named_servo_behind_its_topics(workspace: Any) -> None:
    from vfkit.ros2.fakes import _servo_arm

    n = [r.n for r in workspace.robots]
    assert _servo_arm(workspace, None, n, workspace.q0, DT) is None
    assert _servo_arm(workspace, "ideal", n, workspace.q0, DT) is None
    arm = _servo_arm(workspace, "industrial", n, workspace.q0, DT)
    assert arm is not None and arm.models == (SERVO_PRESETS["industrial"],) * 2
    q = workspace.q0 + 0.01  # a step command: the joint states reach it 8 ms later, then lag
    seen = [arm.step(q).copy() for _ in range(12)]
    assert np.allclose(seen[7], workspace.q0, atol=3e-6) and not np.allclose(seen[11], workspace.q0, atol=1e-4)
    ws = with_servos(workspace, SERVO_PRESETS["surgical"])
    assert _servo_arm(ws, None, n, workspace.q0, DT).models[0].name == "surgical"


def test_fake_robot_refuses_an_unknown_servo_with_exit_2(capsys: Any) -> None:
    from vfkit.cli import main

    assert main(["ros2", "fake-robot", "--servo", "industrail"]) == 2
    err = capsys.readouterr().err
    assert "--servo" in err and "industrial" in err and "Traceback" not in err


# -- vfkit stress --------------------------------------------------------------------------------
def test_stress_draws_servo_models_and_measures_the_arm_behind_them() -> None:
    from vfkit.safety.stress import case_seeds, draw_servo, run_case

    seeds = case_seeds(11, 40)
    drawn = [draw_servo(s) for s in seeds]
    assert 0.5 < sum(m is not None for m in drawn) / len(drawn) < 0.9
    assert drawn == [draw_servo(s) for s in seeds]  # replayable
    seed = next(s for s, m in zip(seeds, drawn) if m is not None and m.order and m.delay_s > 0.005)
    c = run_case(seed, 1500)
    assert c["servo"] is not None and c["servo"]["delay_s"] > 0.005
    assert not c["failed"], c["crossings"]


def test_the_servo_sweep_spec_builds_servo_workspaces() -> None:
    from pathlib import Path

    from vfkit.sweep.spec import design_values, load_spec, point_workspace

    spec = load_spec(Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "servo.toml")
    values = design_values(spec)
    assert spec.n_points == 10
    for i, v in enumerate(values):
        ws = point_workspace(spec, i, v)
        m = ws.servos[0]
        assert m == ws.servos[1] and m.order == 1 and m.bandwidth_hz == 30.0
        assert m.delay_s == pytest.approx(v["workspace.servo.delay_ms"] * 1e-3) and m.rows == v["workspace.servo.rows"]
        assert make_controller(get_preset("A3"), ws).servo_rows == ("measured" if m.is_ideal else m.rows)


def test_the_reference_backend_applies_the_same_servo_mode(workspace: Any) -> None:
    """The acceleration box, the joint limits' braking curve and the row margins in
    ``ReferenceBackend.servo_limits`` and ``kernel.finish_kernel``: the same QP data, the
    same steps, along a pushed run (the reference backend fed the compiled one's q)."""
    from vfkit.objectives import Pose

    model = SERVO_PRESETS["surgical"]
    ws = with_servos(workspace, model)
    pc = make_controller(get_preset("A3"), ws, backend="compiled")
    pr = make_controller(get_preset("A3"), ws, backend="reference")
    q = ws.q0.copy()
    st = pc.states(q)
    rng = np.random.default_rng(3)
    push = [rng.standard_normal(3) * 0.004 for _ in range(2)]
    n = pc.n
    for k in range(150):
        t = k * DT
        s = np.sin(np.pi * min(t / 0.1, 1.0))
        targets = [Pose(st[i].t + s * push[i], st[i].r.copy()) for i in range(2)]
        rc, rr = pc.step(q, t, targets), pr.step(q, t, targets)
        assert rc.status == rr.status == "optimal"
        for name in ("bupper", "blower"):
            a, b = getattr(pc.buffers, name), getattr(pr.buffers, name)
            assert np.allclose(a, b, rtol=1e-7, atol=1e-9), (k, name, np.abs(a - b).max())
        assert np.allclose(rc.q_dot, rr.q_dot, atol=1e-6), (k, np.abs(rc.q_dot - rr.q_dot).max())
        pr.buffers.prev[2:] = pc.buffers.prev[2:]  # the same box centre from here on
        q = q + DT * rc.q_dot
    assert np.abs(pc.buffers.servo[1 : 1 + n]).min() > 0
