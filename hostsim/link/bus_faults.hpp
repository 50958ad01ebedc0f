// Fault injection on a CAN frame stream: drops, delay and reordering, corrupted bytes or bits,
// wrong lengths, replayed frames, a foreign node on the receiver's IDs, floods, and a spoofing
// node that knows the protocol but not the link key; with a seeded RNG and the time passed in by
// the caller.
//
// BusFaultInjector is one direction of a bus: the sender's frames go in with push(), what the
// receiver gets comes out of pop(), in delivery order. It knows no bus and no clock, so the same
// logic serves the in-process loopback bus (FaultInjectingBus below, the tests in tests/faults/)
// and a proxy between two SocketCAN interfaces (read one, push; pop, write the other).
//
// Deterministic: the same seed, configuration and calls give the same frames (std::mt19937,
// with integer arithmetic instead of the library's distributions, which differ between libraries).
#pragma once

#include <cstdint>
#include <map>
#include <random>
#include <vector>

#include "ilvs/protocol/can_protocol.hpp"
#include "port/can_bus.hpp"

namespace ilvs::sim {

enum class Corruption : std::uint8_t {
  kByte,  // one data byte (of the DLC) replaced by another value
  kBit,   // one data bit flipped
};

// A node that knows the protocol (docs/protocol.md) but not the link key: it listens to the
// sender's frames and sends its own just before them (the attack of docs/protocol.md's threat
// model). It builds them with the protocol's public encoders (encodeFeatureSet, encodeTwist,
// encodeHostCommand) and protect(): valid CRCs, and each ID's alive counter one ahead of the last
// one on the bus, which is the counter the sender's next frame carries. An unauthenticated
// receiver therefore takes the spoofed frame and rejects the genuine one as a repeat. What it
// knows of the content it decodes from the bus with the protocol's unauthenticated receivers.
struct SpoofConfig {
  // Before each genuine feature set (at its corner 0): the last genuine set seen on the bus, with
  // the next sequence and every corner moved by (u, v) px. Both 0: no spoofed sets.
  float feature_shift_u_px = 0;
  float feature_shift_v_px = 0;
  // Before each genuine twist pair (at its linear half): the last genuine twist seen, vx + this
  // [m/s], under the next pair sequence. 0: no spoofed pairs.
  float twist_offset_vx_mps = 0;
  // A HostCommand of its own every this many ticks (0: none).
  std::uint32_t command_every_ticks = 0;
  HostCommand command{HostRequest::kStop, CompensationMode::kNone};
  // Each spoofed group followed by its authenticator frame (FeatureAuth, TwistAuth,
  // HostCommandAuth): layout right, freshness and MAC random (without the key it cannot do better).
  bool forged_authenticators = false;

  bool any() const {
    return feature_shift_u_px != 0 || feature_shift_v_px != 0 || twist_offset_vx_mps != 0 || command_every_ticks != 0;
  }
};

// Probabilities are per frame; "per tick" rates are expected counts per tick() call (a rate
// r > 1 gives floor(r) frames plus one more with probability r − floor(r)).
struct BusFaultConfig {
  // The frames the per-frame faults (drop … replay) apply to; empty: every frame.
  std::vector<std::uint32_t> ids;
  double drop_probability = 0;
  std::uint64_t delay_us = 0;          // every frame held this long, order kept
  double reorder_probability = 0;      // a frame held back 1..reorder_max_us more: later ones overtake it
  std::uint64_t reorder_max_us = 0;
  double corrupt_probability = 0;
  Corruption corruption = Corruption::kByte;
  double wrong_dlc_probability = 0;    // the DLC changed to another value in 0..8 (a sender's length bug)
  double replay_probability = 0;       // after a frame, an earlier frame of its ID again, unchanged
  std::uint32_t replay_max_depth = 0;  // 0: the frame itself again; d: up to d frames of its ID back

  // A foreign node sending on `foreign_ids` (the receiver's IDs).
  std::vector<std::uint32_t> foreign_ids;
  double foreign_bad_crc_per_tick = 0;    // random payload, CRC wrong
  // Random payload, CRC right, alive counter stale (the receiver's last) or jumped (4..14 ahead of
  // it): a plausible frame that the counter rule must reject. The receiver's counter state is
  // followed from the frames delivered to it (as the receiver itself follows it).
  double foreign_valid_crc_per_tick = 0;
  // Frames per tick, alternately on `foreign_ids` (random payload, CRC wrong) and on random IDs
  // that are no ilvs message (other traffic: ignored, not counted, but it fills queues).
  std::uint32_t flood_frames_per_tick = 0;

  SpoofConfig spoof{};
};

struct BusFaultStats {
  std::uint64_t frames_in = 0;   // pushed by the sender
  std::uint64_t frames_out = 0;  // popped by the receiver, injected ones included
  std::uint64_t dropped = 0;
  std::uint64_t delayed = 0;     // held by delay_us
  std::uint64_t reordered = 0;   // held back by the reorder fault
  std::uint64_t corrupted = 0;
  std::uint64_t wrong_dlc = 0;
  std::uint64_t replayed = 0;
  // Replays whose alive counter the receiver's rule accepts (a replay right after a resync can
  // be 1..3 ahead of it); their content is left to the content rules (set sequence, pairing).
  std::uint64_t replays_counter_accepted = 0;
  std::uint64_t foreign_bad_crc = 0;
  std::uint64_t foreign_valid_crc = 0;
  std::uint64_t flood = 0;
  std::uint64_t spoofed_sets = 0;     // feature sets of 4 corner frames
  std::uint64_t spoofed_pairs = 0;    // twist pairs of 2 frames
  std::uint64_t spoofed_commands = 0;
  std::uint64_t forged_authenticators = 0;
};

class BusFaultInjector {
 public:
  explicit BusFaultInjector(std::uint32_t seed, BusFaultConfig config = {});

  // For frames pushed and ticks from now on; frames already held keep their release time.
  void configure(const BusFaultConfig& config);
  const BusFaultConfig& config() const { return config_; }

  // A frame the sender put on the bus at now_us.
  void push(const can::CanFrame& frame, std::uint64_t now_us);
  // The foreign node's and the flood's frames of one tick at now_us.
  void tick(std::uint64_t now_us);
  // The next frame due at now_us, in delivery order (release time, then arrival); false if none.
  bool pop(can::CanFrame& frame, std::uint64_t now_us);

  std::size_t held() const { return queue_.size(); }
  const BusFaultStats& stats() const { return stats_; }

 private:
  enum class Kind : std::uint8_t { kFrame, kReplay, kForeignValidCrc, kSpoof };
  struct Held {
    can::CanFrame frame;
    Kind kind;
  };
  struct Due {
    std::uint64_t at_us;
    std::uint64_t order;
    bool operator<(const Due& other) const { return at_us != other.at_us ? at_us < other.at_us : order < other.order; }
  };
  static constexpr std::size_t kHistory = 16;  // frames kept per ID for replays (> the counter's 15)
  struct History {
    can::CanFrame frames[kHistory] = {};
    std::size_t count = 0;  // frames seen, saturating at kHistory
    std::size_t next = 0;   // ring position of the next frame
  };

  double uniform();                      // [0, 1)
  std::uint32_t below(std::uint32_t n);  // [0, n), n > 0
  bool chance(double p);
  std::uint32_t countFor(double rate);
  bool applies(std::uint32_t id) const;
  void hold(const can::CanFrame& frame, Kind kind, std::uint64_t at_us);
  void corrupt(can::CanFrame& frame);
  can::CanFrame randomPayload(std::uint32_t id);
  void craftForeignValidCrc(can::CanFrame& frame);
  void follow(const can::CanFrame& frame, Kind kind);
  // The spoofing node: what it learns from the sender's frames, and its own frames.
  void observe(const can::CanFrame& frame);
  std::uint8_t nextCounterOnBus(std::uint32_t id);  // one ahead of the last on the bus; counts its own frame
  void spoofBefore(const can::CanFrame& genuine, std::uint64_t now_us);
  void spoofCommand(std::uint64_t now_us);
  void forgeAuthenticator(std::uint32_t id, std::uint64_t now_us);

  std::mt19937 rng_;
  BusFaultConfig config_;
  BusFaultStats stats_{};
  std::map<Due, Held> queue_;
  std::uint64_t order_ = 0;
  std::uint64_t last_release_us_ = 0;  // delay_us keeps order: no frame leaves before an earlier one
  History history_[can::kMessageCount];
  can::CounterState receiver_[can::kMessageCount];  // the receiver's alive-counter state, as followed
  bool flood_on_ours_ = true;
  // The spoofing node's own state: its RNG (so that its frames change nothing else a run draws),
  // the last counter seen on the bus per ID, and the content it decoded from the sender's frames.
  std::mt19937 spoof_rng_;
  bool bus_seen_[can::kMessageCount] = {};
  std::uint8_t bus_counter_[can::kMessageCount] = {};
  can::ControllerRx spy_features_;
  can::HostRx spy_twists_;
  bool have_set_ = false;
  FeatureSet last_set_{};
  bool have_twist_ = false;
  float last_twist_[kTwistDim] = {};
  std::uint8_t last_pair_sequence_ = 0;
  std::uint64_t ticks_ = 0;
};

// A port::CanBus decorator: frames sent through it pass `outgoing` before they reach `inner`;
// frames received from `inner` pass `incoming` (either may be null: no faults that way).
// advanceTo() sets the time, runs both injectors' ticks and forwards what is due.
class FaultInjectingBus final : public port::CanBus {
 public:
  FaultInjectingBus(port::CanBus& inner, BusFaultInjector* outgoing, BusFaultInjector* incoming);

  void advanceTo(std::uint64_t now_us);
  bool send(const can::CanFrame& frame) override;      // true: taken by the injector (it may drop it)
  bool receive(can::CanFrame& frame) override;
  std::uint64_t receiveQueueDrops() const override { return inner_.receiveQueueDrops(); }
  std::uint64_t innerSendFailures() const { return inner_send_failures_; }  // e.g. a full queue

 private:
  void flush();

  port::CanBus& inner_;
  BusFaultInjector* outgoing_;
  BusFaultInjector* incoming_;
  std::uint64_t now_us_ = 0;
  std::uint64_t inner_send_failures_ = 0;
};

}  // namespace ilvs::sim
