"""`vfkit sweep` (docs/sweep.md): the spec's checks, seeds that depend only on the spec, the
same table on every engine and --jobs, a kill then --resume giving the uninterrupted table,
and the report's statistics on synthetic tables whose answers are known."""

from __future__ import annotations

import copy
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vfkit.errors import ConfigError, RunInterruptedError
from vfkit.sweep import report as rep
from vfkit.sweep.run import run_sweep
from vfkit.sweep.spec import build_plan, load_spec, parse_spec, population
from vfkit.sweep.table import METRICS, PARTS_DIR, read_parts, read_table, write_table

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "examples" / "sweeps" / "tiny.toml"


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> Path:
    """The tiny example with its trials cut at 4 s (none completes): the runs that test the
    machinery (jobs, interrupts, resume) stay short."""
    p = tmp_path_factory.mktemp("quick") / "quick.toml"
    text = TINY.read_text()
    assert "timeout_s = 20.0" in text
    p.write_text(text.replace("timeout_s = 20.0", "timeout_s = 4.0"))
    return p


def base_spec() -> dict:
    return {
        "seed": 1,
        "conditions": ["A2", "A3"],
        "trials": 1,
        "timeout_s": 4.0,
        "design": {"kind": "grid", "parameters": {"r_guide_mm": [8.0, 12.0]}},
        "operators": {"n": 2},
    }


def changed(path: str, value, *, delete: bool = False) -> dict:
    d = base_spec()
    keys = path.split("/")
    t = d
    for k in keys[:-1]:
        t = t.setdefault(k, {})
    if delete:
        del t[keys[-1]]
    else:
        t[keys[-1]] = value
    return d


# ---------------------------------------------------------------------------------------
# the spec's checks
# ---------------------------------------------------------------------------------------
BAD_SPECS = [
    (changed("trails", 2), "trails", 'did you mean "trials"'),
    (changed("design/parameters/r_guid_mm", [8.0]), "r_guid_mm", 'did you mean "r_guide_mm"'),
    (changed("design/parameters/r_guide_mm", [8.0, 25.0]), "design point 2", "less than r_max_mm"),
    (changed("design/parameters/r_guide_mm", []), "r_guide_mm", "non-empty list"),
    (changed("design/parameters/r_guide_mm", [8.0, 8]), "r_guide_mm", "each value once"),
    (changed("design/parameters/lvf", [1, 0]), "lvf", "true or false"),
    (changed("design/kind", "grd"), "kind", 'did you mean "grid"'),
    (changed("design/samples", 4), "samples", "for a grid"),
    (changed("design/kind", "random"), "samples", "integer >= 1"),
    (changed("conditions", ["A2", "A33"]), "conditions", 'did you mean "A3"'),
    (changed("conditions", ["A2", "A2"]), "conditions", "each preset once"),
    (changed("conditions", []), "conditions", "non-empty list"),
    (changed("operators/n", None, delete=True), "[operators].n", "how many simulated operators"),
    (changed("operators/drift_sigma_m", 1.5), "drift_sigma_m", 'did you mean "drift_sigma_mm"'),
    (
        changed("operators/drift_sigma_mm", {"dist": "unifrom", "low": 1, "high": 2}),
        "dist",
        'did you mean "uniform"',
    ),
    (changed("operators/drift_sigma_mm", {"dist": "uniform", "low": 2, "high": 1}), "low", "less than high"),
    (changed("operators/drift_sigma_mm", {"dist": "uniform", "low": 1}), "high", "needs ['low', 'high']"),
    (
        changed("operators/drift_sigma_mm", {"dist": "normal", "mean": 1, "sd": 0}),
        "sd",
        "standard deviation > 0",
    ),
    (
        changed("operators/drift_sigma_mm", {"dist": "normal", "mean": 1, "sd": 1, "hgh": 2}),
        "hgh",
        'did you mean "high"',
    ),
    (
        changed("operators/loop_time_s", {"dist": "lognormal", "median": 13, "sigma": 0.1, "low": 30}),
        "operators",
        "cut it all",
    ),
    (changed("trials", 0), "trials", "integer >= 1"),
    (changed("seed", -1), "seed", "integer >= 0"),
    (changed("timeout_s", -2.0), "timeout_s", "> 0 s"),
    (changed("presets", {"A3": {"r_max_mmm": 25.0}}), "r_max_mmm", 'did you mean "r_max_mm"'),
]


@pytest.mark.parametrize(
    "data,field,allowed", BAD_SPECS, ids=[f"{i}-{b[1]}" for i, b in enumerate(BAD_SPECS)]
)
def test_bad_spec_is_refused_naming_the_field(data, field, allowed):
    with pytest.raises(ConfigError) as e:
        parse_spec(data, source="my_sweep.toml")
    assert "my_sweep.toml" in e.value.field
    assert field in str(e.value)
    assert allowed in str(e.value)


def test_operator_draws_outside_what_a_profile_allows_name_the_distribution():
    d = changed("operators/depth_perception", {"dist": "normal", "mean": 0.5, "sd": 0.5})
    d["operators"]["n"] = 30
    with pytest.raises(ConfigError) as e:
        parse_spec(d, source="s.toml")
    assert "[operators].depth_perception" in e.value.field
    assert "low/high" in e.value.allowed
    d["operators"]["depth_perception"].update(low=0.1, high=1.0)
    parse_spec(d, source="s.toml")  # bounded: accepted


def test_operator_model_is_checked(tmp_path):
    from vfkit.sweep.spec import operator_models

    models = operator_models()
    with pytest.raises(ConfigError) as e:
        parse_spec(changed("operator_model", "reactve"), source="s.toml")
    assert "operator_model" in e.value.field
    if models is not None:
        assert 'did you mean "reactive"' in str(e.value)
        spec = parse_spec(changed("operator_model", models[-1]), source="s.toml")
        assert {p.model for p in population(spec)} == {models[-1]}


def test_a_bad_toml_file_is_named(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("seed = = 1\n")
    with pytest.raises(ConfigError) as e:
        load_spec(p)
    assert str(p) in str(e.value) and "valid TOML" in str(e.value)
    with pytest.raises(ConfigError, match="readable"):
        load_spec(tmp_path / "missing.toml")


def test_workspace_parameters_build_each_points_workspace():
    d = base_spec()
    d["design"]["parameters"] = {"workspace": {"base_distance_mm": [400.0, 440.0]}}
    spec = parse_spec(d, source="s.toml")
    points, plan = build_plan(spec)
    assert [p["values"] for p in points] == [
        {"workspace.base_distance_mm": 400.0},
        {"workspace.base_distance_mm": 440.0},
    ]
    ws0 = next(p.task.workspace for p in plan if p.key[0] == 0)
    ws1 = next(p.task.workspace for p in plan if p.key[0] == 1)
    assert not np.allclose(ws0.q0, ws1.q0)  # the bases moved: another start configuration
    assert plan[0].base["workspace.base_distance_mm"] == 400.0
    d["design"]["parameters"] = {"workspace": {"base_distanse_mm": [400.0]}}
    with pytest.raises(ConfigError) as e:
        build_plan(parse_spec(d, source="s.toml"))
    assert "s.toml: design point 1" in str(e.value) and 'did you mean "base_distance_mm"' in str(e.value)


def test_default_population_covers_what_naive_profiles_draws():
    """The default operator distributions are naive_profiles' ranges (kept in step by this test)."""
    from dataclasses import fields

    from vfkit.sim.operators import naive_profiles
    from vfkit.sweep.spec import DEFAULT_OPERATOR_DISTS, OPERATOR_PARAMETERS

    naive = naive_profiles(300, seed=5)
    for name, d in DEFAULT_OPERATOR_DISTS.items():
        fname, scale = OPERATOR_PARAMETERS[name]
        x = np.array([getattr(p, fname) for p in naive]) / scale
        if d.kind == "uniform":
            assert d.arg("low") <= x.min() and x.max() <= d.arg("high"), name
            assert x.min() < d.arg("low") + 0.1 * (d.arg("high") - d.arg("low")), name
        else:
            assert abs(x.std() - d.arg("sd")) < 0.15 * d.arg("sd"), name
    drawn = {OPERATOR_PARAMETERS[n][0] for n in DEFAULT_OPERATOR_DISTS}
    varied = {
        f.name for f in fields(naive[0]) if f.name != "name" and len({getattr(p, f.name) for p in naive}) > 1
    }
    assert varied <= drawn


# ---------------------------------------------------------------------------------------
# seeds
# ---------------------------------------------------------------------------------------
def _seeds(spec_dict: dict) -> dict:
    spec = parse_spec(spec_dict, source="s.toml")
    _, plan = build_plan(spec)
    return {
        (p.base["r_guide_mm"], p.base["operator"], p.base["condition"], p.base["trial"]): p.base["seed"]
        for p in plan
    }


def test_trial_seeds_depend_on_the_point_operator_condition_and_trial_not_the_order():
    a = base_spec()
    b = copy.deepcopy(a)
    b["design"]["parameters"]["r_guide_mm"] = [12.0, 10, 8.0]  # other order, an extra point, an int
    b["conditions"] = ["A3", "A2"]
    b["operators"]["n"] = 3
    sa, sb = _seeds(a), _seeds(b)
    assert len(sb) == 3 * 3 * 2
    for k, v in sa.items():
        assert sb[k] == v
    assert len(set(sa.values())) == len(sa)  # every trial its own stream
    a["common_random_numbers"] = True
    sc = _seeds(a)
    assert sc[(8.0, 0, "A3", 1)] == sc[(12.0, 0, "A3", 1)]
    assert sc[(8.0, 0, "A3", 1)] != sc[(8.0, 0, "A2", 1)]


def test_operators_keep_their_draws_when_more_are_added():
    a = parse_spec(base_spec(), source="s.toml")
    d = base_spec()
    d["operators"]["n"] = 5
    d["operators"]["drift_sigma_mm"] = {"dist": "uniform", "low": 1.0, "high": 1.1}
    b = parse_spec(d, source="s.toml")
    pa, pb = population(a), population(b)
    for x, y in zip(pa, pb):
        assert x.loop_time_s == y.loop_time_s and x.hand_stiffness_n_per_m == y.hand_stiffness_n_per_m
        assert x.drift_sigma_m != y.drift_sigma_m
        assert 1.0e-3 <= y.drift_sigma_m <= 1.1e-3


def test_random_design_is_seeded():
    d = base_spec()
    d["design"] = {
        "kind": "random",
        "samples": 5,
        "parameters": {
            "r_guide_mm": {"dist": "uniform", "low": 6.0, "high": 14.0},
            "gamma": {"dist": "loguniform", "low": 0.001, "high": 0.1},
            "damping_reading": {"dist": "choice", "values": ["tracking", "literal"]},
        },
    }
    from vfkit.sweep.spec import design_values

    v1 = design_values(parse_spec(d, source="s.toml"))
    v2 = design_values(parse_spec(copy.deepcopy(d), source="s.toml"))
    assert v1 == v2 and len({p["r_guide_mm"] for p in v1}) == 5
    assert all(6 <= p["r_guide_mm"] <= 14 and 0.001 <= p["gamma"] <= 0.1 for p in v1)
    d["seed"] = 2
    assert design_values(parse_spec(d, source="s.toml")) != v1


# ---------------------------------------------------------------------------------------
# runs: engines, jobs, kill and resume
# ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def reference(tmp_path_factory, quick):
    """The quick sweep, uninterrupted, one process, with its report."""
    out = tmp_path_factory.mktemp("sweep_ref")
    r = run_sweep(quick, out, jobs=1)
    return out, r


@pytest.fixture(scope="module")
def tiny_example(tmp_path_factory):
    """examples/sweeps/tiny.toml as a user first runs it."""
    out = tmp_path_factory.mktemp("sweep_tiny")
    r = run_sweep(TINY, out, jobs=2)
    return out, r


def _same_table(a: Path, b: Path) -> None:
    assert (a / "trials.parquet").read_bytes() == (b / "trials.parquet").read_bytes()
    assert (a / "trials.csv").read_bytes() == (b / "trials.csv").read_bytes()


def test_quick_sweep_table_has_a_row_per_trial_with_every_column(reference):
    out, r = reference
    t = read_table(out)
    assert r["trials"] == r["ran"] == 8 and r["failed"] == 0
    assert len(t["seed"]) == 8
    for col in (
        "point",
        "point_id",
        "r_guide_mm",
        "operator",
        "operator.drift_sigma_mm",
        "operator.loop_time_s",
        "condition",
        "trial",
        "seed",
    ) + tuple(k for k, _ in METRICS):
        assert col in t, col
    assert sorted(set(t["r_guide_mm"])) == [8.0, 12.0]
    assert all(1.0 <= x <= 1.5 for x in t["operator.drift_sigma_mm"])
    keys = list(zip(t["point"], t["operator"], [["A2", "A3"].index(c) for c in t["condition"]], t["trial"]))
    assert keys == sorted(keys)
    assert all(np.isfinite(t["mean_error_mm"])) and not any(t["completed"])  # 4 s: no one finishes two loops
    assert all(s == 4000 for s in t["steps"])


def test_jobs_do_not_change_the_table(reference, quick, tmp_path):
    run_sweep(quick, tmp_path, jobs=2, report=False)
    _same_table(reference[0], tmp_path)


class StopAfter:
    """A progress bar that presses Ctrl-C after k new trials."""

    def __init__(self, k: int) -> None:
        self.k = k
        self.n = 0
        self.started = None

    def start(self, *, total: int, done: int) -> None:
        self.started = (total, done)

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.n >= self.k:
            raise KeyboardInterrupt


def test_interrupt_then_resume_gives_the_uninterrupted_table(reference, quick, tmp_path, capsys):
    bar = StopAfter(3)
    with pytest.raises(RunInterruptedError) as e:
        run_sweep(quick, tmp_path, jobs=2, progress=bar, report=False)
    assert e.value.kept >= 3 and e.value.total == 8
    assert sum(len(v) for v in read_parts(tmp_path).values()) == e.value.kept
    assert not (tmp_path / "trials.parquet").exists()
    bar2 = StopAfter(100)
    r = run_sweep(quick, tmp_path, jobs=1, resume=True, progress=bar2, report=False)
    assert bar2.started == (8, e.value.kept) and r["resumed"] == e.value.kept and r["ran"] == 8 - e.value.kept
    assert f"kept {e.value.kept}, running {8 - e.value.kept}" in capsys.readouterr().err
    _same_table(reference[0], tmp_path)
    r = run_sweep(quick, tmp_path, jobs=1, resume=True, report=False)  # nothing left: the same table again
    assert r["ran"] == 0
    _same_table(reference[0], tmp_path)


def test_sigkill_then_resume_gives_the_uninterrupted_table(reference, quick, tmp_path):
    """A process killed with SIGKILL in the middle of the sweep (and a part line cut short)."""
    code = (
        "import sys; from vfkit.sweep.run import run_sweep; "
        f"run_sweep({str(quick)!r}, {str(tmp_path)!r}, jobs=1, report=False)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "MUJOCO_GL": "egl"})
    try:
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline:
            if sum(len(v) for v in read_parts(tmp_path).values()) >= 2:
                break
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    saved = sum(len(v) for v in read_parts(tmp_path).values())
    assert 2 <= saved < 8
    part = next((tmp_path / PARTS_DIR).glob("part-*.jsonl"))
    with open(part, "a") as f:
        f.write('{"key":[1,1,1,1],"fp":"x","metr')  # a write cut short by a kill
    r = run_sweep(quick, tmp_path, jobs=2, resume=True, report=False)
    assert r["resumed"] == saved
    _same_table(reference[0], tmp_path)


def test_ray_engine_gives_the_same_table(reference, quick, tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")
    run_sweep(quick, tmp_path, engine="ray", jobs=2, report=False)
    _same_table(reference[0], tmp_path)


def test_missing_ray_says_how_to_install_it(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ConfigError, match=r"pip install 'vfkit\[ray\]'"):
        run_sweep(TINY, tmp_path, engine="ray")
    with pytest.raises(ConfigError, match="--engine"):
        run_sweep(TINY, tmp_path, engine="dask")
    with pytest.raises(ConfigError, match="--address"):
        run_sweep(TINY, tmp_path, address="auto")


def test_a_trial_that_raises_is_recorded_and_the_sweep_goes_on(monkeypatch):
    from vfkit.sweep import engines

    spec = parse_spec(base_spec(), source="s.toml")
    _, plan = build_plan(spec)

    def fake(task):
        if task.condition == "A2":
            raise RuntimeError("boom")
        return {"mean_error_mm": 1.5, "completed": True, "steps": 3}

    monkeypatch.setattr(engines, "run_task", fake)
    got = {}
    engines.run_local([(p.key, p.task) for p in plan], jobs=1, on_result=lambda k, m: got.__setitem__(k, m))
    assert len(got) == len(plan)
    a2 = [m for k, m in got.items() if k[2] == 0]
    assert all(m["error"] == "RuntimeError: boom" and math.isnan(m["mean_error_mm"]) for m in a2)
    assert all(m["error"] == "" and m["mean_error_mm"] == 1.5 for k, m in got.items() if k[2] == 1)


def test_report_of_the_tiny_sweep(tiny_example):
    """The first sweep a user runs completes its trials and fills its figures; its report
    names its spec file."""
    out, r = tiny_example
    t = read_table(out)
    assert r["trials"] == r["ran"] == 8 and r["failed"] == 0
    assert all(t["completed"]) and all(np.isfinite(t["completion_time_s"]))
    text = (out / "report.md").read_text()
    for s in ("## Findings", "Pareto front", "Sobol", "Power", "r_guide_mm", f"Spec: `{TINY}`"):
        assert s in text, s
    assert "no value" not in text and "n/a" not in text.split("## Power")[0]
    s = json.loads((out / "summary.json").read_text())
    for c in ("A2", "A3"):
        for m in ("mean_error_mm", "completion_time_s"):
            assert all(np.isfinite(s["points"][c][m]["mean"])), (c, m)
    for fig in ("effect_r_guide_mm.png", "pareto.png", "sensitivity.png", "power.png"):
        assert (out / fig).stat().st_size > 10_000, fig
    json.loads(
        (out / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in summary.json")
    )
    sec = rep.report_section(out)
    assert sec.startswith("## Beyond the paper") and f"]({out.name}/pareto.png)" in sec


def test_cli_help_says_every_default(capsys):
    from vfkit.cli import main

    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    h = " ".join(capsys.readouterr().out.split())
    for opt in ("--engine", "--address", "--jobs", "--resume", "--report-only"):
        assert opt in h
    assert h.count("default") >= 5


def test_cli_refuses_a_bad_spec_with_exit_2(tmp_path, capsys):
    from vfkit.cli import main

    p = tmp_path / "s.toml"
    p.write_text('conditions = ["A3"]\n[operators]\nn = 2\n[design.parameters]\ngama = [0.01]\n')
    assert main(["sweep", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and 'did you mean "gamma"' in err


def test_small_spec_is_a_valid_spec():
    from vfkit.sweep import small_spec

    spec = load_spec(small_spec())
    assert set(spec.conditions) == {"A2", "A3"} and spec.n_trials <= 250


# ---------------------------------------------------------------------------------------
# the report's statistics on synthetic data
# ---------------------------------------------------------------------------------------
def test_bootstrap_interval_covers_the_true_mean():
    rng = np.random.default_rng(3)
    hits = 0
    for i in range(100):
        M = rng.normal(3.0, 1.0, size=(40, 1))
        _, lo, hi = rep.bootstrap_mean_ci(M, n_boot=400, seed=i)
        hits += lo[0] <= 3.0 <= hi[0]
    assert 85 <= hits <= 100


def test_bootstrap_resamples_operators_not_trials():
    """Trials of one operator are not independent: an operator effect must widen the interval."""
    rng = np.random.default_rng(4)
    ops = np.repeat(np.arange(10), 20)
    vals = rng.normal(size=10)[ops] * 2.0 + rng.normal(size=200) * 0.1
    _, M = rep.operator_means(ops, [0] * 200, vals)
    _, lo, hi = rep.bootstrap_mean_ci(M)
    assert hi[0] - lo[0] > 1.0  # a trials bootstrap would give about 4 x 0.1 x 2 / sqrt(200) = 0.55


def test_sobol_indices_of_an_additive_function():
    a = np.array([0.0, 1.0, 2.0])  # Var 2/3
    b = np.array([0.0, 0.0, 1.0, 1.0])  # Var 1/4
    Y = (a[:, None] + b[None, :]).ravel()
    S, ST = rep.sobol_from_grid(Y, (3, 4))
    np.testing.assert_allclose(S, [(2 / 3) / (2 / 3 + 1 / 4), (1 / 4) / (2 / 3 + 1 / 4)])
    np.testing.assert_allclose(ST, S)
    inter = (a[:, None] * b[None, :]).ravel()  # an interaction: ST > S1, sum S1 < 1
    S2, ST2 = rep.sobol_from_grid(inter, (3, 4))
    assert S2.sum() < 1 and np.all(ST2 > S2)
    rng = np.random.default_rng(5)
    M = Y[None, :] + rng.normal(0, 0.05, size=(30, 12))
    r = rep.sobol_grid(M, (3, 4), n_boot=300)
    for i in range(2):
        assert r["S1_low"][i] <= S[i] + 0.02 and S[i] - 0.02 <= r["S1_high"][i]
    assert r["noise_ratio"] < 0.01


def test_points_anova_separates_point_effects_from_operator_noise():
    """The same operators at every point: a large operator-to-operator spread must not look
    like a difference between points, a small real one must."""
    rng = np.random.default_rng(9)
    M = rng.normal(0, 2.0, size=(40, 1)) + rng.normal(0, 0.3, size=(40, 9))
    null = rep.points_anova(M)
    assert null["p"] > 0.05 and null["noise_ratio"] > 0.3
    eff = rep.points_anova(M + np.linspace(0, 0.4, 9)[None, :])
    assert eff["p"] < 1e-6 and eff["noise_ratio"] == pytest.approx(1 / eff["F"])


def test_src_of_a_linear_function():
    rng = np.random.default_rng(6)
    X = rng.uniform(size=(40, 2))
    y = 2.0 * X[:, 0] + 0.5 * X[:, 1]
    c, r2 = rep.src_from_points(X, y)
    assert r2[0] == pytest.approx(1.0)
    assert c[0][0] / c[0][1] == pytest.approx(4.0 * X[:, 0].std() / X[:, 1].std(), rel=1e-6)
    r = rep.src_indices(y[None, :] + rng.normal(0, 0.01, size=(20, 40)), X, n_boot=200)
    assert r["SRC_low"][0] > r["SRC_high"][1]


def test_power_grows_with_the_number_of_operators():
    rng = np.random.default_rng(7)
    a = rng.normal(0.0, 1.0, 40)
    b = a - 0.6 + rng.normal(0, 0.5, 40)  # b lower by 0.6 on average
    curve = rep.power_curve(a, b, reps=400)
    ns = sorted(curve)
    p = [curve[n] for n in ns]
    assert all(y >= x - 0.05 for x, y in zip(p, p[1:]))
    assert p[0] < 0.5 and p[-1] > 0.99
    n80 = rep.n_for_power(curve)
    assert n80 is not None and curve[n80] >= 0.8 and all(curve[n] < 0.8 for n in ns if n < n80)
    e = rng.normal(0, 0.5, 20)
    null = rep.power_curve(a, a + np.concatenate([e, -e]), reps=400, ns=(30, 60))  # no effect
    assert null[30] < 0.15 and null[60] < 0.15


def test_pareto_front():
    m = rep.pareto_mask([1, 2, 3, 2, np.nan], [3, 2, 1, 3, 0])
    assert m.tolist() == [True, True, True, False, False]


def _synthetic_sweep(out: Path, *, n_ops: int = 30, effect: float = 0.4) -> None:
    """A sweep directory whose table is made up: error = 1 + 0.1 r_guide (+ effect in A2),
    time = 15 + 20 gamma, operator effects; the report must find exactly that."""
    rng = np.random.default_rng(8)
    rs, gs = [8.0, 10.0, 12.0], [0.003, 0.01, 0.03]
    points = [
        {"point": i, "point_id": f"{i:032x}", "values": {"r_guide_mm": r, "gamma": g}}
        for i, (r, g) in enumerate((r, g) for r in rs for g in gs)
    ]
    op_err = rng.normal(0, 0.2, n_ops)
    rows = []
    for pt in points:
        for o in range(n_ops):
            for c in ("A2", "A3"):
                r, g = pt["values"]["r_guide_mm"], pt["values"]["gamma"]
                row = {
                    "point": pt["point"],
                    "point_id": pt["point_id"],
                    "r_guide_mm": r,
                    "gamma": g,
                    "operator": o,
                    "condition": c,
                    "trial": 1,
                }
                row.update(
                    {
                        k: (math.nan if t == "float" else 0 if t == "int" else "" if t == "str" else True)
                        for k, t in METRICS
                    }
                )
                row["mean_error_mm"] = (
                    1 + 0.1 * r + (effect if c == "A2" else 0) + op_err[o] + rng.normal(0, 0.05)
                )
                row["completion_time_s"] = 15 + 20 * g + rng.normal(0, 0.05)
                row["peak_force_n"] = 0.4 + rng.normal(0, 0.01)
                row["min_shaft_distance_mm"] = 5 + rng.normal(0, 0.1)
                rows.append(row)
    names = list(rows[0])
    types = {
        n: (
            "float"
            if isinstance(rows[0][n], float)
            else "int"
            if isinstance(rows[0][n], int) and not isinstance(rows[0][n], bool)
            else "bool"
            if isinstance(rows[0][n], bool)
            else "str"
        )
        for n in names
    }
    types.update(dict(METRICS))
    write_table(out, names, types, rows)
    spec = {
        "name": "synthetic",
        "source": "synthetic",
        "seed": 0,
        "conditions": ["A2", "A3"],
        "trials": 1,
        "timeout_s": None,
        "design": {"kind": "grid", "points": 9, "parameters": {}},
        "operators": {"n": n_ops},
        "total_trials": len(rows),
        "parameters": [
            {"name": "r_guide_mm", "kind": "preset", "numeric": True, "values": rs, "dist": None},
            {"name": "gamma", "kind": "preset", "numeric": True, "values": gs, "dist": None},
        ],
        "points": points,
        "primary_condition": "A3",
        "nominal_point": 4,
    }
    (out / "sweep.json").write_text(json.dumps(spec))


def test_report_on_a_synthetic_table_finds_what_was_put_in(tmp_path):
    _synthetic_sweep(tmp_path)
    s = rep.render_report(tmp_path)
    sens = s["sensitivity"]["conditions"]["A3"]
    assert sens["mean_error_mm"]["S1"][0] > 0.95 and sens["completion_time_s"]["S1"][1] > 0.95
    eff = s["effects"]["r_guide_mm"]["metrics"]["mean_error_mm"]["A3"]
    np.testing.assert_allclose(np.diff(eff["mean"]), [0.2, 0.2], atol=0.03)
    row = s["power"]["points"][4]["error"]
    assert row["diff_low"] <= -0.4 <= row["diff_high"] and row["n80"] is not None and row["n80"] <= 10
    pooled = s["power"]["pooled"]["error"]
    assert pooled["diff_low"] <= -0.4 <= pooled["diff_high"] and pooled["p_all"] < 1e-6
    assert s["sensitivity"]["conditions"]["A3"]["mean_error_mm"]["anova_p"] < 1e-6
    front = s["pareto"]["A3"]  # r_guide 8, gamma 0.003 is lowest on both; ties in time by noise only
    assert 0 in front and all(i % 3 == 0 for i in front)
    text = (tmp_path / "report.md").read_text()
    assert "gamma matters most" in text and "r_guide_mm matters most" in text
    for fig in ("grid.png", "pareto.png", "sensitivity.png", "power.png", "effect_gamma.png"):
        assert (tmp_path / fig).is_file()


@pytest.mark.parametrize("path", sorted((ROOT / "examples" / "sweeps").glob("*.toml")), ids=lambda p: p.name)
def test_example_specs_are_valid(path):
    spec = load_spec(path)
    assert spec.n_trials >= 1 and spec.name == path.stem
    if path.stem == "rguide_gamma":
        assert spec.n_points == 9 and spec.n_operators == 50 and spec.n_trials == 900
