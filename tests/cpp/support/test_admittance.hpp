// The robot side of the learner tests: the paper's admittance, M xdd + B xd = F_h + F_ext
// (Eq. 2 with U_p = F_ext), integrated by semi-implicit Euler.
#pragma once

#include "rgc/types.hpp"

namespace rgc::test {

constexpr double kM = 2.0;   // [kg] admittance mass, Eq. (51)
constexpr double kB = 17.7;  // [N s/m] admittance damping, Eq. (54)

struct Admittance {
  Vec3 x, v = Vec3::Zero(), F = Vec3::Zero();
  void step(const Vec3& force, double dt) {
    v += dt * (force - kB * v) / kM;
    x += dt * v;
  }
};

}  // namespace rgc::test
