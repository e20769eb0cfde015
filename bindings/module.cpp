// rgc._core: the one compiled module. Each area registers itself from its own expose_<area>.cpp
// (the pattern of pinocchio's bindings/python/*/expose-*.cpp).
#include <pybind11/pybind11.h>

#include "expose.hpp"

PYBIND11_MODULE(_core, m) {
  m.doc() = "rgc's C++ core: kinematics, controller, simulation and real-time loop";
  rgc::bindings::expose_errors(m);
  rgc::bindings::expose_kinematics(m);
  rgc::bindings::expose_all_registered(m);
}
