"""Fit the compliance filter's observation model on simulated annotated trials (paper App. A.5).

The paper fits its Gaussians P(z | X = (P, V)) (Eq. 64) to annotated observational data: trials of
combined guidance in which the patient reported their compliance. rgc's simulated study does the
same with its own population: *calibration participants* (drawn with their own seed, never the
study's participants) do trials in every regime under the controller being evaluated: by default
``adaptive_oracle``, the adaptive controller with the annotation itself as its estimate (closed
loop, as the paper's identification used combined-guidance recordings; the filter being fitted is
not in the loop, so the fit does not depend on itself). ``condition = "baseline"`` is the earlier
open-loop choice. Each trial's regime is its annotation; z is built from the recorded errors at the
filter's rate; Eq. (64) gives mean and covariance per state (rgc.identify.fits). The transition
model (Tables 3-5) is kept. The fit also records the ranges of the transition inputs |U_p|, |U_v|
seen in those trials (``calibration.ranges``: 1st, 50th and 99th percentiles and the maximum [N]).

Without this step the filter would judge the simulated learners by the therapist's patient: the
paper's error scale (centimetres) is several times the simulated learners', so every learner would
look compliant. docs/simulation.md, "Estimator calibration".
"""
from __future__ import annotations

import copy
from typing import Any, Callable, Mapping

import numpy as np

import rgc

from .population import sample_participants

REGIMES = ((0, 0), (0, 1), (1, 0), (1, 1))
#: Calibration conditions: adaptive_oracle (the default), adaptive_rotated (the estimate held at each
#: regime in turn, docs/estimator.md), and the study's adaptive, baseline and physical_only.
CONDITIONS = ("adaptive_oracle", "adaptive_rotated", "adaptive", "baseline", "physical_only")


def calibrate_estimator(config: Mapping[str, Any] | None = None, participants: int = 4, seed: int = 1_000_003,
                        population: Mapping[str, Any] | None = None, features: str = "error_vector",
                        condition: str = "adaptive_oracle", rate_hz: float = 100.0,
                        response_window_s: float = 2.0, response_smoothing: float = 0.5,
                        progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Observation model fitted on simulated annotated trials.

    ``config`` is a run_trial config (its ``learner`` section is replaced by each calibration
    participant). Returns the ``[estimator]`` entries ``features``, ``mean`` (4 x d, rgc state order)
    and ``covariance`` (4 x d x d), plus ``calibration`` (what was fitted on: participants, seed,
    samples per state, log-likelihoods). With ``response_window_s`` > 0 (the default, 2 s) also the
    instruction response (docs/estimator.md): ``response_window_s``, ``response_smoothing`` and the
    per-state Gaussian of the held response, ``response_mean``, ``response_sd`` [N], fitted on the
    same trials' rows (the held response computed from their speaking flag, rollout impulse and
    F_h by rgc.reference.estimator.held_responses, as the filter computes it).
    """
    from rgc.identify.fits import features_of, fit_observations
    from rgc.reference.estimator import held_responses

    from .trial import run_trial

    if participants < 1:
        raise rgc.ConfigError(f"calibration.participants: must be >= 1, got {participants}")
    if features not in ("error_vector", "log_norms"):
        raise rgc.ConfigError(f"calibration.features: must be error_vector or log_norms, got {features!r}")
    if condition not in CONDITIONS:
        raise rgc.ConfigError(f"calibration.condition: must be one of {', '.join(CONDITIONS)}, got {condition!r}")
    if not (np.isfinite(response_window_s) and response_window_s >= 0):
        raise rgc.ConfigError(f"calibration.response_window_s: must be >= 0 (0 = off), got {response_window_s}")
    if not 0.0 < response_smoothing <= 1.0:
        raise rgc.ConfigError(f"calibration.response_smoothing: must be in (0, 1], got {response_smoothing}")
    people = sample_participants(int(participants), int(seed), dict(population) if population else None)
    zs, labels, U_p_norms, U_v_norms, responses = [], [], [], [], []
    total, done = len(people) * len(REGIMES), 0
    for j, person in enumerate(people):
        for r_index, (P, V) in enumerate(REGIMES):
            cfg = copy.deepcopy(dict(config or {}))
            cfg["learner"] = person
            cfg.pop("ablation", None)
            run_as = condition
            if condition == "adaptive_rotated":
                # The estimate held at another regime in each trial: participant j in regime r has
                # the allocation of regime (r + j) mod 4, so 4 participants cover every (true, held) pair.
                Ph, Vh = REGIMES[(r_index + j) % len(REGIMES)]
                cfg["ablation"] = {"estimator": "fixed", "P_hat": float(Ph), "V_hat": float(Vh)}
                run_as = "adaptive_fixed"
            r = run_trial(run_as, P, V, seed=int(seed) + 7919 * done, config=cfg)
            tel = r.telemetry
            # The filter's view: samples at its rate (telemetry rows are every decimation-th tick).
            step = max(1, int(round((1.0 / rate_hz) / max(np.median(np.diff(tel["t"].to_numpy())), 1e-9))))
            tel = tel.iloc[::step]
            e = tel[["e_x", "e_y", "e_z"]].to_numpy()
            ed = tel[["ed_x", "ed_y", "ed_z"]].to_numpy()
            F_h = tel[["F_h_x", "F_h_y", "F_h_z"]].to_numpy()
            U_v = tel[["U_v_x", "U_v_y", "U_v_z"]].to_numpy()
            zs.append(features_of(features, e, ed, F_h, U_v))
            U_p_norms.append(np.linalg.norm(tel[["U_p_x", "U_p_y", "U_p_z"]].to_numpy(), axis=1))
            U_v_norms.append(np.linalg.norm(U_v, axis=1))
            labels.append(np.full(len(tel), 2 * P + V))
            if response_window_s > 0:
                responses.append(held_responses(
                    tel["t"].to_numpy(), tel["speaking"].to_numpy() > 0.5,
                    tel[["rollout_impulse_x", "rollout_impulse_y", "rollout_impulse_z"]].to_numpy(), F_h,
                    response_window_s, response_smoothing))
            done += 1
            if progress is not None:
                progress(done, total)
    try:
        fit = fit_observations(features, np.concatenate(zs), np.concatenate(labels))
    except ValueError as exc:  # e.g. a regime whose trials never moved (all-zero errors)
        raise rgc.ConfigError(f"calibration (condition {condition!r}): cannot fit the observation model: {exc}; "
                              f"check that the calibration trials move (or use condition 'baseline')") from None

    def summary(x):
        x = np.concatenate(x)
        return {"p01": float(np.percentile(x, 1)), "p50": float(np.percentile(x, 50)),
                "p99": float(np.percentile(x, 99)), "max": float(np.max(x))}

    response: dict[str, Any] = {}
    counts: list[int] = []
    if response_window_s > 0:
        h, lab = np.concatenate(responses), np.concatenate(labels)
        ok = np.isfinite(h)
        counts = [int(np.sum(ok & (lab == i))) for i in range(len(REGIMES))]
        if np.sum(ok) >= 2 and np.std(h[ok]) > 0:
            # A state whose trials gave no response (short trials that spoke too little) gets the
            # pooled Gaussian: the response then says nothing for or against that state alone.
            pooled = (float(np.mean(h[ok])), float(np.std(h[ok], ddof=1)))
            fits = [(float(np.mean(h[ok & (lab == i)])), float(np.std(h[ok & (lab == i)], ddof=1)))
                    if counts[i] >= 2 and np.std(h[ok & (lab == i)]) > 0 else pooled for i in range(len(REGIMES))]
            response = {"response_window_s": float(response_window_s), "response_smoothing": float(response_smoothing),
                        "response_mean": [m for m, _ in fits], "response_sd": [sd for _, sd in fits]}
        else:  # no responses at all: fitted without it (recorded)
            response = {"response_window_s": 0.0}
    return {
        "features": features,
        **response,
        "mean": fit.mean.tolist(),
        "covariance": fit.covariance.tolist(),
        "calibration": {
            "participants": int(participants), "seed": int(seed), "condition": condition,
            "samples_per_state": [int(c) for c in fit.counts],
            "log_likelihood": [float(v) for v in fit.log_likelihood],
            "ranges": {"U_p_N": summary(U_p_norms), "U_v_N": summary(U_v_norms)},
            **({"response_samples_per_state": counts} if counts else {}),
        },
    }
