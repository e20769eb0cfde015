"""``rgc-study hw-check``: connect to a UR arm, read it for a while, report; moves nothing.

Only the receive interface (and the dashboard server, for the PolyScope version) is connected: no
control script is uploaded, so nothing this does can move the arm.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .ur import RATES_HZ, SAFETY_MODES, SAFETY_MODES_RUN, SERIES, URConfig, URRobot


def hw_check(config: URConfig, *, duration_s: float = 2.0, receive_factory: Callable | None = None,
             dashboard_factory: Callable | None = None) -> dict:
    """Read the arm for duration_s [s] at its nominal rate; return the figures (see format_report).

    Factories default to ur_rtde's (as URRobot). \\throws HardwareError when not reachable.
    """
    robot = URRobot(config, receive_factory=receive_factory, dashboard_factory=dashboard_factory)
    robot.connect(control=False)
    series = series_from = None
    if robot.controller_version is not None:
        from .ur import series_from_version

        series = series_from_version(robot.controller_version)
        series_from = "controller version"
    try:
        r = robot.receive
        n = max(2, int(round(duration_s * robot.rate_hz)))
        stamps = np.empty(n)
        forces = np.empty((n, 6))
        modes = set()
        for i in range(n):
            t0 = r.initPeriod()
            stamps[i] = r.getTimestamp()
            forces[i] = r.getActualTCPForce()
            modes.add(int(r.getSafetyMode()))
            r.waitPeriod(t0)
        state = robot.read_sample()
        protective = bool(r.isProtectiveStopped())
        emergency = bool(r.isEmergencyStopped())
        robot_mode = int(r.getRobotMode())
        payload = float(r.getPayload())
    finally:
        robot.close()
    fresh = np.flatnonzero(np.diff(stamps) > 0)
    distinct = stamps[np.concatenate(([0], fresh + 1))]
    steps = np.diff(distinct)
    span = float(distinct[-1] - distinct[0]) if len(distinct) > 1 else 0.0
    fresh_f = forces[np.concatenate(([0], fresh + 1))]
    fnorm = np.linalg.norm(fresh_f[:, :3], axis=1)
    mode = int(state.safety_mode)
    return {
        "host": config.host,
        "robot": config.robot,
        "controller_version": robot.controller_version,
        "series": series or SERIES[config.robot],
        "series_from": series_from or "--robot",
        "nominal_rate_hz": RATES_HZ[config.robot] if config.rate_hz is None else config.rate_hz,
        "polled_periods": n,
        "samples": int(len(distinct)),
        "sample_rate_hz": (len(distinct) - 1) / span if span > 0 else float("nan"),
        "sample_step_median_ms": float(np.median(steps) * 1e3) if len(steps) else float("nan"),
        "sample_step_max_ms": float(np.max(steps) * 1e3) if len(steps) else float("nan"),
        "force_mean_N": fresh_f[:, :3].mean(axis=0).tolist(),
        "force_std_N": fresh_f[:, :3].std(axis=0).tolist(),
        "torque_std_Nm": fresh_f[:, 3:].std(axis=0).tolist(),
        "force_norm_max_N": float(fnorm.max()),
        "safety_mode": SAFETY_MODES.get(mode, str(mode)),
        "safety_modes_seen": sorted(SAFETY_MODES.get(m, str(m)) for m in modes),
        "protective_stop": protective,
        "emergency_stop": emergency,
        "robot_mode": robot_mode,
        "payload_kg": payload,
        "tcp_pose": [float(v) for v in state.pose],
        "q_rad": [float(v) for v in state.q],
        "ok": mode in SAFETY_MODES_RUN and not protective and not emergency,
    }


def format_report(r: dict) -> str:
    """The hw-check figures as a short table."""
    def vec(v, fmt="{:+.3f}"):
        return "[" + ", ".join(fmt.format(x) for x in v) + "]"

    rows = [
        ("robot", f"{r['robot']} at {r['host']}"),
        ("controller", f"{r['controller_version'] or 'unknown (dashboard not reachable)'}"),
        ("series", f"{r['series']} (from {r['series_from']})"),
        ("nominal rate", f"{r['nominal_rate_hz']:g} Hz"),
        ("samples", f"{r['samples']} fresh in {r['polled_periods']} periods: {r['sample_rate_hz']:.1f} Hz, "
                    f"step median {r['sample_step_median_ms']:.2f} ms, max {r['sample_step_max_ms']:.2f} ms"),
        ("F/T force mean", vec(r["force_mean_N"], "{:+.2f}") + " N"),
        ("F/T force std", vec(r["force_std_N"], "{:.3f}") + " N"),
        ("F/T torque std", vec(r["torque_std_Nm"], "{:.4f}") + " N m"),
        ("max |F|", f"{r['force_norm_max_N']:.2f} N"),
        ("safety mode", f"{r['safety_mode']} (seen: {', '.join(r['safety_modes_seen'])})"),
        ("protective stop", str(r["protective_stop"])),
        ("emergency stop", str(r["emergency_stop"])),
        ("robot mode", str(r["robot_mode"])),
        ("payload", f"{r['payload_kg']:.3f} kg"),
        ("TCP pose", vec(r["tcp_pose"]) + " (m, axis-angle rad)"),
        ("q", vec(r["q_rad"]) + " rad"),
        ("verdict", "ready (nothing was moved)" if r["ok"] else "NOT ready: clear the stop on the pendant"),
    ]
    width = max(len(k) for k, _ in rows)
    title = "hw-check"
    return "\n".join([title, "-" * len(title)] + [f"{k.ljust(width)}  {v}" for k, v in rows])

