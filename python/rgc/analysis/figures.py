"""Figures (matplotlib, Agg) in the spirit of the paper's Figs. 7, 8, 9 and 10, sized for a
two-column paper (full text width, 7.0 in) and written as PNG at :data:`DPI` and as SVG.

* ``study1_modalities`` (Fig. 7): tracking metrics of verbal_only, physical_only and the
  combined baseline per regime.
* ``study2_controllers`` (Fig. 9): the same metrics for baseline, adaptive and the ablations.
* ``guidance_patterns`` (Fig. 10, after Fig. 17): the forces, speaking frequency and
  instructional/encouraging ratio per regime, with the therapist's values at (0,0) and (1,1).
* ``timeline_<condition>_P<P>V<V>`` (Fig. 8): one trial per cell: utterances, forces, errors,
  P_hat / V_hat and A_p over time.

In the summary figures every participant's value is a small point, and the mean across
participants with its t-based 95% CI is drawn over them; a cell holding trials that did not
complete (or stalled) has a hollow mean marker and a † (‡) above it (docs/study.md, "Flagged
cells"). Panels of metrics with no value in the study (e.g. the U_p split before the controller
records it) are left out.
"""
from __future__ import annotations

import math
import os
from typing import Iterable, Mapping

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
import numpy as np

from . import stats
from .metrics import LABELS, UNITS, utterances
from .tables import THERAPIST

REGIMES = ((0, 0), (0, 1), (1, 0), (1, 1))
COLORS = {"verbal_only": "#4c72b0", "physical_only": "#dd8452", "baseline": "#55a868",
          "adaptive": "#c44e52", "adaptive_oracle": "#8172b3", "adaptive_fixed": "#937860"}
TRACKING = ("position_error", "velocity_error", "smoothness", "sparc", "completion_time")
PATTERNS = ("median_force", "median_interaction_force", "median_corrective_force", "median_cancelling_force",
            "speaking_frequency", "instr_encour_ratio")
DPI = 300             # PNG resolution [dots per inch]
WIDTH_IN = 7.0        # [in] full text width of a two-column paper (IEEE: 7.16 in)
PANEL_H_IN = 1.9      # [in] height of one row of panels
FORMATS = ("png", "svg")
MAX_LABELS = 60       # utterances drawn in a timeline (a long trial stays legible and fast)
FONT = 7              # [pt] tick and label size (a printed figure at full width)

#: Short axis names (the panel title carries the full label).
SHORT = {"position_error": "error", "velocity_error": "error", "smoothness": "std of speed", "sparc": "SPARC",
         "completion_time": "time", "median_force": "force", "median_interaction_force": "force",
         "median_corrective_force": "force", "median_cancelling_force": "force",
         "speaking_frequency": "rate", "instr_encour_ratio": "ratio"}


def axis_label(metric: str) -> str:
    """A y-axis label with its unit in brackets ([–] for a dimensionless metric)."""
    return f"{SHORT.get(metric, metric)} [{UNITS[metric] or '–'}]"


def _title(metric: str) -> str:
    return {"median_corrective_force": "Corrective part of U_p", "median_cancelling_force": "Cancelling part of U_p",
            "median_interaction_force": "Interaction force ‖F_h‖", "median_force": "Robot force ‖U_p‖",
            "smoothness": "Smoothness S (std of speed)", "sparc": "SPARC (closer to 0: smoother)",
            "instr_encour_ratio": "Instructional/encouraging"}.get(metric, LABELS[metric])


def save(fig: Figure, stem: str) -> str:
    """Write ``stem.png`` (DPI) and ``stem.svg``; returns the PNG path."""
    for ext in FORMATS:
        fig.savefig(f"{stem}.{ext}", dpi=DPI if ext == "png" else None)
    return f"{stem}.png"


def _points(ax, pv, conditions: list[str], metric: str, therapist: bool) -> bool:
    """Participant points, mean and 95% CI per (regime, condition); returns whether it drew any."""
    k = max(len(conditions), 1)
    width = 0.8 / k
    drew = False
    rng = np.random.default_rng(0)  # fixed jitter: the same figure every time
    for j, c in enumerate(conditions):
        for i, (P, V) in enumerate(REGIMES):
            vals = stats.cell_series(pv, c, P, V, metric).to_numpy(dtype=float)
            vals = vals[np.isfinite(vals)]
            if not vals.size:
                continue
            drew = True
            x = i - 0.4 + width * (j + 0.5)
            jitter = rng.uniform(-0.25, 0.25, vals.size) * width
            ax.scatter(x + jitter, vals, s=3, color=COLORS.get(c), alpha=0.45, linewidths=0, zorder=2)
            s = stats.summarize(vals)
            flags = pv.flags(c, P, V) if isinstance(pv, stats.CellIndex) else stats.CellFlags()
            face = "white" if not flags.clean else COLORS.get(c)
            ax.errorbar([x], [s.mean], yerr=[[0.0 if not math.isfinite(s.ci) else s.ci]] * 2, fmt="o", ms=3.2,
                        mfc=face, mec=COLORS.get(c), color=COLORS.get(c), elinewidth=0.9, capsize=1.5, zorder=3)
            if not flags.clean:
                top = s.mean + (s.ci if math.isfinite(s.ci) else 0.0)
                ax.annotate(flags.mark(), (x, max(top, float(vals.max()))), xytext=(0, 1.5),
                            textcoords="offset points", ha="center", va="bottom", fontsize=FONT - 1,
                            color=COLORS.get(c))
    if therapist:
        for i, (P, V) in enumerate(REGIMES):
            val = THERAPIST.get((metric, P, V))
            if val is not None:
                ax.plot([i - 0.45, i + 0.45], [val, val], "k--", lw=0.9, zorder=1)
    ax.set_xticks(range(len(REGIMES)), [f"({P},{V})" for P, V in REGIMES])
    ax.set_xlim(-0.55, len(REGIMES) - 0.45)
    ax.set_xlabel("regime (P, V)", fontsize=FONT)
    ax.set_ylabel(axis_label(metric), fontsize=FONT)
    ax.set_title(_title(metric), fontsize=FONT + 0.5)
    ax.tick_params(labelsize=FONT - 0.5, length=2)
    ax.yaxis.set_major_locator(MaxNLocator(4))
    ax.margins(y=0.12)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    return drew


def _has_values(pv, conditions, metric) -> bool:
    return any(np.isfinite(stats.cell_series(pv, c, P, V, metric).to_numpy(dtype=float)).any()
               for c in conditions for P, V in REGIMES)


def grid_figure(pv, conditions: list[str], metrics: Iterable[str], title: str,
                therapist: bool = False) -> Figure | None:
    """One panel per metric (3 per row), the legend above them; None without any condition."""
    pv = pv if isinstance(pv, stats.CellIndex) else stats.CellIndex(pv)
    present = {c for c, _, _ in pv.cells()}
    conditions = [c for c in conditions if c in present]
    metrics = [m for m in metrics if _has_values(pv, conditions, m)]
    if not conditions or not metrics:
        return None
    ncols = 3
    nrows = math.ceil(len(metrics) / ncols)
    fig = Figure(figsize=(WIDTH_IN, PANEL_H_IN * nrows + 0.75), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax, m in zip(axes.flat, metrics):
        _points(ax, pv, conditions, m, therapist)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    handles = [axes.flat[0].errorbar([], [], fmt="o", ms=3.2, color=COLORS.get(c), label=c) for c in conditions]
    handles.append(axes.flat[0].errorbar([], [], fmt="o", ms=3.2, mfc="white", color="0.3",
                                         label="† incomplete / ‡ stalled trials in the cell"))
    if therapist:
        handles += axes.flat[0].plot([], [], "k--", lw=0.9, label="therapist (Fig. 17)")
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4), fontsize=FONT,
               frameon=False, handletextpad=0.3, columnspacing=1.0)
    fig.suptitle(title, fontsize=FONT + 1.5)
    return fig


#: The summary figures: (conditions, metrics, title, file stem, therapist lines).
_NOTE = "points: participants; marker and bar: mean ± 95% CI"
SUMMARY_SPECS = (
    (("verbal_only", "physical_only", "baseline"), TRACKING,
     f"Study 1: single modality vs combined ({_NOTE})", "study1_modalities", False),
    (("baseline", "adaptive", "adaptive_oracle", "adaptive_fixed"), TRACKING,
     f"Study 2: adaptive controller vs baseline, with the ablations ({_NOTE})", "study2_controllers", False),
    (("verbal_only", "physical_only", "baseline", "adaptive", "adaptive_oracle", "adaptive_fixed"), PATTERNS,
     "Guidance vs compliance (dashed: the therapist of the observational study)", "guidance_patterns", True),
)


def summary_figure(pv, fig_dir: str, index: int) -> str | None:
    """Summary figure ``SUMMARY_SPECS[index]`` (PNG + SVG); its PNG path, None when it has no data.
    One function per figure, so that the analysis can draw them in parallel."""
    pv = pv if isinstance(pv, stats.CellIndex) else stats.CellIndex(pv)
    os.makedirs(fig_dir, exist_ok=True)
    conditions, metrics, title, stem, therapist = SUMMARY_SPECS[index]
    fig = grid_figure(pv, list(conditions), metrics, title, therapist)
    return None if fig is None else save(fig, os.path.join(fig_dir, stem))


def summary_figures(pv, fig_dir: str) -> list[str]:
    """The three summary figures (PNG + SVG); returns the PNG paths written."""
    paths = [summary_figure(pv, fig_dir, i) for i in range(len(SUMMARY_SPECS))]
    return [p for p in paths if p is not None]


def _norm(tel, name: str) -> np.ndarray | None:
    cols = [f"{name}_{a}" for a in "xyz"]
    if not all(c in tel for c in cols):
        return None
    return np.linalg.norm(np.column_stack([np.asarray(tel[c], dtype=float) for c in cols]), axis=1)


def _speech_bars(ax, events) -> list[tuple[float, str]]:
    """Utterance bars (red instructional, green encouraging); returns (onset, text) to label."""
    out = []
    for e in utterances(events)[:MAX_LABELS]:
        onset, dur = float(e.get("onset", 0.0)), float(e.get("duration", 0.0))
        color = "#c44e52" if e.get("category") == "instructional" else "#55a868"
        ax.barh(0, max(dur, 0.05), left=onset, height=0.5, color=color, alpha=0.85, linewidth=0)
        out.append((onset, str(e.get("text", ""))[:24]))
    return out


def _speech_labels(ax, labels: list[tuple[float, str]], lanes: int = 3) -> None:
    """Each utterance's text in the first of ``lanes`` rows where it overlaps no other text and
    stays inside the axes (measured on the drawn figure); text that fits nowhere is left out."""
    fig = ax.figure
    renderer = fig.canvas.get_renderer()
    right = ax.get_window_extent(renderer).x1
    pad = 2.0  # [px]
    free_from = [-math.inf] * lanes
    for onset, text in labels:
        for lane in range(lanes):
            art = ax.text(onset, 0.42 + 0.42 * lane, text, fontsize=FONT - 2, va="bottom")
            art.set_in_layout(False)
            box = art.get_window_extent(renderer)
            if box.x0 >= free_from[lane] + pad and box.x1 <= right:
                free_from[lane] = box.x1
                break
            art.remove()


def timeline_figure(tel, events: list[Mapping], title: str) -> Figure:
    """A Fig. 8-like timeline of one trial (``tel``: DataFrame or dict of column arrays)."""
    t = np.asarray(tel["t"], dtype=float)
    t_end = float(t[-1]) if t.size else 1.0
    fig = Figure(figsize=(WIDTH_IN, 5.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 1, sharex=True, gridspec_kw={"height_ratios": [1.1, 1.4, 1.4, 1.2]})
    ax = axes[0]
    ax.set_xlim(0.0, t_end)
    labels = _speech_bars(ax, events)
    ax.set_ylim(-0.4, 1.75)
    ax.set_yticks([])
    ax.set_ylabel("speech", fontsize=FONT)
    ax.plot([], [], color="#c44e52", lw=5, label="instructional")
    ax.plot([], [], color="#55a868", lw=5, label="encouraging")
    ax.legend(fontsize=FONT - 1, loc="lower left", bbox_to_anchor=(1.0, 0.0), frameon=False)

    ax = axes[1]
    # U_p first: where the cancelling term dominates, F_h lies on it and stays visible (dashed)
    for name, label, style in (("U_p", "‖U_p‖ robot", "-"), ("U_v", "‖U_v‖ verbal", "-"),
                               ("F_h", "‖F_h‖ interaction", (0, (3, 2)))):
        n = _norm(tel, name)
        if n is not None:
            ax.plot(t, n, lw=0.7, ls=style, label=label,
                    color={"U_p": "#ff7f0e", "U_v": "#2ca02c", "F_h": "#1f4e99"}[name])
    ax.set_ylabel("force [N]", fontsize=FONT)
    ax.legend(fontsize=FONT - 1, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)

    ax = axes[2]
    e, ed = _norm(tel, "e"), _norm(tel, "ed")
    if e is not None:
        ax.plot(t, 100 * e, lw=0.7, color="#4c72b0", label="‖e‖ [cm]")
    if ed is not None:
        ax.plot(t, 100 * ed, lw=0.7, color="#dd8452", label="‖ė‖ [cm/s]")
    ax.set_ylabel("error [cm], [cm/s]", fontsize=FONT)
    ax.legend(fontsize=FONT - 1, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)

    ax = axes[3]
    for col, style in (("P_hat", "-"), ("V_hat", ":"), ("A_p", "--")):  # V_hat dotted: visible on P_hat
        if col in tel:
            ax.plot(t, np.asarray(tel[col], dtype=float), style, lw=0.9 if col == "V_hat" else 0.8, label=col)
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("estimate, weight [–]", fontsize=FONT)
    ax.set_xlabel("time t [s]", fontsize=FONT)
    ax.legend(fontsize=FONT - 1, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    for a in axes:
        a.tick_params(labelsize=FONT - 0.5, length=2)
        if a is not axes[0]:
            a.yaxis.set_major_locator(MaxNLocator(4))
        for side in ("top", "right"):
            a.spines[side].set_visible(False)
    fig.suptitle(title, fontsize=FONT + 1)
    fig.canvas.draw()  # the layout settles; the speech labels are then placed where they fit
    fig.set_layout_engine("none")  # keep it: the labels were measured in this layout
    _speech_labels(axes[0], labels)
    return fig


def timeline(tel, events: list[Mapping], title: str, path: str) -> str:
    """Write the timeline of one trial to ``path`` (a .png; the .svg beside it); returns path."""
    stem = path[:-4] if path.endswith(".png") else path
    return save(timeline_figure(tel, events, title), stem)
