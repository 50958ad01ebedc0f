// The firmware application behind its bus: frames in, twist/status frames out, over the
// in-process loopback bus a host peer uses.
#include <gtest/gtest.h>

#include <vector>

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

// Bus-synchronous, the step's time is the host's Sync time, so the camera times are on the node's
// clock: a set stamped 80 ms before the Sync it is stepped at is 80 ms old to ILVS+. With a model
// trained on sets of 0–50 ms the Status frame on the bus carries fault bit 7 (bit 31); a
// free-running node does not know the camera's clock, takes the set as of now and says nothing.
TEST(CanNodeIlvsPlus, ABusSynchronousNodeMeasuresTheSetsAgeAndReportsItOverCan) {
  IlvsPlusTables plus = *defaultModel().plus;
  plus.sensor_latency_s[0] = 0;
  plus.sensor_latency_s[1] = Scalar(0.05);
  plus.sensor_noise_px[0] = plus.sensor_period_s[0] = 0;  // any noise and period: the age alone is judged
  plus.sensor_noise_px[1] = plus.sensor_period_s[1] = Scalar(1e6);
  ModelView model = defaultModel();
  model.plus = &plus;
  model.crc32 = modelCrc(model);
  for (const bool bus_synchronous : {true, false}) {
    SCOPED_TRACE(bus_synchronous ? "bus-synchronous" : "free-running");
    CanNodeConfig config;
    config.bus_synchronous = bus_synchronous;
    config.status_period_steps = 1;
    config.controller.mode = CompensationMode::kIlvsPlus;
    config.controller.start_enabled = true;
    CanNode node;
    ASSERT_EQ(node.init(model, config), ModelCheck::kOk);
    can::E2eSender host_tx;
    can::HostRx host_rx;
    const std::uint32_t time_us = 7000000;  // 7000 ms: 2904 ms modulo 4096
    FeatureSet set{};
    set.sequence = 1;
    set.camera_time_ms = static_cast<std::uint16_t>((time_us / 1000 - 80) % 4096);
    for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = defaultModel().geometry->desired_px[i] + 2.0f;
    std::vector<can::CanFrame> rx;
    ControllerStatus status{};
    bool status_seen = false;
    for (int k = 0; k < 3; ++k) {  // boot, the set, and the step after it (where it is judged, with its trust)
      rx.clear();
      if (k == 1) {
        const auto frames = can::encodeFeatureSet(set, host_tx);
        rx.assign(frames.begin(), frames.end());
      }
      const std::uint32_t now_us = time_us - 2000 + 2000u * std::uint32_t(k);
      if (bus_synchronous) rx.push_back(can::encodeSync(now_us, host_tx));
      can::CanFrame tx[kMaxTxFramesPerStep];
      const std::size_t sent = node.step(now_us, rx.data(), rx.size(), 0, tx, kMaxTxFramesPerStep);
      status_seen = false;
      for (std::size_t i = 0; i < sent; ++i) {
        can::HostRxEvent event;
        ASSERT_EQ(host_rx.accept(tx[i], event), can::FrameCheck::kOk);
        if (event.has_status) {
          status = event.status;
          status_seen = true;
        }
      }
    }
    ASSERT_TRUE(node.outputs().law_evaluated);
    EXPECT_NEAR(node.outputs().law.latency_s, bus_synchronous ? 0.080 : 0.0, 1e-6);
    ASSERT_TRUE(status_seen);
    EXPECT_EQ(status.state, ControllerState::kServoing);
    EXPECT_EQ((status.fault_bits & fault_bits::kSensorOutsideModel) != 0, bus_synchronous);
  }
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


// ---------------------------------------------------------------------------------------------
// Authenticated link (docs/protocol.md, "Message authentication").

LinkKey testLinkKey(std::uint64_t boot_seed = 7) {
  LinkKey key;
  for (std::size_t i = 0; i < key.key.size(); ++i) key.key[i] = static_cast<std::uint8_t>(0xA0 + i);
  key.boot_seed = boot_seed;
  return key;
}

// The node free-running and authenticated, with a host peer that signs what it sends.
class AuthenticatedNodeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    CanNodeConfig config;
    config.status_period_steps = 10;
    config.authenticated = true;
    const LinkKey key = testLinkKey();
    ASSERT_EQ(node_.init(defaultModel(), config, &key), ModelCheck::kOk);
    host_auth_.start(can::AuthRole::kHost, key.key, 99);
    host_rx_.authenticateWith(&host_auth_);
  }
  std::size_t step(const std::vector<can::CanFrame>& frames) {
    can::CanFrame tx[kMaxTxFramesPerStep];
    const std::size_t sent = node_.step(now_us_, frames.data(), frames.size(), 0, tx, kMaxTxFramesPerStep);
    now_us_ += 2000;
    twist_seen_ = false;
    for (std::size_t i = 0; i < sent; ++i) {
      can::HostRxEvent event;
      EXPECT_EQ(host_rx_.accept(tx[i], event), can::FrameCheck::kOk);
      if (event.has_twist) {
        twist_seen_ = true;
        for (int j = 0; j < kTwistDim; ++j) twist_[j] = event.twist[j];
      }
      if (event.has_status) status_ = event.status;
      if (tx[i].id == can::kIdFirmwareSession) ++sessions_heard_;
    }
    return sent;
  }
  can::CanFrame hostSession() { return can::encodeSession(can::kIdHostSession, host_auth_.announcement(), host_tx_); }
  std::vector<can::CanFrame> command(HostRequest request) {
    can::CanFrame frames[2];
    const std::size_t n = can::encodeHostCommandAuthenticated({request, CompensationMode::kNone}, host_tx_, host_auth_, frames);
    return {frames, frames + n};
  }
  std::vector<can::CanFrame> features(std::uint8_t sequence, float shift_px) {
    FeatureSet set{};
    set.sequence = sequence;
    set.camera_time_ms = sequence;
    for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = defaultModel().geometry->desired_px[i] + shift_px;
    can::CanFrame frames[kCorners + 1];
    const std::size_t n = can::encodeFeatureSetAuthenticated(set, host_tx_, host_auth_, frames);
    return {frames, frames + n};
  }

  CanNode node_;
  can::SessionAuth host_auth_;
  can::E2eSender host_tx_;
  can::HostRx host_rx_;
  std::uint64_t now_us_ = 0;
  bool twist_seen_ = false;
  int sessions_heard_ = 0;
  float twist_[kTwistDim] = {};
  ControllerStatus status_{};
};

TEST_F(AuthenticatedNodeTest, ServosOnlyOnAuthenticFramesAndSignsItsTwists) {
  // First step: Status, RejectCounters and the Session frame; no twist, the host's nonce is unknown.
  step({});
  EXPECT_FALSE(twist_seen_);
  EXPECT_EQ(sessions_heard_, 1) << "announced at once";
  EXPECT_TRUE(status_.authenticated);
  ASSERT_TRUE(host_auth_.canSend()) << "the host learned the firmware's nonce from its Session frame";
  // Unauthenticated frames (the old protocol) do nothing.
  step({can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host_tx_)});
  const auto plain = can::encodeFeatureSet(FeatureSet{1, 1, {}}, host_tx_);
  step({plain.begin(), plain.end()});
  EXPECT_NE(node_.outputs().status.state, ControllerState::kServoing);
  EXPECT_FALSE(node_.outputs().status.enabled);
  // The host's Session frame: twists from now on, signed; then an authentic enable and set. Every
  // host Session frame is answered (the reply may be lost).
  sessions_heard_ = 0;
  step({hostSession()});
  EXPECT_TRUE(twist_seen_);
  step({hostSession()});
  EXPECT_EQ(sessions_heard_, 2);
  step(command(HostRequest::kEnable));
  EXPECT_TRUE(node_.outputs().status.enabled);
  step(features(2, 15.0f));
  EXPECT_EQ(node_.outputs().status.state, ControllerState::kServoing);
  for (std::uint8_t s = 3; s < 40; ++s) step(features(s, 15.0f));
  EXPECT_GT(twist_[0], 0.0f);
  for (int j = 0; j < kTwistDim; ++j) EXPECT_NEAR(twist_[j], node_.outputs().velocity(j), 0.5e-4);
  EXPECT_EQ(host_rx_.rejects().total(), 0u);
  EXPECT_EQ(node_.rejects().unauthenticated, 2u) << "the plain command and set, replaced unauthenticated";
}

TEST_F(AuthenticatedNodeTest, TheSameInputsGiveTheSameTwistsAsUnauthenticated) {
  CanNode plain;
  CanNodeConfig config;
  config.status_period_steps = 10;
  ASSERT_EQ(plain.init(defaultModel(), config), ModelCheck::kOk);
  can::E2eSender plain_tx;
  step({});
  step({hostSession()});
  std::uint64_t plain_now = 0;
  auto plainStep = [&](const std::vector<can::CanFrame>& frames) {
    can::CanFrame tx[kMaxTxFramesPerStep];
    plain.step(plain_now, frames.data(), frames.size(), 0, tx, kMaxTxFramesPerStep);
    plain_now += 2000;
  };
  plainStep({});
  plainStep({});
  step(command(HostRequest::kEnable));
  plainStep({can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, plain_tx)});
  for (std::uint8_t s = 1; s < 120; ++s) {
    const float shift = 20.0f - 0.1f * s;
    step(features(s, shift));
    FeatureSet set{};
    set.sequence = s;
    set.camera_time_ms = s;
    for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = defaultModel().geometry->desired_px[i] + shift;
    const auto frames = can::encodeFeatureSet(set, plain_tx);
    plainStep({frames.begin(), frames.end()});
    for (int j = 0; j < kTwistDim; ++j) ASSERT_EQ(node_.outputs().velocity(j), plain.outputs().velocity(j)) << int(s);
  }
  EXPECT_EQ(node_.outputs().status.state, ControllerState::kServoing);
}

TEST(AuthenticatedNode, WithoutAKeyItRefusesAndSaysWhy) {
  CanNode node;
  CanNodeConfig config;
  config.status_period_steps = 5;
  config.authenticated = true;
  ASSERT_EQ(node.init(defaultModel(), config, nullptr), ModelCheck::kOk);
  EXPECT_TRUE(node.missingKey());
  can::E2eSender host_tx;
  can::HostRx host_rx;  // a monitor without a key reads Status all the same
  int statuses = 0;
  for (int step = 0; step < 50; ++step) {
    std::vector<can::CanFrame> rx = {can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host_tx)};
    const auto set = can::encodeFeatureSet(FeatureSet{static_cast<std::uint8_t>(step), 0, {600, 400, 700, 400, 700, 300, 600, 300}},
                                           host_tx);
    rx.insert(rx.end(), set.begin(), set.end());
    can::CanFrame tx[kMaxTxFramesPerStep];
    const std::size_t sent = node.step(2000u * step, rx.data(), rx.size(), 0, tx, kMaxTxFramesPerStep);
    for (std::size_t i = 0; i < sent; ++i) {
      ASSERT_NE(tx[i].id, can::kIdTwistLinear) << "no twist without a key";
      ASSERT_NE(tx[i].id, can::kIdTwistAngular);
      can::HostRxEvent event;
      ASSERT_EQ(host_rx.accept(tx[i], event), can::FrameCheck::kOk);
      if (!event.has_status) continue;
      ++statuses;
      EXPECT_EQ(event.status.state, ControllerState::kSafeStop);
      EXPECT_EQ(event.status.reason, StopReason::kMissingKey);
      EXPECT_TRUE(event.status.authenticated);
    }
  }
  EXPECT_EQ(statuses, 10);
  EXPECT_STREQ(toString(StopReason::kMissingKey), "missing-key");
}

}  // namespace
}  // namespace ilvs
