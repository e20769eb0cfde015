"""The checks applied to every hardware command before it reaches speedL (Python, per period).

Until the C++ safety layer (``rgc::SafetyLayer``, include/rgc/safety.hpp) is bound in Python this
is the hardware path's command gate, with the same parameter names and the same order as
``SafetyLayer::filter_input`` / ``filter_command``:

  1. state finite (time, pose, twist) and force finite, else stop (NonFiniteState / NonFiniteForce);
  2. |F| <= stop_force, else stop (OverForce);
  3. command finite, else stop (NonFiniteCommand);
  4. clamp_norm: |v| <= max_tcp_speed, |w| <= max_tcp_angular_speed (direction kept);
  5. limit_rate: |v - v_prev| <= max_tcp_acceleration dt (same for w);
  6. workspace_clamp: outward velocity towards a face of the box limited to min(d / dt,
     sqrt(2 max_decel d)), none at or beyond a face; inward motion is never limited;
  7. output finite.

A "stop" is latched: every later call returns "stop" with a zero command (no automatic resume).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

import rgc


@dataclass
class CommandCheckParams:
    """Limits of the command check; names and defaults of ``rgc::SafetyParams``."""

    stop_force: float = 150.0                 # [N] measured |F| above this -> stop
    max_tcp_speed: float = 0.25               # [m/s]
    max_tcp_acceleration: float = 2.5         # [m/s^2] rate limit of the commanded linear velocity
    max_tcp_angular_speed: float = 0.5        # [rad/s]
    max_tcp_angular_acceleration: float = 5.0  # [rad/s^2]
    stop_acceleration: float = 2.5            # [m/s^2] braking used by the workspace clamp
    workspace_lower: tuple[float, float, float] = (-0.85, -0.85, -0.10)  # [m] box in base
    workspace_upper: tuple[float, float, float] = (0.85, 0.85, 0.95)     # [m]

    def validate(self) -> "CommandCheckParams":
        for f in fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in vals):
                raise rgc.ConfigError(f"hardware config: command_check.{f.name} = {v!r}: must be finite")
            if not isinstance(v, tuple) and v <= 0:
                raise rgc.ConfigError(f"hardware config: command_check.{f.name} = {v!r}: must be > 0")
        if len(self.workspace_lower) != 3 or len(self.workspace_upper) != 3 or not all(
                lo < hi for lo, hi in zip(self.workspace_lower, self.workspace_upper)):
            raise rgc.ConfigError(
                f"hardware config: command_check.workspace_lower {self.workspace_lower} must be below "
                f"workspace_upper {self.workspace_upper} on every axis")
        return self

    @classmethod
    def from_dict(cls, d: dict) -> "CommandCheckParams":
        names = {f.name for f in fields(cls)}
        for key in d:
            if key not in names:
                raise rgc.ConfigError(f"hardware config: unknown key command_check.{key!r}")
        d = {k: (tuple(float(x) for x in v) if k.startswith("workspace") else v) for k, v in d.items()}
        return cls(**d).validate()


def _clamp_norm(v: np.ndarray, max_norm: float) -> bool:
    n = math.sqrt(float(v @ v))
    if n > max_norm:
        v *= max_norm / n
        return True
    return False


class CommandCheck:
    """Stateful gate: call once per period; see the module docstring for the order."""

    def __init__(self, params: CommandCheckParams | None = None) -> None:
        self.params = (params or CommandCheckParams()).validate()
        self.lower = np.array(self.params.workspace_lower, dtype=float)
        self.upper = np.array(self.params.workspace_upper, dtype=float)
        self.prev = np.zeros(6)  # last command sent [m/s; rad/s]
        self.fault: str | None = None
        self.fault_value = float("nan")
        self._v = np.zeros(3)

    def _stop(self, fault: str, value: float, out: np.ndarray) -> str:
        if self.fault is None:
            self.fault, self.fault_value = fault, float(value)
        out[:] = 0.0
        self.prev[:] = 0.0
        return "stop"

    def __call__(self, state, requested: np.ndarray, dt: float, out: np.ndarray) -> str:
        """Write the command to send into `out` (6,); return "ok", "limited" or "stop"."""
        p = self.params
        if self.fault is not None:
            return self._stop(self.fault, self.fault_value, out)
        x = state.T_base_tool0[:3, 3]
        if not (math.isfinite(state.t) and np.isfinite(state.T_base_tool0).all() and np.isfinite(state.tcp_twist).all()):
            return self._stop("NonFiniteState", float("nan"), out)
        F = state.wrench_base[:3]
        if not np.isfinite(state.wrench_base).all():
            return self._stop("NonFiniteForce", float("nan"), out)
        f = math.sqrt(float(F @ F))
        if f > p.stop_force:
            return self._stop("OverForce", f, out)
        if not (np.isfinite(requested).all() and math.isfinite(dt) and dt > 0):
            return self._stop("NonFiniteCommand", float("nan"), out)
        out[:] = requested
        v, w = out[:3], out[3:]
        limited = _clamp_norm(v, p.max_tcp_speed)
        limited |= _clamp_norm(w, p.max_tcp_angular_speed)
        for part, prev, rate in ((v, self.prev[:3], p.max_tcp_acceleration),
                                 (w, self.prev[3:], p.max_tcp_angular_acceleration)):
            dv = part - prev
            if _clamp_norm(dv, rate * dt):
                part[:] = prev + dv
                limited = True
        for i in range(3):
            if v[i] > 0.0:
                d = max(0.0, self.upper[i] - x[i])
            elif v[i] < 0.0:
                d = max(0.0, x[i] - self.lower[i])
            else:
                continue
            vmax = min(d / dt, math.sqrt(2.0 * p.stop_acceleration * d))
            if abs(v[i]) > vmax:
                v[i] = math.copysign(vmax, v[i])
                limited = True
        if not np.isfinite(out).all():
            return self._stop("NonFiniteCommand", float("nan"), out)
        self.prev[:] = out
        return "limited" if limited else "ok"
