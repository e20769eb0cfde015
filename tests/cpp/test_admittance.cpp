// The admittance (Eq. 2) against closed forms and an independent integrator: the scalar step
// response, a fine RK4 integration of a coupled SPD system, superposition over varying dt, and
// that a step allocates nothing.
#include <cmath>
#include <random>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "rgc/admittance.hpp"
#include "rgc/error.hpp"
#include "support/malloc_counter.hpp"

namespace {

using rgc::Mat3;
using rgc::Vec3;

Mat3 random_spd(std::mt19937_64& rng, double lo, double hi) {
  std::uniform_real_distribution<double> u(-1, 1), d(lo, hi);
  Mat3 A;
  for (int i = 0; i < 9; ++i) A(i) = u(rng);
  Eigen::HouseholderQR<Mat3> qr(A);
  const Mat3 Q = qr.householderQ();
  return Q * Vec3(d(rng), d(rng), d(rng)).asDiagonal() * Q.transpose();
}

// RK4 of [x; xd]' = [xd; M^-1 (u - B xd)] with n substeps.
void rk4(const Mat3& M, const Mat3& B, const Vec3& u, double dt, int n, Vec3& x, Vec3& xd) {
  const Mat3 Mi = M.inverse();
  const double h = dt / n;
  auto acc = [&](const Vec3& v) { return Vec3(Mi * (u - B * v)); };
  for (int i = 0; i < n; ++i) {
    const Vec3 k1v = acc(xd), k1x = xd;
    const Vec3 k2v = acc(xd + 0.5 * h * k1v), k2x = xd + 0.5 * h * k1v;
    const Vec3 k3v = acc(xd + 0.5 * h * k2v), k3x = xd + 0.5 * h * k2v;
    const Vec3 k4v = acc(xd + h * k3v), k4x = xd + h * k3v;
    x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
    xd += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
  }
}

TEST(Admittance, ScalarStepResponseIsExact) {
  rgc::AdmittanceParams p;  // M = 2, B = 17.7
  rgc::Admittance a(p);
  const double m = 2.0, b = 17.7, dt = 0.002;
  const Vec3 u(5.0, -2.0, 0.5);
  a.reset(Vec3(0.1, 0.0, -0.2));
  Vec3 v0 = a.velocity(), x = Vec3::Zero(), dx;
  double t = 0;
  for (int k = 0; k < 500; ++k) {
    a.step(dt, u, dx);
    x += dx;
    t += dt;
  }
  for (int i = 0; i < 3; ++i) {
    const double vinf = u[i] / b, tau = m / b;
    const double v = vinf + (v0[i] - vinf) * std::exp(-t / tau);
    const double xx = vinf * t + (v0[i] - vinf) * tau * (1 - std::exp(-t / tau));
    EXPECT_NEAR(a.velocity()[i], v, 1e-13);
    EXPECT_NEAR(x[i], xx, 1e-13);
  }
  EXPECT_NEAR(a.rates()[0], b / m, 1e-12);
}

TEST(Admittance, CoupledSpdMatchesFineRk4ForAnyDt) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> uu(-20, 20), udt(1e-5, 0.05);
  for (int trial = 0; trial < 30; ++trial) {
    rgc::AdmittanceParams p;
    p.M = random_spd(rng, 0.5, 5.0);
    p.B = random_spd(rng, 1.0, 40.0);
    rgc::Admittance a(p);
    Vec3 xd(uu(rng) * 0.01, uu(rng) * 0.01, uu(rng) * 0.01);
    a.reset(xd);
    Vec3 x = Vec3::Zero(), xr = Vec3::Zero(), xdr = xd;
    for (int k = 0; k < 20; ++k) {
      const Vec3 u(uu(rng), uu(rng), uu(rng));
      const double dt = udt(rng);
      Vec3 dx;
      a.step(dt, u, dx);
      x += dx;
      rk4(p.M, p.B, u, dt, 400, xr, xdr);
    }
    EXPECT_LT((a.velocity() - xdr).norm(), 1e-10);
    EXPECT_LT((x - xr).norm(), 1e-10);
  }
}

TEST(Admittance, SmallAndZeroDt) {
  rgc::Admittance a(rgc::AdmittanceParams{});
  a.reset(Vec3(1, 2, 3));
  Vec3 dx;
  a.step(0.0, Vec3(100, 0, 0), dx);
  EXPECT_EQ(a.velocity(), Vec3(1, 2, 3));
  EXPECT_EQ(dx, Vec3::Zero());
  // For tiny dt the series branch: dx = xd dt + u / M dt^2 / 2 to leading order.
  const double dt = 1e-7;
  a.step(dt, Vec3(100, 0, 0), dx);
  EXPECT_NEAR(dx[0], 1 * dt + 0.5 * (100 - 17.7) / 2.0 * dt * dt, 1e-18);  // O(dt^3) ~ 6e-20
}

TEST(Admittance, StepAllocatesNothing) {
  rgc::Admittance a(rgc::AdmittanceParams{});
  Vec3 dx;
  rgc::test::MallocCounter count;
  for (int k = 0; k < 1000; ++k) a.step(0.001 + 1e-6 * k, Vec3(1, 2, 3), dx);
  EXPECT_EQ(count.allocations(), 0u);
}

TEST(Admittance, RejectsNonSpd) {
  rgc::AdmittanceParams p;
  p.M(0, 0) = -1;
  try {
    rgc::Admittance a(p);
    FAIL();
  } catch (const rgc::ConfigError& e) {
    EXPECT_STREQ(e.what(), "admittance.M: not positive definite");
  }
  rgc::AdmittanceParams q;
  q.B(0, 1) = 3.0;  // not symmetric
  EXPECT_THROW(rgc::Admittance{q}, rgc::ConfigError);
  rgc::AdmittanceParams r;
  r.B(2, 2) = NAN;
  EXPECT_THROW(r.validate(), rgc::ConfigError);
}

}  // namespace
