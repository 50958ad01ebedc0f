// Writes the CAN harness's seed corpus (tests/fuzz/corpus/can_node/) from the project's own
// encoders, so every seed is real traffic: a servoing session, the bus-synchronous lockstep, the
// receivers' reject paths and the frames the firmware itself sends.
//   cmake --build --preset fuzz --target ilvs_fuzz_can_seeds
//   build/fuzz/bin/ilvs_fuzz_can_seeds tests/fuzz/corpus/can_node
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>

#include "can_stream.hpp"
#include "model/default_model.hpp"

namespace ilvs::fuzz {
namespace {

std::uint8_t config(bool bus_synchronous, CompensationMode mode, int status_index, std::uint8_t extra = 0) {
  return static_cast<std::uint8_t>((bus_synchronous ? kConfigBusSynchronous : 0) |
                                   (static_cast<unsigned>(mode) << kConfigModeShift) |
                                   (static_cast<unsigned>(status_index) << kConfigStatusShift) | extra);
}

// Corners of s* shifted by (du, dv) px, at camera time `time_ms`.
FeatureSet featuresAt(std::uint8_t sequence, std::uint16_t time_ms, float du, float dv) {
  const ModelView model = defaultModel();
  FeatureSet set{};
  set.sequence = sequence;
  set.camera_time_ms = time_ms;
  for (int i = 0; i < kCorners; ++i) {
    set.corners_px[2 * i] = float(model.geometry->desired_px[2 * i]) + du;
    set.corners_px[2 * i + 1] = float(model.geometry->desired_px[2 * i + 1]) + dv;
  }
  return set;
}

void sendSet(StreamWriter& out, can::E2eSender& host, const FeatureSet& set, std::uint8_t flags = 0) {
  const auto frames = can::encodeFeatureSet(set, host);
  out.frames(frames.data(), frames.size(), flags);
}

// Free-running, plain IBVS: enable, converge on a set every other period, host stop, ramp to rest.
StreamWriter servoFreeRunning() {
  StreamWriter out(config(false, CompensationMode::kNone, 0));
  can::E2eSender host;
  out.frame(can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host));
  out.endStep();
  for (int period = 0; period < 40; ++period) {
    if (period % 2 == 0) {
      const float shift = 12.0f * std::exp(-0.1f * float(period));
      sendSet(out, host, featuresAt(std::uint8_t(period / 2 + 1), std::uint16_t(period * 2), shift, -0.5f * shift));
    }
    if (period % 10 == 9) out.frame(can::encodeHostCommand({HostRequest::kKeepAlive, CompensationMode::kNone}, host));
    out.endStep();
  }
  out.frame(can::encodeHostCommand({HostRequest::kStop, CompensationMode::kNone}, host));
  out.endStep();
  out.idle(90);
  return out;
}

// GMR, every frame protected by the harness (so mutated payloads keep valid CRCs and counters):
// select the mode, enable, servo, a sudden displacement of the target, then silence (watchdog).
StreamWriter servoGmrProtected() {
  StreamWriter out(config(false, CompensationMode::kNone, 2, kConfigLambda10));
  can::E2eSender host;
  out.frame(can::encodeHostCommand({HostRequest::kSetMode, CompensationMode::kGmr}, host), kFlagProtect);
  out.frame(can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host), kFlagProtect);
  out.endStep();
  for (int period = 0; period < 45; ++period) {
    if (period % 3 == 0) {
      const float shift = period < 24 ? 6.0f : 40.0f;
      sendSet(out, host, featuresAt(std::uint8_t(period / 3 + 1), std::uint16_t(period * 2), shift, shift), kFlagProtect);
    }
    out.endStep();
  }
  out.idle(60);
  return out;
}

// Bus-synchronous lockstep (ilvs-sim --loopback): frames then a Sync per period; the PI mode;
// a corrupted Sync that must not step; the host's 32-bit time wrapping.
StreamWriter syncLockstep() {
  StreamWriter out(config(true, CompensationMode::kIntegral, 1));
  can::E2eSender host;
  std::uint32_t time_us = 0;
  out.frame(can::encodeSync(time_us, host));
  out.endStep();
  out.frame(can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host));
  for (int period = 1; period < 30; ++period) {
    time_us += 2000;
    if (period % 3 == 1) sendSet(out, host, featuresAt(std::uint8_t(period), std::uint16_t(time_us / 1000), 8.0f, 3.0f));
    if (period == 20) {
      can::CanFrame corrupted = can::encodeSync(time_us, host);
      corrupted.data[3] ^= 0x10;
      out.frame(corrupted);
      out.endStep();
    }
    out.frame(can::encodeSync(time_us, host));
    out.endStep();
  }
  time_us = 0xFFFFF000u;
  for (int period = 0; period < 6; ++period, time_us += 2000) {
    sendSet(out, host, featuresAt(std::uint8_t(100 + period), std::uint16_t(period), 2.0f, 2.0f));
    out.frame(can::encodeSync(time_us, host));
    out.endStep();
  }
  return out;
}

// Every reject path of the firmware's receiver, Kalman mode, start enabled, overruns reported.
StreamWriter faults() {
  StreamWriter out(config(false, CompensationMode::kKalman, 2, kConfigStartEnabled | kConfigOverruns));
  can::E2eSender host;
  for (std::uint8_t sequence = 1; sequence <= 2; ++sequence) {  // valid sets first: servoing
    sendSet(out, host, featuresAt(sequence, std::uint16_t(10 * sequence), 5.0f, 5.0f));
    out.endStep();
  }
  auto set = can::encodeFeatureSet(featuresAt(3, 25, 4.0f, 4.0f), host);
  can::CanFrame bad_crc = set[1];
  bad_crc.data[5] ^= 0x01;
  can::CanFrame short_frame = set[2];
  short_frame.dlc = 7;
  const can::CanFrame frames[] = {set[0], bad_crc, short_frame, set[0]};  // CRC, DLC, repeated counter
  out.frames(frames, 4);
  out.endStep();
  can::CanFrame counter15 = can::encodeHostCommand({HostRequest::kKeepAlive, CompensationMode::kNone}, host);
  can::protect(counter15, can::kCounterInvalid);
  out.frame(counter15);
  can::CanFrame reserved = can::encodeHostCommand({HostRequest::kKeepAlive, CompensationMode::kNone}, host);
  reserved.data[6] = 0x01;
  out.frame(reserved, kFlagFixCrc);
  can::CanFrame bad_mode = can::encodeHostCommand({HostRequest::kSetMode, CompensationMode::kNone}, host);
  bad_mode.data[2] = 7;
  out.frame(bad_mode, kFlagFixCrc);
  out.endStep();
  sendSet(out, host, featuresAt(4, 30, 2000.0f, 0.0f));  // outside the image: out of range
  out.endStep();
  auto mixed = can::encodeFeatureSet(featuresAt(5, 40, 3.0f, 3.0f), host);
  mixed[2].data[2] ^= 0x01;  // another camera time within the sequence
  can::protect(mixed[2], can::counterOf(mixed[2]));
  out.frames(mixed.data(), mixed.size());
  out.endStep();
  auto incomplete = can::encodeFeatureSet(featuresAt(6, 50, 3.0f, 3.0f), host);
  out.frames(incomplete.data(), 3);  // the 4th never comes
  sendSet(out, host, featuresAt(7, 60, 2.0f, 2.0f));
  out.endStep();
  sendSet(out, host, featuresAt(7, 60, 2.0f, 2.0f));  // stale: the same sequence again
  out.endStep();
  for (std::uint32_t id : {0x123u, 0x105u, 0x100u, 0x7FFu}) {
    can::CanFrame foreign{id, 8, {1, 2, 3, 4, 5, 6, 7, 8}};
    out.frame(foreign);
  }
  out.frame(can::encodeSync(1234, host));  // ignored when free-running
  out.endStep();
  sendSet(out, host, featuresAt(8, 70, 1.0f, 1.0f), kFlagRequestStop);
  out.endStep();
  out.idle(100);
  return out;
}

// The frames the firmware sends, for the host-side receiver: twist pairs (one with a NaN component,
// which the encoder marks invalid), a broken pair, Status and RejectCounters.
StreamWriter hostBound() {
  StreamWriter out(config(false, CompensationMode::kNone, 1));
  can::E2eSender firmware;
  const float twist[kTwistDim] = {0.01f, -0.02f, 0.003f, 0.1f, -0.2f, 0.05f};
  for (std::uint8_t sequence = 0; sequence < 4; ++sequence) {
    const auto pair = can::encodeTwist(twist, sequence, firmware);
    out.frames(pair.data(), pair.size());
    out.endStep();
  }
  const float nan_twist[kTwistDim] = {0.0f, std::numeric_limits<float>::quiet_NaN(), 0.0f, 0.0f, 0.0f, 0.0f};
  const auto invalid = can::encodeTwist(nan_twist, 4, firmware);
  out.frames(invalid.data(), invalid.size());
  const auto first = can::encodeTwist(twist, 5, firmware);
  const auto second = can::encodeTwist(twist, 6, firmware);
  out.frame(first[0]);
  out.frame(second[0]);  // another pair before the first completed
  out.frame(second[1]);
  out.endStep();
  ControllerStatus status{ControllerState::kServoing, StopReason::kNone, CompensationMode::kGmr, true,
                          fault_bits::kOutputSaturated, 70000, 300};
  out.frame(can::encodeStatus(status, firmware));
  RejectCounters rejects{};
  rejects.bad_crc = 3;
  rejects.mixed_set = 1;
  rejects.out_of_range = 260;
  out.frame(can::encodeRejectCounters(rejects, firmware));
  can::CanFrame bad_state = can::encodeStatus(status, firmware);
  bad_state.data[1] = static_cast<std::uint8_t>((bad_state.data[1] & 0x0Fu) | 0x90u);  // state 9
  out.frame(bad_state, kFlagFixCrc);
  out.endStep();
  return out;
}

bool write(const std::string& dir, const char* name, const StreamWriter& stream) {
  const std::string path = dir + "/" + name;
  std::FILE* file = std::fopen(path.c_str(), "wb");
  if (file == nullptr) return false;
  const bool ok = std::fwrite(stream.bytes().data(), 1, stream.bytes().size(), file) == stream.bytes().size();
  return std::fclose(file) == 0 && ok;
}

}  // namespace
}  // namespace ilvs::fuzz

int main(int argc, char** argv) {
  using namespace ilvs::fuzz;
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s OUTPUT_DIR\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1];
  const bool ok = write(dir, "servo_free_running.bin", servoFreeRunning()) &&
                  write(dir, "servo_gmr_protected.bin", servoGmrProtected()) &&
                  write(dir, "sync_lockstep.bin", syncLockstep()) && write(dir, "faults.bin", faults()) &&
                  write(dir, "host_bound.bin", hostBound());
  if (!ok) {
    std::fprintf(stderr, "%s: cannot write into %s\n", argv[0], dir.c_str());
    return 1;
  }
  return 0;
}
