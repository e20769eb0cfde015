"""rgc.analysis: metrics, statistics, tables, figures and the report of a study folder.

``analyze(DIR)`` reads every finished trial under ``DIR/trials/`` and writes ``metrics.csv``,
``tables.md``, ``tables.csv``, ``hypotheses.json``, ``figures/*.png`` and ``*.svg``, and
``report.html`` (which links the figures beside it).
``report(DIR)`` rebuilds ``report.html`` (and the tables) from ``metrics.csv`` and the figures
already there. docs/study.md says how to read each output.
"""
from __future__ import annotations

import concurrent.futures as cf
import json
import math
import os
from typing import Any, Callable, Mapping

import pandas as pd

import rgc
from rgc.sim.trial import CONDITIONS

from . import figures as _figures
from . import hypotheses as _hyp
from . import report as _report
from . import stats as _stats
from . import tables as _tables
from .io import read_events, read_telemetry_columns, read_trial_info, write_json_atomic
from .metrics import EXTRA_METRICS, METRICS, default_classifier, n_rows, trial_metrics

METRIC_COLUMNS = ["participant", "condition", "P", "V", "trial", "metric", "value"]


def _study_config(out_dir: str) -> dict:
    from rgc.study import config as study_config

    path = os.path.join(out_dir, "config.toml")
    if not os.path.isdir(out_dir):
        raise rgc.ConfigError(f"{out_dir}: no such folder")
    if not os.path.exists(path):
        raise rgc.ConfigError(f"{out_dir}: not a study folder (no config.toml)")
    return study_config.resolve(study_config.read_toml(path), validate_components=False)


def finished_trials(out_dir: str) -> list[tuple[str, dict]]:
    """(trial folder, trial.json) of every finished trial under DIR/trials, sorted by id."""
    root = os.path.join(out_dir, "trials")
    if not os.path.isdir(root):
        return []
    out = []
    for name in sorted(os.listdir(root)):
        d = os.path.join(root, name)
        info = read_trial_info(d)
        if info is not None and info.get("status") == "finished":
            out.append((d, info))
    return out


def recorded_metrics(stored: Mapping[str, Any], rule: str) -> dict[str, float]:
    """The metrics a trial stored in its trial.json (null -> NaN), the ratio re-derived from its
    counts under ``rule``."""
    from .metrics import instr_encour_ratio

    m = {name: (math.nan if stored.get(name) is None else float(stored[name])) for name in METRICS + EXTRA_METRICS}
    if math.isfinite(m["n_instructional"]) and math.isfinite(m["n_encouraging"]):
        m["instr_encour_ratio"] = instr_encour_ratio(int(m["n_instructional"]), int(m["n_encouraging"]), rule)
    return m


def collect_metrics(out_dir: str, cfg: Mapping[str, Any], progress: Callable[[int, int], None] | None = None,
                    keep: set[tuple[str, str, int, int, int]] | None = None, recorded: bool = False):
    """metrics.csv rows of every finished trial, and the (telemetry, events) of the trials in ``keep``.

    ``keep`` holds (participant, condition, P, V, trial) keys whose data the timelines need. With
    ``recorded`` the metrics a trial stored in its trial.json (computed by the same
    :func:`~rgc.analysis.metrics.trial_metrics` when it ended; the ratio re-derived under the
    configured rule) are used and only the ``keep`` trials' telemetry is read; otherwise every
    trial's metrics are recomputed from its telemetry and events.
    """
    rule = cfg["analysis"]["ratio_when_no_encouraging"]
    classify = default_classifier()
    trials = finished_trials(out_dir)
    rows, kept = [], {}
    for i, (d, info) in enumerate(trials):
        key = (info["participant"], info["condition"], int(info["P"]), int(info["V"]), int(info["trial"]))
        stored = isinstance(info.get("metrics"), dict)
        if recorded and stored and not (keep is not None and key in keep):
            tel, events = None, None
        else:
            tel, events = read_telemetry_columns(d), read_events(d)
        if stored and (tel is None or not n_rows(tel)):
            m = recorded_metrics(info["metrics"], rule)  # recorded, or a trial with telemetry = "none"
        else:
            m = trial_metrics(tel, events, float(info["duration"]), bool(info["completed"]),
                              phase=info.get("phase"), ratio_rule=rule, classify=classify)
        for name in METRICS + EXTRA_METRICS:
            rows.append((*key, name, m[name]))
        if keep is not None and key in keep:
            kept[key] = (tel, events)
        if progress:
            progress(i + 1, len(trials))
    return pd.DataFrame(rows, columns=METRIC_COLUMNS), kept


def _timeline_keys(cfg: Mapping[str, Any]) -> set:
    from rgc.study import protocol

    pid = protocol.participant_id(cfg["analysis"]["timeline_participant"])
    from rgc.study.config import study_conditions

    return {(pid, c, P, V, 0) for c in study_conditions(cfg) for P, V in protocol.condition_cells(cfg, c)}


def compliance_confusion(metrics: "pd.DataFrame | str | os.PathLike", condition: str = "adaptive",
                         threshold: float = 0.5) -> pd.DataFrame:
    """Confusion matrix of the compliance estimate: trials of ``condition`` counted by their true
    regime (P, V) (rows) and the regime the controller estimated (columns).

    The estimated regime of a trial is (mean P_hat > threshold, mean V_hat > threshold), the
    means taken over the trial after its first ``metrics.ESTIMATE_SKIP_S`` s (metrics ``P_hat_mean``,
    ``V_hat_mean`` of metrics.csv; :func:`rgc.analysis.metrics.estimate_means` computes them from a
    telemetry table). ``metrics`` is the long metrics table (metrics.csv), or a study folder or the
    path of its metrics.csv. Index and columns are
    "(P,V)" strings of the four regimes; trials without an estimate are left out.
    """
    if isinstance(metrics, (str, os.PathLike)):  # a study folder (or its metrics.csv)
        path = os.fspath(metrics)
        metrics = pd.read_csv(os.path.join(path, "metrics.csv") if os.path.isdir(path) else path)
    labels = [f"({P},{V})" for P in (0, 1) for V in (0, 1)]
    out = pd.DataFrame(0, index=pd.Index(labels, name="true (P,V)"),
                       columns=pd.Index(labels, name="estimated (P_hat,V_hat)"))
    sub = metrics[(metrics["condition"] == condition) & metrics["metric"].isin(["P_hat_mean", "V_hat_mean"])]
    if sub.empty:
        return out
    wide = sub.pivot_table(index=["participant", "P", "V", "trial"], columns="metric", values="value",
                           aggfunc="first").dropna()
    for (pid, P, V, k), r in wide.iterrows():
        est = f"({int(r['P_hat_mean'] > threshold)},{int(r['V_hat_mean'] > threshold)})"
        out.loc[f"({int(P)},{int(V)})", est] += 1
    return out


def _summary(metrics: pd.DataFrame) -> dict:
    done = metrics[metrics["metric"] == "completed"]
    stalled = metrics[metrics["metric"] == "stalled"]
    return {"trials": int(len(done)), "completed": int((done["value"] == 1).sum()),
            "incomplete": int((done["value"] == 0).sum()),
            "stalled": int((stalled["value"] > 0).sum()),
            "stalled_known": bool(stalled["value"].notna().any()),
            "participants": int(metrics["participant"].nunique()),
            "conditions": [c for c in CONDITIONS if c in set(metrics["condition"])]}


def _write_tables(out_dir: str, metrics: pd.DataFrame, cfg: Mapping[str, Any]):
    pv = _stats.CellIndex(_stats.participant_values(metrics), _stats.cell_flags(metrics))
    rows = _tables.build(pv, cfg)
    rows.to_csv(os.path.join(out_dir, "tables.csv"), index=False)
    with open(os.path.join(out_dir, "tables.md"), "w", encoding="utf-8") as f:
        f.write(_tables.to_markdown(rows))
    hyps = _hyp.evaluate(pv, cfg)
    write_json_atomic(os.path.join(out_dir, "hypotheses.json"), _json_clean(hyps))
    return pv, rows, hyps


def _json_clean(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _json_clean(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_json_clean(v) for v in o]
    return o


def _existing_figures(fig_dir: str) -> tuple[list[str], list[str]]:
    if not os.path.isdir(fig_dir):
        return [], []
    names = sorted(os.listdir(fig_dir))
    order = ["study1_modalities.png", "study2_controllers.png", "guidance_patterns.png"]
    summary = [os.path.join(fig_dir, n) for n in order if n in names]
    timelines = [os.path.join(fig_dir, n) for n in names if n.startswith("timeline_") and n.endswith(".png")]
    return summary, timelines


def analyze(out_dir: str, progress: Callable[[int, int], None] | None = None,
            jobs: int | None = None, recorded: bool = False) -> dict:
    """Recompute metrics, statistics, tables, figures and the report of a study folder.

    ``jobs`` worker processes render the figures (default: one per core; 1 = in this process).
    ``recorded``: take each trial's metrics from its trial.json (:func:`collect_metrics`); the study
    run does, `rgc-study analyze` does not.
    """
    out_dir = os.fspath(out_dir)
    cfg = _study_config(out_dir)
    if len(cfg["study"]["controller_modes"]) > 1:  # side by side: each mode's study, then the comparison
        from . import compare

        results = {m: analyze(d, progress, jobs, recorded) for m, d in compare.mode_folders(out_dir).items()}
        path = compare.write(out_dir)
        return {"summary": {"trials": sum(r["summary"]["trials"] for r in results.values())}, "report": path,
                "modes": results}
    keys = _timeline_keys(cfg)
    metrics, kept = collect_metrics(out_dir, cfg, progress, keep=keys, recorded=recorded)
    if metrics.empty:
        raise rgc.ConfigError(f"{out_dir}: no finished trials under trials/")
    metrics.to_csv(os.path.join(out_dir, "metrics.csv"), index=False)
    pv, rows, hyps = _write_tables(out_dir, metrics, cfg)
    fig_dir = os.path.join(out_dir, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    for name in os.listdir(fig_dir):  # figures of an earlier analysis may name cells no longer there
        if name.endswith((".png", ".svg")):
            os.remove(os.path.join(fig_dir, name))
    jobs = max(1, os.cpu_count() or 1) if jobs is None else max(1, jobs)
    tasks = [(tel, events, f"{c}, P={P}, V={V} ({pid}, trial {k})",
              os.path.join(fig_dir, f"timeline_{c}_P{P}V{V}.png"))
             for (pid, c, P, V, k), (tel, events) in sorted(kept.items(), key=lambda kv: kv[0]) if n_rows(tel)]
    if jobs > 1 and len(tasks) > 1:
        # Rendering is most of the analysis time: every figure (the three summary figures first,
        # the slowest) is one task of a pool of worker processes.
        with cf.ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as pool:
            summary_jobs = [pool.submit(_figures.summary_figure, pv, fig_dir, i)
                       for i in range(len(_figures.SUMMARY_SPECS))]
            futures = [pool.submit(_figures.timeline, *t) for t in tasks]
            summary_figs = [p for p in (f.result() for f in summary_jobs) if p is not None]
            timelines = [f.result() for f in futures]
    else:
        summary_figs = _figures.summary_figures(pv, fig_dir)
        timelines = [_figures.timeline(*t) for t in tasks]
    summary = _summary(metrics)
    res = {"metrics": metrics, "tables": rows, "hypotheses": hyps, "summary": summary, "cfg": cfg,
           "figures": summary_figs, "timelines": timelines, "ablation_notes": _hyp.ablation_notes(pv)}
    res["report"] = rewrite_report(out_dir, res)
    return res


def rewrite_report(out_dir: str, res: Mapping[str, Any]) -> str:
    """Write report.html again from the result of :func:`analyze` (e.g. after the manifest changed),
    without recomputing tables or figures."""
    return _report.build(os.fspath(out_dir), res["tables"], res["hypotheses"], res["figures"], res["timelines"],
                         res["ablation_notes"], res["summary"], res["metrics"], res["cfg"])


def report(out_dir: str) -> str:
    """Rebuild report.html (and tables, hypotheses) from DIR/metrics.csv and DIR/figures."""
    out_dir = os.fspath(out_dir)
    cfg = _study_config(out_dir)
    if len(cfg["study"]["controller_modes"]) > 1:  # side by side: each mode's report, then the comparison
        from . import compare

        for d in compare.mode_folders(out_dir).values():
            report(d)
        return compare.write(out_dir)
    mpath = os.path.join(out_dir, "metrics.csv")
    if not os.path.exists(mpath):
        raise rgc.ConfigError(f"{out_dir}: no metrics.csv; run `rgc-study analyze {out_dir}` first")
    metrics = pd.read_csv(mpath)
    missing = [c for c in METRIC_COLUMNS if c not in metrics.columns]
    if missing:
        raise rgc.ConfigError(f"{mpath}: missing column(s) {', '.join(missing)}")
    pv, rows, hyps = _write_tables(out_dir, metrics, cfg)
    summary_figs, timelines = _existing_figures(os.path.join(out_dir, "figures"))
    return _report.build(out_dir, rows, hyps, summary_figs, timelines, _hyp.ablation_notes(pv),
                         _summary(metrics), metrics, cfg)


def load_hypotheses(out_dir: str) -> list[dict]:
    """hypotheses.json of an analysed study folder."""
    with open(os.path.join(out_dir, "hypotheses.json"), encoding="utf-8") as f:
        return json.load(f)
