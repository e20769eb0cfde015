"""rgc.SafetyLayer and the pure safety functions, against NumPy references."""
import math

import numpy as np
import pytest

import rgc


def make_state(seq, x=(0.4, 0.1, 0.3), force=(1.0, 2.0, -3.0)):
    s = rgc.RobotState(6)
    s.sequence = seq
    s.t = 0.002 * seq
    s.q = np.array([0.1, -1.2, 1.5, -1.8, -1.57, 0.0])
    T = np.eye(4)
    T[:3, 3] = x
    s.T_base_tool0 = T
    s.wrench_base = np.r_[force, 0.1, -0.2, 0.3]
    return s


def test_clamp_norm_matches_numpy():
    rng = np.random.default_rng(0)
    for v in rng.normal(0, 50, size=(200, 3)):
        out, clamped = rgc.clamp_norm(v, 30.0)
        n = np.linalg.norm(v)
        expected = v if n <= 30.0 else v * 30.0 / n
        assert clamped == (n > 30.0)
        np.testing.assert_allclose(out, expected, rtol=1e-12)


def test_limit_rate_matches_numpy():
    rng = np.random.default_rng(1)
    a, dt = 2.5, 0.002
    for _ in range(200):
        prev, v = rng.normal(0, 0.1, 3), rng.normal(0, 0.1, 3)
        out, limited = rgc.limit_rate(prev, v, a, dt)
        dv = v - prev
        n = np.linalg.norm(dv)
        expected = v if n <= a * dt else prev + dv * (a * dt / n)
        assert limited == (n > a * dt)
        np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-15)


def test_workspace_clamp_reference():
    box = rgc.WorkspaceBox([-0.5, -0.5, 0.0], [0.5, 0.5, 0.6])
    rng = np.random.default_rng(2)
    dt, a = 0.002, 2.5
    for _ in range(500):
        x = rng.uniform(-0.6, 0.7, 3)
        v = rng.normal(0, 0.3, 3)
        out, changed = rgc.workspace_clamp(x, v, box, dt, a)
        ref = v.copy()
        for i in range(3):
            if v[i] > 0:
                d = max(0.0, box.upper[i] - x[i])
                ref[i] = min(v[i], d / dt, math.sqrt(2 * a * d))
            elif v[i] < 0:
                d = max(0.0, x[i] - box.lower[i])
                ref[i] = max(v[i], -min(d / dt, math.sqrt(2 * a * d)))
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=0)
        assert changed == (not np.array_equal(out, v))


def test_watchdog_and_hold():
    w = rgc.StaleSampleWatchdog(2)
    assert w.update(1) == rgc.WatchdogVerdict.Fresh
    assert w.update(1) == rgc.WatchdogVerdict.Stale
    assert w.update(1) == rgc.WatchdogVerdict.Expired
    h = rgc.NonFiniteHold(2)
    good = np.arange(6.0)
    assert h.update(good)[0] == rgc.HoldVerdict.Valid
    verdict, held = h.update(np.full(6, np.nan))
    assert verdict == rgc.HoldVerdict.Held
    np.testing.assert_array_equal(held, good)


def test_params_validate_names_field():
    p = rgc.SafetyParams()
    assert p.max_tcp_speed == 0.25
    p.max_tcp_speed = 0.0
    with pytest.raises(rgc.ConfigError, match="max_tcp_speed"):
        p.validate()
    with pytest.raises(rgc.ConfigError, match="max_tcp_speed"):
        rgc.SafetyLayer(p)
    p = rgc.SafetyParams()
    p.workspace = rgc.WorkspaceBox([0, 0, 0], [1, -1, 1])
    with pytest.raises(rgc.ConfigError, match=r"workspace.upper\[1\]"):
        p.validate()


def test_layer_nan_force_hold_then_stop_latched_until_reset():
    layer = rgc.SafetyLayer()
    st, out = layer.filter_input(make_state(1))
    assert st == rgc.SafetyStatus.Ok
    valid = out.wrench_base
    for seq in (2, 3):
        s = make_state(seq)
        s.wrench_base = np.r_[np.nan, 0, 0, 0, 0, 0]
        st, out = layer.filter_input(s)
        assert st == rgc.SafetyStatus.Holding
        np.testing.assert_array_equal(out.wrench_base, valid)
    s = make_state(4)
    s.wrench_base = np.full(6, np.inf)
    st, out = layer.filter_input(s)
    assert st == rgc.SafetyStatus.ProtectiveStop
    assert layer.fault == rgc.SafetyFault.NonFiniteForce
    assert layer.event.t == pytest.approx(s.t)
    st, cmd = layer.filter_command(make_state(5), [0.1, 0, 0], 0.002)
    assert st == rgc.SafetyStatus.ProtectiveStop and cmd.kind == rgc.CommandKind.Stop
    layer.reset()
    st, out = layer.filter_input(make_state(6))
    assert st == rgc.SafetyStatus.Ok
    st, cmd = layer.filter_command(out, [0.001, 0, 0], 0.002)
    assert cmd.kind == rgc.CommandKind.SpeedL
    np.testing.assert_allclose(cmd.twist_base, [0.001, 0, 0, 0, 0, 0])


def test_layer_command_never_exceeds_limits_or_is_nonfinite():
    layer = rgc.SafetyLayer()
    _, out = layer.filter_input(make_state(1))
    rng = np.random.default_rng(5)
    prev = np.zeros(3)
    for _ in range(500):
        v = rng.normal(0, 1.0, 3)
        st, cmd = layer.filter_command(out, v, 0.002)
        lin = cmd.twist_base[:3]
        assert np.linalg.norm(lin) <= 0.25 + 1e-12
        assert np.linalg.norm(lin - prev) <= 2.5 * 0.002 + 1e-12
        prev = lin
    st, cmd = layer.filter_command(out, [np.nan, 0, 0], 0.002)
    assert st == rgc.SafetyStatus.ProtectiveStop
    assert cmd.finite() and cmd.kind == rgc.CommandKind.Stop
    assert layer.fault == rgc.SafetyFault.NonFiniteCommand


def test_layer_stale_and_overforce():
    p = rgc.SafetyParams()
    p.stale_stop_ticks = 3
    layer = rgc.SafetyLayer(p)
    layer.filter_input(make_state(1))
    assert layer.filter_input(make_state(1))[0] == rgc.SafetyStatus.Holding
    assert layer.filter_input(make_state(1))[0] == rgc.SafetyStatus.Holding
    assert layer.filter_input(make_state(1))[0] == rgc.SafetyStatus.ProtectiveStop
    assert layer.fault == rgc.SafetyFault.StaleSensor
    # 100 N: rejected while it is a spike (< over_force_confirm_s = 4 ms), clamped once sustained.
    layer = rgc.SafetyLayer()
    layer.filter_input(make_state(1))
    for seq in (2, 3):
        st, out = layer.filter_input(make_state(seq, force=(0, 0, 100.0)))
        assert st == rgc.SafetyStatus.Holding and layer.limits & int(rgc.SafetyLimit.Spike)
        np.testing.assert_allclose(out.force, [1.0, 2.0, -3.0])
    st, out = layer.filter_input(make_state(4, force=(0, 0, 100.0)))
    assert st == rgc.SafetyStatus.Limited
    assert layer.limits & int(rgc.SafetyLimit.Force)
    np.testing.assert_allclose(out.force, [0, 0, 60.0])
    # 141 N (above the ISO/TS 15066 hand limit, the default stop_force 140 N) sustained: stop.
    for seq in (5, 6, 7):
        st, _ = layer.filter_input(make_state(seq, force=(0, 0, 141.0)))
    assert st == rgc.SafetyStatus.ProtectiveStop and layer.fault == rgc.SafetyFault.OverForce
    assert layer.event.t == pytest.approx(0.014)  # 4 ms after the first 141 N sample at 10 ms


# ---- ceilings, the last check, configs -------------------------------------------------------------


@pytest.mark.parametrize("key, value", [("stop_force", 1e12), ("stop_force", 150.0), ("stale_stop_ticks", 10**9),
                                        ("max_tcp_speed", 0.5), ("max_tcp_acceleration", 10.0)])
def test_config_above_a_ceiling_is_refused_naming_the_field(key, value):
    from rgc.safety import load_safety_params, override_record

    with pytest.raises(rgc.ConfigError, match=rf"sim\.safety: .*{key} = .*ceiling.*--override-safety-limits"):
        load_safety_params({key: value}, "sim.safety")
    p = load_safety_params({key: value}, "sim.safety", override_safety_limits=True)
    assert getattr(p, key) == value
    import io

    err = io.StringIO()
    rec = override_record(p, True, stream=err)
    assert rec["override_safety_limits"] is True and rec["safety_beyond_ceilings"][0].startswith(key)
    assert key in err.getvalue()


def test_no_config_key_can_override_the_ceilings():
    from rgc.safety import load_safety_params

    with pytest.raises(rgc.ConfigError, match="override_safety_limits: cannot be set in a config file"):
        load_safety_params({"override_safety_limits": True, "stop_force": 1e12})


@pytest.mark.parametrize("key, value", [("stop_force", "150"), ("stale_stop_ticks", True), ("stale_stop_ticks", 2.5),
                                        ("max_force", None), ("workspace_lower", [0, 0])])
def test_config_types_are_strict(key, value):
    from rgc.safety import load_safety_params

    with pytest.raises(rgc.ConfigError, match=rf"safety\.{key}"):
        load_safety_params({key: value})


def test_command_guard_refuses_nan_and_overspeed():
    guard = rgc.CommandGuard()
    for twist, fault in (([np.nan, 0, 0, 0, 0, 0], rgc.GuardFault.NonFinite),
                         ([5.0, 0, 0, 0, 0, 0], rgc.GuardFault.Speed),
                         ([0.2, 0, 0, 0, 0, 0], rgc.GuardFault.Acceleration)):
        guard.reset()
        verdict, cmd = guard.check(rgc.RobotCommand.speed_l(np.array(twist), 2.5), 0.002)
        assert verdict == fault
        assert cmd.kind == rgc.CommandKind.Stop and cmd.finite()


def test_command_guard_accepts_a_face_cut_with_rate_limited_growth_elsewhere():
    # the workspace clamp cuts the outward component at a face while the rate limiter lets another
    # grow (the safety layer's own output at a face): accepted; a turn or reversal beyond the rate
    # limit is not (the oracle: per-axis braking is free, the rest is bounded by a dt)
    p = rgc.SafetyParams()
    dt = 0.002
    step = p.max_tcp_acceleration * dt
    for prev, now, ok in (([0.1, 0.02, 0], [0.0, 0.02 + 0.9 * step, 0], True),   # x cut, y grows within the limit
                          ([0.1, 0.02, 0], [0.0, 0.02 + 1.5 * step, 0], False),  # y grows too fast
                          ([0.1, 0.0, 0], [-0.05, 0.0, 0], False),               # a reversal is no braking
                          ([0.1, 0.1, 0], [0.05, 0.0, 0], True),                 # both shrink
                          ([0.1, 0.0, 0], [0.0, 0.1, 0], False)):                # a turn
        guard = rgc.CommandGuard()
        v0, _ = guard.check(rgc.RobotCommand.speed_l(np.array([0, 0, 0, 0, 0, 0.0]), 2.5), dt)
        # ramp to prev within the rate limit, then the step under test
        n = int(np.ceil(np.linalg.norm(prev) / step)) + 1
        for k in range(1, n + 1):
            verdict, _ = guard.check(rgc.RobotCommand.speed_l(np.array(prev + [0, 0, 0]) * min(1.0, k / n), 2.5), dt)
            assert verdict == rgc.GuardFault.None_
        verdict, _ = guard.check(rgc.RobotCommand.speed_l(np.array(now + [0, 0, 0]), 2.5), dt)
        assert (verdict == rgc.GuardFault.None_) == ok, (prev, now, verdict)


class _LogRobot(rgc.RobotInterface):
    """A Python backend that records what reaches it (the ur_rtde backend is one of these)."""

    def __init__(self):
        rgc.RobotInterface.__init__(self)
        self.sent = []
        self.seq = 0

    def n_joints(self):
        return 6

    def read_state(self):
        self.seq += 1
        s = rgc.RobotState(6)
        s.sequence = self.seq
        return s

    def write_command(self, command):
        self.sent.append((command.kind, np.array(command.twist_base)))

    def stop(self):
        self.sent.append(("stop", None))


def test_python_stepped_loop_never_passes_nan_or_overspeed_to_a_python_backend():
    for bad in ([np.nan, 0, 0, 0, 0, 0], [5.0, 0, 0, 0, 0, 0]):
        robot = _LogRobot()
        p = rgc.RealtimeLoopParams()
        p.policy = rgc.RealtimePolicy.Off
        loop = rgc.RealtimeLoop(robot, p, clock="fake")
        loop.read_once()
        assert loop.write_once(rgc.RobotCommand.speed_l(np.zeros(6), 2.5))
        loop.read_once()
        assert not loop.write_once(rgc.RobotCommand.speed_l(np.array(bad), 2.5))
        loop.read_once()
        assert not loop.write_once(rgc.RobotCommand.speed_l(np.array([0.001, 0, 0, 0, 0, 0]), 2.5))  # halted
        assert loop.halted and loop.statistics["stop_reason"] == rgc.StopReason.CommandRejected
        for kind, twist in robot.sent:
            if twist is not None:
                assert np.all(np.isfinite(twist)) and np.linalg.norm(twist[:3]) <= 0.25
        assert [k for k, _ in robot.sent[1:]] == [rgc.CommandKind.Stop, "stop", rgc.CommandKind.Stop]
        loop.rearm()
        loop.read_once()
        assert loop.write_once(rgc.RobotCommand.speed_l(np.array([0.001, 0, 0, 0, 0, 0]), 2.5))
        assert robot.sent[-1][0] == rgc.CommandKind.SpeedL
