#include "can_link.hpp"

#include <algorithm>
#include <cstdio>
#include <iterator>
#include <stdexcept>

#include "port/linux/candump_log.hpp"
#include "port/linux/link_key.hpp"
#include "port/linux/linux_clock.hpp"
#include "port/loopback/loopback_bus.hpp"
#include "port/replay/frame_replay.hpp"

namespace ilvs::sim {

CanNodeConfig firmwareConfigFor(const ControllerSettings& settings, bool bus_synchronous) {
  CanNodeConfig config = port::lockstepConfig(compensationModeOf(settings.kind), static_cast<Scalar>(settings.lambda),
                                              static_cast<Scalar>(settings.rate_hz));
  config.controller.integral_gain = static_cast<Scalar>(settings.integral_gain);
  config.bus_synchronous = bus_synchronous;
  return config;
}

CanLink::CanLink(port::CanBus& bus, std::function<bool(std::int64_t)> wait_readable, const CanLinkConfig& config)
    : bus_(bus), wait_readable_(std::move(wait_readable)), config_(config) {
  if (!config.log_path.empty()) {
    log_ = std::make_unique<port::CandumpWriter>();
    std::string error;
    if (!log_->open(config.log_path, config.log_interface, error)) throw std::runtime_error("--can-log " + error);
  }
  if (config_.key) {
    auth_.start(can::AuthRole::kHost, config_.key->key, config_.key->boot_seed);
    receiver_.authenticateWith(&auth_);
    stats_.authenticated = true;
    config_.key.reset();  // expanded into auth_; no copy of the key kept
  }
}

CanLink::~CanLink() = default;

void CanLink::send(const can::CanFrame& frame) {
  if (log_) log_->write(port::monotonicNowUs(), frame);
  if (bus_.send(frame)) {
    ++stats_.frames_sent;
  } else {
    ++stats_.send_failures;
  }
}

void CanLink::sendFeatures(const FeatureSet& features) {
  if (!stats_.authenticated) {
    for (const can::CanFrame& frame : can::encodeFeatureSet(features, sender_)) send(frame);
    return;
  }
  can::CanFrame frames[kCorners + 1];
  const std::size_t n = can::encodeFeatureSetAuthenticated(features, sender_, auth_, frames);
  for (std::size_t i = 0; i < n; ++i) send(frames[i]);
}

void CanLink::sendCommand(const HostCommand& command) {
  if (!stats_.authenticated) return send(can::encodeHostCommand(command, sender_));
  can::CanFrame frames[2];
  const std::size_t n = can::encodeHostCommandAuthenticated(command, sender_, auth_, frames);
  for (std::size_t i = 0; i < n; ++i) send(frames[i]);
}

void CanLink::sendSync(std::uint32_t time_us) {
  if (!stats_.authenticated) return send(can::encodeSync(time_us, sender_));
  can::CanFrame frames[2];
  const std::size_t n = can::encodeSyncAuthenticated(time_us, sender_, auth_, frames);
  for (std::size_t i = 0; i < n; ++i) send(frames[i]);
}

void CanLink::sendSession() {
  send(can::encodeSession(can::kIdHostSession, auth_.announcement(), sender_));
  ++stats_.sessions_sent;
}

void CanLink::checkControllerMode(const ControllerStatus& status) const {
  if (status.authenticated == stats_.authenticated) return;
  throw std::runtime_error(status.authenticated
                               ? "the controller runs authenticated (its Status says so) and this host does not: give "
                                 "the host the link key (--key FILE)"
                               : "the controller runs unauthenticated (its Status says so) and this host is "
                                 "authenticated: start the controller with --key FILE, or run the host with --no-auth");
}

void CanLink::handshake() {
  if (!stats_.authenticated) return;
  sendSession();
  const std::uint64_t start = port::monotonicNowUs();
  std::uint64_t last_sent = start;
  const auto timeout_us = static_cast<std::int64_t>(config_.session_timeout_s * config_.time_scale * 1e6);
  while (!auth_.canSend()) {
    while (receiveOne() != Received::kNothing && !auth_.canSend()) {
    }
    if (stats_.have_status && stats_.last_status.reason == StopReason::kMissingKey) {
      throw std::runtime_error("the controller has no link key (Status: safe-stop, missing-key): start it with --key FILE");
    }
    if (auth_.canSend()) break;
    const auto waited = static_cast<std::int64_t>(port::monotonicNowUs() - start);
    if (waited >= timeout_us) {
      throw std::runtime_error("no Session frame from the controller within " + std::to_string(config_.session_timeout_s) +
                               " s: is it running on this bus, authenticated (--key FILE)?");
    }
    // Again every 100 ms (slow motion scaled), in case the controller started after the first.
    const auto resend_us = static_cast<std::int64_t>(kSessionInterval_us * config_.time_scale);
    wait_readable_(std::min<std::int64_t>(timeout_us - waited, resend_us));
    if (static_cast<std::int64_t>(port::monotonicNowUs() - last_sent) >= resend_us) {
      sendSession();
      last_sent = port::monotonicNowUs();
    }
  }
}

CanLink::Received CanLink::receiveOne() {
  can::CanFrame frame;
  if (!bus_.receive(frame)) return Received::kNothing;
  if (log_) log_->write(port::monotonicNowUs(), frame);
  can::HostRxEvent event;
  const can::FrameCheck check = receiver_.accept(frame, event);
  stats_.host_rejects = receiver_.rejects();
  stats_.receive_queue_drops = bus_.receiveQueueDrops();
  if (check != can::FrameCheck::kOk) return Received::kOther;
  if (event.announce_session) sendSession();  // the controller restarted: this host drew a new nonce
  if (event.has_status) {
    checkControllerMode(event.status);
    stats_.have_status = true;
    stats_.last_status = event.status;
    const auto interval_us = static_cast<std::uint64_t>(kReEnableInterval_s * config_.time_scale * 1e6);
    if (run_active_ && !event.status.enabled && port::monotonicNowUs() - last_enable_wall_us_ >= interval_us) {
      ++stats_.re_enables;
      enableController();
    }
  }
  if (event.has_controller_rejects) stats_.controller_rejects = event.controller_rejects;
  if (!event.has_twist) return Received::kOther;
  for (int j = 0; j < kTwistDim; ++j) twist_(j) = event.twist[j];
  ++stats_.twists_received;
  last_twist_wall_us_ = port::monotonicNowUs();
  return Received::kTwist;
}

void CanLink::enableController() {
  // The mode first (honoured at rest), then enable.
  sendCommand({HostRequest::kSetMode, run_mode_});
  sendCommand({HostRequest::kEnable, CompensationMode::kNone});
  last_enable_wall_us_ = port::monotonicNowUs();
}

void CanLink::beginRun(const Scenario& scenario) {
  twist_.setZero();
  stopped_for_loss_ = false;
  pace_window_.clear();
  last_features_wall_us_ = 0;
  run_active_ = true;
  run_mode_ = compensationModeOf(scenario.controller.kind);
  handshake();
  last_session_us_ = 0;
  enableController();
  wall_start_us_ = port::monotonicNowUs();
  last_twist_wall_us_ = wall_start_us_;
}

Twist6d CanLink::tick(std::uint64_t now_us, bool control_tick, const FeatureSet* features, ControllerState* state) {
  // Authenticated: the host's nonce again every 100 ms (a controller that started later learns it).
  if (stats_.authenticated && now_us >= last_session_us_ + kSessionInterval_us) {
    sendSession();
    last_session_us_ = now_us;
  }
  const Twist6d twist =
      config_.bus_synchronous ? tickSynchronous(now_us, control_tick, features) : tickFreeRunning(now_us, features);
  if (state != nullptr) *state = stats_.have_status ? stats_.last_status.state : ControllerState::kBoot;
  return twist;
}

Twist6d CanLink::tickSynchronous(std::uint64_t now_us, bool control_tick, const FeatureSet* features) {
  if (!control_tick) return twist_;
  if (features != nullptr) sendFeatures(*features);
  sendSync(static_cast<std::uint32_t>(now_us));
  const std::uint64_t sent_at = port::monotonicNowUs();
  const auto timeout_us = static_cast<std::int64_t>(config_.link_timeout_s * 1e6);
  for (;;) {
    // Status frames may come before the pair: read until the step's twist is complete.
    Received got = Received::kOther;
    while (got == Received::kOther) got = receiveOne();
    if (got == Received::kTwist) {
      stats_.max_reply_wait_ms = std::max(stats_.max_reply_wait_ms, (port::monotonicNowUs() - sent_at) / 1000.0);
      stopped_for_loss_ = false;
      return twist_;
    }
    const auto waited = static_cast<std::int64_t>(port::monotonicNowUs() - sent_at);
    if (waited >= timeout_us) {
      ++stats_.steps_without_reply;
      if (!stopped_for_loss_) ++stats_.link_losses;
      stopped_for_loss_ = true;
      twist_.setZero();  // no answer: the robot stops
      return twist_;
    }
    wait_readable_(timeout_us - waited);
  }
}

Twist6d CanLink::tickFreeRunning(std::uint64_t now_us, const FeatureSet* features) {
  // Wall-clock pace: tick k happens at start + k ms (times the slow-motion scale).
  const std::uint64_t due = wall_start_us_ + static_cast<std::uint64_t>(static_cast<double>(now_us) * config_.time_scale);
  const std::uint64_t wall = port::monotonicNowUs();
  if (wall < due) {
    timespec until{static_cast<time_t>(due / 1000000u), static_cast<long>((due % 1000000u) * 1000u)};
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &until, nullptr);
  } else if (wall - due > 1000) {
    ++stats_.late_ticks;
    stats_.max_lateness_ms = std::max(stats_.max_lateness_ms, (wall - due) / 1000.0);
  }
  recordPace(now_us, wall > due ? wall - due : 0);
  stats_.last_tick_s = static_cast<double>(now_us) * 1e-6;
  stats_.run_wall_s = static_cast<double>(port::monotonicNowUs() - wall_start_us_) * 1e-6;
  if (features != nullptr) {
    recordFeatureGap(now_us, port::monotonicNowUs());
    sendFeatures(*features);
  }
  while (receiveOne() != Received::kNothing) {  // everything pending: the newest twist wins
  }
  const std::uint64_t silent_us = port::monotonicNowUs() - last_twist_wall_us_;
  if (silent_us > static_cast<std::uint64_t>(config_.link_timeout_s * config_.time_scale * 1e6)) {
    if (!stopped_for_loss_) ++stats_.link_losses;
    stopped_for_loss_ = true;
    return Twist6d::Zero();  // communication lost: the robot stops
  }
  stopped_for_loss_ = false;
  return twist_;
}

void CanLink::recordPace(std::uint64_t now_us, std::uint64_t lateness_us) {
  // A sliding minimum of the lateness over the last feature timeout: what the lateness grew by in
  // that window is how long the firmware waited on the simulation, beyond the scaled pace. A
  // steady lag does not count; a stall, or a pace the machine cannot keep, does.
  static const std::uint64_t window_us = ControllerConfig{}.feature_timeout_us;
  while (!pace_window_.empty() && pace_window_.back().second >= lateness_us) pace_window_.pop_back();
  pace_window_.emplace_back(now_us, lateness_us);
  while (pace_window_.front().first + window_us < now_us) pace_window_.pop_front();
  const double stall_ms = static_cast<double>(lateness_us - pace_window_.front().second) / 1000.0 / config_.time_scale;
  if (stall_ms > stats_.max_stall_ms) {
    stats_.max_stall_ms = stall_ms;
    stats_.max_stall_at_s = static_cast<double>(now_us) * 1e-6;
  }
}

void CanLink::recordFeatureGap(std::uint64_t now_us, std::uint64_t wall_us) {
  static const double timeout_ms = ControllerConfig{}.feature_timeout_us / 1000.0;
  const double now_s = static_cast<double>(now_us) * 1e-6;
  if (last_features_wall_us_ != 0) {
    const double gap_ms = static_cast<double>(wall_us - last_features_wall_us_) / 1000.0 / config_.time_scale;
    stats_.max_feature_gap_ms = std::max(stats_.max_feature_gap_ms, gap_ms);
    if (gap_ms > timeout_ms) {
      ++stats_.feature_gaps_over_timeout;
      stats_.fed_since_s = now_s;
    }
  }
  last_features_wall_us_ = wall_us;
}

std::string CanLink::metricsLine() const {
  const auto& s = stats_;
  const auto& c = s.controller_rejects;
  const auto& h = s.host_rejects;
  char text[1024];
  std::snprintf(text, sizeof text,
                "frames_sent=%llu send_failures=%llu twists_received=%llu link_losses=%llu re_enables=%llu steps_without_reply=%llu "
                "late_ticks=%llu max_lateness_ms=%.2f max_stall_ms=%.2f max_stall_at_s=%.3f max_feature_gap_ms=%.1f "
                "feature_gaps_over_timeout=%llu fed_tail_s=%.3f sim_s=%.3f run_wall_s=%.2f link_timeout_ms=%.0f "
                "max_reply_wait_ms=%.2f host_rejected=%u "
                "host_wrong_dlc=%u host_bad_crc=%u host_bad_counter=%u host_incomplete_pair=%u host_out_of_range=%u "
                "host_unauthenticated=%u host_queue_drops=%llu authenticated=%d sessions_sent=%llu "
                "fw_state=%s fw_reason=%s fw_rejected=%u fw_overruns=%u fw_wrong_dlc=%u fw_bad_crc=%u fw_bad_counter=%u "
                "fw_broken_set=%u fw_stale_set=%u fw_out_of_range=%u fw_unauthenticated=%u",
                static_cast<unsigned long long>(s.frames_sent), static_cast<unsigned long long>(s.send_failures),
                static_cast<unsigned long long>(s.twists_received), static_cast<unsigned long long>(s.link_losses),
                static_cast<unsigned long long>(s.re_enables),
                static_cast<unsigned long long>(s.steps_without_reply), static_cast<unsigned long long>(s.late_ticks),
                s.max_lateness_ms, s.max_stall_ms, s.max_stall_at_s, s.max_feature_gap_ms,
                static_cast<unsigned long long>(s.feature_gaps_over_timeout), s.last_tick_s - s.fed_since_s, s.last_tick_s,
                s.run_wall_s, config_.link_timeout_s * 1000.0,
                s.max_reply_wait_ms,
                h.total(), h.wrong_dlc, h.bad_crc, h.bad_counter, h.incomplete_set, h.out_of_range, h.unauthenticated,
                static_cast<unsigned long long>(s.receive_queue_drops), s.authenticated ? 1 : 0,
                static_cast<unsigned long long>(s.sessions_sent),
                s.have_status ? toString(s.last_status.state) : "none",
                s.have_status ? toString(s.last_status.reason) : "none", s.last_status.rejected_frames,
                s.last_status.overruns, c.wrong_dlc, c.bad_crc, c.bad_counter, c.broken_set, c.stale_set, c.out_of_range,
                c.unauthenticated);
  return text;
}

LoopbackFirmware::LoopbackFirmware(const ModelView& model, const ControllerSettings& settings, const LinkKey* key)
    : bus_(std::make_unique<port::LoopbackBus>()) {
  CanNodeConfig config = firmwareConfigFor(settings, true);
  config.authenticated = key != nullptr;
  const ModelCheck check = node_.init(model, config, key);
  if (check != ModelCheck::kOk) throw std::runtime_error(std::string("the firmware rejected the model: ") + toString(check));
}

LoopbackFirmware::~LoopbackFirmware() = default;

port::CanBus& LoopbackFirmware::hostEndpoint() { return bus_->host(); }

bool LoopbackFirmware::pump(std::int64_t) {
  // One frame at a time: the bus-synchronous node keeps what arrives until a Sync makes a step.
  port::CanBus& fw = bus_->firmware();
  can::CanFrame frame;
  bool stepped = false;
  while (fw.receive(frame)) {
    can::CanFrame tx[kMaxTxFramesPerStep];
    const std::size_t n = node_.step(0, &frame, 1, 0, tx, kMaxTxFramesPerStep);
    for (std::size_t i = 0; i < n; ++i) fw.send(tx[i]);
    stepped = stepped || n > 0;
  }
  return stepped;
}

}  // namespace ilvs::sim

#include "firmware_process.hpp"
#include "port/socketcan/socketcan_bus.hpp"

namespace ilvs::sim {

RunResult runOverLink(ArmScene& scene, const Scenario& scenario, const ModelView& model, const LinkOptions& link,
                      const JointVector& q0) {
  if (runsInSimulation(scenario.controller.kind)) {
    scene.setExternalController(nullptr);
    return scene.run(q0);
  }
  CanLinkConfig config;
  config.bus_synchronous = true;
  RunResult result;
  if (link.can_interface.empty()) {
    // Both ends in this process: a fresh key per run, never written anywhere.
    const LinkKey key = port::randomLinkKey();
    LinkKey firmware_key = key;
    firmware_key.boot_seed = port::randomBootSeed();
    if (link.authenticated) config.key = key;
    LoopbackFirmware firmware(model, scenario.controller, link.authenticated ? &firmware_key : nullptr);
    CanLink can_link(firmware.hostEndpoint(), [&firmware](std::int64_t t) { return firmware.pump(t); }, config);
    scene.setExternalController(&can_link);
    result = scene.run(q0);
    scene.setExternalController(nullptr);
    return result;
  }
  if (link.authenticated) {
    if (link.key_path.empty()) throw std::runtime_error("an authenticated link over " + link.can_interface + " needs a key file (--key FILE)");
    LinkKey key;
    std::string error;
    if (!port::readLinkKey(link.key_path, key, error)) throw std::runtime_error(error);
    config.key = key;
  }
  port::SocketCanBus bus;
  std::string error;
  if (!bus.open(link.can_interface, can::kHostRxIds, std::size(can::kHostRxIds), error)) throw std::runtime_error(error);
  const std::string output = link.output_dir + "/ilvs-firmware-" + scenario.name + ".out";
  FirmwareProcess firmware(link.firmware_binary, link.can_interface, scenario.controller, true, output,
                           link.authenticated ? link.key_path : std::string());
  config.link_timeout_s = 10.0;  // a loaded machine: lockstep waits (it costs nothing when replies are prompt) rather than stopping the robot
  CanLink can_link(bus, [&bus](std::int64_t t) { return bus.waitReadable(t); }, config);
  scene.setExternalController(&can_link);
  result = scene.run(q0);
  scene.setExternalController(nullptr);
  const int status = firmware.stop();
  if (status != 0) throw std::runtime_error("ilvs-firmware exited with " + std::to_string(status) + ": " + readTextFile(output));
  if (can_link.stats().steps_without_reply != 0) {
    throw std::runtime_error(scenario.name + ": " + std::to_string(can_link.stats().steps_without_reply) +
                             " steps got no reply from ilvs-firmware over " + link.can_interface);
  }
  return result;
}

}  // namespace ilvs::sim
