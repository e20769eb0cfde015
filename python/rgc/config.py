"""Controller parameter files: TOML (or a dict of the same shape) <-> :class:`rgc.ControllerParams`.

The file format is the "Controller parameter file" contract of the project (docs/controller.md)::

    defaults = "paper"                 # paper | prototype: the preset the file starts from
    mode = "adaptive"                  # adaptive | baseline | physical_only | verbal_only
    [admittance]   M = 2.0   B = 17.7  # [kg], [N s/m]; scalar (isotropic), 3-vector (diagonal) or 3x3
                   integration = "exact_zoh" | "explicit_euler"
    [gains]        K_p = 18.8  B_p = 11.4  K_v = 5.64  B_v = 4.78
    [gains.scale.baseline] physical = 4.0  verbal = 2.0          # per-mode gain scaling (optional)
    [estimator]    rate_hz, features, labeling, transition_input, a, b, c, mean, covariance, ...,
                   clock = "fixed_rate" | "loop_period", underflow_reset, stochastic_projection; b = "paper" | "prototype_executed"
                   or a 4x4 table
    [allocation]   cost_law = "paper" | "affine", c_p_coefficients, c_v_coefficients, degenerate_sum
    [rollout]      enabled, horizon_s, samples, every_k_ticks, dynamics, allocation_factor, ...
    [baseline]     allocation = "variable_admittance" | "fixed", k, fixed_A_p, held_P_hat, held_V_hat
    [passes]       repetitions, end_tolerance_s, end_tolerance_m, reversal_fraction, reversal_s,
                   reversal_speed_m_s, reversal_updates
    [force_filter] kind = "first_order" | "ewma" | "none", cutoff_hz, ewma_time_constant_s, deadband_N
    [force_limit]  enabled, limit_N, knee_fraction, give_way_time_s, recover_time_s
    [ends]         still_speed_m_s, dwell_s, slow_fraction, lead_rate, lead_max_s, stall_time_s, stall_progress
    [reference]    lookup = "projection" | "nearest_sample", turn_rule = "path" | "x_coordinate"
    [identification]   # informational (written by `rgc-study identify`): accepted and ignored

Every key not listed raises :class:`rgc.ConfigError` naming it; so do values of the wrong type or
size, non-positive-definite matrices and out-of-range numbers (the C++ ``validate()`` of each block
runs last, so the file loader and C++ agree). Other areas may add a section with
:func:`register_section`.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from . import _core

ConfigError = _core.ConfigError

# --- value parsers --------------------------------------------------------------------------


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _float(field: str, v: Any) -> float:
    if not _is_number(v):
        raise ConfigError(f"{field}: expected a number (got {v!r})")
    f = float(v)
    if not math.isfinite(f):
        raise ConfigError(f"{field}: not finite (got {v!r})")
    return f


def _int(field: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        if isinstance(v, float) and v.is_integer():
            return int(v)
        raise ConfigError(f"{field}: expected an integer (got {v!r})")
    return int(v)


def _bool(field: str, v: Any) -> bool:
    if not isinstance(v, (bool, np.bool_)):
        raise ConfigError(f"{field}: expected true or false (got {v!r})")
    return bool(v)


def _array(field: str, v: Any) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{field}: expected numbers (got {v!r})") from exc
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{field}: not finite")
    return a


def _mat3(field: str, v: Any) -> np.ndarray:
    """A scalar (isotropic), a 3-vector (diagonal) or a 3x3 matrix."""
    if isinstance(v, bool):
        raise ConfigError(f"{field}: expected a scalar, a 3-vector or a 3x3 matrix (got {v!r})")
    a = _array(field, v)
    if a.ndim == 0:
        return float(a) * np.eye(3)
    if a.shape == (3,):
        return np.diag(a)
    if a.shape == (3, 3):
        return a
    raise ConfigError(f"{field}: expected a scalar, a 3-vector or a 3x3 matrix (got shape {a.shape})")


def _spd3(field: str, v: Any) -> np.ndarray:
    a = _mat3(field, v)
    if np.max(np.abs(a - a.T)) > 1e-12 * max(1.0, np.max(np.abs(a))):
        raise ConfigError(f"{field}: not symmetric")
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        raise ConfigError(f"{field}: not positive definite") from None
    return a


def _vec(field: str, v: Any, n: int) -> np.ndarray:
    a = _array(field, v)
    if a.shape != (n,):
        raise ConfigError(f"{field}: expected {n} numbers (got shape {a.shape})")
    return a


def _mat(field: str, v: Any, shape: tuple[int, int]) -> np.ndarray:
    a = _array(field, v)
    if a.shape != shape:
        raise ConfigError(f"{field}: expected a {shape[0]}x{shape[1]} matrix (got shape {a.shape})")
    return a


def _choice(field: str, v: Any, choices: Mapping[str, Any]) -> Any:
    if not isinstance(v, str) or v not in choices:
        raise ConfigError(f"{field}: expected one of {', '.join(repr(c) for c in choices)} (got {v!r})")
    return choices[v]


def _table(field: str, v: Any) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise ConfigError(f"{field}: expected a table (got {v!r})")
    return v


def _reverse(choices: Mapping[str, Any], value: Any) -> str:
    for k, v in choices.items():
        if v == value:
            return k
    raise ConfigError(f"unknown enum value {value!r}")


MODES = {
    "adaptive": _core.ControlMode.Adaptive,
    "baseline": _core.ControlMode.Baseline,
    "physical_only": _core.ControlMode.PhysicalOnly,
    "verbal_only": _core.ControlMode.VerbalOnly,
}
COST_LAWS = {"paper": _core.CostLaw.Paper, "affine": _core.CostLaw.Affine}
ROLLOUT_DYNAMICS = {"closed_loop": _core.RolloutDynamics.ClosedLoop,
                    "verbal_channel": _core.RolloutDynamics.VerbalChannel}
ROLLOUT_PROJECTION = {"local": _core.RolloutProjection.Local, "full": _core.RolloutProjection.Full}
FORCE_FILTER = {"none": _core.ForceFilter.None_, "first_order": _core.ForceFilter.FirstOrder,
                "ewma": _core.ForceFilter.Ewma}
ADMITTANCE_INTEGRATION = {"exact_zoh": _core.AdmittanceIntegration.ExactZoh,
                          "explicit_euler": _core.AdmittanceIntegration.ExplicitEuler}
REFERENCE_LOOKUP = {"projection": _core.ReferenceLookup.Projection,
                    "nearest_sample": _core.ReferenceLookup.NearestSample}
PASS_TURN_RULE = {"path": _core.PassTurnRule.Path, "x_coordinate": _core.PassTurnRule.XCoordinate}
BASELINE_ALLOCATION = {"variable_admittance": _core.BaselineAllocation.VariableAdmittance,
                       "fixed": _core.BaselineAllocation.Fixed}
GAIN_SCALE_MODES = ("adaptive", "baseline", "physical_only", "verbal_only")


def _estimator_choices() -> dict[str, dict[str, Any]]:
    return {
        "features": {"error_vector": _core.ObservationFeatures.ErrorVector,
                     "log_norms": _core.ObservationFeatures.LogNorms},
        "labeling": {"paper": _core.TableLabeling.Paper, "prototype": _core.TableLabeling.Prototype},
        "transition_input": {"wrench_norms": _core.TransitionInput.WrenchNorms,
                             "prototype": _core.TransitionInput.Prototype},
        "clock": {"fixed_rate": _core.EstimatorClock.FixedRate, "loop_period": _core.EstimatorClock.LoopPeriod},
    }


# --- sections ---------------------------------------------------------------------------------
# Each simple section: key -> (attribute, parser); parser(field, value) -> value to assign.

_SIMPLE: dict[str, dict[str, tuple[str, Callable[[str, Any], Any]]]] = {
    "admittance": {"M": ("M", _spd3), "B": ("B", _spd3),
                   "integration": ("integration", lambda f, v: _choice(f, v, ADMITTANCE_INTEGRATION))},
    "reference": {"lookup": ("lookup", lambda f, v: _choice(f, v, REFERENCE_LOOKUP)),
                  "turn_rule": ("turn_rule", lambda f, v: _choice(f, v, PASS_TURN_RULE))},
    "allocation": {
        "cost_law": ("cost_law", lambda f, v: _choice(f, v, COST_LAWS)),
        "c_p_coefficients": ("c_p_coefficients", lambda f, v: _vec(f, v, 3)),
        "c_v_coefficients": ("c_v_coefficients", lambda f, v: _vec(f, v, 3)),
        "degenerate_sum": ("degenerate_sum", _float),
    },
    "rollout": {
        "enabled": ("enabled", _bool),
        "horizon_s": ("horizon_s", _float),
        "samples": ("samples", _int),
        "every_k_ticks": ("every_k_ticks", _int),
        "dynamics": ("dynamics", lambda f, v: _choice(f, v, ROLLOUT_DYNAMICS)),
        "allocation_factor": ("allocation_factor", _bool),
        "projection": ("projection", lambda f, v: _choice(f, v, ROLLOUT_PROJECTION)),
        "local_window_s": ("local_window_s", _float),
        "max_newton_iterations": ("max_newton_iterations", _int),
        "newton_tolerance_s": ("newton_tolerance_s", _float),
    },
    "baseline": {
        "allocation": ("allocation", lambda f, v: _choice(f, v, BASELINE_ALLOCATION)),
        "k": ("k", _float),
        "fixed_A_p": ("fixed_A_p", _float),
        "held_P_hat": ("held_P_hat", _float),
        "held_V_hat": ("held_V_hat", _float),
    },
    "passes": {"repetitions": ("repetitions", _int), "end_tolerance_s": ("end_tolerance_s", _float),
               "end_tolerance_m": ("end_tolerance_m", _float),
               "reversal_fraction": ("reversal_fraction", _float), "reversal_s": ("reversal_s", _float),
               "reversal_speed_m_s": ("reversal_speed_m_s", _float), "reversal_updates": ("reversal_updates", _int)},
    "force_filter": {"kind": ("kind", lambda f, v: _choice(f, v, FORCE_FILTER)), "cutoff_hz": ("cutoff_hz", _float),
                     "ewma_time_constant_s": ("ewma_time_constant_s", _float), "deadband_N": ("deadband_N", _float)},
    "force_limit": {"enabled": ("enabled", _bool), "limit_N": ("limit_N", _float),
                    "knee_fraction": ("knee_fraction", _float), "give_way_time_s": ("give_way_time_s", _float),
                    "recover_time_s": ("recover_time_s", _float)},
    "ends": {k: (k, _float) for k in ("still_speed_m_s", "dwell_s", "slow_fraction", "lead_rate", "lead_max_s",
                                      "stall_time_s", "stall_progress")},
}

_GAIN_KEYS = ("K_p", "B_p", "K_v", "B_v")
_ESTIMATOR_FLOATS = ("rate_hz", "transition_dt_s", "cov_scale_ref_dt", "output_smoothing_rate",
                     "observation_time_constant_s", "max_estimate_rate", "max_U_p_N", "max_U_v_N",
                     "response_window_s", "response_smoothing")
_ESTIMATOR_STATE_LISTS = ("response_mean", "response_sd")  # 4 numbers, rgc state order

_EXTRA_SECTIONS: dict[str, Callable[[Any, Mapping[str, Any]], None] | None] = {"identification": None}


def register_section(name: str, apply: Callable[[Any, Mapping[str, Any]], None] | None) -> None:
    """Accept a top-level table ``[name]``: ``apply(params, table)`` is called with it (None: ignored).

    For areas whose parameters live beside the controller's in one file (e.g. ``[safety]``).
    """
    if name in _SIMPLE or name in ("gains", "estimator", "mode", "defaults"):
        raise ValueError(f"section {name!r} belongs to the controller")
    _EXTRA_SECTIONS[name] = apply


def _check_keys(section: str, table: Mapping[str, Any], allowed) -> None:
    for key in table:
        if key not in allowed:
            where = f"{section}.{key}" if section else key
            raise ConfigError(f"unknown key '{where}' (allowed: {', '.join(sorted(allowed))})")


def _apply_gains(p, table: Mapping[str, Any]) -> None:
    _check_keys("gains", table, (*_GAIN_KEYS, "scale"))
    g = p.gains
    for key in _GAIN_KEYS:
        if key in table:
            setattr(g, key, _spd3(f"gains.{key}", table[key]))
    if "scale" in table:
        scale = _table("gains.scale", table["scale"])
        _check_keys("gains.scale", scale, GAIN_SCALE_MODES)
        for mode, entry in scale.items():
            entry = _table(f"gains.scale.{mode}", entry)
            _check_keys(f"gains.scale.{mode}", entry, ("physical", "verbal"))
            s = getattr(g, mode)
            for k in ("physical", "verbal"):
                if k in entry:
                    val = _float(f"gains.scale.{mode}.{k}", entry[k])
                    if val <= 0:
                        raise ConfigError(f"gains.scale.{mode}.{k}: must be > 0 (got {val})")
                    setattr(s, k, val)
            setattr(g, mode, s)
    p.gains = g


def _apply_estimator(p, table: Mapping[str, Any]) -> None:
    choices = _estimator_choices()
    allowed = (*_ESTIMATOR_FLOATS, *_ESTIMATOR_STATE_LISTS, *choices, "a", "b", "c", "mean", "covariance",
               "underflow_reset", "stochastic_projection")
    _check_keys("estimator", table, allowed)
    est = p.estimator
    if "features" in table:
        features = _choice("estimator.features", table["features"], choices["features"])
        if features != est.features and ("mean" not in table or "covariance" not in table):
            # The Gaussians of the other feature set are that option's defaults (docs/estimator.md).
            src = (_core.EstimatorParams.prototype_defaults()
                   if features == _core.ObservationFeatures.LogNorms else _core.EstimatorParams.paper_defaults())
            est.mean = src.mean
            est.covariance = src.covariance
        est.features = features
    for key in ("labeling", "transition_input", "clock"):
        if key in table:
            setattr(est, key, _choice(f"estimator.{key}", table[key], choices[key]))
    for key in _ESTIMATOR_FLOATS:
        if key in table:
            val = _float(f"estimator.{key}", table[key])
            if key in ("rate_hz", "transition_dt_s") and val <= 0:
                raise ConfigError(f"estimator.{key}: must be > 0 (got {val})")
            if key not in ("rate_hz", "transition_dt_s") and val < 0:
                raise ConfigError(f"estimator.{key}: must be >= 0 (got {val})")
            setattr(est, key, val)
    for key in ("underflow_reset", "stochastic_projection"):
        if key in table:
            setattr(est, key, _bool(f"estimator.{key}", table[key]))
    if "response_smoothing" in table and not 0.0 < est.response_smoothing <= 1.0:
        raise ConfigError(f"estimator.response_smoothing: must be in (0, 1] (got {est.response_smoothing})")
    for key in _ESTIMATOR_STATE_LISTS:
        if key in table:
            v = _array(f"estimator.{key}", table[key])
            if v.shape != (4,) or not np.all(np.isfinite(v)):
                raise ConfigError(f"estimator.{key}: expected 4 finite numbers in rgc state order (got {table[key]!r})")
            if key == "response_sd" and np.any(v <= 0):
                raise ConfigError(f"estimator.response_sd: every entry must be > 0 (got {table[key]!r})")
            setattr(est, key, [float(x) for x in v])
    if isinstance(table.get("b"), str):
        # Named tables: Table 4 of the paper, or the prototype's B as executed (17.7 in every logit).
        named = {"paper": lambda: _core.EstimatorParams.paper_defaults().b,
                 "prototype_executed": _core.EstimatorParams.prototype_executed_b}
        if table["b"] not in named:
            raise ConfigError(f"estimator.b: expected a 4x4 table, 'paper' or 'prototype_executed' (got {table['b']!r})")
        est.b = named[table["b"]]()
    for key in ("a", "b", "c"):
        if key in table and not (key == "b" and isinstance(table[key], str)):
            setattr(est, key, _mat(f"estimator.{key}", table[key], (4, 4)))
    dim = 6 if est.features == _core.ObservationFeatures.ErrorVector else 3
    if "mean" in table:
        m = _mat("estimator.mean", table["mean"], (4, dim))
        est.mean = [m[i] for i in range(4)]
    if "covariance" in table:
        c = _array("estimator.covariance", table["covariance"])
        if c.shape != (4, dim, dim):
            raise ConfigError(f"estimator.covariance: expected 4 matrices {dim}x{dim} (got shape {c.shape})")
        for i in range(4):
            if np.max(np.abs(c[i] - c[i].T)) > 1e-12 * max(1.0, np.max(np.abs(c[i]))):
                raise ConfigError(f"estimator.covariance[{i}]: not symmetric")
            try:
                np.linalg.cholesky(c[i])
            except np.linalg.LinAlgError:
                raise ConfigError(f"estimator.covariance[{i}]: not positive definite") from None
        est.covariance = [c[i] for i in range(4)]
    p.estimator = est


def _from_dict(d: Mapping[str, Any]):
    d = _table("parameter file", d)
    allowed = ("defaults", "mode", "gains", "estimator", *_SIMPLE, *_EXTRA_SECTIONS)
    _check_keys("", d, allowed)
    preset = d.get("defaults", "paper")
    if preset == "paper":
        p = _core.ControllerParams.paper_defaults()
    elif preset == "prototype":
        p = _core.ControllerParams.prototype_defaults()
    else:
        raise ConfigError(f"defaults: expected 'paper' or 'prototype' (got {preset!r})")
    if "mode" in d:
        p.mode = _choice("mode", d["mode"], MODES)
    for section, spec in _SIMPLE.items():
        if section not in d:
            continue
        table = _table(section, d[section])
        _check_keys(section, table, spec)
        block = getattr(p, section)
        for key, value in table.items():
            attr, parse = spec[key]
            setattr(block, attr, parse(f"{section}.{key}", value))
        setattr(p, section, block)
    if "gains" in d:
        _apply_gains(p, _table("gains", d["gains"]))
    if "estimator" in d:
        _apply_estimator(p, _table("estimator", d["estimator"]))
    for name, apply in _EXTRA_SECTIONS.items():
        if name in d and apply is not None:
            apply(p, _table(name, d[name]))
    p.validate()  # C++: names "<block>.<field>" as well
    return p


def load_controller_params(source: "str | os.PathLike | Mapping[str, Any]"):
    """A :class:`rgc.ControllerParams` from a TOML file path or a dict of the same shape.

    Raises :class:`rgc.ConfigError` naming the key (and the file) at fault.
    """
    if isinstance(source, Mapping):
        return _from_dict(source)
    path = Path(os.fspath(source))
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    try:
        return _from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _m(a) -> list:
    return np.asarray(a, dtype=float).tolist()


def dump_controller_params(p) -> dict:
    """The resolved parameters as a dict that :func:`load_controller_params` reads back unchanged
    (matrices written in full, 3x3; TOML-serializable, e.g. with ``tomli_w.dumps``)."""
    choices = _estimator_choices()
    est = p.estimator
    out: dict[str, Any] = {"mode": _reverse(MODES, p.mode)}
    out["admittance"] = {"M": _m(p.admittance.M), "B": _m(p.admittance.B),
                         "integration": _reverse(ADMITTANCE_INTEGRATION, p.admittance.integration)}
    out["reference"] = {"lookup": _reverse(REFERENCE_LOOKUP, p.reference.lookup),
                        "turn_rule": _reverse(PASS_TURN_RULE, p.reference.turn_rule)}
    g = p.gains
    out["gains"] = {k: _m(getattr(g, k)) for k in _GAIN_KEYS}
    out["gains"]["scale"] = {mode: {"physical": float(getattr(g, mode).physical),
                                    "verbal": float(getattr(g, mode).verbal)} for mode in GAIN_SCALE_MODES}
    out["estimator"] = {
        **{k: float(getattr(est, k)) for k in _ESTIMATOR_FLOATS},
        **{k: _reverse(choices[k], getattr(est, k)) for k in choices},
        "underflow_reset": bool(est.underflow_reset), "stochastic_projection": bool(est.stochastic_projection),
        **{k: [float(x) for x in getattr(est, k)] for k in _ESTIMATOR_STATE_LISTS},
        "a": _m(est.a), "b": _m(est.b), "c": _m(est.c),
        "mean": [_m(v) for v in est.mean],
        "covariance": [_m(c) for c in est.covariance],
    }
    a = p.allocation
    out["allocation"] = {"cost_law": _reverse(COST_LAWS, a.cost_law), "c_p_coefficients": _m(a.c_p_coefficients),
                         "c_v_coefficients": _m(a.c_v_coefficients), "degenerate_sum": float(a.degenerate_sum)}
    r = p.rollout
    out["rollout"] = {"enabled": bool(r.enabled), "horizon_s": float(r.horizon_s), "samples": int(r.samples),
                      "every_k_ticks": int(r.every_k_ticks), "dynamics": _reverse(ROLLOUT_DYNAMICS, r.dynamics),
                      "allocation_factor": bool(r.allocation_factor),
                      "projection": _reverse(ROLLOUT_PROJECTION, r.projection),
                      "local_window_s": float(r.local_window_s),
                      "max_newton_iterations": int(r.max_newton_iterations),
                      "newton_tolerance_s": float(r.newton_tolerance_s)}
    b = p.baseline
    out["baseline"] = {"allocation": _reverse(BASELINE_ALLOCATION, b.allocation), "k": float(b.k),
                       "fixed_A_p": float(b.fixed_A_p), "held_P_hat": float(b.held_P_hat),
                       "held_V_hat": float(b.held_V_hat)}
    out["passes"] = {"repetitions": int(p.passes.repetitions), "end_tolerance_s": float(p.passes.end_tolerance_s),
                     "end_tolerance_m": float(p.passes.end_tolerance_m),
                     "reversal_fraction": float(p.passes.reversal_fraction), "reversal_s": float(p.passes.reversal_s),
                     "reversal_speed_m_s": float(p.passes.reversal_speed_m_s),
                     "reversal_updates": int(p.passes.reversal_updates)}
    f = p.force_filter
    out["force_filter"] = {"kind": _reverse(FORCE_FILTER, f.kind), "cutoff_hz": float(f.cutoff_hz),
                           "ewma_time_constant_s": float(f.ewma_time_constant_s), "deadband_N": float(f.deadband_N)}
    fl = p.force_limit
    out["force_limit"] = {"enabled": bool(fl.enabled), "limit_N": float(fl.limit_N),
                          "knee_fraction": float(fl.knee_fraction), "give_way_time_s": float(fl.give_way_time_s),
                          "recover_time_s": float(fl.recover_time_s)}
    out["ends"] = {k: float(getattr(p.ends, k)) for k in _SIMPLE["ends"]}
    return out
