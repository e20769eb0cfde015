"""Simulation: real-time factor of whole simulated trials at 500 Hz, speech handling included.

Each condition runs the default participant in each of the four regimes (P, V) in {0, 1}^2 for up
to ``--seconds`` of simulated time (100 repetitions and ``ends.stall_time_s`` beyond the limit, so
that each trial runs the whole time unless a protective stop ends it). The wall
time is the whole ``run_trial`` call (set-up, C++ ticks, speech decisions, telemetry frame); the
figure per condition is simulated seconds over wall seconds summed over the regimes, best of
``--repeats``; ``real_time_factor_cpu`` the same over the process's CPU time (less sensitive to other
load on a shared machine). ``advance_share`` is the part of the wall time spent inside the C++ session
(``SimulationSession.advance``). Figures are printed, never asserted.
"""
from __future__ import annotations

import time

from rgc.bench import format_table

REGIMES = ((0, 0), (0, 1), (1, 0), (1, 1))
TARGET_REAL_TIME_FACTOR = 1000.0


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated trial time limit [s] (default 60)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per condition and regime; the best is kept")
    parser.add_argument("--conditions", nargs="+", default=["adaptive", "baseline", "physical_only"],
                        help="conditions to run (default adaptive baseline physical_only)")


def _timed_trial(run_trial, condition, P, V, seed, config):
    """(wall [s], seconds inside SimulationSession.advance, process CPU time [s], result)."""
    from rgc import _core

    inside = [0.0]
    original = _core.SimulationSession.advance

    def advance(self, n):
        t0 = time.perf_counter()
        try:
            return original(self, n)
        finally:
            inside[0] += time.perf_counter() - t0

    _core.SimulationSession.advance = advance
    try:
        c0, t0 = time.process_time(), time.perf_counter()
        r = run_trial(condition, P, V, seed=seed, config=config)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        _core.SimulationSession.advance = original
    return wall, inside[0], cpu, r


def run(args) -> dict:
    from rgc.sim import run_trial, sample_participants

    person = sample_participants(1, seed=0)[0]
    # Enough repetitions that a trial that keeps moving runs for the whole time limit, and no stall
    # end before it (with 100 repetitions the default stall rule, 1 % of the exercise in 10 s, would
    # end every trial at 10 s).
    config = {"learner": person, "trial": {"time_limit_s": args.seconds, "repetitions": 100},
              "controller": {"ends": {"stall_time_s": args.seconds + 1.0}}}
    out = {"seconds": args.seconds, "control_rate_hz": 500.0, "regimes": [list(r) for r in REGIMES],
           "conditions": {}}
    for condition in args.conditions:
        run_trial(condition, 0, 0, seed=0, config=config)  # warm-up: speech durations cached, models loaded
        sim_s = wall_s = inside_s = cpu_s = 0.0
        ticks = utterances = 0
        per_regime = {}
        engine = None
        for P, V in REGIMES:
            best = None
            for k in range(max(1, args.repeats)):
                timed = _timed_trial(run_trial, condition, P, V, k, config)
                if best is None or timed[0] < best[0]:
                    best = timed
            wall, inside, cpu, r = best
            per_regime[f"P{P}V{V}"] = {"simulated_s": r.duration, "wall_s": wall, "cpu_s": cpu, "phase": r.phase,
                                       "real_time_factor": r.duration / wall}
            sim_s += r.duration
            wall_s += wall
            inside_s += inside
            cpu_s += cpu
            ticks += int(r.info["ticks"])
            utterances += int(r.info["utterances"])
            engine = r.info["speech_engine"] or engine
        out["conditions"][condition] = {
            "simulated_s": sim_s, "wall_s": wall_s, "real_time_factor": sim_s / wall_s,
            "cpu_s": cpu_s, "real_time_factor_cpu": sim_s / cpu_s,
            "us_per_tick": 1e6 * wall_s / max(1, ticks), "advance_share": inside_s / wall_s,
            "utterances": utterances, "speech_engine": engine, "regimes": per_regime,
        }
    out["target_real_time_factor"] = TARGET_REAL_TIME_FACTOR
    return out


def format(result: dict) -> str:
    rows = []
    for name, c in result["conditions"].items():
        rows.append((name, f"real-time factor {c['real_time_factor']:7.0f}x (CPU time: {c['real_time_factor_cpu']:5.0f}x)   "
                           f"{c['us_per_tick']:6.2f} us/tick   "
                           f"{c['simulated_s']:6.1f} s simulated in {c['wall_s']:.3f} s wall "
                           f"({100 * c['advance_share']:.0f} % in C++ advance)   {c['utterances']} utterances "
                           f"({c['speech_engine']})"))
    return format_table(f"simulation: trials of up to {result['seconds']:.0f} s at {result['control_rate_hz']:.0f} Hz, "
                        f"(P, V) in {{0, 1}}^2 (target >= {result['target_real_time_factor']:.0f}x)", rows)
