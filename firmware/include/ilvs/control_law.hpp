// The visual-servoing control law with a selectable compensation term.
//
//   e = s − s*                        visual error [px]
//   ε = L̂⁺ e                          (paper eq. 7, input of the regression)
//   v = −λ L̂⁺ e + ρ̂(ε) = −λ ε + ρ̂(ε)  (paper eq. 5; with ρ̂ = 0 it is plain IBVS, eq. 1)
// with ρ̂ chosen by CompensationMode:
//   kNone      ρ̂ = 0
//   kGmr       ρ̂ = r_GMR(ε)                                (paper eq. 8, gmr.hpp)
//   kIntegral  ρ̂ = −k_i ∫ ε dt                              (classic PI baseline)
//   kKalman    ρ̂ = −d̂, d̂ the Kalman estimate of L̂⁺ ∂e/∂t   (paper eq. 4 with an estimated ∂e/∂t;
//                                                            Chaumette & Santos 1993)
//   kIlvsPlus  ρ̂ = −((1 − t) d̂_f + t d̂_s) − κ sat(ε) − u κ_u sat_u(ε),
//              t = w(x)·[τ(x) ≥ ½]·[lag test], x = (ε, Δ), u = 1 within T_u of a step with t < 1,
//              else 1 − t
//                                                                           (ILVS+, below)
// L̂⁺ is the constant table of the model (its value at s*, Z*), never recomputed here.
//
// ILVS+: the paper's ρ̂(ε) cannot know the belt's speed (at steady state ε → 0 at every speed), and
// a Kalman estimate of the target's motion trades precision for responsiveness through its process
// noise q. ILVS+ runs two of the filters below on the same ε and camera motion (M v, below: the
// command through L̂⁺ L(s, Z*), not v alone as kKalman has it): a fast one (d̂_f: follows
// a speed change within a few frames, noisy) and a slow one (d̂_s, a much smaller q: precise at a
// constant speed, lags a change), and feeds one of them forward, chosen by a learned trust in the
// slow one: a GMR (gmr.hpp) trained over the whole envelope (model_export) on states labelled with
// which estimate the simulation's truth found closer, τ(x) from the regression input x = (ε, Δ),
// Δ = d̂_f − d̂_s; the slow one is used where τ ≥ ½ (where the filters agree), the fast one where
// they part (a speed change, a start): a learned interacting-multiple-model filter. The GMM's own
// density of x fades the learned trust out: w = 1 inside the training data, 0 far from it (log p(x)
// below the model's fade_zero_log_density), linear between; with w = 0 the law is a Kalman
// feedforward on the fast filter, a safe fallback. While not trusted, the slow filter restarts
// from the fast one (below). κ ε adds feedback beside the paper's λ: a speed step leaves a lag of
// some 40 px that λ = 2 alone takes about 2 s to work off. While the slow filter is not trusted (a
// start, a speed change) κ_u adds more, on ε bounded tighter (sat_u): near s* the lag goes about
// twice as fast, while far from it (a start's transient, where L̂⁺ is least exact) it adds at most
// κ_u × the bound. κ_u stays on for T_u after the slow filter is trusted again: the trust returns
// while the change's lag is still being worked off (the filters agree before ε is small). Over
// T_u after each restart the slow filter's memory lengthens, q = q_s (q_f / q_s)^h with h the share
// of T_u left (1 in the step after the restart, 0 from T_u on): restarted from the fast filter while
// that one settles on a new speed, it would otherwise average the transient in for seconds. The
// lag test distrusts a slow filter whose low-passed Δ has drifted (a slow ramp of the speed, which
// the trust's x, Δ per set, cannot tell from the fast filter's noise): it restarts too.
// |ρ̂ᵢ| ≤ the Kalman limit. The filters' q and r and κ are the model's; κ_u, its hold and the
// bounds are LawConfig's (the regression learned the states all of them produce).
// The sensor (a model trained with them, IlvsPlusTables' flags): a set updates the filters at its
// age (MeasurementDelay: latency no longer shows the camera's own motion as target motion); the
// corner noise σ̂ is estimated (IlvsPlusSensor) and sets r and q (never below the model's) and the
// units of the trust's input x = (ε/√r, Δ/√p_dd,f), so that the trust learned at some noise levels
// holds at others; a set the fast filter did not expect (the surprise test) is not trusted;
// outside the sensor the model was trained on, Status fault bit 7 says so. docs/ilvs_plus.md.
//
// PI anti-windup: each axis of k_i ∫ε is clamped to ±integral_limit, and integration is
// frozen while the output stage is limiting the command and integrating would grow |∫ε|.
//
// Kalman feedforward: per axis i of ε, an independent 2-state filter, state (ε̂ᵢ, d̂ᵢ), model
//   ε̇ = v + d    v: the twist the controller commanded (its limited output of the previous step)
//   ḋ = w        d = L̂⁺ ∂e/∂t, the part of ε's motion the target causes; w white, density q
// predicted every control period dt, updated with the measured ε only in a step where a fresh
// feature set arrived (the law otherwise holds the last set). The commanded v enters the model, so
// the camera's own motion is not taken for target motion and output limiting needs no anti-windup.
// |ρ̂ᵢ| is clamped to `limit`. A filter stage whose result would not be finite (non-finite ε or v)
// is skipped, so the filter state and ρ̂ stay finite; v = −λ ε + ρ̂ is then non-finite through ε and
// the controller's check catches it.
//
// Real-time: computeLaw() and stepKalman() run in the control loop; no allocation. computeLaw()
// returns non-finite values only if its inputs are non-finite; the caller (the controller) checks.
#pragma once

#include "ilvs/gmr.hpp"
#include "ilvs/model.hpp"
#include "ilvs/types.hpp"

namespace ilvs {

// r per axis: the variance of εᵢ when every corner coordinate has independent noise of standard
// deviation `corner_noise_px` [px], through the model's L̂⁺. Returns [m², rad²]. Init/host use.
Twist kalmanMeasurementVariance(const GeometryTables& geometry, Scalar corner_noise_px);

// The default r: kalmanMeasurementVariance(default model, 0.5 px), written out (checked by
// firmware.Kalman.DefaultMeasurementVarianceIsHalfAPixelThroughTheDefaultLplus).
inline Twist defaultKalmanMeasurementVariance() {
  Twist r;
  r << Scalar(3.833e-7), Scalar(3.833e-7), Scalar(4.916e-9),  // [m²]  (σ_ε = 0.62, 0.62, 0.070 mm)
      Scalar(4.370e-5), Scalar(4.370e-5), Scalar(5.916e-7);   // [rad²] (σ_ε = 6.6, 6.6, 0.77 mrad)
  return r;
}

// Noise model and limit of the kKalman filter, per axis of ε. Rationale in docs/firmware.md.
struct KalmanConfig {
  // q: spectral density of ḋ [m²/s³, rad²/s³]. a² T with a = 0.1 m/s² (the belt's 0 → 0.1 m/s ramp
  // over 1 s) and T = 1/30 s (camera period): velocity changes of ~a T per frame are 1σ events.
  Twist process_noise = Twist::Constant(Scalar(3.3e-4));
  // r: variance of the measured ε [m², rad²]; 0.5 px of corner noise through L̂⁺.
  Twist measurement_variance = defaultKalmanMeasurementVariance();
  // P₀ of ε̂ [m², rad²]: ε̂ starts at the first measurement, so its uncertainty is r.
  Twist initial_epsilon_variance = defaultKalmanMeasurementVariance();
  // P₀ of d̂ [m²/s², rad²/s²]: d̂ starts at 0; the belt's top speed 0.1 m/s as 1σ.
  Twist initial_disturbance_variance = Twist::Constant(Scalar(0.01));
  Twist limit = Twist::Constant(Scalar(0.5));  // bound on |ρ̂ᵢ| [m/s, rad/s] (as the PI's integral_limit)
};

struct LawConfig {
  CompensationMode mode = CompensationMode::kNone;
  Scalar lambda = 2;             // λ [1/s]
  Scalar integral_gain = 1;      // k_i [1/s²]; λ²/4 makes the PI loop critically damped
  Twist integral_limit = Twist::Constant(Scalar(0.5));  // bound on |k_i ∫ε| per axis [m/s, rad/s]
  KalmanConfig kalman{};         // kKalman
  KalmanConfig plus_fast{};      // kIlvsPlus: its two filters, from the model (setIlvsPlusFilters())
  KalmanConfig plus_slow{};
  // kIlvsPlus: the ε its κ ε term acts on is bounded to this per axis [m, rad]: κ sharpens the
  // tracking near s*, where ε is a few tenths of a millimetre; far from s* (a start's transient) the
  // paper's λ ε alone drives, as in every other mode.
  Twist plus_error_bound = (Twist() << Scalar(0.003), Scalar(0.003), Scalar(0.003), Scalar(0.03), Scalar(0.03),
                            Scalar(0.03)).finished();
  // kIlvsPlus: κ_u [1/s], the feedback added while the slow filter is not trusted, on ε bounded to
  // plus_untrusted_bound per axis [m, rad]. Measured over the envelope (docs/ilvs_plus.md): κ_u = 2
  // on ±1 mm, ±10 mrad took the speed steps recovered within 1.5 s from 10 to 20 of 25 and lost no
  // start more; 3 on the full ±3 mm lost 4 starts more.
  Scalar plus_untrusted_gain = 2;
  Twist plus_untrusted_bound = (Twist() << Scalar(0.001), Scalar(0.001), Scalar(0.001), Scalar(0.01), Scalar(0.01),
                                Scalar(0.01)).finished();
  // kIlvsPlus: T_u [s], how long κ_u stays on after the last step whose slow filter was not fully
  // trusted (t < 1). 0: only while t < 1 (weighted 1 − t). Measured (docs/ilvs_plus.md): 1 s took the
  // reduced check's speed step from 1.56 s to 0.86 s below 1 px, the trust having returned at ~30 px.
  // Also how long the slow filter's memory takes to lengthen after a restart (below).
  Scalar plus_untrusted_hold_s = 1;
  // kIlvsPlus: ln(q_f / q_s) per axis, in [0, 60], the slow filter's q over T_u after a restart
  // (setIlvsPlusFilters(); 0: the slow filter keeps q_s throughout).
  Twist plus_slow_log_q_ratio = Twist::Zero();
  // kIlvsPlus: the lag test. Δ low-passed with time constant T_lag [s]; a set whose low-passed
  // Δᵢ exceeds g_lag √p_dd,f,ᵢ on a translation axis (p_dd,f: the fast filter's own variance of d̂)
  // does not trust the slow filter (t = 0: it restarts, and the low-pass with it). A slow ramp
  // moves d̂_s away from d̂_f by less than the fast filter's noise per set, too little for the
  // trust's x to show, but for seconds; low-passed, the lag stands out. With 30 Hz sets a 1 s
  // low-pass passes √(h / 2T) ≈ 0.13 of the fast filter's white noise: g_lag = 0.25 is about 2σ of
  // it at the r the filters assume (0.5 px of corner noise), about 3σ at the envelope's 0.3 px.
  // Translation only: the belt moves the target along it, while the rotation estimates wander
  // about twice as much (4 points couple v_x with ω_y, v_y with ω_x) and showed no ramp's lag.
  // g_lag = 0: no lag test. Measured (docs/ilvs_plus.md).
  Scalar plus_lag_filter_s = 1;
  Scalar plus_lag_gate = Scalar(0.25);
  // kIlvsPlus: the surprise test, g_s: a set whose fast-filter innovation exceeds g_s σ of its
  // prediction on a translation axis does not trust the slow filter (0: no test).
  Scalar plus_surprise_gate = 4;

  // kIlvsPlus: the sensor (IlvsPlusSensor). r₁ and 1/√r₁ per axis: ε's variance for 1 px² of
  // corner noise (setIlvsPlusFilters()). The noise estimate's low-pass T_σ [s] and its range [px].
  Twist plus_unit_measurement_variance = Twist::Ones();
  Twist plus_unit_inverse_std = Twist::Ones();
  Scalar plus_model_noise_var_px2 = Scalar(0.25);  // σ₀²: the model's r over r₁, averaged over the axes
  Scalar plus_desired_area_px = 0;                  // A*: the tag's image area at s* (IlvsPlusCameraModel)
  Scalar plus_noise_filter_s = 2;
  Scalar plus_noise_min_px = Scalar(0.05);
  Scalar plus_noise_max_px = 5;
  // kIlvsPlus: σ_κ [px]: above this estimated corner noise, κ and κ_u fall as (σ_κ / σ̂)² (they pass
  // the noise on to the command); 0: never.
  Scalar plus_gain_noise_px = Scalar(0.5);
  // kIlvsPlus: the age taken for a set whose camera time is not on the controller's clock [s].
  Scalar plus_assumed_latency_s = 0;
};

// Sets the two ILVS+ filters of `config` from a model's tables: the kKalman defaults with the
// model's q (fast, slow) and r, ln(q_f / q_s), and r₁, ε's variance per px² of corner noise through
// the model's L̂⁺ (the sensor estimate's unit, IlvsPlusSensor).
void setIlvsPlusFilters(const GeometryTables& geometry, const IlvsPlusTables& tables, LawConfig& config);

// ILVS+'s fade weight for the GMM's log-density of its input (model.hpp, IlvsPlusTables).
Scalar ilvsPlusFade(const IlvsPlusTables& tables, Scalar log_density);

// The filters and gain ILVS+ samples are recorded behind unless told otherwise (model_export copies
// them into the model): fast = the kKalman filter (its q and r: 3 × its q lost the tag in start
// transients); slow = the kKalman q / 10⁶: at a constant belt speed under 0.3 px of corner noise its
// estimate's wander left ~0.2 px at slow belts with q / 10⁵, ~0.1 px with q / 10⁶ (its memory starts
// T_u after a restart, so a longer one no longer lags a speed change); κ = 1/s. The fade is left unset
// (no regression yet). Measured: docs/ilvs_plus.md.
IlvsPlusTables defaultIlvsPlusFilters();

// The 6 filters of kKalman. P = [[p_ee, p_ed], [p_ed, p_dd]] per axis: stored as its 3 distinct
// entries, so it is symmetric by construction.
struct KalmanState {
  bool started = false;                  // false: the next step (re)starts from the measured ε
  Twist epsilon = Twist::Zero();         // ε̂ [m, rad]
  Twist disturbance = Twist::Zero();     // d̂ [m/s, rad/s]
  Twist p_ee = Twist::Zero();            // var ε̂ [m², rad²]
  Twist p_ed = Twist::Zero();            // cov(ε̂, d̂) [m²/s, rad²/s]
  Twist p_dd = Twist::Zero();            // var d̂ [m²/s², rad²/s²]
};

// ILVS+'s trust, evaluated once per feature set and held until the next. A set's work is split over
// two steps so that neither carries all of it: its own step updates the filters (and computes M,
// below) with the trust held from the previous set; the next step evaluates the trust GMR on the
// set's x = (ε, Δ) (which does not change between sets: ε from the held set, d̂ only in an update).
// A set that arrives while the previous one's trust is still pending (sets at every step) is
// evaluated in its own step.
struct IlvsPlusTrustCache {
  bool pending = false;  // a set arrived whose trust is not evaluated yet
  GmrStatus status = GmrStatus::kOk;
  Scalar trust = 0;  // τ(x), clamped to [0, 1]
  Scalar fade = 0;   // w(x)
  Scalar untrusted_left_s = 0;  // κ_u's time left after the last step with t < 1 (LawConfig::plus_untrusted_hold_s)
  Scalar slow_restart_left_s = 0;  // the slow filter's q schedule: T_u left after its last restart
  Twist lag = Twist::Zero();  // Δ low-passed over LawConfig::plus_lag_filter_s, from 0 at each restart
  bool lagging = false;       // the held set's lag test failed
  bool surprised = false;     // the held set failed the surprise test (LawConfig::plus_surprise_gate)
  Eigen::Matrix<Scalar, kIlvsPlusInputDim, 1> input = Eigen::Matrix<Scalar, kIlvsPlusInputDim, 1>::Zero();  // x of the held set
  Scalar input_noise_var_px2 = 0;  // the held set's step: the noise its filters assumed [px²]
  Twist input_p_dd = Twist::Ones();  // and the fast filter's p_dd (x's units)
};

// ILVS+'s filters predict ε̇ = M v + d, M = L̂⁺ L(s, Z*): how the camera's twist v moves ε at the
// held feature set s (M = I at s*). L's translation columns x and y do not depend on s at a fixed
// depth, so M's first two columns are those of L̂⁺ L(s*, Z*) = I; the other four are computed at
// each set, in its own step (and in the step that starts the filters).
//
// The depth: a point's translation columns of L scale with 1/Z, its rotation columns do not depend on
// it, so with every corner at a depth Ẑ, L̂⁺ L(s, Ẑ) is M* (at Z*) with its translation columns times
// k = Z*/Ẑ. Ẑ from the tag's image area A (shoelace formula over the 4 corners): A ∝ 1/Z², so
// k = √(A / A*) (A* at s*; a tilt of 8° shrinks A by 1 %). With Z* for Z, a start 5 cm above Z*
// (9 cm) showed the camera's own translation as target motion, ω_y included (the 4 points couple v_x
// with ω_y), which the slow filter then held for seconds.
struct IlvsPlusCameraModel {
  Scalar columns[kTwistDim - 2][kTwistDim] = {};  // M*'s columns 2..5 (v_z, ω_x, ω_y, ω_z)
  Scalar depth_ratio = 1;                          // k = Z*/Ẑ
};

// ILVS+'s camera motion in ε, summed: U(t) = ∫ M v dt from the filters' start, one entry per control
// step for the last kIlvsPlusMotionSteps steps, so that U(t) − U(t − age) is how far the camera's own
// motion moved ε since a set was taken (its age: MeasurementDelay). 64 steps: 128 ms at 500 Hz (the
// envelope's 100 ms of latency and half an exposure); an older set's age is clamped to it.
inline constexpr int kIlvsPlusMotionSteps = 64;
struct IlvsPlusMotionHistory {
  Twist total = Twist::Zero();          // U(now)
  Twist sums[kIlvsPlusMotionSteps] = {};  // U at the last steps, a ring; sums[newest] = U(now)
  int newest = 0;
  int filled = 0;  // steps recorded since the start (saturates at kIlvsPlusMotionSteps)
};

// ILVS+'s estimate of its sensor, per feature set. The corner noise σ̂² [px²] from how ε moves between
// sets beyond what the camera's own motion explains: per set k, at its capture time t_k (its camera
// time; the arrival less its age), w_k = (ε_k − ε_{k−1} − (U(t_k) − U(t_{k−1}))) / (t_k − t_{k−1})
// is the target's motion d plus the noise's difference over the period, so w_k − w_{k−1} has no d (at
// a constant speed) and variance σ² r₁ (2/T_k² + 2/T_{k−1}² + 2/(T_k T_{k−1})) per axis (independent
// noise n_k: n_k/T_k − n_{k−1}(1/T_k + 1/T_{k−1}) + n_{k−2}/T_{k−1}). Its squares over r₁ and that
// factor, averaged over the six axes, each at most 4 σ̂² (a speed step's acceleration shows in a
// second difference too: capped, a few such sets do not double σ̂), averaged (the model's r as the first
// sample) until T_σ's share of a period is the larger weight, then low-passed over T_σ, while the loop tracks
// (every |εᵢ| within LawConfig::plus_error_bound + 4 σ̂ √r₁ᵢ: a start's transient moves ε in ways
// M v does not model). Model-free: the filters' own innovations depend on their q and on the age. The filters' r
// is σ̂² r₁. The camera's period from consecutive camera times, low-passed over 8 sets.
struct IlvsPlusSensor {
  bool started = false;         // false: σ̂² starts at the model's r (over r₁)
  Scalar noise_var_px2 = 0;     // σ̂² [px²]
  Scalar noise_px = 0;          // σ̂ [px], at the last set
  int history = 0;              // consecutive sets in the difference history (0..2)
  std::uint32_t samples = 0;    // σ̂² samples so far
  Twist last_epsilon = Twist::Zero();   // ε_{k−1}
  Twist last_moved = Twist::Zero();     // U(t_{k−1})
  Twist last_rate = Twist::Zero();      // w_{k−1}
  Scalar last_interval_s = 0;           // T_{k−1}
  Scalar period_s = 0;          // 0: fewer than two sets seen
  Scalar latency_s = 0;         // the held set's age when it arrived
  std::uint16_t last_camera_time_ms = 0;
  bool have_camera_time = false;
  bool outside = false;         // σ̂, the age or the period outside the model's sensor (IlvsPlusTables)
};

struct LawState {
  Twist integral = Twist::Zero();  // ∫ ε dt [m·s, rad·s]
  KalmanState kalman{};            // kKalman's filter, and ILVS+'s fast one
  KalmanState slow{};              // ILVS+'s slow filter
  IlvsPlusTrustCache trust{};      // ILVS+
  IlvsPlusCameraModel camera{};    // ILVS+
  IlvsPlusMotionHistory motion{};  // ILVS+
  IlvsPlusSensor sensor{};         // ILVS+: kept over restarts (the sensor does not change with servoing)

  // Servoing starts over: a zero integral, the filters restart from the next measured ε (their
  // other fields are set then; M is computed in that step), no trust until the first set's is
  // evaluated. Equivalent to LawState{}, without zeroing ~100 values in the step that starts servoing.
  void restart() {
    integral.setZero();
    kalman.started = false;
    slow.started = false;
    trust.pending = false;
    trust.status = GmrStatus::kOk;
    trust.trust = 0;
    trust.fade = 0;
    trust.untrusted_left_s = 0;
    trust.slow_restart_left_s = 0;
    trust.lag.setZero();
    trust.lagging = false;
    trust.surprised = false;
    motion.total.setZero();
    motion.filled = 0;
  }
};

struct LawOutput {
  FeatureVector error_px = FeatureVector::Zero();  // e
  Twist epsilon = Twist::Zero();                   // ε
  Twist compensation = Twist::Zero();              // ρ̂(ε)
  Twist velocity = Twist::Zero();                  // v before the output stage
  GmrStatus gmr_status = GmrStatus::kOk;
  // kKalman and kIlvsPlus: the filters' estimates d̂ of the target's motion (kKalman: the fast one
  // only); kIlvsPlus: the learned trust τ in the slow one and its fade weight w (left as they were in
  // other modes).
  Twist fast_motion = Twist::Zero();
  Twist slow_motion = Twist::Zero();
  Scalar trust = 0;
  Scalar fade = 0;
  Scalar slow_weight = 0;  // kIlvsPlus: t, the weight of the slow filter's estimate fed forward
  // kIlvsPlus: the trust's input x of the held set (as the GMR sees it: raw or normalized; written
  // in the step that evaluates it, `trust_evaluated`) and the sensor estimate (IlvsPlusSensor): σ̂
  // [px], the held set's age at arrival and the camera's period [s].
  bool trust_evaluated = false;
  Eigen::Matrix<Scalar, kIlvsPlusInputDim, 1> trust_input = Eigen::Matrix<Scalar, kIlvsPlusInputDim, 1>::Zero();
  Scalar noise_px = 0;
  Scalar latency_s = 0;
  Scalar period_s = 0;
  bool sensor_outside = false;
  bool slow_settling = false;  // kIlvsPlus: within T_u of the slow filter's last restart (its q schedule)
};

// When the held feature set was taken, as the controller knows it (kIlvsPlus uses it).
struct SetTiming {
  std::uint16_t camera_time_ms = 0;  // the set's camera time (modulo 4096 ms)
  Scalar age_s = 0;                  // at its arrival: the controller's time − the camera time [s]
  bool age_known = false;            // the camera's clock is the controller's (bus-synchronous, in-process)
};

// A measurement used `age_s` after it was taken, the camera's own motion having moved ε by `moved`
// (∫ u dt over that age) meanwhile.
struct MeasurementDelay {
  Scalar age_s = 0;
  Twist moved = Twist::Zero();
};


// One control period of the kKalman filters. Not started: starts at ε̂ = ε, d̂ = 0, P = P₀ (if ε is
// finite). Otherwise predicts over dt [s] with `camera_motion` u [m/s, rad/s], the rate of ε that
// the twist commanded for the period that just ended caused (kKalman: u = v; ILVS+: u = M v,
// IlvsPlusCameraModel), and, if `fresh`, updates with the measured `epsilon` [m, rad].
void stepKalman(const KalmanConfig& config, KalmanState& state, const Twist& epsilon, const Twist& camera_motion,
                Scalar dt, bool fresh);
// The same with the process noise q given here instead of config's (ILVS+'s slow filter).
void stepKalman(const KalmanConfig& config, const Twist& process_noise, KalmanState& state, const Twist& epsilon,
                const Twist& camera_motion, Scalar dt, bool fresh);
// The same with q and r given here and a measurement taken `delay.age_s` before this step (ILVS+:
// the sets' latency). With age 0 it is the update above. Model: ε measured at t − a is
// ε(t) − moved − a d(t) (d constant over a), so H = [1, −a] on (ε̂, d̂). `surprise`, if given and
// the set updated the filter: the largest ν²/S over the translation axes (ν the innovation, S its
// predicted variance), else left as it was.
void stepKalman(const KalmanConfig& config, const Twist& process_noise, const Twist& measurement_variance,
                KalmanState& state, const Twist& epsilon, const Twist& camera_motion, Scalar dt, bool fresh,
                const MeasurementDelay& delay, Scalar* surprise = nullptr);

// One evaluation of the law for features s, updating the PI or Kalman state over dt [s].
// `output_limited` says whether the output stage limited the previous command (anti-windup).
// `fresh_features`: s is a set that arrived in this step (not a held one); `previous_command`: the
// limited twist commanded in the previous step [m/s, rad/s]. Only kKalman and kIlvsPlus use these
// two; their defaults (a fresh set every call, a camera at rest) suit the other modes' callers.
// `model`: its geometry (s*, L̂⁺), its GMR (kGmr) and its ILVS+ tables (kIlvsPlus).
// computeLawInto() writes every field of `out` its mode uses (the controller's own, fresh each
// step, so no temporary is zeroed and copied in the control loop); computeLaw() returns a fresh one.
// `timing`: when the held set was taken (kIlvsPlus; its default: a set of age 0, camera time 0).
void computeLawInto(const FeatureVector& s_px, const ModelView& model, const LawConfig& config, LawState& state,
                    Scalar dt, bool output_limited, bool fresh_features, const Twist& previous_command, LawOutput& out,
                    const SetTiming& timing = SetTiming{});
inline LawOutput computeLaw(const FeatureVector& s_px, const ModelView& model, const LawConfig& config,
                            LawState& state, Scalar dt, bool output_limited, bool fresh_features = true,
                            const Twist& previous_command = Twist::Zero(), const SetTiming& timing = SetTiming{}) {
  LawOutput out;
  computeLawInto(s_px, model, config, state, dt, output_limited, fresh_features, previous_command, out, timing);
  return out;
}

}  // namespace ilvs
