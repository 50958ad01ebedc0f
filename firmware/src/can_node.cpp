#include "ilvs/can_node.hpp"

namespace ilvs {

ModelCheck CanNode::init(const ModelView& model, const CanNodeConfig& config) {
  config_ = config;
  const ModelCheck check = controller_.init(model, config.controller);
  rx_ = model.geometry != nullptr ? can::ControllerRx(model.geometry->camera.width_px, model.geometry->camera.height_px)
                                  : can::ControllerRx();
  tx_ = can::E2eSender{};
  outputs_ = ControllerOutputs{};
  steps_ = 0;
  pair_sequence_ = 0;
  last_step_us_ = 0;
  last_step_had_features_ = false;
  pending_ = ControllerInputs{};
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

std::size_t CanNode::encodeZeroTwist(can::CanFrame* tx, std::size_t tx_capacity) {
  std::size_t sent = 0;
  for (const can::CanFrame& frame : can::encodeTwist(Twist::Zero().eval(), pair_sequence_, tx_)) {
    if (sent < tx_capacity) tx[sent++] = frame;
  }
  pair_sequence_ = static_cast<std::uint8_t>((pair_sequence_ + 1) % can::kTwistPairSequenceModulo);
  return sent;
}

std::size_t CanNode::step(std::uint64_t now_us, const can::CanFrame* rx, std::size_t rx_count, std::uint32_t overruns,
                          can::CanFrame* tx, std::size_t tx_capacity) {
  // Inputs gather across calls until a step consumes them (every call when free-running).
  bool sync = false;
  std::uint32_t sync_time_us = 0;
  can::RxEvent event;
  for (std::size_t i = 0; i < rx_count; ++i) {
    if (rx_.accept(rx[i], event) != can::FrameCheck::kOk) continue;  // dropped and counted by rx_
    if (event.has_features) {  // a newer complete set replaces an older one of the same period
      pending_features_ = event.features;
      pending_.features = &pending_features_;
    }
    if (event.has_command && pending_.command_count < kMaxCommandsPerStep) {
      pending_.commands[pending_.command_count++] = event.command;
    }
    if (event.has_sync) {
      sync = true;
      sync_time_us = event.sync_time_us;  // two in one batch: one step, at the later time
    }
  }
  if (config_.bus_synchronous) {
    if (!sync) return 0;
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
  ControllerInputs inputs = pending_;
  pending_ = ControllerInputs{};
  inputs.overruns = overruns;
  inputs.rejected_frames = rx_.rejects().total();
  last_step_had_features_ = inputs.features != nullptr;
  controller_.stepInto(now_us, inputs, outputs_);
  last_step_us_ = now_us;
  // Features stale: a new stream (a restarted host counts from sequence 0) is taken at once
  // instead of after up to 128 sets of its own.
  if (outputs_.feature_age_us > config_.controller.feature_timeout_us) rx_.restartFeatureStream();

  std::size_t sent = 0;
  auto send = [&](const can::CanFrame& frame) {
    if (sent < tx_capacity) tx[sent++] = frame;
  };
  for (const can::CanFrame& frame : can::encodeTwist(outputs_.velocity, pair_sequence_, tx_)) send(frame);
  pair_sequence_ = static_cast<std::uint8_t>((pair_sequence_ + 1) % can::kTwistPairSequenceModulo);
  const std::uint32_t period = config_.status_period_steps > 0 ? config_.status_period_steps : 1;
  if (steps_ % period == 0) {
    send(can::encodeStatus(outputs_.status, tx_));
    send(can::encodeRejectCounters(rx_.rejects(), tx_));
  }
  ++steps_;
  return sent;
}

}  // namespace ilvs
