// The recorded lockstep runs (firmware/targets/replay/: the paper's ILVS and ILVS+) through this
// build's core: the same commands as on the machine they were recorded on. The Cortex-M7 images run the same check
// (firmware/targets/cortex_m7/), so host, aarch64 and Cortex-M7 are held to one recording.
#include <gtest/gtest.h>

#include <cstdio>

#include "model/default_model.hpp"
#include "port/replay/frame_replay.hpp"
#include "targets/replay/recorded_ilvs_plus_speed_step.hpp"
#include "targets/replay/recorded_similar_start.hpp"

namespace ilvs::port {
namespace {

constexpr float kTolerance = 1.5e-4f;                     // 1.5 steps of the twist encoding

TEST(RecordedReplay, ThisBuildSendsTheRecordedCommands) {
  ASSERT_EQ(defaultModel().crc32, replay::kSimilarStartFramesModelCrc)
      << "the default model changed: re-record the run (bash firmware/targets/replay/record.sh)";
  const ReplayResult r = replayRecordedRun(replay::kSimilarStartFrames, replay::kSimilarStartFramesCount, defaultModel(),
                                           lockstepConfig(CompensationMode::kGmr, 2, 500), kTolerance);
  EXPECT_TRUE(r.passed());
  EXPECT_EQ(r.steps, 500u);
  EXPECT_EQ(r.twist_frames_compared, 1000u);
  EXPECT_EQ(r.twist_mismatches, 0u);
  EXPECT_LE(r.max_twist_diff, kTolerance);
  EXPECT_EQ(r.status_frames_compared, 20u);
  EXPECT_EQ(r.status_mismatches, 0u);
  EXPECT_NEAR(r.twist_abs_sum, 43.4364, 1000 * kTolerance) << "digest of the replayed twists";
  std::printf("replay: %u steps, max twist difference %.3g, digest %.4f\n", r.steps, r.max_twist_diff, r.twist_abs_sum);
}

TEST(RecordedReplay, AnotherGainIsCaught) {
  const ReplayResult r = replayRecordedRun(replay::kSimilarStartFrames, replay::kSimilarStartFramesCount, defaultModel(),
                                           lockstepConfig(CompensationMode::kGmr, 2.5, 500), kTolerance);
  EXPECT_FALSE(r.passed());
  EXPECT_GT(r.twist_mismatches, 0u);
}

// ILVS+ on a yawed start, an unseen belt speed and a speed step: both filters, the trust GMR, the
// fade and the slow filter's restart, closed loop.
TEST(RecordedReplay, ThisBuildSendsTheRecordedIlvsPlusCommands) {
  ASSERT_EQ(defaultModel().crc32, replay::kIlvsPlusSpeedStepFramesModelCrc)
      << "the default model changed: re-record the runs (bash firmware/targets/replay/record.sh)";
  const ReplayResult r = replayRecordedRun(replay::kIlvsPlusSpeedStepFrames, replay::kIlvsPlusSpeedStepFramesCount,
                                           defaultModel(), lockstepConfig(CompensationMode::kIlvsPlus, 2, 500),
                                           kTolerance);
  EXPECT_TRUE(r.passed());
  EXPECT_EQ(r.steps, 1000u);
  EXPECT_EQ(r.twist_frames_compared, 2000u);
  EXPECT_EQ(r.twist_mismatches, 0u);
  EXPECT_LE(r.max_twist_diff, kTolerance);
  EXPECT_EQ(r.status_frames_compared, 40u);
  EXPECT_EQ(r.status_mismatches, 0u);
  // The run goes through both of the law's branches: the fast filter fed forward (the start, the
  // step) and the slow one (trusted).
  EXPECT_GT(r.plus_fast_steps, 50u);
  EXPECT_GT(r.plus_slow_steps, 200u);
  EXPECT_NEAR(r.twist_abs_sum, 332.9131, 1000 * kTolerance) << "digest of the replayed twists";
  std::printf("ILVS+ replay: %u steps (%u fed the slow filter forward, %u the fast one), max twist difference %.3g, "
              "digest %.4f\n",
              r.steps, r.plus_slow_steps, r.plus_fast_steps, r.max_twist_diff, r.twist_abs_sum);
}

TEST(RecordedReplay, AnotherIlvsPlusGainIsCaught) {
  const ReplayResult r = replayRecordedRun(replay::kIlvsPlusSpeedStepFrames, replay::kIlvsPlusSpeedStepFramesCount,
                                           defaultModel(), lockstepConfig(CompensationMode::kIlvsPlus, 2.5, 500),
                                           kTolerance);
  EXPECT_FALSE(r.passed());
  EXPECT_GT(r.twist_mismatches, 0u);
}

}  // namespace
}  // namespace ilvs::port
