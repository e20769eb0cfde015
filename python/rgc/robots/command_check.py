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


def _clamp_norm(v: list, max_norm: float) -> bool:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n > max_norm:
        k = max_norm / n
        v[0] *= k
        v[1] *= k
        v[2] *= k
        return True
    return False


class CommandCheck:
    """Stateful gate: call once per period; see the module docstring for the order.

    Plain float arithmetic on 3-vectors (no NumPy temporaries): this runs inside every period of
    the Python hardware loop.
    """

    def __init__(self, params: CommandCheckParams | None = None) -> None:
        self.params = (params or CommandCheckParams()).validate()
        self.lower = [float(v) for v in self.params.workspace_lower]
        self.upper = [float(v) for v in self.params.workspace_upper]
        self.prev = [0.0] * 6  # last command sent [m/s; rad/s]
        self.fault: str | None = None
        self.fault_value = float("nan")

    def _stop(self, fault: str, value: float, out: np.ndarray) -> str:
        if self.fault is None:
            self.fault, self.fault_value = fault, float(value)
        out[:] = 0.0
        self.prev = [0.0] * 6
        return "stop"

    def __call__(self, state, requested, dt: float, out: np.ndarray) -> str:
        """Write the command to send into `out` (6,); return "ok", "limited" or "stop".

        `state` has ``t``, ``pose`` (x y z rx ry rz), ``tcp_twist`` and ``wrench_base`` (6 each);
        `requested` is the twist [m/s; rad/s] the controller asks for; dt [s] the period.
        """
        p = self.params
        if self.fault is not None:
            return self._stop(self.fault, self.fault_value, out)
        pose = state.pose.tolist()
        wrench = state.wrench_base.tolist()
        # a sum is finite only if every term is (NaN and Inf propagate)
        if not math.isfinite(state.t + sum(pose) + sum(state.tcp_twist.tolist())):
            return self._stop("NonFiniteState", float("nan"), out)
        if not math.isfinite(sum(wrench)):
            return self._stop("NonFiniteForce", float("nan"), out)
        f = math.sqrt(wrench[0] ** 2 + wrench[1] ** 2 + wrench[2] ** 2)
        if f > p.stop_force:
            return self._stop("OverForce", f, out)
        r = requested.tolist() if isinstance(requested, np.ndarray) else [float(x) for x in requested]
        if len(r) != 6 or not math.isfinite(sum(r)) or not (math.isfinite(dt) and dt > 0):
            return self._stop("NonFiniteCommand", float("nan"), out)
        v, w = r[:3], r[3:]
        limited = _clamp_norm(v, p.max_tcp_speed)
        limited |= _clamp_norm(w, p.max_tcp_angular_speed)
        prev = self.prev
        for part, off, rate in ((v, 0, p.max_tcp_acceleration), (w, 3, p.max_tcp_angular_acceleration)):
            dv = [part[0] - prev[off], part[1] - prev[off + 1], part[2] - prev[off + 2]]
            if _clamp_norm(dv, rate * dt):
                part[0], part[1], part[2] = prev[off] + dv[0], prev[off + 1] + dv[1], prev[off + 2] + dv[2]
                limited = True
        two_a = 2.0 * p.stop_acceleration
        for i in range(3):
            vi = v[i]
            if vi > 0.0:
                d = self.upper[i] - pose[i]
            elif vi < 0.0:
                d = pose[i] - self.lower[i]
            else:
                continue
            d = d if d > 0.0 else 0.0
            vmax = min(d / dt, math.sqrt(two_a * d))
            if abs(vi) > vmax:
                v[i] = vmax if vi > 0.0 else -vmax
                limited = True
        cmd = v + w
        if not math.isfinite(sum(cmd)):
            return self._stop("NonFiniteCommand", float("nan"), out)
        out[:] = cmd
        self.prev = cmd
        return "limited" if limited else "ok"
