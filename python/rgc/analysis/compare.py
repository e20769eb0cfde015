"""Paper mode and prototype mode side by side: ``DIR/report.html`` of a study run with
``[study] controller_modes = ["paper", "prototype"]`` (docs/study.md, "Paper mode and prototype
mode").

Each mode is a complete study in ``DIR/<mode>/`` (its own calibration, metrics, tables, figures
and report). Both use the same participants and the same trial seeds, so a participant's value in
a cell can be paired across the modes: the comparison section gives, per cell and metric, the
mean of each mode and the paired difference prototype − paper with its 95% CI and two-tailed
paired t-test (Holm-adjusted over every test of the section). ``DIR/comparison.csv`` has those
rows; ``DIR/report.html`` shows the outcomes, hypotheses, Tables 1-3 and figures of both modes
next to each other, and links each mode's own report.
"""
from __future__ import annotations

import datetime as _dt
import importlib
import json
import math
import os
from html import escape
from typing import Any, Mapping

import pandas as pd

import rgc

from . import stats
from . import tables as _tables
from .metrics import LABELS, UNITS

_report = importlib.import_module("rgc.analysis.report")  # the module (rgc.analysis.report is also a function)

#: Metrics compared across the modes (the paper's Sec. 2.4 and the added outcome metrics).
COMPARED = ("position_error", "velocity_error", "smoothness", "sparc", "completion_time", "median_force",
            "median_interaction_force", "speaking_frequency", "instr_encour_ratio", "completed", "progress",
            "duration", "P_hat_mean", "V_hat_mean")
COLUMNS = ["condition", "P", "V", "metric", "a", "b", "mean_a", "ci_a", "mean_b", "ci_b", "diff", "diff_lo",
           "diff_hi", "change_pct", "t", "p", "p_holm", "sig", "n"]
SUMMARY_FIGURES = ("study1_modalities", "study2_controllers", "guidance_patterns")


def mode_folders(out_dir: str) -> dict[str, str]:
    """mode -> its study folder, for a side-by-side study folder ({} for a one-mode study or a
    folder that is no study)."""
    from rgc.study import config as study_config

    path = os.path.join(out_dir, "config.toml")
    if not os.path.isfile(path):
        return {}
    try:
        cfg = study_config.resolve(study_config.read_toml(path), validate_components=False)
    except rgc.ConfigError:
        return {}
    modes = cfg["study"]["controller_modes"]
    return {m: os.path.join(out_dir, m) for m in modes} if len(modes) > 1 else {}


def _read(folder: str) -> dict[str, Any]:
    mpath = os.path.join(folder, "metrics.csv")
    if not os.path.isfile(mpath):
        raise rgc.ConfigError(f"{folder}: no metrics.csv; run `rgc-study analyze {os.path.dirname(folder)}`")
    out: dict[str, Any] = {"metrics": pd.read_csv(mpath)}
    tpath = os.path.join(folder, "tables.csv")
    out["tables"] = pd.read_csv(tpath) if os.path.isfile(tpath) else pd.DataFrame(columns=_tables.COLUMNS)
    for name, empty in (("hypotheses", []), ("manifest", {})):
        p = os.path.join(folder, f"{name}.json")
        out[name] = empty
        if os.path.isfile(p):
            with open(p, encoding="utf-8") as f:
                out[name] = json.load(f)
    return out


def compare_modes(metrics_a: pd.DataFrame, metrics_b: pd.DataFrame, a: str = "paper",
                  b: str = "prototype") -> pd.DataFrame:
    """Rows (COLUMNS) per cell and metric of :data:`COMPARED` present in both: the participant
    means of each mode, d = b − a paired by participant, its 95% CI, change %, the two-tailed paired
    t-test and its Holm adjustment over every row with a defined p."""
    ia = stats.CellIndex(stats.participant_values(metrics_a))
    ib = stats.CellIndex(stats.participant_values(metrics_b))
    order = {c: i for i, c in enumerate(_report.ORDER)}
    cells = sorted(ia.cells() & ib.cells(), key=lambda k: (order.get(k[0], 99), k[1], k[2]))
    rows = []
    for c, P, V in cells:
        for m in COMPARED:
            if m in ("P_hat_mean", "V_hat_mean") and c != "adaptive":  # no estimate (ablations: overridden)
                continue
            sa, sb = ia.get(c, P, V, m), ib.get(c, P, V, m)
            if not (sa.notna().any() or sb.notna().any()):
                continue
            r = stats.paired(sa, sb)
            rows.append({"condition": c, "P": P, "V": V, "metric": m, "a": a, "b": b,
                         "mean_a": stats.summarize(sa).mean, "ci_a": stats.summarize(sa).ci,
                         "mean_b": stats.summarize(sb).mean, "ci_b": stats.summarize(sb).ci,
                         "diff": r.diff, "diff_lo": r.diff_lo, "diff_hi": r.diff_hi, "change_pct": r.change_pct,
                         "t": r.t, "p": r.p, "p_holm": math.nan, "sig": "", "n": r.n})
    out = pd.DataFrame(rows, columns=COLUMNS)
    if not out.empty:
        out["p_holm"] = stats.holm(out["p"].to_numpy(dtype=float))
        out["sig"] = [stats.stars(p) for p in out["p_holm"]]
    return out


def _num(x: Any) -> str:
    return _tables._num(float(x)) if isinstance(x, (int, float)) else "–"


def _outcomes(data: Mapping[str, Mapping[str, Any]], folders: Mapping[str, str]) -> str:
    modes = list(data)
    tabs = {m: _report.outcomes_table(data[m]["metrics"], _report.trial_phases(folders[m])).set_index(
        ["condition", "P", "V"]) for m in modes}
    keys = list(dict.fromkeys(k for m in modes for k in tabs[m].index))
    cols = ("trials", "completed", "time_limit", "stalled_end", "other_end", "progress")
    names = {"trials": "trials", "completed": "completed", "time_limit": "time limit", "stalled_end": "stalled",
             "other_end": "other", "progress": "mean progress"}
    head = "".join(f"<th colspan='{len(cols)}'>{escape(m)}</th>" for m in modes)
    sub = "".join(f"<th>{names[c]}</th>" for _ in modes for c in cols)
    body = []
    for k in keys:
        cells = []
        flagged = False
        for m in modes:
            if k not in tabs[m].index:
                cells += ["<td>–</td>"] * len(cols)
                continue
            r = tabs[m].loc[k]
            flagged |= bool(r["incomplete"])
            for c in cols:
                v = r[c]
                text = ("–" if not math.isfinite(v) else f"{100 * v:.0f}%") if c == "progress" else \
                    ("–" if v < 0 else str(int(v)))
                cells.append(f"<td>{text}</td>")
        body.append(f"<tr{' class=flagged' if flagged else ''}><td>{escape(k[0])}</td><td>({k[1]},{k[2]})</td>"
                    + "".join(cells) + "</tr>")
    return ("<p class='small'>How each trial ended (trial.json <code>phase</code>): completed, the time limit, "
            "stalled (the controller's stall detector ended it), other (e.g. a protective stop). Progress: "
            "mean fraction of the exercise done at the end.</p>"
            f"<table><thead><tr><th rowspan='2'>Condition</th><th rowspan='2'>Regime</th>{head}</tr>"
            f"<tr>{sub}</tr></thead><tbody>{''.join(body)}</tbody></table>")


def _hypotheses(data: Mapping[str, Mapping[str, Any]]) -> str:
    modes = list(data)
    by_mode = {m: {h["id"]: h for h in data[m]["hypotheses"]} for m in modes}
    ids = list(dict.fromkeys(i for m in modes for i in by_mode[m]))
    out = ["<table><thead><tr><th>Hypothesis</th>" + "".join(f"<th>{escape(m)}</th>" for m in modes)
           + "</tr></thead><tbody>"]
    for i in ids:
        stmt = next(by_mode[m][i]["statement"] for m in modes if i in by_mode[m])
        cells = []
        for m in modes:
            h = by_mode[m].get(i)
            if h is None:
                cells.append("<td>–</td>")
                continue
            cls = _report.VERDICT_CLASS.get(h["verdict"], "untested")
            parts = "; ".join(f"{p['test']}: {_num(p.get('effect'))}, p_Holm {_tables.p_text(_f(p.get('p_holm')))}"
                              f"{' ✓' if p.get('supported') else ''}" for p in h.get("parts", []))
            cells.append(f"<td style='text-align:left'><span class='{cls}'>{escape(h['verdict'])}</span>"
                         f"<div class='small'>{escape(parts)}</div></td>")
        out.append(f"<tr><td>{escape(i)}: {escape(stmt)}</td>{''.join(cells)}</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _f(x: Any) -> float:
    return float(x) if isinstance(x, (int, float)) else math.nan


def _tables_side_by_side(data: Mapping[str, Mapping[str, Any]]) -> str:
    modes = list(data)
    key = ["table", "comparison", "P", "V", "metric"]
    frames = {m: data[m]["tables"].set_index(key) for m in modes}
    keys = list(dict.fromkeys(k for m in modes for k in frames[m].index))
    parts = []
    for table in ("table1", "table2", "table3"):
        rows = [k for k in keys if k[0] == table]
        if not rows:
            continue
        head = "".join(f"<th colspan='4'>{escape(m)}</th>" for m in modes)
        sub = "".join("<th>A</th><th>B</th><th>Change %</th><th>p_Holm (t)</th>" for _ in modes)
        body = []
        for k in rows:
            unit = f" [{UNITS[k[4]]}]" if UNITS.get(k[4]) else ""
            cells, flagged = [], False
            for m in modes:
                if k not in frames[m].index:
                    cells += ["<td>–</td>"] * 4
                    continue
                r = frames[m].loc[k]
                flagged |= bool(r["incomplete_a"] or r["incomplete_b"])
                ma = _tables.mean_ci(r["mean_a"], r["ci_a"]) + ("†" if r["incomplete_a"] else "")
                mb = _tables.mean_ci(r["mean_b"], r["ci_b"]) + ("†" if r["incomplete_b"] else "")
                ch = "–" if not math.isfinite(r["change_pct"]) else f"{r['change_pct']:+.1f}"
                sig = r["sig"] if isinstance(r["sig"], str) else ""
                cells += [f"<td>{escape(ma)}</td>", f"<td>{escape(mb)}</td>", f"<td>{ch}</td>",
                          f"<td>{_tables.p_text(r['p_holm'])} {escape(sig)}</td>"]
            body.append(f"<tr{' class=flagged' if flagged else ''}><td>{escape(k[1])}</td><td>({k[2]},{k[3]})</td>"
                        f"<td>{escape(LABELS.get(k[4], k[4]) + unit)}</td>{''.join(cells)}</tr>")
        html = (f"<table><thead><tr><th rowspan='2'>Comparison</th><th rowspan='2'>Regime</th>"
                f"<th rowspan='2'>Metric</th>{head}</tr><tr>{sub}</tr></thead><tbody>{''.join(body)}</tbody></table>")
        title = escape(_tables.TITLES[table])
        parts.append(f"<h3>{title}</h3>{html}" if table == "table2" else
                     f"<details><summary><b>{title}</b></summary>{html}</details>")
    return ("<p class='small'>Each mode's own table (mean ± 95% CI across participants, A → B within the mode, "
            "Holm within each mode's table; † the cell holds trials that did not complete). Every column of "
            "each table is in that mode's report and tables.csv.</p>" + "\n".join(parts))


#: The metrics of the compact comparison table (every metric is in the full one).
KEY_METRICS = ("completed", "progress", "position_error", "velocity_error", "smoothness", "median_force",
               "speaking_frequency")


def _compact_html(rows: pd.DataFrame, a: str, b: str) -> str:
    keyed = {(r.condition, r.P, r.V, r.metric): r for r in rows.itertuples(index=False)}
    cells = list(dict.fromkeys((r.condition, r.P, r.V) for r in rows.itertuples(index=False)))
    metrics = [m for m in KEY_METRICS if any(k[3] == m for k in keyed)]
    head = "".join(f"<th>{escape(LABELS.get(m, m.capitalize()))}{' [' + UNITS[m] + ']' if UNITS.get(m) else ''}</th>"
                   for m in metrics)
    body = []
    for c, P, V in cells:
        tds = []
        for m in metrics:
            r = keyed.get((c, P, V, m))
            tds.append("<td>–</td>" if r is None else
                       f"<td>{_tables._num(r.mean_a)} → {_tables._num(r.mean_b)} {escape(r.sig)}</td>")
        body.append(f"<tr><td>{escape(c)}</td><td>({P},{V})</td>{''.join(tds)}</tr>")
    return (f"<p class='small'>{escape(a)} → {escape(b)}: the means over participants; marks * p_Holm &lt; 0.05, "
            "** &lt; 0.01, *** &lt; 0.001 (the paired test of the full table below).</p>"
            f"<table><thead><tr><th>Condition</th><th>Regime</th>{head}</tr></thead><tbody>{''.join(body)}"
            "</tbody></table>")


def _comparison_html(rows: pd.DataFrame, a: str, b: str) -> str:
    if rows.empty:
        return "<p>No cell is in both modes.</p>"
    body = []
    for r in rows.itertuples(index=False):
        unit = f" [{UNITS[r.metric]}]" if UNITS.get(r.metric) else ""
        ch = "–" if not math.isfinite(r.change_pct) else f"{r.change_pct:+.1f}"
        body.append(f"<tr><td>{escape(r.condition)}</td><td>({r.P},{r.V})</td>"
                    f"<td>{escape(LABELS.get(r.metric, r.metric) + unit)}</td>"
                    f"<td>{escape(_tables.mean_ci(r.mean_a, r.ci_a))}</td><td>{escape(_tables.mean_ci(r.mean_b, r.ci_b))}</td>"
                    f"<td>{_tables._num(r.diff)} [{_tables._num(r.diff_lo)}, {_tables._num(r.diff_hi)}]</td>"
                    f"<td>{ch}</td><td>{_tables.p_text(r.p)}</td><td>{_tables.p_text(r.p_holm)}</td>"
                    f"<td>{escape(r.sig)}</td><td>{r.n}</td></tr>")
    m = int(pd.Series(rows["p"]).notna().sum())
    return _compact_html(rows, a, b) + (f"<details><summary><b>Every metric, with the paired differences</b>"
                                        "</summary><p class='small'>The same participants and trial seeds in both modes, so each participant's "
            f"value in a cell is paired: Δ = {escape(b)} − {escape(a)}, mean over participants with its 95% CI; "
            f"p (t) two-tailed paired t-test; p_Holm over the {m} tests of this section. Completed and "
            "progress are fractions of trials (completed 1 = every trial of the participant's cell "
            "completed); completion time averages completed trials only. In <a href='comparison.csv'>"
            "comparison.csv</a>.</p>"
            f"<table><thead><tr><th>Condition</th><th>Regime</th><th>Metric</th><th>{escape(a)}</th>"
            f"<th>{escape(b)}</th><th>Δ [95% CI]</th><th>Change %</th><th>p (t)</th><th>p_Holm</th><th>sig</th>"
            f"<th>n</th></tr></thead><tbody>{''.join(body)}</tbody></table></details>")


def _figures(out_dir: str, folders: Mapping[str, str]) -> str:
    out = []
    for stem in SUMMARY_FIGURES:
        cells = []
        for m, d in folders.items():
            path = os.path.join(d, "figures", f"{stem}.png")
            cells.append(f"<td style='text-align:center;vertical-align:top'><b>{escape(m)}</b>"
                         + (_report._figure(out_dir, path) if os.path.isfile(path) else "<p>not drawn</p>") + "</td>")
        out.append(f"<h3>{escape(stem)}</h3><table class='figs'><tr>{''.join(cells)}</tr></table>")
    return "\n".join(out)


def _calibration_text(cfg: Mapping[str, Any]) -> str:
    value = cfg["study"]["calibrate_estimator"]
    if value == "auto":
        return "auto (true in paper mode, false in prototype mode)"
    return "true" if value else "false"


def write(out_dir: str) -> str:
    """Write ``DIR/comparison.csv`` and ``DIR/report.html`` of a side-by-side study folder from
    each mode's analysed folder; returns the report's path."""
    out_dir = os.fspath(out_dir)
    folders = mode_folders(out_dir)
    if len(folders) < 2:
        raise rgc.ConfigError(f"{out_dir}: not a side-by-side study (study.controller_modes lists one mode)")
    data = {m: _read(d) for m, d in folders.items()}
    modes = list(folders)
    a, b = modes[0], modes[1]
    rows = compare_modes(data[a]["metrics"], data[b]["metrics"], a, b)
    rows.to_csv(os.path.join(out_dir, "comparison.csv"), index=False)
    from rgc.study import config as study_config

    cfg = study_config.resolve(study_config.read_toml(os.path.join(out_dir, "config.toml")), validate_components=False)
    links = " · ".join(f"<a href='{escape(m)}/report.html'>{escape(m)} mode: full report</a>" for m in modes)
    summ = []
    for m in modes:
        s = _report.outcomes_table(data[m]["metrics"], _report.trial_phases(folders[m]))
        verdicts = ", ".join(f"{h['id']} {h['verdict']}" for h in data[m]["hypotheses"])
        summ.append(f"<li><b>{escape(m)}</b>: {int(s['trials'].sum())} trials, {int(s['completed'].sum())} completed, "
                    f"{int(s['time_limit'].sum())} reached the time limit, {int(s['stalled_end'].sum())} stalled, "
                    f"{int(s['other_end'].sum())} ended otherwise. Hypotheses: {escape(verdicts)}.</li>")
    html = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>rgc study: paper vs prototype mode</title>",
        f"<style>{_report.CSS} table.figs td{{border:none;width:50%}}</style></head><body>",
        f"<h1>rgc study report: {' vs '.join(escape(m) for m in modes)} mode</h1>",
        f"<p class='small'>Generated {escape(_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC'))} "
        f"from <code>{escape(os.path.abspath(out_dir))}</code>. {links}.</p>",
        "<p>The same study (participants, cells, trial seeds) with the paper's controller and with the authors' "
        "prototype (docs/controller.md, “Paper mode and prototype mode”, lists every difference). The paper mode's "
        "estimator is calibrated on simulated annotated trials; the prototype keeps the authors' constants "
        f"(docs/study.md). study.calibrate_estimator = {escape(_calibration_text(cfg))}.</p>",
        "<h2>Summary</h2><ul>" + "".join(summ) + "</ul>",
        "<h2>Hypotheses</h2>", _hypotheses(data),
        "<h2>Trial outcomes per cell</h2>", _outcomes(data, folders),
        f"<h2>Comparison: {escape(b)} − {escape(a)} per cell</h2>", _comparison_html(rows, a, b),
        "<h2>Compliance estimate: confusion matrices</h2><table class='figs'><tr>"
        + "".join(f"<td style='vertical-align:top'><b>{escape(m)}</b>{_report.confusion_html(data[m]['metrics'])}</td>"
                  for m in modes) + "</tr></table>",
        "<h2>Tables</h2>", _tables_side_by_side(data),
        "<h2>Figures</h2>", _figures(out_dir, folders),
        "<h2>Configuration</h2>",
        f"<pre>{escape(_report._toml(cfg))}</pre>"
        f"<p class='small'>Each mode's resolved controller, speech, simulator and learner sections, versions and "
        f"timelines: {links}.</p>",
        "</body></html>",
    ]
    return _report.write_html(out_dir, html)
