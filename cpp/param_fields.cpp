// The parameter tables of ControllerParams: one entry per parameter (include/rgc/param_fields.hpp
// says what is derived from them). To add a parameter: the member with its default in its struct,
// one entry here; validation, the TOML loader and dumper and the docs table follow.
#include "rgc/param_fields.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "rgc/admittance.hpp"
#include "rgc/allocation.hpp"
#include "rgc/controller.hpp"
#include "rgc/error.hpp"
#include "rgc/estimator.hpp"
#include "rgc/prototype_reference.hpp"
#include "rgc/trajectory.hpp"

namespace rgc {

// ---------------------------------------------------------------------------------------------
// Bounds

bool ParamBounds::contains(double v) const noexcept {
  const bool above = lo_open ? v > lo : v >= lo;
  const bool below = hi_open ? v < hi : v <= hi;
  return above && below;
}

namespace {

std::string num(double v) {
  // The shortest text that reads back as v ("0.5", "1e-12", "100000").
  char buf[40];
  if (v == std::floor(v) && std::abs(v) < 1e15) {
    std::snprintf(buf, sizeof buf, "%.0f", v);
    return buf;
  }
  for (int precision = 1; precision <= 17; ++precision) {
    std::snprintf(buf, sizeof buf, "%.*g", precision, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  return buf;
}

}  // namespace

std::string ParamBounds::text() const {
  const bool has_lo = std::isfinite(lo), has_hi = std::isfinite(hi);
  if (has_lo && has_hi) {
    return std::string("in ") + (lo_open ? "(" : "[") + num(lo) + ", " + num(hi) + (hi_open ? ")" : "]");
  }
  if (has_lo) return std::string(lo_open ? "> " : ">= ") + num(lo);
  if (has_hi) return std::string(hi_open ? "< " : "<= ") + num(hi);
  return "";
}

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr ParamBounds any() { return {}; }
constexpr ParamBounds positive() { return {0.0, kInf, true, false}; }
constexpr ParamBounds nonnegative() { return {0.0, kInf, false, false}; }
constexpr ParamBounds at_least(double lo) { return {lo, kInf, false, false}; }
constexpr ParamBounds above(double lo) { return {lo, kInf, true, false}; }
constexpr ParamBounds closed(double lo, double hi) { return {lo, hi, false, false}; }
constexpr ParamBounds open(double lo, double hi) { return {lo, hi, true, true}; }

// ---------------------------------------------------------------------------------------------
// Typed entries: the public ParamField plus the check of the value in a block.

template <class B>
struct Entry {
  ParamField info;
  std::function<void(const B&, const std::string& where)> check;
};

void check_real(double v, const ParamBounds& b, const std::string& where) {
  if (!std::isfinite(v)) throw ConfigError(where + ": not finite (got " + num(v) + ")");
  if (!b.contains(v)) throw ConfigError(where + ": must be " + b.text() + " (got " + num(v) + ")");
}

void check_int(int v, const ParamBounds& b, const std::string& where) {
  if (!b.contains(static_cast<double>(v))) {
    throw ConfigError(where + ": must be " + b.text() + " (got " + std::to_string(v) + ")");
  }
}

template <class B>
Entry<B> real(const char* block, const char* name, double B::*m, const char* unit, ParamBounds bounds,
              const char* description) {
  return {{block, name, "float", unit, bounds, description, {}},
          [m, bounds](const B& b, const std::string& where) { check_real(b.*m, bounds, where); }};
}

template <class B>
Entry<B> integer(const char* block, const char* name, int B::*m, ParamBounds bounds, const char* description) {
  return {{block, name, "int", "", bounds, description, {}},
          [m, bounds](const B& b, const std::string& where) { check_int(b.*m, bounds, where); }};
}

template <class B>
Entry<B> boolean(const char* block, const char* name, bool B::* /*m*/, const char* description) {
  return {{block, name, "bool", "", any(), description, {}}, [](const B&, const std::string&) {}};
}

template <class B>
Entry<B> spd3(const char* block, const char* name, Mat3 B::*m, const char* unit, const char* description) {
  return {{block, name, "spd3", unit, any(), description, {}}, [m](const B& b, const std::string& where) {
            if (!(b.*m).allFinite()) throw ConfigError(where + ": not finite");
            if (!is_symmetric_positive_definite(b.*m)) throw ConfigError(where + ": not positive definite");
          }};
}

template <class B>
Entry<B> vec3(const char* block, const char* name, Vec3 B::*m, const char* unit, const char* description) {
  return {{block, name, "vec3", unit, any(), description, {}}, [m](const B& b, const std::string& where) {
            if (!(b.*m).allFinite()) throw ConfigError(where + ": not finite");
          }};
}

template <class B>
Entry<B> custom(const char* block, const char* name, const char* unit, const char* description) {
  return {{block, name, "custom", unit, any(), description, {}}, [](const B&, const std::string&) {}};
}

template <class B, class E>
Entry<B> choice(const char* block, const char* name, E B::*m, std::vector<ParamChoice> list,
                const char* description) {
  return {{block, name, "choice", "", any(), description, list},
          [m, list](const B& b, const std::string& where) {
            const int v = static_cast<int>(b.*m);
            for (const ParamChoice& c : list) {
              if (c.value == v) return;
            }
            std::string names;
            for (const ParamChoice& c : list) names += (names.empty() ? "'" : ", '") + c.name + "'";
            throw ConfigError(where + ": must be one of " + names + " (got enum value " + std::to_string(v) + ")");
          }};
}

template <class E>
ParamChoice option(const char* name, E value, const char* description) {
  return {name, static_cast<int>(value), description};
}

template <class B>
void run_checks(const B& b, const std::vector<Entry<B>>& table, const std::string& block) {
  for (const Entry<B>& e : table) e.check(b, (block.empty() ? "" : block + ".") + e.info.name);
}

// ---------------------------------------------------------------------------------------------
// The tables, in the order of the parameter file (docs/controller.md, "Parameters").

// The study's four conditions (Sec. 2.2), each a controller mode: declared once, here, in the order
// the paper's tables list them. rgc.config.MODE_NAMES, the simulator's and the study's conditions
// (rgc.sim.trial.CONDITIONS, rgc.study.config.PAPER_CONDITIONS, the CLI choices, the report's
// order) and the `[gains.scale.<mode>]` tables follow this list.
const std::vector<ParamChoice>& mode_choices() {
  static const std::vector<ParamChoice> c = {
      option("verbal_only", ControlMode::VerbalOnly, "U_p = 0 (transparent admittance), U_v = PD_v"),
      option("physical_only", ControlMode::PhysicalOnly, "the baseline's physical channel, no verbal channel"),
      option("baseline", ControlMode::Baseline, "combined baseline: no estimator, U_v = PD_v, U_p = PD_p - A_p F_h"),
      option("adaptive", ControlMode::Adaptive, "the paper: estimator, Eqs. (24)-(25) costs, Eqs. (34)-(35) weights"),
  };
  return c;
}

const std::vector<Entry<ControllerParams>>& top_fields() {
  static const std::vector<Entry<ControllerParams>> t = {
      choice("", "mode", &ControllerParams::mode, mode_choices(), "which controller runs (the study's conditions, Sec. 2.2)"),
  };
  return t;
}

const std::vector<Entry<AdmittanceParams>>& admittance_fields() {
  using B = AdmittanceParams;
  static const std::vector<Entry<B>> t = {
      spd3("admittance", "M", &B::M, "kg", "virtual inertia of Eq. (2), SPD; Eq. (51): 2 kg"),
      spd3("admittance", "B", &B::B, "N s/m", "virtual damping of Eq. (2), SPD; Eq. (54): 17.7 N s/m"),
      choice("admittance", "integration", &B::integration,
             {option("exact_zoh", AdmittanceIntegration::ExactZoh, "exact solution for u held over the step"),
              option("explicit_euler", AdmittanceIntegration::ExplicitEuler, "the prototype's explicit Euler step")},
             "how Eq. (2) is discretized"),
  };
  return t;
}

const std::vector<Entry<GainParams>>& gain_fields() {
  using B = GainParams;
  static const std::vector<Entry<B>> t = {
      spd3("gains", "K_p", &B::K_p, "N/m", "physical stiffness of Eq. (9), SPD; Eq. (57)"),
      spd3("gains", "B_p", &B::B_p, "N s/m", "physical damping of Eq. (9), SPD; Eq. (57)"),
      spd3("gains", "K_v", &B::K_v, "N/m", "verbal stiffness of Eq. (10), SPD; Eq. (59)"),
      spd3("gains", "B_v", &B::B_v, "N s/m", "verbal damping of Eq. (10), SPD; Eq. (59)"),
  };
  return t;
}

const std::vector<Entry<GainScale>>& gain_scale_fields() {
  using B = GainScale;
  static const std::vector<Entry<B>> t = {
      real("gains.scale.<mode>", "physical", &B::physical, "1", positive(), "multiplier of K_p, B_p in that mode"),
      real("gains.scale.<mode>", "verbal", &B::verbal, "1", positive(), "multiplier of K_v, B_v in that mode"),
  };
  return t;
}

const std::vector<Entry<AllocationParams>>& allocation_fields() {
  using B = AllocationParams;
  static const std::vector<Entry<B>> t = {
      choice("allocation", "cost_law", &B::cost_law,
             {option("paper", CostLaw::Paper, "Eqs. (24)-(25)"),
              option("affine", CostLaw::Affine, "c = coefficients . [1, P_hat, V_hat] (monotone, >= 0)")},
             "phi_p, phi_v of Eqs. (22)-(23)"),
      vec3("allocation", "c_p_coefficients", &B::c_p_coefficients, "1", "affine law: c_p = k0 + kP P_hat + kV V_hat"),
      vec3("allocation", "c_v_coefficients", &B::c_v_coefficients, "1", "affine law: c_v = k0 + kP P_hat + kV V_hat"),
      real("allocation", "degenerate_sum", &B::degenerate_sum, "1", nonnegative(),
           "below this c_p + c_v counts as zero: A_p = A_v = 1/2"),
  };
  return t;
}

const std::vector<Entry<RolloutParams>>& rollout_fields() {
  using B = RolloutParams;
  static const std::vector<Entry<B>> t = {
      boolean("rollout", "enabled", &B::enabled, "compute the rollout at all (modes with a verbal channel)"),
      real("rollout", "horizon_s", &B::horizon_s, "s", positive(), "T, the horizon of Sec. 4.9"),
      integer("rollout", "samples", &B::samples, closed(1, 100000), "N samples, spacing T / N (Eq. 40)"),
      integer("rollout", "every_k_ticks", &B::every_k_ticks, at_least(1), "recompute every k control ticks"),
      choice("rollout", "dynamics", &B::dynamics,
             {option("closed_loop", RolloutDynamics::ClosedLoop, "the paper: Eqs. (2), (12), (38) with F_h = U_v"),
              option("verbal_channel", RolloutDynamics::VerbalChannel, "the prototype: M xdd + B xd = U_v")},
             "what drives the predicted admittance"),
      boolean("rollout", "allocation_factor", &B::allocation_factor,
              "Eq. (39)'s 1 / (1 + A_v) (true, the paper); false: the prototype's PD_v"),
      choice("rollout", "projection", &B::projection,
             {option("local", RolloutProjection::Local, "warm-started Newton on the spline (fast)"),
              option("full", RolloutProjection::Full, "ReferenceTrajectory::project, certified global")},
             "how the rollout projects each predicted state onto gamma"),
      real("rollout", "local_window_s", &B::local_window_s, "s", positive(), "local: search window around the previous s"),
      integer("rollout", "max_newton_iterations", &B::max_newton_iterations, at_least(1), "local: iterations per sample"),
      real("rollout", "newton_tolerance_s", &B::newton_tolerance_s, "s", positive(), "local: Newton step tolerance"),
  };
  return t;
}

const std::vector<Entry<BaselineParams>>& baseline_fields() {
  using B = BaselineParams;
  static const std::vector<Entry<B>> t = {
      choice("baseline", "allocation", &B::allocation,
             {option("variable_admittance", BaselineAllocation::VariableAdmittance,
                     "A_p = 1 - exp(-k abs(PD_p - F_h)) (what the authors ran)"),
              option("fixed", BaselineAllocation::Fixed, "A_p = fixed_A_p")},
             "physical weight of the baseline modes"),
      real("baseline", "k", &B::k, "1/N", nonnegative(), "variable-admittance rate"),
      real("baseline", "fixed_A_p", &B::fixed_A_p, "1", closed(0, 1), "A_p for allocation = fixed"),
      real("baseline", "held_P_hat", &B::held_P_hat, "1", closed(0, 1), "P_hat reported without an estimator"),
      real("baseline", "held_V_hat", &B::held_V_hat, "1", closed(0, 1), "V_hat reported without an estimator"),
  };
  return t;
}

const std::vector<Entry<EstimatorParams>>& estimator_fields() {
  using B = EstimatorParams;
  static const std::vector<Entry<B>> t = {
      real("estimator", "rate_hz", &B::rate_hz, "Hz", positive(), "filter rate, independent of the control rate"),
      real("estimator", "transition_dt_s", &B::transition_dt_s, "s", positive(),
           "step the transition tables were learned at (T rescaled as T^(dt / transition_dt_s))"),
      choice("estimator", "features", &B::features,
             {option("error_vector", ObservationFeatures::ErrorVector, "the paper, Eq. (15): z = [e; ed]"),
              option("log_norms", ObservationFeatures::LogNorms, "the prototype: log of three norms")},
             "what the filter observes (changing it loads that option's Gaussians)"),
      choice("estimator", "labeling", &B::labeling,
             {option("paper", TableLabeling::Paper, "rows (0,0), (0,1), (1,0), (1,1) as printed"),
              option("prototype", TableLabeling::Prototype, "the prototype's order (0,0), (1,0), (0,1), (1,1)")},
             "how the rows and columns of Tables 3-5 are read"),
      choice("estimator", "transition_input", &B::transition_input,
             {option("wrench_norms", TransitionInput::WrenchNorms, "the paper, Eq. (60)"),
              option("prototype", TransitionInput::Prototype, "a (0.2 abs(U_p)) + b s + c")},
             "what drives the transition logits"),
      custom<B>("estimator", "a", "", "Table 3 (4x4, rows X_{t-1}, columns X_t, as printed)"),
      custom<B>("estimator", "b", "", "Table 4 (4x4), or \"paper\", or \"prototype_executed\" (17.7 everywhere)"),
      custom<B>("estimator", "c", "", "Table 5 (4x4)"),
      custom<B>("estimator", "mean", "", "mu per state (4 x dim(z)), rgc state order"),
      custom<B>("estimator", "covariance", "", "Sigma per state (4 x dim(z) x dim(z)), SPD"),
      real("estimator", "cov_scale_ref_dt", &B::cov_scale_ref_dt, "s", nonnegative(),
           "prototype: covariances scaled by this / dt (0 = off)"),
      real("estimator", "output_smoothing_rate", &B::output_smoothing_rate, "1/s", nonnegative(),
           "prototype: exponential smoothing of P_hat, V_hat (0 = off)"),
      real("estimator", "observation_time_constant_s", &B::observation_time_constant_s, "s", nonnegative(),
           "low-pass of the observation z (0 = off)"),
      real("estimator", "max_estimate_rate", &B::max_estimate_rate, "1/s", nonnegative(),
           "P_hat, V_hat move by at most this per second (0 = off)"),
      real("estimator", "max_U_p_N", &B::max_U_p_N, "N", nonnegative(), "transition input abs(U_p) clamped to this (0 = off)"),
      real("estimator", "max_U_v_N", &B::max_U_v_N, "N", nonnegative(), "transition input abs(U_v) clamped to this (0 = off)"),
      real("estimator", "response_window_s", &B::response_window_s, "s", nonnegative(),
           "instruction response: window after each utterance for max F_h . u (0 = off)"),
      real("estimator", "response_smoothing", &B::response_smoothing, "1", {0.0, 1.0, true, false},
           "instruction response: weight of the newest response"),
      custom<B>("estimator", "response_mean", "N", "instruction response: mean per state (4, rgc state order)"),
      custom<B>("estimator", "response_sd", "N", "instruction response: sd per state (4, rgc state order), > 0"),
      choice("estimator", "clock", &B::clock,
             {option("fixed_rate", EstimatorClock::FixedRate, "one step each 1 / rate_hz of control time"),
              option("loop_period", EstimatorClock::LoopPeriod, "the prototype: one step per tick with its period")},
             "when the filter steps and which dt it uses"),
      boolean("estimator", "underflow_reset", &B::underflow_reset,
              "prototype: uniform belief when every prior x likelihood underflows"),
      boolean("estimator", "stochastic_projection", &B::stochastic_projection,
              "make the rescaled transition matrix row-stochastic"),
  };
  return t;
}

const std::vector<Entry<PassOptions>>& passes_fields() {
  using B = PassOptions;
  static const std::vector<Entry<B>> t = {
      integer("passes", "repetitions", &B::repetitions, at_least(1), "R out-and-back repetitions"),
      real("passes", "end_tolerance_s", &B::end_tolerance_s, "s", nonnegative(), "s* within this of an end turns the pass"),
      real("passes", "end_tolerance_m", &B::end_tolerance_m, "m", nonnegative(),
           "the same in arc length (< half the path's length)"),
      real("passes", "reversal_fraction", &B::reversal_fraction, "1", above(0.5),
           "a turn by reversal counts past this fraction of the path (>= 1: off)"),
      real("passes", "reversal_s", &B::reversal_s, "s", positive(), "how far s* must move back to count as a turn"),
      real("passes", "reversal_speed_m_s", &B::reversal_speed_m_s, "m/s", nonnegative(),
           "the hand's speed against the pass that turns it (0: off)"),
      integer("passes", "reversal_updates", &B::reversal_updates, at_least(0), "for this many consecutive ticks"),
      real("passes", "undo_turn_window_s", &B::undo_turn_window_s, "s", nonnegative(),
           "a turn is undone if the hand goes on the old way within this much path (0: final)"),
  };
  return t;
}

const std::vector<Entry<ForceFilterParams>>& force_filter_fields() {
  using B = ForceFilterParams;
  static const std::vector<Entry<B>> t = {
      choice("force_filter", "kind", &B::kind,
             {option("none", ForceFilter::None, "the paper: F_h used as read"),
              option("first_order", ForceFilter::FirstOrder, "first-order low-pass at cutoff_hz"),
              option("ewma", ForceFilter::Ewma, "the prototype: soft deadband, then an EWMA")},
             "how the tick low-passes the F/T reading"),
      real("force_filter", "cutoff_hz", &B::cutoff_hz, "Hz", positive(), "first_order: cut-off"),
      real("force_filter", "ewma_time_constant_s", &B::ewma_time_constant_s, "s", positive(), "ewma: time constant"),
      real("force_filter", "deadband_N", &B::deadband_N, "N", nonnegative(), "ewma: abs(f) < d maps to max(0, 2 abs(f) - d)"),
  };
  return t;
}

const std::vector<Entry<ForceLimitParams>>& force_limit_fields() {
  using B = ForceLimitParams;
  static const std::vector<Entry<B>> t = {
      boolean("force_limit", "enabled", &B::enabled, "bound U_p and its cancelling term"),
      real("force_limit", "limit_N", &B::limit_N, "N", positive(), "the bound, a therapist's scale of hands-on guidance"),
      real("force_limit", "knee_fraction", &B::knee_fraction, "1", open(0, 1), "identity below knee x limit, tanh above"),
      real("force_limit", "give_way_time_s", &B::give_way_time_s, "s", positive(),
           "decay time of the cancellation gain while the limit is pushed"),
      real("force_limit", "recover_time_s", &B::recover_time_s, "s", positive(), "its recovery time"),
  };
  return t;
}

const std::vector<Entry<EndParams>>& ends_fields() {
  using B = EndParams;
  static const std::vector<Entry<B>> t = {
      real("ends", "still_speed_m_s", &B::still_speed_m_s, "m/s", nonnegative(), "the hand counts as still below this"),
      real("ends", "dwell_s", &B::dwell_s, "s", nonnegative(), "stillness before the reference leads"),
      real("ends", "slow_fraction", &B::slow_fraction, "1", closed(0, 1), "slow part: abs(gamma') below this x its peak"),
      real("ends", "lead_rate", &B::lead_rate, "1", positive(), "s of path per s the lead grows and shrinks"),
      real("ends", "lead_max_s", &B::lead_max_s, "s", nonnegative(), "largest lead (0: off)"),
      real("ends", "stall_time_s", &B::stall_time_s, "s", positive(), "stalled: no progress for this long"),
      real("ends", "stall_progress", &B::stall_progress, "1", open(0, 1), "progress that counts (fraction of the exercise)"),
  };
  return t;
}

const std::vector<Entry<ReferenceParams>>& reference_fields() {
  using B = ReferenceParams;
  static const std::vector<Entry<B>> t = {
      choice("reference", "lookup", &B::lookup,
             {option("projection", ReferenceLookup::Projection, "the paper: Eqs. (48)-(49) on the spline"),
              option("nearest_sample", ReferenceLookup::NearestSample, "the prototype: the nearest recorded sample")},
             "where x_ref, xd_ref come from"),
      choice("reference", "turn_rule", &B::turn_rule,
             {option("path", PassTurnRule::Path, "rgc's PassTracker on s*"),
              option("x_coordinate", PassTurnRule::XCoordinate, "the prototype: the TCP's x reaches an end's x")},
             "what turns a pass"),
  };
  return t;
}

template <class B>
void append(std::vector<ParamField>& out, const std::vector<Entry<B>>& table) {
  for (const Entry<B>& e : table) out.push_back(e.info);
}

}  // namespace

const std::vector<ParamField>& controller_parameter_fields() {
  static const std::vector<ParamField> all = [] {
    std::vector<ParamField> out;
    append(out, top_fields());
    append(out, admittance_fields());
    append(out, gain_fields());
    append(out, gain_scale_fields());
    append(out, estimator_fields());
    append(out, allocation_fields());
    append(out, rollout_fields());
    append(out, baseline_fields());
    append(out, passes_fields());
    append(out, force_filter_fields());
    append(out, force_limit_fields());
    append(out, ends_fields());
    append(out, reference_fields());
    return out;
  }();
  return all;
}

std::string param_choice_name(const std::string& block, const std::string& name, int value) {
  for (const ParamField& f : controller_parameter_fields()) {
    if (f.block != block || f.name != name) continue;
    for (const ParamChoice& c : f.choices) {
      if (c.value == value) return c.name;
    }
  }
  return "";
}

int param_choice_value(const std::string& block, const std::string& name, const std::string& choice_name) {
  for (const ParamField& f : controller_parameter_fields()) {
    if (f.block != block || f.name != name) continue;
    for (const ParamChoice& c : f.choices) {
      if (c.name == choice_name) return c.value;
    }
  }
  return -1;
}

// ---------------------------------------------------------------------------------------------
// validate(): the table's checks (and, where a block has them, checks relating several fields).

namespace detail {
void check_fields(const ControllerParams& p) { run_checks(p, top_fields(), ""); }
void check_fields(const AdmittanceParams& p) { run_checks(p, admittance_fields(), "admittance"); }
void check_fields(const AllocationParams& p) { run_checks(p, allocation_fields(), "allocation"); }
void check_fields(const EstimatorParams& p) { run_checks(p, estimator_fields(), "estimator"); }
void check_fields(const PassOptions& p) { run_checks(p, passes_fields(), "passes"); }
void check_fields(const ReferenceParams& p) { run_checks(p, reference_fields(), "reference"); }
}  // namespace detail

void GainParams::validate() const {
  run_checks(*this, gain_fields(), "gains");
  for (const ParamChoice& m : mode_choices()) {
    run_checks(scale(static_cast<ControlMode>(m.value)), gain_scale_fields(), "gains.scale." + m.name);
  }
}

void RolloutParams::validate() const { run_checks(*this, rollout_fields(), "rollout"); }
void BaselineParams::validate() const { run_checks(*this, baseline_fields(), "baseline"); }
void ForceFilterParams::validate() const { run_checks(*this, force_filter_fields(), "force_filter"); }
void ForceLimitParams::validate() const { run_checks(*this, force_limit_fields(), "force_limit"); }
void EndParams::validate() const { run_checks(*this, ends_fields(), "ends"); }


}  // namespace rgc
