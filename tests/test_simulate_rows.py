"""`vfkit simulate` reports every constraint row's worst distance and margin by label, the
rows a TOML file adds included, and the relaxed steps; the running
extremes of vfkit.sim.rowstats equal the worst of every step's ControlResult.diagnostics()."""

import csv
import json
import math

import numpy as np
import pytest

from vfkit.constraints import LineLine, PointPoint, VFIConstraint, Zone
from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller
from vfkit.sim.commands import simulate
from vfkit.sim.rowstats import RowExtremes


def _master_csv(path, seconds=1.0):
    """Master 2 draws part of a 10 mm circle (examples/replay_master_csv.py)."""
    cols = ["t"] + [f"m{i}_{k}" for i in (1, 2) for k in ("x", "y", "z", "qw", "qx", "qy", "qz")]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k in range(int(seconds * 1000) + 1):
            t = k * 1e-3
            a = 2 * math.pi * t / 4.0
            m2 = (0.10 + 0.01 * (math.cos(a) - 1.0), 0.01 * math.sin(a), 0.0)
            w.writerow([f"{t:.3f}", -0.10, 0.0, 0.0, 1, 0, 0, 0, *m2, 1, 0, 0, 0])
    return path


def test_simulate_reports_a_toml_keep_out_sphere_and_the_relaxed_steps(tmp_path, workspace):
    p = workspace.suture_site
    cfg = tmp_path / "ball.toml"
    cfg.write_text(
        "[BALL]\nbase = \"A3\"\n\n[[BALL.constraints]]\ntype = \"point_point\"\narm = 2\n"
        f"point = [{float(p[0])!r}, {float(p[1])!r}, {float(p[2])!r}]\nradius_mm = 2.0\nzone = \"restricted\"\nname = \"ball\"\n"
    )
    out = tmp_path / "out"
    m = simulate(preset_name="BALL", master_csv=_master_csv(tmp_path / "m.csv"), out=out, config_path=cfg)
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk["rows"] == m["rows"]
    assert on_disk["relaxed_steps"] == m["relaxed_steps"] == json.loads((out / "trial.json").read_text())["relaxed_steps"]
    assert isinstance(m["relaxed_rows"], dict)
    labels = json.loads((out / "trial.json").read_text())["constraint_labels"]
    # every row with a distance is reported, the user's included; the rate rows are named
    assert set(m["rows"]) | set(m["rows_without_distance"]) == set(labels)
    assert "ball" in m["rows"] and "shaft_shaft" in m["rows"]
    assert all(lab.startswith("entry_speed") for lab in m["rows_without_distance"])
    ball = m["rows"]["ball"]
    log = np.load(out / "trial.npz")
    d = np.sqrt(((log["tip2"] - p) ** 2).sum(axis=1)) * 1e3  # the logged tooltip to the point
    assert ball["bound_mm"] == 2.0
    assert ball["worst_distance_mm"] == pytest.approx(d.min(), abs=1e-5)
    assert ball["min_margin_mm"] == pytest.approx(d.min() - 2.0, abs=1e-5)
    # the built-in shaft-shaft row agrees with the metric computed from the log
    assert m["rows"]["shaft_shaft"]["worst_distance_mm"] == pytest.approx(m["min_shaft_distance_mm"], abs=1e-5)


class _PythonKeepIn(VFIConstraint):
    """A row without a kernel form (evaluated in Python every step)."""

    def __init__(self, *, arm, center, radius_m):
        super().__init__(name=f"py_keep_in.R{arm + 1}", zone=Zone.SAFE, eta=10.0, bound_m=radius_m)
        self.arm = arm
        self.center = tuple(float(x) for x in center)

    def coefficients(self, states, t):
        tx, ty, tz = states[self.arm].geom.t
        e = (tx - self.center[0], ty - self.center[1], tz - self.center[2])
        return e[0] ** 2 + e[1] ** 2 + e[2] ** 2, ((self.arm, (2 * e[0], 2 * e[1], 2 * e[2], 0, 0, 0, 0, 0, 0)),), 0.0


class _Breathing(PointPoint):
    """A keep-out sphere whose radius moves (a moving boundary: not from the running extremes)."""

    def boundary(self, t):
        return self.bound_m * (1.0 + 0.5 * math.sin(3.0 * t)), 1.5 * self.bound_m * math.cos(3.0 * t)


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_running_extremes_equal_the_worst_of_every_steps_diagnostics(workspace, backend):
    s2 = workspace.robots[1].state(workspace.q0[6:])
    extra = [
        PointPoint(arm=1, point=s2.t + [0.004, 0.0, 0.0], radius_m=0.003, zone="restricted", name="ball"),
        PointPoint(arm=1, point=s2.t, radius_m=0.008, zone="safe", velocity_m_s=[0.0005, 0.0, 0.0], name="keep_in"),
        LineLine(arm=0, other_arm=1, radius_m=0.002, zone="restricted"),
        _PythonKeepIn(arm=1, center=s2.t, radius_m=0.03),
        _Breathing(arm=1, point=s2.t + [0.0, 0.005, 0.0], radius_m=0.002, zone="restricted", name="breathing"),
    ]
    ctrl = make_controller(get_preset("A3"), workspace, backend=backend, extra_constraints=extra)
    rows = RowExtremes(ctrl.labels)
    rng = np.random.default_rng(3)
    q = workspace.q0.copy()
    worst: dict[str, tuple[float, float, float]] = {}
    goal = [s.t.copy() for s in ctrl.states(q)]
    for k in range(300):
        t = k * 1e-3
        states = ctrl.states(q)
        goal = [g + rng.normal(scale=2e-4, size=3) for g in goal]
        res = ctrl.step(q, t, [Pose(goal[i], states[i].r) for i in range(2)])
        rows.update(res)
        for label, d in res.diagnostics().items():
            if math.isnan(d.slack_m):
                continue
            if label not in worst or d.slack_m < worst[label][1]:
                worst[label] = (d.distance_m, d.slack_m, d.bound_m)
        q = q + 1e-3 * res.q_dot
    got = rows.worst()
    assert list(got) == list(ctrl.labels)
    assert {lab for lab in ctrl.labels if lab not in worst} == set(rows.without_distance())
    for label, (d, s, b) in worst.items():
        assert got[label] == pytest.approx((d, s, b), abs=1e-12), label
    table = rows.as_dict()
    assert table["ball"]["min_margin_mm"] == round(worst["ball"][1] * 1e3, 6)
    assert set(table) == set(worst)
