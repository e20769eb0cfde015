"""language: one speech-policy decision plus force-to-language (target <= 1 ms), median and p99.

Wall-clock and thread-CPU figures are both printed: on a loaded shared machine the wall-clock p99
is dominated by the process being preempted, which the CPU time excludes.
"""
from __future__ import annotations

import time

import numpy as np

from rgc.bench import format_table


def add_arguments(parser) -> None:
    parser.add_argument("--iterations", type=int, default=2000, help="decisions to time (2000)")
    parser.add_argument("--samples", type=int, default=256, help="profile length N (256, the rollout)")


def run(args) -> dict:
    from rgc.language import ForceToLanguage, LanguageToForce, SpeechPolicy

    t0 = time.perf_counter()
    f2l = ForceToLanguage.default()
    fit_s = time.perf_counter() - t0
    dt = 4.0 / args.samples  # [s] the rollout's 4 s horizon
    l2f = LanguageToForce()
    rng = np.random.default_rng(0)
    texts = [u.text for u in f2l.library.entries if u.category == "instructional"]
    profiles = [l2f.profile(texts[int(rng.integers(len(texts)))], dt, rng) for _ in range(64)]
    policy = SpeechPolicy(f2l=f2l)
    times = np.empty(args.iterations)
    cpu = np.empty(args.iterations)  # thread CPU time: excludes time the OS gave to others
    for i in range(args.iterations):
        policy.reset()  # every call is a full decision that reaches F2L (no rate gap, no overlap)
        p = profiles[i % len(profiles)]
        c0 = time.thread_time()
        start = time.perf_counter()
        u = policy.decide(0.0, p, dt, 0.0, 0.0)
        times[i] = time.perf_counter() - start
        cpu[i] = time.thread_time() - c0
        assert u is not None
    describe = np.empty(args.iterations)
    for i in range(args.iterations):
        p = profiles[i % len(profiles)]
        start = time.perf_counter()
        f2l.describe(p, dt)
        describe[i] = time.perf_counter() - start
    return {
        "iterations": args.iterations, "samples": args.samples,
        "decision_plus_f2l_median_ms": float(np.median(times) * 1e3),
        "decision_plus_f2l_p99_ms": float(np.percentile(times, 99) * 1e3),
        "decision_plus_f2l_cpu_median_ms": float(np.median(cpu) * 1e3),
        "decision_plus_f2l_cpu_p99_ms": float(np.percentile(cpu, 99) * 1e3),
        "f2l_describe_median_ms": float(np.median(describe) * 1e3),
        "f2l_describe_p99_ms": float(np.percentile(describe, 99) * 1e3),
        "default_model_fit_s": fit_s, "target_ms": 1.0,
    }


def format(result: dict) -> str:
    rows = [
        ("profile", f"{result['samples']} x 3 samples over 4 s"),
        ("policy decision + F2L", f"median {result['decision_plus_f2l_median_ms']:.3f} ms, "
                                  f"p99 {result['decision_plus_f2l_p99_ms']:.3f} ms "
                                  f"(target <= {result['target_ms']:g} ms)"),
        ("  same, thread CPU time", f"median {result['decision_plus_f2l_cpu_median_ms']:.3f} ms, "
                                    f"p99 {result['decision_plus_f2l_cpu_p99_ms']:.3f} ms"),
        ("F2L describe alone", f"median {result['f2l_describe_median_ms']:.3f} ms, "
                               f"p99 {result['f2l_describe_p99_ms']:.3f} ms"),
        ("default model (generate + fit)", f"{result['default_model_fit_s']:.2f} s, once per process"),
        ("iterations", str(result["iterations"])),
    ]
    return format_table("language benchmark", rows)
