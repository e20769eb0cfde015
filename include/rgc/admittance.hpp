#pragma once
/// \file admittance.hpp
/// The task-space admittance, Eq. (2): M xdd + B xd = u with u = U_p + F_h [N], M [kg] and
/// B [N s/m] 3x3 symmetric positive definite, integrated per control step.
///
/// Discretization: zero-order hold, solved exactly. With u held constant over a step of length dt
/// the solution is xd(dt) = Phi xd(0) + (I - Phi) B^-1 u, Phi = exp(-M^-1 B dt), and the
/// displacement int_0^dt xd is exact as well. Both are evaluated in the modal basis of the
/// generalized eigenproblem B v = lambda M v (M = L L', L^-1 B L^-T = Q diag(lambda) Q'), where the
/// system decouples into three scalar first-order lags: one exp per axis, any dt, no allocation.
#include "rgc/types.hpp"

namespace rgc {

/// How Eq. (2) is discretized.
enum class AdmittanceIntegration {
  ExactZoh,       ///< exact solution for u held over the step (default; see the file comment)
  ExplicitEuler,  ///< the prototype's integration (notes, "Loop"): xd1 = xd0 + dt M^-1 (u - B xd0), dx = dt xd0
};

/// Parameters of the admittance block (`[admittance]` in the parameter file).
struct AdmittanceParams {
  Mat3 M = 2.0 * Mat3::Identity();   ///< [kg] virtual inertia, SPD; Eq. (51): 2 kg
  Mat3 B = 17.7 * Mat3::Identity();  ///< [N s/m] virtual damping, SPD; Eq. (54): 17.7 N s/m
  AdmittanceIntegration integration = AdmittanceIntegration::ExactZoh;
  /// \throws ConfigError "admittance.M: not positive definite" (or not symmetric / not finite).
  void validate() const;
};

/// Per-step coefficients of the exact ZOH solution for one dt, in the modal basis.
struct AdmittanceStep {
  double dt = 0.0;  ///< [s]
  Vec3 phi;         ///< exp(-lambda_i dt)
  Vec3 gain;        ///< (1 - phi_i) / lambda_i [s]: velocity response to the modal input
  Vec3 disp_v;      ///< (1 - phi_i) / lambda_i [s]: displacement response to the initial velocity
  Vec3 disp_u;      ///< (dt - (1 - phi_i) / lambda_i) / lambda_i [s^2]: displacement response to the input
};

/// The admittance of Eq. (2) with its velocity state (the commanded TCP velocity).
class Admittance {
 public:
  /// Validates and precomputes the modal decomposition. \throws ConfigError.
  explicit Admittance(const AdmittanceParams& params);

  /// Exact ZOH coefficients for a step of dt [s] (dt >= 0). noexcept, allocation-free.
  AdmittanceStep coefficients(double dt) const noexcept;
  /// Stateless exact step: from velocity xd0 [m/s] under input u [N] held for `step.dt`, the
  /// velocity xd1 [m/s] and displacement dx [m] at the end of the step. noexcept, allocation-free.
  void propagate(const AdmittanceStep& step, const Vec3& xd0, const Vec3& u, Vec3& xd1, Vec3& dx) const noexcept;
  /// The step of `propagate` as matrices: xd1 = Phi xd0 + G u, dx = Dv xd0 + Du u (either integration;
  /// ExactZoh: the modal coefficients mapped back to base coordinates). For a step taken many times.
  void step_matrices(const AdmittanceStep& step, Mat3& Phi, Mat3& G, Mat3& Dv, Mat3& Du) const noexcept;

  /// Sets the velocity state [m/s].
  void reset(const Vec3& xd0 = Vec3::Zero()) noexcept { xd_ = xd0; }
  /// Advances the state by dt [s] under u = U_p + F_h [N] held constant over the step and returns
  /// the new velocity (the commanded TCP velocity) [m/s]; `displacement` [m] gets int xd over the
  /// step. Coefficients are cached for a repeated dt. noexcept, allocation-free.
  const Vec3& step(double dt, const Vec3& u, Vec3& displacement) noexcept;
  const Vec3& velocity() const noexcept { return xd_; }  ///< [m/s] current velocity state

  const AdmittanceParams& params() const noexcept { return params_; }
  /// The eigenvalues lambda_i of M^-1 B [1/s] (the inverse time constants), ascending.
  const Vec3& rates() const noexcept { return lambda_; }

 private:
  AdmittanceParams params_;
  Mat3 to_modal_v_;   // y = to_modal_v_ xd (= Q' L')
  Mat3 from_modal_;   // xd = from_modal_ y (= L^-T Q)
  Mat3 to_modal_u_;   // modal input g = to_modal_u_ u (= Q' L^-1)
  Vec3 lambda_;
  Mat3 M_inv_;        // ExplicitEuler: M^-1
  Vec3 xd_ = Vec3::Zero();
  AdmittanceStep cached_;
};

/// True if `A` is finite, symmetric (to 1e-12 relative) and positive definite.
bool is_symmetric_positive_definite(const Mat3& A) noexcept;

}  // namespace rgc
