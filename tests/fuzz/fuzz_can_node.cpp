// libFuzzer harness: arbitrary CAN traffic (format: can_stream.hpp) into the firmware's CanNode
// with the default model, stepped as the port does (free-running every 2 ms, or bus-synchronous on
// Sync frames), and into the host-side receiver. After every period it checks what the firmware
// promises (can_node.hpp, controller.hpp, limits.hpp, can_protocol.hpp); a violation traps.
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
#include "model/default_model.hpp"

namespace ilvs::fuzz {
namespace {

constexpr std::size_t kMaxFramesPerPeriod = 16;  // ~8000 frames/s at 1 Mbit/s: 16 per 2 ms
constexpr std::uint32_t kMaxPeriods = 4096;       // bounds the work per input
constexpr std::uint64_t kPeriodUs = 2000;
constexpr float kTwistLsb = static_cast<float>(can::kTwistPerLsb);

bool sameCounters(const RejectCounters& a, const RejectCounters& b) {
  return a.wrong_dlc == b.wrong_dlc && a.bad_crc == b.bad_crc && a.bad_counter == b.bad_counter &&
         a.incomplete_set == b.incomplete_set && a.mixed_set == b.mixed_set && a.stale_set == b.stale_set &&
         a.out_of_range == b.out_of_range;
}

// Receiver contract: a frame that fails a check raises exactly its one counter; a foreign frame
// raises none; an accepted frame raises none of the frame-check counters and at most one set counter.
void checkRejectDelta(can::FrameCheck check, const RejectCounters& before, const RejectCounters& after) {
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

class Harness {
 public:
  explicit Harness(std::uint8_t config_byte) {
    config_.bus_synchronous = (config_byte & kConfigBusSynchronous) != 0;
    config_.controller.mode = static_cast<CompensationMode>((config_byte & kConfigModeMask) >> kConfigModeShift);
    config_.controller.start_enabled = (config_byte & kConfigStartEnabled) != 0;
    config_.status_period_steps = kStatusPeriods[(config_byte & kConfigStatusMask) >> kConfigStatusShift];
    if (config_byte & kConfigLambda10) config_.controller.lambda = 10;
    overrun_every_period_ = (config_byte & kConfigOverruns) != 0;
    model_ = defaultModel();
    FUZZ_CHECK(node_.init(model_, config_) == ModelCheck::kOk);
    reference_rx_ = can::ControllerRx(model_.geometry->camera.width_px, model_.geometry->camera.height_px);
    limits_ = config_.controller.limits;
    dt_ = Scalar(1) / config_.controller.rate_hz;
    const Scalar bound = stopTimeBound(limits_, dt_);
    stop_periods_ = static_cast<std::uint32_t>(std::ceil(bound / dt_)) + 1;
  }

  bool exhausted() const { return periods_ >= kMaxPeriods; }

  void record(const std::uint8_t* r) {
    if (r[0] == kSelectorIdle) {
      const int idle = (r[1] & 0x7F) + 1;
      for (int i = 0; i < idle && !exhausted(); ++i) period();
      return;
    }
    can::CanFrame frame{};
    frame.id = r[0] < kSelectorAnyId ? kIds[r[0] % kIdCount] : ((static_cast<std::uint32_t>(r[0] & 0x07) << 8) | r[1]);
    frame.dlc = static_cast<std::uint8_t>(r[2] & 0x0F);
    for (int i = 0; i < 8; ++i) frame.data[i] = r[3 + i];
    const std::uint8_t flags = r[2] & 0xF0;
    if ((flags & kFlagProtect) && can::messageIndex(frame.id) >= 0) {
      can::protect(frame, sender_.next(frame.id));
    } else if (flags & (kFlagProtect | kFlagFixCrc)) {
      frame.data[0] = can::crcOf(frame);
    }
    if (flags & kFlagRequestStop) node_.requestStop();
    receiveOnHost(frame);
    receiveReference(frame);
    batch_.push_back(frame);
    if ((flags & kFlagEndStep) || batch_.size() >= kMaxFramesPerPeriod) period();
  }

  void finish() {
    if (!batch_.empty() || periods_ == 0) period();
    // Shutdown: the last frames are a zero twist pair the host accepts.
    can::CanFrame tx[2];
    FUZZ_CHECK(node_.encodeZeroTwist(tx, 2) == 2);
    for (const can::CanFrame& frame : tx) {
      can::HostRxEvent event;
      FUZZ_CHECK(node_rx_.accept(frame, event) == can::FrameCheck::kOk);
      if (event.has_twist) {
        for (float v : event.twist) FUZZ_CHECK(v == 0.0f);
      }
    }
  }

 private:
  // The host-side receiver on the raw traffic: its contract, and finite decoded twists.
  void receiveOnHost(const can::CanFrame& frame) {
    const RejectCounters before = host_rx_.rejects();
    can::HostRxEvent event;
    const can::FrameCheck check = host_rx_.accept(frame, event);
    checkRejectDelta(check, before, host_rx_.rejects());
    if (check != can::FrameCheck::kOk) FUZZ_CHECK(!event.has_twist && !event.has_status && !event.has_controller_rejects);
    if (event.has_twist) {
      for (float v : event.twist) FUZZ_CHECK(std::isfinite(v) && std::fabs(v) <= can::kTwistRawMax * kTwistLsb * 1.0001f);
    }
    if (event.has_status) {
      FUZZ_CHECK(static_cast<std::uint8_t>(event.status.state) < kControllerStateCount);
      FUZZ_CHECK(static_cast<std::uint8_t>(event.status.reason) < kStopReasonCount);
      FUZZ_CHECK(static_cast<std::uint8_t>(event.status.mode) < kCompensationModeCount);
    }
  }

  // The node's own receiver cannot be observed per frame; an identical one fed the same frames
  // can, and must end each period with the same counters as the node's.
  void receiveReference(const can::CanFrame& frame) {
    const RejectCounters before = reference_rx_.rejects();
    can::RxEvent event;
    const can::FrameCheck check = reference_rx_.accept(frame, event);
    checkRejectDelta(check, before, reference_rx_.rejects());
    if (check != can::FrameCheck::kOk) {
      FUZZ_CHECK(!event.has_features && !event.has_command && !event.has_sync);
      return;
    }
    if (event.has_sync) batch_has_sync_ = true;
    if (event.has_command) {
      FUZZ_CHECK(static_cast<std::uint8_t>(event.command.request) < kHostRequestCount);
      FUZZ_CHECK(static_cast<std::uint8_t>(event.command.mode) < kCompensationModeCount);
    }
    if (event.has_features) {
      const CameraIntrinsics& camera = model_.geometry->camera;
      for (int i = 0; i < kCorners; ++i) {
        const float u = event.features.corners_px[2 * i];
        const float v = event.features.corners_px[2 * i + 1];
        FUZZ_CHECK(u >= 0.0f && u < float(camera.width_px) && v >= 0.0f && v < float(camera.height_px));
      }
    }
  }

  void period() {
    const std::uint32_t steps_before = node_.steps();
    const Twist velocity_before = node_.outputs().velocity;
    can::CanFrame tx[kMaxTxFramesPerStep + 1];
    const std::size_t sent = node_.step(now_us_, batch_.data(), batch_.size(), overruns_, tx, kMaxTxFramesPerStep);
    batch_.clear();
    now_us_ += kPeriodUs;
    ++periods_;
    if (overrun_every_period_) ++overruns_;
    const bool stepped = node_.steps() != steps_before;
    // The node follows a new feature stream once its features are stale: so does the reference.
    if (stepped && node_.outputs().feature_age_us > config_.controller.feature_timeout_us) {
      reference_rx_.restartFeatureStream();
    }

    FUZZ_CHECK(sent <= kMaxTxFramesPerStep);
    FUZZ_CHECK(sameCounters(node_.rejects(), reference_rx_.rejects()));
    if (config_.bus_synchronous) {
      FUZZ_CHECK(stepped == batch_has_sync_);  // one step per batch with a valid Sync, none without
      if (!stepped) FUZZ_CHECK(sent == 0);
    } else {
      FUZZ_CHECK(stepped);
    }
    batch_has_sync_ = false;
    if (stepped) {
      FUZZ_CHECK(node_.steps() == steps_before + 1);
      FUZZ_CHECK(sent == 2 || sent == 4);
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
    }

    // What went on the bus: valid frames that decode to what the node computed.
    bool twist_seen = false;
    for (std::size_t i = 0; i < sent; ++i) {
      can::HostRxEvent event;
      FUZZ_CHECK(node_rx_.accept(tx[i], event) == can::FrameCheck::kOk);
      if (event.has_twist) {
        twist_seen = true;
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
      }
      if (event.has_controller_rejects) {
        const RejectCounters& r = node_.rejects();
        const can::BusRejectCounters& bus = event.controller_rejects;
        FUZZ_CHECK(bus.wrong_dlc == (r.wrong_dlc & 0xFFu) && bus.bad_crc == (r.bad_crc & 0xFFu));
        FUZZ_CHECK(bus.bad_counter == (r.bad_counter & 0xFFu) && bus.stale_set == (r.stale_set & 0xFFu));
        FUZZ_CHECK(bus.broken_set == ((r.incomplete_set + r.mixed_set) & 0xFFu));
        FUZZ_CHECK(bus.out_of_range == (r.out_of_range & 0xFFu));
      }
    }
    if (stepped) FUZZ_CHECK(twist_seen);
  }

  CanNodeConfig config_{};
  ModelView model_{};
  OutputLimits limits_{};
  Scalar dt_ = 0;
  std::uint32_t stop_periods_ = 0;
  bool overrun_every_period_ = false;

  CanNode node_;
  can::ControllerRx reference_rx_;
  can::HostRx host_rx_;  // the raw traffic
  can::HostRx node_rx_;  // the node's frames only
  can::E2eSender sender_;
  std::vector<can::CanFrame> batch_;
  bool batch_has_sync_ = false;
  std::uint64_t now_us_ = 0;
  std::uint32_t overruns_ = 0;
  std::uint32_t periods_ = 0;
  std::uint32_t periods_not_servoing_ = 0;
};

}  // namespace
}  // namespace ilvs::fuzz

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace ilvs::fuzz;
  if (size < 1) return 0;
  Harness h(data[0]);  // a fresh node per input: nothing carries over between inputs
  for (std::size_t at = 1; at + kRecordBytes <= size && !h.exhausted(); at += kRecordBytes) h.record(data + at);
  h.finish();
  return 0;
}
