// CAN faults in the closed loop, in-process: the kinematic camera above the belt (0 → 0.1 m/s in
// 1 s), a host sending a feature set every 2 ms control step, the bus with a fault injector in
// each direction (hostsim/link/bus_faults.hpp), the firmware core (CanNode, default model, GMR;
// the stop faults also with the Kalman mode) free-running or bus-synchronous, and its twist
// frames driving the camera. Faults from 4 s to 6 s unless a test says otherwise.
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
  RejectCounters fw_rejects{};   // summed over firmware lifetimes
  RejectCounters host_rejects{};
  BusFaultStats to_firmware{}, to_host{};
  std::uint64_t queue_full_drops = 0;  // frames the loopback bus refused (full receive queue)
  std::uint64_t node_steps = 0;
  std::uint64_t twists_decoded = 0;
  std::uint64_t violations = 0;
  std::string first_violations;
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

CanNodeConfig nodeConfig(bool bus_synchronous, CompensationMode mode) {
  CanNodeConfig config;
  config.controller.rate_hz = static_cast<Scalar>(kRateHz);
  config.controller.mode = mode;
  config.bus_synchronous = bus_synchronous;
  return config;
}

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
      : sc_(sc), config_(nodeConfig(sc.bus_synchronous, sc.mode)), limits_(config_.controller.limits),
        geometry_(*defaultModel().geometry), plant_(plantConfig()), to_firmware_(sc.seed * 2 + 1),
        to_host_(sc.seed * 2 + 2), host_bus_(bus_.host(), &to_firmware_, &to_host_) {}

  Outcome run();

 private:
  struct Host {  // the host side; a restart replaces it: counters, sequence and receiver from scratch
    can::E2eSender tx;
    can::HostRx rx;
    std::uint8_t sequence = 0;
    double last_enable_s = -1;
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
  void sendEnable(double t_s) {
    host_bus_.send(can::encodeHostCommand({HostRequest::kSetMode, sc_.mode}, host_.tx));
    host_bus_.send(can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host_.tx));
    host_.last_enable_s = t_s;
  }
  void sendFeatures(const Features8d& s_px, std::uint64_t now_us);
  void stepNode(std::uint64_t now_us, const can::CanFrame* rx, std::size_t count);
  void checkNodeStep();
  void receiveOnHost(double t_s);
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
  for (const can::CanFrame& frame : can::encodeFeatureSet(set, host_.tx)) host_bus_.send(frame);
}

void FaultLoop::checkNodeStep() {
  const ControllerOutputs& o = node_.outputs();
  const std::uint64_t now_us = node_.lastStepTimeUs();
  const double t = static_cast<double>(now_us) * 1e-6;
  const Twist& v = o.velocity;
  std::ostringstream where;
  where << sc_.name << (sc_.bus_synchronous ? " sync" : " free") << " t=" << t << "s: ";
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
    if (sent_errors_.count(key) == 0) violation(where.str() + "the law used features the host never sent");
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
  if (node_.steps() == steps_before) return;  // bus-synchronous, no valid Sync in these frames
  ++node_steps_;
  checkNodeStep();
  for (std::size_t i = 0; i < sent; ++i) {
    if (tx[i].id == can::kIdTwistLinear) {
      SentPair& pair = pairs_[tx[i].data[1] >> 4];
      pair.valid = true;
      pair.step = node_steps_;
      pair.lifetime = lifetime_;
      for (int j = 0; j < kTwistDim; ++j) pair.twist[j] = can::twistFromRaw(can::quantizeTwist(node_.outputs().velocity(j)));
    }
    bus_.firmware().send(tx[i]);
  }
}

void FaultLoop::receiveOnHost(double t_s) {
  can::CanFrame frame;
  while (host_bus_.receive(frame)) {
    can::HostRxEvent event;
    if (host_.rx.accept(frame, event) != can::FrameCheck::kOk) continue;
    if (event.has_status) {
      out_.host_status_reasons.insert(event.status.reason);
      // A restarted firmware, or an enable lost on the way: ask again (at most every 50 ms).
      if (!event.status.enabled && t_s - host_.last_enable_s >= 0.05) sendEnable(t_s);
    }
    if (!event.has_twist) continue;
    ++out_.twists_decoded;
    std::ostringstream where;
    where << sc_.name << (sc_.bus_synchronous ? " sync" : " free") << " host t=" << t_s << "s: ";
    const SentPair& pair = pairs_[event.twist_pair_sequence];
    bool same = pair.valid;
    for (int j = 0; j < kTwistDim && same; ++j) same = event.twist[j] == pair.twist[j];
    if (!same) {
      violation(where.str() + "the host decoded a twist the node did not send");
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
    twist_this_step_ = true;
    last_twist_s_ = t_s;
  }
}

Outcome FaultLoop::run() {
  placeCamera(plant_);
  EXPECT_EQ(node_.init(defaultModel(), config_), ModelCheck::kOk);
  const auto steps = static_cast<long>(std::llround(sc_.duration_s * kRateHz));
  const auto start_step = static_cast<long>(std::llround(sc_.fault_start_s * kRateHz));
  const auto end_step = static_cast<long>(std::llround(sc_.fault_end_s * kRateHz));
  const bool restart = sc_.event == Event::kFirmwareRestart || sc_.event == Event::kHostRestart;
  const long valid_again_step = restart ? start_step : end_step;  // when valid input is back
  out_.error_px.assign(static_cast<std::size_t>(steps), -1);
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

    // Host: the camera's set of this step, then (bus-synchronous) the step's Sync.
    if (sc_.event == Event::kHostRestart && k == start_step) host_ = Host{};
    if (k == 0 || (sc_.event == Event::kHostRestart && k == start_step)) sendEnable(t);
    Features8d s_px;
    const bool visible = plant_.project(s_px);
    if (visible) {
      out_.error_px[static_cast<std::size_t>(k)] = rmsErrorPx(s_px);
    } else {
      out_.tag_left_view = true;
    }
    const bool tag_lost = sc_.event == Event::kTagLost && k >= start_step && k < end_step;
    const bool camera_frame = k % sc_.set_every_steps == 0;
    if (visible && !tag_lost && camera_frame) sendFeatures(s_px, now_us);
    if (sc_.bus_synchronous) host_bus_.send(can::encodeSync(static_cast<std::uint32_t>(now_us), host_.tx));

    // Firmware: everything that arrived; bus-synchronous, one frame at a time (a step per Sync).
    if (sc_.event == Event::kFirmwareRestart && k == start_step) {
      earlier_lifetimes = earlier_lifetimes + node_.rejects();
      EXPECT_EQ(node_.init(defaultModel(), config_), ModelCheck::kOk);
      EXPECT_EQ(node_.rejects().total(), 0u) << "counters restart";
      EXPECT_EQ(node_.steps(), 0u);
      ++lifetime_;
      for (SentPair& pair : pairs_) pair.valid = false;
    }
    can::CanFrame rx[port::LoopbackBus::kQueueFrames];
    std::size_t count = 0;
    while (count < port::LoopbackBus::kQueueFrames && bus_.firmware().receive(rx[count])) ++count;
    if (sc_.bus_synchronous) {
      for (std::size_t i = 0; i < count; ++i) stepNode(0, &rx[i], 1);
    } else {
      stepNode(now_us, rx, count);
    }
    state[static_cast<std::size_t>(k)] = node_.outputs().status.state;

    // Host: the newest decoded twist drives the camera; none for 100 ms and the robot stops.
    twist_this_step_ = false;
    receiveOnHost(t);
    if (!twist_this_step_ && t - last_twist_s_ > 0.1) robot_twist_.setZero();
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
  line << "fault=" << sc.name << " mode=" << (sc.bus_synchronous ? "sync" : "free") << " law=" << compensationModeName(sc.mode)
       << " max_v=" << fmt(o.max_v, 4) << " max_dv_ratio=" << fmt(o.max_dv_ratio, 3);
  if (o.restart_dv > 0) line << " restart_dv=" << fmt(o.restart_dv, 4);
  line << " stops=" << o.stops.size() << " reason=" << (reasons.empty() ? "-" : reasons)
       << " stop_after_s=" << fmt(stop_after, 3) << " stop_steps=" << stop_steps << " bound_s=" << fmt(stopBoundS(c), 4)
       << " resume_after_s=" << (o.left_servoing ? fmt(o.resume_after_s, 3) : "-")
       << " converge_after_s=" << fmt(o.converge_after_s, 3) << " pre_px=" << fmt(o.pre_error_px, 2)
       << " fault_mean_px=" << fmt(o.fault_mean_px, 2) << " fault_max_px=" << fmt(o.fault_max_px, 1)
       << " servoing_in_fault=" << fmt(o.servoing_in_fault, 2) << " settled_px=" << fmt(o.settled_px, 2)
       << " fw_rejects{dlc=" << f.wrong_dlc << " crc=" << f.bad_crc << " counter=" << f.bad_counter << " incomplete=" << f.incomplete_set
       << " mixed=" << f.mixed_set << " stale=" << f.stale_set << "}"
       << " host_rejects{dlc=" << h.wrong_dlc << " crc=" << h.bad_crc << " counter=" << h.bad_counter << " incomplete=" << h.incomplete_set << "}"
       << " injected{dropped=" << a.dropped + b.dropped << " corrupted=" << a.corrupted + b.corrupted
       << " wrong_dlc=" << a.wrong_dlc + b.wrong_dlc
       << " reordered=" << a.reordered + b.reordered << " replayed=" << a.replayed + b.replayed
       << " replays_counter_ok=" << a.replays_counter_accepted + b.replays_counter_accepted
       << " foreign_bad_crc=" << a.foreign_bad_crc + b.foreign_bad_crc
       << " foreign_valid_crc=" << a.foreign_valid_crc + b.foreign_valid_crc << " flood=" << a.flood + b.flood
       << "} queue_full=" << o.queue_full_drops;
  return line.str();
}

// Runs the scenario, checks what holds for every run, prints the summary line.
Outcome runChecked(const FaultScenario& sc) {
  FaultLoop loop(sc);
  const Outcome o = loop.run();
  const ControllerConfig c = nodeConfig(sc.bus_synchronous, sc.mode).controller;
  const std::string what = sc.name + (sc.bus_synchronous ? " sync" : " free") + " " + compensationModeName(sc.mode);
  std::printf("%s\n", summary(sc, o).c_str());
  EXPECT_EQ(o.violations, 0u) << what << o.first_violations;
  EXPECT_FALSE(o.tag_left_view) << what;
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
  EXPECT_EQ(o.fw_rejects.out_of_range, 0u) << what;
  return o;
}

FaultScenario both(const std::string& name, bool sync, BusFaultConfig config, std::vector<std::uint32_t> host_foreign = {}) {
  FaultScenario sc;
  sc.name = name;
  sc.bus_synchronous = sync;
  sc.to_firmware = config;
  sc.to_host = config;
  if (!sc.to_firmware.foreign_ids.empty()) sc.to_host.foreign_ids = std::move(host_foreign);
  return sc;
}

constexpr bool kModes[] = {false, true};  // free-running, bus-synchronous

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
  const std::string what = sc.name + (sc.bus_synchronous ? " sync" : " free") + " " + compensationModeName(sc.mode);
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
  std::printf("fault=%s mode=%s law=gmr settles_at_model_equilibrium: %.2f px (without bus %.2f px) after %.3f s\n",
              sc.name.c_str(), sc.bus_synchronous ? "sync" : "free", o.settled_px, reference, settle);
  EXPECT_GE(settle, 0) << what << ": settles neither at the pre-fault error nor at the model's own equilibrium ("
                       << reference << " px)";
  EXPECT_LE(settle, settle_within_s) << what;
}

// The fault left servoing alone: no stop, and the error within 0.5 px of the error before it.
void expectUndisturbed(const Outcome& o) {
  EXPECT_TRUE(o.stops.empty());
  EXPECT_LT(o.fault_max_px, o.pre_error_px + 0.5) << "tracking unaffected";
}

TEST(ClosedLoopFaults, NoFaultsIsTheReference) {
  for (bool sync : kModes) {
    FaultScenario sc;
    sc.name = "none";
    sc.bus_synchronous = sync;
    const Outcome o = runChecked(sc);
    EXPECT_EQ(o.fw_rejects.total(), 0u);
    EXPECT_EQ(o.host_rejects.total(), 0u);
    EXPECT_TRUE(o.stops.empty());
    EXPECT_EQ(o.twists_decoded, o.node_steps);
    EXPECT_LT(o.settled_px, 1.0);
  }
}

// Drops on every frame, both directions. At 1 % and 10 % tracking goes on unaffected; at 50 % a
// complete set is rare, the watchdog stops the camera, servoing resumes with the next set.
TEST(ClosedLoopFaults, DroppedFrames1Percent) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.drop_probability = 0.01;
    const Outcome o = runChecked(both("drop_1pct", sync, c));
    expectUndisturbed(o);
    EXPECT_EQ(o.servoing_in_fault, 1.0);
    EXPECT_GT(o.fw_rejects.incomplete_set, 0u);
  }
}

TEST(ClosedLoopFaults, DroppedFrames10Percent) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.drop_probability = 0.10;
    const Outcome o = runChecked(both("drop_10pct", sync, c));
    expectUndisturbed(o);
    EXPECT_GT(o.fw_rejects.incomplete_set, 0u);
    EXPECT_GT(o.fw_rejects.bad_counter, 0u) << "3 lost in a row on one ID happen at 10 %";
  }
}

TEST(ClosedLoopFaults, DroppedFrames50Percent) {
  for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
    for (bool sync : kModes) {
      BusFaultConfig c;
      c.drop_probability = 0.50;
      FaultScenario sc = both("drop_50pct", sync, c);
      sc.mode = mode;
      const Outcome o = runChecked(sc);
      EXPECT_GT(o.fw_rejects.incomplete_set, 100u);
      EXPECT_GT(o.fw_rejects.bad_counter, 100u);
      EXPECT_FALSE(o.stops.empty()) << "sets are too rare for the watchdog";
      for (const StopRecord& s : o.stops) EXPECT_EQ(s.reason, StopReason::kStaleFeatures);
      expectRecovers(sc, o, 0.05, 3.0);
    }
  }
}

// The HIL VM's stage-7 mix (ilvs-fault-proxy: 5 % of frames dropped, corrupted and replayed, a
// wrong length for 2 % here and 3 % there, a foreign node at the same rate per simulated second),
// here with the scenario's 30 Hz camera: a set every 17 steps. A set is lost when
// any of its frames is, about one in three; three lost in a row leave the features 100 ms old and
// the watchdog stops the robot, a few times in the 2 s window. Each stop is within the bound,
// servoing resumes with the next set and the error comes back.
TEST(ClosedLoopFaults, MixedFaultsWithA30HzCamera) {
  for (bool sync : kModes) {
    std::size_t stops = 0;
    for (std::uint32_t seed = 1; seed <= 3; ++seed) {
      BusFaultConfig c;
      c.drop_probability = 0.05;
      c.corrupt_probability = 0.05;
      c.wrong_dlc_probability = 0.02;
      c.replay_probability = 0.05;
      c.replay_max_depth = 3;
      c.foreign_ids = firmwareIds();
      c.foreign_bad_crc_per_tick = 0.05;
      c.foreign_valid_crc_per_tick = 0.01;
      FaultScenario sc = both("mixed_30hz_camera", sync, c, hostIds());
      sc.set_every_steps = 17;
      sc.seed = seed;
      const Outcome o = runChecked(sc);
      EXPECT_GT(o.fw_rejects.bad_crc, 0u);
      EXPECT_GT(o.fw_rejects.bad_counter, 0u);
      EXPECT_GT(o.host_rejects.bad_crc, 0u);
      for (const StopRecord& s : o.stops) EXPECT_EQ(s.reason, StopReason::kStaleFeatures);
      stops += o.stops.size();
      expectRecovers(sc, o, 0.05, 2.0);
      EXPECT_LT(o.settled_px, 1.0) << "seed " << seed;
    }
    EXPECT_GT(stops, 0u) << (sync ? "sync" : "free") << ": at 30 Hz these faults leave the features stale now and then";
  }
}

// A sender's length bug: 5 % of the frames with another DLC. Each is rejected for its length
// alone, on both sides exactly the frames injected (runChecked checks the firmware's count).
TEST(ClosedLoopFaults, WrongDlc) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.wrong_dlc_probability = 0.05;
    const Outcome o = runChecked(both("wrong_dlc_5pct", sync, c));
    EXPECT_GT(o.to_firmware.wrong_dlc, 100u);
    EXPECT_EQ(o.host_rejects.wrong_dlc, o.to_host.wrong_dlc);
    EXPECT_EQ(o.fw_rejects.bad_crc + o.host_rejects.bad_crc, 0u);
    expectUndisturbed(o);
  }
}

TEST(ClosedLoopFaults, DelayedFrames) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.delay_us = 2 * kPeriodUs;  // each way: 4 ms more loop latency
    const Outcome o = runChecked(both("delay_4ms", sync, c));
    expectUndisturbed(o);
    EXPECT_EQ(o.fw_rejects.total(), 0u) << "late but in order: nothing to reject";
  }
}

TEST(ClosedLoopFaults, ReorderedFrames) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.reorder_probability = 0.10;
    c.reorder_max_us = 3 * kPeriodUs;
    const Outcome o = runChecked(both("reorder_10pct", sync, c));
    expectUndisturbed(o);
    EXPECT_GT(o.fw_rejects.bad_counter, 0u) << "a frame overtaken by a newer one of its ID is behind";
    EXPECT_GT(o.host_rejects.bad_counter, 0u);
  }
}

// Each corrupted frame is rejected for its CRC, exactly one bad_crc each, and never used: the
// per-step checks compare the law's features and the decoded twists with what was sent.
void expectCorruptionsRejected(const char* name, Corruption corruption) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.corrupt_probability = 0.05;
    c.corruption = corruption;
    const Outcome o = runChecked(both(name, sync, c));
    EXPECT_GT(o.to_firmware.corrupted, 100u);
    EXPECT_EQ(o.fw_rejects.bad_crc, o.to_firmware.corrupted);
    EXPECT_EQ(o.host_rejects.bad_crc, o.to_host.corrupted);
    expectUndisturbed(o);
  }
}

TEST(ClosedLoopFaults, CorruptedBytes) { expectCorruptionsRejected("corrupt_byte_5pct", Corruption::kByte); }
TEST(ClosedLoopFaults, CorruptedBits) { expectCorruptionsRejected("corrupt_bit_5pct", Corruption::kBit); }

// A frame sent again, 0..11 frames of its ID back: the alive counter sees it 0 or 4..14 behind and
// rejects it (bad_counter). The injector follows the receiver's counter state and counts the
// replays that would pass the counter (possible right after a resync); their content is kept out
// by the set sequence and the twist pairing, which the per-step checks verify.
TEST(ClosedLoopFaults, ReplayedFrames) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.replay_probability = 0.05;
    c.replay_max_depth = 11;
    const Outcome o = runChecked(both("replay_5pct", sync, c));
    EXPECT_GT(o.to_firmware.replayed, 100u);
    EXPECT_GE(o.fw_rejects.bad_counter, o.to_firmware.replayed - o.to_firmware.replays_counter_accepted);
    EXPECT_GE(o.host_rejects.bad_counter, o.to_host.replayed - o.to_host.replays_counter_accepted);
    expectUndisturbed(o);
  }
}

// Replays from up to 14 frames back: 12..14 back the 4-bit counter has wrapped to 1..3 ahead, so
// it accepts them (E2E Profile 1's window). Old corner frames then fail the set rules (stale or
// incomplete); old Syncs step at the last step's time; an old twist pair may be decoded by the host
// (the per-step checks find it is one the node sent, within the limits).
TEST(ClosedLoopFaults, ReplayedFramesBeyondTheCounterWindow) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.replay_probability = 0.05;
    c.replay_max_depth = 14;
    const Outcome o = runChecked(both("replay_deep_5pct", sync, c));
    EXPECT_GT(o.to_firmware.replays_counter_accepted, 0u) << "the window the counter cannot cover";
    expectUndisturbed(o);
  }
}

TEST(ClosedLoopFaults, ForeignNodeWrongCrc) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.foreign_ids = firmwareIds();
    c.foreign_bad_crc_per_tick = 2.0;
    const Outcome o = runChecked(both("foreign_bad_crc", sync, c, hostIds()));
    EXPECT_EQ(o.fw_rejects.bad_crc, o.to_firmware.foreign_bad_crc);
    EXPECT_EQ(o.host_rejects.bad_crc, o.to_host.foreign_bad_crc);
    EXPECT_EQ(o.fw_rejects.bad_counter, 0u);
    expectUndisturbed(o);
  }
}

// Valid CRC, counter stale or jumped: each is rejected as bad_counter; a jumped one resynchronises
// the receiver, which costs the next genuine frame of that ID (also bad_counter).
TEST(ClosedLoopFaults, ForeignNodeValidCrcStaleOrJumpedCounter) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.foreign_ids = firmwareIds();
    c.foreign_valid_crc_per_tick = 0.5;
    const Outcome o = runChecked(both("foreign_valid_crc", sync, c, hostIds()));
    EXPECT_GT(o.to_firmware.foreign_valid_crc, 300u);
    EXPECT_GE(o.fw_rejects.bad_counter, o.to_firmware.foreign_valid_crc);
    EXPECT_GE(o.host_rejects.bad_counter, o.to_host.foreign_valid_crc);
    expectUndisturbed(o);
  }
}

// 50 frames per 2 ms step each way (3× what a 1 Mbit/s bus carries), half on our IDs with a
// wrong CRC: all rejected and counted, the genuine frames still fit the 64-frame queue.
TEST(ClosedLoopFaults, FloodedBus) {
  for (bool sync : kModes) {
    BusFaultConfig c;
    c.foreign_ids = firmwareIds();
    c.flood_frames_per_tick = 50;
    const Outcome o = runChecked(both("flood_50_per_step", sync, c, hostIds()));
    EXPECT_EQ(o.queue_full_drops, 0u);
    EXPECT_EQ(o.fw_rejects.bad_crc, o.to_firmware.flood / 2);
    EXPECT_EQ(o.host_rejects.bad_crc, o.to_host.flood / 2);
    expectUndisturbed(o);
  }
}

// A flood that fills the firmware's receive queue before the host's frames arrive, for 0.5 s:
// nothing genuine gets in. Free-running, the watchdog stops the camera within the bound.
// Bus-synchronous, no Sync gets in either, so the node does not step at all: the robot's own
// link timeout (100 ms without twists) stops it, and the node ramps to zero at its next steps.
TEST(ClosedLoopFaults, FloodFillingTheReceiveQueue) {
  for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
    for (bool sync : kModes) {
      FaultScenario sc;
      sc.name = "flood_queue_full_0.5s";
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

// The tag lost for 0.5 s (no feature frames for 250 steps): safe stop within the bound with
// kStaleFeatures (also seen by the host in a Status frame), then servoing and convergence again.
TEST(ClosedLoopFaults, TagLostForHalfASecond) {
  for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
    for (bool sync : kModes) {
      FaultScenario sc;
      sc.name = "tag_lost_0.5s";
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

// The firmware re-initialised mid-run: counters restart (checked at the restart), its first
// command is zero (a step the output stage cannot bridge: restart_dv), the host sees it disabled
// in a Status frame and enables it again. The restarted node's first Status may fail the host's
// counter check, so the enable may wait for the second one: resume within 2 status periods.
TEST(ClosedLoopFaults, FirmwareRestart) {
  for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
    for (bool sync : kModes) {
      FaultScenario sc;
      sc.name = "firmware_restart";
      sc.bus_synchronous = sync;
      sc.mode = mode;
      sc.event = Event::kFirmwareRestart;
      sc.fault_end_s = sc.fault_start_s;
      const Outcome o = runChecked(sc);
      EXPECT_TRUE(o.host_status_reasons.count(StopReason::kNotEnabled));
      EXPECT_TRUE(o.left_servoing);
      EXPECT_GT(o.restart_dv, 0.0);
      expectRecovers(sc, o, 2 * 0.1 + 0.01, 3.0);
    }
  }
}

// A fresh host mid-run: alive counters and set sequence from 0. The firmware rejects the first
// frame of each ID that jumped. At 4.0 s the node's last set was sequence 207, and 0 is newer:
// nothing else happens. At 4.354 s it was 128, the worst case: the new sets 0..128 are not newer
// (stale_set) until the node's features are stale (the 100 ms feature timeout, 50 sets): the
// watchdog stops the camera, the node takes the new stream as a new one (restartFeatureStream)
// and servoing resumes with the next set, instead of after all 129.
TEST(ClosedLoopFaults, HostRestart) {
  for (bool sync : kModes) {
    FaultScenario sc;
    sc.name = "host_restart";
    sc.bus_synchronous = sync;
    sc.event = Event::kHostRestart;
    sc.fault_end_s = sc.fault_start_s;
    const Outcome o = runChecked(sc);
    EXPECT_GT(o.fw_rejects.bad_counter, 0u);
    EXPECT_EQ(o.fw_rejects.stale_set, 0u);
    expectUndisturbed(o);
  }
}

TEST(ClosedLoopFaults, HostRestartWithItsSequenceFarBehind) {
  for (CompensationMode mode : {CompensationMode::kGmr, CompensationMode::kKalman}) {
    for (bool sync : kModes) {
      FaultScenario sc;
      sc.name = "host_restart_seq_behind";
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

}  // namespace
}  // namespace ilvs::sim
