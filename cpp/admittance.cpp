#include "rgc/admittance.hpp"

#include <cmath>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "rgc/error.hpp"
#include "rgc/param_fields.hpp"

namespace rgc {

bool is_symmetric_positive_definite(const Mat3& A) noexcept {
  if (!A.allFinite()) return false;
  const double scale = std::max(1.0, A.cwiseAbs().maxCoeff());
  if ((A - A.transpose()).cwiseAbs().maxCoeff() > 1e-12 * scale) return false;
  Eigen::LLT<Mat3> llt(A);
  if (llt.info() != Eigen::Success) return false;
  return llt.matrixL().toDenseMatrix().diagonal().minCoeff() > 0.0;
}

void AdmittanceParams::validate() const { detail::check_fields(*this); }  // cpp/param_fields.cpp

Admittance::Admittance(const AdmittanceParams& params) : params_(params) {
  params_.validate();
  const Mat3 L = Eigen::LLT<Mat3>(params_.M).matrixL();
  const Mat3 Linv = L.inverse();
  const Mat3 C = Linv * params_.B * Linv.transpose();
  Eigen::SelfAdjointEigenSolver<Mat3> eig(0.5 * (C + C.transpose()));
  const Mat3 Q = eig.eigenvectors();
  lambda_ = eig.eigenvalues();
  to_modal_v_ = Q.transpose() * L.transpose();
  from_modal_ = Linv.transpose() * Q;
  to_modal_u_ = Q.transpose() * Linv;
  M_inv_ = params_.M.inverse();
  cached_ = coefficients(0.0);
}

AdmittanceStep Admittance::coefficients(double dt) const noexcept {
  AdmittanceStep c;
  c.dt = dt;
  for (int i = 0; i < 3; ++i) {
    const double l = lambda_[i];
    const double x = l * dt;
    c.phi[i] = std::exp(-x);
    // (1 - e^-x) / l and (dt - (1 - e^-x) / l) / l without cancellation for small x.
    const double one_minus_phi = -std::expm1(-x);
    c.gain[i] = one_minus_phi / l;
    c.disp_v[i] = c.gain[i];
    if (x < 1e-3) {
      // dt^2 (1/2 - x/6 + x^2/24 - x^3/120): the series of (x - 1 + e^-x) / x^2 times dt^2.
      c.disp_u[i] = dt * dt * (0.5 - x / 6.0 + x * x / 24.0 - x * x * x / 120.0);
    } else {
      c.disp_u[i] = (dt - c.gain[i]) / l;
    }
  }
  return c;
}

void Admittance::propagate(const AdmittanceStep& s, const Vec3& xd0, const Vec3& u, Vec3& xd1,
                           Vec3& dx) const noexcept {
  if (params_.integration == AdmittanceIntegration::ExplicitEuler) {
    // The prototype: one explicit Euler step of Eq. (2) over step.dt.
    xd1 = xd0 + s.dt * (M_inv_ * (u - params_.B * xd0));
    dx = s.dt * xd0;
    return;
  }
  // Modal coordinates: y' = -lambda y + g, g = Q' L^-1 u (exact for g constant over the step).
  const Vec3 y0 = to_modal_v_ * xd0;
  const Vec3 g = to_modal_u_ * u;
  const Vec3 y1 = s.phi.cwiseProduct(y0) + s.gain.cwiseProduct(g);
  const Vec3 dy = s.disp_v.cwiseProduct(y0) + s.disp_u.cwiseProduct(g);
  xd1 = from_modal_ * y1;
  dx = from_modal_ * dy;
}

void Admittance::step_matrices(const AdmittanceStep& s, Mat3& Phi, Mat3& G, Mat3& Dv, Mat3& Du) const noexcept {
  if (params_.integration == AdmittanceIntegration::ExplicitEuler) {
    Phi = Mat3::Identity() - s.dt * (M_inv_ * params_.B);
    G = s.dt * M_inv_;
    Dv = s.dt * Mat3::Identity();
    Du.setZero();
    return;
  }
  Phi = from_modal_ * s.phi.asDiagonal() * to_modal_v_;
  G = from_modal_ * s.gain.asDiagonal() * to_modal_u_;
  Dv = from_modal_ * s.disp_v.asDiagonal() * to_modal_v_;
  Du = from_modal_ * s.disp_u.asDiagonal() * to_modal_u_;
}

const Vec3& Admittance::step(double dt, const Vec3& u, Vec3& displacement) noexcept {
  if (dt != cached_.dt) cached_ = coefficients(dt);
  Vec3 xd1;
  propagate(cached_, xd_, u, xd1, displacement);
  xd_ = xd1;
  return xd_;
}

}  // namespace rgc
