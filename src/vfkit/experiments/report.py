"""`vfkit reproduce`: every experiment, then DIR/report.md with the paper's numbers beside ours."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.experiments.servo import cases as servo_cases
from vfkit.experiments.servo import run_servo_table, servo_section
from vfkit.experiments.study import (
    condition_summary,
    latin_square_tasks,
    run_experiment,
    run_study,
    run_tasks,
    write_json,
    write_trials_csv,
)
from vfkit.experiments.why_vfi import run_why_vfi
from vfkit.fileio import write_text
from vfkit.presets import get_preset
from vfkit.sim.operators import naive_profiles
from vfkit.studyformat import PAPER_TABLE_II, PAPER_TABLE_III

PAPER_WHY_VFI_KAPOOR_MM = 5.27
#: the presets ``reproduce`` runs (a --config file's others are named in a warning)
REPRODUCE_CONDITIONS = ("A1", "A2", "A3", "B1", "B2")


def _f(v: Any, nd: int = 2) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    return f"{v:.{nd}f}"


def _p(v: Any) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    return f"{v:.3g}"


def run_ablations(
    out: Path, *, seed: int, jobs: int, progress: Any, operators: int = 6, resume: bool = False,
    workspace: Any = None,
) -> dict[str, Any]:
    """Short extra A3 runs (trial 1 of each naive user, same seeds as the study's A3 trial 1):
    damping read literally, and A3 without the guidance part of the master force."""
    base = [
        t
        for t in latin_square_tasks(
            profiles=naive_profiles(operators, seed=seed),
            conditions=("A1", "A2", "A3"),
            trials=1,
            seed=seed,
            log_dir=out / "logs",
            workspace=workspace,
        )
        if t.condition == "A3"
    ]
    literal = get_preset("A3").replace(damping_reading="literal")
    tasks = [
        dataclasses.replace(t, preset=literal, condition="A3_literal", log_path=f"{t.log_path}_literal")
        for t in base
    ] + [
        dataclasses.replace(
            t, guidance_force=False, condition="A3_no_force_guidance", log_path=f"{t.log_path}_nofg"
        )
        for t in base
    ]
    rows = run_tasks(tasks, jobs=jobs, progress=progress, resume=resume)
    write_trials_csv(out / "trials.csv", rows)
    out_d = {
        c: condition_summary([r for r in rows if r["condition"] == c])
        for c in ("A3_literal", "A3_no_force_guidance")
    }
    a2 = [
        r
        for r in _read_rows(out.parent / "study" / "trials.csv")
        if r["condition"] == "A2" and r["trial"] == 1
    ]
    a2_err = float(np.mean([r["mean_error_mm"] for r in a2])) if a2 else float("nan")
    write_json(out / "summary.json", {"conditions": out_d, "a2_trial1_error_mm": a2_err})
    return {"rows": rows, "conditions": out_d, "a2_trial1_error_mm": a2_err}


def reproduce(
    out: str | Path, *, jobs: int = 2, seed: int = 0, progress: Any = None, resume: bool = False,
    presets: dict[str, Any] | None = None, workspace: Any = None, sources: dict[str, str] | None = None,
) -> dict[str, Any]:
    """Every experiment and out/report.md; ``presets`` (e.g. from a --config TOML) replace the
    built-in A1..B2 where they define them (``sources``: where each came from, for the
    summaries and the report); ``workspace`` (``vfkit.workspace.Workspace``) replaces the
    infant-thorax set-up."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    wv = run_why_vfi(out / "why_vfi", progress=progress, workspace=workspace)
    t1 = time.perf_counter()
    st = run_study(
        out / "study", seed=seed, jobs=jobs, progress=progress, resume=resume, presets=presets,
        workspace=workspace, sources=sources,
    )
    t2 = time.perf_counter()
    ex = run_experiment(
        out / "experiment", seed=seed, jobs=jobs, progress=progress, resume=resume, presets=presets,
        workspace=workspace, sources=sources,
    )
    t3 = time.perf_counter()
    ab = run_ablations(
        out / "ablations", seed=seed, jobs=jobs, progress=progress, resume=resume, workspace=workspace
    )
    t4 = time.perf_counter()
    # beyond the paper: the study again with operators who react to what they feel, and a
    # small parameter sweep (`vfkit sweep` runs large ones)
    sr = run_study(
        out / "study_reactive", seed=seed, jobs=jobs, progress=progress, resume=resume, presets=presets,
        workspace=workspace, operator_model="reactive", sources=sources,
    )
    t5 = time.perf_counter()
    from vfkit.sweep import report_section, run_sweep, small_spec

    run_sweep(
        small_spec(), out / "sweep", jobs=jobs, resume=resume, progress=_Forward(progress),
        source="`vfkit.sweep.small_spec()`, the small sweep of `vfkit reproduce`",
    )
    t6 = time.perf_counter()
    servo = run_servo_table(out / "servo", jobs=jobs, progress=_Forward(progress))
    t7 = time.perf_counter()
    timings = {
        "why_vfi_s": t1 - t0,
        "study_s": t2 - t1,
        "experiment_s": t3 - t2,
        "ablations_s": t4 - t3,
        "study_reactive_s": t5 - t4,
        "sweep_s": t6 - t5,
        "servo_s": t7 - t6,
        "total_s": t7 - t0,
        "jobs": jobs,
    }
    study_rows = _read_rows(out / "study" / "trials.csv")
    a3_t1 = {r["operator"]: r for r in study_rows if r["condition"] == "A3" and int(r["trial"]) == 1}
    text = render(
        wv=wv, st=st, ex=ex, ab=ab, timings=timings, a3_trial1=a3_t1, reactive=sr,
        sweep_md=report_section(out / "sweep", heading="###", title="A parameter sweep"),
        sweep=sweep_facts(out / "sweep"), study_rows=study_rows, servo=servo,
    )
    write_text(out / "report.md", text)
    write_json(out / "timings.json", timings)
    return {
        "why_vfi": wv, "study": st, "experiment": ex, "ablations": ab["conditions"], "study_reactive": sr,
        "timings": timings,
    }


class _Forward:
    """The sweep's progress into reproduce's one bar (its total already counts the sweep)."""

    def __init__(self, bar: Any) -> None:
        self.bar = bar

    def start(self, *, total: int, done: int) -> None:
        if self.bar is not None and done:
            self.bar.update(done)

    def update(self, n: int = 1) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def write(self, msg: str, file: Any = None) -> None:
        from vfkit.experiments.study import progress_note

        progress_note(self.bar, msg)


def reproduce_runs(jobs: int = 2) -> int:
    """How many runs ``reproduce`` does (its progress bar's total)."""
    from vfkit.sweep import load_spec, small_spec

    spec = load_spec(small_spec())
    return 4 + 90 + 20 + 12 + 90 + int(spec.n_trials) + len(servo_cases())


def render_from_dir(out: str | Path) -> str:
    """Re-render DIR/report.md from the files a previous ``reproduce`` wrote (no simulation)."""
    import json

    out = Path(out)

    def load(p: str) -> dict[str, Any]:
        return json.loads((out / p).read_text())

    study_rows = _read_rows(out / "study" / "trials.csv")
    a3_t1 = {r["operator"]: r for r in study_rows if r["condition"] == "A3" and int(r["trial"]) == 1}
    from vfkit.sweep import report_section

    text = render(
        wv=load("why_vfi/why_vfi.json"),
        st=load("study/summary.json"),
        ex=load("experiment/summary.json"),
        ab=load("ablations/summary.json"),
        timings=load("timings.json"),
        a3_trial1=a3_t1,
        reactive=load("study_reactive/summary.json") if (out / "study_reactive/summary.json").is_file()
        else None,
        sweep_md=report_section(out / "sweep", heading="###", title="A parameter sweep")
        if (out / "sweep/sweep.json").is_file() else None,
        sweep=sweep_facts(out / "sweep") if (out / "sweep/sweep.json").is_file() else None,
        study_rows=study_rows,
        servo=load("servo/summary.json") if (out / "servo/summary.json").is_file() else None,
    )
    write_text(out / "report.md", text)
    return text


#: operator parameters compared between populations: (name, unit, OperatorProfile field,
#: scale to the unit, sweep table column); a name in |..| is averaged as an absolute value
POPULATION_PARAMS = (
    ("|radius bias|", "mm", "radius_bias_m", 1e3, "operator.radius_bias_mm"),
    ("drift sigma", "mm", "drift_sigma_m", 1e3, "operator.drift_sigma_mm"),
    ("own pace for two loops", "s", "loop_time_s", 1.0, "operator.loop_time_s"),
    ("hand stiffness", "N/m", "hand_stiffness_n_per_m", 1.0, "operator.hand_stiffness_n_per_m"),
)
UNITS = {name: unit for name, unit, *_ in POPULATION_PARAMS}


def study_population(design: dict[str, Any]) -> dict[str, float]:
    """The study's naive users (``naive_profiles`` of its design) summarized as POPULATION_PARAMS."""
    profs = naive_profiles(int(design.get("operators", 6)), seed=int(design.get("seed", 0)))
    out = {}
    for name, _, field, scale, _ in POPULATION_PARAMS:
        v = np.array([getattr(p, field) for p in profs], dtype=float) * scale
        out[name] = float(np.mean(np.abs(v) if "|" in name else v))
    return out


def sweep_facts(sweep_dir: str | Path) -> dict[str, Any] | None:
    """What the report needs of a finished sweep to set it beside the study: its operators
    (how many, drawn how, their parameters), and at the paper's values the A2 and A3 errors
    and the A2-vs-A3 test (``vfkit.sweep.report``'s summary.json)."""
    import json

    d = Path(sweep_dir)
    if not (d / "sweep.json").is_file() or not (d / "summary.json").is_file():
        return None
    spec = json.loads((d / "sweep.json").read_text())
    summ = json.loads((d / "summary.json").read_text())
    nominal = spec.get("nominal_point")
    out: dict[str, Any] = {
        "name": spec["name"],
        "n_operators": int(spec["operators"]["n"]),
        "trials": int(spec["trials"]),
        "points": len(spec["points"]),
        "common_random_numbers": bool(spec.get("common_random_numbers")),
        "operator_model": spec.get("operator_model") or "paced",
        "custom_operators": _custom_operator_dists(spec["operators"]),
        "nominal": nominal,
        "error": {},
        "pair": None,
        "population": {},
    }
    if nominal is not None:
        for c, pm in summ.get("points", {}).items():
            e = pm["mean_error_mm"]
            out["error"][c] = (e["mean"][nominal], e["low"][nominal], e["high"][nominal])
        pw = summ.get("power")
        if pw:
            out["pair"] = pw["points"][nominal]["error"]
    try:
        from vfkit.sweep.table import read_table

        t = read_table(d)
        ops = np.asarray(t["operator"], dtype=int)
        first = [int(np.flatnonzero(ops == o)[0]) for o in sorted(set(ops.tolist()))]
        for name, _, _, _, col in POPULATION_PARAMS:
            if col in t:
                v = np.asarray([t[col][i] for i in first], dtype=float)
                out["population"][name] = float(np.mean(np.abs(v) if "|" in name else v))
        # who the operators are: each one's A3 error at the paper's values against their parameters
        primary = spec.get("primary_condition", "A3")
        if nominal is not None:
            sel = [
                i for i in range(len(ops))
                if int(t["point"][i]) == nominal and t["condition"][i] == primary
            ]
            e = np.asarray([t["mean_error_mm"][i] for i in sel], dtype=float)
            out["corr_condition"] = primary
            out["corr"] = {}
            for name, _, _, _, col in POPULATION_PARAMS[:2]:
                if col in t and len(sel) >= 3:
                    x = np.asarray([t[col][i] for i in sel], dtype=float)
                    x = np.abs(x) if "|" in name else x
                    ok = np.isfinite(x) & np.isfinite(e)
                    if ok.sum() >= 3 and np.std(x[ok]) > 0 and np.std(e[ok]) > 0:
                        out["corr"][name] = float(np.corrcoef(x[ok], e[ok])[0, 1])
    except Exception:  # noqa: BLE001 - the comparison is left out, not the report
        pass
    return out


def _custom_operator_dists(operators: dict[str, Any]) -> list[str]:
    """The operator parameters a sweep draws otherwise than its default population."""
    from vfkit.sweep.spec import DEFAULT_OPERATOR_DISTS

    return sorted(
        k for k, v in operators.items()
        if k != "n" and (k not in DEFAULT_OPERATOR_DISTS or DEFAULT_OPERATOR_DISTS[k].describe() != v)
    )


def _person_level_test(rows: list[dict[str, Any]], a: str, b: str) -> tuple[float, float, int]:
    """(mean of b - a over users, two-sided Wilcoxon p, users): one value per user (the mean
    of their trials), as the sweep tests its operators."""
    from scipy.stats import wilcoxon

    users = sorted({r["operator"] for r in rows})
    da = []
    for u in users:
        xa = [r["mean_error_mm"] for r in rows if r["operator"] == u and r["condition"] == a]
        xb = [r["mean_error_mm"] for r in rows if r["operator"] == u and r["condition"] == b]
        if xa and xb:
            da.append(float(np.nanmean(xb) - np.nanmean(xa)))
    d = np.asarray(da)
    if len(d) < 2 or np.all(d == 0):
        return float(np.mean(d)) if len(d) else float("nan"), float("nan"), len(d)
    return float(np.mean(d)), float(wilcoxon(d, alternative="two-sided").pvalue), len(d)


def reconcile_text(
    *, st: dict[str, Any], study_rows: list[dict[str, Any]] | None, a2_t1: float, a3_t1: float,
    sweep: dict[str, Any],
) -> str:
    """Why the sweep's A3 error and A2-vs-A3 p differ from the study's, from the numbers."""
    design = st.get("design", {})
    n_users, n_trials = design.get("operators", 6), design.get("trials", 5)
    sc = st["conditions"]
    L = [f"**The sweep beside section 2.** The sweep's {sweep['n_operators']} operators are not "
         f"section 2's {n_users} users: "]
    if not sweep["custom_operators"]:
        L.append(
            "they are drawn from the same ranges (`vfkit.sim.operators.naive_profiles`'s, the sweep's "
            "default population) but are other individuals, "
        )
    else:
        L.append(f"the spec draws their {', '.join(sweep['custom_operators'])} from its own distributions, ")
    L.append(
        f"and each runs {sweep['trials']} trial per condition at each design point (section 2: {n_trials} "
        "per user, the later ones with practice)"
        + (", with the same operator noise at every point" if sweep["common_random_numbers"] else "")
        + ". "
    )
    pop_s = study_population(design) if design else {}
    pop_w = sweep.get("population", {})
    common = [k for k in pop_s if k in pop_w]
    if common:
        L.append(
            "Their means: "
            + "; ".join(f"{k} {pop_s[k]:.2f} {UNITS[k]} (section 2) vs {pop_w[k]:.2f} {UNITS[k]} (sweep)"
                        for k in common)
            + ". "
        )
    err = sweep.get("error", {})
    if "A3" in err and "A3" in sc:
        m, lo, hi = err["A3"]
        L.append(
            f"At the paper's values the sweep's A3 error is {_f(m, 2)} mm [{_f(lo, 2)}, {_f(hi, 2)}] against "
            f"{_f(sc['A3']['mean_error_mm'], 2)} mm in section 2 ({_f(a3_t1, 2)} mm over trial 1 alone)"
        )
        if "A2" in err and "A2" in sc:
            L.append(
                f"; A2: {_f(err['A2'][0], 2)} against {_f(sc['A2']['mean_error_mm'], 2)} mm "
                f"({_f(a2_t1, 2)} mm over trial 1)"
            )
        L.append(". The fixtures are the same code in both; the gap is who the operators are")
        corr = sweep.get("corr") or {}
        strong = {k: v for k, v in corr.items() if abs(v) >= 0.3}
        weak = {k: v for k, v in corr.items() if abs(v) < 0.3}
        cond = sweep.get("corr_condition", "A3")
        if strong:
            weak_txt = " or ".join(f"{k} (r = {v:+.2f})" for k, v in weak.items())
            L.append(
                f": across the sweep's operators their {cond} error at the paper's values goes with "
                + " and ".join(f"{k} (r = {v:+.2f})" for k, v in strong.items())
                + (f", not with {weak_txt}" if weak else "")
                + ", and in "
                + " and ".join(
                    f"{k} the two groups differ ({pop_s[k]:.2f} vs {pop_w[k]:.2f} {UNITS[k]})"
                    for k in strong if k in pop_s and k in pop_w
                )
                + "; a mean over a few people moves with such draws"
            )
        elif corr:
            L.append(
                f": across the sweep's operators their {cond} error shows no clear relation to "
                + " or ".join(f"{k} (r = {v:+.2f})" for k, v in corr.items())
                + ", so the gap is the spread between two small samples of people"
            )
        L.append(". ")
    pair = sweep.get("pair")
    w = st.get("wilcoxon", {}).get("A2-A3")
    if pair and w:
        diff, p_person, n_person = (
            _person_level_test(study_rows, "A2", "A3") if study_rows else (float("nan"), float("nan"), 0)
        )
        L.append(
            f"A2 vs A3 on the error: section 2's p = {_p(w['error_p'])} pairs its {w['pairs']} (user, trial) "
            f"trials, which are {n_users} people's repeated trials rather than {w['pairs']} independent "
            "people; "
        )
        if n_person:
            L.append(
                f"with one value per user (the mean of their trials, as the sweep tests its operators) it is "
                f"p = {_p(p_person)} for a mean A3 - A2 difference of {diff:+.3f} mm over {n_person} users. "
            )
        n80 = pair.get("n80")
        L.append(
            f"The sweep's p = {_p(pair['p_all'])} tests {pair['operators']} operators' single trials, for a "
            f"difference of {pair['diff']:+.3f} mm [{pair['diff_low']:+.3f}, {pair['diff_high']:+.3f}]; its "
            "power analysis puts 80 % power at "
            + (f"n = {n80} operators" if n80 is not None else "more than 200 operators")
            + ". The two p-values answer different questions (these users' trials, the sweep's people) with "
            "different numbers of independent values; neither set of numbers was tuned to agree.\n"
        )
    return "".join(L)


def loop_paths_caption(rows: list[dict[str, Any]], conditions: list[str]) -> str:
    """What the loop-path figure's panels are: the first trial of each condition in the run's
    order (as ``vfkit.experiments.study`` picks them: not chosen for how they look), its mean
    errors, and, when that one trial ranks the conditions otherwise than all trials do, so."""
    pick: dict[str, dict[str, Any]] = {}
    for c in conditions:
        r = next((x for x in rows if x["condition"] == c), None)
        if r is not None:
            pick[c] = r
    if not pick:
        return ""
    first = next(iter(pick.values()))
    same = all(r["operator"] == first["operator"] and int(r["trial"]) == int(first["trial"])
               for r in pick.values())
    who = (f"{first['operator']}'s trial {int(first['trial'])} in each condition" if same
           else "each condition's first trial")
    errs = ", ".join(f"{c} {float(r['mean_error_mm']):.2f} mm" for c, r in pick.items())
    text = (f"The loop-path panels show one trial, not a chosen one: {who}, the first of the run. "
            f"Their mean errors: {errs}.")
    means = {c: float(np.nanmean([float(r["mean_error_mm"]) for r in rows if r["condition"] == c]))
             for c in pick}
    order_one = sorted(pick, key=lambda c: float(pick[c]["mean_error_mm"]))
    order_all = sorted(pick, key=lambda c: means[c])
    if order_one != order_all:
        n = sum(1 for r in rows if r["condition"] == conditions[0])
        text += (
            f" This one trial ranks the conditions {' < '.join(order_one)}, the mean over all {n} trials of "
            f"each ranks them {' < '.join(order_all)} ("
            + ", ".join(f"{c} {means[c]:.2f} mm" for c in order_all)
            + "): one trial's path shows its operator's noise of that run, the table above the conditions."
        )
    return text


def _read_rows(path: Path) -> list[dict[str, Any]]:
    import csv

    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            if k not in ("operator", "condition"):
                r[k] = float(v)
    return rows


def render(
    *,
    wv: dict[str, Any],
    st: dict[str, Any],
    ex: dict[str, Any],
    ab: dict[str, Any],
    timings: dict[str, Any],
    a3_trial1: dict[str, Any],
    reactive: dict[str, Any] | None = None,
    sweep_md: str | None = None,
    sweep: dict[str, Any] | None = None,
    study_rows: list[dict[str, Any]] | None = None,
    servo: dict[str, Any] | None = None,
) -> str:
    """report.md from the parts' summaries. Sections are numbered in order; each says which
    simulated operators it uses; ``sweep`` (``sweep_facts``) sets the sweep beside the study."""
    sc = st["conditions"]
    sd = st.get("design", {})
    n_users, n_trials = int(sd.get("operators", 6)), int(sd.get("trials", 5))
    L: list[str] = []
    L.append("# vfkit reproduction of Marinho, Ishida et al., RA-L 2020\n")
    L.append(
        "Everything below was computed by `vfkit reproduce` on this machine: the same VFI controller "
        "(vfkit core) driven by simulated operators (`vfkit.sim.operators`) through two simulated masters "
        "(`vfkit.teleop`). Simulated people are not the paper's people: absolute times and errors depend on "
        "the operator model's parameters (documented in docs/operators.md); what the simulation "
        "can test is the *effect of the fixtures* with the same operator model in every condition.\n"
    )
    L.append(
        f"Wall time: {timings['total_s']:.0f} s with --jobs {timings['jobs']} "
        f"(why-vfi {timings['why_vfi_s']:.0f} s, study {timings['study_s']:.0f} s, "
        f"experiment {timings['experiment_s']:.0f} s, ablations {timings['ablations_s']:.0f} s"
        + (f", reactive study {timings['study_reactive_s']:.0f} s" if "study_reactive_s" in timings else "")
        + (f", sweep {timings['sweep_s']:.0f} s" if "sweep_s" in timings else "")
        + "). "
        f"Median real-time factor of a study trial (simulated s per wall s, 1 ms step, "
        f"{timings['jobs']} processes): {st.get('real_time_factor_median', float('nan')):.2f}.\n"
    )
    # --- why VFI
    L.append("## 1. Why VFI: a tooltip on a moving plane (paper Section III, Fig. 3)\n")
    L.append("![why-vfi](why_vfi/why_vfi.png)\n")
    L.append(
        "| method | eta_d | start [mm] | max abs distance after 10 s [mm] "
        "| analytic Kapoor lag [mm] | paper |"
    )
    L.append("|---|---|---|---|---|---|")
    for key, name in (
        ("vfi", "VFI (residual)"),
        ("kapoor", "Kapoor"),
        ("vfi_eta_d_1", "VFI (residual)"),
        ("kapoor_eta_d_1", "Kapoor"),
    ):
        s = wv[key]
        paper = "converges" if key.startswith("vfi") else f"up to {PAPER_WHY_VFI_KAPOOR_MM} mm"
        L.append(
            f"| {name} | {s['eta_d']:g} | {s['initial_distance_mm']:.1f} | "
            f"{s['max_abs_distance_mm_after_10s']:.4g} | {s['analytic_kapoor_lag_mm']:.3f} | {paper} |"
        )
    L.append(
        "\nAgrees qualitatively: with the residual the distance obeys d_dot = -eta_d d and then stays on the "
        "moving plane (to the 1 ms step); without it the tooltip lags by A w / sqrt(eta_d^2 + w^2). At the "
        "table's eta_d = 30 that lag is only 0.21 mm; the paper's 5.27 mm matches eta_d of about 1 "
        "(5.32 mm), "
        "so the paper's figure was most likely made with a lower gain than its table. Both are shown.\n"
    )
    # --- study
    L.append("## 2. Simulation study, naive users (paper Table II)\n")
    L.append(
        f"Operators: {n_users} simulated naive users (`naive_profiles({n_users}, seed={sd.get('seed', 0)})`, "
        f"docs/operators.md; {sd.get('operator_model', 'paced')} model) x {n_trials} trials x "
        f"{'/'.join(sc)}, replicated balanced Latin squares (Williams). "
        + _conditions_line(sd, sc)
        + "\n"
    )
    L.append("| | paper A1 | paper A2 | paper A3 | vfkit A1 | vfkit A2 | vfkit A3 |")
    L.append("|---|---|---|---|---|---|---|")
    L.append(
        "| Median time [s] | "
        + " | ".join(f"{PAPER_TABLE_II[c][0]:.2f}" for c in ("A1", "A2", "A3"))
        + " | "
        + " | ".join(_f(sc[c]["median_time_s"]) for c in ("A1", "A2", "A3"))
        + " |"
    )
    L.append(
        "| Mean error [mm] | "
        + " | ".join(f"{PAPER_TABLE_II[c][1]:.3f}" for c in ("A1", "A2", "A3"))
        + " | "
        + " | ".join(_f(sc[c]["mean_error_mm"], 3) for c in ("A1", "A2", "A3"))
        + " |"
    )
    L.append(
        "| Shaft-shaft collisions (events / trials with any) | yes | none | none | "
        + " | ".join(
            f"{sc[c]['shaft_collisions']} / {sc[c]['trials_with_shaft_collision']}"
            for c in ("A1", "A2", "A3")
        )
        + " |"
    )
    L.append(
        "| Instrument-anatomy contacts (events / trials with any) | not in the paper | | | "
        + " | ".join(
            f"{sc[c]['anatomy_collisions']} / {sc[c].get('trials_with_anatomy_collision', 'n/a')}"
            for c in ("A1", "A2", "A3")
        )
        + " |"
    )
    L.append(
        "| Min shaft centre-line distance [mm] | | | | "
        + " | ".join(_f(sc[c]["min_shaft_distance_mm"]) for c in ("A1", "A2", "A3"))
        + " |"
    )
    L.append(
        "| Max entry-sphere distance [mm] (bound 2.5) | | | | "
        + " | ".join(_f(sc[c]["max_rcm_distance_mm"], 3) for c in ("A1", "A2", "A3"))
        + " |"
    )
    L.append(
        "| Mean / peak force, right master [N] | | | | "
        + " | ".join(f"{sc[c]['mean_force_n']:.3f} / {sc[c]['peak_force_n']:.2f}" for c in ("A1", "A2", "A3"))
        + " |"
    )
    L.append(
        "| Completed trials | | | | "
        + " | ".join(f"{sc[c]['completed']}/{sc[c]['trials']}" for c in ("A1", "A2", "A3"))
        + " |"
    )
    L.append("\nWilcoxon signed-rank (two-tailed, paired by user and trial):\n")
    L.append("| pair | time p | error p | paper |")
    L.append("|---|---|---|---|")
    paper_p = {"A1-A2": "time p < 0.05", "A1-A3": "time p < 0.05", "A2-A3": "no time difference"}
    for k, v in st["wilcoxon"].items():
        L.append(f"| {k} | {_p(v['time_p'])} | {_p(v['error_p'])} | {paper_p.get(k, '')} |")
    L.append("\n![force and shaft distance](study/force_shaft_distance.png)\n")
    L.append("\n![R2's tooltip about R1's shaft, with the guide cylinder](study/loop_paths.png)\n")
    if study_rows:
        L.append(loop_paths_caption(study_rows, list(sc)) + "\n")
    L.append("![distributions](study/distributions.png)\n")
    # --- experiment
    L.append("## 3. Experiment, surgeon profiles (paper Table III)\n")
    ed = ex.get("design", {})
    L.append(
        f"Operators: the {' and '.join(ed.get('profiles', ['expert', 'intermediate']))} surgeon profiles "
        "(fixed parameters, docs/operators.md; not section 2's users), "
        f"{ed.get('trials', 5)} trials per condition each in a random order. "
        + _conditions_line(ed, ex["conditions"])
        + "\n"
    )
    L.append("| | Expert B1 | Expert B2 | Intermediate B1 | Intermediate B2 | Total B1 | Total B2 |")
    L.append("|---|---|---|---|---|---|---|")
    prof = ex["profiles"]
    ours = {
        "expert": prof["expert"]["conditions"],
        "intermediate": prof["intermediate"]["conditions"],
        "total": ex["conditions"],
    }
    for label, idx, key, nd in (
        ("Median time [s]", 0, "median_time_s", 1),
        ("Mean error [mm]", 1, "mean_error_mm", 2),
    ):
        L.append(
            f"| paper: {label} | "
            + " | ".join(
                f"{PAPER_TABLE_III[g][c][idx]:.{nd}f}"
                for g in ("expert", "intermediate", "total")
                for c in ("B1", "B2")
            )
            + " |"
        )
        L.append(
            f"| vfkit: {label} | "
            + " | ".join(
                _f(ours[g][c][key], nd) for g in ("expert", "intermediate", "total") for c in ("B1", "B2")
            )
            + " |"
        )
    L.append(
        "| vfkit: shaft collisions | "
        + " | ".join(
            str(ours[g][c]["shaft_collisions"])
            for g in ("expert", "intermediate", "total")
            for c in ("B1", "B2")
        )
        + " |"
    )

    def red(g: str) -> str:
        a, b = ours[g]["B1"]["mean_error_mm"], ours[g]["B2"]["mean_error_mm"]
        return f"{100 * (b - a) / a:+.0f}%" if a and np.isfinite(a) and np.isfinite(b) else "n/a"

    L.append(
        f"\nError change B1 -> B2: expert {red('expert')} (paper -33%), intermediate "
        f"{red('intermediate')} (paper -11%), total {red('total')} (paper -23%)."
    )
    L.append(
        "Wilcoxon B1-B2 (paired by trial): "
        + ", ".join(
            f"{g}: time p = {_p(prof[g]['wilcoxon']['B1-B2']['time_p'])}, error p = "
            f"{_p(prof[g]['wilcoxon']['B1-B2']['error_p'])}"
            for g in ("expert", "intermediate")
        )
        + f"; total: time p = {_p(ex['wilcoxon']['B1-B2']['time_p'])}, error p = "
        f"{_p(ex['wilcoxon']['B1-B2']['error_p'])}.\n"
    )
    L.append("![experiment](experiment/force_shaft_distance.png)\n")
    L.append("![experiment loop paths](experiment/loop_paths.png)\n")
    L.append("![experiment distributions](experiment/distributions.png)\n")
    # --- ablations
    abc = ab["conditions"]
    a3_err = np.mean([r["mean_error_mm"] for r in a3_trial1.values()]) if a3_trial1 else float("nan")
    a3_time = np.median([r["completion_time_s"] for r in a3_trial1.values()]) if a3_trial1 else float("nan")
    L.append("## 4. Readings and contributions (docs/controller.md, discrete time)\n")
    L.append(f"Operators: trial 1 of each of section 2's {n_users} naive users in A3, same operator seeds:\n")
    L.append("| A3 variant | median time [s] | mean error [mm] | shaft collisions | mean / peak force [N] |")
    L.append("|---|---|---|---|---|")
    L.append(
        f"| damping weighted with tracking (default, study) | {_f(a3_time)} | {_f(a3_err, 3)} | "
        f"{int(sum(r['shaft_collisions'] for r in a3_trial1.values()))} | "
        f"{np.mean([r['mean_force_n'] for r in a3_trial1.values()]):.3f} / "
        f"{max(r['peak_force_n'] for r in a3_trial1.values()):.2f} |"
    )
    for key, name in (
        ("A3_literal", "damping read literally (full-weight f_Lambda)"),
        ("A3_no_force_guidance", "no guidance force on the masters (slave-side TGC only)"),
    ):
        c = abc[key]
        L.append(
            f"| {name} | {_f(c['median_time_s'])} | {_f(c['mean_error_mm'], 3)} | {c['shaft_collisions']} | "
            f"{c['mean_force_n']:.3f} / {c['peak_force_n']:.2f} |"
        )
    L.append(discussion(st=st, ex=ex, ab=ab, a3_err=float(a3_err)))
    if reactive is not None or sweep_md or servo is not None:
        L.append("## 6. Beyond the paper\n")
    if reactive is not None:
        L.extend(_reactive_section(st["conditions"], reactive["conditions"], n_users=n_users))
    if sweep_md:
        if sweep is not None:
            head, _, rest = sweep_md.partition("\n\n")
            first, _, rest = rest.partition("\n\n")
            who = (
                f"Operators: {sweep['n_operators']} simulated operators drawn by the sweep "
                f"({sweep['operator_model']} model), {sweep['trials']} trial per condition and design "
                f"point; not section 2's {n_users} users (see below)."
            )
            sweep_md = f"{head}\n\n{first}\n\n{who}\n\n{rest}"
        L.append(sweep_md)
        if sweep is not None:
            a2_t1 = float(ab.get("a2_trial1_error_mm", float("nan")))
            L.append(
                reconcile_text(st=st, study_rows=study_rows, a2_t1=a2_t1, a3_t1=float(a3_err), sweep=sweep)
            )
        L.append(
            "\nA larger sweep (e.g. the 3 x 3 grid over r_guide x gamma with 50 operators of "
            "`examples/sweeps/rguide_gamma.toml`) runs with `vfkit sweep SPEC.toml --out DIR --jobs N`, "
            "on this machine or a Ray cluster (`--engine ray --address ADDR`); docs/sweep.md.\n"
        )
    if servo is not None:
        L.extend(servo_section(servo))
    return "\n".join(L) + "\n"


def _conditions_line(design: dict[str, Any], conds: Any) -> str:
    """'Conditions: A1, A2, A3 (built-in presets).' or which came from a --config file."""
    pres = design.get("presets") or {}
    names = list(design.get("conditions") or list(conds))
    if not pres:
        return f"Conditions: {', '.join(names)}."
    own = {c: v["source"] for c, v in pres.items() if v.get("source") != "built in"}
    if not own:
        return f"Conditions: {', '.join(names)} (built-in presets)."
    return (
        f"Conditions: {', '.join(names)}; "
        + "; ".join(f"{c} from `{src}`" for c, src in own.items())
        + (", the others built in." if len(own) < len(names) else ".")
    )


def anatomy_text(sc: dict[str, Any], ec: dict[str, Any]) -> str:
    """The instrument-anatomy paragraph, from the numbers."""
    parts = [
        f"{c} {d[c]['anatomy_collisions']} events in {d[c].get('trials_with_anatomy_collision', 'n/a')}"
        f"/{d[c]['trials']} trials"
        for d in (sc, ec)
        for c in d
    ]
    geoms = sorted({g for d in (sc, ec) for c in d for g in d[c].get("anatomy_geoms_hit", [])})
    ribs = any(g.startswith("rib_") for g in geoms)
    hit_conds = [c for d in (sc, ec) for c in d if d[c]["anatomy_collisions"] > 0]
    every = len(hit_conds) == len(sc) + len(ec)
    exits = sum(d[c].get("cavity_wall_exits", 0) for d in (sc, ec) for c in d)
    text = (
        "\n\n**Instrument-anatomy contacts** (MuJoCo scene of `vfkit.sim.scene`, ribs and thoracic wall, "
        "signed "
        "distance sampled every 25 ms): "
        + "; ".join(parts)
        + f". Geoms touched: {', '.join(geoms) or 'none'}. "
    )
    if ribs:
        text += (
            "The entry sphere lets the shaft's centre line move 2.5 mm from the entry point, and with the "
            "1.75 mm shaft radius that reaches the ribs next to the port in vfkit's scene, so these contacts "
            + ("occur in every condition" if every else f"occur in {', '.join(hit_conds)}")
            + ": no preset constrains the shaft-rib distance beyond the entry sphere, "
            "and they measure the scene's rib clearance rather than a difference between the fixtures. "
            "(A smaller d_safe,rcm or wider intercostal spacing in the scene would remove them.) "
        )
    text += (
        f"Tooltips or shafts leaving the analytic cavity ellipsoid: {exits}; a 10 mm loop at the suture site "
        "stays far from the cavity wall, so the paper's A1 anatomy observations are not reproduced.\n"
    )
    return text


def discussion(*, st: dict[str, Any], ex: dict[str, Any], ab: dict[str, Any], a3_err: float) -> str:
    """The discussion, with every claim about our numbers computed from them."""
    sc = st["conditions"]
    ec = ex["conditions"]
    prof = ex["profiles"]
    L = ["\n## 5. Discussion: what agrees, what does not, and why\n"]
    safe = [c for c in ("A2", "A3") if sc[c]["shaft_collisions"] == 0] + [
        c for c in ("B1", "B2") if ec[c]["shaft_collisions"] == 0
    ]
    rcm = max(sc[c]["max_rcm_distance_mm"] for c in sc) if sc else float("nan")
    rcm = max([rcm] + [ec[c]["max_rcm_distance_mm"] for c in ec])
    L.append(
        "**Safety.** "
        + (
            f"No shaft-shaft collision in {', '.join(safe)}"
            + (
                ""
                if len(safe) == 4
                else f" (collisions in {', '.join(set(('A2', 'A3', 'B1', 'B2')) - set(safe))})"
            )
            + f"; A1, with no shaft-shaft constraint, had {sc['A1']['shaft_collisions']} collision events in "
            f"{sc['A1']['trials_with_shaft_collision']} of {sc['A1']['trials']} trials (paper: collisions "
            "only in A1). "
            f"The largest entry-sphere distance over all trials was {rcm:.3f} mm for a 2.5 mm sphere (a "
            "0.01 mm margin in the bounds, the joint-velocity limit, the entry-point lateral-speed rows "
            "and the discrete-time correction keep the 1 ms Euler step within 0.05 mm). "
            + anatomy_text(sc, ec)
        )
    )
    e1, e2, e3 = (sc[c]["mean_error_mm"] for c in ("A1", "A2", "A3"))

    def pct(a: float, b: float) -> str:
        return f"{100 * (b - a) / a:+.0f}%"

    L.append(
        f"**Guide error (study).** vfkit: A1 {e1:.3f}, A2 {e2:.3f}, A3 {e3:.3f} mm (A1->A2 {pct(e1, e2)}, "
        f"A2->A3 {pct(e2, e3)}); paper: 2.267, 1.261, 1.211 mm (-44%, -4%). In the simulation the "
        "shaft-shaft "
        "constraint changes the tooltip path only where it prevents a collision"
        + (", so A1 and A2 differ little; " if abs(e2 - e1) < 0.2 * e1 else "; ")
        + "the paper's 44% A1->A2 reduction probably comes from how its users behaved when they could rely "
        "on the "
        "collision avoidance (less hesitation and fewer detours), which this operator model does not "
        "represent. "
        "The A2->A3 change is what the guidance does for a simulated user with the hand stiffness of "
        "`vfkit.sim.operators`.\n"
    )
    t1, t2, t3 = (sc[c]["median_time_s"] for c in ("A1", "A2", "A3"))
    L.append(
        f"**Completion time.** vfkit medians {t1:.2f} / {t2:.2f} / {t3:.2f} s vs the paper's 14.56 / 17.12 / "
        "17.10 s. Simulated users move at their own pace and wait only when the robot falls behind their "
        "intent; the paper's users slowed down by 18% in A2/A3, a human effect (care, feeling the constraint "
        "on the master) the model does not include. The pace parameters were chosen in the paper's range, so "
        "absolute times are an input, not a result.\n"
    )
    ee = {
        g: (prof[g]["conditions"]["B1"]["mean_error_mm"], prof[g]["conditions"]["B2"]["mean_error_mm"])
        for g in prof
    }
    parts = [f"{g} {a:.2f} -> {b:.2f} mm ({pct(a, b)})" for g, (a, b) in ee.items()]
    more = None
    if "expert" in ee and "intermediate" in ee:
        rx = (ee["expert"][1] - ee["expert"][0]) / ee["expert"][0]
        ri = (ee["intermediate"][1] - ee["intermediate"][0]) / ee["intermediate"][0]
        more = "more" if rx < ri else "less"
    L.append(
        f"**Surgeon profiles (B1 -> B2).** {'; '.join(parts)} (paper: expert 0.89 -> 0.59 mm, -33%; "
        "intermediate 2.16 -> 1.92 mm, -11%). "
        + (
            f"The soft-gripping expert profile gains {more} than the firm-gripping intermediate. "
            if more
            else ""
        )
        + "The paper's conjecture (softer grip, more room for the fixtures) is built into the profiles as "
        "hand "
        "stiffness (120 vs 450 N/m); the size of the gain is the model's output, not a fitted value. Their "
        "B1 errors are set by the profiles' drift and bias parameters. Times in the paper (28-33 s) include "
        "handling a real thread, not simulated here.\n"
    )
    a2_err = ab.get("a2_trial1_error_mm", float("nan"))
    lit = ab["conditions"]["A3_literal"]
    nofg = ab["conditions"]["A3_no_force_guidance"]
    L.append(
        "**Where the guidance comes from.** On trial 1 of each user (the A3 variants share their seeds) "
        "the mean error was "
        f"{a2_err:.3f} mm in A2, {nofg['mean_error_mm']:.3f} mm in A3 without the guidance part of the "
        "master "
        f"force (slave-side LVFs + TGC only) and {a3_err:.3f} mm in full A3. "
        + (
            "The master force accounts for "
            f"{100 * (nofg['mean_error_mm'] - a3_err) / (a2_err - a3_err):.0f}% "
            "of the A2->A3 reduction on these trials. "
            if np.isfinite(a2_err) and abs(a2_err - a3_err) > 1e-9
            else ""
        )
        + "The TGC objective is weak by construction (squared-distance error, eta_guide = "
        "1, "
        "against the tracking at eta = 150), so on the slave side it can do little; what the master force "
        "adds "
        "acts through the yielding hand. Gains were not raised to make it look stronger.\n"
    )
    L.append(
        "**Damping reading.** With the damping read literally (full-weight f_Lambda while the tracking is "
        f"scaled by gamma = 0.01) the same A3 trials gave {lit['mean_error_mm']:.3f} mm and a median time of "
        f"{lit['median_time_s']:.2f} s (vs {a3_err:.3f} mm with the default reading, damping weighted with "
        "the "
        "tracking): the literal reading makes damping as strong as tracking, so R2 lags its target and the "
        "simulated user waits for it. Its median time happens to be closer to the paper's A3 time (17.10 s) "
        "and its error farther from the paper's; which reading the paper's implementation used cannot be "
        "decided from these numbers alone.\n"
    )
    L.append(
        "**Not reproduced.** The NASA-TLX workload survey (paper Fig. 10) has no counterpart: simulated "
        "operators have no workload, so no NASA-TLX numbers are reported. The users' comments (motion "
        "scaling, "
        "depth perception) are reflected only in the model's depth-perception parameter.\n"
    )
    return "\n".join(L)


def _reactive_section(paced: dict[str, Any], reactive: dict[str, Any], *, n_users: int = 6) -> list[str]:
    """The study under both operator models, side by side with the paper (docs/operators.md)."""
    conds = ("A1", "A2", "A3")
    L = ["### The study with operators who react to what they feel\n"]
    L.append(
        f"Operators: the same {n_users} naive users, seeds and Latin squares as section 2, with the second "
        "operator model "
        "(`--operator-model reactive`, docs/operators.md): their pace slows with the clearance they see "
        "to the other shaft (steering law) and with force that resists their motion above the detection "
        "threshold, and their drift shrinks when they are slower (signal-dependent noise). Its parameters "
        "come from the cited literature and were fixed before it was run; none was tuned to the paper.\n"
    )
    L.append(
        "| | paper A1 | paper A2 | paper A3 | paced A1 | paced A2 | paced A3 "
        "| reactive A1 | reactive A2 | reactive A3 |"
    )
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    rows = (("median_time_s", 0, 2, "Median time [s]"), ("mean_error_mm", 1, 3, "Mean error [mm]"))
    for key, idx, nd, name in rows:
        L.append(
            f"| {name} | "
            + " | ".join(f"{PAPER_TABLE_II[c][idx]:.{nd}f}" for c in conds)
            + " | " + " | ".join(_f(paced[c][key], nd) for c in conds)
            + " | " + " | ".join(_f(reactive[c][key], nd) for c in conds) + " |"
        )

    def change(d: dict[str, Any], key: str, a: str, b: str) -> float:
        return 100.0 * (d[b][key] - d[a][key]) / d[a][key]

    paper_t = 100.0 * (PAPER_TABLE_II["A2"][0] - PAPER_TABLE_II["A1"][0]) / PAPER_TABLE_II["A1"][0]
    paper_e = 100.0 * (PAPER_TABLE_II["A2"][1] - PAPER_TABLE_II["A1"][1]) / PAPER_TABLE_II["A1"][1]
    pt, rt = change(paced, "median_time_s", "A1", "A2"), change(reactive, "median_time_s", "A1", "A2")
    pe, re_ = change(paced, "mean_error_mm", "A1", "A2"), change(reactive, "mean_error_mm", "A1", "A2")
    L.append("")
    L.append(
        f"A1 -> A2 time: paper {paper_t:+.0f}%, paced {pt:+.0f}%, reactive {rt:+.0f}%. "
        f"A1 -> A2 error: paper {paper_e:+.0f}%, paced {pe:+.0f}%, reactive {re_:+.0f}%. "
        + (
            "The fixtures' time cost emerges with the reactive model. "
            if rt > 0.5 * paper_t
            else "The fixtures' time cost does not emerge with the reactive model: it slows every condition "
            "about alike, because the clearance it reacts to is the same with and without shaft-shaft "
            "avoidance and the A2 fixture is rarely felt on the master. "
        )
        + (
            "The A1 -> A2 error drop emerges with it. "
            if re_ < 0.5 * paper_e
            else "The A1 -> A2 error drop does not emerge with it either. "
        )
        + "The paced model stays the default: the reactive one is not better supported by these numbers.\n"
        if rt <= 0.5 * paper_t or re_ >= 0.5 * paper_e
        else "The reactive model reproduces both effects.\n"
    )
    return L
