"""rgc.SimulatedUR5 from Python: construction, speedL/speedJ, F/T model, faults, and the
RobotInterface contract shared with Python hardware backends."""
import numpy as np
import pytest

import rgc


@pytest.fixture(scope="module")
def model():
    return rgc.RobotModel.ur5e()


def quiet_params():
    p = rgc.SimulatedUR5Params()
    p.wrench_noise_std = np.zeros(6)
    return p


def test_start_at_tcp_position(model):
    goal = np.array([0.35, 0.15, 0.30])
    robot = rgc.SimulatedUR5(model, quiet_params(), tcp_position=goal)
    np.testing.assert_allclose(robot.tcp_position, goal, atol=1e-9)
    np.testing.assert_allclose(model.fk(robot.q)[:3, 3], goal, atol=1e-9)  # independent FK
    s = robot.read_state()
    np.testing.assert_allclose(s.tcp_position, goal, atol=1e-9)
    assert s.n_joints == 6
    with pytest.raises(rgc.InvalidArgument, match="tcp_position"):
        rgc.SimulatedUR5(model, tcp_position=[5.0, 0.0, 0.0])
    with pytest.raises(rgc.InvalidArgument, match="not both"):
        rgc.SimulatedUR5(model, q0=np.zeros(6), tcp_position=goal)
    bad = rgc.SimulatedUR5Params()
    bad.joint_acceleration_limit = -1
    with pytest.raises(rgc.ConfigError, match="joint_acceleration_limit"):
        rgc.SimulatedUR5(model, bad)


def test_speedl_tracks_twist_and_twist_matches_fk(model):
    robot = rgc.SimulatedUR5(model, quiet_params(), tcp_position=[0.4, 0.0, 0.3])
    x0 = robot.tcp_position
    v = np.array([0.0, 0.05, -0.02])
    robot.write_command(rgc.RobotCommand.speed_l(np.r_[v, 0, 0, 0]))
    robot.step_n(500, 0.002)
    np.testing.assert_allclose(robot.tcp_twist[:3], v, atol=2e-4)
    tau = robot.params.servo_time_constant
    np.testing.assert_allclose(robot.tcp_position - x0, v * (1.0 - tau), atol=1e-3)
    # Twist = J qd (numpy product of the model's Jacobian).
    np.testing.assert_allclose(robot.tcp_twist, model.jacobian(robot.q) @ robot.qd, atol=1e-12)


def test_speedj_lag_closed_form(model):
    p = quiet_params()
    p.joint_acceleration_limit = 1e6
    robot = rgc.SimulatedUR5(model, p)
    target = np.array([0.1, 0.0, -0.1, 0.05, 0.0, 0.2])
    robot.write_command(rgc.RobotCommand.speed_j(target))
    robot.step_n(25, 0.002)
    np.testing.assert_allclose(robot.qd, target * (1 - np.exp(-0.05 / p.servo_time_constant)), atol=1e-12)


def test_wrench_model_and_determinism(model):
    p = rgc.SimulatedUR5Params()
    p.seed = 7
    p.wrench_bias = [1, 0, 0, 0, 0, 0]
    a, b = rgc.SimulatedUR5(model, p), rgc.SimulatedUR5(model, p)
    a.set_external_wrench([0.0, 5.0, 0.0])
    b.set_external_wrench([0.0, 5.0, 0.0])
    fa, fb = [], []
    for _ in range(4000):
        a.step(0.002)
        b.step(0.002)
        fa.append(a.read_state().force)
        fb.append(b.read_state().force)
    fa = np.array(fa)
    np.testing.assert_array_equal(fa, np.array(fb))
    np.testing.assert_allclose(fa.mean(axis=0), [1.0, 5.0, 0.0], atol=4 * 1.0 / np.sqrt(4000))
    np.testing.assert_allclose(fa.std(axis=0), [1.0, 1.0, 1.0], rtol=0.05)


def test_faults_for_the_safety_layer(model):
    robot = rgc.SimulatedUR5(model)
    layer = rgc.SafetyLayer()
    robot.step(0.002)
    st, _ = layer.filter_input(robot.read_state())
    assert st in (rgc.SafetyStatus.Ok, rgc.SafetyStatus.Limited)
    robot.set_external_wrench([np.nan, 0, 0])
    statuses = []
    for _ in range(3):
        robot.step(0.002)
        statuses.append(layer.filter_input(robot.read_state())[0])
    assert statuses == [rgc.SafetyStatus.Holding, rgc.SafetyStatus.Holding, rgc.SafetyStatus.ProtectiveStop]
    assert layer.fault == rgc.SafetyFault.NonFiniteForce
    robot.write_command(rgc.RobotCommand.speed_l([np.nan] * 6))
    assert robot.rejected_commands == 1 and robot.command.kind == rgc.CommandKind.Stop


def test_python_backend_implements_the_interface():
    class Backend(rgc.RobotInterface):
        def __init__(self):
            super().__init__()
            self.commands = []
            self.stopped = False

        def n_joints(self):
            return 6

        def read_state(self):
            s = rgc.RobotState(6)
            s.sequence = len(self.commands)
            return s

        def write_command(self, command):
            self.commands.append(command)

        def stop(self):
            self.stopped = True

    b = Backend()
    assert isinstance(b, rgc.RobotInterface)
    b.write_command(rgc.RobotCommand.speed_l(np.zeros(6)))
    assert b.read_state().sequence == 1
    assert isinstance(rgc.SimulatedUR5(rgc.RobotModel.ur5e()), rgc.RobotInterface)
