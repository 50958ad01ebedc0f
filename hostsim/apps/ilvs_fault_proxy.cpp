// ilvs-fault-proxy: a faulty CAN bus between two SocketCAN interfaces. The host (ilvs-sim) is on
// one, the firmware (ilvs-firmware) on the other; every ilvs frame is forwarded through a
// BusFaultInjector (hostsim/link/bus_faults.hpp, the same one the in-process fault tests use),
// one per direction. Faults apply inside a time window, so a run shows the firmware before,
// during and after them. At exit (SIGINT/SIGTERM or --duration) it prints one line
// "fault-proxy stats key=value ..." with what each direction did.
#include <poll.h>
#include <signal.h>

#include <chrono>
#include <cstdio>
#include <string>

#include <CLI/CLI.hpp>

#include "bus_faults.hpp"
#include "ilvs/protocol/can_protocol.hpp"
#include "port/socketcan/socketcan_bus.hpp"

namespace {

volatile sig_atomic_t g_stop = 0;
void onSignal(int) { g_stop = 1; }

std::uint64_t nowUs() {
  using namespace std::chrono;
  return static_cast<std::uint64_t>(duration_cast<microseconds>(steady_clock::now().time_since_epoch()).count());
}

void printStats(const char* direction, const ilvs::sim::BusFaultStats& s) {
  std::printf(" %s_in=%llu %s_out=%llu %s_dropped=%llu %s_delayed=%llu %s_reordered=%llu %s_corrupted=%llu"
              " %s_wrong_dlc=%llu %s_replayed=%llu %s_foreign_bad_crc=%llu %s_foreign_valid_crc=%llu %s_flood=%llu",
              direction, (unsigned long long)s.frames_in, direction, (unsigned long long)s.frames_out, direction,
              (unsigned long long)s.dropped, direction, (unsigned long long)s.delayed, direction,
              (unsigned long long)s.reordered, direction, (unsigned long long)s.corrupted, direction,
              (unsigned long long)s.wrong_dlc, direction, (unsigned long long)s.replayed, direction,
              (unsigned long long)s.foreign_bad_crc, direction, (unsigned long long)s.foreign_valid_crc, direction,
              (unsigned long long)s.flood);
}

}  // namespace

int main(int argc, char** argv) {
  using namespace ilvs;
  CLI::App app{"ilvs-fault-proxy: forwards ilvs frames between two CAN interfaces through a fault injector"};
  std::string host_side = "vcan0", firmware_side = "vcan1", direction = "to-firmware";
  std::uint32_t seed = 1;
  double start_s = 0, stop_s = 1e9, duration_s = 0;
  std::uint64_t tick_us = 2000;
  double time_scale = 1;
  sim::BusFaultConfig faults;
  app.add_option("--host-side", host_side, "interface of the host (ilvs-sim)")->capture_default_str();
  app.add_option("--firmware-side", firmware_side, "interface of the firmware (ilvs-firmware)")->capture_default_str();
  app.add_option("--direction", direction, "which direction the faults apply to")
      ->check(CLI::IsMember({"to-firmware", "to-host", "both"}))
      ->capture_default_str();
  app.add_option("--seed", seed, "random seed")->capture_default_str();
  app.add_option("--start", start_s, "faults on from this many seconds after start")->capture_default_str();
  app.add_option("--stop", stop_s, "faults off from this many seconds after start")->capture_default_str();
  app.add_option("--duration", duration_s, "exit after this many seconds (0: at SIGINT/SIGTERM)")->capture_default_str();
  app.add_option("--tick-us", tick_us, "period of the foreign node's and the flood's frames [us]")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--time-scale", time_scale,
                 "slow motion x K, as the firmware's and the simulation's --time-scale: --start, --stop, "
                 "--duration, --tick-us, --delay-us and --reorder-max-us are simulated time, K times longer "
                 "on the wall clock")
      ->check(CLI::Range(1.0, 100.0))
      ->capture_default_str();
  app.add_option("--drop", faults.drop_probability, "drop probability per frame")->check(CLI::Range(0.0, 1.0));
  app.add_option("--delay-us", faults.delay_us, "hold every frame this long");
  app.add_option("--reorder", faults.reorder_probability, "probability a frame is held back")->check(CLI::Range(0.0, 1.0));
  app.add_option("--reorder-max-us", faults.reorder_max_us, "how long at most it is held back");
  app.add_option("--corrupt", faults.corrupt_probability, "probability a frame gets a wrong byte")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--wrong-dlc", faults.wrong_dlc_probability, "probability a frame gets another length (0..8)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--replay", faults.replay_probability, "probability an earlier frame is sent again")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--replay-depth", faults.replay_max_depth, "how many frames of its ID back a replay may reach");
  app.add_option("--foreign-bad-crc", faults.foreign_bad_crc_per_tick, "foreign frames on our IDs per tick, CRC wrong");
  app.add_option("--foreign-valid-crc", faults.foreign_valid_crc_per_tick,
                 "foreign frames on our IDs per tick, CRC right, counter stale or jumped");
  app.add_option("--flood", faults.flood_frames_per_tick, "flood frames per tick (our IDs and others)");
  CLI11_PARSE(app, argc, argv);
  // The proxy runs on the wall clock: simulated times become K times longer, so the foreign node's
  // frames per simulated second, and every window, are what they are at K = 1.
  start_s *= time_scale;
  stop_s *= time_scale;
  duration_s *= time_scale;
  const auto slowed = [time_scale](std::uint64_t us) {
    return static_cast<std::uint64_t>(static_cast<double>(us) * time_scale + 0.5);
  };
  tick_us = slowed(tick_us);
  faults.delay_us = slowed(faults.delay_us);
  faults.reorder_max_us = slowed(faults.reorder_max_us);

  // The foreign node and the flood aim at the receiver of the faulty direction.
  const bool to_firmware = direction != "to-host", to_host = direction != "to-firmware";
  sim::BusFaultConfig to_firmware_faults = faults, to_host_faults = faults;
  // The foreign node aims at the data IDs (an unauthenticated receiver ignores the authentication ones).
  for (std::uint32_t id : can::kFirmwareRxIds) {
    if (!can::isAuthenticationFrame(id)) to_firmware_faults.foreign_ids.push_back(id);
  }
  for (std::uint32_t id : can::kHostRxIds) {
    if (!can::isAuthenticationFrame(id)) to_host_faults.foreign_ids.push_back(id);
  }
  sim::BusFaultInjector toward_firmware(seed, {}), toward_host(seed + 1, {});

  port::SocketCanBus host_bus, firmware_bus;
  std::string error;
  // Each side hears what its peer sends: the host side the host's frames, the other the firmware's.
  if (!host_bus.open(host_side, can::kFirmwareRxIds, std::size(can::kFirmwareRxIds), error) ||
      !firmware_bus.open(firmware_side, can::kHostRxIds, std::size(can::kHostRxIds), error)) {
    std::fprintf(stderr, "ilvs-fault-proxy: %s\n", error.c_str());
    return 2;
  }
  host_bus.requestReceiveQueueBytes(port::kHostReceiveQueueBytes);  // a stalled proxy must not add losses of its own
  firmware_bus.requestReceiveQueueBytes(port::kHostReceiveQueueBytes);
  signal(SIGINT, onSignal);
  signal(SIGTERM, onSignal);
  std::printf("ilvs-fault-proxy: %s <-> %s, faults %s from %.3f s to %.3f s (wall clock), foreign tick %llu us\n",
              host_side.c_str(), firmware_side.c_str(), direction.c_str(), start_s, stop_s,
              static_cast<unsigned long long>(tick_us));
  std::fflush(stdout);

  const std::uint64_t t0 = nowUs();
  std::uint64_t next_tick = t0;
  bool faulty = false;
  std::uint64_t send_failures = 0;
  while (!g_stop) {
    // Sleep until a frame arrives on either side, the next tick, or (frames held) 0.2 ms: a
    // polling loop would take the CPU from the processes under test.
    const std::uint64_t before = nowUs();
    std::uint64_t wait_us = next_tick > before ? next_tick - before : 0;
    if (toward_firmware.held() + toward_host.held() > 0 && wait_us > 200) wait_us = 200;
    pollfd sockets[2] = {{host_bus.fileDescriptor(), POLLIN, 0}, {firmware_bus.fileDescriptor(), POLLIN, 0}};
    const timespec timeout{static_cast<time_t>(wait_us / 1000000), static_cast<long>((wait_us % 1000000) * 1000)};
    ::ppoll(sockets, 2, &timeout, nullptr);
    const std::uint64_t now = nowUs();
    const double t_s = double(now - t0) * 1e-6;
    if (duration_s > 0 && t_s >= duration_s) break;
    const bool want_faults = t_s >= start_s && t_s < stop_s;
    if (want_faults != faulty) {  // frames already held keep their release time
      faulty = want_faults;
      toward_firmware.configure(faulty && to_firmware ? to_firmware_faults : sim::BusFaultConfig{});
      toward_host.configure(faulty && to_host ? to_host_faults : sim::BusFaultConfig{});
    }
    can::CanFrame frame;
    while (host_bus.receive(frame)) toward_firmware.push(frame, now);
    while (firmware_bus.receive(frame)) toward_host.push(frame, now);
    while (now >= next_tick) {
      toward_firmware.tick(next_tick);
      toward_host.tick(next_tick);
      next_tick += tick_us;
    }
    while (toward_firmware.pop(frame, now)) send_failures += firmware_bus.send(frame) ? 0 : 1;
    while (toward_host.pop(frame, now)) send_failures += host_bus.send(frame) ? 0 : 1;
  }
  std::printf("fault-proxy stats send_failures=%llu", (unsigned long long)send_failures);
  printStats("to_firmware", toward_firmware.stats());
  printStats("to_host", toward_host.stats());
  std::printf("\n");
  return 0;
}
