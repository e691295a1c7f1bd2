"""The operator models: "paced" (default) and "reactive" (docs/operators.md)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from vfkit.errors import ConfigError
from vfkit.presets import get_preset
from vfkit.sim import numerics
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import (
    OPERATOR_MODELS,
    OperatorProfile,
    SimulatedOperator,
    View,
    naive_profiles,
    with_model,
)
from vfkit.teleop.master import MasterDevice, RelativeMapping, default_camera
from vfkit.teleop.record import AngleTracker

ENTRY1 = np.array([-0.08, 0.0, 0.06])
ENTRY2 = np.array([0.08, 0.0, 0.06])
#: far: the loop 20 mm beyond R1's tip (R2's shaft stays ~18 mm clear of R1);
#: near: a 4.5 mm loop around R1's shaft 10 mm behind its tip (about 1 mm of clearance)
FAR = (0.010, 0.020)  # (loop radius about R1's shaft, axial offset beyond R1's tip), m
NEAR = (0.0045, -0.010)


@dataclass
class Loop:
    steps: int  # the step two loops were completed
    s: np.ndarray  # the speed factor of each step
    x: np.ndarray  # the reactive model's drift (centre u, v, radius, axial) of each step
    drift: np.ndarray  # the pre-generated drift of those steps
    tips: np.ndarray  # R2's tooltip


def _profile(model: str, **kw: float) -> OperatorProfile:
    p = naive_profiles(1, seed=0)[0]
    return replace(p, model=model, loop_time_s=6.0, max_lead_rad=50.0, **kw)  # type: ignore[arg-type]


def _loop(
    profile: OperatorProfile,
    *,
    geometry: tuple[float, float],
    seed: int = 5,
    resist_n: float = 0.0,
    max_steps: int = 30000,
) -> Loop:
    """Two loops with an ideal robot (R2's tooltip is where master 2 asks it to be; R1 held
    still), optionally with a force on master 2 of ``resist_n`` against the planned motion.
    Returns the completion step, the speed factors and the reactive model's drift."""
    cam = default_camera(np.zeros(3))
    t1 = np.zeros(3)
    l1 = -ENTRY1 / np.linalg.norm(ENTRY1)
    u = cam.R[:, 2] - (cam.R[:, 2] @ l1) * l1
    u /= np.linalg.norm(u)
    r_loop, axial = geometry
    t2 = t1 + axial * l1 + r_loop * u
    l2 = (t2 - ENTRY2) / np.linalg.norm(t2 - ENTRY2)
    masters = (MasterDevice(), MasterDevice())
    masters[0].position = np.array([-0.10, 0.0, 0.0])
    masters[1].position = np.array([0.10, 0.0, 0.0])
    q = np.array([1.0, 0.0, 0.0, 0.0])
    maps = (
        RelativeMapping(
            camera=cam, motion_scaling=0.5, slave_position=t1, slave_rotation=q,
            master_position=masters[0].position, master_orientation=masters[0].orientation,
        ),
        RelativeMapping(
            camera=cam, motion_scaling=0.5, slave_position=t2, slave_rotation=q,
            master_position=masters[1].position, master_orientation=masters[1].orientation,
        ),
    )
    op = SimulatedOperator(
        profile=profile, rng=np.random.default_rng(seed), camera=cam, mappings=maps,
        masters=masters, entry_point_2=ENTRY2, shaft_direction_2=l2, duration_s=max_steps * 1e-3,
        r_guide_m=r_loop, axial_offset_m=axial,
    )
    tracker = AngleTracker(cam.R[:, 2])
    angle = tracker.update(t1, l1, t2)
    zero = np.zeros(3)
    F2 = np.zeros(3)
    past: list[np.ndarray] = []
    s_hist, x_hist, tips = [], [], []
    done = None
    for k in range(max_steps):
        op.step(View(t1, l1, t2, angle), (zero, F2))
        t2 = maps[1].update(masters[1])[0]
        angle = tracker.update(t1, l1, t2)
        s_hist.append(op.speed_factor)
        x_hist.append(op._st[numerics.OP_XDRIFT : numerics.OP_XDRIFT + 4].copy())
        tips.append(t2.copy())
        past.append(op.intent)
        if resist_n and len(past) > 20:
            d = cam.R.T @ (past[-1] - past[-21])  # the planned motion, seen from the master
            F2 = -resist_n * d / np.linalg.norm(d)
        if abs(angle) >= 4 * np.pi:
            done = k + 1
            break
    assert done is not None, "two loops not finished"
    return Loop(done, np.array(s_hist), np.array(x_hist), np.array(op.drift[:done]), np.array(tips))


def test_models_and_validation() -> None:
    p = naive_profiles(1)[0]
    assert p.model == "paced" and OPERATOR_MODELS == ("paced", "reactive")
    for bad in ("fast", "", "Reactive", 1):
        with pytest.raises(ConfigError) as e:
            replace(p, model=bad)  # type: ignore[arg-type]
        assert e.value.field == "operator.model" and e.value.value == bad
        assert "'paced'" in e.value.allowed and "'reactive'" in e.value.allowed
    with pytest.raises(ConfigError) as e:
        with_model(naive_profiles(2), "bogus")
    assert e.value.field == "operator.model"
    for field, value in (("force_threshold_n", -0.01), ("care_exponent", float("nan")),
                         ("effective_width_sd", -1.0)):
        with pytest.raises(ConfigError) as e:
            replace(p, **{field: value})  # type: ignore[arg-type]
        assert e.value.field == f"operator.{field}"
    for value in (0.0, 1.5):
        with pytest.raises(ConfigError) as e:
            replace(p, min_speed_factor=value)
        assert e.value.field == "operator.min_speed_factor"
    ps = naive_profiles(3)
    rs = with_model(ps, "reactive")
    assert [r.model for r in rs] == ["reactive"] * 3
    assert [replace(r, model="paced") for r in rs] == ps  # nothing else changed
    assert with_model(rs, "paced") == ps


def test_default_model_is_paced_and_unchanged() -> None:
    """A short A3 trial logs the same with model="paced" given explicitly as by default."""
    p = naive_profiles(1)[0]
    a = run_trial(TrialSpec(preset=get_preset("A3"), profile=p, seed=11, timeout_s=0.4))
    b = run_trial(
        TrialSpec(preset=get_preset("A3"), profile=with_model([p], "paced")[0], seed=11, timeout_s=0.4)
    )
    for key in ("tip2", "master2", "force2", "angle"):
        assert np.array_equal(a["log"][key], b["log"][key])
    assert a["meta"]["profile"]["model"] == "paced"


def test_reactive_equals_paced_without_force_or_boundary() -> None:
    paced = _loop(_profile("paced"), geometry=FAR)
    reactive = _loop(_profile("reactive"), geometry=FAR)
    assert np.all(reactive.s == 1.0)
    assert abs(reactive.steps - paced.steps) <= 2
    assert np.allclose(reactive.tips[:1000], paced.tips[:1000], atol=1e-12)


def test_reactive_slows_when_resistance_is_felt() -> None:
    free = _loop(_profile("reactive"), geometry=FAR)
    held = _loop(_profile("reactive"), geometry=FAR, resist_n=0.4)
    # the same person with the paced model keeps their pace (the hand only yields F / K)
    paced_free = _loop(_profile("paced"), geometry=FAR)
    paced_held = _loop(_profile("paced"), geometry=FAR, resist_n=0.4)
    assert abs(paced_held.steps - paced_free.steps) < 0.03 * paced_free.steps
    assert held.steps > 1.3 * free.steps
    s = held.s[2000:]
    assert s.max() < 0.8 and s.min() >= 0.3
    # a force below the detection threshold (0.03 N) is not reacted to
    faint = _loop(_profile("reactive"), geometry=FAR, resist_n=0.02)
    assert np.all(faint.s == 1.0)  # (the hand still yields a little: F / K)
    assert abs(faint.steps - free.steps) < 0.005 * free.steps


def test_reactive_slows_near_a_boundary_and_takes_more_care() -> None:
    paced_far = _loop(_profile("paced"), geometry=FAR)
    paced_near = _loop(_profile("paced"), geometry=NEAR)
    far = _loop(_profile("reactive"), geometry=FAR)
    near = _loop(_profile("reactive"), geometry=NEAR)
    # the pace of the paced model does not depend on the clearance ...
    assert abs(paced_near.steps - paced_far.steps) < 0.03 * paced_far.steps
    # ... the reactive operator's does: ~1 mm of clearance against c_ref = 2.07 sigma
    assert near.steps > 1.5 * far.steps
    assert np.median(near.s) < 0.6
    # signal-dependent noise: moving slower, their drift wanders less than the pre-generated one
    x, d = near.x[3000:], near.drift[3000:]
    assert np.std(x, axis=0).mean() < 0.8 * np.std(d, axis=0).mean()
    # care_exponent 0: the same slowing, the drift as generated
    nocare = _loop(_profile("reactive", care_exponent=0.0), geometry=NEAR)
    assert np.allclose(nocare.x, nocare.drift, atol=1e-12)


def test_reactive_is_deterministic_per_seed() -> None:
    prof = with_model(naive_profiles(1), "reactive")[0]
    runs = [
        run_trial(TrialSpec(preset=get_preset("A2"), profile=prof, seed=seed, timeout_s=0.5))
        for seed in (7, 7, 8)
    ]
    assert np.array_equal(runs[0]["log"]["tip2"], runs[1]["log"]["tip2"])
    assert np.array_equal(runs[0]["log"]["master2"], runs[1]["log"]["master2"])
    assert not np.array_equal(runs[0]["log"]["tip2"], runs[2]["log"]["tip2"])
    assert runs[0]["meta"]["profile"]["model"] == "reactive"
    a = _loop(_profile("reactive"), geometry=NEAR, seed=3)
    b = _loop(_profile("reactive"), geometry=NEAR, seed=3)
    assert a.steps == b.steps and np.array_equal(a.s, b.s)
