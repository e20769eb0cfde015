#include <algorithm>
#include <chrono>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "expose.hpp"
#include "py_robot_model.hpp"
#include "rgc/error.hpp"

namespace py = pybind11;

namespace rgc::bindings {
namespace {

std::string packaged_urdf(const char* name) {
  // rgc._resources knows where the URDFs sit: inside the installed package, or in a build tree.
  return py::module_::import("rgc._resources").attr("urdf_path")(name).cast<std::string>();
}

void check_twist(const Vec6& twist) {
  for (int i = 0; i < 6; ++i) {
    if (!std::isfinite(twist[i])) {
      throw InvalidArgument("twist[" + std::to_string(i) + "] is not finite (" + std::to_string(twist[i]) + ")");
    }
  }
}

Vec6 to_twist(const Eigen::Ref<const VecX>& t) {
  if (t.size() != 6) {
    throw InvalidArgument("twist must have 6 entries [vx, vy, vz, wx, wy, wz], got " + std::to_string(t.size()));
  }
  Vec6 out = t;
  check_twist(out);
  return out;
}

Mat4 to_pose(const Eigen::Ref<const Eigen::MatrixXd>& T) {
  if (T.rows() != 4 || T.cols() != 4) {
    throw InvalidArgument("T_base_tool0 must be 4x4, got " + std::to_string(T.rows()) + "x" + std::to_string(T.cols()));
  }
  if (!T.allFinite()) throw InvalidArgument("T_base_tool0 has a non-finite entry");
  return T;
}

// Median nanoseconds per call of `fn` over `n` random joint vectors, timed in C++.
template <typename Fn>
double median_ns(const std::vector<VecX>& qs, Fn&& fn) {
  std::vector<double> t(qs.size());
  for (size_t i = 0; i < qs.size(); ++i) {
    const auto a = std::chrono::steady_clock::now();
    fn(qs[i]);
    const auto b = std::chrono::steady_clock::now();
    t[i] = std::chrono::duration<double, std::nano>(b - a).count();
  }
  std::nth_element(t.begin(), t.begin() + static_cast<long>(t.size() / 2), t.end());
  return t[t.size() / 2];
}

}  // namespace

void expose_kinematics(py::module_& m) {
  py::class_<DlsSettings>(m, "DlsSettings", "Damped-least-squares settings of ik_velocity (docs/kinematics.md)")
      .def(py::init<>())
      .def_readwrite("lambda_max", &DlsSettings::lambda_max, "[m] damping at sigma_min = 0")
      .def_readwrite("singular_region", &DlsSettings::singular_region, "[m] sigma_min below which damping starts");

  py::class_<PyRobotModel, std::shared_ptr<PyRobotModel>>(
      m, "RobotModel",
      "A serial arm from URDF (urdfdom -> KDL chain base -> tool0): FK, Jacobian, velocity and position IK.")
      .def_static("ur5", [] { return PyRobotModel::make(RobotModel::from_urdf_file(packaged_urdf("ur5.urdf"))); },
                  "The UR5 (CB3) from rgc's packaged URDF (Universal Robots' DH parameters).")
      .def_static("ur5e", [] { return PyRobotModel::make(RobotModel::from_urdf_file(packaged_urdf("ur5e.urdf"))); },
                  "The UR5e from rgc's packaged URDF (Universal Robots' DH parameters).")
      .def_static(
          "from_urdf",
          [](const py::object& path, const std::string& base, const std::string& tip) {
            const std::string p = py::str(py::module_::import("os").attr("fspath")(path));
            return PyRobotModel::make(RobotModel::from_urdf_file(p, base, tip));
          },
          py::arg("path"), py::arg("base") = "base", py::arg("tip") = "tool0",
          "Load a URDF file and take the chain from link `base` to link `tip`. Raises rgc.UrdfError.")
      .def_static(
          "from_urdf_string",
          [](const std::string& xml, const std::string& base, const std::string& tip) {
            return PyRobotModel::make(RobotModel::from_urdf_string(xml, base, tip));
          },
          py::arg("xml"), py::arg("base") = "base", py::arg("tip") = "tool0")
      .def_property_readonly("n_joints", [](const PyRobotModel& r) { return r.model.n_joints(); })
      .def_property_readonly(
          "joint_limits",
          [](const PyRobotModel& r) {
            Eigen::MatrixXd lim(r.model.n_joints(), 2);
            lim.col(0) = r.model.q_min();
            lim.col(1) = r.model.q_max();
            return lim;
          },
          "(n, 2) array of [lower, upper] joint limits [rad]")
      .def_property_readonly("velocity_limits", [](const PyRobotModel& r) { return VecX(r.model.velocity_limits()); },
                             "(n,) joint velocity limits [rad/s]")
      .def_property_readonly("joint_names", [](const PyRobotModel& r) { return r.model.joint_names(); })
      .def_property_readonly("base_link", [](const PyRobotModel& r) { return r.model.base_link(); })
      .def_property_readonly("tip_link", [](const PyRobotModel& r) { return r.model.tip_link(); })
      .def_property_readonly("source", [](const PyRobotModel& r) { return r.model.source(); },
                             "the URDF file the model was read from")
      .def(
          "fk",
          [](PyRobotModel& r, const Eigen::Ref<const VecX>& q) {
            r.model.check_q(q);
            Mat4 T;
            {
              py::gil_scoped_release release;
              std::lock_guard<std::mutex> lock(r.mutex);
              r.ws->fk_into(q, T);
            }
            return T;
          },
          py::arg("q"), "T_base_tool0 (4x4) for joint angles q [rad]")
      .def(
          "jacobian",
          [](PyRobotModel& r, const Eigen::Ref<const VecX>& q) {
            r.model.check_q(q);
            Jacobian6X J(6, r.model.n_joints());
            {
              py::gil_scoped_release release;
              std::lock_guard<std::mutex> lock(r.mutex);
              r.ws->jacobian_into(q, J);
            }
            return J;
          },
          py::arg("q"), "6 x n geometric Jacobian: rows vx, vy, vz, wx, wy, wz of tool0, in base")
      .def(
          "ik_velocity",
          [](PyRobotModel& r, const Eigen::Ref<const VecX>& q, const Eigen::Ref<const VecX>& twist) {
            r.model.check_q(q);
            const Vec6 tw = to_twist(twist);
            VecX qdot(r.model.n_joints());
            {
              py::gil_scoped_release release;
              std::lock_guard<std::mutex> lock(r.mutex);
              r.ws->ik_velocity_into(q, tw, qdot);
            }
            return qdot;
          },
          py::arg("q"), py::arg("twist"),
          "Joint velocities [rad/s] for a tool0 twist [vx, vy, vz, wx, wy, wz] in base: damped least squares, "
          "then scaled uniformly to the velocity limits")
      .def(
          "ik_position",
          [](PyRobotModel& r, const Eigen::Ref<const Eigen::MatrixXd>& T, const Eigen::Ref<const VecX>& q_seed,
             int max_iterations) {
            const Mat4 goal = to_pose(T);
            r.model.check_q(q_seed, "q_seed");
            VecX q(r.model.n_joints());
            bool ok = false;
            {
              py::gil_scoped_release release;
              std::lock_guard<std::mutex> lock(r.mutex);
              ok = r.ws->ik_position_into(goal, q_seed, q, max_iterations);
            }
            return py::make_tuple(q, ok);
          },
          py::arg("T_base_tool0"), py::arg("q_seed"), py::arg("max_iterations") = 200,
          "(q, converged): joint angles reaching T_base_tool0 by damped Newton iterations from q_seed")
      .def("__repr__", [](const PyRobotModel& r) {
        return "<rgc.RobotModel " + r.model.base_link() + " -> " + r.model.tip_link() + ", " +
               std::to_string(r.model.n_joints()) + " joints, from " + r.model.source() + ">";
      });

  m.def(
      "_bench_kinematics",
      [](PyRobotModel& r, int n, unsigned seed) {
        std::mt19937_64 rng(seed);
        std::uniform_real_distribution<double> u(-M_PI, M_PI);
        std::vector<VecX> qs(static_cast<size_t>(n), VecX(r.model.n_joints()));
        for (auto& q : qs) for (Eigen::Index i = 0; i < q.size(); ++i) q[i] = u(rng);
        double fk = 0.0, jac = 0.0, ik = 0.0;
        {
          py::gil_scoped_release release;
          std::lock_guard<std::mutex> lock(r.mutex);
          Mat4 T;
          Jacobian6X J(6, r.model.n_joints());
          VecX qdot(r.model.n_joints());
          Vec6 tw;
          tw << 0.05, -0.02, 0.03, 0.0, 0.0, 0.1;
          fk = median_ns(qs, [&](const VecX& q) { r.ws->fk_into(q, T); });
          jac = median_ns(qs, [&](const VecX& q) { r.ws->jacobian_into(q, J); });
          ik = median_ns(qs, [&](const VecX& q) { r.ws->ik_velocity_into(q, tw, qdot); });
        }
        py::dict out;
        out["fk"] = fk;
        out["jacobian"] = jac;
        out["ik_velocity"] = ik;
        return out;
      },
      py::arg("model"), py::arg("n") = 100000, py::arg("seed") = 0,
      "Median C++ time per call [ns] of fk, jacobian and ik_velocity over n random q (for rgc.bench).");
}

}  // namespace rgc::bindings
