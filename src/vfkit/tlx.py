"""NASA-TLX workload scoring (Hart & Staveland 1988), raw and weighted.

Six subscales, each rated 0-100 (in steps of 5 on the paper form; any number 0-100 is
accepted here): mental, physical and temporal demand, performance (0 = good, 100 = poor),
effort and frustration.

* **Raw TLX** ("RTLX"): the mean of the six ratings.
* **Weighted TLX**: the participant chooses, in each of the 15 pairs of subscales, the one
  that contributed more to the workload; a subscale's weight is how many times it was chosen
  (0-5, the weights sum to 15), and the score is ``sum(rating * weight) / 15``.

The paper reports each subscale and their sum (``summed`` here: the six ratings added,
0-600). Input is checked: a missing or unknown subscale, a rating outside 0-100 or not a
finite number, a pair that is not one of the 15 or is answered twice, and a choice that is
not one of its pair's two subscales are each a ``ConfigError`` naming the field.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from vfkit.errors import ConfigError

#: the six subscales in the form's order (the keys of ratings and choices)
SUBSCALES = ("mental", "physical", "temporal", "performance", "effort", "frustration")
#: what the page shows for each subscale: (title, question, low anchor, high anchor)
SUBSCALE_TEXT = {
    "mental": ("Mental demand", "How mentally demanding was the task?", "Very low", "Very high"),
    "physical": ("Physical demand", "How physically demanding was the task?", "Very low", "Very high"),
    "temporal": ("Temporal demand", "How hurried or rushed was the pace of the task?", "Very low",
                 "Very high"),
    "performance": ("Performance", "How successful were you in accomplishing what you were asked to do?",
                    "Perfect", "Failure"),
    "effort": ("Effort", "How hard did you have to work to accomplish your level of performance?",
               "Very low", "Very high"),
    "frustration": ("Frustration", "How insecure, discouraged, irritated, stressed and annoyed were you?",
                    "Very low", "Very high"),
}
#: the 15 pairs, in a fixed order (each a tuple of two subscales in SUBSCALES order)
PAIRS: tuple[tuple[str, str], ...] = tuple(itertools.combinations(SUBSCALES, 2))


def pair_key(a: str, b: str) -> str:
    """The key of a pair in a choices mapping: ``"a/b"`` in SUBSCALES order."""
    i, j = sorted((SUBSCALES.index(a), SUBSCALES.index(b)))
    return f"{SUBSCALES[i]}/{SUBSCALES[j]}"


@dataclass(frozen=True)
class TLXScore:
    ratings: dict[str, float]
    weights: dict[str, int] | None
    raw: float
    weighted: float | None
    summed: float

    def as_dict(self) -> dict[str, Any]:
        w = None if self.weights is None else dict(self.weights)
        return {"ratings": dict(self.ratings), "weights": w,
                "raw": self.raw, "weighted": self.weighted, "summed": self.summed}


def check_ratings(ratings: Mapping[str, Any], field: str = "ratings") -> dict[str, float]:
    """The six ratings as floats in SUBSCALES order; anything else is a ConfigError."""
    if not isinstance(ratings, Mapping):
        raise ConfigError(field, ratings, f"a mapping of the six subscales {list(SUBSCALES)} to 0-100")
    unknown = sorted(set(ratings) - set(SUBSCALES))
    if unknown:
        bad = unknown[0]
        raise ConfigError(f"{field}.{bad}", ratings[bad], f"one of the subscales {list(SUBSCALES)}")
    out = {}
    for s in SUBSCALES:
        if s not in ratings:
            raise ConfigError(f"{field}.{s}", None, "a rating from 0 to 100 (it is missing)")
        v = ratings[s]
        number = isinstance(v, (int, float)) and not isinstance(v, bool)
        if not number or not math.isfinite(v) or not 0 <= v <= 100:
            raise ConfigError(f"{field}.{s}", v, "a number from 0 to 100")
        out[s] = float(v)
    return out


def weights_from_choices(choices: Mapping[str, Any], field: str = "choices") -> dict[str, int]:
    """The weights (times each subscale was chosen) from the 15 pairwise choices, a mapping
    ``pair_key(a, b) -> the chosen subscale`` (a key may name the pair in either order)."""
    if not isinstance(choices, Mapping):
        raise ConfigError(field, choices, "a mapping of the 15 pairs 'a/b' to the chosen subscale")
    seen: dict[str, str] = {}
    for k, v in choices.items():
        parts = str(k).split("/")
        if len(parts) != 2 or parts[0] == parts[1] or not all(p in SUBSCALES for p in parts):
            raise ConfigError(f"{field}.{k}", v, f"a pair 'a/b' of two different subscales of {SUBSCALES}")
        key = pair_key(*parts)
        if key in seen:
            raise ConfigError(f"{field}.{k}", v, f"each pair once (the pair {key} is answered twice)")
        if v not in parts:
            raise ConfigError(f"{field}.{k}", v, f"one of the pair's two subscales {parts}")
        seen[key] = str(v)
    missing = [pair_key(a, b) for a, b in PAIRS if pair_key(a, b) not in seen]
    if missing:
        raise ConfigError(
            f"{field}.{missing[0]}", None, f"a choice for each of the 15 pairs ({len(missing)} missing)"
        )
    w = {s: 0 for s in SUBSCALES}
    for v in seen.values():
        w[v] += 1
    return w


def score(ratings: Mapping[str, Any], choices: Mapping[str, Any] | None = None) -> TLXScore:
    """Raw (and, with the 15 ``choices``, weighted) TLX of one form."""
    r = check_ratings(ratings)
    raw = sum(r.values()) / len(SUBSCALES)
    summed = sum(r.values())
    if choices is None:
        return TLXScore(r, None, raw, None, summed)
    w = weights_from_choices(choices)
    weighted = sum(r[s] * w[s] for s in SUBSCALES) / 15.0
    return TLXScore(r, w, raw, weighted, summed)


def workload_table(
    forms: Sequence[Mapping[str, Any]], conditions: Sequence[str]
) -> dict[str, Any]:
    """Per condition: the mean of each subscale, raw, weighted and summed over the
    participants' forms (each ``{"participant", "condition", "ratings", "choices"}``), and
    the two-tailed Wilcoxon signed-rank p of the summed workload between each pair of
    conditions, paired by participant (as the paper did)."""
    import numpy as np
    from scipy.stats import wilcoxon

    scored = [(f["participant"], f["condition"], score(f["ratings"], f.get("choices"))) for f in forms]
    out: dict[str, Any] = {"conditions": {}, "wilcoxon": {}}
    for c in conditions:
        s = [x for _, cc, x in scored if cc == c]
        row: dict[str, Any] = {"forms": len(s)}
        for sub in SUBSCALES:
            row[sub] = float(np.mean([x.ratings[sub] for x in s])) if s else float("nan")
        row["raw"] = float(np.mean([x.raw for x in s])) if s else float("nan")
        w = [x.weighted for x in s if x.weighted is not None]
        row["weighted"] = float(np.mean(w)) if w else float("nan")
        row["summed"] = float(np.mean([x.summed for x in s])) if s else float("nan")
        out["conditions"][c] = row
    by = {(p, c): x for p, c, x in scored}
    for i, a in enumerate(conditions):
        for b in conditions[i + 1:]:
            ps = sorted({p for p, c in by if c == a} & {p for p, c in by if c == b})
            x = np.array([by[p, a].summed for p in ps])
            y = np.array([by[p, b].summed for p in ps])
            if len(ps) < 2:  # one pair tests nothing (p = 1 whatever it is): no p, "n/a"
                pv = float("nan")
            elif np.all(x == y):
                pv = 1.0
            else:
                pv = float(wilcoxon(x, y, alternative="two-sided").pvalue)
            out["wilcoxon"][f"{a}-{b}"] = {"pairs": len(ps), "summed_p": pv}
    return out
