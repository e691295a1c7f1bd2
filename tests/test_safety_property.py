"""Property-based closed-loop tests: adversarial master streams through the guard into the
controller (A3 and A2). Over every step: no fixture crossed by more than 0.05 mm once
inside it (shaft-shaft r_min, entry spheres, LVF cylinder and planes), no joint beyond its
limits by more than 1e-3 rad, every q_dot finite and within the velocity limits.

The default run covers about 20,000 control steps; ``-m slow`` adds 110,000 more.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller
from vfkit.safety import GuardConfig, SafetySupervisor
from vfkit.safety.scenarios import AdversarialMasters, LoopReport, Segment, run_closed_loop
from vfkit.workspace import build_workspace

STEPS_PER_EXAMPLE = 2500
TOL_M = 5e-5
TOL_RAD = 1e-3

_WS = build_workspace()

directions = st.tuples(
    st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)
).filter(lambda d: sum(x * x for x in d) > 0.01)

arms = st.sampled_from([0, 1, 2])


def _seg(kind: str, steps: st.SearchStrategy[int], amplitude: st.SearchStrategy[float],
         frequency: st.SearchStrategy[float] | None = None) -> st.SearchStrategy[Segment]:
    return st.builds(
        Segment, kind=st.just(kind), steps=steps, arm=arms, amplitude=amplitude,
        frequency_hz=frequency if frequency is not None else st.just(0.0), direction=directions,
    )


segments = st.one_of(
    _seg("drift", st.integers(50, 600), st.floats(0.0, 0.2)),  # up to 0.2 m/s
    _seg("jump", st.integers(1, 300), st.floats(0.001, 0.1)),  # up to 10 cm
    _seg("spin", st.integers(50, 400), st.floats(1.0, 20.0)),  # up to 20 rad/s
    _seg("oscillate", st.integers(100, 600), st.floats(0.0005, 0.008), st.floats(10.0, 50.0)),
    _seg("nan", st.integers(1, 40), st.just(0.0)),
    _seg("nonunit", st.integers(1, 30), st.floats(0.01, 2.0)),
    _seg("drop", st.integers(1, 200), st.just(0.0)),  # short drops and > 50 ms silences
    _seg("clutch", st.integers(20, 400), st.just(0.0)),
    _seg("hold", st.integers(10, 200), st.just(0.0)),
)

scenarios = st.lists(segments, min_size=3, max_size=14)


def _run(preset_name: str, segs: list[Segment], total: LoopReport) -> None:
    report = LoopReport()  # per example, so that a failure (and its shrinking) is this example's
    ctrl = make_controller(get_preset(preset_name), _WS)
    states = ctrl.states(_WS.q0)
    start = [Pose(s.t.copy(), s.r.copy()) for s in states]
    sup = SafetySupervisor(ctrl, start, config=GuardConfig())
    masters = AdversarialMasters(start, segs)
    run_closed_loop(supervisor=sup, masters=masters, q0=_WS.q0, steps=STEPS_PER_EXAMPLE, report=report)
    total.merge(report)
    assert report.steps == STEPS_PER_EXAMPLE
    bad = report.violations(tol_m=TOL_M, tol_rad=TOL_RAD)
    assert not bad, f"{preset_name} {segs}: {bad}"
    assert not report.never_inside, report.never_inside


def _property(preset_name: str, examples: int, report: LoopReport):  # type: ignore[no-untyped-def]
    @settings(
        max_examples=examples, derandomize=True, deadline=None, database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(segs=scenarios)
    def body(segs: list[Segment]) -> None:
        _run(preset_name, segs, report)

    return body


def _summary(name: str, rep: LoopReport) -> str:
    worst = {k: f"{v * 1e3:.5f} mm" for k, v in rep.max_violation.items()}
    return (
        f"{name}: {rep.steps} steps; max violations {worst}; joints {rep.max_joint_violation_rad:.3g} rad; "
        f"max |q_dot|/q_dot_max {rep.max_q_dot_ratio:.4f}; statuses {dict(rep.statuses)}"
    )


@pytest.mark.parametrize(("preset_name", "examples"), [("A3", 6), ("A2", 2)])
def test_adversarial_masters_keep_every_fixture(preset_name: str, examples: int) -> None:
    rep = LoopReport()
    _property(preset_name, examples, rep)()
    print(_summary(preset_name, rep))
    assert rep.steps >= examples * STEPS_PER_EXAMPLE
    assert not rep.violations(tol_m=TOL_M, tol_rad=TOL_RAD)
    # the adversarial streams did exercise the guard
    assert sum(rep.statuses.values()) == rep.steps


@pytest.mark.slow
@pytest.mark.parametrize(("preset_name", "examples"), [("A3", 32), ("A2", 12)])
def test_adversarial_masters_keep_every_fixture_full(
    preset_name: str, examples: int, request: pytest.FixtureRequest
) -> None:
    if "slow" not in (request.config.option.markexpr or "") and os.environ.get("VFKIT_SLOW") != "1":
        pytest.skip("the 110,000-step run: select it with -m slow (or VFKIT_SLOW=1)")
    rep = LoopReport()
    _property(preset_name, examples, rep)()
    print(_summary(preset_name, rep))
    assert rep.steps >= examples * STEPS_PER_EXAMPLE
    assert not rep.violations(tol_m=TOL_M, tol_rad=TOL_RAD)


def test_a_worst_case_stream_is_rejected_and_held() -> None:
    """A fixed nasty sequence: 10 cm jump, NaN burst, 20 rad/s spin, 50 Hz shaking, a 120 ms
    silence; the guard counts each rejection and the loop keeps every fixture."""
    segs = [
        Segment("jump", 50, arm=1, amplitude=0.1, direction=(0.0, 0.0, -1.0)),
        Segment("nan", 20, arm=2),
        Segment("spin", 300, arm=1, amplitude=20.0, direction=(0.0, 1.0, 0.0)),
        Segment("oscillate", 400, arm=2, amplitude=0.006, frequency_hz=50.0, direction=(1.0, 1.0, 0.0)),
        Segment("drop", 120, arm=0),
        Segment("drift", 600, arm=1, amplitude=0.15, direction=(0.0, 0.0, -1.0)),
    ]
    ctrl = make_controller(get_preset("A3"), _WS)
    states = ctrl.states(_WS.q0)
    start = [Pose(s.t.copy(), s.r.copy()) for s in states]
    sup = SafetySupervisor(ctrl, start)
    masters = AdversarialMasters(start, segs)
    q, rep = run_closed_loop(supervisor=sup, masters=masters, q0=_WS.q0, steps=2000)
    assert not rep.violations(tol_m=TOL_M, tol_rad=TOL_RAD), rep.violations()
    assert sup.counts["position_jump"] >= 50  # every packet of the jumped stream, held
    assert sup.counts["non_finite"] == 40  # 20 steps x both arms
    assert sup.counts["master_timeout"] == 1 and sup.counts["master_resumed"] == 1
    assert np.isfinite(q).all()


#: Found by this property test on core 717464c (before the entry-point speed rows): the
#: entry spheres were left by 0.50 mm (R1) and 0.92 mm (R2). Kept as a regression case.
REGRESSION_717464C = [
    Segment(kind='clutch', steps=69, arm=1, amplitude=0.0, frequency_hz=0.0, direction=(1.3759913300280387e-301, 0.10172853156337136, -0.4122295281709961)),
    Segment(kind='nan', steps=15, arm=1, amplitude=0.0, frequency_hz=0.0, direction=(-0.9614862694860573, -0.5815177720819865, 2.220446049250313e-16)),
    Segment(kind='drift', steps=191, arm=0, amplitude=0.1909756908405279, frequency_hz=0.0, direction=(0.9489655259764849, 0.15320018280275272, -0.75826317673739)),
    Segment(kind='clutch', steps=262, arm=1, amplitude=0.0, frequency_hz=0.0, direction=(-0.1752649189278388, -0.0, -0.84606498369596)),
    Segment(kind='spin', steps=270, arm=1, amplitude=1.9803630757893123, frequency_hz=0.0, direction=(0.7507473624811172, -0.5559641105548762, 0.18428644217121293)),
    Segment(kind='clutch', steps=96, arm=0, amplitude=0.0, frequency_hz=0.0, direction=(-8.688663239209735e-145, -0.669119054837596, 0.879046601517719)),
    Segment(kind='nonunit', steps=16, arm=1, amplitude=0.706172253542215, frequency_hz=0.0, direction=(0.06315070520516897, 0.41320617963624007, 0.60516670483449)),
    Segment(kind='hold', steps=101, arm=2, amplitude=0.0, frequency_hz=0.0, direction=(0.3217705716515613, -7.313930248979583e-243, 0.6157988811532826)),
    Segment(kind='clutch', steps=206, arm=1, amplitude=0.0, frequency_hz=0.0, direction=(0.6890557485125925, -0.8128832774400547, 1.5502251548337682e-173)),
    Segment(kind='jump', steps=87, arm=1, amplitude=0.03989935805956319, frequency_hz=0.0, direction=(0.720437150377562, 0.02, 0.9421812458030665)),
    Segment(kind='drift', steps=332, arm=2, amplitude=0.1609807117894161, frequency_hz=0.0, direction=(-1.6589267583692184e-244, -7.92141260855369e-91, -0.5127939512928065)),
    Segment(kind='spin', steps=324, arm=0, amplitude=14.326987695946478, frequency_hz=0.0, direction=(1.5966587019648809e-108, -0.2872157112105359, -4.125036309907169e-225)),
    Segment(kind='drift', steps=324, arm=0, amplitude=0.19262154886289964, frequency_hz=0.0, direction=(-0.3164692045075709, 6.342973786801503e-68, 0.9636887349699639)),
    Segment(kind='jump', steps=23, arm=1, amplitude=0.050708881206119175, frequency_hz=0.0, direction=(-1.4800297894039435e-131, 0.5966710503922488, 0.5785708910318372)),
]


def test_regression_entry_sphere_overshoot_found_on_717464c() -> None:
    rep = LoopReport()
    _run("A3", REGRESSION_717464C, rep)
    assert rep.steps == STEPS_PER_EXAMPLE
    assert max(rep.max_violation[n] for n in ("entry_sphere.R1", "entry_sphere.R2")) <= TOL_M
