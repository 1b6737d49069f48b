"""The statistics helper every study table uses: definitions, the documented ddof, coverage of the interval."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.study import stats
from baselines.study.stats import DDOF, Summary, summarize_groups, summarize_values


def test_the_spread_is_the_sample_standard_deviation():
    x = [0.5, 2.0, 3.5, 10.0]
    s = summarize_values(x)
    mean = sum(x) / len(x)
    assert DDOF == 1 and s.n == 4 and s.mean == pytest.approx(mean, rel=1e-15)
    assert s.std == pytest.approx(math.sqrt(sum((v - mean) ** 2 for v in x) / (len(x) - 1)), rel=1e-14)
    assert s.median == (2.0 + 3.5) / 2 and summarize_values([3.0, 1.0, 2.0]).median == 2.0
    assert s.ci_low < s.mean < s.ci_high and s.ci_high - s.mean == pytest.approx(s.mean - s.ci_low, rel=1e-12)


def test_one_run_has_no_spread_and_no_interval():
    s = summarize_values([4.2])
    assert s == Summary(1, 4.2, 0.0, 4.2, None, None)
    assert s.as_dict("m") == {"m_mean": 4.2, "m_std": 0.0, "m_median": 4.2, "m_ci_low": None, "m_ci_high": None}


def test_the_interval_covers_the_true_mean_at_its_confidence():
    # first principles: for normal samples the t interval covers the mean in 95 % of the experiments
    rng = np.random.default_rng(0)
    for n in (2, 5):
        trials = 4000
        hits = sum(lo <= 1.0 <= hi for lo, hi in ((s.ci_low, s.ci_high) for s in
                                                 (summarize_values(rng.normal(1.0, 0.3, n)) for _ in range(trials))))
        # binomial standard error at 4000 trials is 0.35 %: 4 of them either side
        assert abs(hits / trials - stats.CONFIDENCE) < 0.014, (n, hits / trials)
    wider = summarize_values([1.0, 2.0, 4.0], confidence=0.99)
    narrower = summarize_values([1.0, 2.0, 4.0], confidence=0.5)
    assert wider.ci_low < narrower.ci_low < narrower.ci_high < wider.ci_high


def test_nan_is_reported_not_dropped_and_bad_input_is_refused():
    s = summarize_values([1.0, float("nan")])
    assert math.isnan(s.mean) and math.isnan(s.std)
    with pytest.raises(ValueError, match="non-empty"):
        summarize_values([])
    with pytest.raises(ValueError, match="confidence"):
        summarize_values([1.0, 2.0], confidence=1.0)


def test_groups_keep_their_first_seen_order():
    recs = [{"s": "b", "x": 1.0}, {"s": "a", "x": 2.0}, {"s": "b", "x": 3.0}]
    groups = summarize_groups(recs, ("s",), ("x",))
    assert [g[0] for g in groups] == [("b",), ("a",)]
    assert groups[0][2]["x"].mean == 2.0 and len(groups[0][1]) == 2 and groups[1][2]["x"].n == 1
