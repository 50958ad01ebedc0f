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
  return check;
}

std::size_t CanNode::step(std::uint64_t now_us, const can::CanFrame* rx, std::size_t rx_count, std::uint32_t overruns,
                          can::CanFrame* tx, std::size_t tx_capacity) {
  ControllerInputs inputs;
  FeatureSet latest{};
  for (std::size_t i = 0; i < rx_count; ++i) {
    can::RxEvent event;
    if (rx_.accept(rx[i], event) != can::FrameCheck::kOk) continue;  // dropped and counted by rx_
    if (event.has_features) {  // a newer complete set replaces an older one of the same period
      latest = event.features;
      inputs.features = &latest;
    }
    if (event.has_command && inputs.command_count < kMaxCommandsPerStep) {
      inputs.commands[inputs.command_count++] = event.command;
    }
  }
  inputs.overruns = overruns;
  inputs.rejected_frames = rx_.rejects().total();
  outputs_ = controller_.step(now_us, inputs);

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
