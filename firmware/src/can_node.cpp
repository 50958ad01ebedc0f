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
  sync_epoch_us_ = 0;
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
    // 32-bit host time → 64 bits: a smaller value than the last one is a wrap.
    if (synced_ && sync_time_us < last_sync_us_) sync_epoch_us_ += std::uint64_t{1} << 32;
    synced_ = true;
    last_sync_us_ = sync_time_us;
    now_us = sync_epoch_us_ + sync_time_us;
  }
  ControllerInputs inputs = pending_;
  pending_ = ControllerInputs{};
  inputs.overruns = overruns;
  inputs.rejected_frames = rx_.rejects().total();
  last_step_had_features_ = inputs.features != nullptr;
  outputs_ = controller_.step(now_us, inputs);
  last_step_us_ = now_us;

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
