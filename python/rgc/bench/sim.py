"""Simulation: real-time factor of a 60 s trial at 500 Hz, speech handling included."""
from __future__ import annotations

import time

from rgc.bench import format_table


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated trial length [s] (default 60)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per condition; the best is kept")


def run(args) -> dict:
    from rgc.sim import run_trial, sample_participants

    person = sample_participants(1, seed=0)[0]
    # Enough repetitions that the trial runs for the whole time limit.
    config = {"learner": person, "trial": {"time_limit_s": args.seconds, "repetitions": 100}}
    out = {"seconds": args.seconds, "control_rate_hz": 500.0, "conditions": {}}
    for condition in ("adaptive", "baseline", "physical_only"):
        run_trial(condition, 0, 0, seed=0, config=config)  # warm-up: speech durations cached, models loaded
        best = None
        for k in range(max(1, args.repeats)):
            t0 = time.perf_counter()
            r = run_trial(condition, 0, 0, seed=k, config=config)
            wall = time.perf_counter() - t0
            if best is None or wall < best[0]:
                best = (wall, r)
        wall, r = best
        out["conditions"][condition] = {
            "wall_s": wall, "real_time_factor": r.duration / wall,
            "us_per_tick": 1e6 * wall / max(1, r.info["ticks"]),
            "utterances": r.info["utterances"], "speech_engine": r.info["speech_engine"],
        }
    out["expected_real_time_factor"] = 500.0
    return out


def format(result: dict) -> str:
    rows = []
    for name, c in result["conditions"].items():
        rows.append((name, f"real-time factor {c['real_time_factor']:7.0f}x   {c['us_per_tick']:6.2f} us/tick   "
                           f"{c['wall_s']:.3f} s wall   {c['utterances']} utterances ({c['speech_engine']})"))
    return format_table(f"simulation: {result['seconds']:.0f} s trial at {result['control_rate_hz']:.0f} Hz "
                        f"(expected >= {result['expected_real_time_factor']:.0f}x)", rows)
