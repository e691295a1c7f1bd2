"""report.md of ``vfkit reproduce``, one function per section, from the named record
``ReportParts``. Sections are numbered in order; each says which simulated operators it uses.
The discussion (section 5) is ``report_discussion``'s, the sweep beside the study
``report_sweep``'s."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from vfkit.experiments.report_data import PAPER_WHY_VFI_KAPOOR_MM, ReportParts, fmt, fmt_p
from vfkit.experiments.report_discussion import discussion
from vfkit.experiments.report_sweep import sweep_part
from vfkit.experiments.servo import servo_section
from vfkit.studyformat import PAPER_TABLE_II, PAPER_TABLE_III

STUDY_CONDITIONS = ("A1", "A2", "A3")
GROUPS = ("expert", "intermediate", "total")


def render(parts: ReportParts) -> str:
    """report.md from the parts' summaries, one section after the other."""
    sections = (_header, _why_vfi, _study, _experiment, _readings, _discussion, _beyond)
    lines: list[str] = []
    for section in sections:
        lines.extend(section(parts))
    return "\n".join(lines) + "\n"


def _header(parts: ReportParts) -> list[str]:
    """The title, what the numbers are, and how long the run took."""
    t = parts.timings
    return [
        "# vfkit reproduction of Marinho, Ishida et al., RA-L 2020\n",
        "Everything below was computed by `vfkit reproduce` on this machine: the same VFI controller "
        "(vfkit core) driven by simulated operators (`vfkit.sim.operators`) through two simulated masters "
        "(`vfkit.teleop`). Simulated people are not the paper's people: absolute times and errors depend on "
        "the operator model's parameters (documented in docs/operators.md); what the simulation "
        "can test is the *effect of the fixtures* with the same operator model in every condition.\n",
        f"Wall time: {t['total_s']:.0f} s with --jobs {t['jobs']} "
        f"(why-vfi {t['why_vfi_s']:.0f} s, study {t['study_s']:.0f} s, "
        f"experiment {t['experiment_s']:.0f} s, ablations {t['ablations_s']:.0f} s"
        + (f", reactive study {t['study_reactive_s']:.0f} s" if "study_reactive_s" in t else "")
        + (f", sweep {t['sweep_s']:.0f} s" if "sweep_s" in t else "")
        + "). "
        f"Median real-time factor of a study trial (simulated s per wall s, 1 ms step, "
        f"{t['jobs']} processes): {parts.study.get('real_time_factor_median', float('nan')):.2f}.\n",
    ]


def _why_vfi(parts: ReportParts) -> list[str]:
    """Section 1: the tooltip on a moving plane, VFI against Kapoor's method."""
    lines = [
        "## 1. Why VFI: a tooltip on a moving plane (paper Section III, Fig. 3)\n",
        "![why-vfi](why_vfi/why_vfi.png)\n",
        "| method | eta_d | start [mm] | max abs distance after 10 s [mm] "
        "| analytic Kapoor lag [mm] | paper |",
        "|---|---|---|---|---|---|",
    ]
    for key, name in (
        ("vfi", "VFI (residual)"),
        ("kapoor", "Kapoor"),
        ("vfi_eta_d_1", "VFI (residual)"),
        ("kapoor_eta_d_1", "Kapoor"),
    ):
        s = parts.why_vfi[key]
        paper = "converges" if key.startswith("vfi") else f"up to {PAPER_WHY_VFI_KAPOOR_MM} mm"
        lines.append(
            f"| {name} | {s['eta_d']:g} | {s['initial_distance_mm']:.1f} | "
            f"{s['max_abs_distance_mm_after_10s']:.4g} | {s['analytic_kapoor_lag_mm']:.3f} | {paper} |"
        )
    lines.append(
        "\nAgrees qualitatively: with the residual the distance obeys d_dot = -eta_d d and then stays on the "
        "moving plane (to the 1 ms step); without it the tooltip lags by A w / sqrt(eta_d^2 + w^2). At the "
        "table's eta_d = 30 that lag is only 0.21 mm; the paper's 5.27 mm matches eta_d of about 1 "
        "(5.32 mm), "
        "so the paper's figure was most likely made with a lower gain than its table. Both are shown.\n"
    )
    return lines


def _study(parts: ReportParts) -> list[str]:
    """Section 2: the simulation study beside the paper's Table II, its tests and figures."""
    conds = parts.study["conditions"]
    design = parts.study.get("design", {})
    n_users, n_trials = parts.n_users, int(design.get("trials", 5))
    lines = [
        "## 2. Simulation study, naive users (paper Table II)\n",
        f"Operators: {n_users} simulated naive users "
        f"(`naive_profiles({n_users}, seed={design.get('seed', 0)})`, "
        f"docs/operators.md; {design.get('operator_model', 'paced')} model) x {n_trials} trials x "
        f"{'/'.join(conds)}, replicated balanced Latin squares (Williams). "
        + conditions_line(design, conds)
        + "\n",
        "| | paper A1 | paper A2 | paper A3 | vfkit A1 | vfkit A2 | vfkit A3 |",
        "|---|---|---|---|---|---|---|",
        _study_row("| Median time [s] | " + _paper_cells("median_time_s", 2), conds,
                   lambda d: fmt(d["median_time_s"])),
        _study_row("| Mean error [mm] | " + _paper_cells("mean_error_mm", 3), conds,
                   lambda d: fmt(d["mean_error_mm"], 3)),
        _study_row("| Shaft-shaft collisions (events / trials with any) | yes | none | none | ", conds,
                   lambda d: f"{d['shaft_collisions']} / {d['trials_with_shaft_collision']}"),
        _study_row("| Instrument-anatomy contacts (events / trials with any) | not in the paper | | | ",
                   conds,
                   lambda d: f"{d['anatomy_collisions']} / {d.get('trials_with_anatomy_collision', 'n/a')}"),
        _study_row("| Min shaft centre-line distance [mm] | | | | ", conds,
                   lambda d: fmt(d["min_shaft_distance_mm"])),
        _study_row("| Max entry-sphere distance [mm] (bound 2.5) | | | | ", conds,
                   lambda d: fmt(d["max_rcm_distance_mm"], 3)),
        _study_row("| Mean / peak force, right master [N] | | | | ", conds,
                   lambda d: f"{d['mean_force_n']:.3f} / {d['peak_force_n']:.2f}"),
        _study_row("| Completed trials | | | | ", conds, lambda d: f"{d['completed']}/{d['trials']}"),
        "\nWilcoxon signed-rank (two-tailed, paired by user and trial):\n",
        "| pair | time p | error p | paper |",
        "|---|---|---|---|",
    ]
    paper_p = {"A1-A2": "time p < 0.05", "A1-A3": "time p < 0.05", "A2-A3": "no time difference"}
    for k, v in parts.study["wilcoxon"].items():
        lines.append(f"| {k} | {fmt_p(v['time_p'])} | {fmt_p(v['error_p'])} | {paper_p.get(k, '')} |")
    lines.append("\n![force and shaft distance](study/force_shaft_distance.png)\n")
    lines.append("\n![R2's tooltip about R1's shaft, with the guide cylinder](study/loop_paths.png)\n")
    if parts.study_rows:
        lines.append(loop_paths_caption(parts.study_rows, list(conds)) + "\n")
    lines.append("![distributions](study/distributions.png)\n")
    return lines


def _paper_cells(key: str, nd: int) -> str:
    """The paper's A1, A2, A3 of Table II's ``key`` as table cells, up to vfkit's."""
    return " | ".join(f"{getattr(PAPER_TABLE_II[c], key):.{nd}f}" for c in STUDY_CONDITIONS) + " | "


def _study_row(head: str, conds: Mapping[str, Any], cell: Callable[[Mapping[str, Any]], str]) -> str:
    """A row of section 2's table: ``head`` (its name and the paper's cells), then vfkit's
    A1, A2, A3."""
    return head + " | ".join(cell(conds[c]) for c in STUDY_CONDITIONS) + " |"


def _experiment(parts: ReportParts) -> list[str]:
    """Section 3: the surgeon profiles beside the paper's Table III, their tests and figures."""
    ex = parts.experiment
    design = ex.get("design", {})
    prof = ex["profiles"]
    ours = {"expert": prof["expert"]["conditions"], "intermediate": prof["intermediate"]["conditions"],
            "total": ex["conditions"]}
    lines = [
        "## 3. Experiment, surgeon profiles (paper Table III)\n",
        f"Operators: the {' and '.join(design.get('profiles', ['expert', 'intermediate']))} surgeon profiles "
        "(fixed parameters, docs/operators.md; not section 2's users), "
        f"{design.get('trials', 5)} trials per condition each in a random order. "
        + conditions_line(design, ex["conditions"])
        + "\n",
        "| | Expert B1 | Expert B2 | Intermediate B1 | Intermediate B2 | Total B1 | Total B2 |",
        "|---|---|---|---|---|---|---|",
    ]
    cells = [(g, c) for g in GROUPS for c in ("B1", "B2")]
    for label, key, nd in (("Median time [s]", "median_time_s", 1), ("Mean error [mm]", "mean_error_mm", 2)):
        lines.append(f"| paper: {label} | " + " | ".join(
            f"{getattr(PAPER_TABLE_III[g][c], key):.{nd}f}" for g, c in cells) + " |")
        lines.append(f"| vfkit: {label} | " + " | ".join(fmt(ours[g][c][key], nd) for g, c in cells) + " |")
    lines.append("| vfkit: shaft collisions | " + " | ".join(
        str(ours[g][c]["shaft_collisions"]) for g, c in cells) + " |")

    def red(g: str) -> str:
        a, b = ours[g]["B1"]["mean_error_mm"], ours[g]["B2"]["mean_error_mm"]
        return f"{100 * (b - a) / a:+.0f}%" if a and np.isfinite(a) and np.isfinite(b) else "n/a"

    lines.append(
        f"\nError change B1 -> B2: expert {red('expert')} (paper -33%), intermediate "
        f"{red('intermediate')} (paper -11%), total {red('total')} (paper -23%)."
    )
    lines.append(
        "Wilcoxon B1-B2 (paired by trial): "
        + ", ".join(
            f"{g}: time p = {fmt_p(prof[g]['wilcoxon']['B1-B2']['time_p'])}, error p = "
            f"{fmt_p(prof[g]['wilcoxon']['B1-B2']['error_p'])}"
            for g in ("expert", "intermediate")
        )
        + f"; total: time p = {fmt_p(ex['wilcoxon']['B1-B2']['time_p'])}, error p = "
        f"{fmt_p(ex['wilcoxon']['B1-B2']['error_p'])}.\n"
    )
    lines.append("![experiment](experiment/force_shaft_distance.png)\n")
    lines.append("![experiment loop paths](experiment/loop_paths.png)\n")
    lines.append("![experiment distributions](experiment/distributions.png)\n")
    return lines


def a3_trial1_error(parts: ReportParts) -> float:
    """The mean error of the study's A3 trial 1 over its users (NaN without them)."""
    rows = parts.a3_trial1.values()
    return float(np.mean([r["mean_error_mm"] for r in rows])) if parts.a3_trial1 else float("nan")


def _readings(parts: ReportParts) -> list[str]:
    """Section 4: A3 with the damping read literally, and without the master's guidance force."""
    rows = parts.a3_trial1.values()
    a3_time = np.median([r["completion_time_s"] for r in rows]) if parts.a3_trial1 else float("nan")
    lines = [
        "## 4. Readings and contributions (docs/controller.md, discrete time)\n",
        f"Operators: trial 1 of each of section 2's {parts.n_users} naive users in A3, same operator "
        "seeds:\n",
        "| A3 variant | median time [s] | mean error [mm] | shaft collisions | mean / peak force [N] |",
        "|---|---|---|---|---|",
        f"| damping weighted with tracking (default, study) | {fmt(a3_time)} | "
        f"{fmt(a3_trial1_error(parts), 3)} | "
        f"{int(sum(r['shaft_collisions'] for r in rows))} | "
        f"{np.mean([r['mean_force_n'] for r in rows]):.3f} / "
        f"{max(r['peak_force_n'] for r in rows):.2f} |",
    ]
    for key, name in (
        ("A3_literal", "damping read literally (full-weight f_Lambda)"),
        ("A3_no_force_guidance", "no guidance force on the masters (slave-side TGC only)"),
    ):
        c = parts.ablations["conditions"][key]
        lines.append(
            f"| {name} | {fmt(c['median_time_s'])} | {fmt(c['mean_error_mm'], 3)} | "
            f"{c['shaft_collisions']} | "
            f"{c['mean_force_n']:.3f} / {c['peak_force_n']:.2f} |"
        )
    return lines


def _discussion(parts: ReportParts) -> list[str]:
    """Section 5 (``report_discussion``)."""
    return [discussion(study=parts.study, experiment=parts.experiment, ablations=parts.ablations,
                       a3_err=a3_trial1_error(parts))]


def _beyond(parts: ReportParts) -> list[str]:
    """Section 6, when there is anything beyond the paper: the reactive operators, the sweep
    (set beside the study) and the servo table."""
    lines: list[str] = []
    if parts.reactive is not None or parts.sweep_md or parts.servo is not None:
        lines.append("## 6. Beyond the paper\n")
    if parts.reactive is not None:
        lines.extend(reactive_section(parts.study["conditions"], parts.reactive["conditions"],
                                      n_users=parts.n_users))
    if parts.sweep_md:
        lines.extend(sweep_part(parts, a3_trial1_error(parts)))
    if parts.servo is not None:
        lines.extend(servo_section(dict(parts.servo)))
    return lines


def conditions_line(design: Mapping[str, Any], conds: Any) -> str:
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


def reactive_section(paced: Mapping[str, Any], reactive: Mapping[str, Any], *, n_users: int = 6) -> list[str]:
    """The study under both operator models, side by side with the paper (docs/operators.md)."""
    lines = [
        "### The study with operators who react to what they feel\n",
        f"Operators: the same {n_users} naive users, seeds and Latin squares as section 2, with the second "
        "operator model "
        "(`--operator-model reactive`, docs/operators.md): their pace slows with the clearance they see "
        "to the other shaft (steering law) and with force that resists their motion above the detection "
        "threshold, and their drift shrinks when they are slower (signal-dependent noise). Its parameters "
        "come from the cited literature and were fixed before it was run; none was tuned to the paper.\n",
        "| | paper A1 | paper A2 | paper A3 | paced A1 | paced A2 | paced A3 "
        "| reactive A1 | reactive A2 | reactive A3 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, nd, name in (("median_time_s", 2, "Median time [s]"), ("mean_error_mm", 3, "Mean error [mm]")):
        lines.append(
            f"| {name} | "
            + " | ".join(f"{getattr(PAPER_TABLE_II[c], key):.{nd}f}" for c in STUDY_CONDITIONS)
            + " | " + " | ".join(fmt(paced[c][key], nd) for c in STUDY_CONDITIONS)
            + " | " + " | ".join(fmt(reactive[c][key], nd) for c in STUDY_CONDITIONS) + " |"
        )
    lines.append("")
    lines.append(_reactive_verdict(paced, reactive))
    return lines


def _change(d: Mapping[str, Any], key: str, a: str = "A1", b: str = "A2") -> float:
    """The change of ``key`` from condition a to b, in percent."""
    return 100.0 * (d[b][key] - d[a][key]) / d[a][key]


def _reactive_verdict(paced: Mapping[str, Any], reactive: Mapping[str, Any]) -> str:
    """Whether the fixtures' time cost and error drop (A1 -> A2) emerge with the reactive model."""
    paper = {c: v._asdict() for c, v in PAPER_TABLE_II.items()}
    paper_t, paper_e = _change(paper, "median_time_s"), _change(paper, "mean_error_mm")
    pt, rt = _change(paced, "median_time_s"), _change(reactive, "median_time_s")
    pe, re_ = _change(paced, "mean_error_mm"), _change(reactive, "mean_error_mm")
    text = (
        f"A1 -> A2 time: paper {paper_t:+.0f}%, paced {pt:+.0f}%, reactive {rt:+.0f}%. "
        f"A1 -> A2 error: paper {paper_e:+.0f}%, paced {pe:+.0f}%, reactive {re_:+.0f}%. "
    )
    if rt > 0.5 * paper_t and re_ < 0.5 * paper_e:
        return "The reactive model reproduces both effects.\n"  # the report has always said only this here
    return (
        text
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
    )
