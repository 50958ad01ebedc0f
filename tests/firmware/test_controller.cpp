// The controller as a whole: closed loops on the kinematic camera, and every supervisor
// transition driven through step() (watchdog, invalid input, host commands, model faults).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <cstdlib>
#include <vector>

#include "ilvs/controller.hpp"
#include "ilvs/interaction.hpp"
#include "kinematic_loop.hpp"
#include "model/default_model.hpp"
#include "random_gmm.hpp"

namespace ilvs {
namespace {

using sim::KinematicCameraSim;
using sim::Vec3;

constexpr double kRateHz = 500;

sim::KinematicCameraConfig plantConfig(double belt_speed_mps) {
  const GeometryTables& g = *defaultModel().geometry;
  sim::KinematicCameraConfig config;
  config.camera = {g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px, g.camera.width_px,
                   g.camera.height_px};
  config.tag_size_m = g.tag_size_m;
  config.conveyor.speed_mps = belt_speed_mps;
  config.conveyor.ramp_s = 1.0;
  return config;
}

// Camera above the tag at Z*, displaced by `offset` [m] and yawed by `yaw` [rad].
void placeCamera(KinematicCameraSim& plant, const Vec3& offset, double yaw = 0) {
  const double z_star = defaultModel().geometry->depth_m;
  plant.reset(Vec3(0, 0, z_star) + offset,
              KinematicCameraSim::lookingDown() * Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix());
}

ControllerConfig configFor(CompensationMode mode, double lambda = 2) {
  ControllerConfig config;
  config.rate_hz = kRateHz;
  config.mode = mode;
  config.lambda = Scalar(lambda);
  config.start_enabled = true;
  return config;
}

std::vector<sim::LoopSample> runController(const ModelView& model, const ControllerConfig& config,
                                           double belt_speed, const Vec3& offset, double duration_s,
                                           double yaw = 0) {
  KinematicCameraSim plant(plantConfig(belt_speed));
  placeCamera(plant, offset, yaw);
  Controller controller;
  EXPECT_EQ(controller.init(model, config), ModelCheck::kOk);
  sim::LoopConfig loop;
  loop.duration_s = duration_s;
  loop.control_rate_hz = kRateHz;
  return sim::runLoop(plant, *model.geometry, loop, sim::controllerPolicy(controller));
}

TEST(ControllerLoop, PlainIbvsConvergesOnAStaticTarget) {
  const auto log = runController(defaultModel(), configFor(CompensationMode::kNone), 0.0,
                                 Vec3(0.01, -0.008, 0.03), 6.0, 0.15);
  EXPECT_GT(log.front().error_rms_px, 50);
  const double final_error = sim::steadyStateErrorPx(log, 5.0);
  EXPECT_GE(final_error, 0);
  EXPECT_LT(final_error, 0.5);
  EXPECT_EQ(log.back().state, ControllerState::kServoing);
}

TEST(ControllerLoop, PlainIbvsLagsAMovingTargetByVOverLambda) {
  // Slow belt so that the lag V/λ = 1 cm keeps the tag in view.
  const double speed = 0.02;
  for (double lambda : {2.0, 4.0}) {
    const auto log = runController(defaultModel(), configFor(CompensationMode::kNone, lambda), speed,
                                   Vec3::Zero(), 8.0);
    ASSERT_GE(sim::steadyStateErrorPx(log, 6.0), 0) << "tag stayed in view";
    const GeometryTables& g = *defaultModel().geometry;
    double shift_px = 0;  // mean horizontal offset of the corners from s* at the end
    for (int i = 0; i < kCorners; ++i) shift_px += (log.back().s_px(2 * i) - g.desired_px[2 * i]) / kCorners;
    const double expected_px = g.camera.fx_px * (speed / lambda) / g.depth_m;  // image shift of a V/λ lag
    EXPECT_NEAR(shift_px, expected_px, 0.05 * expected_px) << "lambda " << lambda;
  }
}

TEST(ControllerLoop, IntegralBaselineRemovesTheSteadyStateError) {
  ControllerConfig config = configFor(CompensationMode::kIntegral);
  config.integral_gain = 1;  // λ²/4: critically damped
  const auto ibvs = runController(defaultModel(), configFor(CompensationMode::kNone), 0.02, Vec3::Zero(), 12.0);
  const auto pi = runController(defaultModel(), config, 0.02, Vec3::Zero(), 12.0);
  const double ibvs_error = sim::steadyStateErrorPx(ibvs, 10.0);
  const double pi_error = sim::steadyStateErrorPx(pi, 10.0);
  std::printf("steady-state error over 10-12 s at 0.02 m/s: PI %.3f px, plain IBVS %.1f px\n", pi_error, ibvs_error);
  EXPECT_GT(ibvs_error, 50);
  EXPECT_GE(pi_error, 0);
  EXPECT_LT(pi_error, 1.0);
}

// Kalman feedforward (kKalman): the filter's d̂ estimates the belt's motion in ε and −d̂ is fed
// forward, so the V/λ lag of plain IBVS goes away, with the default noise model.
TEST(ControllerLoop, KalmanFeedforwardRemovesTheSteadyStateError) {
  const auto ibvs = runController(defaultModel(), configFor(CompensationMode::kNone), 0.02, Vec3::Zero(), 12.0);
  const auto kf = runController(defaultModel(), configFor(CompensationMode::kKalman), 0.02, Vec3::Zero(), 12.0);
  const double ibvs_error = sim::steadyStateErrorPx(ibvs, 10.0);
  const double kf_error = sim::steadyStateErrorPx(kf, 10.0);
  double kf_peak = 0;
  for (const auto& sample : kf) kf_peak = std::max(kf_peak, sample.error_rms_px);
  std::printf("steady-state error over 10-12 s at 0.02 m/s: KF %.2e px (peak %.1f px), plain IBVS %.1f px\n", kf_error,
              kf_peak, ibvs_error);
  EXPECT_GT(ibvs_error, 50);
  EXPECT_GE(kf_error, 0);
  EXPECT_LT(kf_error, 1.0);
  EXPECT_EQ(kf.back().state, ControllerState::kServoing);
}

TEST(ControllerLoop, KalmanFeedforwardFollowsTheBeltAtFullSpeed) {
  // 0.1 m/s: plain IBVS would lag V/λ = 5 cm and lose the tag; the filter follows the 1 s ramp.
  const auto ibvs = runController(defaultModel(), configFor(CompensationMode::kNone), 0.1, Vec3::Zero(), 8.0);
  const auto kf = runController(defaultModel(), configFor(CompensationMode::kKalman), 0.1, Vec3::Zero(), 8.0);
  double kf_peak = 0;
  for (const auto& sample : kf) {
    ASSERT_TRUE(sample.visible) << "t = " << sample.t_s;
    kf_peak = std::max(kf_peak, sample.error_rms_px);
  }
  const double kf_error = sim::steadyStateErrorPx(kf, 6.0);
  std::printf("at 0.1 m/s: KF steady-state error over 6-8 s %.2e px, peak %.1f px; plain IBVS %s\n", kf_error, kf_peak,
              sim::steadyStateErrorPx(ibvs, 6.0) < 0 ? "lost the tag" : "kept the tag");
  EXPECT_LT(sim::steadyStateErrorPx(ibvs, 6.0), 0) << "plain IBVS loses the tag";
  EXPECT_LT(kf_error, 1.0);
  EXPECT_LT(kf_peak, 100.0);
}

TEST(ControllerLoop, KalmanConvergesLikeIbvsOnAStaticTarget) {
  const Vec3 offset(0.01, -0.008, 0.03);
  const auto ibvs = runController(defaultModel(), configFor(CompensationMode::kNone), 0.0, offset, 6.0, 0.15);
  const auto kf = runController(defaultModel(), configFor(CompensationMode::kKalman), 0.0, offset, 6.0, 0.15);
  auto firstBelow = [](const std::vector<sim::LoopSample>& log, double px) {
    for (const auto& sample : log)
      if (sample.error_rms_px < px) return sample.t_s;
    return 1e9;
  };
  const double kf_error = sim::steadyStateErrorPx(kf, 5.0);
  std::printf("static target: error < 1 px after %.2f s (KF) vs %.2f s (IBVS); final KF %.4f px, IBVS %.4f px\n",
              firstBelow(kf, 1.0), firstBelow(ibvs, 1.0), kf_error, sim::steadyStateErrorPx(ibvs, 5.0));
  EXPECT_GE(kf_error, 0);
  EXPECT_LT(kf_error, 0.5);
  EXPECT_LT(firstBelow(kf, 1.0), 1.25 * firstBelow(ibvs, 1.0));
  EXPECT_EQ(kf.back().state, ControllerState::kServoing);
}

// ILVS with GMR tables trained on oracle demonstrations closing this same loop:
// model_export.WholeChain.LearnedCompensationTracksTheBeltWherePlainIbvsCannot.

// --- Supervisor behaviour through step() -----------------------------------------------------

FeatureSet centredSet(std::uint8_t sequence, float shift_px = 0) {
  FeatureSet set{};
  set.sequence = sequence;
  const GeometryTables& g = *defaultModel().geometry;
  for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = g.desired_px[i] + (i % 2 == 0 ? shift_px : 0.0f);
  return set;
}

class ControllerSteps : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = configFor(CompensationMode::kNone);
    config_.start_enabled = false;
    ASSERT_EQ(controller_.init(defaultModel(), config_), ModelCheck::kOk);
  }
  ControllerOutputs step(const FeatureSet* features = nullptr, std::initializer_list<HostCommand> commands = {}) {
    ControllerInputs in;
    in.features = features;
    for (const HostCommand& c : commands) in.commands[in.command_count++] = c;
    last_ = controller_.step(now_us_, in);
    now_us_ += 2000;
    return last_;
  }
  // Steps with fresh features every 33 ms until `state` or `max_steps`.
  int stepUntil(ControllerState state, int max_steps, float shift_px = 20) {
    for (int i = 0; i < max_steps; ++i) {
      FeatureSet set = centredSet(sequence_, shift_px);
      const bool frame = i % 16 == 0;
      if (frame) ++sequence_;
      if (step(frame ? &set : nullptr).status.state == state) return i;
    }
    return -1;
  }
  static HostCommand cmd(HostRequest r, CompensationMode m = CompensationMode::kNone) { return {r, m}; }

  ControllerConfig config_;
  Controller controller_;
  ControllerOutputs last_;
  std::uint64_t now_us_ = 1000000;
  std::uint8_t sequence_ = 1;
};

TEST_F(ControllerSteps, WaitsForEnableThenServosOnFreshFeatures) {
  FeatureSet set = centredSet(1, 20);
  EXPECT_EQ(step(&set).status.state, ControllerState::kWaitingForFeatures);
  EXPECT_EQ(last_.status.reason, StopReason::kNotEnabled);
  EXPECT_TRUE(last_.velocity.isZero(0));
  EXPECT_EQ(step(nullptr, {cmd(HostRequest::kEnable)}).status.state, ControllerState::kWaitingForFeatures);
  EXPECT_EQ(last_.status.reason, StopReason::kNone);  // enabled, no fresh set yet
  set.sequence = 2;
  EXPECT_EQ(step(&set).status.state, ControllerState::kServoing);
  EXPECT_TRUE(last_.law_evaluated);
  EXPECT_GT(last_.velocity(0), 0);  // the tag appears right of s*: the camera moves right
}

TEST_F(ControllerSteps, WatchdogStopsWithinTimeoutAndRampsToRestWithinTheBound) {
  step(nullptr, {cmd(HostRequest::kEnable)});
  ASSERT_GE(stepUntil(ControllerState::kServoing, 40), 0);
  for (int i = 0; i < 200; ++i) step(i % 16 == 0 ? &(static_cast<const FeatureSet&>(centredSet(++sequence_, 200))) : nullptr);
  ASSERT_EQ(last_.status.state, ControllerState::kServoing);
  ASSERT_GT(last_.velocity.norm(), 0.01);
  // Features stop arriving.
  const std::uint64_t lost_at_us = now_us_ - 2000 * 15;  // the last set came ≤ 15 steps ago
  int steps = 0;
  while (step().status.state == ControllerState::kServoing) ++steps;
  EXPECT_EQ(last_.status.reason, StopReason::kStaleFeatures);
  EXPECT_LE(now_us_ - lost_at_us, config_.feature_timeout_us + 2 * 2000 + 15 * 2000);
  EXPECT_TRUE(last_.status.fault_bits & fault_bits::kStaleFeatures);
  // Ramp to zero, within limits, within the documented bound; then waiting again.
  Twist previous = last_.velocity;
  int ramp_steps = 0;
  while (step().status.state == ControllerState::kSafeStop) {
    EXPECT_LE((last_.velocity - previous).cwiseAbs().cwiseQuotient(config_.limits.max_acceleration).maxCoeff(),
              Scalar(0.002) * Scalar(1.0001));
    previous = last_.velocity;
    ++ramp_steps;
    ASSERT_LT(ramp_steps, 1000);
  }
  EXPECT_LE(ramp_steps * 0.002, stopTimeBound(config_.limits, Scalar(0.002)));
  EXPECT_EQ(last_.status.state, ControllerState::kWaitingForFeatures);
  EXPECT_TRUE(last_.velocity.isZero(0));
  // Valid input returns: servoing resumes without a new enable.
  EXPECT_GE(stepUntil(ControllerState::kServoing, 40), 0);
}

// stepInto() into the same outputs step after step (as a CanNode does) gives what step() gives
// into fresh ones, through servoing, a lost stream, the stop and a restart; a step that does not
// evaluate the law leaves no stale law values behind.
TEST(ControllerOutputsReuse, StepIntoTheSameOutputsEqualsFreshOutputs) {
  for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman, CompensationMode::kIlvsPlus}) {
    Controller fresh, reused;
    ASSERT_EQ(fresh.init(defaultModel(), configFor(mode)), ModelCheck::kOk);
    ASSERT_EQ(reused.init(defaultModel(), configFor(mode)), ModelCheck::kOk);
    ControllerOutputs kept;
    std::uint64_t now_us = 1000000;
    std::uint8_t sequence = 1;
    bool was_evaluated = false, cleared_seen = false;
    for (int i = 0; i < 600; ++i, now_us += 2000) {
      const bool streaming = i < 250 || i >= 420;  // the stream stops for 340 ms (a stop), then returns
      FeatureSet set = centredSet(sequence, Scalar(6) + Scalar(0.02) * Scalar(i % 200));
      ControllerInputs in;
      if (streaming && i % 16 == 0) {
        in.features = &set;
        ++sequence;
      }
      const ControllerOutputs a = fresh.step(now_us, in);
      reused.stepInto(now_us, in, kept);
      ASSERT_EQ(a.velocity, kept.velocity) << "mode " << static_cast<int>(mode) << " step " << i;
      ASSERT_EQ(a.status.state, kept.status.state) << "mode " << static_cast<int>(mode) << " step " << i;
      ASSERT_EQ(a.law_evaluated, kept.law_evaluated) << "mode " << static_cast<int>(mode) << " step " << i;
      ASSERT_EQ(a.feature_age_us, kept.feature_age_us) << "mode " << static_cast<int>(mode) << " step " << i;
      ASSERT_EQ(a.law.compensation, kept.law.compensation) << "mode " << static_cast<int>(mode) << " step " << i;
      ASSERT_EQ(a.law.epsilon, kept.law.epsilon) << "mode " << static_cast<int>(mode) << " step " << i;
      ASSERT_EQ(a.law.slow_weight, kept.law.slow_weight) << "mode " << static_cast<int>(mode) << " step " << i;
      if (!kept.law_evaluated) {
        ASSERT_TRUE(kept.law.velocity.isZero(0) && kept.law.epsilon.isZero(0) && kept.law.error_px.isZero(0))
            << "mode " << static_cast<int>(mode) << " step " << i << ": a step without the law kept its last values";
        cleared_seen |= was_evaluated;
      }
      was_evaluated = kept.law_evaluated;
    }
    EXPECT_TRUE(cleared_seen) << "mode " << static_cast<int>(mode) << ": the run never went from servoing to not servoing";
    EXPECT_EQ(kept.status.state, ControllerState::kServoing) << "mode " << static_cast<int>(mode) << ": servoing did not resume";
  }
}

TEST_F(ControllerSteps, InvalidFeaturesStopAndAreNeverUsed) {
  step(nullptr, {cmd(HostRequest::kEnable)});
  ASSERT_GE(stepUntil(ControllerState::kServoing, 40), 0);
  const float bad_values[] = {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(), -1.0f,
                              5000.0f};
  for (float bad : bad_values) {
    FeatureSet set = centredSet(++sequence_);
    set.corners_px[3] = bad;
    EXPECT_EQ(step(&set).status.state, ControllerState::kSafeStop) << bad;
    EXPECT_EQ(last_.status.reason, StopReason::kInvalidFeatures);
    EXPECT_TRUE(last_.velocity.allFinite());
    ASSERT_GE(stepUntil(ControllerState::kServoing, 400), 0) << "resumes on valid input";
  }
}

TEST_F(ControllerSteps, HostStopNeedsANewEnable) {
  step(nullptr, {cmd(HostRequest::kEnable)});
  ASSERT_GE(stepUntil(ControllerState::kServoing, 40), 0);
  EXPECT_EQ(step(nullptr, {cmd(HostRequest::kStop)}).status.state, ControllerState::kSafeStop);
  EXPECT_EQ(last_.status.reason, StopReason::kHostStop);
  EXPECT_EQ(stepUntil(ControllerState::kServoing, 300), -1);
  EXPECT_EQ(last_.status.reason, StopReason::kNotEnabled);
  step(nullptr, {cmd(HostRequest::kEnable)});
  EXPECT_GE(stepUntil(ControllerState::kServoing, 40), 0);
}

TEST_F(ControllerSteps, ModeChangesOnlyAtRestAndGmrNeedsTables) {
  // A model without GMR tables (geometry only, resealed).
  ModelView geometry_only = defaultModel();
  geometry_only.gmr = GmrView{};
  geometry_only.crc32 = modelCrc(geometry_only);
  ASSERT_EQ(controller_.init(geometry_only, config_), ModelCheck::kOk);
  step(nullptr, {cmd(HostRequest::kEnable)});
  ASSERT_GE(stepUntil(ControllerState::kServoing, 40), 0);
  step(nullptr, {cmd(HostRequest::kSetMode, CompensationMode::kIntegral)});
  EXPECT_EQ(last_.status.mode, CompensationMode::kNone) << "ignored while servoing";
  step(nullptr, {cmd(HostRequest::kStop)});
  step(nullptr, {cmd(HostRequest::kSetMode, CompensationMode::kGmr), cmd(HostRequest::kEnable)});
  EXPECT_EQ(last_.status.mode, CompensationMode::kGmr);
  // No GMR tables: the controller will not servo and says why.
  EXPECT_EQ(stepUntil(ControllerState::kServoing, 300), -1);
  EXPECT_EQ(last_.status.reason, StopReason::kModelUnavailable);
  EXPECT_TRUE(last_.status.fault_bits & fault_bits::kModelUnavailable);
  step(nullptr, {cmd(HostRequest::kSetMode, static_cast<CompensationMode>(9))});
  EXPECT_EQ(last_.status.mode, CompensationMode::kGmr) << "unknown modes are ignored";
}

TEST_F(ControllerSteps, IlvsPlusNeedsItsTables) {
  ModelView paper_only = defaultModel();
  paper_only.plus_gmr = {};
  paper_only.plus = nullptr;
  paper_only.crc32 = modelCrc(paper_only);
  ASSERT_EQ(controller_.init(paper_only, config_), ModelCheck::kOk);
  step(nullptr, {cmd(HostRequest::kSetMode, CompensationMode::kIlvsPlus), cmd(HostRequest::kEnable)});
  EXPECT_EQ(last_.status.mode, CompensationMode::kIlvsPlus);
  EXPECT_EQ(stepUntil(ControllerState::kServoing, 300), -1);
  EXPECT_EQ(last_.status.reason, StopReason::kModelUnavailable);
  ASSERT_TRUE(defaultModel().hasIlvsPlus()) << "the compiled-in model has no ILVS+ part";
  ASSERT_EQ(controller_.init(defaultModel(), config_), ModelCheck::kOk);
  step(nullptr, {cmd(HostRequest::kSetMode, CompensationMode::kIlvsPlus), cmd(HostRequest::kEnable)});
  EXPECT_GE(stepUntil(ControllerState::kServoing, 300), 0);
  EXPECT_EQ(last_.status.mode, CompensationMode::kIlvsPlus);
}

TEST_F(ControllerSteps, KalmanModeIsSelectableAtRestAndRestartsWithServoing) {
  step(nullptr, {cmd(HostRequest::kSetMode, CompensationMode::kKalman), cmd(HostRequest::kEnable)});
  EXPECT_EQ(last_.status.mode, CompensationMode::kKalman);
  step(nullptr, {cmd(HostRequest::kSetMode, static_cast<CompensationMode>(kCompensationModeCount))});
  EXPECT_EQ(last_.status.mode, CompensationMode::kKalman) << "mode 4 does not exist";
  // Servo on a pattern drifting right by 1 px per frame (~30 px/s): the filter starts at d̂ = 0,
  // then feeds the drift forward (ρ̂_x > 0: the camera moves right with it).
  float shift = 20;
  auto serve = [&](int steps) {
    int first_servo_step = -1;
    for (int i = 0; i < steps; ++i) {
      const bool frame = i % 16 == 0;
      FeatureSet set = centredSet(frame ? ++sequence_ : sequence_, shift);
      if (frame) shift += 1;
      const bool was_servoing = controller_.supervisor().state == ControllerState::kServoing;
      step(frame ? &set : nullptr);
      if (!was_servoing && last_.status.state == ControllerState::kServoing && first_servo_step < 0) {
        first_servo_step = i;
        EXPECT_TRUE(last_.law.compensation.isZero(0)) << "the filter (re)starts at d̂ = 0";
      }
    }
    return first_servo_step;
  };
  ASSERT_GE(serve(400), 0);
  ASSERT_EQ(last_.status.state, ControllerState::kServoing);
  EXPECT_GT(last_.law.compensation(0), Scalar(1e-3));
  step(nullptr, {cmd(HostRequest::kStop)});
  while (step().status.state == ControllerState::kSafeStop) {}
  step(nullptr, {cmd(HostRequest::kEnable)});
  shift = 20;
  EXPECT_GE(serve(100), 0) << "servoing again, from a restarted filter";
  EXPECT_EQ(last_.status.mode, CompensationMode::kKalman);
}

// The first step of a controller initialized with `config` on the default model, fed a set.
ControllerOutputs firstStepWith(const ControllerConfig& config) {
  Controller controller;
  controller.init(defaultModel(), config);
  FeatureSet set = centredSet(1, 30);
  ControllerInputs in;
  in.features = &set;
  return controller.step(0, in);
}

TEST(ControllerInit, BadKalmanConfigIsLatchedInEveryMode) {
  const Scalar nan = std::numeric_limits<Scalar>::quiet_NaN();
  for (int field = 0; field < 5; ++field) {
    ControllerConfig config = configFor(CompensationMode::kNone);  // checked even when not selected
    KalmanConfig& k = config.kalman;
    Twist* const fields[] = {&k.process_noise, &k.measurement_variance, &k.initial_epsilon_variance,
                             &k.initial_disturbance_variance, &k.limit};
    (*fields[field])(field) = field % 2 == 0 ? Scalar(0) : nan;
    const ControllerOutputs out = firstStepWith(config);
    EXPECT_EQ(out.status.state, ControllerState::kSafeStop) << "field " << field;
    EXPECT_EQ(out.status.reason, StopReason::kBadConfig) << "field " << field;
  }
}

TEST(ControllerInit, CorruptModelRefusesToServoForGood) {
  GeometryTables corrupted = *defaultModel().geometry;
  corrupted.lplus[2][5] *= 1.001f;  // one table value changed after generation
  ModelView model = defaultModel();
  model.geometry = &corrupted;
  Controller controller;
  EXPECT_EQ(controller.init(model, configFor(CompensationMode::kNone)), ModelCheck::kCrcMismatch);
  FeatureSet set = centredSet(1, 30);
  for (int i = 0; i < 100; ++i) {
    set.sequence = std::uint8_t(i);
    ControllerInputs in;
    in.features = &set;
    const ControllerOutputs out = controller.step(std::uint64_t(i) * 2000, in);
    ASSERT_EQ(out.status.state, ControllerState::kSafeStop);
    ASSERT_EQ(out.status.reason, StopReason::kModelIntegrity);
    ASSERT_TRUE(out.status.fault_bits & fault_bits::kModelIntegrity);
    ASSERT_TRUE(out.velocity.isZero(0));
  }
}

TEST(ControllerInit, BadConfigIsLatched) {
  ControllerConfig config = configFor(CompensationMode::kNone);
  config.rate_hz = 0;
  const ControllerOutputs out = firstStepWith(config);
  EXPECT_EQ(out.status.state, ControllerState::kSafeStop);
  EXPECT_EQ(out.status.reason, StopReason::kBadConfig);
}

TEST(ControllerInit, NonFiniteGmrOutputBecomesASafeStop) {
  // Tables that are finite and valid but overflow the scalar type for this input.
  testing::RandomGmr random = testing::makeRandomGmr(3, 5);
  for (Scalar& s : random.tables.scaling.output_scale) s = std::numeric_limits<Scalar>::max() / 4;
  for (auto& c : random.tables.components)
    for (Scalar& m : c.output_mean) m = Scalar(1e30f);
  ModelView model = defaultModel();
  model.gmr = random.tables.view();
  model.crc32 = modelCrc(model);
  Controller controller;
  ASSERT_EQ(controller.init(model, configFor(CompensationMode::kGmr)), ModelCheck::kOk);
  FeatureSet set = centredSet(1, 10);
  ControllerInputs in;
  in.features = &set;
  EXPECT_EQ(controller.step(0, in).status.state, ControllerState::kWaitingForFeatures);  // boot
  set.sequence = 2;
  const ControllerOutputs out = controller.step(2000, in);
  EXPECT_EQ(out.status.state, ControllerState::kSafeStop);
  EXPECT_EQ(out.status.reason, StopReason::kNonFiniteCommand);
  EXPECT_TRUE(out.status.fault_bits & fault_bits::kNonFiniteCommand);
  EXPECT_TRUE(out.velocity.allFinite());
  EXPECT_TRUE(out.velocity.isZero(0));
}

// --- ILVS+'s sensor through the controller: the sets' age and Status fault bit 7 ----------------

// The default model with its ILVS+ part trained, as its tables say, at 0.3 px of corner noise
// (r = 0.09 r₁) behind the sensor estimate and the delayed update, on a sensor of 0.2–0.4 px,
// 0–50 ms of age and any period (unless a test narrows it).
struct SensorModel {
  IlvsPlusTables plus = *defaultModel().plus;
  ModelView view = defaultModel();
  SensorModel() {
    const Twist r = kalmanMeasurementVariance(*view.geometry, Scalar(0.3));
    for (int i = 0; i < kTwistDim; ++i) plus.measurement_variance[i] = r(i);
    plus.estimate_noise = 1;
    plus.delay_update = 1;
    plus.sensor_noise_px[0] = Scalar(0.2);
    plus.sensor_noise_px[1] = Scalar(0.4);
    plus.sensor_latency_s[0] = 0;
    plus.sensor_latency_s[1] = Scalar(0.05);
    plus.sensor_period_s[0] = 0;
    plus.sensor_period_s[1] = Scalar(1e6);
    view.plus = &plus;
    reseal();
  }
  SensorModel(const SensorModel&) = delete;  // the view points into this object
  void reseal() { view.crc32 = modelCrc(view); }
};

struct SensorRun {
  double first_flag_s = -1;   // when fault bit 7 was first set (−1: never)
  double flagged_share = 0;   // of the servoing steps over the last second
  LawOutput last_law;         // the last evaluation's
};

// A camera of `rate_hz` over the tag at s* (the camera moved by its command: ṡ = L(s, Z*) v), each
// coordinate with Gaussian noise of `noise_px`, each set taken `age_ms` before it arrives (the
// features of then, stamped with then on the controller's clock). `duration_s` of a 500 Hz
// controller in kIlvsPlus (or `mode`).
SensorRun runSensor(const ModelView& model, double noise_px, double rate_hz, int age_ms, double duration_s,
                    bool on_controller_clock = true, CompensationMode mode = CompensationMode::kIlvsPlus) {
  const GeometryTables& g = *model.geometry;
  const CameraIntrinsicsT<double> camera{g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px,
                                         g.camera.width_px, g.camera.height_px};
  ControllerConfig config = configFor(mode);
  config.camera_time_on_controller_clock = on_controller_clock;
  Controller controller;
  EXPECT_EQ(controller.init(model, config), ModelCheck::kOk);
  std::mt19937 rng(static_cast<unsigned>(noise_px * 1000) + static_cast<unsigned>(rate_hz));
  std::normal_distribution<double> noise(0, noise_px);
  Eigen::Matrix<double, kFeatureDim, 1> s = Eigen::Map<const FeatureVector>(g.desired_px).cast<double>();
  std::vector<Eigen::Matrix<double, kFeatureDim, 1>> history;  // s at each step so far
  const long age_steps = std::lround(age_ms * 1e-3 * kRateHz);
  SensorRun run;
  double next_frame_s = 0;
  int last_second = 0, last_second_flagged = 0;
  std::uint8_t sequence = 0;
  const long steps = std::lround(duration_s * kRateHz);
  for (long k = 0; k < steps; ++k) {
    const double t = double(k) / kRateHz;
    const std::uint64_t now_us = 1000000 + std::uint64_t(k) * 2000;
    history.push_back(s);
    FeatureSet set{};
    ControllerInputs in;
    if (t + 1e-9 >= next_frame_s + age_ms * 1e-3) {  // the frame taken at next_frame_s arrives
      next_frame_s += 1 / rate_hz;
      set.sequence = ++sequence;
      set.camera_time_ms = static_cast<std::uint16_t>((now_us / 1000 + 4096 - std::uint64_t(age_ms)) % 4096);
      const auto& then = history[std::size_t(std::max(k - age_steps, 0L))];
      for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = float(then(i) + noise(rng));
      in.features = &set;
    }
    const ControllerOutputs out = controller.step(now_us, in);
    EXPECT_NE(out.status.state, ControllerState::kSafeStop) << toString(out.status.reason);
    if (out.law_evaluated) run.last_law = out.law;
    if (std::getenv("DBG") && in.features && t < 1.0) std::printf("t %.3f noise %.4f lat %.3f per %.4f out %d eps0 %.2e v0 %.2e\n", t, double(out.law.noise_px), double(out.law.latency_s), double(out.law.period_s), int(out.law.sensor_outside), double(out.law.epsilon(0)), double(out.velocity(0)));
    const bool flagged = (out.status.fault_bits & fault_bits::kSensorOutsideModel) != 0;
    if (flagged && run.first_flag_s < 0) run.first_flag_s = t;
    if (t >= duration_s - 1 && out.status.state == ControllerState::kServoing) {
      ++last_second;
      last_second_flagged += flagged;
    }
    s += interactionMatrixPx<double>(s, g.depth_m, camera) * out.velocity.cast<double>() / kRateHz;
  }
  run.flagged_share = last_second > 0 ? double(last_second_flagged) / last_second : -1;
  return run;
}

// The sets' age, measured when the camera's clock is the controller's: a set stamped 40 ms before
// the step it arrives in is 40 ms old (LawOutput::latency_s), also where the controller's time has
// just wrapped past a multiple of 4096 ms and the camera time has not; otherwise every set is taken
// as LawConfig::plus_assumed_latency_s old.
TEST(ControllerIlvsPlus, ASetsAgeIsMeasuredOnTheControllersClock) {
  const SensorModel model;
  for (const bool on_clock : {true, false}) {
    // Step times whose millisecond count modulo 4096 is 1000 (no wrap) and 20 (the set at 4076).
    for (const std::uint64_t now_ms : {std::uint64_t(5096), std::uint64_t(3 * 4096 + 20)}) {
      ControllerConfig config = configFor(CompensationMode::kIlvsPlus);
      config.camera_time_on_controller_clock = on_clock;
      Controller controller;
      ASSERT_EQ(controller.init(model.view, config), ModelCheck::kOk);
      ControllerInputs in;
      controller.step((now_ms - 2) * 1000, in);  // boot
      FeatureSet set = centredSet(1, 5);
      set.camera_time_ms = static_cast<std::uint16_t>((now_ms - 40) % 4096);
      in.features = &set;
      const ControllerOutputs out = controller.step(now_ms * 1000, in);
      ASSERT_TRUE(out.law_evaluated);
      const Scalar expected = on_clock ? Scalar(0.040) : LawConfig{}.plus_assumed_latency_s;
      EXPECT_NEAR(out.law.latency_s, expected, 1e-6)
          << (on_clock ? "on the controller's clock" : "another clock") << ", step at " << now_ms << " ms, set at "
          << set.camera_time_ms << " ms";
      // A later step without a set keeps the held set's age.
      in.features = nullptr;
      EXPECT_NEAR(controller.step((now_ms + 2) * 1000, in).law.latency_s, expected, 1e-6);
    }
  }
}

// Status fault bit 7 (kSensorOutsideModel): a model trained on 0.2–0.4 px of corner noise, fed
// sets with 2 px of noise, says so within a few seconds (σ̂ above 0.4 px × 1.25) and keeps saying it;
// with 0.3 px it never does. The law keeps running either way (no stop).
TEST(ControllerIlvsPlus, ANoiseOutsideTheTrainedSensorSetsFaultBit7) {
  const SensorModel model;
  const SensorRun noisy = runSensor(model.view, 2.0, 30, 0, 6.0);
  std::printf("2 px: fault bit 7 first at %.2f s, noise estimate %.2f px\n", noisy.first_flag_s,
              double(noisy.last_law.noise_px));
  EXPECT_GE(noisy.first_flag_s, 0);
  EXPECT_LT(noisy.first_flag_s, 3.0);
  EXPECT_EQ(noisy.flagged_share, 1.0) << "set in every step once σ̂ is off";
  EXPECT_TRUE(noisy.last_law.sensor_outside);
  EXPECT_GT(noisy.last_law.noise_px, Scalar(1.5));
  const SensorRun trained = runSensor(model.view, 0.3, 30, 0, 6.0);
  EXPECT_LT(trained.first_flag_s, 0) << "first set at " << trained.first_flag_s << " s; σ̂ "
                                     << trained.last_law.noise_px << " px";
  EXPECT_NEAR(trained.last_law.noise_px, 0.3, 0.05);
}

// The same bit for the sets' age and the camera's period: 80 ms old sets against a model trained
// on 0–50 ms, judged only when the age is measured (on the controller's clock); a 15 Hz camera
// against a model trained at 30 Hz. Other modes never set it.
TEST(ControllerIlvsPlus, AnAgeOrAPeriodOutsideTheTrainedSensorSetsFaultBit7) {
  SensorModel model;
  const SensorRun late = runSensor(model.view, 0.3, 30, 80, 3.0);
  EXPECT_EQ(late.flagged_share, 1.0);
  EXPECT_NEAR(late.last_law.latency_s, 0.080, 1e-6);
  const SensorRun in_time = runSensor(model.view, 0.3, 30, 30, 3.0);
  EXPECT_LT(in_time.first_flag_s, 0) << "30 ms is within 0-50 ms";
  EXPECT_NEAR(in_time.last_law.latency_s, 0.030, 1e-6);
  // An 80 ms old set, its age measured or not: only a measured age is judged. (One set: the
  // unmeasured 80 ms would, in a closed loop, be a latency the law does not know of.)
  for (const bool on_clock : {true, false}) {
    ControllerConfig config = configFor(CompensationMode::kIlvsPlus);
    config.camera_time_on_controller_clock = on_clock;
    Controller controller;
    ASSERT_EQ(controller.init(model.view, config), ModelCheck::kOk);
    ControllerInputs in;
    controller.step(998000, in);  // boot
    FeatureSet set = centredSet(1, 3);
    set.camera_time_ms = static_cast<std::uint16_t>(1000 - 80);
    in.features = &set;
    controller.step(1000000, in);
    // The set is judged with its trust, in the step after it (control_law.hpp).
    const ControllerOutputs out = controller.step(1002000, ControllerInputs{});
    ASSERT_TRUE(out.law_evaluated);
    EXPECT_EQ(out.law.sensor_outside, on_clock);
    EXPECT_EQ((out.status.fault_bits & fault_bits::kSensorOutsideModel) != 0, on_clock)
        << (on_clock ? "measured" : "not measured");
  }
  const SensorRun kalman = runSensor(model.view, 2.0, 30, 0, 3.0, true, CompensationMode::kKalman);
  EXPECT_LT(kalman.first_flag_s, 0) << "ILVS+'s bit only";

  model.plus.sensor_period_s[0] = Scalar(1.0 / 33);
  model.plus.sensor_period_s[1] = Scalar(1.0 / 27);
  model.reseal();
  const SensorRun slow_camera = runSensor(model.view, 0.3, 15, 0, 3.0);
  EXPECT_EQ(slow_camera.flagged_share, 1.0);
  EXPECT_NEAR(slow_camera.last_law.period_s, 1.0 / 15, 2e-3);
  const SensorRun trained_camera = runSensor(model.view, 0.3, 30, 0, 3.0);
  EXPECT_LT(trained_camera.first_flag_s, 0);
  EXPECT_NEAR(trained_camera.last_law.period_s, 1.0 / 30, 2e-3);
}

}  // namespace
}  // namespace ilvs
