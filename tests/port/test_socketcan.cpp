// The SocketCAN bus on a real kernel interface (vcan0 by default, ILVS_TEST_CAN_INTERFACE to
// change it). Where the kernel has no SocketCAN or no such interface, every test reports a skip
// with the reason; the hardware-in-the-loop VM (tests/hil/) runs them for real and fails on a skip.
#include <gtest/gtest.h>

#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "ilvs/protocol/can_protocol.hpp"
#include "port/linux/linux_clock.hpp"
#include "port/socketcan/socketcan_bus.hpp"

namespace ilvs::port {
namespace {

std::string testInterface() {
  const char* name = std::getenv("ILVS_TEST_CAN_INTERFACE");
  return name != nullptr && *name != '\0' ? name : "vcan0";
}

#define REQUIRE_SOCKETCAN()                                                                       \
  do {                                                                                            \
    std::string reason;                                                                           \
    if (!SocketCanBus::kernelHasSocketCan(reason)) GTEST_SKIP() << "SocketCAN test skipped: " << reason; \
    SocketCanBus probe;                                                                           \
    if (!probe.open(testInterface(), nullptr, 0, reason))                                         \
      GTEST_SKIP() << "SocketCAN test skipped: " << reason << " (ip link add dev vcan0 type vcan)"; \
  } while (0)

void openOrFail(SocketCanBus& bus, const std::uint32_t* ids, std::size_t count) {
  std::string error;
  ASSERT_TRUE(bus.open(testInterface(), ids, count, error)) << error;
}

TEST(SocketCan, FiltersKeepOnlyOurIdsAndFramesCarryKernelTimestamps) {
  REQUIRE_SOCKETCAN();
  SocketCanBus sender, receiver;
  openOrFail(sender, nullptr, 0);
  const std::uint32_t ours[] = {can::kIdTwistLinear, can::kIdTwistAngular};
  openOrFail(receiver, ours, 2);
  can::E2eSender e2e;
  const float twist[kTwistDim] = {0.1f, -0.2f, 0.3f, 0.01f, -0.02f, 0.03f};
  const auto frames = can::encodeTwist(twist, 5, e2e);
  const std::uint64_t before = realtimeNowUs();
  ASSERT_TRUE(sender.send(can::CanFrame{0x3A5, 8, {1, 2, 3, 4, 5, 6, 7, 8}}));  // foreign: filtered out
  ASSERT_TRUE(sender.send(frames[0]));
  ASSERT_TRUE(sender.send(can::CanFrame{0x0C2, 2, {9, 9}}));                  // a neighbour ID: filtered out
  ASSERT_TRUE(sender.send(frames[1]));
  ASSERT_TRUE(receiver.waitReadable(1000000));
  can::CanFrame got{};
  std::uint64_t stamp = 0;
  ASSERT_TRUE(receiver.receive(got, stamp));
  EXPECT_EQ(got.id, can::kIdTwistLinear);
  EXPECT_EQ(got.dlc, 8);
  for (int i = 0; i < 8; ++i) EXPECT_EQ(got.data[i], frames[0].data[i]);
  EXPECT_GE(stamp + 1000, before) << "kernel timestamp on CLOCK_REALTIME";
  EXPECT_LE(stamp, realtimeNowUs() + 1000);
  receiver.waitReadable(1000000);
  ASSERT_TRUE(receiver.receive(got));
  EXPECT_EQ(got.id, can::kIdTwistAngular);
  EXPECT_FALSE(receiver.receive(got)) << "the foreign frames never reached the socket";
  EXPECT_EQ(receiver.stats().rx_frames, 2u);
  EXPECT_EQ(sender.stats().tx_frames, 4u);
}

TEST(SocketCan, ReceiveIsNonBlockingAndWaitTimesOut) {
  REQUIRE_SOCKETCAN();
  SocketCanBus bus;
  const std::uint32_t ids[] = {0x7F0};
  openOrFail(bus, ids, 1);
  can::CanFrame frame{};
  const auto start = std::chrono::steady_clock::now();
  EXPECT_FALSE(bus.receive(frame));
  EXPECT_FALSE(bus.waitReadable(50000));
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_GE(waited, 0.045);
  EXPECT_LT(waited, 5.0);
}

TEST(SocketCan, AFullReceiveQueueIsCountedNotFatal) {
  REQUIRE_SOCKETCAN();
  SocketCanBus sender, receiver;
  openOrFail(sender, nullptr, 0);
  const std::uint32_t ids[] = {0x123};
  openOrFail(receiver, ids, 1);
  // The receiver does not read while 5000 frames arrive: its queue overflows.
  int sent = 0;
  for (int i = 0; i < 5000; ++i) {
    sent += sender.send(can::CanFrame{0x123, 8, {static_cast<std::uint8_t>(i), 0, 0, 0, 0, 0, 0, 0}}) ? 1 : 0;
  }
  can::CanFrame frame{};
  std::uint64_t received = 0;
  while (receiver.receive(frame)) ++received;
  EXPECT_GT(received, 0u);
  // The kernel stamps its drop count on each frame it queues: one more frame after the burst
  // carries the whole count.
  ASSERT_TRUE(sender.send(can::CanFrame{0x123, 8, {0xFF, 0, 0, 0, 0, 0, 0, 0}}));
  ASSERT_TRUE(receiver.waitReadable(1000000));
  ASSERT_TRUE(receiver.receive(frame));
  EXPECT_EQ(frame.data[0], 0xFF);
  EXPECT_EQ(received + receiver.stats().rx_kernel_drops, static_cast<std::uint64_t>(sent))
      << "every frame is either received or counted as dropped by the kernel";
  EXPECT_GT(receiver.stats().rx_kernel_drops, 0u);
  EXPECT_EQ(static_cast<std::uint64_t>(sent) + sender.stats().tx_dropped, 5000u);
}

// A larger receive queue holds more frames for a reader that stalls (the simulation's side).
TEST(SocketCan, ALargerReceiveQueueHoldsMoreFrames) {
  REQUIRE_SOCKETCAN();
  auto held = [](int queue_bytes) {
    SocketCanBus sender, receiver;
    openOrFail(sender, nullptr, 0);
    const std::uint32_t ids[] = {0x124};
    openOrFail(receiver, ids, 1);
    if (queue_bytes > 0) {
      EXPECT_GE(receiver.requestReceiveQueueBytes(queue_bytes), queue_bytes);
    }
    for (int i = 0; i < 5000; ++i) sender.send(can::CanFrame{0x124, 8, {}});
    can::CanFrame frame{};
    std::uint64_t received = 0;
    while (receiver.receive(frame)) ++received;
    return received;
  };
  const std::uint64_t by_default = held(0);
  const std::uint64_t enlarged = held(4 << 20);
  std::printf("receive queue: %llu frames by default, %llu with 4 MiB\n", static_cast<unsigned long long>(by_default),
              static_cast<unsigned long long>(enlarged));
  EXPECT_GT(enlarged, 4 * by_default);
}

// A send that the kernel refuses (here: the interface is down) is counted and returns at once.
TEST(SocketCan, ARefusedSendIsCountedAndDoesNotBlock) {
  REQUIRE_SOCKETCAN();
  if (geteuid() != 0 || std::system("/usr/sbin/ip link add dev ilvstest0 type vcan 2>/dev/null") != 0) {
    GTEST_SKIP() << "SocketCAN test skipped: cannot create a vcan interface (needs root and iproute2)";
  }
  std::system("/usr/sbin/ip link set up ilvstest0");
  SocketCanBus bus;
  std::string error;
  ASSERT_TRUE(bus.open("ilvstest0", nullptr, 0, error)) << error;
  const can::CanFrame frame{0x123, 8, {1, 2, 3, 4, 5, 6, 7, 8}};
  EXPECT_TRUE(bus.send(frame));
  std::system("/usr/sbin/ip link set down ilvstest0");
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < 100; ++i) EXPECT_FALSE(bus.send(frame));
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(bus.stats().tx_dropped, 100u);
  EXPECT_EQ(bus.stats().tx_frames, 1u);
  EXPECT_NE(bus.stats().last_tx_errno, 0);
  EXPECT_LT(took, 1.0) << "100 refused sends return at once";
  bus.close();
  std::system("/usr/sbin/ip link del dev ilvstest0");
}

// A controller's receive FIFO overrun reaches the socket as an error frame (CAN_ERR_CRTL with
// CAN_ERR_CRTL_RX_OVERFLOW in data[1]): a loss, counted in receiveQueueDrops(); other error frames
// are counted as errors only; none is returned as data. A raw socket writes the error frames here
// as a controller's driver delivers them (vcan carries them to the sockets that ask for errors).
TEST(SocketCan, AControllerReceiveOverrunCountsAsALoss) {
  REQUIRE_SOCKETCAN();
  SocketCanBus receiver;
  const std::uint32_t ids[] = {0x123};
  openOrFail(receiver, ids, 1);
  const int writer = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  ASSERT_GE(writer, 0);
  sockaddr_can address{};
  address.can_family = AF_CAN;
  address.can_ifindex = static_cast<int>(if_nametoindex(testInterface().c_str()));
  ASSERT_EQ(::bind(writer, reinterpret_cast<sockaddr*>(&address), sizeof address), 0);
  auto errorFrame = [](canid_t error_class, std::uint8_t detail) {
    can_frame frame{};
    frame.can_id = CAN_ERR_FLAG | error_class;
    frame.can_dlc = CAN_ERR_DLC;
    frame.data[1] = detail;
    return frame;
  };
  can_frame data{};
  data.can_id = 0x123;
  data.can_dlc = 8;
  for (int i = 0; i < 8; ++i) data.data[i] = static_cast<std::uint8_t>(i + 1);
  const can_frame sent[] = {
      errorFrame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_OVERFLOW),
      errorFrame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_PASSIVE),  // a controller problem, no frame lost
      errorFrame(CAN_ERR_BUSERROR, 0),
      errorFrame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_OVERFLOW),
      data,
  };
  for (const can_frame& frame : sent) ASSERT_EQ(::write(writer, &frame, sizeof frame), static_cast<ssize_t>(sizeof frame));
  ::close(writer);
  can::CanFrame got{};
  ASSERT_TRUE(receiver.waitReadable(1000000));
  ASSERT_TRUE(receiver.receive(got)) << "the data frame after the error frames";
  EXPECT_EQ(got.id, 0x123u);
  EXPECT_EQ(got.data[7], 8);
  EXPECT_FALSE(receiver.receive(got));
  EXPECT_EQ(receiver.stats().rx_frames, 1u);
  EXPECT_EQ(receiver.stats().error_frames, 4u);
  EXPECT_EQ(receiver.stats().rx_controller_overruns, 2u);
  EXPECT_EQ(receiver.stats().rx_kernel_drops, 0u);
  EXPECT_EQ(receiver.receiveQueueDrops(), 2u);
}

TEST(SocketCan, OpeningAMissingInterfaceSaysWhich) {
  REQUIRE_SOCKETCAN();
  SocketCanBus bus;
  std::string error;
  EXPECT_FALSE(bus.open("nosuchcan9", nullptr, 0, error));
  EXPECT_NE(error.find("nosuchcan9"), std::string::npos) << error;
  EXPECT_FALSE(bus.isOpen());
  can::CanFrame frame{};
  EXPECT_FALSE(bus.send(frame));
  EXPECT_FALSE(bus.receive(frame));
}

TEST(SocketCanAbsent, TheKernelCheckGivesAReason) {
  std::string reason;
  const bool present = SocketCanBus::kernelHasSocketCan(reason);
  if (!present) {
    EXPECT_NE(reason.find("no SocketCAN"), std::string::npos) << reason;
    SocketCanBus bus;
    std::string error;
    EXPECT_FALSE(bus.open("vcan0", nullptr, 0, error));
    EXPECT_NE(error.find("no SocketCAN"), std::string::npos) << error;
  } else {
    EXPECT_TRUE(reason.empty());
  }
}

}  // namespace
}  // namespace ilvs::port
