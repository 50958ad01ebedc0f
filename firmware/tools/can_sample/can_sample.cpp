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
#include <cinttypes>
#include <cstdio>
#include <map>
#include <random>
#include <string>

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
                                     "FaultOverrun"};
  const std::uint32_t rejected[] = {0, 1, 65535, 65536, 65541, 0xFFFFFFFFu};
  const std::uint32_t overruns[] = {0, 1, 255, 256, 259, 0xFFFFFFFFu};
  for (int i = 0; i < 24; ++i) {
    ControllerStatus status{};
    status.state = static_cast<ControllerState>(i % kControllerStateCount);
    status.reason = static_cast<StopReason>(i % kStopReasonCount);
    status.mode = static_cast<CompensationMode>(i % kCompensationModeCount);
    status.enabled = (i % 2) == 1;
    // One fault bit at a time, then none, all, and pseudo-random sets (bit 7 is never sent).
    status.fault_bits = i < 7 ? static_cast<std::uint8_t>(1u << i)
                        : i == 7 ? 0x00
                        : i == 8 ? 0xFF
                                 : static_cast<std::uint8_t>(random.below(256));
    status.rejected_frames = i < 6 ? rejected[i] : random.below(70000);
    status.overruns = i < 6 ? overruns[i] : random.below(300);
    const CanFrame frame = encodeStatus(status, tx);
    out.begin(frame, "Status");
    out.integer("State", static_cast<int>(status.state));
    out.integer("StopReason", static_cast<int>(status.reason));
    const std::uint8_t sent_faults = status.fault_bits & kFaultBitsMask;
    for (int bit = 0; bit < 7; ++bit) out.integer(fault_names[bit], (sent_faults >> bit) & 1);
    out.integer("FaultReserved", 0);
    out.integer("Mode", static_cast<int>(status.mode));
    out.integer("Enabled", status.enabled ? 1 : 0);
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
                                     &counters.out_of_range};
    // 0, 255, wraps at 256 and beyond, then pseudo-random counts.
    const std::uint32_t edges[] = {0, 255, 256, 1000, 1};
    for (std::uint32_t* field : fields) *field = i < 5 ? edges[i] : random.below(600);
    if (i < 5) counters.mixed_set = 0;  // so that broken_set also reaches 0 and 255 exactly
    const CanFrame frame = encodeRejectCounters(counters, tx);
    out.begin(frame, "RejectCounters");
    out.integer("Reserved", 0);
    out.integer("WrongDlc", counters.wrong_dlc % 256u);
    out.integer("BadCrc", counters.bad_crc % 256u);
    out.integer("BadCounter", counters.bad_counter % 256u);
    out.integer("BrokenSet", (counters.incomplete_set + counters.mixed_set) % 256u);
    out.integer("StaleSet", counters.stale_set % 256u);
    out.integer("OutOfRange", counters.out_of_range % 256u);
    out.end();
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
  return 0;
}
