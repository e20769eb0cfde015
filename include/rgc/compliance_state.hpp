#pragma once
/// \file compliance_state.hpp
/// The one place that defines the order of the compliance belief and its mapping to (P, V).
///
/// rgc uses the paper's order, Eq. (16): pi = [pi_00, pi_01, pi_10, pi_11] with index
/// i = 2 P + V, i.e. (P, V) = (0,0) -> 0, (0,1) -> 1, (1,0) -> 2, (1,1) -> 3.
/// (The authors' prototype used (0,0) -> 0, (1,0) -> 1, (0,1) -> 2, (1,1) -> 3 internally; the
/// estimator's `TableLabeling` option says how the rows and columns of Tables 3-5 are read.)
#include <array>

namespace rgc {

constexpr int kNumComplianceStates = 4;

/// Index of state (P, V) in every belief vector, transition matrix and observation table.
constexpr int compliance_index(int P, int V) noexcept { return 2 * P + V; }
/// Physical compliance P (0 or 1) of state index i.
constexpr int compliance_P(int i) noexcept { return i / 2; }
/// Verbal compliance V (0 or 1) of state index i.
constexpr int compliance_V(int i) noexcept { return i % 2; }

/// Labels in index order, for tables and plots.
constexpr std::array<const char*, kNumComplianceStates> kComplianceStateNames = {"(0,0)", "(0,1)", "(1,0)", "(1,1)"};

}  // namespace rgc
