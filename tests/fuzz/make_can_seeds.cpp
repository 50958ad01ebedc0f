// Writes the CAN harness's seed corpus (tests/fuzz/corpus/can_node/) from the project's own
// encoders, so every seed is real traffic: a servoing session, the bus-synchronous lockstep, the
// receivers' reject paths and the frames the firmware itself sends; and, authenticated, the
// genuine host's signed groups (which the harness signs: a seed only says which) between forged
// frames of every kind, restarts of either side, replays, a host under attack, a node without a key.
//   cmake --build --preset fuzz --target ilvs_fuzz_can_seeds
//   build/fuzz/bin/ilvs_fuzz_can_seeds tests/fuzz/corpus/can_node
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>

#include "can_stream.hpp"
#include "ilvs/protocol/authentication.hpp"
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

// ---- authenticated links (the genuine host's groups are the harness's: kGenuine* records) ----

constexpr std::uint8_t kAuth = kLinkAuthenticated;

void genuineSet(StreamWriter& out, std::int8_t du, std::int8_t dv, std::uint8_t withheld = 0, std::uint8_t flags = 0) {
  out.genuine(kGenuineFeatureSet, withheld, 0, flags,
              {static_cast<std::uint8_t>(du), static_cast<std::uint8_t>(dv), 3, 0xFD, 5, 0xF9, 1});
}
void genuineCommand(StreamWriter& out, HostRequest request, CompensationMode mode = CompensationMode::kNone,
                    std::uint8_t withheld = 0) {
  out.genuine(kGenuineCommand, withheld, 0, 0, {static_cast<std::uint8_t>(request), static_cast<std::uint8_t>(mode)});
}

// A forged authenticator of `id`: valid CRC and counter (kFlagProtect), freshness and MAC guessed.
void forgedAuthenticator(StreamWriter& out, std::uint32_t id, std::uint16_t freshness, std::uint32_t mac) {
  can::CanFrame frame{id, 8, {0, 0, static_cast<std::uint8_t>(freshness), static_cast<std::uint8_t>(freshness >> 8),
                              static_cast<std::uint8_t>(mac), static_cast<std::uint8_t>(mac >> 8),
                              static_cast<std::uint8_t>(mac >> 16), static_cast<std::uint8_t>(mac >> 24)}};
  out.frame(frame, kFlagProtect);
}
// A forged Session frame of `id` with any nonce (kFlagProtect: valid CRC and counter).
void forgedSession(StreamWriter& out, std::uint32_t id, std::uint64_t nonce, bool boot) {
  can::E2eSender unused;
  out.frame(can::encodeSession(id, {nonce & can::kNonceMask, boot}, unused), kFlagProtect);
}

// Free-running, authenticated: the node announces, the host answers with its Session, enables,
// servoes on signed sets; between them an impostor with valid CRCs and counters sends plain and
// "signed" commands and sets, authenticators with guessed MACs and freshness, and Session frames.
StreamWriter authServoFreeRunning() {
  StreamWriter out(config(false, CompensationMode::kNone, 2), kAuth);
  can::E2eSender impostor;
  out.endStep();  // the node's Session frame: the host learns its nonce
  out.genuine(kGenuineSession);
  out.endStep();
  out.frame(can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, impostor), kFlagProtect);
  forgedAuthenticator(out, can::kIdHostCommandAuth, 1, 0xDEADBEEF);
  out.endStep();
  genuineCommand(out, HostRequest::kEnable);
  out.endStep();
  for (int period = 0; period < 40; ++period) {
    if (period % 2 == 0) genuineSet(out, static_cast<std::int8_t>(20 - period / 2), -10);
    if (period % 5 == 1) {
      FeatureSet spoof = featuresAt(std::uint8_t(200 + period), std::uint16_t(period), 150.0f, 80.0f);
      const auto frames = can::encodeFeatureSet(spoof, impostor);
      out.frames(frames.data(), frames.size(), kFlagProtect);
      forgedAuthenticator(out, can::kIdFeatureAuth, static_cast<std::uint16_t>(period + 1), 0x01020304u * period);
    }
    if (period == 13) forgedSession(out, can::kIdHostSession, 0x123456789ABCull, false);
    if (period == 14) out.genuine(kGenuineSession);  // the host announces again (CanLink's handshake does)
    if (period == 27) forgedAuthenticator(out, can::kIdSyncAuth, 7, 0);
    if (period % 10 == 9) genuineCommand(out, HostRequest::kKeepAlive);
    out.endStep();
  }
  genuineCommand(out, HostRequest::kStop);
  out.endStep();
  out.idle(60);
  return out;
}

// Bus-synchronous and authenticated: signed Syncs step the node; a Sync whose authenticator is
// withheld does not, until it is replayed; a forged Sync authenticator; GMR mode set by a signed
// command.
StreamWriter authSyncLockstep() {
  StreamWriter out(config(true, CompensationMode::kNone, 1), kAuth);
  out.endStep();
  out.genuine(kGenuineSession);
  out.endStep();
  genuineCommand(out, HostRequest::kSetMode, CompensationMode::kGmr);
  genuineCommand(out, HostRequest::kEnable);
  out.genuine(kGenuineSync);
  out.endStep();
  for (int period = 0; period < 30; ++period) {
    if (period % 3 == 0) genuineSet(out, 10, 5);
    if (period == 12) {
      out.genuine(kGenuineSync, /*withheld=*/0x02);  // the authenticator kept back: no step
      out.endStep();
      out.genuine(kGenuineReplay, 0);  // delivered late: the step happens now
      out.endStep();
      continue;
    }
    if (period == 20) {
      can::E2eSender impostor;
      out.frame(can::encodeSync(123456u, impostor), kFlagProtect);
      forgedAuthenticator(out, can::kIdSyncAuth, 40, 0xCAFEF00Du);
      out.endStep();
    }
    out.genuine(kGenuineSync);
    out.endStep();
  }
  return out;
}

// Authenticated, nothing genuine at all: every kind of forged traffic, valid CRCs and counters.
// Nothing may enable the controller or make it servo.
StreamWriter authForgedOnly() {
  StreamWriter out(config(false, CompensationMode::kNone, 1, kConfigLambda10), kAuth);
  can::E2eSender impostor;
  out.endStep();
  forgedSession(out, can::kIdHostSession, 0x0000AABBCCDDull, true);
  out.endStep();
  for (int period = 0; period < 12; ++period) {
    out.frame(can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, impostor), kFlagProtect);
    forgedAuthenticator(out, can::kIdHostCommandAuth, static_cast<std::uint16_t>(period), 0x9E3779B9u * period);
    const auto frames = can::encodeFeatureSet(featuresAt(std::uint8_t(period + 1), std::uint16_t(period), 4.0f, 4.0f), impostor);
    out.frames(frames.data(), frames.size(), kFlagProtect);
    forgedAuthenticator(out, can::kIdFeatureAuth, static_cast<std::uint16_t>(period + 1), 0x7F4A7C15u * period);
    if (period % 4 == 3) forgedSession(out, can::kIdHostSession, 0x5A5A5A5A0000ull + period, period % 2 == 0);
    if (period % 5 == 4) forgedAuthenticator(out, can::kIdFeatureAuth, 0xFFFF, 0xFFFFFFFFu);  // nothing held
    out.endStep();
  }
  out.idle(20);
  return out;
}

// Restarts of either side and replays across them: nothing recorded before a restart is taken
// after it, the host redraws for the node's new boot nonce and announces it.
StreamWriter authRestarts() {
  StreamWriter out(config(false, CompensationMode::kNone, 2), kAuth);
  out.endStep();
  out.genuine(kGenuineSession);
  out.endStep();
  genuineCommand(out, HostRequest::kEnable);
  for (int period = 0; period < 10; ++period) {
    genuineSet(out, 12, 12);
    out.endStep();
  }
  out.genuine(kGenuineFirmwareRestart);
  for (int k = 0; k < 6; ++k) out.genuine(kGenuineReplay, static_cast<std::uint8_t>(k));  // the old recording
  out.endStep();
  out.endStep();  // the node announces its boot nonce; the host redraws and answers
  genuineCommand(out, HostRequest::kEnable);
  for (int period = 0; period < 10; ++period) {
    genuineSet(out, 8, 8, period == 4 ? 0x10 : 0);  // one authenticator withheld ...
    if (period == 6) out.genuine(kGenuineReplay, 10);  // ... and delivered after newer sets: refused
    out.endStep();
  }
  out.genuine(kGenuineHostRestart);
  out.endStep();
  out.genuine(kGenuineSession);  // the host's new boot nonce: the node redraws
  out.endStep();
  out.endStep();
  out.genuine(kGenuineSession);
  genuineCommand(out, HostRequest::kEnable);
  for (int period = 0; period < 10; ++period) {
    genuineSet(out, 4, 4);
    out.endStep();
  }
  out.idle(10);
  return out;
}

// The host under attack: forged twist pairs and twist authenticators, forged firmware Session
// frames (boot and not), replays and mutations of the node's own frames reach the genuine host.
StreamWriter authAttackHost() {
  StreamWriter out(config(false, CompensationMode::kNone, 2), kAuth | kLinkAttackHost);
  can::E2eSender impostor;
  out.endStep();
  out.genuine(kGenuineSession);
  out.endStep();
  genuineCommand(out, HostRequest::kEnable);
  const float twist[kTwistDim] = {0.2f, -0.1f, 0.05f, 0.0f, 0.3f, -0.3f};
  for (int period = 0; period < 24; ++period) {
    genuineSet(out, 16, -6);
    if (period % 4 == 1) {
      const auto pair = can::encodeTwist(twist, static_cast<std::uint8_t>(period), impostor);
      out.frames(pair.data(), pair.size(), kFlagProtect);
      forgedAuthenticator(out, can::kIdTwistAuth, static_cast<std::uint16_t>(period), 0x31415926u);
    }
    if (period % 4 == 2) out.genuine(kGenuineReplayNode, 2);  // a twist authenticator again
    if (period % 4 == 3) out.genuine(kGenuineReplayNode, 4, 0, kFlagFixCrc, {3, 0x01});  // a mutated half
    if (period == 10) forgedSession(out, can::kIdFirmwareSession, 0x0BADC0FFEE00ull, true);
    if (period == 11) forgedSession(out, can::kIdFirmwareSession, 0x00000000F00Dull, false);
    ControllerStatus status{ControllerState::kServoing, StopReason::kNone, CompensationMode::kNone, true, 0, 0, 0};
    status.authenticated = true;
    if (period == 15) out.frame(can::encodeStatus(status, impostor), kFlagProtect);
    out.endStep();
  }
  out.idle(20);
  return out;
}

// Authenticated without a key: the node refuses whatever comes (Status: safe stop, missing key).
StreamWriter authMissingKey() {
  StreamWriter out(config(false, CompensationMode::kNone, 1, kConfigStartEnabled), kAuth | kLinkNoKey);
  can::E2eSender impostor;
  for (int period = 0; period < 12; ++period) {
    out.frame(can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, impostor));
    const auto frames = can::encodeFeatureSet(featuresAt(std::uint8_t(period + 1), 0, 3.0f, 3.0f), impostor);
    out.frames(frames.data(), frames.size());
    forgedSession(out, can::kIdHostSession, 0x42, true);
    out.endStep();
  }
  return out;
}

// A forged host Session frame (another nonce) while servoing, then the genuine host announces its
// own nonce again: the node re-keys its twists to the host's nonce and counts their freshness from
// 1 under a key it had already signed under (docs/fuzzing.md, "Resolved: a re-key …"; traps with ILVS_FUZZ_STRICT=1).
StreamWriter authSessionRekey() {
  StreamWriter out(config(false, CompensationMode::kNone, 2), kAuth);
  out.endStep();
  out.genuine(kGenuineSession);
  out.endStep();
  genuineCommand(out, HostRequest::kEnable);
  for (int period = 0; period < 8; ++period) {
    genuineSet(out, 10, 10);
    out.endStep();
  }
  // Twice each: the impostor's first counter repeats the host's (refused), and then the host's
  // repeats the impostor's.
  forgedSession(out, can::kIdHostSession, 0x0000DEADBEEFull, false);
  forgedSession(out, can::kIdHostSession, 0x0000DEADBEEFull, false);
  out.endStep();
  out.genuine(kGenuineSession);
  out.genuine(kGenuineSession);
  out.endStep();
  for (int period = 0; period < 12; ++period) {
    genuineSet(out, 10, 10);
    out.endStep();
  }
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
                  write(dir, "host_bound.bin", hostBound()) &&
                  write(dir, "auth_servo_free_running.bin", authServoFreeRunning()) &&
                  write(dir, "auth_sync_lockstep.bin", authSyncLockstep()) &&
                  write(dir, "auth_forged_only.bin", authForgedOnly()) && write(dir, "auth_restarts.bin", authRestarts()) &&
                  write(dir, "auth_attack_host.bin", authAttackHost()) &&
                  write(dir, "auth_missing_key.bin", authMissingKey()) &&
                  write(dir, "auth_session_rekey.bin", authSessionRekey());
  if (!ok) {
    std::fprintf(stderr, "%s: cannot write into %s\n", argv[0], dir.c_str());
    return 1;
  }
  return 0;
}
