"""``rgc-study sweep-report DIR``: each metric against each axis, per condition and regime.

For every axis key (a zip group is plotted against its first key, a random group against each of
its keys), every metric, condition and regime (P, V): the participant's value is the mean of its
trials at that axis value (over trials per cell and over the other axes' points), then the mean
across participants with its t-based 95% CI (rgc.analysis.stats.summarize). Written:
``DIR/sweep_table.csv`` and ``DIR/sweep_report.html`` (figures embedded).
"""
from __future__ import annotations

import base64
import io
import json
import math
import os
from html import escape

import numpy as np
import pandas as pd

import rgc
from rgc.sim.trial import CONDITIONS

from . import sweep as _sweep

TABLE_FILE = "sweep_table.csv"
REPORT_FILE = "sweep_report.html"
CONDITION_ORDER = CONDITIONS  # rgc.sim.trial (the paper's four from the C++ parameter table, then the ablations)


def _x_columns(described: dict) -> list[tuple[str, str, str]]:
    """(column, key, label) of every x variable of the report."""
    out = []
    for a in described["axes"]:
        keys, cols = a["keys"], a["columns"]
        if a["kind"] == "zip":
            out.append((cols[0], keys[0], " + ".join(keys)))
        else:
            out += [(c, k, k) for c, k in zip(cols, keys)]
    return out


def summary_table(metrics: pd.DataFrame, described: dict) -> pd.DataFrame:
    """Rows: x (axis key), value, condition, P, V, metric, mean, ci95, n (participants)."""
    from rgc.analysis.stats import summarize

    rows = []
    for col, key, label in _x_columns(described):
        if col not in metrics.columns:
            raise rgc.ConfigError(f"metrics dataset lacks the axis column {col} ({key})")
        per = (metrics.groupby([col, "condition", "P", "V", "metric", "participant"], observed=True)["value"]
               .mean().reset_index())
        for (value, cond, P, V, metric), g in per.groupby([col, "condition", "P", "V", "metric"], observed=True):
            s = summarize(g["value"].to_numpy())
            rows.append({"axis": label, "key": key, "value": value, "condition": cond, "P": int(P), "V": int(V),
                         "metric": metric, "mean": s.mean, "ci95": s.ci, "n": s.n})
    return pd.DataFrame(rows, columns=["axis", "key", "value", "condition", "P", "V", "metric", "mean", "ci95", "n"])


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
               for v in values)


def _figure(table: pd.DataFrame, label: str, metrics: list[str]) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from rgc.analysis.metrics import LABELS, UNITS

    sub = table[table["axis"] == label]
    values = sorted(sub["value"].unique(), key=lambda v: (str(type(v)), v))
    numeric = _numeric(values)
    pos = {v: (float(v) if numeric else i) for i, v in enumerate(values)}
    ncols = min(4, len(metrics))
    nrows = int(math.ceil(len(metrics) / ncols))
    fig = Figure(figsize=(3.6 * ncols, 2.8 * nrows + 0.6), dpi=90)
    FigureCanvasAgg(fig)
    lines = sorted({(c, P, V) for c, P, V in sub[["condition", "P", "V"]].itertuples(index=False)},
                   key=lambda t: (CONDITION_ORDER.index(t[0]) if t[0] in CONDITION_ORDER else 99, t[1], t[2]))
    handles = []
    for i, metric in enumerate(metrics):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        m = sub[sub["metric"] == metric]
        for c, P, V in lines:
            g = m[(m["condition"] == c) & (m["P"] == P) & (m["V"] == V)].copy()
            if g.empty:
                continue
            g["x"] = g["value"].map(pos)
            g = g.sort_values("x")
            h = ax.errorbar(g["x"], g["mean"], yerr=g["ci95"].fillna(0.0), marker="o", ms=3, capsize=2, lw=1,
                            label=f"{c} P={P} V={V}")
            if i == 0:
                handles.append(h)
        unit = UNITS.get(metric, "")
        ax.set_title(LABELS.get(metric, metric) + (f" [{unit}]" if unit else ""), fontsize=8)
        ax.tick_params(labelsize=7)
        if not numeric:
            ax.set_xticks(list(pos.values()))
            ax.set_xticklabels([str(v) for v in values], fontsize=6, rotation=30)
        ax.set_xlabel(label, fontsize=7)
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=min(4, len(handles)), fontsize=7, frameon=False)
    fig.suptitle(f"metrics against {label} (mean and 95% CI across participants)", fontsize=9)
    fig.tight_layout(rect=(0, 0.08, 1, 0.96))
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _fmt(x) -> str:
    if isinstance(x, (float, np.floating)):
        return "–" if not math.isfinite(x) else f"{x:.4g}"
    return escape(str(x))


def write_report(out_dir: str | os.PathLike) -> str:
    """Write DIR/sweep_table.csv and DIR/sweep_report.html; returns the report's path."""
    from rgc.analysis.metrics import METRICS

    out_dir = os.fspath(out_dir)
    spec_path = os.path.join(out_dir, _sweep.SPEC_FILE)
    if not os.path.isfile(spec_path):
        raise rgc.ConfigError(f"{out_dir}: not a sweep folder (no {_sweep.SPEC_FILE})")
    with open(spec_path, encoding="utf-8") as f:
        described = json.load(f)
    metrics = _sweep.read_metrics(out_dir)
    table = summary_table(metrics, described)
    table.to_csv(os.path.join(out_dir, TABLE_FILE), index=False)
    finite = set(table.loc[np.isfinite(table["mean"].astype(float)), "metric"])
    shown = [m for m in METRICS if m in finite]
    undefined = [m for m in METRICS if m in set(metrics["metric"]) and m not in finite]
    manifest = {}
    mpath = os.path.join(out_dir, "manifest.json")
    if os.path.exists(mpath):
        with open(mpath, encoding="utf-8") as f:
            manifest = json.load(f)
    trials = metrics["key"].nunique()
    html = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>rgc sweep report</title>",
            "<style>body{font-family:sans-serif;max-width:1300px;margin:auto}table{border-collapse:collapse;"
            "font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
            ".small{font-size:12px;color:#555}.warn{color:#a00}</style></head><body>",
            "<h1>rgc sweep report</h1>",
            f"<p>{trials} trials read from <code>{escape(os.path.abspath(out_dir))}/metrics</code>, "
            f"{metrics['participant'].nunique()} participants, conditions "
            f"{escape(', '.join(sorted(metrics['condition'].unique())))}.</p>",
            "<p class='small'>Per axis value: each participant's mean over its trials there (and over the other "
            "axes' points), then the mean across participants ± t-based 95% CI. Simulated participants, not "
            "people.</p>"]
    failed = manifest.get("failed") or []
    if failed:
        html.append(f"<p class='warn'><b>{len(failed)} of {manifest.get('trials')} trials are missing</b> "
                    f"(failed): {escape(', '.join(str(f['trial']) for f in failed[:50]))}</p>")
    if undefined:
        html.append(f"<p class='small'>Undefined in every trial here (not plotted): {escape(', '.join(undefined))} "
                    "(e.g. completion time when no trial completed, the speech ratio without speech).</p>")
    html.append("<h2>Axes</h2><ul>" + "".join(
        f"<li>{escape(a['kind'])}: {escape(', '.join(a['keys']))} ({len(a['values'])} values; columns "
        f"<code>{escape(', '.join(a['columns']))}</code>)</li>" for a in described["axes"]) + "</ul>")
    for col, key, label in _x_columns(described):
        html.append(f"<h2>{escape(label)}</h2>")
        html.append(f"<img alt='metrics against {escape(label)}' src='data:image/png;base64,{_figure(table, label, shown)}'>")
        sub = table[(table["axis"] == label) & table["metric"].isin(shown)]
        head = "".join(f"<th>{h}</th>" for h in (escape(key), "condition", "(P,V)", "metric", "mean", "95% CI", "n"))
        body = "".join(
            f"<tr><td>{_fmt(r.value)}</td><td>{escape(r.condition)}</td><td>({r.P},{r.V})</td><td>{escape(r.metric)}</td>"
            f"<td>{_fmt(r.mean)}</td><td>±{_fmt(r.ci95)}</td><td>{r.n}</td></tr>" for r in sub.itertuples(index=False))
        html.append(f"<details><summary>table ({len(sub)} rows)</summary><table><thead><tr>{head}</tr></thead>"
                    f"<tbody>{body}</tbody></table></details>")
    html.append(f"<h2>Run</h2><pre>{escape(json.dumps(manifest, indent=2))}</pre></body></html>")
    path = os.path.join(out_dir, REPORT_FILE)
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write("\n".join(html))
    os.replace(tmp, path)
    return path
