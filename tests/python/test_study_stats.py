"""Statistics against scipy.stats: t-based CIs, paired t-tests, marks, participant means."""
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as st

from rgc.analysis import stats


def test_summary_ci_against_scipy():
    v = np.random.default_rng(1).normal(2.0, 0.5, 12)
    s = stats.summarize(v)
    lo, hi = st.t.interval(0.95, len(v) - 1, loc=v.mean(), scale=st.sem(v))
    assert s.n == 12 and s.mean == pytest.approx(v.mean())
    assert s.mean - s.ci == pytest.approx(lo) and s.mean + s.ci == pytest.approx(hi)
    assert s.ci == pytest.approx(st.t.ppf(0.975, 11) * v.std(ddof=1) / math.sqrt(12))
    one = stats.summarize([3.0, float("nan")])
    assert one.n == 1 and one.mean == 3.0 and math.isnan(one.ci)


def test_paired_against_ttest_rel():
    rng = np.random.default_rng(2)
    ids = [f"p{i:02d}" for i in range(12)]
    a = pd.Series(rng.normal(1.0, 0.2, 12), index=ids)
    b = pd.Series(a.to_numpy() * 0.8 + rng.normal(0, 0.05, 12), index=ids)
    r = stats.paired(a, b.iloc[::-1])  # order of participants must not matter
    ref = st.ttest_rel(b.to_numpy(), a.to_numpy())
    assert r.n == 12
    assert r.t == pytest.approx(ref.statistic) and r.p == pytest.approx(ref.pvalue)
    assert r.change_pct == pytest.approx(100 * (b.mean() - a.mean()) / a.mean())


def test_paired_drops_unpaired_and_nan_participants():
    a = pd.Series([1.0, 2.0, 3.0, 4.0, float("nan")], index=["a", "b", "c", "d", "e"])
    b = pd.Series([1.5, 2.1, 3.9, 9.0, 1.0], index=["a", "b", "c", "x", "e"])
    r = stats.paired(a, b)
    ref = st.ttest_rel([1.5, 2.1, 3.9], [1.0, 2.0, 3.0])
    assert r.n == 3 and r.p == pytest.approx(ref.pvalue)
    assert r.a.mean == pytest.approx(2.0)


def test_one_sample_against_scipy():
    v = np.random.default_rng(5).normal(0.3, 1.0, 10)
    mean, p, n = stats.one_sample(v)
    assert n == 10 and p == pytest.approx(st.ttest_1samp(v, 0.0).pvalue) and mean == pytest.approx(v.mean())


def test_undefined_cases():
    same = pd.Series([1.0, 2.0, 3.0], index=list("abc"))
    assert math.isnan(stats.paired(same, same).p)
    assert math.isnan(stats.change_pct(0.0, 1.0))


@pytest.mark.parametrize("p, mark", [(0.2, ""), (0.049, "*"), (0.0099, "**"), (0.00099, "***"),
                                     (float("nan"), "")])
def test_stars(p, mark):
    assert stats.stars(p) == mark


def test_participant_values_average_trials():
    m = pd.DataFrame([
        ("p01", "adaptive", 0, 0, 0, "position_error", 1.0),
        ("p01", "adaptive", 0, 0, 1, "position_error", 3.0),
        ("p01", "adaptive", 0, 0, 2, "position_error", float("nan")),
        ("p02", "adaptive", 0, 0, 0, "position_error", 5.0),
    ], columns=["participant", "condition", "P", "V", "trial", "metric", "value"])
    pv = stats.participant_values(m)
    assert pv.set_index("participant")["value"].to_dict() == {"p01": 2.0, "p02": 5.0}
    idx = stats.CellIndex(pv)
    assert idx.get("adaptive", 0, 0, "position_error").to_dict() == {"p01": 2.0, "p02": 5.0}
    assert idx.get("baseline", 0, 0, "position_error").empty


def test_wilcoxon_equals_scipy_with_ties_and_zeros():
    # The vectorized permutation path (ties or zeros, n <= 13) against scipy.stats.wilcoxon itself,
    # and the paths scipy takes without ties (exact) and for n > 13 (normal approximation).
    rng = np.random.default_rng(7)
    cases = [np.array([0.5, -0.5, 1.0, 1.0, 2.0, -3.0, 0.0, 4.0]),          # ties and a zero
             np.array([0.0, 0.0, 1.0, 2.0, 3.0]),                           # two zeros
             np.array([1.0, 1.0, 1.0, -1.0]),                               # all tied
             rng.normal(size=12),                                           # no ties: exact
             np.round(rng.normal(size=20), 1)]                             # ties, n > 13
    for n in (3, 6, 9, 12, 13):
        for _ in range(8):
            cases.append(np.round(rng.normal(0.3, 1.0, n), 1))            # rounding makes ties and zeros
    for d in cases:
        if not np.any(d != 0):
            continue
        ref = st.wilcoxon(d)
        w, p = stats.wilcoxon(d)
        assert w == ref.statistic
        assert p == pytest.approx(float(ref.pvalue), rel=1e-12, abs=0.0), d
