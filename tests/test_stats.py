"""Pairwise Wilcoxon tests, pivoting and quartiles against scipy / numpy."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from phri_sim.errors import ConfigError
from phri_sim.stats import PAIRWISE_COLUMNS, long_to_wide, median_iqr, pairwise_wilcoxon


def test_shifted_group_is_significant(rng):
    a = rng.normal(10.0, 2.0, 30)
    result = pairwise_wilcoxon(pd.DataFrame({"A": a, "B": a + 1.0}))
    assert list(result.columns) == list(PAIRWISE_COLUMNS)
    assert len(result) == 1
    row = result.iloc[0]
    assert (row["a"], row["b"], row["n"]) == ("A", "B", 30)
    assert row["median_a"] == pytest.approx(np.median(a))
    assert row["median_b"] == pytest.approx(np.median(a) + 1.0)
    assert row["p_value"] == pytest.approx(stats.wilcoxon(a, a + 1.0).pvalue, rel=1e-12)
    assert row["p_value"] < 1e-5
    assert row["p_bonferroni"] == row["p_value"]  # one pair: factor 1
    assert bool(row["significant"])


def test_direction_follows_the_ranks_not_the_medians():
    # B is at least as high as A on every unit, with the same medians: the medians cannot say which is higher.
    a = np.arange(1.0, 22.0)
    b = a.copy()
    b[:10] += 0.5  # the low half moves up, the median (11) stays
    row = pairwise_wilcoxon(pd.DataFrame({"A": a, "B": b})).iloc[0]
    assert row["median_a"] == row["median_b"]
    assert row["direction"] == -1  # a - b < 0: B higher
    swapped = pairwise_wilcoxon(pd.DataFrame({"B": b, "A": a})).iloc[0]
    assert swapped["direction"] == 1 and swapped["p_value"] == row["p_value"]
    # Medians and ranks pointing opposite ways: A's median is higher, yet most of the rank sum says B is higher.
    a = np.array([10.0, 10, 10, 10, 10, 10, 10, 0, 0, 0, 0])
    b = np.array([11.0, 11, 11, 11, 11, 0, 0, 1, 1, 1, 1])  # 10 - 11 = -1 on 9 units, +10 on 2
    row = pairwise_wilcoxon(pd.DataFrame({"A": a, "B": b})).iloc[0]
    assert row["median_a"] > row["median_b"]
    ranks = stats.rankdata(np.abs(a - b))
    w_plus, w_minus = ranks[a > b].sum(), ranks[a < b].sum()
    assert row["direction"] == np.sign(w_plus - w_minus) == -1
    # No test, no direction: nothing to rank, or a single unit.
    assert pairwise_wilcoxon(pd.DataFrame({"A": a, "B": a})).iloc[0]["direction"] == 0
    assert pairwise_wilcoxon(pd.DataFrame({"A": [1.0, np.nan], "B": [2.0, 3.0]})).iloc[0]["direction"] == 0


def test_identical_groups_are_not_significant(rng):
    a = rng.normal(size=20)
    row = pairwise_wilcoxon(pd.DataFrame({"A": a, "B": a.copy()})).iloc[0]
    assert row["p_value"] == 1.0
    assert row["p_bonferroni"] == 1.0
    assert math.isnan(row["statistic"])
    assert not bool(row["significant"])


def test_bonferroni_factor_and_pair_order(rng):
    a = rng.normal(0.0, 1.0, 25)
    values = pd.DataFrame({"A": a, "B": a + rng.normal(0.4, 1.0, 25), "C": a + rng.normal(0.05, 1.0, 25)})
    result = pairwise_wilcoxon(values, alpha=0.05)
    assert list(zip(result["a"], result["b"], strict=True)) == [("A", "B"), ("A", "C"), ("B", "C")]
    for row in result.itertuples():
        reference = stats.wilcoxon(values[row.a], values[row.b])
        assert row.statistic == pytest.approx(reference.statistic)
        assert row.p_value == pytest.approx(reference.pvalue, rel=1e-12)
        assert row.p_bonferroni == pytest.approx(min(1.0, 3 * reference.pvalue), rel=1e-12)
        assert row.significant == (min(1.0, 3 * reference.pvalue) < 0.05)


def test_a_family_of_named_pairs_is_corrected_over_its_own_size(rng):
    """A new group compared with each old one as a family of its own: the old pairs' p-values stay as they were."""
    a = rng.normal(0.0, 1.0, 25)
    cols = {"C1": a, "C2": a + rng.normal(0.4, 1.0, 25), "C3": a + rng.normal(0.1, 1.0, 25)}
    values = pd.DataFrame({**cols, "mine": a + rng.normal(0.8, 1.0, 25)})
    paper = pairwise_wilcoxon(values[["C1", "C2", "C3"]], alpha=0.05)
    same = pairwise_wilcoxon(values, alpha=0.05, pairs=[("C1", "C2"), ("C1", "C3"), ("C2", "C3")])
    pd.testing.assert_frame_equal(paper, same)
    own = pairwise_wilcoxon(values, alpha=0.05, pairs=[("mine", "C1"), ("mine", "C2"), ("mine", "C3")])
    assert list(zip(own.a, own.b, strict=True)) == [("mine", "C1"), ("mine", "C2"), ("mine", "C3")]
    for row in own.itertuples():
        reference = stats.wilcoxon(values[row.a], values[row.b])
        assert row.p_bonferroni == pytest.approx(min(1.0, 3 * reference.pvalue), rel=1e-12)
    # All six pairs at once: m = 6 doubles every corrected p-value below the cap.
    every = pairwise_wilcoxon(values, alpha=0.05)
    first = every[(every.a == "C1") & (every.b == "C2")].iloc[0]
    assert first.p_bonferroni == pytest.approx(min(1.0, 2 * paper.p_bonferroni.iloc[0]), rel=1e-12)
    for bad, says in (
        ([("C1", "C4")], "C4"),
        ([("C1", "C1")], "two different"),
        ([("C1", "C2"), ("C2", "C1")], "twice"),
        ([], "empty"),
        (["C1"], "pairs"),
    ):
        with pytest.raises(ConfigError, match=says):
            pairwise_wilcoxon(values, pairs=bad)


def _exact_two_sided_p(diff: np.ndarray) -> float:
    """The signed-rank test's exact two-sided p-value by enumerating every sign pattern (no ties, no zeros)."""
    ranks = np.argsort(np.argsort(np.abs(diff))) + 1.0
    w_plus = ranks[diff > 0].sum()
    signs = (np.arange(2**diff.size)[:, None] >> np.arange(diff.size)) & 1  # every subset of ranks taken as "+"
    null = signs @ ranks
    mean = ranks.sum() / 2.0
    return float(np.mean(np.abs(null - mean) >= abs(w_plus - mean) - 1e-9))


def test_p_value_equals_an_exact_enumeration(rng):
    # An independent reference, not scipy: for 12 distinct paired differences the exact null distribution of W+
    # has 4096 equally likely sign patterns.
    for shift in (0.0, 0.6, 1.5):
        a = rng.normal(size=12)
        b = a - shift - rng.normal(0.0, 1.0, 12)
        row = pairwise_wilcoxon(pd.DataFrame({"A": a, "B": b})).iloc[0]
        assert row["p_value"] == pytest.approx(_exact_two_sided_p(a - b), rel=1e-9)


def test_bonferroni_caps_at_one(rng):
    values = pd.DataFrame(rng.normal(size=(12, 4)), columns=list("WXYZ"))
    result = pairwise_wilcoxon(values)
    assert len(result) == 6
    assert (result["p_bonferroni"] <= 1.0).all()
    np.testing.assert_allclose(result["p_bonferroni"], np.minimum(1.0, 6 * result["p_value"]))


def test_missing_values_drop_the_unit(rng):
    a = rng.normal(size=30)
    b = a + 0.5 + rng.normal(0.0, 0.3, 30)
    a_missing, b_missing = a.copy(), b.copy()
    a_missing[[0, 5]] = np.nan
    b_missing[7] = np.inf
    row = pairwise_wilcoxon(pd.DataFrame({"A": a_missing, "B": b_missing})).iloc[0]
    keep = np.ones(30, dtype=bool)
    keep[[0, 5, 7]] = False
    assert row["n"] == 27
    assert row["p_value"] == pytest.approx(stats.wilcoxon(a[keep], b[keep]).pvalue, rel=1e-12)
    assert row["median_a"] == pytest.approx(np.median(a[keep]))


def test_zero_differences_are_counted_apart_and_dropped_from_the_test():
    # 27 pairs, 12 of them equal (a fluctuation of 0 Hz under both models, a threshold capped at 1 under both): the
    # test ranks the 15 others (scipy's default, zero_method="wilcox"; with zeros present it takes the normal
    # approximation, not the exact distribution of 15 ranks).
    diff = np.r_[np.zeros(12), np.arange(1.0, 16.0) * np.where(np.arange(15) % 4 == 0, -1.0, 1.0)]
    a = np.linspace(1.0, 3.0, 27)
    row = pairwise_wilcoxon(pd.DataFrame({"A": a + diff, "B": a})).iloc[0]
    assert (row["n"], row["n_nonzero"]) == (27, 15)
    negative_ranks = 1 + 5 + 9 + 13  # the differences -1, -5, -9, -13 rank 1, 5, 9, 13 among the 15 non-zero ones
    assert row["statistic"] == negative_ranks
    assert row["p_value"] == pytest.approx(stats.wilcoxon(diff, method="approx").pvalue, rel=1e-12)
    assert row["p_value"] != pytest.approx(stats.wilcoxon(diff, zero_method="pratt").pvalue, rel=1e-3)


def test_too_few_pairs_give_p_one():
    values = pd.DataFrame({"A": [1.0, np.nan, 3.0], "B": [2.0, 5.0, np.nan], "C": [np.nan] * 3})
    result = pairwise_wilcoxon(values)
    assert result["n"].tolist() == [1, 0, 0]
    assert result["n_nonzero"].tolist() == [1, 0, 0]
    assert (result["p_value"] == 1.0).all()
    assert result["statistic"].isna().all()
    assert not result["significant"].any()
    assert math.isnan(result.loc[1, "median_a"])


def test_pairwise_bad_inputs():
    with pytest.raises(ConfigError, match="at least 2"):
        pairwise_wilcoxon(pd.DataFrame({"A": [1.0, 2.0]}))
    with pytest.raises(ConfigError, match="DataFrame"):
        pairwise_wilcoxon(np.zeros((3, 2)))
    with pytest.raises(ConfigError, match="numeric"):
        pairwise_wilcoxon(pd.DataFrame({"A": ["x", "y"], "B": [1.0, 2.0]}))
    with pytest.raises(ConfigError, match="alpha"):
        pairwise_wilcoxon(pd.DataFrame({"A": [1.0, 2.0], "B": [1.0, 2.0]}), alpha=0.0)
    with pytest.raises(ConfigError, match="duplicate"):
        pairwise_wilcoxon(pd.DataFrame([[1.0, 2.0], [3.0, 4.0]], columns=["A", "A"]))


def _long():
    return pd.DataFrame(
        {
            "subject": ["s2", "s2", "s1", "s1", "s2", "s1"],
            "trial": [1, 1, 1, 1, 2, 2],
            "model": ["lstm", "tcn", "lstm", "tcn", "lstm", "tcn"],
            "rmse": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
        }
    )


def test_long_to_wide():
    wide = long_to_wide(_long(), ["subject", "trial"], "model", "rmse")
    assert list(wide.columns) == ["lstm", "tcn"]  # order of first appearance
    assert list(wide.index) == [("s2", 1), ("s1", 1), ("s2", 2), ("s1", 2)]
    assert wide.loc[("s1", 1), "tcn"] == 0.4
    assert math.isnan(wide.loc[("s2", 2), "tcn"])
    assert math.isnan(wide.loc[("s1", 2), "lstm"])
    single = long_to_wide(_long().assign(unit=range(6)), "unit", "model", "rmse")
    assert single.shape == (6, 2)
    # The wide table feeds the test directly.
    assert pairwise_wilcoxon(wide)["n"].tolist() == [2]  # (s2, 1) and (s1, 1) have both models


def test_long_to_wide_bad_inputs():
    dup = pd.concat([_long(), _long().iloc[[0]]])
    with pytest.raises(ConfigError, match="share"):
        long_to_wide(dup, ["subject", "trial"], "model", "rmse")
    with pytest.raises(ConfigError, match="not in the table"):
        long_to_wide(_long(), ["subject", "run"], "model", "rmse")
    with pytest.raises(ConfigError, match="missing"):
        long_to_wide(_long().assign(model=["a", None, "b", "a", "b", "a"]), ["subject", "trial"], "model", "rmse")


def test_median_iqr(rng):
    x = rng.normal(size=101)
    x[[3, 50]] = np.nan
    q25, med, q75 = median_iqr(x)
    np.testing.assert_allclose((q25, med, q75), np.nanpercentile(x, [25, 50, 75]), rtol=1e-12)
    assert median_iqr([1.0, 2.0, 3.0, 4.0, np.inf]) == (1.75, 2.5, 3.25)
    assert all(math.isnan(v) for v in median_iqr([np.nan, np.nan]))
    with pytest.raises(ConfigError, match="empty"):
        median_iqr([])
    with pytest.raises(ConfigError, match="1-D"):
        median_iqr(np.zeros((2, 2)))
