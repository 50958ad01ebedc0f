// The controller behind its CAN interface: frames in → decode (protocol) → Controller::step →
// encode → frames out. This is the whole firmware application minus the bus and the clock,
// which the port provides (firmware/port/).
//
// Per step it sends the twist (TwistLinear + TwistAngular, one pair sequence) and, every
// `status_period_steps`, Status and RejectCounters. Frames that fail the protocol's checks are
// dropped and counted (can_protocol.hpp); they never reach the controller.
//
// Two time sources:
// - free-running (default): the port's fixed-rate loop calls step() every period with its own
//   clock; a Sync frame is checked and otherwise ignored.
// - bus-synchronous (`bus_synchronous`): the controller steps once per valid Sync frame, at the
//   host's time it carries (extended to 64 bits across wraps; never backwards), and at no other time: a
//   step() call without a valid Sync only takes in its frames (the newest feature set and the
//   commands wait for the next Sync) and sends nothing. This is the lockstep used for
//   deterministic hardware-in-the-loop runs; the host's silence still stops the robot, because the
//   robot side stops on missing twist frames.
//
// Authenticated (`authenticated`, docs/protocol.md "Message authentication"): the node takes in a
// feature set, a command or a Sync only once its authenticator verifies, signs every twist pair,
// and announces its receive nonce in a Session frame: in answer to every host Session frame, and at
// once after a redraw. Until it knows the host's nonce it sends no twist at all (the robot side
// stops on missing twists) and its Session frame takes the twist pair's place in every call (a
// host finds it at once, and every step shows on the bus). Without a key it refuses to run: no twist, and Status says
// kSafeStop / kMissingKey.
//
// Real-time: step() does not allocate, block or make OS calls.
#pragma once

#include <cstddef>
#include <cstdint>

#include "ilvs/controller.hpp"
#include "ilvs/protocol/authentication.hpp"
#include "ilvs/protocol/can_protocol.hpp"

namespace ilvs {

struct CanNodeConfig {
  ControllerConfig controller{};
  std::uint32_t status_period_steps = 50;  // Status + RejectCounters at 10 Hz at 500 Hz
  bool bus_synchronous = false;            // step on Sync frames, at their time (see above)
  bool authenticated = false;              // authenticated link (see above); needs a LinkKey
};

// The link's key and the port's boot seed (a value that never repeats under one key: a hardware
// random number, or a boot counter kept in non-volatile memory). Never part of a model or a log.
struct LinkKey {
  crypto::AesKey key{};
  std::uint64_t boot_seed = 0;
};

// Twist pair + its authenticator, Status, RejectCounters, Session.
inline constexpr std::size_t kMaxTxFramesPerStep = 6;

class CanNode {
 public:
  // `key` is used only when config.authenticated (nullptr there: the node refuses, kMissingKey);
  // it is expanded into the node's own state and not kept.
  ModelCheck init(const ModelView& model, const CanNodeConfig& config, const LinkKey* key = nullptr);

  // Whether `frame` ends a bus-synchronous batch: the port passes the frames up to and including
  // it, then calls step(). The Sync (authenticated: its authenticator), or the host's Session
  // frame, which the node answers at once.
  bool endsSyncBatch(const can::CanFrame& frame) const {
    if (config_.authenticated) return frame.id == can::kIdSyncAuth || frame.id == can::kIdHostSession;
    return frame.id == can::kIdSync;
  }

  // One control period at `now_us`: `rx` are the frames received since the previous step (in
  // arrival order), `overruns` the port's missed deadlines so far. Writes at most
  // min(tx_capacity, kMaxTxFramesPerStep) frames to `tx` and returns how many.
  // Bus-synchronous: `now_us` is unused; steps only if `rx` holds a valid Sync (see above). A
  // port passes the frames up to and including each Sync, so that later frames wait for the next.
  std::size_t step(std::uint64_t now_us, const can::CanFrame* rx, std::size_t rx_count, std::uint32_t overruns,
                   can::CanFrame* tx, std::size_t tx_capacity);

  // The port's own stop request (shutdown): taken in by the next step like a host Stop command,
  // so the command ramps to zero within the limits.
  void requestStop();
  // A zero twist pair with the node's own counters, outside any step: the last frames of a
  // firmware that shuts down (or cannot step). Returns the number of frames written (2, or 3
  // authenticated; 0 when it cannot sign).
  std::size_t encodeZeroTwist(can::CanFrame* tx, std::size_t tx_capacity);

  const ControllerOutputs& outputs() const { return outputs_; }
  const RejectCounters& rejects() const { return rx_.rejects(); }
  std::uint32_t steps() const { return steps_; }
  // The time of the last control step (the port's clock, or the Sync time when bus-synchronous).
  std::uint64_t lastStepTimeUs() const { return last_step_us_; }
  // Whether the last step() call took in a complete feature set (for latency measurements).
  bool lastStepHadFeatures() const { return last_step_had_features_; }
  bool missingKey() const { return missing_key_; }

 private:
  std::size_t encodeTwistPair(const Twist& twist, can::CanFrame* tx, std::size_t tx_capacity);
  std::size_t refuseStep(std::uint32_t overruns, can::CanFrame* tx, std::size_t tx_capacity);  // missing key

  CanNodeConfig config_{};
  Controller controller_{};
  can::ControllerRx rx_{};
  can::E2eSender tx_{};
  can::SessionAuth auth_{};
  bool missing_key_ = false;
  bool announce_ = false;  // authenticated: send the Session frame in this call
  ControllerOutputs outputs_{};
  std::uint32_t steps_ = 0;
  std::uint8_t pair_sequence_ = 0;
  std::uint64_t last_step_us_ = 0;
  bool last_step_had_features_ = false;
  // Bus-synchronous: what arrived since the last Sync, and the last Sync's host time.
  ControllerInputs pending_{};
  can::RxEvent rx_event_{};  // the receiver's events; pending_.features points at its newest set
  bool synced_ = false;
  std::uint32_t last_sync_us_ = 0;
  // A Sync this far behind the last one is a restarted host clock, not a late frame.
  static constexpr std::uint32_t kSyncRestartBehind_us = 1000000;
};

}  // namespace ilvs
