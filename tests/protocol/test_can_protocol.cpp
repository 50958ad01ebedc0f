// Tests of the ilvs CAN protocol (firmware/include/ilvs/protocol/can_protocol.hpp):
// CRC-8 vectors, quantization, round trips of every message, and every receiver rejection path.
#include "ilvs/protocol/can_protocol.hpp"
#include "ilvs/protocol/authentication.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

namespace {

using namespace ilvs;
using namespace ilvs::can;

// ---------------------------------------------------------------------------------------------
// Helpers

// Independent bitwise CRC-8 SAE J1850 (no table), to check the table-driven one.
std::uint8_t bitwiseCrc8(const std::uint8_t* bytes, std::size_t size) {
  std::uint8_t crc = 0xFF;
  for (std::size_t i = 0; i < size; ++i) {
    crc ^= bytes[i];
    for (int bit = 0; bit < 8; ++bit) crc = (crc & 0x80) ? static_cast<std::uint8_t>((crc << 1) ^ 0x1D) : static_cast<std::uint8_t>(crc << 1);
  }
  return static_cast<std::uint8_t>(crc ^ 0xFF);
}

// A frame with the given bytes 1..7 (byte 1's low nibble is replaced), protected with `counter`.
CanFrame rawFrame(std::uint32_t id, std::array<std::uint8_t, 8> data, std::uint8_t counter) {
  CanFrame frame{};
  frame.id = id;
  frame.dlc = kDlc;
  std::memcpy(frame.data, data.data(), 8);
  protect(frame, counter);
  return frame;
}

// Re-protects `frame` with the next counter of `tx` (for frames built with a scratch sender).
CanFrame resend(CanFrame frame, E2eSender& tx) {
  protect(frame, tx.next(frame.id));
  return frame;
}

// One corner frame with chosen content, protected with the next counter of `tx`.
CanFrame cornerFrame(int corner, std::uint8_t sequence, std::uint16_t camera_time_ms, float u_px, float v_px,
                     E2eSender& tx) {
  FeatureSet set{};
  set.sequence = sequence;
  set.camera_time_ms = camera_time_ms;
  set.corners_px[2 * corner] = u_px;
  set.corners_px[2 * corner + 1] = v_px;
  E2eSender scratch;
  return resend(encodeFeatureSet(set, scratch)[static_cast<std::size_t>(corner)], tx);
}

FeatureSet makeSet(std::uint8_t sequence, std::uint16_t camera_time_ms) {
  FeatureSet set{};
  set.sequence = sequence;
  set.camera_time_ms = camera_time_ms;
  for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = 100.0f + 37.3f * i + sequence;
  return set;
}

using Field = std::uint32_t RejectCounters::*;
struct NamedField {
  Field field;
  const char* name;
};
constexpr NamedField kAllFields[] = {
    {&RejectCounters::wrong_dlc, "wrong_dlc"},       {&RejectCounters::bad_crc, "bad_crc"},
    {&RejectCounters::bad_counter, "bad_counter"},   {&RejectCounters::incomplete_set, "incomplete_set"},
    {&RejectCounters::mixed_set, "mixed_set"},       {&RejectCounters::stale_set, "stale_set"},
    {&RejectCounters::out_of_range, "out_of_range"},
};

// Exactly `field` went up by one (nullptr: nothing changed).
::testing::AssertionResult oneMore(const RejectCounters& before, const RejectCounters& after, Field field) {
  for (const NamedField& f : kAllFields) {
    const std::uint32_t expected = before.*(f.field) + (f.field == field ? 1u : 0u);
    if (after.*(f.field) != expected) {
      return ::testing::AssertionFailure() << f.name << " is " << after.*(f.field) << ", expected " << expected;
    }
  }
  return ::testing::AssertionSuccess();
}

bool noEvent(const RxEvent& event) { return !event.has_features && !event.has_command; }
bool noEvent(const HostRxEvent& event) { return !event.has_twist && !event.has_status && !event.has_controller_rejects; }

// Feeds a frame to a receiver and checks it was rejected with `check`, `field` went up by exactly
// one (nullptr: nothing counted) and nothing came out.
::testing::AssertionResult rejectedBy(ControllerRx& rx, const CanFrame& frame, FrameCheck check, Field field) {
  const RejectCounters before = rx.rejects();
  RxEvent event;
  event.has_command = true;  // accept() must overwrite it
  const FrameCheck got = rx.accept(frame, event);
  if (got != check) return ::testing::AssertionFailure() << "FrameCheck " << static_cast<int>(got) << ", expected " << static_cast<int>(check);
  if (!noEvent(event)) return ::testing::AssertionFailure() << "an event came out";
  return oneMore(before, rx.rejects(), field);
}

::testing::AssertionResult rejectedBy(HostRx& rx, const CanFrame& frame, FrameCheck check, Field field) {
  const RejectCounters before = rx.rejects();
  HostRxEvent event;
  event.has_status = true;  // accept() must overwrite it
  const FrameCheck got = rx.accept(frame, event);
  if (got != check) return ::testing::AssertionFailure() << "FrameCheck " << static_cast<int>(got) << ", expected " << static_cast<int>(check);
  if (!noEvent(event)) return ::testing::AssertionFailure() << "an event came out";
  return oneMore(before, rx.rejects(), field);
}

// Accepted with nothing counted; returns the event.
RxEvent acceptOk(ControllerRx& rx, const CanFrame& frame) {
  const RejectCounters before = rx.rejects();
  RxEvent event;
  EXPECT_EQ(rx.accept(frame, event), FrameCheck::kOk);
  EXPECT_TRUE(oneMore(before, rx.rejects(), nullptr));
  return event;
}
HostRxEvent acceptOk(HostRx& rx, const CanFrame& frame) {
  const RejectCounters before = rx.rejects();
  HostRxEvent event;
  EXPECT_EQ(rx.accept(frame, event), FrameCheck::kOk);
  EXPECT_TRUE(oneMore(before, rx.rejects(), nullptr));
  return event;
}

// A valid keep-alive HostCommand with a chosen counter.
CanFrame keepAlive(std::uint8_t counter) { return rawFrame(kIdHostCommand, {}, counter); }

// ---------------------------------------------------------------------------------------------
// CRC-8 SAE J1850

TEST(Crc8, CheckValue) {
  const std::uint8_t text[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  EXPECT_EQ(crc8J1850(text, sizeof text), 0x4B);
  EXPECT_EQ(bitwiseCrc8(text, sizeof text), 0x4B);
}

// AUTOSAR "Specification of CRC Routines", CRC8 (SAE J1850) check values table.
TEST(Crc8, AutosarVectors) {
  struct Vector {
    std::vector<std::uint8_t> data;
    std::uint8_t crc;
  };
  const Vector vectors[] = {
      {{0x00, 0x00, 0x00, 0x00}, 0x59},
      {{0xF2, 0x01, 0x83}, 0x37},
      {{0x0F, 0xAA, 0x00, 0x55}, 0x79},
      {{0x00, 0xFF, 0x55, 0x11}, 0xB8},
      {{0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF}, 0xCB},
      {{0x92, 0x6B, 0x55}, 0x8C},
      {{0xFF, 0xFF, 0xFF, 0xFF}, 0x74},
  };
  for (const Vector& v : vectors) {
    EXPECT_EQ(crc8J1850(v.data.data(), v.data.size()), v.crc);
    EXPECT_EQ(bitwiseCrc8(v.data.data(), v.data.size()), v.crc);
  }
}

TEST(Crc8, TableMatchesBitwise) {
  std::uint8_t bytes[64];
  std::uint32_t state = 12345u;
  for (std::size_t size = 0; size <= sizeof bytes; ++size) {
    for (std::size_t i = 0; i < size; ++i) {
      state = state * 1664525u + 1013904223u;
      bytes[i] = static_cast<std::uint8_t>(state >> 24);
    }
    EXPECT_EQ(crc8J1850(bytes, size), bitwiseCrc8(bytes, size)) << "size " << size;
  }
}

// ---------------------------------------------------------------------------------------------
// E2E header

TEST(E2e, CrcCoversDataIdLittleEndianThenBytes1To7) {
  const CanFrame frame = rawFrame(kIdStatus, {0, 0x35, 0x02, 0x41, 0x05, 0x34, 0x12, 0x07}, 5);
  const std::uint8_t stream[] = {0x00, 0x42, 0x35, 0x02, 0x41, 0x05, 0x34, 0x12, 0x07};  // data ID 0x4200
  EXPECT_EQ(dataIdOf(kIdStatus), 0x4200);
  EXPECT_EQ(frame.data[0], bitwiseCrc8(stream, sizeof stream));
  EXPECT_EQ(crcOf(frame), frame.data[0]);
}

TEST(E2e, ProtectWritesCounterNibbleAndKeepsTheFieldBesideIt) {
  CanFrame frame = rawFrame(kIdHostCommand, {0, 0x3F, 0, 0, 0, 0, 0, 0}, 0);
  EXPECT_EQ(frame.data[1], 0x30);
  protect(frame, 9);
  EXPECT_EQ(frame.data[1], 0x39);
  EXPECT_EQ(counterOf(frame), 9);
  EXPECT_EQ(frame.data[0], crcOf(frame));
}

TEST(E2e, SenderCountsPerIdAndWraps14To0) {
  E2eSender tx;
  for (int i = 0; i < 40; ++i) {
    EXPECT_EQ(tx.next(kIdStatus), i % 15);
    if (i % 2 == 0) {
      EXPECT_EQ(tx.next(kIdTwistLinear), (i / 2) % 15);
    }
  }
  EXPECT_EQ(tx.next(kIdRejectCounters), 0);  // untouched IDs still start at 0
}

TEST(E2e, CounterRule) {
  const CounterState fresh{};
  EXPECT_EQ(checkCounter(fresh, 0), CounterVerdict::kAccept);
  EXPECT_EQ(checkCounter(fresh, 9), CounterVerdict::kAccept);
  EXPECT_EQ(checkCounter(fresh, 15), CounterVerdict::kInvalid);
  const CounterState at13{true, 13};
  EXPECT_EQ(checkCounter(at13, 13), CounterVerdict::kRepeated);
  EXPECT_EQ(checkCounter(at13, 14), CounterVerdict::kAccept);  // delta 1
  EXPECT_EQ(checkCounter(at13, 0), CounterVerdict::kAccept);   // delta 2, across the wrap
  EXPECT_EQ(checkCounter(at13, 1), CounterVerdict::kAccept);   // delta 3 = kMaxCounterDelta
  EXPECT_EQ(checkCounter(at13, 2), CounterVerdict::kJumped);   // delta 4
  EXPECT_EQ(checkCounter(at13, 12), CounterVerdict::kJumped);  // delta 14 (one behind)
  EXPECT_EQ(checkCounter(at13, 15), CounterVerdict::kInvalid);
  static_assert(kMaxCounterDelta == 3, "protocol.md states 3");
}

// ---------------------------------------------------------------------------------------------
// Quantization

TEST(Quantize, Px) {
  static_assert(quantizePx(0.0f) == 0, "");
  static_assert(quantizePx(2047.96875f) == 65535, "");
  EXPECT_EQ(quantizePx(0.03125f), 1);
  EXPECT_EQ(quantizePx(0.015f), 0);    // below half a step
  EXPECT_EQ(quantizePx(0.016f), 1);    // above half a step
  EXPECT_EQ(quantizePx(959.5f), 30704);
  EXPECT_EQ(quantizePx(2048.0f), 65535);  // clamped
  EXPECT_EQ(quantizePx(1e9f), 65535);
  EXPECT_EQ(quantizePx(-0.01f), 0);
  EXPECT_EQ(quantizePx(-1e9f), 0);
  EXPECT_EQ(quantizePx(std::numeric_limits<float>::infinity()), 65535);
  EXPECT_EQ(quantizePx(std::numeric_limits<float>::quiet_NaN()), kPxRawMax);
  EXPECT_FLOAT_EQ(pxFromRaw(30704), 959.5f);
  for (float px = 0.0f; px < 2047.9f; px += 13.37f) {
    EXPECT_LE(std::fabs(pxFromRaw(quantizePx(px)) - px), 1.0f / 64.0f + 1e-4f) << px;
  }
}

TEST(Quantize, Twist) {
  static_assert(quantizeTwist(0.0f) == 0, "");
  static_assert(quantizeTwist(3.2767f) == 32767, "");
  static_assert(quantizeTwist(-3.2767f) == -32767, "");
  EXPECT_EQ(quantizeTwist(1e-4f), 1);
  EXPECT_EQ(quantizeTwist(-1e-4f), -1);
  EXPECT_EQ(quantizeTwist(0.49e-4f), 0);
  EXPECT_EQ(quantizeTwist(0.51e-4f), 1);
  EXPECT_EQ(quantizeTwist(-0.49e-4f), 0);
  EXPECT_EQ(quantizeTwist(-0.51e-4f), -1);
  EXPECT_EQ(quantizeTwist(1.23456f), 12346);
  EXPECT_EQ(quantizeTwist(3.3f), 32767);    // clamped
  EXPECT_EQ(quantizeTwist(-3.3f), -32767);  // clamped, never the reserved -32768
  EXPECT_EQ(quantizeTwist(-std::numeric_limits<float>::infinity()), -32767);
  EXPECT_EQ(quantizeTwist(std::numeric_limits<float>::quiet_NaN()), kTwistRawInvalid);
  for (float v = -3.2f; v < 3.2f; v += 0.0123f) {
    EXPECT_LE(std::fabs(twistFromRaw(quantizeTwist(v)) - v), 0.5e-4f + 1e-6f) << v;
  }
}

// ---------------------------------------------------------------------------------------------
// Round trips

TEST(RoundTrip, FeatureSet) {
  E2eSender tx;
  ControllerRx rx;
  FeatureSet set = makeSet(42, 5000);  // camera time travels modulo 4096
  set.corners_px[0] = 0.0f;
  set.corners_px[7] = 1079.96875f;
  const auto frames = encodeFeatureSet(set, tx);
  for (int i = 0; i < kCorners; ++i) {
    EXPECT_EQ(frames[static_cast<std::size_t>(i)].id, featureCornerId(i));
    EXPECT_EQ(frames[static_cast<std::size_t>(i)].dlc, 8);
    const RxEvent event = acceptOk(rx, frames[static_cast<std::size_t>(i)]);
    ASSERT_EQ(event.has_features, i == kCorners - 1);
    EXPECT_FALSE(event.has_command);
    if (!event.has_features) continue;
    EXPECT_EQ(event.features.sequence, 42);
    EXPECT_EQ(event.features.camera_time_ms, 5000 % 4096);
    for (int k = 0; k < kFeatureDim; ++k) {
      EXPECT_EQ(event.features.corners_px[k], pxFromRaw(quantizePx(set.corners_px[k])));
      EXPECT_LE(std::fabs(event.features.corners_px[k] - set.corners_px[k]), 1.0f / 64.0f);
    }
  }
}

TEST(RoundTrip, FeatureCornerLayout) {
  E2eSender tx;
  FeatureSet set{};
  set.sequence = 0xA5;
  set.camera_time_ms = 0xABC;
  set.corners_px[2] = 0x1234 / 32.0f;  // corner 1 u
  set.corners_px[3] = 0x0F0E / 32.0f;  // corner 1 v
  const CanFrame frame = encodeFeatureSet(set, tx)[1];
  EXPECT_EQ(frame.id, 0x102u);
  EXPECT_EQ(frame.data[1], 0xC0);  // camera time bits 0–3 in bits 12–15, counter 0
  EXPECT_EQ(frame.data[2], 0xAB);
  EXPECT_EQ(frame.data[3], 0xA5);
  EXPECT_EQ(frame.data[4], 0x34);
  EXPECT_EQ(frame.data[5], 0x12);
  EXPECT_EQ(frame.data[6], 0x0E);
  EXPECT_EQ(frame.data[7], 0x0F);
}

TEST(RoundTrip, Twist) {
  E2eSender tx;
  HostRx rx;
  const float twist[kTwistDim] = {0.0f, 3.2767f, -3.2767f, 0.12345f, -1.5f, 5.0f};
  const auto frames = encodeTwist(twist, 9, tx);
  EXPECT_EQ(frames[0].id, kIdTwistLinear);
  EXPECT_EQ(frames[1].id, kIdTwistAngular);
  EXPECT_FALSE(acceptOk(rx, frames[0]).has_twist);
  const HostRxEvent event = acceptOk(rx, frames[1]);
  ASSERT_TRUE(event.has_twist);
  EXPECT_EQ(event.twist_pair_sequence, 9);
  for (int k = 0; k < kTwistDim; ++k) {
    EXPECT_EQ(event.twist[k], twistFromRaw(quantizeTwist(twist[k])));
    const float sent = std::min(std::max(twist[k], -3.2767f), 3.2767f);
    EXPECT_LE(std::fabs(event.twist[k] - sent), 0.5e-4f + 1e-6f);
  }
}

TEST(RoundTrip, TwistEigenOverloadMatchesArray) {
  E2eSender tx_array;
  E2eSender tx_eigen;
  const float values[kTwistDim] = {0.1f, -0.2f, 0.3f, -0.4f, 0.5f, -0.6f};
  TwistT<double> twist;
  twist << 0.1, -0.2, 0.3, -0.4, 0.5, -0.6;
  const auto a = encodeTwist(values, 3, tx_array);
  const auto b = encodeTwist(twist, 3, tx_eigen);
  for (int half = 0; half < 2; ++half) {
    EXPECT_EQ(std::memcmp(a[static_cast<std::size_t>(half)].data, b[static_cast<std::size_t>(half)].data, 8), 0);
  }
}

TEST(RoundTrip, Status) {
  E2eSender tx;
  HostRx rx;
  for (int i = 0; i < 32; ++i) {
    ControllerStatus status{};
    status.state = static_cast<ControllerState>(i % 4);
    status.reason = static_cast<StopReason>(i % kStopReasonCount);
    status.mode = static_cast<CompensationMode>(i % kCompensationModeCount);  // incl. 3 Kalman
    status.enabled = (i % 2) != 0;
    status.fault_bits = static_cast<std::uint8_t>(0x55u + 37u * static_cast<unsigned>(i));
    status.rejected_frames = 65530u + static_cast<unsigned>(i);  // wraps on the bus
    status.overruns = 250u + static_cast<unsigned>(i);
    const HostRxEvent event = acceptOk(rx, encodeStatus(status, tx));
    ASSERT_TRUE(event.has_status);
    EXPECT_EQ(event.status.state, status.state);
    EXPECT_EQ(event.status.reason, status.reason);
    EXPECT_EQ(event.status.mode, status.mode);
    EXPECT_EQ(event.status.enabled, status.enabled);
    EXPECT_EQ(event.status.fault_bits, status.fault_bits & kFaultBitsMask);
    EXPECT_EQ(event.status.rejected_frames, status.rejected_frames % 65536u);
    EXPECT_EQ(event.status.overruns, status.overruns % 256u);
  }
}

TEST(RoundTrip, RejectCounters) {
  E2eSender tx;
  HostRx rx;
  RejectCounters counters{};
  counters.wrong_dlc = 1;
  counters.bad_crc = 255;
  counters.bad_counter = 256 + 7;
  counters.incomplete_set = 100;
  counters.mixed_set = 200;  // broken_set = 300 → 44 on the bus
  counters.stale_set = 3;
  counters.out_of_range = 1000;
  const HostRxEvent event = acceptOk(rx, encodeRejectCounters(counters, tx));
  ASSERT_TRUE(event.has_controller_rejects);
  EXPECT_EQ(event.controller_rejects.wrong_dlc, 1);
  EXPECT_EQ(event.controller_rejects.bad_crc, 255);
  EXPECT_EQ(event.controller_rejects.bad_counter, 7);
  EXPECT_EQ(event.controller_rejects.broken_set, 44);
  EXPECT_EQ(event.controller_rejects.stale_set, 3);
  EXPECT_EQ(event.controller_rejects.out_of_range, 1000 % 256);
}

TEST(RoundTrip, HostCommandEveryRequestAndModeWithCountersWrapping) {
  E2eSender tx;
  ControllerRx rx;
  for (int i = 0; i < 40; ++i) {
    const HostCommand command{static_cast<HostRequest>(i % kHostRequestCount),
                              static_cast<CompensationMode>((i / kHostRequestCount) % kCompensationModeCount)};
    const CanFrame frame = encodeHostCommand(command, tx);
    EXPECT_EQ(counterOf(frame), i % 15);
    const RxEvent event = acceptOk(rx, frame);
    ASSERT_TRUE(event.has_command);
    EXPECT_FALSE(event.has_features);
    EXPECT_EQ(event.command.request, command.request);
    EXPECT_EQ(event.command.mode, command.mode);
  }
}

TEST(RoundTrip, FeatureSetsWithCountersWrapping) {
  E2eSender tx;
  ControllerRx rx;
  int emitted = 0;
  for (int s = 0; s < 40; ++s) {
    for (const CanFrame& frame : encodeFeatureSet(makeSet(static_cast<std::uint8_t>(s * 7), 0), tx)) {
      emitted += acceptOk(rx, frame).has_features ? 1 : 0;
    }
  }
  EXPECT_EQ(emitted, 40);
}

// ---------------------------------------------------------------------------------------------
// Controller receiver: frame checks

TEST(ControllerRx, ForeignIdsAreIgnoredAndNotCounted) {
  ControllerRx rx;
  E2eSender tx;
  const std::uint32_t foreign[] = {0x000, 0x07F, 0x081, kIdTwistLinear, kIdTwistAngular, 0x100, 0x105,
                                   kIdStatus, kIdRejectCounters, 0x7FF, 0x80000080u};
  for (std::uint32_t id : foreign) {
    CanFrame frame = keepAlive(0);
    frame.id = id;
    EXPECT_TRUE(rejectedBy(rx, frame, FrameCheck::kNotOurs, nullptr)) << std::hex << id;
    frame.dlc = 3;  // not even a DLC check for foreign traffic
    EXPECT_TRUE(rejectedBy(rx, frame, FrameCheck::kNotOurs, nullptr)) << std::hex << id;
  }
}

TEST(ControllerRx, WrongDlc) {
  ControllerRx rx;
  for (std::uint8_t dlc : {0, 1, 7, 9, 15}) {
    CanFrame frame = keepAlive(0);
    frame.dlc = dlc;
    EXPECT_TRUE(rejectedBy(rx, frame, FrameCheck::kWrongDlc, &RejectCounters::wrong_dlc)) << int(dlc);
  }
  EXPECT_TRUE(acceptOk(rx, keepAlive(0)).has_command);  // the counter state was not touched
}

TEST(ControllerRx, BadCrcOnAnyByte) {
  ControllerRx rx;
  E2eSender tx;
  const CanFrame good = cornerFrame(2, 7, 123, 800.0f, 600.0f, tx);
  for (int byte = 0; byte < 8; ++byte) {
    for (std::uint8_t flip : {0x01, 0x80, 0xFF}) {
      CanFrame bad = good;
      bad.data[byte] ^= flip;
      EXPECT_TRUE(rejectedBy(rx, bad, FrameCheck::kBadCrc, &RejectCounters::bad_crc)) << byte << " " << int(flip);
    }
  }
  acceptOk(rx, good);  // the counter state was not touched
}

TEST(ControllerRx, FrameUnderAnotherIdFailsCrc) {
  ControllerRx rx;
  E2eSender tx;
  CanFrame moved = cornerFrame(0, 1, 0, 10.0f, 10.0f, tx);
  moved.id = featureCornerId(1);
  EXPECT_TRUE(rejectedBy(rx, moved, FrameCheck::kBadCrc, &RejectCounters::bad_crc));
}

TEST(ControllerRx, RepeatedCounter) {
  ControllerRx rx;
  acceptOk(rx, keepAlive(4));
  EXPECT_TRUE(rejectedBy(rx, keepAlive(4), FrameCheck::kBadCounter, &RejectCounters::bad_counter));
  EXPECT_TRUE(rejectedBy(rx, keepAlive(4), FrameCheck::kBadCounter, &RejectCounters::bad_counter));
  EXPECT_TRUE(acceptOk(rx, keepAlive(5)).has_command);
}

TEST(ControllerRx, CounterToleratesTwoLostFramesAcrossTheWrap) {
  ControllerRx rx;
  acceptOk(rx, keepAlive(13));
  EXPECT_TRUE(acceptOk(rx, keepAlive(1)).has_command);  // delta 3 (13 → 14 → 0 → 1)
  EXPECT_TRUE(acceptOk(rx, keepAlive(2)).has_command);
}

TEST(ControllerRx, JumpedCounterThenResync) {
  ControllerRx rx;
  acceptOk(rx, keepAlive(0));
  EXPECT_TRUE(rejectedBy(rx, keepAlive(4), FrameCheck::kBadCounter, &RejectCounters::bad_counter));  // delta 4
  EXPECT_TRUE(acceptOk(rx, keepAlive(5)).has_command);  // resynchronised on 4
  EXPECT_TRUE(rejectedBy(rx, keepAlive(4), FrameCheck::kBadCounter, &RejectCounters::bad_counter));  // behind
  EXPECT_TRUE(acceptOk(rx, keepAlive(5)).has_command);  // resynchronised on 4 again
}

TEST(ControllerRx, Counter15IsOutOfRangeAndLeavesTheStateAlone) {
  ControllerRx rx;
  acceptOk(rx, keepAlive(14));
  EXPECT_TRUE(rejectedBy(rx, keepAlive(15), FrameCheck::kOutOfRange, &RejectCounters::out_of_range));
  EXPECT_TRUE(acceptOk(rx, keepAlive(0)).has_command);  // still delta 1 from 14
  ControllerRx fresh;
  EXPECT_TRUE(rejectedBy(fresh, keepAlive(15), FrameCheck::kOutOfRange, &RejectCounters::out_of_range));
}

TEST(ControllerRx, CountersAreTrackedPerId) {
  ControllerRx rx;
  E2eSender tx;
  acceptOk(rx, keepAlive(7));
  acceptOk(rx, cornerFrame(0, 1, 0, 1.0f, 1.0f, tx));  // corner 0 starts at 0: independent of 0x080
  acceptOk(rx, cornerFrame(1, 1, 0, 1.0f, 1.0f, tx));
  EXPECT_TRUE(acceptOk(rx, keepAlive(8)).has_command);
}

TEST(ControllerRx, HostCommandFieldRanges) {
  ControllerRx rx;
  std::uint8_t counter = 0;
  auto next = [&counter] { return static_cast<std::uint8_t>(counter++ % 15); };
  for (std::uint8_t request = kHostRequestCount; request < 16; ++request) {
    const CanFrame frame = rawFrame(kIdHostCommand, {0, static_cast<std::uint8_t>(request << 4), 0}, next());
    EXPECT_TRUE(rejectedBy(rx, frame, FrameCheck::kOutOfRange, &RejectCounters::out_of_range)) << int(request);
  }
  for (int mode : {5, 6, 0x80, 0xFF}) {
    const CanFrame frame = rawFrame(kIdHostCommand, {0, 0x10, static_cast<std::uint8_t>(mode)}, next());
    EXPECT_TRUE(rejectedBy(rx, frame, FrameCheck::kOutOfRange, &RejectCounters::out_of_range)) << mode;
  }
  // Every reserved bit of bytes 3..7.
  for (int byte = 3; byte < 8; ++byte) {
    for (int bit = 0; bit < 8; ++bit) {
      std::array<std::uint8_t, 8> data{};
      data[static_cast<std::size_t>(byte)] = static_cast<std::uint8_t>(1u << bit);
      EXPECT_TRUE(rejectedBy(rx, rawFrame(kIdHostCommand, data, next()), FrameCheck::kOutOfRange,
                             &RejectCounters::out_of_range))
          << byte << ":" << bit;
    }
  }
  // A rejected frame did not move the counter: the last rejected counter value is still fresh.
  const RxEvent event = acceptOk(rx, rawFrame(kIdHostCommand, {0, 0x30, 2}, static_cast<std::uint8_t>((counter - 1) % 15)));
  ASSERT_TRUE(event.has_command);
  EXPECT_EQ(event.command.request, HostRequest::kSetMode);
  EXPECT_EQ(event.command.mode, CompensationMode::kIntegral);
  // The last mode, 3 Kalman, is accepted; 4 (the first beyond it) was rejected above.
  const RxEvent kalman = acceptOk(rx, rawFrame(kIdHostCommand, {0, 0x30, 3}, static_cast<std::uint8_t>(counter % 15)));
  ASSERT_TRUE(kalman.has_command);
  EXPECT_EQ(kalman.command.request, HostRequest::kSetMode);
  EXPECT_EQ(kalman.command.mode, CompensationMode::kKalman);
}

TEST(RoundTrip, SetModeKalman) {
  E2eSender tx;
  ControllerRx rx;
  const CanFrame frame = encodeHostCommand({HostRequest::kSetMode, CompensationMode::kKalman}, tx);
  EXPECT_EQ(frame.data[2], 3);
  const RxEvent event = acceptOk(rx, frame);
  ASSERT_TRUE(event.has_command);
  EXPECT_EQ(event.command.request, HostRequest::kSetMode);
  EXPECT_EQ(event.command.mode, CompensationMode::kKalman);
}

TEST(ControllerRx, CornerOutsideTheImage) {
  ControllerRx rx;  // 1920 × 1080
  E2eSender tx;
  EXPECT_TRUE(rejectedBy(rx, cornerFrame(0, 1, 0, 1920.0f, 10.0f, tx), FrameCheck::kOutOfRange,
                         &RejectCounters::out_of_range));
  EXPECT_TRUE(rejectedBy(rx, cornerFrame(1, 1, 0, 10.0f, 1080.0f, tx), FrameCheck::kOutOfRange,
                         &RejectCounters::out_of_range));
  EXPECT_TRUE(rejectedBy(rx, cornerFrame(2, 1, 0, 2047.96875f, 2047.96875f, tx), FrameCheck::kOutOfRange,
                         &RejectCounters::out_of_range));
  EXPECT_TRUE(rejectedBy(rx, cornerFrame(3, 1, 0, std::numeric_limits<float>::quiet_NaN(), 1.0f, tx),
                         FrameCheck::kOutOfRange, &RejectCounters::out_of_range));
  // The last step inside the image is fine.
  acceptOk(rx, cornerFrame(0, 1, 0, 1919.96875f, 1079.96875f, tx));
}

TEST(ControllerRx, ImageLimitsAreGivenAtConstruction) {
  ControllerRx rx(640, 480);
  E2eSender tx;
  EXPECT_TRUE(rejectedBy(rx, cornerFrame(0, 1, 0, 640.0f, 0.0f, tx), FrameCheck::kOutOfRange,
                         &RejectCounters::out_of_range));
  EXPECT_TRUE(rejectedBy(rx, cornerFrame(0, 1, 0, 0.0f, 480.0f, tx), FrameCheck::kOutOfRange,
                         &RejectCounters::out_of_range));
  acceptOk(rx, cornerFrame(0, 1, 0, 639.96875f, 479.96875f, tx));
}

// ---------------------------------------------------------------------------------------------
// Controller receiver: feature-set assembly

TEST(FeatureAssembly, CornersInAnyOrderCompleteTheSet) {
  int order[kCorners] = {0, 1, 2, 3};
  int permutations = 0;
  do {
    ControllerRx rx;
    E2eSender tx;
    const FeatureSet set = makeSet(9, 321);
    E2eSender scratch;
    const auto frames = encodeFeatureSet(set, scratch);
    for (int n = 0; n < kCorners; ++n) {
      const RxEvent event = acceptOk(rx, resend(frames[static_cast<std::size_t>(order[n])], tx));
      ASSERT_EQ(event.has_features, n == kCorners - 1);
      if (event.has_features) {
        EXPECT_EQ(event.features.sequence, 9);
        EXPECT_EQ(event.features.camera_time_ms, 321);
        for (int k = 0; k < kFeatureDim; ++k) EXPECT_EQ(event.features.corners_px[k], pxFromRaw(quantizePx(set.corners_px[k])));
      }
    }
    ++permutations;
  } while (std::next_permutation(order, order + kCorners));
  EXPECT_EQ(permutations, 24);
}

// Feeds corners of one sequence and checks none completes a set and nothing is counted.
void feedPartial(ControllerRx& rx, E2eSender& tx, std::uint8_t sequence, std::uint16_t time_ms,
                 std::initializer_list<int> corners) {
  for (int corner : corners) EXPECT_FALSE(acceptOk(rx, cornerFrame(corner, sequence, time_ms, 5.0f, 6.0f, tx)).has_features);
}

::testing::AssertionResult cornerCounts(ControllerRx& rx, const CanFrame& frame, Field field) {
  const RejectCounters before = rx.rejects();
  RxEvent event;
  if (rx.accept(frame, event) != FrameCheck::kOk) return ::testing::AssertionFailure() << "frame not accepted";
  if (!noEvent(event)) return ::testing::AssertionFailure() << "an event came out";
  return oneMore(before, rx.rejects(), field);
}

TEST(FeatureAssembly, IncompleteSet) {
  ControllerRx rx;
  E2eSender tx;
  feedPartial(rx, tx, 4, 67, {0, 1, 2});
  EXPECT_TRUE(acceptOk(rx, cornerFrame(3, 4, 67, 1.0f, 1.0f, tx)).has_features);
  feedPartial(rx, tx, 5, 100, {0, 1, 3});
  EXPECT_TRUE(cornerCounts(rx, cornerFrame(0, 6, 133, 1.0f, 1.0f, tx), &RejectCounters::incomplete_set));
  feedPartial(rx, tx, 6, 133, {1, 2});
  EXPECT_TRUE(acceptOk(rx, cornerFrame(3, 6, 133, 1.0f, 1.0f, tx)).has_features);  // 6 started anew, completes
}

// A receiver that starts listening mid-set (a firmware started while the host sends) sees the
// set's last corners alone: its first set is abandoned uncounted; every later one counts.
TEST(FeatureAssembly, TheFirstSetMayBeginBeforeTheReceiverListened) {
  ControllerRx rx;
  E2eSender tx;
  feedPartial(rx, tx, 5, 100, {2, 3});
  EXPECT_TRUE(cornerCounts(rx, cornerFrame(0, 6, 133, 1.0f, 1.0f, tx), nullptr));
  feedPartial(rx, tx, 6, 133, {1, 2});
  EXPECT_TRUE(cornerCounts(rx, cornerFrame(0, 7, 167, 1.0f, 1.0f, tx), &RejectCounters::incomplete_set));
}

TEST(FeatureAssembly, MixedTimestampsPoisonTheSequence) {
  ControllerRx rx;
  E2eSender tx;
  feedPartial(rx, tx, 5, 100, {0, 1});
  EXPECT_TRUE(cornerCounts(rx, cornerFrame(2, 5, 101, 1.0f, 1.0f, tx), &RejectCounters::mixed_set));
  // The rest of sequence 5 is ignored silently, even corners that would fit.
  EXPECT_TRUE(cornerCounts(rx, cornerFrame(3, 5, 100, 1.0f, 1.0f, tx), nullptr));
  EXPECT_TRUE(cornerCounts(rx, cornerFrame(2, 5, 100, 1.0f, 1.0f, tx), nullptr));
  // A new sequence after a poisoned one is not an incomplete set.
  feedPartial(rx, tx, 6, 133, {0, 1, 2});
  EXPECT_TRUE(acceptOk(rx, cornerFrame(3, 6, 133, 1.0f, 1.0f, tx)).has_features);
}

TEST(FeatureAssembly, DuplicateCornerIsMixed) {
  ControllerRx rx;
  E2eSender tx;
  feedPartial(rx, tx, 5, 100, {0, 2});
  EXPECT_TRUE(cornerCounts(rx, cornerFrame(2, 5, 100, 9.0f, 9.0f, tx), &RejectCounters::mixed_set));
  EXPECT_TRUE(cornerCounts(rx, cornerFrame(1, 5, 100, 1.0f, 1.0f, tx), nullptr));
  EXPECT_TRUE(cornerCounts(rx, cornerFrame(3, 5, 100, 1.0f, 1.0f, tx), nullptr));  // would have completed
}

TEST(FeatureAssembly, OutOfRangeCornerDoesNotTouchThePendingSet) {
  ControllerRx rx;
  E2eSender tx;
  feedPartial(rx, tx, 5, 100, {0, 1, 2});
  EXPECT_TRUE(rejectedBy(rx, cornerFrame(3, 5, 100, 5000.0f, 1.0f, tx), FrameCheck::kOutOfRange,
                         &RejectCounters::out_of_range));
  EXPECT_TRUE(acceptOk(rx, cornerFrame(3, 5, 100, 1.0f, 1.0f, tx)).has_features);
}

// Sends a complete set with fresh counters; returns how many sets came out.
int sendSet(ControllerRx& rx, E2eSender& tx, std::uint8_t sequence) {
  int emitted = 0;
  E2eSender scratch;
  for (const CanFrame& frame : encodeFeatureSet(makeSet(sequence, 7), scratch)) {
    RxEvent event;
    EXPECT_EQ(rx.accept(resend(frame, tx), event), FrameCheck::kOk);
    emitted += event.has_features ? 1 : 0;
  }
  return emitted;
}

TEST(FeatureAssembly, StaleSequenceIsDropped) {
  ControllerRx rx;
  E2eSender tx;
  EXPECT_EQ(sendSet(rx, tx, 10), 1);
  EXPECT_EQ(sendSet(rx, tx, 11), 1);
  // A replayed complete set (fresh E2E counters, old sequence) is stale.
  RejectCounters before = rx.rejects();
  EXPECT_EQ(sendSet(rx, tx, 10), 0);
  EXPECT_TRUE(oneMore(before, rx.rejects(), &RejectCounters::stale_set));
  // The same sequence again is not newer either.
  before = rx.rejects();
  EXPECT_EQ(sendSet(rx, tx, 11), 0);
  EXPECT_TRUE(oneMore(before, rx.rejects(), &RejectCounters::stale_set));
  EXPECT_EQ(sendSet(rx, tx, 12), 1);
}

TEST(FeatureAssembly, SequenceNewerWindowWraps) {
  ControllerRx rx;
  E2eSender tx;
  EXPECT_EQ(sendSet(rx, tx, 250), 1);
  EXPECT_EQ(sendSet(rx, tx, 3), 1);     // (3 − 250) mod 256 = 9: newer
  EXPECT_EQ(sendSet(rx, tx, 130), 1);   // delta 127: newer (the edge)
  const RejectCounters before = rx.rejects();
  EXPECT_EQ(sendSet(rx, tx, 2), 0);     // delta 128: not newer
  EXPECT_TRUE(oneMore(before, rx.rejects(), &RejectCounters::stale_set));
}

TEST(FeatureAssembly, FirstSetIsAlwaysNewer) {
  for (int sequence : {0, 1, 128, 255}) {
    ControllerRx rx;
    E2eSender tx;
    EXPECT_EQ(sendSet(rx, tx, static_cast<std::uint8_t>(sequence)), 1) << sequence;
  }
}

// ---------------------------------------------------------------------------------------------
// Host receiver

TEST(HostRx, ForeignIdsAreIgnored) {
  HostRx rx;
  E2eSender tx;
  EXPECT_TRUE(rejectedBy(rx, encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, tx),
                         FrameCheck::kNotOurs, nullptr));
  EXPECT_TRUE(rejectedBy(rx, encodeFeatureSet(makeSet(1, 1), tx)[0], FrameCheck::kNotOurs, nullptr));
  CanFrame other = rawFrame(0x0C2, {}, 0);
  EXPECT_TRUE(rejectedBy(rx, other, FrameCheck::kNotOurs, nullptr));
}

TEST(HostRx, E2eChecks) {
  HostRx rx;
  E2eSender tx;
  const CanFrame status = encodeStatus(ControllerStatus{}, tx);
  CanFrame short_frame = status;
  short_frame.dlc = 6;
  EXPECT_TRUE(rejectedBy(rx, short_frame, FrameCheck::kWrongDlc, &RejectCounters::wrong_dlc));
  for (int byte = 0; byte < 8; ++byte) {
    CanFrame bad = status;
    bad.data[byte] ^= 0x10;
    EXPECT_TRUE(rejectedBy(rx, bad, FrameCheck::kBadCrc, &RejectCounters::bad_crc)) << byte;
  }
  acceptOk(rx, status);
  EXPECT_TRUE(rejectedBy(rx, status, FrameCheck::kBadCounter, &RejectCounters::bad_counter));
  CanFrame invalid = status;
  protect(invalid, 15);
  EXPECT_TRUE(rejectedBy(rx, invalid, FrameCheck::kOutOfRange, &RejectCounters::out_of_range));
  CanFrame jumped = status;
  protect(jumped, 5);  // delta 5 from 0
  EXPECT_TRUE(rejectedBy(rx, jumped, FrameCheck::kBadCounter, &RejectCounters::bad_counter));
  protect(jumped, 6);
  EXPECT_TRUE(acceptOk(rx, jumped).has_status);
}

TEST(HostRx, TwistHalvesInEitherOrder) {
  HostRx rx;
  E2eSender tx;
  const float twist[kTwistDim] = {0.1f, 0.2f, 0.3f, -0.1f, -0.2f, -0.3f};
  const auto frames = encodeTwist(twist, 15, tx);
  EXPECT_FALSE(acceptOk(rx, frames[1]).has_twist);
  const HostRxEvent event = acceptOk(rx, frames[0]);
  ASSERT_TRUE(event.has_twist);
  EXPECT_EQ(event.twist_pair_sequence, 15);
  EXPECT_FLOAT_EQ(event.twist[0], 0.1f);
  EXPECT_FLOAT_EQ(event.twist[5], -0.3f);
}

TEST(HostRx, IncompletePair) {
  HostRx rx;
  E2eSender tx;
  const float twist[kTwistDim] = {};
  const auto zeroth = encodeTwist(twist, 0, tx);
  acceptOk(rx, zeroth[0]);
  EXPECT_TRUE(acceptOk(rx, zeroth[1]).has_twist);
  const auto first = encodeTwist(twist, 1, tx);
  const auto second = encodeTwist(twist, 2, tx);
  acceptOk(rx, first[0]);
  // The angular half of pair 1 was lost: the linear half of pair 2 abandons pair 1.
  const RejectCounters before = rx.rejects();
  HostRxEvent event;
  EXPECT_EQ(rx.accept(second[0], event), FrameCheck::kOk);
  EXPECT_TRUE(noEvent(event));
  EXPECT_TRUE(oneMore(before, rx.rejects(), &RejectCounters::incomplete_set));
  EXPECT_TRUE(acceptOk(rx, second[1]).has_twist);
  // A half of another pair than the pending one: also abandoned.
  const auto third = encodeTwist(twist, 3, tx);
  const auto fourth = encodeTwist(twist, 4, tx);
  acceptOk(rx, third[1]);
  EXPECT_EQ(rx.accept(resend(fourth[1], tx), event), FrameCheck::kOk);
  EXPECT_EQ(rx.rejects().incomplete_set, 2u);
}

// A host that opens its socket between the two halves of a pair (seen in the HIL VM about once in
// 300 starts against a running controller) receives that pair's angular half alone: a late start,
// not a broken pair. Only the receiver's first pair is forgiven; a lost half later counts.
TEST(HostRx, AReceiverThatStartsMidPairDoesNotCountThatPair) {
  HostRx rx;
  E2eSender tx;
  const float twist[kTwistDim] = {0.1f, 0.2f, 0.3f, -0.1f, -0.2f, -0.3f};
  const auto before_listening = encodeTwist(twist, 7, tx);
  HostRxEvent event;
  EXPECT_EQ(rx.accept(before_listening[1], event), FrameCheck::kOk);
  EXPECT_TRUE(noEvent(event));
  const auto next = encodeTwist(twist, 8, tx);
  EXPECT_FALSE(acceptOk(rx, next[0]).has_twist);
  EXPECT_TRUE(acceptOk(rx, next[1]).has_twist);
  EXPECT_EQ(rx.rejects().total(), 0u);
  const auto lost_angular = encodeTwist(twist, 9, tx);
  acceptOk(rx, lost_angular[0]);
  const auto after = encodeTwist(twist, 10, tx);
  EXPECT_EQ(rx.accept(after[0], event), FrameCheck::kOk);
  EXPECT_EQ(rx.rejects().incomplete_set, 1u);
  EXPECT_TRUE(acceptOk(rx, after[1]).has_twist);
}

TEST(HostRx, TwistReservedRawValue) {
  HostRx rx;
  E2eSender tx;
  for (int k = 0; k < kTwistDim; ++k) {
    float twist[kTwistDim] = {0.1f, 0.2f, 0.3f, 0.4f, 0.5f, 0.6f};
    twist[k] = std::numeric_limits<float>::quiet_NaN();  // encoded as the reserved −32768
    const auto frames = encodeTwist(twist, 0, tx);
    const CanFrame& frame = frames[static_cast<std::size_t>(k / 3)];
    EXPECT_EQ(frame.data[2 + 2 * (k % 3)], 0x00);
    EXPECT_EQ(frame.data[3 + 2 * (k % 3)], 0x80);
    EXPECT_TRUE(rejectedBy(rx, frame, FrameCheck::kOutOfRange, &RejectCounters::out_of_range)) << k;
  }
  const float twist[kTwistDim] = {0.1f, 0.2f, 0.3f, 0.4f, 0.5f, 0.6f};
  const auto frames = encodeTwist(twist, 1, tx);
  acceptOk(rx, frames[0]);
  EXPECT_TRUE(acceptOk(rx, frames[1]).has_twist);
}

TEST(HostRx, StatusFieldRanges) {
  HostRx rx;
  E2eSender tx;
  const CanFrame good = encodeStatus(ControllerStatus{}, tx);
  auto variant = [&](int byte, std::uint8_t value, bool keep_nibble = false) {
    CanFrame frame = good;
    frame.data[byte] = keep_nibble ? static_cast<std::uint8_t>((frame.data[byte] & 0x0F) | value) : value;
    protect(frame, tx.next(kIdStatus));
    return frame;
  };
  for (std::uint8_t state = kControllerStateCount; state < 16; ++state) {
    EXPECT_TRUE(rejectedBy(rx, variant(1, static_cast<std::uint8_t>(state << 4), true), FrameCheck::kOutOfRange,
                           &RejectCounters::out_of_range))
        << "state " << int(state);
  }
  for (int reason : {int(kStopReasonCount), kStopReasonCount + 1, 0x80, 0xFF}) {
    EXPECT_TRUE(rejectedBy(rx, variant(2, static_cast<std::uint8_t>(reason)), FrameCheck::kOutOfRange,
                           &RejectCounters::out_of_range))
        << "reason " << reason;
  }
  for (int bit = 5; bit < 8; ++bit) {  // bits 37–39 (bit 36 is the authenticated flag)
    EXPECT_TRUE(rejectedBy(rx, variant(4, static_cast<std::uint8_t>(1u << bit)), FrameCheck::kOutOfRange,
                           &RejectCounters::out_of_range))
        << "bit " << 32 + bit;
  }
  for (int mode = kCompensationModeCount; mode < 8; ++mode) {  // bits 32–34: 5..7 are no mode
    EXPECT_TRUE(rejectedBy(rx, variant(4, static_cast<std::uint8_t>(mode)), FrameCheck::kOutOfRange,
                           &RejectCounters::out_of_range))
        << "mode " << mode;
  }
  const HostRxEvent event = acceptOk(rx, variant(4, 0x0A));  // mode 2, enabled
  ASSERT_TRUE(event.has_status);
  EXPECT_EQ(event.status.mode, CompensationMode::kIntegral);
  EXPECT_TRUE(event.status.enabled);
  const HostRxEvent kalman = acceptOk(rx, variant(4, 0x03));  // mode 3, not enabled
  ASSERT_TRUE(kalman.has_status);
  EXPECT_EQ(kalman.status.mode, CompensationMode::kKalman);
  EXPECT_FALSE(kalman.status.enabled);
  const HostRxEvent plus = acceptOk(rx, variant(4, 0x0C));  // mode 4, enabled
  ASSERT_TRUE(plus.has_status);
  EXPECT_EQ(plus.status.mode, CompensationMode::kIlvsPlus);
  EXPECT_TRUE(plus.status.enabled);
  EXPECT_FALSE(plus.status.authenticated);
  const HostRxEvent authenticated = acceptOk(rx, variant(4, 0x1C));  // mode 4, enabled, authenticated
  ASSERT_TRUE(authenticated.has_status);
  EXPECT_TRUE(authenticated.status.authenticated);
  EXPECT_TRUE(authenticated.status.enabled);
}

TEST(RoundTrip, StatusCarriesModeKalman) {
  E2eSender tx;
  HostRx rx;
  ControllerStatus status{};
  status.state = ControllerState::kServoing;
  status.mode = CompensationMode::kKalman;
  status.enabled = true;
  const CanFrame frame = encodeStatus(status, tx);
  EXPECT_EQ(frame.data[4], 0x0B);  // bits 32–34 = 3, bit 35 enabled
  const HostRxEvent event = acceptOk(rx, frame);
  ASSERT_TRUE(event.has_status);
  EXPECT_EQ(event.status.mode, CompensationMode::kKalman);
  EXPECT_TRUE(event.status.enabled);
}

// Bits 12–15 carry the unauthenticated counter modulo 16 (the frame has no reserved bit left).
TEST(HostRx, RejectCountersCarryTheUnauthenticatedCount) {
  HostRx rx;
  E2eSender tx;
  for (std::uint32_t count : {0u, 1u, 9u, 15u, 16u, 21u}) {
    RejectCounters counters{};
    counters.unauthenticated = count;
    const HostRxEvent event = acceptOk(rx, encodeRejectCounters(counters, tx));
    ASSERT_TRUE(event.has_controller_rejects);
    EXPECT_EQ(event.controller_rejects.unauthenticated, count % 16) << count;
  }
}

// Fault bit 7 (kSensorOutsideModel, ILVS+'s sensor outside what its trust was trained on) is
// Status bit 31: byte 3's top bit, alone or with the others, and decoded as sent. Each of the 8
// fault bits is its own bit of byte 3 (docs/protocol.md, docs/ilvs.dbc: bits 24-31).
TEST(RoundTrip, StatusCarriesFaultBit7SensorOutsideModel) {
  static_assert(fault_bits::kSensorOutsideModel == 0x80, "fault bit 7");
  static_assert((kFaultBitsMask & fault_bits::kSensorOutsideModel) != 0, "sent, not masked");
  E2eSender tx;
  HostRx rx;
  for (int bit = 0; bit < 8; ++bit) {
    ControllerStatus status{};
    status.state = ControllerState::kServoing;
    status.mode = CompensationMode::kIlvsPlus;
    status.fault_bits = static_cast<std::uint8_t>(1u << bit);
    const CanFrame frame = encodeStatus(status, tx);
    EXPECT_EQ(frame.data[3], status.fault_bits) << "bit " << bit << " is frame bit " << 24 + bit;
    const HostRxEvent event = acceptOk(rx, frame);
    ASSERT_TRUE(event.has_status);
    EXPECT_EQ(event.status.fault_bits, status.fault_bits) << "bit " << bit;
  }
  ControllerStatus status{};
  status.fault_bits = fault_bits::kSensorOutsideModel | fault_bits::kOutputSaturated;
  const CanFrame frame = encodeStatus(status, tx);
  EXPECT_EQ(frame.data[3] & 0x80, 0x80);
  // A received bit 31 is a fault, not an out-of-range frame.
  const HostRxEvent event = acceptOk(rx, frame);
  ASSERT_TRUE(event.has_status);
  EXPECT_TRUE(event.status.fault_bits & fault_bits::kSensorOutsideModel);
  EXPECT_EQ(rx.rejects().out_of_range, 0u);
}

TEST(HostRx, EncoderMasksFieldsToTheirWidth) {
  HostRx rx;
  E2eSender tx;
  ControllerStatus status{};
  status.fault_bits = 0xFF;  // every bit assigned: all sent
  const HostRxEvent event = acceptOk(rx, encodeStatus(status, tx));
  ASSERT_TRUE(event.has_status);
  EXPECT_EQ(event.status.fault_bits, 0xFF);
  const float twist[kTwistDim] = {};
  const auto frames = encodeTwist(twist, 0x1F, tx);  // pair sequence: low 4 bits
  acceptOk(rx, frames[0]);
  EXPECT_EQ(acceptOk(rx, frames[1]).twist_pair_sequence, 0x0F);
}

}  // namespace

namespace {

TEST(RoundTrip, SyncCarriesTheHostTimeWithCountersWrapping) {
  E2eSender tx;
  ControllerRx rx;
  const std::uint32_t times[] = {0, 1, 2000, 0x12345678u, 0x7FFFFFFFu, 0x80000000u, 0xFFFFFFFFu};
  for (int i = 0; i < 30; ++i) {
    const std::uint32_t time_us = times[i % 7] + static_cast<std::uint32_t>(i);
    const CanFrame frame = encodeSync(time_us, tx);
    EXPECT_EQ(frame.id, kIdSync);
    EXPECT_EQ(counterOf(frame), i % 15);
    const RxEvent event = acceptOk(rx, frame);
    ASSERT_TRUE(event.has_sync);
    EXPECT_FALSE(event.has_command);
    EXPECT_FALSE(event.has_features);
    EXPECT_EQ(event.sync_time_us, time_us);
  }
}

TEST(ControllerRx, SyncReservedBitsAndCorruptionAreRejected) {
  ControllerRx rx;
  std::uint8_t counter = 0;
  auto next = [&counter] { return static_cast<std::uint8_t>(counter++ % 15); };
  for (int bit = 12; bit < 16; ++bit) {  // bits 12–15
    std::array<std::uint8_t, 8> data{};
    data[1] = static_cast<std::uint8_t>(1u << (bit - 8));
    EXPECT_TRUE(rejectedBy(rx, rawFrame(kIdSync, data, next()), FrameCheck::kOutOfRange, &RejectCounters::out_of_range))
        << bit;
  }
  for (int byte = 6; byte < 8; ++byte) {  // bytes 6..7
    std::array<std::uint8_t, 8> data{};
    data[static_cast<std::size_t>(byte)] = 0x01;
    EXPECT_TRUE(rejectedBy(rx, rawFrame(kIdSync, data, next()), FrameCheck::kOutOfRange, &RejectCounters::out_of_range))
        << byte;
  }
  E2eSender tx;
  CanFrame corrupt = encodeSync(1234, tx);
  corrupt.data[3] ^= 0x10;  // one bit of the time
  EXPECT_TRUE(rejectedBy(rx, corrupt, FrameCheck::kBadCrc, &RejectCounters::bad_crc));
  // A Sync is not a HostCommand: the same bytes under 0x080 fail the CRC (data ID in the CRC).
  CanFrame moved = encodeSync(1234, tx);
  moved.id = kIdHostCommand;
  EXPECT_TRUE(rejectedBy(rx, moved, FrameCheck::kBadCrc, &RejectCounters::bad_crc));
}

TEST(HostRx, IgnoresSyncFramesAsNotItsOwn) {
  E2eSender tx;
  HostRx rx;
  HostRxEvent event;
  EXPECT_EQ(rx.accept(encodeSync(5, tx), event), FrameCheck::kNotOurs);
  EXPECT_EQ(rx.rejects().total(), 0u);
}

}  // namespace

namespace {

// The bus filters (kFirmwareRxIds, kHostRxIds) are exactly what each authenticated receiver takes
// as its own; an unauthenticated one takes the same minus the authentication frames.
TEST(ReceiveIds, FiltersMatchWhatEachReceiverAccepts) {
  SessionAuth fw_auth, host_auth;
  fw_auth.start(AuthRole::kFirmware, crypto::AesKey{}, 1);
  host_auth.start(AuthRole::kHost, crypto::AesKey{}, 2);
  for (std::uint32_t id = 0; id <= 0x7FF; ++id) {
    ControllerRx fw, fw_authenticated;
    HostRx host, host_authenticated;
    fw_authenticated.authenticateWith(&fw_auth);
    host_authenticated.authenticateWith(&host_auth);
    const CanFrame frame{id, 8, {}};
    RxEvent fw_event;
    HostRxEvent host_event;
    const bool plain = !isAuthenticationFrame(id);
    EXPECT_EQ(fw.accept(frame, fw_event) != FrameCheck::kNotOurs, receivedByFirmware(id) && plain) << std::hex << id;
    EXPECT_EQ(host.accept(frame, host_event) != FrameCheck::kNotOurs, receivedByHost(id) && plain) << std::hex << id;
    EXPECT_EQ(fw_authenticated.accept(frame, fw_event) != FrameCheck::kNotOurs, receivedByFirmware(id)) << std::hex << id;
    EXPECT_EQ(host_authenticated.accept(frame, host_event) != FrameCheck::kNotOurs, receivedByHost(id)) << std::hex << id;
    EXPECT_FALSE(receivedByFirmware(id) && receivedByHost(id)) << "one direction per ID";
    EXPECT_EQ(messageIndex(id) >= 0, receivedByFirmware(id) || receivedByHost(id)) << std::hex << id;
  }
}

}  // namespace
