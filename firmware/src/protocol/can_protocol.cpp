// The ilvs CAN protocol: encoders, field decoders and the two receivers (see can_protocol.hpp).
#include "ilvs/protocol/can_protocol.hpp"

#include <cassert>

#include "ilvs/protocol/authentication.hpp"

namespace ilvs::can {
namespace {

constexpr std::uint8_t kAllCorners = (1u << kCorners) - 1u;
constexpr std::uint8_t kLinearHalf = 1u << 0;
constexpr std::uint8_t kAngularHalf = 1u << 1;

CanFrame emptyFrame(std::uint32_t id) {
  CanFrame frame{};
  frame.id = id;
  frame.dlc = kDlc;
  return frame;
}

void putU16(CanFrame& frame, int at, std::uint16_t value) {
  frame.data[at] = static_cast<std::uint8_t>(value & 0xFFu);
  frame.data[at + 1] = static_cast<std::uint8_t>(value >> 8);
}
void putI16(CanFrame& frame, int at, std::int16_t value) { putU16(frame, at, static_cast<std::uint16_t>(value)); }

std::uint16_t getU16(const CanFrame& frame, int at) {
  return static_cast<std::uint16_t>(frame.data[at] | (frame.data[at + 1] << 8));
}
std::int16_t getI16(const CanFrame& frame, int at) { return static_cast<std::int16_t>(getU16(frame, at)); }

// High nibble of byte 1 (bits 12–15): the 4-bit field beside the alive counter.
std::uint8_t highNibble(const CanFrame& frame) { return static_cast<std::uint8_t>(frame.data[1] >> 4); }

bool zeroBytes(const CanFrame& frame, int first, int end) {
  for (int i = first; i < end; ++i) {
    if (frame.data[i] != 0) return false;
  }
  return true;
}

// ---- Field decoders: step 5 of the receive order (field ranges and reserved bits). ----

FrameCheck decodeHostCommand(const CanFrame& frame, HostCommand& out) {
  const std::uint8_t request = highNibble(frame);
  const std::uint8_t mode = frame.data[2];
  bool valid = true;
  valid = valid && (request < kHostRequestCount);    // bits 12–15: HostRequest 0..3
  valid = valid && (mode < kCompensationModeCount);  // bits 16–23: CompensationMode 0..4
  valid = valid && zeroBytes(frame, 3, 8);           // bytes 3..7: reserved, 0
  out.request = static_cast<HostRequest>(request);
  out.mode = static_cast<CompensationMode>(mode);
  return valid ? FrameCheck::kOk : FrameCheck::kOutOfRange;
}

FrameCheck decodeSync(const CanFrame& frame, std::uint32_t& time_us) {
  time_us = static_cast<std::uint32_t>(frame.data[2]) | (static_cast<std::uint32_t>(frame.data[3]) << 8) |
            (static_cast<std::uint32_t>(frame.data[4]) << 16) | (static_cast<std::uint32_t>(frame.data[5]) << 24);
  bool valid = true;
  valid = valid && (highNibble(frame) == 0);  // bits 12–15: reserved, 0
  valid = valid && zeroBytes(frame, 6, 8);    // bytes 6..7: reserved, 0
  return valid ? FrameCheck::kOk : FrameCheck::kOutOfRange;
}

struct Corner {
  std::uint16_t camera_time_ms;
  std::uint8_t sequence;
  std::uint16_t u_raw;
  std::uint16_t v_raw;
};

FrameCheck decodeCorner(const CanFrame& frame, std::uint32_t u_limit_raw, std::uint32_t v_limit_raw, Corner& out) {
  out.camera_time_ms = static_cast<std::uint16_t>(highNibble(frame) | (frame.data[2] << 4));  // bits 12–23
  out.sequence = frame.data[3];                                                             // bits 24–31
  out.u_raw = getU16(frame, 4);                                                             // bits 32–47
  out.v_raw = getU16(frame, 6);                                                             // bits 48–63
  bool valid = true;
  valid = valid && (out.u_raw < u_limit_raw);  // u inside the image: u < width
  valid = valid && (out.v_raw < v_limit_raw);  // v inside the image: v < height
  return valid ? FrameCheck::kOk : FrameCheck::kOutOfRange;
}

struct TwistHalf {
  std::uint8_t pair_sequence;
  std::int16_t raw[3];
};

FrameCheck decodeTwistHalf(const CanFrame& frame, TwistHalf& out) {
  out.pair_sequence = highNibble(frame);  // bits 12–15, any value 0..15
  bool valid = true;
  for (int k = 0; k < 3; ++k) {
    out.raw[k] = getI16(frame, 2 + 2 * k);              // bytes 2–3, 4–5, 6–7
    valid = valid && (out.raw[k] != kTwistRawInvalid);  // −32768 is reserved invalid
  }
  return valid ? FrameCheck::kOk : FrameCheck::kOutOfRange;
}

static_assert(kCompensationModeCount <= 8, "the Status frame's mode field is 3 bits wide");

FrameCheck decodeStatus(const CanFrame& frame, ControllerStatus& out) {
  const std::uint8_t state = highNibble(frame);
  const std::uint8_t reason = frame.data[2];
  const std::uint8_t faults = frame.data[3];
  const std::uint8_t mode = frame.data[4] & 0x07u;
  bool valid = true;
  valid = valid && (state < kControllerStateCount);    // bits 12–15: ControllerState 0..3
  valid = valid && (reason < kStopReasonCount);        // byte 2: StopReason 0..8
  valid = valid && ((faults & ~kFaultBitsMask) == 0);  // byte 3: fault bits 0–7
  valid = valid && (mode < kCompensationModeCount);    // bits 32–34: CompensationMode 0..4, 5..7 rejected
  valid = valid && ((frame.data[4] & 0xE0u) == 0);     // bits 37–39: reserved, 0
  out.state = static_cast<ControllerState>(state);
  out.reason = static_cast<StopReason>(reason);
  out.fault_bits = faults;
  out.mode = static_cast<CompensationMode>(mode);
  out.enabled = (frame.data[4] & 0x08u) != 0;  // bit 35
  out.authenticated = (frame.data[4] & 0x10u) != 0;  // bit 36
  out.rejected_frames = getU16(frame, 5);      // bytes 5–6, wraps
  out.overruns = frame.data[7];                // byte 7, wraps
  return valid ? FrameCheck::kOk : FrameCheck::kOutOfRange;
}

FrameCheck decodeRejectCounters(const CanFrame& frame, BusRejectCounters& out) {
  out.wrong_dlc = frame.data[2];
  out.bad_crc = frame.data[3];
  out.bad_counter = frame.data[4];
  out.broken_set = frame.data[5];
  out.stale_set = frame.data[6];
  out.out_of_range = frame.data[7];
  out.unauthenticated = highNibble(frame);  // bits 12–15, modulo 16
  return FrameCheck::kOk;
}

// Authenticator frames: bits 12–15 reserved 0; bytes 2–7 are read by SessionAuth::verify.
FrameCheck decodeAuthenticator(const CanFrame& frame) {
  return highNibble(frame) == 0 ? FrameCheck::kOk : FrameCheck::kOutOfRange;
}

FrameCheck decodeSession(const CanFrame& frame, SessionAnnouncement& out) {
  out.boot = (frame.data[1] & 0x10u) != 0;  // bit 12
  out.nonce = 0;
  for (int i = 0; i < 6; ++i) out.nonce |= static_cast<std::uint64_t>(frame.data[2 + i]) << (8 * i);  // bytes 2–7
  return (frame.data[1] & 0xE0u) == 0 ? FrameCheck::kOk : FrameCheck::kOutOfRange;  // bits 13–15: reserved, 0
}

constexpr bool isCornerId(std::uint32_t id) { return id >= kIdFeatureCorner0 && id < featureCornerId(kCorners); }

// Authenticated mode: the messages whose alive counter is not judged. For the authenticated
// groups their freshness does its work; a Session frame is not authenticated, and a repeated one
// changes nothing, while the first of a restarted peer (its counter starting again at 0) must not be
// lost to the counter rule.
constexpr bool skipsAliveCounter(std::uint32_t id) {
  return id == kIdSync || id == kIdHostCommand || isCornerId(id) || id == kIdTwistLinear || id == kIdTwistAngular ||
         id == kIdSyncAuth || id == kIdHostCommandAuth || id == kIdFeatureAuth || id == kIdTwistAuth ||
         id == kIdHostSession || id == kIdFirmwareSession;
}
// The firmware receives nothing else: ControllerRx judges the counter exactly when unauthenticated.
constexpr bool firmwareRxSkipsAliveCounter() {
  for (std::uint32_t id : kFirmwareRxIds) {
    if (!skipsAliveCounter(id)) return false;
  }
  return true;
}
static_assert(firmwareRxSkipsAliveCounter(), "ControllerRx::accept relies on it");
// The host receives two unauthenticated messages: their counters are judged either way.
static_assert(!skipsAliveCounter(kIdStatus) && !skipsAliveCounter(kIdRejectCounters), "HostRx::accept relies on it");

// ---- Steps 2–4 of the receive order, shared by both receivers. ----

// The CRC register after a message's two data-ID bytes (crcOf's first two steps), per message
// index: a receiver knows the index, and starts from there.
constexpr std::array<std::uint8_t, kMessageCount> makeCrcSeeds() {
  std::array<std::uint8_t, kMessageCount> seeds{};
  auto seed = [&seeds](std::uint32_t id) {
    const std::uint16_t data_id = dataIdOf(id);
    const std::uint8_t id_bytes[2] = {static_cast<std::uint8_t>(data_id & 0xFFu), static_cast<std::uint8_t>(data_id >> 8)};
    seeds[static_cast<std::size_t>(messageIndex(id))] = crc8J1850Update(kCrc8Init, id_bytes, 2);
  };
  for (std::uint32_t id : kFirmwareRxIds) seed(id);
  for (std::uint32_t id : kHostRxIds) seed(id);
  return seeds;
}
constexpr std::array<std::uint8_t, kMessageCount> kCrcSeeds = makeCrcSeeds();
static_assert(sizeof(kFirmwareRxIds) / sizeof(kFirmwareRxIds[0]) + sizeof(kHostRxIds) / sizeof(kHostRxIds[0]) ==
                  static_cast<std::size_t>(kMessageCount),
              "every message is received by one side: each index has its seed");

// crcOf(frame) for the message at `index` (frame.id's).
constexpr std::uint8_t crcAt(const CanFrame& frame, int index) {
  return static_cast<std::uint8_t>(crc8J1850Update(kCrcSeeds[static_cast<std::size_t>(index)], &frame.data[1], 7) ^
                                   kCrc8XorOut);
}
// (Each list in its own loop: comparing the two arrays' addresses is no constant expression under
// GCC's -fsanitize=undefined.)
constexpr bool crcAtIsCrcOf(std::uint32_t id) {
  const CanFrame frame{id, kDlc, {0, 0x5A, 0x01, 0x80, 0xFF, 0x33, 0xC4, 0x0E}};
  return crcAt(frame, messageIndex(id)) == crcOf(frame);
}
constexpr bool crcAtIsCrcOf() {
  for (std::uint32_t id : kFirmwareRxIds) {
    if (!crcAtIsCrcOf(id)) return false;
  }
  for (std::uint32_t id : kHostRxIds) {
    if (!crcAtIsCrcOf(id)) return false;
  }
  return true;
}
static_assert(crcAtIsCrcOf(), "a seeded CRC is the frame's CRC");

// DLC, CRC and alive counter for the message at `index` (frame.id's). A jumped counter
// resynchronises `state` here; an accepted one is committed by the caller only once the fields are
// valid too. Without `judge_counter` (the authenticated messages of an authenticated link) only the
// never-sent value 15 is rejected.
FrameCheck checkE2e(const CanFrame& frame, int index, CounterState& state, bool judge_counter = true) {
  // 2. Every ilvs message is exactly 8 bytes.
  if (frame.dlc != kDlc) return FrameCheck::kWrongDlc;
  // 3. CRC over data ID and bytes 1..7: a corrupted frame, or one sent under another ID.
  if (frame.data[0] != crcAt(frame, index)) return FrameCheck::kBadCrc;
  if (!judge_counter) return counterOf(frame) < kCounterModulo ? FrameCheck::kOk : FrameCheck::kOutOfRange;
  // 4. Alive counter, judged only on frames whose CRC is good.
  switch (checkCounter(state, counterOf(frame))) {
    case CounterVerdict::kAccept:
      return FrameCheck::kOk;
    case CounterVerdict::kRepeated:  // the same frame again
      return FrameCheck::kBadCounter;
    case CounterVerdict::kJumped:  // lost too many: resync so the next consecutive frame is accepted
      state.seen = true;
      state.last = counterOf(frame);
      return FrameCheck::kBadCounter;
    case CounterVerdict::kInvalid:  // 15 is never sent
      return FrameCheck::kOutOfRange;
  }
  return FrameCheck::kBadCounter;
}

void commitCounter(CounterState& state, std::uint8_t counter) {
  state.seen = true;
  state.last = counter;
}

// Authenticated: new data of a group takes the hold. What it replaces never verified: counted,
// unless its failed authenticator counted it already.
void replaceHeld(bool& valid, bool& counted, RejectCounters& rejects) {
  if (valid && !counted) ++rejects.unauthenticated;
  valid = true;
  counted = false;
}

FrameCheck countReject(FrameCheck check, RejectCounters& rejects) {
  switch (check) {
    case FrameCheck::kWrongDlc: ++rejects.wrong_dlc; break;
    case FrameCheck::kBadCrc: ++rejects.bad_crc; break;
    case FrameCheck::kBadCounter: ++rejects.bad_counter; break;
    case FrameCheck::kOutOfRange: ++rejects.out_of_range; break;
    case FrameCheck::kOk:
    case FrameCheck::kNotOurs: break;
  }
  return check;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Sender

// E2eSender::next is inline (can_protocol.hpp): with a constant ID its index folds.

std::array<CanFrame, kCorners> encodeFeatureSet(const FeatureSet& set, E2eSender& tx) {
  std::array<CanFrame, kCorners> frames{};
  const std::uint16_t time_ms = static_cast<std::uint16_t>(set.camera_time_ms % kCameraTimeModulo_ms);
  for (int i = 0; i < kCorners; ++i) {
    CanFrame& frame = frames[static_cast<std::size_t>(i)];
    frame = emptyFrame(featureCornerId(i));
    frame.data[1] = static_cast<std::uint8_t>((time_ms & 0x0Fu) << 4);  // camera time bits 0–3
    frame.data[2] = static_cast<std::uint8_t>(time_ms >> 4);            // camera time bits 4–11
    frame.data[3] = set.sequence;
    putU16(frame, 4, quantizePx(set.corners_px[2 * i]));
    putU16(frame, 6, quantizePx(set.corners_px[2 * i + 1]));
    protect(frame, tx.next(frame.id));
  }
  return frames;
}

namespace {
// One half of a twist pair, inlined with its ID a constant: its message index and the data-ID
// bytes of its CRC fold at compile time.
inline __attribute__((always_inline)) void encodeTwistHalf(CanFrame& frame, std::uint32_t id, std::uint8_t pair_sequence,
                                                           const float* values, E2eSender& tx) {
  frame.id = id;
  frame.dlc = kDlc;  // data[0] is the CRC: protect() writes it
  frame.data[1] = static_cast<std::uint8_t>((pair_sequence & 0x0Fu) << 4);
  for (int k = 0; k < 3; ++k) putI16(frame, 2 + 2 * k, quantizeTwist(values[k]));
  protect(frame, tx.next(id));
}
}  // namespace

void encodeTwist(const float (&twist)[kTwistDim], std::uint8_t pair_sequence, E2eSender& tx, CanFrame* out) {
  encodeTwistHalf(out[0], kIdTwistLinear, pair_sequence, &twist[0], tx);
  encodeTwistHalf(out[1], kIdTwistAngular, pair_sequence, &twist[3], tx);
}

std::array<CanFrame, 2> encodeTwist(const float (&twist)[kTwistDim], std::uint8_t pair_sequence, E2eSender& tx) {
  std::array<CanFrame, 2> frames{};
  encodeTwist(twist, pair_sequence, tx, frames.data());
  return frames;
}

CanFrame encodeStatus(const ControllerStatus& status, E2eSender& tx) {
  CanFrame frame = emptyFrame(kIdStatus);
  frame.data[1] = static_cast<std::uint8_t>((static_cast<std::uint8_t>(status.state) & 0x0Fu) << 4);
  frame.data[2] = static_cast<std::uint8_t>(status.reason);
  frame.data[3] = static_cast<std::uint8_t>(status.fault_bits & kFaultBitsMask);
  frame.data[4] = static_cast<std::uint8_t>((static_cast<std::uint8_t>(status.mode) & 0x07u) |
                                            (status.enabled ? 0x08u : 0x00u) | (status.authenticated ? 0x10u : 0x00u));
  putU16(frame, 5, static_cast<std::uint16_t>(status.rejected_frames & 0xFFFFu));
  frame.data[7] = static_cast<std::uint8_t>(status.overruns & 0xFFu);
  protect(frame, tx.next(frame.id));
  return frame;
}

CanFrame encodeRejectCounters(const RejectCounters& counters, E2eSender& tx) {
  CanFrame frame = emptyFrame(kIdRejectCounters);
  frame.data[1] = static_cast<std::uint8_t>((counters.unauthenticated & 0x0Fu) << 4);
  frame.data[2] = static_cast<std::uint8_t>(counters.wrong_dlc & 0xFFu);
  frame.data[3] = static_cast<std::uint8_t>(counters.bad_crc & 0xFFu);
  frame.data[4] = static_cast<std::uint8_t>(counters.bad_counter & 0xFFu);
  frame.data[5] = static_cast<std::uint8_t>((counters.incomplete_set + counters.mixed_set) & 0xFFu);
  frame.data[6] = static_cast<std::uint8_t>(counters.stale_set & 0xFFu);
  frame.data[7] = static_cast<std::uint8_t>(counters.out_of_range & 0xFFu);
  protect(frame, tx.next(frame.id));
  return frame;
}

CanFrame encodeHostCommand(const HostCommand& command, E2eSender& tx) {
  CanFrame frame = emptyFrame(kIdHostCommand);
  frame.data[1] = static_cast<std::uint8_t>((static_cast<std::uint8_t>(command.request) & 0x0Fu) << 4);
  frame.data[2] = static_cast<std::uint8_t>(command.mode);
  protect(frame, tx.next(frame.id));
  return frame;
}

CanFrame encodeSync(std::uint32_t host_time_us, E2eSender& tx) {
  CanFrame frame = emptyFrame(kIdSync);
  for (int i = 0; i < 4; ++i) frame.data[2 + i] = static_cast<std::uint8_t>(host_time_us >> (8 * i));
  protect(frame, tx.next(frame.id));
  return frame;
}

CanFrame encodeSession(std::uint32_t id, const SessionAnnouncement& announcement, E2eSender& tx) {
  CanFrame frame = emptyFrame(id);
  frame.data[1] = announcement.boot ? 0x10u : 0x00u;
  for (int i = 0; i < 6; ++i) frame.data[2 + i] = static_cast<std::uint8_t>(announcement.nonce >> (8 * i));
  protect(frame, tx.next(frame.id));
  return frame;
}

bool encodeAuthenticator(AuthGroup group, const std::uint8_t* fields, std::size_t length, SessionAuth& auth,
                         E2eSender& tx, CanFrame& out) {
  CanFrame frame = emptyFrame(authenticatorIdOf(group));
  if (!auth.sign(group, fields, length, frame)) return false;
  protect(frame, tx.next(frame.id));
  out = frame;
  return true;
}

bool encodeAuthenticator(AuthGroup group, MacInput& input, SessionAuth& auth, E2eSender& tx, CanFrame& out) {
  CanFrame frame = emptyFrame(authenticatorIdOf(group));
  if (!auth.signPrepared(group, input, frame)) return false;
  protect(frame, tx.next(frame.id));
  out = frame;
  return true;
}

std::size_t encodeFeatureSetAuthenticated(const FeatureSet& set, E2eSender& tx, SessionAuth& auth,
                                          CanFrame (&out)[kCorners + 1]) {
  if (!auth.canSend()) return 0;
  const std::array<CanFrame, kCorners> corners = encodeFeatureSet(set, tx);
  std::uint16_t raw_px[kFeatureDim];
  for (int i = 0; i < kCorners; ++i) {
    out[i] = corners[static_cast<std::size_t>(i)];
    raw_px[2 * i] = getU16(out[i], 4);
    raw_px[2 * i + 1] = getU16(out[i], 6);
  }
  const auto time_ms = static_cast<std::uint16_t>(highNibble(out[0]) | (out[0].data[2] << 4));
  std::uint8_t fields[kMaxAuthFieldBytes];
  const std::size_t length = featureSetAuthFields(out[0].data[3], time_ms, raw_px, fields);
  return encodeAuthenticator(AuthGroup::kFeatureSet, fields, length, auth, tx, out[kCorners]) ? kCorners + 1 : 0;
}

std::size_t encodeHostCommandAuthenticated(const HostCommand& command, E2eSender& tx, SessionAuth& auth,
                                           CanFrame (&out)[2]) {
  if (!auth.canSend()) return 0;
  out[0] = encodeHostCommand(command, tx);
  HostCommand as_sent{};
  if (decodeHostCommand(out[0], as_sent) != FrameCheck::kOk) return 0;  // a mode no receiver takes
  std::uint8_t fields[kMaxAuthFieldBytes];
  return encodeAuthenticator(AuthGroup::kHostCommand, fields, hostCommandAuthFields(as_sent, fields), auth, tx, out[1])
             ? 2
             : 0;
}

std::size_t encodeSyncAuthenticated(std::uint32_t host_time_us, E2eSender& tx, SessionAuth& auth, CanFrame (&out)[2]) {
  if (!auth.canSend()) return 0;
  out[0] = encodeSync(host_time_us, tx);
  std::uint8_t fields[kMaxAuthFieldBytes];
  return encodeAuthenticator(AuthGroup::kSync, fields, syncAuthFields(host_time_us, fields), auth, tx, out[1]) ? 2 : 0;
}

// ---------------------------------------------------------------------------------------------
// Firmware-side receiver

ControllerRx::ControllerRx(std::uint16_t image_width_px, std::uint16_t image_height_px)
    : u_limit_raw_(static_cast<std::uint32_t>(image_width_px) * 32u),
      v_limit_raw_(static_cast<std::uint32_t>(image_height_px) * 32u) {}

namespace {
// What ControllerRx takes a frame for (rule 1), decided once per frame.
enum class FirmwareRx : std::uint8_t { kCorner, kSync, kCommand, kAuthenticator, kSession };
constexpr int kCorner0Index = messageIndex(kIdFeatureCorner0);
static_assert(messageIndex(featureCornerId(1)) == kCorner0Index + 1 && messageIndex(featureCornerId(2)) == kCorner0Index + 2 &&
                  messageIndex(featureCornerId(3)) == kCorner0Index + 3,
              "the corners' message indices are consecutive");
}  // namespace

FrameCheck ControllerRx::accept(const CanFrame& frame, RxEvent& out) {
  out.has_features = false;
  out.has_command = false;
  out.has_sync = false;
  out.announce_session = false;
  const bool authenticated = auth_ != nullptr;
  // 1. Not one of ours: other traffic on the bus is normal, ignore it and count nothing. The
  // authenticator and Session frames are ours only when authenticated. Corners first: four of the
  // five frames of an authenticated feature set.
  const std::uint32_t id = frame.id;
  const std::uint32_t corner = id - kIdFeatureCorner0;
  FirmwareRx kind;
  int index;
  if (corner < static_cast<std::uint32_t>(kCorners)) {
    kind = FirmwareRx::kCorner;
    index = kCorner0Index + static_cast<int>(corner);
  } else if (id == kIdSync) {
    kind = FirmwareRx::kSync;
    index = messageIndex(kIdSync);
  } else if (id == kIdHostCommand) {
    kind = FirmwareRx::kCommand;
    index = messageIndex(kIdHostCommand);
  } else if (!authenticated) {
    return FrameCheck::kNotOurs;
  } else if (id == kIdFeatureAuth || id == kIdSyncAuth || id == kIdHostCommandAuth) {
    kind = FirmwareRx::kAuthenticator;
    index = messageIndex(id);
  } else if (id == kIdHostSession) {
    kind = FirmwareRx::kSession;
    index = messageIndex(kIdHostSession);
  } else {
    return FrameCheck::kNotOurs;
  }
  CounterState& counter = counters_[index];
  // 2.–4. DLC, CRC, alive counter. Authenticated, no message the firmware receives has its alive
  // counter judged (skipsAliveCounter; asserted above).
  FrameCheck check = checkE2e(frame, index, counter, !authenticated);
  if (check != FrameCheck::kOk) return countReject(check, rejects_);
  // 5. Field ranges and reserved bits; then, the frame accepted as a frame, its counter moves
  // (only now); then 6., the content rules. Authenticated: a group's data waits for its
  // authenticator (a newer one replaces it, counted), and only an authentic authenticator releases it.
  switch (kind) {
    case FirmwareRx::kCorner: {
      Corner decoded;
      if (decodeCorner(frame, u_limit_raw_, v_limit_raw_, decoded) != FrameCheck::kOk) {
        return countReject(FrameCheck::kOutOfRange, rejects_);
      }
      commitCounter(counter, counterOf(frame));
      assembleCorner(static_cast<int>(corner), decoded.sequence, decoded.camera_time_ms, decoded.u_raw, decoded.v_raw,
                     out);
      break;
    }
    case FirmwareRx::kSync: {
      std::uint32_t sync_time_us;
      if (decodeSync(frame, sync_time_us) != FrameCheck::kOk) return countReject(FrameCheck::kOutOfRange, rejects_);
      commitCounter(counter, counterOf(frame));
      if (authenticated) {
        replaceHeld(held_sync_valid_, held_sync_counted_, rejects_);
        held_sync_us_ = sync_time_us;
      } else {
        out.has_sync = true;
        out.sync_time_us = sync_time_us;
      }
      break;
    }
    case FirmwareRx::kCommand: {
      HostCommand command;
      if (decodeHostCommand(frame, command) != FrameCheck::kOk) return countReject(FrameCheck::kOutOfRange, rejects_);
      commitCounter(counter, counterOf(frame));
      if (authenticated) {
        replaceHeld(held_command_valid_, held_command_counted_, rejects_);
        held_command_ = command;
      } else {
        out.has_command = true;
        out.command = command;
      }
      break;
    }
    case FirmwareRx::kAuthenticator:
      if (decodeAuthenticator(frame) != FrameCheck::kOk) return countReject(FrameCheck::kOutOfRange, rejects_);
      commitCounter(counter, counterOf(frame));
      acceptAuthenticator(frame, out);
      break;
    case FirmwareRx::kSession: {
      SessionAnnouncement session;
      if (decodeSession(frame, session) != FrameCheck::kOk) return countReject(FrameCheck::kOutOfRange, rejects_);
      commitCounter(counter, counterOf(frame));
      // Every host Session frame is answered: the firmware's own reply may have been lost, and a
      // bus-synchronous node sends nothing else until the host can sign a Sync.
      auth_->onPeerAnnouncement(session);
      out.announce_session = true;
      break;
    }
  }
  return FrameCheck::kOk;
}

void ControllerRx::acceptAuthenticator(const CanFrame& frame, RxEvent& out) {
  // The held data's fields laid out as the MAC input, in place (no copy of them).
  MacInput input;
  AuthGroup group = AuthGroup::kFeatureSet;
  bool held = false;
  bool* counted = &held_set_counted_;
  if (frame.id == kIdFeatureAuth) {
    held = held_set_valid_;
    if (held) featureSetAuthFields(held_set_.sequence, held_set_.camera_time_ms, held_set_.raw_px, input);
  } else if (frame.id == kIdHostCommandAuth) {
    group = AuthGroup::kHostCommand;
    held = held_command_valid_;
    counted = &held_command_counted_;
    if (held) hostCommandAuthFields(held_command_, input);
  } else {
    group = AuthGroup::kSync;
    held = held_sync_valid_;
    counted = &held_sync_counted_;
    if (held) syncAuthFields(held_sync_us_, input);
  }
  // Nothing to authenticate, or a MAC that fails: counted; what is held stays (its own
  // authenticator may still come), counted already.
  const AuthVerdict verdict = held ? auth_->verifyPrepared(group, input, frame) : AuthVerdict::kBadMac;
  if (verdict == AuthVerdict::kStaleSender) out.announce_session = true;  // a new receive session
  if (verdict != AuthVerdict::kAuthentic) {
    if (!held || !*counted) ++rejects_.unauthenticated;
    if (held) *counted = true;
    return;
  }
  if (group == AuthGroup::kFeatureSet) {
    held_set_valid_ = false;
    emitSet(held_set_, out);
  } else if (group == AuthGroup::kHostCommand) {
    held_command_valid_ = false;
    out.has_command = true;
    out.command = held_command_;
  } else {
    held_sync_valid_ = false;
    out.has_sync = true;
    out.sync_time_us = held_sync_us_;
  }
}

void ControllerRx::assembleCorner(int corner, std::uint8_t sequence, std::uint16_t camera_time_ms,
                                  std::uint16_t u_raw, std::uint16_t v_raw, RxEvent& out) {
  const std::uint8_t bit = static_cast<std::uint8_t>(1u << corner);
  if (pending_.active && sequence == pending_.sequence) {
    // The rest of a poisoned sequence is dropped silently (its mixed_set was counted once).
    if (pending_.poisoned) return;
    // Another camera time within one sequence, or a corner twice: the set is mixed; poison it.
    if (camera_time_ms != pending_.camera_time_ms || (pending_.mask & bit) != 0) {
      ++rejects_.mixed_set;
      pending_ = PendingSet{};
      pending_.active = true;
      pending_.poisoned = true;
      pending_.sequence = sequence;
      return;
    }
  } else {
    // Another sequence while a set is partially filled: that set can no longer complete. The
    // receiver's very first set may have begun before it listened: that one is not counted.
    if (pending_.active && !pending_.poisoned && !pending_.first) ++rejects_.incomplete_set;
    // A new pending set (raw_px needs no clearing: the set completes only once each corner of it
    // has written its two values).
    pending_.active = true;
    pending_.poisoned = false;
    pending_.first = !any_corner_;
    pending_.sequence = sequence;
    pending_.camera_time_ms = camera_time_ms;
    pending_.mask = 0;
    any_corner_ = true;
  }
  pending_.mask = static_cast<std::uint8_t>(pending_.mask | bit);
  pending_.raw_px[2 * corner] = u_raw;
  pending_.raw_px[2 * corner + 1] = v_raw;
  if (pending_.mask != kAllCorners) return;

  // Complete. It leaves nothing pending (an inactive pending set is never read); authenticated, it
  // waits for its authenticator.
  pending_.active = false;
  if (auth_ != nullptr) {
    replaceHeld(held_set_valid_, held_set_counted_, rejects_);
    held_set_ = pending_;
    return;
  }
  emitSet(pending_, out);
}

// A complete (and, authenticated, authentic) set is emitted only if newer than the last emitted one.
void ControllerRx::emitSet(const PendingSet& set, RxEvent& out) {
  const std::uint8_t delta = static_cast<std::uint8_t>(set.sequence - last_emitted_sequence_);
  const bool newer = !emitted_any_ || (delta >= 1 && delta <= kSequenceNewerWindow);
  if (!newer) {
    ++rejects_.stale_set;
    return;
  }
  emitted_any_ = true;
  last_emitted_sequence_ = set.sequence;
  out.has_features = true;
  out.features.sequence = set.sequence;
  out.features.camera_time_ms = set.camera_time_ms;
  for (int i = 0; i < kFeatureDim; ++i) out.features.corners_px[i] = pxFromRaw(set.raw_px[i]);
}

// ---------------------------------------------------------------------------------------------
// Host-side receiver

FrameCheck HostRx::accept(const CanFrame& frame, HostRxEvent& out) {
  out = HostRxEvent{};
  const bool authenticated = auth_ != nullptr;
  const bool is_twist = frame.id == kIdTwistLinear || frame.id == kIdTwistAngular;
  const bool is_status = frame.id == kIdStatus;
  const bool is_rejects = frame.id == kIdRejectCounters;
  const bool is_auth = authenticated && frame.id == kIdTwistAuth;
  const bool is_session = authenticated && frame.id == kIdFirmwareSession;
  // 1. Not one of ours: other traffic on the bus is normal, ignore it and count nothing.
  const int index = messageIndex(frame.id);
  if ((!is_twist && !is_status && !is_rejects && !is_auth && !is_session) || index < 0) return FrameCheck::kNotOurs;
  CounterState& counter = counters_[index];
  // 2.–4. DLC, CRC, alive counter.
  FrameCheck check = checkE2e(frame, index, counter, !(authenticated && skipsAliveCounter(frame.id)));
  // 5. Field ranges and reserved bits.
  TwistHalf half{};
  ControllerStatus status{};
  BusRejectCounters controller_rejects{};
  SessionAnnouncement session{};
  if (check == FrameCheck::kOk) {
    check = is_twist     ? decodeTwistHalf(frame, half)
            : is_status  ? decodeStatus(frame, status)
            : is_auth    ? decodeAuthenticator(frame)
            : is_session ? decodeSession(frame, session)
                         : decodeRejectCounters(frame, controller_rejects);
  }
  if (check != FrameCheck::kOk) return countReject(check, rejects_);
  // The frame is accepted as a frame: only now does its counter move.
  commitCounter(counter, counterOf(frame));
  // 6. Content rules.
  if (is_session) {
    out.has_session = true;
    out.announce_session = auth_->onPeerAnnouncement(session);
  } else if (is_auth) {
    MacInput input;
    if (held_pair_valid_) twistPairAuthFields(held_raw_, input);
    const AuthVerdict verdict =
        held_pair_valid_ ? auth_->verifyPrepared(AuthGroup::kTwistPair, input, frame) : AuthVerdict::kBadMac;
    if (verdict == AuthVerdict::kStaleSender) out.announce_session = true;  // a new receive session
    if (verdict != AuthVerdict::kAuthentic) {
      // Counted once; what is held stays: its own authenticator may still come.
      if (!held_pair_valid_ || !held_pair_counted_) ++rejects_.unauthenticated;
      if (held_pair_valid_) held_pair_counted_ = true;
    } else {
      held_pair_valid_ = false;
      out.has_twist = true;
      out.twist_pair_sequence = held_sequence_;
      for (int i = 0; i < kTwistDim; ++i) out.twist[i] = twistFromRaw(held_raw_[i]);
    }
  } else if (is_status) {
    out.has_status = true;
    out.status = status;
  } else if (is_rejects) {
    out.has_controller_rejects = true;
    out.controller_rejects = controller_rejects;
  } else {
    const std::uint8_t bit = frame.id == kIdTwistLinear ? kLinearHalf : kAngularHalf;
    const int first = frame.id == kIdTwistLinear ? 0 : 3;
    // A half that cannot complete the pending pair (other sequence, or that half again) abandons it.
    // The receiver's very first pair may have begun before it listened (its socket opened between
    // the two halves): that one is not counted.
    if (pending_halves_ != 0 && (half.pair_sequence != pending_sequence_ || (pending_halves_ & bit) != 0)) {
      if (!pending_is_first_) ++rejects_.incomplete_set;
      pending_halves_ = 0;
    }
    if (pending_halves_ == 0) pending_is_first_ = !any_twist_;
    any_twist_ = true;
    pending_sequence_ = half.pair_sequence;
    pending_halves_ = static_cast<std::uint8_t>(pending_halves_ | bit);
    for (int k = 0; k < 3; ++k) pending_raw_[first + k] = half.raw[k];
    if (pending_halves_ == (kLinearHalf | kAngularHalf) && authenticated) {
      pending_halves_ = 0;  // authenticated: the pair waits for its authenticator
      replaceHeld(held_pair_valid_, held_pair_counted_, rejects_);
      held_sequence_ = pending_sequence_;
      for (int i = 0; i < kTwistDim; ++i) held_raw_[i] = pending_raw_[i];
    } else if (pending_halves_ == (kLinearHalf | kAngularHalf)) {
      pending_halves_ = 0;
      out.has_twist = true;
      out.twist_pair_sequence = pending_sequence_;
      for (int i = 0; i < kTwistDim; ++i) out.twist[i] = twistFromRaw(pending_raw_[i]);
    }
  }
  return FrameCheck::kOk;
}

}  // namespace ilvs::can
