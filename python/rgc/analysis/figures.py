"""Figures (matplotlib, Agg) in the spirit of the paper's Figs. 7, 8, 9 and 10.

* ``study1_modalities.png`` (Fig. 7): tracking metrics of verbal_only, physical_only and the
  combined baseline per regime, mean +- 95% CI across participants.
* ``study2_controllers.png`` (Fig. 9): the same metrics for baseline, adaptive and the ablations.
* ``guidance_patterns.png`` (Fig. 10, after Fig. 17): median robot force, speaking frequency and
  instructional/encouraging ratio per regime, with the therapist's values at (0,0) and (1,1).
* ``timeline_<condition>_P<P>V<V>.png`` (Fig. 8): one trial per cell: utterances, forces, errors,
  P_hat / V_hat and A_p over time.
"""
from __future__ import annotations

import math
import os
from typing import Iterable, Mapping


from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from . import stats  # noqa: E402
from .metrics import LABELS, UNITS, utterances  # noqa: E402
from .tables import THERAPIST  # noqa: E402

REGIMES = ((0, 0), (0, 1), (1, 0), (1, 1))
COLORS = {"verbal_only": "#4c72b0", "physical_only": "#dd8452", "baseline": "#55a868",
          "adaptive": "#c44e52", "adaptive_oracle": "#8172b3", "adaptive_fixed": "#937860"}
TRACKING = ("position_error", "velocity_error", "smoothness", "completion_time")
PATTERNS = ("median_force", "speaking_frequency", "instr_encour_ratio")
DPI = 80
MAX_LABELS = 60  # utterances drawn in a timeline (a long trial stays legible and fast)


def _label(metric: str) -> str:
    return f"{LABELS[metric]} [{UNITS[metric]}]" if UNITS[metric] else LABELS[metric]


def _bars(ax, pv, conditions: list[str], metric: str, therapist: bool = False) -> None:
    width = 0.8 / max(len(conditions), 1)
    x = np.arange(len(REGIMES))
    for k, c in enumerate(conditions):
        means, cis = [], []
        for P, V in REGIMES:
            s = stats.summarize(stats.cell_series(pv, c, P, V, metric).to_numpy())
            means.append(s.mean)
            cis.append(0.0 if not math.isfinite(s.ci) else s.ci)
        ax.bar(x - 0.4 + width * (k + 0.5), means, width, yerr=cis, capsize=2, label=c,
               color=COLORS.get(c, None), edgecolor="none")
    if therapist:
        for i, (P, V) in enumerate(REGIMES):
            val = THERAPIST.get((metric, P, V))
            if val is not None:
                ax.plot([x[i] - 0.45, x[i] + 0.45], [val, val], "k--", lw=1.2,
                        label="therapist (Fig. 17)" if i == 0 else None)
    ax.set_xticks(x, [f"P={P}, V={V}" for P, V in REGIMES], fontsize=8)
    ax.set_title(_label(metric), fontsize=9)
    ax.tick_params(axis="y", labelsize=8)


def _grid(pv, conditions: list[str], metrics: Iterable[str], title: str, path: str,
          therapist: bool = False) -> str | None:
    present = {c for c, _, _ in pv.cells()}
    conditions = [c for c in conditions if c in present]
    metrics = list(metrics)
    if not conditions:
        return None
    fig = Figure(figsize=(3.2 * len(metrics), 3.3))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(metrics), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        _bars(ax, pv, conditions, m, therapist)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.93))
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.12, top=0.72, wspace=0.3)
    fig.savefig(path, dpi=DPI)
    return path


def summary_figures(pv, fig_dir: str) -> list[str]:
    """The three summary figures; returns the paths written."""
    pv = pv if isinstance(pv, stats.CellIndex) else stats.CellIndex(pv)
    os.makedirs(fig_dir, exist_ok=True)
    paths = [
        _grid(pv, ["verbal_only", "physical_only", "baseline"], TRACKING,
              "Study 1: single modality vs combined (mean ± 95% CI across participants)",
              os.path.join(fig_dir, "study1_modalities.png")),
        _grid(pv, ["baseline", "adaptive", "adaptive_oracle", "adaptive_fixed"], TRACKING,
              "Study 2: adaptive controller vs baseline, with the ablations",
              os.path.join(fig_dir, "study2_controllers.png")),
        _grid(pv, ["verbal_only", "physical_only", "baseline", "adaptive", "adaptive_oracle", "adaptive_fixed"],
              PATTERNS, "Guidance vs compliance (dashed: the therapist of the observational study)",
              os.path.join(fig_dir, "guidance_patterns.png"), therapist=True),
    ]
    return [p for p in paths if p]


def _norm(tel, name: str) -> np.ndarray | None:
    cols = [f"{name}_{a}" for a in "xyz"]
    if not all(c in tel for c in cols):
        return None
    return np.linalg.norm(np.column_stack([np.asarray(tel[c], dtype=float) for c in cols]), axis=1)


def timeline(tel, events: list[Mapping], title: str, path: str) -> str:
    """A Fig. 8-like timeline of one trial (``tel``: DataFrame or dict of column arrays)."""
    t = np.asarray(tel["t"], dtype=float)
    fig = Figure(figsize=(8.0, 6.4))
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 1, sharex=True, gridspec_kw={"height_ratios": [1.0, 1.4, 1.4, 1.2]})
    ax = axes[0]
    for k, e in enumerate(utterances(events)[:MAX_LABELS]):
        onset, dur = float(e.get("onset", 0.0)), float(e.get("duration", 0.0))
        color = "#c44e52" if e.get("category") == "instructional" else "#55a868"
        ax.barh(0, max(dur, 0.05), left=onset, height=0.6, color=color, alpha=0.8)
        ax.text(onset, 0.45 + 0.35 * (k % 2), str(e.get("text", ""))[:28], fontsize=6, va="bottom")
    ax.set_ylim(-0.5, 1.4)
    ax.set_yticks([])
    ax.set_ylabel("speech", fontsize=8)
    ax.plot([], [], color="#c44e52", lw=6, label="instructional")
    ax.plot([], [], color="#55a868", lw=6, label="encouraging")
    ax.legend(fontsize=7, loc="upper right", ncol=2, frameon=False)

    ax = axes[1]
    for name, label in (("F_h", "|F_h| human"), ("U_p", "|U_p| robot"), ("U_v", "|U_v| verbal")):
        n = _norm(tel, name)
        if n is not None:
            ax.plot(t, n, lw=0.8, label=label)
    ax.set_ylabel("force [N]", fontsize=8)
    ax.legend(fontsize=7, loc="upper right", ncol=3, frameon=False)

    ax = axes[2]  # one axis for both errors: cm and cm/s have the same scale here
    e, ed = _norm(tel, "e"), _norm(tel, "ed")
    if e is not None:
        ax.plot(t, 100 * e, lw=0.8, color="#4c72b0", label="|e| [cm]")
    if ed is not None:
        ax.plot(t, 100 * ed, lw=0.8, color="#dd8452", label="|ė| [cm/s]")
    ax.set_ylabel("error", fontsize=8)
    ax.legend(fontsize=7, loc="upper right", ncol=2, frameon=False)

    ax = axes[3]
    for col, style in (("P_hat", "-"), ("V_hat", "-"), ("A_p", "--")):
        if col in tel:
            ax.plot(t, np.asarray(tel[col], dtype=float), style, lw=0.9, label=col)
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("estimate", fontsize=8)
    ax.set_xlabel("t [s]", fontsize=8)
    ax.legend(fontsize=7, loc="upper right", ncol=3, frameon=False)
    for a in axes:
        a.tick_params(labelsize=7)
        a.yaxis.set_major_locator(MaxNLocator(4))
    fig.suptitle(title, fontsize=9)
    fig.subplots_adjust(left=0.09, right=0.91, bottom=0.08, top=0.93, hspace=0.12)
    fig.savefig(path, dpi=DPI)
    return path
