#include "port/replay/frame_replay.hpp"

namespace ilvs::port {

namespace {

// Slot of each host-bound ID (can::kHostRxIds: twists first) in FlashReplayBus::cursor_.
constexpr int kHostBoundCount = static_cast<int>(sizeof can::kHostRxIds / sizeof can::kHostRxIds[0]);
static_assert(can::kHostRxIds[0] == can::kIdTwistLinear && can::kHostRxIds[1] == can::kIdTwistAngular,
              "result() counts slots 0 and 1 as twists");
int slotOf(std::uint32_t id) {
  for (int i = 0; i < kHostBoundCount; ++i) {
    if (can::kHostRxIds[i] == id) return i;
  }
  return -1;
}

int rawComponent(const can::CanFrame& frame, int k) {  // bytes 2–3, 4–5, 6–7, little endian
  const int at = 2 + 2 * k;
  return static_cast<std::int16_t>(static_cast<std::uint16_t>(frame.data[at] | (frame.data[at + 1] << 8)));
}

int absInt(int value) { return value < 0 ? -value : value; }

}  // namespace

FlashReplayBus::FlashReplayBus(const can::CanFrame* frames, std::size_t count, float tolerance)
    : frames_(frames), count_(frames != nullptr ? count : 0), tolerance_(tolerance) {}

void FlashReplayBus::rewind() {
  next_rx_ = 0;
  for (std::size_t& cursor : cursor_) cursor = 0;
  result_ = ReplayResult{};
}

bool FlashReplayBus::receive(can::CanFrame& frame) {
  while (next_rx_ < count_) {
    const can::CanFrame& recorded = frames_[next_rx_++];
    if (can::receivedByFirmware(recorded.id)) {
      frame = recorded;
      return true;
    }
  }
  return false;
}

std::size_t FlashReplayBus::nextOfId(std::size_t from, std::uint32_t id) const {
  while (from < count_ && frames_[from].id != id) ++from;
  return from;
}

bool FlashReplayBus::send(const can::CanFrame& frame) {
  if (frame.id == can::kIdTwistLinear || frame.id == can::kIdTwistAngular) {
    compareTwist(frame);
  } else {
    compareExact(frame);
  }
  return true;
}

void FlashReplayBus::compareTwist(const can::CanFrame& sent) {
  int diff_raw = 0;
  for (int k = 0; k < 3; ++k) result_.twist_abs_raw_sum += static_cast<std::uint32_t>(absInt(rawComponent(sent, k)));
  std::size_t& cursor = cursor_[slotOf(sent.id)];
  const std::size_t at = nextOfId(cursor, sent.id);
  if (at == count_) {  // sent more than was recorded
    ++result_.twist_mismatches;
    return;
  }
  cursor = at + 1;
  const can::CanFrame& recorded = frames_[at];
  ++result_.twist_frames_compared;
  for (int k = 0; k < 3; ++k) {
    const int d = absInt(rawComponent(sent, k) - rawComponent(recorded, k));
    if (d > diff_raw) diff_raw = d;
  }
  const float diff = static_cast<float>(diff_raw * can::kTwistPerLsb);
  if (diff > result_.max_twist_diff) result_.max_twist_diff = diff;
  const bool same_header = sent.dlc == recorded.dlc && sent.data[1] == recorded.data[1];
  if (!same_header || diff > tolerance_) ++result_.twist_mismatches;
}

void FlashReplayBus::compareExact(const can::CanFrame& sent) {
  const int slot = slotOf(sent.id);
  if (slot < 0) {  // not a frame the firmware sends
    ++result_.status_mismatches;
    return;
  }
  std::size_t& cursor = cursor_[slot];
  const std::size_t at = nextOfId(cursor, sent.id);
  if (at == count_) {
    ++result_.status_mismatches;
    return;
  }
  cursor = at + 1;
  const can::CanFrame& recorded = frames_[at];
  ++result_.status_frames_compared;
  bool same = sent.dlc == recorded.dlc;
  for (int i = 0; same && i < sent.dlc && i < 8; ++i) same = sent.data[i] == recorded.data[i];
  if (!same) ++result_.status_mismatches;
}

std::size_t FlashReplayBus::unmatched(std::uint32_t id, std::size_t cursor) const {
  std::size_t left = 0;
  for (std::size_t i = cursor; i < count_; ++i) left += frames_[i].id == id ? 1u : 0u;
  return left;
}

ReplayResult FlashReplayBus::result() const {
  ReplayResult out = result_;
  for (int slot = 0; slot < kHostBoundCount; ++slot) {
    const auto left = static_cast<std::uint32_t>(unmatched(can::kHostRxIds[slot], cursor_[slot]));
    (slot < 2 ? out.twist_mismatches : out.status_mismatches) += left;
  }
  // Two 32-bit halves: hardware conversions only (a 64-bit one is a libgcc call on 32-bit targets).
  const double raw_sum = static_cast<double>(static_cast<std::uint32_t>(out.twist_abs_raw_sum >> 32)) * 4294967296.0 +
                         static_cast<double>(static_cast<std::uint32_t>(out.twist_abs_raw_sum));
  out.twist_abs_sum = raw_sum * can::kTwistPerLsb;
  return out;
}

CanNodeConfig lockstepConfig(CompensationMode mode, Scalar lambda, Scalar rate_hz) {
  CanNodeConfig config;
  config.controller.mode = mode;
  config.controller.lambda = lambda;
  config.controller.rate_hz = rate_hz;
  config.bus_synchronous = true;
  return config;
}

ReplayResult replayRecordedRun(const can::CanFrame* frames, std::size_t count, const ModelView& model,
                               const CanNodeConfig& config, float tolerance) {
  CanNode node;
  const ModelCheck check = node.init(model, config);
  FlashReplayBus bus(frames, count, tolerance);
  std::uint32_t plus_slow = 0, plus_fast = 0;
  // One frame at a time: the bus-synchronous node keeps what arrives until a Sync makes a step.
  can::CanFrame frame;
  while (bus.receive(frame)) {
    can::CanFrame tx[kMaxTxFramesPerStep];
    const std::uint32_t steps_before = node.steps();
    const std::size_t sent = node.step(0, &frame, 1, 0, tx, kMaxTxFramesPerStep);
    for (std::size_t i = 0; i < sent; ++i) bus.send(tx[i]);
    const ControllerOutputs& outputs = node.outputs();
    const bool stepped = node.steps() != steps_before;
    if (stepped && outputs.law_evaluated && outputs.status.mode == CompensationMode::kIlvsPlus) {
      ++(outputs.law.slow_weight > 0 ? plus_slow : plus_fast);
    }
  }
  ReplayResult result = bus.result();
  result.model_check = check;
  result.steps = node.steps();
  result.plus_slow_steps = plus_slow;
  result.plus_fast_steps = plus_fast;
  return result;
}

}  // namespace ilvs::port
