#include "bus_faults.hpp"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <utility>

namespace ilvs::sim {

BusFaultInjector::BusFaultInjector(std::uint32_t seed, BusFaultConfig config)
    : rng_(seed), config_(std::move(config)), spoof_rng_(seed ^ 0x5A0F5EEDu) {}

void BusFaultInjector::configure(const BusFaultConfig& config) { config_ = config; }

double BusFaultInjector::uniform() { return static_cast<double>(rng_()) * (1.0 / 4294967296.0); }

std::uint32_t BusFaultInjector::below(std::uint32_t n) { return static_cast<std::uint32_t>(rng_() % n); }

bool BusFaultInjector::chance(double p) { return p > 0 && uniform() < p; }

std::uint32_t BusFaultInjector::countFor(double rate) {
  if (!(rate > 0)) return 0;
  const double whole = std::floor(rate);
  return static_cast<std::uint32_t>(whole) + (chance(rate - whole) ? 1u : 0u);
}

bool BusFaultInjector::applies(std::uint32_t id) const {
  return config_.ids.empty() || std::find(config_.ids.begin(), config_.ids.end(), id) != config_.ids.end();
}

void BusFaultInjector::hold(const can::CanFrame& frame, Kind kind, std::uint64_t at_us) {
  queue_.emplace(Due{at_us, order_++}, Held{frame, kind});
}

void BusFaultInjector::corrupt(can::CanFrame& frame) {
  const std::uint32_t bytes = std::max<std::uint32_t>(1, std::min<std::uint32_t>(frame.dlc, 8));
  if (config_.corruption == Corruption::kByte) {
    frame.data[below(bytes)] ^= static_cast<std::uint8_t>(1 + below(255));  // never xor 0: the byte changes
  } else {
    const std::uint32_t bit = below(8 * bytes);
    frame.data[bit / 8] ^= static_cast<std::uint8_t>(1u << (bit % 8));
  }
}

can::CanFrame BusFaultInjector::randomPayload(std::uint32_t id) {
  can::CanFrame frame{};
  frame.id = id;
  frame.dlc = can::kDlc;
  for (int i = 1; i < 8; ++i) frame.data[i] = static_cast<std::uint8_t>(below(256));
  return frame;
}

void BusFaultInjector::push(const can::CanFrame& frame, std::uint64_t now_us) {
  ++stats_.frames_in;
  // The spoofing node sees the frame start on the bus and sends its own first (it can: it knows
  // the sender's period); then it learns from the frame.
  if (config_.spoof.any()) spoofBefore(frame, now_us);
  observe(frame);
  const int index = can::messageIndex(frame.id);
  if (index >= 0) {  // what a replay can send again: the frame as its sender sent it
    History& h = history_[index];
    h.frames[h.next] = frame;
    h.next = (h.next + 1) % kHistory;
    h.count = std::min(h.count + 1, kHistory);
  }
  if (!applies(frame.id)) {  // untouched: it may overtake frames the faults hold
    hold(frame, Kind::kFrame, now_us);
    return;
  }
  if (chance(config_.drop_probability)) {
    ++stats_.dropped;
    return;
  }
  can::CanFrame sent = frame;
  if (chance(config_.corrupt_probability)) {
    corrupt(sent);
    ++stats_.corrupted;
  }
  if (chance(config_.wrong_dlc_probability)) {
    const std::uint32_t other = below(8);  // one of the 8 lengths in 0..8 that are not the frame's
    sent.dlc = static_cast<std::uint8_t>(other >= sent.dlc ? other + 1 : other);
    ++stats_.wrong_dlc;
  }
  std::uint64_t at = now_us + config_.delay_us;
  if (config_.delay_us > 0) ++stats_.delayed;
  if (config_.reorder_max_us > 0 && chance(config_.reorder_probability)) {
    at += 1 + static_cast<std::uint64_t>(rng_() % config_.reorder_max_us);  // not last_release_us_: others overtake it
    ++stats_.reordered;
  } else {
    at = std::max(at, last_release_us_);
    last_release_us_ = at;
  }
  hold(sent, Kind::kFrame, at);
  if (index >= 0 && chance(config_.replay_probability)) {
    const History& h = history_[index];
    const std::size_t depth = std::min<std::size_t>(below(config_.replay_max_depth + 1), h.count - 1);
    hold(h.frames[(h.next + kHistory - 1 - depth) % kHistory], Kind::kReplay, at);
    ++stats_.replayed;
  }
}

void BusFaultInjector::tick(std::uint64_t now_us) {
  ++ticks_;
  if (config_.spoof.command_every_ticks > 0 && ticks_ % config_.spoof.command_every_ticks == 0) spoofCommand(now_us);
  const auto& ids = config_.foreign_ids;
  if (!ids.empty()) {
    for (std::uint32_t n = countFor(config_.foreign_bad_crc_per_tick); n > 0; --n) {
      can::CanFrame frame = randomPayload(ids[below(static_cast<std::uint32_t>(ids.size()))]);
      frame.data[0] = static_cast<std::uint8_t>(can::crcOf(frame) ^ (1 + below(255)));
      hold(frame, Kind::kFrame, now_us);
      ++stats_.foreign_bad_crc;
    }
    // Counter and CRC are written when the frame is delivered, against the receiver's state then.
    for (std::uint32_t n = countFor(config_.foreign_valid_crc_per_tick); n > 0; --n) {
      hold(randomPayload(ids[below(static_cast<std::uint32_t>(ids.size()))]), Kind::kForeignValidCrc, now_us);
    }
  }
  for (std::uint32_t n = config_.flood_frames_per_tick; n > 0; --n) {
    can::CanFrame frame;
    if (flood_on_ours_ && !ids.empty()) {
      frame = randomPayload(ids[below(static_cast<std::uint32_t>(ids.size()))]);
      frame.data[0] = static_cast<std::uint8_t>(can::crcOf(frame) ^ (1 + below(255)));
    } else {
      std::uint32_t id = below(0x800);
      while (can::messageIndex(id) >= 0) id = below(0x800);
      frame = randomPayload(id);
      frame.data[0] = static_cast<std::uint8_t>(below(256));
    }
    flood_on_ours_ = !flood_on_ours_;
    hold(frame, Kind::kFrame, now_us);
    ++stats_.flood;
  }
}

void BusFaultInjector::craftForeignValidCrc(can::CanFrame& frame) {
  const can::CounterState& state = receiver_[can::messageIndex(frame.id)];
  if (!state.seen) {  // any counter would be accepted as the first one: send it with a wrong CRC instead
    frame.data[0] = static_cast<std::uint8_t>(can::crcOf(frame) ^ (1 + below(255)));
    ++stats_.foreign_bad_crc;
    return;
  }
  // Stale (delta 0) or jumped (delta 4..14); never 1..3, which a receiver cannot tell from its sender.
  const std::uint32_t delta = below(12) == 0 ? 0 : can::kMaxCounterDelta + 1 + below(can::kCounterModulo - can::kMaxCounterDelta - 1);
  can::protect(frame, static_cast<std::uint8_t>((state.last + delta) % can::kCounterModulo));
  ++stats_.foreign_valid_crc;
}

void BusFaultInjector::follow(const can::CanFrame& frame, Kind kind) {
  const int index = can::messageIndex(frame.id);
  if (index < 0 || frame.dlc != can::kDlc || frame.data[0] != can::crcOf(frame)) return;
  can::CounterState& state = receiver_[index];
  switch (can::checkCounter(state, can::counterOf(frame))) {
    case can::CounterVerdict::kAccept:
      if (kind == Kind::kReplay) ++stats_.replays_counter_accepted;
      [[fallthrough]];
    case can::CounterVerdict::kJumped:  // the receiver resynchronises on it
      state.seen = true;
      state.last = can::counterOf(frame);
      break;
    case can::CounterVerdict::kRepeated:
    case can::CounterVerdict::kInvalid:
      break;
  }
}

// ---- The spoofing node: only the protocol's public encoders, protect() and receivers; no key.

void BusFaultInjector::observe(const can::CanFrame& frame) {
  const int index = can::messageIndex(frame.id);
  if (index < 0 || frame.dlc != can::kDlc || frame.data[0] != can::crcOf(frame)) return;
  bus_seen_[index] = true;
  bus_counter_[index] = can::counterOf(frame);
  // Its own unauthenticated receivers decode the sender's data (they ignore authenticators).
  // The newest set whatever its sequence: a listener has no older set to protect.
  spy_features_.restartFeatureStream();
  can::RxEvent fw_event;
  if (spy_features_.accept(frame, fw_event) == can::FrameCheck::kOk && fw_event.has_features) {
    have_set_ = true;
    last_set_ = fw_event.features;
  }
  can::HostRxEvent host_event;
  if (spy_twists_.accept(frame, host_event) == can::FrameCheck::kOk && host_event.has_twist) {
    have_twist_ = true;
    last_pair_sequence_ = host_event.twist_pair_sequence;
    std::copy(std::begin(host_event.twist), std::end(host_event.twist), std::begin(last_twist_));
  }
}

std::uint8_t BusFaultInjector::nextCounterOnBus(std::uint32_t id) {
  const int index = can::messageIndex(id);
  const std::uint8_t counter =
      bus_seen_[index] ? static_cast<std::uint8_t>((bus_counter_[index] + 1) % can::kCounterModulo) : 0;
  bus_seen_[index] = true;  // its own frame is on the bus too
  bus_counter_[index] = counter;
  return counter;
}

void BusFaultInjector::forgeAuthenticator(std::uint32_t id, std::uint64_t now_us) {
  if (!config_.spoof.forged_authenticators) return;
  can::CanFrame frame{id, can::kDlc, {}};
  const std::uint32_t freshness = spoof_rng_() & 0xFFFFu;  // any: it cannot know the session's
  const std::uint32_t mac = spoof_rng_();
  frame.data[2] = static_cast<std::uint8_t>(freshness);
  frame.data[3] = static_cast<std::uint8_t>(freshness >> 8);
  for (int i = 0; i < 4; ++i) frame.data[4 + i] = static_cast<std::uint8_t>(mac >> (8 * i));
  can::protect(frame, nextCounterOnBus(id));
  hold(frame, Kind::kSpoof, now_us);
  ++stats_.forged_authenticators;
}

void BusFaultInjector::spoofBefore(const can::CanFrame& genuine, std::uint64_t now_us) {
  const SpoofConfig& spoof = config_.spoof;
  can::E2eSender scratch;  // the encoders' own counters are overwritten by protect()
  if (genuine.id == can::featureCornerId(0) && have_set_ && (spoof.feature_shift_u_px != 0 || spoof.feature_shift_v_px != 0)) {
    FeatureSet set = last_set_;
    set.sequence = static_cast<std::uint8_t>(last_set_.sequence + 1);  // newer than the last one: taken
    for (int i = 0; i < kCorners; ++i) {
      set.corners_px[2 * i] += spoof.feature_shift_u_px;
      set.corners_px[2 * i + 1] += spoof.feature_shift_v_px;
    }
    for (can::CanFrame frame : can::encodeFeatureSet(set, scratch)) {
      can::protect(frame, nextCounterOnBus(frame.id));
      hold(frame, Kind::kSpoof, now_us);
    }
    ++stats_.spoofed_sets;
    forgeAuthenticator(can::kIdFeatureAuth, now_us);
  }
  if (genuine.id == can::kIdTwistLinear && have_twist_ && spoof.twist_offset_vx_mps != 0) {
    float twist[kTwistDim];
    std::copy(std::begin(last_twist_), std::end(last_twist_), std::begin(twist));
    twist[0] += spoof.twist_offset_vx_mps;
    const auto pair_sequence = static_cast<std::uint8_t>((last_pair_sequence_ + 1) % can::kTwistPairSequenceModulo);
    for (can::CanFrame frame : can::encodeTwist(twist, pair_sequence, scratch)) {
      can::protect(frame, nextCounterOnBus(frame.id));
      hold(frame, Kind::kSpoof, now_us);
    }
    ++stats_.spoofed_pairs;
    forgeAuthenticator(can::kIdTwistAuth, now_us);
  }
}

void BusFaultInjector::spoofCommand(std::uint64_t now_us) {
  can::E2eSender scratch;
  can::CanFrame frame = can::encodeHostCommand(config_.spoof.command, scratch);
  can::protect(frame, nextCounterOnBus(frame.id));
  hold(frame, Kind::kSpoof, now_us);
  ++stats_.spoofed_commands;
  forgeAuthenticator(can::kIdHostCommandAuth, now_us);
}

bool BusFaultInjector::pop(can::CanFrame& frame, std::uint64_t now_us) {
  if (queue_.empty() || queue_.begin()->first.at_us > now_us) return false;
  Held held = queue_.begin()->second;
  queue_.erase(queue_.begin());
  if (held.kind == Kind::kForeignValidCrc) craftForeignValidCrc(held.frame);
  follow(held.frame, held.kind);
  frame = held.frame;
  ++stats_.frames_out;
  return true;
}

FaultInjectingBus::FaultInjectingBus(port::CanBus& inner, BusFaultInjector* outgoing, BusFaultInjector* incoming)
    : inner_(inner), outgoing_(outgoing), incoming_(incoming) {}

void FaultInjectingBus::flush() {
  can::CanFrame frame;
  while (outgoing_->pop(frame, now_us_)) {
    if (!inner_.send(frame)) ++inner_send_failures_;
  }
}

void FaultInjectingBus::advanceTo(std::uint64_t now_us) {
  now_us_ = now_us;
  if (outgoing_ != nullptr) {
    outgoing_->tick(now_us);
    flush();
  }
  if (incoming_ != nullptr) incoming_->tick(now_us);
}

bool FaultInjectingBus::send(const can::CanFrame& frame) {
  if (outgoing_ == nullptr) return inner_.send(frame);
  outgoing_->push(frame, now_us_);
  flush();
  return true;
}

bool FaultInjectingBus::receive(can::CanFrame& frame) {
  if (incoming_ == nullptr) return inner_.receive(frame);
  can::CanFrame arrived;
  while (inner_.receive(arrived)) incoming_->push(arrived, now_us_);
  return incoming_->pop(frame, now_us_);
}

}  // namespace ilvs::sim
