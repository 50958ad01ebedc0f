// ILVS+'s law replayed on a run (firmware control_law.hpp, CompensationMode::kIlvsPlus): per
// control step, its two filters fed the features the run delivered and the twists it commanded,
// as the firmware's law computes them. Two uses: the samples ILVS+ is trained on (whoever drove the
// run: the oracle, or ILVS+ itself in a DAgger round), labelled with the oracle's compensation from
// the simulation's truth; and how often an ILVS+ run's learned term was faded out.
#pragma once

#include <string>
#include <vector>

#include "arm_scene.hpp"
#include "ilvs/control_law.hpp"
#include "ilvs_plus.hpp"

namespace ilvs::sim {

// One LawOutput per sample of `run` from its first delivered feature set on (earlier samples: the
// controller had nothing to servo on; their `law_evaluated` is false). `model` gives the geometry
// and the ILVS+ tables (filters, regression, fade); without a regression the correction is 0.
struct ReplayedStep {
  bool law_evaluated = false;
  LawOutput law;
};
std::vector<ReplayedStep> replayIlvsPlus(const RunResult& run, const ModelView& model, double control_rate_hz, double lambda);

// The training samples of one run: at every step with a fresh camera frame, ε, the filters' d̂_f and
// d̂_s, and the oracle's ρ* = −L̂⁺ ∂e/∂t, as demonstration `demo`.
void appendIlvsPlusSamples(const RunResult& run, const ModelView& model, double control_rate_hz, double lambda, int demo,
                           model_export::PlusSamples& out);

// The metadata of a sample file recorded with `model`'s geometry behind `filters`.
model_export::PlusSamples emptyIlvsPlusSamples(const ModelView& model, const IlvsPlusTables& filters, const std::string& source);

// The law replayed on an ILVS+ run (`ilvs-sim run --law-log`), one CSV row per step: the filters,
// the trust, the fade and the sensor estimate, which the run log (what the arm did) does not show.
// Throws ScenarioError if the run is not ILVS+'s or the file cannot be written.
void writeIlvsPlusLawLog(const std::string& path, const RunResult& result, const ModelView& model, const Scenario& sc);

// `base` with `tables` as its ILVS+ tables and no regression, for recording behind those filters.
struct FiltersOnlyModel {
  ModelView base;
  IlvsPlusTables tables{};
  ModelView view() const {
    ModelView v = base;
    v.plus_gmr = {};
    v.plus = &tables;
    return v;
  }
};

}  // namespace ilvs::sim
