"""The sweep report: DIR/report.md, its figures and DIR/summary.json (docs/sweep.md, "The
report"). The methods are in ``vfkit.sweep.stats`` (and handed on here), the figures in
``vfkit.sweep.report_figures``, report.md's sections in ``vfkit.sweep.report_markdown``."""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.fileio import write_json, write_text
from vfkit.sweep.report_data import _ci, _Data, _f2, _label, _n80_text, _p, anova_says_noise
from vfkit.sweep.report_figures import _fig_effect, _fig_heatmap, _fig_pareto, _fig_power, _fig_sensitivity
from vfkit.sweep.report_markdown import (
    _markdown,
    _ReportParts,
    _spec_source,  # noqa: F401 - handed on (tests read it here)
)
from vfkit.sweep.stats import (  # noqa: F401 - the methods, handed on as before they had a module
    LEVEL,
    N_BOOT,
    N_POWER_REPS,
    POWER_METRICS,
    POWER_NS,
    POWER_PAIR,
    REPORT_METRICS,
    bootstrap_indices,
    bootstrap_mean_ci,
    n_for_power,
    operator_means,
    pareto_mask,
    points_anova,
    power_curve,
    sobol_from_grid,
    sobol_grid,
    src_from_points,
    src_indices,
)


def _effects(d: _Data) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pi, par in enumerate(d.params):
        groups, order, xs = d.groups_of(par)
        res: dict[str, Any] = {"groups": [_label(g) for g in order], "x": xs, "metrics": {}}
        for metric, _, _ in REPORT_METRICS:
            res["metrics"][metric] = {}
            for c in d.conditions:
                est, lo, hi = bootstrap_mean_ci(d.M(metric, c, groups, order), seed=pi)
                res["metrics"][metric][c] = {"mean": est.tolist(), "low": lo.tolist(), "high": hi.tolist()}
        comp = {}
        for c in d.conditions:
            mask = d.cond == c
            done = np.asarray(d.t["completed"], dtype=object)
            comp[c] = [
                float(
                    np.mean(
                        [float(bool(x)) for x, gg, m in zip(done, groups, mask) if m and gg == g]
                        or [math.nan]
                    )
                )
                for g in order
            ]
        res["completed_share"] = comp
        out[par["name"]] = res
    return out


def _per_point(d: _Data) -> dict[str, Any]:
    """Per condition and metric: the mean over operators at each design point with its interval."""
    order = list(range(len(d.points)))
    out: dict[str, Any] = {}
    for c in d.conditions:
        out[c] = {}
        for metric, _, _ in REPORT_METRICS:
            M = d.M(metric, c, list(d.point), order)
            est, lo, hi = bootstrap_mean_ci(M, seed=7)
            out[c][metric] = {"mean": est.tolist(), "low": lo.tolist(), "high": hi.tolist(), "M": M}
    return out


def _sensitivity(d: _Data, pp: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"method": None, "conditions": {}}
    if not d.params:
        return out
    if d.kind == "grid":
        out["method"] = "first-order and total Sobol indices from the grid means"
        shape = [len(p["values"]) for p in d.params]
        for c in d.conditions:
            out["conditions"][c] = {
                m: sobol_grid(pp[c][m]["M"], shape, seed=11) for m, _, _ in REPORT_METRICS
            }
    else:
        out["method"] = "standardized regression coefficients (SRC) of the design-point means"
        num = [p for p in d.params if p.get("numeric", True)]
        out["parameters"] = [p["name"] for p in num]
        if not num:
            return out
        X = np.array([[float(d.points[i]["values"][p["name"]]) for p in num] for i in range(len(d.points))])
        for c in d.conditions:
            out["conditions"][c] = {m: src_indices(pp[c][m]["M"], X, seed=11) for m, _, _ in REPORT_METRICS}
    return out


def _pair_test(xa: np.ndarray, xb: np.ndarray, seed: int) -> dict[str, Any]:
    """b - a per operator: the mean difference (bootstrap interval), the study's test with
    every operator, and the power curve."""
    from scipy.stats import wilcoxon

    ok = np.isfinite(xa) & np.isfinite(xb)
    diff = xb[ok] - xa[ok]
    nan = np.array([math.nan])
    est, lo, hi = bootstrap_mean_ci(diff[:, None], seed=13) if ok.sum() else (nan, nan, nan)
    p = math.nan
    if ok.sum() >= 2 and np.any(diff != 0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = float(wilcoxon(xa[ok], xb[ok]).pvalue)
    curve = power_curve(xa[ok], xb[ok], seed=seed)
    return {
        "diff": float(est[0]),
        "diff_low": float(lo[0]),
        "diff_high": float(hi[0]),
        "p_all": p,
        "operators": int(ok.sum()),
        "curve": curve,
        "n80": n_for_power(curve),
    }


def _power(d: _Data, pp: Mapping[str, Any]) -> dict[str, Any] | None:
    """A2 vs A3 at each design point, and pooled (each operator's mean over every point)."""
    a, b = POWER_PAIR
    if a not in d.conditions or b not in d.conditions:
        return None
    out: dict[str, Any] = {"pair": [a, b], "ns": list(POWER_NS), "points": []}
    for i in range(len(d.points)):
        row: dict[str, Any] = {"point": i}
        for metric, short in POWER_METRICS:
            row[short] = _pair_test(pp[a][metric]["M"][:, i], pp[b][metric]["M"][:, i], 17 + i)
        out["points"].append(row)
    if len(d.points) > 1:
        pooled: dict[str, Any] = {"point": None}
        every = ["all"] * len(d.point)
        for metric, short in POWER_METRICS:
            xa = d.M(metric, a, every, ["all"])[:, 0]
            xb = d.M(metric, b, every, ["all"])[:, 0]
            pooled[short] = _pair_test(xa, xb, 16)
        out["pooled"] = pooled
    return out


def _pareto(d: _Data, pp: Mapping[str, Any]) -> dict[str, Any]:
    out = {}
    for c in d.conditions:
        e = pp[c]["mean_error_mm"]["mean"]
        t = pp[c]["completion_time_s"]["mean"]
        out[c] = [int(i) for i in np.flatnonzero(pareto_mask(e, t))]
    return out


def _findings(
    d: _Data,
    pp: Mapping[str, Any],
    sens: Mapping[str, Any],
    pw: Mapping[str, Any] | None,
    front: Mapping[str, list[int]],
) -> list[str]:
    lines = []
    c = d.primary
    for metric, label, unit in REPORT_METRICS[:2]:
        r = pp[c][metric]
        m = np.asarray(r["mean"], dtype=float)
        if not np.isfinite(m).any() or len(m) < 2:
            continue
        ib, iw = int(np.nanargmin(m)), int(np.nanargmax(m))
        s = (
            f"{c}, {label}: lowest at {d.point_label(ib)}: {_ci(m[ib], r['low'][ib], r['high'][ib])} {unit}; "
            f"highest at {d.point_label(iw)}: {_ci(m[iw], r['low'][iw], r['high'][iw])} {unit}"
        )
        if d.nominal is not None:
            n = d.nominal
            s += (
                f"; at the paper's values ({d.point_label(n)}): {_ci(m[n], r['low'][n], r['high'][n])} {unit}"
            )
        lines.append(s + ".")
    if sens.get("conditions"):
        names = [p["name"] for p in d.params] if d.kind == "grid" else sens.get("parameters", [])
        key = "S1" if d.kind == "grid" else "SRC"
        for metric, label, _ in REPORT_METRICS:
            r = sens["conditions"][c][metric]
            v = np.asarray(r[key], dtype=float)
            if not names or not np.isfinite(v).any():
                continue
            i = int(np.nanargmax(np.abs(v)))
            ci = _ci(v[i], r[key + "_low"][i], r[key + "_high"][i])
            lines.append(sensitivity_finding(c, label, names[i], key, ci, r, grid=d.kind == "grid",
                                             only=len(names) == 1))
    if front.get(c):
        lines.append(
            f"{c}: Pareto front of error against time: " + "; ".join(d.point_label(i) for i in front[c]) + "."
        )
    if pw is not None:
        a, b = pw["pair"]
        for _, short in POWER_METRICS:
            ns = [row[short]["n80"] for row in pw["points"]]
            txt = []
            if d.nominal is not None:
                r = pw["points"][d.nominal][short]
                txt.append(
                    f"at the paper's values {_n80_text(r['n80'])} (difference {b} - {a} "
                    f"{_ci(r['diff'], r['diff_low'], r['diff_high'], 3)}, p = {_p(r['p_all'])} with all "
                    f"{r['operators']})"
                )
            if pw.get("pooled"):
                r = pw["pooled"][short]
                txt.append(
                    f"pooled over the {len(d.points)} points (each operator's mean over them) difference "
                    f"{_ci(r['diff'], r['diff_low'], r['diff_high'], 3)}, p = {_p(r['p_all'])} with "
                    f"{r['operators']} operators, {_n80_text(r['n80'])}"
                )
            found = [n for n in ns if n is not None]
            rng = f"{min(found)} to {max(found)}" if found else "none"
            txt.append(
                f"{len(found)} of {len(ns)} design points reach 80 % power within {POWER_NS[-1]} operators "
                f"(n from {rng})"
            )
            lines.append(f"{a} vs {b}, {short}: " + "; ".join(txt) + ".")
    failed = int(sum(1 for e in d.t["error"] if e))
    timeouts = int(sum(1 for x in d.t["completed"] if x is False))
    lines.append(
        f"{len(d.t['condition'])} trials: {timeouts} did not complete two loops in time, {failed} raised an "
        "error."
    )
    return lines


def sensitivity_finding(
    c: str, label: str, name: str, key: str, ci: str, r: Mapping[str, Any], *, grid: bool, only: bool
) -> str:
    """One finding on which parameter matters, worded by the ANOVA for a grid: a parameter
    "matters most" only when the points differ beyond the operators' noise."""
    if not grid:
        return (
            f"{c}, {label}: {name} has the largest standardized regression coefficient ({key} {ci}"
            + (", the only parameter" if only else "")
            + f"; R^2 {r['R2']:.2f})."
        )
    pa = r.get("anova_p", math.nan)
    ratio = r.get("noise_ratio", math.nan)
    if anova_says_noise(r):
        return (
            f"{c}, {label}: the design points do not differ beyond the operators' noise (ANOVA p = "
            f"{_p(pa)}; noise ratio 1/F = {_f2(ratio)}), so no parameter can be said to matter; the "
            f"Sobol indices (largest: {name}, {key} {ci}) then only split that noise."
        )
    return (
        f"{c}, {label}: {name} matters most ({key} {ci}" + (", the only parameter" if only else "")
        + f"; the design points differ beyond the operators' noise: ANOVA p = {_p(pa)}, noise ratio "
        f"1/F = {_f2(ratio)})."
    )


def render_report(out: str | Path) -> dict[str, Any]:
    """Write ``out``/report.md, its figures and summary.json from the sweep's table."""
    out = Path(out)
    d = _Data(out)
    eff = _effects(d)
    pp = _per_point(d)
    sens = _sensitivity(d, pp)
    pw = _power(d, pp)
    front = _pareto(d, pp)
    figs: dict[str, str] = {}
    for name in eff:
        fn = f"effect_{_safe(name)}.png"
        _fig_effect(out / fn, d, name, eff[name])
        figs[f"effect:{name}"] = fn
    _fig_pareto(out / "pareto.png", d, pp, front, sens)
    figs["pareto"] = "pareto.png"
    if sens.get("conditions") and (d.kind == "grid" or sens.get("parameters")):
        _fig_sensitivity(out / "sensitivity.png", d, sens)
        figs["sensitivity"] = "sensitivity.png"
    if pw is not None:
        _fig_power(out / "power.png", d, pw)
        figs["power"] = "power.png"
    if d.kind == "grid" and len(d.params) == 2:
        _fig_heatmap(out / "grid.png", d, pp)
        figs["grid"] = "grid.png"
    findings = _findings(d, pp, sens, pw, front)
    summary = {
        "findings": findings,
        "effects": eff,
        "points": {
            c: {m: {k: v for k, v in r.items() if k != "M"} for m, r in pm.items()} for c, pm in pp.items()
        },
        "sensitivity": sens,
        "pareto": front,
        "power": pw,
        "figures": figs,
        "run": d.run,
    }
    write_json(out / "summary.json", summary, indent=2)
    write_text(out / "report.md", _markdown(_ReportParts(d, eff, pp, sens, pw, front, figs, findings)))
    return summary


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)


def report_section(
    out: str | Path, *, link_prefix: str | None = None, heading: str = "##", title: str | None = None
) -> str:
    """A markdown summary of the sweep in ``out`` (its findings and two figures) for another
    report; figure links are ``link_prefix``/FILE (default: the folder's name, for a report
    in ``out``'s parent); ``title`` replaces "Beyond the paper: a parameter sweep (NAME)"."""
    out = Path(out)
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        render_report(out)
    summary = json.loads(summary_path.read_text())
    spec = json.loads((out / "sweep.json").read_text())
    prefix = out.name if link_prefix is None else link_prefix
    pre = f"{prefix}/" if prefix else ""
    L = [f"{heading} {title or 'Beyond the paper: a parameter sweep'} ({spec['name']})", ""]
    params = ", ".join(f"`{p['name']}`" for p in spec["parameters"]) or "no parameter"
    L.append(
        f"A {spec['design']['kind']} design over {params} ({len(spec['points'])} points), "
        f"{spec['operators']['n']} "
        f"simulated operators, conditions {', '.join(spec['conditions'])}: {spec['total_trials']} trials "
        f"(95 % bootstrap intervals over operators). Full report: [{pre}report.md]({pre}report.md)."
    )
    L.append("")
    L.extend(f"- {x}" for x in summary["findings"])
    L.append("")
    figs = summary.get("figures", {})
    for key, alt in (
        ("pareto", "error against time over design points"),
        ("sensitivity", "which parameters matter"),
    ):
        if key in figs:
            L.append(f"![{alt}]({pre}{figs[key]})")
            L.append("")
    return "\n".join(L)
