// Message authentication: session keys, freshness and MACs (see authentication.hpp).
#include "ilvs/protocol/authentication.hpp"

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

}  // namespace

std::size_t featureSetAuthFields(std::uint8_t sequence, std::uint16_t camera_time_ms, const std::uint16_t (&raw_px)[kFeatureDim],
                                 std::uint8_t (&out)[kMaxAuthFieldBytes]) {
  out[0] = sequence;
  putLe(&out[1], camera_time_ms, 2);
  for (int i = 0; i < kFeatureDim; ++i) putLe(&out[3 + 2 * i], raw_px[i], 2);
  return 3 + 2 * kFeatureDim;
}

std::size_t hostCommandAuthFields(const HostCommand& command, std::uint8_t (&out)[kMaxAuthFieldBytes]) {
  out[0] = static_cast<std::uint8_t>(command.request);
  out[1] = static_cast<std::uint8_t>(command.mode);
  return 2;
}

std::size_t syncAuthFields(std::uint32_t host_time_us, std::uint8_t (&out)[kMaxAuthFieldBytes]) {
  putLe(out, host_time_us, 4);
  return 4;
}

std::size_t twistPairAuthFields(const std::int16_t (&raw)[kTwistDim], std::uint8_t (&out)[kMaxAuthFieldBytes]) {
  for (int i = 0; i < kTwistDim; ++i) putLe(&out[2 * i], static_cast<std::uint16_t>(raw[i]), 2);
  return 2 * kTwistDim;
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
  if (!peer_known_ || peer.nonce != peer_.nonce) {
    peer_known_ = true;
    peer_ = peer;
    for (int g = 0; g < kAuthGroupCount; ++g) {
      const auto group = static_cast<AuthGroup>(g);
      if (sentBy(role_, group)) keyGroup(group, peer.nonce);
    }
  }
  return redrew;
}

std::size_t SessionAuth::macInput(const std::uint8_t* fields, std::size_t length, std::uint32_t freshness,
                                  std::uint8_t (&out)[kMaxAuthFieldBytes + 4]) {
  if (length > kMaxAuthFieldBytes) length = kMaxAuthFieldBytes;
  for (std::size_t i = 0; i < length; ++i) out[i] = fields[i];
  putLe(&out[length], freshness, 4);
  return length + 4;
}

bool SessionAuth::sign(AuthGroup group, const std::uint8_t* fields, std::size_t length, CanFrame& authenticator) {
  if (!canSend() || !sentBy(role_, group)) return false;
  const int g = groupIndex(group);
  const std::uint32_t freshness = ++freshness_[g];
  std::uint8_t input[kMaxAuthFieldBytes + 4];
  crypto::AesBlock mac;
  group_keys_[g].compute(input, macInput(fields, length, freshness, input), mac);
  putLe(&authenticator.data[2], freshness & 0xFFFFu, 2);
  for (std::size_t i = 0; i < kMacBytes; ++i) authenticator.data[4 + i] = mac[i];
  return true;
}

AuthVerdict SessionAuth::verify(AuthGroup group, const std::uint8_t* fields, std::size_t length,
                                const CanFrame& authenticator) {
  if (!started_ || sentBy(role_, group)) return AuthVerdict::kNotKeyed;
  const int g = groupIndex(group);
  // The full freshness: the smallest value above the last accepted one with the frame's low 16 bits.
  const std::uint32_t last = freshness_[g];
  const auto low = static_cast<std::uint32_t>(getLe(&authenticator.data[2], 2));
  std::uint32_t freshness = (last & 0xFFFF0000u) | low;
  if (freshness <= last) freshness += 0x10000u;
  if (freshness <= last) return AuthVerdict::kBadMac;  // 2^32 frames in one session: the session is used up
  std::uint8_t input[kMaxAuthFieldBytes + 4];
  if (!group_keys_[g].verify(input, macInput(fields, length, freshness, input), &authenticator.data[4], kMacBytes)) {
    return AuthVerdict::kBadMac;
  }
  freshness_[g] = freshness;
  accepted_since_draw_ = true;
  return AuthVerdict::kAuthentic;
}

}  // namespace ilvs::can
