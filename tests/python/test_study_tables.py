"""Table layout (Tables 1-3), therapist values, and the hypothesis verdicts on constructed data."""
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as st

from rgc.analysis import hypotheses, metrics, stats, tables
from rgc.study import config, protocol

IDS = [f"p{i:02d}" for i in range(1, 9)]


def constructed_values(effect):
    """Participant values: value = base(cell) * (1 + noise); effect(cond, P, V, metric) -> base."""
    cfg = config.resolve({"study": {"participants": len(IDS)}})
    rng = np.random.default_rng(0)
    rows = []
    for cond in config.study_conditions(cfg):
        for P, V in protocol.condition_cells(cfg, cond):
            for m in metrics.METRICS:
                base = effect(cond, P, V, m)
                for pid in IDS:
                    rows.append((pid, cond, P, V, m, base * (1 + 0.05 * rng.normal())))
    return cfg, pd.DataFrame(rows, columns=["participant", "condition", "P", "V", "metric", "value"])


def paper_like(cond, P, V, m):
    # Errors fall with compliance; the baseline helps most where the single channel is ignored;
    # the adaptive controller is 30% better than the baseline except at (1,1).
    if m in ("speaking_frequency", "instr_encour_ratio", "median_force"):
        return 2.0 - 0.6 * (P + V) if cond == "adaptive" else 1.0
    base = 1.0 - 0.3 * P - 0.3 * V
    if cond == "verbal_only":
        return base * (2.0 if V == 0 else 1.1)
    if cond == "physical_only":
        return base * (2.0 if P == 0 else 1.1)
    if cond == "adaptive":
        return base * (0.7 if (P, V) != (1, 1) else 1.0)
    return base


def test_layout_and_numbers():
    cfg, pv = constructed_values(paper_like)
    rows = tables.build(pv, cfg)
    assert list(rows.columns) == tables.COLUMNS
    t1 = rows[rows.table == "table1"]
    assert set(t1.comparison) == {"verbal_only -> baseline", "physical_only -> baseline"}
    assert set(map(tuple, t1[t1.a == "verbal_only"][["P", "V"]].drop_duplicates().to_numpy())) == {(1, 0), (1, 1)}
    assert set(map(tuple, t1[t1.a == "physical_only"][["P", "V"]].drop_duplicates().to_numpy())) == {(0, 1), (1, 1)}
    t2 = rows[rows.table == "table2"]
    assert len(t2) == 4 * len(metrics.METRICS) and set(t2.comparison) == {"baseline -> adaptive"}
    t3 = rows[rows.table == "table3"]
    assert set(t3.b) == {"adaptive_oracle", "adaptive_fixed"} and set(t3.a) == {"baseline", "adaptive"}
    # one row recomputed independently
    r = t2[(t2.P == 0) & (t2.V == 0) & (t2.metric == "position_error")].iloc[0]
    a = pv[(pv.condition == "baseline") & (pv.P == 0) & (pv.V == 0) & (pv.metric == "position_error")].sort_values("participant")
    b = pv[(pv.condition == "adaptive") & (pv.P == 0) & (pv.V == 0) & (pv.metric == "position_error")].sort_values("participant")
    assert r.p == pytest.approx(st.ttest_rel(b.value.to_numpy(), a.value.to_numpy()).pvalue)
    assert r.change_pct == pytest.approx(100 * (b.value.mean() - a.value.mean()) / a.value.mean())
    assert r.sig == stats.stars(r.p) == "***"
    assert r.n == len(IDS)
    # therapist values only in Table 2, at (0,0) and (1,1), for the three guidance metrics
    ther = t2.dropna(subset=["therapist"])
    assert {(m, p, v): x for m, p, v, x in ther[["metric", "P", "V", "therapist"]].itertuples(index=False)} == tables.THERAPIST
    assert rows[rows.table != "table2"].therapist.isna().all()


def test_markdown_and_html():
    cfg, pv = constructed_values(paper_like)
    rows = tables.build(pv, cfg)
    md = tables.to_markdown(rows)
    for title in tables.TITLES.values():
        assert f"## {title}" in md
    assert "| Metric | Regime (P,V) | A: baseline | B: adaptive | Therapist | Change % | p |  | n |" in md
    line = next(l for l in md.splitlines() if l.startswith("| Speaking frequency [words/s] | (0,0) |")
                and "1.77" in l)
    assert line.count("|") == 10
    html = tables.to_html(rows)
    assert html.count("<table>") == len(rows.groupby(["table", "comparison"]))


def test_hypotheses_on_constructed_results():
    cfg, pv = constructed_values(paper_like)
    h = {x["id"]: x for x in hypotheses.evaluate(pv, cfg)}
    assert h["H1"]["verdict"] == "supported"
    assert h["H2"]["verdict"] == "supported"
    assert h["H3"]["verdict"] == "supported" and h["H4"]["verdict"] == "supported"

    def reversed_speech(cond, P, V, m):  # speech rises with compliance: H3 must fail
        if m in ("speaking_frequency", "instr_encour_ratio"):
            return 1.0 + 0.6 * (P + V)
        return paper_like(cond, P, V, m)

    cfg, pv = constructed_values(reversed_speech)
    h = {x["id"]: x for x in hypotheses.evaluate(pv, cfg)}
    assert h["H3"]["verdict"] == "not supported"
    assert all(not p["supported"] and p["tested"] for p in h["H3"]["parts"])

    def no_difference(cond, P, V, m):  # adaptive equals baseline: H2's first parts fail
        return 1.0
    cfg, pv = constructed_values(no_difference)
    h = {x["id"]: x for x in hypotheses.evaluate(pv, cfg)}
    assert h["H2"]["verdict"] == "not supported"


def test_hypotheses_without_the_cells():
    cfg, pv = constructed_values(paper_like)
    only = pv[pv.condition.isin(["baseline", "adaptive"])]
    h = {x["id"]: x for x in hypotheses.evaluate(only, cfg)}
    assert h["H1"]["verdict"] == "not tested"
    assert h["H2"]["verdict"] == "supported"
