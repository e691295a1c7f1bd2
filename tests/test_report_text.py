"""The report reads true: sections numbered once each, every section
says which simulated operators it uses, the sweep is set beside the study with the reasons
its numbers differ, sensitivity wording follows the ANOVA, the noise ratio is not called a
share, the sweep report names its spec."""

import json
import re

import numpy as np

from vfkit.experiments import report as rep
from vfkit.experiments.report_data import ReportParts, SweepFacts
from vfkit.experiments.study import summarize
from vfkit.sweep import report as srep


def _rows(conds, operators, trials, seed=0, shift=None):
    rng = np.random.default_rng(seed)
    rows = []
    for o in operators:
        for c in conds:
            for t in range(1, trials + 1):
                rows.append({
                    "operator": o, "condition": c, "trial": t,
                    "completion_time_s": float(rng.uniform(12, 16)),
                    "mean_error_mm": float(rng.uniform(1.0, 2.0) + (shift or {}).get(c, 0.0)),
                    "shaft_collisions": 0, "anatomy_collisions": 0, "completed": True,
                    "shaft_collision_time_s": 0.0, "min_shaft_distance_mm": 3.6, "max_rcm_distance_mm": 2.49,
                    "mean_force_n": 0.1, "peak_force_n": 0.5, "qp_failures": 0,
                })
    return rows


def _inputs():
    users = [f"naive{i}" for i in range(1, 7)]
    srows = _rows(("A1", "A2", "A3"), users, 5, shift={"A3": -0.3})
    st = summarize(srows, ("A1", "A2", "A3"))
    st["design"] = {
        "operators": 6, "trials": 5, "seed": 0, "operator_model": "paced", "conditions": ["A1", "A2", "A3"],
        "presets": {"A1": {"source": "built in", "description": ""}, "A2": {"source": "built in", "description": ""},
                    "A3": {"source": "my.toml", "description": ""}},
    }
    erows = _rows(("B1", "B2"), ["expert", "intermediate"], 5, seed=1)
    ex = summarize(erows, ("B1", "B2"))
    ex["profiles"] = {
        p: {**summarize([r for r in erows if r["operator"] == p], ("B1", "B2"))} for p in ("expert", "intermediate")
    }
    ex["design"] = {"profiles": ["expert", "intermediate"], "trials": 5, "seed": 0}
    cs = st["conditions"]["A3"]
    ab = {"conditions": {"A3_literal": cs, "A3_no_force_guidance": cs}, "a2_trial1_error_mm": 1.5}
    one = {"eta_d": 30.0, "initial_distance_mm": 30.0, "max_abs_distance_mm_after_10s": 0.01,
           "analytic_kapoor_lag_mm": 0.21}
    wv = {k: one for k in ("vfi", "kapoor", "vfi_eta_d_1", "kapoor_eta_d_1")}
    timings = {"total_s": 100.0, "jobs": 2, "why_vfi_s": 1.0, "study_s": 50.0, "experiment_s": 20.0,
               "ablations_s": 10.0, "study_reactive_s": 10.0, "sweep_s": 9.0}
    a3_t1 = {r["operator"]: r for r in srows if r["condition"] == "A3" and r["trial"] == 1}
    sweep = SweepFacts(
        name="small", n_operators=16, trials=1, points=6, common_random_numbers=True,
        operator_model="paced", custom_operators=[], nominal=2,
        error={"A2": (1.9, 1.7, 2.1), "A3": (1.76, 1.6, 1.9)},
        pair={"diff": -0.14, "diff_low": -0.4, "diff_high": 0.1, "p_all": 0.32, "operators": 16, "n80": 60},
        population={"|radius bias|": 0.71, "drift sigma": 1.6},
        corr={"|radius bias|": 0.8, "drift sigma": 0.05}, corr_condition="A3",
    )
    return ReportParts(why_vfi=wv, study=st, experiment=ex, ablations=ab, timings=timings, a3_trial1=a3_t1,
                       reactive=st, sweep_md="### Beyond the paper: a parameter sweep (small)\n\nA grid design.\n\n"
                       "- a finding\n", sweep=sweep, study_rows=srows)


def test_sections_are_numbered_once_each_and_name_their_operators():
    text = rep.render(_inputs())
    nums = re.findall(r"^## (\d+)\. ", text, flags=re.M)
    assert nums == [str(i) for i in range(1, len(nums) + 1)] and len(nums) == 6, nums
    # every section with simulated people says which
    for head in ("## 2.", "## 3.", "## 4.", "### The study with operators who react", "### Beyond the paper"):
        body = text.split(head, 1)[1].split("\n## ", 1)[0]
        assert "Operators:" in body, head
    assert "6 simulated naive users (`naive_profiles(6, seed=0)`" in text
    sweep_part = text.split("### Beyond the paper: a parameter sweep", 1)[1]
    assert sweep_part.index("Operators: 16 simulated operators") < sweep_part.index("- a finding")
    assert "A3 from `my.toml`, the others built in" in text  # the conditions and where they came from


def test_the_sweep_is_reconciled_with_the_study():
    inp = _inputs()
    text = rep.render(inp)
    para = text.split("**The sweep beside section 2.**", 1)[1].split("\n", 1)[0]
    a3 = inp.study["conditions"]["A3"]["mean_error_mm"]
    assert "1.76 mm [1.60, 1.90]" in para and f"{a3:.2f} mm in section 2" in para
    assert "other individuals" in para and "goes with |radius bias| (r = +0.80), not with drift sigma" in para
    pop = rep.study_population(inp.study["design"])["|radius bias|"]
    assert f"|radius bias| {pop:.2f} mm (section 2) vs 0.71 mm (sweep)" in para
    assert f"p = {inp.study['wilcoxon']['A2-A3']['error_p']:.3g} pairs its 30 (user, trial)" in para
    assert "with one value per user" in para and "over 6 users" in para
    assert "The sweep's p = 0.32 tests 16 operators" in para and "n = 60 operators" in para


def test_sensitivity_wording_follows_the_anova():
    noise = {"anova_p": 0.954, "noise_ratio": 4.6}
    real = {"anova_p": 0.001, "noise_ratio": 0.05}
    t = srep.sensitivity_finding("A3", "mean guide error", "r_guide_mm", "S1", "0.99 [0.2, 1.0]", noise,
                                 grid=True, only=False)
    assert "matters most" not in t and "do not differ beyond the operators' noise" in t and "4.60" in t
    t = srep.sensitivity_finding("A3", "mean guide error", "r_guide_mm", "S1", "0.99", real, grid=True, only=False)
    assert "r_guide_mm matters most" in t and "ANOVA p = 0.001" in t
    assert srep.anova_says_noise({"anova_p": float("nan")})


def _noise_sweep(out, effect=0.0):
    """A 2 x 2 grid, 12 operators, A3; the error is operator level + noise (+ ``effect`` x r_guide)."""
    rng = np.random.default_rng(4)
    rows = []
    points = [{"point": i, "point_id": f"p{i}", "values": {"r_guide_mm": r, "gamma": g}}
              for i, (r, g) in enumerate([(8.0, 0.003), (8.0, 0.01), (12.0, 0.003), (12.0, 0.01)])]
    level = rng.normal(0, 0.5, 12)
    from vfkit.sweep.table import METRICS, write_table

    for pt in points:
        for o in range(12):
            for c in ("A3",):  # one condition: no power analysis (the slow part), not needed here
                row = {
                    "point": pt["point"], "point_id": pt["point_id"], "r_guide_mm": pt["values"]["r_guide_mm"],
                    "gamma": pt["values"]["gamma"], "operator": o, "condition": c, "trial": 1,
                }
                row.update({k: (float("nan") if t == "float" else 0 if t == "int" else "" if t == "str" else True)
                            for k, t in METRICS})
                row["mean_error_mm"] = 1.5 + level[o] + rng.normal(0, 0.1) + effect * pt["values"]["r_guide_mm"]
                row["completion_time_s"] = 14 + rng.normal(0, 1)
                row["peak_force_n"] = 0.5 + rng.normal(0, 0.05)
                row["min_shaft_distance_mm"] = 3.6 + rng.normal(0, 0.05)
                rows.append(row)
    names = list(rows[0])
    types = {n: ("bool" if isinstance(v, bool) else "int" if isinstance(v, int) else "float"
                 if isinstance(v, float) else "str") for n, v in rows[0].items()}
    write_table(out, names, types, rows)
    spec = {
        "name": "noise", "source": "spec", "seed": 0, "conditions": ["A3"], "trials": 1, "timeout_s": None,
        "design": {"kind": "grid", "points": 4, "parameters": {}}, "operators": {"n": 12}, "total_trials": len(rows),
        "parameters": [{"name": "r_guide_mm", "kind": "preset", "numeric": True, "values": [8.0, 12.0], "dist": None},
                       {"name": "gamma", "kind": "preset", "numeric": True, "values": [0.003, 0.01], "dist": None}],
        "points": points, "primary_condition": "A3", "nominal_point": None,
    }
    (out / "sweep.json").write_text(json.dumps(spec))


def test_a_sweep_report_of_noise_says_so_and_names_its_spec(tmp_path):
    _noise_sweep(tmp_path)
    s = srep.render_report(tmp_path)
    text = (tmp_path / "report.md").read_text()
    err = next(f for f in s["findings"] if f.startswith("A3, mean guide error: ") and "ANOVA" in f)
    r = s["sensitivity"]["conditions"]["A3"]["mean_error_mm"]
    assert r["anova_p"] >= 0.05 and "matters most" not in err and "not differ beyond the operators' noise" in err
    assert "(*noise*)" in text and "matters most" not in text
    assert "noise share" not in text and "noise ratio 1/F" in text and r["noise_ratio"] >= 0
    assert "Spec: `spec`" not in text and "given as a dict to `vfkit.sweep.run_sweep`" in text


def test_spec_source_names_the_file():
    assert srep._spec_source("examples/sweeps/tiny.toml").startswith("`examples/sweeps/tiny.toml`")
    assert "`vfkit.sweep.small_spec()`" in srep._spec_source("`vfkit.sweep.small_spec()`, the small sweep")
