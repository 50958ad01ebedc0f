// libFuzzer harness: arbitrary CAN traffic (format: can_stream.hpp) into the firmware's CanNode
// with the default model, stepped as the port does (free-running every 2 ms, or bus-synchronous on
// Sync frames), and into the host-side receivers. The link runs unauthenticated or authenticated
// (docs/protocol.md, "Message authentication"); authenticated, a genuine host peer with the key
// signs the groups the input asks for, between the input's own frames, which are all forged. After
// every frame and every period it checks what the firmware promises (can_node.hpp, controller.hpp,
// limits.hpp, can_protocol.hpp, authentication.hpp); a violation traps.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "fuzz_check.hpp"
#include "can_stream.hpp"
#include "ilvs/can_node.hpp"
#include "ilvs/limits.hpp"
#include "ilvs/protocol/authentication.hpp"
#include "model/default_model.hpp"

namespace ilvs::fuzz {
namespace {

// The harness's own checks and bookkeeping are not coverage-instrumented: their branches only
// mirror what the code under test did (whose coverage the fuzzer has), and tracing their
// comparisons took much of the run time.
#define ILVS_FUZZ_NO_COVERAGE __attribute__((no_sanitize("coverage")))

constexpr std::size_t kMaxFramesPerPeriod = 16;  // ~8000 frames/s at 1 Mbit/s: 16 per 2 ms
constexpr std::uint32_t kMaxPeriods = 4096;       // bounds the work per input
constexpr std::uint64_t kPeriodUs = 2000;
constexpr float kTwistLsb = static_cast<float>(can::kTwistPerLsb);
constexpr std::size_t kReplayFrames = 64;  // the genuine frames (host's, node's) an input can replay

// The link key of every authenticated input (the fuzzer never sees a MAC computed with it: the
// cipher is not coverage-instrumented, tests/fuzz/CMakeLists.txt).
constexpr crypto::AesKey kLinkKey = {0x3C, 0x91, 0x0E, 0x5A, 0xD7, 0x22, 0x68, 0xB4,
                                     0x1F, 0xE3, 0x7D, 0x40, 0x86, 0xCA, 0x09, 0x5B};
// Boot seeds: the node's, the genuine host's, the monitor's (never equal: distinct nonces).
constexpr std::uint64_t kFirmwareSeedBase = 0x1000, kHostSeedBase = 0x200000, kMonitorSeed = 0x7700000;

// ILVS_FUZZ_STRICT=1: also check the liveness of a link whose signer re-keyed to a nonce it had
// signed under before (docs/fuzzing.md, "Resolved: a re-key restarts the signer's freshness"); off by default.
bool g_strict = false;
// ILVS_FUZZ_TRACE=1: one line per input (what the node reached), to see what a seed covers.
bool g_trace = false;

ILVS_FUZZ_NO_COVERAGE bool sameCounters(const RejectCounters& a, const RejectCounters& b) {
  return a.wrong_dlc == b.wrong_dlc && a.bad_crc == b.bad_crc && a.bad_counter == b.bad_counter &&
         a.incomplete_set == b.incomplete_set && a.mixed_set == b.mixed_set && a.stale_set == b.stale_set &&
         a.out_of_range == b.out_of_range && a.unauthenticated == b.unauthenticated;
}

// Receiver contract: a frame that fails a check raises exactly its one counter; a foreign frame
// raises none; an accepted frame raises none of the frame-check counters and at most one content
// counter (a set rule, or `unauthenticated`).
ILVS_FUZZ_NO_COVERAGE void checkRejectDelta(can::FrameCheck check, const RejectCounters& before, const RejectCounters& after) {
  RejectCounters expected = before;
  switch (check) {
    case can::FrameCheck::kNotOurs: FUZZ_CHECK(sameCounters(before, after)); return;
    case can::FrameCheck::kWrongDlc: ++expected.wrong_dlc; break;
    case can::FrameCheck::kBadCrc: ++expected.bad_crc; break;
    case can::FrameCheck::kBadCounter: ++expected.bad_counter; break;
    case can::FrameCheck::kOutOfRange: ++expected.out_of_range; break;
    case can::FrameCheck::kOk: {
      FUZZ_CHECK(after.wrong_dlc == before.wrong_dlc && after.bad_crc == before.bad_crc &&
                 after.bad_counter == before.bad_counter && after.out_of_range == before.out_of_range);
      FUZZ_CHECK(after.total() - before.total() <= 1);
      return;
    }
    default: fuzzInvariantViolated(__FILE__, __LINE__, "unknown FrameCheck");
  }
  FUZZ_CHECK(sameCounters(expected, after));
}

std::uint64_t sessionNonce(const can::CanFrame& frame) {
  std::uint64_t nonce = 0;
  for (int i = 0; i < 6; ++i) nonce |= static_cast<std::uint64_t>(frame.data[2 + i]) << (8 * i);
  return nonce;
}
bool sessionBoot(const can::CanFrame& frame) { return (frame.data[1] & 0x10u) != 0; }

bool isTwistFrame(std::uint32_t id) {
  return id == can::kIdTwistLinear || id == can::kIdTwistAngular || id == can::kIdTwistAuth;
}

// What a genuine peer signed: the MAC'd fields of each group, each to be taken at most once.
class Ledger {
 public:
  ILVS_FUZZ_NO_COVERAGE void add(can::AuthGroup group, const std::uint8_t* fields, std::size_t length) {
    Entry entry{};
    entry.group = group;
    entry.length = static_cast<std::uint8_t>(length);
    for (std::size_t i = 0; i < length && i < can::kMaxAuthFieldBytes; ++i) entry.fields[i] = fields[i];
    entries_.push_back(entry);
  }
  // Marks an untaken entry with these fields taken (the newest: a receiver takes the latest group
  // as a rule); false if there is none (forged, or taken more often than signed).
  ILVS_FUZZ_NO_COVERAGE bool take(can::AuthGroup group, const std::uint8_t* fields, std::size_t length) {
    for (auto it = entries_.rbegin(); it != entries_.rend(); ++it) {
      Entry& entry = *it;
      if (entry.taken || entry.group != group || entry.length != length) continue;
      bool same = true;
      for (std::size_t i = 0; i < length; ++i) same = same && entry.fields[i] == fields[i];
      if (same) {
        entry.taken = true;
        return true;
      }
    }
    return false;
  }

 private:
  struct Entry {
    can::AuthGroup group;
    std::uint8_t length;
    std::uint8_t fields[can::kMaxAuthFieldBytes];
    bool taken;
  };
  std::vector<Entry> entries_;
};

// The receive nonces a signer has signed under: one key per nonce, whose freshness must only go up.
// Re-keyed to a nonce it used before, the signer counts from 1 again (authentication.cpp), so the
// receiver refuses its groups until the count passes the last one it took: the link's liveness is
// not checked then (by design after a restart of either side, which the receiver answers with a
// new nonce; otherwise only with ILVS_FUZZ_STRICT, docs/fuzzing.md, "Resolved: a re-key …").
class SignerKeys {
 public:
  enum class Taint : std::uint8_t { kNone, kEarlierIncarnation, kReKeyed };
  ILVS_FUZZ_NO_COVERAGE void rekey(std::uint64_t nonce) {
    known_ = true;
    nonce_ = nonce;
    taint_ = contains(this_incarnation_, nonce)   ? Taint::kReKeyed
             : contains(earlier_incarnations_, nonce) ? Taint::kEarlierIncarnation
                                                      : Taint::kNone;
  }
  void signedOne() {
    if (known_) signedUnder(nonce_);
  }
  ILVS_FUZZ_NO_COVERAGE void signedUnder(std::uint64_t nonce) {
    if (!contains(this_incarnation_, nonce)) this_incarnation_.push_back(nonce);
  }
  ILVS_FUZZ_NO_COVERAGE void restart() {  // the signer restarted: knows no peer, counts from 1 under every nonce again
    earlier_incarnations_.insert(earlier_incarnations_.end(), this_incarnation_.begin(), this_incarnation_.end());
    this_incarnation_.clear();
    known_ = false;
  }
  bool known() const { return known_; }
  std::uint64_t nonce() const { return nonce_; }
  bool live() const { return taint_ == Taint::kNone || (taint_ == Taint::kReKeyed && g_strict); }
  bool reKeyed() const { return taint_ == Taint::kReKeyed; }

 private:
  ILVS_FUZZ_NO_COVERAGE static bool contains(const std::vector<std::uint64_t>& list, std::uint64_t nonce) {
    for (std::uint64_t n : list) {
      if (n == nonce) return true;
    }
    return false;
  }
  bool known_ = false;
  std::uint64_t nonce_ = 0;
  Taint taint_ = Taint::kNone;
  std::vector<std::uint64_t> this_incarnation_, earlier_incarnations_;
};

// A liveness check; under a re-keyed signer (ILVS_FUZZ_STRICT only) it names the open defect.
ILVS_FUZZ_NO_COVERAGE void checkLive(bool ok, bool re_keyed) {
  if (ok) return;
  fuzzInvariantViolated(__FILE__, __LINE__,
                        re_keyed ? "open (docs/fuzzing.md): the signer re-keyed to a nonce it had signed under and "
                                   "counts its freshness from 1 again: the receiver refuses the genuine group"
                                 : "a genuine group, whole, under a live key, was not taken");
}

// A small ring of frames for replays.
class Ring {
 public:
  ILVS_FUZZ_NO_COVERAGE void push(const can::CanFrame& frame) {
    if (frames_.size() < kReplayFrames) {
      frames_.push_back(frame);
    } else {
      frames_[next_] = frame;
    }
    next_ = (next_ + 1) % kReplayFrames;
  }
  bool empty() const { return frames_.empty(); }
  // The k-th last frame (k modulo the ring's size).
  can::CanFrame kthLast(std::size_t k) const {
    const std::size_t n = frames_.size();
    return frames_[(next_ + kReplayFrames - 1 - (k % n)) % kReplayFrames % n];
  }

 private:
  std::vector<can::CanFrame> frames_;
  std::size_t next_ = 0;
};

enum class Source : std::uint8_t { kForged, kGenuine, kReplay };

class Harness {
 public:
  Harness(std::uint8_t config_byte, std::uint8_t link_byte) {
    config_.bus_synchronous = (config_byte & kConfigBusSynchronous) != 0;
    config_.controller.mode = static_cast<CompensationMode>((config_byte & kConfigModeMask) >> kConfigModeShift);
    config_.controller.start_enabled = (config_byte & kConfigStartEnabled) != 0;
    config_.status_period_steps = kStatusPeriods[(config_byte & kConfigStatusMask) >> kConfigStatusShift];
    if (config_byte & kConfigLambda10) config_.controller.lambda = 10;
    overrun_every_period_ = (config_byte & kConfigOverruns) != 0;
    config_.authenticated = (link_byte & kLinkAuthenticated) != 0;
    authenticated_ = config_.authenticated && (link_byte & kLinkNoKey) == 0;
    missing_key_ = config_.authenticated && !authenticated_;
    attack_host_ = authenticated_ && (link_byte & kLinkAttackHost) != 0;
    const std::uint64_t variant = link_byte >> kLinkSeedShift;
    firmware_seed_ = kFirmwareSeedBase + 64 * variant;
    host_seed_ = kHostSeedBase + 4096 * variant;
    model_ = defaultModel();
    limits_ = config_.controller.limits;
    dt_ = Scalar(1) / config_.controller.rate_hz;
    const Scalar bound = stopTimeBound(limits_, dt_);
    stop_periods_ = static_cast<std::uint32_t>(std::ceil(bound / dt_)) + 1;
    startNode();
    if (authenticated_) {
      host_auth_.start(can::AuthRole::kHost, kLinkKey, host_seed_);
      node_rx_.authenticateWith(&host_auth_);
      monitor_auth_.start(can::AuthRole::kHost, kLinkKey, kMonitorSeed);
      monitor_rx_.authenticateWith(&monitor_auth_);
    }
  }

  bool exhausted() const { return periods_ >= kMaxPeriods; }

  void record(const std::uint8_t* r) {
    if (r[0] == kSelectorIdle) {
      const int idle = (r[1] & 0x7F) + 1;
      for (int i = 0; i < idle && !exhausted(); ++i) period();
      return;
    }
    const std::uint8_t flags = r[2] & 0xF0;
    if (flags & kFlagRequestStop) node_.requestStop();
    if (r[0] >= kSelectorGenuine && r[0] < kSelectorAnyId) {
      genuineAction(r);
    } else {
      can::CanFrame frame{};
      frame.id = r[0] < kSelectorGenuine ? kIds[r[0] % kIdCount]
                                         : ((static_cast<std::uint32_t>(r[0] & 0x07) << 8) | r[1]);
      frame.dlc = static_cast<std::uint8_t>(r[2] & 0x0F);
      for (int i = 0; i < 8; ++i) frame.data[i] = r[3 + i];
      applyFlags(frame, flags);
      onBus(frame, Source::kForged);
    }
    if (flags & kFlagEndStep) period();
  }

  void finish() {
    // The last frames taken in, and those the host answered them with (a Session frame, once).
    for (int i = 0; i < 3 && (!batch_.empty() || periods_ == 0); ++i) period();
    FUZZ_CHECK(batch_.empty());
    if (g_trace) {
      std::fprintf(stderr,
                   "periods %u, steps %u, servoing steps %u, enabled steps %u, genuine groups released %u, twists "
                   "taken by the host %u, rejects node %u (unauthenticated %u), host %u, monitor %u\n",
                   periods_, node_.steps(), servoing_steps_, enabled_steps_, released_, twists_taken_,
                   node_.rejects().total(), node_.rejects().unauthenticated, node_rx_.rejects().total(),
                   monitor_rx_.rejects().total());
    }
    // Shutdown: the last frames are a zero twist pair the host accepts (authenticated: signed,
    // if the node can sign at all).
    can::CanFrame tx[3];
    const std::size_t n = node_.encodeZeroTwist(tx, 3);
    if (missing_key_) {
      FUZZ_CHECK(n == 0);
      return;
    }
    FUZZ_CHECK(n == (!config_.authenticated ? 2u : fw_keys_.known() ? 3u : 0u));
    if (n == 3) {
      const std::int16_t zero[kTwistDim] = {};
      std::uint8_t fields[can::kMaxAuthFieldBytes];
      twist_ledger_.add(can::AuthGroup::kTwistPair, fields, can::twistPairAuthFields(zero, fields));
    }
    // Whether the pair must be taken, as the node stood when it signed: the host may answer it with
    // a new nonce (a sender behind its count), which the node's mirror takes in at once.
    const bool live = twistLinkLive();
    const bool re_keyed = fw_keys_.reKeyed();
    bool released = false, resynced = false;
    for (std::size_t i = 0; i < n; ++i) {
      can::FrameCheck check = can::FrameCheck::kOk;
      can::HostRxEvent event;
      receiveOnGenuineHost(tx[i], &check, &event);
      resynced = checkNodeFrameAccepted(tx[i], check) || resynced;
      if (event.has_twist) {
        released = true;
        for (float v : event.twist) FUZZ_CHECK(v == 0.0f);
      }
    }
    if (!config_.authenticated) FUZZ_CHECK(released || resynced);
    if (live) checkLive(released, re_keyed);
  }

 private:
  // ---- the node and its mirror ------------------------------------------------------------

  void startNode() {
    LinkKey key;
    key.key = kLinkKey;
    key.boot_seed = firmware_seed_;
    FUZZ_CHECK(node_.init(model_, config_, missing_key_ ? nullptr : &key) == ModelCheck::kOk);
    FUZZ_CHECK(node_.missingKey() == missing_key_);
    // The node's own receiver cannot be observed per frame; an identical one, with a session of
    // the same key and boot seed, fed the same frames, can: it must end each period with the same
    // counters, and tells which frames the node took.
    reference_rx_ = can::ControllerRx(model_.geometry->camera.width_px, model_.geometry->camera.height_px);
    if (authenticated_) {
      reference_auth_.start(can::AuthRole::kFirmware, kLinkKey, firmware_seed_);
      reference_rx_.authenticateWith(&reference_auth_);
    }
    features_since_step_ = false;
    genuine_set_taken_ = false;
    enable_permitted_ = config_.controller.start_enabled;
    corners_clean_ = true;
    periods_not_servoing_ = 0;
  }

  // The node restarts (init again, a new boot seed, as its port must supply). The frames of the
  // period are taken in first (the reference has seen them already); what the host answers them
  // with arrives while the node restarts, and is lost.
  void restartFirmware() {
    if (!batch_.empty()) period();
    batch_.clear();
    batch_has_sync_ = false;
    ++firmware_seed_;
    startNode();
    fw_keys_.restart();
    counter_resync_ids_ = 0xFFFFu;  // each of the node's IDs may fail its first alive counter at the host
    overruns_ = 0;
  }

  // ---- traffic ----------------------------------------------------------------------------

  void applyFlags(can::CanFrame& frame, std::uint8_t flags) {
    if ((flags & kFlagProtect) && can::messageIndex(frame.id) >= 0) {
      can::protect(frame, sender_.next(frame.id));
    } else if (flags & (kFlagProtect | kFlagFixCrc)) {
      frame.data[0] = can::crcOf(frame);
    }
  }

  // A frame on the bus during the period: every receiver but the genuine host's hears it (and
  // that one too when the host is under attack); the node takes it in at the period's end.
  // Returns what the node's mirror made of it.
  struct Taken {
    can::FrameCheck check = can::FrameCheck::kNotOurs;
    bool released = false;  // a feature set, command or Sync came out
    std::uint32_t stale_delta = 0;
  };
  Taken onBus(const can::CanFrame& frame, Source source) {
    receiveOnHost(host_rx_, frame, false);
    if (authenticated_) receiveOnHost(monitor_rx_, frame, true);
    if (attack_host_ && source != Source::kGenuine) receiveOnGenuineHost(frame);
    const Taken taken = receiveReference(frame, source);
    batch_.push_back(frame);
    if (batch_.size() >= kMaxFramesPerPeriod) period();
    return taken;
  }

  // A host-side receiver on traffic that is not the node's: its contract, and finite decoded
  // values. `monitor`: an authenticated receiver nobody signs for, so nothing may come out.
  ILVS_FUZZ_NO_COVERAGE void receiveOnHost(can::HostRx& rx, const can::CanFrame& frame, bool monitor) {
    const RejectCounters before = rx.rejects();
    can::HostRxEvent event;
    const can::FrameCheck check = rx.accept(frame, event);
    checkRejectDelta(check, before, rx.rejects());
    if (check != can::FrameCheck::kOk) {
      FUZZ_CHECK(!event.has_twist && !event.has_status && !event.has_controller_rejects && !event.has_session);
    }
    if (monitor) FUZZ_CHECK(!event.has_twist);  // a forged twist never reaches an authenticated host
    checkHostEvent(frame, event, monitor);
  }

  ILVS_FUZZ_NO_COVERAGE void checkHostEvent(const can::CanFrame& frame, const can::HostRxEvent& event, bool authenticated_rx) {
    if (event.has_twist) {
      if (authenticated_rx) FUZZ_CHECK(frame.id == can::kIdTwistAuth);  // released by its authenticator only
      for (float v : event.twist) FUZZ_CHECK(std::isfinite(v) && std::fabs(v) <= can::kTwistRawMax * kTwistLsb * 1.0001f);
    }
    if (event.has_status) {
      FUZZ_CHECK(static_cast<std::uint8_t>(event.status.state) < kControllerStateCount);
      FUZZ_CHECK(static_cast<std::uint8_t>(event.status.reason) < kStopReasonCount);
      FUZZ_CHECK(static_cast<std::uint8_t>(event.status.mode) < kCompensationModeCount);
    }
    FUZZ_CHECK(!event.has_session || (authenticated_rx && frame.id == can::kIdFirmwareSession));
    // A new firmware nonce or a redraw is announced, and a twist authenticator genuine but behind
    // the count starts a new session.
    FUZZ_CHECK(!event.announce_session || event.has_session || (authenticated_rx && frame.id == can::kIdTwistAuth));
  }

  // The genuine host's receiver (the node's frames, and forged ones when under attack). Returns
  // its check and whether a twist came out.
  bool receiveOnGenuineHost(const can::CanFrame& frame, can::FrameCheck* check_out = nullptr,
                            can::HostRxEvent* event_out = nullptr) {
    const RejectCounters before = node_rx_.rejects();
    can::HostRxEvent event;
    const can::FrameCheck check = node_rx_.accept(frame, event);
    checkRejectDelta(check, before, node_rx_.rejects());
    checkHostEvent(frame, event, authenticated_);
    if (check_out != nullptr) *check_out = check;
    if (event_out != nullptr) *event_out = event;
    if (!authenticated_) return event.has_twist;
    if (event.has_session) {
      const std::uint64_t nonce = sessionNonce(frame);
      if (!host_keys_.known() || nonce != host_keys_.nonce()) host_keys_.rekey(nonce);
      FUZZ_CHECK(host_auth_.canSend());
    }
    if (event.has_twist) {
      // Only what the node signed, each pair once.
      std::int16_t raw[kTwistDim];
      for (int i = 0; i < kTwistDim; ++i) raw[i] = can::quantizeTwist(event.twist[i]);
      std::uint8_t fields[can::kMaxAuthFieldBytes];
      FUZZ_CHECK(twist_ledger_.take(can::AuthGroup::kTwistPair, fields, can::twistPairAuthFields(raw, fields)));
    }
    // The host announces its nonce at once when its receiver says so (it redrew for the node's
    // restart, or heard a nonce new to it), as CanLink does.
    if (event.announce_session) sendHostSession();
    return event.has_twist;
  }

  // The node's mirror: its contract, and in an authenticated link, nothing comes out that the
  // genuine host did not sign, and each signed group once.
  Taken receiveReference(const can::CanFrame& frame, Source source) {
    Taken taken;
    if (missing_key_) return taken;  // the node takes in nothing: nothing to mirror
    const RejectCounters before = reference_rx_.rejects();
    can::RxEvent event;
    taken.check = reference_rx_.accept(frame, event);
    checkRejectDelta(taken.check, before, reference_rx_.rejects());
    taken.stale_delta = reference_rx_.rejects().stale_set - before.stale_set;
    if (taken.check != can::FrameCheck::kOk) {
      FUZZ_CHECK(!event.has_features && !event.has_command && !event.has_sync && !event.announce_session);
      return taken;
    }
    taken.released = event.has_features || event.has_command || event.has_sync;
    if (taken.released && authenticated_) ++released_;
    const bool is_corner = frame.id >= can::featureCornerId(0) && frame.id < can::featureCornerId(kCorners);
    if (is_corner && source != Source::kGenuine) corners_clean_ = false;
    if (authenticated_) {
      // Nothing is used before its authenticator, and the authenticator only releases its own group.
      if (event.has_features) FUZZ_CHECK(frame.id == can::kIdFeatureAuth);
      if (event.has_command) FUZZ_CHECK(frame.id == can::kIdHostCommandAuth);
      if (event.has_sync) FUZZ_CHECK(frame.id == can::kIdSyncAuth);
      if (taken.released) FUZZ_CHECK(reference_rx_.rejects().unauthenticated == before.unauthenticated);
      // A host Session frame is answered; an authenticator genuine but behind the count (a replay,
      // or a signer that re-keyed back) starts a new session, to be announced too.
      if (event.announce_session) {
        FUZZ_CHECK(frame.id == can::kIdHostSession || frame.id == can::kIdFeatureAuth ||
                   frame.id == can::kIdHostCommandAuth || frame.id == can::kIdSyncAuth);
      }
      if (frame.id == can::kIdHostSession) {
        const std::uint64_t nonce = sessionNonce(frame);
        if (!fw_keys_.known() || nonce != fw_keys_.nonce()) fw_keys_.rekey(nonce);
      }
      std::uint8_t fields[can::kMaxAuthFieldBytes];
      if (event.has_features) {
        std::uint16_t raw[kFeatureDim];
        for (int i = 0; i < kFeatureDim; ++i) raw[i] = can::quantizePx(event.features.corners_px[i]);
        const std::size_t n = can::featureSetAuthFields(event.features.sequence, event.features.camera_time_ms, raw, fields);
        FUZZ_CHECK(host_ledger_.take(can::AuthGroup::kFeatureSet, fields, n));
        genuine_set_taken_ = true;
      }
      if (event.has_command) {
        FUZZ_CHECK(host_ledger_.take(can::AuthGroup::kHostCommand, fields, can::hostCommandAuthFields(event.command, fields)));
      }
      if (event.has_sync) {
        FUZZ_CHECK(host_ledger_.take(can::AuthGroup::kSync, fields, can::syncAuthFields(event.sync_time_us, fields)));
      }
    }
    if (event.has_command && event.command.request == HostRequest::kEnable) enable_permitted_ = true;
    if (event.has_sync) batch_has_sync_ = true;
    if (event.has_command) {
      FUZZ_CHECK(static_cast<std::uint8_t>(event.command.request) < kHostRequestCount);
      FUZZ_CHECK(static_cast<std::uint8_t>(event.command.mode) < kCompensationModeCount);
    }
    if (event.has_features) {
      features_since_step_ = true;
      const CameraIntrinsics& camera = model_.geometry->camera;
      for (int i = 0; i < kCorners; ++i) {
        const float u = event.features.corners_px[2 * i];
        const float v = event.features.corners_px[2 * i + 1];
        FUZZ_CHECK(u >= 0.0f && u < float(camera.width_px) && v >= 0.0f && v < float(camera.height_px));
      }
    }
    return taken;
  }

  // ---- the genuine host ---------------------------------------------------------------------

  // Whether a group the genuine host signs now must verify at the node: the host signs for the
  // node's current nonce, under a key whose freshness only went up.
  bool hostLinkLive() const {
    return authenticated_ && host_auth_.canSend() && host_keys_.known() &&
           host_keys_.nonce() == reference_auth_.announcement().nonce && host_keys_.live();
  }
  // Whether the node's twist must verify at the genuine host (it hears only the node).
  bool twistLinkLive() const {
    return authenticated_ && !attack_host_ && fw_keys_.known() && fw_keys_.nonce() == host_auth_.announcement().nonce &&
           fw_keys_.live();
  }

  void sendHostSession() {
    const can::CanFrame frame = can::encodeSession(can::kIdHostSession, host_auth_.announcement(), host_tx_);
    genuine_ring_.push(frame);
    onBus(frame, Source::kGenuine);
  }

  // Sends a genuine group but the frames `withheld` asks to keep back (kept for replays). If it
  // went out whole while the link is live, its authenticator must release it.
  void sendGroup(const can::CanFrame* frames, std::size_t count, std::uint8_t withheld, bool live, bool is_set) {
    const bool re_keyed = host_keys_.reKeyed();
    Taken last;
    bool whole = true;
    for (std::size_t i = 0; i < count; ++i) {
      genuine_ring_.push(frames[i]);
      if (withheld & (1u << i)) {
        whole = false;
        continue;
      }
      last = onBus(frames[i], Source::kGenuine);
    }
    if (live && whole && count > 0) checkLive(last.released || (is_set && last.stale_delta == 1), re_keyed);
  }

  void genuineAction(const std::uint8_t* r) {
    const std::uint8_t action = r[0] & 0x0F;
    const std::uint8_t withheld = r[1];
    const std::uint8_t flags = r[2] & 0xF0;
    switch (action) {
      case kGenuineCommand: {
        HostCommand command{};
        command.request = static_cast<HostRequest>(r[3] < 0xF0 ? r[3] % kHostRequestCount : r[3] & 0x0F);
        command.mode = static_cast<CompensationMode>(r[4] < 0xF0 ? r[4] % kCompensationModeCount : r[4]);
        if (!authenticated_) {
          const can::CanFrame frame = can::encodeHostCommand(command, host_tx_);
          genuine_ring_.push(frame);
          if (!(withheld & 1u)) onBus(frame, Source::kGenuine);
          return;
        }
        const bool live = hostLinkLive();
        can::CanFrame frames[2];
        const std::size_t n = can::encodeHostCommandAuthenticated(command, host_tx_, host_auth_, frames);
        if (n == 2) {
          HostCommand as_sent{};
          as_sent.request = static_cast<HostRequest>(frames[0].data[1] >> 4);
          as_sent.mode = static_cast<CompensationMode>(frames[0].data[2]);
          std::uint8_t fields[can::kMaxAuthFieldBytes];
          host_ledger_.add(can::AuthGroup::kHostCommand, fields, can::hostCommandAuthFields(as_sent, fields));
          host_keys_.signedOne();
        }
        sendGroup(frames, n, withheld, live, false);
        return;
      }
      case kGenuineSync: {
        host_time_us_ += 2000u + static_cast<std::uint32_t>(static_cast<std::int16_t>(r[3] | (r[4] << 8)));
        if (!authenticated_) {
          const can::CanFrame frame = can::encodeSync(host_time_us_, host_tx_);
          genuine_ring_.push(frame);
          if (!(withheld & 1u)) onBus(frame, Source::kGenuine);
          return;
        }
        const bool live = hostLinkLive();
        can::CanFrame frames[2];
        const std::size_t n = can::encodeSyncAuthenticated(host_time_us_, host_tx_, host_auth_, frames);
        if (n == 2) {
          std::uint8_t fields[can::kMaxAuthFieldBytes];
          host_ledger_.add(can::AuthGroup::kSync, fields, can::syncAuthFields(host_time_us_, fields));
          host_keys_.signedOne();
        }
        sendGroup(frames, n, withheld, live, false);
        return;
      }
      case kGenuineSession: sendHostSession(); return;
      case kGenuineReplay:
      case kGenuineReplayNode: {
        const Ring& ring = action == kGenuineReplay ? genuine_ring_ : node_ring_;
        if (ring.empty()) return;
        can::CanFrame frame = ring.kthLast(withheld);
        if (r[4] != 0) frame.data[r[3] & 7] ^= r[4];
        applyFlags(frame, flags);
        onBus(frame, Source::kReplay);
        return;
      }
      case kGenuineHostRestart: {
        host_seed_ += 1;
        host_tx_ = can::E2eSender{};
        host_sequence_ = 0;
        if (authenticated_) {
          host_auth_.start(can::AuthRole::kHost, kLinkKey, host_seed_);
          node_rx_ = can::HostRx{};
          node_rx_.authenticateWith(&host_auth_);
          host_keys_.restart();
        } else {
          node_rx_ = can::HostRx{};
        }
        return;
      }
      case kGenuineFirmwareRestart: restartFirmware(); return;
      default: break;
    }
    // A feature set around s*, the host's sequence and camera clock going on.
    host_sequence_ = static_cast<std::uint8_t>(host_sequence_ + 1 + (r[2] & 0x0F));
    host_camera_ms_ = static_cast<std::uint16_t>(host_camera_ms_ + 1 + r[9]);
    FeatureSet set{};
    set.sequence = host_sequence_;
    set.camera_time_ms = host_camera_ms_;
    const CameraIntrinsics& camera = model_.geometry->camera;
    for (int i = 0; i < kFeatureDim; ++i) {
      const float offset = float(static_cast<std::int8_t>(r[3 + (i & 1)])) +
                           float(static_cast<std::int8_t>(r[5 + i / 2])) / 8.0f;
      const float limit = float((i & 1) ? camera.height_px : camera.width_px) - 1.0f;
      set.corners_px[i] = std::fmin(std::fmax(float(model_.geometry->desired_px[i]) + offset, 0.0f), limit);
    }
    if (!authenticated_) {
      const auto frames = can::encodeFeatureSet(set, host_tx_);
      for (int i = 0; i < kCorners; ++i) {
        genuine_ring_.push(frames[static_cast<std::size_t>(i)]);
        if (!(withheld & (1u << i))) onBus(frames[static_cast<std::size_t>(i)], Source::kGenuine);
      }
      return;
    }
    const bool live = hostLinkLive() && corners_clean_;
    can::CanFrame frames[kCorners + 1];
    const std::size_t n = can::encodeFeatureSetAuthenticated(set, host_tx_, host_auth_, frames);
    if (n == kCorners + 1) {
      std::uint16_t raw[kFeatureDim];
      for (int i = 0; i < kCorners; ++i) {
        raw[2 * i] = static_cast<std::uint16_t>(frames[i].data[4] | (frames[i].data[5] << 8));
        raw[2 * i + 1] = static_cast<std::uint16_t>(frames[i].data[6] | (frames[i].data[7] << 8));
      }
      const auto time_ms = static_cast<std::uint16_t>((frames[0].data[1] >> 4) | (frames[0].data[2] << 4));
      std::uint8_t fields[can::kMaxAuthFieldBytes];
      host_ledger_.add(can::AuthGroup::kFeatureSet, fields, can::featureSetAuthFields(frames[0].data[3], time_ms, raw, fields));
      host_keys_.signedOne();
    }
    sendGroup(frames, n, withheld, live, true);
    // Four genuine corners leave no foreign corner pending (a poisoned sequence is the group's own).
    if (n == kCorners + 1 && (withheld & 0x0Fu) == 0) corners_clean_ = true;
  }

  // ---- one control period -------------------------------------------------------------------

  ILVS_FUZZ_NO_COVERAGE void period() {
    const std::uint32_t steps_before = node_.steps();
    const Twist velocity_before = node_.outputs().velocity;
    can::CanFrame tx[kMaxTxFramesPerStep + 1];
    const std::size_t sent = node_.step(now_us_, batch_.data(), batch_.size(), overruns_, tx, kMaxTxFramesPerStep);
    batch_.clear();
    now_us_ += kPeriodUs;
    ++periods_;
    if (overrun_every_period_) ++overruns_;
    FUZZ_CHECK(sent <= kMaxTxFramesPerStep);
    if (missing_key_) {
      checkMissingKey(tx, sent);
      return;
    }
    const bool stepped = node_.steps() != steps_before;
    // The node follows a new feature stream once its features are stale: so does the reference.
    if (stepped && node_.outputs().feature_age_us > config_.controller.feature_timeout_us) {
      reference_rx_.restartFeatureStream();
    }

    FUZZ_CHECK(sameCounters(node_.rejects(), reference_rx_.rejects()));
    if (config_.bus_synchronous) {
      FUZZ_CHECK(stepped == batch_has_sync_);  // one step per batch with a valid Sync, none without
      if (!stepped) {
        // Nothing but, authenticated, the node's Session frame (its nonce, until it knows the host's).
        FUZZ_CHECK(sent == 0 || (config_.authenticated && sent == 1 && tx[0].id == can::kIdFirmwareSession));
      }
    } else {
      FUZZ_CHECK(stepped);
    }
    batch_has_sync_ = false;
    if (stepped) {
      FUZZ_CHECK(node_.steps() == steps_before + 1);
      // The controller took a feature set exactly when one came out of the receiver.
      FUZZ_CHECK(node_.lastStepHadFeatures() == features_since_step_);
      features_since_step_ = false;
      if (!config_.authenticated) FUZZ_CHECK(sent == 2 || sent == 4);
    }

    const ControllerOutputs& out = node_.outputs();
    const Twist& v = out.velocity;
    for (int i = 0; i < kTwistDim; ++i) {
      FUZZ_CHECK(std::isfinite(v(i)));
      FUZZ_CHECK(std::fabs(v(i)) <= limits_.max_velocity(i));
      if (stepped) {  // the rate limiter: |Δv| ≤ a_max dt per control step
        FUZZ_CHECK(std::fabs(v(i) - velocity_before(i)) <= limits_.max_acceleration(i) * dt_ * Scalar(1.0001) + Scalar(1e-6));
      }
    }
    FUZZ_CHECK(static_cast<std::uint8_t>(out.status.state) < kControllerStateCount);
    FUZZ_CHECK(static_cast<std::uint8_t>(out.status.reason) < kStopReasonCount);
    if (stepped) {
      // Waiting (or booting) only ever follows rest, and commands zero.
      if (out.status.state == ControllerState::kWaitingForFeatures || out.status.state == ControllerState::kBoot) {
        FUZZ_CHECK(v.isZero(0));
      }
      // Outside kServoing the command ramps to zero within stopTimeBound().
      periods_not_servoing_ = out.status.state == ControllerState::kServoing ? 0 : periods_not_servoing_ + 1;
      if (periods_not_servoing_ > stop_periods_) FUZZ_CHECK(v.isZero(0));
      FUZZ_CHECK(out.status.authenticated == config_.authenticated);
    }
    if (stepped && out.status.state == ControllerState::kServoing) ++servoing_steps_;
    if (stepped && out.status.enabled) ++enabled_steps_;
    if (authenticated_) {
      // Forged frames alone never enable the controller, nor make it servo: only what the genuine
      // host signed does.
      if (out.status.enabled) FUZZ_CHECK(enable_permitted_);
      if (out.status.state == ControllerState::kServoing) FUZZ_CHECK(genuine_set_taken_);
    }

    checkSent(tx, sent, stepped, v);
  }

  // What went on the bus: valid frames that decode to what the node computed.
  ILVS_FUZZ_NO_COVERAGE void checkSent(const can::CanFrame* tx, std::size_t sent, bool stepped, const Twist& v) {
    const ControllerOutputs& out = node_.outputs();
    bool twist_released = false, twist_frames = false, counter_resynced = false;
    std::size_t twist_at = sent;
    // As the node stood at its step (the host may answer one of these frames at once, which the
    // node then takes in with the next period's).
    const bool peer_known = fw_keys_.known();
    const std::uint64_t peer_nonce = fw_keys_.nonce();
    const bool key_live = fw_keys_.live();
    const bool key_re_keyed = fw_keys_.reKeyed();
    bool twist_live = false;
    for (std::size_t i = 0; i < sent; ++i) {
      node_ring_.push(tx[i]);
      if (authenticated_) receiveOnHost(monitor_rx_, tx[i], true);
      if (isTwistFrame(tx[i].id)) {
        twist_frames = true;
        if (tx[i].id == can::kIdTwistLinear) twist_at = i;
      }
      if (tx[i].id == can::kIdTwistAuth) {
        // The pair before it, signed under the host's nonce the node last took: in the ledger.
        FUZZ_CHECK(config_.authenticated && i >= 2 && tx[i - 2].id == can::kIdTwistLinear &&
                   tx[i - 1].id == can::kIdTwistAngular && peer_known);
        std::int16_t raw[kTwistDim];
        for (int k = 0; k < kTwistDim; ++k) {
          const can::CanFrame& half = tx[i - 2 + static_cast<std::size_t>(k / 3)];
          const int at = 2 + 2 * (k % 3);
          raw[k] = static_cast<std::int16_t>(half.data[at] | (half.data[at + 1] << 8));
        }
        std::uint8_t fields[can::kMaxAuthFieldBytes];
        twist_ledger_.add(can::AuthGroup::kTwistPair, fields, can::twistPairAuthFields(raw, fields));
        fw_keys_.signedUnder(peer_nonce);
        twist_live = authenticated_ && !attack_host_ && peer_nonce == host_auth_.announcement().nonce && key_live;
      }
      if (tx[i].id == can::kIdFirmwareSession) {
        FUZZ_CHECK(config_.authenticated);
        const can::SessionAnnouncement own = reference_auth_.announcement();
        FUZZ_CHECK(sessionNonce(tx[i]) == own.nonce && sessionBoot(tx[i]) == own.boot);
      }
      can::FrameCheck check = can::FrameCheck::kOk;
      can::HostRxEvent event;
      receiveOnGenuineHost(tx[i], &check, &event);
      counter_resynced = checkNodeFrameAccepted(tx[i], check) || counter_resynced;
      if (event.has_twist) {
        ++twists_taken_;
        twist_released = true;
        FUZZ_CHECK(event.twist_pair_sequence == (tx[twist_at].data[1] >> 4));
        for (int k = 0; k < kTwistDim; ++k) {
          FUZZ_CHECK(std::isfinite(event.twist[k]));
          FUZZ_CHECK(std::fabs(event.twist[k] - float(v(k))) <= 0.5f * kTwistLsb + 1e-6f);
        }
      }
      if (event.has_status) {
        FUZZ_CHECK(event.status.state == out.status.state && event.status.reason == out.status.reason);
        FUZZ_CHECK(event.status.mode == out.status.mode && event.status.enabled == out.status.enabled);
        FUZZ_CHECK(event.status.fault_bits == (out.status.fault_bits & can::kFaultBitsMask));
        FUZZ_CHECK(event.status.rejected_frames == (out.status.rejected_frames & 0xFFFFu));
        FUZZ_CHECK(event.status.overruns == (out.status.overruns & 0xFFu));
        FUZZ_CHECK(event.status.authenticated == config_.authenticated);
      }
      if (event.has_controller_rejects) {
        const RejectCounters& r = node_.rejects();
        const can::BusRejectCounters& bus = event.controller_rejects;
        FUZZ_CHECK(bus.wrong_dlc == (r.wrong_dlc & 0xFFu) && bus.bad_crc == (r.bad_crc & 0xFFu));
        FUZZ_CHECK(bus.bad_counter == (r.bad_counter & 0xFFu) && bus.stale_set == (r.stale_set & 0xFFu));
        FUZZ_CHECK(bus.broken_set == ((r.incomplete_set + r.mixed_set) & 0xFFu));
        FUZZ_CHECK(bus.out_of_range == (r.out_of_range & 0xFFu));
        FUZZ_CHECK(bus.unauthenticated == (r.unauthenticated & 0x0Fu));
      }
    }
    if (!stepped) {
      FUZZ_CHECK(!twist_frames);
      return;
    }
    if (!config_.authenticated) {
      FUZZ_CHECK(twist_frames && (twist_released || counter_resynced));
      return;
    }
    // Authenticated: a signed twist pair in every step once the node knows the host's nonce, none
    // before; the genuine host takes it whenever it signs for the host's current nonce.
    FUZZ_CHECK(twist_frames == peer_known);
    if (twist_frames) FUZZ_CHECK(twist_at + 2 < sent && tx[twist_at + 2].id == can::kIdTwistAuth);
    if (twist_live) checkLive(twist_released, key_re_keyed);
  }

  // The genuine host accepts each of the node's frames, but the first of an ID after the node
  // restarted (its alive counters began again: a jump the host resynchronises on), or one whose
  // counter forged frames pushed out (host under attack). Returns true for the first case.
  ILVS_FUZZ_NO_COVERAGE bool checkNodeFrameAccepted(const can::CanFrame& frame, can::FrameCheck check) {
    const std::uint16_t id_bit = static_cast<std::uint16_t>(1u << can::messageIndex(frame.id));
    const bool first_after_restart = (counter_resync_ids_ & id_bit) != 0;
    counter_resync_ids_ = static_cast<std::uint16_t>(counter_resync_ids_ & ~id_bit);
    if (check == can::FrameCheck::kBadCounter && (first_after_restart || attack_host_)) return first_after_restart;
    FUZZ_CHECK(check == can::FrameCheck::kOk);
    return false;
  }

  // Authenticated without a key: the node refuses to run. No twist, no Session, nothing taken in,
  // and its Status says why.
  ILVS_FUZZ_NO_COVERAGE void checkMissingKey(const can::CanFrame* tx, std::size_t sent) {
    FUZZ_CHECK(node_.rejects().total() == 0);
    FUZZ_CHECK(node_.outputs().velocity.isZero(0));
    for (std::size_t i = 0; i < sent; ++i) {
      FUZZ_CHECK(tx[i].id == can::kIdStatus || tx[i].id == can::kIdRejectCounters);
      can::HostRxEvent event;
      checkNodeFrameAccepted(tx[i], node_rx_.accept(tx[i], event));  // a monitor without a key reads it
      if (event.has_status) {
        FUZZ_CHECK(event.status.state == ControllerState::kSafeStop && event.status.reason == StopReason::kMissingKey);
        FUZZ_CHECK(event.status.authenticated && !event.status.enabled);
      }
      if (event.has_controller_rejects) FUZZ_CHECK(event.controller_rejects.bad_crc == 0);
    }
  }

  CanNodeConfig config_{};
  bool authenticated_ = false;  // authenticated, with the key
  bool missing_key_ = false;    // authenticated, without
  bool attack_host_ = false;
  ModelView model_{};
  OutputLimits limits_{};
  Scalar dt_ = 0;
  std::uint32_t stop_periods_ = 0;
  bool overrun_every_period_ = false;

  CanNode node_;
  std::uint64_t firmware_seed_ = 0;
  can::SessionAuth reference_auth_;
  can::ControllerRx reference_rx_;
  can::HostRx host_rx_;  // unauthenticated, the raw traffic
  can::SessionAuth monitor_auth_;
  can::HostRx monitor_rx_;  // authenticated, the raw traffic and the node's frames; nobody signs for it
  // The genuine host: its session, counters and receiver (the node's frames).
  std::uint64_t host_seed_ = 0;
  can::SessionAuth host_auth_;
  can::E2eSender host_tx_;
  can::HostRx node_rx_;
  std::uint8_t host_sequence_ = 0;
  std::uint16_t host_camera_ms_ = 0;
  std::uint32_t host_time_us_ = 0;
  Ledger host_ledger_, twist_ledger_;
  SignerKeys host_keys_;  // the host's sending key: the node's nonce it last heard
  SignerKeys fw_keys_;    // the node's sending key: the host's nonce it last took
  Ring genuine_ring_, node_ring_;

  can::E2eSender sender_;  // the forged frames' counters (kFlagProtect)
  std::vector<can::CanFrame> batch_;
  bool batch_has_sync_ = false;
  bool features_since_step_ = false;
  bool genuine_set_taken_ = false;
  bool enable_permitted_ = false;
  bool corners_clean_ = true;  // no forged or replayed corner accepted since the last whole genuine set
  std::uint16_t counter_resync_ids_ = 0;
  std::uint64_t now_us_ = 0;
  std::uint32_t overruns_ = 0;
  std::uint32_t periods_ = 0;
  std::uint32_t periods_not_servoing_ = 0;
  std::uint32_t servoing_steps_ = 0, enabled_steps_ = 0, released_ = 0, twists_taken_ = 0;  // ILVS_FUZZ_TRACE
};

}  // namespace
}  // namespace ilvs::fuzz

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const char* strict = std::getenv("ILVS_FUZZ_STRICT");
  ilvs::fuzz::g_strict = strict != nullptr && strict[0] == '1';
  const char* trace = std::getenv("ILVS_FUZZ_TRACE");
  ilvs::fuzz::g_trace = trace != nullptr && trace[0] == '1';
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace ilvs::fuzz;
  if (size < kHeaderBytes) return 0;
  Harness h(data[0], data[1]);  // a fresh node per input: nothing carries over between inputs
  for (std::size_t at = kHeaderBytes; at + kRecordBytes <= size && !h.exhausted(); at += kRecordBytes) h.record(data + at);
  h.finish();
  return 0;
}
