#pragma once
/// \file allocation.hpp
/// Adaptive weight allocation (Sec. 4.8): the guidance costs c_p, c_v (Eqs. 22-25) and the weights
/// A_p, A_v that minimize J = c_p A_p^2 + c_v A_v^2 subject to A_p + A_v = 1, A_p, A_v >= 0
/// (Eqs. 26-35); plus the conventional variable admittance the authors' baselines ran.
#include "rgc/types.hpp"

namespace rgc {

/// Which functions phi_p, phi_v (Eqs. 22-23) turn the compliance estimates into costs.
enum class CostLaw {
  /// Eqs. (24)-(25): c_p = (P_hat + V_hat) / 2, c_v = 1 - V_hat (the paper; default).
  Paper,
  /// An affine law with configurable coefficients (Eqs. 22-23 with a user phi):
  /// c_p = c_p_coefficients . [1, P_hat, V_hat], c_v = c_v_coefficients . [1, P_hat, V_hat].
  /// `validate()` requires the monotonicity of Sec. 4.8 (c_p non-decreasing in P_hat and V_hat,
  /// c_v non-increasing in V_hat) and non-negative costs on all of [0, 1]^2. The paper's law is the
  /// special case [0, 0.5, 0.5] and [1, 0, -1].
  Affine,
};

/// Parameters of the allocation block (`[allocation]` in the parameter file).
struct AllocationParams {
  CostLaw cost_law = CostLaw::Paper;        ///< phi_p, phi_v (Eqs. 22-25)
  Vec3 c_p_coefficients{0.0, 0.5, 0.5};     ///< [1] Affine law: c_p = k0 + kP P_hat + kV V_hat
  Vec3 c_v_coefficients{1.0, 0.0, -1.0};    ///< [1] Affine law: c_v = k0 + kP P_hat + kV V_hat
  /// Below this c_p + c_v counts as zero: J is then identically zero on the constraint set, every
  /// feasible (A_p, A_v) is optimal and rgc returns the symmetric A_p = A_v = 1/2 (the limit of
  /// equal costs). [1], >= 0.
  double degenerate_sum = 1e-12;

  /// \throws ConfigError naming the field ("allocation.c_v_coefficients: ...").
  void validate() const;
};

/// The costs and weights of one allocation.
struct AllocationWeights {
  double c_p = 0.0;  ///< [1] cost of physical guidance, Eq. (22)
  double c_v = 0.0;  ///< [1] cost of verbal guidance, Eq. (23)
  double A_p = 0.5;  ///< [1] physical admittance weight, Eq. (34), in [0, 1]
  double A_v = 0.5;  ///< [1] verbal admittance weight, Eq. (35), in [0, 1], A_p + A_v = 1
};

/// Eqs. (22)-(25): the costs (c_p, c_v) for compliance estimates P_hat, V_hat. The estimates are
/// clamped to [0, 1] (a NaN counts as 0.5) and the costs to >= 0 (Sec. 4.8: costs are positive).
void guidance_costs(double P_hat, double V_hat, const AllocationParams& params, double& c_p,
                    double& c_v) noexcept;

/// Eqs. (33)-(35): A_p = c_v / (c_p + c_v), A_v = 1 - A_p (= c_p / (c_p + c_v)). When
/// c_p + c_v <= degenerate_sum the weights are A_p = A_v = 1/2 (see AllocationParams). The result
/// is always in [0, 1] and sums to 1. Negative or NaN costs are treated as 0.
AllocationWeights weights_from_costs(double c_p, double c_v, double degenerate_sum = 1e-12) noexcept;

/// guidance_costs followed by weights_from_costs: Algorithm 1 lines 18-22.
AllocationWeights allocate(double P_hat, double V_hat, const AllocationParams& params) noexcept;

/// The conventional variable admittance of the authors' baselines (notes, "The baselines as the
/// prototype ran them"; the paper's Fig. 12): A_p = 1 - exp(-k |PD_p - F_h|), k [1/N] >= 0, so small
/// disagreements are admitted (A_p ~ 0) and large ones resisted (A_p -> 1). Always in [0, 1).
double variable_admittance_weight(const Vec3& PD_p, const Vec3& F_h, double k) noexcept;

}  // namespace rgc
