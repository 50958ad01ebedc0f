// Input format of the CAN harness (fuzz_can_node.cpp), shared with its seed generator
// (make_can_seeds.cpp) so the checked-in seeds and the harness cannot drift apart.
//
// Byte 0 configures the node (kConfig*). Then fixed-size records of kRecordBytes:
//   [0] selector: 0x00..0x7F  one of the project's IDs, kIds[selector % kIdCount] (biased: the
//                             fuzzer reaches the receivers' deep code instead of foreign IDs);
//                 0x80..0xFE  any 11-bit ID, ((selector & 0x07) << 8) | [1];
//                 0xFF        idle: ([1] & 0x7F) + 1 control periods without frames.
//   [1] low byte of an 11-bit ID (else unused)
//   [2] low nibble: DLC (0..15, as on the wire); high nibble: kFlag*
//   [3..10] data bytes 0..7
// A trailing partial record is ignored.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "ilvs/protocol/can_protocol.hpp"

namespace ilvs::fuzz {

inline constexpr std::size_t kRecordBytes = 11;

inline constexpr std::uint8_t kConfigBusSynchronous = 0x01;
inline constexpr std::uint8_t kConfigModeShift = 1;  // bits 1–2: ControllerConfig::mode
inline constexpr std::uint8_t kConfigModeMask = 0x06;
inline constexpr std::uint8_t kConfigStartEnabled = 0x08;
inline constexpr std::uint8_t kConfigStatusShift = 4;  // bits 4–5: index into kStatusPeriods
inline constexpr std::uint8_t kConfigStatusMask = 0x30;
inline constexpr std::uint8_t kConfigOverruns = 0x40;  // the port reports one more overrun every period
inline constexpr std::uint8_t kConfigLambda10 = 0x80;  // λ = 10 instead of the model's
inline constexpr std::uint32_t kStatusPeriods[4] = {50, 1, 10, 0};

inline constexpr std::uint8_t kFlagEndStep = 0x10;      // the period ends after this frame
inline constexpr std::uint8_t kFlagRequestStop = 0x20;  // the port requests a stop before this frame
inline constexpr std::uint8_t kFlagFixCrc = 0x40;       // recompute byte 0 (CRC) over the given bytes
inline constexpr std::uint8_t kFlagProtect = 0x80;      // next alive counter of the harness's sender + CRC

inline constexpr std::uint8_t kSelectorAnyId = 0x80;
inline constexpr std::uint8_t kSelectorIdle = 0xFF;

// Firmware-bound first, then host-bound (both receivers see every frame).
inline constexpr std::uint32_t kIds[] = {can::kIdSync,           can::kIdHostCommand,    can::featureCornerId(0),
                                         can::featureCornerId(1), can::featureCornerId(2), can::featureCornerId(3),
                                         can::kIdTwistLinear,     can::kIdTwistAngular,  can::kIdStatus,
                                         can::kIdRejectCounters};
inline constexpr std::size_t kIdCount = sizeof kIds / sizeof kIds[0];

// Writer for the seed generator.
class StreamWriter {
 public:
  explicit StreamWriter(std::uint8_t config) { bytes_.push_back(config); }

  void frame(const can::CanFrame& frame, std::uint8_t flags = 0) {
    std::size_t selector = kIdCount;
    for (std::size_t i = 0; i < kIdCount; ++i) {
      if (kIds[i] == frame.id) selector = i;
    }
    if (selector < kIdCount) {
      bytes_.push_back(static_cast<std::uint8_t>(selector));
      bytes_.push_back(0);
    } else {
      bytes_.push_back(static_cast<std::uint8_t>(kSelectorAnyId | ((frame.id >> 8) & 0x07u)));
      bytes_.push_back(static_cast<std::uint8_t>(frame.id & 0xFFu));
    }
    bytes_.push_back(static_cast<std::uint8_t>((frame.dlc & 0x0Fu) | (flags & 0xF0u)));
    for (std::uint8_t byte : frame.data) bytes_.push_back(byte);
    last_was_frame_ = true;
  }
  void frames(const can::CanFrame* first, std::size_t count, std::uint8_t flags = 0) {
    for (std::size_t i = 0; i < count; ++i) frame(first[i], flags);
  }
  // Ends the period after the last frame written (or an empty period if there is none to end).
  void endStep() {
    if (last_was_frame_) {
      bytes_[bytes_.size() - kRecordBytes + 2] |= kFlagEndStep;
      last_was_frame_ = false;
    } else {
      idle(1);
    }
  }
  void idle(int periods) {
    while (periods > 0) {
      const int now = periods > 128 ? 128 : periods;
      const std::uint8_t record[kRecordBytes] = {kSelectorIdle, static_cast<std::uint8_t>(now - 1)};
      bytes_.insert(bytes_.end(), record, record + kRecordBytes);
      periods -= now;
    }
    last_was_frame_ = false;
  }
  const std::vector<std::uint8_t>& bytes() const { return bytes_; }

 private:
  std::vector<std::uint8_t> bytes_;
  bool last_was_frame_ = false;
};

}  // namespace ilvs::fuzz
