#include "ilvs/control_law.hpp"

#include <algorithm>
#include <cmath>

#include "ilvs/interaction.hpp"

namespace ilvs {

namespace {
using PinvMap = Eigen::Map<const Eigen::Matrix<Scalar, kTwistDim, kFeatureDim, Eigen::RowMajor>>;
using Axes = Eigen::Array<Scalar, kTwistDim, 1>;  // per-axis arithmetic of the Kalman filters

// Whether a filter stage's four results are all finite, from their sum: NaN and ±inf propagate
// through a sum (+inf and −inf together give NaN), so no non-finite value is missed, and finite
// values would have to reach ~1e37 to overflow it (far beyond any state of these filters; the
// stage would then be skipped, the safe side). One sum and one test instead of 24 tests.
bool allFinite(const Axes& a, const Axes& b, const Axes& c, const Axes& d) {
  return std::isfinite((a + b + c + d).sum());
}
// M's columns 2..5 at the feature set s (IlvsPlusCameraModel): Σ over the corners of L̂⁺'s two
// columns of the corner times its two rows of L(s, Z*) (interaction.hpp), as plain loops: 192
// multiply-adds, where a general 6 × 8 × 8 × 6 product costs many times that in code and time on
// a core without vector units.
Scalar tagAreaPx(const Scalar* s_px);

void computeCameraModel(const GeometryTables& geometry, Scalar desired_area, const FeatureVector& s_px,
                        IlvsPlusCameraModel& model) {
  // k = Z*/Ẑ = √(A / A*); a degenerate set (A* or A zero: not a tag) keeps Z*.
  const Scalar area = tagAreaPx(s_px.data());
  model.depth_ratio = desired_area > 0 && area > 0 ? std::sqrt(area / desired_area) : Scalar(1);
  for (auto& column : model.columns) {
    for (Scalar& m : column) m = 0;
  }
  for (int corner = 0; corner < kCorners; ++corner) {
    const Eigen::Matrix<Scalar, 2, kTwistDim> rows =
        pointInteractionPx<Scalar>(s_px(2 * corner), s_px(2 * corner + 1), geometry.depth_m, geometry.camera);
    for (int j = 2; j < kTwistDim; ++j) {
      for (int r = 0; r < kTwistDim; ++r) {
        model.columns[j - 2][r] +=
            geometry.lplus[r][2 * corner] * rows(0, j) + geometry.lplus[r][2 * corner + 1] * rows(1, j);
      }
    }
  }
}

// The tag's image area (shoelace formula over the corners in order) [px²].
Scalar tagAreaPx(const Scalar* s_px) {
  Scalar twice = 0;
  for (int i = 0; i < kCorners; ++i) {
    const int j = (i + 1) % kCorners;
    twice += s_px[2 * i] * s_px[2 * j + 1] - s_px[2 * j] * s_px[2 * i + 1];
  }
  return std::abs(twice) / 2;
}

// M v = k (v_x, v_y, 0, 0, 0, 0) + k M*_2 v_z + Σ_{j=3..5} M*_j v_j (IlvsPlusCameraModel).
Twist cameraMotion(const IlvsPlusCameraModel& model, const Twist& v) {
  const Scalar k = model.depth_ratio;
  Twist u;
  u << k * v(0), k * v(1), 0, 0, 0, 0;
  for (int j = 2; j < kTwistDim; ++j) {
    const Scalar vj = j == 2 ? k * v(j) : v(j);
    for (int r = 0; r < kTwistDim; ++r) u(r) += model.columns[j - 2][r] * vj;
  }
  return u;
}
}  // namespace

Twist kalmanMeasurementVariance(const GeometryTables& geometry, Scalar corner_noise_px) {
  // r = σ² Σⱼ (L̂⁺ᵢⱼ)²: εᵢ = Σⱼ L̂⁺ᵢⱼ eⱼ with independent eⱼ of variance σ².
  return corner_noise_px * corner_noise_px * PinvMap(&geometry.lplus[0][0]).rowwise().squaredNorm();
}

void stepKalman(const KalmanConfig& config, KalmanState& state, const Twist& epsilon, const Twist& camera_motion,
                Scalar dt, bool fresh) {
  stepKalman(config, config.process_noise, config.measurement_variance, state, epsilon, camera_motion, dt, fresh,
             MeasurementDelay{});
}

void stepKalman(const KalmanConfig& config, const Twist& process_noise, KalmanState& state, const Twist& epsilon,
                const Twist& camera_motion, Scalar dt, bool fresh) {
  stepKalman(config, process_noise, config.measurement_variance, state, epsilon, camera_motion, dt, fresh,
             MeasurementDelay{});
}

void stepKalman(const KalmanConfig& config, const Twist& process_noise, const Twist& measurement_variance,
                KalmanState& state, const Twist& epsilon, const Twist& camera_motion, Scalar dt, bool fresh,
                const MeasurementDelay& delay, Scalar* surprise) {
  if (!state.started) {
    if (!epsilon.allFinite()) return;  // nothing to start from: ρ̂ stays 0
    state.epsilon = epsilon;
    state.disturbance.setZero();
    state.p_ee = config.initial_epsilon_variance;
    state.p_ed.setZero();
    state.p_dd = config.initial_disturbance_variance;
    state.started = true;
    return;
  }
  const Axes q = process_noise.array();
  const Axes r = measurement_variance.array();
  // Predict, ε̇ = u + d, ḋ = w: x ← F x + (u dt, 0), P ← F P Fᵀ + Q,
  // F = [[1, dt], [0, 1]], Q = q [[dt³/3, dt²/2], [dt²/2, dt]].
  // (Each stage computes into locals and commits only finite results: no copy of the state.)
  {
    const Axes epsilon_predicted = state.epsilon.array() + (camera_motion + state.disturbance).array() * dt;
    const Axes p_ee = state.p_ee.array() + 2 * dt * state.p_ed.array() + dt * dt * state.p_dd.array() +
                      q * (dt * dt * dt / 3);
    const Axes p_ed = state.p_ed.array() + dt * state.p_dd.array() + q * (dt * dt / 2);
    const Axes p_dd = state.p_dd.array() + q * dt;
    if (!allFinite(epsilon_predicted, p_ee, p_ed, p_dd)) return;  // non-finite v: skip the period rather than poison the state
    state.epsilon = epsilon_predicted.matrix();
    state.p_ee = p_ee.matrix();
    state.p_ed = p_ed.matrix();
    state.p_dd = p_dd.matrix();
  }
  if (!fresh) return;
  // Update with the measured ε, taken a = delay.age_s ago: ŷ = ε̂ − moved − a d̂, H = [1, −a].
  // P Hᵀ = (p_ee − a p_ed, p_ed − a p_dd) = (c_e, c_d), S = H P Hᵀ + r = c_e − a c_d + r,
  // K = (c_e, c_d) / S, x ← x + K (ε − ŷ), P ← P − K S Kᵀ: p_ee ← p_ee − c_e²/S, p_ed ← p_ed − c_e c_d/S,
  // p_dd ← p_dd − c_d²/S (with a = 0: p_ee r/S, p_ed r/S, p_dd − p_ed²/S; det P is multiplied by
  // r/S ∈ (0, 1): P stays positive definite).
  const Scalar a = delay.age_s;
  const Axes c_e = state.p_ee.array() - a * state.p_ed.array();
  const Axes c_d = state.p_ed.array() - a * state.p_dd.array();
  const Axes s = c_e - a * c_d + r;
  const Axes gain_e = c_e / s;
  const Axes gain_d = c_d / s;
  const Axes innovation =
      (epsilon - state.epsilon + delay.moved).array() + a * state.disturbance.array();  // ε − ŷ
  const Axes epsilon_updated = state.epsilon.array() + gain_e * innovation;
  const Axes disturbance_updated = state.disturbance.array() + gain_d * innovation;
  const Axes p_dd = state.p_dd.array() - gain_d * c_d;
  // p_ee and p_ed follow from finite p_ee, p_ed, r and S > 0: finite whenever the gains are.
  if (!allFinite(epsilon_updated, disturbance_updated, p_dd, gain_e)) return;  // a non-finite ε is not a measurement
  if (a == Scalar(0)) {  // the same as below, in the form without cancellation
    state.p_ee = (state.p_ee.array() * r / s).matrix();
    state.p_ed = (state.p_ed.array() * r / s).matrix();
  } else {
    state.p_ed = (state.p_ed.array() - gain_e * c_d).matrix();
    state.p_ee = (state.p_ee.array() - gain_e * c_e).matrix();
  }
  state.epsilon = epsilon_updated.matrix();
  state.disturbance = disturbance_updated.matrix();
  state.p_dd = p_dd.matrix();
  if (surprise != nullptr) *surprise = (innovation.head<3>().square() / s.head<3>()).maxCoeff();
}

void setIlvsPlusFilters(const GeometryTables& geometry, const IlvsPlusTables& tables, LawConfig& config) {
  config.plus_unit_measurement_variance = kalmanMeasurementVariance(geometry, 1);
  config.plus_unit_inverse_std = config.plus_unit_measurement_variance.cwiseSqrt().cwiseInverse();
  config.plus_desired_area_px = tagAreaPx(geometry.desired_px);
  config.plus_model_noise_var_px2 =
      (Eigen::Map<const Twist>(tables.measurement_variance).array() / config.plus_unit_measurement_variance.array()).mean();
  config.plus_fast = KalmanConfig{};
  config.plus_fast.process_noise = Eigen::Map<const Twist>(tables.fast_process_noise);
  config.plus_fast.measurement_variance = Eigen::Map<const Twist>(tables.measurement_variance);
  config.plus_fast.initial_epsilon_variance = config.plus_fast.measurement_variance;
  config.plus_slow = config.plus_fast;
  config.plus_slow.process_noise = Eigen::Map<const Twist>(tables.slow_process_noise);
  // q > 0 on both (validateModel()). Clamped to [0, 60] here, so that the control loop's exponent
  // −h ln(q_f / q_s) is always in the GMR exp's range [−60, 0] (q_s ≥ q_f keeps q_s).
  for (int i = 0; i < kTwistDim; ++i) {
    const Scalar log_ratio = std::log(config.plus_fast.process_noise(i) / config.plus_slow.process_noise(i));
    config.plus_slow_log_q_ratio(i) = std::min(std::max(log_ratio, Scalar(0)), Scalar(60));
  }
}

IlvsPlusTables defaultIlvsPlusFilters() {
  const KalmanConfig kalman{};
  IlvsPlusTables t{};
  for (int i = 0; i < kTwistDim; ++i) {
    t.fast_process_noise[i] = kalman.process_noise(i);
    t.slow_process_noise[i] = kalman.process_noise(i) * Scalar(1e-6);
    t.measurement_variance[i] = kalman.measurement_variance(i);
  }
  t.error_gain = 1;
  t.fade_full_log_density = 0;
  t.fade_zero_log_density = 0;
  t.input_normalized = 1;
  t.estimate_noise = 1;
  t.delay_update = 1;
  for (Scalar* range : {t.sensor_noise_px, t.sensor_latency_s, t.sensor_period_s}) {  // none known yet: any
    range[0] = 0;
    range[1] = Scalar(1e6);
  }
  return t;
}

Scalar ilvsPlusFade(const IlvsPlusTables& tables, Scalar log_density) {
  const Scalar w = (log_density - tables.fade_zero_log_density) /
                   (tables.fade_full_log_density - tables.fade_zero_log_density);
  return std::min(std::max(w, Scalar(0)), Scalar(1));
}

void computeLawInto(const FeatureVector& s_px, const ModelView& model, const LawConfig& config, LawState& state,
                    Scalar dt, bool output_limited, bool fresh_features, const Twist& previous_command, LawOutput& out,
                    const SetTiming& timing) {
  const GeometryTables& geometry = *model.geometry;
  out.gmr_status = GmrStatus::kOk;
  out.error_px = s_px - Eigen::Map<const FeatureVector>(geometry.desired_px);
  out.epsilon = PinvMap(&geometry.lplus[0][0]) * out.error_px;  // ε = L̂⁺ e (eq. 7)

  switch (config.mode) {
    case CompensationMode::kNone:
      out.compensation.setZero();
      break;
    case CompensationMode::kGmr:
      out.gmr_status = evaluateGmr(model.gmr, out.epsilon, out.compensation);  // ρ̂ = r_GMR(ε) (eq. 8)
      break;
    case CompensationMode::kIntegral: {
      for (int i = 0; i < kTwistDim; ++i) {
        const Scalar grown = state.integral(i) + out.epsilon(i) * dt;
        const bool winds_up = output_limited && std::abs(grown) > std::abs(state.integral(i));
        if (!winds_up) state.integral(i) = grown;
        const Scalar bound = config.integral_limit(i) / config.integral_gain;
        state.integral(i) = std::min(std::max(state.integral(i), -bound), bound);
      }
      out.compensation = -config.integral_gain * state.integral;  // ρ̂ = −k_i ∫ε dt
      break;
    }
    case CompensationMode::kKalman:
      stepKalman(config.kalman, state.kalman, out.epsilon, previous_command, dt, fresh_features);
      out.fast_motion = state.kalman.disturbance;
      // ρ̂ = −d̂ (paper eq. 4, ρ = −L̂⁺ ∂e/∂t, with the estimate), |ρ̂ᵢ| ≤ limit
      out.compensation = (-state.kalman.disturbance).cwiseMax(-config.kalman.limit).cwiseMin(config.kalman.limit);
      break;
    case CompensationMode::kIlvsPlus: {
      // The filters' model of the camera's own motion: ε̇ = M v + d, M = L̂⁺ L(s, Z*) (ε = L̂⁺ e and
      // ė = L(s, Z) v + ∂e/∂t, eq. 2, with Z ≈ Z*). With ε̇ = v + d (M taken as I) the fast filter
      // took L̂⁺'s error far from s* (a start) for target motion and fed it forward.
      if (fresh_features || !state.kalman.started)
        computeCameraModel(geometry, config.plus_desired_area_px, s_px, state.camera);
      const Twist camera_motion = cameraMotion(state.camera, previous_command);
      IlvsPlusSensor& sensor = state.sensor;
      IlvsPlusTrustCache& cache = state.trust;
      const IlvsPlusTables& tables = *model.plus;
      const bool estimate_noise = tables.estimate_noise != Scalar(0);
      const bool delay_update = tables.delay_update != Scalar(0);
      if (!sensor.started) {  // σ̂² from the model's r: σ₀²
        sensor.noise_var_px2 = config.plus_model_noise_var_px2;
        sensor.started = true;
      }
      // The camera's own motion in ε, summed (IlvsPlusMotionHistory); restarted with the filters.
      IlvsPlusMotionHistory& motion = state.motion;
      if (!state.kalman.started) motion.filled = 0;
      if (motion.filled == 0) motion.total.setZero();
      motion.total += camera_motion * dt;
      motion.newest = (motion.newest + 1) % kIlvsPlusMotionSteps;
      motion.sums[motion.newest] = motion.total;
      motion.filled = std::min(motion.filled + 1, kIlvsPlusMotionSteps);
      MeasurementDelay delay;
      if (fresh_features) {
        // The period from consecutive camera times (modulo 4096 ms), low-passed over 8 sets.
        Scalar interval_s = 0;
        if (sensor.have_camera_time) {
          const std::uint32_t step_ms = cameraTimeDifferenceMs(timing.camera_time_ms, sensor.last_camera_time_ms);
          if (step_ms > 0 && step_ms < 1000) {
            interval_s = Scalar(step_ms) * Scalar(1e-3);
            sensor.period_s = sensor.period_s > 0 ? sensor.period_s + (interval_s - sensor.period_s) / 8 : interval_s;
          }
        }
        sensor.last_camera_time_ms = timing.camera_time_ms;
        sensor.have_camera_time = true;
        sensor.latency_s = timing.age_known ? timing.age_s : config.plus_assumed_latency_s;
        // U(now) − U(now − age), the age in whole steps within what the history holds.
        const int back = std::min(static_cast<int>(sensor.latency_s / dt + Scalar(0.5)), motion.filled - 1);
        const Twist moved = motion.total - motion.sums[(motion.newest - back + kIlvsPlusMotionSteps) % kIlvsPlusMotionSteps];
        if (delay_update) {
          delay.age_s = Scalar(back) * dt;
          delay.moved = moved;
        }
        // σ̂² from the set's second difference (IlvsPlusSensor), while the loop tracks.
        const Twist moved_at_capture = motion.total - moved;  // U(t_k)
        // Tracking: every |εᵢ| within the κ term's bound plus 4 σ̂ of its noise (at 2 px of corner noise
        // ε's own spread passes the bound alone, and leaving those sets out would bias σ̂ low).
        const Scalar noise_px = std::sqrt(sensor.noise_var_px2);
        const bool tracking = (out.epsilon.cwiseAbs().array() <=
                               config.plus_error_bound.array() + (4 * noise_px) / config.plus_unit_inverse_std.array())
                                  .all();
        if (!tracking || interval_s <= 0 || !state.kalman.started) {
          sensor.history = tracking && state.kalman.started ? 1 : 0;  // this set starts a new history
        } else {
          const Twist rate = (out.epsilon - sensor.last_epsilon - (moved_at_capture - sensor.last_moved)) / interval_s;
          if (sensor.history >= 2 && estimate_noise && !cache.surprised) {  // not across a speed step
            const Scalar t1 = interval_s, t0 = sensor.last_interval_s;
            const Scalar factor = 2 / (t1 * t1) + 2 / (t0 * t0) + 2 / (t1 * t0);
            const Scalar sample =
                std::min(((rate - sensor.last_rate).array().square() / config.plus_unit_measurement_variance.array()).mean() /
                             factor,
                         4 * sensor.noise_var_px2);
            // The mean of the samples so far (the model's r counting as one), then low-passed over T_σ.
            ++sensor.samples;
            const Scalar weight = std::max(Scalar(1) / Scalar(sensor.samples + 1), interval_s / config.plus_noise_filter_s);
            sensor.noise_var_px2 += std::min(weight, Scalar(1)) * (sample - sensor.noise_var_px2);
            sensor.noise_var_px2 = std::min(std::max(sensor.noise_var_px2, config.plus_noise_min_px * config.plus_noise_min_px),
                                            config.plus_noise_max_px * config.plus_noise_max_px);
          }
          sensor.last_rate = rate;
          sensor.history = std::min(sensor.history + 1, 2);
        }
        sensor.last_interval_s = interval_s;
        sensor.last_epsilon = out.epsilon;
        sensor.last_moved = moved_at_capture;
      }
      // The noise the filters and the trust's units assume: σ̂², never below the model's σ₀² (at the
      // noise it was trained at or below, the law is the model's; above it, it follows σ̂).
      const Scalar assumed_var_px2 = std::max(sensor.noise_var_px2, config.plus_model_noise_var_px2);
      const Twist r = estimate_noise ? Twist(assumed_var_px2 * config.plus_unit_measurement_variance)
                                     : config.plus_fast.measurement_variance;  // the model's r
      // q with r: q σ̂²/σ₀² (σ₀² the model's r over r₁) keeps the filters' gains, and so their time
      // constants and the spread of Δ over √p_dd, what they were trained at, at any noise level; their
      // estimates' errors then grow with σ̂ as the feedback's own share of the noise does.
      const Scalar q_scale = estimate_noise
                                 ? assumed_var_px2 / config.plus_model_noise_var_px2
                                 : Scalar(1);
      Scalar surprise = 0;
      stepKalman(config.plus_fast, q_scale * config.plus_fast.process_noise, r, state.kalman, out.epsilon, camera_motion,
                 dt, fresh_features, delay, &surprise);
      // The surprise test: a set the fast filter did not expect (ν² > g² S on a translation axis: a
      // speed step shows within a frame or two, where the trust's x and the lag test take longer)
      // does not trust the slow filter, which then restarts from the fast one.
      if (fresh_features) cache.surprised = config.plus_surprise_gate > 0 && surprise > config.plus_surprise_gate * config.plus_surprise_gate;
      // The slow filter's q after a restart: q_s (q_f / q_s)^h, h = the share of T_u left since it
      // (1 in the step after it, 0 from T_u on): its memory starts once the fast filter it restarted
      // from has settled. Computed as q_s / exp(−h ln(q_f / q_s)): the exponent is in [−60, 0] (the
      // ratio's log clamped at init), where the GMR's exp is within 2 ulp at about 20 instructions.
      const Scalar h = config.plus_untrusted_hold_s > 0 ? cache.slow_restart_left_s / config.plus_untrusted_hold_s : 0;
      Twist slow_q = q_scale * config.plus_slow.process_noise;
      if (h > 0) {
        for (int i = 0; i < kTwistDim; ++i) slow_q(i) /= detail::expNonPositive(-h * config.plus_slow_log_q_ratio(i));
      }
      stepKalman(config.plus_slow, slow_q, r, state.slow, out.epsilon, camera_motion, dt, fresh_features, delay);
      cache.slow_restart_left_s = std::max(cache.slow_restart_left_s - dt, Scalar(0));
      out.fast_motion = state.kalman.disturbance;
      out.slow_motion = state.slow.disturbance;
      const Twist delta = out.fast_motion - out.slow_motion;
      // The lag test's low-pass, every step (Δ changes only at an update, between them it is held).
      if (config.plus_lag_gate > 0) {
        cache.lag += std::min(dt / config.plus_lag_filter_s, Scalar(1)) * (delta - cache.lag);
      }
      if (fresh_features) {
        // What the trust's x needs of this set's step (x is formed in the step that evaluates it,
        // with the GMR: the set's own step carries the filters): the noise the filters assumed and
        // the fast filter's p_dd. ε and Δ do not change until the next set.
        cache.input_noise_var_px2 = assumed_var_px2;  // σ₀² without the estimate (σ̂² stays at it)
        cache.input_p_dd = state.kalman.p_dd;
        sensor.noise_px = std::sqrt(sensor.noise_var_px2);
      }
      out.noise_px = sensor.noise_px;
      out.latency_s = sensor.latency_s;
      out.period_s = sensor.period_s;
      out.slow_settling = cache.slow_restart_left_s > config.plus_untrusted_hold_s - Scalar(0.2);
      const bool evaluate = cache.pending;  // the held set's trust, in the step after it arrived
      cache.pending = fresh_features && !evaluate;
      out.trust_evaluated = evaluate;
      if (evaluate) {
        // x = (ε, Δ), in units of the sensor's noise when the model was trained so: ε/√r̂ (r̂ = σ̂² r₁)
        // and Δ/√p_dd,f (the fast filter's own spread of d̂), so that the trust learned at some
        // noise levels, rates and latencies sees the same x at others.
        if (tables.input_normalized != Scalar(0)) {
          const Scalar inverse_noise = Scalar(1) / std::sqrt(cache.input_noise_var_px2);
          cache.input.head<kTwistDim>() = out.epsilon.cwiseProduct(config.plus_unit_inverse_std) * inverse_noise;
          cache.input.tail<kTwistDim>() = delta.array() / cache.input_p_dd.array().sqrt();
        } else {
          cache.input << out.epsilon, delta;
        }
        out.trust_input = cache.input;
        // The sensor against the one the trust was trained on (the age only when measured).
        const Scalar noise_px = sensor.noise_px;
        sensor.outside = noise_px < tables.sensor_noise_px[0] / Scalar(1.25) ||
                         noise_px > tables.sensor_noise_px[1] * Scalar(1.25) ||
                         (timing.age_known && (sensor.latency_s < tables.sensor_latency_s[0] - Scalar(0.01) ||
                                               sensor.latency_s > tables.sensor_latency_s[1] + Scalar(0.01))) ||
                         (sensor.period_s > 0 && (sensor.period_s < tables.sensor_period_s[0] / Scalar(1.2) ||
                                                  sensor.period_s > tables.sensor_period_s[1] * Scalar(1.2)));
        Eigen::Matrix<Scalar, kIlvsPlusOutputDim, 1> trust;
        Scalar log_density = 0;
        cache.status = evaluateGmr(model.plus_gmr, cache.input, trust, &log_density);  // τ(x)
        const bool ok = cache.status == GmrStatus::kOk;
        cache.trust = ok ? std::min(std::max(trust(0), Scalar(0)), Scalar(1)) : Scalar(0);
        cache.fade = ok ? ilvsPlusFade(*model.plus, log_density) : Scalar(0);
        // |lagᵢ| > g_lag √p_dd,f,ᵢ on a translation axis, compared squared.
        cache.lagging = config.plus_lag_gate > 0 &&
                        ((cache.lag.head<3>().array().square() -
                          (config.plus_lag_gate * config.plus_lag_gate) * state.kalman.p_dd.head<3>().array()) > Scalar(0))
                            .any();
      }
      out.sensor_outside = sensor.outside;
      out.gmr_status = cache.status;
      out.trust = cache.trust;
      out.fade = cache.fade;
      // t = w [τ ≥ ½] [lag test passed]: the slow filter is trusted, or not (a blend would pass a
      // share of the fast filter's noise on at every speed);
      //   ρ̂ = −((1 − t) d̂_f + t d̂_s) − κ sat(ε) − u κ_u sat_u(ε),  |ρ̂ᵢ| ≤ limit,
      // sat(ε) ε bounded to plus_error_bound, sat_u(ε) to plus_untrusted_bound; u = 1 within T_u
      // (plus_untrusted_hold_s) of the last step with t < 1, else 1 − t (0 once trusted).
      const Scalar t = out.fade * (out.trust >= Scalar(0.5) && !cache.lagging && !cache.surprised ? Scalar(1) : Scalar(0));
      out.slow_weight = t;
      cache.untrusted_left_s =
          t < Scalar(1) ? config.plus_untrusted_hold_s : std::max(cache.untrusted_left_s - dt, Scalar(0));
      const Scalar untrusted = cache.untrusted_left_s > Scalar(0.5) * dt ? Scalar(1) : 1 - t;  // T_u / dt steps
      const Twist near_epsilon = out.epsilon.cwiseMax(-config.plus_error_bound).cwiseMin(config.plus_error_bound);
      const Twist nearer_epsilon =
          out.epsilon.cwiseMax(-config.plus_untrusted_bound).cwiseMin(config.plus_untrusted_bound);
      // κ and κ_u pass the measurement's noise on: above σ_κ of corner noise they fall as (σ_κ / σ̂)².
      const Scalar noise_var_px2 = state.sensor.noise_var_px2;
      const Scalar gain_scale = config.plus_gain_noise_px > 0 && noise_var_px2 > config.plus_gain_noise_px * config.plus_gain_noise_px
                                    ? config.plus_gain_noise_px * config.plus_gain_noise_px / noise_var_px2
                                    : Scalar(1);
      out.compensation = (t * delta - out.fast_motion - (gain_scale * model.plus->error_gain) * near_epsilon -
                          (gain_scale * untrusted * config.plus_untrusted_gain) * nearer_epsilon)
                             .cwiseMax(-config.plus_fast.limit)
                             .cwiseMin(config.plus_fast.limit);
      // Interaction (as in an interacting-multiple-model filter): a set whose slow filter is not
      // trusted restarts it from the fast one, state and covariance, so a speed change does not
      // leave it lagging: once trusted again its averaging starts over from there, quickly at first
      // (the fast filter's covariance and, over T_u, its q), ever more precisely after (its own small q).
      if (evaluate && out.gmr_status == GmrStatus::kOk && t < Scalar(1)) {
        state.slow = state.kalman;
        cache.slow_restart_left_s = config.plus_untrusted_hold_s;
        cache.lag.setZero();
      }
      break;
    }
  }
  out.velocity = -config.lambda * out.epsilon + out.compensation;  // v = −λ ε + ρ̂(ε) (eq. 5)
}

}  // namespace ilvs
