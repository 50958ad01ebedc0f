// Input format of the CAN harness (fuzz_can_node.cpp), shared with its seed generator
// (make_can_seeds.cpp) so the checked-in seeds and the harness cannot drift apart.
//
// Byte 0 configures the node (kConfig*), byte 1 the link (kLink*: authenticated or not, a key or
// none, whether forged traffic also reaches the genuine host). Then fixed-size records of
// kRecordBytes:
//   [0] selector: 0x00..0x6F  one of the project's IDs, kIds[selector % kIdCount] (biased: the
//                             fuzzer reaches the receivers' deep code instead of foreign IDs);
//                 0x70..0x7F  an action of the genuine host peer (kGenuine*, below): a group it
//                             signs (authenticated link) or encodes (unauthenticated), its Session
//                             frame, a replay of a frame sent earlier, a restart;
//                 0x80..0xFE  any 11-bit ID, ((selector & 0x07) << 8) | [1];
//                 0xFF        idle: ([1] & 0x7F) + 1 control periods without frames.
//   [1] low byte of an 11-bit ID; genuine groups: the frames withheld (bit i: frame i of the
//       group is not sent, but kept for a later replay); replays: which frame (k-th last)
//   [2] low nibble: DLC (0..15, as on the wire; genuine groups: a parameter); high nibble: kFlag*
//   [3..10] data bytes 0..7 (genuine actions: their parameters)
// Every frame an input writes itself is forged, whatever its ID: only the genuine host's actions
// carry its key. A trailing partial record is ignored.
#pragma once

#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <vector>

#include "ilvs/protocol/can_protocol.hpp"

namespace ilvs::fuzz {

inline constexpr std::size_t kRecordBytes = 11;
inline constexpr std::size_t kHeaderBytes = 2;  // node configuration, link configuration

inline constexpr std::uint8_t kConfigBusSynchronous = 0x01;
inline constexpr std::uint8_t kConfigModeShift = 1;  // bits 1–2: ControllerConfig::mode
inline constexpr std::uint8_t kConfigModeMask = 0x06;
inline constexpr std::uint8_t kConfigStartEnabled = 0x08;
inline constexpr std::uint8_t kConfigStatusShift = 4;  // bits 4–5: index into kStatusPeriods
inline constexpr std::uint8_t kConfigStatusMask = 0x30;
inline constexpr std::uint8_t kConfigOverruns = 0x40;  // the port reports one more overrun every period
inline constexpr std::uint8_t kConfigLambda10 = 0x80;  // λ = 10 instead of the model's
inline constexpr std::uint32_t kStatusPeriods[4] = {50, 1, 10, 0};

inline constexpr std::uint8_t kLinkAuthenticated = 0x01;  // CanNodeConfig::authenticated, with the harness's key
inline constexpr std::uint8_t kLinkNoKey = 0x02;          // authenticated without a key: the node must refuse
inline constexpr std::uint8_t kLinkAttackHost = 0x04;     // forged host-bound frames reach the genuine host too
inline constexpr std::uint8_t kLinkSeedShift = 3;         // bits 3–7: the boot seeds' variant

inline constexpr std::uint8_t kFlagEndStep = 0x10;      // the period ends after this frame
inline constexpr std::uint8_t kFlagRequestStop = 0x20;  // the port requests a stop before this frame
inline constexpr std::uint8_t kFlagFixCrc = 0x40;       // recompute byte 0 (CRC) over the given bytes
inline constexpr std::uint8_t kFlagProtect = 0x80;      // next alive counter of the harness's sender + CRC

inline constexpr std::uint8_t kSelectorGenuine = 0x70;  // 0x70 | kGenuine*
inline constexpr std::uint8_t kSelectorAnyId = 0x80;
inline constexpr std::uint8_t kSelectorIdle = 0xFF;

// The genuine host's actions (selector 0x70 | action). Parameters in record bytes [3..10]:
inline constexpr std::uint8_t kGenuineFeatureSet = 0;  // [3] du, [4] dv (int8 px), [5..8] corner jitter
                                                       // (int8, 1/8 px), [9] camera time step − 1 (ms);
                                                       // [2] low nibble: sequence step − 1
inline constexpr std::uint8_t kGenuineCommand = 1;     // [3] request, [4] mode
inline constexpr std::uint8_t kGenuineSync = 2;        // the host's clock + 2 ms + int16 [3..4] µs
inline constexpr std::uint8_t kGenuineSession = 3;     // its Session frame
inline constexpr std::uint8_t kGenuineReplay = 4;      // [1] the k-th last genuine frame, [3] byte & 7 XOR [4]
inline constexpr std::uint8_t kGenuineReplayNode = 5;  // the same from the node's frames, onto the host-bound traffic
inline constexpr std::uint8_t kGenuineHostRestart = 6;      // the host restarts: new boot seed, fresh receiver
inline constexpr std::uint8_t kGenuineFirmwareRestart = 7;  // the node restarts (init again, a new boot seed)
// 8..15: a feature set too (the common case). kFlagFixCrc and kFlagProtect apply to replays.

// Firmware-bound first, then host-bound (both receivers see every frame), then the frames of an
// authenticated link (authenticators and Session frames; forged when an input writes them).
inline constexpr std::uint32_t kIds[] = {can::kIdSync,           can::kIdHostCommand,    can::featureCornerId(0),
                                         can::featureCornerId(1), can::featureCornerId(2), can::featureCornerId(3),
                                         can::kIdTwistLinear,     can::kIdTwistAngular,  can::kIdStatus,
                                         can::kIdRejectCounters,  can::kIdSyncAuth,      can::kIdHostCommandAuth,
                                         can::kIdFeatureAuth,     can::kIdHostSession,   can::kIdTwistAuth,
                                         can::kIdFirmwareSession};
inline constexpr std::size_t kIdCount = sizeof kIds / sizeof kIds[0];

// Writer for the seed generator.
class StreamWriter {
 public:
  explicit StreamWriter(std::uint8_t config, std::uint8_t link = 0) {
    bytes_.push_back(config);
    bytes_.push_back(link);
  }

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
  // One action of the genuine host: `byte1` (withheld frames, replay index), the low nibble of
  // byte 2 with `flags`, and up to 8 parameter bytes.
  void genuine(std::uint8_t action, std::uint8_t byte1 = 0, std::uint8_t nibble = 0, std::uint8_t flags = 0,
               std::initializer_list<std::uint8_t> params = {}) {
    bytes_.push_back(static_cast<std::uint8_t>(kSelectorGenuine | (action & 0x0Fu)));
    bytes_.push_back(byte1);
    bytes_.push_back(static_cast<std::uint8_t>((nibble & 0x0Fu) | (flags & 0xF0u)));
    std::size_t n = 0;
    for (std::uint8_t p : params) {
      if (n++ < 8) bytes_.push_back(p);
    }
    for (; n < 8; ++n) bytes_.push_back(0);
    last_was_frame_ = true;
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
