// Replays a firmware's candump log into the firmware core offline and checks that it sends the
// same frames: the determinism check of the CAN link.
//
// The log is what `ilvs-firmware --log` writes: the frames the firmware took in (Sync,
// HostCommand, FeatureCorner0..3), each before the step that used it, then that step's frames
// (TwistLinear, TwistAngular, and every status period Status + RejectCounters). A TwistLinear
// line marks a step, at its time; direction follows from the ID. Foreign IDs are skipped.
//
// Compared: twist and RejectCounters frames byte for byte; Status frames field by field except
// the overrun count and the Overrun fault bit (they come from the live loop's clock, which a
// replay does not have).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "ilvs/can_node.hpp"
#include "port/linux/candump_log.hpp"

namespace ilvs::port {

struct ReplayReport {
  std::size_t steps = 0;
  std::size_t frames_in = 0;       // frames the firmware took in
  std::size_t frames_out = 0;      // logged frames the firmware sent, each compared
  std::size_t foreign_frames = 0;  // other IDs in the log, skipped
  std::size_t mismatches = 0;
  std::string first_mismatch;      // empty if none
  ModelCheck model_check = ModelCheck::kOk;
};

// Reads a candump log; throws std::runtime_error naming the line of the first malformed one.
std::vector<CandumpEntry> readCandumpLog(const std::string& path);

// Each step begins at the first frame the firmware logged after its previous step's frames were all
// matched (every step sends at least one frame: a twist pair, or, authenticated, until the host's
// nonce is known, a Session frame). An authenticated log needs the run's key and boot seed.
ReplayReport replayIntoCore(const std::vector<CandumpEntry>& log, const ModelView& model, const CanNodeConfig& config,
                            const LinkKey* key = nullptr);

}  // namespace ilvs::port
