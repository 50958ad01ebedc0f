// The firmware application behind its bus: frames in, twist/status frames out, over the
// in-process loopback bus a host peer uses.
#include <gtest/gtest.h>

#include "ilvs/can_node.hpp"
#include "ilvs/supervisor.hpp"
#include "model/default_model.hpp"
#include "port/loopback/loopback_bus.hpp"

namespace ilvs {
namespace {

TEST(LoopbackBus, CarriesFramesBothWaysInOrderAndDropsWhenFull) {
  port::LoopbackBus bus;
  can::CanFrame frame{};
  EXPECT_FALSE(bus.firmware().receive(frame));
  for (std::uint32_t i = 0; i < port::LoopbackBus::kQueueFrames; ++i) {
    frame.id = i;
    ASSERT_TRUE(bus.host().send(frame));
  }
  frame.id = 999;
  EXPECT_FALSE(bus.host().send(frame));  // full: dropped, not blocked
  EXPECT_EQ(bus.dropped(), 1u);
  for (std::uint32_t i = 0; i < port::LoopbackBus::kQueueFrames; ++i) {
    ASSERT_TRUE(bus.firmware().receive(frame));
    EXPECT_EQ(frame.id, i);
  }
  EXPECT_FALSE(bus.firmware().receive(frame));
  frame.id = 7;
  ASSERT_TRUE(bus.firmware().send(frame));
  EXPECT_FALSE(bus.firmware().receive(frame)) << "a node does not hear its own frames";
  ASSERT_TRUE(bus.host().receive(frame));
  EXPECT_EQ(frame.id, 7u);
}

class CanNodeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    CanNodeConfig config;
    config.status_period_steps = 10;
    ASSERT_EQ(node_.init(defaultModel(), config), ModelCheck::kOk);
  }
  // One period: the host's frames in, the node's frames decoded by a host receiver.
  std::size_t step(std::initializer_list<can::CanFrame> rx) {
    const std::vector<can::CanFrame> frames(rx);
    can::CanFrame tx[kMaxTxFramesPerStep];
    const std::size_t sent = node_.step(now_us_, frames.data(), frames.size(), overruns_, tx, kMaxTxFramesPerStep);
    now_us_ += 2000;
    twist_seen_ = status_seen_ = false;
    for (std::size_t i = 0; i < sent; ++i) {
      can::HostRxEvent event;
      EXPECT_EQ(host_rx_.accept(tx[i], event), can::FrameCheck::kOk);
      if (event.has_twist) {
        twist_seen_ = true;
        for (int j = 0; j < kTwistDim; ++j) twist_[j] = event.twist[j];
      }
      if (event.has_status) {
        status_seen_ = true;
        status_ = event.status;
      }
    }
    return sent;
  }
  std::array<can::CanFrame, kCorners> features(std::uint8_t sequence, float shift_px) {
    FeatureSet set{};
    set.sequence = sequence;
    set.camera_time_ms = sequence;
    for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = defaultModel().geometry->desired_px[i] + shift_px;
    return can::encodeFeatureSet(set, host_tx_);
  }

  CanNode node_;
  can::E2eSender host_tx_;
  can::HostRx host_rx_;
  std::uint64_t now_us_ = 0;
  std::uint32_t overruns_ = 0;
  bool twist_seen_ = false;
  bool status_seen_ = false;
  float twist_[kTwistDim] = {};
  ControllerStatus status_{};
};

TEST_F(CanNodeTest, ServosOnFramesAndSendsTheLimitedTwist) {
  EXPECT_EQ(step({}), 4u);  // twist pair + status + reject counters in the first period
  EXPECT_TRUE(twist_seen_);
  ASSERT_TRUE(status_seen_);
  EXPECT_EQ(status_.state, ControllerState::kWaitingForFeatures);
  EXPECT_EQ(status_.reason, StopReason::kNotEnabled);
  EXPECT_EQ(step({can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host_tx_)}), 2u);
  const auto set = features(1, 15.0f);
  step({set[2], set[0], set[3], set[1]});  // any order completes the set
  EXPECT_EQ(node_.outputs().status.state, ControllerState::kServoing);
  for (int i = 0; i < 50; ++i) step({});
  // Features 15 px right of s*: the camera moves right; what went on the bus is the command, quantized.
  EXPECT_GT(twist_[0], 0.0f);
  for (int j = 0; j < kTwistDim; ++j) EXPECT_NEAR(twist_[j], node_.outputs().velocity(j), 0.5e-4);
}

// Tables changed after generation (CRC-32 mismatch): the node never servos, whatever arrives, and
// says why over CAN: every Status frame carries kSafeStop / kModelIntegrity and the fault bit,
// every twist frame is zero.
TEST_F(CanNodeTest, CorruptedModelTablesAreRefusedAndReportedOverCan) {
  GeometryTables corrupted_geometry = *defaultModel().geometry;
  corrupted_geometry.desired_px[3] += 0.5f;
  ModelView corrupted = defaultModel();
  corrupted.geometry = &corrupted_geometry;
  CanNodeConfig config;
  config.status_period_steps = 10;
  ASSERT_EQ(node_.init(corrupted, config), ModelCheck::kCrcMismatch);
  int status_frames = 0;
  for (int i = 0; i < 200; ++i) {
    if (i == 1) step({can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kGmr}, host_tx_)});
    const auto set = features(std::uint8_t(i + 1), 20.0f);  // far from s*: a servoing node would move
    step({set[0], set[1], set[2], set[3]});
    ASSERT_TRUE(twist_seen_);
    for (int j = 0; j < kTwistDim; ++j) ASSERT_EQ(twist_[j], 0.0f) << "step " << i;
    ASSERT_NE(node_.outputs().status.state, ControllerState::kServoing);
    if (status_seen_) {
      ++status_frames;
      EXPECT_EQ(status_.state, ControllerState::kSafeStop);
      EXPECT_EQ(status_.reason, StopReason::kModelIntegrity);
      EXPECT_TRUE(status_.fault_bits & fault_bits::kModelIntegrity);
    }
  }
  EXPECT_EQ(status_frames, 21);  // 201 steps (the enable request took one), a Status every 10th
}

TEST_F(CanNodeTest, RejectedFramesAndOverrunsAreReportedInTheStatusFrame) {
  step({can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host_tx_)});
  auto set = features(1, 5.0f);
  can::CanFrame corrupted = set[1];
  corrupted.data[5] ^= 0x01;  // CRC must catch it
  can::CanFrame short_frame = set[2];
  short_frame.dlc = 7;
  step({set[0], corrupted, short_frame, set[0]});  // bad CRC, wrong DLC, repeated counter
  EXPECT_EQ(node_.rejects().bad_crc, 1u);
  EXPECT_EQ(node_.rejects().wrong_dlc, 1u);
  EXPECT_EQ(node_.rejects().bad_counter, 1u);
  EXPECT_NE(node_.outputs().status.state, ControllerState::kServoing) << "an incomplete set moves nothing";
  overruns_ = 3;
  for (int i = 0; i < 10 && !status_seen_; ++i) step({});
  ASSERT_TRUE(status_seen_);
  EXPECT_EQ(status_.rejected_frames, 3u);
  EXPECT_EQ(status_.overruns, 3u);
}

TEST_F(CanNodeTest, FramesOfOtherNodesAreIgnoredAndNotCounted) {
  can::CanFrame foreign{0x123, 8, {1, 2, 3, 4, 5, 6, 7, 8}};
  step({foreign, foreign});
  EXPECT_EQ(node_.rejects().total(), 0u);
}

// Bus-synchronous: one step per valid Sync, at its time, and none otherwise.
class SyncNodeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    CanNodeConfig config;
    config.bus_synchronous = true;
    config.status_period_steps = 1000;
    ASSERT_EQ(node_.init(defaultModel(), config), ModelCheck::kOk);
  }
  std::size_t feed(const std::vector<can::CanFrame>& frames) {
    can::CanFrame tx[kMaxTxFramesPerStep];
    return node_.step(999999999, frames.data(), frames.size(), 0, tx, kMaxTxFramesPerStep);
  }
  std::vector<can::CanFrame> corners(std::uint8_t sequence, float shift_px) {
    FeatureSet set{};
    set.sequence = sequence;
    for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = defaultModel().geometry->desired_px[i] + shift_px;
    const auto frames = can::encodeFeatureSet(set, tx_);
    return {frames.begin(), frames.end()};
  }
  can::CanFrame sync(std::uint32_t time_us) { return can::encodeSync(time_us, tx_); }
  CanNode node_;
  can::E2eSender tx_;
};

TEST_F(SyncNodeTest, StepsOnlyOnValidSyncFramesAtTheirTime) {
  EXPECT_EQ(feed({sync(0)}), 4u);  // boot → waiting; twist pair + status + reject counters
  EXPECT_EQ(feed({can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, tx_)}), 0u);
  EXPECT_EQ(node_.steps(), 1u) << "no Sync, no step";
  EXPECT_EQ(feed(corners(1, 10.0f)), 0u);
  EXPECT_EQ(node_.steps(), 1u);
  // The enable and the set wait for the Sync; the step runs at the Sync's time, not the port's.
  EXPECT_EQ(feed({sync(2000)}), 2u);
  EXPECT_EQ(node_.steps(), 2u);
  EXPECT_EQ(node_.lastStepTimeUs(), 2000u);
  EXPECT_TRUE(node_.lastStepHadFeatures());
  EXPECT_EQ(node_.outputs().status.state, ControllerState::kServoing);
  // A corrupted Sync is rejected (bad CRC) and makes no step.
  can::CanFrame corrupt = sync(4000);
  corrupt.data[2] ^= 0x01;
  EXPECT_EQ(feed({corrupt}), 0u);
  EXPECT_EQ(node_.steps(), 2u);
  EXPECT_EQ(node_.rejects().bad_crc, 1u);
  EXPECT_EQ(feed({sync(6000)}), 2u);
  EXPECT_EQ(node_.lastStepTimeUs(), 6000u);
  EXPECT_FALSE(node_.lastStepHadFeatures());
}

TEST_F(SyncNodeTest, HostTimeIsExtendedAcrossTheThirtyTwoBitWrap) {
  feed({sync(0xFFFFF000u)});
  EXPECT_EQ(node_.lastStepTimeUs(), 0xFFFFF000u);
  feed({sync(0x00000800u)});  // wrapped
  EXPECT_EQ(node_.lastStepTimeUs(), (std::uint64_t{1} << 32) + 0x800u);
  feed({sync(0x00001000u)});
  EXPECT_EQ(node_.lastStepTimeUs(), (std::uint64_t{1} << 32) + 0x1000u);
}

TEST_F(SyncNodeTest, TheWatchdogRunsOnHostTime) {
  feed({can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, tx_), sync(0)});
  auto frames = corners(1, 5.0f);
  frames.push_back(sync(1000));
  feed(frames);
  ASSERT_EQ(node_.outputs().status.state, ControllerState::kServoing) << toString(node_.outputs().status.reason);
  // No features for longer than the 100 ms timeout of host time: safe stop, however fast the Syncs came.
  for (std::uint32_t t = 3000; t <= 103000; t += 2000) feed({sync(t)});
  EXPECT_EQ(node_.outputs().status.state, ControllerState::kSafeStop);
  EXPECT_EQ(node_.outputs().status.reason, StopReason::kStaleFeatures);
}

TEST_F(CanNodeTest, AStopRequestRampsTheCommandToRest) {
  step({can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host_tx_)});
  for (std::uint8_t s = 1; s < 120; ++s) {
    const auto set = features(s, 30.0f);
    step({set[0], set[1], set[2], set[3]});
  }
  ASSERT_GT(node_.outputs().velocity.norm(), 0.003f) << "moving before the stop";
  node_.requestStop();
  int steps = 0;
  for (std::uint8_t s = 120; steps < 500 && !node_.outputs().velocity.isZero(0); ++s, ++steps) {
    const auto set = features(s, 30.0f);
    step({set[0], set[1], set[2], set[3]});  // fresh features keep coming: the stop still holds
  }
  EXPECT_TRUE(node_.outputs().velocity.isZero(0));
  EXPECT_EQ(node_.outputs().status.reason, StopReason::kHostStop);
  EXPECT_LE(steps * 0.002, 0.1408 + 0.002) << "within the documented stop bound";
  can::CanFrame tx[2];
  ASSERT_EQ(node_.encodeZeroTwist(tx, 2), 2u);
  can::HostRxEvent event;
  EXPECT_EQ(host_rx_.accept(tx[0], event), can::FrameCheck::kOk);
  EXPECT_EQ(host_rx_.accept(tx[1], event), can::FrameCheck::kOk) << "the node's own counters";
  ASSERT_TRUE(event.has_twist);
  for (float v : event.twist) EXPECT_EQ(v, 0.0f);
}

}  // namespace
}  // namespace ilvs
