// The ilvs CAN protocol: the one definition of every frame, used by the firmware and by every
// host-side peer. docs/protocol.md is its prose; docs/ilvs.dbc is cross-checked against it in CTest.
//
// Error contract:
// - Nothing here allocates, throws, blocks or calls the OS; every call is real-time safe.
// - Receivers return a FrameCheck per frame. A frame that fails a check is dropped and exactly one
//   counter of the receiver's RejectCounters goes up. Frames with a foreign ID are ignored and not
//   counted (other traffic on the bus is normal). Feature-set and twist-pair rules act on frames that
//   passed every frame check: those return kOk and count their own drops (incomplete/mixed/stale set).
// - Encoders cannot fail: values are rounded to the nearest step and clamped to the field, enums and
//   small integers are masked to their field width. Only a NaN twist component is encoded as the
//   reserved invalid raw value, so that the receiver rejects it instead of acting on a number.
// - Misuse (an ID that is not ilvs' handed to E2eSender) is an assert.
//
// No type here depends on ilvs::Scalar: the library is built once and linked into float and double
// builds of the core alike.
#pragma once

#include <array>
#include <cassert>
#include <cstdint>

#include "ilvs/crc.hpp"
#include "ilvs/types.hpp"

namespace ilvs::can {

class SessionAuth;  // authentication.hpp: the keys and freshness of an authenticated link

// ---------------------------------------------------------------------------------------------
// Frame and identifiers

inline constexpr std::uint8_t kDlc = 8;  // every ilvs message, both directions

// Classic CAN 2.0 frame with a standard 11-bit identifier.
struct CanFrame {
  std::uint32_t id;
  std::uint8_t dlc;
  std::uint8_t data[8];
};

// Lower ID = higher priority on the bus. Each authenticator follows the frames it covers (one ID
// above them): a transmit queue sorted by ID never sends it first.
inline constexpr std::uint32_t kIdSync = 0x060;             // host → fw, bus-synchronous mode only
inline constexpr std::uint32_t kIdSyncAuth = 0x061;         // host → fw, authenticates the Sync before it
inline constexpr std::uint32_t kIdHostCommand = 0x080;      // host → fw
inline constexpr std::uint32_t kIdHostCommandAuth = 0x081;  // host → fw, authenticates the HostCommand before it
inline constexpr std::uint32_t kIdHostSession = 0x088;      // host → fw, the host's receive nonce
inline constexpr std::uint32_t kIdTwistLinear = 0x0C0;      // fw → host
inline constexpr std::uint32_t kIdTwistAngular = 0x0C1;     // fw → host
inline constexpr std::uint32_t kIdTwistAuth = 0x0C2;        // fw → host, authenticates the twist pair before it
inline constexpr std::uint32_t kIdFeatureCorner0 = 0x101;   // host → fw, corner i at 0x101 + i
inline constexpr std::uint32_t kIdFeatureAuth = 0x105;      // host → fw, authenticates the feature set before it
inline constexpr std::uint32_t kIdStatus = 0x200;           // fw → host
inline constexpr std::uint32_t kIdRejectCounters = 0x201;   // fw → host
inline constexpr std::uint32_t kIdFirmwareSession = 0x202;  // fw → host, the firmware's receive nonce

constexpr std::uint32_t featureCornerId(int corner) {
  return kIdFeatureCorner0 + static_cast<std::uint32_t>(corner);
}

// The IDs each side receives: the firmware's bus filter, the host's, and the direction of a logged frame.
inline constexpr std::uint32_t kFirmwareRxIds[] = {kIdSync, kIdHostCommand, featureCornerId(0), featureCornerId(1),
                                                   featureCornerId(2), featureCornerId(3), kIdSyncAuth,
                                                   kIdHostCommandAuth, kIdFeatureAuth, kIdHostSession};
inline constexpr std::uint32_t kHostRxIds[] = {kIdTwistLinear, kIdTwistAngular, kIdStatus, kIdRejectCounters,
                                               kIdTwistAuth, kIdFirmwareSession};
constexpr bool receivedByFirmware(std::uint32_t id) {
  for (std::uint32_t ours : kFirmwareRxIds) {
    if (id == ours) return true;
  }
  return false;
}
constexpr bool receivedByHost(std::uint32_t id) {
  for (std::uint32_t ours : kHostRxIds) {
    if (id == ours) return true;
  }
  return false;
}
// The frames only an authenticated link sends (an unauthenticated receiver ignores them, uncounted).
constexpr bool isAuthenticationFrame(std::uint32_t id) {
  return id == kIdSyncAuth || id == kIdHostCommandAuth || id == kIdHostSession || id == kIdTwistAuth ||
         id == kIdFeatureAuth || id == kIdFirmwareSession;
}

// Dense index of each ilvs message (per-ID state lives in arrays of kMessageCount).
inline constexpr int kMessageCount = 16;
constexpr int messageIndex(std::uint32_t id) {
  switch (id) {
    case kIdSync: return 9;
    case kIdHostCommand: return 0;
    case kIdTwistLinear: return 1;
    case kIdTwistAngular: return 2;
    case kIdFeatureCorner0 + 0: return 3;
    case kIdFeatureCorner0 + 1: return 4;
    case kIdFeatureCorner0 + 2: return 5;
    case kIdFeatureCorner0 + 3: return 6;
    case kIdStatus: return 7;
    case kIdRejectCounters: return 8;
    case kIdSyncAuth: return 10;
    case kIdHostCommandAuth: return 11;
    case kIdHostSession: return 12;
    case kIdTwistAuth: return 13;
    case kIdFeatureAuth: return 14;
    case kIdFirmwareSession: return 15;
    default: return -1;
  }
}

// ---------------------------------------------------------------------------------------------
// E2E protection (AUTOSAR E2E Profile 1 style): byte 0 = CRC, bits 8–11 = alive counter.

// The data ID is mixed into the CRC so that a frame replayed under another ID fails its CRC.
inline constexpr std::uint16_t kDataIdBase = 0x4000;
constexpr std::uint16_t dataIdOf(std::uint32_t id) { return static_cast<std::uint16_t>(kDataIdBase + id); }

inline constexpr std::uint8_t kCounterModulo = 15;   // alive counters run 0..14
inline constexpr std::uint8_t kCounterInvalid = 15;  // never sent; received → out_of_range
inline constexpr std::uint8_t kMaxCounterDelta = 3;  // accepts up to 2 lost frames in a row

// CRC-8 SAE J1850 over data ID low byte, data ID high byte, data bytes 1..7 (byte 0 is the CRC).
constexpr std::uint8_t crcOf(const CanFrame& frame) {
  const std::uint16_t data_id = dataIdOf(frame.id);
  const std::uint8_t id_bytes[2] = {static_cast<std::uint8_t>(data_id & 0xFFu),
                                    static_cast<std::uint8_t>(data_id >> 8)};
  std::uint8_t crc = crc8J1850Update(kCrc8Init, id_bytes, 2);
  crc = crc8J1850Update(crc, &frame.data[1], 7);
  return static_cast<std::uint8_t>(crc ^ kCrc8XorOut);
}

constexpr std::uint8_t counterOf(const CanFrame& frame) { return frame.data[1] & 0x0Fu; }

// Writes the alive counter (bits 8–11, low 4 bits of `counter`) and then the CRC (byte 0).
// Call it last, once the payload is complete; bits 12–15 are left as they are.
constexpr void protect(CanFrame& frame, std::uint8_t counter) {
  frame.data[1] = static_cast<std::uint8_t>((frame.data[1] & 0xF0u) | (counter & 0x0Fu));
  frame.data[0] = crcOf(frame);
}

// Sender side: one alive counter per transmitted ID, starting at 0, incremented modulo 15.
class E2eSender {
 public:
  // Counter for the next frame with `id`, then advances it. `id` must be an ilvs ID (assert).
  std::uint8_t next(std::uint32_t id) {
    const int index = messageIndex(id);
    assert(index >= 0 && "E2eSender: not an ilvs CAN ID");
    if (index < 0) return 0;
    const std::uint8_t counter = next_[index];
    next_[index] = static_cast<std::uint8_t>(counter + 1u < kCounterModulo ? counter + 1u : 0u);  // 0..14
    return counter;
  }

 private:
  std::uint8_t next_[kMessageCount] = {};
};

// Receiver side, per ID: the last accepted counter. Owned by the receiver, updated by the caller.
struct CounterState {
  bool seen = false;      // no frame of this ID accepted yet
  std::uint8_t last = 0;  // last accepted (or resynchronised) counter
};

enum class CounterVerdict : std::uint8_t {
  kAccept,    // first frame of the ID, or 1..kMaxCounterDelta ahead
  kRepeated,  // delta 0: the same frame again
  kJumped,    // too far ahead (or behind): reject, but resynchronise on it
  kInvalid,   // counter value 15
};

// The alive-counter rule, as a pure function of the last state (the caller commits or resyncs).
constexpr CounterVerdict checkCounter(const CounterState& state, std::uint8_t counter) {
  if (counter >= kCounterModulo) return CounterVerdict::kInvalid;
  if (!state.seen) return CounterVerdict::kAccept;
  // (counter − last) mod 15: both are 0..14 (a stored counter passed the check above), so one
  // conditional add replaces the division.
  int delta = counter - state.last;
  if (delta < 0) delta += kCounterModulo;
  if (delta == 0) return CounterVerdict::kRepeated;
  if (delta <= kMaxCounterDelta) return CounterVerdict::kAccept;
  return CounterVerdict::kJumped;
}

// ---------------------------------------------------------------------------------------------
// Quantization. Encoders use these; hosts and tests use them to compute expected values.

inline constexpr double kPxPerLsb = 1.0 / 32.0;           // corner u, v [px]
inline constexpr std::uint16_t kPxRawMax = 0xFFFF;        // 2047.96875 px
inline constexpr double kTwistPerLsb = 1e-4;              // [m/s] or [rad/s]
inline constexpr std::int16_t kTwistRawMax = 32767;       // ±3.2767 m/s, rad/s
inline constexpr std::int16_t kTwistRawInvalid = -32768;  // reserved, never a value
inline constexpr std::uint16_t kCameraTimeModulo_ms = kCameraClockModulo_ms;  // 12-bit camera time on the bus
inline constexpr std::uint8_t kTwistPairSequenceModulo = 16; // 4-bit pair sequence
inline constexpr std::uint8_t kSequenceNewerWindow = 127;    // seq newer if (seq − last) mod 256 ∈ 1..127
inline constexpr std::uint16_t kDefaultImageWidth_px = 1920;
inline constexpr std::uint16_t kDefaultImageHeight_px = 1080;

// Enum ranges as carried on the bus (values above are out_of_range).
// (kControllerStateCount, kStopReasonCount and kCompensationModeCount come from types.hpp; the
// Status frame's 2-bit mode field holds every CompensationMode 0..3, HostCommand's byte rejects 4..255.)
inline constexpr std::uint8_t kFaultBitsMask = 0xFF;  // bits 0–7 assigned (fault_bits::*)

// Pixel coordinate → raw u16: nearest 1/32 px, clamped to 0..kPxRawMax. NaN → kPxRawMax (outside
// any image narrower than 2048 px, so the receiver rejects it).
constexpr std::uint16_t quantizePx(float value_px) {
  if (value_px != value_px) return kPxRawMax;
  const double lsb = static_cast<double>(value_px) / kPxPerLsb;
  if (lsb <= 0.0) return 0;
  if (lsb >= static_cast<double>(kPxRawMax)) return kPxRawMax;
  return static_cast<std::uint16_t>(lsb + 0.5);
}
// raw / 32 in float: exact (16 significant bits, a power-of-two scale), so the same value as in double.
constexpr float pxFromRaw(std::uint16_t raw) { return static_cast<float>(raw) * static_cast<float>(kPxPerLsb); }

// Twist component [m/s or rad/s] → raw i16: nearest 1e-4, clamped to ±kTwistRawMax.
// NaN → kTwistRawInvalid (the receiver rejects the frame as out_of_range).
constexpr std::int16_t quantizeTwist(float value) {
  if (value != value) return kTwistRawInvalid;
  const double lsb = static_cast<double>(value) / kTwistPerLsb;
  if (lsb >= kTwistRawMax) return kTwistRawMax;
  if (lsb <= -kTwistRawMax) return static_cast<std::int16_t>(-kTwistRawMax);
  return static_cast<std::int16_t>(lsb >= 0.0 ? static_cast<int>(lsb + 0.5) : -static_cast<int>(-lsb + 0.5));
}
constexpr float twistFromRaw(std::int16_t raw) { return static_cast<float>(raw * kTwistPerLsb); }

// ---------------------------------------------------------------------------------------------
// Encoders (sender side). Each takes the sender's counters and returns protected frames.

// 4 frames, corner i at featureCornerId(i); camera_time_ms is sent modulo 4096.
std::array<CanFrame, kCorners> encodeFeatureSet(const FeatureSet& set, E2eSender& tx);

// 2 frames {TwistLinear, TwistAngular}; twist = (vx vy vz ωx ωy ωz) [m/s, rad/s];
// the low 4 bits of pair_sequence tag both frames of one command.
std::array<CanFrame, 2> encodeTwist(const float (&twist)[kTwistDim], std::uint8_t pair_sequence, E2eSender& tx);
// The same two frames written to out[0] and out[1] (a transmit buffer with room for both).
void encodeTwist(const float (&twist)[kTwistDim], std::uint8_t pair_sequence, E2eSender& tx, CanFrame* out);

template <typename T>
std::array<CanFrame, 2> encodeTwist(const TwistT<T>& twist, std::uint8_t pair_sequence, E2eSender& tx) {
  const float values[kTwistDim] = {static_cast<float>(twist(0)), static_cast<float>(twist(1)),
                                   static_cast<float>(twist(2)), static_cast<float>(twist(3)),
                                   static_cast<float>(twist(4)), static_cast<float>(twist(5))};
  return encodeTwist(values, pair_sequence, tx);
}
template <typename T>
void encodeTwist(const TwistT<T>& twist, std::uint8_t pair_sequence, E2eSender& tx, CanFrame* out) {
  const float values[kTwistDim] = {static_cast<float>(twist(0)), static_cast<float>(twist(1)),
                                   static_cast<float>(twist(2)), static_cast<float>(twist(3)),
                                   static_cast<float>(twist(4)), static_cast<float>(twist(5))};
  encodeTwist(values, pair_sequence, tx, out);
}

// rejected_frames is sent modulo 2^16, overruns modulo 2^8, fault bits masked with kFaultBitsMask;
// bit 36 says whether the link runs authenticated.
CanFrame encodeStatus(const ControllerStatus& status, E2eSender& tx);

// Each counter is sent modulo 2^8 (unauthenticated modulo 2^4, bits 12–15); broken_set = incomplete_set + mixed_set.
CanFrame encodeRejectCounters(const RejectCounters& counters, E2eSender& tx);

CanFrame encodeHostCommand(const HostCommand& command, E2eSender& tx);

// Sync: one control step of a bus-synchronous controller at host_time_us (sent modulo 2^32).
CanFrame encodeSync(std::uint32_t host_time_us, E2eSender& tx);

// ---------------------------------------------------------------------------------------------
// Receivers. Check order for every frame (docs/protocol.md, "Receiver rules"):
// ID ours → DLC == 8 → CRC → alive counter → field ranges and reserved bits → content rules.
//
// Authenticated mode (authenticateWith(auth)): the authenticator and Session frames are ours too;
// the data of each authenticated group is held, not used, until its authenticator verifies (a
// content rule: a failed or missing one counts `unauthenticated`). The alive counter of the
// authenticated messages is not judged there: their freshness does its work, and a frame that
// nobody authenticated must not be able to move a counter and push the genuine frame out.

enum class FrameCheck : std::uint8_t {
  kOk,          // frame accepted (set/pair rules may still have dropped its content, see counters)
  kNotOurs,     // foreign ID: ignored, not counted
  kWrongDlc,    // RejectCounters::wrong_dlc
  kBadCrc,      // RejectCounters::bad_crc
  kBadCounter,  // RejectCounters::bad_counter (repeated or jumped)
  kOutOfRange,  // RejectCounters::out_of_range (counter 15, a field or a reserved bit)
};

// What one accepted frame produced on the firmware side. accept() resets the flags, not the
// payloads: a payload is meaningful only under its flag (resetting the feature set for every frame
// would cost more than the decoding), and is written only when its flag is set, so `features`
// keeps the last set emitted into this event until a newer one is. The flags side by side: one
// word to reset.
struct RxEvent {
  bool has_features = false;  // a complete, newer feature set (corners decoded to px)
  bool has_command = false;
  bool has_sync = false;
  bool announce_session = false;  // authenticated: a host Session frame, to be answered with the node's own
  FeatureSet features{};
  HostCommand command{};
  std::uint32_t sync_time_us = 0;  // the host's step time, modulo 2^32
};

// Firmware-side receiver: Sync, HostCommand and FeatureCorner0..3.
// Real-time safe; call accept() from the loop or the CAN interrupt, never from both.
class ControllerRx {
 public:
  // Corners with u ≥ width or v ≥ height are out_of_range.
  explicit ControllerRx(std::uint16_t image_width_px = kDefaultImageWidth_px,
                        std::uint16_t image_height_px = kDefaultImageHeight_px);

  // Checks and decodes one received frame; `out` is overwritten.
  FrameCheck accept(const CanFrame& frame, RxEvent& out);

  const RejectCounters& rejects() const { return rejects_; }

  // Authenticated mode from now on, with `auth` (the node's; it outlives the receiver's use of it).
  // nullptr: unauthenticated.
  void authenticateWith(SessionAuth* auth) { auth_ = auth; }

  // The next complete set is emitted whatever its sequence, as the first one is. The node calls
  // it once its features are stale: the stream they belonged to has ended (a restarted host
  // starts again at sequence 0), and there is no newer set left to protect from an older one.
  void restartFeatureStream() { emitted_any_ = false; }

 private:
  // The feature set being assembled: one sequence at a time.
  struct PendingSet {
    bool active = false;    // a sequence is pending (partially filled or poisoned)
    bool poisoned = false;  // mixed or duplicate corner seen: drop the rest of this sequence
    bool first = false;     // begun by the receiver's first corner frame: may lack corners sent before it listened
    std::uint8_t sequence = 0;
    std::uint16_t camera_time_ms = 0;
    std::uint8_t mask = 0;  // bit i: corner i present
    std::uint16_t raw_px[kFeatureDim] = {};
  };

  void assembleCorner(int corner, std::uint8_t sequence, std::uint16_t camera_time_ms,
                      std::uint16_t u_raw, std::uint16_t v_raw, RxEvent& out);
  void emitSet(const PendingSet& set, RxEvent& out);  // the stale-set rule, then out.features
  void acceptAuthenticator(const CanFrame& frame, RxEvent& out);

  // Authenticated mode: the newest data of each group, waiting for its authenticator. Each held
  // item is counted once if it never verifies: at a failed authenticator (`*_counted`), or when
  // newer data replaces it.
  SessionAuth* auth_ = nullptr;
  bool held_set_valid_ = false, held_set_counted_ = false;
  PendingSet held_set_{};
  bool held_command_valid_ = false, held_command_counted_ = false;
  HostCommand held_command_{};
  bool held_sync_valid_ = false, held_sync_counted_ = false;
  std::uint32_t held_sync_us_ = 0;

  std::uint32_t u_limit_raw_;  // image width in 1/32 px
  std::uint32_t v_limit_raw_;
  CounterState counters_[kMessageCount] = {};
  PendingSet pending_{};
  bool any_corner_ = false;  // a corner frame was accepted since construction
  bool emitted_any_ = false;
  std::uint8_t last_emitted_sequence_ = 0;
  RejectCounters rejects_{};
};

// RejectCounters as the controller reports them on the bus (each modulo 2^8).
struct BusRejectCounters {
  std::uint8_t wrong_dlc = 0;
  std::uint8_t bad_crc = 0;
  std::uint8_t bad_counter = 0;
  std::uint8_t broken_set = 0;  // incomplete_set + mixed_set
  std::uint8_t stale_set = 0;
  std::uint8_t out_of_range = 0;
  std::uint8_t unauthenticated = 0;  // modulo 2^4
};

// What one frame produced on the host side.
struct HostRxEvent {
  bool has_twist = false;  // both halves of one pair sequence arrived
  std::uint8_t twist_pair_sequence = 0;
  float twist[kTwistDim] = {};  // (vx vy vz ωx ωy ωz) [m/s, rad/s], decoded
  bool has_status = false;
  ControllerStatus status{};  // rejected_frames modulo 2^16, overruns modulo 2^8, as on the bus
  bool has_controller_rejects = false;
  BusRejectCounters controller_rejects{};
  bool has_session = false;        // authenticated: a firmware Session frame arrived
  bool announce_session = false;   // authenticated: announce this node's nonce now (a new firmware nonce, or a redraw)
};

// Host-side receiver: TwistLinear/TwistAngular, Status, RejectCounters.
// A twist half that cannot complete the pending pair (other pair sequence, or the same half again)
// abandons it (incomplete_set) and starts another pair; the receiver's first pair is abandoned
// uncounted (it may have begun before the receiver listened).
class HostRx {
 public:
  FrameCheck accept(const CanFrame& frame, HostRxEvent& out);
  const RejectCounters& rejects() const { return rejects_; }
  // As ControllerRx::authenticateWith.
  void authenticateWith(SessionAuth* auth) { auth_ = auth; }

 private:
  SessionAuth* auth_ = nullptr;
  bool held_pair_valid_ = false, held_pair_counted_ = false;
  std::int16_t held_raw_[kTwistDim] = {};
  std::uint8_t held_sequence_ = 0;
  CounterState counters_[kMessageCount] = {};
  std::uint8_t pending_halves_ = 0;  // bit 0 linear, bit 1 angular
  std::uint8_t pending_sequence_ = 0;
  bool pending_is_first_ = false;  // the pending pair began with the receiver's first twist frame
  bool any_twist_ = false;
  std::int16_t pending_raw_[kTwistDim] = {};
  RejectCounters rejects_{};
};

}  // namespace ilvs::can
