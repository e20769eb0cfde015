// rgc.RobotState, rgc.RobotCommand, rgc.CommandKind and the abstract rgc.RobotInterface, which a
// Python hardware backend subclasses (read_state() -> RobotState, write_command(cmd), stop()).
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "expose.hpp"
#include "py_arrays.hpp"
#include "rgc/error.hpp"
#include "rgc/robot_interface.hpp"

namespace py = pybind11;

namespace rgc::bindings {
namespace {

// Lets a Python class implement RobotInterface for C++ callers (e.g. a RealtimeLoop). The Python
// methods take and return values: read_state() returns a RobotState.
class PyRobotInterface : public RobotInterface {
 public:
  int n_joints() const override { PYBIND11_OVERRIDE_PURE(int, RobotInterface, n_joints); }
  void read_state(RobotState& state) override {
    py::gil_scoped_acquire gil;
    py::function f = py::get_override(static_cast<const RobotInterface*>(this), "read_state");
    if (!f) throw RealtimeError("RobotInterface subclass does not implement read_state()");
    state = f().cast<RobotState>();
  }
  void write_command(const RobotCommand& command) override {
    py::gil_scoped_acquire gil;
    py::function f = py::get_override(static_cast<const RobotInterface*>(this), "write_command");
    if (!f) throw RealtimeError("RobotInterface subclass does not implement write_command()");
    f(command);
  }
  void stop() noexcept override {
    try {
      py::gil_scoped_acquire gil;
      py::function f = py::get_override(static_cast<const RobotInterface*>(this), "stop");
      if (f) f();
    } catch (py::error_already_set& e) {
      e.discard_as_unraisable("rgc.RobotInterface.stop");  // stop() must not throw: report and go on
    } catch (...) {
    }
  }
};

}  // namespace
}  // namespace rgc::bindings

RGC_EXPOSE(robot_interface, 30) {
  using namespace rgc;
  using namespace rgc::bindings;

  m.attr("MAX_JOINTS") = kMaxJoints;

  py::enum_<CommandKind>(m, "CommandKind", "What a RobotCommand asks for (UR script names)")
      .value("Stop", CommandKind::Stop, "decelerate to rest (stopL / stopJ)")
      .value("SpeedL", CommandKind::SpeedL, "track a tool0 twist in base (speedL)")
      .value("SpeedJ", CommandKind::SpeedJ, "track joint velocities (speedJ)");

  py::class_<RobotState>(m, "RobotState",
                         "One robot sample: t [s], sequence, q [rad], qd [rad/s], T_base_tool0, tcp_twist "
                         "[m/s, rad/s], wrench_base [N, N m] (all in base at tool0), stop flags.")
      .def(py::init([](int n) {
             if (n < 0 || n > kMaxJoints) throw InvalidArgument("n must be in [0, " + std::to_string(kMaxJoints) + "]");
             return RobotState(n);
           }),
           py::arg("n") = 6, "A state of an n-joint arm: zeros and identity pose")
      .def_readwrite("t", &RobotState::t, "[s] time stamp of the sample")
      .def_readwrite("sequence", &RobotState::sequence, "increments with every fresh sample")
      .def_property(
          "q", [](const RobotState& s) { return VecX(s.q); },
          [](RobotState& s, const Eigen::Ref<const VecX>& v) { s.q = to_joint_vec(v, "q"); }, "[rad] joint positions")
      .def_property(
          "qd", [](const RobotState& s) { return VecX(s.qd); },
          [](RobotState& s, const Eigen::Ref<const VecX>& v) { s.qd = to_joint_vec(v, "qd"); },
          "[rad/s] joint velocities")
      .def_property(
          "T_base_tool0", [](const RobotState& s) { return s.T_base_tool0; },
          [](RobotState& s, const Eigen::Ref<const Eigen::MatrixXd>& T) { s.T_base_tool0 = to_mat4(T, "T_base_tool0"); },
          "4x4 pose of tool0 in base [m]")
      .def_property(
          "tcp_twist", [](const RobotState& s) { return s.tcp_twist; },
          [](RobotState& s, const Eigen::Ref<const VecX>& v) { s.tcp_twist = to_vec6(v, "tcp_twist", false); },
          "[m/s, rad/s] tool0 twist in base")
      .def_property(
          "wrench_base", [](const RobotState& s) { return s.wrench_base; },
          [](RobotState& s, const Eigen::Ref<const VecX>& v) { s.wrench_base = to_vec6(v, "wrench_base", false); },
          "[N, N m] F/T reading at tool0 in base (non-finite values allowed: fault injection)")
      .def_readwrite("protective_stop", &RobotState::protective_stop)
      .def_readwrite("emergency_stop", &RobotState::emergency_stop)
      .def_property_readonly("n_joints", &RobotState::n_joints)
      .def_property_readonly("tcp_position", &RobotState::tcp_position, "[m] tool0 position in base")
      .def_property_readonly("tcp_rotation", &RobotState::tcp_rotation, "R_base_tool0")
      .def_property_readonly("tcp_velocity", &RobotState::tcp_velocity, "[m/s] tool0 linear velocity in base")
      .def_property_readonly("force", &RobotState::force, "[N] force in base")
      .def_property_readonly("torque", &RobotState::torque, "[N m] torque in base")
      .def("copy", [](const RobotState& s) { return RobotState(s); })
      .def("__repr__", [](const RobotState& s) {
        const Vec3 x = s.tcp_position();
        return "<rgc.RobotState t=" + std::to_string(s.t) + " seq=" + std::to_string(s.sequence) + " x=[" +
               std::to_string(x[0]) + ", " + std::to_string(x[1]) + ", " + std::to_string(x[2]) + "]>";
      });

  py::class_<RobotCommand>(m, "RobotCommand", "One command: Stop, SpeedL (tool0 twist in base) or SpeedJ")
      .def(py::init<>())
      .def_readwrite("kind", &RobotCommand::kind)
      .def_property(
          "twist_base", [](const RobotCommand& c) { return c.twist_base; },
          [](RobotCommand& c, const Eigen::Ref<const VecX>& v) { c.twist_base = to_vec6(v, "twist_base", false); },
          "SpeedL: [m/s, rad/s] tool0 twist in base")
      .def_property(
          "qd", [](const RobotCommand& c) { return VecX(c.qd); },
          [](RobotCommand& c, const Eigen::Ref<const VecX>& v) { c.qd = to_joint_vec(v, "qd"); },
          "SpeedJ: [rad/s] joint velocities")
      .def_readwrite("acceleration", &RobotCommand::acceleration,
                     "SpeedL [m/s^2]; SpeedJ / Stop [rad/s^2]; <= 0: backend default")
      .def_static(
          "speed_l",
          [](const Eigen::Ref<const VecX>& twist, double a) { return RobotCommand::speed_l(to_vec6(twist, "twist", false), a); },
          py::arg("twist_base"), py::arg("acceleration") = 0.0)
      .def_static(
          "speed_j", [](const Eigen::Ref<const VecX>& qd, double a) { return RobotCommand::speed_j(to_joint_vec(qd, "qd"), a); },
          py::arg("qd"), py::arg("acceleration") = 0.0)
      .def_static("stop", &RobotCommand::stop, py::arg("acceleration") = 0.0)
      .def("finite", &RobotCommand::finite, "True if every number in the command is finite")
      .def("__repr__", [](const RobotCommand& c) {
        const char* k = c.kind == CommandKind::Stop ? "Stop" : c.kind == CommandKind::SpeedL ? "SpeedL" : "SpeedJ";
        return std::string("<rgc.RobotCommand ") + k + " a=" + std::to_string(c.acceleration) + ">";
      });

  py::class_<RobotInterface, PyRobotInterface, std::shared_ptr<RobotInterface>>(
      m, "RobotInterface",
      "Abstract robot: subclass it in Python (hardware backends) and implement n_joints(), read_state() -> "
      "RobotState, write_command(RobotCommand) and stop(). read_state/write_command may raise; stop() must not.")
      .def(py::init<>())
      .def("n_joints", &RobotInterface::n_joints)
      .def(
          "read_state",
          [](RobotInterface& r) {
            RobotState s(r.n_joints());
            r.read_state(s);
            return s;
          },
          "the latest sample")
      .def("write_command", &RobotInterface::write_command, py::arg("command"), "send one command")
      .def("stop", &RobotInterface::stop, "bring the robot to rest (never raises)");
}
