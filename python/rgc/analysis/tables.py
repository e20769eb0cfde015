"""Tables in the layout of the paper's Table 1 and Table 2, plus the ablation table.

* Table 1 (Study 1, research question 1): a single modality against the combined baseline, which
  adds the second modality, per regime: ``verbal_only -> baseline`` at P = study.verbal_only_P for
  each V, and ``physical_only -> baseline`` at V = study.physical_only_V for each P.
* Table 2 (Study 2, research question 2): ``baseline -> adaptive`` per regime, with the therapist's
  observational values (Appendix A, Fig. 17) where the paper gives them: at (P, V) = (0, 0) and
  (1, 1) for median force, speaking frequency and the instructional/encouraging ratio.
* Table 3 (ablations): ``baseline -> adaptive_oracle`` / ``adaptive_fixed`` and ``adaptive ->``
  each ablation, per regime.

Every row: mean +- 95% CI (t-based) of both conditions across participants, change in percent
from the first to the second, the two-tailed paired t-test p-value and its significance marks.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import pandas as pd

from . import stats
from .metrics import LABELS, METRICS, UNITS

#: Therapist values of the observational study (Appendix A, Fig. 17), keyed (metric, P, V).
THERAPIST = {
    ("median_force", 0, 0): 2.33, ("median_force", 1, 1): 1.12,
    ("speaking_frequency", 0, 0): 1.77, ("speaking_frequency", 1, 1): 0.36,
    ("instr_encour_ratio", 0, 0): 3.67, ("instr_encour_ratio", 1, 1): 1.60,
}

TITLES = {
    "table1": "Table 1. Single modality vs adding the second modality (Study 1)",
    "table2": "Table 2. Adaptive controller vs combined baseline (Study 2)",
    "table3": "Table 3. Ablations: oracle estimator and fixed weights",
}

COLUMNS = ["table", "comparison", "a", "b", "P", "V", "metric", "mean_a", "ci_a", "mean_b", "ci_b",
           "change_pct", "t", "p", "n", "sig", "therapist"]


def comparisons(cfg: Mapping[str, Any], present: set[tuple[str, int, int]]) -> list[tuple[str, str, str, int, int]]:
    """(table, a, b, P, V) of every comparison whose two cells are in ``present``."""
    s = cfg["study"]
    out = []
    vo_p, po_v = s["verbal_only_P"], s["physical_only_V"]
    for V in (0, 1):
        out.append(("table1", "verbal_only", "baseline", vo_p, V))
    for P in (0, 1):
        out.append(("table1", "physical_only", "baseline", P, po_v))
    for P, V in ((0, 0), (0, 1), (1, 0), (1, 1)):
        out.append(("table2", "baseline", "adaptive", P, V))
    for ablation in ("adaptive_oracle", "adaptive_fixed"):
        for ref in ("baseline", "adaptive"):
            for P, V in ((0, 0), (0, 1), (1, 0), (1, 1)):
                out.append(("table3", ref, ablation, P, V))
    return [c for c in out if (c[1], c[3], c[4]) in present and (c[2], c[3], c[4]) in present]


def build(pv, cfg: Mapping[str, Any]) -> pd.DataFrame:
    """All table rows (columns COLUMNS) from participant values (stats.participant_values)."""
    pv = pv if isinstance(pv, stats.CellIndex) else stats.CellIndex(pv)
    present = pv.cells()
    rows = []
    for table, a, b, P, V in comparisons(cfg, present):
        for metric in METRICS:
            r = stats.paired(stats.cell_series(pv, a, P, V, metric), stats.cell_series(pv, b, P, V, metric))
            rows.append({
                "table": table, "comparison": f"{a} -> {b}", "a": a, "b": b, "P": P, "V": V,
                "metric": metric, "mean_a": r.a.mean, "ci_a": r.a.ci, "mean_b": r.b.mean,
                "ci_b": r.b.ci, "change_pct": r.change_pct, "t": r.t, "p": r.p, "n": r.n,
                "sig": stats.stars(r.p),
                "therapist": THERAPIST.get((metric, P, V), math.nan) if table == "table2" else math.nan,
            })
    return pd.DataFrame(rows, columns=COLUMNS)


def _num(x: float) -> str:
    if x is None or not math.isfinite(x):
        return "–"
    a = abs(x)
    if a == 0:
        return "0"
    if a >= 100:
        return f"{x:.0f}"
    if a >= 1:
        return f"{x:.2f}"
    if a >= 0.01:
        return f"{x:.3f}"
    return f"{x:.2e}"


def mean_ci(mean: float, ci: float) -> str:
    """``mean ± ci`` with matching precision."""
    return f"{_num(mean)} ± {_num(ci)}"


def p_text(p: float) -> str:
    """A p-value for a table cell."""
    if not math.isfinite(p):
        return "–"
    return "<0.001" if p < 0.001 else f"{p:.3f}"


def _groups(table_rows: pd.DataFrame):
    """(table, None, None) headers and (table, comparison, rows) groups, in table order."""
    from types import SimpleNamespace

    records = [SimpleNamespace(**r) for r in table_rows.to_dict("records")]
    for table in ("table1", "table2", "table3"):
        part = [r for r in records if r.table == table]
        if not part:
            continue
        yield table, None, None
        comps = list(dict.fromkeys(r.comparison for r in part))
        for comp in comps:
            yield table, comp, [r for r in part if r.comparison == comp]


def to_markdown(table_rows: pd.DataFrame) -> str:
    """tables.md: one Markdown table per (table, comparison)."""
    out = ["# Study tables", "",
           "Mean ± 95% CI (t-based) across participants (each participant's value is the mean of "
           "their trials in the cell); change = (B - A) / A in %; p = two-tailed paired t-test "
           "across participants; * p<0.05, ** p<0.01, *** p<0.001; n = participants paired.", ""]
    for table, comp, rows in _groups(table_rows):
        if comp is None:
            out += [f"## {TITLES[table]}", ""]
            continue
        a, b = rows[0].a, rows[0].b
        out += [f"### {a} (A) -> {b} (B)", ""]
        therapist = table == "table2"
        head = ["Metric", "Regime (P,V)", f"A: {a}", f"B: {b}", "Change %", "p", "", "n"]
        if therapist:
            head.insert(4, "Therapist")
        out.append("| " + " | ".join(head) + " |")
        out.append("|" + "|".join(["---"] * len(head)) + "|")
        for metric in METRICS:
            for r in (r for r in rows if r.metric == metric):
                unit = f" [{UNITS[metric]}]" if UNITS[metric] else ""
                cells = [f"{LABELS[metric]}{unit}", f"({r.P},{r.V})", mean_ci(r.mean_a, r.ci_a),
                         mean_ci(r.mean_b, r.ci_b),
                         "–" if not math.isfinite(r.change_pct) else f"{r.change_pct:+.1f}",
                         p_text(r.p), r.sig, str(r.n)]
                if therapist:
                    cells.insert(4, _num(r.therapist))
                out.append("| " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out) + "\n"


def to_html(table_rows: pd.DataFrame) -> str:
    """The same tables as HTML fragments (for report.html)."""
    from html import escape

    parts = []
    for table, comp, rows in _groups(table_rows):
        if comp is None:
            parts.append(f"<h3>{escape(TITLES[table])}</h3>")
            continue
        a, b = rows[0].a, rows[0].b
        therapist = table == "table2"
        head = ["Metric", "Regime (P,V)", f"A: {a}", f"B: {b}"] + (["Therapist"] if therapist else []) + \
               ["Change %", "p", "", "n"]
        html = [f"<h4>{escape(a)} (A) &rarr; {escape(b)} (B)</h4>", "<table><thead><tr>"]
        html += [f"<th>{escape(h)}</th>" for h in head] + ["</tr></thead><tbody>"]
        for metric in METRICS:
            for r in (r for r in rows if r.metric == metric):
                unit = f" [{UNITS[metric]}]" if UNITS[metric] else ""
                cells = [f"{LABELS[metric]}{unit}", f"({r.P},{r.V})", mean_ci(r.mean_a, r.ci_a),
                         mean_ci(r.mean_b, r.ci_b)] + ([_num(r.therapist)] if therapist else []) + \
                        ["–" if not math.isfinite(r.change_pct) else f"{r.change_pct:+.1f}",
                         p_text(r.p), r.sig, str(r.n)]
                html.append("<tr>" + "".join(f"<td>{escape(c)}</td>" for c in cells) + "</tr>")
        html.append("</tbody></table>")
        parts.append("\n".join(html))
    return "\n".join(parts)
