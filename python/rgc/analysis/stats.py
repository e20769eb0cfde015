"""Statistics of the tables: per comparison the mean paired difference with its t-based 95% CI,
Cohen's d_z, the two-tailed paired t-test and Wilcoxon signed-rank test (scipy.stats), and
Holm-adjusted p-values within a family of tests.

The unit of analysis is the participant (the paper's tests are across participants): a
participant's value in a cell is the mean of their trials in that cell; a comparison pairs two
cells' values participant by participant, leaving out participants with a missing value in either.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import pandas as pd
from scipy import stats as _st

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Summary:
    """Mean of the participant values with the half-width of its t-based confidence interval."""

    mean: float
    ci: float   #: half-width: mean +- ci covers the mean with probability CONFIDENCE
    n: int


@dataclass(frozen=True)
class Paired:
    """A paired comparison of condition ``a`` (reference) with ``b``, across participants."""

    a: Summary
    b: Summary
    change_pct: float   #: 100 (mean_b - mean_a) / mean_a over the paired participants
    t: float
    p: float            #: two-tailed paired t-test
    n: int              #: participants in the pair
    diff: float = math.nan     #: mean of d = b - a over the paired participants
    diff_lo: float = math.nan  #: 95% CI of mean(d): mean(d) -+ t_{0.975, n-1} sd(d) / sqrt(n)
    diff_hi: float = math.nan
    d_z: float = math.nan      #: Cohen's d_z = mean(d) / sd(d)
    w: float = math.nan        #: Wilcoxon signed-rank statistic (scipy.stats.wilcoxon)
    p_w: float = math.nan      #: its two-tailed p-value


@functools.lru_cache(maxsize=None)
def t_quantile(n: int) -> float:
    """t_{(1 + CONFIDENCE)/2, n - 1}: the CI multiplier for n values."""
    return float(_st.t.ppf(0.5 + CONFIDENCE / 2, n - 1))


def summarize(values) -> Summary:
    """Mean +- t_{0.975, n-1} s / sqrt(n) of the finite values (NaN CI for n < 2)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return Summary(math.nan, math.nan, 0)
    mean = float(v.mean())
    if n < 2:
        return Summary(mean, math.nan, n)
    sem = float(v.std(ddof=1)) / math.sqrt(n)
    return Summary(mean, t_quantile(n) * sem, n)


def change_pct(mean_a: float, mean_b: float) -> float:
    """Change from a to b in percent of a (NaN when a is 0 or missing)."""
    if not (math.isfinite(mean_a) and math.isfinite(mean_b)) or mean_a == 0:
        return math.nan
    return 100.0 * (mean_b - mean_a) / abs(mean_a)


def paired_t(d: np.ndarray) -> tuple[float, float]:
    """Two-tailed one-sample t-test of differences d against 0: (t, p); NaN when undefined."""
    n = d.size
    if n < 2:
        return math.nan, math.nan
    sd = float(d.std(ddof=1))
    if sd == 0.0:
        return math.nan, math.nan
    t = float(d.mean()) / (sd / math.sqrt(n))
    return t, float(2.0 * _st.t.sf(abs(t), n - 1))


def cohens_dz(d: np.ndarray) -> float:
    """Cohen's d_z of paired differences: mean(d) / sd(d) (ddof 1); NaN when undefined."""
    if d.size < 2:
        return math.nan
    sd = float(d.std(ddof=1))
    return float(d.mean()) / sd if sd > 0 else math.nan


def _signed_rank_plus(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """W+ of scipy's signed-rank statistic (zero differences dropped) along ``axis``, vectorized:
    the sum of the average ranks of |x| among the non-zero values, over the positive x. Zeros are
    the smallest |x|, so a non-zero value's rank among the non-zero ones is its rank among all
    minus the number of zeros. Half-integers summed: the same floats as scipy's own statistic."""
    x = np.moveaxis(np.asarray(x, dtype=float), axis, -1)
    zeros = np.count_nonzero(x == 0, axis=-1)[..., None]
    ranks = _st.rankdata(np.abs(x), axis=-1) - zeros
    return np.sum((x > 0) * ranks, axis=-1)


def wilcoxon(d: np.ndarray) -> tuple[float, float]:
    """Two-tailed Wilcoxon signed-rank test of d against 0 (scipy.stats.wilcoxon, zero
    differences dropped, its default): (W, p); NaN when fewer than one non-zero difference.

    Where scipy's ``method="auto"`` runs its exact permutation test (ties or zero differences
    and n <= 13), the same ``scipy.stats.permutation_test`` runs here with a vectorized
    statistic: scipy's own applies its statistic to each of the 2^n sign flips in a Python loop
    (20 s of the 41 s analysis of the default study, measured with cProfile). Same null
    distribution, same observed value, same comparison, so the same p
    (tests/python/test_study_stats.py compares it with scipy.stats.wilcoxon)."""
    d = np.asarray(d, dtype=float)
    if d.size < 2 or not np.any(d != 0):
        return math.nan, math.nan
    nonzero = np.abs(d[d != 0])
    ties_or_zeros = nonzero.size < d.size or np.unique(nonzero).size < nonzero.size
    if not ties_or_zeros or d.size > 13:
        res = _st.wilcoxon(d)
        return float(res.statistic), float(res.pvalue)
    statistic = float(_st.wilcoxon(d, method="asymptotic").statistic)  # min(W+, W-), as scipy reports it
    p = _st.permutation_test((d,), _signed_rank_plus, permutation_type="samples", vectorized=True,
                             alternative="two-sided", axis=-1).pvalue
    return statistic, float(p)


def diff_ci(d: np.ndarray) -> tuple[float, float, float]:
    """(mean, lower, upper) of the t-based CONFIDENCE interval of mean(d); NaN bounds for n < 2."""
    s = summarize(d)
    return s.mean, s.mean - s.ci, s.mean + s.ci


def paired(a: pd.Series, b: pd.Series) -> Paired:
    """Compare participant values ``a`` and ``b`` (Series indexed by participant).

    d = b - a per participant. The paired t statistic is mean(d) / (sd(d) / sqrt(n)) with n - 1
    degrees of freedom, the same as ``scipy.stats.ttest_rel(b, a)``.
    """
    bd = b.to_dict()
    keys = [k for k, v in a.items() if k in bd and math.isfinite(v) and math.isfinite(bd[k])]
    va = np.array([a[k] for k in keys], dtype=float)
    vb = np.array([bd[k] for k in keys], dtype=float)
    sa, sb = summarize(va), summarize(vb)
    d = vb - va
    t, p = paired_t(d)
    mean, lo, hi = diff_ci(d)
    w, p_w = wilcoxon(d)
    return Paired(sa, sb, change_pct(sa.mean, sb.mean), t, p, len(keys), mean, lo, hi, cohens_dz(d), w, p_w)


def holm(p_values) -> np.ndarray:
    """Holm's step-down adjusted p-values of one family (NaN entries are not in the family and stay
    NaN): sorted ascending p_(1..m), adj_(i) = max_{j <= i} min(1, (m - j + 1) p_(j))."""
    p = np.asarray(p_values, dtype=float)
    out = np.full(p.shape, math.nan)
    idx = np.nonzero(np.isfinite(p))[0]
    m = idx.size
    if m == 0:
        return out
    order = idx[np.argsort(p[idx], kind="stable")]
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out


def one_sample(values) -> tuple[float, float, int]:
    """Two-tailed one-sample t-test of the finite values against 0: (mean, p, n)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    _, p = paired_t(v)
    return (float(v.mean()) if v.size else math.nan), p, int(v.size)


def stars(p: float) -> str:
    """Significance marks: * p<0.05, ** p<0.01, *** p<0.001, '' otherwise or NaN."""
    if not math.isfinite(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else ""


def participant_values(metrics: pd.DataFrame) -> pd.DataFrame:
    """Long metrics (one row per trial and metric) -> one mean per participant, cell and metric.

    Returns a DataFrame with columns participant, condition, P, V, metric, value (NaN trials are
    left out of a mean; a participant with only NaN trials in a cell gets NaN).
    """
    sums: dict[tuple, list[float]] = {}
    cols = [metrics[c].tolist() for c in ("participant", "condition", "P", "V", "metric", "value")]
    for pid, c, P, V, m, v in zip(*cols):
        acc = sums.setdefault((str(pid), str(c), int(P), int(V), str(m)), [0.0, 0])
        if v == v:  # not NaN
            acc[0] += float(v)
            acc[1] += 1
    rows = [(*k, acc[0] / acc[1] if acc[1] else math.nan) for k, acc in sorted(sums.items())]
    return pd.DataFrame(rows, columns=["participant", "condition", "P", "V", "metric", "value"])


@dataclass(frozen=True)
class CellFlags:
    """What happened to the trials of one (condition, P, V) cell."""

    trials: int = 0
    incomplete: int = 0   #: trials that did not complete (time limit, stall, protective stop)
    stalled: int = 0      #: trials that stalled (a subset of incomplete, or unknown -> 0)

    @property
    def clean(self) -> bool:
        """Every trial of the cell completed (and none stalled)."""
        return self.incomplete == 0 and self.stalled == 0

    def mark(self) -> str:
        """'' for a clean cell; '†' with incomplete trials; '‡' with stalled ones (both: '†‡')."""
        return ("†" if self.incomplete else "") + ("‡" if self.stalled else "")

    def text(self) -> str:
        """'3/12 incomplete, 2 stalled' style, '' for a clean cell."""
        if self.clean:
            return ""
        out = f"{self.incomplete}/{self.trials} incomplete"
        return out + (f", {self.stalled} stalled" if self.stalled else "")


def cell_flags(metrics: pd.DataFrame) -> dict[tuple[str, int, int], CellFlags]:
    """Trial counts per (condition, P, V) from long metrics (``completed`` and ``stalled`` rows)."""
    out: dict[tuple[str, int, int], list[int]] = {}
    sub = metrics[metrics["metric"].isin(["completed", "stalled"])]
    for c, P, V, m, v in zip(sub["condition"], sub["P"], sub["V"], sub["metric"], sub["value"]):
        acc = out.setdefault((str(c), int(P), int(V)), [0, 0, 0])
        if m == "completed":
            acc[0] += 1
            acc[1] += 0 if v == 1 else 1
        elif v == v and v > 0:
            acc[2] += 1
    return {k: CellFlags(*v) for k, v in out.items()}


class CellIndex:
    """Participant values looked up by (condition, P, V, metric) without rescanning the frame,
    with the cell's :class:`CellFlags` when given."""

    def __init__(self, pv: pd.DataFrame, flags: Mapping[tuple[str, int, int], CellFlags] | None = None):
        self._flags = dict(flags or {})
        groups: dict[tuple, tuple[list, list]] = {}
        cols = [pv[c].tolist() for c in ("participant", "condition", "P", "V", "metric", "value")]
        for pid, c, P, V, m, v in zip(*cols):
            ids, vals = groups.setdefault((str(c), int(P), int(V), str(m)), ([], []))
            ids.append(str(pid))
            vals.append(float(v))
        self._cells = {k: pd.Series(vals, index=pd.Index(ids, dtype=object, name="participant"),
                                    name="value", dtype=float)
                       for k, (ids, vals) in groups.items()}

    def get(self, condition: str, P: int, V: int, metric: str) -> pd.Series:
        return self._cells.get((condition, int(P), int(V), metric), pd.Series(dtype=float))

    def flags(self, condition: str, P: int, V: int) -> CellFlags:
        """The cell's trial counts (an empty CellFlags when unknown)."""
        return self._flags.get((condition, int(P), int(V)), CellFlags())

    def cells(self) -> set[tuple[str, int, int]]:
        """(condition, P, V) of every cell present."""
        return {k[:3] for k in self._cells}


def cell_series(pv, condition: str, P: int, V: int, metric: str) -> pd.Series:
    """The participant values of one cell and metric, indexed by participant.

    ``pv`` is a participant-values DataFrame or a :class:`CellIndex` of one (faster when repeated).
    """
    if isinstance(pv, CellIndex):
        return pv.get(condition, P, V, metric)
    m = pv[(pv["condition"] == condition) & (pv["P"] == P) & (pv["V"] == V) & (pv["metric"] == metric)]
    return m.set_index("participant")["value"]
