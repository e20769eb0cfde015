"""RT loop: wake-up latency and compute time of the real-time loop at 500 Hz and 1 kHz.

Runs ``rgc.RealtimeLoop`` (C++ thread, absolute deadlines on CLOCK_MONOTONIC) with a realistic tick:
SimulatedUR5 step + SafetyLayer input and command filters + a PD towards a moving reference + the
exact admittance step + the orientation hold. Figures are measured and printed, never asserted:
shared machines are noisy (docs/realtime.md explains how to measure on a PREEMPT_RT PC).
"""
from __future__ import annotations

import os
import platform

import rgc
from rgc.bench import format_table

RATES_HZ = (500.0, 1000.0)


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=10.0, help="seconds per rate (default 10)")
    parser.add_argument("--rates", type=float, nargs="+", default=list(RATES_HZ), help="loop rates [Hz] (default 500 1000)")
    parser.add_argument("--policy", choices=("off", "best-effort", "enforce"), default="best-effort",
                        help="real-time scheduling policy (enforce: fail if SCHED_FIFO/mlockall are refused)")
    parser.add_argument("--priority", type=int, default=80, help="SCHED_FIFO priority (default 80)")
    parser.add_argument("--cpu", type=int, default=-1, help="pin the loop thread to this CPU (default: none)")
    parser.add_argument("--no-mlock", action="store_true", help="do not call mlockall")


_POLICIES = {"off": "Off", "best-effort": "BestEffort", "enforce": "Enforce"}


def _kernel() -> dict:
    rt_flag = "/sys/kernel/realtime"
    preempt_rt = os.path.exists(rt_flag) and open(rt_flag).read().strip() == "1"
    return {"release": platform.release(), "version": platform.version(), "preempt_rt": preempt_rt,
            "cpus": os.cpu_count()}


#: Edges [us] of the wake-up latency histogram printed (and in the JSON as histogram_us); the loop's
#: own histogram has 1 us bins up to 1 ms and 64 per octave beyond (its bins: wake_latency.bins).
HISTOGRAM_EDGES_US = (0, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, float("inf"))


def coarse_histogram(bins, edges=HISTOGRAM_EDGES_US) -> list[dict]:
    """The loop's fine bins [(lower_us, upper_us, count)] summed into [edges[i], edges[i+1]) by
    each fine bin's lower edge (fine bins never straddle these edges: they are whole microseconds
    below 1 ms and at most 1.6 % wide above)."""
    out = [{"from_us": edges[i], "to_us": edges[i + 1], "count": 0} for i in range(len(edges) - 1)]
    for lower, _upper, count in bins:
        for h in out:
            if h["from_us"] <= lower < h["to_us"]:
                h["count"] += int(count)
                break
    return out


def run(args) -> dict:
    if not args.seconds > 0:
        raise rgc.InvalidArgument(f"--seconds must be > 0, got {args.seconds}")
    policy = getattr(rgc.RealtimePolicy, _POLICIES[args.policy])
    model = rgc.RobotModel.ur5e()
    runs = []
    for rate in args.rates:
        r = rgc._core._bench_rt(model, float(rate), float(args.seconds), policy, args.priority, args.cpu,
                                not args.no_mlock)
        r["wake_latency"]["histogram_us"] = coarse_histogram(r["wake_latency"].get("bins", []))
        runs.append(r)
    return {"seconds_per_rate": args.seconds, "policy": args.policy, "kernel": _kernel(), "runs": runs,
            "task": "SimulatedUR5 step + SafetyLayer in/out + PD + exact admittance (Eq. 2) + orientation hold"}


def format(result: dict) -> str:
    blocks = []
    k = result["kernel"]
    for r in result["runs"]:
        wl, c = r["wake_latency"], r["compute"]
        rows = [
            ("ticks", f"{r['ticks']}"),
            ("wake-up latency [us]", f"p50 {wl['p50_us']:.1f}   p99 {wl['p99_us']:.1f}   "
                                     f"p99.9 {wl['p99.9_us']:.1f}   max {wl['max_us']:.1f}"),
            ("compute per tick [us]", f"p50 {c['p50_us']:.1f}   p99 {c['p99_us']:.1f}   max {c['max_us']:.1f}"),
            ("overruns", f"{r['overruns']} ({r['missed_periods']} periods skipped, "
                         f"at most {r['max_consecutive_overruns']} in a row)"),
            ("SCHED_FIFO", f"{'granted, priority ' + str(r['priority']) if r['sched_fifo'] else 'not granted'}"),
            ("mlockall", "granted" if r["mlockall"] else "not granted"),
            ("CPU pinned", "yes" if r["cpu_pinned"] else "no"),
            ("safety", "protective stop: " + r["safety_fault"] if r["safety_stopped"] else "no stop"),
        ]
        if r["grant_detail"]:
            rows.append(("refused", r["grant_detail"]))
        n = max(1, r["ticks"])
        for h in wl.get("histogram_us", []):
            if h["count"]:
                to = "inf" if h["to_us"] == float("inf") else f"{h['to_us']:g}"
                rows.append((f"  wake-up {h['from_us']:g}-{to} us", f"{h['count']:7d}  {100.0 * h['count'] / n:7.3f} %"))
        blocks.append(format_table(f"RT loop {r['rate_hz']:.0f} Hz for {result['seconds_per_rate']:g} s "
                                   f"(kernel {k['release']}, PREEMPT_RT {'yes' if k['preempt_rt'] else 'no'})", rows))
    blocks.append(f"task: {result['task']}")
    return "\n\n".join(blocks)
