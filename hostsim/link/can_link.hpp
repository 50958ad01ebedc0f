// The simulated robot's side of the CAN link: feature sets go out as frames, the velocity frames
// that come back drive the robot, as on a real cell where the controller is another computer.
//
// Two pacings, matching the firmware's two time sources (firmware/include/ilvs/can_node.hpp):
// - free-running: the simulation runs at wall-clock pace (1 ms ticks), sends each feature set as
//   it is delivered and applies the newest complete twist whenever it arrives. If no twist has
//   arrived for `link_timeout_s`, the robot is commanded to stop, as a real robot does on
//   communication loss, until twists arrive again.
// - bus-synchronous (lockstep): at every control step the host sends the step's feature frames,
//   then a Sync carrying the step time, and waits (at most `link_timeout_s`) for the twist pair
//   that step produced. Deterministic whatever the machine's speed: the same frames as an
//   in-process run; a missing reply stops the robot for that step.
//
// The bus is any port::CanBus: SocketCAN to a firmware process, or the in-process loopback bus
// with the core behind it (LoopbackFirmware), which gives the same frames without a kernel.
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "arm_scene.hpp"
#include "ilvs/can_node.hpp"
#include "ilvs/protocol/can_protocol.hpp"
#include "port/can_bus.hpp"

namespace ilvs::port {
class CandumpWriter;
class LoopbackBus;
}  // namespace ilvs::port

namespace ilvs::sim {

struct CanLinkConfig {
  bool bus_synchronous = false;
  double link_timeout_s = 0.1;  // no twist for this long: the robot stops
  std::string log_path;         // candump log of every frame the host sent and received
  std::string log_interface = "can0";
  double time_scale = 1.0;      // free-running: K wall seconds per simulated second (ilvs-firmware --time-scale)
  // Authenticated link (docs/protocol.md, "Message authentication"): the key both ends share.
  // Empty: the unauthenticated protocol. beginRun() waits up to `session_timeout_s` (wall, times
  // the time scale) for the controller's Session frame before it sends anything else.
  std::optional<LinkKey> key;
  double session_timeout_s = 2.0;
};

struct CanLinkStats {
  std::uint64_t frames_sent = 0;
  std::uint64_t send_failures = 0;       // the bus refused a frame (full queue)
  std::uint64_t twists_received = 0;
  std::uint64_t link_losses = 0;         // times the robot stopped for want of twists
  std::uint64_t re_enables = 0;          // the controller said "not enabled" mid-run (it restarted): enabled again
  std::uint64_t steps_without_reply = 0; // bus-synchronous: Syncs not answered in time
  std::uint64_t late_ticks = 0;          // free-running: ticks the simulation ran behind the wall clock
  double max_lateness_ms = 0;
  // Free-running: the most the simulation fell behind its pace within any window of one feature
  // timeout (simulated ms), and when. Above half the timeout the firmware may have stopped for the
  // simulation's own stall (a starved VM), not for anything on the bus.
  double max_stall_ms = 0;
  double max_stall_at_s = 0;
  // Free-running: the gaps between the feature sets the host sent, in the firmware's time (wall
  // time over the slow-motion scale). A gap beyond the firmware's feature timeout stops it for the
  // simulation's sake; `fed_tail_s` is how long the run's end had every gap within the timeout
  // (simulated s). A run judged on its last seconds can be judged only if that tail covers them.
  double max_feature_gap_ms = 0;
  std::uint64_t feature_gaps_over_timeout = 0;
  double fed_since_s = 0;
  double last_tick_s = 0;
  double run_wall_s = 0;  // free-running: wall time from the run's start to its last tick
  std::uint64_t receive_queue_drops = 0;  // frames lost in the host's own receive queue (SO_RXQ_OVFL)
  double max_reply_wait_ms = 0;          // bus-synchronous: Sync sent → twist pair back
  bool have_status = false;
  ControllerStatus last_status{};        // as the controller reported it
  can::BusRejectCounters controller_rejects{};  // the controller's receive rejects, as reported
  RejectCounters host_rejects{};         // what the host's receiver dropped
  bool authenticated = false;            // this link signs and verifies its frames
  std::uint64_t sessions_sent = 0;       // the host's Session frames
};

class CanLink final : public ExternalController {
 public:
  // `wait_readable(timeout_us)` sleeps until the bus has a frame or the time passed (SocketCAN:
  // poll; loopback: steps the in-process firmware).
  CanLink(port::CanBus& bus, std::function<bool(std::int64_t)> wait_readable, const CanLinkConfig& config);
  ~CanLink() override;

  void beginRun(const Scenario& scenario) override;
  Twist6d tick(std::uint64_t now_us, bool control_tick, const FeatureSet* features, ControllerState* state) override;

  const CanLinkStats& stats() const { return stats_; }
  std::string metricsLine() const;  // "key=value ..." for logs and tests

 private:
  void send(const can::CanFrame& frame);
  // The host's groups, signed when authenticated (nothing goes out before the controller's nonce is known).
  void sendFeatures(const FeatureSet& features);
  void sendCommand(const HostCommand& command);
  void sendSync(std::uint32_t time_us);
  void sendSession();
  void handshake();  // authenticated: the controller's nonce, before anything else is sent
  void checkControllerMode(const ControllerStatus& status) const;  // throws on a mismatch of modes
  enum class Received { kNothing, kOther, kTwist };
  Received receiveOne();
  Twist6d tickSynchronous(std::uint64_t now_us, bool control_tick, const FeatureSet* features);
  Twist6d tickFreeRunning(std::uint64_t now_us, const FeatureSet* features);

  port::CanBus& bus_;
  std::function<bool(std::int64_t)> wait_readable_;
  CanLinkConfig config_;
  std::unique_ptr<port::CandumpWriter> log_;
  can::E2eSender sender_;
  can::HostRx receiver_;
  can::SessionAuth auth_;
  std::uint64_t last_session_us_ = 0;  // simulation time of the last Session frame
  static constexpr std::uint64_t kSessionInterval_us = 100000;
  CanLinkStats stats_{};
  Twist6d twist_ = Twist6d::Zero();     // the newest complete twist received
  std::uint64_t wall_start_us_ = 0;
  std::uint64_t last_twist_wall_us_ = 0;
  bool stopped_for_loss_ = false;
  void recordPace(std::uint64_t now_us, std::uint64_t lateness_us);
  void recordFeatureGap(std::uint64_t now_us, std::uint64_t wall_us);
  std::deque<std::pair<std::uint64_t, std::uint64_t>> pace_window_;  // (sim µs, lateness µs), lateness increasing
  // The run wants the controller enabled: a Status saying otherwise (a restarted controller) gets
  // the mode and the enable request again, at most every kReEnableInterval_s (slow motion scaled).
  void enableController();
  static constexpr double kReEnableInterval_s = 0.1;
  std::uint64_t last_features_wall_us_ = 0;
  bool run_active_ = false;
  CompensationMode run_mode_ = CompensationMode::kNone;
  std::uint64_t last_enable_wall_us_ = 0;
};

// The firmware core behind an in-process loopback bus, bus-synchronous: the reference the
// SocketCAN runs are compared with, and the link's own tests.
class LoopbackFirmware {
 public:
  // `key`: authenticated with it (nullptr: unauthenticated).
  LoopbackFirmware(const ModelView& model, const ControllerSettings& settings, const LinkKey* key = nullptr);
  ~LoopbackFirmware();
  port::CanBus& hostEndpoint();
  // Steps the core on every Sync it has received; true if the host has frames waiting.
  bool pump(std::int64_t timeout_us);
  const CanNode& node() const { return node_; }

 private:
  std::unique_ptr<port::LoopbackBus> bus_;
  CanNode node_;
};

// The firmware's configuration for a scenario's controller settings (mode, λ, k_i, rate).
CanNodeConfig firmwareConfigFor(const ControllerSettings& settings, bool bus_synchronous);

}  // namespace ilvs::sim

namespace ilvs::sim {

// How a run reaches the firmware: the core in-process behind the loopback bus (default), or an
// ilvs-firmware process on a SocketCAN interface, started for the run (both lockstep).
struct LinkOptions {
  std::string can_interface;    // empty: loopback
  std::string firmware_binary;  // ilvs-firmware, with can_interface
  std::string output_dir = "/tmp";  // the firmware processes' output
  // Authenticated (the default): the loopback's two ends share a fresh random key per run; over
  // SocketCAN both ends read `key_path` (required then).
  bool authenticated = true;
  std::string key_path;
};

// Runs `scene` (built for `scenario`) from q0 over the link; the oracle runs in-process.
// Throws std::runtime_error if the link cannot be set up or the firmware process fails.
RunResult runOverLink(ArmScene& scene, const Scenario& scenario, const ModelView& model, const LinkOptions& link,
                      const JointVector& q0);

}  // namespace ilvs::sim
