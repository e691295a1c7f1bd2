"""`vfkit stress`: seeded adversarial runs of the whole loop (guard, controller, arms).

Each case is drawn from one integer seed (so a failing case replays with ``--replay SEED``):
a preset (A1..B2, or A3_ANATOMY: A3 with the thorax as a mesh keep-out on both tooltips) with
a few random valid overrides of its parameters (written out as the
TOML a user would give to ``--config``), a start pose (the computed start, or bumped by
N(0, 0.03 rad) per joint so that shafts and tooltips start outside their fixtures), and a
master stream of segments: 10 cm jumps, fast spins, 10-50 Hz shaking, NaN and inf bursts,
non-unit quaternions, dropouts (also longer than the guard's timeout), clutching, drifts
and holds (``vfkit.safety.scenarios``). The case runs through ``SafetySupervisor`` and the
compiled controller on simulated arms integrating q += dt q_dot at dt = 1 ms; in most cases
the arms are behind a random servo model (``draw_servo``: delay, lag, limits, quantization,
noise; docs/controller.md, "On a real arm"), the controller in its servo mode, every fixture
measured at the arm's measured joints and the measured joints checked against the model
(``CommandFollow``, as the live node does). ``draw_servo_case`` also draws servos beyond
the stated bound: too slow for the servo mode's largest margin (``set_servo`` must refuse
them, naming the servo table's field), or an arm that is not the controller's model (slower
or later: the follow check must stop it, braking within the servo's a_max).

Measured over every step: each fixture's crossing beyond its boundary from the moment the
state is first inside it (a start outside is first returned to), joint-limit excursions,
non-finite outputs, |q_dot| over its limit, relaxed steps, safe stops, QP failures, the
joint-steps a servo's own speed or acceleration limit engaged and the smallest distance to
every boundary. A case fails on a crossing beyond 0.05 mm (1e-3 rad for joints), a
non-finite output or a velocity over its limit; within the stated bound also on a servo
driven out of its linear range or a follow stop, beyond it on a refusal that does not name
the servo field, or a crossing before the follow check stopped an arm that is not its
model. The summary lists the seeds of failing cases.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.controller.servo import CommandFollow, ServoArm, ServoModel, check_bound, stop_q_dot
from vfkit.errors import ConfigError
from vfkit.fileio import write_json
from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller
from vfkit.procs import init_child
from vfkit.safety import GuardConfig, SafetySupervisor
from vfkit.safety.mesh_suite import stress_mesh
from vfkit.safety.scenarios import AdversarialMasters, Segment
from vfkit.workspace import build_workspace, with_servos

TOL_M = 5e-5
TOL_RAD = 1e-3
CASE_STEPS = 5000
#: the presets a case is drawn from (A3_ANATOMY: its mesh keep-out rows, docs/anatomy.md)
PRESET_NAMES = ("A1", "A2", "A3", "B1", "B2", "A3_ANATOMY")
#: the share of cases with a random generated mesh keep-out (tooltip and shaft of one arm)
MESH_P = 0.4
#: parameters a case may override, with the ranges drawn from (units in the names)
OVERRIDES: dict[str, tuple[float, float]] = {
    "r_max_mm": (15.0, 30.0),
    "r_guide_mm": (6.0, 14.0),
    "d_safe_rcm_mm": (1.5, 4.0),
    "d_pi_min_mm": (-12.0, -4.0),
    "d_pi_max_mm": (6.0, 14.0),
    "eta_d": (5.0, 60.0),
    "eta_rcm": (5.0, 60.0),
    "gamma": (0.005, 0.1),
    "beta": (0.3, 0.8),
    "eta_guide": (0.1, 5.0),
    "q_dot_max": (0.5, 1.5),
    "margin_mm": (0.01, 0.05),
    "rcm_speed_max_mm_s": (50.0, 150.0),
}


def _segments(rng: np.random.Generator, steps: int) -> list[Any]:
    out: list[Any] = []
    total = 0
    while total < steps:
        kind = str(rng.choice(
            ["drift", "jump", "spin", "oscillate", "nan", "nonunit", "drop", "clutch", "hold"],
            p=[0.16, 0.14, 0.12, 0.14, 0.08, 0.06, 0.1, 0.1, 0.1],
        ))
        n = int({
            "drift": rng.integers(50, 600), "jump": rng.integers(1, 300), "spin": rng.integers(50, 400),
            "oscillate": rng.integers(100, 600), "nan": rng.integers(1, 40), "nonunit": rng.integers(1, 30),
            "drop": rng.integers(1, 200), "clutch": rng.integers(20, 400), "hold": rng.integers(10, 200),
        }[kind])
        amp = float({
            "drift": rng.uniform(0.0, 0.2), "jump": rng.uniform(0.001, 0.1), "spin": rng.uniform(1.0, 20.0),
            "oscillate": rng.uniform(0.0005, 0.008), "nonunit": rng.uniform(0.01, 2.0),
        }.get(kind, 0.0))
        d = rng.normal(size=3)
        out.append(Segment(
            kind=kind, steps=n, arm=int(rng.integers(0, 3)), amplitude=amp,
            frequency_hz=float(rng.uniform(10.0, 50.0)) if kind == "oscillate" else 0.0,
            direction=tuple(float(x) for x in fla.unit(d)),  # type: ignore[arg-type]
        ))
        total += n
    return out


def draw_case(seed: int, steps: int = CASE_STEPS, nq: int | None = None) -> dict[str, Any]:
    """The case of ``seed``: preset, overrides (and their TOML), start, segments. ``nq``: the
    workspace's joint count (both arms'; default the infant-thorax workspace's), the size of
    the start's joint bump."""
    if nq is None:
        nq = len(build_workspace().q0)

    rng = np.random.default_rng(np.random.SeedSequence([seed, 7919]))
    name = str(rng.choice(PRESET_NAMES))
    overrides: dict[str, float] = {}
    for _ in range(50):  # redraw until the overrides make a valid preset
        keys = rng.choice(sorted(OVERRIDES), size=int(rng.integers(0, 4)), replace=False)
        overrides = {str(k): round(float(rng.uniform(*OVERRIDES[str(k)])), 4) for k in keys}
        try:
            get_preset(name).replace(**overrides)
            break
        except ConfigError:
            continue
    else:  # pragma: no cover - 50 invalid draws in a row
        overrides = {}
    toml = f"[{name}]\n" + "".join(f"{k} = {v!r}\n" for k, v in overrides.items())
    bumped = bool(rng.random() < 0.35)
    bump = rng.normal(scale=0.03, size=nq) if bumped else np.zeros(nq)
    segments = _segments(rng, steps)
    # a random generated mesh (vfkit.safety.mesh_suite.stress_mesh) on one arm, drawn last so
    # that the rest of a seed's case is what it was before meshes were drawn
    mesh = None
    if rng.random() < MESH_P:
        mesh = {"seed": int(rng.integers(2**31)), "arm": int(rng.integers(0, 2)),
                "stl": bool(rng.random() < 0.5), "max_rows": int(rng.integers(2, 9))}
    return {
        "seed": seed, "preset": name, "overrides": overrides, "toml": toml,
        "start": "bumped" if bumped else "q0", "bump": bump, "segments": segments,
        "steps": steps, "mesh": mesh,
    }


#: the share of cases whose arms are behind a random servo model
SERVO_SHARE = 0.7


def draw_servo(seed: int) -> Any:
    """The servo model of case ``seed`` (None: the ideal integrator), from its own stream so
    that the rest of the case is drawn as without servos: a delay of 0-20 ms, no lag or a
    first- or second-order one of 8-60 Hz, the arm's own speed and acceleration limits
    sometimes, quantization and noise sometimes, a command acceleration of 2-8 rad/s^2."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 29]))
    if rng.random() >= SERVO_SHARE:
        return None
    order = int(rng.integers(0, 3))
    return ServoModel(
        name=f"stress{seed}", delay_s=float(rng.uniform(0.0, 0.020)), order=order,
        bandwidth_hz=float(rng.uniform(8.0, 60.0)) if order else 0.0, zeta=float(rng.uniform(0.7, 1.5)),
        v_max=float(rng.uniform(1.0, 3.0)) if rng.random() < 0.5 else 0.0,
        a_max=float(rng.uniform(10.0, 60.0)) if rng.random() < 0.5 else 0.0,
        quantum_rad=float(rng.choice([0.0, 1e-6, 1e-5])), noise_rad=float(rng.choice([0.0, 5e-6, 2e-5])),
        a_cmd=float(rng.uniform(2.0, 8.0)), seed=int(rng.integers(0, 1 << 30)),
    )


#: the shares of servo cases drawn beyond the stated bound (``draw_servo_case``): a servo too
#: slow for the servo mode's largest margin (set_servo must refuse it, naming the field), and
#: an arm that is not the controller's model (the follow check must stop it)
BEYOND_MARGIN_P = 0.12
NOT_THE_MODEL_P = 0.12


def draw_servo_case(seed: int) -> dict[str, Any]:
    """The servo of case ``seed`` (docs/controller.md, "On a real arm"): ``model`` the
    controller's (``draw_servo``; None: the ideal integrator) and ``actual`` the simulated
    arm's, with ``kind``: "inside" (the arm is the model), "beyond_margin" (a lag of 1-5 Hz
    under a command box of 4-8 rad/s^2: a margin beyond ``servo.MAX_MARGIN_RAD``, which
    ``Controller.set_servo`` refuses) or "not_the_model" (the arm's bandwidth 0.3-0.7 of the
    model's, or 3-10 ms more delay, and half its acceleration limit: the follow check's
    case). Drawn from a stream of its own, so the rest of the case is as before."""
    model = draw_servo(seed)
    out: dict[str, Any] = {"kind": "ideal" if model is None else "inside", "model": model, "actual": model}
    if model is None:
        return out
    rng = np.random.default_rng(np.random.SeedSequence([seed, 31]))
    u = float(rng.random())
    if u < BEYOND_MARGIN_P:
        order = int(rng.integers(1, 3))
        m = dataclasses.replace(model, order=order, bandwidth_hz=float(rng.uniform(1.0, 5.0)),
                                a_cmd=float(rng.uniform(4.0, 8.0)))
        out.update(kind="beyond_margin", model=m, actual=m)
    elif u < BEYOND_MARGIN_P + NOT_THE_MODEL_P:
        if model.order:
            slower = model.bandwidth_hz * float(rng.uniform(0.3, 0.7))
            actual = dataclasses.replace(model, bandwidth_hz=slower)
        else:
            actual = dataclasses.replace(model, delay_s=model.delay_s + float(rng.uniform(0.003, 0.010)))
        out.update(kind="not_the_model", actual=dataclasses.replace(actual, a_max=0.5 * model.a_max))
    return out


def _refused(
    seed: int, steps: int, case: dict[str, Any], sc: dict[str, Any], exc: ConfigError
) -> dict[str, Any]:
    """The report of a case whose servo model ``Controller.set_servo`` refused: nothing ran;
    it fails unless the error names the servo table's field ("workspace.R1.servo.KEY")."""
    named = ".servo." in exc.field and exc.field.startswith("workspace.R")
    return {
        "seed": seed, "preset": case["preset"], "overrides": case["overrides"], "toml": case["toml"],
        "start": case["start"], "steps": 0, "requested_steps": steps, "wall_s": 0.0, "servo_kind": sc["kind"],
        "servo": dataclasses.asdict(sc["model"]), "servo_refused": str(exc), "servo_refused_field": exc.field,
        "servo_saturated_steps": 0, "servo_limited": 0, "follow_stop_step": None, "worst_crossing_m": {},
        "crossings": {}, "crossings_after_stop": {}, "never_inside": [], "max_joint_violation_rad": 0.0,
        "max_q_dot_ratio": 0.0, "non_finite_outputs": 0, "relaxed_steps": 0, "safe_stops": 0, "statuses": {},
        "qp_failures": 0, "failed": not named, "mesh": None, "row_budget_hits": 0, "segments": [],
    }


def _supervised(ctrl: Any, ws: Any, servo: Any, segments: Any) -> tuple[Any, Any]:
    """The case's supervisor and master stream, from the start's poses; behind a servo with
    its own acceleration limit the guard's stop ramp is no faster than the arm can stop."""
    start = [Pose(s.t.copy(), s.r.copy()) for s in ctrl.states(ws.q0)]
    cfg = GuardConfig()
    if servo is not None and servo.a_max:
        v = float(np.max(ctrl.joint_limits.q_dot_max))
        ramp = 1.2 * v * ctrl.servo_bounds[0].gain_abs / servo.a_max
        cfg = dataclasses.replace(cfg, stop_time_s=max(cfg.stop_time_s, ramp))
    return SafetySupervisor(ctrl, start, config=cfg), AdversarialMasters(start, segments)


def run_case(seed: int, steps: int = CASE_STEPS, workspace: Any = None) -> dict[str, Any]:
    """Run one case (in ``workspace``, default the infant thorax); its report as plain data."""
    ws = workspace or build_workspace()
    case = draw_case(seed, steps, len(ws.q0))
    # the guard logs every rejected packet; here they are counted, not printed
    logging.getLogger("vfkit").setLevel(logging.ERROR)
    preset = get_preset(case["preset"]).replace(**case["overrides"])
    sc = draw_servo_case(seed)
    servo, actual = sc["model"], sc["actual"]
    if servo is not None:
        ws = with_servos(ws, servo)
    try:
        with tempfile.TemporaryDirectory() as folder:
            extra = stress_mesh(case["mesh"], ws, folder, ws.q0 + case["bump"]) if case["mesh"] else []
            ctrl = make_controller(preset, ws, extra_constraints=extra)
    except ConfigError as exc:  # beyond the stated bound: the documented refusal
        if servo is None or "servo" not in exc.field:
            raise
        return _refused(seed, steps, case, sc, exc)
    q = ws.q0 + case["bump"]
    arm = follow = None
    if servo is not None:  # the arm behind its servo; the rows from the command (q)
        arm = ServoArm((actual, actual), tuple(r.n for r in ws.robots), q, 1e-3)
        follow = CommandFollow.make(ctrl, q, 1e-3)
    sup, masters = _supervised(ctrl, ws, servo, case["segments"])
    fixtures = [c for c in ctrl.constraints if any(c.boundaries)]  # not the entry-point speed rows
    inside = {c.name: False for c in fixtures}
    worst = {c.name: 0.0 for c in fixtures}
    after = {c.name: 0.0 for c in fixtures}  # the worst after a follow stop (the arm not its model)
    vmax = np.asarray(ctrl.joint_limits.q_dot_max, dtype=float)
    statuses: Counter[str] = Counter()
    nonfinite = relaxed = 0
    joint = 0.0
    speed = 0.0
    stopped_at: int | None = None
    t0 = time.perf_counter()
    for k in range(steps):
        t = k * 1e-3
        res = None
        if follow is not None and stopped_at is None and follow.check(arm.q_meas) is not None:  # type: ignore[union-attr]
            stopped_at = k  # latched: the command brakes within the servo's a_max from here on
        if stopped_at is not None:
            q_dot = stop_q_dot(ctrl)
            statuses["follow_stop"] += 1
        else:
            out = sup.step(q, t, masters.next())
            res, q_dot = out.result, out.q_dot
            statuses[out.status] += 1
        if arm is not None:
            st = ctrl.states(arm.q_meas.copy())
        else:
            st = res.states if res is not None and res.states else ctrl.states(q)
        for c in fixtures:
            v = float(c.violation(st, t))
            if inside[c.name]:
                w = after if stopped_at is not None else worst
                w[c.name] = max(w[c.name], v)
            elif v == 0.0:
                inside[c.name] = True
        joint = max(joint, ctrl.joint_limits.violation(q if arm is None else arm.q_meas))
        if res is not None and res.relaxed:
            relaxed += 1
        if not np.isfinite(q_dot).all():
            nonfinite += 1
            continue
        speed = max(speed, float(np.max(np.abs(q_dot) / vmax)))
        q = q + 1e-3 * q_dot
        if arm is not None:
            arm.step(q)
            follow.advance(q_dot)  # type: ignore[union-attr]
    wall = time.perf_counter() - t0
    return _report(case, sc, steps, wall, {
        "worst": worst, "after": after, "inside": inside, "joint": joint, "speed": speed,
        "nonfinite": nonfinite, "relaxed": relaxed, "statuses": statuses, "stopped_at": stopped_at,
        "saturated": 0 if arm is None else arm.saturated_steps, "sup": sup, "ctrl": ctrl, "mesh": bool(extra),
    })


def _report(
    case: dict[str, Any], sc: dict[str, Any], steps: int, wall: float, r: dict[str, Any]
) -> dict[str, Any]:
    """A run case's report (``run_case``) from what its loop measured (``r``)."""
    crossings = {k: v for k, v in r["worst"].items() if v > TOL_M}
    kind, servo, actual = sc["kind"], sc["model"], sc["actual"]
    saturated, stopped_at = r["saturated"], r["stopped_at"]
    # within the stated bound (the arm is its model, accepted by set_servo) a crossing, a servo
    # driven out of its linear range or a follow stop fails the case; an arm that is not its
    # model must be stopped by the follow check before it crosses (what it does after the stop
    # is reported: ``crossings_after_stop``)
    failed = bool(crossings) or r["joint"] > TOL_RAD or r["nonfinite"] > 0 or r["speed"] > 1.0 + 1e-6
    if kind == "inside" or kind == "beyond_margin":
        failed = failed or saturated > 0 or stopped_at is not None
    sup, statuses = r["sup"], r["statuses"]
    return {
        "seed": case["seed"], "preset": case["preset"], "overrides": case["overrides"], "toml": case["toml"],
        "start": case["start"], "steps": steps, "wall_s": wall, "servo_kind": kind,
        "servo": None if servo is None else dataclasses.asdict(servo),
        "servo_actual": None if actual is None or actual == servo else dataclasses.asdict(actual),
        "servo_refused": None,
        # joint-steps the servo's own limits engaged (its command beyond the lag bound's terms)
        "servo_saturated_steps": saturated, "servo_limited": sup.servo_limited,
        "follow_stop_step": stopped_at,
        "worst_crossing_m": r["worst"], "crossings": crossings,
        "crossings_after_stop": {k: v for k, v in r["after"].items() if v > TOL_M},
        "never_inside": [k for k, v in r["inside"].items() if not v],
        "max_joint_violation_rad": r["joint"], "max_q_dot_ratio": r["speed"],
        "non_finite_outputs": r["nonfinite"],
        "relaxed_steps": r["relaxed"], "safe_stops": sup.safe_stops, "statuses": dict(statuses),
        "qp_failures": sum(n for s, n in statuses.items() if s == "solver_fault"), "failed": failed,
        "mesh": case["mesh"] if r["mesh"] else None,
        "row_budget_hits": sum(int(getattr(c, "budget_hits", 0)) for c in r["ctrl"].constraints),
        "segments": [dataclasses.asdict(s) for s in case["segments"]],
    }


def summarize(
    cases: list[dict[str, Any]], *, seed: int, requested_steps: int, wall_s: float
) -> dict[str, Any]:
    crossings: Counter[str] = Counter()
    worst: dict[str, float] = {}
    statuses: Counter[str] = Counter()
    for c in cases:
        for k, v in c["worst_crossing_m"].items():
            worst[k] = max(worst.get(k, 0.0), v)
            if v > TOL_M:
                crossings[k] += 1
        statuses.update(c["statuses"])
    steps = sum(c["steps"] for c in cases)
    kinds = Counter(c.get("servo_kind", "ideal") for c in cases)
    servo = [c for c in cases if c.get("servo") is not None and c.get("servo_refused") is None]
    inside = [c for c in servo if c["servo_kind"] != "not_the_model"]
    other = [c for c in servo if c["servo_kind"] == "not_the_model"]
    refused = [c for c in cases if c.get("servo_refused")]
    return {
        "seed": seed, "requested_steps": requested_steps, "steps": steps, "cases": len(cases),
        "wall_s": wall_s, "steps_per_s": steps / wall_s if wall_s > 0 else None,
        "tolerance_mm": TOL_M * 1e3, "tolerance_joint_rad": TOL_RAD,
        "cases_with_crossing_by_constraint": dict(crossings),
        "worst_crossing_mm": {k: v * 1e3 for k, v in sorted(worst.items())},
        "max_joint_violation_rad": max((c["max_joint_violation_rad"] for c in cases), default=0.0),
        "max_q_dot_ratio": max((c["max_q_dot_ratio"] for c in cases), default=0.0),
        "non_finite_outputs": sum(c["non_finite_outputs"] for c in cases),
        "relaxed_steps": sum(c["relaxed_steps"] for c in cases),
        "safe_stops": sum(c["safe_stops"] for c in cases),
        "qp_failures": sum(c["qp_failures"] for c in cases),
        "statuses": dict(statuses),
        "cases_started_outside": sum(c["start"] == "bumped" for c in cases),
        "presets": dict(Counter(c["preset"] for c in cases)),
        # the servo models (docs/controller.md, "On a real arm"): drawn inside the stated
        # bound (the arm is its model, accepted by set_servo), refused by set_servo beyond
        # it, or an arm that is not its model (the follow check's case)
        "servo_kinds": dict(kinds),
        "cases_with_servo": len(servo) + len(refused),
        "servo_cases_within_bound": len(inside),
        "servo_within_bound_crossings": sum(1 for c in inside if c["crossings"]),
        "servo_within_bound_worst_crossing_mm": max(
            (v * 1e3 for c in inside for v in c["worst_crossing_m"].values()), default=0.0
        ),
        "servo_within_bound_saturated_cases": sum(1 for c in inside if c["servo_saturated_steps"]),
        "servo_within_bound_follow_stops": sum(1 for c in inside if c["follow_stop_step"] is not None),
        "servo_limited_cycles": sum(c.get("servo_limited", 0) for c in servo),
        "servo_refused": len(refused),
        "servo_refused_fields": dict(Counter(c["servo_refused_field"].rsplit(".", 1)[-1] for c in refused)),
        "servo_not_the_model": len(other),
        "servo_not_the_model_stopped": sum(1 for c in other if c["follow_stop_step"] is not None),
        "servo_not_the_model_crossings_before_stop": sum(1 for c in other if c["crossings"]),
        "servo_not_the_model_crossings_after_stop": sum(1 for c in other if c["crossings_after_stop"]),
        "servo_not_the_model_worst_after_stop_mm": max(
            (v * 1e3 for c in other for v in c["crossings_after_stop"].values()), default=0.0
        ),
        "cases_with_random_mesh": sum(c.get("mesh") is not None for c in cases),
        "row_budget_hits": sum(c.get("row_budget_hits", 0) for c in cases),
        "failing_seeds": [c["seed"] for c in cases if c["failed"]],
        "replay": "vfkit stress --replay SEED",
    }


def case_seeds(seed: int, n: int) -> list[int]:
    return [int(x) for x in np.random.SeedSequence(seed).generate_state(n, dtype=np.uint32)]


def servo_refused(seed: int) -> bool:
    """Whether case ``seed``'s servo model is one ``Controller.set_servo`` refuses (its case
    runs no step; ``servo.check_bound``)."""
    m = draw_servo_case(seed)["model"]
    if m is None:
        return False
    try:
        check_bound(0, m, m.bound(1e-3), 1e-3)
    except ConfigError:
        return True
    return False


def plan(seed: int, steps: int) -> tuple[list[int], list[int]]:
    """The case seeds and their steps: cases of CASE_STEPS (the last one shorter) until the
    cases that run (not refused, ``servo_refused``) make ``steps``."""
    n = math.ceil(steps / CASE_STEPS)
    while True:
        pool = case_seeds(seed, 2 * n + 8)  # a prefix of the longer draw is the shorter one
        seeds: list[int] = []
        sizes: list[int] = []
        left = steps
        for s in pool:
            if left <= 0:
                return seeds, sizes
            k = min(CASE_STEPS, left)
            seeds.append(s)
            sizes.append(k)
            if not servo_refused(s):
                left -= k
        n *= 2


def run_stress(
    *, steps: int, jobs: int, seed: int, out: str | Path, progress: Any = None, workspace: Any = None
) -> dict[str, Any]:
    """Cases of CASE_STEPS steps until ``steps`` have run (``plan``: a refused servo's case
    runs none); writes out/summary.json (and a file per failing case, with its TOML and
    segments)."""
    if steps < 1:
        raise ConfigError("--steps", steps, "at least 1")
    if jobs < 1:
        raise ConfigError("--jobs", jobs, "an integer >= 1")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seeds, sizes = plan(seed, steps)
    t0 = time.perf_counter()
    cases: list[dict[str, Any]] = []
    if jobs == 1:
        for s, k in zip(seeds, sizes):
            cases.append(run_case(s, k, workspace))
            if progress is not None:
                progress.update(cases[-1]["steps"])
    else:
        with ProcessPoolExecutor(max_workers=jobs, initializer=init_child, initargs=(os.getpid(),)) as ex:
            futs = [ex.submit(run_case, s, k, workspace) for s, k in zip(seeds, sizes)]
            for f in as_completed(futs):
                c = f.result()
                cases.append(c)
                if progress is not None:
                    progress.update(c["steps"])
    cases.sort(key=lambda c: seeds.index(c["seed"]))
    summary = summarize(cases, seed=seed, requested_steps=steps, wall_s=time.perf_counter() - t0)
    for c in cases:
        if c["failed"]:
            write_json(out / f"failing_case_{c['seed']}.json", c, indent=1)
    write_json(out / "summary.json", summary, indent=2)
    return summary
