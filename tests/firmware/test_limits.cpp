// Output stage: inside the limits a command passes unchanged; outside it is clamped and the
// resulting sequence never violates velocity, acceleration or jerk limits, and stays continuous.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "ilvs/limits.hpp"

namespace ilvs {
namespace {

constexpr Scalar kDt = Scalar(0.002);  // 500 Hz

// Checks one transition against every limit; jerk only where the velocity limit did not need it.
void expectWithinLimits(const OutputState& before, const OutputState& after, const OutputLimits& limits) {
  for (int i = 0; i < kTwistDim; ++i) {
    const Scalar tol = Scalar(1e-4);
    EXPECT_LE(std::abs(after.velocity(i)), limits.max_velocity(i) * (1 + tol)) << "axis " << i;
    EXPECT_LE(std::abs(after.velocity(i) - before.velocity(i)), limits.max_acceleration(i) * kDt * (1 + tol) + 1e-7)
        << "axis " << i;
    EXPECT_LE(std::abs(after.acceleration(i)), limits.max_acceleration(i) * (1 + tol)) << "axis " << i;
    const bool at_velocity_limit = std::abs(after.velocity(i)) >= limits.max_velocity(i) * (1 - tol);
    if (!at_velocity_limit) {
      EXPECT_LE(std::abs(after.acceleration(i) - before.acceleration(i)), limits.max_jerk(i) * kDt * (1 + tol) + 1e-4)
          << "axis " << i;
    }
  }
}

OutputLimits softLimits() {  // jerk limit well below a_max/dt so that the jerk stage really acts
  OutputLimits limits;
  limits.max_velocity << 0.5f, 0.5f, 0.5f, 1.0f, 1.0f, 1.0f;
  limits.max_acceleration << 2.0f, 2.0f, 2.0f, 4.0f, 4.0f, 4.0f;
  limits.max_jerk << 50.0f, 50.0f, 50.0f, 100.0f, 100.0f, 100.0f;
  return limits;
}

TEST(Limits, PandaDefaultsAreTheCartesianLimits) {
  const OutputLimits l = pandaCartesianLimits();
  EXPECT_FLOAT_EQ(l.max_velocity(0), 1.7f);
  EXPECT_FLOAT_EQ(l.max_velocity(5), 2.5f);
  EXPECT_FLOAT_EQ(l.max_acceleration(2), 13.0f);
  EXPECT_FLOAT_EQ(l.max_acceleration(3), 25.0f);
  EXPECT_FLOAT_EQ(l.max_jerk(1), 6500.0f);
  EXPECT_FLOAT_EQ(l.max_jerk(4), 12500.0f);
}

TEST(Limits, CommandInsideLimitsPassesUnchanged) {
  const OutputLimits limits = pandaCartesianLimits();
  OutputState last;
  last.velocity << 0.1f, -0.05f, 0.02f, 0.01f, 0.0f, -0.02f;
  Twist desired = last.velocity;
  desired(0) += 0.001f;  // a change far below a_max·dt = 0.026 m/s
  LimitReport report;
  const OutputState next = limitOutput(desired, last, limits, kDt, &report);
  EXPECT_TRUE(next.velocity.isApprox(desired, 0));
  EXPECT_FALSE(report.limited);
}

TEST(Limits, StepIsClampedAndRampsWithoutViolation) {
  const OutputLimits limits = pandaCartesianLimits();
  Twist desired;
  desired << 5.0f, -5.0f, 0.3f, 10.0f, -10.0f, 0.2f;  // beyond v_max on four axes
  OutputState state;
  LimitReport report;
  for (int step = 0; step < 500; ++step) {
    const OutputState next = limitOutput(desired, state, limits, kDt, &report);
    expectWithinLimits(state, next, limits);
    state = next;
  }
  EXPECT_TRUE(report.limited);  // still saturated on the axes beyond v_max
  EXPECT_FLOAT_EQ(state.velocity(0), 1.7f);
  EXPECT_FLOAT_EQ(state.velocity(1), -1.7f);
  EXPECT_FLOAT_EQ(state.velocity(2), 0.3f);
  EXPECT_FLOAT_EQ(state.velocity(3), 2.5f);
  EXPECT_FLOAT_EQ(state.velocity(5), 0.2f);
}

TEST(Limits, RandomCommandsNeverViolateTheSoftLimits) {
  const OutputLimits limits = softLimits();
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> value(-3, 3);
  std::uniform_int_distribution<int> hold(1, 200);
  OutputState state;
  Twist desired = Twist::Zero();
  int until_change = 0;
  for (int step = 0; step < 20000; ++step) {
    if (until_change-- <= 0) {
      for (int i = 0; i < kTwistDim; ++i) desired(i) = value(rng);
      until_change = hold(rng);
    }
    const OutputState next = limitOutput(desired, state, limits, kDt);
    expectWithinLimits(state, next, limits);
    state = next;
  }
}

TEST(Limits, NonFiniteCommandBecomesAStop) {
  const OutputLimits limits = pandaCartesianLimits();
  OutputState state;
  state.velocity << 1.0f, 0, 0, 0, 0, 0;
  Twist desired = Twist::Zero();
  desired(0) = std::numeric_limits<Scalar>::quiet_NaN();
  desired(4) = std::numeric_limits<Scalar>::infinity();
  LimitReport report;
  const Scalar bound = stopTimeBound(limits, kDt);
  int steps = 0;
  while (!isAtRest(state) && steps < 10000) {
    const OutputState next = limitOutput(desired, state, limits, kDt, &report);
    ASSERT_TRUE(next.velocity.allFinite());
    EXPECT_TRUE(report.non_finite_input);
    expectWithinLimits(state, next, limits);
    state = next;
    ++steps;
  }
  EXPECT_TRUE(isAtRest(state));
  EXPECT_LE(steps * kDt, bound);
}

TEST(Limits, StopFromAnyAdmissibleStateWithinTheDocumentedBound) {
  for (const OutputLimits& limits : {pandaCartesianLimits(), softLimits()}) {
    const Scalar bound = stopTimeBound(limits, kDt);
    std::mt19937 rng(11);
    std::uniform_real_distribution<float> unit(-1, 1);
    Scalar worst = 0;
    for (int trial = 0; trial < 200; ++trial) {
      OutputState state;
      // Drive to a random admissible state (full speed on some axes, accelerating on others).
      Twist target;
      for (int i = 0; i < kTwistDim; ++i) target(i) = unit(rng) * limits.max_velocity(i) * Scalar(1.2);
      for (int step = 0; step < 1 + trial % 150; ++step) state = limitOutput(target, state, limits, kDt);
      int steps = 0;
      while (!isAtRest(state) && steps < 100000) {
        const OutputState next = limitOutput(Twist::Zero(), state, limits, kDt);
        expectWithinLimits(state, next, limits);
        state = next;
        ++steps;
      }
      ASSERT_TRUE(isAtRest(state));
      worst = std::max(worst, steps * kDt);
    }
    EXPECT_LE(worst, bound) << "worst stop " << worst << " s, bound " << bound << " s";
  }
}

TEST(Limits, StopTimeBoundForPandaDefaults) {
  // v/a + 3a/j: translation 1.7/13 + 3·13/6500 = 0.1368 s, rotation 2.5/25 + 3·25/12500 = 0.106 s.
  EXPECT_NEAR(stopTimeBound(pandaCartesianLimits(), kDt), 1.7 / 13 + 3 * 13.0 / 6500 + 2 * 0.002, 1e-5);
}

}  // namespace
}  // namespace ilvs
