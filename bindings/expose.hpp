#pragma once
// Registration of the binding areas. expose_errors and expose_kinematics run first (others build
// on them); every other area registers itself with RGC_EXPOSE(area) in its own expose_<area>.cpp,
// so adding an area touches no shared file. Areas run in the order of their `priority`.
#include <functional>
#include <vector>

#include <pybind11/pybind11.h>

namespace rgc::bindings {

void expose_errors(pybind11::module_& m);
void expose_kinematics(pybind11::module_& m);

struct ExposeEntry {
  int priority;
  const char* name;
  void (*fn)(pybind11::module_&);
};
std::vector<ExposeEntry>& expose_registry();
void expose_all_registered(pybind11::module_& m);

struct ExposeRegistrar {
  ExposeRegistrar(int priority, const char* name, void (*fn)(pybind11::module_&)) {
    expose_registry().push_back({priority, name, fn});
  }
};

}  // namespace rgc::bindings

/// In an expose_<area>.cpp: `RGC_EXPOSE(area, priority) { ...bind into m... }`. Lower priority runs
/// first: 10 trajectory/estimator, 20 controller, 30 safety/sim, 40 rt, 50 anything else.
#define RGC_EXPOSE(area, priority)                                                     \
  static void rgc_expose_##area(pybind11::module_& m);                                 \
  static const ::rgc::bindings::ExposeRegistrar rgc_expose_registrar_##area(           \
      priority, #area, &rgc_expose_##area);                                            \
  static void rgc_expose_##area(pybind11::module_& m)
