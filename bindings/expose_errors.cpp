#include <algorithm>

#include <pybind11/pybind11.h>

#include "expose.hpp"
#include "rgc/error.hpp"

namespace py = pybind11;

namespace rgc::bindings {

std::vector<ExposeEntry>& expose_registry() {
  static std::vector<ExposeEntry> registry;
  return registry;
}

void expose_all_registered(py::module_& m) {
  auto entries = expose_registry();
  std::stable_sort(entries.begin(), entries.end(),
                   [](const ExposeEntry& a, const ExposeEntry& b) { return a.priority < b.priority; });
  for (const auto& e : entries) e.fn(m);
}

void expose_errors(py::module_& m) {
  // rgc.Error is the base of everything rgc raises; ConfigError and InvalidArgument are also
  // ValueErrors so that generic handlers keep working. pybind11 tries translators newest first,
  // so the subclasses (registered after Error) win over the base.
  auto& error = py::register_exception<Error>(m, "Error", PyExc_RuntimeError);
  py::register_exception<UrdfError>(m, "UrdfError", error);
  py::register_exception<RealtimeError>(m, "RealtimeError", error);
  const py::tuple value_bases = py::make_tuple(error, py::handle(PyExc_ValueError));
  py::register_exception<ConfigError>(m, "ConfigError", value_bases);
  py::register_exception<InvalidArgument>(m, "InvalidArgument", value_bases);
}

}  // namespace rgc::bindings
