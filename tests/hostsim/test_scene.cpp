// The Simbody work cell closed around controllers: scenario files, the conveyor, the oracle's
// tracking, plain IBVS's lag, rendered features, latency and the recorded demonstrations.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

#include "arm_model.hpp"
#include "arm_scene.hpp"
#include "visp_controller.hpp"
#include "model/default_model.hpp"
#include "scenario.hpp"

namespace ilvs::sim {
namespace {

using ::testing::HasSubstr;

Scenario scenarioFile(const std::string& name) { return readScenario(std::string(ILVS_SCENARIO_DIR) + "/" + name); }

TEST(Conveyor, RampsThenRunsAtConstantSpeedAndJumpsOnDisplacements) {
  ConveyorProfile belt;
  belt.speed_mps = 0.1;
  belt.ramp_s = 1.0;
  belt.direction = Eigen::Vector3d::UnitY();
  belt.start_m = Eigen::Vector3d(0.45, -0.45, 0.4);
  belt.displacements.push_back({5.0, Eigen::Vector3d(0.015, 0.01, 0)});
  EXPECT_DOUBLE_EQ(belt.speedAt(0), 0);
  EXPECT_DOUBLE_EQ(belt.speedAt(0.5), 0.05);
  EXPECT_DOUBLE_EQ(belt.speedAt(3), 0.1);
  EXPECT_NEAR(belt.distanceAt(1.0), 0.05, 1e-12);  // ½·v·T during the ramp
  EXPECT_NEAR(belt.distanceAt(3.0), 0.25, 1e-12);
  // The distance is the integral of the speed.
  double integral = 0;
  for (int i = 0; i < 4000; ++i) integral += belt.speedAt((i + 0.5) * 1e-3) * 1e-3;
  EXPECT_NEAR(integral, belt.distanceAt(4.0), 1e-9);
  EXPECT_NEAR(belt.tagCentreAt(4.999).x(), 0.45, 1e-12);
  EXPECT_NEAR(belt.tagCentreAt(5.0).x(), 0.465, 1e-12);
  EXPECT_NEAR((belt.tagCentreAt(5.0) - belt.tagCentreAt(4.999)).y(), 0.01 + 0.1 * 0.001, 1e-9);
}

TEST(Conveyor, SpeedChangesRampFromTheSpeedTheBeltHad) {
  ConveyorProfile belt;
  belt.speed_mps = 0.1;
  belt.ramp_s = 1.0;
  belt.speed_changes = {{3.0, 0.15, 0.5}, {5.0, 0.0, 0.0}, {6.0, 0.05, 2.0}, {6.5, 0.2, 0.0}};
  EXPECT_DOUBLE_EQ(belt.speedAt(2.9), 0.1);
  EXPECT_NEAR(belt.speedAt(3.25), 0.125, 1e-12);  // halfway up the step's ramp
  EXPECT_DOUBLE_EQ(belt.speedAt(4.0), 0.15);
  EXPECT_DOUBLE_EQ(belt.speedAt(5.5), 0.0);       // stopped at once
  EXPECT_NEAR(belt.speedAt(6.4), 0.01, 1e-12);     // the slow restart, cut short at 6.5 s
  EXPECT_DOUBLE_EQ(belt.speedAt(7.0), 0.2);
  EXPECT_NEAR(belt.distanceAt(5.5) - belt.distanceAt(5.0), 0.0, 1e-12);
  double integral = 0;
  for (int i = 0; i < 8000; ++i) integral += belt.speedAt((i + 0.5) * 1e-3) * 1e-3;
  EXPECT_NEAR(integral, belt.distanceAt(8.0), 1e-9) << "the distance is the integral of the speed";
  const Scenario sc = parseScenario(
      "name = \"x\"\n[arm]\nq0 = [0, -0.7, 0, -2.3, 0, 1.5, 0.7]\n[conveyor]\nstart_m = [0.4, 0, 0.4]\n"
      "[[conveyor.speed_changes]]\ntime_s = 3\nspeed_mps = 0.15\nramp_s = 0.5\n"
      "[[conveyor.speed_changes]]\ntime_s = 5\nspeed_mps = 0\n",
      "t.toml");
  ASSERT_EQ(sc.conveyor.speed_changes.size(), 2u);
  EXPECT_DOUBLE_EQ(sc.conveyor.speed_changes[0].ramp_s, 0.5);
  EXPECT_DOUBLE_EQ(sc.conveyor.speed_changes[1].ramp_s, 0.0);
  EXPECT_THROW(parseScenario("name = \"x\"\n[arm]\nq0 = [0, -0.7, 0, -2.3, 0, 1.5, 0.7]\n[conveyor]\nstart_m = [0.4, 0, 0.4]\n"
                             "[[conveyor.speed_changes]]\ntime_s = 3\n",
                             "t.toml"),
               ScenarioError);
}

TEST(Scenario, ShippedFilesParse) {
  for (const char* name : {"demonstrations.toml", "same_as_demo.toml", "similar_start.toml", "unseen_position.toml",
                           "unseen_position_orientation.toml", "sudden_displacement.toml",
                           "sudden_displacement_lambda10.toml", "plain_vs_lambda2.toml", "plain_vs_lambda5.toml",
                           "oracle.toml", "ilvs_plus_speed_step.toml", "visp_similar_start.toml"}) {
    const Scenario s = scenarioFile(name);
    EXPECT_GT(s.duration_s, 0) << name;
    EXPECT_NEAR(s.conveyor.direction.norm(), 1, 1e-12) << name;
  }
  EXPECT_EQ(scenarioFile("demonstrations.toml").demonstration_starts.size(), 3u);
  const Scenario jump = scenarioFile("sudden_displacement_lambda10.toml");
  ASSERT_EQ(jump.conveyor.displacements.size(), 1u);
  EXPECT_DOUBLE_EQ(jump.controller.lambda, 10);
  EXPECT_EQ(jump.camera.source, FeatureSource::kRendered);
  const Scenario plus = scenarioFile("ilvs_plus_speed_step.toml");
  EXPECT_EQ(plus.controller.kind, ControllerKind::kIlvsPlus);
  ASSERT_EQ(plus.conveyor.speed_changes.size(), 1u);
  EXPECT_DOUBLE_EQ(plus.conveyor.speed_changes[0].speed_mps, 0.12);
  const Scenario visp = scenarioFile("visp_similar_start.toml");
  EXPECT_EQ(visp.controller.kind, ControllerKind::kVisp);
  ASSERT_TRUE(visp.controller.adaptive_gain.has_value());
  const AdaptiveGain shipped = defaultVispAdaptiveGain();
  EXPECT_EQ(*visp.controller.adaptive_gain,
            (std::array<double, 3>{shipped.at_zero, shipped.at_infinity, shipped.slope_at_zero}))
      << "the example file shows the default";
  EXPECT_FALSE(scenarioFile("similar_start.toml").controller.adaptive_gain.has_value());
}

TEST(Scenario, MistakesAreReportedWithLineAndKey) {
  const std::string good = "name = \"x\"\n[arm]\nq0 = [0, -0.7, 0, -2.3, 0, 1.5, 0.7]\n[conveyor]\nstart_m = [0.4, 0, 0.4]\n";
  struct Case {
    std::string text;
    std::string says;
  };
  const std::vector<Case> cases = {
      {good + "duraton_s = 3\n", "t.toml:6: conveyor.duraton_s: unknown key"},
      {"duration_s = -1\n" + good, "t.toml:1: duration_s: must be positive"},
      {"duration_s = \"long\"\n" + good, "t.toml:1: duration_s: expected a finite number"},
      {"name = \"x\"\n[conveyor]\nstart_m = [0.4, 0, 0.4]\n", "t.toml: arm.q0: missing"},
      {"[arm]\nq0 = [0, 1]\n[conveyor]\nstart_m = [0, 0, 0]\n", "t.toml:2: arm.q0: expected an array of 7 numbers"},
      {good + "[camera]\nsource = \"webcam\"\n", "camera.source: 'webcam' is neither"},
      {good + "[camera]\nthreads = 0\n", "t.toml:7: camera.threads: must be in 1..64"},
      {good + "[controller]\nkind = \"pid\"\n", "controller.kind: 'pid' is not one of"},
      {good + "[controller]\nkind = \"ibvs\"\nadaptive_gain = [4, 0.4, 30]\n", "only the ViSP controller"},
      {good + "[controller]\nkind = \"visp\"\nadaptive_gain = [4, 0.4]\n", "expected an array of 3 numbers"},
      {good + "[controller]\nkind = \"visp\"\nadaptive_gain = [0.4, 4, 30]\n", "0 < the second <= the first"},
      {good + "[controller]\nkind = \"visp\"\nadaptive_gain = [4, 0.4, -1]\n", "the slope >= 0"},
      {good + "speed_mps = -0.1\n", "t.toml:6: conveyor.speed_mps: must not be negative"},
      {good + "direction = [0, 0, 0]\n", "conveyor.direction: must not be zero"},
      {good + "[[conveyor.displacements]]\ntime_s = 1\n", "conveyor.displacements.offset_m: missing"},
      {"name = \n", "t.toml:1:"},
  };
  for (const Case& c : cases) {
    try {
      parseScenario(c.text, "t.toml");
      ADD_FAILURE() << "accepted, expected: " << c.says;
    } catch (const ScenarioError& e) {
      EXPECT_THAT(e.what(), HasSubstr(c.says)) << e.what();
    }
  }
  EXPECT_THROW(readScenario("/nonexistent.toml"), ScenarioError);
}

RunResult runScenario(Scenario s) {
  ArmScene scene(s, defaultModel(), defaultPandaUrdfPath());
  return scene.run(s.q0);
}

// The fast path's integrator (the acceleration at the tick's start held over it, one dynamics
// evaluation per tick) against Simbody's error-controlled Runge–Kutta–Merson at 1e-10, and the
// trapezoid beside it, over 10 s of similar_start's closed loop: the same noise, the same
// controller, every control step's q and camera pose.
TEST(Scene, TheClosedLoopStaysWithinAMilliradianOfRungeKuttaMerson) {
  Scenario s = scenarioFile("similar_start.toml");
  s.camera.source = FeatureSource::kIdeal;
  s.duration_s = 10;
  auto runWith = [&](ArmIntegrator integrator) {
    SimulationOptions options;
    options.arm.integrator = integrator;
    ArmScene scene(s, defaultModel(), defaultPandaUrdfPath(), options);
    return scene.run(s.q0);
  };
  const RunResult reference = runWith(ArmIntegrator::kSimbodyRungeKuttaMerson);
  ASSERT_LT(reference.first_lost_s, 0) << "the reference lost the tag";
  for (const ArmIntegrator integrator : {ArmIntegrator::kConstantAcceleration, ArmIntegrator::kTrapezoid}) {
    const RunResult run = runWith(integrator);
    ASSERT_EQ(run.samples.size(), reference.samples.size());
    double worst_q = 0, worst_q_s = 0, worst_camera_m = 0, moved = 0;
    for (std::size_t i = 0; i < run.samples.size(); ++i) {
      const double d = (run.samples[i].q - reference.samples[i].q).cwiseAbs().maxCoeff();
      if (d > worst_q) worst_q = d, worst_q_s = run.samples[i].t_s;
      worst_camera_m = std::max(worst_camera_m, (run.samples[i].world_T_cam.translation() -
                                                 reference.samples[i].world_T_cam.translation()).norm());
      moved = std::max(moved, (reference.samples[i].q - s.q0).cwiseAbs().maxCoeff());
    }
    const double final_q = (run.samples.back().q - reference.samples.back().q).cwiseAbs().maxCoeff();
    std::printf("%s against Runge-Kutta-Merson at 1e-10, 10 s (the joints moved up to %.2f rad): q at the end %.2e rad, "
                "at worst %.2e rad (t = %.2f s); camera at worst %.2e m; steady-state error %.3f px (reference %.3f px)\n",
                integrator == ArmIntegrator::kTrapezoid ? "trapezoid" : "constant acceleration", moved, final_q, worst_q,
                worst_q_s, worst_camera_m, steadyStateErrorPx(run, 8.0), steadyStateErrorPx(reference, 8.0));
    EXPECT_LT(worst_q, 1e-3);
    EXPECT_LT(final_q, 1e-3);
    EXPECT_LT(worst_camera_m, 1e-3);
    EXPECT_GT(moved, 0.1);  // the arm followed the box: the comparison covers real motion
  }
}

TEST(Scene, OracleTracksTheMovingBoxBelowOnePixel) {
  Scenario s = scenarioFile("oracle.toml");
  s.duration_s = 8;
  const RunResult r = runScenario(s);
  const double error = steadyStateErrorPx(r, 6.0);
  std::printf("oracle, ideal features, 0.1 m/s: steady-state error %.3f px\n", error);
  EXPECT_GE(error, 0) << "tag lost at " << r.first_lost_s;
  EXPECT_LT(error, 1.0);
  EXPECT_EQ(r.frames_missed, 0);
}

TEST(Scene, VispControllerLagsTheBoxByVOverItsGain) {
  // ViSP's law in the work cell, ideal noise-free features: it keeps the tag (λ∞ = 2 through the
  // start) and lags the box by the x that solves x λ(x) = V, x = ‖L̂⁺ e‖∞ (the lag along the belt:
  // the rotation part of ε is nil on a steady translation), as a proportional law must.
  Scenario s = scenarioFile("visp_similar_start.toml");
  s.camera.source = FeatureSource::kIdeal;
  s.duration_s = 6;
  const RunResult r = runScenario(s);
  const double error = steadyStateErrorPx(r, 4.0);
  const AdaptiveGain g = defaultVispAdaptiveGain();
  double lo = 0, hi = 0.1;  // x λ(x) grows with x over this range
  for (int i = 0; i < 60; ++i) ((lo + hi) / 2 * g.at((lo + hi) / 2) < s.conveyor.speed_mps ? lo : hi) = (lo + hi) / 2;
  const GeometryTables& tables = *defaultModel().geometry;
  const double lag_px = tables.camera.fx_px * lo / tables.depth_m / std::sqrt(2.0);  // RMS over u and v
  std::printf("ViSP, ideal features, 0.1 m/s: steady-state error %.1f px (lag x with x lambda(x) = V: %.2f mm, %.1f px)\n",
              error, 1e3 * lo, lag_px);
  ASSERT_GE(error, 0) << "tag lost at " << r.first_lost_s;
  EXPECT_NEAR(error, lag_px, 0.1 * lag_px);
  ASSERT_FALSE(r.samples.empty());
  EXPECT_EQ(r.samples.back().state, ControllerState::kServoing);
}

TEST(Scene, PlainIbvsKeepsASteadyStateErrorOnTheMovingBox) {
  // λ = 2 lags the box by V/λ; at the paper's 0.1 m/s that is 5 cm, more than the half-width of
  // the view at Z*, so the tag is lost. At 0.05 m/s the lag (2.5 cm) stays in view.
  Scenario fast = scenarioFile("plain_vs_lambda2.toml");
  fast.camera.source = FeatureSource::kIdeal;
  fast.duration_s = 6;
  const RunResult lost = runScenario(fast);
  EXPECT_GE(lost.first_lost_s, 0) << "at 0.1 m/s the lag exceeds the view";

  Scenario slow = fast;
  slow.conveyor.speed_mps = 0.05;
  slow.duration_s = 8;
  const RunResult r = runScenario(slow);
  const double error = steadyStateErrorPx(r, 6.0);
  const GeometryTables& g = *defaultModel().geometry;
  const double lag_px = g.camera.fx_px * (0.05 / 2.0) / g.depth_m / std::sqrt(2.0);  // RMS over u and v
  std::printf("plain IBVS, lambda 2, 0.05 m/s: steady-state error %.1f px (V/lambda lag: %.1f px)\n", error, lag_px);
  ASSERT_GE(error, 0);
  EXPECT_GT(error, 50);
  EXPECT_NEAR(error, lag_px, 0.2 * lag_px);
}

TEST(Scene, RenderedImagesThroughAprilTagAreTrackedByTheOracle) {
  Scenario s = scenarioFile("oracle.toml");
  s.camera.source = FeatureSource::kRendered;
  s.duration_s = 5;
  const RunResult r = runScenario(s);
  const double error = steadyStateErrorPx(r, 4.0);
  std::printf("oracle, rendered + AprilTag: steady-state error %.3f px, %d frames without detection\n", error,
              r.frames_missed);
  EXPECT_GE(error, 0);
  EXPECT_LT(error, 1.5);
  EXPECT_EQ(r.frames_missed, 0);
  // The controller acts on detected, not true, features: they differ, a little.
  double differ = 0;
  int frames = 0;
  for (const RunSample& sample : r.samples) {
    if (!sample.frame) continue;
    differ += (sample.measured_px - sample.s_px).cwiseAbs().maxCoeff();
    ++frames;
  }
  ASSERT_GT(frames, 100);
  EXPECT_GT(differ / frames, 1e-4);
  EXPECT_LT(differ / frames, 2.0);
}

TEST(Scene, LatencyDelaysTheFeaturesAndNothingArrivesWhenTheTagIsOutOfView) {
  Scenario s = scenarioFile("oracle.toml");
  s.duration_s = 0.5;
  s.camera.latency_s = 0.1;
  const RunResult r = runScenario(s);
  for (const RunSample& sample : r.samples) {
    if (sample.frame) {
      EXPECT_GE(sample.t_s, 0.1 - 1e-9);
      break;
    }
  }
  Scenario away = s;
  away.conveyor.start_m.x() += 0.5;  // the tag far outside the view
  const RunResult none = runScenario(away);
  EXPECT_EQ(none.frames_sent, 0);
  EXPECT_GT(none.frames_missed, 0);
  for (const RunSample& sample : none.samples) EXPECT_TRUE(sample.twist.isZero(0)) << "no features, no motion";
}

TEST(Scene, RecordsThreeDemonstrationsInModelExportsFormat) {
  Scenario s = scenarioFile("demonstrations.toml");
  s.duration_s = 2;
  const auto demos = recordDemonstrations(s, defaultModel(), defaultPandaUrdfPath());
  EXPECT_EQ(demos.demoIds(), (std::vector<int>{0, 1, 2}));
  EXPECT_GT(demos.samples.size(), 3u * 55u);  // 30 Hz for 2 s each
  const auto again = model_export::parseDemonstrations(model_export::formatDemonstrations(demos), "demos.csv");
  EXPECT_EQ(again.samples.size(), demos.samples.size());
  EXPECT_DOUBLE_EQ(again.metadata.lambda, 2.0);
}

}  // namespace
}  // namespace ilvs::sim
