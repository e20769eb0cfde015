#pragma once
// The Python-side RobotModel: the constant model plus one workspace guarded by a mutex, so that
// calls made with the GIL released from several Python threads stay safe. Other binding areas
// (simulated robot, controller) take a PyRobotModel to reach the C++ model.
#include <memory>
#include <mutex>

#include "rgc/kinematics.hpp"

namespace rgc::bindings {

struct PyRobotModel {
  RobotModel model;
  std::unique_ptr<KinematicsWorkspace> ws;
  std::mutex mutex;

  explicit PyRobotModel(RobotModel m) : model(std::move(m)), ws(std::make_unique<KinematicsWorkspace>(model)) {}
  static std::shared_ptr<PyRobotModel> make(RobotModel m) { return std::make_shared<PyRobotModel>(std::move(m)); }
};

}  // namespace rgc::bindings
