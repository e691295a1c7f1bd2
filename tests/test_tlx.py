"""NASA-TLX scoring against worked examples computed by hand."""

import math

import pytest

from vfkit.errors import ConfigError
from vfkit.tlx import PAIRS, SUBSCALES, pair_key, score, weights_from_choices, workload_table

RATINGS = {"mental": 70, "physical": 20, "temporal": 55, "performance": 30, "effort": 65, "frustration": 40}
#: the participant ranks mental > effort > temporal > performance > frustration > physical and
#: picks the higher-ranked subscale in each pair: weights 5, 0, 3, 2, 4, 1
RANK = ("mental", "effort", "temporal", "performance", "frustration", "physical")


def _choices(rank=RANK):
    return {pair_key(a, b): (a if rank.index(a) < rank.index(b) else b) for a, b in PAIRS}


def test_raw_and_weighted_worked_example():
    s = score(RATINGS, _choices())
    # raw: (70 + 20 + 55 + 30 + 65 + 40) / 6 = 280 / 6
    assert s.raw == pytest.approx(280 / 6, abs=1e-12)
    assert s.summed == 280
    assert s.weights == {"mental": 5, "physical": 0, "temporal": 3, "performance": 2, "effort": 4,
                         "frustration": 1}
    # weighted: (70*5 + 20*0 + 55*3 + 30*2 + 65*4 + 40*1) / 15 = (350 + 165 + 60 + 260 + 40) / 15 = 875 / 15
    assert s.weighted == pytest.approx(875 / 15, abs=1e-12)


def test_second_worked_example_equal_ratings_and_ties():
    # every rating 50: raw 50 and weighted 50 whatever the weights (they sum to 15)
    s = score({k: 50 for k in SUBSCALES}, _choices(tuple(reversed(RANK))))
    assert s.raw == 50 and s.weighted == pytest.approx(50.0, abs=1e-12)
    # extremes: physical 100, the rest 0, physical chosen in all its 5 pairs -> weighted 500/15
    r = {k: 0 for k in SUBSCALES} | {"physical": 100}
    rank = ("physical", "mental", "temporal", "performance", "effort", "frustration")
    s = score(r, _choices(rank))
    assert s.weights["physical"] == 5
    assert s.raw == pytest.approx(100 / 6, abs=1e-12)
    assert s.weighted == pytest.approx(500 / 15, abs=1e-12)


def test_weights_sum_to_15_and_pair_order_free():
    ch = {f"{b}/{a}": v for (k, v), (a, b) in zip(_choices().items(), PAIRS)}  # pairs named b/a
    w = weights_from_choices(ch)
    assert sum(w.values()) == 15
    assert len(PAIRS) == 15


def test_raw_only():
    s = score(RATINGS)
    assert s.weighted is None and s.weights is None and s.raw == pytest.approx(280 / 6)


@pytest.mark.parametrize(
    "ratings, field",
    [
        ({k: v for k, v in RATINGS.items() if k != "effort"}, "ratings.effort"),
        (RATINGS | {"effort": 101}, "ratings.effort"),
        (RATINGS | {"effort": -1}, "ratings.effort"),
        (RATINGS | {"effort": float("nan")}, "ratings.effort"),
        (RATINGS | {"effort": "high"}, "ratings.effort"),
        (RATINGS | {"effort": True}, "ratings.effort"),
        (RATINGS | {"boredom": 10}, "ratings.boredom"),
    ],
)
def test_bad_ratings_name_the_field(ratings, field):
    with pytest.raises(ConfigError) as e:
        score(ratings)
    assert e.value.field == field


def test_bad_choices_name_the_pair():
    ch = _choices()
    del ch["mental/physical"]
    with pytest.raises(ConfigError, match="mental/physical"):
        score(RATINGS, ch)
    ch = _choices() | {"mental/physical": "effort"}
    with pytest.raises(ConfigError, match="mental/physical"):
        score(RATINGS, ch)
    ch = _choices() | {"physical/mental": "mental"}  # the same pair twice
    with pytest.raises(ConfigError, match="twice"):
        score(RATINGS, ch)
    with pytest.raises(ConfigError, match="mental/boredom"):
        score(RATINGS, _choices() | {"mental/boredom": "mental"})


def test_workload_table_means_and_wilcoxon():
    forms = []
    for p in range(6):
        for c, shift in (("A1", 20), ("A3", 0)):
            forms.append({"participant": f"P{p}", "condition": c,
                          "ratings": {k: v + shift - p for k, v in RATINGS.items()}, "choices": _choices()})
    t = workload_table(forms, ["A1", "A3"])
    # A1 mean of mental: 70 + 20 - mean(0..5) = 87.5; summed: 280 + 120 - 6 * 2.5 = 385
    assert t["conditions"]["A1"]["mental"] == pytest.approx(87.5)
    assert t["conditions"]["A1"]["summed"] == pytest.approx(385.0)
    assert t["conditions"]["A3"]["summed"] == pytest.approx(265.0)
    assert t["conditions"]["A3"]["weighted"] == pytest.approx(875 / 15 - 2.5)
    w = t["wilcoxon"]["A1-A3"]
    assert w["pairs"] == 6
    # all six differences +120: the exact two-tailed p of n = 6 all of one sign is 2 / 2^6
    assert w["summed_p"] == pytest.approx(2 / 64)
    assert math.isnan(workload_table([], ["A1"])["conditions"]["A1"]["raw"])
