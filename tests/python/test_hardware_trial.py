"""A whole hardware trial on the ur_rtde backend against the ur_rtde test double: the C++ tick
(rgc.SessionLoop running rgc::GuidanceSession) on its own thread, ur_rtde's I/O in a Python thread
behind rgc.QueueRobot (rgc.robots.ur.UrRtdeIO). The double paces itself in real time like ur_rtde."""
from __future__ import annotations

import numpy as np
import pytest

import rgc

from rgc.robots.ur import URConfig
from rgc.robots.ur_rtde_double import URRTDEDouble


def speedl_args(double):
    return [args[0] for i, m, args in double.calls if m == "speedL"]


def control_names(double):
    return double.names("control")


def push_along_the_exercise(t):
    """A person pushing 8 N along the built-in sweep's first direction (-x), from t = 0.1 s."""
    return (-8.0, 1.0, 0.0, 0.0, 0.0, 0.0) if t > 0.1 else (0.0,) * 6


#: The ur_rtde backend's I/O is a Python thread: on this shared 2-CPU machine it is sometimes
#: descheduled for more than the 5-period stale budget (10 ms), and the safety layer then stops the
#: trial, as it should. Tests of the backend's plumbing widen the budget (with the operator's
#: override, as a lab would have to); the stale rule itself is tested in test_lost_connection_*
#: (here, default budget) and in test_safety.py / test_guidance.py.
WIDE = {"safety": {"stale_stop_ticks": 50}}


def run_hw_trial(tmp_path, dry_run=False, live=True, condition="adaptive", config=None, cfg_kw=None, wide=True,
                 **double_kw):
    from rgc.robots.trial import hardware_trial_function

    double_kw.setdefault("force", push_along_the_exercise)
    double_kw.setdefault("realtime", True)
    double = URRTDEDouble(**double_kw)
    # rt_priority as recommended for the lab PC (docs/hardware.md): the ur_rtde I/O thread is Python
    # and must deliver a sample within the safety layer's stale budget (5 periods) on a loaded machine
    kw = {"still_window_s": 0.02, "telemetry_live": live, "mute": True, "rt_priority": 70, **(WIDE if wide else {}),
          **(cfg_kw or {})}
    cfg = URConfig(host="127.0.0.10", **kw)
    fn = hardware_trial_function(cfg, dry_run=dry_run, control_factory=double.control_factory,
                                 receive_factory=double.receive_factory, dashboard_factory=double.dashboard_factory,
                                 override_safety_limits=wide)
    out = tmp_path / "trial"
    result = fn(condition, 1, 1, seed=0, out=str(out),
                config=config or {"controller": {}, "trial": {"time_limit_s": 1.0, "telemetry": "full"}, "sim": {"speech_engine": "offline"}})
    return double, result, out


def assert_stopped_after_last_speedl(double):
    names = control_names(double)
    assert names[-3:] == ["speedStop", "stopScript", "disconnect"]
    last = max((i for i, n in enumerate(names) if n == "speedL"), default=-1)
    assert "speedStop" in names[last + 1:]


@pytest.mark.parametrize("live", [True, False])
def test_hardware_trial_writes_the_simulators_trial_folder(tmp_path, live):
    from rgc.sim.telemetry import read_trial

    double, result, out = run_hw_trial(tmp_path, live=live)
    files = read_trial(out)
    tel = files.telemetry
    # the simulator's columns, in its order (docs/telemetry.md); one row per tick (telemetry = full)
    assert list(tel.columns) == list(rgc.SimulationSession.TELEMETRY_COLUMNS)
    assert result.phase == "time_limit" and not result.completed, result.events
    assert len(tel) == result.loop.periods >= 400 and result.duration == pytest.approx(1.0)
    assert tel["t"].iloc[-1] == pytest.approx(result.duration - 0.002, abs=0.01)
    names = [e.get("name") for e in files.events if e["type"] == "phase"]
    assert names[:4] == ["hardware", "watchdog", "ft_zeroed", "start"] and "loop_timing" in names
    assert [e for e in files.events if e["type"] == "phase"][-2]["phase"] == "time_limit"
    # every twist ur_rtde's speedL got is one the tick sent (v_sent of a telemetry row): the I/O
    # thread executes the newest command of the queue and computes nothing itself
    sent = np.array(speedl_args(double))
    v_sent = tel[["v_sent_x", "v_sent_y", "v_sent_z"]].to_numpy()
    assert len(sent) > 0.8 * len(tel)
    gap = np.array([np.abs(v_sent - s[:3]).max(axis=1).min() for s in sent])
    assert gap.max() < 1e-12
    # where the safety layer changed nothing, what was sent is the controller's admittance velocity
    ok = tel["safety_status"].to_numpy() == int(rgc.SafetyStatus.Ok)
    assert ok.sum() > 100
    np.testing.assert_allclose(v_sent[ok], tel[["xd_cmd_x", "xd_cmd_y", "xd_cmd_z"]].to_numpy()[ok], atol=1e-12)
    # the simulation-only columns are unknown on the robot
    assert tel["F_h_true_x"].isna().all() and tel["learner_drive"].isna().all() and not tel["learner_saturated"].any()
    # the person pushes along the exercise (-x): the arm goes with them and progresses along gamma
    assert double.pose[0] < 0.40 - 0.005
    assert tel["s"].iloc[-1] > tel["s"].iloc[0] + 0.05
    assert_stopped_after_last_speedl(double)
    # the RTDE watchdog was kicked every period of the I/O thread
    kicks = control_names(double).count("kickWatchdog")
    assert kicks >= control_names(double).count("waitPeriod") - 1


def test_hardware_trial_dry_run_sends_zeros(tmp_path):
    double, result, out = run_hw_trial(tmp_path, dry_run=True)
    assert speedl_args(double) and (np.array(speedl_args(double)) == 0).all()
    assert double.pose[:3] == [0.40, -0.10, 0.30]
    assert np.abs(result.telemetry[["xd_cmd_x", "xd_cmd_y", "xd_cmd_z"]].to_numpy()).max() > 0


@pytest.mark.parametrize("kind,name", [("protective_stop_at", "PROTECTIVE_STOP"),
                                       ("emergency_stop_at", "ROBOT_EMERGENCY_STOP")])
def test_hardware_trial_records_a_robot_stop(tmp_path, kind, name):
    from rgc.sim.telemetry import read_trial

    double, result, out = run_hw_trial(tmp_path, **{kind: 100})
    assert not result.completed and result.phase == "protective_stop"
    faults = [e for e in read_trial(out).events if e["type"] == "fault"]
    robot = [e for e in faults if e["source"] == "robot"]
    assert len(robot) == 1 and robot[0]["ur_safety_mode"] == name
    # ur_rtde refusing the next speedL (its script stopped with the robot) may be seen first
    assert all(e["source"] in ("robot", "ur_rtde") for e in faults)
    assert result.loop.reason == "fault"
    assert_stopped_after_last_speedl(double)


def test_non_finite_force_never_reaches_speedl(tmp_path):
    # the F/T reading turns NaN at 0.3 s and stays: held for 2 ticks, then NonFiniteForce; every
    # command ur_rtde got is finite
    def force(t):
        return (float("nan"),) * 6 if t > 0.3 else (-8.0, 1.0, 0.0, 0.0, 0.0, 0.0)

    double, result, out = run_hw_trial(tmp_path, force=force, cfg_kw={"zero_ft": False})
    assert result.phase == "protective_stop"
    fault = [e for e in result.events if e["type"] == "fault"][0]
    assert fault["fault"] == "NonFiniteForce"
    sent = np.array(speedl_args(double))
    assert len(sent) > 50 and np.isfinite(sent).all()
    assert_stopped_after_last_speedl(double)


def test_a_hard_push_is_never_sent_over_the_speed_limit(tmp_path):
    # 55 N (below the 60 N force clamp) drives the admittance far beyond 0.25 m/s: ur_rtde only ever
    # gets the safety layer's clamped, rate-limited twist
    limits = rgc.SafetyParams()
    double, result, out = run_hw_trial(tmp_path, force=lambda t: (-55.0, 0.0, 0.0, 0, 0, 0),
                                       cfg_kw={"zero_ft": False}, condition="physical_only")
    sent = np.array(speedl_args(double))
    speed = np.linalg.norm(sent[:, :3], axis=1)
    assert speed.max() <= limits.max_tcp_speed + 1e-12
    assert speed.max() > 0.5 * limits.max_tcp_speed  # it was pushed towards the limit
    assert (np.linalg.norm(sent[:, 3:], axis=1) <= limits.max_tcp_angular_speed + 1e-12).all()


def test_lost_connection_stops_the_arm(tmp_path):
    double, result, out = run_hw_trial(tmp_path, disconnect_at=150, cfg_kw={"zero_ft": False}, wide=False)
    faults = [e for e in result.events if e["type"] == "fault"]
    assert faults[0]["source"] == "ur_rtde" and "connection" in faults[0]["message"]
    # the I/O thread stopped feeding the tick: it latched StaleSensor
    assert result.phase == "protective_stop" and any(e["fault"] == "StaleSensor" for e in faults)
    assert_stopped_after_last_speedl(double)


def test_study_trial_command_runs_on_the_robot(tmp_path, monkeypatch, capsys):
    # rgc-study trial --robot ur5e --robot-ip IP, with the ur_rtde test double behind the backend
    import rgc.robots.trial as hw_trial
    from rgc.cli import main
    from rgc.sim.telemetry import read_trial

    double = URRTDEDouble(force=push_along_the_exercise, realtime=True)
    real = hw_trial.hardware_trial_function

    def with_double(cfg, **kw):
        cfg.still_window_s = 0.02
        cfg.rt_priority = 70
        cfg.safety = dict(WIDE["safety"])
        kw["override_safety_limits"] = True
        return real(cfg, control_factory=double.control_factory, receive_factory=double.receive_factory,
                    dashboard_factory=double.dashboard_factory, **kw)

    monkeypatch.setattr(hw_trial, "hardware_trial_function", with_double)
    cfg = tmp_path / "study.toml"
    cfg.write_text("[study]\ntime_limit_s = 0.5\n")
    out = tmp_path / "real-trial"
    code = main(["trial", "--config", str(cfg), "--condition", "adaptive", "--P", "1", "--V", "1", "--robot", "ur5e",
                 "--robot-ip", "127.0.0.10", "--override-safety-limits", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    files = read_trial(out)
    assert files.info is not None and files.info["condition"] == "adaptive"
    assert list(files.telemetry.columns) == list(rgc.SimulationSession.TELEMETRY_COLUMNS)
    assert len(files.telemetry) > 0 and "speedL" in control_names(double)
    assert control_names(double)[-3:] == ["speedStop", "stopScript", "disconnect"]


def test_verbal_only_on_the_robot_points_to_the_hand_trial(tmp_path, capsys):
    from rgc.cli import main

    code = main(["trial", "--condition", "verbal_only", "--P", "1", "--V", "1", "--robot", "ur5e",
                 "--robot-ip", "127.0.0.10", "--out", str(tmp_path / "v")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "hand-trial" in err[0]
    assert not (tmp_path / "v").exists()


def test_hw_trial_fallback_command(tmp_path, monkeypatch, capsys):
    # without the study's trial hook, rgc-study hw-trial runs the same trial and writes trial.json
    import argparse

    import rgc.robots.cli as hw_cli
    import rgc.robots.trial as hw_trial
    from rgc.sim.telemetry import read_trial

    double = URRTDEDouble(force=push_along_the_exercise, realtime=True)
    real = hw_trial.hardware_trial_function
    monkeypatch.setattr(hw_trial, "hardware_trial_function",
                        lambda cfg, **kw: real(cfg, control_factory=double.control_factory,
                                               receive_factory=double.receive_factory,
                                               dashboard_factory=double.dashboard_factory, **kw))
    monkeypatch.setattr(hw_cli, "_study_offers_trial_hook", lambda: False)
    parser = argparse.ArgumentParser()
    hw_cli.register(parser.add_subparsers())
    out = tmp_path / "hw"
    hw = tmp_path / "hw.toml"
    hw.write_text("still_window_s = 0.02\nrt_priority = 70\n[safety]\nstale_stop_ticks = 50\n")
    args = parser.parse_args(["hw-trial", "--condition", "baseline", "--robot-ip", "127.0.0.10", "--time-limit", "0.5",
                              "--hw-config", str(hw), "--override-safety-limits", "--out", str(out)])
    assert args.func(args) == 0, capsys.readouterr()
    info = read_trial(out).info
    assert info["condition"] == "baseline" and info["stop_reason"] == "time_limit"
    assert info["override_safety_limits"] and info["duration"] == pytest.approx(0.5)
    assert "baseline on ur5e at 127.0.0.10" in capsys.readouterr().out


def test_one_time_limit_for_simulated_and_real_trials():
    import rgc.robots.cli as hw_cli
    from rgc.sim.trial import TRIAL_DEFAULTS

    assert TRIAL_DEFAULTS["time_limit_s"] == rgc.GuidanceSessionParams().time_limit_s == rgc.DEFAULT_TIME_LIMIT_S
    assert rgc.SessionParams().time_limit_s == rgc.DEFAULT_TIME_LIMIT_S
    import argparse

    parser = argparse.ArgumentParser()
    hw_cli.register_hw_trial(parser.add_subparsers())
    args = parser.parse_args(["hw-trial", "--condition", "baseline", "--robot-ip", "x", "--out", "o"])
    assert args.time_limit is None  # the trial config's default, the simulator's


def test_hardware_trial_speaks_like_the_simulation(tmp_path):
    """The baseline's fixed policy speaks on the robot too: utterance events with their real
    duration, the controller's speaking input set while one lasts, none overlapping."""
    from rgc.sim.telemetry import read_trial

    double, result, out = run_hw_trial(tmp_path, condition="baseline", config={
        "controller": {}, "trial": {"time_limit_s": 4.0, "telemetry": "full"}, "sim": {"speech_engine": "offline"}})
    files = read_trial(out)
    utterances = [e for e in files.events if e["type"] == "utterance"]
    assert utterances, "the baseline speaks at a constant rate"
    tel = files.telemetry
    for u in utterances:
        assert u["engine"] == "offline"
        assert u["duration"] > 0 and u["words"] == len(u["text"].split())
        # the decision is taken on the snapshot of the tick at `onset`; the utterance reaches the loop
        # when the Python side has reacted (its 5 ms poll, longer on a loaded machine): from the
        # first speaking tick on, the input stays set until the utterance's end (no wall-time bound)
        window = tel[(tel.t >= u["onset"] - 1e-6) & (tel.t < u["onset"] + u["duration"] - 0.01)]
        speaking = window["speaking"].astype(bool).to_numpy()
        assert speaking.any(), f"the utterance at {u['onset']:.3f} s never reached the loop while it lasted"
        assert speaking[speaking.argmax():].all()
        after = tel[(tel.t >= u["onset"] + u["duration"] + 0.01) & (tel.t < u["onset"] + u["duration"] + 0.05)]
        assert not after["speaking"].astype(bool).any() or any(
            v["onset"] <= u["onset"] + u["duration"] + 0.05 for v in utterances if v["onset"] > u["onset"])
    for a, b in zip(utterances, utterances[1:]):
        assert b["onset"] >= a["onset"] + a["duration"] - 1e-6
    # physical_only says nothing
    double, result, out2 = run_hw_trial(tmp_path / "p", condition="physical_only", config={
        "controller": {}, "trial": {"time_limit_s": 1.0}, "sim": {"speech_engine": "offline"}})
    assert not [e for e in read_trial(out2).events if e["type"] == "utterance"]
