// Message authentication: session keys, freshness and MACs (see authentication.hpp).
#include "ilvs/protocol/authentication.hpp"

#include <cstring>

namespace ilvs::can {
namespace {

constexpr std::uint8_t kLabelGroupKey = 0x01;  // K_g = CMAC(K, 0x01 ‖ data ID ‖ nonce)
constexpr std::uint8_t kLabelNonce = 0x02;     // N_i = CMAC(K, 0x02 ‖ boot seed ‖ i)

void putLe(std::uint8_t* out, std::uint64_t value, int bytes) {
  for (int i = 0; i < bytes; ++i) out[i] = static_cast<std::uint8_t>(value >> (8 * i));
}
std::uint64_t getLe(const std::uint8_t* in, int bytes) {
  std::uint64_t value = 0;
  for (int i = 0; i < bytes; ++i) value |= static_cast<std::uint64_t>(in[i]) << (8 * i);
  return value;
}

int groupIndex(AuthGroup group) { return static_cast<int>(group); }

// A 32-bit value little-endian at `out` (one word store where the target is little-endian).
void putLe32(std::uint8_t* out, std::uint32_t value) {
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
  std::memcpy(out, &value, sizeof value);
#else
  putLe(out, value, 4);
#endif
}

// The fields of each group at `out` (kMaxAuthFieldBytes of room); returns their length.
std::size_t putFeatureSetFields(std::uint8_t sequence, std::uint16_t camera_time_ms,
                                const std::uint16_t (&raw_px)[kFeatureDim], std::uint8_t* out) {
  out[0] = sequence;
  out[1] = static_cast<std::uint8_t>(camera_time_ms);
  out[2] = static_cast<std::uint8_t>(camera_time_ms >> 8);
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
  std::memcpy(&out[3], raw_px, sizeof raw_px);  // the u16 values little-endian, as they are in memory
#else
  for (int i = 0; i < kFeatureDim; ++i) putLe(&out[3 + 2 * i], raw_px[i], 2);
#endif
  return 3 + 2 * kFeatureDim;
}

std::size_t putHostCommandFields(const HostCommand& command, std::uint8_t* out) {
  out[0] = static_cast<std::uint8_t>(command.request);
  out[1] = static_cast<std::uint8_t>(command.mode);
  return 2;
}

std::size_t putSyncFields(std::uint32_t host_time_us, std::uint8_t* out) {
  putLe32(out, host_time_us);
  return 4;
}

std::size_t putTwistPairFields(const std::int16_t (&raw)[kTwistDim], std::uint8_t* out) {
  for (int i = 0; i < kTwistDim; ++i) putLe(&out[2 * i], static_cast<std::uint16_t>(raw[i]), 2);
  return 2 * kTwistDim;
}

}  // namespace

std::size_t featureSetAuthFields(std::uint8_t sequence, std::uint16_t camera_time_ms, const std::uint16_t (&raw_px)[kFeatureDim],
                                 std::uint8_t (&out)[kMaxAuthFieldBytes]) {
  return putFeatureSetFields(sequence, camera_time_ms, raw_px, out);
}

std::size_t hostCommandAuthFields(const HostCommand& command, std::uint8_t (&out)[kMaxAuthFieldBytes]) {
  return putHostCommandFields(command, out);
}

std::size_t syncAuthFields(std::uint32_t host_time_us, std::uint8_t (&out)[kMaxAuthFieldBytes]) {
  return putSyncFields(host_time_us, out);
}

std::size_t twistPairAuthFields(const std::int16_t (&raw)[kTwistDim], std::uint8_t (&out)[kMaxAuthFieldBytes]) {
  return putTwistPairFields(raw, out);
}

std::size_t featureSetAuthFields(std::uint8_t sequence, std::uint16_t camera_time_ms, const std::uint16_t (&raw_px)[kFeatureDim],
                                 MacInput& out) {
  return out.length = putFeatureSetFields(sequence, camera_time_ms, raw_px, out.bytes);
}

std::size_t hostCommandAuthFields(const HostCommand& command, MacInput& out) {
  return out.length = putHostCommandFields(command, out.bytes);
}

std::size_t syncAuthFields(std::uint32_t host_time_us, MacInput& out) {
  return out.length = putSyncFields(host_time_us, out.bytes);
}

std::size_t twistPairAuthFields(const std::int16_t (&raw)[kTwistDim], MacInput& out) {
  return out.length = putTwistPairFields(raw, out.bytes);
}

std::size_t twistPairAuthFields(const CanFrame& linear, const CanFrame& angular, MacInput& out) {
  std::memcpy(&out.bytes[0], &linear.data[2], 6);  // vx vy vz
  std::memcpy(&out.bytes[6], &angular.data[2], 6);  // ωx ωy ωz
  return out.length = 2 * kTwistDim;
}

void SessionAuth::start(AuthRole role, const crypto::AesKey& key, std::uint64_t boot_seed) {
  *this = SessionAuth{};
  role_ = role;
  master_.setKey(key);
  boot_seed_ = boot_seed;
  started_ = true;
  drawOwnNonce();
}

void SessionAuth::drawOwnNonce() {
  std::uint8_t input[13];
  input[0] = kLabelNonce;
  putLe(&input[1], boot_seed_, 8);
  putLe(&input[9], own_draw_, 4);
  crypto::AesBlock mac;
  master_.compute(input, sizeof input, mac);
  own_nonce_ = getLe(mac.data(), 6);
  accepted_since_draw_ = false;
  for (int g = 0; g < kAuthGroupCount; ++g) {
    const auto group = static_cast<AuthGroup>(g);
    if (!sentBy(role_, group)) keyGroup(group, own_nonce_);
  }
}

void SessionAuth::keyGroup(AuthGroup group, std::uint64_t receiver_nonce) {
  std::uint8_t input[9];
  input[0] = kLabelGroupKey;
  putLe(&input[1], dataIdOf(authenticatorIdOf(group)), 2);
  putLe(&input[3], receiver_nonce & kNonceMask, 6);
  crypto::AesBlock derived;
  master_.compute(input, sizeof input, derived);
  crypto::AesKey group_key;
  for (std::size_t i = 0; i < group_key.size(); ++i) group_key[i] = derived[i];
  group_keys_[groupIndex(group)].setKey(group_key);
  freshness_[groupIndex(group)] = 0;
}

bool SessionAuth::onPeerAnnouncement(const SessionAnnouncement& peer) {
  if (!started_) return false;
  bool redrew = false;
  // The peer restarted (a boot nonce this node has not answered yet): its counters start again at
  // 1, so this node's receive session must be new too, unless nothing was accepted under it.
  if (peer.boot && (!peer_boot_seen_ || peer.nonce != peer_boot_nonce_)) {
    peer_boot_seen_ = true;
    peer_boot_nonce_ = peer.nonce;
    if (accepted_since_draw_) {
      ++own_draw_;
      drawOwnNonce();
      redrew = true;
    }
  }
  // A new peer nonce (a peer that just started, or redrew): this node's senders rekey, and it
  // announces its own nonce at once, which that peer may not have heard yet.
  const bool new_peer_nonce = !peer_known_ || peer.nonce != peer_.nonce;
  if (new_peer_nonce) {
    peer_known_ = true;
    peer_ = peer;
    for (int g = 0; g < kAuthGroupCount; ++g) {
      const auto group = static_cast<AuthGroup>(g);
      if (sentBy(role_, group)) keyGroup(group, peer.nonce);
    }
  }
  return redrew || new_peer_nonce;
}

void SessionAuth::prepare(const std::uint8_t* fields, std::size_t length, MacInput& input) {
  if (length > kMaxAuthFieldBytes) length = kMaxAuthFieldBytes;
  for (std::size_t i = 0; i < length; ++i) input.bytes[i] = fields[i];
  input.length = length;
}

bool SessionAuth::sign(AuthGroup group, const std::uint8_t* fields, std::size_t length, CanFrame& authenticator) {
  MacInput input;
  prepare(fields, length, input);
  return signPrepared(group, input, authenticator);
}

AuthVerdict SessionAuth::verify(AuthGroup group, const std::uint8_t* fields, std::size_t length,
                                const CanFrame& authenticator) {
  MacInput input;
  prepare(fields, length, input);
  return verifyPrepared(group, input, authenticator);
}

// CMAC input: fields ‖ freshness (LE 32), the freshness written after the fields in place.
bool SessionAuth::signPrepared(AuthGroup group, MacInput& input, CanFrame& authenticator) {
  if (!canSend() || !sentBy(role_, group)) return false;
  const int g = groupIndex(group);
  const std::uint32_t freshness = ++freshness_[g];
  const std::size_t length = input.length < kMaxAuthFieldBytes ? input.length : kMaxAuthFieldBytes;
  putLe32(&input.bytes[length], freshness);
  crypto::AesBlock mac;
  group_keys_[g].computeZeroPadded(input.bytes, length + kFreshnessBytes, mac);
  putLe(&authenticator.data[2], freshness & 0xFFFFu, 2);
  std::memcpy(&authenticator.data[4], mac.data(), kMacBytes);
  return true;
}

AuthVerdict SessionAuth::verifyPrepared(AuthGroup group, MacInput& input, const CanFrame& authenticator) {
  if (!started_ || sentBy(role_, group)) return AuthVerdict::kNotKeyed;
  const int g = groupIndex(group);
  // The full freshness: the smallest value above the last accepted one with the frame's low 16 bits.
  const std::uint32_t last = freshness_[g];
  const auto low = static_cast<std::uint32_t>(getLe(&authenticator.data[2], 2));
  std::uint32_t freshness = (last & 0xFFFF0000u) | low;
  if (freshness <= last) freshness += 0x10000u;
  if (freshness <= last) return AuthVerdict::kBadMac;  // 2^32 frames in one session: the session is used up
  const std::size_t length = input.length < kMaxAuthFieldBytes ? input.length : kMaxAuthFieldBytes;
  putLe32(&input.bytes[length], freshness);
  if (!group_keys_[g].verifyZeroPadded(input.bytes, length + kFreshnessBytes, &authenticator.data[4], kMacBytes)) {
    // A genuine sender behind this receiver's count: its counter started again at 1 under this
    // nonce (a forged Session frame made it rekey away and back), or an early frame replayed. Either
    // way a new receive session ends it at once, instead of refusing the sender until its count
    // catches up. (Checked only where the MAC failed: a second CMAC, at the low 16 bits as the count.)
    if (low != 0 && low <= last) {
      putLe32(&input.bytes[length], low);
      if (group_keys_[g].verifyZeroPadded(input.bytes, length + kFreshnessBytes, &authenticator.data[4], kMacBytes)) {
        ++own_draw_;
        drawOwnNonce();
        return AuthVerdict::kStaleSender;
      }
    }
    return AuthVerdict::kBadMac;
  }
  freshness_[g] = freshness;
  accepted_since_draw_ = true;
  return AuthVerdict::kAuthentic;
}

}  // namespace ilvs::can
