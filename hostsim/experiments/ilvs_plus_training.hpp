// ILVS+'s demonstrations: every case of a plan over the envelope run once, by the oracle (the
// first round) or by ILVS+ itself with the model trained so far (a DAgger round: the states the
// learner visits, labelled by the oracle), and the samples of its filters taken from each run
// (hostsim/sim/ilvs_plus_replay.hpp). model_export's train-plus fits the GMM on them.
#pragma once

#include <iosfwd>
#include <vector>

#include "envelope.hpp"
#include "ilvs_plus.hpp"
#include "ilvs/model.hpp"

namespace ilvs::sim {

struct PlusRecording {
  const ModelView* geometry = nullptr;  // s*, Z*, L̂⁺ (the oracle's law and the samples' ε)
  IlvsPlusTables filters{};             // the filters the samples are taken behind (the first round)
  const ModelView* learner = nullptr;   // a DAgger round: ILVS+ drives with this model (its filters win)
  std::string urdf_path;
  std::string source;                   // recorded in the file's metadata
};

// Runs every case in parallel (one per core) and returns the samples, demonstration id = case id.
model_export::PlusSamples recordIlvsPlusSamples(const std::vector<EnvelopeCase>& cases, const PlusRecording& how,
                                                std::ostream* progress);

}  // namespace ilvs::sim
