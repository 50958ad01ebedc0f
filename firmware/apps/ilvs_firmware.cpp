// ilvs-firmware: the controller firmware as a Linux process on a SocketCAN interface.
//
//   ilvs-firmware --can vcan0 --key LINK.key [--rate 500] [--mode gmr] [--sync] [--log FW.log] ...
//   ilvs-firmware --replay FW.log [same controller options]     offline determinism check
//
// Authenticated by default (docs/protocol.md, "Message authentication"): --key FILE holds the link
// key (port/linux/link_key.hpp); without it the firmware refuses to servo and says so in Status
// (kMissingKey). --no-auth runs the unauthenticated protocol, for debugging.
//
// Free-running (default): a fixed-rate loop on CLOCK_MONOTONIC with absolute deadlines; each
// period drains the socket, steps the core once and sends its frames. Missed deadlines are counted
// and reported in the Status frame. --sync: the host's Sync frames pace the steps instead (the
// lockstep of deterministic hardware-in-the-loop runs, can_node.hpp).
//
// SIGINT/SIGTERM: free-running, the core is asked to stop and the loop runs on until the command
// has ramped to zero within the limits (at most --stop-timeout), then a zero twist is sent and the
// process exits. Bus-synchronous, where steps need the host's Syncs, a zero twist is sent at once.
// At exit one line "ilvs-firmware: metrics key=value ..." reports the run.
//
// Exit status: 0 after a clean run or replay without mismatches, 1 on an error (no SocketCAN, no
// such interface, a model that fails its check, a replay mismatch), 2 on bad options.
#include <getopt.h>
#include <sched.h>
#include <sys/mman.h>

#include <algorithm>
#include <iterator>
#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "ilvs/can_node.hpp"
#include "ilvs/supervisor.hpp"
#include "model/default_model.hpp"
#include "port/linux/candump_log.hpp"
#include "port/linux/candump_replay.hpp"
#include "port/linux/fixed_rate_loop.hpp"
#include "port/linux/link_key.hpp"
#include "port/linux/linux_clock.hpp"
#include "port/socketcan/socketcan_bus.hpp"

namespace {

using ilvs::CompensationMode;
namespace can = ilvs::can;
namespace port = ilvs::port;

std::atomic<bool> g_stop{false};
void onSignal(int) { g_stop.store(true); }

struct Options {
  std::string interface;
  std::string replay_path;
  std::string log_path;
  double rate_hz = 500;
  CompensationMode mode = CompensationMode::kGmr;
  double lambda = 0;  // 0: the model's
  double integral_gain = 1;
  bool sync = false;
  int fifo_priority = 0;
  bool lock_memory = false;
  double duration_s = 0;  // 0: until a signal
  double stop_timeout_s = 1.0;
  double time_scale = 1.0;  // > 1: slow motion (emulated targets), see --help
  double set_age_ms = 0;    // ILVS+, free-running: the feature sets' age (the camera's latency)
  unsigned status_period = 50;
  bool quiet = false;
  std::string key_path;      // the link key (authenticated mode)
  bool no_auth = false;      // unauthenticated protocol
  bool have_boot_seed = false;  // --boot-seed: replay an authenticated log with its run's seed
  std::uint64_t boot_seed = 0;
};


void usage(std::FILE* out) {
  std::fprintf(out,
               "usage: ilvs-firmware --can IFACE [options]      run on a SocketCAN interface\n"
               "       ilvs-firmware --replay LOG [options]     replay a --log file into the core, compare\n"
               "options:\n"
               "  --rate HZ            control rate (default 500)\n"
               "  --mode M             compensation at start: none, gmr, integral, kalman, ilvs-plus (default gmr);\n"
               "                       the host may change it at rest with HostCommand SetMode\n"
               "  --lambda L           gain [1/s] (default: the model's)\n"
               "  --ki K               integral gain of the PI mode [1/s^2] (default 1)\n"
               "  --sync               bus-synchronous: step on the host's Sync frames (lockstep)\n"
               "  --log FILE           every frame taken in and sent, candump log format\n"
               "  --status-period N    Status + RejectCounters every N steps (default 50)\n"
               "  --fifo PRIO          SCHED_FIFO at this priority (1..99; needs the privilege)\n"
               "  --mlockall           lock all memory (no page faults in the loop)\n"
               "  --duration S         stop after S seconds (default: on SIGINT/SIGTERM)\n"
               "  --stop-timeout S     longest ramp to rest at shutdown (default 1)\n"
               "  --time-scale K       slow motion: each period lasts K times longer on the wall clock and the\n"
               "                       controller's clock runs K times slower (a simulation that cannot keep\n"
               "                       up with real time, e.g. under emulation; the peer uses the same K)\n"
               "  --key FILE           the link key: 32 hex digits (authenticated mode, the default; without a key\n"
               "                       the firmware refuses to servo: Status safe-stop / missing-key)\n"
               "  --no-auth            unauthenticated protocol (debugging; the host must run without too)\n"
               "  --boot-seed N        --replay of an authenticated log: the run's boot seed (its start line)\n"
               "  --set-age MS         ILVS+, free-running: the feature sets' age at arrival, the camera's latency\n"
               "                       (--sync measures it from their camera times; default 0)\n"
               "  --quiet              only errors and the metrics line\n");
}

bool parseNumber(const char* text, double& out) {
  char* end = nullptr;
  out = std::strtod(text, &end);
  return end != text && *end == '\0';
}

int parseOptions(int argc, char** argv, Options& o) {
  enum { kRate = 1, kMode, kLambda, kKi, kSync, kLog, kStatus, kFifo, kLock, kDuration, kStopTimeout, kQuiet, kReplay, kCan, kHelp, kTimeScale,
         kKey, kNoAuth, kBootSeed, kSetAge };
  const option long_options[] = {{"can", required_argument, nullptr, kCan},         {"replay", required_argument, nullptr, kReplay},
                                 {"rate", required_argument, nullptr, kRate},       {"mode", required_argument, nullptr, kMode},
                                 {"lambda", required_argument, nullptr, kLambda},   {"ki", required_argument, nullptr, kKi},
                                 {"sync", no_argument, nullptr, kSync},             {"log", required_argument, nullptr, kLog},
                                 {"status-period", required_argument, nullptr, kStatus},
                                 {"fifo", required_argument, nullptr, kFifo},       {"mlockall", no_argument, nullptr, kLock},
                                 {"duration", required_argument, nullptr, kDuration},
                                 {"stop-timeout", required_argument, nullptr, kStopTimeout},
                                 {"time-scale", required_argument, nullptr, kTimeScale},
                                 {"quiet", no_argument, nullptr, kQuiet},           {"help", no_argument, nullptr, kHelp},
                                 {"key", required_argument, nullptr, kKey},         {"no-auth", no_argument, nullptr, kNoAuth},
                                 {"boot-seed", required_argument, nullptr, kBootSeed},
                                 {"set-age", required_argument, nullptr, kSetAge},
                                 {nullptr, 0, nullptr, 0}};
  int c;
  double value = 0;
  auto bad = [](const char* what, const char* text) {
    std::fprintf(stderr, "ilvs-firmware: %s: '%s'\n", what, text);
    return 2;
  };
  while ((c = getopt_long(argc, argv, "", long_options, nullptr)) != -1) {
    switch (c) {
      case kCan: o.interface = optarg; break;
      case kReplay: o.replay_path = optarg; break;
      case kRate:
        if (!parseNumber(optarg, o.rate_hz) || !(o.rate_hz >= 1 && o.rate_hz <= 10000)) return bad("--rate must be 1..10000 Hz", optarg);
        break;
      case kMode: {
        int found = -1;
        for (int m = 0; m < ilvs::kCompensationModeCount; ++m) {
          if (std::strcmp(optarg, ilvs::compensationModeName(static_cast<CompensationMode>(m))) == 0) found = m;
        }
        if (found < 0) return bad("--mode must be none, gmr, integral, kalman or ilvs-plus", optarg);
        o.mode = static_cast<CompensationMode>(found);
        break;
      }
      case kLambda:
        if (!parseNumber(optarg, o.lambda) || !(o.lambda > 0 && o.lambda < 1000)) return bad("--lambda must be positive", optarg);
        break;
      case kKi:
        if (!parseNumber(optarg, o.integral_gain) || !(o.integral_gain > 0)) return bad("--ki must be positive", optarg);
        break;
      case kSync: o.sync = true; break;
      case kLog: o.log_path = optarg; break;
      case kStatus:
        if (!parseNumber(optarg, value) || !(value >= 1 && value <= 100000)) return bad("--status-period must be 1..100000", optarg);
        o.status_period = static_cast<unsigned>(value);
        break;
      case kFifo:
        if (!parseNumber(optarg, value) || !(value >= 1 && value <= 99)) return bad("--fifo must be 1..99", optarg);
        o.fifo_priority = static_cast<int>(value);
        break;
      case kLock: o.lock_memory = true; break;
      case kDuration:
        if (!parseNumber(optarg, o.duration_s) || !(o.duration_s > 0)) return bad("--duration must be positive", optarg);
        break;
      case kStopTimeout:
        if (!parseNumber(optarg, o.stop_timeout_s) || !(o.stop_timeout_s >= 0)) return bad("--stop-timeout must be >= 0", optarg);
        break;
      case kTimeScale:
        if (!parseNumber(optarg, o.time_scale) || !(o.time_scale >= 1 && o.time_scale <= 100)) return bad("--time-scale must be 1..100", optarg);
        break;
      case kSetAge:
        if (!parseNumber(optarg, o.set_age_ms) || !(o.set_age_ms >= 0 && o.set_age_ms <= 1000)) return bad("--set-age must be 0..1000 ms", optarg);
        break;
      case kQuiet: o.quiet = true; break;
      case kKey: o.key_path = optarg; break;
      case kNoAuth: o.no_auth = true; break;
      case kBootSeed: {
        char* end = nullptr;
        o.boot_seed = std::strtoull(optarg, &end, 0);
        if (end == optarg || *end != '\0') return bad("--boot-seed must be a number", optarg);
        o.have_boot_seed = true;
        break;
      }
      case kHelp: usage(stdout); return 0;
      default: usage(stderr); return 2;
    }
  }
  if (optind < argc) return bad("unexpected argument", argv[optind]);
  if (o.no_auth && !o.key_path.empty()) {
    std::fprintf(stderr, "ilvs-firmware: --key and --no-auth exclude each other\n");
    return 2;
  }
  if (o.interface.empty() == o.replay_path.empty()) {
    std::fprintf(stderr, "ilvs-firmware: give exactly one of --can IFACE and --replay LOG\n");
    usage(stderr);
    return 2;
  }
  return -1;  // go on
}

ilvs::CanNodeConfig nodeConfig(const Options& o) {
  ilvs::CanNodeConfig config;
  config.controller.rate_hz = static_cast<ilvs::Scalar>(o.rate_hz);
  config.controller.mode = o.mode;
  config.controller.lambda = static_cast<ilvs::Scalar>(o.lambda);
  config.controller.integral_gain = static_cast<ilvs::Scalar>(o.integral_gain);
  config.controller.assumed_set_age_s = static_cast<ilvs::Scalar>(o.set_age_ms * 1e-3);
  config.status_period_steps = o.status_period;
  config.bus_synchronous = o.sync;
  config.authenticated = !o.no_auth;
  return config;
}

// The link key of --key (nullptr without one); false with a message on a bad key file.
bool loadKey(const Options& o, ilvs::LinkKey& key, const ilvs::LinkKey*& out) {
  out = nullptr;
  if (o.key_path.empty()) return true;
  std::string error;
  if (!port::readLinkKey(o.key_path, key, error)) {
    std::fprintf(stderr, "ilvs-firmware: %s\n", error.c_str());
    return false;
  }
  if (o.have_boot_seed) key.boot_seed = o.boot_seed;
  out = &key;
  return true;
}

int replay(const Options& o, const ilvs::ModelView& model) {
  try {
    const auto log = port::readCandumpLog(o.replay_path);
    ilvs::LinkKey storage;
    const ilvs::LinkKey* key = nullptr;
    if (!loadKey(o, storage, key)) return 1;
    if (!o.no_auth && (key == nullptr || !o.have_boot_seed)) {
      std::fprintf(stderr, "ilvs-firmware: an authenticated replay needs --key and --boot-seed (or --no-auth)\n");
      return 2;
    }
    const port::ReplayReport r = port::replayIntoCore(log, model, nodeConfig(o), key);
    std::printf("ilvs-firmware: replay of %s: %zu steps, %zu frames in, %zu frames out compared, %zu foreign, %zu mismatches\n",
                o.replay_path.c_str(), r.steps, r.frames_in, r.frames_out, r.foreign_frames, r.mismatches);
    if (r.mismatches != 0) std::printf("  first mismatch: %s\n", r.first_mismatch.c_str());
    if (r.steps == 0) std::fprintf(stderr, "ilvs-firmware: the log holds no control step\n");
    return r.mismatches == 0 && r.steps > 0 ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "ilvs-firmware: %s\n", e.what());
    return 1;
  }
}

// Percentile of a sorted sample (nearest rank).
std::uint64_t percentile(const std::vector<std::uint64_t>& sorted, double p) {
  if (sorted.empty()) return 0;
  const auto rank = static_cast<std::size_t>(p / 100.0 * static_cast<double>(sorted.size() - 1) + 0.5);
  return sorted[std::min(rank, sorted.size() - 1)];
}

class FirmwareProcess {
 public:
  FirmwareProcess(const Options& o, const ilvs::ModelView& model) : o_(o), model_(model) {}

  // `key`: the link key (nullptr: none); the node expands it, the caller may wipe it after.
  int run(const ilvs::LinkKey* key) {
    if (!o_.no_auth && key == nullptr) {
      // Like a failed model check: the firmware stays up and says why over CAN (Status).
      std::fprintf(stderr, "ilvs-firmware: authenticated mode and no --key FILE: servoing is refused (Status: safe-stop, "
                           "missing-key); --no-auth runs the unauthenticated protocol\n");
    }
    boot_seed_ = key != nullptr ? key->boot_seed : 0;
    const ilvs::ModelCheck check = node_.init(model_, nodeConfig(o_), key);
    if (check != ilvs::ModelCheck::kOk) {
      // A firmware that fails its model check stays up and reports the fault over CAN (Status).
      std::fprintf(stderr, "ilvs-firmware: model check failed (%s): servoing is refused\n", ilvs::toString(check));
    }
    std::string error;
    if (!bus_.open(o_.interface, can::kFirmwareRxIds, std::size(can::kFirmwareRxIds), error)) {
      std::fprintf(stderr, "ilvs-firmware: %s\n", error.c_str());
      return 1;
    }
    if (!o_.log_path.empty() && !log_.open(o_.log_path, o_.interface, error)) {
      std::fprintf(stderr, "ilvs-firmware: --log %s\n", error.c_str());
      return 1;
    }
    if (o_.lock_memory && mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
      std::fprintf(stderr, "ilvs-firmware: mlockall: %s\n", std::strerror(errno));
      return 1;
    }
    if (o_.fifo_priority > 0) {
      sched_param param{};
      param.sched_priority = o_.fifo_priority;
      if (sched_setscheduler(0, SCHED_FIFO, &param) != 0) {
        std::fprintf(stderr, "ilvs-firmware: SCHED_FIFO %d: %s\n", o_.fifo_priority, std::strerror(errno));
        return 1;
      }
    }
    latencies_us_.reserve(1u << 20);  // before the loop: no allocation inside it
    realtime_minus_monotonic_us_ = static_cast<std::int64_t>(port::realtimeNowUs() - port::monotonicNowUs());
    if (!o_.quiet) {
      std::printf("ilvs-firmware: %s on %s, %g Hz%s, mode %s, lambda %g, model K = %d CRC-32 0x%08X, %s\n",
                  o_.sync ? "bus-synchronous" : "free-running", o_.interface.c_str(), o_.rate_hz,
                  o_.time_scale > 1 ? (" (slow motion x" + std::to_string(o_.time_scale).substr(0, 4) + ")").c_str() : "",
                  ilvs::compensationModeName(o_.mode), o_.lambda > 0 ? o_.lambda : double(model_.geometry->lambda),
                  model_.gmr.count, model_.crc32, authText().c_str());
      std::fflush(stdout);
    }
    if (o_.sync) {
      runSynchronous();
    } else {
      runFreeRunning();
    }
    log_.close();
    report();
    return 0;
  }

 private:
  std::string authText() const {
    if (o_.no_auth) return "unauthenticated";
    if (node_.missingKey()) return "authenticated, NO KEY";
    char text[64];
    std::snprintf(text, sizeof text, "authenticated, boot seed 0x%016llx", static_cast<unsigned long long>(boot_seed_));
    return text;
  }

  // The kernel's receive time of a frame, on the control clock.
  std::uint64_t toMonotonic(std::uint64_t realtime_us) const {
    return static_cast<std::uint64_t>(static_cast<std::int64_t>(realtime_us) - realtime_minus_monotonic_us_);
  }

  void takeIn(const can::CanFrame& frame, std::uint64_t kernel_us) {
    const std::uint64_t mono = kernel_us != 0 ? toMonotonic(kernel_us) : port::monotonicNowUs();
    // What makes a set or a Sync usable: its last corner or the Sync, authenticated their authenticator.
    if (o_.no_auth ? (frame.id >= can::featureCornerId(0) && frame.id <= can::featureCornerId(3))
                   : frame.id == can::kIdFeatureAuth) {
      last_corner_kernel_us_ = kernel_us;
    }
    if (frame.id == (o_.no_auth ? can::kIdSync : can::kIdSyncAuth)) last_sync_kernel_us_ = kernel_us;
    // Free-running, the log's steps carry the controller's (slowed) clock: its frames in do too.
    log_.write(o_.sync ? mono : controllerTime(mono), frame);
  }

  // The controller's clock in free-running mode: the wall clock, slowed down by the time scale.
  std::uint64_t controllerTime(std::uint64_t wall_us) const {
    // Signed: a frame's kernel time may precede the loop's start.
    const double since_start_us = static_cast<double>(static_cast<std::int64_t>(wall_us - clock_start_us_));
    return static_cast<std::uint64_t>(static_cast<std::int64_t>(clock_start_us_) +
                                      static_cast<std::int64_t>(since_start_us / o_.time_scale));
  }

  void stepAndSend(std::uint64_t now_us, std::uint32_t overruns) {
    const std::uint64_t begin = port::monotonicNowUs();
    can::CanFrame tx[ilvs::kMaxTxFramesPerStep];
    const std::uint32_t steps_before = node_.steps();
    const std::size_t sent = node_.step(now_us, rx_, rx_count_, overruns, tx, ilvs::kMaxTxFramesPerStep);
    rx_count_ = 0;
    for (std::size_t i = 0; i < sent; ++i) {
      if (tx[i].id == can::kIdTwistLinear && first_twist_us_ == 0) first_twist_us_ = o_.sync ? port::monotonicNowUs() : now_us;
      bus_.send(tx[i]);
      log_.write(o_.sync ? port::monotonicNowUs() : now_us, tx[i]);  // free-running: the step's time
    }
    const std::uint64_t end = port::monotonicNowUs();
    if (node_.steps() == steps_before) return;
    worst_step_us_ = std::max(worst_step_us_, end - begin);
    // Latency: the kernel's receive time of what triggered the output → the twist handed to the kernel.
    const std::uint64_t trigger = o_.sync ? last_sync_kernel_us_ : last_corner_kernel_us_;
    if ((o_.sync || node_.lastStepHadFeatures()) && trigger != 0 && latencies_us_.size() < latencies_us_.capacity()) {
      const std::uint64_t sent_at = port::realtimeNowUs();
      latencies_us_.push_back(sent_at > trigger ? sent_at - trigger : 0);
    }
  }

  void drain() {
    can::CanFrame frame;
    std::uint64_t kernel_us = 0;
    while (rx_count_ < kMaxRx && bus_.receive(frame, kernel_us)) {
      rx_[rx_count_++] = frame;
      takeIn(frame, kernel_us);
    }
  }

  void runFreeRunning() {
    port::FixedRateLoop loop(static_cast<std::uint64_t>(1e9 * o_.time_scale / o_.rate_hz + 0.5));
    clock_start_us_ = port::monotonicNowUs();
    std::uint64_t stop_started = 0;
    for (;;) {
      bool on_time = true;
      const std::uint64_t now = controllerTime(loop.waitNext(on_time));
      const bool time_up =
          o_.duration_s > 0 && now - clock_start_us_ >= static_cast<std::uint64_t>(o_.duration_s * 1e6);
      if ((g_stop.load() || time_up) && stop_started == 0) {
        node_.requestStop();
        stop_started = now;
        log_.close();  // the log holds the control steps up to the shutdown, which a replay cannot know of
      }
      drain();
      stepAndSend(now, loop.overruns());
      overruns_ = loop.overruns();
      recordStepTime(now);
      if (stop_started != 0) {
        const bool at_rest = node_.outputs().velocity.isZero(0);
        if (at_rest || now - stop_started >= static_cast<std::uint64_t>(o_.stop_timeout_s * 1e6)) {
          stop_ramp_us_ = now - stop_started;
          break;
        }
      }
    }
    sendZeroTwist();
  }

  // The controller's clock at each free-running step: the run's length and its longest gap
  // between two steps (a machine that did not schedule the loop, or a loop that blocked).
  void recordStepTime(std::uint64_t now_us) {
    if (first_step_us_ == 0) first_step_us_ = now_us;
    if (last_step_us_ != 0) max_step_gap_us_ = std::max(max_step_gap_us_, now_us - last_step_us_);
    last_step_us_ = now_us;
  }

  void runSynchronous() {
    const std::uint64_t start = port::monotonicNowUs();
    while (!g_stop.load()) {
      if (o_.duration_s > 0 && port::monotonicNowUs() - start >= static_cast<std::uint64_t>(o_.duration_s * 1e6)) break;
      if (!bus_.waitReadable(100000)) continue;  // wakes on signals and timeouts to check the flags
      can::CanFrame frame;
      std::uint64_t kernel_us = 0;
      while (bus_.receive(frame, kernel_us)) {
        rx_[rx_count_++] = frame;
        takeIn(frame, kernel_us);
        // Frames up to and including a Sync make one step; a full buffer is handed over too.
        if (node_.endsSyncBatch(frame) || rx_count_ == kMaxRx) stepAndSend(0, 0);
      }
    }
    sendZeroTwist();
  }

  void sendZeroTwist() {
    can::CanFrame tx[3];
    const std::size_t n = node_.encodeZeroTwist(tx, 3);
    for (std::size_t i = 0; i < n; ++i) bus_.send(tx[i]);  // not a control step: not in the --log
  }

  void report() const {
    std::vector<std::uint64_t> sorted = latencies_us_;
    std::sort(sorted.begin(), sorted.end());
    const ilvs::RejectCounters& r = node_.rejects();
    const port::SocketCanStats& s = bus_.stats();
    const ilvs::ControllerStatus& status = node_.outputs().status;
    std::printf(
        "ilvs-firmware: metrics steps=%u overruns=%u rx_frames=%llu rejected=%u wrong_dlc=%u bad_crc=%u bad_counter=%u "
        "incomplete_set=%u mixed_set=%u stale_set=%u out_of_range=%u unauthenticated=%u error_frames=%llu kernel_drops=%llu "
        "controller_overruns=%llu rx_ignored=%llu tx_frames=%llu tx_dropped=%llu latency_samples=%zu latency_p50_us=%llu "
        "latency_p99_us=%llu latency_max_us=%llu worst_step_us=%llu elapsed_ms=%.1f twisting_ms=%.1f max_step_gap_ms=%.2f "
        "stop_ramp_ms=%.1f final_state=%s final_reason=%s\n",
        node_.steps(), overruns_, static_cast<unsigned long long>(s.rx_frames), r.total(), r.wrong_dlc, r.bad_crc,
        r.bad_counter, r.incomplete_set, r.mixed_set, r.stale_set, r.out_of_range, r.unauthenticated,
        static_cast<unsigned long long>(s.error_frames), static_cast<unsigned long long>(s.rx_kernel_drops),
        static_cast<unsigned long long>(s.rx_controller_overruns),
        static_cast<unsigned long long>(s.rx_ignored), static_cast<unsigned long long>(s.tx_frames),
        static_cast<unsigned long long>(s.tx_dropped), sorted.size(),
        static_cast<unsigned long long>(percentile(sorted, 50)), static_cast<unsigned long long>(percentile(sorted, 99)),
        static_cast<unsigned long long>(sorted.empty() ? 0 : sorted.back()),
        static_cast<unsigned long long>(worst_step_us_), (last_step_us_ - first_step_us_) / 1000.0,
        first_twist_us_ != 0 && last_step_us_ > first_twist_us_ ? (last_step_us_ - first_twist_us_) / 1000.0 : 0.0,
        max_step_gap_us_ / 1000.0, stop_ramp_us_ / 1000.0, ilvs::toString(status.state),
        ilvs::toString(status.reason));
    std::fflush(stdout);
  }

  std::uint64_t clock_start_us_ = 0;  // free-running: where the controller's clock meets the wall clock
  static constexpr std::size_t kMaxRx = 64;
  const Options& o_;
  ilvs::ModelView model_;
  ilvs::CanNode node_;
  port::SocketCanBus bus_;
  port::CandumpWriter log_;
  can::CanFrame rx_[kMaxRx] = {};
  std::size_t rx_count_ = 0;
  std::vector<std::uint64_t> latencies_us_;
  std::int64_t realtime_minus_monotonic_us_ = 0;
  std::uint64_t last_corner_kernel_us_ = 0;
  std::uint64_t last_sync_kernel_us_ = 0;
  std::uint64_t worst_step_us_ = 0;
  std::uint64_t first_step_us_ = 0;
  std::uint64_t last_step_us_ = 0;
  std::uint64_t max_step_gap_us_ = 0;
  std::uint64_t stop_ramp_us_ = 0;
  std::uint32_t overruns_ = 0;
  std::uint64_t boot_seed_ = 0;
  std::uint64_t first_twist_us_ = 0;  // the first step that sent a twist (authenticated: once the host's nonce is known)
};

}  // namespace

int main(int argc, char** argv) {
  Options options;
  const int parsed = parseOptions(argc, argv, options);
  if (parsed >= 0) return parsed;
  const ilvs::ModelView model = ilvs::defaultModel();
  if (!options.replay_path.empty()) return replay(options, model);

  struct sigaction action {};
  action.sa_handler = onSignal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = 0;  // no SA_RESTART: a signal wakes the sleeping loop
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);

  ilvs::LinkKey key;
  const ilvs::LinkKey* key_given = nullptr;
  if (!loadKey(options, key, key_given)) return 1;
  std::string reason;
  if (!port::SocketCanBus::kernelHasSocketCan(reason)) {
    std::fprintf(stderr, "ilvs-firmware: %s\n", reason.c_str());
    return 1;
  }
  FirmwareProcess process(options, model);
  return process.run(key_given);
}
