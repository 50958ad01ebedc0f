#include "ilvs_plus_training.hpp"

#include <mutex>

#include "arm_scene.hpp"
#include "ilvs_plus_replay.hpp"
#include "parallel.hpp"

namespace ilvs::sim {

model_export::PlusSamples recordIlvsPlusSamples(const std::vector<EnvelopeCase>& cases, const PlusRecording& how,
                                                std::ostream* progress) {
  const FiltersOnlyModel behind{*how.geometry, how.filters};
  const ModelView shadow = how.learner != nullptr ? *how.learner : behind.view();
  model_export::PlusSamples all = emptyIlvsPlusSamples(*how.geometry, *shadow.plus, how.source);
  std::vector<model_export::PlusSamples> per_case(cases.size());
  runParallel(
      cases.size(),
      [&](std::size_t i) {
        Scenario sc = cases[i].scenario;
        sc.controller.kind = how.learner != nullptr ? ControllerKind::kIlvsPlus : ControllerKind::kOracle;
        ArmScene scene(sc, how.learner != nullptr ? *how.learner : *how.geometry, how.urdf_path);
        const RunResult run = scene.run(sc.q0);
        appendIlvsPlusSamples(run, shadow, sc.controller.rate_hz, sc.controller.lambda, cases[i].id, per_case[i]);
      },
      progress, how.learner != nullptr ? "ILVS+ drives, the oracle labels" : "the oracle's demonstrations");
  for (const auto& part : per_case) all.samples.insert(all.samples.end(), part.samples.begin(), part.samples.end());
  return all;
}

}  // namespace ilvs::sim
