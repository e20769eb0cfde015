// Tests of the guided learner (LearnerModel::Guided, docs/learner.md "The guided model"), one per
// mechanism of issue 11. The oracles are the shown path itself (distances to it), the physics of
// the closed loop (a transparent admittance, a PD guide, a rigid hand), and the memory model where
// it shows the test can fail.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <vector>

#include "rgc/sim/learner.hpp"
#include "support/malloc_counter.hpp"
#include "support/test_admittance.hpp"

namespace {

using rgc::LearnerParams;
using rgc::MemoryPath;
using rgc::SimulatedLearner;
using rgc::Vec3;

using rgc::test::Admittance;  // the robot: support/test_admittance.hpp
using rgc::test::kB;
using rgc::test::kM;
constexpr double kDt = 0.002;  // [s] 500 Hz
constexpr double kS = 5.0;     // [s] duration of the shown pass

// The shown pass: a 0.39 m arc (the length of the paper's path) in the horizontal plane, minimum
// jerk in kS seconds, like the built-in exercise (rgc.sim.exercise).
Vec3 arc_at(double u) {
  const double R = 0.5, ang = 0.785398 * u;
  return Vec3(0.15 - R * std::sin(ang), -0.45 + R * (1 - std::cos(ang)), 0.15);
}
double min_jerk(double u) {
  u = std::clamp(u, 0.0, 1.0);
  return 10 * std::pow(u, 3) - 15 * std::pow(u, 4) + 6 * std::pow(u, 5);
}
MemoryPath arc_path() {
  MemoryPath path;
  const int K = 501;
  path.position_m.resize(K, 3);
  for (int k = 0; k < K; ++k) {
    const double u = k / double(K - 1);
    path.t_s.push_back(kS * u);
    path.position_m.row(k) = arc_at(min_jerk(u)).transpose();
  }
  path.repetitions = 2;
  return path;
}
// The shown pass as a dense polyline, for distances to it.
const std::vector<Vec3>& arc_poly() {
  static std::vector<Vec3> p = [] {
    std::vector<Vec3> v;
    for (int k = 0; k <= 2000; ++k) v.push_back(arc_at(k / 2000.0));
    return v;
  }();
  return p;
}
double dist_to_path(const Vec3& x) {
  double best = 1e9;
  const auto& p = arc_poly();
  for (size_t k = 1; k < p.size(); ++k) {
    const Vec3 d = p[k] - p[k - 1];
    const double f = std::clamp((x - p[k - 1]).dot(d) / d.squaredNorm(), 0.0, 1.0);
    best = std::min(best, (x - p[k - 1] - f * d).norm());
  }
  return best;
}
// Reference position of the guide at time t: out in kS, back in kS, ...
Vec3 guide_ref(double t, Vec3* v = nullptr) {
  const double c = std::fmod(t, 2 * kS);
  const double u = c < kS ? c / kS : 2.0 - c / kS;
  const double sgn = c < kS ? 1.0 : -1.0;
  const double h = 1e-5;
  if (v) *v = sgn * (arc_at(min_jerk(u + h)) - arc_at(min_jerk(u - h))) / (2 * h) / kS;
  return arc_at(min_jerk(u));
}

// A participant of the population's typical size: biased, with memory errors; no tremor (it only
// adds 10 Hz force noise) unless a test wants it.
LearnerParams person() {
  LearnerParams p;
  p.model = rgc::LearnerModel::Guided;
  p.bias_m = Vec3(0.012, -0.015, 0.008);
  p.memory_sd_m = 0.015;
  p.memory_seed = 42;
  p.tremor_rms_N = 0.0;
  return p;
}

struct Trace {
  std::vector<Vec3> x, F, x_int;
  std::vector<double> t, ahead;
};

// Closed loop of learner and admittance for T seconds; ext(t, x, v) is the guide's force on the robot.
Trace run(SimulatedLearner& l, double T, const std::function<Vec3(double, const Vec3&, const Vec3&)>& ext = nullptr) {
  Admittance r{arc_at(0.0)};
  Trace tr;
  const int n = static_cast<int>(std::lround(T / kDt));
  for (int k = 0; k < n; ++k) {
    const double t = l.time();
    const rgc::LearnerOutput& o = l.step(kDt, r.x, r.v, r.F);
    r.F = o.F_h;
    tr.t.push_back(t);
    tr.x.push_back(r.x);
    tr.F.push_back(o.F_h);
    tr.x_int.push_back(o.x_intent);
    tr.ahead.push_back(o.intent_ahead_m);
    r.step(r.F + (ext ? ext(t, r.x, r.v) : Vec3::Zero()), kDt);
  }
  return tr;
}

// Fraction of the shown pass (arc length) at the hand's nearest point.
double path_fraction(const Vec3& x) {
  const auto& p = arc_poly();
  double best = 1e9, frac = 0.0;
  for (size_t k = 1; k < p.size(); ++k) {
    const Vec3 d = p[k] - p[k - 1];
    const double f = std::clamp((x - p[k - 1]).dot(d) / d.squaredNorm(), 0.0, 1.0);
    const double e = (x - p[k - 1] - f * d).norm();
    if (e < best) best = e, frac = (static_cast<double>(k - 1) + f) / static_cast<double>(p.size() - 1);
  }
  return frac;
}

// First time the hand is 95 % of the way along the shown pass, or -1.
double reach_far_end(const Trace& tr) {
  for (size_t k = 0; k < tr.x.size(); k += 5) {
    if (path_fraction(tr.x[k]) >= 0.95) return tr.t[k];
  }
  return -1.0;
}

double mean_error(const Trace& tr, double t0, double t1) {
  double s = 0.0;
  int n = 0;
  for (size_t k = 0; k < tr.x.size(); k += 10) {
    if (tr.t[k] < t0 || tr.t[k] > t1) continue;
    s += dist_to_path(tr.x[k]);
    ++n;
  }
  return s / n;
}

// The PD guide of the physical channel: K_p (x_ref - x) + B_p (xd_ref - xd).
Vec3 pd_guide(double t, const Vec3& x, const Vec3& v) {
  Vec3 vr;
  const Vec3 xr = guide_ref(t, &vr);
  return 300.0 * (xr - x) + 30.0 * (vr - v);
}

TEST(GuidedLearner, WithoutGuidanceItWandersAndMovesSlowly) {
  for (double P : {0.0, 1.0}) {
    SimulatedLearner l(person(), P, 0.0, arc_path(), 3);
    const Trace tr = run(l, 60.0);
    const double t_far = reach_far_end(tr);
    // Several times the shown pass (5 s), or not at all within a minute.
    EXPECT_TRUE(t_far < 0.0 || t_far > 2.5 * kS) << "P=" << P << " reached the far end at " << t_far << " s";
    EXPECT_GT(mean_error(tr, 2.0, 60.0), 0.012) << "P=" << P;
    // It does move along its path (it is not frozen): at least 15 cm from the start at some time.
    double far = 0.0;
    for (const Vec3& x : tr.x) far = std::max(far, (x - arc_at(0.0)).norm());
    EXPECT_GT(far, 0.15) << "P=" << P;
  }
}

TEST(GuidedLearner, ACompliantLearnerPushedByAPdGuideGoesAtTheGuidesPaceWithSmallError) {
  SimulatedLearner l(person(), 1.0, 0.0, arc_path(), 3);
  const Trace tr = run(l, 2 * kS + 0.5, pd_guide);
  const double t_far = reach_far_end(tr);
  ASSERT_GT(t_far, 0.0);
  EXPECT_LT(t_far, kS + 0.6);  // the guide reaches the end at kS
  EXPECT_LT(mean_error(tr, 0.5, 2 * kS), 0.008);
  // Against the same guide a resisting learner (P = 0) deviates more and pushes harder.
  SimulatedLearner r(person(), 0.0, 0.0, arc_path(), 3);
  const Trace tr0 = run(r, 2 * kS + 0.5, pd_guide);
  EXPECT_GT(mean_error(tr0, 0.5, 2 * kS), mean_error(tr, 0.5, 2 * kS));
  double f1 = 0.0, f0 = 0.0;
  for (size_t k = 0; k < tr.F.size(); ++k) f1 += tr.F[k].norm(), f0 += tr0.F[k].norm();
  EXPECT_GT(f0, 1.5 * f1);
}

TEST(GuidedLearner, GuidanceImprovesItsMemoryForTheNextRepetition) {
  // One guided out-and-back, then the guide lets go: the next pass is better than the first pass
  // of a learner that was never guided, and faster (it is more confident).
  SimulatedLearner g(person(), 1.0, 0.0, arc_path(), 3);
  const Trace tg = run(g, 2 * kS + 30.0, [](double t, const Vec3& x, const Vec3& v) {
    return t < 2 * kS ? pd_guide(t, x, v) : Vec3::Zero();
  });
  SimulatedLearner u(person(), 1.0, 0.0, arc_path(), 3);
  const Trace tu = run(u, 30.0);
  const double e_after = mean_error(tg, 2 * kS + 1.0, 2 * kS + 20.0);
  const double e_alone = mean_error(tu, 1.0, 20.0);
  EXPECT_LT(e_after, 0.8 * e_alone) << e_after << " vs " << e_alone;
  // Progress over the 20 s after the guide let go against the first 20 s alone.
  auto travelled = [](const Trace& tr, double t0, double t1) {
    double s = 0.0;
    for (size_t k = 1; k < tr.x.size(); ++k) {
      if (tr.t[k] > t0 && tr.t[k] <= t1) s += (tr.x[k] - tr.x[k - 1]).norm();
    }
    return s;
  };
  EXPECT_GT(travelled(tg, 2 * kS + 0.5, 2 * kS + 20.0), 1.3 * travelled(tu, 0.5, 20.0));
}

TEST(GuidedLearner, ItsIntentionNeverRunsFarAheadOfABlockedHand) {
  for (double P : {0.0, 1.0}) {
    SimulatedLearner l(person(), P, 0.0, arc_path(), 3);
    const Vec3 x = arc_at(0.3);  // held here, at rest, for 20 s
    double max_ahead = -1.0, max_gap = 0.0;
    for (int k = 0; k < 10000; ++k) {
      const rgc::LearnerOutput& o = l.step(kDt, x, Vec3::Zero(), l.output().F_h);
      max_ahead = std::max(max_ahead, o.intent_ahead_m);
      max_gap = std::max(max_gap, (o.x_intent - x).norm());
    }
    EXPECT_LE(max_ahead, person().lead_max_m + 1e-9) << "P=" << P;
    EXPECT_LT(max_gap, 0.06) << "P=" << P;
  }
  // The memory model's intention runs away from the same blocked hand (the test can fail).
  LearnerParams m = person();
  m.model = rgc::LearnerModel::Memory;
  SimulatedLearner l(m, 0.0, 0.0, arc_path(), 3);
  double max_gap = 0.0;
  for (int k = 0; k < 10000; ++k) {
    const rgc::LearnerOutput& o = l.step(kDt, arc_at(0.3), Vec3::Zero(), l.output().F_h);
    max_gap = std::max(max_gap, (o.x_intent - arc_at(0.3)).norm());
  }
  EXPECT_GT(max_gap, 0.1);
}

TEST(GuidedLearner, HeldAgainstARigidRobotItsForceDecays) {
  LearnerParams p = person();
  p.sustain_force_N = 10.0;
  p.fatigue_tau_s = 2.0;
  SimulatedLearner l(p, 0.0, 0.0, arc_path(), 3);
  const Vec3 x = arc_at(0.3);
  double peak = 0.0, above20 = 0.0, late = 0.0;
  for (int k = 0; k < 15000; ++k) {  // 30 s
    const double t = l.time();
    const double f = l.step(kDt, x, Vec3::Zero(), l.output().F_h).F_h.norm();
    peak = std::max(peak, f);
    if (f > 20.0) above20 += kDt;
    if (t > 25.0) late = std::max(late, f);
  }
  ASSERT_GT(peak, 15.0);  // it does push hard at first (the stiff arm, intention ahead)
  EXPECT_LT(late, 0.7 * peak);
  EXPECT_LT(above20, 3.0);
}

// The hand moves freely along x at a steady pace; the path is straight along +x, the learner's
// belief is 2 cm off in +y. What an instruction does to the hand's y, 1 s after acting on it.
double instruction_effect(double V, double dir_y, double* baseline_err = nullptr) {
  MemoryPath path;
  const int K = 201;
  path.position_m.resize(K, 3);
  for (int k = 0; k < K; ++k) {
    const double u = k / double(K - 1);
    path.t_s.push_back(kS * u);
    path.position_m.row(k) << 0.3 * min_jerk(u), 0.0, 0.2;
  }
  LearnerParams p = person();
  p.bias_m = Vec3(0.0, 0.02, 0.0);
  p.memory_sd_m = 0.0;
  p.drift_sd_m = 0.0;
  p.reaction_delay_s = 0.3;
  SimulatedLearner heard(p, 1.0, V, path, 5), silent(p, 1.0, V, path, 5);
  // A reading of 2 N along +-y for 1 s (an impulse of 2 N s): asks for 1.1 cm.
  Eigen::Matrix<double, Eigen::Dynamic, 3> prof = Eigen::Matrix<double, Eigen::Dynamic, 3>::Zero(100, 3);
  prof.col(1).setConstant(2.0 * dir_y);
  const double onset = 6.0, dur = 1.0;
  EXPECT_EQ(heard.hear(onset, dur, "to the side", prof, 0.01), rgc::HearStatus::Accepted);
  const double t_act = onset + dur + p.reaction_delay_s;
  Admittance a{Vec3(0.0, 0.0, 0.2)}, b{Vec3(0.0, 0.0, 0.2)};
  double y_a = 0.0, y_b = 0.0;
  while (heard.time() < t_act + 1.0) {
    a.F = heard.step(kDt, a.x, a.v, a.F).F_h;
    b.F = silent.step(kDt, b.x, b.v, b.F).F_h;
    a.step(a.F, kDt);
    b.step(b.F, kDt);
    if (heard.time() <= t_act) {
      EXPECT_TRUE(a.x == b.x);  // nothing of it before it acts
    }
    y_a = a.x.y();
    y_b = b.x.y();
  }
  if (baseline_err) *baseline_err = y_b;
  return y_a - y_b;  // [m] change of the hand's y against the learner that heard nothing
}

TEST(GuidedLearner, ACorrectInstructionReducesTheErrorItRefersToAndAWrongOneIncreasesIt) {
  double err = 0.0;
  const double toward = instruction_effect(1.0, -1.0, &err);  // the error is +y: "-y" is correct
  ASSERT_GT(err, 0.01);                                       // the silent twin is off by > 1 cm in +y
  EXPECT_LT(toward, -0.005);                                  // its error fell by more than 5 mm
  const double away = instruction_effect(1.0, +1.0);
  EXPECT_GT(away, 0.005);  // a wrong one increases it
  // V = 0 acts on little of it (verbal_residual = 0.1 by default).
  EXPECT_LT(std::abs(instruction_effect(0.0, -1.0)), 0.3 * std::abs(toward));
}

TEST(GuidedLearner, ItsDriftIsSmoothAndHasTheSetSize) {
  // The drift's increments over one tick are tiny against its size: a band-limited process
  // (the OU drift of the memory model has increments of sd * sqrt(2 dt / tau)); the spectrum test
  // is in tests/python/test_guided_learner.py.
  LearnerParams p = person();
  p.drift_sd_m = 0.01;
  p.drift_tau_s = 2.0;
  SimulatedLearner l(p, 0.0, 0.0, arc_path(), 11);
  const Vec3 x = arc_at(0.0);
  double s2 = 0.0, d2 = 0.0;
  Vec3 prev = Vec3::Zero();
  const int n = 200000;
  for (int k = 0; k < n; ++k) {
    const Vec3 w = l.step(kDt, x, Vec3::Zero(), Vec3::Zero()).drift_m;
    s2 += w.squaredNorm() / 3;
    if (k > 0) d2 += (w - prev).squaredNorm() / 3;
    prev = w;
  }
  const double sd = std::sqrt(s2 / n), dsd = std::sqrt(d2 / (n - 1));
  EXPECT_NEAR(sd, p.drift_sd_m, 0.35 * p.drift_sd_m);
  const double ou_increment = p.drift_sd_m * std::sqrt(2 * kDt / p.drift_tau_s);
  EXPECT_LT(dsd, 0.05 * ou_increment);
}

TEST(GuidedLearner, SameSeedSameTrialAndNoAllocation) {
  LearnerParams p = person();
  p.tremor_rms_N = 0.15;
  auto trace = [&](std::uint64_t seed) {
    SimulatedLearner l(p, 1.0, 1.0, arc_path(), seed);
    Eigen::Matrix<double, Eigen::Dynamic, 3> prof = Eigen::Matrix<double, Eigen::Dynamic, 3>::Constant(50, 3, 1.0);
    l.hear(1.0, 0.5, "up", prof, 0.01);
    return run(l, 8.0, pd_guide);
  };
  const Trace a = trace(9), b = trace(9), c = trace(10);
  bool same = true, differs = false;
  for (size_t k = 0; k < a.F.size(); ++k) {
    same = same && a.F[k] == b.F[k] && a.x[k] == b.x[k];
    differs = differs || a.F[k] != c.F[k];
  }
  EXPECT_TRUE(same);
  EXPECT_TRUE(differs);

  SimulatedLearner l(p, 0.0, 1.0, arc_path(), 1, rgc::LearnerCapacity{4, 256});
  l.place_hand(arc_at(0.0));
  Eigen::Matrix<double, Eigen::Dynamic, 3> prof = Eigen::Matrix<double, Eigen::Dynamic, 3>::Constant(100, 3, 1.0);
  Vec3 x = arc_at(0.0), v = Vec3::Zero(), F = Vec3::Zero();
  l.step(kDt, x, v, F);  // first step outside the count
  rgc::test::MallocCounter count;
  for (int k = 0; k < 3000; ++k) {
    if (k % 500 == 0) l.hear(l.time(), 0.3, "a little to the left", prof, 0.01);
    F = l.step(kDt, x, v, F).F_h;
    v += kDt * (F - kB * v) / kM;
    x += kDt * v;
    l.step_free(kDt);
  }
  EXPECT_EQ(count.allocations(), 0u);
}

TEST(GuidedLearner, AFreeHandMovesWithoutContactForce) {
  SimulatedLearner l(person(), 1.0, 1.0, arc_path(), 3);
  l.place_hand(arc_at(0.0));
  double far = 0.0;
  for (int k = 0; k < 10000; ++k) {
    const rgc::LearnerOutput& o = l.step_free(kDt);
    EXPECT_EQ(o.F_h.norm(), 0.0);
    far = std::max(far, (o.x_hand - arc_at(0.0)).norm());
  }
  EXPECT_GT(far, 0.05);  // it moves its own hand along its belief
}

}  // namespace
