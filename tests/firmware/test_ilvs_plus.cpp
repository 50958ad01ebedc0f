// ILVS+ (CompensationMode::kIlvsPlus, control_law.hpp) on its own: the law fed synthetic ε with
// hand-made tables, a one-component GMR of the trust whose output is a constant, and the fade
// pinned to 0 or 1 by its thresholds. The closed loops over the simulation are in hostsim's tests.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <utility>

#include <Eigen/LU>

#include "ilvs/control_law.hpp"
#include "ilvs/interaction.hpp"
#include "model/default_model.hpp"

namespace ilvs {
namespace {

constexpr Scalar kDt = Scalar(0.002);

// The default model's geometry and paper GMR, with an ILVS+ part whose trust is `trust` everywhere
// (one component, zero gain) and whose fade weight is pinned to `fade` (0 or 1).
struct PlusModel {
  GmrScalingT<Scalar, kIlvsPlusInputDim, kIlvsPlusOutputDim> scaling{};
  GmrComponentT<Scalar, kIlvsPlusInputDim, kIlvsPlusOutputDim> component{};
  IlvsPlusTables tables = defaultIlvsPlusFilters();
  ModelView view = defaultModel();

  // `sensor_handling` false: a model trained before the sensor estimate (estimate_noise = 0,
  // delay_update = 0): the filters run on the model's r and q, every set as if taken now.
  PlusModel(Scalar trust, Scalar fade, bool sensor_handling = true) {
    tables.estimate_noise = sensor_handling ? 1 : 0;
    tables.delay_update = sensor_handling ? 1 : 0;
    for (int i = 0; i < kIlvsPlusInputDim; ++i) {
      scaling.input_inv_scale[i] = 1;
      component.input_inv_chol[i][i] = 1;
    }
    scaling.output_scale[0] = 1;
    component.output_mean[0] = trust;
    // log p ≥ full everywhere (fade 1) or ≤ zero everywhere (fade 0); full > zero as validated.
    tables.fade_zero_log_density = fade > 0 ? Scalar(-1e30) : Scalar(1e30);
    tables.fade_full_log_density = tables.fade_zero_log_density + Scalar(1e29);
    view.plus_gmr = {&scaling, &component, 1};
    view.plus = &tables;
    view.crc32 = modelCrc(view);
  }
  PlusModel(const PlusModel&) = delete;  // the view points into this object
  PlusModel& operator=(const PlusModel&) = delete;
  void reseal() { view.crc32 = modelCrc(view); }
};

// The timing of a set taken at step k (2 ms steps) on the controller's clock, `age_ms` before it
// arrived: what the controller passes when the camera's clock is its own.
SetTiming timingAt(long k, int age_ms = 0) {
  SetTiming t;
  t.camera_time_ms = static_cast<std::uint16_t>((2 * k - age_ms + 4 * 4096) % 4096);
  t.age_s = Scalar(age_ms) * Scalar(1e-3);
  t.age_known = true;
  return t;
}

// The ε the κ term acts on: bounded per axis (LawConfig::plus_error_bound).
Twist saturated(const Twist& epsilon, const LawConfig& law) {
  return epsilon.cwiseMax(-law.plus_error_bound).cwiseMin(law.plus_error_bound);
}

// The feedback while the slow filter is not trusted: κ sat(ε) + κ_u sat_u(ε).
Twist untrustedFeedback(const Twist& epsilon, const LawConfig& law, Scalar kappa) {
  return kappa * saturated(epsilon, law) +
         law.plus_untrusted_gain * epsilon.cwiseMax(-law.plus_untrusted_bound).cwiseMin(law.plus_untrusted_bound);
}

LawConfig plusLaw(const PlusModel& m) {
  LawConfig law;
  law.mode = CompensationMode::kIlvsPlus;
  setIlvsPlusFilters(*m.view.geometry, m.tables, law);
  return law;
}

FeatureVector offset(double du, double dv) {
  FeatureVector s = Eigen::Map<const FeatureVector>(defaultModel().geometry->desired_px);
  for (int c = 0; c < 4; ++c) {
    s(2 * c) += Scalar(du);
    s(2 * c + 1) += Scalar(dv);
  }
  return s;
}

// The truth of a target that moves the features by du px along u in one step at offset(u, 1): its
// ε̇ (ε = L̂⁺ e is linear in e).
Twist epsilonRate(double u, double du, const PlusModel& m, const LawConfig& law) {
  LawState scratch;
  return (computeLaw(offset(u + du, 1), m.view, law, scratch, kDt, false, true).epsilon -
          computeLaw(offset(u, 1), m.view, law, scratch, kDt, false, true).epsilon) / kDt;
}

TEST(IlvsPlus, TheTestModelIsValid) {
  const PlusModel m(1, 1);
  EXPECT_EQ(validateModel(m.view), ModelCheck::kOk) << toString(validateModel(m.view));
  EXPECT_TRUE(m.view.hasIlvsPlus());
}

// Faded out, ILVS+ is the fast filter's feedforward with κ ε and κ_u ε beside λ, and the slow
// filter follows the fast one (it restarts from it at every set's trust evaluation, the step after
// the set).
TEST(IlvsPlus, FadedOutItIsTheFastFilterWithKappa) {
  const PlusModel m(1, 0);
  const LawConfig law = plusLaw(m);
  LawState state;
  const Twist command = Twist::Constant(Scalar(0.01));
  for (int k = 0; k < 200; ++k) {
    const bool fresh = k % 17 == 0;
    const LawOutput out = computeLaw(offset(3 + 0.05 * k, -2), m.view, law, state, kDt, false, fresh, command);
    ASSERT_EQ(out.gmr_status, GmrStatus::kOk);
    ASSERT_EQ(out.fade, Scalar(0));
    const Twist expected = -state.kalman.disturbance - untrustedFeedback(out.epsilon, law, m.tables.error_gain);
    ASSERT_TRUE(out.compensation.isApprox(expected, Scalar(1e-5))) << "step " << k;
    if (k % 17 == 1) {
      ASSERT_EQ(state.slow.disturbance, state.kalman.disturbance) << "step " << k;
    }
  }
}

// Trusted (τ ≥ ½, weight 1), the slow filter's estimate is fed forward and it is left to average.
// In the first set's own step there is no trust yet (it is evaluated in the next): the fast filter.
// κ_u stays on for T_u after that untrusted step (LawConfig::plus_untrusted_hold_s), then is off.
TEST(IlvsPlus, TrustedItFeedsTheSlowFilterForward) {
  const PlusModel m(Scalar(0.8), 1);
  const LawConfig law = plusLaw(m);
  ASSERT_GT(law.plus_untrusted_hold_s, 0);
  const int hold_steps = static_cast<int>(std::lround(law.plus_untrusted_hold_s / kDt));
  LawState state;
  const LawOutput first = computeLaw(offset(4, 1), m.view, law, state, kDt, false, true, Twist::Zero());
  ASSERT_EQ(first.trust, Scalar(0));
  ASSERT_EQ(first.slow_weight, Scalar(0));
  for (int k = 1; k < hold_steps + 300; ++k) {
    const LawOutput out = computeLaw(offset(4 - 0.005 * k, 1), m.view, law, state, kDt, false, k % 17 == 0,
                                     Twist::Constant(Scalar(0.02)));
    ASSERT_EQ(out.fade, Scalar(1));
    ASSERT_FLOAT_EQ(out.trust, Scalar(0.8));
    ASSERT_EQ(out.slow_weight, Scalar(1));
    const Twist feedback = k < hold_steps ? untrustedFeedback(out.epsilon, law, m.tables.error_gain)
                                          : Twist(m.tables.error_gain * saturated(out.epsilon, law));
    const Twist expected = -state.slow.disturbance - feedback;
    ASSERT_TRUE(out.compensation.isApprox(expected, Scalar(1e-5))) << "step " << k << " of a hold of " << hold_steps;
  }
  EXPECT_GT((state.slow.disturbance - state.kalman.disturbance).norm(), 0) << "the slow filter was not left alone";
}

// T_u = 0 is the law without the hold: κ_u's weight is 1 − t, off from the first trusted step on.
// With T_u, a step whose slow filter is not trusted (τ < ½ here) re-arms the whole hold.
TEST(IlvsPlus, TheUntrustedGainsHoldIsReArmedByEveryUntrustedStep) {
  const PlusModel trusted(Scalar(0.8), 1), untrusted(Scalar(0.2), 1);
  LawConfig law = plusLaw(trusted);
  law.plus_untrusted_hold_s = 0;
  LawState state;
  computeLaw(offset(2, 1), trusted.view, law, state, kDt, false, true, Twist::Zero());
  const LawOutput at_once = computeLaw(offset(2, 1), trusted.view, law, state, kDt, false, false, Twist::Zero());
  ASSERT_EQ(at_once.slow_weight, Scalar(1));
  EXPECT_TRUE(at_once.compensation.isApprox(
      Twist(-state.slow.disturbance - trusted.tables.error_gain * saturated(at_once.epsilon, law)), Scalar(1e-5)));

  law.plus_untrusted_hold_s = Scalar(0.1);  // 50 steps
  LawState held;
  // Untrusted for 30 steps (sets every 10), then trusted: κ_u on for 50 steps after the last
  // untrusted one. The untrusted model's trust is evaluated in the step after each set, so the last
  // untrusted step is step 30 (the first trusted set's own step, its trust still pending).
  auto kappaUIsOn = [&](const LawOutput& out, const LawState& s) {
    const Twist feedforward = -s.slow.disturbance;
    const Twist with_u = feedforward - untrustedFeedback(out.epsilon, law, trusted.tables.error_gain);
    return out.compensation.isApprox(with_u, Scalar(1e-5));
  };
  int last_untrusted = -1;
  for (int k = 0; k < 120; ++k) {
    const PlusModel& m = k < 30 ? untrusted : trusted;
    const LawOutput out = computeLaw(offset(2, 1), m.view, law, held, kDt, false, k % 10 == 0, Twist::Zero());
    if (out.slow_weight < 1) {
      last_untrusted = k;
      continue;
    }
    ASSERT_EQ(last_untrusted, 30) << "step " << k;
    EXPECT_EQ(kappaUIsOn(out, held), k - last_untrusted < 50) << "step " << k;
  }
}

// Over T_u after a restart the slow filter's q falls from q_f to q_s geometrically, q_s^(1 − h) q_f^h
// with h the share of T_u left: never restarted it keeps q_s; restarted (an untrusted set as the
// target's speed changes), it is the filter stepped here from the restart on that schedule, and it
// ends T_u with under a quarter of the error of a filter on q_s alone (which still carries the
// transient the fast one handed it); with ln(q_f / q_s) = 0 it is that filter. The filter stepped
// here uses the law's own r and q: with a model trained before the sensor estimate
// (estimate_noise = delay_update = 0) the model's; with them, r = max(σ̂², σ₀²) r₁ and the schedule's
// q times max(σ̂², σ₀²)/σ₀², σ̂ the law's estimate at that set (the sets' camera times are given).
TEST(IlvsPlus, TheSlowFiltersMemoryLengthensAfterARestart) {
  for (const bool sensor_handling : {false, true}) {
    SCOPED_TRACE(sensor_handling ? "the law's noise estimate" : "the model's r and q");
    const PlusModel trusted(Scalar(0.8), 1, sensor_handling), untrusted(Scalar(0.2), 1, sensor_handling);
    const LawConfig law = plusLaw(trusted);
    LawConfig fixed_memory = law;
    fixed_memory.plus_slow_log_q_ratio.setZero();
    const Scalar hold_s = law.plus_untrusted_hold_s;
    ASSERT_GT(hold_s, 0);
    const int hold_steps = static_cast<int>(std::lround(hold_s / kDt));
    LawState state, fixed_state;
    KalmanState expected;
    // The target at 10 px/s from step 0, at 30 px/s from `change` on; sets every 17 steps; the set
    // after the change is not trusted (both laws restart their slow filter from the fast one).
    const int change = 2 * hold_steps + 3 * 17;
    int restart = -1;
    double u = 4;
    bool estimate_moved = false;  // σ̂ left the model's σ₀ (it should only with the sensor handling)
    for (int k = 0; k <= change + 17 + hold_steps; ++k) {
      const bool fresh = k % 17 == 0;
      const PlusModel& m = k > change && k <= change + 17 ? untrusted : trusted;
      u -= k < change ? 0.02 : 0.06;
      const LawOutput out = computeLaw(offset(u, 1), m.view, law, state, kDt, false, fresh, Twist::Zero(), timingAt(k));
      computeLaw(offset(u, 1), m.view, fixed_memory, fixed_state, kDt, false, fresh, Twist::Zero(), timingAt(k));
      estimate_moved |= std::abs(state.sensor.noise_var_px2 - law.plus_model_noise_var_px2) > Scalar(1e-3);
      if (restart < 0) {
        ASSERT_TRUE(state.slow.disturbance.isApprox(fixed_state.slow.disturbance, Scalar(1e-6))) << "step " << k;
        if (k > change && out.slow_weight < 1) {
          ASSERT_EQ(state.slow.disturbance, state.kalman.disturbance) << "step " << k << ": no restart";
          restart = k;
          expected = state.slow;
        }
        continue;
      }
      // The law's r and q scale in this step (σ̂² is updated at a set before the filters step; the
      // filters assume it, never below the model's σ₀²).
      const Scalar noise_var = std::max(state.sensor.noise_var_px2, law.plus_model_noise_var_px2);
      const Twist r = sensor_handling ? Twist(noise_var * law.plus_unit_measurement_variance)
                                      : Twist(Eigen::Map<const Twist>(m.tables.measurement_variance));
      const Scalar q_scale = sensor_handling ? noise_var / law.plus_model_noise_var_px2 : Scalar(1);
      // Step restart + 1 has h = 1; each step after, dt less.
      const Scalar h = std::max(hold_s - Scalar(k - restart - 1) * kDt, Scalar(0)) / hold_s;
      Twist q;
      for (int i = 0; i < kTwistDim; ++i) {
        q(i) = q_scale * std::pow(law.plus_slow.process_noise(i), 1 - h) * std::pow(law.plus_fast.process_noise(i), h);
      }
      stepKalman(law.plus_slow, q, r, expected, out.epsilon, Twist::Zero(), kDt, fresh, MeasurementDelay{});
      ASSERT_TRUE(state.slow.disturbance.isApprox(expected.disturbance, Scalar(1e-3))) << "step " << k;
      ASSERT_TRUE(state.slow.p_dd.isApprox(expected.p_dd, Scalar(1e-3))) << "step " << k;
    }
    ASSERT_GT(restart, change);
    EXPECT_EQ(estimate_moved, sensor_handling) << "estimate_noise = 0 keeps σ̂ at the model's; 1 estimates it";
    const Twist truth = epsilonRate(u, -0.06, trusted, law);  // the target at 30 px/s
    EXPECT_LT((state.slow.disturbance - truth).norm(), Scalar(0.25) * (fixed_state.slow.disturbance - truth).norm());
  }
}

// The lag test (LawConfig::plus_lag_gate): on a slow ramp of the target's speed the slow filter
// falls behind the fast one by less than the fast one's noise per set but for seconds; low-passed,
// Δ crosses g_lag √p_dd,f and the set is not trusted, so the slow filter restarts from the fast
// one and ends the ramp closer to the truth than without the test (which trusts it throughout).
TEST(IlvsPlus, TheLagTestRestartsASlowFilterThatLagsARamp) {
  const PlusModel m(Scalar(0.8), 1);
  const LawConfig law = plusLaw(m);
  ASSERT_GT(law.plus_lag_gate, 0);
  LawConfig untested = law;
  untested.plus_lag_gate = 0;
  LawState state, untested_state;
  // The target's image speed ramps from 0 to 100 px/s over 4 s (about 6.5 mm/s of ε).
  constexpr int kSteps = 2000;
  int restarts_after_1s = 0;
  double u = 4, rate_px_s = 0;
  for (int k = 0; k < kSteps; ++k) {
    rate_px_s = 100.0 * k / kSteps;
    u -= rate_px_s * kDt;
    const bool fresh = k % 17 == 0;
    const LawOutput out = computeLaw(offset(u, 1), m.view, law, state, kDt, false, fresh, Twist::Zero());
    const LawOutput plain = computeLaw(offset(u, 1), m.view, untested, untested_state, kDt, false, fresh, Twist::Zero());
    if (k > 0) {
      ASSERT_EQ(plain.slow_weight, Scalar(1)) << "step " << k << ": without the test, always trusted";
    }
    if (k > 500 && k % 17 == 1 && out.slow_weight < 1) {  // a set's evaluation step
      ++restarts_after_1s;
      ASSERT_EQ(state.slow.disturbance, state.kalman.disturbance) << "step " << k << ": no restart";
    }
  }
  EXPECT_GT(restarts_after_1s, 0);
  const Scalar truth = epsilonRate(u, -rate_px_s * kDt, m, law)(0);
  EXPECT_LT(std::abs(state.slow.disturbance(0) - truth), Scalar(0.5) * std::abs(untested_state.slow.disturbance(0) - truth));
}

// At a constant speed under the envelope's 0.3 px of corner noise the lag test stays quiet: 20 s,
// not one set distrusted after the first second.
TEST(IlvsPlus, TheLagTestStaysQuietAtAConstantSpeedUnderCornerNoise) {
  const PlusModel m(Scalar(0.8), 1);
  const LawConfig law = plusLaw(m);
  LawState state;
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 0.3);
  for (int k = 0; k < 10000; ++k) {
    FeatureVector s = offset(4 - 20.0 * k * kDt, 1 + 10.0 * k * kDt);
    for (int i = 0; i < kFeatureDim; ++i) s(i) += Scalar(noise(rng));
    const LawOutput out = computeLaw(s, m.view, law, state, kDt, false, k % 17 == 0, Twist::Zero());
    if (k > 500) {
      ASSERT_EQ(out.slow_weight, Scalar(1)) << "step " << k;
    }
  }
}

// Far from s* (a start's transient) κ and κ_u add at most κ × the bound + κ_u × theirs: the paper's
// λ ε drives there.
TEST(IlvsPlus, TheKappaTermIsBoundedFarFromTheTarget) {
  const PlusModel m(1, 0);
  const LawConfig law = plusLaw(m);
  LawState state;
  const LawOutput out = computeLaw(offset(300, -250), m.view, law, state, kDt, false, true, Twist::Zero());
  ASSERT_GT(out.epsilon.head<2>().cwiseAbs().minCoeff(), law.plus_error_bound(0)) << "the offset is beyond the bound";
  const Twist kappa_term = -(out.compensation + state.kalman.disturbance);
  for (int i = 0; i < kTwistDim; ++i) {
    const Scalar most = m.tables.error_gain * law.plus_error_bound(i) + law.plus_untrusted_gain * law.plus_untrusted_bound(i);
    EXPECT_LE(std::abs(kappa_term(i)), most * Scalar(1.0001)) << "axis " << i;
  }
  EXPECT_NEAR(std::abs(kappa_term(0)),
              m.tables.error_gain * law.plus_error_bound(0) + law.plus_untrusted_gain * law.plus_untrusted_bound(0), 1e-6)
      << "saturated, not zero";
}

// τ below ½ is not trust: no share of the slow filter is blended in.
TEST(IlvsPlus, TrustBelowOneHalfIsNoTrust) {
  const PlusModel trusted(Scalar(0.49), 1), faded(Scalar(0.49), 0);
  const LawConfig law = plusLaw(trusted);
  LawState a, b;
  for (int k = 0; k < 100; ++k) {
    const FeatureVector s = offset(2, 2 + 0.03 * k);
    const LawOutput x = computeLaw(s, trusted.view, law, a, kDt, false, k % 17 == 0, Twist::Zero());
    const LawOutput y = computeLaw(s, faded.view, law, b, kDt, false, k % 17 == 0, Twist::Zero());
    ASSERT_EQ(x.compensation, y.compensation) << "step " << k;
  }
}

// The closed loop on ε̇ = v + d (a constant target motion d, the camera obeying its command): with
// the slow filter trusted, ε goes to 0 and d̂_s to d on every axis.
TEST(IlvsPlus, TracksAConstantTargetMotionToZeroError) {
  const PlusModel m(1, 1);
  const LawConfig law = plusLaw(m);
  const GeometryTables& g = *defaultModel().geometry;
  Twist d;
  d << Scalar(-0.05), Scalar(0.02), Scalar(0.004), Scalar(0.01), Scalar(-0.01), Scalar(0.03);
  Twist epsilon = Twist::Zero(), command = Twist::Zero();
  LawState state;
  // The law sees s = s* + L̂⁺ᵀ (L̂⁺ L̂⁺ᵀ)⁻¹ ε: features whose L̂⁺ e is ε.
  const Eigen::Matrix<double, kTwistDim, kFeatureDim> lplus =
      Eigen::Map<const Eigen::Matrix<Scalar, kTwistDim, kFeatureDim, Eigen::RowMajor>>(&g.lplus[0][0]).cast<double>();
  const Eigen::Matrix<Scalar, kFeatureDim, kTwistDim> l =
      (lplus.transpose() * (lplus * lplus.transpose()).inverse()).cast<Scalar>();
  for (int k = 0; k < 10 * 500; ++k) {
    const FeatureVector s = Eigen::Map<const FeatureVector>(g.desired_px) + l * epsilon;
    const LawOutput out = computeLaw(s, m.view, law, state, kDt, false, k % 17 == 0, command);
    ASSERT_TRUE(out.velocity.allFinite());
    command = out.velocity;
    epsilon += (command + d) * kDt;
  }
  EXPECT_LT(epsilon.cwiseAbs().maxCoeff(), Scalar(1e-4)) << epsilon.transpose();
  EXPECT_TRUE(state.slow.disturbance.isApprox(d, Scalar(0.05))) << state.slow.disturbance.transpose();
}

// The filters model the camera's own motion through M = L̂⁺ L(s, Z*): a camera moving at a constant
// twist over a still tag seen as at a start, turned 25° and some 150 px off s* (where L̂⁺ L(s, Z*)
// is far from I), is not taken for target motion. The features move by ṡ = L(s, Z*) v, the
// filters' model without its error in Z; the law holds each set for 17 steps and is told v: d̂_f
// stays near 0, where the model ε̇ = v + d of the constant L̂⁺ alone would take (M − I) v for the
// target's motion.
TEST(IlvsPlus, TheCamerasOwnMotionAtAYawedStartIsNotTakenForTargetMotion) {
  const PlusModel m(1, 0);
  const LawConfig law = plusLaw(m);
  const GeometryTables& g = *defaultModel().geometry;
  const CameraIntrinsicsT<double> camera{g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px,
                                         g.camera.width_px, g.camera.height_px};
  const double yaw = 25.0 * 3.14159265358979 / 180.0;
  FeatureVectorT<double> s;
  for (int c = 0; c < kCorners; ++c) {
    const double du = g.desired_px[2 * c] - camera.cx_px, dv = g.desired_px[2 * c + 1] - camera.cy_px;
    s(2 * c) = camera.cx_px + 120 + std::cos(yaw) * du - std::sin(yaw) * dv;
    s(2 * c + 1) = camera.cy_px - 90 + std::sin(yaw) * du + std::cos(yaw) * dv;
  }
  Twist v;
  v << Scalar(0.01), Scalar(-0.005), Scalar(0.005), Scalar(0.05), Scalar(-0.05), Scalar(0.05);
  FeatureVector held = s.cast<Scalar>();
  LawState state;
  for (int k = 0; k < 250; ++k) {
    const bool fresh = k % 17 == 0;
    if (fresh) held = s.cast<Scalar>();
    const LawOutput out = computeLaw(held, m.view, law, state, kDt, false, fresh, v);
    ASSERT_TRUE(out.velocity.allFinite());
    s += interactionMatrixPx<double>(s, g.depth_m, camera) * v.cast<double>() * kDt;
  }
  const Eigen::Matrix<double, kTwistDim, kTwistDim> map =
      Eigen::Map<const Eigen::Matrix<Scalar, kTwistDim, kFeatureDim, Eigen::RowMajor>>(&g.lplus[0][0]).cast<double>() *
      interactionMatrixPx<double>(s, g.depth_m, camera);
  const double misattributed = ((map - Eigen::Matrix<double, kTwistDim, kTwistDim>::Identity()) * v.cast<double>()).norm();
  ASSERT_GT(misattributed, 0.2 * v.norm());  // the set-up: the constant-L̂⁺ model would be far off here
  EXPECT_LT(state.kalman.disturbance.norm(), 0.05 * misattributed) << state.kalman.disturbance.transpose();
}

// The trust GMR is evaluated once per feature set, in the step after the set (its own step updates
// the filters): there τ and w are the GMR's on the set's x, and in every other step they are held.
// x is formed in the set's own step: (ε, Δ) raw, or, for a model trained so (input_normalized),
// in units of the noise, (ε/√r̂, Δ/√p_dd,f) with r̂ = σ̂² r₁ and p_dd,f the fast filter's variance of
// d̂ after that step. Sets 17 steps apart, and from step 1500 on pairs of sets in consecutive steps,
// whose second is evaluated in its own step (so again at k % 17 == 1). With the default model's own
// trust GMR (12 → 1), so the trust and the fade vary; and with that model's x formed the other way
// (its flag flipped), so both forms are checked whichever the checked-in model was trained with.
TEST(IlvsPlus, TheTrustIsEvaluatedOncePerSetInTheStepAfterIt) {
  const ModelView default_model = defaultModel();
  ASSERT_TRUE(default_model.hasIlvsPlus());
  IlvsPlusTables flipped = *default_model.plus;
  flipped.input_normalized = flipped.input_normalized != 0 ? 0 : 1;
  ModelView flipped_model = default_model;
  flipped_model.plus = &flipped;
  flipped_model.crc32 = modelCrc(flipped_model);
  for (const ModelView* model_ptr : {&default_model, static_cast<const ModelView*>(&flipped_model)}) {
    const ModelView& model = *model_ptr;
    const bool normalized = model.plus->input_normalized != 0;
    SCOPED_TRACE(normalized ? "x in units of the noise" : "x = (ε, Δ)");
    LawConfig law;
    law.mode = CompensationMode::kIlvsPlus;
    setIlvsPlusFilters(*model.geometry, *model.plus, law);
    LawState state;
    Twist command = Twist::Zero();
    int evaluated = 0, trusted = 0;
    Scalar held_trust = 0, held_fade = 0;
    Eigen::Matrix<Scalar, kIlvsPlusInputDim, 1> x = Eigen::Matrix<Scalar, kIlvsPlusInputDim, 1>::Zero();
    FeatureVector s = offset(0, 0);
    for (int k = 0; k < 3000; ++k) {
      const bool fresh = k % 17 == 0 || (k >= 1500 && k % 17 == 1);
      if (fresh) s = offset(2 * std::sin(0.004 * k), 1.5 * std::cos(0.003 * k));  // held between sets, as the controller does
      const LawOutput out = computeLaw(s, model, law, state, kDt, false, fresh, command);
      ASSERT_EQ(out.gmr_status, GmrStatus::kOk);
      if (fresh) {  // the set's x from this step's quantities (the noise the filters assumed, p_dd)
        const Twist delta = out.fast_motion - out.slow_motion;
        if (normalized) {
          const Scalar assumed = model.plus->estimate_noise != 0
                                     ? std::max(state.sensor.noise_var_px2, law.plus_model_noise_var_px2)
                                     : law.plus_model_noise_var_px2;
          x.head<kTwistDim>() = out.epsilon.cwiseProduct(law.plus_unit_inverse_std) / std::sqrt(assumed);
          x.tail<kTwistDim>() = delta.array() / state.kalman.p_dd.array().sqrt();
        } else {
          x << out.epsilon, delta;
        }
      }
      if (out.trust_evaluated) {  // formed, with the GMR, in the step that evaluates the set
        ASSERT_TRUE(out.trust_input.isApprox(x, Scalar(1e-6))) << "step " << k << ": " << out.trust_input.transpose();
      }
      if (k % 17 == 1) {
        Eigen::Matrix<Scalar, kIlvsPlusOutputDim, 1> trust;
        Scalar log_density = 0;
        ASSERT_EQ(evaluateGmr(model.plus_gmr, x, trust, &log_density), GmrStatus::kOk);
        ASSERT_EQ(out.trust, std::min(std::max(trust(0), Scalar(0)), Scalar(1))) << "step " << k;
        ASSERT_EQ(out.fade, ilvsPlusFade(*model.plus, log_density)) << "step " << k;
        evaluated += out.trust != held_trust;
      } else {
        ASSERT_EQ(out.trust, held_trust) << "step " << k << ": the trust changed without an evaluation";
        ASSERT_EQ(out.fade, held_fade) << "step " << k;
      }
      held_trust = out.trust;
      held_fade = out.fade;
      trusted += out.slow_weight > 0;
      command = out.velocity * Scalar(0.5);
    }
    EXPECT_GT(evaluated, 150) << "the evaluations gave new values (of 177 evaluations)";
    if (model_ptr == &default_model) {
      EXPECT_GT(trusted, 0) << "the trust never passed ½: the test did not exercise it";
    }
  }
}

// A non-finite ε never reaches the filters, and the compensation stays finite.
TEST(IlvsPlus, NonFiniteFeaturesNeverReachTheState) {
  const PlusModel m(1, 1);
  const LawConfig law = plusLaw(m);
  LawState state;
  computeLaw(offset(2, 1), m.view, law, state, kDt, false, true, Twist::Zero());
  const LawState before = state;
  FeatureVector s = offset(2, 1);
  s(3) = std::numeric_limits<Scalar>::quiet_NaN();
  const LawOutput out = computeLaw(s, m.view, law, state, kDt, false, true, Twist::Zero());
  EXPECT_NE(out.gmr_status, GmrStatus::kOk);
  EXPECT_EQ(out.fade, Scalar(0));
  EXPECT_TRUE(state.kalman.disturbance.allFinite());
  EXPECT_TRUE(state.slow.disturbance.allFinite());
  EXPECT_TRUE(state.slow.epsilon.allFinite());
  EXPECT_EQ(state.slow.disturbance, before.slow.disturbance + Twist::Zero()) << "a NaN set moved the slow filter's estimate";
}

// --- The sensor estimate (IlvsPlusSensor) ------------------------------------------------------

// A 30 Hz camera on the 2 ms control grid: step k carries a set when t has reached the next frame.
struct Camera30Hz {
  double next_s = 0;
  bool tick(long k) {
    if (double(k) * double(kDt) + 1e-9 < next_s) return false;
    next_s += 1.0 / 30;
    return true;
  }
};

// The corner noise σ̂ from the sets' second difference: the camera at rest (no command), features
// s* + Gaussian noise of σ per coordinate, 30 Hz sets stamped with their camera time. Over 8–12 s
// LawOutput::noise_px is within ±15 % of σ, for σ below, at and above the model's σ₀ = 0.5 px.
// With the target moving at a constant velocity (every corner drifting 8 px/s along u and 3 px/s
// along v, from −48 px to +48 px: as far as the loop's tracking gate lets ε go) the second
// difference cancels the rate and the estimate is still within ±15 %.
TEST(IlvsPlus, TheNoiseEstimateFindsTheCornerNoise) {
  const PlusModel m(Scalar(0.8), 1);
  const LawConfig law = plusLaw(m);
  ASSERT_NEAR(law.plus_model_noise_var_px2, 0.25, 1e-4) << "the default filters' r: 0.5 px of noise";
  for (const bool moving : {false, true}) {
    for (const double sigma : {0.2, 1.0, 2.0}) {
      SCOPED_TRACE(std::string(moving ? "moving target" : "still target") + ", σ = " + std::to_string(sigma));
      std::mt19937 rng(static_cast<unsigned>(100 * sigma) + (moving ? 7 : 0));
      std::normal_distribution<double> noise(0, sigma);
      LawState state;
      Camera30Hz camera;
      FeatureVector held = offset(0, 0);
      double estimate_sum = 0;
      int estimates = 0;
      Scalar last_noise = 0;
      for (long k = 0; k < long(12.0 / kDt); ++k) {
        const double t = double(k) * double(kDt);
        const bool fresh = camera.tick(k);
        if (fresh) {
          held = moving ? offset(-48 + 8 * t, -18 + 3 * t) : offset(0, 0);
          for (int i = 0; i < kFeatureDim; ++i) held(i) += Scalar(noise(rng));
        }
        const LawOutput out = computeLaw(held, m.view, law, state, kDt, false, fresh, Twist::Zero(), timingAt(k));
        ASSERT_TRUE(std::isfinite(out.noise_px));
        if (!fresh) continue;
        if (t >= 8) {
          estimate_sum += double(out.noise_px);
          ++estimates;
        }
        last_noise = out.noise_px;
      }
      const double mean_estimate = estimate_sum / estimates;
      std::printf("%s, sigma %.1f px: noise_px %.3f over 8-12 s (last %.3f)\n", moving ? "moving" : "still", sigma,
                  mean_estimate, double(last_noise));
      EXPECT_NEAR(mean_estimate, sigma, 0.15 * sigma);
      EXPECT_NEAR(last_noise, sigma, 0.15 * sigma);
    }
  }
}

// Without the sets' camera times (SetTiming's default: every set at camera time 0) no period is
// measured and σ̂ stays at the model's σ₀; so does it with a model trained before the estimate
// (estimate_noise = 0), whatever the noise.
TEST(IlvsPlus, TheNoiseEstimateNeedsCameraTimesAndAModelThatUsesIt) {
  const PlusModel estimating(Scalar(0.8), 1), fixed(Scalar(0.8), 1, false);
  for (const PlusModel* m : {&estimating, &fixed}) {
    const LawConfig law = plusLaw(*m);
    const bool timed = m == &fixed;  // the fixed model gets the camera times, the other does not
    std::mt19937 rng(3);
    std::normal_distribution<double> noise(0, 2.0);
    LawState state;
    Camera30Hz camera;
    FeatureVector held = offset(0, 0);
    LawOutput out;
    for (long k = 0; k < long(4.0 / kDt); ++k) {
      const bool fresh = camera.tick(k);
      if (fresh) {
        held = offset(0, 0);
        for (int i = 0; i < kFeatureDim; ++i) held(i) += Scalar(noise(rng));
      }
      out = computeLaw(held, m->view, law, state, kDt, false, fresh, Twist::Zero(), timed ? timingAt(k) : SetTiming{});
    }
    EXPECT_FLOAT_EQ(out.noise_px, std::sqrt(law.plus_model_noise_var_px2)) << (timed ? "estimate_noise = 0" : "no camera times");
    if (!timed) {
      EXPECT_EQ(out.period_s, Scalar(0)) << "no camera times, no period";
    }
    if (timed) {
      EXPECT_NEAR(out.period_s, 1.0 / 30, 1e-3) << "the period is measured either way";
    }
  }
}

// --- The depth from the tag's image area (IlvsPlusCameraModel::depth_ratio) ----------------------

// The tag imaged at `area_ratio` of s*'s area, around s*'s centre (the camera further away or nearer).
FeatureVector scaledTag(double area_ratio) {
  const GeometryTables& g = *defaultModel().geometry;
  double cu = 0, cv = 0;
  for (int c = 0; c < kCorners; ++c) {
    cu += g.desired_px[2 * c] / kCorners;
    cv += g.desired_px[2 * c + 1] / kCorners;
  }
  const double k = std::sqrt(area_ratio);
  FeatureVector s;
  for (int c = 0; c < kCorners; ++c) {
    s(2 * c) = Scalar(cu + k * (g.desired_px[2 * c] - cu));
    s(2 * c + 1) = Scalar(cv + k * (g.desired_px[2 * c + 1] - cv));
  }
  return s;
}

// M v for a pure v_x: at s* it is (v_x, 0, ...) (M* = I there); at a tag of half s*'s area the
// camera is √2 × Z* away, a point's translation columns of L scale with 1/Z, and so M v scales by
// √(1/2). Seen in the law's own record of the camera's motion in ε (LawState::motion, ∫ M v dt)
// after one step with that command.
TEST(IlvsPlus, TheCamerasMotionInEpsilonScalesWithTheDepthFromTheTagsArea) {
  const PlusModel m(1, 0);
  const LawConfig law = plusLaw(m);
  Twist v = Twist::Zero();
  v(0) = Scalar(0.02);
  auto motionAfterOneStep = [&](const FeatureVector& s) {
    LawState state;
    computeLaw(s, m.view, law, state, kDt, false, true, v);
    return std::make_pair(Twist(state.motion.total / kDt), state.camera.depth_ratio);  // evaluated: state dies here
  };
  const auto [at_desired, k_desired] = motionAfterOneStep(offset(0, 0));
  const auto [at_half, k_half] = motionAfterOneStep(scaledTag(0.5));
  const auto [at_double, k_double] = motionAfterOneStep(scaledTag(2.0));
  EXPECT_NEAR(k_desired, 1, 1e-5);
  EXPECT_NEAR(k_half, std::sqrt(0.5), 1e-4);
  EXPECT_NEAR(k_double, std::sqrt(2.0), 1e-4);
  EXPECT_NEAR(at_desired(0), v(0), 1e-4 * v(0));
  EXPECT_NEAR(at_half(0), std::sqrt(0.5) * at_desired(0), 1e-4 * v(0));
  EXPECT_NEAR(at_double(0), std::sqrt(2.0) * at_desired(0), 1e-4 * v(0));
  for (int i = 1; i < kTwistDim; ++i) {
    EXPECT_NEAR(at_half(i), 0, 1e-3 * v(0)) << "axis " << i << ": a centred tag, a pure v_x moves ε along x only";
  }
}

// And through the filters: the camera moves at a constant pure v_x over a still tag imaged at half
// s*'s area (Z = √2 Z*); the features move by ṡ = L(s, Z) v. With the depth from the area the fast
// filter's d̂ stays near 0; a model at Z* would take (1 − √(1/2)) v_x ≈ 0.29 v_x for target motion.
TEST(IlvsPlus, AFartherTagsImageMotionIsNotTakenForTargetMotion) {
  const PlusModel m(1, 0);
  const LawConfig law = plusLaw(m);
  const GeometryTables& g = *defaultModel().geometry;
  const CameraIntrinsicsT<double> camera{g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px,
                                         g.camera.width_px, g.camera.height_px};
  const double depth = std::sqrt(2.0) * g.depth_m;
  Twist v = Twist::Zero();
  v(0) = Scalar(0.02);
  FeatureVectorT<double> s = scaledTag(0.5).cast<double>();
  FeatureVector held = s.cast<Scalar>();
  LawState state;
  for (int k = 0; k < 400; ++k) {
    const bool fresh = k % 17 == 0;
    if (fresh) held = s.cast<Scalar>();
    const LawOutput out = computeLaw(held, m.view, law, state, kDt, false, fresh, v, timingAt(k));
    ASSERT_TRUE(out.velocity.allFinite());
    s += interactionMatrixPx<double>(s, depth, camera) * v.cast<double>() * kDt;
  }
  const double misattributed = (1 - std::sqrt(0.5)) * double(v(0));
  EXPECT_NEAR(state.camera.depth_ratio, std::sqrt(0.5), 1e-3);
  EXPECT_LT(state.kalman.disturbance.norm(), 0.1 * misattributed) << state.kalman.disturbance.transpose();
}

// A model's ILVS+ tables are validated and covered by its CRC, κ included.
TEST(IlvsPlus, TablesAreValidatedAndInTheCrc) {
  PlusModel m(1, 1);
  const std::uint32_t crc = m.view.crc32;
  m.tables.error_gain = Scalar(1.5);
  EXPECT_NE(modelCrc(m.view), crc);
  m.tables.error_gain = Scalar(-1);
  EXPECT_EQ(validateModel(m.view), ModelCheck::kBadIlvsPlus);
  m.tables.error_gain = 1;
  m.tables.slow_process_noise[2] = 0;
  EXPECT_EQ(validateModel(m.view), ModelCheck::kBadIlvsPlus);
  m.tables.slow_process_noise[2] = Scalar(1e-9);
  std::swap(m.tables.fade_full_log_density, m.tables.fade_zero_log_density);
  EXPECT_EQ(validateModel(m.view), ModelCheck::kBadIlvsPlus);
  std::swap(m.tables.fade_full_log_density, m.tables.fade_zero_log_density);
  m.reseal();
  ASSERT_EQ(validateModel(m.view), ModelCheck::kOk);
  // The flags and the trained sensor: in the CRC, the flags 0 or 1, each range 0 <= low <= high.
  const std::uint32_t sealed = m.view.crc32;
  Scalar* const values[] = {&m.tables.input_normalized, &m.tables.estimate_noise, &m.tables.delay_update,
                            &m.tables.sensor_noise_px[1], &m.tables.sensor_latency_s[0], &m.tables.sensor_period_s[1]};
  for (Scalar* value : values) {
    const Scalar kept = *value;
    *value = kept == 0 ? Scalar(0.5) : kept * Scalar(0.5);  // a valid range, or a flag neither 0 nor 1
    EXPECT_NE(modelCrc(m.view), sealed);
    *value = kept;
  }
  for (Scalar* flag : {&m.tables.input_normalized, &m.tables.estimate_noise, &m.tables.delay_update}) {
    const Scalar kept = *flag;
    *flag = Scalar(0.5);
    m.reseal();
    EXPECT_EQ(validateModel(m.view), ModelCheck::kBadIlvsPlus);
    *flag = kept;
  }
  for (Scalar* range : {m.tables.sensor_noise_px, m.tables.sensor_latency_s, m.tables.sensor_period_s}) {
    const Scalar low = range[0], high = range[1];
    range[0] = Scalar(1), range[1] = Scalar(0.5);  // low above high
    m.reseal();
    EXPECT_EQ(validateModel(m.view), ModelCheck::kBadIlvsPlus);
    range[0] = Scalar(-0.1), range[1] = Scalar(0.5);  // negative
    m.reseal();
    EXPECT_EQ(validateModel(m.view), ModelCheck::kBadIlvsPlus);
    range[0] = low, range[1] = high;
  }
  m.reseal();
  EXPECT_EQ(validateModel(m.view), ModelCheck::kOk);
}

}  // namespace
}  // namespace ilvs
