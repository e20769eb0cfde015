#pragma once
// Checked conversions from NumPy arrays to rgc's fixed-size types, for the robot, safety, sim and
// rt bindings: wrong sizes and (where asked) non-finite values raise rgc.InvalidArgument naming
// the argument.
#include <cmath>
#include <string>

#include <Eigen/Core>

#include "rgc/error.hpp"
#include "rgc/robot_interface.hpp"
#include "rgc/types.hpp"

namespace rgc::bindings {

template <int N>
Eigen::Matrix<double, N, 1> to_fixed(const Eigen::Ref<const VecX>& v, const char* what, bool require_finite) {
  if (v.size() != N) {
    throw InvalidArgument(std::string(what) + " must have " + std::to_string(N) + " entries, got " +
                          std::to_string(v.size()));
  }
  if (require_finite) {
    for (int i = 0; i < N; ++i) {
      if (!std::isfinite(v[i])) {
        throw InvalidArgument(std::string(what) + "[" + std::to_string(i) + "] is not finite (" + std::to_string(v[i]) + ")");
      }
    }
  }
  return v;
}

inline Vec3 to_vec3(const Eigen::Ref<const VecX>& v, const char* what, bool require_finite = true) {
  return to_fixed<3>(v, what, require_finite);
}
inline Vec6 to_vec6(const Eigen::Ref<const VecX>& v, const char* what, bool require_finite = true) {
  return to_fixed<6>(v, what, require_finite);
}

inline JointVec to_joint_vec(const Eigen::Ref<const VecX>& v, const char* what) {
  if (v.size() > kMaxJoints) {
    throw InvalidArgument(std::string(what) + " has " + std::to_string(v.size()) + " entries; at most " +
                          std::to_string(kMaxJoints) + " joints are supported");
  }
  return v;
}

inline Mat4 to_mat4(const Eigen::Ref<const Eigen::MatrixXd>& T, const char* what) {
  if (T.rows() != 4 || T.cols() != 4) {
    throw InvalidArgument(std::string(what) + " must be 4x4, got " + std::to_string(T.rows()) + "x" +
                          std::to_string(T.cols()));
  }
  return T;
}

}  // namespace rgc::bindings
