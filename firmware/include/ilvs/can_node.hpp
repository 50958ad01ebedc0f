// The controller behind its CAN interface: frames in → decode (protocol) → Controller::step →
// encode → frames out. This is the whole firmware application minus the bus and the clock,
// which the port provides (firmware/port/).
//
// Per step it sends the twist (TwistLinear + TwistAngular, one pair sequence) and, every
// `status_period_steps`, Status and RejectCounters. Frames that fail the protocol's checks are
// dropped and counted (can_protocol.hpp); they never reach the controller.
//
// Real-time: step() does not allocate, block or make OS calls.
#pragma once

#include <cstddef>
#include <cstdint>

#include "ilvs/controller.hpp"
#include "ilvs/protocol/can_protocol.hpp"

namespace ilvs {

struct CanNodeConfig {
  ControllerConfig controller{};
  std::uint32_t status_period_steps = 50;  // Status + RejectCounters at 10 Hz at 500 Hz
};

inline constexpr std::size_t kMaxTxFramesPerStep = 4;

class CanNode {
 public:
  ModelCheck init(const ModelView& model, const CanNodeConfig& config);

  // One control period at `now_us`: `rx` are the frames received since the previous step (in
  // arrival order), `overruns` the port's missed deadlines so far. Writes at most
  // min(tx_capacity, kMaxTxFramesPerStep) frames to `tx` and returns how many.
  std::size_t step(std::uint64_t now_us, const can::CanFrame* rx, std::size_t rx_count, std::uint32_t overruns,
                   can::CanFrame* tx, std::size_t tx_capacity);

  const ControllerOutputs& outputs() const { return outputs_; }
  const RejectCounters& rejects() const { return rx_.rejects(); }

 private:
  CanNodeConfig config_{};
  Controller controller_{};
  can::ControllerRx rx_{};
  can::E2eSender tx_{};
  ControllerOutputs outputs_{};
  std::uint32_t steps_ = 0;
  std::uint8_t pair_sequence_ = 0;
};

}  // namespace ilvs
