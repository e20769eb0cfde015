#pragma once
/// \file robot_interface.hpp
/// The robot as the control loop sees it: one state in, one command out, and a stop.
///
/// Shared by the simulated arm (`rgc::sim::SimulatedUR5`) and any hardware backend (the ur_rtde
/// backend is a Python subclass of `rgc.RobotInterface` with the same method names). State and
/// command are plain fixed-capacity values: copying them never allocates, so they can cross the
/// real-time tick and the lock-free queues.
#include <cmath>
#include <cstdint>

#include "rgc/types.hpp"

namespace rgc {

/// Largest number of joints a `RobotState` / `RobotCommand` can carry (UR arms have 6).
constexpr int kMaxJoints = 8;

/// A joint-space vector with fixed capacity `kMaxJoints` and a run-time size n: resizing within the
/// capacity never allocates.
using JointVec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxJoints, 1>;

/// One sample of the robot, as `RobotInterface::read_state` reports it. Frames: everything
/// Cartesian is expressed in the robot's `base` frame at the `tool0` origin (what UR's
/// getActualTCPPose / getActualTCPSpeed / getActualTCPForce report with a zero TCP offset).
struct RobotState {
  double t = 0.0;             ///< [s] time stamp of the sample (robot clock, monotonic)
  std::uint64_t sequence = 0; ///< incremented by the backend for every fresh sample; equal
                              ///< sequence numbers on two reads mean the sensor data is stale
  JointVec q;                 ///< [rad] joint positions (size n)
  JointVec qd;                ///< [rad/s] joint velocities (size n)
  Mat4 T_base_tool0 = Mat4::Identity();  ///< pose of tool0 in base (position [m], rotation)
  Vec6 tcp_twist = Vec6::Zero();         ///< [m/s; rad/s] tool0 linear and angular velocity in base
  Vec6 wrench_base = Vec6::Zero();       ///< [N; N m] F/T reading at tool0, in base: force, torque
  bool protective_stop = false;          ///< the robot's own protective stop is active
  bool emergency_stop = false;           ///< the emergency stop is pressed / active

  RobotState() = default;
  /// A state for an n-joint arm, zero joints and identity pose. \pre 0 <= n <= kMaxJoints.
  explicit RobotState(int n) : q(JointVec::Zero(n)), qd(JointVec::Zero(n)) {}

  int n_joints() const noexcept { return static_cast<int>(q.size()); }
  /// [m] tool0 position in base.
  Vec3 tcp_position() const noexcept { return T_base_tool0.block<3, 1>(0, 3); }
  /// Rotation of tool0 in base (R_base_tool0).
  Mat3 tcp_rotation() const noexcept { return T_base_tool0.block<3, 3>(0, 0); }
  /// [m/s] tool0 linear velocity in base.
  Vec3 tcp_velocity() const noexcept { return tcp_twist.head<3>(); }
  /// [N] force part of the wrench, in base.
  Vec3 force() const noexcept { return wrench_base.head<3>(); }
  /// [N m] torque part of the wrench, in base.
  Vec3 torque() const noexcept { return wrench_base.tail<3>(); }
};

/// What kind of motion a `RobotCommand` asks for (the UR script / ur_rtde names).
enum class CommandKind : std::uint8_t {
  Stop = 0,    ///< decelerate to rest (stopL/stopJ) at `acceleration`
  SpeedL = 1,  ///< track a tool0 twist in base (speedL)
  SpeedJ = 2,  ///< track joint velocities (speedJ)
};

/// One command for the robot. Fixed capacity; copying never allocates.
struct RobotCommand {
  CommandKind kind = CommandKind::Stop;
  Vec6 twist_base = Vec6::Zero();  ///< SpeedL: [m/s; rad/s] tool0 twist in base
  JointVec qd;                     ///< SpeedJ: [rad/s] joint velocities (size n)
  /// SpeedL: [m/s^2] tool acceleration (also used as [rad/s^2] for the angular part);
  /// SpeedJ and Stop: [rad/s^2] joint acceleration. <= 0 means "the backend's default".
  double acceleration = 0.0;

  /// speedL(twist, acceleration).
  static RobotCommand speed_l(const Vec6& twist_base, double acceleration = 0.0) noexcept {
    RobotCommand c;
    c.kind = CommandKind::SpeedL;
    c.twist_base = twist_base;
    c.acceleration = acceleration;
    return c;
  }
  /// speedJ(qd, acceleration). \pre qd.size() <= kMaxJoints.
  template <typename Derived>
  static RobotCommand speed_j(const Eigen::MatrixBase<Derived>& qd, double acceleration = 0.0) noexcept {
    RobotCommand c;
    c.kind = CommandKind::SpeedJ;
    c.qd = qd;
    c.acceleration = acceleration;
    return c;
  }
  /// Stop at `acceleration` (<= 0: the backend's default).
  static RobotCommand stop(double acceleration = 0.0) noexcept {
    RobotCommand c;
    c.kind = CommandKind::Stop;
    c.acceleration = acceleration;
    return c;
  }
  /// True if every number the command would send is finite.
  bool finite() const noexcept {
    return std::isfinite(acceleration) && twist_base.allFinite() && qd.allFinite();
  }
};

/// The robot behind the control loop. `read_state` and `write_command` may throw in a hardware
/// backend (lost connection, robot fault); the loop then calls `stop()` first and reports the
/// exception afterwards. `stop()` must never throw: it is the last thing called on a failure.
class RobotInterface {
 public:
  virtual ~RobotInterface() = default;
  /// Number of joints n of the arm.
  virtual int n_joints() const = 0;
  /// Fill `state` with the latest sample (sizes n). Must not allocate in a real-time backend.
  virtual void read_state(RobotState& state) = 0;
  /// Send one command; the backend keeps executing it until the next one.
  virtual void write_command(const RobotCommand& command) = 0;
  /// Bring the robot to rest now (controlled stop, e.g. stopL). Never throws.
  virtual void stop() noexcept = 0;
};

}  // namespace rgc
