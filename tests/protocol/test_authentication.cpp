// Authenticated frames (authentication.hpp): nothing is used before its MAC verifies, forgeries and
// replays are counted and dropped, also across a restart of either side, and a node with valid
// CRCs and counters but without the key changes nothing.
#include "ilvs/protocol/authentication.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "ilvs/protocol/can_protocol.hpp"

namespace ilvs::can {
namespace {

crypto::AesKey testKey(std::uint8_t first = 0x2B) {
  crypto::AesKey key{};
  for (std::size_t i = 0; i < key.size(); ++i) key[i] = static_cast<std::uint8_t>(first + 13 * i);
  return key;
}

FeatureSet featureSet(std::uint8_t sequence, float offset_px = 0) {
  FeatureSet set{};
  set.sequence = sequence;
  set.camera_time_ms = static_cast<std::uint16_t>(33u * sequence);
  for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = 500.0f + 40.0f * static_cast<float>(i) + offset_px;
  return set;
}

// Both ends of an authenticated link, the receivers wired to their nodes' sessions.
struct Link {
  SessionAuth fw_auth, host_auth;
  ControllerRx fw_rx;
  HostRx host_rx;
  E2eSender host_tx, fw_tx;

  explicit Link(std::uint64_t fw_seed = 1, std::uint64_t host_seed = 2, const crypto::AesKey& key = testKey()) {
    fw_auth.start(AuthRole::kFirmware, key, fw_seed);
    host_auth.start(AuthRole::kHost, key, host_seed);
    fw_rx.authenticateWith(&fw_auth);
    host_rx.authenticateWith(&host_auth);
    exchangeSessions();
  }
  // Each side's Session frame through the other's receiver, three times (a node announces a redraw
  // or a new peer nonce at once, and the firmware answers every host Session frame: two rounds
  // settle any restart).
  void exchangeSessions() {
    for (int round = 0; round < 3; ++round) {
      HostRxEvent host_event;
      EXPECT_EQ(host_rx.accept(encodeSession(kIdFirmwareSession, fw_auth.announcement(), fw_tx), host_event),
                FrameCheck::kOk);
      RxEvent fw_event;
      EXPECT_EQ(fw_rx.accept(encodeSession(kIdHostSession, host_auth.announcement(), host_tx), fw_event),
                FrameCheck::kOk);
      EXPECT_TRUE(fw_event.announce_session) << "every host Session frame is answered";
    }
  }
  std::vector<CanFrame> signedSet(const FeatureSet& set) {
    CanFrame frames[kCorners + 1];
    const std::size_t n = encodeFeatureSetAuthenticated(set, host_tx, host_auth, frames);
    return {frames, frames + n};
  }
  std::vector<CanFrame> signedTwist(const float (&twist)[kTwistDim], std::uint8_t pair_sequence) {
    std::vector<CanFrame> frames;
    const auto pair = encodeTwist(twist, pair_sequence, fw_tx);
    frames.assign(pair.begin(), pair.end());
    std::int16_t raw[kTwistDim];
    for (int i = 0; i < kTwistDim; ++i) raw[i] = quantizeTwist(twist[i]);
    std::uint8_t fields[kMaxAuthFieldBytes];
    CanFrame authenticator{};
    if (encodeAuthenticator(AuthGroup::kTwistPair, fields, twistPairAuthFields(raw, fields), fw_auth, fw_tx, authenticator)) {
      frames.push_back(authenticator);
    }
    return frames;
  }
  // Feeds frames to the firmware; the feature sets that came out.
  std::vector<FeatureSet> toFirmware(const std::vector<CanFrame>& frames, std::vector<HostCommand>* commands = nullptr,
                                     std::vector<std::uint32_t>* syncs = nullptr) {
    std::vector<FeatureSet> sets;
    for (const CanFrame& frame : frames) {
      RxEvent event;
      fw_rx.accept(frame, event);
      if (event.has_features) sets.push_back(event.features);
      if (event.has_command && commands != nullptr) commands->push_back(event.command);
      if (event.has_sync && syncs != nullptr) syncs->push_back(event.sync_time_us);
    }
    return sets;
  }
  int twistsToHost(const std::vector<CanFrame>& frames, std::vector<std::vector<float>>* twists = nullptr) {
    int count = 0;
    for (const CanFrame& frame : frames) {
      HostRxEvent event;
      host_rx.accept(frame, event);
      if (event.has_twist) {
        ++count;
        if (twists != nullptr) twists->emplace_back(event.twist, event.twist + kTwistDim);
      }
    }
    return count;
  }
};

TEST(Authentication, AnAuthenticFeatureSetIsReleasedOnlyByItsAuthenticator) {
  Link link;
  const std::vector<CanFrame> frames = link.signedSet(featureSet(1));
  ASSERT_EQ(frames.size(), 5u);
  EXPECT_EQ(frames[4].id, kIdFeatureAuth);
  // The four corners alone: held, not used.
  EXPECT_TRUE(link.toFirmware({frames.begin(), frames.begin() + 4}).empty());
  const std::vector<FeatureSet> sets = link.toFirmware({frames[4]});
  ASSERT_EQ(sets.size(), 1u);
  EXPECT_EQ(sets[0].sequence, 1);
  EXPECT_FLOAT_EQ(sets[0].corners_px[3], 620.0f);
  EXPECT_EQ(link.fw_rx.rejects().total(), 0u);
}

TEST(Authentication, CommandsAndSyncsToo) {
  Link link;
  std::vector<CanFrame> frames;
  CanFrame pair[2];
  ASSERT_EQ(encodeHostCommandAuthenticated({HostRequest::kSetMode, CompensationMode::kKalman}, link.host_tx,
                                           link.host_auth, pair), 2u);
  frames.insert(frames.end(), pair, pair + 2);
  ASSERT_EQ(encodeSyncAuthenticated(123456u, link.host_tx, link.host_auth, pair), 2u);
  std::vector<HostCommand> commands;
  std::vector<std::uint32_t> syncs;
  // The Sync without its authenticator does nothing yet.
  link.toFirmware({frames[0], frames[1], pair[0]}, &commands, &syncs);
  ASSERT_EQ(commands.size(), 1u);
  EXPECT_EQ(commands[0].mode, CompensationMode::kKalman);
  EXPECT_TRUE(syncs.empty());
  link.toFirmware({pair[1]}, &commands, &syncs);
  ASSERT_EQ(syncs.size(), 1u);
  EXPECT_EQ(syncs[0], 123456u);
}

TEST(Authentication, AChangedFieldOrAForgedMacIsCountedAndNeverUsed) {
  Link link;
  for (int byte = 2; byte < 8; ++byte) {
    std::vector<CanFrame> frames = link.signedSet(featureSet(static_cast<std::uint8_t>(byte)));
    // One corner's pixel changed by a sender that knows the protocol: CRC recomputed, MAC cannot be.
    frames[2].data[byte] ^= 0x01;
    protect(frames[2], counterOf(frames[2]));
    const std::uint32_t before = link.fw_rx.rejects().unauthenticated;
    EXPECT_TRUE(link.toFirmware(frames).empty()) << byte;
    EXPECT_EQ(link.fw_rx.rejects().unauthenticated, before + 1) << byte;
  }
  for (int byte = 2; byte < 8; ++byte) {
    std::vector<CanFrame> frames = link.signedSet(featureSet(static_cast<std::uint8_t>(10 + byte)));
    frames[4].data[byte] ^= 0x80;  // the freshness or the MAC itself
    protect(frames[4], counterOf(frames[4]));
    EXPECT_TRUE(link.toFirmware(frames).empty()) << byte;
  }
  EXPECT_EQ(link.fw_rx.rejects().unauthenticated, 12u);
  EXPECT_EQ(link.fw_rx.rejects().bad_crc, 0u);
  // The link goes on: the next genuine set is taken.
  EXPECT_EQ(link.toFirmware(link.signedSet(featureSet(40))).size(), 1u);
}

TEST(Authentication, AnotherKeyVerifiesNothing) {
  Link link;
  SessionAuth impostor;
  impostor.start(AuthRole::kHost, testKey(0x11), 2);
  impostor.onPeerAnnouncement(link.fw_auth.announcement());  // it heard the firmware's nonce on the bus
  E2eSender tx;
  CanFrame frames[kCorners + 1];
  ASSERT_EQ(encodeFeatureSetAuthenticated(featureSet(5), tx, impostor, frames), 5u);
  EXPECT_TRUE(link.toFirmware({frames, frames + 5}).empty());
  EXPECT_EQ(link.fw_rx.rejects().unauthenticated, 1u);
}

// A replayed or reordered authentic group is refused; being genuine but behind the count, it also
// makes the firmware start a new session (a denial of one Session round trip, never an acceptance).
TEST(Authentication, AReplayedGroupIsRejectedAndFreshOnesStillPass) {
  Link link;
  const std::vector<CanFrame> first = link.signedSet(featureSet(1));
  ASSERT_EQ(link.toFirmware(first).size(), 1u);
  // The same five frames again (a recording, or a stuck gateway): the freshness is not above the last.
  const std::uint64_t nonce_before = link.fw_auth.announcement().nonce;
  EXPECT_TRUE(link.toFirmware(first).empty());
  EXPECT_EQ(link.fw_rx.rejects().unauthenticated, 1u);
  EXPECT_NE(link.fw_auth.announcement().nonce, nonce_before) << "a new session";
  EXPECT_TRUE(link.toFirmware(first).empty()) << "and the recording is no good in it either";
  link.exchangeSessions();
  // Recorded out of order: an older authentic group after a newer one.
  const std::vector<CanFrame> second = link.signedSet(featureSet(2));
  const std::vector<CanFrame> third = link.signedSet(featureSet(3));
  ASSERT_EQ(link.toFirmware(third).size(), 1u);
  EXPECT_TRUE(link.toFirmware(second).empty());
  EXPECT_EQ(link.fw_rx.rejects().unauthenticated, 3u);
  link.exchangeSessions();
  EXPECT_EQ(link.toFirmware(link.signedSet(featureSet(4))).size(), 1u);
}

TEST(Authentication, FreshnessCarriesAcrossLostFramesAndItsLow16BitsWrapping) {
  Link link;
  int taken = 0;
  // 70000 groups signed, every 997th delivered: the receiver rebuilds the full freshness each time.
  for (int i = 1; i <= 70000; ++i) {
    CanFrame pair[2];
    ASSERT_EQ(encodeSyncAuthenticated(static_cast<std::uint32_t>(i), link.host_tx, link.host_auth, pair), 2u);
    if (i % 997 != 0) continue;
    std::vector<std::uint32_t> syncs;
    link.toFirmware({pair[0], pair[1]}, nullptr, &syncs);
    ASSERT_EQ(syncs.size(), 1u) << i;
    EXPECT_EQ(syncs[0], static_cast<std::uint32_t>(i));
    ++taken;
  }
  EXPECT_EQ(taken, 70);
  EXPECT_EQ(link.fw_rx.rejects().total(), 0u);
}

TEST(Authentication, NothingRecordedBeforeAFirmwareRestartIsAcceptedAfterIt) {
  Link link(/*fw_seed=*/100, /*host_seed=*/200);
  std::vector<CanFrame> recording;
  for (int s = 1; s <= 5; ++s) {
    const std::vector<CanFrame> frames = link.signedSet(featureSet(static_cast<std::uint8_t>(s)));
    recording.insert(recording.end(), frames.begin(), frames.end());
  }
  ASSERT_EQ(link.toFirmware(recording).size(), 5u);
  // The firmware restarts (a new boot seed, as its port must supply), with a fresh receiver.
  link.fw_auth.start(AuthRole::kFirmware, testKey(), 101);
  link.fw_rx = ControllerRx{};
  link.fw_rx.authenticateWith(&link.fw_auth);
  EXPECT_TRUE(link.toFirmware(recording).empty());
  EXPECT_EQ(link.fw_rx.rejects().unauthenticated, 5u);
  // The host hears the new nonce and signs for it: accepted.
  link.exchangeSessions();
  EXPECT_EQ(link.toFirmware(link.signedSet(featureSet(6))).size(), 1u);
  EXPECT_TRUE(link.toFirmware(recording).empty());
}

TEST(Authentication, NothingRecordedBeforeAHostRestartIsAcceptedAfterIt) {
  Link link(100, 200);
  std::vector<CanFrame> recording;
  for (int s = 1; s <= 3; ++s) {
    const std::vector<CanFrame> frames = link.signedSet(featureSet(static_cast<std::uint8_t>(s)));
    recording.insert(recording.end(), frames.begin(), frames.end());
  }
  ASSERT_EQ(link.toFirmware(recording).size(), 3u);
  const std::uint64_t nonce_before = link.fw_auth.announcement().nonce;
  // The host restarts: its senders count from 1 again, under the firmware's unchanged nonce,
  // unless the firmware draws a new one when it hears the host's new boot nonce. It must.
  link.host_auth.start(AuthRole::kHost, testKey(), 201);
  link.host_rx = HostRx{};
  link.host_rx.authenticateWith(&link.host_auth);
  RxEvent event;
  ASSERT_EQ(link.fw_rx.accept(encodeSession(kIdHostSession, link.host_auth.announcement(), link.host_tx), event),
            FrameCheck::kOk);
  EXPECT_TRUE(event.announce_session) << "the firmware redrew and must announce it";
  EXPECT_NE(link.fw_auth.announcement().nonce, nonce_before);
  EXPECT_FALSE(link.fw_auth.announcement().boot);
  // Before the host hears the new nonce, it signs for the old one: freshness 1, 2, … which a
  // receiver that had not redrawn would accept (its last was 3). Rejected.
  EXPECT_TRUE(link.toFirmware(link.signedSet(featureSet(4))).empty());
  link.exchangeSessions();
  EXPECT_EQ(link.toFirmware(link.signedSet(featureSet(5))).size(), 1u);
  EXPECT_TRUE(link.toFirmware(recording).empty());
}

TEST(Authentication, ARedrawDoesNotMakeThePeerRedrawInTurn) {
  Link link(100, 200);
  const float twist[kTwistDim] = {0.01f, 0, 0, 0, 0, 0.02f};
  ASSERT_EQ(link.twistsToHost(link.signedTwist(twist, 0)), 1);
  ASSERT_EQ(link.toFirmware(link.signedSet(featureSet(1))).size(), 1u);
  // Host restarts; the firmware redraws; the host (its own boot nonce unanswered by nobody) hears
  // a redrawn nonce, not a boot one: it rekeys its senders and draws nothing.
  link.host_auth.start(AuthRole::kHost, testKey(), 201);
  link.host_rx = HostRx{};
  link.host_rx.authenticateWith(&link.host_auth);
  const std::uint64_t host_nonce = link.host_auth.announcement().nonce;
  link.exchangeSessions();
  for (int round = 0; round < 5; ++round) {
    ASSERT_EQ(link.toFirmware(link.signedSet(featureSet(static_cast<std::uint8_t>(2 + round)))).size(), 1u);
    ASSERT_EQ(link.twistsToHost(link.signedTwist(twist, static_cast<std::uint8_t>(1 + round))), 1);
    const std::uint64_t fw_nonce = link.fw_auth.announcement().nonce;
    link.exchangeSessions();
    EXPECT_EQ(link.host_auth.announcement().nonce, host_nonce) << round;
    EXPECT_EQ(link.fw_auth.announcement().nonce, fw_nonce) << round;
  }
  EXPECT_EQ(link.fw_rx.rejects().total(), 0u);
  EXPECT_EQ(link.host_rx.rejects().total(), 0u);
}

TEST(Authentication, ReplayedSessionFramesCanDelayButNeverOpenAReplay) {
  Link link(100, 200);
  const CanFrame old_host_session = encodeSession(kIdHostSession, link.host_auth.announcement(), link.host_tx);
  std::vector<CanFrame> recording = link.signedSet(featureSet(1));
  ASSERT_EQ(link.toFirmware(recording).size(), 1u);
  // Host restarts, the link settles on new nonces.
  link.host_auth.start(AuthRole::kHost, testKey(), 201);
  link.exchangeSessions();
  ASSERT_EQ(link.toFirmware(link.signedSet(featureSet(2))).size(), 1u);
  // An attacker replays the host's old Session frame, then the old recording.
  link.toFirmware({old_host_session});
  EXPECT_TRUE(link.toFirmware(recording).empty());
  link.exchangeSessions();
  EXPECT_EQ(link.toFirmware(link.signedSet(featureSet(3))).size(), 1u);
}

// One forged Session frame makes the host rekey away from the firmware's nonce and, when the
// genuine one comes again, back to it with its count at 1: the firmware, whose last accepted count
// is higher, would refuse it until the count caught up. It sees a genuine MAC behind its count and
// starts a new session instead: one set lost, not a session's worth.
TEST(Authentication, ASenderBehindTheReceiversCountIsResolvedByANewSession) {
  Link link;
  for (int s = 1; s <= 100; ++s) ASSERT_EQ(link.toFirmware(link.signedSet(featureSet(static_cast<std::uint8_t>(s)))).size(), 1u);
  HostRxEvent event;
  const SessionAnnouncement forged{0x123456789ABCull, true};
  E2eSender attacker;
  link.host_rx.accept(encodeSession(kIdFirmwareSession, forged, attacker), event);
  link.host_rx.accept(encodeSession(kIdFirmwareSession, link.fw_auth.announcement(), link.fw_tx), event);
  const std::uint64_t nonce_before = link.fw_auth.announcement().nonce;
  // The host's next set counts from 1 again under the firmware's nonce: refused, and the firmware redraws.
  std::vector<CanFrame> frames = link.signedSet(featureSet(101));
  RxEvent fw_event;
  bool announce = false;
  for (const CanFrame& frame : frames) {
    link.fw_rx.accept(frame, fw_event);
    announce = announce || fw_event.announce_session;
    EXPECT_FALSE(fw_event.has_features);
  }
  EXPECT_TRUE(announce) << "a new receive session, to announce at once";
  EXPECT_NE(link.fw_auth.announcement().nonce, nonce_before);
  link.exchangeSessions();
  EXPECT_EQ(link.toFirmware(link.signedSet(featureSet(102))).size(), 1u);
  EXPECT_EQ(link.fw_rx.rejects().unauthenticated, 1u);
}

TEST(Authentication, BootNoncesDifferPerBootSeedAndRedraw) {
  SessionAuth a, b, c;
  a.start(AuthRole::kFirmware, testKey(), 1);
  b.start(AuthRole::kFirmware, testKey(), 2);
  c.start(AuthRole::kFirmware, testKey(0x55), 1);
  EXPECT_TRUE(a.announcement().boot);
  EXPECT_NE(a.announcement().nonce, b.announcement().nonce);
  EXPECT_NE(a.announcement().nonce, c.announcement().nonce);
  EXPECT_LE(a.announcement().nonce, kNonceMask);
  SessionAuth again;
  again.start(AuthRole::kFirmware, testKey(), 1);
  EXPECT_EQ(again.announcement().nonce, a.announcement().nonce) << "a repeated boot seed repeats the nonce: the port must not";
}

TEST(Authentication, TwistPairsToTheHost) {
  Link link;
  const float twist[kTwistDim] = {0.05f, -0.02f, 0.0f, 0.001f, -0.3f, 0.25f};
  std::vector<CanFrame> frames = link.signedTwist(twist, 3);
  ASSERT_EQ(frames.size(), 3u);
  EXPECT_EQ(link.twistsToHost({frames[0], frames[1]}), 0) << "held until its authenticator";
  std::vector<std::vector<float>> got;
  EXPECT_EQ(link.twistsToHost({frames[2]}, &got), 1);
  EXPECT_FLOAT_EQ(got[0][4], twistFromRaw(quantizeTwist(-0.3f)));
  // The host cannot sign twists, the firmware cannot sign feature sets.
  CanFrame frame{};
  std::uint8_t fields[kMaxAuthFieldBytes] = {};
  EXPECT_FALSE(encodeAuthenticator(AuthGroup::kTwistPair, fields, 12, link.host_auth, link.host_tx, frame));
  EXPECT_FALSE(encodeAuthenticator(AuthGroup::kFeatureSet, fields, 19, link.fw_auth, link.fw_tx, frame));
}

TEST(Authentication, NothingIsSentBeforeThePeersNonceIsKnown) {
  SessionAuth host;
  host.start(AuthRole::kHost, testKey(), 9);
  E2eSender tx;
  CanFrame frames[kCorners + 1];
  EXPECT_EQ(encodeFeatureSetAuthenticated(featureSet(1), tx, host, frames), 0u);
  CanFrame pair[2];
  EXPECT_EQ(encodeSyncAuthenticated(1, tx, host, pair), 0u);
  EXPECT_EQ(encodeHostCommandAuthenticated({HostRequest::kEnable, CompensationMode::kNone}, tx, host, pair), 0u);
}

// The attack of docs/protocol.md's threat model: a node that knows the protocol sends its own
// corner frames, CRCs valid and alive counters one ahead of the genuine camera's, just before each
// genuine set. Unauthenticated it replaces the camera; authenticated it changes nothing.
std::vector<CanFrame> spoofedSetAhead(const std::vector<CanFrame>& genuine, std::uint8_t sequence) {
  E2eSender unused;
  std::array<CanFrame, kCorners> spoof = encodeFeatureSet(featureSet(sequence, /*offset_px=*/200.0f), unused);
  std::vector<CanFrame> out;
  for (int i = 0; i < kCorners; ++i) {
    CanFrame& frame = spoof[static_cast<std::size_t>(i)];
    protect(frame, counterOf(genuine[static_cast<std::size_t>(i)]));  // the counter the genuine frame will carry
    out.push_back(frame);
  }
  return out;
}

TEST(Authentication, ASpooferWithValidCrcsAndCountersChangesNothing) {
  for (bool authenticated : {false, true}) {
    Link link;
    ControllerRx plain_rx;
    E2eSender plain_tx;
    int spoofed_taken = 0, genuine_taken = 0;
    for (int s = 1; s <= 60; ++s) {
      const auto sequence = static_cast<std::uint8_t>(s);
      std::vector<CanFrame> genuine;
      if (authenticated) {
        genuine = link.signedSet(featureSet(sequence));
      } else {
        const auto corners = encodeFeatureSet(featureSet(sequence), plain_tx);
        genuine.assign(corners.begin(), corners.end());
      }
      std::vector<CanFrame> bus = spoofedSetAhead(genuine, sequence);
      bus.insert(bus.end(), genuine.begin(), genuine.end());
      for (const CanFrame& frame : bus) {
        RxEvent event;
        if (authenticated) {
          link.fw_rx.accept(frame, event);
        } else {
          plain_rx.accept(frame, event);
        }
        if (!event.has_features) continue;
        const bool spoofed = event.features.corners_px[0] > 600.0f;
        spoofed_taken += spoofed ? 1 : 0;
        genuine_taken += spoofed ? 0 : 1;
        if (!spoofed) {
          EXPECT_FLOAT_EQ(event.features.corners_px[5], featureSet(sequence).corners_px[5]);
        }
      }
    }
    if (authenticated) {
      EXPECT_EQ(spoofed_taken, 0);
      EXPECT_EQ(genuine_taken, 60) << "every genuine set, unchanged";
      EXPECT_EQ(link.fw_rx.rejects().unauthenticated, 60u) << "each spoofed set counted";
    } else {
      EXPECT_EQ(spoofed_taken, 60) << "the attack works on an unauthenticated link";
      EXPECT_EQ(genuine_taken, 0);
    }
  }
}

}  // namespace
}  // namespace ilvs::can
