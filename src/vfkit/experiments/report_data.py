"""What report.md is written from, as named records: the parts of a ``vfkit reproduce`` run
(``ReportParts``), what the report needs of its sweep (``SweepFacts``, ``sweep_facts``), the
operator parameters compared between populations (``POPULATION_PARAMS``), and the number
formats every section shares."""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from vfkit.sim.operators import naive_profiles
from vfkit.sweep.spec import DEFAULT_OPERATOR_DISTS
from vfkit.sweep.table import read_table

#: the paper's lag of the Kapoor method on the moving plane (its Fig. 3), mm
PAPER_WHY_VFI_KAPOOR_MM = 5.27


@dataclass(frozen=True)
class ReportParts:
    """The summaries report.md is rendered from (``render``), each as its part wrote it
    (summary.json; ``why_vfi`` is why_vfi.json), and what is read from the run's files."""

    why_vfi: Mapping[str, Any]  # method -> its eta_d, start and distances (vfkit.experiments.why_vfi)
    study: Mapping[str, Any]  # section 2: conditions, wilcoxon, design, real_time_factor_median
    experiment: Mapping[str, Any]  # section 3: conditions, wilcoxon, profiles, design
    ablations: Mapping[str, Any]  # section 4: conditions (the A3 variants), a2_trial1_error_mm
    timings: Mapping[str, Any]  # wall seconds of each part, and jobs
    a3_trial1: Mapping[str, Any]  # operator -> their study row of A3, trial 1
    reactive: Mapping[str, Any] | None = None  # the study with the reactive operator model
    sweep_md: str | None = None  # the sweep's own section (vfkit.sweep.report_section)
    sweep: SweepFacts | None = None  # the sweep set beside the study
    study_rows: list[dict[str, Any]] | None = None  # the study's trials.csv rows
    servo: Mapping[str, Any] | None = None  # the servo table (vfkit.experiments.servo)

    @property
    def n_users(self) -> int:
        """How many naive users the study had."""
        return int(self.study.get("design", {}).get("operators", 6))


class PopulationParam(NamedTuple):
    """An operator parameter compared between populations; a ``name`` in |..| is averaged as
    an absolute value."""

    name: str
    unit: str
    field: str  # the OperatorProfile field
    scale: float  # to ``unit``
    column: str  # the sweep table's column


POPULATION_PARAMS = (
    PopulationParam("|radius bias|", "mm", "radius_bias_m", 1e3, "operator.radius_bias_mm"),
    PopulationParam("drift sigma", "mm", "drift_sigma_m", 1e3, "operator.drift_sigma_mm"),
    PopulationParam("own pace for two loops", "s", "loop_time_s", 1.0, "operator.loop_time_s"),
    PopulationParam("hand stiffness", "N/m", "hand_stiffness_n_per_m", 1.0,
                    "operator.hand_stiffness_n_per_m"),
)
UNITS = {p.name: p.unit for p in POPULATION_PARAMS}


@dataclass
class SweepFacts:
    """What the report needs of a finished sweep to set it beside the study (``sweep_facts``)."""

    name: str
    n_operators: int
    trials: int
    points: int
    common_random_numbers: bool
    operator_model: str
    custom_operators: list[str]  # the operator parameters the spec draws from its own distributions
    nominal: int | None  # the design point at the paper's values
    #: condition -> (mean, low, high) of the mean error at the nominal point
    error: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    pair: Mapping[str, Any] | None = None  # the A2-vs-A3 error test at the nominal point
    population: dict[str, float] = field(default_factory=dict)  # POPULATION_PARAMS name -> mean
    #: POPULATION_PARAMS name -> correlation with ``corr_condition``'s error at the nominal point
    corr: dict[str, float] = field(default_factory=dict)
    corr_condition: str = "A3"


def fmt(v: Any, nd: int = 2) -> str:
    """A number with ``nd`` decimals, "n/a" for None or a non-finite float."""
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    return f"{v:.{nd}f}"


def fmt_p(v: Any) -> str:
    """A p value to 3 significant digits, "n/a" for None or a non-finite float."""
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    return f"{v:.3g}"


def read_rows(path: Path) -> list[dict[str, Any]]:
    """A trials.csv as rows, every column but the operator and condition as a float."""
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            if k not in ("operator", "condition"):
                r[k] = float(v)
    return rows


def a3_trial1(study_rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Operator -> their row of A3, trial 1 (the trials the ablations rerun)."""
    return {r["operator"]: r for r in study_rows if r["condition"] == "A3" and int(r["trial"]) == 1}


def _mean_of(name: str, v: np.ndarray) -> float:
    return float(np.mean(np.abs(v) if "|" in name else v))


def study_population(design: Mapping[str, Any]) -> dict[str, float]:
    """The study's naive users (``naive_profiles`` of its design) summarized as POPULATION_PARAMS."""
    profs = naive_profiles(int(design.get("operators", 6)), seed=int(design.get("seed", 0)))
    out = {}
    for p in POPULATION_PARAMS:
        v = np.array([getattr(prof, p.field) for prof in profs], dtype=float) * p.scale
        out[p.name] = _mean_of(p.name, v)
    return out


def sweep_facts(sweep_dir: str | Path) -> SweepFacts | None:
    """What the report needs of a finished sweep to set it beside the study: its operators
    (how many, drawn how, their parameters), and at the paper's values the A2 and A3 errors
    and the A2-vs-A3 test (``vfkit.sweep.report``'s summary.json)."""
    d = Path(sweep_dir)
    if not (d / "sweep.json").is_file() or not (d / "summary.json").is_file():
        return None
    spec = json.loads((d / "sweep.json").read_text())
    summ = json.loads((d / "summary.json").read_text())
    nominal = spec.get("nominal_point")
    facts = SweepFacts(
        name=spec["name"],
        n_operators=int(spec["operators"]["n"]),
        trials=int(spec["trials"]),
        points=len(spec["points"]),
        common_random_numbers=bool(spec.get("common_random_numbers")),
        operator_model=spec.get("operator_model") or "paced",
        custom_operators=_custom_operator_dists(spec["operators"]),
        nominal=nominal,
    )
    if nominal is not None:
        for c, pm in summ.get("points", {}).items():
            e = pm["mean_error_mm"]
            facts.error[c] = (e["mean"][nominal], e["low"][nominal], e["high"][nominal])
        pw = summ.get("power")
        if pw:
            facts.pair = pw["points"][nominal]["error"]
    try:
        _add_operators(facts, d, spec)
    except Exception:  # noqa: BLE001 - the comparison is left out, not the report
        pass
    return facts


def _add_operators(facts: SweepFacts, d: Path, spec: Mapping[str, Any]) -> None:
    """The sweep's operators from its table: their parameters' means (``population``) and,
    at the paper's values, how each one's error goes with them (``corr``)."""
    t = read_table(d)
    ops = np.asarray(t["operator"], dtype=int)
    first = [int(np.flatnonzero(ops == o)[0]) for o in sorted(set(ops.tolist()))]
    for p in POPULATION_PARAMS:
        if p.column in t:
            v = np.asarray([t[p.column][i] for i in first], dtype=float)
            facts.population[p.name] = _mean_of(p.name, v)
    # who the operators are: each one's A3 error at the paper's values against their parameters
    primary = spec.get("primary_condition", "A3")
    nominal = facts.nominal
    if nominal is None:
        return
    sel = [i for i in range(len(ops)) if int(t["point"][i]) == nominal and t["condition"][i] == primary]
    e = np.asarray([t["mean_error_mm"][i] for i in sel], dtype=float)
    facts.corr_condition = primary
    facts.corr = {}
    for p in POPULATION_PARAMS[:2]:
        if p.column in t and len(sel) >= 3:
            x = np.asarray([t[p.column][i] for i in sel], dtype=float)
            x = np.abs(x) if "|" in p.name else x
            ok = np.isfinite(x) & np.isfinite(e)
            if ok.sum() >= 3 and np.std(x[ok]) > 0 and np.std(e[ok]) > 0:
                facts.corr[p.name] = float(np.corrcoef(x[ok], e[ok])[0, 1])


def _custom_operator_dists(operators: Mapping[str, Any]) -> list[str]:
    """The operator parameters a sweep draws otherwise than its default population."""
    return sorted(
        k for k, v in operators.items()
        if k != "n" and (k not in DEFAULT_OPERATOR_DISTS or DEFAULT_OPERATOR_DISTS[k].describe() != v)
    )


def person_level_test(rows: list[dict[str, Any]], a: str, b: str) -> tuple[float, float, int]:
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
