"""The paper's evaluation metrics (Sec. 2.4), computed from one trial's telemetry and events.

Definitions (N = telemetry rows of the trial, norms are Euclidean over the 3 task-space axes):

* ``position_error``  = (1/N) sum_i ||x_i - x_ref,i||                   [m]   (MAE, Sec. 2.4)
* ``velocity_error``  = (1/N) sum_i ||xd_i - xd_ref,i||                 [m/s] (MAE_v)
* ``smoothness``      = sqrt(1/(N-1) sum_i (||xd_i|| - mu_v)^2)          [m/s] (S; lower = smoother)
* ``completion_time`` = the trial's duration                            [s]   a trial stopped at the
  time limit counts with that limit (a lower bound of its true time); ``completed`` says which.
* ``median_force``    = median_i ||U_p,i||                              [N]
  "Median force applied" (Appendix A, Fig. 17a) is the force the *instructor* applies: in the
  observational study, the therapist's force on the patient's wrist. The robot is the instructor
  here, and the force it applies is its physical guidance wrench U_p (Fig. 13: the commanded U_p
  manifests as the actuator force F_r, with F_r - U_p ~ 0). The learner's own force F_h is
  reported beside it as ``median_human_force`` (median ||F_h||), not used for the hypotheses.
* ``speaking_frequency`` = (words of all utterances) / duration          [words/s]
* ``instr_encour_ratio`` = N_inst / N_enc, utterances classified by
  :func:`rgc.language.classify` (the event's own ``category`` when the language layer is not
  installed). Rule when N_enc = 0 (``[analysis] ratio_when_no_encouraging``):
  ``divide_by_one`` (default) gives N_inst / max(N_enc, 1), i.e. N_inst, a lower bound of the
  unbounded ratio, so the trial still counts; ``undefined`` gives NaN. A trial with no utterance
  at all (physical_only) always gives NaN: there is no speech whose content could be rated.

Also written: ``completed`` (1/0), ``n_instructional``, ``n_encouraging``.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import pandas as pd

#: The metrics of the paper's tables, in table order.
METRICS = ("position_error", "velocity_error", "smoothness", "completion_time", "median_force",
           "speaking_frequency", "instr_encour_ratio")
#: Further per-trial figures written to metrics.csv.
EXTRA_METRICS = ("median_human_force", "completed", "n_instructional", "n_encouraging")

UNITS = {"position_error": "m", "velocity_error": "m/s", "smoothness": "m/s", "completion_time": "s",
         "median_force": "N", "speaking_frequency": "words/s", "instr_encour_ratio": "",
         "median_human_force": "N", "completed": "", "n_instructional": "", "n_encouraging": ""}
LABELS = {"position_error": "Position error", "velocity_error": "Velocity error",
          "smoothness": "Smoothness (std |xd|)", "completion_time": "Completion time",
          "median_force": "Median robot force", "speaking_frequency": "Speaking frequency",
          "instr_encour_ratio": "Instructional/encouraging", "median_human_force": "Median human force",
          "completed": "Completed", "n_instructional": "Instructional phrases",
          "n_encouraging": "Encouraging phrases"}
#: Lower is better for these (used for "better" in the hypotheses and figure captions).
LOWER_IS_BETTER = {"position_error", "velocity_error", "smoothness", "completion_time"}

AXES = ("x", "y", "z")


def n_rows(tel) -> int:
    """Rows of a telemetry table (a DataFrame or a dict of equal-length column arrays)."""
    if isinstance(tel, pd.DataFrame):
        return len(tel)
    for v in tel.values():
        return len(v)
    return 0


def _vec(tel, name: str) -> np.ndarray:
    cols = [f"{name}_{a}" for a in AXES]
    missing = [c for c in cols if c not in tel]
    if missing:
        raise KeyError(f"telemetry lacks column(s) {', '.join(missing)}")
    return np.column_stack([np.asarray(tel[c], dtype=float) for c in cols])


def _norms(tel, name: str) -> np.ndarray:
    return np.linalg.norm(_vec(tel, name), axis=1)


def position_error(tel) -> float:
    """Mean ||x - x_ref|| over the trial [m] (Sec. 2.4, MAE)."""
    return float(np.mean(np.linalg.norm(_vec(tel, "x") - _vec(tel, "x_ref"), axis=1)))


def velocity_error(tel) -> float:
    """Mean ||xd - xd_ref|| over the trial [m/s] (Sec. 2.4, MAE_v)."""
    return float(np.mean(np.linalg.norm(_vec(tel, "xd") - _vec(tel, "xd_ref"), axis=1)))


def smoothness(tel) -> float:
    """Sample standard deviation (N - 1) of the speed ||xd|| [m/s] (Sec. 2.4, S)."""
    speed = _norms(tel, "xd")
    return float(np.std(speed, ddof=1)) if speed.size > 1 else math.nan


def median_force(tel) -> float:
    """Median of the robot's physical guidance force ||U_p|| [N] (Fig. 17a; see module doc)."""
    return float(np.median(_norms(tel, "U_p")))


def median_human_force(tel) -> float:
    """Median of the learner's force ||F_h|| at the end-effector [N]."""
    return float(np.median(_norms(tel, "F_h")))


def utterances(events: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The utterance events of a trial."""
    return [e for e in events if e.get("type") == "utterance"]


def word_count(event: Mapping[str, Any]) -> int:
    """Words of an utterance: its ``words`` field, else the whitespace-separated tokens of its text."""
    if event.get("words") is not None:
        return int(event["words"])
    return len(str(event.get("text", "")).split())


def default_classifier() -> Callable[[str], str] | None:
    """:func:`rgc.language.classify` when the language layer is installed, else None."""
    try:
        from rgc.language import classify
    except (ModuleNotFoundError, ImportError):
        return None
    return classify


def categorize(events: Iterable[Mapping[str, Any]],
               classify: Callable[[str], str] | None = None) -> tuple[int, int]:
    """(N_inst, N_enc) of a trial's utterances; ``classify(text)`` wins over the event's category."""
    n_inst = n_enc = 0
    for e in utterances(events):
        cat = classify(str(e.get("text", ""))) if classify is not None else e.get("category")
        if cat == "instructional":
            n_inst += 1
        elif cat == "encouraging":
            n_enc += 1
        else:
            raise ValueError(f"utterance {e.get('text')!r} has no category (got {cat!r})")
    return n_inst, n_enc


def speaking_frequency(events: Iterable[Mapping[str, Any]], duration: float) -> float:
    """Words spoken per second of the trial [words/s] (Sec. 2.4)."""
    if not duration > 0:
        return math.nan
    return sum(word_count(e) for e in utterances(events)) / float(duration)


def instr_encour_ratio(n_inst: int, n_enc: int, rule: str = "divide_by_one") -> float:
    """R = N_inst / N_enc (Sec. 2.4) with the documented rule for N_enc = 0 (module doc)."""
    if n_inst + n_enc == 0:
        return math.nan
    if n_enc == 0:
        if rule == "divide_by_one":
            return float(n_inst)
        if rule == "undefined":
            return math.nan
        raise ValueError(f"unknown ratio rule {rule!r}")
    return n_inst / n_enc


def trial_metrics(tel, events: Iterable[Mapping[str, Any]], duration: float,
                  completed: bool, *, ratio_rule: str = "divide_by_one",
                  classify: Callable[[str], str] | None = None) -> dict[str, float]:
    """Every metric of one trial (METRICS then EXTRA_METRICS) as a dict name -> value.

    ``tel`` is the telemetry as a DataFrame or as a dict of column arrays.
    """
    events = list(events)
    n_inst, n_enc = categorize(events, classify)
    empty = n_rows(tel) == 0
    return {
        "position_error": math.nan if empty else position_error(tel),
        "velocity_error": math.nan if empty else velocity_error(tel),
        "smoothness": math.nan if empty else smoothness(tel),
        "completion_time": float(duration),
        "median_force": math.nan if empty else median_force(tel),
        "speaking_frequency": speaking_frequency(events, duration),
        "instr_encour_ratio": instr_encour_ratio(n_inst, n_enc, ratio_rule),
        "median_human_force": math.nan if empty else median_human_force(tel),
        "completed": 1.0 if completed else 0.0,
        "n_instructional": float(n_inst),
        "n_encouraging": float(n_enc),
    }
