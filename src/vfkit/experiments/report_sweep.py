"""The sweep in report.md (section 6), set beside the study (section 2): who its operators are,
and why its A3 error and A2-vs-A3 p differ from the study's, from the numbers
(``reconcile_text``); ``SweepFacts`` (``report_data``) holds what it reads of the sweep."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from vfkit.experiments.report_data import (
    UNITS,
    ReportParts,
    SweepFacts,
    fmt,
    fmt_p,
    person_level_test,
    study_population,
)


def sweep_part(parts: ReportParts, a3_t1: float) -> list[str]:
    """The sweep's own section with the line on its operators, how it compares with the study
    (when ``parts.sweep`` says), and where a larger sweep comes from."""
    assert parts.sweep_md
    sweep_md, sweep = parts.sweep_md, parts.sweep
    lines = []
    if sweep is not None:
        head, _, rest = sweep_md.partition("\n\n")
        first, _, rest = rest.partition("\n\n")
        who = (
            f"Operators: {sweep.n_operators} simulated operators drawn by the sweep "
            f"({sweep.operator_model} model), {sweep.trials} trial per condition and design "
            f"point; not section 2's {parts.n_users} users (see below)."
        )
        sweep_md = f"{head}\n\n{first}\n\n{who}\n\n{rest}"
    lines.append(sweep_md)
    if sweep is not None:
        a2_t1 = float(parts.ablations.get("a2_trial1_error_mm", float("nan")))
        lines.append(reconcile_text(study=parts.study, study_rows=parts.study_rows, a2_t1=a2_t1, a3_t1=a3_t1,
                                    sweep=sweep))
    lines.append(
        "\nA larger sweep (e.g. the 3 x 3 grid over r_guide x gamma with 50 operators of "
        "`examples/sweeps/rguide_gamma.toml`) runs with `vfkit sweep SPEC.toml --out DIR --jobs N`, "
        "on this machine or a Ray cluster (`--engine ray --address ADDR`); docs/sweep.md.\n"
    )
    return lines


def reconcile_text(
    *, study: Mapping[str, Any], study_rows: list[dict[str, Any]] | None, a2_t1: float, a3_t1: float,
    sweep: SweepFacts,
) -> str:
    """Why the sweep's A3 error and A2-vs-A3 p differ from the study's, from the numbers: who
    the operators are, their parameters, the errors at the paper's values, the p-values."""
    design = study.get("design", {})
    n_users = design.get("operators", 6)
    pop_s = study_population(design) if design else {}
    return "".join([
        _who(sweep, n_users, design.get("trials", 5)),
        _population_means(pop_s, sweep.population),
        _error_gap(study["conditions"], a2_t1, a3_t1, sweep, pop_s),
        _p_values(study, study_rows, n_users, sweep),
    ])


def _who(sweep: SweepFacts, n_users: Any, n_trials: Any) -> str:
    """The sweep's operators are not the study's users: drawn how, how many trials each."""
    text = (f"**The sweep beside section 2.** The sweep's {sweep.n_operators} operators are not "
            f"section 2's {n_users} users: ")
    if not sweep.custom_operators:
        text += (
            "they are drawn from the same ranges (`vfkit.sim.operators.naive_profiles`'s, the sweep's "
            "default population) but are other individuals, "
        )
    else:
        text += f"the spec draws their {', '.join(sweep.custom_operators)} from its own distributions, "
    return text + (
        f"and each runs {sweep.trials} trial per condition at each design point (section 2: {n_trials} "
        "per user, the later ones with practice)"
        + (", with the same operator noise at every point" if sweep.common_random_numbers else "")
        + ". "
    )


def _population_means(pop_s: Mapping[str, float], pop_w: Mapping[str, float]) -> str:
    """The means of the parameters both populations have, study against sweep."""
    common = [k for k in pop_s if k in pop_w]
    if not common:
        return ""
    return (
        "Their means: "
        + "; ".join(f"{k} {pop_s[k]:.2f} {UNITS[k]} (section 2) vs {pop_w[k]:.2f} {UNITS[k]} (sweep)"
                    for k in common)
        + ". "
    )


def _error_gap(
    sc: Mapping[str, Any], a2_t1: float, a3_t1: float, sweep: SweepFacts, pop_s: Mapping[str, float]
) -> str:
    """The A3 (and A2) errors at the paper's values, sweep against study, and which operator
    parameters the sweep's errors go with."""
    err = sweep.error
    if not ("A3" in err and "A3" in sc):
        return ""
    m, lo, hi = err["A3"]
    text = (
        f"At the paper's values the sweep's A3 error is {fmt(m, 2)} mm [{fmt(lo, 2)}, {fmt(hi, 2)}] against "
        f"{fmt(sc['A3']['mean_error_mm'], 2)} mm in section 2 ({fmt(a3_t1, 2)} mm over trial 1 alone)"
    )
    if "A2" in err and "A2" in sc:
        text += (
            f"; A2: {fmt(err['A2'][0], 2)} against {fmt(sc['A2']['mean_error_mm'], 2)} mm "
            f"({fmt(a2_t1, 2)} mm over trial 1)"
        )
    text += ". The fixtures are the same code in both; the gap is who the operators are"
    return text + _correlations(sweep, pop_s) + ". "


def _correlations(sweep: SweepFacts, pop_s: Mapping[str, float]) -> str:
    """Across the sweep's operators, what their error goes with (|r| >= 0.3) and what not."""
    corr = sweep.corr or {}
    pop_w = sweep.population
    strong = {k: v for k, v in corr.items() if abs(v) >= 0.3}
    weak = {k: v for k, v in corr.items() if abs(v) < 0.3}
    cond = sweep.corr_condition
    if strong:
        weak_txt = " or ".join(f"{k} (r = {v:+.2f})" for k, v in weak.items())
        return (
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
    if corr:
        return (
            f": across the sweep's operators their {cond} error shows no clear relation to "
            + " or ".join(f"{k} (r = {v:+.2f})" for k, v in corr.items())
            + ", so the gap is the spread between two small samples of people"
        )
    return ""


def _p_values(
    study: Mapping[str, Any], study_rows: list[dict[str, Any]] | None, n_users: Any, sweep: SweepFacts
) -> str:
    """The study's A2-vs-A3 p (trials, and one value per user) against the sweep's (people)."""
    pair = sweep.pair
    w = study.get("wilcoxon", {}).get("A2-A3")
    if not (pair and w):
        return ""
    diff, p_person, n_person = (
        person_level_test(study_rows, "A2", "A3") if study_rows else (float("nan"), float("nan"), 0)
    )
    text = (
        f"A2 vs A3 on the error: section 2's p = {fmt_p(w['error_p'])} pairs its {w['pairs']} (user, trial) "
        f"trials, which are {n_users} people's repeated trials rather than {w['pairs']} independent "
        "people; "
    )
    if n_person:
        text += (
            f"with one value per user (the mean of their trials, as the sweep tests its operators) it is "
            f"p = {fmt_p(p_person)} for a mean A3 - A2 difference of {diff:+.3f} mm over {n_person} users. "
        )
    n80 = pair.get("n80")
    return text + (
        f"The sweep's p = {fmt_p(pair['p_all'])} tests {pair['operators']} operators' single trials, for a "
        f"difference of {pair['diff']:+.3f} mm [{pair['diff_low']:+.3f}, {pair['diff_high']:+.3f}]; its "
        "power analysis puts 80 % power at "
        + (f"n = {n80} operators" if n80 is not None else "more than 200 operators")
        + ". The two p-values answer different questions (these users' trials, the sweep's people) with "
        "different numbers of independent values; neither set of numbers was tuned to agree.\n"
    )
