#pragma once
// Private: our own urdfdom -> KDL chain converter. Debian's kdl_parser depends on ROS 1, so rgc
// carries this small equivalent (the same joint/segment mapping kdl_parser uses).
#include <string>
#include <vector>

#include <kdl/chain.hpp>

namespace rgc::detail {

struct ChainLimits {
  std::vector<std::string> joint_names;  // movable joints, base to tip
  std::vector<double> lower, upper;      // [rad] or [m]; +-inf for continuous joints
  std::vector<double> velocity;          // [rad/s] or [m/s]; +inf when the URDF gives none
};

/// Parse `xml` and build the chain base -> tip. Throws rgc::UrdfError naming `source`.
KDL::Chain urdf_to_chain(const std::string& xml, const std::string& base, const std::string& tip,
                         const std::string& source, ChainLimits& limits);

}  // namespace rgc::detail
