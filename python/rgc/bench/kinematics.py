"""Kinematics: median time per call of fk, jacobian and ik_velocity over random q."""
from __future__ import annotations

import time

import numpy as np

import rgc
from rgc.bench import format_table


def add_arguments(parser) -> None:
    parser.add_argument("--calls", type=int, default=100_000, help="random joint vectors (default 100000)")
    parser.add_argument("--robot", choices=("ur5", "ur5e"), default="ur5e")


def _python_median_us(fn, qs) -> float:
    times = np.empty(len(qs))
    clock = time.perf_counter_ns
    for i, q in enumerate(qs):
        t0 = clock()
        fn(q)
        times[i] = clock() - t0
    return float(np.median(times)) / 1e3


def run(args) -> dict:
    model = getattr(rgc.RobotModel, args.robot)()
    cpp_ns = rgc._core._bench_kinematics(model, args.calls, 0)
    rng = np.random.default_rng(0)
    qs = rng.uniform(-np.pi, np.pi, size=(min(args.calls, 20_000), model.n_joints))
    twist = np.array([0.05, -0.02, 0.03, 0.0, 0.0, 0.1])
    py_us = {
        "fk": _python_median_us(model.fk, qs),
        "jacobian": _python_median_us(model.jacobian, qs),
        "ik_velocity": _python_median_us(lambda q: model.ik_velocity(q, twist), qs),
    }
    return {
        "robot": args.robot,
        "calls": args.calls,
        "cpp_median_us": {k: v / 1e3 for k, v in cpp_ns.items()},
        "python_call_median_us": py_us,
        "expected_cpp_us": {"fk": 2.0, "jacobian": 2.0, "ik_velocity": 5.0},
    }


def format(result: dict) -> str:
    rows = []
    for name in ("fk", "jacobian", "ik_velocity"):
        rows.append((name, f"C++ {result['cpp_median_us'][name]:7.3f} us   "
                           f"from Python {result['python_call_median_us'][name]:7.3f} us   "
                           f"(expected C++ <= {result['expected_cpp_us'][name]:.0f} us)"))
    return format_table(f"kinematics ({result['robot']}, median of {result['calls']} random q)", rows)
