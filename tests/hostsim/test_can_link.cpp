// The simulated robot's side of the CAN link (hostsim/link/can_link.hpp), over the in-process
// loopback bus: lockstep runs with the firmware core behind real frames, communication loss.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <thread>

#include "arm_model.hpp"
#include "arm_scene.hpp"
#include "can_link.hpp"
#include "model/default_model.hpp"
#include "port/loopback/loopback_bus.hpp"
#include "run_log_compare.hpp"
#include "scenario.hpp"

namespace ilvs::sim {
namespace {

Scenario similarStart(double duration_s) {
  Scenario sc = readScenario(std::string(ILVS_SCENARIO_DIR) + "/similar_start.toml");
  sc.camera.source = FeatureSource::kIdeal;
  sc.duration_s = duration_s;
  return sc;
}

TEST(CanLink, LockstepOverTheLoopbackBusServoesWithEveryStepAnswered) {
  const Scenario sc = similarStart(3.0);
  ArmScene scene(sc, defaultModel(), defaultPandaUrdfPath());
  LoopbackFirmware firmware(defaultModel(), sc.controller);
  CanLinkConfig config;
  config.bus_synchronous = true;
  CanLink link(firmware.hostEndpoint(), [&](std::int64_t t) { return firmware.pump(t); }, config);
  scene.setExternalController(&link);
  const RunResult result = scene.run(sc.q0);
  const std::size_t steps = result.samples.size();
  EXPECT_EQ(steps, 1500u);
  EXPECT_EQ(link.stats().twists_received, steps) << "one twist pair per Sync";
  EXPECT_EQ(link.stats().steps_without_reply, 0u);
  EXPECT_EQ(link.stats().host_rejects.total(), 0u);
  EXPECT_EQ(firmware.node().rejects().total(), 0u);
  EXPECT_EQ(firmware.node().steps(), steps);
  ASSERT_TRUE(link.stats().have_status);
  EXPECT_EQ(link.stats().last_status.state, ControllerState::kServoing);
  EXPECT_EQ(link.stats().last_status.mode, CompensationMode::kGmr) << "the scenario's mode, set over the bus";
  EXPECT_LT(result.samples.back().error_rms_px, 30.0) << "converging";
}

TEST(CanLink, LockstepRunsAreDeterministicCommandForCommand) {
  const Scenario sc = similarStart(2.0);
  const std::string a = ::testing::TempDir() + "/link_a.csv", b = ::testing::TempDir() + "/link_b.csv";
  for (const std::string& path : {a, b}) {
    ArmScene scene(sc, defaultModel(), defaultPandaUrdfPath());
    const RunResult r = runOverLink(scene, sc, defaultModel(), LinkOptions{}, sc.q0);
    writeRunLog(path, r, *defaultModel().geometry, sc);
  }
  const RunLogComparison same = compareRunLogs(a, b);
  EXPECT_EQ(same.steps, 1000u);
  EXPECT_EQ(same.max_twist_diff, 0.0);
  EXPECT_EQ(same.twist_steps_differing, 0u);
  // The comparison sees a changed command.
  Scenario other = sc;
  other.controller.lambda = 2.5;
  ArmScene scene(other, defaultModel(), defaultPandaUrdfPath());
  writeRunLog(b, runOverLink(scene, other, defaultModel(), LinkOptions{}, other.q0), *defaultModel().geometry, other);
  EXPECT_GT(compareRunLogs(a, b).max_twist_diff, 1e-3);
}

TEST(CanLink, LockstepWithoutRepliesStopsTheRobot) {
  const Scenario sc = similarStart(1.5);
  ArmScene scene(sc, defaultModel(), defaultPandaUrdfPath());
  LoopbackFirmware firmware(defaultModel(), sc.controller);
  CanLinkConfig config;
  config.bus_synchronous = true;
  config.link_timeout_s = 0.002;
  int pumps = 0;
  // The firmware answers the first 400 steps (0.8 s), then goes silent.
  CanLink link(firmware.hostEndpoint(), [&](std::int64_t t) { return ++pumps <= 400 ? firmware.pump(t) : false; },
               config);
  scene.setExternalController(&link);
  const RunResult result = scene.run(sc.q0);
  EXPECT_GT(link.stats().steps_without_reply, 300u);
  EXPECT_EQ(link.stats().link_losses, 1u);
  bool moved = false;
  for (const RunSample& s : result.samples) moved = moved || (s.t_s < 0.8 && s.twist.norm() > 1e-3);
  EXPECT_TRUE(moved);
  EXPECT_EQ(result.samples.back().twist.norm(), 0.0) << "no answer: the robot is commanded to stop";
}

TEST(CanLink, FreeRunningWithASilentControllerNeverMovesTheRobot) {
  const Scenario sc = similarStart(0.3);  // 0.3 s at wall-clock pace
  ArmScene scene(sc, defaultModel(), defaultPandaUrdfPath());
  port::LoopbackBus bus;  // nobody on the firmware's end
  CanLinkConfig config;
  config.link_timeout_s = 0.05;
  CanLink link(bus.host(), [](std::int64_t) { return false; }, config);
  scene.setExternalController(&link);
  const RunResult result = scene.run(sc.q0);
  for (const RunSample& s : result.samples) ASSERT_EQ(s.twist.norm(), 0.0) << "at t = " << s.t_s;
  EXPECT_EQ(link.stats().link_losses, 1u);
  EXPECT_EQ(link.stats().twists_received, 0u);
  EXPECT_GT(link.stats().frames_sent, 4u) << "the feature frames still went out";
}

// Free-running pace: ticks 1 ms apart (simulated), driven by hand; `pause_at_ms` sleeps before
// that tick, as a starved machine would.
// `features_every` > 0: a feature set goes out every that many ticks, as the camera sends them.
CanLinkStats freeRunTicks(int ticks, int pause_at_ms, int pause_ms, int lag_at_start_ms, int features_every = 0) {
  port::LoopbackBus bus;
  CanLinkConfig config;
  config.link_timeout_s = 10;
  CanLink link(bus.host(), [](std::int64_t) { return false; }, config);
  link.beginRun(similarStart(1.0));
  std::this_thread::sleep_for(std::chrono::milliseconds(lag_at_start_ms));
  for (int k = 0; k < ticks; ++k) {
    if (k == pause_at_ms) std::this_thread::sleep_for(std::chrono::milliseconds(pause_ms));
    FeatureSet set{};
    set.sequence = static_cast<std::uint8_t>(k);
    const bool camera_frame = features_every > 0 && k % features_every == 0;
    link.tick(static_cast<std::uint64_t>(k) * 1000u, true, camera_frame ? &set : nullptr, nullptr);
  }
  return link.stats();
}

TEST(CanLinkPace, FreeRunningMeasuresAStallOfTheSimulationAndWhenItHappened) {
  const CanLinkStats stats = freeRunTicks(400, 200, 150, 0);
  EXPECT_GE(stats.max_stall_ms, 150.0 - 1.0) << "the tick after the pause was ~150 ms late in a window that was not";
  EXPECT_NEAR(stats.max_stall_at_s, 0.200, 0.0015);
  EXPECT_GE(stats.max_lateness_ms, 149.0);
}

TEST(CanLinkPace, AStartingLagThatOnlyShrinksIsNoStall) {
  // 300 ms behind from the first tick, catching up: late, but never waiting on the simulation more
  // within the run than at its start.
  const CanLinkStats stats = freeRunTicks(200, -1, 0, 300);
  EXPECT_GE(stats.max_lateness_ms, 250.0);
  EXPECT_LT(stats.max_stall_ms, 50.0) << "the lag shrank from tick to tick";
}

TEST(CanLinkPace, AFeatureGapBeyondTheFirmwaresTimeoutIsCountedAndEndsTheFedTail) {
  // A set every 33 ms; the simulation pauses 150 ms before tick 200 (the set of tick 198 was the
  // last before it, the next goes out at tick 231, as the late ticks catch up at once): one gap
  // of ~150 ms on the wall clock, beyond the 100 ms timeout.
  const CanLinkStats stats = freeRunTicks(500, 200, 150, 0, 33);
  EXPECT_EQ(stats.feature_gaps_over_timeout, 1u);
  EXPECT_GE(stats.max_feature_gap_ms, 145.0);
  EXPECT_NEAR(stats.fed_since_s, 0.231, 0.0015) << "fed again from the first set after the pause";
  EXPECT_NEAR(stats.last_tick_s - stats.fed_since_s, 0.499 - 0.231, 0.0015);
}

TEST(CanLinkPace, SetsWithinTheTimeoutKeepTheWholeRunFed) {
  const CanLinkStats stats = freeRunTicks(300, 100, 40, 0, 33);  // 33 + 40 ms < 100 ms
  EXPECT_EQ(stats.feature_gaps_over_timeout, 0u);
  EXPECT_EQ(stats.fed_since_s, 0.0);
  EXPECT_LT(stats.max_feature_gap_ms, 100.0);
}

}  // namespace
}  // namespace ilvs::sim
