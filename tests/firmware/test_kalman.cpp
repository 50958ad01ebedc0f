// The Kalman feedforward of kKalman on its own (control_law.hpp): stepKalman() fed synthetic ε at
// the controller's timing (500 Hz predictions, a fresh set at 30 Hz), with the default noise model.
// The closed loops are in test_controller.cpp (ControllerLoop.Kalman*).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include "ilvs/control_law.hpp"
#include "model/default_model.hpp"

namespace ilvs {
namespace {

// The default model's geometry without its GMR tables: what the non-learned modes need.
const ModelView& geometryOnly() {
  static const ModelView view = [] {
    ModelView v;
    v.geometry = defaultModel().geometry;
    return v;
  }();
  return view;
}

constexpr double kDt = 0.002;       // control period [s]
constexpr double kFrameDt = 1.0 / 30;  // camera period [s]
constexpr double kTwoPi = 6.283185307179586;

// The kinematic loop's frame schedule: step k carries a fresh set when t has reached the next frame.
struct FrameClock {
  double next_s = 0;
  bool tick(long step) {
    const double t = step * kDt;
    if (t + 1e-9 < next_s) return false;
    next_s += kFrameDt;
    return true;
  }
};

Twist twistOf(double a, double b, double c, double d, double e, double f) {
  Twist t;
  t << Scalar(a), Scalar(b), Scalar(c), Scalar(d), Scalar(e), Scalar(f);
  return t;
}

// A target velocity in ε of the size each axis sees on the belt (x: up to 0.1 m/s).
const Twist kTargetRate = twistOf(-0.1, 0.03, -0.01, 0.02, -0.02, 0.05);  // [m/s, rad/s]

using Noise = std::normal_distribution<double>;

TEST(Kalman, DefaultMeasurementVarianceIsHalfAPixelThroughTheDefaultLplus) {
  const Twist r = kalmanMeasurementVariance(*defaultModel().geometry, Scalar(0.5));
  const KalmanConfig config;
  for (int i = 0; i < kTwistDim; ++i) {
    EXPECT_NEAR(config.measurement_variance(i), r(i), 1e-3 * r(i)) << "axis " << i;
    EXPECT_EQ(config.initial_epsilon_variance(i), config.measurement_variance(i)) << "axis " << i;
  }
  // Not the naive (0.5 px · Z*/f)² ≈ 1.1e-9 m² of a common-mode shift: i.i.d. corner noise is
  // mostly a keystone pattern, which L̂⁺ reads as a large v_x/ω_y (and v_y/ω_x) ambiguity.
  EXPECT_GT(r(0), 100 * std::pow(0.5 * defaultModel().geometry->depth_m / defaultModel().geometry->camera.fx_px, 2));
}

TEST(Kalman, StartsFromTheFirstMeasurement) {
  const KalmanConfig config;
  KalmanState state;
  const Twist epsilon = twistOf(0.01, -0.02, 0.003, 0.1, -0.05, 0.2);
  stepKalman(config, state, epsilon, Twist::Constant(Scalar(0.3)), Scalar(kDt), false);  // even if not fresh
  ASSERT_TRUE(state.started);
  EXPECT_EQ(state.epsilon, epsilon);
  EXPECT_TRUE(state.disturbance.isZero(0));
  EXPECT_EQ(state.p_ee, config.initial_epsilon_variance);
  EXPECT_TRUE(state.p_ed.isZero(0));
  EXPECT_EQ(state.p_dd, config.initial_disturbance_variance);
}

// Target at constant d, camera still (v = 0). Noise-free: d̂ is within 1 % of d after 1 s.
// With 0.5 px-equivalent noise on ε: after 2 s every |d̂ᵢ − dᵢ| < 4 √p_dd,ᵢ (the filter's own
// bound), and the x error's RMS over 2–30 s is below 8 mm/s (8 % of the belt's top speed).
TEST(Kalman, EstimatesAConstantTargetVelocityWithTheCameraStill) {
  const KalmanConfig config;
  const Twist epsilon0 = twistOf(0.002, -0.001, 0.0005, 0.01, 0.02, -0.03);
  for (bool noisy : {false, true}) {
    std::mt19937 rng(7);
    Noise noise(0.0, 1.0);
    KalmanState state;
    FrameClock clock;
    double sum_sq_x = 0;
    long samples = 0;
    double worst_ratio = 0;   // max over t ≥ 2 s of |d̂ − d| / √p_dd
    double error_at_1s = 0;   // max relative error once t ≥ 1 s (noise-free run)
    for (long k = 0; k < long(30.0 / kDt); ++k) {
      const double t = k * kDt;
      const bool fresh = clock.tick(k);
      Twist epsilon = epsilon0 + kTargetRate * Scalar(t);
      if (noisy)
        for (int i = 0; i < kTwistDim; ++i) epsilon(i) += Scalar(std::sqrt(config.measurement_variance(i)) * noise(rng));
      stepKalman(config, state, epsilon, Twist::Zero(), Scalar(kDt), fresh);
      const Twist error = state.disturbance - kTargetRate;
      if (!noisy && t >= 1.0)
        error_at_1s = std::max(error_at_1s, double(error.cwiseQuotient(kTargetRate).cwiseAbs().maxCoeff()));
      if (noisy && t >= 2.0) {
        worst_ratio = std::max(worst_ratio, double(error.cwiseAbs().cwiseQuotient(state.p_dd.cwiseSqrt()).maxCoeff()));
        sum_sq_x += double(error(0)) * double(error(0));
        ++samples;
      }
    }
    if (!noisy) {
      EXPECT_LT(error_at_1s, 0.01);
    } else {
      const double rms_x = std::sqrt(sum_sq_x / double(samples));
      std::printf("noisy: worst |d̂ − d| / √p_dd = %.2f, x RMS error %.4f m/s (√p_dd,x = %.4f)\n", worst_ratio, rms_x,
                  double(std::sqrt(state.p_dd(0))));
      EXPECT_LT(worst_ratio, 4.0);
      EXPECT_LT(rms_x, 0.008);
    }
  }
}

// The camera moves by the commanded v (known to the filter), the target is still or moves at d:
// d̂ converges to d, not to v + d. The same data with the command withheld gives d̂ ≈ v + d, so the
// test can tell the difference.
TEST(Kalman, TheCamerasOwnMotionIsNotTargetMotion) {
  const KalmanConfig config;
  for (bool target_moves : {false, true}) {
    const Twist d = target_moves ? kTargetRate : Twist::Zero();
    KalmanState told;     // gets the command
    KalmanState blind;    // gets v = 0
    FrameClock clock;
    Twist epsilon = twistOf(0.004, 0.002, -0.001, 0.01, -0.01, 0.02);
    double told_error = 0;
    double blind_error = 0;
    Twist v = Twist::Zero();
    for (long k = 0; k < long(10.0 / kDt); ++k) {
      const double t = k * kDt;
      const bool fresh = clock.tick(k);
      stepKalman(config, told, epsilon, v, Scalar(kDt), fresh);
      stepKalman(config, blind, epsilon, Twist::Zero(), Scalar(kDt), fresh);
      if (t >= 2.0) {
        told_error = std::max(told_error, double((told.disturbance - d).cwiseAbs().maxCoeff()));
        blind_error = std::max(blind_error, double((blind.disturbance - d).cwiseAbs().maxCoeff()));
      }
      // The next period's command: a steady 0.05 m/s (rad/s) plus a 0.5 Hz swing, held for dt.
      v = Twist::Constant(Scalar(0.05 + 0.04 * std::sin(kTwoPi * 0.5 * t)));
      epsilon += (v + d) * Scalar(kDt);  // ε̇ = v + d, exactly the filter's model
    }
    EXPECT_LT(told_error, 2e-3) << "target moves: " << target_moves;
    EXPECT_GT(blind_error, 0.01) << "target moves: " << target_moves;
  }
}

// Truth drawn from the filter's own model (d a random walk of density q, ε noise r), camera driven
// by the law v = −λ ε̂ − d̂, 200 s: P stays positive definite at every step (it is symmetric by
// construction: 3 stored entries), reaches the same periodic steady state (float does not drift),
// and the estimation error is consistent with P (mean NEES ≈ 2, the state's dimension).
TEST(Kalman, CovarianceStaysPositiveDefiniteAndMatchesTheErrors) {
  const KalmanConfig config;
  std::mt19937 rng(2024);
  Noise noise(0.0, 1.0);
  KalmanState state;
  FrameClock clock;
  Eigen::Matrix<double, kTwistDim, 1> eps = Eigen::Matrix<double, kTwistDim, 1>::Zero();
  Eigen::Matrix<double, kTwistDim, 1> d = kTargetRate.cast<double>();
  Twist v = Twist::Zero();
  const long steps = long(200.0 / kDt);
  const long period = 50;  // the 30 Hz frames repeat on the 500 Hz grid every 50 steps (0.1 s)
  KalmanState at_100s;
  double nees_sum = 0;
  long nees_count = 0;
  double min_det_ratio = std::numeric_limits<double>::infinity();
  for (long k = 0; k < steps; ++k) {
    const bool fresh = clock.tick(k);
    Twist measured;
    for (int i = 0; i < kTwistDim; ++i) measured(i) = Scalar(eps(i) + std::sqrt(config.measurement_variance(i)) * noise(rng));
    stepKalman(config, state, measured, v, Scalar(kDt), fresh);
    for (int i = 0; i < kTwistDim; ++i) {
      const double pee = state.p_ee(i), ped = state.p_ed(i), pdd = state.p_dd(i);
      const double det = pee * pdd - ped * ped;
      ASSERT_GT(pee, 0) << "step " << k << " axis " << i;
      ASSERT_GT(pdd, 0) << "step " << k << " axis " << i;
      ASSERT_GT(det, 0) << "step " << k << " axis " << i;
      min_det_ratio = std::min(min_det_ratio, det / (pee * pdd));  // 1 − correlation²
      if (k * kDt >= 10.0) {
        const double ee = double(state.epsilon(i)) - eps(i), ed = double(state.disturbance(i)) - d(i);
        nees_sum += (pdd * ee * ee - 2 * ped * ee * ed + pee * ed * ed) / det;  // [ee ed] P⁻¹ [ee ed]ᵀ
        ++nees_count;
      }
    }
    if (k == steps / 2 - 1) at_100s = state;  // the state after as many whole 0.1 s patterns as at the end
    // Truth over the period: ε̇ = v + d, ḋ = w, with the exact discrete noise Q = q [[dt³/3, dt²/2], [dt²/2, dt]].
    v = -Scalar(2) * state.epsilon - state.disturbance;
    for (int i = 0; i < kTwistDim; ++i) {
      const double q = config.process_noise(i);
      const double l11 = std::sqrt(q * kDt * kDt * kDt / 3), l21 = q * kDt * kDt / 2 / l11,
                   l22 = std::sqrt(q * kDt - l21 * l21);
      const double n1 = noise(rng), n2 = noise(rng);
      eps(i) += (double(v(i)) + d(i)) * kDt + l11 * n1;
      d(i) += l21 * n1 + l22 * n2;
    }
  }
  ASSERT_EQ(steps / 2 % period, 0) << "P compared at the same phase of the frame pattern";
  const double nees = nees_sum / double(nees_count);
  std::printf("mean NEES %.3f (expected 2), min 1 − corr² %.2e\n", nees, min_det_ratio);
  EXPECT_GT(nees, 1.7);
  EXPECT_LT(nees, 2.3);
  for (int i = 0; i < kTwistDim; ++i) {
    EXPECT_NEAR(state.p_ee(i), at_100s.p_ee(i), 1e-3 * at_100s.p_ee(i)) << "axis " << i;
    EXPECT_NEAR(state.p_ed(i), at_100s.p_ed(i), 1e-3 * std::abs(at_100s.p_ed(i))) << "axis " << i;
    EXPECT_NEAR(state.p_dd(i), at_100s.p_dd(i), 1e-3 * at_100s.p_dd(i)) << "axis " << i;
  }
}

TEST(Kalman, NonFiniteInputNeverReachesTheState) {
  const KalmanConfig config;
  const Scalar nan = std::numeric_limits<Scalar>::quiet_NaN();
  const Scalar inf = std::numeric_limits<Scalar>::infinity();
  // Not started: a non-finite ε starts nothing.
  KalmanState state;
  stepKalman(config, state, Twist::Constant(nan), Twist::Zero(), Scalar(kDt), true);
  EXPECT_FALSE(state.started);
  // Started and tracking a moving target.
  FrameClock clock;
  long k = 0;
  for (; k < 500; ++k) stepKalman(config, state, kTargetRate * Scalar(k * kDt), Twist::Zero(), Scalar(kDt), clock.tick(k));
  const KalmanState before = state;
  Twist bad_epsilon = kTargetRate * Scalar(k * kDt);
  bad_epsilon(2) = nan;
  stepKalman(config, state, bad_epsilon, Twist::Zero(), Scalar(kDt), true);  // fresh but not a measurement
  EXPECT_EQ(state.disturbance, before.disturbance);
  EXPECT_TRUE(state.epsilon.isApprox(before.epsilon + before.disturbance * Scalar(kDt))) << "predicted only";
  const KalmanState predicted = state;
  Twist bad_command = Twist::Zero();
  bad_command(4) = inf;
  stepKalman(config, state, bad_epsilon, bad_command, Scalar(kDt), false);  // period skipped
  EXPECT_EQ(state.epsilon, predicted.epsilon);
  EXPECT_EQ(state.p_ee, predicted.p_ee);
  bad_command(4) = -inf;
  bad_command(0) = nan;
  stepKalman(config, state, bad_epsilon, bad_command, Scalar(kDt), true);
  EXPECT_EQ(state.epsilon, predicted.epsilon);
  EXPECT_EQ(state.disturbance, predicted.disturbance);
  // Through the law: a NaN feature makes the command non-finite (the controller's check stops on
  // it), the compensation stays finite and the filter keeps working afterwards.
  LawConfig law;
  law.mode = CompensationMode::kKalman;
  LawState law_state;
  law_state.kalman = state;
  const GeometryTables& g = *defaultModel().geometry;
  FeatureVector s = Eigen::Map<const FeatureVector>(g.desired_px);
  s(3) = nan;
  const LawOutput out = computeLaw(s, geometryOnly(), law, law_state, Scalar(kDt), false, true, Twist::Zero());
  EXPECT_FALSE(out.velocity.allFinite());
  EXPECT_TRUE(out.compensation.allFinite());
  EXPECT_EQ(law_state.kalman.disturbance, state.disturbance);
  s(3) = g.desired_px[3];
  const LawOutput good = computeLaw(s, geometryOnly(), law, law_state, Scalar(kDt), false, true, Twist::Zero());
  EXPECT_TRUE(good.velocity.allFinite());
  EXPECT_NE(law_state.kalman.disturbance, state.disturbance) << "updated again";
}

TEST(Kalman, CompensationIsMinusTheEstimateClampedToTheLimit) {
  LawConfig law;
  law.mode = CompensationMode::kKalman;
  law.kalman.limit = twistOf(0.5, 0.5, 0.5, 0.2, 0.2, 0.2);
  LawState state;
  state.kalman.started = true;
  state.kalman.p_ee = law.kalman.initial_epsilon_variance;
  state.kalman.p_dd = law.kalman.initial_disturbance_variance;
  state.kalman.disturbance = twistOf(0.8, -0.8, 0.1, -0.1, 0.3, -0.25);
  const GeometryTables& g = *defaultModel().geometry;
  const FeatureVector s = Eigen::Map<const FeatureVector>(g.desired_px);
  const LawOutput out = computeLaw(s, geometryOnly(), law, state, Scalar(kDt), false, false, Twist::Zero());
  EXPECT_TRUE(out.compensation.isApprox(twistOf(-0.5, 0.5, -0.1, 0.1, -0.2, 0.2)));
  EXPECT_TRUE(out.velocity.isApprox(-law.lambda * out.epsilon + out.compensation));
  EXPECT_TRUE(state.kalman.disturbance.isApprox(twistOf(0.8, -0.8, 0.1, -0.1, 0.3, -0.25))) << "d̂ is not clamped";
}

// --- A set used at its age (MeasurementDelay: ILVS+'s latency) -------------------------------------

// ε of a target at the constant rate d, the camera's twist v (in ε, as the filter's u) moving it too:
// ε̇ = v + d. The camera's sets reach the filter `age_steps` control steps after they were taken; a
// record of ε and of ∫ v dt per step gives both the late set and the camera's motion since.
struct LatePlant {
  explicit LatePlant(const Twist& start) { epsilon.push_back(start.cast<double>()), moved.push_back(Vec6::Zero()); }
  using Vec6 = Eigen::Matrix<double, kTwistDim, 1>;
  std::vector<Vec6> epsilon;  // ε at each step so far
  std::vector<Vec6> moved;    // ∫ v dt from the start to each step
  void advance(const Twist& v, const Twist& d) {
    epsilon.push_back(epsilon.back() + (v + d).cast<double>() * kDt);
    moved.push_back(moved.back() + v.cast<double>() * kDt);
  }
  long now() const { return long(epsilon.size()) - 1; }
  Twist seenLate(long age_steps) const { return epsilon[std::size_t(std::max(now() - age_steps, 0L))].cast<Scalar>(); }
  // The camera's own motion over the last `age_steps` steps (U(t) − U(t − a)).
  Twist movedOver(long age_steps) const {
    return (moved.back() - moved[std::size_t(std::max(now() - age_steps, 0L))]).cast<Scalar>();
  }
};

// Open loop: the camera swings at 0.5 Hz (a known twist), the target moves at a constant rate, and
// every set arrives 100 ms after it was taken. Updated at its age (H = [1, −a], the camera's motion
// over the age known) the filter's d̂ is the target's rate; the same sets taken as if now see the
// camera's swing over the last 100 ms as target motion: d̂ off by a share of the swing.
TEST(KalmanDelay, ASetUpdatedAtItsAgeGivesTheTargetsRateWithTheCameraMoving) {
  const KalmanConfig config;
  constexpr long kAgeSteps = 50;  // 100 ms
  const Scalar age = Scalar(kAgeSteps * kDt);
  LatePlant plant(twistOf(0.002, -0.001, 0.0005, 0.01, 0.02, -0.03));
  KalmanState at_age, as_if_now;
  FrameClock clock;
  double error_at_age = 0, error_as_if_now = 0;  // max |d̂ − d| over 3–10 s, every axis
  Twist v = Twist::Zero();
  for (long k = 0; k < long(10.0 / kDt); ++k) {
    const bool fresh = clock.tick(k) && k >= kAgeSteps;  // the first set arrives after its age
    const Twist late = plant.seenLate(kAgeSteps);
    stepKalman(config, config.process_noise, config.measurement_variance, at_age, late, v, Scalar(kDt), fresh,
               MeasurementDelay{age, plant.movedOver(kAgeSteps)});
    stepKalman(config, config.process_noise, config.measurement_variance, as_if_now, late, v, Scalar(kDt), fresh,
               MeasurementDelay{});
    if (k * kDt >= 3.0) {
      error_at_age = std::max(error_at_age, double((at_age.disturbance - kTargetRate).cwiseAbs().maxCoeff()));
      error_as_if_now = std::max(error_as_if_now, double((as_if_now.disturbance - kTargetRate).cwiseAbs().maxCoeff()));
    }
    v = Twist::Constant(Scalar(0.05 * std::sin(kTwoPi * 0.5 * k * kDt)));  // the next period's twist
    plant.advance(v, kTargetRate);
  }
  std::printf("open loop, 100 ms late: max |d̂ − d| %.2e at the age, %.2e as if now\n", error_at_age, error_as_if_now);
  EXPECT_LT(error_at_age, 1e-3) << "within 1 % of the belt's top speed";
  EXPECT_GT(error_as_if_now, 5e-3) << "the set-up: as if now, the swing's last 100 ms read as target motion";
}

// Closed loop: the command feeds d̂ back, v = −λ ε̂ − d̂ (the Kalman feedforward), sets 50 or 100 ms
// late. At their age the loop settles with d̂ on the target's rate and ε at 0; taken as if now, each
// change of the command shows in the sets only an age later, meanwhile read as target motion and
// fed back: at these ages that loop is unstable, d̂ swinging ever wider around d.
TEST(KalmanDelay, ASetUpdatedAtItsAgeKeepsTheFeedforwardLoopUnbiased) {
  const KalmanConfig config;
  for (const long age_steps : {25L, 50L}) {  // 50 ms, 100 ms
    const Scalar age = Scalar(age_steps * kDt);
    const Twist start = twistOf(0.004, -0.003, 0.001, 0.02, -0.02, 0.03);
    LatePlant at_age_plant(start), as_if_now_plant(start);
    KalmanState at_age, as_if_now;
    FrameClock clock;
    Twist v_at_age = Twist::Zero(), v_as_if_now = Twist::Zero();
    double sq_at_age = 0, sq_as_if_now = 0, eps_at_age = 0;
    long samples = 0;
    for (long k = 0; k < long(12.0 / kDt); ++k) {
      const bool fresh = clock.tick(k) && k >= age_steps;
      stepKalman(config, config.process_noise, config.measurement_variance, at_age, at_age_plant.seenLate(age_steps),
                 v_at_age, Scalar(kDt), fresh, MeasurementDelay{age, at_age_plant.movedOver(age_steps)});
      stepKalman(config, config.process_noise, config.measurement_variance, as_if_now,
                 as_if_now_plant.seenLate(age_steps), v_as_if_now, Scalar(kDt), fresh, MeasurementDelay{});
      if (k * kDt >= 4.0) {  // after the start's transient
        sq_at_age += (at_age.disturbance - kTargetRate).cast<double>().squaredNorm();
        sq_as_if_now += (as_if_now.disturbance - kTargetRate).cast<double>().squaredNorm();
        eps_at_age = std::max(eps_at_age, at_age_plant.epsilon.back().cwiseAbs().maxCoeff());
        ++samples;
      }
      if (at_age.started) v_at_age = -Scalar(2) * at_age.epsilon - at_age.disturbance;
      if (as_if_now.started) v_as_if_now = -Scalar(2) * as_if_now.epsilon - as_if_now.disturbance;
      at_age_plant.advance(v_at_age, kTargetRate);
      as_if_now_plant.advance(v_as_if_now, kTargetRate);
    }
    const double rms_at_age = std::sqrt(sq_at_age / double(samples));
    const double rms_as_if_now = std::sqrt(sq_as_if_now / double(samples));
    std::printf("closed loop, %ld ms late, 4-12 s: RMS |d̂ − d| %.2e at the age, %.2e as if now; max |ε| %.1e\n",
                age_steps * 2, rms_at_age, rms_as_if_now, eps_at_age);
    EXPECT_LT(rms_at_age, 1e-4) << "age " << age_steps;
    EXPECT_LT(eps_at_age, 1e-4) << "age " << age_steps << ": the loop settled on the target";
    EXPECT_FALSE(rms_as_if_now < 0.01) << "age " << age_steps << ": as if now, d̂ should swing (or overflow)";
  }
}

// Age 0 is the update without a delay: the overloads without q, r and the delay give the same state,
// bit for bit, at every step of a noisy run with the camera moving (the kKalman filters run them).
TEST(KalmanDelay, AgeZeroIsTheUpdateWithoutADelayBitForBit) {
  const KalmanConfig config;
  std::mt19937 rng(31);
  Noise noise(0.0, 1.0);
  KalmanState plain, with_q, with_delay;
  FrameClock clock;
  Twist epsilon = twistOf(0.003, 0.001, -0.002, 0.02, 0.01, -0.01);
  for (long k = 0; k < 3000; ++k) {
    const bool fresh = clock.tick(k);
    const Twist v = Twist::Constant(Scalar(0.03 * std::sin(0.01 * k)));
    Twist measured = epsilon;
    for (int i = 0; i < kTwistDim; ++i) measured(i) += Scalar(std::sqrt(config.measurement_variance(i)) * noise(rng));
    stepKalman(config, plain, measured, v, Scalar(kDt), fresh);
    stepKalman(config, config.process_noise, with_q, measured, v, Scalar(kDt), fresh);
    stepKalman(config, config.process_noise, config.measurement_variance, with_delay, measured, v, Scalar(kDt), fresh,
               MeasurementDelay{});
    for (const KalmanState* other : {&with_q, &with_delay}) {
      ASSERT_EQ(other->started, plain.started);
      ASSERT_EQ(other->epsilon, plain.epsilon) << "step " << k;
      ASSERT_EQ(other->disturbance, plain.disturbance) << "step " << k;
      ASSERT_EQ(other->p_ee, plain.p_ee) << "step " << k;
      ASSERT_EQ(other->p_ed, plain.p_ed) << "step " << k;
      ASSERT_EQ(other->p_dd, plain.p_dd) << "step " << k;
    }
    epsilon += (v + kTargetRate) * Scalar(kDt);
  }
  // And that update is the textbook one, H = [1, 0]: one fresh step from a known state, in double.
  KalmanState state;
  state.started = true;
  state.epsilon = twistOf(0.001, 0, 0, 0, 0, 0);
  state.disturbance = twistOf(0.05, 0, 0, 0, 0, 0);
  state.p_ee = config.measurement_variance;
  state.p_ed = config.measurement_variance * Scalar(3);
  state.p_dd = config.initial_disturbance_variance;
  KalmanState delayed = state;
  const Twist measured = twistOf(0.0012, 0, 0, 0, 0, 0);
  stepKalman(config, config.process_noise, config.measurement_variance, delayed, measured, Twist::Zero(), Scalar(kDt),
             true, MeasurementDelay{});
  const double dt = kDt, q = config.process_noise(0), r = config.measurement_variance(0);
  const double pee = state.p_ee(0) + 2 * dt * state.p_ed(0) + dt * dt * state.p_dd(0) + q * dt * dt * dt / 3;
  const double ped = state.p_ed(0) + dt * state.p_dd(0) + q * dt * dt / 2;
  const double eps_predicted = 0.001 + dt * 0.05;
  const double innovation = 0.0012 - eps_predicted;
  EXPECT_NEAR(delayed.epsilon(0), eps_predicted + pee / (pee + r) * innovation, 1e-9);
  EXPECT_NEAR(delayed.disturbance(0), 0.05 + ped / (pee + r) * innovation, 1e-6);
}

// With an age, the filter's ε̂ stays the estimate of ε now: a still camera and a target at rate d,
// each set a late: after it settles ε̂ is the true ε now (not the set's, a d behind), d̂ is d, and
// P stays positive definite.
TEST(KalmanDelay, WithAnAgeTheEstimateIsOfNowAndPStaysPositiveDefinite) {
  const KalmanConfig config;
  for (const long age_steps : {5L, 25L, 60L, 120L}) {
    const Scalar age = Scalar(age_steps * kDt);
    LatePlant plant(twistOf(0.002, 0.001, 0, 0.01, 0, -0.01));
    KalmanState state;
    FrameClock clock;
    for (long k = 0; k < long(6.0 / kDt); ++k) {
      const bool fresh = clock.tick(k) && k >= age_steps;
      stepKalman(config, config.process_noise, config.measurement_variance, state, plant.seenLate(age_steps),
                 Twist::Zero(), Scalar(kDt), fresh, MeasurementDelay{age, plant.movedOver(age_steps)});
      for (int i = 0; i < kTwistDim; ++i) {
        ASSERT_GT(state.p_ee(i), 0) << "age " << age_steps << " step " << k;
        ASSERT_GT(double(state.p_ee(i)) * state.p_dd(i) - double(state.p_ed(i)) * state.p_ed(i), 0)
            << "age " << age_steps << " step " << k << " axis " << i;
      }
      plant.advance(Twist::Zero(), kTargetRate);
    }
    const Twist now = plant.epsilon[std::size_t(plant.now() - 1)].cast<Scalar>();  // at the last step run
    EXPECT_LT((state.epsilon - now).cwiseAbs().maxCoeff(), 1e-5) << "age " << age_steps;
    EXPECT_GT((plant.seenLate(age_steps) - now).cwiseAbs().maxCoeff(), 1e-4) << "the set-up: a set is far behind";
    EXPECT_LT((state.disturbance - kTargetRate).cwiseAbs().maxCoeff(), 1e-4) << "age " << age_steps;
  }
}

// The other modes ignore the two new arguments.
TEST(Kalman, OtherModesIgnoreFreshnessAndCommand) {
  const GeometryTables& g = *defaultModel().geometry;
  FeatureVector s = Eigen::Map<const FeatureVector>(g.desired_px);
  s(0) += 12;
  s(5) -= 7;
  for (CompensationMode mode : {CompensationMode::kNone, CompensationMode::kIntegral}) {
    LawConfig law;
    law.mode = mode;
    LawState a, b;
    for (int k = 0; k < 20; ++k) {
      const LawOutput with_defaults = computeLaw(s, geometryOnly(), law, a, Scalar(kDt), false);
      const LawOutput with_args = computeLaw(s, geometryOnly(), law, b, Scalar(kDt), false, k % 3 == 0,
                                             Twist::Constant(Scalar(0.7)));
      ASSERT_EQ(with_defaults.velocity, with_args.velocity);
    }
  }
}

}  // namespace
}  // namespace ilvs
