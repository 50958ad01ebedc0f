// candump log format, the firmware's log and its offline replay (firmware/port/linux/).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "ilvs/can_node.hpp"
#include "model/default_model.hpp"
#include "port/linux/candump_log.hpp"
#include "port/linux/candump_replay.hpp"
#include "port/linux/fixed_rate_loop.hpp"

namespace ilvs::port {
namespace {

TEST(Candump, FormatsAndParsesCanUtilsLines) {
  const can::CanFrame frame{0x101, 8, {0x11, 0x22, 0x33, 0x44, 0xAA, 0xBB, 0xCC, 0xDD}};
  char line[kCandumpLineMax + 1];
  const std::size_t n = formatCandumpLine(1436509052249713ull, "vcan0", frame, line);
  EXPECT_EQ(std::string(line, n), "(1436509052.249713) vcan0 101#11223344AABBCCDD\n");
  CandumpEntry entry;
  std::string reason;
  ASSERT_EQ(parseCandumpLine(std::string(line, n - 1), entry, reason), CandumpParse::kFrame) << reason;
  EXPECT_EQ(entry.time_us, 1436509052249713ull);
  EXPECT_EQ(entry.interface, "vcan0");
  EXPECT_EQ(entry.frame.id, 0x101u);
  EXPECT_EQ(entry.frame.dlc, 8);
  EXPECT_EQ(entry.frame.data[7], 0xDD);
  // Short frames, lower-case hex, and the direction flag of newer can-utils.
  ASSERT_EQ(parseCandumpLine("(0.000001) can0 7ff#0a R", entry, reason), CandumpParse::kFrame) << reason;
  EXPECT_EQ(entry.frame.id, 0x7FFu);
  EXPECT_EQ(entry.frame.dlc, 1);
  EXPECT_EQ(entry.frame.data[0], 0x0A);
  ASSERT_EQ(parseCandumpLine("(5.000000) can0 123#", entry, reason), CandumpParse::kFrame) << reason;
  EXPECT_EQ(entry.frame.dlc, 0);
}

TEST(Candump, OtherFramesAreNotIlvsAndBrokenLinesAreMalformedWithAReason) {
  CandumpEntry entry;
  std::string reason;
  EXPECT_EQ(parseCandumpLine("(1.000000) can0 12345678#00", entry, reason), CandumpParse::kNotIlvs);  // extended ID
  EXPECT_EQ(parseCandumpLine("(1.000000) can0 123#R", entry, reason), CandumpParse::kNotIlvs);        // remote
  EXPECT_EQ(parseCandumpLine("(1.000000) can0 123##1001122", entry, reason), CandumpParse::kNotIlvs); // CAN FD
  for (const char* bad : {"1.000000 can0 123#00", "(1.0) can0 123#00", "(x.000000) can0 123#00", "(1.000000) can0",
                          "(1.000000) can0 123", "(1.000000) can0 12G#00", "(1.000000) can0 123#0", "(1.000000) can0 123#0G",
                          "(1.000000) can0 123#001122334455667788", "(1.000000) can0 800#00", ""}) {
    reason.clear();
    EXPECT_EQ(parseCandumpLine(bad, entry, reason), CandumpParse::kMalformed) << bad;
    EXPECT_FALSE(reason.empty()) << bad;
  }
}

// A free-running firmware session, logged as ilvs-firmware --log does: frames in, then the step's frames.
std::string recordSession(bool bus_synchronous, const std::string& path) {
  CanNodeConfig config;
  config.bus_synchronous = bus_synchronous;
  config.controller.mode = CompensationMode::kGmr;
  CanNode node;
  EXPECT_EQ(node.init(defaultModel(), config), ModelCheck::kOk);
  CandumpWriter log;
  std::string error;
  EXPECT_TRUE(log.open(path, "vcan0", error)) << error;
  can::E2eSender host;
  const GeometryTables& g = *defaultModel().geometry;
  std::uint64_t now = 1000000;
  std::vector<can::CanFrame> rx;
  rx.push_back(can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host));
  for (int step = 0; step < 600; ++step, now += 2000) {
    if (step % 16 == 3) {
      FeatureSet set{};
      set.sequence = static_cast<std::uint8_t>(step / 16);
      for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = g.desired_px[i] + 20.0f * std::sin(0.01f * step + i);
      for (const can::CanFrame& f : can::encodeFeatureSet(set, host)) rx.push_back(f);
    }
    if (step == 200) {
      can::CanFrame corrupt = rx.empty() ? can::encodeSync(0, host) : rx.back();
      corrupt.data[4] ^= 0x08;
      rx.push_back(corrupt);  // rejected the same way in the replay
    }
    rx.push_back(can::CanFrame{0x3A5, 8, {1, 2, 3, 4, 5, 6, 7, 8}});  // foreign traffic
    if (bus_synchronous) rx.push_back(can::encodeSync(static_cast<std::uint32_t>(now), host));
    for (const can::CanFrame& f : rx) log.write(now - 100, f);
    can::CanFrame tx[kMaxTxFramesPerStep];
    const std::size_t n = node.step(now, rx.data(), rx.size(), 0, tx, kMaxTxFramesPerStep);
    rx.clear();
    for (std::size_t i = 0; i < n; ++i) log.write(now, tx[i]);
  }
  EXPECT_EQ(node.outputs().status.state, ControllerState::kServoing);
  log.close();
  return path;
}

TEST(Replay, AFirmwareLogReplaysIntoTheSameFramesFreeRunningAndBusSynchronous) {
  for (bool bus_synchronous : {false, true}) {
    const std::string path = recordSession(bus_synchronous, ::testing::TempDir() + "/fw.log");
    CanNodeConfig config;
    config.bus_synchronous = bus_synchronous;
    config.controller.mode = CompensationMode::kGmr;
    const ReplayReport r = replayIntoCore(readCandumpLog(path), defaultModel(), config);
    EXPECT_EQ(r.steps, 600u);
    EXPECT_EQ(r.mismatches, 0u) << r.first_mismatch;
    EXPECT_GT(r.frames_out, 1200u);
    EXPECT_EQ(r.foreign_frames, bus_synchronous ? 600u : 600u);
    // Another configuration does not give the same commands: the check can fail.
    config.controller.mode = CompensationMode::kNone;
    const ReplayReport other = replayIntoCore(readCandumpLog(path), defaultModel(), config);
    EXPECT_GT(other.mismatches, 0u);
  }
}

TEST(Replay, AChangedCommandInTheLogIsFoundAndNamed) {
  const std::string path = recordSession(false, ::testing::TempDir() + "/fw_edit.log");
  std::vector<CandumpEntry> log = readCandumpLog(path);
  std::size_t twists = 0;
  for (CandumpEntry& e : log) {
    if (e.frame.id == can::kIdTwistLinear && ++twists == 300) e.frame.data[3] ^= 0x01;
  }
  CanNodeConfig config;
  config.controller.mode = CompensationMode::kGmr;
  const ReplayReport r = replayIntoCore(log, defaultModel(), config);
  EXPECT_EQ(r.mismatches, 1u);
  EXPECT_NE(r.first_mismatch.find("step 300"), std::string::npos) << r.first_mismatch;
}

TEST(Replay, AMalformedLogIsRejectedNamingTheLine) {
  const std::string path = ::testing::TempDir() + "/broken.log";
  std::ofstream(path) << "(1.000000) vcan0 0C0#0011223344556677\n(1.000100) vcan0 0C1#00112233445566ZZ\n";
  try {
    readCandumpLog(path);
    FAIL() << "accepted a malformed log";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("broken.log:2"), std::string::npos) << e.what();
  }
}

TEST(FixedRateLoop, KeepsAbsoluteDeadlinesAndCountsMissedPeriods) {
  FixedRateLoop loop(1000000);  // 1 ms
  bool on_time = true;
  std::uint64_t previous = loop.waitNext(on_time);
  // Deadlines stay on the period grid; a period skipped because this process ran late (a loaded
  // machine) is counted as an overrun, never silently lost. Holds whatever the load.
  for (int i = 0; i < 5; ++i) {
    const std::uint32_t overruns_before = loop.overruns();
    const std::uint64_t deadline = loop.waitNext(on_time);
    ASSERT_GE(deadline - previous, 1000u);
    EXPECT_EQ((deadline - previous) % 1000u, 0u) << "deadlines are whole periods apart";
    EXPECT_EQ((deadline - previous) / 1000u - 1u, loop.overruns() - overruns_before) << "skipped periods are counted";
    previous = deadline;
  }
  const std::uint32_t before = loop.overruns();
  timespec pause{0, 20 * 1000000};  // 20 ms of "work": about 19 periods missed
  nanosleep(&pause, nullptr);
  const std::uint64_t late = loop.waitNext(on_time);
  EXPECT_GE(loop.overruns() - before, 15u);
  EXPECT_EQ((late - previous) % 1000u, 0u) << "still on the period grid";
}

}  // namespace
}  // namespace ilvs::port
