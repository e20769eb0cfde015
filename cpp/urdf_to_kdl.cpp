#include "urdf_to_kdl.hpp"

#include <algorithm>
#include <limits>

#include <console_bridge/console.h>
#include <urdf_parser/urdf_parser.h>

#include "rgc/error.hpp"

namespace rgc::detail {
namespace {

KDL::Vector to_kdl(const urdf::Vector3& v) { return KDL::Vector(v.x, v.y, v.z); }

KDL::Frame to_kdl(const urdf::Pose& p) {
  return KDL::Frame(KDL::Rotation::Quaternion(p.rotation.x, p.rotation.y, p.rotation.z, p.rotation.w),
                    to_kdl(p.position));
}

// The joint is placed at the child frame's origin (parent_to_joint_origin_transform) and its axis
// is given in the child frame; KDL wants both in the parent frame (as kdl_parser does).
KDL::Joint to_kdl(const urdf::Joint& j, const std::string& source) {
  const KDL::Frame F = to_kdl(j.parent_to_joint_origin_transform);
  switch (j.type) {
    case urdf::Joint::FIXED:
      return KDL::Joint(j.name, KDL::Joint::Fixed);
    case urdf::Joint::REVOLUTE:
    case urdf::Joint::CONTINUOUS:
      return KDL::Joint(j.name, F.p, F.M * to_kdl(j.axis), KDL::Joint::RotAxis);
    case urdf::Joint::PRISMATIC:
      return KDL::Joint(j.name, F.p, F.M * to_kdl(j.axis), KDL::Joint::TransAxis);
    default:
      throw UrdfError(source + ": joint '" + j.name +
                      "' is floating, planar or of unknown type; only revolute, continuous, "
                      "prismatic and fixed joints can form a serial chain");
  }
}

}  // namespace

KDL::Chain urdf_to_chain(const std::string& xml, const std::string& base, const std::string& tip,
                         const std::string& source, ChainLimits& limits) {
  // urdfdom reports parse errors through console_bridge on stderr; we raise our own instead.
  console_bridge::setLogLevel(console_bridge::CONSOLE_BRIDGE_LOG_NONE);
  urdf::ModelInterfaceSharedPtr model = urdf::parseURDF(xml);
  if (!model) throw UrdfError(source + ": not a valid URDF document (urdfdom could not parse it)");

  if (!model->getLink(base)) {
    throw UrdfError(source + ": base link '" + base + "' not found in robot '" + model->getName() + "'");
  }
  urdf::LinkConstSharedPtr link = model->getLink(tip);
  if (!link) throw UrdfError(source + ": tip link '" + tip + "' not found in robot '" + model->getName() + "'");

  // Walk from the tip up to the base, collecting joints.
  std::vector<urdf::JointConstSharedPtr> joints;
  while (link && link->name != base) {
    if (!link->parent_joint) {
      throw UrdfError(source + ": tip link '" + tip + "' is not below base link '" + base + "'");
    }
    joints.push_back(link->parent_joint);
    link = link->getParent();
  }
  if (!link) throw UrdfError(source + ": tip link '" + tip + "' is not below base link '" + base + "'");
  std::reverse(joints.begin(), joints.end());

  KDL::Chain chain;
  limits = ChainLimits{};
  constexpr double kInf = std::numeric_limits<double>::infinity();
  for (const auto& j : joints) {
    const KDL::Joint kj = to_kdl(*j, source);
    chain.addSegment(KDL::Segment(j->child_link_name, kj, to_kdl(j->parent_to_joint_origin_transform)));
    if (j->type == urdf::Joint::FIXED) continue;
    limits.joint_names.push_back(j->name);
    double lo = -kInf, hi = kInf, vel = kInf;
    if (j->limits) {
      if (j->type != urdf::Joint::CONTINUOUS) {
        lo = j->limits->lower;
        hi = j->limits->upper;
        if (!(lo < hi)) {
          throw UrdfError(source + ": joint '" + j->name + "' has lower limit " + std::to_string(lo) +
                          " not below upper limit " + std::to_string(hi));
        }
      }
      if (j->limits->velocity > 0.0) vel = j->limits->velocity;
    } else if (j->type != urdf::Joint::CONTINUOUS) {
      throw UrdfError(source + ": joint '" + j->name + "' has no <limit> element");
    }
    limits.lower.push_back(lo);
    limits.upper.push_back(hi);
    limits.velocity.push_back(vel);
  }
  if (chain.getNrOfJoints() == 0) {
    throw UrdfError(source + ": the chain '" + base + "' -> '" + tip + "' has no movable joints");
  }
  return chain;
}

}  // namespace rgc::detail
