"""Hardware path: the Python ur_rtde loop body and period jitter, against the ur_rtde test double.

Runs ``rgc.robots.ur.run_loop`` in real time at the robot's rate against
``rgc.robots.ur_rtde_double`` (which sleeps to each period's deadline like ur_rtde's waitPeriod)
and reports, per period, the loop body (read state, safety layer in, force filter, tick,
orientation hold, safety layer out, speedL, kickWatchdog: what must fit in a period) and the spacing of successive
``initPeriod`` calls (the period jitter a robot would see). ``--tick controller`` runs the C++
``rgc.GuidanceController`` step inside (GIL released by the binding); ``--tick zero`` measures the
path alone. No robot is involved: the real ur_rtde getters and speedL add their own cost (a mutex
and a copy each), so read these as a lower bound of the body time on a real arm.
"""
from __future__ import annotations

import math
import time

import numpy as np

import rgc
from rgc.bench import format_table


#: Short settings for ``rgc-study bench``.
QUICK = {"seconds": 1.0}


def add_arguments(parser) -> None:
    parser.add_argument("--robot", choices=("ur5e", "ur5"), default="ur5e", help="rate: ur5e 500 Hz, ur5 125 Hz")
    parser.add_argument("--seconds", type=float, default=4.0, help="length of the loop in robot time (default 4)")
    parser.add_argument("--tick", choices=("controller", "zero"),
                        default="controller" if hasattr(rgc, "GuidanceController") else "zero",
                        help="controller: rgc.GuidanceController inside (the default when installed); "
                             "zero: the path alone")
    parser.add_argument("--telemetry", action="store_true",
                        help="also record the trial telemetry (TelemetryRecorder + TrialWriter, controller tick)")
    parser.add_argument("--telemetry-after", action="store_true",
                        help="with --telemetry: keep it in memory and write it after the loop (telemetry_live = false)")
    parser.add_argument("--rt-priority", type=int, default=0,
                        help="SCHED_FIFO priority of the loop thread (0 = ordinary scheduling; default)")


def _percentiles_us(x: np.ndarray) -> dict:
    if len(x) == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"p50": float(np.percentile(x, 50) * 1e6), "p99": float(np.percentile(x, 99) * 1e6),
            "max": float(np.max(x) * 1e6)}


def run(args) -> dict:
    from rgc.robots.ur import URConfig, URRobot, run_loop
    from rgc.robots.ur_rtde_double import URRTDEDouble

    rate = 500.0 if args.robot == "ur5e" else 125.0
    n = int(round(args.seconds * rate))
    stamps = np.zeros(n + 1)
    perf = time.perf_counter

    def person(t):  # a gentle push along x and y, like an arm being guided
        return (3.0 * math.sin(2.0 * t), 2.0 * math.cos(1.3 * t), 0.5, 0.0, 0.0, 0.0)

    version = "URSoftware 5.11.1" if args.robot == "ur5e" else "URSoftware 3.15.7"
    double = URRTDEDouble(rate_hz=rate, realtime=True, force=person, polyscope_version=version)
    robot = URRobot(URConfig(robot=args.robot, host="bench", zero_ft=False, rt_priority=args.rt_priority),
                    control_factory=double.control_factory,
                    receive_factory=double.receive_factory, dashboard_factory=double.dashboard_factory)
    robot.connect()
    tick_name = args.tick
    if tick_name == "controller":
        from rgc.robots.trial import ControllerTick, default_trajectory

        trajectory = default_trajectory(start=double.pose[:3])
        tick = ControllerTick(rgc.GuidanceController(rgc.ControllerParams(), trajectory))
    else:
        zero = np.zeros(6)
        tick = lambda k, s, dt: zero  # noqa: E731

    def timed(k, state, dt):
        stamps[k] = perf()
        return tick(k, state, dt)

    on_period = None
    writer = None
    if args.telemetry and tick_name == "controller":
        import tempfile

        from rgc.robots.trial import TelemetryRecorder
        from rgc.sim.telemetry import TrialWriter

        writer = TrialWriter(tempfile.mkdtemp(prefix="rgc-bench-hw-"))
        on_period = TelemetryRecorder(writer, tick, live=not args.telemetry_after)
    try:
        result = run_loop(robot, timed, max_periods=n, on_period=on_period)
    finally:
        if writer is not None:
            on_period.finish()
            writer.close()
    if result.error is not None:
        raise result.error
    period = 1.0 / rate
    spacing = np.diff(stamps[: result.periods])
    granted = [e.get("granted") for e in result.events if e.get("name") == "rt_priority"]
    return {
        "rt_priority": args.rt_priority,
        "rt_granted": bool(granted and granted[0]),
        "robot": args.robot,
        "rate_hz": rate,
        "tick": tick_name,
        "periods": result.periods,
        "overruns": result.overruns,
        "telemetry": ("after" if args.telemetry_after else "live") if on_period is not None else None,
        "body_us": _percentiles_us(result.body_s),
        "work_us": _percentiles_us(result.work_s),
        "period_us": _percentiles_us(spacing),
        "period_error_us": _percentiles_us(np.abs(spacing - period)),
        "budget_us": period * 1e6,
    }


def format(result: dict) -> str:
    def row(name, d):
        return (name, f"p50 {d['p50']:8.1f} us   p99 {d['p99']:8.1f} us   max {d['max']:8.1f} us")

    rows = [
        row("read -> speedL", result["body_us"]),
        row("whole period work", result["work_us"]),
        row("period", result["period_us"]),
        row("|period - nominal|", result["period_error_us"]),
        ("overruns", f"{result['overruns']} of {result['periods']} periods over {result['budget_us']:.0f} us"),
    ]
    sched = (f"SCHED_FIFO {result['rt_priority']}" + ("" if result["rt_granted"] else " refused: ordinary"))\
        if result["rt_priority"] else "ordinary scheduling"
    return format_table(f"hardware path ({result['robot']} {result['rate_hz']:g} Hz, tick = {result['tick']}, "
                        f"{sched}{', telemetry ' + result['telemetry'] if result['telemetry'] else ''}, ur_rtde test double in real time)",
                        rows)
