#include "rgc/allocation.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "rgc/error.hpp"
#include "rgc/param_fields.hpp"

namespace rgc {
namespace {

double clamp01(double v) noexcept {
  if (std::isnan(v)) return 0.5;
  return std::min(1.0, std::max(0.0, v));
}

double nonneg(double v) noexcept { return (std::isnan(v) || v < 0.0) ? 0.0 : v; }

double affine(const Vec3& k, double P, double V) noexcept { return k[0] + k[1] * P + k[2] * V; }

}  // namespace

void AllocationParams::validate() const {
  detail::check_fields(*this);  // the table's checks (cpp/param_fields.cpp), then the affine law's
  if (cost_law != CostLaw::Affine) return;
  // Sec. 4.8 monotonicity: c_p increases with P_hat or V_hat, c_v increases as V_hat decreases.
  if (c_p_coefficients[1] < 0.0 || c_p_coefficients[2] < 0.0) {
    throw ConfigError("allocation.c_p_coefficients: the P_hat and V_hat coefficients must be >= 0 (c_p must not "
                      "decrease as compliance increases, Sec. 4.8)");
  }
  if (c_v_coefficients[2] > 0.0) {
    throw ConfigError("allocation.c_v_coefficients: the V_hat coefficient must be <= 0 (c_v must not decrease as "
                      "verbal compliance decreases, Sec. 4.8)");
  }
  // An affine function is non-negative on [0, 1]^2 iff it is at the four corners.
  for (int P = 0; P <= 1; ++P) {
    for (int V = 0; V <= 1; ++V) {
      if (affine(c_p_coefficients, P, V) < 0.0) {
        throw ConfigError("allocation.c_p_coefficients: c_p < 0 at (P_hat, V_hat) = (" + std::to_string(P) + ", " +
                          std::to_string(V) + ")");
      }
      if (affine(c_v_coefficients, P, V) < 0.0) {
        throw ConfigError("allocation.c_v_coefficients: c_v < 0 at (P_hat, V_hat) = (" + std::to_string(P) + ", " +
                          std::to_string(V) + ")");
      }
    }
  }
}

void guidance_costs(double P_hat, double V_hat, const AllocationParams& params, double& c_p,
                    double& c_v) noexcept {
  const double P = clamp01(P_hat);
  const double V = clamp01(V_hat);
  switch (params.cost_law) {
    case CostLaw::Affine:
      c_p = nonneg(affine(params.c_p_coefficients, P, V));
      c_v = nonneg(affine(params.c_v_coefficients, P, V));
      return;
    case CostLaw::Paper:
    default:
      c_p = 0.5 * (P + V);  // Eq. (24)
      c_v = 1.0 - V;        // Eq. (25)
      return;
  }
}

AllocationWeights weights_from_costs(double c_p, double c_v, double degenerate_sum) noexcept {
  AllocationWeights w;
  w.c_p = nonneg(c_p);
  w.c_v = nonneg(c_v);
  const double sum = w.c_p + w.c_v;
  if (!(sum > degenerate_sum) || !std::isfinite(sum)) {
    // J = 0 on the whole constraint set (or the costs are unusable): the symmetric solution.
    w.A_p = 0.5;
    w.A_v = 0.5;
    return w;
  }
  w.A_p = std::min(1.0, std::max(0.0, w.c_v / sum));  // Eq. (34)
  w.A_v = 1.0 - w.A_p;                                 // Eq. (35) via Eq. (11): = c_p / (c_p + c_v)
  return w;
}

AllocationWeights allocate(double P_hat, double V_hat, const AllocationParams& params) noexcept {
  double c_p = 0.0, c_v = 0.0;
  guidance_costs(P_hat, V_hat, params, c_p, c_v);
  return weights_from_costs(c_p, c_v, params.degenerate_sum);
}

double variable_admittance_weight(const Vec3& PD_p, const Vec3& F_h, double k) noexcept {
  const double d = (PD_p - F_h).norm();
  const double a = -std::expm1(-std::max(0.0, k) * d);  // 1 - exp(-k |PD_p - F_h|)
  return std::isfinite(a) ? std::min(1.0, std::max(0.0, a)) : 1.0;
}

}  // namespace rgc
