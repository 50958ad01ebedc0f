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
void computeCameraModel(const GeometryTables& geometry, const FeatureVector& s_px, IlvsPlusCameraModel& model) {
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

// M v = (v_x, v_y, 0, 0, 0, 0) + Σ_{j=2..5} M_j v_j.
Twist cameraMotion(const IlvsPlusCameraModel& model, const Twist& v) {
  Twist u;
  u << v(0), v(1), 0, 0, 0, 0;
  for (int j = 2; j < kTwistDim; ++j) {
    for (int r = 0; r < kTwistDim; ++r) u(r) += model.columns[j - 2][r] * v(j);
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
  stepKalman(config, config.process_noise, state, epsilon, camera_motion, dt, fresh);
}

void stepKalman(const KalmanConfig& config, const Twist& process_noise, KalmanState& state, const Twist& epsilon,
                const Twist& camera_motion, Scalar dt, bool fresh) {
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
  const Axes r = config.measurement_variance.array();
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
  // Update with the measured ε, H = [1, 0]: S = p_ee + r, K = (p_ee, p_ed) / S, x ← x + K (ε − ε̂),
  // P ← (I − K H) P, i.e. p_ee ← p_ee r/S, p_ed ← p_ed r/S, p_dd ← p_dd − p_ed²/S
  // (det P is multiplied by r/S ∈ (0, 1): P stays positive definite).
  const Axes s = state.p_ee.array() + r;
  const Axes gain_e = state.p_ee.array() / s;
  const Axes gain_d = state.p_ed.array() / s;
  const Axes innovation = (epsilon - state.epsilon).array();
  const Axes epsilon_updated = state.epsilon.array() + gain_e * innovation;
  const Axes disturbance_updated = state.disturbance.array() + gain_d * innovation;
  const Axes p_dd = state.p_dd.array() - gain_d * state.p_ed.array();
  // p_ee and p_ed follow from finite p_ee, p_ed, r and S > 0: finite whenever the gains are.
  if (!allFinite(epsilon_updated, disturbance_updated, p_dd, gain_e)) return;  // a non-finite ε is not a measurement
  state.epsilon = epsilon_updated.matrix();
  state.disturbance = disturbance_updated.matrix();
  state.p_ee = (state.p_ee.array() * r / s).matrix();
  state.p_ed = (state.p_ed.array() * r / s).matrix();
  state.p_dd = p_dd.matrix();
}

void setIlvsPlusFilters(const IlvsPlusTables& tables, LawConfig& config) {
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
  return t;
}

Scalar ilvsPlusFade(const IlvsPlusTables& tables, Scalar log_density) {
  const Scalar w = (log_density - tables.fade_zero_log_density) /
                   (tables.fade_full_log_density - tables.fade_zero_log_density);
  return std::min(std::max(w, Scalar(0)), Scalar(1));
}

void computeLawInto(const FeatureVector& s_px, const ModelView& model, const LawConfig& config, LawState& state,
                    Scalar dt, bool output_limited, bool fresh_features, const Twist& previous_command, LawOutput& out) {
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
      if (fresh_features || !state.kalman.started) computeCameraModel(geometry, s_px, state.camera);
      const Twist camera_motion = cameraMotion(state.camera, previous_command);
      stepKalman(config.plus_fast, state.kalman, out.epsilon, camera_motion, dt, fresh_features);
      // The slow filter's q after a restart: q_s (q_f / q_s)^h, h = the share of T_u left since it
      // (1 in the step after it, 0 from T_u on): its memory starts once the fast filter it restarted
      // from has settled. Computed as q_s / exp(−h ln(q_f / q_s)): the exponent is in [−60, 0] (the
      // ratio's log clamped at init), where the GMR's exp is within 2 ulp at about 20 instructions.
      IlvsPlusTrustCache& cache = state.trust;
      const Scalar h = config.plus_untrusted_hold_s > 0 ? cache.slow_restart_left_s / config.plus_untrusted_hold_s : 0;
      Twist slow_q = config.plus_slow.process_noise;
      if (h > 0) {
        for (int i = 0; i < kTwistDim; ++i) slow_q(i) /= detail::expNonPositive(-h * config.plus_slow_log_q_ratio(i));
      }
      stepKalman(config.plus_slow, slow_q, state.slow, out.epsilon, camera_motion, dt, fresh_features);
      cache.slow_restart_left_s = std::max(cache.slow_restart_left_s - dt, Scalar(0));
      out.fast_motion = state.kalman.disturbance;
      out.slow_motion = state.slow.disturbance;
      const Twist delta = out.fast_motion - out.slow_motion;
      // The lag test's low-pass, every step (Δ changes only at an update, between them it is held).
      if (config.plus_lag_gate > 0) {
        cache.lag += std::min(dt / config.plus_lag_filter_s, Scalar(1)) * (delta - cache.lag);
      }
      const bool evaluate = cache.pending;  // the held set's trust, in the step after it arrived
      cache.pending = fresh_features && !evaluate;
      if (evaluate) {
        Eigen::Matrix<Scalar, kIlvsPlusInputDim, 1> x;
        x << out.epsilon, delta;  // x = (ε, Δ)
        Eigen::Matrix<Scalar, kIlvsPlusOutputDim, 1> trust;
        Scalar log_density = 0;
        cache.status = evaluateGmr(model.plus_gmr, x, trust, &log_density);  // τ(x)
        const bool ok = cache.status == GmrStatus::kOk;
        cache.trust = ok ? std::min(std::max(trust(0), Scalar(0)), Scalar(1)) : Scalar(0);
        cache.fade = ok ? ilvsPlusFade(*model.plus, log_density) : Scalar(0);
        // |lagᵢ| > g_lag √p_dd,f,ᵢ on a translation axis, compared squared.
        cache.lagging = config.plus_lag_gate > 0 &&
                        ((cache.lag.head<3>().array().square() -
                          (config.plus_lag_gate * config.plus_lag_gate) * state.kalman.p_dd.head<3>().array()) > Scalar(0))
                            .any();
      }
      out.gmr_status = cache.status;
      out.trust = cache.trust;
      out.fade = cache.fade;
      // t = w [τ ≥ ½] [lag test passed]: the slow filter is trusted, or not (a blend would pass a
      // share of the fast filter's noise on at every speed);
      //   ρ̂ = −((1 − t) d̂_f + t d̂_s) − κ sat(ε) − u κ_u sat_u(ε),  |ρ̂ᵢ| ≤ limit,
      // sat(ε) ε bounded to plus_error_bound, sat_u(ε) to plus_untrusted_bound; u = 1 within T_u
      // (plus_untrusted_hold_s) of the last step with t < 1, else 1 − t (0 once trusted).
      const Scalar t = out.fade * (out.trust >= Scalar(0.5) && !cache.lagging ? Scalar(1) : Scalar(0));
      out.slow_weight = t;
      cache.untrusted_left_s =
          t < Scalar(1) ? config.plus_untrusted_hold_s : std::max(cache.untrusted_left_s - dt, Scalar(0));
      const Scalar untrusted = cache.untrusted_left_s > Scalar(0.5) * dt ? Scalar(1) : 1 - t;  // T_u / dt steps
      const Twist near_epsilon = out.epsilon.cwiseMax(-config.plus_error_bound).cwiseMin(config.plus_error_bound);
      const Twist nearer_epsilon =
          out.epsilon.cwiseMax(-config.plus_untrusted_bound).cwiseMin(config.plus_untrusted_bound);
      out.compensation = (t * delta - out.fast_motion - model.plus->error_gain * near_epsilon -
                          (untrusted * config.plus_untrusted_gain) * nearer_epsilon)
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
