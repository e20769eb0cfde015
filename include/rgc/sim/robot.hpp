#pragma once
/// \file sim/robot.hpp
/// `rgc::sim::SimulatedUR5`: a UR arm as the control loop sees it (docs/sim_robot.md).
///
/// A joint velocity servo with a first-order lag, joint acceleration, velocity and position limits,
/// the TCP pose and twist from the KDL chain (`rgc::KinematicsWorkspace`), speedL / speedJ / stop
/// commands, and a wrist F/T reading equal to the externally applied wrench plus a bias and seeded
/// Gaussian noise. `step(dt)` is noexcept, allocation-free and deterministic for a seed.
#include <cstdint>
#include <memory>

#include "rgc/kinematics.hpp"
#include "rgc/robot_interface.hpp"
#include "rgc/types.hpp"

namespace rgc {

/// [rad/s] angular velocity (base frame) that turns rotation `R` back towards `R_ref` at rate
/// `gain` [1/s]: w = gain * log(R_ref R^T)^vee (axis-angle of the error, as `pose_error`). For small
/// errors each component decays as exp(-gain t). Used to hold the tool orientation while the
/// controller commands only the translation.
Vec3 orientation_hold_rate(const Mat3& R_ref, const Mat3& R, double gain) noexcept;

namespace sim {

/// Parameters of the simulated arm; every default with its reason in docs/sim_robot.md.
struct SimulatedUR5Params {
  double servo_time_constant = 0.02;       ///< [s] first-order lag of the joint velocity servo
  double joint_acceleration_limit = 10.0;  ///< [rad/s^2] per joint (uniform scaling keeps direction)
  double orientation_hold_gain = 1.0;      ///< [1/s] speedL adds orientation_hold_rate(R_ref, R, k); 0 = off
  Vec6 wrench_bias = Vec6::Zero();         ///< [N, N m] constant F/T offset (base frame)
  Vec6 wrench_noise_std = (Vec6() << 1.0, 1.0, 1.0, 0.02, 0.02, 0.02).finished();  ///< [N, N m]
  std::uint64_t seed = 0;                  ///< seed of the F/T noise
  /// [s] when > 0, write_command() and stop() advance the simulation by this much after taking the
  /// command, so a RealtimeLoop can drive the arm without a separate physics step (one period of
  /// command-to-motion delay, as on the real robot). 0: the caller calls step(dt).
  double step_on_write_dt = 0.0;

  /// \throws ConfigError naming the field.
  void validate() const;
};

/// A simulated UR arm (any `RobotModel`; UR5 / UR5e from the packaged URDFs). Not thread-safe.
class SimulatedUR5 final : public RobotInterface {
 public:
  /// \param q0 [rad] start joint positions (size n, finite, inside the joint limits).
  /// \throws ConfigError (params), InvalidArgument (q0).
  SimulatedUR5(const RobotModel& model, const SimulatedUR5Params& params, const Eigen::Ref<const VecX>& q0);
  ~SimulatedUR5() override;
  SimulatedUR5(const SimulatedUR5&) = delete;
  SimulatedUR5& operator=(const SimulatedUR5&) = delete;

  // RobotInterface (none of these throws or allocates)
  int n_joints() const noexcept override { return n_; }
  /// The latest sample; with the sensor frozen (`set_sensor_frozen`) the sample of the freeze.
  void read_state(RobotState& state) noexcept override;
  /// Take a command. A non-finite command, or SpeedJ of the wrong size, is rejected (counted in
  /// `rejected_commands()`) and replaced by Stop, as the real controller refuses it.
  void write_command(const RobotCommand& command) noexcept override;
  /// Same as write_command(RobotCommand::stop()).
  void stop() noexcept override;

  /// Advance the arm by dt [s] under the current command. dt <= 0 or non-finite: no-op.
  void step(double dt) noexcept;
  /// [N, N m] wrench applied to the TCP from outside (the learner's hand), base frame; it appears in
  /// the F/T reading (plus bias and noise) at once. Non-finite values pass through (fault injection).
  void set_external_wrench(const Vec6& wrench_base) noexcept { external_ = wrench_base; }
  /// Freeze the sensor: read_state returns the sample at the freeze (same sequence number).
  void set_sensor_frozen(bool frozen) noexcept;
  /// Latch the robot's own protective stop (fault injection): it brakes to rest, ignores commands
  /// and reports protective_stop = true until `clear_protective_stop()`.
  void trigger_protective_stop() noexcept { protective_stop_ = true; }
  void clear_protective_stop() noexcept { protective_stop_ = false; }
  /// Orientation held by speedL (default: the orientation at construction / reset).
  void set_orientation_reference(const Mat3& R_base_tool0_ref) noexcept { R_ref_ = R_base_tool0_ref; }
  /// Back to rest at q0 (time 0, sequence kept increasing, command Stop, noise stream kept).
  /// \throws InvalidArgument (q0).
  void reset(const Eigen::Ref<const VecX>& q0);

  double t() const noexcept { return t_; }                                  ///< [s] simulated time
  const VecX& q() const noexcept { return q_; }                            ///< [rad]
  const VecX& qd() const noexcept { return qd_; }                          ///< [rad/s]
  const Mat4& T_base_tool0() const noexcept { return T_; }
  Vec3 tcp_position() const noexcept { return T_.block<3, 1>(0, 3); }      ///< [m] in base
  const Vec6& tcp_twist() const noexcept { return twist_; }                ///< [m/s, rad/s] in base
  const Vec6& external_wrench() const noexcept { return external_; }       ///< [N, N m]
  Vec6 measured_wrench() const noexcept { return external_ + params_.wrench_bias + noise_; }
  const RobotCommand& command() const noexcept { return command_; }
  const Mat3& orientation_reference() const noexcept { return R_ref_; }
  std::uint64_t sequence() const noexcept { return sequence_; }
  std::uint64_t rejected_commands() const noexcept { return rejected_; }
  bool protective_stop() const noexcept { return protective_stop_; }
  /// Bit i set if joint i sat on a position limit in the last step.
  std::uint32_t position_limited_joints() const noexcept { return at_limit_; }
  /// Scale factor (0, 1] the velocity IK applied to stay within the joint velocity limits.
  double ik_scale() const noexcept { return ik_scale_; }
  const SimulatedUR5Params& params() const noexcept { return params_; }
  const RobotModel& model() const noexcept { return model_; }

 private:
  void update_kinematics() noexcept;
  double gaussian() noexcept;
  void check_q0(const Eigen::Ref<const VecX>& q0) const;

  RobotModel model_;
  SimulatedUR5Params params_;
  std::unique_ptr<KinematicsWorkspace> ws_;
  int n_;
  VecX q_, qd_, qd_target_, dqd_;
  Jacobian6X J_;
  Mat4 T_ = Mat4::Identity();
  Mat3 R_ref_ = Mat3::Identity();
  Vec6 twist_ = Vec6::Zero();
  Vec6 twist_ramped_ = Vec6::Zero();  // speedL twist after the command's acceleration ramp
  Vec6 external_ = Vec6::Zero();
  Vec6 noise_ = Vec6::Zero();
  RobotCommand command_;
  RobotState frozen_sample_;
  bool frozen_ = false;
  bool protective_stop_ = false;
  double t_ = 0.0;
  std::uint64_t sequence_ = 0;
  std::uint64_t rejected_ = 0;
  std::uint32_t at_limit_ = 0;
  double ik_scale_ = 1.0;
  // Normal deviates: a splitmix64 stream + Box-Muller, so the noise is the same on every
  // platform and standard library for a given seed.
  std::uint64_t rng_state_;
  double spare_normal_ = 0.0;
  bool has_spare_ = false;
};

}  // namespace sim
}  // namespace rgc
