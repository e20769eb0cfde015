#pragma once
// The Python-side ReferenceTrajectory: the constant curve plus the warm-start state that
// `rgc.ReferenceTrajectory.project(x)` uses. Other binding areas (controller, simulator) take a
// PyReferenceTrajectory to reach the C++ curve (`.trajectory`); they keep their own
// ProjectionState.
#include <memory>
#include <mutex>

#include "rgc/trajectory.hpp"

namespace rgc::bindings {

struct PyReferenceTrajectory {
  ReferenceTrajectory trajectory;
  ProjectionState state;  // warm start of project(x) called from Python
  std::mutex mutex;       // guards `state` when project is called with the GIL released

  explicit PyReferenceTrajectory(ReferenceTrajectory t) : trajectory(std::move(t)) {}
  static std::shared_ptr<PyReferenceTrajectory> make(ReferenceTrajectory t) {
    return std::make_shared<PyReferenceTrajectory>(std::move(t));
  }
};

}  // namespace rgc::bindings
