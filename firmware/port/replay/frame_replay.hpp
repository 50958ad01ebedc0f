// Replay of a recorded lockstep run (a CanFrame array in log order, e.g. in flash) through a
// bus-synchronous CanNode, comparing what it sends with what was recorded: the closed-loop check
// that a target computes the same commands as the machine the run was recorded on.
//
// The recording holds both directions; direction follows from the ID (can::receivedByFirmware /
// can::receivedByHost), foreign IDs are skipped. Each sent twist frame is compared with the next
// recorded frame of its ID: byte 1 (alive counter, pair sequence) must be equal and the 3 decoded
// components may differ by at most `tolerance` [m/s, rad/s]; Status and RejectCounters frames must
// be equal byte for byte. Recorded host-bound frames the replay never sent count as mismatches.
//
// Portable: no heap, no exceptions, no OS calls (host, aarch64 and Cortex-M7 alike).
#pragma once

#include <cstddef>
#include <cstdint>

#include "ilvs/can_node.hpp"
#include "port/can_bus.hpp"

namespace ilvs::port {

struct ReplayResult {
  ModelCheck model_check = ModelCheck::kOk;
  std::uint32_t steps = 0;                  // controller steps (one per valid Sync)
  std::uint32_t twist_frames_compared = 0;  // sent twist frames matched with a recorded one
  std::uint32_t twist_mismatches = 0;       // beyond tolerance, other byte 1, unrecorded or never sent
  float max_twist_diff = 0;                 // largest |replayed − recorded| twist component
  std::uint32_t status_frames_compared = 0; // Status + RejectCounters
  std::uint32_t status_mismatches = 0;
  std::uint64_t twist_abs_raw_sum = 0;      // Σ |raw component| over every twist frame sent
  double twist_abs_sum = 0;                 // the same in m/s and rad/s (× 1e-4): a digest of the run
  // kIlvsPlus: law evaluations that fed the slow filter's estimate forward (t > 0), and those that
  // did not (t = 0: the fast filter's), so a check can say the run went through both branches.
  std::uint32_t plus_slow_steps = 0;
  std::uint32_t plus_fast_steps = 0;

  bool passed() const {
    return model_check == ModelCheck::kOk && twist_mismatches == 0 && status_mismatches == 0 &&
           twist_frames_compared > 0;
  }
};

// A CAN driver that plays a recorded frame sequence: receive() yields the recorded frames the
// firmware received, in order; send() checks each sent frame against the recorded sent frames.
class FlashReplayBus final : public CanBus {
 public:
  FlashReplayBus(const can::CanFrame* frames, std::size_t count, float tolerance);

  bool receive(can::CanFrame& frame) override;
  bool send(const can::CanFrame& frame) override;  // always queued: a mismatch is only counted

  bool exhausted() const { return next_rx_ == count_; }  // every recorded received frame delivered
  // The comparison so far; recorded host-bound frames not yet matched count as mismatches.
  ReplayResult result() const;
  void rewind();

 private:
  std::size_t nextOfId(std::size_t from, std::uint32_t id) const;
  void compareTwist(const can::CanFrame& sent);
  void compareExact(const can::CanFrame& sent);
  std::size_t unmatched(std::uint32_t id, std::size_t cursor) const;

  const can::CanFrame* frames_;
  std::size_t count_;
  float tolerance_;
  std::size_t next_rx_ = 0;
  // Per host-bound ID (TwistLinear, TwistAngular, Status, RejectCounters): the next recorded frame.
  std::size_t cursor_[sizeof can::kHostRxIds / sizeof can::kHostRxIds[0]] = {};
  ReplayResult result_{};
};

// The CanNodeConfig of a lockstep run (ilvs-sim --loopback, ilvs-firmware --sync); hostsim builds on it.
CanNodeConfig lockstepConfig(CompensationMode mode, Scalar lambda, Scalar rate_hz);

// Feeds the recorded received frames to a fresh CanNode in batches up to and including each Sync
// (as ilvs-firmware --sync does) and compares every frame it sends.
ReplayResult replayRecordedRun(const can::CanFrame* frames, std::size_t count, const ModelView& model,
                               const CanNodeConfig& config, float tolerance);

}  // namespace ilvs::port
