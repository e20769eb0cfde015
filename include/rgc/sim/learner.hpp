#pragma once
/// \file sim/learner.hpp
/// The simulated participant (DESIGN.md "The simulated learner"; every equation and parameter value
/// with its reason: docs/learner.md).
///
/// What it can know is the point. Its only inputs are
///   - the TCP position x [m] and velocity xd [m/s] in `base` (its hand is attached to the TCP),
///   - the interaction force F_h [N] it feels (see the sign convention below),
///   - what it hears: utterances (onset [s], duration [s], text) together with its OWN reading of the
///     text as an intended force profile (the caller computes that reading with the language
///     layer's phrase-to-force model and the learner's own random generator).
/// It never sees U_p, U_v, P_hat, V_hat, A_p, A_v or any other controller quantity, and this class
/// has no API that could take them.
///
/// Sign convention: F_h is the force the HUMAN applies TO THE ROBOT at the TCP, expressed in
/// `base`, the quantity a wrist F/T sensor measures and the one that enters the admittance
/// M xdd + B xd = U_p + F_h (Eq. 2). The robot's push on the hand is therefore -F_h.
///
/// Model (docs/learner.md, Eqs. L1-L12):
///   x_mem(t)    remembered out-and-back path, R repetitions, at the learner's tempo      (L1)
///   x_int       = x_mem + b + w + o, the intended hand position                         (L2)
///   xd_int      = xd_mem + do/dt                                                          (L3)
///   F_h         = sat( K(P) (x_int - x) + D(P) (xd_int - xd) + F_verbal + F_tremor )     (L4)
///   b: personal spatial bias, w: Ornstein-Uhlenbeck drift, o: re-planned offset (the compliant arm
///   goes with the robot's push, any arm goes with its own voluntary push, both forgotten slowly).
#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "rgc/types.hpp"

namespace rgc {

/// Which model of a participant the learner runs (docs/learner.md).
enum class LearnerModel : std::uint8_t {
  Guided = 0,  ///< G1-G12: partial, learned path belief; progress tied to the hand; leans on guidance
  Memory = 1,  ///< L1-L11: replays the remembered pass at its own tempo (the first model)
};

/// Maximum number of knots of the guided learner's path belief (fixed storage, no allocation).
constexpr int kMaxBeliefKnots = 32;

/// Per-participant parameters of the simulated learner. Defaults are the population means of
/// docs/learner.md (python: rgc.sim.population); every value's reason is given there. Fields marked
/// [memory] are used only by LearnerModel::Memory, [guided] only by LearnerModel::Guided; the others
/// by both.
struct LearnerParams {
  LearnerModel model = LearnerModel::Guided;  ///< which model runs
  // --- the exercise from memory
  Vec3 bias_m = Vec3::Zero();   ///< [m] b: constant offset of the remembered path, base frame; |b| <= 0.1
  double tempo = 1.0;           ///< [-] time scaling of the remembered path (> 1: faster); in [0.25, 4]
  double drift_sd_m = 0.008;    ///< [m] stationary standard deviation of the OU drift w, per axis; [0, 0.1]
  double drift_tau_s = 3.0;     ///< [s] correlation time of the OU drift; > 0
  // --- arm impedance, interpolated geometrically in P in [0, 1]
  double stiffness_compliant_N_per_m = 150.0;  ///< [N/m] K at P = 1 (relaxed arm during movement)
  double stiffness_stiff_N_per_m = 700.0;      ///< [N/m] K at P = 0 (co-contracted arm); >= compliant
  double damping_compliant_Ns_per_m = 8.0;     ///< [N s/m] D at P = 1; >= 0
  double damping_stiff_Ns_per_m = 25.0;        ///< [N s/m] D at P = 0; >= damping_compliant
  // --- re-planning of the intention
  double yield_tau_s = 0.5;       ///< [s] time constant with which a compliant arm (P = 1) accepts a push
  double yield_speed_mps = 0.02;  ///< [m/s] v0: below this intended speed it yields along its path too
  double voluntary_tau_s = 0.1;   ///< [s] time constant with which its intention follows its own verbal push
  double voluntary_force_N = 0.5; ///< [N] f0: verbal force at which that following is half on
  double forget_tau_s = 5.0;      ///< [s] a re-planned offset fades back to the remembered path; > 0
  // --- what it hears
  double reaction_delay_s = 0.4;  ///< [s] from the END of an utterance to the start of acting on it; [0, 3]
  /// [-] scale of its reading of an instruction when V = 1; (0, 3]. 0.1: the value every simulated
  /// participant runs (the population takes it from here; docs/learner.md, "Parameters changed after
  /// seeing results": the corpus's isometric pushes turned into motion of a transparent admittance).
  double verbal_gain = 0.1;
  double verbal_residual = 0.1;   ///< [-] fraction of its reading it still acts on when V = 0; [0, 1]
  // --- limits and noise
  double force_max_N = 30.0;        ///< [N] largest force magnitude it applies; (0, 200]
  double tremor_rms_N = 0.15;       ///< [N] RMS per axis of physiological tremor; [0, 5]
  double tremor_freq_hz = 10.0;     ///< [Hz] centre frequency of the tremor; (0, 50]
  double tremor_damping = 0.3;      ///< [-] damping ratio of the tremor resonance; (0, 1)
  // --- [guided] path belief (G1, G2)
  int memory_knots = 8;             ///< [-] knots of its belief of one pass (coarse: blurred); [3, kMaxBeliefKnots]
  std::uint64_t memory_seed = 0;    ///< seed of its memory errors (per participant, not per trial)
  double memory_sd_m = 0.015;       ///< [m] sd per axis of each knot's error, and its initial own uncertainty; [0, 0.1]
  double accuracy_m = 0.01;         ///< [m] sigma_a: the belief uncertainty at which it is half confident; > 0
  double proprio_sd_m = 0.01;       ///< [m] sigma_p: proprioceptive acuity of where its hand is taken; > 0
  double learn_tau_s = 1.0;         ///< [s] guided time per independent observation of the path; > 0
  double generalization_m = 0.06;   ///< [m] arc-length width over which what it learns at one place spreads; > 0
  double trust_resistant = 0.1;     ///< [-] weight a P = 0 learner gives guidance (P = 1: 1); [0, 1]
  // --- [guided] progress and pace (G3, G4)
  double lead_max_m = 0.03;         ///< [m] its intention runs at most this far ahead of the hand along the path
  double lag_max_m = 0.03;          ///< [m] at P = 0 its intention stays at most this far behind a hand pulled ahead
  double end_tolerance_m = 0.02;    ///< [m] it turns when its hand is this close (arc length) to an end of its belief
  double pace_resistant = 0.6;      ///< [-] own pace of a P = 0 learner relative to P = 1 (hesitant); (0, 1]
  // --- [guided] effort (G6, G7)
  double slack_tau_s = 10.0;        ///< [s] own drive decays with this time constant while guidance carries it (P = 1)
  double effort_tau_s = 1.0;        ///< [s] own drive recovers with this time constant when it falls behind its pace
  double effort_min = 0.2;          ///< [-] floor of the own drive u; (0, 1]
  double sustain_force_N = 10.0;    ///< [N] force it holds without giving in; > 0
  double fatigue_tau_s = 2.0;       ///< [s] time constant of giving in while its force exceeds sustain_force_N
  double recover_tau_s = 10.0;      ///< [s] time constant of recovering its full impedance
  double give_min = 0.1;            ///< [-] floor of the impedance scale e; (0, 1]
  // --- [guided] what it hears (G8)
  double instruction_m_per_Ns = 0.00565;  ///< [m/(N s)] distance an instruction asks per N s of its reading's impulse
  double instruction_timeout_s = 3.0;     ///< [s] it stops acting on an instruction not done by then; > 0
  // --- [guided] its own hand when nothing touches it (verbal_only, G11)
  double hand_mass_kg = 1.5;        ///< [kg] effective endpoint mass of the arm; > 0

  /// \throws ConfigError naming the field, its value and the allowed range.
  void validate() const;
};

/// The exercise as the learner remembers it: one forward pass sampled at increasing times, performed
/// out (forward) and back (reversed) `repetitions` times. Positions in `base` [m].
struct MemoryPath {
  std::vector<double> t_s;       ///< (K) strictly increasing sample times [s]; shifted so t_s[0] = 0
  Eigen::MatrixX3d position_m;   ///< (K x 3) positions [m], base frame
  int repetitions = 3;           ///< R >= 1 out-and-back repetitions

  /// \throws InvalidArgument naming the field (fewer than 2 samples, size mismatch, non-finite,
  /// times not strictly increasing, repetitions < 1).
  void validate() const;
};

/// Fixed capacities of the utterance ring (allocated once at construction).
struct LearnerCapacity {
  int utterances = 16;               ///< utterances held at once; the oldest is overwritten when full
  int samples_per_utterance = 2048;  ///< longest reading kept [samples]; longer readings are cut
  /// \throws ConfigError naming the field.
  void validate() const;
};

/// Result of `SimulatedLearner::hear`.
enum class HearStatus {
  Accepted,           ///< stored in full
  AcceptedTruncated,  ///< stored, but the profile or the text was cut to the ring's capacity
  Invalid,            ///< rejected: non-finite values, dt <= 0, duration < 0 or an empty profile
};

/// One heard utterance as the learner keeps it (the text only for the record).
struct HeardUtterance {
  double onset_s = 0.0;     ///< [s] when it began, trial time
  double duration_s = 0.0;  ///< [s] how long it lasted
  double act_start_s = 0.0; ///< [s] onset + duration + reaction delay: when acting on it begins
  double dt_s = 0.0;        ///< [s] sample step of the reading
  int samples = 0;          ///< samples of the reading kept
  std::string_view text;    ///< the text as heard (view into the ring; valid until overwritten)
};

/// What one step produced. Diagnostics ride along with the force.
struct LearnerOutput {
  Vec3 F_h = Vec3::Zero();        ///< [N] force the learner applies TO THE ROBOT at the TCP, base frame
  Vec3 x_intent = Vec3::Zero();   ///< [m] x_int, where it means its hand to be
  Vec3 xd_intent = Vec3::Zero();  ///< [m/s] xd_int
  Vec3 x_memory = Vec3::Zero();   ///< [m] x_mem, the remembered path without bias, drift or offset
  Vec3 F_verbal = Vec3::Zero();   ///< [N] the part of F_h that acts on what it heard (before saturation)
  Vec3 F_tremor = Vec3::Zero();   ///< [N] tremor part (before saturation)
  double stiffness_N_per_m = 0.0; ///< [N/m] K(P) in use
  double damping_Ns_per_m = 0.0;  ///< [N s/m] D(P) in use
  double t_s = 0.0;               ///< [s] the learner's time at this step (before advancing by dt)
  int repetition = 0;             ///< completed out-and-back repetitions of its remembered exercise
  bool outward = true;            ///< on the forward pass of its memory
  bool done = false;              ///< it has finished its remembered repetitions and rests at the start
  bool saturated = false;         ///< |F_h| was clamped to force_max_N
  bool input_valid = true;        ///< false if x, xd, F_h or dt was not finite (force set to zero)
  // --- guided model diagnostics (zero for the memory model)
  double progress_m = 0.0;        ///< [m] arc length of the hand's projection on its belief of the pass
  double intent_ahead_m = 0.0;    ///< [m] how far its intention is ahead of the hand along its path (signed)
  double confidence = 0.0;        ///< [-] its confidence at the hand's place on the path (G3)
  double drive = 0.0;             ///< [-] own drive u (G6: slacking)
  double give = 1.0;              ///< [-] impedance scale e (G7: fatigue / giving in)
  double belief_sd_m = 0.0;       ///< [m] its uncertainty of the path at the hand's place
  int direction = 1;              ///< +1 out, -1 back along its belief
  int active_instructions = 0;    ///< instructions it is acting on now
  Vec3 drift_m = Vec3::Zero();    ///< [m] the drift of its belief (G10)
  Vec3 x_hand = Vec3::Zero();     ///< [m] its hand (= x given to step, or its own free hand in step_free)
  Vec3 xd_hand = Vec3::Zero();    ///< [m/s]
};

/// A simulated participant. One instance per trial: the regime (P, V) is fixed at construction and
/// the controller is never told it. `step` is noexcept, allocation-free and deterministic for a seed.
class SimulatedLearner {
 public:
  /// \param params  per-participant parameters (validated)
  /// \param P       physical compliance in [0, 1] (the study uses 0 or 1)
  /// \param V       verbal compliance in [0, 1]
  /// \param path    the exercise it remembers (validated, copied)
  /// \param seed    seed of its drift and tremor
  /// \param capacity sizes of the preallocated utterance ring
  /// \throws ConfigError (params, P, V, capacity) or InvalidArgument (path), naming the field.
  SimulatedLearner(const LearnerParams& params, double P, double V, const MemoryPath& path,
                   std::uint64_t seed, const LearnerCapacity& capacity = {});

  /// It hears an utterance that began at `onset_s` [s] (trial time) and lasted `duration_s` [s],
  /// and reads it as the force profile `profile_N` (N x 3 [N], base frame, sample i at i*dt_s after
  /// it starts acting). It acts on it from onset + duration + reaction_delay on, scaled by its verbal
  /// compliance. Allocation-free (copies into the ring); never throws.
  HearStatus hear(double onset_s, double duration_s, std::string_view text,
                  const Eigen::Ref<const Eigen::Matrix<double, Eigen::Dynamic, 3>>& profile_N,
                  double dt_s) noexcept;

  /// One tick of length dt_s [s]: given the TCP position x_m [m], velocity xd_mps [m/s] and the
  /// interaction force F_h_N [N] it feels (human on robot, base frame; pass the true contact force,
  /// i.e. the F_h the robot received last tick, not a biased sensor reading), returns the force it
  /// applies to the robot during [t, t + dt). noexcept, allocation-free, no clocks, no I/O.
  const LearnerOutput& step(double dt_s, const Vec3& x_m, const Vec3& xd_mps, const Vec3& F_h_N) noexcept;

  /// One tick with its hand free (nothing touches it: the verbal-only condition). The learner moves
  /// its own hand, an arm of mass hand_mass_kg driven by its force (docs/learner.md, G11); F_h of
  /// the output is zero (no contact) and x_hand, xd_hand are where its hand is after the tick.
  /// The hand starts at `place_hand`. noexcept, allocation-free.
  const LearnerOutput& step_free(double dt_s) noexcept;
  /// Where the experimenter places its hand before a free-hand trial [m], at rest.
  void place_hand(const Vec3& x_m) noexcept;

  const LearnerOutput& output() const noexcept { return out_; }  ///< the last step's output
  const LearnerParams& params() const noexcept { return params_; }
  double P() const noexcept { return P_; }  ///< physical compliance of this trial
  double V() const noexcept { return V_; }  ///< verbal compliance of this trial
  double time() const noexcept { return t_; }  ///< [s] time of the next step
  /// Effective gain on its reading of what it heard: verbal_gain * (residual + (1 - residual) V).
  double verbal_gain_effective() const noexcept { return verbal_gain_eff_; }
  /// [s] total length of its remembered exercise at its tempo: 2 R S / tempo.
  double exercise_duration() const noexcept;
  /// Remembered position [m] and velocity [m/s] at trial time t_s (no bias, drift or offset).
  void memory_at(double t_s, Vec3& position_m, Vec3& velocity_mps) const noexcept;
  /// The utterances held in the ring, oldest first (at most capacity.utterances).
  std::vector<HeardUtterance> heard() const;
  /// Utterances overwritten because the ring was full.
  int overwritten() const noexcept { return overwritten_; }

 private:
  struct Slot {
    double onset = 0.0, duration = 0.0, start = 0.0, dt = 0.0;
    int samples = 0;
    std::uint64_t order = 0;  // hearing order; 0 = empty
    int text_len = 0;
  };
  static constexpr int kTextCapacity = 160;  // characters of text kept per utterance (record only)

  void pass_eval(double s, Vec3& p, Vec3& v) const noexcept;  // Hermite on the forward pass
  void memory_eval(double t, Vec3& p, Vec3& v, int& rep, bool& outward, bool& done) const noexcept;
  double normal() noexcept;      // standard normal (Box-Muller on xoshiro256**)
  // The guided model (cpp/sim/guided_learner.cpp).
  void guided_init(std::uint64_t seed);
  void guided_step(double dt, const Vec3& x, const Vec3& xd, const double n_drift[3], const Vec3& F_tr) noexcept;
  void belief_rebuild() noexcept;
  void belief_eval(double s, Vec3& p, Vec3& tangent) const noexcept;
  double belief_project(const Vec3& y, double s_guess, double window) const noexcept;
  Vec3 reading_impulse(int slot) const noexcept;
  Vec3 tremor_step(double dt, const double n_tremor[3]) noexcept;
  std::uint64_t next_u64() noexcept;

  LearnerParams params_;
  double P_, V_;
  double K_, D_;            // [N/m], [N s/m] K(P), D(P)
  double verbal_gain_eff_;  // [-]
  // memory path (forward pass), Hermite slopes
  std::vector<double> s_;
  Eigen::MatrixX3d p_, m_;
  double S_;                // [s] duration of the forward pass
  int R_;
  // state
  double t_ = 0.0;
  bool started_ = false;
  Vec3 w_ = Vec3::Zero();           // [m] OU drift
  Vec3 o_ = Vec3::Zero();           // [m] re-planned offset
  Vec3 F_own_prev_ = Vec3::Zero();  // [N] its own non-impedance force last tick (after saturation)
  std::array<double, 3> tr1_{}, tr2_{};  // tremor AR(2) history
  double tr_dt_ = -1.0, tr_a1_ = 0.0, tr_a2_ = 0.0, tr_sigma_ = 0.0;  // cached for the last dt
  bool tr_white_ = false;
  // rng
  std::array<std::uint64_t, 4> rng_{};
  bool has_spare_ = false;
  double spare_ = 0.0;
  // utterance ring
  int cap_utt_, cap_samples_;
  std::vector<Slot> slots_;
  std::vector<double> profiles_;  // cap_utt_ * cap_samples_ * 3, row-major per slot
  std::vector<char> texts_;       // cap_utt_ * kTextCapacity
  std::uint64_t heard_count_ = 0;
  int overwritten_ = 0;
  LearnerOutput out_;
  // --- guided model state
  struct Instruction {
    std::uint64_t order = 0;  // the slot's hearing order this instruction belongs to (0: none)
    int state = 0;            // 0 pending, 1 active, 2 done
    Vec3 x0 = Vec3::Zero();   // [m] hand when it began acting
    Vec3 dir = Vec3::Zero();  // unit direction
    double distance = 0.0;    // [m] how far it was asked to go
    double began = 0.0;       // [s]
  };
  std::vector<Instruction> instr_;                 // one per ring slot
  int J_ = 0;                                      // knots
  std::array<Vec3, kMaxBeliefKnots> knot_{};       // [m] belief knots (bias and memory error included)
  std::array<double, kMaxBeliefKnots> knot_var_{}; // [m^2] its uncertainty of each knot
  std::vector<Vec3> poly_;                         // belief polyline (rebuilt each tick)
  std::vector<double> poly_s_;                     // [m] cumulative arc length of the polyline
  double L_shown_ = 0.0;                           // [m] arc length of the pass it was shown
  double v_pref_ = 0.0;                            // [m/s] mean speed of the pass it was shown
  double s_hand_ = 0.0, s_int_ = 0.0;              // [m] arc length on its belief
  int dir_ = 1;
  double sdot_lp_ = 0.0;                           // [m/s] the hand's low-passed speed along its belief
  double u_ = 1.0, e_ = 1.0;                       // own drive, impedance scale
  Vec3 w1_ = Vec3::Zero();                         // first stage of the drift filter
  Vec3 xh_ = Vec3::Zero(), vh_ = Vec3::Zero();     // its free hand
  Vec3 x_int_prev_ = Vec3::Zero();
  bool guided_started_ = false;
  bool built_ = false;                             // the polyline has been built
  double belief_moved_ = 0.0;                      // [m] largest knot shift since it was built
  bool free_ = false;                              // this tick is a free-hand tick (step_free)
  double felt_N_ = 0.0;                            // [N] magnitude of the contact force it feels
};

}  // namespace rgc
