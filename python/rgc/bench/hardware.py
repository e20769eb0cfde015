"""Hardware path: a trial on the ur_rtde backend against the ur_rtde test double, in real time.

Runs ``rgc.robots.trial`` (the C++ tick on ``rgc.SessionLoop``'s thread, ur_rtde's I/O in the
Python thread ``rgc.robots.ur.UrRtdeIO`` behind ``rgc.QueueRobot``) at the robot's rate against
``rgc.robots.ur_rtde_double`` (which sleeps to each period's deadline like ur_rtde's waitPeriod) and
reports the C++ loop's wake-up latency and compute time, the I/O thread's period spacing (what the
robot would see), the ticks that found no fresh sample (Holding) and whether the safety layer's
stale watchdog stopped the trial. No robot is involved: the real ur_rtde getters add their own
cost (a mutex and a copy each). The C++ RTDE backend (``backend = "rtde"``) has no Python in its
period; its timing against the fake controller is in docs/hardware.md.
"""
from __future__ import annotations

import math
import tempfile
import time

import numpy as np

import rgc
from rgc.bench import format_table


#: Short settings for ``rgc-study bench``.
QUICK = {"seconds": 1.0}


def add_arguments(parser) -> None:
    parser.add_argument("--robot", choices=("ur5e", "ur5"), default="ur5e", help="rate: ur5e 500 Hz, ur5 125 Hz")
    parser.add_argument("--seconds", type=float, default=4.0, help="trial length in session time (default 4)")
    parser.add_argument("--telemetry-after", action="store_true",
                        help="keep the telemetry in memory and write it after the trial (telemetry_live = false)")
    parser.add_argument("--rt-priority", type=int, default=0,
                        help="SCHED_FIFO priority of the loop and I/O threads (0 = ordinary scheduling; default)")


def _percentiles_us(x: np.ndarray) -> dict:
    if len(x) == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"p50": float(np.percentile(x, 50) * 1e6), "p99": float(np.percentile(x, 99) * 1e6),
            "max": float(np.max(x) * 1e6)}


def run(args) -> dict:
    from rgc.robots.trial import hardware_trial_function
    from rgc.robots.ur import URConfig
    from rgc.robots.ur_rtde_double import URRTDEDouble

    if not args.seconds > 0:
        raise rgc.InvalidArgument(f"--seconds must be > 0, got {args.seconds}")
    rate = 500.0 if args.robot == "ur5e" else 125.0

    def person(t):  # a gentle push along x and y, like an arm being guided
        return (3.0 * math.sin(2.0 * t), 2.0 * math.cos(1.3 * t), 0.5, 0.0, 0.0, 0.0)

    version = "URSoftware 5.11.1" if args.robot == "ur5e" else "URSoftware 3.15.7"
    double = URRTDEDouble(rate_hz=rate, realtime=True, force=person, polyscope_version=version)
    stamps: list[float] = []

    def control_factory(host, frequency, **kw):  # the I/O thread's period starts, on the wall clock
        c = double.control_factory(host, frequency, **kw)
        init = c.initPeriod

        def timed():
            stamps.append(time.perf_counter())
            return init()

        c.initPeriod = timed
        return c

    cfg = URConfig(robot=args.robot, host="bench", zero_ft=False, rt_priority=args.rt_priority, mute=True,
                   telemetry_live=not args.telemetry_after)
    fn = hardware_trial_function(cfg, control_factory=control_factory, receive_factory=double.receive_factory,
                                 dashboard_factory=double.dashboard_factory)
    out = tempfile.mkdtemp(prefix="rgc-bench-hw-")
    result = fn("physical_only", 1, 1, out=out + "/trial",
                config={"trial": {"time_limit_s": float(args.seconds), "telemetry": "full"}})
    tel = result.telemetry
    timing = next(e for e in result.events if e.get("name") == "loop_timing")
    spacing = np.diff(np.asarray(stamps))
    period = 1.0 / rate
    faults = [e["fault"] for e in result.events if e["type"] == "fault"]
    return {
        "rt_priority": args.rt_priority,
        "sched_fifo": bool(timing["sched_fifo"]),
        "robot": args.robot,
        "rate_hz": rate,
        "ticks": result.loop.periods,
        "session_s": result.duration,
        "phase": result.phase,
        "faults": faults,
        "overruns": result.loop.overruns,
        "telemetry": "after" if args.telemetry_after else "live",
        "loop_wake_us": {"p50": timing["wake_latency_p50_us"], "p99": timing["wake_latency_p99_us"],
                         "max": timing["wake_latency_max_us"]},
        "loop_compute_us": {"p50": timing["compute_p50_us"], "p99": timing["compute_p99_us"]},
        "io_period_us": _percentiles_us(spacing),
        "io_period_error_us": _percentiles_us(np.abs(spacing - period)),
        "holding_ticks": int((tel["safety_status"] == int(rgc.SafetyStatus.Holding)).sum()),
        "budget_us": period * 1e6,
    }


def format(result: dict) -> str:
    def row(name, d):
        return (name, f"p50 {d['p50']:8.1f} us   p99 {d['p99']:8.1f} us   max {d['max']:8.1f} us")

    c = result["loop_compute_us"]
    rows = [
        row("C++ loop wake-up latency", result["loop_wake_us"]),
        ("C++ tick compute", f"p50 {c['p50']:8.1f} us   p99 {c['p99']:8.1f} us"),
        row("I/O thread period", result["io_period_us"]),
        row("|I/O period - nominal|", result["io_period_error_us"]),
        ("ticks without a fresh sample", f"{result['holding_ticks']} of {result['ticks']} (Holding)"),
        ("overruns", f"{result['overruns']} ticks over {result['budget_us']:.0f} us"),
        ("trial", f"{result['phase']} after {result['session_s']:.2f} s"
                  + (f" ({', '.join(result['faults'])})" if result["faults"] else "")),
    ]
    sched = (f"SCHED_FIFO {result['rt_priority']}" + ("" if result["sched_fifo"] else " refused: ordinary")) \
        if result["rt_priority"] else "ordinary scheduling"
    return format_table(f"hardware path, ur_rtde backend ({result['robot']} {result['rate_hz']:g} Hz, {sched}, "
                        f"telemetry {result['telemetry']}, ur_rtde test double in real time)", rows)
