// Message authentication of the CAN protocol (SecOC-style, classic CAN): the session keys, the
// freshness values and the MACs of the authenticator frames. docs/protocol.md, "Message
// authentication", is its prose and its threat model; this is its one definition.
//
// - Four authenticated groups: a feature set (4 corner frames), a HostCommand, a Sync (host → fw)
//   and a twist pair (fw → host). Each group's data frames are followed by one authenticator frame:
//   bytes 2–3 the low 16 bits of the group's 32-bit freshness value, bytes 4–7 the first 32 bits of
//   AES-128-CMAC(K_g, fields ‖ freshness) (NIST SP 800-38B). `fields` are the group's decoded
//   field values (the *AuthFields functions below), not the frames' E2E bytes.
// - Keys: K_g = CMAC(K, 0x01 ‖ authenticator data ID ‖ receiver's nonce): one key per group and
//   per receiver session. The data ID enters through the key, which keeps a twist pair's MAC input
//   (12 bytes + 4 of freshness) one AES block.
// - Freshness: the receiver draws a 48-bit nonce at start (its boot nonce) and announces it in its
//   Session frame; its receive keys come from it, so nothing recorded before its restart verifies
//   after it. Within a session each group's freshness only goes up (replay and reordering fail).
//   A sender restarted under the same receiver session counts from 1 again: the receiver, seeing
//   the sender's new boot nonce, draws a fresh nonce of its own (a redraw, announced as such, which
//   does not make the peer redraw in turn).
// - Nonces: N_i = the first 48 bits of CMAC(K, 0x02 ‖ boot seed ‖ i), i = 0 at start, 1, 2, … at
//   redraws. The port supplies a boot seed that never repeats under one key (a hardware random
//   number, or a boot counter kept in non-volatile memory).
//
// No heap, no exceptions; the key is never copied out. Real-time: sign/verify cost one AES block
// per 16 bytes of input plus one; a rekey (start, a peer's new nonce) costs a few blocks more.
#pragma once

#include <cstddef>
#include <cstdint>

#include "ilvs/protocol/aes_cmac.hpp"
#include "ilvs/protocol/can_protocol.hpp"

namespace ilvs::can {

enum class AuthGroup : std::uint8_t { kFeatureSet = 0, kHostCommand = 1, kSync = 2, kTwistPair = 3 };
inline constexpr int kAuthGroupCount = 4;

constexpr std::uint32_t authenticatorIdOf(AuthGroup group) {
  switch (group) {
    case AuthGroup::kFeatureSet: return kIdFeatureAuth;
    case AuthGroup::kHostCommand: return kIdHostCommandAuth;
    case AuthGroup::kSync: return kIdSyncAuth;
    case AuthGroup::kTwistPair: return kIdTwistAuth;
  }
  return kIdFeatureAuth;
}

inline constexpr std::size_t kMacBytes = 4;               // MAC truncated to 32 bits on the bus
inline constexpr std::uint64_t kNonceMask = (std::uint64_t{1} << 48) - 1;
inline constexpr std::size_t kMaxAuthFieldBytes = 19;     // a feature set's fields

// The bytes each group's MAC covers before its freshness (little-endian fields).
// Feature set: sequence (1), camera time ms (2), u0 v0 … u3 v3 raw (16) = 19 bytes.
std::size_t featureSetAuthFields(std::uint8_t sequence, std::uint16_t camera_time_ms, const std::uint16_t (&raw_px)[kFeatureDim],
                                 std::uint8_t (&out)[kMaxAuthFieldBytes]);
// HostCommand: request (1), mode (1) = 2 bytes.
std::size_t hostCommandAuthFields(const HostCommand& command, std::uint8_t (&out)[kMaxAuthFieldBytes]);
// Sync: host time µs (4) = 4 bytes.
std::size_t syncAuthFields(std::uint32_t host_time_us, std::uint8_t (&out)[kMaxAuthFieldBytes]);
// Twist pair: vx vy vz ωx ωy ωz raw (12) = 12 bytes.
std::size_t twistPairAuthFields(const std::int16_t (&raw)[kTwistDim], std::uint8_t (&out)[kMaxAuthFieldBytes]);

// A group's MAC input laid out in place: the fields in bytes [0, length) (the layouts above), and
// after them the 4 bytes of freshness that SessionAuth::signPrepared / verifyPrepared write and
// CMAC's padding (Cmac::computeZeroPadded): whole AES blocks, zero as constructed. The real-time
// path lays the fields out there once (sign and verify copy theirs in). One use per MacInput.
inline constexpr std::size_t kFreshnessBytes = 4;
inline constexpr std::size_t kMaxMacInputBytes = kMaxAuthFieldBytes + kFreshnessBytes;
struct MacInput {
  std::uint8_t bytes[(kMaxMacInputBytes / crypto::kAesBlockBytes + 1) * crypto::kAesBlockBytes] = {};
  std::size_t length = 0;  // field bytes
};
// The same fields into a MacInput (each sets out.length and returns it).
std::size_t featureSetAuthFields(std::uint8_t sequence, std::uint16_t camera_time_ms, const std::uint16_t (&raw_px)[kFeatureDim],
                                 MacInput& out);
std::size_t hostCommandAuthFields(const HostCommand& command, MacInput& out);
std::size_t syncAuthFields(std::uint32_t host_time_us, MacInput& out);
std::size_t twistPairAuthFields(const std::int16_t (&raw)[kTwistDim], MacInput& out);
// A twist pair's fields from its two encoded frames (TwistLinear, TwistAngular): their bytes 2–7
// are the raw values, little-endian, as the layout above.
std::size_t twistPairAuthFields(const CanFrame& linear, const CanFrame& angular, MacInput& out);

// Which side of the link a node is: it receives the other side's groups and signs its own.
enum class AuthRole : std::uint8_t { kFirmware, kHost };
constexpr bool sentBy(AuthRole role, AuthGroup group) {
  return (group == AuthGroup::kTwistPair) == (role == AuthRole::kFirmware);
}

// What a Session frame carries: the sender's receive nonce, and whether it is its boot nonce.
struct SessionAnnouncement {
  std::uint64_t nonce = 0;  // 48 bits
  bool boot = false;
};

enum class AuthVerdict : std::uint8_t {
  kAuthentic,  // MAC good at a freshness above the last accepted one: committed
  kBadMac,     // MAC or freshness wrong (forged, replayed, reordered, or another session's)
  kStaleSender,  // genuine, but behind the last accepted freshness: the node redrew its nonce (announce it)
  kNotKeyed,   // the group is not this node's to verify, or no session is running
};

class SessionAuth {
 public:
  // Starts a session: draws the boot nonce, keys the groups this node receives. Sending waits for
  // the peer's announcement.
  void start(AuthRole role, const crypto::AesKey& key, std::uint64_t boot_seed);
  bool started() const { return started_; }

  SessionAnnouncement announcement() const { return {own_nonce_, own_draw_ == 0}; }

  // The peer's Session frame. A new peer nonce keys the groups this node sends (freshness from 1);
  // a new boot nonce of the peer also makes this node redraw its own nonce if it has accepted
  // anything under it. Returns true if the node should announce its nonce at once: it redrew, or
  // the peer's nonce is new to it (that peer may have missed the earlier announcements).
  bool onPeerAnnouncement(const SessionAnnouncement& peer);

  // The peer's nonce is known: this node's groups can be signed.
  bool canSend() const { return started_ && peer_known_; }

  // Fills bytes 2–7 of an authenticator frame of `group` (a group this node sends) for `fields`,
  // and advances the group's freshness. False (frame untouched) if it cannot send yet.
  bool sign(AuthGroup group, const std::uint8_t* fields, std::size_t length, CanFrame& authenticator);

  // Checks an authenticator frame of `group` (a group this node receives) against `fields`; on
  // success the group's freshness moves to the frame's. The compare takes the same time whatever
  // differs.
  AuthVerdict verify(AuthGroup group, const std::uint8_t* fields, std::size_t length, const CanFrame& authenticator);

  // The same with the fields already in `input` (its freshness bytes are written here): no copy.
  bool signPrepared(AuthGroup group, MacInput& input, CanFrame& authenticator);
  AuthVerdict verifyPrepared(AuthGroup group, MacInput& input, const CanFrame& authenticator);

 private:
  void drawOwnNonce();
  void keyGroup(AuthGroup group, std::uint64_t receiver_nonce);
  // Copies `fields` (at most kMaxAuthFieldBytes) into `input`.
  static void prepare(const std::uint8_t* fields, std::size_t length, MacInput& input);

  bool started_ = false;
  AuthRole role_ = AuthRole::kFirmware;
  crypto::Cmac master_{};
  std::uint64_t boot_seed_ = 0;
  std::uint32_t own_draw_ = 0;  // 0: the boot nonce
  std::uint64_t own_nonce_ = 0;
  bool accepted_since_draw_ = false;
  bool peer_known_ = false;
  SessionAnnouncement peer_{};
  bool peer_boot_seen_ = false;
  std::uint64_t peer_boot_nonce_ = 0;  // the peer boot nonce this node last redrew for
  crypto::Cmac group_keys_[kAuthGroupCount]{};
  std::uint32_t freshness_[kAuthGroupCount] = {};  // received groups: the last accepted; sent: the last sent
};

// Session frame (each side's own ID, kIdHostSession or kIdFirmwareSession): bit 12 the boot flag,
// bits 13–15 reserved 0, bytes 2–7 the nonce (LE 48).
CanFrame encodeSession(std::uint32_t id, const SessionAnnouncement& announcement, E2eSender& tx);
// An authenticator frame of `group` signed by `auth`; false if `auth` cannot send yet.
bool encodeAuthenticator(AuthGroup group, const std::uint8_t* fields, std::size_t length, SessionAuth& auth,
                         E2eSender& tx, CanFrame& out);
// The same for fields already laid out in `input` (SessionAuth::signPrepared).
bool encodeAuthenticator(AuthGroup group, MacInput& input, SessionAuth& auth, E2eSender& tx, CanFrame& out);

// A host's authenticated groups as they go on the bus: the data frames, then their authenticator.
// Each returns the number of frames written, 0 if `auth` cannot send yet (nothing unauthenticated
// goes out).
std::size_t encodeFeatureSetAuthenticated(const FeatureSet& set, E2eSender& tx, SessionAuth& auth,
                                          CanFrame (&out)[kCorners + 1]);
std::size_t encodeHostCommandAuthenticated(const HostCommand& command, E2eSender& tx, SessionAuth& auth,
                                           CanFrame (&out)[2]);
std::size_t encodeSyncAuthenticated(std::uint32_t host_time_us, E2eSender& tx, SessionAuth& auth, CanFrame (&out)[2]);

}  // namespace ilvs::can
