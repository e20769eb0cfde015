"""A hardware trial on the ur_rtde backend against the ur_rtde test double (rgc.robots.ur_rtde_double),
for the tests of the backend: rgc.robots.trial.hardware_trial_function with the double's factories."""
from __future__ import annotations

from rgc.robots.ur import URConfig
from rgc.robots.ur_rtde_double import URRTDEDouble

#: The ur_rtde backend's I/O is a Python thread: on a shared 2-CPU machine it is sometimes
#: descheduled for more than the 5-period stale budget (10 ms), and the safety layer then stops the
#: trial, as it should. Tests of the backend's plumbing widen the budget (with the operator's
#: override, as a lab would have to); the stale rule itself is tested with the default budget
#: (test_stale_rtde_stream_stops_the_trial, test_lost_connection_stops_the_arm) and in
#: test_safety.py / test_guidance.py.
WIDE = {"safety": {"stale_stop_ticks": 50}}


def run_double_trial(out, double: URRTDEDouble, *, condition="adaptive", seconds=1.0, dry_run=False, wide=True,
                     telemetry="full", config=None, **cfg_kw):
    """Run one trial on `double` into folder `out`; returns the HardwareTrialResult (raises what the
    trial raises). cfg_kw: URConfig fields (still_window_s 0.02, mute, rt_priority 70 by default:
    the lab's recommended SCHED_FIFO, docs/hardware.md)."""
    from rgc.robots.trial import hardware_trial_function

    kw = {"still_window_s": 0.02, "mute": True, "rt_priority": 70}
    if wide:
        kw.update(WIDE)
    kw.update(cfg_kw)
    cfg = URConfig(host="127.0.0.10", **kw)
    fn = hardware_trial_function(cfg, dry_run=dry_run, control_factory=double.control_factory,
                                 receive_factory=double.receive_factory, dashboard_factory=double.dashboard_factory,
                                 override_safety_limits=wide)
    return fn(condition, 1, 1, seed=0, out=str(out), config=config or {
        "controller": {}, "trial": {"time_limit_s": seconds, "telemetry": telemetry},
        "sim": {"speech_engine": "offline"}})


def speedl_args(double: URRTDEDouble) -> list[list[float]]:
    return [args[0] for i, m, args in double.calls if m == "speedL"]


def control_names(double: URRTDEDouble) -> list[str]:
    return double.names("control")


def assert_stopped_after_last_speedl(double: URRTDEDouble) -> None:
    names = control_names(double)
    assert names[-3:] == ["speedStop", "stopScript", "disconnect"], names[-6:]
    last = max((i for i, n in enumerate(names) if n == "speedL"), default=-1)
    assert "speedStop" in names[last + 1:]
