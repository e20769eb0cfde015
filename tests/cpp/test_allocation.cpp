// Allocation (Sec. 4.8) against the quadratic program it solves: a dense scan of J on the
// constraint set, the closed forms of Eqs. (24)-(25), the degenerate case, and bad parameters.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "rgc/allocation.hpp"
#include "rgc/error.hpp"

namespace {

using rgc::AllocationParams;
using rgc::CostLaw;

// argmin over A_p in [0, 1] of J = c_p A_p^2 + c_v (1 - A_p)^2 by a scan plus golden refinement.
double argmin_J(double c_p, double c_v) {
  auto J = [&](double a) { return c_p * a * a + c_v * (1 - a) * (1 - a); };
  double best = 0.0, bestJ = J(0.0);
  for (int i = 1; i <= 1000; ++i) {
    const double a = i / 1000.0;
    if (J(a) < bestJ) bestJ = J(a), best = a;
  }
  double lo = std::max(0.0, best - 1e-3), hi = std::min(1.0, best + 1e-3);
  const double g = (std::sqrt(5.0) - 1) / 2;
  for (int i = 0; i < 200; ++i) {
    const double a = hi - g * (hi - lo), b = lo + g * (hi - lo);
    if (J(a) < J(b)) hi = b; else lo = a;
  }
  return 0.5 * (lo + hi);
}

TEST(Allocation, PaperCostsAreEqs24And25) {
  AllocationParams p;
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(0, 1);
  for (int i = 0; i < 1000; ++i) {
    const double P = u(rng), V = u(rng);
    double c_p, c_v;
    rgc::guidance_costs(P, V, p, c_p, c_v);
    EXPECT_DOUBLE_EQ(c_p, 0.5 * (P + V));
    EXPECT_DOUBLE_EQ(c_v, 1.0 - V);
  }
}

TEST(Allocation, WeightsMinimizeTheQuadraticProgram) {
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> u(0, 3);
  for (int i = 0; i < 300; ++i) {
    const double c_p = u(rng), c_v = u(rng);
    const auto w = rgc::weights_from_costs(c_p, c_v);
    EXPECT_NEAR(w.A_p, argmin_J(c_p, c_v), 1e-7) << c_p << " " << c_v;
    EXPECT_NEAR(w.A_p, c_v / (c_p + c_v), 1e-15);   // Eq. (34)
    EXPECT_NEAR(w.A_v, c_p / (c_p + c_v), 1e-15);   // Eq. (35)
    EXPECT_EQ(w.A_p + w.A_v, 1.0);                  // Eq. (11)
  }
}

TEST(Allocation, AlwaysInUnitIntervalAndSumsToOne) {
  AllocationParams p;
  const double values[] = {0.0, 1.0, 0.5, -3.0, 7.0, NAN, INFINITY, -INFINITY, 1e-300};
  for (double P : values) {
    for (double V : values) {
      const auto w = rgc::allocate(P, V, p);
      EXPECT_GE(w.A_p, 0.0);
      EXPECT_LE(w.A_p, 1.0);
      EXPECT_GE(w.A_v, 0.0);
      EXPECT_LE(w.A_v, 1.0);
      EXPECT_EQ(w.A_p + w.A_v, 1.0);
      EXPECT_GE(w.c_p, 0.0);
      EXPECT_GE(w.c_v, 0.0);
    }
  }
}

TEST(Allocation, PaperCornerValues) {
  AllocationParams p;
  // (P, V) = (0, 0): c_p = 0, c_v = 1 -> all physical correction (A_p = 1 admits nothing... of F_h
  // in U_p's favour: U_p = PD_p - F_h), A_v = 0.
  auto w = rgc::allocate(0, 0, p);
  EXPECT_DOUBLE_EQ(w.A_p, 1.0);
  EXPECT_DOUBLE_EQ(w.A_v, 0.0);
  // V = 1: c_v = 0 -> A_p = 0 (the DESIGN note: the law admits the human's force in full).
  w = rgc::allocate(0.3, 1.0, p);
  EXPECT_DOUBLE_EQ(w.A_p, 0.0);
  EXPECT_DOUBLE_EQ(w.A_v, 1.0);
  w = rgc::allocate(1.0, 0.0, p);  // c_p = 0.5, c_v = 1
  EXPECT_NEAR(w.A_p, 2.0 / 3.0, 1e-15);
}

TEST(Allocation, DegenerateSumIsSymmetric) {
  const auto w = rgc::weights_from_costs(0.0, 0.0);
  EXPECT_EQ(w.A_p, 0.5);
  EXPECT_EQ(w.A_v, 0.5);
  AllocationParams p;
  p.cost_law = CostLaw::Affine;
  p.c_p_coefficients = rgc::Vec3(0, 0, 0);
  p.c_v_coefficients = rgc::Vec3(0, 0, 0);
  p.validate();
  const auto w2 = rgc::allocate(0.2, 0.9, p);
  EXPECT_EQ(w2.A_p, 0.5);
  EXPECT_EQ(w2.c_p + w2.c_v, 0.0);
}

TEST(Allocation, AffineLawReproducesThePaperAndItsOwnFormula) {
  AllocationParams paper, affine;
  affine.cost_law = CostLaw::Affine;  // default coefficients are the paper's law
  affine.validate();
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0, 1);
  for (int i = 0; i < 100; ++i) {
    const double P = u(rng), V = u(rng);
    const auto a = rgc::allocate(P, V, paper), b = rgc::allocate(P, V, affine);
    EXPECT_NEAR(a.A_p, b.A_p, 1e-15);
  }
  affine.c_p_coefficients = rgc::Vec3(0.1, 1.0, 0.0);   // c_p = 0.1 + P
  affine.c_v_coefficients = rgc::Vec3(1.2, -0.1, -1.0);  // c_v = 1.2 - 0.1 P - V
  affine.validate();
  const auto w = rgc::allocate(0.4, 0.7, affine);
  EXPECT_NEAR(w.c_p, 0.5, 1e-15);
  EXPECT_NEAR(w.c_v, 1.2 - 0.04 - 0.7, 1e-15);
  EXPECT_NEAR(w.A_p, w.c_v / (w.c_p + w.c_v), 1e-15);
}

TEST(Allocation, ValidateNamesTheField) {
  AllocationParams p;
  p.cost_law = CostLaw::Affine;
  p.c_p_coefficients = rgc::Vec3(0, -0.5, 0.5);
  try {
    p.validate();
    FAIL();
  } catch (const rgc::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("allocation.c_p_coefficients"), std::string::npos) << e.what();
  }
  p.c_p_coefficients = rgc::Vec3(0, 0.5, 0.5);
  p.c_v_coefficients = rgc::Vec3(1, 0, 0.5);  // c_v increasing with V violates Sec. 4.8
  EXPECT_THROW(p.validate(), rgc::ConfigError);
  p.c_v_coefficients = rgc::Vec3(0.5, 0, -1.0);  // negative at V = 1
  try {
    p.validate();
    FAIL();
  } catch (const rgc::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("c_v < 0"), std::string::npos) << e.what();
  }
  AllocationParams q;
  q.degenerate_sum = -1;
  EXPECT_THROW(q.validate(), rgc::ConfigError);
}

TEST(Allocation, VariableAdmittanceWeight) {
  const rgc::Vec3 pd(3, -1, 2), f(1, 1, 1);
  const double d = (pd - f).norm();
  EXPECT_NEAR(rgc::variable_admittance_weight(pd, f, 0.02), 1 - std::exp(-0.02 * d), 1e-15);
  EXPECT_EQ(rgc::variable_admittance_weight(pd, pd, 0.02), 0.0);
  EXPECT_EQ(rgc::variable_admittance_weight(pd, f, 0.0), 0.0);
  EXPECT_NEAR(rgc::variable_admittance_weight(rgc::Vec3(1e6, 0, 0), f, 0.02), 1.0, 1e-12);
}

}  // namespace
