#pragma once
/// \file error.hpp
/// rgc's exception hierarchy. Exceptions are thrown only at construction and configuration time;
/// hot-path functions (`GuidanceController::step`, kinematics `*_into` calls) never throw and
/// report problems through return values or status flags instead.
#include <stdexcept>
#include <string>

namespace rgc {

/// Base class of every error rgc raises (Python: `rgc.Error`).
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A URDF file or string that cannot be read, parsed or turned into the requested chain
/// (Python: `rgc.UrdfError`). The message names the file and the link or joint at fault.
class UrdfError : public Error {
 public:
  using Error::Error;
};

/// An invalid parameter or configuration value (Python: `rgc.ConfigError`); names the field.
class ConfigError : public Error {
 public:
  using Error::Error;
};

/// An argument of the wrong size or with a non-finite value (Python: `rgc.InvalidArgument`,
/// which is also a `ValueError`). Names the argument.
class InvalidArgument : public Error {
 public:
  using Error::Error;
};

/// The real-time loop could not be set up or was stopped by a fault (Python: `rgc.RealtimeError`).
class RealtimeError : public Error {
 public:
  using Error::Error;
};

}  // namespace rgc
