#include "ilvs/can_node.hpp"

namespace ilvs {

ModelCheck CanNode::init(const ModelView& model, const CanNodeConfig& config, const LinkKey* key) {
  config_ = config;
  ControllerConfig controller = config.controller;
  // Bus-synchronous, the step's time is the host's Sync time: the camera times are on this clock.
  if (config.bus_synchronous) controller.camera_time_on_controller_clock = true;
  const ModelCheck check = controller_.init(model, controller);
  rx_ = model.geometry != nullptr ? can::ControllerRx(model.geometry->camera.width_px, model.geometry->camera.height_px)
                                  : can::ControllerRx();
  tx_ = can::E2eSender{};
  auth_ = can::SessionAuth{};
  missing_key_ = config.authenticated && key == nullptr;
  announce_ = config.authenticated;
  if (config.authenticated && key != nullptr) {
    auth_.start(can::AuthRole::kFirmware, key->key, key->boot_seed);
    rx_.authenticateWith(&auth_);
  }
  outputs_ = ControllerOutputs{};
  steps_ = 0;
  pair_sequence_ = 0;
  last_step_us_ = 0;
  last_step_had_features_ = false;
  pending_ = ControllerInputs{};
  rx_event_ = can::RxEvent{};
  synced_ = false;
  last_sync_us_ = 0;
  return check;
}

void CanNode::requestStop() {
  if (pending_.command_count < kMaxCommandsPerStep) {
    pending_.commands[pending_.command_count++] = HostCommand{HostRequest::kStop, CompensationMode::kNone};
  } else {
    pending_.commands[kMaxCommandsPerStep - 1] = HostCommand{HostRequest::kStop, CompensationMode::kNone};
  }
}

// Inlined into the step (and into encodeZeroTwist, outside any step).
__attribute__((always_inline)) inline std::size_t CanNode::encodeTwistPair(const Twist& twist, can::CanFrame* tx,
                                                                          std::size_t tx_capacity) {
  // Authenticated: a twist the host cannot verify is not sent (no key, or the host's nonce unknown).
  if (config_.authenticated && !auth_.canSend()) return 0;
  // Encoded straight into the transmit buffer when both frames fit (no copy); else into a spare
  // pair, of which what fits is sent.
  can::CanFrame spare[2];
  can::CanFrame* pair = tx_capacity >= 2 ? tx : spare;
  can::encodeTwist(twist, pair_sequence_, tx_, pair);
  pair_sequence_ = static_cast<std::uint8_t>((pair_sequence_ + 1) % can::kTwistPairSequenceModulo);
  std::size_t sent = 2;
  if (pair == spare) {
    sent = 0;
    for (const can::CanFrame& frame : spare) {
      if (sent < tx_capacity) tx[sent++] = frame;
    }
  }
  if (config_.authenticated) {
    // The MAC input from the two frames as encoded (their bytes 2–7 are the fields), in place.
    can::MacInput input;
    can::twistPairAuthFields(pair[0], pair[1], input);
    can::CanFrame unsent;  // signed all the same (freshness and counter advance), as the pair
    can::CanFrame& slot = sent < tx_capacity ? tx[sent] : unsent;
    if (can::encodeAuthenticator(can::AuthGroup::kTwistPair, input, auth_, tx_, slot) && sent < tx_capacity) ++sent;
  }
  return sent;
}

std::size_t CanNode::encodeZeroTwist(can::CanFrame* tx, std::size_t tx_capacity) {
  return encodeTwistPair(Twist::Zero().eval(), tx, tx_capacity);
}

// Without a key the node refuses to run: takes in nothing, commands nothing, says why. Cold: no
// working node runs it.
__attribute__((cold, noinline)) std::size_t CanNode::refuseStep(std::uint32_t overruns, can::CanFrame* tx,
                                                                std::size_t tx_capacity) {
  std::size_t sent = 0;
  const std::uint32_t period = config_.status_period_steps > 0 ? config_.status_period_steps : 1;
  if (steps_ % period == 0) {
    ControllerStatus status{};
    status.state = ControllerState::kSafeStop;
    status.reason = StopReason::kMissingKey;
    status.mode = config_.controller.mode;
    status.overruns = overruns;
    status.authenticated = true;
    const can::CanFrame status_frame = can::encodeStatus(status, tx_);
    const can::CanFrame rejects_frame = can::encodeRejectCounters(rx_.rejects(), tx_);
    if (sent < tx_capacity) tx[sent++] = status_frame;
    if (sent < tx_capacity) tx[sent++] = rejects_frame;
  }
  ++steps_;
  return sent;
}

std::size_t CanNode::step(std::uint64_t now_us, const can::CanFrame* rx, std::size_t rx_count, std::uint32_t overruns,
                          can::CanFrame* tx, std::size_t tx_capacity) {
  if (missing_key_) return refuseStep(overruns, tx, tx_capacity);
  // Inputs gather across calls until a step consumes them (every call when free-running).
  std::size_t sent = 0;
  auto send = [&](const can::CanFrame& frame) {
    if (sent < tx_capacity) tx[sent++] = frame;
  };
  bool sync = false;
  std::uint32_t sync_time_us = 0;
  can::RxEvent& event = rx_event_;
  for (std::size_t i = 0; i < rx_count; ++i) {
    if (rx_.accept(rx[i], event) != can::FrameCheck::kOk) continue;  // dropped and counted by rx_
    // A newer complete set replaces an older one of the same period. The event keeps the newest
    // set emitted into it (accept writes a set only with its flag): the inputs point there, no copy.
    if (event.has_features) pending_.features = &event.features;
    if (event.has_command && pending_.command_count < kMaxCommandsPerStep) {
      pending_.commands[pending_.command_count++] = event.command;
    }
    if (event.has_sync) {
      sync = true;
      sync_time_us = event.sync_time_us;  // two in one batch: one step, at the later time
    }
    if (event.announce_session) announce_ = true;
  }
  // The receive nonce: first, so that the host can sign what it sends next; in every call until
  // the host's nonce is known.
  if (announce_ || (config_.authenticated && !auth_.canSend())) {
    send(can::encodeSession(can::kIdFirmwareSession, auth_.announcement(), tx_));
    announce_ = false;
  }
  if (config_.bus_synchronous) {
    if (!sync) return sent;
    // 32-bit host time → the node's 64-bit clock by serial-number arithmetic: less than 2^31 µs
    // ahead of the last Sync (across the wrap) is that much later. A Sync behind it steps at the
    // last step's time (taking it as a wrap would jump the clock 2^32 µs ahead and make every
    // feature set look stale): a little behind (late, reordered, replayed after a counter resync)
    // leaves the reference where it is; far behind is a restarted host clock, counted on from.
    const std::uint32_t ahead = sync_time_us - last_sync_us_;
    if (!synced_) {
      now_us = sync_time_us;
      last_sync_us_ = sync_time_us;
    } else if (ahead < (std::uint32_t{1} << 31)) {
      now_us = last_step_us_ + ahead;
      last_sync_us_ = sync_time_us;
    } else {
      now_us = last_step_us_;
      if (last_sync_us_ - sync_time_us > kSyncRestartBehind_us) last_sync_us_ = sync_time_us;
    }
    synced_ = true;
  }
  // The gathered inputs go to the controller as they are, then start over.
  pending_.overruns = overruns;
  pending_.rejected_frames = rx_.rejects().total();
  last_step_had_features_ = pending_.features != nullptr;
  controller_.stepInto(now_us, pending_, outputs_);
  pending_ = ControllerInputs{};
  outputs_.status.authenticated = config_.authenticated;
  last_step_us_ = now_us;
  // Features stale: a new stream (a restarted host counts from sequence 0) is taken at once
  // instead of after up to 128 sets of its own.
  if (outputs_.feature_age_us > config_.controller.feature_timeout_us) rx_.restartFeatureStream();

  sent += encodeTwistPair(outputs_.velocity, tx + sent, tx_capacity > sent ? tx_capacity - sent : 0);
  const std::uint32_t period = config_.status_period_steps > 0 ? config_.status_period_steps : 1;
  if (steps_ % period == 0) {
    send(can::encodeStatus(outputs_.status, tx_));
    send(can::encodeRejectCounters(rx_.rejects(), tx_));
  }
  ++steps_;
  return sent;
}

}  // namespace ilvs
