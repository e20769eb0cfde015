"""Statistics of the tables: mean and t-based 95% CI, change in percent, two-tailed paired t-test.

The unit of analysis is the participant (the paper's tests are across participants): a
participant's value in a cell is the mean of their trials in that cell; a comparison pairs two
cells' values participant by participant, leaving out participants with a missing value in either.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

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
    p: float            #: two-tailed
    n: int              #: participants in the pair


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


def paired(a: pd.Series, b: pd.Series) -> Paired:
    """Compare participant values ``a`` and ``b`` (Series indexed by participant).

    The paired t statistic is mean(b - a) / (sd(b - a) / sqrt(n)) with n - 1 degrees of freedom,
    the same as ``scipy.stats.ttest_rel(b, a)``.
    """
    bd = b.to_dict()
    keys = [k for k, v in a.items() if k in bd and math.isfinite(v) and math.isfinite(bd[k])]
    va = np.array([a[k] for k in keys], dtype=float)
    vb = np.array([bd[k] for k in keys], dtype=float)
    sa, sb = summarize(va), summarize(vb)
    t, p = paired_t(vb - va)
    return Paired(sa, sb, change_pct(sa.mean, sb.mean), t, p, len(keys))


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


class CellIndex:
    """Participant values looked up by (condition, P, V, metric) without rescanning the frame."""

    def __init__(self, pv: pd.DataFrame):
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
