"""Controller: C++ GuidanceController.step with and without the 256-sample rollout vs the NumPy oracle.

The C++ tick is timed inside C++ (rgc._core._bench_controller, steady_clock around each step); the
oracle (rgc.reference.controller) is timed from Python. Both run the same measurements: a random
walk near the reference path (the built-in exercise, or a recorded CSV with --path) with random
forces and control periods.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import rgc
from rgc.bench import format_table
from rgc.config import dump_controller_params
from rgc.reference.controller import ControllerOracle

TARGETS_US = {"cpp_tick_us": 2.0, "cpp_tick_rollout_us": 20.0}  # issue 13 item 6


def add_arguments(parser) -> None:
    parser.add_argument("--ticks", type=int, default=20_000, help="C++ ticks per variant (default 20000)")
    parser.add_argument("--numpy-ticks", type=int, default=2_000, help="oracle ticks without rollout (default 2000)")
    parser.add_argument("--numpy-rollout-ticks", type=int, default=100,
                        help="oracle ticks with rollout (default 100)")
    parser.add_argument("--path", default=None,
                        help="reference path CSV, e.g. ../shared/data/reference_path.csv (default: the built-in exercise)")
    parser.add_argument("--seed", type=int, default=0)


def reference(path: str | None):
    """The bench's reference path: the CSV at `path`, or rgc's built-in exercise (App. A.1 through
    from_cycles on rgc.sim.exercise's demonstration) when `path` is None."""
    if path is None:
        from rgc.sim.exercise import demonstration

        t, x = demonstration(0)
        return rgc.ReferenceTrajectory.from_cycles(t, x)
    if not Path(path).is_file():
        raise rgc.ConfigError(f"--path: no such file {path!r}")
    return rgc.ReferenceTrajectory.from_csv(path)


def measurements(traj, n: int, seed: int) -> np.ndarray:
    """(n, 10) rows [dt, x, xd, F_h] near gamma."""
    rng = np.random.default_rng(seed)
    s = np.cumsum(rng.uniform(-0.5, 1.5, n) * 0.004) % traj.duration
    pos, vel = traj.evaluate_many(s)
    m = np.empty((n, 10))
    m[:, 0] = rng.uniform(0.0018, 0.0022, n)
    m[:, 1:4] = pos + rng.normal(0, 0.01, (n, 3))
    m[:, 4:7] = vel + rng.normal(0, 0.03, (n, 3))
    m[:, 7:10] = rng.normal(0, 5.0, (n, 3))
    return m


def _stats_us(ns: np.ndarray) -> dict:
    return {"median": float(np.median(ns)) / 1e3, "p99": float(np.percentile(ns, 99)) / 1e3}


def _numpy_times(params, traj, meas: np.ndarray) -> np.ndarray:
    # Like the C++ tick, the oracle gets the projection s* and the compliance estimate as inputs
    # (those components have their own oracles), so the timed part is the same tick minus both.
    ctrl = rgc.GuidanceController(params, traj)
    out = ctrl.make_output()
    inputs = []
    for row in meas:
        ctrl.step(rgc.Measurement(row[0], row[1:4], row[4:7], row[7:10]), out)
        inputs.append((out.s, (out.P_hat, out.V_hat, np.array(out.belief))))
    oracle = ControllerOracle(dump_controller_params(params), traj.knots, traj.coefficients)
    oracle.step(meas[0, 0], meas[0, 1:4], meas[0, 4:7], meas[0, 7:10], s=inputs[0][0], estimate=inputs[0][1])
    oracle.reset()
    t = np.empty(len(meas))
    clock = time.perf_counter_ns
    for i, row in enumerate(meas):
        s, est = inputs[i]
        t0 = clock()
        oracle.step(row[0], row[1:4], row[4:7], row[7:10], s=s, estimate=est)
        t[i] = clock() - t0
    return t


def run(args) -> dict:
    traj = reference(args.path)
    meas = measurements(traj, args.ticks, args.seed)
    with_rollout = rgc.ControllerParams()
    without = rgc.ControllerParams()
    without.rollout.enabled = False
    cpp_plain = rgc._core._bench_controller(rgc.GuidanceController(without, traj), meas)
    cpp_roll = rgc._core._bench_controller(rgc.GuidanceController(with_rollout, traj), meas)
    np_plain = _numpy_times(without, traj, meas[: args.numpy_ticks])
    np_roll = _numpy_times(with_rollout, traj, meas[: args.numpy_rollout_ticks])
    res = {
        "ticks": args.ticks,
        "numpy_ticks": args.numpy_ticks,
        "numpy_rollout_ticks": args.numpy_rollout_ticks,
        "rollout_samples": with_rollout.rollout.samples,
        "reference": {"source": args.path or "builtin", "duration_s": traj.duration, "length_m": traj.length},
        "cpp_tick_us": _stats_us(cpp_plain),
        "cpp_tick_rollout_us": _stats_us(cpp_roll),
        "numpy_tick_us": _stats_us(np_plain),
        "numpy_tick_rollout_us": _stats_us(np_roll),
    }
    res["speedup_median"] = {
        "tick": res["numpy_tick_us"]["median"] / res["cpp_tick_us"]["median"],
        "tick_rollout": res["numpy_tick_rollout_us"]["median"] / res["cpp_tick_rollout_us"]["median"],
    }
    res["targets_us"] = dict(TARGETS_US, speedup=100.0)
    return res


def format(result: dict) -> str:
    rows = []
    for key, label in (("cpp_tick_us", "C++ tick"), ("cpp_tick_rollout_us", "C++ tick + rollout"),
                       ("numpy_tick_us", "NumPy oracle tick"), ("numpy_tick_rollout_us", "NumPy oracle + rollout")):
        r = result[key]
        target = f"   (target <= {TARGETS_US[key]:.0f} us)" if key in TARGETS_US else ""
        rows.append((label, f"median {r['median']:10.2f} us   p99 {r['p99']:10.2f} us{target}"))
    sp = result["speedup_median"]
    rows.append(("speed-up (median)", f"tick {sp['tick']:8.0f}x   with rollout {sp['tick_rollout']:8.0f}x   "
                                      f"(target >= 100x)"))
    ref = result["reference"]
    rows.append(("reference path", f"{ref['source']} ({ref['length_m']:.3f} m in {ref['duration_s']:.2f} s)"))
    return format_table(f"controller ({result['rollout_samples']}-sample rollout; C++ over {result['ticks']} ticks)",
                        rows)
