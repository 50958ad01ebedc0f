// ilvs-can-sample: encodes a deterministic spread of every ilvs CAN message with the C++ encoders and
// prints one line per frame, for the DBC cross-check (tests/protocol/check_dbc.py):
//
//   ID_HEX DATA_HEX Signal=value Signal=value ...
//
// Signal names are the DBC's. Each value is what the encoder was given, after the protocol's
// quantization (computed here from the inputs with the quantize helpers, not read back from the
// frame), so the check compares the DBC's reading of the bytes with the C++ side's intent.
// The spread covers 0, each field's extremes, clamping beyond them, every enum value, every corner
// and pseudo-random values from a fixed seed. Counters: each ID is sent more than 15 times, so
// every alive counter wraps 14 → 0.
//
// The authenticated link's frames come from a real host/firmware pair of SessionAuth (fixed key
// and boot seeds): the Session frames they announce, and authenticators of each group signed by
// encodeAuthenticator and checked by the peer's SessionAuth::verify (a sample the peer would
// reject stops the tool). Their expected freshness is the tool's own count of signatures per
// group, their expected MAC the first 4 bytes of AES-CMAC computed here from the key derivation
// (authentication.hpp), read as a little-endian u32 (byte 4 of the frame its low byte). Freshness
// runs past 65535 (signatures between the printed ones are made and not sent), so its 16 bits wrap.
#include <cinttypes>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <random>
#include <string>

#include "ilvs/protocol/aes_cmac.hpp"
#include "ilvs/protocol/authentication.hpp"
#include "ilvs/protocol/can_protocol.hpp"

namespace {

using namespace ilvs;
using namespace ilvs::can;

class Printer {
 public:
  // Starts the line of `frame`, with the E2E header fields every message has.
  void begin(const CanFrame& frame, const std::string& message) {
    message_ = message;
    char head[64];
    std::snprintf(head, sizeof head, "%03" PRIX32 " ", frame.id);
    line_ = head;
    for (int i = 0; i < frame.dlc; ++i) {
      std::snprintf(head, sizeof head, "%02X", frame.data[i]);
      line_ += head;
    }
    // The counter is the tool's own count of frames per ID, not the frame's nibble.
    const unsigned sent = sent_[frame.id]++;
    integer("CRC", crcOf(frame));
    integer("Counter", sent % kCounterModulo);
  }
  void integer(const char* signal, long long value) {
    char text[96];
    std::snprintf(text, sizeof text, " %s_%s=%lld", message_.c_str(), signal, value);
    line_ += text;
  }
  void real(const char* signal, double value) {
    char text[96];
    std::snprintf(text, sizeof text, " %s_%s=%.17g", message_.c_str(), signal, value);
    line_ += text;
  }
  void end() { std::printf("%s\n", line_.c_str()); }

 private:
  std::string message_;
  std::string line_;
  std::map<std::uint32_t, unsigned> sent_;
};

// Fixed-seed generator; values derived from its integers so the output is the same everywhere.
struct Random {
  std::mt19937 engine{20240611u};
  double uniform(double lo, double hi) { return lo + (hi - lo) * (engine() / 4294967296.0); }
  std::uint32_t below(std::uint32_t n) { return engine() % n; }
  std::uint64_t bits48() {
    const std::uint64_t high = engine();  // two statements: the order of the draws is fixed
    return ((high << 32) | engine()) & kNonceMask;
  }
};

void hostCommands(E2eSender& tx, Printer& out) {
  for (int round = 0; round < 2; ++round) {
    for (std::uint8_t request = 0; request < kHostRequestCount; ++request) {
      for (std::uint8_t mode = 0; mode < kCompensationModeCount; ++mode) {
        const HostCommand command{static_cast<HostRequest>(request), static_cast<CompensationMode>(mode)};
        const CanFrame frame = encodeHostCommand(command, tx);
        out.begin(frame, "HostCommand");
        out.integer("Request", request);
        out.integer("Mode", mode);
        out.integer("Reserved", 0);
        out.end();
      }
    }
  }
}

void syncs(E2eSender& tx, Printer& out, Random& random) {
  const std::uint32_t edges[] = {0, 1, 255, 256, 65535, 65536, 0x7FFFFFFFu, 0x80000000u, 0xFFFFFFFEu, 0xFFFFFFFFu};
  for (int i = 0; i < 20; ++i) {
    const std::uint32_t time_us = i < 10 ? edges[i] : random.below(0xFFFFFFFFu);
    const CanFrame frame = encodeSync(time_us, tx);
    out.begin(frame, "Sync");
    out.integer("Reserved", 0);
    out.integer("HostTime", time_us);
    out.integer("ReservedTail", 0);
    out.end();
  }
}

void twists(E2eSender& tx, Printer& out, Random& random) {
  // Edges: 0, ± one step, half steps (round to nearest), ± full scale, beyond full scale (clamped).
  const float edges[] = {0.0f,    1e-4f,    -1e-4f,  0.49e-4f, 0.51e-4f, -0.51e-4f, 1.23456f,
                         3.2767f, -3.2767f, 3.2768f, -3.2768f, 10.0f,    -10.0f,    -1.0f};
  const char* const names[kTwistDim] = {"Vx", "Vy", "Vz", "Wx", "Wy", "Wz"};
  for (int i = 0; i < 40; ++i) {
    float twist[kTwistDim];
    for (int k = 0; k < kTwistDim; ++k) {
      const int pick = i + 3 * k;
      twist[k] = i < 14 ? edges[pick % 14] : static_cast<float>(random.uniform(-3.5, 3.5));
    }
    const std::uint8_t pair_sequence = static_cast<std::uint8_t>(i % kTwistPairSequenceModulo);
    const auto frames = encodeTwist(twist, pair_sequence, tx);
    for (int half = 0; half < 2; ++half) {
      out.begin(frames[static_cast<std::size_t>(half)], half == 0 ? "TwistLinear" : "TwistAngular");
      out.integer("PairSequence", pair_sequence);
      for (int k = 0; k < 3; ++k) out.real(names[3 * half + k], quantizeTwist(twist[3 * half + k]) * kTwistPerLsb);
      out.end();
    }
  }
}

void featureSets(E2eSender& tx, Printer& out, Random& random) {
  // Edges: 0, one step, half steps, the largest value, beyond it (clamped), negative (clamped to 0).
  const float edges[] = {0.0f,      0.03125f, 0.015f,  0.016f, 959.5f,  1919.96875f, 1079.96875f,
                         2047.96875f, 2048.0f, 5000.0f, -1.0f,  -0.01f, 1234.5678f};
  const std::uint16_t times_ms[] = {0, 1, 4095, 4096, 4097, 65535, 2048};
  const std::uint8_t sequences[] = {0, 1, 255, 128, 127};
  for (int i = 0; i < 40; ++i) {
    FeatureSet set{};
    set.sequence = i < 5 ? sequences[i] : static_cast<std::uint8_t>(random.below(256));
    set.camera_time_ms = i < 7 ? times_ms[i] : static_cast<std::uint16_t>(random.below(65536));
    for (int k = 0; k < kFeatureDim; ++k) {
      set.corners_px[k] = i < 13 ? edges[(i + k) % 13] : static_cast<float>(random.uniform(-10.0, 2100.0));
    }
    const auto frames = encodeFeatureSet(set, tx);
    for (int corner = 0; corner < kCorners; ++corner) {
      const std::string message = "FeatureCorner" + std::to_string(corner);
      out.begin(frames[static_cast<std::size_t>(corner)], message);
      out.integer("CameraTime", set.camera_time_ms % kCameraTimeModulo_ms);
      out.integer("Sequence", set.sequence);
      out.real("U", quantizePx(set.corners_px[2 * corner]) * kPxPerLsb);
      out.real("V", quantizePx(set.corners_px[2 * corner + 1]) * kPxPerLsb);
      out.end();
    }
  }
}

void statuses(E2eSender& tx, Printer& out, Random& random) {
  const char* const fault_names[] = {"FaultStaleFeatures",     "FaultInvalidFeatures", "FaultNonFiniteCommand",
                                     "FaultModelIntegrity",    "FaultModelUnavailable", "FaultOutputSaturated",
                                     "FaultOverrun",           "FaultSensorOutsideModel"};
  const std::uint32_t rejected[] = {0, 1, 65535, 65536, 65541, 0xFFFFFFFFu};
  const std::uint32_t overruns[] = {0, 1, 255, 256, 259, 0xFFFFFFFFu};
  for (int i = 0; i < 26; ++i) {
    ControllerStatus status{};
    status.state = static_cast<ControllerState>(i % kControllerStateCount);
    status.reason = static_cast<StopReason>(i % kStopReasonCount);
    status.mode = static_cast<CompensationMode>(i % kCompensationModeCount);
    status.enabled = (i % 2) == 1;
    status.authenticated = (i % 4) == 1 || (i % 4) == 2;  // with and without enabled; i = 9: StopReason 9
    // Fault bits 0-6 one at a time, then none, all 8, and pseudo-random sets (bit 7, SensorOutsideModel, in those).
    status.fault_bits = i < 7 ? static_cast<std::uint8_t>(1u << i)
                        : i == 7 ? 0x00
                        : i == 8 ? 0xFF
                                 : static_cast<std::uint8_t>(random.below(256));
    status.rejected_frames = i < 6 ? rejected[i] : random.below(70000);
    status.overruns = i < 6 ? overruns[i] : random.below(300);
    if (i >= 24) {  // an authenticated node without its key: latched in SafeStop, MissingKey
      status.state = ControllerState::kSafeStop;
      status.reason = StopReason::kMissingKey;
      status.authenticated = true;
    }
    const CanFrame frame = encodeStatus(status, tx);
    out.begin(frame, "Status");
    out.integer("State", static_cast<int>(status.state));
    out.integer("StopReason", static_cast<int>(status.reason));
    const std::uint8_t sent_faults = status.fault_bits & kFaultBitsMask;
    for (int bit = 0; bit < 8; ++bit) out.integer(fault_names[bit], (sent_faults >> bit) & 1);
    out.integer("Mode", static_cast<int>(status.mode));
    out.integer("Enabled", status.enabled ? 1 : 0);
    out.integer("Authenticated", status.authenticated ? 1 : 0);
    out.integer("Reserved", 0);
    out.integer("RejectedFrames", status.rejected_frames % 65536u);
    out.integer("Overruns", status.overruns % 256u);
    out.end();
  }
}

void rejectCounters(E2eSender& tx, Printer& out, Random& random) {
  for (int i = 0; i < 20; ++i) {
    RejectCounters counters{};
    std::uint32_t* const fields[] = {&counters.wrong_dlc,  &counters.bad_crc,   &counters.bad_counter,
                                     &counters.incomplete_set, &counters.mixed_set, &counters.stale_set,
                                     &counters.out_of_range,   &counters.unauthenticated};
    // 0, 255, wraps at 256 and beyond, then pseudo-random counts (unauthenticated: 0, 15, 0, 8, 1, wraps at 16).
    const std::uint32_t edges[] = {0, 255, 256, 1000, 1};
    for (std::uint32_t* field : fields) *field = i < 5 ? edges[i] : random.below(600);
    if (i < 5) counters.mixed_set = 0;  // so that broken_set also reaches 0 and 255 exactly
    const CanFrame frame = encodeRejectCounters(counters, tx);
    out.begin(frame, "RejectCounters");
    out.integer("Unauthenticated", counters.unauthenticated % 16u);
    out.integer("WrongDlc", counters.wrong_dlc % 256u);
    out.integer("BadCrc", counters.bad_crc % 256u);
    out.integer("BadCounter", counters.bad_counter % 256u);
    out.integer("BrokenSet", (counters.incomplete_set + counters.mixed_set) % 256u);
    out.integer("StaleSet", counters.stale_set % 256u);
    out.integer("OutOfRange", counters.out_of_range % 256u);
    out.end();
  }
}

// ---- The authenticated link (authentication.hpp) ----

// A fixed key (RFC 4493's example key) and fixed boot seeds: the samples are the same everywhere.
constexpr crypto::AesKey kSampleKey = {0x2b, 0x7e, 0x15, 0x16, 0x28, 0xae, 0xd2, 0xa6,
                                       0xab, 0xf7, 0x15, 0x88, 0x09, 0xcf, 0x4f, 0x3c};

[[noreturn]] void die(const char* what) {
  std::fprintf(stderr, "ilvs-can-sample: %s\n", what);
  std::exit(1);
}

void printSession(const CanFrame& frame, const SessionAnnouncement& announcement, Printer& out) {
  out.begin(frame, frame.id == kIdHostSession ? "HostSession" : "FirmwareSession");
  out.integer("Boot", announcement.boot ? 1 : 0);
  out.integer("Reserved", 0);
  out.integer("Nonce", static_cast<long long>(announcement.nonce & kNonceMask));  // 48 bits on the bus
  out.end();
}

// Session frames of both sides with chosen announcements: 0, single bytes, the 32- and 48-bit
// edges, bits above 48 (not sent), then random nonces; boot flag alternating.
void sessions(E2eSender& tx, Printer& out, Random& random) {
  const std::uint64_t edges[] = {0,
                                 1,
                                 0xFF,
                                 0x100,
                                 0xFFFFFFFFu,
                                 std::uint64_t{1} << 32,
                                 0x7FFFFFFFFFFFu,
                                 0x800000000000u,
                                 kNonceMask,
                                 kNonceMask + 1,  // bit 48: sent as 0
                                 0xFEDCBA9876543210u};
  constexpr int kEdges = sizeof edges / sizeof edges[0];
  for (const std::uint32_t id : {kIdHostSession, kIdFirmwareSession}) {
    for (int i = 0; i < 16; ++i) {
      const SessionAnnouncement announcement{i < kEdges ? edges[i] : random.bits48(), (i % 2) == 0};
      printSession(encodeSession(id, announcement, tx), announcement, out);
    }
  }
}

const char* authenticatorName(AuthGroup group) {
  switch (group) {
    case AuthGroup::kFeatureSet: return "FeatureAuth";
    case AuthGroup::kHostCommand: return "HostCommandAuth";
    case AuthGroup::kSync: return "SyncAuth";
    case AuthGroup::kTwistPair: return "TwistAuth";
  }
  return "?";
}

// The fields one group's MAC covers, from random group data (each draw sequenced on its own line:
// the output must not depend on the compiler's order of evaluating arguments).
std::size_t groupFields(AuthGroup group, Random& random, std::uint8_t (&fields)[kMaxAuthFieldBytes]) {
  switch (group) {
    case AuthGroup::kFeatureSet: {
      const auto sequence = static_cast<std::uint8_t>(random.below(256));
      const auto camera_time_ms = static_cast<std::uint16_t>(random.below(kCameraTimeModulo_ms));
      std::uint16_t raw_px[kFeatureDim];
      for (std::uint16_t& raw : raw_px) raw = static_cast<std::uint16_t>(random.below(65536));
      return featureSetAuthFields(sequence, camera_time_ms, raw_px, fields);
    }
    case AuthGroup::kHostCommand: {
      const auto request = static_cast<HostRequest>(random.below(kHostRequestCount));
      const auto mode = static_cast<CompensationMode>(random.below(kCompensationModeCount));
      return hostCommandAuthFields(HostCommand{request, mode}, fields);
    }
    case AuthGroup::kSync:
      return syncAuthFields(static_cast<std::uint32_t>(random.engine()), fields);
    case AuthGroup::kTwistPair: {
      std::int16_t raw[kTwistDim];
      for (std::int16_t& value : raw) value = static_cast<std::int16_t>(static_cast<int>(random.below(65535)) - kTwistRawMax);
      return twistPairAuthFields(raw, fields);
    }
  }
  return 0;
}

// The MAC the link should carry, from the key derivation itself (not from SessionAuth):
// K_g = CMAC(K, 0x01 ‖ authenticator data ID (LE 16) ‖ receiver's nonce (LE 48)), MAC = the first
// 4 bytes of CMAC(K_g, fields ‖ freshness (LE 32)), as the frame's bytes 4..7 read little-endian.
std::uint32_t expectedMac(AuthGroup group, std::uint64_t receiver_nonce, const std::uint8_t* fields, std::size_t length,
                          std::uint32_t freshness) {
  crypto::Cmac master;
  master.setKey(kSampleKey);
  const std::uint16_t data_id = dataIdOf(authenticatorIdOf(group));
  std::uint8_t key_input[9] = {0x01, static_cast<std::uint8_t>(data_id & 0xFFu), static_cast<std::uint8_t>(data_id >> 8)};
  for (int i = 0; i < 6; ++i) key_input[3 + i] = static_cast<std::uint8_t>(receiver_nonce >> (8 * i));
  crypto::AesBlock derived;
  master.compute(key_input, sizeof key_input, derived);
  crypto::AesKey group_key;
  for (std::size_t i = 0; i < group_key.size(); ++i) group_key[i] = derived[i];
  crypto::Cmac keyed;
  keyed.setKey(group_key);
  std::uint8_t input[kMaxAuthFieldBytes + 4];
  for (std::size_t i = 0; i < length; ++i) input[i] = fields[i];
  for (int i = 0; i < 4; ++i) input[length + static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(freshness >> (8 * i));
  crypto::AesBlock mac;
  keyed.compute(input, length + 4, mac);
  return static_cast<std::uint32_t>(mac[0]) | (static_cast<std::uint32_t>(mac[1]) << 8) |
         (static_cast<std::uint32_t>(mac[2]) << 16) | (static_cast<std::uint32_t>(mac[3]) << 24);
}

struct AuthLink {
  SessionAuth host;
  SessionAuth fw;
  std::uint32_t freshness[kAuthGroupCount] = {};  // per group, the last signature's: the tool's own count
  SessionAuth& sender(AuthGroup group) { return sentBy(AuthRole::kFirmware, group) ? fw : host; }
  SessionAuth& receiver(AuthGroup group) { return sentBy(AuthRole::kFirmware, group) ? host : fw; }
};

// `from` announces its receive nonce in a Session frame and `to` takes it; true if `to` redrew.
bool announce(SessionAuth& from, std::uint32_t id, SessionAuth& to, E2eSender& tx, Printer& out) {
  const SessionAnnouncement announcement = from.announcement();
  printSession(encodeSession(id, announcement, tx), announcement, out);
  return to.onPeerAnnouncement(announcement);
}

// One authenticator of `group` at `freshness`: the sender signs (and does not send) up to the one
// before, then encodeAuthenticator signs it; the receiver must find it authentic.
void authenticator(AuthLink& link, AuthGroup group, std::uint32_t freshness, E2eSender& tx, Printer& out,
                   Random& random) {
  std::uint8_t fields[kMaxAuthFieldBytes];
  const std::size_t length = groupFields(group, random, fields);
  std::uint32_t& count = link.freshness[static_cast<int>(group)];
  if (freshness <= count || freshness - count > 0xFFFFu) die("a printed freshness must be 1..65535 above the last");
  CanFrame unsent{};
  for (; count + 1 < freshness; ++count) {
    if (!link.sender(group).sign(group, fields, length, unsent)) die("SessionAuth::sign refused");
  }
  CanFrame frame{};
  if (!encodeAuthenticator(group, fields, length, link.sender(group), tx, frame)) die("encodeAuthenticator refused");
  ++count;
  if (link.receiver(group).verify(group, fields, length, frame) != AuthVerdict::kAuthentic) {
    die("the receiving SessionAuth rejects a sample authenticator");
  }
  out.begin(frame, authenticatorName(group));
  out.integer("Reserved", 0);
  out.integer("Freshness", count & 0xFFFFu);
  out.integer("Mac", expectedMac(group, link.receiver(group).announcement().nonce, fields, length, count));
  out.end();
}

void authenticatedLink(E2eSender& tx, Printer& out, Random& random) {
  AuthLink link;
  link.host.start(AuthRole::kHost, kSampleKey, 0x0123456789ABCDEFu);
  link.fw.start(AuthRole::kFirmware, kSampleKey, 42);
  // The boot nonces (boot flag 1), each taken by the peer: both sides can sign.
  announce(link.fw, kIdFirmwareSession, link.host, tx, out);
  announce(link.host, kIdHostSession, link.fw, tx, out);
  // Freshness 1..8, byte carries, the 16-bit field's edges and its wrap (0x10000 is sent as 0).
  const std::uint32_t schedule[] = {1,      2,      3,      4,      5,       6,       7,       8,      0xFF,
                                    0x100,  0x101,  0x7FFF, 0x8000, 0xFFFE,  0xFFFF,  0x10000, 0x10001, 0x10002};
  for (const std::uint32_t freshness : schedule) {
    for (int g = 0; g < kAuthGroupCount; ++g) authenticator(link, static_cast<AuthGroup>(g), freshness, tx, out, random);
  }
  // The host restarts: its new boot nonce makes the firmware, which accepted frames under its own,
  // redraw (announced with boot flag 0); both directions re-key and count from 1 again.
  link.host.start(AuthRole::kHost, kSampleKey, 0xFEDCBA9876543210u);
  if (!announce(link.host, kIdHostSession, link.fw, tx, out)) die("the firmware did not redraw for the host's restart");
  announce(link.fw, kIdFirmwareSession, link.host, tx, out);
  for (std::uint32_t& count : link.freshness) count = 0;
  for (std::uint32_t freshness = 1; freshness <= 6; ++freshness) {
    for (int g = 0; g < kAuthGroupCount; ++g) authenticator(link, static_cast<AuthGroup>(g), freshness, tx, out, random);
  }
}

}  // namespace

int main() {
  E2eSender tx;
  Printer out;
  Random random;
  hostCommands(tx, out);
  syncs(tx, out, random);
  twists(tx, out, random);
  featureSets(tx, out, random);
  statuses(tx, out, random);
  rejectCounters(tx, out, random);
  sessions(tx, out, random);
  authenticatedLink(tx, out, random);
  return 0;
}
