#pragma once
/// \file types.hpp
/// Common fixed-size types. Task space is the TCP position in the robot's `base` frame, m = 3.
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace rgc {

constexpr int kTaskDim = 3;  ///< m: translational task-space axes (x, y, z of `base`).

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Mat4 = Eigen::Matrix4d;
using VecX = Eigen::VectorXd;
using Jacobian6X = Eigen::Matrix<double, 6, Eigen::Dynamic>;

/// True if every coefficient is finite (no NaN, no Inf).
template <typename Derived>
inline bool all_finite(const Eigen::MatrixBase<Derived>& m) noexcept {
  return m.allFinite();
}

}  // namespace rgc
