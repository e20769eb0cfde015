// Tests of include/rgc/sim/robot.hpp against closed forms (first-order lag), finite differences of
// FK (the TCP twist), pose_error (the orientation hold), sample statistics (the F/T noise) and the
// malloc counter (step allocates nothing).
#include <cmath>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "rgc/error.hpp"
#include "rgc/kinematics.hpp"
#include "rgc/sim/robot.hpp"
#include "support/malloc_counter.hpp"

namespace rgc {
namespace {

using sim::SimulatedUR5;
using sim::SimulatedUR5Params;

RobotModel ur5e() { return RobotModel::from_urdf_file(std::string(RGC_SOURCE_URDF_DIR) + "/ur5e.urdf"); }
VecX home() {
  VecX q(6);
  q << 0.3, -1.7, 1.8, -1.7, -1.57, 0.2;
  return q;
}
SimulatedUR5Params quiet() {
  SimulatedUR5Params p;
  p.wrench_noise_std.setZero();
  return p;
}

TEST(SimulatedUR5, RejectsBadParametersAndStartPose) {
  SimulatedUR5Params p;
  p.servo_time_constant = 0.0;
  try {
    SimulatedUR5 s(ur5e(), p, home());
    ADD_FAILURE();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("servo_time_constant"), std::string::npos);
  }
  p = SimulatedUR5Params();
  p.wrench_noise_std[4] = -1.0;
  EXPECT_THROW(SimulatedUR5(ur5e(), p, home()), ConfigError);
  VecX q = home();
  q[2] = 100.0;  // outside the elbow's [-2 pi, 2 pi]
  try {
    SimulatedUR5 s(ur5e(), SimulatedUR5Params(), q);
    ADD_FAILURE();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("q0[2]"), std::string::npos);
  }
  EXPECT_THROW(SimulatedUR5(ur5e(), SimulatedUR5Params(), VecX::Zero(5)), InvalidArgument);
}

TEST(SimulatedUR5, SpeedJFollowsTheFirstOrderLagClosedForm) {
  SimulatedUR5Params p = quiet();
  p.joint_acceleration_limit = 1e6;  // take the acceleration limit out of the way
  SimulatedUR5 robot(ur5e(), p, home());
  VecX target(6);
  target << 0.1, -0.05, 0.08, 0.0, 0.02, -0.1;
  robot.write_command(RobotCommand::speed_j(target));
  const double dt = 0.002, tau = p.servo_time_constant;
  for (int k = 1; k <= 200; ++k) {
    robot.step(dt);
    const double t = k * dt;
    const VecX qd_ref = target * (1.0 - std::exp(-t / tau));
    // q(t) = q0 + sum of qd over the steps (semi-implicit Euler of the exact lag).
    ASSERT_LT((robot.qd() - qd_ref).cwiseAbs().maxCoeff(), 1e-12) << "k=" << k;
  }
  // Position: the continuous solution q0 + target (t - tau (1 - e^{-t/tau})), up to the O(dt) of
  // the Euler sum.
  const double t = 200 * dt;
  const VecX q_ref = home() + target * (t - tau * (1.0 - std::exp(-t / tau)));
  EXPECT_LT((robot.q() - q_ref).cwiseAbs().maxCoeff(), 0.2 * dt);
  EXPECT_NEAR(robot.t(), t, 1e-12);
}

TEST(SimulatedUR5, AccelerationVelocityAndPositionLimits) {
  SimulatedUR5 robot(ur5e(), quiet(), home());
  const VecX& qd_max = robot.model().velocity_limits();
  VecX target = VecX::Constant(6, 10.0);  // above every velocity limit
  target[1] = -10.0;
  robot.write_command(RobotCommand::speed_j(target));
  const double dt = 0.002;
  VecX prev = robot.qd();
  for (int k = 0; k < 400; ++k) {
    robot.step(dt);
    const VecX dqd = robot.qd() - prev;
    ASSERT_LE(dqd.cwiseAbs().maxCoeff(), 10.0 * dt * (1 + 1e-12));  // joint_acceleration_limit
    ASSERT_TRUE((robot.qd().cwiseAbs().array() <= qd_max.array() * (1 + 1e-12)).all());
    ASSERT_TRUE((robot.q().array() <= robot.model().q_max().array()).all());
    ASSERT_TRUE((robot.q().array() >= robot.model().q_min().array()).all());
    prev = robot.qd();
  }
  // The servo settled at the target scaled uniformly into the limits (direction kept).
  const double scale = (target.cwiseAbs().array() / qd_max.array()).maxCoeff();
  EXPECT_LT((robot.qd() - target / scale).cwiseAbs().maxCoeff(), 1e-6);
  // Drive the elbow into its limit: it stops there, flagged.
  VecX e = VecX::Zero(6);
  e[2] = 3.0;
  robot.write_command(RobotCommand::speed_j(e));
  for (int k = 0; k < 2000; ++k) robot.step(dt);
  EXPECT_DOUBLE_EQ(robot.q()[2], robot.model().q_max()[2]);
  EXPECT_EQ(robot.qd()[2], 0.0);
  EXPECT_TRUE(robot.position_limited_joints() & (1u << 2));
}

TEST(SimulatedUR5, TcpTwistMatchesFiniteDifferencesOfFk) {
  SimulatedUR5 robot(ur5e(), quiet(), home());
  VecX target(6);
  target << 0.2, -0.1, 0.15, 0.3, -0.2, 0.25;
  robot.write_command(RobotCommand::speed_j(target));
  for (int k = 0; k < 100; ++k) robot.step(0.002);
  // After settling, qd is constant: the linear twist is the derivative of the FK position.
  KinematicsWorkspace ws(robot.model());
  const double h = 1e-6;
  Mat4 Ta, Tb;
  const VecX q = robot.q(), qd = robot.qd();
  ws.fk_into(q - h * qd, Ta);
  ws.fk_into(q + h * qd, Tb);
  const Vec3 v_fd = (Tb.block<3, 1>(0, 3) - Ta.block<3, 1>(0, 3)) / (2 * h);
  EXPECT_LT((robot.tcp_twist().head<3>() - v_fd).norm(), 1e-7);
  // Angular part: R_dot R^T = [w]x.
  const Mat3 Rd = (Tb.block<3, 3>(0, 0) - Ta.block<3, 3>(0, 0)) / (2 * h);
  const Mat3 W = Rd * robot.T_base_tool0().block<3, 3>(0, 0).transpose();
  const Vec3 w_fd(W(2, 1), W(0, 2), W(1, 0));
  EXPECT_LT((robot.tcp_twist().tail<3>() - w_fd).norm(), 1e-7);
}

TEST(SimulatedUR5, SpeedLMovesTheTcpAndHoldsTheOrientation) {
  SimulatedUR5 robot(ur5e(), quiet(), home());
  const Vec3 x0 = robot.tcp_position();
  const Mat3 R0 = robot.T_base_tool0().block<3, 3>(0, 0);
  Vec6 tw = Vec6::Zero();
  tw.head<3>() = Vec3(0.05, -0.03, 0.02);
  robot.write_command(RobotCommand::speed_l(tw));
  const double dt = 0.002;
  const int n = 500;  // 1 s
  for (int k = 0; k < n; ++k) robot.step(dt);
  EXPECT_LT((robot.tcp_twist().head<3>() - tw.head<3>()).norm(), 2e-4);
  EXPECT_LT(robot.tcp_twist().tail<3>().norm(), 2e-3);
  // Displacement: v (t - tau) for a first-order lag from rest, up to the IK's path curvature.
  const double t = n * dt, tau = robot.params().servo_time_constant;
  EXPECT_LT((robot.tcp_position() - x0 - tw.head<3>() * (t - tau)).norm(), 1e-3);
  const Eigen::AngleAxisd err(R0 * robot.T_base_tool0().block<3, 3>(0, 0).transpose());
  EXPECT_LT(err.angle(), 2e-3);
}

TEST(SimulatedUR5, OrientationHoldDecaysAnErrorAtTheGain) {
  SimulatedUR5Params p = quiet();
  p.orientation_hold_gain = 2.0;
  SimulatedUR5 robot(ur5e(), p, home());
  const Mat3 R = robot.T_base_tool0().block<3, 3>(0, 0);
  const Mat3 R_ref = Eigen::AngleAxisd(0.1, Vec3(0.0, 0.6, 0.8)) * R;
  robot.set_orientation_reference(R_ref);
  // orientation_hold_rate equals gain * the rotation part of pose_error (an independent oracle).
  Mat4 T_ref = robot.T_base_tool0();
  T_ref.block<3, 3>(0, 0) = R_ref;
  EXPECT_LT((orientation_hold_rate(R_ref, R, 2.0) - 2.0 * pose_error(T_ref, robot.T_base_tool0()).tail<3>()).norm(), 1e-12);
  robot.write_command(RobotCommand::speed_l(Vec6::Zero()));
  const double dt = 0.002;
  for (int k = 0; k < 500; ++k) robot.step(dt);  // 1 s
  const Eigen::AngleAxisd err(R_ref * robot.T_base_tool0().block<3, 3>(0, 0).transpose());
  // Second-order system (hold gain k, lag tau): close to 0.1 exp(-k (t - tau)) for k tau << 1.
  const double expected = 0.1 * std::exp(-2.0 * (1.0 - p.servo_time_constant));
  EXPECT_NEAR(err.angle(), expected, 0.1 * expected);
  EXPECT_LT(robot.tcp_twist().head<3>().norm(), 1e-3);  // the position barely moves
}

TEST(SimulatedUR5, SpeedLAccelerationRampsTheTwist) {
  SimulatedUR5 robot(ur5e(), quiet(), home());
  Vec6 tw = Vec6::Zero();
  tw[0] = 0.1;
  robot.write_command(RobotCommand::speed_l(tw, 0.5));  // 0.5 m/s^2: 0.2 s to reach 0.1 m/s
  for (int k = 0; k < 50; ++k) robot.step(0.002);        // 0.1 s: ramp at 0.05, lagging behind
  EXPECT_LT(robot.tcp_twist()[0], 0.05 + 1e-9);
  EXPECT_GT(robot.tcp_twist()[0], 0.03);
  for (int k = 0; k < 250; ++k) robot.step(0.002);
  EXPECT_NEAR(robot.tcp_twist()[0], 0.1, 1e-3);
}

TEST(SimulatedUR5, WrenchIsExternalPlusBiasPlusSeededNoise) {
  SimulatedUR5Params p;
  p.wrench_bias << 0.5, -1.0, 2.0, 0.01, 0.0, -0.02;
  p.wrench_noise_std << 1.0, 2.0, 0.5, 0.02, 0.05, 0.01;
  p.seed = 42;
  SimulatedUR5 robot(ur5e(), p, home());
  Vec6 ext;
  ext << 3.0, 0.0, -4.0, 0.1, 0.2, 0.0;
  robot.set_external_wrench(ext);
  const int n = 20000;
  Vec6 sum = Vec6::Zero(), sum2 = Vec6::Zero();
  RobotState s(6);
  for (int k = 0; k < n; ++k) {
    robot.step(0.002);
    robot.read_state(s);
    const Vec6 d = s.wrench_base - ext - p.wrench_bias;
    sum += d;
    sum2 += d.cwiseProduct(d);
  }
  for (int i = 0; i < 6; ++i) {
    const double mean = sum[i] / n, sd = std::sqrt(sum2[i] / n - mean * mean);
    EXPECT_LT(std::abs(mean), 4.0 * p.wrench_noise_std[i] / std::sqrt(n)) << i;
    EXPECT_NEAR(sd, p.wrench_noise_std[i], 0.03 * p.wrench_noise_std[i]) << i;
  }
  // Same seed, same readings; another seed, other readings.
  SimulatedUR5 a(ur5e(), p, home()), b(ur5e(), p, home());
  p.seed = 43;
  SimulatedUR5 c(ur5e(), p, home());
  RobotState sa(6), sb(6), sc(6);
  for (int k = 0; k < 10; ++k) {
    a.step(0.002);
    b.step(0.002);
    c.step(0.002);
  }
  a.read_state(sa);
  b.read_state(sb);
  c.read_state(sc);
  EXPECT_EQ(sa.wrench_base, sb.wrench_base);
  EXPECT_NE(sa.wrench_base, sc.wrench_base);
}

TEST(SimulatedUR5, RejectsNonFiniteCommandsAndHonoursStops) {
  SimulatedUR5 robot(ur5e(), quiet(), home());
  VecX qd = VecX::Constant(6, 0.1);
  robot.write_command(RobotCommand::speed_j(qd));
  for (int k = 0; k < 100; ++k) robot.step(0.002);
  EXPECT_GT(robot.qd().norm(), 0.2);
  Vec6 bad = Vec6::Zero();
  bad[1] = std::numeric_limits<double>::quiet_NaN();
  robot.write_command(RobotCommand::speed_l(bad));
  EXPECT_EQ(robot.rejected_commands(), 1u);
  EXPECT_EQ(robot.command().kind, CommandKind::Stop);
  for (int k = 0; k < 200; ++k) robot.step(0.002);
  EXPECT_LT(robot.qd().norm(), 1e-9);
  EXPECT_TRUE(robot.q().allFinite());
  // Protective stop: brakes and ignores commands until cleared.
  robot.trigger_protective_stop();
  robot.write_command(RobotCommand::speed_j(qd));
  for (int k = 0; k < 100; ++k) robot.step(0.002);
  EXPECT_LT(robot.qd().norm(), 1e-9);
  RobotState s(6);
  robot.read_state(s);
  EXPECT_TRUE(s.protective_stop);
  robot.clear_protective_stop();
  for (int k = 0; k < 100; ++k) robot.step(0.002);
  EXPECT_GT(robot.qd().norm(), 0.2);
}

TEST(SimulatedUR5, FrozenSensorRepeatsTheSample) {
  SimulatedUR5 robot(ur5e(), SimulatedUR5Params(), home());
  RobotState a(6), b(6);
  robot.step(0.002);
  robot.read_state(a);
  robot.set_sensor_frozen(true);
  robot.write_command(RobotCommand::speed_j(VecX::Constant(6, 0.1)));
  for (int k = 0; k < 10; ++k) robot.step(0.002);
  robot.read_state(b);
  EXPECT_EQ(a.sequence, b.sequence);
  EXPECT_EQ(a.q, b.q);
  EXPECT_EQ(a.wrench_base, b.wrench_base);
  robot.set_sensor_frozen(false);
  robot.read_state(b);
  EXPECT_GT(b.sequence, a.sequence);
  EXPECT_NE(a.q, b.q);
}

TEST(SimulatedUR5, StepOnWriteAdvancesTheSimulation) {
  SimulatedUR5Params p = quiet();
  p.step_on_write_dt = 0.002;
  SimulatedUR5 robot(ur5e(), p, home());
  for (int k = 0; k < 10; ++k) robot.write_command(RobotCommand::speed_j(VecX::Constant(6, 0.1)));
  EXPECT_NEAR(robot.t(), 0.02, 1e-12);
  robot.stop();
  EXPECT_NEAR(robot.t(), 0.022, 1e-12);
}

TEST(SimulatedUR5, StepReadWriteAllocateNothing) {
  SimulatedUR5 robot(ur5e(), SimulatedUR5Params(), home());
  RobotState s(6);
  Vec6 tw;
  tw << 0.05, 0.02, -0.01, 0.0, 0.0, 0.05;
  const RobotCommand speed_l = RobotCommand::speed_l(tw, 1.0);
  const RobotCommand speed_j = RobotCommand::speed_j(VecX::Constant(6, 0.05));
  test::MallocCounter count;
  for (int k = 0; k < 300; ++k) {
    robot.write_command(k < 150 ? speed_l : speed_j);
    robot.set_external_wrench(Vec6::Constant(1.0));
    robot.step(0.002);
    robot.read_state(s);
  }
  robot.stop();
  robot.step(0.002);
  EXPECT_EQ(count.allocations(), 0u);
}

}  // namespace
}  // namespace rgc
