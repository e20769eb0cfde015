// Tests of the simulated learner (include/rgc/sim/learner.hpp, docs/learner.md).
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "rgc/error.hpp"
#include "support/malloc_counter.hpp"
#include "support/test_admittance.hpp"
#include "support/reference_paths.hpp"
#include "rgc/sim/learner.hpp"

namespace {

using rgc::LearnerParams;
using rgc::MemoryPath;
using rgc::SimulatedLearner;
using rgc::Vec3;

using rgc::test::Admittance;  // the robot: support/test_admittance.hpp
using rgc::test::kB;
using rgc::test::kM;
constexpr double kDt = 0.002; // [s] 500 Hz

// One pass of the built-in exercise's sweep (support/reference_paths.hpp): 100 Hz samples of one forward pass.
MemoryPath reference_path(int repetitions) {
  MemoryPath path;
  rgc::test::sample_path(rgc::test::exercise_sweep(), 100.0, path.t_s, path.position_m);
  path.repetitions = repetitions;
  return path;
}

// A straight 0.3 m minimum-jerk pass along +x in 4 s (tangent along x, so y and z are across it).
MemoryPath straight_path(int repetitions) {
  MemoryPath path;
  const int K = 401;
  path.position_m.resize(K, 3);
  for (int k = 0; k < K; ++k) {
    const double u = k / 400.0;
    path.t_s.push_back(4.0 * u);
    path.position_m.row(k) << 0.4 + 0.3 * (10 * std::pow(u, 3) - 15 * std::pow(u, 4) + 6 * std::pow(u, 5)), 0.1, 0.2;
  }
  path.repetitions = repetitions;
  return path;
}

// The memory model (LearnerModel::Memory, L1-L11); the guided model: test_guided_learner.cpp.
LearnerParams memory() {
  LearnerParams p;
  p.model = rgc::LearnerModel::Memory;
  return p;
}

// No drift, no tremor: the deterministic part of the model.
LearnerParams quiet() {
  LearnerParams p = memory();
  p.drift_sd_m = 0.0;
  p.tremor_rms_N = 0.0;
  return p;
}

// Closed loop of learner and admittance; ext(t) is an external force on the robot [N].
// Records x after each step.
std::vector<Vec3> run_closed(SimulatedLearner& l, const Vec3& x0, double T,
                             const std::function<Vec3(double)>& ext = nullptr) {
  Admittance r{x0};
  std::vector<Vec3> xs;
  const int n = static_cast<int>(std::lround(T / kDt));
  for (int k = 0; k < n; ++k) {
    const double t = l.time();
    r.F = l.step(kDt, r.x, r.v, r.F).F_h;
    r.step(r.F + (ext ? ext(t) : Vec3::Zero()), kDt);
    xs.push_back(r.x);
  }
  return xs;
}

TEST(SimulatedLearner, AloneItFollowsItsMemoryWithItsBiasAndTempo) {
  const MemoryPath path = reference_path(6);
  const double S = path.t_s.back();
  for (double P : {0.0, 1.0}) {
    LearnerParams p = quiet();
    p.bias_m = Vec3(0.012, -0.015, 0.02);
    p.tempo = 1.2;
    SimulatedLearner l(p, P, 0.0, path, 7);
    const double T = l.exercise_duration();
    ASSERT_NEAR(T, 2 * 6 * S / 1.2, 1e-12);
    const Vec3 x0 = path.position_m.row(0).transpose();
    const std::vector<Vec3> xs = run_closed(l, x0, T);
    // Over whole out-and-back repetitions the lag behind the intention averages out, so the mean
    // offset from the remembered path is the bias (after the start transient has been forgotten:
    // last two repetitions).
    const double rep = 2 * S / p.tempo;
    Vec3 mean = Vec3::Zero();
    double sq = 0.0;
    int count = 0;
    for (size_t k = 0; k < xs.size(); ++k) {
      const double t = (static_cast<double>(k) + 1) * kDt;
      if (t < T - 2 * rep) continue;
      Vec3 pm, vm;
      l.memory_at(t, pm, vm);
      mean += xs[k] - pm;
      sq += (xs[k] - pm - p.bias_m).squaredNorm();
      ++count;
    }
    mean /= count;
    EXPECT_LT((mean - p.bias_m).norm(), 0.0025) << "P=" << P << " mean offset " << mean.transpose();
    // It lags behind its intention by about (B + D) v / K; for the stiff arm that is a few mm.
    const double rms = std::sqrt(sq / count);
    EXPECT_LT(rms, P == 0.0 ? 0.008 : 0.03) << "P=" << P;
    // Tempo from the far-end turnarounds: the time between the second and the last visit of the far
    // end spans R-2 repetitions, whatever the (constant) lag; the first visit is skipped, as the lag
    // is still settling from the start at rest during the first repetition.
    const Vec3 far = path.position_m.row(path.position_m.rows() - 1).transpose() + p.bias_m;
    std::vector<double> visits;
    for (int r = 0; r < 6; ++r) {
      double best = 1e9, tb = 0.0;
      for (size_t k = 0; k < xs.size(); ++k) {
        const double t = (static_cast<double>(k) + 1) * kDt;
        if (t < r * rep || t >= (r + 1) * rep) continue;
        const double d = (xs[k] - far).norm();
        if (d < best) best = d, tb = t;
      }
      visits.push_back(tb);
    }
    const double tempo_est = 4 * 2 * S / (visits.back() - visits[1]);
    EXPECT_NEAR(tempo_est, p.tempo, 0.01 * p.tempo) << "P=" << P;
  }
}

TEST(SimulatedLearner, TheCompliantArmYieldsMoreToTheSamePush) {
  // 5 N across its path (+y) from t = 1 s to 3 s, on an arm otherwise doing its exercise.
  const MemoryPath path = straight_path(2);
  const Vec3 x0 = path.position_m.row(0).transpose();
  const Vec3 push(0.0, 5.0, 0.0);
  auto ext = [&](double t) { return (t >= 1.0 && t < 3.0) ? push : Vec3::Zero(); };
  double dy[2];
  for (int P = 0; P <= 1; ++P) {
    SimulatedLearner pushed(quiet(), P, 0.0, path, 3), alone(quiet(), P, 0.0, path, 3);
    const auto a = run_closed(pushed, x0, 3.0, ext);
    const auto b = run_closed(alone, x0, 3.0);
    dy[P] = a.back().y() - b.back().y();
  }
  // The stiff arm holds its intention: the push just deflects it by F / K_stiff.
  EXPECT_NEAR(dy[0], 5.0 / quiet().stiffness_stiff_N_per_m, 0.05 * 5.0 / quiet().stiffness_stiff_N_per_m);
  // The compliant arm is softer and re-plans toward where it is taken.
  EXPECT_GT(dy[1], 5.0 / quiet().stiffness_compliant_N_per_m);
  EXPECT_GT(dy[1], 5.0 * dy[0]);
}

TEST(SimulatedLearner, HeldAwayFromItsIntentionTheCompliantArmPushesLessAndLetsGo) {
  // The hand is held 1 cm above its remembered path (z is across the path) from the second step on;
  // with D = 0 the force is K (o - d) and the offset o obeys do/dt = (d - o)/yield_tau - o/forget_tau.
  const MemoryPath path = straight_path(2);
  LearnerParams p = quiet();
  p.damping_compliant_Ns_per_m = 0.0;
  p.damping_stiff_Ns_per_m = 0.0;
  const double d = 0.01, a = 1.0 / p.yield_tau_s, b = 1.0 / p.forget_tau_s;
  for (int P = 0; P <= 1; ++P) {
    SimulatedLearner l(p, P, 0.0, path, 5);
    Vec3 F = Vec3::Zero();
    const int n = 1500;  // 3 s
    for (int k = 0; k < n; ++k) {
      const double t = l.time();
      Vec3 pm, vm;
      l.memory_at(t, pm, vm);
      const Vec3 x = pm + (k == 0 ? Vec3::Zero() : Vec3(0.0, 0.0, d));
      F = l.step(kDt, x, vm, F).F_h;
      if (k == 0 || k % 100 != 0) continue;
      const double tt = t - kDt;  // displaced since the end of the first step
      if (P == 0) {
        EXPECT_NEAR(F.z(), -p.stiffness_stiff_N_per_m * d, 1e-9) << "t=" << t;
      } else {
        const double o = d * a / (a + b) * (1.0 - std::exp(-(a + b) * tt));
        EXPECT_NEAR(F.z(), -p.stiffness_compliant_N_per_m * (d - o), 0.02 * p.stiffness_compliant_N_per_m * d)
            << "t=" << t;
      }
      EXPECT_NEAR(F.x(), 0.0, 1e-9);
      EXPECT_NEAR(F.y(), 0.0, 1e-9);
    }
  }
}

TEST(SimulatedLearner, ItActsOnWhatItHeardAfterItsDelayScaledByV) {
  const MemoryPath path = straight_path(2);
  LearnerParams p = quiet();
  p.reaction_delay_s = 0.4;
  p.verbal_gain = 1.3;
  p.verbal_residual = 0.1;
  const int n = 150;
  const double dtp = 0.01;
  Eigen::Matrix<double, Eigen::Dynamic, 3> prof(n, 3);
  for (int i = 0; i < n; ++i) prof.row(i) << 0.0, 4.0, 0.0;  // "push to the left", 4 N for 1.5 s
  const double onset = 1.0, duration = 0.5, start = onset + duration + p.reaction_delay_s;
  double dy[2];
  for (int V = 0; V <= 1; ++V) {
    SimulatedLearner l(p, 0.0, V, path, 11), silent(p, 0.0, V, path, 11);
    ASSERT_EQ(l.hear(onset, duration, "push to the left", prof, dtp), rgc::HearStatus::Accepted);
    const double g = p.verbal_gain * (p.verbal_residual + (1.0 - p.verbal_residual) * V);
    EXPECT_NEAR(l.verbal_gain_effective(), g, 1e-15);
    const Vec3 x0 = path.position_m.row(0).transpose();
    Admittance r{x0}, rs{x0};
    for (int k = 0; k < 2000; ++k) {
      const double t = l.time();
      const auto& o = l.step(kDt, r.x, r.v, r.F);
      r.F = o.F_h;
      const auto& os = silent.step(kDt, rs.x, rs.v, rs.F);
      rs.F = os.F_h;
      if (t < start - kDt / 2) {
        // Nothing before the delay: bit-identical to a learner that heard nothing.
        ASSERT_EQ(o.F_verbal, Vec3::Zero()) << "t=" << t;
        ASSERT_EQ(o.F_h, os.F_h) << "t=" << t;
      } else if (t > start + kDt / 2 && t < start + (n - 1) * dtp - kDt / 2) {
        ASSERT_NEAR(o.F_verbal.y(), g * 4.0, 1e-12) << "t=" << t;
      } else if (t > start + n * dtp + kDt / 2) {
        ASSERT_EQ(o.F_verbal, Vec3::Zero()) << "t=" << t;
      }
      r.step(r.F, kDt);
      rs.step(rs.F, kDt);
    }
    dy[V] = r.x.y() - rs.x.y();
    EXPECT_EQ(l.heard().size(), 1u);
    EXPECT_EQ(std::string(l.heard()[0].text), "push to the left");
  }
  EXPECT_GT(dy[1], 0.02);         // V = 1 moves several cm to the left
  EXPECT_GT(dy[1], 8.0 * dy[0]);  // V = 0 barely
  EXPECT_GE(dy[0], 0.0);
}

TEST(SimulatedLearner, DeterministicForASeedDifferentAcrossSeeds) {
  const MemoryPath path = reference_path(1);
  auto run = [&](std::uint64_t seed) {
    SimulatedLearner l(memory(), 1.0, 1.0, path, seed);
    Eigen::Matrix<double, 50, 3> prof = Eigen::Matrix<double, 50, 3>::Constant(2.0);
    l.hear(0.5, 0.6, "move forward and up", prof, 0.02);
    Admittance r{Vec3(path.position_m.row(0).transpose())};
    std::vector<Vec3> F;
    for (int k = 0; k < 2500; ++k) {
      r.F = l.step(kDt, r.x, r.v, r.F).F_h;
      r.step(r.F, kDt);
      F.push_back(r.F);
    }
    return F;
  };
  const auto a = run(42), b = run(42), c = run(43);
  double diff_ab = 0.0, diff_ac = 0.0;
  for (size_t k = 0; k < a.size(); ++k) {
    diff_ab = std::max(diff_ab, (a[k] - b[k]).cwiseAbs().maxCoeff());
    diff_ac = std::max(diff_ac, (a[k] - c[k]).cwiseAbs().maxCoeff());
  }
  EXPECT_EQ(diff_ab, 0.0);
  EXPECT_GT(diff_ac, 0.05);
}

TEST(SimulatedLearner, StepAndHearAllocateNothing) {
  const MemoryPath path = reference_path(1);
  SimulatedLearner l(memory(), 0.0, 1.0, path, 1, rgc::LearnerCapacity{4, 256});
  Eigen::Matrix<double, Eigen::Dynamic, 3> prof = Eigen::Matrix<double, Eigen::Dynamic, 3>::Constant(300, 3, 1.0);
  const std::string text = "gently back and up";
  Admittance r{Vec3(path.position_m.row(0).transpose())};
  rgc::test::MallocCounter count;
  for (int k = 0; k < 5000; ++k) {
    if (k % 400 == 0) l.hear(l.time(), 0.5, text, prof, 0.01);  // also overwrites and truncates
    r.F = l.step(kDt, r.x, r.v, r.F).F_h;
    r.step(r.F, kDt);
  }
  EXPECT_EQ(count.allocations(), 0u);
  rgc::test::MallocCounter control;  // the counter does see allocations: heard() makes a vector
  EXPECT_EQ(l.heard().size(), 4u);
  EXPECT_GT(control.allocations(), 0u);
  EXPECT_GT(l.overwritten(), 0);
  EXPECT_EQ(l.hear(0.0, 0.1, text, prof, 0.01), rgc::HearStatus::AcceptedTruncated);
}

TEST(SimulatedLearner, ForceIsSaturatedAndTremorHasItsRms) {
  const MemoryPath path = straight_path(1);
  LearnerParams p = memory();
  p.drift_sd_m = 0.0;
  p.force_max_N = 25.0;
  SimulatedLearner l(p, 0.0, 0.0, path, 9);
  Vec3 pm, vm;
  l.memory_at(0.0, pm, vm);
  l.step(kDt, pm, vm, Vec3::Zero());
  const auto& o = l.step(kDt, pm + Vec3(0.2, 0.0, 0.0), vm, Vec3::Zero());  // 140 N unclamped
  EXPECT_TRUE(o.saturated);
  EXPECT_NEAR(o.F_h.norm(), 25.0, 1e-9);
  EXPECT_LT(o.F_h.x(), 0.0);

  // Tremor alone (hand held on the intention): RMS as set, resonant near tremor_freq_hz (the
  // autocorrelation at half a period is negative).
  SimulatedLearner q(p, 0.0, 0.0, path, 10);
  std::vector<double> y;
  Vec3 F = Vec3::Zero();
  for (int k = 0; k < 50000; ++k) {
    const double t = q.time();
    q.memory_at(t, pm, vm);
    const auto& out = q.step(kDt, pm, vm, F);
    F = out.F_h;
    y.push_back(out.F_tremor.y());
  }
  (void)F;
  double ss = 0.0;
  for (double v : y) ss += v * v;
  const double rms = std::sqrt(ss / static_cast<double>(y.size()));
  EXPECT_NEAR(rms, p.tremor_rms_N, 0.1 * p.tremor_rms_N);
  const int half = static_cast<int>(std::lround(0.5 / p.tremor_freq_hz / kDt));
  double c = 0.0;
  for (size_t k = static_cast<size_t>(half); k < y.size(); ++k) c += y[k] * y[k - static_cast<size_t>(half)];
  EXPECT_LT(c / ss, -0.2);
}

TEST(LearnerParams, BadValuesAreRejectedNamingTheField) {
  struct Case {
    const char* field;
    std::function<void(LearnerParams&)> set;
  };
  const std::vector<Case> cases = {
      {"bias_m[1]", [](LearnerParams& p) { p.bias_m.y() = NAN; }},
      {"bias_m (norm)", [](LearnerParams& p) { p.bias_m = Vec3(0.2, 0, 0); }},
      {"tempo", [](LearnerParams& p) { p.tempo = 0.0; }},
      {"drift_sd_m", [](LearnerParams& p) { p.drift_sd_m = -1e-3; }},
      {"drift_tau_s", [](LearnerParams& p) { p.drift_tau_s = 0.0; }},
      {"stiffness_compliant_N_per_m", [](LearnerParams& p) { p.stiffness_compliant_N_per_m = -5; }},
      {"stiffness_stiff_N_per_m", [](LearnerParams& p) { p.stiffness_stiff_N_per_m = 100; }},
      {"damping_compliant_Ns_per_m", [](LearnerParams& p) { p.damping_compliant_Ns_per_m = -1; }},
      {"damping_stiff_Ns_per_m", [](LearnerParams& p) { p.damping_stiff_Ns_per_m = 1; }},
      {"yield_tau_s", [](LearnerParams& p) { p.yield_tau_s = INFINITY; }},
      {"yield_speed_mps", [](LearnerParams& p) { p.yield_speed_mps = 0; }},
      {"voluntary_tau_s", [](LearnerParams& p) { p.voluntary_tau_s = 0; }},
      {"voluntary_force_N", [](LearnerParams& p) { p.voluntary_force_N = -1; }},
      {"forget_tau_s", [](LearnerParams& p) { p.forget_tau_s = 0; }},
      {"reaction_delay_s", [](LearnerParams& p) { p.reaction_delay_s = -0.1; }},
      {"verbal_gain", [](LearnerParams& p) { p.verbal_gain = 0; }},
      {"verbal_residual", [](LearnerParams& p) { p.verbal_residual = 1.5; }},
      {"force_max_N", [](LearnerParams& p) { p.force_max_N = 500; }},
      {"tremor_rms_N", [](LearnerParams& p) { p.tremor_rms_N = NAN; }},
      {"tremor_freq_hz", [](LearnerParams& p) { p.tremor_freq_hz = 0; }},
      {"tremor_damping", [](LearnerParams& p) { p.tremor_damping = 1.0; }},
  };
  EXPECT_NO_THROW(memory().validate());
  for (const auto& c : cases) {
    LearnerParams p = memory();
    c.set(p);
    try {
      p.validate();
      ADD_FAILURE() << c.field << ": no error";
    } catch (const rgc::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("LearnerParams.") + c.field), std::string::npos)
          << c.field << ": " << e.what();
    }
  }
  const MemoryPath path = straight_path(1);
  EXPECT_THROW(SimulatedLearner(memory(), 1.5, 0.0, path, 0), rgc::ConfigError);
  EXPECT_THROW(SimulatedLearner(memory(), 0.0, -0.1, path, 0), rgc::ConfigError);
  MemoryPath bad = path;
  bad.t_s[10] = bad.t_s[9];
  try {
    SimulatedLearner l(memory(), 0.0, 0.0, bad, 0);
    ADD_FAILURE() << "no error";
  } catch (const rgc::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("MemoryPath.t_s[10]"), std::string::npos) << e.what();
  }
  bad = path;
  bad.repetitions = 0;
  EXPECT_THROW(SimulatedLearner(memory(), 0.0, 0.0, bad, 0), rgc::InvalidArgument);
}

TEST(SimulatedLearner, BadInputsGiveZeroForceAndBadUtterancesAreRejected) {
  const MemoryPath path = straight_path(1);
  SimulatedLearner l(memory(), 0.0, 1.0, path, 2);
  Vec3 pm, vm;
  l.memory_at(0.0, pm, vm);
  const auto& o = l.step(kDt, Vec3(NAN, 0, 0), vm, Vec3::Zero());
  EXPECT_FALSE(o.input_valid);
  EXPECT_EQ(o.F_h, Vec3::Zero());
  EXPECT_NEAR(l.time(), kDt, 1e-15);
  Eigen::Matrix<double, 2, 3> prof = Eigen::Matrix<double, 2, 3>::Ones();
  EXPECT_EQ(l.hear(1.0, 0.5, "x", prof, 0.0), rgc::HearStatus::Invalid);
  EXPECT_EQ(l.hear(1.0, -0.5, "x", prof, 0.01), rgc::HearStatus::Invalid);
  prof(1, 2) = NAN;
  EXPECT_EQ(l.hear(1.0, 0.5, "x", prof, 0.01), rgc::HearStatus::Invalid);
  EXPECT_TRUE(l.heard().empty());
}

}  // namespace
