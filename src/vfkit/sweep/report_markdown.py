"""report.md, one function per section, from the named record ``_ReportParts``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vfkit.sweep.report_data import _ci, _Data, _f2, _label, _n80, _p, anova_says_noise
from vfkit.sweep.stats import N_BOOT, N_POWER_REPS, POWER_METRICS, POWER_NS, POWER_PAIR, REPORT_METRICS


@dataclass(frozen=True)
class _ReportParts:
    """What report.md is written from: the trials and the analyses of ``write_report``."""

    data: _Data
    effects: Mapping[str, Any]  # parameter name -> its groups and each condition's metric intervals
    per_point: Mapping[str, Any]  # condition -> metric -> mean, low, high at each design point
    sensitivity: Mapping[str, Any]  # the indices of each condition and metric
    power: Mapping[str, Any] | None  # None without both conditions of POWER_PAIR
    front: Mapping[str, list[int]]  # condition -> the design points on its Pareto front
    figures: Mapping[str, str]  # figure key -> file name
    findings: list[str]


def _markdown(parts: _ReportParts) -> str:
    """report.md, one section after the other."""
    sections = (_md_header, _md_findings, _md_effects, _md_pareto, _md_sensitivity, _md_power, _md_methods)
    L: list[str] = []
    for section in sections:
        L.extend(section(parts))
    return "\n".join(L)


def _md_header(parts: _ReportParts) -> list[str]:
    """The title, the design and its parameters, the operators, the last run, the intervals."""
    d = parts.data
    s = d.spec
    L: list[str] = [f"# Sweep: {s['name']}", ""]
    L.append(
        f"{s['design']['kind'].capitalize()} design of {len(d.points)} points x {d.n_ops} simulated "
        "operators x "
        f"{len(d.conditions)} condition(s) ({', '.join(d.conditions)}) x {s['trials']} trial(s) = "
        f"{s['total_trials']} trials; seed {s['seed']}"
        + ("; common random numbers across design points" if s.get("common_random_numbers") else "")
        + (f"; simulated time limit {s['timeout_s']:g} s per trial" if s.get("timeout_s") else "")
        + f". Spec: {_spec_source(s['source'])}. Table: `trials.parquet` (also `trials.csv`), one row per "
        "trial."
    )
    L.append("")
    if d.params:
        L.append("| parameter | values |")
        L.append("| --- | --- |")
        for p in d.params:
            v = ", ".join(_label(x) for x in p["values"]) if p["values"] is not None else p["dist"]
            L.append(f"| `{p['name']}` | {v} |")
        L.append("")
    L.append("Operators: " + "; ".join(f"{k} {v}" for k, v in s["operators"].items() if k != "n") + ".")
    L.append("")
    if d.run:
        r = d.run
        rate = r.get("trial_rate_per_s")
        rate_txt = f"{rate:.2f} trials/s" if isinstance(rate, (int, float)) and math.isfinite(rate) else "n/a"
        L.append(
            f"Last run: engine {r.get('engine')}, {r.get('jobs')} job(s); ran {r.get('ran')} trials "
            f"({r.get('resumed')} resumed from an earlier run) in {r.get('wall_s', float('nan')):.0f} s wall "
            f"({rate_txt})."
        )
        L.append("")
    L.append(
        "Every interval is a 95 % percentile bootstrap interval that resamples operators "
        f"({N_BOOT} resamples), not trials."
    )
    L.append("")
    return L


def _md_findings(parts: _ReportParts) -> list[str]:
    """The findings and the figure of the means at each design point."""
    figs = parts.figures
    findings = parts.findings
    L: list[str] = []
    L.append("## Findings")
    L.append("")
    L.extend(f"- {x}" for x in findings)
    L.append("")
    if "grid" in figs:
        L.append(f"![means at each design point]({figs['grid']})")
        L.append("")
    return L


def _md_effects(parts: _ReportParts) -> list[str]:
    """Each parameter's effect: a table of intervals per value and its figure."""
    d = parts.data
    eff = parts.effects
    figs = parts.figures
    L: list[str] = []
    L.append("## Effect of each parameter")
    L.append("")
    for name, e in eff.items():
        L.append(f"### `{name}`")
        L.append("")
        hdr = ["value"] + [f"{c} {lab} ({u})" for c in d.conditions for _, lab, u in REPORT_METRICS]
        L.append("| " + " | ".join(hdr) + " |")
        L.append("|" + " --- |" * len(hdr))
        for gi, g in enumerate(e["groups"]):
            x = e["x"][gi] if e["x"] is not None and d.kind == "random" else None
            cells = [g if x is None else f"bin {g} (about {x:g})"]
            for c in d.conditions:
                for metric, _, _ in REPORT_METRICS:
                    r = e["metrics"][metric][c]
                    cells.append(_ci(r["mean"][gi], r["low"][gi], r["high"][gi]))
            L.append("| " + " | ".join(str(x) for x in cells) + " |")
        L.append("")
        L.append(f"![{name}]({figs['effect:' + name]})")
        L.append("")
    return L


def _md_pareto(parts: _ReportParts) -> list[str]:
    """Error against completion time: each design point and whether it is on the front."""
    d = parts.data
    pp = parts.per_point
    front = parts.front
    figs = parts.figures
    L: list[str] = []
    L.append("## Error against time: the Pareto front")
    L.append("")
    L.append(
        "Each design point's mean error and mean completion time (over operators; a trial that did not "
        "complete is left out of the time). A point is on the front when no other point of the same "
        "condition has both a lower error and a lower time."
    )
    L.append("")
    L.append("| condition | point | error (mm) | time (s) | completed | front |")
    L.append("| --- | --- | --- | --- | --- | --- |")
    done = np.asarray([bool(x) for x in d.t["completed"]])
    for c in d.conditions:
        e = pp[c]["mean_error_mm"]
        t = pp[c]["completion_time_s"]
        for i in range(len(d.points)):
            m = (d.cond == c) & (d.point == i)
            share = f"{done[m].mean() * 100:.0f} %" if m.any() else "n/a"
            L.append(
                f"| {c} | {d.point_label(i)} | {_ci(e['mean'][i], e['low'][i], e['high'][i])} | "
                f"{_ci(t['mean'][i], t['low'][i], t['high'][i])} | {share} | "
                f"{'yes' if i in front[c] else ''} |"
            )
    L.append("")
    L.append(f"![Pareto front]({figs['pareto']})")
    L.append("")
    return L


def _md_sensitivity(parts: _ReportParts) -> list[str]:
    """Which parameters matter: Sobol indices on a grid, regression coefficients otherwise."""
    d = parts.data
    sens = parts.sensitivity
    figs = parts.figures
    L: list[str] = []
    L.append("## Which parameters matter")
    L.append("")
    if not sens.get("conditions"):
        L.append("The design has no parameter (or none with numeric values).")
    elif d.kind == "grid":
        L.append(
            "First-order Sobol indices S1 = Var(E[Y | x_i]) / Var(Y) and total indices ST = 1 - Var(E[Y | "
            "x_~i]) / Var(Y), "
            "computed exactly from the grid of design-point means Y (the ANOVA decomposition of the full "
            "factorial, "
            "every grid value weighted equally), with bootstrap intervals over operators. ST - S1 is the "
            "part of "
            "x_i's effect that comes through interactions. Whether the points differ beyond noise at all: "
            "the two-way ANOVA (operators x points, no replication; the same operators at every point) "
            "F = MS_points / MS_residual and its p-value; the noise ratio 1 / F is the variance between "
            "point means that the operator x point noise alone would give, over the variance seen (a "
            "ratio, not a share: about 1 or more when the points differ no more than noise would make "
            "them). With p >= 0.05 the points are not distinguishable from noise and the indices only "
            "split that noise between the parameters: such rows are marked *noise*."
        )
        L.append("")
        names = [p["name"] for p in d.params]
        L.append(
            "| condition | metric | "
            + " | ".join(f"S1 {n}" for n in names)
            + " | "
            + " | ".join(f"ST {n}" for n in names)
            + " | noise ratio 1/F | ANOVA p |"
        )
        L.append("|" + " --- |" * (4 + 2 * len(names)))
        for c in d.conditions:
            for metric, label, _ in REPORT_METRICS:
                r = sens["conditions"][c][metric]
                if "S1_low" not in r:
                    L.append(f"| {c} | {label} | " + " | ".join(["n/a"] * (2 * len(names) + 2)) + " |")
                    continue
                s1 = [_ci(r["S1"][i], r["S1_low"][i], r["S1_high"][i]) for i in range(len(names))]
                st = [_ci(r["ST"][i], r["ST_low"][i], r["ST_high"][i]) for i in range(len(names))]
                L.append(
                    f"| {c} | {label} | "
                    + " | ".join(s1 + st)
                    + f" | {_f2(r['noise_ratio'])} | {_p(r.get('anova_p', math.nan))}"
                    + (" (*noise*)" if anova_says_noise(r) else "") + " |"
                )
    else:
        L.append(
            "Standardized regression coefficients: the design-point means Y regressed linearly on the design "
            "values, "
            "both standardized (SRC_i = b_i sd(x_i) / sd(Y)); for independent inputs SRC_i^2 is the share of "
            "Var(Y) "
            "that x_i explains linearly and R^2 says how much a linear model explains at all. Bootstrap "
            "intervals over operators."
        )
        L.append("")
        names = sens.get("parameters", [])
        L.append("| condition | metric | " + " | ".join(f"SRC {n}" for n in names) + " | R^2 |")
        L.append("|" + " --- |" * (3 + len(names)))
        for c in d.conditions:
            for metric, label, _ in REPORT_METRICS:
                r = sens["conditions"][c][metric]
                if "SRC_low" not in r:
                    L.append(f"| {c} | {label} | " + " | ".join(["n/a"] * (len(names) + 1)) + " |")
                    continue
                v = [_ci(r["SRC"][i], r["SRC_low"][i], r["SRC_high"][i]) for i in range(len(names))]
                L.append(f"| {c} | {label} | " + " | ".join(v) + f" | {r['R2']:.2f} |")
    L.append("")
    if "sensitivity" in figs:
        L.append(f"![sensitivity]({figs['sensitivity']})")
        L.append("")
    return L


def _md_power(parts: _ReportParts) -> list[str]:
    """Power of the study test for POWER_PAIR: the operators needed at each design point."""
    d = parts.data
    pw = parts.power
    figs = parts.figures
    L: list[str] = []
    L.append(f"## Power: how many operators for {POWER_PAIR[0]} vs {POWER_PAIR[1]}")
    L.append("")
    if pw is None:
        L.append(f"Needs both {POWER_PAIR[0]} and {POWER_PAIR[1]} among the conditions.")
    else:
        a, b = pw["pair"]
        L.append(
            f"The study's test: a two-sided paired Wilcoxon signed-rank test of {a} against {b} on "
            "per-operator means "
            "(over the operator's trials at that design point), significant at p < 0.05. Power with n "
            "operators: the share of "
            f"{N_POWER_REPS} resamples of n operators (with replacement, from the sweep's {d.n_ops}) in "
            "which the test "
            f"is significant; n80 is the smallest n tried ({', '.join(map(str, POWER_NS))}) with power >= "
            "0.8. Beyond "
            f"{d.n_ops} this extrapolates from the sweep's operators."
        )
        L.append("")
        L.append(f"| point | error: {b} - {a} (mm) | p (all) | n80 | time: {b} - {a} (s) | p (all) | n80 |")
        L.append("| --- | --- | --- | --- | --- | --- | --- |")
        for row in pw["points"]:
            cells = [d.point_label(row["point"]) + (" (paper)" if row["point"] == d.nominal else "")]
            for _, short in POWER_METRICS:
                r = row[short]
                cells += [_ci(r["diff"], r["diff_low"], r["diff_high"], 3), _p(r["p_all"]), _n80(r["n80"])]
            L.append("| " + " | ".join(cells) + " |")
        if pw.get("pooled"):
            cells = [f"pooled: each operator's mean over all {len(d.points)} points"]
            for _, short in POWER_METRICS:
                r = pw["pooled"][short]
                cells += [_ci(r["diff"], r["diff_low"], r["diff_high"], 3), _p(r["p_all"]), _n80(r["n80"])]
            L.append("| " + " | ".join(cells) + " |")
        L.append("")
        L.append(f"![power]({figs['power']})")
    L.append("")
    return L


def _md_methods(parts: _ReportParts) -> list[str]:
    """How the operators and the intervals were made."""
    L: list[str] = []
    L.append("## Methods")
    L.append("")
    L.append(
        "Each operator is a simulated person (vfkit.sim.operators) with parameters drawn from the spec's "
        "distributions; "
        "every operator runs every condition at every design point (a session per point, conditions in a "
        "Williams "
        "Latin-square order as in `vfkit study`). Means are first taken per operator (over their trials), "
        "then over "
        "operators; intervals resample operators with replacement. Completion time averages the trials that "
        "completed "
        "two loops. See docs/sweep.md."
    )
    L.append("")
    return L


def _spec_source(source: str) -> str:
    """The spec's name for the report: its file, or what gave it as a dict."""
    if source == "spec":
        return "given as a dict to `vfkit.sweep.run_sweep` (no file); written out in full in `sweep.json`"
    if source.endswith(".toml"):
        return f"`{source}` (also written out in full in `sweep.json`)"
    return f"{source} (written out in full in `sweep.json`)"
