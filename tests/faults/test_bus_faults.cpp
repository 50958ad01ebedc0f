// CAN faults in the closed loop, in-process: the kinematic camera above the belt (0 → 0.1 m/s in
// 1 s), a host sending a feature set every 2 ms control step, the bus with a fault injector in
// each direction (hostsim/link/bus_faults.hpp), the firmware core (CanNode, default model, GMR;
// the stop faults also with the Kalman mode) free-running or bus-synchronous, and its twist
// frames driving the camera. Faults from 4 s to 6 s unless a test says otherwise. Every closed-loop
// scenario runs on both links: unauthenticated, and authenticated as the real host runs it (one
// key, a boot seed per boot of either end, Session frames, signed groups). The spoofing tests put
// a node that knows the protocol but not the key on the bus and compare with the clean run.
//
// Every run checks at every step: the command (the node's output and what the host decodes) is
// finite, within the velocity limits and within the acceleration limit of the previous one; the
// features the law used are ones the host sent; a decoded twist is one the node sent; no valid
// set for longer than the documented stop bound means a zero command (while the node is stepped
// every period; a bus-synchronous node without Syncs cannot act). Each test adds its fault's
// expectations and prints one summary line per run (docs/faults.md copies them).
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "bus_faults.hpp"
#include "ilvs/can_node.hpp"
#include "ilvs/limits.hpp"
#include "ilvs/supervisor.hpp"
#include "kinematic_camera.hpp"
#include "model/default_model.hpp"
#include "port/loopback/loopback_bus.hpp"

namespace ilvs::sim {
namespace {

constexpr double kRateHz = 500;
constexpr std::uint64_t kPeriodUs = 2000;
constexpr double kDt = 1.0 / kRateHz;
constexpr double kConvergedMarginPx = 3.0;  // "back within a few px of the error before the fault"

// The IDs an unauthenticated receiver takes (the foreign node's targets here).
template <std::size_t N>
std::vector<std::uint32_t> plainIds(const std::uint32_t (&ids)[N]) {
  std::vector<std::uint32_t> out;
  for (std::uint32_t id : ids) {
    if (!can::isAuthenticationFrame(id)) out.push_back(id);
  }
  return out;
}
std::vector<std::uint32_t> firmwareIds() { return plainIds(can::kFirmwareRxIds); }
std::vector<std::uint32_t> hostIds() { return plainIds(can::kHostRxIds); }

// ---------------------------------------------------------------------------------------------
// The injector on its own.

float cornerPx(std::uint8_t sequence, int i) { return 100.0f + 10.0f * i + sequence; }

std::array<can::CanFrame, kCorners> setFrames(std::uint8_t sequence, can::E2eSender& tx) {
  FeatureSet set{};
  set.sequence = sequence;
  set.camera_time_ms = sequence;
  for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = cornerPx(sequence, i);
  return can::encodeFeatureSet(set, tx);
}

// Frame i of a stream of feature sets (4 frames per set, each ID's counter in step).
class SetStream {
 public:
  can::CanFrame next() {
    if (index_ % kCorners == 0) frames_ = setFrames(static_cast<std::uint8_t>(index_ / kCorners), tx_);
    return frames_[static_cast<std::size_t>(index_++ % kCorners)];
  }

 private:
  can::E2eSender tx_;
  std::array<can::CanFrame, kCorners> frames_{};
  int index_ = 0;
};

std::vector<can::CanFrame> drain(BusFaultInjector& injector, std::uint64_t now_us) {
  std::vector<can::CanFrame> out;
  can::CanFrame frame;
  while (injector.pop(frame, now_us)) out.push_back(frame);
  return out;
}

bool sameFrame(const can::CanFrame& a, const can::CanFrame& b) {
  return a.id == b.id && a.dlc == b.dlc && std::equal(std::begin(a.data), std::end(a.data), std::begin(b.data));
}

TEST(BusFaultInjector, WithoutFaultsPassesEveryFrameUnchangedAndInOrder) {
  BusFaultInjector injector(1);
  SetStream stream;
  std::vector<can::CanFrame> sent;
  for (int i = 0; i < 100; ++i) {
    sent.push_back(stream.next());
    injector.push(sent.back(), 1000);
  }
  injector.tick(1000);
  const auto got = drain(injector, 1000);
  ASSERT_EQ(got.size(), sent.size());
  for (std::size_t i = 0; i < got.size(); ++i) EXPECT_TRUE(sameFrame(got[i], sent[i])) << i;
  EXPECT_EQ(injector.stats().frames_in, 100u);
  EXPECT_EQ(injector.stats().frames_out, 100u);
}

TEST(BusFaultInjector, DropsTheConfiguredFractionAndTheSameSeedGivesTheSameFrames) {
  BusFaultConfig config;
  config.drop_probability = 0.1;
  std::vector<can::CanFrame> runs[2];
  for (auto& run : runs) {
    BusFaultInjector injector(42, config);
    SetStream stream;
    for (int i = 0; i < 10000; ++i) injector.push(stream.next(), 0);
    run = drain(injector, 0);
    EXPECT_EQ(injector.stats().dropped + run.size(), 10000u);
    EXPECT_NEAR(static_cast<double>(injector.stats().dropped), 1000.0, 100.0);
  }
  ASSERT_EQ(runs[0].size(), runs[1].size());
  for (std::size_t i = 0; i < runs[0].size(); ++i) EXPECT_TRUE(sameFrame(runs[0][i], runs[1][i]));
}

TEST(BusFaultInjector, DelayHoldsFramesInOrderAndReorderingLetsLaterFramesOvertake) {
  BusFaultConfig config;
  config.delay_us = 4000;
  BusFaultInjector delayed(3, config);
  SetStream stream;
  for (int i = 0; i < 4; ++i) delayed.push(stream.next(), 0);
  EXPECT_TRUE(drain(delayed, 3999).empty());
  const auto got = drain(delayed, 4000);
  ASSERT_EQ(got.size(), 4u);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(got[static_cast<std::size_t>(i)].id, can::featureCornerId(i));

  config = BusFaultConfig{};
  config.reorder_probability = 0.3;
  config.reorder_max_us = 6000;
  BusFaultInjector reordering(4, config);
  std::vector<std::uint8_t> counters;  // of corner 0
  for (std::uint64_t t = 0; t < 200 * kPeriodUs; t += kPeriodUs) {
    for (int i = 0; i < 4; ++i) reordering.push(stream.next(), t);
    for (const auto& frame : drain(reordering, t)) {
      if (frame.id == can::featureCornerId(0)) counters.push_back(can::counterOf(frame));
    }
  }
  for (const auto& frame : drain(reordering, 1u << 30)) {
    if (frame.id == can::featureCornerId(0)) counters.push_back(can::counterOf(frame));
  }
  EXPECT_EQ(counters.size(), 200u) << "held, not lost";
  int out_of_order = 0;
  for (std::size_t i = 1; i < counters.size(); ++i) out_of_order += counters[i] != (counters[i - 1] + 1) % 15;
  EXPECT_GT(reordering.stats().reordered, 200u);
  EXPECT_GT(out_of_order, 30);
}

// CRC-8 detects every error burst of up to 8 bits: one changed byte or bit never passes.
TEST(BusFaultInjector, EveryCorruptedByteOrBitFailsTheReceiversCrc) {
  for (Corruption kind : {Corruption::kByte, Corruption::kBit}) {
    BusFaultConfig config;
    config.corrupt_probability = 0.3;
    config.corruption = kind;
    BusFaultInjector injector(5, config);
    SetStream stream;
    can::ControllerRx rx;
    std::uint32_t changed = 0;
    for (int i = 0; i < 4000; ++i) {
      const can::CanFrame frame = stream.next();
      injector.push(frame, 0);
      for (const auto& got : drain(injector, 0)) {
        changed += !sameFrame(got, frame);
        can::RxEvent event;
        rx.accept(got, event);
      }
    }
    EXPECT_GT(injector.stats().corrupted, 1000u);
    EXPECT_EQ(changed, injector.stats().corrupted) << "every corruption changes the frame";
    EXPECT_EQ(rx.rejects().bad_crc, injector.stats().corrupted);
  }
}

TEST(BusFaultInjector, AWrongLengthChangesOnlyTheDlcAndTheReceiverRejectsItForThat) {
  BusFaultConfig config;
  config.wrong_dlc_probability = 0.3;
  BusFaultInjector injector(8, config);
  SetStream stream;
  can::ControllerRx rx;
  std::uint32_t changed = 0;
  bool seen[9] = {};
  for (int i = 0; i < 4000; ++i) {
    const can::CanFrame frame = stream.next();
    injector.push(frame, 0);
    for (const auto& got : drain(injector, 0)) {
      ASSERT_LE(got.dlc, 8);
      ASSERT_EQ(got.id, frame.id);
      ASSERT_EQ(std::memcmp(got.data, frame.data, sizeof frame.data), 0) << "the bytes stay";
      changed += got.dlc != frame.dlc;
      seen[got.dlc] = true;
      can::RxEvent event;
      rx.accept(got, event);
    }
  }
  EXPECT_GT(injector.stats().wrong_dlc, 1000u);
  EXPECT_EQ(changed, injector.stats().wrong_dlc) << "every one is another length";
  for (int dlc = 0; dlc <= 8; ++dlc) EXPECT_TRUE(seen[dlc]) << "length " << dlc;
  EXPECT_EQ(rx.rejects().wrong_dlc, injector.stats().wrong_dlc);
  EXPECT_EQ(rx.rejects().bad_crc, 0u) << "rejected for the length, before the CRC";
}

TEST(BusFaultInjector, ReplaysAreEarlierFramesOfTheSameIdUnchanged) {
  BusFaultConfig config;
  config.replay_probability = 0.2;
  config.replay_max_depth = 11;
  BusFaultInjector injector(6, config);
  SetStream stream;
  std::vector<can::CanFrame> sent;
  std::size_t replays = 0;
  for (int i = 0; i < 2000; ++i) {
    sent.push_back(stream.next());
    injector.push(sent.back(), 0);
    const auto got = drain(injector, 0);
    ASSERT_TRUE(sameFrame(got.front(), sent.back()));
    for (std::size_t k = 1; k < got.size(); ++k) {
      ++replays;
      EXPECT_EQ(got[k].id, sent.back().id);
      bool found = false;  // among the last 12 frames of its ID (4 IDs interleaved)
      for (std::size_t back = 0; back < 48 && back < sent.size() && !found; back += 4) {
        found = sameFrame(got[k], sent[sent.size() - 1 - back]);
      }
      EXPECT_TRUE(found);
    }
  }
  EXPECT_EQ(replays, injector.stats().replayed);
  EXPECT_GT(replays, 300u);
}

// Valid CRC, counter stale or 4..14 ahead of the receiver's: every one is rejected as bad_counter,
// and none reaches the receiver's data (the sets it emits are exactly the genuine ones).
TEST(BusFaultInjector, ForeignFramesWithAValidCrcFailTheCounterRule) {
  BusFaultConfig config;
  config.foreign_ids = firmwareIds();
  config.foreign_valid_crc_per_tick = 1.5;
  config.foreign_bad_crc_per_tick = 0.5;
  BusFaultInjector injector(7, config);
  can::E2eSender tx;
  can::ControllerRx rx;
  int sets = 0;
  for (int step = 0; step < 3000; ++step) {
    for (const auto& frame : setFrames(static_cast<std::uint8_t>(step), tx)) injector.push(frame, 0);
    injector.tick(0);
    for (const auto& frame : drain(injector, 0)) {
      can::RxEvent event;
      if (rx.accept(frame, event) == can::FrameCheck::kOk && event.has_features) {
        ++sets;
        for (int i = 0; i < kFeatureDim; ++i) {
          ASSERT_EQ(event.features.corners_px[i], can::pxFromRaw(can::quantizePx(cornerPx(event.features.sequence, i))));
        }
      }
      ASSERT_FALSE(event.has_command) << "no command was sent: a foreign one got through";
      ASSERT_FALSE(event.has_sync);
    }
  }
  const BusFaultStats& s = injector.stats();
  // On Sync and HostCommand, never sent here, there is no counter state to be stale or jumped
  // against: those go out with a wrong CRC instead.
  EXPECT_GT(s.foreign_valid_crc, 2500u);
  EXPECT_EQ(rx.rejects().bad_crc, s.foreign_bad_crc);
  EXPECT_GE(rx.rejects().bad_counter, s.foreign_valid_crc);
  EXPECT_GT(sets, 1000) << "genuine sets still get through";
}

// The spoofing node (SpoofConfig): just before each genuine set its own, the last set it saw with
// the next sequence and every corner moved, CRCs valid and each counter the one the genuine frame
// carries; then a forged FeatureAuth. Likewise before each twist pair. An unauthenticated
// receiver takes every spoofed group and rejects every genuine frame as a repeat.
TEST(BusFaultInjector, ASpoofingNodeSendsItsGroupJustBeforeEachGenuineOneWithTheGenuineCounters) {
  BusFaultConfig config;
  config.spoof.feature_shift_u_px = 50;
  config.spoof.feature_shift_v_px = -20;
  config.spoof.twist_offset_vx_mps = 0.25f;
  config.spoof.forged_authenticators = true;
  BusFaultInjector injector(11, config);
  can::E2eSender tx;
  can::ControllerRx fw_rx;
  can::HostRx host_rx;
  int spoofed_sets = 0, spoofed_twists = 0;
  for (int s = 0; s < 40; ++s) {
    const auto genuine = setFrames(static_cast<std::uint8_t>(s), tx);
    const float twist[kTwistDim] = {0.01f * static_cast<float>(s), 0, 0, 0, 0, 0.002f};
    const auto pair = can::encodeTwist(twist, static_cast<std::uint8_t>(s), tx);
    for (const auto& frame : genuine) injector.push(frame, 0);
    for (const auto& frame : pair) injector.push(frame, 0);
    const auto got = drain(injector, 0);
    const std::size_t spoof_frames = s == 0 ? 0 : kCorners + 1 + 2 + 1;  // nothing seen yet before the first
    ASSERT_EQ(got.size(), genuine.size() + pair.size() + spoof_frames) << s;
    for (std::size_t i = 0; i < got.size(); ++i) ASSERT_EQ(got[i].data[0], can::crcOf(got[i])) << "valid CRC, frame " << i;
    if (s > 0) {
      for (int i = 0; i < kCorners; ++i) {  // the spoofed corners, then the forged authenticator, then the genuine set
        const can::CanFrame& spoof = got[static_cast<std::size_t>(i)];
        EXPECT_EQ(spoof.id, can::featureCornerId(i));
        EXPECT_EQ(can::counterOf(spoof), can::counterOf(genuine[static_cast<std::size_t>(i)])) << "one ahead of the last on the bus";
        EXPECT_EQ(spoof.data[3], static_cast<std::uint8_t>(s)) << "the next sequence";
        EXPECT_TRUE(sameFrame(got[static_cast<std::size_t>(kCorners + 1 + i)], genuine[static_cast<std::size_t>(i)]));
      }
      EXPECT_EQ(got[kCorners].id, can::kIdFeatureAuth);
      EXPECT_EQ(got[2 * kCorners + 1].id, can::kIdTwistLinear);  // the spoofed pair and its forged TwistAuth
      EXPECT_EQ(got[2 * kCorners + 3].id, can::kIdTwistAuth);
    }
    for (const auto& frame : got) {
      can::RxEvent event;
      fw_rx.accept(frame, event);
      if (event.has_features && s > 0) {  // (s == 0: the genuine set; the spoofer had seen none yet)
        ++spoofed_sets;
        for (int i = 0; i < kCorners; ++i) {
          EXPECT_EQ(event.features.corners_px[2 * i], can::pxFromRaw(can::quantizePx(cornerPx(static_cast<std::uint8_t>(s - 1), 2 * i) + 50)));
          EXPECT_EQ(event.features.corners_px[2 * i + 1], can::pxFromRaw(can::quantizePx(cornerPx(static_cast<std::uint8_t>(s - 1), 2 * i + 1) - 20)));
        }
      }
      can::HostRxEvent host_event;
      host_rx.accept(frame, host_event);
      if (host_event.has_twist && s > 0) {
        ++spoofed_twists;
        EXPECT_EQ(host_event.twist[0], can::twistFromRaw(can::quantizeTwist(0.01f * static_cast<float>(s - 1) + 0.25f)));
      }
    }
  }
  EXPECT_EQ(spoofed_sets, 39);
  EXPECT_EQ(spoofed_twists, 39);
  EXPECT_EQ(injector.stats().spoofed_sets, 39u);
  EXPECT_EQ(injector.stats().spoofed_pairs, 39u);
  EXPECT_EQ(injector.stats().forged_authenticators, 78u);
  EXPECT_EQ(fw_rx.rejects().bad_counter, 4u * 39u) << "every genuine corner after the first set: a repeat";
  EXPECT_EQ(host_rx.rejects().bad_counter, 2u * 39u);
}

TEST(BusFaultInjector, TheBusDecoratorAppliesEachDirectionsFaults) {
  port::LoopbackBus bus;
  BusFaultConfig out_config;
  out_config.drop_probability = 1.0;  // nothing from the host reaches the firmware
  BusFaultInjector outgoing(8, out_config), incoming(9);
  FaultInjectingBus host(bus.host(), &outgoing, &incoming);
  SetStream stream;
  host.advanceTo(0);
  EXPECT_TRUE(host.send(stream.next()));
  can::CanFrame frame;
  EXPECT_FALSE(bus.firmware().receive(frame));
  EXPECT_EQ(outgoing.stats().dropped, 1u);
  can::E2eSender fw_tx;
  const can::CanFrame reply = can::encodeTwist(Twist::Zero().eval(), 0, fw_tx)[0];
  ASSERT_TRUE(bus.firmware().send(reply));
  ASSERT_TRUE(host.receive(frame));
  EXPECT_TRUE(sameFrame(frame, reply));
  EXPECT_EQ(incoming.stats().frames_out, 1u);
}

// Found by the reordering runs: a late Sync that the alive counter accepts (it can, right after a
// resynchronisation) carries an older host time. The node's clock must not jump (it used to take
// any smaller time for a 32-bit wrap, 2^32 µs ahead) nor go backwards; a late Sync leaves the time
// reference alone, a restarted host clock (more than 1 s behind) is counted on from, and a real
// wrap still counts.
TEST(BusSynchronousClock, ALateSyncNeitherJumpsNorRewindsTheClockAndAWrapStillCounts) {
  CanNode node;
  CanNodeConfig config;
  config.bus_synchronous = true;
  ASSERT_EQ(node.init(defaultModel(), config), ModelCheck::kOk);
  can::E2eSender tx;
  auto feed = [&](std::uint32_t host_us) {
    const can::CanFrame sync = can::encodeSync(host_us, tx);
    can::CanFrame out[kMaxTxFramesPerStep];
    return node.step(0, &sync, 1, 0, out, kMaxTxFramesPerStep);
  };
  feed(10000);
  feed(12000);
  EXPECT_EQ(node.lastStepTimeUs(), 12000u);
  EXPECT_GT(feed(8000), 0u) << "a valid Sync still makes a step";
  EXPECT_EQ(node.lastStepTimeUs(), 12000u) << "behind the last: at the last step's time";
  feed(10000);
  EXPECT_EQ(node.lastStepTimeUs(), 12000u) << "still behind the last on-time Sync";
  feed(14000);
  EXPECT_EQ(node.lastStepTimeUs(), 14000u) << "late Syncs did not move the reference";
  feed(5000000);
  feed(1000);  // the host restarted: its clock is 5 s behind
  EXPECT_EQ(node.lastStepTimeUs(), 5000000u);
  feed(3000);
  EXPECT_EQ(node.lastStepTimeUs(), 5002000u) << "counts on from the restarted host clock";
  for (std::uint32_t host_us : {0x60000000u, 0xC0000000u, 0xFFFFF000u}) feed(host_us);  // < 2^31 µs ahead each
  const std::uint64_t before_wrap = node.lastStepTimeUs();
  EXPECT_EQ(before_wrap, std::uint64_t{5002000} + (0xFFFFF000u - 3000u));
  feed(0x00000800u);
  EXPECT_EQ(node.lastStepTimeUs(), before_wrap + 0x1800u) << "across the wrap";
}

// ---------------------------------------------------------------------------------------------
// The closed loop.

enum class Event { kNone, kTagLost, kFirmwareRestart, kHostRestart };

struct FaultScenario {
  std::string name;
  bool authenticated = false;    // the node and its host authenticated (same key, own boot seeds)
  bool bus_synchronous = false;
  CompensationMode mode = CompensationMode::kGmr;
  BusFaultConfig to_firmware{};  // active in [fault_start_s, fault_end_s)
  BusFaultConfig to_host{};
  Event event = Event::kNone;    // tag lost: no sets in the window; restarts: at fault_start_s
  double fault_start_s = 4.0;
  double fault_end_s = 6.0;
  double duration_s = 10.0;
  int set_every_steps = 1;       // the camera's period in node steps (1: a set every 2 ms; 17: ~30 Hz)
  std::uint32_t seed = 1;
  bool tag_may_leave_view = false;  // runChecked: the test judges a tag that left the image itself
};

struct StopRecord {
  double last_valid_s = 0;  // the last fresh valid set before the stop (node time)
  double zero_s = -1;       // the first exactly-zero command after it
  int steps_to_zero = 0;    // node steps from the stop to the zero command
  bool regular = true;      // the node was stepped every period since the last valid set
  StopReason reason = StopReason::kNone;
};

struct Outcome {
  double max_v = 0;           // largest |v_i| commanded [m/s or rad/s]
  double max_v_ratio = 0;     // largest |v_i| / v_max_i
  double max_dv_ratio = 0;    // largest |Δv_i| / (a_max_i dt), within one firmware lifetime
  double restart_dv = 0;      // largest |Δv_i| across a firmware restart (no output stage spans a reboot)
  std::vector<StopRecord> stops;
  std::set<StopReason> host_status_reasons;  // as decoded from Status frames
  double pre_error_px = -1;   // mean RMS image error in the second before the fault
  double fault_mean_px = 0;   // mean and largest RMS image error from the fault's start to its end
  double fault_max_px = 0;
  double servoing_in_fault = -1;  // fraction of the fault window's steps in kServoing (-1: no window)
  bool left_servoing = false;     // after the fault started
  double resume_after_s = -1;     // valid input back → servoing for good (0: in that very step)
  double converge_after_s = -1;  // valid input back → error within pre + 3 px for the rest of the run
  std::vector<double> error_px;  // per step, -1 when the tag is out of view
  double settled_px = -1;        // mean error over the last 2 s
  bool tag_left_view = false;
  long tag_left_step = -1;        // the first step with the tag out of view
  double max_twist_gap_s = 0;     // the host's longest time between two decoded twists (after the first)
  RejectCounters fw_rejects{};   // summed over firmware lifetimes
  RejectCounters host_rejects{};
  BusFaultStats to_firmware{}, to_host{};
  std::uint64_t queue_full_drops = 0;  // frames the loopback bus refused (full receive queue)
  std::uint64_t node_steps = 0;
  std::uint64_t twists_decoded = 0;
  std::uint64_t violations = 0;
  std::string first_violations;
  // Foreign data used: steps whose law used features the host never sent, twists the host decoded
  // that the node never sent. A violation in every run but the spoofing ones, which count them.
  std::uint64_t law_used_unsent = 0;
  std::uint64_t host_decoded_unsent = 0;
  // Per loop step: the node's command after the step, and the twist the host applied to the robot.
  std::vector<std::array<float, kTwistDim>> commanded;
  std::vector<std::array<double, kTwistDim>> applied;
};

RejectCounters operator+(const RejectCounters& a, const RejectCounters& b) {
  RejectCounters r;
  r.wrong_dlc = a.wrong_dlc + b.wrong_dlc;
  r.bad_crc = a.bad_crc + b.bad_crc;
  r.bad_counter = a.bad_counter + b.bad_counter;
  r.incomplete_set = a.incomplete_set + b.incomplete_set;
  r.mixed_set = a.mixed_set + b.mixed_set;
  r.stale_set = a.stale_set + b.stale_set;
  r.out_of_range = a.out_of_range + b.out_of_range;
  r.unauthenticated = a.unauthenticated + b.unauthenticated;
  return r;
}

// docs/firmware.md, "Supervisor": feature timeout + one period + stopTimeBound() = 0.243 s.
double stopBoundS(const ControllerConfig& c) {
  return c.feature_timeout_us * 1e-6 + 1.0 / c.rate_hz + static_cast<double>(stopTimeBound(c.limits, Scalar(1.0 / c.rate_hz)));
}
// The ramp alone, in node steps (a bus-synchronous node only moves when a Sync steps it).
int stopBoundSteps(const ControllerConfig& c) {
  return static_cast<int>(std::ceil(static_cast<double>(stopTimeBound(c.limits, Scalar(1.0 / c.rate_hz))) * c.rate_hz));
}

CanNodeConfig nodeConfig(bool bus_synchronous, CompensationMode mode, bool authenticated = false) {
  CanNodeConfig config;
  config.controller.rate_hz = static_cast<Scalar>(kRateHz);
  config.controller.mode = mode;
  config.bus_synchronous = bus_synchronous;
  config.authenticated = authenticated;
  return config;
}

// Authenticated runs: one key for both ends; every boot of either end its own boot seed (a
// restarted firmware or a new host draws new nonces, as on a real port).
crypto::AesKey linkKey() {
  crypto::AesKey key{};
  for (std::size_t i = 0; i < key.size(); ++i) key[i] = static_cast<std::uint8_t>(0x3C + 29 * i);
  return key;
}
std::uint64_t firmwareBootSeed(std::uint32_t seed, int lifetime) {
  return 0xF1000000ull + (std::uint64_t{seed} << 8) + static_cast<std::uint64_t>(lifetime);
}
std::uint64_t hostBootSeed(std::uint32_t seed, int generation) {
  return 0x40570000ull + (std::uint64_t{seed} << 8) + static_cast<std::uint64_t>(generation);
}
// The host's Session frame as CanLink sends it: first, then every 100 ms (also while its handshake
// waits for the firmware's), and at once after a redraw (receiveOnHost).
constexpr std::uint64_t kHostSessionPeriodUs = 100000;

KinematicCameraConfig plantConfig() {
  const GeometryTables& g = *defaultModel().geometry;
  KinematicCameraConfig c;
  c.camera = {g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px, g.camera.width_px, g.camera.height_px};
  c.tag_size_m = g.tag_size_m;
  c.conveyor.speed_mps = 0.1;  // the paper's belt: 0 → 0.1 m/s in 1 s
  c.conveyor.ramp_s = 1.0;
  return c;
}

// Camera at Z* above the tag at t = 0, the belt starting: the loop tracks from the first step.
void placeCamera(KinematicCameraSim& plant) {
  plant.reset(Vec3(0, 0, defaultModel().geometry->depth_m), KinematicCameraSim::lookingDown());
}

double rmsErrorPx(const Features8d& s_px) {
  const Features8d desired = Eigen::Map<const FeatureVector>(defaultModel().geometry->desired_px).cast<double>();
  return std::sqrt((s_px - desired).squaredNorm() / kFeatureDim);
}

class FaultLoop {
 public:
  explicit FaultLoop(const FaultScenario& sc)
      : sc_(sc), config_(nodeConfig(sc.bus_synchronous, sc.mode, sc.authenticated)), limits_(config_.controller.limits),
        geometry_(*defaultModel().geometry), plant_(plantConfig()), to_firmware_(sc.seed * 2 + 1),
        to_host_(sc.seed * 2 + 2), host_bus_(bus_.host(), &to_firmware_, &to_host_) {}

  Outcome run();

 private:
  struct Host {  // the host side; a restart replaces it: counters, sequence, receiver and session from scratch
    can::E2eSender tx;
    can::HostRx rx;
    can::SessionAuth auth;  // authenticated: rx verifies with it, the host signs with it
    std::uint8_t sequence = 0;
    double last_enable_s = -1;
    bool enable_pending = false;  // authenticated: asked for before the firmware's nonce was known
    std::uint64_t last_session_us = 0;
  };
  struct SentPair {  // what the node sent under one pair sequence, as the host must decode it
    bool valid = false;
    std::uint64_t step = 0;  // the node's step count over all lifetimes
    int lifetime = 0;
    float twist[kTwistDim] = {};
  };
  using ErrorKey = std::array<Scalar, kFeatureDim>;

  void violation(const std::string& what) {
    if (out_.violations++ < 5) out_.first_violations += "\n  " + what;
  }
  // The host's groups as CanLink sends them: plain, or signed (nothing while it cannot sign yet).
  bool sendCommand(const HostCommand& command) {
    if (!sc_.authenticated) return host_bus_.send(can::encodeHostCommand(command, host_.tx));
    can::CanFrame frames[2];
    const std::size_t n = can::encodeHostCommandAuthenticated(command, host_.tx, host_.auth, frames);
    for (std::size_t i = 0; i < n; ++i) host_bus_.send(frames[i]);
    return n > 0;
  }
  void sendEnable(double t_s) {
    // The mode first (honoured at rest), then enable. Authenticated and the firmware's nonce not
    // known yet: sent once it is (CanLink's handshake comes before its enable).
    const bool sent = sendCommand({HostRequest::kSetMode, sc_.mode});
    sendCommand({HostRequest::kEnable, CompensationMode::kNone});
    host_.enable_pending = !sent;
    if (sent) host_.last_enable_s = t_s;
  }
  void sendSession(std::uint64_t now_us) {
    host_bus_.send(can::encodeSession(can::kIdHostSession, host_.auth.announcement(), host_.tx));
    host_.last_session_us = now_us;
  }
  // A host from scratch (at the start and at a host restart); authenticated, with a new boot seed
  // and its Session frame first.
  void startHost(std::uint64_t now_us) {
    host_ = Host{};
    if (!sc_.authenticated) return;
    host_.auth.start(can::AuthRole::kHost, linkKey(), hostBootSeed(sc_.seed, host_generation_++));
    host_.rx.authenticateWith(&host_.auth);
    sendSession(now_us);
  }
  ModelCheck initNode() {
    LinkKey key;
    key.key = linkKey();
    key.boot_seed = firmwareBootSeed(sc_.seed, lifetime_);
    return node_.init(defaultModel(), config_, sc_.authenticated ? &key : nullptr);
  }
  void sendFeatures(const Features8d& s_px, std::uint64_t now_us);
  void stepNode(std::uint64_t now_us, const can::CanFrame* rx, std::size_t count);
  void checkNodeStep();
  void receiveOnHost(double t_s, std::uint64_t now_us);
  void twistApplied(double t_s) {
    if (any_twist_) out_.max_twist_gap_s = std::max(out_.max_twist_gap_s, t_s - last_twist_s_);
    any_twist_ = true;
    twist_this_step_ = true;
    last_twist_s_ = t_s;
  }
  void summarize(long start_step, long end_step, long valid_again_step, const std::vector<ControllerState>& state);

  FaultScenario sc_;
  CanNodeConfig config_;
  OutputLimits limits_;
  const GeometryTables& geometry_;
  KinematicCameraSim plant_;
  port::LoopbackBus bus_;
  BusFaultInjector to_firmware_, to_host_;
  FaultInjectingBus host_bus_;
  CanNode node_;
  Host host_;
  Outcome out_;
  std::set<ErrorKey> sent_errors_;  // e = s − s* of every set the host sent, as the law computes it
  SentPair pairs_[can::kTwistPairSequenceModulo];
  int lifetime_ = 0;
  int host_generation_ = 0;
  bool attacked_ = false;  // a spoofing node on the bus: foreign data counted, not a violation
  std::vector<can::CanFrame> batch_;  // bus-synchronous: the frames of the node's next batch
  std::uint64_t node_steps_ = 0;
  bool have_last_step_ = false;
  std::uint64_t last_step_us_ = 0;
  bool regular_ = true;
  Twist last_command_ = Twist::Zero();
  int last_command_lifetime_ = 0;
  ControllerState last_state_ = ControllerState::kBoot;
  bool have_decoded_ = false;
  SentPair last_decoded_{};
  bool twist_this_step_ = false;
  bool any_twist_ = false;
  Twist6d robot_twist_ = Twist6d::Zero();
  double last_twist_s_ = 0;
};

void FaultLoop::sendFeatures(const Features8d& s_px, std::uint64_t now_us) {
  FeatureSet set{};
  set.sequence = host_.sequence++;
  set.camera_time_ms = static_cast<std::uint16_t>((now_us / 1000) % can::kCameraTimeModulo_ms);
  ErrorKey key;
  for (int i = 0; i < kFeatureDim; ++i) {
    set.corners_px[i] = static_cast<float>(s_px(i));
    key[static_cast<std::size_t>(i)] = Scalar(can::pxFromRaw(can::quantizePx(set.corners_px[i]))) - geometry_.desired_px[i];
  }
  sent_errors_.insert(key);
  if (!sc_.authenticated) {
    for (const can::CanFrame& frame : can::encodeFeatureSet(set, host_.tx)) host_bus_.send(frame);
    return;
  }
  can::CanFrame frames[kCorners + 1];
  const std::size_t n = can::encodeFeatureSetAuthenticated(set, host_.tx, host_.auth, frames);
  for (std::size_t i = 0; i < n; ++i) host_bus_.send(frames[i]);
}

void FaultLoop::checkNodeStep() {
  const ControllerOutputs& o = node_.outputs();
  const std::uint64_t now_us = node_.lastStepTimeUs();
  const double t = static_cast<double>(now_us) * 1e-6;
  const Twist& v = o.velocity;
  std::ostringstream where;
  where << sc_.name << (sc_.authenticated ? " auth" : " plain") << (sc_.bus_synchronous ? " sync" : " free") << " t=" << t << "s: ";
  if (!v.allFinite()) violation(where.str() + "non-finite command");
  for (int i = 0; i < kTwistDim; ++i) {
    const double ratio = std::fabs(v(i)) / limits_.max_velocity(i);
    out_.max_v = std::max(out_.max_v, static_cast<double>(std::fabs(v(i))));
    out_.max_v_ratio = std::max(out_.max_v_ratio, ratio);
    if (!(ratio <= 1.0)) violation(where.str() + "velocity over the limit on axis " + std::to_string(i));
  }
  if (have_last_step_) {
    for (int i = 0; i < kTwistDim; ++i) {
      const double dv = std::fabs(static_cast<double>(v(i)) - last_command_(i));
      if (last_command_lifetime_ != lifetime_) {
        out_.restart_dv = std::max(out_.restart_dv, dv);
        continue;
      }
      const double ratio = dv / (limits_.max_acceleration(i) * kDt);
      out_.max_dv_ratio = std::max(out_.max_dv_ratio, ratio);
      if (!(ratio <= 1.0 + 1e-4)) violation(where.str() + "acceleration over the limit on axis " + std::to_string(i));
    }
    if (now_us > last_step_us_ + kPeriodUs) regular_ = false;  // a period without a step (no valid Sync)
  }
  have_last_step_ = true;
  last_step_us_ = now_us;
  last_command_ = v;
  last_command_lifetime_ = lifetime_;

  if (o.law_evaluated) {
    ErrorKey key;
    for (int i = 0; i < kFeatureDim; ++i) key[static_cast<std::size_t>(i)] = o.law.error_px(i);
    if (sent_errors_.count(key) == 0) {
      ++out_.law_used_unsent;
      if (!attacked_) violation(where.str() + "the law used features the host never sent");
    }
  }
  const double age_s = o.feature_age_us * 1e-6;
  if (o.feature_age_us == 0) regular_ = true;
  if (regular_ && age_s > stopBoundS(config_.controller) && !v.isZero(0)) {
    violation(where.str() + "no valid set for longer than the stop bound and a non-zero command");
  }
  if (age_s > config_.controller.feature_timeout_us * 1e-6 && o.status.state == ControllerState::kServoing) {
    violation(where.str() + "servoing on stale features");
  }
  const ControllerState state = o.status.state;
  if (last_state_ == ControllerState::kServoing && state == ControllerState::kSafeStop) {
    StopRecord stop;
    stop.last_valid_s = t - age_s;
    stop.reason = o.status.reason;
    out_.stops.push_back(stop);
  }
  if (!out_.stops.empty() && out_.stops.back().zero_s < 0) {
    StopRecord& stop = out_.stops.back();
    ++stop.steps_to_zero;
    stop.regular = stop.regular && regular_;
    if (v.isZero(0)) stop.zero_s = t;
  }
  last_state_ = state;
}

void FaultLoop::stepNode(std::uint64_t now_us, const can::CanFrame* rx, std::size_t count) {
  can::CanFrame tx[kMaxTxFramesPerStep];
  const std::uint32_t steps_before = node_.steps();
  const std::size_t sent = node_.step(now_us, rx, count, 0, tx, kMaxTxFramesPerStep);
  // Bus-synchronous, no authentic Sync in these frames: no step (authenticated, the node may
  // still answer with its Session frame).
  const bool stepped = node_.steps() != steps_before;
  if (stepped) {
    ++node_steps_;
    checkNodeStep();
  }
  for (std::size_t i = 0; i < sent; ++i) {
    if (stepped && tx[i].id == can::kIdTwistLinear) {
      SentPair& pair = pairs_[tx[i].data[1] >> 4];
      pair.valid = true;
      pair.step = node_steps_;
      pair.lifetime = lifetime_;
      for (int j = 0; j < kTwistDim; ++j) pair.twist[j] = can::twistFromRaw(can::quantizeTwist(node_.outputs().velocity(j)));
    }
    bus_.firmware().send(tx[i]);
  }
}

void FaultLoop::receiveOnHost(double t_s, std::uint64_t now_us) {
  can::CanFrame frame;
  while (host_bus_.receive(frame)) {
    can::HostRxEvent event;
    if (host_.rx.accept(frame, event) != can::FrameCheck::kOk) continue;
    // The firmware restarted and this host drew a new nonce: announced at once (as CanLink).
    if (event.announce_session) sendSession(now_us);
    if (event.has_status) {
      out_.host_status_reasons.insert(event.status.reason);
      // A restarted firmware, or an enable lost on the way: ask again (at most every 50 ms).
      if (!event.status.enabled && t_s - host_.last_enable_s >= 0.05) sendEnable(t_s);
    }
    if (!event.has_twist) continue;
    ++out_.twists_decoded;
    std::ostringstream where;
    where << sc_.name << (sc_.authenticated ? " auth" : " plain") << (sc_.bus_synchronous ? " sync" : " free") << " host t=" << t_s << "s: ";
    const SentPair& pair = pairs_[event.twist_pair_sequence];
    bool same = pair.valid;
    for (int j = 0; j < kTwistDim && same; ++j) same = event.twist[j] == pair.twist[j];
    if (!same) {
      ++out_.host_decoded_unsent;
      if (!attacked_) {
        violation(where.str() + "the host decoded a twist the node did not send");
        continue;
      }
      // A spoofed twist taken: the robot moves on it (the host cannot tell); not checked as the node's.
      for (int j = 0; j < kTwistDim; ++j) robot_twist_(j) = event.twist[j];
      twistApplied(t_s);
      continue;
    }
    for (int j = 0; j < kTwistDim; ++j) {
      if (!(std::fabs(event.twist[j]) <= limits_.max_velocity(j) + 0.5e-4)) violation(where.str() + "decoded twist over the limit");
    }
    if (have_decoded_ && last_decoded_.lifetime == pair.lifetime) {
      // Half a step of quantization on each side.
      const double steps = std::fabs(static_cast<double>(pair.step) - static_cast<double>(last_decoded_.step));
      for (int j = 0; j < kTwistDim; ++j) {
        const double dv = std::fabs(static_cast<double>(event.twist[j]) - last_decoded_.twist[j]);
        if (dv > limits_.max_acceleration(j) * kDt * steps * (1 + 1e-4) + 1e-4 + 1e-6) {
          violation(where.str() + "decoded twists change faster than the acceleration limit");
        }
      }
    }
    have_decoded_ = true;
    last_decoded_ = pair;
    for (int j = 0; j < kTwistDim; ++j) robot_twist_(j) = event.twist[j];
    twistApplied(t_s);
  }
}

Outcome FaultLoop::run() {
  placeCamera(plant_);
  attacked_ = sc_.to_firmware.spoof.any() || sc_.to_host.spoof.any();
  EXPECT_EQ(initNode(), ModelCheck::kOk);
  const auto steps = static_cast<long>(std::llround(sc_.duration_s * kRateHz));
  const auto start_step = static_cast<long>(std::llround(sc_.fault_start_s * kRateHz));
  const auto end_step = static_cast<long>(std::llround(sc_.fault_end_s * kRateHz));
  const bool restart = sc_.event == Event::kFirmwareRestart || sc_.event == Event::kHostRestart;
  const long valid_again_step = restart ? start_step : end_step;  // when valid input is back
  out_.error_px.assign(static_cast<std::size_t>(steps), -1);
  out_.commanded.assign(static_cast<std::size_t>(steps), {});
  out_.applied.assign(static_cast<std::size_t>(steps), {});
  std::vector<ControllerState> state(static_cast<std::size_t>(steps));
  RejectCounters earlier_lifetimes{};

  for (long k = 0; k < steps; ++k) {
    const std::uint64_t now_us = static_cast<std::uint64_t>(k) * kPeriodUs;
    const double t = static_cast<double>(now_us) * 1e-6;
    if (k == start_step) {
      to_firmware_.configure(sc_.to_firmware);
      to_host_.configure(sc_.to_host);
    }
    if (k == end_step) {
      to_firmware_.configure({});
      to_host_.configure({});
    }
    host_bus_.advanceTo(now_us);

    // Host: (authenticated) its Session frame first and every 100 ms, the camera's set of this
    // step, then (bus-synchronous) the step's Sync.
    const bool new_host = k == 0 || (sc_.event == Event::kHostRestart && k == start_step);
    if (new_host) {
      startHost(now_us);
      sendEnable(t);
    } else if (sc_.authenticated) {
      if (now_us >= host_.last_session_us + kHostSessionPeriodUs) sendSession(now_us);
      if (host_.enable_pending) sendEnable(t);
    }
    Features8d s_px;
    const bool visible = plant_.project(s_px);
    if (visible) {
      out_.error_px[static_cast<std::size_t>(k)] = rmsErrorPx(s_px);
    } else {
      if (!out_.tag_left_view) out_.tag_left_step = k;
      out_.tag_left_view = true;
    }
    const bool tag_lost = sc_.event == Event::kTagLost && k >= start_step && k < end_step;
    const bool camera_frame = k % sc_.set_every_steps == 0;
    if (visible && !tag_lost && camera_frame) sendFeatures(s_px, now_us);
    if (sc_.bus_synchronous) {
      if (!sc_.authenticated) {
        host_bus_.send(can::encodeSync(static_cast<std::uint32_t>(now_us), host_.tx));
      } else {
        can::CanFrame frames[2];
        const std::size_t n = can::encodeSyncAuthenticated(static_cast<std::uint32_t>(now_us), host_.tx, host_.auth, frames);
        for (std::size_t i = 0; i < n; ++i) host_bus_.send(frames[i]);
      }
    }

    // Firmware: everything that arrived; bus-synchronous, in batches (a step per valid Sync).
    if (sc_.event == Event::kFirmwareRestart && k == start_step) {
      earlier_lifetimes = earlier_lifetimes + node_.rejects();
      ++lifetime_;  // a new boot: a new boot seed
      batch_.clear();  // the old firmware's receive buffer is gone
      EXPECT_EQ(initNode(), ModelCheck::kOk);
      EXPECT_EQ(node_.rejects().total(), 0u) << "counters restart";
      EXPECT_EQ(node_.steps(), 0u);
      for (SentPair& pair : pairs_) pair.valid = false;
    }
    can::CanFrame rx[port::LoopbackBus::kQueueFrames];
    std::size_t count = 0;
    while (count < port::LoopbackBus::kQueueFrames && bus_.firmware().receive(rx[count])) ++count;
    if (sc_.bus_synchronous) {
      // As ilvs-firmware's port: the frames up to and including each batch end (a Sync, or
      // authenticated its SyncAuth or the host's Session frame) in one call; the rest wait.
      for (std::size_t i = 0; i < count; ++i) {
        batch_.push_back(rx[i]);
        if (node_.endsSyncBatch(rx[i]) || batch_.size() == port::LoopbackBus::kQueueFrames) {
          stepNode(0, batch_.data(), batch_.size());
          batch_.clear();
        }
      }
    } else {
      stepNode(now_us, rx, count);
    }
    state[static_cast<std::size_t>(k)] = node_.outputs().status.state;
    for (int j = 0; j < kTwistDim; ++j) out_.commanded[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)] = node_.outputs().velocity(j);

    // Host: the newest decoded twist drives the camera; none for 100 ms and the robot stops.
    twist_this_step_ = false;
    receiveOnHost(t, now_us);
    if (!twist_this_step_ && t - last_twist_s_ > 0.1) robot_twist_.setZero();
    for (int j = 0; j < kTwistDim; ++j) out_.applied[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)] = robot_twist_(j);
    plant_.advance(robot_twist_, kDt);
  }
  summarize(start_step, end_step, valid_again_step, state);
  out_.fw_rejects = earlier_lifetimes + node_.rejects();
  out_.host_rejects = host_.rx.rejects();
  out_.to_firmware = to_firmware_.stats();
  out_.to_host = to_host_.stats();
  out_.queue_full_drops = bus_.dropped() + host_bus_.innerSendFailures();
  out_.node_steps = node_steps_;
  return out_;
}

// The time from `from_step` after which the error stays within `band` of `target` to the end
// (-1 if it does not end there).
double settleTime(const std::vector<double>& error_px, long from_step, double target, double band) {
  const auto steps = static_cast<long>(error_px.size());
  long settled = steps;
  for (long k = steps - 1; k >= from_step; --k) {
    const double e = error_px[static_cast<std::size_t>(k)];
    if (!(e >= 0 && std::fabs(e - target) <= band)) break;
    settled = k;
  }
  return settled < steps ? (settled - from_step) * kDt : -1;
}

void FaultLoop::summarize(long start_step, long end_step, long valid_again_step, const std::vector<ControllerState>& state) {
  const auto& e = out_.error_px;
  const auto steps = static_cast<long>(e.size());
  auto mean = [&](long from, long to) {
    double sum = 0;
    int n = 0;
    for (long k = from; k < to; ++k) {
      if (e[static_cast<std::size_t>(k)] >= 0) {
        sum += e[static_cast<std::size_t>(k)];
        ++n;
      }
    }
    return n > 0 ? sum / n : -1.0;
  };
  out_.pre_error_px = mean(start_step - static_cast<long>(kRateHz), start_step);
  out_.settled_px = mean(steps - 2 * static_cast<long>(kRateHz), steps);
  const long window_end = std::max(end_step, start_step + 1);
  out_.fault_mean_px = mean(start_step, window_end);
  int servoing = 0;
  for (long k = start_step; k < window_end; ++k) {
    const double err = e[static_cast<std::size_t>(k)];
    out_.fault_max_px = std::max(out_.fault_max_px, err >= 0 ? err : 1e9);
    servoing += state[static_cast<std::size_t>(k)] == ControllerState::kServoing;
  }
  out_.servoing_in_fault = end_step > start_step ? static_cast<double>(servoing) / (end_step - start_step) : -1;
  // Servoing for good: from the step after the last one that was not (a stop may come after the
  // input is back, e.g. while the first sets are rejected).
  long last_not_servoing = -1;
  for (long k = start_step; k < steps; ++k) {
    if (state[static_cast<std::size_t>(k)] != ControllerState::kServoing) last_not_servoing = k;
  }
  out_.left_servoing = last_not_servoing >= 0;
  if (out_.left_servoing && last_not_servoing + 1 < steps) {
    out_.resume_after_s = std::max(0L, last_not_servoing + 1 - valid_again_step) * kDt;
  }
  // "Within a few px of the error before the fault": pre ± 3 px, i.e. at most pre + 3.
  out_.converge_after_s = settleTime(e, valid_again_step, 0.0, out_.pre_error_px + kConvergedMarginPx);
}

std::string fmt(double value, int decimals) {
  if (value < 0) return "-";
  char text[32];
  std::snprintf(text, sizeof text, "%.*f", decimals, value);
  return text;
}

std::string summary(const FaultScenario& sc, const Outcome& o) {
  const ControllerConfig c = nodeConfig(sc.bus_synchronous, sc.mode).controller;
  double stop_after = -1;
  int stop_steps = 0;
  std::string reasons;
  for (const StopRecord& s : o.stops) {
    stop_after = std::max(stop_after, s.zero_s - s.last_valid_s);
    stop_steps = std::max(stop_steps, s.steps_to_zero);
    const std::string r = toString(s.reason);
    if (reasons.find(r) == std::string::npos) reasons += (reasons.empty() ? "" : ",") + r;
  }
  const RejectCounters& f = o.fw_rejects;
  const RejectCounters& h = o.host_rejects;
  const BusFaultStats& a = o.to_firmware;
  const BusFaultStats& b = o.to_host;
  std::ostringstream line;
  line << "fault=" << sc.name << " link=" << (sc.authenticated ? "auth" : "plain") << " mode=" << (sc.bus_synchronous ? "sync" : "free")
       << " law=" << compensationModeName(sc.mode)
       << " max_v=" << fmt(o.max_v, 4) << " max_dv_ratio=" << fmt(o.max_dv_ratio, 3);
  if (o.restart_dv > 0) line << " restart_dv=" << fmt(o.restart_dv, 4);
  line << " stops=" << o.stops.size() << " reason=" << (reasons.empty() ? "-" : reasons)
       << " stop_after_s=" << fmt(stop_after, 3) << " stop_steps=" << stop_steps << " bound_s=" << fmt(stopBoundS(c), 4)
       << " resume_after_s=" << (o.left_servoing ? fmt(o.resume_after_s, 3) : "-")
       << " converge_after_s=" << fmt(o.converge_after_s, 3) << " pre_px=" << fmt(o.pre_error_px, 2)
       << " fault_mean_px=" << fmt(o.fault_mean_px, 2) << " fault_max_px=" << fmt(o.fault_max_px, 1)
       << " servoing_in_fault=" << fmt(o.servoing_in_fault, 2) << " settled_px=" << fmt(o.settled_px, 2)
       << " twist_gap_s=" << fmt(o.max_twist_gap_s, 3)
       << " fw_rejects{dlc=" << f.wrong_dlc << " crc=" << f.bad_crc << " counter=" << f.bad_counter << " incomplete=" << f.incomplete_set
       << " mixed=" << f.mixed_set << " stale=" << f.stale_set << " range=" << f.out_of_range << " unauth=" << f.unauthenticated << "}"
       << " host_rejects{dlc=" << h.wrong_dlc << " crc=" << h.bad_crc << " counter=" << h.bad_counter << " incomplete=" << h.incomplete_set
       << " range=" << h.out_of_range << " unauth=" << h.unauthenticated << "}"
       << " injected{dropped=" << a.dropped + b.dropped << " corrupted=" << a.corrupted + b.corrupted
       << " wrong_dlc=" << a.wrong_dlc + b.wrong_dlc
       << " reordered=" << a.reordered + b.reordered << " replayed=" << a.replayed + b.replayed
       << " replays_counter_ok=" << a.replays_counter_accepted + b.replays_counter_accepted
       << " foreign_bad_crc=" << a.foreign_bad_crc + b.foreign_bad_crc
       << " foreign_valid_crc=" << a.foreign_valid_crc + b.foreign_valid_crc << " flood=" << a.flood + b.flood
       << "} queue_full=" << o.queue_full_drops;
  if (sc.to_firmware.spoof.any() || sc.to_host.spoof.any()) {
    line << " spoofed{sets=" << a.spoofed_sets << " commands=" << a.spoofed_commands << " pairs=" << b.spoofed_pairs
         << " forged_auth=" << a.forged_authenticators + b.forged_authenticators << "} law_used_unsent=" << o.law_used_unsent
         << " host_decoded_unsent=" << o.host_decoded_unsent;
  }
  return line.str();
}

// Runs the scenario, checks what holds for every run, prints the summary line.
Outcome runChecked(const FaultScenario& sc) {
  FaultLoop loop(sc);
  const Outcome o = loop.run();
  const ControllerConfig c = nodeConfig(sc.bus_synchronous, sc.mode).controller;
  const std::string what = sc.name + (sc.authenticated ? " auth" : " plain") + (sc.bus_synchronous ? " sync" : " free") + " " +
                           compensationModeName(sc.mode);
  std::printf("%s\n", summary(sc, o).c_str());
  EXPECT_EQ(o.violations, 0u) << what << o.first_violations;
  if (!sc.tag_may_leave_view) {
    EXPECT_FALSE(o.tag_left_view) << what;
  }
  EXPECT_GT(o.node_steps, 4000u) << what;
  EXPECT_GE(o.pre_error_px, 0) << what;
  EXPECT_LT(o.pre_error_px, 1.0) << what << ": tracking the belt before the fault";
  for (const StopRecord& s : o.stops) {
    EXPECT_GE(s.zero_s, 0) << what << ": a stop that never reached zero";
    EXPECT_LE(s.steps_to_zero, stopBoundSteps(c)) << what << ": the ramp to zero took longer than stopTimeBound()";
    if (s.regular) {
      EXPECT_LE(s.zero_s - s.last_valid_s, stopBoundS(c) + 1e-9) << what << ": stop slower than the bound";
    }
  }
  EXPECT_EQ(o.fw_rejects.wrong_dlc, o.to_firmware.wrong_dlc) << what << ": exactly the frames given a wrong length";
  if (sc.authenticated) {
    // The counter rule does not judge the authenticated messages: a foreign frame with a valid CRC
    // and random fields passes it and fails the range checks instead (or is held and never verifies).
    EXPECT_LE(o.fw_rejects.out_of_range, o.to_firmware.foreign_valid_crc) << what;
    EXPECT_EQ(o.law_used_unsent + o.host_decoded_unsent, 0u) << what << ": foreign data used";
  } else {
    EXPECT_EQ(o.fw_rejects.out_of_range, 0u) << what;
  }
  return o;
}

FaultScenario both(const std::string& name, bool authenticated, bool sync, BusFaultConfig config,
                   std::vector<std::uint32_t> host_foreign = {}) {
  FaultScenario sc;
  sc.name = name;
  sc.authenticated = authenticated;
  sc.bus_synchronous = sync;
  sc.to_firmware = config;
  sc.to_host = config;
  if (!sc.to_firmware.foreign_ids.empty()) sc.to_host.foreign_ids = std::move(host_foreign);
  return sc;
}

constexpr bool kModes[] = {false, true};  // free-running, bus-synchronous
constexpr bool kLinks[] = {false, true};  // unauthenticated, authenticated

// The GMR's error after servoing restarts from a standstill at full belt speed, with the
// controller called directly (no bus, float features): its own equilibrium, which the bus runs
// are compared with. 0.5 s without features from t = 4 s, as TagLostForHalfASecond.
double gmrErrorAfterAStandstillWithoutBusPx() {
  static const double settled = [] {
    KinematicCameraSim plant(plantConfig());
    placeCamera(plant);
    Controller controller;
    ControllerConfig config = nodeConfig(false, CompensationMode::kGmr).controller;
    config.start_enabled = true;
    EXPECT_EQ(controller.init(defaultModel(), config), ModelCheck::kOk);
    std::uint8_t sequence = 0;
    double sum = 0;
    int n = 0;
    for (long k = 0; k < 5000; ++k) {
      Features8d s_px;
      const bool visible = plant.project(s_px);
      FeatureSet set{};
      ControllerInputs in;
      if (visible && (k < 2000 || k >= 2250)) {
        set.sequence = sequence++;
        for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = static_cast<float>(s_px(i));
        in.features = &set;
      }
      const ControllerOutputs out = controller.step(static_cast<std::uint64_t>(k) * kPeriodUs, in);
      if (k >= 4000) {
        sum += visible ? rmsErrorPx(s_px) : 1e9;
        ++n;
      }
      plant.advance(out.velocity.cast<double>(), kDt);
    }
    return sum / n;
  }();
  return settled;
}

// After a safe stop at full belt speed the camera has fallen behind by hundreds of px. The fault
// handling is right when servoing resumes and the error settles where the controller itself takes
// it: back to the error before the fault, or (GMR only) to the learned model's second equilibrium
// that the same standstill reaches without any bus.
void expectRecovers(const FaultScenario& sc, const Outcome& o, double resume_within_s, double settle_within_s) {
  const std::string what = sc.name + (sc.authenticated ? " auth" : " plain") + (sc.bus_synchronous ? " sync" : " free") + " " +
                           compensationModeName(sc.mode);
  if (o.left_servoing) {
    EXPECT_GE(o.resume_after_s, 0) << what << ": never servoing again";
    EXPECT_LE(o.resume_after_s, resume_within_s) << what;
  }
  if (o.converge_after_s >= 0) {
    EXPECT_LE(o.converge_after_s, settle_within_s) << what;
    return;
  }
  ASSERT_EQ(sc.mode, CompensationMode::kGmr) << what << ": the error never came back to pre-fault + 3 px";
  const double reference = gmrErrorAfterAStandstillWithoutBusPx();
  const bool restart = sc.event == Event::kFirmwareRestart || sc.event == Event::kHostRestart;
  const long valid_again_step = static_cast<long>(std::llround((restart ? sc.fault_start_s : sc.fault_end_s) * kRateHz));
  const double settle = settleTime(o.error_px, valid_again_step, reference, kConvergedMarginPx);
  std::printf("fault=%s link=%s mode=%s law=gmr settles_at_model_equilibrium: %.2f px (without bus %.2f px) after %.3f s\n",
              sc.name.c_str(), sc.authenticated ? "auth" : "plain", sc.bus_synchronous ? "sync" : "free", o.settled_px, reference,
              settle);
  EXPECT_GE(settle, 0) << what << ": settles neither at the pre-fault error nor at the model's own equilibrium ("
                       << reference << " px)";
  EXPECT_LE(settle, settle_within_s) << what;
}

// The fault left servoing alone: no stop, and the error within 0.5 px of the error before it.
void expectUndisturbed(const Outcome& o) {
  EXPECT_TRUE(o.stops.empty());
  EXPECT_LT(o.fault_max_px, o.pre_error_px + 0.5) << "tracking unaffected";
}

// Every ClosedLoopFaults test runs each scenario on both links: unauthenticated, and
// authenticated as the real host runs it (Session frames, signed groups, a new nonce per boot).
// Authenticated, the alive counter no longer judges the authenticated messages (their freshness
// does), so what the counter caught there shows as `unauthenticated` (an authenticator that fails
// or finds its data lost) or as a broken set; the tests say which where it differs.
std::string linkName(bool authenticated) { return authenticated ? "auth" : "plain"; }

TEST(ClosedLoopFaults, NoFaultsIsTheReference) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      FaultScenario sc;
      sc.name = "none";
      sc.authenticated = auth;
      sc.bus_synchronous = sync;
      const Outcome o = runChecked(sc);
      EXPECT_EQ(o.fw_rejects.total(), 0u);
      EXPECT_EQ(o.host_rejects.total(), 0u);
      EXPECT_TRUE(o.stops.empty());
      EXPECT_EQ(o.twists_decoded, o.node_steps);
      EXPECT_LT(o.settled_px, 1.0);
    }
  }
}

// Drops on every frame, both directions. At 1 % and 10 % tracking goes on unaffected; at 50 % a
// complete set is rare, the watchdog stops the camera, servoing resumes with the next set.
// Authenticated, a set (pair) is lost also when its authenticator is: the next set replaces it
// (`unauthenticated`); 3 lost in a row are no counter fault there, the freshness covers 65 535.
TEST(ClosedLoopFaults, DroppedFrames1Percent) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.drop_probability = 0.01;
      const Outcome o = runChecked(both("drop_1pct", auth, sync, c));
      expectUndisturbed(o);
      EXPECT_EQ(o.servoing_in_fault, 1.0);
      EXPECT_GT(o.fw_rejects.incomplete_set, 0u);
      if (auth) {
        EXPECT_GT(o.fw_rejects.unauthenticated, 0u);
      }
    }
  }
}

TEST(ClosedLoopFaults, DroppedFrames10Percent) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.drop_probability = 0.10;
      const Outcome o = runChecked(both("drop_10pct", auth, sync, c));
      expectUndisturbed(o);
      EXPECT_GT(o.fw_rejects.incomplete_set, 0u);
      if (auth) {
        EXPECT_GT(o.fw_rejects.unauthenticated, 0u) << "sets whose authenticator was lost";
        EXPECT_GT(o.host_rejects.unauthenticated, 0u) << "pairs whose authenticator was lost";
      } else {
        EXPECT_GT(o.fw_rejects.bad_counter, 0u) << "3 lost in a row on one ID happen at 10 %";
      }
    }
  }
}

TEST(ClosedLoopFaults, DroppedFrames50Percent) {
  for (bool auth : kLinks) {
    for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
      for (bool sync : kModes) {
        BusFaultConfig c;
        c.drop_probability = 0.50;
        FaultScenario sc = both("drop_50pct", auth, sync, c);
        sc.mode = mode;
        // Authenticated and bus-synchronous, a step needs both frames of its Sync (1 in 4 here) and
        // a twist all three of its frames (1 in 8): the camera stands still most of the window and
        // the tag may leave the image for a while (GMR: it does, and comes back).
        sc.tag_may_leave_view = auth && sync;
        const Outcome o = runChecked(sc);
        EXPECT_GT(o.fw_rejects.incomplete_set, 100u);
        EXPECT_GT(auth ? o.fw_rejects.unauthenticated : o.fw_rejects.bad_counter, 100u);
        EXPECT_FALSE(o.stops.empty()) << "sets are too rare for the watchdog";
        for (const StopRecord& s : o.stops) EXPECT_EQ(s.reason, StopReason::kStaleFeatures);
        // Authenticated and bus-synchronous, the first step after the fault that has a whole signed
        // set and a whole signed Sync may come a few steps later (0.056 s seen, Kalman).
        expectRecovers(sc, o, auth && sync ? 0.1 : 0.05, 3.0);
      }
    }
  }
}

// Every fault at once, with the scenario's 30 Hz camera (a set every 17 steps): the mix the two
// tests below run, over 3 seeds and over 30.
FaultScenario mixedFaultsWithA30HzCamera(bool auth, bool sync) {
  BusFaultConfig c;
  c.drop_probability = 0.05;
  c.corrupt_probability = 0.05;
  c.wrong_dlc_probability = 0.02;
  c.replay_probability = 0.05;
  c.replay_max_depth = 3;
  c.foreign_ids = firmwareIds();
  c.foreign_bad_crc_per_tick = 0.05;
  c.foreign_valid_crc_per_tick = 0.01;
  FaultScenario sc = both("mixed_30hz_camera", auth, sync, c, hostIds());
  sc.set_every_steps = 17;
  return sc;
}

// The HIL VM's stage-7 mix (ilvs-fault-proxy: 5 % of frames dropped, corrupted and replayed, a
// wrong length for 2 % here and 3 % there, a foreign node at the same rate per simulated second),
// here with the scenario's 30 Hz camera: a set every 17 steps. A set is lost when
// any of its frames is, about one in three; three lost in a row leave the features 100 ms old and
// the watchdog stops the robot, a few times in the 2 s window. Each stop is within the bound,
// servoing resumes with the next set and the error comes back.
TEST(ClosedLoopFaults, MixedFaultsWithA30HzCamera) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      std::size_t stops = 0, tags_lost = 0;
      for (std::uint32_t seed = 1; seed <= 3; ++seed) {
        FaultScenario sc = mixedFaultsWithA30HzCamera(auth, sync);
        sc.seed = seed;
        sc.tag_may_leave_view = auth;  // judged below
        const Outcome o = runChecked(sc);
        EXPECT_GT(o.fw_rejects.bad_crc, 0u);
        EXPECT_GT(auth ? o.fw_rejects.unauthenticated : o.fw_rejects.bad_counter, 0u);
        EXPECT_GT(o.host_rejects.bad_crc, 0u);
        for (const StopRecord& s : o.stops) EXPECT_EQ(s.reason, StopReason::kStaleFeatures);
        stops += o.stops.size();
        if (auth && o.tag_left_view) {
          // Authenticated a set has a fifth frame, and a corner replayed right after itself now
          // breaks its set (the counter used to drop it): more sets are lost. Seed 2,
          // bus-synchronous: no set verifies after 4.454 s (17 in a row), the node stops within the
          // bound (4.556 s), the belt carries the tag out of the image while the camera stands
          // (5.1 s), and nothing brings it back. Safe, not a recovery: the camera was at rest when
          // the tag left, and stays so.
          ++tags_lost;
          EXPECT_FALSE(o.stops.empty()) << "seed " << seed << ": the tag left without a stop";
          ASSERT_GE(o.tag_left_step, 0);
          for (int j = 0; j < kTwistDim; ++j) {
            EXPECT_EQ(o.applied[static_cast<std::size_t>(o.tag_left_step)][static_cast<std::size_t>(j)], 0.0) << "seed " << seed;
            EXPECT_EQ(o.applied.back()[static_cast<std::size_t>(j)], 0.0) << "seed " << seed;
          }
          continue;
        }
        EXPECT_FALSE(o.tag_left_view) << "seed " << seed;
        expectRecovers(sc, o, 0.05, 2.0);
        EXPECT_LT(o.settled_px, 1.0) << "seed " << seed;
      }
      // Measured over seeds 1..30 (DISABLED_MixedFaultsWithA30HzCameraOver30Seeds): plain 0 tags
      // lost, authenticated 0 free-running and 1 bus-synchronous (seed 2, here).
      EXPECT_LE(tags_lost, 1u) << linkName(auth) << (sync ? " sync" : " free");
      EXPECT_GT(stops, 0u) << linkName(auth) << (sync ? " sync" : " free")
                           << ": at 30 Hz these faults leave the features stale now and then";
    }
  }
}

// A sender's length bug: 5 % of the frames with another DLC. Each is rejected for its length
// alone, on both sides exactly the frames injected (runChecked checks the firmware's count).
TEST(ClosedLoopFaults, WrongDlc) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.wrong_dlc_probability = 0.05;
      const Outcome o = runChecked(both("wrong_dlc_5pct", auth, sync, c));
      EXPECT_GT(o.to_firmware.wrong_dlc, 100u);
      EXPECT_EQ(o.host_rejects.wrong_dlc, o.to_host.wrong_dlc);
      EXPECT_EQ(o.fw_rejects.bad_crc + o.host_rejects.bad_crc, 0u);
      expectUndisturbed(o);
    }
  }
}

TEST(ClosedLoopFaults, DelayedFrames) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.delay_us = 2 * kPeriodUs;  // each way: 4 ms more loop latency
      const Outcome o = runChecked(both("delay_4ms", auth, sync, c));
      expectUndisturbed(o);
      EXPECT_EQ(o.fw_rejects.total(), 0u) << "late but in order: nothing to reject";
    }
  }
}

// Reordered: unauthenticated, a frame overtaken by a newer one of its ID is behind (bad_counter).
// Authenticated the counter does not judge those: an overtaken corner breaks its set, an
// authenticator overtaken by the next group's fails its freshness (unauthenticated).
TEST(ClosedLoopFaults, ReorderedFrames) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.reorder_probability = 0.10;
      c.reorder_max_us = 3 * kPeriodUs;
      const Outcome o = runChecked(both("reorder_10pct", auth, sync, c));
      expectUndisturbed(o);
      if (auth) {
        EXPECT_GT(o.fw_rejects.unauthenticated, 0u);
        EXPECT_GT(o.host_rejects.unauthenticated, 0u);
      } else {
        EXPECT_GT(o.fw_rejects.bad_counter, 0u) << "a frame overtaken by a newer one of its ID is behind";
        EXPECT_GT(o.host_rejects.bad_counter, 0u);
      }
    }
  }
}

// Each corrupted frame is rejected for its CRC, exactly one bad_crc each, and never used: the
// per-step checks compare the law's features and the decoded twists with what was sent.
void expectCorruptionsRejected(const char* name, Corruption corruption) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.corrupt_probability = 0.05;
      c.corruption = corruption;
      const Outcome o = runChecked(both(name, auth, sync, c));
      EXPECT_GT(o.to_firmware.corrupted, 100u);
      EXPECT_EQ(o.fw_rejects.bad_crc, o.to_firmware.corrupted);
      EXPECT_EQ(o.host_rejects.bad_crc, o.to_host.corrupted);
      expectUndisturbed(o);
    }
  }
}

TEST(ClosedLoopFaults, CorruptedBytes) { expectCorruptionsRejected("corrupt_byte_5pct", Corruption::kByte); }
TEST(ClosedLoopFaults, CorruptedBits) { expectCorruptionsRejected("corrupt_bit_5pct", Corruption::kBit); }

// A frame sent again, 0..11 frames of its ID back: the alive counter sees it 0 or 4..14 behind and
// rejects it (bad_counter). The injector follows the receiver's counter state and counts the
// replays that would pass the counter (possible right after a resync); their content is kept out
// by the set sequence and the twist pairing, which the per-step checks verify. Authenticated, the
// counter judges only the Session, Status and RejectCounters frames; a replayed corner, twist half,
// Sync or authenticator passes it and is caught by the set rules or the freshness: each replay is
// counted, at least once, as unauthenticated, a broken set or pair, or bad_counter.
TEST(ClosedLoopFaults, ReplayedFrames) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.replay_probability = 0.05;
      c.replay_max_depth = 11;
      const Outcome o = runChecked(both("replay_5pct", auth, sync, c));
      EXPECT_GT(o.to_firmware.replayed, 100u);
      if (auth) {
        const RejectCounters& f = o.fw_rejects;
        const RejectCounters& h = o.host_rejects;
        EXPECT_GT(f.unauthenticated, 0u);
        EXPECT_GT(h.unauthenticated, 0u);
        EXPECT_GE(f.unauthenticated + f.incomplete_set + f.mixed_set + f.bad_counter, o.to_firmware.replayed);
        EXPECT_GE(h.unauthenticated + h.incomplete_set + h.bad_counter, o.to_host.replayed);
      } else {
        EXPECT_GE(o.fw_rejects.bad_counter, o.to_firmware.replayed - o.to_firmware.replays_counter_accepted);
        EXPECT_GE(o.host_rejects.bad_counter, o.to_host.replayed - o.to_host.replays_counter_accepted);
      }
      expectUndisturbed(o);
    }
  }
}

// Replays from up to 14 frames back: 12..14 back the 4-bit counter has wrapped to 1..3 ahead, so
// it accepts them (E2E Profile 1's window). Old corner frames then fail the set rules (stale or
// incomplete); old Syncs step at the last step's time; an old twist pair may be decoded by the host
// (the per-step checks find it is one the node sent, within the limits). Authenticated, no
// replayed group verifies: an old authenticator's freshness is behind.
TEST(ClosedLoopFaults, ReplayedFramesBeyondTheCounterWindow) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.replay_probability = 0.05;
      c.replay_max_depth = 14;
      const Outcome o = runChecked(both("replay_deep_5pct", auth, sync, c));
      if (auth) {
        EXPECT_GT(o.fw_rejects.unauthenticated, 0u);
        EXPECT_GT(o.host_rejects.unauthenticated, 0u);
      } else {
        EXPECT_GT(o.to_firmware.replays_counter_accepted, 0u) << "the window the counter cannot cover";
      }
      expectUndisturbed(o);
    }
  }
}

TEST(ClosedLoopFaults, ForeignNodeWrongCrc) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.foreign_ids = firmwareIds();
      c.foreign_bad_crc_per_tick = 2.0;
      const Outcome o = runChecked(both("foreign_bad_crc", auth, sync, c, hostIds()));
      EXPECT_EQ(o.fw_rejects.bad_crc, o.to_firmware.foreign_bad_crc);
      EXPECT_EQ(o.host_rejects.bad_crc, o.to_host.foreign_bad_crc);
      EXPECT_EQ(o.fw_rejects.bad_counter, 0u);
      expectUndisturbed(o);
    }
  }
}

// Valid CRC, counter stale or jumped: each is rejected as bad_counter; a jumped one resynchronises
// the receiver, which costs the next genuine frame of that ID (also bad_counter). Authenticated,
// the counter does not judge the corners, Syncs and HostCommands: such a frame passes it (and no
// longer costs the next genuine one); its random fields fail the range checks (out_of_range), or it
// breaks the set it lands in, or its data is held and never verifies (unauthenticated). Each is
// counted, none is used.
TEST(ClosedLoopFaults, ForeignNodeValidCrcStaleOrJumpedCounter) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.foreign_ids = firmwareIds();
      c.foreign_valid_crc_per_tick = 0.5;
      const Outcome o = runChecked(both("foreign_valid_crc", auth, sync, c, hostIds()));
      EXPECT_GT(o.to_firmware.foreign_valid_crc, 300u);
      if (auth) {
        const RejectCounters& f = o.fw_rejects;
        EXPECT_EQ(f.bad_counter, 0u) << "nothing the counter judges is sent by the foreign node";
        EXPECT_GT(f.out_of_range, 0u);
        EXPECT_GT(f.incomplete_set, 0u) << "an in-range foreign corner starts a set of its own that never completes";
        EXPECT_GE(f.out_of_range + f.unauthenticated + f.incomplete_set + f.mixed_set, o.to_firmware.foreign_valid_crc);
        const RejectCounters& h = o.host_rejects;
        EXPECT_GE(h.bad_counter + h.out_of_range + h.unauthenticated + h.incomplete_set, o.to_host.foreign_valid_crc);
      } else {
        EXPECT_GE(o.fw_rejects.bad_counter, o.to_firmware.foreign_valid_crc);
        EXPECT_GE(o.host_rejects.bad_counter, o.to_host.foreign_valid_crc);
      }
      expectUndisturbed(o);
    }
  }
}

// 50 frames per 2 ms step each way (3× what a 1 Mbit/s bus carries), half on our IDs with a
// wrong CRC: all rejected and counted, the genuine frames still fit the 64-frame queue.
TEST(ClosedLoopFaults, FloodedBus) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.foreign_ids = firmwareIds();
      c.flood_frames_per_tick = 50;
      const Outcome o = runChecked(both("flood_50_per_step", auth, sync, c, hostIds()));
      EXPECT_EQ(o.queue_full_drops, 0u);
      EXPECT_EQ(o.fw_rejects.bad_crc, o.to_firmware.flood / 2);
      EXPECT_EQ(o.host_rejects.bad_crc, o.to_host.flood / 2);
      expectUndisturbed(o);
    }
  }
}

// A flood that fills the firmware's receive queue before the host's frames arrive, for 0.5 s:
// nothing genuine gets in. Free-running, the watchdog stops the camera within the bound.
// Bus-synchronous, no Sync gets in either, so the node does not step at all: the robot's own
// link timeout (100 ms without twists) stops it, and the node ramps to zero at its next steps.
TEST(ClosedLoopFaults, FloodFillingTheReceiveQueue) {
  for (bool auth : kLinks) {
    for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
      for (bool sync : kModes) {
        FaultScenario sc;
        sc.name = "flood_queue_full_0.5s";
        sc.authenticated = auth;
        sc.bus_synchronous = sync;
        sc.mode = mode;
        sc.to_firmware.foreign_ids = firmwareIds();
        sc.to_firmware.flood_frames_per_tick = 100;
        sc.fault_end_s = 4.5;
        const Outcome o = runChecked(sc);
        EXPECT_GT(o.queue_full_drops, 0u);
        ASSERT_EQ(o.stops.size(), 1u);
        EXPECT_EQ(o.stops[0].reason, StopReason::kStaleFeatures);
        EXPECT_EQ(o.stops[0].regular, !sync);
        expectRecovers(sc, o, 0.05, 3.0);
      }
    }
  }
}

// The tag lost for 0.5 s (no feature frames for 250 steps): safe stop within the bound with
// kStaleFeatures (also seen by the host in a Status frame), then servoing and convergence again.
TEST(ClosedLoopFaults, TagLostForHalfASecond) {
  for (bool auth : kLinks) {
    for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
      for (bool sync : kModes) {
        FaultScenario sc;
        sc.name = "tag_lost_0.5s";
        sc.authenticated = auth;
        sc.bus_synchronous = sync;
        sc.mode = mode;
        sc.event = Event::kTagLost;
        sc.fault_end_s = sc.fault_start_s + 0.5;
        const Outcome o = runChecked(sc);
        ASSERT_EQ(o.stops.size(), 1u);
        EXPECT_TRUE(o.stops[0].regular);
        EXPECT_EQ(o.stops[0].reason, StopReason::kStaleFeatures);
        EXPECT_TRUE(o.host_status_reasons.count(StopReason::kStaleFeatures));
        expectRecovers(sc, o, 0.01, 3.0);
      }
    }
  }
}

// The firmware re-initialised mid-run: counters restart (checked at the restart), its first
// command is zero (a step the output stage cannot bridge: restart_dv), the host sees it disabled
// in a Status frame and enables it again. The restarted node's first Status may fail the host's
// counter check, so the enable may wait for the second one: resume within 2 status periods.
// Authenticated, the restarted firmware has a new boot seed: it announces its new boot nonce, the
// host, which accepted twists under its own nonce, redraws it and announces it at once (the nonce
// redraw rule), and what the host signed for the old firmware fails (unauthenticated, a few).
FaultScenario firmwareRestart(bool auth, bool sync, CompensationMode mode) {
  FaultScenario sc;
  sc.name = "firmware_restart";
  sc.authenticated = auth;
  sc.bus_synchronous = sync;
  sc.mode = mode;
  sc.event = Event::kFirmwareRestart;
  sc.fault_end_s = sc.fault_start_s;
  return sc;
}

// The same, and the restarted firmware's frames of its first step never reach the host: among
// them its only Session frame of that step (the host's Session frame of 4.0 s came first, so the
// node knows the host's nonce at once and has no reason to send another before its next Status).
FaultScenario firmwareRestartSessionLost(bool sync, CompensationMode mode) {
  FaultScenario sc = firmwareRestart(true, sync, mode);
  sc.name = "firmware_restart_session_lost";
  sc.fault_end_s = sc.fault_start_s + kDt;
  sc.to_host.drop_probability = 1.0;
  sc.to_host.ids = {can::kIdFirmwareSession};
  return sc;
}

// `handshake_steps`: authenticated, the steps whose groups (a set, bus-synchronous also a Sync)
// the host signs for the old firmware's nonce before it has the new one.
void expectFirmwareRestartRecovers(const FaultScenario& sc, double resume_within_s, std::uint32_t handshake_steps) {
  const Outcome o = runChecked(sc);
  EXPECT_TRUE(o.host_status_reasons.count(StopReason::kNotEnabled));
  EXPECT_TRUE(o.left_servoing);
  EXPECT_GT(o.restart_dv, 0.0);
  if (sc.authenticated) {
    EXPECT_GT(o.fw_rejects.unauthenticated, 0u) << "groups signed for the old firmware's nonce";
    EXPECT_LE(o.fw_rejects.unauthenticated, handshake_steps * (sc.bus_synchronous ? 2u : 1u) + 3u);
  }
  expectRecovers(sc, o, resume_within_s, 3.0);
}

TEST(ClosedLoopFaults, FirmwareRestart) {
  for (bool auth : kLinks) {
    for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
      for (bool sync : kModes) expectFirmwareRestartRecovers(firmwareRestart(auth, sync, mode), 2 * 0.1 + 0.01, 1);
    }
  }
  // Free-running, the lost Session frame costs one status period: the next Status carries the
  // nonce. Until then the host also drops the new firmware's twists (their freshness starts at 1
  // again, under the host's unchanged nonce), and the robot stops on its link timeout for 0.1 s.
  for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
    expectFirmwareRestartRecovers(firmwareRestartSessionLost(false, mode), 3 * 0.1 + 0.01, 50);
  }
}

// Bus-synchronous and authenticated, the same lost Session frame: the node answers every host
// Session frame with its own (CanNode::endsSyncBatch), so the host's next one, 100 ms later, gets
// the nonce through. (Before that rule the node announced once, and a bus-synchronous node that
// cannot step sends nothing else: servoing never came back.)
TEST(ClosedLoopFaults, FirmwareRestartBusSynchronousWithItsSessionFrameLost) {
  for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
    expectFirmwareRestartRecovers(firmwareRestartSessionLost(true, mode), 3 * 0.1 + 0.01, 50);
  }
}

// A fresh host mid-run: alive counters and set sequence from 0. The firmware rejects the first
// frame of each ID that jumped. At 4.0 s the node's last set was sequence 207, and 0 is newer:
// nothing else happens. At 4.354 s it was 128, the worst case: the new sets 0..128 are not newer
// (stale_set) until the node's features are stale (the 100 ms feature timeout, 50 sets): the
// watchdog stops the camera, the node takes the new stream as a new one (restartFeatureStream)
// and servoing resumes with the next set, instead of after all 129.
// Authenticated, every frame the new host sends is a group or a Session frame, whose counters are
// not judged: no bad_counter. Its new boot nonce makes the firmware redraw its own (it had
// accepted groups under it) and announce it at once; the new host signs nothing before it has it
// (free-running in the same step, bus-synchronous one step later: one period without a twist).
TEST(ClosedLoopFaults, HostRestart) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      FaultScenario sc;
      sc.name = "host_restart";
      sc.authenticated = auth;
      sc.bus_synchronous = sync;
      sc.event = Event::kHostRestart;
      sc.fault_end_s = sc.fault_start_s;
      const Outcome o = runChecked(sc);
      if (auth) {
        EXPECT_EQ(o.fw_rejects.total(), 0u) << "nothing of the new host's is rejected";
        EXPECT_LE(o.max_twist_gap_s, 2 * kDt + 1e-9);
      } else {
        EXPECT_GT(o.fw_rejects.bad_counter, 0u);
      }
      EXPECT_EQ(o.fw_rejects.stale_set, 0u);
      expectUndisturbed(o);
    }
  }
}

TEST(ClosedLoopFaults, HostRestartWithItsSequenceFarBehind) {
  for (bool auth : kLinks) {
    for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
      for (bool sync : kModes) {
        FaultScenario sc;
        sc.name = "host_restart_seq_behind";
        sc.authenticated = auth;
        sc.bus_synchronous = sync;
        sc.mode = mode;
        sc.event = Event::kHostRestart;
        sc.fault_start_s = 2177 * kDt;  // the last set before it has sequence 2176 mod 256 = 128
        sc.fault_end_s = sc.fault_start_s;
        const Outcome o = runChecked(sc);
        // Sets 0..49 are older than the last one; set 50 arrives once the features are stale.
        EXPECT_GE(o.fw_rejects.stale_set, 45u);
        EXPECT_LE(o.fw_rejects.stale_set, 51u) << "the new stream is followed once the features are stale";
        ASSERT_EQ(o.stops.size(), 1u);
        EXPECT_EQ(o.stops[0].reason, StopReason::kStaleFeatures);
        expectRecovers(sc, o, 0.1 + 2 * kDt + 0.01, 3.0);
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Spoofing, in the closed loop: the attack of docs/protocol.md's threat model. A node that knows
// the protocol but not the key (SpoofConfig in the injector: the public encoders and protect(),
// CRCs valid, counters one ahead of the last on the bus) sends, from 4 s to 6 s, just before each
// genuine feature set its own: the last set it saw, every corner moved by (+200, -100) px, and a
// forged FeatureAuth (random freshness and MAC). "Everything" adds a Stop HostCommand every 0.5 s
// (+ forged HostCommandAuth) and, toward the host, before each genuine twist pair its own, the
// last twist it saw with vx + 0.05 m/s (+ forged TwistAuth). Each attacked run is compared with the
// clean run of the same link, mode and seed, step by step.

constexpr float kSpoofShiftUPx = 200.0f;
constexpr float kSpoofShiftVPx = -100.0f;
constexpr float kSpoofTwistOffsetMps = 0.05f;
constexpr std::uint32_t kSpoofCommandEveryTicks = 250;  // a Stop every 0.5 s

FaultScenario spoofScenario(bool auth, bool sync, bool everything) {
  FaultScenario sc;
  sc.name = everything ? "spoof_everything" : "spoof_feature_sets";
  sc.authenticated = auth;
  sc.bus_synchronous = sync;
  SpoofConfig& fw = sc.to_firmware.spoof;
  fw.feature_shift_u_px = kSpoofShiftUPx;
  fw.feature_shift_v_px = kSpoofShiftVPx;
  fw.forged_authenticators = true;
  if (everything) {
    fw.command_every_ticks = kSpoofCommandEveryTicks;
    sc.to_host.spoof.twist_offset_vx_mps = kSpoofTwistOffsetMps;
    sc.to_host.spoof.forged_authenticators = true;
  }
  return sc;
}

FaultScenario cleanOf(FaultScenario sc) {
  sc.name = "spoof_clean_reference";
  sc.to_firmware.spoof = SpoofConfig{};
  sc.to_host.spoof = SpoofConfig{};
  return sc;
}

// The largest |a − b| over the steps and the 6 components, split linear [m/s] / angular [rad/s].
struct TwistDifference {
  double linear = 0, angular = 0;
  long steps_differing = 0;
  long first_step = -1;
};
template <typename T>
TwistDifference difference(const std::vector<std::array<T, kTwistDim>>& a, const std::vector<std::array<T, kTwistDim>>& b) {
  TwistDifference d;
  EXPECT_EQ(a.size(), b.size());
  for (std::size_t k = 0; k < std::min(a.size(), b.size()); ++k) {
    bool differs = false;
    for (std::size_t j = 0; j < kTwistDim; ++j) {
      const double delta = std::fabs(static_cast<double>(a[k][j]) - static_cast<double>(b[k][j]));
      (j < 3 ? d.linear : d.angular) = std::max(j < 3 ? d.linear : d.angular, delta);
      differs = differs || a[k][j] != b[k][j];  // bit for bit (no NaN here: runChecked checks finiteness)
    }
    if (differs && d.first_step < 0) d.first_step = static_cast<long>(k);
    d.steps_differing += differs;
  }
  return d;
}

// Every reject counter but `unauthenticated` equal.
void expectSameRejectsButUnauthenticated(const RejectCounters& a, const RejectCounters& b, const std::string& what) {
  EXPECT_EQ(a.wrong_dlc, b.wrong_dlc) << what;
  EXPECT_EQ(a.bad_crc, b.bad_crc) << what;
  EXPECT_EQ(a.bad_counter, b.bad_counter) << what;
  EXPECT_EQ(a.incomplete_set, b.incomplete_set) << what;
  EXPECT_EQ(a.mixed_set, b.mixed_set) << what;
  EXPECT_EQ(a.stale_set, b.stale_set) << what;
  EXPECT_EQ(a.out_of_range, b.out_of_range) << what;
}

void runSpoofing(bool everything) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      const FaultScenario attacked_sc = spoofScenario(auth, sync, everything);
      const std::string what = attacked_sc.name + " " + linkName(auth) + (sync ? " sync" : " free");
      const Outcome clean = runChecked(cleanOf(attacked_sc));
      const Outcome o = runChecked(attacked_sc);
      const TwistDifference applied = difference(o.applied, clean.applied);
      const TwistDifference commanded = difference(o.commanded, clean.commanded);
      std::printf("%s: applied twist vs clean: max |dv| %.4f m/s, |dw| %.4f rad/s, %ld steps differ (first at %.3f s); "
                  "commanded: max |dv| %.4f m/s, %ld steps differ; fw unauth %u (clean %u), host unauth %u (clean %u)\n",
                  what.c_str(), applied.linear, applied.angular, applied.steps_differing,
                  applied.first_step >= 0 ? applied.first_step * kDt : -1.0, commanded.linear, commanded.steps_differing,
                  o.fw_rejects.unauthenticated, clean.fw_rejects.unauthenticated, o.host_rejects.unauthenticated,
                  clean.host_rejects.unauthenticated);
      const BusFaultStats& a = o.to_firmware;
      const BusFaultStats& b = o.to_host;
      const auto window_sets = static_cast<std::uint64_t>((attacked_sc.fault_end_s - attacked_sc.fault_start_s) * kRateHz);
      EXPECT_EQ(a.spoofed_sets, window_sets) << what << ": one before each genuine set of the window";
      EXPECT_EQ(a.spoofed_commands, everything ? 4u : 0u) << what;
      if (everything) {
        EXPECT_GE(b.spoofed_pairs, window_sets - 2) << what;
      }
      EXPECT_EQ(a.forged_authenticators + b.forged_authenticators, a.spoofed_sets + a.spoofed_commands + b.spoofed_pairs);
      if (!auth) {
        // It works: the node servoes on the spoofer's sets, every genuine corner frame is rejected
        // as a repeat of the spoofed one, the camera moves.
        // Each spoofed Stop also costs the host's next command (the SetMode of its re-enable): it
        // carries the counter the spoofed one took.
        EXPECT_EQ(o.fw_rejects.bad_counter, clean.fw_rejects.bad_counter + 4 * a.spoofed_sets + a.spoofed_commands) << what;
        if (everything) {
          EXPECT_GT(o.law_used_unsent, window_sets / 2) << what << ": the steps servoing in the window, on spoofed sets";
        } else {
          EXPECT_EQ(o.law_used_unsent, window_sets) << what << ": every step of the window on a spoofed set";
        }
        EXPECT_GT(applied.linear, 0.01) << what << ": the attack changes the commanded twist";
        EXPECT_GT(commanded.linear, 0.01) << what;
        if (everything) {
          EXPECT_GE(o.host_decoded_unsent, b.spoofed_pairs - 2) << what << ": the host took the spoofer's twists";
          EXPECT_TRUE(o.host_status_reasons.count(StopReason::kHostStop)) << what << ": a spoofed Stop was obeyed";
        }
        continue;
      }
      // Authenticated: nothing changes. Every twist the host applied, at every step, and every
      // command of the node are those of the clean run, bit for bit; each spoofed group is held,
      // never used, and counted once (its forged authenticator fails); no other counter moves.
      EXPECT_EQ(applied.steps_differing, 0) << what << ": first at step " << applied.first_step;
      EXPECT_EQ(commanded.steps_differing, 0) << what;
      EXPECT_EQ(o.law_used_unsent + o.host_decoded_unsent, 0u) << what;
      EXPECT_EQ(o.fw_rejects.unauthenticated, clean.fw_rejects.unauthenticated + a.spoofed_sets + a.spoofed_commands) << what;
      EXPECT_EQ(o.host_rejects.unauthenticated, clean.host_rejects.unauthenticated + b.spoofed_pairs) << what;
      expectSameRejectsButUnauthenticated(o.fw_rejects, clean.fw_rejects, what + " fw");
      expectSameRejectsButUnauthenticated(o.host_rejects, clean.host_rejects, what + " host");
      EXPECT_EQ(o.stops.size(), clean.stops.size()) << what;
      EXPECT_EQ(o.error_px, clean.error_px) << what << ": the camera's path";
    }
  }
}

TEST(ClosedLoopFaults, SpoofedFeatureSetsMoveThePlainLinkAndNothingOnTheAuthenticatedOne) { runSpoofing(false); }
TEST(ClosedLoopFaults, SpoofedSetsCommandsAndTwistsMoveThePlainLinkAndNothingOnTheAuthenticatedOne) { runSpoofing(true); }

// The 30 Hz mix over 30 seeds per link and mode (docs/faults.md's figures; 4 × 30 runs, a few
// seconds): tags lost for good, stops, runs not settled within 1 px. Run with
// --gtest_also_run_disabled_tests --gtest_filter='*Over30Seeds'.
TEST(ClosedLoopFaults, DISABLED_MixedFaultsWithA30HzCameraOver30Seeds) {
  for (bool auth : kLinks) {
    for (bool sync : kModes) {
      int tags_lost = 0, not_settled = 0;
      std::size_t stops = 0;
      for (std::uint32_t seed = 1; seed <= 30; ++seed) {
        FaultScenario sc = mixedFaultsWithA30HzCamera(auth, sync);
        sc.seed = seed;
        FaultLoop loop(sc);
        const Outcome o = loop.run();
        EXPECT_EQ(o.violations, 0u) << o.first_violations;
        tags_lost += o.settled_px < 0;
        not_settled += !(o.settled_px >= 0 && o.settled_px < 1.0);
        stops += o.stops.size();
      }
      std::printf("mixed_30hz_camera over 30 seeds: link=%s mode=%s tags_lost=%d not_settled=%d stops=%zu\n",
                  linkName(auth).c_str(), sync ? "sync" : "free", tags_lost, not_settled, stops);
    }
  }
}

}  // namespace
}  // namespace ilvs::sim
