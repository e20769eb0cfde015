"""Safety parameters from config: ``[safety]`` tables -> :class:`rgc.SafetyParams` (docs/safety.md).

One loader for every place a safety table is read (the simulator's ``sim.safety``, the hardware
config's ``[safety]``). Values are type-checked strictly (a string is never a number or a boolean,
``true`` is never an integer), unknown keys are errors naming the key, and the C++
``SafetyParams::validate`` runs last: a value beyond its ceiling (:data:`rgc.SAFETY_CEILINGS`) is
refused with the field named unless the operator passed ``--override-safety-limits``, which no
config file can set. :func:`override_record` is what a trial records (trial.json) and prints then.
"""
from __future__ import annotations

import math
import sys
from typing import Any, Mapping

import numpy as np

from . import _core

ConfigError = _core.ConfigError

#: Name of the operator flag that allows values beyond the ceilings (CLI: --override-safety-limits).
OVERRIDE_FLAG = "--override-safety-limits"


def expect_bool(field: str, value: Any) -> bool:
    """``value`` if it is a TOML/Python boolean; else ConfigError naming ``field`` (``"no"`` is an error)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ConfigError(f"{field}: expected true or false (got {value!r})")


def expect_like(field: str, value: Any, default: Any) -> Any:
    """``value`` checked against the type of ``default``: bool strictly, int (no bool, no float
    with a fraction), float (finite, ints accepted), str, 3-vectors. ConfigError naming ``field``."""
    if isinstance(default, (bool, np.bool_)):
        return expect_bool(field, value)
    if isinstance(default, (int, np.integer)):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise ConfigError(f"{field}: expected an integer (got {value!r})")
        return int(value)
    if isinstance(default, (float, np.floating)):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ConfigError(f"{field}: expected a number (got {value!r})")
        if not math.isfinite(float(value)):
            raise ConfigError(f"{field}: not finite (got {value!r})")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{field}: expected a string (got {value!r})")
        return value
    if isinstance(default, np.ndarray):
        if isinstance(value, (str, bool)) or any(isinstance(v, (str, bool)) for v in np.ravel(np.asarray(value, dtype=object))):
            raise ConfigError(f"{field}: expected {default.size} numbers (got {value!r})")
        a = np.asarray(value, dtype=float)
        if a.shape != default.shape or not np.all(np.isfinite(a)):
            raise ConfigError(f"{field}: expected {default.size} finite numbers (got {value!r})")
        return a
    return value


#: The fields of rgc.SafetyParams a config table may set, with their types (from the defaults).
_FIELDS = ("max_force", "max_torque", "stop_force", "over_force_confirm_s", "max_tcp_speed", "max_tcp_acceleration",
           "max_tcp_angular_speed", "max_tcp_angular_acceleration", "max_joint_speed", "stop_acceleration",
           "stale_stop_ticks", "force_hold_ticks")


def load_safety_params(table: Mapping[str, Any] | None, section: str = "safety",
                       override_safety_limits: bool = False) -> "_core.SafetyParams":
    """rgc.SafetyParams from a config table of its field names, plus the box as
    ``workspace_lower`` / ``workspace_upper`` [m] (3 numbers each, base frame).

    \\throws rgc.ConfigError naming ``<section>.<key>`` (unknown key, wrong type, out of range, or
    beyond its ceiling without ``override_safety_limits``).
    """
    p = _core.SafetyParams()
    if table is None:
        table = {}
    if not isinstance(table, Mapping):
        raise ConfigError(f"{section}: expected a table of rgc.SafetyParams fields (got {table!r})")
    if "override_safety_limits" in table:
        raise ConfigError(f"{section}.override_safety_limits: cannot be set in a config file; raising a safety "
                          f"limit above its ceiling needs the explicit {OVERRIDE_FLAG} command-line flag")
    for key, value in table.items():
        field = f"{section}.{key}"
        if key in ("workspace_lower", "workspace_upper"):
            box = p.workspace
            v = expect_like(field, value, np.zeros(3))
            if key == "workspace_lower":
                box.lower = v
            else:
                box.upper = v
            p.workspace = box
        elif key in _FIELDS:
            setattr(p, key, expect_like(field, value, getattr(p, key)))
        else:
            raise ConfigError(f"{field}: unknown key (known: {', '.join(_FIELDS + ('workspace_lower', 'workspace_upper'))})")
    try:
        p.validate(override_safety_limits=bool(override_safety_limits))
    except ConfigError as exc:
        raise ConfigError(f"{section}: {exc}") from None
    return p


_STDERR = object()  # override_record's default stream: sys.stderr as it is at the call


def override_record(params: "_core.SafetyParams", override_safety_limits: bool, stream: Any = _STDERR) -> dict:
    """What trial.json records about the ceilings: ``{"override_safety_limits": bool,
    "safety_beyond_ceilings": [...]}``; with the override and a value beyond its ceiling, one
    warning line per value is printed on ``stream`` (default: the current ``sys.stderr``, looked up
    at the call, not at import: a stream captured at import may be closed by then; None: silent)."""
    if stream is _STDERR:
        stream = sys.stderr
    beyond = list(params.beyond_ceilings())
    if override_safety_limits and beyond and stream is not None:
        for item in beyond:
            print(f"warning: {OVERRIDE_FLAG}: safety limit beyond its ceiling: {item}", file=stream)
    return {"override_safety_limits": bool(override_safety_limits), "safety_beyond_ceilings": beyond}
